"""Damped springs: between particle pairs (:class:`Springs`) and to fixed points
(:class:`AnchorSprings`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from dampstab import _kernels
from dampstab._validation import InvalidParameterError

from ._base import (
    FloatArray,
    Force,
    ForceExample,
    IntArray,
    SparseMatrix,
    _diagonal_matrix,
    _zero_matrix,
    random_state,
    register_force,
)
from ._config import (
    ConfigTable,
    SceneInfo,
    _check_state,
    _compact,
    _float_array,
    _frozen,
    _is_number,
    _per_item,
    _short_repr,
)
from ._pairs import _assemble_on_pattern, _pair_pattern, _scatter_pair_forces

__all__ = ["AnchorSprings", "Springs"]

#: Springs from which :meth:`Springs.evaluate` takes the compiled pass of
#: :mod:`~dampstab.particles.forces._springs_numba` (6.5–11× the numpy path on 37 446 springs):
#: below it the numpy path is as fast and importing numba (~0.3 s, once per process) does not pay.
NUMBA_MIN_SPRINGS: int = 4096


def _compiled_pass() -> Any:
    """The jitted spring-force loop, or None where numba is missing or disabled (the gate and
    the loader of the other jitted code, :mod:`dampstab._kernels`)."""
    if not _kernels._numba_wanted():
        return None
    try:
        return _kernels._numba_module("dampstab.particles.forces._springs_numba").spring_forces
    except ImportError:
        return None


@register_force
@dataclass(frozen=True, eq=False, repr=False)
class Springs(Force):
    r"""Damped Hookean springs between particle pairs, vectorized over springs.

    For a spring between particles ``i`` and ``j`` with ``d = x_j − x_i``,
    length ``ℓ = |d|``, direction ``u = d/ℓ`` and relative velocity
    ``w = v_j − v_i``, the force on ``i`` is

    .. math:: f = \left[k(ℓ − L) + c\,(u·w)\right] u,

    and ``−f`` acts on ``j`` (equal and opposite: momentum is conserved, and so
    is angular momentum, as ``f ∥ d``).

    Parameters
    ----------
    pairs : array_like of int, shape (m, 2)
        The particle pairs (no self-pairs, no duplicates in either order).
    k : float or array_like, shape (m,)
        Stiffnesses (≥ 0).
    rest_length : float or array_like, shape (m,)
        Rest lengths ``L`` (≥ 0). :meth:`at_rest` takes them from positions.
    c : float or array_like, shape (m,), optional
        Damping coefficients (≥ 0) of the relative velocity along the spring.
    clamp_compression : bool, optional
        If True, :meth:`solver_jacobians` drops the transverse term where a
        spring is compressed (``ℓ < L``), as cloth codes do [2]_ (Baraff and
        Witkin [1]_ discuss the indefinite Jacobian this avoids). Forces and
        :meth:`jacobians` are unchanged: the clamp affects only the matrix an
        implicit solver uses.
    name : str, optional

    Notes
    -----
    With ``P = I − u uᵀ`` and ``B_x = ∂f/∂d``, ``B_v = ∂f/∂w``:

    .. math::

        B_x &= k\left[u u^T + \left(1 − \tfrac{L}{ℓ}\right) P\right]
               + \tfrac{c}{ℓ}\left[u\,(P w)^T + (u·w)\,P\right], \\
        B_v &= c\,u u^T.

    The transverse stiffness ``k (1 − L/ℓ) P`` is negative under compression:
    a compressed spring buckles sideways, and the Jacobian -- and with it the
    scene's linearization -- is indefinite. That is physics, not round-off
    (the analysis reports those modes as ill-posed); the clamp replaces
    ``1 − L/ℓ`` by ``max(0, 1 − L/ℓ)`` in the solver's matrix only. The
    damping term's position derivative ``(c/ℓ)[…]`` is kept: it vanishes at
    rest (``w = 0``) and makes ``∂F/∂x`` non-symmetric otherwise.

    Blocks are assembled by :func:`assemble_pair_blocks` from arrays of shape
    (m, d, d), so there is no Python loop per spring. A spring of zero length
    has no direction: it is an error if it has ``L > 0`` or ``c > 0``.

    The force is declared affine (``linear``) only when every rest length and
    every damping coefficient is zero. (In 1-D a spring is affine only while its
    ends do not pass through each other, so it is not declared linear either;
    Newton then converges in one iteration and confirms it in a second.)

    References
    ----------
    .. [1] D. Baraff and A. Witkin, "Large steps in cloth simulation",
       SIGGRAPH 98, 43-54, 1998.
    .. [2] K.-J. Choi and H.-S. Ko, "Stable but responsive cloth", ACM Trans.
       Graph. 21(3), 604-611, 2002.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.array([[0.0, 0.0], [2.0, 0.0]])
    >>> s = Springs([[0, 1]], k=3.0, rest_length=1.0)
    >>> s.evaluate(x, np.zeros_like(x), np.ones(2))
    array([[ 3.,  0.],
           [-3.,  0.]])
    """

    pairs: IntArray
    k: FloatArray | float
    rest_length: FloatArray | float
    c: FloatArray | float = 0.0
    clamp_compression: bool = False
    name: str = "springs"
    type_name: ClassVar[str] = "springs"

    def __post_init__(self) -> None:
        pairs = np.asarray(self.pairs)
        if pairs.size == 0:
            pairs = pairs.reshape(0, 2)
        if pairs.ndim != 2 or pairs.shape[1] != 2 or not np.issubdtype(pairs.dtype, np.integer):
            raise InvalidParameterError(
                f"pairs must be integers of shape (m, 2), got shape {pairs.shape}"
            )
        if np.any(pairs < 0):
            raise InvalidParameterError("pairs must hold particle indices >= 0")
        if np.any(pairs[:, 0] == pairs[:, 1]):
            s = int(np.flatnonzero(pairs[:, 0] == pairs[:, 1])[0])
            raise InvalidParameterError(
                f"pairs[{s}] connects particle {int(pairs[s, 0])} to itself"
            )
        duplicate = _first_duplicate_pair(pairs)
        if duplicate is not None:
            a, b = duplicate
            raise InvalidParameterError(
                f"pairs[{b}] duplicates pairs[{a}] "
                f"(particles {int(pairs[b, 0])}, {int(pairs[b, 1])})"
            )
        m = pairs.shape[0]
        object.__setattr__(self, "pairs", _frozen(pairs.astype(np.intp)))
        object.__setattr__(self, "k", _per_item(self.k, m, "k"))
        object.__setattr__(self, "c", _per_item(self.c, m, "c"))
        object.__setattr__(self, "rest_length", _per_item(self.rest_length, m, "rest_length"))
        object.__setattr__(self, "clamp_compression", bool(self.clamp_compression))
        # facts of the parameters read at every evaluation, computed once
        object.__setattr__(self, "_max_index", int(pairs.max()) if m else -1)
        object.__setattr__(self, "_damped", bool(np.any(self.c > 0)))

    @classmethod
    def at_rest(
        cls,
        positions: ArrayLike,
        pairs: ArrayLike,
        k: ArrayLike,
        c: ArrayLike = 0.0,
        *,
        clamp_compression: bool = False,
        name: str = "springs",
    ) -> Springs:
        """Springs whose rest lengths are the distances in ``positions``, shape (n, d)."""
        x = _check_state(positions, "positions")
        p = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
        if p.size and (p.min() < 0 or p.max() >= x.shape[0]):
            raise InvalidParameterError(f"pairs must index the {x.shape[0]} positions")
        rest = np.linalg.norm(x[p[:, 1]] - x[p[:, 0]], axis=1)
        return cls(p, k=k, rest_length=rest, c=c, clamp_compression=clamp_compression, name=name)

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """9 random springs on 6 particles, both orientations, stretched and compressed by up to
        40 %, some undamped; clamped or not at random."""
        n, m = 6, 9
        x, v, masses = random_state(rng, n, dim)
        first, second = np.triu_indices(n, 1)
        chosen = rng.choice(first.size, size=m, replace=False)
        pairs = np.column_stack([first[chosen], second[chosen]])
        flip = rng.random(m) < 0.5
        pairs[flip] = pairs[flip][:, ::-1]
        length = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
        rest = length * rng.uniform(0.6, 1.4, m)
        c = rng.uniform(0.1, 2.0, m) * (rng.random(m) < 0.7)
        force = cls(
            pairs,
            k=rng.uniform(1.0, 5.0, m),
            rest_length=rest,
            c=c,
            clamp_compression=bool(rng.random() < 0.5),
        )
        return ForceExample(force, x, v, masses)

    # -- geometry --------------------------------------------------------------------------

    @property
    def n_springs(self) -> int:
        return int(self.pairs.shape[0])

    def check_compatible(self, n: int, dim: int) -> None:
        self._check_indices(n)

    def _check_indices(self, n: int) -> None:
        if self._max_index >= n:
            raise InvalidParameterError(
                f"springs {self.name!r} reference particle {self._max_index}, but there are {n}"
            )

    def _geometry(self, x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        self._check_indices(x.shape[0])
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        d = x[j] - x[i]
        length = np.sqrt(np.einsum("mk,mk->m", d, d))
        degenerate = length == 0
        if degenerate.any():
            singular = degenerate & ((self.rest_length > 0) | (self.c > 0))
            if singular.any():
                s = int(np.flatnonzero(singular)[0])
                raise InvalidParameterError(
                    f"spring {s} of {self.name!r} (particles {int(i[s])}, {int(j[s])}) "
                    "has zero length: "
                    "its direction is undefined"
                )
        safe = np.where(degenerate, 1.0, length)
        u = d / safe[:, None]  # zero where degenerate (then L = c = 0 and the force is k·d = 0)
        return d, length, u

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        if self.n_springs >= NUMBA_MIN_SPRINGS:
            compiled = _compiled_pass()
            if compiled is not None:  # one compiled pass (see _springs_numba)
                self._check_indices(x.shape[0])
                out = np.empty((x.shape[0], x.shape[1]))
                first, second = self.pairs[:, 0], self.pairs[:, 1]
                bad = compiled(
                    np.ascontiguousarray(x, dtype=float),
                    np.ascontiguousarray(v, dtype=float),
                    first,
                    second,
                    self.k,
                    self.rest_length,
                    self.c,
                    self._damped,
                    out,
                )
                if bad < 0:
                    return out
                self._geometry(x)  # raises the zero-length error naming the spring
        d, length, u = self._geometry(x)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        tension = self.k * (length - self.rest_length)
        if self._damped:  # (the relative velocities are not gathered for undamped springs)
            tension += self.c * np.einsum("mk,mk->m", u, v[j] - v[i])
        return _scatter_pair_forces(i, j, np.multiply(u, tension[:, None], out=u), x.shape[0])

    def _blocks(
        self, x: FloatArray, v: FloatArray, *, clamp: bool
    ) -> tuple[FloatArray, FloatArray]:
        d, length, u = self._geometry(x)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        dim = x.shape[1]
        w = v[j] - v[i]
        eye = np.eye(dim)[None, :, :]
        uu = u[:, :, None] * u[:, None, :]
        transverse = eye - uu
        # L/ℓ with ℓ = 0 only where L = 0 (checked in _geometry): the ratio is then 0
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(length > 0, self.rest_length / np.where(length > 0, length, 1.0), 0.0)
        stretch = 1.0 - ratio
        if clamp:
            stretch = np.maximum(stretch, 0.0)
        # k (uuᵀ + s P), formed in place: each (m, d, d) temporary is fresh memory (72 MB at
        # 10⁶ springs in 3-D), and the same products and sums in any order of operands
        block_x = stretch[:, None, None] * transverse
        block_x += uu
        block_x *= self.k[:, None, None]
        has_damping = self.c > 0
        # the dashpots' position derivative is c/ℓ [u (Pw)ᵀ + (u·w) P]: exactly zero where the
        # ends move alike (a scene at rest), and then not formed (five (m, d, d) temporaries)
        if np.any(w[has_damping]):
            inv_length = np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
            pw = np.einsum("mab,mb->ma", transverse, w)
            uw = np.einsum("mk,mk->m", u, w)
            block_x += (self.c * inv_length)[:, None, None] * (
                u[:, :, None] * pw[:, None, :] + uw[:, None, None] * transverse
            )
        block_v = np.multiply(uu, self.c[:, None, None], out=uu)  # (uu is not needed again)
        return block_x, block_v

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        block_x, block_v = self._blocks(x, v, clamp=False)
        return self._assemble(block_x, block_v, x.shape[0])

    def solver_jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        block_x, block_v = self._blocks(x, v, clamp=self.clamp_compression)
        return self._assemble(block_x, block_v, x.shape[0])

    def _assemble(
        self, block_x: FloatArray, block_v: FloatArray, n: int
    ) -> tuple[SparseMatrix, SparseMatrix]:
        pattern = _pair_pattern(self.pairs[:, 0], self.pairs[:, 1], n, block_x.shape[1])
        f_x = _assemble_on_pattern(pattern, block_x, -1.0)
        if np.any(self.c > 0):
            f_v = _assemble_on_pattern(pattern, block_v, -1.0)
        else:
            f_v = _zero_matrix(n * block_v.shape[1])
        return f_x, f_v

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        _, length, _ = self._geometry(x)
        return float(0.5 * np.sum(self.k * (length - self.rest_length) ** 2))

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        """Certified when no spring is compressed and the damped ones have no relative velocity.

        Then each block ``B = k[uuᵀ + (1 − L/ℓ)P]`` is PSD, and so is its pair
        assembly ``[[1, −1], [−1, 1]] ⊗ B``; the damping term (non-symmetric)
        vanishes.
        """
        _, length, _ = self._geometry(x)
        if np.any(length < self.rest_length):
            return False
        damped = self.c > 0
        if not damped.any():
            return True
        i, j = self.pairs[damped, 0], self.pairs[damped, 1]
        return bool(np.all(v[j] == v[i]))

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # −∂F/∂v assembles c uuᵀ blocks as [[1, −1], [−1, 1]] ⊗ c uuᵀ, c ≥ 0

    @property
    def linear(self) -> bool:
        return not (np.any(self.rest_length > 0) or np.any(self.c > 0))

    @property
    def conserves_momentum(self) -> bool:
        return True

    def transverse_stiffness(self, x: ArrayLike) -> FloatArray:
        """Per spring ``k (1 − L/ℓ)``: negative where compressed (the indefinite term)."""
        _, length, _ = self._geometry(_check_state(x, "x"))
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(length > 0, self.rest_length / np.where(length > 0, length, 1.0), 0.0)
        return self.k * (1.0 - ratio)

    def to_config(self) -> dict[str, Any]:
        return {
            "type": self.type_name,
            "name": self.name,
            "pairs": self.pairs.tolist(),
            "k": _compact(self.k),
            "c": _compact(self.c),
            "rest_length": _compact(self.rest_length),
            "clamp_compression": self.clamp_compression,
        }

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> Springs:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        pairs = cfg.take_indices("pairs", scene_info.n, (None, 2))
        m = pairs.shape[0]
        if m == 0:
            raise cfg.key_error("pairs", "must list at least one pair")
        self_pair = pairs[:, 0] == pairs[:, 1]
        if self_pair.any():
            s = int(np.flatnonzero(self_pair)[0])
            raise cfg.key_error(
                "pairs", f"entry {s} connects particle {int(pairs[s, 0])} to itself"
            )
        duplicate = _first_duplicate_pair(pairs)
        if duplicate is not None:
            a, b = duplicate
            raise cfg.key_error(
                "pairs", f"entry {b} ({int(pairs[b, 0])}, {int(pairs[b, 1])}) duplicates entry {a}"
            )
        k = cfg.take_per_item("k", m, nonnegative=True)
        c = cfg.take_per_item("c", m, 0.0, nonnegative=True)
        initial = np.linalg.norm(
            scene_info.positions[pairs[:, 1]] - scene_info.positions[pairs[:, 0]], axis=1
        )
        rest = cfg.take_per_item("rest_length", m, None, nonnegative=True)
        if rest is None:
            rest = initial
        clamp = cfg.take_bool("clamp_compression", False)
        cfg.finish()
        zero = (initial == 0) & ((rest > 0) | (c > 0))
        if zero.any():
            s = int(np.flatnonzero(zero)[0])
            raise cfg.key_error(
                "pairs",
                f"entry {s} ({int(pairs[s, 0])}, {int(pairs[s, 1])}) joins two particles "
                "at the same position: "
                "a zero-length spring has no direction",
            )
        return cls(pairs, k=k, rest_length=rest, c=c, clamp_compression=clamp, name=name)


def _first_duplicate_pair(pairs: IntArray) -> tuple[int, int] | None:
    """Indices (first, repeat) of the first pair listed twice in either order, or None."""
    if pairs.shape[0] < 2:
        return None
    key = np.sort(pairs, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    sorted_key = key[order]
    same = np.all(sorted_key[1:] == sorted_key[:-1], axis=1)
    if not same.any():
        return None
    # among all duplicates, report the repeat that appears earliest in the file
    dup_positions = np.flatnonzero(same)
    repeats = np.maximum(order[dup_positions], order[dup_positions + 1])
    firsts = np.minimum(order[dup_positions], order[dup_positions + 1])
    s = int(np.argmin(repeats))
    return int(firsts[s]), int(repeats[s])


# --------------------------------------------------------------------------------------------
# anchors
# --------------------------------------------------------------------------------------------


@register_force
@dataclass(frozen=True, eq=False, repr=False)
class AnchorSprings(Force):
    """Zero-rest-length damped springs tying particles to fixed points.

    ``F_i = −k_i (x_i − p_i) − c_i v_i`` for each anchored particle ``i``.

    Parameters
    ----------
    particles : array_like of int, shape (p,)
        The anchored particles (each at most once).
    point : array_like, shape (d,) or (p, d)
        The anchor point, shared or one per particle.
    k, c : float or array_like, shape (p,)
        Stiffness and damping (≥ 0).
    name : str, optional

    Notes
    -----
    The fixed end does not move, so the relative velocity is ``v_i``; with zero
    rest length a spring's direction is undefined at the anchor point, and the
    damping is isotropic (the regular choice, and the one that keeps the force
    affine). ``∂F/∂x = −diag(k ⊗ 1_d)``, ``∂F/∂v = −diag(c ⊗ 1_d)`` on the
    anchored particles' rows.
    """

    particles: IntArray
    point: FloatArray
    k: FloatArray | float
    c: FloatArray | float = 0.0
    name: str = "anchor"
    type_name: ClassVar[str] = "anchor"

    def __post_init__(self) -> None:
        idx = np.atleast_1d(np.asarray(self.particles))
        if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
            raise InvalidParameterError(
                f"particles must be a list of integer indices, got {_short_repr(self.particles)}"
            )
        idx = idx.astype(np.intp)
        if np.any(idx < 0):
            raise InvalidParameterError("particles must hold indices >= 0")
        if np.unique(idx).size != idx.size:
            raise InvalidParameterError("particles lists a particle more than once")
        count = idx.size
        point = _float_array(self.point, "point")
        if point.ndim == 1:
            point = np.broadcast_to(point, (count, point.shape[0]))
        if point.ndim != 2 or point.shape[0] != count or not np.all(np.isfinite(point)):
            raise InvalidParameterError(f"point must be finite of shape (d,) or ({count}, d)")
        object.__setattr__(self, "particles", _frozen(idx))
        object.__setattr__(self, "point", _frozen(point))
        object.__setattr__(self, "k", _per_item(self.k, count, "k"))
        object.__setattr__(self, "c", _per_item(self.c, count, "c"))

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """3 of 5 particles anchored to one shared point or one point each, some undamped."""
        n = 5
        x, v, masses = random_state(rng, n, dim)
        particles = rng.choice(n, size=3, replace=False)
        point = rng.standard_normal((3, dim) if rng.random() < 0.5 else dim)
        c = rng.uniform(0.1, 2.0, 3) * (rng.random(3) < 0.7)
        return ForceExample(cls(particles, point, k=rng.uniform(0.5, 4.0, 3), c=c), x, v, masses)

    def check_compatible(self, n: int, dim: int) -> None:
        if self.particles.size and int(self.particles.max()) >= n:
            raise InvalidParameterError(
                f"anchor {self.name!r} references particle {int(self.particles.max())}, "
                f"but there are {n}"
            )
        if self.point.shape[1] != dim:
            raise InvalidParameterError(
                f"anchor point is {self.point.shape[1]}-D but the scene is {dim}-D"
            )

    def _check(self, x: FloatArray) -> None:
        self.check_compatible(*x.shape)

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        self._check(x)
        out = np.zeros_like(x, dtype=float)
        idx = self.particles
        out[idx] = -self.k[:, None] * (x[idx] - self.point) - self.c[:, None] * v[idx]
        return out

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        self._check(x)
        n, d = x.shape
        dofs = (self.particles[:, None] * d + np.arange(d)[None, :]).ravel()
        diag_k = np.zeros(n * d)
        diag_c = np.zeros(n * d)
        diag_k[dofs] = -np.repeat(self.k, d)
        diag_c[dofs] = -np.repeat(self.c, d)
        return _diagonal_matrix(diag_k), _diagonal_matrix(diag_c)

    @property
    def linear(self) -> bool:
        return True

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        self._check(x)
        r = x[self.particles] - self.point
        return float(0.5 * np.sum(self.k * np.einsum("pk,pk->p", r, r)))

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # −∂F/∂x = diag(k ⊗ 1_d), k ≥ 0

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # −∂F/∂v = diag(c ⊗ 1_d), c ≥ 0

    def to_config(self) -> dict[str, Any]:
        shared = bool(np.all(self.point == self.point[:1]))
        return {
            "type": self.type_name,
            "name": self.name,
            "particles": self.particles.tolist(),
            "point": self.point[0].tolist() if shared else self.point.tolist(),
            "k": _compact(self.k),
            "c": _compact(self.c),
        }

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> AnchorSprings:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        raw = cfg.take_raw("particles")
        if isinstance(raw, int) and not isinstance(raw, bool):
            raw = [raw]  # a single particle may be given as a number
        idx = cfg.check_particle_set(
            "particles", cfg.check_indices("particles", raw, scene_info.n, (None,))
        )
        point_raw = cfg.take_raw("point")
        dim = scene_info.dim
        if dim == 1 and _is_number(point_raw):
            point = np.array([cfg.check_float("point", point_raw)])
        elif isinstance(point_raw, list) and point_raw and isinstance(point_raw[0], list):
            point = cfg.check_array("point", point_raw, (idx.size, dim))
        else:
            point = cfg.check_array("point", point_raw, (dim,))
        k = cfg.take_per_item("k", idx.size, nonnegative=True)
        c = cfg.take_per_item("c", idx.size, 0.0, nonnegative=True)
        cfg.finish()
        return cls(idx, point, k=k, c=c, name=name)
