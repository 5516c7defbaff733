"""Tests of dampstab.particles.analysis against closed forms and independent eigen-solvers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

from dampstab import integrators
from dampstab._validation import InvalidParameterError, UnknownMethodError
from dampstab.accuracy import max_stable_step
from dampstab.particles import (
    AnchorSprings,
    Gravity,
    LinearDrag,
    Scene,
    Springs,
    _candidates,
    _lanczos,
    _modes,
    chain,
    grid,
    random_block,
)
from dampstab.particles.analysis import analyze_scene, static_equilibrium
from dampstab.regimes import Regime, eigenvalues

METHODS = sorted(integrators.METHODS)


def assert_step_within_lanczos_tolerance(
    sparse: float, dense: float, label: str, *, below: float = 2e-6
) -> None:
    """A sparse (Lanczos) stable step against the dense analysis's: never above it (to
    round-off), at most ``below`` relative under it; a zero or infinite dense step exactly."""
    if dense == 0 or math.isinf(dense):
        assert sparse == dense, label
        return
    assert dense * (1 - below) <= sparse <= dense * (1 + 1e-12), label


def chain_frequencies(n: int, k: float, m: float) -> np.ndarray:
    """ω_j = 2√(k/m) sin(jπ/(2(n+1))) of the fixed-fixed chain.

    (The eigenvalues of the second-difference matrix, e.g. Strang, Linear Algebra, §8.1.)
    """
    j = np.arange(1, n + 1)
    return 2.0 * math.sqrt(k / m) * np.sin(j * math.pi / (2 * (n + 1)))


@pytest.mark.parametrize(
    "n, k, m",
    [
        (1, 1.0, 1.0),
        (5, 2.0, 0.5),
        (40, 1e4, 3e-3),
        (7, 1e-150, 1e150),
        (5, 1e300, 1.0),
        (5, 1e-300, 1.0),
    ],
)
def test_fixed_fixed_chain_frequencies_and_symplectic_euler_step(n, k, m):
    result = analyze_scene(chain(n, k=k, mass=m), methods=["symplectic_euler"])
    expected = chain_frequencies(n, k, m)
    assert result.modal and result.complete and result.method == "dense-modal"
    np.testing.assert_allclose(np.sqrt(-result.a_x), expected, rtol=1e-12)
    np.testing.assert_array_equal(result.a_v, 0.0)
    np.testing.assert_allclose(result.natural_frequency, expected, rtol=1e-12)
    assert result.regime_counts["undamped"] == n
    assert result.omega_max == pytest.approx(expected[-1], rel=1e-13)
    # symplectic Euler on an undamped oscillator is stable iff ωh < 2 (its stability polynomial)
    assert result.stable_step["symplectic_euler"] == pytest.approx(2.0 / expected[-1], rel=1e-10)
    assert result.limited_by == "springs"
    assert result.force_shares == pytest.approx({"springs": 1.0})


def test_chain_modes_are_the_sine_modes():
    n = 6
    result = analyze_scene(chain(n, k=1.0), methods=[])
    j = n  # the limiting (highest) mode: sin(i j π/(n+1))
    shape = np.sin(np.arange(1, n + 1) * j * math.pi / (n + 1))
    shape /= np.linalg.norm(shape)
    limiting = np.asarray(result.limiting_shape)
    assert abs(abs(limiting @ shape) - 1.0) < 1e-12


def test_spring_damped_chain_is_modal_with_the_rayleigh_damping_ratios():
    # damping along the springs at rest: C = (c/k) K, Rayleigh damping, ζ_j = c ω_j / (2k)
    n, k, c, m = 6, 4.0, 0.3, 0.5
    result = analyze_scene(chain(n, k=k, c=c, mass=m), methods=METHODS)
    omega = chain_frequencies(n, k, m)
    assert result.modal
    np.testing.assert_allclose(result.natural_frequency, omega, rtol=1e-12)
    np.testing.assert_allclose(result.damping_ratio, c * omega / (2 * k), rtol=1e-11)
    np.testing.assert_allclose(result.a_v, -(c / k) * omega**2, rtol=1e-11)
    for method in METHODS:
        expected = np.min(max_stable_step(method, result.a_x, result.a_v))
        assert result.stable_step[method] == pytest.approx(expected, rel=1e-12) or (
            math.isinf(expected) and math.isinf(result.stable_step[method])
        )


@pytest.mark.parametrize("zeta", [0.0, 0.3, 1.0, 4.0])
def test_anchored_particle_is_the_textbook_oscillator(zeta):
    k, m = 9.0, 0.25
    c = 2 * zeta * math.sqrt(k * m)
    scene = Scene(np.array([[0.3, -0.2, 0.1]]), m, (AnchorSprings([0], [0.0, 0.0, 0.0], k=k, c=c),))
    result = analyze_scene(scene, methods=[])
    assert result.modal and scene.linear
    np.testing.assert_allclose(result.natural_frequency, math.sqrt(k / m), rtol=1e-14)
    np.testing.assert_allclose(result.damping_ratio, zeta, rtol=1e-13, atol=1e-15)
    label = {0.0: "undamped", 0.3: "under-damped", 1.0: "critically-damped", 4.0: "over-damped"}[
        zeta
    ]
    assert result.regime_counts[label] == 3


def test_non_modal_damping_reports_the_quadratic_eigenvalues():
    # unequal masses + drag per unit velocity (not per mass) + spring damping: K̃C̃ ≠ C̃K̃
    base = chain(5, k=3.0, c=0.4, mass=1.0)
    masses = np.array([1.0, 0.3, 2.0, 0.7, 1.5, 0.9, 1.0])
    scene = base.replace(masses=masses, force_terms=(*base.force_terms, LinearDrag(0.6)))
    result = analyze_scene(scene, methods=METHODS)
    assert result.modal is False and result.method == "dense-qep"
    # independent reference: the generalized eigenproblem in physical coordinates
    problem = scene.problem()
    f_x, f_v = (problem.restrict(j).toarray() for j in scene.jacobians())
    size = problem.size
    mass = np.diag(problem.mass)
    a = np.block([[np.zeros((size, size)), np.eye(size)], [f_x, f_v]])
    b = np.block([[np.eye(size), np.zeros((size, size))], [np.zeros((size, size)), mass]])
    reference = scipy.linalg.eigvals(a, b)
    ours = result.eigenvalues
    assert ours.size == 2 * size
    key = lambda z: np.lexsort((np.round(z.imag, 9), np.round(z.real, 9)))  # noqa: E731
    np.testing.assert_allclose(ours[key(ours)], reference[key(reference)], rtol=1e-9, atol=1e-12)
    # each mode's (a_x, a_v) reproduces a pair of those eigenvalues
    from_pairs = eigenvalues(result.a_x, result.a_v).ravel()
    np.testing.assert_allclose(
        from_pairs[key(from_pairs)], reference[key(reference)], rtol=1e-8, atol=1e-10
    )
    assert result.regime_counts["under-damped"] == size
    assert np.all(result.eigenvalue_regimes == Regime.UNDERDAMPED)
    # methods whose roots are functions of one eigenvalue (G = R(hJ), BDF2): the reported
    # stable step is the minimum over the modes' 2×2 systems (the whole-system limit of the
    # others is held against hand-written matrices in tests/test_whole_system.py)
    from dampstab.particles._whole_system import decoupled_by_modes

    for method in METHODS:
        assert result.step_kind[method] == "exact"
        if not decoupled_by_modes(integrators.get(method)):
            continue
        expected = float(np.min(max_stable_step(method, result.a_x, result.a_v)))
        got = result.stable_step[method]
        assert got == pytest.approx(expected, rel=1e-12) or (
            math.isinf(got) and math.isinf(expected)
        )


@pytest.mark.parametrize("scale", [1e-150, 1e150])
def test_non_modal_analysis_is_invariant_under_a_change_of_time_unit(scale):
    # k → s²k, c → s c is time measured in units of 1/s: eigenvalues scale by s, steps by 1/s
    def scene_at(s: float) -> Scene:
        base = chain(5, k=3.0 * s * s, c=0.4 * s, mass=1.0)
        masses = np.array([1.0, 0.3, 2.0, 0.7, 1.5, 0.9, 1.0])
        return base.replace(masses=masses, force_terms=(*base.force_terms, LinearDrag(0.6 * s)))

    reference = analyze_scene(scene_at(1.0), methods=["rk4", "symplectic_euler"])
    scaled = analyze_scene(scene_at(scale), methods=["rk4", "symplectic_euler"])
    assert scaled.modal is False and scaled.regime_counts == reference.regime_counts
    np.testing.assert_allclose(scaled.eigenvalues / scale, reference.eigenvalues, rtol=1e-12)
    for method in ("rk4", "symplectic_euler"):
        assert scaled.stable_step[method] * scale == pytest.approx(
            reference.stable_step[method], rel=1e-12
        )


def test_non_modal_scenes_above_the_qep_limit_get_the_sparse_estimate():
    base = chain(5, k=3.0, c=0.4, mass=1.0)
    masses = np.array([1.0, 0.3, 2.0, 0.7, 1.5, 0.9, 1.0])
    scene = base.replace(masses=masses, force_terms=(*base.force_terms, LinearDrag(0.6)))
    dense = analyze_scene(scene, methods=["symplectic_euler"])
    estimate = analyze_scene(scene, methods=["symplectic_euler"], qep_limit=2)
    assert dense.complete and not estimate.complete and estimate.method == "lanczos"
    assert estimate.omega_max == pytest.approx(dense.omega_max, rel=1e-10)


def test_overdamped_non_modal_modes_pair_their_real_roots():
    base = chain(4, k=1.0, c=0.0, mass=1.0)
    scene = base.replace(
        masses=np.array([1.0, 0.5, 2.0, 0.25, 1.5, 1.0]),
        force_terms=(*base.force_terms, LinearDrag(40.0)),
    )
    result = analyze_scene(scene, methods=[])
    assert result.modal is False
    assert result.regime_counts["over-damped"] == 4
    assert np.all(np.isreal(result.eigenvalues)) and np.all(result.eigenvalues.real < 0)
    np.testing.assert_allclose(
        np.sort(eigenvalues(result.a_x, result.a_v).real.ravel()),
        np.sort(result.eigenvalues.real),
        rtol=1e-9,
    )


@pytest.mark.parametrize("scale", [1e-150, 1.0, 1e150])
@pytest.mark.parametrize("dimension, rigid", [(2, 3), (3, 6)])
def test_rigid_body_modes_read_free_at_every_scale(scale, dimension, rigid):
    # a free 3-D body has 3 translations + 3 rotations; a free 2-D body 2 + 1
    block = random_block(
        12, k=scale, c=0.0, mass=1.0, dimension=dimension, neighbours=6, seed=5, mass_spread=0.5
    )
    result = analyze_scene(block, methods=[])
    counts = result.regime_counts
    assert counts["free"] == rigid
    assert counts["ill-posed"] == 0 and counts["over-damped"] == 0
    assert counts["undamped"] == block.free_dofs.size - rigid


@pytest.mark.parametrize("scale", [1e-150, 1.0, 1e150])
@pytest.mark.parametrize("dimension, rigid", [(2, 3), (3, 6)])
def test_rigid_body_modes_of_non_modal_scenes_read_free(scale, dimension, rigid):
    # per-spring damping unrelated to the stiffness: C̃ does not commute with K̃, and the
    # rigid motions are defective double roots at 0 of the quadratic eigenproblem
    block = random_block(
        12, k=scale**2, mass=1.0, dimension=dimension, neighbours=6, seed=2, mass_spread=0.5
    )
    springs = block.force_terms[0]
    c = scale * np.random.default_rng(0).uniform(0.01, 1.0, len(springs.pairs))
    scene = block.replace(
        force_terms=(Springs(springs.pairs, springs.k, springs.rest_length, c=c),)
    )
    result = analyze_scene(scene, methods=["rk4"])
    assert result.modal is False
    counts = result.regime_counts
    assert counts["free"] == rigid and counts["ill-posed"] == 0
    assert (
        counts["under-damped"] + counts["over-damped"] + counts["critically-damped"]
        == scene.free_dofs.size - rigid
    )
    assert np.count_nonzero(result.eigenvalues == 0) == 2 * rigid
    assert 0 < result.stable_step["rk4"] < math.inf


def test_rigid_modes_with_damping_along_springs_stay_free():
    block = random_block(
        10, k=2.0, c=0.5, mass=1.0, dimension=2, neighbours=5, seed=1, mass_spread=0.3
    )
    counts = analyze_scene(block, methods=[]).regime_counts
    assert counts["free"] == 3 and counts["ill-posed"] == 0


@pytest.mark.parametrize("n", [1, 3, 6])
def test_compressed_chain_has_the_predicted_ill_posed_transverse_modes(n):
    k, m, prestrain = 2.0, 0.5, 0.25
    scene = chain(n, k=k, mass=m, dimension=2, prestrain=prestrain)
    result = analyze_scene(scene, methods=["symplectic_euler"])
    # transverse stiffness k(1 − L/ℓ) = −k·prestrain along the chain, so
    # a_x = (k·prestrain/m)·4 sin²(jπ/(2(n+1)))
    j = np.arange(1, n + 1)
    growth = (k * prestrain / m) * 4 * np.sin(j * math.pi / (2 * (n + 1))) ** 2
    assert result.ill_posed == n and result.regime_counts["ill-posed"] == n
    ill = result.regimes == Regime.ILL_POSED
    np.testing.assert_allclose(np.sort(result.a_x[ill]), np.sort(growth), rtol=1e-12)
    # the axial modes are unaffected, and set the stable step
    np.testing.assert_allclose(
        np.sort(np.sqrt(-result.a_x[~ill])), chain_frequencies(n, k, m), rtol=1e-12
    )
    assert result.stable_step["symplectic_euler"] == pytest.approx(
        2 / chain_frequencies(n, k, m)[-1], rel=1e-10
    )


def test_compressed_network_is_ill_posed_and_clamping_does_not_hide_it():
    net = random_block(30, k=5.0, c=0.0, seed=3, prestrain=0.1, fixed="boundary")
    result = analyze_scene(net, methods=[])
    assert result.ill_posed > 0
    stretched = random_block(30, k=5.0, c=0.0, seed=3, prestrain=-0.1, fixed="boundary")
    assert analyze_scene(stretched, methods=[]).ill_posed == 0
    springs = net.force_terms[0]
    clamped = net.replace(
        force_terms=(
            Springs(springs.pairs, springs.k, springs.rest_length, clamp_compression=True),
        )
    )
    assert analyze_scene(clamped, methods=[]).ill_posed == result.ill_posed  # exact Jacobians


def test_limiting_force_is_the_stiff_tether():
    base = chain(4, k=1.0, mass=1.0, dimension=2, fixed_ends=False)
    scene = base.replace(
        force_terms=(*base.force_terms, AnchorSprings([3], [3.0, 0.0], k=1e4, name="tether")),
        fixed=[0],
    )
    result = analyze_scene(scene, methods=["symplectic_euler"])
    assert result.limited_by == "tether"
    assert result.force_shares["tether"] > 0.99
    assert sum(result.force_shares.values()) == pytest.approx(1.0, rel=1e-12)


def test_strong_drag_limits_an_explicit_step_through_the_damping_shares():
    base = chain(3, k=1e-6, mass=1.0)
    scene = base.replace(force_terms=(*base.force_terms, LinearDrag(1e3)))
    result = analyze_scene(scene, methods=["forward_euler"], reference_method="forward_euler")
    assert result.limited_by == "drag"
    assert result.stable_step["forward_euler"] < 0.01


def test_stable_step_matches_the_2x2_analysis_for_every_method():
    scene = grid(3, 3, k=30.0, c=0.1, mass=0.2, dimension=2, drag=0.05)
    result = scene.analyze(methods=METHODS)
    for method in METHODS:
        direct = float(np.min(max_stable_step(method, result.a_x, result.a_v)))
        assert result.stable_step[method] == direct or math.isinf(direct)
        # Scene.stable_step: the sparse path's proven lower bound, within 1e-6 of the exact
        # step (or the exact step itself); 1 ulp above it is round-off of the eigenvalues
        quick = scene.stable_step(method)
        if math.isinf(direct):
            assert math.isinf(quick), method
        else:
            assert direct * (1 - 1e-6) <= quick <= direct * (1 + 1e-15), method


def test_stable_step_with_parameters():
    scene = chain(5, k=1.0)
    average = scene.stable_step("newmark", beta=0.25, gamma=0.5)
    linear = scene.stable_step("newmark", beta=1 / 6, gamma=0.5)
    assert math.isinf(average)
    assert linear == pytest.approx(math.sqrt(12) / chain_frequencies(5, 1.0, 1.0)[-1], rel=1e-8)


def test_sparse_estimate_agrees_with_the_dense_analysis():
    block = random_block(300, k=4.0, c=0.05, seed=8, mass_spread=0.5, fixed="boundary")
    dense = analyze_scene(block, methods=["symplectic_euler", "rk4"])
    sparse = analyze_scene(block, methods=["symplectic_euler", "rk4"], dense_limit=0)
    bound = analyze_scene(block, methods=["symplectic_euler", "rk4"], bound="gershgorin")
    assert not sparse.complete and sparse.method == "lanczos" and sparse.modal is None
    assert sparse.omega_max == pytest.approx(dense.omega_max, rel=1e-9)
    assert bound.omega_max_bound >= dense.omega_max
    for method in ("symplectic_euler", "rk4"):
        assert sparse.stable_step[method] == pytest.approx(dense.stable_step[method], rel=1e-6)
        assert bound.stable_step[method] <= dense.stable_step[method] * (1 + 1e-12)
    assert sparse.limited_by == dense.limited_by == "springs"


def test_sparse_estimate_detects_buckling():
    net = random_block(400, k=5.0, c=0.0, seed=3, prestrain=0.1, fixed="boundary")
    assert analyze_scene(net, methods=[], dense_limit=0).ill_posed == 1
    assert analyze_scene(net.replace(fixed=None), methods=[], dense_limit=0).ill_posed == 1


@pytest.mark.slow
def test_large_sparse_scene_is_analyzed_without_dense_matrices():
    # ≈ 10^5 springs; a dense 60 000² matrix would need 29 GB
    block = random_block(30_000, k=1.0, c=0.1, seed=3, mass_spread=0.5, fixed="boundary")
    assert len(block.force_terms[0].pairs) > 100_000
    result = analyze_scene(block, methods=["symplectic_euler"])
    bound = analyze_scene(block, methods=["symplectic_euler"], bound="gershgorin")
    assert result.method == "lanczos" and not result.complete
    assert 0 < result.omega_max <= bound.omega_max_bound
    assert 0 < bound.stable_step["symplectic_euler"] <= result.stable_step["symplectic_euler"]
    assert result.ill_posed == 0 and result.limited_by == "springs"


def test_analysis_about_the_rest_state_of_a_hanging_chain():
    base = chain(4, k=50.0, mass=0.1, dimension=2, gravity=[0.0, -9.81])
    rest = static_equilibrium(base)
    np.testing.assert_allclose(base.forces(rest)[~base.fixed], 0.0, atol=1e-9)
    assert np.all(rest[1:-1, 1] < 0)  # it sags
    about_rest = analyze_scene(base, about="rest", methods=[])
    about_start = analyze_scene(base, methods=[])
    # at the start the unstretched chain has zero transverse stiffness (free); sagged, it is taut
    assert about_start.regime_counts["free"] == 4
    assert about_rest.regime_counts["undamped"] == 8 and about_rest.regime_counts["free"] == 0


def test_rest_state_of_a_free_body_is_an_error():
    base = chain(3, k=1.0, fixed_ends=False, dimension=2)
    with pytest.raises(InvalidParameterError, match="no static equilibrium"):
        static_equilibrium(base.replace(force_terms=(*base.force_terms, Gravity([0.0, -1.0]))))


def test_analysis_results_are_frozen_and_options_validated():
    result = analyze_scene(chain(2, k=1.0), methods=[])
    with pytest.raises(AttributeError):
        result.omega_max = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        result.a_x[0] = 1.0
    with pytest.raises(UnknownMethodError):
        analyze_scene(chain(2, k=1.0), methods=["leapfrog9"])
    with pytest.raises(UnknownMethodError):
        analyze_scene(chain(2, k=1.0), bound="exact")
    with pytest.raises(InvalidParameterError):
        analyze_scene(chain(2, k=1.0), dense_limit=-1)


def test_fully_pinned_scene_has_no_modes():
    result = analyze_scene(Scene(np.zeros((2, 2)), 1.0, fixed=[0, 1]), methods=["rk4"])
    assert (
        result.a_x.size == 0 and math.isinf(result.stable_step["rk4"]) and result.limited_by is None
    )


@pytest.mark.parametrize(
    "c, drag",
    [(0.0, 0.0), (0.1, 0.0), (3.0, 0.5)],
    ids=["undamped", "stiffness-proportional", "springs-and-drag"],
)
def test_sparse_step_never_exceeds_the_dense_limit_on_a_cloth(c, drag):
    # a 20 × 20 cloth: 1194 free coordinates, small enough for the dense analysis (every
    # mode), large enough for a clustered top of the spectrum (Lanczos stops at a residual)
    cloth = grid(20, 20, k=100.0, c=c, drag=drag)
    dense = analyze_scene(cloth)
    sparse = analyze_scene(cloth, dense_limit=0)
    assert dense.complete and sparse.method == "lanczos"
    # the independent reference: LAPACK on the dense mass-scaled stiffness
    f_x, _ = cloth.jacobians()
    free = cloth.free_dofs
    mass = np.repeat(cloth.masses, cloth.positions.shape[1])[free]
    stiffness = -f_x.toarray()[np.ix_(free, free)] / np.sqrt(np.outer(mass, mass))
    top = scipy.linalg.eigvalsh(stiffness)[-1]
    assert dense.omega_max == pytest.approx(math.sqrt(top), rel=1e-12)
    assert sparse.omega_max == pytest.approx(math.sqrt(top), rel=1e-9)
    # the candidate modes carry an upper value of ω_max², never a lower one
    assert -sparse.a_x.min() >= top * (1 + 1e-14)
    for method in METHODS:
        # never above the true limit (to round-off), and within Lanczos's tolerance of it
        assert_step_within_lanczos_tolerance(
            sparse.stable_step[method], dense.stable_step[method], method
        )


def test_stiffness_proportional_damping_is_recognized_and_nothing_else():
    from dampstab.particles._candidates import _proportional_factor

    rng = np.random.default_rng(4)
    base = scipy.sparse.random(40, 40, density=0.1, random_state=rng)
    stiffness = scipy.sparse.csr_matrix(base @ base.T)
    alpha, difference = _proportional_factor(0.37 * stiffness, stiffness)
    assert alpha == pytest.approx(
        0.37, rel=1e-15
    ) and difference <= 1e-14 * scipy.sparse.linalg.norm(stiffness)
    drag = 0.37 * stiffness + 1e-3 * scipy.sparse.identity(40, format="csr")
    assert _proportional_factor(drag, stiffness) is None
    assert _proportional_factor(-0.37 * stiffness, stiffness) is None  # negative damping
    assert _proportional_factor(stiffness, 0 * stiffness) is None


def test_step_for_matches_a_fresh_analysis():
    scene = chain(6, k=2.0, c=0.3, mass=0.5)
    analysis = analyze_scene(scene, methods=[])
    for params in ({"beta": 1 / 6, "gamma": 0.5}, {"beta": 0.0, "gamma": 0.5}):
        fresh = analyze_scene(scene, methods={"newmark": params}).stable_step["newmark"]
        assert analysis.step_for("newmark", **params) == fresh
    assert analysis.step_for("rk4") == analyze_scene(scene, methods=["rk4"]).stable_step["rk4"]
    with pytest.raises(UnknownMethodError):
        analysis.step_for("leapfrog9")


# --------------------------------------------------------------------------------------------
# the sparse eigen-solver and the assembly it runs on
# --------------------------------------------------------------------------------------------


def _mass_scaled_stiffness(scene: Scene) -> scipy.sparse.csr_matrix:
    f_x, _ = scene.jacobians()
    free = scene.free_dofs
    mass = np.repeat(scene.masses, scene.positions.shape[1])[free]
    scale = scipy.sparse.diags(1.0 / np.sqrt(mass))
    return scipy.sparse.csr_matrix(-(scale @ f_x[free][:, free] @ scale))


def _sparse_test_matrices() -> dict[str, scipy.sparse.csr_matrix]:
    rng = np.random.default_rng(21)
    base = scipy.sparse.random(300, 300, density=0.02, random_state=rng)
    indefinite = scipy.sparse.csr_matrix(base + base.T)
    # an exactly double top eigenvalue: two uncoupled copies of one chain
    chain_k = _mass_scaled_stiffness(chain(150, k=3.0, mass=0.7))
    double = scipy.sparse.csr_matrix(scipy.sparse.block_diag([chain_k, chain_k]))
    return {
        # 30 × 30 cloth: clustered top (near-degenerate pairs), a third of the rows empty
        "cloth": _mass_scaled_stiffness(grid(30, 30, k=100.0, c=0.1)),
        "random network": _mass_scaled_stiffness(random_block(400, k=2.0, seed=5)),
        "compressed network": _mass_scaled_stiffness(random_block(300, prestrain=0.2, seed=6)),
        "indefinite": indefinite,
        "double top": double,
    }


@pytest.mark.parametrize("name", sorted(_sparse_test_matrices()))
def test_lanczos_top_brackets_the_largest_eigenvalue(name):
    from dampstab.particles._lanczos import LANCZOS_RTOL, _lanczos_top

    matrix = _sparse_test_matrices()[name]
    exact = scipy.linalg.eigvalsh(matrix.toarray())[-1]  # independent: LAPACK, dense
    start = np.random.default_rng(0).standard_normal(matrix.shape[0])
    theta, vector, residual, converged = _lanczos_top(matrix, start, LANCZOS_RTOL)
    assert converged and np.linalg.norm(vector) == pytest.approx(1.0, rel=1e-14)
    # θ is the Rayleigh quotient and the residual an explicit one: recompute both
    assert theta == pytest.approx(vector @ (matrix @ vector), rel=1e-14, abs=1e-300)
    assert residual == pytest.approx(
        np.linalg.norm(matrix @ vector - theta * vector), rel=1e-10, abs=1e-300
    )
    assert residual <= LANCZOS_RTOL * abs(theta)
    # a lower bound of λ_max, and θ + ‖r‖ an upper one within the tolerance
    scale = abs(exact)
    assert theta <= exact + 1e-14 * scale
    assert exact <= theta + residual + 1e-14 * scale
    assert theta + residual <= exact + 2 * LANCZOS_RTOL * scale


def test_lanczos_top_stops_exactly_on_an_invariant_subspace():
    from dampstab.particles._lanczos import _lanczos_top

    matrix = scipy.sparse.diags(np.arange(1.0, 201.0), format="csr")
    start = np.zeros(200)
    start[[3, 9, 50]] = [1.0, -2.0, 0.5]  # spans a 3-dimensional invariant subspace
    theta, vector, residual, converged = _lanczos_top(matrix, start, 1e-6)
    assert converged and theta == pytest.approx(51.0, rel=1e-14) and residual <= 1e-12
    assert abs(vector[50]) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("largest", [True, False], ids=["largest", "smallest"])
def test_extreme_eigenpair_skips_empty_rows(largest):
    from dampstab.particles._lanczos import (
        LANCZOS_LOW_RTOL,
        LANCZOS_RTOL,
        _extreme_eigenpair,
        _principal_submatrix,
    )

    cloth = _mass_scaled_stiffness(grid(12, 12, k=10.0, c=0.0))  # z rows and columns empty
    empty = np.flatnonzero(np.diff(cloth.indptr) == 0)
    assert empty.size == cloth.shape[0] // 3
    active = np.flatnonzero(np.diff(cloth.indptr))
    np.testing.assert_array_equal(
        _principal_submatrix(cloth, active).toarray(), cloth[active][:, active].toarray()
    )
    spectrum = scipy.linalg.eigvalsh(cloth.toarray())
    # the empty rows are exact zeros, the top and the bottom of the spectrum here
    for matrix, sign in ((cloth, 1.0), (scipy.sparse.csr_matrix(-cloth), -1.0)):
        value, vector, residual, certified = _extreme_eigenpair(matrix, largest=largest)
        assert certified
        assert np.linalg.norm(vector) == pytest.approx(1.0, rel=1e-12)
        assert np.linalg.norm(matrix @ vector - value * vector) <= residual + 1e-12
        expected = (sign * spectrum).max() if largest else (sign * spectrum).min()
        rtol = LANCZOS_RTOL if largest else 2 * LANCZOS_LOW_RTOL
        assert value == pytest.approx(expected, abs=rtol * np.abs(spectrum).max())


def _reference_pair_assembly(first, second, blocks, n, sign):
    """The pair Jacobian entry by entry, with Python loops (independent of the vectorized code)."""
    d = blocks.shape[1]
    out = np.zeros((n * d, n * d))
    for i, j, block in zip(first, second, blocks, strict=True):
        for row, col, factor in ((i, i, sign), (i, j, -sign), (j, i, -sign), (j, j, sign)):
            out[row * d : (row + 1) * d, col * d : (col + 1) * d] += factor * block
    return out


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("antisymmetric", [True, False])
def test_pair_block_assembly_against_a_loop(dim, antisymmetric):
    from dampstab.particles.forces import assemble_pair_blocks

    rng = np.random.default_rng(dim)
    n, m = 30, 120
    first, second = rng.integers(0, n, m), rng.integers(0, n, m)
    first[:4] = second[:4]  # a particle paired with itself
    first[4:10], second[4:10] = first[10:16], second[10:16]  # repeated pairs
    second[-3:] = first[-3:] + 0  # more self pairs at the end
    blocks = rng.standard_normal((m, dim, dim))
    matrix = assemble_pair_blocks(first, second, blocks, n, antisymmetric_pair=antisymmetric)
    assert scipy.sparse.issparse(matrix) and matrix.format == "csr"
    assert matrix.has_canonical_format
    sign = -1.0 if antisymmetric else 1.0
    np.testing.assert_allclose(
        matrix.toarray(), _reference_pair_assembly(first, second, blocks, n, sign), atol=1e-13
    )
    # only particles in some pair have stored entries
    lonely = np.setdiff1d(np.arange(n), np.concatenate([first, second]))
    rows = np.repeat(np.arange(n * dim), np.diff(matrix.indptr))
    assert not np.isin(rows // dim, lonely).any()
    empty = assemble_pair_blocks(
        np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp), np.zeros((0, dim, dim)), 4
    )
    assert empty.shape == (4 * dim, 4 * dim) and empty.nnz == 0


def test_lanczos_top_resolves_a_zero_top_eigenvalue():
    from dampstab.particles._lanczos import LANCZOS_RTOL, _lanczos_top
    from dampstab.particles.analysis import ZERO_RTOL

    # −(stiffness) of a free chain: eigenvalues ≤ 0, the top one (the rigid translation) 0
    free_chain = _mass_scaled_stiffness(chain(60, k=2.0, fixed_ends=False))
    matrix = scipy.sparse.csr_matrix(-free_chain)
    start = np.random.default_rng(3).standard_normal(matrix.shape[0])
    theta, vector, residual, converged = _lanczos_top(matrix, start, LANCZOS_RTOL)
    scale = np.abs(scipy.linalg.eigvalsh(matrix.toarray())).max()
    assert converged and abs(theta) <= ZERO_RTOL * scale
    assert residual <= LANCZOS_RTOL * ZERO_RTOL * 4 * scale
    np.testing.assert_allclose(np.abs(vector), 1 / math.sqrt(matrix.shape[0]), rtol=1e-3)


# --------------------------------------------------------------------------------------------
# the sparse estimate far from unit scale (the slower rate ~1e-160 in the time unit)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "k, c",
    [(1e-160, 1.0), (1e-300, 1.0), (1e150, 1.0), (1.0, 1e-300), (1.0, 1e80), (1.0, 1e150)],
)
def test_sparse_estimate_of_a_chain_far_from_unit_scale(k, c):
    # the time unit follows the faster rate (here often the damping), so the other one is
    # ~1e-160 in it: Lanczos must scale its operator itself (it reported ω_max 27 % low)
    scene = chain(400, k=k, c=c, mass=1.0)
    methods = ["symplectic_euler", "rk4", "forward_euler", "verlet"]
    sparse = analyze_scene(scene, methods=methods, dense_limit=10)
    dense = analyze_scene(scene, methods=methods)
    exact = chain_frequencies(400, k, 1.0)[-1]
    assert sparse.method == "lanczos" and dense.method == "dense-modal"
    assert sparse.omega_max == pytest.approx(exact, rel=1e-9, abs=0)
    assert dense.omega_max == pytest.approx(exact, rel=1e-12, abs=0)
    # the candidate modes carry an upper value of ω_max², never a lower one
    assert -sparse.a_x.min() >= exact**2 * (1 - 1e-14)
    for method in methods:
        assert_step_within_lanczos_tolerance(
            sparse.stable_step[method], dense.stable_step[method], method
        )


def _failing_lanczos(matrix, start, tol, **_):
    """A stand-in for _lanczos_top that never converges: the fallback must take over."""
    vector = start / np.linalg.norm(start)
    return math.nan, vector, math.inf, False


@pytest.mark.parametrize("k", [1.0, 1e-160])
def test_arpack_fallback_is_held_to_the_lanczos_tolerance(monkeypatch, k):

    returned = []
    arpack_top = _lanczos._arpack_top

    def spy(matrix, start, tol, *, largest):
        theta, vector, residual = arpack_top(matrix, start, tol, largest=largest)
        # recompute the residual independently, on the (unit-size) operator ARPACK saw
        explicit = np.linalg.norm(matrix @ vector - theta * vector)
        returned.append((theta, residual, explicit, tol))
        return theta, vector, residual

    scene = chain(400, k=k, c=1.0, mass=1.0)
    methods = ["symplectic_euler", "rk4"]
    dense = analyze_scene(scene, methods=methods)
    monkeypatch.setattr(_lanczos, "_lanczos_top", _failing_lanczos)
    monkeypatch.setattr(_lanczos, "_arpack_top", spy)
    sparse = analyze_scene(scene, methods=methods, dense_limit=10)
    assert returned  # the fallback ran
    for theta, residual, explicit, tol in returned:
        assert residual == pytest.approx(explicit, rel=1e-8, abs=0)
        assert residual <= tol * abs(theta)  # certified: the result stays a Lanczos estimate
    assert sparse.method == "lanczos" and sparse.omega_max_bound is None
    exact = chain_frequencies(400, k, 1.0)[-1]
    assert sparse.omega_max == pytest.approx(exact, rel=1e-9, abs=0)
    for method in methods:
        assert_step_within_lanczos_tolerance(
            sparse.stable_step[method], dense.stable_step[method], method
        )


def _rayleigh_of_start(matrix, start, tol, *, largest):
    """A stand-in for _arpack_top: the start's Rayleigh pair, far from converged."""
    vector = start / np.linalg.norm(start)
    image = matrix @ vector
    theta = float(vector @ image)
    return theta, vector, float(np.linalg.norm(image - theta * vector))


