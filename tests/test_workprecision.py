"""Tests of dampstab.workprecision: predicted vs measured error, cost, recommendation.

Independent references: the exact solution of every linear system by
``scipy.linalg.expm`` (not :func:`dampstab.propagator`), the integrators stepped
here by hand, ``numpy.linalg.matrix_power`` for ``Gⁿ``, and for scenes the
per-particle closed form of anchored oscillators (again by ``expm``) and
:func:`dampstab.simulate` (not the sweep's own stepping loop).

The factor between predicted and measured errors on linear systems: both step
the same matrices -- the prediction multiplies ``G`` (built by applying the
integrator's step to unit states) and the measurement calls the step -- so
they agree to round-off, ``|predicted − measured| ≤ 1e-10 + 1e-7·measured``
(observed ≲ 1e-13 on these sweeps of ≤ 512 steps).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from dampstab import integrators
from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError
from dampstab.accuracy import analyze_step, max_stable_step
from dampstab.workprecision import (
    STABILITY_SAFETY,
    Candidate,
    LinearSystem,
    TradeoffResult,
    _matrix_powers_applied,
    default_linear_duration,
    pareto_front,
    step_ladder,
    tradeoff,
)

METHODS = tuple(integrators.METHODS)
EXPLICIT = tuple(name for name in METHODS if not integrators.METHODS[name].implicit)

#: one system per regime (a_x, a_v), with an initial state
REGIMES = {
    "undamped": (-4.0, 0.0, 1.0, 0.0),
    "under-damped": (-4.0, -0.4, 1.0, 0.5),
    "critically-damped": (-4.0, -4.0, 1.0, 0.0),
    "over-damped": (-4.0, -10.0, 0.3, -1.0),
    "over-damped a_x = 0": (0.0, -2.0, 1.0, 1.0),
    "free": (0.0, 0.0, 1.0, 0.5),
}

FAST = dict(repeats=1, max_steps=512)

#: one method of each kind (explicit of orders 1, 2, 4; implicit; 3- and 4-state) that the
#: registry has, to keep the recommendation sweeps short
RECOMMENDATION_METHODS = [
    name
    for name in ("symplectic_euler", "verlet", "rk4", "trapezoidal", "generalized_alpha", "bdf2")
    if name in integrators.METHODS
] or list(METHODS)


# ---------------------------------------------------------------------------
# independent references


def exact_positions(a_x: float, a_v: float, x0: float, v0: float, dt: float, steps: int):
    """x(n·dt), n = 0..steps, from one scipy.linalg.expm(A dt) applied n times.

    Independent of dampstab.propagator; the repeated product adds round-off of
    about n·ε, far below the tolerances compared here.
    """
    step = scipy.linalg.expm(np.array([[0.0, 1.0], [a_x, a_v]]) * dt)
    z = np.empty((steps + 1, 2))
    z[0] = x0, v0
    for n in range(steps):
        z[n + 1] = step @ z[n]
    return z[:, 0]


def rerun_linear(method: str, params, dt: float, steps: int, a_x, a_v, x0, v0) -> np.ndarray:
    """Step the integrator object by hand; positions at n = 0..steps."""
    integrator = integrators.get(method, **dict(params))
    problem = integrators.LinearOscillator(a_x, a_v)
    state = integrator.start(problem, np.asarray(x0, float), np.asarray(v0, float), dt)
    xs = [float(integrator.unpack(state)[0])]
    for _ in range(steps):
        state = integrator.step(problem, state, dt)
        xs.append(float(integrator.unpack(state)[0]))
    return np.array(xs)


def metric(numeric: np.ndarray, exact: np.ndarray, scale: float) -> float:
    return float(np.max(np.abs(numeric - exact))) / scale


def fine_scale(a_x, a_v, x0, v0, duration) -> float:
    """max |x(t)| over [0, T] sampled at 4097 points."""
    return float(np.max(np.abs(exact_positions(a_x, a_v, x0, v0, duration / 4096, 4096))))


# ---------------------------------------------------------------------------
# helpers of the module


def test_step_ladder_is_near_geometric_and_divides_its_top():
    ladder = step_ladder(1, 3 * 2**10)
    assert ladder[:7] == [1, 2, 3, 4, 6, 8, 12]
    ratios = np.diff(np.log(ladder[2:]))
    assert np.all((ratios > math.log(1.3)) & (ratios < math.log(1.6)))
    assert math.lcm(*ladder) <= 2 * ladder[-1]  # a reference grid visits every candidate's
    assert step_ladder(50, 40) == []


@pytest.mark.parametrize("steps", [0, 1, 2, 3, 15, 16, 17, 99])
def test_matrix_powers_match_matrix_power(steps):
    rng = np.random.default_rng(steps)
    g = rng.standard_normal((4, 3, 3)) / 2.0
    z0 = rng.standard_normal((4, 3))
    z = _matrix_powers_applied(g, z0, steps)
    assert z.shape == (steps + 1, 4, 3)
    for n in range(steps + 1):
        expected = np.einsum("mij,mj->mi", np.linalg.matrix_power(g, n), z0)
        np.testing.assert_allclose(z[n], expected, rtol=1e-10, atol=1e-12)


def test_default_duration_is_five_periods_or_ten_decay_times():
    assert default_linear_duration(-1.0, 0.0) == pytest.approx(10 * math.pi)
    periods = 5 * 2 * math.pi / math.sqrt(0.75)
    assert default_linear_duration(-1.0, -1.0) == pytest.approx(min(periods, 20))
    # over-damped: 10 slow time scales; the slow root of (-1, -10) is ≈ -0.101
    slow = (-10 + math.sqrt(96)) / 2
    assert default_linear_duration(-1.0, -10.0) == pytest.approx(10 / abs(slow))
    assert default_linear_duration(0.0, 0.0) == 1.0


# ---------------------------------------------------------------------------
# predicted against measured, in every regime


@pytest.mark.parametrize("regime", list(REGIMES))
@pytest.mark.parametrize("method", METHODS)
def test_predicted_and_measured_errors_agree_to_round_off(method, regime):
    a_x, a_v, x0, v0 = REGIMES[regime]
    # explicit steps: the agreement holds outside the stable range too (ωh up to 1.2)
    result = tradeoff(
        (a_x, a_v),
        methods=[method],
        x0=x0,
        v0=v0,
        steps=[0.6, 0.2, 0.05],
        duration=3.0,
        tol=1e-3,
        repeats=1,
    )
    assert len(result.candidates) == 3
    for c in result.candidates:
        assert math.isfinite(c.measured_error)
        assert c.measured_error == pytest.approx(c.predicted_error, rel=1e-7, abs=1e-10), c


@pytest.mark.parametrize("method", METHODS)
def test_measured_error_matches_an_independent_rerun_against_expm(method):
    a_x, a_v, x0, v0 = REGIMES["under-damped"]
    duration = 6.0
    limit = max_stable_step(method, a_x, a_v)
    base = 0.4 if not math.isfinite(limit) else min(0.4, 0.8 * limit)
    steps = [base, base / 3]
    result = tradeoff(
        (a_x, a_v), methods=[method], x0=x0, v0=v0, steps=steps, duration=duration, repeats=1
    )
    scale = fine_scale(a_x, a_v, x0, v0, duration)
    for c in result.candidates:
        assert c.steps == math.ceil(duration / c.dt - 1e-9)
        exact = exact_positions(a_x, a_v, x0, v0, c.dt, c.steps)
        numeric = rerun_linear(method, c.params, c.dt, c.steps, a_x, a_v, x0, v0)
        independent = metric(numeric, exact, scale)
        # the denominators differ only by the sampling of max|x| (4097 vs 8193 points)
        assert c.measured_error == pytest.approx(independent, rel=1e-5, abs=1e-12)
        # the prediction by matrix powers, computed here with numpy.linalg.matrix_power
        g = np.asarray(integrators.amplification_matrix(method, c.dt, a_x, a_v, **c.params))
        integrator = integrators.get(method, **dict(c.params))
        problem = integrators.LinearOscillator(a_x, a_v)
        start = integrator.start(problem, np.asarray(x0), np.asarray(v0), c.dt)
        z0 = np.array([float(s) for s in start])
        k = z0.size
        first = [
            float(integrator.unpack(tuple(np.asarray(float(i == j)) for i in range(k)))[0])
            for j in range(k)
        ]
        predicted_x = np.array(
            [first @ (np.linalg.matrix_power(g, n) @ z0) for n in range(c.steps + 1)]
        )
        predicted = metric(predicted_x, exact, scale)
        assert c.predicted_error == pytest.approx(predicted, rel=1e-5, abs=1e-12)


# ---------------------------------------------------------------------------
# the recommendation


@pytest.mark.parametrize("tol", [1e-2, 1e-4])
@pytest.mark.parametrize("regime", ["undamped", "under-damped", "critically-damped", "over-damped"])
def test_recommendation_meets_its_tolerance_when_rerun_independently(regime, tol):
    a_x, a_v, x0, v0 = REGIMES[regime]
    result = tradeoff(
        (a_x, a_v), methods=RECOMMENDATION_METHODS, x0=x0, v0=v0, tol=tol, repeats=1, max_steps=2048
    )
    rec = result.recommended
    assert rec is not None, result.reason
    assert rec.measured_error <= tol
    assert result.margin == pytest.approx(tol / rec.measured_error)
    # independent re-run: our own stepping, our own expm
    numeric = rerun_linear(rec.method, rec.params, rec.dt, rec.steps, a_x, a_v, x0, v0)
    error = metric(
        numeric,
        exact_positions(a_x, a_v, x0, v0, rec.dt, rec.steps),
        fine_scale(a_x, a_v, x0, v0, result.duration),
    )
    assert error <= tol * (1 + 1e-5)
    # inside the stable range, by both analyses
    assert rec.stable
    assert bool(np.all(analyze_step(rec.method, rec.dt, a_x, a_v, **rec.params).stable))
    assert rec.dt < max_stable_step(rec.method, a_x, a_v, **rec.params)
    # per method the coarsest step meeting tol, and of those the least model work
    meeting = [c for c in result.candidates if c.stable and c.measured_error <= tol]
    coarsest = {}
    for c in meeting:
        if c.method not in coarsest or c.steps < coarsest[c.method].steps:
            coarsest[c.method] = c
    assert rec is coarsest[rec.method]
    assert rec.work_per_simulated_second == min(
        c.work_per_simulated_second for c in coarsest.values()
    )
    # nothing coarser of any method would have met tol
    for c in result.candidates:
        if c.method == rec.method and c.steps < rec.steps:
            assert c.measured_error > tol or not c.stable


@pytest.mark.parametrize("scale", [1e-150, 1e150])
def test_errors_are_invariant_under_a_change_of_time_unit_at_extreme_scales(scale):
    """t → t/s maps (a_x, a_v, dt, T, v0) to (s²a_x, s·a_v, dt/s, T/s, s·v0), errors unchanged."""
    a_x, a_v, x0, v0 = REGIMES["under-damped"]
    methods = RECOMMENDATION_METHODS[:3]
    kwargs = dict(methods=methods, steps=[0.5, 0.1], repeats=1)
    base = tradeoff((a_x, a_v), x0=x0, v0=v0, duration=4.0, **kwargs)
    scaled = tradeoff(
        (a_x * scale**2, a_v * scale),
        x0=x0,
        v0=v0 * scale,
        duration=4.0 / scale,
        **{**kwargs, "steps": [0.5 / scale, 0.1 / scale]},
    )
    for c, d in zip(base.candidates, scaled.candidates, strict=True):
        assert (c.method, c.steps) == (d.method, d.steps)
        assert d.predicted_error == pytest.approx(c.predicted_error, rel=1e-9, abs=1e-13)
        assert d.measured_error == pytest.approx(c.measured_error, rel=1e-9, abs=1e-13)
        assert d.stable == c.stable


@pytest.mark.parametrize("system, fragment", [((1.0, -0.1), "ill-posed"), ((0.0, 0.0), "free")])
def test_ill_posed_and_free_systems_have_no_stable_step(system, fragment):
    result = tradeoff(system, methods=RECOMMENDATION_METHODS[:2], tol=1e-3, **FAST)
    assert result.recommended is None and result.candidates == ()
    assert fragment in result.reason


def test_stiff_over_damped_system_recommends_an_implicit_method():
    # stiffness ratio 1e12: explicit methods would need 1e13 steps
    result = tradeoff((-1.0, -1e6), methods=RECOMMENDATION_METHODS, tol=1e-3, **FAST)
    rec = result.recommended
    assert rec is not None, result.reason
    assert integrators.METHODS[rec.method].implicit
    assert any("max_steps" in note for note in result.notes)


def test_automatic_steps_stay_inside_the_stable_range():
    a_x, a_v = -100.0, -0.5
    result = tradeoff((a_x, a_v), tol=1e-3, **FAST)
    for c in result.candidates:
        limit = max_stable_step(c.method, a_x, a_v, **c.params)
        assert c.stable
        assert c.dt <= STABILITY_SAFETY * limit * (1 + 1e-12)


@pytest.mark.parametrize("method", EXPLICIT)
def test_an_unstable_cheapest_candidate_is_never_recommended(method):
    a_x, a_v = -100.0, -0.1  # ω = 10
    limit = max_stable_step(method, a_x, a_v)
    if not (0 < limit < math.inf):
        pytest.skip(f"{method} has no finite stability limit here")
    duration = 10 * limit  # so few steps that the growth just above the limit stays finite
    steps = [1.01 * limit, 0.5 * limit, 0.25 * limit]
    loose = tradeoff((a_x, a_v), methods=[method], steps=steps, duration=duration, repeats=1)
    # a tolerance every candidate meets, the unstable one included
    everyone = 2 * max(c.measured_error for c in loose.candidates)
    for tol in (everyone, None):
        result = tradeoff(
            (a_x, a_v), methods=[method], steps=steps, duration=duration, tol=tol, repeats=1
        )
        unstable = [c for c in result.candidates if not c.stable]
        assert len(unstable) == 1 and unstable[0].dt == pytest.approx(1.01 * limit)
        cheapest = min(result.candidates, key=lambda c: c.steps)
        assert cheapest is unstable[0]
        assert not bool(np.all(analyze_step(method, unstable[0].dt, a_x, a_v).stable))
        if tol is not None:
            # it would meet the tolerance: only its instability excludes it
            assert unstable[0].measured_error <= tol
        assert result.recommended is not None and result.recommended.stable
        assert result.recommended.dt < limit
        assert all(c.stable for c in result.pareto)


def test_no_stable_candidate_gives_none_with_a_reason():
    method = "symplectic_euler"
    a_x, a_v = -100.0, 0.0
    limit = max_stable_step(method, a_x, a_v)
    result = tradeoff(
        (a_x, a_v),
        methods=[method],
        steps=[2 * limit, 3 * limit],
        repeats=1,
        duration=1.0,
        tol=1e-3,
    )
    assert result.recommended is None and result.margin is None
    assert "no stable candidate" in result.reason
    assert result.pareto == ()


def test_unreachable_tolerance_gives_none_with_the_closest():
    result = tradeoff(
        (-4.0, -0.4), methods=["symplectic_euler"], tol=1e-14, repeats=1, max_steps=64
    )
    assert result.candidates
    assert result.recommended is None
    assert "no stable candidate reaches tol" in result.reason
    assert result.notes  # the range could not reach the target


def _least_work(pool):
    """The documented rule, written out: least model work, then the larger step."""
    return min(pool, key=lambda c: (c.work_per_simulated_second, -c.dt))


def test_without_tolerance_the_least_work_stable_is_recommended():
    result = tradeoff((-4.0, -0.4), methods=RECOMMENDATION_METHODS, **FAST)
    usable = [c for c in result.candidates if c.stable and math.isfinite(c.measured_error)]
    # in the order of methods: a tie in work goes to the method given first
    coarsest = [
        min((c for c in usable if c.method == m), key=lambda c: c.steps)
        for m in dict.fromkeys(c.method for c in usable)
    ]
    assert result.recommended is _least_work(coarsest)
    assert result.tol is None and result.margin is None


def _inject_timings(monkeypatch, seconds_per_simulated_second):
    """Replace the measured wall time of each run by ``rate · simulated time``."""
    from dampstab.workprecision import _linear

    real_march = _linear.march_linear

    def march(integrator, problem, x0, v0, dt, steps):
        _, xs = real_march(integrator, problem, x0, v0, dt, steps)
        return float(seconds_per_simulated_second[integrator.name]) * steps * dt, xs

    monkeypatch.setattr(_linear, "march_linear", march)


@pytest.mark.parametrize(
    "rates", [{"newmark_linear": 1.0, "rk4": 10.0}, {"newmark_linear": 10.0, "rk4": 1.0}]
)
def test_wall_times_never_change_the_recommendation(monkeypatch, rates):
    """Replaces the old timing-noise-band tests: the clock is reported, never used."""
    methods = ["newmark_linear", "rk4"]
    plain = tradeoff((-4.0, -0.4), methods=methods, tol=1e-4, max_steps=4096)
    _inject_timings(monkeypatch, rates)
    timed = tradeoff((-4.0, -0.4), methods=methods, tol=1e-4, max_steps=4096)
    assert timed.recommended.method == plain.recommended.method == "rk4"
    assert [
        (c.method, c.steps, c.measured_error, c.work_per_simulated_second) for c in timed.candidates
    ] == [
        (c.method, c.steps, c.measured_error, c.work_per_simulated_second) for c in plain.candidates
    ]
    fast = min(timed.candidates, key=lambda c: c.seconds_per_simulated_second)
    assert rates[fast.method] == 1.0  # the injected clock is what is reported


def test_work_is_the_model_cost_of_the_counted_operations():
    result = tradeoff((-4.0, -0.4), methods=["rk4", "trapezoidal"], tol=1e-3, **FAST)
    for c in result.candidates:
        cls = integrators.METHODS[c.method]
        # unit weights on the 2x2 system: evaluations + solves (+ one factorization and
        # one assembly per run, amortized, for an implicit method)
        once = 2.0 / c.steps if cls.linear_solves else 0.0
        assert c.work_per_simulated_second == pytest.approx(
            (cls.force_evaluations + cls.linear_solves + once) / c.dt
        )
        # counted on the run: the 2x2 problem's accelerations and solves
        assert c.verified and c.counts["force_evaluations"] >= cls.force_evaluations * 0.99
        assert c.counts["solves"] == pytest.approx(cls.linear_solves, abs=1.0 / c.steps + 1e-12)


def test_the_least_work_never_picks_an_unstable_or_failing_candidate():
    """Direct: the least-work candidate is unstable, failed or misses tol -- not chosen."""
    from dampstab.workprecision import _recommend

    def cand(method, dt, error, *, stable=True, evaluations=1, solves=0, status="ok"):
        return Candidate(
            method=method,
            dt=dt,
            predicted_error=error,
            measured_error=error,
            seconds_per_simulated_second=1.0,
            force_evaluations=evaluations,
            linear_solves=solves,
            stable=stable,
            steps=round(1 / dt),
            max_stable_step=math.inf,
            status=status,
        )

    pool = [
        cand("newmark_linear", 0.01, 5e-5, solves=1),  # 200 per s
        cand("rk4", 0.1, 2e-5, evaluations=4),  # 40 per s: chosen
        cand("forward_euler", 0.5, 1e-6, stable=False),  # least work, unstable
        cand("heun", 0.5, 3e-4, evaluations=2),  # misses tol
        cand(
            "trapezoidal", 0.5, 1e-5, solves=1, status="failed: Newton did not converge at step 3"
        ),  # failed
    ]
    best, reason, margin = _recommend(pool, 1e-4)
    assert best is pool[1] and margin == pytest.approx(5.0)
    assert "unstable candidate(s) excluded" in reason
    assert "not a clock" in reason


def test_pareto_front_is_sorted_and_non_dominated():
    result = tradeoff((-4.0, -0.4), methods=RECOMMENDATION_METHODS, tol=1e-4, **FAST)
    front = result.pareto
    assert front == pareto_front(result.candidates)
    costs = [c.work_per_simulated_second for c in front]
    errors = [c.measured_error for c in front]
    assert costs == sorted(costs)
    assert all(e1 > e2 for e1, e2 in zip(errors, errors[1:], strict=False))
    for c in result.candidates:
        if c in front or not c.stable:
            continue
        assert any(
            f.work_per_simulated_second <= c.work_per_simulated_second
            and f.measured_error <= c.measured_error
            for f in front
        )


# ---------------------------------------------------------------------------
# results and cost metadata


def test_result_structure_and_metadata():
    progress_calls = []

    def progress(tasks):
        progress_calls.append(len(tasks))
        return tasks

    result = tradeoff(
        LinearSystem(-1.0, -0.1), methods=list(METHODS[:2]), tol=1e-2, progress=progress, **FAST
    )
    assert isinstance(result, TradeoffResult)
    assert progress_calls == [len(result.candidates)]
    assert result.kind == "linear" and result.reference == "exact propagator"
    assert (result.x0, result.v0) == (1.0, 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.tol = 1.0  # type: ignore[misc]
    for c in result.candidates:
        assert isinstance(c, Candidate)
        cls = integrators.METHODS[c.method]
        assert c.force_evaluations == cls.force_evaluations
        assert c.linear_solves == cls.linear_solves
        assert c.seconds_per_simulated_second > 0
        assert c.steps * c.dt == pytest.approx(result.duration)
        assert set(c.as_dict()) >= {
            "method",
            "dt",
            "predicted_error",
            "measured_error",
            "seconds_per_simulated_second",
            "force_evaluations",
            "verified",
            "work_per_simulated_second",
            "counts",
            "status",
        }
        assert c.verified and c.status == "ok"
    by_method = result.by_method()
    assert list(by_method) == list(METHODS[:2])
    for rows in by_method.values():
        dts = [c.dt for c in rows]
        assert dts == sorted(dts, reverse=True)


def test_method_parameters_are_passed_to_the_integrator():
    with_params = [name for name in METHODS if dataclasses.fields(integrators.get(name))]
    if not with_params:
        pytest.skip("no integrator has parameters")
    name = with_params[0]
    defaults = {
        f.name: getattr(integrators.get(name), f.name)
        for f in dataclasses.fields(integrators.get(name))
    }
    result = tradeoff((-1.0, -0.1), methods={name: defaults}, tol=1e-2, **FAST)
    assert all(dict(c.params) == defaults for c in result.candidates)


# ---------------------------------------------------------------------------
# scenes


def anchored_scene(gravity: bool = True):
    """Three particles on anchor springs (2-D, modal damping), optionally under gravity."""
    from dampstab.particles import AnchorSprings, Gravity, Scene

    k = np.array([1.0, 4.0, 9.0])
    c = np.array([0.05, 0.2, 0.3])
    masses = np.array([1.0, 2.0, 1.0])
    positions = np.array([[0.3, 0.0], [0.0, -0.2], [0.1, 0.1]])
    velocities = np.array([[0.0, 0.5], [0.2, 0.0], [0.0, 0.0]])
    terms = [AnchorSprings([0, 1, 2], [0.0, 0.0], k=k, c=c)]
    if gravity:
        terms.append(Gravity(np.array([0.0, -1.0])))
    scene = Scene(positions, masses, terms, velocities=velocities)
    return scene, k, c, masses


def anchored_exact(scene, k, c, masses, g, t):
    """Exact positions (frames, n, d) of independent anchored oscillators, by expm."""
    out = np.empty((t.size,) + scene.positions.shape)
    dt = float(t[1] - t[0])
    assert np.allclose(t, dt * np.arange(t.size))
    for i in range(scene.n_particles):
        for d in range(scene.dimension):
            equilibrium = g[d] * masses[i] / k[i]
            out[:, i, d] = equilibrium + exact_positions(
                -k[i] / masses[i],
                -c[i] / masses[i],
                scene.positions[i, d] - equilibrium,
                scene.velocities[i, d],
                dt,
                t.size - 1,
            )
    return out


def scene_metric(x, exact, x0):
    error = np.linalg.norm(x - exact, axis=-1).max()
    scale = np.linalg.norm(exact - x0, axis=-1).max()
    return float(error / scale)


#: the two most accurate explicit methods (fast on scenes: no sparse solves)
SCENE_METHODS = tuple(sorted(EXPLICIT, key=lambda n: -integrators.get(n).order)[:2])


@pytest.mark.parametrize("gravity", [False, True])
def test_scene_prediction_measurement_and_recommendation(gravity):
    from dampstab.particles import simulate

    scene, k, c, masses = anchored_scene(gravity)
    g = np.array([0.0, -1.0]) if gravity else np.zeros(2)
    tol, duration = 1e-3, 8.0
    result = tradeoff(
        scene, methods=list(SCENE_METHODS), tol=tol, duration=duration, repeats=1, max_steps=1024
    )
    assert result.kind == "scene" and result.system is None
    assert result.reference_error <= 0.01 * tol
    np.testing.assert_allclose(
        np.sort(-result.mode_a_x), np.sort(np.repeat(k / masses, 2)), rtol=1e-12
    )
    # an affine scene with modal damping: the modal prediction is exact, so it matches
    # the measurement up to the reference's own error
    assert result.prediction == "modal"
    verified = [cand for cand in result.candidates if cand.verified]
    assert result.recommended in verified
    for cand in result.candidates:
        if not cand.verified:
            assert math.isnan(cand.measured_error) and cand.status.startswith("not run")
            continue
        assert cand.measured_error == pytest.approx(
            cand.predicted_error, rel=1e-4, abs=3 * result.reference_error + 1e-12
        )
    rec = result.recommended
    assert rec is not None, result.reason
    assert rec.stable and rec.measured_error <= tol
    assert rec.dt < scene.stable_step(rec.method, **rec.params)
    # independent re-run with simulate() against the closed form
    trajectory = simulate(scene, rec.method, rec.dt, duration, params=dict(rec.params))
    exact = anchored_exact(scene, k, c, masses, g, trajectory.t)
    independent = scene_metric(trajectory.x, exact, scene.positions)
    assert independent <= tol * (1 + 0.05)


def test_nonlinear_scene_reference_is_converged():
    from dampstab.particles import chain

    base = chain(3, k=4.0, c=0.1, mass=1.0, dimension=2)
    x = np.array(base.positions)
    x[1:-1] += [[0.05, 0.02], [-0.03, 0.04], [0.02, -0.01]]
    scene = base.replace(positions=x)
    result = tradeoff(
        scene, methods=[SCENE_METHODS[0]], tol=1e-2, duration=3.0, repeats=1, max_steps=256
    )
    assert result.reference_error <= 1e-4
    assert result.candidates
    assert any(c.measured_error <= 1e-2 for c in result.candidates)


# ---------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("tol", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_tolerance(tol):
    with pytest.raises(InvalidParameterError, match="tol"):
        tradeoff((-1.0, 0.0), tol=tol, **FAST)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(methods=[]), "methods"),
        (dict(steps=[0.1, -0.1]), "steps"),
        (dict(steps={"no_such_method": [0.1]}), "steps"),
        (dict(duration=0.0), "duration"),
        (dict(repeats=0), "repeats"),
        (dict(max_steps=0), "max_steps"),
        (dict(x0=0.0, v0=0.0), "x0 and v0"),
        (dict(x0=float("nan")), "x0"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        tradeoff((-1.0, 0.0), **{**FAST, **kwargs})


def test_unknown_method_is_an_unknown_method_error():
    with pytest.raises(UnknownMethodError):
        tradeoff((-1.0, 0.0), methods=["nope"], **FAST)


def test_bad_systems_and_scenes(tmp_path):
    with pytest.raises(InvalidParameterError):
        tradeoff((float("inf"), 0.0), **FAST)
    with pytest.raises(InvalidParameterError, match="system_or_scene"):
        tradeoff(42, **FAST)
    bad = tmp_path / "bad.toml"
    bad.write_text("dimension = 2\n[particles]\nmass = -1.0\npositions = [[0, 0]]\n")
    with pytest.raises(SceneError, match="bad.toml"):
        tradeoff(bad, **FAST)
    scene, *_ = anchored_scene()
    with pytest.raises(InvalidParameterError, match="x0 and v0"):
        tradeoff(scene, x0=1.0, **FAST)


# ---------------------------------------------------------------------------
# more scenes: rigid modes, non-modal damping, a nonlinear reference checked independently


def test_free_floating_scene_rigid_modes_do_not_forbid_every_step():
    """Two free particles on one spring: the translation mode is free (a drift every
    consistent method reproduces); it must not make every step count as unstable."""
    from dampstab.particles import Scene, Springs

    x = np.array([[0.0], [1.0]])
    springs = Springs.at_rest(x, [[0, 1]], k=4.0, c=0.1)
    scene = Scene(x + [[0.0], [0.1]], 1.0, [springs], velocities=[[0.2], [0.2]])
    result = tradeoff(
        scene, methods=[SCENE_METHODS[0]], tol=1e-3, duration=5.0, repeats=1, max_steps=512
    )
    assert result.candidates
    assert 0 < result.candidates[0].max_stable_step < math.inf
    assert result.recommended is not None, result.reason
    assert result.recommended.measured_error <= 1e-3


def test_non_modal_damping_is_predicted_by_the_whole_system_and_measured():
    from dampstab.particles import chain

    # springs damp relative motion, the drag damps absolute motion: C̃ does not commute with K̃
    base = chain(3, k=4.0, c=0.3, mass=1.0, drag=0.0)
    from dampstab.particles import AnchorSprings

    x = np.array(base.positions)
    x[1:-1, 0] += [0.05, -0.03, 0.02]
    anchors = AnchorSprings([1], [x[1, 0]], k=0.0, c=0.5, name="dashpot")
    scene = base.replace(positions=x, force_terms=base.force_terms + (anchors,))
    result = tradeoff(
        scene, methods=[SCENE_METHODS[0]], tol=1e-2, duration=4.0, repeats=1, max_steps=256
    )
    # the whole system's G against expm: no classical-damping approximation any more
    assert result.prediction == "whole system"
    assert not any("not modal" in note for note in result.notes)
    verified = [c for c in result.candidates if c.verified]
    assert verified and all(math.isfinite(c.measured_error) for c in verified)
    for c in verified:
        if c.measured_error > 1e-6:
            assert 0.2 < c.predicted_error / c.measured_error < 5.0


def test_nonlinear_scene_measured_error_against_an_independent_fine_run():
    from dampstab.particles import chain, simulate

    base = chain(3, k=4.0, c=0.1, mass=1.0, dimension=2)
    x = np.array(base.positions)
    x[1:-1] += [[0.15, 0.1], [-0.1, 0.12], [0.05, -0.1]]  # large: geometrically nonlinear
    scene = base.replace(positions=x)
    duration, method = 3.0, SCENE_METHODS[0]
    result = tradeoff(
        scene, methods=[method], steps=[0.1, 0.05], duration=duration, repeats=1, tol=1e-3
    )
    assert result.reference_error <= 1e-5
    # an independent reference: simulate() with rk4-or-best at 1/64 of the finest step
    fine = simulate(
        scene, SCENE_METHODS[0], result.candidates[-1].dt / 64, duration, record_every=1
    )
    # the denominator: the largest displacement over [0, T], here at every fine step
    scale = np.linalg.norm(fine.x - scene.positions, axis=-1).max()
    for c in result.candidates:
        run = simulate(scene, c.method, c.dt, duration, params=dict(c.params))
        stride = round(c.dt / fine.dt)
        reference = fine.x[::stride]
        assert reference.shape == run.x.shape
        independent = np.linalg.norm(run.x - reference, axis=-1).max() / scale
        # the extrapolated reference is within its (conservative) error estimate
        assert c.measured_error == pytest.approx(independent, rel=1e-4, abs=result.reference_error)


# ---------------------------------------------------------------------------
# property: agreement for random well-posed systems and methods


@settings(max_examples=25, deadline=None)
@given(
    method=st.sampled_from(METHODS),
    omega=st.floats(1e-3, 1e3),
    zeta=st.floats(0.0, 20.0),
    omega_h=st.floats(0.01, 3.0),
    v0=st.floats(-2.0, 2.0),
)
def test_prediction_equals_measurement_for_random_systems(method, omega, zeta, omega_h, v0):
    a_x, a_v = -(omega**2), -2.0 * zeta * omega
    dt = omega_h / omega
    result = tradeoff(
        (a_x, a_v), methods=[method], steps=[dt], duration=40 * dt, x0=1.0, v0=v0 * omega, repeats=1
    )
    (c,) = result.candidates
    if math.isfinite(c.measured_error) and c.measured_error < 1e12:
        assert c.measured_error == pytest.approx(c.predicted_error, rel=1e-6, abs=1e-10)
    if c.stable:
        assert c.dt < max_stable_step(method, a_x, a_v)


def test_mode_errors_name_the_limiting_mode_and_bound_the_total():
    scene, k, c, masses = anchored_scene(gravity=False)
    result = tradeoff(scene, methods=[SCENE_METHODS[0]], steps=[0.2, 0.1], duration=6.0, repeats=1)
    assert result.mode_errors.shape == (len(result.candidates), result.mode_a_x.size)
    for cand, row in zip(result.candidates, result.mode_errors, strict=True):
        assert np.all(row >= 0)
        assert cand.predicted_error <= row.sum() * (1 + 1e-12)
        # independent: the stiffest oscillator's own error dominates an explicit method's
        assert np.argmax(row) in np.flatnonzero(-result.mode_a_x == np.max(-result.mode_a_x))
    linear = tradeoff(
        (-4.0, -0.4), methods=[SCENE_METHODS[0]], steps=[0.2], duration=3.0, repeats=1
    )
    assert linear.mode_errors[0, 0] == linear.candidates[0].predicted_error


def test_max_runs_lists_what_was_not_run_and_no_default_budget_drops_anything():
    full = tradeoff((-4.0, -0.4), methods=["rk4"], tol=1e-4, **FAST)
    assert all(c.verified for c in full.candidates)
    cut = tradeoff((-4.0, -0.4), methods=["rk4"], tol=1e-4, max_runs=2, **FAST)
    assert [c.steps for c in cut.candidates] == [c.steps for c in full.candidates]
    ran = [c for c in cut.candidates if c.verified]
    assert len(ran) == 2
    for c in cut.candidates:
        if not c.verified:
            assert c.status == "not run: max_runs = 2 reached" and math.isnan(c.measured_error)
    assert any("not run" in note and "max_runs = 2" in note for note in cut.notes)
    with pytest.raises(InvalidParameterError, match="time_budget"):
        tradeoff((-4.0, -0.4), methods=["rk4"], time_budget=0.0, **FAST)
    with pytest.raises(InvalidParameterError, match="max_runs"):
        tradeoff((-4.0, -0.4), methods=["rk4"], max_runs=0, **FAST)
