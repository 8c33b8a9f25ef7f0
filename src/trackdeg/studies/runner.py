"""The parametric studies of §3 in [1], figure by figure, and the design chart of §3.6.

Each study is a pure function ``<study>(resolution, jobs=..., show_progress=...)`` that returns
a dict of tidy :class:`pandas.DataFrame` (one row per solve, columns with their units in the
name: ``speed_kmh``, ``mdd_J``, ...). ``key_numbers(name, tables)`` reduces them to the numbers
quoted in docs/REPRODUCTION.md; ``plot(name, tables, folder)`` draws the figures (matplotlib,
Agg backend, imported lazily); :func:`run_study` writes PNG + CSV + ``summary.md`` +
``key_numbers.json`` into ``OUT/NAME/``.

Numerical choices, the same in every study unless a study says otherwise
--------------------------------------------------------------------------
- ``SolverSettings(harmonics=1)``: nh = 1 keeps every E_i within 0.5 % of nh = 8
  (tests/test_model.py; the ``convergence`` study shows it again at 300 km/h).
- Fixed section lengths N1 = 7, N3 = 35 (N = 43 with one degraded support) for every parameter
  set and speed, so that RMS (Eq. 43, taken over the whole period: N_e = N, see MODEL_NOTES) is
  averaged over the same length in every curve of a figure. Every row carries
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

import json
import math
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.core.model import SolverSettings, calibrate_section_lengths, indicators, receptance, solve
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
from trackdeg.errors import ConvergenceWarning, ParameterError
from trackdeg.pipeline.executors import parallel_map

if TYPE_CHECKING:
    import pandas as pd

#: Section lengths used by every study [-] (see the module docstring).
N1 = 7
N3 = 35
#: Sleeper-spacing harmonics nh of every study [-].
HARMONICS = 1
#: Tolerance of the §3.2 end criterion [-] (the solver's default tolerance).
END_TOLERANCE = 0.005
#: The nominal 54E1 rail of Table 1 in [1].
NOMINAL_RAIL = RAIL_PROFILES["54E1"]
#: Mega: MN/m -> N/m.
MEGA = 1e6
#: km/h -> m/s.
KMH = 1.0 / 3.6

STUDY_NAMES: tuple[str, ...] = (
    "convergence",
    "damping-benchmark",
    "stiffness-ratio",
    "degraded-count",
    "subgrade",
    "parameters",
    "design-chart",
)

Tables = dict[str, "pd.DataFrame"]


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
        Pad stiffnesses of :func:`design` [-].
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


def _grid(start: float, stop: float, step: float) -> tuple[float, ...]:
    n = int(round((stop - start) / step)) + 1
    return tuple(float(start + step * i) for i in range(n))


def _pad_axis(n: int) -> tuple[float, ...]:
    return tuple(float(round(x, 1)) for x in np.geomspace(30.0, 1000.0, n))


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
    """The :class:`Resolution` named ``name`` (``"full"`` or ``"coarse"``)."""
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
    harmonics : int
        nh [-].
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
    harmonics: int = HARMONICS
    keep_energy: bool = False
    extend: bool = True
    labels: tuple[tuple[str, Any], ...] = ()

    def track(self) -> Track:
        """The period of this case."""
        if not self.ratios:
            return Track(self.rail, self.sleeper_spacing, (self.nominal,), self.nominal)
        return hotspot_track(
            self.rail, self.nominal, self.ratios, self.n1, self.n3, self.sleeper_spacing, self.damping_model
        )


#: How often :func:`solve_case` lengthens N3 (x1.5 each) when the end criterion fails [-].
MAX_EXTENSIONS = 3


def solve_case(case: Case) -> dict[str, Any]:
    """Solve one :class:`Case`; the row of the study's table.

    The indicators are taken over the window N_e of the case's N1 + N2 + N3 supports (the
    same in every row of a study). If the §3.2 end criterion fails (E at either end of the
    period more than :data:`END_TOLERANCE` off the uniform value) and ``case.extend``, the
    period is lengthened behind the defect (N3 x1.5, up to :data:`MAX_EXTENSIONS` times) and
    the indicators are taken over the same window of the longer period.

    Columns: the labels, ``speed_kmh`` [km/h], ``rms_J``, ``rms_dd_J``, ``mdd_J``,
    ``dd_degraded_J`` (|DD| after the last degraded support), ``uniform_energy_J`` [J],
    ``mdd_offset`` (DD index of MDD minus N1: 0 = between the first degraded support and the
    next) [-], ``end_deviation`` (§3.2 end criterion of the period solved) [-], ``converged``,
    ``n_supports`` (N_e) and ``n3_period`` (N3 of the period solved) [-].
    """
    settings = SolverSettings(harmonics=case.harmonics, histories=False)
    window = case.n1 + len(case.ratios) + case.n3 if case.ratios else 1
    n3 = case.n3
    for attempt in range(MAX_EXTENSIONS + 1):
        track = replace(case, n3=n3).track()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            res = solve(track, case.wheel, case.speed_kmh * KMH, settings)
        u = res.uniform_energy
        end_dev = float(max(abs(res.energy[0] / u - 1.0), abs(res.energy[-1] / u - 1.0)))
        if not (case.extend and case.ratios) or end_dev <= END_TOLERANCE or attempt == MAX_EXTENSIONS:
            break
        n3 = int(math.ceil(1.5 * n3))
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
        end_deviation=end_dev,
        converged=bool(res.converged),
        n_supports=window,
        n3_period=n3,
    )
    if case.keep_energy:
        row["energy_J"] = energy.tolist()
    return row


def run_cases(
    cases: Sequence[Case], *, jobs: int = 1, description: str = "solving", show_progress: bool = True
) -> pd.DataFrame:
    """:func:`solve_case` for every case over ``jobs`` processes, with a rich progress bar
    (on stderr); one row per case, in order."""
    import pandas as pd
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=Console(stderr=True), disable=not show_progress) as bar:
        task = bar.add_task(description, total=len(cases))
        rows = parallel_map(solve_case, list(cases), jobs, lambda n: bar.advance(task, n))
    return pd.DataFrame(rows)


def _speed_cases(speeds: Iterable[float], **kwargs: Any) -> list[Case]:
    return [Case(speed_kmh=float(v), **kwargs) for v in speeds]


def _support(kb_MN: float, damping_model: DampingModel, **changes: float) -> Support:
    """The nominal support with k_b = ``kb_MN`` [MN/m] (damping per ``damping_model``)."""
    s = NOMINAL_SUPPORT.with_ballast_stiffness(kb_MN * MEGA, damping_model)
    return replace(s, **changes) if changes else s


# --------------------------------------------------------------------------------------
# Resonances
# --------------------------------------------------------------------------------------


def wheel_track_resonance(
    support: Support = NOMINAL_SUPPORT,
    *,
    rail: Rail = NOMINAL_RAIL,
    wheel: Wheel | None = None,
    sleeper_spacing: float = NOMINAL_SLEEPER_SPACING,
    frequencies_Hz: np.ndarray | None = None,
) -> dict[str, float]:
    """The first resonances of the uniform track and of the wheel on it, and the speeds at
    which the sleeper-passing frequency v / l_s meets them.

    The track receptance alpha_t(f) [m/N] is the rail's at a support
    (:func:`trackdeg.core.model.receptance`). The wheel/track system's receptance to a relative
    displacement between wheel and rail (a roughness) is alpha_t + 1/k_H - 1/(m_w omega^2)
    (rail, contact spring and wheel mass in series); the contact force per unit roughness,
    1 / |that|, peaks at the system's resonances.

    Returns
    -------
    dict
        ``track_f1_Hz`` (first peak of |alpha_t|), ``system_f1_Hz`` (first peak of the
        wheel/track contact-force response) [Hz], and ``track_v1_kmh`` and ``system_v1_kmh``,
        v = l_s f [km/h].
    """
    from scipy.signal import find_peaks

    wheel = wheel or Wheel()
    f = np.arange(10.0, 400.0, 0.5) if frequencies_Hz is None else np.asarray(frequencies_Hz, dtype=float)
    track = Track(rail, sleeper_spacing, (support,), support)
    # nh = 2 on a one-support period: the first resonance to < 1 Hz (75 Hz nominal, MODEL_NOTES).
    rec = receptance(track, f, sleeper_harmonics=2)
    omega = 2.0 * np.pi * f
    system = 1.0 / np.abs(rec.receptance + 1.0 / wheel.contact_stiffness - 1.0 / (wheel.unsprung_mass * omega**2))
    peaks, _ = find_peaks(system)
    f_track = float(rec.peaks_Hz[0]) if rec.peaks_Hz.size else math.nan
    f_system = float(f[peaks[0]]) if peaks.size else math.nan
    return {
        "track_f1_Hz": f_track,
        "system_f1_Hz": f_system,
        "track_v1_kmh": f_track * sleeper_spacing * 3.6,
        "system_v1_kmh": f_system * sleeper_spacing * 3.6,
    }


#: Smallest relative prominence of a resonance peak in the resonance tables [-]: the nominal
#: track's uniform-E peak at 100 km/h stands only 0.5 % above its neighbours.
PEAK_PROMINENCE = 0.002


def first_peak(
    speeds_kmh: Sequence[float], values: Sequence[float], *, min_prominence: float = 0.01
) -> tuple[float, float, float]:
    """The first local maximum of ``values`` over ``speeds_kmh`` whose prominence is at least
    ``min_prominence`` times its height.

    Returns (speed [km/h], value, relative prominence [-]); NaNs if there is none. A curve that
    only shows a shoulder, no local maximum, has no peak by this definition.
    """
    from scipy.signal import find_peaks

    v = np.asarray(values, dtype=float)
    s = np.asarray(speeds_kmh, dtype=float)
    idx, props = find_peaks(v, prominence=0.0)
    for i, p in zip(idx, props["prominences"], strict=True):
        if p >= min_prominence * v[i]:
            return float(s[i]), float(v[i]), float(p / v[i])
    return math.nan, math.nan, math.nan


def _at(df: pd.DataFrame, speed: float, column: str, **where: Any) -> float:
    """The value of ``column`` at ``speed`` [km/h] in the rows matching ``where``."""
    sel = np.isclose(df["speed_kmh"], speed)
    for key, val in where.items():
        sel &= np.isclose(df[key], val) if isinstance(val, float) else (df[key] == val)
    vals = df.loc[sel, column]
    if vals.empty:
        raise KeyError(f"no row at {speed} km/h with {where}")
    return float(vals.iloc[0])


def _nearest(speeds: Iterable[float], target: float) -> float:
    arr = np.asarray(list(speeds), dtype=float)
    return float(arr[np.argmin(np.abs(arr - target))])


def _linearity(speeds: np.ndarray, values: np.ndarray) -> dict[str, float]:
    """Least-squares line through the origin's neighbourhood: slope [J per km/h], R^2 [-]."""
    a, b = np.polyfit(speeds, values, 1)
    fit = a * speeds + b
    ss_res = float(np.sum((values - fit) ** 2))
    ss_tot = float(np.sum((values - values.mean()) ** 2))
    return {"slope_J_per_kmh": float(a), "intercept_J": float(b), "r2": 1.0 - ss_res / ss_tot}


