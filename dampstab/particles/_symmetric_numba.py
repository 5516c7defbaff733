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
        lo: int, hi: int, end: int, checked: bool, step: Any,
    ) -> None:  # fmt: skip
        # row i: y[i] += d_i x_i + Σ_j u_ij x_j (a gather) and y[j] += u_ij x_i (a scatter,
        # j > i); a scatter to row `end` or beyond (checked rows only) is left out: the
        # caller has summed those beforehand (cross_scatter). Row i is then complete (every
        # scatter into it comes from an earlier row), and the Lanczos step's vector work
        # for it is done while it is at hand (see upper_rows_matvec)
        stop = _u(end)
        mode, p, beta, alpha, inv, z, psi, partials, shift = step
        for i in range(_u(lo), _u(hi)):
            xi = x[i]
            total = diag[i] * xi
            if checked:
                for q in range(_u(uptr[i]), _u(uptr[i + _u(1)])):
                    j = _u(uind[q])
                    a = udat[q]
                    total += a * x[j]
                    if j < stop:
                        y[j] += a * xi
            else:
                for q in range(_u(uptr[i]), _u(uptr[i + _u(1)])):
                    j = _u(uind[q])
                    a = udat[q]
                    total += a * x[j]
                    y[j] += a * xi
            value = y[i] + total
            if mode == 0:
                y[i] = value
            elif mode == 1:
                u = value - beta * p[i]
                y[i] = u
                partials[i >> shift] += xi * u
            else:
                w = ((value - beta * p[i]) - alpha * xi) * inv
                y[i] = w
                psi[i] += z * w

    @_jit
    def upper_rows_matvec(
        diag: Any, uptr: Any, uind: Any, udat: Any, x: Any, y: Any,
        lo: int, safe: int, hi: int, targets: Any, slots: Any, buf: Any, step: Any,
    ) -> None:  # fmt: skip
        """Rows ``[lo, hi)`` of ``y = (D + U + Uᵀ) x``, bit for bit the serial product's,
        and of a Lanczos step's vector work on them.

        ``y[lo:hi]`` starts from zero, or from ``buf[slots[k]]`` for its rows
        ``targets[k]``: the scatters into them from rows before ``lo``, summed in row
        order beforehand (:func:`cross_scatter`) -- exactly the first terms the serial
        product adds there, in its order. Then the block's own rows run in order, leaving
        out their scatters past ``hi`` (summed beforehand for the later blocks). Rows
        ``[lo, safe)`` reach no row at or beyond ``hi`` (no test there).

        ``step = (mode, p, β, α, 1/β', z, ψ, partials, shift)``: mode 0 is the product;
        mode 1 (the first pass) stores ``u = y − β p`` and adds ``x_i u_i`` to
        ``partials[i >> shift]`` (the caller zeroes them; ``lo`` is a multiple of
        ``2^shift``, so every partial sum is one block's, in row order); mode 2 (the
        replay) stores ``w = ((y − β p) − α x) · (1/β')`` -- each operation as the first
        pass and :func:`lanczos_orthogonalize`, :func:`lanczos_normalize` round it -- and
        adds ``z w`` to ``ψ``.
        """
        for k in range(_u(lo), _u(hi)):
            y[k] = 0.0
        for k in range(targets.size):
            y[_u(targets[k])] = buf[_u(slots[k])]
        _rows(diag, uptr, uind, udat, x, y, lo, safe, hi, False, step)
        _rows(diag, uptr, uind, udat, x, y, safe, hi, hi, True, step)

    @_jit
    def lanczos_orthogonalize(u: Any, x: Any, alpha: float) -> float:
        """``u ← u − α x`` in place; returns ``‖u‖²`` (four interleaved partial sums, a
        fixed order)."""
        s0 = s1 = s2 = s3 = 0.0
        n = u.size
        body = n - n % 4
        for i in range(0, body, 4):
            w0 = u[i] - alpha * x[i]
            w1 = u[i + 1] - alpha * x[i + 1]
            w2 = u[i + 2] - alpha * x[i + 2]
            w3 = u[i + 3] - alpha * x[i + 3]
            u[i], u[i + 1], u[i + 2], u[i + 3] = w0, w1, w2, w3
            s0 += w0 * w0
            s1 += w1 * w1
            s2 += w2 * w2
            s3 += w3 * w3
        for i in range(body, n):
            w0 = u[i] - alpha * x[i]
            u[i] = w0
            s0 += w0 * w0
        return (s0 + s1) + (s2 + s3)

    @_jit
    def lanczos_normalize(w: Any, inv: float, row: Any) -> None:
        """``w ← w · inv`` in place, and into ``row`` too unless it is empty."""
        if row.size:
            for i in range(w.size):
                t = w[i] * inv
                w[i] = t
                row[i] = t
        else:
            for i in range(w.size):
                w[i] = w[i] * inv
