"""Issue 18 ("nothing lost, nothing unbounded"): the report, classify without the JIT, SPH
with a huge viscosity, and interrupts during the CLI's imports.

Every CLI reproduction runs in a process under an address-space limit (``RLIMIT_AS``,
2 GiB) and a timeout (forked from a started interpreter, tests/_forked.py, or a fresh one
for the imports and the environment), so that a regression (a 6 GB trajectory, a hang)
fails instead of taking the machine down. Most of the report's cases go through its size estimator
(:func:`dampstab.report.trajectory_steps`) or one small composition in-process; only a
few are whole CLI runs.
"""

from __future__ import annotations

import math
import os
import random
import resource
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from _forked import run_forked
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import dampstab.report as rep
from dampstab import plots
from dampstab._validation import InvalidParameterError

MEMORY_LIMIT = 2 * 2**30
TIMEOUT = 60

#: the smallest report: one method, no scene, no timing runs
SMALL = ["--quick", "--no-workprecision", "--no-scene", "--methods", "rk4"]


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.pop("COLUMNS", None)
    env.update(extra)
    return env


def run_cli(*args: str | os.PathLike[str], cwd: Path, timeout: float = TIMEOUT, **env: str):
    """A process under the address-space limit: forked from a started interpreter
    (tests/_forked.py), or a fresh one when ``env`` sets variables (read at import time)."""
    if not env:
        return run_forked(*args, cwd=cwd, env=_env(), memory=MEMORY_LIMIT, timeout=timeout)
    return subprocess.run(
        [sys.executable, "-m", "dampstab", *map(str, args)],
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=_limit_memory,
        env=_env(**env),
    )


def one_error_line(proc: subprocess.CompletedProcess, *fragments: str, status: int = 2) -> str:
    assert proc.returncode == status, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


# --------------------------------------------------------------------------- report sizes


@pytest.mark.parametrize(
    ("h", "fragment"),
    [
        ("1e-6", "MAX_TRAJECTORY_STEPS"),  # was 6 GB, then a traceback
        ("1e-300", "MAX_TRAJECTORY_STEPS"),  # was "Maximum allowed size exceeded"
        ("5e-324", "MAX_TRAJECTORY_STEPS"),  # was an OverflowError (inf steps)
        ("1e308", "MAX_TRAJECTORY_TIME"),  # was a RuntimeWarning from matplotlib's ticker
    ],
)
def test_report_h_out_of_bounds_is_refused_up_front(tmp_path, h, fragment):
    start = time.monotonic()
    proc = run_cli("report", "--out", tmp_path / "out", *SMALL, "--h", h, cwd=tmp_path)
    line = one_error_line(proc, "--h", fragment)
    assert "limit" in line
    if fragment == "MAX_TRAJECTORY_STEPS":
        assert str(plots.MAX_TRAJECTORY_STEPS) in line and "steps" in line
    assert not (tmp_path / "out").exists()  # refused before anything was written
    assert time.monotonic() - start < 30  # before the drawing, not after it


def _log_uniform(lo: float, hi: float):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


@settings(max_examples=60, deadline=None)
@given(h=_log_uniform(1e-320, 1e308) | st.sampled_from([5e-324, 1.7976931348623157e308]))
@example(h=1e-6)
def test_trajectory_size_is_bounded_or_refused(h):
    primary = rep._primary(rep.DEFAULT_SYSTEMS)
    t_end = plots.default_trajectory_end(primary.a_x, primary.a_v)
    try:
        n = rep.trajectory_steps(None, h)
    except InvalidParameterError as exc:
        message = str(exc)
        assert "MAX_TRAJECTORY_STEPS" in message or "MAX_TRAJECTORY_TIME" in message
        assert message.startswith(f"h = {h:g} s")
        assert h < t_end / plots.MAX_TRAJECTORY_STEPS or h > plots.MAX_TRAJECTORY_TIME / 2
        return
    assert 1 <= n <= plots.MAX_TRAJECTORY_STEPS
    assert n * h <= plots.MAX_TRAJECTORY_TIME
    assert n == max(math.ceil(t_end / h), 1)


