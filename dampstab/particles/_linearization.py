"""The linearization of a scene as the analysis uses it: the mass-scaled matrices
``K̃ = M^{-1/2}(−F_x)M^{-1/2}`` and ``C̃ = M^{-1/2}(−F_v)M^{-1/2}``, their range checks, and
the exact time unit ``τ = 2^e`` that brings the fastest rate to order one.

Part of the scene analysis (:mod:`dampstab.particles.analysis`, whose docstring, under
"Zero eigenvalues", explains the time unit).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError
from dampstab.particles import _assembly
from dampstab.particles._modes import _SCALE_BLOCK, _abs_max

FloatArray = NDArray[np.float64]


def _check_representable(raw: sp.csr_matrix, scaled: sp.csr_matrix, what: str) -> float:
    """Refuse mass-scaled rates beyond the float range instead of analyzing inf or 0;
    returns ``max |scaled|``.

    ``ω² = k/m`` (or ``c/m``) of 1e600 overflows and of 1e-600 underflows to 0,
    which would read as NaN modes or as "free" ones: a wrong regime. Individual
    entries negligible next to the largest may underflow harmlessly.
    """
    scaled_max = _abs_max(scaled)
    if not math.isfinite(scaled_max):
        raise InvalidParameterError(
            f"the scene's {what} overflows the float range: rescale its units "
            "(e.g. masses in other units) so that k/m stays below ~1e308"
        )
    if scaled_max < np.finfo(float).tiny and _abs_max(raw) > 0:
        raise InvalidParameterError(
            f"the scene's {what} underflows the float range (below ~2.2e-308): rescale "
            "its units so that k/m stays representable"
        )
    return scaled_max


def _time_unit(
    stiffness_max: float, damping_max: float, *, prefer_stiffness: bool = False
) -> float:
    """A power of two ``τ`` with ``max|K̃|·τ² ≈ 1`` or ``max|C̃|·τ ≈ 1``, whichever rate is
    larger, from ``max|K̃|`` and ``max|C̃|``.

    With ``prefer_stiffness`` (the sparse estimate), ``max|K̃|·τ² ≈ 1`` whenever ``C̃τ`` then
    stays below ``2^900``: a stiffness 1e-320 of a time unit fitted to the damping (c = 1e160
    with k = 1) would be subnormal and lose its digits, while the damping side is scaled to
    unit size by each eigen-solve anyway.
    """
    if prefer_stiffness and stiffness_max > 0.0:
        tau = math.ldexp(1.0, -math.frexp(math.sqrt(stiffness_max))[1])
        if damping_max * tau < math.ldexp(1.0, 900):
            return tau
    rate = max(math.sqrt(stiffness_max), damping_max)
    if rate == 0.0:
        return 1.0
    return math.ldexp(1.0, -math.frexp(rate)[1])


def _sum_sparse(matrices: Any, size: int) -> sp.csr_matrix:
    terms = list(matrices)
    if not terms:
        return sp.csr_matrix((size, size))
    total = terms[0]
    for matrix in terms[1:]:
        total = total + matrix
    return _assembly.as_csr(total)


def _mass_scaled(matrix: sp.csr_matrix, inv_sqrt_mass: FloatArray) -> sp.csr_matrix:
    """``M^{-1/2} (−A) M^{-1/2}``, scaling the stored entries in place of two sparse products.

    Entry ``(i, j)`` becomes ``−a_ij · (s_i s_j)`` with ``s = 1/√m``: the same factor
    for ``(i, j)`` and ``(j, i)``, so a symmetric ``A`` stays symmetric bit for bit
    (the sparse analysis then needs no symmetric part). Should ``s_i s_j`` be able to
    leave the float range (masses beyond ~1e±300), the entry is ``−(a_ij s_i) s_j``
    instead. The entries are scaled in blocks of ``_SCALE_BLOCK`` rows' worth, so the
    temporaries stay in cache (a whole-array expression made five of the size of the
    matrix, and at 10⁶ springs paid the page faults of each).
    """
    scale = np.asarray(inv_sqrt_mass, dtype=float)
    paired = bool(scale.size) and 2.0**-500 < float(scale.min()) and float(scale.max()) < 2.0**500
    out = _assembly.as_csr(matrix).copy()  # (copy, not csr_matrix(copy=True): 2.5× faster)
    indptr, indices, data = out.indptr, out.indices, out.data
    cuts = np.searchsorted(indptr, np.arange(0, out.nnz, _SCALE_BLOCK), side="right") - 1
    bounds = np.unique(np.concatenate([cuts, [out.shape[0]]]))
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        first, last = int(indptr[lo]), int(indptr[hi])
        segment = data[first:last]
        row_scale = np.repeat(scale[lo:hi], np.diff(indptr[lo : hi + 1]))
        column_scale = scale[indices[first:last]]
        if paired:
            row_scale *= column_scale
            segment *= row_scale
        else:
            segment *= row_scale
            segment *= column_scale
        np.negative(segment, out=segment)
    return out


def _times(matrix: sp.csr_matrix, *factors: float) -> sp.csr_matrix:
    """``matrix`` with its stored entries multiplied, in place, by each power-of-two factor
    in turn -- by their product in one pass when that is a normal number (then the same
    result: power-of-two products are exact)."""
    product = math.prod(factors)
    if sys.float_info.min <= product <= sys.float_info.max:
        factors = (product,)
    for factor in factors:
        matrix.data *= factor
    return matrix
