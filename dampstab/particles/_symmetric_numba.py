"""The numba side of :mod:`dampstab.particles._symmetric` (imported on first use only).

:func:`upper_part` splits a CSR matrix into its diagonal and its strict upper triangle;
:func:`cross_scatter` sums, serially, the few scatters that cross from one row block into
a later one; :func:`upper_rows_matvec` computes the rows ``[lo, hi)`` of
``y = (D + U + Uᵀ) x``. All release the GIL, so that row blocks run on threads. In the
mat-vec loops indices are cast to unsigned (``uintp``): numba then leaves out the wrap-around
of negative indices, which cost 2.5× in this memory-bound loop. No ``fastmath``: every
sum is formed in the serial product's order, so the result does not depend on the split
or on timing (bit for bit).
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
    def upper_part(indptr: Any, indices: Any, data: Any, n: int, near: int) -> tuple[Any, ...]:
        """``(diag, uptr, uind, udat, reach, far)`` of an (n, n) CSR matrix: the diagonal
        (repeated entries summed), the strict upper triangle as CSR (each row's entries
        in their stored order), ``reach[i]``, the largest column of row ``i`` of that
        triangle (``i`` for a row without one), and ``far``, how many of its entries lie
        more than ``near`` columns right of the diagonal. The lower triangle is dropped."""
        uptr = np.zeros(n + 1, dtype=np.int64)
        for i in range(n):
            count = 0
            for p in range(_u(indptr[i]), _u(indptr[i + 1])):
                if indices[p] > i:
                    count += 1
            uptr[i + 1] = uptr[i] + count
        uind = np.empty(uptr[n], dtype=indices.dtype)
        udat = np.empty(uptr[n], dtype=np.float64)
        diag = np.zeros(n, dtype=np.float64)
        reach = np.empty(n, dtype=np.int64)
        far = 0
        for i in range(n):
            q = uptr[i]
            furthest = i
            for p in range(_u(indptr[i]), _u(indptr[i + 1])):
                j = indices[p]
                if j > i:
                    uind[q] = j
                    udat[q] = data[p]
                    q += 1
                    if j > furthest:
                        furthest = j
                    if j - i > near:
                        far += 1
                elif j == i:
                    diag[i] += data[p]
            reach[i] = furthest
        return diag, uptr, uind, udat, reach, far

    @_jit
    def cross_scatter(rows: Any, positions: Any, slots: Any, udat: Any, x: Any, buf: Any) -> None:
        """``buf[slots[k]] += u[positions[k]] · x[rows[k]]`` for k in order, from zero: the
        scatters that cross a block's end, summed as the serial product sums them."""
        for k in range(buf.size):
            buf[k] = 0.0
        for k in range(positions.size):
            buf[_u(slots[k])] += udat[_u(positions[k])] * x[_u(rows[k])]

    @_jit
    def _rows(
        diag: Any, uptr: Any, uind: Any, udat: Any, x: Any, y: Any,
        lo: int, hi: int, end: int, checked: bool,
    ) -> None:  # fmt: skip
        # row i: y[i] += d_i x_i + Σ_j u_ij x_j (a gather) and y[j] += u_ij x_i (a scatter,
        # j > i); a scatter to row `end` or beyond (checked rows only) is left out: the
        # caller has summed those beforehand (cross_scatter)
        stop = _u(end)
        for i in range(_u(lo), _u(hi)):
            xi = x[i]
            total = diag[i] * xi
            if checked:
                for p in range(_u(uptr[i]), _u(uptr[i + _u(1)])):
                    j = _u(uind[p])
                    a = udat[p]
                    total += a * x[j]
                    if j < stop:
                        y[j] += a * xi
            else:
                for p in range(_u(uptr[i]), _u(uptr[i + _u(1)])):
                    j = _u(uind[p])
                    a = udat[p]
                    total += a * x[j]
                    y[j] += a * xi
            y[i] += total

    @_jit
    def upper_rows_matvec(
        diag: Any, uptr: Any, uind: Any, udat: Any, x: Any, y: Any,
        lo: int, safe: int, hi: int, targets: Any, slots: Any, buf: Any,
    ) -> None:  # fmt: skip
        """Rows ``[lo, hi)`` of ``y = (D + U + Uᵀ) x``, bit for bit the serial product's.

        ``y[lo:hi]`` starts from zero, or from ``buf[slots[k]]`` for its rows
        ``targets[k]``: the scatters into them from rows before ``lo``, summed in row
        order beforehand (:func:`cross_scatter`) -- exactly the first terms the serial
        product adds there, in its order. Then the block's own rows run in order, leaving
        out their scatters past ``hi`` (summed beforehand for the later blocks). Rows
        ``[lo, safe)`` reach no row at or beyond ``hi`` (no test there).
        """
        for k in range(_u(lo), _u(hi)):
            y[k] = 0.0
        for k in range(targets.size):
            y[_u(targets[k])] = buf[_u(slots[k])]
        _rows(diag, uptr, uind, udat, x, y, lo, safe, hi, False)
        _rows(diag, uptr, uind, udat, x, y, safe, hi, hi, True)
