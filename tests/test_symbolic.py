"""Tests of dampstab.symbolic against independent references.

References: hand-derived derivatives and textbook amplification matrices, the
numeric core (dampstab.regimes), the numeric integrators (dampstab.integrators),
mpmath (numerical differentiation, high-precision eigenvalues) and the
stability limits of the literature.
"""

from __future__ import annotations

import math
import subprocess
import sys
from fractions import Fraction

import mpmath as mp
import numpy as np
import pytest
import sympy
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import dampstab
from dampstab import InvalidParameterError, Regime, symbolic
from dampstab.symbolic import (
    A_V,
    A_X,
    H,
    V,
    X,
    Z,
    amplification_matrix,
    characteristic_polynomial,
    critical_value,
    discriminant,
    eigenvalues,
    linearize,
    linearize_numeric,
    max_stable_step,
    parse_expression,
    regime,
    regime_conditions,
    stability_condition,
    stable_steps,
    system_matrix,
    to_numeric,
    undamped_stability_limit,
)
from dampstab.symbolic.steps import _stable_steps_general

k, c, m = sympy.symbols("k c m")
kp, cp, mp_ = sympy.symbols("k c m", positive=True)


def is_zero(expr: sympy.Expr) -> bool:
    return sympy.simplify(expr) == 0


# --------------------------------------------------------------------------- import hygiene


def test_import_dampstab_does_not_import_sympy():
    code = (
        "import sys, dampstab; dampstab.classify(-1.0, -1.0); "
        "from dampstab import regimes, integrators, accuracy; "
        "accuracy.max_stable_step('rk4', -1.0, -0.1); "
        "assert 'sympy' not in sys.modules, sorted(m for m in sys.modules if 'sympy' in m)[:3]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_symbolic_is_reachable_lazily():
    assert dampstab.symbolic is symbolic


# --------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("-k*sin(x) - c*v", -k * sympy.sin(X) - c * V),
        ("-k*x^3", -k * X**3),  # ^ is a power, with the precedence of **
        ("-c*v^2 - k*x", -c * V**2 - k * X),
        ("0.1*x", X / 10),  # decimals are exact
        ("1e-3*x + 2.5e2", X / 1000 + 250),
        ("-k*x*abs(x) - c*tanh(v/E)", -k * X * sympy.Abs(X) - c * sympy.tanh(V / sympy.E)),
        ("-(2*pi)**2*x", -4 * sympy.pi**2 * X),
        ("+x - -v", X + V),
        (
            "atan2(v, x) + max(x, v) + ln(exp(x))",
            sympy.atan2(V, X) + sympy.Max(X, V) + sympy.log(sympy.exp(X)),
        ),
    ],
)
def test_parse_expression(text, expected):
    assert sympy.simplify(parse_expression(text) - expected) == 0


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("(x", "syntax error"),
        ("2x", "syntax error"),
        ("", "empty"),
        ("x.__class__", "unsupported syntax"),
        ("x[0]", "unsupported syntax"),
        ("'x'", "unsupported literal"),
        ("lambda: 1", "unsupported syntax"),
        ("x if v else 1", "unsupported syntax"),
        ("x < v", "unsupported syntax"),
        ("[x]", "unsupported syntax"),
        ("2j*x", "unsupported literal"),
        ("True*x", "unsupported literal"),
        ("foo(x)", "unknown function 'foo'"),
        ("sin", "sin is a function"),
        ("sin(x, v)", "bad call"),
        ("sin(x=1)", "positional"),
        ("9**9**9", "too large"),
        ("x/0", "not finite"),
        ("log(0)*x", "not finite"),
        ("(" * 500 + "x" + ")" * 500, "nested"),
        ("x" + "+x" * 6000, "too long"),
    ],
)
def test_parse_expression_rejects_bad_input_naming_the_force(text, fragment):
    with pytest.raises(InvalidParameterError, match="force") as info:
        parse_expression(text)
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_parse_expression_never_evaluates_python(tmp_path):
    marker = tmp_path / "pwned"
    attacks = [
        f"__import__('os').system('touch {marker}')",
        f"(lambda: __import__('os').system('touch {marker}'))()",
        "x.__class__.__mro__[-1].__subclasses__()",
        f"exec(\"open('{marker}', 'w')\")",
        f"eval(\"open('{marker}', 'w')\")",
    ]
    for attack in attacks:
        with pytest.raises(InvalidParameterError):
            parse_expression(attack)
    assert not marker.exists()


def test_parse_expression_unknown_symbols_are_all_named():
    with pytest.raises(InvalidParameterError, match=r"unknown symbols c, q \(allowed: k, v, x\)"):
        parse_expression("-k*x - c*v + q", names=["x", "v", "k"])


def test_parse_expression_bound_symbols_keep_assumptions():
    expr = parse_expression("-k*x", symbols={"k": kp})
    assert expr.free_symbols == {kp, X}


def test_parameter_named_like_a_constant_wins():
    young = sympy.Symbol("E")
    assert parse_expression("-E*x", names=["x", "E"], symbols={"E": young}) == -young * X


# --------------------------------------------------------------------------- linearize


def test_linearize_pendulum_defaults():
    a_x, a_v = linearize("-k*sin(x) - c*v")
    assert (a_x, a_v) == (-k, -c)


def test_linearize_expression_and_string_agree():
    force = -k * sympy.sin(X) - c * V**3 - c * V
    assert linearize(force, mass=m, at={X: 1, V: 2}) == linearize(
        "-k*sin(x) - c*v**3 - c*v", mass="m", at={"x": 1, "v": 2}
    )


def test_linearize_hand_derived():
    # F = -k x^3 + c v x,  F_x = -3k x^2 + c v,  F_v = c x
    a_x, a_v = linearize("-k*x**3 + c*v*x", mass=m, at={"x": 2, "v": 5})
    assert is_zero(a_x - (-12 * k + 5 * c) / m)
    assert is_zero(a_v - 2 * c / m)


def test_linearize_inverted_pendulum_is_ill_posed():
    a_x, a_v = linearize("-k*sin(x) - c*v", at={"x": sympy.pi})
    assert (a_x, a_v) == (k, -c)
    assert regime(a_x.subs(k, 4), a_v.subs(c, 1)) is Regime.ILL_POSED


