"""Scenes: prediction from the linearization at the initial state, reference and verification runs.

The prediction is exact for an affine scene (up to round-off):

* **modal damping** (``K̃``, ``C̃`` commute): one orthonormal basis diagonalizes both, every
  method decouples into 2×2 systems ``(a_x, a_v)``, each predicted by ``Gⁿ`` against
  ``e^{At}`` about its equilibrium;
* **non-modal damping**: the whole system. The displacement ``d = q − q0`` obeys
  ``d'' = b + A_x d + A_v d'`` (``b = a(q0, u0) − A_v u0``), made homogeneous by one more
  coordinate ``y ≡ 1`` (``y'' = 0``, forcing ``b y``) that every consistent method keeps
  at 1; the method's amplification matrix ``G`` of that dense system (its own step
  applied to the unit states, :func:`dampstab.particles._whole_system.amplification_matrix`)
  and the exact ``E = expm(J dt)`` of the first-order matrix ``J`` (no diagonalization:
  defective cases, such as the ``y`` block itself, need no fallback) are applied step
  by step to the starting state.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab import integrators, regimes
from dampstab._validation import DampstabError
from dampstab.workprecision._constants import (
    DEFAULT_RANGE_TARGET,
    MODAL_RTOL,
    PREDICTION_SIZE_LIMIT,
    REFERENCE_FRACTION,
    SCALE_SAMPLES,
    SCENE_PREDICTION_DENSE_LIMIT,
    STABILITY_SAFETY,
    WHOLE_SYSTEM_WORK_LIMIT,
)
from dampstab.workprecision._cost import OperationCounter, model_counts, scene_work_model
from dampstab.workprecision._linear import (
    Run,
    lifted_initial_state,
    matrix_powers_applied,
    relative_error,
    time_runs,
)
from dampstab.workprecision._results import OK

# Inside functions, as the exceptions to imports at the top: scipy.linalg, which
# ``import dampstab.workprecision`` (and a linear system's trade-off) does not load, and the
# particle package (the scene is a Scene only here).

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

FloatArray = NDArray[np.float64]

#: Steps marched at once by the whole-system prediction (bounds its memory).
_CHUNK = 256


class SceneCase:
    """Prediction (from the linearization) and measurement of a scene."""

    kind = "scene"

    def __init__(self, scene: Scene, duration: float) -> None:
        self.scene = scene
        self.duration = duration
        self.problem = scene.problem()
        self.q0, self.u0 = self.problem.initial_state()
        self.dimension = scene.dimension
        self.notes: list[str] = []
        self.reference = "not computed"
        self.reference_error = math.nan
        self._reference_q: FloatArray | None = None  # (M + 1, n_free) on the grid T/M
        self._reference_intervals = 0
        self._scale = math.nan
        self._stable_steps: dict[tuple[str, tuple[tuple[str, float], ...]], float] = {}
        self._linear_scale: float | None = None
        self._exact_steps: dict[float, FloatArray] = {}
        self._modal_exact_cache: dict[tuple[float, int], FloatArray] = {}
        self.work_model = scene_work_model(self.problem)
        self.affine = bool(self.problem.linear)
        #: (method, steps) -> each mode's share of the predicted error (modal prediction)
        self.mode_errors: dict[tuple[str, int], FloatArray] = {}
        self._build_modes()

    # -- the linearization about the initial state -----------------------------------------

    def _build_modes(self) -> None:
        size = self.problem.size
        self.mode_a_x = np.zeros(0)
        self.mode_a_v = np.zeros(0)
        self.prediction = "none"
        if not 0 < size <= SCENE_PREDICTION_DENSE_LIMIT:
            if size:
                self.notes.append(
                    f"no prediction: {size} free coordinates exceed "
                    f"{SCENE_PREDICTION_DENSE_LIMIT} (predicted_error is nan; the automatic "
                    "candidates are each method's three coarsest stable steps, all run)"
                )
            self.state_entries = 0
            return
        f_x, f_v = self.problem.jacobians(self.q0, self.u0, exact=True)
        f_x, f_v = f_x.toarray(), f_v.toarray()
        mass = self.problem.mass
        sqrt_mass = np.sqrt(mass)
        stiffness = -(f_x / sqrt_mass[:, None]) / sqrt_mass[None, :]
        damping = -(f_v / sqrt_mass[:, None]) / sqrt_mass[None, :]
        symmetric = np.allclose(
            stiffness, stiffness.T, rtol=0, atol=1e-12 * _norm(stiffness)
        ) and np.allclose(damping, damping.T, rtol=0, atol=1e-12 * _norm(damping))
        stiffness_s = 0.5 * (stiffness + stiffness.T)
        damping_s = 0.5 * (damping + damping.T)
        basis, modal = _modal_basis(stiffness_s, damping_s)
        omega2 = np.einsum("ij,ij->j", basis, stiffness_s @ basis)
        rates = np.einsum("ij,ij->j", basis, damping_s @ basis)
        scale_k = float(np.max(np.abs(omega2))) if omega2.size else 0.0
        scale_c = float(np.max(np.abs(rates))) if rates.size else 0.0
        omega2[np.abs(omega2) <= 1e-10 * scale_k] = 0.0
        rates[np.abs(rates) <= 1e-10 * scale_c] = 0.0
        self.mode_a_x = -omega2
        self.mode_a_v = -rates
        a0 = self.problem.acceleration(self.q0, self.u0)
        if modal and symmetric:
            self.prediction = "modal"
            self.state_entries = int(size)
            self._shapes = basis / sqrt_mass[:, None]  # physical shapes: q = M^{-1/2} φ ξ
            project = basis.T * sqrt_mass[None, :]  # ξ = Φᵀ M^{1/2} y
            eta0 = project @ self.u0
            forcing = project @ a0 - self.mode_a_v * eta0
            with np.errstate(divide="ignore", invalid="ignore"):
                offset = np.where(
                    self.mode_a_x != 0,
                    forcing / np.where(self.mode_a_x != 0, self.mode_a_x, 1.0),
                    0.0,
                )
            # ζ = ξ − ξ_eq with ξ(0) = 0 (displacements are measured from q0), ξ_eq = −b/a_x
            self._zeta0 = offset
            self._eta0 = eta0
            largest = float(np.max(np.abs(forcing))) if forcing.size else 0.0
            forced_free = (self.mode_a_x == 0) & (np.abs(forcing) > 1e-12 * (largest or 1.0))
            if np.any(forced_free):
                # their drift is exact for every consistent method of order >= 2 only in
                # the limit; the whole system keeps it
                self.prediction = "whole system"
            else:
                return
        self.prediction = "whole system"
        n1 = size + 1
        a_x = np.zeros((n1, n1))
        a_v = np.zeros((n1, n1))
        a_x[:size, :size] = f_x / mass[:, None]
        a_v[:size, :size] = f_v / mass[:, None]
        a_x[:size, size] = a0 - a_v[:size, :size] @ self.u0  # the constant force, times y ≡ 1
        self._dense = (a_x, a_v)
        self._d0 = np.zeros(n1)
        self._d0[size] = 1.0
        self._w0 = np.zeros(n1)
        self._w0[:size] = self.u0
        self._first_order = np.block([[np.zeros((n1, n1)), np.eye(n1)], [a_x, a_v]])
        self.state_entries = int(n1)

    def _particle_norms(self, dq: FloatArray) -> FloatArray:
        """Euclidean norm per free particle of free-coordinate vectors (..., n_free)."""
        shape = dq.shape[:-1] + (-1, self.dimension)
        return np.sqrt(np.sum(np.reshape(dq, shape) ** 2, axis=-1))

    # -- stability -------------------------------------------------------------------------

    def prepare_stability(self, params_by_method: Mapping[str, Mapping[str, float]]) -> None:
        """Largest stable steps of every registry method from one scene analysis.

        ``scene.analyze().stable_step`` is never above the whole system's limit.
        ``params_by_method`` gives the swept methods' parameters; the
        others (reference candidates) use defaults.
        """
        methods = {name: dict(params_by_method.get(name, {})) for name in integrators.METHODS}
        analysis = self.scene.analyze(methods=methods)
        for name, params in methods.items():
            key = (name, tuple(sorted(params.items())))
            self._stable_steps[key] = float(analysis.stable_step[name])

    def max_stable_step(self, method: str, params: Mapping[str, float]) -> float:
        key = (method, tuple(sorted(params.items())))
        if key not in self._stable_steps:
            self._stable_steps[key] = float(self.scene.stable_step(method, **params))
        return self._stable_steps[key]

    def stable(
        self, method: str, params: Mapping[str, float], dts: FloatArray
    ) -> NDArray[np.bool_]:
        """``dt`` below the scene's stable step (the whole system's, or a proven bound).

        ``scene.analyze().stable_step`` is never above the whole system's limit, so no
        per-mode check is needed on top (and for non-modal damping the modes would not
        decide it).
        """
        dts = np.asarray(dts, dtype=float)
        limit = self.max_stable_step(method, params)
        return dts < limit if math.isfinite(limit) else np.ones(dts.shape, dtype=bool)

    def model_counts(self, integrator: Any, steps: int) -> dict[str, float]:
        return model_counts(integrator, affine=self.affine, steps=steps)

    # -- prediction -------------------------------------------------------------------------

    def prediction_fits(self, integrator: Any, steps: int) -> bool:
        """Whether a prediction of ``steps`` steps stays within the stated size limits."""
        k = int(integrator.state_size)
        if self.prediction == "whole system":
            return steps * float(k * self.state_entries) ** 2 <= WHOLE_SYSTEM_WORK_LIMIT
        return (steps + 1) * self.state_entries * k <= PREDICTION_SIZE_LIMIT

    def predict(
        self, method: str, integrator: Any, params: Mapping[str, float], dt: float, steps: int
    ) -> float:
        if self.prediction == "modal":
            return self._predict_modal(method, integrator, params, dt, steps)
        if self.prediction == "whole system":
            return self._predict_whole(integrator, dt, steps)
        return math.nan

    def _predict_modal(
        self, method: str, integrator: Any, params: Mapping[str, float], dt: float, steps: int
    ) -> float:
        a_x, a_v = self.mode_a_x, self.mode_a_v
        g = np.asarray(integrators.amplification_matrix(method, dt, a_x, a_v, **params), float)
        oscillator = integrators.LinearOscillator(a_x, a_v)
        state = integrator.start(oscillator, self._zeta0.copy(), self._eta0.copy(), dt)
        z0 = np.stack(
            [np.broadcast_to(np.asarray(s, dtype=float), a_x.shape) for s in state], axis=-1
        )
        _, selector = lifted_initial_state(
            integrator, integrators.LinearOscillator(-1.0, 0.0), 1.0, 0.0, dt
        )
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            z = matrix_powers_applied(g, z0, steps)  # (N+1, m, k)
            modal_numeric = z @ selector
            modal_error = modal_numeric - self._modal_exact(dt, steps)  # (N+1, m)
            error = modal_error @ self._shapes.T  # (N+1, n_free)
            worst = self._particle_norms(error)
            # mode j alone: max_n |e_jn| · max_i ‖s_j on particle i‖; the sum bounds the total
            reach = np.max(self._particle_norms(self._shapes.T), axis=-1)  # (m,)
            per_mode = np.max(np.abs(modal_error), axis=0) * reach
        scale = self._linearized_scale()
        if not scale > 0 or not math.isfinite(scale):
            self.mode_errors[(method, steps)] = np.full(a_x.shape, math.nan)
            return math.nan
        with np.errstate(over="ignore", invalid="ignore"):
            self.mode_errors[(method, steps)] = np.where(
                np.isfinite(per_mode), per_mode / scale, math.inf
            )
        return relative_error(worst, scale)

    def _modal_exact(self, dt: float, steps: int) -> FloatArray:
        """Exact modal coordinates ``ζ(n·dt)``, n = 0..steps, shape (steps + 1, m).

        Powers of the one-step propagator ``e^{A dt}`` of each mode
        (:func:`dampstab.propagator`), applied like ``Gⁿ``: shared by every method
        at this step (the last few are cached).
        """
        key = (dt, steps)
        if key not in self._modal_exact_cache:
            if len(self._modal_exact_cache) >= 4:
                self._modal_exact_cache.pop(next(iter(self._modal_exact_cache)))
            with np.errstate(over="ignore", invalid="ignore", under="ignore"):
                one = np.asarray(regimes.propagator(self.mode_a_x, self.mode_a_v, dt), float)
                z0 = np.stack([self._zeta0, self._eta0], axis=-1)
                self._modal_exact_cache[key] = matrix_powers_applied(one, z0, steps)[..., 0]
        return self._modal_exact_cache[key]

    def _exact_step(self, dt: float) -> FloatArray:
        import scipy.linalg

        if dt not in self._exact_steps:
            if len(self._exact_steps) >= 16:
                self._exact_steps.pop(next(iter(self._exact_steps)))
            self._exact_steps[dt] = scipy.linalg.expm(self._first_order * dt)
        return self._exact_steps[dt]

    def _predict_whole(self, integrator: Any, dt: float, steps: int) -> float:
        # particles (scipy): kept off a linear system's tradeoff, which imports this module
        from dampstab.particles._whole_system import DenseLinearization, amplification_matrix

        a_x, a_v = self._dense
        n1 = a_x.shape[0]
        size = n1 - 1
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            state = integrator.start(
                DenseLinearization(a_x, a_v), self._d0.copy(), self._w0.copy(), dt
            )
            k = len(state)
            z = np.concatenate([np.asarray(s, dtype=float).reshape(n1) for s in state])
            g = amplification_matrix(integrator, a_x, a_v, dt)
            e = np.concatenate([self._d0, self._w0])
            exact_step = self._exact_step(dt)
            worst = 0.0
            done = 0
            numeric_positions = np.asarray(
                integrator.unpack(tuple(z[c * n1 : (c + 1) * n1] for c in range(k)))[0]
            )[:size]
            exact_positions = e[:size]
            worst = float(np.max(self._particle_norms(numeric_positions - exact_positions)))
            while done < steps:
                chunk = min(_CHUNK, steps - done)
                zs = np.empty((chunk, k * n1))
                es = np.empty((chunk, 2 * n1))
                for j in range(chunk):
                    z = g @ z
                    e = exact_step @ e
                    zs[j], es[j] = z, e
                components = tuple(zs[:, c * n1 : (c + 1) * n1] for c in range(k))
                x_numeric = np.asarray(integrator.unpack(components)[0])[:, :size]
                difference = self._particle_norms(x_numeric - es[:, :size])
                if not np.isfinite(difference).all():
                    return math.inf
                worst = max(worst, float(np.max(difference)))
                done += chunk
        scale = self._linearized_scale()
        if not scale > 0 or not math.isfinite(scale):
            return math.nan
        return worst / scale

    def _linearized_scale(self) -> float:
        """Largest displacement of the linearized exact solution over [0, T] (fine grid)."""
        if self._linear_scale is not None:
            return self._linear_scale
        largest = 0.0
        if self.prediction == "modal":
            modal = self._modal_exact(self.duration / SCALE_SAMPLES, SCALE_SAMPLES)
            with np.errstate(over="ignore", invalid="ignore"):
                for chunk in np.array_split(modal, max(1, modal.size // 2_000_000)):
                    displacement = (chunk - self._zeta0) @ self._shapes.T
                    largest = max(largest, float(np.max(self._particle_norms(displacement))))
        else:
            import scipy.linalg

            size = self._d0.size - 1
            fine = scipy.linalg.expm(self._first_order * (self.duration / SCALE_SAMPLES))
            e = np.concatenate([self._d0, self._w0])
            with np.errstate(over="ignore", invalid="ignore"):
                for _ in range(SCALE_SAMPLES):
                    e = fine @ e
                    largest = max(largest, float(np.max(self._particle_norms(e[:size]))))
        self._linear_scale = largest if math.isfinite(largest) else math.inf
        return self._linear_scale

    # -- the reference run -----------------------------------------------------------------

    def build_reference(
        self,
        counts: Sequence[int],
        params_by_method: Mapping[str, Any],
        target: float | None,
        max_reference_steps: int,
    ) -> None:
        """The converged fine-step reference on a grid that contains every ``counts``' steps.

        The highest-order method stable at the reference step runs at ``2^p`` times the
        least common multiple of the counts, ``p ≥ 0`` the smallest whose *predicted*
        error is below ``REFERENCE_FRACTION`` of the target (no trial runs); the run at
        half that many steps gives the Richardson estimate ``max|x_h − x_2h|/(2^order − 1)``
        of its error (``reference_error``), and ``p`` grows while the estimate misses
        (the scene is not affine), up to ``max_reference_steps``. The candidates are
        measured against the finer run itself.
        """
        if not counts:
            return
        grid = math.lcm(*counts)
        best_method, best_params, best_order = None, {}, -1
        finest = self.duration / grid
        for name in integrators.METHODS:
            params = dict(params_by_method.get(name, {}))
            integrator = integrators.get(name, **params)
            order = int(integrator.order)  # Newmark's depends on γ
            if order <= best_order:
                continue
            limit = self.max_stable_step(name, params)
            if limit * STABILITY_SAFETY > finest:
                best_method, best_params, best_order = name, params, order
        if best_method is None:
            self.notes.append("no method is stable at the reference steps: no reference run")
            return
        integrator = integrators.get(best_method, **best_params)
        wanted = REFERENCE_FRACTION * (DEFAULT_RANGE_TARGET if target is None else target)
        refine = 1
        while 2 * grid * refine <= max_reference_steps and self.prediction_fits(
            integrator, grid * refine
        ):
            key = (best_method, grid * refine)
            kept = self.mode_errors.get(key)
            predicted = self.predict(
                best_method, integrator, best_params, self.duration / (grid * refine), grid * refine
            )
            if kept is None:
                self.mode_errors.pop(key, None)  # not a candidate's
            else:
                self.mode_errors[key] = kept
            # one level of room (2^order) for the non-linear part the prediction misses,
            # so that one Richardson pair usually suffices
            if not predicted > wanted / 2.0**best_order:  # met, or no prediction (nan)
                break
            refine *= 2
        previous: FloatArray | None = None
        while True:
            steps = grid * refine
            # recorded as finely as SCALE_SAMPLES asks (the error's denominator is the
            # largest displacement over [0, T]), on a grid that contains the candidates'
            intervals = grid
            while intervals < SCALE_SAMPLES and steps % (2 * intervals) == 0:
                intervals *= 2
            # the run at half the steps, compared at its own step times (every other one);
            # the previous level's run when it recorded every step
            half = steps // 2
            if previous is not None and previous.shape[0] == half + 1:
                coarse = previous
            else:
                coarse = self._reference_run(integrator, half, half)
            fine = self._reference_run(integrator, intervals, steps)
            previous = fine
            stride = intervals // half if intervals >= half else 0
            scale = self._displacement_scale(fine)
            if stride and steps % 2 == 0:
                estimate = self._richardson(fine[::stride], coarse, best_order, scale)
            else:
                estimate = math.inf
            if estimate <= wanted or 2 * steps > max_reference_steps:
                break
            refine *= 2
        self._reference_q = fine[:: intervals // grid]
        self._reference_intervals = grid
        self._scale = scale
        self.reference = f"{best_method} at dt = {self.duration / steps:.6g}"
        self.reference_error = estimate
        if not estimate <= wanted:
            self.notes.append(
                f"the reference run is not converged to {wanted:.3g} (estimated error "
                f"{estimate:.3g} after {steps} steps); raise max_reference_steps"
            )

    def covers(self, steps: int) -> bool:
        """Whether the reference visits every step time of a ``steps``-step candidate."""
        return self._reference_q is not None and self._reference_intervals % steps == 0

    def _reference_run(self, integrator: Any, intervals: int, steps: int) -> FloatArray:
        """q at ``intervals + 1`` equally spaced times of a run of ``steps`` steps."""
        _, q, _ = march_scene(
            integrator,
            self.problem,
            self.q0,
            self.u0,
            self.duration / steps,
            steps,
            every=steps // intervals,
        )
        return q

    def _displacement_scale(self, q: FloatArray) -> float:
        with np.errstate(invalid="ignore", over="ignore"):
            displacement = self._particle_norms(q - self.q0)
        largest = float(np.max(displacement)) if displacement.size else 0.0
        return largest if math.isfinite(largest) else math.nan

    def _richardson(self, fine: FloatArray, coarse: FloatArray, order: int, scale: float) -> float:
        """``max|x_h − x_2h| / (2^p − 1)``, relative: the estimated error of ``x_h``."""
        if not scale > 0:
            return math.inf
        with np.errstate(invalid="ignore", over="ignore"):
            difference = self._particle_norms(fine - coarse)
        return relative_error(difference, scale) / (2.0**order - 1.0)

    # -- measurement -----------------------------------------------------------------------

    def error(self, q_numeric: FloatArray, dt: float, steps: int) -> float:
        if self._reference_q is None:
            return math.nan
        stride, remainder = divmod(self._reference_intervals, steps)
        if remainder or self._reference_q.shape[0] != self._reference_intervals + 1:
            raise AssertionError("candidate steps must divide the reference grid")
        if not np.isfinite(self._reference_q).all() or not self._scale > 0:
            return math.nan
        reference = self._reference_q[::stride]
        with np.errstate(over="ignore", invalid="ignore"):
            worst = self._particle_norms(q_numeric - reference)
        return relative_error(worst, self._scale)

    def measure(self, integrator: Any, dt: float, steps: int, repeats: int) -> Run:
        """Run the candidate on a fresh problem: error, wall time, counts, status."""

        def once() -> tuple[float, Any]:
            problem = self.scene.problem()
            counter = OperationCounter(problem)
            seconds, q, status = march_scene(
                integrator, counter.problem, self.q0, self.u0, dt, steps
            )
            return seconds, (q, counter.per_step(steps), status)

        seconds, spread, (q_numeric, counts, status) = time_runs(once, repeats)
        error = self.error(q_numeric, dt, steps) if status == OK else math.inf
        return Run(error, seconds / (steps * dt), spread, counts, status)


def _norm(a: FloatArray) -> float:
    return float(np.linalg.norm(a)) if a.size else 0.0


def _modal_basis(stiffness: FloatArray, damping: FloatArray) -> tuple[FloatArray, bool]:
    """Orthonormal modes of ``K̃``, and whether they also diagonalize ``C̃``.

    If ``K̃`` and ``C̃`` commute (classical damping, Caughey & O'Kelly 1965) the
    eigenvectors of ``K̃ + αC̃``, ``α`` an irrational multiple of ``‖K̃‖/‖C̃‖``,
    diagonalize both (degenerate eigenspaces of ``K̃`` are split by ``C̃``).
    Otherwise the undamped modes are returned (for the reported mode pairs only).
    """
    import scipy.linalg as la

    k_norm, c_norm = _norm(stiffness), _norm(damping)
    if c_norm == 0 or k_norm == 0:
        return la.eigh(stiffness if k_norm else damping)[1], True
    commutator = _norm(stiffness @ damping - damping @ stiffness)
    if commutator <= MODAL_RTOL * k_norm * c_norm:
        return la.eigh(stiffness + 0.6180339887498949 * (k_norm / c_norm) * damping)[1], True
    return la.eigh(stiffness)[1], False


def march_scene(
    integrator: Any,
    problem: Any,
    q0: FloatArray,
    u0: FloatArray,
    dt: float,
    steps: int,
    every: int = 1,
) -> tuple[float, FloatArray, str]:
    """Step a scene problem; the wall time, q at every ``every``-th step, and the status.

    The status is ``"ok"``, ``"unstable: ..."`` (non-finite positions) or ``"failed: ...
    at step N"`` (an implicit step with no acceptable root, as :func:`dampstab.simulate`
    reports it: Newton not converging, a rejected root, a reversed spring).
    """
    frames = steps // every + 1
    qs = np.full((frames, q0.size), np.nan)
    step, unpack = integrator.step, integrator.unpack
    check_reversal = bool(integrator.implicit) and hasattr(problem, "reversed_spring")
    status = OK
    n = 0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        begin = time.perf_counter()
        try:
            state = integrator.start(problem, q0.copy(), u0.copy(), dt)
            q = unpack(state)[0]
            qs[0] = q
            for n in range(1, steps + 1):
                q_before = q
                state = step(problem, state, dt)
                q = unpack(state)[0]
                if n % every == 0:
                    qs[n // every] = q
                if not np.isfinite(q).all():
                    status = f"unstable: positions not finite at step {n}"
                    break
                if check_reversal and problem.reversed_spring(q_before, q) is not None:
                    status = f"failed: no acceptable root (a spring reversed) at step {n}"
                    break
        except integrators.RejectedRootError:
            status = f"failed: no acceptable root at step {n}"
        except integrators.NewtonConvergenceError:
            status = f"failed: Newton did not converge at step {n}"
        except (DampstabError, ArithmeticError, np.linalg.LinAlgError) as exc:
            status = f"failed: {type(exc).__name__} at step {n}"
        seconds = time.perf_counter() - begin
    return seconds, qs, status
