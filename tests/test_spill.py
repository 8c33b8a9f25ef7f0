"""The spill (:mod:`trackdeg.pipeline.spill`): a run's big sequences on disk, and the consumers
that stream them (store writer, recording writers, the orchestrator's pieces)."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from trackdeg.io import recordings as rec
from trackdeg.pipeline import jobs as run_jobs
from trackdeg.pipeline import orchestrator, steps
from trackdeg.pipeline.spill import Spill, SpilledMapping, SpillFolder

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data" / "sample"


def test_spill_is_a_sequence_that_reads_back_what_was_appended(tmp_path: Path) -> None:
    items = [{"i": i, "a": np.arange(i, dtype=float)} for i in range(50)]
    s: Spill[dict] = Spill(tmp_path, "t")
    s.extend(items[:30])
    first = [x["i"] for x in s]  # reading while the writer is open: what was appended so far
    s.extend(items[30:])
    assert first == list(range(30))
    assert len(s) == 50
    assert [x["i"] for x in s] == list(range(50))
    assert [x["i"] for x in s] == list(range(50))  # iterable again
    assert s[7]["i"] == 7
    assert s[-1]["i"] == 49
    np.testing.assert_array_equal(s[12]["a"], np.arange(12.0))
    assert [x["i"] for x in s[3:9:2]] == [3, 5, 7]
    with pytest.raises(IndexError):
        s[50]
    again = pickle.loads(pickle.dumps(s))  # a task in the same process gets the path and offsets
    assert [x["i"] for x in again] == list(range(50))
    assert list(Spill(tmp_path, "empty")) == []


def test_spilled_mapping_keeps_order_and_refuses_a_second_value(tmp_path: Path) -> None:
    m: SpilledMapping[tuple[str, str], int] = SpilledMapping(tmp_path, "m")
    for k, v in ((("L2", "1"), 2), (("L1", "1"), 1), (("L1", "2"), 3)):
        m[k] = v
    assert list(m) == [("L2", "1"), ("L1", "1"), ("L1", "2")]
    assert list(m.values()) == [2, 1, 3]
    assert m[("L1", "1")] == 1
    assert m.get(("X", "1")) is None
    assert len(m.values()) == 3
    assert m.values()[2] == 3
    with pytest.raises(KeyError):
        m[("L1", "1")] = 9


def test_spill_folder_is_removed_whatever_happens(tmp_path: Path) -> None:
    with SpillFolder(tmp_path) as folder:
        s = folder.spill("x", range(3))
        assert s.path.exists()
    assert not folder.path.exists()
    failing = SpillFolder(tmp_path)

    def fail_inside() -> None:
        with failing:
            failing.spill("y", range(3))
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        fail_inside()
    assert not failing.path.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 1 km synthetic network (a few evaluations: the runs below are cheap)."""
    from trackdeg.testing.synthetic import write_network

    folder = tmp_path_factory.mktemp("net")
    write_network(folder, 1.0, seed=1)  # 10 evaluations, ~10 s (seed 5: ~40 s of harmonic calibration)
    return {"profile": folder / "profile.csv", "operations": folder / "operations.csv"}


