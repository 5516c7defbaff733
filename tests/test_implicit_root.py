"""Implicit steps stay on the right root (issue 17).

A fixed-fixed 1-D chain of 8 masses (k = 4, m = 1, rest length 1) displaced by at most
0.05: at 6x its explicit limit 2/omega_max, Newton started at the explicit prediction
converged to a root with reversed springs and 600 times the energy. In 1-D a spring's
force ``k (|d| - L) sign(d)`` is exactly affine while ``d > 0``, so along the true steps
(every spring stays longer than 0.89 here) the scene *is* the linear system
``M q'' = -K (q - q_rest)`` -- yet it is not declared linear, and the steps go through
Newton: the 1e-6 comparison below against the linear recurrences, written out here as
numpy matrices, tests exactly the non-linear path that failed.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from dampstab import integrators
from dampstab._validation import InvalidParameterError
from dampstab.integrators import METHODS, LinearOscillator, RejectedRootError, get, solve_stage
from dampstab.particles import Scene, SimulationDiverged, Springs, simulate

N, K, MASS, REST = 8, 4.0, 1.0, 1.0
FACTORS = (6, 20, 100)
STEPS = 5


def _stiffness() -> np.ndarray:
    """K of the fixed-fixed chain over the free masses: tridiagonal (2k, -k)."""
    return K * (2.0 * np.eye(N) - np.eye(N, k=1) - np.eye(N, k=-1))


def _explicit_limit() -> float:
    omega_max = math.sqrt(np.linalg.eigvalsh(_stiffness() / MASS).max())
    return 2.0 / omega_max


def _displacements(seed: int = 17) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.05, 0.05, N), rng.uniform(-0.02, 0.02, N)


def _chain_1d(e0: np.ndarray, v0: np.ndarray, *, rest_length: float = REST) -> Scene:
    x = np.arange(N + 2, dtype=float)[:, None]
    x[1:-1, 0] += e0
    v = np.zeros_like(x)
    v[1:-1, 0] = v0
    pairs = [[i, i + 1] for i in range(N + 1)]
    springs = Springs(pairs, k=K, rest_length=rest_length)
    return Scene(x, MASS, (springs,), velocities=v, fixed=[0, N + 1])


# ---------------------------------------------------------------- the linear recurrences
#
# For M e'' = -K e (e = q - q_rest), with A = -M⁻¹K, each method's update written out
# from its defining formulas (not from dampstab).


def _solve(matrix, rhs):
    return np.linalg.solve(matrix, rhs)


def _backward_euler(A, h, e, v, steps):
    eye = np.eye(len(e))
    out = []
    for _ in range(steps):
        v = _solve(eye - h * h * A, v + h * A @ e)  # v₁ = v + h A e₁, e₁ = e + h v₁
        e = e + h * v
        out.append((e, v))
    return out


def _newmark(beta, gamma):
    def recurrence(A, h, e, v, steps):
        eye = np.eye(len(e))
        out = []
        for _ in range(steps):
            a = A @ e
            predictor = e + h * v + h * h * (0.5 - beta) * a
            a1 = _solve(eye - beta * h * h * A, A @ predictor)  # a₁ = A e₁
            e, v = predictor + beta * h * h * a1, v + h * ((1 - gamma) * a + gamma * a1)
            out.append((e, v))
        return out

    return recurrence


def _implicit_midpoint(A, h, e, v, steps):
    n = len(e)
    eye = np.eye(n)
    # [e_m, v_m] with e_m = e + h/2 v_m, v_m = v + h/2 A e_m; then e₁ = 2e_m − e, v₁ = 2v_m − v
    block = np.block([[eye, -h / 2 * eye], [-h / 2 * A, eye]])
    out = []
    for _ in range(steps):
        mid = _solve(block, np.concatenate([e, v]))
        e, v = 2 * mid[:n] - e, 2 * mid[n:] - v
        out.append((e, v))
    return out


def _generalized_alpha(alpha_m, alpha_f, beta, gamma):
    """Chung and Hulbert (1993): (1 − α_m) a₁ + α_m a = A((1 − α_f) e₁ + α_f e), Newmark's
    update, the state (e, v, a) started with the consistent a = A e (HHT: α_m = 0)."""

    def recurrence(A, h, e, v, steps):
        eye = np.eye(len(e))
        a = A @ e
        out = []
        for _ in range(steps):
            predictor = e + h * v + h * h * (0.5 - beta) * a
            matrix = (1 - alpha_m) * eye - (1 - alpha_f) * beta * h * h * A
            rhs = -alpha_m * a + A @ ((1 - alpha_f) * predictor + alpha_f * e)
            a1 = _solve(matrix, rhs)
            e, v, a = predictor + beta * h * h * a1, v + h * ((1 - gamma) * a + gamma * a1), a1
            out.append((e, v))
        return out

    return recurrence


def _hht(alpha):
    return _generalized_alpha(0.0, -alpha, (1 - alpha) ** 2 / 4, (1 - 2 * alpha) / 2)


def _generalized_alpha_rho(rho):
    alpha_m, alpha_f = (2 * rho - 1) / (rho + 1), rho / (rho + 1)
    return _generalized_alpha(
        alpha_m, alpha_f, (1 - alpha_m + alpha_f) ** 2 / 4, 0.5 - alpha_m + alpha_f
    )


def _bdf2(A, h, e, v, steps):
    """y₁ − 4/3 y₀ + 1/3 y₋₁ = 2/3 h f(y₁); the ghost history of the documented starter
    (x₋₁ = x₀ − h v₁ᴮᴱ, v₋₁ = v₀ − h a₁ᴮᴱ from one backward-Euler step) makes the first step
    that backward-Euler step."""
    eye = np.eye(len(e))
    ((e_be, v_be),) = _backward_euler(A, h, e, v, 1)
    e_old, v_old = e - h * v_be, v - h * (A @ e_be)
    c = 2 * h / 3
    out = []
    for _ in range(steps):
        e_hist, v_hist = (4 * e - e_old) / 3, (4 * v - v_old) / 3
        # v₁ = v_hist + c A e₁, e₁ = e_hist + c v₁
        v1 = _solve(eye - c * c * A, v_hist + c * A @ e_hist)
        e_old, v_old = e, v
        e, v = e_hist + c * v1, v1
        out.append((e, v))
    return out


REFERENCES = {
    "backward_euler": _backward_euler,
    "trapezoidal": _newmark(0.25, 0.5),
    "newmark": _newmark(0.25, 0.5),
    "newmark_linear": _newmark(1.0 / 6.0, 0.5),
    "implicit_midpoint": _implicit_midpoint,
    "hht": _hht(-0.1),
    "generalized_alpha": _generalized_alpha_rho(0.8),
    "bdf2": _bdf2,
}


def _solves_position_implicitly(name: str) -> bool:
    """Whether the method's step (or start) solves a stage with a non-zero ``cx``."""
    calls = []
    original = integrators.solve_stage

    def recording(problem, x_pred, v_pred, cx, cv, **kwargs):
        calls.append(cx)
        return original(problem, x_pred, v_pred, cx, cv, **kwargs)

    it = get(name)
    problem = LinearOscillator(-1.0, -0.1)
    integrators.solve_stage = recording
    try:
        state = it.start(problem, np.array([1.0]), np.array([0.5]), 0.1)
        it.step(problem, state, 0.1)
    finally:
        integrators.solve_stage = original
    return any(not (isinstance(c, (int, float)) and c == 0) for c in calls)


