"""``dampstab stepsize``: the largest stable step of one or more integrators on one system.

The system is a pair (``--ax/--av`` or ``--m/--k/--c``) or a scene file
(``--scene FILE``: the step of the whole linearized scene, from its analysis).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from dampstab._format import format_number
from dampstab.accuracy import max_stable_step
from dampstab.cli._common import (
    CLIError,
    add_method_options,
    add_system_options,
    methods_from_args,
    parse_numeric_assignments,
    print_json,
    print_text,
    system_from_args,
)
from dampstab.integrators import get

NAME = "stepsize"
HELP = "largest stable time step of integrators on x'' = a_x x + a_v v, m/k/c or a scene file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_method_options(p, help_default="at least one --method or --methods is required")
    add_system_options(p)
    p.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="integrator parameter, e.g. beta=0.25 (repeatable, or a=1,b=2); with several "
        "methods it applies to each",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="machine-readable output: one object, or a list for several methods",
    )


def _limit_record(limit: float) -> dict[str, Any]:
    unbounded = math.isinf(limit)
    return {
        "max_stable_step": None if unbounded else limit,
        "unconditionally_stable": unbounded,
        "never_stable": limit == 0.0,
    }


def _limit_text(name: str, limit: float, kind: str | None = None) -> str:
    if math.isinf(limit):
        return f"{name}: unconditionally stable"
    if limit == 0.0:
        return f"{name}: never stable (no step h > 0 is stable)"
    suffix = f" ({kind})" if kind else ""
    return f"{name}: max stable step h = {format_number(limit, 12)}{suffix}"


def run(args: argparse.Namespace) -> int:
    names = methods_from_args(args)
    if names is None:
        raise CLIError("no integrator given: use --method M (or --method a,b / --methods a b)")
    params = parse_numeric_assignments(args.param, "--param")
    integrators = [get(name, **params) for name in names]
    system = system_from_args(args)
    records: list[dict[str, Any]] = []
    lines: list[str] = []
    if system.scene is not None:
        scene = system.scene
        analysis = scene.analyze(methods={it.name: dict(it.params) for it in integrators})
        for it in integrators:
            limit = float(analysis.stable_step[it.name])
            kind = analysis.step_kind.get(it.name)
            records.append(
                {
                    "method": it.name,
                    "params": it.params,
                    "scene": system.source,
                    **_limit_record(limit),
                    "step_kind": kind,
                }
            )
            lines.append(_limit_text(it.name, limit, kind))
    else:
        for it in integrators:
            limit = float(max_stable_step(it, system.a_x, system.a_v))
            records.append(
                {
                    "method": it.name,
                    "params": it.params,
                    "a_x": system.a_x,
                    "a_v": system.a_v,
                    **_limit_record(limit),
                }
            )
            lines.append(_limit_text(it.name, limit))
    if args.json:
        print_json(records[0] if len(records) == 1 else records)
    else:
        print_text("\n".join(lines))
    return 0
