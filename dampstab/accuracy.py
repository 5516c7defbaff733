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
* **Roots from g − 1.** At small steps ``g = 1 + O(h)`` rounds to 1, and the
  pair then looks like a defective double root at 1. Every method therefore
  works with ``w = g − 1`` computed without that cancellation:
  ``R(z) − 1`` (Runge–Kutta type, from the stability polynomial without its
  constant term), BDF2's principal root minus 1 in closed form, and for the
  Newmark family, the symplectic Euler variants, HHT and generalized-α the
  characteristic polynomial of ``G̃ − I`` in ``w``, whose coefficients are
  exact linear forms in ``(1, p, q)`` (derived from the step with sympy,
  :meth:`~dampstab.integrators.Integrator.increment_polynomial`). Then
  ``ln|g|`` is ``log1p``-accurate and ``s = ln(g)/h`` gives ``ω̄``, ``ζ̄`` to
  full relative accuracy at ``ωh = 1e-16`` as at ``ωh = 1``.
* **Stability.** ρ ≤ 1 with every unit-modulus root simple; a double root on
  the unit circle (central difference at ``ωh = 2``, any method on the free
  system) is unstable. It is decided without rounding the roots to the circle:
  Runge–Kutta-type methods from ``|R(z)|² − 1`` in a cancellation-free form
  (for explicit RK the ray polynomial, so RK4 undamped is stable and Heun
  undamped unstable at every small step, as :func:`max_stable_step` says);
  BDF2 from ``ln|g|`` with its rounding tolerance; the k = 2 matrix methods
  from the Jury conditions on ``g² − Tg + D`` evaluated as compensated exact
  linear forms (a near-double pair, known only to ~√eps, cannot flip the
  verdict; one ulp either side of ``ωh = 2`` is decided exactly); k = 3 from
  the Jury conditions on the cubic (the simple-root test only for the free
  system), which the numeric boundary search evaluates cheaply. So every
  ``h`` in ``(0, max_stable_step)`` is stable (a test checks random damped
  systems from ``1e-15 h_max`` up).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, finite_arrays
from dampstab.integrators import Integrator, dimensionless_step, get, numeric
from dampstab.regimes import DEFAULT_CRITICAL_RTOL, Regime, classify, eigenvalues

