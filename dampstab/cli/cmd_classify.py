"""``dampstab classify``: the regime, eigenvalues, ζ and ω_n of one system or a CSV batch."""

from __future__ import annotations

import argparse
import csv
import io
import sys
from typing import Any

import numpy as np

from dampstab import regimes
from dampstab._format import format_number
from dampstab._io import CSV_MAX_BYTES, read_limited, read_limited_stream
from dampstab.cli._common import (
    CLIError,
    dumps,
    finite_float,
    parse_finite,
    parse_numeric_assignments,
)
from dampstab.regimes import DEFAULT_CRITICAL_RTOL

NAME = "classify"
HELP = "classify the regime of x'' = a_x x + a_v v (from a_x/a_v, m/k/c, a force law or a CSV)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("the system (choose one way)")
    src.add_argument("--ax", type=finite_float("--ax"), help="a_x = F_x/m")
    src.add_argument("--av", type=finite_float("--av"), help="a_v = F_v/m")
    src.add_argument("--m", type=finite_float("--m"), help="mass (> 0)")
    src.add_argument("--k", type=finite_float("--k"), help="stiffness")
    src.add_argument("--c", type=finite_float("--c"), help="viscous damping coefficient")
    src.add_argument("--force", help='force law F(x, v), e.g. "-k*sin(x) - c*v"')
    src.add_argument(
        "--mass", type=finite_float("--mass"), default=None, help="mass for --force (default 1)"
    )
    src.add_argument(
        "--param", action="append", metavar="NAME=VALUE", help="a parameter of --force (repeatable)"
    )
    src.add_argument(
        "--at", metavar="x=X,v=V", help="operating point for --force (default x=0,v=0)"
    )
    src.add_argument(
        "--csv", metavar="FILE", help="CSV with columns ax,av or m,k,c ('-' for stdin)"
    )
    p.add_argument(
        "--rtol",
        type=finite_float("--rtol"),
        default=None,
        help="relative tolerance for critical damping (|ζ-1| ≲ rtol; default 1e-12)",
    )
    p.add_argument(
        "--json", action="store_true", help="machine-readable output (JSON / JSON lines)"
    )


def _record(a_x: float, a_v: float, rtol: float) -> dict[str, Any]:
    regime, lam = regimes.spectrum(a_x, a_v, rtol=rtol)
    return {
        "regime": regime.label,
        "a_x": a_x,
        "a_v": a_v,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in lam],
        "damping_ratio": regimes.damping_ratio(a_x, a_v),
        "natural_frequency": regimes.natural_frequency(a_x, a_v),
    }


def _summary(rec: dict[str, Any]) -> str:
    def cplx(pair: list[float]) -> str:
        re, im = pair
        if im == 0:
            return format_number(re, 10)
        sign = "+" if im > 0 else "-"
        return f"{format_number(re, 10)} {sign} {format_number(abs(im), 10)}i"

    lines = [
        f"regime             {rec['regime']}",
        f"a_x, a_v           {format_number(rec['a_x'], 10)}, {format_number(rec['a_v'], 10)}",
        f"eigenvalues        {cplx(rec['eigenvalues'][0])},  {cplx(rec['eigenvalues'][1])}",
        f"damping ratio ζ    {format_number(rec['damping_ratio'], 10)}",
        f"natural freq ω_n   {format_number(rec['natural_frequency'], 10)} rad/s",
    ]
    return "\n".join(lines)


def _single_system(args: argparse.Namespace) -> tuple[float, float]:
    given = {
        "--ax/--av": args.ax is not None or args.av is not None,
        "--m/--k/--c": any(v is not None for v in (args.m, args.k, args.c)),
        "--force": args.force is not None,
    }
    chosen = [name for name, on in given.items() if on]
    if len(chosen) > 1:
        raise CLIError(
            f"give one of --ax/--av, --m/--k/--c, --force or --csv, not {' and '.join(chosen)}"
        )
    if not chosen:
        raise CLIError(
            "no system given: use --ax A --av B, --m M --k K --c C, --force F or --csv FILE"
        )
    if args.force is None and (args.param or args.at or args.mass is not None):
        raise CLIError("--param, --at and --mass go with --force")
    if chosen[0] == "--ax/--av":
        if args.ax is None or args.av is None:
            raise CLIError("--ax and --av must be given together")
        return args.ax, args.av
    if chosen[0] == "--m/--k/--c":
        missing = [f"--{n}" for n in "mkc" if getattr(args, n) is None]
        if missing:
            raise CLIError(f"missing {', '.join(missing)} (--m, --k and --c go together)")
        return regimes.from_mkc(args.m, args.k, args.c)
    from dampstab.symbolic import linearize_numeric  # sympy: only for a force law

    params = parse_numeric_assignments(args.param, "--param")
    at = parse_numeric_assignments([args.at] if args.at else None, "--at")
    mass = 1.0 if args.mass is None else args.mass
    return linearize_numeric(args.force, mass=mass, params=params, at=at)


_COLUMN_SETS = (("ax", "av"), ("m", "k", "c"))
_OUT_FIELDS = (
    "regime",
    "lambda1_re",
    "lambda1_im",
    "lambda2_re",
    "lambda2_im",
    "damping_ratio",
    "natural_frequency",
)


