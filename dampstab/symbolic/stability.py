"""Exact amplification matrices of the registered integrators and what follows from them.

:func:`amplification_matrix` steps the *same* integrator objects that the
numeric analysis and the particle simulator use (:mod:`dampstab.integrators`)
with a sympy-valued problem (:class:`dampstab.integrators.LinearOscillator`
with sympy entries) and returns the exact matrix in ``h``, ``a_x``,
``a_v``; :func:`characteristic_polynomial`, :func:`stability_condition`
(Jury/Schur-Cohn) and :func:`accuracy_series` (exact low-frequency ω̄, ζ̄,
period error) build on it; the stable steps are in
:mod:`dampstab.symbolic.steps`. These functions work on the integrators'
registered steps, not on user text, and are not time-limited.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy

from dampstab import integrators
from dampstab._validation import InvalidParameterError, check_choice
from dampstab.integrators import Integrator
from dampstab.integrators._derive import exact_integrator, exact_rational, unit_step_columns
from dampstab.symbolic._parse import (
    A_V,
    A_X,
    H,
    SymbolicInput,
    Z,
    _as_expression,
    _has_non_finite,
    _pair,
)

__all__ = [
    "OMEGA_H",
    "AccuracySeries",
    "accuracy_series",
    "amplification_matrix",
    "characteristic_polynomial",
    "stability_condition",
]


# ------------------------------------------------------ amplification matrices (§4)


def _exact_integrator(method: str | Integrator, params: Mapping[str, Any]) -> Any:
    """The registry's integrator (validated), its float fields made exact rationals."""
    integrator = integrators.get(method, **dict(params))
    return exact_integrator(integrator) if dataclasses.is_dataclass(integrator) else integrator


@functools.lru_cache(maxsize=256)
def _amplification_matrix_cached(
    method: str | Integrator,
    params: tuple[tuple[str, Any], ...],
    h: sympy.Expr,
    a_x: sympy.Expr,
    a_v: sympy.Expr,
) -> sympy.Matrix:
    # one derivation of G from the step, shared with the integrators' own analysis
    return unit_step_columns(_exact_integrator(method, dict(params)), h, a_x, a_v)


def amplification_matrix(
    method: str | Integrator,
    h: SymbolicInput = H,
    a_x: SymbolicInput = A_X,
    a_v: SymbolicInput = A_V,
    **params: Any,
) -> sympy.Matrix:
    """The exact amplification matrix ``G`` of an integrator on ``x'' = a_x x + a_v v``.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`dampstab.integrators.METHODS` or an integrator object,
        as for :func:`dampstab.amplification_matrix` (the same arguments in the
        same order).
    h, a_x, a_v : sympy.Expr, str or number, optional
        Step size and coefficients; default the symbols :data:`H`, :data:`A_X`,
        :data:`A_V`. Floats are read as the simple fraction or decimal they
        print as (``-0.1`` → ``-1/10``), like float parameters (unlike
        :func:`regime`, which classifies a float at its exact binary value).
    **params
        The integrator's parameters (e.g. ``beta``, ``gamma`` for Newmark),
        numbers validated by the integrator; floats are made exact (``0.25`` →
        ``1/4``).

    Returns
    -------
    sympy.ImmutableMatrix, shape (k, k)
        ``state_{n+1} = G state_n`` on the integrator's state (``(x, v)`` for
        k = 2), each entry a cancelled rational function of ``h, a_x, a_v``.

    Notes
    -----
    The matrix is obtained by stepping the *same* integrator object that the
    numeric analysis and the particle simulator use, with the sympy-valued
    problem :class:`dampstab.integrators.LinearOscillator` with sympy entries,
    from each unit state; column
    ``j`` is the step from ``e_j``. So the symbolic, numeric and simulated
    faces of an integrator cannot disagree.

    Examples
    --------
    >>> amplification_matrix("forward_euler")
    Matrix([
    [    1,         h],
    [a_x*h, a_v*h + 1]])
    >>> amplification_matrix("trapezoidal", a_v=0).det()   # undamped: |det G| = 1, no damping
    1
    """
    if not isinstance(method, Integrator):
        check_choice(method, "method", integrators.METHODS)
    hh, ax, av = (_floats_as_decimals(e) for e in (_as_expression(h, "h", {}), *_pair(a_x, a_v)))
    for name, value in (("h", hh), ("a_x", ax), ("a_v", av)):
        if _has_non_finite(value) or value.is_extended_real is False:
            raise InvalidParameterError(f"{name} must be real and finite, got {value}")
    if hh.is_positive is False:
        raise InvalidParameterError(f"h must be > 0, got {hh}")
    key = tuple(sorted((name, _hashable(value)) for name, value in params.items()))
    try:
        hash(method)
    except TypeError:  # an integrator object with unhashable fields: not cached
        return _amplification_matrix_cached.__wrapped__(method, key, hh, ax, av)
    return _amplification_matrix_cached(method, key, hh, ax, av)


