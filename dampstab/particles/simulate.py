"""Time stepping of a particle scene with the registry's integrators.

:func:`simulate` advances a :class:`~dampstab.particles.Scene` with one of the
integrator objects of :data:`dampstab.integrators.METHODS` -- the very objects
whose amplification matrices the stability analysis uses -- through the
scene's problem adapter over its free (unpinned) degrees of freedom. So the
predicted stable step and the simulation cannot disagree about the method.

The loop is one Python iteration per time step; everything inside a step is
vectorized over particles, springs and degrees of freedom.

This module holds the entry point and the fixed-step driver; the ``dt="auto"``
driver is in :mod:`dampstab.particles._adaptive`, a run's bookkeeping (energies,
frames, recorders, the checks of each state) in :mod:`dampstab.particles._run`, and
the result, :class:`Trajectory` and :class:`SimulationDiverged`, in
:mod:`dampstab.particles.trajectory`.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable, Iterable, Mapping
from contextlib import suppress
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab import integrators
from dampstab._validation import (
    DampstabError,
    InvalidParameterError,
    as_finite_float,
    check_positive,
)
from dampstab.particles._adaptive import _check_auto_options, _simulate_auto, reanalysis_threshold
from dampstab.particles._run import (
    STEP_FAILURES,
    _check_recording_fits,
    _energy_failure,
    _prepare,
    _read_only,
    _Recorder,
    _state_failure,
    step_failure,
)
from dampstab.particles.scene import IntegratorSettings
from dampstab.particles.trajectory import SimulationDiverged, Trajectory
from dampstab.regimes import Regime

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

    On a change of step BDF2 re-places its history at the new step (the quadratic
    through its last two points and the derivative at the last,
    :meth:`Integrator.change_step <dampstab.integrators.Integrator.change_step>`: it stays
    second order, its two half steps start from that history too, and its step grows by
    at most ``max_step_growth`` = 1.5 per step, which keeps the re-placed history
    zero-stable; until a first step is accepted it restarts with its starter); HHT and
    generalized-α restart from ``(x_n, v_n)`` with the consistent acceleration
    ``a(x_n, v_n)``. The methods with history keep their step while the allowed step
    stays within ``[1, 1.25)`` times it. ``max_steps`` caps the steps taken (a run
    that needs more stops as diverged).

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
    except STEP_FAILURES as exc:
        failure = step_failure(exc)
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
