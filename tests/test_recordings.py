"""Recordings: MCAP and Rerun files written from real solves read back value for value.

The records are built from three solves of the model (two speeds of one hotspot, one speed of a
second one on a track with a hostile line id), so array shapes and magnitudes are the pipeline's.
MCAP values are compared exactly (JSON floats round-trip float64 through ``repr``); Rerun scalars
exactly (float64 components); Rerun durations to 1 ns (the ``time`` timeline is integer ns).
"""

from __future__ import annotations

import json
from dataclasses import replace
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import jsonschema
import numpy as np
import pyarrow as pa
import pytest
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.core import SolverSettings, solve
from trackdeg.core.params import NOMINAL_SLEEPER_SPACING, NOMINAL_SUPPORT, RAIL_PROFILES, Wheel, hotspot_track
from trackdeg.errors import ParameterError
from trackdeg.io import recordings as rec
from trackdeg.io.recordings import (
    RecordingError,
    RunSummary,
    TrackRecord,
    check_evaluations,
    read_mcap,
    read_mcap_log_times,
    read_rrd,
    rerun_arrow,
    safe_name,
    write_mcap,
    write_rrd,
)
from trackdeg.io.recordings import rerun as rerun_writer
from trackdeg.io.schemas import load_schema, schemas_dir
from trackdeg.network.evaluation import Evaluation
from trackdeg.units import N_PER_KN, kmh_to_m_per_s

runner = CliRunner()

N1, N3 = 7, 25  # nominal supports before / after the degraded one (the solver's section layout)
# issue 14: the nh = 1 solves below carry their truncation check and are flagged (a warning); the
# recordings carry `converged` either way
pytestmark = pytest.mark.filterwarnings("ignore::trackdeg.errors.ConvergenceWarning")
SPACING_M = NOMINAL_SLEEPER_SPACING
HOSTILE = "../../etc"


def _key(line_id: str, first_sleeper: int) -> str:
    """A section key as :attr:`trackdeg.network.sections.Section.key` builds it."""
    return f"{line_id}/1/{first_sleeper}-{first_sleeper}/up"


#: Section key -> store hotspot id of the fixture's two hotspots.
HOTSPOT_IDS = {_key("L1", 120): 11, _key(HOSTILE, 60): 12}


def _evaluation(line_id: str, first_sleeper: int, speed_kmh: float, traffic: str) -> Evaluation:
    wheel = Wheel()
    r = solve(
        hotspot_track(RAIL_PROFILES["54E1"], NOMINAL_SUPPORT, [0.25], N1, N3),
        wheel,
        kmh_to_m_per_s(speed_kmh),
        SolverSettings(harmonics=1),
    )
    sleepers = np.arange(first_sleeper - N1, first_sleeper - N1 + len(r.energy))
    return Evaluation(
        section_key=_key(line_id, first_sleeper),
        line_id=line_id,
        track="1",
        direction="up",
        first_sleeper=first_sleeper,
        last_sleeper=first_sleeper,
        traffic=traffic,
        speed_kmh=speed_kmh,
        unsprung_mass_kg=wheel.unsprung_mass,
        wheel_load_kN=wheel.static_load / N_PER_KN,
        axles_per_day=100.0,
        rms_J=r.rms,
        mdd_J=r.mdd,
        mdd_index=r.mdd_index,
        rms_dd_J=r.rms_dd,
        dd_degraded_J=r.dd_degraded,
        uniform_energy_J=r.uniform_energy,
        converged=r.converged,
        error_estimate=r.error_estimate,
        sleepers=sleepers,
        chainage_m=1000.0 + sleepers * SPACING_M,
        energy_J=r.energy,
        contact_force_time_s=r.contact_force_time,
        contact_force_N=r.contact_force,
        history_time_s=r.history_time,
        rail_displacement_m=r.rail_displacement[N1],
        sleeper_displacement_m=r.sleeper_displacement[N1],
        degraded_index=N1,
    )


