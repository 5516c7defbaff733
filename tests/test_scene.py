"""Tests of dampstab.particles.scene and .generators: the Scene, its integrator problem,
the TOML loader and its errors, saving, and the generators."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError
from dampstab.particles import (
    AnchorSprings,
    Gravity,
    LinearDrag,
    Scene,
    Springs,
    chain,
    grid,
    load_scene,
    random_block,
    scene_from_dict,
)
from dampstab.particles.generators import grid_pairs

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def moving_network(seed: int = 0, *, clamp: bool = False) -> Scene:
    """A 2-D network with every force type, pins, masses and velocities (non-linear)."""
    rng = np.random.default_rng(seed)
    base = random_block(12, k=5.0, c=0.3, neighbours=3, seed=seed, prestrain=0.1, mass_spread=0.5)
    springs = base.force_terms[0]
    if clamp:
        springs = Springs(
            springs.pairs, springs.k, springs.rest_length, springs.c, clamp_compression=True
        )
    v = rng.standard_normal(base.positions.shape)
    fixed = np.zeros(12, dtype=bool)
    fixed[[0, 5]] = True
    v[fixed] = 0.0
    terms = (
        springs,
        Gravity([0.0, -9.81]),
        LinearDrag(0.2),
        AnchorSprings([3, 7], [0.5, 0.5], k=2.0, c=0.1),
    )
    return base.replace(force_terms=terms, velocities=v, fixed=fixed)


# --------------------------------------------------------------------------------------------
# the Scene


def test_scene_sums_its_terms_and_defaults_to_the_initial_state():
    scene = moving_network()
    x, v, m = scene.positions, scene.velocities, scene.masses
    total = sum(t.evaluate(x, v, m) for t in scene.force_terms)
    np.testing.assert_allclose(scene.forces(), total, rtol=1e-15)
    f_x, f_v = scene.jacobians()
    per_term = scene.force_jacobians()
    assert list(per_term) == [t.name for t in scene.force_terms]
    np.testing.assert_allclose(
        f_x.toarray(), sum(j[0].toarray() for j in per_term.values()), atol=1e-14
    )
    np.testing.assert_allclose(
        f_v.toarray(), sum(j[1].toarray() for j in per_term.values()), atol=1e-14
    )
    assert f_x.shape == (x.size, x.size) and sp.issparse(f_x)
    x2 = x + 0.1
    np.testing.assert_allclose(
        scene.forces(x2, v), sum(t.evaluate(x2, v, m) for t in scene.force_terms)
    )
    assert not scene.linear


def test_scene_is_immutable_and_validates():
    scene = chain(2, k=1.0)
    with pytest.raises(ValueError):
        scene.positions[0, 0] = 5.0
    with pytest.raises(InvalidParameterError, match="masses must be finite and > 0"):
        Scene(np.zeros((2, 1)), [1.0, 0.0])
    with pytest.raises(InvalidParameterError, match="positions must have shape"):
        Scene(np.zeros((2, 4)), 1.0)
    with pytest.raises(InvalidParameterError, match="pinned particle 0 has a non-zero velocity"):
        Scene(np.zeros((2, 1)), 1.0, velocities=[[1.0], [0.0]], fixed=[0])
    with pytest.raises(InvalidParameterError, match="two force terms are named 'drag'"):
        Scene(np.zeros((2, 1)), 1.0, (LinearDrag(1.0), LinearDrag(2.0)))
    with pytest.raises(InvalidParameterError, match="reference particle 5"):
        Scene(np.zeros((2, 1)), 1.0, (Springs([[0, 5]], k=1.0, rest_length=1.0),))
    with pytest.raises(InvalidParameterError, match="3 components but the scene is 2-D"):
        Scene(np.zeros((2, 2)), 1.0, (Gravity([0.0, 0.0, -1.0]),))


def test_free_dofs_and_mass_vector():
    scene = Scene(np.zeros((3, 2)), [1.0, 2.0, 3.0], fixed=[1])
    np.testing.assert_array_equal(scene.free_dofs, [0, 1, 4, 5])
    np.testing.assert_array_equal(scene.mass_vector, [1, 1, 2, 2, 3, 3])
    np.testing.assert_array_equal(scene.fixed, [False, True, False])
    same = Scene(np.zeros((3, 2)), [1.0, 2.0, 3.0], fixed=np.array([False, True, False]))
    np.testing.assert_array_equal(same.free_dofs, scene.free_dofs)


def test_energy_and_momentum():
    scene = moving_network()
    m, v = scene.masses, scene.velocities
    assert scene.kinetic_energy() == pytest.approx(0.5 * np.sum(m[:, None] * v**2), rel=1e-15)
    np.testing.assert_allclose(scene.momentum(), (m[:, None] * v).sum(axis=0))
    expected = sum(t.potential_energy(scene.positions, m) for t in scene.force_terms)
    assert scene.potential_energy() == pytest.approx(expected, rel=1e-15)


# --------------------------------------------------------------------------------------------
# the integrator problem


def test_problem_acceleration_and_conversions():
    scene = moving_network()
    problem = scene.problem()
    q, u = problem.initial_state()
    assert q.shape == u.shape == (problem.size,) == (scene.free_dofs.size,)
    np.testing.assert_array_equal(problem.positions(q), scene.positions)
    np.testing.assert_array_equal(problem.velocities(u), scene.velocities)
    expected = (scene.forces().ravel() / scene.mass_vector)[scene.free_dofs]
    np.testing.assert_allclose(problem.acceleration(q, u), expected, rtol=1e-15)
    # pinned coordinates stay at their initial positions whatever q says
    moved = problem.positions(q + 1.0)
    np.testing.assert_array_equal(moved[scene.fixed], scene.positions[scene.fixed])


@pytest.mark.parametrize("clamp", [False, True])
def test_problem_solve_matches_a_dense_solve(clamp):
    scene = moving_network(clamp=clamp)
    problem = scene.problem()
    q, u = problem.initial_state()
    rng = np.random.default_rng(1)
    q = q + 0.01 * rng.standard_normal(q.shape)
    cx, cv = 0.04, 0.2
    rhs = rng.standard_normal((problem.size, 2))
    free = scene.free_dofs
    x, v = problem.positions(q), problem.velocities(u)
    f_x, f_v = scene.solver_jacobians(x, v)
    mass = scene.mass_vector[free]
    a_x = f_x.toarray()[np.ix_(free, free)] / mass[:, None]
    a_v = f_v.toarray()[np.ix_(free, free)] / mass[:, None]
    dense = np.eye(free.size) - cx * a_x - cv * a_v
    y = problem.solve(q, u, cx, cv, rhs)
    np.testing.assert_allclose(dense @ y, rhs, atol=1e-12)
    np.testing.assert_allclose(problem.solve(q, u, cx, cv, rhs[:, 0]), y[:, 0], rtol=1e-13)
    if clamp:
        exact = scene.jacobians(x, v)[0].toarray()[np.ix_(free, free)]
        assert np.abs(exact - f_x.toarray()[np.ix_(free, free)]).max() > 1e-6  # the clamp is active


def test_linear_problem_reuses_its_factorization_and_stays_exact():
    scene = chain(5, k=3.0, mass=0.5, dimension=1).replace(
        force_terms=(
            Springs(np.column_stack([np.arange(6), np.arange(1, 7)]), k=3.0, rest_length=0.0),
            LinearDrag(0.1),
            Gravity([-1.0]),
        )
    )
    problem = scene.problem()
    assert problem.linear
    q, u = problem.initial_state()
    rhs = np.arange(problem.size, dtype=float)
    first = problem.solve(q, u, 0.1, 0.05, rhs)
    second = problem.solve(q + 10.0, u + 3.0, 0.1, 0.05, rhs)  # constant Jacobians: same matrix
    np.testing.assert_array_equal(first, second)
    lap = -2 * np.eye(5) + np.eye(5, k=1) + np.eye(5, k=-1)
    dense = np.eye(5) - 0.1 * (3.0 / 0.5) * lap + 0.05 * (0.1 / 0.5) * np.eye(5)
    np.testing.assert_allclose(first, np.linalg.solve(dense, rhs), rtol=1e-13)


def test_factorization_is_the_solve_with_its_matrix_factorized_once():
    scene = grid(5, 4, k=50.0, c=0.3, mass=0.2, spacing=0.5)
    problem = scene.problem()
    q, u = problem.initial_state()
    rng = np.random.default_rng(11)
    q = q + 0.02 * rng.standard_normal(q.shape)
    solve = problem.factorization(q, u, 0.04, 0.2)
    x, v = problem.positions(q), problem.velocities(u)
    f_x, f_v = scene.solver_jacobians(x, v)
    free, mass = scene.free_dofs, problem.mass
    dense = (
        np.eye(free.size)
        - 0.04 * f_x.toarray()[np.ix_(free, free)] / mass[:, None]
        - 0.2 * f_v.toarray()[np.ix_(free, free)] / mass[:, None]
    )
    for rhs in (rng.standard_normal(problem.size), rng.standard_normal((problem.size, 3))):
        np.testing.assert_allclose(solve(rhs), np.linalg.solve(dense, rhs), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(solve(rhs), solve(rhs))  # reusable: the same factors
    with pytest.raises(InvalidParameterError, match="rows"):
        solve(np.ones(problem.size + 1))
    free = Scene(np.zeros((2, 1)), 1.0).problem()  # no forces: M - 0·F is M, regular
    identity = free.factorization(*free.initial_state(), 1.0, 1.0)
    np.testing.assert_array_equal(identity([2.0, 3.0]), [2.0, 3.0])


def test_problem_with_every_particle_pinned_is_empty():
    problem = Scene(np.zeros((2, 1)), 1.0, fixed=[0, 1]).problem()
    q, u = problem.initial_state()
    assert q.size == 0 and problem.acceleration(q, u).size == 0
    assert problem.solve(q, u, 1.0, 1.0, np.zeros(0)).size == 0


# --------------------------------------------------------------------------------------------
# TOML loader

GOOD = """
dimension = 2

