"""dt="auto": stability-aware adaptive steps of :func:`dampstab.particles.simulate` (issue 22).

The references are independent: dense ``scipy.linalg.eigvalsh`` of the mass-scaled
stiffness, the whole-system amplification matrix of symplectic Euler written out,
and ``scipy.integrate.solve_ivp`` at tight tolerances.
"""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from _forked import run_forked

from dampstab._validation import InvalidParameterError
from dampstab.particles import AnchorSprings, Scene, simulate
from dampstab.particles.forces import Springs
from dampstab.particles.simulate import reanalysis_threshold
from dampstab.sph.force import SPHForce

SAFETY = 0.9


def compressing_line(n: int = 40, mach: float = 1.0, viscosity: float = 0.0) -> Scene:
    """A 1-D SPH line (Tait, γ = 7) thrown inward at ~Mach 1: it stiffens > 4x, then rebounds."""
    x = np.arange(n, dtype=float)[:, None]
    x -= x.mean()
    sound_speed = math.sqrt(7.0)
    sph = SPHForce(h=1.3, rest_density=1.0, stiffness=1.0, viscosity=viscosity)
    return Scene(x, 1.0, [sph], velocities=-mach * sound_speed * x / x.max())


def stiffness_matrix(scene: Scene, x, v) -> np.ndarray:
    """``K̃ = M^{-1/2}(−F_x)M^{-1/2}`` over the free coordinates, dense."""
    free = scene.free_dofs
    f_x, _ = scene.jacobians(x, v)
    d = 1.0 / np.sqrt(scene.mass_vector[free])
    return -f_x.toarray()[np.ix_(free, free)] * d[:, None] * d[None, :]


def omega_max(scene: Scene, x, v) -> float:
    k = stiffness_matrix(scene, x, v)
    return math.sqrt(max(scipy.linalg.eigvalsh(0.5 * (k + k.T))[-1], 0.0))


def test_the_scene_stiffens_more_than_four_times_in_omega_squared():
    scene = compressing_line()
    trajectory = simulate(scene, "symplectic_euler", dt="auto", duration=6.0)
    omegas = [omega_max(scene, x, v) for x, v in zip(trajectory.x, trajectory.v, strict=True)]
    assert omegas[0] == pytest.approx(scene.analyze(methods=[]).omega_max, rel=1e-9)
    assert max(omegas) >= 2.0 * omegas[0]  # ω_max at least doubles: ω² at least 4x


def test_every_step_is_below_the_current_limit_by_the_stated_margin():
    # symplectic Euler, undamped and symmetric: the limit is 2/ω_max (eigvalsh, independent)
    scene = compressing_line()
    trajectory = simulate(scene, "symplectic_euler", dt="auto", duration=6.0, safety=SAFETY)
    assert not trajectory.diverged and trajectory.adaptive
    assert trajectory.steps_dt.shape == (trajectory.steps,)
    assert trajectory.reanalyses > 1  # the step followed the scene
    margin = SAFETY * math.sqrt(1.0 + reanalysis_threshold(SAFETY))
    for n in range(trajectory.steps):
        limit = 2.0 / omega_max(scene, trajectory.x[n], trajectory.v[n])
        final = n == trajectory.steps - 1  # the last step is cut to end at the duration
        assert trajectory.steps_dt[n] <= margin * limit * (1 + 1e-12), n
        if not final:
            assert trajectory.steps_dt[n] >= 0.5 * SAFETY * limit  # not needlessly small
    assert trajectory.duration == 6.0
    assert np.sum(trajectory.steps_dt) == pytest.approx(6.0, rel=1e-12)
    assert trajectory.dt_min < 0.5 * trajectory.dt_max  # the scene's stiffening shows


def test_fixed_step_at_the_initial_stable_step_diverges_and_auto_does_not():
    scene = compressing_line(n=80)
    initial = scene.stable_step("symplectic_euler")
    assert initial == pytest.approx(2.0 / omega_max(scene, scene.positions, scene.velocities))
    options = {"duration": 10.0, "max_energy_growth": 10.0, "raise_on_divergence": False}
    fixed = simulate(scene, "symplectic_euler", dt=initial, **options)
    auto = simulate(scene, "symplectic_euler", dt="auto", **options)
    assert fixed.diverged and "runaway energy" in fixed.divergence
    assert not auto.diverged
    assert np.all(np.abs(auto.energy - auto.energy[0]) < 0.25 * auto.energy[0])


