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
stderr and exits with status 2; Ctrl-C exits with 130 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
from collections.abc import Sequence
from types import ModuleType

from dampstab.cli._common import CLIError, OneLineArgumentParser

__all__ = ["main", "build_parser"]

#: the order in which sub-commands are listed in ``--help``
_ORDER = ("classify", "stepsize", "compare", "scene", "simulate", "tradeoff", "report")


def _command_modules() -> list[ModuleType]:
    names = [
        m.name[len("cmd_") :] for m in pkgutil.iter_modules(__path__) if m.name.startswith("cmd_")
    ]
    names.sort(key=lambda n: (_ORDER.index(n) if n in _ORDER else len(_ORDER), n))
    return [importlib.import_module(f"{__name__}.cmd_{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with one sub-parser per ``cmd_*`` module."""
    from dampstab import __version__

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


def _on_sigterm(signum: int, frame: object) -> None:
    # Turn SIGTERM into KeyboardInterrupt so atomic writers clean up their temporary files.
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status (0 ok, 2 bad input, 3 diverged, 130 interrupted)."""
    parser = build_parser()
    raw = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(_glue_dash_values(raw, _value_options(parser)))
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2)
        return int(exc.code or 0)
    prog = getattr(args, "_prog", "dampstab")
    previous = None
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not in the main thread
        previous = None
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except (CLIError, ValueError, TypeError, KeyError, OSError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
            message = f"{exc.filename}: {exc.strerror}"
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