@pytest.mark.parametrize("k", [1.0, 1e-160])
def test_uncertified_eigenpair_falls_back_to_the_gershgorin_bound(monkeypatch, k):

    block = random_block(300, k=4.0 * k, c=0.05 * math.sqrt(k), seed=8, fixed="boundary")
    methods = ["symplectic_euler", "rk4"]
    dense = analyze_scene(block, methods=methods)
    guaranteed = analyze_scene(block, methods=methods, bound="gershgorin")
    monkeypatch.setattr(_lanczos, "_lanczos_top", _failing_lanczos)
    monkeypatch.setattr(_lanczos, "_arpack_top", _rayleigh_of_start)
    fallback = analyze_scene(block, methods=methods, dense_limit=0)
    # flagged as the Gershgorin bound, never as an (uncertified) Lanczos estimate
    assert fallback.method == "gershgorin" and not fallback.complete
    assert fallback.omega_max_bound >= dense.omega_max
    assert fallback.omega_max_bound == pytest.approx(guaranteed.omega_max_bound, rel=1e-14, abs=0)
    for method in methods:
        assert fallback.stable_step[method] <= dense.stable_step[method] * (1 + 1e-12)
        assert fallback.stable_step[method] == pytest.approx(
            guaranteed.stable_step[method], rel=1e-12, abs=0
        )


