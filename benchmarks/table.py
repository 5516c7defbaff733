"""Markdown table of a benchmark JSON: ``python -m benchmarks.table FILE.json``.

Prints one row per figure (value, interquartile range, target, met) for the
README, so the documented figures are pasted from the committed run, not typed.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def _number(value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, str):
        return float(value)  # "inf", "-inf"
    return float(value)


def _value(figure: dict[str, Any]) -> str:
    value = _number(figure["value"])
    unit = figure["unit"]
    if not math.isfinite(value):
        return str(value)
    if unit == "exponent":
        return f"{value:.2f}"
    if unit == "x":
        return f"{value:.3g}×"
    if unit == "1/s":
        return f"{value:.3g} /s"
    return f"{value:.3g} {unit}"


def markdown(report: dict[str, Any]) -> str:
    lines = [
        "| area | figure | value | IQR | target | met |",
        "| --- | --- | ---: | --- | --- | --- |",
    ]
    for area in report["areas"]:
        if not area["figures"]:
            lines.append(f"| {area['area']} | ({area['status']}) | | | | |")
        for f in area["figures"]:
            q1, q3 = _number(f["q1"]), _number(f["q3"])
            iqr = f"{q1:.3g}–{q3:.3g}" if math.isfinite(q1) and math.isfinite(q3) else ""
            target = ""
            if f["target"] is not None:
                target = ("≥ " if f["higher_is_better"] else "≤ ") + f"{_number(f['target']):g}"
            met = {True: "yes", False: "**no**", None: ""}[f["met"]]
            lines.append(
                f"| {area['area']} | {f['name']} | {_value(f)} | {iqr} | {target} | {met} |"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.table", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("report", type=Path, help="a JSON file written by python -m benchmarks")
    args = parser.parse_args(argv)
    report = json.loads(args.report.read_text(encoding="utf-8"))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
