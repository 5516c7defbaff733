"""Input validation and the error types.

Every error dampstab raises for bad input derives from :class:`ValueError`
(through :class:`DampstabError`), and its message names the offending argument
and, where there is one, the allowed range. The CLI turns these into one line
on stderr and exit status 2.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DampstabError",
    "InvalidParameterError",
    "SceneError",
    "UnknownMethodError",
    "as_finite_array",
    "as_finite_float",
    "check_positive",
    "check_in_range",
    "check_choice",
]


class DampstabError(ValueError):
    """Base class of the errors dampstab raises for bad input."""


class InvalidParameterError(DampstabError):
    """A numeric argument is not finite, has the wrong shape, or is out of range."""


class UnknownMethodError(DampstabError):
    """A name (integrator, kernel, force type, ...) is not in its registry."""


class SceneError(DampstabError):
    """A scene file or scene description is invalid; the message names the key and the file."""


def _first_bad_index(mask: NDArray[np.bool_]) -> str:
    idx = np.argwhere(mask)[0]
    return "" if idx.size == 0 else f" at index {tuple(int(i) for i in idx)}"


def as_finite_array(value: ArrayLike, name: str, *, dtype: Any = float) -> NDArray[Any]:
    """Convert ``value`` to a float array and require every entry to be finite.

    Parameters
    ----------
    value : array_like
        The input.
    name : str
        The argument name used in the error message.
    dtype : dtype, optional
        Target dtype, float64 by default.

    Returns
    -------
    ndarray
        ``value`` as an array of ``dtype``.

    Raises
    ------
    InvalidParameterError
        If ``value`` is not numeric, is complex (a complex array too: numpy
        would silently drop the imaginary part), has a NaN or infinite entry,
        or does not fit the float range (a Python integer such as ``10**400``).

    Examples
    --------
    >>> as_finite_array([1, 2], "a_x")
    array([1., 2.])
    >>> as_finite_array(float("nan"), "a_x")
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: a_x must be finite, got nan
    """
    if isinstance(value, (str, bytes)):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}")
    if not np.issubdtype(np.dtype(dtype), np.complexfloating) and _is_complex(value):
        # numpy would drop the imaginary part behind a ComplexWarning
        raise InvalidParameterError(
            f"{name} must be real, got a complex value{_complex_example(value)}"
        )
    try:
        arr = np.asarray(value, dtype=dtype)
    except OverflowError as exc:
        raise InvalidParameterError(
            f"{name} must be finite and within the float range (|value| <= {_FLOAT_MAX:.4g}), "
            f"got {_short(value)}"
        ) from exc
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be numeric, got {_short(value)}") from exc
    if np.issubdtype(arr.dtype, np.inexact):
        bad = ~np.isfinite(arr)
        if bad.any():
            where = _first_bad_index(bad) if arr.ndim else ""
            example = arr[bad].flat[0] if arr.ndim else arr[()]
            raise InvalidParameterError(f"{name} must be finite, got {example}{where}")
    return arr


_FLOAT_MAX = float(np.finfo(float).max)


def _is_complex(value: Any) -> bool:
    """``np.iscomplexobj``, False for what numpy cannot make an array of (a ragged list:
    the conversion that follows refuses it by name)."""
    try:
        return bool(np.iscomplexobj(value))
    except (TypeError, ValueError):
        return False


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 400-digit integer is not quoted whole)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 256:
        # repr() of a huge int is itself quadratic; its size is what matters
        return f"an integer of about 10**{int(value.bit_length() * 0.30103)}"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - only for the message
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _complex_example(value: Any) -> str:
    try:
        arr = np.asarray(value)
        bad = arr.imag != 0
        if arr.ndim and bad.any():
            return f" ({arr[bad].flat[0]}{_first_bad_index(bad)})"
        return f" ({arr.flat[0]})" if arr.size else ""
    except Exception:  # noqa: BLE001 - only for the message
        return ""


def _listing(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def broadcast_named(**arrays: ArrayLike) -> tuple[NDArray[Any], ...]:
    """``np.broadcast_arrays`` of the arguments, or an error that names them and their shapes.

    Examples
    --------
    >>> broadcast_named(a_x=np.zeros(3), a_v=np.zeros(4))
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: a_x and a_v do not broadcast: shapes (3,) and (4,)
    """
    try:
        return tuple(np.broadcast_arrays(*arrays.values()))
    except ValueError as exc:
        shapes = [str(np.shape(a)) for a in arrays.values()]
        raise InvalidParameterError(
            f"{_listing(list(arrays))} do not broadcast: shapes {_listing(shapes)}"
        ) from exc


def finite_arrays(**values: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    """Each value through :func:`as_finite_array` (named by its keyword), then broadcast."""
    return broadcast_named(**{name: as_finite_array(v, name) for name, v in values.items()})


def as_finite_float(value: Any, name: str) -> float:
    """Convert a scalar to a finite Python float, or raise naming ``name``."""
    if isinstance(value, bool) or isinstance(value, (str, bytes)):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}")
    if isinstance(value, complex) or _is_complex(value):
        raise InvalidParameterError(f"{name} must be real, got {_short(value)}")
    try:
        out = float(value)
    except OverflowError as exc:
        raise InvalidParameterError(
            f"{name} must be finite and within the float range (|value| <= {_FLOAT_MAX:.4g}), "
            f"got {_short(value)}"
        ) from exc
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{name} must be a number, got {_short(value)}") from exc
    if not math.isfinite(out):
        raise InvalidParameterError(f"{name} must be finite, got {out}")
    return out


def check_positive(value: ArrayLike, name: str, *, allow_zero: bool = False) -> NDArray[Any]:
    """Require a finite array with every entry > 0 (or ≥ 0 with ``allow_zero``)."""
    arr = as_finite_array(value, name)
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        example = arr[bad].flat[0] if arr.ndim else arr[()]
        relation = ">= 0" if allow_zero else "> 0"
        where = _first_bad_index(bad) if arr.ndim else ""
        raise InvalidParameterError(f"{name} must be {relation}, got {example}{where}")
    return arr


def check_in_range(
    value: Any,
    name: str,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Require a finite scalar in the interval given by ``low``, ``high`` and openness."""
    x = as_finite_float(value, name)
    too_low = x <= low if low_open else x < low
    too_high = x >= high if high_open else x > high
    if too_low or too_high:
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        raise InvalidParameterError(f"{name} must be in {lb}{low:g}, {high:g}{hb}, got {x:g}")
    return x


def check_choice(value: str, name: str, choices: Iterable[str]) -> str:
    """Require ``value`` to be one of ``choices``; the error lists them."""
    options = list(choices)
    if value not in options:
        raise UnknownMethodError(
            f"unknown {name} {value!r}; choose one of: {', '.join(sorted(options))}"
        )
    return value
