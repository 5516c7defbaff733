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
from contextlib import suppress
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
    "reanalysis_threshold",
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

#: Steps between two energy measurements of a fixed-step run (for the runaway-energy test;
#: every recorded frame is measured too): a potential energy is one more pass over the
#: forces' geometry, as costly as the force itself for springs. A runaway energy then
#: stops the run at most this many steps late (an unstable mode grows by a factor per
#: step: a few more steps of growth, never a missed divergence; non-finite states are
#: caught at every step).
ENERGY_EVERY = 16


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
    steps_dt : ndarray, shape (steps,)
        The size of every step taken (``steps_dt[i]`` took the state from
        ``i`` to ``i + 1``): ``dt`` throughout for a fixed step (a read-only
        broadcast view, no memory), the chosen steps for ``dt="auto"``.
    rejected_steps : int
        Steps of a ``dt="auto"`` run tried and rejected: by the accuracy control
        (``tol``), or because the state reached is too stiff for the step; 0 otherwise.
    adaptive : bool
        True for a ``dt="auto"`` run; ``dt`` is then its first step.
    reanalyses : int
        Scene analyses the stability control did (the first one included); 0 for a
        fixed step.
    defaults : mapping or None
        The settings :func:`simulate` chose itself (``method``, ``dt``,
        ``duration``) when neither the arguments nor the scene's ``[integrator]``
        table gave any of them; None otherwise.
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
    steps_dt: NDArray[np.float64] | None = None
    rejected_steps: int = 0
    adaptive: bool = False
    reanalyses: int = 0
    defaults: Mapping[str, Any] | None = None

    def __repr__(self) -> str:
        """One screen: the scalars, and each array as its shape and range."""

        def arr(a: Any) -> str:
            a = np.asarray(a)
            if a.size == 0:
                return f"array(shape={a.shape})"
            with np.errstate(invalid="ignore"):
                return f"array(shape={a.shape}, min={np.nanmin(a):.6g}, max={np.nanmax(a):.6g})"

        fields = [
            f"method={self.method!r}",
            f"params={dict(self.params)!r}",
            f"dt={self.dt!r}",
            f"steps={self.steps}",
            f"t={arr(self.t)}",
            f"x={arr(self.x)}",
            f"v={arr(self.v)}",
            f"energy={arr(self.kinetic_energy + self.potential_energy)}",
            f"diverged={self.diverged}",
        ]
        if self.divergence:
            fields.append(f"divergence={self.divergence!r}")
        fields.append(f"momentum_drift={self.momentum_drift:.6g}")
        if self.adaptive:
            fields += [
                f"adaptive=True, steps_dt={arr(self.steps_dt)}",
                f"rejected_steps={self.rejected_steps}",
                f"reanalyses={self.reanalyses}",
            ]
        if self.defaults:
            fields.append(f"defaults={dict(self.defaults)!r}")
        return "Trajectory(" + ",\n           ".join(fields) + ")"

    def __post_init__(self) -> None:
        if self.steps_dt is None:  # a fixed step: every step is dt
            steps_dt = np.broadcast_to(np.float64(self.dt), (self.steps,))
            object.__setattr__(self, "steps_dt", steps_dt)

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
        """Simulated time (``steps * dt`` for a fixed step)."""
        return float(self.t[-1])

    @property
    def dt_min(self) -> float:
        """The smallest step taken (``dt`` if none was)."""
        return float(self.steps_dt.min()) if self.steps_dt.size else float(self.dt)

    @property
    def dt_max(self) -> float:
        """The largest step taken (``dt`` if none was)."""
        return float(self.steps_dt.max()) if self.steps_dt.size else float(self.dt)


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
        self.advance(step, x, v)
        return self.frame(step, x, v)

    def advance(self, step: int, x: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        """Accumulate the work of the forces without a potential; once per step, in order."""
        if self._by_work and step > 0:
            f_now = self._work_forces(x, v)
            self._work += 0.5 * float(np.vdot(self._f_prev + f_now, x - self._x_prev))
            self._x_prev, self._f_prev = x, f_now

    def frame(self, step: int, x: NDArray[np.float64], v: NDArray[np.float64]) -> _Frame:
        """The frame of (x, v) at ``step``, after :meth:`advance` has reached it."""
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


#: Default method of a scene without settings: the workhorse of particle codes.
DEFAULT_METHOD = "symplectic_euler"
#: Default duration of a scene without settings, in periods of its slowest oscillating mode.
DEFAULT_PERIODS = 10


def _run_settings(
    scene: Scene,
    method: str | None,
    dt: float | str | None,
    duration: float | None,
    params: Mapping[str, float] | None,
) -> tuple[Any, float | str, float, dict[str, Any] | None]:
    """The integrator, the step (or ``"auto"``), the duration and the defaults chosen.

    Arguments over ``[integrator]``; when neither gives any of the three, the
    defaults of :func:`simulate` (``defaults`` is then the dict of them).
    """
    from dampstab import integrators

    settings = scene.integrator or IntegratorSettings()
    given = {
        "method": settings.method if method is None else method,
        "dt": settings.dt if dt is None else dt,
        "duration": settings.duration if duration is None else duration,
    }
    chosen: dict[str, Any] | None = None
    if all(value is None for value in given.values()):
        given["method"], given["dt"] = DEFAULT_METHOD, "auto"
        chosen = {"method": DEFAULT_METHOD, "dt": "auto", "duration": None}
    for name in ("method", "dt"):
        if given[name] is None:
            raise InvalidParameterError(
                f"{name} is required: pass {name}= or set [integrator] {name} in the scene"
            )
    integrator = integrators.get(given["method"], **dict(params or {}))
    step: float | str
    if isinstance(given["dt"], str) and given["dt"] == "auto":
        step = "auto"
    else:
        step = float(check_positive(as_finite_float(given["dt"], "dt"), "dt"))
    if chosen is not None:
        total = _default_duration(scene)
        chosen["duration"] = total
    elif given["duration"] is None:
        raise InvalidParameterError(
            "duration is required: pass duration= or set [integrator] duration in the scene"
        )
    else:
        total = float(check_positive(as_finite_float(given["duration"], "duration"), "duration"))
    return integrator, step, total, chosen


def _default_duration(scene: Scene) -> float:
    """``DEFAULT_PERIODS`` periods ``2π/ω`` of the slowest oscillating mode at t = 0."""
    from dampstab.regimes import Regime

    analysis = scene.analyze(methods=[])
    omega = np.asarray(analysis.natural_frequency, dtype=float)
    regimes = np.asarray(analysis.regimes)
    keep = (
        np.isfinite(omega)
        & (omega > 0)
        & (regimes != int(Regime.FREE))
        & (regimes != int(Regime.ILL_POSED))
    )
    if not keep.any():
        raise InvalidParameterError(
            "duration is required: the scene has no [integrator] table and no oscillating "
            "mode at t = 0 to take the default duration (10 periods of the slowest) from; "
            "pass duration="
        )
    slowest = float(omega[keep].min())
    return DEFAULT_PERIODS * 2.0 * math.pi / slowest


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


@dataclasses.dataclass(frozen=True, eq=False)
class _Start:
    """What a run measures before its first step."""

    meter: _EnergyMeter
    initial: _Frame
    energy_scale: float
    runaway_level: float
    max_energy_growth: float | None


def _prepare(
    scene: Scene,
    problem: Any,
    q: NDArray[np.float64],
    u: NDArray[np.float64],
    max_energy_growth: float | None,
) -> _Start:
    """Check the initial state and measure it: the energy meter, frame and scale."""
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
    return _Start(meter, initial, energy_scale, runaway_level, max_energy_growth)


def _state_failure(
    problem: Any,
    q_before: NDArray[np.float64],
    q: NDArray[np.float64],
    u: NDArray[np.float64],
    check_reversal: bool,
) -> str | None:
    """Why the state a step reached is a divergence (non-finite, a reversed spring), or None."""
    if not (np.isfinite(q).all() and np.isfinite(u).all()):
        return "non-finite positions or velocities"
    if check_reversal:
        # the stages' roots are checked (solve_stage), but a method's new position
        # can lie beyond its stage point (the midpoint rule's 2 x_m − x_n): a spring
        # reversed by the step is a step that did not follow the motion
        reversed_spring = problem.reversed_spring(q_before, q)
        if reversed_spring is not None:
            return (
                "the implicit step has no acceptable root: the new state's "
                f"{reversed_spring} at the start of the step; reduce the time step"
            )
    return None


def _energy_failure(current: _Frame, start: _Start, max_energy_growth: float | None) -> str | None:
    """The runaway-energy criterion of :func:`simulate` (or a non-finite energy), or None."""
    energy_gain = current.energy - start.initial.energy
    if not math.isfinite(energy_gain):
        return "non-finite energy"
    if energy_gain > start.runaway_level:
        return (
            f"runaway energy: E - E0 = {energy_gain:.3g} > G S = {start.runaway_level:.3g} "
            f"(G = max_energy_growth = {max_energy_growth:g}, "
            f"S = initial energy scale = {start.energy_scale:.3g})"
        )
    return None


# ---------------------------------------------------------------------------
# the driver


def simulate(
    scene: Scene,
    method: str | None = None,
    dt: float | str | None = None,
    duration: float | None = None,
    *,
    safety: float = 0.9,
    tol: float | None = None,
    max_dt: float | None = None,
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
    dt : float or "auto", optional
        Time step h > 0, or ``"auto"``: the step follows the stable step of the
        current linearization (and ``tol``; Notes). Default: the scene's
        ``[integrator] dt``.
    duration : float, optional
        Simulated time > 0; a fixed step takes ``ceil(duration / dt)`` steps (a whole
        number of steps when ``duration / dt`` is one to 1e-9), so it ends at
        ``steps * dt >= duration``; ``dt="auto"`` ends exactly at ``duration``.
        Default: the scene's ``[integrator] duration``. When neither the arguments
        nor ``[integrator]`` give any of method, dt and duration, the run is
        symplectic Euler with ``dt="auto"`` for 10 periods ``2π/ω`` of the slowest
        oscillating mode at t = 0 (the smallest positive natural frequency of a mode
        neither free nor ill-posed; for a sparse analysis of a large scene, whose
        modes are only the candidate limiting ones, the slowest of those -- a shorter
        run); ``Trajectory.defaults`` names them.
    safety : float, optional
        ``dt="auto"`` only: the fraction in (0, 1) of the stable step taken (0.9).
    tol : float, optional
        ``dt="auto"`` only: a local error tolerance in (0, 1) that limits the step
        further (Notes); None (default): stability control alone.
    max_dt : float, optional
        ``dt="auto"`` only: the largest step allowed (needed, or ``tol``, for a
        method that is unconditionally stable on the scene).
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
        If dt, duration, record_every, max_energy_growth, max_steps, safety, tol or
        max_dt is invalid or missing, tol or max_dt is given with a fixed dt, the run
        needs more than ``max_steps`` steps (fixed dt), or ``dt="auto"`` has no finite
        stable step at t = 0 and neither tol nor max_dt.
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
    larger and the criterion more lenient, never stricter. A fixed-step run measures
    the energy at every recorded frame and every :data:`ENERGY_EVERY` (16) steps, so
    a runaway is stopped at most 15 steps after it crosses ``G S``; the other
    criteria, and the momentum drift, at every step.

    **Adaptive steps** (``dt="auto"``). With ``K̃ = M^{-1/2}(−F_x)M^{-1/2}`` and
    ``C̃ = M^{-1/2}(−F_v)M^{-1/2}`` at the state of step n, the rule is:

    1. At t = 0, and whenever ``δ_n > δ* = (1 − safety)/2`` (0.05 at the default
       0.9), the scene is analysed at the current state,
       ``analyze_scene(scene, x_n, v_n, methods={method: params})``, giving the
       reference limit ``L_ref`` (its ``stable_step``), ``K̃_ref``, ``C̃_ref``,
       ``ω_ref² = omega_max²`` and ``c_ref`` (the largest modal damping rate ``−a_v``).
    2. Before every step, ``δ_n = max(‖K̃_n − K̃_ref‖ / ω_ref², ‖C̃_n − C̃_ref‖ / c_ref)``
       with ``‖·‖ = min(‖·‖_F, √(‖·‖₁‖·‖_∞))``, an upper bound of the spectral norm
       (one Jacobian assembly, O(nnz); a change from zero is infinite).
    3. ``dt_n = min(safety · L_ref, dt_tol, max_dt, t_end − t_n)``.
    4. The state the step reaches is checked the same way (steps 1–2 at ``n + 1``): if
       ``dt_n`` is above ``safety`` times its limit, the step is rejected (counted in
       ``rejected_steps``) and retried from ``(x_n, v_n)`` with that smaller step. A
       soft start -- pressure clamped at zero, a contact about to close -- cannot launch
       a step that the state it reaches cannot take (on the PySPH column collapse of
       the benchmarks the energy then rises no more than PySPH's).

    Why the current limit ``L_n`` is not exceeded: for a symmetric undamped
    linearization and the explicit methods, whose limit is ``κ/ω_max`` (κ = 2 for
    symplectic Euler, Verlet, central difference), Weyl's inequality gives
    ``ω_n² ≤ ω_ref² + ‖K̃_n − K̃_ref‖₂ ≤ (1 + δ*) ω_ref²``, so
    ``dt_n ≤ safety·√(1 + δ*)·L_n`` (0.922 L_n at safety 0.9) -- the limit can shrink
    between analyses by at most that margin. Where the per-mode limit decreases with
    stiffness and damping and scales as 1/rate (``L(s²K̃, sC̃) = L(K̃, C̃)/s``), the same
    argument with ``s = 1 + δ*`` gives ``dt_n ≤ safety·(1 + δ*)·L_n`` (0.945 L_n) with
    damping. Both factors are below 1 for every safety in (0, 1). The limit of a
    state is that of the linearization at the step's start (as for a fixed step);
    a re-analysis also lets the step grow when the scene softens.

    ``tol`` adds an accuracy control by step doubling: a step ``h`` and two steps
    ``h/2`` from the same ``(x, v)`` give the error estimate
    ``e = 2^p (y_h − y_{h/2}) / (2^p − 1)`` (``p`` the method's order) of the kept step
    ``y_h``, measured as ``err = max(‖e_x‖_∞/ℓ, ‖e_v‖_∞/ν)/tol`` with ``ℓ`` the
    diagonal of the initial bounding box and ``ν`` the largest of ``‖v‖_∞`` before
    and after the step and ``ℓ/duration``. A step with ``err > 1`` is rejected
    (counted in ``rejected_steps``) and retried; the next step is
    ``h·min(5, max(0.2, 0.9·err^(−1/(p+1))))`` (never above the stability cap).

    A change of step restarts the methods with history from ``(x_n, v_n)``: BDF2
    with its backward-Euler starter, HHT and generalized-α with the consistent
    acceleration ``a(x_n, v_n)``. They keep their step (no restart) while the
    allowed step stays within ``[1, 1.25)`` times it. For BDF2 the two half steps
    start afresh, so its error estimate includes the starter's ``O(h²)`` local
    error: conservative. ``max_steps`` caps the steps taken (a run that needs more
    stops as diverged).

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

    With ``dt="auto"`` the step is 0.9 of the stable step ``2/ω = 2``:

    >>> auto = simulate(scene, "symplectic_euler", dt="auto", duration=2 * np.pi)
    >>> round(auto.dt, 12), auto.steps, auto.reanalyses, auto.duration == 2 * np.pi
    (1.8, 4, 1, True)
    """
    from dampstab import integrators

    integrator, step_size, total, defaults = _run_settings(scene, method, dt, duration, params)
    method = integrator.name
    record_every = _check_step_count(record_every, "record_every")
    max_steps = _check_step_count(max_steps, "max_steps")
    if max_energy_growth is not None:
        max_energy_growth = float(check_positive(max_energy_growth, "max_energy_growth"))
    if step_size == "auto":
        safety, tol, max_dt = _check_auto_options(safety, tol, max_dt)
        return _simulate_auto(
            scene,
            integrator,
            total,
            safety=safety,
            tol=tol,
            max_dt=max_dt,
            record_every=record_every,
            max_energy_growth=max_energy_growth,
            raise_on_divergence=raise_on_divergence,
            progress=progress,
            max_steps=max_steps,
            defaults=defaults,
        )
    for option, value in (("tol", tol), ("max_dt", max_dt)):
        if value is not None:
            raise InvalidParameterError(f"{option} applies to dt='auto' only, not to a fixed dt")
    dt = float(step_size)
    steps = number_of_steps(total, dt)
    method_params = types.MappingProxyType(dict(integrator.params))

    problem = scene.problem()
    q, u = problem.initial_state()
    start = _prepare(scene, problem, q, u, max_energy_growth)
    initial, meter, energy_scale = start.initial, start.meter, start.energy_scale
    x0 = initial.x
    _check_recording_fits(steps, record_every, *x0.shape)  # (its advice first: record_every)
    _check_max_steps(steps, max_steps)  # before the first step or frame
    recorder = _Recorder(_frame_steps(steps, record_every), *x0.shape)
    recorder.add(initial)

    current = initial  # the last measured state
    last: tuple[int, Any, Any] | None = None  # the last finite state (step, x, v)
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
                failure = _state_failure(problem, q_before, q, u, check_reversal)
                if failure is not None:
                    break
                x_k, v_k = problem.positions(q), problem.velocities(u)
                meter.advance(k, x_k, v_k)
                last = (k, x_k, v_k)
                momentum_drift = max(
                    momentum_drift,
                    float(np.linalg.norm(scene.masses @ v_k - initial.momentum)),
                )
                # the energies (a potential is a pass over the forces' geometry) only where
                # they are needed: every ENERGY_EVERY-th step for the runaway test, the frames
                if k % ENERGY_EVERY and not recorder.wants(k) and k != steps:
                    continue
                current = meter.frame(k, x_k, v_k)
                failure = _energy_failure(current, start, max_energy_growth)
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
        if last is not None and last[0] != current.step:
            # the last finite state, measured -- unless the scene rejects it (a spring of zero
            # length): then the partial run ends at the last state that was measured
            with suppress(DampstabError), np.errstate(over="ignore", invalid="ignore"):
                current = meter.frame(*last)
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


# ---------------------------------------------------------------------------
# dt = "auto": the stability and accuracy control

#: Largest factor by which the accuracy control grows the step from one step to the next.
_FACMAX = 5.0
#: Smallest factor by which it shrinks it (a rejected step is retried at least this much larger).
_FACMIN = 0.2
#: The controller's safety factor on ``(tol/err)^(1/(p+1))``.
_CONTROLLER_SAFETY = 0.9
#: A method with history (state_size > 2) keeps its step while the allowed step stays
#: below this multiple of it: each change restarts it (BDF2: a backward-Euler step).
_HISTORY_KEEP = 1.25
#: Remaining time below which (relative to the duration) the run counts as finished.
_END_RTOL = 1e-12


def reanalysis_threshold(safety: float) -> float:
    """The Jacobian change ``δ* = (1 − safety)/2`` that triggers a new analysis.

    See Notes of :func:`simulate`: with ``δ ≤ δ*`` a step ``safety · L_ref`` stays
    below the current limit ``L`` (``safety·√(1 + δ*) < 1`` and ``safety·(1 + δ*) < 1``).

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
    data = np.abs(matrix.data)
    frobenius = float(np.sqrt(np.sum(data * data)))
    rows = float(np.max(np.abs(matrix).sum(axis=1)))
    cols = float(np.max(np.abs(matrix).sum(axis=0)))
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
        import scipy.sparse as sp

        self._sp = sp
        self._scene = scene
        self._problem = problem
        self._method = {integrator.name: dict(integrator.params)}
        self._name = integrator.name
        self.safety = safety
        self.threshold = reanalysis_threshold(safety)
        self._inv_sqrt_mass = sp.diags(1.0 / np.sqrt(problem.mass))
        self.analyses = 0
        self.limit = math.inf
        self._checked: tuple[Any, Any] = (None, None)  # the state the limit was checked at
        self.kind = ""
        self.omega_max = 0.0

    def _scaled(self, q: NDArray[np.float64], u: NDArray[np.float64]) -> tuple[Any, Any]:
        f_x, f_v = self._problem.jacobians(q, u, exact=True)
        d = self._inv_sqrt_mass
        return (-(d @ f_x @ d)).tocsr(), (-(d @ f_v @ d)).tocsr()

    def analyse(self, q: NDArray[np.float64], u: NDArray[np.float64]) -> float:
        """Analyse the scene at ``(q, u)``; returns (and keeps) its stable step."""
        from dampstab.particles.analysis import analyze_scene
        from dampstab.regimes import Regime

        problem = self._problem
        analysis = analyze_scene(
            self._scene, problem.positions(q), problem.velocities(u), methods=self._method
        )
        self.analyses += 1
        self.limit = float(analysis.stable_step[self._name])
        self.kind = analysis.step_kind[self._name]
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


class _ListRecorder:
    """Frames of an adaptive run (its number of steps is not known in advance)."""

    def __init__(self, record_every: int) -> None:
        self.record_every = record_every
        self.frames: list[_Frame] = []
        self.times: list[float] = []

    @property
    def last_step(self) -> int:
        return self.frames[-1].step if self.frames else -1

    def add(self, frame: _Frame, time: float) -> None:
        self.frames.append(frame)
        self.times.append(time)

    def arrays(self) -> dict[str, NDArray[Any]]:
        frames = self.frames
        return {
            "step": np.array([f.step for f in frames], dtype=np.int64),
            "x": np.array([f.x for f in frames]),
            "v": np.array([f.v for f in frames]),
            "kinetic_energy": np.array([f.kinetic for f in frames]),
            "potential_energy": np.array([f.potential for f in frames]),
            "momentum": np.array([f.momentum for f in frames]),
        }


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
    import itertools

    from dampstab import integrators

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
                        # a change of step restarts the method from (x, v): BDF2 with its
                        # starter, the α methods with the consistent acceleration a(x, v)
                        step_state, state_step = integrator.start(problem, q, u, h), h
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
                    half = integrator.start(problem, q, u, 0.5 * h)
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
    except integrators.RejectedRootError as exc:
        failure = f"the implicit step has no acceptable root: {exc}"
    except integrators.NewtonConvergenceError as exc:
        failure = f"the implicit step failed: {exc}"
    except DampstabError as exc:
        failure = f"the step reached a state the scene rejects: {exc}"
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
