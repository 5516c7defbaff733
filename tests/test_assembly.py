"""The CSR assembly of pair Jacobians, the restriction to free coordinates and the mass
scaling (dampstab.particles.forces, Scene.problem().restrict, analysis._mass_scaled).

References: a dense matrix summed block by block in plain loops (an independent code
path), scipy's fancy indexing, and the dense ``-S A S``.
"""

from __future__ import annotations

import numpy as np
import pytest

from dampstab.particles import _assembly, forces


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


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("antisymmetric", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_assembly_is_the_dense_sum(d, antisymmetric, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 60))
    m = int(rng.integers(1, min(200, n * (n - 1) // 2)))
    pairs = _pairs(rng, n, m)
    blocks = rng.standard_normal((m, d, d)) * 10.0 ** rng.integers(-200, 200, size=(m, 1, 1))
    blocks[rng.random((m, d, d)) < 0.3] = 0.0  # exact zeros: not stored
    matrix = forces.assemble_pair_blocks(
        pairs[:, 0], pairs[:, 1], blocks, n, antisymmetric_pair=antisymmetric
    )
    assert matrix.has_sorted_indices
    dense = _dense(pairs[:, 0], pairs[:, 1], blocks, n, -1.0 if antisymmetric else 1.0)
    scale = np.abs(dense).max(initial=0.0)
    np.testing.assert_allclose(matrix.toarray(), dense, rtol=1e-15, atol=1e-15 * scale)


def test_particles_without_pairs_have_empty_rows():
    # particles 0, 3 and 7 are in no pair (empty block rows); one block is all zeros
    pairs = np.array([[1, 2], [4, 6], [2, 5], [6, 1]])
    blocks = np.arange(4 * 9, dtype=float).reshape(4, 3, 3) - 5.0
    blocks[2] = 0.0
    matrix = forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], blocks, 8)
    dense = _dense(pairs[:, 0], pairs[:, 1], blocks, 8, -1.0)
    np.testing.assert_array_equal(matrix.toarray(), dense)
    assert np.diff(matrix.indptr)[[0, 1, 2, 9, 10, 11, 21, 22, 23]].sum() == 0


def test_coinciding_blocks_are_summed():
    # a repeated pair (either order) and a pair i = j: blocks coincide, reduceat sums them
    first = np.array([0, 1, 2, 3, 3])
    second = np.array([1, 0, 2, 4, 4])
    blocks = np.random.default_rng(2).standard_normal((5, 2, 2))
    assert not forces._pair_pattern(first, second, 5, 2).distinct
    matrix = forces.assemble_pair_blocks(first, second, blocks, 5)
    np.testing.assert_allclose(matrix.toarray(), _dense(first, second, blocks, 5, -1.0), atol=1e-15)


@pytest.mark.parametrize("bad", [[[0, 5]], [[-1, 2]]])
def test_pair_indices_outside_the_particles_are_refused(bad):
    pairs = np.array(bad)
    with pytest.raises(ValueError, match=r"pair particles .* must be in \[0, 5\)"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], np.ones((1, 2, 2)), 5)


def test_mismatched_pair_and_block_shapes_are_refused():
    pairs = _pairs(np.random.default_rng(10), 20, 30)
    with pytest.raises(ValueError, match=r"blocks must have shape \(30, 2, 2\)"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[:, 1], np.ones((25, 2, 2)), 20)
    with pytest.raises(ValueError, match="one first and one second particle each"):
        forces.assemble_pair_blocks(pairs[:, 0], pairs[5:, 1], np.ones((30, 2, 2)), 20)


def test_entries_that_are_or_sum_to_zero_are_not_stored():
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
        matrix = forces.assemble_pair_blocks(
            pairs[:, 0], pairs[:, 1], blocks, 40, antisymmetric_pair=antisymmetric
        )
        assert not np.any(matrix.data == 0.0)
        assert matrix.nnz < 9 * (2 * m + 40) / 2  # the zeros were not kept
        assert matrix[0:3, 0:3].nnz == 0  # the cancelled diagonal block
        dense = _dense(pairs[:, 0], pairs[:, 1], blocks, 40, -1.0 if antisymmetric else 1.0)
        np.testing.assert_allclose(matrix.toarray(), dense, rtol=1e-15, atol=1e-15)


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


@pytest.mark.parametrize("layout", ["sorted", "unsorted", "int64"])
def test_the_restriction_is_the_free_free_block(layout):
    from dampstab.particles import Scene

    rng = np.random.default_rng(8)
    n_particles, d = 40, 3
    fixed = rng.random(n_particles) < 0.3
    scene = Scene(rng.standard_normal((n_particles, d)), np.ones(n_particles), fixed=fixed)
    problem = scene.problem()
    options = {"unsorted": layout == "unsorted", "wide": layout == "int64"}
    matrix = _random_csr(rng, n_particles * d, **options)
    restricted = problem.restrict(matrix)
    assert restricted.shape == (problem.size, problem.size)
    dense = matrix.toarray()[np.ix_(scene.free_dofs, scene.free_dofs)]
    np.testing.assert_array_equal(restricted.toarray(), dense)


@pytest.mark.parametrize("shape", [(60, 60), (200, 200), (120, 119)])
def test_restricting_a_matrix_of_the_wrong_shape_is_refused(shape):
    import scipy.sparse

    from dampstab.particles import Scene

    fixed = np.zeros(40, dtype=bool)
    fixed[:5] = True
    problem = Scene(
        np.random.default_rng(11).standard_normal((40, 3)), np.ones(40), fixed=fixed
    ).problem()
    matrix = scipy.sparse.random(*shape, density=0.1, random_state=12, format="csr")
    with pytest.raises(ValueError, match=r"restrict needs an \(120, 120\) matrix"):
        problem.restrict(matrix)


@pytest.mark.parametrize(
    ("masses", "dtype"),
    [("ordinary", np.float64), ("beyond 1e300", np.float64), ("ordinary", np.float32)],
)
def test_the_mass_scaling_is_minus_s_a_s(masses, dtype):
    from dampstab.particles import analysis

    rng = np.random.default_rng(9)
    matrix = _random_csr(rng, 120, density=0.2).astype(dtype)
    if masses == "ordinary":
        scale = 1.0 / np.sqrt(rng.uniform(0.1, 10.0, 120))
    else:  # s_i s_j would leave the float range: scaled one factor at a time
        scale = 10.0 ** rng.choice([-160.0, 0.0, 160.0], 120)
    with np.errstate(over="ignore", under="ignore"):  # (as analyze_scene calls it)
        scaled = analysis._mass_scaled(matrix, scale)
        expected = -(scale[:, None] * matrix.toarray().astype(float) * scale[None, :])
    assert scaled.indices is not matrix.indices  # the input is left alone
    finite = np.isfinite(expected) & (np.abs(expected) > 1e-290)
    rtol = 4e-16 if dtype == np.float64 else 2e-7
    np.testing.assert_allclose(scaled.toarray()[finite], expected[finite], rtol=rtol)


def test_as_csr_keeps_a_csr_matrix_and_converts_anything_else():
    import scipy.sparse as sp

    matrix = sp.csr_matrix(np.array([[1.0, 0.0], [2.0, 3.0]]))
    matrix.has_sorted_indices = True
    assert _assembly.as_csr(matrix) is matrix  # what scipy knows of it is kept
    for other in (sp.csr_array(matrix), matrix.tocoo(), matrix.toarray()):
        converted = _assembly.as_csr(other)
        assert type(converted) is sp.csr_matrix
        np.testing.assert_array_equal(converted.toarray(), matrix.toarray())
