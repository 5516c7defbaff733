"""The central-difference reference that every Jacobian and gradient test uses."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def central_difference(func: Callable[[np.ndarray], Any], x: np.ndarray, h: float) -> np.ndarray:
    """Dense ``∂func/∂x`` at ``x``, one column per entry of ``x``.

    ``(func(x + h e_j) − func(x − h e_j)) / 2h`` for each unit vector ``e_j`` (in the shape of
    ``x``); the result has shape ``(func(x).size, x.size)``, so a scalar ``func`` gives its
    gradient as a single row.
    """
    x = np.asarray(x, dtype=float)
    columns = []
    for col in range(x.size):
        step = np.zeros(x.size)
        step[col] = h
        step = step.reshape(x.shape)
        columns.append(np.ravel(func(x + step) - func(x - step)) / (2 * h))
    return np.column_stack(columns)
