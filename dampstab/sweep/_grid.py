"""The grid of a sweep: parameter paths, their values, the points and a point's scene."""

from __future__ import annotations

import builtins
import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dampstab._validation import InvalidParameterError
from dampstab.particles.scene import Scene

__all__ = ["MAX_POINTS", "PARTICLES", "parameter_keys", "sweep_grid"]

#: The most points a sweep accepts (the product of the value counts, or their length with zip).
MAX_POINTS: int = 1_000_000

#: The target of the paths that vary the particles (``"particles.mass"``).
PARTICLES = "particles"

#: Parameters of the particles a path may vary.
_PARTICLE_KEYS = ("mass",)
#: one point: (force index or None for the particles, key, value) per path
_Point = tuple[tuple[int | None, str, float], ...]


def parameter_keys(force: Any) -> tuple[str, ...]:
    """The keys of ``force`` that a sweep may vary: its numeric (floating-point) parameters.

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> parameter_keys(chain(3, k=1.0).force_terms[0])
    ('k', 'rest_length', 'c')
    """
    keys = []
    for f in dataclasses.fields(force):
        if not f.init or f.name.startswith("_") or f.name == "name":
            continue
        value = getattr(force, f.name)
        if isinstance(value, (bool, np.bool_, str)):
            continue
        if isinstance(value, (float, np.floating)) or (
            isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating)
        ):
            keys.append(f.name)
    return tuple(keys)


def _resolve_path(scene: Scene, path: Any) -> tuple[int | None, str]:
    """``(force index or None, key)`` of a parameter path; InvalidParameterError naming it."""
    if not isinstance(path, str):
        raise InvalidParameterError(f"vary: a parameter path must be a string, got {path!r}")
    target, dot, key = path.rpartition(".")
    if not dot or not target or not key:
        raise InvalidParameterError(
            f"vary {path!r}: a parameter path is '<force>.<key>' or 'particles.mass'"
        )
    if target == PARTICLES:
        if key not in _PARTICLE_KEYS:
            raise InvalidParameterError(
                f"vary {path!r}: the particles have no parameter {key!r}; "
                f"choose one of: {', '.join(_PARTICLE_KEYS)}"
            )
        return None, key
    terms = scene.force_terms
    by_name = [i for i, t in enumerate(terms) if t.name == target]
    candidates = by_name or [i for i, t in enumerate(terms) if t.type_name == target]
    if not candidates:
        names = ", ".join(f"{t.name!r} ({t.type_name})" for t in terms) or "none"
        raise InvalidParameterError(
            f"vary {path!r}: no force named or of type {target!r}; the scene's forces: {names}"
        )
    if len(candidates) > 1:
        names = ", ".join(repr(terms[i].name) for i in candidates)
        raise InvalidParameterError(
            f"vary {path!r}: {len(candidates)} forces are of type {target!r} ({names}): "
            "name the one to vary"
        )
    index = candidates[0]
    keys = parameter_keys(terms[index])
    if key not in keys:
        raise InvalidParameterError(
            f"vary {path!r}: force {terms[index].name!r} ({terms[index].type_name}) has no "
            f"numeric parameter {key!r}; choose one of: {', '.join(keys) or 'none'}"
        )
    return index, key


