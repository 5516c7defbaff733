"""max_stable_step for the explicit Runge–Kutta methods (Heun, midpoint, RK4).

The library computes ``h* = τ*(c)/|λ|`` from the first positive root of the ray
polynomial ``P(τ; c) = (|R(τe^{iθ})|² − 1)/τ`` (Cardano for RK2, a seeded Newton
step for RK4; see ``dampstab.integrators._rk_rays.ray_limit``). Every
check here uses a reference that shares none of that code: nodepy's exact
stability function turned into ``P`` by sympy and solved by mpmath at 50
digits; a spectral-radius bisection on the amplification matrix; the
literature's boundary values; the stability predicate of ``analyze_step``; the
generic log scan of ``ExplicitRungeKutta.closed_form_max_stable_step``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from dampstab.accuracy import analyze_step, max_stable_step
from dampstab.integrators import ExplicitRungeKutta, _rk_rays, amplification_matrix, get

RK_METHODS = ("heun", "midpoint", "rk4")
NODEPY_NAMES = {"heun": "Heun22", "midpoint": "Mid22", "rk4": "RK44"}
EPS = float(np.finfo(float).eps)


# ---------------------------------------------------------------- the high-precision reference


@functools.cache
def _exact_ray_polynomial(name: str):
    """``P(t, c)`` as a sympy Poly in t, from nodepy's exact stability function."""
    import nodepy.runge_kutta_method as rkm
    import sympy as sp

    numerator, denominator = rkm.loadRKM(NODEPY_NAMES[name]).stability_function(mode="exact")
    assert list(denominator.coeffs) == [1]
    coefficients = [sp.nsimplify(a) for a in numerator.coeffs[::-1]]  # ascending
    t, c = sp.symbols("t c", real=True)
    sine = sp.sqrt(1 - c**2)

    def stability(w):
        return sum(a * w**k for k, a in enumerate(coefficients))

    excess = sp.expand(stability(t * (c + sp.I * sine)) * stability(t * (c - sp.I * sine)) - 1)
    assert not excess.has(sp.I)
    return sp.Poly(sp.expand(sp.cancel(excess / t)), t), t, c


@functools.cache
def _mp_coefficient_functions(name: str):
    import sympy as sp

    poly, _, c = _exact_ray_polynomial(name)
    return [sp.lambdify(c, a, "mpmath") for a in reversed(poly.all_coeffs())]  # ascending


def _mp_max_stable_step(name: str, a_x: float, a_v: float, unit: float = 1.0):
    """h* at 50 digits: the smallest positive root of P(τ; c) (mpmath.polyroots) over |λ|.

    ``c`` and ``|λ|`` come from the exact inputs: a complex pair has ``|λ| = √(−a_x)``
    and ``c = a_v/(2|λ|)``; real roots ``c = −1`` and the largest ``|λ|``.
    ``unit`` (> 0) only rescales τ = unit·x for polyroots (roots near 1); it does not pick
    the root.
    """
    import mpmath

    with mpmath.workdps(50):
        ax, av = mpmath.mpf(a_x), mpmath.mpf(a_v)
        disc = av * av + 4 * ax
        if disc < 0:
            modulus = mpmath.sqrt(-ax)
            c = av / (2 * modulus)
        else:
            modulus = (-av + mpmath.sqrt(disc)) / 2
            c = mpmath.mpf(-1)
        coefficients = [mpmath.mpf(f(c)) for f in _mp_coefficient_functions(name)]
        while coefficients[0] == 0:  # exact zeros (c = 0: the undamped ray)
            coefficients = coefficients[1:]
        if coefficients[0] > 0:
            return mpmath.mpf(0)  # |R| > 1 at every small step on this ray
        scale = mpmath.mpf(unit) if unit > 0 else mpmath.mpf(1)
        scaled = [a * scale**k for k, a in enumerate(coefficients)]
        roots = mpmath.polyroots(scaled[::-1], maxsteps=400, extraprec=400)
        positive = [mpmath.re(r) for r in roots if abs(mpmath.im(r)) < 1e-30 and mpmath.re(r) > 0]
        return scale * min(positive) / modulus


