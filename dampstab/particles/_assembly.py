"""The CSR arrays of a pair Jacobian written in one pass (optional numba).

:func:`dampstab.particles.forces.assemble_pair_blocks` and the spring Jacobians sort the
blocks of each pair -- ``(i, j)``, ``(j, i)`` and the diagonal ``(i, i)``, ``(j, j)`` --
once into a block pattern; the numpy path then gathers the ``(2m + n, d, d)`` block values
into that order and converts the block matrix to CSR, two passes over 20 value arrays of
the matrix's size with fresh memory each (at 10⁶ springs in 3-D, 162 MB each). With numba,
:func:`pair_csr` writes the CSR row pointers, column indices and values directly, each
value to its place, and sums the diagonal blocks as ``numpy.bincount`` does (the same
bits as the numpy path). Used for patterns whose blocks are distinct (no repeated pair,
no ``i = j``: always for :class:`~dampstab.particles.Springs`) with at least
:data:`MIN_PAIRS` pairs, when numba is importable and not disabled
(``DAMPSTAB_DISABLE_NUMBA=1``); numba is imported on the first such call, never by
``import dampstab``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._kernels import _numba_module, _numba_wanted

__all__ = ["AVAILABLE", "MIN_PAIRS", "pair_csr", "pair_pattern", "wanted"]

#: Below this many pairs the numpy path takes a millisecond or less, and small problems
#: (tests, the quick benchmark) never import numba for it.
MIN_PAIRS: int = 20_000

#: True when the loop can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()


def _loops() -> Any:
    """The jitted loop (:mod:`dampstab.particles._assembly_numba`), imported on first use."""
    return _numba_module("dampstab.particles._assembly_numba")


def wanted(pairs: int) -> bool:
    """Whether :func:`pair_csr` should assemble a pattern of ``pairs`` distinct pairs."""
    global AVAILABLE
    if not AVAILABLE or pairs < MIN_PAIRS:
        return False
    try:
        _loops()
    except ImportError:  # pragma: no cover - numba found but broken: stay on the numpy path
        AVAILABLE = False
        return False
    return True


def pair_pattern(first: NDArray[np.int64], second: NDArray[np.int64], n: int) -> tuple[Any, ...]:
    """``(paired, order, starts, block_indices, block_indptr)`` of the pairs' blocks, as
    :func:`dampstab.particles.forces._pair_pattern` defines them (the same arrays; the
    block pattern in int64), in O(m): a counting sort by row, then each row by column.
    Every index must be in ``[0, n)`` (the caller checks)."""
    paired, order, starts, block_indices, block_indptr = _loops().pair_pattern(first, second, n)
    return paired, order, starts.astype(np.intp, copy=False), block_indices, block_indptr


def pair_csr(
    first: NDArray[np.int64],
    second: NDArray[np.int64],
    paired: NDArray[np.int64],
    slots: NDArray[np.intp],
    block_indptr: NDArray[Any],
    block_indices: NDArray[Any],
    blocks: NDArray[np.float64],
    sign: float,
) -> tuple[NDArray[np.float64], NDArray[Any], NDArray[Any]]:
    """``(data, indices, indptr)`` of the pair Jacobian of ``blocks``, shape (m, d, d).

    Parameters
    ----------
    first, second : ndarray of int, shape (m,)
        The pairs' particles.
    paired : ndarray of int, shape (p,)
        The particles in some pair, ascending (those with a diagonal block).
    slots : ndarray of int, shape (2m + p,)
        The block (index into ``block_indices``) receiving each of the blocks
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
    data : ndarray, shape (d²(2m + p),)
    indices : ndarray of int, shape (d²(2m + p),)
    indptr : ndarray of int, shape (n·d + 1,)
        Sorted column indices; the index type is ``block_indices``' when it holds the
        entry count, else int64.
    """
    m, d = blocks.shape[0], blocks.shape[1]
    n = block_indptr.size - 1
    nnz = d * d * int(block_indptr[-1])
    index_dtype = block_indices.dtype if max(nnz, n * d) < np.iinfo(np.int32).max else np.int64
    data = np.empty(nnz)
    indices = np.empty(nnz, dtype=index_dtype)
    indptr = np.empty(n * d + 1, dtype=index_dtype)
    flat = np.ascontiguousarray(blocks, dtype=np.float64).reshape(m, d * d)
    _loops().pair_csr(
        first, second, paired, slots, block_indptr, block_indices, flat, float(sign), d,
        data, indices, indptr,
    )
    return data, indices, indptr
