"""The problem interface of the integrators and the solve of an implicit stage.

:class:`SecondOrderProblem` is what a step needs from ``x'' = a(x, v)``;
:class:`LinearOscillator` implements it for the 2×2 analysis (elementwise, any
number type); :func:`solve_stage` solves one implicit stage (Newton from the
linearized stage, a line search and continuation for non-linear problems).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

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
        y_root = _newton(
            problem,
            x_pred,
            v_pred,
            cx,
            cv,
            y,
            solver,
            previous,
            factorize,
            rtol,
            max_iterations,
            record,
        )
        if linearize_at is not None:
            _check_root(
                problem,
                linearize_at,
                x_pred,
                v_pred,
                cx,
                cv,
                y_linear,
                y_root,
                record[0] if record else math.nan,
            )
        return y_root
    except NewtonConvergenceError as failure:
        # the globalized iteration stalled, diverged or found a root the step rejects: follow
        # the stage from the starting state instead (a homotopy, see Notes)
        start = linearize_at if linearize_at is not None else (x_pred, v_pred)
        y_root = _continuation(
            problem, start, x_pred, v_pred, cx, cv, factorize, rtol, max_iterations
        )
        if y_root is None:
            raise failure from None
        if linearize_at is not None:
            _check_root(problem, linearize_at, x_pred, v_pred, cx, cv, y_linear, y_root, math.nan)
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
                    problem,
                    x0 + target * dx,
                    v0 + target * dv,
                    target * cx,
                    target * cv,
                    guess,
                    None,
                    math.nan,
                    factorize,
                    rtol if final else max(rtol, _CONTINUATION_RTOL),
                    max_iterations,
                    [],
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
