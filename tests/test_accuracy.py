"""Tests of dampstab.accuracy: analyze_step and max_stable_step against references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dampstab.accuracy import (
    STEP_RINGING,
    StepAnalysis,
    analyze_matrix,
    analyze_step,
    max_stable_step,
    regime_label,
    search_max_stable_step,
)
from dampstab.integrators import HHT, METHODS, get
from dampstab.regimes import (
    Regime,
    classify,
    damping_ratio,
    eigenvalues,
    natural_frequency,
    propagator,
)

NAMES = sorted(METHODS)


# ---------------------------------------------------------------- the exact propagator


@pytest.mark.parametrize(
    ("a_x", "a_v"),
    [
        (-4.0, -0.4),
        (-1.0, 0.0),
        (-4.0, -10.0),
        (-4.0, -4.0),
        (-1e6, -2e3 * (1 + 4e-16)),
        (-1.0, -5.0),
    ],
)
@pytest.mark.parametrize("h", [1e-3, 0.3, 1.2])
def test_exact_propagator_gives_back_omega_and_zeta(a_x, a_v, h):
    omega = float(natural_frequency(a_x))
    if h * omega * math.sqrt(max(1 - float(damping_ratio(a_x, a_v)) ** 2, 0.0)) >= math.pi:
        pytest.skip("damped frequency above Nyquist: aliased by definition")
    if h * abs(a_v) > 600:
        pytest.skip("the entries of e^{Ah} underflow: nothing left to analyze")
    r = analyze_matrix(propagator(a_x, a_v, h), h, a_x, a_v)
    # a (near-)critical double root is split by ~√eps in the matrix: per-root errors to that level,
    # while ω̄ and ζ̄ (symmetric functions of the pair) stay exact
    per_root = 1e-7 if int(classify(a_x, a_v)) == Regime.CRITICAL else 1e-9
    assert r.numerical_frequency == pytest.approx(omega, rel=1e-9)
    assert r.numerical_damping_ratio == pytest.approx(
        float(damping_ratio(a_x, a_v)), rel=1e-9, abs=1e-12
    )
    assert bool(r.regime_preserved), (
        regime_label(r.numerical_regime),
        regime_label(r.exact_regime),
    )
    assert bool(r.stable)
    assert float(r.period_error) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(r.amplitude_error, 0.0, atol=per_root)
    np.testing.assert_allclose(r.phase_error, 0.0, atol=per_root)


def test_step_analysis_fields_and_shapes():
    r = analyze_step("rk4", np.array([0.1, 0.2, 0.4])[:, None], -1.0, np.array([0.0, -0.5]))
    assert isinstance(r, StepAnalysis)
    assert (
        r.principal.shape
        == r.exact.shape
        == r.amplitude_error.shape
        == r.phase_error.shape
        == (3, 2, 2)
    )
    for name in (
        "spectral_radius",
        "stable",
        "numerical_frequency",
        "numerical_damping_ratio",
        "period_error",
        "numerical_regime",
        "regime_preserved",
    ):
        assert getattr(r, name).shape == (3, 2), name
    d = r.as_dict()
    assert d["numerical_regime"][0][0] == "under-damped" and d["exact_regime"][0][0] == "undamped"
    assert regime_label(STEP_RINGING) == "step-ringing"


@pytest.mark.parametrize("name", NAMES)
def test_principal_roots_are_roots_of_g(name):
    from dampstab.integrators import amplification_matrix

    for h, a_x, a_v in [(0.3, -4.0, -0.4), (0.7, -1.0, -3.0), (2.5, -1.0, -0.1)]:
        r = analyze_step(name, h, a_x, a_v)
        eig = np.linalg.eigvals(amplification_matrix(name, h, a_x, a_v))
        for g in r.principal:
            assert np.min(np.abs(eig - g)) <= 1e-10 * max(1.0, abs(g))
        assert float(r.spectral_radius) == pytest.approx(np.max(np.abs(eig)), rel=1e-10)


# ---------------------------------------------------------------- stability at the boundary


def test_central_difference_defective_double_root_at_omega_h_2():
    r = analyze_step("central_difference", 2.0, -1.0, 0.0)
    np.testing.assert_array_equal(r.principal, [-1.0, -1.0])
    assert not bool(r.stable) and float(r.spectral_radius) == 1.0
    below = analyze_step("central_difference", np.nextafter(2.0, 0.0), -1.0, 0.0)
    assert bool(below.stable)
    assert not bool(analyze_step("central_difference", np.nextafter(2.0, 3.0), -1.0, 0.0).stable)
    assert max_stable_step("central_difference", -1.0, 0.0) == 2.0
    # damped: at ωh = 2 the root −1 is simple, still the limit (Hughes 2000, §9.1)
    assert max_stable_step("central_difference", -1.0, -0.5) == pytest.approx(2.0, rel=1e-15)


def test_free_system_is_never_stable():
    for name in NAMES:
        assert max_stable_step(name, 0.0, 0.0) == 0.0
        assert not bool(analyze_step(name, 0.1, 0.0, 0.0).stable)


# ---------------------------------------------------------------- literature limits


def test_literature_limits():
    w = 3.0
    assert max_stable_step("central_difference", -w * w, 0.0) * w == pytest.approx(2.0, rel=1e-15)
    assert max_stable_step("verlet", -w * w, 0.0) * w == pytest.approx(2.0, rel=1e-15)
    assert max_stable_step("newmark_linear", -w * w, 0.0) * w == pytest.approx(
        2 * math.sqrt(3), rel=1e-14
    )
    assert max_stable_step("rk4", -w * w, 0.0) * w == pytest.approx(2 * math.sqrt(2), rel=1e-14)
    assert max_stable_step("symplectic_euler", -w * w, 0.0) * w == pytest.approx(2.0, rel=1e-15)
    for name in (
        "newmark",
        "trapezoidal",
        "implicit_midpoint",
        "backward_euler",
        "bdf2",
        "hht",
        "generalized_alpha",
    ):
        assert max_stable_step(name, -w * w, 0.0) == math.inf, name
    for name in ("forward_euler", "heun", "midpoint"):
        assert max_stable_step(name, -w * w, 0.0) == 0.0, name


@pytest.mark.parametrize(
    ("beta", "gamma"), [(0.0, 0.5), (0.1, 0.5), (1 / 6, 0.5), (0.05, 0.6), (0.2, 0.7)]
)
@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.7, 1.0, 3.0])
def test_newmark_critical_frequency_hughes(beta, gamma, zeta):
    """Ω_crit = (ζ(γ − ½) + √(γ/2 − β + ζ²(γ − ½)²))/(γ/2 − β) (Hughes 2000, §9.1)."""
    a = gamma / 2 - beta
    expected = (zeta * (gamma - 0.5) + math.sqrt(a + zeta**2 * (gamma - 0.5) ** 2)) / a
    w = 2.0
    got = max_stable_step("newmark", -w * w, -2 * zeta * w, beta=beta, gamma=gamma) * w
    assert got == pytest.approx(expected, rel=1e-13)


@pytest.mark.parametrize("zeta", [0.0, 0.05, 0.5, 1.0, 4.0])
def test_closed_form_damped_limits(zeta):
    w = 1.5
    a_x, a_v = -w * w, -2 * zeta * w
    root = math.sqrt(1 + zeta**2)
    assert max_stable_step("symplectic_euler", a_x, a_v) * w == pytest.approx(
        2 * (root - zeta), rel=1e-14
    )
    assert max_stable_step("symplectic_euler_implicit_damping", a_x, a_v) * w == pytest.approx(
        2 * (root + zeta), rel=1e-14
    )
    fe = 2 * zeta if zeta <= 1 else 2 * (zeta - math.sqrt(zeta**2 - 1))
    assert max_stable_step("forward_euler", a_x, a_v) * w == pytest.approx(fe, rel=1e-12, abs=0)


# ---------------------------------------------------------------- closed forms against the search


SEARCH_SYSTEMS = [
    (-1.0, 0.0),
    (-1.0, -0.1),
    (-1.0, -0.6),
    (-1.0, -2.0),
    (-1.0, -5.0),
    (0.0, -1.0),
    (-1e6, -300.0),
    (-4e-6, -1e-3),
]


@pytest.mark.parametrize("name", NAMES)
def test_closed_form_agrees_with_numeric_search(name):
    a_x = np.array([s[0] for s in SEARCH_SYSTEMS])
    a_v = np.array([s[1] for s in SEARCH_SYSTEMS])
    closed = max_stable_step(name, a_x, a_v)
    found = search_max_stable_step(name, a_x, a_v)
    scale = np.max(np.abs(np.stack([a_v, np.sqrt(np.abs(a_x))])), axis=0)
    for c, f, s, x, v in zip(closed, found, scale, a_x, a_v, strict=True):
        if c == 0.0:
            # the search cannot see growth below rounding; the analysis does at small steps
            assert not bool(analyze_step(name, 1e-3 / s, x, v).stable)
        elif math.isinf(c):
            assert math.isinf(f), (name, x, v, f)
        else:
            assert f == pytest.approx(c, rel=1e-7), (name, x, v)


@pytest.mark.parametrize("name", NAMES)
def test_stable_just_below_and_unstable_just_above_the_limit(name):
    for a_x, a_v in [(-1.0, 0.0), (-1.0, -0.3), (-1.0, -3.0), (-4.0, -4.0)]:
        limit = max_stable_step(name, a_x, a_v)
        if limit == 0.0 or math.isinf(limit):
            assert bool(analyze_step(name, 10.0, a_x, a_v).stable) == math.isinf(limit)
            continue
        assert bool(analyze_step(name, 0.999 * limit, a_x, a_v).stable)
        assert not bool(analyze_step(name, 1.001 * limit, a_x, a_v).stable)


def test_ill_posed_systems_have_no_stable_step():
    for name in NAMES:
        np.testing.assert_array_equal(max_stable_step(name, [1.0, -1.0, 0.0], [0.0, 0.1, 1.0]), 0.0)


def test_max_stable_step_vectorized_scaling_and_types():
    z = np.linspace(0.0, 3.0, 7)
    for name in NAMES:
        grid = max_stable_step(name, -1.0, -2.0 * z[:, None] * np.ones(3))
        assert grid.shape == (7, 3)
        # time rescaling: h_max(s² a_x, s a_v) = h_max(a_x, a_v)/s
        s = 2.0**300  # exact scaling
        np.testing.assert_allclose(
            max_stable_step(name, -s * s, -2.0 * z * s) * s,
            max_stable_step(name, -1.0, -2.0 * z),
            rtol=1e-12,
        )
    assert isinstance(max_stable_step("rk4", -1.0, 0.0), float)
    from dampstab._validation import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="a_x must be finite"):
        max_stable_step("rk4", float("inf"), 0.0)
    with pytest.raises(InvalidParameterError, match="h must be > 0"):
        analyze_step("rk4", 0.0, -1.0, 0.0)


# ---------------------------------------------------------------- period errors


@pytest.mark.parametrize("omega_h", [0.05, 0.5, 1.5])
def test_period_error_exact_forms(omega_h):
    """Undamped: central difference ω̄h = 2 asin(Ω/2), trapezoidal 2 atan(Ω/2),
    Newmark γ = ½: cos ω̄h = 1 − Ω²/(2(1 + βΩ²)) (Hughes 2000, §9.3)."""
    w = omega_h  # ω = 1, h = Ω
    cd = analyze_step("central_difference", w, -1.0, 0.0)
    assert float(cd.period_error) == pytest.approx(
        w / (2 * math.asin(w / 2)) - 1, rel=1e-9, abs=1e-15
    )
    tr = analyze_step("trapezoidal", w, -1.0, 0.0)
    assert float(tr.period_error) == pytest.approx(
        w / (2 * math.atan(w / 2)) - 1, rel=1e-9, abs=1e-15
    )
    for beta in (1 / 12, 1 / 6, 0.3):
        nm = analyze_step("newmark", w, -1.0, 0.0, beta=beta, gamma=0.5)
        exact = w / math.acos(1 - w * w / (2 * (1 + beta * w * w))) - 1
        assert float(nm.period_error) == pytest.approx(exact, rel=1e-8, abs=1e-13)
        assert float(nm.numerical_damping_ratio) == 0.0 and bool(nm.stable)


def test_leading_period_error_terms():
    """(T̄ − T)/T ≈ (β/2 − 1/24)Ω²: −Ω²/24 central difference, +Ω²/12 average acceleration
    (Hughes 2000, §9.3; Krieg & Key 1973)."""
    w = 1e-2
    assert float(
        analyze_step("central_difference", w, -1.0, 0.0).period_error
    ) / w**2 == pytest.approx(-1 / 24, rel=1e-3)
    assert float(analyze_step("trapezoidal", w, -1.0, 0.0).period_error) / w**2 == pytest.approx(
        1 / 12, rel=1e-3
    )
    assert float(analyze_step("newmark_linear", w, -1.0, 0.0).period_error) / w**2 == pytest.approx(
        1 / 24, rel=1e-3
    )
    # RK4 is fourth order in frequency: far smaller
    assert abs(float(analyze_step("rk4", w, -1.0, 0.0).period_error)) < 1e-9


# ---------------------------------------------------------------- every regime


REGIME_CASES = {
    "undamped": (0.3, -1.0, 0.0),
    "under-damped": (0.3, -1.0, -0.4),
    "critical": (0.1, -4.0, -4.0),
    "critical-few-ulps": (0.1, -4.0, -4.0 * (1 + 4 * 2.0**-52)),
    "over-damped": (0.2, -4.0, -10.0),
    "zeta-1e6": (0.5, -1.0, -2e6),
    "stiff-1e8": (1e8, -1.0, -0.2),
    "stiff-over-damped": (1e8, -1.0, -2e6),
    "pure-damping": (0.5, 0.0, -1.0),
    "free": (0.5, 0.0, 0.0),
    "ill-posed": (0.5, 1.0, -0.1),
    "extreme-scale": (1e-150, -1e300, -1e149),
}


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("case", sorted(REGIME_CASES))
def test_every_regime_without_nan_or_warnings(name, case):
    h, a_x, a_v = REGIME_CASES[case]
    r = analyze_step(name, h, a_x, a_v)
    assert np.all(np.isfinite(r.principal)), r.principal
    assert not np.isnan(r.spectral_radius) and not np.isnan(r.period_error)
    assert not np.any(np.isnan(r.amplitude_error)) and not np.any(np.isnan(r.phase_error))
    assert int(r.exact_regime) == int(classify(a_x, a_v))
    if case not in ("free", "ill-posed"):
        assert not np.isnan(r.numerical_frequency) and not np.isnan(r.numerical_damping_ratio)
    if case == "free":
        assert not bool(r.stable)
    assert bool(r.regime_preserved) == (int(r.numerical_regime) == int(r.exact_regime))
    assert bool(r.rings_at_step_frequency) == (int(r.numerical_regime) == STEP_RINGING)


def test_regime_fidelity_known_cases():
    # L-stable backward Euler keeps a stiff over-damped system over-damped
    be = analyze_step("backward_euler", 1e8, -1.0, -2e6)
    assert (
        bool(be.stable)
        and int(be.numerical_regime) == Regime.OVERDAMPED
        and bool(be.regime_preserved)
    )
    # the trapezoidal rule maps the stiff root to ≈ −1: ringing at the step frequency
    tr = analyze_step("trapezoidal", 0.5, -1.0, -2e6)
    assert bool(tr.stable) and bool(tr.rings_at_step_frequency) and not bool(tr.regime_preserved)
    assert np.min(tr.principal.real) < 0 and np.all(tr.principal.imag == 0)
    # BDF2 on the same stiff root: complex principal roots, a spurious oscillation
    bd = analyze_step("bdf2", 0.5, -1.0, -2e6)
    assert bool(bd.stable) and int(bd.numerical_regime) == STEP_RINGING
    # critical damping: the Cayley transform keeps the double root, symplectic Euler splits it
    assert int(analyze_step("trapezoidal", 0.1, -4.0, -4.0).numerical_regime) == Regime.CRITICAL
    assert int(analyze_step("backward_euler", 0.1, -4.0, -4.0).numerical_regime) == Regime.CRITICAL
    assert not bool(analyze_step("symplectic_euler", 0.1, -4.0, -4.0).regime_preserved)
    # non-dissipative methods keep an undamped system undamped (no rounding growth or decay)
    for name in (
        "trapezoidal",
        "implicit_midpoint",
        "central_difference",
        "symplectic_euler",
        "newmark",
    ):
        r = analyze_step(name, 0.5, -1.0, 0.0)
        assert (
            int(r.numerical_regime) == Regime.UNDAMPED and float(r.numerical_damping_ratio) == 0.0
        ), name
    # dissipative ones add damping: HHT, generalized-α at large steps
    assert float(analyze_step("hht", 10.0, -1.0, 0.0, alpha=-0.3).numerical_damping_ratio) > 0.01
    for alpha in (-1 / 3, -0.1):  # ρ∞ = (1 + α)/(1 − α) (Hughes 2000, §9.3)
        rho = float(analyze_step("hht", 1e8, -1.0, 0.0, alpha=alpha).spectral_radius)
        assert rho == pytest.approx((1 + alpha) / (1 - alpha), rel=1e-5)
    ga = analyze_step("generalized_alpha", 1e8, -1.0, 0.0, rho_inf=0.5)
    assert float(ga.spectral_radius) == pytest.approx(0.5, rel=1e-5)  # ρ∞ (Chung & Hulbert 1993)


def test_amplitude_error_without_underflow():
    r = analyze_step("backward_euler", 1e8, -1.0, -2e6)
    # e^{λh} underflows to 0 for the fast root; the ratio is astronomically large, reported inf
    assert r.exact[1] == 0 and r.amplitude_error[1] == math.inf
    assert np.isfinite(r.amplitude_error[0])
    r = analyze_step("forward_euler", 0.5, -4.0, -5.0)  # λ = −1, −4: 1 − 4·0.5 = −1
    assert r.principal[1] == -1.0 and bool(r.rings_at_step_frequency)


def test_jury_cubic_predicate_matches_eigenvalues():
    """The k = 3 stability predicate (Jury conditions) against LAPACK's roots."""
    from dampstab._amplification_roots import _balanced_matrix, _jury_cubic_stable

    rng = np.random.default_rng(3)
    for name, params in [("hht", {"alpha": -0.25}), ("generalized_alpha", {"rho_inf": 0.3})]:
        it = get(name, **params)
        omega_h = 10 ** rng.uniform(-3, 4, 400)
        zeta = np.concatenate([10 ** rng.uniform(-3, 2, 300), -(10 ** rng.uniform(-3, 0, 100))])
        p, q = -(omega_h**2), -2 * zeta * omega_h
        g = _balanced_matrix(it, p, q, omega_h)
        rho = np.max(np.abs(np.linalg.eigvals(g)), axis=-1)
        decided = np.abs(rho - 1) > 1e-9
        np.testing.assert_array_equal(_jury_cubic_stable(g, 1e-12)[decided], (rho <= 1)[decided])