def test_trajectory_size_names_the_cli_option_and_the_smallest_step():
    with pytest.raises(InvalidParameterError, match=r"^--h = 1e-06 s needs \d+ steps") as info:
        rep.trajectory_steps(None, 1e-6, name="--h")
    smallest = float(str(info.value).rsplit(">= ", 1)[1].split()[0])
    assert rep.trajectory_steps(None, smallest * 1.001) <= plots.MAX_TRAJECTORY_STEPS
    assert rep.trajectory_steps(None, None) == 38  # the default step: 0.5/ω over 3 periods


def test_default_step_of_a_subnormal_frequency_is_finite():
    system = rep.System("slow", 0.0, -5e-324)
    assert math.isfinite(rep._default_step(system))
    assert rep.trajectory_steps((system,)) <= plots.MAX_TRAJECTORY_STEPS


# --------------------------------------------------------------------------- overflow


def _extreme():
    magnitude = _log_uniform(1e-300, 1e300) | st.sampled_from([0.0, 5e-324, 1.7e308])
    return st.tuples(magnitude, st.sampled_from([-1.0, 1.0])).map(lambda p: p[0] * p[1])


#: the report's figures at low resolution (the same code paths as --quick)
_FAST = rep._Settings(fmt="png", dpi=30.0, quick=True)


def _system_figures(system: rep.System) -> None:
    """The parts of the report that depend on the system (the stability regions' curves
    do not: only its table is computed here)."""
    systems = [system]
    primary = rep._primary(systems)
    rep._regime_map_entry(systems, _FAST)
    rep._free_response_entry(systems, primary, _FAST)
    zeta = float(rep.damping_ratio(primary.a_x, primary.a_v))
    if math.isfinite(zeta) and zeta > 1e100:  # (slow: only where ζ is extreme)
        rep._accuracy_entry(primary, ["rk4"], _FAST)
    rep.max_stable_step_table(systems, ["rk4"])
    h = rep._default_step(primary)
    rep.trajectory_steps(systems, h)
    rep._trajectory_entry(primary, h, ["rk4", "backward_euler"], _FAST)


@settings(max_examples=1, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a_x=_extreme(), a_v=_extreme())
@example(a_x=-1.0, a_v=-1e300)  # was an OverflowError in the accuracy figure (ζ²)
@example(a_x=-1.0, a_v=-1.7e308)  # the decay-rate axis and the ζ axis beyond 1e308
@example(a_x=1.7e308, a_v=1.7e308)  # markers beyond the regime map's view
@example(a_x=0.0, a_v=1e-300)  # (1e-300)²/4 underflows: equal limits
@example(a_x=-1e-300, a_v=-1.0)  # log-axis autoscaling of errors near 1e308
@pytest.mark.slow
def test_extreme_systems_draw_without_warnings(a_x, a_v):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # RuntimeWarning and matplotlib's UserWarnings
        _system_figures(rep.System("s", a_x, a_v))


