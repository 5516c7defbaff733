"""The ``dt="auto"`` driver of :func:`~dampstab.particles.simulate`.

The step follows the stable step of the current linearization
(:class:`_StabilityControl`: re-analysed when the mass-scaled Jacobians have moved
by more than :func:`reanalysis_threshold`) and, with ``tol``, a local error
estimate by step doubling (:class:`_ErrorNorm`, :func:`_controller_factor`). The
Notes of :func:`~dampstab.particles.simulate` state the rule and why it holds.
"""

from __future__ import annotations

import itertools
import math
import types
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab import integrators
from dampstab._validation import (
    InvalidParameterError,
    as_finite_float,
    check_positive,
)
from dampstab.particles._linearization import _mass_scaled
from dampstab.particles._run import (
    STEP_FAILURES,
    _energy_failure,
    _ListRecorder,
    _prepare,
    _read_only,
    _state_failure,
    step_failure,
)
from dampstab.particles.analysis import _proven_step
from dampstab.particles.trajectory import SimulationDiverged, Trajectory
from dampstab.regimes import Regime

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = ["reanalysis_threshold"]


# ---------------------------------------------------------------------------
# dt = "auto": the stability and accuracy control

#: Largest factor by which the accuracy control grows the step from one step to the next.
_FACMAX = 5.0
#: Smallest factor by which it shrinks it (a rejected step is retried at least this much larger).
_FACMIN = 0.2
#: The controller's safety factor on ``(tol/err)^(1/(p+1))``.
_CONTROLLER_SAFETY = 0.9
#: A method with history (state_size > 2) keeps its step while the allowed step stays
#: below this multiple of it: each change re-places its history (BDF2) or restarts it.
_HISTORY_KEEP = 1.25
#: Remaining time below which (relative to the duration) the run counts as finished.
_END_RTOL = 1e-12


def _state_for(
    integrator: Any,
    problem: Any,
    state: Any,
    state_step: float,
    h: float,
    q: NDArray[np.float64],
    u: NDArray[np.float64],
    accepted: bool,
) -> Any:
    """The integrator's state at ``(q, u)`` for steps of ``h``, from ``state`` (for steps of
    ``state_step``): its history re-placed where the method can (BDF2,
    ``Integrator.change_step``), else a restart from ``(q, u)`` (the α methods with the
    consistent acceleration ``a(q, u)``) -- and a restart until a step is ``accepted``, while
    the history is the starter's."""
    moved = integrator.change_step(problem, state, state_step, h) if accepted else None
    return integrator.start(problem, q, u, h) if moved is None else moved


def reanalysis_threshold(safety: float) -> float:
    """The Jacobian change ``δ* = (1 − safety)/2`` that triggers a new analysis.

    See Notes of :func:`~dampstab.particles.simulate`: with ``δ ≤ δ*`` a step
    ``safety · L_ref`` stays below the current limit ``L`` (``safety·√(1 + δ*) < 1`` and
    ``safety·(1 + δ*) < 1``).

    Examples
    --------
    >>> round(reanalysis_threshold(0.9), 12)
    0.05
    """
    return 0.5 * (1.0 - float(safety))


def _spectral_norm_bound(matrix: Any) -> float:
    """An upper bound of ``‖A‖₂``: ``min(‖A‖_F, √(‖A‖₁ ‖A‖_∞))`` (Hölder), O(nnz)."""
    if matrix.nnz == 0:
        return 0.0
    absolute = abs(matrix)
    frobenius = float(np.sqrt(np.sum(absolute.data * absolute.data)))
    rows = float(np.max(absolute.sum(axis=1)))
    cols = float(np.max(absolute.sum(axis=0)))
    return min(frobenius, math.sqrt(rows * cols))


def _relative(change: float, scale: float) -> float:
    if change == 0.0:
        return 0.0
    return change / scale if scale > 0 else math.inf


