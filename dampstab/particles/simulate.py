"""Time stepping of a particle scene with the registry's integrators.

:func:`simulate` advances a :class:`~dampstab.particles.Scene` with one of the
integrator objects of :data:`dampstab.integrators.METHODS` -- the very objects
whose amplification matrices the stability analysis uses -- through the
scene's problem adapter over its free (unpinned) degrees of freedom. So the
predicted stable step and the simulation cannot disagree about the method.

The loop is one Python iteration per time step; everything inside a step is
vectorized over particles, springs and degrees of freedom.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
from collections.abc import Callable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import (
    DampstabError,
    InvalidParameterError,
    as_finite_float,
    check_positive,
)
from dampstab.particles.scene import IntegratorSettings

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = [
    "DEFAULT_MAX_ENERGY_GROWTH",
    "DEFAULT_MAX_STEPS",
    "SimulationDiverged",
    "Trajectory",
    "number_of_steps",
    "simulate",
]

#: Default runaway threshold: the run is declared diverged once the total energy
#: exceeds its initial value by this many energy scales (see :func:`simulate`).
#: A stable step legitimately swings the energy by the factor (1 + s)/(1 - s)
#: at a fraction s of the stability limit (39 at s = 0.95, 2·10^4 at s = 0.9999
#: for the central-difference family), so the default sits well above that,
#: while an unstable mode, growing geometrically, crosses it within a few dozen
#: steps of becoming visible.
DEFAULT_MAX_ENERGY_GROWTH = 1e6

#: Relative tolerance under which duration/dt counts as a whole number of steps.
_WHOLE_STEPS_RTOL = 1e-9

#: Default cap on the number of steps of one run (:func:`simulate`'s ``max_steps``): a
#: duration/dt typed wrong by a few orders of magnitude is refused before the loop starts
#: instead of running for days (10^7 steps of a small scene take minutes).
DEFAULT_MAX_STEPS = 10_000_000


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated (possibly partial) trajectory of a scene.

    Frames are the states at the recorded step indices ``step`` (every
    ``record_every``-th step, the first and the last). All arrays are read-only.

    Attributes
    ----------
    method : str
        Registry name of the integrator.
    params : Mapping[str, float]
        The integrator's parameters (its dataclass fields).
    dt : float
        Time step h.
    t : ndarray, shape (frames,)
        Times ``step * dt`` of the frames; ``frames == steps + 1`` when every step
        is recorded.
    step : ndarray of int, shape (frames,)
        Step index of each frame.
    x, v : ndarray, shape (frames, n, d)
        Positions and velocities of all particles (pinned ones included, exactly
        at their initial positions with zero velocity).
    kinetic_energy : ndarray, shape (frames,)
        ``0.5 * sum(m_i |v_i|^2)``.
    potential_energy : ndarray, shape (frames,)
        Sum over forces of the force's potential energy where it provides one
        (``potential_energy(x, masses)``), otherwise minus the work that force
        has done since t = 0 (see Notes of :func:`simulate`).
    momentum : ndarray, shape (frames, d)
        Total linear momentum ``sum(m_i v_i)``.
    steps : int
        Number of steps the trajectory covers (the step index of its last frame).
    diverged : bool
        True if the run stopped because it diverged; the trajectory then ends at
        the last kept state.
    divergence : str or None
        The divergence message (None for a completed run).
    momentum_drift : float
        ``max_n |P_n - P_0|`` over every step taken (not only recorded frames):
        the largest change of the total momentum. Zero up to round-off when
        only internal forces act on free particles.
    energy_scale : float
        The initial energy scale the runaway criterion is relative to.
    """

    method: str
    params: Mapping[str, float]
    dt: float
    t: NDArray[np.float64]
    step: NDArray[np.int64]
    x: NDArray[np.float64]
    v: NDArray[np.float64]
    kinetic_energy: NDArray[np.float64]
    potential_energy: NDArray[np.float64]
    momentum: NDArray[np.float64]
    steps: int
    diverged: bool
    divergence: str | None
    momentum_drift: float
    energy_scale: float

    @property
    def energy(self) -> NDArray[np.float64]:
        """Total energy, kinetic + potential, shape (frames,)."""
        return self.kinetic_energy + self.potential_energy

    @property
    def final_energy(self) -> float:
        """Total energy of the last frame."""
        return float(self.kinetic_energy[-1] + self.potential_energy[-1])

    @property
    def duration(self) -> float:
        """Simulated time ``steps * dt``."""
        return float(self.t[-1])


