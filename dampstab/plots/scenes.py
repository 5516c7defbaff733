"""Figures of scenes: the mode spectrum, stable steps, simulated runs and parameter sweeps."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, as_finite_array
from dampstab.plots._style import (
    _AXIS_LIMIT,
    _legend,
    _new_axes,
    method_style,
    regime_color,
)
from dampstab.regimes import Regime, classify, damping_ratio, natural_frequency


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
