"""Figures of dampstab: the only package that imports matplotlib.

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

The functions live in submodules by topic -- :mod:`~dampstab.plots._style` (palette,
families, labels, axis limits), :mod:`~dampstab.plots.systems`,
:mod:`~dampstab.plots.methods`, :mod:`~dampstab.plots.trajectories` and
:mod:`~dampstab.plots.scenes` -- and are all importable from here.
"""

from __future__ import annotations

from dampstab.plots._style import _AXIS_LIMIT as _AXIS_LIMIT
from dampstab.plots._style import (
    ACCURACY_QUANTITIES,
    COINCIDE_RTOL,
    FAMILIES,
    PALETTE,
    coinciding,
    figure_bytes,
    group_by_family,
    method_family,
    method_style,
    new_figure,
    regime_color,
)
from dampstab.plots.methods import _slowest_decay_rate as _slowest_decay_rate
from dampstab.plots.methods import (
    accuracy_by_family,
    accuracy_curve,
    accuracy_figure,
    stability_regions,
    work_precision,
    work_precision_by_family,
)
from dampstab.plots.scenes import (
    mode_spectrum,
    stable_steps,
    sweep_map,
    trajectory,
)
from dampstab.plots.systems import (
    decay_rate,
    eigenvalue_loci,
    free_responses,
    regime_map,
)
from dampstab.plots.trajectories import (
    MAX_TRAJECTORY_STEPS,
    MAX_TRAJECTORY_TIME,
    default_trajectory_end,
    trajectories,
    trajectories_by_family,
    trajectory_errors,
    trajectory_steps,
)
from dampstab.plots.trajectories import TRAJECTORY_OVERSAMPLING as TRAJECTORY_OVERSAMPLING
from dampstab.plots.trajectories import _exact_position as _exact_position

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
    "sweep_map",
]
