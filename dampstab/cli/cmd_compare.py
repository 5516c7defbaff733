"""``dampstab compare``: every integrator (or a chosen few) at one step on one system."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from dampstab.cli._common import finite_float, format_float, format_table, print_json, split_list

NAME = "compare"
HELP = "compare integrators at one step h on x'' = a_x x + a_v v (stability, accuracy, regime)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from dampstab.integrators import METHODS

    p.add_argument("--ax", type=finite_float("--ax"), required=True, help="a_x = F_x/m (1/s²)")
    p.add_argument("--av", type=finite_float("--av"), required=True, help="a_v = F_v/m (1/s)")
    p.add_argument("--h", type=finite_float("--h"), required=True, help="time step (s), > 0")
    p.add_argument(
        "--methods",
        metavar="a,b,...",
        help=f"comma-separated integrators (default all: {', '.join(METHODS)})",
    )
    p.add_argument("--json", action="store_true", help="a JSON list, one object per method")


def _scalar(value: Any) -> Any:
    arr = np.asarray(value)
    return arr.item() if arr.ndim == 0 else arr


def run(args: argparse.Namespace) -> int:
    from dampstab._validation import check_choice
    from dampstab.accuracy import analyze_step, regime_label
    from dampstab.integrators import METHODS, get

    names = split_list(args.methods) if args.methods is not None else list(METHODS)
    for name in names:
        check_choice(name, "method", METHODS)
    integrators = [get(name) for name in names]
    results = [analyze_step(it, args.h, args.ax, args.av) for it in integrators]
    if args.json:
        records = []
        for it, res in zip(integrators, results, strict=True):
            record = {"method": it.name, **res.as_dict()}
            record.pop("h", None)
            record.update(
                h=args.h,
                force_evaluations=it.force_evaluations,
                linear_solves=it.linear_solves,
            )
            records.append(
                {k: _scalar(v) if not isinstance(v, str) else v for k, v in record.items()}
            )
        print_json(records)
        return 0
    headers = [
        "method",
        "stable",
        "rho",
        "amp err",
        "phase err",
        "zeta_bar",
        "period err",
        "regime",
        "cost/step",
    ]
    rows = []
    for it, res in zip(integrators, results, strict=True):
        rows.append(
            [
                it.name,
                "yes" if bool(res.stable) else "NO",
                format_float(res.spectral_radius, 6),
                format_float(np.asarray(res.amplitude_error)[0], 3),
                format_float(np.asarray(res.phase_error)[0], 3),
                format_float(res.numerical_damping_ratio, 4),
                format_float(res.period_error, 3),
                regime_label(int(res.numerical_regime))
                + ("" if bool(res.regime_preserved) else " (!)"),
                it.cost,
            ]
        )
    exact = regime_label(int(results[0].exact_regime)) if results else "-"
    print(
        f"a_x = {format_float(args.ax)}, a_v = {format_float(args.av)}, "
        f"h = {format_float(args.h)}; "
        f"exact regime: {exact}  ((!) = regime not preserved)"
    )
    print(format_table(headers, rows))
    return 0
