"""The design chart of §3.6 in [1] (Figs. 9-10) and the designer's tool: the pad stiffness
that minimises the expected degradation of a track (``trackdeg design``).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.core.params import NOMINAL_SUPPORT, Rail, Support, Wheel
from trackdeg.errors import ParameterError
from trackdeg.studies.cases import (
    NOMINAL_RAIL,
    PAD_RANGE_MN,
    STUDY_MAX_HARMONICS,
    Case,
    Resolution,
    Tables,
    count_not_converged,
    resolution,
    run_cases,
    support_with_ballast,
)
from trackdeg.studies.plots import Flags, pyplot
from trackdeg.units import N_PER_M_PER_MN_PER_M

if TYPE_CHECKING:
    import pandas as pd


def _minimum_fit(x: np.ndarray, y: np.ndarray) -> tuple[int, np.ndarray | None]:
    """The grid minimum's index and the coefficients (a, b, c) of the parabola in ln x through it
    and its two neighbours; None where there is no convex parabola (an end of the grid, a <= 0)."""
    i = int(np.argmin(y))
    if i == 0 or i == len(x) - 1:
        return i, None
    coeffs = np.polyfit(np.log(x[i - 1:i + 2]), y[i - 1:i + 2], 2)
    return i, (coeffs if coeffs[0] > 0 else None)


def minimum_points(x: np.ndarray, y: np.ndarray) -> tuple[int, ...]:
    """The grid indices :func:`log_parabola_minimum` takes its minimum from: the grid minimum
    and its two neighbours where the parabola through them is convex, else the grid minimum
    alone (at an end of the grid, or where a <= 0)."""
    i, coeffs = _minimum_fit(x, y)
    return (i,) if coeffs is None else (i - 1, i, i + 1)


def log_parabola_minimum(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The minimum of y(x) over a grid x > 0 (ascending), refined by a parabola in log x.

    The parabola y = a (ln x)^2 + b ln x + c goes through the grid minimum and its two
    neighbours; its vertex x* = exp(-b / 2a), y* = c - b^2 / 4a is returned. At an end of the
    grid, or where the three points are not convex (a <= 0), the grid minimum itself
    (:func:`minimum_points`).

    Parameters
    ----------
    x : numpy.ndarray
        Grid, ascending, > 0 (pad stiffnesses [MN/m] in the studies).
    y : numpy.ndarray
        Values on the grid (MDD or RMS [J]).

    Returns
    -------
    tuple of float
        (x*, y*) in the units of ``x`` and ``y``.
    """
    i, coeffs = _minimum_fit(x, y)
    if coeffs is None:
        return float(x[i]), float(y[i])
    a, b, c = coeffs
    lmin = -b / (2 * a)
    return float(np.exp(lmin)), float(a * lmin**2 + b * lmin + c)


def minimum_converged(x: np.ndarray, y: np.ndarray, converged: np.ndarray) -> bool:
    """Whether the solves :func:`log_parabola_minimum` takes its minimum of ``y`` over the grid
    ``x`` from (:func:`minimum_points`) are all converged [-]."""
    ok = np.asarray(converged, dtype=bool)
    return bool(all(ok[i] for i in minimum_points(np.asarray(x, dtype=float), np.asarray(y, dtype=float))))


def pad_family(case: Case) -> tuple[float, tuple[float, ...], float]:
    """The family of a design-chart case along which nh is carried: one curve over pad
    stiffness (speed [km/h], ratios [-], k_b [N/m])."""
    return (case.speed_kmh, case.ratios, case.nominal.ballast_stiffness)