class SimulationDiverged(RuntimeError):
    """A simulation diverged: a non-finite state, runaway energy, or a failed step.

    A failed step is an implicit step whose Newton iteration did not converge
    (:class:`~dampstab.integrators.NewtonConvergenceError`), converged to a root that
    is not the continuation of the linearized step
    (:class:`~dampstab.integrators.RejectedRootError`, e.g. one that reverses a
    spring), or a state the scene rejects (e.g. a spring collapsed to zero length).
    The message names the step, its time, the cause and the stable step the linear
    analysis predicts.

    Attributes
    ----------
    trajectory : Trajectory
        The partial trajectory up to the last kept state (``diverged`` is True).
    step : int
        The step at which the divergence was detected.
    time : float
        Its time ``step * dt``.
    stable_step : float or None
        The stable step the scene's linear analysis predicts for the method
        (``inf`` when unconditionally stable), None if it could not be computed.
    reason : str
        What was detected.
    """

    def __init__(
        self,
        message: str,
        *,
        trajectory: Trajectory,
        step: int,
        time: float,
        stable_step: float | None,
        reason: str,
    ) -> None:
        super().__init__(message)
        self.trajectory = trajectory
        self.step = step
        self.time = time
        self.stable_step = stable_step
        self.reason = reason


# ---------------------------------------------------------------------------
# energy bookkeeping and frames


@dataclasses.dataclass(frozen=True, eq=False)
class _Frame:
    """One measured state: full positions/velocities, energies and momentum."""

    step: int
    x: NDArray[np.float64]
    v: NDArray[np.float64]
    kinetic: float
    potential: float
    momentum: NDArray[np.float64]

    @property
    def energy(self) -> float:
        return self.kinetic + self.potential


