"""The stability limit of explicit Runge–Kutta methods from the root of their ray polynomial.

Used by :meth:`dampstab.integrators.ExplicitRungeKutta.closed_form_max_stable_step`
for the stability polynomials of the registered methods (Heun and explicit
midpoint: ``1 + z + z²/2``; RK4: ``Σ_{k≤4} z^k/k!``); other tableaux keep the
integrator's generic scan.

``G = R(hA)`` has the roots ``R(hλ)``. Along the ray ``z = τ e^{iθ}`` of an
eigenvalue λ (``c = cos θ``), ``|R(z)|² − 1 = τ P(τ; c)``; the limit is
``h = τ*(c)/|λ|`` with ``τ*`` the first positive root of ``P``. Heun/midpoint
take it from Cardano's formula, RK4 from one Newton step off a cached table.

References
----------
.. [1] E. Hairer, G. Wanner, *Solving Ordinary Differential Equations II*,
   2nd ed., Springer, 1996, §IV.2.
.. [2] W. H. Press et al., *Numerical Recipes*, 3rd ed., Cambridge, 2007, §5.6.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from dampstab.regimes import eigenvalues

__all__ = ["ray_limit", "truncated_exponential_degree"]

_EPS = float(np.finfo(float).eps)
_TINY = float(np.finfo(float).tiny)

#: ``τ*`` on the negative real axis, where ``R(−τ) = 1``: ``τ(τ/2 − 1) = 0`` for RK2
#: and ``τ³ − 4τ² + 12τ − 24 = 0`` for RK4 (correctly rounded, 50-digit mpmath;
#: Hairer & Wanner, *Solving ODEs II*, §IV.2: the real stability interval of RK4 is
#: ``[−2.785, 0]``).
_RK2_REAL_AXIS_LIMIT = 2.0
_RK4_REAL_AXIS_LIMIT = 2.785293563405282
#: cells of the RK4 seed table over ``c ∈ [−1, 0]``
_RK4_SEED_CELLS = 256
#: a Newton step larger than this (relative) means the seed was not in the quadratic
#: basin: those systems go to the generic scan instead
_RK4_NEWTON_TOLERANCE = 1e-7
#: systems per block in :func:`ray_limit`
_RAY_ROOT_BLOCK = 1 << 13


def truncated_exponential_degree(coefficients: NDArray[np.float64]) -> int | None:
    """``s`` if ``R(z) = Σ_{k≤s} z^k/k!`` with ``s ∈ {2, 4}`` (Heun, midpoint, RK4), else None.

    Parameters
    ----------
    coefficients : ndarray, shape (s + 1,)
        ``r_0, …, r_s`` of the stability polynomial, ascending.

    Notes
    -----
    The tableau's floats give the coefficients only to rounding (RK4's ``r₁`` is
    ``1 − 2⁻⁵³``), so they are compared to ``1/k!`` within a few ulps.
    """
    r = np.asarray(coefficients, dtype=float)
    degree = len(r) - 1
    if degree not in (2, 4):
        return None
    exact = np.array([1.0 / math.factorial(k) for k in range(degree + 1)])
    return degree if np.all(np.abs(r - exact) <= 4.0 * _EPS * exact) else None


def _rk2_ray_scaled_root(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """The real root ``σ`` of ``σ³/4 − vσ² + 2v²σ − 2 = 0`` for ``v ∈ [0, 1]``.

    For ``R(z) = 1 + z + z²/2`` the ray polynomial is
    ``P(τ; c) = 2c + 2c²τ + cτ² + τ³/4``; with ``c = −u³``, ``τ = uσ``,
    ``v = u²`` it is ``u³ Q(σ; v)`` with this ``Q``. ``Q' = 3σ²/4 − 2vσ + 2v²``
    has a negative discriminant, so ``Q`` is increasing and has exactly one real
    root (``σ = 2`` at ``v = 0`` and ``v = 1``, at most ``2^{4/3} ≈ 2.52`` in between).
    Cardano's formula in the cancellation-free form ``y = A − p/(3A)`` (``−q/2 > 0``),
    then one Newton step on ``Q`` (its condition number is at most 6).
    """
    v2 = v * v
    # σ = y + 4v/3: y³ + p y + q = 0, p = 8v²/3 ≥ 0, q = 160v³/27 − 8 < 0
    p = (8.0 / 3.0) * v2
    q = (160.0 / 27.0) * (v2 * v) - 8.0
    big = np.cbrt(np.sqrt(0.25 * q * q + p * p * p / 27.0) - 0.5 * q)
    sigma = big - p / (3.0 * big) + (4.0 / 3.0) * v
    value = ((0.25 * sigma - v) * sigma + 2.0 * v2) * sigma - 2.0
    slope = (0.75 * sigma - 2.0 * v) * sigma + 2.0 * v2
    return sigma - value / slope


def _rk4_ray_polynomial(
    tau: NDArray[np.float64], c: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """RK4's ``P(τ; c)`` and ``∂P/∂τ`` in the monomial basis (Horner).

    ``P = 2c + 2c²τ + (4/3)c³τ² + (2/3)c⁴τ³ + (c³/3 − c/12)τ⁴ + (c²/12 − 1/72)τ⁵
    + (c/72)τ⁶ + τ⁷/576`` (``c_n = Σ_{j+k=n} r_j r_k T_{|j−k|}(c)``).
    """
    c2 = c * c
    coefficients = (
        2.0 * c,
        2.0 * c2,
        (4.0 / 3.0) * (c2 * c),
        (2.0 / 3.0) * (c2 * c2),
        c * (c2 / 3.0 - 1.0 / 12.0),
        c2 / 12.0 - 1.0 / 72.0,
        c / 72.0,
    )
    # simultaneous Horner for P and P' (the leading coefficient is 1/576)
    slope = np.full_like(tau, 1.0 / 576.0)
    value = tau / 576.0 + coefficients[6]
    for coefficient in coefficients[5::-1]:
        slope = slope * tau + value
        value = value * tau + coefficient
    return value, slope


def _rk4_ray_residual(tau: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """RK4's ``P(τ; c) = 2 Re(e^{iθ} m) + τ|m|²`` with ``m = (R(z) − 1)/z``, ``z = τe^{iθ}``.

    The same polynomial as :func:`_rk4_ray_polynomial`, but well conditioned
    near the real axis: at ``c = −1`` it is ``m(τm − 2)`` with the benign factor
    ``τm − 2 ≈ −2``, while the monomial sum cancels twenty-fold there. Real
    arithmetic; ``sin θ = √((1 − c)(1 + c))`` (``1 + c`` exact near ``c = −1``).
    """
    sine = np.sqrt((1.0 - c) * (1.0 + c))
    x, y = tau * c, tau * sine
    # m = 1 + z(1/2 + z(1/6 + z/24)), complex Horner on (real, imaginary) parts
    ar, ai = 1.0 / 6.0 + x / 24.0, y / 24.0
    br, bi = 0.5 + (x * ar - y * ai), x * ai + y * ar
    mr, mi = 1.0 + (x * br - y * bi), x * bi + y * br
    return 2.0 * (c * mr - sine * mi) + tau * (mr * mr + mi * mi)


@functools.cache
def _rk4_seed_table() -> NDArray[np.float64]:
    """Cubic Hermite pieces of ``τ*(c)`` on ``_RK4_SEED_CELLS`` equal cells of ``[−1, 0]``.

    Row ``j`` holds ``(a₀, a₁, a₂, a₃)`` with ``τ*(c) ≈ Σ a_k t^k`` for
    ``c = −1 + (j + t)/N``, ``t ∈ [0, 1]``: node values by bisection on ``P``
    over ``[2, 3.5]`` (``P(2) < 0 < P(3.5)`` on the whole interval, and the
    positive root is unique, see :func:`_rk4_ray_root`), slopes
    ``dτ/dc = −(∂P/∂c)/(∂P/∂τ)``. The seed is accurate to about 1e-9 (a test
    holds it to 1e-8).
    """
    n = _RK4_SEED_CELLS
    c = -1.0 + np.arange(n + 1) / n
    lower, upper = np.full(n + 1, 2.0), np.full(n + 1, 3.5)
    for _ in range(60):
        middle = 0.5 * (lower + upper)
        positive = _rk4_ray_residual(middle, c) > 0
        upper = np.where(positive, middle, upper)
        lower = np.where(positive, lower, middle)
    tau = 0.5 * (lower + upper)
    _, p_tau = _rk4_ray_polynomial(tau, c)
    c2 = c * c
    # ∂P/∂c, Horner in τ
    p_c = np.zeros_like(tau)
    for coefficient in (
        0.0,
        1.0 / 72.0,
        c / 6.0,
        c2 - 1.0 / 12.0,
        (8.0 / 3.0) * c2 * c,
        4.0 * c2,
        4.0 * c,
        2.0,
    ):
        p_c = p_c * tau + coefficient
    slope = -p_c / p_tau / n  # dτ/dt
    t0, t1, m0, m1 = tau[:-1], tau[1:], slope[:-1], slope[1:]
    return np.stack([t0, m0, 3.0 * (t1 - t0) - 2.0 * m0 - m1, 2.0 * (t0 - t1) + m0 + m1], axis=-1)


def _rk4_ray_root(c: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``τ*(c)``, the positive root of RK4's ray polynomial, and where it converged.

    A cubic Hermite seed from :func:`_rk4_seed_table` and one Newton step, with
    the residual from :func:`_rk4_ray_residual` and the slope from the monomial
    form. ``P(·; c)`` has exactly one positive root for ``c ∈ [−1, 0]``: the
    number of positive roots can change only where the discriminant of ``P`` in
    ``τ`` vanishes, which in ``(−1, 0)`` happens once, at ``c ≈ −0.1048`` with a
    *negative* double root ``τ ≈ −2.211`` (a test checks this in exact
    arithmetic); so the root found is the first sign change. ``c = −1`` (real
    eigenvalues) gives the constant exactly.
    """
    table = _rk4_seed_table()
    n = table.shape[0]
    position = (c + 1.0) * n
    cell = np.minimum(position.astype(np.intp), n - 1)
    t = position - cell
    a = table[cell]
    seed = ((a[..., 3] * t + a[..., 2]) * t + a[..., 1]) * t + a[..., 0]
    _, slope = _rk4_ray_polynomial(seed, c)
    step = _rk4_ray_residual(seed, c) / slope
    tau = seed - step
    converged = np.abs(step) <= _RK4_NEWTON_TOLERANCE * seed
    return np.where(c == -1.0, _RK4_REAL_AXIS_LIMIT, tau), converged | (c == -1.0)


