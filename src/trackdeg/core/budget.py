"""The cost of a solve, estimated before it runs, and the budget that bounds it.

A pass at nh sleeper harmonics (:func:`trackdeg.core.passes.solve_pass`) holds, for every
frequency node of its adaptive rule, the per-node kernel data of M = 2 Nt + 1 rail harmonics
(Nt = nh N + (N - 1) // 2) and integrates theta(0), an M x M matrix. Its memory grows like
K M (K nodes, ~2x the initial panels' nodes after refinement) plus K N^2 where most supports
differ (the class-space Woodbury core), its work like K M^2 r (the theta(0) integral, r
differing supports) or K N^3 (class space). :func:`pass_cost` estimates both from the track,
nh and the speed without solving; :func:`check_pass` refuses a pass above
:data:`MAX_PASS_MEMORY` or :data:`MAX_PASS_WORK` with a :class:`~trackdeg.errors.ParameterError`
naming the setting that drives the cost; :func:`affordable_harmonics` is the largest nh that
fits (the automatic choice stops there); :func:`node_budget` caps the adaptive rule's panels
so that a tolerance no rule can meet ends as a non-converged result, not as an exhausted
machine. docs/MODEL.md ("Bounded cost") states the budget and how it was measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from trackdeg.core import quadrature as quad
from trackdeg.core.kernels import Method, harmonic_count
from trackdeg.core.params import Track
from trackdeg.core.passes import cutoff_frequency, initial_panels
from trackdeg.core.structured_kernel import StructuredKernel
from trackdeg.errors import ParameterError
from trackdeg.units import KMH_PER_M_PER_S

__all__ = ["MAX_PASS_MEMORY", "MAX_PASS_WORK", "MAX_SOLVE_WORK", "WORK_RATE", "PassCost", "affordable_harmonics",
           "check_pass", "harmonics_for_frequency", "node_budget", "pass_cost"]

#: Largest estimated memory of one pass [bytes] (2 GiB: the solver runs in two worker
#: processes on the 2-core, 23 GB development machine beside the database and the flow).
MAX_PASS_MEMORY = 2 * 2**30
#: Flop-equivalents of :func:`pass_cost` per second measured on the development machine (one
#: core; 3e9-8e9 over the passes of docs/MODEL.md, "Bounded cost"): the rate that converts the
#: estimate to seconds [1/s].
WORK_RATE = 4e9
#: Largest estimated work of one pass [flop-equivalents of :func:`pass_cost`]: ~100 s at
#: :data:`WORK_RATE`.
MAX_PASS_WORK = 4e11
#: Largest estimated work of all the passes of one automatic solve [flop-equivalents]: the
#: automatic choice stops raising nh there (a non-converged result, not a longer wait).
MAX_SOLVE_WORK = 8e11
#: Nodes of the adaptive rule per node of its initial panels, after refinement (measured 1.4-1.6
#: on the Table 1 hotspots at 10-300 km/h) [-].
REFINEMENT_GROWTH = 2.0
#: Nodes per rail harmonic where the moving-load harmonics are isolated peaks (short periods:
#: Omega = 2 pi v / l* above the quasi-static width v beta), per unit Omega / (v beta): measured
#: 72-107 per harmonic at Omega / (v beta) = 7.4 (one support), 16-21 at 1.5 (five) [-].
NODES_PER_ISOLATED_PEAK = 12.0
#: Gauss-Kronrod nodes per panel [-].
NODES_PER_PANEL = 15
#: The adaptive rule's default panel limit (``quadrature.adaptive``) [-].
MAX_PANELS = 20000


@dataclass(frozen=True)
class PassCost:
    """The estimated cost of one pass.

    Attributes
    ----------
    nodes : int
        Frequency nodes K of the adaptive rules [-].
    harmonics : int
        M = 2 Nt + 1 rail harmonics [-].
    memory : float
        Peak memory [bytes].
    work : float
        Work [flop-equivalents]; / :data:`WORK_RATE` gives seconds on the development machine.
    """

    nodes: int
    harmonics: int
    memory: float
    work: float

    @property
    def seconds(self) -> float:
        """The work in seconds at :data:`WORK_RATE` [s]."""
        return self.work / WORK_RATE

    def fits(self) -> bool:
        """Whether both the memory and the work are within the budget."""
        return self.memory <= MAX_PASS_MEMORY and self.work <= MAX_PASS_WORK

    def describe(self) -> str:
        """'~X GiB of memory and ~Y s' for messages."""
        return f"~{self.memory / 2**30:.3g} GiB of memory and ~{self.seconds:.3g} s of work"


def _differing(track: Track) -> int:
    ref = track.reference
    return sum(1 for s in track.supports if s != ref)


def _per_node(track: Track, M: int, method: Method) -> tuple[float, float]:
    """(bytes, work) per frequency node of a pass with M harmonics."""
    N = track.n_supports
    if method == "dense":
        return 16.0 * 4 * M, 11.0 * float(M) ** 3
    r = _differing(track)
    b = -(-M // N)
    class_space = r > StructuredKernel.LOW_RANK_MAX and 2 * r >= N
    words = 10.0 * M + 6.0 * N + N * min(r, N)
    work = 300.0 * M + 8.0 * M * b + 8.0 * r**3
    if r and r <= StructuredKernel.LOW_RANK_MAX:
        words += 3.0 * M * r
        work += 8.0 * M * M * r
    elif r:
        words += 2.0 * N * N
        work += 8.0 * N * N * b * b + 8.0 * N * N * r
    if class_space:
        words += 3.0 * N * N
        work += 12.0 * float(N) ** 3
    return 16.0 * words, work


def pass_cost(track: Track, nh: int, speed: float, method: Method = "structured", *,
              max_panels: int = MAX_PANELS) -> PassCost:
    """The estimated cost of one pass at ``nh`` sleeper harmonics (before it runs).

    Parameters
    ----------
    track : Track
        The period.
    nh : int
        Sleeper harmonics [-].
    speed : float
        v [m/s].
    method : {"structured", "dense"}
        The kernel.
    max_panels : int
        The adaptive rule's panel limit [-] (caps the node count).

    Returns
    -------
    PassCost
        Nodes, harmonics, memory [bytes] and work [flop-equivalents].
    """
    nt = harmonic_count(track.n_supports, nh)
    M = 2 * nt + 1
    fmap = quad.FrequencyMap(cutoff_frequency(track, speed, nt))
    panels = len(initial_panels(fmap, speed, track, nt))
    Omega = 2.0 * math.pi * speed / track.period_length
    k_s = max(track.reference.static_stiffness, 1e-30) / track.sleeper_spacing
    width = speed * (k_s / (4.0 * track.rail.bending_stiffness)) ** 0.25
    peaks = min(90.0, NODES_PER_ISOLATED_PEAK * Omega / width) * (nt + 1)
    K = int(min(max(REFINEMENT_GROWTH * panels * NODES_PER_PANEL, peaks), max_panels * NODES_PER_PANEL))
    per_bytes, per_work = _per_node(track, M, method)
    fixed_bytes = 16.0 * (4.0 * M * M + 2.0 * M * track.n_supports)
    fixed_work = 11.0 * float(M) ** 3
    return PassCost(K, M, K * per_bytes + fixed_bytes, K * per_work + fixed_work)


def node_budget(track: Track, nh: int, method: Method = "structured") -> int:
    """The adaptive rule's panel limit [-] that keeps a pass at ``nh`` within
    :data:`MAX_PASS_MEMORY` and :data:`MAX_PASS_WORK` (at most the default 20000): a rule that
    would need more stops there, unconverged."""
    M = 2 * harmonic_count(track.n_supports, nh) + 1
    per_bytes, per_work = _per_node(track, M, method)
    room = MAX_PASS_MEMORY - 16.0 * (4.0 * M * M + 2.0 * M * track.n_supports)
    by_memory = room / (per_bytes * NODES_PER_PANEL)
    by_work = MAX_PASS_WORK / (per_work * NODES_PER_PANEL)
    return int(max(1, min(MAX_PANELS, by_memory, by_work)))


def affordable_harmonics(track: Track, speed: float, method: Method = "structured", limit: int = 512) -> int:
    """The largest nh <= ``limit`` whose pass fits the budget; 0 if not even nh = 1 does [-]."""
    best = 0
    for nh in range(1, limit + 1):
        if not pass_cost(track, nh, speed, method).fits():
            break
        best = nh
    return best


def check_pass(track: Track, nh: int, speed: float, method: Method, parameter: str, what: str) -> None:
    """Refuse a pass at ``nh`` above the budget.

    Parameters
    ----------
    track, nh, speed, method
        As for :func:`pass_cost`.
    parameter : str
        The setting to name in the error (``"harmonics"``, ``"period"``, ...).
    what : str
        What the pass is for, for the message (e.g. "nh = 3 and its truncation check at nh = 4").

    Raises
    ------
    ParameterError
        The estimated memory or work is above :data:`MAX_PASS_MEMORY` / :data:`MAX_PASS_WORK`;
        the message gives the estimate, the limit and, where one exists, the largest nh that fits.
    """
    cost = pass_cost(track, nh, speed, method)
    if cost.fits():
        return
    fit = affordable_harmonics(track, speed, method, limit=max(nh - 1, 0))
    hint = (f"; at most nh = {fit - 1} with its check here" if parameter == "harmonics" and fit >= 2
            else f"; N = {track.n_supports} supports is too long a period for the budget" if fit < 2 else "")
    raise ParameterError(
        parameter,
        f"{what} at N = {track.n_supports} supports and {speed * KMH_PER_M_PER_S:.4g} km/h would need "
        f"{cost.describe()} "
        f"(M = {cost.harmonics} harmonics, ~{cost.nodes} frequency nodes), above the solver's budget of "
        f"{MAX_PASS_MEMORY / 2**30:.3g} GiB and ~{MAX_PASS_WORK / WORK_RATE:.0f} s per pass "
        f"(trackdeg.core.budget){hint}",
    )


def harmonics_for_frequency(frequency: float, speed: float, spacing: float) -> int:
    """The smallest nh whose force harmonics reach ``frequency`` [Hz]: (nh + 1/2) v / l_s >= f [-]."""
    return max(1, int(math.ceil(frequency * spacing / speed - 0.5)))