def _floats_as_decimals(expr: sympy.Expr) -> sympy.Expr:
    """Replace each Float by the simple fraction or decimal it prints as (-0.1 → -1/10)."""
    return expr.xreplace({f: exact_rational(float(f)) for f in expr.atoms(sympy.Float)})


def _as_sympy(value: Any) -> sympy.Expr:
    """A state component returned by a step (sympy, or a 0-d object array of one)."""
    if isinstance(value, np.ndarray):
        if value.size != 1:
            raise RuntimeError(f"expected a scalar state component, got shape {value.shape}")
        value = value.reshape(()).item()
    if isinstance(value, float):
        return exact_rational(value)
    return sympy.sympify(value)


def _hashable(value: Any) -> Any:
    try:
        hash(value)
    except TypeError:
        raise InvalidParameterError(
            f"integrator parameter must be a number, got {value!r}"
        ) from None
    return value


def characteristic_polynomial(
    method: str | Integrator,
    h: SymbolicInput = H,
    a_x: SymbolicInput = A_X,
    a_v: SymbolicInput = A_V,
    z: sympy.Symbol = Z,
    **params: Any,
) -> sympy.Poly:
    """The characteristic polynomial ``det(z I − G)`` of the amplification matrix.

    Parameters
    ----------
    method, h, a_x, a_v, **params
        As for :func:`amplification_matrix`.
    z : sympy.Symbol, optional
        The polynomial variable (default :data:`Z`).

    Returns
    -------
    sympy.Poly
        Monic in ``z`` of degree k, coefficients cancelled rational functions of
        ``h, a_x, a_v``. For k = 2 it is ``z² − tr(G) z + det(G)``.

    Examples
    --------
    >>> characteristic_polynomial("symplectic_euler", a_v=0).as_expr()
    z**2 + z*(-a_x*h**2 - 2) + 1
    """
    matrix = amplification_matrix(method, h, a_x, a_v, **params)
    coefficients = matrix.charpoly(z).all_coeffs()
    return sympy.Poly([sympy.cancel(c) for c in coefficients], z)


def stability_condition(
    method: str | Integrator,
    h: SymbolicInput = H,
    a_x: SymbolicInput = A_X,
    a_v: SymbolicInput = A_V,
    **params: Any,
) -> sympy.logic.boolalg.Boolean:
    """The condition for one step to be stable, as sympy relations (k = 2 methods).

    Stable means: spectral radius ``ρ(G) ≤ 1`` and every eigenvalue of modulus 1
    simple (a double root on the unit circle grows linearly: central difference
    at ``ω h = 2``).

    Parameters
    ----------
    method, h, a_x, a_v, **params
        As for :func:`amplification_matrix`.

    Returns
    -------
    sympy Boolean
        With ``T = tr G`` and ``D = det G``:
        ``|D| ≤ 1  ∧  |T| ≤ 1 + D  ∧  ¬(D = 1 ∧ T² = 4)``. With numbers it
        evaluates to ``sympy.true`` or ``sympy.false``.

    Raises
    ------
    NotImplementedError
        For methods with a state of size k ≠ 2 (HHT, generalized-α, BDF2); for
        those, :func:`stable_steps` and :func:`max_stable_step` work with
        constant ``a_x``, ``a_v``.

    Notes
    -----
    The roots of ``z² − T z + D`` lie in the closed unit disk iff ``|D| ≤ 1`` and
    ``|T| ≤ 1 + D`` (Jury's / Schur-Cohn's conditions [1]_, closed version: the
    closure of the set of Schur-stable quadratics). A real quadratic has a
    repeated root on the unit circle only as ``(z ∓ 1)²``: ``D = 1``, ``T = ±2``.

    References
    ----------
    .. [1] E. I. Jury, *Theory and Application of the z-Transform Method*,
       Wiley, 1964.

    Examples
    --------
    >>> import sympy
    >>> w = sympy.Symbol("omega", positive=True)
    >>> stability_condition("central_difference", a_x=-w**2, a_v=0)
    (-h**2*omega**2 <= 0) & ((h*omega - 2)*(h*omega + 2) <= 0) &
    Ne(h**2*omega**2*(h*omega - 2)*(h*omega + 2), 0)
    >>> stability_condition("central_difference", h=2, a_x=-1, a_v=0)
    False
    """
    trace, det = _trace_det(method, h, a_x, a_v, params)
    # Each relation as "factored expression ≤ 0", which reads best (e.g. (hω − 2)(hω + 2) ≤ 0).
    return sympy.And(
        sympy.Le(sympy.factor(det - 1), 0),
        sympy.Le(sympy.factor(-det - 1), 0),
        sympy.Le(sympy.factor(trace - det - 1), 0),
        sympy.Le(sympy.factor(-trace - det - 1), 0),
        sympy.Not(
            sympy.And(sympy.Eq(sympy.factor(det - 1), 0), sympy.Eq(sympy.factor(trace**2 - 4), 0))
        ),
    )


