"""The one-pass CSR assembly of pair Jacobians (dampstab.particles._assembly, numba).

References: a dense matrix summed block by block in plain loops (an independent code path),
and the numpy assembly of the same pattern, which the numba path must match bit for bit
(values, column indices, row pointers and their dtype).
"""

from __future__ import annotations

import numpy as np
import pytest

from dampstab.particles import _assembly, forces

needs_numba = pytest.mark.skipif(not _assembly.AVAILABLE, reason="numba is not installed")


def _pairs(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    """``m`` distinct unordered pairs of distinct particles among ``n`` (either order)."""
    keys = rng.choice(n * (n - 1) // 2, size=m, replace=False)
    i, j = np.triu_indices(n, 1)
    pairs = np.stack([i[keys], j[keys]], axis=1)
    flip = rng.random(m) < 0.5
    pairs[flip] = pairs[flip, ::-1]
    return pairs


def _dense(first, second, blocks, n, sign):
    d = blocks.shape[1]
    out = np.zeros((n * d, n * d))
    for e, (i, j) in enumerate(zip(first, second, strict=True)):
        b = blocks[e]
        for r, c, s in ((i, j, -sign), (j, i, -sign), (i, i, sign), (j, j, sign)):
            out[r * d : (r + 1) * d, c * d : (c + 1) * d] += s * b
    return out


def _both_paths(monkeypatch, first, second, blocks, n, antisymmetric):
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 10**12)
    reference = forces.assemble_pair_blocks(
        first, second, blocks, n, antisymmetric_pair=antisymmetric
    )
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    calls = []
    kernel = _assembly.pair_csr
    monkeypatch.setattr(_assembly, "pair_csr", lambda *a: calls.append(1) or kernel(*a))
    fast = forces.assemble_pair_blocks(first, second, blocks, n, antisymmetric_pair=antisymmetric)
    assert calls == [1]  # the numba path did run
    return reference, fast


def _assert_same_csr(a, b):
    assert a.shape == b.shape
    assert a.indices.dtype == b.indices.dtype and a.indptr.dtype == b.indptr.dtype
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    assert a.data.tobytes() == b.data.tobytes()  # bit for bit, signed zeros included
    assert a.has_sorted_indices and b.has_sorted_indices


@needs_numba
@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("antisymmetric", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numba_assembly_matches_the_numpy_path_bit_for_bit_and_the_dense_sum(
    monkeypatch, d, antisymmetric, seed
):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 60))
    m = int(rng.integers(1, min(200, n * (n - 1) // 2)))
    pairs = _pairs(rng, n, m)
    blocks = rng.standard_normal((m, d, d)) * 10.0 ** rng.integers(-200, 200, size=(m, 1, 1))
    blocks[rng.random((m, d, d)) < 0.3] = 0.0  # exact zeros: not stored
    reference, fast = _both_paths(monkeypatch, pairs[:, 0], pairs[:, 1], blocks, n, antisymmetric)
    _assert_same_csr(fast, reference)
    dense = _dense(pairs[:, 0], pairs[:, 1], blocks, n, -1.0 if antisymmetric else 1.0)
    scale = np.abs(dense).max(initial=0.0)
    np.testing.assert_allclose(fast.toarray(), dense, rtol=1e-15, atol=1e-15 * scale)
    assert not np.any(fast.data == 0.0)


@needs_numba
def test_numba_assembly_keeps_particles_without_pairs_and_empty_blocks(monkeypatch):
    # particles 0, 3 and 7 are in no pair (empty block rows); one block is all zeros
    pairs = np.array([[1, 2], [4, 6], [2, 5], [6, 1]])
    blocks = np.arange(4 * 9, dtype=float).reshape(4, 3, 3) - 5.0
    blocks[2] = 0.0
    reference, fast = _both_paths(monkeypatch, pairs[:, 0], pairs[:, 1], blocks, 8, True)
    _assert_same_csr(fast, reference)
    np.testing.assert_array_equal(fast.toarray(), _dense(pairs[:, 0], pairs[:, 1], blocks, 8, -1.0))
    assert np.diff(fast.indptr)[[0, 1, 2, 9, 10, 11, 21, 22, 23]].sum() == 0


@needs_numba
def test_numba_assembly_takes_int64_patterns(monkeypatch):
    rng = np.random.default_rng(5)
    pairs = _pairs(rng, 30, 80)
    blocks = rng.standard_normal((80, 2, 2))
    pattern = forces._pair_pattern(pairs[:, 0], pairs[:, 1], 30, 2)
    wide = forces._PairPattern(
        pattern.n,
        pattern.d,
        pattern.first,
        pattern.second,
        pattern.paired,
        pattern.order,
        pattern.starts,
        pattern.block_indices.astype(np.int64),
        pattern.block_indptr.astype(np.int64),
    )
    arrays = []
    for p in (pattern, wide):
        arrays.append(
            _assembly.pair_csr(
                p.first, p.second, p.paired, p.order, p.block_indptr, p.block_indices, blocks, -1.0
            )
        )
    (data, indices, indptr), (wide_data, wide_indices, wide_indptr) = arrays
    assert indices.dtype == np.int32 and indptr.dtype == np.int32
    assert wide_indices.dtype == np.int64 and wide_indptr.dtype == np.int64
    np.testing.assert_array_equal(wide_indices, indices)
    np.testing.assert_array_equal(wide_indptr, indptr)
    assert wide_data.tobytes() == data.tobytes()
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    matrix = forces._assemble_on_pattern(wide, blocks, -1.0)  # scipy may narrow the indices
    narrow = forces._assemble_on_pattern(pattern, blocks, -1.0)
    np.testing.assert_array_equal(matrix.toarray(), narrow.toarray())


def test_coinciding_blocks_take_the_numpy_path_and_are_summed(monkeypatch):
    # a repeated pair (either order) and a pair i = j: blocks coincide, reduceat sums them
    first = np.array([0, 1, 2, 3, 3])
    second = np.array([1, 0, 2, 4, 4])
    blocks = np.random.default_rng(2).standard_normal((5, 2, 2))
    called = []
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    monkeypatch.setattr(_assembly, "pair_csr", lambda *a: called.append(a))
    matrix = forces.assemble_pair_blocks(first, second, blocks, 5)
    assert not called
    np.testing.assert_allclose(matrix.toarray(), _dense(first, second, blocks, 5, -1.0), atol=1e-15)


def test_small_patterns_do_not_use_numba(monkeypatch):
    rng = np.random.default_rng(3)
    pairs = _pairs(rng, 40, _assembly.MIN_PAIRS // 1000 + 10)
    called = []
    monkeypatch.setattr(_assembly, "pair_csr", lambda *a: called.append(a))
    blocks = rng.standard_normal((len(pairs), 2, 2))
    forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], blocks, 40)
    assert not called
    monkeypatch.setattr(_assembly, "AVAILABLE", False)
    assert not _assembly.wanted(10**9)


@needs_numba
@pytest.mark.parametrize("moving", [False, True])
def test_spring_jacobians_are_the_same_bits_on_either_path(monkeypatch, moving):
    from dampstab.particles import grid

    scene = grid(12, 9, k=50.0, c=0.3, mass=0.02, spacing=0.1, pinned="top-row")
    term = next(t for t in scene.force_terms if hasattr(t, "n_springs"))
    x = scene.positions + 0.01 * np.random.default_rng(4).standard_normal(scene.positions.shape)
    v = np.random.default_rng(5).standard_normal(x.shape) if moving else np.zeros_like(x)
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 10**12)
    reference = term.jacobians(x, v, scene.masses)
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    fast = term.jacobians(x, v, scene.masses)
    for a, b in zip(fast, reference, strict=True):
        _assert_same_csr(a, b)


def _patterns(monkeypatch, first, second, n, d=2):
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 10**12)
    reference = forces._pair_pattern(first, second, n, d)
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    calls = []
    sorter = _assembly.pair_pattern
    monkeypatch.setattr(_assembly, "pair_pattern", lambda *a: calls.append(1) or sorter(*a))
    fast = forces._pair_pattern(first, second, n, d)
    assert calls == [1]  # the counting sort did run
    return reference, fast