IMPLICIT = sorted(
    name for name in METHODS if get(name).implicit or _solves_position_implicitly(name)
)


#: the methods stable at every step on the undamped chain (newmark_linear is not)
UNCONDITIONAL = sorted(
    name
    for name in IMPLICIT
    if np.isinf(get(name).closed_form_max_stable_step(np.array(-1.0), np.array(0.0)))
)


def test_every_position_implicit_method_has_a_reference():
    assert set(IMPLICIT) == set(REFERENCES), "add the method's linear recurrence to REFERENCES"


def _free(values: np.ndarray) -> np.ndarray:
    return values[:, 1:-1, 0]


@pytest.mark.parametrize("factor", FACTORS)
@pytest.mark.parametrize("name", IMPLICIT)
def test_chain_steps_follow_the_linear_recurrence(name, factor):
    e0, v0 = _displacements()
    h = factor * _explicit_limit()
    A = -_stiffness() / MASS
    reference = REFERENCES[name](A, h, e0, v0, STEPS)
    e_ref = np.array([e0] + [e for e, _ in reference])
    v_ref = np.array([v0] + [v for _, v in reference])
    rest = np.arange(1, N + 1, dtype=float)
    # the premise: along the true steps every spring stays far from reversing (so the 1-D
    # spring force is exactly affine there, and the recurrence is the exact answer) -- for
    # the conditionally stable newmark_linear (ωh < 2√3) only over its first step, after
    # which its unstable recurrence itself reverses springs
    lengths = np.diff(
        np.concatenate(
            [np.zeros((STEPS + 1, 1)), e_ref + rest, np.full((STEPS + 1, 1), N + 1.0)], axis=1
        ),
        axis=1,
    )
    steps = STEPS if name in UNCONDITIONAL else 1
    assert lengths[: steps + 1].min() > 0.85
    e_ref, v_ref = e_ref[: steps + 1], v_ref[: steps + 1]
    for scene in (_chain_1d(e0, v0), _chain_1d(e0, v0, rest_length=0.0)):  # Newton, linear
        trajectory = simulate(scene, name, h, steps * h, max_energy_growth=None)
        assert trajectory.steps == steps and not trajectory.diverged
        e_scale, v_scale = np.abs(e_ref).max(), np.abs(v_ref).max()
        np.testing.assert_allclose(_free(trajectory.x) - rest, e_ref, rtol=0, atol=1e-6 * e_scale)
        np.testing.assert_allclose(_free(trajectory.v), v_ref, rtol=0, atol=1e-6 * v_scale)


