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

import base64
import contextlib
import ctypes
import dataclasses
import errno
import html
import json
import math
import os
import re
import shutil
import stat
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # not on POSIX: writers are not serialized
    fcntl = None  # type: ignore[assignment]

from dampstab._io import OutputPathError, default_file_mode, raise_if_interrupted
from dampstab._io import deferred_interrupts as _deferred
from dampstab._validation import InvalidParameterError, as_finite_float, check_choice
from dampstab.regimes import Regime, classify, damping_ratio, eigenvalues, natural_frequency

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


@dataclass(frozen=True)
class System:
    """A named linear system ``x'' = a_x x + a_v v`` to report on."""

    name: str
    a_x: float
    a_v: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a_x", as_finite_float(self.a_x, "a_x"))
        object.__setattr__(self, "a_v", as_finite_float(self.a_v, "a_v"))
        if not self.name or "|" in self.name:
            raise InvalidParameterError(
                f"system name must be non-empty without '|', got {self.name!r}"
            )

    @property
    def regime(self) -> Regime:
        return classify(self.a_x, self.a_v)


#: One system per regime, all with ω_n = 2 rad/s where it is defined (under-damped:
#: ζ = 0.1, a common structural damping case); the
#: over-damped one is the [[0, 1], [−4, −10]] of the core's docs (ζ = 2.5).
DEFAULT_SYSTEMS: tuple[System, ...] = (
    System("undamped", -4.0, 0.0),
    System("under-damped", -4.0, -0.4),
    System("critically-damped", -4.0, -4.0),
    System("over-damped", -4.0, -10.0),
    System("free", 0.0, 0.0),
    System("ill-posed", 4.0, -1.0),
)

#: The integrators reported by default: explicit, symplectic, Newmark family,
#: dissipative implicit and multistep, one of each kind.
DEFAULT_METHODS: tuple[str, ...] = (
    "forward_euler",
    "symplectic_euler",
    "central_difference",
    "rk4",
    "trapezoidal",
    "newmark_linear",
    "hht",
    "generalized_alpha",
    "backward_euler",
    "bdf2",
)


@dataclass(frozen=True)
class Table:
    """A table of the report: cell text, as written to both indexes."""

    title: str
    headers: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""


@dataclass(frozen=True)
class FigureEntry:
    """One figure: its file name, title, caption and the image bytes."""

    filename: str
    title: str
    caption: str
    data: bytes = field(repr=False)
    tables: tuple[Table, ...] = ()
    #: headline lines for the index's "Key numbers", composed from the cells of ``tables``
    summary: tuple[str, ...] = ()


@dataclass(frozen=True)
class Report:
    """A composed (and, after :func:`write_report`, written) report."""

    title: str
    figures: tuple[FigureEntry, ...]
    tables: tuple[Table, ...]
    markdown: str
    html: str
    directory: Path | None = None
    summary: tuple[str, ...] = ()
    #: how the report was made: the command line, or the equivalent library call
    command: str = ""
    #: the header lines: the command, the scene file and its SHA-256, the systems
    about: tuple[str, ...] = ()

    @property
    def files(self) -> tuple[Path, ...]:
        """The files the report writes, relative to its directory (absolute once written)."""
        names = [f.filename for f in self.figures] + ["index.md", "index.html"]
        base = self.directory if self.directory is not None else Path()
        return tuple(base / n for n in names)


# --------------------------------------------------------------------------- numbers


def format_number(value: Any, digits: int = 6) -> str:
    """Cell text of a number: ``digits`` significant digits; ``inf``; ``n/a`` for NaN.

    Complex values are written as Python complex literals (``-0.4+1.96j``) so
    :func:`parse_number` (and ``complex()``) read them back.

    Examples
    --------
    >>> format_number(2.0 / 3.0), format_number(float("inf")), format_number(float("nan"))
    ('0.666667', 'inf', 'n/a')
    >>> format_number(complex(-0.4, 1.959591794))
    '-0.4+1.95959j'
    """
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (complex, np.complexfloating)):
        # + 0.0 turns -0.0 into 0.0: a sign of zero only confuses a reader
        return f"{value.real + 0.0:.{digits}g}{value.imag + 0.0:+.{digits}g}j"
    v = float(value) + 0.0
    if math.isnan(v):
        return "n/a"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def parse_number(text: str) -> float | complex | bool:
    """Inverse of :func:`format_number` (to its precision).

    Examples
    --------
    >>> parse_number("n/a"), parse_number("yes"), parse_number("-0.4+1.95959j")
    (nan, True, (-0.4+1.95959j))
    """
    text = text.strip()
    if text == "n/a":
        return math.nan
    if text in ("yes", "no"):
        return text == "yes"
    if text.endswith("j"):
        return complex(text)
    return float(text)


def _first(value: Any) -> Any:
    """The scalar of a scalar analysis; the '+' (first) root of a per-root field."""
    arr = np.asarray(value)
    return arr.flat[0] if arr.ndim else arr[()]


def _regime_label(value: Any) -> str:
    """Label of a ``numerical_regime`` (a Regime code, or "step-ringing" for no real system)."""
    from dampstab.accuracy import regime_label

    if isinstance(value, str):
        return value
    return regime_label(int(_first(value)))


# --------------------------------------------------------------------------- tables


def systems_table(systems: Sequence[System]) -> Table:
    """Regime, eigenvalues, ζ and ω_n of every system (all from :mod:`dampstab.regimes`)."""
    rows = []
    for s in systems:
        lam = eigenvalues(s.a_x, s.a_v)
        rows.append(
            (
                s.name,
                format_number(s.a_x),
                format_number(s.a_v),
                s.regime.label,
                format_number(complex(lam[0])),
                format_number(complex(lam[1])),
                format_number(damping_ratio(s.a_x, s.a_v)),
                format_number(natural_frequency(s.a_x)),
            )
        )
    return Table(
        "Systems",
        ("system", "a_x (1/s²)", "a_v (1/s)", "regime", "λ1 (1/s)", "λ2 (1/s)", "ζ", "ω_n (rad/s)"),
        tuple(rows),
        note="λ1 is the '+' root; ζ and ω_n are n/a where undefined (a_x ≥ 0).",
    )


def max_stable_step_table(systems: Sequence[System], methods: Sequence[str]) -> Table:
    """``max_stable_step`` of every method (rows) for every system (columns), in seconds."""
    from dampstab.accuracy import max_stable_step

    a_x = np.asarray([s.a_x for s in systems])
    a_v = np.asarray([s.a_v for s in systems])
    rows = []
    for name in methods:
        steps = np.atleast_1d(np.asarray(max_stable_step(name, a_x, a_v), dtype=float))
        rows.append((name, *(format_number(h) for h in steps)))
    return Table(
        "Largest stable step h_max (s)",
        ("method", *(s.name for s in systems)),
        tuple(rows),
        note="inf: unconditionally stable; "
        "0: no step is stable (the exact solution itself does not decay).",
    )


def step_analysis_table(system: System, h: float, methods: Sequence[str]) -> Table:
    """``analyze_step`` of every method for one system at step ``h``."""
    from dampstab.accuracy import analyze_step

    rows = []
    for name in methods:
        res = analyze_step(name, h, system.a_x, system.a_v)
        rows.append(
            (
                name,
                system.name,
                format_number(h),
                format_number(bool(_first(res.stable))),
                format_number(float(_first(res.spectral_radius))),
                format_number(float(_first(res.amplitude_error))),
                format_number(float(_first(res.phase_error))),
                format_number(float(_first(res.numerical_damping_ratio))),
                format_number(float(_first(res.period_error))),
                _regime_label(res.numerical_regime),
                format_number(bool(_first(res.regime_preserved))),
            )
        )
    return Table(
        f"One step h = {format_number(h)} s on the {system.name} system",
        (
            "method",
            "system",
            "h (s)",
            "stable",
            "ρ",
            "amplitude error",
            "phase error (rad)",
            "ζ̄",
            "period error",
            "numerical regime",
            "regime preserved",
        ),
        tuple(rows),
        note="Per-root quantities are those of the '+' principal root; "
        "see dampstab.accuracy.StepAnalysis.",
    )


def decay_table(omega_n: float, zetas: Sequence[float]) -> Table:
    """Slowest decay rate ``σ = −max Re λ`` of the free-response systems."""
    rows = []
    for z in zetas:
        a_x, a_v = -(omega_n**2), -2.0 * z * omega_n
        lam = eigenvalues(a_x, a_v)
        rows.append(
            (
                format_number(z),
                format_number(a_x),
                format_number(a_v),
                classify(a_x, a_v).label,
                format_number(-float(np.max(lam.real))),
            )
        )
    return Table(
        "Decay of the free responses",
        ("ζ", "a_x (1/s²)", "a_v (1/s)", "regime", "σ = −max Re λ (1/s)"),
        tuple(rows),
        note="σ is largest, ω_n, at critical damping.",
    )


