"""The sparse estimate of a large scene's extreme modes: Lanczos with a residual
certificate, its ARPACK fallback, the Gershgorin bounds, and the candidate modes.

Part of the scene analysis (:mod:`dampstab.particles.analysis`, whose docstring, under
"Large scenes", describes the method and its references).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy.linalg.blas import daxpy, ddot, dnrm2

from dampstab._kernels import _run_pieces, get_num_threads
from dampstab.particles._modes import (
    ZERO_RTOL,
    _norm,
    _unit_scale_exponent,
)

FloatArray = NDArray[np.float64]


#: Lanczos (ARPACK) residual tolerance of the sparse estimate of the largest eigenvalue:
#: ``‖Aψ − θψ‖ ≤ LANCZOS_RTOL · θ``. The Ritz value θ itself is then far more accurate
#: (its error is ≈ ‖r‖²/gap), and the stable step is computed from ``θ + ‖r‖``, an upper
#: value of the eigenvalue θ approximates: a step at most ≈ LANCZOS_RTOL/2 conservative.
#: 1e-10 cost twice the iterations on a cloth (clustered top of the spectrum) for nothing.
#: (Paige's finite-precision bounds for the recurrence without re-orthogonalization are far
#: below this: ~ steps · eps · ‖A‖.)
LANCZOS_RTOL: float = 1e-6


#: Sparse path: accuracy of the lowest eigenvalue, relative to the largest; negative
#: eigenvalues smaller than twice this read as zero (free), larger ones as ill-posed.
LANCZOS_LOW_RTOL: float = 1e-4


#: Memory the Lanczos recurrence may use to store its basis vectors, from which it then
#: assembles the Ritz vector directly; the steps of a longer run beyond it are replayed
#: (a second mat-vec each). The basis is a plain ``np.empty`` array: on Linux and macOS the
#: rows never written are never committed.
LANCZOS_BASIS_BYTES: int = 512 * 2**20


#: The Lanczos mat-vec is split over threads in row blocks of at least this many entries:
#: handing a block to a thread costs ~0.2-0.4 ms here, and below ~2·10⁶ entries a serial
#: mat-vec, cache-resident, is as fast (measured on 2 cores: 0.8·10⁶ entries 0.83×,
#: 1.6·10⁶ 0.99×, 3.2·10⁶ 1.56×, 6.3·10⁶ 1.70×, 12.6·10⁶ 1.53× with two threads).
PARALLEL_MIN_ENTRIES: int = 1 << 20


def _gershgorin(matrix: sp.csr_matrix) -> float:
    """Gershgorin upper bound of a symmetric matrix's largest eigenvalue.

    ``max_i (a_ii + Σ_{j≠i} |a_ij|)``.
    """
    if matrix.shape[0] == 0:
        return 0.0
    diagonal = matrix.diagonal()
    row_abs = np.asarray(abs(matrix).sum(axis=1)).ravel()
    return float(np.max(diagonal + (row_abs - np.abs(diagonal))))


@contextmanager
def _single_blas_thread() -> Iterator[None]:
    """Run the Lanczos with one BLAS thread (through threadpoolctl, when installed).

    Its vector work (the recurrence's BLAS-1 updates; ARPACK's skinny
    ``n × ncv`` re-orthogonalization products, in the fallback) is
    memory-bound, so extra threads gain nothing, and on a loaded machine
    OpenBLAS's spinning threads made ARPACK 4-5× slower than the sparse mat-vec
    (measured on a 150 × 150 cloth: 27 of 30 s inside ``dsaupd``). The controller
    is made once per process: finding the BLAS libraries reads the process's
    memory map, ~1 ms with scipy and numba loaded, the Lanczos's own cost on a
    1000-spring scene.
    """
    controller = _blas_controller()
    if controller is None:  # optional: without it, BLAS keeps its default threads
        yield
        return
    with controller.limit(limits=1, user_api="blas"):
        yield


@functools.cache
def _blas_controller() -> Any:
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return None
    return ThreadpoolController()


def _extreme_eigenpair(
    matrix: sp.csr_matrix, *, largest: bool, top: float | None = None
) -> tuple[float, FloatArray, float, bool]:
    """Largest (or smallest) eigenvalue of a sparse symmetric matrix, its eigenvector,
    the residual norm (Lanczos) and whether that residual certifies it.

    Returns ``(θ, ψ, ‖Aψ − θψ‖, certified)`` with ``‖ψ‖ = 1`` and θ the Rayleigh
    quotient of ψ: some eigenvalue of ``A`` lies in ``[θ − ‖r‖, θ + ‖r‖]`` (for
    symmetric ``A``; Parlett [4]_, Thm 4.5.1), and θ is a lower bound of the largest.
    The largest is resolved to a residual ``‖r‖ ≤ LANCZOS_RTOL · θ``. The smallest is
    the largest of ``λ_top I − A`` (no shift-invert factorization, which would not
    scale to 10⁶ springs), resolved to ``LANCZOS_LOW_RTOL · λ_top``: the
    bottom of a large network's spectrum is a dense cluster near zero, and
    resolving it further costs minutes for no change in any verdict. ``top``
    (for the smallest) is the largest eigenvalue or an upper value of it, if
    already known; else it is computed first.

    The eigenpair comes from :func:`_lanczos_top` (the plain recurrence); should it not
    reach the tolerance (it always has on the spring networks and cloths tried), ARPACK's
    implicitly restarted Lanczos
    (:func:`scipy.sparse.linalg.eigsh`) continues from its best vector, and its
    explicit residual is held to the same tolerance. Should neither certify the pair,
    ``certified`` is False and the residual returned is ``G − θ`` for the Gershgorin
    bound ``G ≥ λ_max`` (:func:`_gershgorin`, of ``λ_top I − A`` for the smallest):
    θ is a Rayleigh quotient, so ``[θ, θ + ‖r‖]`` still holds the extreme eigenvalue,
    now guaranteed rather than certified by a residual.

    Notes
    -----
    Both solvers run on ``2^e A``, scaled exactly (a power of two) to a Gershgorin
    radius ``max_i Σ_j |a_ij|`` in ``[1/2, 1)`` (:func:`_unit_exponent`; ``A`` itself
    when that radius is within ``2^±_SAFE_EXPONENT`` of one), and θ and ``‖r‖`` are
    scaled back: in floating point the scaling commutes with every
    operation (the same digits) except where a value leaves the normal range, which
    at the scene's own scale it did -- at ``‖A‖ ≈ 1e-160`` the tridiagonal
    eigen-solve (:func:`scipy.linalg.eigh_tridiagonal`, ``select="i"``) returned a
    top Ritz value 30 % low, and squared norms underflow below ``‖r‖ ≈ 1e-154``.
    """
    size = matrix.shape[0]
    if size <= 3:
        w, vecs = la.eigh(matrix.toarray())
        i = -1 if largest else 0
        return float(w[i]), vecs[:, i], 0.0, True
    active = _coupled_coordinates(matrix)
    if active is not None:
        # coordinates with an empty row (and column) are exact zero eigenvalues, e.g. the
        # out-of-plane motion of a flat cloth at rest: a third of its coordinates
        value, sub_vector, residual, certified = _extreme_eigenpair(
            _principal_submatrix(matrix, active),
            largest=largest,
            top=top,
        )
        vector = np.zeros(size)
        if (value < 0.0) if largest else (value > 0.0):
            # the empty rows' zero is the extreme eigenvalue, exactly -- unless the block's
            # own interval [value ∓ residual] reaches past zero (uncertified): keep that reach
            reach = value + residual if largest else residual - value
            value, residual = 0.0, (0.0 if certified else max(reach, 0.0))
            vector[np.flatnonzero(np.isin(np.arange(size), active, invert=True))[0]] = 1.0
        else:
            vector[active] = sub_vector
        return value, vector, residual, certified
    exponent = _unit_exponent(matrix)
    if abs(exponent) <= _SAFE_EXPONENT:
        exponent = 0  # of unit order already: the exact scaling would change no digit
    if exponent:
        matrix = _ldexp_entries(matrix, exponent)
        if top is not None:
            top = math.ldexp(top, exponent)
    start = np.random.default_rng(12345).standard_normal(size)
    if largest:
        operator, shift, tol = matrix, 0.0, LANCZOS_RTOL
    else:
        if top is None:
            top, _, _, _ = _extreme_eigenpair(matrix, largest=True)
        # (when the top is exactly zero, a shift of the matrix's own scale: A is not
        # necessarily scaled to unit size, _SAFE_EXPONENT, and an absolute 1 would round
        # a small block's spectrum away in σI − A)
        shift = abs(top) * (1.0 + 1e-3) or _abs_row_sum_max(matrix) or 1.0
        operator = sp.csr_matrix(shift * sp.identity(size, format="csr") - matrix)
        tol = LANCZOS_LOW_RTOL
    # (callers hold _single_blas_thread)
    theta, vector, residual, certified = _lanczos_top(operator, start, tol)
    if not certified:  # not seen on any scene at a representable scale; ARPACK from the best vector
        theta, vector, residual = _arpack_top(operator, vector, tol, largest=largest)
        # the same test as _lanczos_top's, with the Gershgorin radius for ‖T‖ (≥ it)
        floor = ZERO_RTOL * _abs_row_sum_max(operator)
        certified = residual <= tol * max(abs(theta), floor)
    if not certified:
        # θ ≤ λ_max(operator) ≤ G: the interval [θ, G] holds it whatever the residual
        gershgorin = _gershgorin(operator)
        residual = math.nextafter(max(gershgorin - theta, 0.0), math.inf)
    value = theta if largest else float(shift - theta)
    return math.ldexp(value, -exponent), vector, math.ldexp(residual, -exponent), certified


def _abs_row_sum_max(matrix: sp.csr_matrix) -> float:
    """``max_i Σ_j |a_ij|`` (≥ ‖A‖₂, and ≥ every Gershgorin disc's reach)."""
    if matrix.nnz == 0:
        return 0.0
    # each non-empty row's entries run from its start to the next non-empty row's start
    starts = matrix.indptr[:-1][np.diff(matrix.indptr) > 0]
    return float(np.max(np.add.reduceat(np.abs(matrix.data), starts)))


def _unit_exponent(matrix: sp.csr_matrix) -> int:
    """The ``e`` for which ``2^e A`` has ``max_i Σ_j |a_ij|`` in ``[1/2, 1)`` (0 for ``A = 0``).

    Computed without leaving the float range: the largest entry's binary exponent
    first (:func:`math.frexp`), which brings the entries to at most 1 and the row
    sums to at most the row length, then the exponent of those row sums.
    """
    exponent = _entry_exponent(matrix)
    if abs(exponent) <= _SAFE_EXPONENT:  # the row sums cannot overflow: no scaled copy
        exponent = 0
    radius = _abs_row_sum_max(_ldexp_entries(matrix, exponent))
    return exponent - math.frexp(radius)[1] if radius > 0.0 else 0


#: Entries whose largest magnitude is within ``2^±_SAFE_EXPONENT`` of one need no exact
#: rescaling before sums of squares or products: those stay far inside the float range
#: (``2^±512``, summed over fewer than ``2^31`` terms), and what underflows is negligible
#: next to the largest either way -- so the scaled copy (a pass and a matrix-sized
#: allocation) is only made for the extreme scales it exists for (``‖K̃‖τ² ≈ 1e-160``).
_SAFE_EXPONENT: int = 256


def _ldexp_entries(matrix: sp.csr_matrix, exponent: int) -> sp.csr_matrix:
    """``2^exponent · A`` (a copy, or ``A`` itself for 0), exact but for entries that
    become subnormal."""
    if exponent == 0:
        return matrix
    with np.errstate(under="ignore"):  # entries 2^-1022 below the largest: negligible
        data = np.ldexp(matrix.data, exponent)
    return sp.csr_matrix((data, matrix.indices, matrix.indptr), shape=matrix.shape)


def _coupled_coordinates(matrix: sp.csr_matrix) -> NDArray[np.intp] | None:
    """The rows of a structurally symmetric matrix holding entries, if some are empty
    (and there is at least one that is not), else None."""
    counts = np.diff(matrix.indptr)
    active = np.flatnonzero(counts)
    if active.size in (0, matrix.shape[0]):
        return None
    return active


def _principal_submatrix(matrix: sp.csr_matrix, active: NDArray[np.intp]) -> sp.csr_matrix:
    """``A[active][:, active]`` when every other row and column is empty: a relabelling of
    the column indices, O(nnz), in place of two fancy-indexing passes."""
    relabel = np.full(matrix.shape[0], -1, dtype=matrix.indices.dtype)
    relabel[active] = np.arange(active.size, dtype=matrix.indices.dtype)
    indices = relabel[matrix.indices]
    if indices.size and int(indices.min()) < 0:  # an entry in an empty row's column
        return sp.csr_matrix(matrix[active][:, active])
    indptr = np.concatenate([matrix.indptr[:1], matrix.indptr[active + 1]])
    return sp.csr_matrix((matrix.data, indices, indptr), shape=(active.size, active.size))


#: Lanczos steps between two convergence tests of :func:`_lanczos_top` (each test is a
#: tridiagonal eigen-solve, O(steps)): at most this many mat-vecs beyond convergence.
_LANCZOS_TEST_EVERY = 8


#: The first pass of :func:`_lanczos_top` stops at this fraction of the tolerance, so that
#: the explicit residual of the assembled vector (a little above the recurrence's estimate:
#: rounding, truncation of the second pass) still meets it.
_LANCZOS_MARGIN = 0.7


def _lanczos_top(
    matrix: sp.csr_matrix, start: FloatArray, tol: float, *, max_restarts: int = 2
) -> tuple[float, FloatArray, float, bool]:
    """Largest eigenpair of a symmetric matrix by the plain Lanczos recurrence.

    Returns ``(θ, ψ, ‖Aψ − θψ‖, converged)``: ψ of unit norm, θ its Rayleigh
    quotient, the residual from an explicit mat-vec, and whether
    ``‖r‖ ≤ tol · max(|θ|, ZERO_RTOL · ‖T‖)`` -- relative to θ, except for a top
    eigenvalue that is zero to ``ZERO_RTOL`` of the spectrum's scale (and reads as
    exactly zero), which no relative residual could resolve.

    Notes
    -----
    The three-term recurrence ``β_{j+1} q_{j+1} = A q_j − α_j q_j − β_j q_{j−1}``
    builds the tridiagonal ``T_k``; its top eigenpair ``(θ, z)`` is the Ritz pair,
    whose residual is ``|β_{k+1} z_k|`` [3]_. No re-orthogonalization is done: in
    floating point the basis loses orthogonality only as a Ritz vector converges,
    and the Ritz value stays accurate (Paige [5]_) -- the run stops at the first
    convergence. The Ritz vector ``ψ = Σ z_j q_j`` is assembled from the basis
    vectors ``q_j``, which the recurrence stores while they fit
    ``LANCZOS_BASIS_BYTES`` (a random network's 80 steps at 10⁶ springs); for a
    longer run (a large cloth's ≈ 1000 steps) the rest of ψ comes from a second pass
    that replays the recurrence from the last two stored vectors with the stored
    ``α_j, β_j`` (the same floating-point operations, so the same ``q_j``), up to
    the last ``q_j`` whose coefficients still matter. The explicit residual of ψ
    then decides; should it miss the tolerance, the recurrence restarts from ψ.
    Each step's vector work is the operator's (``lanczos_product``,
    ``orthogonalize``, ``normalize``; ``replay_product`` in the second pass): BLAS-1
    calls around scipy's product (:class:`_RowSplit`).

    Why not ARPACK (:func:`scipy.sparse.linalg.eigsh`): its implicit restarts keep
    a basis of ``ncv`` vectors and re-orthogonalize against it, which on a 10⁶-spring
    cloth costs 5× the mat-vec per step (the basis is streamed from memory twice) and,
    with the small ``ncv`` that keeps that affordable, 2.5× the steps when the top of
    the spectrum is clustered: 2461 mat-vecs and 312 s inside ARPACK, against two passes
    of ≈ 1000 mat-vecs and ≈ 20 s here. The benchmark figure "cloth analysis: plain Lanczos
    vs ARPACK" (``benchmarks/bench_scene.py``: a fresh ``Scene.stable_step`` with ARPACK in
    place of this recurrence, over the same call) reads 1.5-1.6× at 10⁴ springs and
    3.0-3.1× at 10⁵; on random networks, whose stiffest modes are localized, 1.05-1.3×.
    """
    size = matrix.shape[0]
    steps_cap = max(2000, 20 * math.isqrt(size))
    vector = np.array(start, dtype=float)
    theta = residual = math.nan
    matrix = _lanczos_operator(matrix)
    for _ in range(max_restarts + 1):
        vector /= _norm(vector)
        # np.empty of this size is an anonymous mapping: untouched rows are never committed
        basis = np.empty((min(steps_cap, LANCZOS_BASIS_BYTES // (8 * size)), size))
        alphas, betas, ritz, z, floor, stored = _lanczos_first_pass(
            matrix, vector, tol, steps_cap, basis
        )
        residual_tol = tol * max(abs(ritz), floor)
        used = _ritz_terms(alphas, betas, z, residual_tol)
        vector = _lanczos_ritz_vector(matrix, basis[:stored], vector, alphas, betas, z[:used])
        del basis
        vector /= _norm(vector)
        image = matrix @ vector
        theta = float(vector @ image)
        residual = _norm(image - theta * vector)
        if residual <= tol * max(abs(theta), floor):
            return theta, vector, residual, True
    return theta, vector, residual, False


def _lanczos_first_pass(
    matrix: _RowSplit,
    start: FloatArray,
    tol: float,
    steps_cap: int,
    basis: FloatArray,
) -> tuple[FloatArray, FloatArray, float, FloatArray, float, int]:
    """The recurrence from the unit vector ``start`` until the top Ritz pair's residual
    estimate ``|β_{k+1} z_k|`` is below ``_LANCZOS_MARGIN · tol · max(|θ|, floor)`` (or
    an invariant subspace is found, or ``steps_cap`` steps): ``(α, β, θ, z, floor,
    stored)``, ``β[j]`` coupling steps ``j`` and ``j + 1``, ``floor = ZERO_RTOL · ‖T‖_∞``,
    and ``q_j`` written to ``basis[j]`` for the first ``stored = min(k, len(basis))``.
    The vector work is the operator's (``lanczos_product``, ``orthogonalize``,
    ``normalize``), which its ``replay_product`` repeats bit for bit."""
    alphas = np.empty(steps_cap)
    betas = np.empty(steps_cap)
    previous = np.zeros_like(start)
    current = start.copy()
    rows = basis.shape[0]
    if rows:
        basis[0] = current
    beta = 0.0
    norm_t = 0.0  # ‖T‖_∞, the scale of an exact breakdown β ≈ 0
    theta, z = math.nan, np.ones(1)
    for step in range(steps_cap):
        work, alpha = matrix.lanczos_product(current, previous, beta)
        work, beta_next = matrix.orthogonalize(work, current, alpha)
        alphas[step], betas[step] = alpha, beta_next
        norm_t = max(norm_t, abs(alpha) + beta + beta_next)
        count = step + 1
        breakdown = beta_next <= 1e-14 * norm_t  # an invariant subspace: the Ritz values are exact
        if breakdown or count % _LANCZOS_TEST_EVERY == 0 or count == steps_cap:
            if count == 1:
                values, vectors = np.array([alpha]), np.ones((1, 1))
            else:
                values, vectors = la.eigh_tridiagonal(
                    alphas[:count], betas[: count - 1], select="i", select_range=(step, step)
                )
            theta, z = float(values[0]), vectors[:, 0]
            allowed = _LANCZOS_MARGIN * tol * max(abs(theta), ZERO_RTOL * norm_t)
            if breakdown or abs(beta_next * z[-1]) <= allowed:
                floor = ZERO_RTOL * norm_t
                return alphas[:count], betas[:count], theta, z, floor, min(count, rows)
        work = matrix.normalize(work, 1.0 / beta_next, basis[count] if count < rows else None)
        previous, current, beta = current, work, beta_next
    return alphas, betas, theta, z, ZERO_RTOL * norm_t, min(steps_cap, rows)


def _ritz_terms(alphas: FloatArray, betas: FloatArray, z: FloatArray, residual_tol: float) -> int:
    """How many leading terms of ``ψ = Σ_j z_j q_j`` matter.

    The coefficients of a converged top Ritz vector are concentrated in the first
    steps (the later ``q_j`` are nearly orthogonal to it); the sum stops once the
    remaining ones hold less than ``0.1 · residual_tol / ‖T‖`` of the norm, which moves
    the residual by at most about a tenth of the tolerance.
    """
    count = z.size
    scale = float(np.max(np.abs(alphas[:count]))) + 2.0 * float(np.max(betas[:count]))
    tail = np.sqrt(np.cumsum((z * z)[::-1])[::-1])  # tail[j] = ‖z[j:]‖
    negligible = np.flatnonzero(tail <= 0.1 * residual_tol / max(scale, 1e-300))
    return int(negligible[0]) if negligible.size else count


def _lanczos_ritz_vector(
    matrix: _RowSplit,
    basis: FloatArray,
    start: FloatArray,
    alphas: FloatArray,
    betas: FloatArray,
    z: FloatArray,
) -> FloatArray:
    """``Σ_j z_j q_j`` over ``j < len(z)``: the stored ``q_j`` from ``basis`` (its rows are
    the first ``q_j``), the others by replaying the recurrence with the stored
    coefficients -- from the last two stored vectors, or from ``q_0 = start``."""
    count, head = z.size, min(basis.shape[0], z.size)
    vector = z[:head] @ basis[:head] if head else z[0] * start
    if head == count:
        return vector
    if head:  # resume at step head − 1: q_{head−1} and q_{head−2} are stored
        first, current = head - 1, basis[head - 1]
        previous = basis[head - 2] if head >= 2 else np.zeros_like(start)
    else:
        first, current, previous = 0, start, np.zeros_like(start)
    vector = np.ascontiguousarray(vector)
    for step in range(first, count - 1):
        beta = betas[step - 1] if step else 0.0
        work = matrix.replay_product(
            current, previous, beta, alphas[step], 1.0 / betas[step], z[step + 1], vector
        )
        previous, current = current, work
    return vector


def _split_pieces(nnz: int) -> int:
    """Row blocks for a mat-vec with ``nnz`` entries: one per thread of
    :func:`dampstab.get_num_threads`, each of at least ``PARALLEL_MIN_ENTRIES`` entries,
    and a single block below ``2 · PARALLEL_MIN_ENTRIES``."""
    # (the thread setting is consulted only when a split is possible, as by the kernels)
    if nnz < 2 * PARALLEL_MIN_ENTRIES:
        return 1
    return max(1, min(get_num_threads(), nnz // PARALLEL_MIN_ENTRIES))


def _lanczos_operator(matrix: sp.csr_matrix) -> _RowSplit:
    """The mat-vec of :func:`_lanczos_top` for the symmetric ``matrix``: scipy's CSR
    product split by rows (:class:`_RowSplit`), the same bits whatever the number of
    threads; one object serves the whole recurrence, so every mat-vec of a run (the first
    pass, the replay, the explicit residual) is the same sequence of operations."""
    return _RowSplit(matrix)


class _RowSplit:
    """A CSR matrix whose mat-vec is split by rows over threads.

    scipy's sparse mat-vec releases the GIL, and a large one is memory-bound: on two
    cores two row blocks take 0.6× the time of one (a 10⁶-spring network's 8·10⁶
    entries: 12.6 → 7.7 ms), while a small one, cache-resident, is faster serial. The
    blocks are views of the matrix (no copy), cut at equal numbers of entries, at least
    ``PARALLEL_MIN_ENTRIES`` each, one per thread of :func:`dampstab.get_num_threads`;
    each writes its own rows of the product, so the result is the serial one, bit for bit.
    """

    def __init__(self, matrix: sp.csr_matrix) -> None:
        self.shape = matrix.shape
        self._matrix = matrix
        rows, nnz = matrix.shape[0], matrix.nnz
        pieces = _split_pieces(nnz)
        self._blocks: list[tuple[int, int, sp.csr_matrix]] = []
        if pieces == 1:
            return  # (the serial product)
        cuts = np.searchsorted(matrix.indptr, nnz * np.arange(1, pieces) // pieces)
        bounds = np.unique(np.concatenate([[0], cuts, [rows]]))
        for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
            first, last = int(matrix.indptr[lo]), int(matrix.indptr[hi])
            block = sp.csr_matrix(
                (
                    matrix.data[first:last],
                    matrix.indices[first:last],
                    matrix.indptr[lo : hi + 1] - first,
                ),
                shape=(hi - lo, matrix.shape[1]),
                copy=False,
            )
            self._blocks.append((lo, hi, block))

    def __matmul__(self, vector: FloatArray) -> FloatArray:
        if len(self._blocks) <= 1:
            return self._matrix @ vector
        out = np.empty(self.shape[0])

        def piece(lo: int, hi: int, block: sp.csr_matrix) -> None:
            out[lo:hi] = block @ vector

        _run_pieces(piece, self._blocks)
        return out

    # the Lanczos recurrence's vector work
    def lanczos_product(
        self, current: FloatArray, previous: FloatArray, beta: float
    ) -> tuple[FloatArray, float]:
        """``(u, α)``: ``u = A q − β p`` and ``α = qᵀu`` (BLAS)."""
        work = self @ current
        if beta:  # (β = 0 only at the first step: a zero β' later ends the run as a breakdown)
            work = daxpy(previous, work, a=-beta)
        return work, float(ddot(current, work))

    @staticmethod
    def orthogonalize(u: FloatArray, current: FloatArray, alpha: float) -> tuple[FloatArray, float]:
        """``(w, ‖w‖)`` with ``w = u − α q`` (BLAS, in place)."""
        work = daxpy(current, u, a=-alpha)
        return work, float(dnrm2(work))

    @staticmethod
    def normalize(w: FloatArray, inverse_beta: float, row: FloatArray | None) -> FloatArray:
        """``w · (1/β)`` in place, and copied into ``row`` when given."""
        w *= inverse_beta
        if row is not None:
            row[:] = w
        return w

    def replay_product(
        self,
        current: FloatArray,
        previous: FloatArray,
        beta: float,
        alpha: float,
        inverse_beta: float,
        z: float,
        psi: FloatArray,
    ) -> FloatArray:
        """The next Lanczos vector from the stored ``α``, ``β`` (as the first pass forms it,
        bit for bit), and ``ψ += z w`` in place."""
        work = self @ current
        if beta:
            work = daxpy(previous, work, a=-beta)
        work = daxpy(current, work, a=-alpha)
        work *= inverse_beta
        accumulated = daxpy(work, psi, a=z)  # (in place for a contiguous float64 ψ)
        if accumulated is not psi:  # pragma: no cover - scipy copies only other layouts
            psi[:] = accumulated
        return work


def _arpack_top(
    matrix: sp.csr_matrix, start: FloatArray, tol: float, *, largest: bool
) -> tuple[float, FloatArray, float]:
    """ARPACK's largest eigenpair from ``start``, with the explicit residual.

    Should ARPACK return no vector at all (no convergence, or an error), the pair is
    ``start``'s Rayleigh quotient: still a lower bound of the largest eigenvalue, with
    its residual, which the caller checks against its tolerance like any other.
    """
    size = matrix.shape[0]
    vector = start
    try:
        _, vecs = spla.eigsh(
            matrix,
            k=1,
            which="LA",
            v0=start,
            tol=tol,
            ncv=min(size - 1, 20 if largest else 64),
            maxiter=max(1000, size),
        )
        vector = vecs[:, 0]
    except spla.ArpackNoConvergence as exc:
        if exc.eigenvectors.size:
            vector = exc.eigenvectors[:, 0]
    except spla.ArpackError:
        pass
    vector = np.real(vector) / _norm(np.real(vector))
    image = matrix @ vector
    theta = float(vector @ image)
    return theta, vector, _norm(image - theta * vector)


def _entry_exponent(matrix: sp.csr_matrix) -> int:
    """The ``e`` for which ``2^e A`` has its largest entry in ``[1/2, 1)`` (0 for ``A = 0``)."""
    return _unit_scale_exponent(matrix.data)
