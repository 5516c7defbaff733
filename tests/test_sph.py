"""Tests of dampstab.sph: kernels, summation, mass fitting, the SPH force and the CFL comparison.

References used as independent checks:
- normalization by quadrature (scipy.integrate.quad), derivatives by central differences;
- published constants (Monaghan 1992 / PySPH for the cubic spline and Wendland C2 in q = r/h;
  Müller et al. 2003 for poly6 and spiky in their support radius);
- the Poisson-summation closed form of the 1-D M4 lattice sum, Σ_k sinc(k h/Δx)^4;
- brute-force pair sums (scipy.spatial.distance.cdist) for the k-d tree search;
- dense central differences for every Jacobian, and -∂E/∂x for the pressure force;
- the acoustic dispersion relation of linearized SPH on a 1-D lattice;
- scipy.optimize.nnls on the same (augmented) least-squares problem for fit_masses.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from _finite_differences import central_difference
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.optimize import nnls
from scipy.spatial.distance import cdist

from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError
from dampstab.particles.forces import SceneInfo
from dampstab.sph import (
    KERNELS,
    density,
    fit_masses,
    gradient,
    interpolate,
    kernel,
    neighbour_pairs,
)
from dampstab.sph.force import SPHForce

DIMS = (1, 2, 3)
ALL_KERNELS = tuple(KERNELS)
SPHERE_AREA = {1: 2.0, 2: 2.0 * math.pi, 3: 4.0 * math.pi}


def lattice(dim: int, count: int, spacing: float) -> np.ndarray:
    axes = np.meshgrid(*[np.arange(count) * spacing] * dim, indexing="ij")
    return np.stack(axes, axis=-1).reshape(-1, dim)


def centre_index(x: np.ndarray) -> int:
    return int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))


# ------------------------------------------------------------------------------------------
# kernels
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_kernel_is_normalized_by_quadrature(name: str, dim: int) -> None:
    w = kernel(name, dim)
    h = 0.37
    support = w.support(h)
    integral, error = integrate.quad(
        lambda r: SPHERE_AREA[dim] * r ** (dim - 1) * float(w.value(r, h)),
        0.0,
        support,
        points=[support / 2],
    )
    assert error < 1e-10
    assert integral == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_kernel_compact_support_positive_and_monotone(name: str, dim: int) -> None:
    w = kernel(name, dim)
    h = 0.8
    support = w.support(h)
    assert support == pytest.approx(2.0 * h)
    outside = support * np.array([1.0, 1.0 + 1e-12, 1.5, 10.0])
    for f in (w.value, w.derivative, w.second_derivative, w.derivative_over_r):
        assert np.all(f(outside, h) == 0.0)
    inside = np.linspace(0.0, support, 50, endpoint=False)
    assert np.all(w.value(inside, h) > 0)
    assert np.all(w.derivative(inside[1:], h) < 0)


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_kernel_derivatives_match_central_differences(name: str, dim: int) -> None:
    w = kernel(name, dim)
    h = 0.5
    r = np.linspace(0.013, 0.99 * w.support(h), 23)
    step = 1e-6
    fd1 = (w.value(r + step, h) - w.value(r - step, h)) / (2 * step)
    fd2 = (w.derivative(r + step, h) - w.derivative(r - step, h)) / (2 * step)
    scale1 = np.abs(w.derivative(r, h)).max()
    scale2 = np.abs(w.second_derivative(r, h)).max()
    np.testing.assert_allclose(w.derivative(r, h), fd1, atol=1e-7 * scale1)
    np.testing.assert_allclose(w.second_derivative(r, h), fd2, atol=1e-6 * scale2)
    np.testing.assert_allclose(
        w.derivative_over_r(r, h) * r, w.derivative(r, h), rtol=1e-13, atol=1e-300
    )


@pytest.mark.parametrize("dim", (2, 3))
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_kernel_gradient_vector_matches_central_differences(name: str, dim: int) -> None:
    w = kernel(name, dim)
    h = 0.6
    rng = np.random.default_rng(3)
    points = rng.uniform(-0.7, 0.7, size=(20, dim))
    step = 1e-6
    fd = np.empty_like(points)
    for k in range(dim):
        e = np.zeros(dim)
        e[k] = step
        fd[:, k] = (
            w.value(np.linalg.norm(points + e, axis=1), h)
            - w.value(np.linalg.norm(points - e, axis=1), h)
        ) / (2 * step)
    np.testing.assert_allclose(w.gradient(points, h), fd, atol=1e-7 * np.abs(fd).max())


def test_kernel_constants_match_the_literature() -> None:
    h = 0.7
    q = np.array([0.0, 0.4, 1.0, 1.5])
    r = q * h
    # Monaghan (1992) / PySPH CubicSpline in q = r/h, sigma = 2/3, 10/(7 pi), 1/pi
    shape = np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, 0.25 * (2 - q) ** 3)
    for dim, sigma in zip(DIMS, (2 / 3, 10 / (7 * math.pi), 1 / math.pi), strict=True):
        np.testing.assert_allclose(
            kernel("cubic_spline", dim).value(r, h), sigma / h**dim * shape, rtol=1e-14
        )
    # PySPH WendlandQuintic (2-D 7/(4 pi h^2), 3-D 21/(16 pi h^3)) and WendlandQuinticC2_1D (5/(8h))
    np.testing.assert_allclose(
        kernel("wendland_c2", 2).value(r, h),
        7 / (4 * math.pi * h**2) * (1 - q / 2) ** 4 * (2 * q + 1),
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        kernel("wendland_c2", 3).value(r, h),
        21 / (16 * math.pi * h**3) * (1 - q / 2) ** 4 * (2 * q + 1),
        rtol=1e-14,
    )
    np.testing.assert_allclose(
        kernel("wendland_c2", 1).value(r, h),
        5 / (8 * h) * (1 - q / 2) ** 3 * (1.5 * q + 1),
        rtol=1e-14,
    )
    # Müller et al. (2003), Eqs. (20)-(21), written with their support radius H = 2h
    big = 2 * h
    np.testing.assert_allclose(
        kernel("poly6", 3).value(r, h),
        315 / (64 * math.pi * big**9) * (big**2 - r**2) ** 3,
        rtol=1e-13,
    )
    np.testing.assert_allclose(
        kernel("spiky", 3).value(r, h), 15 / (math.pi * big**6) * (big - r) ** 3, rtol=1e-13
    )
    np.testing.assert_allclose(
        kernel("spiky", 3).derivative(r, h), -45 / (math.pi * big**6) * (big - r) ** 2, rtol=1e-13
    )


@pytest.mark.parametrize("dim", DIMS)
def test_spiky_gradient_at_coincident_points_is_zero_and_finite(dim: int) -> None:
    w = kernel("spiky", dim)
    h = 0.3
    # dW/dr does not vanish at r = 0 (no clustering), but the gradient direction is undefined
    assert w.derivative(0.0, h) == pytest.approx(-3.0 * w.sigma / (2 * h) ** (dim + 1))
    assert w.derivative_over_r(0.0, h) == 0.0
    np.testing.assert_array_equal(w.gradient(np.zeros((1, dim)), h), np.zeros((1, dim)))
    # every smooth kernel has the finite limit W''(0) for W'(r)/r
    for name in ("cubic_spline", "wendland_c2", "poly6"):
        smooth = kernel(name, dim)
        assert smooth.derivative_over_r(0.0, h) == pytest.approx(
            float(smooth.second_derivative(0.0, h))
        )


def test_kernel_registry_errors() -> None:
    with pytest.raises(UnknownMethodError, match="gaussian.*cubic_spline"):
        kernel("gaussian", 2)
    with pytest.raises(InvalidParameterError, match="dim"):
        kernel("cubic_spline", 4)
    with pytest.raises(InvalidParameterError, match="r must be >= 0"):
        kernel("poly6", 1).value(-1.0, 1.0)
    with pytest.raises(InvalidParameterError, match="h must be > 0"):
        kernel("poly6", 1).value(1.0, 0.0)


@pytest.mark.parametrize("h", [1e-150, 1e150])
def test_kernels_scale_without_overflow(h: float) -> None:
    # W(r, h) = h^-d W(r/h, 1) exactly; extreme h must neither overflow nor warn
    for name in ALL_KERNELS:
        w = kernel(name, 2)
        ratio = float(w.value(0.5 * h, h)) * h**2 if h > 1 else float(w.value(0.5 * h, h) * h * h)
        assert ratio == pytest.approx(float(w.value(0.5, 1.0)), rel=1e-12)


# ------------------------------------------------------------------------------------------
# neighbours and summation
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", DIMS)
def test_neighbour_pairs_match_brute_force(dim: int) -> None:
    rng = np.random.default_rng(dim)
    x = rng.uniform(0, 1, size=(150, dim))
    at = rng.uniform(0, 1, size=(40, dim))
    radius = 0.25
    pairs = neighbour_pairs(x, radius, include_self=False)
    distances = cdist(x, x)
    expected = {(a, b) for a, b in zip(*np.nonzero(distances <= radius), strict=True) if a != b}
    assert set(zip(pairs.target.tolist(), pairs.source.tolist(), strict=True)) == expected
    np.testing.assert_allclose(pairs.distance, distances[pairs.target, pairs.source], rtol=1e-14)
    at_pairs = neighbour_pairs(x, radius, at=at)
    d_at = cdist(at, x)
    expected_at = set(zip(*np.nonzero(d_at <= radius), strict=True))
    assert set(zip(at_pairs.target.tolist(), at_pairs.source.tolist(), strict=True)) == expected_at
    np.testing.assert_allclose(at_pairs.displacement, at[at_pairs.target] - x[at_pairs.source])


def test_density_matches_brute_force_sum_at_arbitrary_points() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(0, 1, size=(120, 2))
    m = rng.uniform(0.5, 1.5, size=120)
    at = rng.uniform(0, 1, size=(30, 2))
    h = 0.08
    w = kernel("wendland_c2", 2)
    expected = w.value(cdist(at, x), h) @ m
    np.testing.assert_allclose(density(x, m, h, "wendland_c2", at=at), expected, rtol=1e-13)
    expected_self = w.value(cdist(x, x), h) @ m
    np.testing.assert_allclose(density(x, m, h, "wendland_c2"), expected_self, rtol=1e-13)


def test_interior_density_of_the_1d_m4_lattice_matches_poisson_summation() -> None:
    # Poisson summation: m Σ_l W(lΔx) = (m/Δx) Σ_k Ŵ(2πk/Δx), and the M4 spline (four
    # convolved boxes of width h) has Ŵ(κ) = sinc(κh/2π)^4: the discretisation error is
    # 2 Σ_{k≥1} sinc(k h/Δx)^4 exactly (zero when h/Δx is an integer: partition of unity).
    spacing = 0.1
    x = lattice(1, 80, spacing)
    k = np.arange(1, 200_001)
    for ratio in (1.0, 1.3, 1.7, 2.5):
        rho = density(x, 1.0 * spacing, ratio * spacing)
        expected_error = 2.0 * np.sum(np.sinc(k * ratio) ** 4)
        assert rho[40] - 1.0 == pytest.approx(expected_error, abs=1e-13)


# discretisation error of the lattice sum at h/Δx = 2: the kernels' Fourier tails at the
# lattice wave number (spiky's cusp at r = 0 decays slowly; Müller et al. use poly6 for density)
LATTICE_TOLERANCE = {"cubic_spline": 3e-4, "wendland_c2": 3e-3, "poly6": 2e-3, "spiky": 0.1}


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_interior_density_of_a_uniform_lattice(name: str, dim: int) -> None:
    spacing = 0.05
    count = {1: 41, 2: 15, 3: 11}[dim]
    x = lattice(dim, count, spacing)
    mass = 1000.0 * spacing**dim
    errors = []
    for ratio in (1.2, 2.0):
        rho = density(x, mass, ratio * spacing, name)
        errors.append(abs(rho[centre_index(x)] / (mass / spacing**dim) - 1.0))
    assert errors[1] < LATTICE_TOLERANCE[name]
    # finer sampling of the kernel (larger h/Δx) reduces the discretisation error
    assert errors[1] < errors[0]


@pytest.mark.parametrize("name", ALL_KERNELS)
def test_boundary_deficiency_is_the_known_half_kernel_deficit(name: str) -> None:
    # At the end of a uniform 1-D lattice only half the kernel is sampled: by the lattice's
    # symmetry ρ_edge = (ρ_interior + m W(0)) / 2 exactly -- the documented boundary deficiency.
    spacing, h = 0.1, 0.17
    x = lattice(1, 40, spacing)
    mass = 100.0 * spacing
    rho = density(x, mass, h, name)
    w0 = float(kernel(name, 1).value(0.0, h))
    assert rho[0] == pytest.approx(0.5 * (rho[20] + mass * w0), rel=1e-13)
    assert rho[0] < 0.8 * rho[20]
    # beyond one support radius from the edge the density is the bulk value
    deep = x[:, 0] >= 2 * h
    inner = x[:, 0] <= x[-1, 0] - 2 * h
    np.testing.assert_allclose(rho[deep & inner], rho[20], rtol=1e-13)


def test_boundary_deficiency_in_2d_and_the_shepard_repair() -> None:
    spacing = 0.1
    x = lattice(2, 20, spacing)
    h = 1.3 * spacing
    mass = 1000 * spacing**2
    rho = density(x, mass, h)
    corner, centre = 0, centre_index(x)
    edge = 10  # middle of the side x = 0
    # a corner samples a quarter of the kernel, a side half of it, plus the full self term
    # (which is why the ratios exceed 1/4 and 1/2 at this h/Δx)
    assert rho[corner] < 0.6 * rho[centre]
    assert rho[corner] < rho[edge] < 0.8 * rho[centre]
    ones = np.ones(x.shape[0])
    plain = interpolate(x, mass, ones, h)
    # the boundary particles' larger volumes m/ρ_b only partly make up for the missing neighbours
    assert plain[corner] < 0.9
    np.testing.assert_allclose(plain[centre], 1.0, rtol=1e-3)
    np.testing.assert_allclose(interpolate(x, mass, ones, h, shepard=True), 1.0, rtol=1e-13)


def test_interpolation_of_a_linear_field_in_the_interior() -> None:
    spacing = 0.05
    x = lattice(2, 24, spacing)
    h = 2.0 * spacing
    mass = 1.0 * spacing**2
    field = 1.0 + 2.0 * x[:, 0] - 3.0 * x[:, 1]
    values = interpolate(x, mass, field, h)
    # interior: the particle and its neighbours' densities are 2h from the edges (margin 4h)
    interior = np.all((x > 4 * h - 1e-9) & (x < x.max() - 4 * h + 1e-9), axis=1)
    # on a symmetric lattice the first moment vanishes: only the density discretisation error
    # (3e-4 at h/Δx = 2, test above) multiplies the field
    np.testing.assert_allclose(values[interior], field[interior], atol=3e-4 * np.abs(field).max())
    # at arbitrary points, vector-valued attributes
    at = np.array([[0.52, 0.47], [0.61, 0.55]])
    pair = interpolate(x, mass, np.column_stack([field, 2 * field]), h, at=at)
    exact = 1.0 + 2.0 * at[:, 0] - 3.0 * at[:, 1]
    np.testing.assert_allclose(pair, np.column_stack([exact, 2 * exact]), rtol=3e-3)


def test_gradient_of_a_linear_field() -> None:
    spacing = 0.05
    x = lattice(2, 24, spacing)
    mass = 1000.0 * spacing**2
    slope = np.array([2.0, -3.0])
    field = 0.7 + x @ slope
    for ratio, tolerance in ((1.3, 2e-2), (2.0, 2e-3)):
        h = ratio * spacing
        interior = np.all((x > 4 * h - 1e-9) & (x < x.max() - 4 * h + 1e-9), axis=1)
        standard = gradient(x, mass, field, h)
        # Tolerance: on a lattice the standard estimate is (Σ_b V_b ∇W_ab ⊗ (x_b - x_a)) c,
        # whose deviation from I is the discretisation error of the kernel's first moment; it
        # falls with h/Δx (1.1e-2 at 1.3, 1.1e-3 at 2).
        np.testing.assert_allclose(
            standard[interior], np.broadcast_to(slope, standard[interior].shape), rtol=tolerance
        )
    # the corrected form is exact for linear fields everywhere, boundary included
    corrected = gradient(x, mass, field, 1.3 * spacing, form="corrected")
    np.testing.assert_allclose(corrected, np.broadcast_to(slope, corrected.shape), rtol=1e-11)
    # the difference form is exact for constants everywhere; the standard one is not at the edge
    constant = np.full(x.shape[0], 5.0)
    difference = gradient(x, mass, constant, 1.3 * spacing, form="difference")
    assert np.abs(difference).max() < 1e-9
    assert np.abs(gradient(x, mass, constant, 1.3 * spacing)[0]).max() > 1.0
    # vector fields: the derivative is the last axis
    vector = np.column_stack([field, -field])
    g = gradient(x, mass, vector, 1.3 * spacing, form="corrected")
    assert g.shape == (x.shape[0], 2, 2)
    np.testing.assert_allclose(g[:, 1, :], -g[:, 0, :])


def test_gradient_errors() -> None:
    x = lattice(1, 10, 0.1)
    with pytest.raises(UnknownMethodError, match="gradient form"):
        gradient(x, 1.0, x[:, 0], 0.12, form="symmetric")
    with pytest.raises(InvalidParameterError, match="evaluation points"):
        gradient(x, 1.0, x[:, 0], 0.12, at=[[0.5]], form="difference")
    with pytest.raises(InvalidParameterError, match="values must have shape"):
        interpolate(x, 1.0, np.ones(3), 0.12)
    with pytest.raises(InvalidParameterError, match="masses must be >= 0"):
        density(x, -np.ones(10), 0.12)
    with pytest.raises(InvalidParameterError, match="h must be finite"):
        density(x, 1.0, float("nan"))
    with pytest.raises(InvalidParameterError, match="h must be > 0"):
        density(x, 1.0, -1.0)


def smoothing_error_ratios(name: str, ratios: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Interior errors of A = sin(2πx) and of its gradient over the leading smoothing error.

    The smoothing error of W * A is ½ κ₂ h² A'' + O(h⁴) with κ₂ = ∫ r² W dr (quadrature):
    for sin(kx), ½ κ₂ h² k² |A| and ½ κ₂ h² k³ for the gradient. Ratios → 1 mean the
    estimate converges like h² with the predicted constant (discretisation error negligible).
    """
    w = kernel(name, 1)
    kappa2 = integrate.quad(lambda r: 2 * r**2 * float(w.value(r, 1.0)), 0, 2, points=[1.0])[0]
    wave = 2 * math.pi
    value_ratio, gradient_ratio = [], []
    for level, ratio in enumerate(ratios):
        h = 0.08 / 2**level
        spacing = h / ratio
        x = np.arange(-0.5, 1.5 + spacing / 2, spacing)[:, None]
        a = np.sin(wave * x[:, 0])
        ones = np.ones(x.shape[0])  # unit density, mass = Δx: V_b = Δx exactly
        probe = np.abs(x[:, 0] - 0.25) < 0.2  # interior, far from both ends
        leading = 0.5 * kappa2 * h**2 * wave**2
        approx = interpolate(x, spacing, a, h, name, densities=ones)
        slope = gradient(x, spacing, a, h, name, densities=ones)[:, 0]
        value_ratio.append(np.abs(approx - a)[probe].max() / (leading * np.abs(a[probe]).max()))
        exact = wave * np.cos(wave * x[:, 0])
        gradient_ratio.append(
            np.abs(slope - exact)[probe].max() / (leading * np.abs(exact[probe]).max())
        )
    return np.array(value_ratio), np.array(gradient_ratio)


