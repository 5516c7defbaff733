"""The analysis of an integrator, derived once from its own step (sympy).

Everything :mod:`dampstab.accuracy` needs beyond the step itself comes from one
derivation per integrator class: its ``step`` is applied with sympy entries to
the unit states of :class:`~dampstab.integrators.LinearOscillator` ``(p, q)``
with ``h = 1`` (the dimensionless amplification matrix ``G̃(p, q)``, ``p = h²a_x``,
``q = h a_v``), with the parameters (the ``init`` fields) as symbols, so that
every parameter value shares it. From ``G̃``:

* the characteristic polynomial of ``G̃ − I`` times its denominator, whose
  coefficients are linear forms in ``(1, p, q)`` for the one-stage methods
  (:meth:`~dampstab.integrators.Integrator.increment_polynomial`);
* ``det G̃`` (k = 2, :meth:`~dampstab.integrators.Integrator.unit_step_determinant`);
* ``G̃`` itself in collected form (the lambdified entries, for the methods whose
  predictor–corrector form cancels at stiff steps);
* ``R(z)`` where ``G̃ = R(Ã)``, ``Ã = [[0, 1], [p, q]]``: then
  ``G̃ = G̃_xx I + G̃_xv Ã`` and ``R(z) = G̃_xx + z G̃_xv`` at ``p = z² − qz``
  does not depend on ``q``; with it the ray coefficients of ``|R(z)|² − 1``
  exactly (:class:`~dampstab.integrators.rk.StabilityFunction`).

A class whose ``step`` cannot run with symbolic parameters (a branch on a
parameter's value) is derived per parameter value instead. Imported on the
first analysis of a method, never by ``import dampstab``. The float-to-exact
machinery (:func:`exact_rational`, :func:`exact_floats`,
:func:`exact_integrator`, :func:`unit_step_columns`) is the one
:mod:`dampstab.symbolic` steps integrators with.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
import sympy
from numpy.typing import NDArray

import dampstab
from dampstab import _cache
from dampstab.integrators import _imported
from dampstab.integrators._base import Integrator
from dampstab.integrators._problem import LinearOscillator
from dampstab.integrators.rk import StabilityFunction

__all__ = [
    "Analysis",
    "analysis",
    "derivation",
    "exact_floats",
    "exact_integrator",
    "exact_rational",
    "unit_step_columns",
]

P, Q, Z, W, C = sympy.symbols("p q z w c")


# ---------------------------------------------------------------- floats made exact


def exact_rational(value: float) -> sympy.Expr:
    """The exact number a float coefficient stands for: ``1/6`` for ``0.1666…``.

    A fraction with denominator ≤ 10⁴ within 8 ulps is taken (integrator
    coefficients are simple fractions of simple parameters; a random float is
    that close to one with probability ~1e-7); otherwise the shortest decimal
    that round-trips (``0.123`` → ``123/1000``). Non-finite values stay Floats.

    Uses :class:`fractions.Fraction` only: it runs inside the float converter of
    :func:`exact_floats` and must not sympify a float itself.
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
def exact_floats() -> Iterator[None]:
    """Within the block, Python floats meeting sympy objects become exact rationals.

    A step may contain float literals (``0.5 * h * h``); sympy would turn them
    into Floats, and ``0.5 − 1/6`` computed with Floats leaves residues such as
    ``1e-16·h⁴``. sympy's documented extension point
    ``sympy.core.sympify.converter`` is pointed at :func:`exact_rational` for the
    duration (under a lock) and restored afterwards.
    """
    from sympy.core.sympify import converter

    with _FLOAT_CONVERTER_LOCK:
        previous = converter.get(float, None)
        converter[float] = exact_rational
        try:
            yield
        finally:
            if previous is None:
                del converter[float]
            else:
                converter[float] = previous


def _clone(integrator: Integrator, values: dict[str, Any]) -> Integrator:
    """The integrator with some fields replaced, bypassing ``__post_init__`` (which
    validates numbers and would turn exact values back into floats)."""
    clone = object.__new__(type(integrator))
    for f in dataclasses.fields(integrator):
        object.__setattr__(clone, f.name, values.get(f.name, getattr(integrator, f.name)))
    return clone