def symplectic_euler_matrix(k_tilde: np.ndarray, c_tilde: np.ndarray, h: float) -> np.ndarray:
    """Whole-system G of symplectic Euler (v first) on ``q'' = −K̃q − C̃q'``, written out."""
    n = k_tilde.shape[0]
    eye = np.eye(n)
    a_x, a_v = -k_tilde, -c_tilde
    return np.block([[eye + h * h * a_x, h * (eye + h * a_v)], [h * a_x, eye + h * a_v]])


def test_damped_scene_steps_keep_the_whole_system_amplification_matrix_stable():
    scene = damped_chain()
    trajectory = simulate(scene, "symplectic_euler", dt="auto", duration=6.0)
    assert not trajectory.diverged
    free = scene.free_dofs
    d = 1.0 / np.sqrt(scene.mass_vector[free])
    checked = 0
    for n in range(trajectory.steps):
        f_x, f_v = scene.jacobians(trajectory.x[n], trajectory.v[n])
        k = -f_x.toarray()[np.ix_(free, free)] * d[:, None] * d[None, :]
        c = -f_v.toarray()[np.ix_(free, free)] * d[:, None] * d[None, :]
        size = k.shape[0]
        first_order = np.block([[np.zeros((size, size)), np.eye(size)], [-k, -c]])
        if max(scipy.linalg.eigvals(first_order).real) > 1e-9:
            continue  # a growing (ill-posed) linearization: no step keeps it bounded
        checked += 1
        rho = max(abs(scipy.linalg.eigvals(symplectic_euler_matrix(k, c, trajectory.steps_dt[n]))))
        assert rho <= 1.0 + 1e-9, n
    assert checked >= 3  # (every well-posed state is checked)


# ---------------------------------------------------------------------------
# accuracy control


def pendulum_chain() -> Scene:
    """Two particles on springs of rest length 1, hanging sideways: a non-linear 2-D scene."""
    x = np.array([[0.0, 0.0], [1.2, 0.3], [2.1, 0.9]])
    springs = Springs([[0, 1], [1, 2]], k=[4.0, 2.0], rest_length=1.0)
    return Scene(x, [1.0, 1.0, 0.5], [springs], fixed=[0])


def damped_chain() -> Scene:
    """:func:`pendulum_chain` with damped springs (a non-symmetric ``F_x`` while moving)."""
    x = np.array([[0.0, 0.0], [1.2, 0.3], [2.1, 0.9]])
    springs = Springs([[0, 1], [1, 2]], k=[4.0, 2.0], rest_length=1.0, c=[0.8, 0.3])
    return Scene(x, [1.0, 1.0, 0.5], [springs], fixed=[0])


def reference_solution(scene: Scene, duration: float) -> np.ndarray:
    problem = scene.problem()
    q0, u0 = problem.initial_state()
    size = q0.size

    def rhs(_t, y):
        return np.concatenate([y[size:], problem.acceleration(y[:size], y[size:])])

    sol = scipy.integrate.solve_ivp(
        rhs, (0.0, duration), np.concatenate([q0, u0]), method="DOP853", rtol=1e-12, atol=1e-12
    )
    return problem.positions(sol.y[:size, -1])


@pytest.mark.parametrize(
    "method",
    ["verlet", "rk4", pytest.param("hht", marks=pytest.mark.slow),
     pytest.param("bdf2", marks=pytest.mark.slow)],
)  # fmt: skip
def test_tol_limits_the_error_against_solve_ivp(method):
    scene = pendulum_chain()
    duration = 3.0
    reference = reference_solution(scene, duration)
    errors = []
    runs = {}
    for tol in (1e-3, 1e-4, 1e-5):
        trajectory = runs[tol] = simulate(scene, method, dt="auto", duration=duration, tol=tol)
        assert trajectory.duration == duration
        errors.append(float(np.max(np.abs(trajectory.x[-1] - reference))))
        assert errors[-1] < 300 * tol, (tol, errors)
    assert errors[2] < errors[1] < errors[0]  # converges as tol shrinks
    if method in ("verlet", "rk4"):
        tight = runs[1e-3]
        loose = simulate(scene, method, dt="auto", duration=duration)
        assert tight.steps > loose.steps  # tol limits the step below the stability cap


def test_rejected_steps_are_counted():
    trajectory = simulate(pendulum_chain(), "verlet", dt="auto", duration=3.0, tol=1e-6)
    assert trajectory.rejected_steps >= 1  # the first guess is too large for 1e-6
    assert trajectory.rejected_steps < trajectory.steps


# ---------------------------------------------------------------------------
# methods with history: re-placed (BDF2) or restarted (the α methods) on a change of step


