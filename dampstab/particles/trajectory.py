"""What a run of :func:`~dampstab.particles.simulate` returns, or raises.

:class:`Trajectory` holds the recorded frames (times, positions, velocities,
energies, momenta) of a run, complete or partial; :class:`SimulationDiverged`
carries the partial trajectory of a run that diverged. Both are importable from
:mod:`dampstab.particles.simulate` and :mod:`dampstab.particles` too.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SimulationDiverged", "Trajectory"]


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
        has done since t = 0 (see Notes of :func:`~dampstab.particles.simulate`).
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
        The settings :func:`~dampstab.particles.simulate` chose itself (``method``, ``dt``,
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