def _ulps(got: float, expected) -> float:
    import mpmath

    if expected == 0:
        return 0.0 if got == 0 else math.inf
    return float(abs((mpmath.mpf(got) - expected) / expected)) / EPS


def _random_systems(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """ω log-uniform over 1e-150…1e150; ζ = 0, log-uniform 1e-12…1e12, a few ulps from 1."""
    rng = np.random.default_rng(seed)
    omega = 10.0 ** rng.uniform(-150, 150, n)
    zeta = 10.0 ** rng.uniform(-12, 12, n)
    zeta[:4] = 0.0
    zeta[4:12] = 1.0 + rng.integers(-6, 7, 8) * EPS
    zeta[12:20] = rng.uniform(0.9, 1.1, 8)
    return -(omega * omega), -2.0 * zeta * omega


# ---------------------------------------------------------------- against the references


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n == "rk4" else n for n in RK_METHODS]
)
def test_matches_the_50_digit_ray_root(name):
    """Random systems over 300 decades, ζ from 0 to 1e12 and a few ulps from 1, a_x = 0."""
    a_x, a_v = _random_systems(11, 120)
    a_x = np.concatenate([a_x, [0.0, 0.0, -1.0, -4.0, -1e-300, -1e300]])
    a_v = np.concatenate([a_v, [-1.0, -1e-300, -2.0, -4.0, -2e-150, -2e150]])
    got = max_stable_step(name, a_x, a_v)
    worst = 0.0
    for x, v, h in zip(a_x, a_v, got, strict=True):
        omega = math.sqrt(-x) if x < 0 else abs(v)
        expected = _mp_max_stable_step(name, x, v, unit=h * omega if h > 0 else 1.0)
        ulps = _ulps(h, expected)
        worst = max(worst, ulps)
        assert ulps <= 8, (name, x, v, h, expected)
    assert worst <= 8


@pytest.mark.parametrize("name", RK_METHODS)
def test_damping_a_few_ulps_from_critical(name):
    """ζ = 1 + k eps, k = −8 … 8: the complex side, the double root and the real side."""
    omega = 3.0
    k = np.arange(-8, 9)
    a_v = -2.0 * omega * (1.0 + k * EPS)
    a_x = np.full(k.shape, -omega * omega)
    got = max_stable_step(name, a_x, a_v)
    for x, v, h in zip(a_x, a_v, got, strict=True):
        assert _ulps(h, _mp_max_stable_step(name, x, v, unit=h * omega)) <= 8, (name, v, h)


@pytest.mark.parametrize("name", ["heun", "midpoint"])
def test_damping_ratio_below_the_float_range_still_gives_its_step(name):
    """ζ ≈ 1e-320 (c = Re λ/|λ| is subnormal or 0): RK2 has h* ≈ 2ζ^{1/3}/ω > 0, not 0."""
    a_x = np.array([-1e226, -1e300, -1.0, -1e150])
    a_v = np.array([-1.5e-210, -1e-170, -1e-320, -1e-300])
    got = max_stable_step(name, a_x, a_v)
    assert np.all(got > 0)
    for x, v, h in zip(a_x, a_v, got, strict=True):
        assert _ulps(h, _mp_max_stable_step(name, x, v, unit=h * math.sqrt(-x))) <= 8
    # RK4: the undamped limit 2√2/ω, to rounding
    np.testing.assert_allclose(
        max_stable_step("rk4", a_x, a_v), max_stable_step("rk4", a_x, 0.0), rtol=2 * EPS
    )


def _spectral_radius(name, h, a_x, a_v):
    g = amplification_matrix(name, h, a_x, a_v)
    return np.max(np.abs(np.linalg.eigvals(g)), axis=-1)


