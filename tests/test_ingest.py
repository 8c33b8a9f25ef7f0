"""Input contract: every bad-input case of issue 3 is reported with file, row and column."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import trackdeg
from trackdeg.core.params import BALLAST_DAMPING_RATIO
from trackdeg.errors import MAX_SHOWN, InputError
from trackdeg.io.columns import PROFILE_VARIABLE_MAP, column_specs
from trackdeg.io.problems import ProblemLog
from trackdeg.io.readers import iter_profile, read_operations, read_profile
from trackdeg.io.schemas import SCHEMA_VERSION, load_schema, row_validator, schemas_dir

HEADER = "line_id,track,sleeper,chainage_m,support_stiffness_MN_per_m\n"
OPS_HEADER = "line_id,track,traffic,speed_kmh,unsprung_mass_kg,wheel_load_kN,axles_per_day\n"


def profile_text(n: int = 10, k: float = 50.0, spacing: float = 0.6, line: str = "A",
                 track: str = "1", first: int = 1) -> str:
    return "".join(f"{line},{track},{first + i},{100 + i * spacing:.3f},{k}\n" for i in range(n))


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def errors_of(path: Path, operations=None) -> InputError:
    with pytest.raises(InputError) as info:
        read_profile(path, operations)
    return info.value


def ops_tracks(tmp_path: Path, text: str = OPS_HEADER + "A,1,ic,140,900,85,3000\n"):
    _, meta = read_operations(write(tmp_path, "ops.csv", text))
    return meta["tracks"]


# -- schemas -----------------------------------------------------------------------------
class NetworkUsed(AssertionError):
    """Raised by the socket functions while a test has switched the network off."""


@pytest.fixture
def no_network(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every attempt to resolve a host or open a connection raises :class:`NetworkUsed`."""

    def blocked(*args: object, **kwargs: object) -> None:
        raise NetworkUsed(f"network access while offline: {args!r}")

    monkeypatch.setattr(socket, "create_connection", blocked)
    monkeypatch.setattr(socket, "getaddrinfo", blocked)
    monkeypatch.setattr(socket.socket, "connect", blocked)
    monkeypatch.setattr(socket.socket, "connect_ex", blocked)


def _refs(node: object) -> list[str]:
    """Every ``$ref`` in a schema."""
    if isinstance(node, dict):
        own = [node["$ref"]] if isinstance(node.get("$ref"), str) else []
        return own + [r for v in node.values() for r in _refs(v)]
    if isinstance(node, list):
        return [r for v in node for r in _refs(v)]
    return []


@pytest.mark.usefixtures("no_network")
def test_schemas_are_valid_json_schema_and_load_offline() -> None:
    import jsonschema
    import referencing
    import referencing.exceptions
    from referencing.jsonschema import DRAFT202012

    with pytest.raises(NetworkUsed):  # the guard is on
        socket.create_connection(("json-schema.org", 443), timeout=1)
    paths = sorted((schemas_dir() / SCHEMA_VERSION).glob("*.schema.json"))
    names = [p.name.removesuffix(".schema.json") for p in paths]
    assert {"profile", "operations", "case", "mcap_run_summary", "mcap_stiffness",
            "mcap_dissipation", "mcap_response"} <= set(names)
    schemas = {n: load_schema(n) for n in names}
    for path, name in zip(paths, names, strict=True):
        assert schemas[name] == json.loads(path.read_text(encoding="utf-8"))
        assert schemas[name]["$id"].endswith(f"{SCHEMA_VERSION}/{name}.schema.json")

    def retrieve(uri: str) -> referencing.Resource:
        raise referencing.exceptions.NoSuchResource(ref=uri)  # nothing is fetched

    registry = referencing.Registry(retrieve=retrieve).with_resources(
        (s["$id"], DRAFT202012.create_resource(s)) for s in schemas.values())
    for name, schema in schemas.items():
        cls = jsonschema.validators.validator_for(schema, default=None)
        # the $schema is known locally (a library may register its own validator class for the
        # same draft, as Prefect does once imported: the metaschema is what counts)
        assert cls is not None, name
        assert cls.META_SCHEMA["$id"] == jsonschema.Draft202012Validator.META_SCHEMA["$id"], name
        cls.check_schema(schema)  # against the metaschema bundled with jsonschema
        resolver = registry.resolver(base_uri=schema["$id"])
        for ref in _refs(schema):
            resolver.lookup(ref)  # raises Unresolvable for a $ref that would need the network
        validator = cls(schema, registry=registry)
        assert list(validator.iter_errors({})), name  # every schema requires keys
    for name in ("profile", "operations"):
        validator = row_validator(name)  # check_schema against Draft 2020-12
        assert validator.schema["required"]


