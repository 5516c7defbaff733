"""The roots of a step's amplification matrix G, per kind of step, for :mod:`dampstab.accuracy`.

:func:`_spectrum` dispatches on what the integrator knows of its step: a stability
function ``R(z)`` (Runge–Kutta type: the roots are ``R(λh)``), multistep roots
(BDF2), or the 2×2 / 3×3 matrix ``G`` with its increment polynomial in
``w = g − 1`` (the Newmark family, symplectic Euler, HHT and generalized-α, whose
principal roots a k = 3 method follows by continuation from ``ωh = 1e-3``). Each
returns a :class:`_Spectrum`: the principal roots, ``ln|g|``, spectral radius and
the stability verdict. The conventions are stated in the docstring of
:mod:`dampstab.accuracy`, which turns these roots into the accuracy metrics.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError
from dampstab.integrators import Integrator
from dampstab.regimes import discriminant, eigenvalues

__all__ = ["MAX_CONTINUATION_SOLVES"]

_EPS = float(np.finfo(float).eps)


def _quadratic_roots(
    g: NDArray[np.float64], det: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.complex128], NDArray[np.bool_], NDArray[np.float64]]:
    """Roots of a real 2×2 matrix, ordered; whether they are double; a rounding tolerance.

    The discriminant is ``(g00 − g11)² + 4 g01 g10`` (not ``tr² − 4 det``), so
    the leading 1s of ``G = I + O(h)`` do not cancel: e^{±iωh} are told apart at
    small ``h``, and the defective −1 of central difference at ``ωh = 2`` has a
    discriminant of exactly 0. The matrix is scaled by its largest entry first.
    ``det``, if given, is the exact determinant (the product of the roots, from
    which the smaller real root is taken). The tolerance on ``|g| ≤ 1`` is
    ``16 eps (1 + |g00 g11| + |g01 g10|)``, the rounding error of the
    determinant, capped at 1e-10.
    """
    with np.errstate(all="ignore"):
        big = np.max(np.abs(g), axis=(-2, -1))
        scale = np.where(np.isfinite(big) & (big > 0), big, 1.0)
        a = g / scale[..., None, None]
        a00, a01, a10, a11 = a[..., 0, 0], a[..., 0, 1], a[..., 1, 0], a[..., 1, 1]
        t = a00 + a11
        if det is None:
            det_scaled = a00 * a11 - a01 * a10
        else:
            det_scaled = np.asarray(det, dtype=float) / (scale * scale)
        diff = a00 - a11
        disc = diff * diff + 4.0 * a01 * a10
        size = diff * diff + 4.0 * np.abs(a01 * a10)
        double = np.abs(disc) <= 8.0 * _EPS * size
        sq = np.sqrt(np.abs(disc))
        real = disc >= 0
        large = 0.5 * (t + np.copysign(sq, t))
        small = np.where(large != 0, det_scaled / np.where(large != 0, large, 1.0), 0.0)
        r1 = np.maximum(large, small)
        r2 = np.minimum(large, small)
        roots = np.empty(g.shape[:-2] + (2,), dtype=complex)
        roots[..., 0] = np.where(real, r1, 0.5 * t) + 1j * np.where(real, 0.0, 0.5 * sq)
        roots[..., 1] = np.where(real, r2, 0.5 * t) - 1j * np.where(real, 0.0, 0.5 * sq)
        roots = roots * scale[..., None]
        roots = np.where(np.isfinite(big)[..., None], roots, np.nan + 0j)
        # (capped: with huge entries and O(1) roots nothing can be decided to better anyway)
        tol = np.minimum(
            16.0 * _EPS * (1.0 + (np.abs(a00 * a11) + np.abs(a01 * a10)) * scale * scale), 1e-10
        )
    return roots, double, tol


def _pair_swap(g: NDArray[np.complex128]) -> NDArray[np.bool_]:
    """Whether a pair needs swapping to the order of regimes.eigenvalues."""
    first, second = g[..., 0], g[..., 1]
    both_real = (first.imag == 0) & (second.imag == 0)
    return np.where(both_real, second.real > first.real, second.imag > first.imag)


def _order_pair(g: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Order pairs like regimes.eigenvalues: Im > 0 first; for reals the larger first."""
    return np.where(_pair_swap(g)[..., None], g[..., ::-1], g)


#: ``|λ| h`` at which the continuation starts (principal roots = nearest ``e^{t z}``)
_CONTINUATION_START = 1e-3
#: geometric growth of the continuation parameter per step
_CONTINUATION_GROWTH = 1.02
#: matrices per stacked ``eigvals`` call in the continuation (bounds the memory)
_EIGVALS_BATCH = 1 << 16
#: most 3×3 eigenvalue solves one :func:`analyze_step` call of a k = 3 method (HHT,
#: generalized-α) may spend on the continuation, summed over its points (about 2 µs
#: each, so some 10 s): a point at ``ωh`` needs ``log(ωh/1e-3)/log(1.02)`` of them
#: (350 at ωh = 1e3, 17 800 at ωh = 1e150)
MAX_CONTINUATION_SOLVES = 5_000_000


