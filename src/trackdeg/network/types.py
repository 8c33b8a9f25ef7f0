"""The measured network as types: traffic classes, the operations and design of a track, and the
validated support-stiffness profile of a track, in SI units.

These are the pure domain objects the readers of :mod:`trackdeg.io.readers` produce and
:mod:`trackdeg.network.sections` consumes; they know no file format (numpy only). Missing design
values are the Table 1 nominal values of [1].

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from trackdeg.core.params import (
    BALLAST_DAMPING_RATIO,
    NOMINAL_SUPPORT,
    RAIL_PROFILES,
    TABLE1,
    Rail,
    Support,
    Wheel,
    rail_profile,
)

#: The rail profile used where the operations file gives none: the profile of Table 1 in [1]
#: whose EI and rho*A are the table's nominal values (``"54E1"``).
DEFAULT_RAIL_PROFILE: str = next(
    name for name, rail in RAIL_PROFILES.items()
    if rail.bending_stiffness == TABLE1["bending_stiffness"].nominal
    and rail.mass_per_length == TABLE1["mass_per_length"].nominal
)
#: Directions of travel a track is evaluated in: ``up`` = increasing chainage, ``down`` the
#: reverse, ``both`` = both.
DIRECTIONS: tuple[str, ...] = ("up", "down", "both")


@dataclass(frozen=True)
class TrafficClass:
    """One traffic class on a track (SI units).

    Attributes
    ----------
    name : str
    speed : float
        [m/s].
    unsprung_mass : float
        m_w [kg].
    wheel_load : float
        Static wheel load Q [N].
    axles_per_day : float
        [1/day].
    """

    name: str
    speed: float
    unsprung_mass: float
    wheel_load: float
    axles_per_day: float

    @property
    def wheel(self) -> Wheel:
        """The :class:`~trackdeg.core.params.Wheel` of this class."""
        return Wheel(unsprung_mass=self.unsprung_mass, static_load=self.wheel_load)


@dataclass(frozen=True)
class TrackOperations:
    """Traffic and design of one track from the operations file (SI units); missing design
    values are Table 1 nominal values of [1].

    Attributes
    ----------
    line_id, track : str
    traffic : tuple of TrafficClass
    rail : Rail
    sleeper_spacing : float
        l_s [m].
    pad_stiffness : float
        k_p [N/m].
    pad_damping : float
        c_p [N s/m].
    sleeper_mass : float
        M_s [kg].
    direction : {"up", "down", "both"}
    row : int
        Row of the track's first record in the operations file.
    """

    line_id: str
    track: str
    traffic: tuple[TrafficClass, ...]
    rail: Rail = field(default_factory=lambda: rail_profile(DEFAULT_RAIL_PROFILE))
    sleeper_spacing: float = TABLE1["sleeper_spacing"].nominal
    pad_stiffness: float = NOMINAL_SUPPORT.pad_stiffness
    pad_damping: float = NOMINAL_SUPPORT.pad_damping
    sleeper_mass: float = NOMINAL_SUPPORT.sleeper_mass
    direction: str = "both"
    row: int = 2

    def fastest(self) -> TrafficClass:
        """The traffic class with the highest speed (the longest downstream wake)."""
        return max(self.traffic, key=lambda t: t.speed)

    def support(self, ballast_stiffness: float, ballast_damping: float | None = None) -> Support:
        """The track's design support on ballast stiffness ``ballast_stiffness`` [N/m].

        Ballast damping [N s/m] by the constant-ratio model of §3.4 in [1]
        (c_b = k_b * :data:`~trackdeg.core.params.BALLAST_DAMPING_RATIO`) unless given.
        """
        if ballast_damping is None or not math.isfinite(ballast_damping):
            ballast_damping = ballast_stiffness * BALLAST_DAMPING_RATIO
        return Support(self.pad_stiffness, self.pad_damping, self.sleeper_mass,
                       ballast_stiffness, ballast_damping)


@dataclass(frozen=True, eq=False)
class TrackProfile:
    """The validated profile of one track, sorted by sleeper, in SI units.

    Optional per-sleeper arrays are NaN where the file gives no value. As a table:
    :func:`trackdeg.io.readers.profile_frame`.

    Attributes
    ----------
    line_id, track : str
    sleeper : ndarray of int64
        Sleeper numbers as in the file, strictly increasing (gaps possible).
    chainage : ndarray
        [m].
    ballast_stiffness : ndarray
        k_b [N/m] (the file's ``support_stiffness_MN_per_m``).
    ballast_damping : ndarray
        c_b [N s/m] or NaN.
    pad_stiffness : ndarray
        k_p [N/m] or NaN.
    sleeper_mass : ndarray
        M_s [kg] or NaN.
    row : ndarray of int64
        Row of each sleeper in the file (header = row 1).
    """

    line_id: str
    track: str
    sleeper: npt.NDArray[np.int64]
    chainage: npt.NDArray[np.float64]
    ballast_stiffness: npt.NDArray[np.float64]
    ballast_damping: npt.NDArray[np.float64]
    pad_stiffness: npt.NDArray[np.float64]
    sleeper_mass: npt.NDArray[np.float64]
    row: npt.NDArray[np.int64]

    @property
    def key(self) -> tuple[str, str]:
        """(line_id, track)."""
        return (self.line_id, self.track)

    @property
    def n_sleepers(self) -> int:
        """Number of sleepers [-]."""
        return int(self.sleeper.size)

    @property
    def length(self) -> float:
        """Chainage span from the first to the last sleeper [m]."""
        return float(self.chainage[-1] - self.chainage[0]) if self.sleeper.size else 0.0

    def segments(self) -> list[slice]:
        """Index ranges of consecutively numbered sleepers (split at numbering gaps)."""
        breaks = np.flatnonzero(np.diff(self.sleeper) != 1) + 1
        edges = [0, *breaks.tolist(), self.sleeper.size]
        return [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
