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

**PySPH on the same problem.** PySPH is optional and never a dependency. Where
``import pysph`` works in this process, or the environment variable
``DAMPSTAB_PYSPH_PYTHON`` names an interpreter that has it (PySPH needs numpy < 2
and Cython 0.29, so it usually lives in a virtual environment of its own), the
full run also steps the SPH block in PySPH (:mod:`benchmarks.pysph_block`: the
same particles, kernel, equation of state, viscosity, time step and number of
steps), interleaved with dampstab's run, repeat by repeat. It reports

* ``SPH block [symplectic_euler] vs PySPH``: dampstab's particle-steps/s over
  PySPH's, the median of the per-repeat ratios (target 1: at least as fast);
* ``SPH block vs PySPH: position difference``: ``max |x_dampstab - x_PySPH|``
  over the fluid after the same steps, relative to the largest displacement
  ``max |x_N - x_0|`` (target ``1e-9``; it comes out at round-off, ~1e-14): this
  is what makes it the same problem. If it fails the ratio loses its target.

Otherwise, and in the quick mode (which must stay seconds), a note says why the
comparison did not run.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import _pysph, pysph_block
from benchmarks._timing import AreaResult, Figure, Timing, time_call

NAME = "simulate"
TITLE = "simulator throughput"

#: the PySPH side of the comparison, run by that interpreter
PYSPH_SCRIPT = Path(__file__).resolve().with_name("pysph_block.py")
#: max |x_dampstab - x_PySPH| / max |x_N - x_0| for "the same motion" (round-off is ~1e-14)
AGREEMENT_TOLERANCE = 1e-9

#: interleaved (dampstab, PySPH) repeats of the comparison (a PySPH subprocess costs ~2 s)
PYSPH_REPEATS = 5

PySPHRunner = Callable[[int, int], dict[str, Any]]


def _cloth(side: int) -> Any:
    from dampstab.particles import grid

    return grid(side, side, k=400.0, c=0.2, mass=0.01, spacing=0.05, gravity=[0.0, 0.0, -9.81])


def _sph_block(side: int) -> tuple[Any, dict[str, float]]:
    """The SPH block scene and its parameters (from :mod:`benchmarks.pysph_block`).

    One definition of the problem serves both codes: PySPH's side builds its
    particle arrays from the same :func:`~benchmarks.pysph_block.block_lattice`.
    """
    from dampstab.particles import Gravity, Scene
    from dampstab.sph import SPHForce

    positions, wall = pysph_block.block_lattice(side)
    par = pysph_block.block_parameters(side)
    force = SPHForce.with_sound_speed(
        par["h"],
        par["rest_density"],
        par["sound_speed"],
        eos="linear",
        viscosity=par["viscosity"],
        name="water",
    )
    scene = Scene(
        positions,
        par["mass"],
        [force, Gravity([0.0, -par["gravity"]])],
        fixed=np.flatnonzero(wall),
    )
    return scene, par


def _pysph_runner() -> tuple[PySPHRunner | None, str]:
    """How this run can reach PySPH: ``(runner, description)``, or ``(None, why not)``.

    In this process if ``pysph`` is importable; otherwise through the interpreter
    named by ``DAMPSTAB_PYSPH_PYTHON`` (a subprocess per call: PySPH's numpy and
    Cython need not match dampstab's).
    """
    if importlib.util.find_spec("pysph") is not None:

        def in_process(side: int, steps: int) -> dict[str, Any]:
            # PySPH's code generation talks on stdout, which carries the benchmark's table
            with contextlib.redirect_stdout(sys.stderr):
                return pysph_block.run_pysph(side, steps, repeats=1)

        return in_process, "in-process"
    interpreter, why = _pysph.interpreter("the 'SPH >= PySPH' comparison")
    if interpreter is None:
        return None, why

    def by_subprocess(side: int, steps: int) -> dict[str, Any]:
        arguments = ["--side", str(side), "--steps", str(steps), "--repeats", "1"]
        return _pysph.run_script(interpreter, PYSPH_SCRIPT, arguments)

    return by_subprocess, f"subprocess: {interpreter}"


def position_agreement(
    ours: np.ndarray, theirs: np.ndarray, initial: np.ndarray
) -> tuple[float, float]:
    """``(max |ours - theirs|, max |ours - initial|)`` over the fluid particles.

    Parameters
    ----------
    ours, theirs, initial : array_like, shape (n, d)
        Final positions from dampstab and PySPH, and the initial positions.

    Returns
    -------
    difference, motion : float
        The largest coordinate difference between the two codes, and the largest
        coordinate displacement in dampstab's run: ``difference / motion`` is the
        relative disagreement of the two motions.
    """
    ours, theirs, initial = (np.asarray(a, dtype=float) for a in (ours, theirs, initial))
    if ours.shape != theirs.shape or ours.shape != initial.shape:
        raise ValueError(
            f"position arrays differ in shape: {ours.shape}, {theirs.shape}, {initial.shape}"
        )
    return float(np.max(np.abs(ours - theirs))), float(np.max(np.abs(ours - initial)))