@pytest.mark.parametrize("name", ["hht", "generalized_alpha"])
def test_damped_alpha_methods_search_against_spectral_radius(name):
    """No closed form with damping: the search says unbounded; the roots agree on a sweep."""
    for zeta in (0.02, 0.5, 1.0, 5.0):
        assert max_stable_step(name, -1.0, -2 * zeta) == math.inf
        r = analyze_step(name, np.geomspace(1e-2, 1e4, 25), -1.0, -2 * zeta)
        assert np.all(r.stable) and np.all(r.spectral_radius <= 1 + 1e-12)
    # negative damping: no stable step, and the roots grow at small steps
    assert max_stable_step(name, -1.0, 0.1) == 0.0
    assert float(analyze_step(name, 0.1, -1.0, 0.1).spectral_radius) > 1


# ---------------------------------------------------------------- continuation of the k = 3 roots


def _point_by_point_continuation(integrator, p, q, z):
    """The principal-root continuation written point by point (reference).

    One 3×3 ``numpy.linalg.eigvals`` per point and continuation step, the
    steps ``t_j = min(1, t₀ 1.02^j)`` from ``t₀ = 1e-3/max|z|`` until ``t = 1``,
    matching to the secant prediction (linear in ``log t`` from the last two
    steps) by brute force over ``itertools.permutations``.
    """
    import itertools

    from dampstab._amplification_roots import _balanced_matrix

    k = integrator.state_size
    out = np.empty(p.shape + (2,), dtype=complex)
    for index in np.ndindex(p.shape):
        pi, qi, zi = float(p[index]), float(q[index]), z[index]
        nu = float(np.max(np.abs(zi)))

        def roots(t, pi=pi, qi=qi, nu=nu):
            m = _balanced_matrix(
                integrator, np.array(t * t * pi), np.array(t * qi), np.array(t * nu)
            )
            return np.linalg.eigvals(m)

        t = min(1.0, 1e-3 / nu) if nu > 0 else 1.0
        start = roots(t)
        target = np.exp(t * zi)
        first = int(np.argmin(np.abs(start - target[0])))
        others = [i for i in range(k) if i != first]
        second = others[int(np.argmin(np.abs(start[others] - target[1])))]
        current = start[[first, second] + [i for i in range(k) if i not in (first, second)]]
        t0, j = t, 0
        previous, t_previous = current, t
        while t < 1.0:
            j += 1
            t_new = min(1.0, t0 * 1.02**j)
            new = roots(t_new)
            # secant prediction in log t from the last two matched steps
            back = math.log(t) - math.log(t_previous)
            ratio = (math.log(t_new) - math.log(t)) / back if back > 0 else 0.0
            predicted = current + (current - previous) * ratio
            best = min(
                itertools.permutations(range(k)),
                key=lambda perm, new=new, predicted=predicted: float(
                    np.sum(np.abs(new[list(perm)] - predicted))
                ),
            )
            previous, t_previous = current, t
            current, t = new[list(best)], t_new
        pair = current[:2]
        swap = (
            pair[1].real > pair[0].real
            if pair[0].imag == 0 and pair[1].imag == 0
            else pair[1].imag > pair[0].imag
        )
        out[index] = pair[::-1] if swap else pair
    return out


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("hht", {"alpha": -0.3}),
        ("generalized_alpha", {"rho_inf": 0.8}),
        ("generalized_alpha", {"rho_inf": 0.0}),
    ],
)
def test_vectorized_continuation_equals_point_by_point_reference(name, params):
    """The stacked, sorted continuation gives the roots of the simple per-point loop."""
    from dampstab._amplification_roots import _continued_roots
    from dampstab.integrators import numeric

    rng = np.random.default_rng(11)
    it = numeric(get(name, **params))
    omega_h = 10 ** rng.uniform(-5, 5, (2, 6))  # some below the 1e-3 start: no step at all
    zeta = np.where(rng.random((2, 6)) < 0.2, 0.0, 10 ** rng.uniform(-3, 3, (2, 6)))
    p, q = -(omega_h**2), -2.0 * zeta * omega_h
    z = eigenvalues(p, q)  # λh of the dimensionless system (h = 1)
    _, principal = _continued_roots(it, p, q, z)
    reference = _point_by_point_continuation(it, p, q, z)
    np.testing.assert_allclose(principal, reference, rtol=1e-13, atol=1e-15)
    assert principal.shape == p.shape + (2,)


