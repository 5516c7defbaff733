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
dispatcher :func:`get`, the CLI choices and the documentation.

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

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import (
    InvalidParameterError,
    UnknownMethodError,
    as_finite_array,
    broadcast_named,
    check_in_range,
    check_positive,
)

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
    "numeric",
    "register",
    "solve_stage",
]

State = tuple[Any, ...]


# ---------------------------------------------------------------- the problem interface


@runtime_checkable
class SecondOrderProblem(Protocol):
    """What an integrator needs from ``x'' = a(x, v)``.

    Attributes
    ----------
    linear : bool
        True when ``a`` is affine in ``(x, v)``: the step equations are linear and
        one Newton iteration solves them exactly.

    Methods
    -------
    acceleration(x, v)
        ``a(x, v)``, the same shape as ``x``.
    solve(x, v, cx, cv, rhs)
        ``y`` solving ``(I − cx·A_x(x, v) − cv·A_v(x, v)) y = rhs`` with
        ``A_x = ∂a/∂x``, ``A_v = ∂a/∂v``; ``cx``, ``cv`` scalars (or broadcastable).
    factorization(x, v, cx, cv), optional
        A function ``rhs ↦ y`` doing what ``solve`` does with the matrix at ``(x, v)``
        factorized once. When a problem has it (callable), :func:`solve_stage` uses it
        instead of ``solve`` for non-linear stages and keeps the matrix over Newton
        iterations that converge fast (``SceneProblem`` has it: a sparse LU).
    linearization(x, v, cx, cv), optional
        A pair ``(product, solve)`` at ``(x, v)``: ``product(dx, dv) = A_x dx + A_v dv``
        and ``solve(rhs)`` as ``factorization`` does, from one evaluation of the
        Jacobians. :func:`solve_stage` starts Newton from the stage linearized at the
        step's starting state with them (without it: ``product`` by a central
        difference of ``acceleration``, ``solve`` by ``factorization`` or ``solve``).
    stage_rejection(start, linearized, root), optional
        Why a converged root of a stage is not the continuation of the linearized step,
        or None: each argument is a stage's ``(x, v)`` (the step's starting state, the
        linearized stage, the root). ``SceneProblem`` reports a spring whose orientation
        the root reverses.
    """

    linear: bool

    def acceleration(self, x: Any, v: Any) -> Any: ...

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any: ...


@dataclass(frozen=True, eq=False)
class LinearOscillator:
    """The linear oscillator ``x'' = a_x x + a_v v`` as a :class:`SecondOrderProblem`.

    ``x``, ``v`` and the coefficients broadcast elementwise, so one call steps
    any number of independent oscillators; the "Jacobians" are ``a_x`` and
    ``a_v`` and the solve is a division. The entries may be floats, arrays,
    mpmath numbers or sympy expressions: only arithmetic is used.

    Parameters
    ----------
    a_x, a_v : array_like or scalar, shape (...)
        Stiffness and damping per unit mass (``F_x/m``, ``F_v/m``).

    Examples
    --------
    >>> osc = LinearOscillator(-4.0, -0.5)
    >>> osc.acceleration(1.0, 2.0)
    -5.0
    >>> osc.solve(0.0, 0.0, 0.25, 0.0, 2.0)   # (1 + 0.25·4) y = 2
    1.0
    """

    a_x: Any
    a_v: Any
    linear: ClassVar[bool] = True

    def acceleration(self, x: Any, v: Any) -> Any:
        return self.a_x * x + self.a_v * v

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any:
        return rhs / (1 - cx * self.a_x - cv * self.a_v)


class NewtonConvergenceError(RuntimeError):
    """Newton's method on an implicit step did not converge (non-linear problem).

    Not a :class:`ValueError`: the input is valid, the step is too large (or the
    force law too stiff) for the iteration. Reduce the step.
    """


def _is_zero(c: Any) -> bool:
    return isinstance(c, (int, float)) and c == 0


def _max_abs(a: Any) -> float:
    return float(np.max(np.abs(a))) if np.size(a) else 0.0


#: :func:`solve_stage` keeps a factorized Newton matrix while each update is at most this
#: fraction of the previous one, and refactorizes at the current iterate otherwise.
_CHORD_RATE: float = 0.25
#: A kept matrix's error estimate ``θ/(1 − θ)·|dy|`` is held to this fraction of the tolerance
#: (an estimate from one observed rate: 1.75× the tolerance at worst over 3000 random cubic
#: stages when held to the tolerance itself; within it, like Newton, with this factor).
_CHORD_SAFETY: float = 0.1
#: Armijo's constant of the line search: an update is accepted when it lowers ``½|R|²`` by
#: at least this fraction of the decrease the linearization predicts (``λ|R|²``); the usual
#: 1e-4 (Dennis and Schnabel, "Numerical Methods for Unconstrained Optimization", §6.3).
_ARMIJO: float = 1e-4
#: The line search halves the Newton step at most down to this fraction of it.
_MIN_STEP_FRACTION: float = 2.0**-20
#: A residual within this many ulps of the forces it balances is round-off: no line search
#: (its decrease cannot be measured there, and an update of that size is converged anyway).
_RESIDUAL_NOISE_ULPS: float = 1e3
#: The step of the central difference that stands in for ``A_x dx + A_v dv`` on a problem
#: without ``linearization``, relative to the state: ``eps^(1/3)`` balances the O(t²)
#: truncation against the O(eps/t) round-off. Only the Newton start depends on it.
_DIFFERENCE_STEP: float = float(np.finfo(float).eps) ** (1.0 / 3.0)
#: The root of a stage started at the linearized step is rejected when it lies farther from
#: that start than this many times the first Newton correction: where Newton converges, its
#: iterates stay within twice that correction (Kantorovich's theorem, Ortega and Rheinboldt,
#: "Iterative Solution of Nonlinear Equations in Several Variables", 12.6.2); a root much
#: farther was reached by a path the linearization does not explain (a line search or a jump
#: across a kink of the force law into another branch). The measured ratio stays below 1.1
#: on every converging non-linear stage of the test suite (cloth at 10× its explicit limit).
_ROOT_REGION: float = 8.0


#: The continuation fallback of :func:`solve_stage`: its first step in ``s``, the smallest
#: before it gives up, the most stage solves it makes, and the tolerance of the solves short
#: of ``s = 1`` (only a start for the next).
_CONTINUATION_FIRST: float = 0.125
_CONTINUATION_SMALLEST: float = 2.0**-12
_CONTINUATION_SUBSTEPS: int = 32
_CONTINUATION_RTOL: float = 1e-8


class RejectedRootError(NewtonConvergenceError):
    """Newton converged on an implicit stage, but to a root the step cannot accept.

    The root is not the continuation of the stage linearized at the step's starting
    state (for instance it reverses a spring): another branch of the step equations,
    not the step. Like :class:`NewtonConvergenceError` a failure of the step (reduce it).
    """


def _norm(a: Any) -> float:
    """Euclidean norm (inf where non-finite), for the line search."""
    with np.errstate(over="ignore", invalid="ignore"):
        value = float(np.sqrt(np.sum(np.square(np.abs(a))))) if np.size(a) else 0.0
    return value if math.isfinite(value) else math.inf


def _linearized_stage(
    problem: SecondOrderProblem,
    start: tuple[Any, ...],
    x_pred: Any,
    v_pred: Any,
    cx: Any,
    cv: Any,
    factorize: Any,
) -> tuple[Any, Any, float]:
    """The stage linearized at the start ``(x₀, v₀[, a(x₀, v₀)])``; returns ``(y_lin, solve, Δ)``.

    ``a(x_pred + cx y, v_pred + cv y) ≈ a₀ + A_x (x_pred + cx y − x₀) + A_v (v_pred + cv y − v₀)``
    with the Jacobians at the start, so ``y_lin`` solves ``(I − cx A_x − cv A_v) y =
    a₀ + A_x (x_pred − x₀) + A_v (v_pred − v₀)``: the exact stage of an affine force. ``solve``
    is the solve with that matrix (None when the problem has neither ``linearization`` nor
    ``factorization``) and ``Δ = |y_lin − a₀|`` the change of the stage the linearization
    explains (the size a first correction of it must stay below to be kept).
    """
    x0, v0 = start[0], start[1]
    a0 = start[2] if len(start) > 2 else problem.acceleration(x0, v0)
    dx, dv = x_pred - x0, v_pred - v0
    linearization = getattr(problem, "linearization", None)
    if callable(linearization):
        product, solver = linearization(x0, v0, cx, cv)
        change = product(dx, dv)
    else:
        change = _directional_difference(problem, x0, v0, dx, dv)
        if factorize is not None:
            solver = factorize(x0, v0, cx, cv)
        else:
            solver = None
            y = problem.solve(x0, v0, cx, cv, a0 + change)
            return y, None, _max_abs(y - a0)
    y = solver(a0 + change)
    return y, solver, _max_abs(y - a0)


def _directional_difference(problem: SecondOrderProblem, x0: Any, v0: Any, dx: Any, dv: Any) -> Any:
    """``A_x dx + A_v dv`` at ``(x₀, v₀)`` by a central difference of ``a`` along ``(dx, dv)``."""
    size_x, size_v = _max_abs(dx), _max_abs(dv)
    if size_x == 0 and size_v == 0:
        return 0 * dx
    # the step moves the larger of the two relative to its own scale by _DIFFERENCE_STEP
    relative = max(
        size_x / max(_max_abs(x0), size_x) if size_x else 0.0,
        size_v / max(_max_abs(v0), size_v) if size_v else 0.0,
    )
    t = _DIFFERENCE_STEP / relative
    ahead = problem.acceleration(x0 + t * dx, v0 + t * dv)
    behind = problem.acceleration(x0 - t * dx, v0 - t * dv)
    return (ahead - behind) / (2 * t)


