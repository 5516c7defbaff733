"""The cost model: operations counted per step, weighted by sizes taken from the system.

No clock is read here. A candidate's cost is ``Σ_op counts[op] · weight[op] / dt``
(work per simulated second) with the counts per step of :func:`model_counts` (or
those counted on a run by :class:`OperationCounter`) and the weights of
:class:`WorkModel` (unit weights for the 2×2 system, sizes of the sparse matrices
for a scene).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from dampstab.workprecision._results import COUNT_KEYS

# scipy is imported inside the scene's work model: ``import dampstab.workprecision`` (and a
# linear system's trade-off) loads none of it.

#: Per Newton-solved stage of an implicit method on a non-affine scene, the model's
#: operations: :func:`dampstab.integrators.solve_stage` linearizes the stage at the step's
#: start (an assembly, a factorization, a solve), then Newton refactorizes once and
#: corrects two or three times (a force evaluation and a solve each). Counted on the
#: 10x10 cloth at dt = 0.1 (trapezoidal, HHT, BDF2, Newmark): 2.0-2.1 assemblies and
#: factorizations, 4.7-5.0 solves and 3.8-4.0 evaluations beyond the explicit ones.
NEWTON_STAGE_MODEL: Mapping[str, float] = {
    "force_evaluations": 4.0,
    "jacobian_assemblies": 2.0,
    "factorizations": 2.0,
    "solves": 4.5,
}


@dataclasses.dataclass(frozen=True)
class WorkModel:
    """Weights (flop-like units) of the counted operations.

    Attributes
    ----------
    force_evaluation : float
        One force evaluation: ``nnz(F_x) + n`` on a scene, 1 on the 2×2 system.
    jacobian_assembly : float
        One assembly of ``(F_x, F_v)``: ``2·nnz(F_x)``; 1 on the 2×2 system.
    factorization : float
        One sparse LU of ``M − c_x F_x − c_v F_v``: ``Σ_j nnz(L[:, j])·nnz(U[j, :])``.
    solve : float
        One solve with the factors: ``2·(nnz(L) + nnz(U))``; 1 on the 2×2 system.
    source : str
        Where the sizes come from.
    """

    force_evaluation: float = 1.0
    jacobian_assembly: float = 1.0
    factorization: float = 1.0
    solve: float = 1.0
    source: str = "unit weights (the 2x2 system)"

    def weights(self) -> dict[str, float]:
        """The weight of each of :data:`COUNT_KEYS`."""
        return dict(
            zip(
                COUNT_KEYS,
                (self.force_evaluation, self.jacobian_assembly, self.factorization, self.solve),
                strict=True,
            )
        )

    def per_step(self, counts: Mapping[str, float]) -> float:
        """``Σ counts[op] · weight[op]``: the work of one step."""
        weights = self.weights()
        return float(sum(float(counts.get(key, 0.0)) * weights[key] for key in COUNT_KEYS))


def scene_work_model(problem: Any) -> WorkModel:
    """The weights of a scene, from its Jacobians and one sparse LU at the initial state.

    The Newton matrix ``M − F_x − F_v`` (``c_x = c_v = 1``: its sparsity is that of
    every step's) is factorized once with the ordering the simulator uses
    (``MMD_AT_PLUS_A``); the factorization's flop count is
    ``Σ_j nnz(L[:, j])·nnz(U[j, :])`` and a solve's ``2·(nnz(L) + nnz(U))``.

    Parameters
    ----------
    problem : SceneProblem

    Returns
    -------
    WorkModel
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    q0, u0 = problem.initial_state()
    f_x, f_v = problem.jacobians(q0, u0)
    n = int(problem.size)
    nnz = int(f_x.nnz)
    matrix = sp.csc_matrix(sp.diags(problem.mass) - f_x - f_v)
    source = f"scene: n = {n} free coordinates, nnz(F_x) = {nnz}"
    try:
        lu = spla.splu(matrix, permc_spec="MMD_AT_PLUS_A")
    except RuntimeError:  # singular at c = 1: the fill of a dense factor bounds it
        factorization, solve = float(n) ** 3 / 3.0, 2.0 * float(n) ** 2
        source += ", LU singular at the initial state: dense sizes"
    else:
        lower, upper = lu.L.tocsc(), lu.U.tocsr()
        column_counts = np.diff(lower.indptr).astype(float)
        row_counts = np.diff(upper.indptr).astype(float)
        factorization = float(column_counts @ row_counts)
        solve = 2.0 * float(lower.nnz + upper.nnz)
        source += f", nnz(L) + nnz(U) = {lower.nnz + upper.nnz}"
    return WorkModel(
        force_evaluation=float(nnz + n),
        jacobian_assembly=float(2 * nnz),
        factorization=factorization,
        solve=solve,
        source=source,
    )


def model_counts(integrator: Any, *, affine: bool, steps: int) -> dict[str, float]:
    """Operations per step the model assigns to a method (no run).

    Parameters
    ----------
    integrator : Integrator
    affine : bool
        True for the 2×2 system and for scenes whose forces are all affine: a
        stage is one solve with factors made once per run (amortized over the
        steps); otherwise every solve of the metadata is a Newton stage
        (:data:`NEWTON_STAGE_MODEL`).
    steps : int
        Steps of the run (for the amortized factorization).

    Returns
    -------
    dict
        Counts per step, keys :data:`COUNT_KEYS`.
    """
    evaluations = float(type(integrator).force_evaluations)
    solves = float(type(integrator).linear_solves)
    if solves == 0:
        return {
            "force_evaluations": evaluations,
            "jacobian_assemblies": 0.0,
            "factorizations": 0.0,
            "solves": 0.0,
        }
    if affine:
        once = 1.0 / max(1, steps)
        return {
            "force_evaluations": evaluations,
            "jacobian_assemblies": once,
            "factorizations": once,
            "solves": solves,
        }
    return {
        "force_evaluations": evaluations - 1.0 + solves * NEWTON_STAGE_MODEL["force_evaluations"],
        "jacobian_assemblies": solves * NEWTON_STAGE_MODEL["jacobian_assemblies"],
        "factorizations": solves * NEWTON_STAGE_MODEL["factorizations"],
        "solves": solves * NEWTON_STAGE_MODEL["solves"],
    }


class OperationCounter:
    """Counts a problem's force evaluations, assemblies, factorizations and solves.

    Instruments one problem object in place (its bound methods are shadowed by
    counting wrappers on the instance): ``acceleration`` calls; for a
    :class:`~dampstab.particles.scene.SceneProblem`, Jacobian assemblies that are
    not served from its cache, sparse factorizations made (not reused) and the
    solves with them (one per right-hand side); for other problems, ``solve`` calls.
    """

    def __init__(self, problem: Any) -> None:
        self.tally = dict.fromkeys(COUNT_KEYS, 0)
        if not callable(getattr(problem, "_factorized", None)):
            self.problem: Any = _CountingProblem(problem, self.tally)
            return
        self.problem = problem
        tally = self.tally
        acceleration = problem.acceleration

        def counted_acceleration(x: Any, v: Any) -> Any:
            tally["force_evaluations"] += 1
            return acceleration(x, v)

        jacobians = problem.jacobians

        def counted_jacobians(q: Any, u: Any, *, exact: bool = False) -> Any:
            cached = (
                getattr(problem, "linear", False)
                and not exact
                and getattr(problem, "_jacobian_cache", None) is not None
            )
            if not cached:
                tally["jacobian_assemblies"] += 1
            return jacobians(q, u, exact=exact)

        factorized = problem._factorized

        def counted_factorized(q: Any, u: Any, cx: Any, cv: Any, jac: Any) -> Any:
            key = (float(np.asarray(cx)), float(np.asarray(cv)))
            reused = problem.linear and key in getattr(problem, "_factor_cache", {})
            if problem.size and not reused:
                tally["factorizations"] += 1
            solve = factorized(q, u, cx, cv, jac)

            def counted_solve(rhs: Any) -> Any:
                tally["solves"] += 1 if np.ndim(rhs) < 2 else int(np.shape(rhs)[1])
                return solve(rhs)

            return counted_solve

        problem.acceleration = counted_acceleration
        problem.jacobians = counted_jacobians
        problem._factorized = counted_factorized

    def per_step(self, steps: int) -> dict[str, float]:
        """The counts so far divided by ``steps``."""
        return {key: self.tally[key] / max(1, steps) for key in COUNT_KEYS}


class _CountingProblem:
    """A problem's ``acceleration`` and ``solve`` counted; everything else passed through."""

    def __init__(self, inner: Any, tally: dict[str, int]) -> None:
        self._inner = inner
        self._tally = tally

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def acceleration(self, x: Any, v: Any) -> Any:
        self._tally["force_evaluations"] += 1
        return self._inner.acceleration(x, v)

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any:
        self._tally["solves"] += 1
        return self._inner.solve(x, v, cx, cv, rhs)