def _track(line_id: str, n: int, seed: int) -> TrackRecord:
    rng = np.random.default_rng(seed)
    stiffness = rng.uniform(20.0, 80.0, n)
    baseline = np.full(n, 50.0)
    return TrackRecord(line_id, "1", np.arange(1, n + 1), 1000.0 + np.arange(1, n + 1) * SPACING_M, stiffness,
                       baseline, stiffness / baseline)  # fmt: skip


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    tracks = [_track("L1", 300, 1), _track(HOSTILE, 200, 2), _track("A/B", 50, 3), _track("A B", 50, 4)]
    evaluations = [
        _evaluation("L1", 120, 200.0, "passenger"),
        _evaluation("L1", 120, 300.0, "passenger"),
        _evaluation(HOSTILE, 60, 160.0, "freight"),
    ]
    summary = RunSummary(
        run_id=7,
        run_key="k" * 64,
        created_at=datetime(2026, 12, 14, 20, 0, 0, 123456, tzinfo=UTC),
        n_tracks=len(tracks),
        n_hotspots=2,
        n_evaluations=len(evaluations),
        top=[
            {"rank": 1, "line_id": "L1", "track": "1", "first_sleeper": 120, "last_sleeper": 120,
             "score_J_per_year": 2.5e7, "hotspot_id": 11},
            {"rank": 2, "line_id": HOSTILE, "track": "1", "first_sleeper": 60, "last_sleeper": 60,
             "score_J_per_year": np.float64(1.25e7)},
        ],  # fmt: skip
        timings={"ingest": 0.5, "solve": 2.0},
    )
    out = tmp_path_factory.mktemp("recordings")
    mcap_path, rrd_path = rec.recording_paths(out, summary.run_id)
    write_mcap(mcap_path, summary, tracks, evaluations, HOTSPOT_IDS)
    write_rrd(rrd_path, summary, tracks, evaluations, HOTSPOT_IDS)
    return {"summary": summary, "tracks": tracks, "evaluations": evaluations, "mcap": mcap_path, "rrd": rrd_path,
            "out": out, "ids": HOTSPOT_IDS}  # fmt: skip


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every way of opening a network connection raises (the test runs offline)."""
    import socket

    def refuse(*args: object, **kwargs: object) -> None:
        raise OSError("network access in an offline test")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket.socket, "connect_ex", refuse)
    monkeypatch.setattr(socket, "create_connection", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)


# --------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "expected"),
    [("../../etc", "etc"), ("A/B", "A_B"), ("ü ñ", "ü_ñ"), ("", "unnamed"), ("..", "unnamed"), ("a\\b", "a_b"),
     ("a\x00b\nc", "a_b_c"), (" Line 12 ", "Line_12"), ("CON", "CON_"), ("R-3.2", "R-3.2"), ("/", "unnamed")],
)  # fmt: skip
def test_safe_name_hostile(text: str, expected: str) -> None:
    assert safe_name(text) == expected


@pytest.mark.parametrize("text", ["../../etc", "A/B", "ü ñ", "", "x" * 500, "\t\x1b[31m", "~/.ssh/id", "C:\\Windows"])
def test_safe_name_is_one_safe_part(text: str) -> None:
    name = safe_name(text)
    assert name
    assert len(name) <= rec.SAFE_NAME_MAX_LENGTH
    assert "/" not in name
    assert "\\" not in name
    assert ".." not in name
    assert not name.startswith((".", "-"))
    assert all(ch.isprintable() and not ch.isspace() for ch in name)
    assert Path(name).name == name


def test_long_names_stay_distinct() -> None:
    assert safe_name("x" * 100 + "a") != safe_name("x" * 100 + "b")


def test_recording_paths() -> None:
    assert rec.recording_paths("/o", 3) == (Path("/o/run-3.mcap"), Path("/o/run-3.rrd"))


# --------------------------------------------------------------------------------------
# Records
# --------------------------------------------------------------------------------------
def test_records_reject_inconsistent_input(tmp_path: Path, run: dict) -> None:
    e = run["evaluations"][0]
    ids = run["ids"]
    with pytest.raises(ParameterError, match="mdd_index"):  # DD has N-1 values: the type itself refuses
        replace(e, mdd_index=len(e.dd_J))
    with pytest.raises(RecordingError, match="at least 2 supports"):
        check_evaluations([replace(e, sleepers=e.sleepers[:1], chainage_m=e.chainage_m[:1], energy_J=e.energy_J[:1],
                                   mdd_index=0, degraded_index=0)], ids)  # fmt: skip
    with pytest.raises(RecordingError, match="speed_kmh"):
        check_evaluations([replace(e, speed_kmh=0.0)], ids)
    with pytest.raises(RecordingError, match="no hotspot id"):
        write_mcap(tmp_path / "x.mcap", run["summary"], [], [e], {})
    with pytest.raises(RecordingError, match="no hotspot id"):
        write_rrd(tmp_path / "x.rrd", run["summary"], [], [e], {})
    assert list(tmp_path.iterdir()) == []  # nothing written, not even a partial file
    with pytest.raises(RecordingError, match="differ in length"):
        TrackRecord("L", "1", [1, 2], [0.0, 0.6], [50.0], [50.0, 50.0], [1.0, 1.0])
    with pytest.raises(RecordingError, match="timezone-aware"):
        replace(run["summary"], created_at=datetime(2026, 1, 1))  # naive: no tzinfo


def test_summary_converts_to_utc() -> None:
    local = datetime(2026, 1, 1, 12, tzinfo=timezone(timedelta(hours=2)))
    s = RunSummary(1, "k", local, 0, 0, 0)
    assert s.created_at == datetime(2026, 1, 1, 10, tzinfo=UTC)
    assert s.created_at.utcoffset() == timedelta(0)
    assert s.t0_ns == 1_767_261_600 * 10**9


# --------------------------------------------------------------------------------------
# MCAP
# --------------------------------------------------------------------------------------
def test_offline_guard_refuses_connections(no_network: None) -> None:
    import socket
    import urllib.request

    with pytest.raises(OSError, match="offline"):
        socket.create_connection(("127.0.0.1", 9))
    with socket.socket() as sock, pytest.raises(OSError, match="offline"):
        sock.connect(("127.0.0.1", 9))
    with pytest.raises(OSError):
        urllib.request.urlopen("https://json-schema.org/draft/2020-12/schema", timeout=1)


def test_mcap_schemas_load_offline_and_are_valid(no_network: None, tmp_path: Path, run: dict) -> None:
    """With every network connection refused: the schemas load from the package, are valid
    Draft 2020-12 schemas without remote references, and a file written now validates."""
    for name in rec.SCHEMA_NAMES.values():
        schema = load_schema(name)
        text = (schemas_dir() / "v1" / f"{name}.schema.json").read_text(encoding="utf-8")
        assert schema == json.loads(text)  # the packaged file
        assert "://" not in text.replace(schema["$schema"], "")  # no remote reference to fetch
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["$id"] == f"trackdeg/v1/{name}.schema.json"
    path = write_mcap(tmp_path / "offline.mcap", run["summary"], run["tracks"], run["evaluations"], run["ids"])
    for topic, (_name, _, schema) in rec.mcap_schemas(path).items():
        validator = jsonschema.Draft202012Validator(schema)
        for message in read_mcap(path)[topic]:
            validator.validate(message)


def test_mcap_channels_schemas_and_validation(run: dict) -> None:
    schemas = rec.mcap_schemas(run["mcap"])
    messages = read_mcap(run["mcap"])
    assert set(schemas) == set(messages)
    assert set(messages) == {
        "/run/summary",
        "/track/L1/1/stiffness",
        "/track/etc/1/stiffness",
        f"/track/A_B-{_sha6('A/B')}/1/stiffness",
        f"/track/A_B-{_sha6('A B')}/1/stiffness",
        "/hotspot/11/dissipation",
        "/hotspot/11/response",
        "/hotspot/12/dissipation",
        "/hotspot/12/response",
    }
    for topic, (name, encoding, schema) in schemas.items():
        assert encoding == "jsonschema"
        kind = name.removeprefix("trackdeg.")
        assert schema == load_schema(kind)  # the file carries exactly the repository's schema
        validator = jsonschema.Draft202012Validator(schema)
        for message in messages[topic]:
            validator.validate(message)


def _sha6(text: str) -> str:
    import hashlib

    return hashlib.sha1(text.encode()).hexdigest()[:6]


def test_mcap_is_zstd_compressed(run: dict) -> None:
    from mcap.reader import make_reader

    with run["mcap"].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert summary.chunk_indexes
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


def test_mcap_bytes_are_the_file(tmp_path: Path, run: dict) -> None:
    """What a Dask worker returns (:func:`mcap_bytes`) is the file :func:`write_mcap` writes."""
    data = rec.mcap_bytes(run["summary"], run["tracks"], run["evaluations"], run["ids"])
    assert data == run["mcap"].read_bytes()
    copy = rec.write_file_atomically(tmp_path / "copy.mcap", data)
    assert read_mcap(copy) == read_mcap(run["mcap"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.mcap"]


def test_mcap_summary_round_trip(run: dict) -> None:
    s: RunSummary = run["summary"]
    (message,) = read_mcap(run["mcap"])["/run/summary"]
    assert message["run_id"] == s.run_id
    assert message["run_key"] == s.run_key
    assert datetime.fromisoformat(message["created_at"]) == s.created_at
    assert (message["n_tracks"], message["n_hotspots"], message["n_evaluations"]) == (4, 2, 3)
    assert message["top"] == [dict(row) for row in s.top]  # np.float64 score written as a plain number
    assert message["timings"] == {"ingest": 0.5, "solve": 2.0}
    assert message["log_time_rule"] == rec.LOG_TIME_RULE


def test_mcap_stiffness_round_trip(run: dict) -> None:
    messages = read_mcap(run["mcap"])
    for track, topic in zip(run["tracks"][:2], ["/track/L1/1/stiffness", "/track/etc/1/stiffness"], strict=True):
        got = messages[topic]
        assert len(got) == len(track.sleeper)
        assert {m["line_id"] for m in got} == {track.line_id}  # the original, unsanitised id
        np.testing.assert_array_equal([m["sleeper"] for m in got], track.sleeper)
        np.testing.assert_array_equal([m["chainage_m"] for m in got], track.chainage_m)
        np.testing.assert_array_equal([m["stiffness_MN_per_m"] for m in got], track.stiffness_MN_per_m)
        np.testing.assert_array_equal([m["baseline_MN_per_m"] for m in got], track.baseline_MN_per_m)
        np.testing.assert_array_equal([m["r"] for m in got], track.r)


def test_mcap_dissipation_and_response_round_trip(run: dict) -> None:
    messages = read_mcap(run["mcap"])
    evaluations = run["evaluations"]
    got = messages["/hotspot/11/dissipation"] + messages["/hotspot/12/dissipation"]
    responses = messages["/hotspot/11/response"] + messages["/hotspot/12/response"]
    assert len(got) == len(responses) == len(evaluations)
    for e, m, r in zip(evaluations, got, responses, strict=True):
        hotspot_id = run["ids"][e.section_key]
        assert m["hotspot_id"] == hotspot_id
        for name in ("line_id", "track", "direction", "traffic", "speed_kmh", "unsprung_mass_kg",
                     "wheel_load_kN", "first_sleeper", "last_sleeper", "rms_J", "mdd_J", "mdd_index", "rms_dd_J",
                     "converged"):  # fmt: skip
            assert m[name] == getattr(e, name), name
        for name in ("sleepers", "chainage_m", "energy_J", "dd_J"):
            np.testing.assert_array_equal(m[name], getattr(e, name), err_msg=name)
        assert len(m["dd_J"]) == len(m["energy_J"]) - 1  # DD_i = E_{i+1} - E_i (Eq. 45)
        np.testing.assert_array_equal(m["dd_J"], np.diff(e.energy_J))
        assert (r["hotspot_id"], r["traffic"], r["speed_kmh"]) == (hotspot_id, e.traffic, e.speed_kmh)
        np.testing.assert_array_equal(r["contact_time_s"], e.contact_force_time_s)
        for name in ("contact_force_N", "history_time_s", "rail_displacement_m", "sleeper_displacement_m"):
            np.testing.assert_array_equal(r[name], getattr(e, name), err_msg=name)
    # the physics survived: the hotspot is where the solver put it
    assert got[0]["mdd_J"] == pytest.approx(max(abs(d) for d in got[0]["dd_J"]))


def test_mcap_log_time_rule(run: dict) -> None:
    t0 = run["summary"].t0_ns
    assert t0 == int(datetime(2026, 12, 14, 20, tzinfo=UTC).timestamp()) * 10**9 + 123_456_000
    times = read_mcap_log_times(run["mcap"])
    assert times["/run/summary"] == [t0]
    track = run["tracks"][0]
    # 1 ms of log time per metre of chainage
    expected = [t0 + round(c * 1_000_000) for c in track.chainage_m]
    assert times["/track/L1/1/stiffness"] == expected
    assert np.diff(times["/track/L1/1/stiffness"]) == pytest.approx(SPACING_M * 1_000_000, abs=1)  # 1 ms per m
    e = run["evaluations"][0]
    assert times["/hotspot/11/dissipation"] == [t0 + round(min(e.chainage_m) * 1_000_000)] * 2
    assert times["/hotspot/11/response"] == times["/hotspot/11/dissipation"]


def test_mcap_non_finite_values_written_as_null(tmp_path: Path, run: dict) -> None:
    t = run["tracks"][0]
    r = t.r.copy()
    r[3] = np.nan
    path = write_mcap(tmp_path / "nan.mcap", run["summary"], [replace(t, r=r)], [], {})
    got = read_mcap(path)["/track/L1/1/stiffness"]
    assert got[3]["r"] is None
    assert got[4]["r"] == t.r[4]


def test_readers_reject_missing_and_foreign_files(tmp_path: Path, run: dict) -> None:
    with pytest.raises(RecordingError, match="no such file"):
        read_mcap(tmp_path / "missing.mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_mcap(run["rrd"])
    with pytest.raises(RecordingError, match="not a Rerun recording"):
        read_rrd(run["mcap"])


def test_no_partial_files_left(run: dict) -> None:
    assert sorted(p.name for p in run["out"].iterdir()) == ["run-7.mcap", "run-7.rrd"]


# --------------------------------------------------------------------------------------
# Rerun
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rrd(run: dict) -> rec.RrdContents:
    return read_rrd(run["rrd"])


def test_rrd_entities_and_timelines(rrd: rec.RrdContents) -> None:
    assert rrd.application_id == rec.RERUN_APP_ID
    assert {"chainage", "sleeper", "speed_kmh", "time"} <= rrd.timelines
    assert "log_time" not in rrd.timelines  # no wall clock: the file depends on its inputs only
    paths = rrd.entity_paths
    for track in ("L1/1", "etc/1", f"A_B-{_sha6('A/B')}/1", f"A_B-{_sha6('A B')}/1"):
        assert {f"tracks/{track}/stiffness", f"tracks/{track}/baseline", f"tracks/{track}/r"} <= paths
    for hid, label in ((11, "up_passenger_200kmh"), (11, "up_passenger_300kmh"), (12, "up_freight_160kmh")):
        group = label.rsplit("_", 1)[0]
        assert {
            f"hotspots/{hid}/info",
            f"hotspots/{hid}/energy/{label}",
            f"hotspots/{hid}/dd/{label}",
            f"hotspots/{hid}/contact_force/{label}",
            f"hotspots/{hid}/displacement/rail/{label}",
            f"hotspots/{hid}/displacement/sleeper/{label}",
            f"hotspots/{hid}/energy_by_speed/{group}",
            f"hotspots/{hid}/indicators/mdd/{group}",
        } <= paths
    assert "run/summary" in rrd.static
    assert "trackdeg run 7" in rrd.static["run/summary"]["TextDocument:text"]
    assert all(".." not in p for p in paths)


def test_rrd_stiffness_values(run: dict, rrd: rec.RrdContents) -> None:
    track = run["tracks"][1]  # the hostile line id
    entity = "tracks/etc/1/stiffness"
    np.testing.assert_array_equal(rrd.scalars(entity), track.stiffness_MN_per_m)
    np.testing.assert_array_equal(rrd.scalars("tracks/etc/1/r"), track.r)
    np.testing.assert_array_equal(rrd.index(entity, "sleeper"), track.sleeper)
    # the chainage timeline is integer millimetres
    np.testing.assert_array_equal(rrd.index(entity, "chainage"), np.round(track.chainage_m * 1000).astype(int))
    assert rrd.static[entity]["SeriesLines:names"] == "stiffness [MN/m]"


def test_rrd_dissipation_values(run: dict, rrd: rec.RrdContents) -> None:
    e200, e300, e_hostile = run["evaluations"]
    for e, entity in (
        (e200, "hotspots/11/energy/up_passenger_200kmh"),
        (e_hostile, "hotspots/12/energy/up_freight_160kmh"),
    ):
        np.testing.assert_array_equal(rrd.scalars(entity), e.energy_J)
        np.testing.assert_array_equal(rrd.index(entity, "sleeper"), e.sleepers)
        np.testing.assert_array_equal(rrd.index(entity, "chainage"), np.round(e.chainage_m * 1000).astype(int))
    dd = "hotspots/11/dd/up_passenger_300kmh"
    np.testing.assert_array_equal(rrd.scalars(dd), e300.dd_J)
    np.testing.assert_array_equal(rrd.index(dd, "sleeper"), e300.sleepers[:-1])
    bars = rrd.temporal["hotspots/11/energy_by_speed/up_passenger"]
    assert bars["speed_kmh"] == [200, 300]
    np.testing.assert_array_equal(bars["BarChart:values"][0], e200.energy_J)
    np.testing.assert_array_equal(bars["BarChart:values"][1], e300.energy_J)
    mdd = "hotspots/11/indicators/mdd/up_passenger"
    np.testing.assert_array_equal(rrd.index(mdd, "speed_kmh"), [200, 300])
    np.testing.assert_array_equal(rrd.scalars(mdd), [e200.mdd_J, e300.mdd_J])
    np.testing.assert_array_equal(rrd.scalars("hotspots/11/indicators/rms/up_passenger"), [e200.rms_J, e300.rms_J])


def test_rrd_time_histories(run: dict, rrd: rec.RrdContents) -> None:
    e = run["evaluations"][1]
    force = "hotspots/11/contact_force/up_passenger_300kmh"
    np.testing.assert_array_equal(rrd.scalars(force), e.contact_force_N)
    # the `time` timeline is a duration in integer ns
    np.testing.assert_allclose(rrd.index(force, "time"), e.contact_force_time_s, rtol=0, atol=1e-9)
    rail = "hotspots/11/displacement/rail/up_passenger_300kmh"
    np.testing.assert_array_equal(rrd.scalars(rail), e.rail_displacement_m)
    np.testing.assert_allclose(rrd.index(rail, "time"), e.history_time_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(
        rrd.scalars("hotspots/11/displacement/sleeper/up_passenger_300kmh"), e.sleeper_displacement_m
    )


def test_rrd_default_blueprint(rrd: rec.RrdContents) -> None:
    assert rrd.time_panel_timeline == "chainage"
    views = {(v["class"], v["origin"]) for v in rrd.views}
    assert ("TextDocument", "run/summary") in views
    assert ("TimeSeries", "tracks/L1/1") in views
    for hid in (11, 12):
        assert {
            ("TimeSeries", f"hotspots/{hid}/energy"),
            ("TimeSeries", f"hotspots/{hid}/dd"),
            ("BarChart", f"hotspots/{hid}/energy_by_speed"),
            ("TimeSeries", f"hotspots/{hid}/contact_force"),
            ("TimeSeries", f"hotspots/{hid}/displacement"),
        } <= views


def test_rrd_columns_equal_the_sdk_archetypes() -> None:
    """The writer's ready-made Arrow columns are what the SDK's archetypes build: same Arrow
    type (non-null flags included), same values, same component descriptor."""
    import rerun as rr

    values = np.array([0.5, -1.25, 3.0e-7, np.nan])
    (sdk_scalars,) = rr.Scalars.columns(scalars=values)
    ours = rerun_arrow.scalars_column(values)
    assert ours.component_descriptor() == sdk_scalars.component_descriptor()
    ours_arrow, sdk_arrow = ours.as_arrow_array(), sdk_scalars.as_arrow_array()
    assert ours_arrow.type == sdk_arrow.type
    assert ours_arrow.offsets.equals(sdk_arrow.offsets)
    np.testing.assert_array_equal(ours_arrow.flatten().to_numpy(), sdk_arrow.flatten().to_numpy())  # NaN == NaN

    (sdk_name,) = rr.SeriesLines.columns(names=["E_i up_freight_80kmh [J]"])
    (our_name,) = rerun_arrow.series_name("E_i up_freight_80kmh [J]")
    assert our_name.component_descriptor() == sdk_name.component_descriptor()
    assert our_name.as_arrow_array().equals(sdk_name.as_arrow_array())

    arrays = [np.array([1.0, 2.5, 0.125]), np.linspace(0.0, 1.0, 33), np.array([7.0])]
    ours_bars = rerun_arrow.BarValues().rows(arrays)
    sdk_bars = [rr.BarChart(a).as_component_batches()[0] for a in arrays]
    assert {b.component_descriptor() for b in sdk_bars} == {rr.BarChart.descriptor_values()}
    sdk_arrow = pa.concat_arrays([b.as_arrow_array() for b in sdk_bars])
    assert ours_bars.type == sdk_arrow.type
    assert ours_bars.equals(sdk_arrow)
    assert ours_bars.get_total_buffer_size() < 400 + 8 * sum(map(len, arrays))  # its own buffers only


def _same(a: object, b: object) -> bool:
    """Deep equality of read-back values, NaN equal to NaN."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (np.isnan(a) and np.isnan(b))
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def test_rrd_file_equals_one_written_through_the_archetypes(tmp_path: Path, run: dict,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """The same recording written the SDK's usual way — archetype constructors instead of the
    writer's own Arrow columns, ``rec.log`` / ``rec.send_columns`` per entity instead of
    batched ``Chunk.from_columns`` chunks: same contents, same chunks per entity."""
    import rerun as rr
    from rerun.chunk import RrdReader

    class DirectWriter:
        def __init__(self, stream: object) -> None:
            self.rec = stream

        def static(self, entity: str, columns: list) -> None:
            (names,) = columns  # the writer's only static columns: a series' legend name
            self.rec.log(entity, rr.SeriesLines(names=names.as_arrow_array().flatten()[0].as_py()), static=True)

        def temporal(self, entity: str, indexes: list, columns: list) -> None:
            self.rec.send_columns(entity, indexes=indexes, columns=columns)

        def flush(self) -> None:
            pass

    def chunks_per_entity(path: Path) -> dict[tuple[str, bool], int]:
        reader = RrdReader(path)
        out: dict[tuple[str, bool], int] = {}
        for chunk in reader.stream(store=reader.recordings()[0]):
            key = (chunk.entity_path, chunk.is_static)
            out[key] = out.get(key, 0) + 1
        return out

    monkeypatch.setattr(rerun_writer, "scalars_column", lambda values: list(rr.Scalars.columns(scalars=values))[0])
    monkeypatch.setattr(rerun_writer, "series_name", lambda name: list(rr.SeriesLines.columns(names=[name])))
    monkeypatch.setattr(rerun_writer, "ChunkWriter", DirectWriter)
    monkeypatch.setattr(rerun_arrow.BarValues, "rows", lambda self, arrays: pa.concat_arrays(
        [rr.BarChart(a).as_component_batches()[0].as_arrow_array() for a in arrays]))
    reference = write_rrd(tmp_path / "archetypes.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"])
    got, want = read_rrd(run["rrd"]), read_rrd(reference)
    assert got.entity_paths == want.entity_paths
    assert _same(got.temporal, want.temporal)
    assert _same(got.static, want.static)
    assert sorted(map(str, got.views)) == sorted(map(str, want.views))
    assert chunks_per_entity(run["rrd"]) == chunks_per_entity(reference)


