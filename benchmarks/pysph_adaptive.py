"""A column collapse in PySPH with its adaptive CFL step (run by PySPH's interpreter).

``python benchmarks/pysph_adaptive.py --json`` builds the problem of
:func:`column_lattice` / :func:`column_parameters` in PySPH, runs it with
PySPH's own adaptive time step (``Solver(adaptive_timestep=True, cfl=0.3)``)
and prints one JSON object (the last line of stdout): the steps taken, the
step series (min/max/mean and every step), snapshots of the fluid (positions,
velocities) and their energies, the final positions, whether the run stayed
finite and inside the container. :mod:`benchmarks.bench_adaptive` runs the same
particles in dampstab with ``simulate(..., dt="auto")`` and compares. PySPH is
optional and never a dependency of dampstab: this file imports only numpy at
module level (the lattice and the energy below are shared with the dampstab
side) and PySPH inside :func:`run_pysph`.

PySPH 1.0b2 builds from its sdist in a virtual environment of its own (numpy
1.26.4, Cython < 3, cyarray 1.2), without its OpenCL modules, which do not compile
against numpy 1.26::

    python3 -m venv /tmp/pysph-venv && . /tmp/pysph-venv/bin/activate
    pip install "numpy==1.26.4" "cython<3" "cyarray==1.2" mako setuptools wheel \
        pytools compyle beaker
    pip download --no-deps --no-binary :all: --no-build-isolation pysph==1.0b2 -d /tmp
    tar xzf /tmp/pysph-1.0b2.tar.gz -C /tmp && cd /tmp/pysph-1.0b2
    # setup.py: delete the "OpenCL related modules" ext_modules.extend((...)) block
    pip install --no-build-isolation --no-deps .
    export DAMPSTAB_PYSPH_PYTHON=/tmp/pysph-venv/bin/python

The problem (a 2-D WCSPH column collapse in a tank), term for term as
:class:`dampstab.sph.SPHForce` computes it (``eos="tait"``, ``exponent=7``,
``viscosity=0.1``, ``viscosity_model="laminar"``, ``clamp_negative_pressure=True``):

* a column of ``nx × ny`` fluid particles, spacing ``Δ = 0.02`` m, standing in
  the left corner of a tank ``tank Δ`` wide, whose floor and side walls are three
  layers of wall particles on the same lattice (not integrated: velocity 0,
  fixed positions); all of mass ``ρ0 Δ²``, ``ρ0 = 1000`` kg/m³;
* the cubic-spline kernel, ``h = 1.3 Δ`` (PySPH's ``CubicSpline`` and dampstab's
  ``cubic_spline`` share the convention ``W = σ/h^d f(r/h)``, support ``2h``);
* summation density over fluid and wall, self term included, on fluid and wall;
* Tait's equation ``p = B((ρ/ρ0)^7 - 1)``, ``B = ρ0 c²/7``, ``c = 10 sqrt(2 g H)``
  (``H = ny Δ``), clamped at ``p >= 0`` on fluid and wall (no tension: a wall
  particle with fluid on one side only has a density deficit, and a negative
  pressure there would pull fluid into the wall -- PySPH's own WCSPH scheme
  clamps the wall's density for the same reason);
* ``a_i = -Σ_j m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇_i W_ij + g``, Monaghan's
  ``Π_ij = -α c μ_ij / ρ̄_ij``, ``μ_ij = h v_ij·x_ij / (r_ij² + 0.01 h²)``,
  ``α = 0.1``, on every pair (dampstab's "laminar" model), ``c`` the sound speed
  at rest (constant, as dampstab has it);
* PySPH's WCSPH integrator: ``EPECIntegrator`` with ``WCSPHStep`` (evaluate,
  predict to ``t + dt/2``, evaluate, correct: two acceleration evaluations per
  step), and PySPH's adaptive step: after every step ``dt = 0.3 min(h /
  max_i(c + max_j |h v_ij·x_ij| / r_ij²), sqrt(h / max_i |a_i|))`` (its
  ``Integrator.compute_time_step``, the CFL and force criteria that PySPH's
  ``MomentumEquation`` feeds through ``dt_cfl`` and ``dt_force``; this equation
  fills them the same way), the last step shortened to land on ``duration``.

The energy of a snapshot (:func:`column_energy`): kinetic ``½ Σ m |v|²`` of the
fluid, gravity ``Σ m g y`` of the fluid, and the internal energy
``Σ m u(ρ)`` of all particles, ``u' = p/ρ²``, ``u(ρ0) = 0`` (the same as
dampstab's ``SPHForce.potential_energy``), in numpy, from the positions alone.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from typing import Any

import numpy as np

#: The lattice and fluid parameters of the column (shared with dampstab's side).
SPACING = 0.02
WALL_LAYERS = 3
REST_DENSITY = 1000.0
SMOOTHING_FACTOR = 1.3  # h = 1.3 Δ
VISCOSITY_ALPHA = 0.1
GRAVITY = 9.81
TAIT_EXPONENT = 7.0
EPSILON = 0.01  # the ε h² in μ_ij's denominator (dampstab's and PySPH's default)
#: PySPH's CFL number (its Solver's default, and the WCSPH examples')
PYSPH_CFL = 0.3
#: The default problem: a 6 × 12 column in a tank 24 Δ wide, for 0.25 s (the
#: front reaches the far wall at about 0.2 s)
DEFAULT_COLUMN = (6, 12, 24)
DEFAULT_DURATION = 0.25


def column_lattice(nx: int, ny: int, tank: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the fluid column and of the tank's wall particles.

    Parameters
    ----------
    nx, ny : int
        Fluid particles across and up (``nx × ny``).
    tank : int
        The tank's inner width in lattice spacings (``tank >= nx``); the side
        walls rise ``ny + 2`` spacings above the floor.

    Returns
    -------
    fluid : ndarray, shape (nx * ny, 2)
        Cell centres of the column, x-major.
    wall : ndarray, shape (k, 2)
        Cell centres of the floor and the side walls (``WALL_LAYERS`` thick).
    """
    if nx < 1 or ny < 1 or tank < nx:
        raise ValueError(f"need nx, ny >= 1 and tank >= nx, got {nx}, {ny}, {tank}")
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    fluid = (np.column_stack([ii.ravel(), jj.ravel()]) + 0.5) * SPACING
    ii, jj = np.meshgrid(
        np.arange(-WALL_LAYERS, tank + WALL_LAYERS), np.arange(-WALL_LAYERS, ny + 2), indexing="ij"
    )
    ii, jj = ii.ravel(), jj.ravel()
    solid = (ii < 0) | (ii >= tank) | (jj < 0)
    wall = (np.column_stack([ii[solid], jj[solid]]) + 0.5) * SPACING
    return fluid, wall


