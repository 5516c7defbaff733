"""Optional compiled loops (numba) for the two hot passes of :class:`dampstab.sph.SPHForce`.

The numpy path of the force makes some forty passes over the pair arrays per
step (gathers, the kernel's two branches, the filter, the scatter); at a few
thousand pairs each pass costs more in call overhead than in arithmetic. The
loops here do the same arithmetic in one pass over the candidate pairs (the
geometry: filter, kernel, densities) and one over the pairs (the force). They
are used only when numba is importable (and not disabled with
``DAMPSTAB_DISABLE_NUMBA=1``, as for :mod:`dampstab._kernels`) and the problem is
large enough to amortize the call (:data:`MIN_PARTICLES` particles); numba
itself is imported on the first such call, never by ``import dampstab``.

Guarantee: the results are **bit-for-bit identical** to the numpy path for the
cubic spline (the kernel of every scene and benchmark in this repository), and
agree to round-off (a few ulps) for the other kernels, whose numpy shapes use
``t**n`` (``pow``) where the loops multiply. That holds because

* the operations are the numpy path's, in the same order, with no ``fastmath``
  (so LLVM neither contracts ``a*b + c`` into an FMA nor reassociates);
* every sum over pairs accumulates in the numpy path's order: a ``bincount``
  adds its weights sequentially in pair order, so the densities get the
  ``first`` contributions and then, separately, the ``second`` ones, and each
  force component gets all ``+x_ij`` terms in pair order and then all
  ``-x_ij`` terms;
* the scalar factors (``σ/H^d``, ``σ/H^{d+2}``, ``W(0)``) are computed once, by
  the caller, exactly as the numpy path computes them.

``tests/test_sph.py`` holds the two paths against each other.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._kernels import _numba_importable, _numba_module, _numba_wanted

__all__ = ["AVAILABLE", "MIN_PARTICLES", "KERNEL_IDS", "geometry", "pair_forces", "wanted"]

#: Below this many SPH particles the numpy path is about as fast (some 2000 pairs
#: in 2-D), and small problems (tests, the quick benchmark) never trigger a JIT
#: compilation. The choice depends on the particle count alone -- not on the Verlet
#: list's candidate count, which depends on the force's history -- so that a force
#: with a history takes the same path, and returns the same bits, as a fresh one.
MIN_PARTICLES: int = 256

#: kernel name -> the id the loops branch on
KERNEL_IDS: dict[str, int] = {"cubic_spline": 0, "wendland_c2": 1, "poly6": 2, "spiky": 3}

#: True when the loops can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()

def wanted(n_particles: int, kernel_name: str) -> bool:
    """Whether the loops should take the pair passes of ``n_particles`` SPH particles."""
    if not AVAILABLE or n_particles < MIN_PARTICLES or kernel_name not in KERNEL_IDS:
        return False
    return _numba_importable("dampstab.sph._pair_loops_numba")


def _loops() -> Any:
    """The jitted loops (:mod:`dampstab.sph._pair_loops_numba`), imported on the first call."""
    return _numba_module("dampstab.sph._pair_loops_numba")


def geometry(
    xs: NDArray[np.float64],
    ms: NDArray[np.float64],
    candidate_first: NDArray[np.intp],
    candidate_second: NDArray[np.intp],
    support: float,
    kernel_name: str,
    value_scale: float,
    gradient_scale: float,
    self_value: float,
) -> tuple[NDArray[Any], ...]:
    """The pairs inside the support and their geometry, in one pass (see ``SPHForce._geometry``).

    Parameters
    ----------
    xs : ndarray, shape (k, d)
        Positions of the SPH particles.
    ms : ndarray, shape (k,)
        Their masses.
    candidate_first, candidate_second : ndarray of intp, shape (c,)
        Candidate pairs (a superset of those closer than ``support``), in order.
    support : float
        The support radius ``H``.
    kernel_name : str
        A key of :data:`KERNEL_IDS`.
    value_scale, gradient_scale, self_value : float
        ``σ/H^d``, ``σ/H^{d+2}`` (both normal numbers) and ``W(0)``.

    Returns
    -------
    first, second : ndarray of intp, shape (p,)
        The candidates with ``r² < H²``, in candidate order.
    displacement : ndarray, shape (d, p)
        ``x_first - x_second``.
    distance, value, over_r, mass_product : ndarray, shape (p,)
        ``r``, ``W``, ``W'/r`` and ``m_first m_second``.
    density : ndarray, shape (k,)
        Summation densities (self term included).
    """
    loops = _loops()
    return loops.geometry_loop(
        np.ascontiguousarray(xs, dtype=np.float64),
        np.ascontiguousarray(ms, dtype=np.float64),
        np.ascontiguousarray(candidate_first, dtype=np.intp),
        np.ascontiguousarray(candidate_second, dtype=np.intp),
        float(support),
        KERNEL_IDS[kernel_name],
        float(value_scale),
        float(gradient_scale),
        float(self_value),
    )


def pair_forces(
    first: NDArray[np.intp],
    second: NDArray[np.intp],
    target_first: NDArray[np.intp],
    target_second: NDArray[np.intp],
    displacement: NDArray[np.float64],
    distance: NDArray[np.float64],
    mass_product: NDArray[np.float64],
    over_r: NDArray[np.float64],
    pressure_term: NDArray[np.float64],
    density: NDArray[np.float64],
    vs: NDArray[np.float64],
    h: float,
    epsilon_h2: float,
    alpha_c: float,
    beta: float,
    viscous: bool,
    approaching_only: bool,
    n: int,
) -> NDArray[np.float64]:
    """The SPH forces on all ``n`` particles, shape (n, d) (see ``SPHForce.evaluate``).

    ``target_first``/``target_second`` are the scene (global) indices of the
    pairs' particles; ``epsilon_h2`` is ``ε h²`` and ``alpha_c`` is ``α c``, both
    computed as the numpy path computes them; ``viscous`` says whether there is a
    ``Π`` term at all and ``approaching_only`` whether it acts on approaching
    pairs only (``"artificial"``).
    """
    loops = _loops()
    d = displacement.shape[0]
    out = np.zeros(n * d)
    loops.pair_forces_loop(
        np.ascontiguousarray(first, dtype=np.intp),
        np.ascontiguousarray(second, dtype=np.intp),
        np.ascontiguousarray(target_first, dtype=np.intp),
        np.ascontiguousarray(target_second, dtype=np.intp),
        np.ascontiguousarray(displacement, dtype=np.float64),
        np.ascontiguousarray(distance, dtype=np.float64),
        np.ascontiguousarray(mass_product, dtype=np.float64),
        np.ascontiguousarray(over_r, dtype=np.float64),
        np.ascontiguousarray(pressure_term, dtype=np.float64),
        np.ascontiguousarray(density, dtype=np.float64),
        np.ascontiguousarray(vs, dtype=np.float64),
        float(h),
        float(epsilon_h2),
        float(alpha_c),
        float(beta),
        bool(viscous),
        bool(approaching_only),
        out,
    )
    return out.reshape(n, d)
