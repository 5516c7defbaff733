"""Neighbour search over a k-d tree and vectorized pair sums.

Every SPH sum in dampstab runs over a flat list of (target, source) pairs found
by :class:`scipy.spatial.cKDTree` and is reduced with :func:`numpy.bincount` or
a sparse matrix product: no Python loop per particle or pair.

Bounded work
------------
A pair list grows with the square of the particles inside one support radius
(2,000 particles in one support are two million pairs). Before a pair list is
built, :func:`check_pair_count` estimates its length and refuses one longer
than :data:`MAX_PAIRS` (10⁷ unordered pairs, about 1 GB of pair data) with an
:class:`~dampstab._validation.InvalidParameterError` naming the estimate and
the limit. The estimate is a cell-grid upper bound (cells of side ``radius``:
``(3^d Σ c² − n)/2`` for ``c`` particles per cell, one ``numpy.unique``), and only
where that bound exceeds the limit the exact count
(:meth:`scipy.spatial.cKDTree.count_neighbors`, cheap on dense clusters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from .._validation import InvalidParameterError, as_finite_array, as_finite_float

__all__ = ["MAX_PAIRS", "NeighbourPairs", "check_pair_count", "neighbour_pairs", "as_positions"]

#: most unordered pairs closer than the cut-off that one pair list may hold
MAX_PAIRS = 10_000_000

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


def _grid_pair_bound(x: FloatArray, radius: float) -> float:
    """An upper bound of the unordered pairs closer than ``radius``, from a cell grid.

    With cells of side ``radius`` a pair lies in one cell or two adjacent ones, and
    ``c_a c_b ≤ (c_a² + c_b²)/2`` gives ``Σ_a Σ_{b adjacent} c_a c_b ≤ 3^d Σ c²``.
    """
    n, d = x.shape
    if n < 2:
        return 0.0
    with np.errstate(all="ignore"):
        cells = np.floor((x - x.min(axis=0)) / radius)
    if not np.all(np.isfinite(cells)):  # a scale beyond the float range: no cheap bound
        return math.inf
    extent = cells.max(axis=0) + 1.0
    if float(np.prod(extent)) < 2.0**52:
        key = cells[:, 0]
        for c in range(1, d):
            key = key * extent[c] + cells[:, c]
        _, counts = np.unique(key, return_counts=True)
    else:
        _, counts = np.unique(cells, axis=0, return_counts=True)
    counts = counts.astype(float)
    return max(0.0, (3.0**d * float(np.dot(counts, counts)) - n) / 2.0)


def check_pair_count(
    x: FloatArray, radius: float, *, what: str = "positions", limit: int | None = None
) -> None:
    """Refuse a pair list of more than ``limit`` (default :data:`MAX_PAIRS`) pairs.

    Parameters
    ----------
    x : ndarray, shape (n, d)
        The points.
    radius : float
        The cut-off of the pair search.
    what : str, optional
        What the points are, for the message.
    limit : int, optional
        Most unordered pairs allowed.

    Raises
    ------
    InvalidParameterError
        If there are more unordered pairs closer than ``radius``; the message
        gives their number, the limit and the mean number of neighbours.

    Examples
    --------
    >>> check_pair_count(np.zeros((2000, 1)), 0.1, limit=10**6)
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: positions: 1999000 pairs closer than 0.1 ...
    """
    top = MAX_PAIRS if limit is None else limit
    if _grid_pair_bound(x, radius) <= top:
        return
    n = x.shape[0]
    tree = cKDTree(x)
    pairs = (int(tree.count_neighbors(tree, radius)) - n) // 2
    if pairs > top:
        raise InvalidParameterError(
            f"{what}: {pairs} pairs closer than {radius:g} ({2 * pairs / n:.0f} neighbours "
            f"per particle on average), more than the limit of {top} pairs: too many "
            "particles inside one support radius (reduce h or the particle count)"
        )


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
    if at is None:
        check_pair_count(x, cutoff)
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
        target_tree = cKDTree(targets_x)
        if targets_x.shape[0] * x.shape[0] > MAX_PAIRS:
            found_pairs = int(target_tree.count_neighbors(tree, cutoff))
            if found_pairs > MAX_PAIRS:
                raise InvalidParameterError(
                    f"at: {found_pairs} (target, particle) pairs closer than {cutoff:g}, more "
                    f"than the limit of {MAX_PAIRS} pairs (fewer targets or a smaller radius)"
                )
        found = target_tree.sparse_distance_matrix(tree, cutoff, output_type="ndarray")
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
