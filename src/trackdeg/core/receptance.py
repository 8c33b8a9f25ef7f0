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
from trackdeg.core.kernels import harmonic_count
from trackdeg.core.params import Track
from trackdeg.core.structured_kernel import StructuredKernel
from trackdeg.errors import ParameterError

__all__ = ["Receptance", "receptance"]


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
    """

    frequency: np.ndarray
    receptance: np.ndarray
    position: float
    peaks_Hz: np.ndarray


def receptance(
    track: Track,
    frequencies: np.ndarray,
    *,
    support: int | None = None,
    midspan: bool = False,
    sleeper_harmonics: int = 8,
    rtol: float = 1e-4,
) -> Receptance:
    """Rail receptance at support ``support`` (default: the first degraded one, else 0), or
    halfway between it and the next with ``midspan``.

    A stationary harmonic point force F exp(j w t) at x0 on the l*-periodic track is written
    as a Bloch-wave integral over kappa in [-pi/l*, pi/l*]: for each kappa the rail solves
    CO(w, kappa) W = P (the matrix of Eq. 26 with omega/v replaced by kappa) with
    P_n = exp(-j 2 pi n x0 / l*) / l*, and alpha = (l*/2pi) int sum_n W_n exp(j 2 pi n x0/l*)
    d kappa. Harmonic truncation error falls like 1/Nt; nh = 8 keeps it below ~0.3 %.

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
    sleeper_harmonics : int
        nh of the rail expansion (Nt = nh N + (N - 1) // 2) [-].
    rtol : float
        Relative tolerance of the wavenumber integral [-].

    Returns
    -------
    Receptance
        alpha(f) [m/N], positive (downward) displacement per unit downward force, and its peaks.

    Raises
    ------
    ParameterError
        ``support`` outside 0..N-1, or a frequency not finite and > 0.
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
    lstar = track.period_length
    x0 = (support + (0.5 if midspan else 0.0)) * track.sleeper_spacing
    nt = harmonic_count(N, sleeper_harmonics)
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
    mag = np.abs(out)
    idx, _ = find_peaks(mag)
    return Receptance(freqs, out, x0, freqs[idx])
