"""The case runner of the studies: grids (:class:`Resolution`), one solve (:class:`Case`,
:func:`solve_case`), a family of solves carrying its harmonic count (:func:`solve_chain`) and
many in parallel (:func:`run_cases`).

Numerical choices, the same in every study unless a study says otherwise
--------------------------------------------------------------------------
- Harmonics: the solver's automatic, truncation-checked choice (``SolverSettings()`` with
  ``harmonics=None``; docs/MODEL.md, "The error of a result") with ``max_harmonics`` =
  :data:`STUDY_MAX_HARMONICS` (the studies' cost cap; ``Resolution.max_harmonics``,
  ``trackdeg study --max-harmonics``; Fig. 4(a)'s uniform track, a cheap one-support period,
  gets the solver's full range). Along a family of cases whose physics
  changes slowly (the speeds of one curve; the pad stiffnesses of one design curve) the nh
  found for one case is carried to the next as ``start_harmonics`` (one below it, as
  :func:`trackdeg.pipeline.sweep.sweep` does), each solve checked exactly as a single solve.
  Every row carries ``converged``, ``error_estimate`` (quadrature + truncation + period [-])
  and ``sleeper_harmonics``; a row whose estimate exceeds the 0.5 % tolerance within the cap
  (stiff subgrades with constant ballast damping need nh = 10-23) is kept, flagged
  ``converged = False``, and counted in the study's summary. Before issue 14 every study
  pinned nh = 1, which is within 0.5 % of nh = 8 near the nominal track only (3.5 % off at
  k_b = 100 MN/m with constant damping, r = 0.75, 110 km/h). The convergence study (Fig. 3)
  pins nh = 1, 2, 4, 8 on purpose: it studies nh.
- Fixed section lengths N1 = 7, N3 = 35 (N = 43 with one degraded support) for every parameter
  set and speed, so that RMS (Eq. (43) in [1], taken over the whole period: N_e = N, see
  docs/MODEL.md) is averaged over the same length in every curve of a figure. Every row carries
  ``end_deviation``, max |E_first / E_uniform - 1|, |E_last / E_uniform - 1|: the end criterion
  of §3.2, which each summary reports (its maximum over the study). Where it exceeds 0.5 %
  (a long, lightly damped wake: soft pads or stiff subgrade at high speed) the period is
  lengthened behind the defect and the indicators are taken over the same N_e = 43 supports
  of the longer period (``n3_period`` says which N3 was solved). With several degraded
  supports N_e is kept at 43 (N3 = 36 - N2).
- Ballast damping: constant damping ratio c_b / k_b = 55e3 / 50e6 s (``constant_ratio``) by
  default; the benchmark of Fig. 4 uses constant c_b = 55 kN s/m (``constant``).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.core.calibration import solve_with_clean_ends
from trackdeg.core.indicators import end_deviation, indicators
from trackdeg.core.params import (
    NOMINAL_SLEEPER_SPACING,
    NOMINAL_SUPPORT,
    RAIL_PROFILES,
    TABLE1,
    DampingModel,
    Rail,
    Support,
    Track,
    Wheel,
    hotspot_track,
)
from trackdeg.core.solution import SolverSettings
from trackdeg.core.solver import next_start_harmonics, solve
from trackdeg.errors import ConvergenceWarning, ParameterError
from trackdeg.pipeline.executors import parallel_map
from trackdeg.units import N_PER_M_PER_MN_PER_M, kmh_to_m_per_s

if TYPE_CHECKING:
    import pandas as pd

#: Section lengths used by every study [-] (see the module docstring).
N1 = 7
N3 = 35
#: Sleeper-spacing harmonics nh of every study [-]: ``None``, the solver's automatic,
#: truncation-checked choice (pinned nh = 1 before issue 14).
HARMONICS: int | None = None
#: ``max_harmonics`` of the studies' automatic choice [-]: results at nh <= 5, each checked
#: against a pass at nh + 1 <= 6 (the cost of a pass grows like nh^3; rows that need more are
#: flagged ``converged = False``; the nominal track needs 2-3, except below ~25 km/h).
#: ``trackdeg study --max-harmonics``, ``trackdeg design --max-harmonics``.
STUDY_MAX_HARMONICS = 6
#: Longest run of a family solved in one process, carrying its nh (:func:`run_cases`) [-].
CHAIN_LENGTH = 10
#: Tolerance of the §3.2 end criterion [-] (the solver's default tolerance).
END_TOLERANCE = 0.005
#: How often :func:`solve_case` lengthens N3 (x1.5 each) when the end criterion fails [-].
MAX_EXTENSIONS = 3

#: The tables of one study, by name: one :class:`pandas.DataFrame` each.
Tables = dict[str, "pd.DataFrame"]


def table1_rail(level: str = "nominal") -> Rail:
    """The profile of ``RAIL_PROFILES`` whose bending stiffness is Table 1's value at ``level``
    (``"nominal"``: 54E1, ``"upper"``: 60E1 in [1])."""
    ei = getattr(TABLE1["bending_stiffness"], level)
    for rail in RAIL_PROFILES.values():
        if rail.bending_stiffness == ei:
            return rail
    raise ParameterError("rail_profile", f"no profile in RAIL_PROFILES has Table 1's {level} EI = {ei} N m^2")


#: The nominal rail of Table 1 in [1] (54E1).
NOMINAL_RAIL = table1_rail("nominal")
#: The nominal ballast stiffness k_b of Table 1 in [1] [MN/m].
NOMINAL_BALLAST_MN = TABLE1["ballast_stiffness"].nominal / N_PER_M_PER_MN_PER_M


def table1_range_MN(name: str) -> tuple[float, float]:
    """(lower, upper) of the stiffness ``name`` in Table 1 of [1], in [MN/m].

    Raises
    ------
    trackdeg.errors.ParameterError
        If Table 1 gives no lower or no upper value for it.
    """
    p = TABLE1[name]
    if p.lower is None or p.upper is None:
        raise ParameterError(name, "Table 1 of [1] gives no lower/upper range")
    return p.lower / N_PER_M_PER_MN_PER_M, p.upper / N_PER_M_PER_MN_PER_M


#: The pad stiffness range k_p of Table 1 in [1] (lower, upper) [MN/m].
PAD_RANGE_MN = table1_range_MN("pad_stiffness")


# --------------------------------------------------------------------------------------
# Resolution
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Resolution:
    """The grids of the studies.

    Attributes
    ----------
    name : str
        ``"full"`` or ``"coarse"``.
    speeds_kmh : tuple of float
        Speeds of the speed sweeps [km/h].
    few_speeds_kmh : tuple of float
        Speeds of the larger studies (subgrade, parameters, degraded count) [km/h].
    peak_speeds_kmh : tuple of float
        Speeds around the first resonance, for peak positions (damping factors) [km/h].
    ballast_stiffness_MN : tuple of float
        k_b of the damping benchmark and the subgrade study [MN/m].
    design_ballast_MN, design_pad_MN : tuple of float
        k_b and k_p axes of the design chart [MN/m].
    design_speeds_kmh : tuple of float
        The three operating speeds of §3.6 [km/h].
    ratios : tuple of float
        Stiffness ratios r of the subgrade study and the design chart [-].
    degraded_counts : tuple of int
        N2 values of the degraded-count study [-].
    convergence_lengths : tuple of (int, int)
        (N1, N3) pairs of the convergence study [-].
    convergence_harmonics : tuple of int
        nh values of the convergence study [-].
    design_points : int
        Pad stiffnesses of :func:`trackdeg.studies.chart.design` [-].
    max_harmonics : int
        Largest nh of the automatic harmonic choice of every solve [-] (default
        :data:`STUDY_MAX_HARMONICS`; rows that need more are flagged ``converged = False``).
    uniform_max_harmonics : int
        The same for the one-support uniform tracks of Fig. 4(a) [-] (default the solver's
        ``max_harmonics``, 24: cheap on one support; a stiff subgrade with constant damping
        needs nh = 9 at its resonance).
    """

    name: str
    speeds_kmh: tuple[float, ...]
    few_speeds_kmh: tuple[float, ...]
    peak_speeds_kmh: tuple[float, ...]
    ballast_stiffness_MN: tuple[float, ...]
    design_ballast_MN: tuple[float, ...]
    design_pad_MN: tuple[float, ...]
    design_speeds_kmh: tuple[float, ...] = (80.0, 140.0, 300.0)
    ratios: tuple[float, ...] = (0.25, 0.5, 0.75)
    degraded_counts: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    convergence_lengths: tuple[tuple[int, int], ...] = ((3, 10), (5, 15), (7, 25), (7, 35), (10, 50))
    convergence_harmonics: tuple[int, ...] = (1, 2, 4, 8)
    design_points: int = 25
    max_harmonics: int = STUDY_MAX_HARMONICS
    uniform_max_harmonics: int = SolverSettings().max_harmonics


def _grid(start: float, stop: float, step: float) -> tuple[float, ...]:
    n = int(round((stop - start) / step)) + 1
    return tuple(float(start + step * i) for i in range(n))


def _pad_axis(n: int) -> tuple[float, ...]:
    """``n`` pad stiffnesses, log-spaced over Table 1's range, rounded to 0.1 MN/m [MN/m]."""
    return tuple(float(round(x, 1)) for x in np.geomspace(*PAD_RANGE_MN, n))