def test_linearize_quadratic_drag_uses_real_state():
    # d/dv (-c v |v|) = -2 c |v|: with the state taken real (not re/im expressions)
    assert linearize("-c*v*abs(v)", at={"v": -3}) == (0, -6 * c)
    assert linearize("-c*v*abs(v)") == (0, 0)


def test_linearize_custom_state_symbols():
    q, p = sympy.symbols("q p")
    assert linearize("-k*q**2 - c*p", at={"q": 1}, x=q, v=p) == (-2 * k, -c)
    assert linearize(-k * q - c * p, x="q", v="p") == (-k, -c)


def test_linearize_symbolic_operating_point():
    x0 = sympy.Symbol("x0")
    a_x, _ = linearize("-k*sin(x)", at={"x": x0})
    assert a_x == -k * sympy.cos(x0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"force": "1/x"}, "not differentiable"),
        ({"force": "log(v)"}, "not differentiable"),
        ({"force": "-x", "mass": 0}, "mass must be > 0"),
        ({"force": "-x", "mass": -2}, "mass must be > 0"),
        ({"force": "-x", "mass": "x"}, "must not depend on the state"),
        ({"force": "-x", "at": {"y": 1}}, "unknown state coordinate"),
        ({"force": "-x", "at": [1, 2]}, "must be a dict"),
        ({"force": "-x", "at": {"x": sympy.oo}}, "finite"),
        ({"force": "-x", "x": "v"}, "different symbols"),
        ({"force": [1, 2]}, "force"),
        ({"force": True}, "force"),
    ],
)
def test_linearize_bad_input(kwargs, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        linearize(**kwargs)


@settings(max_examples=25, deadline=None)
@given(
    x0=st.floats(-2, 2),
    v0=st.floats(-2, 2),
    kk=st.floats(0.1, 10),
    cc=st.floats(0.1, 10),
)
def test_linearize_against_mpmath_differentiation(x0, v0, kk, cc):
    force = "-k*sin(x) - c*v*sqrt(1 + v**2) - k*x**3*exp(-v**2) + c*tanh(x*v)"
    a_x, a_v = linearize(force, mass="m", at={"x": x0, "v": v0})
    values = {k: kk, c: cc, m: 1.5}

    def f(xx, vv):
        return (
            -kk * mp.sin(xx)
            - cc * vv * mp.sqrt(1 + vv**2)
            - kk * xx**3 * mp.exp(-(vv**2))
            + cc * mp.tanh(xx * vv)
        )

    with mp.workdps(30):
        ref_x = mp.diff(lambda t: f(t, mp.mpf(v0)), mp.mpf(x0)) / 1.5
        ref_v = mp.diff(lambda t: f(mp.mpf(x0), t), mp.mpf(v0)) / 1.5
    assert float(a_x.subs(values)) == pytest.approx(float(ref_x), rel=1e-12, abs=1e-12)
    assert float(a_v.subs(values)) == pytest.approx(float(ref_v), rel=1e-12, abs=1e-12)


# --------------------------------------------------------------------------- linearize_numeric


def test_linearize_numeric_cli_example_is_critical():
    a_x, a_v = linearize_numeric("-k*sin(x) - c*v", mass=1, params={"k": 4, "c": 4})
    assert (a_x, a_v) == (-4.0, -4.0)
    assert dampstab.classify(a_x, a_v) is Regime.CRITICAL


def test_linearize_numeric_operating_point_against_math():
    a_x, a_v = linearize_numeric(
        "-k*sin(x) - c*v*abs(v)", mass=2.0, params={"k": 4.0, "c": 0.5}, at={"x": 0.3, "v": -1.5}
    )
    assert a_x == pytest.approx(-4.0 * math.cos(0.3) / 2.0, rel=2e-16)
    assert a_v == -0.5 * 2 * 1.5 / 2.0


def test_linearize_numeric_rounds_once_from_exact_values():
    # a_x = -k/m with k, m floats: the exact quotient of the binary values, rounded once
    kk, mm = 0.1, 0.3
    a_x, _ = linearize_numeric("-k*x", mass=mm, params={"k": kk})
    assert a_x == float(-Fraction(kk) / Fraction(mm))


def test_linearize_numeric_critical_in_floating_point():
    # c = 2√(km) computed in floats must classify as critical (issue 2)
    kk, mm = 3.7, 1.9
    cc = 2 * math.sqrt(kk * mm)
    a_x, a_v = linearize_numeric("-k*x - c*v", mass=mm, params={"k": kk, "c": cc})
    assert dampstab.classify(a_x, a_v) is Regime.CRITICAL


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"force": "-k*x - c*v", "params": {"k": 1}}, r"unknown symbol c \(allowed: k, v, x\)"),
        ({"force": "-k*x - c*v +"}, "force '-k\\*x - c\\*v \\+': syntax error"),
        ({"force": "-k*x", "params": {"k": 1, "kk": 2}}, "does not use parameter kk"),
        ({"force": "-k*x", "params": {"k": math.nan}}, "parameter k must be finite"),
        ({"force": "-k*x", "params": {"k": "four"}}, "parameter k must be a number"),
        ({"force": "-k*x", "params": {"x": 1}}, "clashes with the state"),
        ({"force": "-sin*x", "params": {"sin": 1}}, "clashes with the function"),
        ({"force": "-x", "params": {"2k": 1}}, "identifier"),
        ({"force": "-x", "at": {"y": 1}}, "unknown state coordinate 'y'"),
        ({"force": "-x", "at": {"x": math.inf}}, "at x must be finite"),
        ({"force": "-x", "mass": 0.0}, "mass must be > 0"),
        ({"force": "-x", "mass": math.nan}, "mass must be finite"),
        ({"force": "sqrt(x)", "at": {"x": -1.0}}, "not real"),
        ({"force": "1/x"}, "not differentiable"),
        ({"force": "exp(x)", "at": {"x": 1000.0}}, "overflows"),
        ({"force": "__import__('os')"}, "unknown function"),
    ],
)
def test_linearize_numeric_bad_input(kwargs, fragment):
    with pytest.raises(InvalidParameterError, match=fragment) as info:
        linearize_numeric(**kwargs)
    assert "\n" not in str(info.value)


