"""Explicit Runge–Kutta methods from their Butcher tableaus, and stability functions ``R(z)``.

:class:`StabilityFunction` evaluates a rational ``R(z) = N(z)/D(z)`` the way the
analysis needs it (``R``, ``R − 1`` and ``|R|² − 1`` without cancellation, no
overflow); explicit Runge–Kutta methods take ``R`` from their tableau, other
methods whose ``G = R(hA)`` have it derived from their step
(:mod:`dampstab.integrators._derive`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from dampstab.integrators import _rk_rays
from dampstab.integrators._base import Integrator, register
from dampstab.regimes import eigenvalues

# ---------------------------------------------------------------- R(z)


def _horner(coefficients: tuple[float, ...], z: Any) -> Any:
    value = 0 * z
    for coefficient in coefficients[::-1]:
        value = value * z + coefficient
    return value


@dataclass(frozen=True)
class StabilityFunction:
    """``R(z) = N(z)/D(z)`` of a method with ``G = R(hA)`` on linear problems.

    Parameters
    ----------
    numerator, denominator : tuple of float
        Coefficients ascending in ``z``; ``denominator[0] = 1`` (``(1.0,)`` for a
        polynomial) and ``numerator[0] = 1`` (consistency: ``R(0) = 1``).
    ray : callable, optional
        ``cos θ ↦`` the coefficients ascending in ``τ`` (shape ``(..., 2s)``) of
        ``P(τ) = (|N(τe^{iθ})|² − |D(τe^{iθ})|²)/τ``. Default: from the float
        coefficients, ``c_n = Σ_{j+k=n} (n_j n_k − d_j d_k) T_{|j−k|}(cos θ)``
        (``T_m`` Chebyshev); the derivation passes its exact coefficients.
    """

    numerator: tuple[float, ...]
    denominator: tuple[float, ...] = (1.0,)
    ray: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None

    @property
    def degree(self) -> int:
        return max(len(self.numerator), len(self.denominator)) - 1

    def __call__(self, z: Any) -> NDArray[np.complex128]:
        """``R(z)`` (Horner; in polar form where that overflows).

        Where Horner's complex products overflow (``|z|^s`` beyond the float
        range, or ``z`` itself infinite: ``|λ|h`` overflowed) ``R`` is
        ``z^{n−d} Ñ(1/z)/D̃(1/z)`` (``Ñ``, ``D̃`` the reversed polynomials) with the
        modulus and phase combined as ``exp((n − d) ln|z| + ln|Ñ/D̃|)``,
        ``(n − d) arg z + arg(Ñ/D̃)``: an infinite modulus with a defined phase,
        never NaN (``R(i∞) = +∞`` for RK4).
        """
        num, den = self.numerator, self.denominator
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            value = _horner(num, z)
            if den != (1.0,):
                value = value / _horner(den, z)
        if np.all(np.isfinite(value)):
            return value
        z = np.asarray(z, dtype=complex)
        bad = ~np.isfinite(value)
        zb = z[bad]
        s = len(num) - len(den)
        with np.errstate(all="ignore"):
            modulus, angle = np.abs(zb), np.angle(zb)
            u = _polar(1.0 / modulus, -angle)
            tail = _horner(num[::-1], u)  # Σ n_{s−j} u^j
            if den != (1.0,):
                tail = tail / _horner(den[::-1], u)
            log_modulus = s * np.log(modulus) + np.log(np.abs(tail))
            value = np.array(value, dtype=complex)
            big = _polar(np.exp(log_modulus), s * angle + np.angle(tail))
            # a real z has a real R(z): no spurious ±inf imaginary part from sin(sπ) ≠ 0
            big = np.where(zb.imag == 0, big.real + 0j, big)
            value[bad] = big
        return value

    def increment(self, z: Any) -> Any:
        """``R(z) − 1 = (N − D)(z)/D(z)``, Horner without the (zero) constant term."""
        difference = [
            n - d
            for n, d in zip(
                self.numerator + (0.0,) * (self.degree + 1 - len(self.numerator)),
                self.denominator + (0.0,) * (self.degree + 1 - len(self.denominator)),
                strict=True,
            )
        ]
        value = _horner(tuple(difference[1:]), z) * z
        if self.denominator != (1.0,):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                value = value / _horner(self.denominator, z)
        return value

    def modulus_excess(self, z: Any) -> Any:
        """``|R(z)|² − 1 = τ P(τ)/|D(z)|²`` with the ray polynomial ``P`` (``τ = |z|``).

        Its coefficients carry no cancellation at small ``τ`` (exact zeros where
        the method is exact: the trapezoidal rule on the imaginary axis, RK4's
        ``τ⁶`` term), so the excess keeps its relative accuracy even where
        ``|R|`` rounds to 1 (Heun undamped: ``τ⁴/4``; RK4: ``−τ⁶/72``).
        """
        z = np.asarray(z, dtype=complex)
        tau = np.abs(z)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_theta = np.where(tau > 0, z.real / np.where(tau > 0, tau, 1.0), -1.0)
        coefficients = self.ray_polynomial(cos_theta)
        value = np.zeros(tau.shape)
        for i in range(coefficients.shape[-1] - 1, -1, -1):
            value = value * tau + coefficients[..., i]
        value = tau * value
        if self.denominator != (1.0,):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                value = value / np.abs(_horner(self.denominator, z)) ** 2
        return value

    def ray_polynomial(self, cos_theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coefficients (ascending, shape (..., 2s)) of ``P(τ) = (|N|² − |D|²)/τ`` on the ray."""
        if self.ray is not None:
            return self.ray(cos_theta)
        s = self.degree
        n = np.array(self.numerator + (0.0,) * (s + 1 - len(self.numerator)))
        d = np.array(self.denominator + (0.0,) * (s + 1 - len(self.denominator)))
        c = np.asarray(cos_theta, dtype=float)
        cheb = [np.ones_like(c), c]
        for _ in range(2, s + 1):
            cheb.append(2.0 * c * cheb[-1] - cheb[-2])
        coefficients = []
        for m in range(1, 2 * s + 1):
            total = np.zeros_like(c)
            for j in range(max(0, m - s), min(m, s) + 1):
                total = total + (n[j] * n[m - j] - d[j] * d[m - j]) * cheb[abs(2 * j - m)]
            coefficients.append(total)
        return np.stack(coefficients, axis=-1)


