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
from dampstab.integrators import METHODS, get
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
    from dampstab.accuracy import _balanced_matrix, _jury_cubic_stable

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

    from dampstab.accuracy import _balanced_matrix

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
    [("hht", {"alpha": -0.3}), ("generalized_alpha", {"rho_inf": 0.8}),
     ("generalized_alpha", {"rho_inf": 0.0})],
)
def test_vectorized_continuation_equals_point_by_point_reference(name, params):
    """The stacked, sorted continuation gives the roots of the simple per-point loop."""
    from dampstab.accuracy import _continued_roots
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
            return (((1 - am) * z + am) * (z - 1) ** 2
                    - p * c * stiffness
                    - q * c * (z - 1) * (1 - gamma + gamma * z))

        nodes = [mp.mpf(i) for i in range(4)]
        coeffs = mp.lu_solve(mp.matrix([[x**k for k in range(3, -1, -1)] for x in nodes]),
                             mp.matrix([poly(x) for x in nodes]))
        roots = mp.polyroots([coeffs[i] for i in range(4)], maxsteps=400, extraprec=400)
        return float(max(abs(r) for r in roots))


@pytest.mark.parametrize(
    ("name", "value", "params"),
    [("generalized_alpha", "0.8", {"rho_inf": 0.8}), ("generalized_alpha", "0.5", {"rho_inf": 0.5}),
     ("generalized_alpha", "0", {"rho_inf": 0.0}), ("hht", "-0.3", {"alpha": -0.3})],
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
    [("generalized_alpha", {"rho_inf": 1.0}), ("generalized_alpha", {"rho_inf": 0.0}),
     ("hht", {"alpha": 0.0}), ("hht", {"alpha": -1.0 / 3.0})],
)
def test_alpha_family_stability_on_the_unit_circle(name, params):
    """k = 3 at the boundary: simple unit-modulus roots are stable, the free system's
    defective double root 1 is not; the search's predicate (Jury on one matrix) agrees
    with analyze_step's, whose roots come from LAPACK."""
    from dampstab.accuracy import _spectrum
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


@pytest.mark.parametrize(("name", "params"), [("hht", {"alpha": 0.0}),
                                              ("generalized_alpha", {"rho_inf": 1.0})])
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
