"""The sparse matrices of the scene analysis: keeping what scipy knows of a CSR matrix.

(The numba twins of the pair-Jacobian assembly, the free-coordinate restriction and the
mass scaling that lived here were deleted in issue 21: with them, ``Scene.stable_step``
of a 10⁵-10⁶-spring cloth or random network was 0.9-1.5× the numpy/scipy path, median
≈ 1.1×, below the 1.5× an optimization must pay; the assembly alone was 1.6-3.6×, the
restriction and the mass scaling 0.75-1.3×.)
"""

from __future__ import annotations

from typing import Any

import scipy.sparse as sp

__all__ = ["as_csr"]


def as_csr(matrix: Any) -> sp.csr_matrix:
    """``matrix`` itself when it is a :class:`scipy.sparse.csr_matrix`, else its conversion.

    ``sp.csr_matrix(A)`` of a CSR ``A`` is a new wrapper of the same arrays that forgets
    what scipy knows of them (sorted indices, canonical format), so that the next pass
    needing it scans the indices again: 10 ms per matrix of a 10⁶-spring network.
    """
    return matrix if type(matrix) is sp.csr_matrix else sp.csr_matrix(matrix)
