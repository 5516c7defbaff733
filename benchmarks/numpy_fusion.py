"""Pure-numpy fusion of ``classify``: in-place ufuncs on cache-sized chunks.

This is the best the numpy path can do without a compiler, kept here to
quantify how far "numpy tricks" go (the benchmark checks that it returns
exactly ``dampstab.classify``'s result, then times it):

* the arithmetic of :func:`dampstab.regimes.classify`, operation for operation,
  with every ufunc writing into a preallocated scratch buffer (``out=``), so no
  temporary is allocated per operation;
* the inputs are processed in chunks of ``chunk`` elements, so the dozen scratch
  buffers (``chunk * 8`` bytes each) stay in the L2 cache and each element is
  read from main memory once;
* ``np.where`` chains become ``np.copyto(..., where=mask)`` on an int8 buffer.

What remains is numpy's per-call overhead (~1 µs per ufunc call, ~40 calls per
chunk) and one pass over the chunk per ufunc -- in cache, but still ~40 passes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["chunked_classify"]

_SPLITTER = 134217729.0  # as in dampstab.regimes
_UNDERDAMPED, _CRITICAL, _OVERDAMPED, _UNDAMPED, _FREE, _ILL_POSED = 3, 4, 5, 2, 1, 0


def chunked_classify(
    a_x: NDArray[np.float64], a_v: NDArray[np.float64], rtol: float, *, chunk: int = 1 << 13
) -> NDArray[np.int8]:
    """``dampstab.classify(a_x, a_v, rtol)`` for finite 1-d float64 arrays, fused by chunks.

    Parameters
    ----------
    a_x, a_v : ndarray of float64, shape (n,)
        Finite (not checked here: this is a timing experiment, not an API).
    rtol : float
    chunk : int
        Elements per chunk; 8192 keeps the ~14 float64 scratch buffers (~0.9 MB)
        in a 1-4 MB L2 cache.

    Returns
    -------
    ndarray of int8, shape (n,)
    """
    n = a_x.size
    out = np.empty(n, dtype=np.int8)
    f = [np.empty(chunk) for _ in range(8)]
    magnitude, x_s, v_s, p, t, hi, lo, e = f
    k = np.empty(chunk, dtype=np.int32)
    m1 = np.empty(chunk, dtype=bool)
    m2 = np.empty(chunk, dtype=bool)
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        m = stop - start
        x, v = a_x[start:stop], a_v[start:stop]
        mag, xs, vs, pp, tt, hh, ll, ee = (b[:m] for b in f)
        kk, b1, b2, r = k[:m], m1[:m], m2[:m], out[start:stop]
        # exact power-of-two scaling: k = frexp(max(|a_v|, sqrt|a_x|))
        np.abs(x, out=xs)
        np.sqrt(xs, out=xs)
        np.abs(v, out=mag)
        np.maximum(mag, xs, out=mag)
        np.frexp(mag, out=(mag, kk))
        np.negative(kk, out=kk)
        np.ldexp(v, kk, out=vs)
        np.multiply(kk, 2, out=kk)
        np.ldexp(x, kk, out=xs)
        # Dekker's error-free square of v_s and the discriminant d = (p + 4 x_s) + e
        np.multiply(vs, vs, out=pp)
        np.multiply(vs, _SPLITTER, out=tt)
        np.subtract(tt, vs, out=hh)
        np.subtract(tt, hh, out=hh)  # hi = t - (t - v)
        np.subtract(vs, hh, out=ll)  # lo = v - hi
        np.multiply(hh, hh, out=ee)
        np.subtract(ee, pp, out=ee)
        np.multiply(hh, ll, out=tt)
        np.multiply(tt, 2.0, out=tt)
        np.add(ee, tt, out=ee)
        np.multiply(ll, ll, out=tt)
        np.add(ee, tt, out=ee)  # e = ((hi*hi - p) + 2*hi*lo) + lo*lo
        np.multiply(xs, 4.0, out=tt)
        np.add(pp, tt, out=tt)
        np.add(tt, ee, out=ee)  # d
        # scale = v_s*v_s + 4|x_s|
        np.abs(xs, out=tt)
        np.multiply(tt, 4.0, out=tt)
        np.add(pp, tt, out=tt)
        np.multiply(tt, rtol, out=tt)
        # the where-chain of regimes.classify, last assignment wins
        r.fill(_OVERDAMPED)
        np.less(ee, 0.0, out=b1)
        np.copyto(r, _UNDERDAMPED, where=b1)
        np.abs(ee, out=ee)
        np.less_equal(ee, tt, out=b1)
        np.copyto(r, _CRITICAL, where=b1)
        np.equal(x, 0.0, out=b1)
        np.copyto(r, _OVERDAMPED, where=b1)
        np.equal(v, 0.0, out=b2)
        np.copyto(r, _UNDAMPED, where=b2)
        np.logical_and(b1, b2, out=b1)
        np.copyto(r, _FREE, where=b1)
        np.greater(x, 0.0, out=b1)
        np.greater(v, 0.0, out=b2)
        np.logical_or(b1, b2, out=b1)
        np.copyto(r, _ILL_POSED, where=b1)
    return out
