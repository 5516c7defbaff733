"""Tests of dampstab.particles.forces.

The generic checks run on every type in ``FORCE_TYPES`` (each class's own ``example``,
in 1-, 2- and 3-D, several seeds), on named variants of the built-in forces, and on a
throwaway force that a fixture registers: Jacobians against central differences,
internal forces and their Jacobian columns summing to zero, ``F(x, 0) = −∇V`` with the
class's ``potential_energy`` as the reference, the semidefiniteness certificates
against dense eigenvalues, constant Jacobians of ``linear`` forces, the scene-file
round trip and unknown keys refused. Then the specific laws: springs, the clamp,
drag and gravity, assembly, validation and the registry."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
from _finite_differences import central_difference, force_jacobians

from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError
from dampstab.particles import Scene, load_scene, scene_from_dict
from dampstab.particles.forces import (
    FORCE_TYPES,
    AnchorSprings,
    ConfigTable,
    Force,
    ForceExample,
    Gravity,
    LinearDrag,
    SceneInfo,
    Springs,
    assemble_pair_blocks,
    force_type,
    register_force,
)

DIMS = (1, 2, 3)
SEEDS = (0, 1, 2)


def _random_state(n: int, dim: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, dim)), rng.standard_normal((n, dim)), rng.uniform(0.5, 2.0, n)


# ------------------------------------------------------------------------------------------
# the generic checks: each takes a ForceExample and returns None when it checked something,
# or the reason it does not apply
# ------------------------------------------------------------------------------------------


def check_jacobians_match_central_differences(example: ForceExample) -> str | None:
    force, x, v, m = example
    f = force.evaluate(x, v, m)
    assert f.shape == x.shape and np.all(np.isfinite(f))
    f_x, f_v = force.jacobians(x, v, m)
    for matrix in (f_x, f_v, *force.solver_jacobians(x, v, m)):
        assert sp.issparse(matrix) and matrix.format == "csr"
        assert matrix.shape == (x.size, x.size)
    ref_x, ref_v = force_jacobians(force, x, v, m)
    scale = max(1.0, np.abs(ref_x).max(), np.abs(ref_v).max())
    np.testing.assert_allclose(f_x.toarray(), ref_x, rtol=0, atol=1e-7 * scale)
    np.testing.assert_allclose(f_v.toarray(), ref_v, rtol=0, atol=1e-7 * scale)
    return None


def check_internal_forces_sum_to_zero(example: ForceExample) -> str | None:
    force, x, v, m = example
    if not force.conserves_momentum:
        return f"{type(force).__name__} is an external force"
    n, d = x.shape
    f = force.evaluate(x, v, m)
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-14 * np.abs(f).max() * n**2)
    # the total force is zero in every state, so are its derivatives: the Jacobians'
    # columns sum to zero per component (translations exert no force)
    for matrix in force.jacobians(x, v, m):
        sums = np.asarray(matrix.sum(axis=0)).ravel().reshape(n, d)
        np.testing.assert_allclose(sums, 0.0, atol=1e-13 * n * max(1.0, abs(matrix).max()))
    return None


def check_conservative_part_is_minus_the_gradient_of_the_potential(
    example: ForceExample,
) -> str | None:
    force, x, _, m = example
    if np.isnan(force.potential_energy(x, m)):
        return f"{type(force).__name__} has no potential"
    step = 1e-6 * max(1.0, float(np.abs(x).max()))
    gradient = central_difference(lambda y: force.potential_energy(y, m), x, step).ravel()
    np.testing.assert_allclose(
        force.evaluate(x, np.zeros_like(x), m).ravel(),
        -gradient,
        rtol=0,
        atol=1e-7 * max(1.0, np.abs(gradient).max()),
    )
    return None


def check_semidefinite_certificates_never_lie(example: ForceExample) -> str | None:
    """When a term certifies −F_x or −F_v symmetric PSD, a dense eigvalsh agrees (also at
    rest, where the springs' certificate applies)."""
    force, x, v, m = example
    certified = 0
    for velocities in (v, np.zeros_like(v)):
        f_x, f_v = force.jacobians(x, velocities, m)
        for certificate, jacobian in (
            (force.stiffness_is_semidefinite, f_x),
            (force.damping_is_semidefinite, f_v),
        ):
            answer = certificate(x, velocities, m)
            assert isinstance(answer, (bool, np.bool_))
            if not answer:
                continue
            certified += 1
            matrix = -jacobian.toarray()
            scale = max(np.abs(matrix).max(), np.finfo(float).tiny)
            np.testing.assert_allclose(matrix, matrix.T, rtol=0, atol=1e-14 * scale)
            lowest = scipy.linalg.eigvalsh(0.5 * (matrix + matrix.T))[0]
            assert lowest >= -1e-13 * scale * x.size, (certificate.__name__, lowest)
    return None if certified else f"{type(force).__name__} certified nothing here"


def check_linear_forces_have_constant_jacobians(example: ForceExample) -> str | None:
    force, x, v, m = example
    if not force.linear:
        return f"this {type(force).__name__} is not linear"
    rng = np.random.default_rng(9)
    dx, dv = rng.standard_normal(x.shape), rng.standard_normal(v.shape)
    f = force.evaluate(x, v, m)
    f_x, f_v = force.jacobians(x, v, m)
    g_x, g_v = force.jacobians(x + dx, v + dv, m)
    for here, there in ((f_x, g_x), (f_v, g_v)):
        np.testing.assert_allclose(here.toarray(), there.toarray(), rtol=1e-12, atol=1e-12)
    predicted = f + (f_x @ dx.ravel() + f_v @ dv.ravel()).reshape(x.shape)
    np.testing.assert_allclose(force.evaluate(x + dx, v + dv, m), predicted, rtol=1e-12, atol=1e-12)
    return None


def check_scene_file_round_trip(example: ForceExample) -> str | None:
    """``to_config`` → a scene file (TOML text) → loaded through the registry: the same
    type, name and table, the same forces and Jacobians bit for bit."""
    force, x, v, m = example
    try:
        table = force.to_config()
    except NotImplementedError:
        return f"{type(force).__name__} cannot be written to a scene file"
    assert table["type"] == force.type_name and table["name"] == force.name
    text = Scene(positions=x, masses=m, force_terms=(force,), velocities=v).to_toml()
    loaded = scene_from_dict(tomllib.loads(text), source="round-trip.toml")
    (term,) = loaded.force_terms
    assert type(term) is type(force) and term.name == force.name
    assert term.to_config() == table
    np.testing.assert_array_equal(loaded.positions, x)
    np.testing.assert_array_equal(term.evaluate(x, v, m), force.evaluate(x, v, m))
    for read, original in zip(term.jacobians(x, v, m), force.jacobians(x, v, m), strict=True):
        np.testing.assert_array_equal(read.toarray(), original.toarray())
    return None


def check_unknown_keys_are_refused(example: ForceExample) -> str | None:
    force, x, _, m = example
    try:
        table = force.to_config()
    except NotImplementedError:
        return f"{type(force).__name__} cannot be written to a scene file"
    body = {key: value for key, value in table.items() if key != "type"}
    info = SceneInfo(n=x.shape[0], dim=x.shape[1], positions=x, masses=m, where="t.toml: forces[0]")
    with pytest.raises(SceneError, match=r"t\.toml: forces\[0\]: unknown key 'no_such_key'"):
        type(force).from_config({**body, "no_such_key": 1}, scene_info=info)
    return None


GENERIC_CHECKS: dict[str, Callable[[ForceExample], str | None]] = {
    check.__name__.removeprefix("check_"): check
    for check in (
        check_jacobians_match_central_differences,
        check_internal_forces_sum_to_zero,
        check_conservative_part_is_minus_the_gradient_of_the_potential,
        check_semidefinite_certificates_never_lie,
        check_linear_forces_have_constant_jacobians,
        check_scene_file_round_trip,
        check_unknown_keys_are_refused,
    )
}


def registered_examples(type_name: str, dim: int) -> Iterator[ForceExample]:
    """The registered class's own examples in ``dim``-D, one per seed (through the registry)."""
    cls = force_type(type_name)
    for seed in SEEDS:
        example = cls.example(np.random.default_rng(seed), dim)
        n = example.x.shape[0]
        assert isinstance(example.force, cls)
        assert example.x.shape == example.v.shape == (n, dim) and example.masses.shape == (n,)
        example.force.check_compatible(n, dim)
        yield example


def run_generic_check(name: str, examples: Iterator[ForceExample]) -> list[str]:
    """Run one check on every example; the reasons it did not apply (empty: all checked)."""
    return [reason for example in examples if (reason := GENERIC_CHECKS[name](example))]


def _run_on_registered(check: str, type_name: str, dim: int) -> None:
    reasons = run_generic_check(check, registered_examples(type_name, dim))
    if len(reasons) == len(SEEDS):
        pytest.skip(reasons[0])


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize("type_name", list(FORCE_TYPES))
def test_jacobians_match_central_differences(type_name, dim):
    _run_on_registered("jacobians_match_central_differences", type_name, dim)


@pytest.mark.parametrize("dim", DIMS)
@pytest.mark.parametrize(
    "check", [name for name in GENERIC_CHECKS if name != "jacobians_match_central_differences"]
)
@pytest.mark.parametrize("type_name", list(FORCE_TYPES))
def test_every_registered_force_passes_the_generic_checks(type_name, check, dim):
    _run_on_registered(check, type_name, dim)


# ------------------------------------------------------------------------------------------
# named variants of the built-in forces, through the same checks
# ------------------------------------------------------------------------------------------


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
) -> ForceExample:
    """Random springs in ``dim``-D; rest lengths = distance · (1 + compression ± 0.3)."""
    n = 6
    x, v, m = _random_state(n, dim, seed)
    pairs = _all_pairs(n, 9, seed)
    rng = np.random.default_rng(seed + 100)
    distance = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    rest = distance * (1.0 + compression + 0.3 * rng.uniform(-1, 1, len(pairs)))
    k = rng.uniform(1.0, 5.0, len(pairs))
    c = rng.uniform(0.1, 2.0, len(pairs)) if damping else 0.0
    return ForceExample(
        Springs(pairs, k=k, rest_length=np.maximum(rest, 0.0), c=c, clamp_compression=clamp),
        x,
        v,
        m,
    )