@needs_numba
@pytest.mark.parametrize("case", ["distinct", "repeated and self pairs", "a hub", "empty"])
def test_the_counting_sort_pattern_is_the_stable_argsort_one(monkeypatch, case):
    rng = np.random.default_rng(7)
    n = 50
    if case == "distinct":
        pairs = _pairs(rng, n, 300)
    elif case == "repeated and self pairs":
        pairs = rng.integers(0, n, size=(400, 2))  # repeats in either order, and i = j
        assert np.any(pairs[:, 0] == pairs[:, 1])
    elif case == "a hub":  # one particle in 45 pairs: its row sorted by the merge sort
        others = rng.permutation(np.arange(1, n))[:45]
        pairs = np.stack([np.zeros(45, dtype=int), others], axis=1)
        pairs[::3] = pairs[::3, ::-1]
        pairs = np.concatenate([pairs, 1 + _pairs(rng, n - 1, 40)])  # (none with the hub)
    else:
        pairs = np.zeros((0, 2), dtype=int)
    reference, fast = _patterns(monkeypatch, pairs[:, 0], pairs[:, 1], n)
    for field in ("paired", "order", "starts", "block_indices", "block_indptr"):
        expected, got = getattr(reference, field), getattr(fast, field)
        assert got.dtype == expected.dtype, field
        np.testing.assert_array_equal(got, expected, err_msg=field)
    assert fast.distinct == reference.distinct
    assert reference.distinct == (case != "repeated and self pairs")
    if case == "a hub":
        assert np.diff(fast.block_indptr).max() > 32  # the row the merge sort takes
    if pairs.size:  # and the assembled matrix: the same bits on either pattern
        blocks = rng.standard_normal((len(pairs), 2, 2))
        _assert_same_csr(
            forces._assemble_on_pattern(fast, blocks, -1.0),
            forces._assemble_on_pattern(reference, blocks, -1.0),
        )


