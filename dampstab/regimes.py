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

Where each part lives: this module holds the regime (:class:`Regime`,
:func:`classify`), the eigenvalues and the ratios (:func:`eigenvalues`,
:func:`spectrum`, :func:`natural_frequency`, :func:`damping_ratio`,
:func:`discriminant`) and :func:`from_mkc`; the scaled arithmetic they share is in
``dampstab/_quadratic.py``, :func:`propagator` (the exact ``e^{At}``) in
``dampstab/_propagator.py`` and the python-control bridge (:func:`to_statespace`,
:func:`from_statespace`) in ``dampstab/_statespace.py``; all are re-exported here.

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
from dampstab._propagator import propagator
from dampstab._quadratic import _eigen_parts, _pair, _scaled, _scaled_discriminant
from dampstab._statespace import from_statespace, to_statespace
from dampstab._validation import (
    InvalidParameterError,
    as_finite_array,
    broadcast_named,
    check_positive,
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

# the functions defined in the private parts keep ``dampstab.regimes`` as their module, as
# before the split (tracebacks, pickles and the API reference name them so)
for _function in (propagator, to_statespace, from_statespace):
    _function.__module__ = __name__
del _function

#: Default relative tolerance of :func:`classify` for "critically damped":
#: ``|a_v² + 4a_x| ≤ rtol · (a_v² + 4|a_x|)``, i.e. ``|ζ − 1| ≲ rtol`` near ζ = 1.
#: ``c = 2√(km)`` evaluated in floating point misses ζ = 1 by a few ulps (≈ 1e-15),
#: well inside; ζ = 1 ± 1e-9 is far outside.
DEFAULT_CRITICAL_RTOL: float = 1e-12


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
    ``|d| ≤ rtol · (a_v² + 4|a_x|)``, which near ζ = 1 reads ``|ζ − 1| ≲ rtol``
    (since ``d/(a_v² + 4|a_x|) = (ζ² − 1)/(ζ² + 1)``); else under-damped for ``d < 0``
    and over-damped for ``d > 0``. The test is scale-invariant (time rescaling ``a_x → s²a_x``,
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