def test_rrd_passes_rerun_rrd_verify(tmp_path: Path, run: dict) -> None:
    """The SDK's own checker (``rerun rrd verify``) loads and interprets the file without error.
    Run with a throw-away home whose Rerun analytics are off (the CLI writes its analytics
    config on first use)."""
    import os
    import subprocess
    import sys

    cli = Path(sys.executable).with_name("rerun")
    if not cli.is_file():
        pytest.skip("no rerun executable next to this Python")
    config = tmp_path / "config"
    (config / "rerun").mkdir(parents=True)
    (config / "rerun" / "analytics.json").write_text(json.dumps({"analytics_enabled": False}), encoding="utf-8")
    env = {**os.environ, "HOME": str(tmp_path), "XDG_CONFIG_HOME": str(config),
           "XDG_DATA_HOME": str(tmp_path / "data"), "RERUN_ANALYTICS": "0"}  # fmt: skip
    result = subprocess.run([str(cli), "rrd", "verify", str(run["rrd"])], env=env, capture_output=True, text=True,
                            timeout=120, check=False)  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "verified without error" in result.stdout + result.stderr


def test_rrd_recording_id_follows_run_key(tmp_path: Path, run: dict) -> None:
    again = write_rrd(tmp_path / "again.rrd", run["summary"], run["tracks"][:1], [], {})
    assert read_rrd(again).recording_id == read_rrd(run["rrd"]).recording_id