@pytest.mark.parametrize("method", ["bdf2", "hht", "generalized_alpha"])
def test_history_methods_match_the_fixed_run_when_the_step_never_changes(method):
    scene = pendulum_chain()
    fixed = simulate(scene, method, dt=0.01, duration=1.0)
    auto = simulate(scene, method, dt="auto", duration=1.0, max_dt=0.01)
    assert auto.steps == fixed.steps == 100
    np.testing.assert_array_equal(auto.steps_dt[:-1], 0.01)
    np.testing.assert_allclose(auto.x, fixed.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(auto.v, fixed.v, rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["bdf2", "hht", "generalized_alpha"])
def test_history_methods_converge_when_the_step_changes(method):
    scene = pendulum_chain()
    duration = 2.0
    reference = reference_solution(scene, duration)
    errors = []
    for tol in (1e-3, 1e-5):
        trajectory = simulate(scene, method, dt="auto", duration=duration, tol=tol)
        assert len(set(trajectory.steps_dt.tolist())) > 3  # the step did change
        errors.append(float(np.max(np.abs(trajectory.x[-1] - reference))))
    # convergent through the changes. A local error control gives a global error ∝ tol^(2/3)
    # for a second-order method, 21x less over two decades, and ∝ tol^(1/2), 10x, for a first-
    # order one: BDF2 (its history re-placed) is held to 16x, where its backward-Euler restart
    # at each change gave 9.4x; the restarted α methods to 10x (HHT: 12x here)
    assert errors[1] < (1 / 16 if method == "bdf2" else 0.1) * errors[0], errors


def test_bdf2_with_auto_steps_converges_at_second_order():
    # on a damped chain with a changing step: the error falls as tol^(2/3) (21x over two
    # decades; backward Euler, first order, 10x), at about trapezoidal's steps, and the step
    # never grows by more than max_step_growth
    scene = damped_chain()
    duration = 3.0
    reference = reference_solution(scene, duration)

    def run(method, tol):
        trajectory = simulate(scene, method, dt="auto", duration=duration, tol=tol)
        return trajectory, float(np.max(np.abs(trajectory.x[-1] - reference)))

    # (tol 1e-3 and 1e-5: 20x and 9.5x; 1e-4 and 1e-6 read 22x and 9.8x at three times the
    # steps, backward Euler's 2272 of them 9 s)
    bdf2 = [run("bdf2", tol) for tol in (1e-3, 1e-5)]
    euler = [run("backward_euler", tol)[1] for tol in (1e-3, 1e-5)]
    assert bdf2[0][1] / bdf2[1][1] > 15.0, [e for _, e in bdf2]
    assert euler[0] / euler[1] < 12.0, euler  # (the rate the test tells apart)
    trapezoidal, _ = run("trapezoidal", 1e-5)
    assert bdf2[1][0].steps < 2 * trapezoidal.steps, (bdf2[1][0].steps, trapezoidal.steps)
    ratios = bdf2[1][0].steps_dt[1:-1] / bdf2[1][0].steps_dt[:-2]
    assert ratios.max() <= 1.5 * (1 + 1e-12)


def test_bdf2_change_step_places_the_history_to_third_order():
    # x'' = −x, exact history x = cos t at t_n − h and t_n: the re-placed point at t_n − h'
    # (h' = h/2 and 2h) is the exact one to O(h³)
    from dampstab.integrators import LinearOscillator, get

    bdf2, problem, t = get("bdf2"), LinearOscillator(-1.0, 0.0), 0.7
    misses = []
    for h in (0.1, 0.05, 0.025):
        state = (np.cos(t), -np.sin(t), np.cos(t - h), -np.sin(t - h))
        for ratio in (0.5, 2.0):
            _, _, x_ghost, v_ghost = bdf2.change_step(problem, state, h, ratio * h)
            misses.append(
                max(abs(x_ghost - np.cos(t - ratio * h)), abs(v_ghost + np.sin(t - ratio * h)))
            )
    misses = np.array(misses).reshape(3, 2)
    assert np.all(misses[0] / misses[1] > 7.0) and np.all(misses[1] / misses[2] > 7.0), misses
    # the same step: the history itself (the quadratic passes through it)
    assert bdf2.change_step(problem, state, 0.025, 0.025)[2:] == pytest.approx(state[2:], abs=1e-15)


# ---------------------------------------------------------------------------
# defaults, arguments and the CLI


def anchored_pair() -> Scene:
    """Two anchored particles, ω = 1 and 3: the slowest period is 2π."""
    x = np.array([[1.0, 0.0], [0.0, 1.0]])
    return Scene(x, 1.0, [AnchorSprings([0, 1], [0.0, 0.0], k=[1.0, 9.0])])


def test_no_settings_runs_symplectic_euler_auto_for_ten_slowest_periods():
    scene = anchored_pair()
    assert scene.integrator is None
    trajectory = simulate(scene)
    assert trajectory.method == "symplectic_euler" and trajectory.adaptive
    assert trajectory.duration == pytest.approx(10 * 2 * math.pi, rel=1e-12)
    assert dict(trajectory.defaults) == {
        "method": "symplectic_euler",
        "dt": "auto",
        "duration": trajectory.duration,
    }
    assert trajectory.dt == pytest.approx(SAFETY * 2.0 / 3.0, rel=1e-9)  # 2/ω_max, ω_max = 3
    explicit = simulate(scene, "symplectic_euler", dt="auto", duration=1.0)
    assert explicit.defaults is None


def test_fixed_runs_keep_their_fields_and_refuse_auto_only_options():
    scene = anchored_pair()
    fixed = simulate(scene, "verlet", dt=0.1, duration=1.0)
    assert fixed.dt == 0.1 and not fixed.adaptive and fixed.rejected_steps == 0
    assert fixed.steps_dt.shape == (10,) and np.all(fixed.steps_dt == 0.1)
    for option in ("tol", "max_dt"):
        with pytest.raises(InvalidParameterError, match=option):
            simulate(scene, "verlet", dt=0.1, duration=1.0, **{option: 1e-3})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"safety": 1.0}, "safety"),
        ({"safety": 0.0}, "safety"),
        ({"safety": float("nan")}, "safety"),
        ({"tol": 0.0}, "tol"),
        ({"tol": 2.0}, "tol"),
        ({"max_dt": -1.0}, "max_dt"),
        ({"dt": "often"}, "dt"),
    ],
)
def test_bad_auto_options_name_the_argument(kwargs, match):
    arguments = {"method": "verlet", "dt": "auto", "duration": 1.0, **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        simulate(anchored_pair(), **arguments)


def test_unconditionally_stable_method_needs_tol_or_max_dt():
    with pytest.raises(InvalidParameterError, match="tol"):
        simulate(anchored_pair(), "bdf2", dt="auto", duration=1.0)
    assert not simulate(anchored_pair(), "bdf2", dt="auto", duration=1.0, max_dt=0.1).diverged


def test_max_steps_stops_an_auto_run_as_diverged():
    trajectory = simulate(
        anchored_pair(), "verlet", dt="auto", duration=100.0, max_steps=5, raise_on_divergence=False
    )
    assert trajectory.diverged and "max_steps" in trajectory.divergence
    assert trajectory.steps == 5


SCENE_WITHOUT_TABLE = """dimension = 2
[particles]
mass = 1.0
positions = [[1.0, 0.0], [0.0, 1.0]]
[[forces]]
type = "anchor"
particles = [0, 1]
point = [0.0, 0.0]
k = [1.0, 9.0]
"""


def cli(*args: str, cwd) -> subprocess.CompletedProcess:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked("simulate", *args, cwd=cwd)


def test_cli_defaults_and_json_fields(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE_WITHOUT_TABLE)
    proc = cli(str(path), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    assert record["defaults"] == {
        "method": "symplectic_euler",
        "dt": "auto",
        "duration": pytest.approx(20 * math.pi),
    }
    assert record["adaptive"] is True and record["rejected_steps"] == 0
    assert record["dt_max"] == pytest.approx(0.6, rel=1e-9)
    assert 0 < record["dt_min"] <= record["dt_max"]
    assert record["steps"] >= math.ceil(20 * math.pi / 0.6)
    text = cli(str(path), cwd=tmp_path)
    assert text.returncode == 0 and "defaults" in text.stdout and "auto" in text.stdout

    proc = cli(
        str(path),
        "--method",
        "hht",
        "--dt",
        "auto",
        "--duration",
        "2",
        "--tol",
        "1e-4",
        "--json",
        cwd=tmp_path,
    )
    record = json.loads(proc.stdout)
    assert proc.returncode == 0 and record["defaults"] is None and record["final_time"] == 2.0
    assert record["dt_min"] < record["dt_max"]


def test_cli_errors_are_one_line(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE_WITHOUT_TABLE)
    for args, needle in (
        (["--method", "verlet", "--dt", "0.1", "--duration", "1", "--tol", "1e-3"], "--tol"),
        (["--method", "bdf2", "--dt", "auto", "--duration", "1"], "tol"),
        (["--dt", "auto", "--safety", "1.5", "--method", "verlet", "--duration", "1"], "safety"),
    ):
        proc = cli(str(path), *args, cwd=tmp_path)
        assert proc.returncode == 2, proc
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], proc.stderr
