"""Model parameters: rail, support, wheel and the periodic track, in SI units.

All classes are small frozen dataclasses; they validate on construction and raise
:class:`trackdeg.errors.ParameterError` naming the parameter for non-physical input.

Sign convention used throughout trackdeg: displacements are positive **downward**.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from trackdeg.errors import ParameterError
from trackdeg.units import KMH_PER_M_PER_S

#: Steel properties not given in Table 1 of [1] (see docs/MODEL.md, "Conventions"): Young's modulus [Pa],
#: Poisson's ratio [-], density [kg/m^3]; Timoshenko shear coefficient [-] from §3.1 of [1].
STEEL_YOUNGS_MODULUS = 210e9
STEEL_POISSON_RATIO = 0.3
STEEL_DENSITY = 7850.0
RAIL_SHEAR_COEFFICIENT = 0.34

#: Standard gravity [m/s^2].
GRAVITY = 9.81

DampingModel = Literal["constant_ratio", "constant"]
DAMPING_MODELS: tuple[str, ...] = ("constant_ratio", "constant")


def _check_positive(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ParameterError(name, f"must be a finite number, got {value!r}")
    if value <= 0.0:
        raise ParameterError(name, f"must be > 0, got {value!r}")


def _check_non_negative(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ParameterError(name, f"must be a finite number, got {value!r}")
    if value < 0.0:
        raise ParameterError(name, f"must be >= 0 (damping cannot be negative), got {value!r}")


@dataclass(frozen=True)
class Rail:
    """A Timoshenko rail (Eqs. 3-4 in [1]).

    Attributes
    ----------
    bending_stiffness : float
        EI [N m^2].
    mass_per_length : float
        rho*A [kg/m].
    name : str
        Profile name, e.g. ``"54E1"``; ``"custom"`` otherwise.
    shear_coefficient : float
        Timoshenko shear coefficient kappa [-] (0.34 in [1]).
    youngs_modulus, poisson_ratio, density : float
        Steel E [Pa], nu [-], rho [kg/m^3], used to derive A, I, G and rho*I.
    """

    bending_stiffness: float
    mass_per_length: float
    name: str = "custom"
    shear_coefficient: float = RAIL_SHEAR_COEFFICIENT
    youngs_modulus: float = STEEL_YOUNGS_MODULUS
    poisson_ratio: float = STEEL_POISSON_RATIO
    density: float = STEEL_DENSITY

    def __post_init__(self) -> None:
        _check_positive("rail.bending_stiffness", self.bending_stiffness)
        _check_positive("rail.mass_per_length", self.mass_per_length)
        _check_positive("rail.shear_coefficient", self.shear_coefficient)
        _check_positive("rail.youngs_modulus", self.youngs_modulus)
        _check_positive("rail.density", self.density)
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise ParameterError("rail.poisson_ratio", f"must be in [0, 0.5), got {self.poisson_ratio}")

    @property
    def area(self) -> float:
        """Cross-section area A = rho*A / rho [m^2]."""
        return self.mass_per_length / self.density

    @property
    def second_moment(self) -> float:
        """Second moment of area I = EI / E [m^4]."""
        return self.bending_stiffness / self.youngs_modulus

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def shear_stiffness(self) -> float:
        """kappa*A*G [N]."""
        return self.shear_coefficient * self.area * self.shear_modulus

    @property
    def rotary_inertia(self) -> float:
        """rho*I [kg m] (mass moment of inertia per unit length)."""
        return self.density * self.second_moment


#: Rail profiles of Table 1 in [1]: EI [N m^2] and rho*A [kg/m].
RAIL_PROFILES: dict[str, Rail] = {
    "54E1": Rail(bending_stiffness=4.25e6, mass_per_length=54.4, name="54E1"),
    "60E1": Rail(bending_stiffness=6.11e6, mass_per_length=60.34, name="60E1"),
}


def rail_profile(name: str) -> Rail:
    """The :class:`Rail` of a named profile (``"54E1"`` or ``"60E1"``)."""
    try:
        return RAIL_PROFILES[name]
    except KeyError:
        valid = ", ".join(sorted(RAIL_PROFILES))
        raise ParameterError("rail_profile", f"unknown profile {name!r}; valid: {valid}") from None


@dataclass(frozen=True)
class Support:
    """One discrete support (Eqs. 5-6 in [1]): railpad Kelvin-Voigt element (k_p, c_p) on a
    rigid sleeper mass M_s on a ballast Kelvin-Voigt element (k_b, c_b).

    Attributes
    ----------
    pad_stiffness : float
        k_p [N/m].
    pad_damping : float
        c_p [N s/m].
    sleeper_mass : float
        M_s [kg] (the sleeper mass per rail seat, 142.5 kg nominal in [1]).
    ballast_stiffness : float
        k_b [N/m] >= 0; 0 is a fully hanging sleeper (no ballast contact: the sleeper mass
        hangs on the railpad, its neighbours carry the rail).
    ballast_damping : float
        c_b [N s/m].
    """

    pad_stiffness: float
    pad_damping: float
    sleeper_mass: float
    ballast_stiffness: float
    ballast_damping: float

    def __post_init__(self) -> None:
        _check_positive("pad_stiffness", self.pad_stiffness)
        _check_non_negative("pad_damping", self.pad_damping)
        _check_positive("sleeper_mass", self.sleeper_mass)
        _check_non_negative("ballast_stiffness", self.ballast_stiffness)
        _check_non_negative("ballast_damping", self.ballast_damping)

    @property
    def static_stiffness(self) -> float:
        """Series static stiffness k_p k_b / (k_p + k_b) [N/m]."""
        return self.pad_stiffness * self.ballast_stiffness / (self.pad_stiffness + self.ballast_stiffness)

    def with_ballast_ratio(self, ratio: float, damping_model: DampingModel = "constant_ratio") -> Support:
        """This support with its ballast stiffness scaled by ``ratio``: r = k_b,degraded /
        k_b,nominal (the paper's k_b,0 / k_b,1), r >= 0.

        ``constant_ratio`` scales the ballast damping too (c_b/k_b kept, §3.4 in [1]);
        ``constant`` keeps c_b (the benchmark of §3.3 in [1]).
        """
        if not math.isfinite(ratio) or ratio < 0.0:
            raise ParameterError("r", f"stiffness ratio must be a finite number >= 0, got {ratio!r}")
        damping = self.ballast_damping * ratio if damping_model == "constant_ratio" else self.ballast_damping
        if damping_model not in DAMPING_MODELS:
            raise ParameterError("damping_model", f"unknown {damping_model!r}; valid: {', '.join(DAMPING_MODELS)}")
        return replace(self, ballast_stiffness=self.ballast_stiffness * ratio, ballast_damping=damping)

    def with_ballast_stiffness(self, stiffness: float, damping_model: DampingModel = "constant_ratio") -> Support:
        """This support with ballast stiffness ``stiffness`` [N/m]; damping by ``damping_model``."""
        _check_non_negative("ballast_stiffness", stiffness)
        return self.with_ballast_ratio(stiffness / self.ballast_stiffness, damping_model)


@dataclass(frozen=True)
class ParameterRange:
    """Lower, nominal and upper value of one parameter of Table 1 in [1] (SI units)."""

    nominal: float
    lower: float | None = None
    upper: float | None = None


#: Table 1 of [1] in SI units. ``None`` where the paper gives no bound.
TABLE1: dict[str, ParameterRange] = {
    "bending_stiffness": ParameterRange(4.25e6, None, 6.11e6),  # N m^2 (54E1 nominal, 60E1 upper)
    "mass_per_length": ParameterRange(54.4, None, 60.34),  # kg/m
    "sleeper_mass": ParameterRange(142.5, 50.0, 202.0),  # kg
    "sleeper_spacing": ParameterRange(0.6, 0.5, 0.7),  # m
    "pad_stiffness": ParameterRange(200e6, 30e6, 1000e6),  # N/m
    "pad_damping": ParameterRange(30e3, 20e3, None),  # N s/m
    "ballast_stiffness": ParameterRange(50e6, 40e6, 60e6),  # N/m
    "ballast_damping": ParameterRange(55e3, None, None),  # N s/m
    "speed": ParameterRange(float("nan"), 0.0, 300.0 / KMH_PER_M_PER_S),  # m/s (no nominal; up to 300 km/h)
    "unsprung_mass": ParameterRange(900.0, 600.0, 1200.0),  # kg
    "static_load": ParameterRange(100e3, None, None),  # N (§3.1)
}

#: The nominal support of Table 1 in [1].
NOMINAL_SUPPORT = Support(
    pad_stiffness=TABLE1["pad_stiffness"].nominal,
    pad_damping=TABLE1["pad_damping"].nominal,
    sleeper_mass=TABLE1["sleeper_mass"].nominal,
    ballast_stiffness=TABLE1["ballast_stiffness"].nominal,
    ballast_damping=TABLE1["ballast_damping"].nominal,
)
NOMINAL_SLEEPER_SPACING = TABLE1["sleeper_spacing"].nominal


def hertz_contact_stiffness(static_load: float) -> float:
    """Linearised Hertzian contact stiffness k_H = (3e22 * Q)^(1/3) [N/m], Q in newtons (§3.1 in [1])."""
    _check_positive("static_load", static_load)
    return float((3e22 * static_load) ** (1.0 / 3.0))


@dataclass(frozen=True)
class Wheel:
    """The moving unsprung wheel mass on a linearised Hertz spring (Eqs. 1-2 in [1]).

    Attributes
    ----------
    unsprung_mass : float
        m_w [kg].
    static_load : float
        Q = m_tot g, the static wheel load (half the axle load) [N].
    contact_stiffness_override : float or None
        k_H [N/m]; ``None`` uses :func:`hertz_contact_stiffness`.
    """

    unsprung_mass: float = TABLE1["unsprung_mass"].nominal
    static_load: float = TABLE1["static_load"].nominal
    contact_stiffness_override: float | None = None

    def __post_init__(self) -> None:
        _check_positive("unsprung_mass", self.unsprung_mass)
        _check_positive("static_load", self.static_load)
        if self.contact_stiffness_override is not None:
            _check_positive("contact_stiffness", self.contact_stiffness_override)

    @property
    def contact_stiffness(self) -> float:
        """k_H [N/m]."""
        if self.contact_stiffness_override is not None:
            return self.contact_stiffness_override
        return hertz_contact_stiffness(self.static_load)


@dataclass(frozen=True)
class Track:
    """One period of the double-periodic track: a rail on N = len(supports) discrete supports
    at x_i = i * sleeper_spacing, i = 0..N-1; the period repeats every l* = N * l_s.

    The wheel travels towards increasing support index. ``reference`` is the support of the
    surrounding uniform track: the structured solver treats the others as a low-rank update of
    it, and ``uniform_energy`` in the results is this support's uniform-track value.

    Attributes
    ----------
    rail : Rail
    sleeper_spacing : float
        l_s [m].
    supports : tuple of Support
        The supports of one period, in the direction of travel.
    reference : Support
        The nominal support (default: the first support).
    degraded : tuple of int
        Indices of the degraded supports (N1 .. N1+N2-1 for a hotspot section); informative.
    """

    rail: Rail
    sleeper_spacing: float
    supports: tuple[Support, ...]
    reference: Support = field(default=None)  # type: ignore[assignment]
    degraded: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _check_positive("sleeper_spacing", self.sleeper_spacing)
        supports = tuple(self.supports)
        if not supports:
            raise ParameterError("supports", "a period needs at least one support")
        object.__setattr__(self, "supports", supports)
        if self.reference is None:
            object.__setattr__(self, "reference", supports[0])
        degraded = tuple(int(i) for i in self.degraded)
        for i in degraded:
            if not 0 <= i < len(supports):
                raise ParameterError("degraded", f"index {i} outside the period of {len(supports)} supports")
        object.__setattr__(self, "degraded", degraded)

    @property
    def n_supports(self) -> int:
        """N = N1 + N2 + N3 [-]."""
        return len(self.supports)

    @property
    def period_length(self) -> float:
        """l* = N l_s [m]."""
        return self.n_supports * self.sleeper_spacing

    @property
    def is_uniform(self) -> bool:
        """True if every support equals the reference support."""
        return all(s == self.reference for s in self.supports)

    def support_array(self, name: str) -> np.ndarray:
        """The attribute ``name`` of every support as an array (SI units)."""
        return np.array([getattr(s, name) for s in self.supports], dtype=float)

    def uniform(self, n_supports: int = 1) -> Track:
        """The uniform track of the reference support with a period of ``n_supports``."""
        return Track(self.rail, self.sleeper_spacing, (self.reference,) * n_supports, self.reference)

    def critical_speed(self) -> float:
        """An estimate of the track's critical speed [m/s]: the minimum phase velocity of an
        Euler-Bernoulli beam with the rail mass plus the smeared sleeper mass on the smeared
        mean support stiffness of the period, v_cr = (4 k EI / m^2)^(1/4), k = mean k_s / l_s,
        m = rho*A + mean M_s / l_s (1223 km/h for the Table 1 track). Carrying the sleeper
        mass fully makes it conservative; shear and discrete supports are ignored.
        """
        k = float(np.mean([s.static_stiffness for s in self.supports])) / self.sleeper_spacing
        m = self.rail.mass_per_length + float(np.mean([s.sleeper_mass for s in self.supports])) / self.sleeper_spacing
        return float((4.0 * k * self.rail.bending_stiffness / m**2) ** 0.25)


def hotspot_track(
    rail: Rail,
    nominal: Support,
    ratios: Sequence[float],
    n1: int,
    n3: int,
    sleeper_spacing: float = NOMINAL_SLEEPER_SPACING,
    damping_model: DampingModel = "constant_ratio",
) -> Track:
    """The period of §3 in [1]: N1 nominal supports, N2 = len(ratios) degraded supports with
    k_b = r k_b,nominal each, then N3 nominal supports.

    ``damping_model`` sets the degraded supports' ballast damping: ``constant_ratio``
    (c_b = r c_b,nominal) or ``constant`` (c_b = c_b,nominal).
    """
    if n1 < 0 or n3 < 0:
        raise ParameterError("n1/n3", f"must be >= 0, got n1={n1}, n3={n3}")
    if damping_model not in DAMPING_MODELS:
        raise ParameterError("damping_model", f"unknown {damping_model!r}; valid: {', '.join(DAMPING_MODELS)}")
    degraded = tuple(nominal.with_ballast_ratio(float(r), damping_model) for r in ratios)
    supports = (nominal,) * n1 + degraded + (nominal,) * n3
    return Track(rail, sleeper_spacing, supports, nominal, tuple(range(n1, n1 + len(degraded))))


#: Ballast damping per unit ballast stiffness of Table 1 in [1]: c_b / k_b = 55 kNs/m / 50 MN/m
#: [s]; the constant-ratio damping model (§3.4 in [1]) used where no damping was measured.
BALLAST_DAMPING_RATIO = TABLE1["ballast_damping"].nominal / TABLE1["ballast_stiffness"].nominal
