"""Hardening of the CLI: every command fuzzed with bad input, interrupts and divergence.

Every bad input must give exit status 2 and exactly one line on stderr that names
the problem, no traceback, no warning and no output file. To keep the file fast,
the fuzz matrix runs in ONE process (a small driver calling ``dampstab.cli.main``
per case and capturing its streams; forked from a started interpreter, tests/_forked.py);
interrupts and the real console entry point (``python -m dampstab``) get their own fresh
subprocesses.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from _cli import cpu_seconds
from _forked import run_forked
from _scenes import CHAIN

DRIVER = textwrap.dedent(
    """
    import contextlib, io, json, os, sys, traceback, warnings
    from dampstab.cli import main
    results = []
    for argv in json.load(open(sys.argv[1])):
        out, err = io.StringIO(), io.StringIO()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                    rc = main(argv)
            except BaseException as exc:  # an escaping exception is a traceback for the user
                rc = "traceback: " + "".join(traceback.format_exception_only(exc)).strip()
        results.append({
            "rc": rc, "stdout": out.getvalue(), "stderr": err.getvalue(),
            "warnings": [str(w.message) for w in caught],
        })
    json.dump(results, sys.stdout)
    """
)


def _scene_variants(root: Path) -> dict[str, Path]:
    """Bad scene files: every kind of damage the issue lists."""
    good = CHAIN
    variants = {
        "empty": "",
        "binary": None,
        "invalid_toml": "dimension = [\n",
        "nan_k": good.replace("k = 4.0", "k = nan"),
        "inf_mass": good.replace("mass = 1.0", "mass = inf"),
        "negative_mass": good.replace("mass = 1.0", "mass = -1.0"),
        "zero_mass": good.replace("mass = 1.0", "mass = 0.0"),
        "mass_list_short": good.replace("mass = 1.0", "mass = [1.0, 2.0]"),
        "string_mass": good.replace("mass = 1.0", 'mass = "heavy"'),
        "huge_int_k": good.replace("k = 4.0", "k = 1" + "0" * 400),
        "unknown_key": good.replace("k = 4.0", "k = 4.0\nstiffness = 1.0"),
        "unknown_top": good + "\n[extra]\na = 1\n",
        "wrong_dimension": good.replace("dimension = 1", "dimension = 2"),
        "dimension_4": good.replace("dimension = 1", "dimension = 4"),
        "index_out_of_range": good.replace("[4, 5]]", "[4, 6]]"),
        "self_spring": good.replace("[4, 5]]", "[4, 4]]"),
        "fixed_out_of_range": good.replace("fixed = [0, 5]", "fixed = [0, 9]"),
        "unknown_force": good.replace('type = "springs"', 'type = "magnet"'),
        "unknown_method": good.replace('"symplectic_euler"', '"nope"'),
        "zero_dt": good.replace("dt = 0.05", "dt = 0.0"),
        "negative_dt": good.replace("dt = 0.05", "dt = -0.05"),
        "negative_duration": good.replace("duration = 2.0", "duration = -1.0"),
        "no_particles": "dimension = 1\n",
        "empty_positions": good.replace(
            "positions = [0.0, 1.02, 1.97, 3.05, 3.98, 5.0]", "positions = []"
        ),
        "ragged_positions": "dimension = 2\n[particles]\nmass = 1.0\npositions = [[0, 1], [2]]\n",
        "overflowing_force": (
            "dimension = 1\n[particles]\nmass = 1e308\npositions = [0.0]\n"
            '[[forces]]\ntype = "gravity"\ng = 10.0\n'
            '[integrator]\nmethod = "verlet"\ndt = 0.1\nduration = 1.0\n'
        ),
    }
    paths = {}
    for name, text in variants.items():
        path = root / f"{name}.toml"
        if text is None:
            path.write_bytes(b"\xff\xfe\x00garbage")
        else:
            path.write_text(text)
        paths[name] = path
    huge = root / "huge.toml"
    huge.write_text(
        "dimension = 1\n[particles]\nmass = 1.0\npositions = ["
        + ", ".join(str(float(i)) for i in range(20000))
        + ']\n[[forces]]\ntype = "drag"\nk = 0.0\n'
    )
    paths["huge"] = huge
    return paths


def _cases(root: Path) -> list[tuple[str, list[str], str | None]]:
    """(id, argv, expected fragment of the error, or None) -- all must exit 2."""
    scene = root / "good.toml"
    scene.write_text(CHAIN)
    bad_scenes = _scene_variants(root)
    csv_bad = root / "bad.csv"
    csv_bad.write_text("a,b\n1,2\n")
    out = str(root / "out.npz")
    cases: list[tuple[str, list[str], str | None]] = []

    def add(name, argv, fragment=None):
        cases.append((name, [str(a) for a in argv], fragment))

    # classify
    for value in ("nan", "inf", "-inf", "abc", "", "1e400", "1e-400"):
        add(f"classify-ax-{value}", ["classify", "--ax", value, "--av", "-1"], "--ax")
    add("classify-m-zero", ["classify", "--m", "0", "--k", "1", "--c", "1"], "m must be > 0")
    add("classify-m-neg", ["classify", "--m", "-1", "--k", "1", "--c", "1"], "m must be > 0")
    add("classify-mkc-overflow", ["classify", "--m", "1e-320", "--k", "1e300", "--c", "0"], "a_x")
    add("classify-rtol-neg", ["classify", "--ax", "-1", "--av", "-2", "--rtol", "-1"], "--rtol")
    add("classify-missing-av", ["classify", "--ax", "-1"], "--av")
    add("classify-nothing", ["classify"], "no system given")
    add("classify-two-ways", ["classify", "--ax", "-1", "--av", "-1", "--m", "1"], "give one of")
    add("classify-force-bad", ["classify", "--force", "-k*"], "force")
    add("classify-force-unknown", ["classify", "--force", "-k*x"], "unknown symbol k")
    add("classify-force-param-nan", ["classify", "--force", "-k*x", "--param", "k=nan"], "k")
    add("classify-force-mass0", ["classify", "--force", "-x", "--mass", "0"], "mass")
    add("classify-csv-missing", ["classify", "--csv", root / "nope.csv"], "nope.csv")
    add("classify-csv-columns", ["classify", "--csv", csv_bad], "missing columns")
    add("classify-unknown-option", ["classify", "--bogus", "1"], "unrecognized")
    # scene
    for name, path in bad_scenes.items():
        if name in ("huge", "overflowing_force"):
            continue
        add(f"scene-{name}", ["scene", path], path.name)
    add("scene-missing", ["scene", root / "nope.toml"], "nope.toml")
    add("scene-directory", ["scene", root], "directory")
    add("scene-method", ["scene", scene, "--method", "nope"], "unknown method")
    add("scene-param-unknown", ["scene", scene, "--method", "newmark", "--param", "zz=1"], "zz")
    add("scene-param-range", ["scene", scene, "--method", "newmark", "--param", "beta=-1"], "beta")
    add("scene-param-nan", ["scene", scene, "--method", "newmark", "--param", "beta=nan"], "beta")
    add("scene-param-novalue", ["scene", scene, "--method", "newmark", "--param", "beta"], "beta")
    add("scene-dense-limit", ["scene", scene, "--dense-limit", "-1"], "--dense-limit")
    # simulate
    for name, path in bad_scenes.items():
        if name == "huge":
            continue
        fragment = "overflows" if name == "overflowing_force" else path.name
        add(f"simulate-{name}", ["simulate", path, "--out", out], fragment)
    for option, value in [
        ("--dt", "0"),
        ("--dt", "-0.1"),
        ("--dt", "nan"),
        ("--dt", "inf"),
        ("--dt", "abc"),
        ("--dt", "1e-300"),
        ("--duration", "0"),
        ("--duration", "-1"),
        ("--duration", "inf"),
        ("--method", "nope"),
        ("--record-every", "0"),
        ("--record-every", "1.5"),
        ("--param", "beta=0.3"),  # symplectic Euler has no parameters
        ("--param", "beta=nan"),
    ]:
        add(f"simulate{option}={value}", ["simulate", scene, option, value, "--out", out], None)
    add("simulate-out-dir", ["simulate", scene, "--out", root / "missing" / "x.npz"], "--out")
    add("simulate-out-is-dir", ["simulate", scene, "--out", root], "--out")
    # the commands of the other modules, when present: bad input only
    commands = set(_available_commands())
    if "stepsize" in commands:
        base = ["stepsize", "--method", "verlet", "--ax", "-1", "--av", "-0.1"]
        for value in ("nan", "inf", "abc", "1e400"):
            add(f"stepsize-ax-{value}", [*base[:3], "--ax", value, "--av", "-0.1"], "--ax")
        add("stepsize-method", ["stepsize", "--method", "nope", "--ax", "-1", "--av", "0"], "nope")
        add("stepsize-param", [*base, "--param", "zzz=1"], "zzz")
        add("stepsize-param-range", [*base[:2], "newmark", *base[3:], "--param", "beta=-1"], "beta")
    if "compare" in commands:
        base = ["compare", "--ax", "-1", "--av", "-0.1"]
        for value in ("0", "-1", "nan", "inf", "abc"):
            add(f"compare-h-{value}", [*base, "--h", value], "h")
        add("compare-methods", [*base, "--h", "0.1", "--methods", "nope"], "nope")
    if "tradeoff" in commands:
        base = ["tradeoff", "--ax", "-1", "--av", "-0.1", "--duration", "1", "--methods", "verlet"]
        for option, value in [
            ("--tol", "0"),
            ("--tol", "-1"),
            ("--tol", "nan"),
            ("--steps", "0,-1"),
            ("--steps", "abc"),
            ("--repeats", "0"),
            ("--methods", "nope"),
        ]:
            add(f"tradeoff{option}={value}", [*base, "--tol", "1e-3", option, value], None)
        add("tradeoff-scene-missing", ["tradeoff", root / "nope.toml", "--tol", "1e-3"], "nope")
    if "report" in commands:
        base = ["report", "--quick", "--no-workprecision", "--out", root / "report_bad"]
        add("report-ax-nan", [*base, "--ax", "nan", "--av", "0"], "--ax")
        add("report-h", [*base, "--ax", "-1", "--av", "0", "--h", "-1"], "h must be > 0")
        add("report-methods", [*base, "--ax", "-1", "--av", "0", "--methods", "nope"], "nope")
        add("report-scene", [*base, "--scene", root / "nope.toml"], "nope.toml")
    return cases


def _available_commands() -> list[str]:
    from dampstab.cli import _command_modules

    return [module.NAME for module in _command_modules()]


@pytest.fixture(scope="module")
def fuzz_results(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    cases = _cases(root)
    case_file = root / "cases.json"
    case_file.write_text(json.dumps([argv for _, argv, _ in cases]))
    before = set(os.listdir(root))
    # python -c DRIVER cases.json, forked from a started interpreter (tests/_forked.py)
    proc = run_forked(str(case_file), code=DRIVER, cwd=root, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout)
    created = set(os.listdir(root)) - before
    return {
        name: (argv, fragment, res)
        for (name, argv, fragment), res in zip(cases, results, strict=True)
    }, created


def _case_ids() -> list[str]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        return [name for name, _, _ in _cases(Path(tmp))]


@pytest.mark.parametrize("case", _case_ids())
def test_bad_input_is_one_line_exit_2_no_traceback(fuzz_results, case):
    results, _ = fuzz_results
    argv, fragment, res = results[case]
    assert res["rc"] == 2, (argv, res)
    lines = res["stderr"].strip().splitlines()
    assert len(lines) == 1, (argv, res["stderr"])
    assert lines[0].startswith("dampstab"), lines
    assert "Traceback" not in res["stderr"] and not res["warnings"], res
    assert len(lines[0]) < 600
    if fragment is not None:
        assert fragment in lines[0], (argv, lines[0])


def test_bad_input_leaves_no_output_or_temporary_file(fuzz_results):
    _, created = fuzz_results
    # the valid-looking scene and CSV were written before; nothing else may appear
    leftovers = {name for name in created if not name.endswith((".json", ".py"))}
    assert not any(name.endswith(".npz") or name.endswith(".tmp") for name in leftovers), leftovers
    assert "out.npz" not in leftovers
    assert not (Path("report_bad")).exists()


# --------------------------------------------------------------------------- real entry point


def _dampstab(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dampstab", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
    )


def test_classify_batch_keeps_valid_rows_and_reports_each_bad_line(tmp_path):
    csv = tmp_path / "batch.csv"
    csv.write_bytes(
        "\ufeffax,av\n-4,-4\nnan,1\n-1,abc\n-1\n1e-400,-1\n-1,-0.1\n".encode()
        + b"-1,"
        + b"1" * 200_000
        + b"\n-1,-10\n"
    )
    proc = _dampstab("classify", "--csv", str(csv), cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    rows = proc.stdout.strip().splitlines()
    assert rows[0].startswith("ax,av,regime")  # the byte-order mark is not part of the header
    regimes = [row.split(",")[2] for row in rows[1:]]
    assert regimes == ["critically-damped", "under-damped", "over-damped"]
    bad = proc.stderr.strip().splitlines()
    assert [line.split(": line ")[1].split(":")[0] for line in bad] == ["3", "4", "5", "6", "8"]
    assert "underflows" in bad[3] and "field larger than field limit" in bad[4]


@pytest.mark.parametrize(
    "content, fragment",
    [
        (b"\xff\xfeax,av\n", "not UTF-8"),
        (b"ax,ax,av\n1,2,3\n", "more than once"),
        (b"", "empty CSV"),
    ],
)
def test_classify_bad_csv_files(tmp_path, content, fragment):
    csv = tmp_path / "f.csv"
    csv.write_bytes(content)
    proc = _dampstab("classify", "--csv", str(csv), cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and fragment in proc.stderr and "f.csv" in proc.stderr


def test_diverging_simulation_exits_3_with_its_diagnosis_and_a_finite_partial_file(tmp_path):
    scene = tmp_path / "chain.toml"
    scene.write_text(CHAIN)
    out = tmp_path / "div.npz"
    proc = _dampstab(
        "simulate",
        str(scene),
        "--dt",
        "1.0",
        "--duration",
        "1000",
        "--out",
        str(out),
        "--json",
        cwd=tmp_path,
    )
    assert proc.returncode == 3, proc.stderr
    record = json.loads(proc.stdout)
    assert record["diverged"] is True
    assert "diverged at step" in record["message"] and "predicted stable step" in record["message"]
    with np.load(out) as data:
        assert np.all(np.isfinite(data["x"])) and data["t"].shape[0] == data["x"].shape[0]
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_simulate_keeps_a_previous_output_intact(tmp_path, sig):
    scene = tmp_path / "chain.toml"
    scene.write_text(CHAIN)
    out = tmp_path / "traj.npz"
    out.write_bytes(b"previous result")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dampstab",
            "simulate",
            str(scene),
            "--dt",
            "1e-4",
            "--duration",
            "1e5",
            "--record-every",
            "100000",
            "--max-steps",  # 1e9 steps: above the default cap
            "10000000000",
            "--out",
            str(out),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    # let it get well into the run (imports done -- about 0.3 s of CPU --, stepping), then
    # interrupt: after 1 s of its CPU time, however loaded the machine (a fixed sleep of 3 s
    # was 3 s of stepping)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline and cpu_seconds(proc.pid) < 1.0:
        time.sleep(0.02)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["dampstab simulate: interrupted"]
    assert stdout == ""
    assert out.read_bytes() == b"previous result"  # atomic: never a half-written file
    assert sorted(os.listdir(tmp_path)) == ["chain.toml", "traj.npz"]


@pytest.mark.parametrize("args", [["--ax", "-1e308", "--av", "-1e-320"], ["--ax", "-5e-324"]])
def test_extreme_classify_inputs_through_the_console(tmp_path, args):
    if len(args) == 2:
        args = [*args, "--av", "-5e-324"]
    proc = _dampstab("classify", *args, "--json", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stderr == ""
    record = json.loads(proc.stdout)
    assert record["regime"] in ("under-damped", "over-damped")
    assert all(v is not None for pair in record["eigenvalues"] for v in pair)