# ---------------------------------------------------------------- explicit Runge–Kutta


@dataclass(frozen=True)
class ExplicitRungeKutta(Integrator):
    """An explicit Runge–Kutta method given by its Butcher tableau.

    Applied to the first-order system ``(x, v)' = (v, a(x, v))``: stage ``i``
    has ``X_i = x + h Σ_j A_ij V_j``, ``V_i = v + h Σ_j A_ij K_j``,
    ``K_i = a(X_i, V_i)``; then ``x₁ = x + h Σ b_i V_i``, ``v₁ = v + h Σ b_i K_i``.

    On the linear oscillator ``G = R(hA)`` with the stability polynomial
    ``R(z) = Σ_j r_j z^j``, ``r_j = bᵀ A^{j−1} 1`` (:meth:`stability_polynomial`),
    the analysis hooks' :class:`StabilityFunction`. The stability limit is found
    exactly per eigenvalue as the first positive root of ``(|R(τ e^{iθ})|² − 1)/τ``
    (see :meth:`closed_form_max_stable_step`).

    Subclasses set the class variables ``tableau_a`` (tuple of rows) and
    ``tableau_b``.
    """

    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ()
    tableau_b: ClassVar[tuple[float, ...]] = ()

    def step(self, problem, state, h):
        x, v = state
        xs: list[Any] = []
        vs: list[Any] = []
        ks: list[Any] = []
        for row in self.tableau_a:
            xi, vi = x, v
            for coefficient, vj, kj in zip(row, vs, ks, strict=False):
                if coefficient != 0:
                    xi = xi + (coefficient * h) * vj
                    vi = vi + (coefficient * h) * kj
            xs.append(xi)
            vs.append(vi)
            ks.append(problem.acceleration(xi, vi))
        x1, v1 = x, v
        for weight, vi, ki in zip(self.tableau_b, vs, ks, strict=True):
            if weight != 0:
                x1 = x1 + (weight * h) * vi
                v1 = v1 + (weight * h) * ki
        return (x1, v1)

    def reference_amplification(self, h, a_x, a_v):
        """``G = R(hA)``, ``R(z) = 1 + Σ_j bᵀA^{j−1}1 z^j`` from the exact tableau (Hairer,
        Nørsett & Wanner I, §II.1; for ``R = Σ_{k≤s} z^k/k!``, Hairer & Wanner II, §IV.2)."""
        # sympy (kept off import dampstab), and _derive imports this module: an import cycle
        import sympy

        from dampstab.integrators._derive import exact_rational

        s = len(self.tableau_b)
        a = sympy.Matrix(
            s,
            s,
            lambda i, j: exact_rational(self.tableau_a[i][j]) if j < len(self.tableau_a[i]) else 0,
        )
        b = sympy.Matrix([[exact_rational(x) for x in self.tableau_b]])
        system = h * sympy.Matrix([[0, 1], [a_x, a_v]])
        g, power, ones = sympy.eye(2), sympy.eye(2), sympy.ones(s, 1)
        for j in range(1, s + 1):
            power = power * system
            g = g + (b * a ** (j - 1) * ones)[0, 0] * power
        return g

    def rational_stability_function(self) -> StabilityFunction:
        """``R(z)`` from the tableau (no sympy): the stability polynomial, and its ray
        polynomial with the coefficients of ``e^{2τ cos θ}`` up to the order."""
        return _tableau_stability_function(type(self))

    @classmethod
    def stability_polynomial(cls) -> NDArray[np.float64]:
        """Coefficients ``r_0, …, r_s`` of ``R(z) = Σ r_j z^j`` (``r_j = bᵀA^{j−1}1``)."""
        a = np.array([list(row) + [0.0] * (len(cls.tableau_b) - len(row)) for row in cls.tableau_a])
        b = np.array(cls.tableau_b)
        coefficients = [1.0]
        power = np.ones(len(b))
        for _ in range(len(b)):
            coefficients.append(float(b @ power))
            power = a @ power
        return np.array(coefficients)

    def closed_form_max_stable_step(self, a_x, a_v):
        """Exact per-eigenvalue limit ``h = τ*(θ)/|λ|``, minimized over both roots.

        Heun, explicit midpoint and RK4 (``R = Σ_{k≤s} z^k/k!``, ``s = 2, 4``) take
        ``τ*`` directly: Cardano's formula for ``s = 2``, one Newton step from a
        table for ``s = 4`` (:func:`dampstab.integrators._rk_rays.ray_limit`, about fifty
        vectorized operations per system, within 8 ulps of a 50-digit reference).
        Any other tableau scans its ray polynomial (:meth:`_scanned_max_stable_step`).

        Kept: Heun and midpoint nearly undamped are stable only below the
        boundary search's reach (``test_closed_form_limit_where_the_boundary_search_cannot_reach``),
        and the ray roots cost 10⁻⁴ of the search elsewhere.
        """
        degree = _rk_rays.truncated_exponential_degree(self.stability_polynomial())
        if degree is None:
            return self._scanned_max_stable_step(a_x, a_v)
        a_x, a_v = np.broadcast_arrays(np.asarray(a_x, dtype=float), np.asarray(a_v, dtype=float))
        limit, converged = _rk_rays.ray_limit(degree, a_x, a_v)
        if not np.all(converged):
            # not reached by any input tested; kept so that a wrong seed cannot give a wrong answer
            limit[~converged] = self._scanned_max_stable_step(a_x[~converged], a_v[~converged])
        return limit

    def _scanned_max_stable_step(self, a_x, a_v):
        """The limit from a scan of the ray polynomial, for any tableau.

        ``G = R(hA)`` has the roots ``R(hλ)``. Along the ray ``z = τ e^{iθ}``
        (``θ = arg λ``), ``|R(z)|² − 1 = Σ_{n≥1} c_n(cos θ) τ^n`` with
        ``c_n = Σ_{j+k=n} r_j r_k T_{|j−k|}(cos θ)`` (``T_m`` Chebyshev), so
        ``P(τ) = Σ c_n τ^{n−1}`` carries no cancellation at small τ; its first
        positive sign change is ``τ*``. For ``n ≤ order`` the coefficients equal
        those of ``e^{2τ cos θ}`` exactly, so undamped limits (``cos θ = 0``)
        see exact zeros: RK4 ``ωh < 2√2``, Heun and midpoint never stable
        (Hairer & Wanner, *Solving ODEs II*, §IV.2).
        """
        lam = eigenvalues(a_x, a_v)
        modulus = np.abs(lam)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_theta = np.where(modulus > 0, lam.real / np.where(modulus > 0, modulus, 1.0), -1.0)
        # τ* depends on cos θ only (−ζ for a complex pair, −1 for real roots): solve once per value
        unique, inverse = np.unique(cos_theta, return_inverse=True)
        ray = self.rational_stability_function().ray_polynomial(unique)
        tau = _first_sign_change(ray)[inverse].reshape(cos_theta.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_root = np.where(modulus > 0, tau / modulus, np.inf)
        return np.min(per_root, axis=-1)


@functools.cache
def _tableau_stability_function(cls: type[ExplicitRungeKutta]) -> StabilityFunction:
    r = cls.stability_polynomial()
    order = cls.order

    def ray(cos_theta: NDArray[np.float64]) -> NDArray[np.float64]:
        # the float tableau rounds r₂ = bᵀA1 of RK4 to 0.5 − 2⁻⁵⁴: a spurious (1 − 2r₂)τ² in
        # |R|²; up to the order the coefficients are those of e^{2τ cos θ} exactly
        generic = StabilityFunction(tuple(r)).ray_polynomial(cos_theta)
        c = np.asarray(cos_theta, dtype=float)
        for n in range(1, min(order, generic.shape[-1]) + 1):
            generic[..., n - 1] = (2.0 * c) ** n / math.factorial(n)
        return generic

    return StabilityFunction(tuple(float(x) for x in r), ray=ray)


def _polar(modulus: Any, phase: Any) -> NDArray[np.complex128]:
    """``modulus · e^{i phase}`` with an infinite modulus giving ±inf or 0 parts, never NaN."""
    with np.errstate(invalid="ignore", over="ignore"):
        c, s = np.cos(phase), np.sin(phase)
        re = np.where(c == 0, 0.0, modulus * c)
        im = np.where(s == 0, 0.0, modulus * s)
    out = np.empty(np.shape(re), dtype=complex)  # (re + 1j*im would make inf·0 = NaN)
    out.real, out.imag = re, im
    return out


def _first_sign_change(
    poly: NDArray[np.float64], *, points_per_decade: int = 24
) -> NDArray[np.float64]:
    """First τ > 0 where ``P(τ) = Σ poly[..., i] τ^i`` becomes positive (inf if never).

    ``P`` is evaluated by Horner's rule on a log grid from a lower bound of its
    smallest positive root (Cauchy: ``|τ| ≥ |a_0|/(|a_0| + max|a_i|)`` after
    removing zero low-order coefficients) up to an upper bound of its largest
    root, then the first sign change is bisected to full precision.
    """
    poly = np.asarray(poly, dtype=float)
    shape = poly.shape[:-1]
    flat = poly.reshape(-1, poly.shape[-1])
    n = flat.shape[0]
    degree = flat.shape[1] - 1
    nonzero = flat != 0
    has_any = nonzero.any(axis=1)
    low = np.where(has_any, np.argmax(nonzero, axis=1), 0)
    high = np.where(has_any, degree - np.argmax(nonzero[:, ::-1], axis=1), 0)
    rows = np.arange(n)
    a_low = np.abs(flat[rows, low])
    a_high = np.abs(flat[rows, high])
    a_max = np.max(np.abs(flat), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau_lo = np.where(has_any, 0.5 * a_low / (a_low + a_max), 1.0)
        tau_hi = np.where(has_any & (high > low), 2.0 * (1.0 + a_max / a_high), 1.0)
    tau_lo = np.clip(tau_lo, 1e-300, None)

    def evaluate(tau: NDArray[np.float64], idx: NDArray[np.intp]) -> NDArray[np.float64]:
        value = np.zeros_like(tau)
        for i in range(degree, -1, -1):
            value = value * tau + flat[idx, i]
        return value

    out = np.full(n, np.inf)
    positive_at_zero = flat[rows, low] > 0
    out[has_any & positive_at_zero] = 0.0
    active = np.flatnonzero(has_any & ~positive_at_zero & (high > low))
    if active.size:
        decades = np.log10(tau_hi[active] / tau_lo[active])
        m = int(np.ceil(points_per_decade * float(np.max(decades)))) + 2
        lo_log = np.log(tau_lo[active])
        span = np.log(tau_hi[active]) - lo_log
        previous = np.exp(lo_log)
        found = np.zeros(active.size, dtype=bool)
        lower = np.zeros(active.size)
        upper = np.zeros(active.size)
        with np.errstate(over="ignore", invalid="ignore"):
            for j in range(1, m):
                tau = np.exp(lo_log + span * (j / (m - 1)))
                crossed = ~found & (evaluate(tau, active) > 0)
                lower[crossed] = previous[crossed]
                upper[crossed] = tau[crossed]
                found |= crossed
                previous = tau
            sel = np.flatnonzero(found)
            lo_b, hi_b, idx = lower[sel], upper[sel], active[sel]
            for _ in range(200):
                mid = 0.5 * (lo_b + hi_b)
                if not np.any((mid > lo_b) & (mid < hi_b)):
                    break
                pos = evaluate(mid, idx) > 0
                hi_b = np.where(pos, mid, hi_b)
                lo_b = np.where(pos, lo_b, mid)
        out[idx] = hi_b
    return out.reshape(shape)


@register
@dataclass(frozen=True)
class Heun(ExplicitRungeKutta):
    """Heun's explicit second-order Runge–Kutta method (explicit trapezoidal)."""

    name: ClassVar[str] = "heun"
    description: ClassVar[str] = "Heun's RK2 (explicit, order 2)"
    order: ClassVar[int] = 2
    force_evaluations: ClassVar[int] = 2
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (1.0,))
    tableau_b: ClassVar[tuple[float, ...]] = (0.5, 0.5)


@register
@dataclass(frozen=True)
class Midpoint(ExplicitRungeKutta):
    """The explicit midpoint method (RK2)."""

    name: ClassVar[str] = "midpoint"
    description: ClassVar[str] = "explicit midpoint RK2 (order 2)"
    order: ClassVar[int] = 2
    force_evaluations: ClassVar[int] = 2
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (0.5,))
    tableau_b: ClassVar[tuple[float, ...]] = (0.0, 1.0)


@register
@dataclass(frozen=True)
class RK4(ExplicitRungeKutta):
    """The classic fourth-order Runge–Kutta method."""

    name: ClassVar[str] = "rk4"
    description: ClassVar[str] = "classic Runge-Kutta (explicit, order 4)"
    order: ClassVar[int] = 4
    force_evaluations: ClassVar[int] = 4
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0))
    tableau_b: ClassVar[tuple[float, ...]] = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)