@pytest.mark.parametrize("largest", [True, False], ids=["largest", "smallest"])
def test_uncertified_extreme_eigenpair_returns_a_guaranteed_interval(monkeypatch, largest):

    monkeypatch.setattr(_lanczos, "_lanczos_top", _failing_lanczos)
    monkeypatch.setattr(_lanczos, "_arpack_top", _rayleigh_of_start)
    unit = _sparse_test_matrices()["compressed network"]  # indefinite: λ_min < 0 < λ_max
    spectrum = scipy.linalg.eigvalsh(unit.toarray())  # independent: LAPACK, dense
    for scale in (1.0, 1e-200):
        value, vector, residual, certified = _lanczos._extreme_eigenpair(
            scipy.sparse.csr_matrix(unit * scale), largest=largest
        )
        assert not certified and residual > 0 and np.linalg.norm(vector) == pytest.approx(1.0)
        # the interval [θ − r, θ + r] holds the extreme eigenvalue: Gershgorin guarantees it
        if largest:
            assert value <= spectrum[-1] * scale * (1 + 1e-14) <= value + residual
        else:
            assert value - residual <= spectrum[0] * scale * (1 - 1e-14)


@pytest.mark.parametrize("scale", [1.0, 1e-300, 1e-160, 1e150])
def test_extreme_eigenpair_at_any_scale_and_its_residual_does_not_underflow(scale):
    from dampstab.particles._lanczos import LANCZOS_RTOL, _extreme_eigenpair

    # the second difference, whose top eigenvalue is 4 sin²(nπ/(2(n+1))) (Strang, §8.1)
    n = 500
    unit = scipy.sparse.diags(
        [-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr"
    )
    exact = 4 * math.sin(n * math.pi / (2 * (n + 1))) ** 2
    matrix = unit * scale
    value, vector, residual, certified = _extreme_eigenpair(matrix, largest=True)
    # at 1e-300 the residual's squares (≈ 1e-614) underflow: np.linalg.norm read 0
    assert certified and 0 < residual <= LANCZOS_RTOL * value
    # the same residual recomputed on 2^e·A, a power of two away (exact): no underflow there
    factor = 2.0 ** -math.frexp(scale)[1]
    explicit = np.linalg.norm((matrix * factor) @ vector - (value * factor) * vector) / factor
    assert residual == pytest.approx(explicit, rel=1e-6, abs=0)
    assert value / scale == pytest.approx(exact, rel=1e-9, abs=0)
    assert value / scale <= exact * (1 + 1e-14)
    assert exact <= (value + residual) / scale * (1 + 1e-14)


@pytest.mark.parametrize("scale", [1.0, 1e-300, 1e-160, 1e150, 1e300])
def test_norm_neither_underflows_nor_overflows(scale):
    import mpmath

    from dampstab.particles._modes import _norm

    vector = np.random.default_rng(7).standard_normal(1000)
    with mpmath.workdps(30):
        expected = mpmath.sqrt(mpmath.fsum(mpmath.mpf(float(x)) ** 2 for x in vector))
        expected = float(expected * mpmath.mpf(scale))
    assert _norm(vector * scale) == pytest.approx(expected, rel=1e-14, abs=0)
    assert _norm(np.zeros(3)) == 0.0 and _norm(np.zeros(0)) == 0.0


@pytest.mark.parametrize("scale", [1.0, 1e-160, 1e-300, 1e150])
def test_proportional_damping_is_recognized_at_any_scale(scale):
    from dampstab.particles._candidates import _proportional_factor

    stiffness = _mass_scaled_stiffness(chain(50, k=3.0, mass=0.7)) * scale
    alpha, difference = _proportional_factor(0.37 * stiffness * (1 / scale), stiffness)
    assert alpha == pytest.approx(0.37 / scale, rel=1e-14, abs=0)
    assert difference <= 1e-14 * (0.37 / scale) * np.max(np.abs(stiffness.data)) * 50


def test_damping_ratio_beyond_the_float_range_is_treated_on_its_own():
    # C̃ = αK̃ with α > 1.8e308 cannot be represented: the damping is analyzed by itself,
    # with no OverflowError, on the sparse and the guaranteed paths alike
    from dampstab.particles._candidates import _proportional_factor

    unit = _mass_scaled_stiffness(chain(50, k=3.0, mass=0.7))
    assert _proportional_factor(unit * 1e110, unit * 1e-200) is None  # α = 1e310
    for c in (1e154, 1e160):
        for bound in ("lanczos", "gershgorin"):
            result = analyze_scene(chain(60, k=1.0, c=c, mass=1.0), bound=bound, dense_limit=10)
            dense = analyze_scene(chain(60, k=1.0, c=c, mass=1.0))
            assert result.omega_max == pytest.approx(dense.omega_max, rel=1e-6, abs=0)
            step = result.stable_step["symplectic_euler"]
            assert 0 < step <= dense.stable_step["symplectic_euler"] * (1 + 1e-12)


# --------------------------------------------------------------------------------------------
# the large-scene fast paths: stored Lanczos basis, threaded mat-vec, in-place scalings
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(_sparse_test_matrices()))
@pytest.mark.parametrize(
    "budget_rows", [0, 1, 5], ids=["replay", "one row stored", "basis overflows"]
)
def test_stored_basis_and_replayed_ritz_vectors_agree(monkeypatch, name, budget_rows):

    matrix = _sparse_test_matrices()[name]
    start = np.random.default_rng(3).standard_normal(matrix.shape[0])
    stored = _lanczos._lanczos_top(matrix, start, _lanczos.LANCZOS_RTOL)
    monkeypatch.setattr(_lanczos, "LANCZOS_BASIS_BYTES", budget_rows * 8 * matrix.shape[0])
    replayed = _lanczos._lanczos_top(matrix, start, _lanczos.LANCZOS_RTOL)
    assert stored[3] and replayed[3]
    scale = abs(scipy.linalg.eigvalsh(matrix.toarray())[-1])
    assert replayed[0] == pytest.approx(stored[0], rel=1e-12, abs=1e-14 * scale)
    # the same Ritz vector: the same recurrence, summed in another order
    np.testing.assert_allclose(replayed[1], stored[1], atol=1e-9)