def test_schemas_dir_is_inside_the_installed_package() -> None:
    from importlib.resources import files

    package = Path(trackdeg.__file__).resolve().parent
    assert schemas_dir() == package / "io" / "schemas"
    packaged = files("trackdeg.io.schemas") / SCHEMA_VERSION / "profile.schema.json"
    assert packaged.is_file()
    assert json.loads(packaged.read_text(encoding="utf-8")) == load_schema("profile")


def test_schema_and_column_checks_agree_on_a_row() -> None:
    validator = row_validator("profile")
    good = {"line_id": "A", "track": "1", "sleeper": 3, "chainage_m": 1.2,
            "support_stiffness_MN_per_m": 50.0}
    assert validator.is_valid(good)
    for bad_value in (0.0, -1.0, 0.5, 5000.0):
        assert not validator.is_valid({**good, "support_stiffness_MN_per_m": bad_value})


def test_variable_map_and_si_factors_from_schema() -> None:
    specs = column_specs("profile")
    assert PROFILE_VARIABLE_MAP["support_stiffness_MN_per_m"] == "ballast_stiffness"
    assert specs["support_stiffness_MN_per_m"].si_factor == 1e6  # MN/m -> N/m
    assert specs["support_damping_kNs_per_m"].si_factor == 1e3  # kNs/m -> N s/m
    assert column_specs("operations")["speed_kmh"].si_factor == pytest.approx(1 / 3.6)


# -- good files ----------------------------------------------------------------------------
def test_good_profile_in_si_units(tmp_path: Path) -> None:
    path = write(tmp_path, "p.csv", HEADER + profile_text(5, k=42.0))
    data, meta = read_profile(path)
    assert data["ballast_stiffness"].tolist() == [42e6] * 5  # 42 MN/m in N/m
    assert data["row"].tolist() == [2, 3, 4, 5, 6]  # header = row 1
    assert meta["tracks"] == [("A", "1")]
    assert meta["warnings"] == []


def test_parquet_profile_equals_csv(tmp_path: Path) -> None:
    csv = write(tmp_path, "p.csv", HEADER + profile_text(20, k=55.5))
    pq = tmp_path / "p.parquet"
    pd.read_csv(csv, dtype={"track": str}).to_parquet(pq)
    a, _ = read_profile(csv)
    b, _ = read_profile(pq, chunk_rows=7)
    pd.testing.assert_frame_equal(a, b)


def test_optional_columns_converted_to_si(tmp_path: Path) -> None:
    text = (HEADER.strip() + ",support_damping_kNs_per_m,pad_stiffness_MN_per_m,sleeper_mass_kg\n"
            "A,1,1,0.0,50,60,180,140\nA,1,2,0.6,50,,,\n")
    data, _ = read_profile(write(tmp_path, "p.csv", text))
    assert data["ballast_damping"].iloc[0] == 60e3  # kNs/m -> N s/m
    assert data["pad_stiffness"].iloc[0] == 180e6  # MN/m -> N/m
    assert data["sleeper_mass"].iloc[0] == 140.0
    assert np.isnan(data["pad_stiffness"].iloc[1])  # empty optional cell = not given