def test_convergence_as_h_and_dx_shrink() -> None:
    # M4 at h/Δx = 2 (integer: the lattice sum has no discretisation error for smooth fields)
    values, grads = smoothing_error_ratios("cubic_spline", [2.0] * 4)
    assert np.all(np.diff(np.abs(values - 1)) < 0) and abs(values[-1] - 1) < 1e-3
    assert abs(grads[-1] - 1) < 1e-3
    # Wendland C2 needs h/Δx -> ∞ as h -> 0
    values, grads = smoothing_error_ratios("wendland_c2", [2.0 * 1.5**k for k in range(4)])
    assert abs(values[-1] - 1) < 1e-2 and abs(grads[-1] - 1) < 2e-2


def test_no_convergence_at_fixed_h_over_dx_is_the_documented_discretisation_floor() -> None:
    # Wendland C2 at fixed h/Δx = 2: the discretisation error (depends on h/Δx only) does not
    # shrink with h, so relative to the h² smoothing error it grows: no convergence.
    values, grads = smoothing_error_ratios("wendland_c2", [2.0] * 4)
    assert abs(values[-1] - 1) > 0.5 and abs(grads[-1] - 1) > 1.0
    assert np.all(np.diff(np.abs(grads - 1)) > 0)


# ------------------------------------------------------------------------------------------
# fitting masses
# ------------------------------------------------------------------------------------------


