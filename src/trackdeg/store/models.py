"""The store's tables as typed SQLAlchemy 2 models (the migrations in
``trackdeg/migrations/versions`` create exactly these; a test compares them).

Units are in the column names where they are not obvious: ``_m`` metres, ``_kmh`` km/h,
``_kg`` kilograms, ``_kN`` kilonewtons, ``_J`` joules per axle passage, ``_J_per_year`` joules
per year, ``_MN_per_m`` meganewtons per metre, ``_s`` seconds. Mixed-case names keep the unit
symbol exact (MN, not mN); on PostgreSQL such names are written in double quotes in SQL
(``SELECT "mdd_J" FROM evaluations``).

Arrays (r values, per-support profiles, the decimated stiffness profile) are JSON lists: JSON on
SQLite, JSONB on PostgreSQL.
"""

from __future__ import annotations

from datetime import date, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Date,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    UniqueConstraint,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: JSON on SQLite, JSONB on PostgreSQL.
JSONType = JSON().with_variant(JSONB(), "postgresql")

#: Constraint names follow one convention, so migrations can name and drop them.
NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

#: Run status: ``writing`` only inside the writing transaction, ``complete`` once committed.
RUN_STATUSES = ("writing", "complete")
STATUS_COMPLETE = "complete"
STATUS_WRITING = "writing"

#: Direction of travel: ``up`` towards increasing chainage (sleeper index), ``down`` the other way
#: (the vocabulary of :mod:`trackdeg.network.sections`).
DIRECTIONS = ("up", "down")


