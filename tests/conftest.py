"""Shared pytest setup.

Tests draw figures without a display: select matplotlib's non-interactive Agg
backend before anything imports it. Only the environment variable is set, so
matplotlib itself is not imported here (tests may check that ``import dampstab``
does not load it).

The integrators' derivations are cached on disk (dampstab._cache) in a directory of the
session's own, unless ``DAMPSTAB_CACHE_DIR`` names one: the suite writes nothing to the
user's cache, and its processes share what the first derived.
"""

import atexit
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

os.environ["MPLBACKEND"] = "Agg"
if "DAMPSTAB_CACHE_DIR" not in os.environ:
    os.environ["DAMPSTAB_CACHE_DIR"] = tempfile.mkdtemp(prefix="dampstab-test-cache-")
    atexit.register(shutil.rmtree, os.environ["DAMPSTAB_CACHE_DIR"], ignore_errors=True)

ROOT = Path(__file__).resolve().parent.parent

#: report commands of the docs that other tests check too (each run takes 2 to 7 s)
DEFAULT_REPORT_COMMAND = "dampstab report --out reports"  # the README's quick start
SPH_REPORT_COMMAND = (
    "dampstab report --out sph_report --scene examples/sph_column.toml --quick --no-workprecision"
)
SHARED_REPORT_COMMANDS = (DEFAULT_REPORT_COMMAND, SPH_REPORT_COMMAND)


def pytest_collection_finish(session):
    """Start tests/_forked.py's server now if a selected test's module uses it: its imports
    and derivations run while the first tests do."""
    forked = sys.modules.get("_forked")
    if forked is None or session.config.option.collectonly:
        return
    if any(getattr(getattr(item, "module", None), "run_forked", None) for item in session.items):
        forked.start()


@pytest.fixture(scope="session")
def shared_report(tmp_path_factory):
    """``shared_report(command)``: one of :data:`SHARED_REPORT_COMMANDS`, run once per session.

    Each runs with warnings as errors, in a fresh directory where ``examples/`` points at
    the repository's (as test_readme.py runs the docs' commands): the quick start in a fresh
    interpreter (test_report.py compares its bytes with a run in another one), the others
    as processes forked from a started interpreter (tests/_forked.py). test_readme.py runs
    them as console examples; test_report.py reads what they wrote (the quick start's bytes
    against a second run and the committed reports/, the SPH report's tables). Returns the
    finished process and the report's directory.
    """
    runs = {}

    def run(command: str) -> tuple[subprocess.CompletedProcess[str], Path]:
        assert command in SHARED_REPORT_COMMANDS, command
        if command not in runs:
            cwd = tmp_path_factory.mktemp("report")
            (cwd / "examples").symlink_to(ROOT / "examples")
            argv = shlex.split(command)[1:]
            if command == DEFAULT_REPORT_COMMAND:
                proc = subprocess.run(
                    [sys.executable, "-W", "error", "-m", "dampstab", *argv],
                    capture_output=True,
                    text=True,
                    timeout=1200,
                    cwd=cwd,
                )
            else:
                from _forked import run_forked

                proc = run_forked(*argv, cwd=cwd, warnings_as_errors=True, timeout=1200)
            runs[command] = (proc, cwd / argv[argv.index("--out") + 1])
        return runs[command]

    return run
