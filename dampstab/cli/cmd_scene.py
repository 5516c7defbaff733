"""``dampstab scene``: a scene file's modes, regimes, stable step per method and limiting force."""

from __future__ import annotations

import argparse
import math
from typing import Any

from dampstab._format import format_number
from dampstab.cli._common import (
    CLIError,
    dumps,
    format_table,
    parse_numeric_assignments,
    print_text,
    printable,
)
from dampstab.integrators import METHODS
from dampstab.regimes import Regime

NAME = "scene"
HELP = (
    "analyze a scene file: modes, regimes, the stable step of every method and the limiting force"
)

#: scenes with at most this many free coordinates list every mode in --json
JSON_MODES_LIMIT = 500


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="scene file (TOML)")
    p.add_argument(
        "--method",
        metavar="M",
        help="the method whose limiting mode and force are reported (default: the scene's "
        "[integrator] method, else symplectic_euler)",
    )
    p.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="a parameter of --method (repeatable), e.g. beta=0.3",
    )
    p.add_argument(
        "--about",
        choices=("state", "rest"),
        default="state",
        help="linearize about the initial state (default) or the static equilibrium",
    )
    p.add_argument(
        "--bound",
        choices=("lanczos", "gershgorin"),
        default="lanczos",
        help="large scenes: Lanczos estimate (default) or guaranteed Gershgorin bound",
    )
    p.add_argument(
        "--dense-limit",
        type=int,
        default=None,
        metavar="N",
        help="free coordinates up to which every mode is computed (default 1500)",
    )
    p.add_argument(
        "--modes", action="store_true", help="also list every mode (a_x, a_v, ω_n, ζ, regime)"
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    from dampstab.particles import load_scene
    from dampstab.particles.analysis import DENSE_LIMIT, analyze_scene

    params = parse_numeric_assignments(args.param, "--param")
    if params and args.method is None:
        raise CLIError("--param needs --method")
    if args.method is not None and args.method not in METHODS:
        raise CLIError(
            f"unknown method {args.method!r}; choose one of: {', '.join(sorted(METHODS))}"
        )
    dense_limit = DENSE_LIMIT if args.dense_limit is None else args.dense_limit
    if dense_limit < 0:
        raise CLIError(f"--dense-limit must be >= 0, got {dense_limit}")

    scene = load_scene(args.file)
    methods: dict[str, dict[str, Any]] = {name: {} for name in METHODS}
    analysis = analyze_scene(
        scene,
        about=args.about,
        methods=methods,
        reference_method=args.method,
        dense_limit=dense_limit,
        bound=args.bound,
    )
    selected = None
    if args.method is not None and params:
        selected = analyze_scene(
            scene,
            about=args.about,
            methods={args.method: params},
            reference_method=args.method,
            dense_limit=dense_limit,
            bound=args.bound,
        )

    if args.json:
        print(dumps(_json_record(scene, analysis, selected, args.method, params)))
    else:
        print_text(_text_summary(scene, analysis, selected, args.method, params))
        if args.modes:
            print()
            print(_mode_table(analysis))
    return 0


def _json_record(
    scene: Any, analysis: Any, selected: Any, method: str | None, params: dict[str, float]
) -> dict[str, Any]:
    record: dict[str, Any] = {
        "file": scene.source,
        "n_particles": scene.n_particles,
        "dimension": scene.dimension,
        "n_free": analysis.n_free,
        "analysis": analysis.method,
        "complete": analysis.complete,
        "modal": analysis.modal,
        # null (JSON) for an unconditionally stable method: jsonable maps inf -> null
        "stable_step": {name: step for name, step in analysis.stable_step.items()},
        # "exact" (the whole system's limit), "lower bound" (proven) or "estimate"
        "step_kind": dict(analysis.step_kind),
        "reference_method": analysis.reference_method,
        "limited_by": analysis.limited_by,
        "force_shares": dict(analysis.force_shares),
        "regimes": analysis.regime_counts,
        "ill_posed": analysis.ill_posed,
        "omega_max": analysis.omega_max,
        "omega_max_bound": analysis.omega_max_bound,
        # a machine-readable word on what the steps leave out (null when nothing is)
        "warning": (
            f"{analysis.ill_posed} ill-posed (growing) mode(s): no step keeps them bounded; "
            "stable_step covers the other modes only"
            if analysis.ill_posed
            else None
        ),
    }
    if analysis.complete and analysis.n_free <= JSON_MODES_LIMIT:
        record["modes"] = analysis.modes()
        if analysis.eigenvalues.size:
            record["eigenvalues"] = [
                {"re": float(z.real), "im": float(z.imag), "regime": Regime(int(r)).label}
                for z, r in zip(analysis.eigenvalues, analysis.eigenvalue_regimes, strict=True)
            ]
    else:
        record["modes"] = None
    if selected is not None:
        record["selected"] = {
            "method": method,
            "params": params,
            "stable_step": selected.stable_step[method],
            "step_kind": selected.step_kind[method],
            "limited_by": selected.limited_by,
        }
    return record


def _mode_table(analysis: Any) -> str:
    rows = [
        (
            str(i),
            format_number(a_x),
            format_number(a_v),
            format_number(omega),
            format_number(zeta),
            Regime(int(regime)).label,
        )
        for i, (a_x, a_v, omega, zeta, regime) in enumerate(
            zip(
                analysis.a_x,
                analysis.a_v,
                analysis.natural_frequency,
                analysis.damping_ratio,
                analysis.regimes,
                strict=True,
            )
        )
    ]
    title = "modes" if analysis.complete else "candidate limiting modes (sparse estimate)"
    return title + "\n" + format_table(("#", "a_x", "a_v", "omega_n", "zeta", "regime"), rows)


def _step_text(step: float) -> str:
    if math.isinf(step):
        return "unconditional"
    if step == 0:
        return "never stable"
    return format_number(step, 6)


def _text_summary(
    scene: Any, analysis: Any, selected: Any, method: str | None, params: dict[str, float]
) -> str:
    terms = ", ".join(f"{printable(t.name)} ({t.type_name})" for t in scene.force_terms) or "none"
    pinned = int(scene.fixed.sum())
    lines = [
        f"scene        {printable(scene.source)}",
        f"particles    {scene.n_particles} in {scene.dimension}-D ({pinned} pinned), "
        f"{analysis.n_free} free coordinates",
        f"forces       {terms}",
    ]
    if analysis.complete:
        kind = {
            True: "modal (classical) damping",
            False: "non-modal damping: quadratic eigenvalues",
        }[bool(analysis.modal)]
        lines.append(f"modes        {analysis.a_x.size}, {kind}")
    else:
        bound = (
            ""
            if analysis.omega_max_bound is None
            else f", Gershgorin bound {format_number(analysis.omega_max_bound)}"
        )
        lines.append(f"modes        sparse {analysis.method} estimate of the extreme modes{bound}")
    lines.append(f"omega_max    {format_number(analysis.omega_max)} rad/s")
    counts = {label: n for label, n in analysis.regime_counts.items() if n}
    regimes = ", ".join(f"{label} {n}" for label, n in counts.items()) or "none"
    lines.append(
        f"regimes      {regimes}" + ("" if analysis.complete else " (candidate modes only)")
    )
    if analysis.ill_posed:
        lines.append(
            f"warning      {analysis.ill_posed} ill-posed (growing) mode(s), e.g. compressed "
            "springs "
            "buckling: no step keeps them bounded; they are left out of the stable steps"
        )
    rows = [
        (
            name,
            _step_text(step),
            analysis.step_kind[name],
            "*" if name == analysis.reference_method else "",
        )
        for name, step in sorted(analysis.stable_step.items(), key=lambda kv: (kv[1], kv[0]))
    ]
    lines.append("")
    lines.append(format_table(("method", "stable step [s]", "kind", "ref"), rows))
    if selected is not None:
        assignments = ", ".join(f"{k}={format_number(v)}" for k, v in params.items())
        lines.append(
            f"\n{method} ({assignments}): stable step {_step_text(selected.stable_step[method])}"
        )
    if analysis.limited_by is not None:
        shares = ", ".join(
            f"{printable(name)} {format_number(share, 3)}"
            for name, share in analysis.force_shares.items()
        )
        lines.append("")
        lines.append(
            f"limited by   {printable(analysis.limited_by)} "
            f"(for {analysis.reference_method or 'the stiffest mode'}; "
            f"shares of the limiting mode: {shares})"
        )
    return "\n".join(lines)
