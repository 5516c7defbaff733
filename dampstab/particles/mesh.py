"""Meshes in: a surface or volume mesh (through meshio) as a scene of particles and springs.

:func:`from_mesh` turns a mesh into a :class:`~dampstab.particles.scene.Scene`:
every vertex a particle, every unique edge of its cells a spring at its rest
length, optionally bending springs across the shared edges of triangles, and
masses lumped from the cells (or uniform). A scene file's ``[mesh]`` table
(:func:`mesh_parts_from_table`) does the same with the mesh file named relative
to the scene file, and the ``[[forces]]`` entries then add to it.

The formats read are OBJ, PLY, STL, VTK, VTU and Gmsh MSH (:data:`MESH_FORMATS`);
meshio (``pip install dampstab[mesh]``) is imported only when a mesh is read.
Cells used: ``line``, ``triangle``, ``quad``, ``tetra`` (``vertex`` cells are
ignored; any other cell type is refused).

Examples
--------
>>> import numpy as np
>>> import meshio
>>> square = meshio.Mesh(
...     np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]]),
...     [("triangle", np.array([[0, 1, 2], [1, 3, 2]]))],
... )
>>> scene = from_mesh(square, k=10.0, density=2.0, bending=True)
>>> scene.force_term("mesh").pairs.tolist()
[[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
>>> scene.force_term("bending").pairs.tolist()
[[0, 3]]
>>> round(float(scene.masses.sum()), 12)  # density × area × thickness
2.0
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._io import SCENE_MAX_BYTES, _kind, _limit_text, _size_text
from dampstab._validation import InvalidParameterError, SceneError, as_finite_float
from dampstab.particles.forces import ConfigTable, Force, Springs
from dampstab.particles.scene import Scene

__all__ = ["MESH_FORMATS", "MeshError", "from_mesh", "mesh_parts", "mesh_parts_from_table"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: file suffix -> format read (meshio's reader for it)
MESH_FORMATS: dict[str, str] = {
    ".obj": "Wavefront OBJ",
    ".ply": "PLY",
    ".stl": "STL",
    ".vtk": "VTK (legacy)",
    ".vtu": "VTK XML unstructured grid",
    ".msh": "Gmsh MSH",
}

#: file suffix -> the meshio submodule that reads it
_READERS = {
    ".obj": "obj",
    ".ply": "ply",
    ".stl": "stl",
    ".vtk": "vtk",
    ".vtu": "vtu",
    ".msh": "gmsh",
}

#: the edges of each cell type used, as pairs of local vertex indices
_CELL_EDGES: dict[str, tuple[tuple[int, int], ...]] = {
    "line": ((0, 1),),
    "triangle": ((0, 1), (1, 2), (2, 0)),
    "quad": ((0, 1), (1, 2), (2, 3), (3, 0)),
    "tetra": ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)),
}
_IGNORED_CELLS = ("vertex",)

#: names of the force terms a mesh scene starts with
STRUCTURAL_NAME = "mesh"
BENDING_NAME = "bending"


class MeshError(SceneError):
    """A mesh is refused (unreadable, unknown format, no edges, degenerate or duplicate parts)."""


@dataclass(frozen=True)
class MeshParts:
    """What a mesh contributes to a scene.

    Attributes
    ----------
    positions : ndarray, shape (n, d)
    masses : ndarray, shape (n,)
    force_terms : tuple of Force
        The structural springs (named ``"mesh"``) and, with bending, the bending
        springs (``"bending"``).
    fixed : ndarray of int or None
    """

    positions: FloatArray
    masses: FloatArray
    force_terms: tuple[Force, ...]
    fixed: IntArray | None


# --------------------------------------------------------------------------- reading


def _check_mesh_file(path: Path) -> None:
    """Refuse what is not a regular file or is over the scene size limit, before meshio opens it."""
    name = str(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise MeshError(f"mesh file {name!r}: no such file") from None
    except OSError as exc:
        raise MeshError(f"mesh file {name!r}: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise MeshError(f"mesh file {name!r} is {_kind(info.st_mode)}, not a regular file")
    if info.st_size > SCENE_MAX_BYTES:
        raise MeshError(
            f"mesh file {name!r} is {_size_text(info.st_size)}, more than the limit of "
            f"{_limit_text(SCENE_MAX_BYTES)}"
        )


def _import_meshio() -> Any:
    try:
        import meshio
    except ImportError:  # pragma: no cover - meshio is in the test extra
        raise InvalidParameterError(
            "reading meshes needs meshio: pip install 'dampstab[mesh]'"
        ) from None
    return meshio


def read_mesh(path: str | os.PathLike[str]) -> Any:
    """Read a mesh file with meshio after checking it (a regular file, at most 64 MiB).

    Raises
    ------
    MeshError
        Naming the file: not a regular file, too large, an unknown format (the
        message lists :data:`MESH_FORMATS`), or a file meshio cannot read.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_FORMATS:
        known = ", ".join(f"{s} ({f})" for s, f in MESH_FORMATS.items())
        raise MeshError(
            f"mesh file {str(p)!r}: unknown mesh format {p.suffix!r}; use one of {known}"
        )
    _check_mesh_file(p)
    meshio = _import_meshio()
    readable = (OSError, ValueError, KeyError, IndexError, TypeError, EOFError, AssertionError)
    # the format's own reader: meshio.read() prints a failed reader's error and calls
    # sys.exit(1) (meshio 5.3), which a library must not do
    reader = getattr(meshio, _READERS[suffix]).read
    try:
        return reader(str(p))
    except (*readable, meshio.ReadError) as exc:  # ReadError derives from Exception only
        reason = str(exc).strip() or type(exc).__name__
        raise MeshError(
            f"mesh file {str(p)!r}: cannot read it as {MESH_FORMATS[suffix]}: {reason}"
        ) from None


