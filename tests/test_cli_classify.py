"""``dampstab classify``: single systems, force laws and a valid CSV in-process
(tests/_cli.py); the CSVs with bad lines and every bad-input path as processes (the exit
status and the stderr lines of the real process; forked from a started interpreter,
tests/_forked.py), python -m against the console script as fresh ones."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from _cli import run_main
from _forked import run_forked

from dampstab import classify, eigenvalues


def inproc(*args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
    return run_main("classify", *args, stdin=stdin)


def run(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    """``dampstab classify`` as a process (forked from a started interpreter: _forked.py)."""
    return run_forked("classify", *args, stdin=stdin)


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_ax_av_json():
    proc = inproc("--ax", "-4", "--av", "-10", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["regime"] == "over-damped"
    assert out["a_x"] == -4.0 and out["a_v"] == -10.0
    assert out["damping_ratio"] == 2.5 and out["natural_frequency"] == 2.0
    ref = eigenvalues(-4.0, -10.0)
    assert out["eigenvalues"] == [[z.real, z.imag] for z in ref.tolist()]


def test_mkc_critical_and_human_summary():
    k, m = 3.7, 0.21
    c = 2 * math.sqrt(k * m)
    proc = inproc("--m", repr(m), "--k", repr(k), "--c", repr(c))
    assert proc.returncode == 0, proc.stderr
    assert "critically-damped" in proc.stdout
    assert "damping ratio" in proc.stdout


def test_json_nulls_where_undefined():
    out = json.loads(inproc("--ax", "1", "--av", "0", "--json").stdout)
    assert out["regime"] == "ill-posed"
    assert out["damping_ratio"] is None and out["natural_frequency"] is None


def test_force_law_with_params():
    proc = inproc(
        "--force", "-k*sin(x) - c*v", "--mass", "1", "--param", "k=4", "--param", "c=4", "--json"
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["regime"] == "critically-damped"
    assert (out["a_x"], out["a_v"]) == (-4.0, -4.0)


def test_force_law_about_an_operating_point():
    # pendulum linearized about the inverted position x = π is a saddle
    proc = inproc(
        "--force",
        "-k*sin(x) - c*v",
        "--param",
        "k=4,c=1",
        "--at",
        "x=3.141592653589793,v=0",
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["regime"] == "ill-posed"
    assert out["a_x"] == pytest.approx(4.0)


def test_csv_batch_keeps_valid_rows_and_reports_bad_lines(tmp_path):
    src = tmp_path / "systems.csv"
    src.write_text("ax,av\n-4,-4\nfoo,1\n-1,-0.1\n-1\nnan,-1\n1,-1\n")
    proc = run("--csv", str(src))
    assert proc.returncode == 2
    rows = proc.stdout.strip().splitlines()
    assert rows[0].split(",")[:3] == ["ax", "av", "regime"]
    assert [r.split(",")[2] for r in rows[1:]] == ["critically-damped", "under-damped", "ill-posed"]
    err = proc.stderr.strip().splitlines()
    assert len(err) == 3 and "Traceback" not in proc.stderr
    assert "line 3" in err[0] and "line 5" in err[1] and "line 6" in err[2]


def test_csv_from_stdin_mkc_json_lines():
    proc = run("--csv", "-", "--json", stdin="m,k,c\n1,4,4\n2,8,1\n0,1,1\n")
    assert proc.returncode == 2
    recs = [json.loads(line) for line in proc.stdout.strip().splitlines()]
    assert [r["regime"] for r in recs] == ["critically-damped", "under-damped"]
    assert [r["line"] for r in recs] == [2, 3]
    assert "line 4" in proc.stderr and "m must be > 0" in proc.stderr


def test_csv_all_valid_exit_zero_and_vectorized_result_matches_library():
    lines = ["ax,av"] + [f"{-i - 1},{-0.5 * i}" for i in range(50)]
    proc = inproc("--csv", "-", stdin="\n".join(lines) + "\n")
    assert proc.returncode == 0, proc.stderr
    got = [r.split(",")[2] for r in proc.stdout.strip().splitlines()[1:]]
    expected = [classify(-i - 1.0, -0.5 * i).label for i in range(50)]
    assert got == expected


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (("--ax", "nan", "--av", "1"), ("--ax", "finite")),
        (("--ax", "-1", "--av", "inf"), ("--av", "finite")),
        (("--ax", "abc", "--av", "1"), ("--ax",)),
        (("--ax", "-1"), ("--ax and --av",)),
        (("--m", "0", "--k", "1", "--c", "1"), ("m must be > 0",)),
        (("--m", "-1", "--k", "1", "--c", "1"), ("m must be > 0",)),
        (("--m", "1", "--k", "1"), ("--c",)),
        ((), ("no system given",)),
        (("--ax", "-1", "--av", "-1", "--m", "1"), ("not",)),
        (("--force", "-k*x +* v"), ("force",)),
        (("--force", "-k*x - c*v", "--param", "k=4"), ("c",)),
        (("--force", "-k*x", "--param", "k=abc"), ("k",)),
        (("--force", "-k*x", "--param", "k"), ("key=value",)),
        (("--force", "-k*x", "--param", "k=1", "--mass", "0"), ("mass",)),
        (("--force", "__import__('os').system('true')"), ("force",)),
        (("--ax", "-1", "--av", "-1", "--rtol", "-1"), ("rtol",)),
        (("--csv", "/nonexistent/file.csv"), ("/nonexistent/file.csv",)),
        (("--bogus",), ("--bogus",)),
    ],
)
def test_bad_input_is_one_line_exit_2(args, needles):
    assert_one_line_error(run(*args), *needles)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("x,y\n1,2\n", "missing columns"),
        ("m,k\n1,2\n", "missing columns"),
        ("ax,av,m,k,c\n-1,-1,1,1,1\n", "ambiguous"),
    ],
)
def test_bad_csv_files(tmp_path, text, needle):
    src = tmp_path / "bad.csv"
    src.write_text(text)
    assert_one_line_error(run("--csv", str(src)), needle)


def test_python_m_and_console_script_agree():
    import shutil

    exe = shutil.which("dampstab")
    if exe is None:
        pytest.skip("console script not on PATH")
    a = subprocess.run(
        [exe, "classify", "--ax", "-1", "--av", "-1", "--json"], capture_output=True, text=True
    )
    b = subprocess.run(  # a fresh `python -m dampstab`, as the console script is
        [sys.executable, "-m", "dampstab", "classify", "--ax", "-1", "--av", "-1", "--json"],
        capture_output=True,
        text=True,
    )
    assert a.returncode == b.returncode == 0
    assert json.loads(a.stdout) == json.loads(b.stdout)
