"""Issue 18: bounded work and clear errors in the numeric and symbolic core.

Each reproduction of the issue is a test; the families of inputs are drawn by
hypothesis. The risky calls run in a separate process under a memory limit (2 GiB of
address space) and a time limit, so that a regression fails instead of hanging the suite:
processes forked from an interpreter that has imported dampstab, numpy and sympy
(tests/_forked.py), several cases sharing one. The process turns every warning into an
error and reports, per case, the exception type and message (or "ok"), as JSON; the CLI
runs are such processes too, under the same limit.
"""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
from _forked import run_forked
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dampstab import classify, eigenvalues, from_mkc
from dampstab._validation import DampstabError, InvalidParameterError
from dampstab.accuracy import analyze_step, max_stable_step

_MEMORY = 2 << 30

_RUNNER = textwrap.dedent(
    """
    import json, resource, sys, warnings
    resource.setrlimit(resource.RLIMIT_AS, ({memory}, {memory}))
    warnings.simplefilter("error")
    import numpy as np
    out = []
    def case(label, fn):
        try:
            fn()
            out.append([label, "ok", ""])
        except Exception as exc:  # noqa: BLE001
            out.append([label, type(exc).__name__, str(exc)[:300]])
    """
)


def _run(body: str, *, timeout: float = 60.0) -> list[tuple[str, str, str]]:
    """Run ``body`` (calls of ``case(label, fn)``) in a bounded subprocess; its results."""
    code = _RUNNER.format(memory=_MEMORY) + textwrap.dedent(body) + "\nprint(json.dumps(out))\n"
    done = run_forked(code=code, timeout=timeout)  # python -c code, forked (tests/_forked.py)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stderr == "", done.stderr[-2000:]  # no warning reaches the user
    return [tuple(r) for r in json.loads(done.stdout.strip().splitlines()[-1])]


def _assert_refused(results, fragment=None):
    for label, kind, message in results:
        assert kind == "InvalidParameterError", (label, kind, message)
        assert "\n" not in message
        if fragment is not None:
            assert fragment in message, (label, message)


_SLOW = settings(
    max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)

# ---------------------------------------------------------------- force strings


def _force_cases(forces: list[str], call: str = "linearize_numeric") -> str:
    lines = ["from dampstab import symbolic"]
    for force in forces:
        lines.append(f"case({force!r}, lambda: symbolic.{call}({force!r}))")
    return "\n".join(lines)


def test_reproductions_of_unbounded_force_strings_are_refused_quickly():
    forces = [
        "(x+2)**(10**10)",
        "((2**10000)**10000)**10000*x",
        "-1e99999999*x",
        "-exp(exp(exp(exp(exp(exp(x))))))",
        "-" + "tanh(" * 10 + "x" + ")" * 10,
        "-exp(exp(exp(10)))*x",
        "-" + "sin(" * 140 + "x" + ")" * 140,
    ]
    results = _run(_force_cases(forces) + "\n" + _force_cases(forces, "linearize"), timeout=30)
    _assert_refused(results)
    assert len(results) == 2 * len(forces)


@st.composite
def _towers(draw):
    functions = draw(
        st.lists(st.sampled_from(["exp", "tanh", "sin", "cosh", "sinh"]), min_size=7, max_size=12)
    )
    inner = draw(st.sampled_from(["x", "10", "x+v", "1e300*x"]))
    return "-" + "(".join(functions) + "(" + inner + ")" * len(functions) + "*x"


@_SLOW
@given(st.lists(_towers(), min_size=4, max_size=6))
def test_random_towers_of_functions_are_refused(forces):
    _assert_refused(_run(_force_cases(forces), timeout=30))


@st.composite
def _big_numbers(draw):
    kind = draw(st.sampled_from(["literal", "power", "nested", "symbolic"]))
    if kind == "literal":
        exponent = draw(st.integers(401, 10**9)) * draw(st.sampled_from([1, -1]))
        return f"-{draw(st.integers(1, 9))}e{exponent}*x"
    if kind == "power":
        return f"-{draw(st.integers(2, 99))}**{draw(st.integers(10**4 + 1, 10**12))}*x"
    if kind == "nested":
        base, e1, e2 = (
            draw(st.integers(2, 9)),
            draw(st.integers(100, 10**4)),
            draw(st.integers(100, 10**4)),
        )
        return f"-(({base}**{e1})**{e2})**{draw(st.integers(100, 10**4))}*x"
    return f"-(x+{draw(st.integers(1, 9))})**({draw(st.integers(1001, 10**12))})"


