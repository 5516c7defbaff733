"""The exact 2×2 system: matrix, discriminant, eigenvalues, regimes, critical values.

The exact (sympy) counterparts of the numeric core :mod:`dampstab.regimes`, with
its names, arguments and meanings: :func:`discriminant` and :func:`eigenvalues`
are :func:`dampstab.discriminant` and :func:`dampstab.eigenvalues` (the same two
roots in the same order), and :func:`regime` is :func:`dampstab.classify`
decided exactly. A float stands for its exact binary value here, as it does for
the numeric core (``0.1`` is ``3602879701896397/36028797018963968``).
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy

from dampstab._validation import InvalidParameterError
from dampstab.regimes import Regime
from dampstab.symbolic._parse import (
    A_V,
    A_X,
    SymbolicInput,
    _as_expression,
    _has_non_finite,
    _pair,
)
from dampstab.symbolic.linearization import linearize

__all__ = [
    "critical_value",
    "discriminant",
    "eigenvalues",
    "regime",
    "regime_conditions",
    "system_matrix",
]


# ------------------------------------------------------------------- the 2×2 system


def _exact_pair(a_x: SymbolicInput, a_v: SymbolicInput) -> tuple[sympy.Expr, sympy.Expr]:
    """``(a_x, a_v)`` read as expressions, each Float replaced by the rational it is."""
    ax, av = _pair(a_x, a_v)
    return _floats_exact(ax), _floats_exact(av)


def system_matrix(a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V) -> sympy.Matrix:
    """The system matrix ``[[0, 1], [a_x, a_v]]`` of ``x'' = a_x x + a_v v``.

    Examples
    --------
    >>> system_matrix()
    Matrix([
    [  0,   1],
    [a_x, a_v]])
    >>> system_matrix(-4.0, 0.5)
    Matrix([
    [ 0,   1],
    [-4, 1/2]])
    """
    ax, av = _exact_pair(a_x, a_v)
    return sympy.Matrix([[0, 1], [ax, av]])


def discriminant(a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V) -> sympy.Expr:
    """The discriminant ``a_v² + 4 a_x`` whose sign decides the damped regimes.

    The exact counterpart of :func:`dampstab.discriminant` (floats at their
    exact binary value).

    Examples
    --------
    >>> discriminant()
    a_v**2 + 4*a_x
    >>> discriminant(-0.25 * (1 + 2.0**-29), 1.0 + 2.0**-30) == sympy.Rational(1, 2**60)
    True
    """
    ax, av = _exact_pair(a_x, a_v)
    return av**2 + 4 * ax


def eigenvalues(
    a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V
) -> tuple[sympy.Expr, sympy.Expr]:
    """The eigenvalues ``(a_v ± √(a_v² + 4a_x))/2``, the '+' root first.

    The exact counterpart of :func:`dampstab.eigenvalues`: for real numbers
    (floats at their exact binary value) these are the two roots that function
    returns, in its order -- for real roots ``λ1 ≥ λ2``, for a complex pair
    ``Im λ1 > 0``; a double root is returned twice.

    Returns
    -------
    tuple of two sympy.Expr
        ``(λ1, λ2)``, where :func:`dampstab.eigenvalues` returns an array of
        shape ``(..., 2)``.

    Examples
    --------
    >>> eigenvalues()
    (a_v/2 + sqrt(a_v**2 + 4*a_x)/2, a_v/2 - sqrt(a_v**2 + 4*a_x)/2)
    >>> eigenvalues(-5, -2)
    (-1 + 2*I, -1 - 2*I)
    >>> eigenvalues(-4.0, -4.0)
    (-2, -2)
    """
    ax, av = _exact_pair(a_x, a_v)
    root = _square_root(discriminant(ax, av))
    return av / 2 + root / 2, av / 2 - root / 2


def _square_root(value: sympy.Expr) -> sympy.Expr:
    """``sympy.sqrt(value)``, or the same number unevaluated where sympy fails on it.

    sympy 1.14 takes the square factors out of an exact integer by ``factorint`` with a
    ``limit``, which can cache a composite as a prime and raise ``ValueError`` (sympy issue
    28621, fixed after 1.14.0): a discriminant ``p(p + 4)`` with ``p = 8267859992463853``
    (``a_x = −a_v = p``) did. There the root is left as ``Pow(|d|, 1/2)`` (times ``i`` for
    ``d < 0``), the same value without its square factors taken out.
    """
    try:
        return sympy.sqrt(value)
    except ValueError as error:
        if "is not a prime factor" not in str(error):
            raise
        if value.is_negative:
            return sympy.I * sympy.Pow(-value, sympy.S.Half, evaluate=False)
        return sympy.Pow(value, sympy.S.Half, evaluate=False)


def regime_conditions(
    a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V
) -> dict[Regime, sympy.logic.boolalg.Boolean]:
    """The condition for each regime, as sympy relations in ``a_x`` and ``a_v``.

    Parameters
    ----------
    a_x, a_v : sympy.Expr, str or number, optional
        Default the symbols :data:`A_X`, :data:`A_V`; floats at their exact
        binary value.

    Returns
    -------
    dict of Regime to sympy Boolean
        For real ``a_x``, ``a_v`` exactly one condition holds. With numbers the
        conditions evaluate to ``sympy.true``/``sympy.false``.

    Notes
    -----
    With ``d = a_v² + 4a_x`` (see :class:`dampstab.Regime`):

    ============  ====================================
    ILL_POSED     a_x > 0 or a_v > 0
    FREE          a_x = 0 and a_v = 0
    UNDAMPED      a_v = 0 and a_x < 0
    UNDERDAMPED   a_v < 0 and d < 0  (so a_x < 0)
    CRITICAL      a_v < 0 and d = 0  (so a_x < 0)
    OVERDAMPED    a_v < 0, a_x ≤ 0 and d > 0
    ============  ====================================

    These are the conditions of :func:`regime` with ``rtol = 0``, i.e. of
    :func:`dampstab.classify` with ``rtol = 0`` decided exactly.

    Examples
    --------
    >>> regime_conditions()[Regime.CRITICAL]
    (a_v < 0) & Eq(a_v**2 + 4*a_x, 0)
    >>> regime_conditions(-4, -4)[Regime.CRITICAL]
    True
    """
    ax, av = _exact_pair(a_x, a_v)
    d = discriminant(ax, av)
    return {
        Regime.ILL_POSED: sympy.Or(sympy.Gt(ax, 0), sympy.Gt(av, 0)),
        Regime.FREE: sympy.And(sympy.Eq(ax, 0), sympy.Eq(av, 0)),
        Regime.UNDAMPED: sympy.And(sympy.Eq(av, 0), sympy.Lt(ax, 0)),
        Regime.UNDERDAMPED: sympy.And(sympy.Lt(av, 0), sympy.Lt(d, 0)),
        Regime.CRITICAL: sympy.And(sympy.Lt(av, 0), sympy.Eq(d, 0)),
        Regime.OVERDAMPED: sympy.And(sympy.Lt(av, 0), sympy.Le(ax, 0), sympy.Gt(d, 0)),
    }


def _exact_sign(value: sympy.Expr, name: str) -> int:
    """The sign (-1, 0, 1) of a real constant expression, decided exactly or raise."""
    if value.free_symbols:
        raise InvalidParameterError(
            f"{name} = {value} has free symbols {sorted(map(str, value.free_symbols))}; "
            "substitute numbers or use regime_conditions()"
        )
    if _has_non_finite(value):
        raise InvalidParameterError(f"{name} must be finite, got {value}")
    for candidate in (value, sympy.simplify(value)):
        if candidate.is_zero:
            return 0
        if candidate.is_extended_real is False:
            raise InvalidParameterError(f"{name} must be real, got {value}")
        if candidate.is_positive:
            return 1
        if candidate.is_negative:
            return -1
    if value.equals(0):
        return 0
    raise InvalidParameterError(f"cannot decide the sign of {name} = {value} exactly")


def _floats_exact(expr: sympy.Expr) -> sympy.Expr:
    """Replace each sympy Float by the exact rational it represents (no rounding later)."""
    return expr.xreplace({f: sympy.Rational(f) for f in expr.atoms(sympy.Float)})


def regime(a_x: SymbolicInput, a_v: SymbolicInput, rtol: SymbolicInput = 0) -> Regime:
    """The regime of ``x'' = a_x x + a_v v`` for real constants, decided exactly.

    :func:`dampstab.classify` evaluated exactly: the same tests in the same
    order, on the exact values, so that for floats (taken at their exact binary
    value) and the same ``rtol`` both return the same regime.

    Parameters
    ----------
    a_x, a_v : sympy.Expr, str or number
        Constant real expressions: integers, rationals, algebraic or
        transcendental constants (``2*sqrt(2)``, ``pi``); floats are taken at
        their exact binary value.
    rtol : number, optional
        The relative tolerance for critical damping of :func:`dampstab.classify`
        (a float at its exact binary value). Default 0, the exact regime: exact
        inputs carry no rounding to tolerate. ``rtol=dampstab.DEFAULT_CRITICAL_RTOL``
        is the numeric default.

    Returns
    -------
    Regime

    Raises
    ------
    InvalidParameterError
        If a value has free symbols, is not real or finite, ``rtol`` is not a
        constant ≥ 0, or a sign (of a value, of the discriminant or of its
        distance to the tolerance) cannot be decided.

    Notes
    -----
    In order, as :func:`dampstab.classify`: ill-posed if ``a_x > 0`` or
    ``a_v > 0``; free if ``a_x = a_v = 0``; undamped if ``a_v = 0``; over-damped
    if ``a_x = 0``; critical if ``|a_v² + 4a_x| ≤ rtol (a_v² + 4|a_x|)``; else
    under-damped or over-damped by the sign of ``a_v² + 4a_x``. Signs are
    decided by sympy's assumptions, then after :func:`sympy.simplify`, then by
    :meth:`sympy.Expr.equals`. With the default ``rtol = 0``, ``a_v² + 4a_x``
    must be exactly zero for :attr:`Regime.CRITICAL`.

    Examples
    --------
    >>> import sympy
    >>> regime(-2, -2*sympy.sqrt(2))
    <Regime.CRITICAL: 4>
    >>> regime(-2, -2.8284271247461903)   # the nearest float to 2√2 is above it
    <Regime.OVERDAMPED: 5>
    >>> regime(-2, -2.82842712474619)     # one ulp below
    <Regime.UNDERDAMPED: 3>
    >>> regime(-2, -2.82842712474619, rtol=1e-12)   # as dampstab.classify(-2.0, -2.82842712474619)
    <Regime.CRITICAL: 4>
    """
    ax, av = _exact_pair(a_x, a_v)
    tolerance = _exact_tolerance(rtol)
    sx, sv = _exact_sign(ax, "a_x"), _exact_sign(av, "a_v")
    if sx > 0 or sv > 0:
        return Regime.ILL_POSED
    if sv == 0:
        return Regime.FREE if sx == 0 else Regime.UNDAMPED
    if sx == 0:
        return Regime.OVERDAMPED
    d = discriminant(ax, av)
    sd = _exact_sign(d, "a_v**2 + 4*a_x")
    if sd == 0:
        return Regime.CRITICAL
    if tolerance != 0:
        # |d| ≤ rtol·(a_v² + 4|a_x|), with a_x < 0 here
        margin = sd * d - tolerance * (av**2 - 4 * ax)
        if _exact_sign(margin, "|a_v**2 + 4*a_x| - rtol*(a_v**2 + 4*|a_x|)") <= 0:
            return Regime.CRITICAL
    return Regime.UNDERDAMPED if sd < 0 else Regime.OVERDAMPED


def _exact_tolerance(rtol: SymbolicInput) -> sympy.Expr:
    """``rtol`` as an exact constant ≥ 0 (the check of :func:`dampstab.classify`)."""
    if isinstance(rtol, str):
        raise InvalidParameterError(f"rtol must be a number >= 0, got {rtol!r}")
    value = _floats_exact(_as_expression(rtol, "rtol", {}))
    if value.free_symbols or _has_non_finite(value) or _exact_sign(value, "rtol") < 0:
        raise InvalidParameterError(f"rtol must be a number >= 0, got {rtol!r}")
    return value


def critical_value(
    force: SymbolicInput,
    param: sympy.Symbol | str,
    mass: SymbolicInput = 1,
    at: Mapping[sympy.Symbol | str, SymbolicInput] | None = None,
    x: sympy.Symbol | str | None = None,
    v: sympy.Symbol | str | None = None,
    *,
    positive: bool = False,
) -> list[sympy.Expr]:
    """Values of a parameter that make the linearized system critically damped.

    Parameters
    ----------
    force, mass, at, x, v
        As for :func:`linearize`.
    param : sympy.Symbol or str
        The parameter to solve for; a name refers to the symbol of that name in
        the force or mass (keeping its assumptions).
    positive : bool, optional
        If True, every free symbol of ``a_x`` and ``a_v`` (the parameters and a
        symbolic mass) is assumed positive while solving, and values of
        ``param`` that are then provably ≤ 0 are dropped. Default False: only the
        assumptions the symbols already carry are used.

    Returns
    -------
    list of sympy.Expr
        The solutions of ``a_v² + 4a_x = 0`` for ``param`` that are not
        provably complex and not provably give ``a_v ≥ 0`` (critical damping
        needs ``a_v < 0``; ``a_v = 0`` with ``d = 0`` is the free particle, and
        ``a_v > 0`` is ill-posed). Solutions whose sign is undecidable (e.g.
        ``-2√k`` for ``k`` without assumptions) are kept.

    Raises
    ------
    InvalidParameterError
        If ``param`` does not appear in the linearization.
    NotImplementedError
        If sympy cannot solve the equation (e.g. transcendental in ``param``).

    Examples
    --------
    >>> critical_value("-k*x - c*v", "c", mass="m")
    [-2*sqrt(k*m), 2*sqrt(k*m)]
    >>> critical_value("-k*x - c*v", "k", mass="m")
    [c**2/(4*m)]
    >>> critical_value("-k*sin(x) - c*v", "c", positive=True)
    [2*sqrt(k)]
    """
    a_x, a_v = linearize(force, mass, at, x, v)
    free = a_x.free_symbols | a_v.free_symbols
    if isinstance(param, str):
        matches = [s for s in free if s.name == param]
        if not matches:
            raise InvalidParameterError(
                f"parameter {param!r} does not appear in the linearization a_x = {a_x}, a_v = {a_v}"
            )
        target = matches[0]
    elif isinstance(param, sympy.Symbol):
        if param not in free:
            raise InvalidParameterError(
                f"parameter {param} does not appear in the linearization a_x = {a_x}, a_v = {a_v}"
            )
        target = param
    else:
        raise InvalidParameterError(f"param must be a Symbol or a name, got {param!r}")
    renaming: dict[sympy.Symbol, sympy.Symbol] = {}
    if positive:
        renaming = {s: sympy.Dummy(s.name, positive=True) for s in free}
    back = {new: old for old, new in renaming.items()}
    ax, av = a_x.xreplace(renaming), a_v.xreplace(renaming)
    unknown = renaming.get(target, target)
    try:
        candidates = sympy.solve(discriminant(ax, av), unknown, dict=False)
    except NotImplementedError as exc:
        raise NotImplementedError(
            f"sympy cannot solve {discriminant(ax, av)} = 0 for {target}: {exc}"
        ) from exc
    solutions: list[sympy.Expr] = []
    for candidate in candidates:
        if candidate.is_extended_real is False:
            continue
        damping = av.subs(unknown, candidate)
        if damping.is_nonnegative:
            continue
        value = candidate.xreplace(back)
        if positive:
            # √k·√m → √(km), valid under the positivity assumed (sympy splits √(km)
            # by itself for positive symbols, so this is done in the caller's symbols)
            value = sympy.powsimp(value, force=True)
        if value not in solutions:
            solutions.append(value)
    return solutions
