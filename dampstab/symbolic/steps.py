"""Exact stable step sizes: the set of stable ``h``, its bound, the undamped limit."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import sympy

from dampstab._validation import InvalidParameterError
from dampstab.integrators import Integrator
from dampstab.symbolic._parse import H, SymbolicInput, Z
from dampstab.symbolic.stability import amplification_matrix

__all__ = ["max_stable_step", "stable_steps", "undamped_stability_limit"]


def stable_steps(
    method: str | Integrator, a_x: SymbolicInput, a_v: SymbolicInput, **params: Any
) -> sympy.Set:
    """The set of step sizes ``h > 0`` for which a step is stable (constant a_x, a_v).

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`dampstab.integrators.METHODS` or an integrator object.
    a_x, a_v : sympy.Expr, str or number
        Constants (rationals; algebraic numbers for 2×2 methods): the conditions
        must be univariate in ``h``.
    **params
        The integrator's parameters.

    Returns
    -------
    sympy.Set
        A subset of ``(0, ∞)``.

    Raises
    ------
    InvalidParameterError
        If ``a_x`` or ``a_v`` has free symbols.
    NotImplementedError
        Where sympy cannot solve the conditions: irrational ``a_x``/``a_v`` with
        polynomials sympy cannot solve in radicals (2×2), or any irrational
        coefficient for larger states.

    Notes
    -----
    For 2×2 amplification matrices this is the exact solution of
    :func:`stability_condition`: each Jury inequality is a rational inequality
    in ``h``, solved from the real roots of its numerator and denominator
    (radicals or ``CRootOf``) and the exact sign between them.

    For larger states (HHT, generalized-α, BDF2) the candidate boundary points
    are computed exactly -- the positive real roots in ``h`` of
    ``p(1)``, ``p(−1)``, the discriminant of ``p`` (roots colliding), the
    resultant of ``p`` and its reciprocal ``zᵏ p(1/z)`` (a root on the unit
    circle, or a pair ``z, 1/z̄``) and of the denominators -- where ``p(z)`` is
    the characteristic polynomial. Between two candidates no root crosses the
    unit circle, so stability is constant there and is decided at one rational
    sample; the roots are found there, and at the candidates themselves, with
    mpmath at 60 digits (a root counts as on the circle within 1e-30, and
    unit-modulus roots closer than 1e-15 as repeated).

    Examples
    --------
    >>> stable_steps("central_difference", -1, 0)
    Interval.open(0, 2)
    >>> stable_steps("forward_euler", -1, -1)
    Interval.Lopen(0, 1)
    >>> stable_steps("hht", -1, 0, alpha=-0.1)
    Interval.open(0, oo)
    """
    matrix = amplification_matrix(method, H, a_x, a_v, **params)
    extra = matrix.free_symbols - {H}
    if extra:
        raise InvalidParameterError(
            "a_x and a_v must be constants to solve for the stable steps, got symbols "
            f"{sorted(map(str, extra))}"
        )
    return _stable_steps_of(matrix)


@functools.lru_cache(maxsize=256)
def _stable_steps_of(matrix: sympy.ImmutableMatrix) -> sympy.Set:
    """Stable steps ``h > 0`` of an amplification matrix in :data:`H` alone."""
    if matrix.shape != (2, 2):
        return _stable_steps_general(matrix)
    step = sympy.Dummy("h", positive=True)
    in_step = matrix.subs(H, step)
    trace, det = sympy.cancel(in_step.trace()), sympy.cancel(in_step.det())
    positive = sympy.Interval.open(0, sympy.oo)
    result: sympy.Set = positive
    for relation in (
        sympy.Le(det, 1),
        sympy.Ge(det, -1),
        sympy.Le(trace, 1 + det),
        sympy.Ge(trace, -(1 + det)),
    ):
        result = result.intersect(_solve_relation(relation, step))
    defective = sympy.Intersection(
        _solve_relation(sympy.Eq(det, 1), step),
        _solve_relation(sympy.Eq(sympy.expand(trace**2), 4), step),
        positive,
    )
    return sympy.Complement(result, defective).doit() if defective != sympy.S.EmptySet else result


_ROOT_DIGITS = 60
_ON_CIRCLE = 1e-30
_REPEATED = 1e-15


def _stable_steps_general(matrix: sympy.Matrix) -> sympy.Set:
    """Stable steps of a k×k amplification matrix in ``H`` alone (see :func:`stable_steps`)."""
    size = matrix.shape[0]
    numerator, denominator = sympy.fraction(sympy.together(matrix.charpoly(Z).as_expr()))
    try:
        poly = sympy.Poly(numerator, Z, H, domain="QQ")
    except (sympy.polys.polyerrors.PolynomialError, sympy.polys.polyerrors.CoercionFailed):
        raise NotImplementedError(
            f"stable steps of {size}×{size} amplification matrices need rational a_x, a_v "
            f"(characteristic polynomial {numerator})"
        ) from None
    reciprocal = sympy.Poly(sympy.expand(Z**size * numerator.subs(Z, 1 / Z)), Z, H, domain="QQ")
    common = sympy.gcd(poly, reciprocal)
    moving = sympy.quo(poly, common)
    boundary_polynomials = [
        sympy.Poly(denominator, H, domain="QQ"),
        sympy.Poly(poly.as_expr().subs(Z, 1), H, domain="QQ"),
        sympy.Poly(poly.as_expr().subs(Z, -1), H, domain="QQ"),
        sympy.Poly(sympy.discriminant(poly.as_expr(), Z), H, domain="QQ"),
        sympy.Poly(sympy.LC(poly.as_expr(), Z), H, domain="QQ"),
    ]
    if moving.degree(Z) > 0:
        moving_reciprocal = sympy.quo(reciprocal, common)
        boundary_polynomials.append(
            sympy.Poly(sympy.resultant(moving.as_expr(), moving_reciprocal.as_expr(), Z), H)
        )
    candidates: set[sympy.Expr] = set()
    for boundary in boundary_polynomials:
        if not boundary.is_zero:
            candidates.update(_positive_roots(boundary))
    points = sorted(candidates, key=lambda r: sympy.N(r, 50))
    edges = [sympy.Integer(0), *points, sympy.oo]
    coefficients = sympy.Poly(numerator, Z).all_coeffs()
    pieces: list[sympy.Set] = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        if _is_stable_at(coefficients, _rational_between(low, high)):
            pieces.append(sympy.Interval.open(low, high))
    stable_points = [r for r in points if _is_stable_at(coefficients, r)]
    if stable_points:
        pieces.append(sympy.FiniteSet(*stable_points))
    return sympy.Union(*pieces) if pieces else sympy.S.EmptySet


def _is_stable_at(coefficients: Sequence[sympy.Expr], step: sympy.Expr) -> bool:
    """Roots of ``Σ c_i(h) z^(k-i)`` at ``h = step`` in the closed unit disk, unit ones simple."""
    import mpmath

    with mpmath.workdps(_ROOT_DIGITS):
        values = [
            mpmath.mpmathify(sympy.N(c.subs(H, step), _ROOT_DIGITS + 20)) for c in coefficients
        ]
        while values and values[0] == 0:  # the degree drops where the leading coefficient vanishes
            values.pop(0)
        if len(values) <= 1:
            return len(values) == 1
        roots = mpmath.polyroots(values, maxsteps=500, extraprec=4 * _ROOT_DIGITS)
        moduli = [abs(r) for r in roots]
        if max(moduli) > 1 + _ON_CIRCLE:
            return False
        on_circle = [r for r, mod in zip(roots, moduli, strict=True) if abs(mod - 1) <= _ON_CIRCLE]
        return all(
            abs(a - b) > _REPEATED for i, a in enumerate(on_circle) for b in on_circle[i + 1 :]
        )


def _solve_relation(relation: Any, step: sympy.Symbol) -> sympy.Set:
    """The set of ``h > 0`` satisfying a relation between rational functions of ``h``.

    Exact: the sign-change points are the real roots of the numerator and the
    denominator (:meth:`sympy.Poly.real_roots`, radicals or ``CRootOf``), the
    sign on each interval between them is decided at a rational sample point.
    Falls back to :func:`sympy.solve_univariate_inequality` for coefficients
    that are not rational. (That function alone fails on the degree-8
    polynomials of RK4: ``roots`` resorts to ``nroots``, which may not converge.)
    """
    positive = sympy.Interval.open(0, sympy.oo)
    if relation is sympy.true:
        return positive
    if relation is sympy.false:
        return sympy.S.EmptySet
    numerator, denominator = sympy.fraction(sympy.cancel(relation.lhs - relation.rhs))
    try:
        num_poly = sympy.Poly(numerator, step, domain="QQ")
        den_poly = sympy.Poly(denominator, step, domain="QQ")
    except (sympy.polys.polyerrors.PolynomialError, sympy.polys.polyerrors.CoercionFailed):
        if isinstance(relation, sympy.Eq):
            return sympy.solveset(numerator, step, positive)
        return sympy.solve_univariate_inequality(relation, step, relational=False).intersect(
            positive
        )
    zeros = [] if num_poly.is_zero else _positive_roots(num_poly)
    if isinstance(relation, sympy.Eq):
        return positive if num_poly.is_zero else sympy.FiniteSet(*zeros)
    poles = _positive_roots(den_poly)
    points = sorted(set(zeros) | set(poles), key=lambda r: sympy.N(r, 50))
    edges = [sympy.Integer(0), *points, sympy.oo]
    pieces: list[sympy.Set] = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        sample = _rational_between(low, high)
        value = num_poly.eval(sample) / den_poly.eval(sample)
        if relation.func(value, 0) is sympy.true:
            pieces.append(sympy.Interval.open(low, high))
    if relation.func in (sympy.Le, sympy.Ge):  # the zeros themselves satisfy ≤ 0 / ≥ 0
        pieces.append(sympy.FiniteSet(*zeros))
    return sympy.Union(*pieces) if pieces else sympy.S.EmptySet


def _positive_roots(poly: sympy.Poly) -> list[sympy.Expr]:
    if poly.degree() <= 0:
        return []
    return sorted({r for r in poly.real_roots() if r.is_positive}, key=lambda r: sympy.N(r, 50))


def _rational_between(low: sympy.Expr, high: sympy.Expr) -> sympy.Rational:
    """A rational strictly between two distinct real algebraic numbers (high may be oo)."""
    if high is sympy.oo:
        return sympy.floor(sympy.N(low, 30)) + 1
    mid = (sympy.N(low, 60) + sympy.N(high, 60)) / 2
    return sympy.Rational(mid)


def max_stable_step(
    method: str | Integrator, a_x: SymbolicInput, a_v: SymbolicInput, **params: Any
) -> sympy.Expr:
    """The exact largest ``h`` such that every step in ``(0, h)`` is stable.

    The exact counterpart of :func:`dampstab.max_stable_step` for constant
    ``a_x``, ``a_v`` (see :func:`stable_steps`): the same arguments in the same
    order, the same meaning of the result.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`dampstab.integrators.METHODS` or an integrator object.
    a_x, a_v : sympy.Expr, str or number
        Constants, read as by :func:`amplification_matrix` (a float as the
        decimal it prints as).
    **params
        The integrator's parameters.

    Returns
    -------
    sympy.Expr
        ``sympy.oo`` if every ``h > 0`` is stable (``inf`` numerically), ``0`` if
        no interval ``(0, ε)`` is -- as numerically, ill-posed systems and the
        free system (its double root at 1 is defective) among them -- otherwise
        the exact bound (e.g. ``2*sqrt(3)``, or a ``CRootOf`` when the bound is a
        root of a polynomial of high degree).

    Notes
    -----
    By time rescaling, for ``ω = √(−a_x) > 0`` the bound is ``1/ω`` times the
    bound at ``(−1, a_v/ω)``: pass ``a_x = -1`` and ``a_v = -2ζ`` to get the
    bound on ``ω h`` for a damping ratio ζ (see :func:`undamped_stability_limit`).

    Examples
    --------
    >>> max_stable_step("newmark_linear", -1, 0)
    2*sqrt(3)
    >>> max_stable_step("forward_euler", -1, 0)
    0
    """
    steps = stable_steps(method, a_x, a_v, **params)
    for interval in _intervals(steps):
        if interval.inf == 0:
            return interval.sup
    return sympy.Integer(0)


def _intervals(steps: sympy.Set) -> list[sympy.Interval]:
    if isinstance(steps, sympy.Interval):
        return [steps]
    if isinstance(steps, sympy.Union):
        return [s for s in steps.args if isinstance(s, sympy.Interval)]
    return []


def undamped_stability_limit(method: str | Integrator, **params: Any) -> sympy.Expr:
    """The exact stability limit on ``ω h`` for the undamped oscillator.

    ``max_stable_step(method, -1, 0)``: e.g. 2 for central difference, ``2√3``
    for Newmark's linear acceleration, ``2√2`` for RK4, ``oo`` for the
    trapezoidal rule, 0 for forward Euler.

    Examples
    --------
    >>> undamped_stability_limit("rk4")
    2*sqrt(2)
    """
    return max_stable_step(method, -1, 0, **params)
