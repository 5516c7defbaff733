"""The speed-for-accuracy trade-off (issue 19): a whole sweep against one simulation.

The 10×10 cloth of the issue (:func:`dampstab.particles.grid` with shear springs, spring
damping, gravity and drag; 4×4 in the quick mode) is saved as a scene file, and two
commands are timed as a user runs them, each in its own process, interleaved:

* ``dampstab tradeoff FILE --tol 1e-4 --json`` over every registry method;
* ``dampstab simulate FILE`` of the recommended candidate (its method and step) over the
  same duration.

The figure is ``tradeoff time / simulate time`` (lower is better; the issue's target is at
most 10). The sweep's own answer does not depend on these clocks (it ranks by counted
work); the benchmark is the one place that times it.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks._timing import AreaResult, Figure, Timing

NAME = "tradeoff"
TITLE = "tradeoff sweep vs one simulate run"
TOL = "1e-4"


def _timed(argv: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "dampstab", *argv], capture_output=True, text=True, timeout=3600
    )
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"dampstab {argv[0]} failed: {proc.stderr.strip()[-500:]}")
    return seconds, proc.stdout


def _answer(doc: dict[str, Any]) -> Any:
    """The recommendation without its wall-time column (reported, never used to choose)."""
    rec = doc["recommended"]
    return (
        None
        if rec is None
        else {k: v for k, v in rec.items() if k != "seconds_per_simulated_second"}
    )


def _timing(name: str, samples: list[float]) -> Timing:
    ordered = sorted(samples)
    q1 = ordered[len(ordered) // 4]
    q3 = ordered[(3 * len(ordered)) // 4]
    return Timing(name, 1, statistics.median(samples), q1, q3, len(samples))


def run(quick: bool) -> AreaResult:
    from dampstab.particles import grid

    side = 4 if quick else 10
    repeats = 1 if quick else 3
    begin = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cloth.toml"
        grid(side, side, k=100.0, c=0.5, gravity=[0.0, -9.81, 0.0], drag=0.1).save(path)
        sweep_s: list[float] = []
        single_s: list[float] = []
        record: dict[str, Any] = {}
        for _ in range(repeats):
            seconds, out = _timed(["tradeoff", str(path), "--tol", TOL, "--json"])
            sweep_s.append(seconds)
            doc = json.loads(out)
            if record and _answer(doc) != _answer(record):
                raise RuntimeError("the trade-off changed its answer between runs")
            record = doc
            rec = doc["recommended"]
            if rec is None:
                raise RuntimeError(f"no recommendation: {doc['reason']}")
            seconds, _ = _timed(
                [
                    "simulate",
                    str(path),
                    "--method",
                    rec["method"],
                    "--dt",
                    repr(rec["dt"]),
                    "--duration",
                    repr(doc["duration"]),
                ]
            )
            single_s.append(seconds)
    ratios = [a / b for a, b in zip(sweep_s, single_s, strict=True)]
    ordered = sorted(ratios)
    rec = record["recommended"]
    figure = Figure(
        f"tradeoff --tol {TOL} / simulate of the recommendation ({side}x{side} cloth)",
        statistics.median(ratios),
        q1=ordered[len(ordered) // 4],
        q3=ordered[(3 * len(ordered)) // 4],
        target=10.0,
        higher_is_better=False,
        note=f"whole CLI processes, interleaved; recommended {rec['method']} at dt = "
        f"{rec['dt']:.4g} ({rec['steps']} steps over {record['duration']:.4g} s); "
        f"{sum(c['verified'] for c in record['candidates'])} of "
        f"{len(record['candidates'])} candidates run",
    )
    return AreaResult(
        NAME,
        "ok",
        (),
        {"side": side, "tol": TOL, "repeats": repeats},
        (_timing("dampstab tradeoff", sweep_s), _timing("dampstab simulate", single_s)),
        (figure,),
        time.perf_counter() - begin,
    )
