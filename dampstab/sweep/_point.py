"""One point of a sweep: its row (the analysis, and the trade-off with ``tol``), on one thread."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from threadpoolctl import threadpool_limits

from dampstab._kernels import set_num_threads
from dampstab.integrators import method_parameters
from dampstab.regimes import Regime
from dampstab.sweep._grid import _Point, _point_scene
from dampstab.workprecision import tradeoff

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = ["result_columns"]


def _method_names(methods: Any) -> list[str]:
    """The names of a method selection (:func:`dampstab.integrators.method_parameters`)."""
    return list(method_parameters(methods, at_least_one=True))


def _regime_labels() -> list[str]:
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
        self._lock = threading.Lock()
        self._active = 0
        self._restore: Callable[[], None] | None = None

    def __enter__(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        with self._lock:
            if self._active == 0:
                self._restore = _limit_threads()
            self._active += 1

    def __exit__(self, *exc: object) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        with self._lock:
            self._active -= 1
            if self._active == 0 and self._restore is not None:
                restore, self._restore = self._restore, None
                restore()


def _limit_threads() -> Callable[[], None]:
    limits = threadpool_limits(1)
    previous = set_num_threads(1)

    def restore() -> None:
        set_num_threads(previous)
        limits.restore_original_limits()

    return restore


_ONE_THREAD = _OneThread()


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
        recommended = tradeoff(variant, methods=methods, tol=tol).recommended
        row["recommended"] = None if recommended is None else str(recommended.method)
        row["dt"] = math.nan if recommended is None else float(recommended.dt)
    row["error"] = None
    return row
