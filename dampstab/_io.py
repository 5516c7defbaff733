"""File input and output: bounded reads, safe output paths, atomic writes.

Reading
    :func:`read_limited` reads a whole input file, refusing up front what is not
    a regular file (``/dev/zero``, a FIFO, a terminal) and anything larger than
    its limit, so no input can exhaust memory or block. The default limits:

    ========================  =========  ==========================================
    name                      value      what
    ========================  =========  ==========================================
    :data:`SCENE_MAX_BYTES`   64 MiB     a scene file (TOML)
    :data:`CSV_MAX_BYTES`     256 MiB    a CSV of systems (``classify --csv``)
    :data:`TOML_MAX_DEPTH`    64         nesting of arrays and inline tables in TOML
    ========================  =========  ==========================================

    :func:`check_toml_depth` counts the nesting of a TOML text before it is
    parsed (``tomllib`` recurses once per level). Every message names the file,
    its size or depth, and the limit.

Writing
    :func:`atomic_write` writes a temporary file beside the destination and
    renames it into place; an exception, SIGINT or SIGTERM (turned into
    :class:`KeyboardInterrupt` by the CLI) leaves the previous file untouched and
    no temporary file. Only regular files are written: a destination that is a
    device, FIFO, socket, directory or a symbolic link to one of these is refused
    (:func:`check_output_file`; a link to a regular file is written through). The
    temporary name is short, so every valid destination name stays valid.
    :func:`deferred_interrupts` holds SIGINT and SIGTERM during the few
    operations that must not be cut in two (a rename, the removal of a temporary
    file).
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

from dampstab._validation import DampstabError

__all__ = [
    "CSV_MAX_BYTES",
    "SCENE_MAX_BYTES",
    "TOML_MAX_DEPTH",
    "InputFileError",
    "OutputPathError",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "check_output_file",
    "check_toml_depth",
    "deferred_interrupts",
    "read_limited",
    "read_limited_stream",
]

#: the largest scene file (TOML) read, in bytes: 64 MiB
SCENE_MAX_BYTES = 64 * 2**20
#: the largest CSV file (or standard input) read by ``classify --csv``, in bytes: 256 MiB
CSV_MAX_BYTES = 256 * 2**20
#: the deepest nesting of arrays and inline tables accepted in a TOML text
TOML_MAX_DEPTH = 64

#: bytes of the destination's name kept in a temporary name (``.<name>.XXXXXXXX.tmp``)
_TEMP_NAME_BYTES = 64


class InputFileError(DampstabError):
    """An input file is refused: not a regular file, too large, or nested too deeply."""


class OutputPathError(DampstabError):
    """An output path is refused: a special file, a directory, or one of the inputs."""


# --------------------------------------------------------------------------- reading


def _size_text(n: int) -> str:
    if n >= 2**20:
        return f"{n / 2**20:.1f} MiB ({n} bytes)"
    return f"{n} bytes"


def _limit_text(n: int) -> str:
    if n % 2**20 == 0 and n >= 2**20:
        return f"{n // 2**20} MiB"
    return f"{n} bytes"


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def read_limited(path: str | os.PathLike[str], limit: int, what: str = "file") -> bytes:
    """The contents of the regular file ``path``, refusing more than ``limit`` bytes.

    Parameters
    ----------
    path : path-like
        The file; symbolic links are followed.
    limit : int
        The most bytes accepted, e.g. :data:`SCENE_MAX_BYTES`.
    what : str
        What the file is, for the message (``"scene file"``).

    Returns
    -------
    bytes

    Raises
    ------
    InputFileError
        If ``path`` is not a regular file (a device such as ``/dev/zero``, a FIFO, a
        directory), or holds more than ``limit`` bytes; the message names the file,
        its size and the limit.
    OSError
        If the file cannot be opened.

    Examples
    --------
    >>> read_limited("/dev/zero", 10, "scene file")
    Traceback (most recent call last):
    ...
    dampstab._io.InputFileError: scene file '/dev/zero' is a character device, not a regular file
    """
    name = os.fspath(path)
    if isinstance(name, bytes):
        name = os.fsdecode(name)
    if not name:
        raise InputFileError(f"{what}: empty file name")
    # O_NONBLOCK: opening a FIFO must not wait for a writer (it is refused just below)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    fd = os.open(name, flags)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputFileError(f"{what} {name!r} is {_kind(info.st_mode)}, not a regular file")
        if info.st_size > limit:
            raise InputFileError(
                f"{what} {name!r} is {_size_text(info.st_size)}, more than the limit of "
                f"{_limit_text(limit)}"
            )
        with os.fdopen(fd, "rb", closefd=False) as fh:
            # the file may grow after fstat (or report size 0, as /proc files do)
            data = fh.read(limit + 1)
    finally:
        os.close(fd)
    if len(data) > limit:
        raise InputFileError(f"{what} {name!r} holds more than the limit of {_limit_text(limit)}")
    return data


def read_limited_stream(stream: IO[bytes], limit: int, what: str = "input") -> bytes:
    """Read a binary stream (e.g. standard input) to its end, refusing more than ``limit`` bytes.

    Raises
    ------
    InputFileError
        After ``limit + 1`` bytes, without reading further.
    """
    chunks: list[bytes] = []
    total = 0
    while total <= limit:
        chunk = stream.read(min(2**20, limit + 1 - total))
        if not chunk:
            break
        chunks.append(chunk)
        total += len(chunk)
    if total > limit:
        raise InputFileError(f"{what} holds more than the limit of {_limit_text(limit)}")
    return b"".join(chunks)


def check_toml_depth(text: str, limit: int = TOML_MAX_DEPTH, what: str = "TOML") -> None:
    """Refuse a TOML text whose arrays and inline tables nest deeper than ``limit``.

    Brackets inside strings (basic, literal, multi-line) and comments are not
    counted; table headers (``[a]``, ``[[a]]``) count as one or two levels, so
    the check never refuses a text that nests at most ``limit - 2`` deep.

    Raises
    ------
    InputFileError
        Naming ``what``, the line of the first bracket beyond the limit, and the limit.

    Examples
    --------
    >>> check_toml_depth("a = [[1], [2]]")
    >>> check_toml_depth("a = " + "[" * 100 + "]" * 100, 64, "scene.toml")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    dampstab._io.InputFileError: scene.toml: line 1: ... nested deeper than the limit of 64
    """
    depth = 0
    n = len(text)
    i = 0
    while True:
        m = _TOML_SPECIAL.search(text, i)
        if m is None:
            return
        i = m.start()
        c = text[i]
        if c == "#":
            j = text.find("\n", i)
            if j < 0:
                return
            i = j + 1
            continue
        if c in "\"'":
            triple = text.startswith(c * 3, i)
            delim = c * 3 if triple else c
            j = i + len(delim)
            while True:
                k = text.find(delim, j)
                stop = -1 if triple else text.find("\n", j)
                if k < 0 or 0 <= stop < k:
                    return  # an unterminated string: the parser reports it
                if c == '"':
                    # a quote after an odd number of backslashes is escaped
                    b = k
                    while b > j and text[b - 1] == "\\":
                        b -= 1
                    if (k - b) % 2 == 1:
                        j = k + 1
                        continue
                break
            end = k + len(delim)
            if triple:
                while end < n and text[end] == c and end - k < 5:  # """"" ends with two quotes
                    end += 1
            i = end
            continue
        if c in "[{":
            depth += 1
            if depth > limit:
                line = text.count("\n", 0, i) + 1
                raise InputFileError(
                    f"{what}: line {line}: arrays or inline tables nested deeper than the "
                    f"limit of {limit}"
                )
        else:
            depth = max(depth - 1, 0)
        i += 1


