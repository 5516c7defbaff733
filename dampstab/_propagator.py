"""The exact propagator ``e^{At}`` of the 2×2 system (:func:`dampstab.regimes.propagator`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._quadratic import _eigen_parts, _pair
from dampstab._validation import InvalidParameterError, as_finite_array, broadcast_named

__all__ = ["propagator"]


def _phi(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """φ(z) = (1 − e^{−z})/z for z ≥ 0, with φ(0) = 1; no 0/0 and no cancellation."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -np.expm1(-z) / z
    return np.where(z == 0, 1.0, out)


def _times(a: NDArray[np.float64], b: ArrayLike) -> NDArray[np.float64]:
    """``a·b`` with ``b = 0`` giving exactly 0 (an absent term), never ``inf·0 = nan``.

    Also ``a = 0`` (an amplitude that underflowed) times an overflowed ``b`` gives 0.
    """
    b = np.asarray(b, dtype=float)
    return np.where((b == 0) | (a == 0), 0.0, a * b)


def propagator(a_x: ArrayLike, a_v: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """The exact propagator ``e^{At}`` of ``A = [[0, 1], [a_x, a_v]]``.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)
    t : array_like, shape (...)
        Times, ``t ≥ 0``; broadcast with ``a_x`` and ``a_v``.

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``e^{At}``, mapping ``(x(0), v(0))`` to ``(x(t), v(t))``.

    Raises
    ------
    InvalidParameterError
        For non-finite inputs or negative ``t``; or where the phase ``ω t``
        overflows the float range (``ω t > 1.8e308``) and ``e^{μ t} > 0``.

    Notes
    -----
    One closed form for every regime ([1]_, §3, Cayley–Hamilton for 2×2):

        e^{At} = e^{μt} [C(t) I + S(t) (A − μI)],   μ = a_v/2,  s² = μ² + a_x,

    with ``C = cosh(st)``, ``S = sinh(st)/s`` (s² > 0) or ``C = cos(ωt)``,
    ``S = sin(ωt)/ω`` (s² = −ω² < 0), and ``C = 1``, ``S = t`` at s = 0.
    For real roots the exponentials are combined through the slow root
    ``λ1 = μ + s`` and ``z = 2st``:

        e^{μt}cosh(st) = e^{λ1 t}(1 + e^{−z})/2,  e^{μt}sinh(st)/s = e^{λ1 t}·t·φ(z),
        φ(z) = (1 − e^{−z})/z,

    so nothing overflows when the system is stiff and over-damped, and
    ``φ`` is evaluated with ``expm1`` (no 0/0 at critical). The diagonal entries
    are written as ``e^{λ1 t}(1 − λ1 t φ)`` and ``e^{λ1 t}(λ1 − λ2 e^{−z})/(2s)``
    to avoid cancellation. The complex branch uses ``sin(ωt)/ω = t·sinc(ωt/π)``,
    so the two branches join smoothly at critical damping. Away from critical
    (``z > 1``, ``ωt > 1``) the entries are formed from ``e^{λ1 t}`` and
    ``e^{λ2 t}`` separately and from ``sin(ωt)/ω``, so neither a large ``z``
    (``t·φ(z)`` would underflow to 0) nor a large phase (``sinc(ωt/π)`` would lose
    it to the rounding of ``ωt/π``) costs accuracy. A term whose coefficient is
    exactly zero is zero even where its exponential overflowed or underflowed
    (never ``0·inf``). For ill-posed systems the propagator grows and may
    legitimately overflow to ``inf`` (no warning, no NaN). Where ``ωt`` itself
    exceeds the float range while ``e^{μt}`` has not underflowed, the phase of
    the oscillation is not representable and an error is raised.

    References
    ----------
    .. [1] C. Moler and C. Van Loan, "Nineteen dubious ways to compute the
       exponential of a matrix, twenty-five years later", SIAM Review 45 (2003).

    Examples
    --------
    >>> import numpy as np, scipy.linalg
    >>> P = propagator(-4.0, -4.0, 0.5)
    >>> bool(np.allclose(P, scipy.linalg.expm(0.5 * np.array([[0, 1], [-4, -4.0]]))))
    True
    """
    ax, av = _pair(a_x, a_v)
    tt = as_finite_array(t, "t")
    if np.any(tt < 0):
        raise InvalidParameterError(f"t must be >= 0, got {tt[tt < 0].flat[0]}")
    ax, av, tt = broadcast_named(a_x=ax, a_v=av, t=tt)
    re1, re2, im, real = _eigen_parts(ax, av)
    mu = 0.5 * av
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        # --- real roots λ1 ≥ λ2, z = (λ1 − λ2)t
        two_s = re1 - re2
        z = np.where(real, two_s * tt, 0.0)
        e1 = np.exp(re1 * tt)
        safe_two_s = np.where(two_s > 0, two_s, 1.0)
        # z ≤ 1 (near critical): through the slow root, t·φ(z) has no 0/0 at s = 0
        t_phi = tt * _phi(z)
        p12_near = _times(e1, t_phi)
        p11_near = _times(e1, 1.0 - re1 * t_phi)
        p22_near = _times(e1, 1.0 + re2 * t_phi)
        # z > 1: the two exponentials separately -- e^{λ2 t}/e^{λ1 t} = e^{−z} < 1/e, so
        # nothing cancels, and e^{λ1 t}·e^{−z} (inf·0 for an ill-posed blow-up, e.g.
        # a_x = 0 < a_v, where p11 = 1) is never formed
        e2 = np.exp(re2 * tt)
        p12_far = (e1 - e2) / safe_two_s
        p11_far = (_times(e2, re1) - _times(e1, re2)) / safe_two_s
        p22_far = (_times(e1, re1) - _times(e2, re2)) / safe_two_s
        far = z > 1.0
        p11_r = np.where(far, p11_far, p11_near)
        p12_r = np.where(far, p12_far, p12_near)
        p22_r = np.where(far, p22_far, p22_near)
        # --- complex pair μ ± iω
        omega = im
        emu = np.exp(mu * tt)
        wt = omega * tt
        phase_lost = ~real & ~np.isfinite(wt) & (emu != 0)
        if np.any(phase_lost):
            raise InvalidParameterError(
                "the phase ω·t of the oscillation overflows the float range "
                f"(ω = {omega[phase_lost].flat[0]:g}, t = {tt[phase_lost].flat[0]:g}): "
                "e^{At} is not representable"
            )
        cos_wt = np.cos(np.where(np.isfinite(wt), wt, 0.0))
        # sin(ωt)/ω: t·sinc near ωt = 0 (joins the real branch at critical); sin(ωt)/ω
        # beyond, where sinc(ωt/π) would lose the phase to the rounding of ωt/π
        safe_omega = np.where(omega > 0, omega, 1.0)
        sin_over_w = np.where(
            wt <= 1.0, tt * np.sinc(np.where(wt <= 1.0, wt, 0.0) / np.pi), np.sin(wt) / safe_omega
        )
        p12_c = _times(emu, sin_over_w)
        p11_c = _times(emu, cos_wt - mu * sin_over_w)
        p22_c = _times(emu, cos_wt + mu * sin_over_w)

        p11 = np.where(real, p11_r, p11_c)
        p12 = np.where(real, p12_r, p12_c)
        p22 = np.where(real, p22_r, p22_c)
        p21 = _times(p12, ax)  # a_x = 0 with p12 = inf (ill-posed blow-up): p21 = 0
    out = np.empty(ax.shape + (2, 2))
    out[..., 0, 0] = p11
    out[..., 0, 1] = p12
    out[..., 1, 0] = p21
    out[..., 1, 1] = p22
    return out
