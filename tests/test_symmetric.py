"""The Lanczos mat-vec of the sparse scene analysis (dampstab.particles._lanczos._RowSplit).

scipy's CSR product split by rows over threads. The reference is numpy's dense product of
the same matrix (an independent code path), held to a rounding bound
``n_terms · eps · (|A| |x|)`` row by row; the split must not change a bit (each block
writes its own rows), and the Lanczos replay must reproduce the first pass's vectors bit
for bit (it replays the same floating-point operations).

(The numba upper-triangle product that this file also tested, ``_symmetric.py``, was
deleted in issue 21: 0.9-1.7× on the Lanczos run, ≈ 1.0× on ``Scene.stable_step``.)
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse

from dampstab.particles import _lanczos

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
    # unsorted column indices within rows (a user's force may assemble them so)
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


@pytest.mark.parametrize("threads", [1, 2, 3])
@pytest.mark.parametrize("name", sorted(_symmetric_matrices()))
def test_the_row_split_product_is_the_matrix_product_on_any_split(monkeypatch, name, threads):
    import dampstab

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)  # every matrix is split
    matrix = _symmetric_matrices()[name]
    x = np.random.default_rng(3).standard_normal(matrix.shape[0])
    previous = dampstab.set_num_threads(threads)
    try:
        operator = _lanczos._RowSplit(matrix)
    finally:
        dampstab.set_num_threads(previous)
    _assert_product(operator, matrix, x)
    np.testing.assert_array_equal(operator @ x, matrix @ x)  # scipy's serial bits


def test_lanczos_on_the_row_split_finds_the_top_eigenpair_on_any_threads(monkeypatch):
    import dampstab

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)
    matrix = _symmetric_matrices()["scattered"]
    start = np.random.default_rng(14).standard_normal(matrix.shape[0])
    top = scipy.linalg.eigvalsh(matrix.toarray())[-1]  # the reference: LAPACK, dense
    budget = _lanczos.LANCZOS_BASIS_BYTES
    runs = {}
    previous = dampstab.get_num_threads()
    try:
        for threads in (1, 2, 3):
            dampstab.set_num_threads(threads)
            for rows in (None, 0, 5):  # the whole basis stored, or replayed from a row
                bytes_ = budget if rows is None else rows * 8 * matrix.shape[0]
                monkeypatch.setattr(_lanczos, "LANCZOS_BASIS_BYTES", bytes_)
                runs[threads, rows] = _lanczos._lanczos_top(matrix, start, _lanczos.LANCZOS_RTOL)
    finally:
        dampstab.set_num_threads(previous)
    theta, vector, residual, converged = runs[1, None]
    assert converged
    # θ is a Rayleigh quotient (≤ λ_max), within the certified residual of it
    assert top - residual - 1e-12 * abs(top) <= theta <= top + 1e-12 * abs(top)
    explicit = np.linalg.norm(matrix @ vector - theta * vector)
    assert explicit <= 1.5 * residual + 1e-14 * abs(top)
    for run in runs.values():  # the same recurrence on any split
        assert run[3] and run[0] == pytest.approx(theta, rel=1e-12)
        np.testing.assert_allclose(run[1], vector, atol=1e-9)


def _step_case(n=300, seed=21):
    rng = np.random.default_rng(seed)
    base = scipy.sparse.random(n, n, density=0.03, random_state=rng)
    matrix = scipy.sparse.csr_matrix(base + base.T + scipy.sparse.diags(rng.random(n)))
    q, p = rng.standard_normal(n), rng.standard_normal(n)
    return matrix, q / np.linalg.norm(q), p / np.linalg.norm(p)


def test_the_replay_reproduces_the_first_pass_vectors():
    matrix, q, _ = _step_case(n=400, seed=23)
    operator = _lanczos._RowSplit(matrix)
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
        # q_{j+1}: the same operations on the same inputs; a replay that drifted would grow
        # its error geometrically over the 60 steps (the basis loses orthogonality)
        np.testing.assert_allclose(work, basis[step + 1], rtol=0, atol=1e-13)
        previous, current = current, work
    np.testing.assert_allclose(psi, z @ basis[:steps], rtol=0, atol=1e-12)
