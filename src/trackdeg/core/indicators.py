"""The degradation indicators of §3.3 in [1], computed from the per-support energies E_i.

This module holds the one definition of the differential dissipation DD_i (Eq. (45) in [1]) that
every part of trackdeg uses, the indicators built on it (MDD, Eq. (44); RMS, Eq. (43); RMS(DD),
Eq. (46)) and the §3.2 end criterion of a period (:func:`end_deviation`), with its forms for
periods whose ends are not nominal supports (:func:`ring_deviation`, :func:`seam_deviation`;
docs/MODEL.md, "The period check").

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

__all__ = ["degradation_differences", "end_deviation", "indicators", "ring_deviation", "seam_deviation"]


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
        E_u, energy per support of the uniform track of the nominal support [J]; E_u <= 0
        (no ballast damping, nothing dissipated) gives 0.

    Returns
    -------
    float
        The larger relative deviation of the two end supports from E_u [-].
    """
    e = np.asarray(energy, dtype=float)
    return float(np.max(_relative(np.array([e[0], e[-1]]), uniform_energy)))


def _relative(energy: np.ndarray, reference: np.ndarray | float) -> np.ndarray:
    """|E / E_ref - 1| with E_ref <= 0 (no ballast damping: nothing dissipated) counted as 0."""
    e = np.asarray(energy, dtype=float)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), e.shape)
    out = np.zeros(e.shape)
    ok = ref > 0.0
    out[ok] = np.abs(e[ok] / ref[ok] - 1.0)
    return out


def ring_deviation(energy: np.ndarray, uniform_energy: float, reference: np.ndarray) -> float:
    """The §3.2 criterion for a period whose first or last support is not a nominal one
    (N1 = 0 or N3 = 0): the smallest, over every pair of neighbouring nominal supports (a,
    a + 1) around the ring of the periodic track, of max(|E_a/E_u - 1|, |E_{a+1}/E_u - 1|) [-].

    The solution does not depend on where the period is cut: N1 = 0, N3 = L is the same
    infinite track as N1 = a, N3 = L - a. So the §3.2 pair is looked for wherever the cut
    could lie, i.e. between any two neighbouring nominal supports; the period is long enough
    if at some such place the influence of the non-uniformity has vanished. Like the §3.2
    pair itself, two neighbours at a zero crossing of an oscillating wake can pass.

    Parameters
    ----------
    energy : ndarray
        (N,) E_i [J].
    uniform_energy : float
        E_u of the nominal support's uniform track [J].
    reference : ndarray
        (N,) bool, True where support i is the nominal (reference) support.

    Returns
    -------
    float
        The deviation [-]; ``inf`` if no two neighbouring supports are nominal.
    """
    ref = np.asarray(reference, dtype=bool)
    dev = _relative(energy, uniform_energy)
    pair = ref & np.roll(ref, -1)  # a and a + 1 (cyclically) both nominal
    if ref.size < 2 or not pair.any():
        return float("inf")
    return float(np.min(np.maximum(dev, np.roll(dev, -1))[pair]))


def seam_deviation(energy: np.ndarray, end_uniform_energies: tuple[float, float]) -> float:
    """The period check of a measured period (every support its own): at the seam of the
    periodic track, where the last support of one period meets the first of the next, the
    energies must be those of the end supports on a uniform track of their own,
    max(|E_0/E_u(s_0) - 1|, |E_{N-1}/E_u(s_{N-1}) - 1|) [-].

    A measured stretch repeated periodically couples its two ends; where both ends lie in
    locally uniform track at the same level, the coupling is harmless and both end energies
    equal their own uniform values. A step across the seam, or a variation that reaches the
    ends, shows up as a deviation. For a §3.2 hotspot both end supports are the nominal one,
    and this is :func:`end_deviation`.

    Parameters
    ----------
    energy : ndarray
        (N,) E_i [J].
    end_uniform_energies : tuple of float
        E_u of the uniform track of support 0 and of support N - 1 [J].

    Returns
    -------
    float
        The deviation [-].
    """
    e = np.asarray(energy, dtype=float)
    ends = _relative(np.array([e[0], e[-1]]), np.array(end_uniform_energies, dtype=float))
    return float(np.max(ends))