def profile(points: np.ndarray) -> np.ndarray:
    return 1000.0 * (1.0 + 0.3 * np.sin(3.0 * points[:, 0]))


def test_fit_masses_square_is_exact_and_checked_by_density() -> None:
    x = lattice(1, 30, 0.05)
    fit = fit_masses(x, profile, 0.065)
    assert fit.determination == "square"
    assert "square" in fit.message and "Exact fit" in fit.message
    assert np.all(fit.masses >= 0)
    np.testing.assert_allclose(density(x, fit.masses, 0.065), profile(x), rtol=1e-9)
    # the edge particles are heavier: they make up for the boundary deficiency
    assert fit.masses[0] > 1.2 * fit.masses[15]


def test_fit_masses_over_determined_is_the_least_squares_optimum() -> None:
    x = lattice(2, 8, 0.1)
    samples = lattice(2, 22, 0.7 / 21)
    h = 0.13
    fit = fit_masses(x, profile, h, samples=samples)
    assert fit.determination == "over-determined"
    assert fit.n_equations == samples.shape[0] and fit.n_unknowns == x.shape[0]
    np.testing.assert_allclose(fit.fitted, density(x, fit.masses, h, at=samples), rtol=1e-12)
    # independent solver on the same problem: scipy.optimize.nnls (dense, active set)
    matrix = kernel("cubic_spline", 2).value(cdist(samples, x), h)
    reference, _ = nnls(matrix, profile(samples), maxiter=5000)
    best = np.linalg.norm(matrix @ reference - profile(samples))
    assert np.linalg.norm(fit.residual) == pytest.approx(best, rel=1e-6)
    # and it beats the square fit's masses on these samples
    square = fit_masses(x, profile, h)
    assert np.linalg.norm(fit.residual) < np.linalg.norm(
        density(x, square.masses, h, at=samples) - fit.target
    )


