"""Recordings that land anywhere (issue 13, item 1): ``--out`` on its own file system (a tmpfs
mount where the tests run as root, else a folder on ``/dev/shm``), staging inside ``--out``,
stale staging folders of killed runs removed by the next run, recording names that carry the
run key, and a bad ``--out`` or store refused with exit code 2 before any work."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.errors import OutputDirError
from trackdeg.pipeline import orchestrator, outdir, steps
from trackdeg.store import runs
from trackdeg.testing.synthetic import write_network

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
SMALL_KM, SMALL_SEED = 1.0, 1  # 4 sections, 10 evaluations
IS_ROOT = os.geteuid() == 0


def mounted(path: Path, *options: str) -> bool:
    """Mount a fresh tmpfs at ``path`` (root only); True if it is mounted."""
    args = ["mount", "-t", "tmpfs", *(["-o", ",".join(options)] if options else []), "tmpfs", str(path)]
    return subprocess.run(args, capture_output=True, check=False).returncode == 0


def unmount(path: Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


@pytest.fixture
def separate_fs(tmp_path: Path) -> Iterator[Path]:
    """An empty folder on another file system than ``tmp_path``: a tmpfs mounted for the test
    (root, as in CI), else a fresh folder on /dev/shm (a tmpfs on Linux)."""
    if IS_ROOT:
        mount = tmp_path / "mnt"
        mount.mkdir()
        if mounted(mount):
            try:
                yield mount
            finally:
                unmount(mount)
            return
    shm = Path("/dev/shm")
    if not shm.is_dir() or not os.access(shm, os.W_OK):
        pytest.skip("needs root (mount -t tmpfs) or a writable /dev/shm")
    folder = Path(tempfile.mkdtemp(prefix="trackdeg-out-", dir=shm))
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_network(tmp_path_factory.mktemp("net"), SMALL_KM, SMALL_SEED)


def test_recordings_land_on_a_separate_file_system(separate_fs: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The issue's reproduction: ``trackdeg run --no-prefect`` of the sample with ``--out`` on its
    own file system exits 0 with both recordings there; the staging folder was inside ``--out``
    (same device), never beside it (the old layout's rename failed there with EXDEV)."""
    assert separate_fs.stat().st_dev != tmp_path.stat().st_dev, "the output folder must be its own file system"
    staged: list[Path] = []
    make = outdir.make_staging_dir

    def spy(out_dir: str | os.PathLike[str], run_key: str) -> Path:
        folder = make(out_dir, run_key)
        staged.append(folder)
        return folder

    monkeypatch.setattr(outdir, "make_staging_dir", spy)
    url = f"sqlite:///{tmp_path / 'm.db'}"
    out = CliRunner().invoke(app, ["run", "--no-prefect", str(SAMPLE / "profile.csv"), str(SAMPLE / "operations.csv"),
                                   "--db", url, "--out", str(separate_fs)])
    assert out.exit_code == 0, out.output
    stored = runs(url)
    run_id, key = int(stored["run_id"].iloc[0]), str(stored["run_key"].iloc[0])
    stem = f"run-{run_id}-{key[:8]}"
    assert sorted(p.name for p in separate_fs.iterdir()) == [f"{stem}.mcap", f"{stem}.rrd"]
    assert f"mcap: {separate_fs / stem}.mcap" in out.stdout
    assert f"rrd:  {separate_fs / stem}.rrd" in out.stdout
    assert len(staged) == 1
    assert staged[0].parent == separate_fs
    assert staged[0].name.startswith(f".staging-{key[:16]}-")
    assert not staged[0].exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != separate_fs.name) == ["m.db"]


