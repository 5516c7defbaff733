"""The spring force in one compiled pass (numba, optional): gather, tension, scatter.

Imported on first use through :func:`dampstab._kernels._numba_module`, never at ``import
dampstab`` (it imports without numba, with ``numba = None``, as the other jitted modules do).
:meth:`Springs.evaluate <dampstab.particles.forces.Springs.evaluate>` takes this path for
``NUMBA_MIN_SPRINGS`` springs or more (see ``springs.py``): one loop over the springs that
reads both ends, forms the tension and adds ``± (tension / ℓ) d`` to both particles, with no
temporaries. On the 80 × 80 cloth of ``benchmarks/bench_explicit.py`` (37 446 springs) the
force is 6.5–11× the numpy path's (gathers, ``einsum``, the division by ℓ, two ``bincount`` per
component), which takes explicit stepping from 0.8× to 1.9× a plain numpy loop of the same
forces (``explicit cloth: numpy loop / simulate``, target 1.5). The values are the numpy path's
to rounding (the same operations in another order: ``(k(ℓ − L)/ℓ)·d`` for ``k(ℓ − L)·(d/ℓ)``),
held to 1e-12 relative by ``tests/test_forces.py``. A spring of zero length is reported, not
skipped: the loop returns its index, and the caller raises the numpy path's error.
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError:  # importable without numba (pytest's doctest collection imports every module)
    numba = None

#: Whether this module was compiled: numba's JIT was on when it was imported (with it off,
#: ``numba.njit`` returns the plain functions; :func:`dampstab._kernels._numba_module` refuses
#: such a module and drops it, so that an import with the JIT back on compiles it)
JIT: bool = numba is not None and not numba.config.DISABLE_JIT

if numba is not None:  # pragma: no branch - everything below needs numba

    @numba.njit(cache=True, nogil=True)
    def spring_forces(x, v, first, second, k, rest, c, damped, out):  # pragma: no cover
        out[:] = 0.0
        dim = x.shape[1]
        for s in range(first.shape[0]):
            a = first[s]
            b = second[s]
            squared = 0.0
            for q in range(dim):
                t = x[b, q] - x[a, q]
                squared += t * t
            length = np.sqrt(squared)
            if length == 0.0:
                if rest[s] > 0.0 or c[s] > 0.0:
                    return s  # no direction: the caller raises
                continue  # k·d = 0
            tension = k[s] * (length - rest[s])
            if damped:
                along = 0.0
                for q in range(dim):
                    along += (x[b, q] - x[a, q]) * (v[b, q] - v[a, q])
                tension += c[s] * (along / length)
            scale = tension / length
            for q in range(dim):
                f = scale * (x[b, q] - x[a, q])
                out[a, q] += f
                out[b, q] -= f
        return -1
