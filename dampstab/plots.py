"""Figures of dampstab: the only module that imports matplotlib.

Every function draws one figure panel from the library's numbers (it never
computes physics of its own beyond evaluating library functions on a grid),
takes ``ax=None`` and returns the :class:`~matplotlib.axes.Axes` it drew on;
the few multi-panel functions (``*_figure``) take ``fig=None`` and return the
:class:`~matplotlib.figure.Figure`. With ``ax=None`` a new pyplot figure is
created with constrained layout, so the functions work interactively::

    >>> from dampstab import plots
    >>> ax = plots.regime_map([-4.0, -4.0], [-1.6, -10.0], labels=["a", "b"])
    >>> ax.get_xlabel()
    '$a_x = F_x/m$  (1/s²)'

Colours are consistent across figures: one module-level :data:`PALETTE` maps
each :class:`~dampstab.regimes.Regime` and each integrator name to a colour;
implicit methods are drawn dashed, explicit ones solid.

Without a display (no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux, and no
``MPLBACKEND`` set) the non-interactive Agg backend is selected on import.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import matplotlib

if (
    "matplotlib.pyplot" not in sys.modules
    and not os.environ.get("MPLBACKEND")
    and sys.platform.startswith("linux")
    and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
):
    matplotlib.use("Agg")

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import NullFormatter
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, as_finite_float
from dampstab.regimes import Regime, classify, eigenvalues, natural_frequency, propagator

__all__ = [
    "PALETTE",
    "new_figure",
    "figure_bytes",
    "regime_color",
    "method_style",
    "regime_map",
    "mode_spectrum",
    "eigenvalue_loci",
    "free_responses",
    "decay_rate",
    "accuracy_curve",
    "accuracy_figure",
    "stability_regions",
    "trajectories",
    "trajectory_errors",
    "trajectory_steps",
    "default_trajectory_end",
    "MAX_TRAJECTORY_STEPS",
    "MAX_TRAJECTORY_TIME",
    "stable_steps",
    "work_precision",
    "work_precision_by_family",
    "accuracy_by_family",
    "trajectories_by_family",
    "trajectory",
    "FAMILIES",
    "COINCIDE_RTOL",
    "method_family",
    "group_by_family",
    "coinciding",
    "ACCURACY_QUANTITIES",
]

#: The one palette: a colour per regime (Okabe–Ito, colour-blind safe) and per
#: registered integrator. Unknown method names fall back to a fixed cycle.
PALETTE: dict[str, dict[Any, str]] = {
    "regime": {
        Regime.ILL_POSED: "#D55E00",
        Regime.FREE: "#7F7F7F",
        Regime.UNDAMPED: "#CC79A7",
        Regime.UNDERDAMPED: "#0072B2",
        Regime.CRITICAL: "#E69F00",
        Regime.OVERDAMPED: "#009E73",
    },
    "method": {
        # the default report's methods: the ten tab10 colours
        "forward_euler": "#d62728",
        "symplectic_euler": "#ff7f0e",
        "central_difference": "#1f77b4",
        "rk4": "#9467bd",
        "trapezoidal": "#2ca02c",
        "newmark_linear": "#17becf",
        "hht": "#7f7f7f",
        "generalized_alpha": "#bcbd22",
        "backward_euler": "#8c564b",
        "bdf2": "#e377c2",
        # the rest: darker or lighter relatives
        "verlet": "#1f77b4",  # the same method as central_difference
        "symplectic_euler_x": "#b35806",
        "symplectic_euler_implicit_damping": "#fdb863",
        "implicit_midpoint": "#98df8a",
        "heun": "#ff9896",
        "midpoint": "#c5b0d5",
        "newmark": "#08519c",
    },
    "exact": {"line": "#000000"},
}

_FALLBACK_CYCLE = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd")

#: Axis limits stay within ±this: matplotlib's tick locators multiply the view's span by
#: up to 10 and overflow (a RuntimeWarning, then an OverflowError) near the float maximum.
_AXIS_LIMIT = 1e300

#: Quantities :func:`accuracy_curve` can draw: attribute of StepAnalysis → axis label.
ACCURACY_QUANTITIES: dict[str, str] = {
    "spectral_radius": r"spectral radius $\rho(G)$",
    "numerical_damping_ratio": r"numerical damping ratio $\bar\zeta$",
    "period_error": r"period error $(\bar T - T)/T$",
    "amplitude_error": r"amplitude error $|g|/|e^{\lambda h}| - 1$",
}

_AX_LABEL = "$a_x = F_x/m$  (1/s²)"
_AV_LABEL = "$a_v = F_v/m$  (1/s)"
_OMEGA_H_LABEL = r"$\omega_n h$  (rad per step)"


# --------------------------------------------------------------------------- helpers


def regime_color(regime: Regime | int) -> str:
    """The palette colour of a regime (a :class:`Regime` or its int value)."""
    return PALETTE["regime"][Regime(int(regime))]


def method_style(name: str) -> dict[str, Any]:
    """Line properties of an integrator: its palette colour; dashed when implicit.

    Returns
    -------
    dict
        ``color`` and ``linestyle``, ready for ``ax.plot(..., **style)``.
    """
    color = PALETTE["method"].get(name)
    if color is None:
        color = _FALLBACK_CYCLE[sum(map(ord, name)) % len(_FALLBACK_CYCLE)]
    implicit = False
    try:
        from dampstab.integrators import METHODS

        implicit = bool(getattr(METHODS.get(name), "implicit", False))
    except ImportError:  # integrators not available: solid lines
        pass
    return {"color": color, "linestyle": "--" if implicit else "-"}


def _new_axes(ax: Axes | None, figsize: tuple[float, float] = (6.4, 4.8)) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, new = plt.subplots(figsize=figsize, layout="constrained")
    return new


def _new_figure(fig: Figure | None, figsize: tuple[float, float]) -> Figure:
    if fig is not None:
        return fig
    import matplotlib.pyplot as plt

    return plt.figure(figsize=figsize, layout="constrained")


def _legend(ax: Axes, **kwargs: Any) -> None:
    """``ax.legend(**kwargs)`` when something is labelled (matplotlib warns otherwise)."""
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(**kwargs)


def _get(candidate: Any, key: str) -> Any:
    """Field ``key`` of a mapping or an object (work-precision candidates may be either)."""
    if isinstance(candidate, Mapping):
        return candidate[key]
    return getattr(candidate, key)


# --------------------------------------------------------------------------- families and labels

#: The method families the comparison figures group by, in display order. A method's
#: family comes from its integrator class' metadata (:func:`method_family`).
FAMILIES: tuple[str, ...] = ("explicit", "symplectic and central", "Newmark / α", "implicit")

#: Line styles cycled within a family panel, so close curves stay distinguishable.
_FAMILY_LINESTYLES = ("-", "--", "-.", ":")

#: Curves whose largest relative difference is below this are drawn once, labelled
#: ``a = b`` (:func:`coinciding`).
COINCIDE_RTOL: float = 1e-9


def method_family(name: str) -> str:
    """The family of an integrator, from its class' metadata.

    ``"symplectic and central"`` for an explicit symplectic method (symplectic Euler,
    central difference, Verlet); ``"Newmark / α"`` for the other members of the Newmark
    module (trapezoidal, linear acceleration, HHT, generalized-α); ``"implicit"`` for the
    other implicit methods (backward Euler, BDF2, implicit midpoint); ``"explicit"``
    otherwise (forward Euler, the Runge–Kutta methods, unknown names).

    Examples
    --------
    >>> method_family("rk4"), method_family("verlet"), method_family("hht")
    ('explicit', 'symplectic and central', 'Newmark / α')
    """
    try:
        from dampstab.integrators import METHODS
    except ImportError:  # pragma: no cover - the integrators are part of the package
        return FAMILIES[0]
    cls = METHODS.get(name)
    if cls is None:
        return FAMILIES[0]
    implicit = bool(getattr(cls, "implicit", False))
    if bool(getattr(cls, "symplectic", False)) and not implicit:
        return FAMILIES[1]
    if cls.__module__.endswith(".newmark"):
        return FAMILIES[2]
    return FAMILIES[3] if implicit else FAMILIES[0]


def group_by_family(methods: Iterable[str]) -> dict[str, list[str]]:
    """``{family: [methods]}`` in :data:`FAMILIES` order, only the families present."""
    methods = list(dict.fromkeys(methods))
    groups = {f: [m for m in methods if method_family(m) == f] for f in FAMILIES}
    return {f: ms for f, ms in groups.items() if ms}


def coinciding(curves: Mapping[str, ArrayLike], rtol: float = COINCIDE_RTOL) -> list[list[str]]:
    """Group curves that coincide: largest relative difference below ``rtol``.

    Two curves coincide when they have the same shape, the same non-finite entries
    and ``|a − b| ≤ rtol·max(|a|, |b|)`` elsewhere. Groups keep the order of ``curves``
    (a group is listed at its first member).

    Examples
    --------
    >>> coinciding({"a": [1.0, 2.0], "b": [1.0, 2.0 + 1e-12], "c": [1.0, 3.0]})
    [['a', 'b'], ['c']]
    """
    arrays = {n: np.asarray(v, dtype=float) for n, v in curves.items()}
    groups: list[list[str]] = []
    for name, y in arrays.items():
        for group in groups:
            ref = arrays[group[0]]
            if ref.shape != y.shape:
                continue
            finite = np.isfinite(ref)
            if not np.array_equal(finite, np.isfinite(y)):
                continue
            if not np.array_equal(ref[~finite], y[~finite], equal_nan=True):
                continue
            a, b = ref[finite], y[finite]
            scale = np.maximum(np.abs(a), np.abs(b))
            if np.all(np.abs(a - b) <= rtol * scale):
                group.append(name)
                break
        else:
            groups.append([name])
    return groups


def _group_label(group: Sequence[str]) -> str:
    return " = ".join(group)


def _label_ends(
    ax: Axes,
    items: Sequence[tuple[float, float, str, str]],
    *,
    fontsize: float = 8.0,
    side: str = "right",
) -> None:
    """Direct labels: each ``(x, y, text, colour)`` written beside its line's end point.

    The axes limits must be final. Labels are spread vertically so that none overlaps
    the next (in display units), and they may extend past the axes (constrained layout
    makes room for them).
    """
    if not items:
        return
    fig = ax.figure
    xmin, xmax = ax.get_xlim()
    ymin, ymax = ax.get_ylim()
    rows = []
    for x, y, text, color in items:
        if not (math.isfinite(x) and math.isfinite(y)):
            continue
        x = min(max(x, min(xmin, xmax)), max(xmin, xmax))
        y = min(max(y, min(ymin, ymax)), max(ymin, ymax))
        px, py = ax.transData.transform((x, y))
        rows.append([px, py, x, y, text, color])
    if not rows:
        return
    rows.sort(key=lambda r: r[1])
    step = 1.25 * fontsize * fig.dpi / 72.0 * 1.0
    heights = [step * (1 + r[4].count("\n")) for r in rows]
    placed = [rows[0][1]]
    for i in range(1, len(rows)):
        placed.append(max(rows[i][1], placed[-1] + 0.5 * (heights[i - 1] + heights[i])))
    # shift the stack down if it ran over the top, keeping the spacing
    _, top = ax.transAxes.transform((0.0, 1.0))
    overflow = placed[-1] - (top + 0.5 * step)
    if overflow > 0:
        placed = [p - overflow for p in placed]
    for row, py in zip(rows, placed, strict=True):
        px, py0, x, y, text, color = row
        ax.annotate(
            text,
            (x, y),
            xytext=(5 if side == "right" else -5, (py - py0) * 72.0 / fig.dpi),
            textcoords="offset points",
            ha="left" if side == "right" else "right",
            va="center",
            fontsize=fontsize,
            color=color,
            annotation_clip=False,
            arrowprops=(
                {"arrowstyle": "-", "color": color, "lw": 0.5, "alpha": 0.6}
                if abs(py - py0) > 0.5 * step
                else None
            ),
        )


def _last_finite(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[float, float]:
    ok = np.isfinite(x) & np.isfinite(y)
    if not np.any(ok):
        return math.nan, math.nan
    i = int(np.flatnonzero(ok)[-1])
    return float(x[i]), float(y[i])


def new_figure(figsize: tuple[float, float] = (6.4, 4.8)) -> Figure:
    """A figure with constrained layout that is not registered with pyplot.

    Batch code (the report) uses it so no global pyplot state accumulates and
    nothing needs closing.
    """
    return Figure(figsize=figsize, layout="constrained")


def figure_bytes(fig: Figure, fmt: str = "png", *, dpi: float = 110.0) -> bytes:
    """Render ``fig`` to PNG or SVG bytes, reproducibly.

    Parameters
    ----------
    fig : Figure
    fmt : {"png", "svg"}
    dpi : float, optional
        Resolution of PNG output.

    Returns
    -------
    bytes

    Notes
    -----
    Timestamps are left out and SVG ids are hashed from a fixed salt, so the
    same figure gives the same bytes (the committed report diffs cleanly).
    """
    import io

    if fmt not in ("png", "svg"):
        raise InvalidParameterError(f"fmt must be 'png' or 'svg', got {fmt!r}")
    buffer = io.BytesIO()
    metadata: dict[str, Any] = {"Date": None} if fmt == "svg" else {"Software": None}
    with matplotlib.rc_context({"svg.hashsalt": "dampstab", "svg.fonttype": "path"}):
        fig.savefig(buffer, format=fmt, dpi=dpi, metadata=metadata)
    return buffer.getvalue()


# --------------------------------------------------------------------------- regime map


def _symlog_grid(limit: float, linthresh: float, n: int = 400) -> NDArray[np.float64]:
    """Points on [-limit, 0] dense in both the linear and the logarithmic part of symlog."""
    log_part = -np.geomspace(limit, linthresh, n)
    lin_part = -np.linspace(linthresh, 0.0, n // 4)
    return np.unique(np.concatenate([log_part, lin_part]))


def regime_map(
    a_x: ArrayLike | None = None,
    a_v: ArrayLike | None = None,
    *,
    labels: Sequence[str] | None = None,
    symlog: bool = False,
    linthresh: float | None = None,
    marker_size: float = 60.0,
    title: str = r"Regime map of $\ddot x = a_x x + a_v \dot x$",
    marker_label: str = "marked systems (fill = regime)",
    ax: Axes | None = None,
) -> Axes:
    """The regime map in the (a_x, a_v) plane, with given systems marked.

    Parameters
    ----------
    a_x, a_v : array_like, shape (n,), optional
        Systems to mark; each marker is coloured by its regime (:func:`classify`).
    labels : sequence of str, shape (n,), optional
        Text beside each marker (omit for many points, e.g. a mode spectrum).
    symlog : bool, optional
        Symmetric-log axes, for systems spread over decades (scene modes).
    linthresh : float, optional
        Linear range of the symlog axes in units of ``a_v``; ``a_x`` uses its
        square. Default: from the smallest non-zero marked ``|a_v|``, ``|a_x|``.
    marker_size : float, optional
        Scatter marker area (points²).
    marker_label : str, optional
        Legend entry of the markers.
    title : str, optional
    ax : Axes, optional
        Draw here; a new figure otherwise.

    Returns
    -------
    Axes

    Notes
    -----
    The regions follow :class:`~dampstab.regimes.Regime`: ill-posed for
    ``a_x > 0`` or ``a_v > 0`` (hatched half-planes); under-damped left of the
    critical parabola ``a_v² + 4a_x = 0`` (i.e. ``a_x = −a_v²/4``); over-damped
    between it and ``a_x = 0``; undamped on the half-line ``a_v = 0, a_x < 0``;
    free at the origin. Time rescaling ``a_x → s²a_x, a_v → s a_v`` maps the
    parabola onto itself, so the picture is the same at every scale.
    """
    ax = _new_axes(ax)
    xs = np.zeros(0) if a_x is None else np.atleast_1d(as_finite_array(a_x, "a_x")).ravel()
    vs = np.zeros(0) if a_v is None else np.atleast_1d(as_finite_array(a_v, "a_v")).ravel()
    if xs.shape != vs.shape:
        raise InvalidParameterError(
            f"a_x and a_v must have the same length, got {xs.size} and {vs.size}"
        )
    if labels is not None and len(labels) != xs.size:
        raise InvalidParameterError(f"labels must have {xs.size} entries, got {len(labels)}")

    # Axis extent: the marked systems with a margin, and at least the parabola
    # through the largest |a_v| so both damped regions are visible.
    v_span = max(float(np.max(np.abs(vs), initial=0.0)), 1.0 if xs.size == 0 else 0.0)
    # min(): the parabola through |a_v| > 1e154 lies beyond the float range; show what exists
    x_span = max(float(np.max(np.abs(xs), initial=0.0)), min(v_span, 1e154) ** 2 / 4.0)
    if v_span == 0.0:
        v_span = 2.0 * math.sqrt(x_span) if x_span > 0 else 1.0
    if x_span == 0.0:
        x_span = min(v_span, 1e154) ** 2 / 4.0
    # matplotlib's tickers overflow near the top of the float range: keep the view below 1e300
    x_span, v_span = min(x_span, 7e299), min(v_span, 7e299)
    # and above 0: (1e-300)²/4 underflows, and equal limits make matplotlib warn
    tiny = float(np.finfo(float).tiny)
    x_span, v_span = max(x_span, tiny), max(v_span, tiny)
    if symlog:
        x_lo, v_lo = -x_span * 3.0, -v_span * 3.0
        nz_v = np.abs(vs[vs != 0])
        nz_x = np.abs(xs[xs != 0])
        if linthresh is None:
            cand = [
                float(nz_v.min()) if nz_v.size else v_span,
                math.sqrt(nz_x.min()) if nz_x.size else v_span,
            ]
            linthresh = max(min(cand) / 4.0, v_span * 1e-12, np.finfo(float).tiny)
        lt_v = float(linthresh)
        # (lt_v**2 raises OverflowError above 1.3e154: the a_x threshold stays within the view)
        lt_x = max(min(lt_v, 1e150) ** 2, tiny)
        # the ill-posed side: a margin, or as far as the marked (growing) systems reach
        x_hi = max(lt_x * 3.0, 3.0 * min(float(np.max(xs, initial=0.0)), 7e299))
        v_hi = max(lt_v * 3.0, 3.0 * min(float(np.max(vs, initial=0.0)), 7e299))
        ax.set_xscale("symlog", linthresh=lt_x, linscale=0.5)
        ax.set_yscale("symlog", linthresh=lt_v, linscale=0.5)
        av_grid = _symlog_grid(-v_lo, lt_v)
    else:
        x_lo, v_lo = -1.25 * x_span, -1.25 * v_span
        x_hi = max(0.35 * x_span, 1.25 * min(float(np.max(xs, initial=0.0)), 7e299))
        v_hi = max(0.35 * v_span, 1.25 * min(float(np.max(vs, initial=0.0)), 7e299))
        av_grid = np.linspace(v_lo, 0.0, 600)

    # the limits are set below; autoscaling to systems near 1e308 overflows in matplotlib
    ax.set_autoscale_on(False)
    reg_col = PALETTE["regime"]
    with np.errstate(over="ignore"):  # beyond the float range the curve is off the axes anyway
        parabola = -(av_grid**2) / 4.0
    ax.fill_betweenx(
        av_grid,
        x_lo,
        np.maximum(parabola, x_lo),
        color=reg_col[Regime.UNDERDAMPED],
        alpha=0.12,
        linewidth=0,
    )
    ax.fill_betweenx(
        av_grid,
        np.maximum(parabola, x_lo),
        0.0,
        color=reg_col[Regime.OVERDAMPED],
        alpha=0.12,
        linewidth=0,
    )
    ill = reg_col[Regime.ILL_POSED]
    ax.axvspan(0.0, x_hi, color=ill, alpha=0.10, hatch="//", linewidth=0)
    ax.axhspan(0.0, v_hi, color=ill, alpha=0.10, hatch="//", linewidth=0)
    ax.plot(parabola, av_grid, color=reg_col[Regime.CRITICAL], linewidth=2.2, zorder=3)
    ax.plot([x_lo, 0.0], [0.0, 0.0], color=reg_col[Regime.UNDAMPED], linewidth=2.2, zorder=3)
    ax.plot([0.0], [0.0], "o", color=reg_col[Regime.FREE], markersize=7, zorder=4)

    if xs.size:
        regimes = np.atleast_1d(classify(xs, vs))
        colors = [regime_color(r) for r in regimes]
        # a system beyond the view is drawn on its edge: matplotlib's transforms overflow to
        # NaN for points near 1e308
        drawn_x, drawn_v = np.clip(xs, x_lo, x_hi), np.clip(vs, v_lo, v_hi)
        ax.scatter(
            drawn_x, drawn_v, s=marker_size, c=colors, edgecolors="black", linewidths=0.8, zorder=5
        )
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(v_lo, v_hi)
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(v_lo, v_hi)
    ax.set_xlabel(_AX_LABEL)
    ax.set_ylabel(_AV_LABEL)
    ax.set_title(title)
    handles = [
        Patch(
            facecolor=reg_col[Regime.UNDERDAMPED], alpha=0.3, label="under-damped: $a_v^2+4a_x<0$"
        ),
        Patch(facecolor=reg_col[Regime.OVERDAMPED], alpha=0.3, label="over-damped: $a_v^2+4a_x>0$"),
        Line2D([], [], color=reg_col[Regime.CRITICAL], lw=2.2, label="critical: $a_v^2+4a_x=0$"),
        Line2D([], [], color=reg_col[Regime.UNDAMPED], lw=2.2, label="undamped: $a_v=0$, $a_x<0$"),
        Line2D([], [], color=reg_col[Regime.FREE], marker="o", lw=0, label="free: $a_x=a_v=0$"),
        Patch(facecolor=ill, alpha=0.25, hatch="//", label="ill-posed: $a_x>0$ or $a_v>0$"),
    ]
    if xs.size:
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                lw=0,
                markerfacecolor="white",
                markeredgecolor="black",
                label=marker_label,
            )
        )
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        borderaxespad=0,
        fontsize=8,
        framealpha=0.9,
    )
    if symlog:
        _symlog_ticks(ax.xaxis, x_lo, x_hi, lt_x)
        _symlog_ticks(ax.yaxis, v_lo, v_hi, lt_v)
    ax.grid(True, alpha=0.3)
    if xs.size and labels:  # last: the layout (legend outside) must be final to measure
        _place_labels(ax, drawn_x, drawn_v, list(labels))
    return ax


def _place_labels(
    ax: Axes, xs: NDArray[np.float64], ys: NDArray[np.float64], labels: list[str]
) -> None:
    """Annotate markers without collisions.

    The layout is resolved first so text extents are measured, not guessed;
    each label then takes the first of eight offsets whose box stays inside the
    axes and overlaps no earlier label and no other marker.
    """
    fig = ax.figure
    fig.draw_without_rendering()
    renderer = fig._get_renderer()  # noqa: SLF001 - the public way to measure text needs one
    points = ax.transData.transform(np.column_stack([xs, ys]))
    axes_box = ax.get_window_extent(renderer)
    pad = 6.0 * fig.dpi / 72.0  # keep-out radius around markers, pixels
    placed: list[Any] = []
    options = [(1, 1), (1, -1), (-1, 1), (-1, -1), (0, 1), (0, -1), (1, 0), (-1, 0)]
    style = {
        "fontsize": 8.5,
        "zorder": 6,
        "textcoords": "offset points",
        "bbox": {"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
    }
    for i, text in enumerate(labels):
        others = np.delete(points, i, axis=0)
        annotation = None
        for dx, dy in options:
            candidate = ax.annotate(
                text,
                (xs[i], ys[i]),
                xytext=(7 * dx, 6 * dy),
                ha={1: "left", -1: "right", 0: "center"}[dx],
                va={1: "bottom", -1: "top", 0: "center"}[dy],
                **style,
            )
            box = candidate.get_window_extent(renderer)
            inside = (
                box.x0 >= axes_box.x0
                and box.x1 <= axes_box.x1
                and box.y0 >= axes_box.y0
                and box.y1 <= axes_box.y1
            )
            hits_label = any(box.overlaps(b) for b in placed)
            hits_marker = bool(
                np.any(
                    (others[:, 0] > box.x0 - pad)
                    & (others[:, 0] < box.x1 + pad)
                    & (others[:, 1] > box.y0 - pad)
                    & (others[:, 1] < box.y1 + pad)
                )
            )
            if inside and not hits_label and not hits_marker:
                annotation = candidate
                break
            candidate.remove()
        if annotation is None:  # crowded: fall back to the first position
            annotation = ax.annotate(
                text, (xs[i], ys[i]), xytext=(7, 6), ha="left", va="bottom", **style
            )
        placed.append(annotation.get_window_extent(renderer))


def _symlog_ticks(axis: Any, low: float, high: float, linthresh: float, max_ticks: int = 6) -> None:
    """Sparse ticks on a symlog axis: 0 and powers of ten, never crowding the origin."""

    def decades(limit: float, most: int) -> list[float]:
        top = math.floor(math.log10(limit))
        bottom = math.ceil(math.log10(linthresh)) + 1
        if top - bottom < 2:  # few decades: tick every one, down to the linear range
            bottom -= 1
        step = max(1, math.ceil((top - bottom + 1) / most))
        return [10.0**k for k in range(top, bottom - 1, -step)]

    negative = [-t for t in decades(-low, max_ticks)] if low < -linthresh else []
    # the ill-posed side is usually the short one: fewer ticks
    positive = decades(high, 2) if high > 10.0 * linthresh else []
    axis.set_ticks([*negative, 0.0, *reversed(positive)])


def mode_spectrum(
    a_x: ArrayLike,
    a_v: ArrayLike,
    *,
    title: str = "Scene modes: damping ratio against natural frequency",
    ax: Axes | None = None,
) -> Axes:
    """Every mode of a scene as a point (ω_n, ζ), coloured by regime, with the counts.

    A scene's modes lie on one curve of the (a_x, a_v) plane (Rayleigh damping: a
    line), so they are drawn where they spread out: natural frequency ``ω_n = √(−a_x)``
    (log axis) against damping ratio ``ζ = −a_v/(2ω_n)`` (symmetric-log axis, so
    undamped modes sit on ζ = 0), with the critical line ζ = 1. The legend gives the
    number of modes per regime; free and ill-posed modes (no ω_n) are counted in it
    but not drawn.

    Parameters
    ----------
    a_x, a_v : array_like, shape (n_modes,)
        Modal ``a_x = −ω²`` and ``a_v`` of the scene (its analysis' modes).
    title : str, optional
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    from dampstab.regimes import damping_ratio

    ax = _new_axes(ax, (7.5, 5.0))
    xs = np.atleast_1d(as_finite_array(a_x, "a_x")).ravel()
    vs = np.atleast_1d(as_finite_array(a_v, "a_v")).ravel()
    if xs.shape != vs.shape:
        raise InvalidParameterError(
            f"a_x and a_v must have the same length, got {xs.size} and {vs.size}"
        )
    regimes = np.atleast_1d(classify(xs, vs)) if xs.size else np.zeros(0, int)
    with np.errstate(all="ignore"):
        omega = np.atleast_1d(np.asarray(natural_frequency(xs), dtype=float)) if xs.size else xs
        zeta = np.atleast_1d(np.asarray(damping_ratio(xs, vs), dtype=float)) if xs.size else xs
    drawn = np.isfinite(omega) & (omega > 0) & np.isfinite(zeta)
    zeta = np.where(drawn, np.minimum(zeta, _AXIS_LIMIT), np.nan)
    size = 40.0 if xs.size < 30 else 18.0
    for regime in Regime:
        here = regimes == int(regime)
        n = int(np.count_nonzero(here))
        if not n:
            continue
        shown = here & drawn
        label = f"{regime.label}: {n}" + ("" if np.all(drawn[here]) else " (not drawn: no ω_n)")
        ax.scatter(
            omega[shown] if np.any(shown) else [],
            zeta[shown] if np.any(shown) else [],
            s=size,
            color=regime_color(regime),
            edgecolors="black",
            linewidths=0.5,
            label=label,
            zorder=4,
        )
    ax.set_autoscale_on(False)
    if np.any(drawn):
        lo, hi = float(np.min(omega[drawn])), float(np.max(omega[drawn]))
        z_hi = float(np.max(zeta[drawn]))
    else:
        lo, hi, z_hi = 1.0, 1.0, 1.0
    lo, hi = max(lo / 2.0, 1e-300), min(hi * 2.0, _AXIS_LIMIT)
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.set_yscale("symlog", linthresh=1e-2, linscale=0.5)
    ax.set_ylim(0.0, min(max(3.0 * z_hi, 3.0), _AXIS_LIMIT))
    ax.axhline(1.0, color=regime_color(Regime.CRITICAL), lw=1.6, label="critical: ζ = 1")
    ax.set_xlabel(r"natural frequency $\omega_n = \sqrt{-a_x}$  (rad/s)")
    ax.set_ylabel(r"damping ratio $\zeta = -a_v / (2\omega_n)$  (–, symlog)")
    ax.set_title(f"{title}\n{xs.size} modes")
    _legend(ax, fontsize=8, loc="upper left", title="modes per regime", title_fontsize=8)
    ax.grid(True, which="both", alpha=0.25)
    return ax


# --------------------------------------------------------------------------- eigenvalues


def eigenvalue_loci(
    omega_n: float = 1.0,
    *,
    zeta_max: float = 2.0,
    n_gains: int = 801,
    zeta_marks: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0),
    ax: Axes | None = None,
) -> Axes:
    """Eigenvalue loci of ``x'' + 2ζω_n x' + ω_n² x = 0`` as ζ grows from 0.

    The locus is python-control's root locus of ``1 + c·G(s) = 0`` with
    ``G(s) = s/(s² + ω_n²)`` and the gain ``c = 2ζω_n`` (the damping per unit
    mass): the characteristic polynomial ``s² + c s + ω_n²`` is exactly its
    closed-loop denominator. Marks at ``zeta_marks`` are dampstab's accurate
    :func:`~dampstab.regimes.eigenvalues`, as is the critical double root.

    Parameters
    ----------
    omega_n : float, optional
        Natural frequency (rad/s), > 0.
    zeta_max : float, optional
        Largest damping ratio drawn, > 1 so the over-damped branch shows.
    n_gains : int, optional
        Number of gains of the root locus.
    zeta_marks : sequence of float, optional
        Damping ratios marked and labelled along the locus.
    ax : Axes, optional

    Returns
    -------
    Axes

    Notes
    -----
    Under-damped (ζ < 1): ``λ = ω_n(−ζ ± i√(1−ζ²))`` on the circle ``|λ| = ω_n``.
    Critical (ζ = 1): the double root ``−ω_n``. Over-damped: two real roots
    ``ω_n(−ζ ± √(ζ²−1))``, one going to 0, one to −∞.
    """
    import control  # lazily: it imports matplotlib, and only plots needs it

    omega_n = as_finite_float(omega_n, "omega_n")
    zeta_max = as_finite_float(zeta_max, "zeta_max")
    if omega_n <= 0:
        raise InvalidParameterError(f"omega_n must be > 0, got {omega_n:g}")
    if zeta_max <= 1:
        raise InvalidParameterError(f"zeta_max must be > 1, got {zeta_max:g}")
    ax = _new_axes(ax, (6.4, 5.0))
    w = omega_n
    gains = 2.0 * w * np.linspace(0.0, zeta_max, int(n_gains))
    locus = control.root_locus_map(control.tf([1.0, 0.0], [1.0, 0.0, w * w]), gains).loci
    zeta = gains / (2.0 * w)
    reg = PALETTE["regime"]
    under = zeta < 1.0
    # Under-damped part: the complex pair on the circle; over-damped: the real axis.
    for col in range(locus.shape[1]):
        ax.plot(locus[under, col].real, locus[under, col].imag, color=reg[Regime.UNDERDAMPED], lw=2)
        ax.plot(
            locus[~under, col].real, locus[~under, col].imag, color=reg[Regime.OVERDAMPED], lw=2
        )
    theta = np.linspace(0, 2 * np.pi, 400)
    ax.plot(w * np.cos(theta), w * np.sin(theta), color="0.6", lw=0.8, ls=":", zorder=1)

    marks = np.asarray([z for z in zeta_marks if 0 <= z <= zeta_max], dtype=float)
    lam = eigenvalues(-w * w, -2.0 * marks * w)
    n_slow = 0
    for z, pair in zip(marks, lam, strict=True):
        regime = classify(-w * w, -2.0 * z * w)
        if regime == Regime.CRITICAL:
            continue
        ax.plot(
            pair.real,
            pair.imag,
            "o",
            ms=6,
            mfc="white",
            mec=regime_color(regime),
            mew=1.5,
            zorder=4,
        )
        text = f"ζ={z:g}"
        if regime == Regime.OVERDAMPED:
            # Fast roots are far apart: label above. Slow roots crowd near 0:
            # label below, staggered downwards.
            ax.annotate(
                text,
                (pair[1].real, 0),
                textcoords="offset points",
                xytext=(0, 8),
                ha="center",
                fontsize=8,
            )
            ax.annotate(
                text,
                (pair[0].real, 0),
                textcoords="offset points",
                xytext=(0, -14 - 11 * n_slow),
                ha="center",
                fontsize=8,
            )
            n_slow += 1
        else:
            top = pair[np.argmax(pair.imag)]
            # Label just outside the circle, along the radius.
            direction = top / abs(top)
            ax.annotate(
                text,
                (top.real, top.imag),
                textcoords="offset points",
                xytext=(9 * direction.real, 9 * direction.imag),
                fontsize=8,
                ha="left" if direction.real >= 0 else "right",
                va="bottom" if direction.imag >= 0 else "top",
            )
    ax.plot([-w], [0.0], "*", ms=15, color=reg[Regime.CRITICAL], mec="black", zorder=5)
    ax.annotate(
        f"critical, ζ = 1:\ndouble root λ = $-\\omega_n$ = {-w:.3g}",
        (-w, 0.0),
        textcoords="offset points",
        xytext=(-45, -45),
        ha="center",
        fontsize=8.5,
        arrowprops={"arrowstyle": "->", "lw": 0.8},
    )
    lo = float(np.min(locus.real)) * 1.08
    ax.set_xlim(lo, 0.35 * w)
    ax.set_ylim(-1.25 * w, 1.25 * w)
    ax.axhline(0, color="0.3", lw=0.6)
    ax.axvline(0, color="0.3", lw=0.6)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(r"Re $\lambda$  (1/s)")
    ax.set_ylabel(r"Im $\lambda$  (rad/s)")
    ax.set_title(f"Eigenvalue loci, $\\omega_n$ = {w:g} rad/s, ζ from 0 to {zeta_max:g}")
    ax.legend(
        handles=[
            Line2D([], [], color=reg[Regime.UNDERDAMPED], lw=2, label="under-damped pair (ζ < 1)"),
            Line2D(
                [], [], color=reg[Regime.OVERDAMPED], lw=2, label="over-damped real roots (ζ > 1)"
            ),
            Line2D(
                [],
                [],
                color=reg[Regime.CRITICAL],
                marker="*",
                mec="black",
                ms=12,
                lw=0,
                label="critical point (ζ = 1)",
            ),
            Line2D([], [], color="0.6", ls=":", label=r"$|\lambda| = \omega_n$"),
        ],
        loc="upper left",
        fontsize=8,
        framealpha=0.9,
    )
    ax.grid(True, alpha=0.3)
    return ax


