"""The three parts of a solve's error, and the message that states them.

Every :class:`~trackdeg.core.solution.Result` carries ``error_estimate`` = quadrature +
harmonic truncation + period length, and is ``converged`` exactly when that sum is within the
tolerance (and the quadrature rules met theirs, and the track dissipates through damping).
This module holds the period check of every kind of period (:func:`period_check`; the §3.2
end criterion, its ring form for N1 = 0 or N3 = 0, the seam form for measured periods) and the
one text that warnings, ``trackdeg solve`` and the pipeline show (:func:`describe`), built
from the same numbers the result carries, so that it cannot contradict them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trackdeg.core.indicators import end_deviation, ring_deviation, seam_deviation
from trackdeg.core.params import Track

__all__ = ["ErrorParts", "PeriodCheck", "describe", "pct", "period_check"]


def pct(x: float) -> str:
    """A relative error as a percentage with three significant digits: '0.501 %'."""
    return f"{100.0 * x:.3g} %"


@dataclass(frozen=True)
class PeriodCheck:
    """The period check of a solve.

    Attributes
    ----------
    error : float
        The period part of the error estimate [-] (0 for a uniform track, which any period
        represents exactly).
    kind : {"ends", "ring", "seam", "uniform"}
        ``ends``: §3.2, E at the first and the last support against the uniform track;
        ``ring``: N1 = 0 or N3 = 0, the §3.2 pair looked for between any two neighbouring
        nominal supports (:func:`~trackdeg.core.indicators.ring_deviation`); ``seam``: a
        measured period, its end supports against their own uniform tracks
        (:func:`~trackdeg.core.indicators.seam_deviation`); ``uniform``.
    end_deviation : float or None
        The §3.2 deviation of a hotspot period (``ends`` and ``ring``), else None.
    """

    error: float
    kind: str
    end_deviation: float | None


def period_check(track: Track, energy: np.ndarray, uniform_energy: float,
                 end_uniform_energies: tuple[float, float] | None = None) -> PeriodCheck:
    """The period check of ``energy`` (docs/MODEL.md, "The period check").

    Parameters
    ----------
    track : Track
        The period solved.
    energy : ndarray
        (N,) E_i [J].
    uniform_energy : float
        E_u of the reference support's uniform track at the same harmonics [J].
    end_uniform_energies : tuple of float, optional
        E_u of the uniform tracks of support 0 and support N - 1 [J]; needed for a measured
        period (neither end, nor two neighbours, nominal).

    Returns
    -------
    PeriodCheck
        The deviation and its kind.
    """
    if track.is_uniform:
        return PeriodCheck(0.0, "uniform", None)
    ref = np.array([s == track.reference for s in track.supports])
    if ref[0] and ref[-1]:
        d = end_deviation(energy, uniform_energy)
        return PeriodCheck(d, "ends", d)
    if (ref & np.roll(ref, -1)).any() and ref.size >= 2:
        d = ring_deviation(energy, uniform_energy, ref)
        return PeriodCheck(d, "ring", d)
    if end_uniform_energies is None:  # pragma: no cover - the solver always passes them here
        raise ValueError("a measured period's check needs the end supports' uniform energies")
    return PeriodCheck(seam_deviation(energy, end_uniform_energies), "seam", None)


@dataclass(frozen=True)
class ErrorParts:
    """The parts of a result's error estimate and what the message says about them.

    Attributes
    ----------
    quadrature, truncation, period : float
        The three parts [-]; ``total`` is their sum.
    tolerance : float
        The target [-].
    nh : int
        The sleeper harmonics of the result [-].
    truncation_check : str
        How the truncation was estimated: ``pair`` (against nh + 1, and the uniform proxy),
        ``uniform-series`` (a uniform track against its own converged series), ``supplied``.
    truncation_pair, truncation_proxy : float or None
        The two truncation estimates whose larger is ``truncation`` [-].
    period_kind : str
        :attr:`PeriodCheck.kind`.
    quadrature_converged : bool
        Whether the frequency rules met their tolerance.
    capped : str or None
        Why nh could not be raised further (automatic harmonics), e.g. "max_harmonics = 6".
    undamped : bool
        No support has any damping: the frequency integrals do not exist.
    """

    quadrature: float
    truncation: float
    period: float
    tolerance: float
    nh: int
    truncation_check: str
    truncation_pair: float | None
    truncation_proxy: float | None
    period_kind: str
    quadrature_converged: bool = True
    capped: str | None = None
    undamped: bool = False

    @property
    def total(self) -> float:
        """quadrature + truncation + period [-]."""
        return self.quadrature + self.truncation + self.period

    @property
    def converged(self) -> bool:
        """The sum within the tolerance, the quadrature converged, the track damped."""
        return self.total <= self.tolerance and self.quadrature_converged and not self.undamped

    def failing(self) -> list[str]:
        """The parts that make the result unconverged, largest first: each named with its size
        and what to change."""
        out: list[tuple[float, str]] = []
        if self.undamped:
            out.append((np.inf, "no support has any damping: the track's resonances are undamped and the "
                                "frequency integrals do not exist (E_i = 0 only because c_b = 0)"))
        if not self.quadrature_converged:
            out.append((np.inf, f"the frequency quadrature did not meet its tolerance within its node budget "
                                f"(estimate {self.quadrature:.2g})"))
        if self.total > self.tolerance:
            small = 0.25 * self.total
            if self.quadrature > small:
                out.append((self.quadrature, f"quadrature {pct(self.quadrature)}: lower the quadrature tolerance"))
            if self.period > small:
                where = {"ends": "the end supports are", "ring": "no two neighbouring nominal supports are",
                         "seam": "the measured period's end supports are"}.get(self.period_kind, "the period is")
                fix = ("lengthen N1/N3 (§3.2)" if self.period_kind in ("ends", "ring")
                       else "measure a longer stretch that ends on uniform track")
                out.append((self.period, f"period {pct(self.period)}: {where} {pct(self.period)} off their uniform "
                                         f"track; {fix}"))
            if self.truncation > small:
                how = {"pair": f"nh = {self.nh} against nh = {self.nh + 1} and the uniform-track proxy",
                       "uniform-series": f"nh = {self.nh} against the converged uniform track",
                       "supplied": "the estimate supplied by the caller"}.get(self.truncation_check, "")
                fix = (f"harmonics capped at nh = {self.nh} by {self.capped}" if self.capped
                       else "more harmonics cannot help: period + quadrature already take the whole tolerance"
                       if self.period + self.quadrature > self.tolerance else "raise the harmonics")
                out.append((self.truncation, f"truncation {pct(self.truncation)} ({how}); {fix}"))
        return [text for _, text in sorted(out, key=lambda x: -x[0])]

    def summary(self) -> str:
        """'error estimate X % (tolerance T %): quadrature ..., truncation ..., period ...'."""
        return (f"error estimate {pct(self.total)} (tolerance {pct(self.tolerance)}): truncation "
                f"{pct(self.truncation)}, period {pct(self.period)}, quadrature {self.quadrature:.1e}")


def describe(parts: ErrorParts) -> str:
    """The one text of a result's convergence: 'converged: <summary>' or 'NOT CONVERGED:
    <summary>; <each failing part>'."""
    if parts.converged:
        return f"converged: {parts.summary()}"
    return f"NOT CONVERGED: {parts.summary()}; " + "; ".join(parts.failing())
