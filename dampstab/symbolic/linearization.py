"""Exact linearization of force laws: ``F(x, v)`` and a mass to ``(a_x, a_v)``.

* :func:`linearize` turns a force law and a mass into the exact ``a_x = F_x/m``
  and ``a_v = F_v/m`` at an operating point, refusing a derivative that does not
  exist there (a kink or jump of the force);
* :func:`linearize_numeric` does the same for a string and numbers (the CLI),
  rounding once from the exact values;
* :func:`to_numeric` is the one bridge from symbolic ``(a_x, a_v)`` to fast,
  vectorized numpy functions (:func:`sympy.lambdify`).

The differentiation and evaluation run under the time budget of
:mod:`dampstab.symbolic._parse` (:data:`~dampstab.symbolic.SYMBOLIC_TIME_LIMIT`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import sympy
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, as_finite_float
from dampstab.symbolic._parse import (
    _FUNCTIONS,
    SymbolicInput,
    V,
    X,
    _as_expression,
    _as_symbol,
    _has_non_finite,
    _pair,
    _time_limit,
    parse_expression,
)

__all__ = ["NumericLinearization", "linearize", "linearize_numeric", "to_numeric"]


# --------------------------------------------------------------------- linearization


def linearize(
    force: SymbolicInput,
    mass: SymbolicInput = 1,
    at: Mapping[sympy.Symbol | str, SymbolicInput] | None = None,
    x: sympy.Symbol | str | None = None,
    v: sympy.Symbol | str | None = None,
) -> tuple[sympy.Expr, sympy.Expr]:
    """Exact linearization ``(a_x, a_v) = (F_x/m, F_v/m)`` of a force law at a point.

    Parameters
    ----------
    force : sympy.Expr or str
        ``F(x, v)``. A string is parsed safely by :func:`parse_expression`;
        names other than the state become symbols without assumptions.
    mass : sympy.Expr, str or number, optional
        The mass ``m`` (default 1). Must not depend on the state and must not be
        provably ≤ 0.
    at : dict, optional
        The operating point, keyed by the state symbols or their names
        (``{"x": pi}``); missing coordinates are 0. Default ``x = v = 0``.
    x, v : sympy.Symbol or str, optional
        The state symbols; default :data:`X` and :data:`V` (``Symbol("x")``,
        ``Symbol("v")``, no assumptions). A string force refers to them by name.

    Returns
    -------
    a_x, a_v : sympy.Expr
        ``∂F/∂x / m`` and ``∂F/∂v / m`` at the operating point.

    Raises
    ------
    InvalidParameterError
        If the force or mass cannot be read, the mass depends on the state or is
        ≤ 0, ``at`` names something other than the state, or the derivatives are
        not finite at the point (e.g. ``1/x`` at ``x = 0``).

    Notes
    -----
    The state is physical, hence real: the derivatives are taken with respect
    to real placeholders, so that ``|v|`` differentiates to ``sign(v)`` (with
    symbols without assumptions sympy would return an expression in ``re`` and
    ``im``). The linearized motion about the point is ``δx'' = a_x δx + a_v δv``.

    Examples
    --------
    >>> import sympy
    >>> linearize("-k*sin(x) - c*v")
    (-k, -c)
    >>> linearize("-k*sin(x) - c*v", at={"x": sympy.pi})   # the inverted pendulum
    (k, -c)
    >>> linearize("-c*v*abs(v)", mass=2, at={"v": 3})      # quadratic drag
    (0, -3*c)
    """
    xs = _as_symbol(x, X, "x")
    vs = _as_symbol(v, V, "v")
    if xs == vs:
        raise InvalidParameterError(f"x and v must be different symbols, got {xs} twice")
    state = {xs.name: xs, vs.name: vs}
    force_expr = _as_expression(force, "force", state)
    mass_expr = _as_expression(mass, "mass", state)
    if mass_expr.has(xs, vs):
        raise InvalidParameterError(f"mass must not depend on the state, got {mass_expr}")
    if mass_expr.is_positive is False or _has_non_finite(mass_expr):
        raise InvalidParameterError(f"mass must be > 0, got {mass_expr}")
    point = _operating_point(at, xs, vs)
    # Real placeholders: see Notes.
    x_real, v_real = sympy.Dummy("x", real=True), sympy.Dummy("v", real=True)
    real_force = force_expr.xreplace({xs: x_real, vs: v_real})
    at_point = {x_real: point[xs], v_real: point[vs]}
    result = []
    for wrt, name in ((x_real, "a_x"), (v_real, "a_v")):
        with _time_limit(f"force {force_expr}"):
            exact = sympy.diff(real_force, wrt)
            names = {x_real: xs, v_real: vs}
            _check_differentiable(exact, at_point, force_expr, point, name, names)
            derivative = exact.subs(at_point, simultaneous=True)
        value = derivative / mass_expr
        if _has_non_finite(value):
            raise InvalidParameterError(
                f"force {force_expr} is not differentiable at {_format_point(point)}: "
                f"{name} = {value}"
            )
        result.append(value.xreplace({x_real: xs, v_real: vs}))
    return result[0], result[1]


#: functions whose derivative does not exist where their argument is 0
_KINKS = (sympy.sign, sympy.Heaviside, sympy.DiracDelta)


def _check_differentiable(
    derivative: sympy.Expr,
    at_point: Mapping[sympy.Symbol, sympy.Expr],
    force: sympy.Expr,
    point: Mapping[sympy.Symbol, sympy.Expr],
    name: str,
    names: Mapping[sympy.Symbol, sympy.Symbol],
) -> None:
    """Refuse a derivative that does not exist at the point (a kink or a jump of the force).

    A derivative holding ``sign(u)``, ``Heaviside(u)`` or ``DiracDelta(u)`` (from
    ``abs``, ``min``/``max`` and ``sign``) with ``u = 0`` at the point is refused
    when its value there depends on the value given to that term (``sign``: −1 or
    1, ``Heaviside``: 0 or 1, ``DiracDelta``: any): the one-sided derivatives
    differ. ``v*abs(v)`` at ``v = 0`` passes (its ``sign(v)`` is multiplied by 0).
    Likewise a ``Piecewise`` with a condition on its boundary at the point whose
    pieces differ there.
    """
    for term in derivative.atoms(*_KINKS, sympy.Piecewise):
        if isinstance(term, sympy.Piecewise):
            values = {sympy.simplify(e.subs(at_point, simultaneous=True)) for e, _ in term.args}
            boundary = any(
                isinstance(c, sympy.core.relational.Relational)
                and sympy.simplify((c.lhs - c.rhs).subs(at_point, simultaneous=True)) == 0
                for _, c in term.args
            )
            if boundary and len(values) > 1:
                _refuse_kink(term, force, point, name, names)
            continue
        argument = term.args[0].subs(at_point, simultaneous=True)
        if not (argument.is_zero or sympy.simplify(argument) == 0):
            continue
        trial = sympy.Dummy("kink")
        replaced = derivative.xreplace({term: trial}).subs(at_point, simultaneous=True)
        if isinstance(term, sympy.DiracDelta):
            depends = sympy.simplify(sympy.diff(replaced, trial)) != 0
        else:
            low = -1 if isinstance(term, sympy.sign) else 0
            depends = sympy.simplify(replaced.subs(trial, low) - replaced.subs(trial, 1)) != 0
        if depends:
            _refuse_kink(term, force, point, name, names)


def _refuse_kink(
    term: sympy.Expr,
    force: sympy.Expr,
    point: Mapping[sympy.Symbol, sympy.Expr],
    name: str,
    names: Mapping[sympy.Symbol, sympy.Symbol],
) -> None:
    shown = term.xreplace(dict(names))
    raise InvalidParameterError(
        f"force {force} is not differentiable at {_format_point(point)}: {name} has the "
        f"term {shown}, whose argument is 0 there (a kink or jump of the force; the one-sided "
        "derivatives differ): linearize about a nearby point"
    )


def _operating_point(
    at: Mapping[Any, Any] | None, xs: sympy.Symbol, vs: sympy.Symbol
) -> dict[sympy.Symbol, sympy.Expr]:
    point: dict[sympy.Symbol, sympy.Expr] = {xs: sympy.Integer(0), vs: sympy.Integer(0)}
    if at is None:
        return point
    if not isinstance(at, Mapping):
        raise InvalidParameterError(f"at must be a dict of state values, got {at!r}")
    by_name = {xs.name: xs, vs.name: vs, xs: xs, vs: vs}
    state = {xs.name: xs, vs.name: vs}
    for key, value in at.items():
        if key not in by_name:
            raise InvalidParameterError(
                f"at: unknown state coordinate {key!r}; use {xs.name!r} and {vs.name!r}"
            )
        expr = _as_expression(value, f"at[{key!s}]", state)
        if expr.has(xs, vs) or _has_non_finite(expr):
            raise InvalidParameterError(f"at[{key!s}] must be a finite value, got {expr}")
        point[by_name[key]] = expr
    return point


def _format_point(point: Mapping[sympy.Symbol, sympy.Expr]) -> str:
    return ", ".join(f"{k} = {val}" for k, val in point.items())


def linearize_numeric(
    force: str,
    mass: float = 1.0,
    params: Mapping[str, float] | None = None,
    at: Mapping[str, float] | None = None,
) -> tuple[float, float]:
    """Linearize a force string with numeric parameters: ``(a_x, a_v)`` as floats.

    This is the entry point of ``dampstab classify --force``.

    Parameters
    ----------
    force : str
        ``F(x, v)`` in the state names ``x``, ``v`` and the names of ``params``;
        read by :func:`parse_expression` (safe, nothing is evaluated as Python).
    mass : float, optional
        The mass, finite and > 0 (default 1).
    params : dict of str to float, optional
        Values of the parameters, e.g. ``{"k": 4.0, "c": 4.0}``. Every name must
        be used by the force.
    at : dict of str to float, optional
        The operating point, keys ``"x"`` and/or ``"v"`` (missing ones are 0).

    Returns
    -------
    a_x, a_v : float
        ``F_x/m`` and ``F_v/m`` at the point, correctly rounded from the exact
        values at the given floats.

    Raises
    ------
    InvalidParameterError
        If the force has a syntax error or unknown symbols (the message names
        the force and the symbols), a parameter is unused, not finite or named
        ``x``/``v`` or like a function, ``at`` has a key other than ``x``/``v``
        or a non-finite value, ``mass`` is not finite and > 0, or the
        linearization is not finite or not real at the point.

    Notes
    -----
    The derivatives are taken exactly (:func:`linearize`); the numbers are then
    substituted as the exact rationals their binary floats represent and the
    result is evaluated with 30 significant digits before rounding once to a
    float, so e.g. ``c = 2√(km)`` computed in floating point stays within an
    ulp or two of critical.

    Examples
    --------
    >>> linearize_numeric("-k*sin(x) - c*v", params={"k": 4, "c": 4})
    (-4.0, -4.0)
    >>> linearize_numeric("-k*sin(x) - c*v", mass=2, params={"k": 4, "c": 1}, at={"x": 3.14159})
    (1.99999999999295..., -0.5)
    >>> linearize_numeric("-k*x - c*v", params={"k": 1})
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: force '-k*x - c*v': unknown symbol c ...
    """
    mass_value = as_finite_float(mass, "mass")
    if mass_value <= 0:
        raise InvalidParameterError(f"mass must be > 0, got {mass_value:g}")
    values: dict[str, float] = {}
    for name, value in (params or {}).items():
        if not isinstance(name, str) or not name.isidentifier():
            raise InvalidParameterError(f"parameter name must be an identifier, got {name!r}")
        if name in ("x", "v"):
            raise InvalidParameterError(
                f"parameter {name!r} clashes with the state; use 'at' for the operating point"
            )
        if name in _FUNCTIONS:
            raise InvalidParameterError(f"parameter {name!r} clashes with the function {name}()")
        values[name] = as_finite_float(value, f"parameter {name}")
    point: dict[str, float] = {}
    for name, value in (at or {}).items():
        if name not in ("x", "v"):
            raise InvalidParameterError(f"at: unknown state coordinate {name!r}; use 'x' and 'v'")
        point[name] = as_finite_float(value, f"at {name}")
    symbols = {name: sympy.Symbol(name) for name in ("x", "v", *values)}
    force_expr = parse_expression(force, names=(), symbols=symbols, what="force")
    unused = [name for name in values if not force_expr.has(symbols[name])]
    if unused:
        raise InvalidParameterError(
            f"force {force!r} does not use parameter{'s' if len(unused) > 1 else ''} "
            f"{', '.join(unused)}"
        )
    a_x, a_v = linearize(
        force_expr, at={X: _exact(point.get("x", 0.0)), V: _exact(point.get("v", 0.0))}
    )
    substitution = {symbols[name]: _exact(value) for name, value in values.items()}
    mass_exact = _exact(mass_value)
    with _time_limit(f"force {force!r}"):
        return (
            _to_float(a_x.subs(substitution) / mass_exact, "a_x", force),
            _to_float(a_v.subs(substitution) / mass_exact, "a_v", force),
        )


def _exact(value: float) -> sympy.Rational:
    """The exact rational value of a binary float."""
    return sympy.Rational(value)


def _to_float(expr: sympy.Expr, name: str, force: str) -> float:
    if _has_non_finite(expr):
        raise InvalidParameterError(f"force {force!r}: {name} is not finite at this point")
    try:
        number = sympy.N(expr, 30)
        if not number.is_number or _has_non_finite(number):
            raise InvalidParameterError(f"force {force!r}: {name} is not finite at this point")
        real, imag = number.as_real_imag()
        not_real = imag != 0 and abs(imag) > 1e-25 * max(abs(real), 1)
        value = math.inf if not_real else float(real)
    except (TypeError, ValueError, OverflowError, ArithmeticError) as exc:
        # (DiracDelta(0) and the like: "Cannot convert expression to float"; a value
        # beyond mpmath's decimal conversion: decimal.InvalidOperation)
        raise InvalidParameterError(
            f"force {force!r}: {name} cannot be evaluated to a float at this point "
            f"({type(exc).__name__}: it is not a finite real number)"
        ) from None
    if not_real:
        raise InvalidParameterError(f"force {force!r}: {name} = {number} is not real at this point")
    if not math.isfinite(value):
        try:
            shown = f" = {sympy.Float(real, 6)}"
        except (TypeError, ValueError, OverflowError, ArithmeticError):
            shown = ""
        raise InvalidParameterError(f"force {force!r}: {name}{shown} overflows a float")
    return value


# ---------------------------------------------------------------- bridge to numbers


@dataclass(frozen=True)
class NumericLinearization:
    """Fast vectorized ``(a_x, a_v)`` of parameter values; made by :func:`to_numeric`.

    Attributes
    ----------
    a_x, a_v : sympy.Expr
        The symbolic coefficients.
    params : tuple of sympy.Symbol
        The parameters, in the order of the positional arguments of the call.
    """

    a_x: sympy.Expr
    a_v: sympy.Expr
    params: tuple[sympy.Symbol, ...]
    _function: Callable[..., Any] = field(repr=False, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, in call order."""
        return tuple(p.name for p in self.params)

    def __call__(self, *args: ArrayLike, **kwargs: ArrayLike) -> tuple[Any, Any]:
        """Evaluate at parameter values given positionally (in ``params`` order) or by name.

        Parameters
        ----------
        *args, **kwargs : array_like, shape (...)
            One value (or broadcastable array) per parameter.

        Returns
        -------
        a_x, a_v : ndarray of float, shape (...)
            Broadcast to the common shape of the inputs (numpy float64 scalars
            for scalar inputs).

        Raises
        ------
        InvalidParameterError
            If a parameter is missing, unknown, given twice or not finite, or a
            result is not finite (e.g. ``sqrt(k)`` at ``k < 0``); the message
            names the coefficient and the parameter values.
        """
        names = self.names
        if len(args) > len(names):
            raise InvalidParameterError(
                f"expected at most {len(names)} positional values ({', '.join(names)}), "
                f"got {len(args)}"
            )
        bound: dict[str, Any] = dict(zip(names, args, strict=False))
        for key, value in kwargs.items():
            if key not in names:
                raise InvalidParameterError(
                    f"unknown parameter {key!r}; expected: {', '.join(names) or 'none'}"
                )
            if key in bound:
                raise InvalidParameterError(f"parameter {key!r} given twice")
            bound[key] = value
        missing = [n for n in names if n not in bound]
        if missing:
            raise InvalidParameterError(f"missing value for parameter(s) {', '.join(missing)}")
        values = [as_finite_array(bound[n], n) for n in names]
        shape = np.broadcast_shapes(*(val.shape for val in values))
        # Out-of-domain intermediates (sqrt of a negative, log 0) are reported below
        # as one error naming the coefficient, not as RuntimeWarnings.
        with np.errstate(all="ignore"):
            raw = self._function(*values)
        out = []
        for name, result in zip(("a_x", "a_v"), raw, strict=True):
            array = np.broadcast_to(np.asarray(result), shape)
            if np.iscomplexobj(array):
                bad_imag = array.imag != 0
                if np.any(bad_imag):
                    self._raise_bad(name, "not real", bad_imag, values, shape)
                array = array.real
            array = np.array(array, dtype=np.float64)
            bad = ~np.isfinite(array)
            if np.any(bad):
                self._raise_bad(name, "not finite", bad, values, shape)
            out.append(array[()])
        return out[0], out[1]

    def _raise_bad(
        self,
        name: str,
        problem: str,
        bad: NDArray[np.bool_],
        values: Sequence[NDArray[Any]],
        shape: tuple[int, ...],
    ) -> None:
        index = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
        at = ", ".join(
            f"{n}={np.broadcast_to(val, shape)[index]:g}"
            for n, val in zip(self.names, values, strict=True)
        )
        where = f" at index {index}" if index else ""
        expr = self.a_x if name == "a_x" else self.a_v
        raise InvalidParameterError(f"{name} = {expr} is {problem}{where} ({at})")


