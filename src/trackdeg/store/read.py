"""Reading the store: the ranked hotspots (from the ``hotspot_ranking`` view), the runs, and
what the report needs. Only complete runs are ever returned.

A run is named by its integer id or by its run key (the full key or a unique prefix of at
least :data:`MIN_KEY_PREFIX` hex digits); ``None`` means the latest complete run. A number
beyond any run id, or a prefix with other characters than hex digits, names no run (and no
LIKE wildcard is ever passed on).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

import pandas as pd
from sqlalchemy import select, text
from sqlalchemy.engine import URL, Connection

from trackdeg.errors import RunNotFoundError, StoreQueryError
from trackdeg.store.engine import create_store_engine, open_connection, parse_url, require_existing_sqlite_file
from trackdeg.store.migrate import require_current_schema
from trackdeg.store.models import (
    HOTSPOT_RANKING_COLUMNS,
    HOTSPOT_RANKING_VIEW,
    NETWORK_RANKING_COLUMNS,
    NETWORK_RANKING_VIEW,
    STATUS_COMPLETE,
    EvaluationProfileRow,
    EvaluationRow,
    HotspotRow,
    Run,
    TrackRow,
)

#: Shortest run-key prefix accepted as a run name.
MIN_KEY_PREFIX = 6

RunRef = int | str | None

#: The largest run id (the id column is a 64-bit integer on PostgreSQL and SQLite); a larger
#: number names no run.
MAX_RUN_ID = 2**63 - 1
_ASCII_DIGITS = re.compile(r"[0-9]+")
_KEY_PREFIX = re.compile(r"[0-9a-f]+")

#: Columns of :func:`runs`.
RUNS_COLUMNS = (
    "run_id",
    "run_key",
    "status",
    "label",
    "solver_version",
    "started_at",
    "finished_at",
    "duration_s",
    "written_at",
    "write_s",
    "n_tracks",
    "n_hotspots",
    "n_evaluations",
    # revision 0004: the campaign date, the input files (names and SHA-256) and the detection settings
    "measured_on",
    "input_files",
    "detection",
)


@contextmanager
def reading(url: str | URL | None) -> Iterator[Connection]:
    """A connection to an existing store at the current schema revision (else
    :class:`StoreSchemaError`)."""
    parsed = parse_url(url)
    require_existing_sqlite_file(parsed)
    with open_connection(create_store_engine(parsed)) as connection:
        require_current_schema(connection)
        yield connection


def resolve_run(connection: Connection, run: RunRef) -> int | None:
    """The id of the complete run named by ``run`` (``None``: the latest; returns ``None`` if
    the store has no complete run). :class:`RunNotFoundError` if ``run`` matches none."""
    complete = select(Run.id).where(Run.status == STATUS_COMPLETE)
    if run is None:
        latest = complete.order_by(Run.written_at.desc(), Run.id.desc()).limit(1)
        return connection.execute(latest).scalar_one_or_none()
    text_ref = str(run).strip()
    if _ASCII_DIGITS.fullmatch(text_ref) and int(text_ref) <= MAX_RUN_ID:
        found = connection.execute(complete.where(Run.id == int(text_ref))).scalar_one_or_none()
        if found is not None:
            return found
    if len(text_ref) >= MIN_KEY_PREFIX and _KEY_PREFIX.fullmatch(text_ref.lower()):
        # a run key is lowercase hex: no LIKE wildcard can be in the prefix (autoescape anyway)
        prefix = complete.where(Run.run_key.startswith(text_ref.lower(), autoescape=True))
        matches = connection.execute(prefix).scalars().all()
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            raise RunNotFoundError(f"run key prefix {text_ref!r} matches runs {sorted(matches)}; give more of it")
    recent = connection.execute(complete.order_by(Run.id.desc()).limit(10)).scalars().all()
    listing = ", ".join(str(i) for i in recent) or "none"
    raise RunNotFoundError(
        f"no complete run {_shown(text_ref)} (a run id, or a run key prefix of >= {MIN_KEY_PREFIX} "
        f"hex digits); recent run ids: {listing}"
    )


def _shown(text: str, limit: int = 80) -> str:
    """``text`` quoted for a message, cut to ``limit`` characters."""
    return repr(text if len(text) <= limit else text[:limit] + "...")


def _check_top(top: int | None) -> None:
    """:class:`StoreQueryError` unless ``top`` is None or >= 1."""
    if top is not None and top < 1:
        raise StoreQueryError(f"top must be >= 1, got {top}")


def _view_query(view: str, columns: tuple[str, ...], order: str, *, run_id: int | None = None,
                line: str | None = None, top: int | None = None) -> tuple[str, dict[str, Any]]:
    """``(sql, params)`` of the rows of ``view`` (of run ``run_id``, on ``line``), ordered by
    ``order``, the first ``top`` of them."""
    names = ", ".join(f'"{c}"' for c in columns)
    conditions: list[str] = []
    params: dict[str, Any] = {}
    if run_id is not None:
        conditions.append("run_id = :run_id")
        params["run_id"] = run_id
    if line is not None:
        conditions.append("line_id = :line")
        params["line"] = line
    sql = f"SELECT {names} FROM {view}"
    if conditions:
        sql += " WHERE " + " AND ".join(conditions)
    sql += f" ORDER BY {order}"
    if top is not None:
        sql += " LIMIT :top"
        params["top"] = int(top)
    return sql, params


def _ranked(connection: Connection, run_id: int, top: int | None, line: str | None) -> pd.DataFrame:
    sql, params = _view_query(HOTSPOT_RANKING_VIEW, HOTSPOT_RANKING_COLUMNS, '"rank"', run_id=run_id, line=line,
                              top=top)  # fmt: skip
    rows = connection.execute(text(sql), params).all()
    return pd.DataFrame([tuple(r) for r in rows], columns=list(HOTSPOT_RANKING_COLUMNS))


def hotspots(
    url: str | URL | None, run: RunRef = None, top: int | None = None, line: str | None = None
) -> pd.DataFrame:
    """The ranked hotspots of ``run`` (default: the latest complete run) from the view
    ``hotspot_ranking``, ordered by rank; ``line`` keeps one line only (ranks stay the run's),
    ``top`` the first ``top`` rows. Columns: :data:`HOTSPOT_RANKING_COLUMNS`. Empty (with those
    columns) if the store holds no complete run. :class:`~trackdeg.errors.StoreQueryError` if
    ``top`` < 1."""
    _check_top(top)
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            return pd.DataFrame({c: [] for c in HOTSPOT_RANKING_COLUMNS})
        return _ranked(connection, run_id, top, line)


def network_hotspots(url: str | URL | None, top: int | None = None, line: str | None = None) -> pd.DataFrame:
    """The network as it stands, from the view ``network_ranking``: every (line, track) taken
    from the latest complete run that assessed it, all ranked together (``network_rank``, then
    the columns of :data:`HOTSPOT_RANKING_COLUMNS`, whose ``rank`` is the rank in its own run).
    ``line`` keeps one line (network ranks stay), ``top`` the first ``top`` rows.
    :class:`~trackdeg.errors.StoreQueryError` if ``top`` < 1."""
    _check_top(top)
    sql, params = _view_query(NETWORK_RANKING_VIEW, NETWORK_RANKING_COLUMNS, "network_rank", line=line, top=top)
    with reading(url) as connection:
        rows = connection.execute(text(sql), params).all()
    return pd.DataFrame([tuple(r) for r in rows], columns=list(NETWORK_RANKING_COLUMNS))


def runs(url: str | URL | None) -> pd.DataFrame:
    """Every complete run, newest first, with its provenance and timings: columns
    :data:`RUNS_COLUMNS` (``duration_s`` = finished_at - started_at of the pipeline [s],
    ``write_s`` = time spent writing it [s])."""
    with reading(url) as connection:
        rows = _rows(
            connection,
            select(*Run.__table__.columns).where(Run.status == STATUS_COMPLETE).order_by(Run.id.desc()),
        )
    records = []
    for r in rows:
        started, finished = r["started_at"], r["finished_at"]
        duration = (finished - started).total_seconds() if started and finished else None
        stamps = {k: _utc(r[k]) for k in ("started_at", "finished_at", "written_at")}
        records.append({**r, **stamps, "run_id": r["id"], "duration_s": duration})
    return pd.DataFrame(records, columns=list(RUNS_COLUMNS))


def _utc(value: datetime | None) -> datetime | None:
    """``value`` as an aware UTC datetime (SQLite returns naive ones; the store writes UTC)."""
    if value is None or value.tzinfo is not None:
        return value
    return value.replace(tzinfo=UTC)


def _rows(connection: Connection, stmt: Any) -> list[dict[str, Any]]:
    return [dict(row._mapping) for row in connection.execute(stmt)]


def report_data(url: str | URL | None, run: RunRef = None) -> dict[str, Any]:
    """Everything :mod:`trackdeg.store.report` draws for one run: ``run_id``, ``tracks`` (one
    dict per track row, with its decimated stiffness profile), ``hotspots`` (the view's rows)
    and ``profiles`` (per hotspot id, the dissipation profile of its worst traffic class).
    :class:`RunNotFoundError` if the store holds no such complete run."""
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            raise RunNotFoundError("the store holds no complete run yet")
        tracks = _rows(
            connection,
            select(*TrackRow.__table__.columns)
            .where(TrackRow.run_id == run_id)
            .order_by(TrackRow.line_id, TrackRow.track),
        )
        ranked = _ranked(connection, run_id, top=None, line=None)
        evaluations = _rows(
            connection,
            select(
                EvaluationRow.hotspot_id,
                EvaluationRow.traffic,
                EvaluationRow.mdd_chainage_m,
                EvaluationRow.mdd_J,
                EvaluationRow.mdd_index,
                EvaluationProfileRow.chainage_m,
                EvaluationProfileRow.energy_J,
                EvaluationProfileRow.dd_J,
            )
            .join(EvaluationProfileRow, EvaluationProfileRow.evaluation_id == EvaluationRow.id)
            .where(EvaluationRow.run_id == run_id),
        )
    worst_traffic = dict(zip(ranked["hotspot_id"], ranked["worst_traffic"], strict=True))
    profiles = {e["hotspot_id"]: e for e in evaluations if worst_traffic.get(e["hotspot_id"]) == e["traffic"]}
    return {"run_id": run_id, "tracks": tracks, "hotspots": ranked, "profiles": profiles}


#: Columns of :func:`evaluations` (plus the profile lists with ``with_profiles=True``).
EVALUATION_COLUMNS = (
    "run_id",
    "evaluation_id",
    "hotspot_id",
    "hotspot_key",
    "line_id",
    "track",
    "direction",
    "traffic",
    "speed_kmh",
    "unsprung_mass_kg",
    "wheel_load_kN",
    "axles_per_day",
    "rms_J",
    "mdd_J",
    "mdd_index",
    "mdd_sleeper",
    "mdd_chainage_m",
    "rms_dd_J",
    "dd_degraded_J",
    "uniform_energy_J",
    "converged",
    "achieved_tolerance",
    "error_estimate",
    "sleeper_harmonics",
)
PROFILE_COLUMNS = ("sleeper", "chainage_m", "energy_J", "dd_J")


def evaluations(url: str | URL | None, run: RunRef = None, *, with_profiles: bool = False) -> pd.DataFrame:
    """Every evaluation of ``run`` (default: the latest complete run), ordered by hotspot key
    and traffic class: columns :data:`EVALUATION_COLUMNS`, and with ``with_profiles`` also the
    per-support lists :data:`PROFILE_COLUMNS` (``chainage_m`` of the profile is then
    ``profile_chainage_m``). Empty if the store holds no complete run."""
    e, h, t = EvaluationRow, HotspotRow, TrackRow
    columns = [
        e.run_id,
        e.id.label("evaluation_id"),
        e.hotspot_id,
        h.hotspot_key,
        t.line_id,
        t.track,
        h.direction,
        *(getattr(e, name) for name in EVALUATION_COLUMNS[7:]),
    ]
    names = list(EVALUATION_COLUMNS)
    stmt = select(*columns).join(h, h.id == e.hotspot_id).join(t, t.id == h.track_id)
    if with_profiles:
        p = EvaluationProfileRow
        stmt = stmt.add_columns(p.sleeper, p.chainage_m.label("profile_chainage_m"), p.energy_J, p.dd_J)
        stmt = stmt.join(p, p.evaluation_id == e.id)
        names += ["sleeper", "profile_chainage_m", "energy_J", "dd_J"]
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            return pd.DataFrame({c: [] for c in names})
        rows = connection.execute(stmt.where(e.run_id == run_id).order_by(h.hotspot_key, e.traffic)).all()
    frame = pd.DataFrame([tuple(r) for r in rows], columns=names)
    frame["converged"] = frame["converged"].astype(bool)
    return frame


def section_ids(url: str | URL | None, run: RunRef = None) -> dict[str, int]:
    """Hotspot (section) key -> the store's hotspot id, for every section of ``run`` (default:
    the latest complete run), ranked or not (the ranking links each physical hotspot to its
    worst direction's section only); empty if the store holds no complete run."""
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            return {}
        rows = connection.execute(select(HotspotRow.hotspot_key, HotspotRow.id).where(HotspotRow.run_id == run_id))
        return {str(k): int(i) for k, i in rows}