def test_good_operations_in_si_units_and_table1_defaults(tmp_path: Path) -> None:
    text = (OPS_HEADER.strip() + ",rail_profile,sleeper_spacing_m,direction\n"
            "A,1,freight,80,1200,110,1000,60E1,0.65,up\nA,1,hs,300,900,85,2000,,,\n"
            "A,2,ic,140,900,85,3000,,,\n")
    data, meta = read_operations(write(tmp_path, "ops.csv", text))
    assert data["speed"].iloc[1] == pytest.approx(300 / 3.6)  # km/h -> m/s
    assert data["wheel_load"].iloc[0] == 110e3  # kN -> N
    t1, t2 = meta["tracks"][("A", "1")], meta["tracks"][("A", "2")]
    assert (t1.rail.name, t1.sleeper_spacing, t1.direction) == ("60E1", 0.65, "up")
    assert t1.fastest().name == "hs"
    assert (t2.rail.name, t2.sleeper_spacing, t2.direction, t2.pad_stiffness) == ("54E1", 0.6, "both", 200e6)
    assert t2.support(50e6).ballast_damping == pytest.approx(50e6 * BALLAST_DAMPING_RATIO)
    assert pytest.approx(55e3 / 50e6) == BALLAST_DAMPING_RATIO


# -- bad profiles: one test per case ------------------------------------------------------
def test_missing_column_suggests_closest_name(tmp_path: Path) -> None:
    text = HEADER.replace("support_stiffness_MN_per_m", "support_stifness_MN_per_m")
    err = errors_of(write(tmp_path, "p.csv", text + profile_text(3)))
    (p,) = err.problems
    assert (p.row, p.column) == (1, "support_stiffness_MN_per_m")
    assert "did you mean 'support_stifness_MN_per_m'" in p.message
    assert "p.csv, row 1, column 'support_stiffness_MN_per_m'" in str(err)


def test_missing_column_without_lookalike(tmp_path: Path) -> None:
    text = "line_id,track,sleeper,support_stiffness_MN_per_m\nA,1,1,50\n"
    err = errors_of(write(tmp_path, "p.csv", text))
    assert [p.column for p in err.problems] == ["chainage_m"]
    assert "missing" in err.problems[0].message


def test_wrong_type(tmp_path: Path) -> None:
    body = profile_text(4).splitlines(keepends=True)
    body[2] = "A,1,3,101.2,fifty\n"
    body[3] = "A,1,4.5,101.8,50\n"
    err = errors_of(write(tmp_path, "p.csv", HEADER + "".join(body)))
    found = {(p.row, p.column): p.message for p in err.problems}
    assert "'fifty' is not a number" in found[(4, "support_stiffness_MN_per_m")]
    assert "4.5 is not an integer" in found[(5, "sleeper")]


def test_empty_file(tmp_path: Path) -> None:
    err = errors_of(write(tmp_path, "p.csv", ""))
    assert "empty" in err.problems[0].message
    err = errors_of(write(tmp_path, "h.csv", HEADER))
    assert "no data rows" in err.problems[0].message


def test_nan_and_inf(tmp_path: Path) -> None:
    body = profile_text(5).splitlines(keepends=True)
    body[1] = "A,1,2,100.6,nan\n"
    body[2] = "A,1,3,100.2,inf\n"
    body[3] = "A,1,4,,50\n"
    err = errors_of(write(tmp_path, "p.csv", HEADER + "".join(body)))
    found = {(p.row, p.column): p.message for p in err.problems}
    assert "missing value" in found[(3, "support_stiffness_MN_per_m")]
    assert "not finite" in found[(4, "support_stiffness_MN_per_m")]
    assert "missing value" in found[(5, "chainage_m")]


def test_non_positive_stiffness(tmp_path: Path) -> None:
    body = profile_text(3).splitlines(keepends=True)
    body[0] = "A,1,1,100.0,0\n"
    body[1] = "A,1,2,100.6,-20\n"
    err = errors_of(write(tmp_path, "p.csv", HEADER + "".join(body)))
    assert [(p.row, p.column) for p in err.problems] == [(2, "support_stiffness_MN_per_m"),
                                                         (3, "support_stiffness_MN_per_m")]
    assert all("non-positive" in p.message for p in err.problems)


@pytest.mark.parametrize(("value", "hint"), [("50000000", "looks like N/m"),
                                             ("50000", "looks like kN/m"),
                                             ("0.05", "looks like GN/m"),
                                             ("2500", "")])
