"""Symbolic side of dampstab: exact linearization, regimes and amplification matrices.

This is the only module of dampstab that imports sympy; ``import dampstab`` does
not load it (``dampstab.symbolic`` is imported on first use).

The pieces, following the one currency of the package, the pair ``(a_x, a_v)``:

* :func:`parse_expression` reads a force law from text *safely*: the text is
  parsed by Python's :mod:`ast` and only a whitelist of arithmetic, numbers,
  names and known functions is translated into sympy -- nothing is ever
  evaluated as Python.
* :func:`linearize` turns a force law ``F(x, v)`` and a mass into the exact
  ``a_x = F_x/m`` and ``a_v = F_v/m`` at an operating point;
  :func:`linearize_numeric` does the same for a string and numbers (the CLI).
* :func:`critical_value` solves ``a_v² + 4 a_x = 0`` for a parameter.
* :func:`system_matrix`, :func:`eigenvalues`, :func:`discriminant`,
  :func:`regime_conditions` (sympy relations) and :func:`regime` (exact
  classification of numbers, no tolerance).
* :func:`to_numeric` is the one bridge from symbolic ``(a_x, a_v)`` to fast,
  vectorized numpy functions (:func:`sympy.lambdify`).
* :func:`amplification_matrix` steps the *same* integrator objects that the
  numeric analysis and the particle simulator use
  (:mod:`dampstab.integrators`) with a sympy-valued problem,
  :class:`SymbolicLinearOscillator`, and returns the exact matrix in ``h``,
  ``a_x``, ``a_v``; :func:`characteristic_polynomial`,
  :func:`stability_condition` (Jury/Schur-Cohn), :func:`max_stable_step` and
  :func:`accuracy_series` (exact low-frequency ω̄, ζ̄, period error) build on it.

Limits
------
A force string is untrusted input, and a few characters can ask sympy for
unbounded work. Before sympy sees anything, :func:`parse_expression` refuses
(:class:`~dampstab._validation.InvalidParameterError`, the limit in the
message) a text of more than 10 000 characters, or a syntax tree with more than
:data:`MAX_NODES` (1 000) nodes, nested deeper than :data:`MAX_DEPTH` (40),
with function calls nested deeper than :data:`MAX_CALL_DEPTH` (6), with
``exp``/``sinh``/``cosh`` or powers with a variable exponent nested deeper
than :data:`MAX_GROWTH_DEPTH` (2), or with a number literal whose decimal
exponent exceeds :data:`MAX_LITERAL_EXPONENT` (400) either way. While
translating, a power of two numbers is refused above an exponent of 10 000 or
a result of :data:`MAX_NUMBER_DIGITS` (10 000) digits, and a power of an
expression above a total degree of :data:`MAX_POWER_DEGREE` (1 000, the
exponents of nested powers multiplied). :func:`linearize` refuses a derivative
that does not exist at the operating point (a ``sign``, ``Heaviside`` or
``DiracDelta`` term whose argument is 0 there and whose value matters, from
``abs``, ``min``/``max``, ``sign``; or a ``Piecewise`` on its boundary). The
differentiation and numeric evaluation of :func:`linearize` and
:func:`linearize_numeric` then run under a wall-clock limit of
:data:`SYMBOLIC_TIME_LIMIT` (10 s), enforced by a ``SIGALRM`` timer in the main
thread of a POSIX process only (elsewhere the parser's limits alone bound the
work; a single long big-integer operation cannot be interrupted, which is why
the magnitudes are bounded first). The other functions of this module
(amplification matrices, stability conditions) work on the integrators'
registered steps, not on user text, and are not time-limited.

Symbols
-------
The module-level symbols carry no assumptions, so that they are equal to a
user's ``sympy.Symbol("x")``: :data:`X` (``x``), :data:`V` (``v``), :data:`H`
(``h``), :data:`A_X` (``a_x``), :data:`A_V` (``a_v``) and :data:`Z` (``z``, the
variable of characteristic polynomials).

Examples
--------
>>> import sympy
>>> from dampstab import symbolic
>>> k, c, m = sympy.symbols("k c m", positive=True)
>>> symbolic.linearize("-k*sin(x) - c*v", mass=m)
(-k/m, -c/m)
>>> symbolic.critical_value("-k*x - c*v", "c", mass="m", positive=True)
[2*sqrt(k*m)]
>>> symbolic.amplification_matrix("forward_euler")
Matrix([
[    1,         h],
[a_x*h, a_v*h + 1]])
"""

