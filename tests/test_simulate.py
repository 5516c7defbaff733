"""Tests of dampstab.particles.simulate against independent references.

References used here, none of them the simulator's own code path:

* the fixed-fixed chain of n equal masses m and springs k (1-D, so the springs
  are linear while they do not fold): the first-order system
  ``z' = [[0, I], [M⁻¹K, M⁻¹C]] z`` with K, C the tridiagonal matrices written
  out below, integrated exactly by :func:`scipy.linalg.expm`;
* its natural frequencies ``ω_j = 2 √(k/m) sin(jπ / (2(n+1)))`` (e.g. Strang,
  *Introduction to Applied Mathematics*, 1986, §2.2), which give the
  symplectic-Euler stable step ``2/ω_max`` in closed form;
* conservation laws: internal forces conserve the total momentum, and the
  mechanical energy of an undamped chain is conserved up to the method's error.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from dampstab import integrators
from dampstab._validation import InvalidParameterError, UnknownMethodError
from dampstab.particles import (
    AnchorSprings,
    Force,
    Gravity,
    LinearDrag,
    Scene,
    Springs,
    chain,
    grid,
)
from dampstab.particles.scene import IntegratorSettings
from dampstab.particles.simulate import (
    DEFAULT_MAX_ENERGY_GROWTH,
    SimulationDiverged,
    Trajectory,
    simulate,
)

METHODS = sorted(integrators.METHODS)
EXPLICIT = [name for name in METHODS if not integrators.METHODS[name].implicit]
EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------
# scenes and references


def perturbed_chain(
    n: int, k: float, m: float, c: float = 0.0, *, amplitude: float = 0.05, seed: int = 0
) -> Scene:
    """A fixed-fixed 1-D chain with random small displacements and velocities (unit spacing)."""
    base = chain(n, k=k, c=c, mass=m)
    rng = np.random.default_rng(seed)
    x = np.array(base.positions)
    v = np.zeros_like(x)
    x[1:-1, 0] += amplitude * rng.uniform(-1.0, 1.0, n)
    v[1:-1, 0] = amplitude * math.sqrt(k / m) * rng.uniform(-1.0, 1.0, n)
    return base.replace(positions=x, velocities=v)


def chain_system_matrix(n: int, k: float, m: float, c: float) -> np.ndarray:
    """The first-order matrix of the fixed-fixed chain, written out by hand."""
    laplacian = -2.0 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
    top = np.hstack([np.zeros((n, n)), np.eye(n)])
    bottom = np.hstack([k / m * laplacian, c / m * laplacian])
    return np.vstack([top, bottom])


def exact_chain_state(
    scene: Scene, k: float, m: float, c: float, t: float
) -> tuple[np.ndarray, np.ndarray]:
    """Free positions and velocities of the perturbed chain at time t, by expm."""
    n = scene.n_particles - 2
    rest = np.arange(1, n + 1, dtype=float)  # unit spacing, rest length 1
    z0 = np.concatenate([scene.positions[1:-1, 0] - rest, scene.velocities[1:-1, 0]])
    z = scipy.linalg.expm(chain_system_matrix(n, k, m, c) * t) @ z0
    return rest + z[:n], z[n:]


def omega_max_chain(n: int, k: float, m: float) -> float:
    return 2.0 * math.sqrt(k / m) * math.sin(n * math.pi / (2 * (n + 1)))


def free_network(seed: int = 1) -> Scene:
    """A free 2-D spring network (no pins, no external force), moving and spinning."""
    base = grid(3, 3, k=50.0, c=0.3, mass=1.0, dimension=2, pinned="none")
    rng = np.random.default_rng(seed)
    masses = rng.uniform(0.5, 2.0, base.n_particles)
    x = np.array(base.positions) + 0.05 * rng.standard_normal(base.positions.shape)
    v = rng.standard_normal(base.positions.shape) + np.array([0.3, -0.2])
    return base.replace(positions=x, velocities=v, masses=masses)


# ---------------------------------------------------------------------------
# the linear chain against its exact solution


@pytest.mark.parametrize("method", METHODS)
def test_linear_chain_converges_to_expm_solution_at_the_method_order(method):
    k, m, c, n, duration = 1.0, 1.0, 0.1, 5, 2.0
    scene = perturbed_chain(n, k, m, c)
    q_ref, u_ref = exact_chain_state(scene, k, m, c, duration)
    order = integrators.get(method).order
    errors = []
    for dt in (0.04, 0.02):
        trajectory = simulate(scene, method, dt, duration)
        assert trajectory.steps == round(duration / dt)
        assert trajectory.t[-1] == pytest.approx(duration, rel=1e-12)
        error = max(
            np.max(np.abs(trajectory.x[-1, 1:-1, 0] - q_ref)),
            np.max(np.abs(trajectory.v[-1, 1:-1, 0] - u_ref)),
        )
        errors.append(error)
    observed = math.log2(errors[0] / errors[1])
    assert errors[1] < 0.05 * 0.05  # well below the amplitude
    assert observed > order - 0.3, f"{method}: errors {errors}, observed order {observed:.2f}"


def test_energy_of_undamped_chain_is_kinetic_plus_spring_potential():
    k, m, n = 3.0, 2.0, 4
    scene = perturbed_chain(n, k, m)
    trajectory = simulate(scene, "symplectic_euler", 0.01, 1.0, record_every=10)
    x, v = trajectory.x[:, :, 0], trajectory.v[:, :, 0]
    kinetic = 0.5 * m * np.sum(v**2, axis=1)
    potential = 0.5 * k * np.sum((np.diff(x, axis=1) - 1.0) ** 2, axis=1)
    np.testing.assert_allclose(trajectory.kinetic_energy, kinetic, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(trajectory.potential_energy, potential, rtol=1e-10, atol=1e-16)
    # symplectic: the energy error stays O(h) and does not drift
    assert np.ptp(trajectory.energy) < 0.05 * trajectory.energy[0]


# ---------------------------------------------------------------------------
# stability: 0.95 of the predicted step stays bounded, 1.05 grows


def test_symplectic_euler_stable_step_of_chain_is_two_over_omega_max():
    k, m, n = 4.0, 1.0, 8
    scene = chain(n, k=k, mass=m)
    assert scene.stable_step("symplectic_euler") == pytest.approx(
        2.0 / omega_max_chain(n, k, m), rel=1e-9
    )


def _predicted_step(method: str, omega: float) -> float:
    if method == "symplectic_euler":
        return 2.0 / omega  # closed form for the central-difference family
    from dampstab.accuracy import max_stable_step

    return float(max_stable_step(method, -(omega**2), 0.0))


def _growth_per_step(method: str, h: float, omega: float) -> float:
    g = np.asarray(integrators.amplification_matrix(method, h, -(omega**2), 0.0))
    return float(np.max(np.abs(np.linalg.eigvals(g))))


@pytest.mark.parametrize("method", METHODS)
def test_chain_bounded_below_and_growing_above_the_predicted_stable_step(method):
    k, m, n = 4.0, 1.0, 8
    omega = omega_max_chain(n, k, m)
    h_star = _predicted_step(method, omega)
    if not (math.isfinite(h_star) and h_star > 0):
        pytest.skip(f"{method} has no finite stability limit on the undamped chain (h* = {h_star})")
    # a tiny amplitude: the unstable mode can grow a million-fold in energy before
    # the 1-D springs fold (where the chain turns non-linear and saturates)
    scene = perturbed_chain(n, k, m, amplitude=1e-6)
    # enough steps for the unstable mode to grow by e^40 in amplitude
    rate = _growth_per_step(method, 1.05 * h_star, omega)
    assert rate > 1.0
    steps = min(20_000, math.ceil(40.0 / math.log(rate)) + 50)

    stable = simulate(scene, method, 0.95 * h_star, steps * 0.95 * h_star, record_every=5)
    assert not stable.diverged
    assert stable.steps == steps
    # central-difference family: E/E0 <= (1 + s)/(1 - s) = 39 at s = 0.95
    assert np.max(stable.energy) <= 100.0 * stable.energy[0]

    unstable = simulate(
        scene,
        method,
        1.05 * h_star,
        steps * 1.05 * h_star,
        raise_on_divergence=False,
        record_every=5,
    )
    assert unstable.diverged or np.max(unstable.energy) > 1e6 * unstable.energy[0]


def test_divergence_raises_with_step_time_and_predicted_stable_step():
    k, m, n = 4.0, 1.0, 8
    scene = perturbed_chain(n, k, m, amplitude=1e-3)
    h_star = 2.0 / omega_max_chain(n, k, m)
    dt = 1.5 * h_star
    with pytest.raises(SimulationDiverged) as info:
        simulate(scene, "symplectic_euler", dt, 1000 * dt)
    err = info.value
    assert isinstance(err, RuntimeError)
    assert 0 < err.step < 1000
    assert err.time == pytest.approx(err.step * dt)
    assert err.stable_step == pytest.approx(h_star, rel=1e-9)
    message = str(err)
    assert f"step {err.step}" in message
    assert f"t = {err.time:.6g}" in message
    assert f"{h_star:.6g}" in message
    assert "runaway energy" in err.reason
    partial = err.trajectory
    assert partial.diverged and partial.divergence == message
    assert partial.steps == err.step
    assert np.all(np.isfinite(partial.x)) and np.all(np.isfinite(partial.v))
    assert partial.energy[-1] - partial.energy[0] > DEFAULT_MAX_ENERGY_GROWTH * partial.energy_scale


def test_overflow_is_detected_as_non_finite_without_warnings():
    # energy criterion off: the state grows until it overflows; numpy must not warn
    k, m, n = 4.0, 1.0, 3
    scene = perturbed_chain(n, k, m)
    dt = 3.0 * 2.0 / omega_max_chain(n, k, m)
    trajectory = simulate(
        scene,
        "symplectic_euler",
        dt,
        10_000 * dt,
        max_energy_growth=None,
        raise_on_divergence=False,
    )
    assert trajectory.diverged
    assert "non-finite" in trajectory.divergence
    assert trajectory.steps < 10_000
    assert np.all(np.isfinite(trajectory.x[-1]))


def test_stable_run_near_the_limit_is_not_flagged():
    # at 0.999 of the limit the energy legitimately swings by (1+s)/(1-s) ~ 2000
    k, m, n = 4.0, 1.0, 8
    scene = perturbed_chain(n, k, m, amplitude=1e-3)
    dt = 0.999 * 2.0 / omega_max_chain(n, k, m)
    trajectory = simulate(scene, "symplectic_euler", dt, 3000 * dt, record_every=100)
    assert not trajectory.diverged


# ---------------------------------------------------------------------------
# momentum and pins


@pytest.mark.parametrize("method", METHODS)
def test_internal_forces_conserve_momentum_to_round_off(method):
    scene = free_network()
    assert all(term.conserves_momentum for term in scene.force_terms)
    omega_bound = math.sqrt(2 * 8 * 50.0 / 0.5)  # Gershgorin-style bound on ω_max
    dt = 0.05 / omega_bound
    steps = 40
    trajectory = simulate(scene, method, dt, steps * dt)
    assert trajectory.steps == steps
    momentum = np.einsum(
        "i,fij->fj", scene.masses, trajectory.v
    )  # independent of the simulator's sum
    scale = np.max(np.einsum("i,fi->f", scene.masses, np.linalg.norm(trajectory.v, axis=2)))
    tolerance = 8 * EPS * steps * scale  # measured: <= 2 eps * scale
    assert np.max(np.abs(momentum - momentum[0])) <= tolerance
    assert np.max(np.abs(trajectory.momentum - momentum)) <= tolerance
    assert trajectory.momentum_drift <= tolerance
    # the network really moved and deformed
    assert np.max(np.abs(trajectory.x[-1] - trajectory.x[0])) > 1e-3


def test_momentum_drift_reports_external_forces():
    scene = free_network().replace(force_terms=(*free_network().force_terms, Gravity([0.0, -2.0])))
    trajectory = simulate(scene, "symplectic_euler", 1e-3, 0.1)
    expected = float(np.sum(scene.masses)) * 2.0 * 0.1  # |Δp| = M g t
    assert trajectory.momentum_drift == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_pinned_particles_do_not_move(method):
    cloth = grid(3, 3, k=40.0, c=0.2, mass=0.5, dimension=3, gravity=[0.0, -9.81, 0.0])
    pinned = np.flatnonzero(cloth.fixed)
    assert pinned.size == 2
    trajectory = simulate(cloth, method, 2e-3, 0.1)
    np.testing.assert_array_equal(
        trajectory.x[:, pinned], np.broadcast_to(cloth.positions[pinned], (trajectory.t.size, 2, 3))
    )
    np.testing.assert_array_equal(trajectory.v[:, pinned], 0.0)
    free = ~cloth.fixed
    assert np.all(np.abs(trajectory.x[-1, free, 1] - cloth.positions[free, 1]) > 1e-3)  # they fall


def hanging_chain_at_equilibrium(n: int, k: float, m: float, g: float) -> tuple[Scene, np.ndarray]:
    """A vertical fixed-fixed chain under gravity, started at its equilibrium (solved here)."""
    base = chain(n, k=k, mass=m, gravity=[-g])
    laplacian = -2.0 * np.eye(n) + np.eye(n, k=1) + np.eye(n, k=-1)
    # interior balance: k (u_{i+1} - 2 u_i + u_{i-1}) - m g = 0 with u = 0 at the pinned ends
    sag = np.linalg.solve(laplacian, np.full(n, m * g / k))
    x = np.array(base.positions)
    x[1:-1, 0] += sag
    return base.replace(positions=x), x


@pytest.mark.parametrize("large_step", [False, True], ids=["small-step", "large-step"])
@pytest.mark.parametrize("method", METHODS)
def test_chain_at_equilibrium_stays_put(method, large_step):
    # The accelerations are round-off next to the forces that balance them: implicit
    # methods' Newton iterations must stop at round-off level instead of failing --
    # which matters at large steps, where c_x y is comparable to the positions' ulp.
    n, k, m = 6, 50.0, 1.0
    scene, x_eq = hanging_chain_at_equilibrium(n, k=k, m=m, g=9.81)
    assert np.max(np.abs(scene.forces()[1:-1])) < 1e-12 * k
    dt = 0.01
    if large_step:
        h_star = _predicted_step(method, omega_max_chain(n, k, m))
        if not h_star > 0:
            pytest.skip(f"{method} has no stable step on the undamped chain")
        dt = min(0.9 * h_star, 1.0)
    trajectory = simulate(scene, method, dt, 100 * dt, record_every=10)
    assert trajectory.steps == 100 and not trajectory.diverged, trajectory.divergence
    assert np.max(np.abs(trajectory.x - x_eq)) < 1e-10


# ---------------------------------------------------------------------------
# energy bookkeeping without a potential


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class _SpringsWithoutPotential(Force):
    """The same springs, reporting no potential: the simulator must use their work."""

    springs: Springs
    name: str = "springs-no-potential"

    def evaluate(self, x, v, masses):
        return self.springs.evaluate(x, v, masses)

    def jacobians(self, x, v, masses):
        return self.springs.jacobians(x, v, masses)

    def potential_energy(self, x, masses):
        return float("nan")

    @classmethod
    def from_config(cls, table, *, scene_info):  # pragma: no cover - not loadable from files
        raise NotImplementedError


def test_work_based_potential_matches_the_spring_potential():
    k, m, n = 2.0, 1.0, 4
    scene = perturbed_chain(n, k, m)
    springs = scene.force_terms[0]
    blind = scene.replace(force_terms=(_SpringsWithoutPotential(springs),))
    dt, duration = 2e-3, 2.0
    exact = simulate(scene, "symplectic_euler", dt, duration, record_every=50)
    by_work = simulate(blind, "symplectic_euler", dt, duration, record_every=50)
    np.testing.assert_array_equal(by_work.x, exact.x)
    # V(x_n) - V(x_0) = -W_n up to the trapezoidal rule's O(h^2) error
    change_exact = exact.potential_energy - exact.potential_energy[0]
    change_by_work = by_work.potential_energy - by_work.potential_energy[0]
    np.testing.assert_allclose(change_by_work, change_exact, rtol=0, atol=1e-3 * exact.energy[0])
    assert by_work.potential_energy[0] == 0.0


def test_drag_dissipates_energy():
    scene = perturbed_chain(4, 1.0, 1.0)
    damped = scene.replace(force_terms=(*scene.force_terms, LinearDrag(0.5)))
    trajectory = simulate(damped, "trapezoidal", 0.05, 5.0)  # trapezoidal: no numerical damping
    # every mode decays at least like exp(-k_drag t / m) in energy (drag alone: rate k/m)
    assert trajectory.energy[-1] < 1.05 * math.exp(-0.5 * 5.0) * trajectory.energy[0]
    assert np.all(np.diff(trajectory.energy) <= 1e-15)


# ---------------------------------------------------------------------------
# the trajectory container and options


def test_record_every_keeps_a_subsequence_and_the_last_state():
    scene = perturbed_chain(4, 1.0, 1.0)
    every = simulate(scene, "symplectic_euler", 0.01, 1.03)
    assert every.steps == 103
    assert every.t.shape == (104,) and every.x.shape == (104, 6, 1) and every.v.shape == (104, 6, 1)
    thin = simulate(scene, "symplectic_euler", 0.01, 1.03, record_every=10)
    np.testing.assert_array_equal(thin.step, np.r_[np.arange(0, 101, 10), 103])
    np.testing.assert_array_equal(thin.x, every.x[thin.step])
    np.testing.assert_array_equal(thin.v, every.v[thin.step])
    np.testing.assert_array_equal(thin.energy, every.energy[thin.step])
    assert thin.momentum_drift == every.momentum_drift  # checked at every step, not per frame


def test_trajectory_is_immutable():
    trajectory = simulate(perturbed_chain(2, 1.0, 1.0), "symplectic_euler", 0.1, 0.5)
    assert isinstance(trajectory, Trajectory)
    with pytest.raises(dataclasses.FrozenInstanceError):
        trajectory.dt = 1.0  # type: ignore[misc]
    for array in (
        trajectory.t,
        trajectory.x,
        trajectory.v,
        trajectory.kinetic_energy,
        trajectory.momentum,
    ):
        with pytest.raises(ValueError):
            array[...] = 0.0
    assert trajectory.method == "symplectic_euler"
    assert trajectory.final_energy == trajectory.energy[-1]


def test_defaults_come_from_the_integrator_table():
    scene = perturbed_chain(3, 1.0, 1.0).replace(
        integrator=IntegratorSettings(method="symplectic_euler", dt=0.05, duration=0.5)
    )
    trajectory = simulate(scene)
    assert (trajectory.method, trajectory.dt, trajectory.steps) == ("symplectic_euler", 0.05, 10)
    shorter = simulate(scene, duration=0.25)
    np.testing.assert_array_equal(shorter.x, trajectory.x[:6])


def test_duration_not_a_multiple_of_dt_rounds_up():
    trajectory = simulate(perturbed_chain(2, 1.0, 1.0), "symplectic_euler", 0.3, 1.0)
    assert trajectory.steps == 4 and trajectory.t[-1] == pytest.approx(1.2)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"dt": float("inf")}, "dt"),
        ({"duration": 0.0}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"record_every": 0}, "record_every"),
        ({"record_every": 1.5}, "record_every"),
        ({"record_every": True}, "record_every"),
        ({"max_energy_growth": 0.0}, "max_energy_growth"),
        ({"max_energy_growth": float("nan")}, "max_energy_growth"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, match):
    arguments = {"method": "symplectic_euler", "dt": 0.1, "duration": 1.0, **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        simulate(perturbed_chain(2, 1.0, 1.0), **arguments)


def test_missing_step_and_unknown_method():
    scene = perturbed_chain(2, 1.0, 1.0)
    with pytest.raises(InvalidParameterError, match="dt"):
        simulate(scene, "symplectic_euler", duration=1.0)
    with pytest.raises(InvalidParameterError, match="duration"):
        simulate(scene, "symplectic_euler", dt=0.1)
    with pytest.raises(InvalidParameterError, match="method"):
        simulate(scene, dt=0.1, duration=1.0)
    with pytest.raises(UnknownMethodError, match="no_such_method"):
        simulate(scene, "no_such_method", 0.1, 1.0)


def test_progress_wraps_the_steps_and_is_closed():
    seen: list[int] = []

    class Bar:
        closed = False

        def __init__(self, iterable):
            self.iterable = iterable

        def __iter__(self):
            for k in self.iterable:
                seen.append(k)
                yield k

        def close(self):
            Bar.closed = True

    simulate(perturbed_chain(2, 1.0, 1.0), "symplectic_euler", 0.1, 0.5, progress=Bar)
    assert seen == [1, 2, 3, 4, 5] and Bar.closed


def test_anchor_oscillator_matches_the_exact_harmonic_solution():
    # one particle on a zero-rest-length anchor spring in 2-D: an isotropic oscillator
    k, m, c = 9.0, 1.0, 0.6
    x0, v0 = np.array([[0.3, -0.1]]), np.array([[0.0, 0.5]])
    scene = Scene(x0, m, (AnchorSprings([0], [0.0, 0.0], k=k, c=c),), velocities=v0)
    system = np.array([[0.0, 1.0], [-k / m, -c / m]])
    trajectory = simulate(scene, METHODS[0], 1e-3, 1.0, record_every=1000)
    exact = scipy.linalg.expm(system * trajectory.t[-1]) @ np.vstack([x0[0], v0[0]])
    order = integrators.get(METHODS[0]).order
    np.testing.assert_allclose(trajectory.x[-1, 0], exact[0], atol=50 * (3e-3) ** order)
    np.testing.assert_allclose(trajectory.v[-1, 0], exact[1], atol=50 * 3 * (3e-3) ** order)


def test_public_names_are_the_function_and_the_error():
    import dampstab
    import dampstab.particles

    assert dampstab.simulate is simulate
    assert dampstab.particles.simulate is simulate  # not the submodule of the same name
    assert dampstab.SimulationDiverged is SimulationDiverged
    assert dampstab.particles.SimulationDiverged is SimulationDiverged


# ---------------------------------------------------------------------------
# cost of the implicit solves


def _count_factorizations(monkeypatch) -> list[int]:
    import scipy.sparse.linalg

    calls = [0]
    original = scipy.sparse.linalg.splu

    def counting_splu(*args, **kwargs):
        calls[0] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(scipy.sparse.linalg, "splu", counting_splu)
    return calls


SOLVING = [name for name in METHODS if integrators.get(name).linear_solves > 0]


@pytest.mark.parametrize("method", SOLVING)
def test_affine_scene_factorizes_once_per_distinct_matrix(method, monkeypatch):
    # anchors, drag and gravity are affine: one Newton iteration is exact and the
    # factorization of M - c_x F_x - c_v F_v can be reused across all steps
    x0 = np.array([[0.3, -0.1], [1.2, 0.4], [2.0, 0.0]])
    scene = Scene(
        x0,
        [1.0, 2.0, 0.5],
        (
            AnchorSprings([0, 1, 2], [0.0, 0.0], k=[9.0, 4.0, 1.0], c=0.3),
            LinearDrag(0.2),
            Gravity([0.0, -1.0]),
        ),
    )
    assert scene.linear
    calls = _count_factorizations(monkeypatch)
    trajectory = simulate(scene, method, 0.01, 0.5)
    assert trajectory.steps == 50
    assert 1 <= calls[0] <= 4, f"{calls[0]} factorizations for 50 steps"


@pytest.mark.parametrize("method", SOLVING)
def test_nonlinear_scene_factorizes_at_most_once_per_newton_iteration(method, monkeypatch):
    scene = free_network()
    steps = 20
    dt = 0.05 / math.sqrt(2 * 8 * 50.0 / 0.5)
    calls = _count_factorizations(monkeypatch)
    simulate(scene, method, dt, steps * dt)
    solves_per_step = integrators.get(method).linear_solves
    # a mildly non-linear step: Newton converges in <= 3 iterations per implicit stage, and
    # near the root the factorization is kept (solve_stage), so fewer factorizations still
    assert calls[0] <= 3 * solves_per_step * (steps + 1), (
        f"{calls[0]} factorizations for {steps} steps"
    )


@pytest.mark.parametrize("method", ["backward_euler", "trapezoidal", "bdf2"])
def test_kept_newton_matrix_gives_the_newton_trajectory_with_fewer_factorizations(
    method, monkeypatch
):
    cloth = grid(8, 8, k=400.0, c=0.2, mass=0.01, spacing=0.05, gravity=[0.0, 0.0, -9.81])
    dt = 10 * 0.5 * float(cloth.stable_step("symplectic_euler"))  # strongly non-linear steps
    calls = _count_factorizations(monkeypatch)
    kept = simulate(cloth, method, dt, 6 * dt)
    kept_calls = calls[0]
    monkeypatch.setattr(integrators, "_CHORD_RATE", 0.0)  # never kept: Newton's method
    newton = simulate(cloth, method, dt, 6 * dt)
    assert kept_calls < calls[0] - kept_calls  # fewer factorizations than Newton's
    assert kept.steps == newton.steps == 6 and not (kept.diverged or newton.diverged)
    scale = float(np.max(np.abs(newton.x)))
    np.testing.assert_allclose(kept.x, newton.x, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(kept.v, newton.v, rtol=0, atol=1e-8 * scale / dt)


def test_a_state_the_forces_reject_mid_run_is_a_divergence():
    # one free particle flies exactly onto its pinned neighbour: the spring has no direction
    x0 = np.array([[0.0], [1.0]])
    scene = Scene(
        x0, 1.0, (Springs.at_rest(x0, [[0, 1]], k=1e-9),), velocities=[[0.0], [-0.1]], fixed=[0]
    )
    trajectory = simulate(scene, "symplectic_euler", 10.0, 100.0, raise_on_divergence=False)
    assert trajectory.diverged and "zero length" in trajectory.divergence
    assert trajectory.steps == 0  # the rejected state is not kept