@pytest.mark.parametrize("factor", FACTORS)
@pytest.mark.parametrize("name", ["backward_euler", "bdf2"])
def test_dissipative_steps_do_not_gain_energy_on_the_chain(name, factor):
    # the symptom: 0.0229 -> 14.87 in one backward-Euler step
    e0, v0 = _displacements()
    trajectory = simulate(
        _chain_1d(e0, v0), name, factor * _explicit_limit(), 20 * factor * _explicit_limit()
    )
    energy = trajectory.energy
    assert np.all(np.diff(energy) <= 1e-12 * energy[0]) if name == "backward_euler" else True
    assert energy.max() <= energy[0] * (1 + 1e-9)


# ---------------------------------------------------------------- the 2-D chain


def _chain_2d(seed: int = 5) -> Scene:
    rng = np.random.default_rng(seed)
    x = np.zeros((N + 2, 2))
    x[:, 0] = np.arange(N + 2, dtype=float)
    x[1:-1, 0] += rng.uniform(-0.05, 0.05, N)
    x[1:-1, 1] += rng.uniform(-0.05, 0.05, N)  # small transverse offsets
    pairs = [[i, i + 1] for i in range(N + 1)]
    return Scene(x, MASS, (Springs(pairs, k=K, rest_length=REST),), fixed=[0, N + 1])


