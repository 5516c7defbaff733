"""The integrators' code as imported: what their derivations, cached on disk
(:mod:`dampstab._cache`, by :mod:`dampstab.integrators._derive`), are keyed by.

:func:`take` runs once, at the end of the package's import: it hashes the package's source
files, records their size and modification time, and keeps every name each of its modules
and classes defines (:func:`record` adds a module imported later, ``_derive``).
:func:`unchanged` says whether all of that still holds: no file edited since (the process
runs the code it imported), no function, class or constant replaced (a patch, as tests
make). Only then is a cached derivation the one the running code would derive; otherwise
the derivation is computed, and not kept.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

PACKAGE = __name__.rpartition(".")[0]

_FILES = tuple(sorted(Path(__file__).parent.glob("*.py")))
_state: tuple[str, dict[Path, tuple[int, int]], list[tuple[Any, dict[str, Any]]]] | None = None


def _modules() -> list[ModuleType]:
    """The package's modules imported so far (this one aside: its state changes)."""
    return [
        module
        for name, module in sorted(sys.modules.items())
        if module is not None
        and (name == PACKAGE or name.startswith(PACKAGE + "."))
        and name != __name__
    ]


def _namespaces(module: ModuleType) -> list[tuple[Any, dict[str, Any]]]:
    """The module and each class it defines, each with a copy of its names."""
    spaces: list[tuple[Any, dict[str, Any]]] = [(module, dict(vars(module)))]
    for value in vars(module).values():
        if isinstance(value, type) and value.__module__ == module.__name__:
            spaces.append((value, dict(vars(value))))
    return spaces


def _stats() -> dict[Path, tuple[int, int]]:
    out = {}
    for path in _FILES:
        info = os.stat(path)
        out[path] = (info.st_mtime_ns, info.st_size)
    return out


def take() -> None:
    """Record the package as imported (its last module's import calls this)."""
    global _state
    try:
        digest = hashlib.sha256()
        for path in _FILES:
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        _state = (
            digest.hexdigest(),
            _stats(),
            [space for module in _modules() for space in _namespaces(module)],
        )
    except OSError:
        _state = None  # (sources not readable: nothing is cached)


def record(module: ModuleType) -> None:
    """Add a module imported after the package (at the end of its own import)."""
    if _state is not None:
        _state[2].extend(_namespaces(module))


def unchanged() -> str | None:
    """The sources' SHA-256 if the running code is the one imported from them, else None."""
    if _state is None or not _FILES:
        return None
    digest, stats, spaces = _state
    try:
        if _stats() != stats:
            return None
    except OSError:
        return None
    for space, names in spaces:
        current = vars(space)
        if any(current.get(name, current) is not value for name, value in names.items()):
            return None
    return digest
