"""Issue 18 (part): nothing lost -- safe outputs, bounded reads, no traceback.

Every reproduction of the issue is a test here. Each CLI run is a process with an
address-space limit (``RLIMIT_AS``, 2 GiB) and a timeout, so a regression (reading
/dev/zero into memory, blocking on a FIFO) fails instead of hanging the suite: forked from
a started interpreter (tests/_forked.py; running, for the tests that signal a command), or a
fresh subprocess where the signal lands during the imports -- except
the few successful reports whose written files are all that is checked (a report at a
repository root with --force, with ``..`` in --out, over a report without manifest):
those run in-process (tests/_cli.py), each about 1 s less than its process.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import resource
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _cli import run_main
from _forked import ForkedProcess, popen_forked, run_forked
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dampstab.report as rep
import dampstab.report._compose as rep_compose
import dampstab.report._write as rep_write
from dampstab import _io
from dampstab._io import InputFileError, OutputPathError
from dampstab._validation import SceneError
from dampstab.particles import load_scene, scene_from_dict

MEMORY_LIMIT = 2 * 2**30
TIMEOUT = 60

CHAIN = """\
dimension = 1

[particles]
mass = 0.5
positions = [0.0, 1.0, 2.0, 3.0]
fixed = [0, 3]
velocities = [0.0, 0.3, -0.2, 0.0]

[[forces]]
type = "springs"
name = "chain"
pairs = [[0, 1], [1, 2], [2, 3]]
k = 50.0

