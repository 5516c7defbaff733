"""Shared helpers of the sub-commands: parsing ``k=v`` options, JSON and table output."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Iterable, Sequence
from typing import Any, NoReturn

import numpy as np

from dampstab._validation import InvalidParameterError, check_choice
from dampstab.integrators import METHODS
from dampstab.regimes import from_mkc

#: characters never printed raw: C0 and C1 controls, DEL, and the bidirectional overrides
#: and isolates (which reorder what a terminal shows)
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def printable(text: object, *, keep_newlines: bool = False) -> str:
    """``text`` with control characters escaped (``\\x1b``, ``\\n``, ``\\u202e``).

    User-provided names (force names, file names) go through this before they reach a
    terminal, so an escape sequence in a scene file cannot act on it.

    Examples
    --------
    >>> printable("a\\x1b[31mred\\nb")
    'a\\\\x1b[31mred\\\\nb'
    >>> printable("a\\nb", keep_newlines=True)
    'a\\nb'
    """

    def escape(match: re.Match[str]) -> str:
        ch = match.group()
        if ch == "\n" and keep_newlines:
            return ch
        return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}.get(ch) or (
            f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}"
        )

    return _UNPRINTABLE.sub(escape, str(text))


class CLIError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


class OneLineArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr with status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_finite(text: str, name: str) -> float:
    """Parse a finite float, naming ``name`` in the error."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InvalidParameterError(f"{name} must be finite, got {text!r}")
    if value == 0.0 and re.search("[1-9]", re.split("[eE]", text.strip(), maxsplit=1)[0]):
        # a non-zero number below the float range would silently become 0 (its sign matters)
        raise InvalidParameterError(f"{name} {text.strip()!r} underflows to 0 (below ~4.9e-324)")
    return value


def finite_float(name: str):
    """An argparse ``type=`` that accepts only finite floats (errors name the option)."""

    def convert(text: str) -> float:
        try:
            return parse_finite(text, name)
        except InvalidParameterError as exc:
            message = str(exc)
            if "underflows" not in message:
                message = f"must be a finite number, got {text!r}"
            raise argparse.ArgumentTypeError(message.removeprefix(f"{name} ")) from None

    convert.__name__ = name
    return convert


def parse_assignments(items: Sequence[str] | None, option: str = "--param") -> dict[str, str]:
    """Parse repeated ``key=value`` options (also ``a=1,b=2``) into a dict of strings."""
    out: dict[str, str] = {}
    for item in items or ():
        for part in item.split(","):
            part = part.strip()
            if not part:
                continue
            key, sep, value = part.partition("=")
            key, value = key.strip(), value.strip()
            if not sep or not key or not value:
                raise CLIError(f"{option} expects key=value, got {part!r}")
            if key in out:
                raise CLIError(f"{option} {key} given twice")
            out[key] = value
    return out


def parse_numeric_assignments(
    items: Sequence[str] | None, option: str = "--param"
) -> dict[str, float]:
    """Like :func:`parse_assignments` but each value must be a finite number."""
    return {
        k: parse_finite(v, f"{option} {k}") for k, v in parse_assignments(items, option).items()
    }


def split_list(text: str | None) -> list[str] | None:
    """Split a comma-separated option value; None stays None."""
    if text is None:
        return None
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise CLIError("expected a non-empty comma-separated list")
    return items


def jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, enums and non-finite floats (→ null) for JSON."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)) and not hasattr(value, "label"):
        return int(value)
    if hasattr(value, "label"):
        return value.label
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, complex | np.complexfloating):
        return [jsonable(value.real), jsonable(value.imag)]
    return value


def dumps(value: Any) -> str:
    """JSON text of ``value`` after :func:`jsonable` (strict: no NaN)."""
    return json.dumps(jsonable(value), allow_nan=False)


def print_text(text: str) -> None:
    """Print ``text`` (lines) with every other control character escaped (:func:`printable`)."""
    print(printable(text, keep_newlines=True), file=sys.stdout)


def print_json(value: Any) -> None:
    print(dumps(value), file=sys.stdout)


def format_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """Left-aligned plain-text table."""
    text_rows = [[h for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in text_rows) for i in range(len(headers))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in text_rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def progress(
    iterable: Iterable[Any], *, total: int | None = None, desc: str = "", quiet: bool = False
):
    """Wrap ``iterable`` in a tqdm bar on a terminal (stderr); plain iteration otherwise."""
    if quiet or not sys.stderr.isatty():
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, leave=False, file=sys.stderr)