def _sph_case() -> ForceExample:
    """The registry's lazy "sph" entry, through the example scene file (perturbed state)."""
    path = Path(__file__).resolve().parent.parent / "examples" / "sph_column.toml"
    if not path.exists():  # pragma: no cover
        pytest.skip("no SPH example scene")
    scene = load_scene(path)
    force = next(t for t in scene.force_terms if t.type_name == "sph")
    rng = np.random.default_rng(6)
    h = float(getattr(force, "h", 0.02))
    x = scene.positions + 0.05 * h * rng.standard_normal(scene.positions.shape)
    v = 0.1 * rng.standard_normal(scene.positions.shape)
    return ForceExample(force, x, v, np.array(scene.masses))


def _cases() -> dict[str, Callable[[], ForceExample]]:
    cases: dict[str, Callable[[], ForceExample]] = {}
    for dim in DIMS:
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
        cases[f"springs-{dim}d-zero-rest"] = lambda d=dim: ForceExample(
            Springs([[0, 1], [1, 2]], k=[2.0, 3.0], rest_length=0.0, c=[0.5, 0.0]),
            *_random_state(3, d, 7),
        )
        cases[f"springs-{dim}d-zero-rest-undamped"] = lambda d=dim: ForceExample(
            Springs([[0, 1], [2, 1]], k=[2.0, 3.0], rest_length=0.0), *_random_state(3, d, 8)
        )
        cases[f"anchor-{dim}d"] = lambda d=dim: ForceExample(
            AnchorSprings(
                [0, 2, 3], np.arange(d, dtype=float), k=[1.0, 2.0, 3.0], c=[0.5, 0.0, 1.5]
            ),
            *_random_state(5, d, 1),
        )
        cases[f"drag-{dim}d"] = lambda d=dim: ForceExample(
            LinearDrag(np.linspace(0.1, 1.0, 4)), *_random_state(4, d, 2)
        )
        cases[f"gravity-{dim}d"] = lambda d=dim: ForceExample(
            Gravity(-np.arange(1.0, d + 1.0)), *_random_state(4, d, 3)
        )
    cases["sph-1d-column"] = _sph_case
    cases["anchor-2d-points"] = lambda: ForceExample(
        AnchorSprings([1, 0], [[0.0, 1.0], [2.0, -1.0]], k=4.0, c=0.25),
        *_random_state(3, 2, 5),
    )
    return cases


