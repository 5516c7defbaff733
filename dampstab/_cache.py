"""A cache on disk for results that take seconds to compute and depend only on code: the
sympy derivations of the integrators (:mod:`dampstab.integrators._derive`), ~1.3 s of
every process that analyzes all the methods.

**Where.** ``$DAMPSTAB_CACHE_DIR``, else ``$XDG_CACHE_HOME/dampstab``, else
``~/.cache/dampstab``; ``DAMPSTAB_CACHE_DIR=`` (empty) turns the cache off, and so does a
home directory that cannot be found.

**What.** One pickle file per entry, named by the SHA-256 of its key. The caller's key
says everything the result depends on (for the derivations: the source of the code that
computes them, as imported, and the versions of dampstab, sympy and Python), so that
edited code, or another sympy, misses the cache instead of reading a stale result: a
cached result is the one the code would compute, pickled (a round trip that keeps sympy
expressions exactly).

**Safety.** An entry is written to a temporary file and renamed over its name
(:func:`os.replace`), so a reader sees a whole entry or none; one that cannot be read is
computed again and replaced. Entries are read only from directories that belong to the
user and that no one else may write to (a pickle can run code) -- POSIX permissions; where
there are none (Windows) nothing is cached. Nothing here raises for the cache's sake: an
unwritable directory only means the result is not kept.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["cache_dir", "cached"]

T = TypeVar("T")


def cache_dir() -> Path | None:
    """The cache's directory, or None when ``DAMPSTAB_CACHE_DIR`` is set empty."""
    configured = os.environ.get("DAMPSTAB_CACHE_DIR")
    if configured is not None:
        return Path(configured) if configured.strip() else None
    base = os.environ.get("XDG_CACHE_HOME")
    if not (base and os.path.isabs(base)):  # (a relative one is ignored, as the spec says)
        home = os.path.expanduser("~")
        if home == "~":  # (no home directory: not the current one either)
            return None
        base = os.path.join(home, ".cache")
    return Path(base) / "dampstab"


def cached(namespace: str, key: str, compute: Callable[[], T]) -> T:
    """``compute()``, or the result it returned before for the same ``key``.

    Parameters
    ----------
    namespace : str
        A subdirectory of :func:`cache_dir` (one per kind of result).
    key : str
        Everything the result depends on, its code included (Python's version is added).
    compute : callable
        Returns the (picklable) result.
    """
    directory = cache_dir()
    if directory is None:
        return compute()
    folder = directory / namespace
    name = hashlib.sha256(f"{key}|{sys.version}".encode()).hexdigest()
    path = folder / f"{name}.pickle"
    if _private(folder) and _private(directory):
        try:
            with open(path, "rb") as fh:
                return pickle.load(fh)  # type: ignore[no-any-return]
        except Exception:  # absent, truncated or unreadable: computed again
            pass
    value = compute()
    _store(folder, path, value)
    return value


def _private(folder: Path) -> bool:
    """Whether ``folder`` is a directory of this user that no one else may write to."""
    if not hasattr(os, "getuid"):
        return False  # (no POSIX owner and modes to check)
    try:
        info = folder.stat()
    except OSError:
        return False
    return (
        stat.S_ISDIR(info.st_mode)
        and info.st_uid == os.getuid()
        and not info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    )


def _store(folder: Path, path: Path, value: Any) -> None:
    try:
        folder.parent.parent.mkdir(parents=True, exist_ok=True)
        for directory in (folder.parent, folder):  # (each its own mode, not the umask's)
            directory.mkdir(mode=0o700, exist_ok=True)
        if not (_private(folder) and _private(folder.parent)):
            return
        handle, temporary = tempfile.mkstemp(dir=folder, suffix=".tmp")
        try:
            with os.fdopen(handle, "wb") as fh:
                pickle.dump(value, fh, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(temporary, path)
        except BaseException:
            os.unlink(temporary)
            raise
    except Exception:
        pass  # (a read-only home, a full disk, an unpicklable result: not kept)
