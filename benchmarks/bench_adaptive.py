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

**Side by side with PySPH** (issue 22; optional, like the SPH block of
:mod:`benchmarks.bench_simulate`: where ``import pysph`` works or
``DAMPSTAB_PYSPH_PYTHON`` names an interpreter that has it, full mode only). A
2-D WCSPH column collapse (:mod:`benchmarks.pysph_adaptive`: a 6 × 12 column in
a tank 24 Δ wide, Tait γ = 7 clamped at p ≥ 0, laminar α = 0.1, cubic spline,
h = 1.3 Δ, gravity, three layers of fixed wall particles) runs in PySPH with its
adaptive CFL step (``adaptive_timestep=True``, CFL 0.3, its WCSPH
predictor-corrector ``EPECIntegrator``: two evaluations per step) and in
dampstab with ``simulate(..., "symplectic_euler", dt="auto")`` (one evaluation
per step, plus an analysis whenever the Jacobians moved: on SPH nearly every
step). Figures:

* ``column vs PySPH: steps, PySPH / dampstab`` (target 1: dampstab takes fewer);
* ``column vs PySPH: max energy gain, dampstab`` -- ``max_n (E_n - E_0) / E_ref``
  (``E_ref = Σ m g y_0`` of the fluid; a viscous fluid only loses energy, so any
  gain is numerical), target PySPH's own (lower is better); the final energy
  change of both is in the note;
* ``column vs PySPH: centroid difference`` -- ``|c_dampstab - c_PySPH|`` of the
  fluid's centroid at the end over the distance PySPH's centroid moved (target
  0.05; the particles themselves diverge chaotically between two step sequences);
* ``column vs PySPH: a(x, v) difference`` -- ``max |a_dampstab - a_PySPH| /
  max |a_PySPH|`` at PySPH's final state (target 1e-9): the two codes integrate
  the same equations;
* ``column vs PySPH: both stable`` (1 when both runs stay finite with every
  fluid particle inside the tank, target 1);
* ``... steps at safety 0.5`` and ``... max energy gain at safety 0.5``: the same
  two figures for ``simulate(..., dt="auto", safety=0.5)``. At 0.9 the first step,
  taken at rest where the clamped pressure gives the linearization no stiffness,
  is ~30 CFL steps long and lands the bottom row in compression: the energy rises
  ~2 % of ``E_ref`` before the viscosity takes it away.

Energies after every step: dampstab's from its meter (``Scene.energy``), PySPH's
from :func:`~benchmarks.pysph_adaptive.column_energy` (numpy), which is checked
against dampstab's meter on PySPH's recorded states (``energy_meter_difference``,
round-off).
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import _pysph, pysph_adaptive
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


#: the PySPH side of the comparison, run by that interpreter
PYSPH_SCRIPT = Path(__file__).resolve().with_name("pysph_adaptive.py")
#: the column's centroid: dampstab against PySPH, over the distance it moved
CENTROID_TOLERANCE = 0.05
#: a(x, v) of both codes at one state (the same equations: round-off)
ACCELERATION_TOLERANCE = 1e-9

PySPHColumnRunner = Callable[[int, int, int, float], dict[str, Any]]


def column_scene(nx: int, ny: int, tank: int) -> tuple[Any, dict[str, float], int]:
    """The column of :mod:`benchmarks.pysph_adaptive` as a dampstab scene.

    Returns ``(scene, parameters, fluid)``: the fluid particles come first
    (``fluid`` of them), then the tank's wall particles, pinned.
    """
    from dampstab.particles import Gravity, Scene
    from dampstab.sph import SPHForce

    fluid, wall = pysph_adaptive.column_lattice(nx, ny, tank)
    par = pysph_adaptive.column_parameters(nx, ny, tank)
    force = SPHForce.with_sound_speed(
        par["h"],
        par["rest_density"],
        par["sound_speed"],
        eos="tait",
        exponent=par["exponent"],
        viscosity=par["viscosity"],
        viscosity_model="laminar",
        clamp_negative_pressure=True,
        name="water",
    )
    positions = np.vstack([fluid, wall])
    scene = Scene(
        positions,
        par["mass"],
        [force, Gravity([0.0, -par["gravity"]])],
        fixed=np.arange(len(fluid), len(positions)),
    )
    return scene, par, len(fluid)


