"""Explicit stepping of a cloth against the plain numpy loop a user would write instead.

The scene is a ``side × side`` cloth (:func:`dampstab.particles.grid`: structural and shear
springs, two pinned corners) under gravity with drag, stepped by symplectic Euler at a third
of its stable step. The baseline is the 25-line numpy loop of the same forces (below,
:func:`numpy_loop`): gather the spring ends, the lengths, the tensions, two ``bincount``
scatters per component, then ``v += h a``, ``x += h v``. ``dampstab.simulate`` does the same
work plus what a user gets from it: the divergence checks at every step, the energy at its
frames and every ``ENERGY_EVERY`` steps, the recorded trajectory. The figure

* ``explicit cloth: numpy loop / simulate`` -- the loop's time over ``simulate``'s for the
  same steps (target 1.5; interleaved repeats), with the final positions checked equal to
  1e-9 relative.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks._timing import AreaResult, compare

NAME = "explicit"
TITLE = "explicit cloth stepping against a plain numpy loop"


def _scene(side: int) -> Any:
    from dampstab.particles import grid

    return grid(side, side, k=100.0, c=0.0, drag=0.1, gravity=[0.0, 0.0, -9.81], dimension=3)


def numpy_loop(scene: Any, h: float, steps: int) -> np.ndarray:
    """The user's loop: springs, gravity and drag, symplectic Euler, pinned particles held."""
    from dampstab.particles import LinearDrag, Springs

    springs = next(f for f in scene.force_terms if isinstance(f, Springs))
    drag = next(f for f in scene.force_terms if isinstance(f, LinearDrag))
    x, v = scene.positions.copy(), scene.velocities.copy()
    n = x.shape[0]
    m = scene.masses[:, None]
    i, j = springs.pairs[:, 0], springs.pairs[:, 1]
    k, rest = springs.k, springs.rest_length
    c = np.broadcast_to(np.asarray(drag.k, dtype=float), (n,))[:, None]
    g = np.array([0.0, 0.0, -9.81])
    pinned = np.ones(n, dtype=bool)
    pinned[scene.free_dofs // 3] = False
    for _ in range(steps):
        d = x[j] - x[i]
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        f = (k * (length - rest) / length)[:, None] * d
        force = np.empty_like(x)
        for a in range(3):
            force[:, a] = np.bincount(i, f[:, a], n) - np.bincount(j, f[:, a], n)
        acceleration = (force - c * v) / m + g
        acceleration[pinned] = 0.0
        v += h * acceleration
        x += h * v
    return x


def run(quick: bool) -> AreaResult:
    from dampstab.particles import simulate

    start = time.perf_counter()
    side, steps, repeats = (20, 50, 3) if quick else (80, 200, 5)
    scene = _scene(side)
    h = scene.stable_step("symplectic_euler") / 3.0
    ours = simulate(scene, "symplectic_euler", dt=h, duration=h * steps, record_every=10**9)
    theirs = numpy_loop(scene, h, steps)
    scale = float(np.max(np.abs(theirs)))
    difference = float(np.max(np.abs(ours.x[-1] - theirs))) / scale
    t_ours, t_loop, figure = compare(
        (
            "dampstab.simulate (symplectic Euler)",
            lambda: simulate(
                scene, "symplectic_euler", dt=h, duration=h * steps, record_every=10**9
            ),
            steps,
        ),
        ("numpy loop", lambda: numpy_loop(scene, h, steps), steps),
        repeats=repeats,
        figure="explicit cloth: numpy loop / simulate",
        target=1.5,
        note=f"{side}x{side} cloth, {steps} steps; final positions differ by {difference:.2g}",
    )
    notes = [] if difference <= 1e-9 else [f"the final positions differ by {difference:.3g}"]
    return AreaResult(
        area=NAME,
        status="ok",
        notes=tuple(notes),
        parameters={"side": side, "steps": steps, "dt": h, "position_difference": difference},
        timings=(t_ours, t_loop),
        figures=(figure,),
        duration_s=time.perf_counter() - start,
    )
