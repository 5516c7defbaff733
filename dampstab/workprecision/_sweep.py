"""The sweep: plan the steps from the predictions, rank by counted work, verify by running."""

from __future__ import annotations

import dataclasses
import math
import os
import time
import types
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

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
    MIN_STEPS,
    PREDICTION_SIZE_LIMIT,
    RUNNER_UP_WORK_RATIO,
    SEARCH_WORK_RATIO,
    STABILITY_SAFETY,
    STEP_COUNT_LIMIT,
    USELESS_ERROR,
)
from dampstab.workprecision._linear import LinearCase, default_linear_duration
from dampstab.workprecision._results import (
    NOT_RUN,
    OK,
    Candidate,
    LinearSystem,
    TradeoffResult,
    pareto_front,
    step_ladder,
    usable,
)
from dampstab.workprecision._scene import SceneCase

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

#: ``verify`` values: run every candidate, or only the recommendation and its neighbours.
VERIFY_CHOICES = ("auto", "all", "neighbours")

#: Finer steps a method may add beyond its planned range when its candidates fail verification.
_EXTENSIONS = 2


@dataclasses.dataclass(eq=False)
class _Plan:
    """The steps chosen for one method, with the predictions made while choosing."""

    method: str
    index: int
    params: Mapping[str, float]
    integrator: Any
    max_stable_step: float
    counts: list[int]
    predicted: list[float]
    ladder: list[int] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    given: bool = False
    #: the step of a count where it is not ``duration / count`` (a given linear step)
    given_dts: dict[int, float] = dataclasses.field(default_factory=dict)

    def dt(self, duration: float, n: int) -> float:
        return self.given_dts.get(n, duration / n)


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
# planning the steps from the predictions
# --------------------------------------------------------------------------------------------


