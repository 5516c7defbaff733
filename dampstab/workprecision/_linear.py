"""The 2×2 linear system: prediction by ``Gⁿ z0`` against ``e^{At}``, runs of the step."""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dampstab import accuracy, integrators, regimes
from dampstab.workprecision._constants import PREDICTION_SIZE_LIMIT, SCALE_SAMPLES
from dampstab.workprecision._cost import OperationCounter, WorkModel, model_counts
from dampstab.workprecision._results import OK, UNSTABLE, LinearSystem

FloatArray = NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class Run:
    """What a verification run measured."""

    error: float
    seconds_per_simulated_second: float
    spread: float
    counts: Mapping[str, float]
    status: str = OK


def matrix_powers_applied(g: FloatArray, z0: FloatArray, steps: int) -> FloatArray:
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
            starts[i] = _apply(g_block, starts[i - 1])
        # z[i, j] = G^j (G^B)^i z0, as k broadcast multiply-adds (einsum without a path
        # is several times slower on these many small matrices)
        z = _apply(powers[None], starts[:, None])
    return z.reshape((n_blocks * block,) + z0.shape)[:total]


def _apply(g: FloatArray, z: FloatArray) -> FloatArray:
    """``g @ z`` over the last axes (matrices ``(..., k, k)``, vectors ``(..., k)``), broadcast."""
    out = g[..., 0] * z[..., None, 0]
    for column in range(1, g.shape[-1]):
        out = out + g[..., column] * z[..., None, column]
    return out


def relative_error(error: FloatArray, scale: float) -> float:
    """``max error / scale``; non-finite (a blow-up) reads ``inf``."""
    with np.errstate(invalid="ignore", over="ignore"):
        worst = float(np.max(error)) if error.size else 0.0
    if not math.isfinite(worst) or np.isnan(error).any():
        return math.inf
    return worst / scale


def default_linear_duration(a_x: float, a_v: float) -> float:
    """A horizon that shows the system's behaviour: a few periods or decay times.

    Oscillating systems (complex roots) run 5 damped periods ``2π/ω_d`` but no
    longer than 10 decay times ``1/(ζ ω_n)``; non-oscillating ones run 10 times
    the slowest non-zero time scale ``1/|λ|`` (``1/|a_v|`` when ``a_x = 0``; 1
    for the free system ``a_x = a_v = 0``); growing (ill-posed) ones 5 growth
    times ``1/Re λ``. The result may overflow to ``inf`` for extreme
    coefficients (:func:`~dampstab.workprecision.tradeoff` refuses it then).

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
    lam = np.asarray(regimes.eigenvalues(a_x, a_v))
    real, imag = lam.real, lam.imag
    with np.errstate(over="ignore", divide="ignore"):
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
        return float(10.0 / np.min(nonzero))


def state_vector(state: Sequence[Any]) -> FloatArray:
    return np.array([float(np.asarray(s).reshape(-1)[0]) for s in state])


def lifted_initial_state(
    integrator: Any, problem: Any, x0: float, v0: float, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The integrator's own start state ``z0`` (k,) and the row ``c`` with ``x = c·z``.

    ``start`` lifts ``(x0, v0)`` consistently for methods with more state (e.g.
    the initial acceleration of generalized-α), and ``unpack`` applied to the unit
    states gives the position as a linear function of the state vector -- whatever
    the order of the state's components.
    """
    state = integrator.start(problem, np.asarray(x0, dtype=float), np.asarray(v0, dtype=float), dt)
    z0 = state_vector(state)
    k = z0.size
    selector = np.empty(k)
    for j in range(k):
        unit = tuple(np.asarray(1.0 if i == j else 0.0) for i in range(k))
        x, _ = integrator.unpack(unit)
        selector[j] = float(np.asarray(x).reshape(-1)[0])
    return z0, selector


def time_runs(run: Callable[[], tuple[float, Any]], repeats: int) -> tuple[float, float, Any]:
    """Median wall time of ``repeats`` runs, their relative spread, and the first run's output.

    The output (positions, counts) comes from the first run: it does not depend on
    the clock. The times are reported, never used to choose.
    """
    first, output = run()
    samples = [first] + [run()[0] for _ in range(repeats - 1)]
    median = statistics.median(samples)
    spread = (max(samples) - min(samples)) / median if median > 0 else 0.0
    return median, spread, output


def march_linear(
    integrator: Any, problem: Any, x0: float, v0: float, dt: float, steps: int
) -> tuple[float, FloatArray]:
    """Step ``steps`` times; return the wall time and the positions (steps + 1,)."""
    xs = np.empty(steps + 1)
    step, unpack = integrator.step, integrator.unpack
    # A diverging run overflows harmlessly; the error turns it into inf.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        begin = time.perf_counter()
        state = integrator.start(
            problem, np.asarray(x0, dtype=float), np.asarray(v0, dtype=float), dt
        )
        xs[0] = unpack(state)[0]
        for n in range(1, steps + 1):
            state = step(problem, state, dt)
            xs[n] = unpack(state)[0]
        seconds = time.perf_counter() - begin
    return seconds, xs


