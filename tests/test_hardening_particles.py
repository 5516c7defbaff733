"""Hardening of the particle package: random scenes, invariants, extremes, bad scene files.

Independent references: central differences for every Jacobian, exact momentum
bookkeeping (internal forces sum to zero), and the documented schema for errors.
The integrators are used only through the public API, with lenient checks.
"""

from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import pytest
from _finite_differences import central_difference
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dampstab._validation import DampstabError, InvalidParameterError, SceneError
from dampstab.integrators import METHODS
from dampstab.particles import (
    AnchorSprings,
    Gravity,
    LinearDrag,
    Scene,
    SimulationDiverged,
    Springs,
    chain,
    scene_from_dict,
    simulate,
)

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- random scenes


@st.composite
def random_scenes(draw: st.DrawFn, *, internal_only: bool = False) -> Scene:
    """Random spring networks (1/2/3-D) with damping, anchors, drag and gravity."""
    dim = draw(st.sampled_from([1, 2, 3]))
    n = draw(st.integers(2, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 2.0, (n, dim))
    v = rng.normal(0.0, 1.0, (n, dim))
    masses = rng.uniform(0.2, 3.0, n)
    all_pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    m = draw(st.integers(1, len(all_pairs)))
    pairs = all_pairs[rng.choice(len(all_pairs), m, replace=False)]
    # rest lengths around the initial ones: some springs stretched, some compressed
    length = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    rest = length * rng.uniform(0.5, 1.5, m)
    terms: list = [
        Springs(
            pairs,
            k=rng.uniform(0.5, 20.0, m),
            rest_length=rest,
            c=rng.uniform(0.0, 2.0, m) * draw(st.sampled_from([0.0, 1.0])),
            clamp_compression=draw(st.booleans()),
        )
    ]
    if not internal_only:
        anchored = rng.choice(n, draw(st.integers(1, n)), replace=False)
        terms.append(
            AnchorSprings(
                anchored,
                rng.uniform(-1, 1, dim),
                k=rng.uniform(0.0, 5.0, anchored.size),
                c=rng.uniform(0.0, 1.0, anchored.size),
            )
        )
        terms.append(LinearDrag(rng.uniform(0.0, 1.0, n)))
        terms.append(Gravity(rng.uniform(-10, 10, dim)))
    return Scene(x, masses, terms, velocities=v)


def central_difference_jacobians(scene: Scene, x, v, h: float = 1e-6):
    fx = central_difference(lambda y: scene.forces(y, v), x, h)
    fv = central_difference(lambda u: scene.forces(x, u), v, h)
    return fx, fv


@SETTINGS
@given(random_scenes())
def test_jacobians_match_central_differences_on_random_scenes(scene):
    x, v = scene.positions, scene.velocities
    f_x, f_v = scene.jacobians()
    assert f_x.shape == f_v.shape == (x.size, x.size)
    ref_x, ref_v = central_difference_jacobians(scene, x, v)
    scale = max(1.0, np.abs(ref_x).max(), np.abs(ref_v).max())
    np.testing.assert_allclose(f_x.toarray(), ref_x, rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(f_v.toarray(), ref_v, rtol=0, atol=1e-6 * scale)
    # per term, too: the scene's Jacobian is the sum of its terms'
    per_term = scene.force_jacobians()
    total_x = sum(jx.toarray() for jx, _ in per_term.values())
    np.testing.assert_allclose(total_x, f_x.toarray(), rtol=1e-13, atol=1e-13 * scale)


@SETTINGS
@given(random_scenes(internal_only=True))
def test_internal_forces_sum_to_zero_and_their_jacobian_columns_too(scene):
    f = scene.forces()
    scale = max(1.0, np.abs(f).max())
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12 * scale)
    # translation invariance: every column block of F_x sums to zero over particles
    f_x, f_v = scene.jacobians()
    d = scene.dimension
    for mat in (f_x.toarray(), f_v.toarray()):
        sums = mat.reshape(scene.n_particles, d, -1).sum(axis=0)
        np.testing.assert_allclose(sums, 0.0, atol=1e-12 * max(1.0, np.abs(mat).max()))


# every method, through the public API only: a short run well inside the stability limit
MOMENTUM_METHODS = sorted(METHODS)


@pytest.mark.parametrize("method", MOMENTUM_METHODS)
def test_simulate_conserves_momentum_with_only_internal_forces(method):
    rng = np.random.default_rng(3)
    n, dim = 6, 2
    x = rng.uniform(-1, 1, (n, dim))
    v = rng.normal(0, 0.3, (n, dim))
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    scene = Scene(
        x,
        rng.uniform(0.5, 2.0, n),
        [Springs.at_rest(x, pairs, k=5.0, c=0.2)],
        velocities=v,
    )
    step = scene.stable_step("symplectic_euler")
    dt = 0.1 * step if math.isfinite(step) and step > 0 else 1e-3
    try:
        trajectory = simulate(scene, method, dt, 40 * dt)
    except SimulationDiverged:  # a method unstable here is not what this test is about
        pytest.skip(f"{method} diverges on this network at dt = {dt:g}")
    p0 = scene.momentum()
    scale = float(np.sum(scene.masses[:, None] * np.abs(v)))
    assert trajectory.momentum_drift <= 1e-10 * scale
    np.testing.assert_allclose(trajectory.momentum[-1], p0, atol=1e-10 * scale)


def test_max_stable_step_is_monotone_in_stiffness_for_the_explicit_workhorses():
    # a stiffer chain cannot allow a larger explicit step (public API, lenient: >=)
    for method in ("symplectic_euler", "verlet", "central_difference", "rk4"):
        if method not in METHODS:
            continue
        steps = [chain(5, k=k, c=0.1, mass=1.0).stable_step(method) for k in (1.0, 4.0, 100.0)]
        assert all(a >= b * (1 - 1e-9) for a, b in zip(steps, steps[1:], strict=False)), (
            method,
            steps,
        )
        # and the step scales as 1/√k for an undamped chain (time rescaling)
        s1 = chain(5, k=1.0, mass=1.0).stable_step(method)
        s4 = chain(5, k=4.0, mass=1.0).stable_step(method)
        assert s4 == pytest.approx(s1 / 2, rel=1e-6, abs=0)


@pytest.mark.parametrize("k", [1e-300, 1e-100, 1.0, 1e100, 1e300])
def test_scene_analysis_is_scale_invariant_from_1e_minus_300_to_1e300(k):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene = chain(4, k=k, mass=1.0)
        analysis = scene.analyze(methods=["symplectic_euler"])
    assert analysis.regime_counts["undamped"] == 4
    omega_max = 2.0 * math.sqrt(k) * math.sin(4 * math.pi / 10)
    assert analysis.omega_max == pytest.approx(omega_max, rel=1e-12, abs=0)
    assert analysis.stable_step["symplectic_euler"] == pytest.approx(
        2.0 / omega_max, rel=1e-9, abs=0
    )


# --------------------------------------------------------------------------- extremes


def test_forces_beyond_the_float_range_are_an_error_not_a_warning():
    x = np.array([[0.0, 0.0], [1.0, 0.0]])
    scene = Scene(x, 1e308, [Gravity([0.0, -9.81])])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidParameterError, match="'gravity' overflows the float range"):
            scene.forces()
        with pytest.raises(InvalidParameterError, match="overflows the float range"):
            simulate(scene, "verlet", 0.1, 1.0)


