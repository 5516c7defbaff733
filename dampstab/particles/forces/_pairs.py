"""Sparse assembly of pair forces: their (m, d, d) Jacobian blocks into CSR matrices.

Shared by :class:`~dampstab.particles.forces.Springs`, :mod:`dampstab.sph` and any
force that acts along pairs of particles; :func:`assemble_pair_blocks` is the public
entry, the pattern (:class:`_PairPattern`) is computed once for ``F_x`` and ``F_v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError

__all__ = ["assemble_pair_blocks"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
SparseMatrix = sp.csr_matrix


def assemble_pair_blocks(
    first: IntArray,
    second: IntArray,
    blocks: FloatArray,
    n: int,
    *,
    antisymmetric_pair: bool = True,
) -> SparseMatrix:
    """Assemble the Jacobian of pair forces from one (d, d) block per pair.

    For a pair force ``f(x_j − x_i)`` acting as ``+f`` on ``i`` and ``−f`` on
    ``j`` with ``B = ∂f/∂(x_j − x_i)``, the Jacobian has the blocks
    ``(i, i) = −B``, ``(i, j) = +B``, ``(j, i) = +B``, ``(j, j) = −B``.

    Parameters
    ----------
    first, second : ndarray of int, shape (m,)
        The particles ``i`` and ``j`` of each pair.
    blocks : ndarray, shape (m, d, d)
        ``B`` per pair.
    n : int
        Number of particles.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n·d, n·d)
        Duplicate entries (a particle in several pairs) are summed; entries that are
        exactly zero are not stored (so the pattern can depend on the state, e.g. a flat
        cloth's out-of-plane entries at rest).
    """
    sign = -1.0 if antisymmetric_pair else 1.0
    return _assemble_on_pattern(_pair_pattern(first, second, n, blocks.shape[1]), blocks, sign)


@dataclass(frozen=True, eq=False)
class _PairPattern:
    """The block sparsity pattern of a pair Jacobian, shared by the matrices over the same pairs.

    Assembly is block by block, not entry by entry: the diagonal blocks are sums over
    each particle's pairs (bincount), the off-diagonal ones are sorted by (row, column)
    as whole d × d blocks -- one sort of ``2m + n`` keys, done once for ``F_x`` and
    ``F_v``, in place of a COO → CSR conversion of ``4m·d²`` entries for each (2-4×
    faster at 10⁶ springs) -- and coinciding blocks (repeated pairs, ``i = j``) are summed.
    """

    n: int
    d: int
    first: NDArray[np.int64]
    second: NDArray[np.int64]
    paired: NDArray[np.int64]  # particles in some pair: the only ones with a diagonal block
    order: NDArray[np.intp]  # the blocks [(i, j)…, (j, i)…, (p, p)…] sorted by (row, column)
    starts: NDArray[np.intp]  # first of each run of coinciding blocks in that order
    block_indices: IntArray  # block-sparse (BSR) column of each distinct block
    block_indptr: IntArray

    @property
    def distinct(self) -> bool:
        """No two blocks coincide (no repeated pair, no ``i = j``): nothing to sum."""
        return self.starts.size == self.order.size


def _pair_pattern(first: IntArray, second: IntArray, n: int, d: int) -> _PairPattern:
    first = np.asarray(first, dtype=np.int64)
    second = np.asarray(second, dtype=np.int64)
    if first.shape != second.shape or first.ndim != 1:
        raise InvalidParameterError(
            f"pairs need one first and one second particle each, got shapes {first.shape} "
            f"and {second.shape}"
        )
    for side, name in ((first, "first"), (second, "second")):
        if side.size and (int(side.min()) < 0 or int(side.max()) >= n):
            raise InvalidParameterError(f"pair particles ({name}) must be in [0, {n})")
    index_dtype = np.int32 if n * d < 2**31 - 1 else np.int64
    paired = np.flatnonzero(np.bincount(first, minlength=n) + np.bincount(second, minlength=n))
    block_rows = np.concatenate([first, second, paired])
    block_cols = np.concatenate([second, first, paired])
    keys = block_rows * n + block_cols
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    new_block = np.ones(keys.size, dtype=bool)
    new_block[1:] = keys[1:] != keys[:-1]
    starts = np.flatnonzero(new_block)
    indptr = np.zeros(n + 1, dtype=index_dtype)
    np.cumsum(np.bincount(block_rows[order[starts]], minlength=n), out=indptr[1:])
    indices = block_cols[order[starts]].astype(index_dtype)
    return _PairPattern(n, d, first, second, paired, order, starts, indices, indptr)


def _assemble_on_pattern(pattern: _PairPattern, blocks: FloatArray, sign: float) -> SparseMatrix:
    """The pair Jacobian of ``blocks`` (shape (m, d, d)) on ``pattern``, as CSR without its
    exact zeros."""
    n, d = pattern.n, pattern.d
    size = n * d
    if blocks.shape != (pattern.first.size, d, d):
        raise InvalidParameterError(
            f"blocks must have shape ({pattern.first.size}, {d}, {d}), one per pair, "
            f"got {blocks.shape}"
        )
    flat = blocks.reshape(-1, d * d)
    by_entry = np.ascontiguousarray(flat.T)  # contiguous weights for bincount
    diagonal = np.empty((pattern.paired.size, d * d))
    for entry in range(d * d):
        total = np.bincount(pattern.first, by_entry[entry], minlength=n) + np.bincount(
            pattern.second, by_entry[entry], minlength=n
        )
        diagonal[:, entry] = total[pattern.paired]
    off_diagonal = -sign * flat
    values = np.concatenate([off_diagonal, off_diagonal, sign * diagonal])[pattern.order]
    # blocks coincide only for repeated pairs (or i = j): otherwise nothing to sum
    summed = values if pattern.distinct else np.add.reduceat(values, pattern.starts, axis=0)
    matrix = sp.bsr_matrix(
        (summed.reshape(-1, d, d), pattern.block_indices.copy(), pattern.block_indptr.copy()),
        shape=(size, size),
    ).tocsr()
    # entries that are exactly zero are not stored (in place, O(nnz)): a flat cloth in 3-D
    # has zero out-of-plane components in 5 of the 9 entries of each block at rest, and
    # every later pass (restriction, scaling, mat-vecs, factorizations) would stream them
    matrix.eliminate_zeros()
    return matrix


def _scatter_pair_forces(first: IntArray, second: IntArray, f: FloatArray, n: int) -> FloatArray:
    # bincount per component (d ≤ 3) is much faster than np.add.at
    out = np.empty((n, f.shape[1]))
    for k in range(f.shape[1]):
        out[:, k] = np.bincount(first, f[:, k], minlength=n) - np.bincount(
            second, f[:, k], minlength=n
        )
    return out
