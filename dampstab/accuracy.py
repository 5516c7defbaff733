"""How an integrator's step compares with the exact propagator ``e^{Ah}``.

:func:`analyze_step` turns the amplification matrix of a method (its principal
roots ``g``) into accuracy metrics and the regime of the discrete solution;
:func:`max_stable_step` gives the largest stable step, from closed forms where
they exist and from a vectorized boundary search elsewhere. The roots themselves,
per kind of step, are computed in :mod:`dampstab._amplification_roots`.

Conventions
-----------
* **Principal roots.** The two roots of G that continue ``e^{λ₁h}``,
  ``e^{λ₂h}`` from ``h = 0``. Runge–Kutta-type methods (``G = R(hA)``) have
  them exactly as ``R(λh)``, evaluated at the accurately computed eigenvalues;
  BDF2 from its characteristic equation (see
  :meth:`dampstab.integrators.BDF2.multistep_roots`); other two-state methods
  have only these two roots; for HHT and generalized-α (k = 3) the roots are
  followed from ``ω h = 1e-3`` up to the step by numerical continuation
  (geometric steps of 2 %, each root matched to its secant prediction, so
  that two real roots passing through each other are not swapped). They are ordered like
  :func:`dampstab.regimes.eigenvalues`: positive imaginary part first for a
  complex pair, larger first for a real pair; ``principal[..., i]`` is compared
  with ``exact[..., i] = e^{λ_i h}``.
* **Equivalent continuous system.** ``s = ln(g)/h`` (principal branch). When
  the principal roots are a complex-conjugate pair or two non-negative reals,
  the continuous system with eigenvalues ``s₁, s₂`` is real:
  ``ā_v = s₁ + s₂``, ``ā_x = −s₁s₂``, and its exact propagator is the step.
  ``numerical_frequency`` ``ω̄ = √(s₁s₂)`` and ``numerical_damping_ratio``
  ``ζ̄ = −(s₁ + s₂)/(2ω̄)``, i.e. ``ω̄ = |s|``, ``ζ̄ = −Re s/|s|`` for a complex
  pair; for the exact propagator they return ``ω_n`` and ``ζ`` in every
  regime. ``numerical_regime`` is :func:`dampstab.regimes.classify` of that
  system. ``ln g`` is determined modulo ``2πi``: a damped frequency above the
  Nyquist frequency ``π/h`` is reported as its alias.
* **No real equivalent.** A negative real principal root (the discrete solution
  flips sign every step: ringing at the step frequency) or a non-conjugate
  complex pair (BDF2 on a stiff real root) has no real continuous
  counterpart. Then ``numerical_regime`` is :data:`STEP_RINGING` (−1, label
  ``"step-ringing"``), ``rings_at_step_frequency`` is True,
  ``regime_preserved`` False, and ``ω̄``, ``ζ̄`` come from ``s`` of the
  principal root of larger modulus.
* **Roots from g − 1.** At small steps ``g = 1 + O(h)`` rounds to 1, and the
  pair then looks like a defective double root at 1. Every method therefore
  works with ``w = g − 1`` computed without that cancellation:
  ``R(z) − 1`` (Runge–Kutta type, from the stability polynomial without its
  constant term), BDF2's principal root minus 1 in closed form, and for the
  Newmark family, the symplectic Euler variants, HHT and generalized-α the
  characteristic polynomial of ``G̃ − I`` in ``w``, whose coefficients are
  exact linear forms in ``(1, p, q)`` (derived from the step with sympy,
  :meth:`~dampstab.integrators.Integrator.increment_polynomial`). Then
  ``ln|g|`` is ``log1p``-accurate and ``s = ln(g)/h`` gives ``ω̄``, ``ζ̄`` to
  full relative accuracy at ``ωh = 1e-16`` as at ``ωh = 1``.
* **Stability.** ρ ≤ 1 with every unit-modulus root simple; a double root on
  the unit circle (central difference at ``ωh = 2``, any method on the free
  system) is unstable. It is decided without rounding the roots to the circle:
  Runge–Kutta-type methods from ``|R(z)|² − 1`` in a cancellation-free form
  (for explicit RK the ray polynomial, so RK4 undamped is stable and Heun
  undamped unstable at every small step, as :func:`max_stable_step` says);
  BDF2 from ``ln|g|`` with its rounding tolerance; the k = 2 matrix methods
  from the Jury conditions on ``g² − Tg + D`` evaluated as compensated exact
  linear forms (a near-double pair, known only to ~√eps, cannot flip the
  verdict; one ulp either side of ``ωh = 2`` is decided exactly); k = 3 from
  the Jury conditions on the cubic (the simple-root test only for the free
  system), which the numeric boundary search evaluates cheaply. So every
  ``h`` in ``(0, max_stable_step)`` is stable (a test checks random damped
  systems from ``1e-15 h_max`` up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._amplification_roots import (
    _EPS,
    MAX_CONTINUATION_SOLVES,
    _quadratic_roots,
    _Spectrum,
    _spectrum,
)
from dampstab._validation import finite_arrays
from dampstab.integrators import Integrator, dimensionless_step, get, numeric
from dampstab.regimes import DEFAULT_CRITICAL_RTOL, Regime, classify, eigenvalues

__all__ = [
    "MAX_CONTINUATION_SOLVES",
    "STEP_RINGING",
    "StepAnalysis",
    "analyze_matrix",
    "analyze_step",
    "max_stable_step",
    "regime_label",
    "search_max_stable_step",
]

#: ``numerical_regime`` code when no real continuous system has the step as its
#: exact propagator (a negative real or non-conjugate principal root).
STEP_RINGING: int = -1


def regime_label(code: int) -> str:
    """The label of a ``numerical_regime`` code (a Regime value or :data:`STEP_RINGING`).

    >>> regime_label(-1), regime_label(4)
    ('step-ringing', 'critically-damped')
    """
    return "step-ringing" if int(code) == STEP_RINGING else Regime(int(code)).label


@dataclass(frozen=True)
class StepAnalysis:
    """One step of an integrator against the exact propagator; arrays of shape (...).

    Attributes
    ----------
    method : str
        The integrator's registry name.
    h : ndarray, shape (...)
        The steps.
    principal : ndarray of complex, shape (..., 2)
        The two principal roots ``g`` of G.
    exact : ndarray of complex, shape (..., 2)
        ``e^{λh}`` for the same slots (may underflow to 0 for stiff roots).
    spectral_radius : ndarray, shape (...)
        Largest modulus over all k roots, spurious included.
    stable : ndarray of bool, shape (...)
        ρ ≤ 1 with every unit-modulus root simple.
    amplitude_error : ndarray, shape (..., 2)
        ``|g|/|e^{λh}| − 1``, computed as ``expm1(ln|g| − Re λh)`` (no underflow
        of ``e^{λh}``; ``inf`` only when the true ratio overflows).
    phase_error : ndarray, shape (..., 2)
        ``arg g − Im λh`` wrapped to ``(−π, π]`` (radians per step).
    numerical_frequency : ndarray, shape (...)
        ``ω̄`` (rad per unit time), see the module conventions.
    numerical_damping_ratio : ndarray, shape (...)
        ``ζ̄``.
    period_error : ndarray, shape (...)
        ``(T̄ − T)/T = ω_d/ω̄_d − 1`` with the damped frequencies
        ``ω_d = |Im λ|`` and ``ω̄_d = |Im s|``. When neither oscillates it is 0
        (both periods infinite); ``−1`` when only the step oscillates; ``inf``
        when only the exact solution does.
    numerical_regime : ndarray of int8, shape (...)
        A :class:`~dampstab.regimes.Regime` value of the equivalent continuous
        system, or :data:`STEP_RINGING` (−1).
    regime_preserved : ndarray of bool, shape (...)
        ``numerical_regime == exact_regime``.
    exact_regime : ndarray of int8, shape (...)
        :func:`~dampstab.regimes.classify` of the system.
    rings_at_step_frequency : ndarray of bool, shape (...)
        ``numerical_regime == STEP_RINGING``.
    equivalent_a_x, equivalent_a_v : ndarray, shape (...)
        ``ā_x = −s₁s₂``, ``ā_v = s₁ + s₂`` of the equivalent system (NaN when
        there is none).
    """

    method: str
    h: NDArray[np.float64]
    principal: NDArray[np.complex128]
    exact: NDArray[np.complex128]
    spectral_radius: NDArray[np.float64]
    stable: NDArray[np.bool_]
    amplitude_error: NDArray[np.float64]
    phase_error: NDArray[np.float64]
    numerical_frequency: NDArray[np.float64]
    numerical_damping_ratio: NDArray[np.float64]
    period_error: NDArray[np.float64]
    numerical_regime: NDArray[np.int8]
    regime_preserved: NDArray[np.bool_]
    exact_regime: NDArray[np.int8]
    rings_at_step_frequency: NDArray[np.bool_]
    equivalent_a_x: NDArray[np.float64]
    equivalent_a_v: NDArray[np.float64]

    def as_dict(self) -> dict[str, Any]:
        """The fields as a dict; regimes as labels (for JSON)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("numerical_regime", "exact_regime"):
            codes = np.asarray(out[key])
            labels = np.vectorize(regime_label, otypes=[object])(codes) if codes.size else codes
            out[key] = labels.tolist() if codes.ndim else str(labels)
        return out


