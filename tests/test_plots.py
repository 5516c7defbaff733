"""Tests of dampstab.plots: each figure draws the library's numbers, checked against
closed forms from the literature (not against the code that drew them)."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import PathCollection
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from dampstab import plots
from dampstab._validation import InvalidParameterError
from dampstab.regimes import Regime, classify

PLOTS = Path(plots.__file__).parent  # the dampstab.plots package
PACKAGE = PLOTS.parent


@pytest.fixture
def ax():
    fig = plots.new_figure()
    return fig.add_subplot()


def _lines_by_label(ax: Axes) -> dict[str, matplotlib.lines.Line2D]:
    return {line.get_label(): line for line in ax.get_lines()}


def _assert_readable(ax: Axes) -> None:
    assert ax.get_title()
    assert ax.get_xlabel() and ax.get_ylabel()
    assert "(" in ax.get_xlabel() and "(" in ax.get_ylabel(), "axis labels carry units"


# --------------------------------------------------------------------------- module rules


def test_only_plots_imports_matplotlib():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if PLOTS in path.parents:
            continue
        text = path.read_text(encoding="utf-8")
        if re.search(r"^\s*(import|from)\s+matplotlib", text, flags=re.MULTILINE):
            offenders.append(str(path.relative_to(PACKAGE)))
    assert offenders == []


def test_report_import_does_not_load_matplotlib():
    code = "import sys, dampstab.report, dampstab.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_agg_backend_without_display():
    env = {
        k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")
    }
    code = "import matplotlib, dampstab.plots; print(matplotlib.get_backend().lower())"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.strip() == "agg"


def test_palette_covers_every_regime_and_method():
    from dampstab.integrators import METHODS

    assert set(plots.PALETTE["regime"]) == set(Regime)
    assert len(set(plots.PALETTE["regime"].values())) == len(Regime)
    for name, cls in METHODS.items():
        style = plots.method_style(name)
        assert matplotlib.colors.is_color_like(style["color"])
        assert style["linestyle"] == ("--" if cls.implicit else "-")


def test_figure_bytes_png_and_svg_are_reproducible():
    def render(fmt):
        fig = plots.new_figure((4, 3))
        plots.regime_map([-1.0], [-1.0], ax=fig.add_subplot())
        return plots.figure_bytes(fig, fmt, dpi=40)

    png = render("png")
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    assert render("png") == png  # the committed report diffs cleanly
    svg = render("svg")
    assert b"<svg" in svg[:1000]
    assert render("svg") == svg
    with pytest.raises(InvalidParameterError, match="fmt"):
        plots.figure_bytes(plots.new_figure(), "jpg")


def test_new_axes_when_ax_is_none():
    import matplotlib.pyplot as plt

    try:
        ax = plots.regime_map()
        assert isinstance(ax, Axes)
        assert ax.figure.get_layout_engine() is not None  # constrained layout
        fig = plots.accuracy_figure(["forward_euler"], (0.0,), omega_h=np.geomspace(0.1, 10, 20))
        assert isinstance(fig, Figure)
    finally:
        plt.close("all")


# --------------------------------------------------------------------------- regime map


def test_regime_map_marks_systems_in_their_regime_colour(ax):
    a_x = np.array([-4.0, -4.0, -4.0, -4.0, 0.0, 4.0])
    a_v = np.array([0.0, -0.8, -4.0, -10.0, 0.0, -1.0])
    out = plots.regime_map(a_x, a_v, labels=list("abcdef"), ax=ax)
    assert out is ax
    _assert_readable(ax)
    (scatter,) = [c for c in ax.collections if isinstance(c, PathCollection)]
    np.testing.assert_array_equal(scatter.get_offsets(), np.column_stack([a_x, a_v]))
    expected = [plots.PALETTE["regime"][Regime(r)] for r in classify(a_x, a_v)]
    assert [to_hex(c).lower() for c in scatter.get_facecolors()] == [e.lower() for e in expected]
    assert {t.get_text() for t in ax.texts} >= set("abcdef")
    # the critical curve is the parabola a_v^2 + 4 a_x = 0
    crit = [
        ln
        for ln in ax.get_lines()
        if to_hex(ln.get_color()) == plots.PALETTE["regime"][Regime.CRITICAL].lower()
    ]
    x, y = crit[0].get_data()
    np.testing.assert_allclose(np.asarray(y) ** 2 + 4 * np.asarray(x), 0.0, atol=1e-12)
    # the view shows every system
    assert ax.get_xlim()[0] < a_x.min() and ax.get_xlim()[1] > a_x.max()
    assert ax.get_ylim()[0] < a_v.min() and ax.get_ylim()[1] > a_v.max()


def test_regime_map_rejects_bad_input(ax):
    with pytest.raises(InvalidParameterError, match="a_x"):
        plots.regime_map([np.nan], [1.0], ax=ax)
    with pytest.raises(InvalidParameterError, match="same length"):
        plots.regime_map([1.0, 2.0], [1.0], ax=ax)


@pytest.mark.parametrize("symlog", [False, True])
def test_regime_map_shows_ill_posed_systems(ax, symlog):
    a_x = np.array([-1e4, -1.0, 50.0, 3e3])
    a_v = np.array([-10.0, -0.1, -1.0, 20.0])
    plots.regime_map(a_x, a_v, symlog=symlog, ax=ax)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert np.all((x0 < a_x) & (a_x < x1)) and np.all((y0 < a_v) & (a_v < y1))


def test_mode_spectrum_zeta_against_omega_with_counts(ax):
    omega = np.geomspace(1.0, 1e4, 25)
    a_x = np.append(-(omega**2), 0.0)  # one free mode: counted, not drawn
    a_v = np.append(-0.026 * omega * omega, 0.0)  # ζ = 0.013 ω: both damped regimes
    plots.mode_spectrum(a_x, a_v, ax=ax)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "symlog"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    under = int(np.sum(0.013 * omega < 1.0))
    assert f"under-damped: {under}" in labels
    assert f"over-damped: {25 - under}" in labels
    assert any(lab.startswith("free: 1") for lab in labels)
    points = np.concatenate([c.get_offsets() for c in ax.collections if len(c.get_offsets())])
    np.testing.assert_allclose(np.sort(points[:, 0]), omega, rtol=1e-12)
    np.testing.assert_allclose(np.sort(points[:, 1]), 0.013 * omega, rtol=1e-12)


# --------------------------------------------------------------------------- eigenvalues


def test_eigenvalue_loci_follow_the_closed_form(ax):
    w = 3.0
    plots.eigenvalue_loci(w, zeta_max=2.0, n_gains=101, ax=ax)
    _assert_readable(ax)
    reg = plots.PALETTE["regime"]
    under = [
        ln for ln in ax.get_lines() if to_hex(ln.get_color()) == reg[Regime.UNDERDAMPED].lower()
    ]
    over = [ln for ln in ax.get_lines() if to_hex(ln.get_color()) == reg[Regime.OVERDAMPED].lower()]
    # under-damped roots lie on |λ| = ω_n; over-damped ones are real with product ω_n²
    for ln in under:
        x, y = (np.asarray(a) for a in ln.get_data())
        if x.size:
            np.testing.assert_allclose(np.hypot(x, y), w, rtol=1e-12)
    xs = [np.asarray(ln.get_xdata()) for ln in over if len(ln.get_xdata()) > 1]
    assert len(xs) == 2
    np.testing.assert_allclose(np.sort(xs[0] * xs[1]), np.full(xs[0].size, w * w), rtol=1e-9)
    # the critical point is marked at -ω_n
    star = [ln for ln in ax.get_lines() if ln.get_marker() == "*"]
    assert star and star[0].get_xdata()[0] == -w and star[0].get_ydata()[0] == 0.0
    with pytest.raises(InvalidParameterError):
        plots.eigenvalue_loci(-1.0, ax=ax)


# --------------------------------------------------------------------------- free responses


def _textbook_response(w: float, z: float, t: np.ndarray) -> np.ndarray:
    """x(t) from x0 = 1, v0 = 0 (e.g. Rao, Mechanical Vibrations, §2.6)."""
    if z < 1:
        wd = w * math.sqrt(1 - z * z)
        return np.exp(-z * w * t) * (np.cos(wd * t) + z * w / wd * np.sin(wd * t))
    if z == 1:
        return (1 + w * t) * np.exp(-w * t)
    r = math.sqrt(z * z - 1)
    s1, s2 = w * (-z + r), w * (-z - r)
    return (s2 * np.exp(s1 * t) - s1 * np.exp(s2 * t)) / (s2 - s1)


@pytest.mark.parametrize("log", [False, True])
def test_free_responses_match_textbook_forms(ax, log):
    w, zetas = 2.0, (0.25, 1.0, 4.0)
    plots.free_responses(w, zetas, log=log, ax=ax)
    _assert_readable(ax)
    lines = _lines_by_label(ax)
    for z in zetas:
        label = next(lab for lab in lines if lab.startswith(f"ζ = {z:g} "))
        assert classify(-w * w, -2 * z * w).label in label
        t, x = (np.asarray(a) for a in lines[label].get_data())
        expected = _textbook_response(w, z, t)
        np.testing.assert_allclose(x, np.abs(expected) if log else expected, rtol=1e-10, atol=1e-13)


def test_decay_rate_peaks_at_critical(ax):
    plots.decay_rate(4.0, ax=ax)
    _assert_readable(ax)
    for ln in ax.get_lines():
        z, rate = (np.asarray(a) for a in ln.get_data())
        if z.size < 10:
            continue
        expected = np.where(z <= 1, z, z - np.sqrt(np.maximum(z * z - 1, 0)))
        np.testing.assert_allclose(rate, expected, rtol=1e-9, atol=1e-12)
        assert rate.max() <= 1.0 + 1e-12


# --------------------------------------------------------------------------- accuracy


def _curve(ax: Axes, label: str) -> tuple[np.ndarray, np.ndarray]:
    """The full (stable and unstable parts) curve of a method."""
    lines = [ln for ln in ax.get_lines()]
    i = [ln.get_label() for ln in lines].index(label)
    x = np.asarray(lines[i].get_xdata())
    y = np.where(np.isnan(lines[i].get_ydata()), lines[i + 1].get_ydata(), lines[i].get_ydata())
    return x, np.asarray(y, dtype=float)


def test_accuracy_spectral_radius_closed_forms(ax):
    wh = np.geomspace(1e-2, 1.9, 50)
    plots.accuracy_curve(
        ["forward_euler", "central_difference"], "spectral_radius", zeta=0.0, omega_h=wh, ax=ax
    )
    _assert_readable(ax)
    x, rho = _curve(ax, "forward_euler")
    np.testing.assert_allclose(rho, np.sqrt(1 + wh**2), rtol=1e-12)  # |1 ± iωh|
    x, rho = _curve(ax, "central_difference")
    np.testing.assert_allclose(rho, 1.0, rtol=1e-12)  # |g| = 1 for ωh < 2
    # forward Euler is never stable undamped: its stable (solid) part is empty
    solid = _lines_by_label(ax)["forward_euler"]
    assert np.all(np.isnan(solid.get_ydata()))


def test_accuracy_period_error_of_trapezoidal(ax):
    wh = np.geomspace(1e-2, 10.0, 40)
    plots.accuracy_curve(["trapezoidal"], "period_error", zeta=0.0, omega_h=wh, ax=ax)
    _, err = _curve(ax, "trapezoidal")
    # trapezoidal rule: ω̄h = 2 arctan(ωh/2) (Hughes, The Finite Element Method, §9.3)
    np.testing.assert_allclose(err, wh / (2 * np.arctan(wh / 2)) - 1, rtol=1e-9, atol=1e-13)


def test_accuracy_curve_rejects_unknown_quantity(ax):
    with pytest.raises(InvalidParameterError, match="quantity"):
        plots.accuracy_curve(["rk4"], "speed", ax=ax)


def test_accuracy_figure_has_a_column_per_zeta():
    fig = plots.new_figure((10, 10))
    out = plots.accuracy_figure(
        ["rk4", "trapezoidal"], (0.0, 0.1), omega_h=np.geomspace(0.1, 10, 30), fig=fig
    )
    assert out is fig
    assert len(fig.axes) == 6
    assert fig.legends, "one shared legend"
    for ax in fig.axes:
        assert ax.get_title() and ax.get_ylabel()


# --------------------------------------------------------------------------- stability regions


def test_stability_regions_boundaries(ax):
    zeta = np.concatenate([[0.0], np.geomspace(1e-3, 0.9, 30)])
    plots.stability_regions(
        ["central_difference", "forward_euler", "trapezoidal"], zeta=zeta, ax=ax
    )
    _assert_readable(ax)
    lines = _lines_by_label(ax)
    cd = next(ln for lab, ln in lines.items() if lab.startswith("central_difference"))
    assert "(2 at ζ = 0)" in cd.get_label()  # ω h < 2 undamped
    assert ax.get_legend() is None  # labelled directly
    assert any(t.get_text() == cd.get_label() for t in ax.texts)
    fe = next(ln for lab, ln in lines.items() if lab.startswith("forward_euler"))
    x, z = (np.asarray(a, dtype=float) for a in fe.get_data())
    shown = (z > 0.01) & np.isfinite(x)
    np.testing.assert_allclose(x[shown], 2 * z[shown], rtol=1e-6)  # |1 + hλ| ≤ 1 ⇔ ωh ≤ 2ζ
    assert not any(lab.startswith("trapezoidal") for lab in lines)  # no curve, no entry
    assert any(
        "unconditionally stable" in t.get_text() and "trapezoidal" in t.get_text() for t in ax.texts
    )


# --------------------------------------------------------------------------- trajectories


def test_trajectories_match_amplification_powers(ax):
    from dampstab.integrators import amplification_matrix

    a_x, a_v, h = -4.0, -0.8, 0.25
    plots.trajectories(["symplectic_euler", "trapezoidal"], h, a_x, a_v, ax=ax)
    _assert_readable(ax)
    lines = _lines_by_label(ax)
    t, x = (np.asarray(a) for a in lines["exact"].get_data())
    np.testing.assert_allclose(x, _textbook_response(2.0, 0.2, t), rtol=1e-9, atol=1e-12)
    for name in ("symplectic_euler", "trapezoidal"):
        tn, xn = (np.asarray(a) for a in lines[name].get_data())
        G = amplification_matrix(name, h, a_x, a_v)
        state = np.array([1.0, 0.0])
        for n in range(len(tn)):
            assert xn[n] == pytest.approx(state[0], rel=1e-10, abs=1e-12)
            state = G @ state
    np.testing.assert_allclose(np.diff(tn), h)


def test_trajectory_errors_is_log_scaled(ax):
    plots.trajectory_errors(["forward_euler", "rk4"], 0.1, -1.0, -0.1, ax=ax)
    _assert_readable(ax)
    assert ax.get_yscale() == "log"
    with pytest.raises(InvalidParameterError, match="h"):
        plots.trajectory_errors(["rk4"], 0.0, -1.0, -0.1, ax=ax)


# --------------------------------------------------------------------------- scenes, work-precision


def test_stable_steps_bars_sorted_on_a_linear_axis(ax):
    steps = {
        "forward_euler": 0.0,
        "symplectic_euler": 0.01,
        "trapezoidal": math.inf,
        "rk4": None,
        "central_difference": 0.03,
    }
    kinds = dict.fromkeys(steps, "exact") | {"central_difference": "lower bound"}
    plots.stable_steps(steps, limited_by="springs", dt=0.005, kinds=kinds, ax=ax)
    assert "springs" in ax.get_title()
    assert ax.get_xlabel() == "largest stable step  (s)"
    assert ax.get_xscale() == "linear" and ax.get_xlim()[0] == 0.0
    texts = [t.get_text() for t in ax.texts]
    assert texts.count("unconditionally stable (exact)") == 2
    assert "never stable (exact)" in texts
    assert "0.03 s (lower bound)" in texts and "0.01 s (exact)" in texts
    order = [t.get_text() for t in ax.get_yticklabels()]
    assert order == [
        "trapezoidal",
        "rk4",
        "central_difference",
        "symplectic_euler",
        "forward_euler",
    ]


def test_method_families_from_metadata():
    from dampstab.integrators import METHODS

    families = {m: plots.method_family(m) for m in METHODS}
    assert set(families.values()) == set(plots.FAMILIES)
    assert families["symplectic_euler"] == families["central_difference"] == families["verlet"]
    assert families["hht"] == families["generalized_alpha"] == families["trapezoidal"]
    assert families["backward_euler"] == families["bdf2"] == "implicit"
    assert families["rk4"] == families["forward_euler"] == "explicit"


def test_coinciding_curves_are_merged():
    a = np.array([1.0, 2.0, np.inf])
    groups = plots.coinciding({"x": a, "y": a * (1 + 1e-12), "z": a * (1 + 1e-6)})
    assert groups == [["x", "y"], ["z"]]
    fig = plots.new_figure((12, 6))
    # the same method twice: its curves coincide, drawn once with an "a = b" label
    plots.trajectories_by_family(["rk4", "heun", "midpoint"], 0.1, -4.0, -0.4, fig=fig)
    labels = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "heun = midpoint" in labels  # two-stage RK methods agree on a linear system
    assert "rk4" in labels


def test_accuracy_by_family_columns_and_labels():
    fig = plots.new_figure((12, 9))
    plots.accuracy_by_family(["rk4", "symplectic_euler", "hht", "bdf2"], 0.1, fig=fig)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == list(plots.FAMILIES)
    assert all(ax.get_legend() is None for ax in fig.axes)
    assert {"rk4", "symplectic_euler", "hht", "bdf2"} <= {
        t.get_text() for ax in fig.axes for t in ax.texts
    }


def test_trajectory_of_a_simulated_run():
    from dampstab.particles import chain, grid, simulate

    traj = simulate(
        grid(3, 3, k=10.0, mass=0.1, dimension=2, pinned="top-row"), "symplectic_euler", 0.01, 0.2
    )
    positions, energy = plots.trajectory(traj)
    assert energy.get_xlabel() == "t  (s)" and "(J)" in energy.get_ylabel()
    total = _lines_by_label(energy)["total"]
    np.testing.assert_allclose(total.get_ydata(), traj.kinetic_energy + traj.potential_energy)
    assert "start" in _lines_by_label(positions)["start (t = 0)"].get_label()
    fig = plots.new_figure()
    one = fig.add_subplot()
    assert plots.trajectory(traj, ax=one) is one  # one Axes: the energy only
    line = simulate(chain(4, k=1.0), "rk4", 0.1, 0.5)
    fig = plots.new_figure()
    pair = plots.trajectory(line, ax=fig.subplots(1, 2))
    assert pair[0].get_xlabel() == "t  (s)"  # a 1-D scene: positions over time


def test_all_lists_the_public_functions():
    for name in (
        "trajectory",
        "stable_steps",
        "mode_spectrum",
        "work_precision_by_family",
        "accuracy_by_family",
        "trajectories_by_family",
        "method_family",
    ):
        assert name in plots.__all__
    assert all(hasattr(plots, name) for name in plots.__all__)


@dataclass(frozen=True)
class _Candidate:
    method: str
    dt: float
    measured_error: float
    seconds_per_simulated_second: float


def test_work_precision_accepts_mappings_and_objects(ax):
    cands = [
        {"method": "rk4", "dt": 0.1, "measured_error": 1e-4, "seconds_per_simulated_second": 1e-3},
        {"method": "rk4", "dt": 0.01, "measured_error": 1e-8, "seconds_per_simulated_second": 1e-2},
        _Candidate("trapezoidal", 0.01, 1e-5, 5e-3),
        _Candidate("trapezoidal", 0.1, 1e-3, 5e-4),
        _Candidate("forward_euler", 0.1, math.inf, 1e-4),  # unstable: left out
    ]
    plots.work_precision(cands, tol=1e-6, recommended=cands[1], ax=ax)
    _assert_readable(ax)
    lines = _lines_by_label(ax)
    assert "forward_euler" not in lines
    np.testing.assert_array_equal(
        lines["trapezoidal"].get_xdata(), [5e-4, 5e-3]
    )  # by decreasing dt
    assert any(lab.startswith("tolerance") for lab in lines)
    assert any(lab.startswith("recommended: rk4") for lab in lines)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"


# --------------------------------------------------------------------------- extremes


EXTREME_CASES = {
    "regime map at 1e300": lambda ax: plots.regime_map(
        [-1e300, -1e299], [-1e150, -1e149], labels=["a", "b"], ax=ax
    ),
    "regime map at 1e-300": lambda ax: plots.regime_map([-1e-300], [-1e-150], ax=ax),
    "a_v beyond the parabola's range": lambda ax: plots.regime_map([-1.0], [-1e200], ax=ax),
    "modes over 300 decades": lambda ax: plots.mode_spectrum(
        [-1e300, -1.0], [-1e150, -1e-3], ax=ax
    ),
    "modes all zero": lambda ax: plots.mode_spectrum([0.0, 0.0], [0.0, 0.0], ax=ax),
    "loci at ω_n = 1e150": lambda ax: plots.eigenvalue_loci(1e150, n_gains=51, ax=ax),
    "loci at ω_n = 1e-150": lambda ax: plots.eigenvalue_loci(1e-150, n_gains=51, ax=ax),
    "responses at ζ = 1e12": lambda ax: plots.free_responses(1.0, (0.0, 1e12), log=True, ax=ax),
    "accuracy at ζ = 1e12": lambda ax: plots.accuracy_curve(
        ["rk4", "trapezoidal", "bdf2", "hht"], "period_error", zeta=1e12, omega_h=[1e-3, 1.0], ax=ax
    ),
    "accuracy at ωh = 1e12": lambda ax: plots.accuracy_curve(
        ["rk4", "hht"], "spectral_radius", omega_h=[1e-12, 1e12], ax=ax
    ),
    "stiff trajectories": lambda ax: plots.trajectories(
        ["backward_euler", "forward_euler"], 0.1, -1e8, -1e4, ax=ax
    ),
    "free-system errors": lambda ax: plots.trajectory_errors(["rk4"], 0.1, 0.0, 0.0, ax=ax),
    "no candidates": lambda ax: plots.work_precision([], ax=ax),
    "only unconditionally stable": lambda ax: plots.stable_steps({"rk4": math.inf}, ax=ax),
}


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("case", list(EXTREME_CASES))
def test_extreme_inputs_draw_without_warnings(case):
    fig = plots.new_figure((4, 3))
    EXTREME_CASES[case](fig.add_subplot())
    assert plots.figure_bytes(fig, "png", dpi=20).startswith(b"\x89PNG")
