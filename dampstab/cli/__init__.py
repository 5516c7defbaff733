"""The ``dampstab`` command-line interface.

The CLI is thin: it parses, calls the library, and formats (a readable table or
``--json``). Each sub-command lives in its own module ``dampstab/cli/cmd_<name>.py``
exposing:

1. ``NAME`` (the sub-command) and ``HELP`` (one line);
2. ``add_arguments(parser)`` to declare its options;
3. ``run(args) -> int`` returning the exit status.

Modules are discovered automatically, so adding a command is adding one file.
Errors are mapped in one place (:func:`main`): bad input (any ``ValueError`` or
``TypeError`` from the library, or a :class:`CLIError`) prints one line on
stderr and exits with status 2, as does a ``RecursionError``, ``MemoryError`` or
``OverflowError`` that escapes a command (a last-resort net). SIGINT (Ctrl-C) and
SIGTERM exit with status 130 and one line, never a traceback, also when they
arrive while the modules are imported; a run that received one never exits 0,
even if some library caught the interrupt, and never commits an output after it.
"""

from __future__ import annotations

import os.path
import signal
import sys

#: SIGINT/SIGTERM received while the CLI's modules were being imported (see _record_early)
_EARLY_SIGNALS: list[int] = []


def _record_early(signum: int, frame: object) -> None:
    _EARLY_SIGNALS.append(signum)


def _running_as_the_cli() -> bool:
    # os.path, not pathlib: this runs before the handler below, so it imports nothing new
    argv0 = sys.argv[0] if sys.argv and sys.argv[0] else ""
    name = os.path.basename(argv0)
    return os.path.splitext(name)[0] == "dampstab" or (
        name == "__main__.py" and os.path.basename(os.path.dirname(argv0)) == "dampstab"
    )


if _running_as_the_cli():
    # Before the heavy imports (numpy, the commands): an interrupt now is recorded and main()
    # exits with one line, instead of a KeyboardInterrupt traceback out of an import.
    try:
        for _signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(_signum, _record_early)
    except ValueError:  # not in the main thread
        pass

import argparse  # noqa: E402
import importlib  # noqa: E402
import pkgutil  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from types import ModuleType  # noqa: E402

from dampstab import __version__, _io  # noqa: E402
from dampstab.cli._common import CLIError, OneLineArgumentParser, printable  # noqa: E402

__all__ = ["main", "build_parser"]

#: exit status after SIGINT or SIGTERM
EXIT_INTERRUPTED = 130

#: the order in which sub-commands are listed in ``--help``
_ORDER = ("classify", "stepsize", "compare", "scene", "simulate", "tradeoff", "sweep", "report")


# ``dampstab --help`` imports every cmd_*.py: they import the light core (regimes,
# integrators, accuracy) at the top and, inside ``run``, what is heavy or optional: the
# particles (scipy), sympy (dampstab.symbolic), dampstab.report, dampstab.sweep,
# dampstab.workprecision, and dask, pandas, distributed, tqdm.
def _command_modules() -> list[ModuleType]:
    names = [
        m.name[len("cmd_") :] for m in pkgutil.iter_modules(__path__) if m.name.startswith("cmd_")
    ]
    names.sort(key=lambda n: (_ORDER.index(n) if n in _ORDER else len(_ORDER), n))
    return [importlib.import_module(f"{__name__}.cmd_{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with one sub-parser per ``cmd_*`` module."""
    parser = OneLineArgumentParser(
        prog="dampstab",
        description="Stability analysis of damped oscillators and particle simulations.",
    )
    parser.add_argument("--version", action="version", version=f"dampstab {__version__}")
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=OneLineArgumentParser
    )
    sub.required = True
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _prog=f"dampstab {module.NAME}")
    return parser


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """Long options (of the parser and every sub-parser) that take a value."""
    out: set[str] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _value_options(sub)
        elif action.option_strings and action.nargs != 0:
            out.update(o for o in action.option_strings if o.startswith("--"))
    return out


def _glue_dash_values(argv: Sequence[str], value_options: set[str]) -> list[str]:
    """Rewrite ``--opt -value`` as ``--opt=-value``.

    argparse reads a value that starts with ``-`` as an option unless it looks
    like a plain negative number, so ``--ax -1e300`` or ``--force "-k*x"`` would
    fail; every dampstab option that takes a value accepts such values.
    """
    out: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if (
            token in value_options
            and i + 1 < len(argv)
            and argv[i + 1].startswith("-")
            and argv[i + 1] != "-"
            and not argv[i + 1].startswith("--")
        ):
            out.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        out.append(token)
        i += 1
    return out