def test_jacobian_beyond_the_float_range_is_an_error_not_a_warning():
    x = np.array([[0.0], [1.0], [2.0]])
    springs = Springs([[0, 1], [1, 2]], k=1e308, rest_length=1.0)
    scene = Scene(x, 1.0, [springs])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidParameterError, match="F_x"):
            scene.jacobians()


def test_a_non_finite_or_non_numeric_state_names_the_argument():
    scene = chain(2, k=1.0)
    with pytest.raises(InvalidParameterError, match="^x must be finite"):
        scene.forces(np.full(scene.positions.shape, np.nan))
    with pytest.raises(InvalidParameterError, match="^v must be finite"):
        scene.jacobians(None, np.full(scene.positions.shape, np.inf))
    with pytest.raises(InvalidParameterError, match="^x must be numeric"):
        scene.forces("a")


@pytest.mark.parametrize(
    "build, name",
    [
        (lambda: Scene("abc", 1.0), "positions"),
        (lambda: Scene([[0.0]], "a"), "masses"),
        (lambda: Scene([[0.0]], 1.0, velocities="a"), "velocities"),
        (lambda: Springs([[0, 1]], k="a", rest_length=1.0), "k"),
        (lambda: Springs([[0, 1]], k=1.0, rest_length=[object()]), "rest_length"),
        (lambda: AnchorSprings([0], "ab", k=1.0), "point"),
        (lambda: Gravity("a"), "g"),
        (lambda: LinearDrag("a"), "k"),
        (lambda: Scene([[0.0]], -1.0), "masses"),
        (lambda: Scene([[0.0], [1.0]], [1.0, 0.0]), "masses"),
    ],
)
def test_library_rejects_wrong_types_with_a_value_error_naming_the_argument(build, name):
    with pytest.raises(InvalidParameterError, match=rf"^{name} "):
        build()


