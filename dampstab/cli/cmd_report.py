"""``dampstab report``: write the stability report (figures, index.md, index.html)."""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from dampstab.cli._common import CLIError, finite_float, print_json, print_text, split_list
from dampstab.regimes import from_mkc

NAME = "report"
HELP = "write a stability report: figures plus index.md and a self-contained index.html"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        default="reports",
        metavar="DIR",
        help="output directory (default: reports); other files in it are kept, and the "
        "previous report is replaced as a whole",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace an index.md, index.html or figure of the report's names that dampstab "
        "did not write (refused otherwise)",
    )
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument(
        "--scene",
        metavar="FILE",
        help="report on a TOML scene: mode spectrum, stable step per method, limiting force, "
        "and for an SPH scene the stable step against the CFL rule dt <= C h/c with the "
        "effective C (default: the built-in demo cloth when no system is given)",
    )
    scene.add_argument("--no-scene", action="store_true", help="leave out the scene part")
    system = parser.add_argument_group(
        "system", "one system to report on; default: one system per regime"
    )
    system.add_argument("--ax", type=finite_float("--ax"), metavar="A", help="a_x = F_x/m (1/s²)")
    system.add_argument("--av", type=finite_float("--av"), metavar="B", help="a_v = F_v/m (1/s)")
    system.add_argument("--m", type=finite_float("--m"), metavar="M", help="mass (kg), > 0")
    system.add_argument("--k", type=finite_float("--k"), metavar="K", help="stiffness (N/m)")
    system.add_argument("--c", type=finite_float("--c"), metavar="C", help="damping (N s/m)")
    parser.add_argument(
        "--methods",
        metavar="LIST",
        help="comma-separated integrators (default: ten representative ones, "
        "dampstab.report.DEFAULT_METHODS)",
    )
    parser.add_argument(
        "--h",
        type=finite_float("--h"),
        metavar="H",
        help="step of the trajectory figure and one-step table (s); default 0.5/ω",
    )
    parser.add_argument("--format", choices=("png", "svg"), default="png", help="image format")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="coarser grids and lower resolution (same table numbers)",
    )
    parser.add_argument(
        "--no-workprecision",
        action="store_true",
        help="leave out the work-precision figure (it times real runs)",
    )
    parser.add_argument(
        "--sweep",
        metavar="RESULTS",
        help="add the map of a parameter sweep (the .parquet or .csv of dampstab sweep)",
    )
    parser.add_argument(
        "--tol",
        type=finite_float("--tol"),
        metavar="TOL",
        help="error tolerance of the trade-off (relative position error; default 1e-3, "
        "dampstab.report.WORKPRECISION_TOL)",
    )
    parser.add_argument("--json", action="store_true", help="print the written files as JSON")


def _systems(args: argparse.Namespace):
    from dampstab.report import System

    pair = (args.ax, args.av)
    mkc = (args.m, args.k, args.c)
    has_pair = any(v is not None for v in pair)
    has_mkc = any(v is not None for v in mkc)
    if has_pair and has_mkc:
        raise CLIError("give either --ax/--av or --m/--k/--c, not both")
    if has_pair:
        if None in pair:
            raise CLIError("--ax and --av must be given together")
        return (System("system", args.ax, args.av),)
    if has_mkc:
        if None in mkc:
            raise CLIError("--m, --k and --c must be given together")
        a_x, a_v = from_mkc(args.m, args.k, args.c)
        return (System("system", float(a_x), float(a_v)),)
    return None


def _command(args: argparse.Namespace) -> str:
    """The command line as run (shlex-quoted) when this process is the CLI running it;
    otherwise (an in-process ``main([...])``) the same options in ``--help`` order.

    An absolute ``--out`` is written ``DIR``: the report's bytes do not depend on the
    machine's paths (a relative one, e.g. the quick start's ``reports``, is kept).
    """
    return shlex.join(_portable_out(_words(args)))


def _portable_out(words: list[str]) -> list[str]:
    out = list(words)
    for i, word in enumerate(out):
        if word == "--out" and i + 1 < len(out) and os.path.isabs(out[i + 1]):
            out[i + 1] = "DIR"
        elif word.startswith("--out=") and os.path.isabs(word[len("--out=") :]):
            out[i] = "--out=DIR"
    return out


def _words(args: argparse.Namespace) -> list[str]:
    raw = sys.argv[1:]
    if raw and raw[0] == NAME:
        # import cycle: dampstab.cli imports this module to build its parser
        from dampstab.cli import _glue_dash_values, _value_options, build_parser

        parser = build_parser()
        try:
            parsed = parser.parse_args(_glue_dash_values(raw, _value_options(parser)))
        except SystemExit:
            parsed = None
        if parsed is not None and _same(vars(parsed), vars(args)):
            return ["dampstab", *raw]
    words = ["dampstab", NAME]
    for action in _actions():
        value = getattr(args, action.dest, None)
        if action.nargs == 0:
            if value:
                words.append(action.option_strings[0])
        elif value is not None and (value != action.default or action.dest == "out"):
            words += [action.option_strings[0], str(value)]
    return words


def _same(a: dict, b: dict) -> bool:
    keys = {k for k in a.keys() | b.keys() if not k.startswith("_")}
    return all(a.get(k) == b.get(k) for k in keys)


def _actions() -> list[argparse.Action]:
    """The options of ``dampstab report`` in the order ``--help`` lists them."""
    parser = argparse.ArgumentParser(add_help=False)
    add_arguments(parser)
    return [a for a in parser._actions if a.option_strings]


def run(args: argparse.Namespace) -> int:
    from dampstab.report import build_report, trajectory_steps

    systems = _systems(args)
    methods = split_list(args.methods)
    trajectory_steps(systems, args.h, name="--h")  # the report's size, refused before any work
    report = build_report(
        args.out,
        systems=systems,
        methods=methods,
        scene=False if args.no_scene else args.scene,
        h=args.h,
        fmt=args.format,
        quick=args.quick,
        workprecision=False if args.no_workprecision else None,
        sweep=args.sweep,
        tol=args.tol,
        command=_command(args),
        force=args.force,
    )
    files = [str(p) for p in report.files]
    if args.json:
        print_json(
            {
                "directory": str(report.directory),
                "figures": [str(report.directory / f.filename) for f in report.figures],
                "index_md": str(report.directory / "index.md"),
                "index_html": str(report.directory / "index.html"),
            }
        )
    else:
        lines = [f"wrote {len(files)} files to {report.directory}:"]
        lines += [f"  {path}" for path in files]
        print_text("\n".join(lines))
    return 0
