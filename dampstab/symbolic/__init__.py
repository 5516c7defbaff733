"""Symbolic side of dampstab: exact linearization, regimes and amplification matrices.

This is the only package of dampstab that imports sympy; ``import dampstab`` does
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
  :func:`regime_conditions` (sympy relations) and :func:`regime`
  (:func:`dampstab.classify` decided exactly; no tolerance by default).
* :func:`to_numeric` is the one bridge from symbolic ``(a_x, a_v)`` to fast,
  vectorized numpy functions (:func:`sympy.lambdify`).
* :func:`amplification_matrix` steps the *same* integrator objects that the
  numeric analysis and the particle simulator use
  (:mod:`dampstab.integrators`) with a sympy-valued problem (their own
  :class:`~dampstab.integrators.LinearOscillator` with sympy entries), and
  returns the exact matrix in ``h``, ``a_x``, ``a_v``;
  :func:`characteristic_polynomial`, :func:`stability_condition`
  (Jury/Schur-Cohn), :func:`max_stable_step` and :func:`accuracy_series`
  (exact low-frequency ω̄, ζ̄, period error) build on it.

Each name that :mod:`dampstab` also has (:func:`discriminant`,
:func:`eigenvalues`, :func:`amplification_matrix`, :func:`max_stable_step`)
means the same here: this is its exact counterpart, with the same arguments in
the same order and the same meaning of the result. In the 2×2 functions a float
stands for its exact binary value, as it does numerically; the functions of
integrators' steps read a float as the decimal it prints as (``0.1`` → ``1/10``,
like a float parameter: ``0.25`` → ``1/4``).

The package: :mod:`~dampstab.symbolic._parse` (safe reading, its limits and time
budget, the shared symbols), :mod:`~dampstab.symbolic.linearization`,
:mod:`~dampstab.symbolic.regimes` (the exact 2×2 system),
:mod:`~dampstab.symbolic.stability` (exact amplification matrices, stability
conditions, accuracy series) and :mod:`~dampstab.symbolic.steps` (exact stable
steps). Every public name is re-exported here.

Limits
------
A force string is untrusted input; :func:`parse_expression` refuses one that
asks for unbounded work before sympy sees it, and :func:`linearize` and
:func:`linearize_numeric` run under a wall-clock limit of
:data:`SYMBOLIC_TIME_LIMIT` seconds: see :mod:`dampstab.symbolic._parse`. The
limits are module attributes of this package (``MAX_NODES``, ``MAX_DEPTH``,
``MAX_CALL_DEPTH``, ``MAX_GROWTH_DEPTH``, ``MAX_LITERAL_EXPONENT``,
``MAX_NUMBER_DIGITS``, ``MAX_POWER_DEGREE``, ``SYMBOLIC_TIME_LIMIT``); setting
one here sets the one the parser reads.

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

import sys
import types
from typing import Any

from dampstab.symbolic import _parse
from dampstab.symbolic._parse import (
    A_V,
    A_X,
    MAX_CALL_DEPTH,
    MAX_DEPTH,
    MAX_GROWTH_DEPTH,
    MAX_LITERAL_EXPONENT,
    MAX_NODES,
    MAX_NUMBER_DIGITS,
    MAX_POWER_DEGREE,
    SYMBOLIC_TIME_LIMIT,
    H,
    V,
    X,
    Z,
    parse_expression,
)
from dampstab.symbolic.linearization import (
    NumericLinearization,
    linearize,
    linearize_numeric,
    to_numeric,
)
from dampstab.symbolic.regimes import (
    critical_value,
    discriminant,
    eigenvalues,
    regime,
    regime_conditions,
    system_matrix,
)
from dampstab.symbolic.stability import (
    OMEGA_H,
    AccuracySeries,
    accuracy_series,
    amplification_matrix,
    characteristic_polynomial,
    stability_condition,
)
from dampstab.symbolic.steps import max_stable_step, stable_steps, undamped_stability_limit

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

#: The parser's limits, read from :mod:`dampstab.symbolic._parse` when a formula is read.
_LIMITS = frozenset(
    {
        "MAX_CALL_DEPTH",
        "MAX_DEPTH",
        "MAX_GROWTH_DEPTH",
        "MAX_LITERAL_EXPONENT",
        "MAX_NODES",
        "MAX_NUMBER_DIGITS",
        "MAX_POWER_DEGREE",
        "SYMBOLIC_TIME_LIMIT",
    }
)


class _Package(types.ModuleType):
    """This package, whose limit attributes write through to the parser's.

    They were attributes of one module, ``dampstab.symbolic``: setting
    ``symbolic.SYMBOLIC_TIME_LIMIT`` (or monkeypatching a limit in a test) must
    keep changing the limit the parser applies.
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _LIMITS:
            setattr(_parse, name, value)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