def solve_stage(
    problem: SecondOrderProblem,
    x_pred: Any,
    v_pred: Any,
    cx: Any,
    cv: Any,
    *,
    guess: Any = None,
    linearize_at: tuple[Any, ...] | None = None,
    rtol: float = 1e-12,
    max_iterations: int = 50,
) -> Any:
    """Solve the implicit stage ``y = a(x_pred + cx·y, v_pred + cv·y)``.

    Every implicit method here reduces to this one equation for an acceleration-
    like unknown ``y`` (see each integrator's Notes for ``cx`` and ``cv``).

    Parameters
    ----------
    problem : SecondOrderProblem
    x_pred, v_pred : array_like, shape (n,) or (...)
        The explicit parts of the new position and velocity.
    cx, cv : scalar
        How ``y`` enters them (``cx`` has units of time², ``cv`` of time).
    guess : array_like, optional
        Starting value for non-linear problems (default: ``a(x_pred, v_pred)``);
        ignored with ``linearize_at``.
    linearize_at : tuple, optional
        ``(x₀, v₀)`` or ``(x₀, v₀, a(x₀, v₀))``: the state the step starts from. Non-linear
        problems then start Newton from the stage linearized there (see Notes), and a
        root that is not its continuation is rejected. The implicit integrators pass it.
    rtol : float, optional
        Non-linear problems: stop when the Newton update ``dy`` is below ``rtol``
        times ``|y|``, or no longer moves the new state: ``|cx dy| ≤ rtol |x|``
        and ``|cv dy| ≤ rtol·V`` (max norms; ``V = max(|v|, |x| cv/cx)``).
    max_iterations : int, optional

    Returns
    -------
    y : same type as ``x_pred``

    Raises
    ------
    NewtonConvergenceError
        If a non-linear iteration does not converge, produces non-finite values, or
        its line search finds no decrease of the residual, and the continuation (Notes)
        does not reach the stage either (the first iteration's error is raised).
    RejectedRootError
        (A :class:`NewtonConvergenceError`.) With ``linearize_at``: if the iteration
        converges to a root that is not the continuation of the linearized stage, and
        the continuation finds no acceptable root either.

    Notes
    -----
    Newton's method on ``R(y) = a(x_pred + cx y, v_pred + cv y) − y`` has the
    iteration matrix ``I − cx A_x − cv A_v``, which is exactly ``problem.solve``.

    **Start.** With ``linearize_at`` the first iterate is the linearized step: ``a``
    replaced by its linearization at the step's starting state ``(x₀, v₀)``, one solve
    with the Jacobians there (exact for an affine force). The default start
    ``a(x_pred, v_pred)`` linearizes at the explicit prediction instead, which at large
    steps lies far outside the region of the true step (a 1-D chain at 6× its explicit
    limit: springs already reversed there, and Newton converged to a root with reversed
    springs and 600 times the energy). The first correction uses the matrix factorized at
    the start as a kept matrix (below).

    **Globalization.** An update from a fresh matrix is damped by backtracking (halving)
    until ``|R|²`` falls by Armijo's fraction ``_ARMIJO`` of the predicted decrease, down
    to ``_MIN_STEP_FRACTION`` of the update; an update of a kept matrix that does not lower
    ``|R|`` is undone and the matrix refactorized. Residuals at the round-off level of the
    forces are not tested.

    **Rejection.** With ``linearize_at``, a converged root is rejected
    (:class:`RejectedRootError`) when it lies farther from the linearized step than
    ``_ROOT_REGION`` (8) times the first Newton correction from it, or when the problem's
    ``stage_rejection`` objects (a spring reversed relative to the linearized step or the
    start, for ``SceneProblem``).

    **Continuation.** Where this iteration fails (it stalls where ``|R|`` stops decreasing
    short of zero, diverges, or ends on a rejected root), the stage is followed from the
    step's starting state ``(x₀, v₀)`` (``(x_pred, v_pred)`` without ``linearize_at``) by the
    homotopy ``y = a(x₀ + s (x_pred − x₀ + cx y), v₀ + s (v_pred − v₀ + cv y))``: at ``s = 0``
    its root is ``a(x₀, v₀)``, at ``s = 1`` it is the stage. ``s`` rises from 0 in steps
    that double after each solved substep and halve after a failed one (at most 32 solves,
    steps down to 2⁻¹²), each solved by the same iteration from the secant prediction of
    the previous two roots; a substep whose root the problem's ``stage_rejection`` objects to
    (relative to the start or to the previous root: a jump to another branch) counts as
    failed. Moving the prediction with ``s`` too (not only ``cx`` and ``cv``) keeps every
    substep's new state between the start and the step's: from the prediction alone, with
    springs already reversed there at large steps, the path starts on the wrong branch. The
    root at ``s = 1`` passes ``stage_rejection`` like any other; the distance test, which
    bounds where Newton's own path can go, does not apply to it (the path here is the
    substeps'). It runs only on failure: a step that converges costs what it did. On the
    2-D chain with transverse offsets at 20× its explicit limit this is what lets the
    trapezoidal rule, Newmark and HHT complete.

    **Kept matrix.** A problem with a ``factorization`` has that matrix factorized at the
    first iterate and refactorized after each update, except once two updates in a row have
    contracted by ``_CHORD_RATE`` (1/4) or more and, at the observed rate ``θ``, the
    iterations left can reach the tolerance: near the root the matrix is then kept (the
    chord, or simplified Newton, iteration: a force evaluation and the forward and back
    substitutions of the kept factors per update, converging linearly). From its second
    update on it stops on the error estimate ``θ/(1 − θ)·|dy|`` held to
    ``_CHORD_SAFETY`` (1/10) of the tolerance, ``θ`` the ratio of two of its updates,
    in place of ``|dy|`` (Newton's error after an update is far below it; the first
    kept update stops like Newton's); an update of the kept matrix that does not
    contract is rejected, not applied,
    and the matrix refactorized where the iterate is; ``max_iterations`` counts the
    applied updates. Far from the root, where
    Newton's updates shrink slowly, this is Newton's method. It trades factorizations
    for force evaluations (on the benchmark cloth: 112 instead of 148 factorizations,
    170 instead of 168 evaluations over 20 steps). (Hairer and Wanner, "Solving
    Ordinary Differential Equations II", §IV.8, for the rate and error estimates.)

    For a linear problem one iteration from ``y₀ = 0`` is exact,
    ``y = (I − cx A_x − cv A_v)⁻¹ a(x_pred, v_pred)``: one force evaluation and
    one solve, and plain arithmetic (so symbolic problems can be stepped); ``guess``
    and ``linearize_at`` change nothing there.
    With ``cx = cv = 0`` the stage is explicit and no solve is made.
    """
    if _is_zero(cx) and _is_zero(cv):
        return problem.acceleration(x_pred, v_pred)
    if problem.linear:
        return problem.solve(x_pred, v_pred, cx, cv, problem.acceleration(x_pred, v_pred))
    # a problem that can factorize its Newton matrix once (a sparse LU) keeps it over the
    # iterations that converge fast, near the root (a chord iteration: a force evaluation and
    # the triangular solves of the kept factors per update), and refactorizes otherwise
    factorize = getattr(problem, "factorization", None)
    if not callable(factorize):
        factorize = None
    solver, previous = None, math.nan
    if linearize_at is not None:
        # the matrix at the start is the first (kept) matrix: its correction of the
        # linearized step must stay below the change the linearization explains
        y, solver, previous = _linearized_stage(
            problem, linearize_at, x_pred, v_pred, cx, cv, factorize
        )
        y_linear = y
    else:
        y = problem.acceleration(x_pred, v_pred) if guess is None else guess
    record: list[float] = []
    try:
        y_root = _newton(problem, x_pred, v_pred, cx, cv, y, solver, previous, factorize,
                         rtol, max_iterations, record)
        if linearize_at is not None:
            _check_root(problem, linearize_at, x_pred, v_pred, cx, cv, y_linear, y_root,
                        record[0] if record else math.nan)
        return y_root
    except NewtonConvergenceError as failure:
        # the globalized iteration stalled, diverged or found a root the step rejects: follow
        # the stage from the starting state instead (a homotopy, see Notes)
        start = linearize_at if linearize_at is not None else (x_pred, v_pred)
        y_root = _continuation(problem, start, x_pred, v_pred, cx, cv, factorize, rtol,
                               max_iterations)
        if y_root is None:
            raise failure from None
        if linearize_at is not None:
            _check_root(problem, linearize_at, x_pred, v_pred, cx, cv, y_linear, y_root,
                        math.nan)
        return y_root


def _newton(
    problem: SecondOrderProblem,
    x_pred: Any,
    v_pred: Any,
    cx: Any,
    cv: Any,
    y: Any,
    solver: Any,
    previous: float,
    factorize: Any,
    rtol: float,
    max_iterations: int,
    record: list[float],
) -> Any:
    """The globalized Newton (and chord) iteration of :func:`solve_stage` from ``y``.

    ``solver`` is a kept solve with the Newton matrix (or None), ``previous`` the size of the
    correction it is to stay below (or NaN). The first applied update's size is appended to
    ``record``. Raises :class:`NewtonConvergenceError` where :func:`solve_stage` says.
    """
    # Stop when the update no longer moves the new state: |cx·dy| below rtol of the
    # position scale and |cv·dy| below rtol of the velocity scale. A test on y alone
    # fails at equilibrium, where y is round-off next to the balancing forces.
    abs_cx, abs_cv = _max_abs(cx), _max_abs(cv)
    x_scale = _max_abs(x_pred)
    v_scale = max(_max_abs(v_pred), x_scale * abs_cv / abs_cx if abs_cx else 0.0)
    rejected = None
    size = math.inf
    iteration = streak = 0  # streak: consecutive updates that contracted by _CHORD_RATE
    previous_kept = False  # whether the last applied update came from a kept matrix
    # the line search: the iterate an update started from, with what it needs to be damped
    # or undone -- (y, x, v, residual, |residual|, dy, step fraction, from a fresh matrix)
    base: tuple[Any, ...] | None = None
    while iteration < max_iterations:  # the applied updates (a rejected one is not counted)
        if rejected is None:
            x = x_pred + cx * y
            v = v_pred + cv * y
            residual = problem.acceleration(x, v) - y
            norm = _norm(residual)
            if base is not None and not _decreased(norm, base, residual + y, y):
                y_base, x_base, v_base, r_base, norm_base, dy_base, fraction, fresh = base
                if fresh:  # Newton's direction descends |R|²: a shorter step along it
                    fraction /= 2
                    if fraction < _MIN_STEP_FRACTION:
                        raise NewtonConvergenceError(
                            "the line search of the implicit step found no decrease of the "
                            f"step residual along the Newton direction (|R| = {norm_base:.3g}, "
                            f"iteration {iteration}); reduce the time step"
                        )
                    y = y_base + fraction * dy_base
                    base = (y_base, x_base, v_base, r_base, norm_base, dy_base, fraction, True)
                else:  # a kept matrix's update: undone, the matrix refactorized there
                    y, rejected, base = y_base, (x_base, v_base, r_base, norm_base), None
                # the rates and the streak measured Newton's full steps, not these
                solver, previous, streak, previous_kept = None, math.nan, 0, False
                continue
        else:  # the same iterate again, now with a fresh matrix
            (x, v, residual, norm), rejected = rejected, None
        kept = solver is not None
        if factorize is None and not kept:
            dy = problem.solve(x, v, cx, cv, residual)
        else:
            if not kept:
                solver = factorize(x, v, cx, cv)
            dy = solver(residual)
            change = _max_abs(dy)
            if kept and not (change < previous or change == 0):
                # the kept matrix does not contract (or gives NaN): the update is rejected and
                # the matrix refactorized where the iterate is -- the next attempt is applied
                solver, rejected = None, (x, v, residual, norm)
                continue
        iteration += 1
        base = (y, x, v, residual, norm, dy, 1.0, not kept)
        y = y + dy
        size = _max_abs(dy)
        if not math.isfinite(size):
            raise NewtonConvergenceError(
                f"Newton iteration of the implicit step diverged (non-finite update at "
                f"iteration {iteration}); reduce the time step"
            )
        if not record:
            record.append(size)  # the first applied update (the Newton region's radius)
        rate = size / previous if previous > 0 else math.nan
        # the error left after the update: far below it for Newton (quadratic convergence),
        # about rate/(1 − rate) of it for a kept matrix (linear convergence at that rate) --
        # a rate measured between two of its updates: the first one's ratio to a Newton
        # update says how fast Newton went, not the kept matrix, and it stops like Newton
        chord = kept and previous_kept
        error = size * rate / (1.0 - rate) / _CHORD_SAFETY if chord else size
        moves_x = abs_cx * error > rtol * x_scale
        moves_v = abs_cv * error > rtol * v_scale
        if error <= rtol * _max_abs(y) or not (moves_x or moves_v):
            return y
        streak = streak + 1 if rate <= _CHORD_RATE else 0
        if factorize is not None:
            # keep the matrix after two updates in a row that contracted by _CHORD_RATE (one
            # lucky ratio far from the root is not enough) while, at that rate, the
            # iterations left reach the tolerance; otherwise refactorize at the new iterate
            left = max_iterations - iteration
            if not (streak >= 2 and rate**left * error <= rtol * _max_abs(y)):
                solver = None
        else:
            solver = None  # (the start's matrix serves the first correction only)
        previous_kept = kept
        previous = size
    relative = size / max(_max_abs(y), 1e-300)
    raise NewtonConvergenceError(
        f"Newton iteration of the implicit step did not converge in {max_iterations} "
        f"iterations (last relative update {relative:.3g}, tolerance {rtol:g}); "
        "reduce the time step"
    )