@pytest.fixture(scope="module")
def runs(network: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The network run twice: in pieces of 3 jobs (the steps spied on) and in one piece."""
    tmp = tmp_path_factory.mktemp("runs")
    seen: dict[str, object] = {"pieces": []}
    real_rank, real_record, real_pieces = steps.rank_run, steps.record_run, run_jobs.job_pieces

    def rank_spy(inputs: steps.StoreInputs) -> list:
        seen.update(hotspots=inputs.hotspots, tracks=inputs.tracks, evaluations=inputs.evaluations)
        return real_rank(inputs)

    def record_spy(mapped, evaluations, inputs, ranking, outcome, out_dir, db_url):  # type: ignore[no-untyped-def]
        ids = steps.store_hotspot_ids(db_url, outcome.run_id)
        summary, tracks, _ = steps.run_records(mapped, evaluations, inputs, ranking, run_id=outcome.run_id,
                                               run_key=outcome.run_key, hotspot_ids=ids)
        seen.update(folder=Path(evaluations.path).parent, summary=summary, track_records=list(tracks),
                    evaluation_list=list(evaluations), ids=ids)
        return real_record(mapped, evaluations, inputs, ranking, outcome, out_dir, db_url)

    def small_pieces(jobs, size=None):  # type: ignore[no-untyped-def]
        for piece in real_pieces(jobs, 3):
            seen["pieces"].append(len(piece))  # type: ignore[attr-defined]
            yield piece

    spills = tmp / "spills"
    spills.mkdir()
    mp = pytest.MonkeyPatch()
    mp.setattr(steps, "rank_run", rank_spy)
    mp.setattr(steps, "record_run", record_spy)
    mp.setattr(run_jobs, "job_pieces", small_pieces)
    try:
        cut = orchestrator.evaluate_network(network["profile"], network["operations"], f"sqlite:///{tmp / 'cut.db'}",
                                            tmp / "out", runner=orchestrator.local_runner(), spill_parent=spills)
    finally:
        mp.undo()
    whole = orchestrator.evaluate_network(network["profile"], network["operations"], f"sqlite:///{tmp / 'whole.db'}",
                                          tmp / "out2", recordings=False)
    return {"seen": seen, "cut": cut, "whole": whole, "tmp": tmp, "spills": spills}


def test_a_run_spills_into_its_folder_and_leaves_nothing(runs: dict, network: dict[str, Path]) -> None:
    """The run's sections, profiles, evaluations and store inputs are spilled (not lists) and
    the folder is gone afterwards; a run that fails on bad input removes it too."""
    seen, spills = runs["seen"], runs["spills"]
    assert all(isinstance(seen[k], Spill) for k in ("hotspots", "tracks", "evaluations"))
    assert len(seen["evaluations"]) == runs["cut"].n_evaluations >= 4
    assert seen["folder"].parent == spills
    assert list(spills.iterdir()) == []
    bad = runs["tmp"] / "bad.csv"
    bad.write_text(network["profile"].read_text().replace("\n", "\nL001,1,x,1.0,60\n", 1))
    with pytest.raises(Exception, match="bad.csv"):
        orchestrator.evaluate_network(bad, network["operations"], f"sqlite:///{runs['tmp'] / 'b.db'}",
                                      runs["tmp"] / "out3", spill_parent=spills)
    assert list(spills.iterdir()) == []


def test_a_run_in_pieces_stores_what_one_piece_stores(runs: dict) -> None:
    """Solving in pieces of 3 jobs stores exactly what one piece of every job stores."""
    import pandas as pd
    import sqlalchemy

    def read_table(url: str, table: str) -> pd.DataFrame:
        engine = sqlalchemy.create_engine(url)
        try:
            frame = pd.read_sql_table(table, engine)
        finally:
            engine.dispose()
        return frame.drop(columns=[c for c in frame.columns if c.endswith("_at")])

    cut, whole, tmp = runs["cut"], runs["whole"], runs["tmp"]
    n = cut.n_evaluations
    assert runs["seen"]["pieces"] == [3] * (n // 3) + ([n % 3] if n % 3 else [])
    assert cut.run_key == whole.run_key
    assert cut.ranking == whole.ranking
    for table in ("tracks", "hotspots", "evaluations", "evaluation_profiles", "rankings"):
        a = read_table(f"sqlite:///{tmp / 'whole.db'}", table)
        b = read_table(f"sqlite:///{tmp / 'cut.db'}", table)
        assert a.equals(b), table


def test_writers_stream_a_spill_as_they_write_a_list(runs: dict, tmp_path: Path) -> None:
    """The recordings of the spilled run equal those written from the same evaluations in a
    list, also where one hotspot's evaluations are not consecutive (read back by position)."""
    seen = runs["seen"]
    evals, ids, summary, tracks = seen["evaluation_list"], seen["ids"], seen["summary"], seen["track_records"]
    shuffled = evals[1::2] + evals[0::2]  # every hotspot's classes split apart
    spilled: Spill = Spill(tmp_path, "evals")
    spilled.extend(shuffled)
    for name, seq in (("list", shuffled), ("spill", spilled), ("ordered", evals)):
        (tmp_path / name).mkdir()
        m, r = rec.recording_paths(tmp_path / name, 1)
        rec.write_mcap(m, summary, tracks, seq, ids)
        rec.write_rrd(r, summary, tracks, seq, ids)
    a, b = rec.read_mcap(tmp_path / "list" / "run-1.mcap"), rec.read_mcap(tmp_path / "spill" / "run-1.mcap")
    assert a == b
    stored = rec.read_mcap(runs["cut"].recordings.mcap)
    ordered = rec.read_mcap(tmp_path / "ordered" / "run-1.mcap")
    for topic in stored.keys() - {"/run/summary"}:
        assert ordered[topic] == stored[topic], topic  # the run's own file: the same messages
    ra, rb = rec.read_rrd(tmp_path / "list" / "run-1.rrd"), rec.read_rrd(tmp_path / "spill" / "run-1.rrd")
    assert ra.entity_paths == rb.entity_paths
    assert ra.entity_paths == rec.read_rrd(runs["cut"].recordings.rrd).entity_paths


def test_a_killed_runs_folder_is_removed_by_the_next_run_and_a_live_one_is_not(tmp_path: Path) -> None:
    import subprocess
    import sys

    from trackdeg.pipeline.outdir import origin
    from trackdeg.pipeline.spill import FOLDER_PREFIX, remove_stale_folders

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True).stdout.strip()
    killed = tmp_path / f"{FOLDER_PREFIX}{origin()}-{dead}-abc123"
    elsewhere = tmp_path / f"{FOLDER_PREFIX}otherhost.1-{dead}-abc123"
    mine = tmp_path / f"{FOLDER_PREFIX}{origin()}-{os.getpid()}-abc123"
    for folder in (killed, elsewhere, mine):
        (folder / "x").mkdir(parents=True)
    assert remove_stale_folders(tmp_path) == [killed]
    assert not killed.exists()
    assert elsewhere.exists()
    assert mine.exists()
    with SpillFolder(tmp_path) as folder:  # a new folder cleans up first, and names itself
        assert folder.path.name.startswith(f"{FOLDER_PREFIX}{origin()}-{os.getpid()}-")


def test_an_unpickled_spill_is_a_read_only_copy(tmp_path: Path) -> None:
    s: Spill[int] = Spill(tmp_path, "t")
    s.extend(range(3))
    copy = pickle.loads(pickle.dumps(s))
    s.append(3)
    assert list(copy) == [0, 1, 2]  # its own offsets, not the original's list
    with pytest.raises(TypeError, match="read-only"):
        copy.append(9)


def test_the_folder_goes_even_where_a_spill_cannot_be_closed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = SpillFolder(tmp_path)
    s = folder.spill("x", range(3))

    def full_disk() -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(s, "close", full_disk)
    folder.remove()
    assert not folder.path.exists()
