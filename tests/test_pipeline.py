"""The pipeline without Prefect (:func:`trackdeg.pipeline.orchestrator.evaluate_network` and the
steps of :mod:`trackdeg.pipeline.steps`): ranking, store and recordings agree, DD is Eq. (45),
caching keys are content keys, failures leave store and output alone, and a Dask cluster gives
the same ranking as local processes (:mod:`trackdeg.pipeline.executors`)."""

from __future__ import annotations

import json
import pickle
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.core import solve
from trackdeg.errors import ParameterError
from trackdeg.network.evaluation import Evaluation
from trackdeg.pipeline import executors, orchestrator, steps
from trackdeg.pipeline import jobs as run_jobs
from trackdeg.store import hotspots, runs
from trackdeg.testing.synthetic import write_network

# km and seed of the small synthetic network: 4 tracks, 4 sections, 10 evaluations (~1 s of solves)
SMALL_KM, SMALL_SEED = 1.0, 1


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_network(tmp_path_factory.mktemp("net"), SMALL_KM, SMALL_SEED)


@pytest.fixture(scope="module")
def local_run(network: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path, object]:
    """One uninterrupted run into a fresh SQLite store (reference for the other tests)."""
    base = tmp_path_factory.mktemp("local")
    url = f"sqlite:///{base / 'store.db'}"
    result = orchestrator.evaluate_network(network["profile"], network["operations"], url, base / "out", jobs=1)
    return url, base / "out", result


def ranking_of(url: str) -> list[tuple[str, int, float]]:
    """(hotspot key, rank, score) of the latest run, in rank order."""
    frame = hotspots(url)
    return list(zip(frame["hotspot_key"], frame["rank"].astype(int), frame["score_J_per_year"], strict=True))


def test_every_section_and_class_is_evaluated_and_ranked(network: dict[str, Path],
                                                         local_run: tuple[str, Path, object]) -> None:
    url, _, result = local_run
    mapped = steps.load_and_map(network["profile"], network["operations"])
    jobs = run_jobs.evaluation_jobs(mapped)
    assert result.n_evaluations == len(jobs) == 10
    assert result.n_sections == len(mapped.sections) == 4
    frame = hotspots(url)
    assert sorted(frame["hotspot_key"]) == sorted(s.key for s in mapped.sections)
    assert list(frame["rank"]) == list(range(1, len(frame) + 1))
    assert [r["hotspot"] for r in result.ranking] == list(frame["hotspot_key"])
    np.testing.assert_allclose([r["score_J_per_year"] for r in result.ranking], frame["score_J_per_year"], rtol=1e-12)
    assert runs(url)["n_evaluations"].tolist() == [10]


def test_hotspots_json_matches_the_run(local_run: tuple[str, Path, object]) -> None:
    url, _, result = local_run
    out = CliRunner().invoke(app, ["hotspots", "--db", url, "--json"])
    assert out.exit_code == 0, out.output
    records = json.loads(out.stdout)
    assert [r["hotspot_key"] for r in records] == [r["hotspot"] for r in result.ranking]
    for rec, mine in zip(records, result.ranking, strict=True):
        assert rec["score_J_per_year"] == pytest.approx(mine["score_J_per_year"], rel=1e-12)
        assert rec["worst_traffic"] == mine["worst_traffic"]


def test_recordings_are_written_and_match_the_store(local_run: tuple[str, Path, object]) -> None:
    from trackdeg.io.recordings import read_mcap

    url, out_dir, result = local_run
    assert result.recordings is not None
    stem = f"run-{result.run_id}-{result.run_key[:8]}"  # two stores into one folder: the run key tells them apart
    assert result.recordings.mcap == out_dir / f"{stem}.mcap"
    assert result.recordings.rrd.is_file()
    # nothing else: the staging folder (inside out_dir) is gone, nothing was staged beside it
    assert sorted(p.name for p in out_dir.iterdir()) == [f"{stem}.mcap", f"{stem}.rrd"]
    assert sorted(p.name for p in out_dir.parent.iterdir()) == ["out", "store.db"]
    messages = read_mcap(result.recordings.mcap)
    summary = messages["/run/summary"][0]
    assert summary["run_id"] == result.run_id
    frame = hotspots(url)
    ids = dict(zip(frame["hotspot_key"], frame["hotspot_id"], strict=True))
    # one dissipation channel per store hotspot id, with the store's MDD values
    from trackdeg.store import evaluations

    ev = evaluations(url)
    for key, hid in ids.items():
        msgs = messages[f"/hotspot/{hid}/dissipation"]
        stored = ev[ev["hotspot_key"] == key].set_index("traffic")["mdd_J"]
        assert {m["traffic"]: m["mdd_J"] for m in msgs} == pytest.approx(stored.to_dict(), rel=1e-12)