def _alpha_family_radius_mp(name, value, omega_h, zeta):
    """Exact spectral radius of HHT / generalized-α, from the characteristic polynomial.

    With ``z`` the root of ``(x, hv, h²a)₁ = z (x, hv, h²a)₀`` the step equations
    (Newmark update plus the α-balance) give
    ``P(z) = ((1 − α_m)z + α_m)(z − 1)² − p c(z)[(1 − γ + γz) + (z − 1)(½ − β + βz)]
    − q c(z)(z − 1)(1 − γ + γz)``, ``c(z) = (1 − α_f)z + α_f``, ``p = h²a_x``,
    ``q = h a_v`` -- evaluated with exact rational parameters at 60 digits.
    """
    import mpmath as mp

    with mp.workdps(60):
        v = mp.mpf(value)
        if name == "hht":
            am, af = mp.mpf(0), -v
            gamma, beta = (1 - 2 * v) / 2, (1 - v) ** 2 / 4
        else:
            am, af = (2 * v - 1) / (v + 1), v / (v + 1)
            gamma, beta = mp.mpf(1) / 2 - am + af, (1 - am + af) ** 2 / 4
        w = mp.mpf(omega_h)
        p, q = -w * w, -2 * mp.mpf(zeta) * w

        def poly(z):
            c = (1 - af) * z + af
            stiffness = (1 - gamma + gamma * z) + (z - 1) * (mp.mpf(1) / 2 - beta + beta * z)
            return (
                ((1 - am) * z + am) * (z - 1) ** 2
                - p * c * stiffness
                - q * c * (z - 1) * (1 - gamma + gamma * z)
            )

        nodes = [mp.mpf(i) for i in range(4)]
        coeffs = mp.lu_solve(
            mp.matrix([[x**k for k in range(3, -1, -1)] for x in nodes]),
            mp.matrix([poly(x) for x in nodes]),
        )
        roots = mp.polyroots([coeffs[i] for i in range(4)], maxsteps=400, extraprec=400)
        return float(max(abs(r) for r in roots))


