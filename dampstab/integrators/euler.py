"""The Euler family: forward, backward and symplectic Euler, and the implicit midpoint rule."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dampstab.integrators._base import (
    Integrator,
    _magnitudes,
    _reference_system,
    register,
)
from dampstab.integrators._problem import solve_stage
from dampstab.integrators.rk import ExplicitRungeKutta
from dampstab.regimes import eigenvalues

# ---------------------------------------------------------------- one-step explicit/implicit Euler


@register
@dataclass(frozen=True)
class ForwardEuler(ExplicitRungeKutta):
    """Forward (explicit) Euler on the first-order system: the one-stage Runge–Kutta method.

    ``x₁ = x₀ + h v₀``, ``v₁ = v₀ + h a(x₀, v₀)``.

    Notes
    -----
    On the linear oscillator ``G = I + hA``, with roots ``1 + λh``.
    """

    name: ClassVar[str] = "forward_euler"
    description: ClassVar[str] = "forward Euler (explicit, order 1)"
    order: ClassVar[int] = 1
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((),)
    tableau_b: ClassVar[tuple[float, ...]] = (1.0,)

    def reference_amplification(self, h, a_x, a_v):
        """``G = I + hA`` (Hairer & Wanner II, §IV.2)."""
        import sympy

        return sympy.eye(2) + h * _reference_system(a_x, a_v)

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = min over eigenvalues λ ≠ 0 of −2 Re λ / |λ|²``.

        ``|1 + hλ| ≤ 1`` along the ray ``hλ``: ``h ≤ −2 Re λ/|λ|²``. For a
        complex pair (``Re λ = a_v/2``, ``|λ|² = −a_x``) this is
        ``h = |a_v|/|a_x|``, i.e. ``ωh ≤ 2ζ`` (never stable undamped); for real
        roots ``h = 2/|λ_min| = 4/(|a_v| + √(a_v² + 4a_x))``. See Hairer &
        Wanner, *Solving ODEs II*, §IV.2.

        Kept because the derived path (the boundary search) cannot reach nearly
        undamped systems, stable only below ``ωh ≈ 2ζ``, under the start of its
        scan (``test_closed_form_limit_where_the_boundary_search_cannot_reach``).
        """
        # the eigenvalues are accurate at every scale (power-of-two scaling and an
        # error-free discriminant): a_v² + 4a_x itself overflows already at
        # a_v = −1e160, which made the limit 4/(|a_v| + inf) = 0
        kx, kv = _magnitudes(a_x, a_v)
        lam = eigenvalues(a_x, a_v)
        complex_pair = lam[..., 0].imag != 0
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            pair_limit = kv / np.where(complex_pair, kx, 1.0)
            fastest = np.max(np.abs(lam.real), axis=-1)
            real_limit = np.where(fastest > 0, 2.0 / np.where(fastest > 0, fastest, 1.0), np.inf)
        return np.where(complex_pair, pair_limit, real_limit) + 0.0  # + 0.0: no −0


@register
@dataclass(frozen=True)
class BackwardEuler(Integrator):
    """Backward (implicit) Euler on the first-order system.

    ``v₁ = v₀ + h a(x₁, v₁)``, ``x₁ = x₀ + h v₁``.

    Notes
    -----
    With ``y = a(x₁, v₁)``: ``v₁ = v₀ + h y``, ``x₁ = x₀ + h v₀ + h² y``, so the
    stage is ``cx = h²``, ``cv = h``. ``G = (I − hA)⁻¹``: L-stable.
    """

    name: ClassVar[str] = "backward_euler"
    description: ClassVar[str] = "backward Euler (implicit, L-stable, order 1)"
    order: ClassVar[int] = 1
    implicit: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1
    #: A-stable (Hairer & Wanner II, §IV.3)
    unconditionally_stable: ClassVar[bool] = True

    def step(self, problem, state, h):
        x, v = state
        x_pred = x + h * v
        y = solve_stage(problem, x_pred, v, h * h, h, linearize_at=(x, v))
        v1 = v + h * y
        return (x + h * v1, v1)

    def reference_amplification(self, h, a_x, a_v):
        """``G = (I − hA)⁻¹`` (Hairer & Wanner II, §IV.3)."""
        import sympy

        return (sympy.eye(2) - h * _reference_system(a_x, a_v)).inv()