def test_evaluate_section_is_pure_and_picklable(network: dict[str, Path]) -> None:
    mapped = steps.load_and_map(network["profile"], network["operations"])
    section, traffic, _ = run_jobs.evaluation_jobs(mapped)[0]
    a = steps.evaluate_section(section, traffic)
    b = pickle.loads(pickle.dumps(steps.evaluate_section(*pickle.loads(pickle.dumps((section, traffic))))))
    assert replace(a, solve_s=0.0) == replace(b, solve_s=0.0)
    assert replace(a, solve_s=0.0) != replace(b, solve_s=0.0, energy_J=2 * a.energy_J)
    # compact, read-only arrays, also after a trip through pickle (worker processes, the cache)
    for out in (a, b):
        assert out.history_time_s.dtype == np.float64
        assert out.sleepers.dtype == np.int64
        assert not out.rail_displacement_m.flags.writeable
        assert not out.energy_J.flags.writeable
    n = section.track.n_supports
    assert len(a.energy_J) == len(a.sleepers) == len(a.chainage_m) == n
    # DD_i = E_{i+1} - E_i (Eq. 45) over the N - 1 neighbouring pairs of the period (no wrap-around):
    # the DD of the solver's own result of the same solve, and the MDD is its largest magnitude
    own = solve(section.track, traffic.wheel, traffic.speed, steps.PIPELINE_SOLVER_SETTINGS)
    assert a.dd_J.shape == own.dd.shape == (n - 1,)
    np.testing.assert_allclose(a.dd_J, own.dd, rtol=1e-12, atol=0)
    assert a.mdd_J == pytest.approx(abs(a.dd_J[a.mdd_index]), rel=1e-12)
    assert a.mdd_J == pytest.approx(np.max(np.abs(a.dd_J)), rel=1e-12)
    assert (a.mdd_sleeper, a.mdd_chainage_m) == (a.sleepers[a.mdd_index], a.chainage_m[a.mdd_index])
    # the degraded supports sit at their own sleeper numbers
    h = section.hotspot
    degraded = [a.sleepers[i] for i in section.track.degraded]
    assert sorted(degraded) == list(range(h.first_sleeper, h.last_sleeper + 1))


def test_dd_is_the_difference_to_the_next_support_on_a_known_profile() -> None:
    """Eq. (45) on a hand-made energy profile: DD_i = E_{i+1} - E_i, N - 1 values, no wrap-around."""
    energy = [1.0, 3.0, 2.5, 7.0, 6.0]
    e = Evaluation(section_key="L/1/up/10-12", line_id="L", track="1", direction="up", first_sleeper=10,
                   last_sleeper=12, traffic="ic", speed_kmh=100.0, unsprung_mass_kg=900.0, wheel_load_kN=100.0,
                   axles_per_day=50.0, rms_J=1.0, mdd_J=4.5, mdd_index=2, rms_dd_J=1.0, dd_degraded_J=0.0,
                   uniform_energy_J=1.0, converged=True, error_estimate=float("nan"),
                   sleepers=[8, 9, 10, 11, 12], chainage_m=[4.8, 5.4, 6.0, 6.6, 7.2], energy_J=energy,
                   contact_force_time_s=[], contact_force_N=[], history_time_s=[], rail_displacement_m=[],
                   sleeper_displacement_m=[], degraded_index=2)
    assert e.dd_J.tolist() == [2.0, -0.5, 4.5, -1.0]
    assert (e.mdd_sleeper, e.mdd_chainage_m) == (10, 6.0)
    assert e.achieved_tolerance == 0.0  # a non-finite error estimate is stored as 0
    with pytest.raises(ParameterError, match="differ in length"):
        replace(e, sleepers=[8, 9, 10, 11])