def exact_integrator(integrator: Integrator) -> Integrator:
    """The integrator with every float field replaced by the exact rational it stands for.

    Float parameters and fixed coefficients (``newmark_linear``'s β = 1/6) become
    exact, so that a symbolic step has rational, not Float, coefficients.
    """
    exact = {
        f.name: exact_rational(getattr(integrator, f.name))
        for f in dataclasses.fields(integrator)
        if isinstance(getattr(integrator, f.name), float)
    }
    return _clone(integrator, exact) if exact else integrator


def _as_sympy(value: Any) -> sympy.Expr:
    """A state component returned by a step (sympy, a float, or a 0-d object array of one)."""
    if isinstance(value, np.ndarray):
        if value.size != 1:
            raise RuntimeError(f"expected a scalar state component, got shape {value.shape}")
        value = value.reshape(()).item()
    if isinstance(value, float):
        return exact_rational(value)
    return sympy.sympify(value)


def unit_step_columns(
    integrator: Integrator, h: sympy.Expr, a_x: sympy.Expr, a_v: sympy.Expr
) -> sympy.ImmutableMatrix:
    """``G``: the integrator's ``step`` of :class:`LinearOscillator` ``(a_x, a_v)`` by ``h``
    applied to each unit state (column ``j`` from ``e_j``), entries cancelled."""
    problem = LinearOscillator(a_x, a_v)
    size = int(integrator.state_size)
    columns = []
    for j in range(size):
        unit = tuple(sympy.Integer(int(i == j)) for i in range(size))
        with exact_floats():
            new_state = integrator.step(problem, unit, h)
        if len(new_state) != size:
            raise RuntimeError(
                f"{integrator.name}.step returned {len(new_state)} components, state_size is {size}"
            )
        columns.append([sympy.cancel(_as_sympy(c)) for c in new_state])
    return sympy.ImmutableMatrix(size, size, lambda i, j: columns[j][i])


# ---------------------------------------------------------------- the derivation


@dataclass(frozen=True)
class Derivation:
    """What follows from ``G̃(p, q)`` of one class, the parameters as ``symbols``.

    Attributes
    ----------
    symbols : tuple of sympy.Symbol
        The parameters (``init`` fields) the expressions depend on (empty when
        derived at fixed values).
    matrix : sympy.ImmutableMatrix, shape (k, k)
        ``G̃(p, q)``, entries cancelled.
    increment_forms : sympy.ImmutableMatrix, shape (k + 1, 3), or None
        Row ``i``: the coefficient of ``w^i`` in ``den · det(wI − (G̃ − I))`` as
        the linear form ``(1, p, q)``, scaled to a leading ``1 + O(p, q)``; None
        where it is not linear.
    determinant : sympy.Expr or None
        ``det G̃`` (k = 2).
    stability : tuple or None
        ``(numerator, denominator, ray)`` of ``R(z)`` where ``G̃ = R(Ã)`` (with
        parameters: found at their values, by :func:`analysis`):
        coefficients ascending in ``z`` (``denominator[0] = 1``) and the
        coefficients ascending in ``τ`` of ``(|N(τe^{iθ})|² − |D(τe^{iθ})|²)/τ``
        as polynomials in ``c = cos θ``.
    """

    symbols: tuple[sympy.Symbol, ...]
    matrix: sympy.ImmutableMatrix
    increment_forms: sympy.ImmutableMatrix | None
    determinant: sympy.Expr | None
    stability: tuple[tuple[sympy.Expr, ...], tuple[sympy.Expr, ...], tuple[sympy.Expr, ...]] | None


def _parameter_names(cls: type[Integrator]) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls) if f.init)


def _on_disk(cls: type[Integrator], what: str, compute: Callable[[], Any]) -> Any:
    """``compute()`` through the cache on disk (:mod:`dampstab._cache`), keyed by the class,
    ``what`` of it is derived, the versions of dampstab and sympy, and the source of the
    package that defines the steps and derives them (every module of
    :mod:`dampstab.integrators`, this one included) -- as long as the running code is the
    one imported from that source (:func:`dampstab.integrators._imported.unchanged`: no
    file edited since, nothing patched); otherwise it is derived, and not kept.

    Only the package's own classes, defined at the top of its modules (whose source the key
    covers), are kept: a class defined elsewhere (a user's, a test's) can depend on more than
    its source says (two classes made by one factory share a name and a file), and is
    derived every time.
    """
    source = _imported.unchanged()
    if (
        source is None
        or not cls.__module__.startswith(_imported.PACKAGE + ".")
        or "<locals>" in cls.__qualname__
    ):
        return compute()
    key = "|".join(
        (
            f"{cls.__module__}.{cls.__qualname__}",
            what,
            source,
            dampstab.__version__,
            sympy.__version__,
        )
    )
    return _cache.cached("derivations", key, compute)


