"""The characteristic quadratic ``λ² − a_v λ − a_x = 0`` at every scale.

The arithmetic under :mod:`dampstab.regimes`: the inputs checked as a pair, an exact
rescaling by a power of two (so ``a_v²`` neither overflows nor underflows), the
discriminant ``a_v² + 4 a_x`` with an error-free square (Veltkamp/Dekker splitting,
Kahan's accurate discriminant) and the two roots without cancellation. The fused
kernels of :mod:`dampstab._kernels_numba` do the same operations in the same order.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, finite_arrays

_SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp's constant for float64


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