def _trace_det(
    method: str | Integrator, h: Any, a_x: Any, a_v: Any, params: Mapping[str, Any]
) -> tuple[sympy.Expr, sympy.Expr]:
    matrix = amplification_matrix(method, h, a_x, a_v, **params)
    if matrix.shape != (2, 2):
        raise NotImplementedError(
            f"stability conditions are derived for 2×2 amplification matrices; "
            f"{method} has a state of size {matrix.shape[0]}"
        )
    return sympy.cancel(matrix.trace()), sympy.cancel(matrix.det())


# ------------------------------------------------------------ low-frequency accuracy

#: ``Ω = ω_n h``, the variable of :func:`accuracy_series`.
OMEGA_H = sympy.Symbol("Omega", positive=True)


@dataclass(frozen=True)
class AccuracySeries:
    """Low-frequency expansions of an integrator's principal root, in ``Ω = ω_n h``.

    All coefficients are exact; each series is truncated after ``Ω**order``.

    Attributes
    ----------
    method : str
        The registry name.
    zeta : sympy.Expr
        The damping ratio ζ of the system (``a_x = −ω_n²``, ``a_v = −2ζω_n``).
    order : int
        The highest power of :data:`OMEGA_H` kept.
    exponent : sympy.Expr
        ``s/ω_n`` with ``s = ln(g)/h`` for the principal root ``g`` continuing
        ``e^{λh}``, ``λ/ω_n = −ζ + i√(1 − ζ²)``.
    frequency_ratio : sympy.Expr
        ``ω̄/ω_n = |s|/ω_n``.
    damping_ratio : sympy.Expr
        ``ζ̄ = −Re s/|s|``.
    period_error : sympy.Expr
        ``(T̄ − T)/T = ω_d/Im s − 1``, ``ω_d = ω_n√(1 − ζ²)``.
    """

    method: str
    zeta: sympy.Expr
    order: int
    exponent: sympy.Expr
    frequency_ratio: sympy.Expr
    damping_ratio: sympy.Expr
    period_error: sympy.Expr


def _principal_root_residual(
    poly: sympy.Poly, root: sympy.Expr, unknowns: Sequence[sympy.Symbol], terms: int
) -> list[sympy.Expr]:
    """Coefficients of ``Ω^0 … Ω^terms`` of ``p(exp(σΩ); Ω)``, ``σ = root + Σ s_j Ω^j``.

    Truncated power-series arithmetic in a polynomial ring over the number field
    generated by ``i`` and the algebraic numbers in ``root`` and ``p`` (sympy's
    ``expand``/``series`` on the same expressions is several times slower).
    """
    omega = OMEGA_H
    powers = root.atoms(sympy.Pow).union(*(c.atoms(sympy.Pow) for c in poly.all_coeffs()))
    radicals = sorted(
        (a for a in powers if a.is_number and not a.is_rational), key=sympy.default_sort_key
    )
    field_ = sympy.QQ.algebraic_field(sympy.I, *radicals)
    ring, *symbols = sympy.ring([s.name for s in unknowns] + ["Omega"], field_)
    s_gens, w = symbols[:-1], symbols[-1]

    def truncate(p: Any) -> Any:
        return ring({m: c for m, c in p.items() if m[-1] <= terms})

    def number(value: sympy.Expr) -> Any:
        return ring(field_.from_sympy(value))

    def taylor(coefficient: sympy.Expr) -> Any:
        # the Taylor coefficients of num/den by long division (den(0) ≠ 0: G is finite at h = 0)
        num, den = sympy.fraction(sympy.cancel(coefficient))
        n = sympy.Poly(num, omega).all_coeffs()[::-1]
        d = sympy.Poly(den, omega).all_coeffs()[::-1]
        out: list[sympy.Expr] = []
        for j in range(terms + 1):
            acc = (n[j] if j < len(n) else 0) - sum(
                d[i] * out[j - i] for i in range(1, min(j, len(d) - 1) + 1)
            )
            out.append(sympy.expand(acc / d[0]))
        return sum((number(out[j]) * w**j for j in range(terms + 1)), ring(0))

    sigma_omega = number(root) * w + sum(
        (sj * w ** (j + 2) for j, sj in enumerate(s_gens)), ring(0)
    )
    g, term = ring(1), ring(1)
    for m in range(1, terms + 1):
        term = truncate(term * sigma_omega) * field_.from_sympy(sympy.Rational(1, m))
        g = g + term
    residual, power = ring(0), ring(1)
    for coefficient in reversed(poly.all_coeffs()):  # Σ c_i g^i
        residual = residual + truncate(taylor(coefficient) * power)
        power = truncate(power * g)
    by_order = [ring(0)] * (terms + 1)
    for monomial, c in residual.items():
        if monomial[-1] <= terms:
            by_order[monomial[-1]] += ring({monomial[:-1] + (0,): c})
    placeholder = sympy.Dummy("Omega")  # Ω has degree 0 in every by_order entry
    return [sympy.expand(p.as_expr(*unknowns, placeholder)) for p in by_order]