# --------------------------------------------------------------------------- composition


@dataclass(frozen=True)
class _Settings:
    fmt: str
    dpi: float
    quick: bool


def _render(
    draw: Callable[[Any], None], figsize: tuple[float, float], settings: _Settings
) -> bytes:
    from dampstab import plots

    fig = plots.new_figure(figsize)
    draw(fig)
    return plots.figure_bytes(fig, settings.fmt, dpi=settings.dpi)


def _one_axes(draw: Callable[[Any], Any]) -> Callable[[Any], None]:
    return lambda fig: draw(fig.add_subplot())


def _reference_frequency(system: System) -> float:
    """ω_n when defined; else the largest |λ|; else 1 rad/s (free system)."""
    w = float(natural_frequency(system.a_x))
    if math.isfinite(w) and w > 0:
        return w
    scale = float(np.max(np.abs(eigenvalues(system.a_x, system.a_v))))
    return scale if scale > 0 else 1.0


def _primary(systems: Sequence[System]) -> System:
    """The system of the per-step figures: the first under-damped, else the first well-posed one."""
    for regime in (Regime.UNDERDAMPED, Regime.UNDAMPED, Regime.CRITICAL, Regime.OVERDAMPED):
        for s in systems:
            if s.regime == regime:
                return s
    return systems[0]


def _free_response_zetas(systems: Sequence[System]) -> tuple[float, float, float]:
    """ζ of the first under- and over-damped reported systems (0.25 and 4 if none), and 1."""
    under, over = 0.25, 4.0
    for s in systems:
        if s.regime == Regime.UNDERDAMPED:
            under = float(damping_ratio(s.a_x, s.a_v))
            break
    for s in systems:
        if s.regime == Regime.OVERDAMPED and math.isfinite(float(damping_ratio(s.a_x, s.a_v))):
            over = float(damping_ratio(s.a_x, s.a_v))
            break
    return under, 1.0, over


def compose_report(
    *,
    systems: Sequence[System] | None = None,
    methods: Sequence[str] | None = None,
    scene: str | os.PathLike[str] | Any | None = None,
    h: float | None = None,
    fmt: str = "png",
    quick: bool = False,
    workprecision: bool | None = None,
    sweep: Any = None,
    tol: float | None = None,
    command: str | None = None,
) -> Report:
    """Compute the numbers and draw the figures of a report, in memory.

    Parameters
    ----------
    systems : sequence of System, optional
        Systems to report on; default :data:`DEFAULT_SYSTEMS` (one per regime).
    methods : sequence of str, optional
        Integrator names; default :data:`DEFAULT_METHODS`.
    scene : path-like, Scene or False, optional
        A TOML scene file (or a :class:`~dampstab.particles.Scene`): adds its
        mode spectrum and its stable step per method with the limiting force;
        for a scene with an SPH force also the stable step against the CFL rule
        ``dt ≤ C h/c`` and the effective Courant number (:func:`cfl_tables`).
        Default: :func:`default_scene` when ``systems`` is also None (the
        default report), no scene otherwise; ``False``: no scene.
    h : float, optional
        The step of the trajectory figure and of the one-step table (s); default
        ``0.5/ω``, with ω the primary system's natural frequency (or largest |λ|).
        The primary system is the first under-damped one (else undamped,
        critical, over-damped, else the first).
    fmt : {"png", "svg"}, optional
    quick : bool, optional
        Coarser grids and lower resolution (for tests); the numbers in the
        tables are the same.
    workprecision : bool, optional
        Include the trade-off (work-precision) figure and, for a scene, the run at
        the recommended step (needs :func:`dampstab.tradeoff`); default: when it is
        available. The trade-off is the scene's when there is a scene, else the
        primary system's.
    sweep : path-like or pandas.DataFrame, optional
        A parameter sweep (:func:`dampstab.sweep.sweep`, or the ``.parquet``/``.csv``
        that ``dampstab sweep`` wrote): adds its map (:func:`sweep_figures`).
    tol : float, optional
        The trade-off's error tolerance; default :data:`WORKPRECISION_TOL` (1e-3:
        the largest position error at most 0.1 % of the largest displacement).
    command : str, optional
        How the report was made, for its header (the CLI passes its command line, an
        absolute ``--out`` written ``DIR``); default: the equivalent library call.

    Returns
    -------
    Report
        With ``directory=None``; pass it to :func:`write_report`.

    Notes
    -----
    What is reported: the systems' figures (regime map, eigenvalue loci, free
    responses, accuracy, stability regions, trajectories) when ``systems`` are
    given or no scene is (then :data:`DEFAULT_SYSTEMS`, with the demo scene when
    neither is given); the scene's figures (modes, stable steps, its trade-off,
    a run at the recommended step) when there is a scene. Nothing in a report
    comes from a clock: the same call gives the same bytes.

    Raises
    ------
    UnknownMethodError
        For a method not in the registry, or an unknown ``fmt``.
    InvalidParameterError
        For bad numbers (non-finite, ``h ≤ 0``) or empty ``systems``/``methods``;
        for an ``h`` whose trajectory figures would take more than
        :data:`dampstab.plots.MAX_TRAJECTORY_STEPS` steps (:func:`trajectory_steps`).
    SceneError, OSError
        For a bad or unreadable scene file.
    """
    from dampstab.integrators import METHODS

    # Validate everything before the (slow) drawing, so bad input fails fast.
    if command is None:
        command = _library_call(
            "compose_report",
            {
                "systems": systems,
                "methods": methods,
                "scene": scene,
                "h": h,
                "fmt": fmt if fmt != "png" else None,
                "quick": quick or None,
                "workprecision": workprecision,
                "sweep": sweep,
                "tol": tol,
            },
        )
    systems_given = systems is not None
    scene_given = scene is not None and scene is not False
    systems = tuple(DEFAULT_SYSTEMS if systems is None else systems)
    if not systems:
        raise InvalidParameterError("systems must not be empty")
    methods = tuple(DEFAULT_METHODS if methods is None else methods)
    if not methods:
        raise InvalidParameterError("methods must not be empty")
    for name in methods:
        check_choice(name, "method", METHODS)
    check_choice(fmt, "format", ("png", "svg"))
    settings = _Settings(fmt=fmt, dpi=70.0 if quick else 110.0, quick=quick)
    primary = _primary(systems)
    if h is None:
        h = _default_step(primary)
    h = as_finite_float(h, "h")
    trajectory_steps(systems, h)
    tol = WORKPRECISION_TOL if tol is None else as_finite_float(tol, "tol")
    if not tol > 0:
        raise InvalidParameterError(f"tol must be > 0, got {tol:g}")
    scene_obj, source, digest = _resolve_scene(scene, default=not systems_given and not scene_given)
    sweep_table = None if sweep is None else _read_sweep(sweep)  # bad input fails fast
    show_systems = systems_given or not scene_given
    if workprecision is None:
        workprecision = _tradeoff_available()

    figures: list[FigureEntry] = []
    if show_systems:
        figures += [
            _regime_map_entry(systems, settings),
            _loci_entry(primary, settings),
            _free_response_entry(systems, primary, settings),
            _accuracy_entry(primary, methods, settings),
            _stability_entry(systems, methods, settings),
            _trajectory_entry(primary, h, methods, settings),
        ]
    if scene_obj is not None:
        figures += _scene_figures(
            scene_obj, source, methods, settings, tradeoff=bool(workprecision), tol=tol
        )
    elif workprecision:
        figures += _workprecision_figures(primary, methods, settings, tol)
    if sweep_table is not None:
        figures += _sweep_figures(sweep_table, settings)

    name = _scene_name(source) if scene_obj is not None else ""
    title = f"dampstab stability report: {name}" if scene_given else "dampstab stability report"
    about = [f"Command: `{command}`"]
    if scene_obj is not None:
        about.append(f"Scene: {name}" + (f", SHA-256 `{digest}`" if digest else ""))
    if show_systems:
        about.append(
            "Systems: "
            + ", ".join(s.name for s in systems)
            + (" (the demo systems, one per regime)" if not systems_given else "")
        )
    draft = Report(
        title,
        tuple(figures),
        (),
        "",
        "",
        summary=_key_numbers(figures),
        command=command,
        about=tuple(about),
    )
    return dataclasses.replace(draft, markdown=_markdown(draft), html=_html(draft))


def _scene_name(source: str) -> str:
    return Path(source).name if source.endswith(".toml") else source


