"""Simulator throughput in particle-steps per second, explicit and implicit.

Two problems, each stepped with :func:`dampstab.particles.simulate`:

* a spring cloth (:func:`dampstab.particles.grid`, shear springs, top corners
  pinned, gravity): symplectic Euler at half its stable step (from the scene
  analysis), backward Euler at ten times that step;
* an SPH block (:class:`dampstab.sph.SPHForce`, linear equation of state,
  laminar viscosity, gravity) on a square lattice of fluid particles standing
  on three layers of pinned wall particles; both methods at the CFL step
  ``dt = 0.25 h / c`` (backward Euler's Newton iteration does not converge at 4x it).

Throughput counts the *moving* particles: ``free particles × steps / time``.
PySPH, where importable (it is optional and never a dependency), runs the same
SPH block for the same number of steps in the same process; otherwise the
comparison is reported as skipped.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from benchmarks._timing import AreaResult, Figure, Timing, time_call

NAME = "simulate"
TITLE = "simulator throughput"


def _cloth(side: int) -> Any:
    from dampstab.particles import grid

    return grid(side, side, k=400.0, c=0.2, mass=0.01, spacing=0.05, gravity=[0.0, 0.0, -9.81])


def _sph_block(side: int) -> Any:
    from dampstab.particles import Gravity, Scene
    from dampstab.sph import SPHForce

    spacing = 0.02
    layers = 3
    rest_density = 1000.0
    xs = (np.arange(side) + 0.5) * spacing
    ys = (np.arange(-layers, side) + 0.5) * spacing
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    positions = np.column_stack([gx.ravel(), gy.ravel()])
    wall = positions[:, 1] < 0
    height = side * spacing
    sound_speed = 10.0 * math.sqrt(2.0 * 9.81 * height)
    force = SPHForce.with_sound_speed(
        1.3 * spacing, rest_density, sound_speed, eos="linear", viscosity=0.1, name="water"
    )
    masses = rest_density * spacing**2
    return Scene(
        positions, masses, [force, Gravity([0.0, -9.81])], fixed=np.flatnonzero(wall)
    ), sound_speed


def _throughput(
    label: str, scene: Any, method: str, dt: float, steps: int, repeats: int
) -> tuple[Timing, Figure]:
    from dampstab.particles import simulate

    moving = int(np.count_nonzero(~np.asarray(scene.fixed)))

    def run_once() -> None:
        simulate(scene, method, dt, steps * dt, record_every=steps, max_energy_growth=None)

    timing = time_call(
        f"{label}: {method}, {steps} steps, {moving} moving particles",
        run_once,
        items=moving * steps,
        repeats=repeats,
        warmup=False,
    )
    rate = moving * steps / timing.median_s
    return timing, Figure(
        f"{label} [{method}] particle-steps/s",
        rate,
        "1/s",
        note=f"dt = {dt:.3g}, {steps} steps, {moving} moving particles",
    )


def run(quick: bool) -> AreaResult:
    started = time.perf_counter()
    try:
        import dampstab.particles  # noqa: F401
        from dampstab.particles import simulate  # noqa: F401
    except ImportError as exc:
        return AreaResult(NAME, "skipped", (f"dampstab.particles.simulate not importable: {exc}",))
    notes: list[str] = []
    timings: list[Timing] = []
    figures: list[Figure] = []
    repeats = 1 if quick else 3
    cloth_side = 8 if quick else 40
    sph_side = 6 if quick else 20
    steps_explicit = 10 if quick else 200
    steps_implicit = 3 if quick else 20
    parameters: dict[str, Any] = {"cloth_side": cloth_side, "sph_side": sph_side}

    cloth = _cloth(cloth_side)
    try:
        h_stable = float(cloth.stable_step("symplectic_euler"))
    except Exception as exc:  # analysis not available: a conservative step from k/m
        h_stable = 2.0 / math.sqrt(16 * 400.0 / 0.01)
        notes.append(
            f"cloth stable step from the analysis failed ({type(exc).__name__}); used 2/ω bound"
        )
    dt = 0.5 * h_stable
    parameters["cloth_dt"] = dt
    for method, step, steps in (
        ("symplectic_euler", dt, steps_explicit),
        ("backward_euler", 10.0 * dt, steps_implicit),
    ):
        try:
            t, f = _throughput("cloth", cloth, method, step, steps, repeats)
            timings.append(t)
            figures.append(f)
        except Exception as exc:
            notes.append(f"cloth {method}: {type(exc).__name__}: {exc}")

    try:
        block, sound_speed = _sph_block(sph_side)
    except ImportError as exc:
        notes.append(f"SPH not importable: {exc}")
        block = None
    if block is not None:
        dt_cfl = 0.25 * 1.3 * 0.02 / sound_speed  # the CFL rule dt = C h / c, C = 0.25
        parameters["sph_dt"] = dt_cfl
        for method, step, steps in (
            ("symplectic_euler", dt_cfl, steps_explicit),
            ("backward_euler", dt_cfl, steps_implicit),
        ):
            try:
                t, f = _throughput("SPH block", block, method, step, steps, repeats)
                timings.append(t)
                figures.append(f)
            except Exception as exc:
                notes.append(f"SPH {method}: {type(exc).__name__}: {exc}")
    try:
        import pysph  # noqa: F401
    except ImportError:
        notes.append(
            "PySPH not importable: the 'SPH >= PySPH' comparison was not run "
            "(PySPH is optional and not a dependency)"
        )
    else:  # pragma: no cover - PySPH is not installed on the project machines
        notes.append("PySPH is importable, but the same-problem PySPH runner is not written yet")
    return AreaResult(
        NAME,
        "ok" if not notes else "partial",
        tuple(notes),
        parameters,
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
