"""Adaptive steps: ``dt="auto"`` against a fixed step at the run's smallest stable step.

The scene stiffens: a 1-D SPH line (Tait, γ = 7) thrown inward at about Mach 1
compresses until its highest natural frequency has grown more than 4x, then
rebounds. A fixed step that is stable over the whole run must be the smallest
stable step the run meets, ``min_n L_n``; ``dt="auto"`` follows ``0.9 L_n``
(:func:`dampstab.particles.simulate`). The figure is

* ``steps: fixed at min stable step / auto``: ``ceil(duration / min_n L_n)``
  over the steps auto took (target 1.5), where ``min_n L_n`` is the smallest
  stable step of the scene analysis at the states of the auto run (every step).

Counted steps, not timings: the figure is deterministic. The quick mode uses a
shorter line (same physics).
"""

from __future__ import annotations

import math
import time

import numpy as np

from benchmarks._timing import AreaResult, Figure

NAME = "adaptive"
TITLE = "adaptive steps on a stiffening scene"


def _scene(n: int):
    from dampstab.particles import Scene
    from dampstab.sph import SPHForce

    x = np.arange(n, dtype=float)[:, None]
    x -= x.mean()
    sph = SPHForce(h=1.3, rest_density=1.0, stiffness=1.0)
    return Scene(x, 1.0, [sph], velocities=-math.sqrt(7.0) * x / x.max())


def run(quick: bool) -> AreaResult:
    from dampstab.particles import analyze_scene, simulate

    start = time.perf_counter()
    n, duration = (20, 4.0) if quick else (80, 20.0)
    scene = _scene(n)
    auto = simulate(scene, "symplectic_euler", dt="auto", duration=duration)
    limits = [
        analyze_scene(scene, x, v, methods=["symplectic_euler"]).stable_step["symplectic_euler"]
        for x, v in zip(auto.x, auto.v, strict=True)
    ]
    smallest = min(limits)
    fixed_steps = math.ceil(duration / smallest)
    omega_growth = limits[0] / smallest
    figure = Figure(
        name="steps: fixed at min stable step / auto",
        value=fixed_steps / auto.steps,
        target=1.5,
        note=(
            f"{fixed_steps} fixed steps of {smallest:.4g} vs {auto.steps} auto steps "
            f"({auto.reanalyses} analyses); the stable step shrank {omega_growth:.3g}x"
        ),
    )
    return AreaResult(
        area=NAME,
        status="ok",
        parameters={
            "particles": n,
            "duration": duration,
            "method": "symplectic_euler",
            "safety": 0.9,
            "auto_steps": auto.steps,
            "fixed_steps": fixed_steps,
            "stable_step_shrink": omega_growth,
        },
        figures=(figure,),
        duration_s=time.perf_counter() - start,
    )