def _library_call(function: str, kwargs: Mapping[str, Any], args: Sequence[Any] = ()) -> str:
    """``dampstab.report.function(...)`` with the arguments given (None ones left out)."""

    def text(value: Any) -> str:
        if isinstance(value, System):
            return f"System({value.name!r}, {value.a_x!r}, {value.a_v!r})"
        if isinstance(value, (str, int, float, bool)):
            return repr(value)
        if isinstance(value, os.PathLike):
            return repr(os.fspath(value))
        if isinstance(value, (list, tuple)):
            return "[" + ", ".join(text(v) for v in value) + "]"
        return f"<{type(value).__name__}>"

    parts = [text(a) for a in args] + [f"{k}={text(v)}" for k, v in kwargs.items() if v is not None]
    return f"dampstab.report.{function}({', '.join(parts)})"


def trajectory_steps(
    systems: Sequence[System] | None = None, h: float | None = None, *, name: str = "h"
) -> int:
    """Steps per method of the report's trajectory figures, checked before anything is drawn.

    They are the one size of the report that its input sets without bound (the grids
    of the other figures are fixed): ``ceil(t_end/h)`` Python-level steps per method
    and figure, with ``t_end`` three periods of the primary system (see
    :func:`compose_report`) and ``TRAJECTORY_OVERSAMPLING`` exact points per step.

    Parameters
    ----------
    systems : sequence of System, optional
        Default :data:`DEFAULT_SYSTEMS`.
    h : float, optional
        Default ``0.5/ω`` of the primary system (always 38 steps).
    name : str, optional
        How the messages name ``h`` (the CLI passes ``"--h"``).

    Returns
    -------
    int

    Raises
    ------
    InvalidParameterError
        Above :data:`dampstab.plots.MAX_TRAJECTORY_STEPS` steps or a time axis beyond
        :data:`dampstab.plots.MAX_TRAJECTORY_TIME`, naming ``name``, the size and the
        limit; for ``h ≤ 0``.
    """
    from dampstab import plots

    systems = tuple(DEFAULT_SYSTEMS if systems is None else systems)
    if not systems:
        raise InvalidParameterError("systems must not be empty")
    primary = _primary(systems)
    if h is None:
        h = _default_step(primary)
    return plots.trajectory_steps(h, primary.a_x, primary.a_v, name=name)


def _default_step(primary: System) -> float:
    """0.5/ω; for a subnormal ω (0.5/ω = inf) the same fraction of the figures' capped end."""
    h = 0.5 / _reference_frequency(primary)
    if h <= 1e300:
        return h
    from dampstab import plots

    return plots.default_trajectory_end(primary.a_x, primary.a_v) / (12.0 * math.pi)


def _resolve_scene(scene: Any, *, default: bool) -> tuple[Any, str, str]:
    """The Scene to report on (or None), how to name it, and its file's SHA-256 (or "")."""
    import hashlib

    if scene is None and default:
        scene = default_scene()
    if scene is None or scene is False:
        return None, "", ""
    from dampstab.particles import Scene, load_scene

    if isinstance(scene, Scene):
        return scene, str(scene.source or "scene"), ""
    loaded = load_scene(scene)
    with open(scene, "rb") as fh:
        digest = hashlib.sha256(fh.read()).hexdigest()
    return loaded, os.fspath(scene), digest


def _seconds(cell: str) -> str:
    return {"inf": "∞ (unconditionally stable)", "0": "0 (never stable)"}.get(cell, f"{cell} s")


def _key_numbers(figures: Sequence[FigureEntry]) -> tuple[str, ...]:
    """One line per headline number, read back from the figures' tables."""
    tables = {t.title: t for f in figures for t in f.tables}
    lines = []
    if "Systems" in tables:
        systems = tables["Systems"]
        lines.append(
            "Systems: "
            + "; ".join(f"{r[0]} (a_x = {r[1]}, a_v = {r[2]}) is {r[3]}" for r in systems.rows)
            + "."
        )
    step_titles = [t for t in tables if t.startswith("One step h =")]
    if step_titles:
        step = tables[step_titles[0]]
        unstable = [r[0] for r in step.rows if r[3] == "no"]
        changed = [r[0] for r in step.rows if r[3] == "yes" and r[10] == "no"]
        lines.append(
            f"{step_titles[0]}: unstable: {', '.join(unstable) or 'none'}; "
            f"stable but changing the regime: {', '.join(changed) or 'none'}."
        )
        (mss_title,) = [t for t in tables if t.startswith("Largest stable step")]
        mss = tables[mss_title]
        column = mss.headers.index(step.rows[0][1]) if step.rows[0][1] in mss.headers else 1
        lines.append(
            f"Largest stable step on the {mss.headers[column]} system: "
            + ", ".join(f"{r[0]} {_seconds(r[column])}" for r in mss.rows)
            + "."
        )
    if "Scene stable step per method (s)" in tables:
        scene_steps = tables["Scene stable step per method (s)"]
        lines.append(
            "Scene: stable step "
            + ", ".join(f"{r[0]} {_seconds(r[1])} ({r[2]})" for r in scene_steps.rows)
            + f"; {scene_steps.note}"
        )
    for f in figures:
        lines.extend(f.summary)
    return tuple(lines)


def _regime_map_entry(systems: Sequence[System], settings: _Settings) -> FigureEntry:
    from dampstab import plots

    def draw(ax: Any) -> None:
        plots.regime_map(
            [s.a_x for s in systems],
            [s.a_v for s in systems],
            labels=[s.name for s in systems],
            ax=ax,
        )

    return FigureEntry(
        f"regime_map.{settings.fmt}",
        "Regime map",
        "The (a_x, a_v) plane: under-damped left of the critical parabola a_v² + 4a_x = 0, "
        "over-damped between it and a_x = 0, undamped on a_v = 0, ill-posed where a_x > 0 or "
        "a_v > 0 (hatched). Markers: the reported systems, filled with their regime's colour.",
        _render(_one_axes(draw), (8.4, 5.2), settings),
        (systems_table(systems),),
    )


def _loci_frequency(primary: System) -> float:
    omega_n = float(natural_frequency(primary.a_x))
    return omega_n if math.isfinite(omega_n) and omega_n > 0 else 1.0


def _loci_entry(primary: System, settings: _Settings) -> FigureEntry:
    from dampstab import plots

    omega_n = _loci_frequency(primary)
    critical = complex(eigenvalues(-(omega_n**2), -2.0 * omega_n)[0])
    n_gains = 201 if settings.quick else 801
    return FigureEntry(
        f"eigenvalue_loci.{settings.fmt}",
        "Eigenvalue loci",
        f"Roots of s² + 2ζω_n s + ω_n² as ζ grows from 0 to 2 (ω_n = {format_number(omega_n)} "
        "rad/s): python-control's root locus in the damping gain c = 2ζω_n; open circles are "
        "dampstab's eigenvalues at marked ζ. The pair meets at the critical double root "
        f"λ = {format_number(critical.real)} 1/s and splits along the real axis.",
        _render(
            _one_axes(lambda ax: plots.eigenvalue_loci(omega_n, n_gains=n_gains, ax=ax)),
            (8.0, 5.0),
            settings,
        ),
    )


def _free_response_entry(
    systems: Sequence[System], primary: System, settings: _Settings
) -> FigureEntry:
    from dampstab import plots

    omega_n = _loci_frequency(primary)
    zetas = _free_response_zetas(systems)

    def draw(fig: Any) -> None:
        axes = fig.subplots(1, 3)
        plots.free_responses(omega_n, zetas, ax=axes[0])
        plots.free_responses(omega_n, zetas, log=True, legend=False, ax=axes[1])
        # (at most 1e300: the axis' limit; larger ζ are off the axes)
        plots.decay_rate(min(max(4.0, 1.1 * max(zetas)), 1e300), zetas=zetas, ax=axes[2])

    return FigureEntry(
        f"free_responses.{settings.fmt}",
        "Free responses",
        f"x(t) from x0 = 1 m, v0 = 0 by the exact propagator e^(At), ω_n = "
        f"{format_number(omega_n)} rad/s, for the ζ of the reported under- and over-damped "
        "systems and ζ = 1. Left: the responses; middle: |x(t)| on a log scale with the "
        "asymptotic rates e^(−σt); right: the decay rate σ/ω_n of the slowest mode against ζ. "
        "Critical damping has the largest σ (= ω_n): it decays fastest. A lightly under-damped "
        "response can cross zero sooner but keeps ringing under the envelope e^(−ζω_n t).",
        _render(draw, (17.0, 5.0), settings),
        (decay_table(omega_n, zetas),),
    )