_TOML_SPECIAL = re.compile(r"[\[\]{}\"'#]")


# --------------------------------------------------------------------------- signals


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM while the block runs; deliver them when it ends.

    For the few operations that must not be cut in two: a rename that commits a
    result, the removal of a temporary file. A signal received inside the block is
    handed to the previous handler afterwards (so ``KeyboardInterrupt`` is raised
    after the block, with its work complete). Outside the main thread (where
    signal handlers cannot be set) the block simply runs.
    """
    if not _in_main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: object) -> None:
        pending.append(signum)

    saved: dict[int, Any] = {}
    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            saved[signum] = signal.signal(signum, hold)
        yield
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)
        for signum in pending:
            _redeliver(signum, saved.get(signum, signal.SIG_DFL))


def _redeliver(signum: int, handler: Any) -> None:
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signum)


# --------------------------------------------------------------------------- output paths


def _same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    try:
        return os.path.samefile(a, b)
    except (OSError, ValueError):
        return False


def check_output_file(
    path: str | os.PathLike[str],
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
    what: str = "output",
) -> Path:
    """Check that ``path`` can be written as a regular file; return where it will be written.

    Parameters
    ----------
    path : path-like
        The output file.
    inputs : iterable of path-like
        The command's input files: an output that is one of them (the same file,
        also through a link) is refused.
    what : str
        The name of the option or argument, for the message (``"--out"``).

    Returns
    -------
    Path
        ``path``, or the regular file a symbolic link ``path`` points to.

    Raises
    ------
    OutputPathError
        If ``path`` is empty, ends with a separator or names a directory, is a
        device, FIFO or socket or a link to one (or a dangling link), is one of
        ``inputs``, if its directory is missing, or its name is longer than the file
        system allows.
    """
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text:
        raise OutputPathError(f"{what}: empty file name")
    seps = (os.sep, os.altsep) if os.altsep else (os.sep,)
    if text.endswith(seps):
        raise OutputPathError(f"{what} {text!r} names a directory (it ends with {os.sep!r})")
    dest = Path(text)
    try:
        info = os.lstat(dest)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise OutputPathError(f"{what} {text!r}: {exc.strerror}") from None
    if info is not None and stat.S_ISLNK(info.st_mode):
        try:
            target = os.stat(dest)
        except OSError:
            raise OutputPathError(
                f"{what} {text!r} is a symbolic link to a missing or unreachable file"
            ) from None
        if not stat.S_ISREG(target.st_mode):
            raise OutputPathError(
                f"{what} {text!r} is a symbolic link to {_kind(target.st_mode)}, "
                "not to a regular file"
            )
        dest = Path(os.path.realpath(dest))
        info = target
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise OutputPathError(f"{what} {text!r} is {_kind(info.st_mode)}, not a regular file")
    for source in inputs:
        if info is not None and _same_file(dest, source):
            raise OutputPathError(
                f"{what} {text!r} is the input file {os.fspath(source)!r}: "
                "writing it would destroy the input"
            )
    directory = dest.parent
    if not directory.is_dir():
        raise OutputPathError(f"{what}: directory {str(directory)!r} does not exist")
    if not os.access(directory, os.W_OK):
        raise OutputPathError(f"{what}: directory {str(directory)!r} is not writable")
    name_max = _name_max(directory)
    if len(os.fsencode(dest.name)) > name_max:
        raise OutputPathError(
            f"{what}: the file name is {len(os.fsencode(dest.name))} bytes, more than the "
            f"{name_max} the file system allows"
        )
    return dest


def _name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def _refuse_special(dest: Path) -> Path:
    """``dest`` or the regular file its link points to; refuse any other existing file."""
    try:
        info = os.lstat(dest)
    except FileNotFoundError:
        return dest
    if stat.S_ISREG(info.st_mode):
        return dest
    if stat.S_ISLNK(info.st_mode):
        try:
            target = os.stat(dest)
        except OSError:
            raise OutputPathError(
                f"{str(dest)!r} is a symbolic link to a missing or unreachable file"
            ) from None
        if stat.S_ISREG(target.st_mode):
            return Path(os.path.realpath(dest))
        raise OutputPathError(
            f"{str(dest)!r} is a symbolic link to {_kind(target.st_mode)}, not to a regular file"
        )
    raise OutputPathError(f"{str(dest)!r} is {_kind(info.st_mode)}, not a regular file")


def temp_prefix(name: str) -> str:
    """A temporary name's prefix ``.<name>.`` with ``name`` cut to 64 bytes (NAME_MAX-safe)."""
    short = name
    while len(os.fsencode(short)) > _TEMP_NAME_BYTES:
        short = short[:-1]
    return f".{short}."