from __future__ import annotations

import ast
import contextlib
import dataclasses
import functools
import math
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np
import sympy
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, as_finite_float
from dampstab.regimes import Regime

__all__ = [
    "MAX_CALL_DEPTH",
    "MAX_DEPTH",
    "MAX_GROWTH_DEPTH",
    "MAX_LITERAL_EXPONENT",
    "MAX_NODES",
    "MAX_NUMBER_DIGITS",
    "MAX_POWER_DEGREE",
    "SYMBOLIC_TIME_LIMIT",
    "A_V",
    "A_X",
    "H",
    "V",
    "X",
    "Z",
    "OMEGA_H",
    "AccuracySeries",
    "NumericLinearization",
    "SymbolicLinearOscillator",
    "accuracy_series",
    "amplification_matrix",
    "characteristic_polynomial",
    "critical_value",
    "discriminant",
    "eigenvalues",
    "linearize",
    "linearize_numeric",
    "max_stable_step",
    "parse_expression",
    "regime",
    "regime_conditions",
    "stability_condition",
    "stable_steps",
    "system_matrix",
    "to_numeric",
    "undamped_stability_limit",
]

#: Position and velocity, the default state symbols (no assumptions).
X = sympy.Symbol("x")
V = sympy.Symbol("v")
#: Step size, stiffness and damping per unit mass (no assumptions).
H = sympy.Symbol("h")
A_X = sympy.Symbol("a_x")
A_V = sympy.Symbol("a_v")
#: Variable of characteristic polynomials.
Z = sympy.Symbol("z")

SymbolicInput = sympy.Expr | str | int | float


# --------------------------------------------------------------------------- parsing

#: Functions a force string may call (name -> sympy function).
_FUNCTIONS: dict[str, Callable[..., sympy.Expr]] = {
    "sin": sympy.sin,
    "cos": sympy.cos,
    "tan": sympy.tan,
    "asin": sympy.asin,
    "acos": sympy.acos,
    "atan": sympy.atan,
    "atan2": sympy.atan2,
    "sinh": sympy.sinh,
    "cosh": sympy.cosh,
    "tanh": sympy.tanh,
    "asinh": sympy.asinh,
    "acosh": sympy.acosh,
    "atanh": sympy.atanh,
    "exp": sympy.exp,
    "log": sympy.log,
    "ln": sympy.log,
    "sqrt": sympy.sqrt,
    "cbrt": sympy.cbrt,
    "abs": sympy.Abs,
    "Abs": sympy.Abs,
    "sign": sympy.sign,
    "erf": sympy.erf,
    "min": sympy.Min,
    "Min": sympy.Min,
    "max": sympy.Max,
    "Max": sympy.Max,
}

#: Named constants (a parameter of the same name takes precedence).
_CONSTANTS: dict[str, sympy.Expr] = {"pi": sympy.pi, "E": sympy.E}

_BINARY_OPERATORS: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}

#: Largest exponent allowed between two numbers: "9**9**9" would otherwise make
#: sympy compute a number with hundreds of millions of digits.
_MAX_NUMERIC_EXPONENT = 10_000

_MAX_EXPRESSION_LENGTH = 10_000
#: most nodes of the syntax tree of one formula
MAX_NODES = 1_000
#: deepest nesting of the syntax tree (operators and calls; a chain ``a + b - c …``
#: or ``a * b / c …`` counts as one level)
MAX_DEPTH = 40
#: deepest nesting of function calls (``tanh(tanh(…))``: each level multiplies the
#: size of the derivative)
MAX_CALL_DEPTH = 6
#: deepest nesting of the fast-growing functions ``exp``, ``sinh``, ``cosh`` and of
#: powers with a non-constant exponent (``exp(exp(exp(10)))`` has 10^9566 digits
#: before its decimal point)
MAX_GROWTH_DEPTH = 2
#: largest decimal exponent of a number literal, either way (``1e99999999`` read
#: exactly is a rational with 10^8 digits)
MAX_LITERAL_EXPONENT = 400
#: most decimal digits of a number the formula computes (``(2**10000)**10000``)
MAX_NUMBER_DIGITS = 10_000
#: largest total degree of a power of a non-constant base, the exponents of nested
#: powers multiplied (``(x+2)**(10**10)``: its derivative at 0 has 3·10⁹ digits)
MAX_POWER_DEGREE = 1_000
#: wall-clock budget of the symbolic work of :func:`linearize` and
#: :func:`linearize_numeric` (seconds; enforced from the main thread only)
SYMBOLIC_TIME_LIMIT = 10.0

