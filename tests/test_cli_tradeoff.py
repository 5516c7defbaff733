"""``dampstab tradeoff``: table, --json, recommendation (in-process, tests/_cli.py) and bad
input (as a process, forked from a started interpreter, tests/_forked.py: the exit status
and the one line of the real process)."""

from __future__ import annotations

import json
import math
import subprocess
import textwrap

import numpy as np
import pytest
import scipy.linalg
from _cli import run_main
from _forked import run_forked

QUICK = ["--repeats", "1", "--max-steps", "512"]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return run_main("tradeoff", *args)


def run_process(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked("tradeoff", *args, timeout=timeout)


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("dampstab tradeoff: error:"), lines[0]
    assert "Traceback" not in proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_json_output_has_the_documented_keys_and_a_recommendation_meeting_tol():
    proc = run(
        "--ax",
        "-4",
        "--av",
        "-0.4",
        "--x0",
        "0.5",
        "--v0",
        "1",
        "--tol",
        "1e-3",
        "--methods",
        "rk4,symplectic_euler",
        "--json",
        *QUICK,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # quiet with --json (no progress bar)
    doc = json.loads(proc.stdout)
    assert {"candidates", "recommended", "reason", "tol", "duration"} <= set(doc)
    assert doc["candidates"]
    for cand in doc["candidates"]:
        assert {
            "method",
            "dt",
            "predicted_error",
            "measured_error",
            "seconds_per_simulated_second",
            "force_evaluations",
        } <= set(cand)
        assert cand["method"] in ("rk4", "symplectic_euler")
    # sorted by the model work (counted operations), which is what ranks them
    costs = [c["work_per_simulated_second"] for c in doc["candidates"]]
    assert costs == sorted(costs)
    for cand in doc["candidates"]:  # every candidate of a linear system is run
        assert cand["verified"] and cand["status"] == "ok"
        assert set(cand["counts"]) == {
            "force_evaluations",
            "jacobian_assemblies",
            "factorizations",
            "solves",
        }
    rec = doc["recommended"]
    assert rec is not None, doc["reason"]
    assert rec["measured_error"] <= 1e-3 and rec["stable"]
    # re-run the recommendation independently: step it here, exact solution by expm
    from dampstab import integrators

    integrator = integrators.get(rec["method"], **rec["params"])
    problem = integrators.LinearOscillator(-4.0, -0.4)
    state = integrator.start(problem, np.asarray(0.5), np.asarray(1.0), rec["dt"])
    a = np.array([[0.0, 1.0], [-4.0, -0.4]])
    exact_step = scipy.linalg.expm(a * rec["dt"])
    exact = np.array([0.5, 1.0])
    worst = 0.0
    for _ in range(rec["steps"]):
        state = integrator.step(problem, state, rec["dt"])
        exact = exact_step @ exact
        worst = max(worst, abs(float(integrator.unpack(state)[0]) - exact[0]))
    fine_step = scipy.linalg.expm(a * doc["duration"] / 2048)
    z, scale = np.array([0.5, 1.0]), 0.5
    for _ in range(2048):
        z = fine_step @ z
        scale = max(scale, abs(z[0]))
    assert worst / scale <= 1e-3 * (1 + 1e-4)


def test_table_sorted_by_cost_then_the_recommendation():
    proc = run("--ax", "-1", "--av", "-0.1", "--tol", "1e-2", "--methods", "heun,verlet", *QUICK)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    header = lines[0].split()
    assert header[:5] == ["method", "dt", "steps", "predicted", "measured"]
    column = header.index("work/sim-s")
    assert "status" in header and "s/sim-s" in header
    end = lines.index("")
    rows = [line.split() for line in lines[2:end]]
    assert rows and all(r[0] in ("heun", "verlet") for r in rows)
    costs = [float(r[column]) for r in rows]
    assert costs == sorted(costs)
    tail = "\n".join(lines[end:])
    assert "recommended: " in tail and "margin" in tail


def test_no_recommendation_is_null_with_a_reason():
    proc = run(
        "--ax",
        "-4",
        "--av",
        "-0.4",
        "--tol",
        "1e-14",
        "--methods",
        "symplectic_euler",
        "--json",
        "--repeats",
        "1",
        "--max-steps",
        "64",
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["recommended"] is None
    assert "no stable candidate reaches tol" in doc["reason"]


def test_without_tol_the_fastest_stable_choice():
    proc = run("--ax", "-4", "--av", "-0.4", "--methods", "rk4", "--json", *QUICK)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["tol"] is None
    assert doc["recommended"]["method"] == "rk4"
    assert "least work of a stable candidate" in doc["reason"]


def test_explicit_steps_and_an_unstable_one():
    # symplectic Euler on ω = 2 is stable for h < 2/ω = 1
    proc = run(
        "--ax",
        "-4",
        "--av",
        "0",
        "--methods",
        "symplectic_euler",
        "--steps",
        "1.2,0.5,0.1",
        "--duration",
        "3",
        "--tol",
        "1e3",
        "--json",
        "--repeats",
        "1",
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    by_dt = {round(c["dt"], 6): c for c in doc["candidates"]}
    assert set(by_dt) == {1.2, 0.5, 0.1}
    assert by_dt[1.2]["stable"] is False
    assert doc["recommended"]["dt"] != pytest.approx(1.2)
    assert doc["recommended"]["stable"] is True


SCENE = textwrap.dedent(
    """
    dimension = 1

    [particles]
    mass = [1.0, 2.0]
    positions = [[0.3], [-0.2]]
    velocities = [[0.0], [0.4]]

    [[forces]]
    type = "anchor"
    particles = [0, 1]
    point = [0.0]
    k = [1.0, 8.0]
    c = [0.05, 0.1]
    """
)


def test_scene_file(tmp_path):
    path = tmp_path / "anchored.toml"
    path.write_text(SCENE)
    proc = run(
        str(path),
        "--tol",
        "1e-3",
        "--duration",
        "6",
        "--methods",
        "rk4",
        "--json",
        "--repeats",
        "1",
        "--max-steps",
        "256",
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["kind"] == "scene"
    assert doc["reference_error"] <= 1e-5
    rec = doc["recommended"]
    assert rec is not None and rec["measured_error"] <= 1e-3
    ran = [cand for cand in doc["candidates"] if cand["verified"]]
    assert ran and all(
        cand["measured_error"] is None for cand in doc["candidates"] if not cand["verified"]
    )
    for cand in ran:
        # linear scene with modal damping: the modal prediction is exact
        assert math.isclose(
            cand["predicted_error"],
            cand["measured_error"],
            rel_tol=1e-4,
            abs_tol=3 * doc["reference_error"] + 1e-12,
        )
    text = run(
        str(path),
        "--tol",
        "1e-3",
        "--duration",
        "6",
        "--methods",
        "rk4",
        "--repeats",
        "1",
        "--max-steps",
        "256",
    )
    assert text.returncode == 0 and "reference: rk4" in text.stdout


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["--ax", "-1", "--av", "0", "--tol", "0"], ["--tol", "> 0"]),
        (["--ax", "-1", "--av", "0", "--tol", "-1e-3"], ["--tol"]),
        (["--ax", "-1", "--av", "0", "--tol", "nan"], ["--tol"]),
        (["--ax", "-1", "--av", "0", "--methods", "rk4,nope"], ["nope"]),
        (["--ax", "-1"], ["--ax and --av"]),
        ([], ["no system given"]),
        (["--ax", "-1", "--av", "0", "--steps", "0.1,-1"], ["steps"]),
        (["--ax", "-1", "--av", "0", "--duration", "0"], ["duration"]),
        (["--ax", "-1", "--av", "0", "--x0", "0", "--v0", "0"], ["x0 and v0"]),
        (["--ax", "-1", "--av", "0", "--repeats", "0"], ["--repeats"]),
        (["--ax", "-1", "--av", "0", "--time-budget", "-1"], ["--time-budget"]),
        (["--ax", "-1", "--av", "0", "--max-steps", "0"], ["--max-steps"]),
        (["--ax", "-1", "--av", "0", "--max-runs", "0"], ["--max-runs"]),
        # issue 18 leftovers: sizes are bounded up front, naming the option and the limit
        # (every method, as by default; --max-steps 2048, not 16384: 1.6 s instead of 6.6 s)
        (["--ax", "-1e308", "--av", "-1e308", "--tol", "1e-3", "--max-steps", "2048"], None),
        (["--ax", "-1", "--av", "-1e308"], ["duration", "not a finite time"]),
        (["--ax", "-4", "--av", "-0.4", "--steps", "1e-7"], ["--steps", "--max-steps"]),
        (["--ax", "-4", "--av", "-0.4", "--steps", "1e-9"], ["--steps", "--max-steps"]),
        (["--ax", "-4", "--av", "-0.4", "--repeats", "1000000000"], ["--repeats", "100"]),
        (["--ax", "-4", "--av", "-0.4", "--max-steps", "100000000"], ["--max-steps", "1e+07"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, fragments):
    proc = run_process(*args, timeout=60)
    if fragments is None:  # not an error: an answer with the reason, quickly
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr
        assert "max_steps" in proc.stdout
        return
    assert_one_line_error(proc, *fragments)


def test_bad_scene_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("dimension = 1\n[particles]\nmass = -1.0\npositions = [[0.0]]\n")
    assert_one_line_error(run_process(str(bad), "--tol", "1e-3"), "bad.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("dimension = = 1\n")
    assert_one_line_error(run_process(str(broken)), "broken.toml")
    assert_one_line_error(run_process(str(tmp_path / "missing.toml")), "missing.toml")
    good = tmp_path / "good.toml"
    good.write_text(SCENE)
    assert_one_line_error(run_process(str(good), "--ax", "-1", "--av", "0"), "not both")
    assert_one_line_error(run_process(str(good), "--x0", "1"), "--x0")
