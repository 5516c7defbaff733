"""``python -m dampstab ARGS`` as a real process, forked from an interpreter that has imported.

A command-line test that is about the process -- its exit status, what it writes on its
own stderr, that it ends without a traceback -- needs a process of its own; it does not
need to pay Python's start and the imports (numpy, scipy, sympy, matplotlib, pandas, the
symbolic derivation of the methods' stability functions: 0.2 to 2 s a process) every time.
:func:`run_forked` asks one server process, started once per session, to ``fork()``; the
child sets its working directory, environment, limits and standard streams (stdin from a
file or /dev/null, stdout and stderr pipes, as :func:`subprocess.run` gives them), then
runs ``dampstab/__main__.py`` as ``python -m dampstab`` does (``runpy``, ``sys.argv[0]``
the module's file), and ends as any interpreter does (``SystemExit``: the exit status; an
uncaught exception: its traceback on fd 2 and status 1; then the interpreter's shutdown).
Its status is the ``waitpid`` status (negative: killed by that signal), as
:mod:`subprocess` reports it.

What the fork does not repeat is the import of modules the server imported (python-control
among them, which the report's eigenvalue loci import: 0.4-1.3 s of CPU less per forked
report, of which the suite forks about 30): their import-time output is checked once (the
server's start must print nothing and raise no warning of any category), and an environment
variable read at import time is the server's. So the tests of import-time behaviour (an
interrupt during the imports, which modules a command loads, the console script,
``DAMPSTAB_DISABLE_NUMBA``) keep ``subprocess`` and a fresh interpreter. A test that
signals a command while it runs gets it from :func:`popen_forked` (the server tells the
child's pid as it forks it).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
from collections.abc import Sequence
from typing import Any

_SERVER = textwrap.dedent(
    r"""
    import json, os, resource, runpy, select, signal, sys, time, types, warnings

    # the server's own start: anything printed here would be what every child skipped
    request_out = os.fdopen(os.dup(1), "w")
    log = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.dup2(log, 1)
    os.dup2(log, 2)

    with warnings.catch_warnings(record=True) as caught:  # every warning, of any category
        warnings.simplefilter("always")
        import numpy, scipy.sparse, scipy.linalg
        import dampstab, dampstab.cli, dampstab.particles, dampstab.accuracy, dampstab.regimes
        import dampstab.workprecision, dampstab.report
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot
        import dampstab.plots
        import control  # (imported by the report's eigenvalue loci)
        try:
            import pandas, dask, dampstab.sweep
        except ImportError:
            pass
        from dampstab.integrators import METHODS
        for _name in METHODS:  # the symbolic derivations (cached per process)
            dampstab.accuracy.analyze_step(_name, 0.1, -1.0, -0.1)
        dampstab.cli.build_parser()
    for w in caught:
        print(warnings.formatwarning(w.message, w.category, w.filename, w.lineno), file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()

    MAIN = os.path.join(os.path.dirname(dampstab.__file__), "__main__.py")


    def child(request, pipes):
        fd = os.open(request["stdin"] or os.devnull, os.O_RDONLY)
        os.dup2(fd, 0)
        os.close(fd)
        for number, (read, write) in zip((1, 2), pipes):
            os.dup2(write, number)
            os.close(write)
            os.close(read)
        os.close(log)
        request_out.close()
        # sys.stdout and sys.stderr write to fds 1 and 2 as they did (flushed before the fork;
        # line-buffered stderr, block-buffered stdout, as for pipes); a fresh stdin reader (the
        # requests' one stays open on fd 0 and closes it at exit)
        sys.stdin = open(0, encoding=sys.stdout.encoding, closefd=False)
        if request["memory"] is not None:
            resource.setrlimit(resource.RLIMIT_AS, (request["memory"], request["memory"]))
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        for option in request["warnoptions"]:  # python -W OPTION (only "error" here)
            sys.warnoptions.append(option)
            warnings.simplefilter(option)
        if request["code"] is None:  # python -m dampstab ARGV
            sys.argv = [MAIN, *request["argv"]]
            runpy.run_module("dampstab", run_name="__main__", alter_sys=True)
        else:  # python -c CODE ARGV
            sys.argv = ["-c", *request["argv"]]
            main = types.ModuleType("__main__")
            sys.modules["__main__"] = main
            exec(compile(request["code"], "<string>", "exec"), main.__dict__)
        raise SystemExit(0)


    def collect(pid, pipes, request):
        # the child's stdout and stderr (pipes) into their files until both close, then its
        # status; killed at the timeout (status None)
        deadline = time.monotonic() + request["timeout"]
        files = {}
        for (read, write), path in zip(pipes, (request["stdout"], request["stderr"])):
            os.close(write)
            files[read] = open(path, "wb")
        killed = False
        while files:
            left = deadline - time.monotonic()
            if left <= 0 and not killed:
                os.kill(pid, signal.SIGKILL)
                killed = True
            ready, _, _ = select.select(list(files), [], [], max(left, 0.05))
            for fd in ready:
                data = os.read(fd, 1 << 16)
                if data:
                    files[fd].write(data)
                else:
                    files.pop(fd).close()
                    os.close(fd)
        _, status, usage = os.wait4(pid, 0)
        cpu = usage.ru_utime + usage.ru_stime
        return (None if killed else os.waitstatus_to_exitcode(status)), cpu


    import gc
    gc.freeze()  # the children's collections (and their exit) skip the server's objects
    request_out.write(json.dumps({"ready": True}) + "\n")
    request_out.flush()
    for line in sys.stdin:
        request = json.loads(line)
        pipes = [os.pipe(), os.pipe()]
        pid = os.fork()
        if pid == 0:
            child(request, pipes)  # raises SystemExit in the child: its interpreter ends there
        request_out.write(json.dumps({"pid": pid}) + "\n")  # (a caller may signal it)
        request_out.flush()
        status, cpu = collect(pid, pipes, request)
        request_out.write(json.dumps({"status": status, "cpu": cpu}) + "\n")
        request_out.flush()
    """
)


_FONT_CACHE = "Matplotlib is building the font cache"


class _Server:
    def __init__(self) -> None:
        self.dir = tempfile.mkdtemp(prefix="dampstab-forked-")
        self.log = os.path.join(self.dir, "server.log")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER, self.log],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.ready = False
        self.pending: ForkedProcess | None = None  # a popen_forked child not waited for yet
        self.count = 0
        self.cpu = 0.0  # user + system time of the children so far (what a test costs)

    def wait_ready(self) -> None:
        """Wait for the server's imports (started in the background) and check them."""
        if self.ready:
            return
        reply = self.proc.stdout.readline()
        with open(self.log, encoding="utf-8", errors="replace") as fh:
            printed = fh.read()
        assert reply and json.loads(reply) == {"ready": True}, printed
        # import-time output (a warning of dampstab or of what it imports) that the children
        # would not repeat: there is none (but for matplotlib's one-time note on a machine
        # where it has never run)
        lines = [line for line in printed.splitlines() if not line.startswith(_FONT_CACHE)]
        assert lines == [], printed
        self.ready = True

    def submit(
        self,
        argv: Sequence[str],
        cwd: str,
        env: dict[str, str],
        stdin: str | None,
        stdin_file: str | None,
        memory: int | None,
        warnoptions: Sequence[str],
        code: str | None,
        timeout: float,
    ) -> tuple[dict[str, Any], str | None]:
        """Start the child; returns the request (``request["pid"]``: the child's pid) for
        :meth:`finish`. A :func:`popen_forked` child not waited for yet is killed and
        waited for first, so that the replies stay in step with the requests."""
        self.wait_ready()
        if self.pending is not None:
            self.pending.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.pending.wait()
        self.count += 1
        base = os.path.join(self.dir, str(self.count))
        stdin_path = None
        if stdin is not None:
            stdin_path = base + ".in"
            with open(stdin_path, "w", encoding="utf-8") as fh:
                fh.write(stdin)
        request = {
            "argv": list(argv),
            "cwd": cwd,
            "env": env,
            "stdin": stdin_path or stdin_file,
            "memory": memory,
            "warnoptions": list(warnoptions),
            "code": code,
            "stdout": base + ".out",
            "stderr": base + ".err",
            "timeout": timeout,
        }
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        request["pid"] = json.loads(self.proc.stdout.readline())["pid"]
        return request, stdin_path

    def finish(
        self, request: dict[str, Any], stdin_path: str | None
    ) -> tuple[int | None, str, str]:
        """Wait for the child of :meth:`submit`: its status (None: killed at the timeout),
        stdout and stderr."""
        reply = json.loads(self.proc.stdout.readline())
        outputs = []
        for path in (request["stdout"], request["stderr"]):
            with open(path, encoding="utf-8", errors="replace", newline=None) as fh:
                outputs.append(fh.read())
            os.unlink(path)
        if stdin_path is not None:
            os.unlink(stdin_path)
        self.cpu += reply["cpu"]
        return reply["status"], outputs[0], outputs[1]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


_server: list[_Server] = []


def start() -> None:
    """Start the server if it is not running: its imports go on while the caller works
    (conftest.py starts it once the tests are collected, if a test module imports this)."""
    if not _server:
        _server.append(_Server())
        atexit.register(_server[0].close)


def _the_server() -> _Server:
    start()
    return _server[0]


def run_forked(
    *argv: str | os.PathLike[str],
    cwd: str | os.PathLike[str] | None = None,
    stdin: str | None = None,
    stdin_file: str | os.PathLike[str] | None = None,
    env: dict[str, str] | None = None,
    memory: int | None = None,
    warnings_as_errors: bool = False,
    code: str | None = None,
    timeout: float = 120,
) -> subprocess.CompletedProcess[str]:
    """``python -m dampstab *argv`` in a forked process (see the module's docstring).

    ``stdin``: the text on its standard input, or ``stdin_file``: the file opened as it
    (default /dev/null); ``env``: its environment (default this process's); ``memory``: an
    address-space limit (``RLIMIT_AS``, bytes) set in the child before it runs the command;
    ``warnings_as_errors``: ``python -W error`` (the server's imports warned of nothing, of
    any category, so only what the command itself does is concerned); ``code``: run
    ``python -c code *argv`` instead.
    """
    args = [os.fspath(a) for a in argv]
    server = _the_server()
    status, out, err = server.finish(
        *server.submit(
            args,
            os.fspath(cwd) if cwd is not None else os.getcwd(),
            dict(os.environ if env is None else env),
            stdin,
            None if stdin_file is None else os.fspath(stdin_file),
            memory,
            ["error"] if warnings_as_errors else [],
            code,
            timeout,
        )
    )
    command = [sys.executable, *(["-W", "error"] if warnings_as_errors else [])]
    command += ["-m", "dampstab", *args] if code is None else ["-c", code, *args]
    if status is None:
        raise subprocess.TimeoutExpired(command, timeout, out, err)
    return subprocess.CompletedProcess(command, status, out, err)


class ForkedProcess:
    """A :func:`popen_forked` child: what a test that signals a running command uses of
    :class:`subprocess.Popen` (``pid``, ``poll``, ``send_signal``, ``kill``, ``communicate``,
    ``wait``, ``returncode``; text streams read at the end).

    The child is the server's, not this process's: it is watched and signalled through a
    pidfd (Linux), so that a signal never reaches another process that reused its pid, and
    a signal to a child that has just ended is dropped, as :class:`subprocess.Popen` does.
    """

    def __init__(self, server: _Server, request: dict[str, Any], stdin_path: str | None) -> None:
        self._server = server
        self._request: tuple[dict[str, Any], str | None] | None = (request, stdin_path)
        self.pid: int = request["pid"]
        self.returncode: int | None = None
        self._outputs = ("", "")
        try:
            self._pidfd: int | None = os.pidfd_open(self.pid)
            self._gone = False
        except ProcessLookupError:  # ended and reaped already
            self._pidfd, self._gone = None, True
        except (AttributeError, OSError):  # no pidfd here: plain kill(2) on the pid
            self._pidfd, self._gone = None, False

    def _alive(self) -> bool:
        if self._gone:
            return False
        if self._pidfd is not None:  # readable once the process has ended
            return not select.select([self._pidfd], [], [], 0)[0]
        try:
            os.kill(self.pid, 0)  # (until the server reaps it, right after its pipes close)
        except (ProcessLookupError, PermissionError):
            return False
        return True

    def poll(self) -> int | None:
        if self.returncode is None and not self._alive():
            self.wait()
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is not None or self._gone:
            return
        try:
            if self._pidfd is not None:
                signal.pidfd_send_signal(self._pidfd, sig)
            else:
                os.kill(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass  # it has ended (Popen.send_signal drops the signal then too)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def wait(self, timeout: float | None = None) -> int | None:
        """The exit status, once the child has ended (the server's timeout bounds the wait:
        ``timeout`` is accepted for :class:`subprocess.Popen`'s signature)."""
        if self._request is None:
            return self.returncode
        try:
            status, out, err = self._server.finish(*self._request)
        finally:
            self._request = None
            self._server.pending = None
            if self._pidfd is not None:
                os.close(self._pidfd)
                self._pidfd = None
            self._gone = True
        self._outputs = (out, err)
        if status is None:  # killed by the server at the request's timeout
            self.returncode = -signal.SIGKILL
            raise subprocess.TimeoutExpired(["python", "-m", "dampstab"], timeout or 0, out, err)
        self.returncode = status
        return self.returncode

    def communicate(self, timeout: float | None = None) -> tuple[str, str]:
        self.wait(timeout)
        return self._outputs


def popen_forked(
    *argv: str | os.PathLike[str],
    cwd: str | os.PathLike[str],
    env: dict[str, str] | None = None,
    memory: int | None = None,
    timeout: float = 120,
) -> ForkedProcess:
    """``python -m dampstab *argv`` forked as :func:`run_forked` does (stdin /dev/null), returned
    while it runs, for a test that signals it (the next forked command kills it, if it has
    not been waited for)."""
    server = _the_server()
    request, stdin_path = server.submit(
        [os.fspath(a) for a in argv],
        os.fspath(cwd),
        dict(os.environ if env is None else env),
        None,
        None,
        memory,
        [],
        None,
        timeout,
    )
    server.pending = ForkedProcess(server, request, stdin_path)
    return server.pending
