"""Optional fused kernels for the hot paths of :mod:`dampstab.regimes` (numba).

The numpy path of :func:`dampstab.regimes.classify` and
:func:`dampstab.regimes.eigenvalues` makes one pass over memory per ufunc
(validation, ``frexp``, two ``ldexp``, the error-free square, four or five
``np.where``): about twenty passes and as many temporaries of the input's size.
The kernels here do the same arithmetic in *one* pass per element, including the
finiteness check.

What they pay (``benchmarks/bench_regimes.py``, the figures ``classify [numba vs numpy
path]`` and ``eigenvalues [numba vs numpy path]``, each the numpy path's time over the
kernels' in one process; measured on 2 cores, interleaved medians, 10⁶ and 10⁷ pairs):
``classify`` 35-70×, ``eigenvalues`` 35-40×; at 4096 elements (:data:`MIN_SIZE`) still
8× (5× at 1024), and :func:`dampstab.regimes.propagator`, which once took a third kernel
for its eigenvalues, only 1.48× (deleted). numba itself costs ≈ 0.3 s to import and load
the cached code, once per process, which a few small calls would never repay: the kernels
are imported only once a process has sent :data:`IMPORT_AFTER` elements through the numpy
path in calls of :data:`MIN_SIZE` or more (≈ 0.2-1 s of its work, about the import's
cost), so a script that classifies 10⁶ pairs once stays on numpy, and a long run pays at
most about twice what it would with foresight. Never at ``import dampstab``.

Each kernel is two loops. The first is branch-free (selects only, so LLVM
vectorizes it) and handles every *ordinary* lane -- finite, with the scaling
exponent ``k`` of ``max(|a_v|, √|a_x|)`` in [-510, 511] -- reading ``frexp``'s
exponent from the float's bits and forming ``ldexp`` as a product by a power of two
built from bits (register bit casts), and the rounding error of ``a_v²`` as one fused
multiply-add; it counts the other lanes. The second, run only when that count is not
zero, redoes the rare lanes (zeros of both inputs, subnormal or huge scales, NaN/inf)
with ``math.frexp``/``math.ldexp``. These intrinsics are what the kernels' speed rests
on: a plain numba loop of the same arithmetic with ``math.frexp``/``math.ldexp`` and
Dekker's splitting (no vectorization) measured 9-19× slower, only 2-5× the numpy path.

Agreement with the numpy path: the same regimes, and the same eigenvalues to a few ulps
(``tests/test_kernels.py``, on random, adversarial and extreme inputs; in fact the
operations are the numpy path's, in the same order, with no ``fastmath``, and the FMA's
error term equals Dekker's wherever the result depends on it, so today they agree bit
for bit -- but that is not a promise). Invalid input raises exactly the numpy path's
error (the message is built by :func:`dampstab._validation.as_finite_array`).

Set the environment variable ``DAMPSTAB_DISABLE_NUMBA=1`` to force the numpy
path (for comparisons and debugging); numba's own ``NUMBA_DISABLE_JIT=1`` (or
``numba.config.DISABLE_JIT``) does the same, since the kernels cannot run uncompiled.

Threads
-------
An array of at least :data:`PARALLEL_MIN_SIZE` (2²⁰) elements per thread is cut into
contiguous pieces, one per thread, that run concurrently: the kernels release the GIL
(``nogil``), the main thread works on the first piece and a small persistent pool
(:func:`_run_pieces`) on the others; each element is computed by the same code whichever
piece holds it. What it pays (``benchmarks/bench_regimes.py``, the figures ``classify
[threads vs 1 thread]`` and ``eigenvalues [threads vs 1 thread]``): 1.77× ``classify``
and 1.84× ``eigenvalues`` on 10⁷ pairs on two idle cores (the full run of 2026-12-12,
``[public]`` against ``[public, 1 thread]``); on this shared machine under a load of two,
0.95-1.6×, and 0.8-0.95× on 10⁶ pairs -- hence the threshold, 16× the one before (which
split from 2¹⁷ per thread). The number of threads is :func:`get_num_threads`: what
:func:`set_num_threads` set, else the environment variable ``DAMPSTAB_NUM_THREADS``, else
``OMP_NUM_THREADS`` (which joblib/loky and most job schedulers set in their workers), else
the CPUs this process may run on (``set_num_threads(1)`` makes every call serial, e.g.
when the caller runs its own threads). The same pool and setting split the sparse scene
analysis's mat-vecs (``dampstab.particles._lanczos._RowSplit``). The pool only grows: a
call that needs more workers gets a new, larger pool, and the old one is left to finish
(never shut down under a concurrent caller); a forked child starts without one.

Notes
-----
Tested with numba 0.68.1, which declares numpy >= 1.22, < 2.6. ``cache=True`` keeps
the compiled code between sessions (the first call otherwise pays about a second
of compilation).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import importlib.util
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, broadcast_named

__all__ = [
    "AVAILABLE",
    "IMPORT_AFTER",
    "MIN_SIZE",
    "classify",
    "eigenvalues",
    "get_num_threads",
    "set_num_threads",
    "try_classify",
    "try_eigenvalues",
]

#: Below this many elements the kernels are not called (their ratio to the numpy path
#: falls below 1.5× in the small arrays where numpy's per-call overhead dominates).
MIN_SIZE: int = 4096

#: The kernels (and numba) are imported once the calls that could have taken them have
#: sent this many elements through the numpy path: about the import's cost in numpy work.
IMPORT_AFTER: int = 1 << 23

_numpy_elements = 0  # elements of MIN_SIZE-or-larger calls taken by numpy before the import

#: Below this many elements per thread a call is not split over threads (see the module's
#: Threads section: the split pays on 10⁷ pairs, not measurably on 10⁶).
PARALLEL_MIN_SIZE: int = 1 << 20

_ALIGN = 64  # piece boundaries fall on multiples of 64 elements (whole cache lines of output)

_thread_setting: int | None = None  # set_num_threads; None: the environment or the CPU count
_pool: concurrent.futures.ThreadPoolExecutor | None = None
_pool_workers = 0  # how many workers _pool has
_pool_lock = threading.Lock()


def _forget_pool_after_fork() -> None:
    # the child has none of the parent's threads, and the lock may have been held by one
    global _pool, _pool_workers, _pool_lock
    _pool, _pool_workers, _pool_lock = None, 0, threading.Lock()


if hasattr(os, "register_at_fork"):  # pragma: no branch - POSIX
    os.register_at_fork(after_in_child=_forget_pool_after_fork)


def _disabled_by(variable: str) -> bool:
    return os.environ.get(variable, "").strip() not in ("", "0")


def _numba_wanted() -> bool:
    """numba is installed (found without importing it: its import costs ~1 s) and not disabled.

    ``NUMBA_DISABLE_JIT=1`` disables it too: numba then runs its functions as plain
    Python, where the kernels' intrinsics (bit casts, the fused multiply-add) raise
    NotImplementedError, and the loops would be slower than numpy anyway.
    """
    if _disabled_by("DAMPSTAB_DISABLE_NUMBA") or _disabled_by("NUMBA_DISABLE_JIT"):
        return False
    return importlib.util.find_spec("numba") is not None


#: True when the fused kernels can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()


def _numba_module(name: str) -> Any:
    """The module ``name`` of jitted code, imported on first use (then from
    ``sys.modules``); ImportError if numba itself could not be imported there (such a
    module imports without numba, with ``numba = None``)."""
    module = importlib.import_module(name)
    if module.numba is None:
        raise ImportError("numba could not be imported")
    if not module.JIT:
        # imported while numba's JIT was off (its configuration, or numba.config.DISABLE_JIT
        # set at run time): plain Python, whose intrinsics cannot run there. It is not kept,
        # so that an import with the JIT back on compiles it (the springs' pass; the
        # classifier's kernels, once refused, stay off for the process: _accepts)
        if sys.modules.get(name) is module:
            sys.modules.pop(name, None)
        parent, _, child = name.rpartition(".")
        if getattr(sys.modules.get(parent), child, None) is module:
            with contextlib.suppress(AttributeError):
                delattr(sys.modules[parent], child)
        raise ImportError("numba's JIT is disabled (numba.config.DISABLE_JIT)")
    if getattr(getattr(module.numba, "config", None), "DISABLE_JIT", False):
        # compiled, then switched off at run time: kept for when it is back
        raise ImportError("numba's JIT is disabled (numba.config.DISABLE_JIT)")
    return module


def _compiled() -> Any:
    """The jitted kernels (:mod:`dampstab._kernels_numba`), imported on the first large call."""
    return _numba_module("dampstab._kernels_numba")


def _available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _environment_threads() -> int | None:
    raw = os.environ.get("DAMPSTAB_NUM_THREADS", "").strip()
    if not raw:
        # OMP_NUM_THREADS as numexpr reads it: only a plain positive integer counts
        omp = os.environ.get("OMP_NUM_THREADS", "").strip()
        return int(omp) if omp.isascii() and omp.isdigit() and int(omp) > 0 else None

    try:
        value = int(raw)
    except ValueError:
        value = 0
    if value < 1:
        raise InvalidParameterError(
            f"the environment variable DAMPSTAB_NUM_THREADS must be a positive integer, got {raw!r}"
        )
    return value


def get_num_threads() -> int:
    """The number of threads the fused kernels and the sparse analysis split large work over.

    Returns
    -------
    int
        What :func:`set_num_threads` set, else the environment variable
        ``DAMPSTAB_NUM_THREADS``, else ``OMP_NUM_THREADS`` (a positive integer; set
        by joblib/loky in its workers), else the number of CPUs this process may
        run on.

    Raises
    ------
    InvalidParameterError
        If ``DAMPSTAB_NUM_THREADS`` is set to anything but a positive integer.

    Notes
    -----
    The threads split the numba kernels' large arrays (:func:`dampstab.classify`,
    :func:`dampstab.eigenvalues` on float64 arrays of ≥ 2²⁰ elements per thread) and the
    mat-vecs of the sparse scene analysis (:func:`dampstab.particles.analyze_scene`,
    matrices of ≥ 2·10⁶ entries); the numpy kernel path is serial.

    Examples
    --------
    >>> import dampstab
    >>> dampstab.get_num_threads() >= 1
    True
    """
    if _thread_setting is not None:
        return _thread_setting
    from_environment = _environment_threads()
    return from_environment if from_environment is not None else _available_cpus()


def set_num_threads(threads: int | None) -> int | None:
    """Set the number of threads of the fused kernels and the sparse analysis's mat-vecs;
    ``None`` restores the default.

    Parameters
    ----------
    threads : int or None
        A positive integer, or None for the default of :func:`get_num_threads`.

    Returns
    -------
    int or None
        The previous setting (None if it was the default), so that a caller can
        restore it.

    Raises
    ------
    InvalidParameterError
        If ``threads`` is not a positive integer or None.

    Examples
    --------
    >>> import dampstab
    >>> previous = dampstab.set_num_threads(1)   # serial, e.g. inside the caller's own threads
    >>> dampstab.get_num_threads()
    1
    >>> dampstab.set_num_threads(previous)
    1
    """
    global _thread_setting
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise InvalidParameterError(
                f"threads must be a positive integer or None, got {threads!r}"
            )
        threads = int(threads)
    previous, _thread_setting = _thread_setting, threads
    return previous


def _executor(workers: int) -> concurrent.futures.ThreadPoolExecutor:
    """A persistent pool with at least ``workers`` threads.

    A larger pool replaces a smaller one without shutting it down: another thread
    may be submitting to it right now; once unreferenced, its idle workers exit.
    """
    global _pool, _pool_workers
    with _pool_lock:
        if _pool is None or _pool_workers < workers:
            _pool = concurrent.futures.ThreadPoolExecutor(
                max_workers=workers, thread_name_prefix="dampstab-kernels"
            )
            _pool_workers = workers
        return _pool


def _run_pieces(piece: Callable[..., Any], items: Sequence[Sequence[Any]]) -> list[Any]:
    """``[piece(*item) for item in items]``, concurrently: the first item in the calling
    thread, the others on the shared pool. Every piece has finished when this returns or
    raises; a worker's exception is re-raised (the caller's own first)."""
    if len(items) == 1:
        return [piece(*items[0])]
    pool = _executor(len(items) - 1)
    futures = [pool.submit(piece, *item) for item in items[1:]]
    try:
        first = piece(*items[0])
    finally:
        concurrent.futures.wait(futures)
    return [first] + [future.result() for future in futures]


def _piece_bounds(n: int) -> list[tuple[int, int]]:
    """Contiguous pieces of ``range(n)``, one per thread, each at least PARALLEL_MIN_SIZE long."""
    pieces = max(1, min(get_num_threads(), n // PARALLEL_MIN_SIZE))
    cuts = [0] + [(n * j // pieces) // _ALIGN * _ALIGN for j in range(1, pieces)] + [n]
    return list(zip(cuts[:-1], cuts[1:], strict=True))


def _run(
    kernel: str,
    inputs: Sequence[NDArray[Any]],
    scalars: Sequence[float],
    outputs: Sequence[NDArray[Any]],
) -> bool:
    """Run ``_<kernel>_fast`` (then ``_exact`` where needed) piece by piece over threads.

    ``inputs`` and ``outputs`` share their first axis (length n); each piece passes
    flat, contiguous views ``a[lo:hi].reshape(-1)`` to the kernels, in the order
    inputs, scalars, outputs. Returns False if a non-finite input was met.
    """
    compiled = _require()
    fast = getattr(compiled, f"_{kernel}_fast")
    exact = getattr(compiled, f"_{kernel}_exact")

    def piece(lo: int, hi: int) -> bool:
        args = [a[lo:hi] for a in inputs] + list(scalars)
        args += [out[lo:hi].reshape(-1) for out in outputs]
        return not (fast(*args) and exact(*args) >= 0)

    return all(_run_pieces(piece, _piece_bounds(inputs[0].shape[0])))


def _flat_pair(
    ax: NDArray[Any], av: NDArray[Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[int, ...]]:
    """Broadcast and flatten to contiguous float64 vectors (views when already contiguous)."""
    ax = np.asarray(ax, dtype=np.float64)
    av = np.asarray(av, dtype=np.float64)
    if ax.shape != av.shape:
        ax, av = broadcast_named(a_x=ax, a_v=av)
    shape = ax.shape
    return np.ravel(ax, order="C"), np.ravel(av, order="C"), shape


def _raise_not_finite(ax: NDArray[Any], av: NDArray[Any]) -> None:
    # Reproduce the numpy path's message exactly (and its argument order).
    as_finite_array(ax, "a_x")
    as_finite_array(av, "a_v")
    raise InvalidParameterError("a_x and a_v must be finite")  # pragma: no cover - unreachable


def _require() -> Any:
    if not AVAILABLE:
        raise RuntimeError("dampstab._kernels needs numba, which is not installed (or is disabled)")
    return _compiled()


def _output(
    out: NDArray[Any] | None, size: int, dtype: Any, columns: int = 0
) -> tuple[NDArray[Any], bool]:
    """A C-contiguous (size,) or (size, columns) array to write: ``out`` itself when it is
    C-contiguous (checked by the caller for dtype and shape), else a new one; and whether
    it still has to be copied into ``out``."""
    shape = (size, columns) if columns else (size,)
    if out is not None and out.flags.c_contiguous:
        return out.reshape(shape), False
    return np.empty(shape, dtype=dtype), out is not None


def _delivered(result: NDArray[Any], out: NDArray[Any] | None, copy: bool) -> NDArray[Any]:
    """``result`` (already in its final shape), or ``out`` once it holds it."""
    if out is None:
        return result
    if copy:
        out[...] = result
    return out


def classify(
    ax: NDArray[Any], av: NDArray[Any], rtol: float, out: NDArray[np.int8] | None = None
) -> NDArray[np.int8]:
    """Fused :func:`dampstab.regimes.classify` (array path, one pass).

    Parameters
    ----------
    ax, av : ndarray of float64, shape (...)
        Broadcast against each other. Not yet validated: the kernel checks
        finiteness in the same pass.
    rtol : float
        Already validated (a finite scalar ``>= 0``).
    out : ndarray of int8, shape (...), optional
        Already validated (dtype and broadcast shape); written in place.

    Returns
    -------
    ndarray of int8, shape (...)
        The numpy path's result (``out`` if given): the same regimes, eigenvalues to a
        few ulps.

    Raises
    ------
    InvalidParameterError
        With the numpy path's message, if an entry is not finite.
    """
    fx, fv, shape = _flat_pair(ax, av)
    result, copy = _output(out, fx.size, np.int8)
    if not _run("classify", (fx, fv), (float(rtol),), (result,)):
        _raise_not_finite(ax, av)
    return _delivered(result.reshape(shape), out, copy)


def eigenvalues(
    ax: NDArray[Any], av: NDArray[Any], out: NDArray[np.complex128] | None = None
) -> NDArray[np.complex128]:
    """Fused :func:`dampstab.regimes.eigenvalues` (one pass).

    Parameters
    ----------
    ax, av : ndarray of float64, shape (...)
        Broadcast against each other; finiteness is checked in the same pass.
    out : ndarray of complex128, shape (..., 2), optional
        Already validated (dtype and shape); written in place.

    Returns
    -------
    ndarray of complex128, shape (..., 2)
        The numpy path's result (``out`` if given): the same regimes, eigenvalues to a
        few ulps.
    """
    fx, fv, shape = _flat_pair(ax, av)
    result, copy = _output(out, fx.size, np.complex128, 2)
    # the kernels write the float64 view (4 per pair: re1, im, re2, -im)
    if not _run("eigenvalues", (fx, fv), (), (result.view(np.float64),)):
        _raise_not_finite(ax, av)
    return _delivered(result.reshape(shape + (2,)), out, copy)


def _accepts(*arrays: Any) -> bool:
    """Whether the kernels should take this call: numba present, float64 arrays of at least
    :data:`MIN_SIZE` elements, and the kernels loaded or :data:`IMPORT_AFTER` reached.

    Anything else (lists, scalars, other dtypes, small arrays) stays on the numpy path,
    which converts and validates it.
    """
    global _numpy_elements
    if not AVAILABLE:
        return False
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays):
        return False
    size = max(a.size for a in arrays)
    if size < MIN_SIZE:
        return False
    if "dampstab._kernels_numba" not in sys.modules:
        _numpy_elements += size
        if _numpy_elements < IMPORT_AFTER:
            return False
    try:
        _compiled()
    except ImportError:  # pragma: no cover - numba found but broken: stay on the numpy path
        _disable()
        return False
    return True


def _disable() -> None:  # pragma: no cover - see _accepts
    global AVAILABLE
    AVAILABLE = False


def try_classify(
    a_x: Any, a_v: Any, rtol: float, out: NDArray[np.int8] | None = None
) -> NDArray[np.int8] | None:
    """:func:`classify` if the kernels take this call (see :func:`_accepts`), else None."""
    return classify(a_x, a_v, rtol, out) if _accepts(a_x, a_v) else None


def try_eigenvalues(
    a_x: Any, a_v: Any, out: NDArray[np.complex128] | None = None
) -> NDArray[np.complex128] | None:
    """:func:`eigenvalues` if the kernels take this call, else None."""
    return eigenvalues(a_x, a_v, out) if _accepts(a_x, a_v) else None