def _continuation(
    problem: SecondOrderProblem,
    start: tuple[Any, ...],
    x_pred: Any,
    v_pred: Any,
    cx: Any,
    cv: Any,
    factorize: Any,
    rtol: float,
    max_iterations: int,
) -> Any:
    """The root of the stage followed from the starting state, or None if it is lost.

    Solves ``y = a(x₀ + s (x_pred − x₀ + cx y), v₀ + s (v_pred − v₀ + cv y))`` for ``s``
    rising from 0 (where ``y = a(x₀, v₀)``) to 1 (the stage itself), each by :func:`_newton`
    from the previous roots' secant prediction; ``s`` grows by a step doubled after each
    success and halved after each failure, in at most ``_CONTINUATION_SUBSTEPS`` solves.
    """
    x0, v0 = start[0], start[1]
    y = start[2] if len(start) > 2 else problem.acceleration(x0, v0)
    dx, dv = x_pred - x0, v_pred - v0
    s, ds = 0.0, _CONTINUATION_FIRST
    y_before, ds_before = None, 0.0  # the root before y, for the secant prediction
    judge = getattr(problem, "stage_rejection", None)
    last = (x0, v0)  # the state of the last root
    for _ in range(_CONTINUATION_SUBSTEPS):
        target = min(1.0, s + ds)
        guess = y if y_before is None else y + ((target - s) / ds_before) * (y - y_before)
        final = target == 1.0
        try:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                y_next = _newton(
                    problem, x0 + target * dx, v0 + target * dv, target * cx, target * cv,
                    guess, None, math.nan, factorize,
                    rtol if final else max(rtol, _CONTINUATION_RTOL), max_iterations, [],
                )
        except (NewtonConvergenceError, ValueError, ArithmeticError):
            y_next = None
        if y_next is not None and callable(judge):
            # a root the problem rejects relative to the start or to the last root: the
            # path jumped to another branch (or left the one the step can accept)
            state = (x0 + target * (dx + cx * y_next), v0 + target * (dv + cv * y_next))
            if judge((x0, v0), last, state):
                y_next = None
        if y_next is None:
            ds = (target - s) / 2
            if ds < _CONTINUATION_SMALLEST:
                return None
            continue
        if final:
            return y_next
        y_before, ds_before = y, target - s
        y, s = y_next, target
        if callable(judge):
            last = state
        ds = 2 * ds_before
    return None


def _decreased(norm: float, base: tuple[Any, ...], forces: Any, y: Any) -> bool:
    """Armijo's test of the residual after an update, or True at the round-off level."""
    norm_base, fraction = base[4], base[6]
    if not math.isfinite(norm):
        return False
    noise = _RESIDUAL_NOISE_ULPS * float(np.finfo(float).eps) * (_norm(forces) + _norm(y))
    if norm <= noise or norm_base <= noise:
        return True
    return norm * norm <= (1.0 - 2.0 * _ARMIJO * fraction) * norm_base * norm_base


def _check_root(
    problem: SecondOrderProblem,
    start: tuple[Any, ...],
    x_pred: Any,
    v_pred: Any,
    cx: Any,
    cv: Any,
    y_linear: Any,
    y: Any,
    first_correction: float,
) -> None:
    """Raise :class:`RejectedRootError` if the root ``y`` does not continue ``y_linear``."""
    distance = _max_abs(y - y_linear)
    if distance > _ROOT_REGION * first_correction:
        raise RejectedRootError(
            f"Newton converged to a root of the implicit step {distance / first_correction:.3g} "
            f"times farther from the linearized step than its first correction (more than "
            f"{_ROOT_REGION:g}): not the continuation of the step; reduce the time step"
        )
    judge = getattr(problem, "stage_rejection", None)
    if callable(judge):
        reason = judge(
            (start[0], start[1]),
            (x_pred + cx * y_linear, v_pred + cv * y_linear),
            (x_pred + cx * y, v_pred + cv * y),
        )
        if reason:
            raise RejectedRootError(
                f"Newton converged to a root of the implicit step that is not the "
                f"continuation of the linearized step: {reason}; reduce the time step"
            )


# ---------------------------------------------------------------- the base class


def _keep_number(value: Any, name: str, low: float, high: float) -> Any:
    """Validate a scalar parameter in [low, high]; keep sympy numbers exact, else float."""
    x = check_in_range(value, name, low, high)
    return value if type(value).__module__.startswith("sympy") else x


