"""Parameter sweeps of scenes: stable steps, regimes and recommended integrators over a grid.

:func:`sweep` varies force parameters and the particle mass of a scene over a
grid (or along a path, ``zip=True``), analyzes every point
(:meth:`~dampstab.particles.Scene.analyze`, and :func:`dampstab.tradeoff` when a
tolerance is given) and returns one row per point in a :class:`pandas.DataFrame`.

The points are independent, so the work is spread by Dask: without a client,
over the cores of this machine (Dask's local scheduler, threads by default, or a
pool of worker processes); with a :class:`distributed.Client`, over its cluster. Each point's
row is a pure function of the scene and the point's parameters, and the rows
are put back in grid order, so the result is the same wherever it was computed.

Parameter paths
    ``"<force>.<key>"`` is the key ``key`` of the force named ``<force>`` or, if
    no force has that name, of the only force of type ``<force>`` (``"springs.k"``,
    ``"drag.k"``, ``"anchor.c"``); the keys are the force's numeric parameters
    (its scene-file keys, e.g. ``k``, ``c``, ``rest_length``). ``"particles.mass"``
    is the mass of every particle. A value replaces the parameter for every item
    (every spring of the force, every particle).

Columns (in this order)
    * one per parameter path (float);
    * ``stable_step[<method>]`` (float) and ``step_kind[<method>]`` (string) per method;
    * ``limited_by`` (string): the force that dominates the limiting mode;
    * ``regime_count[<label>]`` (Int64) per :class:`~dampstab.regimes.Regime` label:
      the number of analysed modes in that regime (every mode when the analysis is
      complete; the candidate limiting modes of the sparse analysis of a large scene);
    * with ``tol``: ``recommended`` (string, the method) and ``dt`` (float) of
      :func:`dampstab.tradeoff`'s recommendation (missing when it recommends none);
    * ``error`` (string): missing, or the error of a point whose analysis failed
      (``"SceneError: ..."``); that point's other result columns are missing (NaN/NA).

Dask, distributed, pandas and pyarrow are the optional ``sweep`` extra
(``pip install 'dampstab[sweep]'``); ``import dampstab`` imports none of them.

``dampstab.sweep`` is this function; once the module ``dampstab.sweep`` has been
imported by name (``from dampstab.sweep import read_results``) it is the module,
which is callable as the function, so ``dampstab.sweep(scene, vary)`` works either way.

Examples
--------
>>> from dampstab.particles import chain
>>> from dampstab.sweep import sweep
>>> df = sweep(chain(4, k=1.0, c=0.1), {"springs.k": [1.0, 4.0]},
...            methods=["symplectic_euler"], scheduler="synchronous")
>>> df[["springs.k", "stable_step[symplectic_euler]"]].round(6).values.tolist()
[[1.0, 0.956207], [4.0, 0.501325]]
"""

from __future__ import annotations

import builtins
import contextlib
import dataclasses
import itertools
import math
import os
import sys
import types
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dampstab._validation import InvalidParameterError, check_choice

if TYPE_CHECKING:
    import pandas as pd

    from dampstab.particles.scene import Scene

__all__ = [
    "MAX_POINTS",
    "PARTICLES",
    "SweepInterrupted",
    "parameter_keys",
    "read_results",
    "result_columns",
    "results_format",
    "sweep",
    "sweep_grid",
    "write_results",
]

#: The most points a sweep accepts (the product of the value counts, or their length with zip).
MAX_POINTS: int = 1_000_000

#: The target of the paths that vary the particles (``"particles.mass"``).
PARTICLES = "particles"

#: Parameters of the particles a path may vary.
_PARTICLE_KEYS = ("mass",)

#: The local schedulers of :func:`sweep` (``scheduler=``).
LOCAL_SCHEDULERS = ("processes", "threads", "synchronous")

#: Output formats of :func:`write_results`, by file suffix.
FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv"}

_EXTRA_HINT = "dampstab sweeps need the optional 'sweep' extra: pip install 'dampstab[sweep]'"

#: one point: (force index or None for the particles, key, value) per path
_Point = tuple[tuple[int | None, str, float], ...]