def design_chart(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Figs. 9-10 of [1]: MDD and RMS over k_b 30-200 MN/m x k_p 30-1000 MN/m at 80, 140 and
    300 km/h, for each r; the pad stiffness that minimises each, per k_b, speed and r.

    Harmonics: the solver's automatic, checked choice (up to ``res.max_harmonics``), carried
    along each curve over k_p (:func:`pad_family`); non-converged rows are flagged
    (``converged``) and their count is in the key numbers.

    Returns
    -------
    dict of pandas.DataFrame
        ``grid`` (kb_MN, kp_MN, r, speed_kmh, ...) and ``optimum`` (kb_MN, r, speed_kmh,
        kp_opt_mdd_MN, mdd_min_J, kp_opt_rms_MN, rms_min_J; the optimum refined in log k_p by
        :func:`log_parabola_minimum`).
    """
    import pandas as pd

    r = resolution(res)
    cases = [
        Case(float(v), ratios=(ratio,),
             nominal=support_with_ballast(kb, "constant_ratio", pad_stiffness=kp * N_PER_M_PER_MN_PER_M),
             labels=(("kb_MN", kb), ("kp_MN", kp), ("r", ratio)))
        for v in r.design_speeds_kmh for ratio in r.ratios for kb in r.design_ballast_MN for kp in r.design_pad_MN
    ]
    grid = run_cases(cases, jobs=jobs, description="design-chart", show_progress=show_progress,
                     family=pad_family, max_harmonics=r.max_harmonics)
    rows = []
    for (kb, ratio, v), g in grid.groupby(["kb_MN", "r", "speed_kmh"]):
        g = g.sort_values("kp_MN")
        kp = g["kp_MN"].to_numpy()
        kmdd, mdd = log_parabola_minimum(kp, g["mdd_J"].to_numpy())
        krms, rms = log_parabola_minimum(kp, g["rms_J"].to_numpy())
        ok = g["converged"].to_numpy()
        rows.append({"kb_MN": kb, "r": ratio, "speed_kmh": v, "kp_opt_mdd_MN": kmdd, "mdd_min_J": mdd,
                     "kp_opt_rms_MN": krms, "rms_min_J": rms,
                     "mdd_opt_converged": minimum_converged(kp, g["mdd_J"].to_numpy(), ok),
                     "rms_opt_converged": minimum_converged(kp, g["rms_J"].to_numpy(), ok)})
    return {"grid": grid, "optimum": pd.DataFrame(rows)}


def key_design(t: Tables) -> dict[str, Any]:
    """The key numbers of :func:`design_chart`: the optimum k_p per speed and k_b at the largest
    r [MN/m], its spread over r (log10) [-], the grid minimum of MDD per speed and r, and the
    largest end deviation [-]."""
    opt, grid = t["optimum"], t["grid"]
    out: dict[str, Any] = {}
    rmax = float(opt["r"].max())
    table = {}
    for v, g in opt[opt["r"] == rmax].groupby("speed_kmh"):
        table[f"{v:g}"] = {f"{kb:g}": {"kp_opt_mdd_MN": round(a, 1), "kp_opt_rms_MN": round(b, 1)}
                           for kb, a, b in zip(g["kb_MN"], g["kp_opt_mdd_MN"], g["kp_opt_rms_MN"], strict=True)}
    out[f"optimum_at_r={rmax:g}"] = table
    # Is the optimum independent of r? Spread of log10 k_p,opt over r per (k_b, speed).
    spread = opt.groupby(["kb_MN", "speed_kmh"])["kp_opt_mdd_MN"].agg(lambda s: float(np.log10(s.max() / s.min())))
    out["max_log10_spread_of_kp_opt_over_r"] = float(spread.max())
    out["median_log10_spread_of_kp_opt_over_r"] = float(spread.median())
    best = {}
    for v, g in grid.groupby("speed_kmh"):
        for ratio, gg in g.groupby("r"):
            i = gg["mdd_J"].idxmin()
            best[f"{v:g} km/h, r={ratio:g}"] = {"kb_MN": float(gg.loc[i, "kb_MN"]), "kp_MN": float(gg.loc[i, "kp_MN"]),
                                               "mdd_J": float(gg.loc[i, "mdd_J"])}
    out["grid_minimum_mdd"] = best
    out["max_end_deviation"] = float(grid["end_deviation"].max())
    return out


@dataclass(frozen=True)
class DesignResult:
    """The pad stiffness that minimises the expected degradation of one track at one speed.

    Attributes
    ----------
    speed_kmh : float
        v [km/h].
    ballast_stiffness_MN : float
        k_b [MN/m].
    ratio : float
        r of the degraded support [-].
    kp_opt_mdd_MN, kp_opt_rms_MN : float
        Pad stiffness minimising MDD, RMS [MN/m] (refined in log k_p between grid points).
    mdd_min_J, rms_min_J : float
        The minima [J].
    curve : pandas.DataFrame
        kp_MN and the measures of every solve (rms_J, mdd_J, ..., ``converged``,
        ``error_estimate`` [-], ``sleeper_harmonics`` [-]).
    """

    speed_kmh: float
    ballast_stiffness_MN: float
    ratio: float
    kp_opt_mdd_MN: float
    mdd_min_J: float
    kp_opt_rms_MN: float
    rms_min_J: float
    curve: pd.DataFrame

    @property
    def converged(self) -> bool:
        """Whether every solve of the curve is converged (error estimate within 0.5 %)."""
        return bool(self.curve["converged"].all())

    def optimum_converged(self, measure: str) -> bool:
        """Whether the solves the optimum of ``measure`` ("mdd_J" or "rms_J") is taken from
        (:func:`minimum_points`) converged."""
        c = self.curve
        return minimum_converged(c["kp_MN"].to_numpy(), c[measure].to_numpy(), c["converged"].to_numpy())

    @property
    def mdd_opt_converged(self) -> bool:
        """Whether the solves the MDD optimum is taken from converged (:meth:`optimum_converged`)."""
        return self.optimum_converged("mdd_J")

    @property
    def rms_opt_converged(self) -> bool:
        """Whether the solves the RMS optimum is taken from converged (:meth:`optimum_converged`)."""
        return self.optimum_converged("rms_J")

    def to_dict(self) -> dict[str, Any]:
        """JSON form (``trackdeg design --json``)."""
        return {
            "speed_kmh": self.speed_kmh,
            "ballast_stiffness_MN_per_m": self.ballast_stiffness_MN,
            "r": self.ratio,
            "pad_stiffness_opt_mdd_MN_per_m": self.kp_opt_mdd_MN,
            "mdd_min_J": self.mdd_min_J,
            "pad_stiffness_opt_rms_MN_per_m": self.kp_opt_rms_MN,
            "rms_min_J": self.rms_min_J,
            "converged": self.converged,
            "not_converged_points": count_not_converged(self.curve),
            "mdd_opt_converged": self.mdd_opt_converged,
            "rms_opt_converged": self.rms_opt_converged,
            "curve": self.curve[["kp_MN", "mdd_J", "rms_J", "mdd_offset", "converged", "error_estimate",
                                 "sleeper_harmonics"]].to_dict(orient="list"),
        }


def design(
    speed_kmh: float,
    ballast_stiffness_MN: float,
    *,
    ratio: float = 0.25,
    pad_range_MN: tuple[float, float] = PAD_RANGE_MN,
    points: int = 25,
    rail: Rail = NOMINAL_RAIL,
    wheel: Wheel | None = None,
    nominal: Support = NOMINAL_SUPPORT,
    max_harmonics: int = STUDY_MAX_HARMONICS,
    jobs: int = 1,
    show_progress: bool = True,
) -> DesignResult:
    """The design chart of §3.6 in [1] for one track: RMS (Eq. (43) in [1]) and MDD (max |DD_i|,
    Eq. (45)) over ``points`` pad stiffnesses (log-spaced over ``pad_range_MN`` [MN/m], default
    Table 1's 30-1000 MN/m) at ``speed_kmh`` [km/h] and ballast stiffness ``ballast_stiffness_MN`` [MN/m]
    (damping at the nominal ratio c_b/k_b), with one degraded support of ratio ``ratio`` [-];
    the minimising pad stiffness of each (:func:`log_parabola_minimum`).

    Every solve takes the solver's automatic, checked harmonics (at most ``max_harmonics``
    [-]), carried along the curve from one pad stiffness to the next; a point whose error
    estimate exceeds the 0.5 % tolerance is flagged in ``curve["converged"]``
    (:attr:`DesignResult.converged`).

    Raises
    ------
    trackdeg.errors.ParameterError
        For a pad range not 0 < low < high, fewer than 3 points or r outside (0, 1].
    """
    lo, hi = pad_range_MN
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ParameterError("pad_range", f"need 0 < low < high [MN/m], got {pad_range_MN}")
    if points < 3:
        raise ParameterError("points", f"need at least 3, got {points}")
    if max_harmonics < 1:
        raise ParameterError("max_harmonics", f"must be >= 1, got {max_harmonics}")
    if not 0 < ratio <= 1:
        raise ParameterError("r", f"stiffness ratio must be in (0, 1], got {ratio}")
    base = nominal.with_ballast_stiffness(ballast_stiffness_MN * N_PER_M_PER_MN_PER_M, "constant_ratio")
    kps = np.geomspace(lo, hi, points)
    cases = [Case(float(speed_kmh), ratios=(ratio,),
                  nominal=replace(base, pad_stiffness=float(kp) * N_PER_M_PER_MN_PER_M),
                  rail=rail, wheel=wheel or Wheel(), labels=(("kp_MN", float(kp)),)) for kp in kps]
    curve = run_cases(cases, jobs=jobs, description="design", show_progress=show_progress, family=pad_family,
                      max_harmonics=max_harmonics)
    kmdd, mdd = log_parabola_minimum(kps, curve["mdd_J"].to_numpy())
    krms, rms = log_parabola_minimum(kps, curve["rms_J"].to_numpy())
    return DesignResult(float(speed_kmh), float(ballast_stiffness_MN), float(ratio), kmdd, mdd, krms, rms, curve)


def plot_design(result: DesignResult, path: Path) -> Path:
    """MDD and RMS [J] vs pad stiffness [MN/m] with the optima marked; PNG at ``path``."""
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    c = result.curve
    flags = Flags(c)
    for a, col, kopt, vmin, label in ((ax[0], "mdd_J", result.kp_opt_mdd_MN, result.mdd_min_J, "MDD"),
                                      (ax[1], "rms_J", result.kp_opt_rms_MN, result.rms_min_J, "RMS")):
        a.semilogx(c["kp_MN"], c[col], "o-", ms=3)
        flags.frame(a, c, "kp_MN", col, "r")
        a.plot([kopt], [vmin], "r*", ms=12, label=f"optimum {kopt:.0f} MN/m")
        flags.mark(a, [kopt], [vmin], [result.optimum_converged(col)], "k")
        a.set(xlabel="pad stiffness k_p [MN/m]", ylabel=f"{label} [J]")
        flags.key(a)
        a.grid(alpha=0.3)
    fig.suptitle(flags.title(f"{result.speed_kmh:g} km/h, k_b = {result.ballast_stiffness_MN:g} MN/m, "
                             f"r = {result.ratio:g}"))
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