def column_parameters(nx: int, ny: int, tank: int) -> dict[str, float]:
    """The column's scalars: ``h``, ``c = 10 sqrt(2 g H)``, ``B = ρ0 c²/7``, mass, tank width."""
    h = SMOOTHING_FACTOR * SPACING
    sound_speed = 10.0 * math.sqrt(2.0 * GRAVITY * ny * SPACING)
    return {
        "h": h,
        "sound_speed": sound_speed,
        "stiffness": REST_DENSITY * sound_speed**2 / TAIT_EXPONENT,
        "exponent": TAIT_EXPONENT,
        "mass": REST_DENSITY * SPACING**2,
        "rest_density": REST_DENSITY,
        "viscosity": VISCOSITY_ALPHA,
        "gravity": GRAVITY,
        "width": tank * SPACING,
        "height": ny * SPACING,
        "cfl_dt": PYSPH_CFL * h / sound_speed,
    }


def _cubic_spline_2d(r: np.ndarray, h: float) -> np.ndarray:
    """``W(r)``, 2-D cubic spline, ``σ = 10/(7π h²)``, support ``2h``."""
    q = r / h
    w = np.where(
        q < 1.0,
        1.0 - 1.5 * q**2 + 0.75 * q**3,
        np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0),
    )
    return 10.0 / (7.0 * math.pi * h * h) * w


def column_densities(positions: np.ndarray, par: dict[str, float]) -> np.ndarray:
    """Summation densities ``ρ_i = Σ_j m W_ij`` (self term included), all pairs (small N)."""
    x = np.asarray(positions, dtype=float)
    r = np.sqrt(((x[:, None, :] - x[None, :, :]) ** 2).sum(axis=-1))
    return par["mass"] * _cubic_spline_2d(r, par["h"]).sum(axis=1)


