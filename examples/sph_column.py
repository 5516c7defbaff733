"""A column of water at rest settling under gravity, simulated with weakly compressible SPH.

Run:  python examples/sph_column.py            (2-D column, a few seconds)
      python examples/sph_column.py --dim 1    (1-D column, ~1 s)
      python examples/sph_column.py --dim 1 --write-scene examples/sph_column.toml

Steps:
1. the hydrostatic density profile of the linear equation of state p = c²(ρ − ρ0),
   ρ(y) = ρ0 exp(g (H − y)/c²) (p = 0 at the free surface y = H);
2. particles on a lattice (fluid plus three layers of pinned wall particles), their masses from
   ``dampstab.sph.fit_masses`` so that the SPH summation density equals the profile at every
   particle — the boundary deficiency at the free surface and the walls is fitted away;
3. the stable step from the scene's Jacobians (``dampstab.sph.cfl_comparison``, i.e. the
   scene analysis and ``dampstab.accuracy.max_stable_step``), compared with the CFL rule
   dt = C h/c;
4. a short simulation with ``dampstab.particles.simulate`` at a fraction of that step; the
   settling shows as a small, viscously damped motion; throughput in particle-steps/s;
5. a run 25 % above the predicted step, which blows up: the linear limit is sharp.

"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from dampstab.particles import Gravity, Scene, simulate
from dampstab.sph import SPHForce, cfl_comparison, density, fit_masses
from dampstab.sph.cfl import REFERENCE_COURANT_NUMBERS

GRAVITY = 9.81
REST_DENSITY = 1000.0
WALL_LAYERS = 3  # the support 2h = 2.6 Δx needs three layers of wall particles


@dataclass(frozen=True)
class Column:
    scene: Scene
    force: SPHForce
    fluid: np.ndarray  # boolean mask of the fluid particles
    height: float
    spacing: float
    fit_message: str
    fit_residual: float


def hydrostatic_density(y: np.ndarray, height: float, sound_speed: float) -> np.ndarray:
    """ρ(y) = ρ0 exp(g (H − y)/c²): dp/dy = −ρ g with p = c²(ρ − ρ0) and p(H) = 0."""
    return REST_DENSITY * np.exp(GRAVITY * (height - y) / sound_speed**2)


def build_column(dim: int = 2, width: int = 12, rows: int = 30, spacing: float = 0.02) -> Column:
    """Fluid lattice (width × rows, or rows in 1-D) in a tank of pinned wall particles."""
    height = rows * spacing
    # WCSPH practice: c ≈ 10 × the largest flow speed sqrt(2 g H), so |ρ/ρ0 − 1| stays ~1 %
    sound_speed = 10.0 * math.sqrt(2.0 * GRAVITY * height)
    h = 1.3 * spacing
    ys = (np.arange(-WALL_LAYERS, rows) + 0.5) * spacing
    if dim == 1:
        positions = ys[:, None]
        fluid = ys > 0
    else:
        xs = (np.arange(-WALL_LAYERS, width + WALL_LAYERS) + 0.5) * spacing
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        positions = np.column_stack([gx.ravel(), gy.ravel()])
        fluid = (positions[:, 1] > 0) & (positions[:, 0] > 0) & (positions[:, 0] < width * spacing)
    fit = fit_masses(positions, lambda p: hydrostatic_density(p[:, -1], height, sound_speed), h)
    force = SPHForce.with_sound_speed(
        h, REST_DENSITY, sound_speed, eos="linear", viscosity=0.1, name="water"
    )
    g = np.zeros(dim)
    g[-1] = -GRAVITY
    scene = Scene(positions, fit.masses, [force, Gravity(g)], fixed=~fluid)
    return Column(scene, force, fluid, height, spacing, fit.message, fit.relative_residual)


def stable_step(column: Column, method: str) -> tuple[float, str]:
    """Stable step from the Jacobians (the whole linearized system), and a line comparing
    it with dt = C h/c."""
    result = cfl_comparison(column.scene, method)
    line = (
        f"stable step {result.stable_step:.4g} s ({result.step_kind}) = "
        f"{result.courant_number:.3f} h/c (scene analysis), limited by {result.limited_by!r}; "
        f"undamped central-difference limit 2/ω_max = {result.acoustic_courant_number:.3f} h/c"
    )
    return result.stable_step, line


def run(
    column: Column, method: str, dt: float, duration: float
) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Simulate; return (final positions, max speed per recorded frame, steps, wall seconds)."""
    start = time.perf_counter()
    trajectory = simulate(
        column.scene, method, dt=dt, duration=duration, record_every=10, raise_on_divergence=False
    )
    elapsed = time.perf_counter() - start
    speeds = np.linalg.norm(trajectory.v, axis=-1).max(axis=1)
    if trajectory.diverged:
        speeds = np.append(speeds, np.inf)
    return trajectory.x[-1], speeds, trajectory.steps, elapsed


