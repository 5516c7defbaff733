"""Running a sweep's points: Dask's local schedulers (threads, a kept pool of worker
processes, synchronous) or a ``distributed.Client``; each finished row is reported."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TYPE_CHECKING, Any

from dampstab.sweep._grid import _Point
from dampstab.sweep._point import _ONE_THREAD, _run_point

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

#: The local schedulers of :func:`sweep` (``scheduler=``).
LOCAL_SCHEDULERS = ("processes", "threads", "synchronous")


def _available_cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _init_worker() -> None:
    """A local worker process: Ctrl-C is the parent's to handle (it ends the pool)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


Report = Callable[[int, dict[str, Any]], None]


def _run_local(
    scene: Scene,
    points: Sequence[_Point],
    methods: Any,
    tol: float | None,
    report: Report,
    scheduler: str,
    num_workers: int,
) -> None:
    # dask, distributed: the optional sweep extra
    import dask
    from dask.callbacks import Callback

    scene_task = dask.delayed(scene, name="dampstab-sweep-scene")
    run = dask.delayed(_run_point, pure=True)
    keys = {f"dampstab-sweep-point-{i}": i for i in range(len(points))}
    tasks = [
        run(scene_task, point, methods, tol, dask_key_name=key)
        for key, point in zip(keys, points, strict=True)
    ]

    class _Collect(Callback):
        # runs in this process as each task finishes: the rows so far survive an interrupt
        def _posttask(self, key: Any, result: Any, dsk: Any, state: Any, worker_id: Any) -> None:
            if key in keys:
                report(keys[key], result)

    if scheduler != "processes":
        with _ONE_THREAD, _Collect():
            dask.compute(*tasks, scheduler=scheduler, num_workers=num_workers)
        return
    pool = _process_pool(num_workers)
    try:
        with _Collect():
            dask.compute(*tasks, scheduler="processes", pool=pool)
    except BaseException:
        _end_pool(pool)
        raise


#: modules the local worker processes start with (imported once, by the fork server)
_WORKER_PRELOAD = ["dampstab.sweep", "dampstab.particles.analysis", "scipy.sparse.linalg"]


#: the local worker processes, by their number: kept for the next sweep (their imports and
#: the integrators' derived coefficients are warm), ended at exit or on an interrupt
_POOLS: dict[int, Any] = {}


def _process_pool(workers: int) -> Any:
    """The pool of ``workers`` local worker processes for Dask's "processes" scheduler.

    Workers are forked from a fork server that has imported dampstab once (fast to
    start, never a fork of this possibly threaded process; spawned where there is no
    fork server). It is a :class:`~concurrent.futures.ProcessPoolExecutor`: a worker
    that dies breaks the sweep with an error instead of hanging it. The pool is kept
    for the next sweep of this process, as Dask keeps its default thread pool.
    """
    pool = _POOLS.get(workers)
    if pool is not None:
        return pool
    try:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(_WORKER_PRELOAD)
    except ValueError:  # no fork server on this platform
        context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker)
    _POOLS[workers] = pool
    return pool


def _end_pool(pool: Any) -> None:
    """Stop at once (an interrupt): drop the queued points and end the running analyses."""
    for workers, kept in list(_POOLS.items()):
        if kept is pool:
            del _POOLS[workers]
    pool.shutdown(wait=False, cancel_futures=True)
    # ProcessPoolExecutor has no public terminate; its workers ignore SIGINT
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            process.terminate()


def _one_thread_plugin() -> Any:
    """A worker plugin: one BLAS thread on every worker (also one that joins) during a sweep."""
    from distributed import WorkerPlugin  # the optional sweep extra

    class _OneThreadPlugin(WorkerPlugin):
        name = "dampstab-sweep-one-thread"

        # sent by value (a class made here): it finds the counter by importing it there
        def setup(self, worker: Any) -> None:
            from dampstab.sweep._point import _ONE_THREAD

            _ONE_THREAD.__enter__()  # on the worker's event loop: its main thread

        def teardown(self, worker: Any) -> None:
            from dampstab.sweep._point import _ONE_THREAD

            _ONE_THREAD.__exit__()

    return _OneThreadPlugin()


def _run_distributed(
    client: Any,
    scene: Scene,
    points: Sequence[_Point],
    methods: Any,
    tol: float | None,
    report: Report,
    retries: int,
) -> None:
    plugin = _one_thread_plugin()
    client.register_plugin(plugin, name=plugin.name)
    try:
        _submit_all(client, scene, points, methods, tol, report, retries)
    finally:
        client.unregister_worker_plugin(plugin.name)


def _submit_all(
    client: Any,
    scene: Scene,
    points: Sequence[_Point],
    methods: Any,
    tol: float | None,
    report: Report,
    retries: int,
) -> None:
    from distributed import as_completed  # the optional sweep extra

    # on every worker, so that a worker lost mid-sweep does not take the scene with it
    scene_future = client.scatter(scene, broadcast=True)
    futures = []
    by_key: dict[Any, list[int]] = {}
    for i, point in enumerate(points):
        future = client.submit(
            _run_point, scene_future, point, methods, tol, pure=True, retries=retries
        )
        if future.key not in by_key:
            futures.append(future)
        by_key.setdefault(future.key, []).append(i)
    try:
        for future in as_completed(futures):
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after the retries
                text = str(exc).strip().splitlines()
                row = {"error": f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")}
            for i in by_key[future.key]:
                report(i, row)
    except BaseException:
        client.cancel(futures)
        raise
    finally:
        client.cancel(scene_future)
