"""The numba side of :mod:`dampstab._kernels` (imported on first use, never at ``import dampstab``).

Every function here follows, operation for operation, the numpy path of
:mod:`dampstab.regimes` -- with one exception, the rounding error of ``a_v²``, taken
from a fused multiply-add instead of Dekker's splitting (``_scaled_discriminant``
shows why the two agree). See :mod:`dampstab._kernels` for the design and what it
pays, and ``tests/test_kernels.py`` for the checks. Every kernel releases the GIL
(``nogil``), so that a caller's threads can run them concurrently.
"""

from __future__ import annotations

import math
from typing import Any

try:
    import numba
except ImportError:  # importable without numba (pytest's doctest collection imports every module)
    numba = None

#: Whether this module was compiled: numba's JIT was on when it was imported (with it off,
#: ``numba.njit`` returns the plain functions; :func:`dampstab._kernels._numba_module` refuses
#: such a module and drops it, so that an import with the JIT back on compiles it)
JIT: bool = numba is not None and not numba.config.DISABLE_JIT


# Regime values, as in dampstab.regimes.Regime (int8); literal so that numba sees constants.
_ILL_POSED, _FREE, _UNDAMPED, _UNDERDAMPED, _CRITICAL, _OVERDAMPED = 0, 1, 2, 3, 4, 5

