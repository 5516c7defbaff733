"""The sparse matrices of the scene analysis: keeping what scipy knows of a CSR matrix.

(The numba twins of the pair-Jacobian assembly, the free-coordinate restriction and the
mass scaling that lived here were deleted in issue 21: with them, ``Scene.stable_step``
of a 10⁵-10⁶-spring cloth or random network was 0.9-1.5× the numpy/scipy path, median
≈ 1.1×, below the 1.5× an optimization must pay; the assembly alone was 1.6-3.6×, the
restriction and the mass scaling 0.75-1.3×.)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["as_csr", "same_pattern"]


def as_csr(matrix: Any) -> sp.csr_matrix:
    """``matrix`` itself when it is a :class:`scipy.sparse.csr_matrix`, else its conversion.

    ``sp.csr_matrix(A)`` of a CSR ``A`` is a new wrapper of the same arrays that forgets
    what scipy knows of them (sorted indices, canonical format), so that the next pass
    needing it scans the indices again: 10 ms per matrix of a 10⁶-spring network.
    """
    return matrix if type(matrix) is sp.csr_matrix else sp.csr_matrix(matrix)


def same_pattern(first: sp.csr_matrix, second: sp.csr_matrix) -> bool:
    """Whether two CSR matrices store the same entries in the same order, without duplicates
    (canonical format): then their sums of products can be taken on ``.data`` directly, in
    place of scipy's pattern merges (the springs' ``F_x`` and ``F_v`` share their pattern)."""
    return (
        first.shape == second.shape
        and first.has_canonical_format
        and second.has_canonical_format
        and np.array_equal(first.indptr, second.indptr)
        and np.array_equal(first.indices, second.indices)
    )
