"""Issue 19: the trade-off is deterministic (no clock decides) and its scene prediction is exact.

* Determinism: the same trade-off runs three times, in-process with the real clocks
  (tests/_cli.py) and in two subprocesses with ``time.perf_counter``, ``time.monotonic``
  and ``time.time`` replaced (before dampstab is imported) by clocks that jump at random;
  the candidates (everything but the wall-time columns) and the recommendation of the
  ``--json`` documents must be identical.
* Exactness: on an affine scene with non-modal damping the predicted error equals the
  error of the method's linear recurrence written out here against the exact solution
  from ``scipy.integrate.solve_ivp`` at tight tolerances (both independent of dampstab's
  prediction code).
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import scipy.integrate
from _cli import run_main

from dampstab.particles import AnchorSprings, Gravity, Scene, Springs
from dampstab.workprecision import tradeoff

NOISY_CLOCK = textwrap.dedent(
    """
    import random, sys, time
    random.seed({seed})
    _real = {{name: getattr(time, name) for name in ("perf_counter", "monotonic", "time")}}
    _offset = [0.0]

    def _noisy(name):
        def clock():
            _offset[0] += random.choice([0.0, 1e-3, 0.5, 30.0]) * random.random()
            return _real[name]() + _offset[0]
        return clock

    for _name in _real:
        setattr(time, _name, _noisy(_name))
    """
)

RUN = textwrap.dedent(
    """
    import sys
    from dampstab.cli import main
    sys.exit(main(["tradeoff", *sys.argv[1:]]))
    """
)

#: The JSON fields of a candidate that depend on the clock (reported, never used).
CLOCK_FIELDS = ("seconds_per_simulated_second",)


def run_tradeoff(args: list[str], seed: int | None) -> dict:
    """``dampstab tradeoff *args --json``: in-process with the real clocks (``seed`` None),
    else in a subprocess whose clocks jump at random (seeded) from before the imports."""
    if seed is None:
        proc = run_main("tradeoff", *args)
    else:
        code = NOISY_CLOCK.format(seed=seed) + RUN
        proc = subprocess.run(
            [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=600
        )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def without_clock(doc: dict) -> dict:
    def strip(candidate):
        if candidate is None:
            return None
        return {k: v for k, v in candidate.items() if k not in CLOCK_FIELDS}

    return {
        "candidates": [strip(c) for c in doc["candidates"]],
        "recommended": strip(doc["recommended"]),
        "reason": doc["reason"],
        "not_run": doc["not_run"],
        "notes": doc["notes"],
        "reference": doc["reference"],
    }


def cloth_file(tmp_path) -> str:
    from dampstab.particles import grid

    path = tmp_path / "cloth.toml"
    grid(4, 4, k=50.0, c=0.2, gravity=[0.0, -9.81, 0.0], drag=0.1).save(path)
    return str(path)


@pytest.mark.parametrize("kind", ["linear", "scene"])
def test_the_same_tradeoff_under_noisy_clocks_gives_the_same_answer(tmp_path, kind):
    if kind == "linear":
        args = [
            "--ax",
            "-4",
            "--av",
            "-0.4",
            "--tol",
            "1e-4",
            "--methods",
            "rk4,verlet,trapezoidal,newmark_linear",
            "--json",
        ]
    else:
        args = [
            cloth_file(tmp_path),
            "--tol",
            "1e-3",
            "--duration",
            "4",
            "--methods",
            "rk4,heun,verlet,trapezoidal",
            "--json",
        ]
    docs = [run_tradeoff(args, seed) for seed in (None, 1, 2)]
    plain, *noisy = (without_clock(d) for d in docs)
    assert plain["recommended"] is not None, plain["reason"]
    for other in noisy:
        assert other == plain
    # the noisy clocks did reach the reported wall times (so they were in effect)
    assert docs[1]["candidates"] != docs[0]["candidates"] or kind == "scene"


def test_library_and_cli_agree(tmp_path):
    path = cloth_file(tmp_path)
    doc = run_tradeoff(
        [path, "--tol", "1e-3", "--duration", "4", "--methods", "rk4,heun,verlet", "--json"], None
    )
    result = tradeoff(path, tol=1e-3, duration=4.0, methods=["rk4", "heun", "verlet"])
    rec = result.recommended
    assert (rec.method, rec.steps) == (doc["recommended"]["method"], doc["recommended"]["steps"])
    assert rec.measured_error == doc["recommended"]["measured_error"]
    for cand in doc["candidates"]:
        if cand["verified"]:
            assert cand["predicted_error"] is not None and cand["measured_error"] is not None


# ---------------------------------------------------------------------------
# the prediction is exact on an affine scene with non-modal damping


def affine_non_modal_scene():
    """Three particles in 1-D on zero-rest-length springs, a dashpot on one, gravity."""
    positions = np.array([[0.4], [-0.1], [0.2]])
    velocities = np.array([[0.0], [0.3], [-0.2]])
    masses = np.array([1.0, 2.0, 1.5])
    springs = Springs([[0, 1], [1, 2]], k=[3.0, 5.0], rest_length=0.0, c=[0.1, 0.0])
    anchors = AnchorSprings([0, 2], [0.0], k=[2.0, 4.0], c=[0.6, 0.0])
    scene = Scene(
        positions, masses, [springs, anchors, Gravity(np.array([-1.0]))], velocities=velocities
    )
    return scene, positions.ravel(), velocities.ravel(), masses


def linear_matrices(scene):
    problem = scene.problem()
    q0, u0 = problem.initial_state()
    f_x, f_v = problem.jacobians(q0, u0, exact=True)
    a_x = f_x.toarray() / problem.mass[:, None]
    a_v = f_v.toarray() / problem.mass[:, None]
    b = problem.acceleration(q0, u0) - a_x @ q0 - a_v @ u0  # a(q, u) = a_x q + a_v u + b
    return a_x, a_v, b, q0, u0


def velocity_verlet_positions(a_x, a_v, b, q0, u0, dt, steps):
    """Central difference (γ = 1/2, β = 0) written out: x' = x + h v + h²/2 a,
    v' = v + h/2 (a + a'), a' = a(x', v') solved for the implicit velocity term."""
    n = q0.size
    accel = a_x @ q0 + a_v @ u0 + b
    x, v, out = q0.copy(), u0.copy(), [q0.copy()]
    matrix = np.eye(n) - 0.5 * dt * a_v
    for _ in range(steps):
        x_new = x + dt * v + 0.5 * dt * dt * accel
        v_pred = v + 0.5 * dt * accel
        accel = np.linalg.solve(matrix, a_x @ x_new + a_v @ v_pred + b)
        x, v = x_new, v_pred + 0.5 * dt * accel
        out.append(x.copy())
    return np.array(out)