__all__ = [
    "MAX_CONTINUATION_SOLVES",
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
    from dampstab.regimes import discriminant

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
        pair_log = np.where(pair_small, 0.5 * np.log1p(np.where(pair_small, pair_excess, 0.0)),
                            np.log(np.abs(g[..., 0])))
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
        jury_forms = np.stack([c[0], 4.0 * c[2] - 2.0 * c[1] + c[0], c[0] - c[1],
                               2.0 * c[2] + c[0] - c[1]])
        values, bounds = _compensated_linear_forms(jury_forms, p, q)
        e2 = forms[..., 2][..., None]
        values = values / e2
        slack = (bounds + 2.0 * _EPS * np.abs(values * e2)) / np.abs(e2)
        p_one, p_minus_one, d_minus_one, d_plus_one = (values[..., i] for i in range(4))
        t_one, t_minus_one, t_d, t_dp = (slack[..., i] for i in range(4))
        jury = (p_one >= -t_one) & (p_minus_one >= -t_minus_one) & (d_minus_one <= t_d) & (
            d_plus_one >= -t_dp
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
    return _Spectrum(principal, rho, stable & finite & ~free & representable, tol,
                     log_modulus=log_mod, discriminant=disc)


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
            & np.isfinite(c0) & np.isfinite(c1) & np.isfinite(c2)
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
        if spectrum.log_modulus is None:
            # a root on the unit circle to rounding is on it: no spurious growth or decay
            on_circle = np.abs(modulus - 1.0) <= spectrum.tolerance
            log_modulus = np.log(modulus)
        else:
            # ln|g| from g − 1 (log1p): accurate at steps where g rounds to 1
            log_modulus = np.where(g == 0, -np.inf, spectrum.log_modulus)
            on_circle = np.abs(log_modulus) <= spectrum.tolerance
            log_modulus = np.where(on_circle, 0.0, log_modulus)
            log_g = log_modulus + 1j * np.angle(g)
        log_g = np.where(on_circle, 1j * log_g.imag, log_g)
        amplitude_error = np.expm1(log_modulus - z.real)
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
        if spectrum.discriminant is not None:
            # the sign of the equivalent system's discriminant (l₁ − l₂)² is that of the
            # pair's discriminant in w = g − 1, which is computed without the cancellation
            # of the near-double roots themselves (known only to ~√(eps|g|)); critical
            # within the rtol classify uses for the exact system
            disc, disc_size = spectrum.discriminant
            by_disc = np.where(
                np.abs(disc) <= DEFAULT_CRITICAL_RTOL * disc_size,
                Regime.CRITICAL,
                np.where(disc < 0, Regime.UNDERDAMPED, Regime.OVERDAMPED),
            ).astype(np.int8)
            damped = finite & np.isin(regime, (Regime.UNDERDAMPED, Regime.CRITICAL,
                                               Regime.OVERDAMPED)) & (bx < 0) & ~np.isnan(disc)
            regime = np.where(damped, by_disc, regime).astype(np.int8)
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
        # −Re s/|s| = −cos(arg s), also where s is infinite (g overflowed: R(z) = ∞)
        dominant_zeta = np.where(np.isfinite(dominant), -dominant.real / np.abs(dominant),
                                 -np.cos(np.angle(dominant)))
        zeta = np.where(
            ringing,
            dominant_zeta,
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
    **The numerical regime near critical damping.** A near-double pair of
    roots is determined from the matrix only to ``~√(eps|g|)``; classifying
    ``s = ln(g)/h`` from such roots made the regime a coin toss near ζ = 1
    (HHT at ζ = 1 read under-, over- and critically damped in turn as ``h``
    varied). The sign of the equivalent system's discriminant
    ``(ln g₁ − ln g₂)²`` is that of the pair's discriminant in ``w = g − 1``,
    ``Δ = b² − 4c`` of the monic ``w² + bw + c`` (k = 2: the method's
    quadratic; k = 3: the cubic with the spurious root deflated; both from
    exact linear-form coefficients and computed as in
    :func:`dampstab.regimes.discriminant`). The rule is that of
    :func:`~dampstab.regimes.classify` for the exact system, with the same
    ``rtol`` (:data:`~dampstab.regimes.DEFAULT_CRITICAL_RTOL`)::

        critical       if |Δ| ≤ rtol · (b² + 4|c|)
        under-damped   if Δ < 0,    over-damped if Δ > 0

    (for a positive real or conjugate principal pair; undamped, ill-posed and
    step-ringing are decided as before). At small ``ωh``, ``Δ ≈ h²(a_v² +
    4a_x)`` plus the method's splitting of the double root, which is of
    relative size ``O(ωh)`` (first-order and HHT/generalized-α at
    ``ρ∞ < 1``) or ``O((ωh)²)``: an exactly critical system stays critical
    while that splitting is below ``rtol`` (``ωh ≲ 1e-12`` resp. ``1e-6``)
    and reads over-damped above, monotonically in ``h``; ``period_error`` is
    0 in both (no oscillation). For Runge–Kutta-type methods and BDF2 the
    principal roots are ``R(λᵢh)`` of the accurately computed eigenvalues and
    ``classify`` of the equivalent system applies directly.

    **Extreme scales and undefined cases.** ``z = λh`` comes from the
    accurate eigenvalues; ``R(z)`` that overflows is reported as an infinite
    root with its phase (RK4: ``R(−1e300) = +∞``; then ``spectral_radius`` is
    inf, ``stable`` False, ``ζ̄ = −cos arg s``), never NaN. NaN remains only
    where a quantity is not defined in floating point: ``exact``/``phase_error``
    when ``|Im λh|`` overflows (the phase ``Im λh mod 2π`` of ``e^{λh}`` is
    not representable, e.g. ``h = 1e308``, ``a_x = −1e300``);
    ``equivalent_a_x``/``equivalent_a_v`` when there is no real equivalent
    system (documented above); and for the matrix methods (k = 2 Newmark
    family and symplectic Euler, HHT, generalized-α) when ``h²a_x`` or
    ``h a_v`` itself overflows (``ωh ≳ 1.3e154``): the step matrix is not
    representable, and ``principal``, ``spectral_radius`` and the metrics are
    NaN, ``stable`` False; likewise the roots of the implicit ``R(z)`` methods
    (trapezoidal, implicit midpoint) and BDF2 when ``λh`` itself overflows
    (``|λ|h > 1.8e308``; explicit Runge–Kutta then gives ``R = ∞`` as above).
    Small principal roots of a complex pair (``|g| ≪ 1``) are accurate to
    ``eps`` absolutely, small real ones relatively (from ``det G``).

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
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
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
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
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
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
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
    1000 × 1000 grid takes milliseconds). Every registered method has one
    (HHT and generalized-α: unconditionally stable, proved from the Jury
    conditions, see :meth:`dampstab.integrators.HHT.closed_form_max_stable_step`);
    :func:`search_max_stable_step` runs only for integrators without one.

    Heun, explicit midpoint and RK4 take the root of their ray polynomial
    directly (Cardano's formula, resp. one Newton step from a table; see
    :meth:`dampstab.integrators.ExplicitRungeKutta.closed_form_max_stable_step`),
    about fifty vectorized operations per system; other explicit Runge–Kutta
    tableaux scan that polynomial.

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
