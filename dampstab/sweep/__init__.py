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

The parts: the grid (parameter paths, values, points; :func:`sweep_grid`) in
``sweep/_grid.py``, one point's row (:func:`result_columns`) in ``sweep/_point.py``,
running the points on Dask in ``sweep/_run.py`` and the results (the DataFrame,
:func:`write_results`, :func:`read_results`) in ``sweep/_results.py``; :func:`sweep`
itself is here, and every public name is importable from ``dampstab.sweep``.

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

import math
import sys
import types
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dampstab._validation import InvalidParameterError, check_choice
from dampstab.sweep._grid import (
    MAX_POINTS,
    PARTICLES,
    _point_assignments,
    _resolve_path,
    parameter_keys,
    sweep_grid,
)
from dampstab.sweep._point import _method_names, result_columns
from dampstab.sweep._results import FORMATS as FORMATS
from dampstab.sweep._results import _frame, read_results, results_format, write_results
from dampstab.sweep._run import _POOLS as _POOLS  # noqa: F401  (benchmarks/bench_sweep.py)
from dampstab.sweep._run import LOCAL_SCHEDULERS, _available_cpus, _run_distributed, _run_local
from dampstab.sweep._run import _process_pool as _process_pool  # noqa: F401  (idem)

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

# the functions defined in the parts keep ``dampstab.sweep`` as their module, as before the
# split (tracebacks, pickles and the documentation name them so)
for _function in (
    parameter_keys,
    sweep_grid,
    result_columns,
    results_format,
    write_results,
    read_results,
):
    _function.__module__ = __name__
del _function

_EXTRA_HINT = "dampstab sweeps need the optional 'sweep' extra: pip install 'dampstab[sweep]'"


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


# ``dampstab.sweep`` is the function until ``import dampstab.sweep`` binds the module there:
# then the module answers the call.
class _CallableModule(types.ModuleType):
    def __call__(self, *args: Any, **kwargs: Any) -> pd.DataFrame:
        return sweep(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