@dataclass(frozen=True)
class Integrator:
    """Base class of the integrators of ``x'' = a(x, v)``.

    An integrator is an immutable object whose dataclass fields are its
    (validated) parameters and whose class variables are its metadata.

    To add an integrator:

    1. Subclass :class:`Integrator` as a ``@dataclass(frozen=True)``; declare the
       parameters as fields and validate them in ``__post_init__`` (raise
       :class:`~dampstab._validation.InvalidParameterError` naming the parameter
       and its range).
    2. Set the class variables ``name`` (the registry key), ``description``,
       ``order``, ``implicit``, ``symplectic``, ``state_size`` (``k``),
       ``state_time_powers``, ``force_evaluations`` and ``linear_solves``.
    3. Implement ``step(problem, state, h)`` with arithmetic on
       ``problem.acceleration`` and, for implicit stages, :func:`solve_stage`
       (never ``np.asarray`` on the state: symbolic problems are stepped too).
       Override ``start`` and ``unpack`` if the state is not ``(x, v)``.
    4. If a closed-form stability limit is known, override
       :meth:`closed_form_max_stable_step` (with a reference in its docstring);
       otherwise :func:`dampstab.max_stable_step` searches numerically.
       Optional analysis hooks make the analysis exact where the matrix entries
       cannot: :meth:`stability_function` (``G = R(hA)``), :meth:`multistep_roots`
       (G decouples by eigenvalue), :meth:`unit_step_determinant` (k = 2), and
       :meth:`unit_step_matrix` in closed form when stepping unit states cancels
       (each is held against :meth:`step` by a test).
    5. Decorate the class with ``@register``. It then appears in :data:`METHODS`,
       the CLI and the generic tests (which are parametrized over the registry),
       including the test against an independent derivation of G, which needs
       one more reference in ``tests/test_integrators.py``.

    Attributes
    ----------
    name : str
        Registry key.
    description : str
        One line for tables and ``--help``.
    order : int
        Order of accuracy (global error ``O(h^order)``).
    implicit : bool
        Whether the new position depends implicitly on itself, so the step needs
        the stiffness Jacobian ``∂a/∂x``. (Central difference solves with
        ``I − h/2 ∂a/∂v`` only when the force depends on velocity; it counts as
        explicit, with ``linear_solves = 1``.)
    symplectic : bool
        Whether the map is symplectic for ``a = a(x)`` (canonical form).
    state_size : int
        ``k``: the number of arrays in a state, and the size of the amplification
        matrix.
    state_time_powers : tuple of int
        The power of time in each state component's units relative to position
        (``x``: 0, ``v``: 1, ``a``: 2); used to scale the amplification matrix to
        the dimensionless form that depends on ``(h² a_x, h a_v)`` only.
    force_evaluations : int
        Calls of ``a(x, v)`` per step on a linear problem.
    linear_solves : int
        Calls of ``solve`` per step on a linear problem (Newton: one per
        iteration on a non-linear one).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    order: ClassVar[int] = 0
    implicit: ClassVar[bool] = False
    symplectic: ClassVar[bool] = False
    state_size: ClassVar[int] = 2
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1)
    force_evaluations: ClassVar[int] = 1
    linear_solves: ClassVar[int] = 0

    # ---- the time-stepping face
    def start(self, problem: SecondOrderProblem, x0: Any, v0: Any, h: Any) -> State:
        """The state at ``t = 0`` from the initial position and velocity."""
        return (x0, v0)

    def step(self, problem: SecondOrderProblem, state: State, h: Any) -> State:
        """One step of size ``h``; returns the new state."""
        raise NotImplementedError

    def unpack(self, state: State) -> tuple[Any, Any]:
        """The current ``(x, v)`` of a state."""
        return state[0], state[1]

    # ---- the analysis face
    def closed_form_max_stable_step(
        self, a_x: NDArray[np.float64], a_v: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Closed-form largest stable step for well-posed systems, or None.

        Called by :func:`dampstab.max_stable_step` with broadcast arrays of
        systems that are neither ill-posed nor free. Entries that are NaN (or a
        None result) are found by the numeric boundary search instead.
        """
        return None

    def stability_function(self, z: NDArray[np.complex128]) -> NDArray[np.complex128] | None:
        """``R(z)`` if ``G = R(hA)`` on linear problems (Runge–Kutta type), else None.

        Then the roots of G are exactly ``R(λ h)`` and :mod:`dampstab.accuracy`
        evaluates them at the accurately known eigenvalues instead of
        diagonalizing G (robust at stiff steps). A test checks ``eig G = R(λh)``.
        """
        return None

    def stability_function_increment(
        self, z: NDArray[np.complex128]
    ) -> NDArray[np.complex128] | None:
        """``R(z) − 1`` without cancellation (with :meth:`stability_function`), or None.

        At small steps ``R(λh) = 1 + O(h)`` rounds to 1 and the roots' logarithm
        ``ln g = λh + …`` is lost; from ``R − 1`` it is ``log1p``-accurate.
        """
        return None

    def stability_modulus_excess(self, z: NDArray[np.float64 | np.complex128]) -> Any:
        """``|R(z)|² − 1`` without cancellation (with :meth:`stability_function`), or None."""
        return None

    def increment_polynomial(self) -> NDArray[np.float64] | None:
        """Characteristic polynomial of ``G̃(p, q) − I`` as linear forms in ``(1, p, q)``, or None.

        An array ``c`` of shape ``(k + 1, 3)``: the polynomial in ``w = g − 1``
        is ``Σ_i (c[i, 0] + c[i, 1] p + c[i, 2] q) w^i`` (up to a non-zero
        factor). Its coefficients are exact linear forms (derived with sympy from
        :meth:`step`; a test holds them against ``np.poly`` of the matrix), so
        the roots near ``g = 1`` are accurate relative to ``g − 1`` at any step
        and the discriminant that decides the numerical regime carries no
        cancellation from the leading 1s of ``G = I + O(h)``.
        """
        return None

    def unit_step_determinant(
        self, p: NDArray[np.float64], q: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """``det G̃(p, q)`` in closed form (k = 2), or None.

        The product of the roots; from the entries it cancels to nothing when
        one root is tiny (stiff over-damped systems), so methods that know it
        provide it and :mod:`dampstab.accuracy` takes the small root from it.
        """
        return None

    def multistep_roots(self, z: NDArray[np.complex128]) -> Any:
        """``(principal, spurious)`` roots per eigenvalue ``z = λh`` for linear
        multistep methods whose G decouples by eigenvalue (BDF2), else None."""
        return None

    def unit_step_matrix(
        self, p: NDArray[np.float64], q: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The dimensionless amplification matrix for ``p = h² a_x``, ``q = h a_v``.

        The step with ``h = 1`` of :class:`LinearOscillator` ``(p, q)`` applied to
        the unit states, vectorized: shape ``(..., k, k)``. The state is scaled
        by ``h^state_time_powers`` so the result depends on ``(p, q)`` only.
        """
        k = self.state_size
        problem = LinearOscillator(p[..., None], q[..., None])
        eye = np.eye(k)
        columns = self.step(problem, tuple(eye[i] for i in range(k)), 1.0)
        shape = np.broadcast_shapes(p.shape, q.shape) + (k,)
        return np.stack([np.broadcast_to(c, shape) for c in columns], axis=-2)

    # ---- conveniences
    @property
    def params(self) -> dict[str, Any]:
        """The parameters (the ``init`` dataclass fields) as a dict."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    @property
    def cost(self) -> str:
        """``"<force evaluations> f + <solves> solve"`` per step, for tables."""
        return f"{self.force_evaluations} f + {self.linear_solves} solve"


#: name -> integrator class: the single registry (dispatcher, CLI choices, docs, tests).
METHODS: dict[str, type[Integrator]] = {}


def register(cls: type[Integrator]) -> type[Integrator]:
    """Class decorator: add an integrator class to :data:`METHODS` under ``cls.name``."""
    if not cls.name or cls.name in METHODS:
        raise ValueError(f"integrator name {cls.name!r} is empty or already registered")
    METHODS[cls.name] = cls
    return cls


def get(name: str | Integrator, **params: Any) -> Integrator:
    """The integrator registered as ``name``, with parameters ``params``.

    Parameters
    ----------
    name : str or Integrator
        A key of :data:`METHODS` (an :class:`Integrator` instance is returned
        as is, and then ``params`` must be empty).
    **params
        The integrator's parameters (e.g. ``beta``, ``gamma`` for ``newmark``).

    Raises
    ------
    UnknownMethodError
        If ``name`` is not registered (the message lists the choices).
    InvalidParameterError
        If a parameter is unknown or out of range.

    Examples
    --------
    >>> get("hht", alpha=-0.1).gamma
    0.6
    >>> get("rk5")
    Traceback (most recent call last):
    ...
    dampstab._validation.UnknownMethodError: unknown method 'rk5'; choose one of: ...
    """
    if isinstance(name, Integrator):
        if params:
            raise InvalidParameterError(
                f"parameters {sorted(params)} given with an integrator instance {name!r}"
            )
        return name
    if not isinstance(name, str) or name not in METHODS:
        raise UnknownMethodError(
            f"unknown method {name!r}; choose one of: {', '.join(sorted(METHODS))}"
        )
    cls = METHODS[name]
    allowed = [f.name for f in fields(cls) if f.init]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        accepted = ", ".join(allowed) if allowed else "none"
        raise InvalidParameterError(
            f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for "
            f"method {name!r}; accepted: {accepted}"
        )
    return cls(**params)


# ---------------------------------------------------------------- helpers for closed forms


def _magnitudes(a_x: NDArray[np.float64], a_v: NDArray[np.float64]):
    """|a_x| and |a_v| for the closed forms below (which assume a_x ≤ 0, a_v ≤ 0)."""
    return -a_x, -a_v


def _first_root_of_quadratic(b: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest h > 0 with ``2 + b h + c h² = 0``; inf if the quadratic stays positive.

    With ``u = 1/h`` the first zero in h is at the largest root of
    ``2u² + b u + c``, ``u = (−b + s)/4``, ``s = √(b² − 8c)``; written without
    cancellation, and with every intermediate halved (``s/2 = √((b/2)² − 2c)``
    via ``hypot``, ``√(2|c|) = √2·√|c|``) so that nothing overflows unless the
    result itself is out of range, for ``|b|``, ``|c|`` up to the largest float.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        bb, cc = np.broadcast_arrays(np.asarray(b, float), np.asarray(c, float))
        half_b = 0.5 * bb
        # √(2|c|), correctly rounded unless 2|c| would overflow
        r = np.where(np.abs(cc) < 1e300, np.sqrt(2.0 * np.abs(cc)),
                     math.sqrt(2.0) * np.sqrt(np.abs(cc)))
        s_neg_c = np.hypot(half_b, r)  # c ≤ 0: s/2 = √((b/2)² + 2|c|)
        s_pos_c = np.sqrt(np.clip(np.abs(half_b) - r, 0.0, None)) * np.sqrt(np.abs(half_b) + r)
        real = (cc <= 0) | (np.abs(half_b) >= r)
        half_s = np.where(cc <= 0, s_neg_c, s_pos_c)
        out = np.full(bb.shape, np.inf)
        # b ≤ 0: h = 4/(s − b) = 2/(s/2 − b/2), no cancellation.
        neg = real & (bb <= 0) & ((half_s - half_b) > 0)
        out = np.where(neg, 2.0 / np.where(neg, half_s - half_b, 1.0), out)
        # b > 0: a positive root needs c < 0; h = (s + b)/(−2c) = (s/2 + b/2)/(−c).
        pos = real & (bb > 0) & (cc < 0)
        out = np.where(pos, (half_s + half_b) / np.where(pos, -cc, 1.0), out)
    return out


# ---------------------------------------------------------------- one-step explicit/implicit Euler


@register
@dataclass(frozen=True)
class ForwardEuler(Integrator):
    """Forward (explicit) Euler on the first-order system.

    ``x₁ = x₀ + h v₀``, ``v₁ = v₀ + h a(x₀, v₀)``.

    Notes
    -----
    On the linear oscillator ``G = I + hA``, with roots ``1 + λh``.
    """

    name: ClassVar[str] = "forward_euler"
    description: ClassVar[str] = "forward Euler (explicit, order 1)"
    order: ClassVar[int] = 1

    def step(self, problem, state, h):
        x, v = state
        return (x + h * v, v + h * problem.acceleration(x, v))

    def stability_function(self, z):
        """``R(z) = 1 + z``."""
        return 1 + z

    def stability_function_increment(self, z):
        """``R(z) − 1 = z``."""
        return z

    def stability_modulus_excess(self, z):
        """``|1 + z|² − 1 = 2 Re z + |z|²``."""
        return 2.0 * z.real + np.abs(z) ** 2

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = min over eigenvalues λ ≠ 0 of −2 Re λ / |λ|²``.

        ``|1 + hλ| ≤ 1`` along the ray ``hλ``: ``h ≤ −2 Re λ/|λ|²``. For a
        complex pair (``Re λ = a_v/2``, ``|λ|² = −a_x``) this is
        ``h = |a_v|/|a_x|``, i.e. ``ωh ≤ 2ζ`` (never stable undamped); for real
        roots ``h = 2/|λ_min| = 4/(|a_v| + √(a_v² + 4a_x))``. See Hairer &
        Wanner, *Solving ODEs II*, §IV.2.
        """
        from dampstab.regimes import eigenvalues

        # the eigenvalues are accurate at every scale (power-of-two scaling and an
        # error-free discriminant): a_v² + 4a_x itself overflows already at
        # a_v = −1e160, which made the limit 4/(|a_v| + inf) = 0
        kx, kv = _magnitudes(a_x, a_v)
        lam = eigenvalues(a_x, a_v)
        complex_pair = lam[..., 0].imag != 0
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            pair_limit = kv / np.where(complex_pair, kx, 1.0)
            fastest = np.max(np.abs(lam.real), axis=-1)
            real_limit = np.where(fastest > 0, 2.0 / np.where(fastest > 0, fastest, 1.0), np.inf)
        return np.where(complex_pair, pair_limit, real_limit) + 0.0  # + 0.0: no −0


@register
@dataclass(frozen=True)
class BackwardEuler(Integrator):
    """Backward (implicit) Euler on the first-order system.

    ``v₁ = v₀ + h a(x₁, v₁)``, ``x₁ = x₀ + h v₁``.

    Notes
    -----
    With ``y = a(x₁, v₁)``: ``v₁ = v₀ + h y``, ``x₁ = x₀ + h v₀ + h² y``, so the
    stage is ``cx = h²``, ``cv = h``. ``G = (I − hA)⁻¹``: L-stable.
    """

    name: ClassVar[str] = "backward_euler"
    description: ClassVar[str] = "backward Euler (implicit, L-stable, order 1)"
    order: ClassVar[int] = 1
    implicit: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1

    def step(self, problem, state, h):
        x, v = state
        x_pred = x + h * v
        y = solve_stage(problem, x_pred, v, h * h, h, linearize_at=(x, v))
        v1 = v + h * y
        return (x + h * v1, v1)

    def stability_function(self, z):
        """``R(z) = 1/(1 − z)``."""
        return 1 / (1 - z)

    def stability_function_increment(self, z):
        """``R(z) − 1 = z/(1 − z)``."""
        return z / (1 - z)

    def stability_modulus_excess(self, z):
        """``|R|² − 1 = (2 Re z − |z|²)/|1 − z|²`` (one sign for ``Re z ≤ 0``)."""
        return (2.0 * z.real - np.abs(z) ** 2) / np.abs(1 - z) ** 2

    def closed_form_max_stable_step(self, a_x, a_v):
        """Unconditionally stable (A-stable; Hairer & Wanner II, §IV.3): inf."""
        return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)


@register
@dataclass(frozen=True)
class SymplecticEuler(Integrator):
    """Symplectic Euler, velocity first.

    ``v₁ = v₀ + h a(x₀, v₀)``, then ``x₁ = x₀ + h v₁``.
    """

    name: ClassVar[str] = "symplectic_euler"
    description: ClassVar[str] = "symplectic Euler, velocity first (explicit, order 1)"
    order: ClassVar[int] = 1
    symplectic: ClassVar[bool] = True

    def step(self, problem, state, h):
        x, v = state
        v1 = v + h * problem.acceleration(x, v)
        return (x + h * v1, v1)

    def unit_step_determinant(self, p, q):
        """``det G = 1 + h a_v`` (the position update has unit Jacobian)."""
        return 1.0 + q * np.ones_like(p)

    def increment_polynomial(self):
        """``w² − (p + q) w − p`` (``G̃ − I = [[p, 1 + q], [p, q]]``)."""
        return np.array([[0.0, -1.0, 0.0], [0.0, -1.0, -1.0], [1.0, 0.0, 0.0]])

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = 4 / (|a_v| + √(a_v² + 4|a_x|))``, i.e. ``ωh < 2(√(1+ζ²) − ζ)``.

        Derived from the Jury conditions on ``g² − T g + D`` with
        ``T = 2 + h²a_x + h a_v``, ``D = 1 + h a_v``: ``p(1) = −h²a_x ≥ 0``,
        ``|D| ≤ 1`` and ``p(−1) = 4 + h²a_x + 2h a_v ≥ 0`` (the binding one);
        undamped this is the classic ``ωh < 2`` (Hairer, Lubich & Wanner,
        *Geometric Numerical Integration*, §I.1).
        """
        kx, kv = _magnitudes(a_x, a_v)
        # halved (2/(|a_v|/2 + √((a_v/2)² + |a_x|))) so that |a_v| near the float
        # maximum does not overflow the denominator
        with np.errstate(divide="ignore"):
            return 2.0 / (0.5 * kv + np.hypot(0.5 * kv, np.sqrt(kx)))


@register
@dataclass(frozen=True)
class SymplecticEulerX(SymplecticEuler):
    """Symplectic Euler, position first.

    ``x₁ = x₀ + h v₀``, then ``v₁ = v₀ + h a(x₁, v₀)``. Its characteristic
    polynomial equals that of :class:`SymplecticEuler`, so is its stability limit.
    """

    name: ClassVar[str] = "symplectic_euler_x"
    description: ClassVar[str] = "symplectic Euler, position first (explicit, order 1)"

    def step(self, problem, state, h):
        x, v = state
        x1 = x + h * v
        return (x1, v + h * problem.acceleration(x1, v))


@register
@dataclass(frozen=True)
class SymplecticEulerImplicitDamping(Integrator):
    """Symplectic Euler with the velocity treated implicitly.

    ``v₁ = v₀ + h a(x₀, v₁)``, then ``x₁ = x₀ + h v₁``: explicit in position,
    implicit in velocity (a solve with ``I − h ∂a/∂v``; the stage has ``cx = 0``,
    ``cv = h``).
    """

    name: ClassVar[str] = "symplectic_euler_implicit_damping"
    description: ClassVar[str] = "symplectic Euler, damping implicit (order 1)"
    order: ClassVar[int] = 1
    symplectic: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1

    def step(self, problem, state, h):
        x, v = state
        y = solve_stage(problem, x, v, 0, h)
        v1 = v + h * y
        return (x + h * v1, v1)

    def unit_step_matrix(self, p, q):
        """Closed form of the step's G, ``[[1 + p/(1−q), 1/(1−q)], [p/(1−q), 1/(1−q)]]``.

        ``v₁ = v + h y`` cancels for strong damping (``1 + q/(1−q)``); the
        collected form does not. Tested against :meth:`step`.
        """
        m = 1.0 - q
        g = np.empty(np.broadcast_shapes(p.shape, q.shape) + (2, 2))
        g[..., 0, 0] = 1.0 + p / m
        g[..., 0, 1] = 1.0 / m
        g[..., 1, 0] = p / m
        g[..., 1, 1] = 1.0 / m
        return g

    def unit_step_determinant(self, p, q):
        """``det G = 1/(1 − h a_v)``."""
        return np.ones_like(p) / (1.0 - q)

    def increment_polynomial(self):
        """``(1 − q) w² − (p + q) w − p`` (times ``1 − q``; sympy from :meth:`step`)."""
        return np.array([[0.0, -1.0, 0.0], [0.0, -1.0, -1.0], [1.0, 0.0, -1.0]])

    def closed_form_max_stable_step(self, a_x, a_v):
        """``h_max = (|a_v| + √(a_v² + 4|a_x|)) / |a_x|``, i.e. ``ωh < 2(ζ + √(1+ζ²))``.

        Jury conditions on ``g² − T g + D`` with ``D = 1/(1 − h a_v)`` (≤ 1),
        ``p(1) ∝ −h²a_x ≥ 0`` and ``p(−1) ∝ 4 − 2h a_v + h²a_x ≥ 0`` (binding):
        damping raises the limit; unbounded when ``a_x = 0``.
        """
        kx, kv = _magnitudes(a_x, a_v)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # halved numerator: no overflow for |a_v| near the float maximum
            half = (0.5 * kv + np.hypot(0.5 * kv, np.sqrt(kx))) / np.where(kx == 0, 1.0, kx)
            return np.where(kx == 0, np.inf, 2.0 * half)


# ---------------------------------------------------------------- the Newmark / α family


class _ByParameters:
    """Metadata that depends on the parameters: computed on an instance; on the
    class (registry, docs, CLI) the value for the default parameters."""

    def __init__(self, compute: Any, *, default: Any) -> None:
        self.compute, self.default = compute, default

    def __get__(self, instance: Any, owner: Any = None) -> Any:
        return self.default if instance is None else self.compute(instance)


def _alpha_core(
    problem: SecondOrderProblem,
    x: Any,
    v: Any,
    a: Any,
    h: Any,
    beta: Any,
    gamma: Any,
    alpha_m: Any,
    alpha_f: Any,
    *,
    consistent: bool = False,
) -> tuple[Any, Any, Any]:
    """One step of the generalized-α family from ``(x, v, a)``; returns ``(x₁, v₁, a₁)``.

    Newmark's update ``x₁ = x̂ + βh² a₁``, ``v₁ = v̂ + γh a₁`` with
    ``x̂ = x + h v + h²(½ − β) a``, ``v̂ = v + h(1 − γ) a``, and the balance
    ``(1 − α_m) a₁ + α_m a = a((1 − α_f) x₁ + α_f x, (1 − α_f) v₁ + α_f v)``.
    The unknown ``z = (1 − α_m) a₁ + α_m a`` satisfies the stage equation
    ``z = a(x̃ + cx z, ṽ + cv z)`` with ``cx = κβh²``, ``cv = κγh``,
    ``κ = (1 − α_f)/(1 − α_m)``. Newton starts from the stage linearized at ``(x, v)``
    (with ``a`` as ``a(x, v)`` when ``consistent``; HHT's ``a`` is algorithmic).
    """
    h2 = h * h
    x_hat = x + h * v + (h2 * (1 - 2 * beta) / 2) * a
    v_hat = v + (h * (1 - gamma)) * a
    # β = 0 (central difference) is explicit in x: cx is exactly 0, even where h² overflows
    beta_h2 = 0 if _is_zero(beta) else beta * h2
    # central difference (β = 0) is explicit in position: its stage solves for the velocity
    # at the known new position, which the solve cannot move across a spring; it keeps the
    # plain start (and stays an explicit method: no linearization, no extra factorization)
    start = None if _is_zero(beta) else ((x, v, a) if consistent else (x, v))
    if _is_zero(alpha_m) and _is_zero(alpha_f):  # Newmark: z = a₁
        a1 = solve_stage(problem, x_hat, v_hat, beta_h2, gamma * h, guess=a, linearize_at=start)
    else:
        kappa = (1 - alpha_f) / (1 - alpha_m)
        shift = alpha_m / (1 - alpha_m)
        x_tilde = (1 - alpha_f) * (x_hat - (beta * h2 * shift) * a) + alpha_f * x
        v_tilde = (1 - alpha_f) * (v_hat - (gamma * h * shift) * a) + alpha_f * v
        z = solve_stage(
            problem, x_tilde, v_tilde, kappa * beta * h2, kappa * gamma * h, guess=a,
            linearize_at=start,
        )
        a1 = (z - alpha_m * a) / (1 - alpha_m)
    return (x_hat + beta_h2 * a1, v_hat + (gamma * h) * a1, a1)


@register
@dataclass(frozen=True)
class Newmark(Integrator):
    """Newmark's method with consistent acceleration (state ``(x, v)``).

    Each step evaluates ``a_n = a(x_n, v_n)``, then solves
    ``a₁ = a(x̂ + βh² a₁, v̂ + γh a₁)`` (the stage with ``cx = βh²``, ``cv = γh``)
    and sets ``x₁ = x̂ + βh² a₁``, ``v₁ = v̂ + γh a₁``.

    Parameters
    ----------
    beta : float, in [0, 1]
        Default ¼ (average acceleration, the trapezoidal rule).
    gamma : float, in [0, 1]
        Default ½. Second order iff ``γ = ½``; ``γ > ½`` adds numerical damping,
        ``γ < ½`` negative damping.

    Notes
    -----
    ``β = 0`` is explicit in position (central difference). Stability on the
    undamped oscillator: unconditional for ``2β ≥ γ ≥ ½``, otherwise
    ``ωh < Ω_crit = 1/√(γ/2 − β)`` (Hughes [1]_, Table 9.1.1); the damped limit
    is :meth:`closed_form_max_stable_step`.

    The state is ``(x, v)``, so ``a_n`` is re-evaluated every step: two force
    evaluations per step on a linear problem (carrying ``a₁`` forward, as HHT
    does in its ``(x, v, a)`` state, would save one). In floating point the
    predictor–corrector form loses ``|h²a_x|·eps`` absolutely at very stiff
    steps; :meth:`unit_step_matrix` evaluates the same map in closed form.

    References
    ----------
    .. [1] T. J. R. Hughes, *The Finite Element Method: Linear Static and Dynamic
       Finite Element Analysis*, Dover, 2000, §9.1.
    .. [2] N. M. Newmark, "A method of computation for structural dynamics",
       J. Eng. Mech. Div. ASCE 85 (1959) 67-94.
    """

    beta: float = 0.25
    gamma: float = 0.5

    name: ClassVar[str] = "newmark"
    description: ClassVar[str] = "Newmark (beta, gamma); default average acceleration"
    force_evaluations: ClassVar[int] = 2
    linear_solves: ClassVar[int] = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "beta", _keep_number(self.beta, "beta", 0.0, 1.0))
        object.__setattr__(self, "gamma", _keep_number(self.gamma, "gamma", 0.0, 1.0))

    #: 2 if γ = ½, else 1
    order = _ByParameters(lambda self: 2 if self.gamma == 0.5 else 1, default=2)
    #: β > 0 (β = 0 is explicit in position)
    implicit = _ByParameters(lambda self: self.beta != 0, default=True)
    #: β = 0, γ = ½ only (central difference; Simo, Tarnow & Wong 1992)
    symplectic = _ByParameters(lambda self: self.beta == 0 and self.gamma == 0.5, default=False)

    def step(self, problem, state, h):
        x, v = state
        a = problem.acceleration(x, v)
        x1, v1, _ = _alpha_core(
            problem, x, v, a, h, self.beta, self.gamma, 0, 0, consistent=True
        )
        return (x1, v1)

    def unit_step_matrix(self, p, q):
        """Dimensionless G of the step, in closed form (the same map as :meth:`step`).

        Stepping the unit states through the predictor–corrector form builds
        ``x̂ = 1 + (½ − β)p`` and cancels it against ``βh²a₁``, losing
        ``|p|·eps`` absolutely (every digit at ``ωh = 1e8``). The step's own
        algebra, collected (with sympy) over ``m = 1 − βp − γq``, has no such
        cancellation::

            m G_xx = 1 − γq + (½ − β)p + (β − γ/2)pq
            m G_xv = 1 + (½ − γ)q + (β − γ/2)q²
            m G_vx = p + (γ/2 − β)p²
            m G_vv = 1 + (1 − γ)q + (γ − β)p + (γ/2 − β)pq

        A test holds this against :meth:`step` on the unit states (in floating
        point at moderate ``ωh`` and in 50-digit mpmath at ``ωh = 1e8``).
        """
        beta, gamma = float(self.beta), float(self.gamma)
        split = beta - gamma / 2
        m = 1.0 - beta * p - gamma * q
        g = np.empty(np.broadcast_shapes(p.shape, q.shape) + (2, 2))
        g[..., 0, 0] = (1.0 - gamma * q + (0.5 - beta) * p + split * p * q) / m
        g[..., 0, 1] = (1.0 + (0.5 - gamma) * q + split * q * q) / m
        g[..., 1, 0] = (p - split * p * p) / m
        g[..., 1, 1] = (1.0 + (1.0 - gamma) * q + (gamma - beta) * p - split * p * q) / m
        return g

    def increment_polynomial(self):
        """``m w² − (q + (½ + γ)p) w − p``, ``m = 1 − βp − γq`` (sympy from :meth:`step`)."""
        beta, gamma = float(self.beta), float(self.gamma)
        return np.array([[0.0, -1.0, 0.0], [0.0, -(0.5 + gamma), -1.0], [1.0, -beta, -gamma]])

    def unit_step_determinant(self, p, q):
        """``det G = (1 + (1 − γ)q + (γ − β − ½)p)/m`` (sympy; tested against the entries)."""
        beta, gamma = float(self.beta), float(self.gamma)
        return (1.0 + (1.0 - gamma) * q + (gamma - beta - 0.5) * p) / (1.0 - beta * p - gamma * q)

    def closed_form_max_stable_step(self, a_x, a_v):
        """Exact limit for every β, γ and damping, from the Jury conditions.

        With ``p = h²a_x``, ``q = h a_v`` and ``m = 1 − βp − γq`` the
        characteristic polynomial ``g² − T g + D`` of G has
        ``p(1) = −p/m ≥ 0``,
        ``1 − D = −((2γ − 1)p + 2q)/(2m)`` and
        ``p(−1) = (2 + (1 − 2γ)q + (γ − 2β)p)·2/m``.
        Stability needs ``D ≤ 1`` (for ``γ < ½``: ``h ≤ 2|a_v|/((1 − 2γ)|a_x|)``)
        and ``p(−1) ≥ 0``: the first positive root of
        ``2 + (1 − 2γ)a_v h + (γ − 2β)a_x h²``. Undamped this is
        ``Ω_crit = 1/√(γ/2 − β)``; damped it is Hughes' (9.1.36)
        ``Ω_crit = (ζ(γ − ½) + √(γ/2 − β + ζ²(γ − ½)²))/(γ/2 − β)``
        (Hughes 2000, §9.1). Derived with sympy; tested against the numeric search.
        """
        beta, gamma = float(self.beta), float(self.gamma)
        kx, kv = _magnitudes(a_x, a_v)
        limit = _first_root_of_quadratic((1.0 - 2.0 * gamma) * a_v, (gamma - 2.0 * beta) * a_x)
        if gamma < 0.5:
            with np.errstate(divide="ignore", invalid="ignore"):
                d_limit = np.where(kx == 0, np.inf, 2.0 * kv / ((1.0 - 2.0 * gamma) * kx))
            limit = np.minimum(limit, d_limit)
        return limit


@register
@dataclass(frozen=True)
class NewmarkLinear(Newmark):
    """Newmark's linear-acceleration method, ``β = 1/6``, ``γ = ½``.

    Conditionally stable: ``ωh < 2√3`` undamped (Hughes 2000, Table 9.1.1).
    """

    beta: float = field(default=1.0 / 6.0, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "newmark_linear"
    description: ClassVar[str] = "Newmark linear acceleration (beta=1/6, gamma=1/2)"


@register
@dataclass(frozen=True)
class CentralDifference(Newmark):
    """Central difference: Newmark with ``β = 0``, ``γ = ½``.

    ``x₁ = x₀ + h v₀ + h²/2 a₀``, ``v₁ = v₀ + h/2 (a₀ + a₁)``: explicit in
    position; with a velocity-dependent force ``a₁`` needs one solve with
    ``I − h/2 ∂a/∂v`` (stage ``cx = 0``, ``cv = h/2``). Equivalent to velocity
    Verlet. Stable for ``ω_n h < 2`` at any damping (the damping is implicit);
    at ``ωh = 2`` the double root −1 is defective.

    References
    ----------
    .. [1] T. J. R. Hughes, *The Finite Element Method*, Dover, 2000, §9.1.
    """

    beta: float = field(default=0.0, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "central_difference"
    description: ClassVar[str] = "central difference (Newmark beta=0, gamma=1/2)"
    implicit: ClassVar[bool] = False
    symplectic: ClassVar[bool] = True


@register
@dataclass(frozen=True)
class Verlet(CentralDifference):
    """Velocity Verlet: the same map as :class:`CentralDifference`."""

    name: ClassVar[str] = "verlet"
    description: ClassVar[str] = "velocity Verlet (same map as central_difference)"


@register
@dataclass(frozen=True)
class Trapezoidal(Newmark):
    """The trapezoidal rule (Crank–Nicolson) on the first-order system.

    ``x₁ = x₀ + h/2 (v₀ + v₁)``, ``v₁ = v₀ + h/2 (a₀ + a₁)``, which is exactly
    Newmark's average acceleration ``β = ¼``, ``γ = ½`` with consistent
    acceleration (also for non-linear ``a``). A-stable, not dissipative.
    """

    beta: float = field(default=0.25, init=False)
    gamma: float = field(default=0.5, init=False)

    name: ClassVar[str] = "trapezoidal"
    description: ClassVar[str] = "trapezoidal rule / Crank-Nicolson (A-stable, order 2)"

    def stability_function(self, z):
        """``R(z) = (2 + z)/(2 − z)`` (the Cayley transform)."""
        return (2 + z) / (2 - z)

    def stability_function_increment(self, z):
        """``R(z) − 1 = 2z/(2 − z)``."""
        return 2 * z / (2 - z)

    def stability_modulus_excess(self, z):
        """``|R|² − 1 = 8 Re z/|2 − z|²`` (exactly 0 on the imaginary axis)."""
        return 8.0 * z.real / np.abs(2 - z) ** 2

    def closed_form_max_stable_step(self, a_x, a_v):
        """Unconditionally stable (A-stable; Hairer & Wanner II, §IV.3): inf."""
        return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)


@register
@dataclass(frozen=True)
class ImplicitMidpoint(Integrator):
    """The implicit midpoint rule.

    ``x₁ = x₀ + h v_m``, ``v₁ = v₀ + h a(x_m, v_m)`` with midpoint values
    ``x_m = (x₀ + x₁)/2``, ``v_m = (v₀ + v₁)/2``.

    Notes
    -----
    With ``y = a(x_m, v_m)``: ``v_m = v₀ + h/2 y``, ``x_m = x₀ + h/2 v₀ + h²/4 y``
    (stage ``cx = h²/4``, ``cv = h/2``), then ``v₁ = v₀ + h y``,
    ``x₁ = x₀ + h v₀ + h²/2 y``. Symplectic, A-stable; on linear problems the
    same G as the trapezoidal rule.
    """

    name: ClassVar[str] = "implicit_midpoint"
    description: ClassVar[str] = "implicit midpoint (symplectic, A-stable, order 2)"
    order: ClassVar[int] = 2
    implicit: ClassVar[bool] = True
    symplectic: ClassVar[bool] = True
    linear_solves: ClassVar[int] = 1

    def step(self, problem, state, h):
        x, v = state
        y = solve_stage(problem, x + (h / 2) * v, v, h * h / 4, h / 2, linearize_at=(x, v))
        return (x + h * v + (h * h / 2) * y, v + h * y)

    def stability_function(self, z):
        """``R(z) = (2 + z)/(2 − z)`` (the Cayley transform)."""
        return (2 + z) / (2 - z)

    def stability_function_increment(self, z):
        """``R(z) − 1 = 2z/(2 − z)``."""
        return 2 * z / (2 - z)

    def stability_modulus_excess(self, z):
        """``|R|² − 1 = 8 Re z/|2 − z|²`` (exactly 0 on the imaginary axis)."""
        return 8.0 * z.real / np.abs(2 - z) ** 2

    def closed_form_max_stable_step(self, a_x, a_v):
        """Unconditionally stable (A-stable; Hairer & Wanner II, §IV.3): inf."""
        return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)


# ---------------------------------------------------------------- explicit Runge–Kutta


@dataclass(frozen=True)
class ExplicitRungeKutta(Integrator):
    """An explicit Runge–Kutta method given by its Butcher tableau.

    Applied to the first-order system ``(x, v)' = (v, a(x, v))``: stage ``i``
    has ``X_i = x + h Σ_j A_ij V_j``, ``V_i = v + h Σ_j A_ij K_j``,
    ``K_i = a(X_i, V_i)``; then ``x₁ = x + h Σ b_i V_i``, ``v₁ = v + h Σ b_i K_i``.

    On the linear oscillator ``G = R(hA)`` with the stability polynomial
    ``R(z) = Σ_j r_j z^j``, ``r_j = bᵀ A^{j−1} 1`` (:meth:`stability_polynomial`).
    The stability limit is found exactly per eigenvalue as the first positive
    root of ``(|R(τ e^{iθ})|² − 1)/τ`` (see :meth:`closed_form_max_stable_step`).

    Subclasses set the class variables ``tableau_a`` (tuple of rows) and
    ``tableau_b``.
    """

    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ()
    tableau_b: ClassVar[tuple[float, ...]] = ()

    def step(self, problem, state, h):
        x, v = state
        xs: list[Any] = []
        vs: list[Any] = []
        ks: list[Any] = []
        for row in self.tableau_a:
            xi, vi = x, v
            for coefficient, vj, kj in zip(row, vs, ks, strict=False):
                if coefficient != 0:
                    xi = xi + (coefficient * h) * vj
                    vi = vi + (coefficient * h) * kj
            xs.append(xi)
            vs.append(vi)
            ks.append(problem.acceleration(xi, vi))
        x1, v1 = x, v
        for weight, vi, ki in zip(self.tableau_b, vs, ks, strict=True):
            if weight != 0:
                x1 = x1 + (weight * h) * vi
                v1 = v1 + (weight * h) * ki
        return (x1, v1)

    def stability_function(self, z):
        """``R(z) = Σ r_j z^j`` (Horner; in polar form where that overflows).

        Where Horner's complex products overflow (``|z|^s`` beyond the float
        range, or ``z`` itself infinite: ``|λ|h`` overflowed) ``R`` is
        ``z^s Σ r_{s−j} z^{−j}`` with the modulus and phase combined as
        ``exp(s ln|z| + ln|Σ …|)``, ``s arg z + arg Σ …``: an infinite modulus
        with a defined phase, never NaN (``R(i∞) = +∞`` for RK4).
        """
        r = self.stability_polynomial()
        with np.errstate(over="ignore", invalid="ignore"):
            value = 0 * z
            for coefficient in r[::-1]:
                value = value * z + coefficient
        if np.all(np.isfinite(value)):
            return value
        z = np.asarray(z, dtype=complex)
        bad = ~np.isfinite(value)
        zb = z[bad]
        s = len(r) - 1
        with np.errstate(all="ignore"):
            modulus, angle = np.abs(zb), np.angle(zb)
            u = _polar(1.0 / modulus, -angle)
            tail = 0 * u
            for coefficient in r:  # Σ r_{s−j} u^j, Horner from r_0
                tail = tail * u + coefficient
            log_modulus = s * np.log(modulus) + np.log(np.abs(tail))
            value = np.array(value, dtype=complex)
            big = _polar(np.exp(log_modulus), s * angle + np.angle(tail))
            # a real z has a real R(z): no spurious ±inf imaginary part from sin(sπ) ≠ 0
            big = np.where(zb.imag == 0, big.real + 0j, big)
            value[bad] = big
        return value

    def stability_function_increment(self, z):
        """``R(z) − 1 = z (r₁ + r₂ z + …)`` (Horner without the constant term)."""
        r = self.stability_polynomial()
        value = 0 * z
        for coefficient in r[:0:-1]:
            value = value * z + coefficient
        return value * z

    def stability_modulus_excess(self, z):
        """``|R(z)|² − 1 = τ P(τ)`` with the ray polynomial ``P`` (``τ = |z|``).

        Its low-order coefficients are those of ``e^{2τ cos θ}`` exactly, so
        the excess keeps its relative accuracy at small ``τ`` even on the
        imaginary axis (Heun undamped: ``τ⁴/4``; RK4: ``−τ⁶/72``).
        """
        z = np.asarray(z, dtype=complex)
        tau = np.abs(z)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_theta = np.where(tau > 0, z.real / np.where(tau > 0, tau, 1.0), -1.0)
        coefficients = self._ray_polynomial(cos_theta)
        value = np.zeros(tau.shape)
        for i in range(coefficients.shape[-1] - 1, -1, -1):
            value = value * tau + coefficients[..., i]
        return tau * value

    @classmethod
    def stability_polynomial(cls) -> NDArray[np.float64]:
        """Coefficients ``r_0, …, r_s`` of ``R(z) = Σ r_j z^j`` (``r_j = bᵀA^{j−1}1``)."""
        a = np.array([list(row) + [0.0] * (len(cls.tableau_b) - len(row)) for row in cls.tableau_a])
        b = np.array(cls.tableau_b)
        coefficients = [1.0]
        power = np.ones(len(b))
        for _ in range(len(b)):
            coefficients.append(float(b @ power))
            power = a @ power
        return np.array(coefficients)

    def closed_form_max_stable_step(self, a_x, a_v):
        """Exact per-eigenvalue limit ``h = τ*(θ)/|λ|``, minimized over both roots.

        Heun, explicit midpoint and RK4 (``R = Σ_{k≤s} z^k/k!``, ``s = 2, 4``) take
        ``τ*`` directly: Cardano's formula for ``s = 2``, one Newton step from a
        table for ``s = 4`` (:func:`dampstab._rk_rays.ray_limit`, about fifty
        vectorized operations per system, within 8 ulps of a 50-digit reference).
        Any other tableau scans its ray polynomial (:meth:`_scanned_max_stable_step`).
        """
        from dampstab import _rk_rays

        degree = _rk_rays.truncated_exponential_degree(self.stability_polynomial())
        if degree is None:
            return self._scanned_max_stable_step(a_x, a_v)
        a_x, a_v = np.broadcast_arrays(np.asarray(a_x, dtype=float), np.asarray(a_v, dtype=float))
        limit, converged = _rk_rays.ray_limit(degree, a_x, a_v)
        if not np.all(converged):
            # not reached by any input tested; kept so that a wrong seed cannot give a wrong answer
            limit[~converged] = self._scanned_max_stable_step(a_x[~converged], a_v[~converged])
        return limit

    def _scanned_max_stable_step(self, a_x, a_v):
        """The limit from a scan of the ray polynomial, for any tableau.

        ``G = R(hA)`` has the roots ``R(hλ)``. Along the ray ``z = τ e^{iθ}``
        (``θ = arg λ``), ``|R(z)|² − 1 = Σ_{n≥1} c_n(cos θ) τ^n`` with
        ``c_n = Σ_{j+k=n} r_j r_k T_{|j−k|}(cos θ)`` (``T_m`` Chebyshev), so
        ``P(τ) = Σ c_n τ^{n−1}`` carries no cancellation at small τ; its first
        positive sign change is ``τ*``. For ``n ≤ order`` the coefficients equal
        those of ``e^{2τ cos θ}`` exactly, so undamped limits (``cos θ = 0``)
        see exact zeros: RK4 ``ωh < 2√2``, Heun and midpoint never stable
        (Hairer & Wanner, *Solving ODEs II*, §IV.2).
        """
        from dampstab.regimes import eigenvalues

        lam = eigenvalues(a_x, a_v)
        modulus = np.abs(lam)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_theta = np.where(modulus > 0, lam.real / np.where(modulus > 0, modulus, 1.0), -1.0)
        # τ* depends on cos θ only (−ζ for a complex pair, −1 for real roots): solve once per value
        unique, inverse = np.unique(cos_theta, return_inverse=True)
        tau = _first_sign_change(self._ray_polynomial(unique))[inverse].reshape(cos_theta.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_root = np.where(modulus > 0, tau / modulus, np.inf)
        return np.min(per_root, axis=-1)

    def _ray_polynomial(self, cos_theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coefficients (ascending, shape (..., 2s)) of ``P(τ) = (|R(τe^{iθ})|² − 1)/τ``."""
        r = self.stability_polynomial()
        s = len(r) - 1
        c = np.asarray(cos_theta, dtype=float)
        cheb = [np.ones_like(c), c]
        for _ in range(2, s + 1):
            cheb.append(2.0 * c * cheb[-1] - cheb[-2])
        coefficients = []
        for n in range(1, 2 * s + 1):
            if n <= self.order:
                coefficients.append((2.0 * c) ** n / math.factorial(n))
                continue
            total = np.zeros_like(c)
            for j in range(max(0, n - s), min(n, s) + 1):
                total = total + r[j] * r[n - j] * cheb[abs(2 * j - n)]
            coefficients.append(total)
        return np.stack(coefficients, axis=-1)


def _polar(modulus: Any, phase: Any) -> NDArray[np.complex128]:
    """``modulus · e^{i phase}`` with an infinite modulus giving ±inf or 0 parts, never NaN."""
    with np.errstate(invalid="ignore", over="ignore"):
        c, s = np.cos(phase), np.sin(phase)
        re = np.where(c == 0, 0.0, modulus * c)
        im = np.where(s == 0, 0.0, modulus * s)
    out = np.empty(np.shape(re), dtype=complex)  # (re + 1j*im would make inf·0 = NaN)
    out.real, out.imag = re, im
    return out


def _first_sign_change(
    poly: NDArray[np.float64], *, points_per_decade: int = 24
) -> NDArray[np.float64]:
    """First τ > 0 where ``P(τ) = Σ poly[..., i] τ^i`` becomes positive (inf if never).

    ``P`` is evaluated by Horner's rule on a log grid from a lower bound of its
    smallest positive root (Cauchy: ``|τ| ≥ |a_0|/(|a_0| + max|a_i|)`` after
    removing zero low-order coefficients) up to an upper bound of its largest
    root, then the first sign change is bisected to full precision.
    """
    poly = np.asarray(poly, dtype=float)
    shape = poly.shape[:-1]
    flat = poly.reshape(-1, poly.shape[-1])
    n = flat.shape[0]
    degree = flat.shape[1] - 1
    nonzero = flat != 0
    has_any = nonzero.any(axis=1)
    low = np.where(has_any, np.argmax(nonzero, axis=1), 0)
    high = np.where(has_any, degree - np.argmax(nonzero[:, ::-1], axis=1), 0)
    rows = np.arange(n)
    a_low = np.abs(flat[rows, low])
    a_high = np.abs(flat[rows, high])
    a_max = np.max(np.abs(flat), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tau_lo = np.where(has_any, 0.5 * a_low / (a_low + a_max), 1.0)
        tau_hi = np.where(has_any & (high > low), 2.0 * (1.0 + a_max / a_high), 1.0)
    tau_lo = np.clip(tau_lo, 1e-300, None)

    def evaluate(tau: NDArray[np.float64], idx: NDArray[np.intp]) -> NDArray[np.float64]:
        value = np.zeros_like(tau)
        for i in range(degree, -1, -1):
            value = value * tau + flat[idx, i]
        return value

    out = np.full(n, np.inf)
    positive_at_zero = flat[rows, low] > 0
    out[has_any & positive_at_zero] = 0.0
    active = np.flatnonzero(has_any & ~positive_at_zero & (high > low))
    if active.size:
        decades = np.log10(tau_hi[active] / tau_lo[active])
        m = int(np.ceil(points_per_decade * float(np.max(decades)))) + 2
        lo_log = np.log(tau_lo[active])
        span = np.log(tau_hi[active]) - lo_log
        previous = np.exp(lo_log)
        found = np.zeros(active.size, dtype=bool)
        lower = np.zeros(active.size)
        upper = np.zeros(active.size)
        with np.errstate(over="ignore", invalid="ignore"):
            for j in range(1, m):
                tau = np.exp(lo_log + span * (j / (m - 1)))
                crossed = ~found & (evaluate(tau, active) > 0)
                lower[crossed] = previous[crossed]
                upper[crossed] = tau[crossed]
                found |= crossed
                previous = tau
            sel = np.flatnonzero(found)
            lo_b, hi_b, idx = lower[sel], upper[sel], active[sel]
            for _ in range(200):
                mid = 0.5 * (lo_b + hi_b)
                if not np.any((mid > lo_b) & (mid < hi_b)):
                    break
                pos = evaluate(mid, idx) > 0
                hi_b = np.where(pos, mid, hi_b)
                lo_b = np.where(pos, lo_b, mid)
        out[idx] = hi_b
    return out.reshape(shape)


@register
@dataclass(frozen=True)
class Heun(ExplicitRungeKutta):
    """Heun's explicit second-order Runge–Kutta method (explicit trapezoidal)."""

    name: ClassVar[str] = "heun"
    description: ClassVar[str] = "Heun's RK2 (explicit, order 2)"
    order: ClassVar[int] = 2
    force_evaluations: ClassVar[int] = 2
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (1.0,))
    tableau_b: ClassVar[tuple[float, ...]] = (0.5, 0.5)


@register
@dataclass(frozen=True)
class Midpoint(ExplicitRungeKutta):
    """The explicit midpoint method (RK2)."""

    name: ClassVar[str] = "midpoint"
    description: ClassVar[str] = "explicit midpoint RK2 (order 2)"
    order: ClassVar[int] = 2
    force_evaluations: ClassVar[int] = 2
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (0.5,))
    tableau_b: ClassVar[tuple[float, ...]] = (0.0, 1.0)


@register
@dataclass(frozen=True)
class RK4(ExplicitRungeKutta):
    """The classic fourth-order Runge–Kutta method."""

    name: ClassVar[str] = "rk4"
    description: ClassVar[str] = "classic Runge-Kutta (explicit, order 4)"
    order: ClassVar[int] = 4
    force_evaluations: ClassVar[int] = 4
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0))
    tableau_b: ClassVar[tuple[float, ...]] = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


