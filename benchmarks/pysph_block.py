"""The benchmark's SPH block, built and stepped in PySPH (run by PySPH's interpreter).

``python benchmarks/pysph_block.py --side 20 --steps 200 --json`` builds the
problem of :func:`benchmarks.bench_simulate._sph_block` in PySPH and prints one
JSON object (the last line of stdout): wall time, particle-steps per second and
the final fluid positions, so that :mod:`benchmarks.bench_simulate` can check
that both codes computed the same motion. PySPH is optional and never a
dependency of dampstab: this file imports only numpy at module level (the
lattice functions below are shared with the dampstab side of the benchmark) and
PySPH inside :func:`run_pysph`.

The problem, term for term as :class:`dampstab.sph.SPHForce` computes it
(``eos="linear"``, ``viscosity=0.1``, ``viscosity_model="laminar"``):

* a square lattice of ``side × side`` fluid particles, spacing ``Δ = 0.02`` m,
  on three layers of wall particles (the same lattice continued below ``y = 0``;
  walls are not integrated: velocity 0, fixed positions), all of mass
  ``ρ0 Δ²``, ``ρ0 = 1000`` kg/m³;
* the cubic-spline kernel with smoothing length ``h = 1.3 Δ``, support ``2h``
  (PySPH's ``CubicSpline`` and dampstab's ``cubic_spline`` use the same ``h``
  convention: ``W = σ'/h^d f(r/h)``, ``σ' = 10/(7π)`` in 2-D);
* summation density over fluid and wall, self term included;
* the linear equation of state ``p = B (ρ - ρ0)/ρ0``, ``B = ρ0 c²``,
  ``c = 10 sqrt(2 g H)`` with ``H = side Δ``, on fluid and wall;
* ``a_i = -Σ_j m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇_i W_ij + g`` with Monaghan's
  ``Π_ij = -α c μ_ij / ρ̄_ij``, ``μ_ij = h v_ij·x_ij / (r_ij² + 0.01 h²)``,
  ``α = 0.1``, on *every* pair (dampstab's "laminar" model; PySPH's stock
  ``MomentumEquation`` applies it to approaching pairs only, hence the one
  equation written here);
* symplectic Euler at ``dt = 0.25 h / c``: ``v += dt a(x, v)``, ``x += dt v``
  (PySPH's ``EulerIntegrator`` with ``EulerStep``: one acceleration evaluation
  per step, then the velocity update, then the position update with the new
  velocity).

Timing: PySPH's serial Cython backend with ``LinkedListNNPS(cache=True)`` (its fastest
neighbour search on a CPU), OpenMP off (``get_config().use_openmp =
False``; ``--openmp`` turns it on, for reference), the code generated and
compiled (or loaded from PySPH's cache) before the clock starts; the clock
covers ``steps`` calls of ``Integrator.step`` (the lean path under PySPH's
``Solver``: neighbour update, the three equation groups, the stepper), median
and best of ``--repeats`` runs from the initial state.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import sys
import time
from typing import Any

import numpy as np

#: The lattice and fluid parameters of the benchmark's SPH block (shared with dampstab's side).
SPACING = 0.02
WALL_LAYERS = 3
REST_DENSITY = 1000.0
SMOOTHING_FACTOR = 1.3  # h = 1.3 Δ
VISCOSITY_ALPHA = 0.1
GRAVITY = 9.81
CFL_NUMBER = 0.25
EPSILON = 0.01  # the ε h² in μ_ij's denominator (dampstab's and PySPH's default)


def block_lattice(side: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the block's particles and which of them are wall.

    Parameters
    ----------
    side : int
        Fluid particles per side (``side × side`` fluid particles).

    Returns
    -------
    positions : ndarray, shape (side * (side + WALL_LAYERS), 2)
        Cell centres of the lattice, x-major (the order of dampstab's scene).
    wall : ndarray of bool, shape (side * (side + WALL_LAYERS),)
        True for the wall particles (``y < 0``).
    """
    xs = (np.arange(side) + 0.5) * SPACING
    ys = (np.arange(-WALL_LAYERS, side) + 0.5) * SPACING
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    positions = np.column_stack([gx.ravel(), gy.ravel()])
    return positions, positions[:, 1] < 0


