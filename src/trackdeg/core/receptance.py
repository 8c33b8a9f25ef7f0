"""The stationary point receptance of the rail on a periodic track, uniform or not.

A stationary harmonic point force on the l*-periodic track is written as a Bloch-wave integral
over the wavenumber kappa in [-pi/l*, pi/l*] of the coupling matrix CO of Eq. (26) in [1] with
omega/v replaced by kappa (solved by :class:`~trackdeg.core.structured_kernel.StructuredKernel`).
The receptance's peaks are the track resonances (full-track, rail-on-pad, pinned-pinned) the
paper discusses in §3.4.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackdeg.core import quadrature as quad
from trackdeg.core.budget import MAX_PASS_WORK, WORK_RATE
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import Track
from trackdeg.core.structured_kernel import StructuredKernel
from trackdeg.errors import ParameterError

__all__ = ["RECEPTANCE_SAFETY", "RECEPTANCE_TOLERANCE", "Receptance", "receptance"]

#: Default target of the automatic harmonic choice: the estimated truncation error of alpha at
#: every requested frequency, relative to |alpha| there [-].
RECEPTANCE_TOLERANCE = 0.01
#: Safety factor on the 1/Nt extrapolation of the change from nh/2 to nh (measured on the
#: uniform Table 1 track at 5-2500 Hz against nh = 256: docs/MODEL.md, "Receptance") [-].
RECEPTANCE_SAFETY = 1.5
#: Largest nh of the automatic choice [-].
RECEPTANCE_MAX_HARMONICS = 256


@dataclass(frozen=True)
class Receptance:
    """Stationary point receptance of the rail, alpha = w / F [m/N] (complex), of a periodic
    track, uniform or not.

    Attributes
    ----------
    frequency : ndarray
        f [Hz].
    receptance : ndarray
        alpha(f) [m/N], displacement (downward) per unit downward harmonic force at x0.
    position : float
        x0 [m] within the period (support i at i l_s).
    peaks_Hz : ndarray
        Frequencies of the local maxima of |alpha| [Hz], ascending.
    sleeper_harmonics : int
        nh of the rail expansion used [-].
    error_estimate : float
        Estimated harmonic truncation error, max over the frequencies of |d alpha| / |alpha| [-]
        (the 1/Nt extrapolation of the change from nh/2 to nh, :data:`RECEPTANCE_SAFETY` times);
        NaN where nh was pinned below 2 and no comparison exists.
    tolerance : float
        The target of the automatic choice [-] (NaN where nh was pinned).
    converged : bool
        ``error_estimate`` within ``tolerance`` (pinned nh: within :data:`RECEPTANCE_TOLERANCE`).
    """

    frequency: np.ndarray
    receptance: np.ndarray
    position: float
    peaks_Hz: np.ndarray
    sleeper_harmonics: int = 0
    error_estimate: float = float("nan")
    tolerance: float = float("nan")
    converged: bool = True


def _alpha(track: Track, freqs: np.ndarray, x0: float, nh: int, rtol: float) -> np.ndarray:
    """alpha(f) [m/N] at ``nh`` sleeper harmonics (the Bloch-wave integral of :func:`receptance`)."""
    lstar = track.period_length
    nt = harmonic_count(track.n_supports, nh)
    kern = StructuredKernel(track, nt, None)
    n = kern.lay.n
    p = np.exp(-2j * np.pi * n * x0 / lstar) / lstar
    half = np.pi / lstar
    fmap = quad.FrequencyMap(2.0 * half)
    panels = np.stack([np.linspace(0, 1, 9)[:-1], np.linspace(0, 1, 9)[1:]], axis=1)
    out = np.empty(freqs.size, dtype=complex)
    for j, f in enumerate(freqs):
        w = 2.0 * np.pi * f

        def integrand(x: np.ndarray, w: float = w) -> np.ndarray:
            kappa = x - half
            u = kern.apply(kern.prepare(np.full(x.size, w), kappa), p)
            val = (u * np.conj(p)[None, :]).sum(axis=1) * lstar
            return np.stack([val.real, val.imag], axis=1)

        val, _, _ = quad.adaptive(integrand, panels, fmap, rtol, per_component=False)
        out[j] = (val[0] + 1j * val[1]) * lstar / (2.0 * np.pi)
    return out


def _work(track: Track, n_freqs: int, nh: int) -> float:
    """Estimated work of :func:`_alpha` [flop-equivalents]: ~240 wavenumber nodes per frequency."""
    M = 2 * harmonic_count(track.n_supports, nh) + 1
    r = sum(1 for s in track.supports if s != track.reference)
    return float(n_freqs) * 240.0 * (250.0 * M + 8.0 * M * max(r, 1) + 12.0 * min(r, track.n_supports) ** 3)


def _change(fine: np.ndarray, coarse: np.ndarray) -> float:
    """max_f |fine - coarse| / |fine| (|fine| floored at 1e-6 of its largest value) [-]."""
    mag = np.abs(fine)
    scale = np.maximum(mag, 1e-6 * float(np.max(mag)))
    return float(np.max(np.abs(fine - coarse) / scale))


def receptance(
    track: Track,
    frequencies: np.ndarray,
    *,
    support: int | None = None,
    midspan: bool = False,
    sleeper_harmonics: int | None = None,
    rtol: float = 1e-4,
    tolerance: float = RECEPTANCE_TOLERANCE,
) -> Receptance:
    """Rail receptance at support ``support`` (default: the first degraded one, else 0), or
    halfway between it and the next with ``midspan``, to a stated accuracy.

    A stationary harmonic point force F exp(j w t) at x0 on the l*-periodic track is written
    as a Bloch-wave integral over kappa in [-pi/l*, pi/l*]: for each kappa the rail solves
    CO(w, kappa) W = P (the matrix of Eq. 26 with omega/v replaced by kappa) with
    P_n = exp(-j 2 pi n x0 / l*) / l*, and alpha = (l*/2pi) int sum_n W_n exp(j 2 pi n x0/l*)
    d kappa. The harmonic truncation error falls like 1/Nt and grows with frequency: on the
    Table 1 track at nh = 8 it is ~0.3 % below 300 Hz but 1.8 % at 800 Hz, ~8 % at the
    pinned-pinned peak (~945 Hz at mid-span) and 4 % at 2 kHz, halving per doubling of nh.
    So by default nh is chosen: nh = 2, 4, 8, ... until the estimated error (the 1/Nt
    extrapolation of the change from nh/2 to nh, :data:`RECEPTANCE_SAFETY` times) is within
    ``tolerance`` of |alpha| at every requested frequency, or the work budget
    (:data:`~trackdeg.core.budget.MAX_PASS_WORK`) or nh = 256 stops it (``converged`` False).

    Parameters
    ----------
    track : Track
        One period of the track.
    frequencies : ndarray
        f > 0 [Hz].
    support : int, optional
        The support the force acts on (default: the first degraded one, else 0) [-].
    midspan : bool
        Put the force halfway between ``support`` and the next support.
    sleeper_harmonics : int, optional
        nh of the rail expansion (Nt = nh N + (N - 1) // 2) [-]; None (default) chooses it.
        A pinned nh >= 2 is still compared with nh // 2 for its estimate.
    rtol : float
        Relative tolerance of the wavenumber integral [-].
    tolerance : float
        Target of the automatic choice, relative to |alpha| [-] (default 1 %).

    Returns
    -------
    Receptance
        alpha(f) [m/N], positive (downward) displacement per unit downward force, its peaks,
        the nh used and the achieved error estimate.

    Raises
    ------
    ParameterError
        ``support`` outside 0..N-1, a frequency not finite and > 0, a tolerance outside
        (0, 0.5), nh < 1, or a pinned nh whose work exceeds the budget.
    """
    from scipy.signal import find_peaks

    N = track.n_supports
    if support is None:
        support = min(track.degraded) if track.degraded else 0
    if not 0 <= support < N:
        raise ParameterError("support", f"must be in 0..{N - 1}, got {support}")
    freqs = np.asarray(frequencies, dtype=float)
    if np.any(~np.isfinite(freqs)) or np.any(freqs <= 0):
        raise ParameterError("frequency", "frequencies must be finite and > 0 Hz")
    if not (np.isfinite(tolerance) and 0.0 < tolerance < 0.5):
        raise ParameterError("tolerance", f"must be in (0, 0.5), got {tolerance}")
    if sleeper_harmonics is not None and sleeper_harmonics < 1:
        raise ParameterError("harmonics", f"must be >= 1, got {sleeper_harmonics}")
    x0 = (support + (0.5 if midspan else 0.0)) * track.sleeper_spacing
    if sleeper_harmonics is not None:
        nh = int(sleeper_harmonics)
        work = _work(track, freqs.size, nh) + (_work(track, freqs.size, nh // 2) if nh >= 2 else 0.0)
        if work > MAX_PASS_WORK:
            raise ParameterError("harmonics", f"nh = {nh} at N = {N} supports and {freqs.size} frequencies would "
                                 f"need ~{work / WORK_RATE:.3g} s of work, above the budget of "
                                 f"~{MAX_PASS_WORK / WORK_RATE:.0f} s (trackdeg.core.budget)")
        out = _alpha(track, freqs, x0, nh, rtol)
        err = (RECEPTANCE_SAFETY * _change(out, _alpha(track, freqs, x0, nh // 2, rtol))
               * _ratio(N, nh // 2, nh)) if nh >= 2 else float("nan")
        target = float("nan")
        ok = bool(err <= RECEPTANCE_TOLERANCE)
    else:
        # the search on every 4th frequency and the extremes of |alpha| (where the truncation
        # error is largest), the final nh and its estimate on every frequency
        first = _alpha(track, freqs, x0, 1, rtol)
        mag = np.abs(first)
        probe = np.zeros(freqs.size, dtype=bool)
        probe[::4] = True
        probe[-1] = True
        probe[find_peaks(mag)[0]] = True
        probe[find_peaks(-mag)[0]] = True
        nh, coarse, spent = 2, first[probe], _work(track, freqs.size, 1)
        while True:
            fine = _alpha(track, freqs[probe], x0, nh, rtol)
            spent += _work(track, int(probe.sum()), nh)
            err = RECEPTANCE_SAFETY * _change(fine, coarse) * _ratio(N, nh // 2, nh)
            nxt = _work(track, freqs.size, 2 * nh) * 1.5 + _work(track, int(probe.sum()), 2 * nh)
            if err <= tolerance or 2 * nh > RECEPTANCE_MAX_HARMONICS or spent + nxt > MAX_PASS_WORK:
                break
            coarse, nh = fine, 2 * nh
        while True:
            out = _alpha(track, freqs, x0, nh, rtol)
            half = first if nh == 2 else _alpha(track, freqs, x0, nh // 2, rtol)
            err = RECEPTANCE_SAFETY * _change(out, half) * _ratio(N, nh // 2, nh)
            spent += _work(track, freqs.size, nh) * 1.5
            if (err <= tolerance or 2 * nh > RECEPTANCE_MAX_HARMONICS
                    or spent + 1.5 * _work(track, freqs.size, 2 * nh) > MAX_PASS_WORK):
                break
            nh *= 2  # a feature between the probes needs more
        target, ok = tolerance, bool(err <= tolerance)
    idx, _ = find_peaks(np.abs(out))
    return Receptance(freqs, out, x0, freqs[idx], nh, float(err), target, ok)


def _ratio(N: int, nh_coarse: int, nh: int) -> float:
    """Nt_coarse / (Nt - Nt_coarse): the 1/Nt extrapolation factor of the finer one's error."""
    nt_c, nt = harmonic_count(N, nh_coarse), harmonic_count(N, nh)
    return nt_c / (nt - nt_c)
