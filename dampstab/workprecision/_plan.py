"""Planning each method's steps from the predictions (nothing is simulated).

A :class:`_Plan` per method holds the step counts chosen and their predicted errors:
given steps are taken as they are (:func:`_given_counts`); automatic ones come from
the method's ladder of stable counts (:func:`_automatic_ladder`), walked from the
coarsest for a linear system (:func:`_walk`) and searched for the coarsest count that
meets the target for a scene (:func:`_plan_scene`, :func:`_search`), from the least
estimated work up. :func:`_extend` adds the next finer count after a failed
verification (:mod:`dampstab.workprecision._verify`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dampstab._validation import InvalidParameterError
from dampstab.workprecision._constants import (
    MIN_STEPS,
    PREDICTION_SIZE_LIMIT,
    SEARCH_WORK_RATIO,
    STABILITY_SAFETY,
    STEP_COUNT_LIMIT,
    USELESS_ERROR,
)
from dampstab.workprecision._results import step_ladder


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


def _nearest_ladder_count(count: float) -> int:
    """The ladder count (``2^k`` or ``3·2^k``) closest to ``count`` in ratio."""
    top = max(2, 2 * int(math.ceil(count)))
    ladder = step_ladder(max(1, top // 4), top)
    return min(ladder, key=lambda n: (abs(math.log(n / count)), n))


def _given_counts(case: Any, plan: _Plan, given: Sequence[float], max_steps: int) -> None:
    # particles (scipy): kept off the automatic steps of a linear system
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
    return float(
        case.predict(plan.method, plan.integrator, plan.params, plan.dt(case.duration, n), n)
    )


def _automatic_ladder(case: Any, plan: _Plan, max_steps: int) -> list[int]:
    limit = plan.max_stable_step
    if not limit > 0:
        plan.notes.append(
            f"{plan.method}: unstable at every step for this system (no automatic steps)"
        )
        return []
    n_min = float(MIN_STEPS)
    if math.isfinite(limit):
        with np.errstate(over="ignore"):
            needed = case.duration / (STABILITY_SAFETY * limit)
        if not needed <= max_steps:  # also inf: no ceil of an unrepresentable count
            plan.notes.append(
                f"{plan.method}: a stable step (< {limit:.3g}) needs more than max_steps = "
                f"{max_steps} steps over duration {case.duration:.3g}"
            )
            return []
        n_min = max(n_min, math.ceil(needed))
    ladder = [
        n for n in step_ladder(int(n_min), max_steps) if case.prediction_fits(plan.integrator, n)
    ]
    if not ladder:
        plan.notes.append(
            f"{plan.method}: a stable step needs more steps than max_steps = {max_steps} or "
            f"than a prediction within {PREDICTION_SIZE_LIMIT:.3g} entries allows"
        )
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
            f"max_steps = {max_steps} steps, above {target:.3g}"
        )


def _first_estimate(case: Any, plan: _Plan, target: float) -> tuple[float, float]:
    """A method's first prediction (its coarsest stable count) and the work it extrapolates to."""
    e = _predict(case, plan, plan.ladder[0])
    n = float(plan.ladder[0])
    if e > target:
        n *= (
            1.1 * (e / target) ** (1.0 / max(1, int(plan.integrator.order)))
            if math.isfinite(e)
            else 2.0
        )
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
    for plan in sorted(
        (p for p in plans if p.method in estimates), key=lambda p: (estimates[p.method][1], p.index)
    ):
        first, work = estimates[plan.method]
        if work > SEARCH_WORK_RATIO * best:
            plan.counts, plan.predicted = [plan.ladder[0]], [first]
            plan.notes.append(
                f"{plan.method}: not searched further: its predicted error {first:.3g} at "
                f"{plan.ladder[0]} steps extrapolates to {work / best:.3g}x the least work "
                f"found (searched within {SEARCH_WORK_RATIO:g}x)"
            )
            continue
        _search(case, plan, target, max_steps, {0: first})
        for n, e in zip(plan.counts, plan.predicted, strict=True):
            if e <= target:
                model = case.model_counts(plan.integrator, n)
                best = min(best, case.work_model.per_step(model) * n / case.duration)
                break


def _search(
    case: Any, plan: _Plan, target: float, max_steps: int, known: Mapping[int, float] | None = None
) -> None:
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
        need = (
            ladder[i] * 1.1 * (e / target) ** (1.0 / rate) if 0 < e < math.inf else 2.0 * ladder[i]
        )
        if need > ladder[-1]:
            reachable = False
            plan.notes.append(
                f"{plan.method}: predicted error {e:.3g} at {ladder[i]} steps; order {rate:.3g} "
                f"puts {target:.3g} at about {need:.3g} steps, beyond max_steps = {max_steps} "
                "(not predicted further)"
            )
            break
        i = next(j for j in range(i + 1, len(ladder)) if ladder[j] >= need)
    evaluated = sorted(errors)
    plan.counts = [ladder[j] for j in evaluated]
    plan.predicted = [errors[j] for j in evaluated]
    if meeting is None and reachable:
        best = min(plan.predicted) if plan.predicted else math.nan
        plan.notes.append(
            f"{plan.method}: the predicted error only reaches {best:.3g} within max_steps = "
            f"{max_steps} steps, above {target:.3g}"
        )


def _extend(case: Any, plan: _Plan) -> int | None:
    """Predict the next finer ladder count of a plan (after a failed verification)."""
    finer = [n for n in plan.ladder if n > max(plan.counts)] if plan.counts else []
    if not finer or plan.given:
        return None
    n = finer[0]
    plan.counts.append(n)
    plan.predicted.append(_predict(case, plan, n))
    return n