def test_implausible_stiffness_names_the_likely_unit(tmp_path: Path, value: str, hint: str) -> None:
    body = profile_text(3).splitlines(keepends=True)
    body[1] = f"A,1,2,100.6,{value}\n"
    (p,) = errors_of(write(tmp_path, "p.csv", HEADER + "".join(body))).problems
    assert (p.row, p.column) == (3, "support_stiffness_MN_per_m")
    assert "implausible" in p.message
    assert "outside 1-2000 MN/m" in p.message
    assert hint in p.message


def test_duplicate_sleeper(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\nA,1,2,100.6,50\nA,1,2,100.6,50\nA,1,3,101.2,50\n"
    (p,) = errors_of(write(tmp_path, "p.csv", text)).problems
    assert (p.row, p.column) == (4, "sleeper")
    assert "duplicate sleeper 2" in p.message
    assert "row 3" in p.message


def test_gap_in_numbering_is_a_warning(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\nA,1,2,100.6,50\nA,1,6,103.0,50\nA,1,7,103.6,50\n"
    data, meta = read_profile(write(tmp_path, "p.csv", text))
    (w,) = meta["warnings"]
    assert (w.row, w.column, w.severity) == (4, "sleeper", "warning")
    assert "sleepers 3-5 missing (3 sleepers" in w.message
    assert "not bridged" in w.message
    assert len(data) == 4
    (track,) = iter_profile(write(tmp_path, "p2.csv", text))
    assert [(s.start, s.stop) for s in track.segments()] == [(0, 2), (2, 4)]


def test_chainage_not_increasing(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\nA,1,2,100.6,50\nA,1,3,100.6,50\nA,1,4,100.1,50\n"
    err = errors_of(write(tmp_path, "p.csv", text))
    rows = [(p.row, p.column) for p in err.problems if "not increasing" in p.message]
    assert rows == [(4, "chainage_m"), (5, "chainage_m")]


def test_spacing_off_the_track_design(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\nA,1,2,100.6,50\nA,1,3,101.6,50\nA,1,4,102.2,50\n"
    path = write(tmp_path, "p.csv", text)
    (p,) = errors_of(path).problems  # 1.0 m vs the Table 1 nominal 0.6 m
    assert (p.row, p.column) == (4, "chainage_m")
    assert "more than 25%" in p.message
    ops = ops_tracks(tmp_path, OPS_HEADER.strip() + ",sleeper_spacing_m\nA,1,ic,140,900,85,1,0.9\n")
    err = errors_of(path, ops)  # now 0.6 m steps are off the track's 0.9 m
    assert {p.row for p in err.problems} == {3, 5}
    assert all("sleeper_spacing_m 0.9 m" in p.message for p in err.problems)


def test_track_without_operations_rows(tmp_path: Path) -> None:
    text = HEADER + profile_text(3) + profile_text(3, track="2")
    ops = ops_tracks(tmp_path)
    (p,) = errors_of(write(tmp_path, "p.csv", text), ops).problems
    assert (p.row, p.column) == (5, "track")
    assert "no rows in the operations file" in p.message


def test_wrong_encoding(tmp_path: Path) -> None:
    latin1 = (HEADER + "A,1,1,100.0,50\nZürich,1,2,100.6,50\n").encode("latin-1")
    (p,) = errors_of(write(tmp_path, "p.csv", latin1)).problems
    assert p.row == 3
    assert "encoding" in p.message
    assert "UTF-8" in p.message
    utf16 = (HEADER + "A,1,1,100.0,50\n").encode("utf-16")
    assert "UTF-16" in errors_of(write(tmp_path, "u.csv", utf16)).problems[0].message


def test_utf8_bom_is_accepted(tmp_path: Path) -> None:
    data, _ = read_profile(write(tmp_path, "p.csv", ("\ufeff" + HEADER + profile_text(3)).encode()))
    assert len(data) == 3


@pytest.mark.parametrize("delimiter", [";", "\t"])
def test_wrong_delimiter(tmp_path: Path, delimiter: str) -> None:
    text = (HEADER + profile_text(3)).replace(",", delimiter)
    (p,) = errors_of(write(tmp_path, "p.csv", text)).problems
    assert p.row == 1
    assert "wrong delimiter" in p.message


def test_decimal_comma_extra_fields(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\nA,1,2,100.6,50,3\n"
    (p,) = errors_of(write(tmp_path, "p.csv", text)).problems
    assert p.row == 3
    assert "fields where the header has 5" in p.message


def test_tracks_must_be_contiguous(tmp_path: Path) -> None:
    text = HEADER + profile_text(2) + profile_text(2, track="2") + profile_text(2, first=3)
    err = errors_of(write(tmp_path, "p.csv", text))
    assert any("not contiguous" in p.message and p.row == 6 for p in err.problems)


def test_rows_within_a_track_may_be_unordered(tmp_path: Path) -> None:
    lines = profile_text(4).splitlines(keepends=True)
    data, _ = read_profile(write(tmp_path, "p.csv", HEADER + "".join(lines[::-1])))
    assert data["sleeper"].tolist() == [1, 2, 3, 4]
    assert data["row"].tolist() == [5, 4, 3, 2]


def test_all_problems_at_once_capped_with_a_count(tmp_path: Path) -> None:
    text = HEADER + "".join(f"A,1,{i},{i * 0.6:.2f},-1\n" for i in range(1, 301))
    err = errors_of(write(tmp_path, "p.csv", text))
    assert err.count == 300
    message = str(err)
    assert message.startswith("300 input problems")
    assert message.count("non-positive") == MAX_SHOWN
    assert "... and 250 more (300 in all)" in message


def test_problems_found_across_chunks(tmp_path: Path) -> None:
    body = profile_text(50).splitlines(keepends=True)
    body[7] = "A,1,8,104.2,-5\n"
    body[41] = "A,1,42,124.6,x\n"
    with pytest.raises(InputError) as info:
        read_profile(write(tmp_path, "p.csv", HEADER + "".join(body)), chunk_rows=10)
    assert [p.row for p in info.value.problems] == [9, 43]


def test_unknown_column_warns(tmp_path: Path) -> None:
    text = HEADER.strip() + ",pad_stifness_MN_per_m\n" + "A,1,1,100.0,50,200\n"
    _, meta = read_profile(write(tmp_path, "p.csv", text))
    (w,) = meta["warnings"]
    assert w.column == "pad_stifness_MN_per_m"
    assert "did you mean 'pad_stiffness_MN_per_m'" in w.message


def test_suspect_low_stiffness_warns(tmp_path: Path) -> None:
    body = profile_text(3).splitlines(keepends=True)
    body[1] = "A,1,2,100.6,1.5\n"
    _, meta = read_profile(write(tmp_path, "p.csv", HEADER + "".join(body)))
    (w,) = meta["warnings"]
    assert (w.row, w.severity) == (3, "warning")


def test_missing_text_value(tmp_path: Path) -> None:
    text = HEADER + "A,1,1,100.0,50\n,1,2,100.6,50\n"
    (p,) = errors_of(write(tmp_path, "p.csv", text)).problems
    assert (p.row, p.column) == (3, "line_id")


# -- bad operations --------------------------------------------------------------------------
def ops_errors(tmp_path: Path, text: str) -> InputError:
    with pytest.raises(InputError) as info:
        read_operations(write(tmp_path, "ops.csv", text))
    return info.value


@pytest.mark.parametrize("speed", ["0", "-10", "400", "450"])
def test_speed_out_of_range(tmp_path: Path, speed: str) -> None:
    (p,) = ops_errors(tmp_path, OPS_HEADER + f"A,1,ic,{speed},900,85,3000\n").problems
    assert (p.file.endswith("ops.csv"), p.row, p.column) == (True, 2, "speed_kmh")


def test_speed_above_paper_range_warns(tmp_path: Path) -> None:
    _, meta = read_operations(write(tmp_path, "ops.csv", OPS_HEADER + "A,1,hs,350,900,85,1\n"))
    assert [w.column for w in meta["warnings"]] == ["speed_kmh"]


def test_unknown_rail_profile(tmp_path: Path) -> None:
    text = OPS_HEADER.strip() + ",rail_profile\nA,1,ic,140,900,85,1,60e1\nA,2,ic,140,900,85,1,UIC60\n"
    err = ops_errors(tmp_path, text)
    assert [(p.row, p.column) for p in err.problems] == [(2, "rail_profile"), (3, "rail_profile")]
    assert "did you mean '60E1'" in err.problems[0].message
    assert "valid: 54E1, 60E1" in err.problems[1].message


def test_unknown_direction_and_disagreeing_design(tmp_path: Path) -> None:
    text = (OPS_HEADER.strip() + ",sleeper_spacing_m,direction\n"
            "A,1,ic,140,900,85,1,0.6,sideways\nA,2,ic,140,900,85,1,0.6,up\n"
            "A,2,fr,80,1200,110,1,0.65,up\n")
    err = ops_errors(tmp_path, text)
    cols = {(p.row, p.column) for p in err.problems}
    assert (2, "direction") in cols
    assert (3, "sleeper_spacing_m") in cols


def test_duplicate_traffic_class(tmp_path: Path) -> None:
    text = OPS_HEADER + "A,1,ic,140,900,85,1\nA,1,ic,160,900,85,1\n"
    (p,) = ops_errors(tmp_path, text).problems
    assert (p.row, p.column) == (3, "traffic")


def test_operations_missing_column_and_empty(tmp_path: Path) -> None:
    text = OPS_HEADER.replace("speed_kmh", "speed_km_h") + "A,1,ic,140,900,85,1\n"
    (p,) = ops_errors(tmp_path, text).problems
    assert p.column == "speed_kmh"
    assert "did you mean 'speed_km_h'" in p.message
    assert "no data rows" in ops_errors(tmp_path, OPS_HEADER).problems[0].message
    assert "empty" in ops_errors(tmp_path, "").problems[0].message


def test_problem_log_counts_beyond_storage() -> None:
    log = ProblemLog("f.csv")
    for i in range(1200):
        log.add_error(i + 2, "c", "bad")
    assert log.error_count == 1200
    assert len(log.errors) == 1000
    assert json.dumps(str(InputError.from_logs(log))).count("bad") == MAX_SHOWN


def test_parquet_problems_use_the_same_row_numbers(tmp_path: Path) -> None:
    frame = pd.read_csv(write(tmp_path, "p.csv", HEADER + profile_text(30)), dtype={"track": str})
    frame.loc[17, "support_stiffness_MN_per_m"] = -2.0
    frame.to_parquet(tmp_path / "p.parquet")
    (p,) = errors_of(tmp_path / "p.parquet").problems
    assert (p.row, p.column) == (19, "support_stiffness_MN_per_m")  # index 17 = row 19
    (q,) = errors_of(write(tmp_path, "x.parquet", b"PAR1 not really")).problems
    assert "Parquet" in q.message


def test_header_whitespace_and_quotes_are_tolerated(tmp_path: Path) -> None:
    header = '"line_id", track ,sleeper,chainage_m, support_stiffness_MN_per_m\n'
    data, _ = read_profile(write(tmp_path, "p.csv", header + profile_text(3, k=45.0)))
    assert data["ballast_stiffness"].tolist() == [45e6] * 3


def test_crlf_line_endings_and_trailing_blank_lines(tmp_path: Path) -> None:
    text = (HEADER + profile_text(3)).replace("\n", "\r\n") + "\r\n\r\n"
    data, _ = read_profile(write(tmp_path, "p.csv", text.encode()))
    assert data["row"].tolist() == [2, 3, 4]


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.floats(-10.0, 3000.0), st.floats(1e3, 1e10)))
def test_schema_is_the_truth_for_stiffness(tmp_path: Path, value: float) -> None:
    """A row passes the column checks exactly when the JSON Schema accepts it."""
    row = {"line_id": "A", "track": "1", "sleeper": 1, "chainage_m": 0.0,
           "support_stiffness_MN_per_m": value}
    path = write(tmp_path, "h.csv", HEADER + f"A,1,1,0.0,{value!r}\n")
    try:
        read_profile(path)
        ok = True
    except InputError:
        ok = False
    assert ok == row_validator("profile").is_valid(row)
