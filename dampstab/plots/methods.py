"""Figures of the integrators on the 2×2 test systems: accuracy, stability regions and
work-precision.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import NullFormatter
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, as_finite_float
from dampstab.accuracy import analyze_step, max_stable_step
from dampstab.plots._style import (
    _AXIS_LIMIT,
    _FAMILY_LINESTYLES,
    _OMEGA_H_LABEL,
    ACCURACY_QUANTITIES,
    FAMILIES,
    PALETTE,
    _family_style,
    _get,
    _group_label,
    _has,
    _label_ends,
    _last_finite,
    _legend,
    _new_axes,
    _new_figure,
    coinciding,
    group_by_family,
    method_family,
    method_style,
)


def _default_omega_h(n: int = 400) -> NDArray[np.float64]:
    return np.geomspace(1e-2, 1e2, n)


def accuracy_curve(
    methods: Iterable[str],
    quantity: str,
    *,
    zeta: float = 0.0,
    omega_h: ArrayLike | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    ylim: tuple[float, float] | None = None,
    legend: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """One accuracy measure of each integrator against ``ω_n h``.

    The test system is ``ω_n = 1``, ``a_x = −1``, ``a_v = −2ζ`` so ``h = ω_n h``.
    The measure comes from :func:`dampstab.accuracy.analyze_step`; the part of
    each curve where the step is unstable is drawn faint.

    Parameters
    ----------
    methods : iterable of str
        Registry names of :data:`dampstab.integrators.METHODS`.
    quantity : {"spectral_radius", "numerical_damping_ratio", "period_error", "amplitude_error"}
        A field of :class:`~dampstab.accuracy.StepAnalysis`.
    zeta : float, optional
        Damping ratio of the test system, ≥ 0.
    omega_h : array_like, shape (n,), optional
        Values of ``ω_n h``; default 400 points log-spaced on [1e-2, 1e2].
    params : mapping, optional
        ``{method: {param: value}}`` passed to :func:`analyze_step`.
    ylim : (float, float), optional
    legend : bool, optional
    ax : Axes, optional

    Returns
    -------
    Axes

    Notes
    -----
    The exact propagator's values are drawn in black for reference:
    ``ρ = e^{−ζ ω_n h}`` (for ζ ≤ 1), ``ζ̄ = ζ`` and zero period and amplitude error.
    """
    if quantity not in ACCURACY_QUANTITIES:
        raise InvalidParameterError(
            f"quantity must be one of {', '.join(ACCURACY_QUANTITIES)}, got {quantity!r}"
        )
    zeta = _damping_ratio_argument(zeta)
    ax = _new_axes(ax)
    wh = _default_omega_h() if omega_h is None else as_finite_array(omega_h, "omega_h")
    analyses = _accuracy_analyses(methods, wh, zeta, params)
    return _draw_accuracy_curve(ax, wh, analyses, quantity, zeta, ylim, legend)


def _draw_accuracy_curve(
    ax: Axes,
    wh: NDArray[np.float64],
    analyses: Mapping[str, Any],
    quantity: str,
    zeta: float,
    ylim: tuple[float, float] | None,
    legend: bool,
) -> Axes:
    """Draw ``quantity`` of the step analyses ``{method: StepAnalysis}`` (see accuracy_curve)."""
    for name, res in analyses.items():
        y = np.asarray(getattr(res, quantity), dtype=float)
        if y.ndim > 1:  # a per-root quantity: take the principal root with Im ≥ 0
            y = y[..., 0]
        stable = np.asarray(res.stable, dtype=bool)
        style = method_style(name)
        ax.plot(wh, np.where(stable, y, np.nan), lw=1.6, label=name, **style)
        ax.plot(
            wh,
            np.where(stable, np.nan, y),
            lw=1.0,
            alpha=0.3,
            color=style["color"],
            linestyle=style["linestyle"],
        )
    exact = {
        "spectral_radius": np.exp(-_slowest_decay_rate(zeta) * wh),
        "numerical_damping_ratio": np.full_like(wh, zeta),
        "period_error": np.zeros_like(wh),
        "amplitude_error": np.zeros_like(wh),
    }[quantity]
    ax.plot(
        wh, exact, color=PALETTE["exact"]["line"], lw=1.0, ls=":", label="exact $e^{\\lambda h}$"
    )
    ax.set_xscale("log")
    ax.set_xlim(wh.min(), wh.max())
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_xlabel(_OMEGA_H_LABEL)
    ax.set_ylabel(ACCURACY_QUANTITIES[quantity] + "  (–)")
    ax.set_title(f"{ACCURACY_QUANTITIES[quantity].split(' $')[0].capitalize()}, ζ = {zeta:g}")
    if legend:
        _legend(ax, fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.25)
    return ax


def _slowest_decay_rate(zeta: float) -> float:
    """σ/ω_n of the slowest mode, ζ − √(ζ² − 1) above ζ = 1, written 1/(ζ + √(ζ² − 1)):
    no cancellation, and no overflow of ζ² (ζ reaches 10³⁰⁰ for a_v = −10³⁰⁰, a_x = −1)."""
    if zeta <= 1.0:
        return max(zeta, 0.0)
    return 1.0 / (zeta + zeta * math.sqrt((1.0 - 1.0 / zeta) * (1.0 + 1.0 / zeta)))


def _damping_ratio_argument(zeta: Any) -> float:
    zeta = as_finite_float(zeta, "zeta")
    if zeta < 0:
        raise InvalidParameterError(f"zeta must be >= 0, got {zeta:g}")
    return zeta


def _accuracy_analyses(
    methods: Iterable[str],
    wh: NDArray[np.float64],
    zeta: float,
    params: Mapping[str, Mapping[str, Any]] | None,
) -> dict[str, Any]:
    """``analyze_step`` of each method on the test system ``a_x = −1, a_v = −2ζ``."""
    return {
        name: analyze_step(name, wh, -1.0, -2.0 * zeta, **dict((params or {}).get(name, {})))
        for name in methods
    }


def accuracy_figure(
    methods: Sequence[str],
    zetas: Sequence[float] = (0.0, 0.2),
    *,
    omega_h: ArrayLike | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    fig: Figure | None = None,
) -> Figure:
    """The standard structural-dynamics accuracy plots, one column per ζ.

    Rows: spectral radius, numerical damping ratio ζ̄, period error, against
    ``ω_n h`` (see :func:`accuracy_curve`). One shared legend below.

    Parameters
    ----------
    methods : sequence of str
    zetas : sequence of float, optional
        Damping ratios of the columns (ζ = 0 and a damped case by default).
    omega_h : array_like, optional
    params : mapping, optional
    fig : Figure, optional
        Draw into this (empty) figure; a new pyplot figure otherwise.

    Returns
    -------
    Figure
    """
    fig = _new_figure(fig, (5.2 * len(zetas), 10.5))
    axes = fig.subplots(3, len(zetas), squeeze=False, sharex=True)
    rows = (
        ("spectral_radius", (0.0, 1.5)),
        ("numerical_damping_ratio", (-0.25, 0.8)),
        ("period_error", (-0.3, 1.0)),
    )
    wh = _default_omega_h() if omega_h is None else as_finite_array(omega_h, "omega_h")
    for j, z in enumerate(zetas):
        z = _damping_ratio_argument(z)
        analyses = _accuracy_analyses(methods, wh, z, params)  # one per column, not per row
        for i, (quantity, ylim) in enumerate(rows):
            ylim_z = (
                # capped: matplotlib's tickers overflow near the top of the float range
                (ylim[0], max(ylim[1], min(1.5 * z + 0.2, _AXIS_LIMIT)))
                if quantity == "numerical_damping_ratio"
                else ylim
            )
            _draw_accuracy_curve(axes[i, j], wh, analyses, quantity, z, ylim_z, legend=False)
            if i < len(rows) - 1:
                axes[i, j].set_xlabel("")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(5, len(labels)), fontsize=8)
    fig.suptitle(
        r"Integrator accuracy on $\ddot x + 2\zeta\omega_n \dot x + \omega_n^2 x = 0$ (faint: "
        r"unstable step)"
    )
    return fig


def stability_regions(
    methods: Iterable[str],
    *,
    zeta: ArrayLike | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    omega_h_range: tuple[float, float] | None = None,
    mark_zetas: Sequence[float] = (),
    ax: Axes | None = None,
) -> Axes:
    """Stability regions of integrators in the (ω_n h, ζ) plane.

    Each method's boundary is ``ω_n h_max(ζ) = ω_n · max_stable_step(method, −ω_n², −2ζω_n)``
    (ω_n = 1): every step left of its curve is stable. The curve's ζ = 0 value,
    the undamped max stable step, is marked (a dot) and written in its label, which
    sits at the curve's upper end (no legend). Curves that coincide
    (:func:`coinciding`) are drawn once, labelled ``a = b``; the line style gives the
    method family (:func:`method_family`). Unconditionally stable methods have no
    curve: a box lists them.

    Parameters
    ----------
    methods : iterable of str
    zeta : array_like, shape (n,), optional
        Damping ratios; default 0 plus 300 log-spaced points on [1e-3, 1e2].
    params : mapping, optional
        ``{method: {param: value}}``.
    omega_h_range : (float, float), optional
        The horizontal axis limits; default from 1e-2 to three times the
        largest finite limit (at least 10).
    mark_zetas : sequence of float, optional
        Damping ratios of reported systems, drawn as horizontal guides.
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    ax = _new_axes(ax, (7.0, 5.2))
    z = (
        np.concatenate([[0.0], np.geomspace(1e-3, 1e2, 300)])
        if zeta is None
        else as_finite_array(zeta, "zeta")
    )
    methods = list(methods)
    limits = {
        name: np.asarray(
            max_stable_step(name, -1.0, -2.0 * z, **dict((params or {}).get(name, {}))), dtype=float
        )
        for name in methods
    }
    if omega_h_range is None:
        finite_all = np.concatenate(
            [v[np.isfinite(v) & (v > 0)] for v in limits.values()] + [np.ones(1)]
        )
        omega_h_range = (1e-2, float(np.clip(3.0 * finite_all.max(), 10.0, 1e4)))
    lo, hi = omega_h_range
    unconditional = [n for n in methods if not np.any(np.isfinite(limits[n]))]
    drawn = {n: limits[n] for n in methods if n not in unconditional}
    ends = []
    family_index: dict[str, int] = {}
    for group in coinciding(drawn):
        name = group[0]
        family = method_family(name)
        style = _family_style(name, family_index.get(family, 0))
        style["linestyle"] = _FAMILY_LINESTYLES[FAMILIES.index(family) % len(_FAMILY_LINESTYLES)]
        family_index[family] = family_index.get(family, 0) + 1
        limit = limits[name]
        finite = np.isfinite(limit)
        at_zero = float(limit[np.argmin(z)])
        shown = np.where(finite, np.clip(limit, lo, hi), np.nan)
        value = f"{at_zero:.4g}" if math.isfinite(at_zero) else "∞"
        label = f"{_group_label(group)} ({value} at ζ = 0)"
        ax.plot(shown, z, lw=1.8, label=label, **style)
        inside = np.where((shown > lo) & (shown < hi), shown, np.nan)
        top = np.flatnonzero(np.isfinite(inside))
        if top.size:  # label at the curve's upper end within the axes
            ends.append((float(inside[top[-1]]), float(z[top[-1]]), label, style["color"]))
        if math.isfinite(at_zero) and lo <= at_zero <= hi:
            ax.plot(
                [at_zero],
                [0.0],
                marker="o",
                ms=7,
                color=style["color"],
                mec="black",
                clip_on=False,
                zorder=5,
            )
    if unconditional:
        ax.text(
            0.98,
            0.03,
            "unconditionally stable (no curve):\n" + "\n".join(unconditional),
            transform=ax.transAxes,
            va="bottom",
            ha="right",
            fontsize=8,
            bbox={"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.7", "alpha": 0.9},
        )
    for mark in mark_zetas:
        zm = float(mark) + 0.0  # no "-0"
        if zm <= 0:  # the bottom edge already is ζ = 0
            continue
        ax.axhline(zm, color="0.4", lw=0.8, ls="-.")
        ax.annotate(
            f"ζ = {zm:g}",
            (hi, zm),
            textcoords="offset points",
            xytext=(-4, 3),
            ha="right",
            fontsize=8,
            color="0.3",
        )
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.1, linscale=0.6)
    ax.set_xlim(lo, hi)
    ax.set_ylim(0.0, float(np.max(z)))
    ax.set_xlabel(_OMEGA_H_LABEL)
    ax.set_ylabel("damping ratio ζ  (–, symlog)")
    ax.set_title(
        r"Stability regions: stable left of each curve (dots: max stable $\omega_n h$ at $\zeta "
        r"= 0$)"
    )
    ax.grid(True, which="both", alpha=0.25)
    _label_ends(ax, ends, fontsize=8)
    return ax


