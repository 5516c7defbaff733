"""``dampstab simulate``: step a scene file in time and summarize (or save) the trajectory."""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dampstab._format import format_number
from dampstab.cli._common import (
    CLIError,
    dumps,
    finite_float,
    parse_numeric_assignments,
    print_text,
    progress,
)

if TYPE_CHECKING:
    from dampstab.particles.simulate import Trajectory

NAME = "simulate"
HELP = "simulate a scene file with an integrator; exit 3 if the run diverges"

#: exit status of a run that diverged (the summary is still printed)
EXIT_DIVERGED = 3


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _step_option(text: str) -> float | str:
    if text.strip().lower() == "auto":
        return "auto"
    return finite_float("--dt")(text)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="scene file (TOML)")
    p.add_argument("--method", help="integrator (default: the scene's [integrator] method)")
    p.add_argument(
        "--dt",
        type=_step_option,
        help="time step, or 'auto': safety x the stable step of the current linearization "
        "(default: [integrator] dt)",
    )
    p.add_argument(
        "--safety",
        type=finite_float("--safety"),
        default=None,
        help="with --dt auto: the fraction of the stable step taken, in (0, 1) (default 0.9)",
    )
    p.add_argument(
        "--tol",
        type=finite_float("--tol"),
        help="with --dt auto: local error tolerance (step doubling) that limits the step",
    )
    p.add_argument(
        "--max-dt",
        type=finite_float("--max-dt"),
        help="with --dt auto: the largest step allowed",
    )
    p.add_argument(
        "--duration",
        type=finite_float("--duration"),
        help="simulated time (default: [integrator] duration)",
    )
    p.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="an integrator parameter (repeatable)",
    )
    p.add_argument(
        "--record-every",
        type=_positive_int,
        default=1,
        metavar="N",
        help="keep every N-th state in --out (default 1)",
    )
    p.add_argument(
        "--max-steps",
        type=_positive_int,
        metavar="N",
        help="refuse a run of more than N steps (before it starts); default: the library's",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="write the trajectory: FILE.npz (arrays t (frames,), x and v (frames, n, d), "
        "energy (frames,)), FILE.xdmf (+ FILE.h5) or FILE.pvd (+ FILE/*.vtu) for ParaView",
    )
    p.add_argument("--json", action="store_true", help="machine-readable summary")


def _check_output_path(path: str, scene_file: str) -> Path:
    # Fail before a long run, not after it: only regular files (with an .xdmf its .h5), a
    # known suffix (.npz, .xdmf, .pvd), never the scene itself.
    from dampstab.particles.export import check_trajectory_output

    return check_trajectory_output(path, inputs=[scene_file], what="--out")


def _max_steps_option(simulate: Any, max_steps: int | None) -> dict[str, int]:
    if max_steps is None:
        return {}

    if "max_steps" not in inspect.signature(simulate).parameters:
        raise CLIError("--max-steps: this version of dampstab.particles.simulate has no max_steps")
    return {"max_steps": max_steps}


def _summary_record(trajectory: Trajectory, out: Path | None) -> dict[str, Any]:
    defaults = getattr(trajectory, "defaults", None)
    return {
        "steps": trajectory.steps,
        "dt_min": trajectory.dt_min,
        "dt_max": trajectory.dt_max,
        "adaptive": trajectory.adaptive,
        "rejected_steps": trajectory.rejected_steps,
        "reanalyses": trajectory.reanalyses,
        "defaults": None if defaults is None else dict(defaults),
        "final_energy": trajectory.final_energy,
        "momentum_drift": trajectory.momentum_drift,
        "diverged": trajectory.diverged,
        "method": trajectory.method,
        "dt": trajectory.dt,
        "final_time": trajectory.duration,
        "initial_energy": float(trajectory.energy[0]),
        "message": trajectory.divergence,
        "out": None if out is None else str(out),
    }


def _summary_text(rec: dict[str, Any]) -> str:
    if rec["adaptive"]:
        dt_line = (
            f"dt                auto: {format_number(rec['dt_min'], 6)} to "
            f"{format_number(rec['dt_max'], 6)} ({rec['reanalyses']} analyses, "
            f"{rec['rejected_steps']} rejected steps)"
        )
    else:
        dt_line = f"dt                {format_number(rec['dt'], 10)}"
    lines = []
    if rec["defaults"]:
        chosen = rec["defaults"]
        lines.append(
            f"defaults          no [integrator] table: method {chosen['method']}, dt auto, "
            f"duration {format_number(chosen['duration'], 6)} (10 periods of the slowest mode)"
        )
    lines += [
        f"method            {rec['method']}",
        dt_line,
        f"steps             {rec['steps']}",
        f"final time        {format_number(rec['final_time'], 10)}",
        f"initial energy    {format_number(rec['initial_energy'], 10)}",
        f"final energy      {format_number(rec['final_energy'], 10)}",
        f"momentum drift    {format_number(rec['momentum_drift'], 3)}",
        f"diverged          {'yes' if rec['diverged'] else 'no'}",
    ]
    if rec["message"]:
        lines.append(rec["message"])
    if rec["out"]:
        lines.append(f"trajectory        {rec['out']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from dampstab.particles import load_scene, simulate

    out = None if args.out is None else _check_output_path(args.out, args.file)
    limits = _max_steps_option(simulate, args.max_steps)
    params = parse_numeric_assignments(args.param, "--param")
    scene = load_scene(args.file)
    settings = scene.integrator
    options = ("method", "dt", "duration")
    missing = [
        option
        for option in options
        if getattr(args, option) is None and getattr(settings, option, None) is None
    ]
    if len(missing) < len(options):  # all three missing: simulate's defaults
        for option in missing:
            raise CLIError(
                f"{args.file}: no {option}: pass --{option} or set [integrator] {option}"
            )
    auto = args.dt == "auto" or len(missing) == len(options)
    adaptive: dict[str, Any] = {}
    for option, value in (("safety", args.safety), ("tol", args.tol), ("max_dt", args.max_dt)):
        if value is None:
            continue
        if not auto:
            raise CLIError(f"--{option.replace('_', '-')} applies to --dt auto only")
        adaptive[option] = value

    def bar(step_indices: Any) -> Any:
        total = len(step_indices) if hasattr(step_indices, "__len__") else None
        return progress(step_indices, total=total, desc="simulate", quiet=args.json)

    trajectory = simulate(
        scene,
        args.method,
        args.dt,
        args.duration,
        **adaptive,
        params=params,
        record_every=args.record_every,
        raise_on_divergence=False,
        progress=bar,
        **limits,
    )
    if out is not None:
        # a diverged run still writes its (finite) partial trajectory: it shows the blow-up
        from dampstab.particles.export import write_trajectory

        write_trajectory(out, trajectory, scene)
    rec = _summary_record(trajectory, out)
    if args.json:
        print(dumps(rec))
    else:
        print_text(_summary_text(rec))
    return EXIT_DIVERGED if trajectory.diverged else 0