def _accuracy_entry(primary: System, methods: Sequence[str], settings: _Settings) -> FigureEntry:
    from dampstab import plots

    zeta = float(damping_ratio(primary.a_x, primary.a_v))
    damped = zeta if math.isfinite(zeta) and zeta > 0 else 0.1
    omega_h = np.geomspace(1e-2, 1e2, 120 if settings.quick else 400)
    return FigureEntry(
        f"accuracy.{settings.fmt}",
        "Integrator accuracy",
        "How much does each integrator damp the motion and shift its period as the step "
        f"grows? At ζ = {format_number(damped)} (the primary system's damping): rows, the "
        "spectral radius ρ (spurious roots included), the numerical damping ratio ζ̄ and the "
        "relative period error against ω_n h; columns, the method families (explicit, "
        "symplectic and central, Newmark/α, implicit). Each curve is labelled at its end; "
        "methods whose curves coincide are drawn once, labelled a = b. Dotted black: exact; "
        "faint: unstable steps.",
        _render(
            lambda fig: plots.accuracy_by_family(methods, damped, omega_h=omega_h, fig=fig),
            (4.2 * len(plots.group_by_family(methods)) + 1.5, 10.0),
            settings,
        ),
    )


def _stability_entry(
    systems: Sequence[System], methods: Sequence[str], settings: _Settings
) -> FigureEntry:
    from dampstab import plots

    zeta = np.concatenate([[0.0], np.geomspace(1e-3, 1e2, 60 if settings.quick else 300)])
    system_zetas = (float(damping_ratio(s.a_x, s.a_v)) for s in systems)
    marks = sorted({z for z in system_zetas if math.isfinite(z)})
    return FigureEntry(
        f"stability_regions.{settings.fmt}",
        "Stability regions",
        "Up to which step is each method stable, as damping grows? Every step left of a "
        "method's curve is stable: ω_n h_max(ζ) from max_stable_step with ω_n = 1. Each curve "
        "is labelled at its upper end with its undamped limit (the dot at ζ = 0); the line "
        "style gives the family; coinciding curves are drawn once (a = b). Unconditionally "
        "stable methods have no curve: the box names them. Dash-dotted guides: the ζ of the "
        "reported systems.",
        _render(
            _one_axes(
                lambda ax: plots.stability_regions(methods, zeta=zeta, mark_zetas=marks, ax=ax)
            ),
            (11.0, 6.0),
            settings,
        ),
        (max_stable_step_table(systems, methods),),
    )


def _trajectory_entry(
    primary: System, h: float, methods: Sequence[str], settings: _Settings
) -> FigureEntry:
    from dampstab import plots

    def draw(fig: Any) -> None:
        plots.trajectories_by_family(methods, h, primary.a_x, primary.a_v, fig=fig)

    omega_h = _reference_frequency(primary) * h
    return FigureEntry(
        f"trajectories.{settings.fmt}",
        "Exact against numerical trajectories",
        f"The {primary.name} system (a_x = {format_number(primary.a_x)}, a_v = "
        f"{format_number(primary.a_v)}) from x0 = 1 m, v0 = 0 at h = {format_number(h)} s "
        f"(ω h = {format_number(omega_h)}): how closely does each integrator follow the exact "
        "solution? A column per method family: the exact propagator (black) against each "
        "integrator's own steps (top; a divergent run is labelled where it leaves the axes) "
        "and the position error (bottom, log axis). Amplitude drift shows as a steady climb "
        "of the error, phase drift as the error growing to the size of the solution.",
        _render(draw, (4.2 * len(plots.group_by_family(methods)) + 1.5, 7.5), settings),
        (step_analysis_table(primary, h, methods),),
    )


def _tradeoff_available() -> bool:
    try:
        from dampstab.workprecision import tradeoff  # noqa: F401
    except ImportError:
        return False
    return True


def scene_tables(analysis: Any, methods: Sequence[str]) -> tuple[Table, ...]:
    """Regime counts, stable step per method and force shares of a scene analysis."""
    counts = Table(
        "Scene modes by regime",
        ("regime", "modes"),
        tuple((label, str(n)) for label, n in analysis.regime_counts.items()),
        note=(
            "all modes" if analysis.complete else "candidate limiting modes only (sparse estimate)"
        )
        + f"; analysis: {analysis.method}; ω_max = {format_number(analysis.omega_max)} rad/s.",
    )
    steps = Table(
        "Scene stable step per method (s)",
        ("method", "stable step (s)", "kind"),
        tuple(
            (name, format_number(analysis.stable_step[name]), analysis.step_kind[name])
            for name in methods
        ),
        note=(
            f"limited by force '{analysis.limited_by}' "
            f"(reference method {analysis.reference_method})."
            if analysis.limited_by
            else "no force limits the step."
        ),
    )
    shares = Table(
        "Force shares of the limiting mode",
        ("force", "share"),
        tuple((name, format_number(share)) for name, share in analysis.force_shares.items()),
        note="each force entry's share of the limiting mode's stiffness (or damping).",
    )
    return counts, steps, shares


def default_scene() -> Any:
    """The built-in demo scene of the default report: a damped 2-D cloth.

    A 6 × 5 mass-spring grid (structural and shear springs, k = 40 N/m,
    c = 2.5 N s/m, 0.1 kg per particle) hanging from its pinned top row, with
    gravity and a light drag (0.02 N s/m). Spring damping along the springs is
    stiffness-proportional and drag mass-proportional, so the damping is modal
    (Rayleigh) and ζ_j = drag/(2mω_j) + (c/k)ω_j/2: low modes under-damped, high
    modes over-damped — both regimes in one spectrum. Configured step:
    symplectic Euler at dt = 0.008 s.
    """
    from dampstab.particles import IntegratorSettings, grid

    cloth = grid(
        6,
        5,
        k=40.0,
        c=2.5,
        mass=0.1,
        dimension=2,
        pinned="top-row",
        gravity=(0.0, -9.81),
        drag=0.02,
    )
    return cloth.replace(
        integrator=IntegratorSettings(method="symplectic_euler", dt=0.008, duration=2.0),
        source="built-in demo cloth (6×5 grid)",
    )


def scene_figures(
    scene: Any,
    methods: Sequence[str] = DEFAULT_METHODS,
    *,
    source: str | None = None,
    fmt: str = "png",
    quick: bool = False,
) -> list[FigureEntry]:
    """The scene part of a report: mode spectrum and stable step per method, with tables.

    Parameters
    ----------
    scene : Scene
    methods : sequence of str, optional
    source : str, optional
        How the scene is named in titles; default its ``source``.
    fmt : {"png", "svg"}, optional
    quick : bool, optional

    Returns
    -------
    list of FigureEntry
    """
    check_choice(fmt, "format", ("png", "svg"))
    settings = _Settings(fmt=fmt, dpi=70.0 if quick else 110.0, quick=quick)
    return _scene_figures(scene, source or str(scene.source or "scene"), methods, settings)


def _scene_figures(
    scene: Any,
    source: str,
    methods: Sequence[str],
    settings: _Settings,
    *,
    tradeoff: bool = False,
    tol: float | None = None,
) -> list[FigureEntry]:
    from dampstab import plots
    from dampstab.particles.analysis import analyze_scene

    analysis = analyze_scene(scene, methods=list(methods))
    counts, steps, shares = scene_tables(analysis, methods)
    cfl, cfl_summary = cfl_tables(
        scene, methods, analysis=analysis, headline=analysis.reference_method
    )
    modal = {
        True: "modal damping",
        False: "non-modal damping (pairs of quadratic eigenvalues)",
        None: "damping structure not determined (sparse estimate)",
    }[analysis.modal]
    present = ", ".join(f"{n} {label}" for label, n in analysis.regime_counts.items() if n)
    dt = scene.integrator.dt if scene.integrator is not None else None
    name = _scene_name(source)
    modes_caption = (
        f"What regimes are the modes of {name} in? Each mode of the linearization about the "
        f"initial state ({analysis.n_free} free coordinates; {modal}) at its natural "
        "frequency ω_n and damping ratio ζ, coloured by regime; the legend counts the modes "
        f"per regime. Modes: {present or 'none'}. ω_max = "
        f"{format_number(analysis.omega_max)} rad/s."
    )
    if not analysis.complete:
        modes_caption += " Large scene: only the candidate limiting modes are shown."
    if analysis.ill_posed:
        modes_caption += (
            f" {analysis.ill_posed} ill-posed (growing) modes: no step keeps them bounded, so "
            "they are left out of the stable steps."
        )
    kinds = sorted(set(analysis.step_kind[m] for m in methods))
    figures = [
        FigureEntry(
            "scene_modes." + settings.fmt,
            f"Scene {name}: modes by regime",
            modes_caption,
            _render(
                _one_axes(
                    lambda ax: plots.mode_spectrum(
                        analysis.a_x, analysis.a_v, title=f"Modes of {name}", ax=ax
                    )
                ),
                (8.4, 5.2),
                settings,
            ),
            (counts,),
        ),
        FigureEntry(
            "scene_stable_steps." + settings.fmt,
            f"Scene {name}: stable step per method",
            "How large a step does each integrator take on this scene? The largest stable "
            "step of the whole linearized scene, sorted (linear axis); each value carries its "
            f"kind ({', '.join(kinds)}: exact is the whole system's limit, a lower bound is "
            "proven below it, an estimate is not proven); limiting force "
            f"'{analysis.limited_by}' (reference method {analysis.reference_method})"
            + (f"; dashed: the scene's configured dt = {format_number(dt)} s." if dt else ".")
            + (
                " The scene has an SPH force: the tables below compare these steps with the "
                "acoustic CFL rule dt ≤ C·h/c of WCSPH codes."
                if cfl
                else ""
            ),
            _render(
                _one_axes(
                    lambda ax: plots.stable_steps(
                        {m: analysis.stable_step[m] for m in methods},
                        limited_by=analysis.limited_by,
                        dt=dt,
                        kinds={m: analysis.step_kind[m] for m in methods},
                        ax=ax,
                    )
                ),
                (8.0, 0.42 * len(methods) + 2.0),
                settings,
            ),
            (steps, shares, *cfl),
            cfl_summary,
        ),
    ]
    if tradeoff:
        figures += _scene_tradeoff_figures(
            scene, name, analysis, methods, settings, WORKPRECISION_TOL if tol is None else tol
        )
    return figures