def test_two_stores_into_one_out_dir_do_not_overwrite_each_other(network: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "shared"
    a = orchestrator.evaluate_network(network["profile"], network["operations"], f"sqlite:///{tmp_path / 'a.db'}", out,
                                      label="a")
    # the same run id (1) in a second store, for a different network: different run key
    other = write_network(tmp_path / "net2", SMALL_KM, SMALL_SEED + 1)
    b = orchestrator.evaluate_network(other["profile"], other["operations"], f"sqlite:///{tmp_path / 'b.db'}", out,
                                      label="b")
    assert a.run_id == b.run_id == 1
    assert a.run_key != b.run_key
    assert a.recordings is not None
    assert b.recordings is not None
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([a.recordings.mcap.name, a.recordings.rrd.name, b.recordings.mcap.name,
                            b.recordings.rrd.name])
    assert all(n.startswith("run-1-") for n in names)


# Runs the plain pipeline in a fresh interpreter with a Rerun writer that blocks once it has
# written part of its file, so that the test can SIGKILL it in the middle of the recordings.
KILLED_SCRIPT = """
import sys, time
from pathlib import Path
from trackdeg.io import recordings as rec
from trackdeg.pipeline import orchestrator
profile, operations, db, out, marker = sys.argv[1:6]

def slow_rrd(path, *args, **kwargs):
    Path(path).write_bytes(b"partial")          # a half-made file in the staging folder
    Path(marker).write_text(str(Path(path).parent))
    time.sleep(600)

rec.write_rrd_parts = slow_rrd  # what the pipeline calls (a recording in one or more files)
orchestrator.evaluate_network(profile, operations, db, out, jobs=1)
"""


def test_sigkill_during_recordings_leaves_nothing_a_later_run_does_not_clean(
        network: dict[str, Path], separate_fs: Path, tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'store.db'}"
    marker = tmp_path / "staging.txt"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-c", KILLED_SCRIPT, str(network["profile"]), str(network["operations"]),
                             url, str(separate_fs), str(marker)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while not marker.exists():
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            assert time.monotonic() < deadline, "the run did not reach its recordings within 180 s"
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        if proc.stdout:
            proc.stdout.close()
    staging = Path(marker.read_text())
    # what the kill left: the run is stored (the store write came first), the published names
    # do not exist, the half-made files sit in a hidden staging folder inside --out
    assert staging.parent == separate_fs
    assert [p.name for p in separate_fs.iterdir()] == [staging.name]
    assert staging.name.startswith(".staging-")
    assert any(staging.iterdir())
    assert outdir.stale_staging_dirs(separate_fs) == [staging]  # its process is gone
    assert len(runs(url)) == 1

    again = orchestrator.evaluate_network(network["profile"], network["operations"], url, separate_fs, jobs=1)
    assert not again.created  # found by its key; the recordings are written now
    stem = f"run-{again.run_id}-{again.run_key[:8]}"
    assert sorted(p.name for p in separate_fs.iterdir()) == [f"{stem}.mcap", f"{stem}.rrd"]
    assert not staging.exists()
    from trackdeg.io.recordings import check_rrd, read_mcap

    assert read_mcap(separate_fs / f"{stem}.mcap")["/run/summary"][0]["run_id"] == again.run_id
    check_rrd(separate_fs / f"{stem}.rrd")


def test_staging_folders_of_live_runs_and_other_machines_stay(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    here = outdir.origin()
    live = out / f".staging-abc-{here}-{os.getpid()}-0a1b2c3d"
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    dead = out / f".staging-abc-{here}-{child.pid}-0a1b2c3d"
    elsewhere = out / ".staging-abc-otherhost.4026531836-1-0a1b2c3d"
    old_elsewhere = out / ".staging-abc-otherhost.4026531836-2-0a1b2c3d"
    not_ours = out / ".staging-notes"
    for d in (live, dead, elsewhere, old_elsewhere, not_ours):
        d.mkdir()
        (d / "run-1-abc.rrd").write_bytes(b"x")
    week_ago = time.time() - 7 * 24 * 3600
    os.utime(old_elsewhere, (week_ago, week_ago))
    assert outdir.stale_staging_dirs(out) == sorted([dead, old_elsewhere])
    assert outdir.clean_stale_staging(out) == sorted([dead, old_elsewhere])
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in (live, elsewhere, not_ours))
    # the old layout's folders beside --out, after the same age
    legacy = tmp_path / ".out.staging-k2j3h4"
    legacy.mkdir()
    assert outdir.legacy_staging_dirs(out) == []
    os.utime(legacy, (week_ago, week_ago))
    assert outdir.clean_stale_staging(out) == [legacy]


def test_publish_refuses_files_staged_outside_the_output_folder(tmp_path: Path) -> None:
    elsewhere = tmp_path / "elsewhere" / ".staging-x"
    elsewhere.mkdir(parents=True)
    f = elsewhere / "run-1-abc.mcap"
    f.write_bytes(b"x")
    with pytest.raises(OutputDirError, match="not staged inside the output folder"):
        outdir.publish([f], tmp_path / "out")
    assert f.exists()


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("a run with a bad --out or store read its files")


@pytest.mark.parametrize("case", ["file", "below-a-file", "read-only"])
def test_bad_out_exits_2_before_any_work(case: str, network: dict[str, Path], tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(steps, "load_and_map", _no_work)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    if case == "file":
        out, expected = blocker, "is a file, not a folder"
    elif case == "below-a-file":
        out, expected = blocker / "out", "is a file, not a folder"
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        if IS_ROOT:
            if not mounted(ro, "ro"):
                pytest.skip("cannot mount a read-only tmpfs")
        else:
            ro.chmod(0o555)
        out, expected = ro / "out", "not writable"
    url = f"sqlite:///{tmp_path / 'store.db'}"
    try:
        for extra in (["--no-prefect"], []):  # Prefect mode checks before Prefect starts
            res = CliRunner().invoke(app, ["run", *extra, str(network["profile"]), str(network["operations"]),
                                           "--db", url, "--out", str(out)])
            assert res.exit_code == 2, res.output
            assert expected in res.stderr
            assert res.stderr.count("error:") == 1
            assert "Traceback" not in res.output
    finally:
        if case == "read-only" and IS_ROOT:
            unmount(tmp_path / "ro")
    assert not (tmp_path / "store.db").exists()
    assert blocker.read_text() == "not a folder"


@pytest.mark.parametrize("case", ["no-folder", "not-a-database", "unreachable-server"])
def test_bad_store_exits_2_before_any_work(case: str, network: dict[str, Path], tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(steps, "load_and_map", _no_work)
    monkeypatch.setenv("TRACKDEG_DB_CONNECT_TIMEOUT_S", "3")
    if case == "no-folder":
        url, expected = f"sqlite:///{tmp_path / 'missing' / 'store.db'}", "does not exist"
    elif case == "not-a-database":
        junk = tmp_path / "junk.db"
        junk.write_bytes(b"this is not a database, just some bytes" * 100)
        url, expected = f"sqlite:///{junk}", "junk.db"
    else:
        url, expected = "postgresql+psycopg://trackdeg:s3cret@127.0.0.1:1/store", "cannot open database"
    for extra in (["--no-prefect"], []):
        res = CliRunner().invoke(app, ["run", *extra, str(network["profile"]), str(network["operations"]),
                                       "--db", url, "--out", str(tmp_path / "out")])
        assert res.exit_code == 2, res.output
        assert expected in res.stderr
        assert "s3cret" not in res.output
        assert "Traceback" not in res.output
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "missing").exists()


def test_check_out_dir_does_not_create_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b" / "out"
    assert outdir.check_out_dir(out) == out
    assert not (tmp_path / "a").exists()
