"""Verification by running, within the run budget, and the recommendation.

:class:`_Verifier` runs candidates against the reference (a linear system: every
one; a scene: the cheapest candidate predicted to meet the tolerance, its coarser
neighbour and the next method's candidate, then finer steps while they fail) and
:func:`_recommend` picks the least counted work among the verified candidates that
meet the tolerance, or says why there is none.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dampstab.workprecision._constants import RUNNER_UP_WORK_RATIO
from dampstab.workprecision._plan import _extend, _Plan
from dampstab.workprecision._results import NOT_RUN, OK, Candidate, usable

#: Finer steps a method may add beyond its planned range when its candidates fail verification.
_EXTENSIONS = 2


class _Verifier:
    """Runs candidates against the reference, within the user's run budget."""

    def __init__(
        self,
        case: Any,
        plans: list[_Plan],
        tol: float | None,
        repeats: int,
        max_runs: int | None,
        time_budget: float | None,
        progress: Any,
        max_reference_steps: int,
        full_params: Mapping[str, Any],
    ) -> None:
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
        common = dict(
            method=plan.method,
            dt=float(dt),
            predicted_error=float(predicted),
            force_evaluations=int(cls.force_evaluations),
            linear_solves=int(cls.linear_solves),
            stable=self.stable(plan, n),
            steps=int(n),
            max_stable_step=float(plan.max_stable_step),
            params=plan.params,
            work_per_simulated_second=float(work),
        )
        if run is None:
            why = self.skipped.get((plan.method, n))
            return Candidate(
                measured_error=math.nan,
                seconds_per_simulated_second=math.nan,
                verified=False,
                counts=model,
                status=NOT_RUN if why is None else f"{NOT_RUN}: {why}",
                **common,
            )
        return Candidate(
            measured_error=float(run.error),
            seconds_per_simulated_second=float(run.seconds_per_simulated_second),
            timing_spread=float(run.spread),
            verified=True,
            counts=run.counts,
            status=run.status,
            **common,
        )

    def candidates(self) -> list[Candidate]:
        return [self.candidate(p, n) for p in self.plans for n in sorted(p.counts)]

    # -- running ----------------------------------------------------------------------------

    def _ensure_reference(self, wanted: Sequence[tuple[_Plan, int]]) -> None:
        if self.case.kind != "scene":
            return
        counts = {n for _, n in wanted} | {n for (_, n) in self.runs}
        if all(self.case.covers(n) for n in counts):
            return
        self.case.build_reference(
            sorted(counts), self.full_params, self.tol, self.max_reference_steps
        )

    def run(
        self, wanted: Sequence[tuple[_Plan, int]], also_cover: Sequence[tuple[_Plan, int]] = ()
    ) -> None:
        """Run the (plan, count) pairs not yet run, within the budget."""
        todo = [(p, n) for p, n in dict.fromkeys(wanted) if (p.method, n) not in self.runs]
        if not todo:
            return
        self._ensure_reference(todo + list(also_cover))
        for plan, n in self.progress(todo) if self.progress is not None else todo:
            key = (plan.method, n)
            if self.max_runs is not None and len(self.runs) >= self.max_runs:
                self.skipped[key] = f"max_runs = {self.max_runs} reached"
                self.budget_note = f"the run budget max_runs = {self.max_runs} was used up"
                continue
            if (
                self.time_budget is not None
                and time.perf_counter() - self._begin > self.time_budget
            ):
                self.skipped[key] = f"time_budget = {self.time_budget:g} s spent"
                self.budget_note = f"the time budget of {self.time_budget:g} s was spent"
                continue
            self.runs[key] = self.case.measure(
                plan.integrator, plan.dt(self.case.duration, n), n, self.repeats
            )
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
        return (
            self.case.work_model.per_step(model) / plan.dt(self.case.duration, n),
            1.0 / n,
            plan.index,
        )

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
                        f"cheapest's (verified only within {RUNNER_UP_WORK_RATIO:g}x)",
                    )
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
    candidates: Sequence[Candidate],
    tol: float | None,
    notes: Sequence[str] = (),
    budget_note: str = "",
) -> tuple[Candidate | None, str, float | None]:
    """The least work among the verified, stable, ok candidates meeting ``tol``; or why none."""

    def rank(c: Candidate) -> tuple[float, float]:
        return (c.work_per_simulated_second, -c.dt)

    ran = [c for c in candidates if c.verified]
    meeting = [
        c for c in ran if usable(c) and c.status == OK and (tol is None or c.measured_error <= tol)
    ]
    unstable = sum(1 for c in candidates if not c.stable)
    skipped = f"; {unstable} unstable candidate(s) excluded" if unstable else ""
    budget = f"; {budget_note}" if budget_note else ""
    if meeting:
        best = min(meeting, key=rank)
        counted = (
            f"{best.work_per_simulated_second:.4g} work units per simulated second "
            "(counted operations, not a clock)"
        )
        if tol is None:
            return (
                best,
                (
                    f"least work of a stable candidate that ran (no tolerance given): "
                    f"{_describe(best)}, {counted}{skipped}"
                ),
                None,
            )
        margin = math.inf if best.measured_error == 0 else tol / best.measured_error
        return (
            best,
            (
                f"least work with measured error {best.measured_error:.3g} <= tol = {tol:.3g} "
                f"(margin {margin:.3g}x): {_describe(best)}, {counted}{skipped}"
            ),
            margin,
        )
    if not candidates:
        why = "; ".join(notes) if notes else "no method had a step in range"
        return None, f"no candidates: {why}", None
    stable = [c for c in candidates if c.stable]
    if not stable:
        return (
            None,
            (f"no stable candidate: all {len(candidates)} are outside their method's stable range"),
            None,
        )
    failed = [c for c in ran if c.stable and c.status != OK]
    missed = [
        c
        for c in ran
        if c.stable
        and c.status == OK
        and math.isfinite(c.measured_error)
        and tol is not None
        and c.measured_error > tol
    ]
    parts = []
    if failed:
        parts.append(
            "failed when run: " + ", ".join(f"{_describe(c)} ({c.status})" for c in failed)
        )
    if missed:
        parts.append(
            "measured above tol: "
            + ", ".join(f"{_describe(c)} ({c.measured_error:.3g} > {tol:.3g})" for c in missed)
        )
    if tol is not None and not any(c.error <= tol for c in stable if math.isfinite(c.error)):
        finite = [c for c in stable if math.isfinite(c.error)]
        if finite:
            closest = min(finite, key=lambda c: c.error)
            kind = "measured" if closest.verified else "predicted"
            return (
                None,
                (
                    f"no stable candidate reaches tol = {tol:.3g}; the most accurate is "
                    f"{_describe(closest)} with {kind} error {closest.error:.3g} (give smaller "
                    "steps or a larger max_steps)"
                    + ("; " + "; ".join(parts) if parts else "")
                    + skipped
                ),
                None,
            )
    if not parts and budget_note:
        return None, f"no candidate was run: {budget_note}" + skipped, None
    return (
        None,
        (
            "no stable candidate verified: "
            + "; ".join(parts or ["none was run"])
            + budget
            + skipped
        ),
        None,
    )
