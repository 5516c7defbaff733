"""Work-precision sweeps: the speed-for-accuracy trade, deterministic and fast.

:func:`tradeoff` answers "which method and step reach this error at the least
work?" for a linear system ``x'' = a_x x + a_v v`` or a particle scene, in three
stages:

1. **Predict** (nothing is simulated). For each method, steps ``dt = T/N`` on a
   ladder (:func:`step_ladder`) inside the method's stable range get a predicted
   error from the linearization: ``Gⁿ`` of the method's amplification matrix
   applied to its own starting state against the exact propagator. For a linear
   system the 2×2 ``G`` and ``e^{At}``; for a scene the modes of the
   linearization at the initial state when the damping is modal (each a 2×2),
   else the whole system (the dense ``G`` from the integrator's own step against
   ``scipy.linalg.expm`` of the first-order matrix). The prediction is exact (up
   to round-off) for any linear scene, modal or not.
2. **Rank by counted work**, never by a clock. A candidate's cost is its work per
   simulated second, ``Σ_op counts[op] · weight[op] / dt``: operations counted per
   step, weighted by sizes taken from the system.
3. **Verify by running.** For a scene only the cheapest candidate predicted to meet
   the tolerance, its coarser neighbour (the next larger step of the same method)
   and the next method's candidate are run against a converged reference run;
   predicted and measured errors are reported side by side. A linear system runs
   every candidate (a few milliseconds each). The recommendation is the least
   work among the run candidates that are stable, did not fail and whose measured
   error meets the tolerance; it is never above the scene's stable step.

The same inputs give the same candidates and recommendation, bit for bit, at any
machine load. Wall time is measured for the runs made and reported
(``seconds_per_simulated_second``), never used to choose; only an explicit
``time_budget`` lets the clock decide what is run, and lists what was not.

**Cost model.** Counts per step (``Candidate.counts``; measured on the runs,
model values otherwise) and their weights:

=====================  ==========================  ====================================  ========
operation              model count per step        weight on a scene                     2×2
=====================  ==========================  ====================================  ========
force evaluation       metadata ``f`` (+ 4 per     ``nnz(F_x) + n``                      1
                       Newton stage)
Jacobian assembly      2 per Newton stage          ``2·nnz(F_x)``                        1
factorization          2 per Newton stage          ``Σ_j nnz(L[:, j])·nnz(U[j, :])``     1
solve                  metadata ``s`` (4.5 per     ``2·(nnz(L) + nnz(U))``               1
                       Newton stage)
=====================  ==========================  ====================================  ========

``n`` is the number of free coordinates, ``L``, ``U`` the sparse LU (scipy's
``splu``, the simulator's ordering) of the Newton matrix ``M − F_x − F_v`` at the
initial state. An explicit method counts its metadata's force evaluations; an
implicit one on an affine scene (and on the 2×2 system) one factorization and one
assembly per run (amortized over the steps) and its metadata's solves; on a
non-affine scene each metadata solve is a Newton stage of
:data:`~dampstab.workprecision._cost.NEWTON_STAGE_MODEL` (counted on a cloth).

**Error metric** (the same for predictions and measurements)::

    error = max_n max_i |x_i(t_n) − x_ref,i(t_n)| / max_{t ∈ [0, T]} max_i |x_ref,i(t) − x_eq,i|,

the largest position error over the steps (over the particles, by Euclidean
norm), relative to the largest reference displacement over the horizon, sampled
on a fine grid (``x_eq = 0`` for a linear system, the initial positions for a scene).

Examples
--------
>>> import dampstab
>>> result = dampstab.tradeoff((-4.0, -0.4), methods=["verlet", "rk4"], tol=1e-3,
...                            max_steps=512)
>>> rec = result.recommended
>>> bool(rec.stable and rec.verified and rec.measured_error <= 1e-3), result.margin >= 1
(True, True)
>>> all(abs(c.predicted_error - c.measured_error) <= 1e-10 for c in result.candidates)
True
"""

from __future__ import annotations

from dampstab.workprecision._constants import (
    DEFAULT_MAX_REFERENCE_STEPS,
    DEFAULT_MAX_STEPS,
    DEFAULT_RANGE_TARGET,
    DEFAULT_REPEATS,
    MAX_REPEATS,
    PREDICTION_SIZE_LIMIT,
    REFERENCE_FRACTION,
    SCENE_PREDICTION_DENSE_LIMIT,
    STABILITY_SAFETY,
    STEP_COUNT_LIMIT,
    WHOLE_SYSTEM_WORK_LIMIT,
)
from dampstab.workprecision._cost import NEWTON_STAGE_MODEL, WorkModel
from dampstab.workprecision._linear import default_linear_duration
from dampstab.workprecision._linear import matrix_powers_applied as _matrix_powers_applied
from dampstab.workprecision._results import (
    COUNT_KEYS,
    Candidate,
    LinearSystem,
    TradeoffResult,
    pareto_front,
    step_ladder,
)
from dampstab.workprecision._sweep import VERIFY_CHOICES, tradeoff
from dampstab.workprecision._verify import _recommend

__all__ = [
    "COUNT_KEYS",
    "DEFAULT_MAX_REFERENCE_STEPS",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_RANGE_TARGET",
    "DEFAULT_REPEATS",
    "MAX_REPEATS",
    "NEWTON_STAGE_MODEL",
    "PREDICTION_SIZE_LIMIT",
    "REFERENCE_FRACTION",
    "SCENE_PREDICTION_DENSE_LIMIT",
    "STABILITY_SAFETY",
    "STEP_COUNT_LIMIT",
    "VERIFY_CHOICES",
    "WHOLE_SYSTEM_WORK_LIMIT",
    "Candidate",
    "LinearSystem",
    "TradeoffResult",
    "WorkModel",
    "_matrix_powers_applied",
    "_recommend",
    "default_linear_duration",
    "pareto_front",
    "step_ladder",
    "tradeoff",
]
