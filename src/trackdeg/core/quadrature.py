"""Vectorised adaptive Gauss-Kronrod quadrature over a list of panels.

The frequency integrals of the track model have sharp resonance peaks and are evaluated for
many outputs at once (a whole matrix of harmonics, or the energy of every support), and each
evaluation is a batched linear-algebra call. ``scipy.integrate.quad_vec`` refines adaptively
too, but calls the integrand one abscissa at a time; here every refinement round evaluates
all new panels' nodes in one call, which is what makes the solver fast.

Panels live in a parameter ``tau``; a :class:`FrequencyMap` takes ``tau`` to the angular
frequency omega (linear on [0, 1], ``omega_c / (2 - tau)`` on (1, 2) for the tail to
infinity) and supplies the Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# Gauss-Kronrod 7-15 abscissae and weights on [-1, 1] (Piessens et al., QUADPACK qk15).
_XK = np.array(
    [
        0.991455371120812639206854697526329,
        0.949107912342758524526189684047851,
        0.864864423359769072789712788640926,
        0.741531185599394439863864773280788,
        0.586087235467691130294144845693013,
        0.405845151377397166906606412076961,
        0.207784955007898467600689403773245,
        0.000000000000000000000000000000000,
    ]
)
_WK = np.array(
    [
        0.022935322010529224963732008058970,
        0.063092092629978553290700663189204,
        0.104790010322250183839876322541518,
        0.140653259715525918745189590510238,
        0.169004726639267902826583426598550,
        0.190350578064785409913256402421014,
        0.204432940075298892414161999234649,
        0.209482141084727828012999174891714,
    ]
)
_WG = np.array(
    [
        0.129484966168869693270611432679082,
        0.279705391489276667901467771423780,
        0.381830050505118944950369775488975,
        0.417959183673469387755102040816327,
    ]
)
#: The 15 Kronrod nodes on [-1, 1], ascending.
GK_NODES = np.concatenate([-_XK[:-1], _XK[::-1]])
#: Kronrod weights for GK_NODES.
GK_WEIGHTS = np.concatenate([_WK[:-1], _WK[::-1]])
#: Gauss weights on the same 15 nodes (zero at the Kronrod-only nodes).
G_WEIGHTS = np.zeros(15)
G_WEIGHTS[[1, 3, 5, 9, 11, 13]] = np.concatenate([_WG[:-1], _WG[:-1][::-1]])
G_WEIGHTS[7] = _WG[-1]


@dataclass(frozen=True)
class FrequencyMap:
    """tau in [0, 1] -> omega = omega_c * tau; tau in (1, 2) -> omega = omega_c / (2 - tau).

    ``omega_c`` [rad/s] is the cut-off above which the integrand is smooth and decays
    algebraically; the tail map makes such a decay (~omega^-2) a constant in tau.
    """

    omega_c: float

    def omega(self, tau: np.ndarray) -> np.ndarray:
        """Angular frequency [rad/s] at ``tau``."""
        tau = np.asarray(tau, dtype=float)
        return np.where(tau <= 1.0, self.omega_c * tau, self.omega_c / np.maximum(2.0 - tau, 1e-300))

    def jacobian(self, tau: np.ndarray) -> np.ndarray:
        """d omega / d tau [rad/s]."""
        tau = np.asarray(tau, dtype=float)
        return np.where(tau <= 1.0, self.omega_c, self.omega_c / np.maximum(2.0 - tau, 1e-300) ** 2)


@dataclass(frozen=True)
class Quadrature:
    """Nodes and weights of a finished composite rule: sum(w * f(omega)) ~ integral of f.

    Attributes
    ----------
    omega : ndarray
        Angular frequencies [rad/s] of the nodes.
    weight : ndarray
        Weights [rad/s] (Kronrod weights times the map's Jacobian).
    panels : ndarray
        (P, 2) panel ends in tau.
    error : float
        The final error estimate of the adaptive run that made it, relative.
    """

    omega: np.ndarray
    weight: np.ndarray
    panels: np.ndarray
    error: float


def panel_nodes(panels: np.ndarray, fmap: FrequencyMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """omega (P, 15), Kronrod weights (P, 15), Gauss weights (P, 15) of the panels, in omega."""
    a = panels[:, 0:1]
    b = panels[:, 1:2]
    half = 0.5 * (b - a)
    tau = 0.5 * (a + b) + half * GK_NODES[None, :]
    jac = fmap.jacobian(tau) * half
    return fmap.omega(tau), GK_WEIGHTS[None, :] * jac, G_WEIGHTS[None, :] * jac


def adaptive(
    integrand: Callable[[np.ndarray], np.ndarray],
    panels: np.ndarray,
    fmap: FrequencyMap,
    rtol: float,
    *,
    per_component: bool,
    floor: float = 1e-3,
    max_rounds: int = 40,
    max_panels: int = 20000,
    discard: Callable[[np.ndarray], None] | None = None,
) -> tuple[np.ndarray, Quadrature, bool]:
    """Integrate ``integrand`` over the panels, splitting the worst ones until converged.

    Parameters
    ----------
    integrand : callable
        ``f(omega) -> (K, C)`` values for a flat array of K angular frequencies [rad/s].
    panels : ndarray
        (P, 2) initial panel ends in tau.
    rtol : float
        Relative tolerance. With ``per_component`` each component's error must stay below
        ``rtol`` times its own integral (components below ``floor`` times the largest are
        measured against that floor); otherwise the 2-norm of the error vector against the
        2-norm of the integral.
    discard : callable, optional
        Called after each round that splits panels with a boolean mask over the nodes of that
        round's integrand call (in its order): True for the nodes of the panels split, which the
        final rule will not hold (a caller that keeps per-node data drops theirs).

    Returns
    -------
    integral : ndarray
        (C,) the integral.
    quadrature : Quadrature
        The final rule (to reuse for related integrands).
    converged : bool
        Whether the error estimate met ``rtol`` (else max_rounds/max_panels stopped it).
    """
    panels = np.asarray(panels, dtype=float)
    done_sum: np.ndarray | float = 0.0
    done_panels: list[np.ndarray] = []
    active = panels
    converged = False
    err_rel = np.inf
    for _ in range(max_rounds):
        om, wk, wg = panel_nodes(active, fmap)
        values = integrand(om.ravel())
        values = values.reshape(om.shape + values.shape[1:])  # (P, 15, C)
        ik = np.einsum("pk,pk...->p...", wk, values)
        ig = np.einsum("pk,pk...->p...", wg, values)
        err = np.abs(ik - ig)  # (P, C)
        total = ik.sum(axis=0) + done_sum
        if per_component:
            scale = np.maximum(np.abs(total), floor * np.max(np.abs(total)) + 1e-300)
            err_p = np.max(err / scale, axis=-1)  # relative contribution of each panel
        else:
            scale = np.linalg.norm(total) + 1e-300
            err_p = np.linalg.norm(err.reshape(err.shape[0], -1), axis=-1) / scale
        err_rel = float(err_p.sum())
        n_total = len(active) + sum(len(p) for p in done_panels)
        if err_rel <= rtol or n_total >= max_panels:
            converged = err_rel <= rtol
            done_sum = total
            done_panels.append(active)
            break
        # split the panels holding the largest errors until the rest would pass
        order = np.argsort(err_p)[::-1]
        cum = np.cumsum(err_p[order])
        n_split = int(np.searchsorted(-(err_rel - cum), -0.5 * rtol, side="left")) + 1
        n_split = min(max(n_split, 1), len(order))
        split = np.zeros(len(active), dtype=bool)
        split[order[:n_split]] = True
        done_sum = done_sum + ik[~split].sum(axis=0)
        done_panels.append(active[~split])
        if discard is not None:
            discard(np.repeat(split, om.shape[1]))
        s = active[split]
        mid = 0.5 * (s[:, 0] + s[:, 1])
        active = np.concatenate([np.stack([s[:, 0], mid], 1), np.stack([mid, s[:, 1]], 1)])
    else:  # max_rounds exhausted: keep the last refinement, unconverged
        om, wk, _ = panel_nodes(active, fmap)
        values = integrand(om.ravel())
        values = values.reshape(om.shape + values.shape[1:])
        done_sum = done_sum + np.einsum("pk,pk...->p...", wk, values).sum(axis=0)
        done_panels.append(active)
    all_panels = np.concatenate(done_panels)
    all_panels = all_panels[np.argsort(all_panels[:, 0])]
    om, wk, _ = panel_nodes(all_panels, fmap)
    quad = Quadrature(om.ravel(), wk.ravel(), all_panels, err_rel)
    return np.asarray(done_sum), quad, converged
