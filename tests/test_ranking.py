"""Ranking maths (:mod:`trackdeg.network.ranking`), checked against hand-computed scores."""

from __future__ import annotations

import pytest

from trackdeg.errors import ParameterError
from trackdeg.network.ranking import TrafficLoad, annual_energy, rank_hotspots


def _load(hotspot: str, traffic: str, mdd: float, axles: float, line: str = "A", rms: float = 0.0) -> TrafficLoad:
    return TrafficLoad(hotspot, line, "1", traffic, mdd_J=mdd, rms_dd_J=rms, axles_per_day=axles)


def test_score_is_sum_of_mdd_times_axles_per_year() -> None:
    scores = rank_hotspots(
        [
            # h1: 2 J x 1000/d x 365 + 1 J x 3000/d x 365 = 730 000 + 1 095 000 = 1 825 000 J/yr
            _load("h1", "freight", 2.0, 1000.0, rms=0.5),
            _load("h1", "passenger", 1.0, 3000.0, rms=0.25),
            # h2: 5 J x 500/d x 365 = 912 500 J/yr (the larger MDD, the smaller score)
            _load("h2", "freight", 5.0, 500.0, line="B", rms=1.0),
        ]
    )
    assert [s.hotspot for s in scores] == ["h1", "h2"]
    h1, h2 = scores
    assert h1.score_J_per_year == pytest.approx(1_825_000.0, rel=1e-15)
    assert h2.score_J_per_year == pytest.approx(912_500.0, rel=1e-15)
    # RMS score: 0.5 x 1000 x 365 + 0.25 x 3000 x 365 = 182 500 + 273 750
    assert h1.score_rms_J_per_year == pytest.approx(456_250.0, rel=1e-15)
    # the worst class is the largest yearly contribution, not the largest MDD per passage
    assert (h1.worst_traffic, h1.worst_mdd_J) == ("passenger", 1.0)
    assert (h1.rank, h1.rank_in_line, h1.rank_in_track) == (1, 1, 1)
    assert (h2.rank, h2.rank_in_line, h2.rank_in_track) == (2, 1, 1)


def test_ranks_within_line_and_ties() -> None:
    loads = [
        _load(f"h{i}", "x", mdd, 100.0, line=line)
        for i, (mdd, line) in enumerate([(1.0, "A"), (3.0, "B"), (2.0, "A"), (3.0, "A")])
    ]
    scores = rank_hotspots(loads)
    # h1 and h3 tie at 3 J: ordered by key; ranks stay 1..n
    assert [(s.hotspot, s.rank, s.rank_in_line) for s in scores] == [
        ("h1", 1, 1),
        ("h3", 2, 1),
        ("h2", 3, 2),
        ("h0", 4, 3),
    ]


def test_annual_energy_units() -> None:
    assert annual_energy(1.0, 1.0) == 365.0  # 1 J per passage, one passage a day


def test_duplicate_traffic_and_bad_numbers_raise() -> None:
    with pytest.raises(ParameterError, match="traffic class twice"):
        rank_hotspots([_load("h", "x", 1.0, 1.0), _load("h", "x", 2.0, 1.0)])
    with pytest.raises(ParameterError, match="axles_per_day"):
        _load("h", "x", 1.0, -1.0)
    with pytest.raises(ParameterError, match="mdd_J"):
        _load("h", "x", float("nan"), 1.0)
