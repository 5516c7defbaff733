"""Generic baselines: what a user without dampstab's closed forms would write.

:func:`bisection_max_stable_step` finds the largest stable step of any
integrator by bisection on the spectral radius of its amplification matrix,
vectorized over the systems (one ``numpy.linalg.eigvals`` on the stacked
matrices per iteration). It assumes only what every generic tool assumes: the
stable steps of a system form an interval ``(0, h*]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["bisection_max_stable_step", "spectral_radius"]


def spectral_radius(
    method: str,
    h: NDArray[np.float64],
    a_x: NDArray[np.float64],
    a_v: NDArray[np.float64],
    **params: Any,
) -> NDArray[np.float64]:
    """``max |eig G(h)|`` of ``method`` for each system, shape (n,)."""
    from dampstab.integrators import amplification_matrix

    g = amplification_matrix(method, h, a_x, a_v, **params)
    with np.errstate(all="ignore"):
        bad = ~np.all(np.isfinite(g), axis=(-2, -1))
        g = np.where(bad[:, None, None], 0.0, g)
        rho = np.abs(np.linalg.eigvals(g)).max(axis=-1)
    return np.where(bad, np.inf, rho)


def bisection_max_stable_step(
    method: str,
    a_x: NDArray[np.float64],
    a_v: NDArray[np.float64],
    *,
    expansions: int = 48,
    bisections: int = 52,
    slack: float = 1e-12,
    **params: Any,
) -> NDArray[np.float64]:
    """Largest ``h`` with ``ρ(G(h)) ≤ 1 + slack``, by bracketing and bisection.

    Parameters
    ----------
    method : str
        A key of :data:`dampstab.integrators.METHODS`.
    a_x, a_v : ndarray, shape (n,)
        Well-posed, not free systems (``a_x ≤ 0``, ``a_v ≤ 0``, not both zero).
    expansions : int
        Doublings of ``h`` from ``2^-8 / s`` (``s = max(|a_v|, √|a_x|)``, the
        system's rate) before a system is declared unconditionally stable (inf).
    bisections : int
        Halvings of the bracket (52: to the last bit of the bracket's start).
    slack : float
        Tolerance on ``ρ ≤ 1`` (round-off of the eigenvalues at ``ρ = 1``).

    Returns
    -------
    ndarray, shape (n,)
        The step, ``inf`` where no unstable step was found.
    """
    a_x = np.asarray(a_x, dtype=float)
    a_v = np.asarray(a_v, dtype=float)
    rate = np.maximum(np.abs(a_v), np.sqrt(np.abs(a_x)))
    lo = np.zeros_like(rate)
    hi = np.ldexp(1.0, -8) / rate
    bracketed = np.zeros(rate.shape, dtype=bool)
    # grow h until it is unstable (vectorized over the systems still unbracketed)
    for _ in range(expansions):
        open_ = ~bracketed
        if not open_.any():
            break
        idx = np.flatnonzero(open_)
        stable = spectral_radius(method, hi[idx], a_x[idx], a_v[idx], **params) <= 1.0 + slack
        lo[idx[stable]] = hi[idx[stable]]
        hi[idx[stable]] *= 2.0
        bracketed[idx[~stable]] = True
    idx = np.flatnonzero(bracketed)
    a, b = lo[idx], hi[idx]
    for _ in range(bisections):
        mid = 0.5 * (a + b)
        stable = spectral_radius(method, mid, a_x[idx], a_v[idx], **params) <= 1.0 + slack
        a = np.where(stable, mid, a)
        b = np.where(stable, b, mid)
    out = np.full(rate.shape, np.inf)
    out[idx] = a
    return out