# --------------------------------------------------------------------------- critical_value


def test_critical_value_includes_two_sqrt_km():
    values = critical_value("-k*x - c*v", "c", mass="m")
    assert any(is_zero(val - 2 * sympy.sqrt(k * m)) for val in values)


def test_critical_value_positive_keeps_only_the_physical_root():
    values = critical_value("-k*x - c*v", "c", mass="m", positive=True)
    assert values == [2 * sympy.sqrt(k * m)]
    # the returned value is in the caller's symbols, not internal dummies
    assert values[0].free_symbols == {k, m}


def test_critical_value_respects_symbol_assumptions():
    force = -kp * X - cp * V
    assert critical_value(force, cp, mass=mp_) == [2 * sympy.sqrt(kp) * sympy.sqrt(mp_)]


def test_critical_value_of_stiffness():
    (value,) = critical_value("-k*x - c*v", "k", mass="m")
    assert is_zero(value - c**2 / (4 * m))


def test_critical_value_nonlinear_operating_point():
    # a_x = -k(1 + 3x²) = -4k at x = 1, a_v = -c: critical at c = 4√k
    values = critical_value("-k*x**3 - k*x - c*v", "c", at={"x": 1}, positive=True)
    assert values == [4 * sympy.sqrt(k)]


def test_critical_value_drops_ill_posed_roots():
    # a_v = -c: c = -2√k gives a_v > 0 for positive k (ill-posed, not critical)
    values = critical_value(-kp * X - c * V, c)
    assert values == [2 * sympy.sqrt(kp)]


@settings(max_examples=20, deadline=None)
@given(kk=st.floats(0.01, 100), mm=st.floats(0.01, 100))
def test_critical_value_classifies_critical_numerically(kk, mm):
    values = critical_value("-k*x - c*v", "c", mass="m", positive=True)
    cc = float(values[0].subs({k: kk, m: mm}))
    a_x, a_v = dampstab.from_mkc(mm, kk, cc)
    assert dampstab.classify(a_x, a_v) is Regime.CRITICAL
    assert dampstab.classify(a_x, a_v * (1 + 1e-6)) is Regime.OVERDAMPED
    assert dampstab.classify(a_x, a_v * (1 - 1e-6)) is Regime.UNDERDAMPED


def test_critical_value_param_must_appear():
    with pytest.raises(InvalidParameterError, match="does not appear"):
        critical_value("-k*x - c*v", "q")
    with pytest.raises(InvalidParameterError, match="does not appear"):
        critical_value("-k*x - c*v", sympy.Symbol("q"))


# --------------------------------------------------------------------------- the 2×2 system


def test_system_matrix_eigenvalues_discriminant_consistent():
    matrix = system_matrix()
    assert matrix == sympy.Matrix([[0, 1], [A_X, A_V]])
    lam1, lam2 = eigenvalues()
    assert set(matrix.eigenvals()) == {lam1, lam2}
    assert is_zero(lam1 + lam2 - matrix.trace())
    assert is_zero(lam1 * lam2 - matrix.det())
    assert is_zero((lam1 - lam2) ** 2 - discriminant())


@pytest.mark.parametrize(
    ("a_x", "a_v"),
    [(-5, -2), (-4, -10), (-4, -4), (-1, 0), (0, -3), (2, -1), (-3, 1), (-1e-20, -1)],
)
def test_eigenvalues_against_numeric_core_and_mpmath(a_x, a_v):
    exact = [complex(sympy.N(lam, 30)) for lam in eigenvalues(sympy.Rational(a_x), a_v)]
    numeric = dampstab.eigenvalues(float(a_x), float(a_v))
    np.testing.assert_allclose(numeric, exact, rtol=1e-14, atol=0)
    with mp.workdps(40):
        d = mp.mpf(a_v) ** 2 + 4 * mp.mpf(a_x)
        root = mp.sqrt(mp.mpc(d))
        ref = [complex((a_v + root) / 2), complex((a_v - root) / 2)]
    np.testing.assert_allclose(exact, ref, rtol=1e-14, atol=0)


GRID = [sympy.Rational(n, 2) for n in range(-6, 5)] + [sympy.Rational(-1, 4)]


def test_regime_conditions_partition_the_plane_and_match_regime():
    conditions = regime_conditions()
    for a_x in GRID:
        for a_v in GRID:
            holding = [r for r, cond in conditions.items() if cond.subs({A_X: a_x, A_V: a_v})]
            assert len(holding) == 1, (a_x, a_v, holding)
            assert holding[0] is regime(a_x, a_v)


def test_regime_matches_numeric_classify_on_exact_grid():
    # The grid holds exact boundaries (a_x = 0, a_v = 0, a_v² + 4a_x = 0) exactly
    # representable in binary, where the numeric core must agree with the exact answer.
    for a_x in GRID:
        for a_v in GRID:
            assert regime(a_x, a_v) is dampstab.classify(float(a_x), float(a_v), rtol=0), (a_x, a_v)


@pytest.mark.parametrize(
    ("a_x", "a_v", "expected"),
    [
        (-2, -2 * sympy.sqrt(2), Regime.CRITICAL),
        (-(sympy.pi**2), -2 * sympy.pi, Regime.CRITICAL),
        (-((1 + sympy.sqrt(2)) ** 2), -2 - 2 * sympy.sqrt(2), Regime.CRITICAL),  # needs simplify
        (-2, -2.8284271247461903, Regime.OVERDAMPED),  # nearest float to 2√2 is above it
        (-2, -2.82842712474619, Regime.UNDERDAMPED),
        (-sympy.Rational(1, 10**300), -sympy.Rational(2, 10**150), Regime.CRITICAL),
        (0, 0, Regime.FREE),
        (-1, 0, Regime.UNDAMPED),
        (0, -1, Regime.OVERDAMPED),
        (sympy.Rational(1, 10**300), -1, Regime.ILL_POSED),
        ("-4", "-4", Regime.CRITICAL),
    ],
)
def test_regime_exact(a_x, a_v, expected):
    assert regime(a_x, a_v) is expected