class _StabilityControl:
    """The stable step of the current linearization, re-analysed when it has moved.

    Holds the mass-scaled Jacobians ``K̃ = M^{-1/2}(−F_x)M^{-1/2}``,
    ``C̃ = M^{-1/2}(−F_v)M^{-1/2}`` of the last analysis and its scales
    ``ω_ref² = λ_max(K̃_ref)`` and ``c_ref`` (the largest modal damping rate ``−a_v``).
    """

    def __init__(self, scene: Scene, problem: Any, integrator: Any, safety: float) -> None:
        self._scene = scene
        self._problem = problem
        self._method = {integrator.name: dict(integrator.params)}
        self._name = integrator.name
        self.safety = safety
        self.threshold = reanalysis_threshold(safety)
        self._inv_sqrt_mass = 1.0 / np.sqrt(problem.mass)
        self.analyses = 0
        self.limit = math.inf
        self._checked: tuple[Any, Any] = (None, None)  # the state the limit was checked at
        self.kind = ""
        self.omega_max = 0.0

    def _scaled(self, q: NDArray[np.float64], u: NDArray[np.float64]) -> tuple[Any, Any]:
        f_x, f_v = self._problem.jacobians(q, u, exact=True)
        # (the analysis's mass scaling: the stored entries scaled, no sparse products)
        return _mass_scaled(f_x, self._inv_sqrt_mass), _mass_scaled(f_v, self._inv_sqrt_mass)

    def analyse(self, q: NDArray[np.float64], u: NDArray[np.float64]) -> float:
        """Analyse the scene at ``(q, u)``; returns (and keeps) its stable step."""
        problem = self._problem
        # Scene.stable_step's answer: one Lanczos run where it proves the step (springs),
        # else the complete analysis of this method
        limit, self.kind, analysis = _proven_step(
            self._scene,
            self._name,
            self._method[self._name],
            problem.positions(q),
            problem.velocities(u),
            every_method=False,
        )
        self.analyses += 1
        self.limit = float(limit)
        self.omega_max = float(analysis.omega_max)
        self._k_ref, self._c_ref = self._scaled(q, u)
        self._omega2_ref = self.omega_max**2
        damping = -np.asarray(analysis.a_v, dtype=float)
        damping = damping[np.asarray(analysis.regimes) != int(Regime.ILL_POSED)]
        self._damping_ref = float(damping.max()) if damping.size else 0.0
        return self.limit

    def change(self, q: NDArray[np.float64], u: NDArray[np.float64]) -> float:
        """``δ = max(‖K̃ − K̃_ref‖₂/ω_ref², ‖C̃ − C̃_ref‖₂/c_ref)`` (upper bounds of the norms)."""
        stiffness, damping = self._scaled(q, u)
        return max(
            _relative(_spectral_norm_bound(stiffness - self._k_ref), self._omega2_ref),
            _relative(_spectral_norm_bound(damping - self._c_ref), self._damping_ref),
        )

    def step(self, q: NDArray[np.float64], u: NDArray[np.float64], first: bool) -> float:
        """``safety · L_ref``, re-analysing first when ``δ > δ*`` (or at the first step)."""
        if first or not (q is self._checked[0] and u is self._checked[1]):
            if first or self.change(q, u) > self.threshold:
                self.analyse(q, u)
        self._checked = (q, u)
        return self.safety * self.limit

    def admits(self, h: float, q: NDArray[np.float64], u: NDArray[np.float64]) -> bool:
        """Whether a step ``h`` that reached ``(q, u)`` is within ``safety`` of that state's
        stable step too (re-analysed there when ``δ > δ*``): a step is checked at both of
        its ends, so a soft start cannot launch a step the state it reaches cannot take."""
        self.step(q, u, first=False)
        return h <= self.safety * self.limit * (1.0 + 1e-12)


class _ErrorNorm:
    """``err = max(‖e_x‖_∞ / ℓ, ‖e_v‖_∞ / ν) / tol`` (Notes of :func:`simulate`)."""

    def __init__(self, x0: NDArray[np.float64], duration: float, tol: float) -> None:
        span = float(np.linalg.norm(np.ptp(x0, axis=0))) if x0.size else 0.0
        if not span > 0:
            span = float(np.max(np.abs(x0))) if x0.size else 0.0
        self.length = span if span > 0 else 1.0
        self.duration = duration
        self.tol = tol

    def __call__(
        self,
        error_x: NDArray[np.float64],
        error_v: NDArray[np.float64],
        u_from: NDArray[np.float64],
        u_to: NDArray[np.float64],
    ) -> float:
        if error_x.size == 0:
            return 0.0
        speed = max(
            float(np.max(np.abs(u_from))), float(np.max(np.abs(u_to))), self.length / self.duration
        )
        value = max(
            float(np.max(np.abs(error_x))) / self.length, float(np.max(np.abs(error_v))) / speed
        )
        return value / self.tol


def _controller_factor(err: float, order: int) -> float:
    """``min(facmax, max(facmin, 0.9 (1/err)^(1/(p+1))))`` for ``err = error/tol``."""
    if err == 0.0:
        return _FACMAX
    if not math.isfinite(err):
        return _FACMIN
    return min(_FACMAX, max(_FACMIN, _CONTROLLER_SAFETY * err ** (-1.0 / (order + 1))))


