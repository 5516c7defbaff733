"""Tests of dampstab.integrators: the registry, the two faces of each integrator, references.

The generic checks (``check_*``) take an integrator object and use nothing but
the registry contract: its step, its metadata, its analysis hooks and its own
independent reference (``reference_amplification``, from the literature). They
are parametrized over every registered method and its ``examples``, and run on a
throwaway θ-method registered by a fixture, so a new integrator is tested by
adding the class and its registration only.
"""

from __future__ import annotations

import functools
import math
from dataclasses import FrozenInstanceError, dataclass
from typing import Any, ClassVar

import mpmath
import numpy as np
import pytest
from scipy.linalg import expm

from dampstab._validation import InvalidParameterError, UnknownMethodError
from dampstab.accuracy import analyze_step, max_stable_step, search_max_stable_step
from dampstab.integrators import (
    METHODS,
    Integrator,
    LinearOscillator,
    NewtonConvergenceError,
    amplification_matrix,
    get,
    method_parameters,
    register,
    solve_stage,
)
from dampstab.integrators._base import _keep_number
from dampstab.integrators._derive import exact_integrator
from dampstab.regimes import eigenvalues, propagator

NAMES = sorted(METHODS)
RK_NODEPY = {"heun": "Heun22", "midpoint": "Mid22", "rk4": "RK44"}


def _system_matrix(a_x: float, a_v: float) -> np.ndarray:
    return np.array([[0.0, 1.0], [a_x, a_v]])


def _cases():
    """``(name, params)`` for every registered method and each of its ``examples``."""
    return [(name, tuple(sorted(p.items()))) for name in NAMES for p in METHODS[name].examples]


CASES = _cases()


def _case_id(case):
    name, params = case
    return name + "".join(f"-{k}={v}" for k, v in params)


def _integrator(case) -> Integrator:
    name, params = case
    return get(name, **dict(params))


by_case = pytest.mark.parametrize("case", CASES, ids=[_case_id(c) for c in CASES])


# ---------------------------------------------------------------- the generic checks


@functools.cache
def _reference_function(integrator):
    """The class's literature G (``reference_amplification``, sympy, exact parameters),
    lambdified in ``(h, a_x, a_v)``."""
    import sympy

    h, a_x, a_v = sympy.symbols("h a_x a_v")
    g = exact_integrator(integrator).reference_amplification(h, a_x, a_v)
    assert g is not None, f"{integrator.name}: add a reference_amplification from the literature"
    return sympy.lambdify((h, a_x, a_v), sympy.ImmutableMatrix(g), modules="numpy")


def _reference(integrator, h, a_x, a_v):
    return np.array(_reference_function(integrator)(h, a_x, a_v), dtype=float)


SYSTEMS = [(-4.0, -0.4), (-1.0, 0.0), (-1.0, -3.0), (-4.0, -4.0), (0.0, -2.0), (2.0, 0.3)]


def check_metadata(it: Integrator) -> None:
    cls = type(it)
    assert METHODS[it.name] is cls
    assert isinstance(it.order, int) and it.order >= 1
    assert isinstance(cls.implicit, bool) and isinstance(cls.symplectic, bool)
    assert it.state_size == len(it.state_time_powers) in (2, 3, 4)
    assert it.force_evaluations >= 1 and it.linear_solves >= 0
    assert it.description
    assert isinstance(it.unconditionally_stable, bool)
    with pytest.raises(FrozenInstanceError):
        it.extra = 1  # type: ignore[attr-defined]


def check_amplification_matrix_matches_reference(it: Integrator, a_x: float, a_v: float) -> None:
    """The stepped G equals the class's own literature reference."""
    for h in (0.05, 0.7):
        expected = _reference(it, h, a_x, a_v)
        got = amplification_matrix(it, h, a_x, a_v)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-13 * np.abs(expected).max())


def check_amplification_matrix_vectorized_and_scale_free(it: Integrator) -> None:
    h = np.array([0.1, 0.5, 1.3])[:, None]
    a_x = np.array([-1.0, -9.0, -0.25, 0.0])
    a_v = np.array([-0.1, -6.0, 0.0, -1.0])
    g = amplification_matrix(it, h, a_x, a_v)
    k = it.state_size
    assert g.shape == (3, 4, k, k)
    for i in range(3):
        for j in range(4):
            np.testing.assert_allclose(g[i, j], amplification_matrix(it, h[i, 0], a_x[j], a_v[j]))
    # time rescaling t → s t leaves the dimensionless matrix unchanged: G(h/s, s² a_x, s a_v)
    s = 1e150
    scaled = amplification_matrix(it, 0.5 / s, -9.0 * s * s, -6.0 * s)
    powers = np.asarray(it.state_time_powers)
    back = scaled * float(s) ** (powers[None, :] - powers[:, None]).astype(float)
    np.testing.assert_allclose(
        back, amplification_matrix(it, 0.5, -9.0, -6.0), rtol=1e-13, atol=1e-15
    )


def check_time_stepping_reproduces_amplification_matrix(it: Integrator, a_x, a_v) -> None:
    """The simulator's face (start/step on arrays) agrees with G^n on the start state."""
    h, n = 0.2, 25
    problem = LinearOscillator(a_x, a_v)
    state = it.start(problem, np.array([1.0, 0.3]), np.array([-0.5, 2.0]), h)
    z0 = np.array(state)  # (k, 2): two independent initial conditions
    for _ in range(n):
        state = it.step(problem, state, h)
    expected = np.linalg.matrix_power(amplification_matrix(it, h, a_x, a_v), n) @ z0
    np.testing.assert_allclose(np.array(state), expected, rtol=1e-11, atol=1e-13)
    x, v = it.unpack(state)
    np.testing.assert_allclose(np.array([x, v]), expected[:2], rtol=1e-11, atol=1e-13)


