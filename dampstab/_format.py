"""How dampstab writes a number for a reader -- the report's tables and the CLI's alike --
and reads it back."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["format_number", "parse_number"]


def format_number(value: Any, digits: int = 6) -> str:
    """Text of a number: ``digits`` significant digits; ``inf``; ``n/a`` for NaN; ``-`` for
    None (no value); ``yes``/``no`` for a bool.

    Complex values are written as Python complex literals (``-0.4+1.96j``) so
    :func:`parse_number` (and ``complex()``) read them back.

    Examples
    --------
    >>> format_number(2.0 / 3.0), format_number(float("inf")), format_number(float("nan"))
    ('0.666667', 'inf', 'n/a')
    >>> format_number(complex(-0.4, 1.959591794))
    '-0.4+1.95959j'
    """
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (complex, np.complexfloating)):
        # + 0.0 turns -0.0 into 0.0: a sign of zero only confuses a reader
        return f"{value.real + 0.0:.{digits}g}{value.imag + 0.0:+.{digits}g}j"
    v = float(value) + 0.0
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def parse_number(text: str) -> float | complex | bool | None:
    """Inverse of :func:`format_number` (to its precision): ``-`` reads as None.

    Examples
    --------
    >>> parse_number("n/a"), parse_number("yes"), parse_number("-0.4+1.95959j")
    (nan, True, (-0.4+1.95959j))
    >>> parse_number("-") is None
    True
    """
    text = text.strip()
    if text == "-":
        return None
    if text == "n/a":
        return math.nan
    if text in ("yes", "no"):
        return text == "yes"
    if text.endswith("j"):
        return complex(text)
    return float(text)
