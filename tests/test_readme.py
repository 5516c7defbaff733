"""The README's and the user guide's examples run: every ```python block (the README's, then
the guide pages' in the order of the guide, one namespace) and every ``$ command`` line of the
```console blocks.

A console line may end with ``# exit N`` to state its expected exit status (default 0).
Everything runs in a temporary directory where ``examples/`` points at the repository's.
A ``dampstab`` line runs as ``python -m dampstab`` in a process forked from a started
interpreter (tests/_forked.py: the process's exit status and stderr, without paying the
imports each time), a pipeline through the shell, and the report commands that
test_report.py checks too once per session (conftest.shared_report).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from _forked import run_forked
from conftest import SHARED_REPORT_COMMANDS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: the user guide's pages, in the order of docs/index.md's toctree
GUIDE = [
    ROOT / "docs" / "guide" / f"{name}.md"
    for name in ("core", "integrators", "scenes", "sph", "tradeoff", "report", "sweep")
]
FENCE = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)


def blocks(kind: str) -> list[str]:
    pages = [README, *(page for page in GUIDE if page.exists())]
    return [
        body for page in pages for lang, body in FENCE.findall(page.read_text()) if lang == kind
    ]


def console_commands() -> list[tuple[str, int]]:
    out = []
    for body in blocks("console"):
        for line in body.splitlines():
            if line.startswith("$ "):
                cmd = line[2:]
                expected = 0
                m = re.search(r"#\s*exit\s+(\d+)\s*$", cmd)
                if m:
                    expected = int(m.group(1))
                    cmd = cmd[: m.start()].rstrip()
                if (cmd, expected) not in out:  # (a command shown twice is run once)
                    out.append((cmd, expected))
    return out


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    if (ROOT / "examples").exists():
        (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_readme_has_the_two_quick_start_commands():
    text = README.read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [b.strip() for lang, b in FENCE.findall(quick) if lang == "bash"]
    assert len(commands) == 2
    assert commands[1] == 'pip install -e ".[test]" && python -m pytest -q'
    ci = (ROOT / ".ci" / "run").read_text()
    assert commands[1] in ci.splitlines()  # CI calls the test command verbatim


@pytest.mark.slow
def test_python_examples_run(workdir):
    code = "\n\n".join(blocks("python"))
    assert code.strip(), "the README has python examples"
    env = {"__name__": "__readme__"}
    exec(compile(code, "README.md + docs/guide", "exec"), env)  # noqa: S102 - our own docs


def _marked(command: str, expected: int):
    """A report of systems takes 2 to 7 s: slow (a scene's, under 1 s, is not)."""
    slow = command.startswith("dampstab report ") and expected == 0 and "--scene" not in command
    return pytest.param(command, expected, marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize(
    ("command", "expected"),
    [_marked(command, expected) for command, expected in console_commands()],
)
def test_console_examples_run(workdir, request, command, expected):
    argv = shlex.split(command, posix=True)
    if command in SHARED_REPORT_COMMANDS:
        # run once for this and test_report.py (conftest.py; with -W error: stricter)
        proc, _ = request.getfixturevalue("shared_report")(command)
    elif argv[0] == "dampstab":  # a process forked from a started interpreter (_forked.py)
        proc = run_forked(*argv[1:], timeout=600)
    else:  # a pipeline such as printf ... | dampstab ...
        shell_cmd = command.replace("dampstab ", f"{shlex.quote(sys.executable)} -m dampstab ")
        proc = subprocess.run(
            shell_cmd, shell=True, capture_output=True, text=True, timeout=600, env=os.environ
        )
    assert proc.returncode == expected, proc.stderr
    assert "Traceback" not in proc.stderr
