"""classify + eigenvalues on many (a_x, a_v) pairs, against the peers and the machine.

Baselines, all in the same process:

* the memory-bandwidth limit: ``np.copyto`` of both inputs into preallocated
  arrays (reads 16 B and writes 16 B per pair; ``classify`` reads 16 B and
  writes 1 B, so a fused single pass can beat it);
* stacked ``numpy.linalg.eigvals`` on the prebuilt ``(N, 2, 2)`` matrices
  (building the stack is *not* charged to the baseline);
* a Python loop over ``control.damp(control.ss(...))``, on a subset, scaled
  per system.

dampstab is timed two ways when it can be: the public functions as a user
calls them (whatever path :mod:`dampstab.regimes` takes: the fused numba kernels
of :mod:`dampstab._kernels`, loaded first -- a process that has repaid numba's
import, see ``_kernels.IMPORT_AFTER``) and the numpy path (kernels switched off);
plus the pure-numpy chunked fusion of :mod:`benchmarks.numpy_fusion`. The figures
``classify [numba vs numpy path]`` and ``eigenvalues [numba vs numpy path]`` are the
ratios that keep the kernels (the rule: ≥ 1.5× on the call a user makes, against what
they would have without them), named in ``dampstab/_kernels.py``. Against stacked
eigvals, "classify + eigenvalues" is also timed as one call (:func:`dampstab.spectrum`)
and into preallocated results (``out=``). Each variant is checked to return the public
result (the same regimes, eigenvalues to a few ulps) before it is timed.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from benchmarks._timing import AreaResult, Figure, Timing, compare, time_call

NAME = "regimes"
TITLE = "classify + eigenvalues"


def _pairs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Stable systems over six decades of frequency, ζ spread around 1 (every damped regime)."""
    rng = np.random.default_rng(seed)
    omega = 10.0 ** rng.uniform(-3.0, 3.0, n)
    zeta = 10.0 ** rng.uniform(-2.0, 2.0, n)
    a_x = -(omega * omega)
    a_v = -2.0 * zeta * omega
    a_v[::97] = 0.0  # some undamped systems
    return a_x, a_v


@contextlib.contextmanager
def _numpy_path() -> Iterator[None]:
    """Switch the fused kernels off (only matters once dampstab.regimes dispatches to them)."""
    from dampstab import _kernels

    saved = _kernels.AVAILABLE
    _kernels.AVAILABLE = False
    try:
        yield
    finally:
        _kernels.AVAILABLE = saved


def _damp_loop(a_x: np.ndarray, a_v: np.ndarray) -> None:
    import control

    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0, 0.0]])
    d = np.zeros((1, 1))
    for ax, av in zip(a_x.tolist(), a_v.tolist(), strict=True):
        system = control.ss(np.array([[0.0, 1.0], [ax, av]]), b, c, d)
        control.damp(system, doprint=False)


