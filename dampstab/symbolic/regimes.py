"""The exact 2×2 system: matrix, discriminant, eigenvalues, regimes, critical values.

The exact (sympy) counterparts of the numeric core :mod:`dampstab.regimes`.
"""

from __future__ import annotations

from collections.abc import Mapping

import sympy

from dampstab._validation import InvalidParameterError
from dampstab.regimes import Regime
from dampstab.symbolic._parse import A_V, A_X, SymbolicInput, _has_non_finite, _pair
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


def system_matrix(a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V) -> sympy.Matrix:
    """The system matrix ``[[0, 1], [a_x, a_v]]`` of ``x'' = a_x x + a_v v``.

    Examples
    --------
    >>> system_matrix()
    Matrix([
    [  0,   1],
    [a_x, a_v]])
    """
    ax, av = _pair(a_x, a_v)
    return sympy.Matrix([[0, 1], [ax, av]])


def discriminant(a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V) -> sympy.Expr:
    """The discriminant ``a_v² + 4 a_x`` whose sign decides the damped regimes.

    Examples
    --------
    >>> discriminant()
    a_v**2 + 4*a_x
    """
    ax, av = _pair(a_x, a_v)
    return av**2 + 4 * ax


def eigenvalues(
    a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V
) -> tuple[sympy.Expr, sympy.Expr]:
    """The eigenvalues ``(a_v ± √(a_v² + 4a_x))/2``, the '+' root first.

    The order matches :func:`dampstab.eigenvalues` whenever the inputs are real
    numbers: the first root has the larger real part (real roots) or the
    positive imaginary part (a complex pair).

    Examples
    --------
    >>> eigenvalues()
    (a_v/2 + sqrt(a_v**2 + 4*a_x)/2, a_v/2 - sqrt(a_v**2 + 4*a_x)/2)
    >>> eigenvalues(-5, -2)
    (-1 + 2*I, -1 - 2*I)
    """
    ax, av = _pair(a_x, a_v)
    root = sympy.sqrt(discriminant(ax, av))
    return av / 2 + root / 2, av / 2 - root / 2


def regime_conditions(
    a_x: SymbolicInput = A_X, a_v: SymbolicInput = A_V
) -> dict[Regime, sympy.logic.boolalg.Boolean]:
    """The condition for each regime, as sympy relations in ``a_x`` and ``a_v``.

    Parameters
    ----------
    a_x, a_v : sympy.Expr, str or number, optional
        Default the symbols :data:`A_X`, :data:`A_V`.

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

    These are the exact (tolerance-free) counterparts of :func:`dampstab.classify`.

    Examples
    --------
    >>> regime_conditions()[Regime.CRITICAL]
    (a_v < 0) & Eq(a_v**2 + 4*a_x, 0)
    >>> regime_conditions(-4, -4)[Regime.CRITICAL]
    True
    """
    ax, av = _pair(a_x, a_v)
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


def regime(a_x: SymbolicInput, a_v: SymbolicInput) -> Regime:
    """Exact regime of ``x'' = a_x x + a_v v`` for real constants (no tolerance).

    Parameters
    ----------
    a_x, a_v : sympy.Expr, str or number
        Constant real expressions: integers, rationals, algebraic or
        transcendental constants (``2*sqrt(2)``, ``pi``); floats are taken at
        their exact binary value.

    Returns
    -------
    Regime

    Raises
    ------
    InvalidParameterError
        If a value has free symbols, is not real or finite, or its sign (or that
        of the discriminant) cannot be decided.

    Notes
    -----
    Signs are decided by sympy's assumptions, then after :func:`sympy.simplify`,
    then by :meth:`sympy.Expr.equals`. Unlike :func:`dampstab.classify`
    (which has a relative tolerance for critical), ``a_v² + 4a_x`` must be
    exactly zero for :attr:`Regime.CRITICAL`.

    Examples
    --------
    >>> import sympy
    >>> regime(-2, -2*sympy.sqrt(2))
    <Regime.CRITICAL: 4>
    >>> regime(-2, -2.8284271247461903)   # the nearest float to 2√2 is above it
    <Regime.OVERDAMPED: 5>
    >>> regime(-2, -2.82842712474619)     # one ulp below
    <Regime.UNDERDAMPED: 3>
    """
    ax, av = (_floats_exact(e) for e in _pair(a_x, a_v))
    sx, sv = _exact_sign(ax, "a_x"), _exact_sign(av, "a_v")
    if sx > 0 or sv > 0:
        return Regime.ILL_POSED
    if sv == 0:
        return Regime.FREE if sx == 0 else Regime.UNDAMPED
    if sx == 0:
        return Regime.OVERDAMPED
    sd = _exact_sign(discriminant(ax, av), "a_v**2 + 4*a_x")
    return {-1: Regime.UNDERDAMPED, 0: Regime.CRITICAL, 1: Regime.OVERDAMPED}[sd]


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
