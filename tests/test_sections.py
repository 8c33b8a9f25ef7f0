"""Profile -> hotspots -> sections: baseline, detection, idealised/measured modes, mirroring, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.core.params import BALLAST_DAMPING_RATIO, Support, hotspot_track, rail_profile
from trackdeg.errors import InputError, SectionError
from trackdeg.network.sections import (
    analyse_track,
    build_sections,
    detect_hotspots,
    nominal_support,
    rolling_median_baseline,
    stiffness_ratios,
)
from trackdeg.network.types import TrackOperations, TrackProfile, TrafficClass
from trackdeg.pipeline.mapping import map_network
from trackdeg.testing.synthetic import write_network


def make_profile(k_mn: np.ndarray, sleeper: np.ndarray | None = None, **optional: np.ndarray) -> TrackProfile:
    n = len(k_mn)
    sleeper = np.arange(1, n + 1) if sleeper is None else sleeper
    nan = np.full(n, np.nan)
    return TrackProfile(
        "A", "1", np.asarray(sleeper, dtype=np.int64), 0.6 * (sleeper - sleeper[0]),
        np.asarray(k_mn, dtype=float) * 1e6,  # MN/m -> N/m
        optional.get("ballast_damping", nan), optional.get("pad_stiffness", nan),
        optional.get("sleeper_mass", nan), np.arange(2, n + 2),
    )


def dip(n: int = 200, at: int = 100, r: tuple[float, ...] = (0.4, 0.3), k: float = 50.0) -> np.ndarray:
    values = np.full(n, k)
    values[at:at + len(r)] *= np.array(r)
    return values


# -- baseline and detection ----------------------------------------------------------------
def test_baseline_ignores_a_hotspot_and_keeps_a_step() -> None:
    k = dip()
    assert np.array_equal(rolling_median_baseline(k, 25), np.full(200, 50.0))
    step = np.r_[np.full(100, 30.0), np.full(100, 90.0)]
    base = rolling_median_baseline(step, 25)
    assert np.array_equal(base, step)  # a median does not smear a step of the subgrade
    with pytest.raises(SectionError):
        rolling_median_baseline(k, 0)


def test_detection_runs_threshold_and_merge_gap() -> None:
    r = np.ones(40)
    r[5] = 0.7
    r[10:12] = 0.2
    r[15] = 0.5  # 3 sleepers after the previous: merges (gap <= 3)
    r[25] = 0.6
    r[30] = 0.6  # 4 sleepers after: separate
    assert detect_hotspots(r) == [(5, 6), (10, 16), (25, 26), (30, 31)]
    assert detect_hotspots(r, merge_gap=0) == [(5, 6), (10, 12), (15, 16), (25, 26), (30, 31)]
    assert detect_hotspots(r, threshold=0.55) == [(10, 16)]
    assert detect_hotspots(np.ones(5)) == []
    with pytest.raises(SectionError):
        detect_hotspots(r, threshold=1.5)


def test_analyse_track_finds_the_hotspot_with_its_ratios() -> None:
    analysis = analyse_track(make_profile(dip(r=(0.4, 0.3, 0.45))))
    (h,) = analysis.hotspots
    assert (h.first_sleeper, h.last_sleeper, h.n_degraded) == (101, 103, 3)
    assert h.r == pytest.approx((0.4, 0.3, 0.45))
    assert h.baseline == 50e6
    assert h.rows == (102, 103, 104)
    s = analysis.summary()
    assert s.n_sleepers == 200
    assert s.share_degraded == pytest.approx(3 / 200)
    assert s.length == pytest.approx(199 * 0.6)
    assert s.mean_stiffness == pytest.approx(dip(r=(0.4, 0.3, 0.45)).mean() * 1e6)
    assert stiffness_ratios(np.array([10.0]), np.array([40.0]))[0] == 0.25


def test_hotspots_do_not_span_a_numbering_gap() -> None:
    k = dip(r=(0.3, 0.3))
    sleeper = np.r_[np.arange(1, 102), np.arange(150, 249)]  # gap after index 100
    analysis = analyse_track(make_profile(k, sleeper))
    assert [(h.start, h.stop) for h in analysis.hotspots] == [(100, 101), (101, 102)]
    assert analysis.summary().n_runs == 2


# -- sections ------------------------------------------------------------------------------
def test_idealised_section_is_the_paper_period() -> None:
    ratios = (0.4, 0.3, 0.45)
    analysis = analyse_track(make_profile(dip(r=ratios)))
    (sec,) = build_sections(analysis, analysis.hotspots[0], n1=7, n3=25)
    nominal = Support(200e6, 30e3, 142.5, 50e6, 50e6 * BALLAST_DAMPING_RATIO)
    expected = hotspot_track(rail_profile("54E1"), nominal, ratios, 7, 25, 0.6)
    assert sec.track.n_supports == 35
    assert sec.track.degraded == (7, 8, 9)
    assert sec.track.reference == nominal
    for got, want in zip(sec.track.supports, expected.supports, strict=True):
        assert got.ballast_stiffness == pytest.approx(want.ballast_stiffness, rel=1e-12)
        assert got.ballast_damping == pytest.approx(want.ballast_damping, rel=1e-12)
    d = sec.to_dict()
    for key in ("line_id", "track", "first_sleeper", "last_sleeper", "n_degraded", "r", "n1",
                "n3", "chainage_m", "baseline_MN_per_m"):
        assert key in d
    assert d["baseline_MN_per_m"] == 50.0
    assert d["n1"] == 7


def test_measured_section_uses_the_neighbours_real_stiffness() -> None:
    k = dip(r=(0.4, 0.3))
    k[95] = 40.0  # a softer (r = 0.8, not degraded) neighbour upstream, inside N1
    analysis = analyse_track(make_profile(k))
    (hot,) = analysis.hotspots
    (ideal,) = build_sections(analysis, hot, mode="idealised", n1=7, n3=10)
    (meas,) = build_sections(analysis, hot, mode="measured", n1=7, n3=10)
    assert meas.track.support_array("ballast_stiffness").tolist() == (k[93:112] * 1e6).tolist()
    assert ideal.track.supports[2].ballast_stiffness == 50e6
    assert meas.track.supports[2].ballast_stiffness == 40e6
    assert ideal.track.supports[7:9] == meas.track.supports[7:9]
    assert meas.track.reference == ideal.track.reference


def test_measured_section_fills_beyond_the_track_end() -> None:
    analysis = analyse_track(make_profile(dip(n=60, at=3, r=(0.3,))))
    (sec,) = build_sections(analysis, analysis.hotspots[0], mode="measured", n1=7, n3=5)
    assert sec.n_filled == 4  # sleepers -3..-1 do not exist
    assert sec.track.n_supports == 13


def mirrored(p: TrackProfile) -> TrackProfile:
    return TrackProfile(p.line_id, p.track, p.sleeper[::-1].max() + 1 - p.sleeper[::-1],
                        p.chainage[-1] - p.chainage[::-1], p.ballast_stiffness[::-1],
                        p.ballast_damping[::-1], p.pad_stiffness[::-1], p.sleeper_mass[::-1],
                        p.row[::-1])


@pytest.mark.parametrize("mode", ["idealised", "measured"])
def test_down_is_the_mirror_of_up(mode: str) -> None:
    rng = np.random.default_rng(3)
    k = 50.0 * np.exp(0.1 * rng.standard_normal(300))
    k[140:143] *= np.array([0.2, 0.5, 0.35])  # an asymmetric hotspot
    p = make_profile(k)
    a, m = analyse_track(p), analyse_track(mirrored(p))
    (down,) = build_sections(a, a.hotspots[0], mode=mode, direction="down", n1=7, n3=25)
    (up_m,) = build_sections(m, m.hotspots[0], mode=mode, direction="up", n1=7, n3=25)
    assert down.track.supports == up_m.track.supports
    assert down.track.degraded == up_m.track.degraded
    (up,) = build_sections(a, a.hotspots[0], mode=mode, direction="up", n1=7, n3=25)
    assert up.track.supports != down.track.supports  # the hotspot is not symmetric
    assert [s.direction for s in build_sections(a, a.hotspots[0], direction="both", n1=1, n3=1)] == ["up", "down"]


def test_lengths_callable_gets_travel_order_ratios_and_the_traffic() -> None:
    analysis = analyse_track(make_profile(dip(r=(0.2, 0.6))))
    calls = []

    def lengths(ratios, speed, wheel, rail, nominal, spacing):  # noqa: ANN001, ANN202
        calls.append((ratios, speed, wheel.unsprung_mass, rail.name, nominal.ballast_stiffness, spacing))
        return 3, 4

    ops = TrackOperations("A", "1", (TrafficClass("fr", 80 / 3.6, 1200, 110e3, 1),
                                     TrafficClass("hs", 300 / 3.6, 900, 85e3, 1)),
                          rail=rail_profile("60E1"), sleeper_spacing=0.6)
    up, down = build_sections(analysis, analysis.hotspots[0], direction="both", lengths=lengths,
                              operations=ops)
    assert (up.n1, up.n3, up.track.n_supports, up.traffic) == (3, 4, 9, "hs")
    assert calls[0][0] == pytest.approx([0.2, 0.6])
    assert calls[1][0] == pytest.approx([0.6, 0.2])  # down: mirrored
    assert calls[0][1:] == (300 / 3.6, 900, "60E1", 50e6, 0.6)
    assert up.to_dict()["speed_kmh"] == 300.0


def test_support_parameters_per_sleeper_then_track_then_table1() -> None:
    k = dip(r=(0.3,))
    pad = np.full(200, np.nan)
    pad[100] = 120.0e6
    damp = np.full(200, np.nan)
    damp[100] = 40e3
    analysis = analyse_track(make_profile(k, pad_stiffness=pad, ballast_damping=damp))
    ops = TrackOperations("A", "1", (TrafficClass("ic", 40.0, 900, 85e3, 1),), pad_stiffness=180e6,
                          sleeper_mass=160.0)
    (sec,) = build_sections(analysis, analysis.hotspots[0], n1=2, n3=2, operations=ops)
    hot = sec.track.supports[2]
    assert (hot.pad_stiffness, hot.ballast_damping, hot.sleeper_mass) == (120e6, 40e3, 160.0)
    assert sec.track.supports[0].pad_stiffness == 120e6  # median of the given per-sleeper values
    plain = analyse_track(make_profile(k))
    nom = nominal_support(plain.profile, plain.hotspots[0], ops)
    assert (nom.pad_stiffness, nom.sleeper_mass) == (180e6, 160.0)
    nom = nominal_support(plain.profile, plain.hotspots[0])
    assert (nom.pad_stiffness, nom.pad_damping, nom.sleeper_mass) == (200e6, 30e3, 142.5)


def test_section_argument_errors() -> None:
    analysis = analyse_track(make_profile(dip()))
    hot = analysis.hotspots[0]
    with pytest.raises(SectionError, match="unknown mode"):
        build_sections(analysis, hot, mode="global", n1=1, n3=1)
    with pytest.raises(SectionError, match="unknown direction"):
        build_sections(analysis, hot, direction="left", n1=1, n3=1)
    with pytest.raises(SectionError, match="both n1 and n3"):
        build_sections(analysis, hot, n1=1)
    with pytest.raises(SectionError, match=">= 0"):
        build_sections(analysis, hot, n1=-1, n3=1)


# -- network and CLI -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_network(tmp_path_factory.mktemp("net"), km=6.0, seed=11)


def test_map_network_directions_and_traffic(network: dict[str, Path]) -> None:
    result = map_network(network["profile"], network["operations"], n1=7, n3=25)
    dirs = {(s.hotspot.line_id, s.hotspot.track, s.direction) for s in result.sections}
    for (line, trk), ops in result.operations.items():
        have = {d for ll, t, d in dirs if (ll, t) == (line, trk)}
        assert have <= ({"up", "down"} if ops.direction == "both" else {ops.direction})
    assert all(s.traffic == result.operations[(s.hotspot.line_id, s.hotspot.track)].fastest().name
               for s in result.sections)
    assert len(result.summaries) == len(result.operations)


runner = CliRunner()


def test_cli_sections_json(network: dict[str, Path]) -> None:
    res = runner.invoke(app, ["sections", str(network["profile"]), str(network["operations"]),
                              "--json", "--n1", "7", "--n3", "25", "--mode", "measured"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data
    assert {"line_id", "track", "first_sleeper", "last_sleeper", "n_degraded", "r", "n1", "n3",
            "chainage_m", "baseline_MN_per_m"} <= set(data[0])
    assert all(len(d["r"]) == d["n_degraded"] for d in data)
    res = runner.invoke(app, ["sections", str(network["profile"]), str(network["operations"]),
                              "--n1", "7", "--n3", "25"])
    assert res.exit_code == 0
    assert "sections (idealised)" in res.stdout


def test_cli_sections_bad_input_exit_2(tmp_path: Path, network: dict[str, Path]) -> None:
    text = network["profile"].read_text(encoding="utf-8").splitlines(keepends=True)
    text[5] = text[5].rsplit(",", 1)[0] + ",-3\n"
    bad = tmp_path / "bad.csv"
    bad.write_text("".join(text), encoding="utf-8")
    ops = tmp_path / "ops.csv"
    ops.write_text(network["operations"].read_text(encoding="utf-8").replace(",300.0,", ",450.0,"),
                   encoding="utf-8")
    res = runner.invoke(app, ["sections", str(bad), str(ops), "--json", "--n1", "7", "--n3", "25"])
    assert res.exit_code == 2
    assert res.stdout == ""  # nothing written
    assert "bad.csv, row 6, column 'support_stiffness_MN_per_m'" in res.stderr
    assert "ops.csv, row" in res.stderr
    assert "speed_kmh" in res.stderr
    with pytest.raises(InputError):
        map_network(bad, network["operations"], n1=1, n3=1)
    res = runner.invoke(app, ["sections", str(tmp_path / "none.csv"), str(ops)])
    assert res.exit_code == 2


def test_cli_synth(tmp_path: Path) -> None:
    res = runner.invoke(app, ["synth", str(tmp_path / "s"), "--km", "2", "--seed", "4"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["operations.csv", "profile.csv", "truth.json"]
    assert runner.invoke(app, ["synth", str(tmp_path / "t"), "--km", "0"]).exit_code == 2


def test_default_lengths_from_the_solver_calibration() -> None:
    pytest.importorskip("trackdeg.network.lengths")
    analysis = analyse_track(make_profile(dip(r=(0.3,))))
    slow = TrackOperations("A", "1", (TrafficClass("fr", 80 / 3.6, 1200, 110e3, 1),))
    fast = TrackOperations("A", "1", (TrafficClass("hs", 300 / 3.6, 900, 85e3, 1),))
    (s80,) = build_sections(analysis, analysis.hotspots[0], operations=slow)
    (s300,) = build_sections(analysis, analysis.hotspots[0], operations=fast)
    assert s80.n1 >= 1
    assert s300.n3 > s80.n3  # the downstream wake lengthens with speed (§3.2 in [1])
    assert s300.track.n_supports == s300.n1 + 1 + s300.n3


def test_summary_and_section_keys_for_the_store() -> None:
    analysis = analyse_track(make_profile(dip(r=(0.3,))))
    summary = analysis.summary().to_dict()
    assert {"line_id", "track", "length_m", "n_sleepers", "stiffness_mean_MN_per_m",
            "stiffness_cov", "share_degraded"} <= set(summary)
    up, down = build_sections(analysis, analysis.hotspots[0], direction="both", n1=2, n3=3)
    assert (up.key, down.key) == ("A/1/101-101/up", "A/1/101-101/down")


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.floats(0.0, 1.5), min_size=1, max_size=60), st.integers(0, 5))
def test_detection_invariants(r: list[float], gap: int) -> None:
    """Every degraded sleeper lies in exactly one hotspot; hotspots start and end degraded and
    are more than ``gap`` sleepers apart."""
    ratios = np.array(r)
    spans = detect_hotspots(ratios, 0.75, gap)
    covered = np.zeros(len(r), dtype=int)
    for a, b in spans:
        covered[a:b] += 1
        assert ratios[a] < 0.75
        assert ratios[b - 1] < 0.75
    assert np.array_equal(covered[ratios < 0.75], np.ones(int((ratios < 0.75).sum()), dtype=int))
    assert covered.max(initial=0) <= 1
    assert all(b2 - a1 > gap for (_, a1), (b2, _) in zip(spans[:-1], spans[1:], strict=True))
