"""The mat-vec of a large symmetric matrix from its upper triangle (optional numba).

The Lanczos recurrence of the sparse scene analysis (:mod:`dampstab.particles.analysis`)
is a sequence of mat-vecs with one symmetric matrix, and at 10⁶ springs each one streams
the matrix from memory (70-100 MB). :class:`SymmetricSplit` streams only its diagonal and
strict upper triangle -- half the bytes -- and forms ``y = (D + U + Uᵀ) x`` (each entry
``u_ij`` used twice: ``y_i += u_ij x_j`` and ``y_j += u_ij x_i``), split by rows over
threads. The scatters from one row block into a later one (for a banded matrix, a
bandwidth's worth of rows at each cut) are summed first, serially and in row order, into
a small buffer from which the later block starts its rows; every block then writes its
own rows only. So every entry of ``y`` is summed in the serial product's order: the
result is the same, bit for bit, whatever the number of threads, and call after call
(the replay of the Lanczos recurrence depends on the latter). It differs from scipy's
CSR product by rounding (the terms of a row are added in another order), and from it
otherwise only for a matrix that is not exactly symmetric: the lower triangle is never
read, so the product is that of the symmetric matrix with the same upper triangle.

The Lanczos recurrence's vector work is done in the same row loop, on each row as it
completes (every scatter into row ``i`` comes from an earlier row): the first pass's
``u = A q − β p`` and the partial sums of ``α = qᵀu`` (:meth:`SymmetricSplit.lanczos_product`;
per ``2^CHUNK_SHIFT`` rows, the blocks cut at multiples of it, so the same bits on any
number of threads), then ``w = u − α q`` with ``‖w‖²`` and ``q' = w/β'`` in two plain
loops (:meth:`~SymmetricSplit.orthogonalize`, :meth:`~SymmetricSplit.normalize`) -- where
the BLAS path makes five passes over the vectors -- and the replay's whole step
``w = ((A q − β p) − α q)(1/β')``, ``ψ += z w`` (:meth:`~SymmetricSplit.replay_product`)
with no pass of its own, rounding each operation as the first pass does (no fused
multiply-add: numba without ``fastmath``), so the replayed ``q_j`` are the first pass's
bit for bit.

Measured on 2 cores (medians of interleaved runs, 10⁶-spring scenes): 1.6-1.7× the
row-split scipy product (random network 7.9 → 4.9 ms, cloth 4.4 → 2.6 ms), and with
the fused vector work the whole Lanczos run 1.5× the same product with BLAS-1 vector
work (cloth: 7.9 → 5.3 s for its 1868 mat-vecs; random network 0.90 → 0.70 s); building the
triangle costs ≈ 10-20 such mat-vecs (serial, 50-70 ms at 8·10⁶ entries), and holds
≈ 60 % of the matrix's memory besides it. Used only when numba is importable (and not
disabled with ``DAMPSTAB_DISABLE_NUMBA=1``), for float64 matrices of at least
``2 · PARALLEL_MIN_ENTRIES`` entries whose entries lie near the diagonal (banded, as a
cloth or an RCM-renumbered network: at most 1/64 of them farther than n/64 columns,
else the serial cross-block sum would grow); numba is imported on the first such call,
never by ``import dampstab``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._kernels import _numba_importable, _numba_module, _numba_wanted, _run_pieces

__all__ = ["AVAILABLE", "SymmetricSplit", "wanted"]

#: True when the loops can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()

def _loops() -> Any:
    """The jitted loops (:mod:`dampstab.particles._symmetric_numba`), imported on first use."""
    return _numba_module("dampstab.particles._symmetric_numba")


def wanted(matrix: sp.csr_matrix, min_entries: int) -> bool:
    """Whether the loops are there for ``matrix`` (square float64 CSR, ``min_entries``
    entries or more); :meth:`SymmetricSplit.build` then decides on its band."""
    if (
        not AVAILABLE
        or matrix.nnz < min_entries
        or matrix.shape[0] != matrix.shape[1]
        or matrix.dtype != np.float64
    ):
        return False
    return _numba_importable("dampstab.particles._symmetric_numba")


#: The rows of one partial sum of :meth:`SymmetricSplit.lanczos_product`'s ``α`` (its
#: order does not depend on the number of threads): ``2**CHUNK_SHIFT`` rows, and the row
#: blocks are cut at multiples of it.
CHUNK_SHIFT: int = 6

#: A matrix takes :class:`SymmetricSplit` when at most this fraction of its upper entries
#: lies farther than ``n · BAND_FRACTION`` columns from the diagonal.
BAND_FRACTION: float = 1.0 / 64.0


class SymmetricSplit:
    """``y = A x`` for a symmetric CSR matrix ``A``, from its diagonal and upper triangle.

    Parameters
    ----------
    matrix : scipy.sparse.csr_matrix, shape (n, n)
        Square, float64 and symmetric (its lower triangle is not read). Column indices
        need not be sorted; repeated entries are summed.
    pieces : int
        Row blocks, one per thread (cut at equal numbers of upper-triangle entries plus
        rows, rounded down to multiples of ``2**CHUNK_SHIFT`` rows: fewer blocks for a
        small matrix); 1 computes in the calling thread. The result does not depend on it.

    Notes
    -----
    Row ``i`` of block ``[lo, hi)`` adds ``d_i x_i + Σ_j u_ij x_j`` to ``y_i`` and
    ``u_ij x_i`` to ``y_j`` for each ``j > i`` with ``j < hi``; the entries with
    ``j ≥ hi`` are summed before the blocks run (in row order, from zero) and start the
    rows of the later blocks, as the serial product would have added them first. The
    leading rows of a block, up to its first row reaching ``hi``, run without that test. One
    instance must not be used by two threads at once (its buffer is shared).
    """

    def __init__(self, matrix: sp.csr_matrix, pieces: int) -> None:
        parts = self._parts_of(matrix)
        self._setup(matrix.shape, parts[:5], pieces)

    @classmethod
    def build(cls, matrix: sp.csr_matrix, pieces: int) -> SymmetricSplit | None:
        """The split of ``matrix``, or None when it is not banded (see ``BAND_FRACTION``)."""
        parts = cls._parts_of(matrix)
        uptr, far = parts[1], parts[5]
        if far > BAND_FRACTION * int(uptr[-1]):
            return None
        split = cls.__new__(cls)
        split._setup(matrix.shape, parts[:5], pieces)
        return split

    @staticmethod
    def _parts_of(matrix: sp.csr_matrix) -> tuple[Any, ...]:
        if matrix.shape[0] != matrix.shape[1]:
            raise ValueError(f"SymmetricSplit needs a square matrix, got shape {matrix.shape}")
        n = matrix.shape[0]
        indices = matrix.indices
        if indices.dtype not in (np.int32, np.int64):  # pragma: no cover - scipy's own types
            indices = indices.astype(np.int64)
        data = np.asarray(matrix.data, dtype=np.float64)
        near = max(int(n * BAND_FRACTION), 1)
        return _loops().upper_part(matrix.indptr, indices, data, n, near)

    def _setup(self, shape: tuple[int, int], parts: tuple[Any, ...], pieces: int) -> None:
        n = shape[0]
        self.shape = shape
        diag, uptr, uind, udat, reach = parts
        if uptr[-1] < np.iinfo(np.int32).max:
            uptr = uptr.astype(np.int32)
        self._parts = (diag, uptr, uind, udat)
        work = uptr.astype(np.int64) + np.arange(n + 1)  # entries and rows before each row
        pieces = max(1, min(int(pieces), n))
        cuts = np.searchsorted(work, work[-1] * np.arange(1, pieces) // pieces)
        # at multiples of 2^CHUNK_SHIFT rows: each partial sum of lanczos_product is one block's
        self._shift = CHUNK_SHIFT
        cuts = (cuts >> self._shift) << self._shift
        bounds = np.unique(np.concatenate([[0], cuts, [n]])).tolist() if n else []
        cross_rows: list[NDArray[np.int64]] = []
        cross_positions: list[NDArray[np.int64]] = []
        spans: list[tuple[int, int, int]] = []
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            crossing = np.flatnonzero(reach[lo:hi] >= hi)
            safe = lo + int(crossing[0]) if crossing.size else hi
            first, last = int(uptr[safe]), int(uptr[hi])
            columns = uind[first:last]
            where = np.flatnonzero(columns >= hi)  # (in row order, then stored order)
            rows = np.repeat(np.arange(safe, hi), np.diff(uptr[safe : hi + 1]))
            cross_rows.append(rows[where])
            cross_positions.append(first + where)
            spans.append((lo, safe, hi))
        positions = np.concatenate(cross_positions) if spans else np.zeros(0, np.int64)
        self._cross_rows = np.concatenate(cross_rows) if spans else np.zeros(0, np.int64)
        self._cross_positions = positions.astype(np.int64)
        targets, slots = np.unique(uind[self._cross_positions], return_inverse=True)
        self._cross_slots = slots.astype(np.int64).reshape(-1)
        self._buffer = np.empty(targets.size)
        self._blocks: list[tuple[int, int, int, NDArray[np.int64], NDArray[np.int64]]] = []
        for lo, safe, hi in spans:
            a, b = np.searchsorted(targets, [lo, hi])
            mine = np.arange(a, b, dtype=np.int64)
            self._blocks.append((lo, safe, hi, targets[a:b].astype(np.int64), mine))

    def __matmul__(self, vector: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._product(self._checked(vector), (0, _NONE, 0.0, 0.0, 0.0, 0.0, _NONE, _NONE, 0))

    # -- the Lanczos recurrence's vector work, done in the product's row loop --------------
    #
    # The first pass's step is u = A q − β p, α = qᵀu (in the row loop, as each row of A q
    # is complete), w = u − α q with ‖w‖ (lanczos_orthogonalize), then q' = w / β'
    # (lanczos_normalize); the replay's is the same operations on each entry in one loop,
    # so it reproduces q' bit for bit. These replace five BLAS-1 passes over 4 MB vectors
    # per step (10⁶ springs) by two, and the replay's four by none.

    def lanczos_product(
        self, current: NDArray[np.float64], previous: NDArray[np.float64], beta: float
    ) -> tuple[NDArray[np.float64], float]:
        """``(u, α)`` with ``u = A q − β p`` and ``α = qᵀu`` for ``q = current``,
        ``p = previous``: ``α`` summed per ``2^CHUNK_SHIFT`` rows, in row order, then the
        partial sums by ``numpy.sum`` -- the same array, so the same bits, whatever the
        number of threads."""
        current = self._checked(current)
        partials = np.zeros(-(-self.shape[0] >> self._shift))
        p = self._checked(previous)
        u = self._product(current, (1, p, float(beta), 0.0, 0.0, 0.0, _NONE, partials, self._shift))
        return u, float(np.sum(partials))

    def replay_product(
        self,
        current: NDArray[np.float64],
        previous: NDArray[np.float64],
        beta: float,
        alpha: float,
        inverse_beta: float,
        z: float,
        psi: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """``w = ((A q − β p) − α q) · (1/β')`` -- the next Lanczos vector, bit for bit as
        :meth:`lanczos_product`, :meth:`orthogonalize` and :meth:`normalize` form it --
        and ``ψ += z w`` in place."""
        p = self._checked(previous)
        if psi.dtype != np.float64 or psi.shape != (self.shape[0],) or not psi.flags.c_contiguous:
            raise ValueError(f"psi must be a contiguous float64 vector of {self.shape[0]}")
        step = (2, p, float(beta), float(alpha), float(inverse_beta), float(z), psi, _NONE, 0)
        return self._product(self._checked(current), step)

    @staticmethod
    def orthogonalize(
        u: NDArray[np.float64], current: NDArray[np.float64], alpha: float
    ) -> tuple[NDArray[np.float64], float]:
        """``(w, ‖w‖)`` with ``w = u − α q`` formed in ``u``."""
        _same_vectors(u, current)
        squares = _loops().lanczos_orthogonalize(u, current, float(alpha))
        if not 1e-280 < squares < 1e280:  # (squares that may have underflowed: dnrm2 scales)
            from scipy.linalg.blas import dnrm2

            return u, float(dnrm2(u))
        return u, math.sqrt(squares)

    @staticmethod
    def normalize(
        w: NDArray[np.float64], inverse_beta: float, row: NDArray[np.float64] | None
    ) -> NDArray[np.float64]:
        """``w · (1/β)`` in place, and copied into ``row`` when given."""
        _same_vectors(w, w if row is None else row)
        _loops().lanczos_normalize(w, float(inverse_beta), _NONE if row is None else row)
        return w

    def _checked(self, vector: NDArray[np.float64]) -> NDArray[np.float64]:
        vector = np.ascontiguousarray(vector, dtype=np.float64)
        if vector.shape != (self.shape[1],):
            raise ValueError(
                f"dimension mismatch: a vector of shape {vector.shape} for a matrix of "
                f"shape {self.shape}"
            )
        return vector

    def _product(self, vector: NDArray[np.float64], step: tuple[Any, ...]) -> NDArray[np.float64]:
        loops = _loops()
        kernel = loops.upper_rows_matvec
        diag, uptr, uind, udat = self._parts
        out = np.empty(self.shape[0])
        if not self._blocks:
            return out
        buffer = self._buffer
        loops.cross_scatter(
            self._cross_rows, self._cross_positions, self._cross_slots, udat, vector, buffer
        )

        def piece(lo: int, safe: int, hi: int, targets: Any, slots: Any) -> None:
            kernel(diag, uptr, uind, udat, vector, out, lo, safe, hi, targets, slots, buffer, step)

        _run_pieces(piece, self._blocks)
        return out


_NONE = np.empty(0)  # an unused array argument of the loops


def _same_vectors(*vectors: NDArray[Any]) -> None:
    """The loops read and write without bounds checks: contiguous float64 of one length."""
    size = vectors[0].shape
    for vector in vectors:
        if vector.dtype != np.float64 or vector.shape != size or not vector.flags.c_contiguous:
            raise ValueError(
                f"the Lanczos vectors must be contiguous float64 of one shape, got "
                f"{[(v.dtype.name, v.shape) for v in vectors]}"
            )