# --------------------------------------------------------------------------- geometry


def _cells_by_type(mesh: Any, label: str) -> dict[str, IntArray]:
    """The mesh's cells of each used type, concatenated over its cell blocks."""
    blocks: dict[str, list[IntArray]] = {}
    for block in mesh.cells:
        kind = block.type
        if kind in _IGNORED_CELLS:
            continue
        if kind not in _CELL_EDGES:
            raise MeshError(
                f"{label}: cells of type {kind!r} are not supported (use {', '.join(_CELL_EDGES)})"
            )
        data = np.asarray(block.data)
        width = 2 if kind == "line" else {"triangle": 3, "quad": 4, "tetra": 4}[kind]
        if data.ndim != 2 or data.shape[1] != width or not np.issubdtype(data.dtype, np.integer):
            raise MeshError(f"{label}: {kind} cells must be integers of shape (m, {width})")
        blocks.setdefault(kind, []).append(data.astype(np.intp))
    return {kind: np.concatenate(parts) for kind, parts in blocks.items()}


def _unique_edges(cells: Mapping[str, IntArray]) -> IntArray:
    """The sorted unique edges (i < j) of all cells, shape (m, 2), lexicographic order."""
    parts = [
        cells[kind][:, list(edges)].reshape(-1, 2)
        for kind, edges in _CELL_EDGES.items()
        if kind in cells
    ]
    if not parts:
        return np.empty((0, 2), dtype=np.intp)
    edges = np.sort(np.concatenate(parts), axis=1)
    edges = edges[edges[:, 0] != edges[:, 1]]  # a collapsed cell is refused elsewhere
    return np.unique(edges, axis=0)


