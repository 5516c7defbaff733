"""Neighbour search over a k-d tree and vectorized pair sums.

Every SPH sum in dampstab runs over a flat list of (target, source) pairs found
by :class:`scipy.spatial.cKDTree` and is reduced with :func:`numpy.bincount` or
a sparse matrix product: no Python loop per particle or pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._validation import InvalidParameterError, as_finite_array, as_finite_float

__all__ = ["NeighbourPairs", "neighbour_pairs", "as_positions"]

IntArray = NDArray[np.intp]
FloatArray = NDArray[np.float64]


def as_positions(
    value: ArrayLike, name: str = "positions", *, dim: int | None = None
) -> FloatArray:
    """Validate an ``(n, d)`` array of points (a 1-D array means ``d = 1``)."""
    arr = as_finite_array(value, name)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] not in (1, 2, 3):
        raise InvalidParameterError(
            f"{name} must have shape (n, d) with d in 1..3, got {arr.shape}"
        )
    if dim is not None and arr.shape[1] != dim:
        raise InvalidParameterError(f"{name} must be {dim}-dimensional, got shape {arr.shape}")
    return arr


@dataclass(frozen=True)
class NeighbourPairs:
    """All (target, source) pairs closer than a cut-off radius.

    Attributes
    ----------
    target : ndarray of intp, shape (n_pairs,)
        Index of the evaluation point ``a``.
    source : ndarray of intp, shape (n_pairs,)
        Index of the particle ``b``.
    displacement : ndarray, shape (n_pairs, d)
        ``x_a - x_b``.
    distance : ndarray, shape (n_pairs,)
        ``|x_a - x_b|``.
    n_targets, n_sources : int
        Number of evaluation points and of particles.
    """

    target: IntArray
    source: IntArray
    displacement: FloatArray
    distance: FloatArray
    n_targets: int
    n_sources: int

    def sum(self, pair_values: ArrayLike) -> FloatArray:
        """Sum per-pair values onto their targets.

        Parameters
        ----------
        pair_values : array_like, shape (n_pairs, ...)

        Returns
        -------
        ndarray, shape (n_targets, ...)
        """
        values = np.asarray(pair_values, dtype=float)
        if values.ndim == 1:
            return np.bincount(self.target, weights=values, minlength=self.n_targets)
        flat = values.reshape(values.shape[0], -1)
        out = np.column_stack(
            [np.bincount(self.target, weights=col, minlength=self.n_targets) for col in flat.T]
        )
        return out.reshape((self.n_targets,) + values.shape[1:])

    def matrix(self, pair_weights: ArrayLike) -> sp.csr_array:
        """Sparse ``(n_targets, n_sources)`` matrix with the pair weights (duplicates summed)."""
        return sp.csr_array(
            (np.asarray(pair_weights, dtype=float), (self.target, self.source)),
            shape=(self.n_targets, self.n_sources),
        )


def neighbour_pairs(
    positions: ArrayLike,
    radius: float,
    at: ArrayLike | None = None,
    *,
    include_self: bool = True,
) -> NeighbourPairs:
    """Find all pairs closer than ``radius`` with a k-d tree.

    Parameters
    ----------
    positions : array_like, shape (n, d)
        Particle positions (the sources).
    radius : float
        Cut-off distance (the kernel's support radius); pairs with
        ``distance <= radius`` are returned (the kernel vanishes at ``radius``).
    at : array_like, shape (m, d), optional
        Evaluation points (the targets). Default: the particles themselves,
        every unordered pair returned in both directions.
    include_self : bool, optional
        With ``at=None``, also return the ``n`` pairs ``(a, a)`` (the self
        contribution to a density). Ignored when ``at`` is given: a target
        that coincides with a particle is always paired with it.

    Returns
    -------
    NeighbourPairs

    Notes
    -----
    Uses :meth:`scipy.spatial.cKDTree.query_pairs` (``at=None``) or
    :meth:`~scipy.spatial.cKDTree.sparse_distance_matrix` with
    ``output_type="ndarray"``, so the pair list is built in compiled code.

    Examples
    --------
    >>> pairs = neighbour_pairs([[0.0], [1.0], [3.0]], 1.5, include_self=False)
    >>> pairs.target.tolist(), pairs.source.tolist()
    ([0, 1], [1, 0])
    """
    x = as_positions(positions)
    cutoff = as_finite_float(radius, "radius")
    if cutoff <= 0:
        raise InvalidParameterError(f"radius must be > 0, got {cutoff:g}")
    tree = cKDTree(x)
    if at is None:
        unordered = tree.query_pairs(cutoff, output_type="ndarray").astype(np.intp, copy=False)
        first, second = unordered[:, 0], unordered[:, 1]
        parts_t = [first, second]
        parts_s = [second, first]
        if include_self:
            own = np.arange(x.shape[0], dtype=np.intp)
            parts_t.insert(0, own)
            parts_s.insert(0, own)
        target = np.concatenate(parts_t)
        source = np.concatenate(parts_s)
        targets_x = x
    else:
        targets_x = as_positions(at, "at", dim=x.shape[1])
        found = cKDTree(targets_x).sparse_distance_matrix(tree, cutoff, output_type="ndarray")
        target = found["i"].astype(np.intp, copy=False)
        source = found["j"].astype(np.intp, copy=False)
    displacement = targets_x[target] - x[source]
    distance = np.sqrt(np.einsum("pk,pk->p", displacement, displacement))
    return NeighbourPairs(
        target=target,
        source=source,
        displacement=displacement,
        distance=distance,
        n_targets=targets_x.shape[0],
        n_sources=x.shape[0],
    )