RESOLUTIONS: dict[str, Resolution] = {
    # Speeds 10..300 km/h in 5 km/h steps, so that the resonance peaks are resolved.
    "full": Resolution(
        name="full",
        speeds_kmh=_grid(10, 300, 5),
        few_speeds_kmh=_grid(10, 300, 5),
        peak_speeds_kmh=_grid(10, 300, 5),
        ballast_stiffness_MN=(30.0, 40.0, 50.0, 60.0, 100.0, 200.0),
        design_ballast_MN=(30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 100.0, 125.0, 150.0, 175.0, 200.0),
        design_pad_MN=_pad_axis(17),
    ),
    # For tests: the trends at a handful of points.
    "coarse": Resolution(
        name="coarse",
        speeds_kmh=_grid(10, 300, 10),
        few_speeds_kmh=(40.0, 80.0, 140.0, 200.0, 250.0, 300.0),
        peak_speeds_kmh=_grid(80, 200, 5),
        ballast_stiffness_MN=(30.0, 50.0, 200.0),
        design_ballast_MN=(30.0, 100.0, 200.0),
        design_pad_MN=(30.0, 100.0, 300.0, 1000.0),
        ratios=(0.25, 0.75),
        convergence_lengths=((3, 10), (7, 25), (7, 35)),
        convergence_harmonics=(1, 2),
        design_points=7,
    ),
}