#: the fast-growing functions counted by :data:`MAX_GROWTH_DEPTH`
_GROWTH_FUNCTIONS = frozenset({"exp", "sinh", "cosh"})


def _literal_exponent(literal: str) -> int | None:
    """The decimal exponent of a number literal (``"1.5e300"`` -> 300), or None for 0."""
    text = literal.replace("_", "").lower()
    mantissa, _, exponent = text.partition("e")
    digits = mantissa.replace(".", "").lstrip("0")
    if not digits:
        return None
    whole = mantissa.split(".")[0].lstrip("0")
    position = len(whole) - 1 if whole else -(len(mantissa.split(".")[1]) - len(digits) + 1)
    try:
        shift = int(exponent) if exponent else 0
    except ValueError:
        return None
    return position + shift


_CHAIN = {ast.Add: 0, ast.Sub: 0, ast.Mult: 1, ast.Div: 1}


def _check_tree(tree: ast.AST, source: str, error: Callable[[str], Exception]) -> None:
    """Refuse a syntax tree over the size, depth and magnitude limits (no recursion)."""
    stack: list[tuple[ast.AST, int, int, int]] = [(tree, 0, 0, 0)]
    nodes = 0
    while stack:
        node, depth, calls, growth = stack.pop()
        nodes += 1
        if nodes > MAX_NODES:
            raise error(f"expression too large (more than {MAX_NODES} syntax nodes)")
        if depth > MAX_DEPTH:
            raise error(f"expression too deeply nested (more than {MAX_DEPTH} levels)")
        if isinstance(node, ast.Call):
            calls += 1
            if calls > MAX_CALL_DEPTH:
                raise error(
                    f"function calls too deeply nested (more than {MAX_CALL_DEPTH} levels)"
                )
            if isinstance(node.func, ast.Name) and node.func.id in _GROWTH_FUNCTIONS:
                growth += 1
        elif isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            if any(isinstance(n, ast.Name) for n in ast.walk(node.right)):
                growth += 1
        elif isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            if not isinstance(node.value, bool):
                literal = ast.get_source_segment(source, node) or repr(node.value)
                exponent = _literal_exponent(literal)
                if exponent is not None and abs(exponent) > MAX_LITERAL_EXPONENT:
                    raise error(
                        f"number {literal[:40]!r} too large or too small (decimal exponent "
                        f"{exponent}; at most {MAX_LITERAL_EXPONENT} either way)"
                    )
        if growth > MAX_GROWTH_DEPTH:
            raise error(
                f"exp/sinh/cosh or powers with variable exponents nested more than "
                f"{MAX_GROWTH_DEPTH} deep (the values are too large to evaluate)"
            )
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.expr_context, ast.operator, ast.unaryop)):
                continue
            # a chain a + b + c … (or a * b / c …) is one level, as sympy flattens it
            chained = (
                isinstance(node, ast.BinOp)
                and isinstance(child, ast.BinOp)
                and _CHAIN.get(type(node.op)) == _CHAIN.get(type(child.op), -1)
            )
            stack.append((child, depth if chained else depth + 1, calls, growth))


def _digits(number: sympy.Number) -> float:
    """Decimal digits of the larger of a rational's numerator and denominator."""
    if not isinstance(number, sympy.Rational):
        return 0.0 if number == 0 else abs(math.log10(abs(float(number)) or 1.0))
    p, q = abs(int(number.p)), abs(int(number.q))
    return max(p.bit_length(), q.bit_length()) * math.log10(2)


