"""The two-node Timoshenko beam element of Friedman & Kosmatka [2] for the time-domain check.

Interdependent-interpolation shape functions (exact static solutions of the Timoshenko beam,
Eqs. (27)-(28) of [2]), the element stiffness (Eq. (31) of [2]) and consistent mass (translational
and rotary inertia) matrices of the rail of Eqs. (3)-(4) in [1], and the static compliance of
the element interior under a point load (:func:`interior_compliance`), which the time-domain
model puts in series with the contact spring so that a load between the nodes is represented
exactly. SI units; dofs per element (w_1, psi_1, w_2, psi_2), deflection positive downward.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution of a
   spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
.. [2] Z. Friedman, J. B. Kosmatka (1993). An improved two-node Timoshenko beam finite element.
   Computers & Structures 47(3), 473-481. https://doi.org/10.1016/0045-7949(93)90243-7
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from trackdeg.core.params import Rail

__all__ = ["element_mass", "element_stiffness", "interior_compliance", "shape_functions"]

#: Number of Gauss-Legendre points of the element mass integration; exact for the degree-6
#: products of the cubic deflection shape functions.
_GAUSS_POINTS = 4


def _shear_parameter(rail: Rail, length: float) -> float:
    """phi = 12 EI / (kappa A G L^2) [-] of an element of length ``length`` [m]."""
    return 12.0 * rail.bending_stiffness / (rail.shear_stiffness * length**2)


def shape_functions(rail: Rail, length: float, xi: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Interdependent-interpolation shape functions of the Timoshenko element [2].

    Parameters
    ----------
    rail : Rail
        Supplies EI [N m^2] and kappa*A*G [N].
    length : float
        Element length L [m].
    xi : array_like
        Local coordinate x/L [-], 0 at the left node, 1 at the right node.

    Returns
    -------
    n_w, n_psi : ndarray, shape ``xi.shape + (4,)``
        Deflection and rotation shape functions for the nodal dofs (w_1, psi_1, w_2, psi_2):
        w(x) = n_w . u_e [m], psi(x) = n_psi . u_e [rad]. The rotation psi is the bending
        rotation of Eq. (4) in [1]; psi = dw/dx without shear deformation.

    Notes
    -----
    Eqs. (27)-(28) of [2] with phi = 12 EI / (kappa A G L^2). They solve the static Timoshenko
    equations EI psi'' + kappa A G (w' - psi) = 0, (kappa A G (w' - psi))' = 0 exactly, hence
    the element is exact for nodal loads in statics.
    """
    s = np.asarray(xi, dtype=float)
    phi = _shear_parameter(rail, length)
    c = 1.0 / (1.0 + phi)
    s2 = s * s
    s3 = s2 * s
    n_w = np.stack(
        [
            c * (2.0 * s3 - 3.0 * s2 - phi * s + 1.0 + phi),
            c * length * (s3 - (2.0 + 0.5 * phi) * s2 + (1.0 + 0.5 * phi) * s),
            -c * (2.0 * s3 - 3.0 * s2 - phi * s),
            c * length * (s3 - (1.0 - 0.5 * phi) * s2 - 0.5 * phi * s),
        ],
        axis=-1,
    )
    n_psi = np.stack(
        [
            6.0 * c / length * (s2 - s),
            c * (3.0 * s2 - (4.0 + phi) * s + 1.0 + phi),
            -6.0 * c / length * (s2 - s),
            c * (3.0 * s2 - (2.0 - phi) * s),
        ],
        axis=-1,
    )
    return n_w, n_psi


def element_stiffness(rail: Rail, length: float) -> NDArray[np.float64]:
    """Stiffness matrix [N/m, N, N m] of the Timoshenko element of length ``length`` [m].

    Dofs (w_1, psi_1, w_2, psi_2); Eq. (31) of [2], the energy integral of the shape functions,
    int EI psi'^2 + kappa A G (w' - psi)^2 dx, in closed form.
    """
    ei = rail.bending_stiffness
    ell = length
    phi = _shear_parameter(rail, ell)
    f = ei / ((1.0 + phi) * ell**3)
    return f * np.array(
        [
            [12.0, 6.0 * ell, -12.0, 6.0 * ell],
            [6.0 * ell, (4.0 + phi) * ell**2, -6.0 * ell, (2.0 - phi) * ell**2],
            [-12.0, -6.0 * ell, 12.0, -6.0 * ell],
            [6.0 * ell, (2.0 - phi) * ell**2, -6.0 * ell, (4.0 + phi) * ell**2],
        ]
    )


def element_mass(rail: Rail, length: float) -> NDArray[np.float64]:
    """Consistent mass matrix [kg, kg m, kg m^2] of the Timoshenko element.

    M = int_0^L (rho A n_w^T n_w + rho I n_psi^T n_psi) dx with the shape functions of
    :func:`shape_functions` (translational and rotary inertia), integrated exactly by
    4-point Gauss-Legendre quadrature.
    """
    points, weights = np.polynomial.legendre.leggauss(_GAUSS_POINTS)
    xi = 0.5 * (points + 1.0)
    w = 0.5 * length * weights
    n_w, n_psi = shape_functions(rail, length, xi)
    mass: NDArray[np.float64] = rail.mass_per_length * np.einsum("q,qi,qj->ij", w, n_w, n_w) + (
        rail.rotary_inertia * np.einsum("q,qi,qj->ij", w, n_psi, n_psi)
    )
    return mass


def interior_compliance(rail: Rail, length: float, a: ArrayLike) -> NDArray[np.float64]:
    """Deflection per unit load [m/N] under a point load on a clamped-clamped Timoshenko beam.

    Parameters
    ----------
    rail : Rail
        Supplies EI [N m^2] and S = kappa*A*G [N].
    length : float
        Beam (element) length L [m].
    a : array_like
        Load position, distance from one end [m], 0 <= a <= L; b = L - a.

    Returns
    -------
    ndarray
        c(a) [m/N]; zero at both ends.

    Notes
    -----
    Solving EI psi' = M, M' = -V, V = S (w' - psi), V jumping by -F at x = a, with
    w = psi = 0 at both ends gives

        c = a b [36 EI^2 + 3 EI S (a^2 + 3 a b + b^2) + S^2 a^2 b^2] / [3 EI S L (12 EI + S L^2)]
          = a^3 b^3 / (3 EI L^3) + a b / (S L) + a^2 b^2 (a - b)^2 / (S L^5 (1 + phi)),

    phi = 12 EI / (S L^2): the Euler-Bernoulli term, the shear term of a shear beam, and a
    coupling term that vanishes at mid-span (the shear deformation changes the redundant end
    reactions of the indeterminate beam unless the load is central). Checked in the tests
    against static condensation of two exact elements of lengths a and b.
    """
    a_arr = np.asarray(a, dtype=float)
    b_arr = length - a_arr
    ei = rail.bending_stiffness
    s = rail.shear_stiffness
    num = (
        a_arr
        * b_arr
        * (36.0 * ei**2 + 3.0 * ei * s * (a_arr**2 + 3.0 * a_arr * b_arr + b_arr**2) + s**2 * a_arr**2 * b_arr**2)
    )
    return num / (3.0 * ei * s * length * (12.0 * ei + s * length**2))