def test_hotspot_order_follows_ranking(run: dict) -> None:
    assert rec.hotspot_order(run["summary"], run["evaluations"], run["ids"]) == [11, 12]
    unranked = replace(run["summary"], top=[])
    assert rec.hotspot_order(unranked, run["evaluations"], run["ids"])[0] in (11, 12)


# --------------------------------------------------------------------------------------
# trackdeg replay
# --------------------------------------------------------------------------------------
def test_replay_headless_prints_how_to_open(monkeypatch: pytest.MonkeyPatch, run: dict) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    launched: list[list[str]] = []
    monkeypatch.setattr("trackdeg.cli.replay._launch_viewer", lambda cmd: launched.append(cmd) or 0)
    result = runner.invoke(app, ["replay", str(run["rrd"])])
    assert result.exit_code == 0, result.output
    assert f"rerun {run['rrd']}" in result.output
    assert "rerun rrd stats" in result.output
    assert launched == []


def test_replay_with_display_starts_viewer(monkeypatch: pytest.MonkeyPatch, run: dict) -> None:
    monkeypatch.setenv("DISPLAY", ":0")
    launched: list[list[str]] = []
    monkeypatch.setattr("trackdeg.cli.replay._launch_viewer", lambda cmd: launched.append(cmd) or 0)
    result = runner.invoke(app, ["replay", str(run["rrd"])])
    assert result.exit_code == 0, result.output
    (command,) = launched
    assert command[-1] == str(run["rrd"])
    assert "rerun" in " ".join(command)
    result = runner.invoke(app, ["replay", "--print", str(run["rrd"])])
    assert result.exit_code == 0
    assert len(launched) == 1


