"""Reaching PySPH from a benchmark: the interpreter named by ``DAMPSTAB_PYSPH_PYTHON`` and one
run of a PySPH-side script in it (PySPH's numpy and Cython need not match dampstab's).

Shared by the SPH block of :mod:`benchmarks.bench_simulate` and the column collapse of
:mod:`benchmarks.bench_adaptive`.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

#: names an interpreter with PySPH installed (e.g. /tmp/pysph-venv/bin/python)
PYSPH_PYTHON_VARIABLE = "DAMPSTAB_PYSPH_PYTHON"
#: a PySPH subprocess that takes longer than this has hung (its first run compiles ~30 s)
PYSPH_TIMEOUT_S = 900.0


def interpreter(comparison: str) -> tuple[str | None, str]:
    """``(path, "")`` of the interpreter ``DAMPSTAB_PYSPH_PYTHON`` names, or ``(None, why not)``.

    ``comparison`` names what is then not run, for the message.
    """
    path = os.environ.get(PYSPH_PYTHON_VARIABLE, "").strip()
    if not path:
        return None, (
            f"PySPH not importable and {PYSPH_PYTHON_VARIABLE} not set: {comparison} was not "
            "run (PySPH is optional and not a dependency)"
        )
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        return None, (
            f"{PYSPH_PYTHON_VARIABLE}={path!r} is not an executable file: {comparison} was not run"
        )
    return path, ""


def run_script(python: str, script: Path, arguments: list[str]) -> dict[str, Any]:
    """Run ``python script ... --json`` (one OpenMP thread unless set) and return the JSON
    object its last line of stdout prints; RuntimeError with the tail of stderr otherwise."""
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    proc = subprocess.run(
        [python, str(script), *arguments, "--json"],
        capture_output=True,
        text=True,
        timeout=PYSPH_TIMEOUT_S,
        env=env,
    )
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        tail = " | ".join(proc.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"{python} {script.name} exited {proc.returncode}: {tail}")
    result: dict[str, Any] = json.loads(lines[-1])
    return result
