"""``dampstab stepsize``: the largest stable step of an integrator on one system."""

from __future__ import annotations

import argparse
import math

from dampstab.cli._common import finite_float, format_float, parse_numeric_assignments, print_json

NAME = "stepsize"
HELP = "largest stable time step of an integrator on x'' = a_x x + a_v v"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from dampstab.integrators import METHODS

    p.add_argument("--method", required=True, metavar="M", help=f"integrator: {', '.join(METHODS)}")
    p.add_argument("--ax", type=finite_float("--ax"), required=True, help="a_x = F_x/m (1/s²)")
    p.add_argument("--av", type=finite_float("--av"), required=True, help="a_v = F_v/m (1/s)")
    p.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="integrator parameter, e.g. beta=0.25 (repeatable, or a=1,b=2)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    from dampstab.accuracy import max_stable_step
    from dampstab.integrators import get

    params = parse_numeric_assignments(args.param, "--param")
    integrator = get(args.method, **params)
    limit = float(max_stable_step(integrator, args.ax, args.av))
    unbounded = math.isinf(limit)
    if args.json:
        print_json(
            {
                "method": integrator.name,
                "params": integrator.params,
                "a_x": args.ax,
                "a_v": args.av,
                "max_stable_step": None if unbounded else limit,
                "unconditionally_stable": unbounded,
                "never_stable": limit == 0.0,
            }
        )
        return 0
    if unbounded:
        print(f"{integrator.name}: unconditionally stable")
    elif limit == 0.0:
        print(f"{integrator.name}: never stable (no step h > 0 is stable)")
    else:
        print(f"{integrator.name}: max stable step h = {format_float(limit, 12)}")
    return 0