def test_replay_bad_files_exit_2(tmp_path: Path, run: dict) -> None:
    result = runner.invoke(app, ["replay", str(tmp_path / "missing.rrd")])
    assert result.exit_code == 2
    assert "no such file" in result.output
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording")
    result = runner.invoke(app, ["replay", str(junk)])
    assert result.exit_code == 2
    assert "not a Rerun recording" in result.output


# --------------------------------------------------------------------------------------
# The pipeline's records (trackdeg.pipeline.recording_inputs) with the store's one ranking
# --------------------------------------------------------------------------------------
def test_run_records_top_is_the_store_ranking(tmp_path: Path, run: dict) -> None:
    from types import SimpleNamespace

    from trackdeg.pipeline.recording_inputs import run_records
    from trackdeg.store import HotspotInput, RunInput
    from trackdeg.store.write import rank

    e = run["evaluations"][0]
    t = run["tracks"][0]
    profile = SimpleNamespace(line_id=t.line_id, track=t.track, sleeper=tuple(t.sleeper.tolist()),
                              chainage_m=tuple(t.chainage_m.tolist()),
                              stiffness_MN_per_m=tuple(t.stiffness_MN_per_m.tolist()),
                              baseline_MN_per_m=tuple(t.baseline_MN_per_m.tolist()), r=tuple(t.r.tolist()))  # fmt: skip
    mapped = SimpleNamespace(profiles={("L1", "1"): profile})
    up, down = e, replace(e, section_key=e.section_key.replace("/up", "/down"), direction="down", mdd_J=2 * e.mdd_J)
    evaluations = [up, down]
    hotspots = [HotspotInput(key=x.section_key, line_id="L1", track="1", first_sleeper=120, last_sleeper=120,
                             chainage_m=1072.0, n1=N1, n2=1, n3=N3, r_values=(0.25,),
                             baseline_stiffness_MN_per_m=50.0, direction=x.direction) for x in evaluations]  # fmt: skip
    inputs = SimpleNamespace(
        run=RunInput(input_hashes={"profile": "0" * 64}, parameters={}, solver_version="1",
                     started_at=datetime(2026, 12, 14, 20, tzinfo=UTC), timings={"solve_s": 1.5}),
        tracks=[object()], hotspots=hotspots, evaluations=evaluations,
    )  # fmt: skip
    ids = {up.section_key: 41, down.section_key: 42}
    ranking = rank(hotspots, evaluations)
    summary, tracks, records = run_records(mapped, evaluations, inputs, ranking, run_id=5, run_key="abc",
                                           hotspot_ids=ids)  # fmt: skip
    assert (summary.run_id, summary.n_tracks, summary.n_hotspots, summary.n_evaluations) == (5, 1, 2, 2)
    assert summary.created_at == datetime(2026, 12, 14, 20, tzinfo=UTC)
    assert summary.timings == {"solve_s": 1.5}
    # the store's ranking (issue 15): the two directions are one physical hotspot, ranked once,
    # under its worst direction (the `down` section has twice the MDD at the same traffic)
    assert [(r["rank"], r["hotspot_id"], r["direction"]) for r in summary.top] == [(1, 42, "down")]
    assert [r["score_J_per_year"] for r in summary.top] == [s.score_J_per_year for s in ranking]
    assert ranking[0].score_J_per_year == pytest.approx(3 * e.mdd_J * e.axles_per_day * 365, rel=1e-12)
    assert records == evaluations
    np.testing.assert_array_equal(tracks[0].stiffness_MN_per_m, t.stiffness_MN_per_m)
    paths = rec.recording_paths(tmp_path, summary.run_id)
    write_mcap(paths[0], summary, tracks, records, ids)
    write_rrd(paths[1], summary, tracks, records, ids)
    assert read_mcap(paths[0])["/run/summary"][0]["top"][0]["hotspot_key"] == down.section_key
    assert {v["origin"] for v in read_rrd(paths[1]).views if v["class"] == "BarChart"} == {
        "hotspots/42/energy_by_speed", "hotspots/41/energy_by_speed"}  # fmt: skip
    assert rec.hotspot_order(summary, records, ids) == [42, 41]