# ---------------------------------------------------------------- metrics


def _metrics(
    method: str,
    h: NDArray[np.float64],
    z: NDArray[np.complex128],
    spectrum: _Spectrum,
    exact_regime: NDArray[np.int8],
) -> StepAnalysis:
    g = spectrum.principal
    with np.errstate(all="ignore"):
        exact = np.exp(z)
        modulus = np.abs(g)
        log_g = np.log(np.where(g == 0, 1.0, g)) + np.where(g == 0, -np.inf, 0.0)
        if spectrum.log_modulus is None:
            # a root on the unit circle to rounding is on it: no spurious growth or decay
            on_circle = np.abs(modulus - 1.0) <= spectrum.tolerance
            log_modulus = np.log(modulus)
        else:
            # ln|g| from g − 1 (log1p): accurate at steps where g rounds to 1
            log_modulus = np.where(g == 0, -np.inf, spectrum.log_modulus)
            on_circle = np.abs(log_modulus) <= spectrum.tolerance
            log_modulus = np.where(on_circle, 0.0, log_modulus)
            log_g = log_modulus + 1j * np.angle(g)
        log_g = np.where(on_circle, 1j * log_g.imag, log_g)
        amplitude_error = np.expm1(log_modulus - z.real)
        amplitude_error = np.where(modulus == 0, -1.0, amplitude_error)
        phase_error = np.remainder(np.angle(g) - z.imag + np.pi, 2.0 * np.pi) - np.pi
        phase_error = np.where(phase_error == -np.pi, np.pi, phase_error)

        is_real = g.imag == 0
        conjugate = ~is_real[..., 0] & (
            np.abs(g[..., 0] - np.conj(g[..., 1])) <= 8.0 * _EPS * modulus[..., 0]
        )
        real_pair = np.all(is_real & (g.real >= 0), axis=-1)
        equivalent = (conjugate | real_pair) & np.all(np.isfinite(g), axis=-1)
        ringing = ~equivalent

        l1, l2 = log_g[..., 0], log_g[..., 1]
        l2 = np.where(conjugate, np.conj(l1), l2)
        # the dimensionless equivalent system: ā_v h = l1 + l2, ā_x h² = −l1 l2
        bv = (l1 + l2).real
        bx = -(l1 * l2).real
        has_zero = np.any(g == 0, axis=-1) & equivalent
        finite = equivalent & ~has_zero & np.isfinite(bx) & np.isfinite(bv)
        regime = np.full(h.shape, STEP_RINGING, dtype=np.int8)
        if np.any(finite):
            regime[finite] = np.asarray(classify(bx[finite], bv[finite]), dtype=np.int8)
        if spectrum.discriminant is not None:
            # the sign of the equivalent system's discriminant (l₁ − l₂)² is that of the
            # pair's discriminant in w = g − 1, which is computed without the cancellation
            # of the near-double roots themselves (known only to ~√(eps|g|)); critical
            # within the rtol classify uses for the exact system
            disc, disc_size = spectrum.discriminant
            by_disc = np.where(
                np.abs(disc) <= DEFAULT_CRITICAL_RTOL * disc_size,
                Regime.CRITICAL,
                np.where(disc < 0, Regime.UNDERDAMPED, Regime.OVERDAMPED),
            ).astype(np.int8)
            damped = (
                finite
                & np.isin(regime, (Regime.UNDERDAMPED, Regime.CRITICAL, Regime.OVERDAMPED))
                & (bx < 0)
                & ~np.isnan(disc)
            )
            regime = np.where(damped, by_disc, regime).astype(np.int8)
        # g = 0: an infinitely fast decaying root (s = −∞)
        other = np.where(g[..., 0] == 0, g[..., 1], g[..., 0]).real
        zero_regime = np.where(
            np.all(g == 0, axis=-1),
            Regime.CRITICAL,
            np.where(other > 1, Regime.ILL_POSED, Regime.OVERDAMPED),
        ).astype(np.int8)
        regime = np.where(has_zero, zero_regime, regime).astype(np.int8)

        # ω̄ h = √(l1 l2), ζ̄ = −(l1 + l2)/(2 ω̄ h); the ringing case uses the dominant root
        dominant = np.where(modulus[..., 0] >= modulus[..., 1], l1, log_g[..., 1])
        conj_w = np.abs(l1)
        real_w = np.sqrt(np.abs(l1.real)) * np.sqrt(np.abs(l2.real))
        wh = np.where(ringing, np.abs(dominant), np.where(conjugate, conj_w, real_w))
        # −Re s/|s| = −cos(arg s), also where s is infinite (g overflowed: R(z) = ∞)
        dominant_zeta = np.where(
            np.isfinite(dominant), -dominant.real / np.abs(dominant), -np.cos(np.angle(dominant))
        )
        zeta = np.where(
            ringing,
            dominant_zeta,
            np.where(conjugate, -l1.real / conj_w, -0.5 * (l1.real + l2.real) / real_w),
        )
        zeta = np.where(has_zero, np.where(np.all(g == 0, axis=-1), 1.0, np.inf), zeta) + 0.0
        wh = np.where(has_zero, np.inf, wh)
        numerical_frequency = wh / h
        equivalent_a_x = np.where(equivalent & ~has_zero, bx / h / h, np.nan)
        equivalent_a_v = np.where(equivalent & ~has_zero, bv / h, np.nan)

        # oscillation as the regimes say (a near-critical pair with a tiny imaginary part is not)
        oscillating = (Regime.UNDAMPED, Regime.UNDERDAMPED)
        exact_damped = np.where(
            np.isin(exact_regime, oscillating) | (exact_regime == Regime.ILL_POSED),
            np.abs(z[..., 0].imag),
            0.0,
        )
        numerical_damped = np.where(
            ringing,
            np.abs(dominant.imag),
            np.where(
                np.isin(regime, oscillating) | (regime == Regime.ILL_POSED),
                np.where(conjugate, np.abs(l1.imag), 0.0),
                0.0,
            ),
        )
        period_error = np.where(
            (exact_damped > 0) & (numerical_damped > 0),
            exact_damped / np.where(numerical_damped > 0, numerical_damped, 1.0) - 1.0,
            np.where(exact_damped > 0, np.inf, np.where(numerical_damped > 0, -1.0, 0.0)),
        )
    return StepAnalysis(
        method=method,
        h=h,
        principal=g,
        exact=exact,
        spectral_radius=spectrum.spectral_radius,
        stable=spectrum.stable,
        amplitude_error=amplitude_error,
        phase_error=phase_error,
        numerical_frequency=numerical_frequency,
        numerical_damping_ratio=zeta,
        period_error=period_error,
        numerical_regime=regime,
        regime_preserved=regime == exact_regime,
        exact_regime=exact_regime,
        rings_at_step_frequency=ringing,
        equivalent_a_x=equivalent_a_x,
        equivalent_a_v=equivalent_a_v,
    )