# ---------------------------------------------------------------- HHT and generalized-α (k = 3)


@dataclass(frozen=True)
class _AlphaFamily(Integrator):
    """Common step of HHT-α and generalized-α on the state ``(x, v, a)``.

    ``a`` is the algorithmic acceleration (not ``a(x, v)``); ``start`` sets it to
    the consistent ``a(x₀, v₀)``. Subclasses define ``alpha_m``, ``alpha_f``,
    ``beta`` and ``gamma``.
    """

    implicit: ClassVar[bool] = True
    order: ClassVar[int] = 2
    state_size: ClassVar[int] = 3
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1, 2)
    linear_solves: ClassVar[int] = 1

    alpha_m: ClassVar[Any]
    alpha_f: ClassVar[Any]

    def start(self, problem, x0, v0, h):
        return (x0, v0, problem.acceleration(x0, v0))

    def step(self, problem, state, h):
        x, v, a = state
        return _alpha_core(problem, x, v, a, h, self.beta, self.gamma, self.alpha_m, self.alpha_f)

    def increment_polynomial(self):
        """The cubic in ``w = g − 1`` (times ``2(1 − α_m − (1 − α_f)(βp + γq))``; sympy).

        ``d₀ = −2p``, ``d₁ = (2α_f − 2γ − 3)p − 2q``,
        ``d₂ = 2 + (2α_fγ + α_f − 2β − 2γ − 1)p + (2α_f − 2γ − 2)q``,
        ``d₃ = 2(1 − α_m) − 2(1 − α_f)(βp + γq)``.
        """
        am, af = float(self.alpha_m), float(self.alpha_f)
        beta, gamma = float(self.beta), float(self.gamma)
        return np.array([
            [0.0, -2.0, 0.0],
            [0.0, 2 * af - 2 * gamma - 3, -2.0],
            [2.0, 2 * af * gamma + af - 2 * beta - 2 * gamma - 1, 2 * af - 2 * gamma - 2],
            [2 - 2 * am, -2 * beta * (1 - af), -2 * gamma * (1 - af)],
        ])

    def closed_form_max_stable_step(self, a_x, a_v):
        """Unconditionally stable on every well-posed system (a_x ≤ 0, a_v ≤ 0): inf.

        Undamped this is the classic result for α ∈ [−1/3, 0] (Hilber, Hughes &
        Taylor 1977) and ρ∞ ∈ [0, 1] (Chung & Hulbert 1993). With viscous
        damping: write the characteristic polynomial of G̃(p, q) as
        ``c₃z³ + c₂z² + c₁z + c₀`` with ``P = −p = −h²a_x ≥ 0``,
        ``Q = −q = −h a_v ≥ 0``. Its leading coefficient is negative, and the
        Jury conditions ``P(1) ≥ 0``, ``−P(−1) ≥ 0``, ``|c₀| ≤ |c₃|`` and
        ``c₃² − c₀² ≥ |c₀c₂ − c₁c₃|`` are, after clearing ``c₃``, polynomials
        in ``P, Q`` whose every coefficient is a polynomial in the parameter
        (``−α`` or ``ρ∞``) of one sign on its whole range. So they hold for all
        ``P, Q ≥ 0``: ``ρ(G) ≤ 1`` for every step and damping. The sympy
        derivation is a test (``tests/test_accuracy.py``); that the roots *on*
        the unit circle at the edges (the root 1 at ``a_x = 0``, the spurious −1
        of ``ρ∞ = 1``, the undamped pair of ``α = 0``/``ρ∞ = 1``) are simple is
        checked numerically there, and a test holds this shortcut against
        :func:`dampstab.accuracy.search_max_stable_step` on random damped
        systems (ζ up to 1e3, ωh over 1e-6 … 1e8). The ill-posed and the free
        system never reach here (``max_stable_step`` returns 0 for them).
        """
        return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)