# --------------------------------------------------------------------------------------
# Fig. 3: convergence
# --------------------------------------------------------------------------------------


def convergence(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 3 of [1]: E_i along the supports at 300 km/h, r = 0.25, nominal track, for
    increasing N1/N3 (nh = 1) and increasing nh (N1 = 7, N3 = 35), with the uniform track;
    the automatically chosen settings (calibrated N1/N3, the solver's automatic nh) are
    added as variants of their own.

    Tables
    ------
    ``energy``: variant, n1, n3, nh, support, offset (support - N1), energy_J, uniform_energy_J.
    ``variants``: one row per variant with its indicators, end_deviation and
    ``max_change`` = max over common offsets of |E - E_ref| / E_uniform against the largest
    N1/N3 (lengths) or the largest nh (harmonics) [-].
    ``chosen``: N1/N3 from :func:`trackdeg.core.model.calibrate_section_lengths` at 300 km/h and
    the nh the solver's automatic choice settles on; the fixed N1/N3 of the studies.
    """
    import pandas as pd

    r = resolution(res)
    speed = 300.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        c1, c3 = calibrate_section_lengths(NOMINAL_RAIL, NOMINAL_SUPPORT, (0.25,), Wheel(), speed * KMH,
                                           sleeper_spacing=NOMINAL_SLEEPER_SPACING)
        auto = solve(hotspot_track(NOMINAL_RAIL, NOMINAL_SUPPORT, (0.25,), N1, N3), Wheel(), speed * KMH,
                     SolverSettings(histories=False))
    auto_nh = int(auto.settings["sleeper_harmonics"])
    lengths = [(n1, n3, "") for n1, n3 in r.convergence_lengths]
    if (c1, c3) not in r.convergence_lengths:
        lengths.append((c1, c3, " (calibrated)"))
    harmonics = [(nh, "") for nh in r.convergence_harmonics]
    if auto_nh not in r.convergence_harmonics:
        harmonics.append((auto_nh, " (automatic)"))
    cases = [
        Case(speed, n1=n1, n3=n3, harmonics=1, keep_energy=True, extend=False,
             labels=(("variant", f"N1={n1}, N3={n3}, nh=1{tag}"), ("family", "lengths"), ("n1", n1), ("n3", n3),
                     ("nh", 1)))
        for n1, n3, tag in lengths
    ] + [
        Case(speed, harmonics=nh, keep_energy=True, extend=False,
             labels=(("variant", f"N1={N1}, N3={N3}, nh={nh}{tag}"), ("family", "harmonics"), ("n1", N1),
                     ("n3", N3), ("nh", nh)))
        for nh, tag in harmonics
    ]
    variants = run_cases(cases, jobs=jobs, description="convergence", show_progress=show_progress)
    rows = []
    for _, v in variants.iterrows():
        for i, e in enumerate(v["energy_J"]):
            rows.append({"variant": v["variant"], "family": v["family"], "n1": v["n1"], "n3": v["n3"],
                         "nh": v["nh"], "support": i, "offset": i - v["n1"], "energy_J": e,
                         "uniform_energy_J": v["uniform_energy_J"]})
    energy = pd.DataFrame(rows)
    changes = []
    for _, v in variants.iterrows():
        fam = energy[energy["family"] == v["family"]]
        ref_variant = fam.sort_values(["n3", "n1", "nh"]).iloc[-1]["variant"]
        ref = fam[fam["variant"] == ref_variant].set_index("offset")["energy_J"]
        mine = fam[fam["variant"] == v["variant"]].set_index("offset")["energy_J"]
        common = mine.index.intersection(ref.index)
        changes.append(float(np.max(np.abs(mine[common] - ref[common])) / v["uniform_energy_J"]))
    variants = variants.drop(columns="energy_J").assign(max_change=changes)
    chosen = pd.DataFrame([
        {"setting": "calibrated_n1", "value": c1}, {"setting": "calibrated_n3", "value": c3},
        {"setting": "auto_nh", "value": auto_nh},
        {"setting": "study_n1", "value": N1}, {"setting": "study_n3", "value": N3},
        {"setting": "study_nh", "value": HARMONICS},
    ])
    return {"energy": energy, "variants": variants, "chosen": chosen}


def _key_convergence(t: Tables) -> dict[str, Any]:
    v, ch = t["variants"], t["chosen"].set_index("setting")["value"]
    study = v[(v["n1"] == N1) & (v["n3"] == N3)]
    harm = v[v["family"] == "harmonics"]
    nh1 = harm[harm["nh"] == 1].iloc[0]
    return {
        "speed_kmh": 300.0,
        "calibrated_n1": int(ch["calibrated_n1"]),
        "calibrated_n3": int(ch["calibrated_n3"]),
        "auto_nh": int(ch["auto_nh"]),
        "study_n1": N1,
        "study_n3": N3,
        "study_end_deviation": float(study["end_deviation"].min()),
        "nh1_max_change_vs_max_nh": float(nh1["max_change"]),
        "max_nh": int(harm["nh"].max()),
        "mdd_J_by_variant": dict(zip(v["variant"], v["mdd_J"].round(4), strict=True)),
        "end_deviation_by_variant": dict(zip(v["variant"], v["end_deviation"].round(5), strict=True)),
    }


# --------------------------------------------------------------------------------------
# Fig. 4: damping benchmark (constant ballast damping)
# --------------------------------------------------------------------------------------

#: Ballast damping factors of Fig. 4(f) [-] and their k_b [MN/m].
DAMPING_FACTORS = (1.0, 2.0, 4.0)
DAMPING_FACTOR_KB_MN = 100.0


def damping_benchmark(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 4 of [1], constant ballast damping c_b = 55 kN s/m: uniform track and one
    degraded support (r = 0.75) over k_b and speed, all four measures; MDD at
    k_b = 100 MN/m with c_b x1, x2, x4 (nominal and degraded supports alike).

    Tables ``measures`` (kb_MN, speed_kmh, ...), ``damping`` (factor, speed_kmh, ...),
    ``resonance`` (kb_MN, resonances and the first peak of each curve).
    """
    import pandas as pd

    r = resolution(res)
    cases = [
        c for kb in r.ballast_stiffness_MN
        for c in _speed_cases(r.speeds_kmh, ratios=(0.75,), nominal=_support(kb, "constant"),
                              damping_model="constant", labels=(("kb_MN", kb),))
    ]
    measures = run_cases(cases, jobs=jobs, description="damping-benchmark k_b", show_progress=show_progress)
    base = _support(DAMPING_FACTOR_KB_MN, "constant")
    cases = [
        c for f in DAMPING_FACTORS
        for c in _speed_cases(r.peak_speeds_kmh, ratios=(0.75,),
                              nominal=replace(base, ballast_damping=base.ballast_damping * f),
                              damping_model="constant", labels=(("factor", f),))
    ]
    damping = run_cases(cases, jobs=jobs, description="damping-benchmark c_b", show_progress=show_progress)
    rows = []
    for kb in r.ballast_stiffness_MN:
        m = measures[measures["kb_MN"] == kb]
        row: dict[str, Any] = {"kb_MN": kb, **wheel_track_resonance(_support(kb, "constant"))}
        for col in ("uniform_energy_J", "rms_J", "mdd_J"):
            row[f"{col}_peak_kmh"] = first_peak(m["speed_kmh"], m[col], min_prominence=PEAK_PROMINENCE)[0]
        rows.append(row)
    return {"measures": measures, "damping": damping, "resonance": pd.DataFrame(rows)}


def _key_damping(t: Tables) -> dict[str, Any]:
    d = t["damping"]
    peaks = {}
    for f in DAMPING_FACTORS:
        s = d[d["factor"] == f]
        v, val, prom = first_peak(s["speed_kmh"], s["mdd_J"], min_prominence=0.0)
        peaks[f"x{f:g}"] = {"peak_kmh": v, "peak_mdd_J": val, "relative_prominence": prom,
                            "mean_mdd_J": float(s["mdd_J"].mean())}
    m = t["measures"]
    speeds = sorted(m["speed_kmh"].unique())
    agree = []
    for v in speeds:
        s = m[np.isclose(m["speed_kmh"], v)]
        agree.append(float((s["mdd_offset"] == 0).mean()))
    return {
        "damping_kb_MN": DAMPING_FACTOR_KB_MN,
        "mdd_peak_by_damping": peaks,
        "resonance": t["resonance"].round(1).to_dict(orient="records"),
        "share_of_rows_mdd_at_degraded": float((m["mdd_offset"] == 0).mean()),
        "max_end_deviation": float(max(m["end_deviation"].max(), d["end_deviation"].max())),
    }


# --------------------------------------------------------------------------------------
# Fig. 5: stiffness ratio
# --------------------------------------------------------------------------------------


def stiffness_ratio(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 5 of [1]: one degraded support with r = 0.25, 0.5, 0.75 (constant damping
    ratio), nominal track, all four measures vs speed; and the nominal track's resonances.

    Tables ``measures`` (r, speed_kmh, ...) and ``resonance`` (one row).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for ratio in (0.25, 0.5, 0.75)
             for c in _speed_cases(r.speeds_kmh, ratios=(ratio,), labels=(("r", ratio),))]
    measures = run_cases(cases, jobs=jobs, description="stiffness-ratio", show_progress=show_progress)
    row: dict[str, Any] = wheel_track_resonance()
    m = measures[measures["r"] == 0.25]
    for col in ("uniform_energy_J", "rms_J", "mdd_J"):
        row[f"{col}_peak_kmh"] = first_peak(m["speed_kmh"], m[col], min_prominence=PEAK_PROMINENCE)[0]
    return {"measures": measures, "resonance": pd.DataFrame([row])}


def _key_ratio(t: Tables) -> dict[str, Any]:
    m = t["measures"]
    speeds = np.array(sorted(m["speed_kmh"].unique()))
    ratios: dict[str, Any] = {}
    for v in (80.0, 140.0, 200.0, 300.0):
        vv = _nearest(speeds, v)
        mdd = {r: _at(m, vv, "mdd_J", r=r) for r in (0.25, 0.5, 0.75)}
        rms = {r: _at(m, vv, "rms_J", r=r) for r in (0.25, 0.5, 0.75)}
        ratios[f"{vv:g}"] = {
            "mdd_J": {f"r={r:g}": round(x, 4) for r, x in mdd.items()},
            "mdd_0.25_over_0.75": mdd[0.25] / mdd[0.75],
            "mdd_0.5_over_0.75": mdd[0.5] / mdd[0.75],
            "mdd_step_0.75_to_0.5_J": mdd[0.5] - mdd[0.75],
            "mdd_step_0.5_to_0.25_J": mdd[0.25] - mdd[0.5],
            "rms_0.25_over_0.75": rms[0.25] / rms[0.75],
        }
    order = []
    progressive = []
    for v in speeds:
        mdd = [_at(m, v, "mdd_J", r=r) for r in (0.25, 0.5, 0.75)]
        order.append(mdd[0] > mdd[1] > mdd[2])
        progressive.append((mdd[0] - mdd[1]) > (mdd[1] - mdd[2]))
    lin = {}
    for r in (0.25, 0.5, 0.75):
        s = m[m["r"] == r]
        lin[f"r={r:g}"] = {"mdd": _linearity(s["speed_kmh"].to_numpy(), s["mdd_J"].to_numpy()),
                           "rms": _linearity(s["speed_kmh"].to_numpy(), s["rms_J"].to_numpy())}
    u = m[m["r"] == 0.25]
    lin["uniform"] = _linearity(u["speed_kmh"].to_numpy(), u["uniform_energy_J"].to_numpy())
    growth = {}
    lo, hi = _nearest(speeds, 150.0), _nearest(speeds, 300.0)
    for r in (0.25, 0.5, 0.75):
        s = m[m["r"] == r].sort_values("speed_kmh")
        growth[f"r={r:g}"] = {
            # Power-law exponent p of X ~ v^p between 150 and 300 km/h (p = 1: linear).
            "mdd_exponent_150_300": math.log(_at(m, hi, "mdd_J", r=r) / _at(m, lo, "mdd_J", r=r)) / math.log(hi / lo),
            "rms_exponent_150_300": math.log(_at(m, hi, "rms_J", r=r) / _at(m, lo, "rms_J", r=r)) / math.log(hi / lo),
            "share_of_speed_steps_mdd_increasing": float((np.diff(s["mdd_J"].to_numpy()) > 0).mean()),
            "share_of_speed_steps_rms_increasing": float((np.diff(s["rms_J"].to_numpy()) > 0).mean()),
        }
    growth["uniform"] = {"exponent_150_300": math.log(_at(m, hi, "uniform_energy_J", r=0.25)
                                                      / _at(m, lo, "uniform_energy_J", r=0.25)) / math.log(hi / lo)}
    dd_share = float((m["mdd_offset"] == 0).mean())
    return {
        "at_speed": ratios,
        "share_of_speeds_mdd_ordered": float(np.mean(order)),
        "speeds_not_ordered_kmh": [float(v) for v, ok in zip(speeds, order, strict=True) if not ok],
        "share_of_speeds_progressive": float(np.mean(progressive)),
        "linearity": lin,
        "growth": growth,
        "share_of_rows_mdd_at_degraded": dd_share,
        "mdd_offsets_seen": sorted(int(x) for x in m["mdd_offset"].unique()),
        "resonance": t["resonance"].round(2).to_dict(orient="records")[0],
        "max_end_deviation": float(m["end_deviation"].max()),
    }


# --------------------------------------------------------------------------------------
# Fig. 6: number of adjacent degraded supports
# --------------------------------------------------------------------------------------

#: Relative MDD growth below which one more degraded support counts as "no longer
#: significant" [-].
SATURATION_TOLERANCE = 0.05
#: "No longer significant" for the claim of §3.4 / conclusion iv: every MDD(n > 3) within
#: this fraction of MDD(3) [-].
CLAIM_TOLERANCE = 0.10


def degraded_count(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 6 of [1]: 1..6 adjacent degraded supports, r = 0.25, over speed. The period is
    kept at N = N1 + 1 + N3 = 43 supports (N3 = 36 - N2) so that RMS averages the same length.

    Tables ``measures`` (n_degraded, speed_kmh, ...) and ``saturation`` (per speed: MDD(n) /
    MDD(1) for each n, and ``saturation_count``, the smallest n beyond which MDD changes by
    less than :data:`SATURATION_TOLERANCE` for every further n).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for n in r.degraded_counts
             for c in _speed_cases(r.few_speeds_kmh, ratios=(0.25,) * n, n3=N3 + 1 - n,
                                   labels=(("n_degraded", n),))]
    measures = run_cases(cases, jobs=jobs, description="degraded-count", show_progress=show_progress)
    rows = []
    counts = sorted(r.degraded_counts)
    for v in sorted(measures["speed_kmh"].unique()):
        mdd = np.array([_at(measures, v, "mdd_J", n_degraded=n) for n in counts])
        row: dict[str, Any] = {"speed_kmh": v}
        for n, x in zip(counts, mdd, strict=True):
            row[f"mdd_{n}_over_1"] = x / mdd[0]
        row["saturation_count"] = saturation_count(counts, mdd)
        if 3 in counts and counts[-1] > 3:
            i3 = counts.index(3)
            row["mdd_max_over_3"] = float(mdd.max() / mdd[i3])
            # The paper's claim in one number: how far MDD moves beyond 3 degraded supports.
            row["mdd_dev_beyond_3"] = float(np.max(np.abs(mdd[i3 + 1:] / mdd[i3] - 1.0)))
        rows.append(row)
    return {"measures": measures, "saturation": pd.DataFrame(rows)}


def saturation_count(counts: Sequence[int], mdd: Sequence[float], tol: float = SATURATION_TOLERANCE) -> int:
    """The smallest count n such that |MDD(m) / MDD(n) - 1| < ``tol`` for every m > n [-]."""
    mdd = np.asarray(mdd, dtype=float)
    for i, n in enumerate(counts):
        if np.all(np.abs(mdd[i + 1:] / mdd[i] - 1.0) < tol):
            return int(n)
    return int(counts[-1])


def _key_count(t: Tables) -> dict[str, Any]:
    s, m = t["saturation"], t["measures"]
    beyond = s[s["saturation_count"] > 3]
    holds = s[s["mdd_dev_beyond_3"] < CLAIM_TOLERANCE]
    return {
        "claim_tolerance": CLAIM_TOLERANCE,
        "speeds_where_mdd_stays_within_tolerance_of_mdd3_kmh": holds["speed_kmh"].astype(float).tolist(),
        "share_of_speeds_claim_holds": float(len(holds) / len(s)),
        "max_mdd_dev_beyond_3": float(s["mdd_dev_beyond_3"].max()),
        "speed_of_max_mdd_dev_beyond_3_kmh": float(s.loc[s["mdd_dev_beyond_3"].idxmax(), "speed_kmh"]),
        "mdd_n_over_1_at_300": {str(n): float(s.iloc[-1][f"mdd_{n}_over_1"])
                                for n in sorted(m["n_degraded"].unique())},
        "mdd_n_over_1_at_140": {str(n): float(s.loc[np.isclose(s["speed_kmh"], _nearest(s["speed_kmh"], 140)),
                                                    f"mdd_{n}_over_1"].iloc[0])
                                for n in sorted(m["n_degraded"].unique())},
        "saturation_tolerance": SATURATION_TOLERANCE,
        "saturation_count_by_speed": dict(zip(s["speed_kmh"].astype(float), s["saturation_count"].astype(int),
                                              strict=True)),
        "speeds_saturating_beyond_3_kmh": beyond["speed_kmh"].astype(float).tolist(),
        "max_mdd_max_over_3": float(s["mdd_max_over_3"].max()),
        "speed_of_max_mdd_max_over_3_kmh": float(s.loc[s["mdd_max_over_3"].idxmax(), "speed_kmh"]),
        "mdd_max_over_3_at_300": float(s.loc[np.isclose(s["speed_kmh"], s["speed_kmh"].max()), "mdd_max_over_3"]
                                       .iloc[0]),
        "max_end_deviation": float(m["end_deviation"].max()),
    }


# --------------------------------------------------------------------------------------
# Fig. 7: subgrade stiffness x stiffness ratio
# --------------------------------------------------------------------------------------

#: Damping-ratio factors of Fig. 7(d) [-] (c_b / k_b x factor, k_b nominal, r = 0.25).
DAMPING_RATIO_FACTORS = (1.0, 2.0, 4.0)


def subgrade(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 7 of [1]: k_b over the resolution's range x r, RMS and MDD vs speed (constant
    damping ratio); (d) the damping ratio x1, x2, x4 at nominal k_b, r = 0.25.

    Tables ``measures`` (kb_MN, r, speed_kmh, ...), ``damping_ratio`` (factor, speed_kmh,
    ...) and ``resonance`` (kb_MN, resonances, first RMS and uniform-E peaks at r = 0.25).
    """
    import pandas as pd

    r = resolution(res)
    cases = [c for kb in r.ballast_stiffness_MN for ratio in r.ratios
             for c in _speed_cases(r.few_speeds_kmh, ratios=(ratio,), nominal=_support(kb, "constant_ratio"),
                                   labels=(("kb_MN", kb), ("r", ratio)))]
    measures = run_cases(cases, jobs=jobs, description="subgrade", show_progress=show_progress)
    cases = [c for f in DAMPING_RATIO_FACTORS
             for c in _speed_cases(r.peak_speeds_kmh, ratios=(0.25,),
                                   nominal=_support(50.0, "constant_ratio",
                                                    ballast_damping=NOMINAL_SUPPORT.ballast_damping * f),
                                   labels=(("factor", f),))]
    damping = run_cases(cases, jobs=jobs, description="subgrade damping ratio", show_progress=show_progress)
    rows = []
    for kb in r.ballast_stiffness_MN:
        mm = measures[(measures["kb_MN"] == kb) & (measures["r"] == min(r.ratios))]
        row: dict[str, Any] = {"kb_MN": kb, **wheel_track_resonance(_support(kb, "constant_ratio"))}
        for col in ("uniform_energy_J", "rms_J", "mdd_J"):
            row[f"{col}_peak_kmh"] = first_peak(mm["speed_kmh"], mm[col], min_prominence=PEAK_PROMINENCE)[0]
        rows.append(row)
    return {"measures": measures, "damping_ratio": damping, "resonance": pd.DataFrame(rows)}


def _key_subgrade(t: Tables) -> dict[str, Any]:
    m = t["measures"]
    kbs = sorted(m["kb_MN"].unique())
    out: dict[str, Any] = {}
    per_r: dict[str, Any] = {}
    for ratio, g in m.groupby("r"):
        entry: dict[str, Any] = {}
        for col in ("mdd_J", "rms_J"):
            p = g.pivot_table(index="speed_kmh", columns="kb_MN", values=col)
            soft_gt_stiff = p[kbs[0]] > p[kbs[-1]]
            entry[col[:-2]] = {
                "share_of_speeds_softest_above_stiffest": float(soft_gt_stiff.mean()),
                "share_of_speeds_softest_is_highest": float((p.idxmax(axis=1) == kbs[0]).mean()),
                "share_of_speeds_decreasing_with_kb": float((p.diff(axis=1).iloc[:, 1:] < 0).all(axis=1).mean()),
                "speeds_softest_below_stiffest_kmh": [float(v) for v in p.index[~soft_gt_stiff]],
            }
        per_r[f"r={ratio:g}"] = entry
    out["by_ratio"] = per_r
    speeds = sorted(m["speed_kmh"].unique())
    soft_stiff = {}
    for v in (80.0, 140.0, 300.0):
        vv = _nearest(speeds, v)
        soft_stiff[f"{vv:g}"] = {
            f"r={ratio:g}": _at(m, vv, "mdd_J", kb_MN=kbs[0], r=ratio) / _at(m, vv, "mdd_J", kb_MN=kbs[-1], r=ratio)
            for ratio in sorted(m["r"].unique())
        }
    out["mdd_softest_over_stiffest"] = soft_stiff
    out["kb_range_MN"] = [float(kbs[0]), float(kbs[-1])]
    d = t["damping_ratio"]
    dpk = {}
    for f in DAMPING_RATIO_FACTORS:
        s = d[d["factor"] == f]
        dpk[f"x{f:g}"] = {
            "uniform_peak": first_peak(s["speed_kmh"], s["uniform_energy_J"], min_prominence=0.0),
            "mdd_peak": first_peak(s["speed_kmh"], s["mdd_J"], min_prominence=0.0),
            "mean_mdd_J": float(s["mdd_J"].mean()),
            "mean_rms_J": float(s["rms_J"].mean()),
        }
    out["damping_ratio_peaks"] = dpk
    out["resonance"] = t["resonance"].round(1).to_dict(orient="records")
    out["max_end_deviation"] = float(max(m["end_deviation"].max(), d["end_deviation"].max()))
    return out


# --------------------------------------------------------------------------------------
# Fig. 8: all parameters of Table 1
# --------------------------------------------------------------------------------------

#: The parameters of Fig. 8 in [1] and their Table 1 key.
PARAMETERS: tuple[str, ...] = (
    "pad_stiffness", "unsprung_mass", "sleeper_mass", "pad_damping", "sleeper_spacing", "rail_profile",
)


def _parameter_cases(name: str, level: str, value: float | str, speeds: Iterable[float]) -> list[Case]:
    labels = (("parameter", name), ("level", level), ("value", str(value)))
    if name in ("pad_stiffness", "sleeper_mass", "pad_damping"):
        return _speed_cases(speeds, nominal=replace(NOMINAL_SUPPORT, **{name: float(value)}), labels=labels)
    if name == "unsprung_mass":
        return _speed_cases(speeds, wheel=Wheel(unsprung_mass=float(value)), labels=labels)
    if name == "sleeper_spacing":
        return _speed_cases(speeds, sleeper_spacing=float(value), labels=labels)
    if name == "rail_profile":
        return _speed_cases(speeds, rail=RAIL_PROFILES[str(value)], labels=labels)
    raise ParameterError("parameter", f"unknown {name!r}; valid: {', '.join(PARAMETERS)}")


def _levels(name: str) -> list[tuple[str, float | str]]:
    if name == "rail_profile":
        return [("nominal", "54E1"), ("upper", "60E1")]
    p = TABLE1[name]
    out: list[tuple[str, float | str]] = [("nominal", p.nominal)]
    if p.lower is not None:
        out.insert(0, ("lower", p.lower))
    if p.upper is not None:
        out.append(("upper", p.upper))
    return out


def parameters(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Fig. 8 of [1]: each parameter of Table 1 at its lower / nominal / upper value (the
    others nominal), r = 0.25, RMS and MDD vs speed.

    Table ``measures`` (parameter, level, value [SI, as text], speed_kmh, ...).
    """
    r = resolution(res)
    cases = [c for name in PARAMETERS for level, value in _levels(name)
             for c in _parameter_cases(name, level, value, r.few_speeds_kmh)]
    return {"measures": run_cases(cases, jobs=jobs, description="parameters", show_progress=show_progress)}


def _key_parameters(t: Tables) -> dict[str, Any]:
    m = t["measures"]
    speeds = sorted(m["speed_kmh"].unique())
    out: dict[str, Any] = {}
    for name in PARAMETERS:
        g = m[m["parameter"] == name]
        levels = [lv for lv in ("lower", "upper") if (g["level"] == lv).any()]
        entry: dict[str, Any] = {}
        for lv in levels:
            ratios_mdd, ratios_rms = [], []
            for v in speeds:
                ratios_mdd.append(_at(g, v, "mdd_J", level=lv) / _at(g, v, "mdd_J", level="nominal"))
                ratios_rms.append(_at(g, v, "rms_J", level=lv) / _at(g, v, "rms_J", level="nominal"))
            ratios_mdd, ratios_rms = np.array(ratios_mdd), np.array(ratios_rms)
            entry[lv] = {
                "value": g.loc[g["level"] == lv, "value"].iloc[0],
                "mdd_over_nominal": {f"{_nearest(speeds, v):g}": float(ratios_mdd[speeds.index(_nearest(speeds, v))])
                                     for v in (80.0, 140.0, 300.0)},
                "rms_over_nominal": {f"{_nearest(speeds, v):g}": float(ratios_rms[speeds.index(_nearest(speeds, v))])
                                     for v in (80.0, 140.0, 300.0)},
                "mdd_over_nominal_min_max": [float(ratios_mdd.min()), float(ratios_mdd.max())],
                "rms_over_nominal_min_max": [float(ratios_rms.min()), float(ratios_rms.max())],
                "share_of_speeds_mdd_below_nominal": float((ratios_mdd < 1.0).mean()),
                "max_abs_mdd_change": float(np.max(np.abs(ratios_mdd - 1.0))),
                "speed_of_max_mdd_change_kmh": float(speeds[int(np.argmax(np.abs(ratios_mdd - 1.0)))]),
            }
        out[name] = entry
    top = f"{_nearest(speeds, 300):g}"
    out["rail_60E1_mdd_change_at_300"] = out["rail_profile"]["upper"]["mdd_over_nominal"][top] - 1
    out["rail_60E1_rms_change_at_300"] = out["rail_profile"]["upper"]["rms_over_nominal"][top] - 1
    out["pad_1000_over_30_mdd"] = {
        f"{v:g}": _at(m, v, "mdd_J", parameter="pad_stiffness", level="upper")
        / _at(m, v, "mdd_J", parameter="pad_stiffness", level="lower") for v in speeds
    }
    out["pad_1000_over_30_rms"] = {
        f"{v:g}": _at(m, v, "rms_J", parameter="pad_stiffness", level="upper")
        / _at(m, v, "rms_J", parameter="pad_stiffness", level="lower") for v in speeds
    }
    out["max_end_deviation"] = float(m["end_deviation"].max())
    out["worst_end_deviation_row"] = m.loc[m["end_deviation"].idxmax(), ["parameter", "level", "speed_kmh"]].to_dict()
    return out


# --------------------------------------------------------------------------------------
# Figs. 9-10: design chart, and the designer's tool
# --------------------------------------------------------------------------------------


def _log_parabola_minimum(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The minimum of y over x (x > 0), refined by a parabola in log x through the grid
    minimum and its neighbours; at an end of the grid, that end."""
    i = int(np.argmin(y))
    if i == 0 or i == len(x) - 1:
        return float(x[i]), float(y[i])
    lx = np.log(x[i - 1:i + 2])
    a, b, c = np.polyfit(lx, y[i - 1:i + 2], 2)
    if a <= 0:
        return float(x[i]), float(y[i])
    lmin = -b / (2 * a)
    return float(np.exp(lmin)), float(a * lmin**2 + b * lmin + c)


def design_chart(res: str | Resolution = "full", *, jobs: int = 1, show_progress: bool = True) -> Tables:
    """Figs. 9-10 of [1]: MDD and RMS over k_b 30-200 MN/m x k_p 30-1000 MN/m at 80, 140 and
    300 km/h, for each r; the pad stiffness that minimises each, per k_b, speed and r.

    Tables ``grid`` (kb_MN, kp_MN, r, speed_kmh, ...) and ``optimum`` (kb_MN, r, speed_kmh,
    kp_opt_mdd_MN, mdd_min_J, kp_opt_rms_MN, rms_min_J; the optimum refined in log k_p).
    """
    import pandas as pd

    r = resolution(res)
    cases = [
        Case(float(v), ratios=(ratio,), nominal=_support(kb, "constant_ratio", pad_stiffness=kp * MEGA),
             labels=(("kb_MN", kb), ("kp_MN", kp), ("r", ratio)))
        for v in r.design_speeds_kmh for ratio in r.ratios for kb in r.design_ballast_MN for kp in r.design_pad_MN
    ]
    grid = run_cases(cases, jobs=jobs, description="design-chart", show_progress=show_progress)
    rows = []
    for (kb, ratio, v), g in grid.groupby(["kb_MN", "r", "speed_kmh"]):
        g = g.sort_values("kp_MN")
        kp = g["kp_MN"].to_numpy()
        kmdd, mdd = _log_parabola_minimum(kp, g["mdd_J"].to_numpy())
        krms, rms = _log_parabola_minimum(kp, g["rms_J"].to_numpy())
        rows.append({"kb_MN": kb, "r": ratio, "speed_kmh": v, "kp_opt_mdd_MN": kmdd, "mdd_min_J": mdd,
                     "kp_opt_rms_MN": krms, "rms_min_J": rms})
    return {"grid": grid, "optimum": pd.DataFrame(rows)}


def _key_design(t: Tables) -> dict[str, Any]:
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
        kp_MN and the measures of every solve (rms_J, mdd_J, ...).
    """

    speed_kmh: float
    ballast_stiffness_MN: float
    ratio: float
    kp_opt_mdd_MN: float
    mdd_min_J: float
    kp_opt_rms_MN: float
    rms_min_J: float
    curve: pd.DataFrame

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
            "curve": self.curve[["kp_MN", "mdd_J", "rms_J", "mdd_offset"]].to_dict(orient="list"),
        }


def design(
    speed_kmh: float,
    ballast_stiffness_MN: float,
    *,
    ratio: float = 0.25,
    pad_range_MN: tuple[float, float] = (30.0, 1000.0),
    points: int = 25,
    rail: Rail = NOMINAL_RAIL,
    wheel: Wheel | None = None,
    nominal: Support = NOMINAL_SUPPORT,
    jobs: int = 1,
    show_progress: bool = True,
) -> DesignResult:
    """The design chart of §3.6 in [1] for one track: MDD and RMS over ``points`` pad
    stiffnesses (log-spaced over ``pad_range_MN`` [MN/m]) at ``speed_kmh`` [km/h] and ballast
    stiffness ``ballast_stiffness_MN`` [MN/m] (damping at the nominal ratio c_b/k_b), with one
    degraded support of ratio ``ratio``; the minimising pad stiffness of each.
    """
    lo, hi = pad_range_MN
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ParameterError("pad_range", f"need 0 < low < high [MN/m], got {pad_range_MN}")
    if points < 3:
        raise ParameterError("points", f"need at least 3, got {points}")
    if not 0 < ratio <= 1:
        raise ParameterError("r", f"stiffness ratio must be in (0, 1], got {ratio}")
    base = nominal.with_ballast_stiffness(ballast_stiffness_MN * MEGA, "constant_ratio")
    kps = np.geomspace(lo, hi, points)
    cases = [Case(float(speed_kmh), ratios=(ratio,), nominal=replace(base, pad_stiffness=float(kp) * MEGA),
                  rail=rail, wheel=wheel or Wheel(), labels=(("kp_MN", float(kp)),)) for kp in kps]
    curve = run_cases(cases, jobs=jobs, description="design", show_progress=show_progress)
    kmdd, mdd = _log_parabola_minimum(kps, curve["mdd_J"].to_numpy())
    krms, rms = _log_parabola_minimum(kps, curve["rms_J"].to_numpy())
    return DesignResult(float(speed_kmh), float(ballast_stiffness_MN), float(ratio), kmdd, mdd, krms, rms, curve)


def plot_design(result: DesignResult, path: Path) -> Path:
    """MDD and RMS vs pad stiffness with the optima marked; PNG at ``path``."""
    plt = _pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    c = result.curve
    for a, col, kopt, vmin, label in ((ax[0], "mdd_J", result.kp_opt_mdd_MN, result.mdd_min_J, "MDD"),
                                      (ax[1], "rms_J", result.kp_opt_rms_MN, result.rms_min_J, "RMS")):
        a.semilogx(c["kp_MN"], c[col], "o-", ms=3)
        a.plot([kopt], [vmin], "r*", ms=12, label=f"optimum {kopt:.0f} MN/m")
        a.set(xlabel="pad stiffness k_p [MN/m]", ylabel=f"{label} [J]")
        a.legend()
        a.grid(alpha=0.3)
    fig.suptitle(f"{result.speed_kmh:g} km/h, k_b = {result.ballast_stiffness_MN:g} MN/m, r = {result.ratio:g}")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------------------


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: Resolution of the saved figures [dots per inch]; keeps each PNG well under 200 kB.
DPI = 72


def _save(fig: Any, folder: Path, name: str, dpi: int = DPI) -> Path:
    plt = _pyplot()
    path = folder / f"{name}.png"
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _plot_convergence(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    e = t["energy"]
    ch = t["chosen"].set_index("setting")["value"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True, sharey=True)
    for a, fam in zip(ax, ("lengths", "harmonics"), strict=True):
        for var, g in e[e["family"] == fam].groupby("variant", sort=False):
            study = g["n1"].iloc[0] == N1 and g["n3"].iloc[0] == N3 and g["nh"].iloc[0] == HARMONICS
            chosen = "(calibrated)" in var or "(automatic)" in var
            style = "o-" if study else ("s--" if chosen else ".-")
            a.plot(g["offset"], g["energy_J"], style, ms=4 if study or chosen else 3, lw=2 if study else 1,
                   label=f"{var}{'  (studies)' if study else ''}")
        a.axhline(e["uniform_energy_J"].iloc[0], color="k", ls="--", lw=1, label="uniform track")
        a.axvline(0, color="grey", lw=0.5)
        a.set(xlabel="support index - N1 (0 = degraded support)", title=f"increasing {fam}")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("E_i per passage [J]")
    fig.suptitle(f"Fig. 3: 300 km/h, r = 0.25; calibrated N1/N3 = {int(ch['calibrated_n1'])}/"
                 f"{int(ch['calibrated_n3'])}, automatic nh = {int(ch['auto_nh'])}")
    return [_save(fig, folder, "convergence")]


def _plot_damping(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    m, d, rs = t["measures"], t["damping"], t["resonance"].set_index("kb_MN")
    fig, ax = plt.subplots(2, 3, figsize=(13, 7), constrained_layout=True)
    panels = (("uniform_energy_J", "(a) uniform track E"), ("rms_J", "(b) RMS"), ("rms_dd_J", "(c) RMS(DD)"),
              ("mdd_J", "(d) MDD"), ("dd_degraded_J", "(e) |DD| after degraded support"))
    for a, (col, title) in zip(ax.flat, panels, strict=False):
        for kb, g in m.groupby("kb_MN"):
            line, = a.plot(g["speed_kmh"], g[col], label=f"k_b = {kb:g} MN/m")
            if col == "uniform_energy_J":
                a.axvline(rs.loc[kb, "system_v1_kmh"], color=line.get_color(), ls=":", lw=1)
        a.set(title=title, xlabel="speed [km/h]", ylabel="[J]")
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=7, title="dotted: v = l_s f1(wheel/track)", title_fontsize=7)
    a = ax[1, 2]
    for f, g in d.groupby("factor"):
        a.plot(g["speed_kmh"], g["mdd_J"], label=f"c_b x{f:g}")
    a.set(title=f"(f) MDD, k_b = {DAMPING_FACTOR_KB_MN:g} MN/m", xlabel="speed [km/h]", ylabel="[J]")
    a.legend(fontsize=7)
    a.grid(alpha=0.3)
    fig.suptitle("Fig. 4: one degraded support r = 0.75, constant ballast damping c_b = 55 kN s/m")
    return [_save(fig, folder, "damping_benchmark")]


def _plot_ratio(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    m, rs = t["measures"], t["resonance"].iloc[0]
    fig, ax = plt.subplots(1, 4, figsize=(15, 3.8), constrained_layout=True)
    panels = (("rms_J", "(a) RMS"), ("rms_dd_J", "(b) RMS(DD)"), ("mdd_J", "(c) MDD"),
              ("dd_degraded_J", "(d) |DD| after degraded support"))
    for a, (col, title) in zip(ax, panels, strict=True):
        for ratio, g in m.groupby("r"):
            a.plot(g["speed_kmh"], g[col], label=f"r = {ratio:g}")
        if col == "rms_J":
            g = m[m["r"] == 0.25]
            a.plot(g["speed_kmh"], g["uniform_energy_J"], "k--", lw=1, label="uniform E")
        a.axvline(rs["system_v1_kmh"], color="grey", ls=":", lw=1)
        a.axvline(rs["track_v1_kmh"], color="grey", ls="-.", lw=1)
        a.set(title=title, xlabel="speed [km/h]", ylabel="[J]")
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=7)
    fig.suptitle(f"Fig. 5: stiffness ratio; dotted v = l_s f1 wheel/track ({rs['system_f1_Hz']:.0f} Hz), "
                 f"dash-dot v = l_s f1 track alone ({rs['track_f1_Hz']:.0f} Hz)")
    return [_save(fig, folder, "stiffness_ratio")]


def _plot_count(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    m, s = t["measures"], t["saturation"]
    speeds = sorted(m["speed_kmh"].unique())
    show = sorted({_nearest(speeds, v) for v in (40, 80, 140, 200, 250, 300)})
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.8), constrained_layout=True)
    for v in show:
        g = m[np.isclose(m["speed_kmh"], v)].sort_values("n_degraded")
        ax[0].plot(g["n_degraded"], g["rms_J"], "o-", ms=3, label=f"{v:g} km/h")
        ax[1].plot(g["n_degraded"], g["mdd_J"], "o-", ms=3, label=f"{v:g} km/h")
    ax[0].set(title="(a) RMS", xlabel="adjacent degraded supports", ylabel="[J]")
    ax[1].set(title="(b) MDD", xlabel="adjacent degraded supports", ylabel="[J]")
    ax[1].legend(fontsize=7)
    counts = sorted(m["n_degraded"].unique())
    for n in counts:
        ax[2].plot(s["speed_kmh"], s[f"mdd_{n}_over_1"], label=f"{n} degraded")
    ax[2].set(title="(c) MDD(n) / MDD(1) over speed", xlabel="speed [km/h]", ylabel="[-]")
    ax[2].legend(fontsize=7)
    if 3 in counts:
        for n in counts:
            if n > 3:
                ax[3].plot(s["speed_kmh"], s[f"mdd_{n}_over_1"] / s["mdd_3_over_1"], label=f"{n} degraded")
        ax[3].axhspan(1 - CLAIM_TOLERANCE, 1 + CLAIM_TOLERANCE, color="grey", alpha=0.2,
                      label=f"+/-{CLAIM_TOLERANCE:.0%} of MDD(3)")
        ax[3].set(title="(d) MDD(n) / MDD(3): the paper's saturation claim", xlabel="speed [km/h]", ylabel="[-]")
        ax[3].legend(fontsize=7)
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle("Fig. 6: number of adjacent degraded supports, r = 0.25")
    return [_save(fig, folder, "degraded_count")]


def _plot_subgrade(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    m, d = t["measures"], t["damping_ratio"]
    ratios = sorted(m["r"].unique())
    fig, ax = plt.subplots(2, len(ratios) + 1, figsize=(4 * (len(ratios) + 1), 7), constrained_layout=True)
    ymax = {"rms_J": m["rms_J"].max() * 1.05, "mdd_J": m["mdd_J"].max() * 1.05}
    for j, ratio in enumerate(ratios):
        for i, col in enumerate(("rms_J", "mdd_J")):
            a = ax[i, j]
            for kb, g in m[m["r"] == ratio].groupby("kb_MN"):
                a.plot(g["speed_kmh"], g[col], label=f"k_b = {kb:g}")
            a.set(title=f"{'RMS' if i == 0 else 'MDD'}, r = {ratio:g}", xlabel="speed [km/h]", ylabel="[J]",
                  ylim=(0, ymax[col]))
            a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=7, title="MN/m", title_fontsize=7)
    for i, col in enumerate(("rms_J", "mdd_J")):
        a = ax[i, -1]
        for f, g in d.groupby("factor"):
            a.plot(g["speed_kmh"], g[col], label=f"c_b/k_b x{f:g}")
        a.set(title=f"(d) damping ratio, {'RMS' if i == 0 else 'MDD'}, r = 0.25", xlabel="speed [km/h]")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.suptitle("Fig. 7: ballast/subgrade stiffness (constant damping ratio)")
    return [_save(fig, folder, "subgrade")]


def _plot_parameters(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    m = t["measures"]
    fig, ax = plt.subplots(2, len(PARAMETERS), figsize=(3.2 * len(PARAMETERS), 6.5), constrained_layout=True)
    styles = {"lower": ":", "nominal": "-", "upper": "--"}
    for j, name in enumerate(PARAMETERS):
        g = m[m["parameter"] == name]
        for i, col in enumerate(("rms_J", "mdd_J")):
            a = ax[i, j]
            for (lv, val), gg in g.groupby(["level", "value"], sort=False):
                a.plot(gg["speed_kmh"], gg[col], styles[lv], label=f"{lv} {_fmt_value(name, val)}")
            a.set(title=f"{name.replace('_', ' ')}: {'RMS' if i == 0 else 'MDD'}", xlabel="speed [km/h]")
            a.grid(alpha=0.3)
            if i == 0:
                a.legend(fontsize=7)
    ax[0, 0].set_ylabel("[J]")
    ax[1, 0].set_ylabel("[J]")
    fig.suptitle("Fig. 8: Table 1 parameters at lower / nominal / upper value, r = 0.25")
    return [_save(fig, folder, "parameters")]


def _fmt_value(name: str, value: str) -> str:
    if name == "rail_profile":  # "54E1" would parse as the float 540
        return str(value)
    try:
        x = float(value)
    except ValueError:
        return value
    if name in ("pad_stiffness",):
        return f"{x / MEGA:g} MN/m"
    if name == "pad_damping":
        return f"{x / 1e3:g} kNs/m"
    if name == "sleeper_spacing":
        return f"{x:g} m"
    return f"{x:g} kg"


def _plot_design(t: Tables, folder: Path) -> list[Path]:
    plt = _pyplot()
    grid, opt = t["grid"], t["optimum"]
    speeds = sorted(grid["speed_kmh"].unique())
    ratios = sorted(grid["r"].unique())
    paths = []
    # Fig. 9: MDD surfaces, one panel per speed, one surface per r.
    fig = plt.figure(figsize=(14, 4.5), constrained_layout=True)
    for j, v in enumerate(speeds):
        a = fig.add_subplot(1, len(speeds), j + 1, projection="3d")
        for ratio in ratios:
            g = grid[np.isclose(grid["speed_kmh"], v) & np.isclose(grid["r"], ratio)]
            p = g.pivot_table(index="kp_MN", columns="kb_MN", values="mdd_J")
            X, Y = np.meshgrid(p.columns.to_numpy(), np.log10(p.index.to_numpy()))
            a.plot_surface(X, Y, p.to_numpy(), alpha=0.6, linewidth=0)
        a.set(title=f"MDD, {v:g} km/h, r = {', '.join(f'{x:g}' for x in ratios)}", xlabel="k_b [MN/m]",
              ylabel="log10 k_p [MN/m]", zlabel="MDD [J]")
    paths.append(_save(fig, folder, "design_surfaces", dpi=60))
    # Fig. 10: contours of MDD and RMS at the largest r, optimum per k_b marked.
    rmax = ratios[-1]
    fig, ax = plt.subplots(2, len(speeds), figsize=(4.6 * len(speeds), 7.5), constrained_layout=True)
    for j, v in enumerate(speeds):
        g = grid[np.isclose(grid["speed_kmh"], v) & np.isclose(grid["r"], rmax)]
        o = opt[np.isclose(opt["speed_kmh"], v) & np.isclose(opt["r"], rmax)].sort_values("kb_MN")
        for i, (col, ocol) in enumerate((("mdd_J", "kp_opt_mdd_MN"), ("rms_J", "kp_opt_rms_MN"))):
            a = ax[i, j]
            p = g.pivot_table(index="kp_MN", columns="kb_MN", values=col)
            cs = a.contourf(p.columns, p.index, p.to_numpy(), levels=14, cmap="viridis")
            a.contour(p.columns, p.index, p.to_numpy(), levels=14, colors="k", linewidths=0.3)
            fig.colorbar(cs, ax=a, label=f"{col[:-2].upper()} [J]")
            a.plot(o["kb_MN"], o[ocol], "r*-", ms=8, label="optimum k_p")
            a.set(yscale="log", xlabel="k_b [MN/m]", ylabel="k_p [MN/m]",
                  title=f"{col[:-2].upper()}, {v:g} km/h, r = {rmax:g}")
            a.legend(fontsize=7)
    paths.append(_save(fig, folder, "design_contours", dpi=60))
    return paths


# --------------------------------------------------------------------------------------
# Registry and writer
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Study:
    """One study: its compute function, key numbers, plot and a one-line title."""

    title: str
    compute: Callable[..., Tables]
    key_numbers: Callable[[Tables], dict[str, Any]]
    plot: Callable[[Tables, Path], list[Path]]


STUDIES: dict[str, Study] = {
    "convergence": Study("Fig. 3: model convergence (N1/N3, harmonics)", convergence, _key_convergence,
                         _plot_convergence),
    "damping-benchmark": Study("Fig. 4: benchmark with constant ballast damping", damping_benchmark, _key_damping,
                               _plot_damping),
    "stiffness-ratio": Study("Fig. 5: stiffness ratio r = 0.25 / 0.5 / 0.75", stiffness_ratio, _key_ratio,
                             _plot_ratio),
    "degraded-count": Study("Fig. 6: number of adjacent degraded supports", degraded_count, _key_count,
                            _plot_count),
    "subgrade": Study("Fig. 7: ballast/subgrade stiffness x stiffness ratio", subgrade, _key_subgrade,
                      _plot_subgrade),
    "parameters": Study("Fig. 8: all parameters of Table 1", parameters, _key_parameters, _plot_parameters),
    "design-chart": Study("Figs. 9-10: design chart (ballast x pad stiffness)", design_chart, _key_design,
                          _plot_design),
}


def study(name: str) -> Study:
    """The :class:`Study` named ``name``."""
    try:
        return STUDIES[name]
    except KeyError:
        raise ParameterError("study", f"unknown study {name!r}; valid: {', '.join(STUDY_NAMES)}, all") from None


def key_numbers(name: str, tables: Tables) -> dict[str, Any]:
    """The key numbers of study ``name`` from its tables (JSON-serialisable)."""
    return _jsonable(study(name).key_numbers(tables))


def plot(name: str, tables: Tables, folder: Path) -> list[Path]:
    """Draw study ``name``'s figures into ``folder``; the PNG paths."""
    folder.mkdir(parents=True, exist_ok=True)
    return study(name).plot(tables, folder)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _md_lines(d: Any, indent: int = 0) -> list[str]:
    pad = "  " * indent
    lines = []
    if isinstance(d, dict):
        for k, v in d.items():
            if isinstance(v, dict | list) and v and not all(isinstance(x, int | float | str | None) for x in
                                                            (v.values() if isinstance(v, dict) else v)):
                lines.append(f"{pad}- **{k}**:")
                lines.extend(_md_lines(v, indent + 1))
            else:
                lines.append(f"{pad}- **{k}**: {_fmt(v)}")
    elif isinstance(d, list):
        for v in d:
            lines.extend(_md_lines(v, indent) if isinstance(v, dict) else [f"{pad}- {_fmt(v)}"])
    return lines


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def write_study(
    name: str, tables: Tables, out: Path, *, resolution_name: str, elapsed_s: float, jobs: int
) -> Path:
    """Write ``out/name/``: one CSV per table, the PNG figures, ``key_numbers.json`` and
    ``summary.md``. Returns the folder."""
    s = study(name)
    folder = Path(out) / name
    folder.mkdir(parents=True, exist_ok=True)
    csvs = []
    for tname, df in tables.items():
        path = folder / f"{tname}.csv"
        df.to_csv(path, index=False)
        csvs.append(path.name)
    pngs = [p.name for p in s.plot(tables, folder)]
    keys = key_numbers(name, tables)
    (folder / "key_numbers.json").write_text(json.dumps(keys, indent=2) + "\n")
    n_solves = sum(len(df) for t, df in tables.items() if "end_deviation" in df.columns and t != "energy")
    lines = [
        f"# {name}: {s.title}",
        "",
        f"Resolution `{resolution_name}`, {n_solves} solves in {elapsed_s:.0f} s with {jobs} job(s). "
        f"Settings: nh = {HARMONICS}, N1 = {N1}, N3 = {N3} (N_e = {N1 + 1 + N3} supports; N3 lengthened where "
        f"the §3.2 end criterion fails: `end_deviation`, `n3_period`), constant damping ratio unless stated.",
        "",
        "## Key numbers",
        "",
        *_md_lines(keys),
        "",
        "## Files",
        "",
        *[f"- `{f}`" for f in pngs + csvs + ["key_numbers.json"]],
        "",
        *[f"![{p}]({p})" for p in pngs],
        "",
    ]
    (folder / "summary.md").write_text("\n".join(lines))
    return folder


def run_study(
    name: str, out: Path, *, res: str = "full", jobs: int = 1, show_progress: bool = True
) -> tuple[Path, Tables]:
    """Compute study ``name`` at resolution ``res`` and write it into ``out/name/``."""
    s = study(name)
    t0 = time.perf_counter()
    tables = s.compute(res, jobs=jobs, show_progress=show_progress)
    elapsed = time.perf_counter() - t0
    folder = write_study(name, tables, Path(out), resolution_name=resolution(res).name, elapsed_s=elapsed, jobs=jobs)
    return folder, tables