[particles]
mass = [1.0, 2.0, 1.0]
positions = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
velocities = [[0.0, 0.0], [0.0, 0.5], [0.0, 0.0]]
fixed = [0, 2]

[[forces]]
type = "springs"
name = "chain"
pairs = [[0, 1], [1, 2]]
k = 100.0
c = [0.5, 0.25]
rest_length = 0.9

[[forces]]
type = "gravity"
g = [0.0, -9.81]

[[forces]]
type = "drag"
k = 0.1

[[forces]]
type = "anchor"
particles = [1]
point = [1.0, 1.0]
k = 5.0
c = 0.2

[integrator]
dt = 0.001
duration = 2.0
"""


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_load_scene_reads_every_key(tmp_path):
    scene = load_scene(write(tmp_path, GOOD))
    assert scene.dimension == 2 and scene.n_particles == 3
    np.testing.assert_array_equal(scene.masses, [1.0, 2.0, 1.0])
    np.testing.assert_array_equal(scene.fixed, [True, False, True])
    np.testing.assert_array_equal(scene.velocities[1], [0.0, 0.5])
    assert [t.name for t in scene.force_terms] == ["chain", "gravity", "drag", "anchor"]
    springs = scene.force_term("chain")
    np.testing.assert_array_equal(springs.c, [0.5, 0.25])
    np.testing.assert_array_equal(springs.rest_length, [0.9, 0.9])
    assert (
        scene.integrator.dt == 0.001
        and scene.integrator.duration == 2.0
        and scene.integrator.method is None
    )
    assert scene.source.endswith("scene.toml")
    # the loaded force, by hand: springs stretched by 0.1 each pull the middle particle both ways,
    # relative velocity transverse (no damping along the springs); anchor pulls up and damps
    f1 = scene.forces()[1]
    np.testing.assert_allclose(
        f1, [0.0, 2.0 * -9.81 - 0.1 * 0.5 + 5.0 * 1.0 - 0.2 * 0.5], rtol=1e-14
    )


def test_one_dimensional_positions_may_be_a_flat_list():
    scene = scene_from_dict(
        {
            "dimension": 1,
            "particles": {"mass": 1.0, "positions": [0.0, 1.0, 3.0], "velocities": [0.0, 1.0, 0.0]},
            "forces": [{"type": "springs", "pairs": [[0, 1], [1, 2]], "k": 1.0}],
        }
    )
    np.testing.assert_array_equal(scene.positions[:, 0], [0.0, 1.0, 3.0])
    np.testing.assert_array_equal(scene.force_terms[0].rest_length, [1.0, 2.0])


def test_default_names_are_unique():
    scene = scene_from_dict(
        {
            "dimension": 1,
            "particles": {"mass": 1.0, "positions": [0.0, 1.0, 2.0]},
            "forces": [
                {"type": "springs", "pairs": [[0, 1]], "k": 1.0},
                {"type": "springs", "pairs": [[1, 2]], "k": 2.0},
                {"type": "drag", "k": 1.0},
            ],
        }
    )
    assert [t.name for t in scene.force_terms] == ["springs[0]", "springs[1]", "drag"]


ONE = "dimension = 2\n[particles]\nmass = 1.0\npositions = [[0.0, 0.0]]\n"
TWO = "dimension = 2\n[particles]\nmass = 1.0\npositions = [[0.0, 0.0], [1.0, 0.0]]\n"

BAD_FILES = [
    (
        ONE + "colour = 'red'\n",
        "particles: unknown key 'colour'",
    ),
    (
        "dimension = 2\ntitle = 'x'\n[particles]\nmass = 1.0\npositions = [[0.0, 0.0]]\n",
        "unknown key 'title'",
    ),
    (
        "dimension = 4\n[particles]\nmass = 1.0\npositions = [[0.0]]\n",
        "dimension must be 1, 2 or 3",
    ),
    (
        "dimension = '2'\n[particles]\nmass = 1.0\npositions = [[0.0]]\n",
        "dimension must be an integer",
    ),
    ("[particles]\nmass = 1.0\npositions = [[0.0]]\n", "missing required key 'dimension'"),
    ("dimension = 1\n", "missing required key 'particles'"),
    (
        "dimension = 2\n[particles]\nmass = 0.0\npositions = [[0.0, 0.0]]\n",
        "particles.mass must be > 0",
    ),
    (
        "dimension = 2\n[particles]\nmass = [1.0, -1.0]\npositions = [[0.0, 0.0], [1.0, 0.0]]\n",
        "particles.mass must be > 0, got -1 at index (1,)",
    ),
    (
        "dimension = 2\n[particles]\nmass = [1.0]\npositions = [[0.0, 0.0], [1.0, 0.0]]\n",
        "particles.mass must have shape (2)",
    ),
    (
        "dimension = 2\n[particles]\nmass = 1.0\npositions = [[0.0, 0.0], [1.0]]\n",
        "particles.positions must have shape",
    ),
    (
        "dimension = 2\n[particles]\nmass = 1.0\npositions = [[0.0, nan]]\n",
        "particles.positions must be finite",
    ),
    (
        "dimension = 2\n[particles]\nmass = inf\npositions = [[0.0, 0.0]]\n",
        "particles.mass must be finite",
    ),
    (
        ONE + "velocities = [[0.0, 0.0], [1.0, 1.0]]\n",
        "particles.velocities must have shape (1, 2)",
    ),
    (
        ONE + "fixed = [1]\n",
        "particles.fixed index 1",
    ),
    (
        ONE + "fixed = [0, 0]\n",
        "particles.fixed lists particle 0 more than once",
    ),
    (
        ONE + "fixed = [0]\nvelocities = [[1.0, 0.0]]\n",
        "pinned particle 0 must have zero velocity",
    ),
    (
        ONE + "[forces]\ntype = 'drag'\nk = 1.0\n",
        "forces must be an array of tables",
    ),
    (
        ONE + "[[forces]]\nk = 1.0\n",
        "forces[0]: missing required key 'type'",
    ),
    (
        ONE + "[[forces]]\ntype = 'magnet'\n",
        "forces[0].type: unknown force type 'magnet'",
    ),
    (
        TWO + "[[forces]]\ntype = 'springs'\npairs = [[0, 1], [1, 0]]\nk = 1.0\n",
        "forces[0].pairs entry 1 (1, 0) duplicates entry 0",
    ),
    (
        TWO.replace("[1.0, 0.0]", "[0.0, 0.0]")
        + "[[forces]]\ntype = 'springs'\npairs = [[0, 1]]\nk = 1.0\nrest_length = 1.0\n",
        "zero-length spring",
    ),
    (
        TWO + "[[forces]]\ntype = 'springs'\npairs = [[0, 2]]\nk = 1.0\n",
        "forces[0].pairs index 2",
    ),
    (
        ONE + "[[forces]]\ntype = 'drag'\nname = 'air'\nk = 1.0\n"
        "[[forces]]\ntype = 'gravity'\nname = 'air'\ng = [0.0, 1.0]\n",
        "forces[1].name 'air' is already used by forces[0]",
    ),
    (
        ONE + "[integrator]\ndt = -1.0\n",
        "integrator.dt must be > 0",
    ),
    (
        ONE + "[integrator]\nsteps = 10\n",
        "integrator: unknown key 'steps'",
    ),
    (
        ONE + "[integrator]\nmethod = 'rk99'\n",
        "integrator.method must be one of",
    ),
    ("dimension = 2\n[particles\n", "invalid TOML"),
]


@pytest.mark.parametrize("text, message", BAD_FILES, ids=[m for _, m in BAD_FILES])
def test_bad_scene_files_name_the_file_and_the_key(tmp_path, text, message):
    path = write(tmp_path, text, "bad_scene.toml")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(OSError):
        load_scene(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    "scene",
    [
        chain(4, k=2.0, c=0.1, mass=0.5, dimension=2, gravity=[0.0, -1.0], drag=0.3),
        grid(3, 4, k=7.0, c=0.05, bending=True, clamp_compression=True),
        random_block(20, k=3.0, c=0.2, seed=4, mass_spread=0.5, prestrain=0.1, fixed="boundary"),
        moving_network(2),
    ],
    ids=["chain", "grid", "block", "network"],
)
def test_saved_scenes_load_back_exactly(tmp_path, scene):
    path = tmp_path / "saved.toml"
    scene.save(path)
    loaded = load_scene(path)
    np.testing.assert_array_equal(loaded.positions, scene.positions)
    np.testing.assert_array_equal(loaded.velocities, scene.velocities)
    np.testing.assert_array_equal(loaded.masses, scene.masses)
    np.testing.assert_array_equal(loaded.fixed, scene.fixed)
    assert [t.name for t in loaded.force_terms] == [t.name for t in scene.force_terms]
    np.testing.assert_array_equal(loaded.forces(), scene.forces())
    for a, b in zip(loaded.jacobians(), scene.jacobians(), strict=True):
        assert abs(a - b).max() == 0


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_example_scenes_load(path):
    scene = load_scene(path)
    assert scene.n_particles >= 1 and np.all(np.isfinite(scene.forces()))


# --------------------------------------------------------------------------------------------
# generators


@pytest.mark.parametrize("fixed_ends", [True, False])
def test_chain_generator(fixed_ends):
    scene = chain(5, k=2.0, c=0.5, mass=3.0, fixed_ends=fixed_ends, spacing=0.5, dimension=3)
    total = 7 if fixed_ends else 5
    assert scene.n_particles == total and scene.dimension == 3
    assert int(scene.fixed.sum()) == (2 if fixed_ends else 0)
    springs = scene.force_terms[0]
    assert len(springs.pairs) == total - 1
    np.testing.assert_array_equal(springs.rest_length, 0.5)
    np.testing.assert_array_equal(scene.forces(), 0.0)  # at rest
    np.testing.assert_array_equal(scene.masses, 3.0)


@pytest.mark.parametrize("nx, ny", [(2, 2), (3, 5), (6, 4)])
@pytest.mark.parametrize("shear, bending", [(False, False), (True, False), (True, True)])
def test_grid_pairs_count_and_uniqueness(nx, ny, shear, bending):
    pairs = grid_pairs(nx, ny, shear=shear, bending=bending)
    expected = nx * (ny - 1) + ny * (nx - 1)
    expected += 2 * (nx - 1) * (ny - 1) if shear else 0
    expected += ny * max(nx - 2, 0) + nx * max(ny - 2, 0) if bending else 0
    assert len(pairs) == expected
    assert len(np.unique(np.sort(pairs, axis=1), axis=0)) == expected


def test_grid_generator_is_at_rest_and_pinned():
    cloth = grid(4, 3, k=10.0, spacing=0.25, pinned="top-row", gravity=[0.0, -9.81, 0.0])
    assert cloth.n_particles == 12 and int(cloth.fixed.sum()) == 4
    np.testing.assert_array_equal(np.flatnonzero(cloth.fixed), [8, 9, 10, 11])
    springs = cloth.force_term("springs")
    np.testing.assert_allclose(
        springs.evaluate(cloth.positions, cloth.velocities, cloth.masses), 0.0, atol=1e-14
    )
    lengths = np.linalg.norm(
        cloth.positions[springs.pairs[:, 1]] - cloth.positions[springs.pairs[:, 0]], axis=1
    )
    assert set(np.round(lengths / 0.25, 12)) == {1.0, round(np.sqrt(2), 12)}


def test_random_block_is_reproducible_and_simple():
    a = random_block(200, k=2.0, neighbours=5, seed=7, dimension=3, prestrain=0.05)
    b = random_block(200, k=2.0, neighbours=5, seed=7, dimension=3, prestrain=0.05)
    np.testing.assert_array_equal(a.positions, b.positions)
    pairs = a.force_terms[0].pairs
    np.testing.assert_array_equal(pairs, b.force_terms[0].pairs)
    assert np.all(pairs[:, 0] != pairs[:, 1])
    assert len(np.unique(np.sort(pairs, axis=1), axis=0)) == len(pairs)
    assert 200 * 5 / 2 <= len(pairs) <= 200 * 5
    # prestrain > 0: every spring compressed by the same factor
    springs = a.force_terms[0]
    np.testing.assert_allclose(
        springs.transverse_stiffness(a.positions), 2.0 * (1 - 1.05), rtol=1e-12
    )


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: chain(0, k=1.0), "n must be an integer >= 1"),
        (lambda: chain(3, k=-1.0), "k must be > 0"),
        (lambda: chain(3, k=1.0, dimension=4), "dimension must be 1, 2 or 3"),
        (lambda: grid(1, 3, k=1.0), "nx must be an integer >= 2"),
        (lambda: grid(3, 3, k=1.0, pinned="left"), "pinned must be one of"),
        (lambda: random_block(5, neighbours=5), "neighbours must be < n"),
        (lambda: random_block(50, mass_spread=1.0), "mass_spread must be in"),
    ],
)
def test_generators_validate(call, message):
    with pytest.raises(InvalidParameterError, match=message):
        call()


# -- the analysis cache -----------------------------------------------------------------------


def counting_analyses(monkeypatch):
    """Count the calls of analyze_scene made through Scene.analyze / Scene.stable_step."""
    from dampstab.particles import scene as scene_module

    calls = []
    original = scene_module.analyze_scene

    def counted(*args, **kwargs):
        calls.append(kwargs)
        return original(*args, **kwargs)

    monkeypatch.setattr(scene_module, "analyze_scene", counted)
    return calls


def test_stable_step_of_every_method_costs_one_analysis(monkeypatch):
    from dampstab.integrators import METHODS
    from dampstab.particles.analysis import analyze_scene

    calls = counting_analyses(monkeypatch)
    scene = chain(6, k=3.0, c=0.2, mass=0.5)
    steps = {name: scene.stable_step(name) for name in METHODS}
    newmark = scene.stable_step("newmark", beta=1 / 6, gamma=0.5)
    # one sparse analysis (it proves every step to 1e-6 on a spring chain)
    assert len(calls) == 1 and calls[0]["dense_limit"] == 0
    # the exact steps of a fresh complete analysis per method, to 1e-6 from below (the
    # cache changes no result; 1 ulp above is round-off of the eigenvalues)
    for name in METHODS:
        exact = analyze_scene(scene, methods=[name]).stable_step[name]
        assert exact * (1 - 1e-6) <= steps[name] <= exact * (1 + 1e-15), name
    fresh = analyze_scene(scene, methods={"newmark": {"beta": 1 / 6, "gamma": 0.5}})
    assert newmark == pytest.approx(fresh.stable_step["newmark"], rel=1e-6)
    assert newmark <= fresh.stable_step["newmark"] * (1 + 1e-15) < math.inf
    with pytest.raises(UnknownMethodError):
        scene.stable_step("leapfrog9")


def test_analysis_cache_is_keyed_by_state_and_options(monkeypatch):
    calls = counting_analyses(monkeypatch)
    scene = chain(4, k=2.0, dimension=2)
    first = scene.analyze()
    assert scene.analyze() is first
    assert scene.analyze(scene.positions.copy(), np.zeros_like(scene.positions)) is first
    assert len(calls) == 1
    moved = scene.positions + 0.01
    other_state = scene.analyze(moved)
    assert other_state is not first and other_state is scene.analyze(moved.copy())
    assert scene.analyze(methods=["rk4"]) is not first
    assert scene.analyze(about="rest") is not first
    assert len(calls) == 4
    # another scene with equal contents has its own cache entry
    twin = chain(4, k=2.0, dimension=2)
    assert twin.analyze() is not first and len(calls) == 5
    # method parameters are part of the key
    newmark = scene.analyze(methods={"newmark": {"beta": 0.25}})
    assert scene.analyze(methods={"newmark": {"beta": 0.25}}) is newmark
    assert scene.analyze(methods={"newmark": {"beta": 0.3}}) is not newmark
    # bad options are still errors (and nothing is cached for them)
    with pytest.raises(InvalidParameterError):
        scene.analyze(dense_limit=-1)


def test_analysis_cache_keeps_a_few_results_and_goes_with_the_scene():
    import gc

    from dampstab.particles import scene as scene_module

    scene = chain(3, k=1.0)
    for i in range(scene_module.ANALYSIS_CACHE_SIZE + 3):
        scene.analyze(scene.positions + 1e-3 * i)
    assert len(scene_module._ANALYSIS_CACHE[scene]) == scene_module.ANALYSIS_CACHE_SIZE
    # options the key cannot hold (a set) are analyzed without caching, not refused
    x = scene.positions
    assert scene_module._analysis_key(x, x, {"methods": {"rk4", "verlet"}}) is None
    entries = len(scene_module._ANALYSIS_CACHE)
    del scene
    gc.collect()
    assert len(scene_module._ANALYSIS_CACHE) == entries - 1