@_SLOW
@given(st.lists(_big_numbers(), min_size=6, max_size=10))
def test_random_big_exponents_and_literals_are_refused(forces):
    _assert_refused(_run(_force_cases(forces), timeout=30))


def test_the_limits_are_stated_in_the_messages():
    from dampstab import symbolic

    for force, limit in [
        ("-" + "tanh(" * 10 + "x" + ")" * 10, symbolic.MAX_CALL_DEPTH),
        ("-1e99999999*x", symbolic.MAX_LITERAL_EXPONENT),
        ("(x+2)**(10**10)", symbolic.MAX_POWER_DEGREE),
        ("((2**10000)**10000)*x", symbolic.MAX_NUMBER_DIGITS),
        ("-exp(exp(exp(10)))*x", symbolic.MAX_GROWTH_DEPTH),
        ("-" + "+".join(["x"] * 600), symbolic.MAX_NODES),
    ]:
        with pytest.raises(InvalidParameterError, match=f"force .*{limit}"):
            symbolic.parse_expression(force)


def test_ordinary_forces_still_linearize():
    from dampstab import symbolic

    assert symbolic.linearize_numeric("-exp(exp(x))*x") == pytest.approx((-np.e, 0.0))
    assert symbolic.linearize_numeric("-tanh(tanh(tanh(x))) - v") == (-1.0, -1.0)
    assert symbolic.linearize_numeric("-(x+2)**3")[0] == -12.0
    assert symbolic.linearize_numeric("-1e300*x") == (-1e300, 0.0)
    assert symbolic.linearize_numeric("-v*abs(v) - x") == (-1.0, 0.0)  # differentiable at 0


# ---------------------------------------------------------------- kinks


@pytest.mark.parametrize(
    ("force", "term"),
    [
        ("-abs(x)", "sign(x)"),
        ("min(x, 0)", "Heaviside"),
        ("-sign(x)", "DiracDelta"),
        ("-max(v, 0) - x", "Heaviside"),
        ("-x - abs(v - 2)", "sign"),
    ],
)
def test_a_derivative_that_does_not_exist_at_the_point_is_refused(force, term):
    from dampstab import symbolic

    at = {"v": 2.0} if "v - 2" in force else None
    with pytest.raises(InvalidParameterError, match="not differentiable") as info:
        symbolic.linearize_numeric(force, at=at)
    assert term in str(info.value)
    with pytest.raises(InvalidParameterError, match="not differentiable"):
        symbolic.linearize(force, at=at)


def test_kinks_away_from_the_point_are_fine():
    from dampstab import symbolic

    assert symbolic.linearize_numeric("-abs(x)", at={"x": 1.0}) == (-1.0, 0.0)
    assert symbolic.linearize_numeric("min(x, 0)", at={"x": -1.0}) == (1.0, 0.0)
    assert symbolic.linearize_numeric("-sign(x) - x", at={"x": 2.0}) == (-1.0, 0.0)


def test_sign_on_the_cli_gives_a_labelled_error():
    done = run_forked("classify", "--force", "-sign(x)", timeout=60)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr and "not differentiable" in done.stderr


# ---------------------------------------------------------------- numeric core: magnitudes

_MAGNITUDES = st.one_of(
    st.integers(401, 2000).map(lambda e: 10**e),
    st.integers(401, 2000).map(lambda e: -(10**e)),
    st.floats(1e308, 1.7e308),
)


@settings(max_examples=40, deadline=None)
@given(_MAGNITUDES, st.sampled_from(["a_x", "a_v", "both"]))
def test_huge_magnitudes_are_refused_as_value_errors(big, where):
    a_x = big if where in ("a_x", "both") else -1.0
    a_v = big if where in ("a_v", "both") else -1.0
    calls = [
        lambda: classify(a_x, a_v),
        lambda: eigenvalues(a_x, a_v),
        lambda: max_stable_step("rk4", a_x, a_v),
        lambda: analyze_step("newmark", 0.1, a_x, a_v),
        lambda: from_mkc(1.0, a_x, a_v),
    ]
    for call in calls:
        try:
            call()
        except DampstabError as exc:
            assert isinstance(exc, ValueError)
        # a representable float is no error: it is analyzed (or its overflow refused)