def accuracy_series(
    method: str | Integrator, order: int = 4, zeta: SymbolicInput = 0, **params: Any
) -> AccuracySeries:
    """Exact low-frequency series of ω̄, ζ̄ and the period error of an integrator.

    Parameters
    ----------
    method : str
        A key of :data:`dampstab.integrators.METHODS` (any state size).
    order : int, optional
        Keep powers of ``Ω = ω_n h`` up to ``Ω**order`` (default 4, at most 8).
    zeta : number, optional
        The system's damping ratio, ``0 ≤ ζ < 1`` (default 0, undamped); floats
        are read as the decimal they print as.
    **params
        The integrator's parameters.

    Returns
    -------
    AccuracySeries

    Raises
    ------
    InvalidParameterError
        For ``order`` outside 1…8 or ``zeta`` outside [0, 1).
    RuntimeError
        If the method is not consistent (no principal root near ``e^{λh}``).

    Notes
    -----
    By time rescaling the system is ``a_x = −1``, ``a_v = −2ζ`` with step ``Ω``.
    The principal root is written ``g = exp(σ Ω)``, ``σ = λ + Σ_j s_j Ω^j``,
    and substituted into the characteristic polynomial ``p(g; Ω)`` of the
    amplification matrix (:func:`characteristic_polynomial`, i.e. the
    integrator's own step); the coefficients ``s_j`` follow order by order
    from linear equations. Then ``s/ω_n = σ`` exactly, and ``ω̄``, ``ζ̄`` and the
    period error are expanded from it, with the conventions of
    :func:`dampstab.analyze_step`.

    Examples
    --------
    >>> accuracy_series("trapezoidal").period_error        # Hughes (2000), §9.1
    -Omega**4/180 + Omega**2/12
    >>> accuracy_series("newmark", order=1, beta=0.3025, gamma=0.6).damping_ratio  # (γ − ½)Ω/2
    Omega/20
    """
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 8:
        raise InvalidParameterError(f"order must be an integer in [1, 8], got {order!r}")
    damping = _floats_as_decimals(_as_expression(zeta, "zeta", {}))
    if not damping.is_number or not (damping.is_nonnegative and (damping < 1) is sympy.true):
        raise InvalidParameterError(f"zeta must be in [0, 1), got {damping}")
    omega = OMEGA_H
    poly = characteristic_polynomial(method, h=omega, a_x=-1, a_v=-2 * damping, **params)
    terms = order + 2  # s_j is fixed by the equation at Ω^(j+2) (the pair splits at g = 1)
    unknowns = sympy.symbols(f"s1:{order + 1}")
    root = -damping + sympy.I * sympy.sqrt(1 - damping**2)
    sigma = root + sum(s * omega ** (j + 1) for j, s in enumerate(unknowns))
    residual = _principal_root_residual(poly, root, unknowns, terms)
    solution: dict[sympy.Symbol, sympy.Expr] = {}
    for j in range(terms + 1):
        equation = sympy.expand(residual[j].subs(solution))
        if equation == 0:
            continue
        pending = [s for s in unknowns if s in equation.free_symbols and s not in solution]
        if not pending:
            raise RuntimeError(
                f"{method}: no principal root continues e^(λh) (residual {equation} at Ω^{j})"
            )
        target = pending[0]
        values = sympy.solve(equation, target)
        if len(values) != 1:
            raise RuntimeError(f"{method}: the principal root is not determined at Ω^{j}")
        solution[target] = sympy.nsimplify(sympy.expand(values[0]))
    exponent = sympy.expand(sigma.subs(solution))

    def series(expr: sympy.Expr) -> sympy.Expr:
        return sympy.expand(sympy.series(expr, omega, 0, order + 1).removeO())

    real = sum(sympy.re(exponent.coeff(omega, j)) * omega**j for j in range(order + 1))
    imag = sum(sympy.im(exponent.coeff(omega, j)) * omega**j for j in range(order + 1))
    modulus = sympy.sqrt(real**2 + imag**2)
    return AccuracySeries(
        method=method if isinstance(method, str) else method.name,
        zeta=damping,
        order=order,
        exponent=exponent,
        frequency_ratio=series(modulus),
        damping_ratio=series(-real / modulus),
        period_error=series(sympy.sqrt(1 - damping**2) / imag - 1),
    )