def column_energy(
    fluid_x: np.ndarray, fluid_v: np.ndarray, wall: np.ndarray, par: dict[str, float]
) -> dict[str, float]:
    """Kinetic, gravitational (``m g y`` of the fluid) and internal energy of a snapshot."""
    fluid_x = np.asarray(fluid_x, dtype=float)
    fluid_v = np.asarray(fluid_v, dtype=float)
    m, rho0, b, gamma = par["mass"], par["rest_density"], par["stiffness"], par["exponent"]
    rho = column_densities(np.vstack([fluid_x, wall]), par)
    ratio = rho / rho0
    u = (b / rho0) * ((ratio ** (gamma - 1.0) - 1.0) / (gamma - 1.0) + 1.0 / ratio - 1.0)
    u = np.where(rho < rho0, 0.0, u)  # the clamp p >= 0
    kinetic = 0.5 * m * float(np.sum(fluid_v**2))
    gravity = m * par["gravity"] * float(np.sum(fluid_x[:, 1]))
    internal = m * float(np.sum(u))
    return {"kinetic": kinetic, "gravity": gravity, "internal": internal}


def inside_container(fluid_x: np.ndarray, par: dict[str, float]) -> bool:
    """Every fluid particle finite and between the walls' inner faces, above the floor."""
    x = np.asarray(fluid_x, dtype=float)
    return bool(
        np.all(np.isfinite(x))
        and np.all(x[:, 0] >= 0.0)
        and np.all(x[:, 0] <= par["width"])
        and np.all(x[:, 1] >= 0.0)
    )


try:  # PySPH only in its own interpreter; the functions above need numpy alone
    from pysph.sph.equation import Equation
except ImportError:  # the module stays importable (the benchmark and its test use the lattice)
    Equation = object


class ClampedTaitEOS(Equation):
    """``p = max(B((ρ/ρ0)^γ - 1), 0)``."""

    def __init__(self, dest: str, sources: Any, rho0: float, stiffness: float, gamma: float):
        self.rho0 = rho0
        self.stiffness = stiffness
        self.gamma = gamma
        super().__init__(dest, sources)

    def loop(self, d_idx, d_rho, d_p):
        p = self.stiffness * (pow(d_rho[d_idx] / self.rho0, self.gamma) - 1.0)
        d_p[d_idx] = max(p, 0.0)


class LaminarMomentumAdaptive(Equation):
    """``a_i = -Σ m_j (p_i/ρ_i² + p_j/ρ_j² + Π_ij) ∇_i W_ij + g``, Π on every pair.

    Also what PySPH's adaptive step reads: ``dt_cfl = max_j (c + |h v_ij·x_ij| / r²)``
    and ``dt_force = |a_i|²`` (as PySPH's ``MomentumEquation`` sets them), and the
    position rate ``ax = u`` that ``WCSPHStep`` integrates (XSPH with ε = 0).
    """

    def __init__(self, dest: str, sources: Any, alpha: float, c0: float, gy: float) -> None:
        self.alpha = alpha
        self.c0 = c0
        self.gy = gy
        super().__init__(dest, sources)

    def initialize(self, d_idx, d_au, d_av, d_aw, d_dt_cfl):
        d_au[d_idx] = 0.0
        d_av[d_idx] = 0.0
        d_aw[d_idx] = 0.0
        d_dt_cfl[d_idx] = 0.0

    def loop(
        self,
        d_idx,
        s_idx,
        d_rho,
        d_p,
        s_rho,
        s_p,
        s_m,
        d_au,
        d_av,
        d_dt_cfl,
        VIJ,
        XIJ,
        HIJ,
        R2IJ,
        EPS,
        DWIJ,
    ):
        rhoi = d_rho[d_idx]
        rhoj = s_rho[s_idx]
        vijdotxij = VIJ[0] * XIJ[0] + VIJ[1] * XIJ[1]
        muij = HIJ * vijdotxij / (R2IJ + EPS)
        piij = -self.alpha * self.c0 * muij / (0.5 * (rhoi + rhoj))
        total = d_p[d_idx] / (rhoi * rhoi) + s_p[s_idx] / (rhoj * rhoj) + piij
        d_au[d_idx] += -s_m[s_idx] * total * DWIJ[0]
        d_av[d_idx] += -s_m[s_idx] * total * DWIJ[1]
        cfl = 0.0
        if R2IJ > 1e-12:
            cfl = abs(HIJ * vijdotxij / R2IJ) + self.c0
            d_dt_cfl[d_idx] = max(cfl, d_dt_cfl[d_idx])

    def post_loop(self, d_idx, d_au, d_av, d_aw, d_u, d_v, d_w, d_ax, d_ay, d_az, d_dt_force):
        d_av[d_idx] += self.gy
        d_dt_force[d_idx] = d_au[d_idx] * d_au[d_idx] + d_av[d_idx] * d_av[d_idx]
        d_ax[d_idx] = d_u[d_idx]
        d_ay[d_idx] = d_v[d_idx]
        d_az[d_idx] = d_w[d_idx]


