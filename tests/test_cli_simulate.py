"""``dampstab simulate``: output (in-process, tests/_cli.py) and, as processes, exit codes
and bad input (forked from a started interpreter, tests/_forked.py) and interrupts (fresh
subprocesses)."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _cli import run_main
from _forked import run_forked
from _scenes import CHAIN

from dampstab.particles import load_scene, simulate


def scene_file(tmp_path: Path, text: str = CHAIN, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked("simulate", *args, cwd=cwd)


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("dampstab simulate: error:"), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_json_summary_and_npz_match_the_library(tmp_path):
    path = scene_file(tmp_path)
    out = tmp_path / "traj.npz"
    proc = run_main("simulate", str(path), "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no progress bar off a terminal
    summary = json.loads(proc.stdout)
    assert {"steps", "final_energy", "momentum_drift", "diverged"} <= set(summary)
    reference = simulate(load_scene(path))
    assert summary["steps"] == reference.steps == 40
    assert summary["diverged"] is False
    assert summary["final_energy"] == reference.final_energy
    assert summary["momentum_drift"] == reference.momentum_drift
    with np.load(out) as data:
        assert data["t"].shape == (41,)
        assert data["x"].shape == (41, 6, 1) and data["v"].shape == (41, 6, 1)
        np.testing.assert_array_equal(data["t"], reference.t)
        np.testing.assert_array_equal(data["x"], reference.x)
        np.testing.assert_array_equal(data["v"], reference.v)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml", "traj.npz"]


def test_options_override_the_integrator_table_and_text_summary(tmp_path):
    path = scene_file(tmp_path)
    proc = run_main(
        "simulate", str(path), "--dt", "0.01", "--duration", "0.5", "--record-every", "10"
    )
    assert proc.returncode == 0, proc.stderr
    assert "steps             50" in proc.stdout
    assert "diverged          no" in proc.stdout
    other = [m for m in ("backward_euler", "trapezoidal", "rk4") if m != "symplectic_euler"]
    from dampstab.integrators import METHODS

    method = next((m for m in other if m in METHODS), None)
    if method is not None:
        proc = run_main("simulate", str(path), "--method", method, "--json")
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)["method"] == method


def test_divergence_exits_3_with_the_summary(tmp_path):
    path = scene_file(tmp_path)
    out = tmp_path / "blowup.npz"
    omega_max = 4.0 * math.sin(4 * math.pi / 10)
    dt = 1.3 * 2.0 / omega_max
    proc = run(
        str(path), "--dt", repr(dt), "--duration", repr(500 * dt), "--json", "--out", str(out)
    )
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["diverged"] is True
    assert 0 < summary["steps"] < 500
    assert "predicted stable step" in summary["message"]
    assert f"{2.0 / omega_max:.6g}" in summary["message"]
    with np.load(out) as data:  # the finite partial trajectory, written on purpose
        assert data["t"][-1] == pytest.approx(summary["steps"] * dt)
        assert np.all(np.isfinite(data["x"]))

    text = run(str(path), "--dt", repr(dt), "--duration", repr(500 * dt))
    assert text.returncode == 3
    assert "diverged          yes" in text.stdout
    assert "simulation diverged at step" in text.stdout


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (["--dt", "0"], ["dt", "> 0"]),
        (["--dt", "-1e-3"], ["dt"]),
        (["--dt", "nan"], ["--dt"]),
        (["--duration", "0"], ["duration"]),
        (["--duration", "inf"], ["--duration"]),
        (["--method", "no_such_method"], ["no_such_method"]),
        (["--record-every", "0"], ["--record-every"]),
        (["--param", "beta"], ["--param"]),
        (["--out", "missing-dir/traj.npz"], ["missing-dir"]),
    ],
)
def test_bad_options_are_one_line_errors_and_write_nothing(tmp_path, args, needles):
    path = scene_file(tmp_path)
    proc = run(str(path), *args, cwd=tmp_path)
    assert_one_line_error(proc, *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_bad_scene_file_and_missing_file(tmp_path):
    bad = scene_file(tmp_path, CHAIN.replace("k = 4.0", "k = 4.0\nstiffness = 2.0"), "bad.toml")
    assert_one_line_error(run(str(bad)), "bad.toml", "stiffness")
    assert_one_line_error(run(str(tmp_path / "nope.toml")), "nope.toml")
    no_dt = scene_file(tmp_path, CHAIN.replace("dt = 0.05\n", ""), "no_dt.toml")
    assert_one_line_error(run(str(no_dt)), "no_dt.toml", "--dt")
    assert run(str(no_dt), "--dt", "0.1", "--json").returncode == 0
    no_table = scene_file(tmp_path, CHAIN.split("[integrator]")[0], "no_table.toml")
    assert_one_line_error(run(str(no_table), "--dt", "0.1", "--duration", "1"), "--method")


# ---------------------------------------------------------------------------
# terminal behaviour: progress bar, Ctrl-C and SIGTERM

LONG_CHAIN = CHAIN.replace("duration = 2.0", "duration = 1e9")


def _read_available(fd: int, timeout: float) -> bytes:
    ready, _, _ = select.select([fd], [], [], timeout)
    if not ready:
        return b""
    try:
        return os.read(fd, 65536)
    except OSError:  # EIO: the terminal's other end is closed
        return b""


def _run_on_terminal(args: list[str], cwd: Path, *, until: bytes | None, sig: int | None):
    """Run the CLI with stderr on a pseudo-terminal; optionally signal it once ``until`` shows."""
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    # a terminal of 0 columns (a fresh pty's default) makes tqdm draw nothing
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    proc = subprocess.Popen(
        [sys.executable, "-m", "dampstab", "simulate", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
        cwd=cwd,
    )
    os.close(slave)
    seen = b""
    try:
        if until is not None:
            deadline = time.monotonic() + 90
            while until not in seen:
                assert proc.poll() is None, f"exited early ({proc.returncode}): {seen!r}"
                assert time.monotonic() < deadline, f"no {until!r} on the terminal: {seen!r}"
                seen += _read_available(master, 0.5)
            assert sig is not None
            proc.send_signal(sig)
        stdout, _ = proc.communicate(timeout=90)
        while chunk := _read_available(master, 0.2):
            seen += chunk
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    return proc.returncode, stdout.decode(), seen.decode(errors="replace")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_cleanly_without_output_or_temporary_files(tmp_path, sig):
    path = scene_file(tmp_path, LONG_CHAIN)
    status, stdout, terminal = _run_on_terminal(
        [str(path), "--out", "traj.npz", "--record-every", "1000000000"]
        + ["--max-steps", "100000000000"],  # 2e10 steps: above the default cap
        tmp_path,
        until=b"simulate",  # the progress bar: the loop is running
        sig=sig,
    )
    assert status == 130, terminal
    assert "Traceback" not in terminal
    assert "interrupted" in terminal
    assert stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]  # no npz, no *.tmp


def test_progress_bar_on_a_terminal_only_without_json(tmp_path):
    path = scene_file(tmp_path)
    status, stdout, terminal = _run_on_terminal([str(path)], tmp_path, until=None, sig=None)
    assert status == 0, terminal
    assert "steps             40" in stdout
    assert "simulate:" in terminal and "/40" in terminal  # tqdm's bar, cleared at the end
    status, stdout, terminal = _run_on_terminal(
        [str(path), "--json"], tmp_path, until=None, sig=None
    )
    assert status == 0, terminal
    assert json.loads(stdout)["steps"] == 40
    assert terminal == ""
