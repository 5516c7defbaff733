"""The report's scene tables and figures, its trade-off, :func:`cfl_tables`, the sweep figures."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dampstab._format import format_number
from dampstab._validation import InvalidParameterError, check_choice
from dampstab.report._model import (
    DEFAULT_METHODS,
    FigureEntry,
    System,
    Table,
    _one_axes,
    _render,
    _seconds,
    _Settings,
)

# Inside functions, as the exceptions to imports at the top: ``dampstab.plots``
# (matplotlib) where a figure is drawn, so that ``import dampstab.report`` loads no
# matplotlib; the particle package, its analysis and SPH, which a report of systems only
# (``scene=False``) never loads; ``workprecision.tradeoff``, which the report treats as
# optional (``_tradeoff_available``); ``dampstab.sweep`` (the particles, and pandas to
# read a table).


def _scene_name(source: str) -> str:
    return Path(source).name if source.endswith(".toml") else source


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
