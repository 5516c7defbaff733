"""One run's bookkeeping, shared by the fixed-step and the ``dt="auto"`` drivers.

The energy meter and its frames, the energy scale of the runaway criterion, the
recorders of the frames (preallocated for a fixed step, a list for an adaptive
one), the check that a recording fits in memory, and the checks of each state a
step reaches (:func:`_state_failure`, :func:`_energy_failure`) -- the Notes of
:func:`~dampstab.particles.simulate` state the rules.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab import integrators
from dampstab._validation import DampstabError, InvalidParameterError

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene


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


def _read_only(array: NDArray[Any]) -> NDArray[Any]:
    array.flags.writeable = False
    return array


# ---------------------------------------------------------------------------
# checks of a run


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


#: What a step raises when it fails: Newton found no (acceptable) root, or the step reached a
#: state the scene rejects. The initial state passed every check before the first step, so
#: either is a failure of the run (a divergence), not bad input.
STEP_FAILURES = (integrators.NewtonConvergenceError, DampstabError)


def step_failure(exc: BaseException) -> str:
    """The divergence reason of an exception of :data:`STEP_FAILURES` raised by a step."""
    if isinstance(exc, integrators.RejectedRootError):
        return f"the implicit step has no acceptable root: {exc}"
    if isinstance(exc, integrators.NewtonConvergenceError):
        return f"the implicit step failed: {exc}"
    # e.g. a spring collapsed to zero length, a singular Newton matrix
    return f"the step reached a state the scene rejects: {exc}"
