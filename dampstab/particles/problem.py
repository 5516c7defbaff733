"""The integrator-facing problem of a scene: :class:`SceneProblem`.

:meth:`Scene.problem <dampstab.particles.Scene.problem>` returns it: the
second-order problem ``M q'' = F(q, u)`` over the scene's free (unpinned) degrees
of freedom, in the protocol the integrators of :data:`dampstab.integrators.METHODS`
step -- forces, Jacobians, and the sparse solves of the implicit stages.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError
from dampstab.particles import _assembly
from dampstab.particles.forces import force_type

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = ["SceneProblem"]

FloatArray = NDArray[np.float64]


class SceneProblem:
    """The second-order problem ``M q'' = F(q, u)`` over a scene's free degrees of freedom.

    Implements the integrators' problem protocol with flat vectors ``q``, ``u``
    of shape (n_free,): the pinned coordinates are held at their initial
    positions with zero velocity.

    Parameters
    ----------
    scene : Scene

    Attributes
    ----------
    linear : bool
        True if every force is affine: the Jacobians are constant, one Newton
        iteration is exact, and factorizations are reused between solves.
    size : int
        Number of free coordinates.
    mass : ndarray, shape (size,)
        Mass of each free coordinate.

    Notes
    -----
    ``acceleration(q, u) = M⁻¹ F`` restricted to the free coordinates, and
    ``solve(q, u, cx, cv, rhs)`` returns ``y`` with
    ``(I − cx A_x − cv A_v) y = rhs`` for ``A_x = M⁻¹ F_x``, ``A_v = M⁻¹ F_v``,
    computed as the sparse solve ``(M − cx F_x − cv F_v) y = M rhs`` (LU by
    :func:`scipy.sparse.linalg.splu`). The matrices are the scene's
    :meth:`Scene.solver_jacobians`.

    Examples
    --------
    >>> import numpy as np
    >>> from dampstab.particles import Scene
    >>> from dampstab.particles.forces import Springs
    >>> x = np.array([[0.0], [1.0], [2.0]])
    >>> p = Scene(x, 2.0, [Springs.at_rest(x, [[0, 1], [1, 2]], k=4.0)], fixed=[0, 2]).problem()
    >>> q0, u0 = p.initial_state()
    >>> p.acceleration(q0 + 0.1, u0)
    array([-0.4])
    >>> p.solve(q0, u0, 0.25, 0.0, np.array([1.0]))  # (1 + 0.25·8/2) y = 1
    array([0.5])
    """

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.free_dofs = scene.free_dofs
        self.mass = scene.mass_vector[self.free_dofs]
        self.size = int(self.free_dofs.size)
        self.linear = scene.linear
        self._all_free = self.size == scene.positions.size
        self._x_full = scene.positions.ravel().copy()
        self._v_full = scene.velocities.ravel().copy()
        self._factor_cache: dict[tuple[float, float], Any] = {}
        self._jacobian_cache: tuple[sp.csr_matrix, sp.csr_matrix] | None = None

    # -- conversions --------------------------------------------------------------------

    def initial_state(self) -> tuple[FloatArray, FloatArray]:
        """The scene's initial ``(q, u)``, each of shape (size,)."""
        return self.to_free(self.scene.positions), self.to_free(self.scene.velocities)

    def to_free(self, full: ArrayLike) -> FloatArray:
        """Free coordinates of an (n, d) array (or of a flat (n·d,) one)."""
        return np.asarray(full, dtype=float).reshape(-1)[self.free_dofs].copy()

    def positions(self, q: ArrayLike) -> FloatArray:
        """Full (n, d) positions: ``q`` in the free coordinates, pinned ones at rest."""
        out = self._x_full.copy()
        out[self.free_dofs] = q
        return out.reshape(self.scene.positions.shape)

    def velocities(self, u: ArrayLike) -> FloatArray:
        """Full (n, d) velocities: ``u`` in the free coordinates, zero on pinned ones."""
        out = np.zeros_like(self._v_full)
        out[self.free_dofs] = u
        return out.reshape(self.scene.positions.shape)

    # -- the protocol -------------------------------------------------------------------

    def forces(self, q: ArrayLike, u: ArrayLike) -> FloatArray:
        """Forces on the free coordinates, shape (size,)."""
        full = self.scene._forces_at(self.positions(q), self.velocities(u))
        return full.reshape(-1)[self.free_dofs]

    def acceleration(self, q: ArrayLike, u: ArrayLike) -> FloatArray:
        """``M⁻¹ F(q, u)`` over the free coordinates, shape (size,)."""
        return self.forces(q, u) / self.mass

    def restrict(self, matrix: sp.spmatrix) -> sp.csr_matrix:
        """The free-free block of an (n·d, n·d) matrix."""
        matrix = _assembly.as_csr(matrix)  # (what scipy knows of a CSR matrix kept)
        full = self.scene.positions.size
        if matrix.shape != (full, full):
            raise InvalidParameterError(
                f"restrict needs an ({full}, {full}) matrix (n·d rows and columns), "
                f"got shape {matrix.shape}"
            )
        if self._all_free:
            return matrix
        return sp.csr_matrix(matrix[self.free_dofs][:, self.free_dofs])

    def jacobians(
        self, q: ArrayLike, u: ArrayLike, *, exact: bool = False
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``(F_x, F_v)`` over the free coordinates (the solver's unless ``exact``)."""
        if self.linear and not exact and self._jacobian_cache is not None:
            return self._jacobian_cache
        x, v = self.positions(q), self.velocities(u)
        f_x, f_v = self.scene._jacobians_at(x, v, solver=not exact)
        result = (self.restrict(f_x), self.restrict(f_v))
        if self.linear and not exact:
            self._jacobian_cache = result
        return result

    def system_matrix(self, q: ArrayLike, u: ArrayLike, cx: float, cv: float) -> sp.csc_matrix:
        """``M − cx F_x − cv F_v`` over the free coordinates (CSC)."""
        f_x, f_v = self.jacobians(q, u)
        return sp.csc_matrix(sp.diags(self.mass) - float(cx) * f_x - float(cv) * f_v)

    def solve(self, q: ArrayLike, u: ArrayLike, cx: float, cv: float, rhs: ArrayLike) -> FloatArray:
        """``y`` with ``(I − cx M⁻¹F_x − cv M⁻¹F_v) y = rhs``.

        ``rhs`` has shape (size,) or (size, k).

        Raises
        ------
        InvalidParameterError
            If ``rhs`` does not have ``size`` rows, or the matrix is singular (e.g. a
            free body with ``cx = cv = 0`` is not singular, but a step that exactly hits
            an eigenvalue is).
        """
        rhs = self._checked_rhs(rhs)  # before factorizing: a wrong shape costs nothing
        return self.factorization(q, u, cx, cv)(rhs)

    def _checked_rhs(self, rhs: ArrayLike) -> FloatArray:
        rhs = np.asarray(rhs, dtype=float)
        if rhs.shape[:1] != (self.size,):
            raise InvalidParameterError(f"rhs must have {self.size} rows, got shape {rhs.shape}")
        return rhs

    def factorization(
        self, q: ArrayLike, u: ArrayLike, cx: float, cv: float
    ) -> Callable[[ArrayLike], FloatArray]:
        """The solve of :meth:`solve` with its matrix factorized once at ``(q, u)``.

        Returns a function ``rhs ↦ y``, so that an implicit stage's Newton iteration
        (:func:`dampstab.integrators.solve_stage`) can reuse one sparse LU factorization
        over several iterations instead of assembling and factorizing at each.

        Raises
        ------
        InvalidParameterError
            If the matrix is singular.
        """
        return self._factorized(q, u, cx, cv, None)

    def linearization(
        self, q: ArrayLike, u: ArrayLike, cx: float, cv: float
    ) -> tuple[Callable[[ArrayLike, ArrayLike], FloatArray], Callable[[ArrayLike], FloatArray]]:
        """The implicit stage linearized at ``(q, u)``, from one assembly of the Jacobians.

        Returns ``(product, solve)``: ``product(dq, du) = M⁻¹(F_x dq + F_v du)`` and
        ``solve`` as :meth:`factorization` returns it, both with the solver's Jacobians
        at ``(q, u)``. :func:`dampstab.integrators.solve_stage` starts Newton from the
        step linearized at its starting state with them.

        Raises
        ------
        InvalidParameterError
            If the matrix is singular.
        """
        jacobians = self.jacobians(q, u)
        f_x, f_v = jacobians

        def product(dq: ArrayLike, du: ArrayLike) -> FloatArray:
            dq, du = np.asarray(dq, dtype=float), np.asarray(du, dtype=float)
            if not self.size:
                return np.zeros(0)
            return (f_x @ dq + f_v @ du) / self.mass

        return product, self._factorized(q, u, cx, cv, jacobians)

    def stage_rejection(
        self,
        start: tuple[ArrayLike, ArrayLike],
        linearized: tuple[ArrayLike, ArrayLike],
        root: tuple[ArrayLike, ArrayLike],
    ) -> str | None:
        """Why the root of an implicit stage is not the continuation of its linearized step.

        Each argument is a free-coordinate state ``(q, u)``: the step's start, the
        stage linearized there, and the root Newton converged to. A spring with a rest
        length whose direction at the root points against (a negative dot product) its
        direction at the start or in the linearized stage has been passed through
        itself, or turned by more than 90° within one step: the root is another branch
        of the step equations (in 1-D a reversed spring pulls ``k L`` the other way, and
        such roots exist at every large step), not the motion. Zero-rest-length springs
        are affine and have no orientation to lose.

        Returns
        -------
        str or None
            A sentence naming the first such spring, or None if there is none.
        """
        against_start = self.reversed_spring(start[0], root[0])
        if against_start is not None:
            return f"{against_start} at the start of the step"
        against_linear = self.reversed_spring(linearized[0], root[0])
        if against_linear is not None:
            return f"{against_linear} in the linearized step"
        return None

    def reversed_spring(self, q_from: ArrayLike, q_to: ArrayLike) -> str | None:
        """The first spring with a rest length reversed from ``q_from`` to ``q_to``, or None.

        A negative dot product of the spring's vector at the two free-coordinate
        positions: passed through zero length, or turned by more than 90°. Returns a
        sentence naming it (to be completed by where ``q_from`` is), or None.
        """
        springs = force_type("springs")
        x_from, x_to = self.positions(q_from), self.positions(q_to)
        for term in self.scene.force_terms:
            if not isinstance(term, springs) or not term.pairs.size:
                continue
            i, j = term.pairs[:, 0], term.pairs[:, 1]
            d_from, d_to = x_from[j] - x_from[i], x_to[j] - x_to[i]
            against = np.einsum("mk,mk->m", d_from, d_to) < 0
            reversed_ = against & (np.broadcast_to(np.asarray(term.rest_length), against.shape) > 0)
            if reversed_.any():
                s = int(np.flatnonzero(reversed_)[0])
                return (
                    f"spring {s} of {term.name!r} (particles {int(i[s])}, {int(j[s])}, length "
                    f"{np.linalg.norm(d_to[s]):.3g}) points against its direction"
                )
        return None

    def _factorized(
        self,
        q: ArrayLike,
        u: ArrayLike,
        cx: float,
        cv: float,
        jacobians: tuple[sp.csr_matrix, sp.csr_matrix] | None,
    ) -> Callable[[ArrayLike], FloatArray]:
        """:meth:`factorization`, with the Jacobians at ``(q, u)`` when already assembled."""
        factor = None
        if self.size:
            cx_f, cv_f = float(np.asarray(cx)), float(np.asarray(cv))
            key = (cx_f, cv_f)
            factor = self._factor_cache.get(key) if self.linear else None
            if factor is None:
                if jacobians is None:
                    matrix = self.system_matrix(q, u, cx_f, cv_f)
                else:
                    f_x, f_v = jacobians
                    matrix = sp.csc_matrix(sp.diags(self.mass) - cx_f * f_x - cv_f * f_v)
                try:
                    # The matrix is structurally symmetric (every force couples i and j
                    # both ways), so a minimum-degree ordering of A^T + A fits it: 1.3x
                    # faster steps than splu's default COLAMD on a 40x40 cloth and an SPH
                    # block.
                    factor = spla.splu(matrix, permc_spec="MMD_AT_PLUS_A")
                except RuntimeError as exc:  # "Factor is exactly singular"
                    raise InvalidParameterError(
                        f"the implicit system matrix M - {cx_f:g} F_x - {cv_f:g} F_v is singular"
                    ) from exc
                if self.linear:
                    if len(self._factor_cache) >= 4:
                        self._factor_cache.pop(next(iter(self._factor_cache)))
                    self._factor_cache[key] = factor

        def solve(rhs: ArrayLike) -> FloatArray:
            rhs = self._checked_rhs(rhs)
            if factor is None:
                return rhs.copy()
            scaled = rhs * (self.mass if rhs.ndim == 1 else self.mass[:, None])
            return factor.solve(scaled)

        return solve