_COST_LABELS: dict[str, str] = {
    "work_per_simulated_second": "work per simulated second  (cost-model units/s)",
    "seconds_per_simulated_second": "cost: wall time per simulated second  (s/s)",
    "force_evaluations_per_simulated_second": "work: force evaluations per simulated second  (1/s)",
}


def _cost_of(candidate: Any, cost: str) -> float:
    try:
        return float(_get(candidate, cost))
    except (KeyError, AttributeError):
        if cost in ("force_evaluations_per_simulated_second", "work_per_simulated_second"):
            # a plain dict (e.g. the CLI's JSON): the metadata's force evaluations per second
            return float(_get(candidate, "force_evaluations")) / float(_get(candidate, "dt"))
        raise


def work_precision(
    candidates: Iterable[Any],
    tol: float | None = None,
    *,
    recommended: Any | None = None,
    cost: str = "seconds_per_simulated_second",
    legend: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """Work-precision diagram: measured error against cost, one line per method.

    Parameters
    ----------
    candidates : iterable of mapping or object
        Each with ``method``, ``dt``, ``measured_error`` and the ``cost`` field
        (keys or attributes), as the ``candidates`` of :func:`dampstab.tradeoff`.
        Points of one method are joined in order of decreasing ``dt``;
        non-finite errors (diverged runs) are left out.
    tol : float, optional
        The error tolerance, a horizontal line.
    recommended : mapping or object, optional
        The recommended candidate, marked with a star.
    cost : str, optional
        The cost axis: ``"seconds_per_simulated_second"`` (measured wall time)
        or ``"force_evaluations_per_simulated_second"`` (machine-independent
        work; computed as ``force_evaluations/dt`` when not a field).
    legend : bool, optional
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    ax = _new_axes(ax)
    by_method: dict[str, list[tuple[float, float, float]]] = {}
    for c in candidates:
        by_method.setdefault(str(_get(c, "method")), []).append(
            (float(_get(c, "dt")), _cost_of(c, cost), float(_get(c, "measured_error"))),
        )
    for name, rows in by_method.items():
        rows.sort(key=lambda r: -r[0])
        arr = np.asarray(rows)
        ok = np.isfinite(arr[:, 1]) & np.isfinite(arr[:, 2]) & (arr[:, 1] > 0) & (arr[:, 2] > 0)
        if not np.any(ok):
            continue
        ax.loglog(
            arr[ok, 1], arr[ok, 2], marker="o", ms=4, lw=1.4, label=name, **method_style(name)
        )
    if tol is not None:
        ax.axhline(float(tol), color="black", ls="--", lw=1, label=f"tolerance = {float(tol):.3g}")
    if recommended is not None:
        ax.loglog(
            [_cost_of(recommended, cost)],
            [float(_get(recommended, "measured_error"))],
            "*",
            ms=16,
            color="gold",
            mec="black",
            zorder=6,
            label=f"recommended: {_get(recommended, 'method')}, "
            f"dt = {float(_get(recommended, 'dt')):.3g} s",
        )
    ax.set_xlabel(_COST_LABELS.get(cost, cost))
    ax.set_ylabel("measured error: max |x − x_ref| / max |x_ref|  (–)")
    ax.set_title("Work-precision: error against " + ("work" if "evaluations" in cost else "cost"))
    if legend:
        _legend(ax, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(True, which="both", alpha=0.25)
    return ax


def accuracy_by_family(
    methods: Sequence[str],
    zeta: float = 0.0,
    *,
    omega_h: ArrayLike | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Accuracy against ``ω_n h`` at one ζ: a row per measure, a column per method family.

    Rows: spectral radius ρ, numerical damping ratio ζ̄ and period error (as
    :func:`accuracy_curve`); columns: the families of :func:`group_by_family`. Each
    curve is labelled at its end (the last stable step drawn); methods whose three
    curves coincide (:func:`coinciding`) are drawn once and labelled ``a = b``.
    Faint: unstable steps; dotted black: exact.

    Parameters
    ----------
    methods : sequence of str
    zeta : float, optional
        Damping ratio of the test system ``a_x = −1, a_v = −2ζ``.
    omega_h : array_like, optional
        Default 400 points log-spaced on [1e-2, 1e2].
    params : mapping, optional
    fig : Figure, optional

    Returns
    -------
    Figure
    """
    zeta = _damping_ratio_argument(zeta)
    groups = group_by_family(methods)
    fig = _new_figure(fig, (4.2 * max(len(groups), 1), 9.5))
    axes = fig.subplots(3, max(len(groups), 1), squeeze=False, sharex=True, sharey="row")
    wh = _default_omega_h() if omega_h is None else as_finite_array(omega_h, "omega_h")
    analyses = _accuracy_analyses(methods, wh, zeta, params)
    rows = (
        ("spectral_radius", (0.0, 1.5)),
        ("numerical_damping_ratio", (-0.25, max(0.8, min(1.5 * zeta + 0.2, _AXIS_LIMIT)))),
        ("period_error", (-0.3, 1.0)),
    )

    def curve(name: str, quantity: str) -> NDArray[np.float64]:
        y = np.asarray(getattr(analyses[name], quantity), dtype=float)
        return y[..., 0] if y.ndim > 1 else y

    exact = {
        "spectral_radius": np.exp(-_slowest_decay_rate(zeta) * wh),
        "numerical_damping_ratio": np.full_like(wh, zeta),
        "period_error": np.zeros_like(wh),
    }
    for j, (family, names) in enumerate(groups.items()):
        joint = {
            n: np.concatenate(
                [curve(n, q) for q, _ in rows] + [np.asarray(analyses[n].stable, float)]
            )
            for n in names
        }
        merged = coinciding(joint)
        for i, (quantity, ylim) in enumerate(rows):
            ax = axes[i, j]
            ends = []
            for k, group in enumerate(merged):
                name = group[0]
                y = curve(name, quantity)
                stable = np.asarray(analyses[name].stable, dtype=bool)
                style = _family_style(name, k)
                shown = np.where(stable, y, np.nan)
                ax.plot(wh, shown, lw=1.6, **style)
                ax.plot(wh, np.where(stable, np.nan, y), lw=1.0, alpha=0.3, **style)
                lo, hi = ylim
                inside = np.where((shown >= lo) & (shown <= hi), shown, np.nan)
                ends.append((*_last_finite(wh, inside), _group_label(group), style["color"]))
            ax.plot(wh, exact[quantity], color=PALETTE["exact"]["line"], lw=1.0, ls=":")
            ax.set_xscale("log")
            ax.set_xlim(wh.min(), wh.max())
            ax.set_ylim(*ylim)
            ax.grid(True, which="both", alpha=0.25)
            if i == 0:
                ax.set_title(family)
            if i == len(rows) - 1:
                ax.set_xlabel(_OMEGA_H_LABEL)
            if j == 0:
                ax.set_ylabel(ACCURACY_QUANTITIES[quantity] + "  (–)")
            _label_ends(ax, ends, fontsize=7.5)
    fig.suptitle(
        f"Integrator accuracy at ζ = {zeta:g} against the step "
        r"(dotted: exact $e^{\lambda h}$; faint: unstable step)"
    )
    return fig


def work_precision_by_family(
    candidates: Iterable[Any],
    tol: float | None = None,
    *,
    recommended: Any | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Error against counted work, a panel per method family.

    x: the cost model's work per simulated second (``work_per_simulated_second``, or
    ``force_evaluations/dt`` for a candidate without it); y: the predicted error (line
    through a method's steps, by decreasing dt) and, for the verified candidates, the
    measured error (filled markers). Coinciding methods are drawn once, labelled
    ``a = b``; dashed: the tolerance; star: the recommendation. No clock is involved.

    Returns
    -------
    Figure
    """
    cands = list(candidates)
    by_method: dict[str, list[tuple[float, float, float, float]]] = {}
    for c in cands:
        verified = bool(_get(c, "verified")) if _has(c, "verified") else True
        measured = float(_get(c, "measured_error")) if verified else math.nan
        predicted = float(_get(c, "predicted_error")) if _has(c, "predicted_error") else measured
        by_method.setdefault(str(_get(c, "method")), []).append(
            (float(_get(c, "dt")), _cost_of(c, "work_per_simulated_second"), predicted, measured)
        )
    groups = group_by_family(by_method)
    fig = _new_figure(fig, (4.3 * max(len(groups), 1), 5.2))
    axes = fig.subplots(1, max(len(groups), 1), squeeze=False, sharex=True, sharey=True)[0]
    arrays = {}
    for name, rows in by_method.items():
        rows.sort(key=lambda r: -r[0])
        arrays[name] = np.asarray(rows, dtype=float)
    positive = [
        a[:, k][np.isfinite(a[:, k]) & (a[:, k] > 0)] for a in arrays.values() for k in (1, 2, 3)
    ]
    rec_method = str(_get(recommended, "method")) if recommended is not None else None
    all_ends = []
    for ax, (family, names) in zip(axes, groups.items(), strict=False):
        ends: list[tuple[float, float, str, str]] = []
        all_ends.append((ax, ends))
        for k, group in enumerate(coinciding({n: arrays[n][:, 1:] for n in names})):
            a = arrays[group[0]]
            style = _family_style(group[0], k)
            ok = np.isfinite(a[:, 1]) & np.isfinite(a[:, 2]) & (a[:, 1] > 0) & (a[:, 2] > 0)
            if np.any(ok):
                ax.plot(a[ok, 1], a[ok, 2], marker="o", ms=4, mfc="white", lw=1.3, **style)
            measured = np.isfinite(a[:, 3]) & (a[:, 3] > 0) & (a[:, 1] > 0)
            if np.any(measured):
                ax.plot(a[measured, 1], a[measured, 3], "o", ms=6, color=style["color"], zorder=4)
            last = np.flatnonzero(ok)
            if last.size:
                ends.append((a[last[-1], 1], a[last[-1], 2], _group_label(group), style["color"]))
        if tol is not None:
            ax.axhline(float(tol), color="black", ls="--", lw=1)
        if recommended is not None and method_family(rec_method) == family:
            ax.plot(
                [_cost_of(recommended, "work_per_simulated_second")],
                [
                    float(_get(recommended, "measured_error"))
                    if math.isfinite(float(_get(recommended, "measured_error")))
                    else float(_get(recommended, "predicted_error"))
                ],
                "*",
                ms=16,
                color="gold",
                mec="black",
                zorder=6,
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(family)
        ax.set_xlabel(_COST_LABELS["work_per_simulated_second"])
        ax.grid(True, which="both", alpha=0.25)
    if any(p.size for p in positive):
        xs = np.concatenate(
            [a[:, 1][np.isfinite(a[:, 1]) & (a[:, 1] > 0)] for a in arrays.values()]
        )
        ys = np.concatenate(
            [a[:, k][np.isfinite(a[:, k]) & (a[:, k] > 0)] for a in arrays.values() for k in (2, 3)]
            + [np.ones(0)]
        )
        if tol is not None:
            ys = np.append(ys, float(tol))
        if xs.size and ys.size:
            axes[0].set_xlim(float(xs.min()) / 1.5, float(xs.max()) * 1.5)
            axes[0].set_ylim(
                max(float(ys.min()) / 3.0, 1e-300), min(float(ys.max()) * 3.0, _AXIS_LIMIT)
            )
    for ax, ends in all_ends:
        _label_ends(ax, ends, fontsize=7.5)
    axes[0].set_ylabel("error: max |x − x_ref| / max |x_ref − x_eq|  (–)")
    handles = [
        Line2D([], [], color="0.3", marker="o", mfc="white", lw=1.3, label="predicted (from G)"),
        Line2D([], [], color="0.3", marker="o", lw=0, ms=6, label="measured (verified runs)"),
    ]
    if tol is not None:
        handles.append(Line2D([], [], color="black", ls="--", label=f"tolerance {float(tol):.3g}"))
    if recommended is not None:
        handles.append(
            Line2D(
                [],
                [],
                marker="*",
                ms=12,
                color="gold",
                mec="black",
                lw=0,
                label=f"recommended: {rec_method}, dt = {float(_get(recommended, 'dt')):.3g} s",
            )
        )
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8)
    fig.suptitle("Work-precision: error against counted work (cost model, no clock)")
    return fig
