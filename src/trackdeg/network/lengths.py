"""Section lengths N1, N3 for the thousands of hotspots of a network, calibrated once per class.

:func:`trackdeg.core.calibration.calibrate_section_lengths` applies the §3.2 criterion of [1]
to one hotspot (a few solves). A network has thousands of hotspots, most of them alike, so the
network evaluates it once per *quantised* key (:func:`network_lengths_key`: the nominal support
and the speed rounded to the conservative side, the hotspot reduced to its most severe support)
and remembers the result in a :class:`SectionLengthsCache`. The lengths are then those of a
slightly more severe hotspot at a slightly higher speed; :func:`trackdeg.core.solver.solve`'s own
end check verifies them when each section is evaluated.

The module-level :data:`DEFAULT_CACHE` serves the functions :func:`network_section_lengths`
and :func:`prime_network_lengths` (the sections builder and the pipeline share it within a
process); pass a cache of your own to keep runs apart.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from trackdeg.core.calibration import calibrate_section_lengths
from trackdeg.core.params import DampingModel, Rail, Support, Wheel
from trackdeg.units import KMH_PER_M_PER_S

__all__ = [
    "DEFAULT_CACHE",
    "LengthsKey",
    "SectionLengthsCache",
    "clear_network_lengths",
    "lengths_for_key",
    "network_lengths_key",
    "network_section_lengths",
    "prime_network_lengths",
    "quantised_support",
]

#: A quantised calibration key: (rail, nominal support, ratios, wheel, speed [m/s],
#: sleeper spacing [m], damping model, tolerance), all hashable and picklable.
LengthsKey = tuple[Any, ...]

#: Grid of the nominal ballast stiffness in the key: relative steps of 20 % [-].
BALLAST_STIFFNESS_STEP = 0.20
#: Grid of the hotspot's smallest ratio r in the key [-].
RATIO_STEP = 0.1
#: Grid of the speed in the key [km/h].
SPEED_STEP_KMH = 20.0


def _quantise_down(value: float, step: float) -> float:
    """``value`` rounded down to a relative (log-scale) grid of ratio 1 + step (a softer
    subgrade has the longer wake, so rounding down is the conservative side)."""
    return float(math.exp(math.floor(math.log(value) / math.log1p(step) + 1e-9) * math.log1p(step)))


def quantised_support(nominal: Support) -> Support:
    """``nominal`` on the calibration grid: the ballast stiffness [N/m] rounded down on the
    20 % grid (:data:`BALLAST_STIFFNESS_STEP`; a softer subgrade has the longer wake), the
    ballast damping [N s/m] at the same damping ratio c_b / k_b, pad stiffness [N/m], pad
    damping [N s/m] and sleeper mass [kg] to 3 significant digits (so float noise cannot split
    a group). Shared by the N1/N3 keys (:func:`network_lengths_key`) and the harmonic groups
    (:func:`trackdeg.network.harmonic_groups.harmonics_group_key`)."""

    def sig3(x: float) -> float:
        return float(f"{x:.3g}")

    kb = _quantise_down(nominal.ballast_stiffness, BALLAST_STIFFNESS_STEP) if nominal.ballast_stiffness > 0 else 0.0
    damping_ratio = nominal.ballast_damping / nominal.ballast_stiffness if nominal.ballast_stiffness > 0 else 0.0
    return Support(sig3(nominal.pad_stiffness), sig3(nominal.pad_damping), sig3(nominal.sleeper_mass), kb,
                   kb * sig3(damping_ratio))


def network_lengths_key(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
) -> LengthsKey:
    """The quantised calibration key of :func:`network_section_lengths`.

    The nominal ballast stiffness is rounded down on a 20 % grid, the hotspot becomes N2
    supports all at its smallest r rounded down to 0.1 (the most severe support sets the
    longest wake), the speed is rounded up to 20 km/h, everything else to 3 significant digits
    (so float noise cannot defeat the cache).

    Parameters
    ----------
    rail, nominal, ratios, wheel, speed, sleeper_spacing, damping_model, tolerance
        As for :func:`~trackdeg.core.calibration.calibrate_section_lengths` (speed [m/s],
        spacing [m], ratios and tolerance [-]).

    Returns
    -------
    LengthsKey
        The key; :func:`lengths_for_key` calibrates it.
    """
    q_nominal = quantised_support(nominal)
    r_min = min((float(r) for r in ratios), default=1.0)
    q_ratios = (max(0.0, math.floor(r_min / RATIO_STEP + 1e-9) * RATIO_STEP),) * len(ratios)
    q_speed = (math.ceil(round(speed * KMH_PER_M_PER_S, 6) / SPEED_STEP_KMH) * SPEED_STEP_KMH
               / KMH_PER_M_PER_S)
    return (rail, q_nominal, q_ratios, wheel, q_speed, sleeper_spacing, damping_model, tolerance)


def lengths_for_key(key: LengthsKey) -> tuple[int, int]:
    """(N1, N3) [-]: :func:`~trackdeg.core.calibration.calibrate_section_lengths` of a
    :func:`network_lengths_key` (a module-level function, so picklable for process pools)."""
    rail, nominal, ratios, wheel, speed, spacing, damping_model, tolerance = key
    return calibrate_section_lengths(rail, nominal, ratios, wheel, speed, sleeper_spacing=spacing,
                                     damping_model=damping_model, tolerance=tolerance)


class SectionLengthsCache:
    """Calibrated section lengths (N1, N3) [-] by quantised key (:func:`network_lengths_key`).

    Not thread-safe; one per process is the intended use (worker processes fill their own, or
    the parent primes its cache with :meth:`prime` before handing out work).
    """

    def __init__(self) -> None:
        self._lengths: dict[LengthsKey, tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self._lengths)

    def __contains__(self, key: object) -> bool:
        return key in self._lengths

    def get(self, key: LengthsKey) -> tuple[int, int]:
        """The lengths of ``key``, calibrated now (:func:`lengths_for_key`) if not yet known."""
        if key not in self._lengths:
            self._lengths[key] = lengths_for_key(key)
        return self._lengths[key]

    def prime(self, keys: Iterable[LengthsKey], mapper: Callable[..., Iterable[Any]] | None = None) -> int:
        """Calibrate the keys not yet known with ``mapper(lengths_for_key, keys)`` (e.g. a
        process pool's or a Dask client's map; default the builtin ``map``) and remember them.

        Returns
        -------
        int
            How many keys were new [-].
        """
        missing = [k for k in dict.fromkeys(keys) if k not in self._lengths]
        results = (mapper or map)(lengths_for_key, missing)
        for k, v in zip(missing, results, strict=True):
            self._lengths[k] = (int(v[0]), int(v[1]))
        return len(missing)

    def clear(self) -> None:
        """Forget every calibrated length (benchmarks measure cold runs)."""
        self._lengths.clear()


#: The process-wide cache of :func:`network_section_lengths` and :func:`prime_network_lengths`.
DEFAULT_CACHE = SectionLengthsCache()


def prime_network_lengths(keys: Sequence[LengthsKey], mapper: Callable[..., Iterable[Any]] | None = None, *,
                          cache: SectionLengthsCache | None = None) -> int:
    """:meth:`SectionLengthsCache.prime` of ``cache`` (default :data:`DEFAULT_CACHE`): calibrate
    the keys not yet known with ``mapper(func, keys)``; returns how many were new [-]."""
    return (cache if cache is not None else DEFAULT_CACHE).prime(keys, mapper)


def network_section_lengths(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    wheel: Wheel,
    speed: float,
    *,
    sleeper_spacing: float,
    damping_model: DampingModel = "constant_ratio",
    tolerance: float = 0.005,
    cache: SectionLengthsCache | None = None,
) -> tuple[int, int]:
    """(N1, N3) [-] of a network hotspot: the §3.2 calibration of its quantised key, cached.

    :func:`~trackdeg.core.calibration.calibrate_section_lengths` for the thousands of hotspots
    of a network, cached in ``cache`` (default :data:`DEFAULT_CACHE`) on the quantised
    :func:`network_lengths_key`. The lengths are then those of a slightly more severe hotspot
    at a slightly higher speed; :func:`~trackdeg.core.solver.solve`'s own end check verifies
    them when the section is evaluated (converged=False and a warning if they do not hold).
    :func:`prime_network_lengths` fills the cache in parallel beforehand.

    Parameters
    ----------
    rail, nominal, ratios, wheel, speed, sleeper_spacing, damping_model, tolerance
        As for :func:`network_lengths_key`.
    cache : SectionLengthsCache, optional
        Where calibrated lengths are kept.
    """
    key = network_lengths_key(rail, nominal, ratios, wheel, speed, sleeper_spacing=sleeper_spacing,
                              damping_model=damping_model, tolerance=tolerance)
    return (cache if cache is not None else DEFAULT_CACHE).get(key)


def clear_network_lengths() -> None:
    """Forget the lengths of :data:`DEFAULT_CACHE`."""
    DEFAULT_CACHE.clear()
