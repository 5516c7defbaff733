"""Hardening of the numeric core (dampstab.regimes): properties, extremes, bad input.

References are independent of the code under test: exact rational arithmetic
(:class:`fractions.Fraction`) on the binary inputs for the sign of the
discriminant, and mpmath at 60 digits for eigenvalues and e^{At}.
"""

from __future__ import annotations

import math
import warnings
from fractions import Fraction

import mpmath as mp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import dampstab
from dampstab import (
    Regime,
    classify,
    damping_ratio,
    discriminant,
    eigenvalues,
    from_mkc,
    natural_frequency,
    propagator,
)
from dampstab._validation import InvalidParameterError
from dampstab.regimes import DEFAULT_CRITICAL_RTOL

EPS = float(np.finfo(float).eps)
TINY = 5e-324  # the smallest subnormal
HUGE = float(np.finfo(float).max)
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# --------------------------------------------------------------------------- strategies


def _magnitude(low: int = -300, high: int = 300) -> st.SearchStrategy[float]:
    """|x| spread log-uniformly over 10^low .. 10^high, with a random mantissa."""
    return st.builds(
        lambda e, m: m * 10.0**e,
        st.integers(low, high),
        st.floats(1.0, 10.0, allow_nan=False, allow_infinity=False),
    )


stable_pairs = st.tuples(_magnitude(), _magnitude()).map(lambda p: (-p[0], -p[1]))
any_pairs = st.tuples(
    _magnitude(), _magnitude(), st.sampled_from([-1.0, 1.0]), st.sampled_from([-1.0, 1.0])
).map(lambda p: (p[2] * p[0], p[3] * p[1]))


@st.composite
def by_zeta(draw: st.DrawFn, zeta_max: float = 1e12) -> tuple[float, float]:
    """Stable pairs (−ω², −2ζω) with ω over 1e-150..1e150 and ζ over 0..zeta_max."""
    omega = draw(_magnitude(-150, 150))
    zeta = draw(
        st.one_of(
            st.just(0.0),
            st.floats(0.0, 2.0),
            _magnitude(-12, int(math.log10(zeta_max))),
        )
    )
    a_x, a_v = -omega * omega, -2.0 * zeta * omega
    assume(math.isfinite(a_x) and math.isfinite(a_v) and a_x != 0.0)
    return a_x, a_v


# --------------------------------------------------------------------------- references


def exact_discriminant(a_x: float, a_v: float) -> Fraction:
    return Fraction(a_v) ** 2 + 4 * Fraction(a_x)


def exact_regime(a_x: float, a_v: float, rtol: float) -> Regime:
    """The documented definition of classify, evaluated exactly on the binary inputs."""
    if a_x > 0 or a_v > 0:
        return Regime.ILL_POSED
    if a_x == 0 and a_v == 0:
        return Regime.FREE
    if a_v == 0:
        return Regime.UNDAMPED
    if a_x == 0:
        return Regime.OVERDAMPED
    d = exact_discriminant(a_x, a_v)
    if abs(d) <= Fraction(rtol) * (Fraction(a_v) ** 2 + 4 * abs(Fraction(a_x))):
        return Regime.CRITICAL
    return Regime.UNDERDAMPED if d < 0 else Regime.OVERDAMPED


def mp_roots(a_x: float, a_v: float) -> tuple[mp.mpc, mp.mpc]:
    """λ1, λ2 at 60 digits: the exact discriminant, then the cancellation-free pair."""
    d = exact_discriminant(a_x, a_v)
    ax, av = mp.mpf(a_x), mp.mpf(a_v)
    dm = mp.mpf(d.numerator) / mp.mpf(d.denominator)
    if dm >= 0:
        s = mp.sqrt(dm)
        big = (av - s) / 2 if av < 0 else (av + s) / 2
        small = -ax / big if big != 0 else mp.mpf(0)
        return (max(big, small), min(big, small))
    s = mp.sqrt(-dm)
    return mp.mpc(av / 2, s / 2), mp.mpc(av / 2, -s / 2)