class Base(DeclarativeBase):
    """Declarative base of the store's models."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dict[str, Any]: JSONType, list[Any]: JSONType}


class Run(Base):
    """One pipeline run: its identity (run key), provenance and timings."""

    __tablename__ = "runs"
    __table_args__ = (CheckConstraint("status IN ('writing', 'complete')", name="status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_key: Mapped[str] = mapped_column(String(64), unique=True)
    status: Mapped[str] = mapped_column(String(16))
    solver_version: Mapped[str] = mapped_column(String(64))
    label: Mapped[str | None] = mapped_column(String(200))
    parameters: Mapped[dict[str, Any]] = mapped_column(JSONType)
    input_hashes: Mapped[dict[str, Any]] = mapped_column(JSONType)
    timings: Mapped[dict[str, Any]] = mapped_column(JSONType)
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    written_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    write_s: Mapped[float | None] = mapped_column(Double)
    n_tracks: Mapped[int] = mapped_column(Integer)
    n_hotspots: Mapped[int] = mapped_column(Integer)
    n_evaluations: Mapped[int] = mapped_column(Integer)
    # revision 0004: the campaign (measurement date), the input files' names and hashes
    # ({"profile": {"name": ..., "sha256": ...}, ...}) and the detection settings
    measured_on: Mapped[date | None] = mapped_column(Date)
    input_files: Mapped[dict[str, Any] | None] = mapped_column(JSONType)
    detection: Mapped[dict[str, Any] | None] = mapped_column(JSONType)

    tracks: Mapped[list[TrackRow]] = relationship(back_populates="run", passive_deletes=True)


class TrackRow(Base):
    """One track of one line in a run, with its summary and decimated stiffness profile."""

    __tablename__ = "tracks"
    __table_args__ = (UniqueConstraint("run_id", "line_id", "track"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    line_id: Mapped[str] = mapped_column(String(100))
    track: Mapped[str] = mapped_column(String(100))
    length_m: Mapped[float] = mapped_column(Double)
    n_sleepers: Mapped[int] = mapped_column(Integer)
    stiffness_mean_MN_per_m: Mapped[float] = mapped_column(Double)
    stiffness_cov: Mapped[float] = mapped_column(Double)
    share_degraded: Mapped[float] = mapped_column(Double)
    n_hotspots: Mapped[int] = mapped_column(Integer)
    profile_step: Mapped[int] = mapped_column(Integer)
    profile_chainage_m: Mapped[list[Any]] = mapped_column(JSONType)
    profile_stiffness_MN_per_m: Mapped[list[Any]] = mapped_column(JSONType)
    # revision 0004: [longitude_deg, latitude_deg] (WGS 84) at each profile point, or null
    profile_coordinates: Mapped[list[Any] | None] = mapped_column(JSONType)

    run: Mapped[Run] = relationship(back_populates="tracks")


class HotspotRow(Base):
    """One hotspot section: N1 nominal, N2 degraded (``r_values``), N3 nominal supports."""

    __tablename__ = "hotspots"
    __table_args__ = (
        UniqueConstraint("run_id", "hotspot_key"),
        CheckConstraint("direction IN ('up', 'down')", name="direction"),
        CheckConstraint("n2 >= 1 AND n1 >= 0 AND n3 >= 0", name="section_counts"),
        Index(None, "track_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    track_id: Mapped[int] = mapped_column(ForeignKey("tracks.id", ondelete="CASCADE"))
    hotspot_key: Mapped[str] = mapped_column(String(200))
    first_sleeper: Mapped[int] = mapped_column(Integer)
    last_sleeper: Mapped[int] = mapped_column(Integer)
    chainage_m: Mapped[float] = mapped_column(Double)
    n1: Mapped[int] = mapped_column(Integer)
    n2: Mapped[int] = mapped_column(Integer)
    n3: Mapped[int] = mapped_column(Integer)
    r_values: Mapped[list[Any]] = mapped_column(JSONType)
    min_r: Mapped[float] = mapped_column(Double)
    baseline_stiffness_MN_per_m: Mapped[float] = mapped_column(Double)
    direction: Mapped[str] = mapped_column(String(16))
    # revision 0004: chainage of last_sleeper, the length of track the hotspot occupies
    # (trackdeg.network.physical.hotspot_length_m) and [lon, lat] of each degraded sleeper
    chainage_end_m: Mapped[float | None] = mapped_column(Double)
    length_m: Mapped[float | None] = mapped_column(Double)
    coordinates: Mapped[list[Any] | None] = mapped_column(JSONType)


class EvaluationRow(Base):
    """One hotspot under one traffic class: the solver's energy results."""

    __tablename__ = "evaluations"
    __table_args__ = (UniqueConstraint("hotspot_id", "traffic"), Index(None, "run_id"))

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    hotspot_id: Mapped[int] = mapped_column(ForeignKey("hotspots.id", ondelete="CASCADE"))
    traffic: Mapped[str] = mapped_column(String(100))
    speed_kmh: Mapped[float] = mapped_column(Double)
    unsprung_mass_kg: Mapped[float] = mapped_column(Double)
    wheel_load_kN: Mapped[float] = mapped_column(Double)
    axles_per_day: Mapped[float] = mapped_column(Double)
    rms_J: Mapped[float] = mapped_column(Double)
    mdd_J: Mapped[float] = mapped_column(Double)
    mdd_index: Mapped[int] = mapped_column(Integer)
    mdd_sleeper: Mapped[int] = mapped_column(Integer)
    mdd_chainage_m: Mapped[float] = mapped_column(Double)
    rms_dd_J: Mapped[float] = mapped_column(Double)
    dd_degraded_J: Mapped[float] = mapped_column(Double)
    uniform_energy_J: Mapped[float] = mapped_column(Double)
    converged: Mapped[bool] = mapped_column(Boolean)
    achieved_tolerance: Mapped[float] = mapped_column(Double)
    #: Sleeper harmonics nh of the solve [-] (revision 0003; NULL before it).
    sleeper_harmonics: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: The solver's raw relative error estimate [-] (quadrature + truncation + period; may be
    #: infinite; NULL where it was NaN or stored before revision 0003).
    error_estimate: Mapped[float | None] = mapped_column(Double, nullable=True)


class EvaluationProfileRow(Base):
    """The per-support dissipation profile of one evaluation, four JSON lists in the direction of
    travel: ``sleeper``, ``chainage_m`` and ``energy_J`` with one entry per support of the period
    (N = N1 + N2 + N3), ``dd_J`` = DD_i = E_{i+1} - E_i (Eq. (45) of Sadri, Lu & Steenbergen
    2019) with N - 1 entries (DD_i between supports i and i+1)."""

    __tablename__ = "evaluation_profiles"

    evaluation_id: Mapped[int] = mapped_column(ForeignKey("evaluations.id", ondelete="CASCADE"), primary_key=True)
    sleeper: Mapped[list[Any]] = mapped_column(JSONType)
    chainage_m: Mapped[list[Any]] = mapped_column(JSONType)
    energy_J: Mapped[list[Any]] = mapped_column(JSONType)
    dd_J: Mapped[list[Any]] = mapped_column(JSONType)


