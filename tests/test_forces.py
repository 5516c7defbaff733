"""Tests of dampstab.particles.forces: every Jacobian against central differences,
momentum conservation, potentials, the clamp option and validation."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from _finite_differences import central_difference

from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError
from dampstab.particles.forces import (
    FORCE_TYPES,
    AnchorSprings,
    ConfigTable,
    Force,
    Gravity,
    LinearDrag,
    SceneInfo,
    Springs,
    assemble_pair_blocks,
    force_type,
)

Case = tuple[Force, np.ndarray, np.ndarray, np.ndarray]


def _random_state(n: int, dim: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, dim)), rng.standard_normal((n, dim)), rng.uniform(0.5, 2.0, n)


def _all_pairs(n: int, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    i, j = np.triu_indices(n, 1)
    chosen = rng.choice(i.size, size=count, replace=False)
    pairs = np.column_stack([i[chosen], j[chosen]])
    flip = rng.random(count) < 0.5  # both orientations
    pairs[flip] = pairs[flip][:, ::-1]
    return pairs


def springs_case(
    dim: int, *, compression: float, damping: bool, clamp: bool = False, seed: int = 0
) -> Case:
    """Random springs in ``dim``-D; rest lengths = distance · (1 + compression ± 0.3)."""
    n = 6
    x, v, m = _random_state(n, dim, seed)
    pairs = _all_pairs(n, 9, seed)
    rng = np.random.default_rng(seed + 100)
    distance = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    rest = distance * (1.0 + compression + 0.3 * rng.uniform(-1, 1, len(pairs)))
    k = rng.uniform(1.0, 5.0, len(pairs))
    c = rng.uniform(0.1, 2.0, len(pairs)) if damping else 0.0
    return (
        Springs(pairs, k=k, rest_length=np.maximum(rest, 0.0), c=c, clamp_compression=clamp),
        x,
        v,
        m,
    )


def _sph_case() -> Case:
    """The registry's lazy "sph" entry, through the example scene file (perturbed state)."""
    from dampstab.particles import load_scene

    path = Path(__file__).resolve().parent.parent / "examples" / "sph_column.toml"
    if not path.exists():  # pragma: no cover
        pytest.skip("no SPH example scene")
    scene = load_scene(path)
    force = next(t for t in scene.force_terms if t.type_name == "sph")
    rng = np.random.default_rng(6)
    h = float(getattr(force, "h", 0.02))
    x = scene.positions + 0.05 * h * rng.standard_normal(scene.positions.shape)
    v = 0.1 * rng.standard_normal(scene.positions.shape)
    return force, x, v, np.array(scene.masses)


def _cases() -> dict[str, Callable[[], Case]]:
    cases: dict[str, Callable[[], Case]] = {}
    for dim in (1, 2, 3):
        cases[f"springs-{dim}d-stretched"] = lambda d=dim: springs_case(
            d, compression=-0.4, damping=True
        )
        cases[f"springs-{dim}d-compressed"] = lambda d=dim: springs_case(
            d, compression=0.5, damping=True
        )
        cases[f"springs-{dim}d-mixed-clamped"] = lambda d=dim: springs_case(
            d, compression=0.0, damping=True, clamp=True
        )
        cases[f"springs-{dim}d-undamped"] = lambda d=dim: springs_case(
            d, compression=0.2, damping=False, seed=3
        )
        cases[f"springs-{dim}d-zero-rest"] = lambda d=dim: (
            Springs([[0, 1], [1, 2]], k=[2.0, 3.0], rest_length=0.0, c=[0.5, 0.0]),
            *_random_state(3, d, 7),
        )
        cases[f"anchor-{dim}d"] = lambda d=dim: (
            AnchorSprings(
                [0, 2, 3], np.arange(d, dtype=float), k=[1.0, 2.0, 3.0], c=[0.5, 0.0, 1.5]
            ),
            *_random_state(5, d, 1),
        )
        cases[f"drag-{dim}d"] = lambda d=dim: (
            LinearDrag(np.linspace(0.1, 1.0, 4)),
            *_random_state(4, d, 2),
        )
        cases[f"gravity-{dim}d"] = lambda d=dim: (
            Gravity(-np.arange(1.0, d + 1.0)),
            *_random_state(4, d, 3),
        )
    cases["sph-1d-column"] = _sph_case
    cases["anchor-2d-points"] = lambda: (
        AnchorSprings([1, 0], [[0.0, 1.0], [2.0, -1.0]], k=4.0, c=0.25),
        *_random_state(3, 2, 5),
    )
    return cases