# --------------------------------------------------------------------------- systems


class SystemChoice:
    """The system a command was given: a pair ``(a_x, a_v)``, or a scene file.

    Attributes
    ----------
    a_x, a_v : float or None
        The pair (None for a scene).
    scene : Scene or None
        The loaded scene (``--scene FILE``).
    source : str
        How it was named, for messages (``"--ax/--av"``, ``"--m/--k/--c"`` or the file).
    """

    def __init__(
        self, a_x: float | None, a_v: float | None, scene: Any = None, source: str = ""
    ) -> None:
        self.a_x, self.a_v, self.scene, self.source = a_x, a_v, scene, source


def add_system_options(p: argparse.ArgumentParser, *, scene: bool = True) -> None:
    """Declare the ways of naming a system: ``--ax/--av``, ``--m/--k/--c`` and ``--scene``."""
    group = p.add_argument_group("the system (choose one way)")
    group.add_argument("--ax", type=finite_float("--ax"), metavar="A", help="a_x = F_x/m (1/s²)")
    group.add_argument("--av", type=finite_float("--av"), metavar="B", help="a_v = F_v/m (1/s)")
    group.add_argument("--m", type=finite_float("--m"), metavar="M", help="mass (> 0)")
    group.add_argument("--k", type=finite_float("--k"), metavar="K", help="stiffness")
    group.add_argument("--c", type=finite_float("--c"), metavar="C", help="damping coefficient")
    if scene:
        group.add_argument(
            "--scene", metavar="FILE", help="a scene file (TOML): its modes, through its analysis"
        )


def system_from_args(args: argparse.Namespace) -> SystemChoice:
    """The one system named by :func:`add_system_options`' options (the scene loaded).

    Raises
    ------
    CLIError
        If no way or more than one is used, or a way is incomplete.
    """
    given = {
        "--ax/--av": args.ax is not None or args.av is not None,
        "--m/--k/--c": any(getattr(args, n) is not None for n in "mkc"),
        "--scene": getattr(args, "scene", None) is not None,
    }
    chosen = [name for name, on in given.items() if on]
    ways = ", ".join(n for n in given if n != "--scene" or hasattr(args, "scene"))
    if len(chosen) > 1:
        raise CLIError(f"give one of {ways}, not {' and '.join(chosen)}")
    if not chosen:
        raise CLIError(f"no system given: use {ways}")
    if chosen[0] == "--ax/--av":
        if args.ax is None or args.av is None:
            raise CLIError("--ax and --av must be given together")
        return SystemChoice(args.ax, args.av, source="--ax/--av")
    if chosen[0] == "--m/--k/--c":
        missing = [f"--{n}" for n in "mkc" if getattr(args, n) is None]
        if missing:
            raise CLIError(f"missing {', '.join(missing)} (--m, --k and --c go together)")
        a_x, a_v = from_mkc(args.m, args.k, args.c)
        return SystemChoice(float(a_x), float(a_v), source="--m/--k/--c")
    from dampstab.particles import load_scene

    return SystemChoice(None, None, scene=load_scene(args.scene), source=args.scene)


def add_method_options(p: argparse.ArgumentParser, *, help_default: str) -> None:
    """``--method a,b`` (repeatable) and ``--methods a b`` (or ``a,b``): one list of integrators."""
    p.add_argument(
        "--method",
        action="append",
        metavar="M[,M...]",
        help=f"integrator(s), comma-separated, repeatable: {', '.join(METHODS)}",
    )
    p.add_argument(
        "--methods",
        nargs="+",
        action="extend",
        metavar="M",
        help=f"integrators, space- or comma-separated ({help_default})",
    )


def methods_from_args(args: argparse.Namespace) -> list[str] | None:
    """The integrators of ``--method``/``--methods`` in order, each once; None if neither.

    Raises
    ------
    CLIError
        For an empty list (``--methods ,``).
    UnknownMethodError
        For a name not in the registry.
    """
    given = [*(args.method or ()), *(args.methods or ())]
    if not given:
        return None
    names: list[str] = []
    for text in given:
        for name in split_list(text) or ():
            check_choice(name, "method", METHODS)
            if name not in names:
                names.append(name)
    return names
