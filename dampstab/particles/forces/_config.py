"""Reading a force's TOML table, and the parameter checks the force classes share.

:class:`ConfigTable` reads and validates one ``[[forces]]`` table so that every
error names the key and the file; :class:`SceneInfo` is what a force's
``from_config`` may know about the scene being loaded. Both are shared with the
scene loader, :mod:`dampstab.particles.mesh` and :mod:`dampstab.sph`. The
``_``-prefixed helpers turn parameters into (frozen) float arrays, with errors
that name the argument.
"""

from __future__ import annotations

import math
import reprlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, SceneError

__all__ = ["ConfigTable", "SceneInfo"]

FloatArray = NDArray[np.float64]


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
# parameters of the force classes
# --------------------------------------------------------------------------------------------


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
