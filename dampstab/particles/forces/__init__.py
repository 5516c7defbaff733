"""Particle forces: small objects that return forces and their sparse Jacobians.

A scene's force is the sum of its force terms (PySPH-style accumulation, but
with explicit signatures). Every term is a :class:`Force`:

* ``evaluate(x, v, masses)`` returns the force on every particle, shape (n, d);
* ``jacobians(x, v, masses)`` returns the exact ``(∂F/∂x, ∂F/∂v)`` as
  ``scipy.sparse`` CSR matrices of shape (n·d, n·d), where row and column
  ``i·d + k`` is particle ``i``'s ``k``-th component;
* ``solver_jacobians(x, v, masses)`` returns the matrices an implicit solver
  should use in its Newton matrix -- the exact Jacobians unless the force
  deliberately approximates them (``Springs(clamp_compression=True)``).

Nothing is assembled until asked: evaluating forces never builds a Jacobian, and
the neighbour search of SPH is imported only when a scene uses ``type = "sph"``
(see :data:`FORCE_TYPES`).

To add a force type:

1. subclass :class:`Force` (a frozen dataclass with a ``name`` field is the
   house style) and set ``type_name``; implement :meth:`Force.evaluate` and
   :meth:`Force.jacobians`, vectorized (no Python loop per particle or pair);
   override :attr:`Force.linear`, :attr:`Force.conserves_momentum` and
   :meth:`Force.potential_energy` where they apply;
2. implement :meth:`Force.from_config`, reading the TOML table through a
   :class:`ConfigTable` so that wrong types, shapes and unknown keys give a
   :class:`~dampstab._validation.SceneError` naming the key and the file;
3. register it in :data:`FORCE_TYPES` (a class, or a lazy ``"module:Class"``
   string for forces with heavy imports).

The generic tests in ``tests/test_forces.py`` are parametrized over the
registered types, so a new force is checked against central differences and for
momentum conservation automatically once it has an example configuration there.

References
----------
.. [1] D. Baraff and A. Witkin, "Large steps in cloth simulation", Proc.
   SIGGRAPH 98, pp. 43-54, 1998. doi:10.1145/280814.280821
.. [2] K.-J. Choi and H.-S. Ko, "Stable but responsive cloth", ACM Trans. Graph.
   21(3) (Proc. SIGGRAPH 2002), pp. 604-611, 2002. doi:10.1145/566654.566624
"""

from __future__ import annotations

import abc
import importlib
import math
import reprlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, SceneError, UnknownMethodError

from .. import _assembly

