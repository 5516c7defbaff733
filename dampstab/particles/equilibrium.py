"""The static equilibrium of a scene, ``F(x*, 0) = 0``: the state the analysis linearizes
about with ``about="rest"`` (:func:`dampstab.particles.analysis.analyze_scene`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = ["static_equilibrium"]

FloatArray = NDArray[np.float64]


def static_equilibrium(
    scene: Scene, x: ArrayLike | None = None, *, rtol: float = 1e-10, max_iterations: int = 200
) -> FloatArray:
    """Positions where the scene is at rest: ``F(x*, 0) = 0`` on the free coordinates.

    Levenberg-Marquardt iterations ``(K + μ M) δ = F`` with the exact stiffness
    ``K = −F_x``: Newton's method as ``μ → 0``, and still defined where ``K``
    is singular or indefinite -- e.g. a straight chain under gravity, whose
    transverse stiffness is zero until it sags. ``μ`` shrinks tenfold after a
    step that reduces ``|F|`` and grows tenfold otherwise.

    Parameters
    ----------
    scene : Scene
    x : array_like, shape (n, d), optional
        Starting positions (the initial ones by default).
    rtol : float, optional
        Converged when ``|F| ≤ rtol · Σ_terms |F_term|`` (the forces balance
        to that fraction of their size), or ``|F| = 0``.
    max_iterations : int, optional

    Returns
    -------
    ndarray, shape (n, d)

    Raises
    ------
    InvalidParameterError
        If no equilibrium is found (e.g. a free body under gravity).
    """
    problem = scene.problem()
    xs, _ = scene._state(x, None)
    q = problem.to_free(xs)
    u = np.zeros(problem.size)
    if problem.size == 0:
        return xs.copy()
    mass = sp.diags(problem.mass)

    def residual(q_: FloatArray) -> tuple[FloatArray, float]:
        full = problem.positions(q_)
        zero = np.zeros_like(full)
        parts = [
            term.evaluate(full, zero, scene.masses).reshape(-1)[problem.free_dofs]
            for term in scene.force_terms
        ]
        total = np.sum(parts, axis=0) if parts else np.zeros(problem.size)
        return total, float(sum(np.linalg.norm(p) for p in parts))

    force, magnitude = residual(q)
    norm = float(np.linalg.norm(force))
    f_x, _ = problem.jacobians(q, u, exact=True)
    mu = 1e-3 * float(abs(f_x).max() / problem.mass.max()) if f_x.nnz else 1.0
    mu = mu or 1.0
    for _ in range(max_iterations):
        if norm <= rtol * magnitude or norm == 0:
            return problem.positions(q)
        try:
            step = spla.splu(sp.csc_matrix(-f_x + mu * mass)).solve(force)
        except RuntimeError:
            mu *= 10.0
            continue
        trial = q + step
        trial_force, trial_magnitude = residual(trial)
        trial_norm = float(np.linalg.norm(trial_force))
        if np.isfinite(trial_norm) and trial_norm < norm:
            q, force, magnitude, norm = trial, trial_force, trial_magnitude, trial_norm
            f_x, _ = problem.jacobians(q, u, exact=True)
            mu *= 0.1
        else:
            mu *= 10.0
    raise InvalidParameterError(
        f"no static equilibrium found in {max_iterations} iterations (|F| = {norm:.3g}): "
        "the scene may have none, e.g. a free body under gravity"
    )