def test_fit_masses_under_determined_is_regularized_towards_the_volume_guess() -> None:
    x = lattice(1, 40, 0.025)
    samples = np.linspace(0.1, 0.9, 12)[:, None]
    h = 0.04
    fit = fit_masses(x, profile, h, samples=samples)
    assert fit.determination == "under-determined"
    assert "not unique" in fit.message and "Tikhonov" in fit.message
    assert fit.regularization > 0
    assert fit.relative_residual < 1e-6  # an exact fit exists and is (nearly) attained
    # independent check: the same augmented system solved by nnls
    w = kernel("cubic_spline", 1)
    matrix = w.value(cdist(samples, x), h)
    volumes = 1.0 / w.value(cdist(x, x), h).sum(axis=1)
    m_ref = profile(x) * volumes
    m_scale, rho_scale = m_ref.mean(), profile(samples).max()
    lam = fit.regularization
    augmented = np.vstack([matrix * m_scale / rho_scale, lam * np.eye(x.shape[0])])
    rhs = np.concatenate([profile(samples) / rho_scale, lam * m_ref / m_scale])
    mu, _ = nnls(augmented, rhs, maxiter=5000)
    np.testing.assert_allclose(fit.masses, mu * m_scale, rtol=1e-6, atol=1e-9 * m_scale)
    # particles farther than 2h from every sample are not determined by the data
    assert fit.unconstrained > 0 and "no sample within their support" in fit.message


