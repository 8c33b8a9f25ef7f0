"""The pipeline chooses sleeper harmonics like ``trackdeg solve`` (issue 14, item 2): nh is
calibrated once per group of alike sections (:mod:`trackdeg.network.harmonic_groups`), every
section is solved at its group's nh and checked, a section the group's nh does not serve is
refined, and the store keeps each evaluation's nh and raw error estimate."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
import sqlalchemy as sa

from trackdeg.errors import ConvergenceWarning
from trackdeg.network.harmonic_groups import (
    GroupHarmonics,
    checked_solve,
    harmonics_group_key,
    section_severity,
    worst_jobs,
)
from trackdeg.pipeline import jobs as run_jobs
from trackdeg.pipeline import orchestrator, steps
from trackdeg.pipeline.harmonics import calibrate_job
from trackdeg.pipeline.results import MappedNetwork
from trackdeg.store import evaluations
from trackdeg.testing.synthetic import write_network

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"
TOL = steps.PIPELINE_SOLVER_SETTINGS.tolerance


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, MappedNetwork]:
    """The sample network (30 evaluations) run serially into a fresh SQLite store."""
    base = tmp_path_factory.mktemp("sample")
    url = f"sqlite:///{base / 'store.db'}"
    orchestrator.evaluate_network(SAMPLE / "profile.csv", SAMPLE / "operations.csv", url, base / "out", jobs=1,
                                  recordings=False)
    return url, steps.load_and_map(SAMPLE / "profile.csv", SAMPLE / "operations.csv")


def test_calibration_picks_nh_per_group_on_its_worst_section(sample_run: tuple[str, MappedNetwork]) -> None:
    _, mapped = sample_run
    pairs = steps.pair_jobs(mapped.sections, mapped.network.operations)
    worst = worst_jobs(pairs)
    assert set(mapped.harmonics) == set(worst)  # one calibration per group, no more
    assert len(worst) < len(pairs)  # groups share calibrations
    for key, (section, traffic) in worst.items():
        members = [s for s, t in pairs if harmonics_group_key(s, t) == key]
        assert section_severity(section) == min(section_severity(s) for s in members)
        group = mapped.harmonics[key]
        assert group.harmonics >= 1
        assert group.truncation_estimate >= 0.0
        # the calibration is the automatic choice on the worst section (the solver's own)
        assert group == calibrate_job((section, traffic))
    for s, t, g in run_jobs.evaluation_jobs(mapped):
        assert g is mapped.harmonics[harmonics_group_key(s, t)]


def test_stored_evaluations_carry_nh_and_error_within_tolerance_or_flagged(
        sample_run: tuple[str, MappedNetwork]) -> None:
    url, mapped = sample_run
    jobs = {(s.key, t.name): g for s, t, g in run_jobs.evaluation_jobs(mapped)}
    frame = evaluations(url)
    assert len(frame) == len(jobs) == 30
    for row in frame.to_dict(orient="records"):
        group = jobs[(row["hotspot_key"], row["traffic"])]
        assert group is not None
        assert row["sleeper_harmonics"] >= group.harmonics  # the group's nh, or more where refined
        assert row["converged"] == (row["error_estimate"] <= TOL)  # within the tolerance, or flagged
        assert row["achieved_tolerance"] == pytest.approx(row["error_estimate"], rel=0, abs=0)
    assert frame["converged"].all()  # the sample network converges everywhere once checked


def test_hotspot_evaluations_view(sample_run: tuple[str, MappedNetwork]) -> None:
    url, _ = sample_run
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            view = conn.execute(sa.text(
                "SELECT hotspot_key, traffic, line_id, track, chainage_m, first_sleeper, last_sleeper, direction, "
                'speed_kmh, "rms_J", "mdd_J", converged, achieved_tolerance, error_estimate, sleeper_harmonics, '
                "run_id FROM hotspot_evaluations ORDER BY hotspot_key, traffic")).all()
    finally:
        engine.dispose()
    frame = evaluations(url)
    assert len(view) == len(frame) == 30
    for v, row in zip(view, frame.to_dict(orient="records"), strict=True):
        assert (v.hotspot_key, v.traffic, v.line_id, v.track, v.direction) == (
            row["hotspot_key"], row["traffic"], row["line_id"], row["track"], row["direction"])
        assert (v.rms_J, v.mdd_J, v.error_estimate, v.sleeper_harmonics, v.run_id) == (
            row["rms_J"], row["mdd_J"], row["error_estimate"], row["sleeper_harmonics"], row["run_id"])
        assert bool(v.converged) == row["converged"]
        assert v.first_sleeper <= v.last_sleeper


def test_a_group_nh_too_low_for_a_section_is_refined_for_that_section(
        sample_run: tuple[str, MappedNetwork]) -> None:
    _, mapped = sample_run
    # a section whose group needs three or more harmonics, handed a group of nh = 1 whose
    # measured pair estimate exceeds the tolerance (what a too-low calibration looks like)
    section, traffic, group = next(j for j in run_jobs.evaluation_jobs(mapped)
                                   if j[2] is not None and j[2].harmonics >= 3)
    assert group is not None
    too_low = GroupHarmonics(1, 2.0 * TOL)
    with pytest.warns(ConvergenceWarning, match="supplied by the caller"):  # the pinned pass fails its check
        out = checked_solve(section, traffic, steps.PIPELINE_SOLVER_SETTINGS, too_low)
    assert out.refined
    assert out.result.converged
    assert out.result.settings["sleeper_harmonics"] > 1
    evaluation = steps.evaluate_section(section, traffic, group=too_low)
    assert evaluation.converged
    assert evaluation.sleeper_harmonics == out.result.settings["sleeper_harmonics"]
    # the group's own nh passes the check: not refined, exactly one pass at the group's nh
    own = checked_solve(section, traffic, steps.PIPELINE_SOLVER_SETTINGS, group)
    assert not own.refined
    assert own.result.settings["sleeper_harmonics"] == group.harmonics
    assert own.result.settings["truncation_check"] == "supplied"


def test_serial_and_two_jobs_store_identical_rows(tmp_path: Path) -> None:
    net = write_network(tmp_path / "net", 1.0, 1)
    frames = []
    for jobs in (1, 2):
        url = f"sqlite:///{tmp_path / f'store{jobs}.db'}"
        orchestrator.evaluate_network(net["profile"], net["operations"], url, tmp_path / f"out{jobs}", jobs=jobs,
                                      recordings=False)
        frame = evaluations(url, with_profiles=True).drop(columns=["run_id", "evaluation_id", "hotspot_id"])
        frames.append(frame)
    serial, parallel = frames
    assert len(serial) == 10
    assert serial.to_dict(orient="records") == parallel.to_dict(orient="records")
    assert all(isinstance(v, int) and v >= 1 for v in serial["sleeper_harmonics"])
    assert all(math.isfinite(v) for v in serial["error_estimate"])


def test_group_harmonics_refuse_nonsense() -> None:
    from trackdeg.errors import ParameterError

    with pytest.raises(ParameterError, match="harmonics"):
        GroupHarmonics(0, 0.001)
    with pytest.raises(ParameterError, match="truncation_estimate"):
        GroupHarmonics(2, float("nan"))
    assert replace(GroupHarmonics(2, 0.001), harmonics=3).harmonics == 3


def test_a_process_calibrates_the_same_job_once(sample_run: tuple[str, MappedNetwork]) -> None:
    """The calibrations are kept by content (section, class, settings, solver version): a
    second run of the same network calibrates nothing, a changed section is calibrated anew,
    and what is reused equals a fresh calibration."""
    from dataclasses import replace

    from trackdeg.pipeline import harmonics as pipeline_harmonics

    _, mapped = sample_run
    pairs = steps.pair_jobs(mapped.sections, mapped.network.operations)
    calls: list[int] = []

    def counting_map(func, items):  # type: ignore[no-untyped-def]
        calls.append(len(items))
        return list(map(func, items))

    pipeline_harmonics.clear_calibrations()
    first = pipeline_harmonics.calibrate_harmonics(pairs, counting_map)
    again = pipeline_harmonics.calibrate_harmonics(pairs, counting_map)
    assert calls == [len(worst_jobs(pairs)), 0]
    assert again == first == mapped.harmonics
    # a re-surveyed stretch (new chainages, same physics) is the same calibration; another
    # sleeper spacing or speed is a new one
    section, traffic = next(iter(worst_jobs(pairs).values()))
    h = section.hotspot
    moved = replace(section, hotspot=replace(h, chainage=h.chainage + 1.0, chainage_end=h.chainage_end + 1.0))
    key = pipeline_harmonics.calibration_key
    assert key((moved, traffic)) == key((section, traffic))
    pipeline_harmonics.calibrate_harmonics([(moved, traffic)], counting_map)
    assert calls[-1] == 0
    faster = replace(traffic, speed=traffic.speed * 1.01)
    respaced = replace(section, track=replace(section.track, sleeper_spacing=section.track.sleeper_spacing * 1.01))
    assert len({key((section, traffic)), key((section, faster)), key((respaced, traffic))}) == 3
    pipeline_harmonics.calibrate_harmonics([(section, faster)], counting_map)
    assert calls[-1] == 1