@pytest.mark.parametrize("bad", [[[0, 5]], [[-1, 2]]])
def test_pair_indices_outside_the_particles_are_refused(bad):
    pairs = np.array(bad)
    with pytest.raises(ValueError, match=r"pair particles .* must be in \[0, 5\)"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], np.ones((1, 2, 2)), 5)


# -- the restriction to free coordinates and the mass scaling -------------------------------


def _random_csr(rng, n, density=0.1, unsorted=False, wide=False):
    import scipy.sparse

    matrix = scipy.sparse.random(n, n, density=density, random_state=rng, format="csr")
    matrix.data[rng.random(matrix.nnz) < 0.1] = 0.0  # explicit zeros are kept
    if unsorted:  # reverse each row's entries
        for i in range(n):
            lo, hi = matrix.indptr[i], matrix.indptr[i + 1]
            matrix.indices[lo:hi] = matrix.indices[lo:hi][::-1].copy()
            matrix.data[lo:hi] = matrix.data[lo:hi][::-1].copy()
        matrix.has_sorted_indices = False
    if wide:
        matrix.indices = matrix.indices.astype(np.int64)
        matrix.indptr = matrix.indptr.astype(np.int64)
    return matrix


def _assert_same_arrays(a, b):
    for name in ("indptr", "indices", "data"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit for bit, signed zeros included


def _scipy_and_fast(monkeypatch, call):
    monkeypatch.setattr(_assembly, "MIN_ENTRIES", 10**12)
    reference = call()
    monkeypatch.setattr(_assembly, "MIN_ENTRIES", 0)
    return reference, call()


@needs_numba
@pytest.mark.parametrize("layout", ["sorted", "unsorted", "int64"])
def test_the_one_pass_restriction_is_scipys_fancy_indexing(monkeypatch, layout):
    from dampstab.particles import Scene

    rng = np.random.default_rng(8)
    n_particles, d = 40, 3
    fixed = rng.random(n_particles) < 0.3
    scene = Scene(rng.standard_normal((n_particles, d)), np.ones(n_particles), fixed=fixed)
    problem = scene.problem()
    layout_options = {"unsorted": layout == "unsorted", "wide": layout == "int64"}
    matrix = _random_csr(rng, n_particles * d, **layout_options)
    calls = []
    kernel = _assembly.restricted
    monkeypatch.setattr(_assembly, "restricted", lambda *a: calls.append(1) or kernel(*a))
    reference, fast = _scipy_and_fast(monkeypatch, lambda: problem.restrict(matrix))
    assert calls == [1]
    assert fast.shape == reference.shape == (problem.size, problem.size)
    _assert_same_arrays(fast, reference)
    assert fast.has_sorted_indices == (layout != "unsorted")
    dense = matrix.toarray()[np.ix_(scene.free_dofs, scene.free_dofs)]
    np.testing.assert_array_equal(fast.toarray(), dense)


@needs_numba
@pytest.mark.parametrize("masses", ["ordinary", "beyond 1e300"])
def test_the_one_pass_mass_scaling_rounds_as_the_numpy_path(monkeypatch, masses):
    from dampstab.particles import analysis

    rng = np.random.default_rng(9)
    matrix = _random_csr(rng, 120, density=0.2)
    if masses == "ordinary":
        scale = 1.0 / np.sqrt(rng.uniform(0.1, 10.0, 120))
    else:  # s_i s_j would leave the float range: scaled one factor at a time
        scale = 10.0 ** rng.choice([-160.0, 0.0, 160.0], 120)
    calls = []
    kernel = _assembly.mass_scaled
    monkeypatch.setattr(_assembly, "mass_scaled", lambda *a: calls.append(a[2]) or kernel(*a))
    with np.errstate(over="ignore", under="ignore"):  # (as analyze_scene calls it)
        reference, fast = _scipy_and_fast(monkeypatch, lambda: analysis._mass_scaled(matrix, scale))
        expected = -(scale[:, None] * matrix.toarray() * scale[None, :])
    assert calls == [masses == "ordinary"]  # paired products only where they are safe
    _assert_same_arrays(fast, reference)
    assert fast.indices is not matrix.indices  # the input is left alone
    finite = np.isfinite(expected) & (np.abs(expected) > 1e-290)
    np.testing.assert_allclose(fast.toarray()[finite], expected[finite], rtol=4e-16)


@pytest.mark.parametrize("fast", [False, True])
def test_mismatched_pair_and_block_shapes_are_refused_on_either_path(monkeypatch, fast):
    # (the numba loops do not check bounds: the shapes are checked before either path)
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0 if fast else 10**12)
    pairs = _pairs(np.random.default_rng(10), 20, 30)
    with pytest.raises(ValueError, match=r"blocks must have shape \(30, 2, 2\)"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], np.ones((25, 2, 2)), 20)
    with pytest.raises(ValueError, match="one first and one second particle each"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[5:, 1], np.ones((30, 2, 2)), 20)