def _power_degree(expr: sympy.Expr) -> float:
    """The degree of ``expr`` in its symbols, the exponents of nested powers multiplied."""
    if not expr.free_symbols:
        return 0.0
    if expr.is_Symbol:
        return 1.0
    if expr.is_Pow:
        base, exponent = expr.args
        if exponent.is_Number:
            return abs(float(exponent)) * _power_degree(base)
        return _power_degree(base)
    degrees = [_power_degree(a) for a in expr.args]
    if expr.is_Mul:
        return sum(degrees)
    return max(degrees, default=0.0)


class _SymbolicTimeout(Exception):
    """Raised by the alarm of :func:`_time_limit`."""


@contextlib.contextmanager
def _time_limit(what: str) -> Iterator[None]:
    """Stop the enclosed sympy work after :data:`SYMBOLIC_TIME_LIMIT` seconds.

    A ``SIGALRM`` timer, hence only in the main thread of a process on a POSIX
    system and only if no other timer is running; elsewhere the work is bounded
    by the parser's limits alone. Nested uses keep the outer deadline.
    """
    import signal

    usable = (
        hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
        and signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
        and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, signal.SIG_IGN, None)
    )
    if not usable:
        yield
        return

    def alarm(signum: int, frame: Any) -> None:
        raise _SymbolicTimeout

    previous = signal.signal(signal.SIGALRM, alarm)
    try:
        signal.setitimer(signal.ITIMER_REAL, SYMBOLIC_TIME_LIMIT)
        try:
            yield
        except _SymbolicTimeout:
            raise InvalidParameterError(
                f"{what}: the symbolic work took more than the limit of "
                f"{SYMBOLIC_TIME_LIMIT:g} s (simplify the expression)"
            ) from None
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
    finally:
        signal.signal(signal.SIGALRM, previous)


class _Translator:
    """Translate a whitelisted Python expression AST into sympy.

    Only these nodes are accepted: numbers (int, float; decimals read exactly as
    rationals), names, unary ``+``/``-``, binary ``+ - * / ** ^`` and calls of the
    functions in :data:`_FUNCTIONS` with positional arguments.
    """

    def __init__(
        self,
        source: str,
        text: str,
        name: str,
        names: Mapping[str, sympy.Expr],
        allowed: frozenset[str] | None,
    ) -> None:
        self.source = source
        self.text = text
        self.name = name
        self.names = names
        self.allowed = allowed
        self.unknown: list[str] = []

    def error(self, message: str) -> InvalidParameterError:
        return InvalidParameterError(f"{self.name} {self.text!r}: {message}")

    def visit(self, node: ast.AST) -> Any:
        if isinstance(node, ast.Expression):
            return self.visit(node.body)
        if isinstance(node, ast.Constant):
            return self.number(node)
        if isinstance(node, ast.Name):
            return self.symbol(node.id)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            operand = self.visit(node.operand)
            return -operand if isinstance(node.op, ast.USub) else operand
        if isinstance(node, ast.BinOp) and type(node.op) in _BINARY_OPERATORS:
            left, right = self.visit(node.left), self.visit(node.right)
            if isinstance(node.op, ast.Pow):
                self.check_power(left, right)
            return _BINARY_OPERATORS[type(node.op)](left, right)
        if isinstance(node, ast.Call):
            return self.call(node)
        raise self.error(f"unsupported syntax {ast.unparse(node)!r}")

    def number(self, node: ast.Constant) -> sympy.Expr:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"unsupported literal {value!r}")
        if isinstance(value, int):
            return sympy.Integer(value)
        # Read the literal as written ("0.1" is 1/10), not its binary float.
        literal = ast.get_source_segment(self.source, node) or repr(value)
        try:
            return sympy.Rational(literal.replace("_", ""))
        except (TypeError, ValueError):
            raise self.error(f"unsupported number {literal!r}") from None

    def symbol(self, identifier: str) -> sympy.Expr:
        if identifier in self.names:
            return self.names[identifier]
        if identifier in _CONSTANTS:
            return _CONSTANTS[identifier]
        if identifier in _FUNCTIONS:
            raise self.error(f"{identifier} is a function; call it as {identifier}(...)")
        if self.allowed is not None and identifier not in self.allowed:
            if identifier not in self.unknown:
                self.unknown.append(identifier)
            return sympy.Symbol(identifier)
        return sympy.Symbol(identifier)

    def call(self, node: ast.Call) -> sympy.Expr:
        if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS:
            raise self.error(
                f"unknown function {ast.unparse(node.func)!r}; "
                f"known: {', '.join(sorted(_FUNCTIONS))}"
            )
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise self.error(f"{node.func.id}() takes positional arguments only")
        args = [self.visit(a) for a in node.args]
        try:
            return _FUNCTIONS[node.func.id](*args)
        except (TypeError, ValueError) as exc:
            raise self.error(f"bad call {ast.unparse(node)!r}: {exc}") from None

    def check_power(self, base: sympy.Expr, exponent: sympy.Expr) -> None:
        if not isinstance(exponent, sympy.Number):
            return
        if isinstance(base, sympy.Number):
            if abs(base) in (0, 1):
                return
            if abs(exponent) > _MAX_NUMERIC_EXPONENT:
                raise self.error(f"exponent {_short_number(exponent)} too large")
            digits = float(abs(exponent)) * max(_digits(base), math.log10(2))
            if digits > MAX_NUMBER_DIGITS:
                raise self.error(
                    f"power too large ({digits:.3g} digits; at most {MAX_NUMBER_DIGITS})"
                )
            return
        degree = float(abs(exponent)) * _power_degree(sympy.sympify(base))
        if degree > MAX_POWER_DEGREE:
            raise self.error(
                f"exponent {_short_number(exponent)} too large: degree {degree:.3g} "
                f"(at most {MAX_POWER_DEGREE})"
            )