def check_start_is_the_initial_state(it: Integrator) -> None:
    state = it.start(LinearOscillator(-2.0, -0.1), np.array([0.7]), np.array([-1.1]), 0.1)
    assert len(state) == it.state_size
    x, v = it.unpack(state)
    assert (x, v) == (0.7, -1.1)


def check_root_functions_are_the_eigenvalues_of_g(it: Integrator) -> None:
    """stability_function(λh) / multistep_roots(λh), where given, are eig(G)."""
    for h, a_x, a_v in [(0.3, -4.0, -0.4), (0.9, -1.0, -3.0), (0.2, -2.0, 0.0)]:
        z = eigenvalues(a_x, a_v) * h
        eig = np.sort_complex(np.linalg.eigvals(amplification_matrix(it, h, a_x, a_v)))
        r = it.stability_function(z)
        roots = it.multistep_roots(z)
        if r is not None:
            _assert_same_roots(r, eig)
        elif roots is not None:
            _assert_same_roots(np.concatenate(roots), eig)


def _assert_same_roots(got, expected):
    remaining = list(expected)
    for g in got:
        j = int(np.argmin([abs(g - e) for e in remaining]))
        assert abs(g - remaining[j]) <= 1e-12 * max(1.0, abs(g)), (got, expected)
        remaining.pop(j)


def check_unit_step_determinant_is_det_g(it: Integrator) -> None:
    p = np.array([-0.09, -4.0, -1e-4, 0.0, -30.0])
    q = np.array([-0.03, -0.5, 0.0, -1.0, -20.0])
    det = it.unit_step_determinant(p, q)
    if det is None:
        assert it.state_size != 2, "the determinant is derived for every k = 2 method"
        return
    np.testing.assert_allclose(
        det, np.linalg.det(it.unit_step_matrix(p, q)), rtol=1e-12, atol=1e-15
    )


def check_increment_polynomial_is_the_characteristic_polynomial_of_g_minus_i(it) -> None:
    """Linear-form coefficients of det(wI − (G̃ − I)) against np.poly of the step matrix."""
    c = it.increment_polynomial()
    if c is None:
        return  # not linear in (p, q): multi-stage methods (R(z)) and the like
    assert c.shape == (it.state_size + 1, 3)
    rng = np.random.default_rng(3)
    for _ in range(10):
        p, q = -(10 ** rng.uniform(-2, 1)), -(10 ** rng.uniform(-3, 1))
        g = it.unit_step_matrix(np.array(p), np.array(q))
        reference = np.poly(g - np.eye(g.shape[-1]))
        mine = (c[:, 0] + c[:, 1] * p + c[:, 2] * q)[::-1]
        np.testing.assert_allclose(mine / mine[0], reference, rtol=1e-10, atol=1e-12)


def _global_error(it, h, a_x, a_v, t_end=2.0):
    n = int(round(t_end / h))
    problem = LinearOscillator(a_x, a_v)
    state = it.start(problem, np.array([1.0]), np.array([0.0]), h)
    for _ in range(n):
        state = it.step(problem, state, h)
    x, v = it.unpack(state)
    exact = propagator(a_x, a_v, n * h) @ np.array([1.0, 0.0])
    return float(np.hypot(x[0] - exact[0], v[0] - exact[1]))


def check_observed_order_matches_declared(it: Integrator) -> None:
    a_x, a_v = -4.0, -0.6
    # local error of the principal roots: |g − e^{λh}| = O(h^{p+1})
    errors = []
    for h in (0.02, 0.01):
        r = analyze_step(it, h, a_x, a_v)
        errors.append(np.max(np.abs(r.principal - r.exact)))
    local_order = math.log2(errors[0] / errors[1]) - 1
    assert local_order == pytest.approx(it.order, abs=0.15)
    # global error of the time stepping (starters included): O(h^p)
    e1, e2 = _global_error(it, 0.02, a_x, a_v), _global_error(it, 0.01, a_x, a_v)
    assert math.log2(e1 / e2) == pytest.approx(it.order, abs=0.2)


def _mp_unit_step_matrix(it, p, q):
    """G̃ from the integrator's own step run in 50-digit mpmath (h = 1)."""
    with mpmath.workdps(50):
        problem = LinearOscillator(mpmath.mpf(p), mpmath.mpf(q))
        k = it.state_size
        cols = []
        for j in range(k):
            unit = tuple(mpmath.mpf(int(i == j)) for i in range(k))
            cols.append([float(c) for c in it.step(problem, unit, mpmath.mpf(1))])
    return np.array(cols).T


STIFF = [(1e8, 0.0), (1e8, 1.0), (1e4, 1e6), (3.0, 0.2)]


def check_amplification_matrix_accurate_at_stiff_steps(it: Integrator, omega_h, zeta) -> None:
    p, q = -(omega_h**2), -2.0 * zeta * omega_h
    expected = _mp_unit_step_matrix(it, p, q)
    got = it.unit_step_matrix(np.array(p), np.array(q))
    scale = np.abs(expected).max()
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12 * scale)


def check_linear_stage_is_one_solve(it: Integrator) -> None:
    calls = {"acceleration": 0, "solve": 0}

    class Counting(LinearOscillator):
        def acceleration(self, x, v):
            calls["acceleration"] += 1
            return super().acceleration(x, v)

        def solve(self, *args):
            calls["solve"] += 1
            return super().solve(*args)

    problem = Counting(-1.0, -0.1)
    state = it.start(problem, np.array([1.0]), np.array([0.0]), 0.1)
    calls.update(acceleration=0, solve=0)
    it.step(problem, state, 0.1)
    assert calls == {"acceleration": it.force_evaluations, "solve": it.linear_solves}, it.name