class RankingRow(Base):
    """The ranking of one hotspot in its run (see :mod:`trackdeg.network.ranking`)."""

    __tablename__ = "rankings"
    __table_args__ = (UniqueConstraint("run_id", "rank"), Index(None, "hotspot_id", unique=True))

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    hotspot_id: Mapped[int] = mapped_column(ForeignKey("hotspots.id", ondelete="CASCADE"))
    rank: Mapped[int] = mapped_column(Integer)
    rank_in_line: Mapped[int] = mapped_column(Integer)
    rank_in_track: Mapped[int] = mapped_column(Integer)
    score_J_per_year: Mapped[float] = mapped_column(Double)
    score_rms_J_per_year: Mapped[float] = mapped_column(Double)
    worst_traffic: Mapped[str] = mapped_column(String(100))
    mdd_J: Mapped[float] = mapped_column(Double)
    # revision 0004: one ranking per physical hotspot, linked to its worst direction's section
    direction_count: Mapped[int | None] = mapped_column(Integer)
    worst_direction: Mapped[str | None] = mapped_column(String(16))


#: The view of the ranked hotspots of complete runs, created by the migrations
#: (``versions/0001_initial.py``). Its column names are a contract.
HOTSPOT_RANKING_VIEW = "hotspot_ranking"

#: Column order of :data:`HOTSPOT_RANKING_VIEW` (the contract's columns first).
HOTSPOT_RANKING_COLUMNS = (
    "run_id",
    "rank",
    "rank_in_line",
    "rank_in_track",
    "line_id",
    "track",
    "chainage_m",
    "first_sleeper",
    "last_sleeper",
    "n_degraded",
    "min_r",
    "baseline_stiffness_MN_per_m",
    "worst_traffic",
    "mdd_J",
    "score_J_per_year",
    "score_rms_J_per_year",
    "direction",
    "n1",
    "n3",
    "hotspot_key",
    "hotspot_id",
    "run_key",
    # revision 0004: one row per physical hotspot (line, track, first..last sleeper)
    "direction_count",
    "chainage_end_m",
    "length_m",
    "worst_direction",
)

#: The view of the network as it stands: each (line_id, track) from its latest complete run,
#: all ranked together (``network_rank``); created by ``versions/0002_network_ranking.py``.
NETWORK_RANKING_VIEW = "network_ranking"
NETWORK_RANKING_COLUMNS = ("network_rank", *HOTSPOT_RANKING_COLUMNS)

#: Per physical hotspot as it stands (the hotspots of its track's latest campaign), its score
#: in every complete run of that track, in campaign order (measurement date; runs without one
#: first, in the order written); created by ``versions/0004_physical_hotspots.py``.
HOTSPOT_HISTORY_VIEW = "hotspot_history"
HOTSPOT_HISTORY_COLUMNS = (
    "line_id",
    "track",
    "first_sleeper",
    "last_sleeper",
    "campaign",
    "run_id",
    "measured_on",
    "matched_first_sleeper",
    "matched_last_sleeper",
    "score_J_per_year",
    "rank",
)

#: One row per hotspot x traffic class of complete runs, with the solve's convergence:
#: created by ``versions/0003_evaluation_harmonics.py``. Its column names are a contract.
HOTSPOT_EVALUATIONS_VIEW = "hotspot_evaluations"
HOTSPOT_EVALUATIONS_COLUMNS = (
    "line_id",
    "track",
    "chainage_m",
    "first_sleeper",
    "last_sleeper",
    "direction",
    "traffic",
    "speed_kmh",
    "rms_J",
    "mdd_J",
    "converged",
    "achieved_tolerance",
    "error_estimate",
    "sleeper_harmonics",
    "run_id",
    "hotspot_key",
)
