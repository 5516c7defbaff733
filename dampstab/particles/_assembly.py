"""The sparse matrices of the scene analysis in single passes (optional numba).

- :func:`pair_pattern`: the block pattern of a pair Jacobian -- its blocks ``(i, j)``,
  ``(j, i)`` and the diagonal ``(i, i)``, ``(j, j)`` sorted by (row, column) -- by a
  counting sort, O(n + m) (a row of more than 32 blocks by a merge sort), where numpy
  sorts ``2m + p`` keys for the ``p`` particles in some pair (random 10⁶-spring network:
  0.30 → 0.10 s).
- :func:`pair_csr`: the CSR row pointers, column indices and nonzero values of a pair
  Jacobian written directly, row by row, each block's entries gathered from its pair and
  exact zeros skipped, the diagonal blocks summed as ``numpy.bincount`` sums them, where
  numpy gathers the ``(2m + p, d, d)`` block values into the pattern's order, converts
  the block matrix to CSR and drops its zeros -- three passes over arrays of the full
  pattern's size, fresh memory each (162 MB for 10⁶ springs in 3-D, of which a flat
  cloth at rest keeps 4/9).
- :func:`restricted`: the free-free block of a matrix in one pass (scipy: a row and a
  column fancy-indexing pass).
- :func:`mass_scaled`: ``−M^{-1/2} A M^{-1/2}`` in one pass over the stored entries.

Each gives the numpy path's arrays bit for bit (tested). Used from :data:`MIN_PAIRS`
pairs or :data:`MIN_ENTRIES` stored entries, the pair assembly for patterns whose blocks
are distinct (no repeated pair, no ``i = j``: always for
:class:`~dampstab.particles.Springs`), when numba is importable and not disabled
(``DAMPSTAB_DISABLE_NUMBA=1``); numba is imported on the first such call, never by
``import dampstab``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._kernels import _numba_importable, _numba_module, _numba_wanted

__all__ = [
    "AVAILABLE",
    "as_csr",
    "MIN_ENTRIES",
    "MIN_PAIRS",
    "mass_scaled",
    "pair_csr",
    "pair_pattern",
    "restricted",
    "wanted",
]

#: Below this many pairs the numpy path takes a millisecond or less, and small problems
#: (tests, the quick benchmark) never import numba for it.
MIN_PAIRS: int = 20_000

#: Below this many stored entries the restriction and the mass scaling stay with numpy
#: and scipy (as for :data:`MIN_PAIRS`).
MIN_ENTRIES: int = 200_000

#: Index arrays hold int32 while the full pattern's entry count and the order stay below
#: this (scipy's rule for the numpy path's BSR → CSR conversion).
INT32_LIMIT: int = int(np.iinfo(np.int32).max)

#: True when the loop can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()


def _loops() -> Any:
    """The jitted loop (:mod:`dampstab.particles._assembly_numba`), imported on first use."""
    return _numba_module("dampstab.particles._assembly_numba")


def as_csr(matrix: Any) -> sp.csr_matrix:
    """``matrix`` itself when it is a :class:`scipy.sparse.csr_matrix`, else its conversion.

    ``sp.csr_matrix(A)`` of a CSR ``A`` is a new wrapper of the same arrays that forgets
    what scipy knows of them (sorted indices, canonical format), so that the next pass
    needing it scans the indices again: 10 ms per matrix of a 10⁶-spring network.
    """
    return matrix if type(matrix) is sp.csr_matrix else sp.csr_matrix(matrix)


def wanted(pairs: int, minimum: int | None = None) -> bool:
    """Whether the loops should take a pattern of ``pairs`` pairs (or, with ``minimum``, a
    matrix of ``pairs`` entries: ``wanted(nnz, MIN_ENTRIES)``)."""
    if not AVAILABLE or pairs < (MIN_PAIRS if minimum is None else minimum):
        return False
    return _numba_importable("dampstab.particles._assembly_numba")


def pair_pattern(first: NDArray[np.int64], second: NDArray[np.int64], n: int) -> tuple[Any, ...]:
    """``(paired, order, starts, block_indices, block_indptr)`` of the pairs' blocks, as
    :func:`dampstab.particles.forces._pair_pattern` defines them (the same arrays; the
    block pattern in int64), in O(n + m): a counting sort by row, then each row by column.
    Every index must be in ``[0, n)`` (the caller checks)."""
    paired, order, starts, block_indices, block_indptr = _loops().pair_pattern(first, second, n)
    return paired, order, starts.astype(np.intp, copy=False), block_indices, block_indptr


def pair_csr(
    first: NDArray[np.int64],
    second: NDArray[np.int64],
    paired: NDArray[np.int64],
    order: NDArray[np.intp],
    block_indptr: NDArray[Any],
    block_indices: NDArray[Any],
    blocks: NDArray[np.float64],
    sign: float,
) -> tuple[NDArray[np.float64], NDArray[Any], NDArray[Any]]:
    """``(data, indices, indptr)`` of the pair Jacobian of ``blocks``, shape (m, d, d),
    without its exact zeros.

    Parameters
    ----------
    first, second : ndarray of int, shape (m,)
        The pairs' particles.
    paired : ndarray of int, shape (p,)
        The particles in some pair, ascending (those with a diagonal block).
    order : ndarray of int, shape (2m + p,)
        The source of each block of the pattern (in ``block_indices`` order) among
        ``[(i, j) per pair, (j, i) per pair, (q, q) per paired particle]``: a permutation.
    block_indptr, block_indices : ndarray of int, shape (n + 1,) and (2m + p,)
        The block-sparse (BSR) pattern, each block row's columns ascending.
    blocks : ndarray, shape (m, d, d)
        ``B`` per pair: the ``(i, j)`` and ``(j, i)`` blocks are ``-sign · B``, the
        diagonal ones ``sign · Σ B`` over the particle's pairs.
    sign : float
        ``+1`` or ``-1``.

    Returns
    -------
    data : ndarray, shape (nnz,)
    indices : ndarray of int, shape (nnz,)
    indptr : ndarray of int, shape (n·d + 1,)
        The nonzero entries, row by row, columns ascending; the index type is
        ``block_indices``' when it holds the full pattern's entry count (below
        :data:`INT32_LIMIT` for int32), else int64: the numpy path's, whose full pattern
        ``eliminate_zeros`` then compacts in place. (scipy's constructor narrows int64
        arrays whose values fit int32; the caller keeps these as they are.)

    Raises
    ------
    ValueError
        If the pattern's blocks are not distinct (a block with more than one source), or
        the shapes of the pairs, blocks and pattern disagree.
    """
    m, d = blocks.shape[0], blocks.shape[1]
    n = block_indptr.size - 1
    # the loops read and write without bounds checks: a pattern of distinct blocks (one
    # source each), a block per pair
    if not (
        blocks.ndim == 3
        and blocks.shape[2] == d
        and first.shape == second.shape == (m,)
        and order.shape == block_indices.shape == (int(block_indptr[-1]),)
        and order.size == 2 * m + paired.size
    ):
        raise ValueError(
            "pair_csr needs a distinct block pattern (one source per block) and one (d, d) "
            f"block per pair: {m} blocks of shape {blocks.shape[1:]}, {first.size} and "
            f"{second.size} pair ends, {order.size} sources for {int(block_indptr[-1])} blocks"
        )
    full = d * d * int(block_indptr[-1])
    index_dtype = block_indices.dtype if max(full, n * d) < INT32_LIMIT else np.int64
    flat = np.ascontiguousarray(blocks, dtype=np.float64).reshape(m, d * d)
    loops = _loops()
    diagonal, nnz = loops.pair_diagonal_count(first, second, paired, flat, float(sign), n, d)
    data = np.empty(nnz)
    indices = np.empty(nnz, dtype=index_dtype)
    indptr = np.empty(n * d + 1, dtype=index_dtype)
    written = loops.pair_csr(
        order, block_indptr, block_indices, flat, diagonal, float(sign), d, data, indices, indptr
    )
    if written != nnz:  # pragma: no cover - the two loops test each entry alike
        raise RuntimeError(f"pair_csr found {written} entries where it counted {nnz}")
    return data, indices, indptr


def restricted(
    matrix: sp.csr_matrix, keep: NDArray[np.intp], new_index: NDArray[np.int64]
) -> sp.csr_matrix:
    """``matrix[keep][:, kept columns]`` in one pass: the columns ``j`` with
    ``new_index[j] >= 0``, renumbered to it (ascending with ``j``, as ``keep`` is): the
    arrays scipy's two fancy-indexing passes give, entry for entry."""
    indptr, indices, data = _loops().csr_restrict(
        matrix.indptr, matrix.indices, matrix.data, keep, new_index
    )
    size = int(np.count_nonzero(new_index >= 0))
    out = sp.csr_matrix((data, indices, indptr), shape=(keep.size, size))
    out.has_sorted_indices = matrix.has_sorted_indices
    return out


def mass_scaled(matrix: sp.csr_matrix, scale: NDArray[np.float64], paired: bool) -> sp.csr_matrix:
    """``−s_i a_ij s_j`` for every stored entry, as ``analysis._mass_scaled`` rounds it:
    ``−a_ij (s_i s_j)`` when ``paired``, else ``−(a_ij s_i) s_j``."""
    data = _loops().csr_mass_scale(matrix.indptr, matrix.indices, matrix.data, scale, paired)
    out = sp.csr_matrix((data, matrix.indices.copy(), matrix.indptr.copy()), shape=matrix.shape)
    out.has_sorted_indices = matrix.has_sorted_indices
    return out