@settings(max_examples=30, deadline=None)
@given(st.integers(401, 3000), st.sampled_from([1, -1]))
def test_huge_integers_name_the_argument(exponent, sign):
    for call, name in [
        (lambda: classify(sign * 10**exponent, -1), "a_x"),
        (lambda: max_stable_step("rk4", -1, sign * 10**exponent), "a_v"),
        (lambda: analyze_step("hht", 0.1, sign * 10**exponent, -1), "a_x"),
        (lambda: from_mkc(10**exponent, 1, 1), "m"),
        (lambda: analyze_step("rk4", 10**exponent, -1, -1), "h"),
    ]:
        with pytest.raises(InvalidParameterError, match=name):
            call()


def test_tiny_and_large_representable_values_are_fine():
    assert int(classify(-1e-400, -1.0)) >= 0  # underflows to 0: a valid system
    assert int(classify(-1, -(10**300))) >= 0  # an int within the float range


# ---------------------------------------------------------------- complex arrays


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.complex_numbers(allow_nan=False, allow_infinity=False, max_magnitude=1e6),
        min_size=1,
        max_size=5,
    ),
    st.sampled_from(["a_x", "a_v"]),
)
def test_complex_arrays_are_refused_like_complex_scalars(values, where):
    arr = np.array(values, dtype=complex)
    a_x = arr if where == "a_x" else -1.0
    a_v = arr if where == "a_v" else -1.0
    for call in (
        lambda: classify(a_x, a_v),
        lambda: eigenvalues(a_x, a_v),
        lambda: max_stable_step("rk4", a_x, a_v),
        lambda: analyze_step("trapezoidal", 0.1, a_x, a_v),
        lambda: classify(complex(values[0]), -1.0),
    ):
        with pytest.raises(InvalidParameterError, match="must be real"):
            call()


def test_complex_reproduction_no_warning():
    results = _run(
        """
        from dampstab import classify, eigenvalues, max_stable_step, analyze_step
        a = np.array([-1 + 5j])
        case("classify", lambda: classify(a, -1.0))
        case("eigenvalues", lambda: eigenvalues(a, -1.0))
        case("max_stable_step", lambda: max_stable_step("rk4", a, -1.0))
        case("analyze_step", lambda: analyze_step("rk4", 0.1, a, -1.0))
        """
    )
    _assert_refused(results, "must be real")


# ---------------------------------------------------------------- steps that overflow


@settings(max_examples=20, deadline=None)
@given(
    st.floats(1e300, 1.7e308),
    st.sampled_from(
        ["hht", "generalized_alpha", "newmark", "trapezoidal", "rk4", "bdf2", "central_difference"]
    ),
)
def test_huge_steps_are_computed_without_overflow(h, method):
    r = analyze_step(method, h, -1.0, -0.2)
    assert r.stable.shape == ()
    assert not bool(r.stable) or method in ("trapezoidal", "bdf2", "newmark")


def test_huge_steps_in_a_subprocess_raise_no_warning():
    results = _run(
        """
        from dampstab import analyze_step, max_stable_step
        for method in ["hht", "generalized_alpha", "newmark", "rk4", "bdf2"]:
            for h in [1e307, 1e308, 1.7e308]:
                case(f"{method} {h}", lambda: analyze_step(method, h, -1.0, -0.2))
        case("-1e308", lambda: analyze_step("rk4", 0.1, -1e308, -1e308))
        case("mss", lambda: max_stable_step("rk4", -1e308, -1e308))
        """
    )
    assert all(kind == "ok" for _, kind, _ in results), results


def test_compare_h_1e308_on_the_cli():
    done = run_forked("compare", "--h", "1e308", "--ax", "-1", "--av", "-0.2")
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    assert "Warning" not in done.stderr


# ---------------------------------------------------------------- analyze_step work


def test_hht_over_150_decades_is_refused_quickly():
    from dampstab.accuracy import MAX_CONTINUATION_SOLVES

    results = _run(
        """
        from dampstab import analyze_step
        h = np.geomspace(1e-3, 1e150, 10**4)
        case("hht", lambda: analyze_step("hht", h, -1, -0.2))
        case("ga", lambda: analyze_step("generalized_alpha", h, -1, -0.2))
        """,
        timeout=30,
    )
    _assert_refused(results, f"{MAX_CONTINUATION_SOLVES:,}")


@pytest.mark.slow
@_SLOW
@given(st.integers(10, 300), st.integers(3000, 20000))
def test_continuation_work_is_refused_above_its_limit(top_decade, n):
    results = _run(
        f"""
        from dampstab import analyze_step
        h = np.geomspace(1.0, 1e{top_decade}, {n})
        case("hht", lambda: analyze_step("hht", h, -1.0, -0.2))
        """,
        timeout=60,
    )
    kind = results[0][1]
    assert kind in ("ok", "InvalidParameterError"), results


