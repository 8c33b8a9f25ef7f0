"""The degradation indicators of §3.3 in [1], computed from the per-support energies E_i.

This module holds the one definition of the differential dissipation DD_i (Eq. (45) in [1]) that
every part of trackdeg uses, the indicators built on it (MDD, Eq. (44); RMS, Eq. (43); RMS(DD),
Eq. (46)) and the §3.2 end criterion of a period (:func:`end_deviation`).

Conventions: E_i [J] is the energy dissipated in the ballast damper of support i = 0 .. N-1 of
one period per wheel passage; the wheel runs towards increasing i. DD_i = E_{i+1} - E_i for
i = 0 .. N-2 (no wrap-around from the last support to the first: the N - 1 differences inside the
period). RMS is taken over all N supports (N_e = N; the paper leaves N_e undefined).

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import numpy as np

__all__ = ["degradation_differences", "end_deviation", "indicators"]


def degradation_differences(energy: np.ndarray) -> np.ndarray:
    """Differential dissipation DD_i = E_{i+1} - E_i for i = 0 .. N-2 (Eq. (45) in [1]).

    Parameters
    ----------
    energy : ndarray
        (N,) E_i, energy dissipated in the ballast damper of support i per passage [J].

    Returns
    -------
    ndarray
        (N-1,) DD_i [J]; positive where the next support (in the direction of travel)
        dissipates more. Empty for N <= 1.
    """
    return np.diff(np.asarray(energy, dtype=float))


def indicators(energy: np.ndarray) -> tuple[np.ndarray, float, int, float, float]:
    """The indicators of §3.3 in [1] of the per-support energies ``energy`` [J].

    Parameters
    ----------
    energy : ndarray
        (N,) E_i [J].

    Returns
    -------
    dd : ndarray
        (N-1,) DD_i = E_{i+1} - E_i [J] (Eq. (45), :func:`degradation_differences`).
    mdd : float
        MDD = max_i |DD_i| [J] (Eq. (44)); 0 for N <= 1.
    mdd_index : int
        The 0-based i of the largest |DD_i| (the first on ties): the hotspot lies between
        supports i and i+1 [-]; 0 for N <= 1.
    rms : float
        RMS of E_i over all N supports [J] (Eq. (43) with N_e = N).
    rms_dd : float
        RMS of the N-1 differences DD_i [J] (Eq. (46)); 0 for N <= 1.
    """
    energy = np.asarray(energy, dtype=float)
    dd = degradation_differences(energy)
    if dd.size:
        idx = int(np.argmax(np.abs(dd)))
        mdd = float(abs(dd[idx]))
        rms_dd = float(np.sqrt(np.mean(dd**2)))
    else:
        idx, mdd, rms_dd = 0, 0.0, 0.0
    rms = float(np.sqrt(np.mean(energy**2)))
    return dd, mdd, idx, rms, rms_dd


def end_deviation(energy: np.ndarray, uniform_energy: float) -> float:
    """The §3.2 end criterion of a period: max(|E_0/E_u - 1|, |E_{N-1}/E_u - 1|) [-].

    The influence of a local non-uniformity must have vanished at both extremities of the
    period (§3.2 in [1]): E at the first and the last support back at the uniform-track value.

    Parameters
    ----------
    energy : ndarray
        (N,) E_i [J], N >= 1.
    uniform_energy : float
        E_u, energy per support of the uniform track of the nominal support [J], > 0.

    Returns
    -------
    float
        The larger relative deviation of the two end supports from E_u [-].
    """
    e = np.asarray(energy, dtype=float)
    return float(max(abs(e[0] / uniform_energy - 1.0), abs(e[-1] / uniform_energy - 1.0)))