def test_regime_agrees_with_numeric_near_critical():
    # ζ = 1 ± 1e-9: exact and numeric both resolve it (numeric rtol 1e-12)
    for zeta, expected in ((1 + 1e-9, Regime.OVERDAMPED), (1 - 1e-9, Regime.UNDERDAMPED)):
        a_v = -2.0 * zeta
        assert regime(-1, a_v) is expected
        assert dampstab.classify(-1.0, a_v) is expected


@pytest.mark.parametrize(
    ("a_x", "a_v", "fragment"),
    [
        (k, -1, "free symbols"),
        (sympy.I, -1, "real"),
        (sympy.oo, -1, "finite"),
        (sympy.nan, -1, "finite"),
    ],
)
def test_regime_rejects_non_constants(a_x, a_v, fragment):
    with pytest.raises(InvalidParameterError, match=fragment):
        regime(a_x, a_v)


# --------------------------------------------------------------------------- one vocabulary
# Each name dampstab.symbolic shares with dampstab is its exact counterpart: the same
# arguments in the same order, the same meaning of the result (issue 21).

_MAGNITUDES = st.floats(
    min_value=2.0**-60, max_value=2.0**60, allow_nan=False, allow_infinity=False
)
_SIGNS = st.sampled_from([-1.0, -1.0, -1.0, 1.0])


@st.composite
def _float_pairs(draw):
    """Float pairs (a_x, a_v): random, on the regime boundaries, on and next to critical."""
    kind = draw(st.sampled_from(["random", "boundary", "critical", "near"]))
    if kind == "random":
        return draw(_SIGNS) * draw(_MAGNITUDES), draw(_SIGNS) * draw(_MAGNITUDES)
    if kind == "boundary":
        values = st.one_of(st.just(0.0), st.just(-0.0), _SIGNS.map(lambda s: s * 2.0))
        return draw(values), draw(values)
    # a_v = -2s, a_x = -s² exactly (s has at most 26 significant bits)
    s = draw(st.integers(1, 2**26 - 1)) * 2.0 ** draw(st.integers(-40, 40))
    a_x, a_v = -s * s, -2.0 * s
    if kind == "near":
        a_v = float(np.nextafter(a_v, draw(st.sampled_from([-np.inf, 0.0]))))
    return a_x, a_v


@settings(max_examples=300, deadline=None)
@given(_float_pairs())
def test_regime_agrees_with_classify_on_floats(pair):
    a_x, a_v = pair
    exact = regime(sympy.Rational(a_x), sympy.Rational(a_v))
    assert exact is dampstab.classify(a_x, a_v, rtol=0)
    assert regime(a_x, a_v) is exact  # floats are read at their exact binary value


@settings(max_examples=300, deadline=None)
@given(_float_pairs())
def test_regime_with_classify_tolerance_agrees_with_classify(pair):
    a_x, a_v = pair
    rtol = dampstab.DEFAULT_CRITICAL_RTOL
    ax, av = Fraction(a_x), Fraction(a_v)
    scale = av * av + 4 * abs(ax)
    if scale:
        # classify rounds its tolerance test: leave out the pairs within rounding of it
        ratio = abs(av * av + 4 * ax) / scale
        assume(abs(ratio - Fraction(rtol)) > Fraction(rtol) * Fraction(1, 10**6))
    assert regime(a_x, a_v, rtol=rtol) is dampstab.classify(a_x, a_v)


def test_regime_tolerance_is_classify_tolerance():
    # the nearest float below 2√2: under-damped exactly, critical within classify's rtol
    assert regime(-2, -2.82842712474619) is Regime.UNDERDAMPED
    assert regime(-2, -2.82842712474619, rtol=dampstab.DEFAULT_CRITICAL_RTOL) is Regime.CRITICAL
    assert dampstab.classify(-2.0, -2.82842712474619) is Regime.CRITICAL
    # ζ = 1 + 1e-9 is outside the tolerance in both
    assert regime(-1, -2 * (1 + sympy.Rational(1, 10**9)), rtol=1e-12) is Regime.OVERDAMPED
    for bad in (-1e-12, "1e-12", k, sympy.oo):
        with pytest.raises(InvalidParameterError, match="rtol"):
            regime(-1, -1, rtol=bad)


@settings(max_examples=150, deadline=None)
@given(_float_pairs())
def test_eigenvalues_are_the_numeric_roots_exactly_in_order(pair):
    a_x, a_v = pair
    numeric = dampstab.eigenvalues(a_x, a_v)
    exact = eigenvalues(a_x, a_v)
    assert exact == eigenvalues(sympy.Rational(a_x), sympy.Rational(a_v))
    for lam_numeric, lam in zip(numeric, exact, strict=True):
        value = complex(sympy.N(lam, 30, maxn=4000))
        assert abs(lam_numeric - value) <= 1e-14 * abs(value), (lam_numeric, lam)
    assert exact[0].is_real is bool(numeric[0].imag == 0)
    if numeric[0].imag == 0:
        assert (exact[0] - exact[1]).is_nonnegative
    else:
        assert sympy.im(exact[0]).is_positive


def test_eigenvalues_of_a_discriminant_sympy_cannot_factor():
    # a_x = -a_v = p makes the discriminant p(p + 4), on which sympy 1.14's factorint
    # raised ValueError (sympy issue 28621); the roots are still exact, and in order
    from sympy.ntheory.factor_ import factor_cache

    p = 8267859992463853.0
    # (what earlier factorizations cached can hide the failure)
    factor_cache.cache_clear()
    sympy.core.cache.clear_cache()
    exact = eigenvalues(p, -p)
    reference = sorted(mp.polyroots([1, p, -p], extraprec=200), reverse=True)  # λ² + pλ − p
    for lam, ref in zip(exact, reference, strict=True):
        assert abs(complex(sympy.N(lam, 40)) - complex(ref)) <= 1e-14 * abs(complex(ref))
    assert exact[0].is_real and (exact[0] - exact[1]).is_positive
    # a negative discriminant of that size: the same root times i, on the positive branch
    from dampstab.symbolic.regimes import _square_root

    n = sympy.Integer(int(p) * (int(p) + 4))
    factor_cache.cache_clear()
    sympy.core.cache.clear_cache()
    root = _square_root(-n)
    assert sympy.im(root).is_positive and sympy.re(root) == 0
    assert abs(complex(sympy.N(root, 40)) - complex(mp.sqrt(-mp.mpf(int(n))))) <= 1e-14 * 1e16


