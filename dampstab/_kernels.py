"""Optional fused kernels for the hot paths of :mod:`dampstab.regimes` (numba).

The numpy path of :func:`dampstab.regimes.classify` and
:func:`dampstab.regimes.eigenvalues` makes one pass over memory per ufunc
(validation, ``frexp``, two ``ldexp``, the error-free square, four or five
``np.where``): about twenty passes and as many temporaries of the input's size.
The kernels here do the same arithmetic, operation for operation, in *one* pass
per element, including the finiteness check, so they run at (or above) the
speed of copying the inputs. They are used only when numba is importable and
the input is large enough to amortize the call (:data:`MIN_SIZE`); otherwise
:mod:`dampstab.regimes` keeps its numpy path. numba itself (~1 s to import) and
the jitted code (:mod:`dampstab._kernels_numba`) are imported on the first
large call, never by ``import dampstab``.

Each kernel is two loops. The first is branch-free (selects only, so LLVM
vectorizes it) and handles every *ordinary* lane -- finite, with the scaling
exponent ``k`` of ``max(|a_v|, √|a_x|)`` in [-510, 511] -- and counts the
others; the second, run only when that count is not zero, redoes the rare lanes
(zeros of both inputs, subnormal or huge scales, NaN/inf) with general code.

Guarantee: the results are **bit-for-bit identical** to the numpy path, signed
zeros included (``tests/test_kernels.py`` holds them against each other on
random, adversarial and extreme inputs). That holds because

* every floating-point operation is the numpy one, in the same order, with no
  ``fastmath`` (so LLVM neither contracts ``a*b + c`` into an FMA -- which
  would break the Dekker splitting -- nor reassociates);
* ``ldexp(x, e)`` is computed as ``x * 2**e`` when ``2**e`` is a normal
  number: a product by a power of two is exact, or rounded once, correctly,
  when it lands in the subnormal range -- exactly ``ldexp``'s result; other
  exponents call ``math.ldexp``;
* ``frexp``'s exponent of ``max(|a_v|, √|a_x|)`` is read from the exponent
  fields (no square root; see ``_fast_exponent``), ``math.frexp`` in the rare
  lanes;
* ``np.maximum``/``np.minimum`` ties keep the first argument, as in numpy;
* the complex outputs are assembled as numpy assembles ``re + 1j*im`` and
  ``re - 1j*im`` (``re + 0.0``, ``0.0 - im``), which fixes the signs of zeros.

Invalid input raises exactly the numpy path's error (the message is built by
:func:`dampstab._validation.as_finite_array`).

Set the environment variable ``DAMPSTAB_DISABLE_NUMBA=1`` to force the numpy
path (for comparisons and debugging).

Notes
-----
The kernels are serial on purpose: results and timings stay deterministic and
they never compete with the caller's own threads (numba's ``parallel=True``
would split the loop over cores, which this 2-core, shared machine does not
have to spare). Tested with numba 0.68.1, which declares numpy >= 1.22, < 2.6.
``cache=True`` keeps the compiled code between sessions
(the first call otherwise pays about a second of compilation).
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AVAILABLE",
    "MIN_SIZE",
    "classify",
    "eigen_parts",
    "eigenvalues",
    "try_classify",
    "try_eigen_parts",
    "try_eigenvalues",
]

#: Below this many elements the numpy path is as fast (the kernels' call overhead
#: is a few microseconds) and small calls never trigger a JIT compilation.
MIN_SIZE: int = 4096

_kernels_module: Any = None


def _numba_wanted() -> bool:
    """numba is installed (found without importing it: its import costs ~1 s) and not disabled."""
    if os.environ.get("DAMPSTAB_DISABLE_NUMBA", "").strip() not in ("", "0"):
        return False
    return importlib.util.find_spec("numba") is not None


#: True when the fused kernels can be used (numba installed, not disabled).
AVAILABLE: bool = _numba_wanted()


def _compiled() -> Any:
    """The jitted kernels (:mod:`dampstab._kernels_numba`), imported on the first large call."""
    global _kernels_module
    if _kernels_module is None:
        from dampstab import _kernels_numba

        if _kernels_numba.numba is None:
            raise ImportError("numba could not be imported")
        _kernels_module = _kernels_numba
    return _kernels_module


def _flat_pair(
    ax: NDArray[Any], av: NDArray[Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[int, ...]]:
    """Broadcast and flatten to contiguous float64 vectors (views when already contiguous)."""
    ax = np.asarray(ax, dtype=np.float64)
    av = np.asarray(av, dtype=np.float64)
    if ax.shape != av.shape:
        ax, av = np.broadcast_arrays(ax, av)
    shape = ax.shape
    return np.ravel(ax, order="C"), np.ravel(av, order="C"), shape


def _raise_not_finite(ax: NDArray[Any], av: NDArray[Any]) -> None:
    # Reproduce the numpy path's message exactly (and its argument order).
    from dampstab._validation import InvalidParameterError, as_finite_array

    as_finite_array(ax, "a_x")
    as_finite_array(av, "a_v")
    raise InvalidParameterError("a_x and a_v must be finite")  # pragma: no cover - unreachable


def _require() -> Any:
    if not AVAILABLE:
        raise RuntimeError("dampstab._kernels needs numba, which is not installed (or is disabled)")
    return _compiled()


def classify(ax: NDArray[Any], av: NDArray[Any], rtol: float) -> NDArray[np.int8]:
    """Fused :func:`dampstab.regimes.classify` (array path, one pass).

    Parameters
    ----------
    ax, av : ndarray of float64, shape (...)
        Broadcast against each other. Not yet validated: the kernel checks
        finiteness in the same pass.
    rtol : float
        Already validated (a finite scalar ``>= 0``).

    Returns
    -------
    ndarray of int8, shape (...)
        Identical, bit for bit, to the numpy path.

    Raises
    ------
    InvalidParameterError
        With the numpy path's message, if an entry is not finite.
    """
    k = _require()
    fx, fv, shape = _flat_pair(ax, av)
    out = np.empty(fx.size, dtype=np.int8)
    if (
        k._classify_fast(fx, fv, float(rtol), out)
        and k._classify_exact(fx, fv, float(rtol), out) >= 0
    ):
        _raise_not_finite(ax, av)
    return out.reshape(shape)


def eigenvalues(ax: NDArray[Any], av: NDArray[Any]) -> NDArray[np.complex128]:
    """Fused :func:`dampstab.regimes.eigenvalues` (one pass).

    Parameters
    ----------
    ax, av : ndarray of float64, shape (...)
        Broadcast against each other; finiteness is checked in the same pass.

    Returns
    -------
    ndarray of complex128, shape (..., 2)
        Identical, bit for bit, to the numpy path.
    """
    k = _require()
    fx, fv, shape = _flat_pair(ax, av)
    out = np.empty((fx.size, 2), dtype=np.complex128)
    flat = out.view(np.float64).reshape(-1)
    if k._eigenvalues_fast(fx, fv, flat) and k._eigenvalues_exact(fx, fv, flat) >= 0:
        _raise_not_finite(ax, av)
    return out.reshape(shape + (2,))


def eigen_parts(
    ax: NDArray[Any], av: NDArray[Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Fused ``dampstab.regimes._eigen_parts``: ``(re1, re2, im, real)``, shape (...) each."""
    k = _require()
    fx, fv, shape = _flat_pair(ax, av)
    n = fx.size
    re1, re2, im = np.empty(n), np.empty(n), np.empty(n)
    real = np.empty(n, dtype=np.bool_)
    if k._eigen_parts_fast(fx, fv, re1, re2, im, real) and (
        k._eigen_parts_exact(fx, fv, re1, re2, im, real) >= 0
    ):
        _raise_not_finite(ax, av)
    return re1.reshape(shape), re2.reshape(shape), im.reshape(shape), real.reshape(shape)


