"""``dampstab compare``: every integrator (or a chosen few) at one step on one system.

The system is a pair (``--ax/--av`` or ``--m/--k/--c``) or a scene file (``--scene
FILE``): then the scene's limiting mode (the mode that sets the step of its reference
method, see ``dampstab scene``) is compared, which is meaningful only when the scene's
damping is modal (its modes decouple into independent 2×2 systems).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from dampstab._format import format_number
from dampstab.accuracy import analyze_step, regime_label
from dampstab.cli._common import (
    CLIError,
    add_method_options,
    add_system_options,
    finite_float,
    format_table,
    methods_from_args,
    print_json,
    printable,
    system_from_args,
)
from dampstab.integrators import METHODS, get

NAME = "compare"
HELP = (
    "compare integrators at one step h on x'' = a_x x + a_v v, m/k/c or a scene's limiting mode "
    "(stability, accuracy, regime)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_system_options(p)
    p.add_argument("--h", type=finite_float("--h"), required=True, help="time step (s), > 0")
    add_method_options(p, help_default=f"default all: {', '.join(METHODS)}")
    p.add_argument("--json", action="store_true", help="a JSON list, one object per method")


def _limiting_mode(scene: Any, source: str) -> tuple[float, float, str]:
    """The (a_x, a_v) of the scene's limiting mode, or a CLIError saying why there is none."""
    analysis = scene.analyze()
    method = analysis.reference_method
    mode = None if method is None else analysis.limiting_mode.get(method)
    if mode is None:
        raise CLIError(
            f"{source}: no mode limits the step (no free, stable-step-limiting mode): "
            "there is no mode to compare; see dampstab scene"
        )
    if analysis.modal is False:
        raise CLIError(
            f"{source}: the damping is not modal, so the modes do not decouple and one mode's "
            "2x2 comparison is not meaningful; use dampstab stepsize --scene or dampstab scene"
        )
    what = (
        f"{source}: limiting mode {mode} of {method} (of {analysis.n_free} free coordinates"
        + ("" if analysis.complete else ", an estimate")
        + ")"
    )
    return float(analysis.a_x[mode]), float(analysis.a_v[mode]), what


def _scalar(value: Any) -> Any:
    arr = np.asarray(value)
    return arr.item() if arr.ndim == 0 else arr


def run(args: argparse.Namespace) -> int:
    names = methods_from_args(args) or list(METHODS)
    integrators = [get(name) for name in names]
    system = system_from_args(args)
    context = None
    if system.scene is not None:
        a_x, a_v, context = _limiting_mode(system.scene, system.source)
    else:
        a_x, a_v = system.a_x, system.a_v
    results = [analyze_step(it, args.h, a_x, a_v) for it in integrators]
    if args.json:
        records = []
        for it, res in zip(integrators, results, strict=True):
            record = {"method": it.name, **res.as_dict()}
            record.pop("h", None)
            if context is not None:
                record.update(scene=system.source, a_x=a_x, a_v=a_v)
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
                format_number(res.spectral_radius, 6),
                format_number(np.asarray(res.amplitude_error)[0], 3),
                format_number(np.asarray(res.phase_error)[0], 3),
                format_number(res.numerical_damping_ratio, 4),
                format_number(res.period_error, 3),
                regime_label(int(res.numerical_regime))
                + ("" if bool(res.regime_preserved) else " (!)"),
                it.cost,
            ]
        )
    exact = regime_label(int(results[0].exact_regime)) if results else "-"
    if context is not None:
        print(printable(context))
    print(
        f"a_x = {format_number(a_x)}, a_v = {format_number(a_v)}, "
        f"h = {format_number(args.h)}; "
        f"exact regime: {exact}  ((!) = regime not preserved)"
    )
    print(format_table(headers, rows))
    return 0