def _short_number(value: sympy.Expr) -> str:
    text = str(value) if _digits(value) < 40 else f"of about {_digits(value):.0f} digits"
    return text


def parse_expression(
    text: str,
    names: Iterable[str] | None = None,
    *,
    symbols: Mapping[str, sympy.Expr] | None = None,
    what: str = "force",
) -> sympy.Expr:
    """Parse a formula such as ``"-k*sin(x) - c*v"`` safely into a sympy expression.

    Parameters
    ----------
    text : str
        The formula: numbers, names, ``+ - * / **`` (``^`` also means power),
        parentheses and calls of ``sin cos tan asin acos atan atan2 sinh cosh
        tanh asinh acosh atanh exp log ln sqrt cbrt abs sign erf min max``;
        ``pi`` and ``E`` are constants unless named in ``names``/``symbols``.
    names : iterable of str, optional
        The names the formula may use (besides those of ``symbols``). Any other
        name is an error that lists them all. ``None`` (default) allows any name,
        which then becomes a ``sympy.Symbol`` without assumptions.
    symbols : mapping of str to sympy.Expr, optional
        Names bound to given sympy objects (e.g. the state symbols, or
        parameters with assumptions). Always allowed.
    what : str, optional
        What the formula is, for error messages (default ``"force"``).

    Returns
    -------
    sympy.Expr

    Raises
    ------
    InvalidParameterError
        On a syntax error, unsupported syntax (attributes, subscripts, strings,
        lambdas, comparisons, ...), an unknown function or unknown names; the
        message quotes ``text`` and names the offending part.

    Notes
    -----
    :func:`sympy.parsing.sympy_parser.parse_expr` (and :func:`sympy.sympify` of
    a string) run :func:`eval` on the transformed text and are documented as
    unsafe for untrusted input. Here the text is parsed by :func:`ast.parse`
    and translated node by node from a whitelist, so nothing is evaluated as
    Python. Decimal literals are read exactly as written (``0.1`` is ``1/10``).

    Examples
    --------
    >>> parse_expression("-k*sin(x) - c*v^2")
    -c*v**2 - k*sin(x)
    >>> parse_expression("0.1*x")
    x/10
    >>> parse_expression("-k*x - c*v", names=["x", "v", "k"])
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: force '-k*x - c*v': unknown symbol c ...
    >>> parse_expression("__import__('os').system('true')")
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: force ...: unknown function ...
    """
    if not isinstance(text, str):
        raise InvalidParameterError(f"{what} must be a string, got {type(text).__name__}")
    if len(text) > _MAX_EXPRESSION_LENGTH:
        raise InvalidParameterError(
            f"{what} is too long ({len(text)} characters, at most {_MAX_EXPRESSION_LENGTH})"
        )
    bound = dict(symbols or {})
    allowed = None if names is None else frozenset(names) | frozenset(bound)
    if not text.strip():
        raise InvalidParameterError(f"{what} {text!r}: empty expression")
    # "x^2" means a power, as in sympy's convert_xor; replacing the token before
    # parsing gives it the precedence of "**". No other use of "^" is accepted.
    source = text.strip().replace("^", "**")
    try:
        tree = ast.parse(source, mode="eval")
    except SyntaxError as exc:
        where = (
            f"at column {exc.offset}"
            if exc.offset is not None and 1 <= exc.offset <= len(source)
            else "at the end"
        )
        raise InvalidParameterError(f"{what} {text!r}: syntax error: {exc.msg} ({where})") from None
    except (RecursionError, MemoryError, ValueError):
        raise InvalidParameterError(f"{what} {text!r}: expression too deeply nested") from None
    translator = _Translator(source, text, what, bound, allowed)
    _check_tree(tree, source, translator.error)
    try:
        expr = translator.visit(tree)
    except RecursionError:
        raise InvalidParameterError(f"{what} {text!r}: expression too deeply nested") from None
    degree = _power_degree(sympy.sympify(expr))
    if degree > MAX_POWER_DEGREE:  # x**600*x**600 is merged into x**1200
        raise translator.error(f"degree {degree:.3g} too large (at most {MAX_POWER_DEGREE})")
    if _has_non_finite(sympy.sympify(expr)):
        raise InvalidParameterError(f"{what} {text!r}: not finite (a division by zero?)")
    if translator.unknown:
        plural = "s" if len(translator.unknown) > 1 else ""
        raise InvalidParameterError(
            f"{what} {text!r}: unknown symbol{plural} {', '.join(translator.unknown)} "
            f"(allowed: {', '.join(sorted(allowed or ()))})"
        )
    return sympy.sympify(expr)