def _check_auto_options(
    safety: Any, tol: Any, max_dt: Any
) -> tuple[float, float | None, float | None]:
    safety_value = as_finite_float(safety, "safety")
    if not 0.0 < safety_value < 1.0:
        raise InvalidParameterError(f"safety must be in (0, 1), got {safety_value:g}")
    tol_value = None if tol is None else float(check_positive(as_finite_float(tol, "tol"), "tol"))
    if tol_value is not None and tol_value >= 1.0:
        raise InvalidParameterError(f"tol must be in (0, 1), got {tol_value:g}")
    cap = None
    if max_dt is not None:
        cap = float(check_positive(as_finite_float(max_dt, "max_dt"), "max_dt"))
    return safety_value, tol_value, cap


def _simulate_auto(
    scene: Scene,
    integrator: Any,
    duration: float,
    *,
    safety: float,
    tol: float | None,
    max_dt: float | None,
    record_every: int,
    max_energy_growth: float | None,
    raise_on_divergence: bool,
    progress: Callable[[Iterable[int]], Iterable[int]] | None,
    max_steps: int,
    defaults: Mapping[str, Any] | None,
) -> Trajectory:
    """The ``dt="auto"`` driver of :func:`simulate` (its Notes state the rule)."""
    method = integrator.name
    method_params = types.MappingProxyType(dict(integrator.params))
    problem = scene.problem()
    q, u = problem.initial_state()
    start = _prepare(scene, problem, q, u, max_energy_growth)
    control = _StabilityControl(scene, problem, integrator, safety)
    first_limit = control.analyse(q, u)
    if tol is None and max_dt is None and not (0.0 < first_limit < math.inf):
        if first_limit == 0.0:
            why = "no step is stable for it at t = 0 (stable step 0)"
        else:
            why = "the stable step at t = 0 is inf (no mode constrains it)"
        raise InvalidParameterError(
            f"dt='auto' cannot choose a step for {method}: {why}; pass tol= (accuracy "
            "control) or max_dt=, or a fixed dt"
        )
    if first_limit == 0.0:
        raise InvalidParameterError(
            f"dt='auto': no step of {method} is stable for the scene at t = 0 (stable step 0)"
        )
    errors = None if tol is None else _ErrorNorm(start.initial.x, duration, tol)
    order = max(1, int(integrator.order))
    history = integrator.state_size > 2
    if errors is not None:
        # a first guess the controller corrects: a tenth of the fastest mode's 1/ω
        guess = 0.1 / control.omega_max if control.omega_max > 0 else duration / 100.0
    else:
        guess = math.inf

    recorder = _ListRecorder(record_every)
    recorder.add(start.initial, 0.0)
    current = start.initial
    check_reversal = bool(integrator.implicit)
    momentum_drift = 0.0
    failure: str | None = None
    steps_dt: list[float] = []
    rejected = 0
    time = step_start = 0.0
    step_state = None  # the integrator's state and the step its history is for
    state_step = math.nan
    k = 0
    step_indices: Iterable[int] = itertools.count(1)
    if progress is not None:
        step_indices = progress(step_indices)
    iterator = iter(step_indices)
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            while duration - time > _END_RTOL * duration:
                k += 1
                if k > max_steps:
                    failure = (
                        f"the run needs more than max_steps = {max_steps} steps "
                        f"(t = {time:.6g} of {duration:.6g})"
                    )
                    k -= 1
                    break
                next(iterator, None)
                allowed = min(control.step(q, u, first=False), guess)
                if max_dt is not None:
                    allowed = min(allowed, max_dt)
                if steps_dt:  # a re-placed history stays zero-stable (BDF2: below √3 a step)
                    allowed = min(allowed, integrator.max_step_growth * state_step)
                if control.limit == 0.0:
                    failure = f"no step of {method} is stable at this state (stable step 0)"
                    break
                if not math.isfinite(allowed):
                    failure = (
                        "the stable step became inf and neither tol nor max_dt bounds the step"
                    )
                    break
                remaining = duration - time
                step_start = time
                while True:
                    h = allowed
                    if (
                        history
                        and step_state is not None
                        and state_step <= h < (_HISTORY_KEEP * state_step)
                    ):
                        h = state_step  # keep the history: no restart
                    # the last step ends exactly at the duration; one within round-off of
                    # the step kept is that step (no restart of a method with history)
                    last = h >= remaining * (1.0 - 1e-9)
                    if last and h < remaining * (1.0 + 1e-9) and h == state_step:
                        pass
                    elif last:
                        h = remaining
                    if step_state is None or h != state_step:
                        step_state = _state_for(
                            integrator, problem, step_state, state_step, h, q, u, bool(steps_dt)
                        )
                        state_step = h
                    trial = integrator.step(problem, step_state, h)
                    q_end, u_end = integrator.unpack(trial)
                    if (
                        np.isfinite(q_end).all()
                        and np.isfinite(u_end).all()
                        and not control.admits(h, q_end, u_end)
                    ):
                        # the state reached is stiffer than the step: redo it from the start
                        rejected += 1
                        if k + rejected > 10 * max_steps:
                            raise integrators.NewtonConvergenceError(
                                "the stability control rejected too many steps"
                            )
                        if not control.limit > 0.0:
                            failure = f"no step of {method} is stable at the state reached"
                            break
                        allowed = min(allowed, control.safety * control.limit)
                        continue
                    if errors is None:
                        break
                    # the two half steps from the same history
                    half = _state_for(
                        integrator, problem, step_state, state_step, 0.5 * h, q, u, bool(steps_dt)
                    )
                    half = integrator.step(problem, half, 0.5 * h)
                    half = integrator.step(problem, half, 0.5 * h)
                    q_big, u_big = integrator.unpack(trial)
                    q_half, u_half = integrator.unpack(half)
                    richardson = 2.0**order / (2.0**order - 1.0)
                    err = errors(
                        richardson * (q_big - q_half), richardson * (u_big - u_half), u, u_big
                    )
                    factor = _controller_factor(err, order)
                    if err <= 1.0:
                        guess = h * factor
                        break
                    rejected += 1
                    if k + rejected > 10 * max_steps:
                        raise integrators.NewtonConvergenceError(
                            "the accuracy control rejected too many steps"
                        )
                    guess = h * min(1.0, factor)
                    allowed = min(allowed, guess)
                    if not allowed > 0.0 or time + allowed == time:
                        failure = f"the step size underflowed at t = {time:.6g} (tol too small?)"
                        break
                if failure is not None:
                    break
                q_before = q
                step_state = trial
                q, u = integrator.unpack(step_state)
                time = duration if last else time + h
                steps_dt.append(h)
                failure = _state_failure(problem, q_before, q, u, check_reversal)
                if failure is not None:
                    break
                current = start.meter.measure(k, problem.positions(q), problem.velocities(u))
                momentum_drift = max(
                    momentum_drift, float(np.linalg.norm(current.momentum - start.initial.momentum))
                )
                failure = _energy_failure(current, start, max_energy_growth)
                finished = not duration - time > _END_RTOL * duration
                if failure is not None or finished or k % record_every == 0:
                    recorder.add(current, time)
                if failure is not None:
                    break
    except STEP_FAILURES as exc:
        failure = step_failure(exc)
    finally:
        close = getattr(step_indices, "close", None)
        if callable(close):
            close()

    message = None
    if failure is not None:
        if recorder.last_step != current.step:
            recorder.add(current, float(np.sum(steps_dt[: current.step])))
        message = (
            f"simulation diverged at step {current.step + 1} (t = {step_start:.6g}) with {method}, "
            f"dt = 'auto' (last step {steps_dt[-1] if steps_dt else math.nan:.6g}): {failure}; "
            f"stable step of the last analysis {control.limit:.6g}"
        )
    arrays = {name: _read_only(value.copy()) for name, value in recorder.arrays().items()}
    times = np.array(recorder.times, dtype=float)
    kept = np.array(steps_dt[: current.step], dtype=float)
    trajectory = Trajectory(
        method=method,
        params=method_params,
        dt=float(kept[0]) if kept.size else (steps_dt[0] if steps_dt else math.nan),
        t=_read_only(times),
        steps=current.step,
        diverged=failure is not None,
        divergence=message,
        momentum_drift=momentum_drift,
        energy_scale=start.energy_scale,
        steps_dt=_read_only(kept),
        rejected_steps=rejected,
        adaptive=True,
        reanalyses=control.analyses,
        defaults=None if defaults is None else types.MappingProxyType(dict(defaults)),
        **arrays,
    )
    if failure is not None and raise_on_divergence:
        raise SimulationDiverged(
            message,
            trajectory=trajectory,
            step=current.step + 1,
            time=step_start,
            stable_step=control.limit,
            reason=failure,
        )
    return trajectory