def mp_expm(a_x: float, a_v: float, t: float) -> list[list[mp.mpf]]:
    """e^{At} at 60 digits from the eigen-decomposition (double root: I + t(A − λI))."""
    l1, l2 = mp_roots(a_x, a_v)
    ax, av, tt = mp.mpf(a_x), mp.mpf(a_v), mp.mpf(t)
    if l1 == l2:
        e = mp.exp(l1 * tt)
        return [[e * (1 - l1 * tt), e * tt], [e * ax * tt, e * (1 + (av - l1) * tt)]]
    e1, e2 = mp.exp(l1 * tt), mp.exp(l2 * tt)
    c0 = (l1 * e2 - l2 * e1) / (l1 - l2)
    c1 = (e1 - e2) / (l1 - l2)
    return [[mp.re(c0), mp.re(c1)], [mp.re(c1 * ax), mp.re(c0 + c1 * av)]]


@pytest.fixture(autouse=True)
def _mp_precision():
    with mp.workdps(60):
        yield


def _no_warnings():
    return warnings.catch_warnings(record=False)


# --------------------------------------------------------------------------- Vieta


def _rel(value: mp.mpf, ref: mp.mpf, scale: mp.mpf) -> float:
    return float(abs(value - ref) / scale) if scale != 0 else float(abs(value - ref))


@SETTINGS
@given(any_pairs)
def test_vieta_relations_to_a_few_ulps_at_every_scale(pair):
    a_x, a_v = pair
    lam = eigenvalues(a_x, a_v)
    l1, l2 = (mp.mpc(complex(z)) for z in lam)
    roots_scale = abs(l1) + abs(l2)
    # the slow root underflows when |a_x/a_v| < 1e-308: its product cannot be checked there
    assume(min(abs(complex(lam[0])), abs(complex(lam[1]))) > 1e-290)
    assert _rel(mp.re(l1 + l2), mp.mpf(a_v), roots_scale) <= 4 * EPS
    assert abs(mp.im(l1 + l2)) <= 4 * EPS * roots_scale
    assert _rel(mp.re(l1 * l2), mp.mpf(-a_x), mp.mpf(abs(a_x))) <= 8 * EPS
    assert abs(mp.im(l1 * l2)) <= 8 * EPS * abs(a_x)


@SETTINGS
@given(any_pairs)
def test_eigenvalues_match_mpmath_and_ordering_contract(pair):
    a_x, a_v = pair
    lam = eigenvalues(a_x, a_v)
    assert lam.shape == (2,) and np.all(np.isfinite(lam))
    ref = mp_roots(a_x, a_v)
    for z, r in zip(lam, ref, strict=True):
        if abs(r) < 1e-290:  # below the normal range only the absolute error is meaningful
            assert abs(complex(z) - complex(r)) <= 1e-290
        else:
            assert float(abs(mp.mpc(complex(z)) - r) / abs(r)) <= 4 * EPS
    if lam[0].imag == 0:
        assert lam[0].real >= lam[1].real and lam[1].imag == 0
    else:
        assert lam[0].imag > 0 and lam[1].imag == -lam[0].imag


@pytest.mark.parametrize(
    "a_x, a_v",
    [
        (-TINY, -TINY),
        (-TINY, 0.0),
        (0.0, -TINY),
        (-TINY, -HUGE),
        (-HUGE, -TINY),
        (-HUGE, -HUGE),
        (-HUGE, 0.0),
        (-2.2250738585072014e-308, -2.9e-308),
        (-1e-320, -3e-160),
    ],
)
def test_subnormal_and_near_overflow_inputs_give_finite_results_and_no_warning(a_x, a_v):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lam = eigenvalues(a_x, a_v)
        regime = classify(a_x, a_v, rtol=0.0)
        zeta = damping_ratio(a_x, a_v)
        omega = natural_frequency(a_x, a_v)
        d = discriminant(a_x, a_v)
        for t in (0.0, TINY, 1e-300, 1.0, 1e300):
            if math.sqrt(-a_x) * t > HUGE and a_v > -TINY * 4:
                # undamped and ωt beyond the float range: the phase is not representable
                with pytest.raises(InvalidParameterError, match="phase"):
                    propagator(a_x, a_v, t)
                continue
            P = propagator(a_x, a_v, t)
            assert not np.any(np.isnan(P)), (t, P)
    assert np.all(np.isfinite(lam))
    assert regime == exact_regime(a_x, a_v, 0.0)
    assert not math.isnan(omega)
    assert not math.isnan(zeta) and zeta >= 0
    # the discriminant overflows exactly when its true value is beyond the float range
    assert math.isinf(d) == (abs(exact_discriminant(a_x, a_v)) > Fraction(HUGE))