class SweepInterrupted(KeyboardInterrupt):
    """A sweep was interrupted (Ctrl-C, SIGTERM): the rows finished so far are kept.

    Attributes
    ----------
    results : pandas.DataFrame
        The finished rows, in grid order; the index holds their point numbers.
    total : int
        The number of points of the whole sweep.
    """

    def __init__(self, results: pd.DataFrame, total: int) -> None:
        super().__init__(f"sweep interrupted after {len(results)} of {total} points")
        self.results = results
        self.total = total


def _require_extra() -> None:
    try:
        import dask  # noqa: F401
        import pandas  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"{_EXTRA_HINT} ({exc})") from exc


# --------------------------------------------------------------------------- the grid


def parameter_keys(force: Any) -> tuple[str, ...]:
    """The keys of ``force`` that a sweep may vary: its numeric (floating-point) parameters.

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> parameter_keys(chain(3, k=1.0).force_terms[0])
    ('k', 'rest_length', 'c')
    """
    keys = []
    for f in dataclasses.fields(force):
        if not f.init or f.name.startswith("_") or f.name == "name":
            continue
        value = getattr(force, f.name)
        if isinstance(value, (bool, np.bool_, str)):
            continue
        if isinstance(value, (float, np.floating)) or (
            isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating)
        ):
            keys.append(f.name)
    return tuple(keys)


def _resolve_path(scene: Scene, path: Any) -> tuple[int | None, str]:
    """``(force index or None, key)`` of a parameter path; InvalidParameterError naming it."""
    if not isinstance(path, str):
        raise InvalidParameterError(f"vary: a parameter path must be a string, got {path!r}")
    target, dot, key = path.rpartition(".")
    if not dot or not target or not key:
        raise InvalidParameterError(
            f"vary {path!r}: a parameter path is '<force>.<key>' or 'particles.mass'"
        )
    if target == PARTICLES:
        if key not in _PARTICLE_KEYS:
            raise InvalidParameterError(
                f"vary {path!r}: the particles have no parameter {key!r}; "
                f"choose one of: {', '.join(_PARTICLE_KEYS)}"
            )
        return None, key
    terms = scene.force_terms
    by_name = [i for i, t in enumerate(terms) if t.name == target]
    candidates = by_name or [i for i, t in enumerate(terms) if t.type_name == target]
    if not candidates:
        names = ", ".join(f"{t.name!r} ({t.type_name})" for t in terms) or "none"
        raise InvalidParameterError(
            f"vary {path!r}: no force named or of type {target!r}; the scene's forces: {names}"
        )
    if len(candidates) > 1:
        names = ", ".join(repr(terms[i].name) for i in candidates)
        raise InvalidParameterError(
            f"vary {path!r}: {len(candidates)} forces are of type {target!r} ({names}): "
            "name the one to vary"
        )
    index = candidates[0]
    keys = parameter_keys(terms[index])
    if key not in keys:
        raise InvalidParameterError(
            f"vary {path!r}: force {terms[index].name!r} ({terms[index].type_name}) has no "
            f"numeric parameter {key!r}; choose one of: {', '.join(keys) or 'none'}"
        )
    return index, key


