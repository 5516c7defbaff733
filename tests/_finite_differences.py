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


def force_jacobians(
    force: Any, x: np.ndarray, v: np.ndarray, masses: np.ndarray, *, relative_step: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Dense ``(∂F/∂x, ∂F/∂v)`` of a particle force by central differences.

    The steps are ``relative_step · max(1, max|x|)`` and the same for ``v``: the truncation
    error is O(step²) and the rounding error O(eps·|F|/step), both ~1e-10 relative at 1e-6.
    """
    h_x = relative_step * max(1.0, float(np.max(np.abs(x))))
    h_v = relative_step * max(1.0, float(np.max(np.abs(v))))
    jx = central_difference(lambda y: force.evaluate(y, v, masses), x, h_x)
    jv = central_difference(lambda u: force.evaluate(x, u, masses), v, h_v)
    return jx, jv
