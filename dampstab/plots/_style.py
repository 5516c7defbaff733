"""The figures' shared style: the palette, method families and line styles, direct labelling
of curve ends, coinciding-curve detection, figure creation and the axis-limit helpers.

Without a display (no ``DISPLAY``/``WAYLAND_DISPLAY`` on Linux, and no ``MPLBACKEND`` set)
the non-interactive Agg backend is selected on import.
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
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError
from dampstab.integrators import METHODS
from dampstab.regimes import Regime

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
    implicit = bool(getattr(METHODS.get(name), "implicit", False))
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


def _family_style(name: str, index: int) -> dict[str, Any]:
    """The palette colour of ``name`` with the ``index``-th line style of its family panel."""
    return {
        "color": method_style(name)["color"],
        "linestyle": _FAMILY_LINESTYLES[index % len(_FAMILY_LINESTYLES)],
    }


def _has(candidate: Any, key: str) -> bool:
    if isinstance(candidate, Mapping):
        return key in candidate
    return hasattr(candidate, key)
