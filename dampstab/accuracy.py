"""How an integrator's step compares with the exact propagator ``e^{Ah}``.

:func:`analyze_step` turns the amplification matrix of a method (its principal
roots ``g``) into accuracy metrics and the regime of the discrete solution;
:func:`max_stable_step` gives the largest stable step, from closed forms where
they exist and from a vectorized boundary search elsewhere.

Conventions
-----------
* **Principal roots.** The two roots of G that continue ``e^{λ₁h}``,
  ``e^{λ₂h}`` from ``h = 0``. Runge–Kutta-type methods (``G = R(hA)``) have
  them exactly as ``R(λh)``, evaluated at the accurately computed eigenvalues;
  BDF2 from its characteristic equation (see
  :meth:`dampstab.integrators.BDF2.multistep_roots`); other two-state methods
  have only these two roots; for HHT and generalized-α (k = 3) the roots are
  followed from ``ω h = 1e-3`` up to the step by numerical continuation
  (geometric steps of 2 %, each root matched to its secant prediction, so
  that two real roots passing through each other are not swapped). They are ordered like
  :func:`dampstab.regimes.eigenvalues`: positive imaginary part first for a
  complex pair, larger first for a real pair; ``principal[..., i]`` is compared
  with ``exact[..., i] = e^{λ_i h}``.
* **Equivalent continuous system.** ``s = ln(g)/h`` (principal branch). When
  the principal roots are a complex-conjugate pair or two non-negative reals,
  the continuous system with eigenvalues ``s₁, s₂`` is real:
  ``ā_v = s₁ + s₂``, ``ā_x = −s₁s₂``, and its exact propagator is the step.
  ``numerical_frequency`` ``ω̄ = √(s₁s₂)`` and ``numerical_damping_ratio``
  ``ζ̄ = −(s₁ + s₂)/(2ω̄)``, i.e. ``ω̄ = |s|``, ``ζ̄ = −Re s/|s|`` for a complex
  pair; for the exact propagator they return ``ω_n`` and ``ζ`` in every
  regime. ``numerical_regime`` is :func:`dampstab.regimes.classify` of that
  system. ``ln g`` is determined modulo ``2πi``: a damped frequency above the
  Nyquist frequency ``π/h`` is reported as its alias.
* **No real equivalent.** A negative real principal root (the discrete solution
  flips sign every step: ringing at the step frequency) or a non-conjugate
  complex pair (BDF2 on a stiff real root) has no real continuous
  counterpart. Then ``numerical_regime`` is :data:`STEP_RINGING` (−1, label
  ``"step-ringing"``), ``rings_at_step_frequency`` is True,
  ``regime_preserved`` False, and ``ω̄``, ``ζ̄`` come from ``s`` of the
  principal root of larger modulus.
* **Stability.** ρ ≤ 1 (to a few ulps) with every unit-modulus root simple; a
  double root on the unit circle (central difference at ``ωh = 2``, any method
  on the free system) is unstable. For k = 3 the simple-root test is applied
  only to the free system (LAPACK cannot tell a defective double root from two
  roots 1e-8 apart); for k = 3 ρ ≤ 1 is decided by the Jury conditions on the
  characteristic cubic, which the numeric boundary search evaluates cheaply.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import as_finite_array
from dampstab.integrators import Integrator, dimensionless_step, get, numeric
from dampstab.regimes import Regime, classify, eigenvalues

__all__ = [
    "STEP_RINGING",
    "StepAnalysis",
    "analyze_matrix",
    "analyze_step",
    "max_stable_step",
    "regime_label",
    "search_max_stable_step",
]

#: ``numerical_regime`` code when no real continuous system has the step as its
#: exact propagator (a negative real or non-conjugate principal root).
STEP_RINGING: int = -1

_EPS = float(np.finfo(float).eps)


def regime_label(code: int) -> str:
    """The label of a ``numerical_regime`` code (a Regime value or :data:`STEP_RINGING`).

    >>> regime_label(-1), regime_label(4)
    ('step-ringing', 'critically-damped')
    """
    return "step-ringing" if int(code) == STEP_RINGING else Regime(int(code)).label


@dataclass(frozen=True)
class StepAnalysis:
    """One step of an integrator against the exact propagator; arrays of shape (...).

    Attributes
    ----------
    method : str
        The integrator's registry name.
    h : ndarray, shape (...)
        The steps.
    principal : ndarray of complex, shape (..., 2)
        The two principal roots ``g`` of G.
    exact : ndarray of complex, shape (..., 2)
        ``e^{λh}`` for the same slots (may underflow to 0 for stiff roots).
    spectral_radius : ndarray, shape (...)
        Largest modulus over all k roots, spurious included.
    stable : ndarray of bool, shape (...)
        ρ ≤ 1 with every unit-modulus root simple.
    amplitude_error : ndarray, shape (..., 2)
        ``|g|/|e^{λh}| − 1``, computed as ``expm1(ln|g| − Re λh)`` (no underflow
        of ``e^{λh}``; ``inf`` only when the true ratio overflows).
    phase_error : ndarray, shape (..., 2)
        ``arg g − Im λh`` wrapped to ``(−π, π]`` (radians per step).
    numerical_frequency : ndarray, shape (...)
        ``ω̄`` (rad per unit time), see the module conventions.
    numerical_damping_ratio : ndarray, shape (...)
        ``ζ̄``.
    period_error : ndarray, shape (...)
        ``(T̄ − T)/T = ω_d/ω̄_d − 1`` with the damped frequencies
        ``ω_d = |Im λ|`` and ``ω̄_d = |Im s|``. When neither oscillates it is 0
        (both periods infinite); ``−1`` when only the step oscillates; ``inf``
        when only the exact solution does.
    numerical_regime : ndarray of int8, shape (...)
        A :class:`~dampstab.regimes.Regime` value of the equivalent continuous
        system, or :data:`STEP_RINGING` (−1).
    regime_preserved : ndarray of bool, shape (...)
        ``numerical_regime == exact_regime``.
    exact_regime : ndarray of int8, shape (...)
        :func:`~dampstab.regimes.classify` of the system.
    rings_at_step_frequency : ndarray of bool, shape (...)
        ``numerical_regime == STEP_RINGING``.
    equivalent_a_x, equivalent_a_v : ndarray, shape (...)
        ``ā_x = −s₁s₂``, ``ā_v = s₁ + s₂`` of the equivalent system (NaN when
        there is none).
    """

    method: str
    h: NDArray[np.float64]
    principal: NDArray[np.complex128]
    exact: NDArray[np.complex128]
    spectral_radius: NDArray[np.float64]
    stable: NDArray[np.bool_]
    amplitude_error: NDArray[np.float64]
    phase_error: NDArray[np.float64]
    numerical_frequency: NDArray[np.float64]
    numerical_damping_ratio: NDArray[np.float64]
    period_error: NDArray[np.float64]
    numerical_regime: NDArray[np.int8]
    regime_preserved: NDArray[np.bool_]
    exact_regime: NDArray[np.int8]
    rings_at_step_frequency: NDArray[np.bool_]
    equivalent_a_x: NDArray[np.float64]
    equivalent_a_v: NDArray[np.float64]

    def as_dict(self) -> dict[str, Any]:
        """The fields as a dict; regimes as labels (for JSON)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("numerical_regime", "exact_regime"):
            codes = np.asarray(out[key])
            labels = np.vectorize(regime_label, otypes=[object])(codes) if codes.size else codes
            out[key] = labels.tolist() if codes.ndim else str(labels)
        return out