@register
@dataclass(frozen=True)
class HHT(_AlphaFamily):
    """The Hilber–Hughes–Taylor α method (Hughes' sign convention).

    ``a₁ = (1 + α) a(x₁, v₁) − α a(x₀, v₀)`` in the linear case, here written as
    ``a₁ = a((1 + α)x₁ − αx₀, (1 + α)v₁ − αv₀)``, with Newmark's update and
    ``γ = (1 − 2α)/2``, ``β = (1 − α)²/4``. It is generalized-α with
    ``α_m = 0``, ``α_f = −α``; the stage has ``cx = (1 + α)βh²``,
    ``cv = (1 + α)γh``.

    Parameters
    ----------
    alpha : float, in [−1/3, 0]
        0 is the trapezoidal rule; −1/3 the most high-frequency dissipation.

    Notes
    -----
    Unconditionally stable and second order for α ∈ [−1/3, 0] on the undamped
    oscillator [1]_.

    References
    ----------
    .. [1] H. M. Hilber, T. J. R. Hughes, R. L. Taylor, "Improved numerical
       dissipation for time integration algorithms in structural dynamics",
       Earthquake Eng. Struct. Dyn. 5 (1977) 283-292.
    """

    alpha: float = -0.1

    name: ClassVar[str] = "hht"
    description: ClassVar[str] = "Hilber-Hughes-Taylor alpha (alpha in [-1/3, 0])"
    alpha_m: ClassVar[Any] = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _keep_number(self.alpha, "alpha", -1.0 / 3.0, 0.0))

    @property
    def alpha_f(self) -> Any:  # type: ignore[override]
        return -self.alpha

    @property
    def gamma(self) -> Any:
        """``(1 − 2α)/2``."""
        return (1 - 2 * self.alpha) / 2

    @property
    def beta(self) -> Any:
        """``(1 − α)²/4``."""
        return (1 - self.alpha) ** 2 / 4