def test_fit_masses_moving_positions_reduces_the_residual() -> None:
    x = lattice(1, 21, 0.05)
    samples = np.linspace(0.0, 1.0, 120)[:, None]
    h = 0.06
    fixed = fit_masses(x, profile, h, samples=samples)
    moved = fit_masses(x, profile, h, samples=samples, move_positions=True, max_displacement=0.01)
    assert moved.n_unknowns == 2 * x.shape[0]
    assert moved.max_displacement <= 0.01 + 1e-12
    assert moved.max_displacement > 0
    assert "Positions refined" in moved.message
    check = density(moved.positions, moved.masses, h, at=samples) - moved.target
    np.testing.assert_allclose(check, moved.residual, atol=1e-9 * moved.target.max())
    assert np.linalg.norm(check) < np.linalg.norm(fixed.residual)
    assert np.all(moved.masses >= 0)


def test_fit_masses_errors() -> None:
    x = lattice(1, 5, 0.1)
    with pytest.raises(InvalidParameterError, match="callable"):
        fit_masses(x, 1000.0, 0.1)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match=">= 0"):
        fit_masses(x, lambda p: -np.ones(p.shape[0]), 0.1)
    with pytest.raises(InvalidParameterError, match="must return shape"):
        fit_masses(x, lambda p: np.ones(3), 0.1)
    with pytest.raises(InvalidParameterError, match="finite"):
        fit_masses(x, lambda p: np.full(p.shape[0], np.nan), 0.1)


# ------------------------------------------------------------------------------------------
# the SPH force
# ------------------------------------------------------------------------------------------


def perturbed_block(dim: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    spacing = 0.1
    count = {1: 9, 2: 4, 3: 3}[dim]
    rng = np.random.default_rng(seed)
    x = lattice(dim, count, spacing) + rng.normal(scale=0.02, size=(count**dim, dim))
    v = rng.normal(size=x.shape)
    m = 1000.0 * spacing**dim * (1.0 + 0.2 * rng.random(x.shape[0]))
    return x, v, m, spacing


def dense_central_differences(force: SPHForce, x, v, m, wrt: str, step: float = 1e-6) -> np.ndarray:
    if wrt == "x":
        return central_difference(lambda y: force.evaluate(y, v, m), x, step)
    return central_difference(lambda u: force.evaluate(x, u, m), v, step)


FORCE_VARIANTS = {
    "tait-laminar": dict(viscosity=0.3),
    "linear-artificial": dict(
        eos="linear", viscosity=0.5, viscosity_model="artificial", viscosity_beta=1.0
    ),
    "tait-clamped": dict(clamp_negative_pressure=True),
}


@pytest.mark.parametrize("variant", list(FORCE_VARIANTS))
@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("name", ALL_KERNELS)
def test_sph_jacobians_match_dense_central_differences(name: str, dim: int, variant: str) -> None:
    x, v, m, spacing = perturbed_block(dim, seed=dim)
    rest = 1000.0 if variant != "tait-clamped" else 900.0  # clamped: stay away from the kink
    force = SPHForce.with_sound_speed(
        1.3 * spacing, rest, 10.0, kernel=name, **FORCE_VARIANTS[variant]
    )
    f_x, f_v = force.jacobians(x, v, m)
    assert f_x.shape == f_v.shape == (x.size, x.size)
    fd_x = dense_central_differences(force, x, v, m, "x")
    fd_v = dense_central_differences(force, x, v, m, "v")
    np.testing.assert_allclose(f_x.toarray(), fd_x, atol=1e-7 * np.abs(fd_x).max())
    np.testing.assert_allclose(f_v.toarray(), fd_v, atol=1e-7 * max(np.abs(fd_v).max(), 1e-300))


@pytest.mark.parametrize("eos", ["tait", "linear"])
@pytest.mark.parametrize("dim", DIMS)
def test_pressure_force_is_minus_the_gradient_of_the_internal_energy(dim: int, eos: str) -> None:
    x, v, m, spacing = perturbed_block(dim, seed=10 + dim)
    force = SPHForce.with_sound_speed(1.3 * spacing, 1000.0, 10.0, eos=eos, kernel="wendland_c2")
    grad = central_difference(lambda y: force.potential_energy(y, m), x, 1e-6).ravel()
    f = force.evaluate(x, np.zeros_like(x), m).ravel()
    np.testing.assert_allclose(f, -grad, atol=1e-6 * np.abs(f).max())
    # hence the pressure Jacobian is symmetric (minus the Hessian of E)
    f_x = force.jacobians(x, v, m)[0].toarray()
    np.testing.assert_allclose(f_x, f_x.T, atol=1e-12 * np.abs(f_x).max())


@pytest.mark.parametrize("variant", list(FORCE_VARIANTS))
@pytest.mark.parametrize("dim", DIMS)
def test_sph_force_conserves_linear_and_angular_momentum(dim: int, variant: str) -> None:
    x, v, m, spacing = perturbed_block(dim, seed=20 + dim)
    force = SPHForce.with_sound_speed(1.3 * spacing, 1000.0, 10.0, **FORCE_VARIANTS[variant])
    assert force.conserves_momentum
    f = force.evaluate(x, v, m)
    scale = np.abs(f).max()
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12 * scale * x.shape[0])
    if dim >= 2:
        torque = np.cross(x, f) if dim == 3 else x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]
        np.testing.assert_allclose(np.sum(torque, axis=0), 0.0, atol=1e-12 * scale * x.shape[0])
    # the Jacobians' columns sum to zero per component: translations exert no force
    f_x, f_v = force.jacobians(x, v, m)
    for jac in (f_x.toarray(), f_v.toarray()):
        blocks = jac.reshape(x.shape[0], dim, x.shape[0], dim).sum(axis=0)
        np.testing.assert_allclose(blocks, 0.0, atol=1e-10 * max(np.abs(jac).max(), 1e-300))