@register
@dataclass(frozen=True)
class SymplecticEuler(Integrator):
    """Symplectic Euler, velocity first.

    ``v₁ = v₀ + h a(x₀, v₀)``, then ``x₁ = x₀ + h v₁``.
    """

    name: ClassVar[str] = "symplectic_euler"
    description: ClassVar[str] = "symplectic Euler, velocity first (explicit, order 1)"
    order: ClassVar[int] = 1
    symplectic: ClassVar[bool] = True

    def step(self, problem, state, h):
        x, v = state
        v1 = v + h * problem.acceleration(x, v)
        return (x + h * v1, v1)

    def reference_amplification(self, h, a_x, a_v):
        """``[[1 + h²a_x, h(1 + h a_v)], [h a_x, 1 + h a_v]]`` (Hairer, Lubich & Wanner,
        *Geometric Numerical Integration*, §I.1: ``v`` first, then ``x`` with ``v₁``)."""
        import sympy

        return sympy.Matrix([[1 + h**2 * a_x, h * (1 + h * a_v)], [h * a_x, 1 + h * a_v]])

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = 4 / (|a_v| + √(a_v² + 4|a_x|))``, i.e. ``ωh < 2(√(1+ζ²) − ζ)``.

        Derived from the Jury conditions on ``g² − T g + D`` with
        ``T = 2 + h²a_x + h a_v``, ``D = 1 + h a_v``: ``p(1) = −h²a_x ≥ 0``,
        ``|D| ≤ 1`` and ``p(−1) = 4 + h²a_x + 2h a_v ≥ 0`` (the binding one);
        undamped this is the classic ``ωh < 2`` (Hairer, Lubich & Wanner,
        *Geometric Numerical Integration*, §I.1).

        Kept (the derived path is the boundary search on the step's analysis, which
        agrees to rounding): a few vectorized operations instead of the search's
        scan, 10⁴ systems in under 10 ms against seconds
        (``test_closed_form_limit_is_the_search_at_a_fraction_of_its_cost``).
        """
        kx, kv = _magnitudes(a_x, a_v)
        # halved (2/(|a_v|/2 + √((a_v/2)² + |a_x|))) so that |a_v| near the float
        # maximum does not overflow the denominator
        with np.errstate(divide="ignore"):
            return 2.0 / (0.5 * kv + np.hypot(0.5 * kv, np.sqrt(kx)))


@register
@dataclass(frozen=True)
class SymplecticEulerX(SymplecticEuler):
    """Symplectic Euler, position first.

    ``x₁ = x₀ + h v₀``, then ``v₁ = v₀ + h a(x₁, v₀)``. Its characteristic
    polynomial equals that of :class:`SymplecticEuler`, so is its stability limit.
    """

    name: ClassVar[str] = "symplectic_euler_x"
    description: ClassVar[str] = "symplectic Euler, position first (explicit, order 1)"

    def step(self, problem, state, h):
        x, v = state
        x1 = x + h * v
        return (x1, v + h * problem.acceleration(x1, v))

    def reference_amplification(self, h, a_x, a_v):
        """``[[1, h], [h a_x, 1 + h²a_x + h a_v]]`` (Hairer, Lubich & Wanner, §I.1)."""
        import sympy

        return sympy.Matrix([[1, h], [h * a_x, 1 + h**2 * a_x + h * a_v]])


@register
@dataclass(frozen=True)
class SymplecticEulerImplicitDamping(Integrator):
    """Symplectic Euler with the velocity treated implicitly.

    ``v₁ = v₀ + h a(x₀, v₁)``, then ``x₁ = x₀ + h v₁``: explicit in position,
    implicit in velocity (a solve with ``I − h ∂a/∂v``; the stage has ``cx = 0``,
    ``cv = h``).
    """

    name: ClassVar[str] = "symplectic_euler_implicit_damping"
    description: ClassVar[str] = "symplectic Euler, damping implicit (order 1)"
    order: ClassVar[int] = 1
    symplectic: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1
    #: ``v₁ = v + h y`` cancels for strong damping (``1 + q/(1 − q)``); the derived,
    #: collected ``G̃`` does not (``test_amplification_matrix_accurate_at_stiff_steps``)
    collected_unit_step: ClassVar[bool] = True

    def step(self, problem, state, h):
        x, v = state
        y = solve_stage(problem, x, v, 0, h)
        v1 = v + h * y
        return (x + h * v1, v1)

    def reference_amplification(self, h, a_x, a_v):
        """``[[1 + h²a_x/m, h/m], [h a_x/m, 1/m]]``, ``m = 1 − h a_v`` (the velocity
        update ``(1 − h a_v) v₁ = v₀ + h a_x x₀`` solved by hand, then ``x₁ = x₀ + h v₁``)."""
        import sympy

        m = 1 - h * a_v
        return sympy.Matrix([[1 + h**2 * a_x / m, h / m], [h * a_x / m, 1 / m]])

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = (|a_v| + √(a_v² + 4|a_x|)) / |a_x|``, i.e. ``ωh < 2(ζ + √(1+ζ²))``.

        Jury conditions on ``g² − T g + D`` with ``D = 1/(1 − h a_v)`` (≤ 1),
        ``p(1) ∝ −h²a_x ≥ 0`` and ``p(−1) ∝ 4 − 2h a_v + h²a_x ≥ 0`` (binding):
        damping raises the limit; unbounded when ``a_x = 0``.

        Kept (the derived path is the boundary search on the step's analysis, which
        agrees to rounding): a few vectorized operations instead of the search's
        scan, 10⁴ systems in under 10 ms against seconds
        (``test_closed_form_limit_is_the_search_at_a_fraction_of_its_cost``).
        """
        kx, kv = _magnitudes(a_x, a_v)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # halved numerator: no overflow for |a_v| near the float maximum
            half = (0.5 * kv + np.hypot(0.5 * kv, np.sqrt(kx))) / np.where(kx == 0, 1.0, kx)
            return np.where(kx == 0, np.inf, 2.0 * half)