@pytest.mark.parametrize(
    "values",
    [
        [-3.0, 1.0],  # the largest magnitude is the smallest value
        [0.5, -0.25],
        [-1e-310],  # subnormal
        [1e308, -1.7e308],
        [2.0**-1074, -(2.0**-1074)],
        [-0.0, 0.0],
        [np.nan, 1.0],
        [1.0, -np.inf],
        [],
        np.array([1, 2], dtype=np.uint8),  # −min wraps for unsigned integers
        np.array([-128, 3], dtype=np.int8),
        np.array([True, False]),
    ],
)
def test_unit_scale_exponent_brings_the_largest_magnitude_to_one_half_or_more(values):

    values = np.asarray(values, dtype=None if isinstance(values, np.ndarray) else float)
    exponent = _modes._unit_scale_exponent(values)
    with np.errstate(invalid="ignore"):
        largest = float(np.max(np.abs(values.astype(float)))) if values.size else 0.0
    if not (math.isfinite(largest) and largest > 0):
        assert exponent == 0
    else:  # the reference: |values| formed explicitly, and frexp's exact power of two
        assert 0.5 <= math.ldexp(largest, exponent) < 1.0


@pytest.mark.parametrize("threads", [2, 3])
def test_row_split_mat_vec_is_the_serial_one_bit_for_bit(monkeypatch, threads):
    import dampstab

    monkeypatch.setattr(_lanczos, "PARALLEL_MIN_ENTRIES", 1)
    previous = dampstab.set_num_threads(threads)
    try:
        rng = np.random.default_rng(4)
        matrix = scipy.sparse.random(501, 501, density=0.03, random_state=rng, format="csr")
        matrix = scipy.sparse.csr_matrix(matrix.multiply(rng.standard_normal(matrix.shape)))
        matrix.indptr[:] = np.minimum(matrix.indptr, matrix.indptr[-40])  # 40 empty last rows
        matrix = scipy.sparse.csr_matrix(
            (matrix.data[: matrix.indptr[-1]], matrix.indices[: matrix.indptr[-1]], matrix.indptr),
            shape=matrix.shape,
        )
        vector = rng.standard_normal(501)
        split = _lanczos._RowSplit(matrix)
        assert len(split._blocks) == threads
        np.testing.assert_array_equal(split @ vector, matrix @ vector)
        empty = scipy.sparse.csr_matrix((7, 7))
        np.testing.assert_array_equal(_lanczos._RowSplit(empty) @ np.ones(7), np.zeros(7))
        with pytest.raises(ValueError):  # a worker's error reaches the caller, no hang
            split @ np.ones(500)
    finally:
        dampstab.set_num_threads(previous)