CASES = _cases()


def central_differences(
    force: Force, x: np.ndarray, v: np.ndarray, m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Dense (∂F/∂x, ∂F/∂v) by central differences (step 1e-6·scale)."""
    h_x = 1e-6 * max(1.0, float(np.max(np.abs(x))))
    h_v = 1e-6 * max(1.0, float(np.max(np.abs(v))))
    jx = central_difference(lambda y: force.evaluate(y, v, m), x, h_x)
    jv = central_difference(lambda u: force.evaluate(x, u, m), v, h_v)
    return jx, jv


@pytest.mark.parametrize("case", sorted(CASES))
def test_jacobians_match_central_differences(case):
    force, x, v, m = CASES[case]()
    f_x, f_v = force.jacobians(x, v, m)
    for matrix in (f_x, f_v):
        assert sp.issparse(matrix) and matrix.format == "csr"
        assert matrix.shape == (x.size, x.size)
    ref_x, ref_v = central_differences(force, x, v, m)
    scale = max(1.0, np.abs(ref_x).max(), np.abs(ref_v).max())
    np.testing.assert_allclose(f_x.toarray(), ref_x, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(f_v.toarray(), ref_v, rtol=0, atol=1e-7 * scale)


@pytest.mark.parametrize("case", sorted(CASES))
def test_forces_have_the_state_shape_and_linear_forces_are_affine(case):
    force, x, v, m = CASES[case]()
    f = force.evaluate(x, v, m)
    assert f.shape == x.shape and np.all(np.isfinite(f))
    if force.linear:
        rng = np.random.default_rng(9)
        dx, dv = rng.standard_normal(x.shape), rng.standard_normal(v.shape)
        f_x, f_v = force.jacobians(x, v, m)
        predicted = f + (f_x @ dx.ravel() + f_v @ dv.ravel()).reshape(x.shape)
        np.testing.assert_allclose(
            force.evaluate(x + dx, v + dv, m), predicted, rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("case", sorted(CASES))
def test_internal_forces_conserve_momentum(case):
    force, x, v, m = CASES[case]()
    if case.startswith("springs"):
        assert force.conserves_momentum
    if not force.conserves_momentum:
        pytest.skip(f"{type(force).__name__} is an external force")
    f = force.evaluate(x, v, m)
    scale = np.abs(f).max()
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-14 * scale * x.shape[0] ** 2)
    if x.shape[1] >= 2 and isinstance(force, Springs):
        torque = np.cross(x, f) if x.shape[1] == 3 else x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]
        np.testing.assert_allclose(
            np.sum(torque, axis=0), 0.0, atol=1e-13 * scale * np.abs(x).max() * len(force.pairs)
        )
    # the Jacobian of a momentum-conserving force has zero column sums per component
    # (the total force is zero in every state, so are its derivatives)
    f_x, f_v = force.jacobians(x, v, m)
    d = x.shape[1]
    for matrix in (f_x, f_v):
        sums = np.asarray(matrix.sum(axis=0)).ravel().reshape(-1, d)
        np.testing.assert_allclose(sums, 0.0, atol=1e-12 * max(1.0, abs(matrix).max()))


def test_spring_on_two_particles_is_equal_and_opposite_along_the_spring():
    x = np.array([[0.0, 0.0], [3.0, 4.0]])  # length 5
    v = np.array([[0.0, 0.0], [1.0, 0.0]])  # relative velocity along the spring: 3/5
    s = Springs([[0, 1]], k=2.0, rest_length=4.0, c=0.5)
    f = s.evaluate(x, v, np.ones(2))
    tension = 2.0 * (5.0 - 4.0) + 0.5 * 0.6
    np.testing.assert_allclose(f[0], tension * np.array([0.6, 0.8]), rtol=1e-15)
    np.testing.assert_allclose(f[1], -f[0], rtol=0, atol=0)


@pytest.mark.parametrize("dim", [2, 3])
def test_compressed_spring_has_negative_transverse_stiffness_and_clamp_removes_it(dim):
    x = np.zeros((2, dim))
    x[1, 0] = 1.0
    k, rest = 3.0, 1.5  # compressed: ℓ = 1 < L
    exact = Springs([[0, 1]], k=k, rest_length=rest)
    clamped = Springs([[0, 1]], k=k, rest_length=rest, clamp_compression=True)
    v = np.zeros_like(x)
    m = np.ones(2)
    f_x = exact.jacobians(x, v, m)[0].toarray()
    # ∂F_0/∂x_1 transverse block: k (1 − L/ℓ) = −1.5 per transverse direction
    np.testing.assert_allclose(f_x[0, dim], k)  # axial
    for t in range(1, dim):
        np.testing.assert_allclose(f_x[t, dim + t], k * (1 - rest / 1.0))
    assert np.linalg.eigvalsh(-0.5 * (f_x + f_x.T)).min() < 0  # −F_x indefinite: buckling
    np.testing.assert_allclose(exact.transverse_stiffness(x), [k * (1 - rest)])
    # the clamp changes only the solver's matrix, not the force or the exact Jacobian
    np.testing.assert_array_equal(clamped.evaluate(x, v, m), exact.evaluate(x, v, m))
    np.testing.assert_array_equal(clamped.jacobians(x, v, m)[0].toarray(), f_x)
    solver = clamped.solver_jacobians(x, v, m)[0].toarray()
    assert np.linalg.eigvalsh(-0.5 * (solver + solver.T)).min() >= -1e-14
    for t in range(1, dim):
        assert solver[t, dim + t] == 0.0


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_clamped_solver_jacobian_equals_exact_minus_the_compressed_transverse_term(dim):
    force, x, v, m = springs_case(dim, compression=0.0, damping=True, clamp=True, seed=11)
    exact_x, exact_v = force.jacobians(x, v, m)
    solver_x, solver_v = force.solver_jacobians(x, v, m)
    np.testing.assert_array_equal(solver_v.toarray(), exact_v.toarray())
    # rebuild the dropped term independently: k (1 − L/ℓ)(I − uuᵀ) for compressed springs only
    i, j = force.pairs[:, 0], force.pairs[:, 1]
    d = x[j] - x[i]
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    coefficient = force.k * np.minimum(1 - force.rest_length / length, 0.0)
    blocks = coefficient[:, None, None] * (np.eye(dim) - u[:, :, None] * u[:, None, :])
    dropped = assemble_pair_blocks(i, j, blocks, x.shape[0]).toarray()
    assert np.any(coefficient < 0) or dim == 1
    np.testing.assert_allclose(solver_x.toarray(), exact_x.toarray() - dropped, rtol=0, atol=1e-12)
    stretched, *_ = springs_case(dim, compression=-0.5, damping=True, clamp=True, seed=11)
    np.testing.assert_allclose(
        stretched.solver_jacobians(x, v, m)[0].toarray(),
        stretched.jacobians(x, v, m)[0].toarray(),
        atol=1e-15,
    )


def test_damping_position_derivative_vanishes_at_rest_and_breaks_symmetry_when_moving():
    force, x, v, m = springs_case(3, compression=0.1, damping=True, seed=4)
    at_rest = force.jacobians(x, np.zeros_like(v), m)[0].toarray()
    moving = force.jacobians(x, v, m)[0].toarray()
    np.testing.assert_allclose(at_rest, at_rest.T, atol=1e-13)
    assert np.abs(moving - moving.T).max() > 1e-3


@pytest.mark.parametrize(
    "case", sorted(c for c in CASES if c.split("-")[0] in ("springs", "anchor", "gravity"))
)
def test_conservative_part_is_minus_the_gradient_of_the_potential(case):
    force, x, _, m = CASES[case]()
    zero = np.zeros_like(x)
    gradient = central_difference(lambda y: force.potential_energy(y, m), x, 1e-6).ravel()
    np.testing.assert_allclose(
        force.evaluate(x, zero, m).ravel(),
        -gradient,
        rtol=0,
        atol=1e-7 * max(1.0, np.abs(gradient).max()),
    )


def test_drag_has_no_potential_and_gravity_has_zero_jacobians():
    x, v, m = _random_state(3, 2, 0)
    assert LinearDrag(0.3).potential_energy(x, m) == 0.0
    np.testing.assert_allclose(LinearDrag(0.3).evaluate(x, v, m), -0.3 * v)
    g = Gravity([0.0, -9.81])
    f_x, f_v = g.jacobians(x, v, m)
    assert f_x.nnz == 0 and f_v.nnz == 0
    np.testing.assert_allclose(g.evaluate(x, v, m), m[:, None] * np.array([0.0, -9.81]))


def test_assembly_is_vectorized_and_sums_shared_particles():
    # a star of 2000 springs on particle 0: its diagonal block sums every spring's
    n = 2001
    x = np.zeros((n, 2))
    x[1:, 0] = np.cos(np.linspace(0, 2 * np.pi, n - 1, endpoint=False))
    x[1:, 1] = np.sin(np.linspace(0, 2 * np.pi, n - 1, endpoint=False))
    pairs = np.column_stack([np.zeros(n - 1, dtype=int), np.arange(1, n)])
    s = Springs.at_rest(x, pairs, k=1.0)
    f_x = s.jacobians(x, np.zeros_like(x), np.ones(n))[0]
    # Σ over directions of −k u uᵀ = −k (n−1)/2 I for uniformly spread directions
    np.testing.assert_allclose(f_x[:2, :2].toarray(), -(n - 1) / 2 * np.eye(2), atol=1e-9)


def test_assembled_jacobians_store_no_zeros():
    """A flat cloth at rest in 3-D: each pair block ``k uuᵀ`` has zero out-of-plane entries,
    which are not stored (every later pass would stream them); the matrices are the
    block formula, assembled here entry by entry as the reference."""
    from dampstab.particles import grid

    cloth = grid(4, 5, k=3.0, c=0.2, spacing=0.5)
    (springs,) = [term for term in cloth.force_terms if isinstance(term, Springs)]
    x = cloth.positions
    f_x, f_v = springs.jacobians(x, np.zeros_like(x), cloth.masses)
    for matrix, coefficient in ((f_x, springs.k), (f_v, springs.c)):
        assert matrix.nnz and np.all(matrix.data != 0)
        reference = np.zeros(matrix.shape)
        for (i, j), value in zip(springs.pairs, coefficient, strict=True):
            u = (x[j] - x[i]) / np.linalg.norm(x[j] - x[i])
            block = value * np.outer(u, u)
            for a, b, sign in ((i, i, -1.0), (j, j, -1.0), (i, j, 1.0), (j, i, 1.0)):
                reference[3 * a : 3 * a + 3, 3 * b : 3 * b + 3] += sign * block
        np.testing.assert_allclose(matrix.toarray(), reference, rtol=1e-14, atol=1e-14)
        assert matrix.nnz == np.count_nonzero(reference)
        assert not np.any(reference[2::3]) and np.diff(matrix.indptr)[2::3].max() == 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"pairs": [[0, 0]], "k": 1.0, "rest_length": 1.0}, "itself"),
        ({"pairs": [[0, 1], [1, 0]], "k": 1.0, "rest_length": 1.0}, "duplicates"),
        ({"pairs": [[0, 1]], "k": -1.0, "rest_length": 1.0}, "k must be >= 0"),
        ({"pairs": [[0, 1]], "k": 1.0, "rest_length": float("nan")}, "finite"),
        ({"pairs": [[0, 1, 2]], "k": 1.0, "rest_length": 1.0}, "shape (m, 2)"),
        ({"pairs": [[0, 1]], "k": [1.0, 2.0], "rest_length": 1.0}, "shape (1,)"),
    ],
)
def test_springs_reject_bad_parameters(kwargs, message):
    with pytest.raises(
        InvalidParameterError, match=message.replace("(", r"\(").replace(")", r"\)")
    ):
        Springs(**kwargs)


def test_zero_length_spring_with_rest_length_is_an_error_at_evaluation():
    x = np.zeros((2, 2))
    s = Springs([[0, 1]], k=1.0, rest_length=1.0)
    with pytest.raises(InvalidParameterError, match="zero length"):
        s.evaluate(x, x, np.ones(2))
    # a zero-rest-length undamped spring is regular there (F = k d = 0)
    np.testing.assert_array_equal(
        Springs([[0, 1]], k=1.0, rest_length=0.0).evaluate(x, x, np.ones(2)), 0.0
    )


def _info(n: int = 3, dim: int = 2) -> SceneInfo:
    x = np.arange(n * dim, dtype=float).reshape(n, dim)
    return SceneInfo(n=n, dim=dim, positions=x, masses=np.ones(n), where="s.toml: forces[1]")


@pytest.mark.parametrize(
    "type_name, table, message",
    [
        ("springs", {"pairs": [[0, 3]], "k": 1.0}, "s.toml: forces[1].pairs index 3"),
        ("springs", {"pairs": [[0, 1]], "k": 1.0, "stiffness": 2}, "unknown key 'stiffness'"),
        ("springs", {"pairs": [[0, 1]], "k": "stiff"}, "s.toml: forces[1].k must be a number"),
        ("springs", {"pairs": [[0, 1]], "k": -2.0}, "forces[1].k must be >= 0"),
        ("springs", {"pairs": [[0, 1], [1, 0]], "k": 1.0}, "duplicates entry 0"),
        ("springs", {"pairs": [[0, 1]], "k": [1.0, 2.0]}, "forces[1].k must have shape (1)"),
        ("springs", {"pairs": [[0, 1]], "k": 1.0, "clamp_compression": 1}, "must be true or false"),
        ("springs", {"k": 1.0}, "missing required key 'pairs'"),
        ("springs", {"pairs": [[0, 1.5]], "k": 1.0}, "must hold integers"),
        ("gravity", {"g": [0.0, -9.8, 0.0]}, "forces[1].g must have shape (2)"),
        ("gravity", {"g": [0.0, float("inf")]}, "forces[1].g must be finite"),
        ("drag", {"k": [1.0, 2.0]}, "forces[1].k must have shape (3)"),
        ("anchor", {"particles": [0, 0], "point": [0.0, 0.0], "k": 1.0}, "more than once"),
        ("anchor", {"particles": [5], "point": [0.0, 0.0], "k": 1.0}, "out of range"),
        (
            "anchor",
            {"particles": [0], "point": [0.0], "k": 1.0},
            "forces[1].point must have shape (2)",
        ),
        (
            "anchor",
            {"particles": [0], "point": [0.0, 0.0], "k": 1.0, "rest": 1},
            "unknown key 'rest'",
        ),
    ],
)
def test_from_config_errors_name_the_key_and_the_file(type_name, table, message):
    with pytest.raises(SceneError) as info:
        force_type(type_name).from_config({"name": type_name, **table}, scene_info=_info())
    assert message in str(info.value)
    assert "s.toml" in str(info.value)


def test_from_config_reads_every_key():
    info = _info(4, 2)
    s = Springs.from_config(
        {
            "name": "net",
            "pairs": [[0, 1], [2, 3]],
            "k": [1.0, 2.0],
            "c": 0.5,
            "rest_length": 0.5,
            "clamp_compression": True,
        },
        scene_info=info,
    )
    assert s.name == "net" and s.clamp_compression
    np.testing.assert_array_equal(s.k, [1.0, 2.0])
    np.testing.assert_array_equal(s.c, [0.5, 0.5])
    np.testing.assert_array_equal(s.rest_length, [0.5, 0.5])
    default = Springs.from_config({"name": "s", "pairs": [[0, 3]], "k": 1.0}, scene_info=info)
    np.testing.assert_allclose(
        default.rest_length, [np.linalg.norm(info.positions[3] - info.positions[0])]
    )
    a = AnchorSprings.from_config(
        {"name": "a", "particles": 2, "point": [1.0, 2.0], "k": 3.0}, scene_info=info
    )
    np.testing.assert_array_equal(a.particles, [2])
    np.testing.assert_array_equal(a.c, [0.0])


def test_config_table_rejects_every_unknown_key():
    cfg = ConfigTable({"a": 1, "b": 2, "c": 3}, "f.toml: x")
    cfg.take_float("a")
    with pytest.raises(SceneError, match=r"f.toml: x: unknown keys 'b', 'c' \(allowed: a\)"):
        cfg.finish()


def test_registry_types_and_lazy_sph_entry():
    for name, entry in FORCE_TYPES.items():
        if isinstance(entry, str):
            assert name == "sph" and entry == "dampstab.sph:SPHForce"
        else:
            assert issubclass(entry, Force) and entry.type_name == name
    with pytest.raises(UnknownMethodError, match="unknown force type 'spring'"):
        force_type("spring")


def test_scenes_without_sph_never_import_it():
    code = (
        "import sys, dampstab.particles as P; s = P.chain(3, k=1.0, dimension=2); "
        "s.jacobians(); s.forces(); "
        "assert 'dampstab.sph' not in sys.modules, 'sph imported'; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