def _values(path: str, raw: Any) -> tuple[float, ...]:
    if isinstance(raw, (str, bytes)) or raw is None:
        raise InvalidParameterError(f"vary {path!r}: values must be numbers, got {raw!r}")
    try:
        arr = np.asarray(raw)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"vary {path!r}: values must be numbers, got {raw!r}") from None
    if arr.dtype == bool or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise InvalidParameterError(
            f"vary {path!r}: values must be real numbers, got {np.asarray(raw).dtype} values"
        )
    arr = np.atleast_1d(arr).astype(float)
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidParameterError(
            f"vary {path!r}: values must be a non-empty 1-D sequence, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise InvalidParameterError(f"vary {path!r}: values must be finite, got {bad}")
    return tuple(float(v) for v in arr)


def _check_value(scene: Scene, path: str, target: int | None, key: str, value: float) -> None:
    """Refuse a value the force (or the scene) refuses, naming the path: the library's check."""
    try:
        if target is None:
            scene.replace(masses=value)
        else:
            dataclasses.replace(scene.force_terms[target], **{key: value})
    except (ValueError, TypeError) as exc:
        raise InvalidParameterError(f"vary {path!r}: value {value:g}: {exc}") from None


def sweep_grid(
    scene: Scene, vary: Mapping[str, Any], *, zip: bool = False
) -> tuple[tuple[str, ...], list[tuple[float, ...]]]:
    """The paths and the points of a sweep, validated, in grid order.

    Parameters
    ----------
    scene : Scene
    vary : mapping of str to sequence of float
        Parameter path -> values (module docstring).
    zip : bool, optional
        False (default): every combination, the first path varying slowest (the order
        of :func:`itertools.product`). True: the values taken in step (equal lengths).

    Returns
    -------
    paths : tuple of str
    points : list of tuple of float
        One tuple of values (in the order of ``paths``) per point.

    Raises
    ------
    InvalidParameterError
        For an unknown path, a type with several forces, a key that is not a numeric
        parameter, a value the force or the scene refuses (non-finite, negative
        stiffness, non-positive mass, ...), unequal lengths with ``zip``, the same
        parameter named twice, or more than :data:`MAX_POINTS` points; each message
        names the path.

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> sweep_grid(chain(3, k=1.0), {"springs.k": [1, 2], "particles.mass": [1, 3]})
    (('springs.k', 'particles.mass'), [(1.0, 1.0), (1.0, 3.0), (2.0, 1.0), (2.0, 3.0)])
    """
    from dampstab.particles.scene import Scene

    if not isinstance(scene, Scene):
        raise InvalidParameterError(f"scene must be a Scene, got {type(scene).__name__}")
    if not isinstance(vary, Mapping) or not vary:
        raise InvalidParameterError("vary must map at least one parameter path to its values")
    paths = tuple(vary)
    seen: dict[tuple[int | None, str], str] = {}
    columns: list[tuple[float, ...]] = []
    for path in paths:
        target, key = _resolve_path(scene, path)
        if (target, key) in seen:
            raise InvalidParameterError(
                f"vary {path!r}: the same parameter as {seen[(target, key)]!r}"
            )
        seen[(target, key)] = path
        values = _values(path, vary[path])
        for value in dict.fromkeys(values):
            _check_value(scene, path, target, key, value)
        columns.append(values)
    if zip:
        lengths = {len(values) for values in columns}
        if len(lengths) > 1:
            described = ", ".join(
                f"{p!r}: {len(v)}" for p, v in builtins.zip(paths, columns, strict=True)
            )
            raise InvalidParameterError(f"vary with zip: the values differ in length ({described})")
        count = len(columns[0])
    else:
        count = math.prod(len(values) for values in columns)
    if count > MAX_POINTS:
        raise InvalidParameterError(
            f"vary: {count} points, more than the limit of {MAX_POINTS} (MAX_POINTS)"
        )
    # (the parameter ``zip`` shadows the built-in here)
    points = list(builtins.zip(*columns, strict=True) if zip else itertools.product(*columns))
    return paths, points


def _point_assignments(
    targets: Sequence[tuple[int | None, str]], values: Sequence[float]
) -> _Point:
    return tuple(
        (target, key, float(value)) for (target, key), value in zip(targets, values, strict=True)
    )


# --------------------------------------------------------------------------- one point


def _method_names(methods: Any) -> list[str]:
    from dampstab.integrators import METHODS

    if methods is None:
        return list(METHODS)
    if isinstance(methods, str):
        methods = [methods]
    names = list(methods.keys() if isinstance(methods, Mapping) else methods)
    if not names:
        raise InvalidParameterError("methods must name at least one integrator")
    for name in names:
        check_choice(name, "method", METHODS)
    if len(set(names)) != len(names):
        raise InvalidParameterError(f"methods name an integrator twice: {names}")
    return names


def _regime_labels() -> list[str]:
    from dampstab.regimes import Regime

    return [regime.label for regime in Regime]


def result_columns(
    paths: Sequence[str], methods: Sequence[str], *, tol: float | None = None
) -> dict[str, str]:
    """The columns of a sweep's DataFrame and their dtypes, in order (module docstring)."""
    columns: dict[str, str] = {path: "float64" for path in paths}
    columns.update({f"stable_step[{m}]": "float64" for m in methods})
    columns.update({f"step_kind[{m}]": "string" for m in methods})
    columns["limited_by"] = "string"
    columns.update({f"regime_count[{label}]": "Int64" for label in _regime_labels()})
    if tol is not None:
        columns["recommended"] = "string"
        columns["dt"] = "float64"
    columns["error"] = "string"
    return columns


def _point_scene(scene: Scene, point: _Point) -> Scene:
    terms = list(scene.force_terms)
    changes: dict[int, dict[str, float]] = {}
    masses = None
    for target, key, value in point:
        if target is None:
            masses = value
        else:
            changes.setdefault(target, {})[key] = value
    for index, keys in changes.items():
        terms[index] = dataclasses.replace(terms[index], **keys)
    replaced: dict[str, Any] = {"force_terms": tuple(terms)}
    if masses is not None:
        replaced["masses"] = masses
    return scene.replace(**replaced)


class _OneThread:
    """BLAS and dampstab's kernels on one thread while points run in this process.

    Part of what makes a point a pure function: a dense eigensolver's last bits depend
    on the BLAS thread count, so every point runs with one BLAS thread wherever it runs
    (the parallelism is across points). OpenBLAS takes the setting from the main
    thread only -- set from another thread it does not apply, and it made an ``eigh``
    100× slower here -- so it is set from a process's main thread: around the whole
    computation by the local runner, by :class:`_OneThreadPlugin` on a cluster's
    workers, and here for a point that runs on the main thread (a local worker
    process, the synchronous scheduler). Reference-counted, so that nested or
    concurrent uses neither race on the process-wide setting nor restore it early.
    """

    def __init__(self) -> None:
        import threading

        self._lock = threading.Lock()
        self._active = 0
        self._restore: Callable[[], None] | None = None

    def __enter__(self) -> None:
        import threading

        if threading.current_thread() is not threading.main_thread():
            return
        with self._lock:
            if self._active == 0:
                self._restore = _limit_threads()
            self._active += 1

    def __exit__(self, *exc: object) -> None:
        import threading

        if threading.current_thread() is not threading.main_thread():
            return
        with self._lock:
            self._active -= 1
            if self._active == 0 and self._restore is not None:
                restore, self._restore = self._restore, None
                restore()


def _limit_threads() -> Callable[[], None]:
    from threadpoolctl import threadpool_limits

    from dampstab._kernels import set_num_threads

    limits = threadpool_limits(1)
    previous = set_num_threads(1)

    def restore() -> None:
        set_num_threads(previous)
        limits.restore_original_limits()

    return restore


_ONE_THREAD = _OneThread()


def _one_thread_plugin() -> Any:
    """A worker plugin: one BLAS thread on every worker (also one that joins) during a sweep."""
    from distributed import WorkerPlugin

    class _OneThreadPlugin(WorkerPlugin):
        name = "dampstab-sweep-one-thread"

        # sent by value (a class made here): it finds the counter by importing it there
        def setup(self, worker: Any) -> None:
            from dampstab.sweep import _ONE_THREAD

            _ONE_THREAD.__enter__()  # on the worker's event loop: its main thread

        def teardown(self, worker: Any) -> None:
            from dampstab.sweep import _ONE_THREAD

            _ONE_THREAD.__exit__()

    return _OneThreadPlugin()


def _run_point(scene: Scene, point: _Point, methods: Any, tol: float | None) -> dict[str, Any]:
    """The result columns of one point (not its parameters): a pure function of its arguments.

    A failed analysis (any exception but an interrupt) becomes the ``error`` column, so
    one bad point never loses the others.
    """
    names = _method_names(methods)
    try:
        with _ONE_THREAD:
            return _point_row(scene, point, methods, names, tol)
    except Exception as exc:  # noqa: BLE001 - recorded in the row, the sweep goes on
        text = str(exc).strip().splitlines()
        return {"error": f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")}


def _point_row(
    scene: Scene, point: _Point, methods: Any, names: Sequence[str], tol: float | None
) -> dict[str, Any]:
    variant = _point_scene(scene, point)
    analysis = variant.analyze(methods=methods)
    row: dict[str, Any] = {}
    for m in names:
        row[f"stable_step[{m}]"] = float(analysis.stable_step[m])
    for m in names:
        row[f"step_kind[{m}]"] = str(analysis.step_kind[m])
    row["limited_by"] = analysis.limited_by
    counts = analysis.regime_counts
    for label in _regime_labels():
        row[f"regime_count[{label}]"] = int(counts.get(label, 0))
    if tol is not None:
        from dampstab import tradeoff

        recommended = tradeoff(variant, methods=methods, tol=tol).recommended
        row["recommended"] = None if recommended is None else str(recommended.method)
        row["dt"] = math.nan if recommended is None else float(recommended.dt)
    row["error"] = None
    return row


# --------------------------------------------------------------------------- running


def _available_cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _init_worker() -> None:
    """A local worker process: Ctrl-C is the parent's to handle (it ends the pool)."""
    import signal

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
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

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
    from distributed import as_completed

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


def _frame(
    paths: Sequence[str],
    points: Sequence[tuple[float, ...]],
    rows: Mapping[int, Mapping[str, Any]],
    columns: Mapping[str, str],
) -> pd.DataFrame:
    import pandas as pd

    order = sorted(rows)
    records = []
    for i in order:
        record = dict(zip(paths, points[i], strict=True))
        record.update(rows[i])
        records.append([record.get(c) for c in columns])
    frame = pd.DataFrame(records, columns=list(columns), dtype=object)
    frame = frame.astype(dict(columns))
    if len(order) != len(points):
        frame.index = pd.Index(order, dtype="int64")
    return frame


def sweep(
    scene: Scene,
    vary: Mapping[str, Any],
    *,
    methods: Sequence[str] | Mapping[str, Mapping[str, Any]] | None = None,
    tol: float | None = None,
    zip: bool = False,
    client: Any = None,
    scheduler: str | None = None,
    num_workers: int | None = None,
    retries: int = 2,
    progress: Callable[[int, int], Any] | None = None,
) -> pd.DataFrame:
    """Analyze a scene over a grid of parameters: one row per point, in grid order.

    Parameters
    ----------
    scene : Scene
    vary : mapping of str to sequence of float
        Parameter path -> values: ``{"springs.k": np.geomspace(1e2, 1e4, 20),
        "drag.k": [0, 0.5, 1]}`` (paths: module docstring).
    methods : sequence of str or mapping of str to dict, optional
        The integrators (with parameters, as in
        :func:`~dampstab.particles.analysis.analyze_scene`); default every registry method.
    tol : float, optional
        Also run :func:`dampstab.tradeoff` at every point with this tolerance, for the
        ``recommended`` and ``dt`` columns (it simulates: much slower than the analysis).
    zip : bool, optional
        Take the values in step (equal lengths) instead of every combination.
    client : distributed.Client, optional
        Run on this cluster (the scene is sent once to every worker; a point whose
        worker dies is recomputed elsewhere, and a raising task is retried
        ``retries`` times). Default: this machine.
    scheduler : {"threads", "processes", "synchronous"}, optional
        Without a client, Dask's local scheduler: default "threads" (``num_workers``
        threads; "synchronous" for a single point or CPU), or "processes" (a pool of
        worker processes, kept for the next sweep; as with any multiprocessing, a script
        that sweeps with processes needs the ``if __name__ == "__main__":`` guard). On the
        benchmark's 16 cloths of 77 562 springs two threads ran 1.75× one process and two
        worker processes 1.48× (``benchmarks/bench_sweep.py``, an idle 2-core machine): the
        analysis spends its time in numpy/scipy calls that release the GIL, and threads
        send no scene or row between processes. Processes pay off for many small scenes,
        whose analysis is mostly Python.
    num_workers : int, optional
        Local workers; default the CPUs this process may use (at most one per point).
    retries : int, optional
        Retries of a failed task on a cluster (default 2).
    progress : callable, optional
        Called as ``progress(finished, total)`` after every finished point.

    Returns
    -------
    pandas.DataFrame
        The columns of the module docstring, index ``0 … n−1`` in grid order.

    Raises
    ------
    InvalidParameterError
        For a bad path or value (:func:`sweep_grid`), bad ``methods``, ``tol``,
        ``scheduler`` or ``num_workers``, all before any work.
    SweepInterrupted
        On Ctrl-C (a :class:`KeyboardInterrupt`), with the finished rows.
    ImportError
        Without the ``sweep`` extra (Dask and pandas).

    Notes
    -----
    A point whose analysis raises gets its message in the ``error`` column and
    missing values elsewhere; the other points are processed as usual.
    """
    _require_extra()
    paths, grid = sweep_grid(scene, vary, zip=zip)
    names = _method_names(methods)
    if isinstance(methods, str):
        methods = [methods]
    methods = dict(methods) if isinstance(methods, Mapping) else names
    if tol is not None:
        if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating, np.integer)):
            raise InvalidParameterError(f"tol must be a number > 0, got {tol!r}")
        tol = float(tol)
        if not (math.isfinite(tol) and tol > 0):
            raise InvalidParameterError(f"tol must be finite and > 0, got {tol!r}")
    if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
        raise InvalidParameterError(f"retries must be an integer >= 0, got {retries!r}")
    if client is not None and not callable(getattr(client, "submit", None)):
        raise InvalidParameterError(
            f"client must be a distributed.Client, got {type(client).__name__}"
        )
    if scheduler is not None:
        check_choice(scheduler, "scheduler", LOCAL_SCHEDULERS)
        if client is not None:
            raise InvalidParameterError("give a client or a local scheduler, not both")
    if num_workers is not None and (
        isinstance(num_workers, bool)
        or not isinstance(num_workers, (int, np.integer))
        or num_workers < 1
    ):
        raise InvalidParameterError(f"num_workers must be an integer >= 1, got {num_workers!r}")
    columns = result_columns(paths, names, tol=tol)
    targets = [_resolve_path(scene, path) for path in paths]
    points = [_point_assignments(targets, values) for values in grid]
    rows: dict[int, dict[str, Any]] = {}

    def report(index: int, row: dict[str, Any]) -> None:
        rows[index] = row
        if progress is not None:
            progress(len(rows), len(points))

    try:
        if client is not None:
            _run_distributed(client, scene, points, methods, tol, report, int(retries))
        else:
            workers = min(int(num_workers or _available_cpus()), len(points))
            chosen = scheduler or ("threads" if workers > 1 else "synchronous")
            _run_local(scene, points, methods, tol, report, chosen, max(workers, 1))
    except KeyboardInterrupt:
        raise SweepInterrupted(_frame(paths, grid, rows, columns), len(points)) from None
    return _frame(paths, grid, rows, columns)


