"""Time integrators of ``x'' = a(x, v)``, written once and used twice.

Each integrator is a small frozen dataclass that steps the second-order problem
through a tiny problem interface (:class:`SecondOrderProblem`): the acceleration
``a(x, v)`` and a linear solve with ``I − c_x ∂a/∂x − c_v ∂a/∂v``. The same
``step`` code

* advances a particle scene (the scene implements the interface with sparse
  Jacobians, see :mod:`dampstab.particles`), and
* defines the amplification matrix :func:`amplification_matrix` of the linear
  oscillator ``x'' = a_x x + a_v v``: the step applied to the unit states of
  :class:`LinearOscillator`, vectorized over any broadcastable ``h``, ``a_x``,
  ``a_v``.

So the analysis (:mod:`dampstab.accuracy`) and the simulation cannot disagree,
and adding an integrator is one class plus one registry entry (see
:class:`Integrator`). :data:`METHODS` is the single registry used by the
dispatcher :func:`get`, the CLI choices, the documentation and the tests;
:func:`method_parameters` reads a selection of its methods (names, or names with
parameters) the one way every caller accepts it.

What the analysis needs beyond ``G`` (its characteristic polynomial, ``det G``,
``R(z)`` where ``G = R(hA)``) is derived from the same ``step`` once per class,
with sympy, on the first analysis of a method (:mod:`._derive`); ``import
dampstab.integrators`` does not import sympy.

Modules: ``_problem`` (the problem interface, :func:`solve_stage`), ``_base``
(:class:`Integrator`, the registry, :func:`amplification_matrix`), ``euler``,
``newmark`` (with HHT-α and generalized-α), ``rk`` (tableaus and
:class:`~dampstab.integrators.rk.StabilityFunction`), ``bdf``, ``_derive``.

The step code is plain arithmetic on what the problem returns (no ``np.asarray``
on the linear path), so a :class:`LinearOscillator` with sympy entries and a
sympy ``h`` can be stepped symbolically (:mod:`dampstab.symbolic` does this).

Examples
--------
>>> from dampstab.integrators import get, amplification_matrix
>>> get("newmark", beta=0.25, gamma=0.5)
Newmark(beta=0.25, gamma=0.5)
>>> amplification_matrix("symplectic_euler", 0.1, -1.0, 0.0)
array([[ 0.99,  0.1 ],
       [-0.1 ,  1.  ]])
"""

import sys
import types

from dampstab.integrators import _imported, _problem
from dampstab.integrators._base import (
    METHODS,
    Integrator,
    amplification_matrix,
    dimensionless_step,
    get,
    method_parameters,
    numeric,
    register,
)
from dampstab.integrators._problem import _CHORD_RATE as _CHORD_RATE  # noqa: F401  (set through _Package)
from dampstab.integrators._problem import (
    LinearOscillator,
    NewtonConvergenceError,
    RejectedRootError,
    SecondOrderProblem,
    solve_stage,
)

# the families in registration order (METHODS keeps it): split, not sorted
# isort: split
from dampstab.integrators.euler import (
    BackwardEuler,
    ForwardEuler,
    ImplicitMidpoint,
    SymplecticEuler,
    SymplecticEulerImplicitDamping,
    SymplecticEulerX,
)

# isort: split
from dampstab.integrators.newmark import (
    HHT,
    CentralDifference,
    GeneralizedAlpha,
    Newmark,
    NewmarkLinear,
    Trapezoidal,
    Verlet,
)

# isort: split
from dampstab.integrators.rk import RK4, ExplicitRungeKutta, Heun, Midpoint

# isort: split
from dampstab.integrators.bdf import BDF2

__all__ = [
    "METHODS",
    "BDF2",
    "BackwardEuler",
    "CentralDifference",
    "ExplicitRungeKutta",
    "ForwardEuler",
    "GeneralizedAlpha",
    "HHT",
    "Heun",
    "ImplicitMidpoint",
    "Integrator",
    "LinearOscillator",
    "Midpoint",
    "Newmark",
    "NewmarkLinear",
    "NewtonConvergenceError",
    "RK4",
    "RejectedRootError",
    "SecondOrderProblem",
    "SymplecticEuler",
    "SymplecticEulerImplicitDamping",
    "SymplecticEulerX",
    "Trapezoidal",
    "Verlet",
    "amplification_matrix",
    "dimensionless_step",
    "get",
    "method_parameters",
    "numeric",
    "register",
    "solve_stage",
]


class _Package(types.ModuleType):
    """Setting ``solve_stage`` or ``_CHORD_RATE`` on the package (tests monkeypatch them
    here, as on the former single module) sets them where the steps read them."""

    def __setattr__(self, name: str, value: object) -> None:
        for module in _FORWARDED.get(name, ()):
            setattr(module, name, value)
        super().__setattr__(name, value)


_FORWARDED = {
    "solve_stage": tuple(
        sys.modules[f"{__name__}.{family}"] for family in ("euler", "newmark", "bdf")
    ),
    "_CHORD_RATE": (_problem,),
}
sys.modules[__name__].__class__ = _Package

# the code as imported, which the derivations cached on disk are keyed by (_imported)
_imported.take()