def test_report_extreme_damping_on_the_cli(tmp_path):
    proc = run_cli(
        "report", "--out", tmp_path / "out", *SMALL, "--ax", "-1", "--av", "-1e300", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr == ""
    assert (tmp_path / "out" / "index.md").is_file()


_DRAG = """\
dimension = 1

[particles]
mass = 0.5
positions = [0.0, 1.0, 2.0, 3.0]
fixed = [0, 3]

[[forces]]
type = "springs"
pairs = [[0, 1], [1, 2], [2, 3]]
k = 50.0

[[forces]]
type = "drag"
k = {k}

[integrator]
method = "symplectic_euler"
dt = 0.05
duration = 1.0
"""


def test_report_scene_with_huge_drag(tmp_path):
    path = tmp_path / "drag.toml"
    path.write_text(_DRAG.format(k="1e308"))
    proc = run_cli(
        "report",
        "--out",
        tmp_path / "a",
        "--quick",
        "--no-workprecision",
        "--methods",
        "rk4",
        "--scene",
        path,
        cwd=tmp_path,
    )
    one_error_line(proc, "overflows the float range")
    # 1e300: was an OverflowError in the mode spectrum's symlog threshold; drawn now
    path.write_text(_DRAG.format(k="1e300"))
    from dampstab.particles import load_scene

    scene = load_scene(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figures = rep._scene_figures(scene, str(path), ["rk4"], _FAST)
    assert any(f.filename.startswith("scene_modes") for f in figures)


def test_plot_helpers_at_the_float_range():
    assert plots._slowest_decay_rate(1e300) == pytest.approx(0.5e-300)
    assert plots._slowest_decay_rate(0.5) == 0.5
    assert plots._slowest_decay_rate(2.0) == pytest.approx(2.0 - math.sqrt(3.0))
    with pytest.raises(InvalidParameterError, match="zeta_max"):
        plots.decay_rate(1e308)
    phi = np.array([[[np.inf, 1.0], [0.0, 1.0]]])
    assert plots._exact_position(phi, 1.0, 0.0)[0] == np.inf  # not inf·0 = NaN


# --------------------------------------------------------------------------- classify, no JIT


@pytest.fixture
def big_csv(tmp_path) -> Path:
    rng = np.random.default_rng(18)
    path = tmp_path / "systems.csv"
    rows = "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in rng.normal(size=(5000, 2)))
    path.write_text("ax,av\n" + rows + "\n")
    return path


def test_classify_csv_with_the_jit_disabled(tmp_path, big_csv):
    off = run_cli("classify", "--csv", big_csv, cwd=tmp_path, NUMBA_DISABLE_JIT="1")
    assert off.returncode == 0, off.stderr[-2000:]
    assert "Error" not in off.stderr
    on = run_cli("classify", "--csv", big_csv, cwd=tmp_path)
    assert on.returncode == 0, on.stderr[-2000:]
    assert off.stdout == on.stdout  # the kernels are bit for bit the numpy path


def test_a_runtime_disabled_jit_keeps_the_numpy_path(monkeypatch):
    import importlib

    import dampstab
    from dampstab import _kernels

    numba = pytest.importorskip("numba")
    name = "dampstab._kernels_numba"
    # (as if this were the module's first import: monkeypatch puts the compiled one back)
    monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.delattr(dampstab, "_kernels_numba", raising=False)
    monkeypatch.setattr(numba.config, "DISABLE_JIT", True)
    with pytest.raises(ImportError, match="DISABLE_JIT"):
        _kernels._numba_module(name)
    # the plain-Python module imported there is not kept: once the JIT is back, the next
    # call imports it compiled (a kept one raised NotImplementedError from its intrinsics);
    # nor is one that another import made while the JIT was off
    assert name not in sys.modules
    plain = importlib.import_module(name)
    assert not plain.JIT
    with pytest.raises(ImportError, match="DISABLE_JIT"):
        _kernels._numba_module(name)
    assert name not in sys.modules and getattr(dampstab, "_kernels_numba", None) is not plain
    # with the JIT back, the next call imports it compiled; switched off again, that is kept
    monkeypatch.setattr(numba.config, "DISABLE_JIT", False)
    compiled = _kernels._numba_module(name)
    assert compiled.JIT and compiled is not plain
    monkeypatch.setattr(numba.config, "DISABLE_JIT", True)
    with pytest.raises(ImportError, match="DISABLE_JIT"):
        _kernels._numba_module(name)
    assert sys.modules[name] is compiled
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    assert not _kernels._numba_wanted()


# --------------------------------------------------------------------------- SPH viscosity


@pytest.mark.parametrize(
    "viscosity",
    [
        "1e300",
        "1e200",
        "1e20",
    ],
)
def test_sph_huge_viscosity_backward_euler_gives_one_clear_line(tmp_path, viscosity):
    positions = ", ".join(repr(float(p)) for p in np.linspace(0.0, 0.1, 20))
    velocities = ", ".join(repr(float(v)) for v in np.sin(np.arange(20)))
    path = tmp_path / "sph.toml"
    if True:
        path.write_text(
            textwrap.dedent(f"""\
            dimension = 1
            [particles]
            positions = [{positions}]
            velocities = [{velocities}]
            mass = 20.0
            [[forces]]
            type = "sph"
            h = 0.026
            rest_density = 1000.0
            sound_speed = 48.5
            viscosity = {viscosity}
            [integrator]
            method = "backward_euler"
            dt = 1e-4
            duration = 0.001
            """)
        )
        proc = run_cli("simulate", path, cwd=tmp_path)
        assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr
        assert "exactly singular" not in proc.stderr + proc.stdout  # scipy's own words
        assert proc.returncode in (0, 2, 3), proc.stderr[-2000:]
        if proc.returncode == 2:
            assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# --------------------------------------------------------------------------- SIGINT in imports

#: SIGINT at the k-th module lookup once dampstab/__main__.py runs: the windows of
#: dampstab/__main__.py and dampstab/cli (the interpreter's start-up and the package's
#: own __init__ come before any of dampstab's handlers, see test_sigint_at_random_delays)
_AT_IMPORT = """\
import os, runpy, signal, sys
import dampstab
k = int(sys.argv[1])
seen = [0]
class Interrupt:
    def find_spec(self, name, path=None, target=None):
        main = getattr(sys.modules.get("__main__"), "__file__", None) or ""
        if not main.endswith("__main__.py"):  # runpy still looking dampstab.__main__ up
            return None
        seen[0] += 1
        if seen[0] == k:
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, Interrupt())
sys.argv = ["dampstab", "classify", "--ax", "-1", "--av", "-1"]
runpy.run_module("dampstab", run_name="__main__", alter_sys=True)
"""


def _count_lookups(tmp_path: Path) -> int:
    code = _AT_IMPORT.replace("os.kill(os.getpid(), signal.SIGINT)", "pass")
    code = code.replace(
        "runpy.run_module",
        "import atexit; atexit.register(lambda: print(seen[0], file=sys.stderr)); runpy.run_module",
    )
    done = subprocess.run(
        [sys.executable, "-c", code, "0"],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        env=_env(),
        cwd=tmp_path,
        preexec_fn=_limit_memory,
    )
    assert done.returncode == 0, done.stderr
    return int(done.stderr.strip().splitlines()[-1])


def test_sigint_during_the_cli_imports_exits_130_without_traceback(tmp_path):
    lookups = _count_lookups(tmp_path)
    assert lookups > 10
    rng = random.Random(18)
    for k in sorted({1, 2, 3, lookups, *rng.sample(range(1, lookups + 1), 8)}):
        done = subprocess.run(
            [sys.executable, "-c", _AT_IMPORT, str(k)],
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            env=_env(),
            cwd=tmp_path,
            preexec_fn=_limit_memory,
        )
        assert "Traceback" not in done.stderr, (k, done.stderr[-3000:])
        assert done.returncode == 130, (k, done.returncode, done.stderr)
        assert done.stderr.strip().splitlines() == ["dampstab: interrupted"], (k, done.stderr)


#: frames before any dampstab handler exists: the interpreter's site (the editable
#: install's finder), runpy looking the package up, dampstab/__init__.py
_UNCOVERED = ("<frozen site>", "site-packages", "<frozen runpy>", "dampstab/__init__.py")


def test_sigint_at_random_delays(tmp_path):
    rng = random.Random(1918)
    for _ in range(12):
        proc = subprocess.Popen(
            [sys.executable, "-m", "dampstab", "classify", "--ax", "-1", "--av", "-1"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
            cwd=tmp_path,
            preexec_fn=_limit_memory,
        )
        time.sleep(rng.uniform(0.0, 0.15))
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=TIMEOUT)
        if "Traceback" in stderr:
            frames = [line for line in stderr.splitlines() if line.strip().startswith("File")]
            last_dampstab = [f for f in frames if "dampstab" in f or "runpy" in f or "site" in f]
            # a traceback only from before dampstab's first handler
            assert last_dampstab and any(u in last_dampstab[-1] for u in _UNCOVERED), stderr
            assert not any("dampstab/cli" in f or "__main__.py" in f for f in frames), stderr
        else:
            assert proc.returncode in (0, 130, -signal.SIGINT), (proc.returncode, stderr)
