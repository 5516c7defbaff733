"""Shared pytest setup.

Tests draw figures without a display: select matplotlib's non-interactive Agg
backend before anything imports it. Only the environment variable is set, so
matplotlib itself is not imported here (tests may check that ``import dampstab``
does not load it).
"""

import os

os.environ["MPLBACKEND"] = "Agg"