def check_stability_limit(it: Integrator) -> None:
    """The stability flag and closed form against the numeric boundary search."""
    a_x = np.array([-1.0, -4.0, -1.0, -1.0, 0.0])
    a_v = np.array([0.0, -0.4, -3.0, -2.0, -1.0])
    closed = it.closed_form_max_stable_step(a_x, a_v)
    searched = search_max_stable_step(it, a_x, a_v)
    if it.unconditionally_stable:
        assert np.all(np.isinf(closed)) and np.all(np.isinf(searched)), (closed, searched)
    elif closed is not None:
        np.testing.assert_allclose(closed, searched, rtol=1e-9)
    np.testing.assert_allclose(max_stable_step(it, a_x, a_v), searched, rtol=1e-9)


GENERIC_CHECKS = (
    check_metadata,
    check_start_is_the_initial_state,
    check_amplification_matrix_vectorized_and_scale_free,
    check_root_functions_are_the_eigenvalues_of_g,
    check_unit_step_determinant_is_det_g,
    check_increment_polynomial_is_the_characteristic_polynomial_of_g_minus_i,
    check_observed_order_matches_declared,
    check_linear_stage_is_one_solve,
    check_stability_limit,
)


# ---------------------------------------------------------------- registry


@by_case
def test_registry_metadata(case):
    it = _integrator(case)
    assert type(it).name == case[0] == it.name
    check_metadata(it)


def test_get_errors():
    with pytest.raises(UnknownMethodError, match="choose one of: .*rk4"):
        get("rk5")
    with pytest.raises(InvalidParameterError, match="unknown parameter gamma .*'hht'.*alpha"):
        get("hht", gamma=0.5)
    with pytest.raises(InvalidParameterError, match="accepted: none"):
        get("rk4", beta=0.1)


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("newmark", {"beta": -0.1}, r"beta must be in \[0, 1\]"),
        ("newmark", {"gamma": 1.5}, r"gamma must be in \[0, 1\]"),
        ("newmark", {"beta": float("nan")}, "beta must be finite"),
        ("newmark", {"beta": "x"}, "beta must be a number"),
        ("hht", {"alpha": 0.1}, r"alpha must be in \[-0.333333, 0\]"),
        ("hht", {"alpha": -0.34}, r"alpha must be in"),
        ("generalized_alpha", {"rho_inf": 1.01}, r"rho_inf must be in \[0, 1\]"),
    ],
)
def test_parameter_validation(name, params, match):
    with pytest.raises(InvalidParameterError, match=match):
        get(name, **params)


def test_derived_parameters():
    hht = get("hht", alpha=-0.3)
    assert hht.gamma == pytest.approx(0.8) and hht.beta == pytest.approx(1.69 / 4)
    for rho in (0.0, 0.5, 1.0):
        ga = get("generalized_alpha", rho_inf=rho)
        am, af = (2 * rho - 1) / (rho + 1), rho / (rho + 1)
        assert (ga.alpha_m, ga.alpha_f) == pytest.approx((am, af))
        assert ga.gamma == pytest.approx(0.5 - am + af)
        assert ga.beta == pytest.approx(0.25 * (1 - am + af) ** 2)
    assert get("newmark", gamma=0.6).order == 1 and get("newmark").order == 2


def test_method_parameters_accepts_every_form_of_a_selection():
    assert method_parameters(None) == {name: {} for name in METHODS}
    assert list(method_parameters(None)) == list(METHODS)  # registry order
    assert method_parameters("rk4") == {"rk4": {}}
    assert method_parameters(["verlet", "rk4"]) == {"verlet": {}, "rk4": {}}
    assert list(method_parameters(("rk4", "verlet"))) == ["rk4", "verlet"]  # the order given
    given = {"newmark": {"beta": 0.3}, "rk4": None, "verlet": {}}
    got = method_parameters(given)
    assert got == {"newmark": {"beta": 0.3}, "rk4": {}, "verlet": {}}
    got["newmark"]["beta"] = 0.4  # a new dict: the caller's mapping is not shared
    assert given["newmark"] == {"beta": 0.3}
    assert method_parameters([]) == {} and method_parameters({}) == {}


@pytest.mark.parametrize(
    ("methods", "error", "match"),
    [
        (["rk4", 3], InvalidParameterError, "methods must be names, got 3"),
        ({1: {}}, InvalidParameterError, "methods must be names, got 1"),
        (b"rk4", InvalidParameterError, "methods must be a method name"),
        (4, InvalidParameterError, "methods must be a method name"),
        (["rk5"], UnknownMethodError, "unknown method 'rk5'; choose one of: .*rk4"),
        ({"rk5": {}}, UnknownMethodError, "unknown method 'rk5'"),
        ("rk5", UnknownMethodError, "unknown method 'rk5'"),
        (["rk4", "verlet", "rk4"], InvalidParameterError, "method 'rk4' is given twice"),
        ({"newmark": 0.25}, InvalidParameterError, "parameters of method 'newmark' must be"),
    ],
)
def test_method_parameters_refuses(methods, error, match):
    with pytest.raises(error, match=match):
        method_parameters(methods)
    assert issubclass(error, ValueError)


def test_method_parameters_at_least_one():
    for empty in ([], (), {}):
        assert method_parameters(empty) == {}
        with pytest.raises(InvalidParameterError, match="at least one integrator"):
            method_parameters(empty, at_least_one=True)
    assert method_parameters("rk4", at_least_one=True) == {"rk4": {}}
    assert method_parameters(None, at_least_one=True) == {name: {} for name in METHODS}


# ------------------------------------------------------------ the generic checks on the registry


@by_case
@pytest.mark.parametrize(("a_x", "a_v"), SYSTEMS)
def test_amplification_matrix_matches_independent_derivation(case, a_x, a_v):
    check_amplification_matrix_matches_reference(_integrator(case), a_x, a_v)


@by_case
def test_amplification_matrix_vectorized_and_scale_free(case):
    check_amplification_matrix_vectorized_and_scale_free(_integrator(case))


