"""Parameter sweeps: two local Dask workers (threads, the default; processes) against one process.

The workload is :func:`dampstab.sweep.sweep` over a 4 × 4 grid (``springs.k`` ×
``drag.k``) of a mass-spring cloth of 140 × 140 particles with shear springs
(77 562 springs; :func:`dampstab.particles.grid`), two methods: 16 scene analyses
of ~0.35 s of CPU each, 0.5-1 s of wall time on a shared machine (sparse, Lanczos).
It is timed

- with Dask's local ``"processes"`` scheduler and two worker processes (the
  default of ``sweep`` on a 2-core machine), and
- with the ``"synchronous"`` scheduler: the same points one after the other in
  this process,

interleaved (:func:`benchmarks._timing.compare`), after one untimed run of each,
which also starts the fork server the local workers are forked from (a one-off
~0.5 s per process). Both tables are checked equal. The ``"threads"`` scheduler
(two threads, one GIL) is timed once as well, without a target. The CPU seconds per
point in the worker processes and in the serial run are recorded too (psutil, a
dependency of distributed): on a machine shared with other busy processes the
wall-clock figure is bounded by the CPU they leave, and equal CPU per point shows
that the workers add no work of their own. A control figure -- two processes of a
pure-Python loop against one, in the same pool -- measures the parallel capacity the
machine leaves (2.0 when idle), against which to read the sweep's figure.

``--quick``: a 10 × 10 cloth, a 2 × 2 grid, one repeat (a smoke run; no target).
"""

from __future__ import annotations

from typing import Any

from benchmarks._timing import AreaResult, compare

NAME = "sweep"
TITLE = "parameter sweep (2 local workers vs 1 process)"
METHODS = ["symplectic_euler", "rk4"]
TARGET = 1.7


def _workload(quick: bool) -> tuple[Any, dict[str, Any]]:
    import numpy as np

    from dampstab.particles import grid

    side = 10 if quick else 140
    count = 2 if quick else 4
    scene = grid(side, side, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row", drag=0.1)
    vary = {"springs.k": np.geomspace(50.0, 200.0, count), "drag.k": np.linspace(0.05, 0.2, count)}
    return scene, vary


def _load() -> float | None:
    import os

    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def _spin(n: int) -> int:
    """A pure-Python loop: the control workload (no numpy, nothing shared)."""
    total = 0
    for i in range(n):
        total += i
    return total


def _capacity(quick: bool, repeats: int) -> Any:
    """The parallel capacity left to us: 2 processes of a pure-Python loop against 1."""
    from dampstab.sweep import _process_pool

    pool = _process_pool(2)
    n = 200_000 if quick else 5_000_000
    return compare(
        ("control, 2 processes", lambda: list(pool.map(_spin, [n, n])), 2),
        ("control, 1 process", lambda: [_spin(n), _spin(n)], 2),
        repeats=repeats,
        figure="control: 2 processes of a pure-Python loop vs 1 (the free cores)",
        note="2.0 on an idle 2-core machine; the sweep's figure cannot exceed it",
    )


def _cpu_per_point(parallel: Any, serial: Any, points: int) -> dict[str, float | None]:
    """CPU seconds per point: summed over the local worker processes, and in this process."""
    import time

    try:
        import psutil
    except ImportError:
        return {"workers": None, "serial": None}
    from dampstab import sweep as module

    def workers() -> list[Any]:
        pools = list(module._POOLS.values())
        return [psutil.Process(p.pid) for pool in pools for p in pool._processes.values()]

    def cpu(processes: list[Any]) -> float:
        return sum(sum(p.cpu_times()[:2]) for p in processes)

    procs = workers()
    before = cpu(procs)
    parallel()
    procs_after = workers()
    used = cpu(procs_after) - before if procs_after == procs else None
    start = time.process_time()
    serial()
    return {
        "workers": None if used is None else used / points,
        "serial": (time.process_time() - start) / points,
    }


def run(quick: bool) -> AreaResult:
    from dampstab.sweep import sweep

    scene, vary = _workload(quick)
    points = len(vary["springs.k"]) * len(vary["drag.k"])
    repeats = 1 if quick else 3
    tables: dict[str, Any] = {}

    def local(scheduler: str, workers: int) -> Any:
        def call() -> None:
            tables[scheduler] = sweep(
                scene, vary, methods=METHODS, scheduler=scheduler, num_workers=workers
            )

        return call

    processes = compare(
        ("sweep, 2 worker processes", local("processes", 2), points),
        ("sweep, 1 process (synchronous)", local("synchronous", 1), points),
        repeats=repeats,
        figure="sweep: 2 local worker processes vs 1 process",
        note=f"time of the synchronous sweep / time of the processes sweep, the same {points} "
        "points, interleaved; the fork server is started by the warm-up; on a shared "
        "machine the figure is bounded by the CPU the other processes leave",
    )
    threads = compare(
        ("sweep, 2 threads", local("threads", 2), points),
        ("sweep, 1 process (synchronous)", local("synchronous", 1), points),
        repeats=repeats,
        figure="sweep: 2 local threads vs 1 process",
        target=None if quick else TARGET,
        note="the threads scheduler, sweep's default: the analysis spends its time in "
        "numpy/scipy calls that release the GIL, and threads send no scene or row between "
        "processes",
    )
    cpu = _cpu_per_point(local("processes", 2), local("synchronous", 1), points)
    control = _capacity(quick, repeats)
    reference = tables["synchronous"]
    notes = []
    for name in ("processes", "threads"):
        if not tables[name].equals(reference):
            notes.append(f"the {name} table differs from the synchronous one")
    springs = int(scene.force_terms[0].n_springs)
    return AreaResult(
        NAME,
        "partial" if notes else "ok",
        tuple(notes),
        parameters={
            "springs": springs,
            "points": points,
            "methods": METHODS,
            "grid": {k: [float(v) for v in values] for k, values in vary.items()},
            "repeats": repeats,
            "load_average_after": _load(),
            "cpu_s_per_point": cpu,
        },
        timings=(processes[0], processes[1], threads[0], control[0], control[1]),
        figures=(processes[2], threads[2], control[2]),
    )