@settings(max_examples=150, deadline=None)
@given(_float_pairs())
def test_discriminant_is_the_numeric_discriminant_exactly(pair):
    a_x, a_v = pair
    exact = discriminant(a_x, a_v)
    assert exact == sympy.Rational(a_v) ** 2 + 4 * sympy.Rational(a_x)
    numeric = dampstab.discriminant(a_x, a_v)
    assert abs(numeric - float(exact)) <= 4 * math.ulp(float(exact))


def test_shared_names_have_the_numeric_arguments_in_order():
    import inspect

    for name, leading in (
        ("discriminant", ["a_x", "a_v"]),
        ("eigenvalues", ["a_x", "a_v"]),
        ("amplification_matrix", ["method", "h", "a_x", "a_v"]),
        ("max_stable_step", ["method", "a_x", "a_v"]),
    ):
        for function in (getattr(dampstab, name), getattr(symbolic, name)):
            parameters = [
                p.name
                for p in inspect.signature(function).parameters.values()
                if p.kind is p.POSITIONAL_OR_KEYWORD
            ]
            assert parameters == leading, (function.__module__, name, parameters)
    assert list(inspect.signature(regime).parameters) == ["a_x", "a_v", "rtol"]
    assert list(inspect.signature(dampstab.classify).parameters)[:3] == ["a_x", "a_v", "rtol"]


def test_amplification_matrix_same_arguments_as_numeric():
    from dampstab import integrators

    # binary-exact decimals, so both sides read the same numbers
    h, a_x, a_v = 0.5, -4.0, -0.25
    for method in ("newmark_linear", "hht", "bdf2", "rk4"):
        exact = amplification_matrix(method, h, a_x, a_v)
        numeric = dampstab.amplification_matrix(method, h, a_x, a_v)
        reference = np.array(exact.evalf(30).tolist(), dtype=float)
        np.testing.assert_allclose(numeric, reference, rtol=1e-13, atol=1e-15)
        # an integrator object is accepted as on the numeric side
        assert amplification_matrix(integrators.get(method), h, a_x, a_v) == exact
    assert max_stable_step(integrators.get("central_difference"), -1, 0) == 2


def test_symbolic_steps_the_integrators_own_linear_oscillator():
    from dampstab.integrators import LinearOscillator

    assert not hasattr(symbolic, "SymbolicLinearOscillator")
    problem = LinearOscillator(A_X, A_V)
    assert problem.solve(0, 0, H**2, H, 1) == 1 / (1 - H**2 * A_X - H * A_V)


# --------------------------------------------------------------------------- to_numeric


def test_to_numeric_against_numeric_core():
    a_x, a_v = linearize("-k*sin(x) - c*v*abs(v) - c*v", mass="m", at={"x": 0.5, "v": 0.25})
    f = to_numeric(a_x, a_v, ["k", "c", "m"])
    rng = np.random.default_rng(0)
    kk = rng.uniform(0.1, 10, size=(50, 1))
    cc = rng.uniform(0.0, 10, size=(1, 40))
    mm = 1.7
    ax_num, av_num = f(kk, cc, mm)
    assert ax_num.shape == av_num.shape == (50, 40)
    # independent reference: the derivatives by hand, -k cos(x)/m and -c(1 + 2|v|)/m
    np.testing.assert_allclose(
        ax_num, np.broadcast_to(-kk * math.cos(0.5) / mm, (50, 40)), rtol=1e-15
    )
    np.testing.assert_allclose(av_num, np.broadcast_to(-cc * 1.5 / mm, (50, 40)), rtol=1e-15)
    # the regimes and eigenvalues of the bridge agree with the exact ones at sample points
    regimes = dampstab.classify(ax_num, av_num)
    eigs = dampstab.eigenvalues(ax_num, av_num)
    for i, j in [(0, 0), (3, 7), (49, 39), (17, 23)]:
        values = {k: sympy.Rational(kk[i, 0]), c: sympy.Rational(cc[0, j]), m: sympy.Rational(mm)}
        exact_ax, exact_av = a_x.subs(values), a_v.subs(values)
        assert regimes[i, j] == regime(exact_ax, exact_av)
        exact_eigs = [complex(sympy.N(lam, 30)) for lam in eigenvalues(exact_ax, exact_av)]
        np.testing.assert_allclose(eigs[i, j], exact_eigs, rtol=1e-12)


def test_to_numeric_keywords_scalars_and_constants():
    f = to_numeric(-k, sympy.Integer(-3), [k])
    ax, av = f(k=2.0)
    assert isinstance(ax, np.float64) and (ax, av) == (-2.0, -3.0)
    ax, av = f(np.array([1.0, 2.0]))
    np.testing.assert_array_equal(av, [-3.0, -3.0])  # constants broadcast too
    assert f.names == ("k",)


def test_to_numeric_critical_line_classifies_critical():
    (crit,) = critical_value("-k*x - c*v", "c", mass="m", positive=True)
    a_x, a_v = linearize(-k * X - crit * V, mass=m)
    f = to_numeric(a_x, a_v, [k, m])
    kk = np.geomspace(1e-100, 1e100, 41)
    ax, av = f(kk[:, None], kk[None, :])
    assert np.all(dampstab.classify(ax, av) == Regime.CRITICAL)