# --------------------------------------------------------------------------------------
# A recording in part files (issue 17: the Rerun writer's memory bounded by a part)
# --------------------------------------------------------------------------------------
def test_rrd_in_parts_reads_as_the_one_file_recording(tmp_path: Path, run: dict, rrd: rec.RrdContents) -> None:
    """Written one hotspot per file (``part_evaluations=1``: a part holds whole hotspots, so the
    first holds both evaluations of hotspot 11), the files read back together as exactly the
    one-file recording: the same recording id, entities, values, timelines and blueprint. The
    first file alone holds the summary, the tracks and the first hotspot; the part holds only
    the second; each is a complete Rerun recording."""
    files = rec.write_rrd_parts(tmp_path / "p.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"],
                                part_evaluations=1)
    assert files == [tmp_path / "p.rrd", tmp_path / "p.part-002.rrd"]
    assert rec.rrd_parts_of(files[0]) == files[1:]
    together = read_rrd(files[0])
    assert together.recording_id == rrd.recording_id
    assert together.application_id == rrd.application_id
    assert _same(together.temporal, rrd.temporal)
    assert _same(together.static, rrd.static)
    assert together.timelines == rrd.timelines
    def views(contents: rec.RrdContents) -> list[list[tuple[str, str]]]:
        return sorted(sorted(v.items()) for v in contents.views)

    assert views(together) == views(rrd)
    assert together.time_panel_timeline == rrd.time_panel_timeline
    first = read_rrd(files[0], with_parts=False)
    assert "run/summary" in first.static
    assert any(e.startswith("tracks/") for e in first.entity_paths)
    assert any(e.startswith("hotspots/11/") for e in first.entity_paths)
    assert not any(e.startswith("hotspots/12/") for e in first.entity_paths)
    assert rec.check_rrd(files[1]) == 1
    part = read_rrd(files[1], with_parts=False)
    assert part.recording_id == rrd.recording_id
    assert {e.split("/")[0] for e in part.entity_paths} == {"hotspots"}
    assert all(e.startswith("hotspots/12/") for e in part.entity_paths)
    assert not list(tmp_path.glob(".*partial"))


