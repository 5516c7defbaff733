"""Newmark's family and the α methods (HHT-α, generalized-α)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from dampstab.integrators._base import (
    Integrator,
    _first_root_of_quadratic,
    _keep_number,
    _magnitudes,
    _reference_solution,
    register,
)
from dampstab.integrators._problem import SecondOrderProblem, _is_zero, solve_stage

# ---------------------------------------------------------------- the Newmark / α family


class _ByParameters:
    """Metadata that depends on the parameters: computed on an instance; on the
    class (registry, docs, CLI) the value for the default parameters."""

    def __init__(self, compute: Any, *, default: Any) -> None:
        self.compute, self.default = compute, default

    def __get__(self, instance: Any, owner: Any = None) -> Any:
        return self.default if instance is None else self.compute(instance)


def _alpha_core(
    problem: SecondOrderProblem,
    x: Any,
    v: Any,
    a: Any,
    h: Any,
    beta: Any,
    gamma: Any,
    alpha_m: Any,
    alpha_f: Any,
    *,
    consistent: bool = False,
) -> tuple[Any, Any, Any]:
    """One step of the generalized-α family from ``(x, v, a)``; returns ``(x₁, v₁, a₁)``.

    Newmark's update ``x₁ = x̂ + βh² a₁``, ``v₁ = v̂ + γh a₁`` with
    ``x̂ = x + h v + h²(½ − β) a``, ``v̂ = v + h(1 − γ) a``, and the balance
    ``(1 − α_m) a₁ + α_m a = a((1 − α_f) x₁ + α_f x, (1 − α_f) v₁ + α_f v)``.
    The unknown ``z = (1 − α_m) a₁ + α_m a`` satisfies the stage equation
    ``z = a(x̃ + cx z, ṽ + cv z)`` with ``cx = κβh²``, ``cv = κγh``,
    ``κ = (1 − α_f)/(1 − α_m)``. Newton starts from the stage linearized at ``(x, v)``
    (with ``a`` as ``a(x, v)`` when ``consistent``; HHT's ``a`` is algorithmic).
    """
    h2 = h * h
    x_hat = x + h * v + (h2 * (1 - 2 * beta) / 2) * a
    v_hat = v + (h * (1 - gamma)) * a
    # β = 0 (central difference) is explicit in x: cx is exactly 0, even where h² overflows
    beta_h2 = 0 if _is_zero(beta) else beta * h2
    # central difference (β = 0) is explicit in position: its stage solves for the velocity
    # at the known new position, which the solve cannot move across a spring; it keeps the
    # plain start (and stays an explicit method: no linearization, no extra factorization)
    start = None if _is_zero(beta) else ((x, v, a) if consistent else (x, v))
    if _is_zero(alpha_m) and _is_zero(alpha_f):  # Newmark: z = a₁
        a1 = solve_stage(problem, x_hat, v_hat, beta_h2, gamma * h, guess=a, linearize_at=start)
    else:
        kappa = (1 - alpha_f) / (1 - alpha_m)
        shift = alpha_m / (1 - alpha_m)
        x_tilde = (1 - alpha_f) * (x_hat - (beta * h2 * shift) * a) + alpha_f * x
        v_tilde = (1 - alpha_f) * (v_hat - (gamma * h * shift) * a) + alpha_f * v
        z = solve_stage(
            problem,
            x_tilde,
            v_tilde,
            kappa * beta * h2,
            kappa * gamma * h,
            guess=a,
            linearize_at=start,
        )
        a1 = (z - alpha_m * a) / (1 - alpha_m)
    return (x_hat + beta_h2 * a1, v_hat + (gamma * h) * a1, a1)


@register
@dataclass(frozen=True)
class Newmark(Integrator):
    """Newmark's method with consistent acceleration (state ``(x, v)``).

    Each step evaluates ``a_n = a(x_n, v_n)``, then solves
    ``a₁ = a(x̂ + βh² a₁, v̂ + γh a₁)`` (the stage with ``cx = βh²``, ``cv = γh``)
    and sets ``x₁ = x̂ + βh² a₁``, ``v₁ = v̂ + γh a₁``.

    Parameters
    ----------
    beta : float, in [0, 1]
        Default ¼ (average acceleration, the trapezoidal rule).
    gamma : float, in [0, 1]
        Default ½. Second order iff ``γ = ½``; ``γ > ½`` adds numerical damping,
        ``γ < ½`` negative damping.

    Notes
    -----
    ``β = 0`` is explicit in position (central difference). Stability on the
    undamped oscillator: unconditional for ``2β ≥ γ ≥ ½``, otherwise
    ``ωh < Ω_crit = 1/√(γ/2 − β)`` (Hughes [1]_, Table 9.1.1); the damped limit
    is :meth:`closed_form_max_stable_step`.

    The state is ``(x, v)``, so ``a_n`` is re-evaluated every step: two force
    evaluations per step on a linear problem (carrying ``a₁`` forward, as HHT
    does in its ``(x, v, a)`` state, would save one). In floating point the
    predictor–corrector form loses ``|h²a_x|·eps`` absolutely at very stiff
    steps; :meth:`unit_step_matrix` evaluates the same map in closed form.

    References
    ----------
    .. [1] T. J. R. Hughes, *The Finite Element Method: Linear Static and Dynamic
       Finite Element Analysis*, Dover, 2000, §9.1.
    .. [2] N. M. Newmark, "A method of computation for structural dynamics",
       J. Eng. Mech. Div. ASCE 85 (1959) 67-94.
    """

    beta: float = 0.25
    gamma: float = 0.5

    name: ClassVar[str] = "newmark"
    description: ClassVar[str] = "Newmark (beta, gamma); default average acceleration"
    force_evaluations: ClassVar[int] = 2
    linear_solves: ClassVar[int] = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "beta", _keep_number(self.beta, "beta", 0.0, 1.0))
        object.__setattr__(self, "gamma", _keep_number(self.gamma, "gamma", 0.0, 1.0))

    #: 2 if γ = ½, else 1
    order = _ByParameters(lambda self: 2 if self.gamma == 0.5 else 1, default=2)
    #: β > 0 (β = 0 is explicit in position)
    implicit = _ByParameters(lambda self: self.beta != 0, default=True)
    #: β = 0, γ = ½ only (central difference; Simo, Tarnow & Wong 1992)
    symplectic = _ByParameters(lambda self: self.beta == 0 and self.gamma == 0.5, default=False)
    #: 2β ≥ γ ≥ ½ (Hughes 2000, Table 9.1.1; damped too, see closed_form_max_stable_step)
    unconditionally_stable = _ByParameters(
        lambda self: 2 * self.beta >= self.gamma >= 0.5, default=True
    )
    #: stepping the unit states through the predictor–corrector form builds
    #: ``x̂ = 1 + (½ − β)p`` and cancels it against ``βh²a₁``, losing ``|p|·eps``
    #: absolutely (every digit at ``ωh = 1e8``); the derived ``G̃``, collected over
    #: ``m = 1 − βp − γq``, has no such cancellation
    #: (``test_amplification_matrix_accurate_at_stiff_steps``)
    collected_unit_step: ClassVar[bool] = True
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({}, {"beta": 0.3, "gamma": 0.6})

    def step(self, problem, state, h):
        x, v = state
        a = problem.acceleration(x, v)
        x1, v1, _ = _alpha_core(problem, x, v, a, h, self.beta, self.gamma, 0, 0, consistent=True)
        return (x1, v1)

    def reference_amplification(self, h, a_x, a_v):
        """Newmark's two equations (Hughes 2000, (9.1.1)–(9.1.3)) solved for ``(x₁, v₁)``:
        ``x₁ = x₀ + h v₀ + h²((½ − β)a₀ + β a₁)``, ``v₁ = v₀ + h((1 − γ)a₀ + γ a₁)``,
        ``a = a_x x + a_v v``."""
        import sympy

        x0, v0, x1, v1 = sympy.symbols("x0 v0 x1 v1")
        a0, a1 = a_x * x0 + a_v * v0, a_x * x1 + a_v * v1
        beta, gamma = self.beta, self.gamma
        equations = [
            x1 - (x0 + h * v0 + h**2 * ((sympy.Rational(1, 2) - beta) * a0 + beta * a1)),
            v1 - (v0 + h * ((1 - gamma) * a0 + gamma * a1)),
        ]
        return _reference_solution([x1, v1], equations, [x0, v0])

    def closed_form_max_stable_step(self, a_x, a_v):
        """Exact limit for every β, γ and damping, from the Jury conditions.

        With ``p = h²a_x``, ``q = h a_v`` and ``m = 1 − βp − γq`` the
        characteristic polynomial ``g² − T g + D`` of G has
        ``p(1) = −p/m ≥ 0``,
        ``1 − D = −((2γ − 1)p + 2q)/(2m)`` and
        ``p(−1) = (2 + (1 − 2γ)q + (γ − 2β)p)·2/m``.
        Stability needs ``D ≤ 1`` (for ``γ < ½``: ``h ≤ 2|a_v|/((1 − 2γ)|a_x|)``)
        and ``p(−1) ≥ 0``: the first positive root of
        ``2 + (1 − 2γ)a_v h + (γ − 2β)a_x h²``. Undamped this is
        ``Ω_crit = 1/√(γ/2 − β)``; damped it is Hughes' (9.1.36)
        ``Ω_crit = (ζ(γ − ½) + √(γ/2 − β + ζ²(γ − ½)²))/(γ/2 − β)``
        (Hughes 2000, §9.1). Derived with sympy; tested against the numeric search.

        Kept (the derived path is the boundary search on the step's analysis, which
        agrees to rounding): a few vectorized operations instead of the search's
        scan, 10⁴ systems in under 10 ms against seconds
        (``test_closed_form_limit_is_the_search_at_a_fraction_of_its_cost``).
        """
        beta, gamma = float(self.beta), float(self.gamma)
        kx, kv = _magnitudes(a_x, a_v)
        limit = _first_root_of_quadratic((1.0 - 2.0 * gamma) * a_v, (gamma - 2.0 * beta) * a_x)
        if gamma < 0.5:
            with np.errstate(divide="ignore", invalid="ignore"):
                d_limit = np.where(kx == 0, np.inf, 2.0 * kv / ((1.0 - 2.0 * gamma) * kx))
            limit = np.minimum(limit, d_limit)
        return limit


@register
@dataclass(frozen=True)
class NewmarkLinear(Newmark):
    """Newmark's linear-acceleration method, ``β = 1/6``, ``γ = ½``.

    Conditionally stable: ``ωh < 2√3`` undamped (Hughes 2000, Table 9.1.1).
    """

    beta: float = field(default=1.0 / 6.0, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "newmark_linear"
    description: ClassVar[str] = "Newmark linear acceleration (beta=1/6, gamma=1/2)"
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({},)


@register
@dataclass(frozen=True)
class CentralDifference(Newmark):
    """Central difference: Newmark with ``β = 0``, ``γ = ½``.

    ``x₁ = x₀ + h v₀ + h²/2 a₀``, ``v₁ = v₀ + h/2 (a₀ + a₁)``: explicit in
    position; with a velocity-dependent force ``a₁`` needs one solve with
    ``I − h/2 ∂a/∂v`` (stage ``cx = 0``, ``cv = h/2``). Equivalent to velocity
    Verlet. Stable for ``ω_n h < 2`` at any damping (the damping is implicit);
    at ``ωh = 2`` the double root −1 is defective.

    References
    ----------
    .. [1] T. J. R. Hughes, *The Finite Element Method*, Dover, 2000, §9.1.
    """

    beta: float = field(default=0.0, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "central_difference"
    description: ClassVar[str] = "central difference (Newmark beta=0, gamma=1/2)"
    #: explicit in position: stepping the unit states does not cancel (no βh²a₁ correction)
    collected_unit_step: ClassVar[bool] = False
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({},)
    implicit: ClassVar[bool] = False
    symplectic: ClassVar[bool] = True


@register
@dataclass(frozen=True)
class Verlet(CentralDifference):
    """Velocity Verlet: the same map as :class:`CentralDifference`."""

    name: ClassVar[str] = "verlet"
    description: ClassVar[str] = "velocity Verlet (same map as central_difference)"


@register
@dataclass(frozen=True)
class Trapezoidal(Newmark):
    """The trapezoidal rule (Crank–Nicolson) on the first-order system.

    ``x₁ = x₀ + h/2 (v₀ + v₁)``, ``v₁ = v₀ + h/2 (a₀ + a₁)``, which is exactly
    Newmark's average acceleration ``β = ¼``, ``γ = ½`` with consistent
    acceleration (also for non-linear ``a``). A-stable, not dissipative.
    """

    beta: float = field(default=0.25, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "trapezoidal"
    description: ClassVar[str] = "trapezoidal rule / Crank-Nicolson (A-stable, order 2)"
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({},)


# ---------------------------------------------------------------- HHT and generalized-α (k = 3)


@dataclass(frozen=True)
class _AlphaFamily(Integrator):
    """Common step of HHT-α and generalized-α on the state ``(x, v, a)``.

    ``a`` is the algorithmic acceleration (not ``a(x, v)``); ``start`` sets it to
    the consistent ``a(x₀, v₀)``. Subclasses define ``alpha_m``, ``alpha_f``,
    ``beta`` and ``gamma``.

    Notes
    -----
    **Unconditionally stable** on every well-posed system (``a_x ≤ 0``,
    ``a_v ≤ 0``), so :meth:`closed_form_max_stable_step` is inf.

    Undamped this is the classic result for α ∈ [−1/3, 0] (Hilber, Hughes &
    Taylor 1977) and ρ∞ ∈ [0, 1] (Chung & Hulbert 1993). With viscous
    damping: write the characteristic polynomial of G̃(p, q) as
    ``c₃z³ + c₂z² + c₁z + c₀`` with ``P = −p = −h²a_x ≥ 0``,
    ``Q = −q = −h a_v ≥ 0``. Its leading coefficient is negative, and the
    Jury conditions ``P(1) ≥ 0``, ``−P(−1) ≥ 0``, ``|c₀| ≤ |c₃|`` and
    ``c₃² − c₀² ≥ |c₀c₂ − c₁c₃|`` are, after clearing ``c₃``, polynomials
    in ``P, Q`` whose every coefficient is a polynomial in the parameter
    (``−α`` or ``ρ∞``) of one sign on its whole range. So they hold for all
    ``P, Q ≥ 0``: ``ρ(G) ≤ 1`` for every step and damping. The sympy
    derivation is a test (``tests/test_accuracy.py``); that the roots *on*
    the unit circle at the edges (the root 1 at ``a_x = 0``, the spurious −1
    of ``ρ∞ = 1``, the undamped pair of ``α = 0``/``ρ∞ = 1``) are simple is
    checked numerically there, and a test holds this shortcut against
    :func:`dampstab.accuracy.search_max_stable_step` on random damped
    systems (ζ up to 1e3, ωh over 1e-6 … 1e8). The ill-posed and the free
    system never reach here (``max_stable_step`` returns 0 for them).
    """

    implicit: ClassVar[bool] = True
    order: ClassVar[int] = 2
    state_size: ClassVar[int] = 3
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1, 2)
    linear_solves: ClassVar[int] = 1
    #: on every well-posed system, also damped: see the class notes
    unconditionally_stable: ClassVar[bool] = True

    alpha_m: ClassVar[Any]
    alpha_f: ClassVar[Any]

    def start(self, problem, x0, v0, h):
        return (x0, v0, problem.acceleration(x0, v0))

    def step(self, problem, state, h):
        x, v, a = state
        return _alpha_core(problem, x, v, a, h, self.beta, self.gamma, self.alpha_m, self.alpha_f)

    def reference_amplification(self, h, a_x, a_v):
        """The generalized-α equations of Chung & Hulbert (1993) solved for ``(x₁, v₁, a₁)``:
        Newmark's update and ``(1 − α_m) a₁ + α_m a₀ = (1 − α_f) a(x₁, v₁) + α_f a(x₀, v₀)``
        (HHT: ``α_m = 0``, ``α_f = −α``; Hilber, Hughes & Taylor 1977)."""
        import sympy

        x0, v0, a0, x1, v1, a1 = sympy.symbols("x0 v0 a0 x1 v1 a1")
        beta, gamma, alpha_m, alpha_f = self.beta, self.gamma, self.alpha_m, self.alpha_f
        equations = [
            x1 - (x0 + h * v0 + h**2 * ((sympy.Rational(1, 2) - beta) * a0 + beta * a1)),
            v1 - (v0 + h * ((1 - gamma) * a0 + gamma * a1)),
            (1 - alpha_m) * a1
            + alpha_m * a0
            - (1 - alpha_f) * (a_x * x1 + a_v * v1)
            - alpha_f * (a_x * x0 + a_v * v0),
        ]
        return _reference_solution([x1, v1, a1], equations, [x0, v0, a0])


@register
@dataclass(frozen=True)
class HHT(_AlphaFamily):
    """The Hilber–Hughes–Taylor α method (Hughes' sign convention).

    ``a₁ = (1 + α) a(x₁, v₁) − α a(x₀, v₀)`` in the linear case, here written as
    ``a₁ = a((1 + α)x₁ − αx₀, (1 + α)v₁ − αv₀)``, with Newmark's update and
    ``γ = (1 − 2α)/2``, ``β = (1 − α)²/4``. It is generalized-α with
    ``α_m = 0``, ``α_f = −α``; the stage has ``cx = (1 + α)βh²``,
    ``cv = (1 + α)γh``.

    Parameters
    ----------
    alpha : float, in [−1/3, 0]
        0 is the trapezoidal rule; −1/3 the most high-frequency dissipation.

    Notes
    -----
    Unconditionally stable and second order for α ∈ [−1/3, 0] on the undamped
    oscillator [1]_.

    References
    ----------
    .. [1] H. M. Hilber, T. J. R. Hughes, R. L. Taylor, "Improved numerical
       dissipation for time integration algorithms in structural dynamics",
       Earthquake Eng. Struct. Dyn. 5 (1977) 283-292.
    """

    alpha: float = -0.1

    name: ClassVar[str] = "hht"
    description: ClassVar[str] = "Hilber-Hughes-Taylor alpha (alpha in [-1/3, 0])"
    alpha_m: ClassVar[Any] = 0
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({"alpha": -0.3}, {"alpha": 0.0})

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _keep_number(self.alpha, "alpha", -1.0 / 3.0, 0.0))

    @property
    def alpha_f(self) -> Any:  # type: ignore[override]
        return -self.alpha

    @property
    def gamma(self) -> Any:
        """``(1 − 2α)/2``."""
        return (1 - 2 * self.alpha) / 2

    @property
    def beta(self) -> Any:
        """``(1 − α)²/4``."""
        return (1 - self.alpha) ** 2 / 4


@register
@dataclass(frozen=True)
class GeneralizedAlpha(_AlphaFamily):
    """The generalized-α method of Chung & Hulbert (1993).

    ``(1 − α_m) a₁ + α_m a₀ = a((1 − α_f) x₁ + α_f x₀, (1 − α_f) v₁ + α_f v₀)``
    with Newmark's update and, from the spectral radius at infinity ``ρ∞``,
    ``α_m = (2ρ∞ − 1)/(ρ∞ + 1)``, ``α_f = ρ∞/(ρ∞ + 1)``,
    ``γ = ½ − α_m + α_f``, ``β = ¼(1 − α_m + α_f)²``.

    Parameters
    ----------
    rho_inf : float, in [0, 1]
        1: no numerical dissipation (the trapezoidal rule's roots);
        0: asymptotic annihilation of the highest frequencies.

    References
    ----------
    .. [1] J. Chung, G. M. Hulbert, "A time integration algorithm for structural
       dynamics with improved numerical dissipation: the generalized-α method",
       J. Appl. Mech. 60 (1993) 371-375.
    """

    rho_inf: float = 0.8

    name: ClassVar[str] = "generalized_alpha"
    description: ClassVar[str] = "generalized-alpha, Chung-Hulbert (rho_inf in [0, 1])"
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({"rho_inf": 0.5}, {"rho_inf": 0.0})

    def __post_init__(self) -> None:
        object.__setattr__(self, "rho_inf", _keep_number(self.rho_inf, "rho_inf", 0.0, 1.0))

    @property
    def alpha_m(self) -> Any:  # type: ignore[override]
        return (2 * self.rho_inf - 1) / (self.rho_inf + 1)

    @property
    def alpha_f(self) -> Any:  # type: ignore[override]
        return self.rho_inf / (self.rho_inf + 1)

    @property
    def gamma(self) -> Any:
        """``½ − α_m + α_f``."""
        return (1 - 2 * self.alpha_m + 2 * self.alpha_f) / 2

    @property
    def beta(self) -> Any:
        """``¼(1 − α_m + α_f)²``."""
        return (1 - self.alpha_m + self.alpha_f) ** 2 / 4
