"""Modes of a dense linearized scene: the modal basis, the quadratic eigenproblem, and the
pairing of its roots into modes by invariant subspace.

Part of the scene analysis (:mod:`dampstab.particles.analysis`, whose docstring describes
the method); everything here works on dense mass-scaled matrices ``K̃τ²``, ``C̃τ`` in an
exact time unit ``τ``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError
from dampstab.particles import _whole_system
from dampstab.particles._whole_system import StepContext

FloatArray = NDArray[np.float64]

#: Eigenvalues below this fraction of the spectrum's scale are exact zeros (rigid modes).
ZERO_RTOL: float = 1e-10
#: Stored entries per block of the blocked passes over a matrix's entries (temporaries in
#: cache): the mass scaling, the proportional-damping difference.
_SCALE_BLOCK = 1 << 16


@dataclass(frozen=True, eq=False)
class _Modes:
    a_x: FloatArray
    a_v: FloatArray
    shapes: NDArray[Any]  # (n_free, m) mass-normalized coordinates, possibly complex
    modal: bool | None
    eigenvalues: NDArray[np.complex128]
    omega_max: float
    omega_max_bound: float | None
    complete: bool
    method: str
    #: upper values of λ_max(K̃) and λ_max(C̃) (sparse path; 0 where not computed)
    stiffness_max: float = 0.0
    damping_max: float = 0.0
    #: the mode (index into a_x) of each eigenvalue (dense quadratic path)
    eigenvalue_modes: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))

    def rescaled(self, tau: float) -> _Modes:
        """The modes in seconds, from modes computed in time units of ``tau`` (a power of 2).

        Raises
        ------
        InvalidParameterError
            If a mode's ``a_x`` or ``a_v`` leaves the float range in seconds: a scene whose
            damping rates are within a factor ~1e154 of the float range pairs two of its
            fastest roots into one mode (``a_x = −λ₁λ₂``), which cannot be represented.
        """
        with np.errstate(over="ignore"):
            a_x = (self.a_x / tau) / tau  # τ² alone may underflow
            a_v = self.a_v / tau
        if not (np.isfinite(a_x).all() and np.isfinite(a_v).all()):
            raise InvalidParameterError(
                "a mode's stiffness or damping per unit mass (a_x = -lambda1*lambda2, "
                "a_v = lambda1 + lambda2) overflows the float range: the scene's rates are too "
                f"large (fastest rate {1.0 / tau:.3g} 1/s)"
            )
        return replace(
            self,
            a_x=a_x,
            a_v=a_v,
            eigenvalues=self.eigenvalues / tau,
            omega_max=self.omega_max / tau,
            omega_max_bound=None if self.omega_max_bound is None else self.omega_max_bound / tau,
            stiffness_max=(self.stiffness_max / tau) / tau,
            damping_max=self.damping_max / tau,
        )

    @classmethod
    def empty(cls) -> _Modes:
        return cls(
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, 0)),
            True,
            np.zeros(0, complex),
            0.0,
            None,
            True,
            "dense-modal",
        )


def _abs_max(matrix: sp.csr_matrix) -> float:
    """``max |a_ij|`` over the stored entries (0 if none; inf or NaN if one is not finite)."""
    return _largest_magnitude(matrix.data)


def _largest_magnitude(values: NDArray[Any]) -> float:
    """``max |values|`` (0 if empty; inf or NaN if one is not finite). For floats from the
    largest and the smallest value, two reductions: no temporary ``|values|`` (64 MB of
    fresh memory per call at 10⁶ springs). Integers (whose −min and |min| can wrap) and
    booleans are taken as floats; complex values by their moduli."""
    if not values.size:
        return 0.0
    if values.dtype.kind == "f":
        return float(np.maximum(np.max(values), -np.min(values)))
    values = values if values.dtype.kind == "c" else values.astype(np.float64)
    return float(np.max(np.abs(values)))


def _relative_norm(a: FloatArray, b: FloatArray, scale: float) -> float:
    return _norm((a - b).ravel()) / scale if scale > 0 else 0.0


def _snap(values: FloatArray, rtol: float) -> FloatArray:
    scale = float(np.max(np.abs(values))) if values.size else 0.0
    out = values.copy()
    out[np.abs(out) <= rtol * scale] = 0.0
    return out


def _is_modal(
    stiffness: FloatArray,
    damping: FloatArray,
    rtol: float,
    *,
    products: tuple[sp.csr_matrix, sp.csr_matrix] | None = None,
) -> bool:
    """Caughey and O'Kelly's test: both symmetric and commuting, to ``rtol``.

    ``products`` are the same matrices in sparse form, for the commutator's products
    (O(nnz·n) in place of O(n³): on a 1000-coordinate cloth most of the dense analysis).
    """
    # (norms that do not underflow: the slower of the two rates may be ~1e-150 in the unit τ)
    k_norm = _norm(stiffness.ravel())
    c_norm = _norm(damping.ravel())
    if (
        _relative_norm(stiffness, stiffness.T, k_norm) > rtol
        or _relative_norm(damping, damping.T, c_norm) > rtol
    ):
        return False
    if k_norm == 0 or c_norm == 0:
        return True
    if products is not None:
        k_sparse, c_sparse = products
        commutator = (k_sparse @ c_sparse - c_sparse @ k_sparse).toarray()
    else:
        commutator = stiffness @ damping - damping @ stiffness
    return (_norm(commutator.ravel()) / k_norm) / c_norm <= rtol


def _dense_context(
    stiffness: FloatArray, damping: FloatArray, tau: float, modal_rtol: float, zero_rtol: float
) -> StepContext:
    """The whole-system facts of a dense non-modal scene (``K̃τ²``, ``C̃τ`` given)."""
    symmetric = (
        _relative_norm(stiffness, stiffness.T, _norm(stiffness.ravel())) <= modal_rtol
        and _relative_norm(damping, damping.T, _norm(damping.ravel())) <= modal_rtol
    )
    eig_k = la.eigvalsh(0.5 * (stiffness + stiffness.T))
    eig_c = la.eigvalsh(0.5 * (damping + damping.T))
    scale_k = float(np.max(np.abs(eig_k)))
    scale_c = float(np.max(np.abs(eig_c)))
    # eigvalsh is accurate to ~n·eps·‖A‖ absolute: the upper values carry that margin, and
    # eigenvalues within zero_rtol of zero are rigid directions (round-off), not negative
    passive = bool(
        symmetric and eig_k[0] >= -zero_rtol * scale_k and eig_c[0] >= -zero_rtol * scale_c
    )
    margin = 1.0 + 1e-12 * stiffness.shape[0]
    dense = stiffness.shape[0] <= _whole_system.WHOLE_SYSTEM_LIMIT
    enclosure = (
        _whole_system.enclosure_of(
            0.5 * (stiffness + stiffness.T),
            0.5 * (damping + damping.T),
            max(float(eig_k[-1]), 0.0) * margin,
            max(float(eig_c[-1]), 0.0) * margin,
        ).scaled(1.0 / tau)
        if passive
        else None
    )
    return StepContext(
        decoupled=False,
        complete=True,
        enclosure=enclosure,
        a_x=-stiffness if dense else None,
        a_v=-damping if dense else None,
        tau=tau,
    )


def _omega_max(sym_k: FloatArray, zero_rtol: float) -> float:
    omega2_all = la.eigvalsh(sym_k)
    omega2_scale = float(np.max(np.abs(omega2_all))) if omega2_all.size else 0.0
    top = float(omega2_all[-1]) if omega2_all.size else 0.0
    return math.sqrt(top) if top > zero_rtol * omega2_scale else 0.0


def _dense_modal_modes(
    stiffness: FloatArray,
    damping: FloatArray,
    zero_rtol: float,
    *,
    products: tuple[sp.csr_matrix, sp.csr_matrix] | None = None,
    exponents: tuple[int, int] = (0, 0),
) -> _Modes:
    """The modes of a modal scene: one basis diagonalizes ``K̃`` and ``C̃``.

    ``stiffness`` and ``damping`` are ``2^e_K K̃`` and ``2^e_C C̃`` for ``exponents =
    (e_K, e_C)``: each scaled by its own power of two (exact) to entries of order one, so
    that neither is subnormal however far apart the two rates are (c = 1e160 with k = 1:
    in one common time unit ``K̃τ²`` would be ~1e-320 and lose its digits). The modes are
    returned in seconds.
    """
    sym_k = 0.5 * (stiffness + stiffness.T)
    shapes = _simultaneous_basis(sym_k, 0.5 * (damping + damping.T))
    k_op, c_op = products if products is not None else (sym_k, damping)
    # (K̃ itself, symmetric to rounding: the modal test passed)
    omega2 = np.einsum("ij,ij->j", shapes, np.asarray(k_op @ shapes))
    rates = np.einsum("ij,ij->j", shapes, np.asarray(c_op @ shapes))
    omega2 = np.ldexp(_snap(omega2, zero_rtol), -exponents[0])
    rates = np.ldexp(_snap(rates, zero_rtol), -exponents[1])
    # the Rayleigh quotients of exact eigenvectors: ω_max without a second eigen-solve
    top = float(omega2.max()) if omega2.size else 0.0
    omega_max = math.sqrt(top) if top > 0 else 0.0
    order = np.argsort(omega2, kind="stable")
    return _Modes(
        0.0 - omega2[order],
        0.0 - rates[order],
        shapes[:, order],
        True,
        np.zeros(0, complex),
        omega_max,
        None,
        True,
        "dense-modal",
    )


def _dense_quadratic_modes(stiffness: FloatArray, damping: FloatArray, zero_rtol: float) -> _Modes:
    """Modes of a non-modal scene from the quadratic eigenvalue problem.

    Rigid-body motions are in the null space of both ``K̃`` and ``C̃``; there the
    QEP has defective double roots at zero that LAPACK returns split by
    ``√eps·‖A‖`` -- large enough to read as ill-posed or over-damped. They are
    deflated first: the right singular vectors of ``[K̃/‖K̃‖; C̃/‖C̃‖]`` with
    singular values ``≤ zero_rtol`` span the common null space ``Z`` (free
    modes), and the QEP is solved on its orthogonal complement ``Q``. In the
    basis ``[Q, Z]`` both matrices are block lower-triangular, so the
    eigenvalues are exactly those of the ``Q`` block and the zeros of ``Z``.
    """
    omega_max = _omega_max(0.5 * (stiffness + stiffness.T), zero_rtol)
    size = stiffness.shape[0]
    k_norm = _norm(stiffness.ravel()) or 1.0
    c_norm = _norm(damping.ravel()) or 1.0
    _, sigma, vt = la.svd(np.vstack([stiffness / k_norm, damping / c_norm]))
    rank = int(np.count_nonzero(sigma > zero_rtol * sigma[0])) if sigma.size and sigma[0] > 0 else 0
    basis, null = vt[:rank].T, vt[rank:].T
    reduced_k = basis.T @ stiffness @ basis
    reduced_c = basis.T @ damping @ basis
    companion = np.block([[np.zeros((rank, rank)), np.eye(rank)], [-reduced_k, -reduced_c]])
    lam, vectors = la.eig(companion)
    lam_scale = float(np.max(np.abs(lam))) if lam.size else 0.0
    # simple zero roots (zero stiffness, non-zero damping) come back as ±eps·scale
    lam = np.where(np.abs(lam) <= zero_rtol * lam_scale, 0.0, lam)
    a_x, a_v, shapes, mode_of = _pair_eigenvalues(lam, basis @ vectors[:rank], lam_scale)
    a_x = np.where(np.abs(a_x) <= zero_rtol * lam_scale**2, 0.0, a_x)
    a_v = np.where(np.abs(a_v) <= zero_rtol * lam_scale, 0.0, a_v)
    free = size - rank
    a_x = np.concatenate([a_x, np.zeros(free)])
    a_v = np.concatenate([a_v, np.zeros(free)])
    shapes = np.concatenate([shapes, null.astype(complex)], axis=1)
    lam = np.concatenate([lam, np.zeros(2 * free, dtype=complex)])
    pairs = a_x.size - free
    mode_of = np.concatenate([mode_of, np.repeat(np.arange(pairs, pairs + free), 2)])
    order = np.argsort(-a_x, kind="stable")
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    sort_lam = np.lexsort((lam.imag, lam.real))
    return _Modes(
        a_x[order],
        a_v[order],
        shapes[:, order],
        False,
        lam[sort_lam],
        omega_max,
        None,
        True,
        "dense-qep",
        eigenvalue_modes=position[mode_of[sort_lam]],
    )


def _simultaneous_basis(stiffness: FloatArray, damping: FloatArray) -> FloatArray:
    """An orthonormal basis diagonalizing two commuting symmetric matrices.

    One symmetric eigen-solve: the eigenvectors of ``K̃ + α C̃`` for an irrational-looking
    ``α`` (scaled to the norms) diagonalize both, the degenerate subspaces of ``K̃`` split
    by ``C̃``; an accidental degeneracy of ``K̃ + αC̃`` that does not diagonalize ``C̃`` (never
    seen) is retried with a second ``α``, then with the eigenvectors of ``K̃`` themselves.
    (Three decompositions before -- ``eigvalsh(K̃)`` for ω_max, ``eigh(K̃)``, then
    ``eigh(K̃ + αC̃)`` whenever ``K̃`` was degenerate, as a cloth's is: 3× the time.)
    """
    c_norm = _norm(damping.ravel())
    if c_norm == 0:
        return la.eigh(stiffness)[1]
    k_norm = _norm(stiffness.ravel()) or 1.0
    for golden in (0.6180339887498949, 0.4142135623730951):
        basis = la.eigh(stiffness + (golden * k_norm / c_norm) * damping)[1]
        projected = basis.T @ damping @ basis
        off = projected - np.diag(np.diag(projected))
        if _norm(off.ravel()) <= 1e-10 * c_norm:
            return basis
    return la.eigh(stiffness)[1]


#: Quadratic eigenvalues closer than this (relative to the largest) are one cluster: LAPACK
#: splits a defective double root (a critically damped mode) by ~√eps, and returns a
#: repeated root of identical coordinates within a few ulps.
CLUSTER_RTOL: float = 1e-7


#: Two eigenvectors of one cluster are the two roots of one defective (critically damped)
#: mode when ``|cos| ≥ 1 − PARALLEL_TOL``: a defective split leaves them ~√eps apart,
#: while the eigenvectors of a repeated semisimple root are independent.
PARALLEL_TOL: float = 1e-6


def _pair_eigenvalues(
    lam: NDArray[np.complex128], vectors: NDArray[np.complex128], scale: float
) -> tuple[FloatArray, FloatArray, NDArray[Any], NDArray[np.intp]]:
    """Group quadratic eigenvalues into modes ``(a_x, a_v) = (−λ₁λ₂, λ₁ + λ₂)``.

    Returns ``a_x``, ``a_v``, the modes' shapes and, for each eigenvalue, the index of
    its mode. A complex-conjugate pair is one mode. Real roots are grouped into clusters
    of equal value (:data:`CLUSTER_RTOL`; a near-real pair, ``|Im λ|`` below it, counts
    as two real roots); within a cluster, two nearly parallel eigenvectors
    (:data:`PARALLEL_TOL`) are a defective double root, one critically damped mode
    ``(−λ̄², 2λ̄)``; the rest are paired across clusters by their invariant subspaces:
    the two clusters whose eigenvector spans are closest (largest principal cosine) give
    as many modes as they share directions (principal cosines ≥ 1/2). So the pairing
    never depends on which basis LAPACK returned for a repeated root, and identical
    coordinates get identical modes.
    """
    tol = CLUSTER_RTOL * scale
    count = lam.size
    mode_of = np.full(count, -1, dtype=np.intp)
    modes_x: list[float] = []
    modes_v: list[float] = []
    modes_shape: list[NDArray[Any]] = []

    def add_mode(members: tuple[int, ...], a_x: float, a_v: float, shape: NDArray[Any]) -> None:
        mode_of[list(members)] = len(modes_x)
        modes_x.append(a_x)
        modes_v.append(a_v)
        modes_shape.append(shape)

    is_complex = np.abs(lam.imag) > tol
    lower = set(np.flatnonzero(is_complex & (lam.imag < 0)).tolist())
    for i in np.flatnonzero(is_complex & (lam.imag > 0)):
        # LAPACK returns a real matrix's conjugate pairs side by side; else the nearest
        j = (
            i + 1
            if i + 1 in lower and lam[i + 1] == np.conj(lam[i])
            else min(lower, key=lambda c: abs(lam[c] - np.conj(lam[i])))
        )
        lower.discard(j)
        add_mode((int(i), int(j)), -(abs(lam[i]) ** 2), 2.0 * lam[i].real, vectors[:, i])

    real_idx = np.flatnonzero(~is_complex)
    values = lam[real_idx].real
    vec = vectors[:, real_idx]
    norms = np.linalg.norm(vec, axis=0)
    vec = vec / np.where(norms > 0, norms, 1.0)
    order = np.argsort(values, kind="stable")
    breaks = np.flatnonzero(np.diff(values[order]) > tol) + 1
    clusters = np.split(order, breaks) if order.size else []

    # defective double roots inside a cluster: nearly parallel eigenvectors
    remaining: list[NDArray[np.intp]] = []
    for members in clusters:
        left = list(members)
        if len(left) >= 2:
            cos = np.abs(vec[:, left].conj().T @ vec[:, left])
            np.fill_diagonal(cos, 0.0)
            while len(left) >= 2:
                a, b = np.unravel_index(int(np.argmax(cos)), cos.shape)
                if cos[a, b] < 1.0 - PARALLEL_TOL:
                    break
                ia, ib = left[a], left[b]
                mean = _critical_root(0.5 * (values[ia] + values[ib]))
                add_mode(
                    (int(real_idx[ia]), int(real_idx[ib])), -(mean * mean), 2.0 * mean, vec[:, ia]
                )
                keep = [t for t in range(len(left)) if t not in (a, b)]
                left = [left[t] for t in keep]
                cos = cos[np.ix_(keep, keep)]
        if left:
            remaining.append(np.asarray(left, dtype=np.intp))

    # semisimple roots: pair clusters by their invariant subspaces (principal angles)
    bases = [_orthonormal(vec[:, c]) for c in remaining]
    while sum(c.size for c in remaining) >= 2:
        alive = [t for t, c in enumerate(remaining) if c.size]
        if len(alive) == 1:  # one cluster left (never seen): its roots pair among themselves
            (t,) = alive
            c = remaining[t]
            for a, b in zip(c[0::2], c[1::2], strict=False):
                add_mode(
                    (int(real_idx[a]), int(real_idx[b])),
                    -values[a] * values[b],
                    values[a] + values[b],
                    vec[:, a],
                )
            remaining[t] = c[:0]
            continue
        # cluster similarity for choosing partners: the largest |cos| between their basis
        # vectors (for single roots, the eigenvectors' |cos|); one Gram matrix per round
        columns = np.concatenate([bases[t] for t in alive], axis=1)
        starts = np.cumsum([0] + [bases[t].shape[1] for t in alive[:-1]])
        gram = np.abs(columns.conj().T @ columns)
        similarity = np.maximum.reduceat(np.maximum.reduceat(gram, starts, axis=0), starts, axis=1)
        np.fill_diagonal(similarity, -1.0)
        best = np.argmax(similarity, axis=1)
        taken: set[int] = set()
        pairs = [(p, int(best[p])) for p in range(len(alive)) if best[best[p]] == p and p < best[p]]
        if not pairs:  # ties can hide every mutual best: take the global best
            p, q = np.unravel_index(int(np.argmax(similarity)), similarity.shape)
            pairs = [(int(p), int(q))]
        for p, q in pairs:
            if p in taken or q in taken:
                continue
            taken.update((p, q))
            a, b = alive[p], alive[q]
            u, sigma, wh = np.linalg.svd(bases[a].conj().T @ bases[b])
            shared = max(1, int(np.count_nonzero(sigma >= 0.5)))
            shared = min(shared, remaining[a].size, remaining[b].size)
            value_a = float(np.mean(values[remaining[a]]))
            value_b = float(np.mean(values[remaining[b]]))
            directions = bases[a] @ u[:, :shared]
            for t in range(shared):
                add_mode(
                    (int(real_idx[remaining[a][t]]), int(real_idx[remaining[b][t]])),
                    -value_a * value_b,
                    value_a + value_b,
                    directions[:, t],
                )
            remaining[a], remaining[b] = remaining[a][shared:], remaining[b][shared:]
            bases[a] = bases[a] @ u[:, shared:]
            bases[b] = bases[b] @ wh.conj().T[:, shared:]

    shapes = (
        np.column_stack(modes_shape).astype(complex)
        if modes_shape
        else np.zeros((vectors.shape[0], 0), dtype=complex)
    )
    return np.asarray(modes_x, dtype=float), np.asarray(modes_v, dtype=float), shapes, mode_of


def _critical_root(value: float) -> float:
    """``value`` rounded to 26 significant bits, so that ``value²`` is exact: the mode
    ``(−λ̄², 2λ̄)`` of a defective double root then has a discriminant of exactly zero
    (critically damped). The root is known to ~√eps only, far coarser than 2⁻²⁶."""
    if value == 0.0 or not math.isfinite(value):
        return value
    mantissa, exponent = math.frexp(value)
    return math.ldexp(round(mantissa * 2.0**26) / 2.0**26, exponent)


def _orthonormal(columns: NDArray[Any]) -> NDArray[Any]:
    """An orthonormal basis of the span of ``columns`` (as many columns as given)."""
    q, _ = np.linalg.qr(columns)
    return q


def _norm(vector: FloatArray) -> float:
    """The 2-norm of a finite vector, without the underflow (or overflow) of its squares.

    :func:`numpy.linalg.norm` sums the squares as they are: a residual with entries
    ≈ 1e-160 reads 0. Here the vector is scaled by a power of two (exact) to a largest
    entry in ``[1/2, 1)`` first.
    """
    exponent = _unit_scale_exponent(vector)
    if exponent == 0:  # already at unit scale, or zero, empty or non-finite
        return float(np.linalg.norm(vector))
    with np.errstate(under="ignore"):  # entries 2^-1022 below the largest: negligible
        unit = np.ldexp(vector, exponent)
    try:
        return math.ldexp(float(np.linalg.norm(unit)), -exponent)
    except OverflowError:  # the norm itself is beyond the float range
        return math.inf


def _unit_scale_exponent(values: FloatArray) -> int:
    """The ``e`` for which ``2^e max|values|`` lies in ``[1/2, 1)`` (0 if none is finite > 0)."""
    largest = _largest_magnitude(values)
    if not (largest > 0.0 and math.isfinite(largest)):
        return 0
    return -math.frexp(largest)[1]
