"""Work-precision sweeps: predicted against measured error and cost, and a recommended step.

:func:`tradeoff` answers "which method and step reach this error at the least
cost?" for a linear system ``x'' = a_x x + a_v v`` or a particle scene. For each
method and a range of steps it reports

* the **predicted error**, from the amplification matrices alone (nothing is
  simulated): ``Gⁿ`` applied to the initial state against ``e^{At}`` for a linear
  system, and mode by mode for a scene;
* the **measured error**, from actually stepping the integrator objects, against
  a reference: the exact propagator for a linear system, a converged fine-step
  run (with a Richardson estimate of its own error) for a scene;
* the **measured cost**: median wall time per simulated second over repeated
  runs, and the force evaluations and linear solves per step (the integrators'
  metadata).

From these it builds the Pareto front (error against cost) and recommends the
cheapest stable candidate whose measured error meets the tolerance -- or, without
a tolerance, the fastest stable one. A candidate outside its method's stable
range is never recommended.

The error metric (the same for predictions and measurements, linear systems and
scenes) is

    error = max_n max_i |x_i(t_n) − x_ref,i(t_n)| / max_{t ∈ [0, T]} max_i |x_ref,i(t) − x_eq,i|,

the largest position error over the steps ``t_n = n·dt`` (and, for a scene, over
its particles, ``|·|`` the Euclidean norm of a particle's position), relative to
the largest reference displacement over the horizon -- a property of the
solution, not of the step, sampled on a fine grid. For a linear system
``x_eq = 0`` (the scale is ``max |x_exact|``); for a scene the displacement is
measured from the initial positions, ``x_eq = x(0)``.

Examples
--------
>>> import dampstab
>>> result = dampstab.tradeoff((-4.0, -0.4), methods=["verlet", "rk4"], tol=1e-3,
...                            repeats=1, max_steps=512)
>>> rec = result.recommended
>>> bool(rec.stable and rec.measured_error <= 1e-3), result.margin >= 1
(True, True)
>>> all(abs(c.predicted_error - c.measured_error) <= 1e-10 for c in result.candidates)
True
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import time
import types
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import (
    InvalidParameterError,
    SceneError,
    as_finite_float,
    check_positive,
)

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = [
    "DEFAULT_MAX_REFERENCE_STEPS",
    "DEFAULT_TIME_BUDGET",
    "DEFAULT_MAX_STEPS",
    "DEFAULT_RANGE_TARGET",
    "DEFAULT_REPEATS",
    "REFERENCE_FRACTION",
    "SCENE_PREDICTION_DENSE_LIMIT",
    "STABILITY_SAFETY",
    "TIMING_NOISE_BAND",
    "Candidate",
    "LinearSystem",
    "TradeoffResult",
    "default_linear_duration",
    "pareto_front",
    "step_ladder",
    "tradeoff",
]

FloatArray = NDArray[np.float64]

#: Timed runs per candidate; the median is reported.
DEFAULT_REPEATS: int = 3

#: Largest number of steps of an automatic candidate (the sweep's cost guard).
DEFAULT_MAX_STEPS: int = 16384

#: Automatic steps stay at or below this fraction of the method's largest stable
#: step: at the limit itself a root sits on the unit circle (and a double root
#: there is defective), so the limit is excluded with a little room.
STABILITY_SAFETY: float = 0.95

#: Relative wall-time difference below which two candidates count as equally fast
#: (a tie, broken by force evaluations + linear solves per simulated second). Wall
#: times of repeated short Python-level runs scatter by 10-30 % on a busy machine;
#: the band is widened to a candidate's own measured spread when that is larger.
TIMING_NOISE_BAND: float = 0.2

#: Accuracy target of the automatic step range when no tolerance is given.
DEFAULT_RANGE_TARGET: float = 1e-6

#: Free coordinates up to which the scene prediction forms the dense modal basis.
SCENE_PREDICTION_DENSE_LIMIT: int = 600

#: The reference run's estimated error must be below this fraction of the
#: tolerance (of DEFAULT_RANGE_TARGET without one) to count as converged.
REFERENCE_FRACTION: float = 0.01

#: Most steps the reference run may take (it doubles its steps until converged).
DEFAULT_MAX_REFERENCE_STEPS: int = 1 << 18

#: Relative tolerance of the modal (classical) damping test ``‖K̃C̃ − C̃K̃‖ ≤ tol ‖K̃‖‖C̃‖``.
_MODAL_RTOL = 1e-9

#: Intervals of the fine grid on which the largest exact displacement (the error's
#: denominator) is sampled.
_SCALE_SAMPLES = 8192

#: Default wall-time budget of a sweep's measurements (seconds), shared equally by
#: the methods; each keeps the cheap end of its range that fits (the cost guard for
#: expensive scenes). The planning, the probes and a scene's reference run come on top.
DEFAULT_TIME_BUDGET: float = 60.0

#: Steps of the probe run that sizes a method's time per step.
_PROBE_STEPS = 32

#: Fewest steps of an automatic candidate over the whole duration.
_MIN_STEPS = 8

#: Automatic ranges start where the predicted error drops below this (a 100 %
#: error tells nothing more than "too coarse"), keeping one point above it.
_USELESS_ERROR = 1.0


# --------------------------------------------------------------------------------------------
# inputs and results
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LinearSystem:
    """The linear system ``x'' = a_x x + a_v v`` (matrix ``[[0, 1], [a_x, a_v]]``).

    Parameters
    ----------
    a_x, a_v : float
        Finite coefficients (``a_x = F_x/m``, ``a_v = F_v/m``).

    Examples
    --------
    >>> LinearSystem(-4.0, -0.4)
    LinearSystem(a_x=-4.0, a_v=-0.4)
    """

    a_x: float
    a_v: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a_x", as_finite_float(self.a_x, "a_x"))
        object.__setattr__(self, "a_v", as_finite_float(self.a_v, "a_v"))


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One (method, step) of a sweep: its predicted and measured error and its cost.

    Attributes
    ----------
    method : str
        Registry name of the integrator (:data:`dampstab.integrators.METHODS`).
    dt : float
        Time step h.
    predicted_error : float
        Error predicted from the amplification matrices (see the module notes
        for the metric); ``inf`` if the prediction overflows.
    measured_error : float
        Error of the actual run against the reference; ``inf`` if it diverged.
    seconds_per_simulated_second : float
        Median wall time of the run divided by the simulated time ``steps·dt``.
    force_evaluations : int
        Force (acceleration) evaluations per step, from the integrator's metadata
        (on a linear problem; Newton iterations add to it on nonlinear scenes).
    linear_solves : int
        Linear solves per step, likewise (one per Newton iteration).
    stable : bool
        True if ``dt`` is inside the method's stable range for the system (every
        mode, for a scene): :func:`dampstab.analyze_step` reports it stable and
        ``dt`` is below :func:`dampstab.max_stable_step`.
    steps : int
        Number of steps taken (the run covers ``steps·dt ≥ duration``).
    max_stable_step : float
        The method's largest stable step for this system (``inf`` if
        unconditionally stable, 0 if never stable).
    timing_spread : float
        Relative spread ``(max − min)/median`` of the repeated timing samples
        (0 with one sample): how far ``seconds_per_simulated_second`` can be
        trusted.
    params : Mapping[str, float]
        The integrator's parameters (its dataclass fields).
    """

    method: str
    dt: float
    predicted_error: float
    measured_error: float
    seconds_per_simulated_second: float
    force_evaluations: int
    linear_solves: int
    stable: bool
    steps: int
    max_stable_step: float
    timing_spread: float = 0.0
    params: Mapping[str, float] = dataclasses.field(default_factory=dict, compare=False)

    @property
    def force_evaluations_per_simulated_second(self) -> float:
        """``force_evaluations · steps / (steps·dt)``: the machine-independent cost."""
        return self.force_evaluations / self.dt

    @property
    def work_per_simulated_second(self) -> float:
        """``(force_evaluations + linear_solves)/dt``: the tie-breaking cost."""
        return (self.force_evaluations + self.linear_solves) / self.dt

    def as_dict(self) -> dict[str, Any]:
        """A plain dict of the fields (``params`` as a dict), e.g. for JSON."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["params"] = dict(self.params)
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class TradeoffResult:
    """The outcome of :func:`tradeoff`.

    Attributes
    ----------
    candidates : tuple of Candidate
        Every (method, step) measured, grouped by method in the order given,
        steps decreasing.
    recommended : Candidate or None
        The cheapest stable candidate whose measured error is ≤ ``tol`` (the
        fastest stable one when ``tol`` is None); None if there is none.
        Wall times within ``TIMING_NOISE_BAND`` of the fastest (or within the
        measured spread) are ties, broken by force evaluations + linear solves
        per simulated second (see :func:`tradeoff`, Notes).
    reason : str
        Why ``recommended`` was chosen, or why there is none.
    margin : float or None
        ``tol / recommended.measured_error`` (≥ 1; ``inf`` for a zero error);
        None without a tolerance or a recommendation.
    pareto : tuple of Candidate
        The stable candidates not dominated in (cost, measured error): sorted by
        increasing cost, each more accurate than every cheaper one.
    tol : float or None
        The error tolerance asked for.
    duration : float
        The simulated time T.
    kind : {"linear", "scene"}
    system : LinearSystem or None
        The linear system (None for a scene).
    x0, v0 : float or None
        Initial state of the linear system (None for a scene).
    reference : str
        What the measured errors are against: ``"exact propagator"`` or the
        scene's reference run (method and step).
    reference_error : float
        Estimated error of the reference in the error metric: 0 for the exact
        propagator (round-off only), a Richardson estimate for a scene.
    mode_a_x, mode_a_v : ndarray, shape (modes,)
        The modal ``(a_x, a_v)`` pairs the scene prediction uses (one pair for a
        linear system).
    mode_errors : ndarray, shape (candidates, modes)
        Each mode's predicted error on its own, in the same metric:
        ``max_n |e_jn| · max_i ‖s_ji‖ / scale`` for the modal error ``e_jn`` and
        the mode's shape ``s_j`` on particle ``i``; a row's sum bounds the
        candidate's ``predicted_error`` (triangle inequality), and its largest
        entry names the mode that limits the accuracy. NaN where no prediction
        was made.
    notes : tuple of str
        Methods that got no candidate, and why; warnings about the reference.
    """

    candidates: tuple[Candidate, ...]
    recommended: Candidate | None
    reason: str
    margin: float | None
    pareto: tuple[Candidate, ...]
    tol: float | None
    duration: float
    kind: str
    system: LinearSystem | None
    x0: float | None
    v0: float | None
    reference: str
    reference_error: float
    mode_a_x: FloatArray
    mode_a_v: FloatArray
    mode_errors: FloatArray
    notes: tuple[str, ...] = ()

    def by_method(self) -> dict[str, tuple[Candidate, ...]]:
        """The candidates grouped by method (insertion order), steps decreasing."""
        out: dict[str, list[Candidate]] = {}
        for c in self.candidates:
            out.setdefault(c.method, []).append(c)
        return {k: tuple(v) for k, v in out.items()}


# --------------------------------------------------------------------------------------------
# the step ladder and the Pareto front
# --------------------------------------------------------------------------------------------


def step_ladder(min_steps: int, max_steps: int) -> list[int]:
    """Step counts ``N`` of the form ``2^k`` or ``3·2^k`` in ``[min_steps, max_steps]``.

    Consecutive counts differ by the factors 4/3 and 3/2 (≈ √2 on average), so
    the steps ``T/N`` form a near-geometric ladder, and the least common
    multiple of any of them is at most twice the largest -- a reference run
    with that many steps (times a power of two) visits every candidate's step
    times exactly, at little cost.

    Parameters
    ----------
    min_steps, max_steps : int
        Bounds (≥ 1).

    Returns
    -------
    list of int
        Increasing counts (empty if ``min_steps > max_steps``).

    Examples
    --------
    >>> step_ladder(5, 40)
    [6, 8, 12, 16, 24, 32]
    """
    out: list[int] = []
    power = 1
    while power <= max_steps:
        for n in (power, 3 * power // 2) if power >= 2 else (power,):
            if min_steps <= n <= max_steps:
                out.append(n)
        power *= 2
    return sorted(set(out))


def pareto_front(candidates: Iterable[Candidate]) -> tuple[Candidate, ...]:
    """The stable candidates with a finite error not dominated in (cost, measured error).

    A candidate is on the front if no other is at most as costly and at most as
    wrong, with one of the two strictly. Sorted by increasing cost.

    Parameters
    ----------
    candidates : iterable of Candidate

    Returns
    -------
    tuple of Candidate
    """
    usable = sorted(
        (c for c in candidates if _usable(c)),
        key=lambda c: (c.seconds_per_simulated_second, c.measured_error),
    )
    front: list[Candidate] = []
    best = math.inf
    for c in usable:
        if c.measured_error < best:
            front.append(c)
            best = c.measured_error
    return tuple(front)


def _usable(c: Candidate) -> bool:
    return (
        c.stable
        and math.isfinite(c.measured_error)
        and math.isfinite(c.seconds_per_simulated_second)
    )


def _measured_cost(c: Candidate) -> tuple[float, float]:
    return (c.seconds_per_simulated_second, c.measured_error)


def _coarsest_per_method(candidates: Iterable[Candidate]) -> list[Candidate]:
    """Per (method, parameters), the candidate with the fewest steps.

    More steps of the same method never cost less, so timing noise must not
    make a finer step of a method look cheaper than its coarser one; the
    methods are then compared by their measured costs.
    """
    best: dict[tuple[str, tuple[tuple[str, float], ...]], Candidate] = {}
    for c in candidates:
        key = (c.method, tuple(sorted(c.params.items())))
        if key not in best or (c.steps, -c.dt) < (best[key].steps, -best[key].dt):
            best[key] = c
    return list(best.values())


def _cheapest(pool: Sequence[Candidate]) -> tuple[Candidate, str]:
    """The cheapest of ``pool`` with wall-time ties broken by work; and a note on a tie.

    The fastest candidate ``f`` by median wall time sets the band: ``c`` ties
    with it if ``t_c ≤ t_f (1 + b)``, ``b = max(TIMING_NOISE_BAND, spread_c,
    spread_f)``. Among the tied, the least force evaluations + linear solves per
    simulated second wins (then wall time, then error): a wall-time lead
    inside the timing noise does not outweigh doing more work.
    """
    fastest = min(pool, key=_measured_cost)

    def band(c: Candidate) -> float:
        return max(TIMING_NOISE_BAND, c.timing_spread, fastest.timing_spread)

    tied = [
        c
        for c in pool
        if c.seconds_per_simulated_second
        <= fastest.seconds_per_simulated_second * (1.0 + band(c))
    ]
    best = min(
        tied,
        key=lambda c: (c.work_per_simulated_second, c.seconds_per_simulated_second,
                       c.measured_error),
    )
    if best is fastest:
        return best, ""
    return best, (
        f"; {best.method} is within the {band(best):.0%} timing-noise band of the fastest "
        f"({fastest.method} at dt = {fastest.dt:.6g}) and does less work: "
        f"{best.work_per_simulated_second:.3g} vs {fastest.work_per_simulated_second:.3g} "
        "force evaluations + linear solves per simulated second"
    )


def _recommend(
    candidates: Sequence[Candidate], tol: float | None, notes: Sequence[str] = ()
) -> tuple[Candidate | None, str, float | None]:
    usable = [c for c in candidates if _usable(c)]
    unstable = sum(1 for c in candidates if not c.stable)
    if not usable:
        if not candidates:
            why = "; ".join(notes) if notes else "no method had a step in range"
            return None, f"no candidates: {why}", None
        return (
            None,
            f"no stable candidate: all {len(candidates)} are outside their method's "
            "stable range or diverged",
            None,
        )
    skipped = f"; {unstable} unstable candidate(s) excluded" if unstable else ""
    if tol is None:
        best, tie = _cheapest(_coarsest_per_method(usable))
        return (
            best,
            "fastest stable candidate (no tolerance given): "
            f"{best.method} at dt = {best.dt:.6g}, measured error {best.measured_error:.3g}"
            + tie
            + skipped,
            None,
        )
    meeting = [c for c in usable if c.measured_error <= tol]
    if not meeting:
        closest = min(usable, key=lambda c: c.measured_error)
        return (
            None,
            f"no stable candidate reaches tol = {tol:.3g}; the most accurate is {closest.method} "
            f"at dt = {closest.dt:.6g} with measured error {closest.measured_error:.3g} "
            "(give smaller steps or a larger max_steps)" + skipped,
            None,
        )
    best, tie = _cheapest(_coarsest_per_method(meeting))
    margin = math.inf if best.measured_error == 0 else tol / best.measured_error
    return (
        best,
        f"cheapest stable candidate with measured error {best.measured_error:.3g} <= "
        f"tol = {tol:.3g} (margin {margin:.3g}x): {best.method} at dt = {best.dt:.6g}"
        + tie
        + skipped,
        margin,
    )


# --------------------------------------------------------------------------------------------
# linear algebra of the prediction
# --------------------------------------------------------------------------------------------


def _matrix_powers_applied(g: FloatArray, z0: FloatArray, steps: int) -> FloatArray:
    """``Gⁿ z0`` for n = 0..steps, vectorized over leading axes.

    Parameters
    ----------
    g : ndarray, shape (..., k, k)
    z0 : ndarray, shape (..., k)
    steps : int

    Returns
    -------
    ndarray, shape (steps + 1, ..., k)

    Notes
    -----
    With ``B = ⌈√(steps+1)⌉`` the powers ``G^j`` (j < B) and the vectors
    ``(G^B)^i z0`` take ``2B`` products, and ``G^{iB+j} z0 = G^j (G^B)^i z0`` is
    one batched product: ``O(√n)`` Python iterations instead of ``n``. Each
    entry is a product of at most ``2√n`` matrices, so round-off is no worse
    than stepping one matrix product at a time.
    """
    g = np.asarray(g, dtype=float)
    z0 = np.asarray(z0, dtype=float)
    k = g.shape[-1]
    total = steps + 1
    block = max(1, math.isqrt(total - 1) + 1)
    n_blocks = -(-total // block)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        powers = np.empty((block,) + g.shape)
        powers[0] = np.broadcast_to(np.eye(k), g.shape)
        for j in range(1, block):
            powers[j] = g @ powers[j - 1]
        g_block = g @ powers[block - 1]
        starts = np.empty((n_blocks,) + z0.shape)
        starts[0] = z0
        for i in range(1, n_blocks):
            starts[i] = np.einsum("...ij,...j->...i", g_block, starts[i - 1])
        # z[i, j] = G^j (G^B)^i z0
        z = np.einsum("j...kl,i...l->ij...k", powers, starts)
    return z.reshape((n_blocks * block,) + z0.shape)[:total]


def _relative_error(error: FloatArray, scale: float) -> float:
    """``max error / scale``; non-finite (a blow-up) reads ``inf``."""
    with np.errstate(invalid="ignore", over="ignore"):
        worst = float(np.max(error)) if error.size else 0.0
    if not math.isfinite(worst) or np.isnan(error).any():
        return math.inf
    return worst / scale


# --------------------------------------------------------------------------------------------
# the linear system
# --------------------------------------------------------------------------------------------


def _as_linear_system(value: Any) -> LinearSystem | None:
    if isinstance(value, LinearSystem):
        return value
    if isinstance(value, (tuple, list)) and len(value) == 2:
        return LinearSystem(value[0], value[1])
    return None


def default_linear_duration(a_x: float, a_v: float) -> float:
    """A horizon that shows the system's behaviour: a few periods or decay times.

    Oscillating systems (complex roots) run 5 damped periods ``2π/ω_d`` but no
    longer than 10 decay times ``1/(ζ ω_n)``; non-oscillating ones run 10 times
    the slowest non-zero time scale ``1/|λ|`` (``1/|a_v|`` when ``a_x = 0``; 1
    for the free system ``a_x = a_v = 0``); growing (ill-posed) ones 5 growth
    times ``1/Re λ``.

    Parameters
    ----------
    a_x, a_v : float

    Returns
    -------
    float
        T > 0.

    Examples
    --------
    >>> round(default_linear_duration(-1.0, 0.0), 6)   # 5 periods of ω = 1
    31.415927
    """
    from dampstab import regimes

    lam = np.asarray(regimes.eigenvalues(a_x, a_v))
    real, imag = lam.real, lam.imag
    if np.max(real) > 0:
        return 5.0 / float(np.max(real))
    if np.max(np.abs(imag)) > 0:
        omega_d = float(np.max(np.abs(imag)))
        duration = 5.0 * 2.0 * math.pi / omega_d
        decay = -float(np.max(real))
        if decay > 0:
            duration = min(duration, 10.0 / decay)
        return duration
    rates = np.abs(real)
    nonzero = rates[rates > 0]
    if nonzero.size == 0:
        return 1.0
    return 10.0 / float(np.min(nonzero))


@dataclasses.dataclass(frozen=True)
class _Plan:
    """The steps chosen for one method, with the predictions made while choosing."""

    method: str
    params: Mapping[str, float]
    integrator: Any
    max_stable_step: float
    steps: tuple[int, ...]
    dts: tuple[float, ...]
    predicted: tuple[float, ...]
    note: str | None = None


class _LinearCase:
    """Prediction and measurement of one linear system and initial state."""

    kind = "linear"

    def __init__(self, system: LinearSystem, x0: float, v0: float, duration: float) -> None:
        from dampstab import integrators, regimes

        self.system = system
        self.x0, self.v0 = x0, v0
        self.duration = duration
        self.problem = integrators.LinearOscillator(system.a_x, system.a_v)
        self._regimes = regimes
        self.mode_a_x = np.array([system.a_x])
        self.mode_a_v = np.array([system.a_v])
        self.reference = "exact propagator"
        self.reference_error = 0.0
        self.notes: list[str] = []
        #: (method, steps) -> predicted error of each mode (here the one system)
        self.mode_errors: dict[tuple[str, int], FloatArray] = {}
        # The error's denominator is a property of the exact solution, not of the step:
        # max |x(t)| over [0, T] on a fine grid (sampling error ≲ (ωT/_SCALE_SAMPLES)²/8).
        dense = self.exact_positions(duration / _SCALE_SAMPLES, _SCALE_SAMPLES)
        self.scale = float(np.max(np.abs(dense)))
        regime = regimes.classify(system.a_x, system.a_v)
        if regime == regimes.Regime.ILL_POSED:
            self.notes.append("the system is ill-posed (a growing solution): no step is stable")
        elif regime == regimes.Regime.FREE:
            self.notes.append(
                "the free system x = x0 + v0·t has a defective double root at 1, for the exact "
                "map and every method: no step counts as stable (max_stable_step = 0)"
            )

    # -- the exact solution -----------------------------------------------------------

    def exact_positions(self, dt: float, steps: int) -> FloatArray:
        """``x(n·dt)`` for n = 0..steps from ``e^{At}``."""
        t = dt * np.arange(steps + 1)
        p = self._regimes.propagator(self.system.a_x, self.system.a_v, t)
        with np.errstate(over="ignore", invalid="ignore"):
            return p[:, 0, 0] * self.x0 + p[:, 0, 1] * self.v0

    def error(self, x_numeric: FloatArray, dt: float, steps: int) -> float:
        exact = self.exact_positions(dt, steps)
        if not math.isfinite(self.scale):
            return math.inf
        with np.errstate(over="ignore", invalid="ignore"):
            difference = np.abs(x_numeric - exact)
        return _relative_error(difference, self.scale)

    # -- stability -------------------------------------------------------------------

    def max_stable_step(self, method: str, params: Mapping[str, float]) -> float:
        from dampstab import accuracy

        return float(accuracy.max_stable_step(method, self.system.a_x, self.system.a_v, **params))

    def stable(
        self, method: str, params: Mapping[str, float], dts: FloatArray
    ) -> NDArray[np.bool_]:
        from dampstab import accuracy

        analysis = accuracy.analyze_step(method, dts, self.system.a_x, self.system.a_v, **params)
        return np.broadcast_to(np.asarray(analysis.stable, dtype=bool), np.shape(dts))

    # -- prediction: Gⁿ z0 ----------------------------------------------------------

    def predict(self, method: str, integrator: Any, params: Mapping[str, float], dt: float,
                steps: int) -> float:
        from dampstab import integrators

        a_x, a_v = self.system.a_x, self.system.a_v
        g = np.asarray(integrators.amplification_matrix(method, dt, a_x, a_v, **params), float)
        z0, selector = _lifted_initial_state(integrator, self.problem, self.x0, self.v0, dt)
        z = _matrix_powers_applied(g, z0, steps)
        with np.errstate(over="ignore", invalid="ignore"):
            x_predicted = z @ selector
        error = self.error(x_predicted, dt, steps)
        self.mode_errors[(method, steps)] = np.array([error])
        return error

    # -- measurement: step the integrator object -----------------------------------------

    def probe(self, integrator: Any, dt: float, steps: int) -> float:
        """Wall time per step of a short run (for the run-time budget)."""
        seconds, _ = _march_linear(integrator, self.problem, self.x0, self.v0, dt, steps)
        return seconds / steps

    def measure(
        self, integrator: Any, dt: float, steps: int, repeats: int
    ) -> tuple[float, float, float]:
        """Measured error, seconds per simulated second and the timing spread."""
        seconds, spread, x_numeric = _time_runs(
            lambda: _march_linear(integrator, self.problem, self.x0, self.v0, dt, steps), repeats
        )
        return self.error(x_numeric, dt, steps), seconds / (steps * dt), spread


#: A timing sample lasts at least this long (short runs are repeated within a sample),
#: so that timer resolution and scheduling jitter stay small against it.
_MIN_SAMPLE_SECONDS = 2e-3

#: Most runs within one timing sample.
_MAX_RUNS_PER_SAMPLE = 50


def _time_runs(
    run: Callable[[], tuple[float, FloatArray]], repeats: int
) -> tuple[float, float, FloatArray]:
    """Median wall time of one run, the samples' relative spread, and the run's output.

    The first run (which also warms caches, e.g. a sparse factorization) gives
    the output and sizes the samples: each of the ``repeats`` samples times
    ``r`` consecutive runs with ``r·t₁ ≥ _MIN_SAMPLE_SECONDS``; the reported time
    is the median sample divided by ``r``, the spread ``(max − min)/median`` of
    the samples (0 for one sample).
    """
    first, output = run()
    runs = 1
    if first < _MIN_SAMPLE_SECONDS:
        runs = min(_MAX_RUNS_PER_SAMPLE, math.ceil(_MIN_SAMPLE_SECONDS / max(first, 1e-9)))
    samples = []
    for _ in range(repeats):
        samples.append(sum(run()[0] for _ in range(runs)) / runs)
    median = statistics.median(samples)
    spread = (max(samples) - min(samples)) / median if median > 0 else 0.0
    return median, spread, output


def _state_vector(state: Sequence[Any]) -> FloatArray:
    return np.array([float(np.asarray(s).reshape(-1)[0]) for s in state])


def _lifted_initial_state(
    integrator: Any, problem: Any, x0: float, v0: float, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The integrator's own start state ``z0`` (k,) and the row ``c`` with ``x = c·z``.

    ``start`` lifts ``(x0, v0)`` consistently for methods with more state (e.g.
    the initial acceleration of generalized-α), and ``unpack`` applied to the unit
    states gives the position as a linear function of the state vector -- whatever
    the order of the state's components.
    """
    state = integrator.start(problem, np.asarray(x0, dtype=float), np.asarray(v0, dtype=float), dt)
    z0 = _state_vector(state)
    k = z0.size
    selector = np.empty(k)
    for j in range(k):
        unit = tuple(np.asarray(1.0 if i == j else 0.0) for i in range(k))
        x, _ = integrator.unpack(unit)
        selector[j] = float(np.asarray(x).reshape(-1)[0])
    return z0, selector