def test_diverging_simulation_stops_with_its_diagnosis():
    scene = chain(6, k=4.0, mass=1.0)
    limit = scene.stable_step("symplectic_euler")
    rng = np.random.default_rng(0)
    v = np.zeros(scene.positions.shape)
    v[~scene.fixed] = rng.normal(0, 1, (int((~scene.fixed).sum()), 1))
    with pytest.raises(SimulationDiverged) as info:
        simulate(scene.replace(velocities=v), "symplectic_euler", 1.5 * limit, 1e4 * limit)
    err = info.value
    assert isinstance(err, RuntimeError) and not isinstance(err, ValueError)
    assert f"step {err.step}" in str(err) and "predicted stable step" in str(err)
    assert err.stable_step == pytest.approx(limit, rel=1e-9, abs=0)
    assert np.all(np.isfinite(err.trajectory.x))


# --------------------------------------------------------------------------- scene files

BASE = {
    "dimension": 2,
    "particles": {
        "mass": [1.0, 2.0, 1.5],
        "positions": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.5]],
        "velocities": [[0.0, 0.0], [0.1, 0.0], [0.0, 0.2]],
        "fixed": [0],
    },
    "forces": [
        {
            "type": "springs",
            "name": "s",
            "pairs": [[0, 1], [1, 2]],
            "k": 10.0,
            "c": 0.5,
            "rest_length": [1.0, 1.0],
            "clamp_compression": False,
        },
        {"type": "anchor", "particles": [2], "point": [2.0, 0.0], "k": 3.0, "c": 0.1},
        {"type": "gravity", "g": [0.0, -9.81]},
        {"type": "drag", "k": 0.2},
    ],
    "integrator": {"method": "verlet", "dt": 0.01, "duration": 1.0},
}

BAD_VALUES = [
    "x",
    True,
    math.nan,
    math.inf,
    -math.inf,
    -1.0,
    10**400,
    -(10**400),
    2**63,
    [],
    [[]],
    [math.nan],
    {"a": 1},
    [[0.5, 1]],
    [[0, 99]],
    [[True, False]],
]


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield prefix + (key,)
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for i, value in enumerate(node):
            yield from _paths(value, prefix + (i,))


def _set(data, path, value):
    for p in path[:-1]:
        data = data[p]
    data[path[-1]] = value


def _key_label(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


@pytest.mark.parametrize("path", list(_paths(BASE)), ids=_key_label)
def test_every_scene_key_with_every_bad_value_is_a_scene_error_or_valid(path):
    """Fuzz: no exception but SceneError; a valid scene evaluates without warnings."""
    accepted = 0
    for bad in [*BAD_VALUES, None]:
        data = copy.deepcopy(BASE)
        if bad is None:  # a missing key
            parent = data
            for p in path[:-1]:
                parent = parent[p]
            del parent[path[-1]]
        else:
            _set(data, path, bad)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                scene = scene_from_dict(data, source="fuzz.toml")
            except SceneError as exc:
                message = str(exc)
                assert message.startswith("fuzz.toml") and "\n" not in message
                assert len(message) < 400
                continue
            accepted += 1
            try:
                scene.forces()
                scene.jacobians()
            except InvalidParameterError as exc:  # a valid file whose magnitudes overflow
                assert "overflows the float range" in str(exc)
    assert accepted < len(BAD_VALUES) + 1  # the key is validated at all


@pytest.mark.parametrize(
    "change, fragment",
    [
        (("dimension",), "dimension"),
        (("particles", "mass"), "particles.mass"),
        (("particles", "positions"), "particles.positions"),
        (("forces", 0, "k"), "forces[0].k"),
        (("forces", 0, "pairs"), "forces[0].pairs"),
        (("forces", 1, "particles"), "forces[1].particles"),
        (("forces", 2, "g"), "forces[2].g"),
        (("integrator", "dt"), "integrator.dt"),
    ],
)
def test_scene_errors_name_the_key_and_the_file(change, fragment):
    data = copy.deepcopy(BASE)
    _set(data, change, "not a number")
    with pytest.raises(SceneError) as info:
        scene_from_dict(data, source="my.toml")
    assert str(info.value).startswith("my.toml") and fragment in str(info.value)


def test_huge_toml_integers_are_scene_errors_not_overflow_errors():
    for path in (("particles", "mass"), ("forces", 0, "k"), ("integrator", "dt")):
        data = copy.deepcopy(BASE)
        _set(data, path, 10**400)
        with pytest.raises(SceneError, match="beyond the float range"):
            scene_from_dict(data, source="h.toml")
    data = copy.deepcopy(BASE)
    _set(data, ("forces", 1, "particles"), [2**64])
    with pytest.raises(SceneError, match="out of range"):
        scene_from_dict(data, source="h.toml")


def test_all_bad_input_errors_are_value_errors():
    for cls in (SceneError, InvalidParameterError, DampstabError):
        assert issubclass(cls, ValueError)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"k": 1e300, "mass": 1e-300}, "overflows the float range"),  # ω² = 1e600
        ({"k": 1e-300, "mass": 1e300}, "underflows the float range"),  # ω² = 1e-600 (not "free")
    ],
)
def test_scene_rates_beyond_the_float_range_are_an_error_not_a_wrong_regime(kwargs, fragment):
    scene = chain(4, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InvalidParameterError, match=fragment):
            scene.analyze(methods=["symplectic_euler"])


