"""trackdeg: ballast degradation hotspots from the double-periodic frequency-domain wheel/track
model of Sadri, Lu & Steenbergen (2019), J. Sound Vib. 455:203-220.

The physics core (:mod:`trackdeg.params`, :mod:`trackdeg.model`) depends on numpy and scipy
only; storage, recordings and orchestration live in their own modules and are imported lazily.
"""

from trackdeg.model import Receptance, Result, SolverSettings, receptance, solve, solve_hotspot
from trackdeg.params import (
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