class LinearCase:
    """Prediction and measurement of one linear system and initial state."""

    kind = "linear"
    prediction = "2x2"

    def __init__(self, system: LinearSystem, x0: float, v0: float, duration: float) -> None:
        self.system = system
        self.x0, self.v0 = x0, v0
        self.duration = duration
        self._regimes = regimes
        self._integrators = integrators
        self.mode_a_x = np.array([system.a_x])
        self.mode_a_v = np.array([system.a_v])
        self.reference = "exact propagator"
        self.reference_error = 0.0
        self.notes: list[str] = []
        self.work_model = WorkModel()
        #: (method, steps) -> predicted error of each mode (here the one system)
        self.mode_errors: dict[tuple[str, int], FloatArray] = {}
        # The error's denominator is a property of the exact solution, not of the step:
        # max |x(t)| over [0, T] on a fine grid (sampling error ≲ (ωT/SCALE_SAMPLES)²/8).
        dense = self.exact_positions(duration / SCALE_SAMPLES, SCALE_SAMPLES)
        self.scale = float(np.max(np.abs(dense)))
        regime = regimes.classify(system.a_x, system.a_v)
        if regime == regimes.Regime.ILL_POSED:
            self.notes.append("the system is ill-posed (a growing solution): no step is stable")
        elif regime == regimes.Regime.FREE:
            self.notes.append(
                "the free system x = x0 + v0·t has a defective double root at 1, for the exact "
                "map and every method: no step counts as stable (max_stable_step = 0)"
            )

    def problem(self) -> Any:
        return self._integrators.LinearOscillator(self.system.a_x, self.system.a_v)

    def exact_positions(self, dt: float, steps: int) -> FloatArray:
        """``x(n·dt)`` for n = 0..steps from ``e^{At}``."""
        with np.errstate(over="ignore", invalid="ignore"):
            t = dt * np.arange(steps + 1)
            p = self._regimes.propagator(self.system.a_x, self.system.a_v, t)
            return p[:, 0, 0] * self.x0 + p[:, 0, 1] * self.v0

    def error(self, x_numeric: FloatArray, dt: float, steps: int) -> float:
        exact = self.exact_positions(dt, steps)
        if not math.isfinite(self.scale):
            return math.inf
        with np.errstate(over="ignore", invalid="ignore"):
            difference = np.abs(x_numeric - exact)
        return relative_error(difference, self.scale)

    def max_stable_step(self, method: str, params: Mapping[str, float]) -> float:
        # as 1-element arrays: accuracy.max_stable_step indexes its inputs on some paths
        limit = accuracy.max_stable_step(
            method, np.array([self.system.a_x]), np.array([self.system.a_v]), **params
        )
        return float(np.asarray(limit).reshape(-1)[0])

    def stable(
        self, method: str, params: Mapping[str, float], dts: FloatArray
    ) -> NDArray[np.bool_]:
        try:
            analysis = accuracy.analyze_step(
                method, dts, self.system.a_x, self.system.a_v, **params
            )
        except ArithmeticError:
            # the step analysis overflows at extreme coefficients (|a_x| near 1e308): the
            # largest stable step alone decides
            limit = self.max_stable_step(method, params)
            return np.asarray(dts, dtype=float) < limit
        return np.broadcast_to(np.asarray(analysis.stable, dtype=bool), np.shape(dts))

    def model_counts(self, integrator: Any, steps: int) -> dict[str, float]:
        return model_counts(integrator, affine=True, steps=steps)

    def prediction_fits(self, integrator: Any, steps: int) -> bool:
        """Whether a prediction of ``steps`` steps stays within the stated size limits."""
        return (steps + 1) * int(integrator.state_size) <= PREDICTION_SIZE_LIMIT

    def predict(
        self, method: str, integrator: Any, params: Mapping[str, float], dt: float, steps: int
    ) -> float:
        a_x, a_v = self.system.a_x, self.system.a_v
        g = np.asarray(
            self._integrators.amplification_matrix(method, dt, a_x, a_v, **params), float
        )
        z0, selector = lifted_initial_state(integrator, self.problem(), self.x0, self.v0, dt)
        z = matrix_powers_applied(g, z0, steps)
        with np.errstate(over="ignore", invalid="ignore"):
            x_predicted = z @ selector
        error = self.error(x_predicted, dt, steps)
        self.mode_errors[(method, steps)] = np.array([error])
        return error

    def measure(self, integrator: Any, dt: float, steps: int, repeats: int) -> Run:
        """Run the candidate: its error, wall time per simulated second, counts, status."""

        def once() -> tuple[float, Any]:
            problem = self.problem()
            counter = OperationCounter(problem)
            seconds, xs = march_linear(integrator, counter.problem, self.x0, self.v0, dt, steps)
            return seconds, (xs, counter.per_step(steps))

        seconds, spread, (x_numeric, counts) = time_runs(once, repeats)
        status = OK if np.isfinite(x_numeric).all() else UNSTABLE
        return Run(self.error(x_numeric, dt, steps), seconds / (steps * dt), spread, counts, status)