__all__ = [
    "FORCE_TYPES",
    "AnchorSprings",
    "ConfigTable",
    "Force",
    "Gravity",
    "LinearDrag",
    "SceneInfo",
    "Springs",
    "assemble_pair_blocks",
    "force_type",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
SparseMatrix = sp.csr_matrix


# --------------------------------------------------------------------------------------------
# configuration helpers (shared with the scene loader and with dampstab.sph)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SceneInfo:
    """What a force's :meth:`Force.from_config` may know about the scene being loaded.

    Attributes
    ----------
    n : int
        Number of particles.
    dim : int
        Spatial dimension, 1, 2 or 3.
    positions : ndarray, shape (n, dim)
        Initial positions (read-only).
    masses : ndarray, shape (n,)
        Particle masses (read-only).
    where : str
        Location for error messages, e.g. ``"scene.toml: forces[2]"``.
    path : Path or None
        The scene file, if any (to resolve relative file names).
    """

    n: int
    dim: int
    positions: FloatArray
    masses: FloatArray
    where: str = "scene: forces"
    path: Path | None = None


_REQUIRED = object()


_REPR = reprlib.Repr()  # (keyword arguments need Python 3.12)
_REPR.maxstring, _REPR.maxlong, _REPR.maxother, _REPR.maxlist, _REPR.maxlevel = 60, 30, 60, 4, 2


def _short_repr(value: Any) -> str:
    """``repr(value)`` cut to a readable length: error messages stay one short line."""
    return _REPR.repr(value)


def _describe_huge(value: int) -> str:
    """A short description of an integer beyond the float range (not its 400 digits)."""
    return f"an integer of {len(str(abs(int(value))))} digits"


def _fits_float(value: Any) -> bool:
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


class ConfigTable:
    """Read and validate the keys of one TOML table; every error names the key and the file.

    Each ``take_*`` method removes a key; :meth:`finish` then rejects any key
    left over, so nothing in a scene file is silently ignored.

    Parameters
    ----------
    table : mapping
        The parsed TOML table.
    where : str
        Prefix of error messages, e.g. ``"scene.toml: forces[2]"``; a key ``k``
        is reported as ``"scene.toml: forces[2].k"``.

    Examples
    --------
    >>> cfg = ConfigTable({"k": 2.0, "kk": 1}, "demo.toml: forces[0]")
    >>> cfg.take_float("k", positive=True)
    2.0
    >>> cfg.finish()
    Traceback (most recent call last):
    ...
    dampstab._validation.SceneError: demo.toml: forces[0]: unknown key 'kk' (allowed: k)
    """

    def __init__(self, table: Mapping[str, Any], where: str) -> None:
        if not isinstance(table, Mapping):
            raise SceneError(f"{where} must be a table, got {type(table).__name__}")
        self._table = dict(table)
        self._allowed: list[str] = []
        self.where = where

    def key_error(self, key: str, message: str) -> SceneError:
        """A :class:`SceneError` for ``key``: ``"<where>.<key> <message>"``."""
        return SceneError(f"{self.where}.{key} {message}")

    def has(self, key: str) -> bool:
        """Whether ``key`` is present (and not yet taken)."""
        return key in self._table

    def _take(self, key: str, default: Any) -> Any:
        if key not in self._allowed:
            self._allowed.append(key)
        if key in self._table:
            return self._table.pop(key)
        if default is _REQUIRED:
            raise SceneError(f"{self.where}: missing required key '{key}'")
        return default

    def take_raw(self, key: str, default: Any = _REQUIRED) -> Any:
        """The value of ``key`` as parsed, unvalidated."""
        return self._take(key, default)

    def take_str(self, key: str, default: Any = _REQUIRED, *, choices: Any = None) -> Any:
        """A string (optionally one of ``choices``)."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        if not isinstance(value, str):
            raise self.key_error(key, f"must be a string, got {_short_repr(value)}")
        if choices is not None and value not in choices:
            raise self.key_error(
                key, f"must be one of {', '.join(sorted(choices))}; got {_short_repr(value)}"
            )
        return value

    def take_bool(self, key: str, default: Any = _REQUIRED) -> Any:
        """A boolean (``true``/``false``; numbers are not accepted)."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        if not isinstance(value, bool):
            raise self.key_error(key, f"must be true or false, got {_short_repr(value)}")
        return value

    def take_float(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> Any:
        """A finite number, optionally > 0 or ≥ 0."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        return self.check_float(key, value, positive=positive, nonnegative=nonnegative)

    def check_float(
        self, key: str, value: Any, *, positive: bool = False, nonnegative: bool = False
    ) -> float:
        """Validate a scalar already taken (see :meth:`take_float`)."""
        if not _is_number(value):
            raise self.key_error(key, f"must be a number, got {_short_repr(value)}")
        try:
            out = float(value)
        except OverflowError:  # a TOML integer beyond the float range
            raise self.key_error(
                key, f"must be finite, got {_describe_huge(value)} (beyond the float range)"
            ) from None
        if not math.isfinite(out):
            raise self.key_error(key, f"must be finite, got {out}")
        if positive and out <= 0:
            raise self.key_error(key, f"must be > 0, got {out:g}")
        if nonnegative and out < 0:
            raise self.key_error(key, f"must be >= 0, got {out:g}")
        return out

    def check_array(
        self,
        key: str,
        value: Any,
        shape: tuple[int | None, ...],
        *,
        positive: bool = False,
        nonnegative: bool = False,
        integer: bool = False,
    ) -> NDArray[Any]:
        """Validate a (nested) list against ``shape`` (None: any length); return an array."""
        described = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        if not isinstance(value, list):
            raise self.key_error(
                key, f"must be a list of shape {described}, got {_short_repr(value)}"
            )
        try:
            arr = np.array(value, dtype=object)
        except ValueError:
            arr = None
        if (
            arr is None
            or arr.ndim != len(shape)
            or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True))
        ):
            got = "a ragged list" if arr is None else f"shape {arr.shape}"
            raise self.key_error(key, f"must have shape {described}, got {got}")
        flat = arr.reshape(-1)
        if integer:
            bad = [e for e in flat if not isinstance(e, (int, np.integer)) or isinstance(e, bool)]
            if bad:
                raise self.key_error(key, f"must hold integers, got {_short_repr(bad[0])}")
            # a TOML integer may exceed the index type: report it, not an OverflowError
            limit = np.iinfo(np.intp)
            huge = [int(e) for e in flat if not limit.min <= int(e) <= limit.max]
            if huge:
                raise self.key_error(key, f"index {_short_repr(huge[0])} is out of range")
            return np.array(flat.tolist(), dtype=np.intp).reshape(arr.shape)
        bad = [e for e in flat if not _is_number(e)]
        if bad:
            raise self.key_error(key, f"must hold numbers, got {_short_repr(bad[0])}")
        try:
            out = np.array(flat.tolist(), dtype=float).reshape(arr.shape)
        except OverflowError:  # a TOML integer beyond the float range
            huge = next(e for e in flat if not _fits_float(e))
            raise self.key_error(
                key, f"must be finite, got {_describe_huge(huge)} (beyond the float range)"
            ) from None
        nonfinite = ~np.isfinite(out)
        if nonfinite.any():
            idx = tuple(int(i) for i in np.argwhere(nonfinite)[0])
            raise self.key_error(key, f"must be finite, got {out[idx]} at index {idx}")
        if positive and np.any(out <= 0):
            idx = tuple(int(i) for i in np.argwhere(out <= 0)[0])
            raise self.key_error(key, f"must be > 0, got {out[idx]:g} at index {idx}")
        if nonnegative and np.any(out < 0):
            idx = tuple(int(i) for i in np.argwhere(out < 0)[0])
            raise self.key_error(key, f"must be >= 0, got {out[idx]:g} at index {idx}")
        return out

    def take_array(
        self, key: str, shape: tuple[int | None, ...], default: Any = _REQUIRED, **checks: bool
    ) -> Any:
        """A list of numbers of the given shape (see :meth:`check_array`)."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        return self.check_array(key, value, shape, **checks)

    def take_per_item(
        self,
        key: str,
        count: int,
        default: Any = _REQUIRED,
        *,
        positive: bool = False,
        nonnegative: bool = False,
    ) -> Any:
        """A scalar or a list of ``count`` numbers, returned as an array of shape (count,)."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        if isinstance(value, list):
            return self.check_array(
                key, value, (count,), positive=positive, nonnegative=nonnegative
            )
        scalar = self.check_float(key, value, positive=positive, nonnegative=nonnegative)
        return np.full(count, scalar)

    def take_indices(
        self, key: str, n: int, shape: tuple[int | None, ...], default: Any = _REQUIRED
    ) -> Any:
        """Particle indices in ``[0, n)`` of the given shape."""
        value = self._take(key, default)
        if value is default and default is not _REQUIRED:
            return value
        return self.check_indices(key, value, n, shape)

    def check_indices(self, key: str, value: Any, n: int, shape: tuple[int | None, ...]) -> Any:
        """Validate particle indices already taken (see :meth:`take_indices`)."""
        idx = self.check_array(key, value, shape, integer=True)
        out_of_range = (idx < 0) | (idx >= n)
        if out_of_range.any():
            at = tuple(int(i) for i in np.argwhere(out_of_range)[0])
            raise self.key_error(
                key,
                f"index {int(idx[at])} at {at} is out of range: "
                f"there are {n} particles (0..{n - 1})",
            )
        return idx

    def check_particle_set(self, key: str, idx: Any) -> Any:
        """Require checked indices to name at least one particle, none twice."""
        if idx.size == 0:
            raise self.key_error(key, "must list at least one particle")
        uniq, counts = np.unique(idx, return_counts=True)
        if np.any(counts > 1):
            raise self.key_error(key, f"lists particle {int(uniq[counts > 1][0])} more than once")
        return idx

    def take_name(self, default: str) -> str:
        """The entry's ``name`` (a non-empty string)."""
        name = self.take_str("name", default)
        if not name.strip():
            raise self.key_error("name", "must not be empty")
        return name

    def finish(self) -> None:
        """Raise for any key not taken: unknown keys are errors, never ignored."""
        if self._table:
            unknown = sorted(self._table)
            allowed = ", ".join(self._allowed) or "none"
            plural = "s" if len(unknown) > 1 else ""
            listed = ", ".join(repr(k) for k in unknown)
            raise SceneError(f"{self.where}: unknown key{plural} {listed} (allowed: {allowed})")


# --------------------------------------------------------------------------------------------
# the base class
# --------------------------------------------------------------------------------------------


def _zero_matrix(size: int) -> SparseMatrix:
    return sp.csr_matrix((size, size))


def _diagonal_matrix(diagonal: FloatArray) -> SparseMatrix:
    return sp.csr_matrix(sp.diags(diagonal, format="csr"))


class Force(abc.ABC):
    """A force on the particles of a scene: values and sparse Jacobians.

    Subclasses are frozen dataclasses holding their parameters, with a ``name``
    (the label of the entry, e.g. in "limited by"). See the module docstring for
    the extension contract.

    Attributes
    ----------
    name : str
        The entry's name (unique within a scene).
    type_name : str
        The ``type`` of the entry in scene files (class-level).
    """

    name: str
    type_name: ClassVar[str] = ""

    @abc.abstractmethod
    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        """Forces on all particles.

        Parameters
        ----------
        x, v : ndarray, shape (n, d)
            Positions and velocities.
        masses : ndarray, shape (n,)
            Particle masses.

        Returns
        -------
        ndarray, shape (n, d)
        """

    @abc.abstractmethod
    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        """Exact Jacobians ``(∂F/∂x, ∂F/∂v)``, CSR matrices of shape (n·d, n·d)."""

    def solver_jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        """The Jacobians an implicit solver puts in its Newton matrix.

        The exact :meth:`jacobians` unless the force deliberately approximates
        them (e.g. clamped springs, which keep the Newton matrix definite).
        """
        return self.jacobians(x, v, masses)

    def check_compatible(self, n: int, dim: int) -> None:
        """Raise :class:`InvalidParameterError` if the force cannot act on n particles in dim-D.

        Called once when a :class:`~dampstab.particles.scene.Scene` is built, so
        an index out of range fails then, not in the middle of a run. The
        default accepts everything.
        """
        return None

    @property
    def linear(self) -> bool:
        """True if the force is affine in (x, v) everywhere (constant Jacobians)."""
        return False

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        """True only if ``−∂F/∂x`` is certainly symmetric positive semidefinite at (x, v).

        A cheap certificate that lets the sparse analysis skip its search for
        negative (ill-posed) stiffness, and -- when every term certifies it -- use
        ``−F_x`` as its own symmetric part (no transpose and sum). Its entries should
        then be symmetric bit for bit (``a_ij == a_ji``, as the built-in forces' are);
        symmetry to rounding only is a perturbation of that rounding, which the
        analysis's tolerance absorbs. ``False`` means "not certified", and is always a
        safe answer (the default).
        """
        return False

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        """True only if ``−∂F/∂v`` is certainly symmetric positive semidefinite at (x, v).

        With :meth:`stiffness_is_semidefinite` of every term, it lets the scene analysis
        prove a lower bound of the whole system's stable step at any size
        (:mod:`dampstab.particles._whole_system`). ``False`` is always safe (the default).
        """
        return False

    @property
    def conserves_momentum(self) -> bool:
        """True for internal forces: the forces on all particles sum to zero."""
        return False

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        """Potential energy ``V(x)`` of the force's position-dependent part (``F(x, 0) = −∇V``).

        Purely dissipative forces (drag) return 0.0, the default. A force whose
        position-dependent part has no potential must return ``nan``: the
        simulator then accounts its energy by the work it does.
        """
        return 0.0

    @classmethod
    @abc.abstractmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> Force:
        """Build the force from its ``[[forces]]`` table.

        Parameters
        ----------
        table : mapping
            The entry's keys without ``type``. The loader always sets ``name``
            (the given one, or a default derived from the type).
        scene_info : SceneInfo
            Particle count, dimension, positions, masses and the location
            ``where`` for error messages.

        Raises
        ------
        SceneError
            Naming the key and the file, for any wrong, missing or unknown key.
        """

    def to_config(self) -> dict[str, Any]:
        """The entry's ``[[forces]]`` table (``type``, ``name`` and its keys), for saving scenes.

        Raises
        ------
        NotImplementedError
            For force types that cannot be written back (the default).
        """
        raise NotImplementedError(f"{type(self).__name__} cannot be written to a scene file")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def _compact(values: NDArray[Any]) -> Any:
    """A scalar if all entries are equal (shorter files), else the list."""
    values = np.asarray(values)
    if values.size and values.ndim == 1 and np.all(values == values[0]):
        return values[0].item()
    return values.tolist()


def _float_array(value: Any, name: str) -> FloatArray:
    """``value`` as a float array; a non-numeric value is an error naming ``name``."""
    if isinstance(value, (str, bytes)):
        raise InvalidParameterError(f"{name} must be numeric, got {_short_repr(value)}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InvalidParameterError(f"{name} must be numeric, got {_short_repr(value)}") from None


def _check_state(x: ArrayLike, name: str) -> FloatArray:
    arr = _float_array(x, name)
    if arr.ndim != 2:
        raise InvalidParameterError(f"{name} must have shape (n, d), got {arr.shape}")
    return arr


# --------------------------------------------------------------------------------------------
# sparse assembly from (m, d, d) blocks
# --------------------------------------------------------------------------------------------


def assemble_pair_blocks(
    first: IntArray,
    second: IntArray,
    blocks: FloatArray,
    n: int,
    *,
    antisymmetric_pair: bool = True,
) -> SparseMatrix:
    """Assemble the Jacobian of pair forces from one (d, d) block per pair.

    For a pair force ``f(x_j − x_i)`` acting as ``+f`` on ``i`` and ``−f`` on
    ``j`` with ``B = ∂f/∂(x_j − x_i)``, the Jacobian has the blocks
    ``(i, i) = −B``, ``(i, j) = +B``, ``(j, i) = +B``, ``(j, j) = −B``.

    Parameters
    ----------
    first, second : ndarray of int, shape (m,)
        The particles ``i`` and ``j`` of each pair.
    blocks : ndarray, shape (m, d, d)
        ``B`` per pair.
    n : int
        Number of particles.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n·d, n·d)
        Duplicate entries (a particle in several pairs) are summed; entries that are
        exactly zero are not stored (so the pattern can depend on the state, e.g. a flat
        cloth's out-of-plane entries at rest).
    """
    sign = -1.0 if antisymmetric_pair else 1.0
    return _assemble_on_pattern(_pair_pattern(first, second, n, blocks.shape[1]), blocks, sign)


@dataclass(frozen=True, eq=False)
class _PairPattern:
    """The block sparsity pattern of a pair Jacobian, shared by the matrices over the same pairs.

    Assembly is block by block, not entry by entry: the diagonal blocks are sums over
    each particle's pairs (bincount), the off-diagonal ones are sorted by (row, column)
    as whole d × d blocks -- one sort of ``2m + n`` keys, done once for ``F_x`` and
    ``F_v``, in place of a COO → CSR conversion of ``4m·d²`` entries for each (2-4×
    faster at 10⁶ springs) -- and coinciding blocks (repeated pairs, ``i = j``) are summed.
    """

    n: int
    d: int
    first: NDArray[np.int64]
    second: NDArray[np.int64]
    paired: NDArray[np.int64]  # particles in some pair: the only ones with a diagonal block
    order: NDArray[np.intp]  # the blocks [(i, j)…, (j, i)…, (p, p)…] sorted by (row, column)
    starts: NDArray[np.intp]  # first of each run of coinciding blocks in that order
    block_indices: IntArray  # block-sparse (BSR) column of each distinct block
    block_indptr: IntArray

    @property
    def distinct(self) -> bool:
        """No two blocks coincide (no repeated pair, no ``i = j``): nothing to sum."""
        return self.starts.size == self.order.size


def _pair_pattern(first: IntArray, second: IntArray, n: int, d: int) -> _PairPattern:
    first = np.asarray(first, dtype=np.int64)
    second = np.asarray(second, dtype=np.int64)
    if first.shape != second.shape or first.ndim != 1:
        raise InvalidParameterError(
            f"pairs need one first and one second particle each, got shapes {first.shape} "
            f"and {second.shape}"
        )
    for side, name in ((first, "first"), (second, "second")):
        if side.size and (int(side.min()) < 0 or int(side.max()) >= n):
            raise InvalidParameterError(f"pair particles ({name}) must be in [0, {n})")
    index_dtype = np.int32 if n * d < 2**31 - 1 else np.int64
    if _assembly.wanted(first.size):  # the same arrays by a counting sort, O(m)
        paired, order, starts, block_cols, block_indptr = _assembly.pair_pattern(first, second, n)
        return _PairPattern(
            n,
            d,
            first,
            second,
            paired,
            order,
            starts,
            block_cols.astype(index_dtype),
            block_indptr.astype(index_dtype),
        )
    paired = np.flatnonzero(np.bincount(first, minlength=n) + np.bincount(second, minlength=n))
    block_rows = np.concatenate([first, second, paired])
    block_cols = np.concatenate([second, first, paired])
    keys = block_rows * n + block_cols
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    new_block = np.ones(keys.size, dtype=bool)
    new_block[1:] = keys[1:] != keys[:-1]
    starts = np.flatnonzero(new_block)
    indptr = np.zeros(n + 1, dtype=index_dtype)
    np.cumsum(np.bincount(block_rows[order[starts]], minlength=n), out=indptr[1:])
    indices = block_cols[order[starts]].astype(index_dtype)
    return _PairPattern(n, d, first, second, paired, order, starts, indices, indptr)


def _assemble_on_pattern(pattern: _PairPattern, blocks: FloatArray, sign: float) -> SparseMatrix:
    """The pair Jacobian of ``blocks`` (shape (m, d, d)) on ``pattern``, as CSR without its
    exact zeros."""
    n, d = pattern.n, pattern.d
    size = n * d
    if blocks.shape != (pattern.first.size, d, d):
        raise InvalidParameterError(
            f"blocks must have shape ({pattern.first.size}, {d}, {d}), one per pair, "
            f"got {blocks.shape}"
        )
    if pattern.distinct and _assembly.wanted(pattern.first.size):
        data, indices, indptr = _assembly.pair_csr(
            pattern.first,
            pattern.second,
            pattern.paired,
            pattern.order,
            pattern.block_indptr,
            pattern.block_indices,
            blocks,
            sign,
        )
        matrix = sp.csr_matrix((data, indices, indptr), shape=(size, size))
        if matrix.indices.dtype != indices.dtype:
            # scipy narrowed int64 arrays whose values fit int32; the numpy path's keep the
            # type of its full pattern's count (≥ 2³¹ entries before the zeros are dropped)
            matrix.indices, matrix.indptr = indices, indptr
        matrix.has_sorted_indices = True  # (and no exact zeros: not written)
        return matrix
    flat = blocks.reshape(-1, d * d)
    by_entry = np.ascontiguousarray(flat.T)  # contiguous weights for bincount
    diagonal = np.empty((pattern.paired.size, d * d))
    for entry in range(d * d):
        total = np.bincount(pattern.first, by_entry[entry], minlength=n) + np.bincount(
            pattern.second, by_entry[entry], minlength=n
        )
        diagonal[:, entry] = total[pattern.paired]
    off_diagonal = -sign * flat
    values = np.concatenate([off_diagonal, off_diagonal, sign * diagonal])[pattern.order]
    # blocks coincide only for repeated pairs (or i = j): otherwise nothing to sum
    summed = values if pattern.distinct else np.add.reduceat(values, pattern.starts, axis=0)
    matrix = sp.bsr_matrix(
        (summed.reshape(-1, d, d), pattern.block_indices.copy(), pattern.block_indptr.copy()),
        shape=(size, size),
    ).tocsr()
    # entries that are exactly zero are not stored (in place, O(nnz)): a flat cloth in 3-D
    # has zero out-of-plane components in 5 of the 9 entries of each block at rest, and
    # every later pass (restriction, scaling, mat-vecs, factorizations) would stream them
    matrix.eliminate_zeros()
    return matrix


def _scatter_pair_forces(first: IntArray, second: IntArray, f: FloatArray, n: int) -> FloatArray:
    # bincount per component (d ≤ 3) is much faster than np.add.at
    out = np.empty((n, f.shape[1]))
    for k in range(f.shape[1]):
        out[:, k] = np.bincount(first, f[:, k], minlength=n) - np.bincount(
            second, f[:, k], minlength=n
        )
    return out


def _per_item(value: ArrayLike, count: int, name: str, *, nonnegative: bool = True) -> FloatArray:
    arr = _float_array(value, name)
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    if arr.shape != (count,):
        raise InvalidParameterError(
            f"{name} must be a scalar or have shape ({count},), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must be finite")
    if nonnegative and np.any(arr < 0):
        raise InvalidParameterError(f"{name} must be >= 0, got {arr[arr < 0][0]:g}")
    arr = arr.copy()
    arr.flags.writeable = False
    return arr


def _frozen(arr: NDArray[Any]) -> NDArray[Any]:
    arr = np.array(arr, copy=True)
    arr.flags.writeable = False
    return arr


# --------------------------------------------------------------------------------------------
# gravity and drag
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Gravity(Force):
    """Uniform gravity ``F_i = m_i g``; both Jacobians are zero.

    Parameters
    ----------
    g : array_like, shape (d,)
        Acceleration of gravity (a scalar is accepted in 1-D).
    name : str, optional

    Examples
    --------
    >>> import numpy as np
    >>> Gravity([0.0, -9.81]).evaluate(np.zeros((2, 2)), np.zeros((2, 2)), np.array([1.0, 2.0]))
    array([[  0.  ,  -9.81],
           [  0.  , -19.62]])
    """

    g: FloatArray
    name: str = "gravity"
    type_name: ClassVar[str] = "gravity"

    def __post_init__(self) -> None:
        g = np.atleast_1d(_float_array(self.g, "g"))
        if g.ndim != 1 or not np.all(np.isfinite(g)):
            raise InvalidParameterError(f"g must be a finite vector, got {_short_repr(self.g)}")
        object.__setattr__(self, "g", _frozen(g))

    def check_compatible(self, n: int, dim: int) -> None:
        if dim != self.g.shape[0]:
            raise InvalidParameterError(
                f"g has {self.g.shape[0]} components but the scene is {dim}-D"
            )

    def _check_dim(self, x: FloatArray) -> None:
        self.check_compatible(*x.shape)

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        self._check_dim(x)
        return masses[:, None] * self.g[None, :]

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        size = x.size
        return _zero_matrix(size), _zero_matrix(size)

    @property
    def linear(self) -> bool:
        return True

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        return float(-np.sum(masses * (x @ self.g)))

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # no damping: −∂F/∂v = 0

    def to_config(self) -> dict[str, Any]:
        return {"type": self.type_name, "name": self.name, "g": self.g.tolist()}

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> Gravity:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        g_raw = cfg.take_raw("g")
        if scene_info.dim == 1 and _is_number(g_raw):
            g = np.array([cfg.check_float("g", g_raw)])
        else:
            g = cfg.check_array("g", g_raw, (scene_info.dim,))
        cfg.finish()
        return cls(g=g, name=name)


@dataclass(frozen=True, eq=False, repr=False)
class LinearDrag(Force):
    """Linear drag ``F_i = −k_i v_i``.

    Parameters
    ----------
    k : float or array_like, shape (n,)
        Drag coefficient (≥ 0), one for all particles or one per particle.
    name : str, optional

    Notes
    -----
    ``∂F/∂x = 0`` and ``∂F/∂v = −diag(k_i ⊗ 1_d)``.
    """

    k: FloatArray | float
    name: str = "drag"
    type_name: ClassVar[str] = "drag"

    def __post_init__(self) -> None:
        k = _float_array(self.k, "k")
        if k.ndim > 1 or not np.all(np.isfinite(k)) or np.any(k < 0):
            raise InvalidParameterError(
                f"k must be finite and >= 0 (scalar or per particle), got {_short_repr(self.k)}"
            )
        object.__setattr__(self, "k", _frozen(k))

    def check_compatible(self, n: int, dim: int) -> None:
        k = np.asarray(self.k)
        if k.ndim == 1 and k.shape[0] != n:
            raise InvalidParameterError(
                f"k has {k.shape[0]} entries but the scene has {n} particles"
            )

    def _coefficients(self, n: int) -> FloatArray:
        self.check_compatible(n, 0)
        return np.broadcast_to(np.asarray(self.k), (n,))

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        return -self._coefficients(v.shape[0])[:, None] * v

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        n, d = x.shape
        diagonal = -np.repeat(self._coefficients(n), d)
        return _zero_matrix(n * d), _diagonal_matrix(diagonal)

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # −∂F/∂v = diag(c ⊗ 1_d), c ≥ 0

    @property
    def linear(self) -> bool:
        return True

    def to_config(self) -> dict[str, Any]:
        k = np.asarray(self.k)
        return {
            "type": self.type_name,
            "name": self.name,
            "k": k.item() if k.ndim == 0 else k.tolist(),
        }

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> LinearDrag:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        k_raw = cfg.take_raw("k")
        if isinstance(k_raw, list):
            k: Any = cfg.check_array("k", k_raw, (scene_info.n,), nonnegative=True)
        else:
            k = cfg.check_float("k", k_raw, nonnegative=True)
        cfg.finish()
        return cls(k=k, name=name)


# --------------------------------------------------------------------------------------------
# damped springs
# --------------------------------------------------------------------------------------------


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

    # -- geometry --------------------------------------------------------------------------

    @property
    def n_springs(self) -> int:
        return int(self.pairs.shape[0])

    def check_compatible(self, n: int, dim: int) -> None:
        self._check_indices(n)

    def _check_indices(self, n: int) -> None:
        if self.n_springs and int(self.pairs.max()) >= n:
            raise InvalidParameterError(
                f"springs {self.name!r} reference particle {int(self.pairs.max())}, "
                f"but there are {n}"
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
        d, length, u = self._geometry(x)
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        w = v[j] - v[i]
        tension = self.k * (length - self.rest_length) + self.c * np.einsum("mk,mk->m", u, w)
        return _scatter_pair_forces(i, j, tension[:, None] * u, x.shape[0])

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


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

#: ``type`` in scene files -> Force subclass, or a lazy ``"module:Class"`` reference
#: (imported only when a scene uses it, so SPH's neighbour search costs nothing otherwise).
FORCE_TYPES: dict[str, type[Force] | str] = {
    "gravity": Gravity,
    "drag": LinearDrag,
    "springs": Springs,
    "anchor": AnchorSprings,
    "sph": "dampstab.sph:SPHForce",
}


def force_type(type_name: str) -> type[Force]:
    """The Force subclass registered as ``type_name`` (importing a lazy entry on first use).

    Raises
    ------
    UnknownMethodError
        If ``type_name`` is not registered.
    """
    if type_name not in FORCE_TYPES:
        raise UnknownMethodError(
            f"unknown force type {type_name!r}; choose one of: {', '.join(sorted(FORCE_TYPES))}"
        )
    entry = FORCE_TYPES[type_name]
    if isinstance(entry, str):
        module_name, _, class_name = entry.partition(":")
        entry = getattr(importlib.import_module(module_name), class_name)
        FORCE_TYPES[type_name] = entry
    return entry