def _march_linear(
    integrator: Any, problem: Any, x0: float, v0: float, dt: float, steps: int
) -> tuple[float, FloatArray]:
    """Step ``steps`` times; return the wall time and the positions (steps + 1,)."""
    xs = np.empty(steps + 1)
    step, unpack = integrator.step, integrator.unpack
    # A diverging run overflows harmlessly; the error turns it into inf.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        begin = time.perf_counter()
        state = integrator.start(problem, np.asarray(x0, dtype=float),
                                 np.asarray(v0, dtype=float), dt)
        xs[0] = unpack(state)[0]
        for n in range(1, steps + 1):
            state = step(problem, state, dt)
            xs[n] = unpack(state)[0]
        seconds = time.perf_counter() - begin
    return seconds, xs


# --------------------------------------------------------------------------------------------
# scenes
# --------------------------------------------------------------------------------------------

class _SceneCase:
    """Prediction (modal, from the amplification matrices) and measurement of a scene."""

    kind = "scene"

    def __init__(self, scene: Scene, duration: float) -> None:
        self.scene = scene
        self.duration = duration
        self.problem = scene.problem()
        self.q0, self.u0 = self.problem.initial_state()
        self.dimension = scene.dimension
        self.notes: list[str] = []
        self.reference = "not computed"
        self.reference_error = math.nan
        self._reference_q: FloatArray | None = None  # (M + 1, n_free) on the grid T/M
        self._reference_intervals = 0
        self._scale = math.nan
        self._stable_steps: dict[tuple[str, tuple[tuple[str, float], ...]], float] = {}
        self._linear_scale: float | None = None
        #: (method, steps) -> each mode's share of the predicted error (see predict)
        self.mode_errors: dict[tuple[str, int], FloatArray] = {}
        self._build_modes()

    # -- modes of the linearization about the initial state -------------------------------

    def _build_modes(self) -> None:
        size = self.problem.size
        self._modal_ok = 0 < size <= SCENE_PREDICTION_DENSE_LIMIT
        if not self._modal_ok:
            self.mode_a_x = np.zeros(0)
            self.mode_a_v = np.zeros(0)
            if size:
                self.notes.append(
                    f"no modal prediction: {size} free coordinates exceed "
                    f"{SCENE_PREDICTION_DENSE_LIMIT} (predicted_error is nan)"
                )
            return
        f_x, f_v = self.problem.jacobians(self.q0, self.u0, exact=True)
        sqrt_mass = np.sqrt(self.problem.mass)
        stiffness = -(f_x.toarray() / sqrt_mass[:, None]) / sqrt_mass[None, :]
        damping = -(f_v.toarray() / sqrt_mass[:, None]) / sqrt_mass[None, :]
        stiffness = 0.5 * (stiffness + stiffness.T)
        damping = 0.5 * (damping + damping.T)
        basis = _modal_basis(stiffness, damping, self.notes)
        omega2 = np.einsum("ij,ij->j", basis, stiffness @ basis)
        rates = np.einsum("ij,ij->j", basis, damping @ basis)
        scale_k = float(np.max(np.abs(omega2))) if omega2.size else 0.0
        scale_c = float(np.max(np.abs(rates))) if rates.size else 0.0
        # round-off rigid modes read exactly free (as in the scene analysis)
        omega2[np.abs(omega2) <= 1e-10 * scale_k] = 0.0
        rates[np.abs(rates) <= 1e-10 * scale_c] = 0.0
        self.mode_a_x = -omega2
        self.mode_a_v = -rates
        self._shapes = basis / sqrt_mass[:, None]  # physical shapes: q = M^{-1/2} φ ξ
        # modal coordinates of the initial state and of the constant part of the force,
        # q'' ≈ a(q0, u0) + A_x (q − q0) + A_v (u − u0)
        project = basis.T * sqrt_mass[None, :]  # ξ = Φᵀ M^{1/2} y
        a0 = self.problem.acceleration(self.q0, self.u0)
        eta0 = project @ self.u0
        forcing = project @ a0 - self.mode_a_v * eta0
        with np.errstate(divide="ignore", invalid="ignore"):
            offset = np.where(self.mode_a_x != 0, forcing / np.where(self.mode_a_x != 0,
                                                                     self.mode_a_x, 1.0), 0.0)
        # ζ = ξ − ξ_eq with ξ(0) = 0 (displacements are measured from q0), ξ_eq = −b/a_x
        self._zeta0 = offset
        self._eta0 = eta0
        forced_free = (self.mode_a_x == 0) & (np.abs(forcing) > 1e-12 * (np.max(np.abs(forcing))
                                                                          or 1.0))
        if np.any(forced_free):
            self.notes.append(
                f"{int(forced_free.sum())} rigid mode(s) under a constant force: their drift is "
                "left out of the predicted error"
            )

    # -- the metric -------------------------------------------------------------------------

    def _particle_norms(self, dq: FloatArray) -> FloatArray:
        """Euclidean norm per free particle of free-coordinate vectors (..., n_free)."""
        shape = dq.shape[:-1] + (-1, self.dimension)
        return np.sqrt(np.sum(np.reshape(dq, shape) ** 2, axis=-1))

    # -- stability -------------------------------------------------------------------------

    def prepare_stability(self, params_by_method: Mapping[str, Mapping[str, float]]) -> None:
        """Largest stable steps of every registry method from one scene analysis.

        The modes are those of :func:`dampstab.particles.analysis.analyze_scene`
        (exact quadratic-eigenvalue pairing for non-modal damping). Free modes
        (``a_x = a_v = 0``: rigid drift, reproduced by every consistent method)
        and ill-posed ones (no step bounds a growing solution) constrain no step;
        every other mode must be stable. ``params_by_method`` gives the swept
        methods' parameters; the others (reference candidates) use defaults.
        """
        from dampstab import accuracy, integrators
        from dampstab.regimes import Regime

        methods = {name: dict(params_by_method.get(name, {})) for name in integrators.METHODS}
        analysis = self.scene.analyze(methods=methods)
        regimes = np.asarray(analysis.regimes)
        keep = (regimes != Regime.FREE) & (regimes != Regime.ILL_POSED)
        self._stability_a_x = np.asarray(analysis.a_x, dtype=float)[keep]
        self._stability_a_v = np.asarray(analysis.a_v, dtype=float)[keep]
        for name, params in methods.items():
            key = (name, tuple(sorted(params.items())))
            if not analysis.complete:
                self._stable_steps[key] = float(analysis.stable_step[name])
                continue
            if self._stability_a_x.size == 0:
                self._stable_steps[key] = math.inf
                continue
            limits = np.asarray(
                accuracy.max_stable_step(name, self._stability_a_x, self._stability_a_v,
                                         **params),
                dtype=float,
            )
            self._stable_steps[key] = float(np.min(np.where(np.isnan(limits), math.inf, limits)))
        self._stability_complete = bool(analysis.complete)

    def max_stable_step(self, method: str, params: Mapping[str, float]) -> float:
        key = (method, tuple(sorted(params.items())))
        if key not in self._stable_steps:
            self._stable_steps[key] = float(self.scene.stable_step(method, **params))
        return self._stable_steps[key]

    def stable(
        self, method: str, params: Mapping[str, float], dts: FloatArray
    ) -> NDArray[np.bool_]:
        from dampstab import accuracy

        dts = np.asarray(dts, dtype=float)
        limit = self.max_stable_step(method, params)
        below = dts < limit if math.isfinite(limit) else np.ones(dts.shape, dtype=bool)
        a_x = getattr(self, "_stability_a_x", np.zeros(0))
        a_v = getattr(self, "_stability_a_v", np.zeros(0))
        if a_x.size == 0 or dts.size == 0:
            return below
        analysis = accuracy.analyze_step(method, dts[:, None], a_x[None, :], a_v[None, :],
                                         **params)
        every_mode = np.all(np.asarray(analysis.stable, dtype=bool), axis=-1)
        return below & every_mode

    # -- prediction -------------------------------------------------------------------------

    def predict(self, method: str, integrator: Any, params: Mapping[str, float], dt: float,
                steps: int) -> float:
        from dampstab import integrators, regimes

        if not self._modal_ok:
            return math.nan
        a_x, a_v = self.mode_a_x, self.mode_a_v
        g = np.asarray(integrators.amplification_matrix(method, dt, a_x, a_v, **params), float)
        oscillator = integrators.LinearOscillator(a_x, a_v)
        state = integrator.start(oscillator, self._zeta0.copy(), self._eta0.copy(), dt)
        z0 = np.stack([np.broadcast_to(np.asarray(s, dtype=float), a_x.shape) for s in state],
                      axis=-1)
        _, selector = _lifted_initial_state(integrator, integrators.LinearOscillator(-1.0, 0.0),
                                            1.0, 0.0, dt)
        t = dt * np.arange(steps + 1)
        p = regimes.propagator(a_x[None, :], a_v[None, :], t[:, None])  # (N+1, m, 2, 2)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            z = _matrix_powers_applied(g, z0, steps)  # (N+1, m, k)
            modal_numeric = z @ selector
            modal_exact = p[..., 0, 0] * self._zeta0 + p[..., 0, 1] * self._eta0
            modal_error = modal_numeric - modal_exact  # (N+1, m)
            error = modal_error @ self._shapes.T  # (N+1, n_free)
            worst = self._particle_norms(error)
            # mode j alone: max_n |e_jn| · max_i ‖s_j on particle i‖; the sum bounds the total
            reach = np.max(self._particle_norms(self._shapes.T), axis=-1)  # (m,)
            per_mode = np.max(np.abs(modal_error), axis=0) * reach
        scale = self._linearized_scale()
        if not scale > 0 or not math.isfinite(scale):
            self.mode_errors[(method, steps)] = np.full(a_x.shape, math.nan)
            return math.nan
        with np.errstate(over="ignore", invalid="ignore"):
            self.mode_errors[(method, steps)] = np.where(np.isfinite(per_mode),
                                                         per_mode / scale, math.inf)
        return _relative_error(worst, scale)

    def _linearized_scale(self) -> float:
        """Largest displacement of the linearized exact solution over [0, T] (fine grid)."""
        from dampstab import regimes

        if self._linear_scale is None:
            t = np.linspace(0.0, self.duration, _SCALE_SAMPLES + 1)
            largest = 0.0
            for chunk in np.array_split(t, max(1, t.size * self.mode_a_x.size // 2_000_000)):
                p = regimes.propagator(self.mode_a_x[None, :], self.mode_a_v[None, :],
                                       chunk[:, None])
                with np.errstate(over="ignore", invalid="ignore"):
                    modal = p[..., 0, 0] * self._zeta0 + p[..., 0, 1] * self._eta0
                    displacement = (modal - self._zeta0) @ self._shapes.T
                    largest = max(largest, float(np.max(self._particle_norms(displacement))))
            self._linear_scale = largest
        return self._linear_scale

    # -- the reference run -----------------------------------------------------------------

    def build_reference(self, counts: Sequence[int], candidates_by_method: Mapping[str, Any],
                        target: float | None, max_reference_steps: int) -> None:
        """Run the converged fine-step reference on a grid that contains every candidate's."""
        from dampstab import integrators

        if not counts:
            return
        grid = math.lcm(*counts)
        best_method, best_params, best_order = None, {}, -1
        finest = self.duration / (2 * grid)
        for name in integrators.METHODS:
            params = dict(candidates_by_method.get(name, {}))
            order = int(integrators.get(name, **params).order)  # Newmark's depends on γ
            if order <= best_order:
                continue
            try:
                limit = self.max_stable_step(name, params)
            except (ValueError, ArithmeticError):
                continue
            if limit * STABILITY_SAFETY > finest:
                best_method, best_params, best_order = name, params, order
        if best_method is None:
            self.notes.append("no method is stable at the reference steps: no reference run")
            return
        integrator = integrators.get(best_method, **best_params)
        wanted = REFERENCE_FRACTION * (DEFAULT_RANGE_TARGET if target is None else target)
        refine = 2
        coarse = self._reference_run(integrator, grid, grid)
        while True:
            steps = grid * refine
            # recorded as finely as _SCALE_SAMPLES asks (the error's denominator is the
            # largest displacement over [0, T]), on a grid that contains the candidates'
            intervals = grid
            while intervals < _SCALE_SAMPLES and steps % (2 * intervals) == 0:
                intervals *= 2
            fine = self._reference_run(integrator, intervals, steps)
            fine_on_grid = fine[:: intervals // grid]
            scale = self._displacement_scale(fine)
            estimate = self._richardson(fine_on_grid, coarse, best_order, scale)
            if estimate <= wanted or 2 * steps > max_reference_steps:
                break
            coarse = fine_on_grid
            refine *= 2
        # Richardson extrapolation on the candidates' grid, x_h + (x_h − x_2h)/(2^p − 1):
        # one order more accurate; reference_error (of x_h itself) bounds it conservatively.
        self._reference_q = fine_on_grid + (fine_on_grid - coarse) / (2.0**best_order - 1.0)
        self._reference_intervals = grid
        self._scale = scale
        self.reference = f"{best_method} at dt = {self.duration / steps:.6g}"
        self.reference_error = estimate
        if not estimate <= wanted:
            self.notes.append(
                f"the reference run is not converged to {wanted:.3g} (estimated error "
                f"{estimate:.3g} after {steps} steps); raise max_reference_steps"
            )

    def _reference_run(self, integrator: Any, intervals: int, steps: int) -> FloatArray:
        """q at ``intervals + 1`` equally spaced times of a run of ``steps`` steps."""
        _, q = _march_scene(integrator, self.problem, self.q0, self.u0,
                            self.duration / steps, steps, every=steps // intervals)
        return q

    def _displacement_scale(self, q: FloatArray) -> float:
        with np.errstate(invalid="ignore", over="ignore"):
            displacement = self._particle_norms(q - self.q0)
        largest = float(np.max(displacement)) if displacement.size else 0.0
        return largest if math.isfinite(largest) else math.nan

    def _richardson(self, fine: FloatArray, coarse: FloatArray, order: int, scale: float) -> float:
        """``max|x_h − x_2h| / (2^p − 1)``, relative: the estimated error of ``x_h``."""
        if not scale > 0:
            return math.inf
        with np.errstate(invalid="ignore", over="ignore"):
            difference = self._particle_norms(fine - coarse)
        return _relative_error(difference, scale) / (2.0**order - 1.0)

    # -- measurement -----------------------------------------------------------------------

    def error(self, q_numeric: FloatArray, dt: float, steps: int) -> float:
        if self._reference_q is None:
            return math.nan
        stride, remainder = divmod(self._reference_intervals, steps)
        if remainder or self._reference_q.shape[0] != self._reference_intervals + 1:
            # the planner snaps scene steps to the ladder, so this cannot happen
            raise AssertionError("candidate steps must divide the reference grid")
        if not np.isfinite(self._reference_q).all():
            return math.nan
        reference = self._reference_q[::stride]
        if not self._scale > 0:
            return math.nan
        with np.errstate(over="ignore", invalid="ignore"):
            worst = self._particle_norms(q_numeric - reference)
        return _relative_error(worst, self._scale)

    def probe(self, integrator: Any, dt: float, steps: int) -> float:
        """Wall time per step of a short run (for the run-time budget)."""
        seconds, _ = _march_scene(integrator, self.problem, self.q0, self.u0, dt, steps)
        return seconds / steps

    def measure(
        self, integrator: Any, dt: float, steps: int, repeats: int
    ) -> tuple[float, float, float]:
        """Measured error, seconds per simulated second and the timing spread."""
        seconds, spread, q_numeric = _time_runs(
            lambda: _march_scene(integrator, self.problem, self.q0, self.u0, dt, steps), repeats
        )
        return self.error(q_numeric, dt, steps), seconds / (steps * dt), spread


def _modal_basis(stiffness: FloatArray, damping: FloatArray, notes: list[str]) -> FloatArray:
    """Orthonormal modes of ``K̃`` that also diagonalize ``C̃`` when the damping is modal.

    If ``K̃`` and ``C̃`` commute (classical damping, Caughey & O'Kelly 1965) the
    eigenvectors of ``K̃ + αC̃``, ``α`` an irrational multiple of ``‖K̃‖/‖C̃‖``,
    diagonalize both (degenerate eigenspaces of ``K̃`` are split by ``C̃``).
    Otherwise the undamped modes are returned with a note: the modal prediction
    then keeps only the diagonal of ``ΦᵀC̃Φ`` (the classical-damping approximation).
    """
    import scipy.linalg as la

    k_norm = float(np.linalg.norm(stiffness))
    c_norm = float(np.linalg.norm(damping))
    if c_norm == 0 or k_norm == 0:
        return la.eigh(stiffness if k_norm else damping)[1]
    commutator = float(np.linalg.norm(stiffness @ damping - damping @ stiffness))
    if commutator <= _MODAL_RTOL * k_norm * c_norm:
        return la.eigh(stiffness + 0.6180339887498949 * (k_norm / c_norm) * damping)[1]
    notes.append(
        "the damping is not modal: the predicted error uses the classical-damping "
        "approximation (the measured error is exact)"
    )
    return la.eigh(stiffness)[1]


def _march_scene(
    integrator: Any, problem: Any, q0: FloatArray, u0: FloatArray, dt: float, steps: int,
    every: int = 1,
) -> tuple[float, FloatArray]:
    """Step a scene problem; return the wall time and q at every ``every``-th step."""
    frames = steps // every + 1
    qs = np.full((frames, q0.size), np.nan)
    step, unpack = integrator.step, integrator.unpack
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        begin = time.perf_counter()
        state = integrator.start(problem, q0.copy(), u0.copy(), dt)
        qs[0] = unpack(state)[0]
        try:
            for n in range(1, steps + 1):
                state = step(problem, state, dt)
                if n % every == 0:
                    q = unpack(state)[0]
                    qs[n // every] = q
                    # a blown-up nonlinear run must stop before its solver does something worse
                    if not np.isfinite(q).all():
                        break
        except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError):
            # Newton failing to converge or a singular solve on a diverging state
            pass
        seconds = time.perf_counter() - begin
    return seconds, qs


# --------------------------------------------------------------------------------------------
# planning the steps
# --------------------------------------------------------------------------------------------

#: Relative tolerance under which duration/dt counts as a whole number of steps
#: (the rule of :func:`dampstab.simulate`).
_WHOLE_STEPS_RTOL = 1e-9


def _number_of_steps(duration: float, dt: float) -> int:
    # the simulator's own rule, so a scene candidate takes exactly the steps simulate() takes
    from dampstab.particles.simulate import number_of_steps

    return number_of_steps(duration, dt)


def _nearest_ladder_count(count: float) -> int:
    """The ladder count (``2^k`` or ``3·2^k``) closest to ``count`` in ratio."""
    top = max(2, 2 * int(math.ceil(count)))
    ladder = step_ladder(1, top)
    return min(ladder, key=lambda n: abs(math.log(n / count)))


def _plan_method(
    case: Any,
    method: str,
    params: Mapping[str, float],
    integrator: Any,
    given: Sequence[float] | None,
    target: float,
    max_steps: int,
) -> _Plan:
    duration = case.duration
    limit = case.max_stable_step(method, params)
    if given is not None:
        counts: list[int] = []
        dts: list[float] = []
        for dt in given:
            if case.kind == "scene":
                # every candidate's step times must be reference step times
                n = _nearest_ladder_count(duration / dt)
                counts.append(n)
                dts.append(duration / n)
            else:
                counts.append(_number_of_steps(duration, dt))
                dts.append(float(dt))
        predicted = [case.predict(method, integrator, params, dt, n)
                     for dt, n in zip(dts, counts, strict=True)]
        return _Plan(method, params, integrator, limit, tuple(counts), tuple(dts),
                     tuple(predicted))

    if not limit > 0:
        return _Plan(method, params, integrator, limit, (), (), (),
                     note=f"{method}: unstable at every step for this system (no automatic steps)")
    n_min = _MIN_STEPS
    if math.isfinite(limit):
        n_min = max(n_min, math.ceil(duration / (STABILITY_SAFETY * limit)))
    ladder = step_ladder(n_min, max_steps)
    if not ladder:
        return _Plan(method, params, integrator, limit, (), (), (),
                     note=f"{method}: a stable step (< {limit:.3g}) needs more than max_steps = "
                     f"{max_steps} steps over duration {duration:.3g}")
    counts, predicted = [], []
    below = 0
    for n in ladder:
        dt = duration / n
        error = case.predict(method, integrator, params, dt, n)
        counts.append(n)
        predicted.append(error)
        if math.isnan(error):
            # no prediction to stop on: a fixed number of points
            if len(counts) >= 6:
                break
            continue
        below = below + 1 if error <= 0.5 * target else 0
        if below >= 2:
            break
    useful = [i for i, e in enumerate(predicted) if e <= _USELESS_ERROR]
    start = max(0, useful[0] - 1) if useful else 0
    counts, predicted = counts[start:], predicted[start:]
    note = None
    finite = [e for e in predicted if not math.isnan(e)]
    if finite and min(finite) > target:
        note = (f"{method}: the predicted error only reaches {min(finite):.3g} within "
                f"max_steps = {max_steps} steps, above {target:.3g}")
    return _Plan(method, params, integrator, limit, tuple(counts),
                 tuple(duration / n for n in counts), tuple(predicted), note=note)


def _within_budget(case: Any, plan: _Plan, seconds: float | None, repeats: int) -> _Plan:
    """Keep the cheap end of a plan whose projected measuring time fits ``seconds``.

    The time per step comes from one short probe run (at most ``_PROBE_STEPS``
    steps at the plan's coarsest step); a candidate of ``N`` steps is projected
    to take ``(1 + repeats)·N`` steps' time (its first run and the timed ones).
    Candidates are kept in increasing ``N`` while the running total fits, and
    the first is always kept.
    """
    if seconds is None or not plan.steps:
        return plan
    per_step = case.probe(plan.integrator, plan.dts[0], min(plan.steps[0], _PROBE_STEPS))
    total, kept = 0.0, 0
    for n in plan.steps:
        total += (1 + repeats) * per_step * n
        if kept and total > seconds:
            break
        kept += 1
    if kept == len(plan.steps):
        return plan
    first = plan.steps[kept]
    note = (f"{plan.method}: {len(plan.steps) - kept} candidate(s) from {first} steps on "
            f"skipped to keep within its time budget of {seconds:.3g} s "
            f"(about {per_step:.3g} s per step)")
    if plan.note:
        note = f"{plan.note}; {note}"
    return dataclasses.replace(
        plan,
        steps=plan.steps[:kept],
        dts=plan.dts[:kept],
        predicted=plan.predicted[:kept],
        note=note,
    )


# --------------------------------------------------------------------------------------------
# the entry point
# --------------------------------------------------------------------------------------------


def _method_parameters(
    methods: Sequence[str] | Mapping[str, Mapping[str, float]] | None,
) -> dict[str, dict[str, float]]:
    from dampstab import integrators

    if methods is None:
        return {name: {} for name in integrators.METHODS}
    if isinstance(methods, str):
        methods = [methods]
    if isinstance(methods, Mapping):
        items = [(str(k), dict(v or {})) for k, v in methods.items()]
    else:
        items = []
        for name in methods:
            if not isinstance(name, str):
                raise InvalidParameterError(f"methods must be names, got {name!r}")
            items.append((name, {}))
    if not items:
        raise InvalidParameterError("methods must name at least one integrator")
    out: dict[str, dict[str, float]] = {}
    for name, params in items:
        if name in out:
            raise InvalidParameterError(f"method {name!r} is given twice")
        out[name] = params
    return out


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidParameterError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _steps_for(steps: Any, names: Sequence[str]) -> dict[str, list[float] | None]:
    if steps is None:
        return {name: None for name in names}
    if isinstance(steps, Mapping):
        unknown = sorted(set(map(str, steps)) - set(names))
        if unknown:
            raise InvalidParameterError(
                f"steps names method(s) not in methods: {', '.join(unknown)}"
            )
        raw = {name: steps.get(name) for name in names}
    else:
        raw = {name: steps for name in names}
    out: dict[str, list[float] | None] = {}
    for name, value in raw.items():
        if value is None:
            out[name] = None
            continue
        arr = np.atleast_1d(check_positive(value, "steps")).astype(float)
        if arr.ndim != 1 or arr.size == 0:
            raise InvalidParameterError("steps must be a non-empty 1-D sequence of step sizes")
        out[name] = sorted({float(h) for h in arr}, reverse=True)
    return out


def _as_scene(value: Any) -> Scene | None:
    from dampstab.particles import Scene, load_scene

    if isinstance(value, Scene):
        return value
    if isinstance(value, (str, os.PathLike)):
        return load_scene(value)
    return None


def _default_scene_duration(scene: Scene, case: _SceneCase) -> float:
    settings = scene.integrator
    if settings is not None and settings.duration is not None:
        return float(settings.duration)
    a_x, a_v = case.mode_a_x, case.mode_a_v
    moving = a_x < 0
    if not np.any(moving):
        return 1.0
    slowest = int(np.argmax(np.where(moving, a_x, -np.inf)))
    return default_linear_duration(float(a_x[slowest]), float(a_v[slowest]))


def tradeoff(
    system_or_scene: Any,
    *,
    methods: Sequence[str] | Mapping[str, Mapping[str, float]] | None = None,
    steps: Sequence[float] | Mapping[str, Sequence[float]] | None = None,
    duration: float | None = None,
    x0: float | None = None,
    v0: float | None = None,
    tol: float | None = None,
    repeats: int = DEFAULT_REPEATS,
    max_steps: int = DEFAULT_MAX_STEPS,
    max_reference_steps: int = DEFAULT_MAX_REFERENCE_STEPS,
    time_budget: float | None = DEFAULT_TIME_BUDGET,
    progress: Callable[[Sequence[Any]], Iterable[Any]] | None = None,
) -> TradeoffResult:
    """Sweep methods and steps: predicted and measured error, cost, and a recommendation.

    Parameters
    ----------
    system_or_scene : LinearSystem, (a_x, a_v), Scene, or path
        A linear system ``x'' = a_x x + a_v v`` (a :class:`LinearSystem` or a
        pair of floats), a :class:`~dampstab.particles.Scene`, or the path of a
        scene file (:func:`~dampstab.particles.load_scene`).
    methods : sequence of str or mapping of str to dict, optional
        Registry names (:data:`dampstab.integrators.METHODS`), or names mapped to
        their parameters (``{"newmark": {"beta": 0.25, "gamma": 0.5}}``).
        Default: every registry method with its default parameters.
    steps : sequence of float or mapping of str to sequence, optional
        Step sizes to try (for every method, or per method). Default: an
        automatic range per method (Notes). For a scene, each step is rounded to
        ``duration/N`` with ``N`` of the form ``2^k`` or ``3·2^k`` so that the
        reference run visits every candidate's step times.
    duration : float, optional
        Simulated time T > 0. Default: for a linear system
        :func:`default_linear_duration` (5 periods, or 10 decay times); for a
        scene its ``[integrator] duration``, else that rule for its slowest mode.
    x0, v0 : float, optional
        Initial state of a linear system, default ``(1, 0)``; not for scenes
        (a scene has its own initial state).
    tol : float, optional
        Error tolerance (> 0) in the metric of the module notes. Without it the
        fastest stable candidate is recommended.
    repeats : int, optional
        Timed runs per candidate (the median wall time is reported).
    max_steps : int, optional
        Largest number of steps of an automatic candidate.
    max_reference_steps : int, optional
        Largest number of steps of a scene's reference run.
    time_budget : float or None, optional
        Approximate wall time (seconds) of the measurements, shared equally by
        the methods: each keeps the cheap end of its range whose projected time
        (from a short probe run) fits its share, with a note on what was
        skipped. None measures every candidate.
    progress : callable, optional
        Wraps the list of planned measurements (e.g. ``tqdm.tqdm``); it is
        iterated once.

    Returns
    -------
    TradeoffResult

    Raises
    ------
    InvalidParameterError
        For a non-positive ``tol``, ``duration`` or step, bad counts, a zero
        initial state, or ``x0``/``v0`` given with a scene.
    UnknownMethodError
        For a method that is not in the registry.
    SceneError
        For an invalid scene file.

    Notes
    -----
    **Predicted error (linear system).** With ``G`` the method's amplification
    matrix (:func:`dampstab.amplification_matrix`) at step h and ``z0`` the
    method's own starting state for ``(x0, v0)`` (its ``start``; methods with
    more than two state components lift it consistently, e.g. with the initial
    acceleration), the predicted positions are ``x̂_n = c·Gⁿz0``, where ``x = c·z``
    is the method's ``unpack``; the exact ones are ``x(nh) = [e^{Anh}(x0, v0)]_0``
    (:func:`dampstab.propagator`).

    **Measured error (linear system).** The integrator object steps
    :class:`~dampstab.integrators.LinearOscillator` from ``start`` n times --
    the very step ``G`` is built from -- so the two errors agree to round-off:
    ``|predicted − measured| ≲ n·ε·max_m‖Gᵐ‖`` (relative to ``max|x|``), far
    below the errors themselves; the tests hold them to ``1e-9`` absolute plus
    ``1e-6`` relative.

    **Scenes.** The prediction linearizes ``M q'' = F(q, q')`` about the initial
    state, ``q'' ≈ a0 + A_x (q − q0) + A_v (q' − q0')``, and decomposes it into
    the orthonormal modes of ``K̃ = −M^{-1/2}F_xM^{-1/2}`` (which also diagonalize
    ``C̃ = −M^{-1/2}F_vM^{-1/2}`` when the damping is modal, Caughey & O'Kelly
    [1]_; otherwise ``C̃`` is projected on them, the classical-damping
    approximation). Each mode is a 2×2 system ``(a_x, a_v)`` about its
    equilibrium; its predicted error is ``Gⁿ`` against ``e^{At}`` as above, and
    the modes' errors are summed back into particle positions. For an affine
    scene with modal damping the prediction is exact up to round-off. The
    measured error is against a reference run of the highest-order method that
    is stable at the reference step, on ``2^p`` times the least common multiple
    of the candidates' step counts; ``p`` grows until the Richardson estimate
    ``max|x_h − x_2h| / (2^order − 1)`` of its own error is below
    ``REFERENCE_FRACTION`` of the tolerance (``reference_error``). The
    candidates are measured against the extrapolated ``x_h + (x_h − x_2h)/(2^order − 1)``,
    one order more accurate, so ``reference_error`` is a conservative bound.

    **Cost.** The wall time (:func:`time.perf_counter`) of stepping the
    integrator object over the run, median of ``repeats``, per simulated second;
    force evaluations and linear solves per step from the integrator's metadata.

    **Automatic steps.** Per method, step counts ``N = T/dt`` from the ladder
    :func:`step_ladder` (ratios 4/3 and 3/2), starting at the coarsest step
    below ``STABILITY_SAFETY`` times its largest stable step
    (:func:`dampstab.max_stable_step`) and at least 8 steps, and refining until
    the *predicted* error is below half the tolerance (``1e-6`` without one)
    twice in a row, or ``max_steps``. Leading steps with a predicted error
    above 1 (100 %) are dropped but one. So the range is chosen from the
    amplification analysis before anything is timed.

    **Recommendation.** Among the candidates that are stable (inside the method's
    stable range: :func:`dampstab.analyze_step` ``.stable`` for every mode and
    ``dt`` below the largest stable step) and whose run did not diverge, and
    whose measured error is ≤ ``tol``: for each method its coarsest such step
    (more steps of one method never cost less, whatever the timing noise), and
    of those the cheapest by measured cost, with its margin ``tol / error``.
    Wall time is noisy, so "cheapest" is decided in two stages: the candidates
    whose median wall time per simulated second is within
    ``TIMING_NOISE_BAND`` (20 %) of the fastest -- or within the larger of the
    two candidates' measured spreads ``(max − min)/median`` -- tie with it, and
    of the tied the one with the fewest force evaluations + linear solves per
    simulated second (``Candidate.work_per_simulated_second``) wins. A
    candidate more than the band faster wins on time alone.
    Without a tolerance, the same over all stable candidates: the fastest.
    Unstable candidates (possible only with explicit ``steps``) are measured and
    listed, never recommended.

    References
    ----------
    .. [1] T. K. Caughey and M. E. J. O'Kelly, "Classical normal modes in damped
       linear dynamic systems", J. Appl. Mech. 32(3), 583-588, 1965.
    .. [2] E. Hairer, G. Wanner, "Solving Ordinary Differential Equations II",
       2nd ed., Springer 1996, §IV.10 (work-precision diagrams).
    .. [3] C. Rackauckas et al., DiffEqDevTools.jl, work-precision sets.
       https://github.com/SciML/DiffEqDevTools.jl

    Examples
    --------
    An undamped oscillator, ω = 2: symplectic Euler is stable for h < 2/ω = 1, so
    the step 1.2 is measured but never recommended.

    >>> result = tradeoff(LinearSystem(-4.0, 0.0), methods=["symplectic_euler"],
    ...                   steps=[1.2, 0.5, 0.1], duration=3.0, repeats=1)
    >>> [(c.dt, c.steps, c.stable) for c in result.candidates]
    [(1.2, 3, False), (0.5, 6, True), (0.1, 30, True)]
    >>> result.recommended.dt        # the fastest stable one (no tol given)
    0.5
    """
    from dampstab import integrators

    if tol is not None:
        tol = float(check_positive(as_finite_float(tol, "tol"), "tol"))
    repeats = _positive_int(repeats, "repeats")
    max_steps = _positive_int(max_steps, "max_steps")
    max_reference_steps = _positive_int(max_reference_steps, "max_reference_steps")
    if time_budget is not None:
        time_budget = float(
            check_positive(as_finite_float(time_budget, "time_budget"), "time_budget")
        )
    if duration is not None:
        duration = float(check_positive(as_finite_float(duration, "duration"), "duration"))
    method_params = _method_parameters(methods)
    instances = {name: integrators.get(name, **params) for name, params in method_params.items()}
    full_params = {
        name: types.MappingProxyType(
            {f.name: getattr(inst, f.name) for f in dataclasses.fields(inst) if f.init}
        )
        for name, inst in instances.items()
    }
    given_steps = _steps_for(steps, list(method_params))

    system = _as_linear_system(system_or_scene)
    case: _LinearCase | _SceneCase
    if system is not None:
        x0 = 1.0 if x0 is None else as_finite_float(x0, "x0")
        v0 = 0.0 if v0 is None else as_finite_float(v0, "v0")
        if x0 == 0 and v0 == 0:
            raise InvalidParameterError(
                "x0 and v0 are both zero: the exact solution is x = 0 and the relative error "
                "is undefined"
            )
        if duration is None:
            duration = default_linear_duration(system.a_x, system.a_v)
        case = _LinearCase(system, x0, v0, duration)
    else:
        scene = _as_scene(system_or_scene)
        if scene is None:
            raise InvalidParameterError(
                "system_or_scene must be a LinearSystem, an (a_x, a_v) pair, a Scene or a scene "
                f"file path, got {type(system_or_scene).__name__}"
            )
        if x0 is not None or v0 is not None:
            raise InvalidParameterError(
                "x0 and v0 apply to linear systems; a scene has its own initial state"
            )
        if scene.problem().size == 0:
            raise SceneError(f"{scene.source or '<scene>'}: particles: every particle is pinned")
        case = _SceneCase(scene, 1.0)
        case.duration = _default_scene_duration(scene, case) if duration is None else duration
        case.prepare_stability(full_params)
    target = DEFAULT_RANGE_TARGET if tol is None else tol

    share = None if time_budget is None else time_budget / len(method_params)
    plans = [
        _within_budget(
            case,
            _plan_method(case, name, full_params[name], instances[name], given_steps[name],
                         target, max_steps),
            share,
            repeats,
        )
        for name in method_params
    ]
    notes = list(case.notes)
    notes.extend(p.note for p in plans if p.note)
    if isinstance(case, _SceneCase):
        counts = sorted({n for p in plans for n in p.steps})
        case.build_reference(counts, full_params, tol, max_reference_steps)
        notes = list(case.notes) + [p.note for p in plans if p.note]
        if case._scale == 0:
            raise InvalidParameterError(
                f"{scene.source or 'the scene'} does not move from its initial state: "
                "the relative error is undefined"
            )

    stable_flags = {
        p.method: (
            case.stable(p.method, p.params, np.asarray(p.dts))
            & (np.asarray(p.dts) < p.max_stable_step)
            if p.dts else np.zeros(0, dtype=bool)
        )
        for p in plans
    }
    tasks = [(p, i) for p in plans for i in range(len(p.steps))]
    measured: dict[tuple[str, int], tuple[float, float, float]] = {}
    for plan, i in (progress(tasks) if progress is not None else tasks):
        measured[(plan.method, i)] = case.measure(plan.integrator, plan.dts[i], plan.steps[i],
                                                  repeats)

    candidates = []
    for plan in plans:
        cls = type(plan.integrator)
        for i, (n, dt, predicted) in enumerate(zip(plan.steps, plan.dts, plan.predicted,
                                                   strict=True)):
            error, cost, spread = measured[(plan.method, i)]
            candidates.append(
                Candidate(
                    method=plan.method,
                    dt=float(dt),
                    predicted_error=float(predicted),
                    measured_error=float(error),
                    seconds_per_simulated_second=float(cost),
                    force_evaluations=int(cls.force_evaluations),
                    linear_solves=int(cls.linear_solves),
                    stable=bool(stable_flags[plan.method][i]),
                    steps=int(n),
                    max_stable_step=float(plan.max_stable_step),
                    timing_spread=float(spread),
                    params=plan.params,
                )
            )
    n_modes = int(np.size(case.mode_a_x))
    mode_errors = np.array(
        [case.mode_errors.get((c.method, c.steps), np.full(n_modes, math.nan))
         for c in candidates],
        dtype=float,
    ).reshape(len(candidates), n_modes)
    recommended, reason, margin = _recommend(candidates, tol, notes)
    return TradeoffResult(
        candidates=tuple(candidates),
        recommended=recommended,
        reason=reason,
        margin=margin,
        pareto=pareto_front(candidates),
        tol=tol,
        duration=float(case.duration),
        kind=case.kind,
        system=system,
        x0=x0 if system is not None else None,
        v0=v0 if system is not None else None,
        reference=case.reference,
        reference_error=float(case.reference_error),
        mode_a_x=np.array(case.mode_a_x, dtype=float),
        mode_a_v=np.array(case.mode_a_v, dtype=float),
        mode_errors=mode_errors,
        notes=tuple(notes),
    )
