"""The candidate limiting modes of a large scene, from the extreme eigenpairs of ``K̃`` and
``C̃`` (:mod:`dampstab.particles._lanczos`), or their Gershgorin bounds.

Part of the scene analysis (:mod:`dampstab.particles.analysis`, whose docstring, under
"Large scenes", describes the candidates ``(−ω_max², −ψᵀC̃ψ)`` and ``(−φᵀK̃φ, −c_max)``).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from dampstab.particles import _assembly
from dampstab.particles._lanczos import (
    _SAFE_EXPONENT,
    LANCZOS_LOW_RTOL,
    _entry_exponent,
    _extreme_eigenpair,
    _gershgorin,
    _ldexp_entries,
    _single_blas_thread,
)
from dampstab.particles._modes import _SCALE_BLOCK, _abs_max, _Modes
from dampstab.particles._whole_system import _outward

FloatArray = NDArray[np.float64]


def _sparse_modes(
    stiffness: sp.csr_matrix,
    damping: sp.csr_matrix,
    bound: str,
    zero_rtol: float,
    *,
    semidefinite: bool,
    proportional: tuple[float, float] | None,
) -> _Modes:
    """The candidate modes of ``K̃``, ``C̃`` (each in the analysis's time unit).

    ``semidefinite``: every force term certified ``−F_x`` symmetric positive semidefinite.
    ``proportional``: :func:`_proportional_factor` of ``C̃``, ``K̃`` -- ``(α, δ ≥ ‖C̃ − αK̃‖_F)``
    for stiffness-proportional damping --, else None (also without damping), and then the
    symmetric parts are fitted here when ``C̃`` is not its own.
    """
    # every term certified −F_x symmetric (and PSD): K̃ is its own symmetric part, bit for
    # bit (_mass_scaled), or to a rounding (masses beyond 1e±300) that moves no eigenvalue
    # by more than ~eps·‖K̃‖; else the symmetric part, a transpose and a sum (~0.5 s at 10⁶)
    sym_k = stiffness if semidefinite else sp.csr_matrix(0.5 * (stiffness + stiffness.T))
    has_damping = _abs_max(damping) > 0
    # C̃ = αK̃ implies the same of the symmetric parts (and ‖C̃ − αK̃‖_F bounds their
    # difference): only otherwise is the symmetric part of C̃ formed, a transpose and a sum
    # (~0.5 s at 10^6 springs); quadratic forms ψᵀC̃ψ do not need it
    sym_c = None
    if has_damping and (proportional is None or bound == "gershgorin"):
        sym_c = sp.csr_matrix(0.5 * (damping + damping.T))
        if proportional is None:
            proportional = _proportional_factor(sym_c, sym_k)
    with _single_blas_thread():
        top_k, shape_k, residual_k, certified_k = _extreme_eigenpair(sym_k, largest=True)
        certified_low = certified_c = True
        if semidefinite:  # every force term certified −F_x ⪰ 0: no ill-posed stiffness to look for
            low_k, shape_low = 0.0, np.zeros(sym_k.shape[0])
        else:
            low_k, shape_low, _, certified_low = _extreme_eigenpair(
                sym_k, largest=False, top=top_k + residual_k
            )
        if not has_damping:
            top_c, shape_c, residual_c = 0.0, shape_k, 0.0
        elif proportional is not None:
            alpha, difference = proportional
            top_c, shape_c, residual_c = alpha * top_k, shape_k, alpha * residual_k + difference
        else:
            assert sym_c is not None
            top_c, shape_c, residual_c, certified_c = _extreme_eigenpair(sym_c, largest=True)
    # a pair no residual certified (never seen at a representable scale): rather than an
    # uncertified value, the guaranteed Gershgorin box, as with bound="gershgorin"
    guaranteed = bound == "gershgorin" or not (certified_k and certified_low and certified_c)
    scale = max(abs(top_k), abs(low_k))
    # the lowest eigenvalue is only resolved to LANCZOS_LOW_RTOL (see _extreme_eigenpair)
    low_k = 0.0 if abs(low_k) <= 2.0 * LANCZOS_LOW_RTOL * scale else low_k
    top_k = 0.0 if abs(top_k) <= zero_rtol * scale else top_k
    # ω_max reports the Ritz value (error ≈ ‖r‖²/gap); the step candidates take the upper
    # end θ + ‖r‖ of the interval holding that eigenvalue, so the step errs on the safe side
    omega_max = math.sqrt(top_k) if top_k > 0 else 0.0
    top_k_upper = top_k + residual_k if top_k > 0 else top_k
    top_c_upper = top_c + residual_c if top_c > 0 else top_c
    if proportional is not None:
        # one mode is both the stiffest and the most damped: (θ_K + ‖r‖, α(θ_K + ‖r‖) + δ)
        # is the upper end of its (a_x, a_v) ray, not a mix of an upper and a Ritz value
        rate_of_k, stiffness_of_c = top_c_upper, top_k_upper
    else:
        rate_of_k = float(shape_k @ (damping @ shape_k))
        stiffness_of_c = float(shape_c @ (sym_k @ shape_c))
    rate_of_low = float(shape_low @ (damping @ shape_low))
    if guaranteed:
        if has_damping and sym_c is None:
            sym_c = sp.csr_matrix(0.5 * (damping + damping.T))
        k_bound = max(_gershgorin(sym_k), top_k_upper)
        c_bound = max(_gershgorin(sym_c), top_c_upper) if sym_c is not None else 0.0
        omega2 = np.array([k_bound, k_bound, 0.0, low_k])
        rates = np.array([0.0, c_bound, c_bound, rate_of_low])
        shapes = np.column_stack([shape_k, shape_k, shape_c, shape_low])
        omega_bound = math.sqrt(k_bound) if k_bound > 0 else 0.0
        label = "gershgorin"
    else:
        omega2 = np.array([top_k_upper, stiffness_of_c, low_k])
        rates = np.array([rate_of_k, top_c_upper, rate_of_low])
        shapes = np.column_stack([shape_k, shape_c, shape_low])
        omega_bound = None
        label = "lanczos"
    rates = np.where(np.abs(rates) <= zero_rtol * max(abs(top_c), 1e-300), 0.0, rates)
    omega2 = np.where(np.abs(omega2) <= zero_rtol * max(scale, 1e-300), 0.0, omega2)
    # the lowest mode is a candidate only to report an ill-posed (buckling) direction
    keep = np.ones(omega2.size, dtype=bool)
    keep[-1] = omega2[-1] < 0
    omega2, rates, shapes = omega2[keep], rates[keep], shapes[:, keep]
    order = np.argsort(omega2, kind="stable")
    return _Modes(
        0.0 - omega2[order],
        0.0 - rates[order],
        shapes[:, order],
        None,
        np.zeros(0, complex),
        omega_max,
        omega_bound,
        False,
        label,
        stiffness_max=max(k_bound if guaranteed else top_k_upper, 0.0),
        damping_max=max(c_bound if guaranteed else top_c_upper, 0.0),
    )


def _proportional_factor(
    damping: sp.csr_matrix, stiffness: sp.csr_matrix
) -> tuple[float, float] | None:
    """``(α, δ)`` with ``δ ≥ ‖C̃ − αK̃‖_F`` when ``C̃ = αK̃``, ``α > 0``, to
    ``‖C̃ − αK̃‖_F ≤ 1e-12 α‖K̃‖_F`` (stiffness-proportional damping), else None.

    Springs at rest with one ratio ``c/k`` (a uniform cloth) have this damping to
    round-off; then ``λ_max(C̃) ≤ α λ_max(K̃) + ‖C̃ − αK̃‖₂`` (Weyl), with the same
    eigenvector, and the second Lanczos run is not needed, and every ``xᵀC̃x`` lies within
    ``δ`` of ``α xᵀK̃x`` (the analysis's enclosure band). ``δ`` is the computed norm
    rounded up by a bound of its rounding errors: each ``c_i − αk_i`` is formed within
    ``ε(|c_i| + 2α|k_i|)``, and a sum of ``n`` squares within ``nε`` of its value.
    """
    # α and the norms are sums of products, which underflow at the scales of a heavily
    # damped scene (the squares of K̃τ² ≈ 1e-160 are 0): a matrix whose largest entry is
    # beyond 2^±_SAFE_EXPONENT is first copied, scaled exactly to [1/2, 1), and the result
    # scaled back
    k_exponent, c_exponent = (
        exponent if abs(exponent) > _SAFE_EXPONENT else 0
        for exponent in (_entry_exponent(stiffness), _entry_exponent(damping))
    )
    stiffness = _ldexp_entries(stiffness, k_exponent)
    damping = _ldexp_entries(damping, c_exponent)
    if _assembly.same_pattern(damping, stiffness):
        # (the springs' F_x and F_v share their pattern): the same sums on the stored
        # entries, without the sparse products' pattern merges (3× faster)
        k_data, c_data = stiffness.data, damping.data
        k_norm = float(np.linalg.norm(k_data))
        if k_norm == 0:
            return None
        alpha = _returned(float(k_data @ c_data) / (k_norm * k_norm), k_exponent, c_exponent)
        if alpha is None:
            return None
        difference = _difference_norm(c_data, k_data, alpha)
        c_norm, terms = float(np.linalg.norm(c_data)), c_data.size
    else:
        k_norm = float(spla.norm(stiffness))
        if k_norm == 0:
            return None
        alpha = _returned(
            float(stiffness.multiply(damping).sum()) / (k_norm * k_norm), k_exponent, c_exponent
        )
        if alpha is None:
            return None
        difference = float(spla.norm(damping - alpha * stiffness))
        c_norm, terms = float(spla.norm(damping)), damping.nnz + stiffness.nnz
    if not difference <= 1e-12 * alpha * k_norm:
        return None
    eps = np.finfo(float).eps
    difference = difference * (1.0 + (terms + 2) * eps) + 2.0 * eps * (
        c_norm + 2.0 * alpha * k_norm
    )
    # C̃ = 2^-c_exponent·C_unit and K̃ = 2^-k_exponent·K_unit (α already is the one returned)
    # (_returned checked that this α is within the float range)
    return math.ldexp(alpha, k_exponent - c_exponent), _outward(difference, -c_exponent, math.inf)


def _returned(alpha_unit: float, k_exponent: int, c_exponent: int) -> float | None:
    """The fit ``α`` in the units as it is returned (rounded where the returned value is
    subnormal, so that ``δ`` is of ``C̃ − αK̃`` for that ``α``), or None if not ``> 0``
    or beyond the float range."""
    if not alpha_unit > 0:
        return None
    try:
        alpha = math.ldexp(alpha_unit, k_exponent - c_exponent)
    except OverflowError:  # C̃/K̃ beyond the float range: treat the damping on its own
        return None
    return math.ldexp(alpha, c_exponent - k_exponent) if alpha > 0 else None


def _difference_norm(c_data: FloatArray, k_data: FloatArray, alpha: float) -> float:
    """``‖c − α k‖₂`` in blocks of ``_SCALE_BLOCK`` entries (temporaries in cache)."""
    total = 0.0
    for first in range(0, c_data.size, _SCALE_BLOCK):
        block = k_data[first : first + _SCALE_BLOCK] * -alpha
        block += c_data[first : first + _SCALE_BLOCK]
        total += float(block @ block)
    return math.sqrt(total)