def pysph_column_runner() -> tuple[PySPHColumnRunner | None, str]:
    """How this run can reach PySPH: ``(runner, description)``, or ``(None, why not)``.

    In this process if ``pysph`` is importable; otherwise through the interpreter
    named by ``DAMPSTAB_PYSPH_PYTHON`` (a subprocess: PySPH's numpy and Cython
    need not match dampstab's).
    """
    if importlib.util.find_spec("pysph") is not None:

        def in_process(nx: int, ny: int, tank: int, duration: float) -> dict[str, Any]:
            with contextlib.redirect_stdout(sys.stderr):  # PySPH's compiler talks on stdout
                return pysph_adaptive.run_pysph(nx, ny, tank, duration)

        return in_process, "in-process"
    interpreter, why = _pysph.interpreter("the column collapse against PySPH's adaptive step")
    if interpreter is None:
        return None, why

    def by_subprocess(nx: int, ny: int, tank: int, duration: float) -> dict[str, Any]:
        arguments = ["--nx", str(nx), "--ny", str(ny), "--tank", str(tank)]
        arguments += ["--duration", repr(float(duration))]
        return _pysph.run_script(interpreter, PYSPH_SCRIPT, arguments)

    return by_subprocess, f"subprocess: {interpreter}"


def _state_energies(scene: Any, fluid: int, xs: Any, vs: Any) -> np.ndarray:
    """``Scene.energy`` (dampstab's meter) of fluid states, the walls at rest in place."""
    out = []
    for x_fluid, v_fluid in zip(xs, vs, strict=True):
        x = np.array(scene.positions, dtype=float)
        v = np.zeros_like(x)
        x[:fluid] = x_fluid
        v[:fluid] = v_fluid
        out.append(scene.energy(x, v))
    return np.array(out)