CASES = _cases()


@pytest.mark.parametrize("check", list(GENERIC_CHECKS))
@pytest.mark.parametrize("case", sorted(CASES))
def test_named_variants_pass_the_generic_checks(case, check):
    (reason,) = run_generic_check(check, iter([CASES[case]()])) or [None]
    if reason:
        pytest.skip(reason)


@pytest.mark.parametrize("case", sorted(c for c in CASES if c.startswith("springs")))
def test_springs_conserve_momentum_and_angular_momentum(case):
    force, x, v, m = CASES[case]()
    assert force.conserves_momentum
    f = force.evaluate(x, v, m)
    scale = np.abs(f).max()
    if x.shape[1] >= 2:
        torque = np.cross(x, f) if x.shape[1] == 3 else x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]
        np.testing.assert_allclose(
            np.sum(torque, axis=0), 0.0, atol=1e-13 * scale * np.abs(x).max() * len(force.pairs)
        )


def test_the_springs_certificate_is_exercised():
    """The stretched cases at rest certify −F_x (so the eigenvalue check above ran on it)."""
    force, x, _, m = CASES["springs-3d-stretched"]()
    assert force.stiffness_is_semidefinite(x, np.zeros_like(x), m)
    compressed, x, _, m = CASES["springs-3d-compressed"]()
    assert not compressed.stiffness_is_semidefinite(x, np.zeros_like(x), m)


