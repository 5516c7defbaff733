"""dampstab: stability analysis of damped oscillators and particle simulations.

Everything reduces to the linearized 2×2 system ``x'' = a_x x + a_v v`` with
matrix ``[[0, 1], [a_x, a_v]]``. The public API is re-exported here and loaded
lazily: ``import dampstab`` imports only numpy and the small numeric core, never
sympy or matplotlib.

>>> import dampstab
>>> dampstab.classify(-4.0, -4.0).label
'critically-damped'
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> submodule that defines it (relative to the package)
_EXPORTS: dict[str, str] = {
    # numeric core
    "Regime": "regimes",
    "classify": "regimes",
    "eigenvalues": "regimes",
    "spectrum": "regimes",
    "Spectrum": "regimes",
    "discriminant": "regimes",
    "damping_ratio": "regimes",
    "natural_frequency": "regimes",
    "propagator": "regimes",
    "from_mkc": "regimes",
    "to_statespace": "regimes",
    "from_statespace": "regimes",
    "DEFAULT_CRITICAL_RTOL": "regimes",
    "get_num_threads": "_kernels",
    "set_num_threads": "_kernels",
    # errors
    "DampstabError": "_validation",
    "InvalidParameterError": "_validation",
    "SceneError": "_validation",
    "UnknownMethodError": "_validation",
    # integrators and their analysis
    "amplification_matrix": "integrators",
    "METHODS": "integrators",
    "NewtonConvergenceError": "integrators",
    "analyze_step": "accuracy",
    "StepAnalysis": "accuracy",
    "max_stable_step": "accuracy",
    "STEP_RINGING": "accuracy",
    # particles
    "Scene": "particles",
    "load_scene": "particles",
    "simulate": "particles",
    "SimulationDiverged": "particles",
    "Trajectory": "particles",
    "SceneAnalysis": "particles",
    # speed for accuracy
    "tradeoff": "workprecision",
    "TradeoffResult": "workprecision",
    "Candidate": "workprecision",
    "LinearSystem": "workprecision",
    # parameter sweeps (the optional sweep extra: dask, pandas)
    "sweep": "sweep",
}

_SUBMODULES = {
    "regimes",
    "symbolic",
    "integrators",
    "accuracy",
    "particles",
    "sph",
    "workprecision",
    "plots",
    "report",
    "cli",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        value = getattr(module, name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'dampstab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS) | _SUBMODULES)