@pytest.mark.parametrize(
    ("name", "value", "params"),
    [
        ("generalized_alpha", "0.8", {"rho_inf": 0.8}),
        ("generalized_alpha", "0.5", {"rho_inf": 0.5}),
        ("generalized_alpha", "0", {"rho_inf": 0.0}),
        ("hht", "-0.3", {"alpha": -0.3}),
    ],
)
@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_alpha_family_spectral_radius_at_huge_steps_documented_accuracy(name, value, params, zeta):
    """The eps^(1/3) limit of analyze_step's Notes: the triple root at −ρ∞ (HHT: double).

    Bounds (absolute, ρ ≤ 1): 1e-10 up to ωh = 1e4, 1e-8 at 1e6, 5e-6 at 1e8 and 1e12
    for generalized-α; HHT's double root loses only √eps: 1e-7 everywhere.
    """
    for omega_h, bound in [(1e2, 1e-10), (1e4, 1e-10), (1e6, 1e-8), (1e8, 5e-6), (1e12, 5e-6)]:
        if name == "hht":
            bound = max(min(bound, 1e-7), 1e-10)
        r = analyze_step(name, 1.0, -(omega_h**2), -2 * zeta * omega_h, **params)
        exact = _alpha_family_radius_mp(name, value, omega_h, zeta)
        computed = float(r.spectral_radius)
        assert abs(computed - exact) <= bound, (omega_h, computed, exact)
        assert bool(r.stable)
    # the example of the Notes
    if name == "generalized_alpha" and value == "0.8" and zeta == 0.0:
        r = analyze_step(name, 1.0, -1e16, 0.0, rho_inf=0.8)
        exact = _alpha_family_radius_mp(name, value, 1e8, 0.0)
        assert exact == pytest.approx(0.80000361, abs=5e-9)
        assert abs(float(r.spectral_radius) / exact - 1) < 5e-6


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("generalized_alpha", {"rho_inf": 1.0}),
        ("generalized_alpha", {"rho_inf": 0.0}),
        ("hht", {"alpha": 0.0}),
        ("hht", {"alpha": -1.0 / 3.0}),
    ],
)
def test_alpha_family_stability_on_the_unit_circle(name, params):
    """k = 3 at the boundary: simple unit-modulus roots are stable, the free system's
    defective double root 1 is not; the search's predicate (Jury on one matrix) agrees
    with analyze_step's, whose roots come from LAPACK."""
    from dampstab._amplification_roots import _spectrum
    from dampstab.integrators import numeric

    it = numeric(get(name, **params))
    omega_h = np.geomspace(1e-4, 1e8, 25)
    for zeta in (0.0, 1e-12, 0.5, 1.0, 1e3):
        r = analyze_step(name, omega_h, -1.0, -2 * zeta, **params)
        p, q = -(omega_h**2), -2 * zeta * omega_h
        predicate = _spectrum(it, p, q, eigenvalues(p, q), continuation=False).stable
        np.testing.assert_array_equal(predicate, r.stable)
        assert np.all(r.stable)
        assert max_stable_step(name, -1.0, -2 * zeta, **params) == math.inf
    if params in ({"rho_inf": 1.0}, {"alpha": 0.0}):
        # no numerical dissipation: the principal roots are exactly on the unit circle, simple
        undamped = analyze_step(name, omega_h, -1.0, 0.0, **params)
        assert np.all(np.abs(np.abs(undamped.principal) - 1) <= 1e-12)
        assert np.all(undamped.stable)
        if name == "generalized_alpha":  # the spurious root is −1: every root on the circle
            np.testing.assert_allclose(undamped.spectral_radius, 1.0, atol=1e-12)
    # pure damping: the position root is exactly 1, simple
    drift = analyze_step(name, omega_h, 0.0, -1.0, **params)
    assert np.all(drift.stable) and np.all(np.abs(drift.spectral_radius - 1) <= 1e-12)
    # the free system: a defective double root at 1 for every h
    free = analyze_step(name, omega_h, 0.0, 0.0, **params)
    assert not np.any(free.stable)
    assert search_max_stable_step(name, 0.0, 0.0, **params) == 0.0
    assert max_stable_step(name, [0.0, 0.0], [0.0, -1.0], **params).tolist() == [0.0, math.inf]