# ------------------------------------------------------------------------------------------
# a throwaway force: registered by a fixture, checked by the generic checks, nothing else
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class QuarticWell(Force):
    """``V = (a/4) Σ_i |x_i − p|⁴`` and drag ``−c v``: ``F_x`` blocks ``−a(|r|² I + 2 r rᵀ)``."""

    a: float
    point: np.ndarray
    c: float = 0.0
    name: str = "well"
    type_name: ClassVar[str] = "test_quartic_well"

    def _offsets(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = x - self.point
        return r, np.einsum("nk,nk->n", r, r)

    def evaluate(self, x, v, masses):
        r, r2 = self._offsets(x)
        return -self.a * r2[:, None] * r - self.c * v

    def jacobians(self, x, v, masses):
        r, r2 = self._offsets(x)
        d = x.shape[1]
        blocks = -self.a * (r2[:, None, None] * np.eye(d) + 2.0 * r[:, :, None] * r[:, None, :])
        f_x = sp.csr_matrix(sp.block_diag(list(blocks), format="csr"))
        return f_x, sp.csr_matrix(-self.c * sp.identity(x.size, format="csr"))

    def potential_energy(self, x, masses):
        return float(0.25 * self.a * np.sum(self._offsets(x)[1] ** 2))

    def stiffness_is_semidefinite(self, x, v, masses):
        return self.a >= 0

    def damping_is_semidefinite(self, x, v, masses):
        return self.c >= 0

    def to_config(self) -> dict[str, Any]:
        return {
            "type": self.type_name,
            "name": self.name,
            "a": self.a,
            "point": self.point.tolist(),
            "c": self.c,
        }

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> QuarticWell:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        a = cfg.take_float("a")
        point = cfg.take_array("point", (scene_info.dim,))
        c = cfg.take_float("c", 0.0)
        cfg.finish()
        return cls(a, point, c, name=name)

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        well = cls(float(rng.uniform(0.5, 2.0)), rng.standard_normal(dim), float(rng.random()))
        return ForceExample(well, *_random_state(3, dim, int(rng.integers(1000))))


@dataclass(frozen=True, eq=False, repr=False)
class CentroidSpring(Force):
    """``F_i = −k (x_i − x̄)``: every particle pulled to the centroid (linear and internal)."""

    k: float
    name: str = "centroid"
    type_name: ClassVar[str] = "test_centroid_spring"

    def evaluate(self, x, v, masses):
        return -self.k * (x - x.mean(axis=0))

    def jacobians(self, x, v, masses):
        n, d = x.shape
        centring = np.eye(n) - np.full((n, n), 1.0 / n)
        return sp.csr_matrix(-self.k * np.kron(centring, np.eye(d))), sp.csr_matrix(
            (x.size, x.size)
        )

    @property
    def linear(self) -> bool:
        return True

    @property
    def conserves_momentum(self) -> bool:
        return True

    def potential_energy(self, x, masses):
        return float(0.5 * self.k * np.sum((x - x.mean(axis=0)) ** 2))

    def stiffness_is_semidefinite(self, x, v, masses):
        return True

    def damping_is_semidefinite(self, x, v, masses):
        return True

    def to_config(self) -> dict[str, Any]:
        return {"type": self.type_name, "name": self.name, "k": self.k}

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> CentroidSpring:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        k = cfg.take_float("k", nonnegative=True)
        cfg.finish()
        return cls(k, name=name)

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        return ForceExample(cls(float(rng.uniform(0.5, 3.0))), *_random_state(4, dim, 11))


@pytest.fixture
def registered() -> Iterator[Callable[[type[Force]], str]]:
    """``registered(cls)`` registers a force class for this test only; returns its name."""
    added: list[str] = []

    def register(cls: type[Force]) -> str:
        register_force(cls)
        added.append(cls.type_name)
        return cls.type_name

    yield register
    for name in added:
        FORCE_TYPES.pop(name, None)


def _not_applied(name: str) -> set[str]:
    return {
        check
        for check in GENERIC_CHECKS
        for dim in DIMS
        if run_generic_check(check, registered_examples(name, dim))
    }


def test_registered_throwaway_forces_get_every_generic_check(registered):
    """Two forces defined here, registered and nothing else: every generic check runs on
    them (all but the two that do not apply to an external nonlinear well)."""
    well, centroid = registered(QuarticWell), registered(CentroidSpring)
    assert force_type(well) is QuarticWell and force_type(centroid) is CentroidSpring
    assert _not_applied(centroid) == set()
    assert _not_applied(well) == {
        "internal_forces_sum_to_zero",
        "linear_forces_have_constant_jacobians",
    }
    # a scene file names them by their types, through the same registry
    text = "dimension = 1\n[particles]\nmass = 1.0\npositions = [0.5, 2.0]\n[[forces]]\n"
    text += f'type = "{well}"\na = 2.0\npoint = [0.0]\n[[forces]]\ntype = "{centroid}"\nk = 1.0\n'
    first, second = scene_from_dict(tomllib.loads(text)).force_terms
    assert isinstance(first, QuarticWell) and isinstance(second, CentroidSpring)


class _WrongJacobian(QuarticWell):
    type_name: ClassVar[str] = "test_wrong_jacobian"

    def jacobians(self, x, v, masses):
        f_x, f_v = super().jacobians(x, v, masses)
        return sp.csr_matrix(0.99 * f_x), f_v


@dataclass(frozen=True, eq=False, repr=False)
class _LyingCertificate(QuarticWell):
    """A hill (a < 0) that claims its stiffness is PSD."""

    type_name: ClassVar[str] = "test_lying_certificate"

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        return ForceExample(cls(-1.0, np.zeros(dim)), *_random_state(3, dim, 0))

    def stiffness_is_semidefinite(self, x, v, masses):
        return True


@dataclass(frozen=True, eq=False, repr=False)
class _FalselyLinear(QuarticWell):
    type_name: ClassVar[str] = "test_falsely_linear"

    @property
    def linear(self) -> bool:
        return True


@pytest.mark.parametrize(
    "cls, check",
    [
        (_WrongJacobian, "jacobians_match_central_differences"),
        (_LyingCertificate, "semidefinite_certificates_never_lie"),
        (_FalselyLinear, "linear_forces_have_constant_jacobians"),
    ],
)
def test_the_generic_checks_catch_a_wrong_force(registered, cls, check):
    name = registered(cls)
    with pytest.raises(AssertionError):
        run_generic_check(check, registered_examples(name, 2))


def test_register_force_refuses_what_the_generic_tests_could_not_check(registered):
    class NoExample(QuarticWell):
        type_name: ClassVar[str] = "test_no_example"
        example = Force.example

    class Nameless(QuarticWell):
        type_name: ClassVar[str] = ""

    class Impostor(QuarticWell):
        type_name: ClassVar[str] = "springs"

    with pytest.raises(InvalidParameterError, match="must implement the classmethod example"):
        register_force(NoExample)
    with pytest.raises(InvalidParameterError, match="type_name must be a non-empty string"):
        register_force(Nameless)
    with pytest.raises(InvalidParameterError, match="'springs' is already registered"):
        register_force(Impostor)
    with pytest.raises(InvalidParameterError, match="must be a Force subclass"):
        register_force(dict)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="'module:Class' with a type_name"):
        register_force("dampstab.sph:SPHForce")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameterError, match="differs from"):
        register_force(QuarticWell, type_name="well")
    registered(QuarticWell)
    assert register_force(QuarticWell) is QuarticWell  # registering it again is harmless
    assert "test_no_example" not in FORCE_TYPES and "" not in FORCE_TYPES
    assert FORCE_TYPES["springs"] is Springs