def test_linearized_sph_obeys_the_lattice_acoustic_dispersion_relation() -> None:
    # About the uniform state with p = 0 (ρ0 = lattice density, linear EOS), the SPH energy
    # E = Σ m u(ρ) gives K = -F_x = m (c²/ρ0²) Dρᵀ Dρ, and a Fourier mode sin(kx + φ) has
    # ω(k) = c (m/ρ0) |2 Σ_{l≥1} W'(lΔx) sin(k l Δx)| (derivation in the SPHForce tests' doc).
    spacing, count = 0.1, 60
    h = 1.3 * spacing
    x = lattice(1, count, spacing)
    m = np.full(count, 1000.0 * spacing)
    rho0 = density(x, m, h)[count // 2]
    c = 12.0
    force = SPHForce.with_sound_speed(h, rho0, c, eos="linear")
    f_x = force.jacobians(x, np.zeros_like(x), m)[0]
    w = kernel("cubic_spline", 1)
    l = np.arange(1, 4)
    interior = slice(15, 45)  # more than 4h from both ends, where p = 0 exactly
    for wavenumber in (0.5, 3.0, 17.0, 0.95 * math.pi / spacing):
        mode = np.sin(wavenumber * x[:, 0] + 0.3)
        omega = (
            c
            * (m[0] / rho0)
            * abs(2 * np.sum(w.derivative(l * spacing, h) * np.sin(wavenumber * l * spacing)))
        )
        np.testing.assert_allclose(
            -(f_x @ mode)[interior], m[0] * omega**2 * mode[interior], atol=1e-11 * m[0] * omega**2
        )
    # long waves travel at the sound speed, up to the lattice discretisation error of the
    # kernel's first moment (2 % at h/Δx = 1.3)
    k_small = 0.5
    omega_small = (
        c
        * (m[0] / rho0)
        * abs(2 * np.sum(w.derivative(l * spacing, h) * np.sin(k_small * l * spacing)))
    )
    assert omega_small / k_small == pytest.approx(c, rel=3e-2)


def test_sph_force_on_a_subset_of_particles() -> None:
    x, v, m, spacing = perturbed_block(2, seed=5)
    fluid = np.arange(0, x.shape[0], 2)
    force = SPHForce.with_sound_speed(1.3 * spacing, 1000.0, 10.0, viscosity=0.2, particles=fluid)
    f = force.evaluate(x, v, m)
    others = np.setdiff1d(np.arange(x.shape[0]), fluid)
    assert np.all(f[others] == 0.0)
    alone = SPHForce.with_sound_speed(1.3 * spacing, 1000.0, 10.0, viscosity=0.2)
    np.testing.assert_allclose(f[fluid], alone.evaluate(x[fluid], v[fluid], m[fluid]), rtol=1e-13)
    np.testing.assert_allclose(
        force.jacobians(x, v, m)[0].toarray(),
        dense_central_differences(force, x, v, m, "x"),
        atol=1e-7 * np.abs(f).max() / spacing,
    )
    with pytest.raises(InvalidParameterError, match="references particle"):
        force.check_compatible(3, 2)


def test_equation_of_state() -> None:
    force = SPHForce.with_sound_speed(0.1, 1000.0, 15.0)
    rho = np.array([990.0, 1000.0, 1010.0])
    p = force.pressure(rho)
    assert p[1] == 0.0 and p[0] < 0 < p[2]
    step = 1e-4
    dp = (force.pressure(1000.0 + step) - force.pressure(1000.0 - step)) / (2 * step)
    assert float(dp) == pytest.approx(force.sound_speed**2, rel=1e-8)
    assert force.stiffness == pytest.approx(1000.0 * 15.0**2 / 7.0)
    clamped = SPHForce.with_sound_speed(0.1, 1000.0, 15.0, clamp_negative_pressure=True)
    assert clamped.pressure(990.0) == 0.0
    # p accurate near ρ0, where (ρ/ρ0)^γ - 1 cancels: against mpmath at 50 digits
    import mpmath

    mpmath.mp.dps = 50
    for rho_near in (1000.0 + 1e-9, 1000.0 - 3e-10, 1000.0 * (1 + 1e-6)):
        exact = mpmath.mpf(force.stiffness) * ((mpmath.mpf(rho_near) / 1000) ** 7 - 1)
        assert float(force.pressure(rho_near)) == pytest.approx(float(exact), rel=1e-13)
    assert SPHForce.with_sound_speed(0.1, 1000.0, 2.0, viscosity=1.0).kinematic_viscosity(
        2
    ) == pytest.approx(0.1 * 2 / 8)


def test_sph_force_validation() -> None:
    with pytest.raises(InvalidParameterError, match="h must be finite and > 0"):
        SPHForce(h=0.0, rest_density=1.0, stiffness=1.0)
    with pytest.raises(UnknownMethodError, match="kernel"):
        SPHForce(h=0.1, rest_density=1.0, stiffness=1.0, kernel="gauss")
    with pytest.raises(InvalidParameterError, match="viscosity_beta"):
        SPHForce(h=0.1, rest_density=1.0, stiffness=1.0, viscosity_beta=1.0)
    force = SPHForce(h=0.1, rest_density=1.0, stiffness=1.0)
    x = lattice(1, 4, 0.1)
    with pytest.raises(InvalidParameterError, match="masses must be > 0"):
        force.evaluate(x, np.zeros_like(x), np.array([1.0, 0.0, 1.0, 1.0]))


def scene_info(n: int = 4, dim: int = 2) -> SceneInfo:
    return SceneInfo(
        n=n, dim=dim, positions=np.zeros((n, dim)), masses=np.ones(n), where="tank.toml: forces[1]"
    )


def test_from_config() -> None:
    force = SPHForce.from_config(
        {
            "name": "water",
            "h": 0.1,
            "kernel": "wendland_c2",
            "rest_density": 1000.0,
            "sound_speed": 20.0,
            "viscosity": 0.1,
            "eos": "linear",
        },
        scene_info=scene_info(),
    )
    assert force.name == "water" and force.kernel == "wendland_c2"
    assert force.sound_speed == pytest.approx(20.0)
    assert force.stiffness == pytest.approx(1000.0 * 400.0)
    tait = SPHForce.from_config(
        {"h": 0.1, "rest_density": 1000.0, "stiffness": 5e4, "exponent": 7}, scene_info=scene_info()
    )
    assert tait.sound_speed == pytest.approx(math.sqrt(7 * 5e4 / 1000.0))


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"h": 0.1, "rest_density": 1.0, "stiffness": 1.0, "viscocity": 0.1},
            r"tank\.toml: forces\[1\].*'viscocity'",
        ),
        ({"h": 0.1, "rest_density": 1.0}, r"tank\.toml: forces\[1\].*'stiffness'"),
        (
            {"h": 0.1, "rest_density": 1.0, "stiffness": 1.0, "sound_speed": 2.0},
            r"forces\[1\]\.sound_speed",
        ),
        ({"h": -0.1, "rest_density": 1.0, "stiffness": 1.0}, r"forces\[1\]\.h must be > 0"),
        (
            {"h": 0.1, "rest_density": 1.0, "stiffness": 1.0, "kernel": "gauss"},
            r"forces\[1\]\.kernel",
        ),
        (
            {"h": 0.1, "rest_density": 1.0, "stiffness": 1.0, "particles": [0, 9]},
            r"forces\[1\]\.particles",
        ),
        (
            {"h": 0.1, "rest_density": 1.0, "stiffness": 1.0, "eos": "linear", "exponent": 7},
            r"forces\[1\]\.exponent",
        ),
        ({"h": "0.1", "rest_density": 1.0, "stiffness": 1.0}, r"forces\[1\]\.h must be a number"),
    ],
)
def test_from_config_errors_name_the_key_and_the_file(table: dict, message: str) -> None:
    with pytest.raises(SceneError, match=message):
        SPHForce.from_config(table, scene_info=scene_info())