[integrator]
method = "symplectic_euler"
dt = 0.05
duration = 1.0
"""

#: the smallest report (about 2 s): one system, one method, no scene, no timing runs
REPORT_ARGS = ["--quick", "--no-workprecision", "--no-scene", "--methods", "rk4"]
OLD_SYSTEM = ["--ax", "-1", "--av", "-0.1"]
NEW_SYSTEM = ["--ax", "-4", "--av", "-0.5"]


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env.pop("COLUMNS", None)
    return env


def run_cli(
    *args: str | os.PathLike[str], cwd: Path, timeout: float = TIMEOUT, stdin_file=None
) -> subprocess.CompletedProcess:
    """A process under the address-space limit, forked from a started interpreter
    (tests/_forked.py; stdin /dev/null or ``stdin_file``)."""
    return run_forked(
        *args, cwd=cwd, stdin_file=stdin_file, env=_env(), memory=MEMORY_LIMIT, timeout=timeout
    )


def popen_forked_cli(*args: str | os.PathLike[str], cwd: Path) -> ForkedProcess:
    """A running forked process under the address-space limit, to signal (tests/_forked.py)."""
    return popen_forked(*args, cwd=cwd, env=_env(), memory=MEMORY_LIMIT, timeout=TIMEOUT)


def popen_cli(*args: str | os.PathLike[str], cwd: Path) -> subprocess.Popen:
    """A fresh interpreter (the tests of an interrupt during its imports)."""
    return subprocess.Popen(
        [sys.executable, "-m", "dampstab", *map(str, args)],
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_limit_memory,
        env=_env(),
    )


def one_error_line(proc: subprocess.CompletedProcess, *fragments: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


def no_temporaries(directory: Path) -> None:
    hidden = [
        p.name
        for p in directory.iterdir()
        if p.name.startswith(".") and p.name not in (rep.MANIFEST_NAME, ".git")
    ]
    assert not hidden, hidden
    assert not [p.name for p in directory.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture
def scene_path(tmp_path: Path) -> Path:
    path = tmp_path / "victim.toml"
    path.write_text(CHAIN)
    return path


# --------------------------------------------------------------------------- outputs


def test_simulate_refuses_a_character_device(tmp_path, scene_path):
    node = tmp_path / "NODE"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("mknod needs privileges")
    proc = run_cli("simulate", scene_path, "--out", node, cwd=tmp_path)
    one_error_line(proc, "character device")
    assert stat.S_ISCHR(os.lstat(node).st_mode)


def test_simulate_refuses_a_fifo_without_blocking(tmp_path, scene_path):
    fifo = tmp_path / "FIFO"
    os.mkfifo(fifo)
    proc = run_cli("simulate", scene_path, "--out", fifo, cwd=tmp_path, timeout=30)
    one_error_line(proc, "FIFO")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_simulate_refuses_a_symlink_to_a_special_file(tmp_path, scene_path):
    link = tmp_path / "LINK"
    link.symlink_to("/dev/null")
    proc = run_cli("simulate", scene_path, "--out", link, cwd=tmp_path)
    one_error_line(proc, "symbolic link", "character device")
    assert os.readlink(link) == "/dev/null"
    # a link to the process's own stdout (here a pipe) is refused the same way
    stdout_link = tmp_path / "STDOUT"
    stdout_link.symlink_to("/proc/self/fd/1")
    proc = run_cli("simulate", scene_path, "--out", stdout_link, cwd=tmp_path)
    one_error_line(proc, "symbolic link")
    assert stdout_link.is_symlink()


def test_simulate_writes_through_a_symlink_to_a_regular_file(tmp_path, scene_path):
    import numpy as np

    real = tmp_path / "real.npz"
    real.write_bytes(b"old")
    link = tmp_path / "link.npz"
    link.symlink_to(real.name)
    proc = run_cli("simulate", scene_path, "--out", link, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert link.is_symlink()
    with np.load(real) as data:
        assert set(data.files) == {"t", "x", "v", "energy"}


def test_dev_null_is_never_replaced(tmp_path, scene_path):
    one_error_line(run_cli("simulate", scene_path, "--out", "/dev/null", cwd=tmp_path), "device")
    with pytest.raises(OutputPathError, match="character device"):
        _io.check_output_file("/dev/null")
    with pytest.raises(OutputPathError, match="character device"), _io.atomic_write("/dev/null"):
        pass
    assert stat.S_ISCHR(os.lstat("/dev/null").st_mode)


def test_simulate_refuses_to_overwrite_its_own_scene(tmp_path, scene_path):
    before = scene_path.read_bytes()
    proc = run_cli("simulate", scene_path, "--out", scene_path, cwd=tmp_path)
    one_error_line(proc, "input file")
    hard = tmp_path / "hard.toml"
    os.link(scene_path, hard)
    one_error_line(run_cli("simulate", scene_path, "--out", hard, cwd=tmp_path), "input file")
    soft = tmp_path / "soft.npz"
    soft.symlink_to(scene_path.name)
    one_error_line(run_cli("simulate", soft, "--out", scene_path, cwd=tmp_path), "input file")
    assert scene_path.read_bytes() == before


@pytest.mark.parametrize("out", ["some/newdir/", "existing", "existing/", ""])
def test_simulate_out_naming_a_directory_is_refused(tmp_path, scene_path, out):
    (tmp_path / "existing").mkdir()
    proc = run_cli("simulate", scene_path, "--out", out, cwd=tmp_path)
    one_error_line(proc, "--out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing", "victim.toml"]
    assert not list((tmp_path / "existing").iterdir())


def test_a_254_byte_output_name_works(tmp_path, scene_path):
    name = "n" * 250 + ".npz"
    proc = run_cli("simulate", scene_path, "--out", name, "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / name).is_file()
    no_temporaries(tmp_path)
    # a too long name is refused before the run, with the file system's limit
    one_error_line(run_cli("simulate", scene_path, "--out", "n" * 256, cwd=tmp_path), "too long")


def test_temporary_names_stay_short():
    assert len(_io.temp_prefix("n" * 254)) <= 66
    assert len(os.fsencode(_io.temp_prefix("é" * 200))) <= 66


def test_scene_save_refuses_special_files(tmp_path, scene_path):
    scene = load_scene(scene_path)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputPathError, match="FIFO"):
        scene.save(fifo)
    with pytest.raises(OutputPathError, match="directory"):
        scene.save(tmp_path)


# --------------------------------------------------------------------------- the report


def _report(
    out: str | Path, system: list[str], cwd: Path, *extra: str
) -> subprocess.CompletedProcess:
    return run_cli("report", "--out", out, *REPORT_ARGS, *system, *extra, cwd=cwd)


def _report_in_process(out: str | Path, system: list[str], *extra: str):
    return run_main("report", "--out", out, *REPORT_ARGS, *system, *extra)


@pytest.fixture(scope="module")
def report_versions(tmp_path_factory) -> tuple[dict[str, bytes], dict[str, bytes]]:
    """The old and the new report, each written whole (the report bytes are deterministic)."""
    root = tmp_path_factory.mktemp("versions")
    versions = []
    for name, system in (("old", OLD_SYSTEM), ("new", NEW_SYSTEM)):
        proc = _report(root / name, system, root)
        assert proc.returncode == 0, proc.stderr
        versions.append(snapshot(root / name))
    assert versions[0]["index.md"] != versions[1]["index.md"]
    return versions[0], versions[1]


def _own(files: dict[str, bytes]) -> dict[str, bytes]:
    return {k: v for k, v in files.items() if k != "keep.txt"}


def _wait_for_staging(directory: Path, proc: ForkedProcess, deadline: float) -> bool:
    """Poll until a staging directory (``.ds-*``) appears beside or inside ``directory``."""
    places = (directory.parent, directory)
    while time.monotonic() < deadline and proc.poll() is None:
        for place in places:
            with_staging = [e for e in os.listdir(place) if e.startswith(rep._STAGE_PREFIX)]
            if with_staging:
                return True
        time.sleep(0.0005)
    return False


#: delay x signal x (swap, in-place), 6 runs instead of the 16 of the full product (each is
#: a whole report, ~2 s): every delay, every signal with both kinds of write, and the two
#: shortest delays (nearest the staging) with both signals and both kinds
INTERRUPTIONS = [
    pytest.param(delay_ms, sig, foreign, id=f"{delay_ms}-{sig.name[3:]}-{kind}")
    for delay_ms, sig, foreign, kind in [
        (0, signal.SIGINT, False, "swap"),
        (0, signal.SIGTERM, True, "in-place"),
        (2, signal.SIGTERM, False, "swap"),
        (2, signal.SIGINT, True, "in-place"),
        (8, signal.SIGINT, False, "swap"),
        (32, signal.SIGTERM, True, "in-place"),
    ]
]


@pytest.mark.slow
@pytest.mark.parametrize(("delay_ms", "sig", "foreign"), INTERRUPTIONS)
def test_interrupted_report_keeps_the_old_one_or_is_the_new_one(
    tmp_path, report_versions, foreign, sig, delay_ms
):
    old, new = report_versions
    out = tmp_path / "out"
    out.mkdir()
    for name, data in old.items():
        (out / name).write_bytes(data)
    if foreign:
        (out / "keep.txt").write_text("not the report's")
    proc = popen_forked_cli("report", "--out", out, *REPORT_ARGS, *NEW_SYSTEM, cwd=tmp_path)
    try:
        seen = _wait_for_staging(out, proc, time.monotonic() + TIMEOUT)
        time.sleep(delay_ms / 1000)
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in stderr
    after = snapshot(out)
    if foreign:
        assert after.pop("keep.txt") == b"not the report's"
    assert after in (old, new), sorted(after)
    no_temporaries(out)
    no_temporaries(tmp_path)
    # one line or nothing (a signal that lands after the run, while Python exits, kills it)
    assert stderr.strip().splitlines() in ([], ["dampstab report: interrupted"]), stderr
    if proc.returncode == 130:
        assert stderr.strip() == "dampstab report: interrupted"
    if after == old:  # interrupted before the commit: never a success
        assert seen and proc.returncode in (130, -sig), (proc.returncode, stderr)
    else:  # the commit was done: complete, and 0 only if the signal came after the run
        assert proc.returncode in (0, 130, -sig), (proc.returncode, stderr)


def _write_many(directory: str, tag: str, count: int) -> None:
    for _ in range(count):
        report = rep.Report(
            "t",
            tuple(
                rep.FigureEntry(f"f{j}.png", f"F{j}", "c", f"{tag}-{j}".encode() * 1000)
                for j in range(5)
            ),
            (),
            f"# {tag}\n",
            f"<html>{tag}</html>\n",
        )
        rep.write_report(report, directory)


def _consistent(files: dict[str, bytes]) -> bool:
    tag = files["index.md"].decode()[2:].strip()
    return files["index.html"] == f"<html>{tag}</html>\n".encode() and all(
        files[f"f{j}.png"] == f"{tag}-{j}".encode() * 1000 for j in range(5)
    )


def test_concurrent_writers_never_mix(tmp_path):
    out = tmp_path / "out"
    ctx = multiprocessing.get_context("fork")
    writers = [ctx.Process(target=_write_many, args=(str(out), tag, 15)) for tag in "AB"]
    for w in writers:
        w.start()
    # a reader holding the directory open sees one report at a time (the swap is one step)
    deadline = time.monotonic() + TIMEOUT
    checked = 0
    while any(w.is_alive() for w in writers) and time.monotonic() < deadline:
        try:
            fd = os.open(out, os.O_RDONLY | os.O_DIRECTORY)
        except FileNotFoundError:
            continue
        try:
            files = {}
            for name in ["index.md", "index.html"] + [f"f{j}.png" for j in range(5)]:
                with open(os.open(name, os.O_RDONLY, dir_fd=fd), "rb") as fh:
                    files[name] = fh.read()
        except FileNotFoundError:  # the old directory being emptied after a swap
            continue
        finally:
            os.close(fd)
        assert _consistent(files), {k: v[:8] for k, v in files.items()}
        checked += 1
    for w in writers:
        w.join(TIMEOUT)
        assert w.exitcode == 0
    final = snapshot(out)
    final.pop(rep.MANIFEST_NAME)
    assert _consistent(final)
    no_temporaries(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_concurrent_writers_with_foreign_files_leave_one_whole_report(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    ctx = multiprocessing.get_context("fork")
    writers = [ctx.Process(target=_write_many, args=(str(out), tag, 15)) for tag in "AB"]
    for w in writers:
        w.start()
    for w in writers:
        w.join(TIMEOUT)
        assert w.exitcode == 0
    final = snapshot(out)
    assert final.pop("keep.txt") == b"mine"
    final.pop(rep.MANIFEST_NAME)
    assert _consistent(final)
    no_temporaries(out)


@pytest.mark.slow
def test_report_at_a_repository_root_refuses_a_foreign_index(tmp_path):
    repo = tmp_path / "repo"
    (repo / ".git").mkdir(parents=True)
    (repo / "index.md").write_text("# my project\n")
    (repo / "README.md").write_text("readme\n")
    proc = _report(repo, OLD_SYSTEM, repo)
    one_error_line(proc, "index.md", "not written by dampstab", "--force")
    assert (repo / "index.md").read_text() == "# my project\n"
    assert sorted(p.name for p in repo.iterdir()) == [".git", "README.md", "index.md"]
    proc = _report_in_process(repo, OLD_SYSTEM, "--force")
    assert proc.returncode == 0, proc.stderr
    assert "dampstab" in (repo / "index.md").read_text()
    assert (repo / "README.md").read_text() == "readme\n"
    assert (repo / ".git").is_dir()
    no_temporaries(repo)
    # now the report is dampstab's own: rewriting needs no --force
    assert _report_in_process(repo, NEW_SYSTEM).returncode == 0


def test_write_report_refuses_a_foreign_figure_and_a_directory_in_the_way(tmp_path):
    tiny = rep.Report("t", (rep.FigureEntry("a.png", "A", "c", b"png"),), (), "# x\n", "<p>\n")
    (tmp_path / "a.png").write_bytes(b"my picture")
    with pytest.raises(rep.ReportOutputError, match="a.png"):
        rep.write_report(tiny, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
    (tmp_path / "a.png").unlink()
    (tmp_path / "index.md").mkdir()
    with pytest.raises(rep.ReportOutputError, match="not a regular file"):
        rep.write_report(tiny, tmp_path, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.md"]


@pytest.mark.slow  # (with the interrupted reports: report_versions, two reports)
def test_a_previous_report_without_manifest_is_recognized(tmp_path, report_versions):
    old, _ = report_versions
    out = tmp_path / "legacy"
    out.mkdir()
    for name, data in old.items():
        if name != rep.MANIFEST_NAME:  # as written before the manifest existed
            (out / name).write_bytes(data)
    proc = _report_in_process(out, NEW_SYSTEM)
    assert proc.returncode == 0, proc.stderr


def test_stale_figures_of_the_old_report_go_foreign_files_stay(tmp_path):
    def tiny(*names: str) -> rep.Report:
        figures = tuple(rep.FigureEntry(n, n, "c", n.encode()) for n in names)
        return rep.Report("t", figures, (), "# x\n", "<p>\n")

    (tmp_path / "keep.txt").write_text("mine")
    rep.write_report(tiny("a.png", "b.png"), tmp_path)
    rep.write_report(tiny("a.png"), tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["a.png", "index.md", "index.html", "keep.txt", rep.MANIFEST_NAME]
    )


def test_report_out_with_dotdot_leaves_no_stray_directory(tmp_path, monkeypatch):
    (tmp_path / "a").mkdir()
    monkeypatch.chdir(tmp_path)
    proc = _report_in_process("a/x/../dotdot", OLD_SYSTEM)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["dotdot"]
    assert (tmp_path / "a" / "dotdot" / "index.md").is_file()


def test_report_out_empty_is_refused(tmp_path):
    proc = _report("", OLD_SYSTEM, tmp_path)
    one_error_line(proc, "empty")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(rep.ReportOutputError, match="empty"):
        rep.write_report(rep.Report("t", (), (), "", ""), "")


def test_failed_report_removes_the_parents_it_made(tmp_path, monkeypatch):
    tiny = rep.Report("t", (rep.FigureEntry("a.png", "A", "c", b"png"),), (), "# x\n", "<p>\n")

    def broken(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rep_write, "_stage", broken)
    with pytest.raises(KeyboardInterrupt):
        rep.write_report(tiny, tmp_path / "p" / "q" / "r")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- the npz write


def _big_scene(path: Path, n: int = 4000) -> None:
    positions = ", ".join(f"[{i}.0, 0.0, 0.0]" for i in range(n))
    pairs = ", ".join(f"[{i}, {i + 1}]" for i in range(n - 1))
    path.write_text(
        f"dimension = 3\n\n[particles]\nmass = 1.0\npositions = [{positions}]\nfixed = [0]\n"
        f'\n[[forces]]\ntype = "springs"\nname = "chain"\npairs = [{pairs}]\nk = 1.0\n'
        '\n[integrator]\nmethod = "symplectic_euler"\ndt = 0.01\nduration = 8.0\n'
    )


@pytest.mark.slow
@pytest.mark.parametrize("delay_ms", [0, 5, 20])
def test_sigterm_then_sigint_during_the_npz_write(tmp_path, delay_ms):
    scene = tmp_path / "big.toml"
    _big_scene(scene)
    out = tmp_path / "traj.npz"
    out.write_bytes(b"previous result")
    proc = popen_forked_cli("simulate", scene, "--out", out, "--json", cwd=tmp_path)
    try:
        deadline = time.monotonic() + TIMEOUT
        writing = False
        while time.monotonic() < deadline and proc.poll() is None and not writing:
            writing = any(p.endswith(".tmp") for p in os.listdir(tmp_path))
            time.sleep(0.001)
        assert writing, "the npz write never started"
        time.sleep(delay_ms / 1000)
        proc.send_signal(signal.SIGTERM)
        time.sleep(0.005)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    assert proc.returncode == 130, (proc.returncode, stderr)
    assert stderr.strip().splitlines() == ["dampstab simulate: interrupted"]
    assert stdout == ""
    assert out.read_bytes() == b"previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.toml", "traj.npz"]


def test_a_forked_command_left_running_does_not_put_the_next_one_out_of_step(tmp_path, scene_path):
    # (the test harness itself: a signal test that fails before it waits for its process
    # leaves it running; the next forked command kills and reaps it first, and gets its own
    # reply; a signal to the ended process is dropped)
    long_run = ["--dt", "1e-4", "--duration", "1e5", "--max-steps", "10000000000", "--json"]
    proc = popen_forked_cli("simulate", scene_path, *long_run, cwd=tmp_path)
    assert proc.poll() is None
    done = run_cli("classify", "--ax", "-4", "--av", "-0.4", cwd=tmp_path)
    assert done.returncode == 0 and "under-damped" in done.stdout, done
    assert proc.returncode == -signal.SIGKILL
    proc.send_signal(signal.SIGINT)
    assert proc.poll() == -signal.SIGKILL


def test_a_zip_error_after_an_interrupt_is_the_interrupt(tmp_path):
    target = tmp_path / "x.bin"

    def cut_short():
        with _io.atomic_write(target, "wb") as fh:
            fh.write(b"partial")
            try:
                raise KeyboardInterrupt
            finally:
                # what zipfile does on close after an interrupted write: a ValueError
                raise ValueError("Can't close the ZIP file while there is an open writing handle")

    with pytest.raises(KeyboardInterrupt):
        cut_short()
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- names


NAMES = st.text(min_size=1, max_size=40).filter(lambda s: s.strip())


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(name=NAMES)
def test_any_force_name_round_trips_through_save_and_load(tmp_path, name):
    scene = scene_from_dict(
        {
            "dimension": 1,
            "particles": {"mass": 1.0, "positions": [0.0, 1.0], "fixed": [0]},
            "forces": [{"type": "springs", "name": name, "pairs": [[0, 1]], "k": 4.0}],
        }
    )
    path = tmp_path / "named.toml"
    scene.save(path)
    again = load_scene(path)
    assert [t.name for t in again.force_terms] == [name]


def test_a_lone_surrogate_name_is_refused_on_save(tmp_path):
    from dampstab._validation import InvalidParameterError
    from dampstab.particles._scene_file import _toml_string

    with pytest.raises(InvalidParameterError, match="surrogate"):
        _toml_string("a\ud800")


def test_scene_prints_names_with_control_characters_escaped(tmp_path):
    path = tmp_path / "esc.toml"
    path.write_text(CHAIN.replace('name = "chain"', 'name = "x\\u001b[2J\\u001b]0;pwned\\u0007y"'))
    proc = run_cli("scene", path, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "\x1b" not in proc.stdout and "\x07" not in proc.stdout
    assert "x\\x1b[2J" in proc.stdout
    proc = run_cli("simulate", path, "--dt", "-1", cwd=tmp_path)
    assert "\x1b" not in proc.stderr


def test_printable_escapes_controls_and_bidi():
    from dampstab.cli._common import printable

    assert printable("a\x1bb\x00c\u202ed\x9b") == "a\\x1bb\\x00c\\u202ed\\x9b"
    assert printable("é ü ✓") == "é ü ✓"


# --------------------------------------------------------------------------- bounded reads


COMMANDS = ["scene", "simulate", "tradeoff", "report", "csv"]


def _path_inputs(path: str, tmp_path: Path) -> list[list[str]]:
    return [
        ["scene", path],
        ["simulate", path],
        ["tradeoff", path],
        ["report", "--out", str(tmp_path / "r"), "--quick", "--scene", path],
        ["classify", "--csv", path],
    ]


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
@pytest.mark.parametrize(
    "command", range(5), ids=["scene", "simulate", "tradeoff", "report", "csv"]
)
def test_devices_as_inputs_are_refused_at_once(tmp_path, device, command):
    args = _path_inputs(device, tmp_path)[command]
    start = time.monotonic()
    proc = run_cli(*args, cwd=tmp_path, timeout=30)
    one_error_line(proc, device, "character device")
    assert time.monotonic() - start < 20
    assert not (tmp_path / "r").exists()


def test_a_fifo_as_input_does_not_block(tmp_path):
    fifo = tmp_path / "in.toml"
    os.mkfifo(fifo)
    one_error_line(run_cli("scene", fifo, cwd=tmp_path, timeout=30), "FIFO")


@pytest.mark.parametrize(
    "command", range(5), ids=["scene", "simulate", "tradeoff", "report", "csv"]
)
def test_oversized_inputs_are_refused_with_size_and_limit(tmp_path, command):
    path = tmp_path / "big.in"
    limit = _io.CSV_MAX_BYTES if command == 4 else _io.SCENE_MAX_BYTES
    with open(path, "wb") as fh:  # sparse: no disk, and it is never read
        fh.truncate(limit + 1)
    proc = run_cli(*_path_inputs(str(path), tmp_path)[command], cwd=tmp_path, timeout=30)
    one_error_line(proc, "big.in", f"{limit + 1} bytes", f"{limit >> 20} MiB")


def test_read_limited_states_the_limit():
    with pytest.raises(InputFileError, match="not a regular file"):
        _io.read_limited("/dev/zero", 10, "thing")
    import io

    with pytest.raises(InputFileError, match="limit of 10 bytes"):
        _io.read_limited_stream(io.BytesIO(b"x" * 11), 10, "stdin")
    assert _io.read_limited_stream(io.BytesIO(b"x" * 10), 10) == b"x" * 10


def test_csv_on_stdin_is_bounded(tmp_path):
    proc = run_cli("classify", "--csv", "-", cwd=tmp_path, timeout=60, stdin_file="/dev/zero")
    one_error_line(proc, "limit of 256 MiB")


@pytest.mark.parametrize("depth", [65, 500, 100_000])
def test_deeply_nested_toml_is_refused_before_parsing(tmp_path, depth):
    path = tmp_path / "deep.toml"
    path.write_text("dimension = 1\nx = " + "[" * depth + "]" * depth + "\n")
    one_error_line(run_cli("scene", path, cwd=tmp_path), "deep.toml", "line 2", "limit of 64")
    with pytest.raises(SceneError, match="nested deeper"):
        load_scene(path)


def test_toml_depth_ignores_brackets_in_strings_and_comments():
    text = (
        'a = "[[[[" # [[[[[[\n'
        "b = '[[[[[['\n"
        'c = """\n[[[[[[\n"""\n'
        "d = '''[[[[[['''\n"
        'e = "\\"[[[[[["\n'
        "f = [[1], {g = [2]}]\n"
    )
    _io.check_toml_depth(text, 3)
    with pytest.raises(InputFileError):
        _io.check_toml_depth(text, 2)


def test_toml_with_a_byte_order_mark_loads(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + CHAIN.encode())
    assert load_scene(path).n_particles == 4
    assert run_cli("scene", path, cwd=tmp_path).returncode == 0


def test_huge_integer_in_toml_is_a_scene_error(tmp_path):
    path = tmp_path / "int.toml"
    path.write_text("dimension = " + "9" * 5000 + "\n")
    with pytest.raises(SceneError, match="int.toml"):
        load_scene(path)


# --------------------------------------------------------------------------- main's net


@pytest.mark.parametrize(
    ("exc", "word"),
    [
        (RecursionError("maximum recursion depth exceeded"), "nested"),
        (MemoryError(), "memory"),
        (OverflowError("int too large"), "overflow"),
    ],
)
def test_main_maps_resource_errors_to_one_line(monkeypatch, capsys, scene_path, exc, word):
    import dampstab.particles as particles
    from dampstab.cli import main

    def explode(path):
        raise exc

    monkeypatch.setattr(particles, "load_scene", explode)
    assert main(["scene", str(scene_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and word in err and "Traceback" not in err


def test_a_swallowed_interrupt_never_exits_0_nor_commits(monkeypatch, capsys, tmp_path):
    from dampstab.cli import main

    out = tmp_path / "r"
    real_compose = rep.compose_report

    def compose_and_swallow(**options):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.1)
        except KeyboardInterrupt:
            pass  # what a careless library does
        return real_compose(**options)

    monkeypatch.setattr(rep_compose, "compose_report", compose_and_swallow)
    status = main(["report", "--out", str(out), *REPORT_ARGS, *OLD_SYSTEM])
    assert status == 130
    assert capsys.readouterr().err.strip().splitlines() == ["dampstab report: interrupted"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("delay", [0.05, 0.1, 0.2, 0.3])
def test_sigint_while_importing_prints_no_traceback(tmp_path, scene_path, delay):
    proc = popen_cli("scene", scene_path, cwd=tmp_path)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=TIMEOUT)
    # On a loaded machine the signal can land in the interpreter's own start-up (site.py,
    # before any dampstab code runs), which no program can cover: such a traceback has no
    # frame in dampstab's files. Any traceback through dampstab's code fails.
    package = str(Path(rep.__file__).resolve().parents[1]) + os.sep  # dampstab/'s directory
    assert "Traceback" not in stderr or package not in stderr, stderr
    if "Traceback" in stderr:
        return
    if proc.returncode != 0:  # (a fast machine may have finished)
        assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, stderr)


# --------------------------------------------------------------------------- --max-steps


def test_simulate_max_steps(tmp_path, scene_path):
    import inspect

    from dampstab.particles import simulate

    proc = run_cli("simulate", scene_path, "--max-steps", "5", cwd=tmp_path)
    one_error_line(proc, "max_steps")
    if "max_steps" in inspect.signature(simulate).parameters:
        proc = run_cli("simulate", scene_path, "--max-steps", "20", "--json", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)["steps"] == 20
    bad = run_cli("simulate", scene_path, "--max-steps", "0", cwd=tmp_path)
    assert bad.returncode == 2 and "--max-steps" in bad.stderr


def _tiny(tag: str) -> rep.Report:
    figure = rep.FigureEntry("a.png", "A", "c", tag.encode())
    return rep.Report("t", (figure,), (), f"# {tag}\n", f"<p>{tag}\n")


def test_swap_without_rename_exchange_moves_the_old_report_aside(tmp_path, monkeypatch):
    out = tmp_path / "out"
    rep.write_report(_tiny("old"), out)
    monkeypatch.setattr(rep_write, "_exchange", lambda a, b: False)
    rep.write_report(_tiny("new"), out)
    assert (out / "a.png").read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_report_into_the_working_directory_keeps_it(tmp_path, monkeypatch):
    out = tmp_path / "out"
    rep.write_report(_tiny("old"), out)
    monkeypatch.chdir(out)
    rep.write_report(_tiny("new"), ".")
    assert os.path.samefile(os.getcwd(), out)  # not swapped away under our feet
    assert (out / "a.png").read_bytes() == b"new"
    no_temporaries(out)