@functools.cache
def _class_derivation(cls: type[Integrator]) -> Derivation | None:
    """The derivation with the parameters as symbols, or None if the step needs values.

    Cached on disk (:func:`_on_disk`): ~0.1-0.3 s of sympy per class, 1.3 s of the
    1.5 s a ``dampstab compare`` of every method took in a fresh process (the benchmark
    figure "compare in a fresh process: derivations cached on disk vs not")."""
    return _on_disk(cls, "symbolic parameters", lambda: _symbolic_derivation(cls))


def _symbolic_derivation(cls: type[Integrator]) -> Derivation | None:
    names = _parameter_names(cls)
    symbols = tuple(sympy.Symbol(name, real=True) for name in names)
    try:
        template = exact_integrator(cls())
        return _derive(_clone(template, dict(zip(names, symbols, strict=True))), symbols)
    except (TypeError, ValueError, AttributeError):
        # no defaults, or the step needs values (a branch on a parameter: "cannot
        # determine truth value of Relational", math.sqrt of a symbol, ...)
        return None


@functools.lru_cache(maxsize=256)
def _value_derivation(cls: type[Integrator], params: tuple[tuple[str, Any], ...]) -> Derivation:
    # (not kept on disk: every registered class derives with symbolic parameters)
    return _derive(exact_integrator(cls(**dict(params))), ())


def derivation(integrator: Integrator) -> tuple[Derivation, tuple[float, ...]]:
    """The derivation of the integrator's class and the parameter values to evaluate it at."""
    cls = type(integrator)
    shared = _class_derivation(cls)
    if shared is not None:
        return shared, tuple(float(getattr(integrator, n)) for n in _parameter_names(cls))
    return _value_derivation(cls, tuple(sorted(integrator.params.items()))), ()


def _derive(integrator: Integrator, symbols: tuple[sympy.Symbol, ...]) -> Derivation:
    g = unit_step_columns(integrator, sympy.Integer(1), P, Q)
    k = g.shape[0]
    return Derivation(
        symbols=symbols,
        matrix=g,
        increment_forms=_increment_forms(g),
        determinant=sympy.cancel(g.det()) if k == 2 else None,
        stability=_stability_function(g) if k == 2 and not symbols else None,
    )


def _increment_forms(g: sympy.ImmutableMatrix) -> sympy.ImmutableMatrix | None:
    """``den · det(wI − (G̃ − I))`` as linear forms, or None (not linear in ``p, q``)."""
    k = g.shape[0]
    coefficients = [sympy.cancel(c) for c in (g - sympy.eye(k)).charpoly(W).all_coeffs()[::-1]]
    denominator = functools.reduce(sympy.lcm, [sympy.fraction(c)[1] for c in coefficients])
    rows = []
    for c in coefficients:
        poly = sympy.Poly(sympy.cancel(c * denominator), P, Q)
        if poly.total_degree() > 1:
            return None
        rows.append([poly.coeff_monomial(1), poly.coeff_monomial(P), poly.coeff_monomial(Q)])
    # scaled so that the leading coefficient is 1 + O(p, q), as G̃ = I + O(p, q)
    scale = rows[-1][0]
    return sympy.ImmutableMatrix([[sympy.cancel(c / scale) for c in row] for row in rows])


def _stability_function(g: sympy.ImmutableMatrix) -> tuple[Any, Any, Any] | None:
    """``R(z)`` if ``G̃ = R(Ã)`` (a function of the system matrix), else None."""
    a = sympy.Matrix([[0, 1], [P, Q]])
    if any(sympy.cancel(e) != 0 for e in g - (g[0, 0] * sympy.eye(2) + g[0, 1] * a)):
        return None
    r = sympy.cancel((g[0, 0] + Z * g[0, 1]).subs(P, Z**2 - Q * Z))
    if Q in r.free_symbols:
        return None
    numerator, denominator = (sympy.Poly(e, Z) for e in sympy.fraction(r))
    scale = denominator.eval(0)
    num = tuple(sympy.cancel(c / scale) for c in numerator.all_coeffs()[::-1])
    den = tuple(sympy.cancel(c / scale) for c in denominator.all_coeffs()[::-1])
    # |N|² − |D|² on the ray z = τe^{iθ}: Σ_n τ^n Σ_{j+k=n} (n_j n_k − d_j d_k) T_{|j−k|}(c)
    degree = max(len(num), len(den)) - 1
    n_ = list(num) + [0] * (degree + 1 - len(num))
    d_ = list(den) + [0] * (degree + 1 - len(den))
    ray = []
    for n in range(1, 2 * degree + 1):
        total = sum(
            (n_[j] * n_[n - j] - d_[j] * d_[n - j]) * sympy.chebyshevt(abs(2 * j - n), C)
            for j in range(max(0, n - degree), min(n, degree) + 1)
        )
        ray.append(sympy.expand(total))
    return num, den, tuple(ray)