# ------------------------------------------------------------------------------------------
# scenes, the CFL comparison and simulation (need the particle package's scene and analysis)
# ------------------------------------------------------------------------------------------

needs_accuracy = pytest.mark.skipif(
    importlib.util.find_spec("dampstab.accuracy") is None
    or importlib.util.find_spec("dampstab.integrators") is None,
    reason="dampstab.accuracy / dampstab.integrators not available yet",
)


def water_column_1d(count: int = 30, viscosity: float = 0.0):
    from dampstab.particles import Gravity, Scene

    spacing = 0.05
    x = lattice(1, count, spacing)
    h = 1.3 * spacing
    force = SPHForce.with_sound_speed(h, 1000.0, 10.0, eos="linear", viscosity=viscosity)
    fit = fit_masses(x, lambda p: np.full(p.shape[0], 1000.0), h)
    return Scene(x, fit.masses, [force, Gravity([-9.81])], fixed=[0, 1, 2]), force


def test_sph_scene_from_a_scene_file_table() -> None:
    from dampstab.particles import scene_from_dict

    data = {
        "dimension": 1,
        "particles": {"mass": 5.0, "positions": [0.0, 0.05, 0.1, 0.15], "fixed": [0]},
        "forces": [
            {"type": "sph", "h": 0.065, "rest_density": 100.0, "sound_speed": 10.0, "eos": "linear"}
        ],
    }
    scene = scene_from_dict(data, source="column.toml")
    (term,) = scene.force_terms
    assert isinstance(term, SPHForce)
    np.testing.assert_allclose(scene.forces().sum(axis=0), 0.0, atol=1e-9)
    data["forces"][0]["smoothing"] = 1.0
    with pytest.raises(SceneError, match=r"column\.toml.*'smoothing'"):
        scene_from_dict(data, source="column.toml")


@needs_accuracy
def test_cfl_comparison_of_an_undamped_column() -> None:
    from dampstab.sph import cfl_comparison

    scene, force = water_column_1d()
    result = cfl_comparison(scene, "central_difference")
    # undamped central difference: dt = 2/ω_max exactly
    assert result.stable_step == pytest.approx(2.0 / result.max_frequency, rel=1e-9)
    assert result.courant_number == pytest.approx(result.stable_step / result.cfl_unit, rel=1e-12)
    assert result.cfl_unit == pytest.approx(force.h / force.sound_speed, rel=1e-12)
    assert result.courant_number == pytest.approx(result.acoustic_courant_number, rel=1e-9)
    assert result.limited_by == force.name
    # ω_max from the dense spectrum of M^{-1/2}(-F_x)M^{-1/2} over the free dofs
    f_x = scene.jacobians()[0].toarray()[np.ix_(scene.free_dofs, scene.free_dofs)]
    mass = scene.mass_vector[scene.free_dofs]
    omega = math.sqrt(np.linalg.eigvalsh(-f_x / np.sqrt(np.outer(mass, mass))).max())
    assert result.max_frequency == pytest.approx(omega, rel=1e-10)
    # the usual WCSPH choice C = 0.25 is conservative for this method and configuration
    assert result.courant_number > 0.25
    assert result.cfl_step(0.25) < result.stable_step


@needs_accuracy
def test_scene_step_is_the_whole_system_limit_against_a_hand_built_amplification_matrix() -> None:
    from dampstab.sph import cfl_comparison

    scene, _ = water_column_1d(count=24, viscosity=0.5)
    result = cfl_comparison(scene, "symplectic_euler")
    step = result.stable_step
    assert result.step_kind == "exact"
    # independent: symplectic Euler's amplification matrix of the whole linearized system,
    # v' = v + h M^-1 (F_x x + F_v v), x' = x + h v', built by hand
    free = scene.free_dofs
    f_x, f_v = (j.toarray()[np.ix_(free, free)] for j in scene.jacobians())
    inverse_mass = 1.0 / scene.mass_vector[free][:, None]
    a_x, a_v = inverse_mass * f_x, inverse_mass * f_v
    eye = np.eye(free.size)

    def spectral_radius(h: float) -> float:
        g = np.block([[eye + h**2 * a_x, h * (eye + h * a_v)], [h * a_x, eye + h * a_v]])
        return float(np.abs(np.linalg.eigvals(g)).max())

    # stable at the reported step, unstable 0.5 % above it: the limit to the bisection's width
    assert spectral_radius(step) <= 1.0 + 1e-8
    assert spectral_radius(1.006 * step) > 1.0 + 1e-8
    # viscosity lowers the step below the undamped 2/ω_max
    assert step < 2.0 / result.max_frequency
    # the per-mode minimum (the decoupled estimate) is above the true limit here: the reason
    # the second-order methods get the whole-system limit
    analysis = result.analysis
    from dampstab.accuracy import max_stable_step

    per_mode = float(np.min(max_stable_step("symplectic_euler", analysis.a_x, analysis.a_v)))
    assert per_mode > step
    rk4 = cfl_comparison(scene, "rk4")
    assert rk4.step_kind == "exact"
    # unconditionally stable methods stay so on the whole system
    assert math.isinf(cfl_comparison(scene, "backward_euler").stable_step)


