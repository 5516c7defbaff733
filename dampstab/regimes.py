"""Numeric core: the linearized 2×2 system ``x'' = a_x x + a_v v``.

The system matrix is ``A = [[0, 1], [a_x, a_v]]`` with eigenvalues

    λ = (a_v ± √(a_v² + 4 a_x)) / 2.

Everything here is vectorized over broadcastable arrays of ``a_x`` and ``a_v``,
uses numpy only (never sympy or matplotlib), and is accurate at every scale:

* ``a_x`` and ``a_v`` are rescaled by a power of two (``a_x → a_x/4^k``,
  ``a_v → a_v/2^k``, i.e. time measured in units of ``2^-k``), which is exact and
  keeps ``a_v²`` from overflowing or underflowing;
* the discriminant ``a_v² + 4 a_x`` is computed with an error-free square
  (Veltkamp/Dekker splitting), as in Kahan's accurate discriminant, so its sign
  -- which decides the regime -- and the damped frequency are right even a few
  ulps from critical damping;
* the larger-magnitude root comes from the formula and the other from
  ``λ1·λ2 = −a_x``, so nothing cancels when ``|a_x| ≪ a_v²``.

References
----------
.. [1] W. Kahan, "On the Cost of Floating-Point Computation Without Extra-Precise
   Arithmetic", 2004. https://people.eecs.berkeley.edu/~wkahan/Qdrtcs.pdf
.. [2] T. J. Dekker, "A floating-point technique for extending the available
   precision", Numer. Math. 18 (1971) 224-242.
.. [3] C. Moler and C. Van Loan, "Nineteen dubious ways to compute the exponential
   of a matrix, twenty-five years later", SIAM Review 45 (2003) 3-49.
"""

from __future__ import annotations

import enum
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab import _kernels
from dampstab._validation import (
    InvalidParameterError,
    as_finite_array,
    broadcast_named,
    check_positive,
    finite_arrays,
)

__all__ = [
    "DEFAULT_CRITICAL_RTOL",
    "Regime",
    "Spectrum",
    "classify",
    "damping_ratio",
    "discriminant",
    "eigenvalues",
    "from_mkc",
    "from_statespace",
    "natural_frequency",
    "propagator",
    "spectrum",
    "to_statespace",
]

#: Default relative tolerance of :func:`classify` for "critically damped":
#: ``|a_v² + 4a_x| ≤ rtol · (a_v² + 4|a_x|)``, i.e. ``|ζ − 1| ≲ rtol`` near ζ = 1.
#: ``c = 2√(km)`` evaluated in floating point misses ζ = 1 by a few ulps (≈ 1e-15),
#: well inside; ζ = 1 ± 1e-9 is far outside.
DEFAULT_CRITICAL_RTOL: float = 1e-12

_SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp's constant for float64


class Regime(enum.IntEnum):
    """The regime of ``x'' = a_x x + a_v v``.

    Each member has a ``.label``:

    ============  ===================  =============================================
    member        label                condition
    ============  ===================  =============================================
    ILL_POSED     "ill-posed"          a_x > 0 or a_v > 0 (a growing solution)
    FREE          "free"               a_x = a_v = 0 (drift x0 + v0·t)
    UNDAMPED      "undamped"           a_v = 0, a_x < 0
    UNDERDAMPED   "under-damped"       a_v < 0, a_v² + 4a_x < 0
    CRITICAL      "critically-damped"  a_v < 0, a_x < 0, a_v² + 4a_x ≈ 0
    OVERDAMPED    "over-damped"        a_v < 0, a_v² + 4a_x > 0 (incl. a_x = 0)
    ============  ===================  =============================================

    Examples
    --------
    >>> Regime.CRITICAL.label
    'critically-damped'
    >>> Regime.from_label("over-damped")
    <Regime.OVERDAMPED: 5>
    """

    label: str

    def __new__(cls, value: int, label: str) -> Regime:
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj.label = label
        return obj

    ILL_POSED = 0, "ill-posed"
    FREE = 1, "free"
    UNDAMPED = 2, "undamped"
    UNDERDAMPED = 3, "under-damped"
    CRITICAL = 4, "critically-damped"
    OVERDAMPED = 5, "over-damped"

    @classmethod
    def from_label(cls, label: str) -> Regime:
        """The member whose ``.label`` is ``label``."""
        for member in cls:
            if member.label == label:
                return member
        raise InvalidParameterError(
            f"unknown regime label {label!r}; choose one of: {', '.join(m.label for m in cls)}"
        )

    def __str__(self) -> str:
        return self.label


