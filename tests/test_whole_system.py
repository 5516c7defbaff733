"""The scene's stable step is a guarantee (issue 17): never above the whole system's limit.

The references are the whole-system amplification matrices (or their companion forms) of
the linearized scene, written out here from the textbook recurrences -- not taken from
dampstab -- and, for every registry method, the method's own step on the unit states.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

from dampstab import integrators
from dampstab.particles import AnchorSprings, LinearDrag, Scene, Springs, load_scene
from dampstab.particles._candidates import _proportional_factor
from dampstab.particles._whole_system import (
    Enclosure,
    _steps,
    enclosure_lower_bound,
    enclosure_of,
    spectral_radius,
)
from dampstab.particles.analysis import analyze_scene
from dampstab.regimes import Regime, classify

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
METHODS = sorted(integrators.METHODS)
TOL = 1e-8  # ρ ≤ 1 + TOL is stable: undamped roots sit on the unit circle


def damped_network(seed: int = 3) -> Scene:
    """A 2-D spring network with dashpots on some springs and drag on some particles:
    non-modal damping (K̃C̃ ≠ C̃K̃), symmetric positive semidefinite K̃ and C̃ at rest."""
    rng = np.random.default_rng(seed)
    side = 5
    xs, ys = np.meshgrid(np.arange(side, dtype=float), np.arange(side, dtype=float))
    x = np.column_stack([xs.ravel(), ys.ravel()]) + 0.05 * rng.standard_normal((side * side, 2))
    pairs = []
    for i in range(side):
        for j in range(side):
            p = i * side + j
            if j + 1 < side:
                pairs.append((p, p + 1))
            if i + 1 < side:
                pairs.append((p, p + side))
            if i + 1 < side and j + 1 < side:
                pairs.append((p, p + side + 1))
    pairs = np.array(pairs)
    rest = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    k = rng.uniform(20.0, 80.0, len(pairs))
    c = np.where(rng.random(len(pairs)) < 0.4, rng.uniform(0.5, 2.0, len(pairs)), 0.0)
    drag = np.where(rng.random(side * side) < 0.5, rng.uniform(0.5, 3.0, side * side), 0.0)
    masses = rng.uniform(0.5, 2.0, side * side)
    return Scene(
        x,
        masses,
        [Springs(pairs, k=k, c=c, rest_length=rest, name="springs"), LinearDrag(drag, name="air")],
        fixed=[0, side - 1],
    )


def linearization(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """``A_x = M^-1 F_x``, ``A_v = M^-1 F_v`` over the free coordinates, dense."""
    free = scene.free_dofs
    f_x, f_v = (j.toarray()[np.ix_(free, free)] for j in scene.jacobians())
    inverse_mass = 1.0 / scene.mass_vector[free][:, None]
    return inverse_mass * f_x, inverse_mass * f_v


def symplectic_euler_radius(a_x: np.ndarray, a_v: np.ndarray, h: float) -> float:
    # v' = v + h (A_x x + A_v v), x' = x + h v'
    eye = np.eye(a_x.shape[0])
    g = np.block([[eye + h * h * a_x, h * (eye + h * a_v)], [h * a_x, eye + h * a_v]])
    return float(np.abs(np.linalg.eigvals(g)).max())


def newmark_radius(a_x: np.ndarray, a_v: np.ndarray, h: float, beta: float, gamma: float) -> float:
    # Newmark's method as a three-term recurrence in x (Hughes, "The Finite Element Method",
    # 2000, §9.1.2, with M = I, C = −A_v, K = −A_x):
    # (I + γhC + βh²K) x₊ + (−2I + (1−2γ)hC + (½−2β+γ)h²K) x + (I − (1−γ)hC + (½+β−γ)h²K) x₋ = 0
    eye = np.eye(a_x.shape[0])
    stiff, damp = -a_x, -a_v
    lead = eye + gamma * h * damp + beta * h * h * stiff
    mid = -2 * eye + (1 - 2 * gamma) * h * damp + (0.5 - 2 * beta + gamma) * h * h * stiff
    last = eye - (1 - gamma) * h * damp + (0.5 + beta - gamma) * h * h * stiff
    companion = np.block(
        [[-np.linalg.solve(lead, mid), -np.linalg.solve(lead, last)], [eye, 0 * eye]]
    )
    return float(np.abs(np.linalg.eigvals(companion)).max())


SCENES = {
    "sph_column": lambda: load_scene(EXAMPLES / "sph_column.toml"),
    "damped_network": damped_network,
    "tethered_chain": lambda: load_scene(EXAMPLES / "tethered_chain.toml"),
}


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene_and_analysis(request):
    scene = SCENES[request.param]()
    return request.param, scene, analyze_scene(scene)


def test_hand_written_symplectic_euler_and_newmark_limits(scene_and_analysis) -> None:
    name, scene, analysis = scene_and_analysis
    assert analysis.modal is False and analysis.method == "dense-qep", name
    a_x, a_v = linearization(scene)
    step = analysis.stable_step["symplectic_euler"]
    assert analysis.step_kind["symplectic_euler"] == "exact"
    assert symplectic_euler_radius(a_x, a_v, step) <= 1 + TOL
    assert symplectic_euler_radius(a_x, a_v, 1.02 * step) > 1 + TOL  # within 2 % below
    for method, beta in (("central_difference", 0.0), ("newmark_linear", 1 / 6)):
        step = analysis.stable_step[method]
        assert analysis.step_kind[method] == "exact"
        assert newmark_radius(a_x, a_v, step, beta, 0.5) <= 1 + TOL, (name, method)
        assert newmark_radius(a_x, a_v, 1.02 * step, beta, 0.5) > 1 + TOL, (name, method)


@pytest.mark.parametrize("method", METHODS)
def test_every_method_is_stable_at_and_below_its_reported_step(scene_and_analysis, method) -> None:
    name, scene, analysis = scene_and_analysis
    step = analysis.stable_step[method]
    assert analysis.step_kind[method] == "exact", (name, method)
    a_x, a_v = linearization(scene)
    integrator = integrators.get(method)
    if step == 0:  # no stable step (forward Euler on a nearly undamped mode): tiny steps grow
        assert spectral_radius(integrator, a_x, a_v, 1e-4 / analysis.omega_max) > 1 + TOL
        return
    probes = [step] if math.isfinite(step) else [10.0**e / analysis.omega_max for e in range(4)]
    for factor in (1.0, 0.7, 0.3, 0.05):
        for h in probes:
            assert spectral_radius(integrator, a_x, a_v, factor * h) <= 1 + TOL, (name, method)
    if math.isfinite(step):
        assert spectral_radius(integrator, a_x, a_v, 1.02 * step) > 1 + TOL, (name, method)


def test_the_sparse_path_gives_a_proven_lower_bound() -> None:
    scene = damped_network()
    dense = analyze_scene(scene)
    sparse = analyze_scene(scene, dense_limit=0)
    assert sparse.method == "lanczos" and not sparse.complete
    a_x, a_v = linearization(scene)
    for method in METHODS:
        step, exact = sparse.stable_step[method], dense.stable_step[method]
        # a bound of inf is the limit itself (stable at every step, by the theorem)
        expected_kind = "exact" if math.isinf(step) else "lower bound"
        assert sparse.step_kind[method] == expected_kind, method
        assert step <= exact * (1 + 1e-9), method
        if math.isfinite(step) and step > 0:
            integrator = integrators.get(method)
            assert spectral_radius(integrator, a_x, a_v, step) <= 1 + TOL, method


def test_the_old_per_mode_answer_was_above_the_limit() -> None:
    # the motivating case: on the SPH column the decoupled modes' minimum is 0.7 % above the
    # whole system's limit for symplectic Euler, so a run at it diverges
    from dampstab.accuracy import max_stable_step

    scene = load_scene(EXAMPLES / "sph_column.toml")
    analysis = analyze_scene(scene, methods=["symplectic_euler"])
    per_mode = float(np.min(max_stable_step("symplectic_euler", analysis.a_x, analysis.a_v)))
    a_x, a_v = linearization(scene)
    assert symplectic_euler_radius(a_x, a_v, per_mode) > 1 + 1e-6
    assert analysis.stable_step["symplectic_euler"] < per_mode


def test_ill_posed_scenes_say_their_step_is_an_estimate() -> None:
    scene = load_scene(EXAMPLES / "compressed_network.toml")
    analysis = analyze_scene(scene)
    assert analysis.ill_posed > 0
    assert analysis.step_kind["symplectic_euler"] == "estimate"
    assert analysis.step_kind["rk4"] == "exact"  # decoupled by the modes that can be stable


# ---------------------------------------------------------------- regimes of repeated modes


def test_identical_drag_only_coordinates_get_identical_regimes() -> None:
    analysis = analyze_scene(load_scene(EXAMPLES / "tethered_chain.toml"))
    drag_only = np.flatnonzero(analysis.a_x == 0)
    assert drag_only.size == 3
    # (0, −k/m) for drag k = 0.2 on the unit-mass last particle's transverse... each the same
    assert len(set(analysis.regimes[drag_only].tolist())) == 1
    np.testing.assert_allclose(analysis.a_v[drag_only], analysis.a_v[drag_only][0], rtol=1e-12)


def test_every_mode_and_eigenvalue_carries_the_classifier_s_regime(scene_and_analysis) -> None:
    _, _, analysis = scene_and_analysis
    np.testing.assert_array_equal(analysis.regimes, classify(analysis.a_x, analysis.a_v))
    counts = np.bincount(analysis.regimes, minlength=len(Regime))
    assert sum(analysis.regime_counts.values()) == analysis.a_x.size
    for regime in Regime:
        assert analysis.regime_counts[regime.label] == counts[regime]
    # each quadratic eigenvalue reads its mode's regime: twice as many labels, same counts
    eigen_counts = np.bincount(analysis.eigenvalue_regimes, minlength=len(Regime))
    np.testing.assert_array_equal(eigen_counts, 2 * counts)


@pytest.mark.parametrize("copies", [2, 3, 5])
def test_repeated_critically_damped_coordinates_read_critical(copies) -> None:
    # identical critically damped anchors (c = 2√(km)) beside a non-modal pair: the QEP has
    # a defective double root per copy, which LAPACK splits by ~√eps; each copy is one
    # critically damped mode, not a split over-/under-damped pair
    k, m = 4.0, 1.0
    x = np.column_stack([np.arange(copies + 2, dtype=float), np.zeros(copies + 2)])
    anchors = AnchorSprings(
        list(range(copies)), x[:copies], k=k, c=2 * math.sqrt(k * m), name="anchors"
    )
    pair = Springs([[copies, copies + 1]], k=10.0, c=0.3, rest_length=1.0, name="pair")
    drag = LinearDrag([0.0] * copies + [0.7, 0.0], name="air")
    tether = AnchorSprings([copies + 1], x[copies + 1 :], k=3.0, name="tether")
    scene = Scene(x, [m] * copies + [1.0, 2.5], [anchors, pair, drag, tether])
    analysis = analyze_scene(scene, methods=[])
    assert analysis.method == "dense-qep"
    # 2-D: each anchored particle is critical in both directions
    assert analysis.regime_counts["critically-damped"] == 2 * copies


def test_scene_json_states_the_step_kind_and_counts_the_modes(tmp_path) -> None:
    import json
    import subprocess
    import sys
    from collections import Counter

    out = subprocess.run(
        [sys.executable, "-m", "dampstab", "scene", str(EXAMPLES / "tethered_chain.toml")]
        + ["--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    record = json.loads(out.stdout)
    assert set(record["step_kind"]) == set(record["stable_step"])
    assert set(record["step_kind"].values()) <= {"exact", "lower bound", "estimate"}
    counted = Counter(mode["regime"] for mode in record["modes"])
    assert {k: v for k, v in record["regimes"].items() if v} == dict(counted)
    assert record["regimes"]["over-damped"] == 3  # the three drag-only coordinates alike


def small_cloth() -> Scene:
    from dampstab.particles import grid

    return grid(6, 6, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row")


@pytest.mark.parametrize("name", ["small_cloth", *sorted(SCENES)])
def test_scene_stable_step_is_proven_and_within_1e6_of_the_limit(name, monkeypatch) -> None:
    scene = small_cloth() if name == "small_cloth" else SCENES[name]()
    exact = analyze_scene(scene)  # every mode: the reference, computed before the patch
    if name == "small_cloth":
        # a passive (spring) scene is answered from one Lanczos run, no dense eigen-solve
        import dampstab.particles.analysis as analysis_module

        def refuse(*args, **kwargs):
            raise AssertionError("dense eigen-solve")

        monkeypatch.setattr(analysis_module, "_dense_modal_modes", refuse)
        monkeypatch.setattr(analysis_module, "_dense_quadratic_modes", refuse)
    a_x, a_v = linearization(scene)
    for method in METHODS:
        step, limit = scene.stable_step(method), exact.stable_step[method]
        assert exact.step_kind[method] == "exact", (name, method)
        if not math.isfinite(limit) or limit == 0:
            assert step == limit, (name, method)
            continue
        assert limit * (1 - 1e-6) <= step <= limit * (1 + 1e-9), (name, method, step, limit)
        assert spectral_radius(integrators.get(method), a_x, a_v, step) <= 1 + TOL, (name, method)
    newmark = scene.stable_step("newmark", beta=0.0, gamma=0.6)
    assert newmark == pytest.approx(exact.step_for("newmark", beta=0.0, gamma=0.6), rel=1e-6)


def _csr_with_a_stored_zero(dense: np.ndarray, i: int, j: int) -> Any:
    """``dense`` (zero at ``(i, j)`` and ``(j, i)``) in CSR, those two zeros stored."""
    rows, cols = np.nonzero(dense)
    rows, cols = np.append(rows, [i, j]), np.append(cols, [j, i])
    matrix = sp.csr_matrix((dense[rows, cols], (rows, cols)), shape=dense.shape)
    assert matrix.nnz == np.count_nonzero(dense) + 2
    return matrix


def test_the_fitted_enclosure_bounds_hold_in_exact_arithmetic() -> None:
    # enclosure_of (damping not proportional): C̃ = αK̃ + D + E with the range of D and the
    # Gershgorin bound e of E. For the float matrices, in exact rationals: every diagonal
    # entry of C̃ − αK̃ lies in [d_lo, d_hi], and each off-diagonal row sum of |C̃ − αK̃| is at
    # most e -- so every Gershgorin disc of C̃ − αK̃ lies in [d_lo − e, d_hi + e]. The cases:
    # one pattern; another pattern for C̃ (stored zeros: the sparse merges' branch, the same
    # matrices); K̃ ≈ 1e300 with C̃ ≈ 1e-10 (α subnormal); C̃ ≈ 1e-310 (subnormal); entries
    # from 1e300 to 1e-300 (scaled to unit size, the smallest underflow); and a row whose
    # entries all underflow there. Before the rounding of c − αk and of the row sums was
    # bounded, 333 of 400 unit-scale cases failed, by a few ulps
    rng = np.random.default_rng(1)
    fitted = boxes = 0
    for trial in range(400):
        n = int(rng.integers(3, 7))
        a = rng.standard_normal((n, n))
        stiffness = a @ a.T + n * np.eye(n)
        stiffness[0, n - 1] = stiffness[n - 1, 0] = 0.0
        alpha = 10 ** rng.uniform(-3, 1)
        perturbation = rng.standard_normal((n, n)) * 10 ** rng.uniform(-14, -1)
        damping = alpha * stiffness + 0.5 * (perturbation + perturbation.T)
        damping[0, n - 1] = damping[n - 1, 0] = 0.0
        kind = trial % 5
        if kind == 2:
            stiffness, damping = stiffness * 1e300, damping * 1e-10
        elif kind == 4:
            damping = damping * 1e-310  # (subnormal: so are e and the range of D)
        elif kind == 3:
            scale = np.geomspace(1e150, 1e-150, n)
            stiffness = scale[:, None] * stiffness * scale
            damping = scale[:, None] * damping * scale
        k_matrix = sp.csr_matrix(stiffness)
        c_matrix = (
            _csr_with_a_stored_zero(damping, 0, n - 1) if kind == 1 else sp.csr_matrix(damping)
        )
        region = enclosure_of(k_matrix, c_matrix, 1.0, 1.0)
        if math.isinf(region.diagonal_high):  # the plain box: no band to check
            boxes += 1
            continue
        fitted += region.alpha > 0
        fit = Fraction(region.alpha)
        exact = [
            [Fraction(damping[i, j]) - fit * Fraction(stiffness[i, j]) for j in range(n)]
            for i in range(n)
        ]
        for i in range(n):
            assert Fraction(region.diagonal_low) <= exact[i][i] <= Fraction(region.diagonal_high)
            off = sum(abs(exact[i][j]) for j in range(n) if j != i)
            assert off <= Fraction(region.remainder), (trial, i)
    assert boxes == 0 and fitted > 300  # (mostly a fit α > 0, where c − αk rounds)
    # C̃ = diag(1e300, 1e-300·[[1, 1], [1, 1]]), K̃ = I: the block's entries are 0 in C̃'s
    # units, yet x = (0, 1, −1)/√2 has xᵀC̃x = 0, below its diagonal 1e-300
    damping = np.array([[1e300, 0.0, 0.0], [0.0, 1e-300, 1e-300], [0.0, 1e-300, 1e-300]])
    region = enclosure_of(sp.identity(3, format="csr"), sp.csr_matrix(damping), 1.0, 1.0)
    assert region.remainder >= 1e-300 and region.diagonal_low - region.remainder <= 0.0


def test_the_proportional_band_bounds_its_remainder_in_exact_arithmetic() -> None:
    # _proportional_factor's (α, δ): δ ≥ ‖C̃ − αK̃‖_F for the α returned, in exact rationals,
    # with K̃ and C̃ anywhere from 1e-300 to 1e300 (c/k proportional to 1e-14). Where α is
    # subnormal it is rounded as it is returned, and δ was of the unrounded α: 2 of these
    # 300 cases failed so
    rng = np.random.default_rng(3)
    n, checked = 4, 0
    chain = np.diag(np.full(n, 2.0)) - np.diag(np.ones(n - 1), 1) - np.diag(np.ones(n - 1), -1)
    for _ in range(300):
        shape = chain * (1 + 1e-14 * rng.standard_normal((n, n)))
        stiffness = 0.5 * (shape + shape.T) * 10.0 ** rng.uniform(-300, 300)
        damping = shape * (1 + 1e-14 * rng.standard_normal((n, n)))
        damping = 0.5 * (damping + damping.T) * 10.0 ** rng.uniform(-300, 300)
        fit = _proportional_factor(sp.csr_matrix(damping), sp.csr_matrix(stiffness))
        if fit is None:  # (c/k beyond the float range)
            continue
        checked += 1
        alpha, delta = map(Fraction, fit)
        square = sum(
            (Fraction(damping[i, j]) - alpha * Fraction(stiffness[i, j])) ** 2
            for i in range(n)
            for j in range(n)
        )
        assert square <= delta**2, fit
    assert checked > 200


def test_an_enclosure_rescaled_below_the_normal_range_still_holds() -> None:
    # Enclosure.scaled(τ): exact for a power of two τ, but a bound that becomes subnormal is
    # rounded to nearest: each is rounded outwards then, in exact rationals; where α/τ would
    # round, the region is the plain box; zeros stay zeros
    region = Enclosure(3.0e-300, 7.0e-300, 0.5, -3.3e-300, 1.1e-300, 4.4e-300)
    for tau in (2.0**-20, 2.0**-30, 2.0**-40):
        scaled = region.scaled(tau)
        exact = Fraction(tau)
        assert Fraction(scaled.stiffness_max) >= Fraction(region.stiffness_max) * exact**2
        assert Fraction(scaled.damping_max) >= Fraction(region.damping_max) * exact
        assert Fraction(scaled.alpha) == Fraction(region.alpha) / exact
        assert Fraction(scaled.diagonal_low) <= Fraction(region.diagonal_low) * exact
        assert Fraction(scaled.diagonal_high) >= Fraction(region.diagonal_high) * exact
        assert Fraction(scaled.remainder) >= Fraction(region.remainder) * exact
    tiny = Enclosure(1.0, 1.0, 3e-300, 0.0, 0.0, 0.0).scaled(2.0**30)  # α/τ subnormal
    assert tiny.alpha == 0.0 and math.isinf(tiny.diagonal_high)
    band = Enclosure(1.0, 1.0, 0.5, 0.0, 0.0, 0.0).scaled(2.0**-1000)
    assert band.diagonal_low == band.diagonal_high == band.remainder == 0.0


@pytest.mark.parametrize(
    ("method", "params"),
    [(name, {}) for name in integrators.METHODS]
    + [("newmark", {"beta": 0.0, "gamma": 0.6}), ("newmark", {"beta": 1 / 6, "gamma": 0.5})],
)
def test_the_sampled_region_minimum_is_not_undercut_by_a_dense_grid(method, params) -> None:
    # enclosure_lower_bound samples the region (257 × 9 points, refined 33 × 9 about the
    # smallest): on a stiffness-proportional band, a box and thick bands, a grid of
    # 2049 × 129 points of the same region finds no smaller 2×2 limit (docs/guide/scenes.md)
    rng = np.random.default_rng(11)
    regions = [
        Enclosure(1.0, 0.3 * (1 + 1e-9), 0.3, 0.0, 0.0, 1e-12),
        Enclosure(1.0, 2.0),
        Enclosure(1.0, 0.6, 0.1, -0.02, 0.5, 0.01),
    ]
    for _ in range(3):
        alpha = 10 ** rng.uniform(-3, 0)
        low, high = sorted(10 ** rng.uniform(-3, 0, 2))
        regions.append(Enclosure(1.0, alpha + high, alpha, -0.1 * low, high, 0.01))
    for region in regions:
        bound = enclosure_lower_bound(method, params, region)
        k = np.linspace(0.0, region.stiffness_max, 2049)
        low, high = region.damping_range(k)
        t = np.linspace(0.0, 1.0, 129)
        grid = _steps(
            method,
            params,
            np.repeat(k[:, None], t.size, 1),
            low[:, None] + (high - low)[:, None] * t,
        )
        dense = float(grid.min())
        assert bound <= dense * (1 + 1e-12), (region, bound, dense)


def test_the_proportional_damping_band_holds_every_virtual_oscillator() -> None:
    # a cloth whose dashpots are c/k = 5e-4·(1 ± 1e-13) -- stiffness-proportional to the
    # analysis (‖C̃ − αK̃‖_F ≤ 1e-12 α‖K̃‖_F) -- gets the band αk ± δ as its enclosure, with
    # δ ≥ ‖C̃ − αK̃‖_F ≥ ‖C̃ − αK̃‖₂; every (xᵀC̃x, xᵀK̃x) of the dense matrices lies in it.
    # The spread is ~100× the quadratic forms' rounding, so a band too narrow fails here
    cloth = small_cloth()
    (springs,) = cloth.force_terms
    rng = np.random.default_rng(5)
    spread = 1.0 + 1e-13 * rng.uniform(-1.0, 1.0, springs.n_springs)
    scene = dataclasses.replace(
        cloth, force_terms=(dataclasses.replace(springs, c=springs.c * spread),)
    )
    enclosure = analyze_scene(scene, dense_limit=0).step_context.enclosure
    assert enclosure is not None and enclosure.alpha == pytest.approx(0.05 / 100.0, rel=1e-12)
    assert enclosure.diagonal_low == enclosure.diagonal_high == 0.0  # (the band, not a fit)
    free = scene.free_dofs
    scale = 1.0 / np.sqrt(scene.mass_vector[free])
    f_x, f_v = (j.toarray()[np.ix_(free, free)] for j in scene.jacobians())
    stiffness, damping = -scale[:, None] * f_x * scale, -scale[:, None] * f_v * scale
    remainder = damping - enclosure.alpha * stiffness
    assert enclosure.remainder >= np.linalg.norm(remainder, 2)
    slack = 8 * np.finfo(float).eps * enclosure.damping_max  # the quadratic forms' rounding
    # random unit vectors, K̃'s eigenvectors, and the two that reach ±‖C̃ − αK̃‖₂
    extremes = np.linalg.eigh(0.5 * (remainder + remainder.T))[1][:, [0, -1]].T
    probes = [*rng.standard_normal((200, free.size)), *np.linalg.eigh(stiffness)[1].T, *extremes]
    deviations = []
    for x in probes:
        x = x / np.linalg.norm(x)
        k, c = float(x @ stiffness @ x), float(x @ damping @ x)
        assert k <= enclosure.stiffness_max * (1 + 1e-12)
        low, high = enclosure.damping_range(np.array([max(k, 0.0)]))
        assert low[0] - slack <= c <= high[0] + slack, (k, c, low, high)
        deviations.append(abs(c - enclosure.alpha * k))
    assert max(deviations) > 4 * slack  # the band's width is tested, not only its centre
