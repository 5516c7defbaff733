"""The command line in-process: ``dampstab.cli.main(argv)``, what ``python -m dampstab`` runs.

For the tests that read what a command prints (its JSON, its table) rather than how the
process behaves: a subprocess costs the interpreter's start, the imports and, for every
command that analyses steps, the symbolic derivation of the methods' stability functions
(about 1.5 s for all of them), which one test process pays once. Exit statuses of the real
process, signals, import-time behaviour and what the process itself prints to stderr are
tested through subprocesses.

A warning goes to the captured stderr as a fresh interpreter would print it (Python's
default filters, not the test session's), so ``stderr == ""`` means what it means for the
real process.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import warnings

from dampstab.cli import main

#: Python's default warning filters (what ``python -m dampstab`` starts with)
_DEFAULT_IGNORED = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def run_main(*argv: str | os.PathLike[str], stdin: str = "") -> subprocess.CompletedProcess[str]:
    """``dampstab *argv`` in this process, as a :class:`subprocess.CompletedProcess`.

    ``stdin`` is what the command reads on its standard input (bytes under ``.buffer``).
    """
    args = [os.fspath(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    given = io.TextIOWrapper(io.BytesIO(stdin.encode()), encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.resetwarnings()
        warnings.simplefilter("default")
        for category in _DEFAULT_IGNORED:
            warnings.filterwarnings("ignore", category=category)
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            _replaced_stdin(given),
        ):
            status = main(args)
    for w in caught:
        err.write(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line))
    return subprocess.CompletedProcess(["dampstab", *args], status, out.getvalue(), err.getvalue())


@contextlib.contextmanager
def _replaced_stdin(stream: io.TextIOWrapper):
    saved = sys.stdin
    sys.stdin = stream
    try:
        yield
    finally:
        sys.stdin = saved


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a running process has used so far (Linux /proc): how far a
    child got, whatever the machine's load (a wall-clock sleep is not)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