@by_case
@pytest.mark.parametrize(("a_x", "a_v"), [(-4.0, -0.4), (-1.0, -3.0), (-4.0, -4.0)])
def test_time_stepping_reproduces_amplification_matrix(case, a_x, a_v):
    check_time_stepping_reproduces_amplification_matrix(_integrator(case), a_x, a_v)


@by_case
def test_start_is_the_initial_state(case):
    check_start_is_the_initial_state(_integrator(case))


@by_case
def test_root_functions_are_the_eigenvalues_of_g(case):
    check_root_functions_are_the_eigenvalues_of_g(_integrator(case))


@by_case
def test_unit_step_determinant_is_det_g(case):
    check_unit_step_determinant_is_det_g(_integrator(case))


@by_case
def test_increment_polynomial_is_the_characteristic_polynomial_of_g_minus_i(case):
    check_increment_polynomial_is_the_characteristic_polynomial_of_g_minus_i(_integrator(case))


@by_case
def test_observed_order_matches_declared(case):
    check_observed_order_matches_declared(_integrator(case))


@by_case
@pytest.mark.parametrize(("omega_h", "zeta"), STIFF)
def test_amplification_matrix_accurate_at_stiff_steps(case, omega_h, zeta):
    check_amplification_matrix_accurate_at_stiff_steps(_integrator(case), omega_h, zeta)


@by_case
def test_linear_stage_is_one_solve(case):
    check_linear_stage_is_one_solve(_integrator(case))


@by_case
def test_stability_limit_flag_and_closed_form_against_the_search(case):
    check_stability_limit(_integrator(case))


def test_every_registered_class_brings_its_reference_and_examples():
    for name, cls in METHODS.items():
        assert cls.examples and all(isinstance(p, dict) for p in cls.examples), name
        _reference_function(get(name, **cls.examples[0]))


# ---------------------------------------------------------------- Runge–Kutta against nodepy