def _on_signal(signum: int, frame: object) -> None:
    # SIGINT and SIGTERM both become KeyboardInterrupt, so atomic writers clean up their
    # temporary files; the record keeps the exit status nonzero if a library swallows it.
    _io.received_signals.append(signum)
    if len(_io.received_signals) > 1:
        # already interrupting: a second signal (SIGTERM then SIGINT) is recorded but must
        # not interrupt the clean-up -- raised there, it escaped main() as a traceback
        return
    raise KeyboardInterrupt


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _say(prog: str, message: str) -> None:
    with _io.deferred_interrupts():
        try:
            print(printable(f"{prog}: {message}"), file=sys.stderr)
        except (OSError, ValueError):  # stderr closed
            pass


def _quiet_unraisable(prog: str):
    def hook(unraisable: object) -> None:
        # e.g. "Exception ignored in ... seek of closed file" from a zipfile writer that an
        # interrupt cut short: after an interrupt it is noise, otherwise one line
        if _io.interrupted():
            return
        exc = getattr(unraisable, "exc_value", None)
        if exc is not None:
            _say(prog, f"warning: ignored {type(exc).__name__}: {_one_line(exc)}")

    return hook


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status (0 ok, 2 bad input, 3 diverged, 130 interrupted)."""
    prog = "dampstab"
    previous: dict[int, object] = {}
    previous_hook = sys.unraisablehook
    _io.received_signals.clear()
    try:
        try:
            for signum in (signal.SIGINT, signal.SIGTERM):
                previous[signum] = signal.signal(signum, _on_signal)
        except ValueError:  # not in the main thread
            pass
        sys.unraisablehook = _quiet_unraisable(prog)
        if _EARLY_SIGNALS:
            _io.received_signals.extend(_EARLY_SIGNALS)
            _EARLY_SIGNALS.clear()
            raise KeyboardInterrupt
        return _run(argv)
    except KeyboardInterrupt:
        _say(_current_prog[0] or prog, "interrupted")
        return EXIT_INTERRUPTED
    finally:
        _current_prog[0] = None
        # As the CLI, the status is decided: a late signal must not kill the exiting process
        # (Python's finalization resets its handlers to the default, not an ignored signal).
        final = signal.SIG_IGN if argv is None and _running_as_the_cli() else None
        for signum, handler in previous.items():
            try:
                signal.signal(signum, handler if final is None else final)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                pass
        if argv is not None:
            # in-process (tests, scripts): restore; as the CLI, keep the quiet hook for the
            # objects collected at exit
            sys.unraisablehook = previous_hook
            # and forget this call's signals: a later library call in the same process
            # (write_report, Trajectory.save) must not raise for an interrupt already handled
            _io.received_signals.clear()


#: the running sub-command's program name, for the interrupt message
_current_prog: list[str | None] = [None]


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(_glue_dash_values(raw, _value_options(parser)))
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2)
        _io.raise_if_interrupted()
        return int(exc.code or 0)
    prog = getattr(args, "_prog", "dampstab")
    _current_prog[0] = prog
    try:
        status = int(args._run(args) or 0)
    except KeyboardInterrupt:
        raise
    except BrokenPipeError:
        _io.raise_if_interrupted()
        return 0
    except (RecursionError, MemoryError, OverflowError) as exc:
        # a last-resort net: the library should refuse such input itself
        if _io.interrupted(exc):
            raise KeyboardInterrupt from None
        if isinstance(exc, RecursionError):
            what = "input nested too deeply"
        elif isinstance(exc, MemoryError):
            what = "out of memory"
        else:
            what = "numeric overflow"
        _say(prog, f"error: {what} ({type(exc).__name__}: {_one_line(exc)})")
        return 2
    except (CLIError, ValueError, TypeError, KeyError, OSError) as exc:
        if _io.interrupted(exc):
            # e.g. zipfile's "can't close the ZIP file while there is an open writing handle"
            # after an interrupt inside np.savez: it is the interrupt that matters
            raise KeyboardInterrupt from None
        message = _one_line(exc)
        if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
            message = f"{exc.filename}: {exc.strerror}"
        _say(prog, f"error: {message}")
        return 2
    _io.raise_if_interrupted()  # a library swallowed an interrupt: never exit 0 after one
    return status