class _EnergyMeter:
    """Measures full states: kinetic and potential energy and momentum.

    A force whose ``potential_energy`` is finite at the initial state contributes
    that potential exactly. A force that reports ``nan`` (a non-conservative part
    without a potential, by the Force contract) contributes minus the work it
    does along the trajectory instead, accumulated by the trapezoidal rule at
    every step -- such forces are evaluated once more per step, and what they
    dissipate stays counted in the total.
    """

    def __init__(self, scene: Scene, x0: NDArray[np.float64], v0: NDArray[np.float64]) -> None:
        self._scene = scene
        masses = scene.masses
        self._with_potential: list[Any] = []
        self._by_work: list[Any] = []
        self.initial_potentials: list[float] = []
        for force in scene.force_terms:
            value = float(force.potential_energy(x0, masses))
            if math.isfinite(value):
                self._with_potential.append(force)
                self.initial_potentials.append(value)
            else:
                self._by_work.append(force)
        self._work = 0.0
        self._x_prev = x0
        self._f_prev = self._work_forces(x0, v0)

    def _work_forces(self, x: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        total = np.zeros_like(x)
        for force in self._by_work:
            total += force.evaluate(x, v, self._scene.masses)
        return total

    def measure(self, step: int, x: NDArray[np.float64], v: NDArray[np.float64]) -> _Frame:
        """The frame of the state (x, v) reached at ``step``; call once per step, in order."""
        if self._by_work and step > 0:
            f_now = self._work_forces(x, v)
            self._work += 0.5 * float(np.vdot(self._f_prev + f_now, x - self._x_prev))
            self._x_prev, self._f_prev = x, f_now
        masses = self._scene.masses
        potential = sum(float(f.potential_energy(x, masses)) for f in self._with_potential)
        return _Frame(
            step=step,
            x=x,
            v=v,
            kinetic=0.5 * float(np.einsum("i,ij,ij->", masses, v, v)),
            potential=potential - self._work,
            momentum=masses @ v,
        )


def _energy_scale(
    scene: Scene, meter: _EnergyMeter, initial: _Frame, free_dofs: NDArray[np.intp]
) -> float:
    """``S = K_0 + Σ_f |V_f(x_0)| + L Σ_f Σ_free |F_f(x_0, v_0)|`` (Notes of :func:`simulate`)."""
    x0, v0 = initial.x, initial.v
    span = float(np.linalg.norm(np.ptp(x0, axis=0)))
    force_magnitude = sum(
        float(np.abs(force.evaluate(x0, v0, scene.masses).reshape(-1)[free_dofs]).sum())
        for force in scene.force_terms
    )
    stored = sum(abs(p) for p in meter.initial_potentials)
    return initial.kinetic + stored + span * force_magnitude


def _recording_message(frames: int, n: int, d: int) -> str:
    size = (2 * n * d + 1) * 8 * frames
    return (
        f"recording {frames} frames of {n} particles needs {size / 2**30:.3g} GiB; "
        "raise record_every to keep fewer frames"
    )


def _check_recording_fits(steps: int, record_every: int, n: int, d: int) -> None:
    """Refuse a recording larger than physical memory before allocating any of it.

    np.empty rarely fails on an overcommitting OS: the run would instead be killed
    when the pages are touched, possibly hours later.
    """
    frames = steps // record_every + 2
    memory = _physical_memory()
    if memory is not None and (2 * n * d + 2) * 8 * frames > memory:
        raise InvalidParameterError(_recording_message(frames, n, d))


def _physical_memory() -> int | None:
    """Bytes of physical memory, or None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


class _Recorder:
    """Preallocated frame arrays, filled at the planned steps (and on a stop)."""

    def __init__(self, planned_steps: NDArray[np.int64], n: int, d: int) -> None:
        self._planned = planned_steps
        frames = planned_steps.size
        self.step = np.empty(frames, dtype=np.int64)
        try:
            self.x = np.empty((frames, n, d))
            self.v = np.empty((frames, n, d))
        except MemoryError:
            raise InvalidParameterError(_recording_message(frames, n, d)) from None
        self.kinetic = np.empty(frames)
        self.potential = np.empty(frames)
        self.momentum = np.empty((frames, d))
        self.count = 0

    def wants(self, step: int) -> bool:
        return self.count < self._planned.size and step == self._planned[self.count]

    @property
    def last_step(self) -> int:
        return int(self.step[self.count - 1]) if self.count else -1

    def add(self, frame: _Frame) -> None:
        # A stop can add one unplanned frame; every frame before it was planned
        # at a smaller step, so there is always room.
        i = self.count
        self.step[i] = frame.step
        self.x[i], self.v[i] = frame.x, frame.v
        self.kinetic[i], self.potential[i] = frame.kinetic, frame.potential
        self.momentum[i] = frame.momentum
        self.count += 1

    def arrays(self) -> dict[str, NDArray[Any]]:
        kept = slice(0, self.count)
        return {
            "step": self.step[kept],
            "x": self.x[kept],
            "v": self.v[kept],
            "kinetic_energy": self.kinetic[kept],
            "potential_energy": self.potential[kept],
            "momentum": self.momentum[kept],
        }


# ---------------------------------------------------------------------------
# argument handling


def _run_settings(
    scene: Scene,
    method: str | None,
    dt: float | None,
    duration: float | None,
    params: Mapping[str, float] | None,
) -> tuple[Any, float, int]:
    """The integrator, the step and the number of steps: arguments over ``[integrator]``."""
    from dampstab import integrators

    defaults = scene.integrator or IntegratorSettings()
    given = {
        "method": defaults.method if method is None else method,
        "dt": defaults.dt if dt is None else dt,
        "duration": defaults.duration if duration is None else duration,
    }
    for name, value in given.items():
        if value is None:
            raise InvalidParameterError(
                f"{name} is required: pass {name}= or set [integrator] {name} in the scene"
            )
    integrator = integrators.get(given["method"], **dict(params or {}))
    step = float(check_positive(as_finite_float(given["dt"], "dt"), "dt"))
    total = float(check_positive(as_finite_float(given["duration"], "duration"), "duration"))
    return integrator, step, number_of_steps(total, step)


def number_of_steps(duration: float, dt: float) -> int:
    """Number of steps of size ``dt`` that cover ``duration`` (both > 0).

    ``duration / dt`` rounded when it is a whole number to a relative 1e-9
    (so that ``1.0 / 0.1`` is 10 steps, not 11), otherwise rounded up: the run
    ends at ``steps * dt >= duration``.

    Examples
    --------
    >>> number_of_steps(1.0, 0.1), number_of_steps(1.0, 0.3)
    (10, 4)
    """
    ratio = duration / dt
    if not ratio < 2.0**53:  # also inf; beyond this a step count is meaningless anyway
        raise InvalidParameterError(f"duration/dt = {ratio:g} steps is too many")
    nearest = round(ratio)
    if nearest >= 1 and abs(ratio - nearest) <= _WHOLE_STEPS_RTOL * nearest:
        return int(nearest)
    return max(1, math.ceil(ratio))


def _check_step_count(value: Any, name: str) -> int:
    """An integer >= 1 (``record_every``, ``max_steps``), or InvalidParameterError naming it."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidParameterError(f"{name} must be an integer >= 1, got {value!r}")
    if value < 1:
        raise InvalidParameterError(f"{name} must be >= 1, got {value}")
    return int(value)


def _check_max_steps(steps: int, max_steps: int) -> None:
    """Refuse a run of more than ``max_steps`` steps."""
    if steps > max_steps:
        raise InvalidParameterError(
            f"the run needs {steps} steps (duration/dt), more than max_steps = {int(max_steps)}; "
            "raise dt or max_steps, or shorten the duration"
        )


def _frame_steps(steps: int, record_every: int) -> NDArray[np.int64]:
    recorded = np.arange(0, steps + 1, record_every, dtype=np.int64)
    if recorded[-1] != steps:
        recorded = np.append(recorded, np.int64(steps))
    return recorded


def _predicted_stable_step(scene: Scene, method: str, params: Mapping[str, float]) -> float | None:
    try:
        value = scene.stable_step(method, **params)
    except (ValueError, RuntimeError, ArithmeticError):
        # The analysis is only a hint for the message; its failure must not mask the divergence.
        return None
    return None if value is None else float(value)


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    array.flags.writeable = False
    return array


# ---------------------------------------------------------------------------
# the driver


def simulate(
    scene: Scene,
    method: str | None = None,
    dt: float | None = None,
    duration: float | None = None,
    *,
    params: Mapping[str, float] | None = None,
    record_every: int = 1,
    max_energy_growth: float | None = DEFAULT_MAX_ENERGY_GROWTH,
    raise_on_divergence: bool = True,
    progress: Callable[[Iterable[int]], Iterable[int]] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> Trajectory:
    """Step a scene in time with an integrator of the registry.

    Parameters
    ----------
    scene : Scene
        The scene; its initial positions and velocities are the state at t = 0.
    method : str, optional
        A key of :data:`dampstab.integrators.METHODS`. Default: the scene's
        ``[integrator] method``.
    dt : float, optional
        Time step h > 0. Default: the scene's ``[integrator] dt``.
    duration : float, optional
        Simulated time > 0; the run takes ``ceil(duration / dt)`` steps (a whole
        number of steps when ``duration / dt`` is one to 1e-9), so it ends at
        ``steps * dt >= duration``. Default: the scene's ``[integrator] duration``.
    params : mapping, optional
        Integrator parameters (e.g. Newmark ``beta``, ``gamma``).
    record_every : int, optional
        Keep every ``record_every``-th state (and the first and the last); the
        memory is ``O(steps / record_every * n * d)``. Divergence is checked at
        every step regardless.
    max_energy_growth : float or None, optional
        Runaway threshold G (> 0) of the divergence criterion below; None turns
        the energy criterion off (non-finite states are still detected).
    raise_on_divergence : bool, optional
        If True (default) a divergence raises :class:`SimulationDiverged`;
        otherwise the partial trajectory is returned with ``diverged=True``.
    progress : callable, optional
        Wraps the iterable of step indices, e.g. ``tqdm.tqdm``; it is iterated
        once, and closed (if it has ``close``) when the run stops.
    max_steps : int, optional
        The most steps a run may take (an integer >= 1; default
        :data:`DEFAULT_MAX_STEPS`, 10^7). A run needing more (``ceil(duration / dt)``,
        as above) is refused before anything is computed.

    Returns
    -------
    Trajectory
        Times, positions, velocities, energies and momenta of the recorded frames.

    Raises
    ------
    InvalidParameterError
        If dt, duration, record_every, max_energy_growth or max_steps is invalid or
        missing, or the run needs more than ``max_steps`` steps.
    UnknownMethodError
        If ``method`` is not in the registry.
    SimulationDiverged
        If the run diverges and ``raise_on_divergence`` is True.

    Notes
    -----
    The integrator advances the free degrees of freedom q (the coordinates of
    the unpinned particles) of ``M q'' = F(q, q')`` through the scene's problem
    adapter: ``acceleration = M^{-1} F`` and, for implicit methods, Newton on the
    step equations with the sparse solve of ``(M - c_x F_x - c_v F_v) y = M r``
    built from the forces' Jacobians. Pinned particles are not unknowns, so
    they stay exactly at their initial positions with zero velocity.

    Energy: ``E = K + V`` with ``K = ½ Σ m_i |v_i|²`` and ``V`` the sum of the
    forces' potentials; a force without ``potential_energy`` contributes minus
    its accumulated work ``-Σ ½ (F_n + F_{n+1})·(x_{n+1} - x_n)`` (trapezoidal
    rule), which also counts what it dissipates.

    Divergence is detected at every step: a non-finite position or velocity, an
    implicit step whose Newton iteration fails or finds no acceptable root (the
    iteration starts from the step linearized at its starting state, and a root that
    does not continue it -- e.g. one that reverses a spring -- is rejected: see
    :func:`dampstab.integrators.solve_stage`), a state the scene rejects (a spring
    of zero length), or runaway energy

    .. math::

        E_n - E_0 > G\\, S, \\qquad
        S = K_0 + \\sum_f |V_f(x_0)|
              + L \\sum_f \\sum_{\\text{free } i,k} |F_{f,ik}(x_0, v_0)|,

    where ``L`` is the diagonal of the bounding box of the initial positions:
    ``S`` bounds the energy the initial state holds (kinetic, stored) or can
    release by moving across the scene under its initial forces (e.g. gravity on
    a chain at rest). A passive system only loses energy, and a stable step keeps
    the energy error a bounded multiple of ``S``; an unstable mode grows
    geometrically and crosses ``G S`` soon after it emerges from round-off.
    A potential measured from a distant origin (gravity ``-m g·x``) makes ``S``
    larger and the criterion more lenient, never stricter.

    Examples
    --------
    A unit mass on a unit anchor spring, one period with symplectic Euler: it
    comes back to its start, and its energy stays within O(h) of 0.5.

    >>> import numpy as np
    >>> from dampstab.particles import AnchorSprings, Scene
    >>> scene = Scene([[1.0, 0.0]], 1.0, [AnchorSprings([0], [0.0, 0.0], k=1.0)])
    >>> trajectory = simulate(scene, "symplectic_euler", dt=0.01, duration=2 * np.pi)
    >>> trajectory.steps, trajectory.t.shape, trajectory.x.shape
    (629, (630,), (630, 1, 2))
    >>> print(np.round(trajectory.x[-1, 0], 3))
    [1. 0.]
    >>> bool(np.all(np.abs(trajectory.energy - 0.5) < 0.01))
    True
    """
    from dampstab import integrators

    integrator, dt, steps = _run_settings(scene, method, dt, duration, params)
    method = integrator.name
    record_every = _check_step_count(record_every, "record_every")
    max_steps = _check_step_count(max_steps, "max_steps")
    if max_energy_growth is not None:
        max_energy_growth = float(check_positive(max_energy_growth, "max_energy_growth"))
    method_params = types.MappingProxyType(dict(integrator.params))

    problem = scene.problem()
    q, u = problem.initial_state()
    x0, v0 = problem.positions(q), problem.velocities(u)
    # Magnitudes beyond the float range are bad input, reported before the first step
    # (a force naming its term; an energy), not mistaken for a divergence.
    problem.forces(q, u)
    with np.errstate(over="ignore", invalid="ignore"):
        for force in scene.force_terms:
            if math.isinf(float(force.potential_energy(x0, scene.masses))):
                raise InvalidParameterError(
                    f"the potential energy of force {force.name!r} overflows the float range "
                    "at the initial state: the scene's magnitudes are too large"
                )
        meter = _EnergyMeter(scene, x0, v0)
        initial = meter.measure(0, x0, v0)
        energy_scale = _energy_scale(scene, meter, initial, problem.free_dofs)
    if not (math.isfinite(initial.energy) and math.isfinite(energy_scale)):
        raise InvalidParameterError(
            "the initial energy of the scene overflows the float range "
            f"(E0 = {initial.energy:g}, energy scale = {energy_scale:g})"
        )
    runaway_level = math.inf if max_energy_growth is None else max_energy_growth * energy_scale
    _check_recording_fits(steps, record_every, *x0.shape)  # (its advice first: record_every)
    _check_max_steps(steps, max_steps)  # before the first step or frame
    recorder = _Recorder(_frame_steps(steps, record_every), *x0.shape)
    recorder.add(initial)

    current = initial  # the last finite state
    check_reversal = bool(integrator.implicit)
    momentum_drift = 0.0
    failure: str | None = None
    failed_step = 1
    step_indices: Iterable[int] = range(1, steps + 1)
    if progress is not None:
        step_indices = progress(step_indices)
    try:
        # Overflow and 0/0 are how a diverging run announces itself; it is
        # detected from the state right after each step, so numpy need not warn.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            state = integrator.start(problem, q, u, dt)  # multistep methods take a first step here
            for k in step_indices:
                failed_step = k
                q_before = q
                state = integrator.step(problem, state, dt)
                q, u = integrator.unpack(state)
                if not (np.isfinite(q).all() and np.isfinite(u).all()):
                    failure = "non-finite positions or velocities"
                    break
                if check_reversal:
                    # the stages' roots are checked (solve_stage), but a method's new position
                    # can lie beyond its stage point (the midpoint rule's 2 x_m − x_n): a spring
                    # reversed by the step is a step that did not follow the motion
                    reversed_spring = problem.reversed_spring(q_before, q)
                    if reversed_spring is not None:
                        failure = (
                            "the implicit step has no acceptable root: the new state's "
                            f"{reversed_spring} at the start of the step; reduce the time step"
                        )
                        break
                current = meter.measure(k, problem.positions(q), problem.velocities(u))
                momentum_drift = max(
                    momentum_drift, float(np.linalg.norm(current.momentum - initial.momentum))
                )
                energy_gain = current.energy - initial.energy
                if not math.isfinite(energy_gain):
                    failure = "non-finite energy"
                elif energy_gain > runaway_level:
                    failure = (
                        f"runaway energy: E - E0 = {energy_gain:.3g} > G S = {runaway_level:.3g} "
                        f"(G = max_energy_growth = {max_energy_growth:g}, "
                        f"S = initial energy scale = {energy_scale:.3g})"
                    )
                if failure is not None or recorder.wants(k):
                    recorder.add(current)
                if failure is not None:
                    break
    except integrators.RejectedRootError as exc:
        failure = f"the implicit step has no acceptable root: {exc}"
    except integrators.NewtonConvergenceError as exc:
        failure = f"the implicit step failed: {exc}"
    except DampstabError as exc:
        # The initial state passed every check above, so this state was produced
        # by the integrator (e.g. a spring collapsed to zero length, a singular
        # Newton matrix): a failure of the run, not bad input.
        failure = f"the step reached a state the scene rejects: {exc}"
    finally:
        close = getattr(step_indices, "close", None)
        if callable(close):
            close()

    message = None
    stable_step = None
    if failure is not None:
        if recorder.last_step != current.step:
            recorder.add(current)  # end the partial trajectory at the last finite state
        stable_step = _predicted_stable_step(scene, method, method_params)
        message = _divergence_message(failure, failed_step, dt, method, stable_step)

    arrays = {name: _read_only(value.copy()) for name, value in recorder.arrays().items()}
    trajectory = Trajectory(
        method=method,
        params=method_params,
        dt=dt,
        t=_read_only(arrays["step"] * dt),
        steps=current.step,
        diverged=failure is not None,
        divergence=message,
        momentum_drift=momentum_drift,
        energy_scale=energy_scale,
        **arrays,
    )
    if failure is not None and raise_on_divergence:
        raise SimulationDiverged(
            message,
            trajectory=trajectory,
            step=failed_step,
            time=failed_step * dt,
            stable_step=stable_step,
            reason=failure,
        )
    return trajectory


def _divergence_message(
    reason: str, step: int, dt: float, method: str, stable_step: float | None
) -> str:
    head = f"simulation diverged at step {step} (t = {step * dt:.6g}) with {method}, dt = {dt:.6g}"
    if stable_step is None:
        prediction = "the predicted stable step could not be computed"
    elif math.isinf(stable_step):
        prediction = "predicted stable step inf (the linearization is stable at every step)"
    elif stable_step <= 0:
        prediction = "predicted stable step 0 (the linearization at t = 0 admits no stable step)"
    else:
        prediction = (
            f"predicted stable step {stable_step:.6g} (dt is {dt / stable_step:.3g} times it)"
        )
    return f"{head}: {reason}; {prediction}"