def to_numeric(
    a_x: SymbolicInput,
    a_v: SymbolicInput,
    params: Sequence[sympy.Symbol | str] = (),
) -> NumericLinearization:
    """The bridge to numbers: fast vectorized ``(a_x, a_v)`` of the parameters.

    Parameters
    ----------
    a_x, a_v : sympy.Expr or str
        Symbolic coefficients, e.g. from :func:`linearize`.
    params : sequence of sympy.Symbol or str
        The parameters, in the order the returned function takes them. Every
        free symbol of ``a_x`` and ``a_v`` must be listed (a name matches the
        free symbol of that name); extra parameters are allowed.

    Returns
    -------
    NumericLinearization
        Callable as ``f(*values)`` or ``f(**values)`` returning ``(a_x, a_v)``
        as float arrays broadcast over the inputs, ready for
        :func:`dampstab.classify`, :func:`dampstab.eigenvalues`, ...

    Raises
    ------
    InvalidParameterError
        If a free symbol is not among ``params`` (the message names it), or a
        parameter is listed twice.

    Notes
    -----
    Uses :func:`sympy.lambdify` with the numpy backend and common
    subexpression elimination; it is the only place dampstab turns symbolic
    coefficients into numeric code.

    Examples
    --------
    >>> import numpy as np
    >>> import dampstab
    >>> a_x, a_v = linearize("-k*sin(x) - c*v", mass="m")
    >>> f = to_numeric(a_x, a_v, ["m", "k", "c"])
    >>> ax, av = f(1.0, 4.0, np.array([1.0, 4.0, 5.0]))
    >>> ax, av
    (array([-4., -4., -4.]), array([-1., -4., -5.]))
    >>> [dampstab.Regime(r).label for r in dampstab.classify(ax, av)]
    ['under-damped', 'critically-damped', 'over-damped']
    """
    ax, av = _pair(a_x, a_v)
    free = {s.name: s for s in ax.free_symbols | av.free_symbols}
    symbols: list[sympy.Symbol] = []
    for p in params:
        if isinstance(p, str):
            symbol = free.get(p, sympy.Symbol(p))
        elif isinstance(p, sympy.Symbol):
            symbol = p
        else:
            raise InvalidParameterError(f"params must be Symbols or names, got {p!r}")
        if symbol in symbols or symbol.name in {s.name for s in symbols}:
            raise InvalidParameterError(f"parameter {symbol} listed twice")
        symbols.append(symbol)
    missing = sorted(
        (s.name for s in ax.free_symbols | av.free_symbols if s not in symbols), key=str
    )
    if missing:
        raise InvalidParameterError(
            f"a_x = {ax}, a_v = {av} depend on {', '.join(missing)}, not in params"
        )
    # Dummy argument names: parameter names need not be valid Python identifiers.
    function = sympy.lambdify(symbols, (ax, av), modules="numpy", cse=True, dummify=True)
    return NumericLinearization(ax, av, tuple(symbols), function)
