"""One hotspot section under one traffic class, solved: the one evaluation type.

:class:`Evaluation` is what :func:`trackdeg.pipeline.steps.evaluate_section` returns, what
:func:`trackdeg.store.write_run` stores and what the recordings replay; there is no other
shape of it on the way from the solver to the files. Quantities that follow from its fields
(the DD profile, the MDD's sleeper and chainage, the stored tolerance) are properties, not
copies.

Sign and index conventions: every profile is in the direction of travel (index 0 = the first
support of N1); DD_i = E_{i+1} - E_i (Eq. (45) in [1]) lies between supports i and i+1;
displacements are positive downward, the contact force negative in compression.

[1] Sadri, Lu & Steenbergen (2019), the track model of :mod:`trackdeg.core`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from trackdeg.core.indicators import degradation_differences
from trackdeg.errors import ParameterError

#: Directions of travel of one section (:attr:`trackdeg.network.sections.Section.direction`;
#: an operations file's "both" gives one section each).
SECTION_DIRECTIONS = ("up", "down")

#: The array fields of :class:`Evaluation`, by the name of the length they share.
_ARRAY_GROUPS: dict[str, tuple[str, ...]] = {
    "N (supports)": ("sleepers", "chainage_m", "energy_J"),
    "T (contact force samples)": ("contact_force_time_s", "contact_force_N"),
    "H (history samples)": ("history_time_s", "rail_displacement_m", "sleeper_displacement_m"),
}
ARRAY_FIELDS = frozenset(name for group in _ARRAY_GROUPS.values() for name in group)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One section (a hotspot in one direction of travel) under one traffic class.

    The profiles and histories are read-only one-dimensional numpy arrays (an own copy of
    what was passed), not tuples of Python floats: a 1,000 km network holds ~10,000
    evaluations at once, and 770 boxed floats each cost ~19 kB more than the same values in
    an array. Equality compares the arrays' values (and treats a field as equal to itself,
    NaN included, as tuple equality does); evaluations are not hashable. Pickling goes
    through ``__init__``, so an unpickled evaluation's arrays are read-only again.

    Attributes
    ----------
    section_key : str
        :attr:`trackdeg.network.sections.Section.key` (= the store's hotspot key).
    line_id, track : str
        The hotspot's line and track, as in the input files.
    direction : {"up", "down"}
        Direction of travel of the section.
    first_sleeper, last_sleeper : int
        First and last degraded sleeper of the hotspot (input numbering).
    traffic : str or None
        Traffic class name; None for the design wheel.
    speed_kmh : float
        Wheel speed [km/h].
    unsprung_mass_kg : float
        Unsprung wheel mass [kg].
    wheel_load_kN : float
        Static wheel load Q [kN].
    axles_per_day : float
        Axle passages of this class per day on the hotspot's track [1/d].
    rms_J, mdd_J, rms_dd_J : float
        RMS of E_i, max |DD_i|, RMS of DD_i [J per axle passage] (Eqs. (43), (44), (46) in [1]).
    mdd_index : int
        0-based i of the largest |DD_i| (between supports i and i+1).
    dd_degraded_J : float
        DD at the degraded support [J].
    uniform_energy_J : float
        Energy per support of the uniform (nominal) track [J].
    converged : bool
        Whether the solve met its tolerance.
    error_estimate : float
        The solver's estimated relative error [-] (may be NaN or inf; see
        :attr:`achieved_tolerance`).
    sleepers : ndarray of int64, shape (N,)
        Sleeper number of each support (the nominal N1/N3 supports of an idealised section
        are numbered as the real sleepers at their position).
    chainage_m : ndarray, shape (N,)
        Chainage of each support [m].
    energy_J : ndarray, shape (N,)
        E_i, ballast dissipation per wheel passage [J] (Eq. (42) in [1]).
    contact_force_time_s, contact_force_N : ndarray, shape (T,)
        Contact force on the wheel over one period [s, N] (negative = compression).
    history_time_s : ndarray, shape (H,)
        Time relative to the wheel passing the degraded support [s].
    rail_displacement_m, sleeper_displacement_m : ndarray, shape (H,)
        Rail and sleeper displacement at the softest degraded support [m], positive downward.
    degraded_index : int
        Index of that support in the profiles.
    solve_s : float
        Wall time of the solve [s].
    sleeper_harmonics : int
        Sleeper harmonics nh of the solve [-] (the rail and force expansions keep
        Nt = nh N + (N - 1) // 2 harmonics of the period, Eq. (11) in [1]); 0 where the
        evaluation was not solved (synthetic runs built without the solver).

    Raises
    ------
    trackdeg.errors.ParameterError
        If the arrays of one group (N, T or H) differ in length, an array is not
        one-dimensional, ``direction`` is not ``"up"``/``"down"``, or ``mdd_index`` /
        ``degraded_index`` lies outside the N supports.
    """

    section_key: str
    line_id: str
    track: str
    direction: str
    first_sleeper: int
    last_sleeper: int
    traffic: str | None
    speed_kmh: float
    unsprung_mass_kg: float
    wheel_load_kN: float
    axles_per_day: float
    rms_J: float
    mdd_J: float
    mdd_index: int
    rms_dd_J: float
    dd_degraded_J: float
    uniform_energy_J: float
    converged: bool
    error_estimate: float
    sleepers: np.ndarray
    chainage_m: np.ndarray
    energy_J: np.ndarray
    contact_force_time_s: np.ndarray
    contact_force_N: np.ndarray
    history_time_s: np.ndarray
    rail_displacement_m: np.ndarray
    sleeper_displacement_m: np.ndarray
    degraded_index: int
    solve_s: float = 0.0
    sleeper_harmonics: int = 0

    def __post_init__(self) -> None:
        owner = f"evaluation {self.section_key!r}/{self.traffic!r}"
        for name in ARRAY_FIELDS:
            dtype = np.int64 if name == "sleepers" else np.float64
            arr = np.array(getattr(self, name), dtype=dtype)  # an own copy
            if arr.ndim != 1:
                raise ParameterError(name, f"{owner}: expected a one-dimensional array, got shape {arr.shape}")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        for group, names in _ARRAY_GROUPS.items():
            lengths = {name: len(getattr(self, name)) for name in names}
            if len(set(lengths.values())) > 1:
                raise ParameterError(names[0], f"{owner}: the {group} arrays differ in length: {lengths}")
        if self.direction not in SECTION_DIRECTIONS:
            raise ParameterError("direction", f"{owner}: expected one of {SECTION_DIRECTIONS}, got {self.direction!r}")
        n = len(self.sleepers)
        if n and not 0 <= self.degraded_index < n:
            raise ParameterError("degraded_index", f"{owner}: {self.degraded_index} lies outside the {n} supports")
        # DD_i exists for i = 0 .. N-2 (Eq. (45)): the MDD lies between supports i and i+1
        if n > 1 and not 0 <= self.mdd_index < n - 1:
            raise ParameterError("mdd_index", f"{owner}: {self.mdd_index} lies outside DD_0 .. DD_{n - 2}")
        if self.sleeper_harmonics < 0:
            raise ParameterError("sleeper_harmonics", f"{owner}: must be >= 0, got {self.sleeper_harmonics}")
        object.__setattr__(self, "converged", bool(self.converged))
        object.__setattr__(self, "sleeper_harmonics", int(self.sleeper_harmonics))

    # ----------------------------------------------------------------- derived views
    @property
    def dd_J(self) -> np.ndarray:
        """DD_i = E_{i+1} - E_i for i = 0 .. N-2, shape (N-1,) [J] (Eq. (45) in [1];
        :func:`trackdeg.core.indicators.degradation_differences`)."""
        return degradation_differences(self.energy_J)

    @property
    def achieved_tolerance(self) -> float:
        """The solver's relative error estimate if finite, else 0.0 [-] (the store's column)."""
        return float(self.error_estimate) if math.isfinite(self.error_estimate) else 0.0

    @property
    def mdd_sleeper(self) -> int:
        """Sleeper number (as in the input) of support :attr:`mdd_index`, where the MDD starts."""
        return int(self.sleepers[self.mdd_index])

    @property
    def mdd_chainage_m(self) -> float:
        """Chainage of support :attr:`mdd_index`, where the MDD starts [m]."""
        return float(self.chainage_m[self.mdd_index])

    # ----------------------------------------------------------------- value semantics
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Evaluation):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name)) if f.name in ARRAY_FIELDS
            else _same(getattr(self, f.name), getattr(other, f.name))
            for f in fields(self))

    __hash__ = None  # type: ignore[assignment]  # equal by value, holds arrays: not hashable

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # through __init__, so an unpickled evaluation's arrays are read-only again
        return (type(self), tuple(getattr(self, f.name) for f in fields(self)))


def _same(a: Any, b: Any) -> bool:
    """``a is b or a == b`` (the identity-first rule of tuple and dataclass equality: NaN
    equals itself)."""
    return a is b or a == b
