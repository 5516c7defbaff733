"""max_stable_step over a grid of systems, for every method, against generic bisection.

The grid is ``n × n`` systems: ``a_x = −ω²`` with ω over four decades and
``a_v`` from 0 (undamped) over six decades of damping. dampstab's
:func:`dampstab.accuracy.max_stable_step` runs on the whole grid; the generic
spectral-radius bisection of :mod:`benchmarks.baselines` (≈ 100 stacked
eigenvalue solves) on an evenly spread subset, compared per system. The two
answers are also compared on that subset (``agreement``: the largest relative
difference of finite steps, and whether both agree on which are infinite).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from benchmarks._timing import AreaResult, Figure, Timing, compare, time_call

NAME = "stable_step"
QUICK_METHODS = ("forward_euler", "symplectic_euler", "newmark", "rk4", "bdf2")
TITLE = "max_stable_step vs generic bisection"


def _grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    omega = np.logspace(-2.0, 2.0, n)
    damping = np.concatenate([[0.0], np.logspace(-3.0, 3.0, n - 1)])
    a_x, a_v = np.meshgrid(-(omega**2), -damping, indexing="ij")
    return a_x.ravel(), a_v.ravel()


def _agreement(ours: np.ndarray, generic: np.ndarray) -> dict[str, Any]:
    ours = np.asarray(ours, dtype=float)
    both_finite = np.isfinite(ours) & np.isfinite(generic) & (generic > 0)
    with np.errstate(all="ignore"):
        rel = np.abs(ours[both_finite] - generic[both_finite]) / generic[both_finite]
    return {
        "max_relative_difference": float(rel.max()) if rel.size else None,
        "median_relative_difference": float(np.median(rel)) if rel.size else None,
        "infinite_disagree": int(np.sum(np.isinf(ours) != np.isinf(generic))),
        "compared": int(ours.size),
    }


def _seconds_per_system(call: Any, systems: int) -> float:
    start = time.perf_counter()
    call()
    return (time.perf_counter() - start) / systems


def run(quick: bool) -> AreaResult:
    from benchmarks.baselines import bisection_max_stable_step
    from dampstab import integrators

    started = time.perf_counter()
    n = 20 if quick else 1000
    n_subset = 6 if quick else 100  # subset side: n_subset² systems for the bisection
    repeats = 1 if quick else 3
    budget_s = 5.0 if quick else 20.0  # per timed call of max_stable_step on the full grid
    a_x, a_v = _grid(n)
    pick = np.linspace(0, n - 1, n_subset).round().astype(int)
    sub = (pick[:, None] * n + pick[None, :]).ravel()
    sa_x, sa_v = a_x[sub], a_v[sub]
    notes: list[str] = []
    try:
        from dampstab.accuracy import max_stable_step

        def ours_for(name: str) -> Any:
            return lambda: max_stable_step(name, a_x, a_v)

        def ours_on(name: str, index: np.ndarray) -> Any:
            return max_stable_step(name, a_x[index], a_v[index])

        label = "max_stable_step"
    except ImportError as exc:
        notes.append(
            f"dampstab.accuracy not importable ({exc}); timed each integrator's "
            "closed_form_max_stable_step directly instead (no numeric fallback, no validation)"
        )

        def ours_for(name: str) -> Any:
            method = integrators.get(name)
            return lambda: method.closed_form_max_stable_step(a_x, a_v)

        def ours_on(name: str, index: np.ndarray) -> Any:
            return integrators.get(name).closed_form_max_stable_step(a_x[index], a_v[index])

        label = "closed_form_max_stable_step"

    timings: list[Timing] = []
    figures: list[Figure] = []
    agreement: dict[str, Any] = {}
    closed_forms: dict[str, bool] = {}
    methods = QUICK_METHODS if quick else tuple(integrators.METHODS)
    for name in methods:
        with np.errstate(all="ignore"):
            closed = integrators.get(name).closed_form_max_stable_step(sa_x, sa_v)
        has_closed_form = closed is not None and not np.any(
            np.isnan(np.asarray(closed, dtype=float))
        )
        closed_forms[name] = has_closed_form
        try:
            # Two-stage probe: some methods' cost per system grows with the spread of the
            # systems (a scan sized by the widest one), so the per-system cost is measured
            # on the evenly spread subset (grid corners included) before the full grid.
            probe = sub[:: max(1, sub.size // 100)]
            per_system_s = _seconds_per_system(lambda nm=name, i=probe: ours_on(nm, i), probe.size)
            ours_probe = ours_on(name, probe)
            if per_system_s * sub.size <= budget_s:
                per_system_s = _seconds_per_system(lambda nm=name: ours_on(nm, sub), sub.size)
        except Exception as exc:  # a method the closed forms or the search do not cover yet
            notes.append(f"{name}: {label} failed on the grid: {type(exc).__name__}: {exc}")
            continue
        if ours_probe is None:
            notes.append(f"{name}: no closed form and dampstab.accuracy missing: not timed")
            continue
        predicted_s = per_system_s * a_x.size
        on_subset = predicted_s > budget_s
        chosen = sub
        if on_subset:
            m = int(min(sub.size, max(probe.size, budget_s / 4.0 / per_system_s)))
            chosen = sub[np.linspace(0, sub.size - 1, m).round().astype(int)]
            notes.append(
                f"{name}: {label} timed on {chosen.size} systems of the grid only (predicted "
                f"{predicted_s:.0f} s for the {n}x{n} grid, over the {budget_s:.0f} s budget)"
            )
            ours_call, ours_items = (lambda nm=name, c=chosen: ours_on(nm, c)), chosen.size
        else:
            ours_call, ours_items = ours_for(name), a_x.size
        cx, cv = a_x[chosen], a_v[chosen]
        generic = bisection_max_stable_step(name, cx, cv)
        agreement[name] = _agreement(ours_on(name, chosen), generic)
        t_ours, t_generic, fig = compare(
            (f"{label}[{name}] on {ours_items} systems", ours_call, ours_items),
            (
                f"bisection[{name}] on {chosen.size}",
                lambda nm=name, x=cx, v=cv: bisection_max_stable_step(nm, x, v),
                chosen.size,
            ),
            repeats=repeats,
            warmup=False,
            baseline_extrapolate_to=ours_items,
            figure=f"max_stable_step [{name}] vs generic bisection",
            target=100.0 if has_closed_form else None,
            note=(
                "closed form"
                if has_closed_form
                else "numeric search (no closed form for every system)"
            )
            + f"; bisection on {chosen.size} systems, compared per system",
        )
        timings += [t_ours, t_generic]
        figures.append(fig)
    if figures:
        targeted = [f.value for f in figures if f.target is not None and math.isfinite(f.value)]
        if targeted:
            figures.append(
                Figure(
                    "max_stable_step closed forms: smallest speed-up",
                    min(targeted),
                    target=100.0,
                    note="the worst method with a closed form",
                )
            )
    status = "ok" if label == "max_stable_step" else "partial"
    # the cost of the one-off: the whole grid for one cheap method, for scale
    if not figures:
        status = "skipped"
    timings.append(time_call("grid construction", lambda: _grid(n), items=a_x.size, repeats=1))
    return AreaResult(
        NAME,
        status,
        tuple(notes),
        {
            "grid": f"{n}x{n}",
            "systems": int(a_x.size),
            "bisection_subset": int(sub.size),
            "timed_function": label,
            "closed_form": closed_forms,
            "agreement": agreement,
        },
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