def write_scene(column: Column, path: str, method: str, dt: float, duration: float) -> None:
    """Write the 1-D column as a scene file (positions and fitted masses listed)."""
    from dampstab._io import atomic_write_text

    scene, force = column.scene, column.force
    if scene.dimension != 1:
        raise SystemExit(
            "--write-scene needs --dim 1 (a 2-D tank would list hundreds of particles)"
        )
    positions = ", ".join(f"{y:.6g}" for y in scene.positions[:, 0])
    masses = ", ".join(f"{m:.17g}" for m in scene.masses)
    fixed = ", ".join(str(i) for i in np.flatnonzero(scene.fixed))
    text = f"""# A 1-D water column at rest on a floor of pinned particles, generated by
#   python examples/sph_column.py --dim 1 --write-scene {path}
# Masses fitted (dampstab.sph.fit_masses) to the hydrostatic profile rho0 exp(g (H - y)/c^2).
dimension = 1

[particles]
positions = [{positions}]
mass = [{masses}]
fixed = [{fixed}]

[[forces]]
type = "sph"
name = "water"
h = {force.h!r}
kernel = "{force.kernel}"
rest_density = {force.rest_density!r}
sound_speed = {force.sound_speed!r}
eos = "linear"
viscosity = {force.viscosity!r}

[[forces]]
type = "gravity"
g = -9.81

[integrator]
method = "{method}"
dt = {dt:.6g}
duration = {duration!r}
"""
    atomic_write_text(path, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dim", type=int, choices=(1, 2), default=2)
    parser.add_argument("--method", default="symplectic_euler")
    parser.add_argument("--duration", type=float, default=0.5, help="simulated seconds")
    parser.add_argument("--safety", type=float, default=0.8, help="dt = safety × stable step")
    parser.add_argument("--write-scene", metavar="PATH", help="write the 1-D column as TOML")
    args = parser.parse_args(argv)

    column = build_column(args.dim, rows=60 if args.dim == 1 else 30)
    scene = column.scene
    n_fluid = int(column.fluid.sum())
    print(
        f"{args.dim}-D column: {n_fluid} fluid + {scene.n_particles - n_fluid} wall particles, "
        f"H = {column.height:.2f} m, Δx = {column.spacing} m, h = {column.force.h:.4g} m, "
        f"c = {column.force.sound_speed:.1f} m/s"
    )
    print(f"mass fit: {column.fit_message}")
    rho = density(scene.positions, scene.masses, column.force.h)
    target = hydrostatic_density(scene.positions[:, -1], column.height, column.force.sound_speed)
    print(f"max |ρ_SPH/ρ_hydrostatic − 1| = {np.abs(rho / target - 1).max():.2e}")

    dt_stable, line = stable_step(column, args.method)
    print(f"{args.method}: {line}")
    for source, courant in REFERENCE_COURANT_NUMBERS.items():
        cfl = courant * column.force.h / column.force.sound_speed
        print(f"  CFL rule C = {courant} ({source}): dt = {cfl:.4g} s")

    dt = args.safety * dt_stable
    if args.write_scene:
        write_scene(column, args.write_scene, args.method, dt, args.duration)
        print(f"wrote {args.write_scene}")
    x_end, speeds, steps, elapsed = run(column, args.method, dt, args.duration)
    drift = np.abs(x_end - scene.positions)[column.fluid].max()
    tenth = max(len(speeds) // 10, 1)
    print(
        f"simulated {steps} steps of {dt:.3g} s ({steps * dt:.3g} s): max speed "
        f"{speeds[:tenth].max():.3g} m/s in the first tenth, {speeds[-tenth:].max():.3g} m/s "
        f"in the last; max displacement {drift:.3g} m ({drift / column.spacing:.2f} Δx)"
    )
    throughput = scene.n_particles * steps / elapsed
    print(f"throughput: {throughput:.3g} particle-steps/s ({elapsed:.2f} s wall)")
    # the predicted limit is sharp: 25 % above it the stiffest acoustic mode grows
    _, unstable, unstable_steps, _ = run(column, args.method, 1.25 * dt_stable, 100 * dt_stable)
    growth = unstable[-1] / max(speeds.max(), 1e-300)
    verdict = "diverged" if not np.isfinite(unstable[-1]) else f"max speed {unstable.max():.3g} m/s"
    print(
        f"at 1.25 × the stable step: {verdict} after {unstable_steps} steps "
        f"({growth:.3g} × the stable run's max speed)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
