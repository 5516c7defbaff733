"""The PySPH comparison of the simulate benchmark, without PySPH (and with it, when available).

- benchmarks/pysph_block.py builds its problem from the same lattice and scalars as the
  dampstab scene of the benchmark: checked field by field against the SPHForce and Scene;
- the agreement measure and the figures (a fake "PySPH" that returns dampstab's own
  motion, or a perturbed one) and the runner selection (environment variable, errors);
- with DAMPSTAB_PYSPH_PYTHON set: the real PySPH agrees with dampstab to round-off.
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

from benchmarks import _pysph, bench_simulate, pysph_block  # noqa: E402


def test_the_pysph_block_is_the_benchmark_scene():
    side = 5
    scene, par = bench_simulate._sph_block(side)
    positions, wall = pysph_block.block_lattice(side)
    np.testing.assert_array_equal(scene.positions, positions)
    np.testing.assert_array_equal(scene.fixed, wall)
    assert positions.shape == (side * (side + pysph_block.WALL_LAYERS), 2)
    assert np.count_nonzero(~wall) == side * side
    np.testing.assert_array_equal(scene.masses, np.full(len(positions), par["mass"]))
    sph, gravity = scene.force_terms
    assert sph.kernel == "cubic_spline" and sph.eos == "linear"
    assert sph.viscosity_model == "laminar" and sph.viscosity == par["viscosity"]
    assert sph.epsilon == pysph_block.EPSILON and sph.particles is None
    assert sph.h == par["h"] and sph.rest_density == par["rest_density"]
    assert sph.stiffness == par["stiffness"]
    assert sph.sound_speed == pytest.approx(par["sound_speed"], rel=1e-15)
    np.testing.assert_array_equal(
        gravity.evaluate(positions, 0 * positions, scene.masses)[0],
        [0.0, -par["gravity"] * par["mass"]],
    )
    # c = 10 sqrt(2 g H) and the CFL step 0.25 h / c
    assert par["sound_speed"] == pytest.approx(10 * math.sqrt(2 * 9.81 * side * 0.02), rel=1e-15)
    assert par["dt"] == pytest.approx(0.25 * 1.3 * 0.02 / par["sound_speed"], rel=1e-15)


def test_position_agreement():
    initial = np.zeros((3, 2))
    ours = np.array([[0.0, 1.0], [0.5, 0.0], [0.0, -2.0]])
    theirs = ours + np.array([[0.0, 1e-9], [0.0, 0.0], [-3e-9, 0.0]])
    difference, motion = bench_simulate.position_agreement(ours, theirs, initial)
    assert difference == pytest.approx(3e-9, rel=1e-6) and motion == 2.0
    with pytest.raises(ValueError, match="shape"):
        bench_simulate.position_agreement(ours[:2], theirs, initial)


def _fake_pysph(offset: float):
    """A stand-in for PySPH that returns dampstab's own motion (shifted by ``offset``)."""
    from dampstab.particles import simulate

    def runner(side: int, steps: int) -> dict:
        scene, par = bench_simulate._sph_block(side)
        fixed = np.asarray(scene.fixed)
        final = simulate(
            scene,
            "symplectic_euler",
            par["dt"],
            steps * par["dt"],
            record_every=steps,
            max_energy_growth=None,
        ).x[-1][~fixed]
        moving = int(np.count_nonzero(~fixed))
        return {
            "steps": steps,
            "moving": moving,
            "wall_s": 0.01,
            "particle_steps_per_s": moving * steps / 0.01,
            "final_positions": (final + offset).tolist(),
            "backend": "fake",
            "use_openmp": False,
            "pysph_version": "fake",
        }

    return runner


@pytest.mark.parametrize(("offset", "agrees"), [(0.0, True), (1e-4, False)])
def test_the_comparison_figures(offset, agrees):
    scene, par = bench_simulate._sph_block(4)
    timings, figures, notes, parameters = bench_simulate._compare_with_pysph(
        scene, par, 4, 3, 2, _fake_pysph(offset), "fake"
    )
    by_name = {f.name: f for f in figures}
    ratio = by_name["SPH block [symplectic_euler] vs PySPH"]
    agreement = by_name["SPH block vs PySPH: position difference"]
    assert ratio.value > 0 and len(timings) == 2
    assert agreement.met is agrees and (agreement.value == 0.0) is agrees
    # a ratio between codes that computed different motions carries no target
    assert (ratio.target == 1.0) is agrees and bool(notes) is not agrees
    assert parameters["pysph_runner"] == "fake"


def test_the_runner_reports_why_it_cannot_run(monkeypatch, tmp_path):
    if bench_simulate.importlib.util.find_spec("pysph") is not None:
        pytest.skip("PySPH is importable here")
    monkeypatch.delenv(_pysph.PYSPH_PYTHON_VARIABLE, raising=False)
    runner, why = bench_simulate._pysph_runner()
    assert runner is None and _pysph.PYSPH_PYTHON_VARIABLE in why
    monkeypatch.setenv(_pysph.PYSPH_PYTHON_VARIABLE, str(tmp_path / "no-python"))
    runner, why = bench_simulate._pysph_runner()
    assert runner is None and "not an executable file" in why
    # an interpreter without PySPH: the script fails, and the error says so
    monkeypatch.setenv(_pysph.PYSPH_PYTHON_VARIABLE, sys.executable)
    runner, how = bench_simulate._pysph_runner()
    assert runner is not None and how.startswith("subprocess")
    with pytest.raises(RuntimeError, match="pysph_block.py exited 1.*pysph"):
        runner(2, 1)


def test_the_pysph_script_needs_numpy_only_to_import():
    code = (
        "import sys; sys.modules['pysph'] = None; import benchmarks.pysph_block as b; "
        "print(b.block_lattice(2)[1].sum())"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(2 * pysph_block.WALL_LAYERS)


@pytest.mark.skipif(
    not os.environ.get(_pysph.PYSPH_PYTHON_VARIABLE),
    reason=f"{_pysph.PYSPH_PYTHON_VARIABLE} not set (PySPH is optional)",
)
def test_pysph_computes_the_same_motion():
    runner, how = bench_simulate._pysph_runner()
    assert runner is not None, how
    scene, par = bench_simulate._sph_block(6)
    _, figures, notes, _ = bench_simulate._compare_with_pysph(scene, par, 6, 20, 1, runner, how)
    agreement = {f.name: f for f in figures}["SPH block vs PySPH: position difference"]
    assert agreement.met, (agreement.value, notes)
