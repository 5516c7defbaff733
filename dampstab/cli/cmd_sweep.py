"""``dampstab sweep``: a scene's stable steps, regimes and recommended method over a grid.

Each ``--vary PATH=VALUES`` names a parameter (``springs.k``: key ``k`` of the force
named ``springs`` or of the only force of that type; ``particles.mass``) and its
values, either ``start:stop:count[:log|lin]`` (``count`` points, evenly or
geometrically spaced, both ends included) or a comma list (``0,0.5,1``). The grid
is every combination (``--zip``: the values in step). The points run on every core
of this machine through Dask, or on a Dask cluster (``--scheduler tcp://HOST:PORT``),
and the table of :func:`dampstab.sweep.sweep` is written to ``--out`` (``.parquet``
or ``.csv``), atomically.

Ctrl-C writes the rows finished so far (in grid order), then exits with status 130.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from typing import Any

import numpy as np

from dampstab import _io
from dampstab.cli._common import (
    CLIError,
    add_method_options,
    dumps,
    finite_float,
    methods_from_args,
    parse_finite,
    print_text,
    printable,
)
from dampstab.integrators import METHODS

NAME = "sweep"
HELP = "analyze a scene over a grid of parameters (stable steps, regimes, method) with Dask"

#: exit status after an interrupt (as :data:`dampstab.cli.EXIT_INTERRUPTED`)
EXIT_INTERRUPTED = 130

_SPACINGS = ("lin", "log")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="scene file (TOML)")
    p.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="PATH=VALUES",
        help="a parameter and its values, repeatable: springs.k=1e2:1e4:20:log "
        "(start:stop:count[:log|lin]) or drag.k=0,0.5,1; PATH is FORCE.KEY (a force's name "
        "or type) or particles.mass",
    )
    add_method_options(p, help_default="default: every registered method")
    p.add_argument(
        "--tol",
        type=finite_float("--tol"),
        help="also run dampstab.tradeoff at every point with this tolerance: the "
        "recommended method and dt columns (it simulates: slow)",
    )
    p.add_argument(
        "--zip",
        action="store_true",
        help="take the values in step (equal counts), not every combination",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a Dask scheduler address (tcp://HOST:PORT) to run on its cluster; or a local "
        "scheduler: threads (default), processes, synchronous",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE",
        help="results table: FILE.parquet (or .pq) or FILE.csv, one row per point",
    )
    p.add_argument("--json", action="store_true", help="machine-readable summary, no progress bar")


def parse_values(text: str, option: str) -> list[float]:
    """``start:stop:count[:log|lin]`` or ``a,b,c`` as a list of floats.

    Examples
    --------
    >>> parse_values("1:100:3:log", "--vary k")
    [1.0, 10.0, 100.0]
    >>> parse_values("0,0.5", "--vary k")
    [0.0, 0.5]
    """
    from dampstab.sweep import MAX_POINTS

    text = text.strip()
    if ":" not in text:
        items = [t.strip() for t in text.split(",")]
        if not text or any(not t for t in items):
            raise CLIError(
                f"{option}: expected start:stop:count[:log|lin] or a comma list, got {text!r}"
            )
        return [parse_finite(t, option) for t in items]
    parts = [t.strip() for t in text.split(":")]
    if len(parts) not in (3, 4):
        raise CLIError(f"{option}: expected start:stop:count[:log|lin], got {text!r}")
    start = parse_finite(parts[0], f"{option} start")
    stop = parse_finite(parts[1], f"{option} stop")
    try:
        count = int(parts[2])
    except ValueError:
        raise CLIError(f"{option}: count must be an integer >= 1, got {parts[2]!r}") from None
    if not 1 <= count <= MAX_POINTS:
        raise CLIError(f"{option}: count must be in 1..{MAX_POINTS}, got {count}")
    spacing = parts[3].lower() if len(parts) == 4 else "lin"
    if spacing not in _SPACINGS:
        raise CLIError(f"{option}: spacing must be log or lin, got {parts[3]!r}")
    if spacing == "log":
        if not (start > 0 and stop > 0):
            raise CLIError(f"{option}: log spacing needs start and stop > 0, got {text!r}")
        values = np.geomspace(start, stop, count)
    else:
        values = np.linspace(start, stop, count)
    if not np.all(np.isfinite(values)):  # e.g. linspace(-1e308, 1e308): a step beyond the range
        raise CLIError(f"{option}: the values overflow the float range: {text!r}")
    return [float(v) for v in values]


def _vary(items: list[str]) -> dict[str, list[float]]:
    vary: dict[str, list[float]] = {}
    for item in items:
        path, sep, values = item.partition("=")
        path = path.strip()
        if not sep or not path or not values.strip():
            raise CLIError(f"--vary expects PATH=VALUES, got {item!r}")
        if path in vary:
            raise CLIError(f"--vary {path} given twice")
        vary[path] = parse_values(values, f"--vary {path}")
    return vary


def _bar(total: int, quiet: bool) -> Any:
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="sweep", unit="point", leave=False, file=sys.stderr)


def _connect(address: str) -> Any:
    try:
        from distributed import Client
    except ImportError as exc:
        raise CLIError(f"--scheduler {address}: needs the sweep extra ({exc})") from None
    try:
        # the connect timeout is Dask's (distributed.comm.timeouts.connect, e.g. the
        # environment variable DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=10s)
        return Client(address)
    except (OSError, TimeoutError, ValueError) as exc:
        raise CLIError(f"--scheduler {address}: cannot connect ({_first_line(exc)})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _say(message: str) -> None:
    with _io.deferred_interrupts():
        try:
            print(printable(f"dampstab sweep: {message}"), file=sys.stderr)
        except (OSError, ValueError):  # stderr closed
            pass


def _write_partial(exc: Any, out: Any) -> int:
    """After an interrupt: keep the finished rows (atomically), say so in one line, 130."""
    from dampstab.sweep import write_results

    done = len(exc.results)
    if done:
        # the interrupt is handled here, by this write: atomic_write must not refuse it
        # as one that a library swallowed
        _io.received_signals.clear()
        write_results(exc.results, out)
        _say(f"interrupted: wrote the {done} finished of {exc.total} points to {out}")
    else:
        _say(f"interrupted before any of the {exc.total} points finished; {out} not written")
    _io.received_signals.clear()
    return EXIT_INTERRUPTED


def run(args: argparse.Namespace) -> int:
    # the extra is looked for, not imported (0.8 s): a bad argument is refused at once
    missing = [name for name in ("dask", "pandas") if importlib.util.find_spec(name) is None]
    if missing:
        raise CLIError(
            f"needs the optional sweep extra: pip install 'dampstab[sweep]' "
            f"(no module named {missing[0]!r})"
        )
    from dampstab.particles import load_scene
    from dampstab.sweep import (
        LOCAL_SCHEDULERS,
        SweepInterrupted,
        results_format,
        sweep,
        sweep_grid,
        write_results,
    )

    results_format(args.out)
    out = _io.check_output_file(args.out, inputs=[args.file], what="--out")
    vary = _vary(args.vary)
    methods = methods_from_args(args)
    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise CLIError(f"--tol must be > 0, got {args.tol:g}")
    scene = load_scene(args.file)
    _, points = sweep_grid(scene, vary, zip=args.zip)  # bad paths and values: before any work
    scheduler = args.scheduler
    client = None
    local = None
    if scheduler is not None:
        if "://" in scheduler:
            client = _connect(scheduler)
        elif scheduler in LOCAL_SCHEDULERS:
            local = scheduler
        else:
            raise CLIError(
                f"--scheduler must be an address tcp://HOST:PORT or one of "
                f"{', '.join(LOCAL_SCHEDULERS)}, got {scheduler!r}"
            )
    bar = _bar(len(points), args.json)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        frame = sweep(
            scene,
            vary,
            methods=methods,
            tol=args.tol,
            zip=args.zip,
            client=client,
            scheduler=local,
            progress=progress,
        )
    except SweepInterrupted as exc:
        if bar is not None:
            bar.close()
        return _write_partial(exc, out)
    finally:
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
    write_results(frame, out)
    errors = int(frame["error"].notna().sum())
    record = {
        "file": args.file,
        "points": len(frame),
        "errors": errors,
        "parameters": {path: values for path, values in vary.items()},
        "zip": bool(args.zip),
        "methods": list(methods or METHODS),
        "scheduler": scheduler or "threads",
        "out": str(out),
        "columns": list(frame.columns),
    }
    if args.json:
        print(dumps(record))
        return 0
    grid = " x ".join(f"{path} ({len(values)})" for path, values in vary.items())
    lines = [f"swept {len(frame)} points of {args.file}: {grid}" + (" (zip)" if args.zip else "")]
    if errors:
        first = frame.loc[frame["error"].notna(), "error"].iloc[0]
        lines.append(f"{errors} points failed (error column), e.g. {first}")
    lines.append(f"wrote {out}")
    print_text("\n".join(lines))
    return 0
