"""Parameter sweeps: two local Dask worker processes against one process.

The workload is :func:`dampstab.sweep.sweep` over a 4 × 4 grid (``springs.k`` ×
``drag.k``) of a mass-spring cloth of 100 × 100 particles with shear springs
(39 402 springs; :func:`dampstab.particles.grid`), two methods: 16 scene analyses
of ~0.3-0.7 s each (sparse, Lanczos). It is timed

- with Dask's local ``"processes"`` scheduler and two worker processes (the
  default of ``sweep`` on a 2-core machine), and
- with the ``"synchronous"`` scheduler: the same points one after the other in
  this process,

interleaved (:func:`benchmarks._timing.compare`), after one untimed run of each,
which also starts the fork server the local workers are forked from (a one-off
~0.5 s per process). Both tables are checked equal. The ``"threads"`` scheduler
(two threads, one GIL) is timed as well, without a target: the analysis is
Python-bound between its numpy/scipy calls.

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

    side = 10 if quick else 100
    count = 2 if quick else 4
    scene = grid(side, side, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row", drag=0.1)
    vary = {"springs.k": np.geomspace(50.0, 200.0, count), "drag.k": np.linspace(0.05, 0.2, count)}
    return scene, vary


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
        target=None if quick else TARGET,
        note="time of the synchronous sweep / time of the processes sweep, same 16 points "
        "(medium cloths of 39 402 springs), interleaved; the fork server is started by "
        "the warm-up",
    )
    threads = compare(
        ("sweep, 2 threads", local("threads", 2), points),
        ("sweep, 1 process (synchronous)", local("synchronous", 1), points),
        repeats=repeats,
        figure="sweep: 2 local threads vs 1 process",
        note="the threads scheduler: one GIL for the Python-level parts of the analysis",
    )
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
        },
        timings=(processes[0], processes[1], threads[0]),
        figures=(processes[2], threads[2]),
    )