def run_pysph(
    nx: int, ny: int, tank: int, duration: float, *, record_every: int = 10
) -> dict[str, Any]:
    """Run the column collapse in PySPH with its adaptive step; the JSON-ready report.

    Returns
    -------
    dict
        ``steps``, ``evaluations`` (acceleration evaluations: 2 per EPEC step and
        the initial one), ``dt_min``/``dt_max``/``dt_mean``/``dt_first`` and
        ``steps_dt``, ``snapshot_t``/``snapshot_x``/``snapshot_v`` (fluid, every
        ``record_every`` steps and the last) and ``snapshot_energy``, ``energy_t``
        and ``energy`` (after every step, from :func:`column_energy`),
        ``initial_acceleration`` (fluid, at t = 0), ``final_positions``,
        ``final_velocities``, ``final_acceleration`` (fluid, ``a(x_N, v_N)``: one
        more evaluation at the final state), ``finite``, ``inside``, ``stable`` and
        ``wall_s`` (the solve alone).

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
    from pysph.solver.solver import Solver
    from pysph.sph.basic_equations import SummationDensity
    from pysph.sph.equation import Group
    from pysph.sph.integrator import EPECIntegrator
    from pysph.sph.integrator_step import WCSPHStep

    get_config().use_openmp = False  # serial, as dampstab's side
    fluid_x, wall_x = column_lattice(nx, ny, tank)
    par = column_parameters(nx, ny, tank)
    common = {"m": par["mass"], "h": par["h"], "rho": par["rest_density"]}
    fluid = get_particle_array(name="fluid", x=fluid_x[:, 0], y=fluid_x[:, 1], **common)
    solid = get_particle_array(name="wall", x=wall_x[:, 0], y=wall_x[:, 1], **common)
    fluid_props = ["p", "arho", "ax", "ay", "az", "x0", "y0", "z0", "u0", "v0", "w0", "rho0"]
    for pa, props in ((fluid, fluid_props + ["dt_cfl", "dt_force"]), (solid, ["p"])):
        for prop in props:
            if prop not in pa.properties:
                pa.add_property(prop)
    equations = [
        Group(
            equations=[
                SummationDensity(dest="fluid", sources=["fluid", "wall"]),
                SummationDensity(dest="wall", sources=["fluid", "wall"]),
            ]
        ),
        Group(
            equations=[
                ClampedTaitEOS(name, None, par["rest_density"], par["stiffness"], par["exponent"])
                for name in ("fluid", "wall")
            ]
        ),
        Group(
            equations=[
                LaminarMomentumAdaptive(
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
    integrator = EPECIntegrator(fluid=WCSPHStep())
    solver = Solver(
        dim=2,
        integrator=integrator,
        kernel=kernel,
        tf=duration,
        dt=par["cfl_dt"],
        adaptive_timestep=True,
        cfl=PYSPH_CFL,
        fixed_h=True,
    )
    solver.set_disable_output(True)
    solver.set_parallel_manager(None)  # serial (PySPH's Application does the same)
    nnps = LinkedListNNPS(dim=2, particles=[fluid, solid], radius_scale=kernel.radius_scale)
    solver.setup([fluid, solid], equations, nnps, kernel, fixed_h=True)

    steps_dt: list[float] = []
    snap_t = [0.0]
    snap_x = [fluid_x.tolist()]
    snap_v = [np.zeros_like(fluid_x).tolist()]
    initial_acceleration: list[list[float]] = []
    states = [(fluid_x, np.zeros_like(fluid_x))]  # every step's fluid state, for the energy
    energy_t = [0.0]
    elapsed = [0.0]

    def before(s: Any) -> None:
        if not initial_acceleration:  # Solver.solve has evaluated a(x0, v0) by now
            initial_acceleration.extend(np.column_stack([fluid.au, fluid.av]).tolist())

    def after(s: Any) -> None:
        steps_dt.append(float(s.dt))
        count = len(steps_dt)
        x_now = np.column_stack([fluid.x, fluid.y])
        states.append((x_now, np.column_stack([fluid.u, fluid.v])))  # energies after the clock
        energy_t.append(float(s.t + s.dt))
        finished = abs(sum(steps_dt) - duration) <= 1e-9 * duration
        if count % record_every == 0 or finished or not np.all(np.isfinite(x_now)):
            snap_t.append(float(s.t + s.dt))
            snap_x.append(np.column_stack([fluid.x, fluid.y]).tolist())
            snap_v.append(np.column_stack([fluid.u, fluid.v]).tolist())

    solver.add_pre_step_callback(before)
    solver.add_post_step_callback(after)
    start = time.perf_counter()
    solver.solve(show_progress=False)
    elapsed[0] = time.perf_counter() - start
    final = np.column_stack([fluid.x, fluid.y])
    # a(x_N, v_N): one more evaluation at the final state, for the same-equations check
    integrator.compute_accelerations()
    final_acceleration = np.column_stack([fluid.au, fluid.av]).tolist()
    if snap_t[-1] != float(solver.t):  # the last step's snapshot (when not already taken)
        snap_t.append(float(solver.t))
        snap_x.append(final.tolist())
        snap_v.append(np.column_stack([fluid.u, fluid.v]).tolist())
    energies = [column_energy(x, v, wall_x, par) for x, v in states]
    snapshot_energy = [
        column_energy(np.array(x), np.array(v), wall_x, par)
        for x, v in zip(snap_x, snap_v, strict=True)
    ]
    finite = bool(np.all(np.isfinite(final)) and np.all(np.isfinite(fluid.u)))
    inside = all(inside_container(np.array(x), par) for x in snap_x)
    dts = np.array(steps_dt)
    interior = dts[:-1] if dts.size > 1 else dts  # the last step is shortened to land on tf
    return {
        "code": "pysph",
        "pysph_version": getattr(pysph, "__version__", "unknown"),
        "integrator": "EPECIntegrator(WCSPHStep), 2 acceleration evaluations per step",
        "adaptive": f"Solver(adaptive_timestep=True, cfl={PYSPH_CFL})",
        "column": [nx, ny, tank],
        "duration": duration,
        "t_end": float(solver.t),
        "steps": int(solver.count),
        "evaluations": 2 * int(solver.count) + 1,
        "dt_first": float(dts[0]),
        "dt_min": float(interior.min()),
        "dt_max": float(interior.max()),
        "dt_mean": float(interior.mean()),
        "dt_last": float(dts[-1]),
        "steps_dt": dts.tolist(),
        "snapshot_t": snap_t,
        "snapshot_x": snap_x,
        "snapshot_v": snap_v,
        "energy_t": energy_t,
        "energy": energies,
        "snapshot_energy": snapshot_energy,
        "initial_acceleration": initial_acceleration,
        "final_velocities": np.column_stack([fluid.u, fluid.v]).tolist(),
        "final_acceleration": final_acceleration,
        "final_positions": final.tolist(),
        "finite": finite,
        "inside": inside,
        "stable": finite and inside,
        "wall_s": elapsed[0],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    nx, ny, tank = DEFAULT_COLUMN
    parser.add_argument("--nx", type=int, default=nx, help="fluid particles across")
    parser.add_argument("--ny", type=int, default=ny, help="fluid particles up")
    parser.add_argument("--tank", type=int, default=tank, help="tank width in spacings")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION, help="seconds")
    parser.add_argument("--record-every", type=int, default=10, help="steps between snapshots")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON line")
    args = parser.parse_args(argv)
    if args.nx < 1 or args.ny < 1 or args.tank < args.nx or not args.duration > 0:
        parser.error("need --nx, --ny >= 1, --tank >= --nx and --duration > 0")
    # PySPH's code generation and compiler talk on stdout: keep stdout for the result.
    with contextlib.redirect_stdout(sys.stderr):
        result = run_pysph(
            args.nx, args.ny, args.tank, args.duration, record_every=args.record_every
        )
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"PySPH {result['pysph_version']}: {result['steps']} adaptive steps "
            f"(dt {result['dt_min']:.3g} .. {result['dt_max']:.3g}) to t = {result['t_end']:.3g}"
            f" in {result['wall_s']:.2f} s; stable: {result['stable']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