def _continuation_steps(t0: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Steps each point needs to reach ``t = 1`` from ``t0``, and the growth factors.

    Point ``i`` visits ``t_j = min(1, t0_i · 1.02^j)`` for ``j = 1 … n_i`` with
    ``n_i`` the first ``j`` where ``t0_i · 1.02^j ≥ 1`` (0 when ``t0_i = 1``).
    The factors are the Python floats ``1.02**j`` and ``n_i`` is decided on the
    same products that are later used, so the last step is exactly ``t = 1``.
    """
    if t0.size == 0 or not np.any(t0 < 1):
        return np.zeros(t0.shape, dtype=np.intp), np.ones(0)
    log_growth = math.log(_CONTINUATION_GROWTH)
    # -log(t0), not log(1/t0): 1/t0 overflows for a subnormal t0 (ωh ≳ 1e305)
    n_max = int(math.ceil(-math.log(float(np.min(t0))) / log_growth)) + 2
    factors = np.array([_CONTINUATION_GROWTH**j for j in range(1, n_max + 1)])
    with np.errstate(divide="ignore"):
        n = np.ceil(-np.log(t0) / log_growth).astype(np.intp)
    n = np.clip(n, 1, n_max)
    # the estimate from logarithms can be off by one against the products themselves
    for _ in range(4):
        short = (t0 * factors[n - 1] < 1.0) & (n < n_max)
        n = n + short
        long_ = (n > 1) & (t0 * factors[np.maximum(n - 2, 0)] >= 1.0)
        n = n - long_
        if not (np.any(short) or np.any(long_)):
            break
    n = np.where(t0 < 1.0, n, 0)
    return n, factors[: int(np.max(n))]


def _check_continuation_work(t0: NDArray[np.float64]) -> None:
    """Refuse a continuation of more than :data:`MAX_CONTINUATION_SOLVES` eigenvalue solves."""
    moving = t0[t0 < 1.0]
    if moving.size == 0:
        return
    with np.errstate(divide="ignore"):
        solves = float(np.sum(np.ceil(-np.log(moving) / math.log(_CONTINUATION_GROWTH))))
    if solves > MAX_CONTINUATION_SOLVES:
        raise InvalidParameterError(
            f"h: following the principal roots of this k = 3 method to these steps would take "
            f"about {solves:.3g} eigenvalue solves (a point at ωh needs "
            f"log(ωh/1e-3)/log(1.02)), more than the limit {MAX_CONTINUATION_SOLVES:,}; "
            "pass fewer or smaller steps (|λ|h)"
        )


def _continued_roots(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    z: NDArray[np.complex128],
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """All roots of G̃(p, q) and the two that continue ``e^{z}`` (k ≥ 3).

    The step is scaled down to ``t₀ = 1e-3/max|z|`` where the principal roots
    are the two nearest ``e^{t₀ z}``, then followed to ``t = 1`` in geometric
    steps of at most 2 %, matching the new roots to the secant prediction
    ``r_j + (r_j − r_{j−1}) Δlog t_{j+1}/Δlog t_j`` by the permutation of
    least total distance. Matching to the previous roots alone cannot tell two
    real roots that pass through each other between two steps from two that
    bounce (both assignments cost the same); that happens where a strongly
    over-damped system's fast root crosses the spurious root. (HHT with
    α = 0 and generalized-α with ρ∞ = 1 have the trapezoidal rule's
    principal roots ``R(λh)``; a test checks them on random over-damped
    systems.)

    Notes
    -----
    Vectorized over the points: a point with ``n_i`` continuation steps costs
    ``n_i`` eigenvalue solves (it leaves the working set once ``t = 1``), and
    the solves of many steps are stacked into one ``numpy.linalg.eigvals``
    call on an ``(M, k, k)`` array. Points are sorted by their number of steps
    so that the points still moving at step ``j`` are a prefix of the working
    arrays. Only the permutation matching runs per step, over that prefix; it
    uses the same roots and costs as a point-by-point continuation, so the
    result is that of the point-by-point reference (a test holds it to it).
    """
    k = integrator.state_size
    shape = np.broadcast_shapes(p.shape, q.shape, z.shape[:-1])
    p, q = np.broadcast_to(p, shape), np.broadcast_to(q, shape)
    z = np.broadcast_to(z, shape + (2,))
    nu = np.max(np.abs(z), axis=-1)
    with np.errstate(all="ignore"):
        roots_final = _balanced_eigvals(integrator, p, q, nu)
    # (|λh| overflowed: no continuation is possible; the roots are those of the final matrix;
    # likewise where h²a_x or h a_v overflowed: the step matrix is not representable and
    # _spectrum reports NaN there)
    followed = (nu > 0) & np.isfinite(nu) & np.isfinite(p) & np.isfinite(q)
    t0 = np.minimum(1.0, _CONTINUATION_START / np.where(followed, nu, 1.0))
    _check_continuation_work(t0)
    with np.errstate(all="ignore"):
        start = _balanced_eigvals(integrator, t0 * t0 * p, t0 * q, t0 * nu)
        target = np.exp(t0[..., None] * z)
        # principal slot i := the root nearest e^{t0 z_i}; the others spurious
        d = np.abs(start[..., :, None] - target[..., None, :])  # (..., k, 2)
        first = np.argmin(d[..., 0], axis=-1)
        d1 = np.where(np.arange(k) == first[..., None], np.inf, d[..., 1])
        second = np.argmin(d1, axis=-1)
    order = np.broadcast_to(np.arange(k), start.shape).copy()
    rest = np.argsort(
        (order == first[..., None]) | (order == second[..., None]), axis=-1, kind="stable"
    )
    perm = np.concatenate([first[..., None], second[..., None], rest[..., : k - 2]], axis=-1)
    current = np.take_along_axis(start, perm, axis=-1).reshape(-1, k)

    n_steps, factors = _continuation_steps(t0.reshape(-1))
    # most steps first: the points still moving at step j are the prefix [:counts[j-1]]
    by_steps = np.argsort(-n_steps, kind="stable")
    n_sorted = n_steps[by_steps]
    p_s, q_s = p.reshape(-1)[by_steps], q.reshape(-1)[by_steps]
    nu_s, t0_s = nu.reshape(-1)[by_steps], t0.reshape(-1)[by_steps]
    # complex throughout: eigvals returns a real array when every root of a batch is real
    moving = current[by_steps].astype(complex)
    # the roots one step back, and the log-steps, for the secant predictor
    previous = moving.copy()
    log_t, log_t_previous = np.log(t0_s), np.log(t0_s)
    counts = np.searchsorted(-n_sorted, -np.arange(1, factors.size + 1), side="right")
    perms = np.array(list(itertools.permutations(range(k))))
    rows = np.arange(n_sorted.size)

    j = 1
    while j <= factors.size:
        # stack the solves of steps j … j_end − 1 into one eigvals call
        j_end, size = j, 0
        while j_end <= factors.size and (size == 0 or size + counts[j_end - 1] <= _EIGVALS_BATCH):
            size += int(counts[j_end - 1])
            j_end += 1
        block_counts = counts[j - 1 : j_end - 1]
        step_of = np.repeat(np.arange(j, j_end), block_counts)
        offsets = np.concatenate([[0], np.cumsum(block_counts)])
        point_of = np.arange(size) - np.repeat(offsets[:-1], block_counts)
        with np.errstate(all="ignore"):
            t = np.minimum(1.0, t0_s[point_of] * factors[step_of - 1])
            new_block = _balanced_eigvals(
                integrator, t * t * p_s[point_of], t * q_s[point_of], t * nu_s[point_of]
            )
        log_t_block = np.log(t)
        for step in range(j, j_end):
            c = int(counts[step - 1])
            begin = int(offsets[step - j])
            candidates = new_block[begin : begin + c][:, perms]  # (c, P, k)
            log_t_new = log_t_block[begin : begin + c]
            with np.errstate(all="ignore"):
                # secant predictor in log t: two real roots that pass through each other
                # between two steps are told apart from two that bounce (nearest-root
                # matching alone cannot: both assignments then cost the same)
                back = log_t[:c] - log_t_previous[:c]
                ratio = np.where(
                    back > 0, (log_t_new - log_t[:c]) / np.where(back > 0, back, 1.0), 0.0
                )
                predicted = moving[:c] + (moving[:c] - previous[:c]) * ratio[:, None]
                predicted = np.where(np.isfinite(predicted), predicted, moving[:c])
                cost = np.sum(np.abs(candidates - predicted[:, None, :]), axis=-1)
            cost = np.where(np.isfinite(cost), cost, np.inf)
            best = np.argmin(cost, axis=-1)
            previous[:c] = moving[:c]
            moving[:c] = candidates[rows[:c], best]
            log_t_previous[:c] = log_t[:c]
            log_t[:c] = log_t_new
        j = j_end

    current = np.empty_like(moving)
    current[by_steps] = moving
    return roots_final, _order_pair(current.reshape(shape + (k,))[..., :2])


def _balanced_eigvals(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    omega: NDArray[np.float64],
) -> NDArray[np.complex128]:
    """Eigenvalues of G̃(p, q) after the similarity ``diag(Ω^−power)`` (Ω = |λ|h).

    In the state ``(x, h v, h² a)`` G̃ is ``I`` plus a nearly nilpotent part at
    small steps, whose eigenvalues ``1 ± i√|p|`` LAPACK gets only to
    ``√eps``; measuring velocity in units of ``ω x`` makes the matrix
    ``I + O(Ω)`` with well-conditioned eigenvalues.
    """
    return np.linalg.eigvals(_balanced_matrix(integrator, p, q, omega))


def _balanced_matrix(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    omega: NDArray[np.float64],
    g: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """G̃(p, q) after the similarity ``diag(Ω^−power)`` (velocity in units of ω x).

    ``g``, if given, is ``integrator.unit_step_matrix(p, q)`` already computed.
    """
    g = _finite(integrator.unit_step_matrix(p, q) if g is None else g)
    powers = np.asarray(integrator.state_time_powers)
    exponent = (powers[None, :] - powers[:, None]).astype(float)
    w = np.where(omega > 0, omega, 1.0)[..., None, None]
    with np.errstate(all="ignore"):
        return _finite(g * np.power(w, exponent))


def _jury_cubic_stable(g: NDArray[np.float64], tol: float) -> NDArray[np.bool_]:
    """Schur–Cohn/Jury test that a real 3×3 matrix has every root in ``|z| ≤ 1 + tol``.

    With the characteristic polynomial ``z³ + a₂z² + a₁z + a₀``: ``p(1) ≥ 0``,
    ``−p(−1) ≥ 0``, ``|a₀| ≤ 1`` and ``1 − a₀² ≥ |a₀a₂ − a₁|`` (Jury 1964), each
    to ``tol``. Cheap arithmetic instead of an eigenvalue solve per scan point.
    """
    m = g
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    minors = (
        m[..., 0, 0] * m[..., 1, 1]
        - m[..., 0, 1] * m[..., 1, 0]
        + m[..., 0, 0] * m[..., 2, 2]
        - m[..., 0, 2] * m[..., 2, 0]
        + m[..., 1, 1] * m[..., 2, 2]
        - m[..., 1, 2] * m[..., 2, 1]
    )
    det = (
        m[..., 0, 0] * (m[..., 1, 1] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 1])
        - m[..., 0, 1] * (m[..., 1, 0] * m[..., 2, 2] - m[..., 1, 2] * m[..., 2, 0])
        + m[..., 0, 2] * (m[..., 1, 0] * m[..., 2, 1] - m[..., 1, 1] * m[..., 2, 0])
    )
    a2, a1, a0 = -tr, minors, -det
    with np.errstate(all="ignore"):
        return (
            (1 + a2 + a1 + a0 >= -tol)
            & (1 - a2 + a1 - a0 >= -tol)
            & (np.abs(a0) <= 1 + tol)
            & (1 - a0 * a0 + tol >= np.abs(a0 * a2 - a1))
        )


def _finite(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Replace non-finite matrices (singular implicit steps) by NaN-free placeholders."""
    bad = ~np.all(np.isfinite(g), axis=(-2, -1))
    if np.any(bad):
        g = np.where(bad[..., None, None], np.full(g.shape[-2:], 1e300), g)
    return g