def _as_expression(
    value: SymbolicInput, what: str, symbols: Mapping[str, sympy.Expr]
) -> sympy.Expr:
    """A string (parsed safely), a number or a sympy expression, as a sympy expression."""
    if isinstance(value, str):
        return parse_expression(value, symbols=symbols, what=what)
    if isinstance(value, bool):
        raise InvalidParameterError(f"{what} must be an expression or a number, got {value!r}")
    try:
        expr = sympy.sympify(value, strict=True)
    except (sympy.SympifyError, TypeError) as exc:
        raise InvalidParameterError(
            f"{what} must be a sympy expression, a number or a string, got {value!r}"
        ) from exc
    if not isinstance(expr, sympy.Expr):
        raise InvalidParameterError(f"{what} must be a scalar expression, got {value!r}")
    return expr


def _as_symbol(value: sympy.Symbol | str | None, default: sympy.Symbol, what: str) -> sympy.Symbol:
    if value is None:
        return default
    if isinstance(value, str):
        return sympy.Symbol(value)
    if not isinstance(value, sympy.Symbol):
        raise InvalidParameterError(f"{what} must be a sympy Symbol or a name, got {value!r}")
    return value


def _has_non_finite(expr: sympy.Expr) -> bool:
    return bool(expr.has(sympy.nan, sympy.zoo, sympy.oo, -sympy.oo))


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


def _pair(a_x: SymbolicInput, a_v: SymbolicInput) -> tuple[sympy.Expr, sympy.Expr]:
    return _as_expression(a_x, "a_x", {}), _as_expression(a_v, "a_v", {})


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


# ------------------------------------------------------ amplification matrices (§4)


