"""Assembly of the finite-element track of the time-domain check: rail, supports, wheel mass.

The constant sparse matrices K, C, M of ``n_periods`` repetitions of a track period: Timoshenko
rail elements (:mod:`trackdeg.core.timoshenko_element`, Eqs. (3)-(4) in [1]), at every support a
railpad Kelvin-Voigt element between the rail node and a rigid sleeper mass and a ballast
Kelvin-Voigt element from the sleeper to the ground (Eqs. (5)-(6) in [1]), and the unsprung
wheel mass (Eq. (1) in [1]). The moving contact spring is not part of it: the time stepping of
:func:`trackdeg.core.timedomain.simulate_passage` adds it as a rank-one term.

References
----------
.. [1] M. Sadri, T. Lu, M. Steenbergen (2019). Railway track degradation: the contribution of a
   spatially variant support stiffness - local variation. J. Sound Vib. 455, 203-220.
   https://doi.org/10.1016/j.jsv.2019.05.006
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from trackdeg.core.params import Track, Wheel
from trackdeg.core.timoshenko_element import element_mass, element_stiffness

__all__ = ["TrackSystem", "assemble_track_system"]


@dataclass(frozen=True)
class TrackSystem:
    """Assembled constant matrices of rail, supports and wheel mass (no contact spring).

    Mesh: nodes from x = -l_s to x = n_supports l_s (h = l_s / elements_per_bay), supports at
    x_j = j l_s, j = 0 .. n_supports - 1, clamped rail ends (no dofs) at both end nodes.
    Dofs numbered along the rail for a narrow band: per node w, psi, then the sleeper of a
    support node; the wheel dof last.
    """

    stiffness: sp.csc_matrix  # [N/m etc.]
    damping: sp.csc_matrix  # [N s/m]
    mass: sp.csc_matrix  # [kg etc.]
    element_dofs: NDArray[np.int64]  # (n_el, 4): w1, psi1, w2, psi2; -1 where clamped
    rail_dof: NDArray[np.int64]  # (n_supports,) rail w dof at each support
    sleeper_dof: NDArray[np.int64]  # (n_supports,)
    ballast_damping: NDArray[np.float64]  # (n_supports,) c_b [N s/m]
    wheel_dof: int
    n_dof: int
    n_supports: int
    element_length: float  # h [m]
    x_left: float  # x of node 0 [m]


def assemble_track_system(track: Track, wheel: Wheel, n_periods: int, elements_per_bay: int) -> TrackSystem:
    """Assemble K, C, M of ``n_periods`` repetitions of ``track`` plus the wheel mass.

    Parameters
    ----------
    track : Track
        One period: rail, sleeper spacing l_s [m] and the N supports.
    wheel : Wheel
        Supplies the unsprung mass m_w [kg].
    n_periods : int
        Repetitions of the period [-].
    elements_per_bay : int
        Rail elements per sleeper spacing [-].

    Returns
    -------
    TrackSystem
        The matrices and the dof bookkeeping.
    """
    n_per = len(track.supports)
    l_s = track.sleeper_spacing
    h = l_s / elements_per_bay
    n_sup = n_per * n_periods
    n_el = (n_sup + 1) * elements_per_bay
    n_nodes = n_el + 1
    support_node = (np.arange(n_sup) + 1) * elements_per_bay
    node_w = np.full(n_nodes, -1, dtype=np.int64)
    node_psi = np.full(n_nodes, -1, dtype=np.int64)
    sleeper = np.empty(n_sup, dtype=np.int64)
    sup_of_node = np.full(n_nodes, -1, dtype=np.int64)
    sup_of_node[support_node] = np.arange(n_sup)
    nxt = 0
    for k in range(1, n_nodes - 1):
        node_w[k], node_psi[k] = nxt, nxt + 1
        nxt += 2
        if sup_of_node[k] >= 0:
            sleeper[sup_of_node[k]] = nxt
            nxt += 1
    wheel_dof = nxt
    n_dof = nxt + 1

    # rail elements (all equal)
    ke = element_stiffness(track.rail, h)
    me = element_mass(track.rail, h)
    edofs = np.stack([node_w[:-1], node_psi[:-1], node_w[1:], node_psi[1:]], axis=1)
    ii = np.repeat(edofs, 4, axis=1).ravel()
    jj = np.tile(edofs, (1, 4)).ravel()
    keep = (ii >= 0) & (jj >= 0)
    k_vals = np.tile(ke.ravel(), n_el)[keep]
    m_vals = np.tile(me.ravel(), n_el)[keep]
    ii, jj = ii[keep], jj[keep]

    # supports: pad between rail dof r and sleeper s, ballast from s to ground (Eqs. 5-6 in [1])
    period_idx = np.arange(n_sup) % n_per

    def per_support(name: str) -> NDArray[np.float64]:
        return track.support_array(name)[period_idx]

    r = node_w[support_node]
    s = sleeper
    sup_i = np.concatenate([r, s, r, s])
    sup_j = np.concatenate([r, s, s, r])

    def pattern(pad: NDArray[np.float64], ballast: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([pad, pad + ballast, -pad, -pad])

    def csc(rows: list[ArrayLike], cols: list[ArrayLike], vals: list[ArrayLike]) -> sp.csc_matrix:
        coo = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(n_dof, n_dof),
        )
        return sp.csc_matrix(coo)

    k_s = pattern(per_support("pad_stiffness"), per_support("ballast_stiffness"))
    c_s = pattern(per_support("pad_damping"), per_support("ballast_damping"))
    stiffness = csc([ii, sup_i], [jj, sup_j], [k_vals, k_s])
    damping = csc([sup_i], [sup_j], [c_s])
    mass = csc(
        [ii, s, [wheel_dof]],
        [jj, s, [wheel_dof]],
        [m_vals, per_support("sleeper_mass"), [wheel.unsprung_mass]],
    )
    return TrackSystem(
        stiffness=stiffness,
        damping=damping,
        mass=mass,
        element_dofs=edofs,
        rail_dof=r,
        sleeper_dof=s,
        ballast_damping=per_support("ballast_damping"),
        wheel_dof=wheel_dof,
        n_dof=n_dof,
        n_supports=n_sup,
        element_length=h,
        x_left=-l_s,
    )

