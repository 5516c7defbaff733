"""SPH summation: density, interpolation of attributes and their gradients.

Notes
-----
With particles ``b`` at ``x_b``, masses ``m_b`` and densities ``ρ_b``
(volumes ``V_b = m_b / ρ_b``), the SPH estimates at a point ``x_a`` are

.. math::

    ρ(x_a) = \\sum_b m_b W(x_a - x_b, h), \\qquad
    A(x_a) = \\sum_b V_b A_b W(x_a - x_b, h), \\qquad
    ∇A(x_a) = \\sum_b V_b A_b ∇_a W(x_a - x_b, h).

**Errors.** In the interior of a particle distribution the estimate differs
from the exact field by (i) the *smoothing* error ``O(h²)`` (second moment of
the kernel times ``∇²A``) and (ii) the *discretisation* error of replacing the
integral by a sum, which on a lattice of spacing ``Δx`` depends only on
``h/Δx`` and falls quickly as ``h/Δx`` grows. Convergence therefore needs
``h → 0`` *and* ``h/Δx → ∞``.

**Boundary deficiency.** Within ``2h`` of a free boundary the kernel is
truncated: the summation density of a uniform half-lattice drops to about half
its interior value at the edge, and the standard gradient of a constant field
is not zero. The ``shepard`` option of :func:`interpolate` (divide by
``Σ_b V_b W_ab``) and the ``"difference"`` / ``"corrected"`` gradient forms
repair this for constant and (``"corrected"``) linear fields.

References
----------
.. [1] J. J. Monaghan, "Smoothed particle hydrodynamics", Rep. Prog. Phys. 68,
   1703-1759 (2005), §2.
.. [2] J. Bonet and T.-S. L. Lok, "Variational and momentum preservation aspects
   of smooth particle hydrodynamic formulations", Comput. Methods Appl. Mech.
   Engrg. 180, 97-115 (1999) (corrected gradient).
.. [3] D. J. Price, "Smoothed particle hydrodynamics and magnetohydrodynamics",
   J. Comput. Phys. 231, 759-794 (2012), §2.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import InvalidParameterError, as_finite_array, as_finite_float, check_choice
from .kernels import Kernel
from .kernels import kernel as get_kernel
from .neighbours import NeighbourPairs, as_positions, neighbour_pairs

__all__ = ["density", "interpolate", "gradient", "GRADIENT_FORMS"]

FloatArray = NDArray[np.float64]

#: gradient estimators accepted by :func:`gradient`
GRADIENT_FORMS = ("standard", "difference", "corrected")


def _smoothing_length(h: float) -> float:
    value = as_finite_float(h, "h")
    if value <= 0:
        raise InvalidParameterError(f"h must be > 0, got {value:g}")
    return value


def _masses(masses: ArrayLike, n: int) -> FloatArray:
    m = as_finite_array(masses, "masses")
    if m.ndim == 0:
        m = np.full(n, float(m))
    if m.shape != (n,):
        raise InvalidParameterError(f"masses must have shape ({n},), got {m.shape}")
    if np.any(m < 0):
        raise InvalidParameterError("masses must be >= 0")
    return m


def _inputs(
    positions: ArrayLike, masses: ArrayLike, h: float, kernel: str | Kernel
) -> tuple[FloatArray, FloatArray, float, Kernel]:
    """Validated ``(x (n, d), masses (n,), h, kernel of dimension d)``, in the argument order
    the errors report (positions first)."""
    x = as_positions(positions)
    hh = _smoothing_length(h)
    w = get_kernel(kernel, x.shape[1])
    return x, _masses(masses, x.shape[0]), hh, w


def _values(values: ArrayLike, n: int) -> FloatArray:
    a = as_finite_array(values, "values")
    if a.ndim == 0 or a.shape[0] != n:
        raise InvalidParameterError(f"values must have shape ({n}, ...), got {a.shape}")
    return a


def _pairs(x: FloatArray, w: Kernel, h: float, at: ArrayLike | None) -> NeighbourPairs:
    return neighbour_pairs(x, w.support_factor * h, at=at, include_self=True)


def density(
    positions: ArrayLike,
    masses: ArrayLike,
    h: float,
    kernel: str | Kernel = "cubic_spline",
    at: ArrayLike | None = None,
) -> FloatArray:
    """Summation density ``ρ(x_a) = Σ_b m_b W(x_a - x_b, h)``.

    Parameters
    ----------
    positions : array_like, shape (n, d)
        Particle positions (shape (n,) means d = 1).
    masses : array_like, shape (n,) or scalar
        Particle masses, ``>= 0``.
    h : float
        Smoothing length (support radius ``2h``, see :mod:`dampstab.sph.kernels`).
    kernel : str or Kernel, optional
        Kernel name in :data:`~dampstab.sph.KERNELS`.
    at : array_like, shape (m, d), optional
        Evaluation points; default the particles themselves (self term included).

    Returns
    -------
    ndarray, shape (n,) or (m,)

    Examples
    --------
    >>> x = np.arange(40.0)[:, None] * 0.1
    >>> rho = density(x, 0.1 * 1000.0, h=0.12)
    >>> bool(abs(rho[20] / 1000.0 - 1.0) < 1e-2)   # interior: m / Δx
    True
    >>> bool(rho[0] / rho[20] < 0.8)               # edge: deficient (boundary deficiency)
    True
    """
    x, m, hh, w = _inputs(positions, masses, h, kernel)
    pairs = _pairs(x, w, hh, at)
    weight = w._evaluate(pairs.distance, hh)[0]
    return pairs.sum(m[pairs.source] * weight)


def interpolate(
    positions: ArrayLike,
    masses: ArrayLike,
    values: ArrayLike,
    h: float,
    kernel: str | Kernel = "cubic_spline",
    *,
    densities: ArrayLike | None = None,
    at: ArrayLike | None = None,
    shepard: bool = False,
) -> FloatArray:
    """SPH interpolant ``A(x_a) = Σ_b (m_b/ρ_b) A_b W(x_a - x_b, h)``.

    Parameters
    ----------
    positions : array_like, shape (n, d)
    masses : array_like, shape (n,) or scalar
    values : array_like, shape (n, ...)
        The attribute ``A_b`` carried by each particle (scalar or any shape).
    h : float
        Smoothing length.
    kernel : str or Kernel, optional
    densities : array_like, shape (n,), optional
        ``ρ_b``; default the summation density at the particles.
    at : array_like, shape (m, d), optional
        Evaluation points; default the particles.
    shepard : bool, optional
        Divide by ``Σ_b V_b W_ab`` (Shepard normalization): constants are then
        reproduced exactly, also near free boundaries; points with no neighbour
        get 0.

    Returns
    -------
    ndarray, shape (n or m, ...)
    """
    x, m, hh, w = _inputs(positions, masses, h, kernel)
    a = _values(values, x.shape[0])
    pairs = _pairs(x, w, hh, at)
    rho = _particle_densities(x, m, hh, w, densities, pairs if at is None else None)
    volume = _volumes(m, rho)
    weight = volume[pairs.source] * w._evaluate(pairs.distance, hh)[0]
    matrix = pairs.matrix(weight)
    flat = matrix @ a.reshape(a.shape[0], -1)
    out = flat.reshape((pairs.n_targets,) + a.shape[1:])
    if shepard:
        norm = pairs.sum(weight)
        scale = np.divide(1.0, norm, out=np.zeros_like(norm), where=norm > 0)
        out = out * scale.reshape((-1,) + (1,) * (a.ndim - 1))
    return out


def gradient(
    positions: ArrayLike,
    masses: ArrayLike,
    values: ArrayLike,
    h: float,
    kernel: str | Kernel = "cubic_spline",
    *,
    densities: ArrayLike | None = None,
    at: ArrayLike | None = None,
    form: Literal["standard", "difference", "corrected"] = "standard",
) -> FloatArray:
    """SPH gradient of an attribute.

    Parameters
    ----------
    positions : array_like, shape (n, d)
    masses : array_like, shape (n,) or scalar
    values : array_like, shape (n, ...)
    h : float
        Smoothing length.
    kernel : str or Kernel, optional
    densities : array_like, shape (n,), optional
        Default: the summation density.
    at : array_like, shape (m, d), optional
        Evaluation points (only with ``form="standard"``: the other forms need
        ``A`` at the evaluation point).
    form : {"standard", "difference", "corrected"}, optional
        The estimator, see Notes.

    Returns
    -------
    ndarray, shape (n or m, ..., d)
        The derivative direction is the last axis.

    Notes
    -----
    With ``V_b = m_b/ρ_b`` and ``∇_a W_ab = W'(r_ab) (x_a - x_b)/r_ab``:

    - ``"standard"``: ``Σ_b V_b A_b ∇_a W_ab`` — the lecture's form; not zero
      for a constant field unless the particles sample the kernel perfectly.
    - ``"difference"``: ``Σ_b V_b (A_b - A_a) ∇_a W_ab`` — exact for constants
      everywhere; for a linear field ``A = c·x`` it gives ``M_a c`` with
      ``M_a = Σ_b V_b ∇_a W_ab ⊗ (x_b - x_a)``, and ``M_a = I`` only up to the
      discretisation error in the interior (it is far from ``I`` near a boundary).
    - ``"corrected"``: ``M_a^{-1} Σ_b V_b (A_b - A_a) ∇_a W_ab`` (Bonet & Lok
      1999): exact for linear fields wherever ``M_a`` is invertible, including
      at the boundary.
    """
    check_choice(form, "gradient form", GRADIENT_FORMS)
    if at is not None and form != "standard":
        raise InvalidParameterError(
            f"gradient form {form!r} needs values at the evaluation points; use at=None"
        )
    x, m, hh, w = _inputs(positions, masses, h, kernel)
    dim = x.shape[1]
    a = _values(values, x.shape[0])
    pairs = _pairs(x, w, hh, at)
    rho = _particle_densities(x, m, hh, w, densities, pairs if at is None else None)
    volume = _volumes(m, rho)
    # self pairs have zero displacement and contribute nothing
    grad_w = w._evaluate(pairs.distance, hh)[3][:, None] * pairs.displacement  # ∇_a W_ab
    weighted = volume[pairs.source][:, None] * grad_w  # (n_pairs, d)
    flat_a = a.reshape(a.shape[0], -1)  # (n, k)
    # result[a, k, i] = Σ_b weighted[p, i] * A_b[k]
    out = np.stack([pairs.matrix(weighted[:, i]) @ flat_a for i in range(dim)], axis=-1)
    if form in ("difference", "corrected"):
        moment0 = pairs.sum(weighted)  # Σ_b V_b ∇_a W_ab, (n, d)
        out = out - flat_a[:, :, None] * moment0[:, None, :]
    if form == "corrected":
        # M_a[i, j] = Σ_b V_b (∇_a W_ab)_i (x_b - x_a)_j
        moment1 = pairs.sum(weighted[:, :, None] * (-pairs.displacement)[:, None, :])
        det = np.linalg.det(moment1)
        singular = ~(np.abs(det) > 1e-12 * np.abs(moment1).max(axis=(1, 2)) ** dim)
        if np.any(singular):
            raise InvalidParameterError(
                f"corrected gradient: the moment matrix is singular at {int(singular.sum())} "
                "particle(s) (too few neighbours within 2h)"
            )
        # for A = c·x the difference sum is M_a c, so c = M_a^{-1} (difference sum)
        out = np.linalg.solve(moment1[:, None, :, :], out[..., None])[..., 0]
    return out.reshape((pairs.n_targets,) + a.shape[1:] + (dim,))


def _particle_densities(
    x: FloatArray,
    m: FloatArray,
    h: float,
    w: Kernel,
    densities: ArrayLike | None,
    own_pairs: NeighbourPairs | None,
) -> FloatArray:
    """The given densities (validated), or the summation density (reusing ``own_pairs``)."""
    if densities is None:
        pairs = _pairs(x, w, h, None) if own_pairs is None else own_pairs
        return pairs.sum(m[pairs.source] * w._evaluate(pairs.distance, h)[0])
    rho = as_finite_array(densities, "densities")
    if rho.shape != (x.shape[0],):
        raise InvalidParameterError(f"densities must have shape ({x.shape[0]},), got {rho.shape}")
    return rho


def _volumes(m: FloatArray, rho: FloatArray) -> FloatArray:
    if np.any(rho[m > 0] <= 0):
        raise InvalidParameterError("densities must be > 0 wherever masses are > 0")
    return np.divide(m, rho, out=np.zeros_like(m), where=rho > 0)