@dataclass(frozen=True)
class SymbolicLinearOscillator:
    """The linear problem ``x'' = a_x x + a_v v`` with sympy coefficients.

    It implements the integrator ↔ problem contract of
    :mod:`dampstab.integrators` (like its numeric twin ``LinearOscillator``), so
    that an integrator's own ``step`` applied to the unit states yields its
    exact amplification matrix.

    Attributes
    ----------
    a_x, a_v : sympy.Expr
        ``∂a/∂x`` and ``∂a/∂v``.
    """

    a_x: sympy.Expr
    a_v: sympy.Expr
    linear: ClassVar[bool] = True

    def acceleration(self, x: Any, v: Any) -> Any:
        """``a(x, v) = a_x x + a_v v``."""
        return self.a_x * x + self.a_v * v

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any:
        """``y`` with ``(1 − cx a_x − cv a_v) y = rhs``."""
        return rhs / (1 - cx * self.a_x - cv * self.a_v)


def _exact_rational(value: float) -> sympy.Expr:
    """The exact number a float coefficient stands for: ``1/6`` for ``0.1666…``.

    A fraction with denominator ≤ 10⁴ within 8 ulps is taken (integrator
    coefficients are simple fractions of simple parameters; a random float is
    that close to one with probability ~1e-7); otherwise the shortest decimal
    that round-trips (``0.123`` → ``123/1000``). Non-finite values stay Floats.

    Uses :class:`fractions.Fraction` only: it runs inside the float converter of
    :func:`_exact_floats` and must not sympify a float itself.
    """
    if not math.isfinite(value):
        return sympy.Float(value)
    exact = Fraction(value)
    simple = exact.limit_denominator(10_000)
    if abs(simple - exact) > 8 * math.ulp(value):
        simple = Fraction(repr(float(value)))
    return sympy.Rational(simple.numerator, simple.denominator)


_FLOAT_CONVERTER_LOCK = threading.Lock()


@contextlib.contextmanager
def _exact_floats() -> Iterator[None]:
    """Within the block, Python floats meeting sympy objects become exact rationals.

    An integrator's step may contain float literals (``0.5 * h * h``); sympy
    would turn them into Floats, and ``0.5 - 1/6`` computed with Floats leaves
    residues such as ``1e-16·h⁴``. sympy's documented extension point
    ``sympy.core.sympify.converter`` is pointed at :func:`_exact_rational` for
    the duration (under a lock) and restored afterwards.
    """
    from sympy.core.sympify import converter

    with _FLOAT_CONVERTER_LOCK:
        previous = converter.get(float, None)
        converter[float] = _exact_rational
        try:
            yield
        finally:
            if previous is None:
                del converter[float]
            else:
                converter[float] = previous


def _exact_integrator(method: str, params: Mapping[str, Any]) -> Any:
    """The registry's integrator, its float fields replaced by exact rationals.

    The integrator validates its parameters (and keeps sympy numbers exact);
    float fields -- float parameters, and fixed coefficients such as
    ``newmark_linear``'s β = 1/6 -- are then swapped for exact numbers so that
    the symbolic step has rational, not float, coefficients. The clone is made
    field by field (bypassing ``__post_init__``, which would turn them back
    into floats).
    """
    from dampstab import integrators

    integrator = integrators.get(method, **dict(params))
    if not dataclasses.is_dataclass(integrator):
        return integrator
    exact = {
        f.name: _exact_rational(getattr(integrator, f.name))
        for f in dataclasses.fields(integrator)
        if isinstance(getattr(integrator, f.name), float)
    }
    if not exact:
        return integrator
    clone = object.__new__(type(integrator))
    for f in dataclasses.fields(integrator):
        object.__setattr__(clone, f.name, exact.get(f.name, getattr(integrator, f.name)))
    return clone


@functools.lru_cache(maxsize=256)
def _amplification_matrix_cached(
    method: str,
    params: tuple[tuple[str, Any], ...],
    h: sympy.Expr,
    a_x: sympy.Expr,
    a_v: sympy.Expr,
) -> sympy.Matrix:
    integrator = _exact_integrator(method, dict(params))
    problem = SymbolicLinearOscillator(a_x, a_v)
    size = int(integrator.state_size)
    columns = []
    for j in range(size):
        unit = tuple(sympy.Integer(int(i == j)) for i in range(size))
        with _exact_floats():
            new_state = integrator.step(problem, unit, h)
        if len(new_state) != size:
            raise RuntimeError(
                f"{method}.step returned {len(new_state)} components, state_size is {size}"
            )
        columns.append([sympy.cancel(_as_sympy(c)) for c in new_state])
    return sympy.ImmutableMatrix(size, size, lambda i, j: columns[j][i])