def run(quick: bool) -> AreaResult:
    import dampstab
    from dampstab import _kernels

    started = time.perf_counter()
    n = 200_000 if quick else 10_000_000
    n_damp = 20 if quick else 2_000
    repeats = 3 if quick else 5
    slow_repeats = 2 if quick else 3
    rtol = dampstab.DEFAULT_CRITICAL_RTOL
    a_x, a_v = _pairs(n)
    notes: list[str] = []
    timings: list[Timing] = []
    figures: list[Figure] = []

    if _kernels.AVAILABLE:
        _kernels._compiled()  # loaded: every call of MIN_SIZE or more takes the kernels
    reference_class = dampstab.classify(a_x, a_v)
    reference_eig = dampstab.eigenvalues(a_x, a_v)
    one_call = dampstab.spectrum(a_x, a_v)
    if not (
        np.array_equal(one_call.regime, reference_class)
        and np.allclose(one_call.eigenvalues, reference_eig, rtol=1e-15, atol=0)
    ):
        raise AssertionError("dampstab.spectrum differs from dampstab.classify/eigenvalues")
    del one_call
    dispatches = False
    if _kernels.AVAILABLE:
        fused_class = _kernels.classify(a_x, a_v, rtol)
        fused_eig = _kernels.eigenvalues(a_x, a_v)
        with _numpy_path():
            numpy_class = dampstab.classify(a_x, a_v)
            numpy_eig = dampstab.eigenvalues(a_x, a_v)
        if not (
            np.array_equal(fused_class, numpy_class)
            and np.allclose(fused_eig, numpy_eig, rtol=1e-15, atol=0)
        ):
            raise AssertionError("the fused kernels differ from the numpy path")
        del numpy_class, numpy_eig
        dispatches = _uses_kernels()
        notes.append(
            "dampstab.regimes dispatches to the fused kernels"
            if dispatches
            else "dampstab.regimes does not dispatch to dampstab._kernels yet: "
            "the public figures are the numpy path; see the 'fused kernel' rows"
        )
    else:
        notes.append("numba not installed (or DAMPSTAB_DISABLE_NUMBA set): no fused kernels")
    from benchmarks.numpy_fusion import chunked_classify

    with _numpy_path():
        if not np.array_equal(chunked_classify(a_x, a_v, rtol), reference_class):
            raise AssertionError(
                "benchmarks.numpy_fusion.chunked_classify differs from dampstab.classify"
            )

    dest_x, dest_v = np.empty_like(a_x), np.empty_like(a_v)

    def copy_inputs() -> None:
        np.copyto(dest_x, a_x)
        np.copyto(dest_v, a_v)

    copy = ("copy inputs (np.copyto, 2 arrays)", copy_inputs, n)
    variants: list[tuple[str, Any, Any]] = [
        ("public", lambda: dampstab.classify(a_x, a_v), lambda: dampstab.eigenvalues(a_x, a_v)),
    ]
    if _kernels.AVAILABLE and not dispatches:
        variants.append(
            (
                "fused kernel",
                lambda: _kernels.classify(a_x, a_v, rtol),
                lambda: _kernels.eigenvalues(a_x, a_v),
            )
        )
    if _kernels.AVAILABLE and dispatches:
        variants.append(
            ("numpy path", _off(dampstab.classify, a_x, a_v), _off(dampstab.eigenvalues, a_x, a_v))
        )

    # -- against the memory-bandwidth limit
    for label, classify, eigen in variants:
        r = repeats if label != "numpy path" else slow_repeats
        t_ours, t_copy, fig = compare(
            (f"classify [{label}]", classify, n),
            copy,
            repeats=r,
            figure=f"classify [{label}] vs input copy",
            target=1.0,
            note="throughput ratio: copy time / classify time for the same pairs",
        )
        timings += [t_ours, t_copy]
        figures.append(fig)
        t_eig, t_copy, fig = compare(
            (f"eigenvalues [{label}]", eigen, n),
            copy,
            repeats=r,
            figure=f"eigenvalues [{label}] vs input copy",
            note="eigenvalues also writes 32 B per pair (complex128 x 2)",
        )
        timings += [t_eig, t_copy]
        figures.append(fig)

    if _kernels.AVAILABLE and dispatches:
        # the ratios that keep the kernels: the public call, numba against the numpy path
        public = (("classify", dampstab.classify), ("eigenvalues", dampstab.eigenvalues))
        for name, function in public:
            t_ours, t_numpy, fig = compare(
                (f"{name} [public]", lambda f=function: f(a_x, a_v), n),
                (f"{name} [numpy path]", _off(function, a_x, a_v), n),
                repeats=slow_repeats,
                figure=f"{name} [numba vs numpy path]",
                target=1.5,
                note="numpy-path time / kernel time, same call (dampstab/_kernels.py keeps "
                "the kernels on this ratio)",
            )
            timings += [t_ours, t_numpy]
            figures.append(fig)
        if dampstab.get_num_threads() > 1:
            # the ratio that keeps the kernels' split over threads (dampstab/_kernels.py)
            for name, function in public:
                t_ours, t_serial, fig = compare(
                    (f"{name} [public]", lambda f=function: f(a_x, a_v), n),
                    (f"{name} [public, 1 thread]", _serial(function, a_x, a_v), n),
                    repeats=repeats,
                    figure=f"{name} [threads vs 1 thread]",
                    target=1.5 if n >= 2 * _kernels.PARALLEL_MIN_SIZE else None,
                    note=f"1-thread time / {dampstab.get_num_threads()}-thread time, same call"
                    + ("" if n >= 2 * _kernels.PARALLEL_MIN_SIZE else " (below the split: ~1)"),
                )
                timings += [t_ours, t_serial]
                figures.append(fig)

    t_chunk, t_copy, fig = compare(
        ("classify [numpy chunked fusion]", lambda: chunked_classify(a_x, a_v, rtol), n),
        copy,
        repeats=slow_repeats,
        figure="classify [numpy chunked fusion] vs input copy",
        target=1.0,
        note="benchmarks/numpy_fusion.py: out= ufuncs on 8192-element chunks, same results",
    )
    timings += [t_chunk, t_copy]
    figures.append(fig)
    if not (_kernels.AVAILABLE and dispatches):
        with _numpy_path():
            numpy_time = time_call(
                "classify [numpy path]",
                lambda: dampstab.classify(a_x, a_v),
                items=n,
                repeats=slow_repeats,
            )
        figures.append(
            Figure(
                "numpy chunked fusion vs numpy path (classify)",
                numpy_time.median_s / t_chunk.median_s,
                note="speed-up of the pure-numpy fusion over dampstab's numpy path",
            )
        )
        timings.append(numpy_time)

    # -- against stacked LAPACK eigvals
    stack = np.zeros((n, 2, 2))
    stack[:, 0, 1] = 1.0
    stack[:, 1, 0] = a_x
    stack[:, 1, 1] = a_v
    eigvals = ("numpy.linalg.eigvals, stacked (N, 2, 2)", lambda s=stack: np.linalg.eigvals(s), n)

    def against_eigvals(label: str, call: Any, note: str, baseline: Any = eigvals) -> None:
        t_ours, t_lapack, fig = compare(
            (f"classify + eigenvalues [{label}]", call, n),
            baseline,
            repeats=slow_repeats,
            warmup=False,
            figure=f"classify + eigenvalues [{label}] vs stacked eigvals",
            target=100.0,
            note=note,
        )
        timings.extend([t_ours, t_lapack])
        figures.append(fig)

    for label, classify, eigen in variants:
        against_eigvals(
            label,
            lambda c=classify, e=eigen: (c(), e()),
            "eigvals time / (classify + eigenvalues) time, same N; stack built beforehand",
        )
    # the same in one call (dampstab.spectrum): one pass over the inputs instead of two
    against_eigvals(
        "public, one call: spectrum",
        lambda: dampstab.spectrum(a_x, a_v),
        "eigvals time / spectrum time: both results fresh, the inputs read once",
    )
    # the same with the results written into arrays the caller keeps between calls
    # (out=): no allocation, no page faults of a fresh 330 MB result
    out_class = np.zeros(n, dtype=np.int8)
    out_eig = np.zeros((n, 2), dtype=np.complex128)
    against_eigvals(
        "public, out=",
        lambda c=out_class, e=out_eig: (
            dampstab.classify(a_x, a_v, out=c),
            dampstab.eigenvalues(a_x, a_v, out=e),
        ),
        "into preallocated results (classify(out=), eigenvalues(out=)); eigvals allocates",
    )
    del stack, eigvals, against_eigvals, out_class, out_eig

    # -- against a loop over python-control
    subset = slice(0, n_damp)
    # the fastest dampstab variant: the public functions once they dispatch, else the kernels
    fastest = "public" if dispatches else variants[-1][0]
    label, classify, eigen = next(v for v in variants if v[0] == fastest)
    t_ours, t_damp, fig = compare(
        (f"classify + eigenvalues [{label}]", lambda: (classify(), eigen()), n),
        (
            "loop over control.damp(control.ss(...))",
            lambda: _damp_loop(a_x[subset], a_v[subset]),
            n_damp,
        ),
        repeats=slow_repeats,
        warmup=True,
        baseline_extrapolate_to=n,
        figure=f"classify + eigenvalues [{label}] vs control.damp loop",
        note=f"control.damp timed on {n_damp} systems, compared per system",
    )
    timings += [t_ours, t_damp]
    figures.append(fig)

    return AreaResult(
        NAME,
        "ok",
        tuple(notes),
        {
            "pairs": n,
            "control_damp_subset": n_damp,
            "repeats": repeats,
            "rtol": rtol,
            "numba": _numba_version(),
        },
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )


def _off(function: Any, *args: Any) -> Any:
    def call() -> Any:
        with _numpy_path():
            return function(*args)

    return call


def _serial(function: Any, *args: Any) -> Any:
    """The call with the kernels on one thread (dampstab.set_num_threads(1))."""
    import dampstab

    def call() -> Any:
        previous = dampstab.set_num_threads(1)
        try:
            return function(*args)
        finally:
            dampstab.set_num_threads(previous)

    return call


def _uses_kernels() -> bool:
    """Whether dampstab.regimes dispatches to dampstab._kernels (it imports the module then)."""
    from dampstab import regimes

    return getattr(regimes, "_kernels", None) is not None


def _numba_version() -> str | None:
    try:
        import numba
    except ImportError:
        return None
    return str(numba.__version__)
