"""Safe reading of formulas for :mod:`dampstab.symbolic`, with bounded work.

:func:`parse_expression` reads a force law from text *safely*: the text is
parsed by Python's :mod:`ast` and only a whitelist of arithmetic, numbers,
names and known functions is translated into sympy -- nothing is ever
evaluated as Python. The module also holds the symbols shared by the package
and the reading of every input (a string, a number or a sympy expression).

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
"""

from __future__ import annotations

import ast
import contextlib
import math
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import sympy

from dampstab._validation import InvalidParameterError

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
    "parse_expression",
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
                raise error(f"function calls too deeply nested (more than {MAX_CALL_DEPTH} levels)")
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


def _pair(a_x: SymbolicInput, a_v: SymbolicInput) -> tuple[sympy.Expr, sympy.Expr]:
    return _as_expression(a_x, "a_x", {}), _as_expression(a_v, "a_v", {})