def test_to_numeric_errors():
    with pytest.raises(InvalidParameterError, match="depend on c"):
        to_numeric(-k, -c, ["k"])
    f = to_numeric(-sympy.sqrt(k), -c, ["k", "c"])
    with pytest.raises(InvalidParameterError, match="missing value for parameter"):
        f(1.0)
    with pytest.raises(InvalidParameterError, match="unknown parameter 'q'"):
        f(1.0, 2.0, q=1.0)
    with pytest.raises(InvalidParameterError, match="given twice"):
        f(1.0, k=2.0, c=1.0)
    with pytest.raises(InvalidParameterError, match="c must be finite"):
        f(1.0, np.nan)
    # out of the domain: one clear error, no RuntimeWarning (pytest turns those into errors)
    with pytest.raises(
        InvalidParameterError, match=r"a_x = -sqrt\(k\) is not finite at index \(1,\)"
    ):
        f(np.array([1.0, -1.0]), 1.0)
    with pytest.raises(InvalidParameterError, match="listed twice"):
        to_numeric(-k, -c, ["k", "c", "k"])


# --------------------------------------------------------------------------- amplification matrices
#
# References from the literature, independently of the step code: each registered
# class's reference_amplification (its defining equations on x'' = a_x x + a_v v,
# A = [[0, 1], [a_x, a_v]], solved with sympy), for each of its examples.


def _methods():
    from dampstab import integrators

    return sorted(integrators.METHODS)


def _references():
    from dampstab.integrators import METHODS, get
    from dampstab.integrators._derive import exact_integrator

    references = {}
    for name in _methods():
        for params in METHODS[name].examples:
            exact = exact_integrator(get(name, **params))
            references[name, tuple(sorted(params.items()))] = sympy.Matrix(
                exact.reference_amplification(H, A_X, A_V)
            )
    return references


REFERENCES = _references()


@pytest.mark.parametrize(("method", "params"), list(REFERENCES), ids=lambda p: str(p))
def test_amplification_matrix_equals_hand_derived(method, params):
    symbolic_matrix = amplification_matrix(method, **dict(params))
    difference = (symbolic_matrix - REFERENCES[method, params]).applyfunc(sympy.cancel)
    assert difference == sympy.zeros(*difference.shape)
    # exact coefficients: no Floats leak from float literals or float parameters
    assert not symbolic_matrix.atoms(sympy.Float)


def test_every_registered_method_has_a_hand_derived_reference():
    assert set(_methods()) <= {name for name, _ in REFERENCES}
    assert all(not m.atoms(sympy.Float) for m in REFERENCES.values())


SAMPLES = [
    (sympy.Rational(1, 10), -1, -sympy.Rational(1, 5)),  # under-damped
    (sympy.Rational(1, 2), -4, -4),  # critical
    (sympy.Rational(3, 2), -1, -10),  # over-damped
    (sympy.Rational(7, 4), -1, 0),  # undamped
    (sympy.Rational(1, 1000), -(10**6), -sympy.Rational(1, 10)),  # stiff
]


@pytest.mark.parametrize("method", _methods())
def test_symbolic_and_numeric_amplification_matrices_agree(method):
    from dampstab import integrators

    hs, axs, avs = (np.array([float(s[i]) for s in SAMPLES]) for i in range(3))
    numeric = integrators.amplification_matrix(method, hs, axs, avs)
    generic = amplification_matrix(method)
    for index, (h, a_x, a_v) in enumerate(SAMPLES):
        exact = amplification_matrix(method, h, a_x, a_v)
        assert exact == generic.subs({H: h, A_X: a_x, A_V: a_v}).applyfunc(sympy.cancel)
        reference = np.array(exact.evalf(30).tolist(), dtype=float)
        scale = np.abs(reference).max()
        np.testing.assert_allclose(numeric[index], reference, rtol=1e-12, atol=1e-13 * scale)


@pytest.mark.parametrize("method", _methods())
def test_characteristic_polynomial_roots_are_numeric_eigenvalues(method):
    from dampstab import integrators

    h, a_x, a_v = sympy.Rational(3, 10), -2, -sympy.Rational(1, 2)
    poly = characteristic_polynomial(method)
    size = amplification_matrix(method).shape[0]
    assert poly.degree() == size and poly.LC() == 1
    specific = sympy.Poly(poly.as_expr().subs({H: h, A_X: a_x, A_V: a_v}), Z)
    roots = np.sort_complex(np.array([complex(r) for r in specific.nroots(n=30)]))
    numeric = integrators.amplification_matrix(method, float(h), float(a_x), float(a_v))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(numeric)), roots, atol=1e-12)


def test_characteristic_polynomial_two_by_two_is_trace_det():
    matrix = amplification_matrix("newmark_linear")
    poly = characteristic_polynomial("newmark_linear")
    expected = Z**2 - matrix.trace() * Z + matrix.det()
    assert sympy.cancel(poly.as_expr() - expected) == 0


# --------------------------------------------------------------------------- stability

LITERATURE_UNDAMPED_LIMITS = {
    # ω h bounds (Hughes, "The Finite Element Method", 2000, ch. 9; Hairer & Wanner II)
    "central_difference": sympy.Integer(2),
    "verlet": sympy.Integer(2),
    "symplectic_euler": sympy.Integer(2),
    "symplectic_euler_x": sympy.Integer(2),
    "symplectic_euler_implicit_damping": sympy.Integer(2),
    "newmark_linear": 2 * sympy.sqrt(3),
    "rk4": 2 * sympy.sqrt(2),
    "trapezoidal": sympy.oo,
    "implicit_midpoint": sympy.oo,
    "newmark": sympy.oo,
    "backward_euler": sympy.oo,
    "forward_euler": sympy.Integer(0),
    "heun": sympy.Integer(0),
    "midpoint": sympy.Integer(0),
}


@pytest.mark.parametrize("method", sorted(LITERATURE_UNDAMPED_LIMITS))
def test_undamped_stability_limits_from_the_literature(method):
    limit = undamped_stability_limit(method)
    assert sympy.simplify(limit - LITERATURE_UNDAMPED_LIMITS[method]) == 0 or (
        limit == LITERATURE_UNDAMPED_LIMITS[method]
    )


