"""Timing primitives and the result records of the benchmark runner.

Every figure the runner reports is a *ratio of two timings taken in the same
process*, interleaved (A, B, A, B, ...), and summarized by the median of the
per-repeat ratios with its interquartile range. On a shared, noisy machine that
is far more stable than two separately taken medians: a burst of load from
another process slows both members of a pair alike.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "AreaResult",
    "Figure",
    "Timing",
    "compare",
    "fit_power_law",
    "time_call",
]


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of one workload over ``repeats`` runs.

    Attributes
    ----------
    name : str
        What was timed.
    items : float
        How many items (systems, springs, particle-steps) one run processes.
    median_s, q1_s, q3_s : float
        Median and quartiles of the run times, seconds.
    repeats : int
        Number of timed runs (after one untimed warm-up run, unless ``warmup=False``).
    extrapolated_from : int or None
        If set, the workload was run on this many items only and ``median_s``
        scaled linearly to ``items`` (for baselines too slow to run in full).
    """

    name: str
    items: float
    median_s: float
    q1_s: float
    q3_s: float
    repeats: int
    extrapolated_from: int | None = None

    @property
    def per_item_s(self) -> float:
        return self.median_s / self.items if self.items else math.nan

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "items": self.items,
            "median_s": self.median_s,
            "q1_s": self.q1_s,
            "q3_s": self.q3_s,
            "per_item_s": self.per_item_s,
            "repeats": self.repeats,
            "extrapolated_from": self.extrapolated_from,
        }


@dataclass(frozen=True)
class Figure:
    """One reported number, usually ``baseline time / dampstab time`` (higher is better).

    Attributes
    ----------
    name : str
    value : float
        The median over interleaved repeats.
    unit : str
        ``"x"`` for a ratio, ``"exponent"`` for a fitted growth exponent, ``"1/s"`` for a rate.
    q1, q3 : float
        Interquartile range of ``value`` (NaN when not measured by repeats).
    target : float or None
        The issue's target, if this figure has one.
    higher_is_better : bool
        Direction of the target (False for growth exponents).
    note : str
        How to read the number (what was divided by what; extrapolations).
    """

    name: str
    value: float
    unit: str = "x"
    q1: float = math.nan
    q3: float = math.nan
    target: float | None = None
    higher_is_better: bool = True
    note: str = ""

    @property
    def met(self) -> bool | None:
        if self.target is None or not math.isfinite(self.value):
            return None
        return self.value >= self.target if self.higher_is_better else self.value <= self.target

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "value": self.value,
            "unit": self.unit,
            "q1": self.q1,
            "q3": self.q3,
            "target": self.target,
            "higher_is_better": self.higher_is_better,
            "met": self.met,
            "note": self.note,
        }


@dataclass(frozen=True)
class AreaResult:
    """The outcome of one benchmark area.

    ``status`` is ``"ok"``, ``"partial"`` (some parts skipped: see ``notes``),
    ``"skipped"`` (the library code is not importable yet) or ``"error"``.
    """

    area: str
    status: str
    notes: tuple[str, ...] = ()
    parameters: dict[str, Any] = field(default_factory=dict)
    timings: tuple[Timing, ...] = ()
    figures: tuple[Figure, ...] = ()
    duration_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "area": self.area,
            "status": self.status,
            "notes": list(self.notes),
            "parameters": self.parameters,
            "timings": [t.as_dict() for t in self.timings],
            "figures": [f.as_dict() for f in self.figures],
            "duration_s": self.duration_s,
        }


def _run_once(function: Callable[[], Any]) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def _quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    q1, q2, q3 = np.percentile(np.asarray(values, dtype=float), [25, 50, 75])
    return float(q2), float(q1), float(q3)


def time_call(
    name: str,
    function: Callable[[], Any],
    *,
    items: float,
    repeats: int = 5,
    warmup: bool = True,
    extrapolate_to: float | None = None,
) -> Timing:
    """Time ``function()`` ``repeats`` times (after a warm-up) and summarize.

    With ``extrapolate_to``, ``function`` processes ``items`` items and the
    timing is scaled linearly to ``extrapolate_to`` items (per-item cost kept).
    """
    if warmup:
        function()
    gc.collect()
    samples = [_run_once(function) for _ in range(repeats)]
    median, q1, q3 = _quartiles(samples)
    if extrapolate_to is not None:
        scale = extrapolate_to / items
        return Timing(
            name, extrapolate_to, median * scale, q1 * scale, q3 * scale, repeats, int(items)
        )
    return Timing(name, items, median, q1, q3, repeats)


def compare(
    ours: tuple[str, Callable[[], Any], float],
    baseline: tuple[str, Callable[[], Any], float],
    *,
    repeats: int = 5,
    warmup: bool = True,
    figure: str,
    target: float | None = None,
    note: str = "",
    baseline_extrapolate_to: float | None = None,
) -> tuple[Timing, Timing, Figure]:
    """Interleaved timing of two workloads; the figure is baseline/ours per item.

    Parameters
    ----------
    ours, baseline : (name, callable, items)
        What to time and how many items one call processes.
    baseline_extrapolate_to : float, optional
        The baseline ran on fewer items; scale its time per item to this many
        (the figure is per item in any case).

    Returns
    -------
    ours_timing, baseline_timing, figure
        ``figure.value`` is the median over repeats of
        ``(t_baseline / n_baseline) / (t_ours / n_ours)``.
    """
    name_a, fn_a, items_a = ours
    name_b, fn_b, items_b = baseline
    if warmup:
        fn_a()
        fn_b()
    gc.collect()
    times_a: list[float] = []
    times_b: list[float] = []
    for _ in range(repeats):
        times_a.append(_run_once(fn_a))
        times_b.append(_run_once(fn_b))
    ratios = [(tb / items_b) / (ta / items_a) for ta, tb in zip(times_a, times_b, strict=True)]
    value, q1, q3 = _quartiles(ratios)
    med_a, q1_a, q3_a = _quartiles(times_a)
    med_b, q1_b, q3_b = _quartiles(times_b)
    timing_a = Timing(name_a, items_a, med_a, q1_a, q3_a, repeats)
    if baseline_extrapolate_to is not None:
        s = baseline_extrapolate_to / items_b
        timing_b = Timing(
            name_b, baseline_extrapolate_to, med_b * s, q1_b * s, q3_b * s, repeats, int(items_b)
        )
    else:
        timing_b = Timing(name_b, items_b, med_b, q1_b, q3_b, repeats)
    return timing_a, timing_b, Figure(figure, value, "x", q1, q3, target, True, note)


def fit_power_law(sizes: Sequence[float], seconds: Sequence[float]) -> tuple[float, float]:
    """Least-squares fit of ``log t = p log n + c``; returns ``(p, max |log10 residual|)``."""
    log_n = np.log10(np.asarray(sizes, dtype=float))
    log_t = np.log10(np.asarray(seconds, dtype=float))
    if log_n.size < 2:
        return math.nan, math.nan
    slope, intercept = np.polyfit(log_n, log_t, 1)
    residual = float(np.max(np.abs(log_t - (slope * log_n + intercept))))
    return float(slope), residual
