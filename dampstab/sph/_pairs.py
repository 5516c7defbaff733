"""The pairs of an SPH force: the Verlet list, the geometry inside the support, the memo.

:class:`~dampstab.sph.force.SPHForce` finds its pairs here. The candidates are the
pairs of a k-d tree search closer than ``(1 + _SKIN) H`` (``H`` the support radius),
reused until a particle has moved ``_REBUILD_AT`` of the skin; at each call they are
filtered to the support and kept in one canonical (first, second) order, so a force
with a history gives, bit for bit, what a fresh one does. :class:`_Memo` keeps the
last candidates, the last geometry (pairs, kernel values, summation densities) and
the force factors computed from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .kernels import Kernel
from .neighbours import check_pair_count

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: Verlet skin of the neighbour candidates, as a fraction of the support radius ``H``.
_SKIN = 0.25
#: The candidates are rebuilt once a particle has moved this fraction of the skin
#: (< 1/2, with a margin so that rounding cannot let a pair slip inside ``H`` unseen).
_REBUILD_AT = 0.45


@dataclass(frozen=True)
class _Candidates:
    """Pairs closer than ``(1 + _SKIN) H`` at ``anchor``, (first, second) ascending."""

    anchor: FloatArray  # (k, d), a private copy of the positions they were found at
    first: IntArray
    second: IntArray


@dataclass(frozen=True)
class _Geometry:
    """The pairs inside the support at one configuration, their kernel values and the densities.

    Everything the force, the densities and the internal energy share, on the SPH
    particles (local indices); the pairs are in (first, second) order whichever
    candidate list they were filtered from, so the sums below are the same, bit
    for bit, as from a fresh search.
    """

    positions: FloatArray  # (k, d), private copies of the inputs it was computed from
    masses: FloatArray
    first: IntArray  # local indices, first < second, r < H
    second: IntArray
    displacement: FloatArray  # (d, p), component-major: x_first - x_second
    distance: FloatArray
    value: FloatArray  # W(r)
    over_r: FloatArray  # W'(r)/r
    mass_product: FloatArray  # m_first m_second
    density: FloatArray  # (k,) summation densities, self term included


@dataclass(frozen=True)
class _ForceFactors:
    """The parts of the pair force fixed by the geometry (velocity-free), for one scene size.

    With them the force is ``c_ij = pressure + viscous · (v_ij·x_ij)`` (laminar,
    ``β = 0``) scattered along ``±x_ij``: a handful of passes over the pairs.
    """

    geometry: _Geometry
    n: int  # number of particles in the scene (rows of the force array)
    pressure: FloatArray  # -m_i m_j (P_i + P_j) W'/r
    mm_over_r: FloatArray  # -m_i m_j W'/r
    h_over_denominator: FloatArray  # h / (r² + ε h²): μ_ij = (v_ij·x_ij) h / (r² + ε h²)
    inverse_mean_density: FloatArray  # 1 / ρ̄_ij
    viscous: FloatArray  # -m_i m_j W'/r (-α c) h / ((r² + ε h²) ρ̄_ij): the Π term per v_ij·x_ij
    scatter_index: IntArray  # (2 d p,): row-major (particle, component) targets of ±x_ij
    scatter_displacement: FloatArray  # (2, d, p): x_ij for `first`, -x_ij for `second`


class _Memo:
    """The mutable cache of an :class:`SPHForce` (not part of its value).

    ``candidates`` (a Verlet list) lets successive evaluations skip the k-d tree
    while no particle has moved far; ``geometry`` lets the energy meter and the
    next force evaluation at the same positions (symplectic Euler measures at
    ``x_{n+1}``, then evaluates there) share one neighbour pass; ``factors`` holds
    the velocity-free pair factors of that geometry (numpy path); ``self_values``
    ``W(0)`` by dimension. Each entry is replaced whole by one assignment, so a
    concurrent reader sees an old or a new entry, never a mixed one.
    """

    __slots__ = ("candidates", "geometry", "factors", "self_values")

    def __init__(self) -> None:
        self.candidates: _Candidates | None = None
        self.geometry: _Geometry | None = None
        self.factors: _ForceFactors | None = None
        self.self_values: dict[int, float] = {}  # W(0) by dimension

    # A pickled or copied force starts with an empty cache: the cached arrays grow with
    # the number of pairs, and a copy sharing them would share a mutable cache.
    def __reduce__(self) -> tuple[type[_Memo], tuple[()]]:
        return (_Memo, ())


def candidate_pairs(
    memo: _Memo, xs: FloatArray, support: float, name: str
) -> tuple[IntArray, IntArray]:
    """A superset of the pairs closer than ``support``: the Verlet list, rebuilt when stale.

    Pairs farther apart than ``(1 + _SKIN) H`` when the list was built are
    still farther than ``H`` while no particle has moved more than
    ``_REBUILD_AT · _SKIN · H`` (< half the skin) since then.
    """
    skin = _SKIN * support
    cached = memo.candidates
    if cached is not None and cached.anchor.shape == xs.shape:
        moved = xs - cached.anchor
        largest = float(np.max(np.einsum("ik,ik->i", moved, moved), initial=0.0))
        # `not <=` rebuilds on NaN too (positions are checked finite before this point)
        if largest <= (_REBUILD_AT * skin) ** 2:
            return cached.first, cached.second
    check_pair_count(xs, support + skin, what=f"SPH force {name!r}")
    pairs = cKDTree(xs).query_pairs(support + skin, output_type="ndarray")
    # a canonical order, (first, second) ascending, so that the sums over pairs do not
    # depend on which list they came from; sorting one int64 key is 10x faster than lexsort
    k = np.intp(xs.shape[0])
    key = np.sort(pairs[:, 0].astype(np.intp) * k + pairs[:, 1])
    first = key // k
    second = key - first * k
    memo.candidates = _Candidates(xs.copy(), first, second)
    return first, second


def pair_geometry(
    memo: _Memo, xs: FloatArray, ms: FloatArray, w: Kernel, h: float, name: str
) -> _Geometry:
    """Pairs inside the support, ``W``, ``W'/r`` and the summation densities at ``xs``.

    Memoized on the exact positions and masses (one comparison of ``k d``
    numbers), so that the internal energy and the force at the same state
    share one neighbour pass.
    """
    cached = memo.geometry
    if (
        cached is not None
        and cached.positions.shape == xs.shape
        and np.array_equal(cached.positions, xs)
        and np.array_equal(cached.masses, ms)
    ):
        return cached
    support = w.support_factor * h
    first, second = candidate_pairs(memo, xs, support, name)
    k, d = xs.shape
    columns = np.ascontiguousarray(xs.T)  # (d, k): np.take on rows of 1-D arrays is fast
    displacement = np.empty((d, first.size))
    for c in range(d):
        np.subtract(columns[c].take(first), columns[c].take(second), out=displacement[c])
    squared = np.einsum("kp,kp->p", displacement, displacement)
    # r² < H² keeps exactly the pairs with r < H (sqrt(fl(H²)) = H); those with r = H
    # or beyond contribute W = W' = 0, and a pair inside gets s = r/H <= 1
    inside = squared < support * support
    if not inside.all():
        keep = np.flatnonzero(inside)
        first, second = first.take(keep), second.take(keep)
        displacement = displacement.take(keep, axis=1)
        squared = squared.take(keep)
    distance = np.sqrt(squared)
    value, over_r = w._value_and_gradient_factor(distance / support, support)
    m_first, m_second = ms.take(first), ms.take(second)
    density = (
        ms * self_value(memo, w, support)
        + np.bincount(first, m_second * value, minlength=k)
        + np.bincount(second, m_first * value, minlength=k)
    )
    geometry = _Geometry(
        positions=xs.copy(),
        masses=ms.copy(),
        first=first,
        second=second,
        displacement=displacement,
        distance=distance,
        value=value,
        over_r=over_r,
        mass_product=m_first * m_second,
        density=density,
    )
    memo.geometry = geometry
    return geometry


def self_value(memo: _Memo, w: Kernel, support: float) -> float:
    """``W(0)``, the self term of the summation density (memoized by dimension)."""
    value = memo.self_values.get(w.dim)
    if value is None:
        value = float(w._value_and_gradient_factor(np.zeros(1), support)[0][0])
        memo.self_values[w.dim] = value
    return value