@register
@dataclass(frozen=True)
class ImplicitMidpoint(Integrator):
    """The implicit midpoint rule.

    ``x₁ = x₀ + h v_m``, ``v₁ = v₀ + h a(x_m, v_m)`` with midpoint values
    ``x_m = (x₀ + x₁)/2``, ``v_m = (v₀ + v₁)/2``.

    Notes
    -----
    With ``y = a(x_m, v_m)``: ``v_m = v₀ + h/2 y``, ``x_m = x₀ + h/2 v₀ + h²/4 y``
    (stage ``cx = h²/4``, ``cv = h/2``), then ``v₁ = v₀ + h y``,
    ``x₁ = x₀ + h v₀ + h²/2 y``. Symplectic, A-stable; on linear problems the
    same G as the trapezoidal rule.
    """

    name: ClassVar[str] = "implicit_midpoint"
    description: ClassVar[str] = "implicit midpoint (symplectic, A-stable, order 2)"
    order: ClassVar[int] = 2
    implicit: ClassVar[bool] = True
    symplectic: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1
    #: A-stable (Hairer & Wanner II, §IV.3)
    unconditionally_stable: ClassVar[bool] = True

    def step(self, problem, state, h):
        x, v = state
        y = solve_stage(problem, x + (h / 2) * v, v, h * h / 4, h / 2, linearize_at=(x, v))
        return (x + h * v + (h * h / 2) * y, v + h * y)

    def reference_amplification(self, h, a_x, a_v):
        """``G = (I − hA/2)⁻¹(I + hA/2)`` (Hairer, Lubich & Wanner, §I.1)."""
        import sympy

        a = _reference_system(a_x, a_v)
        return (sympy.eye(2) - h * a / 2).inv() * (sympy.eye(2) + h * a / 2)