@pytest.mark.parametrize("fast", [False, True])
@pytest.mark.parametrize("shape", [(60, 60), (200, 200), (120, 119)])
def test_restricting_a_matrix_of_the_wrong_shape_is_refused(monkeypatch, fast, shape):
    import scipy.sparse

    from dampstab.particles import Scene

    monkeypatch.setattr(_assembly, "MIN_ENTRIES", 0 if fast else 10**12)
    fixed = np.zeros(40, dtype=bool)
    fixed[:5] = True
    problem = Scene(
        np.random.default_rng(11).standard_normal((40, 3)), np.ones(40), fixed=fixed
    ).problem()
    matrix = scipy.sparse.random(*shape, density=0.1, random_state=12, format="csr")
    with pytest.raises(ValueError, match=r"restrict needs an \(120, 120\) matrix"):
        problem.restrict(matrix)


def test_non_float64_entries_are_scaled_by_numpy(monkeypatch):
    from dampstab.particles import analysis

    monkeypatch.setattr(_assembly, "MIN_ENTRIES", 0)
    called = []
    monkeypatch.setattr(_assembly, "mass_scaled", lambda *a: called.append(a))
    matrix = _random_csr(np.random.default_rng(13), 50).astype(np.float32)
    analysis._mass_scaled(matrix, np.full(50, 0.5))
    assert not called


