"""python-control in: from_statespace in any realization, and its round trips with to_statespace."""

from __future__ import annotations

import numpy as np
import pytest

control = pytest.importorskip("control")

import dampstab  # noqa: E402
from dampstab import InvalidParameterError, from_statespace, to_statespace  # noqa: E402

PAIRS = [(-4.0, -1.0), (-1.0, 0.0), (-4.0, -4.0), (0.0, -2.0), (3.0, 0.5), (-1e6, -3e-3)]


@pytest.mark.parametrize(("a_x", "a_v"), PAIRS)
def test_round_trip_is_exact(a_x, a_v):
    assert from_statespace(to_statespace(a_x, a_v)) == (a_x, a_v)
    for output in ("velocity", "state"):
        assert from_statespace(to_statespace(a_x, a_v, output=output)) == (a_x, a_v)


@pytest.mark.parametrize(("a_x", "a_v"), PAIRS)
def test_any_realization_gives_the_same_pair(a_x, a_v):
    rng = np.random.default_rng(abs(hash((a_x, a_v))) % 2**32)
    a = np.array([[0.0, 1.0], [a_x, a_v]])
    scale = max(1.0, abs(a_x), abs(a_v))
    for _ in range(5):
        t = rng.normal(size=(2, 2)) + 2 * np.eye(2)
        sys = control.ss(
            t @ a @ np.linalg.inv(t), t @ [[0.0], [1.0]], [[1.0, 0.0]] @ np.linalg.inv(t), 0
        )
        got_x, got_v = from_statespace(sys)
        # rounding of T A T⁻¹: entries ~ scale · cond(T); the determinant squares them
        cond = np.linalg.cond(t) ** 2
        assert got_v == pytest.approx(a_v, abs=1e-14 * scale * cond)
        assert got_x == pytest.approx(a_x, abs=1e-14 * scale**2 * cond)
    # a diagonal (modal) realization of an over-damped system: trace and determinant
    lam = np.array([-1.0, -3.0])
    assert from_statespace(control.ss(np.diag(lam), [[1.0], [1.0]], [[1.0, 1.0]], 0)) == (
        -3.0,
        -4.0,
    )


@pytest.mark.filterwarnings("ignore:Badly conditioned filter coefficients")
@pytest.mark.parametrize(("a_x", "a_v"), PAIRS)
def test_transfer_function_round_trip(a_x, a_v):
    tf = control.ss2tf(to_statespace(a_x, a_v))
    assert from_statespace(tf) == pytest.approx((a_x, a_v), rel=1e-12, abs=1e-12)
    # a non-monic denominator: 2s² + 2s + 8 = 2(s² + s + 4)
    assert from_statespace(control.tf([3.0, 1.0], [2.0, 2.0, 8.0])) == (-4.0, -1.0)
    # and back: the pair's eigenvalues are the TF's poles
    poles = np.sort_complex(control.poles(tf))
    np.testing.assert_allclose(
        poles, np.sort_complex(dampstab.eigenvalues(a_x, a_v)), rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize(
    ("system", "message"),
    [
        (lambda: control.ss(np.eye(3), np.ones((3, 1)), np.ones((1, 3)), 0), "has 3"),
        (lambda: control.ss([[-1.0]], [[1.0]], [[1.0]], 0), "has 1"),
        (lambda: control.tf([1.0], [1.0, 2.0]), "degree 1"),
        (lambda: control.tf([1.0], [1.0, 2.0, 3.0, 4.0]), "degree 3"),
        (lambda: control.tf([[[1.0], [1.0]]], [[[1.0, 1.0, 1.0], [1.0, 2.0, 1.0]]]), "SISO"),
        (
            lambda: control.ss([[0.0, 1.0], [-1.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0, 0.1),
            "dt = 0.1",
        ),
        (lambda: control.tf([1.0], [1.0, 1.0, 1.0], True), "discrete-time"),
        (lambda: np.array([[0.0, 1.0], [-1.0, 0.0]]), "got ndarray"),
        (lambda: (-1.0, 0.0), "got tuple"),
    ],
)
def test_refused_systems(system, message):
    with pytest.raises(InvalidParameterError, match=message):
        from_statespace(system())


def test_pair_functions_refuse_a_system_by_name():
    sys = to_statespace(-4.0, -1.0)
    for fn in (dampstab.classify, dampstab.eigenvalues, dampstab.damping_ratio):
        with pytest.raises(InvalidParameterError, match="from_statespace"):
            fn(sys, -1.0)
    with pytest.raises(InvalidParameterError, match=r"a_v is a control.TransferFunction"):
        dampstab.classify(-1.0, control.tf([1.0], [1.0, 1.0, 1.0]))
    assert dampstab.classify(*from_statespace(sys)) == dampstab.classify(-4.0, -1.0)