def _refuse_systems(**values: Any) -> None:
    """A python-control system is not a pair: only :func:`from_statespace` converts one."""
    for name, value in values.items():
        if type(value).__module__.split(".")[0] == "control":
            raise InvalidParameterError(
                f"{name} is a control.{type(value).__name__}, not a number: convert the "
                "system with dampstab.from_statespace(sys), which returns (a_x, a_v)"
            )


def _pair(a_x: ArrayLike, a_v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    _refuse_systems(a_x=a_x, a_v=a_v)
    ax, av = finite_arrays(a_x=a_x, a_v=a_v)
    return ax, av


def _scaled(
    ax: NDArray[np.float64], av: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Rescale exactly by a power of two so that max(|a_v|, √|a_x|) lies in [0.5, 1)."""
    magnitude = np.maximum(np.abs(av), np.sqrt(np.abs(ax)))
    _, k = np.frexp(magnitude)  # magnitude = f·2^k with f in [0.5, 1); k = 0 for 0
    k = k.astype(np.int64)
    return np.ldexp(ax, -2 * k), np.ldexp(av, -k), k


def _square_error_free(a: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``a² = p + e`` exactly (Dekker 1971), for |a| ≤ 1 so the split cannot overflow."""
    p = a * a
    t = _SPLITTER * a
    hi = t - (t - a)
    lo = a - hi
    e = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo
    return p, e


def _scaled_discriminant(
    ax_s: NDArray[np.float64], av_s: NDArray[np.float64]
) -> NDArray[np.float64]:
    # Kahan: with a_v² = p + e exactly and 4a_x exact, p + 4a_x is exact whenever it
    # cancels (Sterbenz), so d is accurate to a few ulps of its own size.
    p, e = _square_error_free(av_s)
    return (p + 4.0 * ax_s) + e


def discriminant(a_x: ArrayLike, a_v: ArrayLike) -> NDArray[np.float64] | float:
    """The discriminant ``a_v² + 4 a_x``, computed without cancellation.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)
        Stiffness and damping coefficients per unit mass.

    Returns
    -------
    ndarray, shape (...)
        ``a_v² + 4 a_x``, accurate to a few ulps of its own magnitude (not of
        ``a_v²``); ``inf`` only where the true value exceeds the float range.

    Notes
    -----
    The inputs are scaled by a power of two, the square is formed error-free by
    Veltkamp/Dekker splitting, and the result scaled back (Kahan [1]_).

    References
    ----------
    .. [1] W. Kahan, "On the Cost of Floating-Point Computation Without
       Extra-Precise Arithmetic", 2004.

    Examples
    --------
    >>> a_v = 1.0 + 2.0**-30          # a_v² = 1 + 2^-29 + 2^-60 exactly
    >>> float(discriminant(-0.25 * (1 + 2.0**-29), a_v)) == 2.0**-60
    True
    """
    ax, av = _pair(a_x, a_v)
    ax_s, av_s, k = _scaled(ax, av)
    with np.errstate(over="ignore"):
        d = np.ldexp(_scaled_discriminant(ax_s, av_s), 2 * k)
    return d if d.ndim else float(d)


def _checked_out(
    out: Any, a_x: ArrayLike, a_v: ArrayLike, dtype: Any, trailing: tuple[int, ...] = ()
) -> NDArray[Any] | None:
    """``out``'s plain-ndarray view, if it is a writeable array of ``dtype`` and the broadcast
    shape (+ trailing) that shares no memory with an input; else InvalidParameterError."""
    if out is None:
        return None
    try:
        shape = np.broadcast_shapes(np.shape(a_x), np.shape(a_v)) + trailing
    except ValueError:
        _pair(a_x, a_v)  # raises InvalidParameterError, naming the argument(s)
        raise
    if not isinstance(out, np.ndarray):
        raise InvalidParameterError(f"out must be a numpy array, got {type(out).__name__}")
    for given, name in ((a_x, "a_x"), (a_v, "a_v")):
        # the kernels read the inputs while they write out: an overlap would change the result
        if isinstance(given, np.ndarray) and _overlap(out, given):
            raise InvalidParameterError(f"out must not share memory with {name}")
    if out.dtype != dtype or out.shape != shape:
        raise InvalidParameterError(
            f"out must be an array of {np.dtype(dtype)} with shape {shape}, "
            f"got {out.dtype} with shape {out.shape}"
        )
    if not out.flags.writeable:
        raise InvalidParameterError("out must be writeable")
    # an ndarray subclass (np.matrix stays 2-D when reshaped; masked arrays) is written
    # through its plain-ndarray view: the same memory, in the layout the kernels expect
    return out.view(np.ndarray)


def _overlap(a: NDArray[Any], b: NDArray[Any]) -> bool:
    """Whether two arrays share memory (exactly; an undecidably hard case counts as yes)."""
    try:
        return bool(np.shares_memory(a, b, max_work=10_000))
    except np.exceptions.TooHardError:
        return True


def classify(
    a_x: ArrayLike,
    a_v: ArrayLike,
    rtol: float = DEFAULT_CRITICAL_RTOL,
    *,
    out: NDArray[np.int8] | None = None,
) -> Regime | NDArray[np.int8]:
    """Classify the regime of ``x'' = a_x x + a_v v``.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)
        ``a_x = F_x/m`` and ``a_v = F_v/m``; broadcast against each other.
    rtol : float, optional
        Relative tolerance for critical damping (see Notes). ``rtol = 0`` asks for
        the exact sign of the discriminant. Default :data:`DEFAULT_CRITICAL_RTOL`.
    out : ndarray of int8, shape (...), optional
        Where to write the result (the broadcast shape of the inputs; it must not
        overlap them). Reusing one array across calls saves the allocation and the
        page faults of a fresh result. Its contents are unspecified after an error.

    Returns
    -------
    Regime or ndarray of int8, shape (...)
        A :class:`Regime` for scalar inputs (unless ``out`` is given), otherwise an
        int8 array of Regime values (``out`` itself if given).

    Raises
    ------
    InvalidParameterError
        If an input is NaN or infinite, the inputs do not broadcast, ``rtol`` is
        negative or not finite, or ``out`` has the wrong type, dtype or shape, is
        read-only or shares memory with an input.

    Notes
    -----
    In order: ill-posed if ``a_x > 0`` or ``a_v > 0``; free if ``a_x = a_v = 0``;
    undamped if ``a_v = 0``; over-damped if ``a_x = 0`` (eigenvalues 0 and a_v).
    Otherwise, with the accurate discriminant ``d = a_v² + 4a_x``, critical when

        |d| ≤ rtol · (a_v² + 4|a_x|),

    which near ζ = 1 reads ``|ζ − 1| ≲ rtol`` (since ``d/(a_v² + 4|a_x|) =
    (ζ² − 1)/(ζ² + 1)``); else under-damped for ``d < 0`` and over-damped for
    ``d > 0``. The test is scale-invariant (time rescaling ``a_x → s²a_x``,
    ``a_v → s a_v`` keeps the regime) and valid over the whole float range.

    With numba installed, float64 arrays of 4096 elements or more take one fused
    pass (:mod:`dampstab._kernels`; 35-70× the numpy path at 10⁶-10⁷ pairs, once a
    process has sent 2²³ elements through numpy, which repays numba's import), split
    over :func:`dampstab.get_num_threads` threads from 2²⁰ elements per thread: the
    same regimes.

    Examples
    --------
    >>> classify(-4.0, -4.0)
    <Regime.CRITICAL: 4>
    >>> classify(-4.0, -10.0).label
    'over-damped'
    >>> classify([-1.0, 1.0, 0.0], [-0.1, 0.0, 0.0])
    array([3, 0, 1], dtype=int8)
    """
    rtol_arr = as_finite_array(rtol, "rtol")
    if rtol_arr.ndim or rtol_arr < 0:
        raise InvalidParameterError(f"rtol must be a scalar >= 0, got {rtol!r}")
    # Large float64 arrays with numba installed: one fused pass, validation included,
    # the same result as this function's numpy path (dampstab._kernels, tests/test_kernels.py).
    target = _checked_out(out, a_x, a_v, np.int8)
    fused = _kernels.try_classify(a_x, a_v, float(rtol_arr), target)
    if fused is not None:
        return out if out is not None else fused
    ax, av = _pair(a_x, a_v)
    ax_s, av_s, _ = _scaled(ax, av)
    d = _scaled_discriminant(ax_s, av_s)
    scale = av_s * av_s + 4.0 * np.abs(ax_s)
    result = np.where(d < 0, np.int8(Regime.UNDERDAMPED), np.int8(Regime.OVERDAMPED))
    result = np.where(np.abs(d) <= float(rtol_arr) * scale, np.int8(Regime.CRITICAL), result)
    result = np.where(ax == 0, np.int8(Regime.OVERDAMPED), result)
    result = np.where(av == 0, np.int8(Regime.UNDAMPED), result)
    result = np.where((ax == 0) & (av == 0), np.int8(Regime.FREE), result)
    result = np.where((ax > 0) | (av > 0), np.int8(Regime.ILL_POSED), result).astype(np.int8)
    if target is not None:
        target[...] = result
        return out
    if result.ndim == 0:
        return Regime(int(result))
    return result


def _eigen_parts(
    ax: NDArray[np.float64], av: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Return (re1, re2, im, real) with λ1 = re1 + i·im, λ2 = re2 − i·im.

    For real roots (``real``) λ1 ≥ λ2 and im = 0; for complex roots re1 = re2 = a_v/2.
    """
    ax_s, av_s, k = _scaled(ax, av)
    d = _scaled_discriminant(ax_s, av_s)
    real = d >= 0
    sq = np.sqrt(np.abs(d))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        # the larger-magnitude real root, with no cancellation
        big = 0.5 * np.where(av_s < 0, av_s - sq, av_s + sq)
        # the other from λ1·λ2 = −a_x, dividing the *unscaled* a_x to avoid underflow of ax_s
        # (−a_x·2^−k)/λ̃_big is already in the original units: λ_small = −a_x/(2^k·λ̃_big)
        small = np.where(big != 0, (-np.ldexp(ax, -k)) / np.where(big != 0, big, 1.0), 0.0)
        big = np.ldexp(big, k)
    # a complex pair's real part is a_v/2, halved in the original units: the scaled a_v is
    # subnormal (and has lost bits) when |a_v| is below 2^-1022 of the scale √|a_x|
    re1 = np.where(real, np.maximum(big, small), 0.5 * av)
    re2 = np.where(real, np.minimum(big, small), 0.5 * av)
    im = np.where(real, 0.0, np.ldexp(0.5 * sq, k))
    return re1, re2, im, real


def eigenvalues(
    a_x: ArrayLike, a_v: ArrayLike, *, out: NDArray[np.complex128] | None = None
) -> NDArray[np.complex128]:
    """Eigenvalues of ``[[0, 1], [a_x, a_v]]``, accurate at every scale.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)
        Broadcast against each other.
    out : ndarray of complex128, shape (..., 2), optional
        Where to write the result, as in :func:`classify`.

    Returns
    -------
    ndarray of complex, shape (..., 2)
        ``λ1, λ2 = (a_v ± √(a_v² + 4a_x))/2``. For real roots ``λ1 ≥ λ2``; for a
        complex pair ``Im λ1 > 0``. Where ``a_v² + 4a_x`` is exactly zero the root
        is double and real (no imaginary part, no split).

    Notes
    -----
    Accurate to a few ulps at every scale: the inputs are rescaled by a power of
    two, the discriminant is computed error-free (Kahan), the larger-magnitude
    root comes from the formula and the smaller from ``λ1·λ2 = −a_x``. Compare
    LAPACK, whose eigenvalues of an exactly critical matrix are split by about
    ``√eps`` or come back complex. Large float64 arrays take the fused pass
    described in :func:`classify`, with the same result to a few ulps.

    Examples
    --------
    >>> eigenvalues(-4.0, -4.0)
    array([-2.+0.j, -2.+0.j])
    >>> eigenvalues(-1e-20, -1.0)          # no cancellation in the slow root
    array([-1.e-20+0.j, -1.e+00+0.j])
    >>> eigenvalues(-1e300, -1e200)        # a_v² would overflow
    array([-1.e+100+0.j, -1.e+200+0.j])
    """
    target = _checked_out(out, a_x, a_v, np.complex128, (2,))
    fused = _kernels.try_eigenvalues(a_x, a_v, target)  # see classify
    if fused is not None:
        return out if out is not None else fused
    ax, av = _pair(a_x, a_v)
    re1, re2, im, _ = _eigen_parts(ax, av)
    result = target if target is not None else np.empty(ax.shape + (2,), dtype=np.complex128)
    result[..., 0] = re1 + 1j * im
    result[..., 1] = re2 - 1j * im
    return out if out is not None else result


class Spectrum(NamedTuple):
    """The regime and the eigenvalues of ``[[0, 1], [a_x, a_v]]``, from :func:`spectrum`.

    A named tuple: ``regime, lam = spectrum(a_x, a_v)`` unpacks it.

    Attributes
    ----------
    regime : Regime or ndarray of int8, shape (...)
        As returned by :func:`classify`.
    eigenvalues : ndarray of complex128, shape (..., 2)
        As returned by :func:`eigenvalues`.
    """

    regime: Regime | NDArray[np.int8]
    eigenvalues: NDArray[np.complex128]


def spectrum(
    a_x: ArrayLike,
    a_v: ArrayLike,
    rtol: float = DEFAULT_CRITICAL_RTOL,
    *,
    out: tuple[NDArray[np.int8] | None, NDArray[np.complex128] | None] | None = None,
) -> Spectrum:
    """The regime and the eigenvalues of ``x'' = a_x x + a_v v`` in one call.

    The values of :func:`classify` and :func:`eigenvalues` called one after the
    other.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)
        Broadcast against each other.
    rtol : float, optional
        The critical-damping tolerance of :func:`classify`.
    out : tuple of (ndarray of int8, shape (...), ndarray of complex128, shape (..., 2)), optional
        Where to write the regimes and the eigenvalues, as the ``out`` of
        :func:`classify` and :func:`eigenvalues`; either entry may be None (a
        fresh array). The two must not share memory with each other or with an
        input.

    Returns
    -------
    Spectrum
        ``(regime, eigenvalues)``; ``regime`` is a :class:`Regime` for scalar
        inputs (unless ``out`` gives its array).

    Raises
    ------
    InvalidParameterError
        As :func:`classify` and :func:`eigenvalues` do, or if ``out`` is not a pair
        or its two arrays overlap. The contents of ``out`` are unspecified after
        an error (a non-finite entry is found in the pass that writes them).

    Notes
    -----
    It is the two calls, validated first. (A numba kernel computing both in one pass
    over the inputs was 1.17-1.35× the two calls' kernels at 10⁶-10⁷ pairs, below the
    1.5× an optimization must pay, and was deleted.)

    Examples
    --------
    >>> regime, lam = spectrum(-4.0, -1.0)
    >>> regime.label
    'under-damped'
    >>> lam
    array([-0.5+1.93649167j, -0.5-1.93649167j])
    >>> spectrum([-4.0, -4.0], [-4.0, -10.0]).regime
    array([4, 5], dtype=int8)
    """
    rtol_arr = as_finite_array(rtol, "rtol")
    if rtol_arr.ndim or rtol_arr < 0:
        raise InvalidParameterError(f"rtol must be a scalar >= 0, got {rtol!r}")
    if out is None:
        out_regime = out_lam = None
    elif isinstance(out, tuple) and len(out) == 2:
        out_regime, out_lam = out
    else:
        raise InvalidParameterError(
            f"out must be a pair (regimes, eigenvalues) of arrays or None, got {out!r:.80}"
        )
    regime_target = _checked_out(out_regime, a_x, a_v, np.int8)
    lam_target = _checked_out(out_lam, a_x, a_v, np.complex128, (2,))
    if regime_target is not None and lam_target is not None and _overlap(regime_target, lam_target):
        raise InvalidParameterError("the two arrays of out must not share memory")
    # (everything is validated: the two calls below cannot fail half-way)
    return Spectrum(
        classify(a_x, a_v, float(rtol_arr), out=out_regime),
        eigenvalues(a_x, a_v, out=out_lam),
    )


def natural_frequency(a_x: ArrayLike, a_v: ArrayLike | None = None) -> NDArray[np.float64] | float:
    """Undamped natural frequency ``ω_n = √(−a_x)``.

    Parameters
    ----------
    a_x : array_like, shape (...)
    a_v : array_like, shape (...), optional
        Accepted for symmetry with :func:`damping_ratio`; only its shape matters.

    Returns
    -------
    ndarray, shape (...)
        ``√(−a_x)``; 0 for ``a_x = 0``; NaN where ``a_x > 0`` (no oscillation
        frequency, the spring pushes away). Never warns.

    Examples
    --------
    >>> natural_frequency(-4.0)
    2.0
    """
    ax = as_finite_array(a_x, "a_x")
    if a_v is not None:
        ax, _ = broadcast_named(a_x=ax, a_v=as_finite_array(a_v, "a_v"))
    with np.errstate(invalid="ignore"):
        out = np.where(ax <= 0, np.sqrt(np.abs(ax)), np.nan)
    return out if out.ndim else float(out)


def damping_ratio(a_x: ArrayLike, a_v: ArrayLike) -> NDArray[np.float64] | float:
    """The system's damping ratio ``ζ = −a_v / (2√(−a_x))``.

    Parameters
    ----------
    a_x, a_v : array_like, shape (...)

    Returns
    -------
    ndarray, shape (...)
        ζ for ``a_x < 0`` (negative when ``a_v > 0``: negative damping); ``+inf``
        for ``a_x = 0, a_v < 0`` (the limit, over-damped); NaN where undefined:
        ``a_x > 0`` and the free system ``a_x = a_v = 0``. Computed as
        ``(−a_v/2)/√(−a_x)`` with no overflow of ``a_v²``; only a ζ beyond the
        float range (≳ 1e308) reads ``inf``. Never warns.

    Notes
    -----
    Unlike ``control.damp``, which reports ζ = 1 for every real pole, this is the
    ζ of the *system*: the over-damped ``[[0, 1], [−4, −10]]`` has ζ = 2.5.

    Examples
    --------
    >>> damping_ratio(-4.0, -10.0)
    2.5
    """
    ax, av = _pair(a_x, a_v)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        zeta = (-0.5 * av) / np.sqrt(np.abs(ax)) + 0.0  # + 0.0 turns −0 into 0 (a_v = 0)
        zeta = np.where(ax > 0, np.nan, zeta)
        zeta = np.where((ax == 0) & (av < 0), np.inf, zeta)
        zeta = np.where((ax == 0) & (av >= 0), np.nan, zeta)
    return zeta if zeta.ndim else float(zeta)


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


def from_mkc(m: ArrayLike, k: ArrayLike, c: ArrayLike) -> tuple[Any, Any]:
    """Physical parameters to the pair: ``a_x = −k/m``, ``a_v = −c/m``.

    Parameters
    ----------
    m : array_like, shape (...)
        Mass, > 0.
    k, c : array_like, shape (...)
        Stiffness and viscous damping coefficient (any sign; negative values
        describe ill-posed systems).

    Returns
    -------
    a_x, a_v : float or ndarray, shape (...)

    Raises
    ------
    InvalidParameterError
        If ``m ≤ 0``, an input is not finite, or a quotient overflows.

    Examples
    --------
    >>> from_mkc(2.0, 8.0, 4.0)
    (-4.0, -2.0)
    """
    mm = check_positive(m, "m")
    kk = as_finite_array(k, "k")
    cc = as_finite_array(c, "c")
    with np.errstate(over="ignore", under="ignore"):
        a_x = -kk / mm
        a_v = -cc / mm
    for name, value in (("a_x = -k/m", a_x), ("a_v = -c/m", a_v)):
        if not np.all(np.isfinite(value)):
            raise InvalidParameterError(f"{name} overflows the float range")
    if a_x.ndim == 0 and a_v.ndim == 0:
        return float(a_x), float(a_v)
    return a_x, a_v


def to_statespace(a_x: float, a_v: float, *, output: str = "position") -> Any:
    """The system as a python-control ``StateSpace`` with a force input.

    Parameters
    ----------
    a_x, a_v : float
        A single system (python-control objects are not batched).
    output : {"position", "velocity", "state"}
        ``C = [1, 0]``, ``[0, 1]`` or the identity.

    Returns
    -------
    control.StateSpace
        ``A = [[0, 1], [a_x, a_v]]``, ``B = [[0], [1]]`` (force per unit mass).

    Notes
    -----
    ``control`` is imported here, not at module import (it loads matplotlib).
    ``control.damp`` reports ζ per pole; it agrees with :func:`damping_ratio`
    only for under-damped systems.

    Examples
    --------
    >>> sys = to_statespace(-4.0, -1.0)
    >>> sys.A.tolist()
    [[0.0, 1.0], [-4.0, -1.0]]
    """
    ax = as_finite_array(a_x, "a_x")
    av = as_finite_array(a_v, "a_v")
    if ax.ndim or av.ndim:
        raise InvalidParameterError("to_statespace takes scalar a_x and a_v (one system)")
    outputs = {
        "position": [[1.0, 0.0]],
        "velocity": [[0.0, 1.0]],
        "state": [[1.0, 0.0], [0.0, 1.0]],
    }
    if output not in outputs:
        raise InvalidParameterError(f"output must be one of {sorted(outputs)}, got {output!r}")
    import control

    c_mat = np.array(outputs[output])
    return control.ss(
        np.array([[0.0, 1.0], [float(ax), float(av)]]),
        np.array([[0.0], [1.0]]),
        c_mat,
        np.zeros((c_mat.shape[0], 1)),
    )


def from_statespace(sys: Any) -> tuple[float, float]:
    """The pair ``(a_x, a_v)`` of a second-order python-control system, in any realization.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        A continuous-time (``dt == 0``) system: a ``StateSpace`` with 2 states (any
        inputs and outputs, any basis), or a SISO ``TransferFunction`` whose
        denominator is of degree 2.

    Returns
    -------
    a_x, a_v : float
        The coefficients of the characteristic polynomial ``s² − a_v s − a_x``:
        ``a_v = trace A`` and ``a_x = −det A``; for a transfer function, from its
        denominator ``d2 s² + d1 s + d0`` made monic: ``a_v = −d1/d2``,
        ``a_x = −d0/d2``.

    Raises
    ------
    InvalidParameterError
        If ``sys`` is not a StateSpace or TransferFunction, is discrete-time (or of
        unspecified time base, ``dt=None``), has other than 2 states, is a MIMO
        transfer function, its denominator is not of degree 2, or a coefficient is
        complex or not finite.

    Notes
    -----
    The characteristic polynomial is invariant under a change of state basis
    ``A → T A T⁻¹``, so every realization of the same system gives the same pair
    (to rounding). The transfer function's denominator is taken as given: a factor
    it shares with the numerator is not cancelled. :func:`to_statespace` is the
    inverse: ``from_statespace(to_statespace(a_x, a_v)) == (a_x, a_v)`` exactly.

    Examples
    --------
    >>> import control
    >>> from_statespace(to_statespace(-4.0, -1.0))
    (-4.0, -1.0)
    >>> from_statespace(control.tf([1.0], [2.0, 2.0, 8.0]))
    (-4.0, -1.0)
    """
    import control

    if not isinstance(sys, (control.StateSpace, control.TransferFunction)):
        raise InvalidParameterError(
            "from_statespace takes a control.StateSpace or control.TransferFunction, "
            f"got {type(sys).__name__}"
        )
    kind = type(sys).__name__
    if sys.dt is None or sys.dt != 0:
        raise InvalidParameterError(
            f"from_statespace takes a continuous-time system (dt = 0); this {kind} has "
            f"dt = {sys.dt!r} (a discrete-time or unspecified time base)"
        )
    if isinstance(sys, control.StateSpace):
        a = as_finite_array(sys.A, "the StateSpace's A")
        if a.shape != (2, 2):
            states = a.shape[0] if a.ndim == 2 else a.size
            raise InvalidParameterError(
                f"from_statespace takes a system of 2 states (x and v); this StateSpace has "
                f"{states}"
            )
        a_v = float(a[0, 0] + a[1, 1])
        a_x = float(a[0, 1] * a[1, 0] - a[0, 0] * a[1, 1])
    else:
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise InvalidParameterError(
                f"from_statespace takes a SISO transfer function; this one has "
                f"{sys.ninputs} inputs and {sys.noutputs} outputs"
            )
        den = np.trim_zeros(
            np.atleast_1d(as_finite_array(sys.den[0][0], "the denominator")), "f"
        )
        if den.size != 3:
            raise InvalidParameterError(
                "from_statespace takes a transfer function whose denominator is of degree 2, "
                f"got degree {max(den.size - 1, 0)}"
            )
        with np.errstate(over="ignore", under="ignore"):
            a_v = float(-den[1] / den[0])
            a_x = float(-den[2] / den[0])
    for name, value in (("a_x", a_x), ("a_v", a_v)):
        if not np.isfinite(value):
            raise InvalidParameterError(f"{name} of this {kind} overflows the float range")
    return a_x + 0.0, a_v + 0.0  # no -0.0 from a zero product