def _accepts(*arrays: Any) -> bool:
    """Whether the kernels should take this call: numba present, float64 arrays, large enough.

    Anything else (lists, scalars, other dtypes, small arrays) stays on the numpy path,
    which converts and validates it.
    """
    if not AVAILABLE:
        return False
    if not all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in arrays):
        return False
    if max(a.size for a in arrays) < MIN_SIZE:
        return False
    try:
        _compiled()
    except ImportError:  # pragma: no cover - numba found but broken: stay on the numpy path
        _disable()
        return False
    return True


def _disable() -> None:  # pragma: no cover - see _accepts
    global AVAILABLE
    AVAILABLE = False


def try_classify(a_x: Any, a_v: Any, rtol: float) -> NDArray[np.int8] | None:
    """:func:`classify` if the kernels take this call (see :func:`_accepts`), else None."""
    return classify(a_x, a_v, rtol) if _accepts(a_x, a_v) else None


def try_eigenvalues(a_x: Any, a_v: Any) -> NDArray[np.complex128] | None:
    """:func:`eigenvalues` if the kernels take this call, else None."""
    return eigenvalues(a_x, a_v) if _accepts(a_x, a_v) else None


def try_eigen_parts(
    a_x: Any, a_v: Any
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | None:
    """:func:`eigen_parts` if the kernels take this call, else None."""
    return eigen_parts(a_x, a_v) if _accepts(a_x, a_v) else None