def _scene_tradeoff_figures(
    scene: Any,
    name: str,
    analysis: Any,
    methods: Sequence[str],
    settings: _Settings,
    tol: float,
) -> list[FigureEntry]:
    """The scene's trade-off (predicted vs measured, by counted work) and a run at its pick."""
    from dampstab import plots
    from dampstab.particles import simulate
    from dampstab.workprecision import tradeoff

    result = tradeoff(scene, methods=list(methods), tol=tol, repeats=1)
    rec = result.recommended
    subject = f"the scene {name}"
    table = workprecision_table(result, subject, stable_steps=analysis.stable_step)
    summary = (_recommended_line(result, subject, analysis.stable_step),)
    figures = [
        FigureEntry(
            "scene_tradeoff." + settings.fmt,
            f"Scene {name}: trade-off",
            f"Which method and step reach the tolerance {format_number(tol)} for the least "
            f"work on {name}? dampstab.tradeoff over {format_number(result.duration)} s: "
            "the error predicted from the linearization (open markers, a line per method) "
            "and, for the candidates run against a converged reference (verified), the "
            "measured error (filled), against the cost model's work per simulated second "
            "(counted operations, no clock); a panel per method family; dashed: the "
            "tolerance; star: the recommendation. " + summary[0],
            _render(
                lambda fig: plots.work_precision_by_family(
                    result.candidates, result.tol, recommended=rec, fig=fig
                ),
                (15.0, 5.6),
                settings,
            ),
            (table,),
            summary,
        )
    ]
    if rec is not None:
        traj = simulate(
            scene,
            method=rec.method,
            dt=rec.dt,
            duration=result.duration,
            params=dict(rec.params),
            record_every=max(1, rec.steps // 400),
            raise_on_divergence=False,
        )
        energy0 = float(traj.kinetic_energy[0] + traj.potential_energy[0])
        energy1 = float(traj.kinetic_energy[-1] + traj.potential_energy[-1])
        run_table = Table(
            "Run at the recommended step",
            ("method", "dt (s)", "steps", "t_end (s)", "E(0) (J)", "E(t_end) (J)", "diverged"),
            (
                (
                    traj.method,
                    format_number(traj.dt),
                    str(traj.steps),
                    format_number(float(traj.t[-1])),
                    format_number(energy0),
                    format_number(energy1),
                    format_number(bool(traj.diverged)),
                ),
            ),
            note="dampstab.simulate of the scene with the recommended method and step; "
            "E = kinetic + potential energy (J).",
        )
        figures.append(
            FigureEntry(
                "scene_run." + settings.fmt,
                f"Scene {name}: run at the recommended step",
                f"Does the recommended step run well? dampstab.simulate with {rec.method} at "
                f"dt = {format_number(rec.dt)} s for {format_number(float(traj.t[-1]))} s: "
                "left, the particles at the start (open) and the end (filled) with their "
                "paths (faint); right, the kinetic, potential and total energy over time.",
                _render(
                    lambda fig: plots.trajectory(traj, ax=fig.subplots(1, 2)),
                    (12.0, 4.8),
                    settings,
                ),
                (run_table,),
            )
        )
    return figures


def _recommended_line(result: Any, subject: str, stable_steps: Mapping[str, float] | None) -> str:
    """The key number of a trade-off: its recommendation, for which system, within which limit."""
    rec = result.recommended
    if rec is None:
        return f"Trade-off on {subject}: no recommendation: {result.reason}."
    limit = float(rec.max_stable_step if stable_steps is None else stable_steps[rec.method])
    if not rec.dt <= limit:  # the trade-off never recommends this; the report never shows it
        raise AssertionError(
            f"recommended dt {rec.dt} above the stable step {limit} of {rec.method}"
        )
    return (
        f"Recommended for {subject} at tolerance {format_number(result.tol)}: {rec.method} at "
        f"dt = {format_number(rec.dt)} s (its stable step there: {_seconds(format_number(limit))}"
        f"; measured error {format_number(rec.measured_error)}, predicted "
        f"{format_number(rec.predicted_error)})."
    )


#: Title of the table comparing a scene's stable steps with the CFL rule (one SPH force).
CFL_TABLE_TITLE = "Stable step against the CFL rule"
#: Title of the table of the CFL unit ``h/c`` of each SPH force.
CFL_UNIT_TABLE_TITLE = "CFL unit of the SPH force"

#: Methods whose effective Courant number is the headline, in order of preference
#: after the scene analysis' reference method: the explicit workhorses of SPH codes.
_CFL_HEADLINE_METHODS = ("symplectic_euler", "verlet", "central_difference", "rk4")


def cfl_tables(
    scene: Any,
    methods: Sequence[str],
    *,
    analysis: Any | None = None,
    headline: str | None = None,
) -> tuple[tuple[Table, ...], tuple[str, ...]]:
    """Tables comparing a scene's stable steps with the CFL rule ``dt ≤ C h/c``.

    Parameters
    ----------
    scene : Scene
    methods : sequence of str
        Integrator registry names, one row each.
    analysis : SceneAnalysis, optional
        The scene's analysis (:func:`dampstab.particles.analyze_scene`) with stable
        steps for ``methods``; computed if not given.
    headline : str, optional
        The method whose effective Courant number is the key number; default (and
        when ``headline`` is not among ``methods``) the first of symplectic Euler,
        Verlet, central difference and RK4 among ``methods``, else the first
        method with a finite positive step, else the first method.

    Returns
    -------
    tables : tuple of Table
        Empty when the scene has no SPH force (:class:`dampstab.sph.SPHForce`);
        else the table :data:`CFL_UNIT_TABLE_TITLE` (one row per SPH force) and,
        per SPH force, the table :data:`CFL_TABLE_TITLE` (suffixed with the
        force's name when the scene has several).
    summary : tuple of str
        The key-number lines, one per SPH force.

    Notes
    -----
    The numbers of :func:`dampstab.sph.cfl_comparison`, from one scene analysis
    for all methods (``cfl_comparison`` analyses the scene once per method): the
    stable step ``dt`` of the linearization about the initial state, the CFL
    step ``C h/c`` for the Courant numbers of practice
    (:data:`dampstab.sph.cfl.REFERENCE_COURANT_NUMBERS`) and the effective
    Courant number

        C_eff = dt c / h,

    with the SPH force's smoothing length ``h`` and sound speed ``c``. The CFL
    step is stable for a method iff ``C ≤ C_eff``. ``2c/(h ω_max)`` is
    ``C_eff`` of the undamped central-difference limit ``dt = 2/ω_max``.
    """
    from dampstab.sph import SPHForce
    from dampstab.sph.cfl import REFERENCE_COURANT_NUMBERS

    forces = [t for t in scene.force_terms if isinstance(t, SPHForce)]
    if not forces:
        return (), ()
    if analysis is None:
        from dampstab.particles.analysis import analyze_scene

        analysis = analyze_scene(scene, methods=list(methods))
    steps = {m: float(analysis.stable_step[m]) for m in methods}
    omega_max = float(analysis.omega_max)
    # Several sources quote the same C: one column per distinct value, ascending.
    courants = sorted(set(REFERENCE_COURANT_NUMBERS.values()))
    sources = "; ".join(
        f"{src}: C = {format_number(c)}" for src, c in REFERENCE_COURANT_NUMBERS.items()
    )
    preferred = [m for m in (headline, *_CFL_HEADLINE_METHODS) if m in steps]
    finite = [m for m in methods if 0.0 < steps[m] < math.inf]
    key_method = (preferred or finite or list(methods))[0]
    non_modal = (
        " The damping is non-modal (SPH viscosity): the modes do not decouple the second-order "
        "methods, and their steps are the whole linearized system's limits."
        if analysis.modal is False
        else ""
    )
    unit_rows, tables, summary = [], [], []
    for force in forces:
        cfl_unit = force.h / force.sound_speed
        # no oscillating mode (ω_max = 0): the central-difference limit is unbounded
        acoustic = 2.0 / (omega_max * cfl_unit) if omega_max != 0 else math.inf
        unit_rows.append(
            (
                force.name,
                format_number(force.h),
                format_number(force.sound_speed),
                format_number(cfl_unit),
                format_number(omega_max),
                format_number(acoustic),
            )
        )
        headers = ["method", "stable step dt (s)", "effective C = dt·c/h"]
        for c in courants:
            headers += [f"C·h/c at C = {format_number(c)} (s)", f"stable at C = {format_number(c)}"]
        rows = []
        for m in methods:
            effective = steps[m] / cfl_unit
            cells = [m, format_number(steps[m]), format_number(effective)]
            for c in courants:
                cells += [format_number(c * cfl_unit), format_number(bool(c <= effective))]
            rows.append(tuple(cells))
        several = len(forces) > 1
        tables.append(
            Table(
                f"{CFL_TABLE_TITLE} (SPH force '{force.name}')" if several else CFL_TABLE_TITLE,
                tuple(headers),
                tuple(rows),
                note=f"SPH force '{force.name}': h = {format_number(force.h)} m, c = "
                f"{format_number(force.sound_speed)} m/s, h/c = {format_number(cfl_unit)} s. "
                "dt: the scene's stable step from the Jacobians of all its forces; the CFL "
                f"step C·h/c is stable iff C ≤ effective C. Courant numbers of practice: "
                f"{sources}; they keep a margin for flow speed and nonlinearity, which the "
                "linearization about the initial state does not see." + non_modal,
            )
        )
        key_effective = steps[key_method] / cfl_unit
        cfl_steps = ", ".join(
            f"{format_number(c * cfl_unit)} s at C = {format_number(c)}" for c in courants
        )
        summary.append(
            f"SPH force '{force.name}': effective Courant number C = "
            f"{format_number(key_effective)} for {key_method} (stable step "
            f"{_seconds(format_number(steps[key_method]))} against the CFL rule's "
            f"C·h/c = {cfl_steps})."
        )
    unit = Table(
        CFL_UNIT_TABLE_TITLE,
        ("SPH force", "h (m)", "c (m/s)", "h/c (s)", "ω_max (rad/s)", "2c/(h·ω_max)"),
        tuple(unit_rows),
        note="h: the smoothing length; c: the sound speed of the equation of state at rest; "
        "ω_max: the scene's highest undamped natural frequency; 2c/(h·ω_max): the effective "
        "C of the undamped central-difference limit dt = 2/ω_max.",
    )
    return (unit, *tables), tuple(summary)


#: Tolerance of the report's trade-off (relative position error: the largest position
#: error at most 0.1 % of the largest displacement over the run); ``--tol`` changes it.
WORKPRECISION_TOL: float = 1e-3


def workprecision_table(
    result: Any, system_name: str = "", *, stable_steps: Mapping[str, float] | None = None
) -> Table:
    """The candidates of a :func:`dampstab.tradeoff` result on its Pareto front, by work.

    Every number is counted or predicted, none timed: the same result gives the same
    table. ``stable_steps`` (a scene's) gives the stable-step column; default each
    candidate's ``max_stable_step``.
    """
    rows = []
    for c in sorted(result.pareto, key=lambda c: (c.work_per_simulated_second, -c.dt)):
        limit = c.max_stable_step if stable_steps is None else stable_steps[c.method]
        rows.append(
            (
                c.method,
                format_number(c.dt),
                format_number(float(limit)),
                format_number(bool(c.stable)),
                format_number(c.predicted_error),
                format_number(c.measured_error),
                format_number(bool(c.verified)),
                format_number(c.work_per_simulated_second),
                c.status,
            )
        )
    rec = result.recommended
    note = (
        f"recommended: {rec.method} at dt = {format_number(rec.dt)} s"
        if rec is not None
        else f"no recommendation: {result.reason}"
    )
    return Table(
        "Trade-off Pareto front" + (f" of {system_name}" if system_name else ""),
        (
            "method",
            "dt (s)",
            "stable step (s)",
            "stable",
            "predicted error",
            "measured error",
            "verified",
            "work per simulated s",
            "status",
        ),
        tuple(rows),
        note=note + f". {len(result.candidates)} candidates; shown: the Pareto front (error "
        "against work). Work is the cost model's count of operations per simulated second "
        "(dampstab.workprecision), not a clock; measured error n/a: not run.",
    )


def _workprecision_figures(
    system: System, methods: Sequence[str], settings: _Settings, tol: float = WORKPRECISION_TOL
) -> list[FigureEntry]:
    from dampstab import plots
    from dampstab.workprecision import tradeoff

    result = tradeoff((system.a_x, system.a_v), methods=list(methods), tol=tol, repeats=1)
    rec = result.recommended
    subject = (
        f"the {system.name} system (a_x = {format_number(system.a_x)}, "
        f"a_v = {format_number(system.a_v)})"
    )
    summary = _recommended_line(result, subject, None)
    return [
        FigureEntry(
            "work_precision." + settings.fmt,
            "Trade-off",
            f"Which method and step reach the tolerance {format_number(tol)} for the least "
            f"work on {subject}? dampstab.tradeoff over {format_number(result.duration)} s: "
            "predicted error (open markers, from the amplification matrix) and measured error "
            "(filled) against the cost model's work per simulated second (counted operations, "
            "no clock), a panel per method family; dashed: the tolerance. " + summary,
            _render(
                lambda fig: plots.work_precision_by_family(
                    result.candidates, result.tol, recommended=rec, fig=fig
                ),
                (15.0, 5.6),
                settings,
            ),
            (workprecision_table(result, subject),),
            (summary,),
        )
    ]


# --------------------------------------------------------------------------- parameter sweeps


def _read_sweep(sweep: Any) -> Any:
    if isinstance(sweep, (str, os.PathLike)):
        from dampstab.sweep import read_results

        return read_results(sweep)
    return sweep


def _sweep_figures(table: Any, settings: _Settings) -> list[FigureEntry]:
    """The map of a sweep: the first method's stable step and ``limited_by`` over two
    parameters (the first two; further ones at their first value), or lines for one."""
    from dampstab import plots

    columns = list(table.columns)
    steps = [c for c in columns if c.startswith("stable_step[")]
    if not steps or "limited_by" not in columns or len(table) == 0:
        raise InvalidParameterError("sweep: not a table of dampstab.sweep (no stable_step column)")
    params = columns[: columns.index(steps[0])]
    fixed = {p: table[p].iloc[0] for p in params[2:]}
    for p, v in fixed.items():
        table = table[table[p] == v]
    if len(params) >= 2:
        x, y = params[0], params[1]

        def draw(fig: Any) -> None:
            left, right = fig.subplots(1, 2)
            plots.sweep_map(table, x, y, steps[0], ax=left)
            plots.sweep_map(table, x, y, "limited_by", ax=right)

        shape = f"{steps[0]} and limited_by over {x} and {y}"
    else:
        x = params[0]

        def draw(fig: Any) -> None:
            ax = fig.add_subplot()
            for column in steps:
                ax.plot(table[x], table[column], marker="o", label=column)
            ax.set_xlabel(x)
            ax.set_ylabel("stable step (s)")
            ax.set_yscale("log")
            values = np.asarray(table[x], dtype=float)
            if values.min() > 0 and values.max() >= 10 * values.min():
                ax.set_xscale("log")
            ax.legend(fontsize=8)

        shape = f"the stable step per method over {x}"
    step = np.asarray(table[steps[0]], dtype=float)
    finite = step[np.isfinite(step)]
    where = "; ".join(f"{p} = {format_number(v)}" for p, v in fixed.items())
    caption = (
        f"A parameter sweep of {len(table)} points (dampstab.sweep): {shape}"
        + (f", at {where}" if where else "")
        + (
            f". {steps[0]} from {format_number(finite.min())} to {format_number(finite.max())} s."
            if finite.size
            else "."
        )
    )
    return [
        FigureEntry(
            "sweep_map." + settings.fmt,
            "Parameter sweep",
            caption,
            _render(draw, (13.0, 5.0), settings),
        )
    ]


# --------------------------------------------------------------------------- rendering


#: the command that regenerates the committed default report (the README's quick start)
_REGENERATE = "dampstab report --out reports"


def _md_table(table: Table) -> str:
    def esc(text: str) -> str:
        return text.replace("|", "\\|")

    lines = [f"**Table: {table.title}**", ""]
    lines.append("| " + " | ".join(esc(h) for h in table.headers) + " |")
    lines.append("|" + "|".join(" --- " for _ in table.headers) + "|")
    for row in table.rows:
        lines.append("| " + " | ".join(esc(c) for c in row) + " |")
    if table.note:
        lines += ["", f"*{table.note}*"]
    return "\n".join(lines)


def _markdown(report: Report) -> str:
    parts = [
        f"# {report.title}",
        "",
        "Generated by `dampstab report` (see `dampstab report --help`). "
        "Figures are the files beside this page; `index.html` is the same report as one "
        "self-contained page.",
        "",
    ]
    if report.about:
        parts += [f"- {line}" for line in report.about] + [""]
    if report.summary:
        parts += ["## Key numbers", ""] + [f"- {line}" for line in report.summary] + [""]
    parts += ["## Contents", ""]
    parts += [f"{i}. [{f.title}](#{_anchor(f.title)})" for i, f in enumerate(report.figures, 1)]
    parts.append("")
    for f in report.figures:
        parts += [f"## {f.title}", "", f"![{f.title}]({f.filename})", "", f.caption, ""]
        for t in f.tables:
            parts += [_md_table(t), ""]
    for t in report.tables:
        parts += [_md_table(t), ""]
    return "\n".join(parts).rstrip() + "\n"


def _anchor(title: str) -> str:
    return "-".join("".join(c for c in title.lower() if c.isalnum() or c in " -").split())


_MIME = {"png": "image/png", "svg": "image/svg+xml"}

_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; max-width: 1200px;
       margin: 2em auto; padding: 0 1em; color: #222; line-height: 1.45; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.95em; color: #444; margin-top: 0.4em; }
table { border-collapse: collapse; margin: 0.8em 0 0.3em; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.55em; text-align: right; }
th { background: #f3f3f3; }
td:first-child, th:first-child { text-align: left; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: 0.3em; }
p.note { font-size: 0.85em; color: #555; margin-top: 0; }
code { background: #f5f5f5; padding: 0 0.2em; }
"""


def _html_code(text: str) -> str:
    """Escaped text with its `backtick` spans as <code>."""
    pieces = text.split("`")
    return "".join(
        f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p) for i, p in enumerate(pieces)
    )


def _html_table(table: Table) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in table.headers)
    body = "".join(
        "<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in table.rows
    )
    note = f'<p class="note">{e(table.note)}</p>' if table.note else ""
    return (
        f"<table><caption>{e(table.title)}</caption><thead><tr>{head}</tr></thead>"
        f"<tbody>{body}</tbody></table>{note}"
    )


def _html(report: Report) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        # no favicon request (a browser would ask the server for /favicon.ico)
        '<link rel="icon" href="data:,">',
        f"<title>{e(report.title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{e(report.title)}</h1>",
        "<p>Generated by <code>dampstab report</code>. This page is self-contained: "
        "the figures are embedded inline (base64 data URIs); the same images are also "
        "files beside it.</p>",
    ]
    if report.about:
        parts.append("<ul>" + "".join(f"<li>{_html_code(line)}</li>" for line in report.about))
        parts.append("</ul>")
    if report.summary:
        parts += ["<h2>Key numbers</h2>", "<ul>"]
        parts += [f"<li>{e(line)}</li>" for line in report.summary]
        parts.append("</ul>")
    parts.append("<h2>Contents</h2><nav><ol>")
    parts += [f'<li><a href="#{_anchor(f.title)}">{e(f.title)}</a></li>' for f in report.figures]
    parts.append("</ol></nav>")
    for f in report.figures:
        ext = f.filename.rsplit(".", 1)[-1]
        data = base64.b64encode(f.data).decode("ascii")
        parts += [
            f'<section id="{_anchor(f.title)}">',
            f"<h2>{e(f.title)}</h2>",
            f'<figure><img src="data:{_MIME[ext]};base64,{data}" alt="{e(f.title)}">',
            f"<figcaption>{e(f.caption)}</figcaption></figure>",
        ]
        parts += [_html_table(t) for t in f.tables]
        parts.append("</section>")
    parts += [_html_table(t) for t in report.tables]
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


# --------------------------------------------------------------------------- writing

#: the manifest the writer leaves in the report directory: the names of the files it owns
MANIFEST_NAME = ".dampstab-report.json"
#: the phrase of dampstab's own index.md and index.html (how reports written before the
#: manifest are recognized)
_MD_MARKER = "Generated by `dampstab report"
_HTML_MARKER = "Generated by <code>dampstab report"
_INDEXES = ("index.md", "index.html")
#: how much of an existing index is read to recognize it (the marker is near the top)
_INDEX_SCAN_BYTES = 64 * 2**10
#: the largest existing index.md read for the figures it links (to know which are the report's)
_INDEX_MAX_BYTES = 16 * 2**20
#: prefix of the staging directories (short: a valid directory name stays valid)
_STAGE_PREFIX = ".ds-"
_LINKED_FIGURE = re.compile(r"!\[[^\]\n]*\]\(([^()\s/\\]+)\)")


class ReportOutputError(OutputPathError):
    """The report directory is refused, or holds a file in the way that the report did not write."""


def _default_file_mode() -> int:
    """``0o666`` masked by the process umask (what ``open()`` would create)."""
    return default_file_mode()


def _report_target(directory: str | os.PathLike[str]) -> Path:
    """The absolute, normalized report directory (``a/x/../b`` is ``a/b``: nothing made for x)."""
    text = os.fspath(directory)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text:
        raise ReportOutputError("report directory: empty path (use '.' for the current directory)")
    target = Path(os.path.realpath(os.path.abspath(text)))
    try:
        info = os.stat(target)
    except FileNotFoundError:
        return target
    if not stat.S_ISDIR(info.st_mode):
        raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), text)
    return target


def _regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _head(path: Path, size: int) -> str:
    with open(path, "rb") as fh:
        return fh.read(size).decode("utf-8", "replace")


def _owned_names(target: Path) -> set[str]:
    """The files in ``target`` that a previous dampstab report wrote (and its manifest).

    Those the manifest (:data:`MANIFEST_NAME`) lists; for a report written before the
    manifest, index.md and index.html when they carry dampstab's "Generated by" line
    and the figures such an index.md links.
    """
    owned: set[str] = set()
    manifest = target / MANIFEST_NAME
    with contextlib.suppress(OSError, ValueError):
        if _regular(manifest) and manifest.stat().st_size <= _INDEX_SCAN_BYTES:
            record = json.loads(_head(manifest, _INDEX_SCAN_BYTES))
            files = record.get("files") if isinstance(record, dict) else None
            if record.get("written_by") == "dampstab report" and isinstance(files, list):
                owned.add(MANIFEST_NAME)
                owned.update(
                    n
                    for n in files
                    if isinstance(n, str) and _plain_name(n) and _regular(target / n)
                )
    md, page = target / "index.md", target / "index.html"
    with contextlib.suppress(OSError, ValueError):
        if _regular(md) and _MD_MARKER in _head(md, _INDEX_SCAN_BYTES):
            owned.add("index.md")
            if md.stat().st_size <= _INDEX_MAX_BYTES:
                links = _LINKED_FIGURE.findall(_head(md, _INDEX_MAX_BYTES))
                owned.update(n for n in links if _plain_name(n) and _regular(target / n))
    with contextlib.suppress(OSError, ValueError):
        if _regular(page) and _HTML_MARKER in _head(page, _INDEX_SCAN_BYTES):
            owned.add("index.html")
    return owned


def _plain_name(name: str) -> bool:
    return bool(name) and name not in (".", "..") and "/" not in name and os.sep not in name


def _manifest(names: Iterable[str]) -> bytes:
    record = {"written_by": "dampstab report", "files": sorted(set(names))}
    return (json.dumps(record, indent=1) + "\n").encode("utf-8")


def _check_overwrites(target: Path, names: Iterable[str], owned: set[str], force: bool) -> None:
    """Refuse to replace anything but a regular file, and (unless ``force``) a foreign one."""
    for name in names:
        path = target / name
        try:
            info = os.lstat(path)
        except FileNotFoundError:
            continue
        if not stat.S_ISREG(info.st_mode):
            raise ReportOutputError(
                f"{str(path)!r} exists and is not a regular file: the report does not replace it"
            )
        if name not in owned and not force:
            raise ReportOutputError(
                f"{str(path)!r} exists and was not written by dampstab report: "
                "not overwritten (force=True, or --force, replaces it)"
            )


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """Hold an exclusive flock on ``directory`` (the report's parent) while writing.

    Locking the parent directory itself, not a lock file beside the report, leaves no
    file behind (e.g. at a repository's root); two writers of one report directory
    share the parent, so they take turns and each one's report is whole.
    """
    if fcntl is None:
        yield
        return
    fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _make_parents(directory: Path) -> list[Path]:
    """Create ``directory`` and its missing parents; return the ones created, outermost first."""
    missing: list[Path] = []
    p = directory
    while not p.exists():
        missing.append(p)
        if p.parent == p:
            break
        p = p.parent
    created: list[Path] = []
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except FileExistsError:
            continue
        created.append(d)
    return created


def _remove_tree(path: Path | None) -> None:
    if path is not None:
        with _deferred():
            shutil.rmtree(path, ignore_errors=True)


def _stage(stage: Path, payload: Sequence[tuple[str, bytes]], mode: int) -> None:
    for name, data in payload:
        fd = os.open(stage / name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fchmod(fh.fileno(), mode)
            os.fsync(fh.fileno())
    _fsync_directory(stage)


def _fsync_directory(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one step (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_uint,
    ]
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False  # the file system cannot exchange: rename aside instead
    raise OSError(code, os.strerror(code), str(b))


def _swappable(target: Path, entries: list[str], owned: set[str]) -> bool:
    """Whether the whole directory can be swapped: it holds the previous report, nothing else."""
    if not entries or not set(entries) <= owned:
        return False
    if not all(_regular(target / e) for e in entries):
        return False
    try:
        if os.stat(target).st_dev != os.stat(target.parent).st_dev:  # a mount point
            return False
        cwd = Path(os.path.realpath(os.getcwd()))
    except OSError:
        return False
    if cwd == target or target in cwd.parents:  # renaming our own working directory away
        return False
    return os.access(target.parent, os.W_OK)


def _commit_swap(stage: Path, target: Path, owned: set[str]) -> None:
    """Put ``stage`` in place of the directory ``target`` (which holds only the old report)."""
    if _exchange(stage, target):
        old = stage
    else:
        old = stage.with_name(stage.name + "-old")
        os.rename(target, old)
        try:
            os.rename(stage, target)
        except BaseException:
            os.rename(old, target)
            raise
    _fsync_directory(target.parent)
    # the old report: its own files go; anything created meanwhile moves to the new directory
    for entry in os.listdir(old):
        src = old / entry
        if entry in owned:
            with contextlib.suppress(OSError):
                os.unlink(src)
        elif not os.path.lexists(target / entry):
            with contextlib.suppress(OSError):
                os.rename(src, target / entry)
    with contextlib.suppress(OSError):
        os.rmdir(old)


def _commit_in_place(stage: Path, target: Path, names: Sequence[str], stale: Iterable[str]) -> None:
    """Rename each staged file into ``target``; on an error put every old file back."""
    done: list[tuple[str, Path | None]] = []
    try:
        for name in names:
            backup: Path | None = stage / f".old.{len(done)}"
            try:
                os.link(target / name, backup)
            except FileNotFoundError:
                backup = None
            except OSError:  # no hard links here: keep the old file in place until replaced
                backup = None
            os.replace(stage / name, target / name)
            done.append((name, backup))
    except BaseException:
        for name, backup in reversed(done):
            with contextlib.suppress(OSError):
                if backup is not None:
                    os.replace(backup, target / name)
                else:
                    os.unlink(target / name)
        raise
    for name in stale:
        with contextlib.suppress(OSError):
            os.unlink(target / name)
    _fsync_directory(target)


def write_report(
    report: Report, directory: str | os.PathLike[str], *, force: bool = False
) -> Report:
    """Write a composed report into ``directory``, as a whole.

    Every file is first written into a staging directory; only when all are complete
    does the report replace the previous one:

    * when ``directory`` is new, or holds the previous report and nothing else, the
      staging directory is swapped in for it in one step (``renameat2`` exchange on
      Linux; elsewhere two renames, the old directory moved aside, then removed);
    * when it also holds other files (e.g. a repository's root), each file is renamed
      into place (figures first, the indexes last) with SIGINT and SIGTERM held, and
      any error puts the previous files back.

    Either way an interrupt or error leaves the previous report intact and no
    temporary file, and an exclusive lock (flock on the parent directory) keeps two
    concurrent writers from mixing their files. Files the report does not own are
    never touched; a file it would replace that it did not write (an ``index.md``
    without dampstab's "Generated by" line, an image not linked from dampstab's
    ``index.md``) is refused unless ``force``. Figures of the previous report that
    the new one no longer has are removed.

    Parameters
    ----------
    report : Report
    directory : path-like
        Created (with parents) if missing; ``a/x/../b`` means ``a/b`` (no ``x`` is
        made). The empty path is refused.
    force : bool
        Replace files of the report's names that dampstab did not write.

    Returns
    -------
    Report
        ``report`` with ``directory`` set.

    Raises
    ------
    ReportOutputError
        For the empty path, a file in the way that is not a regular file, or one
        dampstab did not write (without ``force``).
    NotADirectoryError
        If ``directory`` exists and is not a directory.
    """
    target = _report_target(directory)
    payload: list[tuple[str, bytes]] = [(f.filename, f.data) for f in report.figures]
    payload += [
        ("index.md", report.markdown.encode("utf-8")),
        ("index.html", report.html.encode("utf-8")),
    ]
    names = [n for n, _ in payload]
    for name in names:
        if not _plain_name(name) or name == MANIFEST_NAME:
            raise ReportOutputError(f"report file name {name!r} is not a plain file name")
    if len(set(names)) != len(names):
        raise ReportOutputError(f"report file names repeat: {names}")
    mode = default_file_mode()
    created: list[Path] = []
    stage: Path | None = None
    try:
        created = _make_parents(target.parent)
        with _locked(target.parent):
            exists = target.is_dir()
            entries = os.listdir(target) if exists else []
            owned = _owned_names(target) if exists else set()
            _check_overwrites(target, [*names, MANIFEST_NAME], owned, force)
            swap = not exists or _swappable(target, entries, owned)
            # the manifest first: whatever happens next, every file of either report is listed
            payload.insert(0, (MANIFEST_NAME, _manifest([*names, *(owned - {MANIFEST_NAME})])))
            with _deferred():
                stage = Path(
                    tempfile.mkdtemp(prefix=_STAGE_PREFIX, dir=target.parent if swap else target)
                )
            _stage(stage, payload, mode)
            with _deferred():
                raise_if_interrupted()  # an interrupt some library swallowed: keep the old
                if not exists:
                    os.chmod(stage, 0o777 & ~_umask())
                    os.rename(stage, target)
                    stage = None
                    _fsync_directory(target.parent)
                elif swap:
                    os.chmod(stage, stat.S_IMODE(os.stat(target).st_mode))
                    _commit_swap(stage, target, owned)
                    stage = None
                else:
                    stale = sorted(owned - {MANIFEST_NAME} - set(names))
                    _commit_in_place(stage, target, [n for n, _ in payload], stale)
                    _remove_tree(stage)
                    stage = None
    except BaseException:
        _remove_tree(stage)
        with _deferred():
            for d in reversed(created):
                with contextlib.suppress(OSError):
                    os.rmdir(d)
        raise
    shown = Path(directory)
    if not _same_file(shown, target):
        shown = target
    return dataclasses.replace(report, directory=shown)


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_report_directory(directory: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Check, before composing, that a report can be written to ``directory``.

    The same refusals as :func:`write_report` for ``index.md`` and ``index.html``
    (the figure names depend on the composition); nothing is created.

    Returns
    -------
    Path
        The normalized absolute directory.
    """
    target = _report_target(directory)
    if target.is_dir():
        _check_overwrites(target, _INDEXES, _owned_names(target), force)
    return target


def build_report(
    directory: str | os.PathLike[str] = "reports",
    *,
    force: bool = False,
    **options: Any,
) -> Report:
    """Compose a report (:func:`compose_report` options) and write it to ``directory``.

    Parameters
    ----------
    directory : path-like
        See :func:`write_report`.
    force : bool
        See :func:`write_report`.
    **options
        Passed to :func:`compose_report`.

    Returns
    -------
    Report
        The written report; ``report.files`` lists the paths.
    """
    check_report_directory(directory, force=force)  # fail before the (slow) composition
    if options.get("command") is None:
        # an absolute directory is written 'DIR': the bytes do not depend on the machine's paths
        shown = "DIR" if os.path.isabs(os.fspath(directory)) else directory
        options["command"] = _library_call(
            "build_report",
            {**{k: v for k, v in options.items() if k != "command"}, "force": force or None},
            (shown,),
        )
    return write_report(compose_report(**options), directory, force=force)


def systems_from_pairs(pairs: Iterable[tuple[str, float, float]]) -> tuple[System, ...]:
    """Systems from ``(name, a_x, a_v)`` triples (a convenience for the CLI and scripts)."""
    return tuple(System(n, a_x, a_v) for n, a_x, a_v in pairs)