@pytest.mark.parametrize("name", RK_METHODS)
def test_agrees_with_spectral_radius_bisection(name):
    """Bisection on max|eig G(h)| ≤ 1 + 1e-13 from [0, 4/|λ|max] (τ* < 3 on every ray)."""
    rng = np.random.default_rng(3)
    n = 60
    omega = 10.0 ** rng.uniform(-3, 3, n)
    # (not ζ = 1: eigvals of the defective double root are only good to √eps)
    zeta = np.concatenate([10.0 ** rng.uniform(-2, 1, n - 4), [0.999, 0.5, 2.0, 0.0]])
    if name != "rk4":
        zeta[-1] = 0.3  # Heun undamped: ρ − 1 = (ωh)⁴/8 is below the slack at small steps
    a_x, a_v = -(omega**2), -2.0 * zeta * omega
    fastest = omega * np.where(zeta > 1, zeta + np.sqrt(np.abs(zeta * zeta - 1)), 1.0)
    lo, hi = np.zeros(n), 4.0 / fastest
    assert np.all(_spectral_radius(name, hi, a_x, a_v) > 1.0 + 1e-13)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        stable = _spectral_radius(name, mid, a_x, a_v) <= 1.0 + 1e-13
        lo, hi = np.where(stable, mid, lo), np.where(stable, hi, mid)
    np.testing.assert_allclose(max_stable_step(name, a_x, a_v), lo, rtol=1e-9)


def test_literature_boundary_values():
    """Hairer & Wanner, Solving ODEs II, §IV.2: RK4 is stable on [−2.785…, 0] and on the
    imaginary axis up to 2√2; RK2 (1 + z + z²/2) on [−2, 0] and nowhere on iℝ but 0."""
    import mpmath

    with mpmath.workdps(50):
        # R(−τ) = 1 ⇔ τ³ − 4τ² + 12τ − 24 = 0 for RK4 (R(−τ) = −1 has no real root)
        real_limit = mpmath.findroot(lambda t: t**3 - 4 * t**2 + 12 * t - 24, 2.8)
    assert str(real_limit)[:12] == "2.7852935634"
    for a_x, a_v, scale in [
        (0.0, -1.0, 1.0),
        (-1.0, -2.0, 1.0),
        (-4.0, -5.0, 4.0),
        (0.0, -(2.0**-600), 2.0**-600),
    ]:
        # real eigenvalues: the largest |λ| reaches the real-axis limit first
        assert max_stable_step("heun", a_x, a_v) == 2.0 / scale
        assert max_stable_step("midpoint", a_x, a_v) == 2.0 / scale
        assert max_stable_step("rk4", a_x, a_v) == float(real_limit) / scale
    for omega in (1e-150, 1.0, 3.0, 1e150):
        assert max_stable_step("rk4", -omega * omega, 0.0) * omega == pytest.approx(
            2.0 * math.sqrt(2.0), rel=4 * EPS
        )
        assert max_stable_step("heun", -omega * omega, 0.0) == 0.0
        assert not bool(analyze_step("heun", 1e-3 / omega, -omega * omega, 0.0).stable)


# ---------------------------------------------------------------- the boundary itself


@pytest.mark.parametrize("name", RK_METHODS)
def test_stable_just_below_unstable_just_above(name):
    """analyze_step's own predicate (|R|² − 1 from its ray polynomial) at h*(1 ∓ 1e-12)."""
    rng = np.random.default_rng(8)
    n = 300
    omega = 10.0 ** rng.uniform(-100, 100, n)
    zeta = np.concatenate([10.0 ** rng.uniform(-6, 6, n - 3), [1.0, 1.0 + 4 * EPS, 1 - 4 * EPS]])
    a_x, a_v = -(omega**2), -2.0 * zeta * omega
    limit = max_stable_step(name, a_x, a_v)
    assert np.all((limit > 0) & np.isfinite(limit))
    assert np.all(analyze_step(name, limit * (1 - 1e-12), a_x, a_v).stable)
    assert not np.any(analyze_step(name, limit * (1 + 1e-12), a_x, a_v).stable)


def test_critical_double_root_is_defective_at_the_limit():
    """ζ = 1: G = R(hA) has the double root R(hμ); at h* it is on the unit circle and
    defective (unstable), just below it is inside: the limit is a supremum."""
    for name in RK_METHODS:
        limit = max_stable_step(name, -1.0, -2.0)
        assert bool(analyze_step(name, limit * (1 - 1e-12), -1.0, -2.0).stable)
        if name != "rk4":  # heun: hμ = −2 exactly, R = 1 exactly
            assert not bool(analyze_step(name, limit, -1.0, -2.0).stable)


# ---------------------------------------------------------------- the root structure