def test_central_difference_condition_in_omega_h():
    w = sympy.Symbol("omega", positive=True)
    condition = stability_condition("central_difference", a_x=-(w**2), a_v=0)
    # stable for 0 < ω h < 2, not at ω h = 2 (defective double root -1), not beyond
    assert condition.subs({H: sympy.Rational(199, 100), w: 1}) is sympy.true
    assert condition.subs({H: 2, w: 1}) is sympy.false
    assert condition.subs({H: 1, w: 2}) is sympy.false
    assert condition.subs({H: sympy.Rational(201, 100), w: 1}) is sympy.false
    assert stable_steps("central_difference", -1, 0) == sympy.Interval.open(0, 2)


def test_forward_euler_critical_boundary_is_defective():
    # λ = -1 double: G = I + hA has a Jordan block at -1 when h = 2
    assert stable_steps("forward_euler", -1, -2) == sympy.Interval.open(0, 2)
    # complex λ = (-1 ± i√3)/2: |1 + hλ|² = 1 - h + h² ≤ 1, boundary h = 1 is stable
    assert stable_steps("forward_euler", -1, -1) == sympy.Interval.Lopen(0, 1)


def test_max_stable_step_time_rescaling():
    # h_max(s² a_x, s a_v) = h_max(a_x, a_v) / s
    base = max_stable_step("rk4", -1, -sympy.Rational(1, 5))
    scaled = max_stable_step("rk4", -9, -sympy.Rational(3, 5))
    assert abs(sympy.N(base / 3 - scaled, 30)) < 1e-25


@pytest.mark.parametrize(
    "method",
    [m for m in _methods() if m in LITERATURE_UNDAMPED_LIMITS],
)
def test_stability_condition_matches_numeric_spectral_radius(method):
    from dampstab import integrators

    a_x, a_v = -1, -sympy.Rational(3, 10)
    hs = [sympy.Rational(n, 8) for n in range(1, 41)]
    numeric = integrators.amplification_matrix(method, np.array([float(h) for h in hs]), -1.0, -0.3)
    radius = np.abs(np.linalg.eigvals(numeric)).max(axis=-1)
    for h, rho in zip(hs, radius, strict=True):
        if abs(rho - 1) < 1e-9:
            continue  # on the boundary numerically; decided exactly elsewhere
        expected = bool(rho < 1)
        assert bool(stability_condition(method, h, a_x, a_v)) is expected, (h, rho)


UNCONDITIONALLY_STABLE = [
    # Hilber, Hughes & Taylor 1977 (α ∈ [-1/3, 0]); Chung & Hulbert 1993 (ρ∞ ∈ [0, 1]);
    # BDF2 is A-stable (Hairer & Wanner II, ch. V).
    ("hht", {"alpha": -1 / 3}),
    ("hht", {"alpha": -0.1}),
    ("generalized_alpha", {"rho_inf": 0.0}),
    ("generalized_alpha", {"rho_inf": 0.8}),
    ("bdf2", {}),
]


@pytest.mark.parametrize(("method", "params"), UNCONDITIONALLY_STABLE, ids=str)
@pytest.mark.parametrize(
    ("a_x", "a_v"), [(-1, 0), (-1, -sympy.Rational(1, 10)), (-1, -2), (-1, -20)]
)
def test_unconditionally_stable_multistate_methods(method, params, a_x, a_v):
    if method not in _methods():
        pytest.skip(f"{method} not registered")
    assert max_stable_step(method, a_x, a_v, **params) == sympy.oo


@pytest.mark.parametrize(
    ("method", "params", "rho_infinity"),
    [
        ("hht", {"alpha": -1 / 3}, sympy.Rational(1, 2)),  # (1 + α)/(1 − α)
        ("hht", {"alpha": -0.1}, sympy.Rational(9, 11)),
        ("generalized_alpha", {"rho_inf": 0.5}, sympy.Rational(1, 2)),
        ("generalized_alpha", {"rho_inf": 0.0}, sympy.Integer(0)),
    ],
    ids=str,
)
def test_spectral_radius_at_infinite_step(method, params, rho_infinity):
    poly = characteristic_polynomial(method, a_x=-1, a_v=0, **params)
    limit = [sympy.limit(coefficient, H, sympy.oo) for coefficient in poly.all_coeffs()]
    roots = sympy.Poly(limit, Z).all_roots()
    assert max(abs(r) for r in roots) == rho_infinity


@pytest.mark.parametrize("method", sorted(LITERATURE_UNDAMPED_LIMITS))
@pytest.mark.parametrize(("a_x", "a_v"), [(-1, 0), (-4, -4)])
def test_jury_and_boundary_search_agree(method, a_x, a_v):
    # two independent derivations: exact Jury inequalities vs exact boundary candidates
    # with high-precision root location
    jury = stable_steps(method, a_x, a_v)
    general = _stable_steps_general(amplification_matrix(method, H, a_x, a_v))
    assert jury == general


def test_stable_steps_rejects_symbolic_coefficients():
    with pytest.raises(InvalidParameterError, match="constants"):
        stable_steps("central_difference", -k, 0)


def test_stability_condition_needs_two_by_two():
    if "bdf2" not in _methods():
        pytest.skip("bdf2 not registered")
    with pytest.raises(NotImplementedError, match="size 4"):
        stability_condition("bdf2")


@pytest.mark.parametrize("method", _methods())
@pytest.mark.parametrize(("a_x", "a_v"), [(-1, -sympy.Rational(3, 10)), (-1, -3), (0, 0)])
def test_max_stable_step_matches_numeric_analysis(method, a_x, a_v):
    # the numeric side: closed forms per integrator, or its boundary search
    from dampstab.accuracy import max_stable_step as numeric_max_stable_step

    exact = max_stable_step(method, a_x, a_v)
    numeric = numeric_max_stable_step(method, float(a_x), float(a_v))
    if exact == sympy.oo:
        assert numeric == np.inf
    else:
        assert numeric == pytest.approx(float(sympy.N(exact, 30)), rel=1e-9, abs=0)


