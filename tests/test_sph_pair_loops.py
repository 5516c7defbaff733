"""The SPH force's fast paths: the Verlet list and the memo.

Each fast path is held against an independent reference:
- the pair set against a brute-force distance matrix (scipy.spatial.distance.cdist);
- the Verlet list and the memo against a *fresh* force (no history) at the same state,
  bit for bit: the pairs are kept in one canonical order, so history cannot change a sum;
- the folded kernel scale factors against the general ``Kernel._evaluate`` at every scale.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from dampstab._validation import InvalidParameterError
from dampstab.sph import KERNELS, kernel
from dampstab.sph import force as force_module
from dampstab.sph.force import SPHForce

H = 0.06


def cloud(dim: int, n: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random positions (a few hundred pairs per particle group), velocities and masses."""
    rng = np.random.default_rng(seed + dim)
    side = {1: 3.0, 2: 0.6, 3: 0.3}[dim]
    x = rng.random((n, dim)) * side
    x[7] = x[8]  # a coincident pair (r = 0)
    return x, rng.standard_normal((n, dim)), rng.random(n) + 0.5


def outputs(force: SPHForce, x, v, m) -> tuple[np.ndarray, np.ndarray, float]:
    return force.evaluate(x, v, m), force.densities(x, m), force.potential_energy(x, m)


def fresh(**options) -> SPHForce:
    return SPHForce.with_sound_speed(H, 1000.0, 10.0, **options)


@pytest.mark.parametrize("dim", (1, 2, 3))
def test_the_pairs_are_exactly_those_inside_the_support(dim):
    x, _, m = cloud(dim)
    force = fresh()
    geo = force._geometry(x, m, kernel("cubic_spline", dim))
    distance = cdist(x, x)
    i, j = np.nonzero(np.triu(distance < 2 * H, k=1))
    assert np.array_equal(geo.first, i) and np.array_equal(geo.second, j)  # row-major order
    np.testing.assert_allclose(geo.distance, distance[i, j], rtol=1e-15, atol=1e-17)


@pytest.mark.parametrize("dim", (1, 2, 3))
def test_the_verlet_list_gives_the_fresh_result_bit_for_bit(dim):
    x, v, m = cloud(dim)
    force = fresh(viscosity=0.2)
    force.evaluate(x, v, m)
    built = force._memo.candidates
    rng = np.random.default_rng(11)
    threshold = force_module._REBUILD_AT * force_module._SKIN * 2 * H
    # moves below the rebuild threshold reuse the list; pairs enter and leave the support
    small = x + rng.uniform(-1, 1, x.shape) * (0.9 * threshold / np.sqrt(dim))
    got = outputs(force, small, v, m)
    assert force._memo.candidates is built, "the list should have been reused"
    for a, b in zip(got, outputs(fresh(viscosity=0.2), small, v, m), strict=True):
        assert np.array_equal(a, b)
    entered = fresh()._geometry(small, m, kernel("cubic_spline", dim))
    before = fresh()._geometry(x, m, kernel("cubic_spline", dim))
    assert entered.first.size != before.first.size  # the move changed the pair set
    # a larger move rebuilds it
    large = x + 3 * threshold
    got = outputs(force, large, v, m)
    assert force._memo.candidates is not built
    for a, b in zip(got, outputs(fresh(viscosity=0.2), large, v, m), strict=True):
        assert np.array_equal(a, b)


def test_the_memo_sees_changes_made_in_place():
    x, v, m = cloud(2)
    force = fresh(viscosity=0.2)
    force.evaluate(x, v, m)
    x[3] += 0.5 * H
    m[5] *= 2.0
    v[9] += 1.0
    for a, b in zip(outputs(force, x, v, m), outputs(fresh(viscosity=0.2), x, v, m), strict=True):
        assert np.array_equal(a, b)


def test_a_force_reused_across_dimensions_and_sizes():
    force = fresh()
    for dim, n in ((2, 300), (3, 300), (2, 120)):
        x, v, m = cloud(dim, n)
        for a, b in zip(outputs(force, x, v, m), outputs(fresh(), x, v, m), strict=True):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("name", tuple(KERNELS))