def _decode(raw: bytes, name: str) -> str:
    # utf-8-sig: a spreadsheet's byte-order mark must not become part of the first column name
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CLIError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def _read_csv(path: str) -> tuple[list[str], list[tuple[int, dict[str, str] | str]]]:
    """Header and rows ``(line, row)`` of a CSV file; a malformed row is ``(line, message)``."""
    if not path:
        raise CLIError("--csv: empty file name")
    if path == "-":
        name = "<stdin>"
        binary = getattr(sys.stdin, "buffer", None)  # absent on a replaced (text) stdin
        if binary is None:
            text = sys.stdin.read(CSV_MAX_BYTES + 1)
            if len(text) > CSV_MAX_BYTES:
                raise CLIError(f"--csv {name}: more than the limit of {CSV_MAX_BYTES >> 20} MiB")
        else:
            text = _decode(read_limited_stream(binary, CSV_MAX_BYTES, f"--csv {name}"), name)
    else:
        text = _decode(read_limited(path, CSV_MAX_BYTES, "--csv file"), path)
        name = path
    reader = csv.DictReader(io.StringIO(text, newline=""), skipinitialspace=True)
    try:
        header = reader.fieldnames
    except csv.Error as exc:
        raise CLIError(f"{name}: line 1: malformed CSV header: {exc}") from None
    if header is None:
        raise CLIError(f"{name}: empty CSV (expected a header with columns ax,av or m,k,c)")
    fields = [f.strip() for f in header]
    repeated = sorted({f for f in fields if f and fields.count(f) > 1})
    if repeated:
        raise CLIError(f"{name}: column {repeated[0]!r} appears more than once in the header")
    reader.fieldnames = fields
    rows: list[tuple[int, dict[str, str] | str]] = []
    while True:
        # csv.Error (e.g. a field beyond the size limit) is not a ValueError: report the
        # row and go on, so the valid rows are still processed
        first_line = reader.line_num + 1
        try:
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            rows.append((first_line, f"malformed CSV row: {exc}"))
            continue
        rows.append((reader.line_num, row))
    return fields, rows


def _batch(args: argparse.Namespace, rtol: float) -> int:
    fields, rows = _read_csv(args.csv)
    source = "<stdin>" if args.csv == "-" else args.csv
    present = [cols for cols in _COLUMN_SETS if set(cols) <= set(fields)]
    if not present:
        raise CLIError(f"{source}: missing columns: need ax,av or m,k,c, got {','.join(fields)}")
    if len(present) > 1:
        raise CLIError(f"{source}: ambiguous columns: give ax,av or m,k,c, not both")
    columns = present[0]
    good_lines: list[int] = []
    good_rows: list[dict[str, str]] = []
    values: list[list[float]] = []
    bad = 0
    for line, row in rows:
        try:
            if isinstance(row, str):  # malformed (the csv module's message)
                raise CLIError(row)
            if None in row or any(row.get(c) in (None, "") for c in columns):
                raise CLIError(f"expected {len(fields)} fields with {','.join(columns)} filled in")
            nums = [parse_finite(row[c].strip(), c) for c in columns]
            if columns == ("m", "k", "c"):
                nums = list(regimes.from_mkc(*nums))
        except (ValueError, CLIError) as exc:
            bad += 1
            print(f"dampstab classify: {source}: line {line}: {exc}", file=sys.stderr)
            continue
        good_lines.append(line)
        good_rows.append(row)
        values.append(nums)

    arr = np.array(values, dtype=float).reshape(-1, 2)
    a_x, a_v = arr[:, 0], arr[:, 1]
    # one vectorized pass over all valid rows
    reg, lam = regimes.spectrum(a_x, a_v, rtol=rtol)
    zeta = regimes.damping_ratio(a_x, a_v)
    omega = regimes.natural_frequency(a_x, a_v)
    labels = [r.label for r in regimes.Regime]

    out = sys.stdout
    if args.json:
        for i, line in enumerate(good_lines):
            rec = {
                "line": line,
                "regime": labels[int(reg[i])],
                "a_x": a_x[i],
                "a_v": a_v[i],
                "eigenvalues": [[lam[i, 0].real, lam[i, 0].imag], [lam[i, 1].real, lam[i, 1].imag]],
                "damping_ratio": zeta[i],
                "natural_frequency": omega[i],
            }
            out.write(dumps(rec) + "\n")
    else:
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(list(fields) + list(_OUT_FIELDS))
        for i, row in enumerate(good_rows):
            extra = [
                labels[int(reg[i])],
                repr(float(lam[i, 0].real)),
                repr(float(lam[i, 0].imag)),
                repr(float(lam[i, 1].real)),
                repr(float(lam[i, 1].imag)),
                "" if np.isnan(zeta[i]) else repr(float(zeta[i])),
                "" if np.isnan(omega[i]) else repr(float(omega[i])),
            ]
            writer.writerow([row.get(f, "") for f in fields] + extra)
    out.flush()
    return 2 if bad else 0


def run(args: argparse.Namespace) -> int:
    rtol = DEFAULT_CRITICAL_RTOL if args.rtol is None else args.rtol
    if rtol < 0:
        raise CLIError(f"--rtol must be >= 0, got {rtol:g}")
    if args.csv is not None:
        others = [args.ax, args.av, args.m, args.k, args.c, args.force]
        if any(v is not None for v in others):
            raise CLIError("--csv cannot be combined with a single system")
        return _batch(args, rtol)
    a_x, a_v = _single_system(args)
    rec = _record(a_x, a_v, rtol)
    if args.json:
        print(dumps(rec))
    else:
        print(_summary(rec))
    return 0