@needs_numba
def test_entries_that_are_or_sum_to_zero_are_not_stored_on_either_path(monkeypatch):
    # a flat cloth in 3-D: in-plane unit vectors, so 5 of each block's 9 entries are zero;
    # +0.0 and -0.0 entries; and particle 0's diagonal block cancelling exactly
    rng = np.random.default_rng(7)
    pairs = _pairs(rng, 40, 120)
    pairs = pairs[(pairs != 0).all(axis=1)]
    pairs = np.concatenate([[[0, 1], [2, 0]], pairs])
    m = pairs.shape[0]
    u = np.zeros((m, 3))
    u[:, :2] = rng.standard_normal((m, 2))
    u /= np.linalg.norm(u, axis=1)[:, None]
    blocks = u[:, :, None] * u[:, None, :]
    blocks[0] = np.diag([1.0, 2.0, 0.0])
    blocks[1] = -blocks[0]  # particle 0's two pairs: Σ B = 0 exactly
    blocks[5, 2, 2] = -0.0
    for antisymmetric in (False, True):
        reference, fast = _both_paths(
            monkeypatch, pairs[:, 0], pairs[:, 1], blocks, 40, antisymmetric
        )
        _assert_same_csr(fast, reference)
        assert not np.any(fast.data == 0.0)
        assert fast.nnz < 9 * (2 * m + 40) / 2  # the zeros were never stored
        assert fast[0:3, 0:3].nnz == 0  # the cancelled diagonal block
        dense = _dense(pairs[:, 0], pairs[:, 1], blocks, 40, -1.0 if antisymmetric else 1.0)
        np.testing.assert_allclose(fast.toarray(), dense, rtol=1e-15, atol=1e-15)


@needs_numba
def test_the_loops_refuse_a_pattern_of_coinciding_blocks_or_mismatched_shapes():
    # the loops have no bounds checks: a repeated pair's pattern has fewer blocks than
    # sources, and would be written past the arrays
    first, second = np.array([0, 1, 2, 3, 3]), np.array([1, 0, 2, 4, 4])
    blocks = np.ones((5, 2, 2))
    p = forces._pair_pattern(first, second, 5, 2)
    assert not p.distinct
    with pytest.raises(ValueError, match="distinct block pattern"):
        _assembly.pair_csr(
            p.first, p.second, p.paired, p.order, p.block_indptr, p.block_indices, blocks, -1.0
        )
    q = forces._pair_pattern(np.array([0, 1]), np.array([1, 2]), 3, 2)
    for wrong in (np.ones((3, 2, 2)), np.ones((2, 2, 3)), np.ones((2, 4))):
        with pytest.raises(ValueError, match="one \\(d, d\\) block per pair"):
            _assembly.pair_csr(
                q.first, q.second, q.paired, q.order, q.block_indptr, q.block_indices, wrong, 1.0
            )


@needs_numba
def test_index_arrays_keep_the_type_of_the_full_patterns_count(monkeypatch):
    # the numpy path's CSR of a pattern with >= 2^31 entries before its zeros are dropped
    # keeps int64 indices; scipy's constructor would narrow the compacted arrays to int32
    rng = np.random.default_rng(9)
    pairs = _pairs(rng, 30, 60)
    blocks = rng.standard_normal((60, 3, 3))
    blocks[:, 2, :] = blocks[:, :, 2] = 0.0  # most entries zero: the compacted count is small
    monkeypatch.setattr(_assembly, "MIN_PAIRS", 0)
    monkeypatch.setattr(_assembly, "INT32_LIMIT", 1000)  # 9 · (2·60 + 30) = 1350 entries
    matrix = forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], blocks, 30)
    assert matrix.nnz < 1000
    assert matrix.indices.dtype == np.int64 and matrix.indptr.dtype == np.int64
    monkeypatch.setattr(_assembly, "INT32_LIMIT", 2**31 - 1)
    narrow = forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], blocks, 30)
    assert narrow.indices.dtype == np.int32
    np.testing.assert_array_equal(matrix.indices, narrow.indices)
    np.testing.assert_array_equal(matrix.indptr, narrow.indptr)
    assert matrix.data.tobytes() == narrow.data.tobytes()


def test_as_csr_keeps_a_csr_matrix_and_converts_anything_else():
    import scipy.sparse as sp

    matrix = sp.csr_matrix(np.array([[1.0, 0.0], [2.0, 3.0]]))
    matrix.has_sorted_indices = True
    assert _assembly.as_csr(matrix) is matrix  # what scipy knows of it is kept
    for other in (sp.csr_array(matrix), matrix.tocoo(), matrix.toarray()):
        converted = _assembly.as_csr(other)
        assert type(converted) is sp.csr_matrix
        np.testing.assert_array_equal(converted.toarray(), matrix.toarray())
