"""dampstab's ratio benchmarks: ``python -m benchmarks [--quick] [--out PATH]``.

Each figure is a ratio of two timings taken in the same process (see
:mod:`benchmarks._timing`). Areas, one module each:

- :mod:`benchmarks.bench_regimes`: classify + eigenvalues vs input copy, stacked
  LAPACK eigvals and a python-control loop;
- :mod:`benchmarks.bench_stable_step`: max_stable_step vs generic bisection;
- :mod:`benchmarks.bench_scene`: scene analysis time, growth exponent, sparse vs dense;
- :mod:`benchmarks.bench_simulate`: simulator throughput (cloth, SPH block);
- :mod:`benchmarks.bench_symbolic`: linearize + lambdify vs the numeric path.

BLAS/OpenMP thread pools are pinned to one thread (unless the caller set the
variables): on a shared 2-core machine, OpenBLAS's spinning worker threads make a
450 × 450 ``eigh`` 50-200× slower under load, which measures the neighbours, not
dampstab; every baseline here is single-threaded too.
"""

from __future__ import annotations

import os

#: Thread-pool variables set (if unset) before numpy is imported.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

for _name in THREAD_VARIABLES:
    os.environ.setdefault(_name, "1")

# dampstab reads OMP_NUM_THREADS when DAMPSTAB_NUM_THREADS is unset (the threads of the sparse
# analysis's mat-vecs); the run measures them as a plain session runs them (every CPU)
from dampstab._kernels import _available_cpus  # noqa: E402 - after the thread variables

os.environ.setdefault("DAMPSTAB_NUM_THREADS", str(_available_cpus()))