def test_rrd_parts_default_keeps_a_small_run_in_one_file(tmp_path: Path, run: dict) -> None:
    """Up to RRD_PART_EVALUATIONS evaluations the recording is one file, as before."""
    files = rec.write_rrd_parts(tmp_path / "one.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"])
    assert files == [tmp_path / "one.rrd"]
    assert rec.RRD_PART_EVALUATIONS >= 965  # the 100 km benchmark network stays one file
    assert rec.rrd_parts_of(files[0]) == []
    with pytest.raises(ValueError, match="part_evaluations"):
        rec.write_rrd_parts(tmp_path / "x.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"],
                            part_evaluations=0)


def test_rrd_parts_failed_write_leaves_no_file(tmp_path: Path, run: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """A writer that fails in its second part removes the first file too: no partial recording."""
    real = rerun_writer._log_hotspot

    def fail_on_12(out, hid, evals, bars):  # type: ignore[no-untyped-def]
        if hid == 12:
            raise RuntimeError("disk full")
        real(out, hid, evals, bars)

    monkeypatch.setattr(rerun_writer, "_log_hotspot", fail_on_12)
    with pytest.raises(RuntimeError, match="disk full"):
        rec.write_rrd_parts(tmp_path / "f.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"],
                            part_evaluations=1)
    assert list(tmp_path.iterdir()) == []


def test_rrd_parts_of_matches_only_its_own_parts(tmp_path: Path) -> None:
    """``<stem>.part-NNN.rrd`` (the canonical three-digit name of parts 2, 3, ...) of this stem,
    in part order; not another run's, not a temporary file, not a two- or four-digit spelling of
    a part number (one file per part), not part 0 or 1 (the first file is the .rrd itself)."""
    for name in ("run-1.part-010.rrd", "run-1.part-002.rrd", "run-1.part-02.rrd", "run-10.part-002.rrd",
                 ".run-1.part-003.rrd.123.abc.partial", "run-1.part-003.rrd.bak", "run-1.rrd",
                 "run-1.part-0002.rrd", "run-1.part-001.rrd", "run-1.part-000.rrd"):
        (tmp_path / name).write_bytes(b"")
    assert rec.rrd_parts_of(tmp_path / "run-1.rrd") == [tmp_path / "run-1.part-002.rrd",
                                                        tmp_path / "run-1.part-010.rrd"]
    assert rec.rrd_part_path(tmp_path / "run-1.rrd", 2) == tmp_path / "run-1.part-002.rrd"
    with pytest.raises(ValueError, match="numbered from 2"):
        rec.rrd_part_path(tmp_path / "run-1.rrd", 1)


