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

from dampstab._validation import InvalidParameterError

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


def parse_number(text: str, name: str) -> float:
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
            return parse_number(text, name)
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
        k: parse_number(v, f"{option} {k}") for k, v in parse_assignments(items, option).items()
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


def format_float(value: Any, digits: int = 6) -> str:
    """Compact human formatting; NaN prints as '-' and inf as 'inf'."""
    if value is None:
        return "-"
    v = float(value)
    if math.isnan(v):
        return "-"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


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
