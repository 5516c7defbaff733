"""Composition of the report: :func:`compose_report`, the demo figures, :func:`build_report`."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dampstab._format import format_number
from dampstab._validation import InvalidParameterError, as_finite_float, check_choice
from dampstab.integrators import METHODS
from dampstab.regimes import Regime, damping_ratio, eigenvalues, natural_frequency
from dampstab.report._model import (
    DEFAULT_METHODS,
    DEFAULT_SYSTEMS,
    FigureEntry,
    Report,
    System,
    _one_axes,
    _render,
    _seconds,
    _Settings,
    decay_table,
    max_stable_step_table,
    step_analysis_table,
    systems_table,
)
from dampstab.report._render import _html, _markdown
from dampstab.report._scene import (
    WORKPRECISION_TOL,
    _read_sweep,
    _resolve_scene,
    _scene_figures,
    _scene_name,
    _sweep_figures,
    _tradeoff_available,
    _workprecision_figures,
)
from dampstab.report._write import check_report_directory, write_report

# ``from dampstab import plots`` (matplotlib) is done inside the functions that draw, so
# that ``import dampstab.report`` (and the CLI that builds its parser) loads no matplotlib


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
        ``0.5/ω``, with ω the primary system's natural frequency (or the largest ``|λ|``).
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
