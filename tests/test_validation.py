"""The frequency-domain solver against the independent time-domain finite-element model
(issue 2, validation 2): nominal track, one support at r = 0.25, N1 = 7, N3 = 25."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from trackdeg.core import SolverSettings, solve, solve_pass
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Wheel, hotspot_track
from trackdeg.core.timedomain import simulate_passage
from trackdeg.errors import ConvergenceWarning

REFERENCE = Path(__file__).resolve().parents[1] / "validation" / "data" / "timedomain_reference.json"
TRACK = hotspot_track(RAIL_PROFILES["54E1"], NOMINAL_SUPPORT, [0.25], 7, 25)


def _reference_cases() -> dict[float, np.ndarray]:
    data = json.loads(REFERENCE.read_text())
    return {c["speed_kmh"]: np.array(c["energy_fine_J"]) for c in data["cases"]}


@pytest.mark.slow
@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_frequency_domain_matches_live_time_domain_within_1_percent(speed_kmh: float) -> None:
    """A fresh time-domain run (4 elements per bay) against the frequency-domain E_i at nh = 4,
    every support within 1 % (measured: 0.06 % at 100 km/h, 0.19 % at 300 km/h)."""
    td = simulate_passage(TRACK, Wheel(), speed_kmh / 3.6, elements_per_bay=4).energy
    fd = solve_pass(TRACK, Wheel(), speed_kmh / 3.6, 4, SolverSettings()).energy
    rel = np.abs(fd - td) / td
    assert rel.max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_frequency_domain_matches_reference_data(speed_kmh: float) -> None:
    """The committed fine-mesh reference (validation/make_timedomain_reference.py) against
    the frequency-domain solver: within 1 % at the pipeline's nh = 1 (measured 0.33 %/0.37 %)
    and within 0.3 % at nh = 8 (measured 0.07 %/0.10 %: the remaining gap is the ~1/Nt
    harmonic truncation)."""
    td = _reference_cases()[speed_kmh]
    for nh, bound in ((1, 0.01), (8, 0.003)):
        fd = solve_pass(TRACK, Wheel(), speed_kmh / 3.6, nh, SolverSettings()).energy
        assert np.max(np.abs(fd - td) / td) < bound, nh


#: The time-domain reference's own accuracy for this comparison [-]: the frequency domain at
#: nh = 8 is 0.07 % / 0.10 % from it (100 / 300 km/h), truncation of nh = 8 included; mesh and
#: time step change it by <= 2e-4 (docs/MODEL.md, "The time-domain check").
TIME_DOMAIN_ACCURACY = 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("speed_kmh", [100.0, 300.0])
def test_checked_solve_is_as_accurate_as_it_says_against_the_time_domain(speed_kmh: float) -> None:
    """Issue 14: the default (automatic, checked) solve against the independent time-domain model
    of the same periodic track: every E_i within the truncation + quadrature estimate (the
    period part does not enter: both models repeat the same period), and a pinned nh = 1 reports
    an estimate not below its true error either."""
    td = _reference_cases()[speed_kmh]
    for settings in (SolverSettings(histories=False), SolverSettings(harmonics=1, histories=False)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # N3 = 25 is short at 300 km/h (period part)
            r = solve(TRACK, Wheel(), speed_kmh / 3.6, settings)
        true = float(np.max(np.abs(r.energy - td) / td))
        assert true <= r.settings["truncation_error"] + r.settings["quadrature_error"] + TIME_DOMAIN_ACCURACY