# ---------------------------------------------------------------- roots of G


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


def _order_pair(g: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Order pairs like regimes.eigenvalues: Im > 0 first; for reals the larger first."""
    first, second = g[..., 0], g[..., 1]
    both_real = (first.imag == 0) & (second.imag == 0)
    swap = np.where(both_real, second.real > first.real, second.imag > first.imag)
    return np.where(swap[..., None], g[..., ::-1], g)


#: ``|λ| h`` at which the continuation starts (principal roots = nearest ``e^{t z}``)
_CONTINUATION_START = 1e-3
#: geometric growth of the continuation parameter per step
_CONTINUATION_GROWTH = 1.02
#: matrices per stacked ``eigvals`` call in the continuation (bounds the memory)
_EIGVALS_BATCH = 1 << 16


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
    n_max = int(math.ceil(math.log(1.0 / float(np.min(t0))) / log_growth)) + 2
    factors = np.array([_CONTINUATION_GROWTH**j for j in range(1, n_max + 1)])
    with np.errstate(divide="ignore"):
        n = np.ceil(np.log(1.0 / t0) / log_growth).astype(np.intp)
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
    t0 = np.minimum(1.0, _CONTINUATION_START / np.where(nu > 0, nu, 1.0))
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
                ratio = np.where(back > 0, (log_t_new - log_t[:c]) / np.where(back > 0, back, 1.0),
                                 0.0)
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


def _spectrum(
    integrator: Integrator,
    p: NDArray[np.float64],
    q: NDArray[np.float64],
    z: NDArray[np.complex128],
    *,
    continuation: bool = True,
) -> _Spectrum:
    """Principal roots, spectral radius and stability of one step; z = λh (..., 2)."""
    with np.errstate(all="ignore"):
        double_z = z[..., 0] == z[..., 1]
        r = integrator.stability_function(z)
        if r is not None:
            g = np.asarray(r, dtype=complex)
            rho = np.max(np.abs(g), axis=-1)
            rho = np.where(np.isnan(rho), np.inf, rho)
            on_circle = np.abs(g[..., 0]) >= 1.0 - 4.0 * _EPS
            stable = (rho <= 1.0 + 4.0 * _EPS) & ~(double_z & on_circle)
            return _Spectrum(g, rho, stable)
        roots = integrator.multistep_roots(z)
        if roots is not None:
            principal, spurious = (np.asarray(a, dtype=complex) for a in roots)
            rho = np.maximum(np.max(np.abs(principal), axis=-1), np.max(np.abs(spurious), axis=-1))
            rho = np.where(np.isnan(rho), np.inf, rho)
            on_circle = np.abs(principal[..., 0]) >= 1.0 - 4.0 * _EPS
            stable = (rho <= 1.0 + 4.0 * _EPS) & ~(double_z & on_circle)
            return _Spectrum(principal, rho, stable)
        g_matrix = integrator.unit_step_matrix(p, q)
        if integrator.state_size == 2:
            g, double, tol = _quadratic_roots(g_matrix, integrator.unit_step_determinant(p, q))
            rho = np.max(np.abs(g), axis=-1)
            rho = np.where(np.isnan(rho), np.inf, rho)
            on_circle = np.abs(g[..., 0]) >= 1.0 - tol
            stable = (rho <= 1.0 + tol) & ~(double & on_circle)
            return _Spectrum(g, rho, stable, tol[..., None])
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


# ---------------------------------------------------------------- metrics


def _metrics(
    method: str,
    h: NDArray[np.float64],
    z: NDArray[np.complex128],
    spectrum: _Spectrum,
    exact_regime: NDArray[np.int8],
) -> StepAnalysis:
    g = spectrum.principal
    with np.errstate(all="ignore"):
        exact = np.exp(z)
        modulus = np.abs(g)
        log_g = np.log(np.where(g == 0, 1.0, g)) + np.where(g == 0, -np.inf, 0.0)
        # a root on the unit circle to rounding is on it: no spurious growth or decay
        on_circle = np.abs(modulus - 1.0) <= spectrum.tolerance
        log_g = np.where(on_circle, 1j * log_g.imag, log_g)
        amplitude_error = np.expm1(np.log(modulus) - z.real)
        amplitude_error = np.where(modulus == 0, -1.0, amplitude_error)
        phase_error = np.remainder(np.angle(g) - z.imag + np.pi, 2.0 * np.pi) - np.pi
        phase_error = np.where(phase_error == -np.pi, np.pi, phase_error)

        is_real = g.imag == 0
        conjugate = ~is_real[..., 0] & (
            np.abs(g[..., 0] - np.conj(g[..., 1])) <= 8.0 * _EPS * modulus[..., 0]
        )
        real_pair = np.all(is_real & (g.real >= 0), axis=-1)
        equivalent = (conjugate | real_pair) & np.all(np.isfinite(g), axis=-1)
        ringing = ~equivalent

        l1, l2 = log_g[..., 0], log_g[..., 1]
        l2 = np.where(conjugate, np.conj(l1), l2)
        # the dimensionless equivalent system: ā_v h = l1 + l2, ā_x h² = −l1 l2
        bv = (l1 + l2).real
        bx = -(l1 * l2).real
        has_zero = np.any(g == 0, axis=-1) & equivalent
        finite = equivalent & ~has_zero & np.isfinite(bx) & np.isfinite(bv)
        regime = np.full(h.shape, STEP_RINGING, dtype=np.int8)
        if np.any(finite):
            regime[finite] = np.asarray(classify(bx[finite], bv[finite]), dtype=np.int8)
        # g = 0: an infinitely fast decaying root (s = −∞)
        other = np.where(g[..., 0] == 0, g[..., 1], g[..., 0]).real
        zero_regime = np.where(
            np.all(g == 0, axis=-1),
            Regime.CRITICAL,
            np.where(other > 1, Regime.ILL_POSED, Regime.OVERDAMPED),
        ).astype(np.int8)
        regime = np.where(has_zero, zero_regime, regime).astype(np.int8)

        # ω̄ h = √(l1 l2), ζ̄ = −(l1 + l2)/(2 ω̄ h); the ringing case uses the dominant root
        dominant = np.where(modulus[..., 0] >= modulus[..., 1], l1, log_g[..., 1])
        conj_w = np.abs(l1)
        real_w = np.sqrt(np.abs(l1.real)) * np.sqrt(np.abs(l2.real))
        wh = np.where(ringing, np.abs(dominant), np.where(conjugate, conj_w, real_w))
        zeta = np.where(
            ringing,
            -dominant.real / np.abs(dominant),
            np.where(conjugate, -l1.real / conj_w, -0.5 * (l1.real + l2.real) / real_w),
        )
        zeta = np.where(has_zero, np.where(np.all(g == 0, axis=-1), 1.0, np.inf), zeta) + 0.0
        wh = np.where(has_zero, np.inf, wh)
        numerical_frequency = wh / h
        equivalent_a_x = np.where(equivalent & ~has_zero, bx / h / h, np.nan)
        equivalent_a_v = np.where(equivalent & ~has_zero, bv / h, np.nan)

        # oscillation as the regimes say (a near-critical pair with a tiny imaginary part is not)
        oscillating = (Regime.UNDAMPED, Regime.UNDERDAMPED)
        exact_damped = np.where(
            np.isin(exact_regime, oscillating) | (exact_regime == Regime.ILL_POSED),
            np.abs(z[..., 0].imag),
            0.0,
        )
        numerical_damped = np.where(
            ringing,
            np.abs(dominant.imag),
            np.where(
                np.isin(regime, oscillating) | (regime == Regime.ILL_POSED),
                np.where(conjugate, np.abs(l1.imag), 0.0),
                0.0,
            ),
        )
        period_error = np.where(
            (exact_damped > 0) & (numerical_damped > 0),
            exact_damped / np.where(numerical_damped > 0, numerical_damped, 1.0) - 1.0,
            np.where(exact_damped > 0, np.inf, np.where(numerical_damped > 0, -1.0, 0.0)),
        )
    return StepAnalysis(
        method=method,
        h=h,
        principal=g,
        exact=exact,
        spectral_radius=spectrum.spectral_radius,
        stable=spectrum.stable,
        amplitude_error=amplitude_error,
        phase_error=phase_error,
        numerical_frequency=numerical_frequency,
        numerical_damping_ratio=zeta,
        period_error=period_error,
        numerical_regime=regime,
        regime_preserved=regime == exact_regime,
        exact_regime=exact_regime,
        rings_at_step_frequency=ringing,
        equivalent_a_x=equivalent_a_x,
        equivalent_a_v=equivalent_a_v,
    )


def _exact_regime(a_x: NDArray[np.float64], a_v: NDArray[np.float64]) -> NDArray[np.int8]:
    return np.asarray(classify(a_x, a_v), dtype=np.int8).reshape(np.shape(a_x))


def analyze_step(
    method: str | Integrator, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> StepAnalysis:
    """Accuracy, stability and regime fidelity of one step of ``method``.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`dampstab.integrators.METHODS` or an integrator object.
    h : array_like, shape (...)
        Step sizes, > 0.
    a_x, a_v : array_like, shape (...)
        The systems ``x'' = a_x x + a_v v``; broadcast with ``h``.
    **params
        The integrator's parameters.

    Returns
    -------
    StepAnalysis
        Arrays of the broadcast shape (per-root fields with a trailing axis 2).
        See the module docstring for every convention.

    Notes
    -----
    **Accuracy of the k = 3 roots at very large steps.** HHT and generalized-α
    take their roots from ``numpy.linalg.eigvals`` of the 3×3 step matrix. As
    ``ωh → ∞`` the characteristic polynomial of generalized-α tends to
    ``c(z)·Q(z)`` with ``c(z) = (1 − α_f)(z + ρ∞)`` and
    ``Q(z) = β(z + ρ∞)²`` -- a *triple* root at ``−ρ∞`` (HHT: a double
    root at ``−(1 + α)/(1 − α)``). At finite ``ωh`` the roots are
    ``z = −ρ∞ + w`` with ``w³ ≈ A(−ρ∞)/(p(1 − α_f)β)``,
    ``A(z) = ((1 − α_m)z + α_m)(z − 1)²``, ``p = −(ωh)²``: they sit only
    ``|w| ∝ (ωh)^{−2/3}`` apart. A perturbation ``ε`` of the matrix entries
    (rounding, ``ε ≈ eps``) moves such a cluster by ``ε^{1/3}`` (``ε^{1/2}``
    for HHT), so the computed roots carry an absolute error of about
    ``eps^{1/3} ≈ 6e-6`` once ``(ωh)^{−2/3}`` is that small. Measured against
    the exact roots (mpmath, exact rational parameters), generalized-α with
    ``ρ∞ = 0.8`` has a relative spectral-radius error of ~1e-12 at
    ``ωh = 1e4``, ~1e-9 at ``1e6``, 1.2e-6 at ``1e8``
    (``0.80000460`` against ``0.80000361``) and ~3e-6 at ``1e12``; with
    ``ρ∞ = 0`` (a cluster at 0) the *absolute* error is ~2e-7 at
    ``ωh = 1e8``, a few % of ρ. HHT's double root loses ``√eps``: ≲ 1e-7. No
    algorithm working from the floating-point matrix does better: the entries
    themselves are rounded, and even the rounding of ``α_m``, ``α_f``, ``β``,
    ``γ`` to doubles moves the exact radius at ``ωh = 1e8`` by 2.4e-7
    (relative). An accurate value needs the characteristic polynomial in the
    shifted variable ``w`` with the structural factor ``(z + ρ∞)³`` kept
    exact. ``stable`` is not affected (it comes from the Jury conditions on
    the polynomial's coefficients, and for ``ρ∞ < 1`` the cluster is well
    inside the unit circle); only the last digits of ``spectral_radius``, the
    principal roots and the metrics derived from them are.

    Examples
    --------
    >>> r = analyze_step("central_difference", 2.0, -1.0, 0.0)   # ωh = 2: defective −1
    >>> bool(r.stable), r.principal
    (False, array([-1.+0.j, -1.+0.j]))
    >>> r = analyze_step("trapezoidal", 0.1, -1.0, 0.0)
    >>> round(float(r.period_error), 6)                           # ≈ (ωh)²/12
    0.000833
    >>> analyze_step("trapezoidal", 1e8, -1.0, -2e6).rings_at_step_frequency.item()
    True
    """
    integrator = numeric(get(method, **params))
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    ax, av = np.broadcast_arrays(as_finite_array(a_x, "a_x"), as_finite_array(a_v, "a_v"))
    ax, av = np.broadcast_to(ax, h_arr.shape), np.broadcast_to(av, h_arr.shape)
    with np.errstate(all="ignore"):
        z = eigenvalues(ax, av) * h_arr[..., None]
        spectrum = _spectrum(integrator, p, q, z)
    return _metrics(integrator.name, h_arr, z, spectrum, _exact_regime(ax, av))


def analyze_matrix(
    g: ArrayLike, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, *, name: str = "matrix"
) -> StepAnalysis:
    """:func:`analyze_step` for a given 2×2 step matrix on ``(x, v)``.

    Useful to analyze a propagator from elsewhere; the exact
    :func:`dampstab.regimes.propagator` gives back ``ω_n`` and ``ζ``.

    Parameters
    ----------
    g : array_like, shape (..., 2, 2)
    h, a_x, a_v : array_like, shape (...)

    Examples
    --------
    >>> from dampstab.regimes import propagator
    >>> r = analyze_matrix(propagator(-4.0, -2.0, 0.3), 0.3, -4.0, -2.0)
    >>> round(float(r.numerical_frequency), 12), round(float(r.numerical_damping_ratio), 12)
    (2.0, 0.5)
    """
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    ax, av = np.broadcast_arrays(as_finite_array(a_x, "a_x"), as_finite_array(a_v, "a_v"))
    ax, av = np.broadcast_to(ax, h_arr.shape), np.broadcast_to(av, h_arr.shape)
    g_arr = np.asarray(g, dtype=float)
    with np.errstate(all="ignore"):
        # to the dimensionless state (x, h v)
        g_tilde = g_arr.copy()
        g_tilde[..., 0, 1] = g_arr[..., 0, 1] / h_arr
        g_tilde[..., 1, 0] = g_arr[..., 1, 0] * h_arr
        roots, double, tol = _quadratic_roots(g_tilde)
        rho = np.max(np.abs(roots), axis=-1)
        rho = np.where(np.isnan(rho), np.inf, rho)
        stable = (rho <= 1.0 + tol) & ~(double & (np.abs(roots[..., 0]) >= 1.0 - tol))
        z = eigenvalues(ax, av) * h_arr[..., None]
    return _metrics(
        name, h_arr, z, _Spectrum(roots, rho, stable, tol[..., None]), _exact_regime(ax, av)
    )


# ---------------------------------------------------------------- stability limits


def _systems(a_x: ArrayLike, a_v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ax = as_finite_array(a_x, "a_x")
    av = as_finite_array(a_v, "a_v")
    ax, av = np.broadcast_arrays(ax, av)
    return np.array(ax, dtype=float), np.array(av, dtype=float)


def _never_stable(ax: NDArray[np.float64], av: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Ill-posed or free, as :func:`~dampstab.regimes.classify` defines them."""
    return (ax > 0) | (av > 0) | ((ax == 0) & (av == 0))


def max_stable_step(
    method: str | Integrator, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> NDArray[np.float64] | float:
    """The largest ``h`` such that every step in ``(0, h)`` is stable.

    Parameters
    ----------
    method : str or Integrator
    a_x, a_v : array_like, shape (...)
        The systems; broadcast.
    **params
        The integrator's parameters.

    Returns
    -------
    ndarray, shape (...), or float
        ``inf`` where the method is unconditionally stable; ``0`` where no step
        is stable: ill-posed systems (a growing exact solution), the free system
        (its double root at 1 is defective for every ``h``, like the exact
        drift), or e.g. forward Euler and Heun on undamped ones.

    Notes
    -----
    Closed forms (documented on each integrator with their references) are
    used where they exist; they cost a few vectorized operations (a
    1000 × 1000 grid takes milliseconds). Elsewhere (HHT and generalized-α with
    damping) :func:`search_max_stable_step` runs.

    At the limit itself the step may be unstable (central difference at
    ``ω h = 2`` has a defective double root −1); the limit is a supremum.

    Examples
    --------
    >>> max_stable_step("central_difference", -1.0, 0.0)
    2.0
    >>> round(max_stable_step("newmark_linear", -1.0, 0.0) / 3**0.5, 12)   # 2√3
    2.0
    >>> max_stable_step("trapezoidal", -1.0, -0.1), max_stable_step("forward_euler", -1.0, 0.0)
    (inf, 0.0)
    """
    integrator = numeric(get(method, **params))
    ax, av = _systems(a_x, a_v)
    out = np.zeros(ax.shape)
    well = ~_never_stable(ax, av)
    if np.all(well):
        well = np.ones(ax.shape, dtype=bool)
    if np.any(well):
        ax_well, av_well = (ax, av) if np.all(well) else (ax[well], av[well])
        with np.errstate(all="ignore"):
            closed = integrator.closed_form_max_stable_step(ax_well, av_well)
        closed = (
            np.full(int(np.count_nonzero(well)), np.nan)
            if closed is None
            else np.asarray(closed, dtype=float)
        )
        missing = np.isnan(closed)
        if np.any(missing):
            closed = closed.copy()
            closed[missing] = search_max_stable_step(integrator, ax_well[missing], av_well[missing])
        if np.all(well):
            out = np.broadcast_to(closed, ax.shape).astype(float)
        else:
            out[well] = closed
    return out if out.ndim else float(out)


def search_max_stable_step(
    method: str | Integrator,
    a_x: ArrayLike,
    a_v: ArrayLike,
    *,
    points_per_decade: int = 16,
    scan: tuple[float, float] = (1e-6, 1e8),
    **params: Any,
) -> NDArray[np.float64] | float:
    """Numeric stability boundary: log scan and bisection on the stability predicate.

    Parameters
    ----------
    method : str or Integrator
    a_x, a_v : array_like, shape (...)
    points_per_decade : int, optional
        Density of the scan (an unstable island narrower than one scan interval
        could be missed).
    scan : (float, float), optional
        The scan covers ``h`` from ``scan[0]/max|λ|`` to ``scan[1]/min|λ|``
        (non-zero λ); stable throughout means ``inf``.
    **params

    Returns
    -------
    ndarray, shape (...), or float
        The last stable ``h`` of the first stable → unstable transition, to
        about 4 ulps; ``0`` if unstable at the start of the scan (and for
        ill-posed or free systems).

    Notes
    -----
    Fully vectorized: the loop runs over scan points and bisection steps, never
    over systems; resolved systems leave the working set. Used for the cases
    without a closed form and, in the tests, to check every closed form.
    """
    integrator = numeric(get(method, **params))
    ax, av = _systems(a_x, a_v)
    flat_x, flat_v = ax.reshape(-1), av.reshape(-1)
    out = np.zeros(flat_x.shape)
    index = np.flatnonzero(~_never_stable(flat_x, flat_v))
    if index.size:
        lam = eigenvalues(flat_x[index], flat_v[index])
        modulus = np.abs(lam)
        nu_max = np.max(modulus, axis=-1)
        nu_min = np.where(np.min(modulus, axis=-1) > 0, np.min(modulus, axis=-1), nu_max)
        log_lo = np.log(scan[0] / nu_max)
        log_hi = np.log(scan[1] / nu_min)
        n_points = (
            int(math.ceil(points_per_decade * float(np.max(log_hi - log_lo)) / math.log(10))) + 1
        )
        lower = np.full(index.size, np.nan)
        upper = np.full(index.size, np.nan)
        resolved = np.zeros(index.size, dtype=bool)
        previous = np.full(index.size, np.nan)
        active = np.arange(index.size)

        def stable_at(h: NDArray[np.float64], sel: NDArray[np.intp]) -> NDArray[np.bool_]:
            with np.errstate(all="ignore"):
                x, v = flat_x[index[sel]], flat_v[index[sel]]
                p = (h * x) * h
                q = h * v
                return _spectrum(integrator, p, q, lam[sel] * h[:, None], continuation=False).stable

        for j in range(n_points):
            if active.size == 0:
                break
            h = np.exp(
                log_lo[active] + (log_hi[active] - log_lo[active]) * (j / max(n_points - 1, 1))
            )
            ok = stable_at(h, active)
            fail = ~ok
            lower[active[fail]] = previous[active[fail]]
            upper[active[fail]] = h[fail]
            resolved[active[fail]] = True
            previous[active] = h
            active = active[ok]
        out_local = np.full(index.size, np.inf)
        bracket = np.flatnonzero(resolved & np.isfinite(lower))
        out_local[resolved & ~np.isfinite(lower)] = 0.0
        lo, hi = lower[bracket], upper[bracket]
        for _ in range(200):
            mid = np.sqrt(lo) * np.sqrt(hi)
            moving = (mid > lo) & (mid < hi)
            if not np.any(moving):
                break
            ok = stable_at(mid, bracket)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        out_local[bracket] = lo
        out[index] = out_local
    out = out.reshape(ax.shape)
    return out if out.ndim else float(out)