def test_stored_dd_profile_and_mdd_location_follow_eq45(network: dict[str, Path],
                                                       local_run: tuple[str, Path, object]) -> None:
    """The store's per-support profile of every evaluation: DD_i = E_{i+1} - E_i of its own E_i
    (N - 1 values), and the MDD sits at the largest |DD_i|, with that support's sleeper and chainage."""
    from trackdeg.store import evaluations

    url, _, _ = local_run
    stored = evaluations(url, with_profiles=True)
    assert len(stored) == 10
    for _, row in stored.iterrows():
        energy, dd = np.asarray(row["energy_J"], dtype=float), np.asarray(row["dd_J"], dtype=float)
        assert len(dd) == len(energy) - 1 == len(row["sleeper"]) - 1
        for i in range(len(dd)):
            assert dd[i] == pytest.approx(energy[i + 1] - energy[i], rel=1e-12, abs=1e-15)
        i = int(np.argmax(np.abs(dd)))
        assert row["mdd_index"] == i
        assert row["mdd_J"] == pytest.approx(abs(dd[i]), rel=1e-12)
        assert row["mdd_sleeper"] == row["sleeper"][i]
        assert row["mdd_chainage_m"] == pytest.approx(row["profile_chainage_m"][i], abs=1e-9)


def test_profiles_collected_in_the_mapping_pass_equal_a_pass_of_their_own(network: dict[str, Path]) -> None:
    mapped = steps.load_and_map(network["profile"], network["operations"])
    alone = steps.track_profiles(network["profile"], mapped.network.operations)
    assert mapped.profiles == alone
    # with a mapper: a first pass with placeholder lengths collects the calibration keys
    assert steps.load_and_map(network["profile"], network["operations"], mapper=map).profiles == alone
    assert set(alone) == {(s.line_id, s.track) for s in mapped.network.summaries}
    assert all(len(p.sleeper) == len(p.r) > 0 for p in alone.values())


def test_one_pass_mapping_gives_the_sections_of_a_second_pass(network: dict[str, Path]) -> None:
    """With a mapper, load_and_map builds the sections from the analyses its one pass kept; a
    second full pass over the files (as before) with the same calibrations gives the same ones."""
    from trackdeg.pipeline.mapping import map_network

    one = steps.load_and_map(network["profile"], network["operations"], mapper=map)
    two = map_network(network["profile"], network["operations"])  # the calibrations are cached now
    assert len(one.sections) == len(two.sections) > 0
    _, traffic, _ = run_jobs.evaluation_jobs(one)[0]
    for a, b in zip(one.sections, two.sections, strict=True):
        assert (a.key, a.direction, a.n1, a.n3) == (b.key, b.direction, b.n1, b.n3)
        assert steps.evaluation_cache_key(a, traffic) == steps.evaluation_cache_key(b, traffic)
    assert {(s.n1, s.n3) for s in one.sections} != {(2, 3)}  # not the first pass's placeholder lengths
    assert one.network.summaries == two.summaries
    assert one.network.warnings == two.warnings