# --------------------------------------------------------------------------- regimes


@SETTINGS
@given(any_pairs, st.sampled_from([0.0, DEFAULT_CRITICAL_RTOL, 1e-6]))
def test_classify_is_the_exact_definition_on_the_binary_inputs(pair, rtol):
    a_x, a_v = pair
    expected = exact_regime(a_x, a_v, rtol)
    got = classify(a_x, a_v, rtol=rtol)
    if got != expected and rtol > 0:
        # only the tolerance edge itself may be decided either way by rounding
        d = abs(exact_discriminant(a_x, a_v))
        edge = Fraction(rtol) * (Fraction(a_v) ** 2 + 4 * abs(Fraction(a_x)))
        assert abs(d - edge) <= Fraction(1, 10**6) * edge
        return
    assert got == expected


@SETTINGS
@given(by_zeta(), st.integers(-400, 400))
def test_regime_invariant_under_power_of_two_time_rescaling(pair, e):
    a_x, a_v = pair
    s = 2.0**e
    sx, sv = a_x * s * s, a_v * s
    # only rescalings that keep both inputs exactly representable (normal) are exact
    assume(math.isfinite(sx) and abs(sx) >= 2.2250738585072014e-308)
    assume(a_v == 0 or (math.isfinite(sv) and abs(sv) >= 2.2250738585072014e-308))
    for rtol in (0.0, DEFAULT_CRITICAL_RTOL):
        assert classify(sx, sv, rtol=rtol) == classify(a_x, a_v, rtol=rtol)


@SETTINGS
@given(by_zeta(zeta_max=1e6), st.floats(1e-100, 1e100))
def test_regime_invariant_under_any_time_rescaling_away_from_critical(pair, s):
    a_x, a_v = pair
    zeta = damping_ratio(a_x, a_v)
    assume(abs(zeta - 1.0) > 1e-9)  # rounding of s²a_x, s·a_v moves ζ by ~1e-16
    sx, sv = a_x * s * s, a_v * s
    assume(math.isfinite(sx) and abs(sx) > 1e-300 and (a_v == 0 or abs(sv) > 1e-300))
    assume(math.isfinite(sv))
    assert classify(sx, sv) == classify(a_x, a_v)


@pytest.mark.parametrize("omega", [1e-150, 3e-7, 1.0, 7.5e11, 1e150])
@pytest.mark.parametrize("ulps", [-8, -3, -1, 0, 1, 3, 8])
def test_zeta_one_plus_minus_a_few_ulps(omega, ulps):
    # a_v = −2ω(1 + ulps·eps), a_x = −ω²: classify(rtol=0) follows the exact sign of
    # a_v² + 4a_x for the given floats; the default tolerance calls all of them critical
    a_v = -2.0 * omega * (1.0 + ulps * EPS)
    a_x = -omega * omega
    assert classify(a_x, a_v, rtol=0.0) == exact_regime(a_x, a_v, 0.0)
    assert classify(a_x, a_v) == Regime.CRITICAL
    lam = eigenvalues(a_x, a_v)
    assert np.all(np.isfinite(lam))
    if exact_discriminant(a_x, a_v) == 0:
        assert lam[0] == lam[1] and lam[0].imag == 0


@pytest.mark.parametrize("zeta", [0.0, 1e-12, 0.5, 1.0 - 1e-9, 1.0 + 1e-9, 2.0, 1e6, 1e12])
@pytest.mark.parametrize("omega", [1e-150, 1e-3, 1.0, 1e3, 1e150])
def test_zeta_from_zero_to_1e12_right_regime_and_finite(zeta, omega):
    a_x, a_v = -omega * omega, -2.0 * zeta * omega
    expected = exact_regime(a_x, a_v, DEFAULT_CRITICAL_RTOL)
    assert classify(a_x, a_v) == expected
    if zeta not in (0.0, 1.0 - 1e-9, 1.0 + 1e-9):
        assert expected == (Regime.UNDERDAMPED if zeta < 1 else Regime.OVERDAMPED)
    assert math.isclose(damping_ratio(a_x, a_v), zeta, rel_tol=1e-14, abs_tol=0.0) or zeta == 0
    lam = eigenvalues(a_x, a_v)
    assert np.all(np.isfinite(lam)) and np.all(lam.real <= 0)
    if zeta >= 1e6:  # the slow root −ω/(2ζ) keeps full accuracy (no cancellation)
        slow = complex(mp_roots(a_x, a_v)[0]).real
        assert math.isclose(lam[0].real, slow, rel_tol=4 * EPS)