@dataclass(frozen=True)
class _Spectrum:
    principal: NDArray[np.complex128]
    spectral_radius: NDArray[np.float64]
    stable: NDArray[np.bool_]
    #: rounding tolerance of |g|: a principal root within it of the unit circle is on it
    tolerance: Any = 4.0 * _EPS
    #: ln|g| of the principal roots computed from g − 1 (None: from g)
    log_modulus: Any = None
    #: the principal pair's discriminant in w = g − 1 and the size of its terms (None:
    #: the regime comes from classify of the equivalent system alone)
    discriminant: Any = None


def _log_modulus_from_increment(
    w: NDArray[np.complex128], g: NDArray[np.complex128] | None = None
) -> tuple[Any, Any]:
    """``ln|1 + w|`` accurate relative to ``w`` (log1p), and its rounding tolerance.

    ``|1 + w|² − 1 = 2 Re w + |w|²`` cancels only where the true excess is small
    against ``|w|`` (a root near the unit circle away from 1); the tolerance is
    the rounding error of that sum.
    """
    with np.errstate(all="ignore"):
        size = 2.0 * np.abs(w.real) + np.abs(w) ** 2
        excess = 2.0 * w.real + np.abs(w) ** 2
        small = size < 0.5
        # away from g = 1 the root itself (when given) is the accurate one: 1 + w
        # cancels for tiny g
        far = np.log(np.abs(1.0 + w) if g is None else np.abs(g))
        log_mod = np.where(small, 0.5 * np.log1p(np.where(small, excess, 0.0)), far)
        tol = np.where(small, 4.0 * _EPS * size, 4.0 * _EPS)
    return log_mod, tol


