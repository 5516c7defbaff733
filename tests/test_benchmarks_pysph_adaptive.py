"""The column collapse of the adaptive benchmark against PySPH's adaptive step (issue 22).

- benchmarks/pysph_adaptive.py builds its problem from the same lattice and scalars as
  the dampstab scene of bench_adaptive: checked field by field;
- its numpy energy is dampstab's meter (Scene.energy) up to a constant;
- the comparison's figures on a fake "PySPH" made of dampstab's own fixed-step motion;
- the runner says why it cannot run (no PySPH), the script needs numpy only to import;
- with DAMPSTAB_PYSPH_PYTHON set: the real PySPH, the same accelerations, dampstab
  takes fewer steps and both runs stay stable.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks import _pysph, bench_adaptive, pysph_adaptive  # noqa: E402

COLUMN = (3, 6, 9)


def test_the_pysph_column_is_the_benchmark_scene():
    nx, ny, tank = COLUMN
    scene, par, fluid = bench_adaptive.column_scene(nx, ny, tank)
    fluid_x, wall_x = pysph_adaptive.column_lattice(nx, ny, tank)
    assert fluid == nx * ny == len(fluid_x)
    np.testing.assert_array_equal(scene.positions, np.vstack([fluid_x, wall_x]))
    np.testing.assert_array_equal(np.flatnonzero(scene.fixed), np.arange(fluid, scene.n_particles))
    np.testing.assert_array_equal(scene.masses, np.full(scene.n_particles, par["mass"]))
    # three layers of wall under and beside the tank, up to two rows above the column
    layers = pysph_adaptive.WALL_LAYERS
    assert len(wall_x) == (tank + 2 * layers) * (ny + 2 + layers) - tank * (ny + 2)
    assert pysph_adaptive.inside_container(fluid_x, par)
    assert not np.any([pysph_adaptive.inside_container(w[None], par) for w in wall_x])
    sph, gravity = scene.force_terms
    assert sph.kernel == "cubic_spline" and sph.eos == "tait" and sph.exponent == 7.0
    assert sph.viscosity_model == "laminar" and sph.viscosity == par["viscosity"] == 0.1
    assert sph.clamp_negative_pressure and sph.particles is None
    assert sph.epsilon == pysph_adaptive.EPSILON
    assert sph.h == par["h"] == 1.3 * pysph_adaptive.SPACING
    assert sph.stiffness == par["stiffness"]
    assert sph.sound_speed == pytest.approx(par["sound_speed"], rel=1e-15)
    assert par["sound_speed"] == pytest.approx(10 * math.sqrt(2 * 9.81 * ny * 0.02), rel=1e-15)
    assert par["cfl_dt"] == pytest.approx(0.3 * par["h"] / par["sound_speed"], rel=1e-15)
    np.testing.assert_array_equal(
        gravity.evaluate(scene.positions, 0 * scene.positions, scene.masses)[0],
        [0.0, -par["gravity"] * par["mass"]],
    )


def test_the_numpy_energy_is_dampstabs_meter():
    nx, ny, tank = COLUMN
    scene, par, fluid = bench_adaptive.column_scene(nx, ny, tank)
    fluid_x, wall_x = pysph_adaptive.column_lattice(nx, ny, tank)
    rng = np.random.default_rng(3)
    states = [(fluid_x, np.zeros_like(fluid_x))]
    for scale in (0.05, 0.2):  # compressed and stretched states, moving
        x = fluid_x * (1 - scale) + scale * 0.3 * pysph_adaptive.SPACING * rng.standard_normal(
            fluid_x.shape
        )
        states.append((x, rng.standard_normal(fluid_x.shape)))
    ours = bench_adaptive._state_energies(scene, fluid, *zip(*states, strict=True))
    theirs = []
    for x, v in states:
        e = pysph_adaptive.column_energy(x, v, wall_x, par)
        theirs.append(e["kinetic"] + e["gravity"] + e["internal"])
    theirs = np.array(theirs)
    scale = par["mass"] * par["gravity"] * np.sum(fluid_x[:, 1])
    np.testing.assert_allclose((ours - ours[0]) / scale, (theirs - theirs[0]) / scale, atol=1e-12)
    # the states above compress the fluid: the internal energy is in the comparison
    assert any(
        pysph_adaptive.column_energy(x, v, wall_x, par)["internal"] > 1e-3 * scale
        for x, v in states
    )
    np.testing.assert_allclose(
        pysph_adaptive.column_densities(scene.positions, par),
        scene.force_terms[0].densities(scene.positions, scene.masses),
        rtol=1e-13,
    )


def _fake_pysph(nx: int, ny: int, tank: int, duration: float) -> dict:
    """A stand-in for PySPH's report: dampstab's own motion at PySPH's first CFL step."""
    from dampstab.particles import simulate

    scene, par, fluid = bench_adaptive.column_scene(nx, ny, tank)
    _, wall_x = pysph_adaptive.column_lattice(nx, ny, tank)
    run = simulate(scene, "symplectic_euler", par["cfl_dt"], duration, max_energy_growth=None)
    xs = [x[:fluid] for x in run.x]
    vs = [v[:fluid] for v in run.v]
    energies = [
        pysph_adaptive.column_energy(x, v, wall_x, par) for x, v in zip(xs, vs, strict=True)
    ]
    final_a = scene.forces(run.x[-1], run.v[-1])[:fluid] / par["mass"]
    dts = np.full(run.steps, par["cfl_dt"])
    return {
        "pysph_version": "fake",
        "steps": run.steps,
        "evaluations": 2 * run.steps + 1,
        "dt_min": float(dts.min()),
        "dt_max": float(dts.max()),
        "dt_mean": float(dts.mean()),
        "snapshot_x": xs,
        "snapshot_v": vs,
        "snapshot_energy": energies,
        "energy": energies,
        "final_positions": xs[-1],
        "final_velocities": vs[-1],
        "final_acceleration": final_a,
        "stable": True,
        "wall_s": 0.0,
    }


