"""Tests of the numeric core against independent references (mpmath, expm, python-control)."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import mpmath as mp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import dampstab
from dampstab import (
    InvalidParameterError,
    Regime,
    classify,
    damping_ratio,
    discriminant,
    eigenvalues,
    from_mkc,
    natural_frequency,
    propagator,
    regimes,
    to_statespace,
)

EPS = np.finfo(float).eps
R = Regime


# --------------------------------------------------------------------------- references


def mp_eigenvalues(a_x: float, a_v: float, dps: int = 50) -> list[complex]:
    """Eigenvalues at ``dps`` good digits from the exact binary inputs, '+' root first.

    The working precision grows with the cancellation in a_v ∓ √(a_v² + 4a_x), so the
    reference keeps ``dps`` digits in the small root too.
    """
    if a_x != 0 and a_v != 0:
        dps += max(0, int(2 * math.log10(abs(a_v)) - math.log10(abs(a_x))) + 5)
    with mp.workdps(dps):
        ax, av = mp.mpf(a_x), mp.mpf(a_v)
        d = av * av + 4 * ax
        sq = mp.sqrt(d) if d >= 0 else mp.sqrt(-d) * 1j
        return [mp.mpc((av + sq) / 2), mp.mpc((av - sq) / 2)]


def mp_propagator(a_x: float, a_v: float, t: float, dps: int = 50) -> np.ndarray:
    with mp.workdps(dps):
        A = mp.matrix([[0, 1], [mp.mpf(a_x), mp.mpf(a_v)]])
        return np.array(mp.expm(A * mp.mpf(t)).tolist(), dtype=float)


def rel_err(z: complex, ref: mp.mpc) -> float:
    with mp.workdps(50):
        ref_abs = abs(ref)
        if ref_abs == 0:
            return 0.0 if z == 0 else math.inf
        return float(abs(mp.mpc(z) - ref) / ref_abs)


# --------------------------------------------------------------------------- Regime


def test_regime_labels_and_values():
    assert [(r.name, r.label) for r in Regime] == [
        ("ILL_POSED", "ill-posed"),
        ("FREE", "free"),
        ("UNDAMPED", "undamped"),
        ("UNDERDAMPED", "under-damped"),
        ("CRITICAL", "critically-damped"),
        ("OVERDAMPED", "over-damped"),
    ]
    assert all(Regime.from_label(r.label) is r for r in Regime)
    with pytest.raises(ValueError, match="unknown regime label"):
        Regime.from_label("wobbly")


# --------------------------------------------------------------------------- classify


@pytest.mark.parametrize(
    ("a_x", "a_v", "expected"),
    [
        (1.0, -1.0, R.ILL_POSED),  # a saddle
        (-1.0, 1.0, R.ILL_POSED),  # negative damping
        (1.0, 0.0, R.ILL_POSED),
        (0.0, 1e-300, R.ILL_POSED),
        (5e-324, -1.0, R.ILL_POSED),  # the smallest subnormal still counts
        (0.0, 0.0, R.FREE),
        (-0.0, -0.0, R.FREE),
        (-1.0, 0.0, R.UNDAMPED),
        (-1e-300, 0.0, R.UNDAMPED),
        (0.0, -3.0, R.OVERDAMPED),  # eigenvalues 0 and a_v
        (-1.0, -1.0, R.UNDERDAMPED),
        (-4.0, -4.0, R.CRITICAL),
        (-1.0, -2.0, R.CRITICAL),
        (-4.0, -10.0, R.OVERDAMPED),
        (-1e300, -2e150, R.CRITICAL),  # a_v² = 4e300 fits, 4|a_x| = 4e300
        (-1e-300, -2e-150, R.CRITICAL),
        (-2.5e-301, -1e-150, R.CRITICAL),
        (-1.0, -1e200, R.OVERDAMPED),  # a_v² overflows without scaling
        (-1e300, -1e-300, R.UNDERDAMPED),
    ],
)
def test_classify_exact_values(a_x, a_v, expected):
    got = classify(a_x, a_v)
    assert got is expected
    assert isinstance(got, Regime)


def test_classify_arrays_return_int8_and_broadcast():
    out = classify(np.array([[-1.0], [-4.0]]), np.array([-1.0, -4.0, -10.0]))
    assert out.dtype == np.int8 and out.shape == (2, 3)
    assert out.tolist() == [
        [R.UNDERDAMPED, R.OVERDAMPED, R.OVERDAMPED],
        [R.UNDERDAMPED, R.CRITICAL, R.OVERDAMPED],
    ]


@pytest.mark.parametrize("seed", range(5))
def test_floating_point_critical_damping_is_critical(seed):
    """c = 2√(km) computed in floating point classifies as critical, at every scale."""
    rng = np.random.default_rng(seed)
    m = 10.0 ** rng.uniform(-100, 100, 2000)
    k = 10.0 ** rng.uniform(-100, 100, 2000)
    c = 2.0 * np.sqrt(k * m)
    a_x, a_v = from_mkc(m, k, c)
    assert np.all(classify(a_x, a_v) == R.CRITICAL)


@pytest.mark.parametrize("delta", [1e-9, -1e-9, 1e-10, -1e-10])
def test_near_critical_but_not_critical(delta):
    a_x = -1.0 - 2.0**-10
    zeta = 1.0 + delta
    a_v = -2.0 * zeta * math.sqrt(-a_x)
    expected = R.OVERDAMPED if delta > 0 else R.UNDERDAMPED
    assert classify(a_x, a_v) is expected


def _step_ulps(x: float, n: int) -> float:
    for _ in range(abs(n)):
        x = float(np.nextafter(x, math.inf if n > 0 else -math.inf))
    return x


def test_rtol_zero_uses_the_exact_sign_a_few_ulps_from_critical():
    # a_v² /4 = (1 + 2^-30)² is not a float; its float neighbours are a few ulps off critical
    a_v = -2.0 * (1.0 + 2.0**-30)
    crit = -((1.0 + 2.0**-30) ** 2)
    for n in range(-3, 4):
        a_x = _step_ulps(crit, n)
        with mp.workdps(60):
            true_d = mp.mpf(a_v) ** 2 + 4 * mp.mpf(a_x)
        expected = R.OVERDAMPED if true_d > 0 else R.UNDERDAMPED if true_d < 0 else R.CRITICAL
        assert classify(a_x, a_v, rtol=0.0) is expected
        assert float(np.sign(discriminant(a_x, a_v))) == float(mp.sign(true_d))
        assert classify(a_x, a_v) is R.CRITICAL  # within the default tolerance


def test_lapack_is_noisy_where_dampstab_is_exact():
    """LAPACK splits or complexifies the critical double root; dampstab returns it exactly."""
    a_x, a_v = -1.0, -2.0
    lam = eigenvalues(a_x, a_v)
    assert lam.tolist() == [-1.0 + 0j, -1.0 + 0j]
    lapack = np.linalg.eigvals(np.array([[0.0, 1.0], [a_x, a_v]]))
    assert np.max(np.abs(lapack - (-1.0))) < 1e-7  # close, but not our exact answer in general


@settings(max_examples=300, deadline=None)
@given(
    a_x=st.floats(-1e150, 1e150, allow_nan=False),
    a_v=st.floats(-1e150, 1e150, allow_nan=False),
    exp=st.integers(-300, 300),
)
def test_classify_invariant_under_time_rescaling(a_x, a_v, exp):
    """a_x → s²a_x, a_v → s·a_v (s = 2^e, exact) keeps the regime."""
    s = 2.0**exp
    with np.errstate(all="ignore"):
        ax2, av2 = a_x * s * s, a_v * s
    assume(np.isfinite(ax2) and np.isfinite(av2))
    assume((ax2 == 0) == (a_x == 0) and (av2 == 0) == (a_v == 0))  # no underflow to zero
    assume(abs(ax2) >= 2.2e-308 and abs(av2) >= 2.2e-308 or a_x == 0 or a_v == 0)
    assert classify(ax2, av2) == classify(a_x, a_v)


def test_classify_invariant_under_non_power_of_two_rescaling():
    rng = np.random.default_rng(7)
    a_x = -(10.0 ** rng.uniform(-50, 50, 5000))
    zeta = 10.0 ** rng.uniform(-3, 3, 5000)
    a_v = -2 * zeta * np.sqrt(-a_x)
    base = classify(a_x, a_v)
    for s in (3.0, 1e-7, 1e11):
        assert np.array_equal(classify(a_x * s * s, a_v * s), base)


def test_out_is_written_and_returned_on_the_numpy_path():
    a_x = np.array([[-1.0, 1.0, 0.0], [-4.0, -4.0, -1e300]])
    a_v = np.array([-0.1, 0.0, -4.0])
    out = np.zeros((2, 3), dtype=np.int8)
    assert classify(a_x, a_v, out=out) is out
    np.testing.assert_array_equal(out, classify(a_x, a_v))
    lam = np.zeros((2, 3, 2), dtype=complex)
    assert eigenvalues(a_x, a_v, out=lam) is lam
    np.testing.assert_array_equal(lam, eigenvalues(a_x, a_v))
    scalar = np.zeros((), dtype=np.int8)
    assert classify(-4.0, -4.0, out=scalar) is scalar and int(scalar) == Regime.CRITICAL


@pytest.mark.parametrize(
    ("out", "match"),
    [
        ([0, 0, 0], "numpy array"),
        (np.zeros(3, dtype=np.int64), "int8 with shape"),
        (np.zeros(4, dtype=np.int8), "shape"),
        (np.broadcast_to(np.zeros(1, dtype=np.int8), (3,)), "writeable"),
    ],
)
def test_a_bad_out_is_refused_with_its_problem_named(out, match):
    with pytest.raises(InvalidParameterError, match=match):
        classify([-1.0, -2.0, -3.0], -1.0, out=out)
    with pytest.raises(InvalidParameterError, match="complex128"):
        eigenvalues([-1.0, -2.0, -3.0], -1.0, out=np.zeros((3, 2)))
    with pytest.raises(InvalidParameterError, match="do not broadcast"):
        eigenvalues([-1.0, -2.0, -3.0], [-1.0, -2.0], out=np.zeros((3, 2), dtype=complex))


def test_classify_rejects_bad_rtol_and_inputs():
    with pytest.raises(ValueError, match="rtol"):
        classify(-1.0, -1.0, rtol=-1.0)
    with pytest.raises(ValueError, match="a_x must be finite"):
        classify(np.nan, -1.0)
    with pytest.raises(ValueError, match="a_v must be finite"):
        classify(-1.0, [0.0, np.inf])
    with pytest.raises(ValueError, match="a_x must be"):
        classify("abc", 1.0)


# --------------------------------------------------------------------------- eigenvalues


SCALES = [1e-150, 1e-100, 1e-30, 1e-5, 1.0, 1e7, 1e40, 1e100, 1e150]
ZETAS = [0.0, 1e-8, 0.3, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.7, 1e4, 1e12]


@pytest.mark.parametrize("omega", SCALES)
@pytest.mark.parametrize("zeta", ZETAS)
def test_eigenvalues_against_mpmath(omega, zeta):
    a_x = -(omega**2)
    a_v = -2.0 * zeta * omega
    lam = eigenvalues(a_x, a_v)
    ref = mp_eigenvalues(a_x, a_v)
    # compare each root to itself (not to the larger one): the slow root is accurate too
    ref_sorted = sorted(ref, key=lambda z: (-float(z.real), -float(z.imag)))
    for z, r in zip(lam, ref_sorted, strict=True):
        assert rel_err(complex(z), r) <= 8 * EPS, (z, r)


@settings(max_examples=300, deadline=None)
@given(
    a_x=st.floats(-1e300, 1e300, allow_nan=False, allow_subnormal=True),
    a_v=st.floats(-1e300, 1e300, allow_nan=False, allow_subnormal=True),
)
def test_eigenvalues_random_against_mpmath(a_x, a_v):
    lam = eigenvalues(a_x, a_v)
    ref = mp_eigenvalues(a_x, a_v)
    scale = max(abs(ref[0]), abs(ref[1]))
    for z, r in zip(lam, ref, strict=True):
        if abs(r) < 1e-300 * max(1.0, float(scale)):
            continue  # below the float range: underflow to 0 is correct rounding
        err = float(abs(mp.mpc(complex(z)) - r) / abs(r))
        # a handful of ulps, plus gradual-underflow precision loss near 1e-308
        tol = 8 * EPS + (1e-300 / float(abs(r)) if abs(r) < 1e-290 else 0.0)
        assert err <= tol, (a_x, a_v, z, r)
    assert np.all(np.isfinite(lam))


@pytest.mark.parametrize(
    ("a_x", "a_v"),
    [
        (-1e226, -1.5e-210),
        (-1e300, -1e-300),
        (-1e300, -5e-324),
        (-1.0, -1e-310),
        (-4e-300, -3e-310),
    ],
)
@pytest.mark.parametrize("size", [1, 5000])  # the numpy path and, with numba, the fused kernels
def test_a_complex_pairs_real_part_is_accurate_at_extreme_scale_ratios(a_x, a_v, size):
    # |a_v| is so far below √|a_x| that a_v scaled by the frexp exponent of √|a_x| is
    # subnormal: the real part a_v/2 must still keep every bit (componentwise, not just
    # relative to |λ|, which the imaginary part dominates)
    lam = eigenvalues(np.full(size, a_x), np.full(size, a_v))[0]
    ref = mp_eigenvalues(a_x, a_v)
    for z, r in zip(lam, ref, strict=True):
        assert float(r.imag) != 0.0
        assert z.real == float(r.real)  # a_v/2 rounds once, correctly, even when subnormal
        assert abs(z.imag - float(r.imag)) <= 2 * EPS * abs(float(r.imag))


@settings(max_examples=200, deadline=None)
@given(
    a_x=st.floats(-1e150, 1e150, allow_nan=False),
    a_v=st.floats(-1e150, 1e150, allow_nan=False),
)
def test_vieta_relations(a_x, a_v):
    """λ1 + λ2 = a_v and λ1·λ2 = −a_x, to a few ulps of the larger term."""
    l1, l2 = eigenvalues(a_x, a_v)
    # a subnormal root has fewer significant bits (gradual underflow); Vieta then holds to its ulp
    assume(all(abs(z) > 1e-290 for z in (l1, l2)) or a_x == 0)
    scale_sum = abs(l1) + abs(l2)
    assert abs((l1 + l2) - a_v) <= 4 * EPS * scale_sum
    prod = l1 * l2
    assert abs(prod + a_x) <= 8 * EPS * abs(l1) * abs(l2) + 1e-300


def test_eigenvalues_exact_double_root_and_shapes():
    lam = eigenvalues([-4.0, -(2.0**-600), -(2.0**600)], [-4.0, -(2.0**-299), -(2.0**301)])
    assert lam.shape == (3, 2)
    assert np.all(lam.imag == 0)
    assert np.all(lam[:, 0] == lam[:, 1])
    assert eigenvalues(-1.0, -1.0).shape == (2,)
    assert eigenvalues(np.zeros((2, 3)), -1.0).shape == (2, 3, 2)


def test_eigenvalues_near_critical_damped_frequency():
    """A few ulps from critical, the damped frequency comes from the exact discriminant."""
    a_v = -2.0 * (1.0 + 2.0**-30)  # a_v² = 4(1 + 2^-29 + 2^-60) is not a float
    a_x = -(1.0 + 2.0**-29 + 2.0**-52)  # one ulp beyond fl(a_v²/4): under-damped
    lam = eigenvalues(a_x, a_v)
    ref = mp_eigenvalues(a_x, a_v)
    assert lam[0].imag > 0 and classify(a_x, a_v, rtol=0) is R.UNDERDAMPED
    assert abs(lam[0].imag - float(ref[0].imag)) <= 4 * EPS * abs(float(ref[0].imag))
    naive = np.sqrt(complex(a_v * a_v + 4 * a_x)) / 2  # the textbook formula
    assert abs(naive.imag - float(ref[0].imag)) > 1e-3 * float(ref[0].imag)  # it cancels


def test_discriminant_exact_and_no_overflow():
    a_v = 1.0 + 2.0**-30
    assert discriminant(-0.25 * (1 + 2.0**-29), a_v) == 2.0**-60
    assert math.isinf(discriminant(-1e300, -1e200))  # the true 1e400 is beyond the float range
    assert discriminant(-1e-300, -1e-200) == pytest.approx(1e-400 * 0 + 4 * -1e-300 + 1e-400)
    assert discriminant(-1e300, -1e100) == pytest.approx(1e200 - 4e300)


# --------------------------------------------------------------------------- ζ and ω_n


def test_damping_ratio_and_natural_frequency_values():
    assert damping_ratio(-4.0, -10.0) == 2.5
    assert natural_frequency(-4.0) == 2.0
    assert damping_ratio(-1e300, -2e162) == pytest.approx(1e12)
    assert damping_ratio(-1.0, 0.0) == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        z = damping_ratio([1.0, 0.0, 0.0, -1.0], [-1.0, 0.0, -1.0, 1.0])
        w = natural_frequency([1.0, 0.0, -9.0])
    assert np.isnan(z[0]) and np.isnan(z[1]) and z[2] == np.inf and z[3] == -0.5
    assert np.isnan(w[0]) and w[1] == 0.0 and w[2] == 3.0


@pytest.mark.parametrize(("a_x", "a_v"), [(-4.0, -1.0), (-1e6, -10.0), (-0.01, -0.19)])
def test_matches_control_damp_when_underdamped(a_x, a_v):
    import control

    wn, zeta, poles = control.damp(to_statespace(a_x, a_v), doprint=False)
    assert np.allclose(wn, natural_frequency(a_x), rtol=1e-12)
    assert np.allclose(zeta, damping_ratio(a_x, a_v), rtol=1e-12)
    assert np.allclose(np.sort_complex(poles), np.sort_complex(eigenvalues(a_x, a_v)), rtol=1e-12)


def test_control_damp_reads_every_real_pole_as_one():
    """The peer's per-pole ζ: over-damped looks critical. dampstab reports the system's ζ."""
    import control

    _, zeta, _ = control.damp(to_statespace(-4.0, -10.0), doprint=False)
    assert np.allclose(zeta, 1.0)
    assert damping_ratio(-4.0, -10.0) == 2.5


def test_to_statespace_outputs_and_errors():
    sys_ = to_statespace(-2.0, -0.5, output="state")
    assert sys_.C.shape == (2, 2)
    with pytest.raises(ValueError, match="output"):
        to_statespace(-2.0, -0.5, output="acceleration")
    with pytest.raises(ValueError, match="scalar"):
        to_statespace([-1.0, -2.0], -0.5)


# --------------------------------------------------------------------------- propagator


PROPAGATOR_CASES = [
    (-4.0, -1.0, 0.7),
    (-1.0, 0.0, 10.0),
    (-4.0, -4.0, 0.5),  # critical
    (-1.0, -2.0 * (1 + 2.0**-40), 3.0),  # a hair over-damped
    (-1.0, -2.0 * (1 - 2.0**-40), 3.0),  # a hair under-damped
    (-1.0, -2.0 * (1 + 1e-8), 5.0),
    (-4.0, -10.0, 0.3),
    (-1e6, -2e15, 1.0),  # ζ = 1e6, stiff
    (-1.0, -2e12, 100.0),  # ζ = 1e12
    (-1e-200, -2e-100, 1e100),
    (0.0, -3.0, 2.0),
    (0.0, 0.0, 2.0),
    (2.0, 1.0, 1.0),  # ill-posed
]


@pytest.mark.parametrize(("a_x", "a_v", "t"), PROPAGATOR_CASES)
def test_propagator_against_mpmath(a_x, a_v, t):
    P = propagator(a_x, a_v, t)
    ref = mp_propagator(a_x, a_v, t)
    assert np.all(np.isfinite(P))
    assert np.max(np.abs(P - ref)) <= 1e-13 * np.max(np.abs(ref))


@pytest.mark.parametrize(
    ("a_x", "a_v", "t"), [c for c in PROPAGATOR_CASES if abs(c[1]) < 1e3 and c[2] < 1e3]
)
def test_propagator_against_expm(a_x, a_v, t):
    ref = scipy.linalg.expm(t * np.array([[0.0, 1.0], [a_x, a_v]]))
    assert np.allclose(propagator(a_x, a_v, t), ref, rtol=1e-12, atol=1e-13 * np.abs(ref).max())


def test_propagator_is_smooth_across_critical():
    """No jump or 0/0 as ζ crosses 1 (the real and complex branches meet)."""
    zeta = 1.0 + np.linspace(-1e-6, 1e-6, 2001)
    P = propagator(-1.0, -2.0 * zeta, 2.0)
    assert np.all(np.isfinite(P))
    second_diff = np.abs(np.diff(P, n=2, axis=0)).max()
    assert second_diff < 1e-12


def test_propagator_stiff_overdamped_does_not_overflow():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        P = propagator(-1e300, -1e300, 1.0)  # slow root ≈ −1, fast ≈ −1e300
    assert np.all(np.isfinite(P))
    assert P[0, 0] == pytest.approx(math.exp(-1.0), rel=1e-13)


@settings(max_examples=100, deadline=None)
@given(
    omega=st.floats(1e-3, 1e3),
    zeta=st.floats(0.0, 1e3),
    s=st.floats(0.0, 5.0),
    t=st.floats(0.0, 5.0),
)
def test_propagator_semigroup(omega, zeta, s, t):
    a_x, a_v = -(omega**2), -2 * zeta * omega
    lhs = propagator(a_x, a_v, s + t)
    rhs = propagator(a_x, a_v, s) @ propagator(a_x, a_v, t)
    scale = max(1.0, np.abs(propagator(a_x, a_v, np.array([s, t]))).max())
    assert np.max(np.abs(lhs - rhs)) <= 1e-11 * scale * max(1.0, omega * (s + t))


def test_propagator_rejects_negative_time():
    with pytest.raises(ValueError, match="t must be >= 0"):
        propagator(-1.0, -1.0, -0.1)


def test_propagator_vectorized_shape():
    P = propagator(np.full((3, 1), -1.0), np.array([-0.1, -2.0, -5.0]), 0.5)
    assert P.shape == (3, 3, 2, 2)


# --------------------------------------------------------------------------- from_mkc


def test_from_mkc():
    assert from_mkc(2.0, 8.0, 4.0) == (-4.0, -2.0)
    a_x, a_v = from_mkc([1.0, 2.0], 4.0, [0.0, 2.0])
    assert a_x.tolist() == [-4.0, -2.0] and a_v.tolist() == [-0.0, -1.0]
    with pytest.raises(ValueError, match="m must be > 0"):
        from_mkc(0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="k must be finite"):
        from_mkc(1.0, np.inf, 1.0)
    with pytest.raises(ValueError, match="overflows"):
        from_mkc(1e-300, 1e300, 1.0)


# --------------------------------------------------------------------------- import hygiene


def test_import_dampstab_is_light():
    code = (
        "import sys, dampstab; dampstab.classify(-1.0, -1.0); "
        "bad = [m for m in ('sympy', 'matplotlib', 'control') if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_public_api_is_reexported():
    for name in (
        "Regime",
        "classify",
        "eigenvalues",
        "damping_ratio",
        "natural_frequency",
        "propagator",
    ):
        assert getattr(dampstab, name) is getattr(dampstab.regimes, name)
    with pytest.raises(AttributeError):
        _ = dampstab.no_such_thing


# -- spectrum: the regime and the eigenvalues in one call ---------------------------------


def test_spectrum_of_a_scalar_pair_is_a_regime_and_two_eigenvalues():
    regime, lam = regimes.spectrum(-4.0, -4.0)
    assert regime is Regime.CRITICAL
    np.testing.assert_array_equal(lam, [-2.0, -2.0])
    result = regimes.spectrum(-1.0, 0.0)
    assert result.regime is Regime.UNDAMPED
    np.testing.assert_array_equal(result.eigenvalues, [1j, -1j])


@pytest.mark.parametrize("rtol", [0.0, 1e-12, 0.1])
def test_spectrum_equals_classify_and_eigenvalues_on_small_arrays(rtol):
    # below the kernels' size: the numpy path, which is exactly the two calls
    a_x = [-4.0, -4.0 * (1 + 1e-13), 0.0, 1.0, -1e-300, -1e300, 0.0]
    a_v = [-4.0, -4.0, -1.0, -1.0, -1e-150, -1e150, 0.0]
    regime, lam = regimes.spectrum(a_x, a_v, rtol)
    np.testing.assert_array_equal(regime, regimes.classify(a_x, a_v, rtol))
    expected = regimes.eigenvalues(a_x, a_v)
    np.testing.assert_array_equal(lam.view(np.uint64), expected.view(np.uint64))
    out = (np.zeros(7, np.int8), np.zeros((7, 2), complex))
    got = regimes.spectrum(a_x, a_v, rtol, out=out)
    assert got.regime is out[0] and got.eigenvalues is out[1]
    np.testing.assert_array_equal(out[0], regime)
    np.testing.assert_array_equal(out[1], lam)


def test_spectrum_rejects_non_finite_input_naming_it():
    with pytest.raises(InvalidParameterError, match="a_v"):
        regimes.spectrum([-1.0, -2.0], [-1.0, np.nan])
