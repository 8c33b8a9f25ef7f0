"""The element functions of the track model: rail, support and sleeper dynamics of [1].

Closed-form dynamic stiffnesses at angular frequency omega [rad/s] of the free Timoshenko rail
(Eqs. (18)-(19) in [1]), of a pad-sleeper-ballast support seen by the rail (Eq. (21)) and the
sleeper-over-rail displacement transfer of a support (Eq. (41) without its j omega). Every
function broadcasts over numpy arrays; SI units, displacements positive downward.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution
   of a spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trackdeg.core.params import Rail, Support

__all__ = ["SUPPORT_FIELDS", "SupportArrays", "rail_dynamic_stiffness", "sleeper_transfer", "support_arrays",
           "support_dynamic_stiffness"]

#: The :class:`~trackdeg.core.params.Support` fields, in the argument order of
#: :func:`support_dynamic_stiffness` and :func:`sleeper_transfer`.
SUPPORT_FIELDS = ("pad_stiffness", "pad_damping", "sleeper_mass", "ballast_stiffness", "ballast_damping")

#: The five support property arrays of :func:`support_arrays`: k_p, c_p, M_s, k_b, c_b.
SupportArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def rail_dynamic_stiffness(rail: Rail, wavenumber: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Dynamic stiffness of the free Timoshenko rail for a wave exp(j k x) at frequency omega,
    Lambda(k, omega) [N/m^2] (Eqs. 18-19 in [1]):

        Lambda = kAG k^2 + j k kAG Pi - rhoA omega^2,
        Pi = j k kAG / (kAG + EI k^2 - rhoI omega^2),

    i.e. Lambda = kAG k^2 (EI k^2 - rhoI omega^2) / (kAG + EI k^2 - rhoI omega^2) - rhoA omega^2.
    In the moving-frame expansion k = 2 pi n / l* - omega / v. Real for real arguments.
    """
    k2 = wavenumber * wavenumber
    om2 = omega * omega
    kag = rail.shear_stiffness
    bend = rail.bending_stiffness * k2 - rail.rotary_inertia * om2
    stiffness: np.ndarray = kag * k2 * bend / (kag + bend) - rail.mass_per_length * om2
    return stiffness


def _pad_and_ground(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The pad's dynamic stiffness j w c_p + k_p and the sleeper-on-ballast one
    -w^2 M_s + j w c_b + k_b [N/m] (the factors of Eqs. 21 and 41)."""
    jw = 1j * omega
    return jw * pad_damping + pad_stiffness, -(omega**2) * sleeper_mass + jw * ballast_damping + ballast_stiffness


def support_dynamic_stiffness(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> np.ndarray:
    """Dynamic stiffness of a support seen by the rail, G(omega) = R / w_b [N/m] (Eq. 21 in [1]):

        G = (j w c_p + k_p)(-w^2 M_s + j w c_b + k_b) / (-w^2 M_s + j w (c_p + c_b) + k_p + k_b).

    Arrays broadcast; ``omega`` [rad/s].
    """
    pad, ground = _pad_and_ground(pad_stiffness, pad_damping, sleeper_mass, ballast_stiffness, ballast_damping, omega)
    stiffness: np.ndarray = pad * ground / (pad + ground)
    return stiffness


def sleeper_transfer(
    pad_stiffness: np.ndarray,
    pad_damping: np.ndarray,
    sleeper_mass: np.ndarray,
    ballast_stiffness: np.ndarray,
    ballast_damping: np.ndarray,
    omega: np.ndarray,
) -> np.ndarray:
    """Sleeper over rail displacement at a support, w_s / w_b [-] (Eq. 41 in [1] without j omega):

        T = (j w c_p + k_p) / (-w^2 M_s + j w (c_p + c_b) + k_p + k_b).
    """
    pad, ground = _pad_and_ground(pad_stiffness, pad_damping, sleeper_mass, ballast_stiffness, ballast_damping, omega)
    transfer: np.ndarray = pad / (pad + ground)
    return transfer


def support_arrays(supports: Sequence[Support]) -> SupportArrays:
    """The supports' properties as five (N,) float arrays, in the order of :data:`SUPPORT_FIELDS`:
    k_p [N/m], c_p [Ns/m], M_s [kg], k_b [N/m], c_b [Ns/m] (the arguments of Eqs. (21), (41) in [1])."""
    pk, pc, ms, kb, cb = (np.array([getattr(s, name) for s in supports], dtype=float) for name in SUPPORT_FIELDS)
    return pk, pc, ms, kb, cb
