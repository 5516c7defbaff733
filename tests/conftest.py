"""Shared pytest setup.

Tests draw figures without a display: select matplotlib's non-interactive Agg
backend before anything imports it. Only the environment variable is set, so
matplotlib itself is not imported here (tests may check that ``import dampstab``
does not load it).
"""

import os
import subprocess
import sys

import pytest

os.environ["MPLBACKEND"] = "Agg"

#: the README's quick start, the default report (about 7 s)
DEFAULT_REPORT_COMMAND = "dampstab report --out reports"


@pytest.fixture(scope="session")
def default_report_run(tmp_path_factory):
    """``dampstab report --out reports`` once, in a fresh directory, warnings as errors.

    Two tests need exactly this run and only read it: test_readme.py (a console example of
    the README) and test_report.py (its bytes against a second run and the committed
    reports/). Returns the finished process and the directory the report went to.
    """
    cwd = tmp_path_factory.mktemp("default_report")
    argv = DEFAULT_REPORT_COMMAND.split()[1:]
    proc = subprocess.run(
        [sys.executable, "-W", "error", "-m", "dampstab", *argv],
        capture_output=True,
        text=True,
        timeout=1200,
        cwd=cwd,
    )
    return proc, cwd / "reports"