def default_file_mode() -> int:
    """``0o666`` masked by the process umask (what ``open()`` would create)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def remove_quietly(path: str | os.PathLike[str]) -> None:
    """Remove a file if it exists, with SIGINT and SIGTERM held meanwhile."""
    with deferred_interrupts(), contextlib.suppress(FileNotFoundError):
        os.unlink(path)


# --------------------------------------------------------------------------- writing


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **kwargs: Any) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; on success rename it onto ``path``.

    Parameters
    ----------
    path : path-like
        The destination: a new file or an existing regular file (a symbolic link
        to a regular file is written through).
    mode : {"w", "wb"}
        Text or binary.
    **kwargs
        Passed to :func:`open` (e.g. ``encoding``, ``newline``).

    Raises
    ------
    OutputPathError
        If ``path`` exists and is not a regular file (a device, FIFO, socket,
        directory, or a link to one): it is never replaced.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(d / "out.txt") as fh:
    ...     _ = fh.write("hello")
    >>> (d / "out.txt").read_text()
    'hello'
    >>> with atomic_write("/dev/null") as fh:
    ...     pass
    Traceback (most recent call last):
    ...
    dampstab._io.OutputPathError: '/dev/null' is a character device, not a regular file
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    dest = _refuse_special(Path(path))
    directory = dest.parent if str(dest.parent) else Path(".")
    tmp: str | None = None
    try:
        with deferred_interrupts():
            fd, tmp = tempfile.mkstemp(prefix=temp_prefix(dest.name), suffix=".tmp", dir=directory)
        # mkstemp creates 0600; give the result the permissions a plain open() would
        os.fchmod(fd, default_file_mode())
        if "b" not in mode:
            kwargs.setdefault("encoding", "utf-8")
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        with deferred_interrupts():
            raise_if_interrupted()
            _refuse_special(dest)  # it may have changed while we wrote
            os.replace(tmp, dest)
            tmp = None
    except BaseException as exc:
        if tmp is not None:
            remove_quietly(tmp)
        if not isinstance(exc, KeyboardInterrupt) and interrupted(exc):
            # e.g. zipfile's "can't close while there is an open writing handle" after an
            # interrupt inside np.savez: it is the interrupt that matters
            raise KeyboardInterrupt from exc
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_write(path, "w") as fh:
        fh.write(text)


# --------------------------------------------------------------------------- interrupts seen


#: the signals the CLI received (its handler appends; see :func:`dampstab.cli.main`)
received_signals: list[int] = []


def interrupted(exc: BaseException | None = None) -> bool:
    """Whether a SIGINT/SIGTERM was received, or ``exc`` was caused by a KeyboardInterrupt."""
    if received_signals:
        return True
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__context__
    return False


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if the CLI received a signal (even one a library swallowed).

    Called before a result is committed, so a run whose interrupt was caught and
    dropped by some library never replaces the previous output.
    """
    if received_signals:
        raise KeyboardInterrupt
