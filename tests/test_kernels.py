"""The fused numba kernels (dampstab._kernels) against the numpy path.

The reference is dampstab.regimes with the kernels switched off
(``_kernels.AVAILABLE = False``). Regimes must be equal (a classification); the
eigenvalues agree to a few ulps (``EIG_RTOL``) -- not bit for bit, which is no promise
to users. The thread pool of the sparse analysis's mat-vecs, which lives in the same
module and splits large arrays over threads, is tested at the end.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

pytest.importorskip("numba")

from dampstab import _kernels, regimes  # noqa: E402
from dampstab._validation import InvalidParameterError  # noqa: E402

if not _kernels.AVAILABLE:  # numba importable but switched off by DAMPSTAB_DISABLE_NUMBA
    pytest.skip("dampstab kernels disabled", allow_module_level=True)

TINY = np.finfo(float).tiny
HUGE = np.finfo(float).max
EIG_RTOL = 4 * np.finfo(float).eps


@pytest.fixture(autouse=True)
def kernels_loaded(monkeypatch: pytest.MonkeyPatch):
    """Every call of MIN_SIZE or more takes the kernels (no wait for IMPORT_AFTER)."""
    monkeypatch.setattr(_kernels, "IMPORT_AFTER", 0)


@pytest.fixture
def numpy_path(monkeypatch: pytest.MonkeyPatch):
    """Call a regimes function with the kernels switched off."""

    def call(function, *args):
        with monkeypatch.context() as m:
            m.setattr(_kernels, "AVAILABLE", False)
            return function(*args)

    return call


def _assert_eigenvalues_close(got: np.ndarray, expected: np.ndarray) -> None:
    assert got.dtype == np.complex128 and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=EIG_RTOL, atol=0)


def _wide_scale(rng: np.random.Generator, n: int) -> np.ndarray:
    """Signed values with exponents uniform over the whole float range, subnormals included."""
    mantissa = rng.uniform(0.5, 1.0, n) * rng.choice([-1.0, 1.0], n)
    return np.ldexp(mantissa, rng.integers(-1074, 1024, n))


def _near_critical(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """a_x within a few ulps of -a_v²/4, where the Dekker term decides the regime."""
    a_v = -np.ldexp(rng.uniform(0.5, 1.0, n), rng.integers(-500, 500, n))
    a_x = -0.25 * a_v * a_v
    steps = rng.integers(-4, 5, n)
    for _ in range(4):
        a_x = np.where(steps > 0, np.nextafter(a_x, np.inf), a_x)
        a_x = np.where(steps < 0, np.nextafter(a_x, -np.inf), a_x)
        steps = steps - np.sign(steps)
    return a_x, a_v


def _adversarial_pairs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    parts_x: list[np.ndarray] = []
    parts_v: list[np.ndarray] = []

    def add(x, v):
        x, v = np.broadcast_arrays(np.asarray(x, float), np.asarray(v, float))
        parts_x.append(x.ravel())
        parts_v.append(v.ravel())

    n = 3000
    add(-rng.lognormal(0, 3, n), -rng.lognormal(0, 3, n))  # ordinary stable systems
    add(_wide_scale(rng, n), _wide_scale(rng, n))  # every scale and sign
    add(*_near_critical(rng, n))
    # exactly critical: a_v = -2^j·m with m small, a_x = -(a_v/2)^2 exact
    m = rng.integers(1, 2**20, n).astype(float)
    j = rng.integers(-480, 480, n)
    add(-np.ldexp(m * m, 2 * j - 2), -np.ldexp(m, j))
    # the edges of the fast path: |a_v| near 2^-512 and 2^511, |a_x| near 2^-1020 and 2^1022
    edges_v = np.ldexp(1.0, np.arange(-515, -505))
    edges_v = np.concatenate([edges_v, np.ldexp(1.0, np.arange(505, 515))])
    edges_v = np.concatenate([edges_v, np.nextafter(edges_v, 0), np.nextafter(edges_v, np.inf)])
    with np.errstate(over="ignore", under="ignore"):
        squares = edges_v * edges_v
    squares = squares[np.isfinite(squares) & (squares > 0)]
    edges_x = np.concatenate([squares, np.ldexp(1.0, np.arange(-1026, -1016))])
    edges_x = np.concatenate([edges_x, np.ldexp(1.0, np.arange(1016, 1024)), [HUGE]])
    edges_x = np.concatenate([edges_x, np.nextafter(edges_x, 0)])
    for sx in (-1.0, 1.0):
        for sv in (-1.0, 1.0):
            add(sx * edges_x[:, None], sv * edges_v[None, :])
    specials = np.array([0.0, -0.0, TINY, -TINY, 5e-324, -5e-324, HUGE, -HUGE, 1.0, -1.0, -4.0])
    add(specials[:, None], specials[None, :])
    return np.concatenate(parts_x), np.concatenate(parts_v)


@pytest.fixture(scope="module")
def pairs() -> tuple[np.ndarray, np.ndarray]:
    a_x, a_v = _adversarial_pairs()
    assert a_x.size >= _kernels.MIN_SIZE
    return a_x, a_v


@pytest.mark.parametrize("rtol", [0.0, regimes.DEFAULT_CRITICAL_RTOL, 1e-6, 0.5])
def test_classify_is_the_numpy_path(pairs, numpy_path, rtol):
    a_x, a_v = pairs
    expected = numpy_path(regimes.classify, a_x, a_v, rtol)
    got = _kernels.classify(a_x, a_v, rtol)
    assert got.dtype == np.int8
    np.testing.assert_array_equal(got, expected)


def test_the_inputs_reach_every_regime_and_both_loops(pairs, numpy_path):
    # guards the test data itself: all six regimes and both ordinary and rare lanes occur
    a_x, a_v = pairs
    regimes_seen = set(np.unique(numpy_path(regimes.classify, a_x, a_v)).tolist())
    assert regimes_seen == {int(r) for r in regimes.Regime}
    out = np.empty(a_x.size, np.int8)
    n_special = _kernels._compiled()._classify_fast(a_x, a_v, 1e-12, out)
    assert 0 < n_special < a_x.size


def test_eigenvalues_are_the_numpy_path_to_a_few_ulps(pairs, numpy_path):
    a_x, a_v = pairs
    with np.errstate(all="raise"):  # the kernels never touch numpy's error state
        got = _kernels.eigenvalues(a_x, a_v)
    _assert_eigenvalues_close(got, numpy_path(regimes.eigenvalues, a_x, a_v))


def test_an_all_ordinary_input_never_needs_the_second_loop(numpy_path):
    rng = np.random.default_rng(1)
    a_x, a_v = -rng.lognormal(0, 2, 5000), -rng.lognormal(0, 2, 5000)
    out = np.empty(a_x.size, np.int8)
    assert _kernels._compiled()._classify_fast(a_x, a_v, 1e-12, out) == 0
    np.testing.assert_array_equal(out, numpy_path(regimes.classify, a_x, a_v))


def test_broadcast_and_multidimensional_shapes(numpy_path):
    rng = np.random.default_rng(2)
    a_x = -rng.lognormal(0, 2, (70, 80))
    a_v = -rng.lognormal(0, 2, (80,))
    c = _kernels.classify(a_x, a_v, 1e-12)
    assert c.shape == (70, 80)
    np.testing.assert_array_equal(c, numpy_path(regimes.classify, a_x, a_v))
    e = _kernels.eigenvalues(a_x, a_v)
    assert e.shape == (70, 80, 2)
    _assert_eigenvalues_close(e, numpy_path(regimes.eigenvalues, a_x, a_v))
    # a transposed (non-contiguous) input
    c_t = _kernels.classify(a_x.T, a_v[:70], 1e-12)
    np.testing.assert_array_equal(c_t, numpy_path(regimes.classify, a_x.T, a_v[:70]))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("which", ["a_x", "a_v"])
@pytest.mark.parametrize(
    "function",
    [
        lambda x, v: _kernels.classify(x, v, 1e-12),
        _kernels.eigenvalues,
    ],
    ids=["classify", "eigenvalues"],
)
def test_a_non_finite_entry_raises_the_numpy_paths_error(numpy_path, function, which, bad):
    a_x = -np.ones(5000)
    a_v = -np.ones(5000)
    (a_x if which == "a_x" else a_v)[4321] = bad
    with pytest.raises(InvalidParameterError) as expected:
        numpy_path(regimes.eigenvalues, a_x, a_v)
    with pytest.raises(InvalidParameterError) as got:
        function(a_x, a_v)
    assert str(got.value) == str(expected.value)
    assert which in str(got.value) and "4321" in str(got.value)


def test_importing_the_kernels_module_does_not_import_numba():
    # numba's import costs ~1 s: dampstab must not pay it before the first large call
    import subprocess
    import sys

    code = "import sys, dampstab._kernels, dampstab.regimes; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_try_functions_decline_what_the_numpy_path_should_handle(monkeypatch):
    big = -np.ones(_kernels.MIN_SIZE)
    small = -np.ones(_kernels.MIN_SIZE - 1)
    assert _kernels.try_classify(big, big, 1e-12) is not None
    assert _kernels.try_eigenvalues(big, -1.0) is None  # a Python float: numpy path
    assert _kernels.try_classify(small, small, 1e-12) is None
    assert _kernels.try_eigenvalues(big.tolist(), big.tolist()) is None
    assert _kernels.try_eigenvalues(big.astype(np.float32), big) is None
    assert _kernels.try_eigenvalues(big, big) is not None
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    assert _kernels.try_classify(big, big, 1e-12) is None
    with pytest.raises(RuntimeError, match="numba"):
        _kernels.classify(big, big, 1e-12)


finite_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=150, deadline=None)
@given(
    a_x=hnp.arrays(np.float64, st.integers(1, 40), elements=finite_floats),
    a_v=finite_floats,
    rtol=st.sampled_from([0.0, 1e-12, 1e-3]),
)
def test_any_finite_input_matches(a_x, a_v, rtol):
    a_v = np.full_like(a_x, a_v)
    saved = _kernels.AVAILABLE
    try:
        _kernels.AVAILABLE = False
        expected_class = regimes.classify(a_x, a_v, rtol)
        expected_eig = regimes.eigenvalues(a_x, a_v)
    finally:
        _kernels.AVAILABLE = saved
    np.testing.assert_array_equal(_kernels.classify(a_x, a_v, rtol), expected_class)
    _assert_eigenvalues_close(_kernels.eigenvalues(a_x, a_v), expected_eig)


def test_regimes_dispatches_large_float64_arrays_to_the_kernels(monkeypatch):
    calls: list[str] = []
    for name in ("classify", "eigenvalues"):
        original = getattr(_kernels, name)

        def spy(*args, _original=original, _name=name):
            calls.append(_name)
            return _original(*args)

        monkeypatch.setattr(_kernels, name, spy)
    big = -np.ones(_kernels.MIN_SIZE)
    regimes.classify(big, big)
    regimes.eigenvalues(big, big)
    regimes.propagator(big, big, 0.5)  # the numpy path (its kernel did not pay)
    regimes.spectrum(big, big)  # the two calls
    assert calls == ["classify", "eigenvalues", "classify", "eigenvalues"]
    calls.clear()
    regimes.classify(big[:10], big[:10])  # small: numpy path
    assert calls == []


def test_numba_is_imported_only_once_the_numpy_path_has_repaid_it():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, dampstab\n"
        "from dampstab import _kernels\n"
        "big = -np.ones(_kernels.IMPORT_AFTER // 2)\n"
        "dampstab.classify(big, big)\n"
        "print('numba' in sys.modules, end=' ')\n"
        "dampstab.eigenvalues(big, big)\n"
        "print('numba' in sys.modules, end=' ')\n"
        "dampstab.classify(big[:10], big[:10])\n"
        "print(_kernels._numpy_elements == _kernels.IMPORT_AFTER)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "True"]


# -- calls from several threads (the kernels release the GIL) -----------------------------


def test_concurrent_callers_with_different_sizes(pairs, numpy_path):
    import concurrent.futures

    a_x, a_v = pairs
    sizes = (4096, 5000, a_x.size)
    expected = {n: numpy_path(regimes.classify, a_x[:n], a_v[:n]) for n in sizes}

    def call(j: int) -> bool:
        n = sizes[j % len(sizes)]
        return bool(np.array_equal(_kernels.classify(a_x[:n], a_v[:n], 1e-12), expected[n]))

    with concurrent.futures.ThreadPoolExecutor(4) as callers:
        assert all(callers.map(call, range(60)))


@pytest.fixture
def small_pieces(monkeypatch: pytest.MonkeyPatch):
    """Split arrays of a few thousand elements, so that the tests stay small."""
    monkeypatch.setattr(_kernels, "PARALLEL_MIN_SIZE", 700)
    previous = _kernels.set_num_threads(None)
    yield
    _kernels.set_num_threads(previous)


@pytest.mark.parametrize("threads", [1, 2, 3, 7])
def test_pieces_on_threads_are_one_serial_pass(pairs, numpy_path, small_pieces, threads):
    a_x, a_v = pairs  # every regime, every scale: special lanes fall in every piece
    serial_class = _kernels.classify(a_x, a_v, 1e-12)
    serial_eig = _kernels.eigenvalues(a_x, a_v)
    _kernels.set_num_threads(threads)
    bounds = _kernels._piece_bounds(a_x.size)
    assert len(bounds) == min(threads, a_x.size // _kernels.PARALLEL_MIN_SIZE)
    assert bounds[0][0] == 0 and bounds[-1][1] == a_x.size
    assert all(hi == lo for (_, hi), (lo, _) in zip(bounds, bounds[1:], strict=False))
    # the same code on every element whichever piece holds it: the serial pass's values
    np.testing.assert_array_equal(_kernels.classify(a_x, a_v, 1e-12), serial_class)
    np.testing.assert_array_equal(_kernels.eigenvalues(a_x, a_v), serial_eig)
    np.testing.assert_array_equal(serial_class, numpy_path(regimes.classify, a_x, a_v, 1e-12))


@pytest.mark.parametrize("position", [10, 2500, 4999])
def test_a_non_finite_entry_in_any_piece_raises(numpy_path, small_pieces, position):
    _kernels.set_num_threads(3)
    a_x = -np.ones(5000)
    a_v = -np.ones(5000)
    a_v[position] = np.nan
    with pytest.raises(InvalidParameterError) as expected:
        numpy_path(regimes.classify, a_x, a_v)
    with pytest.raises(InvalidParameterError) as got:
        _kernels.eigenvalues(a_x, a_v)
    assert str(got.value) == str(expected.value)
    with pytest.raises(InvalidParameterError, match=str(position)):
        _kernels.classify(a_x, a_v, 1e-12)


# -- the thread pool and its settings -----------------------------------------------------


def test_run_pieces_runs_every_piece_and_reraises():
    seen = _kernels._run_pieces(lambda a, b: a * b, [(1, 2), (3, 4), (5, 6)])
    assert seen == [2, 12, 30]

    def piece(j: int) -> int:
        if j == 2:
            raise ValueError("piece 2")
        return j

    with pytest.raises(ValueError, match="piece 2"):
        _kernels._run_pieces(piece, [(0,), (1,), (2,)])


def test_a_forked_child_gets_a_working_pool():
    # a pool made in the parent has no threads in a fork: the child must make its own
    import multiprocessing

    assert _kernels._run_pieces(abs, [(-1,), (-2,)]) == [1, 2]  # the parent's pool exists
    context = multiprocessing.get_context("fork")
    with context.Pool(1) as child:
        assert child.apply_async(_pieces_in_child).get(timeout=60) == [1, 2, 3]


def _pieces_in_child() -> list[int]:
    return _kernels._run_pieces(abs, [(-1,), (-2,), (-3,)])


def test_thread_settings(monkeypatch):
    previous = _kernels.set_num_threads(None)
    try:
        monkeypatch.setenv("DAMPSTAB_NUM_THREADS", "3")
        assert _kernels.get_num_threads() == 3
        assert _kernels.set_num_threads(5) is None
        assert _kernels.get_num_threads() == 5  # the explicit setting wins
        assert _kernels.set_num_threads(None) == 5
        monkeypatch.delenv("DAMPSTAB_NUM_THREADS")
        assert _kernels.get_num_threads() >= 1
        for bad in (0, -2, 1.5, True, "2"):
            with pytest.raises(InvalidParameterError, match="threads"):
                _kernels.set_num_threads(bad)
        monkeypatch.setenv("DAMPSTAB_NUM_THREADS", "many")
        with pytest.raises(InvalidParameterError, match="DAMPSTAB_NUM_THREADS"):
            _kernels.get_num_threads()
    finally:
        _kernels.set_num_threads(previous)


# -- out=: the result written into the caller's array ------------------------------------


@pytest.mark.parametrize("contiguous", [True, False])
def test_out_receives_exactly_the_fresh_result(pairs, contiguous):
    a_x, a_v = pairs
    n = a_x.size
    expected_class = regimes.classify(a_x, a_v)
    expected_eig = regimes.eigenvalues(a_x, a_v)
    if contiguous:
        out_class = np.full(n, 99, dtype=np.int8)
        out_eig = np.full((n, 2), np.nan, dtype=np.complex128)
    else:  # every other element of a larger array: written through a temporary
        out_class = np.full(2 * n, 99, dtype=np.int8)[::2]
        out_eig = np.full((2 * n, 2), np.nan, dtype=np.complex128)[::2]
    assert regimes.classify(a_x, a_v, out=out_class) is out_class
    assert regimes.eigenvalues(a_x, a_v, out=out_eig) is out_eig
    np.testing.assert_array_equal(out_class, expected_class)
    np.testing.assert_array_equal(out_eig, expected_eig)  # the same path: the same values


def test_omp_num_threads_is_the_fallback(monkeypatch):
    previous = _kernels.set_num_threads(None)
    try:
        monkeypatch.delenv("DAMPSTAB_NUM_THREADS", raising=False)
        monkeypatch.setenv("OMP_NUM_THREADS", "3")
        assert _kernels.get_num_threads() == 3
        monkeypatch.setenv("DAMPSTAB_NUM_THREADS", "2")
        assert _kernels.get_num_threads() == 2  # dampstab's own variable wins
        monkeypatch.delenv("DAMPSTAB_NUM_THREADS")
        for ignored in ("0", "4,2", "auto", "²"):  # not a plain positive integer: the CPU count
            monkeypatch.setenv("OMP_NUM_THREADS", ignored)
            assert _kernels.get_num_threads() == _kernels._available_cpus()
    finally:
        _kernels.set_num_threads(previous)


def test_out_sharing_memory_with_an_input_is_refused():
    a = -np.ones(5000)
    with pytest.raises(InvalidParameterError, match="share memory with a_x"):
        regimes.classify(a, -2.0, out=a.view(np.int8)[:5000])
    b = -np.ones(20000)
    with pytest.raises(InvalidParameterError, match="share memory with a_v"):
        regimes.eigenvalues(-1.0, b[:5000], out=b.view(np.complex128).reshape(-1, 2)[:5000])


def test_inputs_that_do_not_broadcast_name_both_arguments():
    for n in (3, 5000):  # the numpy path and the kernels
        for function in (regimes.classify, regimes.eigenvalues):
            with pytest.raises(InvalidParameterError, match="a_x and a_v do not broadcast"):
                function(-np.ones(n), -np.ones(n + 1))


@pytest.mark.filterwarnings("ignore:the matrix subclass:PendingDeprecationWarning")
@pytest.mark.parametrize("n", [50, 5000])  # the numpy path and the kernels
def test_out_subclasses_and_disjoint_fields(n):
    a_x, a_v = -np.linspace(1.0, 2.0, n), np.full(n, -0.3)
    expected = regimes.eigenvalues(a_x, a_v)
    matrix = np.asmatrix(np.zeros((n, 2), dtype=complex))  # stays 2-D when reshaped
    assert regimes.eigenvalues(a_x, a_v, out=matrix) is matrix
    np.testing.assert_array_equal(np.asarray(matrix), expected)
    masked = np.ma.zeros((n, 2), dtype=complex)
    assert regimes.eigenvalues(a_x, a_v, out=masked) is masked
    np.testing.assert_array_equal(masked.data, expected)
    # fields of one structured array: disjoint memory, not an overlap
    record = np.zeros(n, [("ax", "f8"), ("av", "f8"), ("regime", "i1")])
    record["ax"], record["av"] = a_x, a_v
    regimes.classify(record["ax"], record["av"], out=record["regime"])
    np.testing.assert_array_equal(record["regime"], regimes.classify(a_x, a_v))


def test_ragged_input_with_out_names_the_argument():
    with pytest.raises(InvalidParameterError, match="a_x"):
        regimes.classify([[-1.0], [-1.0, -2.0]], -1.0, out=np.zeros(2, dtype=np.int8))


# -- spectrum: classify and eigenvalues in one call ---------------------------------------


@pytest.mark.parametrize("rtol", [0.0, regimes.DEFAULT_CRITICAL_RTOL, 0.5])
def test_spectrum_is_the_two_calls(pairs, numpy_path, rtol):
    a_x, a_v = pairs  # every regime and scale, ordinary and rare lanes
    got = regimes.spectrum(a_x, a_v, rtol)
    assert isinstance(got, regimes.Spectrum)
    np.testing.assert_array_equal(got.regime, regimes.classify(a_x, a_v, rtol))
    np.testing.assert_array_equal(got.eigenvalues, regimes.eigenvalues(a_x, a_v))
    np.testing.assert_array_equal(got.regime, numpy_path(regimes.classify, a_x, a_v, rtol))
    _assert_eigenvalues_close(got.eigenvalues, numpy_path(regimes.eigenvalues, a_x, a_v))


def test_spectrum_broadcasts_and_keeps_shapes():
    rng = np.random.default_rng(3)
    a_x = -rng.lognormal(0, 2, (70, 80))
    a_v = -rng.lognormal(0, 2, (80,))
    for x, v in ((a_x, a_v), (a_x.T, a_v[:70])):
        got = regimes.spectrum(x, v)
        assert got.regime.shape == x.shape and got.eigenvalues.shape == x.shape + (2,)
        np.testing.assert_array_equal(got.regime, regimes.classify(x, v))
        np.testing.assert_array_equal(got.eigenvalues, regimes.eigenvalues(x, v))


@pytest.mark.parametrize("position", [10, 2500, 4999])
@pytest.mark.parametrize("which", ["a_x", "a_v"])
def test_spectrum_raises_the_numpy_paths_error(numpy_path, position, which):
    a_x, a_v = -np.ones(5000), -np.ones(5000)
    (a_x if which == "a_x" else a_v)[position] = np.inf
    with pytest.raises(InvalidParameterError) as expected:
        numpy_path(regimes.spectrum, a_x, a_v)
    with pytest.raises(InvalidParameterError) as got:
        regimes.spectrum(a_x, a_v)
    assert str(got.value) == str(expected.value)
    assert which in str(got.value) and str(position) in str(got.value)


@pytest.mark.parametrize("n", [50, 5000])  # the numpy path and the kernel
@pytest.mark.parametrize("contiguous", [True, False])
def test_spectrum_out_receives_exactly_the_fresh_result(n, contiguous):
    rng = np.random.default_rng(4)
    a_x, a_v = -rng.lognormal(0, 3, n), -rng.lognormal(0, 3, n)
    expected = regimes.spectrum(a_x, a_v)
    step = 1 if contiguous else 2  # every other element: written through a temporary
    out_regime = np.full(step * n, 99, dtype=np.int8)[::step]
    out_lam = np.full((step * n, 2), np.nan, dtype=np.complex128)[::step]
    got = regimes.spectrum(a_x, a_v, out=(out_regime, out_lam))
    assert got.regime is out_regime and got.eigenvalues is out_lam
    np.testing.assert_array_equal(out_regime, expected.regime)
    np.testing.assert_array_equal(out_lam, expected.eigenvalues)
    # either entry may be None: a fresh array for that one
    only_lam = np.zeros((n, 2), dtype=np.complex128)
    got = regimes.spectrum(a_x, a_v, out=(None, only_lam))
    assert got.eigenvalues is only_lam
    np.testing.assert_array_equal(got.regime, expected.regime)
    only_regime = np.zeros(n, dtype=np.int8)
    got = regimes.spectrum(a_x, a_v, out=(only_regime, None))
    assert got.regime is only_regime
    np.testing.assert_array_equal(got.eigenvalues, expected.eigenvalues)


@pytest.mark.parametrize("n", [50, 5000])
def test_spectrum_refuses_a_bad_out_before_writing(n):
    a_x, a_v = -np.linspace(1.0, 2.0, n), np.full(n, -0.3)
    regime = np.full(n, 99, dtype=np.int8)
    with pytest.raises(InvalidParameterError, match="pair"):
        regimes.spectrum(a_x, a_v, out=regime)
    with pytest.raises(InvalidParameterError, match="pair"):
        regimes.spectrum(a_x, a_v, out=(regime,))
    with pytest.raises(InvalidParameterError, match="complex128"):
        regimes.spectrum(a_x, a_v, out=(regime, np.zeros((n, 2))))
    assert (regime == 99).all()  # the second array was refused before the first was written
    lam = np.full((n, 2), 7.0 + 7.0j)
    with pytest.raises(InvalidParameterError, match="int8"):
        regimes.spectrum(a_x, a_v, out=(np.zeros(n), lam))
    assert (lam == 7.0 + 7.0j).all()  # nor the second when the first was refused
    with pytest.raises(InvalidParameterError, match="rtol"):
        regimes.spectrum(a_x, a_v, -1.0, out=(regime, lam))
    assert (regime == 99).all() and (lam == 7.0 + 7.0j).all()
    # the two arrays in one buffer, or one sharing an input's memory
    buffer = np.full((n, 2), 7.0 + 7.0j)
    with pytest.raises(InvalidParameterError, match="two arrays of out must not share memory"):
        regimes.spectrum(a_x, a_v, out=(buffer.reshape(-1).view(np.int8)[:n], buffer))
    assert (buffer == 7.0 + 7.0j).all()
    before = a_x.copy()
    with pytest.raises(InvalidParameterError, match="share memory with a_x"):
        regimes.spectrum(a_x, a_v, out=(a_x.view(np.int8)[:n], None))
    assert a_x.tobytes() == before.tobytes()