@register
@dataclass(frozen=True)
class GeneralizedAlpha(_AlphaFamily):
    """The generalized-α method of Chung & Hulbert (1993).

    ``(1 − α_m) a₁ + α_m a₀ = a((1 − α_f) x₁ + α_f x₀, (1 − α_f) v₁ + α_f v₀)``
    with Newmark's update and, from the spectral radius at infinity ``ρ∞``,
    ``α_m = (2ρ∞ − 1)/(ρ∞ + 1)``, ``α_f = ρ∞/(ρ∞ + 1)``,
    ``γ = ½ − α_m + α_f``, ``β = ¼(1 − α_m + α_f)²``.

    Parameters
    ----------
    rho_inf : float, in [0, 1]
        1: no numerical dissipation (the trapezoidal rule's roots);
        0: asymptotic annihilation of the highest frequencies.

    References
    ----------
    .. [1] J. Chung, G. M. Hulbert, "A time integration algorithm for structural
       dynamics with improved numerical dissipation: the generalized-α method",
       J. Appl. Mech. 60 (1993) 371-375.
    """

    rho_inf: float = 0.8

    name: ClassVar[str] = "generalized_alpha"
    description: ClassVar[str] = "generalized-alpha, Chung-Hulbert (rho_inf in [0, 1])"

    def __post_init__(self) -> None:
        object.__setattr__(self, "rho_inf", _keep_number(self.rho_inf, "rho_inf", 0.0, 1.0))

    @property
    def alpha_m(self) -> Any:  # type: ignore[override]
        return (2 * self.rho_inf - 1) / (self.rho_inf + 1)

    @property
    def alpha_f(self) -> Any:  # type: ignore[override]
        return self.rho_inf / (self.rho_inf + 1)

    @property
    def gamma(self) -> Any:
        """``½ − α_m + α_f``."""
        return (1 - 2 * self.alpha_m + 2 * self.alpha_f) / 2

    @property
    def beta(self) -> Any:
        """``¼(1 − α_m + α_f)²``."""
        return (1 - self.alpha_m + self.alpha_f) ** 2 / 4