@pytest.mark.parametrize(
    ("name", "params"), [("hht", {"alpha": 0.0}), ("generalized_alpha", {"rho_inf": 1.0})]
)
def test_alpha_family_without_dissipation_has_the_trapezoidal_principal_roots(name, params):
    """HHT with α = 0 and generalized-α with ρ∞ = 1 have the principal roots
    ``R(λh) = (1 + λh/2)/(1 − λh/2)`` of the trapezoidal rule (their spurious roots 0 and
    −1 aside). Strongly over-damped, the fast root R(λ₂h) passes *through* the spurious
    root on the real axis; nearest-root matching alone follows the wrong branch there
    (it did for ~45 % of these points), the secant predictor follows the right one."""
    rng = np.random.default_rng(8)
    omega_h = 10 ** rng.uniform(-4, 8, 300)
    zeta = np.where(rng.random(300) < 0.1, 0.0, 10 ** rng.uniform(-4, 6, 300))
    zeta[:20] = 1.0
    p, q = -(omega_h**2), -2.0 * zeta * omega_h
    r = analyze_step(name, 1.0, p, q, **params)
    z = eigenvalues(p, q)
    with np.errstate(all="ignore"):
        expected = (1 + z / 2) / (1 - z / 2)
    swap = (expected[..., 1].real > expected[..., 0].real) & (expected.imag == 0).all(axis=-1)
    expected = np.where(swap[:, None], expected[:, ::-1], expected)
    np.testing.assert_allclose(r.principal, expected, rtol=1e-6, atol=1e-9)
    reference = analyze_step("trapezoidal", 1.0, p, q)
    # (at ζ = 1 the computed pair is double to ~√eps and its regime a coin toss: skipped)
    np.testing.assert_array_equal(r.numerical_regime[20:], reference.numerical_regime[20:])


# ---------------------------------------------------------------- HHT / generalized-α: closed form


def _alpha_family_jury_polynomials(name):
    """The Jury polynomials of the step's characteristic cubic in ``P = −h²a_x``,
    ``Q = −h a_v`` with the parameter ``s`` symbolic (``α = −s`` or ``ρ∞ = s``)."""
    import sympy as sp

    from dampstab.integrators import GeneralizedAlpha, LinearOscillator

    big_p, big_q, s = sp.symbols("P Q s", nonnegative=True)
    cls = HHT if name == "hht" else GeneralizedAlpha
    # a symbolic parameter bypasses the float range check of __post_init__ (the range
    # is the interval the coefficients are checked on below)
    integrator = object.__new__(cls)
    if name == "hht":
        object.__setattr__(integrator, "alpha", -s)
    else:
        object.__setattr__(integrator, "rho_inf", s)
    problem = LinearOscillator(-big_p, -big_q)
    one, zero = sp.Integer(1), sp.Integer(0)
    columns = [
        integrator.step(problem, tuple(one if i == j else zero for i in range(3)), one)
        for j in range(3)
    ]
    g = sp.Matrix(3, 3, lambda i, j: sp.sympify(columns[j][i]))
    z = sp.Symbol("z")
    numerator, _ = sp.fraction(sp.factor(sp.together(g.charpoly(z).as_expr())))
    c3, c2, c1, c0 = sp.Poly(sp.expand(numerator), z).all_coeffs()
    # with c3 < 0: monic P(1) ≥ 0, −P(−1) ≥ 0, 1 ∓ a0 ≥ 0  ⇔  these are ≤ 0;
    # (1 − a0²) ∓ (a0 a2 − a1) ≥ 0, times c3² > 0  ⇔  these are ≥ 0
    nonpositive = [c3, c3 + c2 + c1 + c0, c3 - c2 + c1 - c0, c3 - c0, c3 + c0]
    nonnegative = [c3**2 - c0**2 - (c0 * c2 - c1 * c3), c3**2 - c0**2 + (c0 * c2 - c1 * c3)]
    return sp, (big_p, big_q, s), nonpositive, nonnegative


