"""Hostile and odd input, all the way through (issue 16): one test per reproduction.

Each command exits 2 with a message naming the file, row and field (or 0 where the input is
valid), prints no traceback, and writes nothing on error (the store and ``--out`` compared byte
for byte). The commands run in-process (``CliRunner`` on :data:`trackdeg.cli.app`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import sqlite3
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner, Result

from trackdeg.cli.app import app
from trackdeg.errors import SectionError, StoreFileError, StoreURLError
from trackdeg.network.sections import (
    SECTION_KEY_MAX_LENGTH,
    analyse_track,
    build_sections,
    check_section_keys,
    section_key,
)
from trackdeg.network.types import TrackProfile

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

runner = CliRunner()

PROFILE_HEADER = "line_id,track,sleeper,chainage_m,support_stiffness_MN_per_m\n"
OPS_HEADER = "line_id,track,traffic,speed_kmh,unsprung_mass_kg,wheel_load_kN,axles_per_day,direction\n"


def csv_field(text: str) -> str:
    """``text`` as one CSV field (quoted where needed)."""
    return '"' + text.replace('"', '""') + '"' if any(c in text for c in ',"\n\r') else text


def profile_rows(line: str = "A", track: str = "1", n: int = 40, dip: int | None = 20) -> str:
    """``n`` sleepers at 0.6 m on 50 MN/m, one at 15 MN/m (r = 0.3) at index ``dip``."""
    return "".join(
        f"{csv_field(line)},{csv_field(track)},{i + 1},{100 + 0.6 * i:.3f},{15 if i == dip else 50}\n" for i in range(n)
    )


def ops_rows(line: str = "A", track: str = "1", traffic: str = "ic", speed: str = "100", axles: str = "3000") -> str:
    return f"{csv_field(line)},{csv_field(track)},{csv_field(traffic)},{speed},900,85,{axles},up\n"


def network(tmp_path: Path, tracks: Sequence[tuple[str, str, str]] = (("A", "1", "ic"),), *,
            profile_name: str = "profile.csv", profile: str | None = None,
            operations: str | None = None) -> tuple[Path, Path]:
    """A profile and an operations file of ``tracks`` ((line, track, traffic) each)."""
    prof = tmp_path / profile_name
    ops = tmp_path / "operations.csv"
    if profile is None:
        profile = PROFILE_HEADER + "".join(profile_rows(line, track) for line, track, _ in tracks)
    if operations is None:
        operations = OPS_HEADER + "".join(ops_rows(line, track, traffic) for line, track, traffic in tracks)
    prof.write_text(profile, encoding="utf-8")
    ops.write_text(operations, encoding="utf-8")
    return prof, ops


def snapshot(*paths: Path) -> dict[str, str]:
    """Every file under ``paths``: path -> SHA-256 of its bytes (folders: ``dir``)."""
    out: dict[str, str] = {}
    for root in paths:
        if root.is_file():
            out[str(root)] = hashlib.sha256(root.read_bytes()).hexdigest()
        elif root.is_dir():
            out[str(root)] = "dir"
            for p in sorted(root.rglob("*")):
                out[str(p)] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def invoke(args: list[str], expect: int) -> Result:
    """``trackdeg args``: exit code ``expect`` and no traceback."""
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == expect, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output, result.output
    return result


def store_with(url: str, ids: Sequence[tuple[str, str]], *, label: str | None = None, seed: int = 5) -> None:
    """A stored run whose tracks are named ``ids`` (the synthetic run of
    :func:`trackdeg.testing.store_runs.synthetic_run`, renamed): ids the input contract would
    refuse can be in a store written through the Python API."""
    from trackdeg.store import write_run
    from trackdeg.testing.store_runs import synthetic_run

    data = synthetic_run(seed, lines=1, tracks_per_line=len(ids), hotspots_per_track=1, sleepers_per_track=120)
    names = {(t.line_id, t.track): pair for t, pair in zip(data.tracks, ids, strict=True)}
    keys = {h.key: f"{i}/{h.key}" for i, h in enumerate(data.hotspots)}
    tracks = [dataclasses.replace(t, line_id=names[(t.line_id, t.track)][0], track=names[(t.line_id, t.track)][1])
              for t in data.tracks]  # fmt: skip
    hotspots = [dataclasses.replace(h, key=keys[h.key], line_id=names[(h.line_id, h.track)][0],
                                    track=names[(h.line_id, h.track)][1]) for h in data.hotspots]  # fmt: skip
    evaluations = [dataclasses.replace(e, section_key=keys[e.section_key], line_id=names[(e.line_id, e.track)][0],
                                       track=names[(e.line_id, e.track)][1]) for e in data.evaluations]  # fmt: skip
    run = dataclasses.replace(data.run, label=label) if label is not None else data.run
    write_run(url, run, tracks, hotspots, evaluations)


def run_args(prof: Path, ops: Path, tmp_path: Path, db: str | None = None) -> list[Any]:
    return ["run", prof, ops, "--no-prefect", "--jobs", "1", "--db", db or f"sqlite:///{tmp_path / 'store.db'}",
            "--out", tmp_path / "out"]  # fmt: skip


# ------------------------------------------------------------------------------------------
# 1. Rich markup in ids and traffic names
# ------------------------------------------------------------------------------------------
MARKUP = (("[bold red]L1[/]", "../../ic[/]", "[bold red]ic[/]"), ("L2", "[bold red]track[/]", "[/]"))


def test_markup_ids_print_literally_in_sections(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, MARKUP, profile_name="[bold red]p.csv")
    out = invoke(["sections", prof, ops, "--n1", "4", "--n3", "4"], 0).output
    for text in ("[bold red]L1[/]", "../../ic[/]", "[bold red]ic[/]", "[bold red]track[/]", "[bold red]p.csv"):
        assert text in out


def test_markup_ids_print_literally_in_run(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, MARKUP)
    out = invoke(run_args(prof, ops, tmp_path), 0).output
    assert "[bold red]L1[/]" in out
    assert "[bold red]track[/]" in out
    assert "[bold red]ic[/]" in out


def test_store_tables_show_markup_and_control_characters_escaped(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    store_with(url, [("[bold]x[/]", "a\x1bb"), ("L\nM", "1")], label="[red]label\x07[/]")
    table = invoke(["hotspots", "--db", url], 0).output
    assert "[bold]x[/]" in table
    assert "a\\x1bb" in table
    assert "L\\nM" in table
    assert "\x1b" not in table
    runs = invoke(["runs", "--db", url], 0).output
    assert "[red]label\\x07[/]" in runs
    assert "\x07" not in runs
    # the machine formats give the values as stored
    assert {r["track"] for r in json.loads(invoke(["hotspots", "--db", url, "--json"], 0).stdout)} == {"a\x1bb", "1"}


def test_control_characters_in_ids_are_input_errors(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, [("A", "esc\x1b[31m", "ic")])
    err = invoke(["sections", prof, ops], 2).output
    assert f"{prof}, row 2, column 'track'" in err
    assert "U+001B" in err
    assert "\x1b" not in err


# ------------------------------------------------------------------------------------------
# 2. A file that is no trackdeg store
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["runs"], ["db", "upgrade"], ["hotspots"], ["report"]])
def test_garbage_store_file_exits_2_naming_it(tmp_path: Path, command: list[str]) -> None:
    garbage = tmp_path / "g.db"
    garbage.write_text("x\n")
    before = snapshot(tmp_path)
    err = invoke([*command, "--db", f"sqlite:///{garbage}"], 2).output
    assert f"{garbage}: not a trackdeg store: not a SQLite database" in err
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("command", [["runs"], ["db", "upgrade"], ["hotspots"]])
def test_sqlite_file_of_another_program_is_refused(tmp_path: Path, command: list[str]) -> None:
    other = tmp_path / "places.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE moz_places (url TEXT)")
    before = snapshot(tmp_path)
    err = invoke([*command, "--db", f"sqlite:///{other}"], 2).output
    assert "not a trackdeg store: a SQLite database of another program (tables moz_places" in err
    assert snapshot(tmp_path) == before


def test_damaged_store_is_refused(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    store_with(url, [("A", "1")])
    damaged = tmp_path / "damaged.db"
    damaged.write_bytes((tmp_path / "s.db").read_bytes()[:5000])  # a copy cut short
    err = invoke(["hotspots", "--db", f"sqlite:///{damaged}"], 2).output
    assert f"{damaged}: not a trackdeg store: a damaged SQLite database" in err


def test_directory_as_store_is_refused(tmp_path: Path) -> None:
    (tmp_path / "d.db").mkdir()
    err = invoke(["runs", "--db", f"sqlite:///{tmp_path / 'd.db'}"], 2).output
    assert "d.db: not a trackdeg store: it is a directory" in err


def test_store_engine_raises_the_named_error() -> None:
    from trackdeg.store import runs

    with pytest.raises(StoreFileError, match="not a SQLite database"):
        runs(f"sqlite:///{Path(__file__)}")  # this test file is no database


def test_run_into_a_garbage_store_writes_nothing(tmp_path: Path) -> None:
    prof, ops = network(tmp_path)
    garbage = tmp_path / "g.db"
    garbage.write_text("x\n")
    before = snapshot(tmp_path)
    err = invoke(run_args(prof, ops, tmp_path, db=f"sqlite:///{garbage}"), 2).output
    assert "not a trackdeg store" in err
    assert "g.db" in err
    assert snapshot(tmp_path) == before  # no --out created, the file untouched


# ------------------------------------------------------------------------------------------
# 3. Report file names and atomic writing
# ------------------------------------------------------------------------------------------
REPORT_IDS = [("L" * 312, "1"), ("X", "X Y"), ("X", "X/Y"), ("A_B", "C"), ("A", "B_C"), ("𠀀" * 100, "1"),
              ("a", "1"), ("A", "1"), ("../../etc", "[bold]t[/]"), ("$x^$", "CON")]  # fmt: skip


def test_report_names_are_safe_bounded_and_distinct(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    store_with(url, REPORT_IDS)
    out = tmp_path / "rep"
    listed = invoke(["report", "--db", url, "--out", out], 0).output.split("\n")
    charts = sorted(p.name for p in (out / "run-1").glob("*.png"))
    assert len(charts) == len(REPORT_IDS)  # no chart lost to a collision
    assert len({c.casefold() for c in charts}) == len(charts)  # distinct also on case-insensitive disks
    assert all(len(c.encode("utf-8")) <= 255 and "/" not in c for c in charts)
    assert "L001_1.png" not in charts
    assert "X_X_Y.png" not in charts
    assert {str(out / "run-1" / c) for c in charts} <= set(listed)
    assert sorted(p.name for p in out.iterdir()) == ["run-1"]  # no staging folder left


def test_ordinary_ids_keep_their_report_names(tmp_path: Path) -> None:
    from trackdeg.store.report import chart_names

    assert chart_names([("L001", "1"), ("L002", "T2")]) == {("L001", "1"): "L001_1.png", ("L002", "T2"): "L002_T2.png"}


@pytest.mark.parametrize("earlier", [False, True])
def test_report_is_written_atomically(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, earlier: bool) -> None:
    import trackdeg.store.report as report

    url = f"sqlite:///{tmp_path / 's.db'}"
    store_with(url, [("A", "1"), ("A", "2"), ("B", "1")])
    out = tmp_path / "rep"
    if earlier:
        invoke(["report", "--db", url, "--out", out], 0)
    before = snapshot(tmp_path)
    calls: list[Path] = []
    real_chart = report._chart

    def failing_chart(track: Any, ranked: Any, profiles: Any, path: Path) -> None:
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        real_chart(track, ranked, profiles, path)

    monkeypatch.setattr(report, "_chart", failing_chart)
    err = invoke(["report", "--db", url, "--out", out], 2).output
    assert "No space left on device" in err
    assert snapshot(tmp_path) == before  # nothing half-written; an earlier report intact


def test_long_id_is_an_input_error(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, [("L" * 312, "1", "ic")])
    err = invoke(["sections", prof, ops], 2).output
    assert f"{prof}, row 2, column 'line_id'" in err
    assert "(312 characters) is too long: at most 100" in err
    assert f"{ops}, row 2, column 'line_id'" in err


# ------------------------------------------------------------------------------------------
# 4. "/" inside ids: unambiguous section and hotspot keys
# ------------------------------------------------------------------------------------------
SLASHED = (("A/1", "2", "ic"), ("A", "1/2", "ic"))


def test_slash_ids_give_distinct_keys_in_sections(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, SLASHED)
    sections = json.loads(invoke(["sections", prof, ops, "--json", "--n1", "4", "--n3", "4"], 0).stdout)
    assert sorted(s["key"] for s in sections) == ["A%2F1/2/21-21/up", "A/1%2F2/21-21/up"]


def test_slash_ids_are_stored_as_two_hotspots(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, SLASHED)
    invoke(run_args(prof, ops, tmp_path), 0)
    stored = json.loads(invoke(["hotspots", "--db", f"sqlite:///{tmp_path / 'store.db'}", "--json"], 0).stdout)
    assert sorted((h["line_id"], h["track"]) for h in stored) == [("A", "1/2"), ("A/1", "2")]


def test_section_keys_of_ordinary_ids_are_unchanged_and_long_ones_bounded() -> None:
    assert section_key("L001", "1", 3301, 3303, "up") == "L001/1/3301-3303/up"
    assert section_key("100%", "a/b", 1, 2, "down") == "100%25/a%2Fb/1-2/down"
    long_a = section_key("%" * 100, "/" * 100, 0, 999_999_999, "down")
    long_b = section_key("%" * 100, "/" * 99 + "x", 0, 999_999_999, "down")
    assert len(long_a) == len(long_b) == SECTION_KEY_MAX_LENGTH
    assert long_a != long_b
    assert long_a.endswith("/0-999999999/down")


def test_a_key_given_twice_is_caught_before_solving() -> None:
    import numpy as np

    n = 40
    k = np.full(n, 50e6)
    k[20] = 15e6
    profile = TrackProfile("A", "1", np.arange(1, n + 1), 0.6 * np.arange(n), k, *(np.full(n, np.nan),) * 3,
                           np.arange(2, n + 2))  # fmt: skip
    analysis = analyse_track(profile)
    first, again = (build_sections(analysis, analysis.hotspots[0], n1=2, n3=2)[0] for _ in range(2))
    check_section_keys([first])
    with pytest.raises(SectionError, match="two sections have the key 'A/1/21-21/up'.*profile row 22"):
        check_section_keys([first, again])


# ------------------------------------------------------------------------------------------
# 5. Numbers at the edge
# ------------------------------------------------------------------------------------------
def test_huge_sleeper_number_is_one_clear_error(tmp_path: Path) -> None:
    rows = profile_rows().splitlines(keepends=True)
    rows[10] = "A,1,99999999999999999999999,106.000,50\n"
    prof, ops = network(tmp_path, profile=PROFILE_HEADER + "".join(rows))
    err = invoke(["sections", prof, ops], 2).output
    assert f"{prof}, row 12, column 'sleeper': implausible value 1e+23: outside 0-999999999" in err
    assert "9223372036854775808" not in err
    assert "chainage not increasing" not in err
    assert "1 input problem" in err


def test_huge_values_give_compact_messages_and_no_warnings(tmp_path: Path) -> None:
    rows = profile_rows().splitlines(keepends=True)
    rows[5] = "A,1,6,1e308,50\n"
    rows[7] = "A,1,8,104.200,1e308\n"
    prof, ops = network(tmp_path, profile=PROFILE_HEADER + "".join(rows))
    err = invoke(["sections", prof, ops], 2).output  # a numpy RuntimeWarning would fail this test
    assert f"{prof}, row 7, column 'chainage_m': implausible value 1e+308 m" in err
    assert f"{prof}, row 9, column 'support_stiffness_MN_per_m': implausible value 1e+308 MN/m" in err
    assert not re.search(r"\d{17,}", err), err  # no 300-digit number


def test_axles_per_day_out_of_range_is_an_input_error(tmp_path: Path) -> None:
    prof, ops = network(tmp_path, operations=OPS_HEADER + ops_rows(axles="1e308"))
    err = invoke(["sections", prof, ops], 2).output
    assert f"{ops}, row 2, column 'axles_per_day': implausible value 1e+308: outside 0-1000000" in err


def test_plausible_ranges_are_in_the_schemas() -> None:
    from trackdeg.io.schemas import load_schema

    profile, operations = load_schema("profile")["properties"], load_schema("operations")["properties"]
    assert (profile["sleeper"]["minimum"], profile["sleeper"]["maximum"]) == (0, 999_999_999)
    assert (profile["chainage_m"]["minimum"], profile["chainage_m"]["maximum"]) == (-1e8, 1e8)
    assert operations["axles_per_day"]["maximum"] == 1_000_000
    for props in (profile, operations):
        assert props["line_id"]["maxLength"] == props["track"]["maxLength"] == 100
    assert operations["speed_kmh"]["exclusiveMaximum"] == 400
    assert operations["unsprung_mass_kg"]["maximum"] == 5000
    assert operations["wheel_load_kN"]["maximum"] == 500
    assert profile["support_stiffness_MN_per_m"]["maximum"] == 2000


# ------------------------------------------------------------------------------------------
# 6. Stray tracebacks
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["runs"], ["db", "upgrade"], ["hotspots"], ["report"]])
def test_async_driver_is_a_clear_url_error(command: list[str]) -> None:
    err = invoke([*command, "--db", "postgresql+asyncpg://user:s3cr3t@127.0.0.1/db"], 2).output
    assert "unsupported driver 'asyncpg'" in err
    assert "postgresql+psycopg" in err
    assert "sqlite+pysqlite" in err
    assert "s3cr3t" not in err


def test_async_driver_is_refused_by_the_engine() -> None:
    from trackdeg.store.engine import parse_url

    supported = r"supported: sqlite\+pysqlite, postgresql\+psycopg, postgresql\+psycopg2"
    with pytest.raises(StoreURLError, match=supported):
        parse_url("sqlite+aiosqlite:///x.db")


@pytest.mark.parametrize("ref", ["99999999999999999999999", "%%%%%%", "______", "١٢٣", "1b5b3%"])
def test_hotspots_run_names_no_run_for_odd_references(tmp_path: Path, ref: str) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    store_with(url, [("A", "1")])
    err = invoke(["hotspots", "--db", url, "--run", ref], 2).output
    assert "no complete run" in err
    assert "recent run ids: 1" in err


@pytest.mark.parametrize("which", ["profile", "operations"])
@pytest.mark.parametrize("command", ["sections", "run"])
def test_a_directory_as_input_file_says_so(tmp_path: Path, which: str, command: str) -> None:
    prof, ops = network(tmp_path)
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    files = (folder, ops) if which == "profile" else (prof, folder)
    args = ["sections", *files] if command == "sections" else run_args(*files, tmp_path)
    err = invoke(args, 2).output
    assert f"{folder}: is a directory, not a file" in err
    assert not (tmp_path / "store.db").exists()
    assert not (tmp_path / "out").exists()


def test_rows_after_a_quoted_line_break_are_the_editors_lines(tmp_path: Path) -> None:
    operations = ("line_id,track,traffic,speed_kmh,unsprung_mass_kg,wheel_load_kN,axles_per_day,direction,note\n"
                  'A,1,ic,100,900,85,3000,up,"two\nlines"\n'
                  "A,1,fr,500,900,85,3000,up,\n")  # fmt: skip  (line 4: speed out of range)
    prof, ops = network(tmp_path, operations=operations)
    err = invoke(["sections", prof, ops], 2).output
    assert f"{ops}, row 4, column 'speed_kmh': value 500 km/h out of range" in err


def test_an_unclosed_quote_is_located(tmp_path: Path) -> None:
    operations = OPS_HEADER + ops_rows() + 'A,1,"fr,100,900,85,3000,up\n'
    prof, ops = network(tmp_path, operations=operations)
    err = invoke(["sections", prof, ops], 2).output
    assert f"{ops}, row 3: a quoted field starting on this row is never closed" in err


def test_deeply_nested_case_file_is_an_error(tmp_path: Path) -> None:
    case = tmp_path / "nested.json"
    case.write_text("[" * 100_000 + "]" * 100_000)
    err = invoke(["solve", case], 2).output
    assert str(case) in err


@pytest.mark.parametrize(("args", "message"), [
    (["--km", "1e308"], "--km must be > 0 and at most 10000 km"),
    (["--km", "nan"], "--km must be > 0"),
    (["--seed", "-1"], "--seed must be >= 0"),
])  # fmt: skip
def test_synth_refuses_odd_arguments(tmp_path: Path, args: list[str], message: str) -> None:
    assert message in invoke(["synth", tmp_path / "net", *args], 2).output
    assert not (tmp_path / "net").exists()


def test_synth_into_a_file_is_an_error(tmp_path: Path) -> None:
    target = tmp_path / "file.csv"
    target.write_text("x")
    assert "is not a directory" in invoke(["synth", target, "--km", "0.1"], 2).output
    assert target.read_text() == "x"


def test_section_lengths_out_of_range_are_refused(tmp_path: Path) -> None:
    prof, ops = network(tmp_path)
    err = invoke(["sections", prof, ops, "--n1", "1000000000", "--n3", "2"], 2).output
    assert "n1 and n3 must be >= 0 and at most 5000" in err


def test_a_bad_setting_is_one_message_naming_the_variable(tmp_path: Path) -> None:
    """A TRACKDEG_* variable its setting cannot take: exit 2 naming it and its value, through
    the console script (``trackdeg.cli.main``), for any command that reads the settings."""
    import os
    import subprocess
    import sys

    for name, value, needle in (("TRACKDEG_URGENT_J_PER_YEAR", "abc", "valid number"),
                                ("TRACKDEG_UNCHANGED_BAND", "nan", "finite number"),
                                ("TRACKDEG_PLAN_J_PER_YEAR", "-1", "greater than or equal to 0")):
        run = subprocess.run([sys.executable, "-c", "from trackdeg.cli import main; main()", "worklist",
                              "--db", f"sqlite:///{tmp_path / 'none.db'}"], capture_output=True, text=True,
                             env={**os.environ, name: value}, cwd=tmp_path, timeout=120)
        assert run.returncode == 2, run.stderr
        assert f"{name}='{value}'" in run.stderr
        assert needle in run.stderr
        assert "Traceback" not in run.stderr
    assert not (tmp_path / "none.db").exists()


def test_deeply_nested_geometry_file_is_an_error(tmp_path: Path) -> None:
    from trackdeg.errors import InputError
    from trackdeg.io.geometry import read_geometry

    deep = tmp_path / "deep.geojson"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InputError, match="nested too deeply"):
        read_geometry(deep)

