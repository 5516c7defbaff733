"""``dampstab scene``: JSON keys, text summary (in-process, tests/_cli.py), every bad-input
path (as a process, forked from a started interpreter, tests/_forked.py: the exit status and
the one line of the real process)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _cli import run_main
from _forked import run_forked

from dampstab import integrators
from dampstab.accuracy import max_stable_step

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

CHAIN = """
dimension = 1

[particles]
mass = 0.5
positions = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
fixed = [0, 5]

[[forces]]
type = "springs"
name = "chain"
pairs = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
k = 8.0
"""


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return run_main("scene", *args)


def run_process(*args: str) -> subprocess.CompletedProcess[str]:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked("scene", *args, timeout=300)


def scene_file(tmp_path: Path, text: str = CHAIN, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert proc.stdout == ""
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_json_of_the_fixed_fixed_chain(tmp_path):
    proc = run(str(scene_file(tmp_path)), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    n, k, m = 4, 8.0, 0.5
    omega = 2 * math.sqrt(k / m) * np.sin(np.arange(1, n + 1) * math.pi / (2 * (n + 1)))
    assert out["omega_max"] == pytest.approx(omega[-1], rel=1e-12)
    assert set(out["stable_step"]) == set(integrators.METHODS)
    assert out["stable_step"]["symplectic_euler"] == pytest.approx(2 / omega[-1], rel=1e-10)
    for method, step in out["stable_step"].items():
        expected = float(np.min(max_stable_step(method, -(omega**2), np.zeros(n))))
        if math.isinf(expected):
            assert step is None, method  # null when unconditionally stable
        else:
            assert step == pytest.approx(expected, rel=1e-12, abs=0), method
    assert out["limited_by"] == "chain"
    assert out["regimes"] == {
        "ill-posed": 0,
        "free": 0,
        "undamped": 4,
        "under-damped": 0,
        "critically-damped": 0,
        "over-damped": 0,
    }
    assert len(out["modes"]) == 4
    np.testing.assert_allclose(sorted(-mode["a_x"] for mode in out["modes"]), omega**2, rtol=1e-12)
    assert all(
        mode == {"a_x": mode["a_x"], "a_v": 0.0, "regime": "undamped"} for mode in out["modes"]
    )


def test_text_summary_lists_every_method_and_the_limiting_force(tmp_path):
    proc = run(str(scene_file(tmp_path)))
    assert proc.returncode == 0, proc.stderr
    for method in integrators.METHODS:
        assert method in proc.stdout
    assert "limited by   chain" in proc.stdout
    assert "undamped 4" in proc.stdout
    assert "unconditional" in proc.stdout


def test_modes_flag_lists_every_mode():
    proc = run(str(EXAMPLES / "damped_anchor.toml"), "--modes")
    assert proc.returncode == 0, proc.stderr
    table = proc.stdout.split("\nmodes\n", 1)[1].splitlines()
    rows = [line.split() for line in table[2:]]
    # ω_n = √(k/m) = 10, ζ = c/(2√(km)) = 0.25 for both directions of the 2-D anchor
    assert [row[3:] for row in rows] == [["10", "0.25", "under-damped"]] * 2


def test_method_and_param_select_the_reference(tmp_path):
    path = str(scene_file(tmp_path))
    out = json.loads(run(path, "--method", "newmark", "--param", "beta=0.1667", "--json").stdout)
    assert out["reference_method"] == "newmark"
    selected = out["selected"]
    assert selected["method"] == "newmark" and selected["params"] == {"beta": 0.1667}
    omega_max = out["omega_max"]
    expected = float(max_stable_step("newmark", -(omega_max**2), 0.0, beta=0.1667))
    assert selected["stable_step"] == pytest.approx(expected, rel=1e-9)
    assert (
        out["stable_step"]["newmark"] is None
    )  # the default (average acceleration) is unconditional


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_is_analyzed(path):
    proc = run(str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert set(out) >= {"stable_step", "limited_by", "regimes", "modes", "omega_max"}
    assert sum(out["regimes"].values()) == out["n_free"] or not out["complete"]


def test_compressed_network_example_reports_ill_posed_modes():
    out = json.loads(run(str(EXAMPLES / "compressed_network.toml"), "--json").stdout)
    assert out["ill_posed"] > 0 and out["regimes"]["ill-posed"] == out["ill_posed"]
    assert out["warning"].startswith(f"{out['ill_posed']} ill-posed")  # the JSON says so too
    assert json.loads(run(str(EXAMPLES / "chain.toml"), "--json").stdout)["warning"] is None
    text = run(str(EXAMPLES / "compressed_network.toml")).stdout
    assert "ill-posed" in text and "warning" in text


def test_tethered_chain_example_is_limited_by_the_tether():
    out = json.loads(run(str(EXAMPLES / "tethered_chain.toml"), "--json").stdout)
    assert out["limited_by"] == "tether" and out["modal"] is False
    assert "eigenvalues" in out and len(out["eigenvalues"]) == 2 * out["n_free"]


def test_large_scenes_use_the_sparse_estimate(tmp_path):
    out = json.loads(run(str(EXAMPLES / "cloth.toml"), "--dense-limit", "10", "--json").stdout)
    assert out["analysis"] == "lanczos" and out["complete"] is False and out["modes"] is None
    bound = json.loads(run(str(EXAMPLES / "cloth.toml"), "--bound", "gershgorin", "--json").stdout)
    assert bound["omega_max_bound"] >= out["omega_max"]


@pytest.mark.parametrize(
    "args, needles",
    [
        (["missing.toml"], ["dampstab scene: error:", "missing.toml"]),
        (["{file}", "--method", "leapfrog"], ["unknown method 'leapfrog'"]),
        (["{file}", "--param", "beta=0.3"], ["--param needs --method"]),
        (["{file}", "--method", "newmark", "--param", "beta=abc"], ["--param beta"]),
        (["{file}", "--method", "newmark", "--param", "beta=-1"], ["beta"]),
        (["{file}", "--dense-limit", "-3"], ["--dense-limit"]),
        (["{file}", "--bound", "exact"], ["--bound"]),
        (["{bad}"], ["bad.toml", "forces[0].k must be >= 0"]),
        (["{unknown}"], ["unknown.toml", "particles: unknown key 'colour'"]),
        (["{invalid}"], ["invalid.toml", "invalid TOML"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, needles):
    files = {
        "file": scene_file(tmp_path),
        "bad": scene_file(tmp_path, CHAIN.replace("k = 8.0", "k = -8.0"), "bad.toml"),
        "unknown": scene_file(
            tmp_path, CHAIN.replace("mass = 0.5", "mass = 0.5\ncolour = 1"), "unknown.toml"
        ),
        "invalid": scene_file(tmp_path, CHAIN.replace("[particles]", "[particles"), "invalid.toml"),
    }
    argv = [a.format(**{k: str(v) for k, v in files.items()}) for a in args]
    if argv[0] == "missing.toml":
        argv[0] = str(tmp_path / "missing.toml")
    assert_one_line_error(run_process(*argv), *needles)
