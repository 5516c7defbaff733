"""The ``stepsize`` and ``compare`` sub-commands: their tables and JSON in-process
(tests/_cli.py; test_readme.py runs the same commands as processes), bad input as a user
runs them (a process forked from a started interpreter, tests/_forked.py: the exit status
and the one line of the real process)."""

from __future__ import annotations

import json
import math
import subprocess

import pytest
from _cli import run_main
from _forked import run_forked

from dampstab.integrators import METHODS


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked(*args)


def test_stepsize_table_and_json():
    out = run_main("stepsize", "--method", "central_difference", "--ax", "-4", "--av", "0")
    assert out.returncode == 0 and out.stderr == ""
    assert "max stable step h = 1" in out.stdout
    out = run_main(
        "stepsize",
        "--method",
        "newmark",
        "--ax",
        "-1",
        "--av",
        "0",
        "--param",
        "beta=0.1",
        "--param",
        "gamma=0.5",
        "--json",
    )
    data = json.loads(out.stdout)
    assert data["method"] == "newmark" and data["unconditionally_stable"] is False
    assert data["max_stable_step"] == pytest.approx(1 / math.sqrt(0.25 - 0.1))
    out = run_main("stepsize", "--method", "trapezoidal", "--ax", "-1", "--av", "-0.1", "--json")
    data = json.loads(out.stdout)
    assert data["max_stable_step"] is None and data["unconditionally_stable"] is True
    assert (
        "unconditionally stable"
        in run_main("stepsize", "--method", "bdf2", "--ax", "-1", "--av", "0").stdout
    )
    assert (
        "never stable"
        in run_main("stepsize", "--method", "forward_euler", "--ax", "-1", "--av", "0").stdout
    )


def test_compare_table_and_json():
    out = run_main("compare", "--ax", "-1", "--av", "-0.2", "--h", "0.5")
    assert out.returncode == 0 and out.stderr == ""
    lines = out.stdout.splitlines()
    for name in METHODS:
        assert any(line.startswith(name + " ") for line in lines), name
    out = run_main(
        "compare",
        "--ax",
        "-1",
        "--av",
        "-2e6",
        "--h",
        "0.5",
        "--methods",
        "backward_euler,trapezoidal",
        "--json",
    )
    records = json.loads(out.stdout)
    assert [r["method"] for r in records] == ["backward_euler", "trapezoidal"]
    for key in (
        "principal",
        "exact",
        "spectral_radius",
        "stable",
        "amplitude_error",
        "phase_error",
        "numerical_frequency",
        "numerical_damping_ratio",
        "period_error",
        "numerical_regime",
        "regime_preserved",
    ):
        assert key in records[0], key
    assert (
        records[0]["numerical_regime"] == "over-damped" and records[0]["regime_preserved"] is True
    )
    assert (
        records[1]["numerical_regime"] == "step-ringing" and records[1]["regime_preserved"] is False
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("stepsize", "--method", "rk5", "--ax", "-1", "--av", "0"), "unknown method 'rk5'"),
        (
            ("stepsize", "--method", "newmark", "--ax", "-1", "--av", "0", "--param", "beta=2"),
            "beta must be in",
        ),
        (
            ("stepsize", "--method", "hht", "--ax", "-1", "--av", "0", "--param", "beta=0.3"),
            "unknown parameter",
        ),
        (
            ("stepsize", "--method", "hht", "--ax", "-1", "--av", "0", "--param", "alpha"),
            "key=value",
        ),
        (
            ("stepsize", "--method", "hht", "--ax", "-1", "--av", "0", "--param", "alpha=x"),
            "must be a number",
        ),
        (("stepsize", "--method", "rk4", "--ax", "inf", "--av", "0"), "--ax"),
        (("stepsize", "--ax", "-1", "--av", "0"), "--method"),
        (("compare", "--ax", "-1", "--av", "0", "--h", "0"), "h must be > 0"),
        (
            ("compare", "--ax", "-1", "--av", "0", "--h", "1", "--methods", "rk4,nope"),
            "unknown method 'nope'",
        ),
        (("compare", "--ax", "-1", "--av", "0", "--h", "1", "--methods", ","), "non-empty"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, message):
    out = _run(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert message in out.stderr
