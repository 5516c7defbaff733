"""Smoothed particle hydrodynamics: kernels, summation, mass fitting and the SPH force.

- :mod:`~dampstab.sph.kernels`: the kernel registry :data:`KERNELS` and :func:`kernel`
  (``h`` is the smoothing length, support radius ``2h`` for every kernel);
- :mod:`~dampstab.sph.neighbours`: k-d tree pair search :func:`neighbour_pairs`;
- :mod:`~dampstab.sph.interpolation`: :func:`density`, :func:`interpolate`, :func:`gradient`;
- :mod:`~dampstab.sph.fitting`: :func:`fit_masses` (initial conditions from a density profile);
- :mod:`~dampstab.sph.force`: :class:`SPHForce`, the ``type = "sph"`` scene force;
- :mod:`~dampstab.sph.cfl`: :func:`cfl_comparison`, the scene's (whole-system) stable step
  versus ``dt ≤ C h/c``.

The force and the CFL comparison import the particle package; they are loaded
on first use so that kernels and summation stay light.
"""

from __future__ import annotations

import importlib
from typing import Any

from .interpolation import GRADIENT_FORMS, density, gradient, interpolate
from .kernels import KERNELS, SUPPORT_FACTOR, CubicSpline, Kernel, Poly6, Spiky, WendlandC2, kernel
from .neighbours import NeighbourPairs, neighbour_pairs

__all__ = [
    "KERNELS",
    "SUPPORT_FACTOR",
    "GRADIENT_FORMS",
    "Kernel",
    "CubicSpline",
    "WendlandC2",
    "Poly6",
    "Spiky",
    "kernel",
    "NeighbourPairs",
    "neighbour_pairs",
    "density",
    "interpolate",
    "gradient",
    "MassFit",
    "fit_masses",
    "SPHForce",
    "CFLComparison",
    "cfl_comparison",
]

_LAZY = {
    "MassFit": "fitting",
    "fit_masses": "fitting",
    "SPHForce": "force",
    "CFLComparison": "cfl",
    "cfl_comparison": "cfl",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dampstab.sph' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
