"""The benchmark runner: run the areas, print a table, write the JSON atomically.

Usage (from the repository root)::

    python -m benchmarks --quick --out /tmp/dampstab-bench-smoke.json   # CI smoke run, seconds
    python -m benchmarks --out benchmarks/results/latest.json          # the full run, ~15 min
    python -m benchmarks --only regimes --only stable_step             # some areas

``python benchmarks/run.py`` works too. Exit status: 0, or 1 if an area raised
(an area whose library code is not importable yet is *skipped*, with a note,
and does not fail the run).

JSON (schema ``dampstab-benchmarks/1``): ``mode``, ``created_utc``,
``duration_s``, ``machine`` (versions, CPU, load average before and after),
``areas`` (per area: ``status``, ``notes``, ``parameters``, ``timings``,
``figures``) and ``targets`` (every figure with a target, and whether it is
met). Non-finite numbers are written as ``"inf"``/``"-inf"`` and NaN as ``null``,
so the file is strict JSON.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import json
import math
import os
import platform
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: python benchmarks/run.py
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import benchmarks  # noqa: E402  (pins the BLAS thread pools before numpy loads)
from benchmarks._timing import AreaResult, Figure  # noqa: E402

SCHEMA = "dampstab-benchmarks/1"

#: area name -> module; the order of the run and of the table
AREAS: dict[str, str] = {
    "regimes": "benchmarks.bench_regimes",
    "stable_step": "benchmarks.bench_stable_step",
    "scene": "benchmarks.bench_scene",
    "simulate": "benchmarks.bench_simulate",
    "adaptive": "benchmarks.bench_adaptive",
    "explicit": "benchmarks.bench_explicit",
    "symbolic": "benchmarks.bench_symbolic",
    "tradeoff": "benchmarks.bench_tradeoff",
    "sweep": "benchmarks.bench_sweep",
}

DEFAULT_OUT = {
    False: Path("benchmarks/results/latest.json"),
    True: Path("benchmarks/results/quick.json"),
}


def _jsonable(value: Any) -> Any:
    """Strict-JSON form: numpy scalars to Python, inf to "inf", NaN to None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        try:
            value = value.item()
        except (TypeError, ValueError):
            value = str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
    return value


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _machine() -> dict[str, Any]:
    import numpy
    import scipy

    versions: dict[str, Any] = {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }
    for name in ("numba", "sympy", "control", "dampstab"):
        try:
            versions[name] = importlib.import_module(name).__version__
        except ImportError:
            versions[name] = None
    return {
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "logical_cpus": os.cpu_count(),
        "versions": versions,
        "thread_variables": {name: os.environ.get(name) for name in benchmarks.THREAD_VARIABLES},
    }


def run_area(name: str, quick: bool) -> AreaResult:
    """Run one area; an exception becomes an ``"error"`` result with the traceback's last lines."""
    started = time.perf_counter()
    try:
        module = importlib.import_module(AREAS[name])
        return module.run(quick)
    except ImportError as exc:
        return AreaResult(
            name, "skipped", (f"not importable: {exc}",), duration_s=time.perf_counter() - started
        )
    except Exception as exc:  # a benchmark bug or a library regression: report, keep going
        lines = traceback.format_exception(exc)
        return AreaResult(
            name,
            "error",
            (f"{type(exc).__name__}: {exc}", "".join(lines[-3:])),
            duration_s=time.perf_counter() - started,
        )


def _format_value(figure: Figure) -> str:
    value = figure.value
    if not math.isfinite(value):
        return str(value)
    if figure.unit == "exponent":
        return f"{value:.2f}"
    if figure.unit == "x":
        return f"{value:.3g}x"
    if figure.unit == "1/s":
        return f"{value:.3g}/s"
    return f"{value:.3g} {figure.unit}"


def format_table(results: Sequence[AreaResult]) -> str:
    """The human-readable table: one row per figure, then the notes."""
    rows = [("area", "figure", "value", "IQR", "target", "met")]
    for result in results:
        if not result.figures:
            rows.append((result.area, f"({result.status})", "", "", "", ""))
        for f in result.figures:
            iqr = (
                ""
                if not (math.isfinite(f.q1) and math.isfinite(f.q3))
                else f"{f.q1:.3g}-{f.q3:.3g}"
            )
            target = (
                ""
                if f.target is None
                else (">= " if f.higher_is_better else "<= ") + f"{f.target:g}"
            )
            met = {True: "yes", False: "NO", None: ""}[f.met]
            rows.append((result.area, f.name, _format_value(f), iqr, target, met))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for result in results:
        for note in result.notes:
            first = note.strip().splitlines()[0] if note.strip() else ""
            lines.append(f"note [{result.area}]: {first}")
    return "\n".join(lines)


def build_report(
    results: Sequence[AreaResult],
    *,
    quick: bool,
    started_utc: str,
    duration_s: float,
    load_before: Any,
    load_after: Any,
) -> dict[str, Any]:
    targets = [
        {"area": r.area, **f.as_dict()} for r in results for f in r.figures if f.target is not None
    ]
    machine = _machine()
    machine["load_average_before"] = load_before
    machine["load_average_after"] = load_after
    return _jsonable(
        {
            "schema": SCHEMA,
            "mode": "quick" if quick else "full",
            "created_utc": started_utc,
            "duration_s": duration_s,
            "command": "python -m benchmarks" + (" --quick" if quick else ""),
            "machine": machine,
            "areas": [r.as_dict() for r in results],
            "targets": targets,
        }
    )


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="small sizes, few repeats: a smoke run of every area in seconds",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="JSON output (default benchmarks/results/latest.json, or quick.json with --quick)",
    )
    parser.add_argument(
        "--only",
        action="append",
        choices=list(AREAS),
        default=None,
        help="run only this area (repeatable)",
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    from dampstab._io import atomic_write_text

    out: Path = args.out if args.out is not None else DEFAULT_OUT[args.quick]
    names = args.only or list(AREAS)
    started_utc = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    load_before = _load_average()
    started = time.perf_counter()
    results: list[AreaResult] = []
    for name in names:
        print(f"[benchmarks] {name} ...", file=sys.stderr, flush=True)
        result = run_area(name, args.quick)
        print(
            f"[benchmarks] {name}: {result.status} in {result.duration_s:.1f} s",
            file=sys.stderr,
            flush=True,
        )
        results.append(result)
    report = build_report(
        results,
        quick=args.quick,
        started_utc=started_utc,
        duration_s=time.perf_counter() - started,
        load_before=load_before,
        load_after=_load_average(),
    )
    print(format_table(results))
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(report, indent=2, allow_nan=False) + "\n")
    print(f"wrote {out}", file=sys.stderr)
    return 1 if any(r.status == "error" for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