# --------------------------------------------------------------------------- propagator


def _balanced_error(P: np.ndarray, ref: list[list[mp.mpf]], unit: float) -> float:
    """Normwise relative error of D⁻¹PD, D = diag(1, 1/unit), unit = a time scale.

    The entries of e^{At} carry units (p12 a time, p21 a rate); balancing makes the
    normwise error scale-free.
    """
    scale = [[1.0, 1.0 / unit], [unit, 1.0]]
    err = 0.0
    size = 0.0
    for i in range(2):
        for j in range(2):
            r = mp.mpf(ref[i][j]) * scale[i][j]
            err = max(err, float(abs(mp.mpf(float(P[i, j])) * scale[i][j] - r)))
            size = max(size, float(abs(r)))
    return err / size if size else err


@SETTINGS
@given(by_zeta(), st.floats(1e-3, 50.0))
def test_propagator_matches_mpmath_at_every_scale(pair, dimensionless_t):
    a_x, a_v = pair
    rate = max(math.sqrt(-a_x), abs(a_v))
    t = dimensionless_t / rate
    assume(math.isfinite(t) and t > 0)
    P = propagator(a_x, a_v, t)
    assert np.all(np.isfinite(P))
    ref = mp_expm(a_x, a_v, t)
    # phase error of ωt is inherent (ω, t rounded): eps·(1 + |λ|t)
    lam_t = float(max(abs(z) for z in eigenvalues(a_x, a_v))) * t
    unit = 1.0 / math.sqrt(-a_x)
    assert _balanced_error(P, ref, unit) <= 64 * EPS * (1.0 + lam_t)


@SETTINGS
@given(by_zeta(zeta_max=1e3), st.floats(0.0, 20.0), st.floats(0.0, 20.0))
def test_propagator_semigroup(pair, s_dimless, t_dimless):
    a_x, a_v = pair
    rate = max(math.sqrt(-a_x), abs(a_v))
    s, t = s_dimless / rate, t_dimless / rate
    assume(math.isfinite(s) and math.isfinite(t))
    Ps, Pt, Pst = propagator(a_x, a_v, s), propagator(a_x, a_v, t), propagator(a_x, a_v, s + t)
    unit = 1.0 / math.sqrt(-a_x)
    D, Dinv = np.diag([1.0, 1.0 / unit]), np.diag([1.0, unit])
    prod = (Dinv @ Ps @ D) @ (Dinv @ Pt @ D)
    tol = 1e-12 * (1.0 + (s_dimless + t_dimless))
    assert np.allclose(Dinv @ Pst @ D, prod, rtol=0, atol=tol * max(1.0, np.abs(prod).max()))