def test_registry_types_and_lazy_sph_entry():
    assert list(FORCE_TYPES)[:5] == ["gravity", "drag", "springs", "anchor", "sph"]
    for name, entry in FORCE_TYPES.items():
        if isinstance(entry, str):
            assert name == "sph" and entry == "dampstab.sph:SPHForce"
        else:
            assert issubclass(entry, Force) and entry.type_name == name
    with pytest.raises(UnknownMethodError, match="unknown force type 'spring'"):
        force_type("spring")
    assert force_type("sph").type_name == "sph"  # the lazy entry resolves to its class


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


def test_scenes_without_sph_never_import_it():
    code = (
        "import sys, dampstab.particles as P; s = P.chain(3, k=1.0, dimension=2); "
        "s.jacobians(); s.forces(); "
        "assert 'dampstab.sph' not in sys.modules, 'sph imported'; "
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("damping", [0.0, 0.7])
def test_the_compiled_spring_pass_is_the_numpy_path_to_rounding(monkeypatch, damping):
    """Springs.evaluate's numba pass (from NUMBA_MIN_SPRINGS springs) against the numpy path,
    damped and undamped, and a zero-length spring refused the same way on both."""
    pytest.importorskip("numba")
    from dampstab.particles import grid
    from dampstab.particles.forces import springs as springs_module

    if springs_module._compiled_pass() is None:
        pytest.skip("numba's JIT is disabled")
    scene = grid(50, 50, k=100.0, c=damping, drag=0.1, dimension=3)
    springs = next(f for f in scene.force_terms if isinstance(f, Springs))
    assert springs.n_springs >= springs_module.NUMBA_MIN_SPRINGS
    rng = np.random.default_rng(4)
    x = scene.positions + 0.01 * rng.standard_normal(scene.positions.shape)
    v = rng.standard_normal(x.shape)
    fast = springs.evaluate(x, v, scene.masses)
    monkeypatch.setattr(springs_module, "NUMBA_MIN_SPRINGS", 10**12)  # the numpy path
    slow = springs.evaluate(x, v, scene.masses)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12 * np.abs(slow).max())
    monkeypatch.undo()
    a, b = springs.pairs[7]
    x[b] = x[a]  # spring 7 (and any other between them) has no direction
    with pytest.raises(InvalidParameterError, match="zero length"):
        springs.evaluate(x, v, scene.masses)