def _exact_regime(a_x: NDArray[np.float64], a_v: NDArray[np.float64]) -> NDArray[np.int8]:
    return np.asarray(classify(a_x, a_v), dtype=np.int8).reshape(np.shape(a_x))


def analyze_step(
    method: str | Integrator, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> StepAnalysis:
    """Accuracy, stability and regime fidelity of one step of ``method``.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`dampstab.integrators.METHODS` or an integrator object.
    h : array_like, shape (...)
        Step sizes, > 0.
    a_x, a_v : array_like, shape (...)
        The systems ``x'' = a_x x + a_v v``; broadcast with ``h``.
    **params
        The integrator's parameters.

    Returns
    -------
    StepAnalysis
        Arrays of the broadcast shape (per-root fields with a trailing axis 2).
        See the module docstring for every convention.

    Notes
    -----
    **The numerical regime near critical damping.** A near-double pair of
    roots is determined from the matrix only to ``~√(eps|g|)``; classifying
    ``s = ln(g)/h`` from such roots made the regime a coin toss near ζ = 1
    (HHT at ζ = 1 read under-, over- and critically damped in turn as ``h``
    varied). The sign of the equivalent system's discriminant
    ``(ln g₁ − ln g₂)²`` is that of the pair's discriminant in ``w = g − 1``,
    ``Δ = b² − 4c`` of the monic ``w² + bw + c`` (k = 2: the method's
    quadratic; k = 3: the cubic with the spurious root deflated; both from
    exact linear-form coefficients and computed as in
    :func:`dampstab.regimes.discriminant`). The rule is that of
    :func:`~dampstab.regimes.classify` for the exact system, with the same
    ``rtol`` (:data:`~dampstab.regimes.DEFAULT_CRITICAL_RTOL`)::

        critical       if |Δ| ≤ rtol · (b² + 4|c|)
        under-damped   if Δ < 0,    over-damped if Δ > 0

    (for a positive real or conjugate principal pair; undamped, ill-posed and
    step-ringing are decided as before). At small ``ωh``, ``Δ ≈ h²(a_v² +
    4a_x)`` plus the method's splitting of the double root, which is of
    relative size ``O(ωh)`` (first-order and HHT/generalized-α at
    ``ρ∞ < 1``) or ``O((ωh)²)``: an exactly critical system stays critical
    while that splitting is below ``rtol`` (``ωh ≲ 1e-12`` resp. ``1e-6``)
    and reads over-damped above, monotonically in ``h``; ``period_error`` is
    0 in both (no oscillation). For Runge–Kutta-type methods and BDF2 the
    principal roots are ``R(λᵢh)`` of the accurately computed eigenvalues and
    ``classify`` of the equivalent system applies directly.

    **Extreme scales and undefined cases.** ``z = λh`` comes from the
    accurate eigenvalues; ``R(z)`` that overflows is reported as an infinite
    root with its phase (RK4: ``R(−1e300) = +∞``; then ``spectral_radius`` is
    inf, ``stable`` False, ``ζ̄ = −cos arg s``), never NaN. NaN remains only
    where a quantity is not defined in floating point: ``exact``/``phase_error``
    when ``|Im λh|`` overflows (the phase ``Im λh mod 2π`` of ``e^{λh}`` is
    not representable, e.g. ``h = 1e308``, ``a_x = −1e300``);
    ``equivalent_a_x``/``equivalent_a_v`` when there is no real equivalent
    system (documented above); and for the matrix methods (k = 2 Newmark
    family and symplectic Euler, HHT, generalized-α) when ``h²a_x`` or
    ``h a_v`` itself overflows (``ωh ≳ 1.3e154``): the step matrix is not
    representable, and ``principal``, ``spectral_radius`` and the metrics are
    NaN, ``stable`` False; likewise the roots of the implicit ``R(z)`` methods
    (trapezoidal, implicit midpoint) and BDF2 when ``λh`` itself overflows
    (``|λ|h > 1.8e308``; explicit Runge–Kutta then gives ``R = ∞`` as above).
    Small principal roots of a complex pair (``|g| ≪ 1``) are accurate to
    ``eps`` absolutely, small real ones relatively (from ``det G``).

    **Accuracy of the k = 3 roots at very large steps.** HHT and generalized-α
    take their roots from ``numpy.linalg.eigvals`` of the 3×3 step matrix. As
    ``ωh → ∞`` the characteristic polynomial of generalized-α tends to
    ``c(z)·Q(z)`` with ``c(z) = (1 − α_f)(z + ρ∞)`` and
    ``Q(z) = β(z + ρ∞)²`` -- a *triple* root at ``−ρ∞`` (HHT: a double
    root at ``−(1 + α)/(1 − α)``). At finite ``ωh`` the roots are
    ``z = −ρ∞ + w`` with ``w³ ≈ A(−ρ∞)/(p(1 − α_f)β)``,
    ``A(z) = ((1 − α_m)z + α_m)(z − 1)²``, ``p = −(ωh)²``: they sit only
    ``|w| ∝ (ωh)^{−2/3}`` apart. A perturbation ``ε`` of the matrix entries
    (rounding, ``ε ≈ eps``) moves such a cluster by ``ε^{1/3}`` (``ε^{1/2}``
    for HHT), so the computed roots carry an absolute error of about
    ``eps^{1/3} ≈ 6e-6`` once ``(ωh)^{−2/3}`` is that small. Measured against
    the exact roots (mpmath, exact rational parameters), generalized-α with
    ``ρ∞ = 0.8`` has a relative spectral-radius error of ~1e-12 at
    ``ωh = 1e4``, ~1e-9 at ``1e6``, 1.2e-6 at ``1e8``
    (``0.80000460`` against ``0.80000361``) and ~3e-6 at ``1e12``; with
    ``ρ∞ = 0`` (a cluster at 0) the *absolute* error is ~2e-7 at
    ``ωh = 1e8``, a few % of ρ. HHT's double root loses ``√eps``: ≲ 1e-7. No
    algorithm working from the floating-point matrix does better: the entries
    themselves are rounded, and even the rounding of ``α_m``, ``α_f``, ``β``,
    ``γ`` to doubles moves the exact radius at ``ωh = 1e8`` by 2.4e-7
    (relative). An accurate value needs the characteristic polynomial in the
    shifted variable ``w`` with the structural factor ``(z + ρ∞)³`` kept
    exact. ``stable`` is not affected (it comes from the Jury conditions on
    the polynomial's coefficients, and for ``ρ∞ < 1`` the cluster is well
    inside the unit circle); only the last digits of ``spectral_radius``, the
    principal roots and the metrics derived from them are.

    Examples
    --------
    >>> r = analyze_step("central_difference", 2.0, -1.0, 0.0)   # ωh = 2: defective −1
    >>> bool(r.stable), r.principal
    (False, array([-1.+0.j, -1.+0.j]))
    >>> r = analyze_step("trapezoidal", 0.1, -1.0, 0.0)
    >>> round(float(r.period_error), 6)                           # ≈ (ωh)²/12
    0.000833
    >>> analyze_step("trapezoidal", 1e8, -1.0, -2e6).rings_at_step_frequency.item()
    True
    """
    integrator = numeric(get(method, **params))
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
    ax, av = np.broadcast_to(ax, h_arr.shape), np.broadcast_to(av, h_arr.shape)
    with np.errstate(all="ignore"):
        z = eigenvalues(ax, av) * h_arr[..., None]
        spectrum = _spectrum(integrator, p, q, z)
    return _metrics(integrator.name, h_arr, z, spectrum, _exact_regime(ax, av))


def analyze_matrix(
    g: ArrayLike, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, *, name: str = "matrix"
) -> StepAnalysis:
    """:func:`analyze_step` for a given 2×2 step matrix on ``(x, v)``.

    Useful to analyze a propagator from elsewhere; the exact
    :func:`dampstab.regimes.propagator` gives back ``ω_n`` and ``ζ``.

    Parameters
    ----------
    g : array_like, shape (..., 2, 2)
    h, a_x, a_v : array_like, shape (...)

    Examples
    --------
    >>> from dampstab.regimes import propagator
    >>> r = analyze_matrix(propagator(-4.0, -2.0, 0.3), 0.3, -4.0, -2.0)
    >>> round(float(r.numerical_frequency), 12), round(float(r.numerical_damping_ratio), 12)
    (2.0, 0.5)
    """
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
    ax, av = np.broadcast_to(ax, h_arr.shape), np.broadcast_to(av, h_arr.shape)
    g_arr = np.asarray(g, dtype=float)
    with np.errstate(all="ignore"):
        # to the dimensionless state (x, h v)
        g_tilde = g_arr.copy()
        g_tilde[..., 0, 1] = g_arr[..., 0, 1] / h_arr
        g_tilde[..., 1, 0] = g_arr[..., 1, 0] * h_arr
        roots, double, tol = _quadratic_roots(g_tilde)
        rho = np.max(np.abs(roots), axis=-1)
        rho = np.where(np.isnan(rho), np.inf, rho)
        stable = (rho <= 1.0 + tol) & ~(double & (np.abs(roots[..., 0]) >= 1.0 - tol))
        z = eigenvalues(ax, av) * h_arr[..., None]
    return _metrics(
        name, h_arr, z, _Spectrum(roots, rho, stable, tol[..., None]), _exact_regime(ax, av)
    )


# ---------------------------------------------------------------- stability limits


def _systems(a_x: ArrayLike, a_v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
    return np.array(ax, dtype=float), np.array(av, dtype=float)


def _never_stable(ax: NDArray[np.float64], av: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Ill-posed or free, as :func:`~dampstab.regimes.classify` defines them."""
    return (ax > 0) | (av > 0) | ((ax == 0) & (av == 0))


def max_stable_step(
    method: str | Integrator, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> NDArray[np.float64] | float:
    """The largest ``h`` such that every step in ``(0, h)`` is stable.

    Parameters
    ----------
    method : str or Integrator
    a_x, a_v : array_like, shape (...)
        The systems; broadcast.
    **params
        The integrator's parameters.

    Returns
    -------
    ndarray, shape (...), or float
        ``inf`` where the method is unconditionally stable; ``0`` where no step
        is stable: ill-posed systems (a growing exact solution), the free system
        (its double root at 1 is defective for every ``h``, like the exact
        drift), or e.g. forward Euler and Heun on undamped ones.

    Notes
    -----
    Closed forms (documented on each integrator with their references) are
    used where they exist; they cost a few vectorized operations (a
    1000 × 1000 grid takes milliseconds). Every registered method has one
    (HHT and generalized-α: unconditionally stable, proved from the Jury
    conditions, see :meth:`dampstab.integrators.HHT.closed_form_max_stable_step`);
    :func:`search_max_stable_step` runs only for integrators without one.

    Heun, explicit midpoint and RK4 take the root of their ray polynomial
    directly (Cardano's formula, resp. one Newton step from a table; see
    :meth:`dampstab.integrators.ExplicitRungeKutta.closed_form_max_stable_step`),
    about fifty vectorized operations per system; other explicit Runge–Kutta
    tableaux scan that polynomial.

    At the limit itself the step may be unstable (central difference at
    ``ω h = 2`` has a defective double root −1); the limit is a supremum.

    Examples
    --------
    >>> max_stable_step("central_difference", -1.0, 0.0)
    2.0
    >>> round(max_stable_step("newmark_linear", -1.0, 0.0) / 3**0.5, 12)   # 2√3
    2.0
    >>> max_stable_step("trapezoidal", -1.0, -0.1), max_stable_step("forward_euler", -1.0, 0.0)
    (inf, 0.0)
    """
    integrator = numeric(get(method, **params))
    ax, av = _systems(a_x, a_v)
    out = np.zeros(ax.shape)
    well = ~_never_stable(ax, av)
    if np.all(well):
        well = np.ones(ax.shape, dtype=bool)
    if np.any(well):
        ax_well, av_well = (ax, av) if np.all(well) else (ax[well], av[well])
        with np.errstate(all="ignore"):
            closed = integrator.closed_form_max_stable_step(ax_well, av_well)
        closed = (
            np.full(int(np.count_nonzero(well)), np.nan)
            if closed is None
            else np.asarray(closed, dtype=float)
        )
        missing = np.isnan(closed)
        if np.any(missing):
            closed = closed.copy()
            closed[missing] = search_max_stable_step(integrator, ax_well[missing], av_well[missing])
        if np.all(well):
            out = np.broadcast_to(closed, ax.shape).astype(float)
        else:
            out[well] = closed
    return out if out.ndim else float(out)


def search_max_stable_step(
    method: str | Integrator,
    a_x: ArrayLike,
    a_v: ArrayLike,
    *,
    points_per_decade: int = 16,
    scan: tuple[float, float] = (1e-6, 1e8),
    **params: Any,
) -> NDArray[np.float64] | float:
    """Numeric stability boundary: log scan and bisection on the stability predicate.

    Parameters
    ----------
    method : str or Integrator
    a_x, a_v : array_like, shape (...)
    points_per_decade : int, optional
        Density of the scan (an unstable island narrower than one scan interval
        could be missed).
    scan : (float, float), optional
        The scan covers ``h`` from ``scan[0]/max|λ|`` to ``scan[1]/min|λ|``
        (non-zero λ); stable throughout means ``inf``.
    **params

    Returns
    -------
    ndarray, shape (...), or float
        The last stable ``h`` of the first stable → unstable transition, to
        about 4 ulps; ``0`` if unstable at the start of the scan (and for
        ill-posed or free systems).

    Notes
    -----
    Fully vectorized: the loop runs over scan points and bisection steps, never
    over systems; resolved systems leave the working set. Used for the cases
    without a closed form and, in the tests, to check every closed form.
    """
    integrator = numeric(get(method, **params))
    ax, av = _systems(a_x, a_v)
    flat_x, flat_v = ax.reshape(-1), av.reshape(-1)
    out = np.zeros(flat_x.shape)
    index = np.flatnonzero(~_never_stable(flat_x, flat_v))
    if index.size:
        lam = eigenvalues(flat_x[index], flat_v[index])
        modulus = np.abs(lam)
        nu_max = np.max(modulus, axis=-1)
        nu_min = np.where(np.min(modulus, axis=-1) > 0, np.min(modulus, axis=-1), nu_max)
        log_lo = np.log(scan[0] / nu_max)
        log_hi = np.log(scan[1] / nu_min)
        n_points = (
            int(math.ceil(points_per_decade * float(np.max(log_hi - log_lo)) / math.log(10))) + 1
        )
        lower = np.full(index.size, np.nan)
        upper = np.full(index.size, np.nan)
        resolved = np.zeros(index.size, dtype=bool)
        previous = np.full(index.size, np.nan)
        active = np.arange(index.size)

        def stable_at(h: NDArray[np.float64], sel: NDArray[np.intp]) -> NDArray[np.bool_]:
            with np.errstate(all="ignore"):
                x, v = flat_x[index[sel]], flat_v[index[sel]]
                p = (h * x) * h
                q = h * v
                return _spectrum(integrator, p, q, lam[sel] * h[:, None], continuation=False).stable

        for j in range(n_points):
            if active.size == 0:
                break
            h = np.exp(
                log_lo[active] + (log_hi[active] - log_lo[active]) * (j / max(n_points - 1, 1))
            )
            ok = stable_at(h, active)
            fail = ~ok
            lower[active[fail]] = previous[active[fail]]
            upper[active[fail]] = h[fail]
            resolved[active[fail]] = True
            previous[active] = h
            active = active[ok]
        out_local = np.full(index.size, np.inf)
        bracket = np.flatnonzero(resolved & np.isfinite(lower))
        out_local[resolved & ~np.isfinite(lower)] = 0.0
        lo, hi = lower[bracket], upper[bracket]
        for _ in range(200):
            mid = np.sqrt(lo) * np.sqrt(hi)
            moving = (mid > lo) & (mid < hi)
            if not np.any(moving):
                break
            ok = stable_at(mid, bracket)
            lo = np.where(ok, mid, lo)
            hi = np.where(ok, hi, mid)
        out_local[bracket] = lo
        out[index] = out_local
    out = out.reshape(ax.shape)
    return out if out.ndim else float(out)