@pytest.mark.parametrize("mass_range", [(0.1, 10.0), (1e-305, 1e-300), (1e300, 1e305)])
def test_mass_scaling_is_exactly_symmetric_and_matches_the_products(monkeypatch, mass_range):
    from dampstab.particles import _linearization

    monkeypatch.setattr(_linearization, "_SCALE_BLOCK", 7)  # many blocks, some splitting no row
    rng = np.random.default_rng(5)
    base = scipy.sparse.random(60, 60, density=0.1, random_state=rng, format="csr")
    symmetric = scipy.sparse.csr_matrix(base + base.T + scipy.sparse.identity(60))
    low, high = np.log10(mass_range[0]), np.log10(mass_range[1])
    masses = 10.0 ** rng.uniform(low, high, 60)
    scale = 1.0 / np.sqrt(masses)
    scaled = _linearization._mass_scaled(symmetric, scale)
    dense = scaled.toarray()
    # the reference: dense products in the other association, s_i · (a_ij · s_j) -- within
    # two roundings of −a_ij (s_i s_j), or of −(a_ij s_i) s_j at the extreme masses
    reference = -(scale[:, None] * (symmetric.toarray() * scale[None, :]))
    assert np.all(np.isfinite(dense))
    np.testing.assert_allclose(dense, reference, rtol=4e-16, atol=0)
    if mass_range == (0.1, 10.0):
        np.testing.assert_array_equal(dense, dense.T)  # s_i s_j: one factor for both
    assert scaled.nnz == symmetric.nnz and symmetric.data is not scaled.data  # a copy