def _nearest_ladder_count(count: float) -> int:
    """The ladder count (``2^k`` or ``3·2^k``) closest to ``count`` in ratio."""
    top = max(2, 2 * int(math.ceil(count)))
    ladder = step_ladder(max(1, top // 4), top)
    return min(ladder, key=lambda n: (abs(math.log(n / count)), n))


def _given_counts(case: Any, plan: _Plan, given: Sequence[float], max_steps: int) -> None:
    from dampstab.particles.simulate import number_of_steps

    duration = case.duration
    for dt in given:
        ratio = duration / dt
        if not ratio <= max_steps:
            raise InvalidParameterError(
                f"steps: dt = {dt:.6g} needs {ratio:.6g} steps over duration {duration:.6g}, "
                f"more than max_steps = {max_steps} (raise max_steps, at most "
                f"{STEP_COUNT_LIMIT:.3g}, or give a larger step)"
            )
        # a scene's step times must be reference step times: a ladder count
        if case.kind == "scene":
            n = _nearest_ladder_count(ratio)
        else:
            n = number_of_steps(duration, dt)
            plan.given_dts[n] = float(dt)
        if not case.prediction_fits(plan.integrator, n):
            raise InvalidParameterError(
                f"steps: dt = {dt:.6g} ({n} steps) makes a prediction larger than "
                f"{PREDICTION_SIZE_LIMIT:.3g} entries (steps x modes x state): give a larger step"
            )
        plan.counts.append(n)
    plan.counts = sorted(set(plan.counts))
    plan.predicted = [_predict(case, plan, n) for n in plan.counts]


def _predict(case: Any, plan: _Plan, n: int) -> float:
    return float(case.predict(plan.method, plan.integrator, plan.params,
                              plan.dt(case.duration, n), n))


def _automatic_ladder(case: Any, plan: _Plan, max_steps: int) -> list[int]:
    limit = plan.max_stable_step
    if not limit > 0:
        plan.notes.append(f"{plan.method}: unstable at every step for this system "
                          "(no automatic steps)")
        return []
    n_min = float(MIN_STEPS)
    if math.isfinite(limit):
        with np.errstate(over="ignore"):
            needed = case.duration / (STABILITY_SAFETY * limit)
        if not needed <= max_steps:  # also inf: no ceil of an unrepresentable count
            plan.notes.append(
                f"{plan.method}: a stable step (< {limit:.3g}) needs more than max_steps = "
                f"{max_steps} steps over duration {case.duration:.3g}")
            return []
        n_min = max(n_min, math.ceil(needed))
    ladder = [n for n in step_ladder(int(n_min), max_steps)
              if case.prediction_fits(plan.integrator, n)]
    if not ladder:
        plan.notes.append(
            f"{plan.method}: a stable step needs more steps than max_steps = {max_steps} or "
            f"than a prediction within {PREDICTION_SIZE_LIMIT:.3g} entries allows")
    return ladder


def _walk(case: Any, plan: _Plan, target: float, max_steps: int) -> None:
    """The linear system's range: the ladder from the coarsest stable step down (cheap)."""
    below = 0
    for n in plan.ladder:
        error = _predict(case, plan, n)
        plan.counts.append(n)
        plan.predicted.append(error)
        below = below + 1 if error <= 0.5 * target else 0
        if below >= 2:
            break
    useful = [i for i, e in enumerate(plan.predicted) if e <= USELESS_ERROR]
    start = max(0, useful[0] - 1) if useful else 0
    plan.counts, plan.predicted = plan.counts[start:], plan.predicted[start:]
    if plan.predicted and min(plan.predicted) > target:
        plan.notes.append(
            f"{plan.method}: the predicted error only reaches {min(plan.predicted):.3g} within "
            f"max_steps = {max_steps} steps, above {target:.3g}")


def _first_estimate(case: Any, plan: _Plan, target: float) -> tuple[float, float]:
    """A method's first prediction (its coarsest stable count) and the work it extrapolates to."""
    e = _predict(case, plan, plan.ladder[0])
    n = float(plan.ladder[0])
    if e > target:
        n *= 1.1 * (e / target) ** (1.0 / max(1, int(plan.integrator.order))) \
            if math.isfinite(e) else 2.0
    count = int(min(n, 2.0**62))
    model = case.model_counts(plan.integrator, count)
    return e, case.work_model.per_step(model) * n / case.duration


def _plan_scene(case: Any, plans: Sequence[_Plan], target: float, max_steps: int) -> None:
    """Search the methods from the least estimated work up; skip the hopeless ones."""
    estimates = {}
    for plan in plans:
        if plan.ladder and not plan.given:
            estimates[plan.method] = _first_estimate(case, plan, target)
    best = math.inf
    for plan in sorted((p for p in plans if p.method in estimates),
                       key=lambda p: (estimates[p.method][1], p.index)):
        first, work = estimates[plan.method]
        if work > SEARCH_WORK_RATIO * best:
            plan.counts, plan.predicted = [plan.ladder[0]], [first]
            plan.notes.append(
                f"{plan.method}: not searched further: its predicted error {first:.3g} at "
                f"{plan.ladder[0]} steps extrapolates to {work / best:.3g}x the least work "
                f"found (searched within {SEARCH_WORK_RATIO:g}x)")
            continue
        _search(case, plan, target, max_steps, {0: first})
        for n, e in zip(plan.counts, plan.predicted, strict=True):
            if e <= target:
                model = case.model_counts(plan.integrator, n)
                best = min(best, case.work_model.per_step(model) * n / case.duration)
                break


def _search(case: Any, plan: _Plan, target: float, max_steps: int,
            known: Mapping[int, float] | None = None) -> None:
    """A scene's range: the coarsest ladder count whose predicted error meets ``target``.

    From the coarsest stable count, jump to the count the method's order (or the
    observed rate of two predictions) says meets the target, then step back while the
    coarser count meets it too: a few predictions per method, and the candidate found
    has its coarser neighbour predicted (above the target, or unstable).
    """
    ladder = plan.ladder
    if case.prediction == "none":
        plan.counts = ladder[:3]
        plan.predicted = [math.nan] * len(plan.counts)
        return
    errors: dict[int, float] = dict(known or {})

    def error_at(i: int) -> float:
        if i not in errors:
            errors[i] = _predict(case, plan, ladder[i])
        return errors[i]

    order = max(1, int(plan.integrator.order))
    failing, meeting = -1, None
    i = 0
    reachable = True
    for _ in range(4 * len(ladder)):  # a bound; each pass evaluates a new count or stops
        e = error_at(i)
        if e <= target:
            meeting = i if meeting is None else min(meeting, i)
        else:
            failing = max(failing, i)
        if meeting is not None:
            if meeting - failing <= 1:
                break
            i = (failing + meeting) // 2  # bisect between the two
            continue
        # the count the order says meets the target (the observed rate where both errors
        # are in the asymptotic range), with 10 % to spare
        rate = float(order)
        known = sorted(j for j, v in errors.items() if 0 < v < 0.1 and j != i)
        if known and 0 < e < 0.1:
            j = known[-1]
            observed = math.log(errors[j] / e) / math.log(ladder[i] / ladder[j])
            if math.isfinite(observed):
                rate = min(max(observed, 0.75 * order), 2.0 * order + 1.0)
        need = ladder[i] * 1.1 * (e / target) ** (1.0 / rate) if 0 < e < math.inf \
            else 2.0 * ladder[i]
        if need > ladder[-1]:
            reachable = False
            plan.notes.append(
                f"{plan.method}: predicted error {e:.3g} at {ladder[i]} steps; order {rate:.3g} "
                f"puts {target:.3g} at about {need:.3g} steps, beyond max_steps = {max_steps} "
                "(not predicted further)")
            break
        i = next(j for j in range(i + 1, len(ladder)) if ladder[j] >= need)
    evaluated = sorted(errors)
    plan.counts = [ladder[j] for j in evaluated]
    plan.predicted = [errors[j] for j in evaluated]
    if meeting is None and reachable:
        best = min(plan.predicted) if plan.predicted else math.nan
        plan.notes.append(
            f"{plan.method}: the predicted error only reaches {best:.3g} within max_steps = "
            f"{max_steps} steps, above {target:.3g}")


def _extend(case: Any, plan: _Plan) -> int | None:
    """Predict the next finer ladder count of a plan (after a failed verification)."""
    finer = [n for n in plan.ladder if n > max(plan.counts)] if plan.counts else []
    if not finer or plan.given:
        return None
    n = finer[0]
    plan.counts.append(n)
    plan.predicted.append(_predict(case, plan, n))
    return n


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
    from dampstab import integrators

    if tol is not None:
        tol = float(check_positive(as_finite_float(tol, "tol"), "tol"))
    repeats = _bounded_int(repeats, "repeats", MAX_REPEATS)
    max_steps = _bounded_int(max_steps, "max_steps", STEP_COUNT_LIMIT)
    max_reference_steps = _bounded_int(max_reference_steps, "max_reference_steps",
                                       STEP_COUNT_LIMIT)
    if max_runs is not None:
        max_runs = _bounded_int(max_runs, "max_runs", STEP_COUNT_LIMIT)
    if time_budget is not None:
        time_budget = float(
            check_positive(as_finite_float(time_budget, "time_budget"), "time_budget"))
    if verify not in VERIFY_CHOICES:
        raise InvalidParameterError(f"verify must be one of {', '.join(VERIFY_CHOICES)}, "
                                    f"got {verify!r}")
    if duration is not None:
        duration = float(check_positive(as_finite_float(duration, "duration"), "duration"))
    method_params = integrators.method_parameters(methods, at_least_one=True)
    instances = {name: integrators.get(name, **params) for name, params in method_params.items()}
    full_params = {
        name: types.MappingProxyType(
            {f.name: getattr(inst, f.name) for f in dataclasses.fields(inst) if f.init})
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
                "is undefined")
        if duration is None:
            duration = default_linear_duration(system.a_x, system.a_v)
            if not (math.isfinite(duration) and duration > 0):
                raise InvalidParameterError(
                    f"the default duration (a few of the slowest time scales of a_x = "
                    f"{system.a_x:g}, a_v = {system.a_v:g}) is {duration:g}, not a finite "
                    "time: give duration")
        case = LinearCase(system, x0, v0, duration)
    else:
        scene = _as_scene(system_or_scene)
        if scene is None:
            raise InvalidParameterError(
                "system_or_scene must be a LinearSystem, an (a_x, a_v) pair, a Scene or a scene "
                f"file path, got {type(system_or_scene).__name__}")
        if x0 is not None or v0 is not None:
            raise InvalidParameterError(
                "x0 and v0 apply to linear systems; a scene has its own initial state")
        if scene.problem().size == 0:
            raise SceneError(f"{scene.source or '<scene>'}: particles: every particle is pinned")
        case = SceneCase(scene, 1.0)
        case.duration = _default_scene_duration(scene, case) if duration is None else duration
        if not (math.isfinite(case.duration) and case.duration > 0):
            raise InvalidParameterError(
                f"the scene's default duration is {case.duration:g}, not a finite time: "
                "give duration")
        case.prepare_stability(full_params)
    target = DEFAULT_RANGE_TARGET if tol is None else tol

    plans: list[_Plan] = []
    for index, name in enumerate(method_params):
        plan = _Plan(name, index, full_params[name], instances[name],
                     case.max_stable_step(name, full_params[name]), [], [])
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

    verifier = _Verifier(case, plans, tol, repeats, max_runs, time_budget, progress,
                         max_reference_steps, full_params)
    run_all = verify == "all" or (verify == "auto" and (
        case.kind == "linear" or case.prediction == "none" or any(p.given for p in plans)))
    if run_all:
        verifier.run_everything()
    else:
        verifier.run_neighbours()
    candidates = verifier.candidates()
    notes = list(case.notes) + [note for p in plans for note in p.notes] + verifier.notes
    if isinstance(case, SceneCase) and case._scale == 0:
        raise InvalidParameterError(
            f"{case.scene.source or 'the scene'} does not move from its initial state: "
            "the relative error is undefined")
    recommended, reason, margin = _recommend(candidates, tol, notes, verifier.budget_note)
    n_modes = int(np.size(case.mode_a_x))
    mode_errors = np.array(
        [case.mode_errors.get((c.method, c.steps), np.full(n_modes, math.nan))
         for c in candidates], dtype=float).reshape(len(candidates), n_modes)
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


# --------------------------------------------------------------------------------------------
# verification and the recommendation
# --------------------------------------------------------------------------------------------


class _Verifier:
    """Runs candidates against the reference, within the user's run budget."""

    def __init__(self, case: Any, plans: list[_Plan], tol: float | None, repeats: int,
                 max_runs: int | None, time_budget: float | None, progress: Any,
                 max_reference_steps: int, full_params: Mapping[str, Any]) -> None:
        self.case, self.plans, self.tol, self.repeats = case, plans, tol, repeats
        self.max_runs, self.time_budget, self.progress = max_runs, time_budget, progress
        self.max_reference_steps, self.full_params = max_reference_steps, full_params
        self.runs: dict[tuple[str, int], Any] = {}
        self.skipped: dict[tuple[str, int], str] = {}
        self.notes: list[str] = []
        self.budget_note = ""
        self._begin = time.perf_counter()
        self._stable: dict[tuple[str, int], bool] = {}

    # -- candidates -------------------------------------------------------------------------

    def stable(self, plan: _Plan, n: int) -> bool:
        key = (plan.method, n)
        if key not in self._stable:
            dt = plan.dt(self.case.duration, n)
            flag = bool(self.case.stable(plan.method, plan.params, np.asarray([dt]))[0])
            self._stable[key] = flag and dt < plan.max_stable_step
        return self._stable[key]

    def candidate(self, plan: _Plan, n: int) -> Candidate:
        dt = plan.dt(self.case.duration, n)
        predicted = plan.predicted[plan.counts.index(n)]
        run = self.runs.get((plan.method, n))
        model = self.case.model_counts(plan.integrator, n)
        work = self.case.work_model.per_step(model) / dt
        cls = type(plan.integrator)
        common = dict(method=plan.method, dt=float(dt), predicted_error=float(predicted),
                      force_evaluations=int(cls.force_evaluations),
                      linear_solves=int(cls.linear_solves), stable=self.stable(plan, n),
                      steps=int(n), max_stable_step=float(plan.max_stable_step),
                      params=plan.params, work_per_simulated_second=float(work))
        if run is None:
            why = self.skipped.get((plan.method, n))
            return Candidate(measured_error=math.nan, seconds_per_simulated_second=math.nan,
                             verified=False, counts=model,
                             status=NOT_RUN if why is None else f"{NOT_RUN}: {why}", **common)
        return Candidate(measured_error=float(run.error),
                         seconds_per_simulated_second=float(run.seconds_per_simulated_second),
                         timing_spread=float(run.spread), verified=True, counts=run.counts,
                         status=run.status, **common)

    def candidates(self) -> list[Candidate]:
        return [self.candidate(p, n) for p in self.plans for n in sorted(p.counts)]

    # -- running ----------------------------------------------------------------------------

    def _ensure_reference(self, wanted: Sequence[tuple[_Plan, int]]) -> None:
        if self.case.kind != "scene":
            return
        counts = {n for _, n in wanted} | {n for (_, n) in self.runs}
        if all(self.case.covers(n) for n in counts):
            return
        self.case.build_reference(sorted(counts), self.full_params, self.tol,
                                  self.max_reference_steps)

    def run(self, wanted: Sequence[tuple[_Plan, int]],
            also_cover: Sequence[tuple[_Plan, int]] = ()) -> None:
        """Run the (plan, count) pairs not yet run, within the budget."""
        todo = [(p, n) for p, n in dict.fromkeys(wanted) if (p.method, n) not in self.runs]
        if not todo:
            return
        self._ensure_reference(todo + list(also_cover))
        for plan, n in (self.progress(todo) if self.progress is not None else todo):
            key = (plan.method, n)
            if self.max_runs is not None and len(self.runs) >= self.max_runs:
                self.skipped[key] = f"max_runs = {self.max_runs} reached"
                self.budget_note = f"the run budget max_runs = {self.max_runs} was used up"
                continue
            if (self.time_budget is not None
                    and time.perf_counter() - self._begin > self.time_budget):
                self.skipped[key] = f"time_budget = {self.time_budget:g} s spent"
                self.budget_note = f"the time budget of {self.time_budget:g} s was spent"
                continue
            self.runs[key] = self.case.measure(plan.integrator, plan.dt(self.case.duration, n),
                                               n, self.repeats)
        skipped = [f"{p.method} at {n} steps" for p, n in todo if (p.method, n) in self.skipped]
        if skipped:
            self.notes.append(f"not run ({self.budget_note}): " + ", ".join(skipped))

    def run_everything(self) -> None:
        self.run([(p, n) for p in self.plans for n in sorted(p.counts)])

    def meets(self, plan: _Plan, n: int, *, predicted: bool) -> bool:
        if not self.stable(plan, n):
            return False
        if predicted:
            error = plan.predicted[plan.counts.index(n)]
            if math.isnan(error):
                return self.tol is None
        else:
            run = self.runs.get((plan.method, n))
            if run is None or run.status != OK:
                return False
            error = run.error
        return math.isfinite(error) and (self.tol is None or error <= self.tol)

    def _choice(self, plan: _Plan, after: int = 0) -> int | None:
        """The coarsest count (above ``after``) predicted to meet the tolerance."""
        for n in sorted(plan.counts):
            if n > after and self.meets(plan, n, predicted=True):
                return n
        return None

    def _work(self, plan: _Plan, n: int) -> tuple[float, float, int]:
        model = self.case.model_counts(plan.integrator, n)
        return (self.case.work_model.per_step(model) / plan.dt(self.case.duration, n), 1.0 / n,
                plan.index)

    def run_neighbours(self) -> None:
        """Rank each method's predicted choice by work; run the cheapest and its neighbours."""
        queue = [(p, n) for p in self.plans if (n := self._choice(p)) is not None]
        extensions = {p.method: 0 for p in self.plans}
        while queue:
            queue.sort(key=lambda item: self._work(*item))
            plan, n = queue.pop(0)
            wanted = [(plan, n)]
            coarser = [m for m in plan.counts if m < n]
            if coarser and self.stable(plan, max(coarser)):
                wanted.append((plan, max(coarser)))
            if queue:
                ratio = self._work(*queue[0])[0] / self._work(plan, n)[0]
                if ratio <= RUNNER_UP_WORK_RATIO:
                    wanted.append(queue[0])
                else:
                    other, m = queue[0]
                    self.skipped.setdefault(
                        (other.method, m),
                        f"the next method's candidate; its work is {ratio:.3g}x the "
                        f"cheapest's (verified only within {RUNNER_UP_WORK_RATIO:g}x)")
            # the reference also covers the next finer step (run if this one fails)
            finer_count = [m for m in plan.counts + plan.ladder if m > n]
            self.run(wanted, [(plan, min(finer_count))] if finer_count else [])
            if any(self.meets(p, m, predicted=False) for p, m in wanted[:2]):
                return
            if (plan.method, n) not in self.runs:
                return  # the budget is spent
            # this method's next finer step predicted to meet the tolerance takes its place
            finer = self._choice(plan, after=n)
            while finer is None and extensions[plan.method] < _EXTENSIONS:
                extensions[plan.method] += 1
                if _extend(self.case, plan) is None:
                    break
                finer = self._choice(plan, after=n)
            if finer is not None:
                queue.append((plan, finer))


def _describe(c: Candidate) -> str:
    return f"{c.method} at dt = {c.dt:.6g}"


def _recommend(
    candidates: Sequence[Candidate], tol: float | None, notes: Sequence[str] = (),
    budget_note: str = "",
) -> tuple[Candidate | None, str, float | None]:
    """The least work among the verified, stable, ok candidates meeting ``tol``; or why none."""
    def rank(c: Candidate) -> tuple[float, float]:
        return (c.work_per_simulated_second, -c.dt)

    ran = [c for c in candidates if c.verified]
    meeting = [c for c in ran if usable(c) and c.status == OK
               and (tol is None or c.measured_error <= tol)]
    unstable = sum(1 for c in candidates if not c.stable)
    skipped = f"; {unstable} unstable candidate(s) excluded" if unstable else ""
    budget = f"; {budget_note}" if budget_note else ""
    if meeting:
        best = min(meeting, key=rank)
        counted = (f"{best.work_per_simulated_second:.4g} work units per simulated second "
                   "(counted operations, not a clock)")
        if tol is None:
            return best, (f"least work of a stable candidate that ran (no tolerance given): "
                          f"{_describe(best)}, {counted}{skipped}"), None
        margin = math.inf if best.measured_error == 0 else tol / best.measured_error
        return best, (
            f"least work with measured error {best.measured_error:.3g} <= tol = {tol:.3g} "
            f"(margin {margin:.3g}x): {_describe(best)}, {counted}{skipped}"), margin
    if not candidates:
        why = "; ".join(notes) if notes else "no method had a step in range"
        return None, f"no candidates: {why}", None
    stable = [c for c in candidates if c.stable]
    if not stable:
        return None, (f"no stable candidate: all {len(candidates)} are outside their method's "
                      "stable range"), None
    failed = [c for c in ran if c.stable and c.status != OK]
    missed = [c for c in ran if c.stable and c.status == OK and math.isfinite(c.measured_error)
              and tol is not None and c.measured_error > tol]
    parts = []
    if failed:
        parts.append("failed when run: " + ", ".join(f"{_describe(c)} ({c.status})"
                                                     for c in failed))
    if missed:
        parts.append("measured above tol: " + ", ".join(
            f"{_describe(c)} ({c.measured_error:.3g} > {tol:.3g})" for c in missed))
    if tol is not None and not any(c.error <= tol for c in stable if math.isfinite(c.error)):
        finite = [c for c in stable if math.isfinite(c.error)]
        if finite:
            closest = min(finite, key=lambda c: c.error)
            kind = "measured" if closest.verified else "predicted"
            return None, (
                f"no stable candidate reaches tol = {tol:.3g}; the most accurate is "
                f"{_describe(closest)} with {kind} error {closest.error:.3g} (give smaller "
                "steps or a larger max_steps)" + ("; " + "; ".join(parts) if parts else "")
                + skipped), None
    if not parts and budget_note:
        return None, f"no candidate was run: {budget_note}" + skipped, None
    return None, ("no stable candidate verified: " + "; ".join(parts or ["none was run"])
                  + budget + skipped), None