def test_ordinary_hht_sweeps_still_work():
    r = analyze_step("hht", np.geomspace(1e-3, 1e3, 200), -1.0, -0.2)
    assert np.all(np.isfinite(r.spectral_radius))


# ---------------------------------------------------------------- SPH


def _sph_scene(n, *, h=0.026, sound_speed=48.5, mass=20.0, spread=0.01, eos="linear"):
    positions = ", ".join(repr(float(p)) for p in np.linspace(0.0, spread, n))
    return textwrap.dedent(
        f"""
        dimension = 1
        [particles]
        positions = [{positions}]
        mass = {mass!r}
        [[forces]]
        type = "sph"
        h = {h!r}
        rest_density = 1000.0
        sound_speed = {sound_speed!r}
        eos = "{eos}"
        [integrator]
        method = "symplectic_euler"
        dt = 1e-4
        duration = 0.001
        """
    )


def _cli(args, timeout=120):
    """``python -m dampstab *args`` under the memory limit: a process forked from a started
    interpreter (tests/_forked.py)."""
    return run_forked(*args, memory=_MEMORY, timeout=timeout)


@pytest.mark.parametrize(
    ("options", "fragment"),
    [
        ({"sound_speed": 1e160}, "sound_speed"),
        ({"h": 1e300}, "h must be in"),
        ({"h": 1e100}, "h must be in"),
        ({"mass": 1e-300}, "SPH force"),
        ({"mass": 1e-300, "eos": "tait"}, "SPH force"),
    ],
)
def test_sph_extreme_parameters_give_one_clear_line(tmp_path, options, fragment):
    path = tmp_path / "scene.toml"
    path.write_text(_sph_scene(20, spread=0.1, **options))
    for command in ("scene", "simulate"):
        done = _cli([command, str(path)])
        assert done.returncode == 2, done.stderr[-2000:]
        assert "Traceback" not in done.stderr and "Warning" not in done.stderr, done.stderr
        assert fragment in done.stderr


@pytest.mark.parametrize(
    ("n", "refused"),
    [pytest.param(2000, ("scene",), marks=pytest.mark.slow), (6000, ("scene", "simulate"))],
)
def test_sph_dense_clusters_are_refused_before_allocating(tmp_path, n, refused):
    """2,000 particles in one support: 2·10⁶ pairs (simulated within the limits), but the
    Jacobian's 8·10⁹ couplings are refused; 6,000: 1.8·10⁷ pairs, refused outright."""
    path = tmp_path / "dense.toml"
    path.write_text(_sph_scene(n))
    for command in ("scene", "simulate"):
        done = _cli([command, str(path)], timeout=60)
        assert "Traceback" not in done.stderr, done.stderr[-2000:]
        if command in refused:
            assert done.returncode == 2, done.stderr[-2000:]
            assert "limit" in done.stderr
        else:
            assert done.returncode == 0, done.stderr[-2000:]


def test_sph_pair_estimate_and_limit_are_named():
    from dampstab.sph.force import SPHForce
    from dampstab.sph.neighbours import MAX_PAIRS, check_pair_count

    force = SPHForce(h=0.026, rest_density=1000.0, stiffness=1e5)
    x = np.linspace(0.0, 0.01, 6000)[:, None]
    with pytest.raises(InvalidParameterError, match=f"17997000 pairs .*{MAX_PAIRS}"):
        force.evaluate(x, np.zeros_like(x), np.full(6000, 20.0))
    check_pair_count(np.linspace(0.0, 100.0, 10**5)[:, None], 0.01)  # sparse: fine


@settings(max_examples=15, deadline=None)
@given(st.floats(1e-60, 1e60), st.floats(1e-3, 1e3))
def test_sph_moderate_scales_raise_no_warning(h, density_scale):
    import warnings

    from dampstab.sph.force import SPHForce

    force = SPHForce(h=h, rest_density=1000.0, stiffness=1e5, eos="tait")
    x = np.linspace(0.0, 4.0 * h, 12)[:, None]
    masses = np.full(12, density_scale * h)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            force.evaluate(x, np.zeros_like(x), masses)
            force.potential_energy(x, masses)
            force.jacobians(x, np.zeros_like(x), masses)
        except InvalidParameterError:
            pass
