"""Figures of the continuous systems: the regime map, eigenvalue loci, free responses and
decay rates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array, as_finite_float
from dampstab.plots._style import (
    _AV_LABEL,
    _AX_LABEL,
    _AXIS_LIMIT,
    PALETTE,
    _legend,
    _new_axes,
    _place_labels,
    _symlog_ticks,
    regime_color,
)
from dampstab.regimes import Regime, classify, eigenvalues, propagator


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
