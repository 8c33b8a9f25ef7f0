"""Steps 1-3 of :mod:`trackdeg.network.sections`: the local baseline of a measured support
stiffness, the ratios r_i = k_i / baseline_i and the hotspots (runs of r below a threshold).

Per run of consecutively numbered sleepers (the caller splits a track at numbering gaps):

1. **Baseline**: a rolling median of the support stiffness over ``±W`` sleepers
   (:data:`DEFAULT_HALF_WINDOW` W = 25, i.e. a 51-sleeper, ~30 m window), truncated at the
   ends of a run. The median ignores up to W degraded supports in the window, so a hotspot does
   not pull its own baseline down, and it follows a step in the subgrade without smearing it.
2. **Ratio** ``r_i = k_i / baseline_i`` [-] (the paper's k_b,degraded / k_b,nominal, §3 in [1]).
3. **Hotspots**: sleepers with ``r_i < threshold`` (:data:`DEFAULT_THRESHOLD` 0.75) are
   degraded; consecutive degraded sleepers form one hotspot, and two hotspots separated by at
   most ``merge_gap`` (:data:`DEFAULT_MERGE_GAP` 3) non-degraded sleepers merge into one.

numpy, scipy (lazily) and the standard library only.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import bisect
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from trackdeg.errors import SectionError

#: Half window W of the rolling-median baseline [sleepers].
DEFAULT_HALF_WINDOW = 25
#: r below which a support is degraded [-].
DEFAULT_THRESHOLD = 0.75
#: Hotspots separated by at most this many non-degraded sleepers merge [sleepers].
DEFAULT_MERGE_GAP = 3

#: Windows handed to one ``nanmedian`` call where the stiffness has non-finite values (memory).
NAN_WINDOWS_PER_BLOCK = 65536


def _growing_medians(values: npt.NDArray[np.float64], lengths: Sequence[int]) -> list[float]:
    """The medians of ``values[:m]`` for each ``m`` of the non-decreasing ``lengths``
    (insertion into a sorted list; the mean of the two middle values for an even ``m``)."""
    ordered: list[float] = []
    filled = 0
    out: list[float] = []
    for m in lengths:
        while filled < m:
            bisect.insort(ordered, float(values[filled]))
            filled += 1
        h = m // 2
        out.append(ordered[h] if m % 2 else (ordered[h - 1] + ordered[h]) / 2)
    return out


def _nan_rolling_median(stiffness: npt.NDArray[np.float64], half_window: int) -> npt.NDArray[np.float64]:
    """:func:`rolling_median_baseline` of values with NaNs: each window's median of its finite
    values (NaN where it has none)."""
    n = stiffness.size
    pad = np.full(half_window, np.nan)
    windows = sliding_window_view(np.concatenate([pad, stiffness, pad]), 2 * half_window + 1)
    out = np.empty(n)
    block = NAN_WINDOWS_PER_BLOCK
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN window gives NaN
        for a in range(0, n, block):
            out[a:a + block] = np.nanmedian(windows[a:a + block], axis=1)
    return out


def rolling_median_baseline(stiffness: npt.ArrayLike,
                            half_window: int = DEFAULT_HALF_WINDOW) -> npt.NDArray[np.float64]:
    """Centred rolling median of ``stiffness`` over ``±half_window`` samples, truncated at the
    ends (the first value is the median of the first ``half_window + 1``).

    Parameters
    ----------
    stiffness : array
        Support stiffness of consecutive sleepers [any unit, e.g. N/m]. Non-finite values are
        left out of their windows (a window without a finite value gives NaN).
    half_window : int
        W [sleepers], >= 1.

    Returns
    -------
    ndarray
        The baseline, same unit and length as ``stiffness``.
    """
    if half_window < 1:
        raise SectionError(f"half_window must be >= 1 sleeper, got {half_window}")
    k = np.asarray(stiffness, dtype=float)
    if not np.isfinite(k).all():
        return _nan_rolling_median(np.where(np.isfinite(k), k, np.nan), half_window)
    from scipy.ndimage import median_filter  # lazily: ~0.1 s of import for the sections alone

    n, width = k.size, 2 * half_window + 1
    # full windows: an odd count, the median is one of the values (exact)
    out = median_filter(k, size=width, mode="nearest") if n >= width else np.empty(n)
    # truncated windows at the ends: growing prefixes at the start, suffixes at the end
    head = min(half_window, n)
    tail = max(n - half_window, head)
    out[:head] = _growing_medians(k, [min(n, i + half_window + 1) for i in range(head)])
    suffixes = [n - max(0, i - half_window) for i in range(n - 1, tail - 1, -1)]
    out[tail:] = _growing_medians(k[::-1], suffixes)[::-1]
    return np.asarray(out, dtype=float)


def stiffness_ratios(stiffness: npt.ArrayLike, baseline: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """r_i = k_i / baseline_i [-] (the stiffness and its baseline in the same unit)."""
    ratios: npt.NDArray[np.float64] = np.asarray(stiffness, dtype=float) / np.asarray(baseline, dtype=float)
    return ratios


def detect_hotspots(ratios: npt.ArrayLike, threshold: float = DEFAULT_THRESHOLD,
                    merge_gap: int = DEFAULT_MERGE_GAP) -> list[tuple[int, int]]:
    """Index ranges ``(start, stop)`` (stop exclusive) of the hotspots of one run of
    consecutive sleepers: runs of ``r < threshold``, merged across at most ``merge_gap``
    non-degraded sleepers.

    Parameters
    ----------
    ratios : array
        r_i [-] of consecutive sleepers.
    threshold : float
        Degraded below this r [-] (0 < threshold <= 1).
    merge_gap : int
        Largest number of non-degraded sleepers between two merged hotspots [sleepers], >= 0.
    """
    if not 0.0 < threshold <= 1.0:
        raise SectionError(f"threshold must be in (0, 1], got {threshold}")
    if merge_gap < 0:
        raise SectionError(f"merge_gap must be >= 0 sleepers, got {merge_gap}")
    low = np.asarray(ratios, dtype=float) < threshold
    if not low.any():
        return []
    padded = np.concatenate([[False], low, [False]]).astype(np.int8)
    d = np.diff(padded)
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    out: list[tuple[int, int]] = []
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        if out and a - out[-1][1] <= merge_gap:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


#: How a hotspot's model section takes its supports (:mod:`trackdeg.network.sections`):
#: ``idealised`` (the paper's N1/N2/N3 at the local baseline) or ``measured``.
MAPPING_MODES: tuple[str, ...] = ("idealised", "measured")


@dataclass(frozen=True)
class DetectionSettings:
    """The one set of detection settings of a run (``trackdeg sections``, ``trackdeg run``, the
    ``rank-network`` flow and its deployment all take these, and the store keeps them with
    the run).

    Attributes
    ----------
    threshold : float
        A support is degraded where r = k / baseline < threshold [-], 0 < threshold <= 1.
    half_window : int
        W of the rolling-median baseline [sleepers], >= 1.
    merge_gap : int
        Hotspots at most this many non-degraded sleepers apart merge [sleepers], >= 0.
    mode : {"idealised", "measured"}
        How the model sections take their supports (:data:`MAPPING_MODES`).
    """

    threshold: float = DEFAULT_THRESHOLD
    half_window: int = DEFAULT_HALF_WINDOW
    merge_gap: int = DEFAULT_MERGE_GAP
    mode: str = "idealised"

    def __post_init__(self) -> None:
        if not (isinstance(self.threshold, int | float) and 0.0 < float(self.threshold) <= 1.0):
            raise SectionError(f"threshold must be in (0, 1], got {self.threshold!r}")
        if isinstance(self.half_window, bool) or not isinstance(self.half_window, int) or self.half_window < 1:
            raise SectionError(f"half_window must be an integer >= 1 sleeper, got {self.half_window!r}")
        if isinstance(self.merge_gap, bool) or not isinstance(self.merge_gap, int) or self.merge_gap < 0:
            raise SectionError(f"merge_gap must be an integer >= 0 sleepers, got {self.merge_gap!r}")
        if self.mode not in MAPPING_MODES:
            raise SectionError(f"unknown mode {self.mode!r}; valid: {', '.join(MAPPING_MODES)}")
        object.__setattr__(self, "threshold", float(self.threshold))

    def as_mapping(self) -> dict[str, Any]:
        """``{"threshold", "half_window", "merge_gap", "mode"}``: the keyword arguments of
        :func:`trackdeg.pipeline.steps.load_and_map` and the run's stored ``detection``."""
        return {"threshold": self.threshold, "half_window": self.half_window, "merge_gap": self.merge_gap,
                "mode": self.mode}
