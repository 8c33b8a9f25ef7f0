"""What the studies read off their curves: the wheel/track resonances, the first peak of a
curve over speed, a value at a speed, and a straight-line fit.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.core.params import NOMINAL_SLEEPER_SPACING, NOMINAL_SUPPORT, Rail, Support, Track, Wheel
from trackdeg.core.receptance import receptance
from trackdeg.errors import StudyDataError
from trackdeg.studies.cases import NOMINAL_RAIL
from trackdeg.units import KMH_PER_M_PER_S

if TYPE_CHECKING:
    import pandas as pd

#: Smallest relative prominence of a resonance peak in the resonance tables [-]: the nominal
#: track's uniform-E peak at 100 km/h stands only 0.5 % above its neighbours.
PEAK_PROMINENCE = 0.002


def wheel_track_resonance(
    support: Support = NOMINAL_SUPPORT,
    *,
    rail: Rail = NOMINAL_RAIL,
    wheel: Wheel | None = None,
    sleeper_spacing: float = NOMINAL_SLEEPER_SPACING,
    frequencies_Hz: np.ndarray | None = None,
) -> dict[str, float]:
    """The first resonances of the uniform track and of the wheel on it, and the speeds at
    which the sleeper-passing frequency v / l_s meets them (conclusion v of [1]).

    The track receptance alpha_t(f) [m/N] is the rail's at a support
    (:func:`trackdeg.core.receptance.receptance`). The wheel/track system's receptance to a relative
    displacement between wheel and rail (a roughness) is alpha_t + 1/k_H - 1/(m_w omega^2)
    (rail, contact spring and wheel mass in series; displacements positive downward); the
    contact force per unit roughness, 1 / |that|, peaks at the system's resonances.

    Parameters
    ----------
    support : Support
        The support of the uniform track (SI units).
    rail : Rail
    wheel : Wheel, optional
        Default: the nominal wheel of Table 1 in [1].
    sleeper_spacing : float
        l_s [m].
    frequencies_Hz : numpy.ndarray, optional
        Frequencies searched [Hz]; default 10-400 Hz in 0.5 Hz steps.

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
    # nh = 2 on a one-support period: the first resonance to < 1 Hz (75 Hz nominal,
    # docs/REPRODUCTION.md, conclusion v).
    rec = receptance(track, f, sleeper_harmonics=2)
    omega = 2.0 * np.pi * f
    system = 1.0 / np.abs(rec.receptance + 1.0 / wheel.contact_stiffness - 1.0 / (wheel.unsprung_mass * omega**2))
    peaks, _ = find_peaks(system)
    f_track = float(rec.peaks_Hz[0]) if rec.peaks_Hz.size else math.nan
    f_system = float(f[peaks[0]]) if peaks.size else math.nan
    return {
        "track_f1_Hz": f_track,
        "system_f1_Hz": f_system,
        "track_v1_kmh": f_track * sleeper_spacing * KMH_PER_M_PER_S,
        "system_v1_kmh": f_system * sleeper_spacing * KMH_PER_M_PER_S,
    }


def first_peak(
    speeds_kmh: Sequence[float], values: Sequence[float], *, min_prominence: float = 0.01
) -> tuple[float, float, float]:
    """The first local maximum of ``values`` over ``speeds_kmh`` whose prominence is at least
    ``min_prominence`` times its height.

    Returns
    -------
    tuple of float
        (speed [km/h], value [its unit], relative prominence [-]); NaNs if there is none. A
        curve that only shows a shoulder, no local maximum, has no peak by this definition.
    """
    from scipy.signal import find_peaks

    v = np.asarray(values, dtype=float)
    s = np.asarray(speeds_kmh, dtype=float)
    idx, props = find_peaks(v, prominence=0.0)
    for i, p in zip(idx, props["prominences"], strict=True):
        if p >= min_prominence * v[i]:
            return float(s[i]), float(v[i]), float(p / v[i])
    return math.nan, math.nan, math.nan


def resonance_row(support: Support, curves: pd.DataFrame, **labels: Any) -> dict[str, Any]:
    """One row of a study's ``resonance`` table: ``labels``, then the resonances of the uniform
    track on ``support`` (:func:`wheel_track_resonance`) and the speed of the first peak
    (:func:`first_peak`, :data:`PEAK_PROMINENCE`) of ``uniform_energy_J``, ``rms_J`` and ``mdd_J``
    over ``speed_kmh`` in ``curves`` (``<column>_peak_kmh`` [km/h], NaN where none)."""
    row: dict[str, Any] = {**labels, **wheel_track_resonance(support)}
    for col in ("uniform_energy_J", "rms_J", "mdd_J"):
        row[f"{col}_peak_kmh"] = first_peak(curves["speed_kmh"], curves[col], min_prominence=PEAK_PROMINENCE)[0]
    return row


def value_at(df: pd.DataFrame, speed: float, column: str, **where: Any) -> float:
    """The value of ``column`` at ``speed`` [km/h] in the first row matching ``where``
    (column = value; floats compared with :func:`numpy.isclose`).

    Raises
    ------
    trackdeg.errors.StudyDataError
        If no row matches.
    """
    sel = np.isclose(df["speed_kmh"], speed)
    for key, val in where.items():
        sel &= np.isclose(df[key], val) if isinstance(val, float) else (df[key] == val)
    vals = df.loc[sel, column]
    if vals.empty:
        raise StudyDataError(column, f"no row at {speed} km/h with {where}")
    return float(vals.iloc[0])


def nearest(speeds: Iterable[float], target: float) -> float:
    """The speed of ``speeds`` nearest to ``target`` [km/h]."""
    arr = np.asarray(list(speeds), dtype=float)
    return float(arr[np.argmin(np.abs(arr - target))])


def linearity(speeds: np.ndarray, values: np.ndarray) -> dict[str, float]:
    """Least-squares straight line ``values = a speeds + b`` over the sweep.

    Returns
    -------
    dict
        ``slope_J_per_kmh`` [J per km/h], ``intercept_J`` [J], ``r2`` (coefficient of
        determination) [-].
    """
    a, b = np.polyfit(speeds, values, 1)
    fit = a * speeds + b
    ss_res = float(np.sum((values - fit) ** 2))
    ss_tot = float(np.sum((values - values.mean()) ** 2))
    return {"slope_J_per_kmh": float(a), "intercept_J": float(b), "r2": 1.0 - ss_res / ss_tot}