def test_the_comparison_figures_on_a_fake_pysph():
    nx, ny, tank = COLUMN
    duration = 0.03
    fake = _fake_pysph(nx, ny, tank, duration)
    figures, notes, parameters = bench_adaptive.column_comparison(
        fake, nx, ny, tank, duration, extra_safeties=(0.5,)
    )
    by_name = {f.name: f for f in figures}
    steps = by_name["column vs PySPH: steps, PySPH / dampstab"]
    assert steps.value == fake["steps"] / parameters["column_dampstab_steps"]
    assert steps.met  # the stable step of the column is several CFL steps
    # the fake's accelerations are dampstab's: round-off; its energies are the meter's
    assert by_name["column vs PySPH: a(x, v) difference"].value < 1e-12
    assert parameters["column_energy_meter_difference"] < 1e-12
    assert by_name["column vs PySPH: both stable"].value == 1.0
    assert "column vs PySPH: steps at safety 0.5, PySPH / dampstab" in by_name
    assert "column vs PySPH: max energy gain at safety 0.5, dampstab" in by_name
    assert parameters["column_safety_0.5"]["steps"] > parameters["column_dampstab_steps"]
    assert not notes, notes


def test_the_runner_reports_why_it_cannot_run(monkeypatch, tmp_path):
    if bench_adaptive.importlib.util.find_spec("pysph") is not None:
        pytest.skip("PySPH is importable here")
    monkeypatch.delenv(_pysph.PYSPH_PYTHON_VARIABLE, raising=False)
    runner, why = bench_adaptive.pysph_column_runner()
    assert runner is None and _pysph.PYSPH_PYTHON_VARIABLE in why
    monkeypatch.setenv(_pysph.PYSPH_PYTHON_VARIABLE, str(tmp_path / "no-python"))
    runner, why = bench_adaptive.pysph_column_runner()
    assert runner is None and "not an executable file" in why
    # an interpreter without PySPH: the script fails, and the error says so
    monkeypatch.setenv(_pysph.PYSPH_PYTHON_VARIABLE, sys.executable)
    runner, how = bench_adaptive.pysph_column_runner()
    assert runner is not None and how.startswith("subprocess")
    with pytest.raises(RuntimeError, match="pysph_adaptive.py exited 1.*pysph"):
        runner(2, 2, 4, 0.01)


def test_the_pysph_script_needs_numpy_only_to_import():
    code = (
        "import sys; sys.modules['pysph'] = None; import benchmarks.pysph_adaptive as b; "
        "print(len(b.column_lattice(2, 3, 4)[0]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "6"


@pytest.mark.skipif(
    not os.environ.get(_pysph.PYSPH_PYTHON_VARIABLE),
    reason=f"{_pysph.PYSPH_PYTHON_VARIABLE} not set (PySPH is optional)",
)
def test_pysph_adaptive_column_side_by_side():
    runner, how = bench_adaptive.pysph_column_runner()
    assert runner is not None, how
    nx, ny, tank = pysph_adaptive.DEFAULT_COLUMN
    duration = 0.1
    result = runner(nx, ny, tank, duration)
    assert result["t_end"] == pytest.approx(duration, rel=1e-9)
    figures, notes, parameters = bench_adaptive.column_comparison(result, nx, ny, tank, duration)
    by_name = {f.name: f for f in figures}
    # the same equations (PySPH's final state through dampstab's force)
    assert by_name["column vs PySPH: a(x, v) difference"].met, parameters
    # dampstab's dt="auto" takes fewer steps than PySPH's adaptive CFL step
    assert parameters["column_dampstab_steps"] < parameters["column_pysph_steps"], parameters
    # both stable: finite, every fluid particle inside the tank
    assert parameters["column_stable"] == {"dampstab": True, "pysph": True}, notes
    assert parameters["column_energy_meter_difference"] < 1e-9
    # PySPH's adaptive step is its CFL step: 0.3 h / (c + ...) <= 0.3 h / c
    par = pysph_adaptive.column_parameters(nx, ny, tank)
    assert result["dt_max"] <= par["cfl_dt"] * (1 + 1e-12)
