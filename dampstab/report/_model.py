"""The report's data model: systems, tables, figure entries, numbers and the tables of systems."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dampstab._format import format_number
from dampstab._validation import InvalidParameterError, as_finite_float
from dampstab.accuracy import analyze_step, max_stable_step, regime_label
from dampstab.regimes import Regime, classify, damping_ratio, eigenvalues, natural_frequency

# ``from dampstab import plots`` (matplotlib) is done inside the functions that draw, so
# that ``import dampstab.report`` (and the CLI that builds its parser) loads no matplotlib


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


def _first(value: Any) -> Any:
    """The scalar of a scalar analysis; the '+' (first) root of a per-root field."""
    arr = np.asarray(value)
    return arr.flat[0] if arr.ndim else arr[()]


def _regime_label(value: Any) -> str:
    """Label of a ``numerical_regime`` (a Regime code, or "step-ringing" for no real system)."""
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


def _seconds(cell: str) -> str:
    return {"inf": "∞ (unconditionally stable)", "0": "0 (never stable)"}.get(cell, f"{cell} s")


def systems_from_pairs(pairs: Iterable[tuple[str, float, float]]) -> tuple[System, ...]:
    """Systems from ``(name, a_x, a_v)`` triples (a convenience for the CLI and scripts)."""
    return tuple(System(n, a_x, a_v) for n, a_x, a_v in pairs)