def amplification_matrix(
    method: str,
    h: SymbolicInput = H,
    a_x: SymbolicInput = A_X,
    a_v: SymbolicInput = A_V,
    **params: Any,
) -> sympy.Matrix:
    """The exact amplification matrix ``G`` of an integrator on ``x'' = a_x x + a_v v``.

    Parameters
    ----------
    method : str
        A key of :data:`dampstab.integrators.METHODS`.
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
    problem :class:`SymbolicLinearOscillator`, from each unit state; column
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
    from dampstab._validation import check_choice
    from dampstab.integrators import METHODS

    check_choice(method, "method", METHODS)
    hh, ax, av = (_floats_as_decimals(e) for e in (_as_expression(h, "h", {}), *_pair(a_x, a_v)))
    for name, value in (("h", hh), ("a_x", ax), ("a_v", av)):
        if _has_non_finite(value) or value.is_extended_real is False:
            raise InvalidParameterError(f"{name} must be real and finite, got {value}")
    if hh.is_positive is False:
        raise InvalidParameterError(f"h must be > 0, got {hh}")
    key = tuple(sorted((name, _hashable(value)) for name, value in params.items()))
    return _amplification_matrix_cached(method, key, hh, ax, av)


def _floats_as_decimals(expr: sympy.Expr) -> sympy.Expr:
    """Replace each Float by the simple fraction or decimal it prints as (-0.1 → -1/10)."""
    return expr.xreplace({f: _exact_rational(float(f)) for f in expr.atoms(sympy.Float)})


def _as_sympy(value: Any) -> sympy.Expr:
    """A state component returned by a step (sympy, or a 0-d object array of one)."""
    if isinstance(value, np.ndarray):
        if value.size != 1:
            raise RuntimeError(f"expected a scalar state component, got shape {value.shape}")
        value = value.reshape(()).item()
    if isinstance(value, float):
        return _exact_rational(value)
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
    method: str,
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
    method: str,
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
    method: str, h: Any, a_x: Any, a_v: Any, params: Mapping[str, Any]
) -> tuple[sympy.Expr, sympy.Expr]:
    matrix = amplification_matrix(method, h, a_x, a_v, **params)
    if matrix.shape != (2, 2):
        raise NotImplementedError(
            f"stability conditions are derived for 2×2 amplification matrices; "
            f"{method} has a state of size {matrix.shape[0]}"
        )
    return sympy.cancel(matrix.trace()), sympy.cancel(matrix.det())


def stable_steps(method: str, a_x: SymbolicInput, a_v: SymbolicInput, **params: Any) -> sympy.Set:
    """The set of step sizes ``h > 0`` for which a step is stable (constant a_x, a_v).

    Parameters
    ----------
    method : str
        A key of :data:`dampstab.integrators.METHODS`.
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
    method: str, a_x: SymbolicInput, a_v: SymbolicInput, **params: Any
) -> sympy.Expr:
    """The exact largest ``h`` such that every step in ``(0, h)`` is stable.

    The exact counterpart of :func:`dampstab.max_stable_step` for constant
    ``a_x``, ``a_v`` (see :func:`stable_steps`).

    Returns
    -------
    sympy.Expr
        ``sympy.oo`` if every ``h > 0`` is stable, ``0`` if no interval
        ``(0, ε)`` is, otherwise the exact bound (e.g. ``2*sqrt(3)``, or a
        ``CRootOf`` when the bound is a root of a polynomial of high degree).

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


def undamped_stability_limit(method: str, **params: Any) -> sympy.Expr:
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
    method: str, order: int = 4, zeta: SymbolicInput = 0, **params: Any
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
        method=method,
        zeta=damping,
        order=order,
        exponent=exponent,
        frequency_ratio=series(modulus),
        damping_ratio=series(-real / modulus),
        period_error=series(sympy.sqrt(1 - damping**2) / imag - 1),
    )
