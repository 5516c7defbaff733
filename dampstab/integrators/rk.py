"""Explicit Runge–Kutta methods from their Butcher tableaus, and their ``R(z)``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from dampstab import _rk_rays
from dampstab.integrators._base import (
    Integrator,
    register,
)
from dampstab.regimes import eigenvalues

# ---------------------------------------------------------------- explicit Runge–Kutta


@dataclass(frozen=True)
class ExplicitRungeKutta(Integrator):
    """An explicit Runge–Kutta method given by its Butcher tableau.

    Applied to the first-order system ``(x, v)' = (v, a(x, v))``: stage ``i``
    has ``X_i = x + h Σ_j A_ij V_j``, ``V_i = v + h Σ_j A_ij K_j``,
    ``K_i = a(X_i, V_i)``; then ``x₁ = x + h Σ b_i V_i``, ``v₁ = v + h Σ b_i K_i``.

    On the linear oscillator ``G = R(hA)`` with the stability polynomial
    ``R(z) = Σ_j r_j z^j``, ``r_j = bᵀ A^{j−1} 1`` (:meth:`stability_polynomial`).
    The stability limit is found exactly per eigenvalue as the first positive
    root of ``(|R(τ e^{iθ})|² − 1)/τ`` (see :meth:`closed_form_max_stable_step`).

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

    def stability_function(self, z):
        """``R(z) = Σ r_j z^j`` (Horner; in polar form where that overflows).

        Where Horner's complex products overflow (``|z|^s`` beyond the float
        range, or ``z`` itself infinite: ``|λ|h`` overflowed) ``R`` is
        ``z^s Σ r_{s−j} z^{−j}`` with the modulus and phase combined as
        ``exp(s ln|z| + ln|Σ …|)``, ``s arg z + arg Σ …``: an infinite modulus
        with a defined phase, never NaN (``R(i∞) = +∞`` for RK4).
        """
        r = self.stability_polynomial()
        with np.errstate(over="ignore", invalid="ignore"):
            value = 0 * z
            for coefficient in r[::-1]:
                value = value * z + coefficient
        if np.all(np.isfinite(value)):
            return value
        z = np.asarray(z, dtype=complex)
        bad = ~np.isfinite(value)
        zb = z[bad]
        s = len(r) - 1
        with np.errstate(all="ignore"):
            modulus, angle = np.abs(zb), np.angle(zb)
            u = _polar(1.0 / modulus, -angle)
            tail = 0 * u
            for coefficient in r:  # Σ r_{s−j} u^j, Horner from r_0
                tail = tail * u + coefficient
            log_modulus = s * np.log(modulus) + np.log(np.abs(tail))
            value = np.array(value, dtype=complex)
            big = _polar(np.exp(log_modulus), s * angle + np.angle(tail))
            # a real z has a real R(z): no spurious ±inf imaginary part from sin(sπ) ≠ 0
            big = np.where(zb.imag == 0, big.real + 0j, big)
            value[bad] = big
        return value

    def stability_function_increment(self, z):
        """``R(z) − 1 = z (r₁ + r₂ z + …)`` (Horner without the constant term)."""
        r = self.stability_polynomial()
        value = 0 * z
        for coefficient in r[:0:-1]:
            value = value * z + coefficient
        return value * z

    def stability_modulus_excess(self, z):
        """``|R(z)|² − 1 = τ P(τ)`` with the ray polynomial ``P`` (``τ = |z|``).

        Its low-order coefficients are those of ``e^{2τ cos θ}`` exactly, so
        the excess keeps its relative accuracy at small ``τ`` even on the
        imaginary axis (Heun undamped: ``τ⁴/4``; RK4: ``−τ⁶/72``).
        """
        z = np.asarray(z, dtype=complex)
        tau = np.abs(z)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_theta = np.where(tau > 0, z.real / np.where(tau > 0, tau, 1.0), -1.0)
        coefficients = self._ray_polynomial(cos_theta)
        value = np.zeros(tau.shape)
        for i in range(coefficients.shape[-1] - 1, -1, -1):
            value = value * tau + coefficients[..., i]
        return tau * value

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
        table for ``s = 4`` (:func:`dampstab._rk_rays.ray_limit`, about fifty
        vectorized operations per system, within 8 ulps of a 50-digit reference).
        Any other tableau scans its ray polynomial (:meth:`_scanned_max_stable_step`).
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
        tau = _first_sign_change(self._ray_polynomial(unique))[inverse].reshape(cos_theta.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_root = np.where(modulus > 0, tau / modulus, np.inf)
        return np.min(per_root, axis=-1)

    def _ray_polynomial(self, cos_theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coefficients (ascending, shape (..., 2s)) of ``P(τ) = (|R(τe^{iθ})|² − 1)/τ``."""
        r = self.stability_polynomial()
        s = len(r) - 1
        c = np.asarray(cos_theta, dtype=float)
        cheb = [np.ones_like(c), c]
        for _ in range(2, s + 1):
            cheb.append(2.0 * c * cheb[-1] - cheb[-2])
        coefficients = []
        for n in range(1, 2 * s + 1):
            if n <= self.order:
                coefficients.append((2.0 * c) ** n / math.factorial(n))
                continue
            total = np.zeros_like(c)
            for j in range(max(0, n - s), min(n, s) + 1):
                total = total + r[j] * r[n - j] * cheb[abs(2 * j - n)]
            coefficients.append(total)
        return np.stack(coefficients, axis=-1)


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