@pytest.mark.parametrize(
    ("kwargs", "error", "fragment"),
    [
        ({"method": "rk5"}, dampstab.UnknownMethodError, "unknown method"),
        ({"method": "newmark", "beta": 2.0}, InvalidParameterError, "beta"),
        ({"method": "newmark", "delta": 0.5}, InvalidParameterError, "delta"),
        ({"method": "rk4", "h": 0}, InvalidParameterError, "h must be > 0"),
        ({"method": "rk4", "h": -1}, InvalidParameterError, "h must be > 0"),
        ({"method": "rk4", "a_x": sympy.oo}, InvalidParameterError, "a_x must be real and finite"),
        ({"method": "rk4", "a_v": sympy.I}, InvalidParameterError, "a_v must be real and finite"),
    ],
)
def test_amplification_matrix_bad_input(kwargs, error, fragment):
    with pytest.raises(error, match=fragment):
        amplification_matrix(**kwargs)


def test_amplification_matrix_exact_parameters_and_floats():
    # float parameters and coefficients are read as the fractions they print as
    exact = amplification_matrix(
        "newmark",
        sympy.Rational(1, 10),
        -sympy.Rational(3, 2),
        0,
        beta=sympy.Rational(3, 10),
        gamma=sympy.Rational(3, 5),
    )
    assert amplification_matrix("newmark", 0.1, -1.5, 0, beta=0.3, gamma=0.6) == exact
    assert amplification_matrix("hht", alpha=-1 / 3) == amplification_matrix(
        "hht", alpha=-sympy.Rational(1, 3)
    )


# --------------------------------------------------------------------------- accuracy series

W_ = symbolic.OMEGA_H


@pytest.mark.parametrize(
    ("method", "params", "period_error", "damping_ratio"),
    [
        # Hughes, "The Finite Element Method" (2000), §9.1: period errors of the
        # average-acceleration rule (+Ω²/12) and of central difference (−Ω²/24)
        ("trapezoidal", {}, W_**2 / 12, 0),
        ("central_difference", {}, -(W_**2) / 24, 0),
        # Newmark with γ > ½: ζ̄ = (γ − ½)Ω/2 + O(Ω²) (Hughes 2000, §9.1)
        ("newmark", {"beta": 0.3025, "gamma": 0.6}, None, W_ / 20),
        # forward Euler: |1 + iΩ| = √(1 + Ω²), so ζ̄ = −Ω/2 + O(Ω²)
        ("forward_euler", {}, None, -W_ / 2),
    ],
)
def test_accuracy_series_leading_terms_from_the_literature(
    method, params, period_error, damping_ratio
):
    series = symbolic.accuracy_series(method, order=2, **params)
    if period_error is not None:
        assert sympy.expand(series.period_error - period_error).coeff(W_, 2) == 0
        assert series.period_error.coeff(W_, 1) == 0
    leading = series.damping_ratio.coeff(W_, 1) * W_
    if damping_ratio == 0:
        assert series.damping_ratio == 0
    else:
        assert sympy.expand(leading - damping_ratio) == 0


def test_accuracy_series_rk4_against_its_stability_polynomial():
    # independent: g = R(iΩ) = 1 + iΩ − Ω²/2 − iΩ³/6 + Ω⁴/24, s = ln g / Ω
    series = symbolic.accuracy_series("rk4", order=5)
    real = 1 - W_**2 / 2 + W_**4 / 24
    imag = W_ - W_**3 / 6
    arg = sympy.series(sympy.atan(imag / real), W_, 0, 7).removeO()
    log_modulus = sympy.series(sympy.log(real**2 + imag**2) / 2, W_, 0, 7).removeO()
    reference = sympy.expand((log_modulus + sympy.I * arg) / W_)
    assert sympy.expand(series.exponent - reference) == 0
    assert series.period_error == W_**4 / 120  # + O(Ω⁶)
    assert series.damping_ratio == W_**5 / 144


@pytest.mark.parametrize("method", _methods())
def test_accuracy_series_matches_numeric_step_analysis(method):
    from dampstab.accuracy import analyze_step

    omega_h = 0.01
    zetas = (0, sympy.Rational(1, 2)) if method in ("trapezoidal", "hht", "bdf2", "rk4") else (0,)
    for zeta in zetas:
        series = symbolic.accuracy_series(method, order=3, zeta=zeta)
        numeric = analyze_step(method, omega_h, -1.0, -2.0 * float(zeta))
        at = {W_: sympy.Rational(omega_h)}
        # the remainder is O(Ω⁴) ≈ 1e-8; the leading terms are 1e-4 … 1e-7
        for name, value in (
            ("period_error", numeric.period_error),
            ("damping_ratio", numeric.numerical_damping_ratio),
            ("frequency_ratio", numeric.numerical_frequency),
        ):
            expected = float(getattr(series, name).subs(at))
            assert float(value) == pytest.approx(expected, abs=2e-8), (zeta, name)


def test_accuracy_series_bad_input():
    with pytest.raises(InvalidParameterError, match="order"):
        symbolic.accuracy_series("rk4", order=0)
    with pytest.raises(InvalidParameterError, match="zeta"):
        symbolic.accuracy_series("rk4", zeta=1)
    with pytest.raises(InvalidParameterError, match="zeta"):
        symbolic.accuracy_series("rk4", zeta=k)


EXTREME_SAMPLES = [
    (1, -(10**16), -sympy.Rational(1, 100)),  # stiff: ω h = 1e8
    (sympy.Rational(1, 10**150), -(10**300), -(10**150)),  # tiny step, huge coefficients
    (10**100, -sympy.Rational(1, 10**200), -sympy.Rational(1, 10**100)),  # huge step
]


@pytest.mark.parametrize("method", _methods())
def test_numeric_amplification_matrix_at_extremes_against_exact(method):
    from dampstab import integrators

    for h, a_x, a_v in EXTREME_SAMPLES:
        exact = amplification_matrix(method, h, a_x, a_v)
        reference = np.array(exact.evalf(40).tolist(), dtype=float)
        numeric = integrators.amplification_matrix(method, float(h), float(a_x), float(a_v))
        # normwise (backward-stable) agreement: entries far below the largest one may
        # carry absolute errors of eps·max|G|
        scale = np.abs(reference).max()
        np.testing.assert_allclose(numeric, reference, rtol=1e-13, atol=1e-13 * scale)