@pytest.mark.parametrize("dim", (1, 2, 3))
@pytest.mark.parametrize("h", (2.0**-1000, 2.0**-17, 1.0, 2.0**1000))
def test_folded_scale_factors_match_the_general_evaluation(name, dim, h):
    # powers of two: r = s H and r / H are exact, so both paths see the same s
    w = kernel(name, dim)
    support = w.support_factor * h
    s = np.linspace(0.0, 1.0, 101, endpoint=False)
    value, over_r = w._value_and_gradient_factor(s, support)
    with np.errstate(over="ignore", under="ignore"):
        reference = w._evaluate(s * support, h)
    np.testing.assert_allclose(value, reference[0], rtol=4e-15, atol=0.0)
    np.testing.assert_allclose(over_r, reference[3], rtol=4e-15, atol=0.0)
    folded = w._scale_factors(support) is not None
    # at the extremes σ/H^(d+2) over- or underflows: one power at a time, as _evaluate does
    assert folded == (h in (2.0**-17, 1.0))


@pytest.mark.parametrize("n", (0, 1, 2))
def test_too_few_particles_for_a_pair(n):
    x = np.arange(2.0 * n).reshape(n, 2) * 10.0  # no pair within the support
    force = fresh(viscosity=0.1)
    f = force.evaluate(x, np.zeros_like(x), np.ones(n))
    assert f.shape == (n, 2) and f.dtype == np.float64 and not f.any()
    # each density is the self term m W(0) alone
    w0 = float(kernel("cubic_spline", 2).value(0.0, H))
    np.testing.assert_allclose(force.densities(x, np.ones(n)), np.full(n, w0), rtol=1e-15)


def test_a_replaced_or_unpickled_force_gives_its_own_result():
    import dataclasses
    import pickle

    x, v, m = cloud(2)
    force = fresh(viscosity=0.2)
    force.evaluate(x, v, m)
    wider = dataclasses.replace(force, h=1.5 * H)  # a new memo: nothing cached for the old h
    expected = SPHForce.with_sound_speed(1.5 * H, 1000.0, 10.0, viscosity=0.2).evaluate(x, v, m)
    assert np.array_equal(wider.evaluate(x, v, m), expected)
    copied = pickle.loads(pickle.dumps(force))
    assert np.array_equal(copied.evaluate(x, v, m), fresh(viscosity=0.2).evaluate(x, v, m))


@pytest.mark.parametrize("which", ["x", "v", "masses"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_state_is_refused_by_name(which, bad):
    x, v, m = cloud(2)
    arrays = {"x": x.copy(), "v": v.copy(), "masses": m.copy()}
    arrays[which].reshape(-1)[3] = bad
    with pytest.raises(InvalidParameterError, match=rf"^{which} must be finite"):
        fresh().evaluate(arrays["x"], arrays["v"], arrays["masses"])


@pytest.mark.parametrize("kernel_name", tuple(KERNELS))
def test_the_path_taken_does_not_depend_on_the_forces_history(kernel_name):
    # a Verlet list built at another state (more or fewer candidate pairs) must not
    # change a sum, so the bits match a fresh force
    x, v, m = cloud(2)
    used = fresh(kernel=kernel_name)
    used.evaluate(x, v, m)  # a history: the Verlet list is built here, then reused
    moved = x + 0.01 * H * np.random.default_rng(5).standard_normal(x.shape)
    np.testing.assert_array_equal(
        used.evaluate(moved, v, m), fresh(kernel=kernel_name).evaluate(moved, v, m)
    )


def test_copies_and_pickles_start_with_an_empty_cache():
    import copy
    import pickle

    x, v, m = cloud(2)
    used = fresh()
    expected = used.evaluate(x, v, m)
    assert used._memo.geometry is not None
    for other in (copy.copy(used), copy.deepcopy(used), pickle.loads(pickle.dumps(used))):
        assert other._memo is not used._memo and other._memo.geometry is None
        np.testing.assert_array_equal(other.evaluate(x, v, m), expected)
    assert len(pickle.dumps(used)) < 2000  # the cached pair arrays are not pickled