def _compare_with_pysph(
    block: Any,
    par: dict[str, float],
    side: int,
    steps: int,
    repeats: int,
    runner: PySPHRunner,
    how: str,
) -> tuple[list[Timing], list[Figure], list[str], dict[str, Any]]:
    """dampstab and PySPH on the SPH block, interleaved per repeat; the ratio and the agreement."""
    from dampstab.particles import simulate

    fixed = np.asarray(block.fixed, dtype=bool)  # the scene's pinned-particle mask
    moving = int(np.count_nonzero(~fixed))
    initial = np.asarray(block.positions, dtype=float)[~fixed]
    dt = par["dt"]
    ours_s: list[float] = []
    theirs_s: list[float] = []
    ratios: list[float] = []
    final_ours = final_theirs = initial
    result: dict[str, Any] = {}
    for _ in range(repeats):
        start = time.perf_counter()
        trajectory = simulate(
            block, "symplectic_euler", dt, steps * dt, record_every=steps, max_energy_growth=None
        )
        ours_s.append(time.perf_counter() - start)
        result = runner(side, steps)
        if int(result["steps"]) != steps or int(result["moving"]) != moving:
            raise RuntimeError(
                f"PySPH ran {result['steps']} steps of {result['moving']} particles, "
                f"expected {steps} of {moving}"
            )
        theirs_s.append(float(result["wall_s"]))
        ratios.append((moving * steps / ours_s[-1]) / float(result["particle_steps_per_s"]))
        final_ours = np.asarray(trajectory.x[-1])[~fixed]
        final_theirs = np.asarray(result["final_positions"], dtype=float)
    difference, motion = position_agreement(final_ours, final_theirs, initial)
    relative = difference / motion if motion > 0 else math.inf
    agrees = relative <= AGREEMENT_TOLERANCE
    q1, median, q3 = (float(q) for q in np.percentile(ratios, [25, 50, 75]))
    label = f"{steps} steps, {moving} moving particles"
    timings = [
        Timing(
            f"SPH block: dampstab symplectic_euler, {label} (interleaved with PySPH)",
            moving * steps,
            statistics.median(ours_s),
            *np.percentile(ours_s, [25, 75]).tolist(),
            repeats,
        ),
        Timing(
            f"SPH block: PySPH {result.get('pysph_version', '?')} EulerIntegrator, {label}",
            moving * steps,
            statistics.median(theirs_s),
            *np.percentile(theirs_s, [25, 75]).tolist(),
            repeats,
        ),
    ]
    openmp = "OpenMP on" if result.get("use_openmp") else "serial, OpenMP off"
    ratio_note = (
        "dampstab particle-steps/s / PySPH particle-steps/s, median of interleaved repeats; "
        f"PySPH {result.get('backend', '?')} backend ({openmp}), timed over Integrator.step only"
    )
    if not agrees:
        ratio_note += (
            f"; NOT the same motion (relative position difference {relative:.2g} > "
            f"{AGREEMENT_TOLERANCE:g}): no target"
        )
    figures = [
        Figure(
            "SPH block [symplectic_euler] vs PySPH",
            median,
            "x",
            q1,
            q3,
            1.0 if agrees else None,
            True,
            ratio_note,
        ),
        Figure(
            "PySPH SPH block particle-steps/s",
            moving * steps / statistics.median(theirs_s),
            "1/s",
            note=f"dt = {dt:.3g}, {label}; {openmp}",
        ),
        Figure(
            "SPH block vs PySPH: position difference",
            relative,
            "x",
            target=AGREEMENT_TOLERANCE,
            higher_is_better=False,
            note=(
                f"max |x_dampstab - x_PySPH| = {difference:.3g} m over the fluid after {steps} "
                f"steps, relative to the largest displacement {motion:.3g} m"
            ),
        ),
    ]
    notes = [] if agrees else [f"PySPH's motion differs from dampstab's: {ratio_note}"]
    parameters = {
        "pysph_runner": how,
        "pysph_version": result.get("pysph_version"),
        "pysph_backend": result.get("backend"),
        "pysph_use_openmp": result.get("use_openmp"),
        "pysph_omp_num_threads": result.get("omp_num_threads"),
        "pysph_steps": steps,
        "pysph_position_difference_m": difference,
        "pysph_motion_m": motion,
    }
    return timings, figures, notes, parameters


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
        from dampstab.particles import simulate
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
        block, sph_parameters = _sph_block(sph_side)
    except ImportError as exc:
        notes.append(f"SPH not importable: {exc}")
        block = None
    if block is not None:
        dt_cfl = sph_parameters["dt"]  # the CFL rule dt = C h / c, C = 0.25
        parameters["sph_dt"] = dt_cfl
        try:  # one untimed step (builds the Verlet list)
            simulate(block, "symplectic_euler", dt_cfl, dt_cfl, max_energy_growth=None)
        except Exception as exc:
            notes.append(f"SPH warm-up step: {type(exc).__name__}: {exc}")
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
    runner, how = _pysph_runner()
    if runner is None:
        notes.append(how)
    elif quick:
        notes.append(f"PySPH found ({how}): the comparison runs in the full mode only")
    elif block is not None:
        try:
            t, f, n, p = _compare_with_pysph(
                block, sph_parameters, sph_side, steps_explicit, PYSPH_REPEATS, runner, how
            )
        except Exception as exc:
            notes.append(f"PySPH comparison ({how}): {type(exc).__name__}: {exc}")
        else:
            timings.extend(t)
            figures.extend(f)
            notes.extend(n)
            parameters.update(p)
    return AreaResult(
        NAME,
        "ok" if not notes else "partial",
        tuple(notes),
        parameters,
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