def test_rk4_ray_polynomial_has_exactly_one_positive_root():
    """Why the computed root is the *first* sign change: on c ∈ [−1, 0) the number of
    positive roots of P(·; c) can only change where its discriminant in τ vanishes
    (P(0; c) = 2c ≠ 0, constant leading coefficient). Exact arithmetic (sympy, Sturm)."""
    import sympy as sp

    poly, t, c = _exact_ray_polynomial("rk4")
    discriminant = sp.Poly(sp.discriminant(poly.as_expr(), t), c)
    inside = [r for r in discriminant.real_roots() if -1 < r < 0]
    assert len(inside) == 1
    c_double = inside[0]
    # one rational point in each sub-interval, and the end c = −1 (the real axis)
    for point in (sp.Integer(-1), sp.Rational(-1, 2), sp.Rational(-1, 20), sp.Rational(-1, 10**6)):
        p = sp.Poly(poly.as_expr().subs(c, point), t)
        assert p.count_roots(0, sp.oo) == 1, point
    assert sp.Rational(-1, 2) < c_double < sp.Rational(-1, 20)
    # the double root there is negative (it never crosses into τ > 0)
    at_double = sp.Poly(poly.as_expr().subs(c, c_double.evalf(40)), t).nroots(n=30)
    real = sorted(float(sp.re(r)) for r in at_double if abs(sp.im(r)) < 1e-6)
    pairs = [(a, b) for a, b in zip(real, real[1:], strict=False) if abs(a - b) < 1e-5]
    assert len(pairs) == 1 and pairs[0][0] < 0


def test_rk2_ray_polynomial_is_monotone():
    """P = 2c + 2c²τ + cτ² + τ³/4: ∂P/∂τ has discriminant −2c² < 0, one real root."""
    import sympy as sp

    for name in ("heun", "midpoint"):
        poly, t, c = _exact_ray_polynomial(name)
        assert sp.expand(poly.as_expr() - (2 * c + 2 * c**2 * t + c * t**2 + t**3 / 4)) == 0
        slope = sp.diff(poly.as_expr(), t)
        assert sp.expand(sp.discriminant(slope, t) + 2 * c**2) == 0


def test_rk4_seed_is_in_the_newton_basin_everywhere():
    """The seed table is good to 1e-8 on a dense grid of c (one Newton step then
    reaches the root to rounding), and the converged root is a root to ~1 ulp."""
    c = np.concatenate(
        [
            np.linspace(-1.0, 0.0, 20001),
            -(10.0 ** -np.arange(1, 300, 7.0)),
            -1.0 + 10.0 ** -np.arange(1, 16, 1.0),
        ]
    )
    tau, converged = _rk_rays._rk4_ray_root(c)
    assert np.all(converged)
    # the table's bisection bracket [2, 3.5] holds a sign change for every c
    value_low, _ = _rk_rays._rk4_ray_polynomial(np.full(c.shape, 2.0), c)
    value_high, _ = _rk_rays._rk4_ray_polynomial(np.full(c.shape, 3.5), c)
    assert np.all(value_low < 0) and np.all(value_high > 0)
    table = _rk_rays._rk4_seed_table()
    n = table.shape[0]
    position = (c + 1.0) * n
    cell = np.minimum(position.astype(np.intp), n - 1)
    t = position - cell
    a = table[cell]
    seed = ((a[:, 3] * t + a[:, 2]) * t + a[:, 1]) * t + a[:, 0]
    assert np.max(np.abs(seed - tau) / tau) < 1e-8
    assert 2.6155 < tau.min() < 2.6156 and 2.9601 < tau.max() < 2.9602


def test_a_wrong_seed_falls_back_to_the_generic_scan(monkeypatch):
    """A seed outside the Newton basin is detected (step > 1e-7 τ) and those systems are
    solved by the integrator's generic scan instead: the answer stays right."""
    a_x, a_v = _random_systems(5, 40)
    expected = max_stable_step("rk4", a_x, a_v)
    bad = np.zeros_like(_rk_rays._rk4_seed_table())
    bad[:, 0] = 2.0
    monkeypatch.setattr(_rk_rays, "_rk4_seed_table", lambda: bad)
    assert not np.any(_rk_rays._rk4_ray_root(np.array([-0.9, -0.5, -0.1]))[1])
    np.testing.assert_allclose(max_stable_step("rk4", a_x, a_v), expected, rtol=1e-13)


