"""The numba side of :mod:`dampstab.particles._assembly` (imported on first use only).

:func:`pair_csr` writes the CSR arrays of a pair Jacobian straight from its ``(m, d·d)``
blocks: the row pointers and column indices from the block pattern, the off-diagonal
blocks each to its one place, the diagonal ones as ``Σ_first + Σ_second`` over each
particle's pairs -- the sums ``numpy.bincount`` forms, in its order, so the result is the
numpy path's, bit for bit. No ``fastmath``.
"""

from __future__ import annotations

from typing import Any

try:
    import numba
except ImportError:  # importable without numba (pytest's doctest collection imports every module)
    numba = None

if numba is not None:  # pragma: no branch - everything below needs numba
    import numpy as np

    _jit = numba.njit(cache=True, nogil=True)
    _u = numba.uintp

    @numba.njit(inline="always")
    def _block_start(block_indptr: Any, row: Any, block: Any, d: int) -> Any:
        """Where block ``block`` of block row ``row`` starts in the CSR data (its entry
        (0, 0)): the rows before hold ``d²`` entries per block, and within the block
        row the blocks before it ``d`` entries each (unsigned arithmetic throughout)."""
        b0 = _u(block_indptr[row])
        return _u(d * d) * b0 + (block - b0) * _u(d)

    @_jit
    def pair_csr(
        first: Any,
        second: Any,
        paired: Any,
        slots: Any,
        block_indptr: Any,
        block_indices: Any,
        flat: Any,
        sign: float,
        d: int,
        data: Any,
        indices: Any,
        indptr: Any,
    ) -> None:
        """Fill ``data``, ``indices`` and ``indptr`` (the CSR arrays, each row's blocks in
        column order, ``d`` entries per block) of the pair Jacobian.

        ``slots[c]`` is the block (its index in ``block_indices``) of the ``c``-th of the
        blocks ``[(i, j) per pair, (j, i) per pair, (p, p) per paired particle]``, each
        block receiving exactly one of them; the off-diagonal ones are ``-sign · B``, the
        diagonal ones ``sign · Σ B``."""
        n = block_indptr.size - 1
        m = first.size
        dd = d * d
        for p in range(n):
            b0 = block_indptr[p]
            count = block_indptr[p + 1] - b0
            base = dd * b0
            for a in range(d):
                start = base + a * d * count
                indptr[p * d + a] = start
                for s in range(count):
                    column = block_indices[b0 + s] * d
                    for b in range(d):
                        indices[start + s * d + b] = column + b
        indptr[n * d] = dd * block_indptr[n]
        # the diagonal blocks as bincount(first) + bincount(second): two sums, each in pair order
        by_first = np.zeros((n, dd))
        by_second = np.zeros((n, dd))
        for e in range(m):
            i = _u(first[e])
            j = _u(second[e])
            for k in range(dd):
                by_first[i, k] += flat[e, k]
                by_second[j, k] += flat[e, k]
        off = -sign
        for e in range(m):
            row = _u(first[e])
            at = _block_start(block_indptr, row, _u(slots[e]), d)
            length = _u(d * (block_indptr[row + 1] - block_indptr[row]))
            for a in range(d):
                for b in range(d):
                    data[at + _u(a) * length + _u(b)] = off * flat[e, a * d + b]
            row = _u(second[e])
            at = _block_start(block_indptr, row, _u(slots[m + e]), d)
            length = _u(d * (block_indptr[row + 1] - block_indptr[row]))
            for a in range(d):
                for b in range(d):
                    data[at + _u(a) * length + _u(b)] = off * flat[e, a * d + b]
        for t in range(paired.size):
            row = _u(paired[t])
            at = _block_start(block_indptr, row, _u(slots[2 * m + t]), d)
            length = _u(d * (block_indptr[row + 1] - block_indptr[row]))
            for a in range(d):
                for b in range(d):
                    k = a * d + b
                    total = by_first[row, k] + by_second[row, k]
                    data[at + _u(a) * length + _u(b)] = sign * total
