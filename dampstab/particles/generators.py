"""Generators of common scenes: a chain, a grid (cloth) and a random spring block.

All connectivity is built with index arithmetic or a k-d tree, vectorized (no
Python loop per particle or spring), so million-spring scenes are quick to make.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError, as_finite_float, check_positive
from dampstab.particles.forces import Force, Gravity, LinearDrag, Springs
from dampstab.particles.scene import Scene

__all__ = ["chain", "grid", "random_block"]


def _count(value: int, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InvalidParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _extra_forces(gravity: object, drag: float) -> list[Force]:
    terms: list[Force] = []
    if gravity is not None:
        terms.append(Gravity(np.atleast_1d(np.asarray(gravity, dtype=float))))
    if drag:
        terms.append(LinearDrag(check_positive(drag, "drag", allow_zero=True)))
    return terms


def chain(
    n: int,
    k: float,
    c: float = 0.0,
    mass: float = 1.0,
    *,
    fixed_ends: bool = True,
    spacing: float = 1.0,
    dimension: int = 1,
    prestrain: float = 0.0,
    gravity: object = None,
    drag: float = 0.0,
) -> Scene:
    """A chain of ``n`` equal masses joined by equal springs along the first axis.

    Parameters
    ----------
    n : int
        Number of moving masses (≥ 1).
    k, c : float
        Spring stiffness (> 0) and damping (≥ 0).
    mass : float
        Mass of each particle (> 0).
    fixed_ends : bool, optional
        If True (default), two pinned particles close the chain at both ends:
        ``n + 2`` particles, ``n + 1`` springs (the fixed-fixed chain). Otherwise
        ``n`` free particles and ``n − 1`` springs.
    spacing : float, optional
        Initial distance between neighbours (> 0).
    dimension : int, optional
        1, 2 or 3; the chain lies on the first axis.
    prestrain : float, optional
        Rest length ``(1 + prestrain) · spacing``: positive compresses the
        chain (so in 2-D and 3-D its transverse modes buckle), negative stretches it.
    gravity : array_like, shape (dimension,), optional
        Adds a ``Gravity`` term named "gravity".
    drag : float, optional
        Adds a ``LinearDrag`` term named "drag" when > 0.

    Returns
    -------
    Scene
        The springs are one term named "springs".

    Notes
    -----
    The fixed-fixed 1-D chain has the natural frequencies
    ``ω_j = 2 √(k/m) sin(jπ / (2(n+1)))``, j = 1..n.

    Examples
    --------
    >>> chain(3, k=1.0).n_particles
    5
    """
    n = _count(n, "n", 1)
    k = float(check_positive(k, "k"))
    c = float(check_positive(c, "c", allow_zero=True))
    mass = float(check_positive(mass, "mass"))
    spacing = float(check_positive(spacing, "spacing"))
    prestrain = as_finite_float(prestrain, "prestrain")
    if dimension not in (1, 2, 3):
        raise InvalidParameterError(f"dimension must be 1, 2 or 3, got {dimension!r}")
    if prestrain <= -1:
        raise InvalidParameterError(f"prestrain must be > -1, got {prestrain}")
    total = n + 2 if fixed_ends else n
    positions = np.zeros((total, dimension))
    positions[:, 0] = spacing * np.arange(total)
    pairs = np.column_stack([np.arange(total - 1), np.arange(1, total)])
    springs = Springs(pairs, k=k, rest_length=(1.0 + prestrain) * spacing, c=c, name="springs")
    fixed = [0, total - 1] if fixed_ends else None
    return Scene(positions, mass, (springs, *_extra_forces(gravity, drag)), fixed=fixed)


def grid_pairs(nx: int, ny: int, *, shear: bool = True, bending: bool = False) -> NDArray[np.intp]:
    """Spring pairs of an ``nx × ny`` grid (particle ``i + nx·j`` at column ``i``, row ``j``).

    Structural springs join horizontal and vertical neighbours; ``shear`` adds
    both diagonals of every cell, ``bending`` the second neighbours along rows
    and columns (the classic mass-spring cloth of Provot 1995).

    Examples
    --------
    >>> grid_pairs(2, 2, shear=False).tolist()
    [[0, 1], [2, 3], [0, 2], [1, 3]]
    """
    index = np.arange(nx * ny).reshape(ny, nx)
    groups = [
        (index[:, :-1], index[:, 1:]),
        (index[:-1, :], index[1:, :]),
    ]
    if shear:
        groups += [(index[:-1, :-1], index[1:, 1:]), (index[:-1, 1:], index[1:, :-1])]
    if bending:
        groups += [(index[:, :-2], index[:, 2:]), (index[:-2, :], index[2:, :])]
    return np.concatenate([np.column_stack([a.ravel(), b.ravel()]) for a, b in groups]).astype(
        np.intp
    )


def grid(
    nx: int,
    ny: int,
    k: float,
    c: float = 0.0,
    mass: float = 1.0,
    *,
    spacing: float = 1.0,
    dimension: int = 3,
    shear: bool = True,
    bending: bool = False,
    pinned: str = "top-corners",
    gravity: object = None,
    drag: float = 0.0,
    clamp_compression: bool = False,
) -> Scene:
    """A mass-spring cloth: an ``nx × ny`` grid of particles in the x-y plane.

    Parameters
    ----------
    nx, ny : int
        Particles per row and per column (≥ 2).
    k, c : float
        Stiffness (> 0) and damping (≥ 0) of every spring.
    mass : float
        Mass of each particle (> 0).
    spacing : float, optional
        Distance between grid neighbours.
    dimension : int, optional
        2 or 3 (3 lets the cloth move out of its plane).
    shear, bending : bool, optional
        Which spring families to add (see :func:`grid_pairs`).
    pinned : {"top-corners", "top-row", "none"}, optional
        Which particles are fixed (the top row is ``j = ny − 1``).
    gravity : array_like, optional
        Adds a ``Gravity`` term.
    drag : float, optional
        Adds a ``LinearDrag`` term when > 0.
    clamp_compression : bool, optional
        Passed to :class:`~dampstab.particles.forces.Springs`.

    Returns
    -------
    Scene
        Springs at rest in the initial flat state, one term named "springs".

    Examples
    --------
    >>> cloth = grid(3, 3, k=10.0)
    >>> len(cloth.force_terms[0].pairs), int(cloth.fixed.sum())
    (20, 2)
    """
    nx = _count(nx, "nx", 2)
    ny = _count(ny, "ny", 2)
    k = float(check_positive(k, "k"))
    c = float(check_positive(c, "c", allow_zero=True))
    spacing = float(check_positive(spacing, "spacing"))
    if dimension not in (2, 3):
        raise InvalidParameterError(f"dimension must be 2 or 3 for a grid, got {dimension!r}")
    cols, rows = np.meshgrid(np.arange(nx), np.arange(ny))
    positions = np.zeros((nx * ny, dimension))
    positions[:, 0] = spacing * cols.ravel()
    positions[:, 1] = spacing * rows.ravel()
    pairs = grid_pairs(nx, ny, shear=shear, bending=bending)
    springs = Springs.at_rest(positions, pairs, k=k, c=c, clamp_compression=clamp_compression)
    top = nx * (ny - 1)
    pins = {
        "top-corners": [top, nx * ny - 1],
        "top-row": list(range(top, nx * ny)),
        "none": None,
    }
    if pinned not in pins:
        raise InvalidParameterError(
            f"pinned must be one of top-corners, top-row, none; got {pinned!r}"
        )
    return Scene(positions, mass, (springs, *_extra_forces(gravity, drag)), fixed=pins[pinned])


def random_block(
    n: int,
    k: float = 1.0,
    c: float = 0.0,
    mass: float = 1.0,
    *,
    dimension: int = 2,
    neighbours: int = 6,
    prestrain: float = 0.0,
    mass_spread: float = 0.0,
    seed: int | None = 0,
    fixed: str = "none",
) -> Scene:
    """A random spring network: ``n`` particles uniform in the unit block.

    Each particle is joined to its ``neighbours`` nearest particles (a k-d tree
    query; each pair once), so the network has about ``n · neighbours / 2 · 1.3``
    springs.

    Parameters
    ----------
    n : int
        Number of particles (> neighbours).
    k, c : float
        Stiffness (> 0) and damping (≥ 0).
    mass : float
        Mean particle mass (> 0).
    dimension : int, optional
        1, 2 or 3.
    neighbours : int, optional
        Nearest neighbours joined to each particle (≥ 1).
    prestrain : float, optional
        Rest lengths are ``(1 + prestrain)`` times the initial distances: > 0
        is a compressed network (negative transverse stiffness), < 0 a
        stretched one.
    mass_spread : float, optional
        Masses uniform in ``mass · [1 − s, 1 + s]``, ``0 ≤ s < 1``.
    seed : int or None, optional
        Random seed (reproducible by default).
    fixed : {"none", "boundary"}, optional
        "boundary" pins particles within 5 % of the block's faces along the first axis.

    Returns
    -------
    Scene

    Examples
    --------
    >>> block = random_block(50, neighbours=4, seed=1)
    >>> block.n_particles, block.dimension
    (50, 2)
    """
    from scipy.spatial import cKDTree  # (only random_block needs scipy.spatial)

    n = _count(n, "n", 2)
    neighbours = _count(neighbours, "neighbours", 1)
    if neighbours >= n:
        raise InvalidParameterError(f"neighbours must be < n = {n}, got {neighbours}")
    if dimension not in (1, 2, 3):
        raise InvalidParameterError(f"dimension must be 1, 2 or 3, got {dimension!r}")
    k = float(check_positive(k, "k"))
    c = float(check_positive(c, "c", allow_zero=True))
    mass = float(check_positive(mass, "mass"))
    prestrain = as_finite_float(prestrain, "prestrain")
    if prestrain <= -1:
        raise InvalidParameterError(f"prestrain must be > -1, got {prestrain}")
    spread = as_finite_float(mass_spread, "mass_spread")
    if not 0 <= spread < 1:
        raise InvalidParameterError(f"mass_spread must be in [0, 1), got {spread}")
    rng = np.random.default_rng(seed)
    positions = rng.random((n, dimension))
    masses = mass * (1.0 + spread * (2.0 * rng.random(n) - 1.0))
    _, nearest = cKDTree(positions).query(positions, k=neighbours + 1)
    first = np.repeat(np.arange(n), neighbours)
    second = nearest[:, 1:].ravel()
    pairs = np.unique(np.sort(np.column_stack([first, second]), axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    distance = np.linalg.norm(positions[pairs[:, 1]] - positions[pairs[:, 0]], axis=1)
    springs = Springs(pairs, k=k, rest_length=(1.0 + prestrain) * distance, c=c, name="springs")
    if fixed == "none":
        pins = None
    elif fixed == "boundary":
        pins = np.flatnonzero((positions[:, 0] < 0.05) | (positions[:, 0] > 0.95))
    else:
        raise InvalidParameterError(f"fixed must be 'none' or 'boundary', got {fixed!r}")
    return Scene(positions, masses, (springs,), fixed=pins)