# --------------------------------------------------------------------------- files


def results_format(path: str | os.PathLike[str]) -> str:
    """The format of a results file by its suffix: ``"parquet"`` or ``"csv"``."""
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in FORMATS:
        raise InvalidParameterError(
            f"sweep results: unknown file type {suffix or '(none)'!r} of {os.fspath(path)!r}; "
            f"use one of: {', '.join(FORMATS)}"
        )
    return FORMATS[suffix]


def write_results(frame: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write a sweep's DataFrame to ``path`` (``.parquet``/``.pq`` or ``.csv``), atomically.

    The previous file stays until the new one is complete (:func:`dampstab._io.atomic_write`);
    only a regular file is written. The index is not written (the parameter columns
    identify the points).

    Returns
    -------
    Path
        Where it was written.
    """
    from dampstab._io import atomic_write, check_output_file

    kind = results_format(path)
    dest = check_output_file(path, what="sweep results")
    if kind == "parquet":
        with atomic_write(dest, "wb") as fh:
            frame.to_parquet(fh, index=False)
    else:
        with atomic_write(dest, "w", newline="") as fh:
            frame.to_csv(fh, index=False, lineterminator="\n")
    return dest


def read_results(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read what :func:`write_results` wrote, with the column dtypes of :func:`sweep`.

    A CSV's floats are parsed exactly (pandas' round-trip parser) and only an empty
    field is missing, so a force named ``"NA"`` stays a name.
    """
    import pandas as pd

    from dampstab._io import CSV_MAX_BYTES, read_limited

    kind = results_format(path)
    if kind == "parquet":
        return pd.read_parquet(path)
    import io

    data = read_limited(path, CSV_MAX_BYTES, "sweep results")
    header = pd.read_csv(io.BytesIO(data), nrows=0).columns
    dtypes = {}
    for name in header:
        if name.startswith(("step_kind[",)) or name in ("limited_by", "recommended", "error"):
            dtypes[name] = "string"
        elif name.startswith("regime_count["):
            dtypes[name] = "Int64"
        else:
            dtypes[name] = "float64"
    # exact float parsing: the default from pandas 3 on (which deprecates the option)
    exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
    return pd.read_csv(
        io.BytesIO(data),
        dtype=dtypes,
        keep_default_na=False,
        na_values=[""],
        **exact,
    )


# ``dampstab.sweep`` is the function until ``import dampstab.sweep`` binds the module there:
# then the module answers the call.
class _CallableModule(types.ModuleType):
    def __call__(self, *args: Any, **kwargs: Any) -> pd.DataFrame:
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