def test_read_rrd_refuses_a_part_of_another_recording(tmp_path: Path, run: dict) -> None:
    """A part file beside the recording that carries another recording id is an error, not merged."""
    main = write_rrd(tmp_path / "m.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"])
    other = replace(run["summary"], run_key="z" * 64)
    write_rrd(tmp_path / "m.part-002.rrd", other, run["tracks"][:1], [], {})
    with pytest.raises(RecordingError, match="another recording"):
        read_rrd(main)
    assert read_rrd(main, with_parts=False).recording_id == read_rrd(run["rrd"]).recording_id


def test_replay_opens_every_part(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, run: dict) -> None:
    """``trackdeg replay`` checks the part files and gives the viewer (or, headless, the printed
    command) the first file and every part."""
    files = rec.write_rrd_parts(tmp_path / "p.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"],
                                part_evaluations=1)
    launched: list[list[str]] = []
    monkeypatch.setattr("trackdeg.cli.replay._launch_viewer", lambda cmd: launched.append(cmd) or 0)
    monkeypatch.setenv("DISPLAY", ":0")
    result = runner.invoke(app, ["replay", str(files[0])])
    assert result.exit_code == 0, result.output
    assert launched[0][-2:] == [str(f) for f in files]
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    result = runner.invoke(app, ["replay", str(files[0])])
    assert result.exit_code == 0, result.output
    assert f"rerun {files[0]} {files[1]}" in result.output
    files[1].write_bytes(b"not a recording")  # a damaged part is refused like a damaged file
    result = runner.invoke(app, ["replay", str(files[0])])
    assert result.exit_code == 2
    assert "p.part-002.rrd" in result.output


def test_publish_recordings_moves_parts_and_drops_stale_ones(tmp_path: Path, run: dict) -> None:
    """Publishing a recording in parts moves every part into the output folder and removes part
    files of an earlier recording of the same name that this one does not have."""
    from trackdeg.pipeline import steps
    from trackdeg.pipeline.results import RecordingPaths

    out = tmp_path / "out"
    stage = steps.staging_dir_for(out, "k" * 64)
    mcap, rrd_path = rec.recording_paths(stage, 7, "k" * 64)
    write_mcap(mcap, run["summary"], run["tracks"], run["evaluations"], run["ids"])
    files = rec.write_rrd_parts(rrd_path, run["summary"], run["tracks"], run["evaluations"], run["ids"],
                                part_evaluations=1)
    stale = rec.rrd_part_path(out / rrd_path.name, 3)
    stale.write_bytes(b"an earlier run's part")
    published = steps.publish_recordings(RecordingPaths(mcap, files[0], tuple(files[1:])), out)
    assert published.rrd == out / rrd_path.name
    assert published.rrd_parts == (out / files[1].name,)
    assert published.rrd_files == (published.rrd, *published.rrd_parts)
    assert not stale.exists()
    assert not stage.exists()
    assert _same(read_rrd(published.rrd).temporal, read_rrd(run["rrd"]).temporal)


def test_rrd_written_over_a_recording_in_more_parts_drops_its_extra_parts(tmp_path: Path, run: dict,
                                                                       rrd: rec.RrdContents) -> None:
    """Writing a recording where one of the same name in more parts lies: its extra parts are
    removed, so the files read back as the new recording alone (no duplicated rows)."""
    target = tmp_path / "o.rrd"
    rec.write_rrd_parts(target, run["summary"], run["tracks"], run["evaluations"], run["ids"], part_evaluations=1)
    assert len(rec.rrd_parts_of(target)) == 1
    assert write_rrd(target, run["summary"], run["tracks"], run["evaluations"], run["ids"]) == target
    assert rec.rrd_parts_of(target) == []
    assert _same(read_rrd(target).temporal, rrd.temporal)


def test_rrd_failed_write_over_a_recording_leaves_it_as_it_was(tmp_path: Path, run: dict,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A write that fails where a recording of the same name lies removes only its own
    temporary files: the earlier first file and its parts stay, byte for byte."""
    target = tmp_path / "k.rrd"
    files = rec.write_rrd_parts(target, run["summary"], run["tracks"], run["evaluations"], run["ids"],
                                part_evaluations=1)
    before = {f.name: f.read_bytes() for f in files}

    def fail(*args: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(rerun_writer, "_log_hotspot", fail)
    with pytest.raises(RuntimeError, match="disk full"):
        write_rrd(target, run["summary"], run["tracks"], run["evaluations"], run["ids"])
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir()} == before


def test_replay_refuses_a_part_of_another_recording(tmp_path: Path, run: dict) -> None:
    """A part file beside the recording with another recording id: exit 2, naming the part."""
    main = write_rrd(tmp_path / "r.rrd", run["summary"], run["tracks"], run["evaluations"], run["ids"])
    write_rrd(tmp_path / "r.part-002.rrd", replace(run["summary"], run_key="q" * 64), run["tracks"][:1], [], {})
    result = runner.invoke(app, ["replay", "--print", str(main)])
    assert result.exit_code == 2
    assert "r.part-002.rrd" in result.output
    assert "another recording" in result.output
    with pytest.raises(RecordingError, match="another recording"):
        rec.check_rrd_set(main)