def ray_limit(
    degree: int, a_x: NDArray[np.float64], a_v: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``max_stable_step`` for Heun, midpoint and RK4 from the root of the ray polynomial.

    Parameters
    ----------
    degree : {2, 4}
        The stability polynomial ``Σ_{k≤degree} z^k/k!`` (see
        :func:`truncated_exponential_degree`).
    a_x, a_v : ndarray, shape (...)
        Well-posed systems that are not free (``a_x ≤ 0``, ``a_v ≤ 0``, not both 0).

    Returns
    -------
    limit : ndarray, shape (...)
        ``h* = τ*(c)/|λ|max``: the supremum of the steps ``h`` such that every
        step in ``(0, h)`` is stable.
    converged : ndarray of bool, shape (...)
        False where RK4's Newton step was too large to trust (no input tested
        reaches it); the caller scans those systems instead.

    Notes
    -----
    ``G = R(hA)`` has the roots ``R(hλ)``. On the ray ``z = τe^{iθ}`` of an
    eigenvalue, ``|R(z)|² − 1 = τ P(τ; c)`` with ``c = cos θ = Re λ/|λ|`` and
    ``P(0; c) = 2c``; the limit along the ray is ``τ*(c)``, the first positive
    root of ``P``, and ``h* = min_λ τ*(c_λ)/|λ|``. A complex pair shares
    ``c = −ζ`` and ``|λ|``; real roots have ``c = −1`` (the real-axis limit,
    reached first by the largest ``|λ|``; a zero root never limits).

    * Heun and explicit midpoint, ``R = 1 + z + z²/2``:
      ``P = 2c + 2c²τ + cτ² + τ³/4``. With ``u = (−c)^{1/3}``, ``τ = uσ(u²)``
      where ``σ`` is the only real root of a monotone cubic
      (:func:`_rk2_ray_scaled_root`). Where ``c`` is subnormal ``u`` is
      ``∛|a_v|/∛(2|λ|)``, so a damping ratio below the float range still
      gives its (tiny, nonzero) step; undamped systems get ``u = 0``, ``h = 0``
      (``|R(iy)|² = 1 + y⁴/4``: never stable). Real axis: ``τ* = 2``.
    * RK4: ``P`` of degree 7 (:func:`_rk4_ray_polynomial`), ``τ*`` from
      :func:`_rk4_ray_root`, between 2.6156 (``c ≈ −0.541``) and 2.9601;
      ``τ*(0) = 2√2`` (``|R(iy)|² − 1 = y⁶(y² − 8)/576``), ``τ*(−1) = 2.7853``.

    The roots are accurate to about one ulp in ``τ``; ``h*`` adds the rounding
    of ``c`` and ``|λ|`` and of one division: within 8 ulps of the 50-digit
    reference everywhere tested (1e-300 … 1e300, ζ from 0 to 1e12 and a few ulps
    from 1). A complex pair has ``|λ| = √(−a_x)`` and ``c = a_v/(2|λ|)`` from
    the inputs; real roots the largest ``|λ|`` from
    :func:`dampstab.regimes.eigenvalues` (which also decides real against
    complex, from the error-free discriminant). Where
    ``h*`` is beyond the float range it is ``inf``, and it underflows to 0 only
    where the true value is below the smallest subnormal. Cost: about fifty
    vectorized operations per system, no loop over systems.

    References
    ----------
    .. [1] E. Hairer, G. Wanner, *Solving Ordinary Differential Equations II*,
       2nd ed., Springer, 1996, §IV.2 (stability functions and regions of
       explicit Runge–Kutta methods; RK4: ``[−2.785, 0]`` on the real axis,
       ``|y| ≤ 2√2`` on the imaginary axis).
    .. [2] W. H. Press et al., *Numerical Recipes*, 3rd ed., Cambridge, 2007,
       §5.6 (cubic equations without cancellation).
    """
    with np.errstate(all="ignore"):
        lam = eigenvalues(a_x, a_v).reshape(-1, 2)
        flat_x, flat_v = a_x.reshape(-1), a_v.reshape(-1)
        out = np.empty(lam.shape[0])
        converged = np.empty(lam.shape[0], dtype=bool)
        # blocks of systems, so that the temporaries stay in cache (three times faster
        # than whole-array passes); the loop is over blocks, every system is vectorized
        for start in range(0, lam.shape[0], _RAY_ROOT_BLOCK):
            block = slice(start, start + _RAY_ROOT_BLOCK)
            out[block], converged[block] = _ray_limit(
                degree, lam[block], flat_x[block], flat_v[block]
            )
    return out.reshape(a_x.shape), converged.reshape(a_x.shape)


def _ray_limit(
    degree: int,
    lam: NDArray[np.complex128],
    a_x: NDArray[np.float64],
    a_v: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``τ*(c)/|λ|max`` for systems (n,) with eigenvalues ``lam`` (n, 2); where it converged.

    A complex pair is taken from the inputs: ``|λ| = √(−a_x)`` (``λλ̄ = −a_x``) and
    ``Re λ = a_v/2`` exactly, so that ``c = a_v/(2|λ|)`` keeps full relative accuracy
    even where the eigenvalue's real part is ~1e-300 of its modulus.
    """
    pair = lam[:, 0].imag != 0
    # the dominant root: either one of a complex pair; the more negative of real roots
    modulus = np.where(pair, np.sqrt(np.abs(a_x)), -lam[:, 1].real)
    twice = 2.0 * modulus
    c = np.where(pair, np.maximum(a_v / twice, -1.0), -1.0)
    if degree == 2:
        # u = (−c)^{1/3}; where c is subnormal or 0 (ζ ≲ 1e-308) from ∛|a_v|/∛(2|λ|)
        u = np.where(
            c < -_TINY, np.cbrt(-c), np.minimum(np.cbrt(np.abs(a_v)) / np.cbrt(twice), 1.0)
        )
        sigma = np.where(pair, _rk2_ray_scaled_root(u * u), _RK2_REAL_AXIS_LIMIT)
        return (u / modulus) * sigma, np.ones(pair.shape, dtype=bool)
    tau, converged = _rk4_ray_root(c)
    return tau / modulus, converged