def _values(path: str, raw: Any) -> tuple[float, ...]:
    if isinstance(raw, (str, bytes)) or raw is None:
        raise InvalidParameterError(f"vary {path!r}: values must be numbers, got {raw!r}")
    try:
        arr = np.asarray(raw)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"vary {path!r}: values must be numbers, got {raw!r}") from None
    if arr.dtype == bool or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise InvalidParameterError(
            f"vary {path!r}: values must be real numbers, got {np.asarray(raw).dtype} values"
        )
    arr = np.atleast_1d(arr).astype(float)
    if arr.ndim != 1 or arr.size == 0:
        raise InvalidParameterError(
            f"vary {path!r}: values must be a non-empty 1-D sequence, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise InvalidParameterError(f"vary {path!r}: values must be finite, got {bad}")
    return tuple(float(v) for v in arr)


def _check_value(scene: Scene, path: str, target: int | None, key: str, value: float) -> None:
    """Refuse a value the force (or the scene) refuses, naming the path: the library's check."""
    try:
        if target is None:
            scene.replace(masses=value)
        else:
            dataclasses.replace(scene.force_terms[target], **{key: value})
    except (ValueError, TypeError) as exc:
        raise InvalidParameterError(f"vary {path!r}: value {value:g}: {exc}") from None


def sweep_grid(
    scene: Scene, vary: Mapping[str, Any], *, zip: bool = False
) -> tuple[tuple[str, ...], list[tuple[float, ...]]]:
    """The paths and the points of a sweep, validated, in grid order.

    Parameters
    ----------
    scene : Scene
    vary : mapping of str to sequence of float
        Parameter path -> values (module docstring).
    zip : bool, optional
        False (default): every combination, the first path varying slowest (the order
        of :func:`itertools.product`). True: the values taken in step (equal lengths).

    Returns
    -------
    paths : tuple of str
    points : list of tuple of float
        One tuple of values (in the order of ``paths``) per point.

    Raises
    ------
    InvalidParameterError
        For an unknown path, a type with several forces, a key that is not a numeric
        parameter, a value the force or the scene refuses (non-finite, negative
        stiffness, non-positive mass, ...), unequal lengths with ``zip``, the same
        parameter named twice, or more than :data:`MAX_POINTS` points; each message
        names the path.

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> sweep_grid(chain(3, k=1.0), {"springs.k": [1, 2], "particles.mass": [1, 3]})
    (('springs.k', 'particles.mass'), [(1.0, 1.0), (1.0, 3.0), (2.0, 1.0), (2.0, 3.0)])
    """
    if not isinstance(scene, Scene):
        raise InvalidParameterError(f"scene must be a Scene, got {type(scene).__name__}")
    if not isinstance(vary, Mapping) or not vary:
        raise InvalidParameterError("vary must map at least one parameter path to its values")
    paths = tuple(vary)
    seen: dict[tuple[int | None, str], str] = {}
    columns: list[tuple[float, ...]] = []
    for path in paths:
        target, key = _resolve_path(scene, path)
        if (target, key) in seen:
            raise InvalidParameterError(
                f"vary {path!r}: the same parameter as {seen[(target, key)]!r}"
            )
        seen[(target, key)] = path
        values = _values(path, vary[path])
        for value in dict.fromkeys(values):
            _check_value(scene, path, target, key, value)
        columns.append(values)
    if zip:
        lengths = {len(values) for values in columns}
        if len(lengths) > 1:
            described = ", ".join(
                f"{p!r}: {len(v)}" for p, v in builtins.zip(paths, columns, strict=True)
            )
            raise InvalidParameterError(f"vary with zip: the values differ in length ({described})")
        count = len(columns[0])
    else:
        count = math.prod(len(values) for values in columns)
    if count > MAX_POINTS:
        raise InvalidParameterError(
            f"vary: {count} points, more than the limit of {MAX_POINTS} (MAX_POINTS)"
        )
    # (the parameter ``zip`` shadows the built-in here)
    points = list(builtins.zip(*columns, strict=True) if zip else itertools.product(*columns))
    return paths, points


def _point_assignments(
    targets: Sequence[tuple[int | None, str]], values: Sequence[float]
) -> _Point:
    return tuple(
        (target, key, float(value)) for (target, key), value in zip(targets, values, strict=True)
    )


def _point_scene(scene: Scene, point: _Point) -> Scene:
    terms = list(scene.force_terms)
    changes: dict[int, dict[str, float]] = {}
    masses = None
    for target, key, value in point:
        if target is None:
            masses = value
        else:
            changes.setdefault(target, {})[key] = value
    for index, keys in changes.items():
        terms[index] = dataclasses.replace(terms[index], **keys)
    replaced: dict[str, Any] = {"force_terms": tuple(terms)}
    if masses is not None:
        replaced["masses"] = masses
    return scene.replace(**replaced)