@pytest.mark.parametrize(("name", "upper"), [("hht", "1/3"), ("generalized_alpha", "1")])
def test_alpha_family_jury_conditions_hold_for_every_damped_system(name, upper):
    """The proof behind ``max_stable_step = inf`` for HHT / generalized-α with damping:
    every coefficient (a polynomial in the parameter) of every Jury polynomial in
    ``(P, Q)`` has the required sign on the whole parameter range, so ``ρ ≤ 1`` for all
    ``P, Q ≥ 0``."""
    sp, (big_p, big_q, s), nonpositive, nonnegative = _alpha_family_jury_polynomials(name)
    interval = sp.Interval(0, sp.Rational(upper))
    for sign, polys in ((-1, nonpositive), (1, nonnegative)):
        for poly in polys:
            terms = sp.Poly(sp.expand(poly), big_p, big_q).terms()
            assert terms
            for _, coefficient in terms:
                assert _exact_minimum(sp, sign * coefficient, s, interval) >= 0, (name, coefficient)
    # the leading coefficient is strictly negative (so dividing by it keeps the directions)
    lead = sp.Poly(sp.expand(nonpositive[0]), big_p, big_q).terms()
    assert min(_exact_minimum(sp, -c, s, interval) for _, c in lead) >= 0
    assert _exact_minimum(sp, -nonpositive[0].subs({big_p: 0, big_q: 0}), s, interval) > 0


def _exact_minimum(sp, polynomial, s, interval):
    """Exact minimum of a univariate polynomial on a closed interval (endpoints and the
    real roots of its derivative there)."""
    poly = sp.Poly(polynomial, s)
    candidates = [interval.start, interval.end]
    if poly.degree() > 1:
        candidates += [r for r in sp.real_roots(poly.diff(s)) if interval.contains(r)]
    return min(poly.eval(c) for c in candidates)


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("hht", {"alpha": -0.1}),
        ("hht", {"alpha": -1.0 / 3.0}),
        ("hht", {"alpha": 0.0}),
        ("generalized_alpha", {"rho_inf": 0.8}),
        ("generalized_alpha", {"rho_inf": 0.0}),
        ("generalized_alpha", {"rho_inf": 1.0}),
    ],
)
def test_alpha_family_shortcut_agrees_with_the_search_on_random_damped_systems(name, params):
    rng = np.random.default_rng(31)
    n = 60
    omega = 10 ** rng.uniform(-3, 3, n)
    zeta = np.where(rng.random(n) < 0.15, 0.0, 10 ** rng.uniform(-6, 3, n))
    zeta[:3] = 1.0
    a_x, a_v = -(omega**2), -2.0 * zeta * omega
    a_x[3], a_v[3] = 0.0, -2.0  # pure damping
    closed = max_stable_step(name, a_x, a_v, **params)
    assert np.all(np.isinf(closed))
    # the search scans ωh over 1e-6 … 1e8 (relative to max |λ| and min |λ|)
    assert np.all(np.isinf(search_max_stable_step(name, a_x, a_v, **params)))
    # ill-posed and free stay 0, as for every method
    assert max_stable_step(name, [1.0, -1.0, 0.0], [0.0, 0.5, 0.0], **params).tolist() == [0.0] * 3


# ---------------------------------------------------------------- closed forms at extreme scales


_EXTREME_SYSTEMS = [
    (-1.0, -1e160),
    (-1e300, -1e300),
    (-1.0, -1e300),
    (-1e-300, -1e300),
    (-1e300, -1e-300),
    (-1e308, 0.0),
    (-1e308, -1e308),
    (0.0, -1e308),
    (0.0, -1e-300),
    (-1e-300, 0.0),
    (-1e160, -1e160),
    (-1e-160, -1e-300),
    (-1e300, -2e150),
    (-1e300, -1.9999999999e150),
    (-1.0, -1e-160),
    (-1e-308, -1e-300),
]


def _mp_limits(name, a_x, a_v):
    """The closed forms of the documented limits, evaluated in 60-digit mpmath."""
    import mpmath

    with mpmath.workdps(60):
        kx, kv = -mpmath.mpf(a_x), -mpmath.mpf(a_v)
        disc = kv * kv - 4 * kx  # a_v² + 4a_x
        if name == "forward_euler":
            if disc < 0:
                return kv / kx
            fastest = (kv + mpmath.sqrt(disc)) / 2
            return 2 / fastest if fastest > 0 else mpmath.inf
        root = mpmath.sqrt(kv * kv + 4 * kx)
        if name in ("symplectic_euler", "symplectic_euler_x"):
            return 4 / (kv + root)
        if name == "symplectic_euler_implicit_damping":
            return (kv + root) / kx if kx > 0 else mpmath.inf
        beta, gamma = {
            "central_difference": (0, 0.5),
            "verlet": (0, 0.5),
            "newmark_linear": (mpmath.mpf(1) / 6, 0.5),
        }[name]
        # first positive root of 2 + (1 − 2γ)a_v h + (γ − 2β)a_x h² (γ = ½: no damping term)
        c = (gamma - 2 * beta) * -kx
        return mpmath.sqrt(-2 / c) if c < 0 else mpmath.inf


@pytest.mark.parametrize(
    "name",
    [
        "forward_euler",
        "symplectic_euler",
        "symplectic_euler_x",
        "symplectic_euler_implicit_damping",
        "central_difference",
        "verlet",
        "newmark_linear",
    ],
)
def test_closed_forms_at_extreme_scales_match_mpmath(name):
    """Scale-safe closed forms: no overflow of a_v² + 4a_x (forward Euler returned 0 at
    (−1, −1e160)) or of 8|c| in the Newmark quadratic (central difference at −1e308)."""
    a_x = np.array([s[0] for s in _EXTREME_SYSTEMS])
    a_v = np.array([s[1] for s in _EXTREME_SYSTEMS])
    got = max_stable_step(name, a_x, a_v)
    for x, v, h in zip(a_x, a_v, got, strict=True):
        expected = float(_mp_limits(name, x, v))
        if math.isinf(expected) or expected > 1.7e308:
            assert h == math.inf or h > 1e307, (name, x, v, h)
        elif expected < 1e-307:  # subnormal results: absolute accuracy only
            assert abs(h - expected) <= 1e-320, (name, x, v, h, expected)
        else:
            assert h == pytest.approx(expected, rel=1e-14), (name, x, v, h, expected)
    assert max_stable_step("forward_euler", -1.0, -1e160) == pytest.approx(2e-160, rel=1e-15)
    assert max_stable_step("forward_euler", -1e300, -1e300) == pytest.approx(2e-300, rel=1e-15)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("power", [-1000, -500, -200, 200, 500, 900])