def resolution(name: str | Resolution) -> Resolution:
    """The :class:`Resolution` named ``name`` (``"full"`` or ``"coarse"``); a
    :class:`Resolution` is returned as it is.

    Raises
    ------
    trackdeg.errors.ParameterError
        For an unknown name (the message lists the valid ones).
    """
    if isinstance(name, Resolution):
        return name
    try:
        return RESOLUTIONS[name]
    except KeyError:
        raise ParameterError("resolution", f"unknown {name!r}; valid: {', '.join(RESOLUTIONS)}") from None


# --------------------------------------------------------------------------------------
# One solve, and many in parallel
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One solve of a study: a hotspot period at one speed, with the labels of its row.

    Attributes
    ----------
    speed_kmh : float
        v [km/h].
    ratios : tuple of float
        r = k_b,0 / k_b,1 of each degraded support [-]; empty for the uniform track.
    nominal : Support
        The nominal support (SI units).
    rail : Rail
    wheel : Wheel
    sleeper_spacing : float
        l_s [m].
    damping_model : {"constant_ratio", "constant"}
    n1, n3 : int
        Nominal supports before / after the degraded ones [-].
    harmonics : int or None
        nh [-]; ``None`` (default): the solver's automatic, checked choice.
    max_harmonics : int
        Largest nh of the automatic choice [-].
    keep_energy : bool
        Keep E_i of every support in the row (``energy_J``, a list).
    extend : bool
        Lengthen N3 where the §3.2 end criterion fails (see :func:`solve_case`).
    labels : tuple of (str, value)
        Columns copied into the row (the study's variables).
    """

    speed_kmh: float
    ratios: tuple[float, ...] = (0.25,)
    nominal: Support = NOMINAL_SUPPORT
    rail: Rail = NOMINAL_RAIL
    wheel: Wheel = field(default_factory=Wheel)
    sleeper_spacing: float = NOMINAL_SLEEPER_SPACING
    damping_model: DampingModel = "constant_ratio"
    n1: int = N1
    n3: int = N3
    harmonics: int | None = HARMONICS
    max_harmonics: int = STUDY_MAX_HARMONICS
    keep_energy: bool = False
    extend: bool = True
    labels: tuple[tuple[str, Any], ...] = ()

    def track(self) -> Track:
        """The period of this case: N1 + N2 + N3 supports (§3 in [1]), or the one-support
        uniform track when ``ratios`` is empty."""
        if not self.ratios:
            return Track(self.rail, self.sleeper_spacing, (self.nominal,), self.nominal)
        return hotspot_track(
            self.rail, self.nominal, self.ratios, self.n1, self.n3, self.sleeper_spacing, self.damping_model
        )

    def period(self, n1: int, n3: int) -> Track:
        """The period of this case with ``n1`` / ``n3`` nominal supports before / after the
        degraded ones [-] (what :func:`trackdeg.core.calibration.solve_with_clean_ends` builds)."""
        return replace(self, n1=n1, n3=n3).track()


def solve_case(case: Case, start_harmonics: int | None = None) -> dict[str, Any]:
    """Solve one :class:`Case`; the row of the study's table.

    The energies E_i are those of Eq. (42) in [1] at the case's harmonics: the solver's
    automatic, checked choice (``case.harmonics`` None, at most ``case.max_harmonics``,
    starting at ``start_harmonics``: :func:`solve_chain`) or ``case.harmonics`` pinned (still
    checked). The indicators (Eqs. (43)-(46) in [1]) are taken over the window N_e of the case's
    N1 + N2 + N3 supports (the same in every row of a study). If the §3.2 end criterion fails
    (E at either end of the period more than :data:`END_TOLERANCE` off the uniform value) and
    ``case.extend``, the period is lengthened behind the defect only (N3 x1.5, up to
    :data:`MAX_EXTENSIONS` times) and the indicators are taken over the same window of the
    longer period.

    Returns
    -------
    dict
        The labels, ``speed_kmh`` [km/h], ``rms_J``, ``rms_dd_J``, ``mdd_J``,
        ``dd_degraded_J`` (|DD| after the last degraded support), ``uniform_energy_J`` [J],
        ``mdd_offset`` (DD index of MDD minus N1: 0 = between the first degraded support and
        the next) [-], ``end_deviation`` (§3.2 end criterion of the period solved) [-],
        ``converged`` (the solver's verdict: ``error_estimate`` within the 0.5 % tolerance),
        ``error_estimate`` (quadrature + harmonic truncation + period, relative on every E_i)
        [-], ``sleeper_harmonics`` (nh of the result) [-], ``truncation_error`` [-],
        ``n_supports`` (N_e) and ``n3_period`` (N3 of the period solved) [-]; ``energy_J``
        (E_i over the window [J]) with ``case.keep_energy``.
    """
    settings = SolverSettings(harmonics=case.harmonics, max_harmonics=case.max_harmonics, histories=False)
    window = case.n1 + len(case.ratios) + case.n3 if case.ratios else 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        start = start_harmonics if case.harmonics is None else None
        if case.ratios:
            res, _, n3 = solve_with_clean_ends(
                case.period, case.n1, case.n3, case.wheel, kmh_to_m_per_s(case.speed_kmh), settings,
                tolerance=END_TOLERANCE, max_extensions=MAX_EXTENSIONS if case.extend else 0, upstream=False,
                start_harmonics=start,
            )
        else:
            res, n3 = solve(case.track(), case.wheel, kmh_to_m_per_s(case.speed_kmh), settings,
                            start_harmonics=start), case.n3
    u = res.uniform_energy
    energy = res.energy[:window]
    _, mdd, mdd_index, rms, rms_dd = indicators(energy)
    row: dict[str, Any] = dict(case.labels)
    row.update(
        speed_kmh=case.speed_kmh,
        rms_J=rms,
        rms_dd_J=rms_dd,
        mdd_J=mdd,
        dd_degraded_J=abs(res.dd_degraded) if case.ratios else 0.0,
        uniform_energy_J=u,
        mdd_offset=(mdd_index - case.n1) if case.ratios else 0,
        end_deviation=end_deviation(res.energy, u),
        converged=bool(res.converged),
        error_estimate=float(res.error_estimate),
        sleeper_harmonics=int(res.settings["sleeper_harmonics"]),
        truncation_error=float(res.settings["truncation_error"]),
        n_supports=window,
        n3_period=n3,
    )
    if case.keep_energy:
        row["energy_J"] = energy.tolist()
    return row


def solve_chain(cases: Sequence[Case]) -> list[dict[str, Any]]:
    """:func:`solve_case` of each case in order, the automatic harmonic count carried from one
    to the next: each search starts one below the previous case's nh (the required nh changes
    slowly along a family, e.g. over speed; :func:`trackdeg.pipeline.sweep.sweep`). Every row
    is checked exactly as a single solve is; only where the search starts differs."""
    rows: list[dict[str, Any]] = []
    start: int | None = None
    for case in cases:
        row = solve_case(case, start)
        rows.append(row)
        start = next_start_harmonics(row["sleeper_harmonics"])
    return rows


def speed_family(case: Case) -> Hashable:
    """The family of ``case`` along which :func:`run_cases` carries nh: everything but the
    speed and the labels (one curve over speed)."""
    return replace(case, speed_kmh=0.0, labels=())


def chains(cases: Sequence[Case], family: Callable[[Case], Hashable] = speed_family,
           length: int = CHAIN_LENGTH) -> list[list[int]]:
    """The indices of ``cases`` grouped by ``family`` (in the order given), each family cut into
    contiguous runs of at most ``length`` cases [-]."""
    groups: dict[Hashable, list[int]] = {}
    for i, c in enumerate(cases):
        groups.setdefault(family(c), []).append(i)
    return [g[a:a + length] for g in groups.values() for a in range(0, len(g), length)]


def run_cases(
    cases: Sequence[Case], *, jobs: int = 1, description: str = "solving", show_progress: bool = True,
    family: Callable[[Case], Hashable] | None = speed_family, max_harmonics: int | None = None,
) -> pd.DataFrame:
    """:func:`solve_case` for every case over ``jobs`` processes, with a rich progress bar
    (on stderr, labelled ``description``; none when not ``show_progress``).

    Cases of one ``family`` (default :func:`speed_family`: one curve over speed) are solved in
    runs of up to :data:`CHAIN_LENGTH` by :func:`solve_chain`, carrying the automatic harmonic
    count; ``family=None`` solves every case on its own. ``max_harmonics`` [-], if given,
    replaces every case's cap of the automatic choice.

    Returns
    -------
    pandas.DataFrame
        One row per case, in order (the columns of :func:`solve_case`).
    """
    import pandas as pd
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cases = list(cases)
    if max_harmonics is not None:
        cases = [replace(c, max_harmonics=max_harmonics) for c in cases]
    runs = chains(cases, family) if family is not None else [[i] for i in range(len(cases))]
    columns = (TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), disable=not show_progress) as bar:
        task = bar.add_task(description, total=len(runs))
        solved = parallel_map(solve_chain, [[cases[i] for i in run] for run in runs], jobs,
                              lambda n: bar.advance(task, n))
    rows: list[dict[str, Any]] = [{} for _ in cases]
    for run, out in zip(runs, solved, strict=True):
        for i, row in zip(run, out, strict=True):
            rows[i] = row
    return pd.DataFrame(rows)


def count_not_converged(frame: pd.DataFrame) -> int:
    """How many rows of ``frame`` (with a ``converged`` column) are flagged not converged [-]."""
    return int((~frame["converged"].astype(bool)).sum())


def not_converged(tables: Tables) -> dict[str, int]:
    """Per table of a study with a ``converged`` column and a flagged row: how many rows are
    flagged not converged [-]."""
    counts = {name: count_not_converged(df) for name, df in tables.items() if "converged" in df.columns}
    return {name: n for name, n in counts.items() if n}


def speed_cases(speeds: Iterable[float], **kwargs: Any) -> list[Case]:
    """One :class:`Case` per speed [km/h], the other fields from ``kwargs``."""
    return [Case(speed_kmh=float(v), **kwargs) for v in speeds]


def support_with_ballast(kb_MN: float, damping_model: DampingModel, **changes: float) -> Support:
    """The nominal support with k_b = ``kb_MN`` [MN/m] (damping per ``damping_model``: c_b at
    the nominal ratio c_b/k_b, or the nominal c_b), then ``changes`` (SI units) applied."""
    s = NOMINAL_SUPPORT.with_ballast_stiffness(kb_MN * N_PER_M_PER_MN_PER_M, damping_model)
    return replace(s, **changes) if changes else s
