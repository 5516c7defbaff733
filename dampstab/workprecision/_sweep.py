"""The entry point :func:`tradeoff`: read the inputs, plan, verify, recommend.

The sweep: plan the steps from the predictions (:mod:`~dampstab.workprecision._plan`),
rank by counted work, verify by running and recommend
(:mod:`~dampstab.workprecision._verify`). The inputs (a linear system or a scene, the
methods, the steps, the budgets) are checked here, before any work.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dampstab import integrators
from dampstab._validation import (
    InvalidParameterError,
    SceneError,
    as_finite_float,
    check_positive,
)
from dampstab.workprecision._constants import (
    DEFAULT_MAX_REFERENCE_STEPS,
    DEFAULT_MAX_STEPS,
    DEFAULT_RANGE_TARGET,
    DEFAULT_REPEATS,
    MAX_REPEATS,
    STEP_COUNT_LIMIT,
)
from dampstab.workprecision._linear import LinearCase, default_linear_duration
from dampstab.workprecision._plan import (
    _automatic_ladder,
    _given_counts,
    _Plan,
    _plan_scene,
    _search,
    _walk,
)
from dampstab.workprecision._results import (
    LinearSystem,
    TradeoffResult,
    pareto_front,
)
from dampstab.workprecision._scene import SceneCase
from dampstab.workprecision._verify import _recommend, _Verifier

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

#: ``verify`` values: run every candidate, or only the recommendation and its neighbours.
VERIFY_CHOICES = ("auto", "all", "neighbours")


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------


def _as_linear_system(value: Any) -> LinearSystem | None:
    if isinstance(value, LinearSystem):
        return value
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return LinearSystem(value[0], value[1])
    return None


def _bounded_int(value: Any, name: str, limit: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidParameterError(f"{name} must be an integer >= 1, got {value!r}")
    if value > limit:
        raise InvalidParameterError(f"{name} must be at most {limit:.3g}, got {value}")
    return int(value)


def _steps_for(steps: Any, names: Sequence[str]) -> dict[str, list[float] | None]:
    if steps is None:
        return {name: None for name in names}
    if isinstance(steps, Mapping):
        unknown = sorted(set(map(str, steps)) - set(names))
        if unknown:
            raise InvalidParameterError(
                f"steps names method(s) not in methods: {', '.join(unknown)}"
            )
        raw = {name: steps.get(name) for name in names}
    else:
        raw = {name: steps for name in names}
    out: dict[str, list[float] | None] = {}
    for name, value in raw.items():
        if value is None:
            out[name] = None
            continue
        arr = np.atleast_1d(check_positive(value, "steps")).astype(float)
        if arr.ndim != 1 or arr.size == 0:
            raise InvalidParameterError("steps must be a non-empty 1-D sequence of step sizes")
        out[name] = sorted({float(h) for h in arr}, reverse=True)
    return out


def _as_scene(value: Any) -> Scene | None:
    # particles (scipy): kept off a linear system's tradeoff
    from dampstab.particles import Scene, load_scene

    if isinstance(value, Scene):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_scene(value)
    return None


def _default_scene_duration(scene: Scene, case: SceneCase) -> float:
    settings = scene.integrator
    if settings is not None and settings.duration is not None:
        return float(settings.duration)
    a_x, a_v = case.mode_a_x, case.mode_a_v
    moving = a_x < 0
    if not np.any(moving):
        return 1.0
    slowest = int(np.argmax(np.where(moving, a_x, -np.inf)))
    return default_linear_duration(float(a_x[slowest]), float(a_v[slowest]))


# --------------------------------------------------------------------------------------------
# the entry point
# --------------------------------------------------------------------------------------------


def tradeoff(
    system_or_scene: Any,
    *,
    methods: Sequence[str] | Mapping[str, Mapping[str, float]] | None = None,
    steps: Sequence[float] | Mapping[str, Sequence[float]] | None = None,
    duration: float | None = None,
    x0: float | None = None,
    v0: float | None = None,
    tol: float | None = None,
    repeats: int = DEFAULT_REPEATS,
    max_steps: int = DEFAULT_MAX_STEPS,
    max_reference_steps: int = DEFAULT_MAX_REFERENCE_STEPS,
    verify: str = "auto",
    max_runs: int | None = None,
    time_budget: float | None = None,
    progress: Callable[[Sequence[Any]], Iterable[Any]] | None = None,
) -> TradeoffResult:
    """Predict every method's error over a range of steps, rank by counted work, verify by running.

    Parameters
    ----------
    system_or_scene : LinearSystem, (a_x, a_v), Scene, or path
        A linear system ``x'' = a_x x + a_v v``, a :class:`~dampstab.particles.Scene`,
        or the path of a scene file.
    methods : sequence of str or mapping of str to dict, optional
        Registry names, or names mapped to their parameters. Default: every method.
    steps : sequence of float or mapping of str to sequence, optional
        Steps to try (for every method, or per method); every one given is run.
        For a scene each is rounded to ``duration/N``, ``N = 2^k`` or ``3·2^k``.
        Default: automatic steps chosen from the predictions (Notes).
    duration : float, optional
        Simulated time T > 0. Default: :func:`default_linear_duration` (a scene:
        its ``[integrator] duration``, else that rule for its slowest mode).
    x0, v0 : float, optional
        Initial state of a linear system, default ``(1, 0)``; not for scenes.
    tol : float, optional
        Error tolerance (> 0). Without it the least work of a stable candidate wins.
    repeats : int, optional
        Timed runs per verified candidate (1 to :data:`MAX_REPEATS`); the median
        wall time is reported, never used to choose.
    max_steps : int, optional
        Most steps of a candidate (automatic or given), at most :data:`STEP_COUNT_LIMIT`.
    max_reference_steps : int, optional
        Most steps of a scene's reference run, at most :data:`STEP_COUNT_LIMIT`.
    verify : {"auto", "all", "neighbours"}, optional
        Which candidates are run: ``"all"``, or only the recommendation and its
        neighbours (``"neighbours"``); ``"auto"`` runs all for a linear system (a
        few milliseconds each) and for given ``steps``, the neighbours otherwise.
    max_runs : int, optional
        Most verification runs (a count, so the answer does not depend on the
        machine); the candidates not run are listed in ``notes`` and their
        ``status``. Default: no limit.
    time_budget : float, optional
        An explicit wall-time limit (seconds) on the verification runs: once spent,
        the remaining ones are not run and listed (the one option whose answer
        depends on the machine). Default: none.
    progress : callable, optional
        Wraps each list of verification runs (e.g. ``tqdm.tqdm``).

    Returns
    -------
    TradeoffResult

    Raises
    ------
    InvalidParameterError
        For a non-positive ``tol``, ``duration`` or step, a count out of range, a step
        or duration beyond the size limits (naming the option and the limit), a zero
        initial state, or ``x0``/``v0`` with a scene.
    UnknownMethodError
        For a method that is not in the registry.
    SceneError
        For an invalid scene file.

    Notes
    -----
    See the package docstring (:mod:`dampstab.workprecision`) for the error metric,
    the prediction and the cost model. **Automatic steps**: per method, counts
    ``N = T/dt`` from :func:`step_ladder` starting at the coarsest step below
    ``STABILITY_SAFETY`` times its stable step (and at least 8 steps). A linear
    system walks the ladder until the predicted error is below tol/2 twice; a
    scene searches for the coarsest count whose predicted error meets tol (a jump
    by the method's order, then back while the coarser count meets it).
    **Recommendation**: among the candidates that are stable, ran without failing
    and whose *measured* error meets ``tol``, the least model work per simulated
    second (ties: the larger step, then the order of ``methods``). With
    ``verify="neighbours"`` the candidates predicted to meet ``tol`` are ranked by
    work; the cheapest is run with its coarser neighbour and the next method's
    candidate; if it fails, the next one (and that method's next finer step) is.

    Examples
    --------
    An undamped oscillator, ω = 2: symplectic Euler is stable for h < 2/ω = 1, so
    the step 1.2 is measured but never recommended.

    >>> result = tradeoff(LinearSystem(-4.0, 0.0), methods=["symplectic_euler"],
    ...                   steps=[1.2, 0.5, 0.1], duration=3.0)
    >>> [(c.dt, c.steps, c.stable) for c in result.candidates]
    [(1.2, 3, False), (0.5, 6, True), (0.1, 30, True)]
    >>> result.recommended.dt        # the least work of a stable one (no tol given)
    0.5
    """
    if tol is not None:
        tol = float(check_positive(as_finite_float(tol, "tol"), "tol"))
    repeats = _bounded_int(repeats, "repeats", MAX_REPEATS)
    max_steps = _bounded_int(max_steps, "max_steps", STEP_COUNT_LIMIT)
    max_reference_steps = _bounded_int(max_reference_steps, "max_reference_steps", STEP_COUNT_LIMIT)
    if max_runs is not None:
        max_runs = _bounded_int(max_runs, "max_runs", STEP_COUNT_LIMIT)
    if time_budget is not None:
        time_budget = float(
            check_positive(as_finite_float(time_budget, "time_budget"), "time_budget")
        )
    if verify not in VERIFY_CHOICES:
        raise InvalidParameterError(
            f"verify must be one of {', '.join(VERIFY_CHOICES)}, got {verify!r}"
        )
    if duration is not None:
        duration = float(check_positive(as_finite_float(duration, "duration"), "duration"))
    method_params = integrators.method_parameters(methods, at_least_one=True)
    instances = {name: integrators.get(name, **params) for name, params in method_params.items()}
    full_params = {
        name: types.MappingProxyType(
            {f.name: getattr(inst, f.name) for f in dataclasses.fields(inst) if f.init}
        )
        for name, inst in instances.items()
    }
    given_steps = _steps_for(steps, list(method_params))

    system = _as_linear_system(system_or_scene)
    case: LinearCase | SceneCase
    if system is not None:
        x0 = 1.0 if x0 is None else as_finite_float(x0, "x0")
        v0 = 0.0 if v0 is None else as_finite_float(v0, "v0")
        if x0 == 0 and v0 == 0:
            raise InvalidParameterError(
                "x0 and v0 are both zero: the exact solution is x = 0 and the relative error "
                "is undefined"
            )
        if duration is None:
            duration = default_linear_duration(system.a_x, system.a_v)
            if not (math.isfinite(duration) and duration > 0):
                raise InvalidParameterError(
                    f"the default duration (a few of the slowest time scales of a_x = "
                    f"{system.a_x:g}, a_v = {system.a_v:g}) is {duration:g}, not a finite "
                    "time: give duration"
                )
        case = LinearCase(system, x0, v0, duration)
    else:
        scene = _as_scene(system_or_scene)
        if scene is None:
            raise InvalidParameterError(
                "system_or_scene must be a LinearSystem, an (a_x, a_v) pair, a Scene or a scene "
                f"file path, got {type(system_or_scene).__name__}"
            )
        if x0 is not None or v0 is not None:
            raise InvalidParameterError(
                "x0 and v0 apply to linear systems; a scene has its own initial state"
            )
        if scene.problem().size == 0:
            raise SceneError(f"{scene.source or '<scene>'}: particles: every particle is pinned")
        case = SceneCase(scene, 1.0)
        case.duration = _default_scene_duration(scene, case) if duration is None else duration
        if not (math.isfinite(case.duration) and case.duration > 0):
            raise InvalidParameterError(
                f"the scene's default duration is {case.duration:g}, not a finite time: "
                "give duration"
            )
        case.prepare_stability(full_params)
    target = DEFAULT_RANGE_TARGET if tol is None else tol

    plans: list[_Plan] = []
    for index, name in enumerate(method_params):
        plan = _Plan(
            name,
            index,
            full_params[name],
            instances[name],
            case.max_stable_step(name, full_params[name]),
            [],
            [],
        )
        if given_steps[name] is not None:
            plan.given = True
            _given_counts(case, plan, given_steps[name], max_steps)
        else:
            plan.ladder = _automatic_ladder(case, plan, max_steps)
            if plan.ladder and case.kind == "linear":
                _walk(case, plan, target, max_steps)
        plans.append(plan)
    if case.kind == "scene":
        if case.prediction == "none":
            for plan in plans:
                if plan.ladder and not plan.given:
                    _search(case, plan, target, max_steps)
        else:
            _plan_scene(case, plans, target, max_steps)

    verifier = _Verifier(
        case, plans, tol, repeats, max_runs, time_budget, progress, max_reference_steps, full_params
    )
    run_all = verify == "all" or (
        verify == "auto"
        and (case.kind == "linear" or case.prediction == "none" or any(p.given for p in plans))
    )
    if run_all:
        verifier.run_everything()
    else:
        verifier.run_neighbours()
    candidates = verifier.candidates()
    notes = list(case.notes) + [note for p in plans for note in p.notes] + verifier.notes
    if isinstance(case, SceneCase) and case._scale == 0:
        raise InvalidParameterError(
            f"{case.scene.source or 'the scene'} does not move from its initial state: "
            "the relative error is undefined"
        )
    recommended, reason, margin = _recommend(candidates, tol, notes, verifier.budget_note)
    n_modes = int(np.size(case.mode_a_x))
    mode_errors = np.array(
        [case.mode_errors.get((c.method, c.steps), np.full(n_modes, math.nan)) for c in candidates],
        dtype=float,
    ).reshape(len(candidates), n_modes)
    return TradeoffResult(
        candidates=tuple(candidates),
        recommended=recommended,
        reason=reason,
        margin=margin,
        pareto=pareto_front(candidates),
        tol=tol,
        duration=float(case.duration),
        kind=case.kind,
        system=system,
        x0=x0 if system is not None else None,
        v0=v0 if system is not None else None,
        reference=case.reference,
        reference_error=float(case.reference_error),
        mode_a_x=np.array(case.mode_a_x, dtype=float),
        mode_a_v=np.array(case.mode_a_v, dtype=float),
        mode_errors=mode_errors,
        notes=tuple(notes),
        work_model=types.MappingProxyType(case.work_model.weights()),
        prediction=case.prediction,
    )
