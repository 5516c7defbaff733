"""Pieces of the scene file (TOML): values written as TOML text, the ``[particles]`` table read.

:meth:`Scene.to_toml <dampstab.particles.Scene.to_toml>` writes with :func:`_toml_value`
(floats round-trip exactly); :func:`~dampstab.particles.scene_from_dict` reads the
``[particles]`` table with :func:`_read_particles`. The schema is in the docstring of
:mod:`dampstab.particles.scene`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError, SceneError
from dampstab.particles.forces import ConfigTable, _short_repr

FloatArray = NDArray[np.float64]


def _compact_masses(masses: FloatArray) -> Any:
    return float(masses[0]) if np.all(masses == masses[0]) else masses.tolist()


def _toml_value(value: Any) -> str:
    """TOML text of a scalar, string or (nested) list; floats round-trip exactly (repr)."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        text = repr(float(value))
        if not np.isfinite(value):
            raise InvalidParameterError(f"cannot write the non-finite value {text} to TOML")
        return text
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise InvalidParameterError(f"cannot write {type(value).__name__} to TOML")


#: TOML basic-string escapes with a short form; other control characters are written \uXXXX
_TOML_ESCAPES = {
    "\\": "\\\\",
    '"': '\\"',
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(text: str) -> str:
    r"""A TOML basic string holding exactly ``text`` (every control character escaped).

    Examples
    --------
    >>> print(_toml_string('a"b\\c\n\x00\x1b\x7f'))
    "a\"b\\c\n\u0000\u001b\u007f"
    """
    out = []
    for ch in text:
        code = ord(ch)
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04x}")
        elif 0xD800 <= code <= 0xDFFF:
            raise InvalidParameterError(
                f"cannot write the string {_short_repr(text)} to TOML: it holds a lone surrogate "
                f"U+{code:04X}, which is not a character"
            )
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _one_per_row(raw: Any, dim: int) -> Any:
    """In 1-D a flat list ``[x0, x1, ...]`` stands for ``[[x0], [x1], ...]``."""
    if dim == 1 and isinstance(raw, list) and raw and not isinstance(raw[0], list):
        return [[value] for value in raw]
    return raw


def _read_particles(
    table: Any, dim: int, where: str
) -> tuple[FloatArray, FloatArray, FloatArray | None, NDArray[np.intp] | None]:
    if not isinstance(table, Mapping):
        raise SceneError(f"{where} must be a table ([particles]), got {type(table).__name__}")
    cfg = ConfigTable(table, where)
    positions = cfg.check_array(
        "positions", _one_per_row(cfg.take_raw("positions"), dim), (None, dim)
    )
    n = positions.shape[0]
    if n == 0:
        raise cfg.key_error("positions", "must list at least one particle")
    masses = cfg.take_per_item("mass", n, positive=True)
    raw_velocities = cfg.take_raw("velocities", None)
    velocities = None
    if raw_velocities is not None:
        velocities = cfg.check_array("velocities", _one_per_row(raw_velocities, dim), (n, dim))
    fixed = cfg.take_indices("fixed", n, (None,), None)
    cfg.finish()
    if fixed is not None:
        uniq, counts = np.unique(fixed, return_counts=True)
        if np.any(counts > 1):
            raise cfg.key_error(
                "fixed", f"lists particle {int(uniq[counts > 1][0])} more than once"
            )
        if velocities is not None:
            moving = np.any(velocities[fixed] != 0, axis=1)
            if moving.any():
                raise cfg.key_error(
                    "velocities", f"pinned particle {int(fixed[moving][0])} must have zero velocity"
                )
    return positions, masses, velocities, fixed