if numba is not None:  # pragma: no branch - everything below needs numba
    from numba.core import types as _nb_types
    from numba.extending import intrinsic as _intrinsic

    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")

    @_intrinsic
    def _float_bits(typingctx: Any, x: Any) -> Any:
        """The IEEE-754 bits of a float64 as an int64 (a register bitcast, no memory)."""
        if x != _nb_types.float64:
            return None
        signature = _nb_types.int64(_nb_types.float64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            return builder.bitcast(args[0], context.get_value_type(_nb_types.int64))

        return signature, codegen

    @_intrinsic
    def _bits_float(typingctx: Any, bits: Any) -> Any:
        """The float64 whose IEEE-754 bits are the int64 ``bits`` (a register bitcast)."""
        if bits != _nb_types.int64:
            return None
        signature = _nb_types.float64(_nb_types.int64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            return builder.bitcast(args[0], context.get_value_type(_nb_types.float64))

        return signature, codegen

    @numba.njit(inline="always")
    def _ldexp(x: float, e: int) -> float:
        if -1022 <= e <= 1023:
            # 2**e is a normal number: its bits are the biased exponent alone
            return x * _bits_float((e + 1023) << 52)
        return math.ldexp(x, e)

    @numba.njit(inline="always")
    def _frexp_exponent(m: float) -> int:
        # m >= 0 and finite. For a normal m the exponent field gives frexp's k directly.
        if m >= 2.2250738585072014e-308:
            return ((_float_bits(m) >> 52) & 0x7FF) - 1022
        return math.frexp(m)[1]

    @numba.njit(inline="always")
    def _scaled(x: float, v: float) -> tuple[float, float, int]:
        magnitude = max(abs(v), math.sqrt(abs(x)))
        k = _frexp_exponent(magnitude)
        return _ldexp(x, -2 * k), _ldexp(v, -k), k

    @_intrinsic
    def _fma(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
        """``a*b + c`` rounded once (LLVM's ``llvm.fma.f64``: one instruction on FMA hardware)."""
        if not (a == _nb_types.float64 and b == _nb_types.float64 and c == _nb_types.float64):
            return None
        signature = _nb_types.float64(_nb_types.float64, _nb_types.float64, _nb_types.float64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            return builder.fma(*args)

        return signature, codegen

    @numba.njit(inline="always")
    def _scaled_discriminant(x_s: float, v_s: float) -> float:
        # dampstab._quadratic._square_error_free gives p = fl(v_s²) and its error e = v_s² - p
        # by Dekker's splitting; here e is one fused multiply-add, fma(v_s, v_s, -p), which is
        # exact whenever e is representable. The two agree: on the scaled pair
        # (max(|v_s|, √|x_s|) in [1/2, 1)) Dekker's e is exact too unless |v_s| < 2**-480,
        # and then |e| < 2**-960 while |4 x_s| >= 1, so either e leaves (p + 4 x_s) + e at
        # p + 4 x_s. One instruction instead of eleven: 1.3-2x the kernels' throughput.
        p = v_s * v_s
        e = _fma(v_s, v_s, -p)
        return (p + 4.0 * x_s) + e

    @numba.njit(inline="always")
    def _fast_exponent(x: float, v: float) -> int:
        """frexp's exponent of ``max(|v|, sqrt(|x|))`` from the exponent fields alone.

        For a normal ``|x| = f·2^e`` (f in [0.5, 1)), ``sqrt(|x|)`` has frexp exponent
        ``ceil(e/2) = (e + 1) >> 1`` (a correctly rounded sqrt of f < 1 stays below 1), and
        frexp is monotone, so the exponent of the max is the max of the exponents. A zero or
        subnormal field reads as ``e = -1022``, an over-estimate that only ever yields
        ``k <= -511``; inf and NaN read as ``e = 1025``, i.e. ``k >= 513``. Both fall outside
        the ordinary range ``-510 <= k <= 511`` tested by :func:`_is_ordinary`.
        """
        e_x = ((_float_bits(x) >> 52) & 0x7FF) - 1022
        e_v = ((_float_bits(v) >> 52) & 0x7FF) - 1022
        return max((e_x + 1) >> 1, e_v)

    @numba.njit(inline="always")
    def _is_ordinary(k: int) -> bool:
        # k from _fast_exponent is then exact, and 2**-k, 2**-2k, 2**k are normal numbers,
        # so each ldexp is a plain product by a power of two.
        return (k >= -510) & (k <= 511)

    @numba.njit(inline="always")
    def _classify_one(x: float, v: float, x_s: float, v_s: float, rtol: float) -> int:
        # np.where chain of dampstab.regimes.classify, as selects (the last where wins).
        d = _scaled_discriminant(x_s, v_s)
        scale = v_s * v_s + 4.0 * abs(x_s)
        r = _UNDERDAMPED if d < 0.0 else _OVERDAMPED
        r = _CRITICAL if abs(d) <= rtol * scale else r
        r = _OVERDAMPED if x == 0.0 else r
        r = _UNDAMPED if v == 0.0 else r
        r = _FREE if (x == 0.0) & (v == 0.0) else r
        r = _ILL_POSED if (x > 0.0) | (v > 0.0) else r
        return r

    @numba.njit(inline="always")
    def _classify_fast_one(x: float, v: float, k: int, rtol: float) -> int:
        # k ordinary: the scaled pair by products with normal powers of two.
        x_s = x * _bits_float((1023 - 2 * k) << 52)
        v_s = v * _bits_float((1023 - k) << 52)
        return _classify_one(x, v, x_s, v_s, rtol)

    @numba.njit(inline="always")
    def _classify_exact_one(x: float, v: float, rtol: float) -> int:
        x_s, v_s, _ = _scaled(x, v)
        return _classify_one(x, v, x_s, v_s, rtol)

    @_jit
    def _classify_fast(ax: Any, av: Any, rtol: float, out: Any) -> int:
        # Branch-free so that LLVM vectorizes it; lanes outside the ordinary range get a
        # placeholder here and are counted, then redone by _classify_exact. (An earlier
        # version copied the inputs block by block into L1-sized buffers, which paid while
        # the error-free square was Dekker's eleven operations; with the FMA the plain
        # streaming loop is faster.)
        n_special = 0
        for i in range(ax.size):
            x = ax[i]
            v = av[i]
            k = _fast_exponent(x, v)
            out[i] = _classify_fast_one(x, v, k, rtol)
            n_special += not _is_ordinary(k)
        return n_special

    @_jit
    def _classify_exact(ax: Any, av: Any, rtol: float, out: Any) -> int:
        # The rare lanes: non-finite (return its index), zero, subnormal or huge scale.
        for i in range(ax.size):
            x = ax[i]
            v = av[i]
            if _is_ordinary(_fast_exponent(x, v)):
                continue
            if not (math.isfinite(x) and math.isfinite(v)):
                return i
            out[i] = _classify_exact_one(x, v, rtol)
        return -1

    @numba.njit(inline="always")
    def _eigen_scaled(x_down: float, x_s: float, v_s: float) -> tuple[float, float, float, bool]:
        # dampstab._quadratic._eigen_parts before scaling back: x_down = ldexp(a_x, -k),
        # (x_s, v_s) the scaled pair. Returns (big, small, sqrt|d|, real) with big still scaled.
        d = _scaled_discriminant(x_s, v_s)
        real = d >= 0.0
        sq = math.sqrt(abs(d))
        big = 0.5 * (v_s - sq) if v_s < 0.0 else 0.5 * (v_s + sq)
        nonzero = big != 0.0
        small = (-x_down) / (big if nonzero else 1.0)
        small = small if nonzero else 0.0
        return big, small, sq, real

    @numba.njit(inline="always")
    def _eigen_finish(
        big: float, small: float, half_v: float, half_sq: float, real: bool
    ) -> tuple[float, float, float]:
        # big, half_v = a_v/2, half_sq = ldexp(sqrt|d|/2, k) in original units.
        # np.maximum / np.minimum return their first argument on ties.
        re1 = (big if big >= small else small) if real else half_v
        re2 = (big if big <= small else small) if real else half_v
        im = 0.0 if real else half_sq
        return re1, re2, im

    @numba.njit(inline="always")
    def _eigen_fast_one(x: float, v: float, k: int) -> tuple[float, float, float, bool]:
        # k ordinary: every ldexp is a product by a normal power of two.
        down = _bits_float((1023 - k) << 52)
        up = _bits_float((1023 + k) << 52)
        x_s = x * _bits_float((1023 - 2 * k) << 52)
        v_s = v * down
        big, small, sq, real = _eigen_scaled(x * down, x_s, v_s)
        re1, re2, im = _eigen_finish(big * up, small, 0.5 * v, (0.5 * sq) * up, real)
        return re1, re2, im, real

    @numba.njit(inline="always")
    def _eigen_exact_one(x: float, v: float) -> tuple[float, float, float, bool]:
        x_s, v_s, k = _scaled(x, v)
        big, small, sq, real = _eigen_scaled(_ldexp(x, -k), x_s, v_s)
        re1, re2, im = _eigen_finish(_ldexp(big, k), small, 0.5 * v, _ldexp(0.5 * sq, k), real)
        return re1, re2, im, real

    @numba.njit(inline="always")
    def _store_complex_pair(out: Any, i: int, re1: float, re2: float, im: float) -> None:
        # numpy's re1 + 1j*im and re2 - 1j*im are (re1 + 0.0, 0.0 + im) and
        # (re2 - 0.0, 0.0 - im): the additions fix the signs of zeros, so keep them.
        # out is the flat float64 view (4n,): 1-d indexing vectorizes, (n, 4) indexing
        # measured 15x slower (LLVM keeps the 2-d stores scalar)
        out[4 * i] = re1 + 0.0
        out[4 * i + 1] = im
        out[4 * i + 2] = re2
        out[4 * i + 3] = 0.0 - im

    @_jit
    def _eigenvalues_fast(ax: Any, av: Any, out: Any) -> int:
        # out: the flat float64 view (4n,) of the complex (n, 2) result. Branch-free; special
        # lanes are counted and redone by _eigenvalues_exact.
        n_special = 0
        for i in range(ax.size):
            x = ax[i]
            v = av[i]
            k = _fast_exponent(x, v)
            re1, re2, im, _ = _eigen_fast_one(x, v, k)
            _store_complex_pair(out, i, re1, re2, im)
            n_special += not _is_ordinary(k)
        return n_special

    @_jit
    def _eigenvalues_exact(ax: Any, av: Any, out: Any) -> int:
        for i in range(ax.size):
            x = ax[i]
            v = av[i]
            if _is_ordinary(_fast_exponent(x, v)):
                continue
            if not (math.isfinite(x) and math.isfinite(v)):
                return i
            re1, re2, im, _ = _eigen_exact_one(x, v)
            _store_complex_pair(out, i, re1, re2, im)
        return -1