def block_parameters(side: int) -> dict[str, float]:
    """The block's scalars: smoothing length, sound speed, stiffness, mass, time step.

    ``c = 10 sqrt(2 g H)`` (ten times the speed of a fall from the block's
    height ``H = side Δ``: density errors stay ~1 %), ``B = ρ0 c²`` (linear EOS),
    ``dt = 0.25 h / c`` (the CFL rule).
    """
    h = SMOOTHING_FACTOR * SPACING
    sound_speed = 10.0 * math.sqrt(2.0 * GRAVITY * side * SPACING)
    return {
        "h": h,
        "sound_speed": sound_speed,
        "stiffness": REST_DENSITY * sound_speed**2,
        "mass": REST_DENSITY * SPACING**2,
        "dt": CFL_NUMBER * h / sound_speed,
        "rest_density": REST_DENSITY,
        "viscosity": VISCOSITY_ALPHA,
        "gravity": GRAVITY,
    }


try:  # PySPH only in its own interpreter; the lattice functions above need numpy alone
    from pysph.sph.equation import Equation
except ImportError:  # the module stays importable (the benchmark and its test use the lattice)
    Equation = object


class LinearEOS(Equation):
    """``p = B (ρ - ρ0)/ρ0``, written as dampstab writes it (same rounding)."""

    def __init__(self, dest: str, sources: Any, rho0: float, stiffness: float) -> None:
        self.rho0 = rho0
        self.stiffness = stiffness
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p):
        d_p[d_idx] = self.stiffness * ((d_rho[d_idx] - self.rho0) / self.rho0)


class PressureAndLaminarViscosity(Equation):
    """``a_i = -Σ m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇_i W_ij + g``, Π on every pair."""

    def __init__(self, dest: str, sources: Any, alpha: float, c0: float, gy: float) -> None:
        self.alpha = alpha
        self.c0 = c0
        self.gy = gy
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0

    def loop(
        self, d_idx, s_idx, d_rho, d_p, s_rho, s_p, s_m, d_au, d_av, VIJ, XIJ, HIJ, R2IJ, EPS, DWIJ
    ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1]
        muij = HIJ * vijdotxij / (R2IJ + EPS)
        piij = -self.alpha * self.c0 * muij / (0.5 * (rhoi + rhoj))
        total = d_p[d_idx] / (rhoi * rhoi) + s_p[s_idx] / (rhoj * rhoj) + piij
        d_au[d_idx] += -s_m[s_idx] * total * DWIJ[0]
        d_av[d_idx] += -s_m[s_idx] * total * DWIJ[1]

    def post_loop(self, d_idx, d_av):
        d_av[d_idx] += self.gy