@SETTINGS
@given(st.floats(-1e4, 0.0), st.floats(-1e3, 0.0), st.floats(0.0, 3.0))
def test_propagator_matches_scipy_expm_at_moderate_scales(a_x, a_v, t):
    A = np.array([[0.0, 1.0], [a_x, a_v]])
    ref = scipy.linalg.expm(A * t)
    P = propagator(a_x, a_v, t)
    assert np.allclose(P, ref, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize(
    "a_x, a_v, t",
    [
        (0.0, -1e300, 1e300),  # t·φ(z) with z = inf used to underflow p12 to 0 (true 1e-300)
        (-1.0, 0.0, 1e12),  # ωt = 1e12: sinc(ωt/π) lost the phase to the rounding of ωt/π
        (-1.0, -1e-12, 1e12),
        (-1e-20, -1.0, 1e20),
        (-1.0, -1e12, 1e12),
        (-1e300, -1e300, 1e-300),
        (-4.0, -1e6, 1e-3),
        (-1.0, -2.0, 50.0),
        (-1.0, -2.0 * (1 + 4 * EPS), 3.0),
    ],
)
def test_propagator_extremes_against_mpmath(a_x, a_v, t):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        P = propagator(a_x, a_v, t)
    ref = mp_expm(a_x, a_v, t)
    for i in range(2):
        for j in range(2):
            r = float(ref[i][j])
            assert math.isclose(P[i, j], r, rel_tol=1e-11, abs_tol=1e-310), (i, j, P[i, j], r)


@pytest.mark.parametrize(
    "a_x, a_v, t, expected_p11",
    [
        (0.0, 1.0, 40.0, 1.0),  # x stays put without velocity; 1 − (1 − e^{−40}) cancelled to 0
        (0.0, 1.0, 1000.0, 1.0),  # e^{λ1 t}·e^{−z} = inf·0 used to give NaN
        (0.0, 1e300, 1e300, 1.0),
    ],
)
def test_ill_posed_propagator_blows_up_without_nan(a_x, a_v, t, expected_p11):
    P = propagator(a_x, a_v, t)
    assert not np.any(np.isnan(P))
    assert P[0, 0] == expected_p11 and P[1, 0] == 0.0
    assert P[1, 1] > 1e17 and P[0, 1] > 1e17


def test_propagator_strongly_damped_long_time_is_zero_not_nan():
    # e^{μt} underflows to 0 while μ·t·sinc and ωt overflow: the product is exactly 0
    P = propagator(-1e300, -1e150, 1e200)
    assert np.array_equal(P, np.zeros((2, 2)))


def test_propagator_phase_beyond_float_range_is_an_error_not_nan():
    # undamped ω = 1e154 over t = 1e300: ωt overflows, e^{μt} = 1; no float phase exists
    with pytest.raises(InvalidParameterError, match="phase"):
        propagator(-1e308, 0.0, 1e300)


def test_propagator_is_continuous_across_critical_at_extreme_scales():
    for omega in (1e-150, 1.0, 1e150):
        a_x = -omega * omega
        t = 1.7 / omega
        ps = [propagator(a_x, -2.0 * omega * (1 + k * 1e-10), t) for k in (-3, -1, 0, 1, 3)]
        unit = 1.0 / omega
        D, Dinv = np.diag([1.0, 1.0 / unit]), np.diag([1.0, unit])
        balanced = [Dinv @ p @ D for p in ps]
        for a, b in zip(balanced, balanced[1:], strict=False):
            assert np.max(np.abs(a - b)) < 1e-8


# --------------------------------------------------------------------------- bad input


BAD_VALUES = [math.nan, math.inf, -math.inf, "1.0", None, [1.0, math.nan], object()]


@pytest.mark.parametrize("bad", BAD_VALUES, ids=repr)
@pytest.mark.parametrize(
    "func, argnames",
    [
        (classify, ("a_x", "a_v")),
        (eigenvalues, ("a_x", "a_v")),
        (discriminant, ("a_x", "a_v")),
        (damping_ratio, ("a_x", "a_v")),
        (natural_frequency, ("a_x",)),
    ],
)
def test_core_functions_reject_non_finite_and_non_numeric_naming_the_argument(func, argnames, bad):
    for position, name in enumerate(argnames):
        args = [-1.0] * len(argnames)
        args[position] = bad
        with pytest.raises(InvalidParameterError, match=rf"^{name} "):
            func(*args)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, -1e-300], ids=repr)
def test_propagator_rejects_bad_time(bad):
    with pytest.raises(InvalidParameterError, match=r"^t "):
        propagator(-1.0, -1.0, bad)


@pytest.mark.parametrize("rtol", [-1e-12, math.nan, math.inf, [1e-12, 1e-12], "x"], ids=repr)
def test_classify_rejects_bad_rtol(rtol):
    with pytest.raises(InvalidParameterError, match="rtol"):
        classify(-1.0, -2.0, rtol=rtol)