def test_max_stable_step_scales_exactly_with_the_time_unit(name, power):
    """h_max(c² a_x, c a_v) = h_max(a_x, a_v)/c for c = 2^(power/2) (exact scaling),
    for O(1) systems from undamped to ζ = 1e6 moved to 1e-300 … 1e300."""
    omega = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 3.0])
    zeta = np.array([0.0, 0.1, 1.0, 7.0, 1e6, 0.0, 0.5])
    a_x, a_v = -(omega**2), -2.0 * zeta * np.where(omega > 0, omega, 1.0)
    reference = max_stable_step(name, a_x, a_v)
    half = power // 2
    scaled = max_stable_step(name, np.ldexp(a_x, 2 * half), np.ldexp(a_v, half))
    finite = np.isfinite(reference) & (reference > 0)
    np.testing.assert_array_equal(np.isinf(scaled), np.isinf(reference))
    np.testing.assert_array_equal(scaled == 0, reference == 0)
    np.testing.assert_allclose(np.ldexp(scaled[finite], half), reference[finite], rtol=1e-13)


# ---------------------------------------------------------------- mpmath references of the step


def _mp_step_roots(name, h, a_x, a_v, dps=60, **params):
    """All roots of the step's G̃ in mpmath: the integrator's own step applied to the unit
    states of LinearOscillator(p, q) (p = h²a_x, q = h a_v exactly), its characteristic
    polynomial in 700-digit arithmetic (entries up to 1e300 cancel in it) and
    ``polyroots``; R(λh) for Runge–Kutta-type methods, the BDF2 formula."""
    import mpmath

    from dampstab.integrators import LinearOscillator, numeric

    it = numeric(get(name, **params))
    with mpmath.workdps(dps):
        hh = mpmath.mpf(h)
        p, q = hh * hh * mpmath.mpf(a_x), hh * mpmath.mpf(a_v)
        z = _mp_quadratic(-mpmath.mpf(a_v) * hh, -mpmath.mpf(a_x) * hh * hh)
        r = it.rational_stability_function()
        if r is not None:  # R(z) = N(z)/D(z), its float coefficients exactly
            num = [mpmath.mpf(c) for c in r.numerator[::-1]]
            den = [mpmath.mpf(c) for c in r.denominator[::-1]]
            return [mpmath.polyval(num, zi) / mpmath.polyval(den, zi) for zi in z]
        if name == "bdf2":
            out = []
            for zi in z:
                root = mpmath.sqrt(1 + 2 * zi)
                out.append((2 + root) / (3 - 2 * zi))
            return out
        k = it.state_size
        one, zero = mpmath.mpf(1), mpmath.mpf(0)
    with mpmath.workdps(700):
        hh = mpmath.mpf(h)
        p, q = hh * hh * mpmath.mpf(a_x), hh * mpmath.mpf(a_v)
        problem = LinearOscillator(p, q)
        columns = [
            it.step(problem, tuple(one if i == j else zero for i in range(k)), one)
            for j in range(k)
        ]
        g = mpmath.matrix(k, k)
        for i in range(k):
            for j in range(k):
                g[i, j] = columns[j][i]
        if k == 2:
            t, d = g[0, 0] + g[1, 1], g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0]
            return [mpmath.mpc(r) for r in _mp_quadratic(-t, d)]
        else:
            c2 = -(g[0, 0] + g[1, 1] + g[2, 2])
            c1 = (
                g[0, 0] * g[1, 1]
                - g[0, 1] * g[1, 0]
                + g[0, 0] * g[2, 2]
                - g[0, 2] * g[2, 0]
                + g[1, 1] * g[2, 2]
                - g[1, 2] * g[2, 1]
            )
            c0 = -mpmath.det(g)
            coefficients = [1, c2, c1, c0]
        roots = mpmath.polyroots(coefficients, maxsteps=400, extraprec=2000)
        return [mpmath.mpc(r) for r in roots]


def _mp_quadratic(b, c):
    """Roots of x² + b x + c in mpmath (current precision), the larger-modulus one from the
    formula and the other from the product."""
    import mpmath

    root = mpmath.sqrt(mpmath.mpc(b * b - 4 * c))
    big = (-b - root) / 2 if mpmath.re(mpmath.conj(b) * root) >= 0 else (-b + root) / 2
    if big == 0:
        return [mpmath.mpc(0), mpmath.mpc(0)]
    return [big, c / big]


def _nearest_match(computed, reference):
    """max distance of each computed root to its nearest reference root, relative to
    max(1, |root|) (roots ≪ 1 of a complex pair are accurate only absolutely)."""
    import mpmath

    worst = 0.0
    for c in computed:
        cc = mpmath.mpc(complex(c))
        d = min(abs(r - cc) / max(abs(r), 1) for r in reference)
        worst = max(worst, float(d))
    return worst


_K2_AND_R = [n for n in NAMES if n not in ("hht", "generalized_alpha")]


@pytest.mark.parametrize("name", _K2_AND_R)
@pytest.mark.parametrize(
    ("h", "a_x", "a_v"),
    [
        (1.0, -1e300, -1e300),
        (1.0, -1e300, 0.0),
        (1.0, -1.0, -1e300),
        (1e150, -1.0, -1.0),
        (1.0, -1e-300, -1e-300),
    ],
)
def test_extreme_scales_give_no_nan_and_match_mpmath(name, h, a_x, a_v):
    """matrix entries of order h²a_x·h a_v overflowed (central difference, Verlet, linear
    acceleration: NaN roots; RK4: R(−1e300) as inf·0 = NaN); now every defined field is
    finite or ±inf and the principal roots match the 60-digit step."""
    r = analyze_step(name, h, a_x, a_v)
    for field in (
        "principal",
        "spectral_radius",
        "amplitude_error",
        "phase_error",
        "numerical_frequency",
        "numerical_damping_ratio",
        "period_error",
    ):
        assert not np.any(np.isnan(getattr(r, field))), (name, field, getattr(r, field))
    finite = [g for g in r.principal if np.isfinite(g)]
    reference = _mp_step_roots(name, h, a_x, a_v)
    assert _nearest_match(finite, reference) <= 1e-12, (name, r.principal, reference)
    largest = max(abs(x) for x in reference)
    # an infinite principal root is a root that overflows, and only then
    for g in r.principal:
        if not np.isfinite(g):
            assert largest > 1.7e308
    if abs(largest - 1) > 1e-10:
        assert bool(r.stable) == bool(largest < 1), (name, r.principal, reference)