def run_pysph(side: int, steps: int, repeats: int, *, openmp: bool = False) -> dict[str, Any]:
    """Build the block in PySPH, step it ``steps`` times ``repeats`` times, report.

    Returns
    -------
    dict
        ``wall_s`` (median), ``best_s``, ``all_s``, ``moving`` (fluid
        particles), ``particle_steps_per_s`` (from the median),
        ``final_positions`` (fluid, shape (moving, 2), lattice order, from the
        last run), the PySPH version and the OpenMP setting.

    Raises
    ------
    ImportError
        If PySPH is not installed in this interpreter.
    """
    import pysph
    from compyle.config import get_config
    from pysph.base.kernels import CubicSpline
    from pysph.base.nnps import LinkedListNNPS
    from pysph.base.utils import get_particle_array
    from pysph.sph.acceleration_eval import AccelerationEval
    from pysph.sph.basic_equations import SummationDensity
    from pysph.sph.equation import Group
    from pysph.sph.integrator import EulerIntegrator
    from pysph.sph.integrator_step import EulerStep
    from pysph.sph.sph_compiler import SPHCompiler

    config = get_config()
    config.use_openmp = openmp  # default serial: the dampstab side is single-threaded too

    positions, wall = block_lattice(side)
    par = block_parameters(side)
    extra = ["p", "arho"]

    def arrays() -> tuple[Any, Any]:
        common = {"m": par["mass"], "h": par["h"], "rho": par["rest_density"]}
        fluid = get_particle_array(
            name="fluid", x=positions[~wall, 0], y=positions[~wall, 1], **common
        )
        solid = get_particle_array(
            name="wall", x=positions[wall, 0], y=positions[wall, 1], **common
        )
        for pa in (fluid, solid):
            for prop in extra:
                if prop not in pa.properties:
                    pa.add_property(prop)
        return fluid, solid

    equations = [
        Group(
            equations=[
                SummationDensity(dest="fluid", sources=["fluid", "wall"]),
                SummationDensity(dest="wall", sources=["fluid", "wall"]),
            ]
        ),
        Group(
            equations=[
                LinearEOS("fluid", None, par["rest_density"], par["stiffness"]),
                LinearEOS("wall", None, par["rest_density"], par["stiffness"]),
            ]
        ),
        Group(
            equations=[
                PressureAndLaminarViscosity(
                    "fluid",
                    ["fluid", "wall"],
                    par["viscosity"],
                    par["sound_speed"],
                    -par["gravity"],
                )
            ]
        ),
    ]
    kernel = CubicSpline(dim=2)
    dt = par["dt"]
    times: list[float] = []
    final = np.empty((0, 2))
    for _ in range(repeats):
        fluid, solid = arrays()
        integrator = EulerIntegrator(fluid=EulerStep())
        evaluator = AccelerationEval([fluid, solid], equations, kernel, backend="cython")
        compiler = SPHCompiler(evaluator, integrator)
        compiler.compile()
        # PySPH's fastest CPU neighbour search: the linked list with its neighbour lists
        # cached between the equation groups of a step (cache=True)
        nnps = LinkedListNNPS(
            dim=2, particles=[fluid, solid], radius_scale=kernel.radius_scale, cache=True
        )
        evaluator.set_nnps(nnps)
        integrator.set_nnps(nnps)
        start = time.perf_counter()
        t = 0.0
        for _ in range(steps):
            integrator.step(t, dt)
            t += dt
        times.append(time.perf_counter() - start)
        final = np.column_stack([fluid.x, fluid.y])
    moving = int(np.count_nonzero(~wall))
    median = statistics.median(times)
    return {
        "code": "pysph",
        "pysph_version": getattr(pysph, "__version__", "unknown"),
        "backend": "cython",
        "use_openmp": bool(config.use_openmp),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "side": side,
        "steps": steps,
        "moving": moving,
        "dt": dt,
        "wall_s": median,
        "best_s": min(times),
        "all_s": times,
        "particle_steps_per_s": moving * steps / median,
        "final_positions": final.tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=20, help="fluid particles per side")
    parser.add_argument("--steps", type=int, default=200, help="time steps per run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (median reported)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    parser.add_argument(
        "--openmp",
        action="store_true",
        help="PySPH's OpenMP loops (threads: OMP_NUM_THREADS); default serial",
    )
    args = parser.parse_args(argv)
    if args.side < 1 or args.steps < 1 or args.repeats < 1:
        parser.error("--side, --steps and --repeats must be >= 1")
    # PySPH's code generation and compiler talk on stdout: keep stdout for the result.
    with contextlib.redirect_stdout(sys.stderr):
        result = run_pysph(args.side, args.steps, args.repeats, openmp=args.openmp)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"PySPH {result['pysph_version']}: {result['moving']} moving particles, "
            f"{result['steps']} steps in {result['wall_s']:.3f} s = "
            f"{result['particle_steps_per_s']:.4g} particle-steps/s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