# ---------------------------------------------------------------- semantics, shapes, scale


@pytest.mark.parametrize("name", RK_METHODS)
def test_agrees_with_the_generic_ray_scan(name):
    """The integrator's log scan + bisection (the previous implementation) to ~10 ulps:
    that scan evaluates P in the monomial basis, which cancels 20-fold near c = −1."""
    a_x, a_v = _random_systems(21, 400)
    fast = max_stable_step(name, a_x, a_v)
    scan = get(name)._scanned_max_stable_step(a_x, a_v)
    np.testing.assert_allclose(fast, scan, rtol=32 * EPS)


@pytest.mark.parametrize("name", RK_METHODS)
@pytest.mark.parametrize("power", [-1000, -400, 400, 1000])
def test_exact_time_rescaling(name, power):
    """h*(s²a_x, s a_v) = h*(a_x, a_v)/s for s = 2^(power/2), to rounding."""
    omega = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 3.0])
    zeta = np.array([0.0, 0.1, 1.0, 7.0, 1e6, 0.0, 0.5])
    a_x = -(omega**2)
    a_v = -2.0 * zeta * np.where(omega > 0, omega, 1.0)
    a_v[5] = -1.0
    reference = max_stable_step(name, a_x, a_v)
    half = power // 2
    scaled = max_stable_step(name, np.ldexp(a_x, 2 * half), np.ldexp(a_v, half))
    np.testing.assert_allclose(np.ldexp(scaled, half), reference, rtol=4 * EPS, atol=0)


@pytest.mark.parametrize("name", RK_METHODS)
def test_ill_posed_free_extreme_and_shapes(name):
    """0 for ill-posed and free systems; inf where h* overflows; no NaN, no warning
    (RuntimeWarnings are errors in this suite); shapes broadcast, scalars give floats."""
    got = max_stable_step(name, [1.0, -1.0, 0.0, 0.0, -1e-308], [0.0, 0.5, 0.0, -5e-324, 0.0])
    assert got[:3].tolist() == [0.0, 0.0, 0.0]
    assert got[3] == math.inf  # 2/5e-324 is beyond the float range
    assert (got[4] > 1e153) if name == "rk4" else (got[4] == 0.0)
    grid = max_stable_step(name, -np.logspace(-300, 300, 5)[:, None], -np.logspace(-300, 300, 7))
    assert grid.shape == (5, 7) and np.all(np.isfinite(grid) & (grid > 0))
    assert isinstance(max_stable_step(name, -1.0, -0.5), float)
    assert np.asarray(max_stable_step(name, np.zeros((0, 3)), np.zeros((0, 3)))).shape == (0, 3)


@dataclass(frozen=True)
class _Kutta3(ExplicitRungeKutta):
    """Kutta's third-order method: not a polynomial with a direct root, so the scan runs."""

    name: ClassVar[str] = "kutta3_test"
    description: ClassVar[str] = "Kutta RK3 (test only, not registered)"
    order: ClassVar[int] = 3
    force_evaluations: ClassVar[int] = 3
    tableau_a: ClassVar[tuple[tuple[float, ...], ...]] = ((), (0.5,), (-1.0, 2.0))
    tableau_b: ClassVar[tuple[float, ...]] = (1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0)


def test_other_explicit_runge_kutta_methods_use_the_generic_scan():
    method = _Kutta3()
    assert _rk_rays.truncated_exponential_degree(method.stability_polynomial()) is None
    a_x, a_v = np.array([-1.0, -1.0, 0.0]), np.array([0.0, -0.4, -1.0])
    np.testing.assert_array_equal(
        max_stable_step(method, a_x, a_v), method._scanned_max_stable_step(a_x, a_v)
    )
    # RK3 on the imaginary axis: stable up to √3 (Hairer & Wanner §IV.2)
    assert max_stable_step(method, -1.0, 0.0) == pytest.approx(math.sqrt(3.0), rel=1e-14)