def rk4_positions(a_x, a_v, b, q0, u0, dt, steps):
    n = q0.size
    jac = np.block([[np.zeros((n, n)), np.eye(n)], [a_x, a_v]])
    force = np.concatenate([np.zeros(n), b])
    z, out = np.concatenate([q0, u0]), [q0.copy()]
    for _ in range(steps):
        k1 = jac @ z + force
        k2 = jac @ (z + 0.5 * dt * k1) + force
        k3 = jac @ (z + 0.5 * dt * k2) + force
        k4 = jac @ (z + dt * k3) + force
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(z[:n].copy())
    return np.array(out)


@pytest.mark.parametrize(
    "method, recurrence",
    [("central_difference", velocity_verlet_positions), ("rk4", rk4_positions)],
)
def test_non_modal_affine_scene_prediction_equals_the_recurrence_against_solve_ivp(
    method, recurrence
):
    scene, *_ = affine_non_modal_scene()
    duration, dt = 6.0, 6.0 / 48
    result = tradeoff(scene, methods=[method], steps=[dt], duration=duration)
    assert result.prediction == "whole system"
    (cand,) = result.candidates
    a_x, a_v, b, q0, u0 = linear_matrices(scene)
    n = q0.size
    jac = np.block([[np.zeros((n, n)), np.eye(n)], [a_x, a_v]])
    force = np.concatenate([np.zeros(n), b])
    fine = np.linspace(0.0, duration, 8193)
    exact = scipy.integrate.solve_ivp(
        lambda t, z: jac @ z + force,
        (0.0, duration),
        np.concatenate([q0, u0]),
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        t_eval=fine,
        dense_output=True,
    )
    scale = np.max(np.abs(exact.y[:n].T - q0))  # 1-D: |.| per particle
    t = dt * np.arange(cand.steps + 1)
    numeric = recurrence(a_x, a_v, b, q0, u0, dt, cand.steps)
    independent = np.max(np.abs(numeric - exact.sol(t)[:n].T)) / scale
    assert cand.predicted_error == pytest.approx(independent, rel=1e-6)
    # and the run agrees with both (an affine scene: the reference run is converged)
    assert cand.measured_error == pytest.approx(independent, rel=1e-4)
