"""The stability report: figures, tables of key numbers, ``index.md`` and ``index.html``.

:func:`build_report` computes every number with the library, draws every
figure with :mod:`dampstab.plots` (this module never imports matplotlib), and
writes into a directory:

* one image per figure (``.png`` or ``.svg``);
* ``index.md``: key numbers, the figures as relative links, their captions and
  the tables;
* ``index.html``: the same page, standalone: figures are embedded inline as
  base64 ``data:`` URIs, so the one file can be mailed or opened anywhere.

A scene with an SPH force (``type = "sph"``) also gets the tables of
:func:`cfl_tables`: per method, the stable step derived from the Jacobians
against the WCSPH rule ``dt ≤ C h/c`` and the effective Courant number
``C = dt c/h``, which is among the key numbers.

The default report covers :data:`DEFAULT_SYSTEMS` (one system per regime) with
:data:`DEFAULT_METHODS`, the built-in demo scene (:func:`default_scene`) and,
when :func:`dampstab.tradeoff` is available, a work-precision sweep. It is the
report committed under ``reports/``; regenerate it with
``dampstab report --out reports``.

Writing is staged and whole (:func:`write_report`): every file is first written
into a staging directory, and only when all are complete does the new report
replace the previous one, in one directory swap when the directory holds nothing
but the report, or file by file with signals held and the old files restored on
error when it holds other files too. An interruption leaves the previous report
and no temporary file; concurrent writers take turns (a lock); files in the
directory that the report does not own are never touched, and one it would
replace without having written it (e.g. a foreign ``index.md``) is refused unless
``force=True``.

Every number in a table is a library result formatted by :func:`format_number`
(six significant digits), so a reader — or a test — can parse it back with
:func:`parse_number` and recompute it.

Examples
--------
>>> format_number(0.1 + 0.2), parse_number("inf")
('0.3', inf)
>>> report = build_report("my_report", systems=[System("s", -4.0, -0.4)],
...                       methods=["rk4"], quick=True)  # doctest: +SKIP
>>> [p.name for p in report.files][-2:]  # doctest: +SKIP
['index.md', 'index.html']
"""

from __future__ import annotations

from dampstab._format import format_number, parse_number

# the private names below are re-exported for the tests (and docs) that read them here
from dampstab.regimes import Regime as Regime
from dampstab.regimes import damping_ratio as damping_ratio
from dampstab.report import _model, _scene, _write
from dampstab.report._compose import _accuracy_entry as _accuracy_entry
from dampstab.report._compose import _default_step as _default_step
from dampstab.report._compose import _free_response_entry as _free_response_entry
from dampstab.report._compose import _primary as _primary
from dampstab.report._compose import _regime_map_entry as _regime_map_entry
from dampstab.report._compose import _trajectory_entry as _trajectory_entry
from dampstab.report._compose import (
    build_report,
    compose_report,
    trajectory_steps,
)
from dampstab.report._model import (
    FigureEntry,
    Report,
    System,
    Table,
    decay_table,
    max_stable_step_table,
    step_analysis_table,
    systems_from_pairs,
    systems_table,
)
from dampstab.report._model import _regime_label as _regime_label
from dampstab.report._model import _Settings as _Settings
from dampstab.report._scene import _scene_figures as _scene_figures
from dampstab.report._scene import _tradeoff_available as _tradeoff_available
from dampstab.report._scene import (
    cfl_tables,
    default_scene,
    scene_figures,
    scene_tables,
    workprecision_table,
)
from dampstab.report._write import _INDEX_MAX_BYTES as _INDEX_MAX_BYTES
from dampstab.report._write import _STAGE_PREFIX as _STAGE_PREFIX
from dampstab.report._write import (
    ReportOutputError,
    check_report_directory,
    write_report,
)

__all__ = [
    "DEFAULT_METHODS",
    "DEFAULT_SYSTEMS",
    "FigureEntry",
    "Report",
    "System",
    "Table",
    "CFL_TABLE_TITLE",
    "CFL_UNIT_TABLE_TITLE",
    "build_report",
    "cfl_tables",
    "compose_report",
    "default_scene",
    "scene_figures",
    "trajectory_steps",
    "format_number",
    "parse_number",
    "write_report",
]

#: One system per regime, all with ω_n = 2 rad/s where it is defined (under-damped:
#: ζ = 0.1, a common structural damping case); the
#: over-damped one is the [[0, 1], [−4, −10]] of the core's docs (ζ = 2.5).
DEFAULT_SYSTEMS = _model.DEFAULT_SYSTEMS
#: The integrators reported by default: explicit, symplectic, Newmark family,
#: dissipative implicit and multistep, one of each kind.
DEFAULT_METHODS = _model.DEFAULT_METHODS
#: Title of the table comparing a scene's stable steps with the CFL rule (one SPH force).
CFL_TABLE_TITLE = _scene.CFL_TABLE_TITLE
#: Title of the table of the CFL unit ``h/c`` of each SPH force.
CFL_UNIT_TABLE_TITLE = _scene.CFL_UNIT_TABLE_TITLE
#: Tolerance of the report's trade-off (relative position error: the largest position
#: error at most 0.1 % of the largest displacement over the run); ``--tol`` changes it.
WORKPRECISION_TOL = _scene.WORKPRECISION_TOL
#: the manifest the writer leaves in the report directory: the names of the files it owns
MANIFEST_NAME = _write.MANIFEST_NAME

# the public functions and classes keep ``dampstab.report`` as their module, as before the
# split into private submodules (tracebacks, pickles and the API reference name them so)
for _obj in (
    FigureEntry,
    Report,
    ReportOutputError,
    System,
    Table,
    build_report,
    cfl_tables,
    check_report_directory,
    compose_report,
    decay_table,
    default_scene,
    format_number,
    max_stable_step_table,
    parse_number,
    scene_figures,
    scene_tables,
    step_analysis_table,
    systems_from_pairs,
    systems_table,
    trajectory_steps,
    workprecision_table,
    write_report,
):
    _obj.__module__ = __name__
del _obj
