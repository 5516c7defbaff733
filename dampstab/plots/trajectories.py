"""Trajectories of the integrators on a 2×2 system against the exact solution, their errors,
and the bounds on their size.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError, as_finite_float
from dampstab.integrators import LinearOscillator, get
from dampstab.plots._style import (
    PALETTE,
    _family_style,
    _group_label,
    _label_ends,
    _last_finite,
    _legend,
    _new_axes,
    _new_figure,
    coinciding,
    group_by_family,
    method_style,
)
from dampstab.regimes import classify, eigenvalues, natural_frequency, propagator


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