def _scaled_linear_forms(
    coefficients: NDArray[np.float64], p: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``c[i, 0] + c[i, 1] p + c[i, 2] q`` for each i (..., n), and the size of their terms."""
    c = coefficients
    value = c[:, 0] + c[:, 1] * p[..., None] + c[:, 2] * q[..., None]
    size = np.abs(c[:, 0]) + np.abs(c[:, 1] * p[..., None]) + np.abs(c[:, 2] * q[..., None])
    return value, size


def _monic_quadratic_roots(
    b: NDArray[np.float64], c: NDArray[np.float64]
) -> tuple[NDArray[np.complex128], NDArray[np.float64], NDArray[np.float64]]:
    """Roots of ``w² + b w + c`` (ordered like regimes.eigenvalues), ``b² − 4c`` and its size.

    These are the eigenvalues of ``x'' = −c x − b v``: :func:`dampstab.regimes.eigenvalues`
    and :func:`~dampstab.regimes.discriminant` are accurate at every scale
    (power-of-two scaling, error-free discriminant). Non-finite entries give NaN.
    """
    shape = np.shape(b)
    ok = np.isfinite(b) & np.isfinite(c)
    w = np.full(shape + (2,), np.nan + 0j)
    disc = np.full(shape, np.nan)
    size = np.full(shape, np.nan)
    if np.any(ok):
        bo, co = np.asarray(b)[ok], np.asarray(c)[ok]
        w[ok] = eigenvalues(-co, -bo)
        disc[ok] = discriminant(-co, -bo)
        with np.errstate(over="ignore"):
            size[ok] = bo * bo + 4.0 * np.abs(co)
    return w, disc, size


_SPLITTER = 134217729.0  # 2^27 + 1 (Veltkamp)


def _two_product(a: Any, b: Any) -> tuple[Any, Any]:
    """``a·b = prod + err`` exactly (Dekker 1971); valid while the split does not overflow."""
    prod = a * b
    ta, tb = _SPLITTER * a, _SPLITTER * b
    a_hi, b_hi = ta - (ta - a), tb - (tb - b)
    a_lo, b_lo = a - a_hi, b - b_hi
    err = ((a_hi * b_hi - prod) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return prod, err


def _two_sum(a: Any, b: Any) -> tuple[Any, Any]:
    """``a + b = s + err`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _compensated_linear_forms(
    coefficients: NDArray[np.float64], p: NDArray[np.float64], q: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``c[i, 0] + c[i, 1] p + c[i, 2] q`` to a few ulps of the *result* (error-free
    products and sums), and a bound of the remaining error.

    The sign of a Jury form near 0 decides stability at the exact boundary
    (central difference one ulp either side of ωh = 2); plain evaluation is only
    good to ``eps·Σ|terms|``. Where the splitting would overflow (``|p| ≳ 1e300``)
    the plain sum is used with that bound.
    """
    c = coefficients
    pp, qq = p[..., None], q[..., None]
    with np.errstate(all="ignore"):
        value = c[:, 0] + c[:, 1] * pp + c[:, 2] * qq
        pp, qq = np.broadcast_to(pp, value.shape), np.broadcast_to(qq, value.shape)
        size = np.abs(c[:, 0]) + np.abs(c[:, 1] * pp) + np.abs(c[:, 2] * qq)
        bound = 4.0 * _EPS * size
        # only a value within its rounding error of 0 needs the error-free evaluation
        near = (np.abs(value) <= 64.0 * _EPS * size) & (size < 1e290)
        if np.any(near):
            cols = np.nonzero(near)[-1]
            c0, c1, c2 = c[cols, 0], c[cols, 1], c[cols, 2]
            prod_p, err_p = _two_product(c1, pp[near])
            prod_q, err_q = _two_product(c2, qq[near])
            total, e1 = _two_sum(c0, prod_p)
            total, e2 = _two_sum(total, prod_q)
            exact = total + (((e1 + e2) + err_p) + err_q)
            value[near] = exact
            bound[near] = 4.0 * _EPS * np.abs(exact) + 16.0 * _EPS * _EPS * size[near]
    return value, bound


def _increment_quadratic(
    integrator: Integrator, p: NDArray[np.float64], q: NDArray[np.float64]
) -> _Spectrum | None:
    """Principal roots of a k = 2 method from its polynomial in ``w = g − 1``.

    ``e₂w² + e₁w + e₀`` with exact linear-form coefficients
    (:meth:`~dampstab.integrators.Integrator.increment_polynomial`), solved as
    the monic ``w² + (e₁/e₂)w + e₀/e₂`` by :func:`_monic_quadratic_roots`
    (accurate from 1e-300 to 1e300, no overflow of ``e₁²``); a
    complex pair's ``|g|² − 1 = (e₀ − e₁)/e₂`` from the combined linear form
    (exactly 0 for the undamped symplectic methods); a tiny real ``g`` from
    ``det G`` (``1 + w`` would cancel). ``None`` where the method has no such
    polynomial.
    """
    coefficients = integrator.increment_polynomial()
    if coefficients is None or integrator.state_size != 2:
        return None
    with np.errstate(all="ignore"):
        forms, _ = _scaled_linear_forms(coefficients, p, q)
        diff = coefficients[0] - coefficients[1]
        excess_form, excess_size = _scaled_linear_forms(diff[None, :], p, q)
        big = np.max(np.abs(forms), axis=-1)
        e0, e1, e2 = (forms[..., i] for i in range(3))
        w, disc, disc_size = _monic_quadratic_roots(e1 / e2, e0 / e2)
        real = w[..., 0].imag == 0
        g = 1.0 + w
        log_mod, tol = _log_modulus_from_increment(w)
        # a complex pair: |g|² = g₁g₂ = 1 + (e₀ − e₁)/e₂ exactly as a linear form
        pair_excess = excess_form[..., 0] / forms[..., 2]
        pair_tol = 4.0 * _EPS * excess_size[..., 0] / np.abs(forms[..., 2])
        pair_small = np.abs(pair_excess) < 0.5
        pair_log = np.where(
            pair_small,
            0.5 * np.log1p(np.where(pair_small, pair_excess, 0.0)),
            np.log(np.abs(g[..., 0])),
        )
        log_mod = np.where(real[..., None], log_mod, pair_log[..., None])
        tol = np.where(real[..., None], tol, np.where(pair_small, pair_tol, 4 * _EPS)[..., None])
        # real roots beyond −1 (g < 0): ln|g| = log1p(−2 − w), exact near g = −1
        beyond = real[..., None] & (w.real < -1.0)
        log_mod = np.where(beyond, np.log1p(np.where(beyond, -2.0 - w.real, 0.0)), log_mod)
        tol = np.where(beyond, 4.0 * _EPS * np.abs(-2.0 - w.real) + 4.0 * _EPS, tol)
        # a tiny real g (stiff over-damped): from det G = g₁g₂, as 1 + w cancels
        det = integrator.unit_step_determinant(p, q)
        if det is not None:
            det = np.broadcast_to(np.asarray(det, dtype=float), p.shape)
            modulus = np.abs(g)
            lo = np.argmin(modulus, axis=-1)
            g_hi = np.take_along_axis(g, (1 - lo)[..., None], axis=-1)[..., 0]
            use = real & (np.min(modulus, axis=-1) < 0.5) & (g_hi != 0) & np.isfinite(det)
            g_lo = np.where(use, det / np.where(use, g_hi.real, 1.0), 0.0)
            for slot in (0, 1):
                fix = use & (lo == slot)
                g[..., slot] = np.where(fix, g_lo, g[..., slot])
                log_mod[..., slot] = np.where(fix, np.log(np.abs(g_lo)), log_mod[..., slot])
        swap = _pair_swap(g)
        g = np.where(swap[..., None], g[..., ::-1], g)
        log_mod = np.where(swap[..., None], log_mod[..., ::-1], log_mod)
        tol = np.where(swap[..., None], tol[..., ::-1], tol)
        finite = np.isfinite(big) & np.all(np.isfinite(g), axis=-1)
        rho = np.where(finite, np.max(np.abs(g), axis=-1), np.inf)
        # Stability from the Jury conditions on g² − T g + D, each an exact linear form
        # divided by e₂ (P(1) = e₀/e₂, P(−1) = (4e₂ − 2e₁ + e₀)/e₂, D ∓ 1), not from
        # the roots: a near-double pair is known only to ~√eps (trapezoidal at
        # ωh = 1e15, over-damped: both roots within 3e-8 of −1). Defective (a double
        # root ±1) iff D = 1 and P(±1) = 0 (central difference at ωh = 2; the free system).
        c = coefficients
        jury_forms = np.stack(
            [c[0], 4.0 * c[2] - 2.0 * c[1] + c[0], c[0] - c[1], 2.0 * c[2] + c[0] - c[1]]
        )
        values, bounds = _compensated_linear_forms(jury_forms, p, q)
        e2 = forms[..., 2][..., None]
        values = values / e2
        slack = (bounds + 2.0 * _EPS * np.abs(values * e2)) / np.abs(e2)
        p_one, p_minus_one, d_minus_one, d_plus_one = (values[..., i] for i in range(4))
        t_one, t_minus_one, t_d, t_dp = (slack[..., i] for i in range(4))
        jury = (
            (p_one >= -t_one)
            & (p_minus_one >= -t_minus_one)
            & (d_minus_one <= t_d)
            & (d_plus_one >= -t_dp)
        )
        defective = (np.abs(d_minus_one) <= t_d) & (
            (np.abs(p_one) <= t_one) | (np.abs(p_minus_one) <= t_minus_one)
        )
        stable = finite & jury & ~defective
    return _Spectrum(g, rho, stable, tol, log_modulus=log_mod, discriminant=(disc, disc_size))


def _spectrum(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    z: NDArray[np.complex128],
    *,
    continuation: bool = True,
) -> _Spectrum:
    """Principal roots, spectral radius and stability of one step; z = λh (..., 2).

    One path per kind of G, by what the integrator's (derived) analysis gives:
    ``R(z)`` where ``G = R(hA)``; the roots per eigenvalue of a multistep method
    whose G decouples (BDF2); for k = 2 the polynomial in ``w = g − 1`` (or, where
    its coefficients are not linear forms, the roots of ``G̃``); for k ≥ 3 the
    roots of ``G̃`` followed from small steps.
    """
    with np.errstate(all="ignore"):
        stability_function = integrator.rational_stability_function()
        if stability_function is not None:
            return _spectrum_of_stability_function(stability_function, z)
        roots = integrator.multistep_roots(z)
        if roots is not None:
            return _spectrum_of_multistep_roots(integrator, roots, z)
        if integrator.state_size == 2:
            if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
                quadratic = _increment_quadratic(integrator, p, q)
                if quadratic is not None:
                    return quadratic
            return _spectrum_of_quadratic(integrator, p, q)
        return _spectrum_of_matrix(integrator, p, q, z, continuation=continuation)


def _spectrum_of_stability_function(r: Any, z: NDArray[np.complex128]) -> _Spectrum:
    """``g = R(λh)`` at the accurate eigenvalues; ``ln|g|`` from ``R − 1``; the verdict
    from the sign of the cancellation-free ``|R|² − 1``."""
    double_z = z[..., 0] == z[..., 1]
    g = np.asarray(r(z), dtype=complex)
    rho = np.max(np.abs(g), axis=-1)
    rho = np.where(np.isnan(rho), np.inf, rho)
    log_mod, tol = _log_modulus_from_increment(np.asarray(r.increment(z), dtype=complex), g)
    excess = np.asarray(r.modulus_excess(z), dtype=float)
    usable = np.isfinite(excess) & (np.abs(excess) < 0.5)
    log_mod = np.where(usable, 0.5 * np.log1p(np.where(usable, excess, 0.0)), log_mod)
    tol = np.where(usable, 0.0, tol)
    log_mod = np.where(np.isnan(log_mod), np.inf, log_mod)
    on_circle = np.abs(log_mod[..., 0]) <= tol[..., 0]
    stable = np.all(log_mod <= tol, axis=-1) & ~(double_z & on_circle)
    return _Spectrum(g, rho, stable, tol, log_modulus=log_mod)


def _spectrum_of_multistep_roots(
    integrator: Integrator, roots: Any, z: NDArray[np.complex128]
) -> _Spectrum:
    """The principal roots per eigenvalue, ``ln|g|`` from the principal increment; the
    spurious roots count for the spectral radius and stability only."""
    double_z = z[..., 0] == z[..., 1]
    principal, spurious = (np.asarray(a, dtype=complex) for a in roots)
    spurious_radius = np.max(np.abs(spurious), axis=-1)
    rho = np.maximum(np.max(np.abs(principal), axis=-1), spurious_radius)
    rho = np.where(np.isnan(rho), np.inf, rho)
    log_mod, tol = _log_modulus_from_increment(integrator.multistep_increment(z), principal)
    log_mod = np.where(np.isnan(log_mod), np.inf, log_mod)
    on_circle = np.abs(log_mod[..., 0]) <= tol[..., 0]
    stable = (
        np.all(log_mod <= tol, axis=-1)
        & (spurious_radius <= 1.0 + 4.0 * _EPS)
        & ~(double_z & on_circle)
    )
    return _Spectrum(principal, rho, stable, tol, log_modulus=log_mod)


def _spectrum_of_quadratic(
    integrator: Integrator, p: NDArray[np.float64], q: NDArray[np.float64]
) -> _Spectrum:
    """k = 2 from the roots of ``G̃`` itself (the determinant for the small root)."""
    g, double, tol = _quadratic_roots(
        integrator.unit_step_matrix(p, q), integrator.unit_step_determinant(p, q)
    )
    rho = np.max(np.abs(g), axis=-1)
    rho = np.where(np.isnan(rho), np.inf, rho)
    on_circle = np.abs(g[..., 0]) >= 1.0 - tol
    stable = (rho <= 1.0 + tol) & ~(double & on_circle)
    return _Spectrum(g, rho, stable, tol[..., None])


def _spectrum_of_matrix(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    z: NDArray[np.complex128],
    *,
    continuation: bool,
) -> _Spectrum:
    """k ≥ 3: the roots of ``G̃`` (followed from small steps by continuation), the
    Jury predicate for k = 3 and the principal pair from the deflated cubic."""
    g_matrix = integrator.unit_step_matrix(p, q)
    free = (p == 0) & (q == 0)
    finite = np.all(np.isfinite(g_matrix), axis=(-2, -1))
    nu = np.max(np.abs(z), axis=-1)
    if integrator.state_size == 3:
        # one matrix serves the predicate (the similarity keeps the polynomial)
        stable = _jury_cubic_stable(_balanced_matrix(integrator, p, q, nu, g_matrix), 1e-12)
    if continuation:
        roots, principal = _continued_roots(integrator, p, q, z)
    elif integrator.state_size == 3:  # the boundary search needs only the predicate
        return _Spectrum(
            np.full(p.shape + (2,), np.nan + 0j),
            np.full(p.shape, np.nan),
            stable & finite & ~free,
            1e-12,
        )
    else:
        roots = _balanced_eigvals(integrator, p, q, nu)
        principal = roots[..., :2]
    rho = np.where(finite, np.max(np.abs(roots), axis=-1), np.inf)
    if integrator.state_size != 3:
        stable = rho <= 1.0 + 1e-12
        return _Spectrum(principal, rho, stable & finite & ~free, 1e-12)
    principal, log_mod, tol, disc = _deflated_principal_pair(integrator, p, q, roots, principal)
    # h²a_x or h a_v beyond the float range: the step matrix is not representable,
    # and its placeholder roots mean nothing (NaN, documented in analyze_step)
    representable = np.isfinite(p) & np.isfinite(q)
    principal = np.where(representable[..., None], principal, np.nan + 0j)
    rho = np.where(representable, rho, np.nan)
    return _Spectrum(
        principal,
        rho,
        stable & finite & ~free & representable,
        tol,
        log_modulus=log_mod,
        discriminant=disc,
    )


def _deflated_principal_pair(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    roots: NDArray[np.complex128],
    principal: NDArray[np.complex128],
) -> tuple[NDArray[np.complex128], Any, Any, Any]:
    """k = 3: the principal pair again, from the cubic in ``w = g − 1`` with the spurious
    root deflated, where that root is the largest in ``w``.

    LAPACK gives the near-double principal pair of ``G ≈ I`` only to
    ``√(eps|g|)``, which at small steps hides the damping (ζ = 0.1 read as
    undamped at ωh = 1e-12) and makes the regime near critical damping a coin
    toss. The cubic ``d₃w³ + d₂w² + d₁w + d₀`` has exact linear-form
    coefficients (:meth:`~dampstab.integrators.Integrator.increment_polynomial`);
    the spurious root ``w_s`` (simple, well separated) is polished by Newton on
    it and removed by backward deflation, ``c₀ = −d₀/w_s``,
    ``c₁ = (c₀ − d₁)/w_s``, ``c₂ = (c₁ − d₂)/w_s`` (stable when ``|w_s|`` is the
    largest root), and the pair solved from ``c₂w² + c₁w + c₀`` by
    :func:`_monic_quadratic_roots`. Elsewhere (large steps, where the roots are
    not near 1) the LAPACK pair is kept, with ``ln|g|`` from it and the regime
    from ``classify`` alone (``discriminant`` NaN).
    """
    coefficients = integrator.increment_polynomial()
    log_mod = np.log(np.abs(principal))
    tol = np.full(principal.shape, 1e-12)
    disc = np.full(p.shape, np.nan)
    size = np.full(p.shape, np.nan)
    if coefficients is None:
        return principal, log_mod, tol, (disc, size)
    with np.errstate(all="ignore"):
        # the spurious root: the one farthest from both principal roots
        distance = np.min(np.abs(roots[..., :, None] - principal[..., None, :]), axis=-1)
        w_s = np.take_along_axis(roots, np.argmax(distance, axis=-1)[..., None], axis=-1)[..., 0]
        w_s = w_s.real - 1.0  # a lone root of a real cubic is real
        w_p = principal - 1.0
        forms, _ = _scaled_linear_forms(coefficients, p, q)
        big = np.max(np.abs(forms), axis=-1)
        _, exponent = np.frexp(np.where(np.isfinite(big) & (big > 0), big, 1.0))
        d = np.ldexp(forms, -exponent[..., None])
        for _ in range(3):  # Newton on the (simple) spurious root
            value = ((d[..., 3] * w_s + d[..., 2]) * w_s + d[..., 1]) * w_s + d[..., 0]
            slope = (3.0 * d[..., 3] * w_s + 2.0 * d[..., 2]) * w_s + d[..., 1]
            step = np.where(slope != 0, value / np.where(slope != 0, slope, 1.0), 0.0)
            w_s = np.where(np.isfinite(step), w_s - step, w_s)
        c0 = -d[..., 0] / w_s
        c1 = (c0 - d[..., 1]) / w_s
        c2 = (c1 - d[..., 2]) / w_s
        use = (
            np.isfinite(big)
            & (np.abs(w_s) >= 4.0 * np.max(np.abs(w_p), axis=-1))
            & (c2 != 0)
            & np.isfinite(c0)
            & np.isfinite(c1)
            & np.isfinite(c2)
        )
        b_monic = np.where(use, c1 / np.where(use, c2, 1.0), 0.0)
        c_monic = np.where(use, c0 / np.where(use, c2, 1.0), 0.0)
        w, disc_new, size_new = _monic_quadratic_roots(b_monic, c_monic)
        new_log, new_tol = _log_modulus_from_increment(w)
        # a complex pair: |g|² − 1 = w₁ + w₂ + w₁w₂ = (c₀ − c₁)/c₂
        pair = w[..., 0].imag != 0
        excess = (c0 - c1) / c2
        excess_tol = 4.0 * _EPS * (np.abs(c0) + np.abs(c1)) / np.abs(c2)
        small = pair & (np.abs(excess) < 0.5)
        pair_log = 0.5 * np.log1p(np.where(small, excess, 0.0))
        new_log = np.where(small[..., None], pair_log[..., None], new_log)
        new_tol = np.where(small[..., None], excess_tol[..., None], new_tol)
        principal = np.where(use[..., None], 1.0 + w, principal)
        log_mod = np.where(use[..., None], new_log, log_mod)
        tol = np.where(use[..., None], np.maximum(new_tol, 0.0), tol)
        disc = np.where(use, disc_new, np.nan)
        size = np.where(use, size_new, np.nan)
    return principal, log_mod, tol, (disc, size)
