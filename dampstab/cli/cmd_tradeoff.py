"""``dampstab tradeoff``: predicted against measured error and cost, and a recommended step."""

from __future__ import annotations

import argparse
from typing import Any

from dampstab._format import format_number
from dampstab.cli._common import (
    CLIError,
    finite_float,
    format_table,
    parse_finite,
    print_json,
    print_text,
    progress,
    split_list,
)

NAME = "tradeoff"
HELP = "work-precision sweep of a linear system or a scene: error against cost, and the best step"

#: The keys of each candidate in ``--json`` (the issue's contract first).
JSON_CANDIDATE_KEYS = (
    "method",
    "dt",
    "predicted_error",
    "measured_error",
    "verified",
    "status",
    "work_per_simulated_second",
    "counts",
    "seconds_per_simulated_second",
    "force_evaluations",
    "linear_solves",
    "steps",
    "stable",
    "max_stable_step",
    "params",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("the system (a scene file, or a linear system)")
    src.add_argument("file", nargs="?", metavar="FILE", help="scene file (TOML)")
    src.add_argument("--ax", type=finite_float("--ax"), help="a_x of x'' = a_x x + a_v v")
    src.add_argument("--av", type=finite_float("--av"), help="a_v of x'' = a_x x + a_v v")
    src.add_argument("--x0", type=finite_float("--x0"), help="initial position (default 1)")
    src.add_argument("--v0", type=finite_float("--v0"), help="initial velocity (default 0)")
    p.add_argument(
        "--tol",
        type=finite_float("--tol"),
        default=None,
        help="error tolerance (> 0): max |x - x_ref| / max |x_ref - x_eq|; "
        "omit it for the fastest stable choice",
    )
    p.add_argument("--duration", type=finite_float("--duration"), help="simulated time T (> 0)")
    p.add_argument("--methods", metavar="A,B", help="comma-separated integrators (default: all)")
    p.add_argument(
        "--steps", metavar="H1,H2", help="comma-separated step sizes (default: automatic range)"
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed runs per verified candidate (median wall time, reported only; default 1)",
    )
    p.add_argument(
        "--max-steps",
        dest="max_steps",
        type=int,
        default=None,
        help="most steps of a candidate (default 16384)",
    )
    p.add_argument(
        "--verify",
        choices=("auto", "all", "neighbours"),
        default="auto",
        help="run every candidate, or only the recommendation and its neighbours "
        "(auto: all for a linear system or given --steps, neighbours for a scene)",
    )
    p.add_argument(
        "--max-runs",
        dest="max_runs",
        type=int,
        default=None,
        metavar="N",
        help="most verification runs; the candidates not run are listed (default: no limit)",
    )
    p.add_argument(
        "--time-budget",
        dest="time_budget",
        type=finite_float("--time-budget"),
        default=None,
        metavar="SECONDS",
        help="wall-time limit of the verification runs; the candidates not run are listed "
        "(default: none; the one option whose answer depends on the machine)",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")


def _system(args: argparse.Namespace) -> Any:
    linear = args.ax is not None or args.av is not None
    if args.file is not None and linear:
        raise CLIError("give a scene FILE or --ax/--av, not both")
    if args.file is None and not linear:
        raise CLIError("no system given: use a scene FILE or --ax A --av B")
    if linear:
        if args.ax is None or args.av is None:
            raise CLIError("--ax and --av must be given together")
        return (args.ax, args.av)
    if args.x0 is not None or args.v0 is not None:
        raise CLIError("--x0 and --v0 go with --ax/--av (a scene has its own initial state)")
    return args.file


def _candidate_record(candidate: Any) -> dict[str, Any]:
    record = candidate.as_dict()
    out = {key: record[key] for key in JSON_CANDIDATE_KEYS}
    if not candidate.verified:
        out["measured_error"] = None
        out["seconds_per_simulated_second"] = None
    return out


def result_record(result: Any) -> dict[str, Any]:
    """The ``--json`` document of a :class:`~dampstab.workprecision.TradeoffResult`."""
    by_cost = sorted(result.candidates, key=_cost_key)
    recommended = None
    if result.recommended is not None:
        recommended = _candidate_record(result.recommended)
        recommended["margin"] = result.margin
    return {
        "kind": result.kind,
        "system": None
        if result.system is None
        else {"a_x": result.system.a_x, "a_v": result.system.a_v, "x0": result.x0, "v0": result.v0},
        "duration": result.duration,
        "tol": result.tol,
        "candidates": [_candidate_record(c) for c in by_cost],
        "recommended": recommended,
        "reason": result.reason,
        "pareto": [{"method": c.method, "dt": c.dt} for c in result.pareto],
        "reference": result.reference,
        "reference_error": result.reference_error,
        "prediction": result.prediction,
        "work_model": dict(result.work_model),
        "not_run": [{"method": c.method, "dt": c.dt, "status": c.status} for c in result.not_run],
        "notes": list(result.notes),
    }


def _cost_key(candidate: Any) -> tuple[float, float, str]:
    return (candidate.work_per_simulated_second, -candidate.dt, candidate.method)


def _table(result: Any) -> str:
    headers = [
        "method",
        "dt",
        "steps",
        "predicted",
        "measured",
        "work/sim-s",
        "s/sim-s",
        "stable",
        "status",
    ]
    if result.tol is not None:
        headers.append("meets tol")
    rows = []
    for c in sorted(result.candidates, key=_cost_key):
        ran = c.verified and c.status == "ok"
        row = [
            c.method,
            format_number(c.dt, 4),
            c.steps,
            format_number(c.predicted_error, 3),
            format_number(c.measured_error, 3) if ran else "-",
            format_number(c.work_per_simulated_second, 3),
            format_number(c.seconds_per_simulated_second, 3) if c.verified else "-",
            "yes" if c.stable else "NO",
            c.status,
        ]
        if result.tol is not None:
            row.append("yes" if c.stable and ran and c.measured_error <= result.tol else "-")
        rows.append(row)
    return format_table(headers, rows)


def _summary(result: Any) -> str:
    lines = [_table(result), ""]
    if result.kind == "scene":
        estimate = format_number(result.reference_error, 3)
        lines.append(f"reference: {result.reference} (estimated error {estimate})")
    rec = result.recommended
    if rec is None:
        lines.append(f"recommended: none -- {result.reason}")
    else:
        head = (
            f"recommended: {rec.method} at dt = {format_number(rec.dt, 6)} "
            f"({rec.steps} steps over T = {format_number(result.duration, 6)})"
        )
        lines.append(head)
        detail = (
            f"  measured error {format_number(rec.measured_error, 3)}, predicted "
            f"{format_number(rec.predicted_error, 3)}, work "
            f"{format_number(rec.work_per_simulated_second, 4)} per simulated second "
            f"(wall time {format_number(rec.seconds_per_simulated_second, 3)} s, reported only)"
        )
        if result.margin is not None:
            detail += f", margin {format_number(result.margin, 3)}x below tol"
        lines.append(detail)
        lines.append(f"  {result.reason}")
    lines.extend(f"note: {note}" for note in result.notes)
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    # the trade-off machinery (a tenth of ``dampstab --help``'s imports) loads when it runs
    from dampstab.workprecision import (
        DEFAULT_MAX_STEPS,
        DEFAULT_REPEATS,
        MAX_REPEATS,
        STEP_COUNT_LIMIT,
        tradeoff,
    )

    system = _system(args)
    if args.tol is not None and args.tol <= 0:
        raise CLIError(f"--tol must be > 0, got {args.tol:g}")
    methods = split_list(args.methods) if args.methods is not None else None
    steps = None
    if args.steps is not None:
        steps = [parse_finite(s, "--steps") for s in split_list(args.steps) or ()]
    repeats = DEFAULT_REPEATS if args.repeats is None else args.repeats
    if not 1 <= repeats <= MAX_REPEATS:
        raise CLIError(f"--repeats must be from 1 to {MAX_REPEATS}, got {repeats}")
    max_steps = DEFAULT_MAX_STEPS if args.max_steps is None else args.max_steps
    if not 1 <= max_steps <= STEP_COUNT_LIMIT:
        raise CLIError(f"--max-steps must be from 1 to {STEP_COUNT_LIMIT:g}, got {max_steps}")
    if args.max_runs is not None and args.max_runs < 1:
        raise CLIError(f"--max-runs must be >= 1, got {args.max_runs}")
    if args.time_budget is not None and args.time_budget <= 0:
        raise CLIError(f"--time-budget must be > 0, got {args.time_budget:g}")

    def bar(tasks: Any) -> Any:
        return progress(tasks, total=len(tasks), desc="tradeoff", quiet=args.json)

    try:
        result = tradeoff(
            system,
            methods=methods,
            steps=steps,
            duration=args.duration,
            x0=args.x0,
            v0=args.v0,
            tol=args.tol,
            repeats=repeats,
            max_steps=max_steps,
            verify=args.verify,
            max_runs=args.max_runs,
            time_budget=args.time_budget,
            progress=bar,
        )
    except ValueError as exc:
        # the library's messages name its arguments; say which option that is
        raise CLIError(_as_options(str(exc))) from None
    if args.json:
        print_json(result_record(result))
    else:
        print_text(_summary(result))
    return 0


def _as_options(message: str) -> str:
    for name in ("max_steps", "max_runs", "max_reference_steps", "time_budget"):
        message = message.replace(name, "--" + name.replace("_", "-"))
    if message.startswith("steps:"):
        message = "--steps:" + message[len("steps:") :]
    return message