@pytest.mark.parametrize(
    "kwargs, regime",
    [
        ({"k": 1.0, "drag": 1e300}, "over-damped"),  # τ² = 2^-1994 used to underflow: 0/0
        ({"k": 1.0, "c": 1e300}, "over-damped"),
        ({"k": 1e300, "mass": 1e-7}, "undamped"),
        ({"k": 1e-300, "mass": 1e7}, "undamped"),
    ],
)
def test_extreme_but_representable_scenes_analyze_without_warnings(kwargs, regime):
    scene = chain(4, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        analysis = scene.analyze(methods=["symplectic_euler"])
    assert analysis.regime_counts[regime] == 4
    step = analysis.stable_step["symplectic_euler"]
    assert 0 < step < math.inf
    assert np.all(np.isfinite(analysis.a_x)) and np.all(np.isfinite(analysis.a_v))


def test_a_recording_larger_than_memory_is_refused_before_the_run():
    # 1e9 steps of 1000 particles in 3-D would need ~48 TB: an error now, not an OOM kill later
    scene = Scene(np.zeros((1000, 3)), 1.0, [LinearDrag(0.1)])
    with pytest.raises(InvalidParameterError, match="raise record_every"):
        simulate(scene, "symplectic_euler", 1e-9, 1.0)


@pytest.mark.parametrize("bound", ["lanczos", "gershgorin"])
def test_sparse_analysis_of_large_scenes_is_scale_invariant(bound):
    # above the dense limit: Lanczos used to stop 1e-3 short of ω_max at k = 1e-300
    # (ARPACK's convergence test is not scale-free), giving an unstable "stable" step
    reference = None
    for k in (1e-300, 1.0, 1e300):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            analysis = chain(1600, k=k, c=0.01 * math.sqrt(k), mass=1.0).analyze(
                methods=["symplectic_euler"], bound=bound
            )
        assert not analysis.complete
        scaled = (
            analysis.omega_max / math.sqrt(k),
            analysis.stable_step["symplectic_euler"] * math.sqrt(k),
        )
        if reference is None:
            reference = scaled
        assert scaled == pytest.approx(reference, rel=1e-8, abs=0)
    exact = 2.0 * math.sin(1600 * math.pi / (2 * 1601))
    assert reference[0] == pytest.approx(exact, rel=1e-8, abs=0)


@pytest.mark.parametrize("m, k", [(1.0, 4.0), (3.0, 7.0), (1e-200, 1e-100), (1e100, 1e150)])
def test_critically_damped_anchor_reads_critical_at_every_scale(m, k):
    # c = 2√(km) in floating point: the scene's modes are the textbook critical oscillator
    c = 2.0 * math.sqrt(k * m)
    scene = Scene([[0.3, 0.0]], m, [AnchorSprings([0], [0.0, 0.0], k=k, c=c)])
    analysis = scene.analyze(methods=[])
    assert analysis.regime_counts["critically-damped"] == 2
    assert np.allclose(analysis.damping_ratio, 1.0, rtol=1e-12, atol=0)