def _bending_pairs(triangles: IntArray, edges: IntArray, label: str) -> IntArray:
    """Opposite vertices of each pair of triangles sharing an edge (not already an edge)."""
    if triangles.shape[0] < 2:
        return np.empty((0, 2), dtype=np.intp)
    local = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])  # edge (a, b) and its opposite c
    corner = triangles[:, local].reshape(-1, 3)
    key = np.sort(corner[:, :2], axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, opposite = key[order], corner[order, 2]
    same_next = np.all(key[1:] == key[:-1], axis=1)
    # runs of equal edges: a manifold interior edge appears exactly twice
    starts = np.flatnonzero(np.concatenate(([True], ~same_next)))
    counts = np.diff(np.concatenate((starts, [key.shape[0]])))
    if np.any(counts > 2):
        i = starts[np.flatnonzero(counts > 2)[0]]
        raise MeshError(
            f"{label}: edge ({int(key[i, 0])}, {int(key[i, 1])}) is shared by "
            f"{int(counts.max())} triangles: bending springs need a manifold surface"
        )
    shared = starts[counts == 2]
    pairs = np.sort(np.stack((opposite[shared], opposite[shared + 1]), axis=1), axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    pairs = np.unique(pairs, axis=0)
    if pairs.size and edges.size:
        # a pair that is already an edge (a closed tetrahedral surface) keeps its one spring
        n = int(max(pairs.max(), edges.max())) + 1
        is_edge = np.isin(pairs[:, 0] * n + pairs[:, 1], edges[:, 0] * n + edges[:, 1])
        pairs = pairs[~is_edge]
    return pairs


def _triangle_areas(points: FloatArray, triangles: IntArray) -> FloatArray:
    p3 = np.pad(points, ((0, 0), (0, 3 - points.shape[1])))
    a, b, c = p3[triangles[:, 0]], p3[triangles[:, 1]], p3[triangles[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _tetra_volumes(points: FloatArray, tetra: IntArray) -> FloatArray:
    a, b, c, d = (points[tetra[:, i]] for i in range(4))
    return np.abs(np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)) / 6.0


def _longest_edge(points: FloatArray, cells: IntArray) -> FloatArray:
    k = cells.shape[1]
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    lengths = [np.linalg.norm(points[cells[:, j]] - points[cells[:, i]], axis=1) for i, j in pairs]
    return np.max(np.stack(lengths, axis=1), axis=1)


def _check_degenerate(points: FloatArray, cells: Mapping[str, IntArray], label: str) -> None:
    """Refuse triangles of zero area and tetrahedra of zero volume (to rounding)."""
    eps = np.finfo(float).eps
    for kind, measure, power, what in (
        ("triangle", _triangle_areas, 2, "area"),
        ("tetra", _tetra_volumes, 3, "volume"),
    ):
        if kind not in cells or points.shape[1] < power:
            continue
        size = measure(points, cells[kind])
        scale = _longest_edge(points, cells[kind]) ** power
        bad = size <= 4.0 * eps * scale
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise MeshError(
                f"{label}: {kind} {i} (vertices {cells[kind][i].tolist()}) is degenerate: "
                f"zero {what}"
            )


def _check_points(points: FloatArray, used: NDArray[np.bool_], label: str) -> None:
    if not np.all(np.isfinite(points)):
        i = int(np.flatnonzero(~np.all(np.isfinite(points), axis=1))[0])
        raise MeshError(f"{label}: vertex {i} is not finite: {points[i].tolist()}")
    _, first, inverse = np.unique(points, axis=0, return_index=True, return_inverse=True)
    if first.size < points.shape[0]:
        inverse = inverse.reshape(-1)
        twin = np.flatnonzero(first[inverse] != np.arange(points.shape[0]))[0]
        raise MeshError(
            f"{label}: duplicate vertices: {int(first[inverse[twin]])} and {int(twin)} "
            f"coincide at {points[twin].tolist()} (merge them)"
        )
    if not used.all():
        i = int(np.flatnonzero(~used)[0])
        raise MeshError(f"{label}: vertex {i} belongs to no edge")


def _lumped_masses(
    points: FloatArray,
    cells: Mapping[str, IntArray],
    density: float,
    thickness: float,
    label: str,
) -> FloatArray:
    """Masses lumped to the vertices: tetrahedra volumes (1/4 each), else surface areas (1/3)."""
    n = points.shape[0]
    if "tetra" in cells:
        tet = cells["tetra"]
        share = np.repeat(_tetra_volumes(points, tet) * density / 4.0, 4)
        return np.bincount(tet.ravel(), weights=share, minlength=n)
    faces = []
    if "triangle" in cells:
        faces.append((cells["triangle"], _triangle_areas(points, cells["triangle"])))
    if "quad" in cells:
        quad = cells["quad"]
        area = _triangle_areas(points, quad[:, [0, 1, 2]]) + _triangle_areas(
            points, quad[:, [0, 2, 3]]
        )
        faces.append((quad, area))
    if not faces:
        raise MeshError(
            f"{label}: density needs triangles, quads or tetrahedra to lump masses from; "
            "this mesh has only lines: give mass instead"
        )
    masses = np.zeros(n)
    for face, area in faces:
        k = face.shape[1]
        masses += np.bincount(
            face.ravel(), weights=np.repeat(area * thickness * density / k, k), minlength=n
        )
    return masses


# --------------------------------------------------------------------------- the scene


def _positive(value: Any, name: str) -> float:
    x = as_finite_float(value, name)
    if x <= 0:
        raise InvalidParameterError(f"{name} must be > 0, got {x:g}")
    return x


def mesh_parts(
    mesh: Any,
    *,
    k: ArrayLike,
    c: ArrayLike = 0.0,
    density: float | None = None,
    mass: ArrayLike | None = None,
    thickness: float = 1.0,
    bending: bool | float = False,
    fixed: ArrayLike | None = None,
    dimension: int | None = None,
    label: str = "mesh",
) -> MeshParts:
    """Positions, masses and springs of a meshio mesh (see :func:`from_mesh`)."""
    if (density is None) == (mass is None):
        raise InvalidParameterError("give exactly one of density and mass")
    points = np.asarray(mesh.points, dtype=float)
    if points.ndim != 2 or points.shape[0] == 0 or points.shape[1] not in (1, 2, 3):
        raise MeshError(
            f"{label}: the mesh has no points of dimension 1 to 3 (shape {points.shape})"
        )
    if dimension is not None:
        if dimension not in (1, 2, 3):
            raise InvalidParameterError(f"dimension must be 1, 2 or 3, got {dimension!r}")
        if dimension < points.shape[1]:
            dropped = points[:, dimension:]
            if np.any(dropped != 0):
                raise MeshError(
                    f"{label}: the mesh is not {dimension}-D: coordinates beyond the "
                    f"first {dimension} are not all zero"
                )
            points = points[:, :dimension]
        elif dimension > points.shape[1]:
            points = np.pad(points, ((0, 0), (0, dimension - points.shape[1])))
    n = points.shape[0]
    cells = _cells_by_type(mesh, label)
    for kind, data in cells.items():
        if data.size and (data.min() < 0 or data.max() >= n):
            raise MeshError(f"{label}: {kind} cells reference vertices outside 0..{n - 1}")
    edges = _unique_edges(cells)
    if edges.shape[0] == 0:
        raise MeshError(
            f"{label}: the mesh has no edges (no lines, triangles, quads or tetrahedra)"
        )
    for kind, data in cells.items():
        collapsed = np.zeros(data.shape[0], dtype=bool)
        for i in range(data.shape[1]):
            for j in range(i + 1, data.shape[1]):
                collapsed |= data[:, i] == data[:, j]
        if collapsed.any():
            i = int(np.flatnonzero(collapsed)[0])
            raise MeshError(
                f"{label}: {kind} {i} (vertices {data[i].tolist()}) repeats a vertex (degenerate)"
            )
    used = np.zeros(n, dtype=bool)
    used[edges.ravel()] = True
    _check_points(points, used, label)
    _check_degenerate(points, cells, label)

    if mass is not None:
        masses = np.broadcast_to(np.asarray(mass, dtype=float), (n,)).copy()
    else:
        rho = _positive(density, "density")
        h = _positive(thickness, "thickness")
        masses = _lumped_masses(points, cells, rho, h, label)

    terms: list[Force] = [Springs.at_rest(points, edges, k, c, name=STRUCTURAL_NAME)]
    if bending is not False and bending is not None:
        k_bend = k if bending is True else _positive(bending, "bending")
        pairs = _bending_pairs(cells.get("triangle", np.empty((0, 3), np.intp)), edges, label)
        if pairs.shape[0]:
            terms.append(Springs.at_rest(points, pairs, k_bend, c, name=BENDING_NAME))
    fixed_idx = None if fixed is None else np.asarray(fixed)
    return MeshParts(points, masses, tuple(terms), fixed_idx)


def from_mesh(
    path_or_mesh: str | os.PathLike[str] | Any,
    *,
    k: ArrayLike,
    c: ArrayLike = 0.0,
    density: float | None = None,
    mass: ArrayLike | None = None,
    thickness: float = 1.0,
    bending: bool | float = False,
    fixed: ArrayLike | None = None,
    dimension: int | None = None,
) -> Scene:
    """A scene of particles and springs from a mesh.

    Parameters
    ----------
    path_or_mesh : path-like or meshio.Mesh
        A mesh file (OBJ, PLY, STL, VTK, VTU or Gmsh MSH; a regular file of at most
        64 MiB) or a mesh already read.
    k : float or array_like, shape (m,)
        Spring stiffness of the m unique edges (≥ 0).
    c : float or array_like, shape (m,), optional
        Spring damping (≥ 0), also of the bending springs.
    density : float, optional
        Mass per unit volume: each tetrahedron's volume × density goes 1/4 to each
        of its vertices; without tetrahedra each triangle's (quad's) area ×
        ``thickness`` × density goes 1/3 (1/4) to each of its vertices.
    mass : float or array_like, shape (n,), optional
        The particle masses instead (exactly one of ``density`` and ``mass``).
    thickness : float, optional
        The thickness of a surface mesh (> 0), for ``density``.
    bending : bool or float, optional
        True: springs of stiffness ``k`` between the opposite vertices of every two
        triangles sharing an edge (named ``"bending"``); a number: their stiffness.
    fixed : array_like, optional
        Pinned vertices: indices, or a boolean mask of shape (n,).
    dimension : {1, 2, 3}, optional
        The scene's dimension; default the mesh points' (meshio reads most formats
        as 3-D). Dropped coordinates must be zero.

    Returns
    -------
    Scene
        Vertices as particles (at rest), the edges as the springs ``"mesh"`` at
        their rest lengths, in lexicographic order of (i, j), i < j.

    Raises
    ------
    MeshError
        Naming the file: not readable, unknown format, no edges, a cell type other
        than line, triangle, quad, tetra (and vertex), a degenerate triangle (zero
        area) or tetrahedron (zero volume), duplicate (coincident) vertices, or a
        vertex in no edge.
    InvalidParameterError
        For bad ``k``, ``c``, ``density``, ``mass``, ``thickness`` or ``fixed``, or
        both or neither of ``density`` and ``mass``.

    Notes
    -----
    Edges are found without a loop over cells: each cell type's local edge table
    gathers all (i, j) at once, rows are sorted and made unique.
    """
    if isinstance(path_or_mesh, (str, os.PathLike)):
        label = str(path_or_mesh)
        mesh = read_mesh(path_or_mesh)
    else:
        label = "mesh"
        mesh = path_or_mesh
        if not hasattr(mesh, "points") or not hasattr(mesh, "cells"):
            raise InvalidParameterError(
                f"from_mesh takes a file name or a meshio.Mesh, got {type(mesh).__name__}"
            )
    parts = mesh_parts(
        mesh,
        k=k,
        c=c,
        density=density,
        mass=mass,
        thickness=thickness,
        bending=bending,
        fixed=fixed,
        dimension=dimension,
        label=label,
    )
    return Scene(parts.positions, parts.masses, parts.force_terms, fixed=parts.fixed, source=label)


#: the keys of a scene file's [mesh] table
MESH_KEYS = ("file", "k", "c", "density", "mass", "thickness", "bending", "fixed")


def mesh_parts_from_table(
    table: Any, dimension: int | None, *, where: str, path: Path | None
) -> MeshParts:
    """A scene file's ``[mesh]`` table: ``file`` (relative to the scene file) and the
    keyword arguments of :func:`from_mesh`; every error is a SceneError naming the key."""
    if not isinstance(table, Mapping):
        raise SceneError(f"{where} must be a table ([mesh]), got {type(table).__name__}")
    cfg = ConfigTable(table, where)
    name = cfg.take_str("file")
    if not name:
        raise cfg.key_error("file", "must not be empty")
    file = Path(name)
    if not file.is_absolute() and path is not None:
        file = path.parent / file
    k = cfg.take_float("k", nonnegative=True)
    c = cfg.take_float("c", 0.0, nonnegative=True)
    density = cfg.take_float("density", None, positive=True)
    mass = cfg.take_raw("mass", None)
    thickness = cfg.take_float("thickness", 1.0, positive=True)
    bending = cfg.take_raw("bending", False)
    raw_fixed = cfg.take_raw("fixed", None)
    cfg.finish()
    if (density is None) == (mass is None):
        raise SceneError(f"{where}: give exactly one of density and mass")
    if not isinstance(bending, bool):
        bending = cfg.check_float("bending", bending, positive=True)
    mesh = read_mesh(file)
    n = int(np.asarray(mesh.points).shape[0])
    if mass is not None:
        mass = (
            cfg.check_array("mass", mass, (n,), positive=True)
            if isinstance(mass, list)
            else cfg.check_float("mass", mass, positive=True)
        )
    fixed = None
    if raw_fixed is not None:
        fixed = cfg.check_particle_set("fixed", cfg.check_indices("fixed", raw_fixed, n, (None,)))
    try:
        return mesh_parts(
            mesh,
            k=k,
            c=c,
            density=density,
            mass=mass,
            thickness=thickness,
            bending=bending,
            fixed=fixed,
            dimension=dimension,
            label=f"{where}: {file}",
        )
    except SceneError:
        raise
    except InvalidParameterError as exc:
        raise SceneError(f"{where}: {exc}") from None