def test_times_scales_by_the_product_or_in_turn():
    from dampstab.particles._linearization import _times

    matrix = scipy.sparse.csr_matrix(np.array([[3.0, 0.0], [1e300, 2.0**-1000]]))
    tau = 2.0**-600  # τ² = 2^-1200 is below the float range: two passes, (a·τ)·τ
    expected = (matrix.toarray() * tau) * tau
    scaled = _times(scipy.sparse.csr_matrix(matrix, copy=True), tau, tau)
    np.testing.assert_array_equal(scaled.toarray(), expected)
    tau = 2.0**-3  # a normal τ²: one pass, the same numbers (powers of two are exact)
    np.testing.assert_array_equal(
        _times(scipy.sparse.csr_matrix(matrix, copy=True), tau, tau).toarray(),
        (matrix.toarray() * tau) * tau,
    )
    in_place = scipy.sparse.csr_matrix(matrix, copy=True)
    assert _times(in_place, 0.5) is in_place


def test_difference_norm_in_blocks(monkeypatch):
    monkeypatch.setattr(_candidates, "_SCALE_BLOCK", 5)
    rng = np.random.default_rng(7)
    k, c = rng.standard_normal(53), rng.standard_normal(53)
    assert _candidates._difference_norm(c, k, 0.3) == pytest.approx(
        np.linalg.norm(c - 0.3 * k), rel=1e-14
    )