def test_rk4_with_an_overflowing_step_reports_infinite_roots_not_nan():
    r = analyze_step("rk4", 1e308, -1e300, 0.0)  # |λh| = 1e458: R(z) ~ z⁴/24 overflows
    assert np.all(np.isinf(np.abs(r.principal))) and not np.any(np.isnan(r.principal))
    assert not bool(r.stable) and float(r.spectral_radius) == math.inf
    r = analyze_step("rk4", 1.0, -1e300, -1e300)
    assert r.principal[1] == math.inf and r.numerical_damping_ratio == -1.0


# ---------------------------------------------------------------- tiny steps


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("h", [1e-16, 1e-13, 1e-10])
@pytest.mark.parametrize(
    ("a_x", "a_v"), [(-1.0, -2.0), (-1.0, -10.0), (-1.0, -0.2), (-4.0, -4.0 * (1 + 1e-6))]
)
def test_tiny_steps_of_damped_systems(name, h, a_x, a_v):
    """g = 1 − O(1e-16) rounded to 1 and read as a defective double root (unstable, "free",
    ζ̄ NaN); from g − 1 the step keeps the exact regime and ζ̄ → ζ."""
    if max_stable_step(name, a_x, a_v) <= h:
        pytest.skip("not stable at this step")
    r = analyze_step(name, h, a_x, a_v)
    assert bool(r.stable)
    # the regime of the 80-digit principal pair (first-order methods split a double root
    # at relative O(ωh): over-damped above ωh ~ 1e-12, as they should)
    expected = _mp_pair_regime(name, h, a_x, a_v)
    if expected is not None:
        assert int(r.numerical_regime) == int(expected), (name, r.numerical_regime, expected)
    if float(np.sqrt(-a_x)) * h <= 1e-15 or int(classify(a_x, a_v)) != Regime.CRITICAL:
        assert int(r.numerical_regime) == int(classify(a_x, a_v)), (name, r.numerical_regime)
    assert float(r.numerical_damping_ratio) == pytest.approx(
        float(damping_ratio(a_x, a_v)), rel=1e-6
    )
    assert float(r.numerical_frequency) == pytest.approx(
        float(natural_frequency(a_x, a_v)), rel=1e-6
    )


@pytest.mark.parametrize("name", NAMES)
def test_every_step_below_the_limit_is_stable(name):
    """analyze_step agrees with max_stable_step on (0, h_max): random damped systems and
    steps from 1e-15 h_max (or 1e-15/ω where unbounded) to 0.99 h_max."""
    rng = np.random.default_rng(5)
    n = 200
    omega = 10 ** rng.uniform(-3, 3, n)
    zeta = 10 ** rng.uniform(-3, 3, n)
    a_x, a_v = -(omega**2), -2 * zeta * omega
    limit = np.asarray(max_stable_step(name, a_x, a_v))
    scale = np.where(np.isfinite(limit), limit, 1e6 / omega)
    h = scale * 10 ** rng.uniform(-15, math.log10(0.99), n)
    keep = limit > 0
    r = analyze_step(name, h[keep], a_x[keep], a_v[keep])
    assert np.all(r.stable), (name, h[keep][~r.stable], a_x[keep][~r.stable])


# ---------------------------------------------------------------- regime near critical damping


def _mp_pair_regime(name, h, a_x, a_v, **params):
    """The regime of the principal pair from 60-digit roots, with classify's rtol on the
    pair's monic discriminant (w₁ − w₂)² against (w₁ + w₂)² + 4|w₁w₂|, w = g − 1; None
    when within a factor 100 of the threshold (undecidable from doubles)."""
    import mpmath

    from dampstab.regimes import DEFAULT_CRITICAL_RTOL

    roots = _mp_step_roots(name, h, a_x, a_v, dps=80, **params)
    with mpmath.workdps(80):
        w = sorted((r - 1 for r in roots), key=lambda x: abs(x))[:2]  # principal: near 1
        b, c = -(w[0] + w[1]), w[0] * w[1]
        disc = mpmath.re(b * b - 4 * c)
        size = abs(b) ** 2 + 4 * abs(c)
        ratio = abs(disc) / size
        if 0.01 * DEFAULT_CRITICAL_RTOL < ratio < 100 * DEFAULT_CRITICAL_RTOL:
            return None
        if ratio <= DEFAULT_CRITICAL_RTOL:
            return Regime.CRITICAL
        return Regime.UNDERDAMPED if disc < 0 else Regime.OVERDAMPED


@pytest.mark.parametrize(
    ("name", "params", "omega_h"),
    [
        ("hht", {}, np.logspace(-12, -4, 9)),
        ("generalized_alpha", {}, np.logspace(-12, -4, 9)),
        ("hht", {"alpha": -1.0 / 3.0}, np.logspace(-12, -2, 6)),
        ("central_difference", {}, np.logspace(-12, 0, 13)),
        ("newmark_linear", {}, np.logspace(-12, 0, 7)),
        ("symplectic_euler", {}, np.logspace(-12, -1, 6)),
    ],
)
def test_regime_at_critical_damping_matches_the_high_precision_pair(name, params, omega_h):
    """HHT at ζ = 1 read [3 3 5 4 5 3 5 5 5] over ωh = 1e-12 … 1e-4 (LAPACK's near-double
    roots, ~√eps apart); central difference alternated. Now the regime follows the 80-digit
    principal pair, and critical stays critical while the method cannot split it."""
    r = analyze_step(name, omega_h, -1.0, -2.0, **params)
    for h, got, period in zip(omega_h, r.numerical_regime, r.period_error, strict=True):
        expected = _mp_pair_regime(name, h, -1.0, -2.0, **params)
        if expected is not None:
            assert int(got) == int(expected), (name, h, got, expected)
        assert int(got) in (Regime.CRITICAL, Regime.OVERDAMPED, Regime.UNDERDAMPED)
        if int(got) != Regime.UNDERDAMPED:
            assert period == 0.0
    # monotone in h: once the method splits the double root it stays split
    codes = list(r.numerical_regime)
    first_split = next((i for i, c in enumerate(codes) if c != Regime.CRITICAL), len(codes))
    assert all(c != Regime.CRITICAL for c in codes[first_split:])
    assert bool(r.regime_preserved[0])  # ωh = 1e-12: still critical


@pytest.mark.parametrize("name", ["hht", "generalized_alpha"])
def test_alpha_family_tiny_steps_keep_light_damping(name):
    """ζ = 0.1 at ωh = 1e-12 read "undamped" with ζ̄ = 0."""
    r = analyze_step(name, 1e-12, -1.0, -0.2)
    assert int(r.numerical_regime) == Regime.UNDERDAMPED and bool(r.regime_preserved)
    assert float(r.numerical_damping_ratio) == pytest.approx(0.1, rel=1e-6)
    assert float(r.period_error) == pytest.approx(0.0, abs=1e-6)
