"""The numba side of :mod:`dampstab.particles._assembly` (imported on first use only).

- :func:`pair_pattern` sorts a pair Jacobian's blocks by (row, column) -- a counting sort
  by row, then each row's few blocks by column (insertion sort; a stable merge sort for a
  row of more than ``_SHORT_ROW`` blocks) -- the order a stable sort of
  ``row · n + column`` gives, in O(n + m) instead of O(m log m).
- :func:`pair_diagonal_count` and :func:`pair_csr` write the CSR arrays of a pair
  Jacobian straight from its ``(m, d·d)`` blocks: the diagonal blocks as ``Σ_first +
  Σ_second`` over each particle's pairs -- the sums ``numpy.bincount`` forms, in its
  order -- and the count of nonzero entries, then every row in order, gathering each
  block's entries from its pair and skipping exact zeros, so the result is the numpy
  path's after ``eliminate_zeros``, bit for bit. (Writing the full pattern, each pair's
  blocks scattered to their places, and compacting it afterwards took 3.2x as long on
  a 10⁶-spring cloth, five of whose nine entries per block are zero at rest: 0.21
  against 0.066 s per matrix, medians of seven interleaved pairs; on a 2-D random
  network, with no zeros, the two are within 5 %. Writing the structure once for
  ``F_x`` and ``F_v`` was tried too: all four arrays then live at once, fresh memory,
  and the pair took 0.43-1.7 s at 10⁶ springs against a steady 0.46-0.59 s for two
  calls, each matrix compacted before the next is built.)
- :func:`csr_restrict` takes a matrix's free-free block in one pass, and
  :func:`csr_mass_scale` forms ``−s_i a_ij s_j``.

No ``fastmath``. No bounds checks either: the callers check the shapes.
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

    @_jit
    def pair_diagonal_count(
        first: Any, second: Any, paired: Any, flat: Any, sign: float, n: int, d: int
    ) -> tuple[Any, int]:
        """The diagonal blocks' sums ``Σ_first B + Σ_second B`` per particle, shape (n, d²)
        -- two sums, each in pair order, as ``numpy.bincount`` forms them -- and the number
        of nonzero entries of the whole pair Jacobian (its off-diagonal blocks are
        ``-sign · B``, twice per pair, its diagonal ones ``sign · Σ B``)."""
        m = first.size
        dd = d * d
        by_first = np.zeros((n, dd))
        by_second = np.zeros((n, dd))
        off = -sign
        nonzero = 0
        for e in range(m):
            i = _u(first[e])
            j = _u(second[e])
            for k in range(dd):
                value = flat[e, k]
                by_first[i, k] += value
                by_second[j, k] += value
                nonzero += 2 * ((off * value) != 0.0)
        for t in range(paired.size):
            p = _u(paired[t])
            for k in range(dd):
                by_first[p, k] = by_first[p, k] + by_second[p, k]
                nonzero += (sign * by_first[p, k]) != 0.0
        return by_first, nonzero

    @_jit
    def pair_csr(
        order: Any,
        block_indptr: Any,
        block_indices: Any,
        flat: Any,
        diagonal: Any,
        sign: float,
        d: int,
        data: Any,
        indices: Any,
        indptr: Any,
    ) -> int:
        """Fill ``data``, ``indices`` and ``indptr`` (CSR, each row's blocks in column order)
        with the nonzero entries of the pair Jacobian, row by row; return how many (-1,
        having stopped, if there are more than ``data`` holds).

        ``order[b]`` is the source of block ``b`` (in ``block_indices`` order, i.e. row by
        row): ``c < m`` the pair ``c``'s ``(i, j)`` block, ``m ≤ c < 2m`` pair ``c - m``'s
        ``(j, i)`` block (both ``-sign · B``), else the diagonal block of the block row
        (``sign ·`` its row of ``diagonal``, :func:`pair_diagonal_count`). The entries are
        written in order -- a gather from ``flat``, not a scatter into ``data`` -- and an
        entry that is exactly zero is skipped: the arrays that ``eliminate_zeros`` leaves of
        the full pattern, without writing the full pattern first."""
        n = block_indptr.size - 1
        m = flat.shape[0]
        off = -sign
        at = 0
        for p in range(n):
            b0 = block_indptr[p]
            b1 = block_indptr[p + 1]
            for a in range(d):
                indptr[p * d + a] = at
                for b in range(b0, b1):
                    c = order[b]
                    column = block_indices[b] * d
                    if c < 2 * m:
                        e = _u(c if c < m else c - m)
                        for k in range(d):
                            value = off * flat[e, a * d + k]
                            if value != 0.0:
                                if at == data.size:  # (more than counted: not a distinct pattern)
                                    return -1
                                data[at] = value
                                indices[at] = column + k
                                at += 1
                    else:
                        for k in range(d):
                            value = sign * diagonal[p, a * d + k]
                            if value != 0.0:
                                if at == data.size:
                                    return -1
                                data[at] = value
                                indices[at] = column + k
                                at += 1
        indptr[n * d] = at
        return at

    _SHORT_ROW = 32

    @_jit
    def pair_pattern(first: Any, second: Any, n: int) -> tuple[Any, ...]:
        """``(paired, order, starts, block_indices, block_indptr)`` of the pairs' blocks
        ``[(i, j)…, (j, i)…, (p, p)…]``: the particles in some pair (ascending), the
        blocks' stable order by (row, column), the first of each run of coinciding blocks
        in that order, and the block-sparse pattern (int64)."""
        m = first.size
        touched = np.zeros(n, dtype=np.bool_)
        for e in range(m):
            touched[first[e]] = True
            touched[second[e]] = True
        paired = np.flatnonzero(touched)
        total = 2 * m + paired.size
        rows = np.empty(total, dtype=np.int64)
        columns = np.empty(total, dtype=np.int64)
        for e in range(m):
            rows[e], columns[e] = first[e], second[e]
            rows[m + e], columns[m + e] = second[e], first[e]
        for t in range(paired.size):
            rows[2 * m + t] = columns[2 * m + t] = paired[t]
        row_start = np.zeros(n + 1, dtype=np.int64)
        for c in range(total):
            row_start[rows[c] + 1] += 1
        for r in range(n):
            row_start[r + 1] += row_start[r]
        fill = row_start[:n].copy()
        order = np.empty(total, dtype=np.intp)
        for c in range(total):  # stable: in the blocks' own order within a row
            order[fill[rows[c]]] = c
            fill[rows[c]] += 1
        for r in range(n):
            lo, hi = row_start[r], row_start[r + 1]
            if hi - lo > _SHORT_ROW:
                segment = order[lo:hi].copy()
                keys = columns[segment]
                order[lo:hi] = segment[np.argsort(keys, kind="mergesort")]
                continue
            for k in range(lo + 1, hi):  # insertion sort: stable, the rows are short
                c = order[k]
                key = columns[c]
                q = k - 1
                while q >= lo and columns[order[q]] > key:
                    order[q + 1] = order[q]
                    q -= 1
                order[q + 1] = c
        new = np.empty(total, dtype=np.bool_)
        block_indptr = np.zeros(n + 1, dtype=np.int64)
        for k in range(total):
            c = order[k]
            new[k] = k == 0 or rows[order[k - 1]] != rows[c] or columns[order[k - 1]] != columns[c]
            if new[k]:
                block_indptr[rows[c] + 1] += 1
        for r in range(n):
            block_indptr[r + 1] += block_indptr[r]
        starts = np.flatnonzero(new)
        block_indices = np.empty(starts.size, dtype=np.int64)
        for b in range(starts.size):
            block_indices[b] = columns[order[starts[b]]]
        return paired, order, starts, block_indices, block_indptr

    @_jit
    def csr_restrict(indptr: Any, indices: Any, data: Any, keep: Any, new_index: Any) -> tuple:
        """The rows ``keep`` and the columns with ``new_index[j] >= 0`` of a CSR matrix, the
        columns renumbered to ``new_index[j]``: each kept row's kept entries in their
        stored order (explicit zeros and repeated entries included)."""
        rows = keep.size
        out_indptr = np.zeros(rows + 1, dtype=np.int64)
        for k in range(rows):
            r = _u(keep[k])
            count = 0
            for p in range(_u(indptr[r]), _u(indptr[r + _u(1)])):
                if new_index[_u(indices[p])] >= 0:
                    count += 1
            out_indptr[k + 1] = out_indptr[k] + count
        out_indices = np.empty(out_indptr[rows], dtype=indices.dtype)
        out_data = np.empty(out_indptr[rows], dtype=data.dtype)
        for k in range(rows):
            r = _u(keep[k])
            q = out_indptr[k]
            for p in range(_u(indptr[r]), _u(indptr[r + _u(1)])):
                j = new_index[_u(indices[p])]
                if j >= 0:
                    out_indices[q] = j
                    out_data[q] = data[p]
                    q += 1
        return out_indptr, out_indices, out_data

    @_jit
    def csr_mass_scale(indptr: Any, indices: Any, data: Any, scale: Any, paired: bool) -> Any:
        """``−a_ij (s_i s_j)`` (``paired``) or ``−(a_ij s_i) s_j`` for every stored entry."""
        out = np.empty_like(data)
        for i in range(indptr.size - 1):
            si = scale[i]
            for p in range(_u(indptr[i]), _u(indptr[i + 1])):
                sj = scale[_u(indices[p])]
                if paired:
                    out[p] = -(data[p] * (si * sj))
                else:
                    out[p] = -((data[p] * si) * sj)
        return out