@pytest.mark.parametrize(
    "m, k, c, fragment",
    [
        (0.0, 1.0, 1.0, "m must be > 0"),
        (-1.0, 1.0, 1.0, "m must be > 0"),
        (math.nan, 1.0, 1.0, "m must be finite"),
        (1.0, math.inf, 1.0, "k must be finite"),
        (1.0, 1.0, math.nan, "c must be finite"),
        (TINY, 1e300, 0.0, "a_x = -k/m overflows"),
        (1e-300, 1.0, 1e300, "a_v = -c/m overflows"),
    ],
)
def test_from_mkc_bad_input(m, k, c, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        from_mkc(m, k, c)


def test_all_core_errors_are_value_errors():
    assert issubclass(InvalidParameterError, ValueError)


def test_vectorized_batch_over_the_whole_range_has_no_nan():
    rng = np.random.default_rng(7)
    a_x = -(10.0 ** rng.uniform(-300, 300, 2000))
    a_v = -(10.0 ** rng.uniform(-300, 300, 2000))
    a_v[::7] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reg = classify(a_x, a_v)
        lam = eigenvalues(a_x, a_v)
        zeta = damping_ratio(a_x, a_v)
    assert reg.dtype == np.int8 and reg.shape == a_x.shape
    assert np.all(np.isfinite(lam)) and not np.any(np.isnan(zeta))
    expected = [
        exact_regime(float(x), float(v), DEFAULT_CRITICAL_RTOL)
        for x, v in zip(a_x, a_v, strict=True)
    ]
    assert reg.tolist() == [int(r) for r in expected]


# --------------------------------------------------------------------------- integrators
# Public API only, and lenient: the integrators and their analysis are still evolving.


def _two_state_methods() -> list[str]:
    from dampstab.integrators import METHODS, get

    return [name for name in METHODS if get(name).state_size == 2]


@pytest.mark.parametrize("method", _two_state_methods())
@settings(max_examples=10, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(0.0, 1.5))
def test_amplification_matrix_approaches_the_propagator_at_the_method_order(method, omega, zeta):
    from dampstab.integrators import amplification_matrix, get

    a_x, a_v = -omega * omega, -2.0 * zeta * omega
    h = 0.02 / omega
    errors = [
        np.abs(amplification_matrix(method, hh, a_x, a_v) - propagator(a_x, a_v, hh)).max()
        for hh in (h, h / 2)
    ]
    assume(errors[1] > 1e-14)  # above round-off
    local_order = math.log2(errors[0] / errors[1])
    assert local_order >= get(method).order + 0.7  # one step: error O(h^{p+1})


@pytest.mark.parametrize("method", ["symplectic_euler", "verlet", "central_difference", "rk4"])
@settings(max_examples=20, deadline=None)
@given(_magnitude(-100, 100), st.floats(0.0, 0.9), st.integers(-60, 60))
def test_max_stable_step_scales_with_time_and_falls_with_stiffness(method, omega, zeta, e):
    from dampstab.accuracy import max_stable_step

    a_x, a_v = -omega * omega, -2.0 * zeta * omega
    step = float(max_stable_step(method, a_x, a_v))
    assume(math.isfinite(step) and step > 0)
    # time rescaling by s = 2^e: the stable step scales by 1/s
    s = 2.0**e
    scaled = float(max_stable_step(method, a_x * s * s, a_v * s))
    assert scaled == pytest.approx(step / s, rel=1e-6, abs=0)
    # undamped: a stiffer oscillator never allows a larger step
    stiff = [float(max_stable_step(method, -((omega * f) ** 2), 0.0)) for f in (1.0, 1.5, 4.0)]
    assert stiff[0] >= stiff[1] >= stiff[2]


@pytest.mark.parametrize("method", ["verlet", "central_difference", "symplectic_euler"])
def test_max_stable_step_near_overflow(method):
    from dampstab.accuracy import max_stable_step

    assert float(max_stable_step(method, -1e308, 0.0)) == pytest.approx(2e-154, rel=1e-9, abs=0)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: dampstab.classify(np.ones(3), np.ones(4)), "a_x and a_v do not broadcast"),
        (lambda: dampstab.eigenvalues(-np.ones(3), -np.ones(4)), "a_x and a_v do not broadcast"),
        (lambda: dampstab.natural_frequency(-np.ones(2), -np.ones(3)), "a_x and a_v"),
        (lambda: dampstab.propagator(-np.ones(2), -1.0, [0.1, 0.2, 0.3]), "a_x, a_v and t"),
        (lambda: dampstab.max_stable_step("rk4", -np.ones(3), -np.ones(2)), "a_x and a_v"),
        (lambda: dampstab.analyze_step("rk4", [0.1, 0.2], -np.ones(3), -1.0), "h, a_x and a_v"),
        (lambda: dampstab.amplification_matrix("heun", [0.1, 0.2], -np.ones(3), -1.0), "h, a_x"),
    ],
)
def test_inputs_that_do_not_broadcast_are_named_with_their_shapes(call, message):
    with pytest.raises(InvalidParameterError, match=message) as error:
        call()
    assert "shapes (" in str(error.value)