# --------------------------------------------------------------------------- free responses


def _zeta_label(zeta: float, regime: Regime) -> str:
    return f"ζ = {zeta:g} ({regime.label})"


def free_responses(
    omega_n: float = 1.0,
    zetas: Sequence[float] = (0.25, 1.0, 4.0),
    *,
    x0: float = 1.0,
    v0: float = 0.0,
    t_end: float | None = None,
    n_times: int = 801,
    log: bool = False,
    legend: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """Free responses x(t) from the same start for several damping ratios.

    Computed with the exact :func:`~dampstab.regimes.propagator`:
    ``(x(t), v(t)) = e^{At} (x0, v0)`` with ``a_x = −ω_n²``, ``a_v = −2ζω_n``.

    Parameters
    ----------
    omega_n : float, optional
        Natural frequency (rad/s), > 0.
    zetas : sequence of float, shape (k,), optional
        Damping ratios, ≥ 0.
    x0, v0 : float, optional
        The common initial state (m, m/s).
    t_end : float, optional
        End time (s); default four undamped periods.
    n_times : int, optional
    log : bool, optional
        Plot ``|x(t)|`` on a log axis with the envelopes ``e^{−σt}``,
        ``σ = −max Re λ``: the asymptotic decay rate, largest at ζ = 1.
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    omega_n = as_finite_float(omega_n, "omega_n")
    if omega_n <= 0:
        raise InvalidParameterError(f"omega_n must be > 0, got {omega_n:g}")
    z = as_finite_array(list(zetas), "zetas")
    if np.any(z < 0):
        raise InvalidParameterError("zetas must be >= 0")
    ax = _new_axes(ax)
    t_end = 4.0 * 2.0 * np.pi / omega_n if t_end is None else as_finite_float(t_end, "t_end")
    t = np.linspace(0.0, t_end, int(n_times))
    a_x = -(omega_n**2) * np.ones_like(z)
    a_v = -2.0 * z * omega_n
    phi = propagator(a_x[:, None], a_v[:, None], t[None, :])  # (k, n_t, 2, 2)
    x = phi[..., 0, 0] * x0 + phi[..., 0, 1] * v0
    sigma = -np.max(eigenvalues(a_x, a_v).real, axis=-1)
    regimes = np.atleast_1d(classify(a_x, a_v))
    for i, (zi, ri) in enumerate(zip(z, regimes, strict=True)):
        color = regime_color(ri)
        label = _zeta_label(float(zi), Regime(int(ri)))
        if log:
            with np.errstate(divide="ignore"):
                ax.semilogy(t, np.abs(x[i]), color=color, lw=1.6, label=label)
            ax.semilogy(
                t,
                abs(x0) * np.exp(-sigma[i] * t),
                color=color,
                lw=1,
                ls=":",
                label=f"  asymptotic rate $e^{{-{sigma[i]:.3g}t}}$",
            )
        else:
            ax.plot(t, x[i], color=color, lw=1.8, label=label)
    if log:
        ax.set_ylim(1e-6 * max(abs(x0), 1e-300), 2.0 * max(abs(x0), 1e-300))
        ax.set_ylabel("|x(t)|  (m, log scale)")
        ax.set_title("|x(t)| on a log scale (dotted: $e^{-\\sigma t}$): critical decays fastest")
    else:
        ax.axhline(0, color="0.3", lw=0.6)
        ax.set_ylabel("x(t)  (m)")
        ax.set_title(
            f"Free responses from $x_0$ = {x0:g} m, $v_0$ = {v0:g} m/s, $\\omega_n$ = "
            f"{omega_n:g} rad/s"
        )
    ax.set_xlim(0, t_end)
    ax.set_xlabel("t  (s)")
    if legend:
        _legend(ax, fontsize=8, loc="upper right", framealpha=0.9)
    ax.grid(True, alpha=0.3)
    return ax


def decay_rate(
    zeta_max: float = 4.0,
    *,
    zetas: Sequence[float] = (),
    n_zeta: int = 801,
    ax: Axes | None = None,
) -> Axes:
    """Asymptotic decay rate ``σ/ω_n = −max Re λ / ω_n`` against ζ.

    Parameters
    ----------
    zeta_max : float, optional
        Largest ζ drawn, in (1, 1e300].
    zetas : sequence of float, optional
        Damping ratios to mark (e.g. those of :func:`free_responses`).
    n_zeta : int, optional
    ax : Axes, optional

    Returns
    -------
    Axes

    Notes
    -----
    ``σ/ω_n = ζ`` for ζ ≤ 1 and ``ζ − √(ζ² − 1)`` for ζ ≥ 1: the maximum, 1, is
    at critical damping; this is the precise sense in which critical damping
    "decays fastest" (a lightly under-damped response can cross a given band
    earlier, but its envelope decays at only ζω_n).
    """
    ax = _new_axes(ax)
    zeta_max = as_finite_float(zeta_max, "zeta_max")
    if not 1 < zeta_max <= _AXIS_LIMIT:
        raise InvalidParameterError(
            f"zeta_max must be in (1, {_AXIS_LIMIT:g}], got {zeta_max:g} (the axis' limit: "
            "matplotlib's tickers overflow near the top of the float range)"
        )
    # σ = ω_n(ζ − √(ζ² − 1)) falls with infinite slope just above ζ = 1: refine there.
    z = np.unique(
        np.concatenate(
            [np.linspace(0.0, zeta_max, int(n_zeta)), 1.0 + np.geomspace(1e-8, 0.1, 200)]
        )
    )
    rate = -np.max(eigenvalues(-1.0, -2.0 * z).real, axis=-1)
    regimes = classify(-np.ones_like(z), -2.0 * z)
    for r in (Regime.UNDERDAMPED, Regime.OVERDAMPED):
        sel = regimes == r
        if np.any(sel):
            ax.plot(z[sel], rate[sel], color=regime_color(r), lw=2, label=r.label)
    ax.plot(
        [1.0],
        [1.0],
        "*",
        ms=14,
        color=regime_color(Regime.CRITICAL),
        mec="black",
        label=r"critical: maximum $\sigma = \omega_n$",
        zorder=5,
    )
    for zi in zetas:
        if not 0.0 <= float(zi) <= z[-1]:  # off the axes (and -2ζ may overflow)
            continue
        ri = classify(-1.0, -2.0 * float(zi))
        ri_rate = -float(np.max(eigenvalues(-1.0, -2.0 * float(zi)).real))
        ax.plot([zi], [ri_rate], "o", mfc="white", mec=regime_color(ri), mew=1.5, zorder=4)
    ax.set_xlim(0, z[-1])
    ax.set_ylim(0, 1.1)
    ax.set_xlabel("damping ratio ζ  (–)")
    ax.set_ylabel(r"decay rate $\sigma/\omega_n = -\max\,\mathrm{Re}\,\lambda/\omega_n$  (–)")
    ax.set_title("Slowest-mode decay rate against damping")
    _legend(ax, fontsize=8, loc="upper right")
    ax.grid(True, alpha=0.3)
    return ax


# --------------------------------------------------------------------------- integrator accuracy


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
    from dampstab.accuracy import analyze_step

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
    from dampstab.accuracy import max_stable_step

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


# --------------------------------------------------------------------------- trajectories


def _numerical_trajectory(
    method: str,
    h: float,
    a_x: float,
    a_v: float,
    x0: float,
    v0: float,
    n_steps: int,
    params: Mapping[str, Any],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x_n of an integrator on the linear oscillator, from its own start/step (as a simulation)."""
    from dampstab.integrators import LinearOscillator, get

    integrator = get(method, **dict(params))
    problem = LinearOscillator(a_x, a_v)
    state = integrator.start(problem, np.asarray([x0], float), np.asarray([v0], float), h)
    xs = np.empty(n_steps + 1)
    vs = np.empty(n_steps + 1)
    with np.errstate(over="ignore", invalid="ignore"):
        for n in range(n_steps + 1):
            x, v = integrator.unpack(state)
            xs[n], vs[n] = float(np.ravel(x)[0]), float(np.ravel(v)[0])
            if n < n_steps:
                state = integrator.step(problem, state, h)
    return xs, vs


#: The trajectory figures (:func:`trajectories`, :func:`trajectory_errors`) take at most
#: this many steps per method: each step is a Python-level integrator step (20 000 steps:
#: about 0.5 s per method and figure), and the exact curve has
#: :data:`TRAJECTORY_OVERSAMPLING` points per step (8·10⁵ points, 26 MB of propagators).
#: The default step, 0.5/ω over three periods, takes 38.
MAX_TRAJECTORY_STEPS: int = 20_000

#: Points of the exact curve per step of the trajectory figures.
TRAJECTORY_OVERSAMPLING: int = 40

#: The trajectory figures' time axis ends at most here (s): matplotlib's tick locator
#: multiplies the axis span by up to 10 and overflows near the float maximum (1.8e308).
MAX_TRAJECTORY_TIME: float = 1e306


def default_trajectory_end(a_x: float, a_v: float) -> float:
    """The trajectory figures' default end (s): three periods of ω_n (or of the fastest root)."""
    a_x = as_finite_float(a_x, "a_x")
    a_v = as_finite_float(a_v, "a_v")
    w = natural_frequency(a_x)
    scale = (
        float(w)
        if np.isfinite(w) and w > 0
        else float(np.max(np.abs(eigenvalues(a_x, a_v)))) or 1.0
    )
    # 6π/scale is inf for a subnormal |λ| (Python floats do not warn): capped
    # (and at a quarter of the axis limit, so that the steps' last time, below 2·t_end for
    # h <= t_end, stays within it)
    return min(3.0 * 2.0 * math.pi / scale, MAX_TRAJECTORY_TIME / 4.0)


def trajectory_steps(
    h: float, a_x: float, a_v: float, t_end: float | None = None, *, name: str = "h"
) -> int:
    """The number of steps the trajectory figures take (per method), checked against the limits.

    Parameters
    ----------
    h : float
        Step (s), > 0.
    a_x, a_v : float
        The system.
    t_end : float, optional
        End time (s); default :func:`default_trajectory_end`.
    name : str, optional
        How the messages name ``h`` (the CLI passes ``"--h"``).

    Returns
    -------
    int
        ``max(ceil(t_end/h), 1)``; the exact curve has
        ``TRAJECTORY_OVERSAMPLING·steps + 1`` points.

    Raises
    ------
    InvalidParameterError
        For ``h ≤ 0`` or non-finite input; for more than :data:`MAX_TRAJECTORY_STEPS`
        steps (naming the count, the limit and the smallest step within it); for a time
        axis ``steps·h`` beyond :data:`MAX_TRAJECTORY_TIME`.
    """
    h = as_finite_float(h, name)
    if h <= 0:
        raise InvalidParameterError(f"{name} must be > 0, got {h:g}")
    if t_end is None:
        t_end = default_trajectory_end(a_x, a_v)
    else:
        as_finite_float(a_x, "a_x")
        as_finite_float(a_v, "a_v")
    t_end = as_finite_float(t_end, "t_end")
    if t_end <= 0:
        raise InvalidParameterError(f"t_end must be > 0, got {t_end:g}")
    ratio = t_end / h  # inf for a subnormal h
    if not ratio <= MAX_TRAJECTORY_STEPS:
        count = f"{ratio:.3g}" if math.isinf(ratio) or ratio >= 1e15 else f"{math.ceil(ratio)}"
        raise InvalidParameterError(
            f"{name} = {h:g} s needs {count} steps to reach t = {t_end:.4g} s in the trajectory "
            f"figures, above the limit of {MAX_TRAJECTORY_STEPS} (MAX_TRAJECTORY_STEPS); "
            f"give {name} >= {t_end / MAX_TRAJECTORY_STEPS:.4g} s"
        )
    n_steps = max(math.ceil(ratio), 1)
    if n_steps * h > MAX_TRAJECTORY_TIME:
        raise InvalidParameterError(
            f"{name} = {h:g} s makes the trajectory figures' time axis end at {n_steps * h:.4g} s, "
            f"beyond the limit of {MAX_TRAJECTORY_TIME:g} s (MAX_TRAJECTORY_TIME: the plotting "
            "library's axis ticks overflow near the float maximum)"
        )
    return n_steps


def _exact_position(phi: NDArray[np.float64], x0: float, v0: float) -> NDArray[np.float64]:
    """``φ00 x0 + φ01 v0``, a zero start term left out (an ill-posed system's φ overflows to
    inf, and inf·0 would be NaN); where the sum itself overflows it is ±inf, without a warning."""
    x = np.zeros(phi.shape[:-2])
    with np.errstate(over="ignore", invalid="ignore"):
        if x0:
            x = x + phi[..., 0, 0] * x0
        if v0:
            x = x + phi[..., 0, 1] * v0
    return x


def _finite_peak(values: NDArray[np.float64]) -> float:
    """max |values| over the finite ones; 1 if there are none or it is 0."""
    finite = np.abs(values[np.isfinite(values)])
    peak = float(np.max(finite)) if finite.size else 0.0
    return peak or 1.0


def _trajectory_data(methods, h, a_x, a_v, x0, v0, t_end, params):
    n_steps = trajectory_steps(h, a_x, a_v, t_end)
    h = float(h)
    a_x, a_v = float(a_x), float(a_v)
    t_fine = np.linspace(0.0, n_steps * h, TRAJECTORY_OVERSAMPLING * n_steps + 1)
    exact_fine = _exact_position(propagator(a_x, a_v, t_fine), x0, v0)
    t_steps = h * np.arange(n_steps + 1)
    exact_steps = _exact_position(propagator(a_x, a_v, t_steps), x0, v0)
    numerical = {
        name: _numerical_trajectory(
            name, h, a_x, a_v, x0, v0, n_steps, (params or {}).get(name, {})
        )[0]
        for name in methods
    }
    return t_fine, exact_fine, t_steps, exact_steps, numerical


def trajectories(
    methods: Iterable[str],
    h: float,
    a_x: float,
    a_v: float,
    *,
    x0: float = 1.0,
    v0: float = 0.0,
    t_end: float | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    legend: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """Exact x(t) against each integrator's x_n at a step h.

    The exact curve is :func:`~dampstab.regimes.propagator`; the numerical
    points come from each integrator's own ``start``/``step`` on
    :class:`~dampstab.integrators.LinearOscillator`, the code path a simulation
    uses. Divergent runs leave the (clipped) axes.

    Parameters
    ----------
    methods : iterable of str
    h : float
        Step (s), > 0.
    a_x, a_v : float
        The system.
    x0, v0 : float, optional
        Initial state (m, m/s).
    t_end : float, optional
        End time (s); default three periods of ω_n (or of the fastest root).
    params : mapping, optional
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    methods = list(methods)
    ax = _new_axes(ax)
    t_fine, exact_fine, t_steps, _, numerical = _trajectory_data(
        methods, h, a_x, a_v, x0, v0, t_end, params
    )
    ax.set_autoscaley_on(False)  # the limits are set below (autoscaling 1e308 overflows)
    ax.plot(t_fine, exact_fine, color=PALETTE["exact"]["line"], lw=2.2, label="exact", zorder=5)
    for name in methods:
        style = method_style(name)
        ax.plot(t_steps, numerical[name], marker=".", ms=4, lw=1.2, label=name, **style)
    amp = _finite_peak(exact_fine)
    ax.set_ylim(-1.6 * amp, 1.6 * amp)
    ax.set_xlim(0, t_steps[-1])
    ax.set_xlabel("t  (s)")
    ax.set_ylabel("x  (m)")
    regime = classify(a_x, a_v)
    ax.set_title(
        f"Exact vs numerical, h = {h:.4g} s, $a_x$ = {a_x:g}, $a_v$ = {a_v:g} ({regime.label})"
    )
    if legend:
        _legend(ax, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(True, alpha=0.3)
    return ax


def trajectory_errors(
    methods: Iterable[str],
    h: float,
    a_x: float,
    a_v: float,
    *,
    x0: float = 1.0,
    v0: float = 0.0,
    t_end: float | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    legend: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """Position error ``|x_n − x(t_n)|`` of each integrator on a log axis.

    Amplitude drift shows as a steady climb, phase drift as the error reaching
    the size of the solution itself. Parameters as :func:`trajectories`.

    Returns
    -------
    Axes
    """
    methods = list(methods)
    ax = _new_axes(ax)
    _, exact_fine, t_steps, exact_steps, numerical = _trajectory_data(
        methods, h, a_x, a_v, x0, v0, t_end, params
    )
    amp = _finite_peak(exact_fine)
    smallest = amp
    # the limits are set below; autoscaling errors that reach 1e308 overflows in matplotlib
    ax.set_autoscaley_on(False)
    for name in methods:
        with np.errstate(over="ignore", invalid="ignore"):
            err = np.abs(numerical[name] - exact_steps)
        err = np.where((err > 0) & np.isfinite(err), err, np.nan)
        if np.any(np.isfinite(err)):
            smallest = min(smallest, float(np.nanmin(err)))
        ax.semilogy(t_steps, err, marker=".", ms=3, lw=1.2, label=name, **method_style(name))
    ax.axhline(amp, color="0.3", lw=0.8, ls=":", label="max |x| (exact)")
    ax.set_ylim(max(smallest / 3.0, 1e-16 * amp), 30.0 * amp)
    ax.set_xlim(0, t_steps[-1])
    ax.set_xlabel("t  (s)")
    ax.set_ylabel(r"$|x_n - x(t_n)|$  (m)")
    ax.set_title("Position error of each integrator (amplitude and phase drift)")
    if legend:
        _legend(ax, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(True, which="both", alpha=0.25)
    return ax


# --------------------------------------------------------------------------- scenes


def stable_steps(
    steps: Mapping[str, float],
    *,
    limited_by: str | None = None,
    dt: float | None = None,
    kinds: Mapping[str, str] | None = None,
    title: str | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Horizontal bars on a linear axis: the largest stable step of each method, sorted.

    Bars are sorted by step, the largest on top; unconditionally stable methods
    (``inf``) come first, drawn to the edge, hatched; never-stable ones (0) last.

    Parameters
    ----------
    steps : mapping of str to float
        Method name → largest stable step (s): ``inf`` when unconditionally
        stable, 0 when never stable. ``None`` counts as inf.
    limited_by : str, optional
        Name of the force entry that limits the step; shown in the title.
    dt : float, optional
        A step to compare with (e.g. the scene's configured dt), a vertical line.
    kinds : mapping of str to str, optional
        What each step is (``SceneAnalysis.step_kind``: "exact", "lower bound",
        "estimate"), written after its value.
    title : str, optional
    ax : Axes, optional

    Returns
    -------
    Axes
    """
    values = {n: math.inf if steps[n] is None else float(steps[n]) for n in steps}
    # largest first (inf on top), ties in the given order
    order = sorted(values, key=lambda n: -values[n] if values[n] == values[n] else 0.0)
    ax = _new_axes(ax, (7.0, 0.45 * len(order) + 1.8))
    finite = np.asarray([v for v in values.values() if math.isfinite(v) and v > 0])
    hi = float(finite.max()) if finite.size else 1.0
    if dt is not None and math.isfinite(dt) and dt > 0:
        hi = max(hi, float(dt))
    hi = min(1.35 * hi, _AXIS_LIMIT)
    y = np.arange(len(order))
    for yi, name in zip(y, order, strict=True):
        value = values[name]
        color = method_style(name)["color"]
        kind = f" ({kinds[name]})" if kinds and name in kinds else ""
        if math.isinf(value):
            ax.barh(yi, hi, color=color, alpha=0.3, hatch="//", edgecolor=color)
            ax.text(0.01 * hi, yi, "unconditionally stable" + kind, va="center", fontsize=8)
        elif value <= 0:
            ax.text(0.01 * hi, yi, "never stable" + kind, va="center", fontsize=8, color="#D55E00")
        else:
            ax.barh(yi, value, color=color, alpha=0.85)
            ax.text(value + 0.01 * hi, yi, f"{value:.3g} s{kind}", va="center", fontsize=8)
    if dt is not None:
        ax.axvline(dt, color="black", ls="--", lw=1, label=f"configured dt = {dt:.3g} s")
        _legend(ax, fontsize=8, loc="lower right")
    ax.set_yticks(y, order)
    ax.invert_yaxis()
    ax.set_xlim(0.0, hi)
    ax.set_xlabel("largest stable step  (s)")
    if title is None:
        title = "Largest stable step per method (sorted)"
        if limited_by:
            title += f"\nlimiting force: '{limited_by}'"
    ax.set_title(title)
    ax.grid(True, axis="x", alpha=0.25)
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


def _family_style(name: str, index: int) -> dict[str, Any]:
    """The palette colour of ``name`` with the ``index``-th line style of its family panel."""
    return {
        "color": method_style(name)["color"],
        "linestyle": _FAMILY_LINESTYLES[index % len(_FAMILY_LINESTYLES)],
    }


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


def trajectories_by_family(
    methods: Sequence[str],
    h: float,
    a_x: float,
    a_v: float,
    *,
    x0: float = 1.0,
    v0: float = 0.0,
    t_end: float | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
    fig: Figure | None = None,
) -> Figure:
    """Exact x(t) against each integrator's x_n, a column per method family.

    Top row: positions (divergent runs leave the clipped axes; their label sits where
    they leave); bottom row: the position error ``|x_n − x(t_n)|`` (log axis). Each
    curve is labelled at its end; coinciding runs (:func:`coinciding`) are drawn once.

    Returns
    -------
    Figure
    """
    groups = group_by_family(methods)
    fig = _new_figure(fig, (4.2 * max(len(groups), 1), 7.5))
    axes = fig.subplots(2, max(len(groups), 1), squeeze=False, sharex=True, sharey="row")
    t_fine, exact_fine, t_steps, exact_steps, numerical = _trajectory_data(
        list(methods), h, a_x, a_v, x0, v0, t_end, params
    )
    amp = _finite_peak(exact_fine)
    smallest = amp
    errors = {}
    for name in methods:
        with np.errstate(over="ignore", invalid="ignore"):
            err = np.abs(numerical[name] - exact_steps)
        errors[name] = np.where((err > 0) & np.isfinite(err), err, np.nan)
        if np.any(np.isfinite(errors[name])):
            smallest = min(smallest, float(np.nanmin(errors[name])))
    ylim_err = (max(smallest / 3.0, 1e-16 * amp), 30.0 * amp)
    for j, (family, names) in enumerate(groups.items()):
        top, bottom = axes[0, j], axes[1, j]
        for a in (top, bottom):
            a.set_autoscaley_on(False)
        top.set_ylim(-1.6 * amp, 1.6 * amp)
        bottom.set_yscale("log")
        bottom.set_ylim(*ylim_err)
        top.set_xlim(0, t_steps[-1])
        top.plot(t_fine, exact_fine, color=PALETTE["exact"]["line"], lw=2.0, zorder=5)
        bottom.axhline(amp, color="0.3", lw=0.8, ls=":")
        ends_x, ends_e = [], []
        for k, group in enumerate(coinciding({n: numerical[n] for n in names})):
            name = group[0]
            style = _family_style(name, k)
            x = numerical[name]
            top.plot(t_steps, x, marker=".", ms=3, lw=1.1, **style)
            bottom.plot(t_steps, errors[name], marker=".", ms=3, lw=1.1, **style)
            label = _group_label(group)
            inside = np.where(np.abs(x) <= 1.6 * amp, x, np.nan)
            first_out = np.flatnonzero(~(np.abs(x) <= 1.6 * amp))
            if first_out.size:  # diverged: label where it leaves the axes
                i = int(first_out[0])
                ends_x.append(
                    (
                        float(t_steps[i]),
                        float(np.clip(x[i], -1.6 * amp, 1.6 * amp)),
                        label,
                        style["color"],
                    )
                )
            else:
                ends_x.append((*_last_finite(t_steps, inside), label, style["color"]))
            ends_e.append((*_last_finite(t_steps, errors[name]), label, style["color"]))
        top.set_title(family)
        bottom.set_xlabel("t  (s)")
        if j == 0:
            top.set_ylabel("x  (m)")
            bottom.set_ylabel(r"$|x_n - x(t_n)|$  (m)")
        top.grid(True, alpha=0.3)
        bottom.grid(True, which="both", alpha=0.25)
        _label_ends(top, ends_x, fontsize=7.5)
        _label_ends(bottom, ends_e, fontsize=7.5)
    regime = classify(a_x, a_v)
    fig.suptitle(
        f"Exact (black) vs numerical, h = {h:.4g} s, $a_x$ = {a_x:g}, $a_v$ = {a_v:g} "
        f"({regime.label}); bottom: position error (dotted: max |x| exact)"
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


def _has(candidate: Any, key: str) -> bool:
    if isinstance(candidate, Mapping):
        return key in candidate
    return hasattr(candidate, key)


# --------------------------------------------------------------------------- simulated runs


def trajectory(traj: Any, ax: Axes | Sequence[Axes] | None = None) -> Axes | Sequence[Axes]:
    """A simulated run (:class:`dampstab.particles.Trajectory`): positions and energy.

    Two panels: the particles' positions (first two coordinates; the path of each
    particle faint, the start as open circles, the end filled; a 1-D scene: each
    particle's position against time) and the energy over time (kinetic, potential
    and their sum).

    Parameters
    ----------
    traj : Trajectory
    ax : Axes or pair of Axes, optional
        ``None``: a new figure with both panels; one Axes: the energy panel only;
        a pair ``(positions_ax, energy_ax)``: both panels there.

    Returns
    -------
    Axes or tuple of Axes
        The energy Axes when one was given; the pair otherwise.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        _, pair = plt.subplots(1, 2, figsize=(11.0, 4.5), layout="constrained")
        positions_ax, energy_ax = pair
    elif isinstance(ax, Axes):
        positions_ax, energy_ax = None, ax
    else:
        positions_ax, energy_ax = ax
    t = np.asarray(traj.t, dtype=float)
    kinetic = np.asarray(traj.kinetic_energy, dtype=float)
    potential = np.asarray(traj.potential_energy, dtype=float)
    total = kinetic + potential
    energy_ax.plot(t, total, color="black", lw=1.8, label="total")
    energy_ax.plot(t, kinetic, color="#0072B2", lw=1.2, label="kinetic")
    energy_ax.plot(t, potential, color="#009E73", lw=1.2, label="potential")
    energy_ax.set_xlabel("t  (s)")
    energy_ax.set_ylabel("energy  (J)")
    state = " — diverged" if traj.diverged else ""
    step = "adaptive dt" if getattr(traj, "adaptive", False) else f"dt = {traj.dt:.4g} s"
    energy_ax.set_title(f"Energy: {traj.method}, {step}, {traj.steps} steps{state}")
    energy_ax.legend(fontsize=8)
    energy_ax.grid(True, alpha=0.3)
    if positions_ax is None:
        return energy_ax
    x = np.asarray(traj.x, dtype=float)
    if x.ndim == 3 and x.shape[2] >= 2:
        for i in range(x.shape[1]):
            positions_ax.plot(x[:, i, 0], x[:, i, 1], color="0.6", lw=0.6, alpha=0.6)
        positions_ax.plot(
            x[0, :, 0], x[0, :, 1], "o", ms=5, mfc="white", mec="#0072B2", label="start (t = 0)"
        )
        positions_ax.plot(
            x[-1, :, 0], x[-1, :, 1], "o", ms=4, color="#D55E00", label=f"end (t = {t[-1]:.3g} s)"
        )
        positions_ax.set_xlabel("x  (m)")
        positions_ax.set_ylabel("y  (m)")
        positions_ax.set_aspect("equal", adjustable="datalim")
        positions_ax.set_title("Positions: start, end and paths (faint)")
    else:
        flat = x.reshape(x.shape[0], -1)
        for i in range(flat.shape[1]):
            positions_ax.plot(t, flat[:, i], lw=0.8)
        positions_ax.set_xlabel("t  (s)")
        positions_ax.set_ylabel("x  (m)")
        positions_ax.set_title("Positions over time")
    _legend(positions_ax, fontsize=8)
    positions_ax.grid(True, alpha=0.3)
    return positions_ax, energy_ax


# --------------------------------------------------------------------------- parameter sweeps


def _geometric(values: NDArray[np.float64]) -> bool:
    """True for positive values spaced by a constant ratio (a log axis shows them evenly)."""
    if values.size < 2 or np.any(values <= 0):
        return False
    steps = np.diff(np.log(values))
    if values.size == 2:
        return bool(values[1] / values[0] >= 10.0)
    return bool(np.all(steps > 0) and np.allclose(steps, steps[0], rtol=1e-6, atol=0.0))


def _cell_edges(values: NDArray[np.float64], log: bool) -> NDArray[np.float64]:
    """Edges of the cells centred on sorted ``values`` (geometric midpoints on a log axis)."""
    v = np.log(values) if log else values
    if v.size == 1:
        half = 0.5 if log else max(abs(float(v[0])) * 0.1, 0.5)
        edges = np.array([v[0] - half, v[0] + half])
    else:
        middle = 0.5 * (v[1:] + v[:-1])
        edges = np.concatenate([[2 * v[0] - middle[0]], middle, [2 * v[-1] - middle[-1]]])
    return np.exp(edges) if log else edges


def sweep_map(
    df: Any,
    x: str,
    y: str,
    value: str,
    ax: Axes | None = None,
) -> Axes:
    """A sweep's result over two of its parameters: one coloured cell per grid point.

    Parameters
    ----------
    df : pandas.DataFrame
        A table of :func:`dampstab.sweep.sweep` (or :func:`dampstab.sweep.read_results`).
    x, y : str
        Two parameter columns (``"springs.k"``, ``"drag.k"``); every other parameter
        must be fixed (select a slice first): one row per ``(x, y)``.
    value : str
        A numeric column (``"stable_step[symplectic_euler]"``, ``"regime_count[over-damped]"``,
        ``"dt"``), drawn on a colour scale -- logarithmic for positive values spanning more
        than a decade -- or a text column (``"limited_by"``, ``"recommended"``,
        ``"step_kind[rk4]"``), one colour per label. Missing and infinite values (a failed
        point, an unconditionally stable method) are left blank.
    ax : Axes, optional

    Returns
    -------
    Axes

    Raises
    ------
    InvalidParameterError
        For a column that is not in ``df``, or several rows at one ``(x, y)``.

    Notes
    -----
    An axis is logarithmic when its values are positive and geometrically spaced
    (``start:stop:count:log``); cells are centred on the values, with edges at the
    (geometric) midpoints.
    """
    from matplotlib import colors

    for name in (x, y, value):
        if name not in df.columns:
            raise InvalidParameterError(
                f"sweep_map: no column {name!r}; columns: {', '.join(map(str, df.columns))}"
            )
    if x == y:
        raise InvalidParameterError(f"sweep_map: x and y are the same column {x!r}")
    xs = np.asarray(df[x], dtype=float)
    ys = np.asarray(df[y], dtype=float)
    if not (np.all(np.isfinite(xs)) and np.all(np.isfinite(ys))):
        raise InvalidParameterError(f"sweep_map: {x!r} and {y!r} must be finite parameters")
    ux, ix = np.unique(xs, return_inverse=True)
    uy, iy = np.unique(ys, return_inverse=True)
    cell = iy * ux.size + ix
    if np.unique(cell).size != cell.size:
        raise InvalidParameterError(
            f"sweep_map: several rows at one ({x}, {y}): another parameter varies; "
            "select one value of it first (df[df['<path>'] == value])"
        )
    raw = df[value]
    numeric = raw.dtype.kind in "fiu"  # also pandas' nullable Int64
    grid = np.full((uy.size, ux.size), np.nan)
    labels: list[str] = []
    if numeric:
        data = np.array(raw.astype("float64").to_numpy(na_value=np.nan), dtype=float)
        data[~np.isfinite(data)] = np.nan
    else:
        present = [str(v) for v in raw if isinstance(v, str)]
        labels = sorted(set(present))
        code = {label: i for i, label in enumerate(labels)}
        data = np.array([code[v] if isinstance(v, str) else np.nan for v in raw], dtype=float)
    grid[iy, ix] = data
    masked = np.ma.masked_invalid(grid)
    log_x, log_y = _geometric(ux), _geometric(uy)
    ax = _new_axes(ax)
    kwargs: dict[str, Any] = {"shading": "flat"}
    if numeric:
        finite = grid[np.isfinite(grid)]
        if finite.size and finite.min() > 0 and finite.max() / finite.min() >= 10.0:
            kwargs["norm"] = colors.LogNorm(vmin=finite.min(), vmax=finite.max())
        kwargs["cmap"] = "viridis"
    else:
        base = matplotlib.colormaps["tab10" if len(labels) <= 10 else "tab20"]
        n_labels = max(len(labels), 1)
        kwargs["cmap"] = colors.ListedColormap([base(i % base.N) for i in range(n_labels)])
        kwargs["norm"] = colors.BoundaryNorm(np.arange(-0.5, n_labels), n_labels)
    mesh = ax.pcolormesh(_cell_edges(ux, log_x), _cell_edges(uy, log_y), masked, **kwargs)
    if log_x:
        ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    bar = ax.figure.colorbar(mesh, ax=ax)
    if not numeric:
        bar.set_ticks(range(len(labels)))
        bar.set_ticklabels(labels)
    bar.set_label(value)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    blank = int(np.count_nonzero(~np.isfinite(grid)))
    ax.set_title(value + (f"  ({blank} blank: missing or infinite)" if blank else ""), fontsize=10)
    return ax


__all__.append("sweep_map")