def test_dask_batch_size_balances_and_bounds() -> None:
    assert executors.dask_batch_size(10, 2) == executors.DASK_BATCH_SIZE  # small runs: the floor
    assert executors.dask_batch_size(965, 2) == 31  # 32 tasks, 16 per worker
    assert executors.dask_batch_size(965, 1) == 61
    assert executors.dask_batch_size(100_000, 2) == executors.DASK_MAX_BATCH_SIZE
    per_worker = executors.DASK_TASKS_PER_WORKER
    floor, ceiling = executors.DASK_BATCH_SIZE, executors.DASK_MAX_BATCH_SIZE
    for n, w in [(965, 2), (9432, 4), (50, 8), (1, 1), (3000, 3)]:
        b = executors.dask_batch_size(n, w)
        assert floor <= b <= ceiling
        assert -(-n // b) <= per_worker * w or b == ceiling  # at most 16 tasks per worker...
        assert b == floor or -(-n // (b - 1)) > per_worker * w  # ...with the smallest batches that give it


def test_dask_mapper_keeps_the_order_over_uneven_batches() -> None:
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        items = [(i, -i) for i in range(11)]
        assert executors.dask_mapper(client, batch_size=3)(sum, items) == [0] * 11
        assert executors.dask_mapper(client, batch_size=4)(abs, range(-5, 6)) == [abs(i) for i in range(-5, 6)]
        assert executors.dask_mapper(client)(abs, []) == []
    with pytest.raises(ValueError, match="batch_size"):
        executors.dask_mapper("tcp://127.0.0.1:1", batch_size=0)


def test_cache_key_is_a_content_key(network: dict[str, Path]) -> None:
    mapped = steps.load_and_map(network["profile"], network["operations"])
    jobs = run_jobs.evaluation_jobs(mapped)
    keys = [steps.evaluation_cache_key(s, t, group=g) for s, t, g in jobs]
    assert len(set(keys)) == len(keys)
    again = steps.load_and_map(network["profile"], network["operations"])
    assert keys == [steps.evaluation_cache_key(s, t, group=g) for s, t, g in run_jobs.evaluation_jobs(again)]
    s, t, g = jobs[0]
    assert g is not None
    assert steps.evaluation_cache_key(s, replace(t, speed=t.speed * 1.01), group=g) != keys[0]
    assert steps.evaluation_cache_key(s, t, replace(steps.PIPELINE_SOLVER_SETTINGS, harmonics=2), g) != keys[0]
    # the job's group harmonics are part of the key: another nh or estimate is another result
    assert steps.evaluation_cache_key(s, t, group=replace(g, harmonics=g.harmonics + 1)) != keys[0]
    assert steps.evaluation_cache_key(s, t, group=replace(g, truncation_estimate=g.truncation_estimate / 2)) != keys[0]
    assert steps.evaluation_cache_key(s, t) != keys[0]  # automatic harmonics


def test_bad_input_leaves_store_and_output_untouched(network: dict[str, Path], tmp_path: Path) -> None:
    from trackdeg.errors import InputError

    url = f"sqlite:///{tmp_path / 'store.db'}"
    orchestrator.evaluate_network(network["profile"], network["operations"], url, tmp_path / "out", recordings=False)
    bad = tmp_path / "bad.csv"
    lines = Path(network["profile"]).read_text().splitlines()
    bad.write_text("\n".join([*lines[:50], "L001,1,notanumber,1.0,-3", *lines[50:]]) + "\n")
    before = (tmp_path / "store.db").read_bytes()
    with pytest.raises(InputError, match="row 51"):
        orchestrator.evaluate_network(bad, network["operations"], url, tmp_path / "out")
    assert (tmp_path / "store.db").read_bytes() == before
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "store.db"]


def test_a_failing_store_write_leaves_no_recordings(network: dict[str, Path], tmp_path: Path) -> None:
    from trackdeg.errors import StoreError

    unwritable = "sqlite:///" + str(tmp_path / "no" / "such" / "folder.db")
    with pytest.raises(StoreError):
        orchestrator.evaluate_network(network["profile"], network["operations"], unwritable, tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.slow
def test_too_short_section_is_lengthened_for_its_class(network: dict[str, Path]) -> None:
    """Sections mapped with N1 = 2, N3 = 3 are far too short at speed (§3.2); the evaluation
    lengthens them for the class it solves, and the outcome is converged with its own, longer
    sleeper list."""
    mapped = steps.load_and_map(network["profile"], network["operations"], n1=2, n3=3)
    jobs = run_jobs.evaluation_jobs(mapped)
    section, traffic, group = max(jobs, key=lambda j: j[1].speed)
    short = section.track.n_supports
    out = steps.evaluate_section(section, traffic, group=group)
    assert out.converged
    assert len(out.sleepers) > short
    degraded = [out.sleepers[i] for i in range(len(out.sleepers))
                if section.hotspot.first_sleeper <= out.sleepers[i] <= section.hotspot.last_sleeper]
    assert len(degraded) == section.hotspot.n_degraded


def test_local_pool_is_released_and_restarts() -> None:
    """The flow hands its worker processes back after the solves; the next run gets a new pool."""
    mapper = executors.local_mapper(2)
    assert mapper(abs, [-1, -2, -3]) == [1, 2, 3]
    pool = executors.current_local_pool()
    assert pool is not None
    executors.release_local_pool()
    assert executors.current_local_pool() is None
    assert mapper(abs, [-4, -5]) == [4, 5]
    assert executors.current_local_pool() is not None
    assert executors.current_local_pool() is not pool
    executors.release_local_pool()