# ---------------------------------------------------------------- BDF2 (k = 4)


@register
@dataclass(frozen=True)
class BDF2(Integrator):
    """The two-step backward differentiation formula.

    ``y₁ − 4/3 y₀ + 1/3 y₋₁ = 2/3 h f(y₁)`` on ``y = (x, v)``; the state is
    ``(x_n, v_n, x_{n−1}, v_{n−1})`` and G the 4×4 companion matrix.

    Notes
    -----
    With ``c = 2h/3`` and ``y = a(x₁, v₁)``:
    ``v₁ = (4v₀ − v₋₁)/3 + c y``, ``x₁ = (4x₀ − x₋₁)/3 + c(4v₀ − v₋₁)/3 + c² y``:
    the stage has ``cx = 4h²/9``, ``cv = 2h/3``.

    **Starter.** ``start`` takes one backward-Euler step ``(x₁ᴮᴱ, v₁ᴮᴱ, a₁ᴮᴱ)``
    and stores the ghost history ``x₋₁ = x₀ − h v₁ᴮᴱ``, ``v₋₁ = v₀ − h a₁ᴮᴱ``,
    for which the BDF2 formula's first step reproduces that backward-Euler step
    exactly (the equations have it as their solution). So the state returned is
    the state at ``t = 0`` and the first step is L-stable with local error
    ``O(h²)``, which keeps the global order 2. The step size must then stay fixed.

    References
    ----------
    .. [1] E. Hairer, G. Wanner, *Solving Ordinary Differential Equations II*,
       Springer, 1996, §V.1 (BDF2 is A-stable).
    """

    name: ClassVar[str] = "bdf2"
    description: ClassVar[str] = "two-step BDF (A-stable, order 2; backward-Euler starter)"
    order: ClassVar[int] = 2
    implicit: ClassVar[bool] = True
    state_size: ClassVar[int] = 4
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1, 0, 1)
    linear_solves: ClassVar[int] = 1

    def start(self, problem, x0, v0, h):
        y = solve_stage(problem, x0 + h * v0, v0, h * h, h, linearize_at=(x0, v0))
        v1 = v0 + h * y
        return (x0, v0, x0 - h * v1, v0 - h * y)

    def step(self, problem, state, h):
        x, v, x_old, v_old = state
        c = 2 * h / 3
        x_hist = (4 * x - x_old) / 3
        v_hist = (4 * v - v_old) / 3
        x_pred = x_hist + c * v_hist
        y = solve_stage(problem, x_pred, v_hist, c * c, c, linearize_at=(x, v))
        return (x_pred + (c * c) * y, v_hist + c * y, x, v)

    def multistep_roots(
        self, z: NDArray[np.complex128]
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Principal and spurious roots of ``(3 − 2z)ζ² − 4ζ + 1 = 0`` for ``z = λh``.

        G's four eigenvalues are these two roots for each eigenvalue λ of A.
        The principal root ``(2 + √(1 + 2z))/(3 − 2z)`` (principal square root)
        continues ``e^{z}`` from ``z = 0`` along every ray except the negative
        real axis beyond ``z = −½``, where the two roots are a complex-conjugate
        pair and the one with positive imaginary part is called principal. The
        spurious root is ``1/((3 − 2z)·principal)`` (product of the roots).
        """
        z = np.asarray(z, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = np.sqrt(1 + 2 * z)
            root = np.where((root.real == 0) & (root.imag < 0), -root, root)
            principal = (2 + root) / (3 - 2 * z)
            # (3 − 2z)·principal = 2 + √(1 + 2z): no overflow of the product at huge z
            spurious = 1 / (2 + root)
        return principal, spurious

    def multistep_increment(self, z: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """``principal − 1 = 2z(2 + r)/((1 + r)(3 − 2z))``, ``r = √(1 + 2z)``.

        From ``2z − 1 + r = 2z + 2z/(1 + r)``: no cancellation at small ``z``
        (``Re r ≥ 0`` on the principal branch, so ``1 + r ≠ 0``).
        """
        z = np.asarray(z, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = np.sqrt(1 + 2 * z)
            root = np.where((root.real == 0) & (root.imag < 0), -root, root)
            near = 2 * z * (2 + root) / ((1 + root) * (3 - 2 * z))
            # away from z = 0 there is no cancellation (and the formula's products overflow)
            return np.where(np.abs(z) < 1, near, (2 + root) / (3 - 2 * z) - 1)

    def closed_form_max_stable_step(self, a_x, a_v):
        """Unconditionally stable (A-stable, Dahlquist; Hairer & Wanner II, §V.1): inf."""
        return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)


# ---------------------------------------------------------------- the amplification matrix


def numeric(integrator: Integrator) -> Integrator:
    """The integrator with float parameters (sympy-valued parameters are converted).

    The numeric analysis always runs in float64; symbolic parameters are for
    stepping symbolic problems only.
    """
    exact = {k: v for k, v in integrator.params.items() if not isinstance(v, float)}
    return (
        dataclasses.replace(integrator, **{k: float(v) for k, v in exact.items()})
        if exact
        else integrator
    )


def dimensionless_step(
    h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Validate and broadcast ``h, a_x, a_v``; return ``(h, p, q)``, ``p = h²a_x``, ``q = h a_v``.

    ``p`` is formed as ``(h a_x) h``, which over/underflows only if ``h² a_x``
    does (``|a_x|`` is finite).
    """
    h_arr = check_positive(h, "h")
    ax, av = as_finite_array(a_x, "a_x"), as_finite_array(a_v, "a_v")
    h_arr, ax, av = broadcast_named(h=h_arr, a_x=ax, a_v=av)
    with np.errstate(over="ignore", under="ignore"):
        p = (h_arr * ax) * h_arr
        q = h_arr * av
    return h_arr, p, q


def _scale_matrix(
    g: NDArray[np.float64], h: NDArray[np.float64], powers: tuple[int, ...]
) -> NDArray[np.float64]:
    """``G_ij = G̃_ij h^(powers_j − powers_i)`` (undo the dimensionless state scaling)."""
    pw = np.asarray(powers)
    exponent = pw[None, :] - pw[:, None]
    if not np.any(exponent):
        return g
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        return g * np.power(h[..., None, None], exponent)


def amplification_matrix(
    method: str | Integrator, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> NDArray[np.float64]:
    """The amplification matrix of an integrator on ``x'' = a_x x + a_v v``.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`METHODS` or an integrator object.
    h : array_like, shape (...)
        Step sizes, > 0.
    a_x, a_v : array_like, shape (...)
        The systems; ``h``, ``a_x`` and ``a_v`` broadcast.
    **params
        The integrator's parameters.

    Returns
    -------
    G : ndarray, shape (..., k, k)
        ``state_{n+1} = G state_n`` on the method's state: ``(x, v)`` (k = 2),
        ``(x, v, a)`` for HHT and generalized-α (k = 3), ``(x_n, v_n, x_{n−1},
        v_{n−1})`` for BDF2 (k = 4).

    Notes
    -----
    G is the integrator's own ``step`` applied to the unit states of
    :class:`LinearOscillator`, vectorized. It is computed in the dimensionless
    form ``G̃(p, q)``, ``p = h²a_x``, ``q = h a_v`` (step ``h = 1`` on the state
    scaled by ``h^state_time_powers``) and scaled back, so extreme ``h`` and
    coefficients (1e-300 … 1e300) do not over/underflow in intermediate steps.
    Where an implicit step is singular (``1 − c_x a_x − c_v a_v = 0``, only for
    ill-posed systems) the entries are ±inf or nan, without warnings.

    Examples
    --------
    >>> G = amplification_matrix("backward_euler", [0.1, 1.0], -1.0, -0.2)
    >>> G.shape
    (2, 2, 2)
    >>> import numpy as np
    >>> bool(np.allclose(G[1], np.linalg.inv(np.eye(2) - np.array([[0, 1], [-1, -0.2]]))))
    True
    """
    integrator = numeric(get(method, **params))
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        g = integrator.unit_step_matrix(p, q)
    return _scale_matrix(g, h_arr, integrator.state_time_powers)