def _orientation_and_lengths(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each spring's direction against its first one, and its length, over the frames."""
    d = np.diff(x, axis=1)
    return np.einsum("fsk,sk->fs", d, d[0]), np.linalg.norm(d, axis=2)


#: (factor, seed) of the 2-D chains every unconditionally stable method must complete: the
#: seeds where, without the continuation, the trapezoidal rule and Newmark stalled at 6x (0)
#: and the Newton root of backward Euler and BDF2 lay too far from the linearized step at
#: 20x (1); at 100x some seeds still end in a (reported) rejected root
CHAINS_2D = (
    [(6, seed) for seed in (0, 1, 3, 5)] + [(20, seed) for seed in (0, 1, 3, 5)] + [(100, 5)]
)


@functools.cache
def _run_2d_chain(name: str, factor: int, seed: int):
    """``simulate`` of the 2-D chain over STEPS steps of ``factor`` x the explicit limit; the
    two tests below read it (the trajectory is never modified)."""
    h = factor * _explicit_limit()
    return simulate(_chain_2d(seed), name, h, STEPS * h, raise_on_divergence=False)


@pytest.mark.parametrize(("factor", "seed"), CHAINS_2D)
@pytest.mark.parametrize("name", IMPLICIT)
def test_2d_chain_keeps_its_springs(name, factor, seed):
    """Every unconditionally stable method completes the 2-D chain at 6x and 20x.

    The transverse motion of a chain at its rest length has no linear stiffness: the stage
    equations are strongly non-linear there, and the globalized Newton iteration from the
    linearized step stalls on some steps of the trapezoidal rule, Newmark, the midpoint rule
    and the alpha methods; the continuation of ``solve_stage`` follows the stage from the
    starting state instead. No spring reverses, the lengths stay bounded, the dissipative
    methods do not gain energy and the others only boundedly. The conditionally stable
    newmark_linear (beyond its limit here) may report a divergence, which must say so."""
    h = factor * _explicit_limit()
    trajectory = _run_2d_chain(name, factor, seed)
    orientation, lengths = _orientation_and_lengths(trajectory.x)
    assert orientation.min() > 0
    energy = trajectory.energy
    if name in UNCONDITIONAL:  # (newmark_linear's unstable steps stretch the springs)
        assert 0.5 < lengths.min() and lengths.max() < 1.5
        assert not trajectory.diverged, trajectory.divergence
        assert trajectory.steps == STEPS
        # a linearly stable step cannot multiply the energy: an order of magnitude is the
        # overshoot of the α methods' first steps at 100x (9x on the 1-D chain's recurrence)
        assert energy.max() <= 20 * energy[0]
    elif trajectory.diverged:
        message = trajectory.divergence
        step = trajectory.steps + 1
        assert f"at step {step} " in message and f"t = {step * h:.6g}" in message
        assert "implicit step" in message
    if name in ("backward_euler", "bdf2"):
        assert energy.max() <= energy[0] * (1 + 1e-9)
    if name == "backward_euler":
        assert np.all(np.diff(energy) <= 1e-12 * energy[0])


def _scene_acceleration(scene: Scene, problem):
    """``a(q, u)`` over the free coordinates from ``scene.forces`` (not the problem's)."""

    def acceleration(q, u):
        forces = scene.forces(problem.positions(q), problem.velocities(u))
        return forces.reshape(-1)[problem.free_dofs] / problem.mass

    return acceleration


def _relative(*terms: np.ndarray) -> float:
    """|Σ terms| relative to Σ |terms| (max norms): an equation's relative residual."""
    scale = sum(np.abs(t).max() for t in terms)
    return float(np.abs(sum(terms)).max() / scale) if scale else 0.0


def _step_residuals(name, integrator, f, h, before, after) -> list[float]:
    """The relative residuals of the method's defining equations over one step, written out
    from the method's formulas with the forces ``f``."""
    if name == "backward_euler":
        (q0, u0), (q1, u1) = before, after
        return [_relative(q1, -q0, -h * u1), _relative(u1, -u0, -h * f(q1, u1))]
    if name in ("trapezoidal", "newmark", "newmark_linear"):
        (q0, u0), (q1, u1) = before, after
        beta, gamma = integrator.beta, integrator.gamma
        f0, f1 = f(q0, u0), f(q1, u1)
        return [
            _relative(q1, -q0, -h * u0, -h * h * (0.5 - beta) * f0, -h * h * beta * f1),
            _relative(u1, -u0, -h * (1 - gamma) * f0, -h * gamma * f1),
        ]
    if name == "implicit_midpoint":
        (q0, u0), (q1, u1) = before, after
        qm, um = (q0 + q1) / 2, (u0 + u1) / 2
        return [_relative(q1, -q0, -h * um), _relative(u1, -u0, -h * f(qm, um))]
    if name in ("hht", "generalized_alpha"):
        (q0, u0, a0), (q1, u1, a1) = before, after
        beta, gamma = integrator.beta, integrator.gamma
        am, af = integrator.alpha_m, integrator.alpha_f
        return [
            _relative(q1, -q0, -h * u0, -h * h * (0.5 - beta) * a0, -h * h * beta * a1),
            _relative(u1, -u0, -h * (1 - gamma) * a0, -h * gamma * a1),
            _relative((1 - am) * a1, am * a0, -f((1 - af) * q1 + af * q0, (1 - af) * u1 + af * u0)),
        ]
    if name == "bdf2":
        (q0, u0, q_old, u_old), (q1, u1, _, _) = before, after
        c = 2 * h / 3
        return [
            _relative(q1, -4 * q0 / 3, q_old / 3, -c * u1),
            _relative(u1, -4 * u0 / 3, u_old / 3, -c * f(q1, u1)),
        ]
    raise AssertionError(f"no step equations written out for {name}")


@pytest.mark.parametrize(("factor", "seed"), [case for case in CHAINS_2D if case[0] < 100])
@pytest.mark.parametrize("name", UNCONDITIONAL)
def test_2d_chain_steps_solve_their_step_equations(name, factor, seed):
    """Each accepted step is a root of the method's own equations (relative residual below
    1e-9, forces from ``scene.forces``) and reverses no spring; the steps are simulate's."""
    scene = _chain_2d(seed)
    problem = scene.problem()
    integrator = get(name)
    h = factor * _explicit_limit()
    f = _scene_acceleration(scene, problem)
    q, u = problem.initial_state()
    state = integrator.start(problem, q, u, h)
    positions = [problem.positions(q)]
    for _ in range(STEPS):
        after = integrator.step(problem, state, h)
        residuals = _step_residuals(name, integrator, f, h, state, after)
        assert max(residuals) <= 1e-9, residuals
        state = after
        positions.append(problem.positions(integrator.unpack(state)[0]))
    orientation, _ = _orientation_and_lengths(np.array(positions))
    assert orientation.min() > 0
    trajectory = _run_2d_chain(name, factor, seed)
    assert not trajectory.diverged, trajectory.divergence
    np.testing.assert_allclose(trajectory.x[-1], positions[-1], rtol=0, atol=1e-12)


# ---------------------------------------------------------------- hopeless steps


def _colliding_chain() -> Scene:
    """Two neighbours flying at each other: the linearized step at h = 1 passes them through."""
    x = np.arange(N + 2, dtype=float)[:, None]
    v = np.zeros_like(x)
    v[4, 0], v[5, 0] = 3.0, -3.0
    pairs = [[i, i + 1] for i in range(N + 1)]
    return Scene(x, MASS, (Springs(pairs, k=K, rest_length=REST),), velocities=v, fixed=[0, N + 1])


@pytest.mark.parametrize("name", ["trapezoidal", "implicit_midpoint", "hht", "generalized_alpha"])
def test_a_hopeless_step_is_a_divergence_naming_step_time_and_cause(name):
    with pytest.raises(SimulationDiverged) as caught:
        simulate(_colliding_chain(), name, 1.0, 3.0)
    error = caught.value
    assert error.step == 1 and error.time == 1.0
    assert error.trajectory.diverged and error.trajectory.steps == 0
    message = str(error)
    assert message.startswith(f"simulation diverged at step 1 (t = 1) with {name}")
    assert "no acceptable root" in message
    assert "spring 4 of 'springs' (particles 4, 5" in message and "points against" in message
    assert message == error.trajectory.divergence


def test_the_old_start_finds_the_reversed_root_and_the_scene_rejects_it():
    """Newton from ``a(x_pred, v_pred)`` (no ``linearize_at``) converges to the root with
    reversed springs at 6x the explicit limit; the scene's ``stage_rejection`` names it."""
    e0, v0 = _displacements(seed=0)  # (one of the starts from which the old one goes wrong)
    problem = _chain_1d(e0, v0).problem()
    q, u = problem.initial_state()
    h = 6 * _explicit_limit()
    x_pred = q + h * u
    y_old = solve_stage(problem, x_pred, u, h * h, h)
    y_new = solve_stage(problem, x_pred, u, h * h, h, linearize_at=(q, u))
    A = -_stiffness() / MASS
    ((e1, _),) = _backward_euler(A, h, e0, v0, 1)
    rest = np.arange(1, N + 1, dtype=float)
    np.testing.assert_allclose(x_pred + h * h * y_new - rest, e1, rtol=0, atol=1e-12)
    old_lengths = np.diff(np.concatenate([[0.0], x_pred + h * h * y_old, [N + 1.0]]))
    assert old_lengths.min() < 0  # the issue: a root with a reversed spring
    reason = problem.stage_rejection(
        (q, u), (x_pred + h * h * y_new, u + h * y_new), (x_pred + h * h * y_old, u + h * y_old)
    )
    assert reason is not None and "points against its direction" in reason
    assert (
        problem.stage_rejection(
            (q, u), (x_pred + h * h * y_new, u + h * y_new), (x_pred + h * h * y_new, u + h * y_new)
        )
        is None
    )


class _TwoBranch:
    """``a(x) = −x − 2 sign(x)`` (a 1-D spring of rest length 2 about 0), with a hook that
    rejects roots on the other side of 0, like a reversed spring."""

    linear = False

    def acceleration(self, x, v):
        return -x - 2.0 * np.sign(x)

    def solve(self, x, v, cx, cv, rhs):
        return rhs / (1 + cx)

    def stage_rejection(self, start, linearized, root):
        return "crossed zero" if np.any(np.sign(root[0]) != np.sign(start[0])) else None


def test_a_root_the_problem_rejects_raises_rejected_root_error():
    problem = _TwoBranch()
    x0, v0 = np.array([1.0]), np.array([-30.0])
    h = 1.0
    # the linearized step (slope −1 about x₀ = 1) lands at x < 0: the only roots there
    # reverse the sign
    with pytest.raises(RejectedRootError, match="crossed zero") as caught:
        solve_stage(problem, x0 + h * v0, v0, h * h, h, linearize_at=(x0, v0))
    assert isinstance(caught.value, integrators.NewtonConvergenceError)


def test_the_difference_start_matches_newton_on_a_problem_without_linearization():
    class Pendulum:
        linear = False

        def acceleration(self, x, v):
            return -np.sin(x) - 0.1 * v

        def solve(self, x, v, cx, cv, rhs):
            return rhs / (1 + cx * np.cos(x) + cv * 0.1)

    x0, v0, h = np.array([1.0]), np.array([0.3]), 0.4
    plain = solve_stage(Pendulum(), x0 + h * v0, v0, h * h, h)
    started = solve_stage(Pendulum(), x0 + h * v0, v0, h * h, h, linearize_at=(x0, v0))
    assert started[0] == pytest.approx(plain[0], rel=1e-12)


# ---------------------------------------------------------------- max_steps


def test_max_steps_refuses_a_long_run_up_front():
    scene = _chain_1d(*_displacements())
    calls = []

    def progress(steps):
        calls.append(steps)
        return steps

    with pytest.raises(InvalidParameterError) as caught:
        simulate(
            scene,
            "backward_euler",
            1e-3,
            1e6,
            max_steps=1000,
            progress=progress,
            record_every=10**9,
        )  # (a recording that fits: refused for its steps only)
    message = str(caught.value)
    assert "1000000000 steps" in message and "max_steps = 1000" in message
    assert calls == []  # refused before anything ran
    # the default cap: 10^7
    with pytest.raises(InvalidParameterError, match=r"10000001 steps .*max_steps = 10000000"):
        simulate(scene, "symplectic_euler", 1.0, 10_000_001.0, record_every=1000)
    assert simulate(scene, "symplectic_euler", 0.1, 1.0, max_steps=10).steps == 10


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10", None])
def test_max_steps_must_be_a_positive_integer(bad):
    with pytest.raises(InvalidParameterError, match="max_steps"):
        simulate(_chain_1d(*_displacements()), "symplectic_euler", 0.1, 1.0, max_steps=bad)