def test_flat_cloth_lanczos_runs_on_its_in_plane_coordinates(monkeypatch):
    """The flat cloth's Jacobians store its out-of-plane entries as explicit zeros; they
    are dropped, so its z rows are empty and left out (a regression: without the symmetric
    part, which had dropped them, the Lanczos ran on every coordinate, 2.25x the entries)."""

    cloth = grid(20, 20, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row")
    sizes = []
    original = _lanczos._lanczos_top

    def spy(matrix, start, tol, **kwargs):
        sizes.append(matrix.shape[0])
        assert np.all(matrix.data != 0)
        return original(matrix, start, tol, **kwargs)

    monkeypatch.setattr(_lanczos, "_lanczos_top", spy)
    result = analyze_scene(cloth, methods=["symplectic_euler"], dense_limit=0)
    assert sizes == [cloth.free_dofs.size * 2 // 3]
    dense = analyze_scene(cloth, methods=["symplectic_euler"])
    assert_step_within_lanczos_tolerance(
        result.stable_step["symplectic_euler"],
        dense.stable_step["symplectic_euler"],
        "symplectic_euler",
        below=1e-6,
    )


def test_certified_scenes_skip_the_symmetric_part_with_the_same_answer(monkeypatch):
    from dampstab.particles import forces

    block = random_block(600, k=3.0, c=0.02, seed=9, mass_spread=0.4, fixed="boundary")
    methods = ["symplectic_euler", "rk4", "newmark"]
    passed, solved = [], []
    sparse_modes, extreme_eigenpair = _candidates._sparse_modes, _candidates._extreme_eigenpair

    def spy_modes(stiffness, *args, **kwargs):
        passed.append(stiffness)
        return sparse_modes(stiffness, *args, **kwargs)

    def spy_eigenpair(matrix, **kwargs):
        solved.append(matrix)
        return extreme_eigenpair(matrix, **kwargs)

    from dampstab.particles import analysis

    monkeypatch.setattr(analysis, "_sparse_modes", spy_modes)  # as analyze_scene calls it
    monkeypatch.setattr(_candidates, "_extreme_eigenpair", spy_eigenpair)
    certified = analyze_scene(block, methods=methods, dense_limit=0)
    assert solved[0] is passed[0]  # K̃ itself went to the eigen-solver: no symmetric part
    monkeypatch.setattr(forces.Springs, "stiffness_is_semidefinite", lambda *args: False)
    general = analyze_scene(block, methods=methods, dense_limit=0)  # symmetrized, low searched
    assert solved[1] is not passed[1]
    dense = analyze_scene(block, methods=methods)
    assert certified.omega_max == pytest.approx(general.omega_max, rel=1e-12)
    for method in methods:
        assert certified.stable_step[method] == pytest.approx(general.stable_step[method], rel=1e-9)
        assert_step_within_lanczos_tolerance(
            certified.stable_step[method], dense.stable_step[method], method, below=1e-6
        )


@pytest.mark.parametrize("exponent", [-200, -100, 0, 100])
def test_smallest_eigenvalue_below_a_zero_top_at_any_scale(exponent):
    """``top = 0`` (the empty rows' exact zero is the largest eigenvalue) with a negative
    definite block of size 2^exponent: the shift of ``σI − A`` must be of the block's own
    scale -- an absolute 1 rounded a 1e-30 block's spectrum away (a review's finding)."""
    from dampstab.particles._lanczos import LANCZOS_LOW_RTOL, _extreme_eigenpair

    n = 50
    laplacian = scipy.sparse.diags(
        [-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr"
    )
    matrix = scipy.sparse.csr_matrix(-(2.0**exponent) * laplacian)
    exact = scipy.linalg.eigvalsh(matrix.toarray())[0]  # independent: LAPACK, dense
    value, vector, residual, certified = _extreme_eigenpair(matrix, largest=False, top=0.0)
    assert certified
    assert value == pytest.approx(exact, rel=2 * LANCZOS_LOW_RTOL)
    assert residual <= 4 * LANCZOS_LOW_RTOL * abs(exact)


def test_tiny_negative_stiffness_reads_ill_posed_in_the_sparse_analysis_too():
    from dampstab.particles.forces import Force

    class AntiAnchor(Force):
        """``F_i = +k (x_i − x0_i)`` on the first half of the particles: ill-posed."""

        type_name = "anti_anchor_test"

        def __init__(self, x0, k):
            self.x0, self.k, self.name = x0, k, "anti"

        def evaluate(self, x, v, masses):
            force = np.zeros_like(x)
            half = len(x) // 2
            force[:half] = self.k * (x[:half] - self.x0[:half])
            return force

        def jacobians(self, x, v, masses):
            n, d = x.shape
            diagonal = np.zeros(n * d)
            diagonal[: (n // 2) * d] = self.k
            return scipy.sparse.diags(diagonal, format="csr"), scipy.sparse.csr_matrix((n * d,) * 2)

        @classmethod
        def from_config(cls, table, *, scene_info):  # pragma: no cover - not in files
            raise NotImplementedError

    x = np.arange(40, dtype=float)[:, None]
    scene = Scene(x, 1.0, [AntiAnchor(x.copy(), 1e-30), LinearDrag(k=1.0, name="drag")])
    sparse = analyze_scene(scene, methods=["symplectic_euler"], dense_limit=0)
    dense = analyze_scene(scene, methods=["symplectic_euler"])
    assert dense.ill_posed == 20 and sparse.ill_posed >= 1
    assert np.max(sparse.a_x) == pytest.approx(1e-30, rel=1e-3)  # the fastest growth, found
