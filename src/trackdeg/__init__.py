"""trackdeg: ballast degradation hotspots from the double-periodic frequency-domain wheel/track
model of Sadri, Lu & Steenbergen (2019), J. Sound Vib. 455:203-220.

The package is layered (``docs/ARCHITECTURE.md``): :mod:`trackdeg.core` (the physics, numpy and
scipy only), :mod:`trackdeg.network` (the pure domain), :mod:`trackdeg.io`, :mod:`trackdeg.store`,
:mod:`trackdeg.pipeline` (the one orchestrator), :mod:`trackdeg.orchestration` (Prefect),
:mod:`trackdeg.studies` and :mod:`trackdeg.cli`. The names below are the solver's front door.
"""

from trackdeg import _deprecated
from trackdeg.core import Receptance, Result, SolverSettings, receptance, solve, solve_hotspot
from trackdeg.core.params import (
    NOMINAL_SUPPORT,
    RAIL_PROFILES,
    TABLE1,
    Rail,
    Support,
    Track,
    Wheel,
    hotspot_track,
    rail_profile,
)

__version__ = "0.1.0"

# the flat 0.1 module paths (trackdeg.model, trackdeg.params, ...) keep working for one release
_deprecated.install()


def __getattr__(name: str) -> object:
    # ``import trackdeg; trackdeg.model.solve(...)`` of 0.1 (whose __init__ imported the modules)
    return _deprecated.moved_attribute(__name__, name)

__all__ = [
    "NOMINAL_SUPPORT",
    "RAIL_PROFILES",
    "TABLE1",
    "Rail",
    "Receptance",
    "Result",
    "SolverSettings",
    "Support",
    "Track",
    "Wheel",
    "__version__",
    "hotspot_track",
    "rail_profile",
    "receptance",
    "solve",
    "solve_hotspot",
]