# ---------------------------------------------------------------- numeric evaluation


@dataclass(frozen=True)
class Analysis:
    """The derived hooks of one integrator (class and parameter values), in float64.

    Attributes
    ----------
    increment_polynomial : ndarray, shape (k + 1, 3), or None
    determinant : callable ``(p, q) -> ndarray`` or None
    matrix : callable ``(p, q) -> ndarray, shape (..., k, k)``
    stability : StabilityFunction or None
    """

    increment_polynomial: NDArray[np.float64] | None
    determinant: Callable[[Any, Any], Any] | None
    matrix: Callable[[Any, Any], NDArray[np.float64]]
    stability: StabilityFunction | None


@functools.lru_cache(maxsize=1024)
def _analysis(cls: type[Integrator], params: tuple[tuple[str, Any], ...]) -> Analysis:
    """The derivation at exact parameter values, compiled to float functions.

    The parameters are substituted as the exact rationals they stand for and
    each expression collected again before it is rounded to floats: a
    coefficient such as ``β − γ/2`` of Newmark's ``G̃`` is then exactly 0 at
    ``β = 0.3``, ``γ = 0.6``, where the expanded ``βpq − γpq/2`` evaluated in
    floats would lose every digit at ``ωh = 1e8``.
    """
    d, values = derivation(cls(**dict(params)))
    exact = {s: exact_rational(v) for s, v in zip(d.symbols, values, strict=True)}

    def at(expr: Any) -> Any:
        return sympy.cancel(sympy.sympify(expr).xreplace(exact)) if exact else expr

    k = d.matrix.shape[0]
    entries = sympy.lambdify(
        (P, Q), [[at(e) for e in row] for row in d.matrix.tolist()], modules="numpy", cse=True
    )

    def unit_step_matrix(p: Any, q: Any) -> NDArray[np.float64]:
        p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
        g = np.empty(np.broadcast_shapes(p.shape, q.shape) + (k, k))
        for i, row in enumerate(entries(p, q)):
            for j, entry in enumerate(row):
                g[..., i, j] = entry
        return g

    function = None
    # R(z) at the values: G̃ = R(Ã) can hold at some parameters only (Newmark at β = ¼, γ = ½)
    stability = (
        d.stability
        if not exact or k != 2
        else _stability_function(sympy.ImmutableMatrix(k, k, [at(e) for e in d.matrix]))
    )
    if stability is not None:
        num, den, ray = stability
        ray_function = sympy.lambdify(C, [at(e) for e in ray], modules="numpy")
        function = StabilityFunction(
            tuple(float(at(c)) for c in num),
            tuple(float(at(c)) for c in den),
            ray=functools.partial(_ray_coefficients, ray_function),
        )
    forms = d.increment_forms
    return Analysis(
        increment_polynomial=None
        if forms is None
        else np.array([[float(at(e)) for e in row] for row in forms.tolist()], dtype=float),
        determinant=None
        if d.determinant is None
        else sympy.lambdify((P, Q), at(d.determinant), modules="numpy"),
        matrix=unit_step_matrix,
        stability=function,
    )


def _ray_coefficients(
    ray: Callable[..., Any], cos_theta: NDArray[np.float64]
) -> NDArray[np.float64]:
    c = np.asarray(cos_theta, dtype=float)
    return np.stack([np.broadcast_to(np.asarray(v, float), c.shape) for v in ray(c)], axis=-1)


def analysis(integrator: Integrator) -> Analysis:
    """The derived hooks of a (numeric) integrator, cached per class and parameter values."""
    return _analysis(type(integrator), tuple(sorted(integrator.params.items())))


_imported.record(sys.modules[__name__])  # (patches of this module's functions count too)
