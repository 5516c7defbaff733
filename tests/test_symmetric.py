"""The upper-triangle mat-vec of the sparse scene analysis (dampstab.particles._symmetric).

The reference is numpy's dense product of the same matrix (an independent code path),
held to a rounding bound ``n_terms · eps · (|A| |x|)`` row by row.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse

from dampstab.particles import _lanczos, _symmetric

needs_numba = pytest.mark.skipif(not _symmetric.AVAILABLE, reason="numba is not installed")

EPS = np.finfo(float).eps


def _symmetric_matrices() -> dict[str, scipy.sparse.csr_matrix]:
    rng = np.random.default_rng(11)
    out = {}
    n = 400
    base = scipy.sparse.random(n, n, density=0.02, random_state=rng, format="csr")
    out["scattered"] = scipy.sparse.csr_matrix(base + base.T + scipy.sparse.diags(rng.random(n)))
    bands = [rng.standard_normal(n - abs(k)) for k in (0, 1, 7)]
    out["banded"] = scipy.sparse.diags(
        [bands[0], bands[1], bands[1], bands[2], bands[2]], [0, 1, -1, 7, -7], format="csr"
    )
    with_empty = out["scattered"].tolil()
    with_empty[50:80, :] = 0.0
    with_empty[:, 50:80] = 0.0
    with_empty = scipy.sparse.csr_matrix(with_empty)
    with_empty.eliminate_zeros()
    out["empty rows"] = with_empty
    out["diagonal only"] = scipy.sparse.diags(rng.standard_normal(n), format="csr")
    out["1 x 1"] = scipy.sparse.csr_matrix(np.array([[2.5]]))
    # unsorted column indices within rows, as the RCM-relabelled operator has them
    permutation = rng.permutation(n)
    rows = out["scattered"][permutation]
    inverse = np.empty(n, dtype=rows.indices.dtype)
    inverse[permutation] = np.arange(n, dtype=rows.indices.dtype)
    unsorted = scipy.sparse.csr_matrix(
        (rows.data, inverse[rows.indices], rows.indptr), shape=(n, n)
    )
    assert not unsorted.has_sorted_indices
    out["unsorted indices"] = unsorted
    wide = out["banded"].copy()
    wide.indices = wide.indices.astype(np.int64)
    wide.indptr = wide.indptr.astype(np.int64)
    out["int64 indices"] = wide
    return out


def _assert_product(operator, matrix, x):
    y = operator @ x
    dense = matrix.toarray()
    terms = max(int(np.diff(matrix.indptr).max(initial=1)), 1) + 1
    bound = 2 * terms * EPS * (np.abs(dense) @ np.abs(x))
    np.testing.assert_array_less(np.abs(y - dense @ x), bound + 1e-300)


@needs_numba
@pytest.mark.parametrize("pieces", [1, 2, 3, 5, 64])
@pytest.mark.parametrize("name", sorted(_symmetric_matrices()))
def test_the_upper_triangle_product_is_the_matrix_product(name, pieces):
    matrix = _symmetric_matrices()[name]
    operator = _symmetric.SymmetricSplit(matrix, pieces)
    x = np.random.default_rng(12).standard_normal(matrix.shape[0])
    _assert_product(operator, matrix, x)
    # the same bits call after call (the Lanczos replay relies on it), and whatever the
    # split: the cross-block scatters are summed in the serial product's order
    serial = _symmetric.SymmetricSplit(matrix, 1) @ x
    for _ in range(3):
        np.testing.assert_array_equal(operator @ x, serial)


@needs_numba
@pytest.mark.parametrize("shift", [0, 6])  # blocks cut at any row, or at multiples of 64
def test_the_split_never_changes_the_bits_of_random_matrices(monkeypatch, shift):
    monkeypatch.setattr(_symmetric, "CHUNK_SHIFT", shift)
    rng = np.random.default_rng(15)
    for _ in range(40):
        n = int(rng.integers(1, 250))
        base = scipy.sparse.random(n, n, density=rng.uniform(0.005, 0.2), random_state=rng)
        matrix = scipy.sparse.csr_matrix(base + base.T + scipy.sparse.diags(rng.random(n)))
        x = rng.standard_normal(n)
        serial = _symmetric.SymmetricSplit(matrix, 1) @ x
        _assert_product(_symmetric.SymmetricSplit(matrix, 1), matrix, x)
        for pieces in (2, 3, 7, 64):
            np.testing.assert_array_equal(_symmetric.SymmetricSplit(matrix, pieces) @ x, serial)


@needs_numba
def test_repeated_entries_are_summed_like_scipy():
    # a non-canonical CSR matrix: (0, 0), (0, 2) and their mirror stored twice
    data = np.array([1.0, 2.0, 0.5, 0.25, 3.0, 0.5, 0.25])
    indices = np.array([0, 0, 2, 2, 1, 0, 0])
    indptr = np.array([0, 4, 5, 7])
    matrix = scipy.sparse.csr_matrix((data, indices, indptr), shape=(3, 3))
    assert not matrix.has_canonical_format
    x = np.array([1.0, -2.0, 4.0])
    expected = np.array([3.0 * 1.0 + 0.75 * 4.0, 3.0 * -2.0, 0.75 * 1.0])
    for pieces in (1, 2, 3):
        np.testing.assert_array_equal(_symmetric.SymmetricSplit(matrix, pieces) @ x, expected)


@needs_numba
def test_the_lower_triangle_is_not_read():
    # documented: the product is that of the symmetric matrix with the same upper triangle
    rng = np.random.default_rng(13)
    dense = rng.standard_normal((30, 30))
    upper = np.triu(dense)
    mirrored = upper + np.triu(dense, 1).T
    x = rng.standard_normal(30)
    for pieces in (1, 4):
        y = _symmetric.SymmetricSplit(scipy.sparse.csr_matrix(dense), pieces) @ x
        np.testing.assert_allclose(y, mirrored @ x, rtol=0, atol=1e-13)


@needs_numba
def test_only_the_rows_near_a_cut_cross_it():
    matrix = _symmetric_matrices()["banded"]  # bandwidth 7
    operator = _symmetric.SymmetricSplit(matrix, 4)
    blocks = operator._blocks
    assert len(blocks) == 4
    for lo, safe, hi, targets, _ in blocks:
        assert lo <= safe <= hi
        assert hi - safe == (7 if hi < matrix.shape[0] else 0)  # the last 7 rows cross
        # a block starts from the buffer only on the 7 rows after its start
        np.testing.assert_array_equal(targets, np.arange(lo, lo + 7) if lo else [])
    assert operator._buffer.size == 3 * 7


@needs_numba
def test_a_matrix_far_from_banded_is_left_to_scipy():
    n = 1000
    rng = np.random.default_rng(16)
    base = scipy.sparse.random(n, n, density=0.01, random_state=rng)
    scattered = scipy.sparse.csr_matrix(base + base.T)
    assert _symmetric.SymmetricSplit.build(scattered, 2) is None
    size = 4000  # bandwidth 7, well inside n/64 = 62
    bands = [rng.standard_normal(size - abs(k)) for k in (0, 1, 7)]
    banded = scipy.sparse.diags(
        [bands[0], bands[1], bands[1], bands[2], bands[2]], [0, 1, -1, 7, -7], format="csr"
    )
    assert isinstance(_symmetric.SymmetricSplit.build(banded, 2), _symmetric.SymmetricSplit)
    # a few long-range couplings (a tether) do not make a band matrix scattered
    tethered = banded.tolil()
    tethered[0, size - 1] = tethered[size - 1, 0] = 0.5
    tethered = scipy.sparse.csr_matrix(tethered)
    split = _symmetric.SymmetricSplit.build(tethered, 3)
    assert split is not None
    x = rng.standard_normal(tethered.shape[0])
    _assert_product(split, tethered, x)
    np.testing.assert_array_equal(split @ x, _symmetric.SymmetricSplit(tethered, 1) @ x)


def _with_far(n: int, far: int, special: int) -> scipy.sparse.csr_matrix:
    """Tridiagonal plus ``special`` couplings: ``far`` of them n/64 + 1 columns off the
    diagonal (far), the others n/64 (near)."""
    near = n // 64
    rows = np.arange(special) * 3
    offsets = np.where(np.arange(special) < far, near + 1, near)
    r = np.r_[np.arange(n - 1), rows]
    c = np.r_[np.arange(1, n), rows + offsets]
    upper = scipy.sparse.coo_matrix((np.linspace(0.5, 1.5, r.size), (r, c)), shape=(n, n))
    return scipy.sparse.csr_matrix(upper + upper.T + scipy.sparse.diags(np.full(n, 4.0)))


@needs_numba
def test_the_band_gate_is_at_its_documented_limit_for_any_split():
    n, special = 6400, 600
    limit = int(_symmetric.BAND_FRACTION * (n - 1 + special))  # far entries allowed
    for pieces in (1, 2, 3, 64):
        assert _symmetric.SymmetricSplit.build(_with_far(n, limit, special), pieces) is not None
        assert _symmetric.SymmetricSplit.build(_with_far(n, limit + 1, special), pieces) is None


@needs_numba
def test_the_lanczos_operator_leaves_a_scattered_matrix_to_scipy_on_any_threads(monkeypatch):
    import dampstab

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)
    rng = np.random.default_rng(3)
    base = scipy.sparse.random(2000, 2000, density=0.005, random_state=rng)
    scattered = scipy.sparse.csr_matrix(base + base.T)
    previous = dampstab.get_num_threads()
    try:
        for threads in (1, 2, 3):
            dampstab.set_num_threads(threads)
            assert isinstance(_lanczos._lanczos_operator(scattered), _lanczos._RowSplit)
            banded = _lanczos._lanczos_operator(_with_far(6400, 0, 600))
            assert isinstance(banded, _symmetric.SymmetricSplit)
    finally:
        dampstab.set_num_threads(previous)


@needs_numba
def test_a_vector_of_the_wrong_shape_is_refused():
    operator = _symmetric.SymmetricSplit(_symmetric_matrices()["banded"], 2)
    with pytest.raises(ValueError, match="dimension mismatch"):
        operator @ np.ones(5)


@needs_numba
def test_wanted_only_for_large_square_matrices(monkeypatch):
    matrix = _symmetric_matrices()["banded"]
    assert _symmetric.wanted(matrix, matrix.nnz)
    assert not _symmetric.wanted(matrix, matrix.nnz + 1)
    assert not _symmetric.wanted(scipy.sparse.csr_matrix((3, 4)), 0)
    assert not _symmetric.wanted(scipy.sparse.csr_matrix(matrix, dtype=np.float32), 0)
    with pytest.raises(ValueError, match="square"):
        _symmetric.SymmetricSplit(scipy.sparse.csr_matrix((3, 4)), 2)
    empty = _symmetric.SymmetricSplit(scipy.sparse.csr_matrix((0, 0)), 2)
    assert (empty @ np.zeros(0)).shape == (0,)
    monkeypatch.setattr(_symmetric, "AVAILABLE", False)
    assert not _symmetric.wanted(matrix, 0)


@needs_numba
@pytest.mark.parametrize("name", ["scattered", "banded", "unsorted indices"])
def test_lanczos_on_the_upper_triangle_product_finds_the_top_eigenpair(monkeypatch, name):
    import dampstab

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)  # every matrix takes the path
    monkeypatch.setattr(_symmetric, "BAND_FRACTION", 1.0)  # the scattered one too
    used = []
    original = _lanczos.SymmetricSplit.build

    def spy(matrix, pieces):
        used.append(pieces)
        return original(matrix, pieces)

    monkeypatch.setattr(_lanczos.SymmetricSplit, "build", spy)
    matrix = _symmetric_matrices()[name]
    start = np.random.default_rng(14).standard_normal(matrix.shape[0])
    top = scipy.linalg.eigvalsh(matrix.toarray())[-1]  # the reference: LAPACK, dense
    budget = _lanczos.LANCZOS_BASIS_BYTES
    runs = {}
    previous = dampstab.get_num_threads()
    try:
        for threads in (1, 2, 3):
            dampstab.set_num_threads(threads)
            for rows in (None, 0, 1, 5):  # the whole basis stored, or replayed from a row
                bytes_ = budget if rows is None else rows * 8 * matrix.shape[0]
                monkeypatch.setattr(_lanczos, "LANCZOS_BASIS_BYTES", bytes_)
                runs[threads, rows] = _lanczos._lanczos_top(matrix, start, _lanczos.LANCZOS_RTOL)
    finally:
        dampstab.set_num_threads(previous)
    assert used and set(used) == {1, 2, 3}
    theta, vector, residual, converged = runs[1, None]
    assert converged
    # θ is a Rayleigh quotient (≤ λ_max), within the certified residual of it
    assert top - residual - 1e-12 * abs(top) <= theta <= top + 1e-12 * abs(top)
    explicit = np.linalg.norm(matrix @ vector - theta * vector)
    assert explicit <= 1.5 * residual + 1e-14 * abs(top)
    for (_, rows), run in runs.items():
        if rows is None:  # the same bits on any number of threads
            assert run[0] == theta and run[2] == residual
            np.testing.assert_array_equal(run[1], vector)
        else:  # replayed Ritz vectors: the same recurrence, summed in another order
            assert run[3] and run[0] == pytest.approx(theta, rel=1e-12)
            np.testing.assert_allclose(run[1], vector, atol=1e-9)


def test_without_numba_the_lanczos_uses_the_scipy_product(monkeypatch):

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)
    monkeypatch.setattr(_symmetric, "AVAILABLE", False)
    operator = _lanczos._lanczos_operator(_symmetric_matrices()["banded"])
    assert isinstance(operator, _lanczos._RowSplit)


# -- the Lanczos step's vector work, fused into the product ---------------------------------


def _step_case(n=300, seed=21):
    rng = np.random.default_rng(seed)
    base = scipy.sparse.random(n, n, density=0.03, random_state=rng)
    matrix = scipy.sparse.csr_matrix(base + base.T + scipy.sparse.diags(rng.random(n)))
    q, p = rng.standard_normal(n), rng.standard_normal(n)
    return matrix, q / np.linalg.norm(q), p / np.linalg.norm(p)


@needs_numba
@pytest.mark.parametrize("shift", [0, 3, 6])
def test_the_fused_lanczos_product_is_the_reference_step_on_any_split(monkeypatch, shift):
    monkeypatch.setattr(_symmetric, "CHUNK_SHIFT", shift)
    matrix, q, p = _step_case()
    beta = 0.37
    dense = matrix.toarray()
    reference = dense @ q - beta * p  # numpy, dense: an independent code path
    runs = []
    for pieces in (1, 2, 3, 7, 64):
        operator = _symmetric.SymmetricSplit(matrix, pieces)
        starts = [block[0] for block in operator._blocks]
        assert all(lo % (1 << shift) == 0 for lo in starts)  # every partial sum one block's
        assert len(starts) > 1 or pieces == 1
        runs.append(operator.lanczos_product(q, p, beta))
    u, alpha = runs[0]
    bound = 2 * 40 * EPS * (np.abs(dense) @ np.abs(q) + beta * np.abs(p))
    np.testing.assert_array_less(np.abs(u - reference), bound)
    assert alpha == pytest.approx(float(q @ reference), rel=0, abs=1e-13)
    for other_u, other_alpha in runs[1:]:  # the same bits, whatever the split
        np.testing.assert_array_equal(other_u, u)
        assert other_alpha == alpha
    # with β = 0 and no previous vector, u is the product itself, bit for bit
    operator = _symmetric.SymmetricSplit(matrix, 3)
    u0, alpha0 = operator.lanczos_product(q, np.zeros_like(q), 0.0)
    assert u0.tobytes() == (operator @ q).tobytes()


@needs_numba
def test_orthogonalize_and_normalize_round_each_operation_as_numpy_does():
    # w = u − α q with α q rounded first (no fused multiply-add): the replay relies on
    # the first pass's and its own loop rounding alike
    rng = np.random.default_rng(22)
    u, q = rng.standard_normal(1001), rng.standard_normal(1001)
    alpha = 0.123456789
    expected = u - alpha * q
    w, norm = _symmetric.SymmetricSplit.orthogonalize(u.copy(), q, alpha)
    np.testing.assert_array_equal(w, expected)
    assert norm == pytest.approx(np.linalg.norm(expected), rel=4 * EPS)
    row = np.full(1001, np.nan)
    scaled = _symmetric.SymmetricSplit.normalize(w.copy(), 1.0 / norm, row)
    np.testing.assert_array_equal(scaled, expected * (1.0 / norm))
    np.testing.assert_array_equal(row, scaled)
    np.testing.assert_array_equal(
        _symmetric.SymmetricSplit.normalize(w.copy(), 0.5, None), expected * 0.5
    )
    # squares that underflow (or overflow) are left to dnrm2, which scales
    for scale in (1e-200, 1e200):
        tiny, norm = _symmetric.SymmetricSplit.orthogonalize(scale * u, scale * q, alpha)
        assert np.isfinite(norm) and norm > 0
        assert norm == pytest.approx(scale * np.linalg.norm(expected), rel=1e-13)


@pytest.mark.parametrize("operator_kind", ["symmetric", "row split"])
def test_the_replay_reproduces_the_first_pass_vectors_bit_for_bit(monkeypatch, operator_kind):

    if operator_kind == "symmetric" and not _symmetric.AVAILABLE:
        pytest.skip("numba is not installed")

    matrix, q, _ = _step_case(n=400, seed=23)
    operator = (
        _symmetric.SymmetricSplit(matrix, 3)
        if operator_kind == "symmetric"
        else _lanczos._RowSplit(matrix)
    )
    steps = 60
    basis = np.empty((steps + 1, matrix.shape[0]))
    alphas, betas, *_ = _lanczos._lanczos_first_pass(operator, q, 1e-300, steps, basis)
    assert alphas.size == steps  # (a tolerance no run reaches: every step taken)
    z = np.random.default_rng(24).standard_normal(steps)
    psi = z[0] * q
    current, previous = q, np.zeros_like(q)
    for step in range(steps - 1):
        beta = betas[step - 1] if step else 0.0
        work = operator.replay_product(
            current, previous, beta, alphas[step], 1.0 / betas[step], z[step + 1], psi
        )
        assert work.tobytes() == basis[step + 1].tobytes()  # q_{j+1}, bit for bit
        previous, current = current, work
    np.testing.assert_allclose(psi, z @ basis[:steps], rtol=0, atol=1e-12)


@needs_numba
def test_the_lanczos_vectors_must_match_the_operator():
    matrix, q, p = _step_case()
    operator = _symmetric.SymmetricSplit(matrix, 2)
    short = np.zeros(3)
    with pytest.raises(ValueError, match="dimension mismatch"):
        operator.lanczos_product(q, short, 0.5)
    with pytest.raises(ValueError, match="psi must be a contiguous float64 vector"):
        operator.replay_product(q, p, 0.5, 0.1, 2.0, 0.3, short)
    with pytest.raises(ValueError, match="contiguous float64 of one shape"):
        _symmetric.SymmetricSplit.orthogonalize(q.copy(), short, 0.1)
    with pytest.raises(ValueError, match="contiguous float64 of one shape"):
        _symmetric.SymmetricSplit.normalize(q.copy(), 2.0, short)
