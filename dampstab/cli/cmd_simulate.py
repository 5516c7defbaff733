"""``dampstab simulate``: step a scene file in time and summarize (or save) the trajectory."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dampstab.cli._common import (
    CLIError,
    dumps,
    finite_float,
    format_float,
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


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="scene file (TOML)")
    p.add_argument("--method", help="integrator (default: the scene's [integrator] method)")
    p.add_argument("--dt", type=finite_float("--dt"), help="time step (default: [integrator] dt)")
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
    import inspect

    if "max_steps" not in inspect.signature(simulate).parameters:
        raise CLIError("--max-steps: this version of dampstab.particles.simulate has no max_steps")
    return {"max_steps": max_steps}


def _summary_record(trajectory: Trajectory, out: Path | None) -> dict[str, Any]:
    return {
        "steps": trajectory.steps,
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
    lines = [
        f"method            {rec['method']}",
        f"dt                {format_float(rec['dt'], 10)}",
        f"steps             {rec['steps']}",
        f"final time        {format_float(rec['final_time'], 10)}",
        f"initial energy    {format_float(rec['initial_energy'], 10)}",
        f"final energy      {format_float(rec['final_energy'], 10)}",
        f"momentum drift    {format_float(rec['momentum_drift'], 3)}",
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
    for option in ("method", "dt", "duration"):
        if getattr(args, option) is None and getattr(settings, option, None) is None:
            raise CLIError(
                f"{args.file}: no {option}: pass --{option} or set [integrator] {option}"
            )

    def bar(step_indices: Any) -> Any:
        return progress(step_indices, total=len(step_indices), desc="simulate", quiet=args.json)

    trajectory = simulate(
        scene,
        args.method,
        args.dt,
        args.duration,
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