EXAMPLES = __import__("pathlib").Path(__file__).resolve().parent.parent / "examples"


def test_example_scene_file_is_a_hydrostatic_column() -> None:
    from dampstab.particles import load_scene

    scene = load_scene(EXAMPLES / "sph_column.toml")
    (water,) = [t for t in scene.force_terms if isinstance(t, SPHForce)]
    y = scene.positions[:, 0]
    height = y.max() + 0.5 * (y[1] - y[0])
    expected = 1000.0 * np.exp(9.81 * (height - y) / water.sound_speed**2)
    # the listed (fitted) masses reproduce the hydrostatic profile at every particle
    np.testing.assert_allclose(water.densities(scene.positions, scene.masses), expected, rtol=1e-12)
    assert scene.integrator is not None and scene.integrator.method is not None


def test_example_script_runs() -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "sph_column.py"), "--dim", "1", "--duration", "0.05"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "particle-steps/s" in done.stdout and "Traceback" not in done.stderr


@pytest.mark.parametrize(
    "samples",
    [None, lattice(1, 70, 1.0 / 69), np.linspace(0.2, 0.8, 15)[:, None]],
    ids=["square", "over-determined", "under-determined"],
)
def test_fit_masses_sparse_path_agrees_with_dense_bvls(monkeypatch, samples) -> None:
    import dampstab.sph.fitting as fitting

    x = lattice(1, 40, 1.0 / 39)
    h = 0.035
    dense = fit_masses(x, profile, h, samples=samples)
    monkeypatch.setattr(fitting, "_DENSE_LIMIT", 0)
    sparse = fit_masses(x, profile, h, samples=samples)
    assert "dense" in dense.solver and "dense" not in sparse.solver
    assert sparse.converged and dense.converged
    assert sparse.determination == dense.determination
    np.testing.assert_allclose(
        sparse.masses, dense.masses, rtol=1e-6, atol=1e-9 * dense.masses.max()
    )


def test_fit_masses_sparse_path_with_active_bounds(monkeypatch) -> None:
    import dampstab.sph.fitting as fitting

    # a density step: the unconstrained fit overshoots to negative masses, so bounds are active
    def step(points: np.ndarray) -> np.ndarray:
        return np.where(points[:, 0] < 0.5, 1000.0, 1.0)

    x = lattice(1, 40, 1.0 / 39)
    dense = fit_masses(x, step, 0.035)
    monkeypatch.setattr(fitting, "_DENSE_LIMIT", 0)
    sparse = fit_masses(x, step, 0.035)
    assert dense.at_bound > 0 and "TRF" in sparse.solver
    assert np.all(sparse.masses >= 0)
    assert np.linalg.norm(sparse.residual) == pytest.approx(
        np.linalg.norm(dense.residual), rel=1e-4
    )


@pytest.mark.parametrize("length", [1e-30, 1e30])
@pytest.mark.parametrize("dim", (2, 3))
def test_sph_force_is_scale_invariant_at_extreme_length_scales(dim: int, length: float) -> None:
    # lengths × L, masses × L^d (same densities and pressures), velocities and c unchanged
    # (μ_ij = h v·x/(r² + εh²) is then scale-free): F ∝ L^(d-1), F_x ∝ L^(d-2), F_v ∝ L^(d-1)
    x, v, m, spacing = perturbed_block(dim, seed=40 + dim)
    base = SPHForce.with_sound_speed(1.3 * spacing, 1000.0, 10.0, viscosity=0.3)
    scaled = SPHForce.with_sound_speed(1.3 * spacing * length, 1000.0, 10.0, viscosity=0.3)
    f0 = base.evaluate(x, v, m)
    f1 = scaled.evaluate(x * length, v, m * length**dim)
    np.testing.assert_allclose(
        f1,
        f0 * length ** (dim - 1),
        rtol=1e-10,
        atol=1e-10 * np.abs(f0).max() * length ** (dim - 1),
    )
    jx0, jv0 = base.jacobians(x, v, m)
    jx1, jv1 = scaled.jacobians(x * length, v, m * length**dim)
    np.testing.assert_allclose(
        jx1.toarray(),
        jx0.toarray() * length ** (dim - 2),
        rtol=1e-9,
        atol=1e-10 * np.abs(jx0.toarray()).max() * length ** (dim - 2),
    )
    np.testing.assert_allclose(
        jv1.toarray(),
        jv0.toarray() * length ** (dim - 1),
        rtol=1e-9,
        atol=1e-10 * np.abs(jv0.toarray()).max() * length ** (dim - 1),
    )


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    dim=st.sampled_from(DIMS),
    name=st.sampled_from(ALL_KERNELS),
    model=st.sampled_from(["laminar", "artificial"]),
)
def test_momentum_conservation_property(seed: int, dim: int, name: str, model: str) -> None:
    rng = np.random.default_rng(seed)
    n = 25
    x = rng.uniform(0.0, 0.4, size=(n, dim))
    v = rng.normal(size=(n, dim))
    m = rng.uniform(0.5, 2.0, size=n)
    force = SPHForce.with_sound_speed(
        0.08, 50.0, 5.0, kernel=name, viscosity=0.4, viscosity_model=model
    )
    f = force.evaluate(x, v, m)
    scale = np.abs(f).max() * n + 1e-300
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12 * scale)
    if dim == 2:
        torque = np.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0])
        assert abs(torque) <= 1e-12 * scale