def column_comparison(
    pysph: dict[str, Any],
    nx: int,
    ny: int,
    tank: int,
    duration: float,
    dampstab_run: Any | None = None,
    *,
    extra_safeties: tuple[float, ...] = (),
) -> tuple[list[Figure], list[str], dict[str, Any]]:
    """Run (or take) dampstab's ``dt="auto"`` column and compare it with PySPH's report.

    ``pysph`` is what :func:`benchmarks.pysph_adaptive.run_pysph` returns;
    ``dampstab_run`` a trajectory of the same column to reuse (tests), else it is
    computed here (safety 0.9, the default). Each of ``extra_safeties`` adds a run
    at that safety and two figures: its steps against PySPH's and its energy gain.
    Returns ``(figures, notes, parameters)``.
    """
    from dampstab.particles import simulate

    scene, par, fluid = column_scene(nx, ny, tank)
    started = time.perf_counter()
    if dampstab_run is None:
        dampstab_run = simulate(
            scene,
            "symplectic_euler",
            dt="auto",
            duration=duration,
            record_every=1,
            raise_on_divergence=False,
        )
    dampstab_s = time.perf_counter() - started
    run = dampstab_run
    notes: list[str] = []
    x0 = np.asarray(scene.positions)[:fluid]
    e_ref = par["mass"] * par["gravity"] * float(np.sum(x0[:, 1]))

    # stability: finite, no divergence, every recorded state inside the tank
    ours_inside = all(pysph_adaptive.inside_container(x[:fluid], par) for x in run.x)
    ours_stable = bool(not run.diverged and np.all(np.isfinite(run.x[-1])) and ours_inside)
    theirs_stable = bool(pysph["stable"])

    # energy: both with dampstab's meter on the recorded states
    ours_e = np.asarray(run.energy, dtype=float)
    theirs_x = np.asarray(pysph["snapshot_x"], dtype=float)
    theirs_v = np.asarray(pysph["snapshot_v"], dtype=float)
    theirs_e = _state_energies(scene, fluid, theirs_x, theirs_v)

    def total(series: list[dict[str, float]]) -> np.ndarray:
        return np.array([e["kinetic"] + e["gravity"] + e["internal"] for e in series])

    own_snapshots = total(pysph["snapshot_energy"])
    meter_difference = float(
        np.max(np.abs((own_snapshots - own_snapshots[0]) - (theirs_e - theirs_e[0]))) / e_ref
    )
    every_step = total(pysph["energy"])  # PySPH's energy after every step (same meter, above)
    ours_gain = float(np.max(ours_e - ours_e[0]) / e_ref)
    theirs_gain = float(np.max(every_step - every_step[0]) / e_ref)
    ours_change = float((ours_e[-1] - ours_e[0]) / e_ref)
    theirs_change = float((every_step[-1] - every_step[0]) / e_ref)
    gain_step = int(np.argmax(ours_e - ours_e[0]))
    gain_t = float(run.t[gain_step])

    # the final state: centroid, front, free-surface height of the fluid
    ours_final = np.asarray(run.x[-1])[:fluid]
    theirs_final = np.asarray(pysph["final_positions"], dtype=float)
    c0 = x0.mean(axis=0)
    c_ours, c_theirs = ours_final.mean(axis=0), theirs_final.mean(axis=0)
    travel = float(np.linalg.norm(c_theirs - c0))
    centroid = float(np.linalg.norm(c_ours - c_theirs)) / travel if travel > 0 else math.inf
    front_ours, front_theirs = float(ours_final[:, 0].max()), float(theirs_final[:, 0].max())
    top_ours = float(np.percentile(ours_final[:, 1], 95))
    top_theirs = float(np.percentile(theirs_final[:, 1], 95))

    # the same equations: a(x, v) at PySPH's final state (pressure, viscosity, walls active)
    x_end = np.array(scene.positions, dtype=float)
    v_end = np.zeros_like(x_end)
    x_end[:fluid] = theirs_final
    v_end[:fluid] = np.asarray(pysph["final_velocities"], dtype=float)
    a_ours = (scene.forces(x_end, v_end) / np.asarray(scene.masses)[:, None])[:fluid]
    a_theirs = np.asarray(pysph["final_acceleration"], dtype=float)
    accel = float(np.max(np.abs(a_ours - a_theirs)) / np.max(np.abs(a_theirs)))
    steps_dt = np.asarray(run.steps_dt, dtype=float)
    interior = steps_dt[:-1] if steps_dt.size > 1 else steps_dt  # the last lands on duration
    dt_min, dt_max = float(interior.min()), float(interior.max())

    steps_ratio = pysph["steps"] / run.steps if run.steps else math.inf
    figures = [
        Figure(
            name="column vs PySPH: steps, PySPH / dampstab",
            value=steps_ratio,
            target=1.0,
            note=(
                f"PySPH adaptive CFL {pysph_adaptive.PYSPH_CFL} (EPEC): {pysph['steps']} steps, "
                f"dt {pysph['dt_min']:.3g}..{pysph['dt_max']:.3g}; dampstab auto (symplectic "
                f"Euler): {run.steps} steps, dt {dt_min:.3g}..{dt_max:.3g}, "
                f"{run.reanalyses} analyses; evaluations {pysph['evaluations']} vs {run.steps}"
            ),
        ),
        Figure(
            name="column vs PySPH: max energy gain, dampstab",
            value=ours_gain,
            unit="",
            target=theirs_gain,
            higher_is_better=False,
            note=(
                f"max (E-E0)/E_ref: dampstab {ours_gain:.3g} (t = {gain_t:.3g} s), PySPH "
                f"{theirs_gain:.3g}; final "
                f"(E-E0)/E_ref: dampstab {ours_change:.4g}, PySPH {theirs_change:.4g}"
            ),
        ),
        Figure(
            name="column vs PySPH: centroid difference",
            value=centroid,
            unit="",
            target=CENTROID_TOLERANCE,
            higher_is_better=False,
            note=(
                f"centroid dampstab ({c_ours[0]:.4f}, {c_ours[1]:.4f}) m, PySPH "
                f"({c_theirs[0]:.4f}, {c_theirs[1]:.4f}) m, moved {travel:.4f} m; front "
                f"{front_ours:.4f} vs {front_theirs:.4f} m; 95% height {top_ours:.4f} vs "
                f"{top_theirs:.4f} m"
            ),
        ),
        Figure(
            name="column vs PySPH: a(x, v) difference",
            value=accel,
            unit="",
            target=ACCELERATION_TOLERANCE,
            higher_is_better=False,
            note="max |a_dampstab - a_PySPH| / max |a_PySPH| at PySPH's final state",
        ),
        Figure(
            name="column vs PySPH: both stable",
            value=float(ours_stable and theirs_stable),
            unit="",
            target=1.0,
            note=f"dampstab stable: {ours_stable}, PySPH stable: {theirs_stable}",
        ),
    ]
    if not ours_stable:
        notes.append(f"dampstab's column run was not stable: {run.divergence or 'left the tank'}")
    if not theirs_stable:
        notes.append("PySPH's column run was not stable (non-finite or left the tank)")
    if meter_difference > 1e-9:
        notes.append(
            f"PySPH's own energy and dampstab's meter differ by {meter_difference:.3g} E_ref"
        )
    parameters = {
        "column": [nx, ny, tank],
        "column_duration": duration,
        "column_particles": [fluid, int(scene.n_particles - fluid)],
        "column_pysph_version": pysph.get("pysph_version"),
        "column_pysph_steps": pysph["steps"],
        "column_pysph_evaluations": pysph["evaluations"],
        "column_pysph_dt": [pysph["dt_min"], pysph["dt_max"], pysph["dt_mean"]],
        "column_pysph_wall_s": pysph.get("wall_s"),
        "column_dampstab_steps": run.steps,
        "column_dampstab_reanalyses": run.reanalyses,
        "column_dampstab_dt": [dt_min, dt_max, float(np.mean(interior))],
        "column_dampstab_wall_s": dampstab_s,
        "column_stable": {"dampstab": ours_stable, "pysph": theirs_stable},
        "column_energy_gain": {"dampstab": ours_gain, "pysph": theirs_gain},
        "column_energy_gain_t": gain_t,
        "column_energy_change": {"dampstab": ours_change, "pysph": theirs_change},
        "column_energy_reference_J": e_ref,
        "column_energy_meter_difference": meter_difference,
        "column_centroid_m": {"dampstab": c_ours.tolist(), "pysph": c_theirs.tolist()},
        "column_front_m": {"dampstab": front_ours, "pysph": front_theirs},
        "column_height95_m": {"dampstab": top_ours, "pysph": top_theirs},
        "column_acceleration_difference": accel,
    }
    for safety in extra_safeties:
        other = simulate(
            scene,
            "symplectic_euler",
            dt="auto",
            duration=duration,
            safety=safety,
            record_every=1,
            raise_on_divergence=False,
        )
        other_e = np.asarray(other.energy, dtype=float)
        other_gain = float(np.max(other_e - other_e[0]) / e_ref)
        other_change = float((other_e[-1] - other_e[0]) / e_ref)
        other_inside = all(pysph_adaptive.inside_container(x[:fluid], par) for x in other.x)
        other_stable = bool(not other.diverged and other_inside)
        other_final = np.asarray(other.x[-1])[:fluid].mean(axis=0)
        other_centroid = float(np.linalg.norm(other_final - c_theirs)) / travel
        figures.append(
            Figure(
                name=f"column vs PySPH: steps at safety {safety:g}, PySPH / dampstab",
                value=pysph["steps"] / other.steps if other.steps else math.inf,
                target=1.0,
                note=(
                    f"dampstab auto, safety {safety:g}: {other.steps} steps "
                    f"({other.reanalyses} analyses), stable: {other_stable}, centroid "
                    f"difference {other_centroid:.3g} of the travel"
                ),
            )
        )
        figures.append(
            Figure(
                name=f"column vs PySPH: max energy gain at safety {safety:g}, dampstab",
                value=other_gain,
                unit="",
                target=theirs_gain,
                higher_is_better=False,
                note=(
                    f"max (E-E0)/E_ref {other_gain:.3g} (PySPH {theirs_gain:.3g}); final "
                    f"{other_change:.4g} (PySPH {theirs_change:.4g})"
                ),
            )
        )
        parameters[f"column_safety_{safety:g}"] = {
            "steps": other.steps,
            "reanalyses": other.reanalyses,
            "stable": other_stable,
            "energy_gain": other_gain,
            "energy_change": other_change,
            "centroid_difference": other_centroid,
        }
        if not other_stable:
            notes.append(f"dampstab's column at safety {safety:g} was not stable")
    return figures, notes, parameters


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
    parameters: dict[str, Any] = {
        "particles": n,
        "duration": duration,
        "method": "symplectic_euler",
        "safety": 0.9,
        "auto_steps": auto.steps,
        "fixed_steps": fixed_steps,
        "stable_step_shrink": omega_growth,
    }
    figures = [figure]
    notes: list[str] = []
    runner, how = pysph_column_runner()
    if runner is None:
        notes.append(how)
    elif quick:
        notes.append(f"PySPH found ({how}): the column collapse runs in the full mode only")
    else:
        nx, ny, tank = pysph_adaptive.DEFAULT_COLUMN
        column_duration = pysph_adaptive.DEFAULT_DURATION
        try:
            result = runner(nx, ny, tank, column_duration)
            f, n_, p = column_comparison(
                result, nx, ny, tank, column_duration, extra_safeties=(0.5,)
            )
        except Exception as exc:
            notes.append(f"column collapse vs PySPH ({how}): {type(exc).__name__}: {exc}")
        else:
            figures.extend(f)
            notes.extend(n_)
            parameters.update(p)
            parameters["column_pysph_runner"] = how
    return AreaResult(
        area=NAME,
        status="ok" if not notes else "partial",
        notes=tuple(notes),
        parameters=parameters,
        figures=tuple(figures),
        duration_s=time.perf_counter() - start,
    )