@pytest.mark.parametrize("name", sorted(RK_NODEPY))
def test_runge_kutta_tableau_and_stability_polynomial_match_nodepy(name):
    import nodepy.runge_kutta_method as rkm

    ref = rkm.loadRKM(RK_NODEPY[name])
    it = get(name)
    s = len(it.tableau_b)
    a = np.zeros((s, s))
    for i, row in enumerate(it.tableau_a):
        a[i, : len(row)] = row
    np.testing.assert_allclose(a, np.array(ref.A, dtype=float), atol=1e-16)
    np.testing.assert_allclose(it.tableau_b, np.array(ref.b, dtype=float), atol=1e-16)
    numerator, denominator = ref.stability_function()
    np.testing.assert_allclose(
        it.stability_polynomial(), np.array(numerator.coeffs[::-1], dtype=float), rtol=1e-14
    )
    assert np.allclose(np.array(denominator.coeffs, dtype=float), [1.0])
    # G = R(hA) for the polynomial, and = nodepy's propagation matrix to 1e-13
    for h, (a_x, a_v) in [(0.3, (-4.0, -0.4)), (1.1, (-1.0, -3.0)), (0.01, (-100.0, 0.0))]:
        a_mat = h * _system_matrix(a_x, a_v)
        poly = sum(
            c * np.linalg.matrix_power(a_mat, j) for j, c in enumerate(it.stability_polynomial())
        )
        g = amplification_matrix(name, h, a_x, a_v)
        np.testing.assert_allclose(g, poly, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(
            g,
            ref.__num__().propagation_matrix(_system_matrix(a_x, a_v), h),
            rtol=1e-13,
            atol=1e-14,
        )


def test_bdf2_principal_root_continues_the_exponential():
    it = get("bdf2")
    z = np.array([-1e-4 + 1e-3j, -0.1, -0.05 + 0.1j])
    principal, spurious = it.multistep_roots(z)
    np.testing.assert_allclose(principal, np.exp(z), rtol=0.01)
    assert np.all(np.abs(spurious - 1 / 3) < 0.2)


def test_newmark_with_gamma_above_half_is_first_order():
    it = get("newmark", beta=0.3025, gamma=0.6)
    e1, e2 = _global_error(it, 0.02, -4.0, -0.6), _global_error(it, 0.01, -4.0, -0.6)
    assert math.log2(e1 / e2) == pytest.approx(1.0, abs=0.15)


# ---------------------------------------------------------------- symbolic stepping


def test_step_is_plain_arithmetic_for_sympy():
    import sympy as sp

    h, ax, av = sp.symbols("h a_x a_v")
    for name, params in [
        ("trapezoidal", {}),
        ("hht", {"alpha": sp.Rational(-1, 10)}),
        ("bdf2", {}),
        ("rk4", {}),
        ("symplectic_euler_implicit_damping", {}),
    ]:
        it = get(name, **params)
        k = it.state_size
        problem = LinearOscillator(ax, av)
        cols = [
            it.step(problem, tuple(sp.Integer(int(i == j)) for i in range(k)), h) for j in range(k)
        ]
        g = sp.Matrix([[cols[j][i] for j in range(k)] for i in range(k)])
        values = {h: sp.Rational(3, 10), ax: -4, av: sp.Rational(-2, 5)}
        numeric = np.array(g.subs(values).evalf(), dtype=float)
        np.testing.assert_allclose(
            numeric, amplification_matrix(name, 0.3, -4.0, -0.4, **params), rtol=1e-12, atol=1e-14
        )


# ---------------------------------------------------------------- non-linear problems


class Pendulum:
    """x'' = −sin x − c v with exact Jacobians (dense, tiny)."""

    linear = False

    def __init__(self, c=0.1, jacobian_sign=1.0):
        self.c, self.sign = c, jacobian_sign

    def acceleration(self, x, v):
        return -np.sin(x) - self.c * v

    def solve(self, x, v, cx, cv, rhs):
        return rhs / (1 + self.sign * (cx * np.cos(x) + cv * self.c))


@by_case
def test_nonlinear_problem_converges_to_reference(case):
    from scipy.integrate import solve_ivp

    it = _integrator(case)
    problem = Pendulum()
    h, n = 0.01, 100
    state = it.start(problem, np.array([1.0]), np.array([0.0]), h)
    for _ in range(n):
        state = it.step(problem, state, h)
    x, v = it.unpack(state)
    ref = solve_ivp(
        lambda t, y: [y[1], -math.sin(y[0]) - 0.1 * y[1]],
        (0, n * h),
        [1.0, 0.0],
        rtol=1e-12,
        atol=1e-12,
    ).y[:, -1]
    tol = 1e-2 if it.order == 1 else 1e-4
    assert abs(x[0] - ref[0]) < tol and abs(v[0] - ref[1]) < tol


def test_newton_iterates_to_tolerance_and_reports_failure():
    problem = Pendulum()
    y = solve_stage(problem, np.array([1.0]), np.array([0.0]), 0.25, 0.5)
    x1 = 1.0 + 0.25 * y
    assert abs(y[0] - (-math.sin(x1[0]) - 0.1 * 0.5 * y[0])) < 1e-12
    with pytest.raises(NewtonConvergenceError, match="reduce the time step"):
        solve_stage(Pendulum(jacobian_sign=-1.0), np.array([1.0]), np.array([0.0]), 4.0, 2.0)
    assert issubclass(NewtonConvergenceError, RuntimeError)
    assert not issubclass(NewtonConvergenceError, ValueError)


class FactorizedCubic:
    """``x'' = −k x³``, offering a factorized Newton matrix (counted) besides ``solve``."""

    linear = False

    def __init__(self, k):
        self.k, self.factorizations = k, 0

    def acceleration(self, x, v):
        return -self.k * x**3

    def solve(self, x, v, cx, cv, rhs):
        return rhs / (1 + cx * 3 * self.k * x**2)

    def factorization(self, x, v, cx, cv):
        self.factorizations += 1
        pivot = 1 + cx * 3 * self.k * x**2
        return lambda rhs: rhs / pivot


class PlainCubic(FactorizedCubic):
    factorization = None  # the same problem without it: plain Newton


@pytest.mark.parametrize("k, cx", [(1.0, 0.01), (50.0, 0.5), (2000.0, 3.0)])
def test_frozen_newton_matrix_reaches_the_same_root(k, cx):
    from scipy.optimize import brentq

    x_pred = np.array([1.3])
    reference = brentq(lambda y: -k * (x_pred[0] + cx * y) ** 3 - y, -1e9, 1e9, xtol=1e-300)
    frozen, plain = FactorizedCubic(k), PlainCubic(k)
    y = solve_stage(frozen, x_pred, np.zeros(1), cx, 0.0)
    y_plain = solve_stage(plain, x_pred, np.zeros(1), cx, 0.0)
    assert y[0] == pytest.approx(reference, rel=1e-11, abs=1e-11)
    assert y_plain[0] == pytest.approx(reference, rel=1e-11, abs=1e-11)
    assert frozen.factorizations >= 1 and plain.factorizations == 0


def test_frozen_newton_matrix_is_kept_near_the_root_and_refreshed_far_from_it():
    class Counted(FactorizedCubic):
        def __init__(self, k):
            super().__init__(k)
            self.evaluations = 0

        def acceleration(self, x, v):
            self.evaluations += 1
            return super().acceleration(x, v)

    near = Counted(1.0)  # quadratic convergence from the start: the matrix is kept
    solve_stage(near, np.array([1.0]), np.zeros(1), 0.01, 0.0)
    # (kept after two updates in a row contracted by 4×: the third factorization is kept)
    assert near.factorizations == 3 < near.evaluations
    far = Counted(2000.0)  # Newton's linear phase far from the root: refreshed at each update
    solve_stage(far, np.array([1.3]), np.zeros(1), 3.0, 0.0)
    assert far.factorizations > far.evaluations / 2


class StaleCubic(FactorizedCubic):
    """A factorization that is exact on first use and, reused, steps the wrong way (three
    times too far) -- not a fixed linear map, so outside the contract, and it fools the
    rate estimates; the updates of the kept matrix that do not contract must be rejected
    (without that guard the stages below stop 4e-3 and 1e-6 off the root)."""

    def factorization(self, x, v, cx, cv):
        exact = super().factorization(x, v, cx, cv)
        uses = []

        def solve(rhs):
            uses.append(True)
            return exact(rhs) if len(uses) == 1 else -3.0 * exact(rhs)

        return solve


@pytest.mark.parametrize("k, cx", [(50.0, 0.5), (2000.0, 3.0)])
def test_growing_updates_of_a_frozen_matrix_are_rejected(k, cx):
    from scipy.optimize import brentq

    x_pred = np.array([1.3])
    reference = brentq(lambda y: -k * (x_pred[0] + cx * y) ** 3 - y, -1e9, 1e9, xtol=1e-300)
    problem = StaleCubic(k)
    y = solve_stage(problem, x_pred, np.zeros(1), cx, 0.0)
    assert abs(cx * (y[0] - reference)) <= 1e-12 * abs(x_pred[0])  # the documented test
    assert problem.factorizations >= 3  # refactorized after the rejected updates


class _Scalar:
    """A scalar stage problem from an acceleration and its slope, with a factorization."""

    linear = False

    def __init__(self, accel, slope, factorized=True):
        self.accel, self.slope = accel, slope
        if not factorized:
            self.factorization = None

    def acceleration(self, x, v):
        return self.accel(x)

    def solve(self, x, v, cx, cv, rhs):
        return rhs / (1 - cx * self.slope(x))

    def factorization(self, x, v, cx, cv):
        pivot = 1 - cx * self.slope(x)
        return lambda rhs: rhs / pivot


def test_first_kept_update_stops_like_newton_across_a_kink():
    """(From a review) slopes −1e4, −1000 and −0.001 with the root 1e-6 past the kink at
    x = 1: the ratio of the first kept update to the Newton update before it said nothing
    about the kept matrix, and the stage stopped 1e6·rtol off the root."""
    offset = 0.5 + 1e-6 * 1.001

    def accel(x):
        return np.where(
            x > 1,
            offset - 0.001 * (x - 1),
            np.where(x > -1, offset - 1000 * (x - 1), offset + 2000 - 1e4 * (x + 1)),
        )

    def slope(x):
        return np.where(x > 1, -0.001, np.where(x > -1, -1000.0, -1e4))

    root = 0.5 + 1e-6  # y = a(0.5 + y): on the soft side, x = 1 + 1e-6
    assert accel(np.array([0.5 + root]))[0] == pytest.approx(root, rel=1e-12)
    for factorized in (True, False):
        problem = _Scalar(accel, slope, factorized)
        y = solve_stage(problem, np.array([0.5]), np.zeros(1), 1.0, 0.0, guess=np.array([-100.0]))
        assert abs(y[0] - root) <= 1e-12 * 1.0


def test_one_lucky_rate_far_from_the_root_does_not_keep_the_matrix():
    """(From a review) a = −k sin x: a Newton ratio of 0.23 at the second update, far from
    the root, kept the matrix and the stage failed (or found another root) where Newton
    converges in 12 evaluations."""
    k, cx, x0 = 7.644740515133426, 0.5846813769558022, -7.060448569377218
    plain = _Scalar(lambda x: -k * np.sin(x), lambda x: -k * np.cos(x), factorized=False)
    kept = _Scalar(lambda x: -k * np.sin(x), lambda x: -k * np.cos(x))
    y_plain = solve_stage(plain, np.array([x0]), np.zeros(1), cx, 0.0)
    y = solve_stage(kept, np.array([x0]), np.zeros(1), cx, 0.0)
    assert y[0] == pytest.approx(y_plain[0], rel=1e-11)
    assert y[0] == pytest.approx(-k * math.sin(x0 + cx * y[0]), rel=1e-11)  # a root


@pytest.mark.parametrize(
    "k, cx, x0",
    [
        # (from a review) Newton converges in 48 evaluations; kept matrices spent the budget
        (3592.949485292557, 0.7357984211915063, -2.5393015969638792),
        # (from a review) a kept matrix stopped on |dy|: 1.02 rtol off, Newton 3e-18
        (165.16194353140654, 7.423448329746601, 0.02474972645951068),
    ],
)
def test_kept_matrix_meets_the_budget_and_the_tolerance_where_newton_does(k, cx, x0):
    from scipy.optimize import brentq

    def f(y):
        return -k * (x0 + cx * y) ** 3 - y

    bracketed = brentq(f, -1e12, 1e12, xtol=1e-300)  # f decreases: one root, bracketed
    with mpmath.workdps(40):  # refined at 40 digits from there
        root = float(mpmath.findroot(f, mpmath.mpf(bracketed)))
    assert -k * (x0 + cx * root) ** 3 - root == pytest.approx(0.0, abs=1e-9 * abs(root))
    y = solve_stage(FactorizedCubic(k), np.array([x0]), np.zeros(1), cx, 0.0)
    assert abs(cx * (y[0] - root)) <= 1e-12 * abs(x0)  # the documented test: on the state


def test_kept_matrix_converges_wherever_newton_does_and_as_accurately():
    from scipy.optimize import brentq

    rng = np.random.default_rng(12)
    checked = 0
    for _ in range(400):
        k, cx = 10 ** rng.uniform(-1, 4), 10 ** rng.uniform(-3, 1)
        x0 = rng.choice([-1.0, 1.0]) * 10 ** rng.uniform(-2, 0.5)
        try:
            solve_stage(PlainCubic(k), np.array([x0]), np.zeros(1), cx, 0.0)
        except NewtonConvergenceError:
            continue
        root = brentq(
            lambda y, k=k, x0=x0, cx=cx: -k * (x0 + cx * y) ** 3 - y, -1e12, 1e12, xtol=1e-300
        )
        y = solve_stage(FactorizedCubic(k), np.array([x0]), np.zeros(1), cx, 0.0)
        assert abs(cx * (y[0] - root)) <= 1e-12 * abs(x0), (k, cx, x0)
        checked += 1
    assert checked > 350


def test_exact_propagator_reference_is_expm():
    # guards the reference used above
    np.testing.assert_allclose(
        propagator(-4.0, -0.4, 0.3), expm(0.3 * _system_matrix(-4.0, -0.4)), rtol=1e-13
    )


# ---------------------------------------------------------------- the g − 1 hooks


@functools.cache
def _mp_reference_stability_function(it):
    """``R(z)`` of the class's literature G in mpmath, if ``G = R(hA)`` (k = 2), else None.

    ``G = R(A)`` at ``h = 1`` iff ``G = G_xx I + G_xv A`` and ``R(z) = G_xx + z G_xv`` at
    ``a_x = z² − a_v z`` does not depend on ``a_v``."""
    import sympy

    if it.state_size != 2:
        return None
    z, a_x, a_v = sympy.symbols("z a_x a_v")
    g = sympy.Matrix(exact_integrator(it).reference_amplification(sympy.Integer(1), a_x, a_v))
    commuting = g - (g[0, 0] * sympy.eye(2) + g[0, 1] * sympy.Matrix([[0, 1], [a_x, a_v]]))
    if any(sympy.cancel(e) != 0 for e in commuting):
        return None
    r = sympy.cancel((g[0, 0] + z * g[0, 1]).subs(a_x, z**2 - a_v * z))
    return None if a_v in r.free_symbols else sympy.lambdify(z, r, modules="mpmath")


def _mp_reference_principal_root(it, zz):
    """The root of the literature G nearest ``e^z`` (60 digits) for a (complex) system
    with the eigenvalues ``z`` and ``2z`` (well separated: no near-defective pair)."""
    import sympy

    h, a_x, a_v = sympy.symbols("h a_x a_v")
    g = sympy.lambdify(
        (h, a_x, a_v), exact_integrator(it).reference_amplification(h, a_x, a_v), modules="mpmath"
    )
    with mpmath.workdps(60):
        other = 2 * zz
        matrix = mpmath.matrix(g(1, -zz * other, zz + other))
        roots = mpmath.eig(matrix, left=False, right=False)
        return min(roots, key=lambda r: abs(r - mpmath.exp(zz)))


def check_increments_and_modulus_excess_match_mpmath_at_tiny_steps(it: Integrator) -> None:
    """R(z) − 1, |R(z)|² − 1 and a multistep principal root − 1 to full relative accuracy
    where R(z) itself rounds to 1 (z = 1e-17 … 1e-3 on rays from damped to undamped),
    against the class's literature G in mpmath."""
    z = np.array(
        [
            r * np.exp(1j * t)
            for r in (1e-17, 1e-9, 1e-3)
            for t in (np.pi / 2, 0.6 * np.pi, 0.9 * np.pi, np.pi)
        ]
    )
    increment = it.stability_function_increment(z)
    multistep = it.multistep_roots(z) is not None
    if increment is None and not multistep:
        assert _mp_reference_stability_function(it) is None, "G = R(hA) but no R(z) derived"
        return
    reference_r = _mp_reference_stability_function(it)
    with mpmath.workdps(50):
        for k, zk in enumerate(z):
            zz = mpmath.mpc(zk.real, zk.imag)
            if multistep:
                exact = _mp_reference_principal_root(it, zz) - 1
                got = complex(it.multistep_increment(zk))
            else:
                value = reference_r(zz)
                exact = value - 1
                got = complex(increment[k])
                if hasattr(it, "stability_polynomial"):  # the increment uses the float r_j
                    r_float = [mpmath.mpf(x) for x in it.stability_polynomial()]
                    exact = mpmath.polyval(r_float[::-1], zz) - 1
                excess = abs(value) ** 2 - 1
                got_excess = float(it.stability_modulus_excess(zk))
                assert abs(got_excess - excess) <= 1e-13 * abs(excess) + 1e-300, (it, zk)
            assert abs(got - complex(exact)) <= 1e-14 * abs(exact), (it, zk, got, exact)


@by_case
def test_increments_and_modulus_excess_match_mpmath_at_tiny_steps(case):
    check_increments_and_modulus_excess_match_mpmath_at_tiny_steps(_integrator(case))


# -------------------------------------------------------- a new integrator: class + registration


@dataclass(frozen=True)
class ThetaMethod(Integrator):
    """The θ-method on the first-order system (defined here only: the throwaway integrator).

    ``y₁ = y₀ + h((1 − θ) f(y₀) + θ f(y₁))``: with ``y = a(x₁, v₁)`` the stage is
    ``x̃ = x + h v + h²θ(1 − θ) a₀``, ``ṽ = v + h(1 − θ) a₀``, ``cx = h²θ²``, ``cv = hθ``.
    A-stable for θ ≥ ½ (Hairer & Wanner II, §IV.3); first order for θ ≠ ½.
    """

    theta: float = 0.75

    name: ClassVar[str] = "theta_method_test_only"
    description: ClassVar[str] = "theta method (test only)"
    order: ClassVar[int] = 1
    implicit: ClassVar[bool] = True
    force_evaluations: ClassVar[int] = 2
    linear_solves: ClassVar[int] = 1
    unconditionally_stable: ClassVar[bool] = True
    #: the predictor x̃ = x + h v + … cancels against h²θ²y at stiff steps (the generic
    #: check_amplification_matrix_accurate_at_stiff_steps fails without it)
    collected_unit_step: ClassVar[bool] = True
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({}, {"theta": 0.6})

    def __post_init__(self) -> None:
        object.__setattr__(self, "theta", _keep_number(self.theta, "theta", 0.5, 1.0))

    def step(self, problem, state, h):
        x, v = state
        theta = self.theta
        a0 = problem.acceleration(x, v)
        x_tilde = x + h * v + (h * h * theta * (1 - theta)) * a0
        v_tilde = v + (h * (1 - theta)) * a0
        y = solve_stage(
            problem, x_tilde, v_tilde, h * h * theta * theta, h * theta, linearize_at=(x, v)
        )
        return (x_tilde + (h * h * theta * theta) * y, v_tilde + (h * theta) * y)

    def reference_amplification(self, h, a_x, a_v):
        """``G = (I − θhA)⁻¹(I + (1 − θ)hA)`` (Hairer & Wanner II, §IV.3)."""
        import sympy

        a = sympy.Matrix([[0, 1], [a_x, a_v]])
        return (sympy.eye(2) - self.theta * h * a).inv() * (sympy.eye(2) + (1 - self.theta) * h * a)


@pytest.fixture
def theta_method():
    register(ThetaMethod)
    try:
        yield ThetaMethod
    finally:
        del METHODS[ThetaMethod.name]


def test_a_new_integrator_is_one_class_and_its_registration(theta_method):
    """Every generic check passes on a method defined and registered here, with nothing
    else added: its analysis (R(z), increments, determinant) is derived from its step."""
    for params in theta_method.examples:
        it = get(theta_method.name, **params)
        for check in GENERIC_CHECKS:
            check(it)
        for a_x, a_v in SYSTEMS:
            check_amplification_matrix_matches_reference(it, a_x, a_v)
        for a_x, a_v in [(-4.0, -0.4), (-1.0, -3.0)]:
            check_time_stepping_reproduces_amplification_matrix(it, a_x, a_v)
        for omega_h, zeta in STIFF:
            check_amplification_matrix_accurate_at_stiff_steps(it, omega_h, zeta)
        check_increments_and_modulus_excess_match_mpmath_at_tiny_steps(it)
        # derived with θ as a symbol: R(z) = (1 + (1 − θ)z)/(1 − θz)
        r = it.rational_stability_function()
        theta = it.theta
        np.testing.assert_allclose(r.numerator, (1.0, 1 - theta), rtol=1e-15)
        np.testing.assert_allclose(r.denominator, (1.0, -theta), rtol=1e-15)
    assert theta_method.name not in NAMES  # the parametrized tests never saw it


# ---------------------------------------------------------------- why the closed forms stay


def _mp_spectral_radius(it, h, a_x, a_v):
    """ρ(G) of the integrator's own step in 320-digit mpmath (unit states of LinearOscillator;
    ``ρ − 1`` is ~1e-209 a relative 1e-9 off the limit at ζ = 1e-100)."""
    with mpmath.workdps(320):
        hh = mpmath.mpf(h)
        problem = LinearOscillator(mpmath.mpf(a_x) * hh * hh, mpmath.mpf(a_v) * hh)
        k = it.state_size
        columns = [
            it.step(problem, tuple(mpmath.mpf(int(i == j)) for i in range(k)), mpmath.mpf(1))
            for j in range(k)
        ]
        g = mpmath.matrix([[columns[j][i] for j in range(k)] for i in range(k)])
        return max(abs(r) for r in mpmath.eig(g, left=False, right=False))


@pytest.mark.parametrize("name", ["forward_euler", "heun", "midpoint"])
@pytest.mark.parametrize("zeta", [1e-30, 1e-100])
def test_closed_form_limit_where_the_boundary_search_cannot_reach(name, zeta):
    """Nearly undamped, these are stable only below ``ωh ≈ 2ζ`` (Heun: ``∛(8ζ)``), far below
    the start of the numeric search's scan, which reports 0; the closed form (ray root) is
    the boundary of the step's own spectral radius in 320-digit arithmetic."""
    it = get(name)
    a_x, a_v = np.array([-1.0]), np.array([-2.0 * zeta])
    closed = float(it.closed_form_max_stable_step(a_x, a_v)[0])
    assert float(search_max_stable_step(it, a_x, a_v)[0]) == 0.0 < closed
    assert _mp_spectral_radius(it, closed * (1 - 1e-9), -1.0, -2.0 * zeta) <= 1
    assert _mp_spectral_radius(it, closed * (1 + 1e-9), -1.0, -2.0 * zeta) > 1


CLOSED_FORM_LIMITS = [
    name
    for name in NAMES
    if not METHODS[name].unconditionally_stable
    and get(name).closed_form_max_stable_step(np.array([-1.0]), np.array([-0.1])) is not None
]


@pytest.mark.parametrize("name", CLOSED_FORM_LIMITS)
def test_closed_form_limit_is_the_search_at_a_fraction_of_its_cost(name):
    """Where the search reaches, the closed forms (symplectic Euler, Newmark, the ray roots)
    agree with it to rounding: they stay for speed (10⁴ systems: under 10 ms against
    2-4 s for the search, measured), not accuracy."""
    rng = np.random.default_rng(7)
    a_x, a_v = -(10 ** rng.uniform(-4, 4, 200)), -(10 ** rng.uniform(-4, 4, 200))
    it = get(name)
    np.testing.assert_allclose(
        it.closed_form_max_stable_step(a_x, a_v),
        search_max_stable_step(it, a_x, a_v),
        rtol=1e-12,
    )


@pytest.mark.parametrize("name", [n for n in NAMES if METHODS[n].collected_unit_step])
def test_collected_unit_step_where_stepping_the_unit_states_cancels(name):
    """The float step applied to the unit states loses entries (relative to each entry: at
    ``ωh = 1e8`` undamped or ``ωh = 1e4``, ``ζ = 1e8``) in predictor–corrector forms and in
    ``v₁ = v + h y``; the derived, collected G̃ keeps every entry to a few ulps."""
    it = get(name)
    worst_stepped = 0.0
    for p, q in [(-1e16, 0.0), (-1e8, -2e12)]:
        p, q = np.array(p), np.array(q)
        expected = _mp_unit_step_matrix(it, float(p), float(q))
        problem = LinearOscillator(p[..., None], q[..., None])
        stepped = np.stack(it.step(problem, tuple(np.eye(2)), 1.0), axis=-2)
        size = np.where(expected == 0, 1.0, np.abs(expected))
        worst_stepped = max(worst_stepped, float(np.max(np.abs(stepped - expected) / size)))
        assert np.max(np.abs(it.unit_step_matrix(p, q) - expected) / size) <= 1e-14
    assert worst_stepped > 1e-6


def test_bdf2_root_formulas_where_the_eigenvalues_of_g_lose_the_increment():
    """BDF2's principal root − 1 from its closed form (``multistep_increment``) is exact to
    1e-14 at ``z = 1e-9``; the same from the eigenvalues of the derived G̃ keeps only
    ~√eps of it (four roots of ``I + O(z)``)."""
    it = get("bdf2")
    zz = 1e-9 * np.exp(0.6j * np.pi)
    a_x, a_v = -(abs(zz) ** 2), 2 * zz.real  # the system with eigenvalues z, z̄ (h = 1)
    with mpmath.workdps(50):
        exact = complex(_mp_reference_principal_root(it, mpmath.mpc(zz.real, zz.imag)) - 1)
    closed = complex(it.multistep_increment(np.array(zz)))
    eig = np.linalg.eigvals(it.unit_step_matrix(np.array(a_x), np.array(a_v)))
    from_matrix = eig[np.argmin(np.abs(eig - np.exp(zz)))] - 1
    assert abs(closed - exact) <= 1e-14 * abs(exact)
    assert abs(from_matrix - exact) > 1e-6 * abs(exact)
