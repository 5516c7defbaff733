"""Meshes in: from_mesh and a scene file's [mesh] table, on meshes meshio writes in every format."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")

from dampstab._validation import InvalidParameterError, SceneError  # noqa: E402
from dampstab.particles import Scene, from_mesh, load_scene  # noqa: E402
from dampstab.particles.forces import Gravity, Springs  # noqa: E402
from dampstab.particles.mesh import MeshError  # noqa: E402

#: suffix -> meshio.write keyword arguments
FORMATS = {
    ".obj": {},
    ".ply": {},
    ".stl": {"binary": True},
    ".vtk": {},
    ".vtu": {},
    ".msh": {"file_format": "gmsh22", "binary": False},
}


def structured_grid(nx: int, ny: int, spacing: float = 0.5) -> meshio.Mesh:
    """A triangulated (nx × ny)-vertex grid in the z = 0 plane, built with numpy."""
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    points = np.column_stack([ix.ravel() * spacing, iy.ravel() * spacing, np.zeros(nx * ny)])
    v = (ix[:-1, :-1] * ny + iy[:-1, :-1]).ravel()
    tri = np.concatenate(
        [np.column_stack([v, v + ny, v + 1]), np.column_stack([v + ny, v + ny + 1, v + 1])]
    )
    return meshio.Mesh(points, [("triangle", tri)])


def cube_surface() -> meshio.Mesh:
    """The unit cube's surface, 2 triangles per face (8 vertices, 12 faces)."""
    points = np.array(list(itertools.product([0.0, 1.0], repeat=3)))
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    tri = np.array([t for a, b, c, d in quads for t in ([a, b, c], [a, c, d])])
    return meshio.Mesh(points, [("triangle", tri)])


def tetrahedra_block() -> meshio.Mesh:
    """The unit cube cut into 6 tetrahedra around its diagonal (0, 7): volume 1."""
    points = np.array(list(itertools.product([0.0, 1.0], repeat=3)))
    paths = itertools.permutations([4, 2, 1])  # the 6 monotone paths from 0 to 7
    tets = []
    for order in paths:
        a = order[0]
        b = a + order[1]
        tets.append([0, a, b, 7])
    return meshio.Mesh(points, [("tetra", np.array(tets))])


def write(tmp_path, mesh, suffix: str, name: str = "m"):
    path = tmp_path / f"{name}{suffix}"
    meshio.write(path, mesh, **FORMATS[suffix])
    return path


@pytest.mark.parametrize("suffix", list(FORMATS))
def test_every_format_gives_the_grid_edge_count(tmp_path, suffix):
    nx, ny = 5, 4
    path = write(tmp_path, structured_grid(nx, ny), suffix)
    scene = from_mesh(path, k=3.0, density=1.0)
    # independent count: horizontal + vertical + one diagonal per square
    expected = (nx - 1) * ny + nx * (ny - 1) + (nx - 1) * (ny - 1)
    assert scene.n_particles == nx * ny
    assert scene.force_term("mesh").n_springs == expected
    assert scene.source == str(path)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".vtk", ".vtu", ".msh"])
def test_formats_keep_vertex_order_and_rest_lengths(tmp_path, suffix):
    mesh = structured_grid(3, 3)
    scene = from_mesh(write(tmp_path, mesh, suffix), k=2.0, mass=1.0)
    np.testing.assert_array_equal(scene.positions, mesh.points)
    springs = scene.force_term("mesh")
    i, j = springs.pairs.T
    np.testing.assert_allclose(
        springs.rest_length, np.linalg.norm(mesh.points[j] - mesh.points[i], axis=1)
    )
    assert np.all(i < j)


def test_tetrahedron_has_six_edges_and_its_volume_as_mass(tmp_path):
    rng = np.random.default_rng(3)
    points = rng.normal(size=(4, 3))
    mesh = meshio.Mesh(points, [("tetra", np.array([[0, 1, 2, 3]]))])
    for suffix in (".vtu", ".vtk", ".msh"):
        scene = from_mesh(write(tmp_path, mesh, suffix), k=1.0, density=2.5)
        assert scene.force_term("mesh").n_springs == 6
        volume = abs(np.linalg.det(points[1:] - points[0])) / 6
        np.testing.assert_allclose(scene.masses, np.full(4, 2.5 * volume / 4), rtol=1e-13)


def test_cube_surface_edges_by_euler_formula(tmp_path):
    mesh = cube_surface()
    v, f = len(mesh.points), len(mesh.cells[0].data)
    for suffix in (".obj", ".stl", ".ply"):
        scene = from_mesh(write(tmp_path, mesh, suffix), k=1.0, density=1.0)
        assert scene.force_term("mesh").n_springs == v + f - 2  # V − E + F = 2


def test_lumped_masses_sum_to_density_area_thickness():
    mesh = structured_grid(7, 5, spacing=0.3)
    rng = np.random.default_rng(0)
    mesh.points[:, :2] += rng.uniform(-0.05, 0.05, size=(len(mesh.points), 2))
    tri = mesh.cells[0].data
    p = mesh.points
    area = 0.5 * np.abs(
        (p[tri[:, 1], 0] - p[tri[:, 0], 0]) * (p[tri[:, 2], 1] - p[tri[:, 0], 1])
        - (p[tri[:, 2], 0] - p[tri[:, 0], 0]) * (p[tri[:, 1], 1] - p[tri[:, 0], 1])
    )
    scene = from_mesh(mesh, k=1.0, density=1200.0, thickness=0.002)
    assert scene.masses.sum() == pytest.approx(1200.0 * 0.002 * area.sum(), rel=1e-14)


def test_tetra_block_masses_sum_to_density_volume(tmp_path):
    scene = from_mesh(write(tmp_path, tetrahedra_block(), ".vtu"), k=1.0, density=7.0)
    assert scene.masses.sum() == pytest.approx(7.0, rel=1e-14)
    # 12 cube edges + 6 face diagonals + the body diagonal
    assert scene.force_term("mesh").n_springs == 19


def test_uniform_mass_and_exactly_one_of_density_mass():
    mesh = structured_grid(3, 3)
    assert np.all(from_mesh(mesh, k=1.0, mass=0.5).masses == 0.5)
    with pytest.raises(InvalidParameterError, match="exactly one of density and mass"):
        from_mesh(mesh, k=1.0)
    with pytest.raises(InvalidParameterError, match="exactly one of density and mass"):
        from_mesh(mesh, k=1.0, mass=1.0, density=1.0)


def test_bending_springs_connect_opposite_vertices():
    nx, ny = 4, 3
    scene = from_mesh(structured_grid(nx, ny), k=1.0, mass=1.0, bending=0.1)
    bending = scene.force_term("bending")
    # one per interior edge: each shared by exactly two triangles
    squares = (nx - 1) * (ny - 1)
    interior = ((nx - 1) * ny + nx * (ny - 1) + squares) - 2 * ((nx - 1) + (ny - 1))
    assert bending.n_springs == interior
    assert np.all(bending.k == 0.1)
    structural = {tuple(p) for p in scene.force_term("mesh").pairs.tolist()}
    assert not structural & {tuple(p) for p in bending.pairs.tolist()}
    # the two triangles (0, 2, 1), (2, 3, 1) of one square share (1, 2): the other diagonal
    square = structured_grid(2, 2)
    assert from_mesh(square, k=1.0, mass=1.0, bending=True).force_term(
        "bending"
    ).pairs.tolist() == [[0, 3]]


def test_mesh_scene_analysis_matches_hand_built_springs():
    mesh = structured_grid(4, 3)
    fixed = [0, 3]
    scene = from_mesh(mesh, k=50.0, c=0.2, mass=0.1, fixed=fixed)
    tri = mesh.cells[0].data
    pairs = set()
    for a, b, c in tri.tolist():  # an independent, loop-based edge list
        for i, j in ((a, b), (b, c), (a, c)):
            pairs.add((min(i, j), max(i, j)))
    hand = Scene(
        mesh.points,
        0.1,
        [Springs.at_rest(mesh.points, sorted(pairs), k=50.0, c=0.2, name="mesh")],
        fixed=fixed,
    )
    a, b = scene.analyze(), hand.analyze()
    np.testing.assert_allclose(a.a_x, b.a_x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.a_v, b.a_v, rtol=1e-12, atol=1e-12)
    assert a.stable_step["symplectic_euler"] == pytest.approx(b.stable_step["symplectic_euler"])


def test_toml_mesh_table_relative_to_the_scene_file(tmp_path, monkeypatch):
    data = tmp_path / "data"
    data.mkdir()
    meshio.write(data / "cloth.obj", structured_grid(4, 4))
    scene_file = tmp_path / "cloth.toml"
    scene_file.write_text(
        '[mesh]\nfile = "data/cloth.obj"\nk = 40.0\nc = 0.1\ndensity = 0.5\nthickness = 0.01\n'
        "bending = true\nfixed = [0, 12]\n\n"
        '[[forces]]\ntype = "gravity"\ng = [0.0, 0.0, -9.81]\n\n'
        '[[forces]]\ntype = "drag"\nk = 0.01\n'
    )
    other = tmp_path / "elsewhere"
    other.mkdir()
    monkeypatch.chdir(other)  # the path is relative to the TOML file, not the working directory
    scene = load_scene(scene_file)
    assert [t.name for t in scene.force_terms] == ["mesh", "bending", "gravity", "drag"]
    assert isinstance(scene.force_terms[2], Gravity)
    assert scene.dimension == 3 and scene.fixed.sum() == 2
    ref = from_mesh(
        tmp_path / "data" / "cloth.obj", k=40.0, c=0.1, density=0.5, thickness=0.01, bending=True
    )
    np.testing.assert_array_equal(scene.masses, ref.masses)
    np.testing.assert_array_equal(scene.force_term("mesh").pairs, ref.force_term("mesh").pairs)
    assert np.isfinite(scene.stable_step("symplectic_euler"))


def test_toml_mesh_dimension_two_and_bad_keys(tmp_path):
    meshio.write(tmp_path / "g.vtu", structured_grid(3, 3))
    f = tmp_path / "s.toml"
    f.write_text('dimension = 2\n[mesh]\nfile = "g.vtu"\nk = 1.0\nmass = 1.0\n')
    assert load_scene(f).dimension == 2
    f.write_text('[mesh]\nfile = "g.vtu"\nk = 1.0\nmass = 1.0\nstiff = 2\n')
    with pytest.raises(SceneError, match=r"s.toml: mesh: unknown key 'stiff'"):
        load_scene(f)
    f.write_text('[mesh]\nfile = "g.vtu"\nk = 1.0\n')
    with pytest.raises(SceneError, match="exactly one of density and mass"):
        load_scene(f)
    f.write_text('[mesh]\nfile = "missing.obj"\nk = 1.0\nmass = 1.0\n')
    with pytest.raises(SceneError, match="missing.obj"):
        load_scene(f)
    f.write_text(
        "dimension = 3\n[particles]\nmass = 1.0\npositions = [[0, 0, 0]]\n"
        '[mesh]\nfile = "g.vtu"\nk = 1.0\nmass = 1.0\n'
    )
    with pytest.raises(SceneError, match=r"\[mesh\] or \[particles\], not both"):
        load_scene(f)


@pytest.mark.parametrize(
    ("points", "cells", "message"),
    [
        (np.eye(3), [("vertex", np.array([[0], [1], [2]]))], "no edges"),
        (
            np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]),
            [("triangle", np.array([[0, 1, 2]]))],
            "zero area",
        ),
        (
            np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]]),
            [("triangle", np.array([[0, 1, 2], [3, 2, 0]]))],
            "duplicate vertices: 1 and 3",
        ),
        (
            np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]),
            [("triangle", np.array([[0, 1, 2]]))],
            "vertex 3 belongs to no edge",
        ),
        (
            np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]),
            [("tetra", np.array([[0, 1, 2, 3]]))],
            "zero volume",
        ),
    ],
)
def test_bad_meshes_are_refused_naming_the_file(tmp_path, points, cells, message):
    path = tmp_path / "bad.vtu"
    meshio.write(path, meshio.Mesh(points, cells))
    with pytest.raises(MeshError, match=message) as info:
        from_mesh(path, k=1.0, mass=1.0)
    assert str(path) in str(info.value)


def test_unknown_format_special_and_unreadable_files(tmp_path):
    with pytest.raises(MeshError, match="unknown mesh format '.xyz'"):
        from_mesh(tmp_path / "a.xyz", k=1.0, mass=1.0)
    with pytest.raises(MeshError, match="is a character device"):
        from_mesh(_device_link(tmp_path), k=1.0, mass=1.0)
    garbage = tmp_path / "g.vtu"
    garbage.write_text("not xml at all")
    with pytest.raises(MeshError, match=r"g.vtu.*cannot read it"):
        from_mesh(garbage, k=1.0, mass=1.0)
    with pytest.raises(InvalidParameterError, match="a file name or a meshio.Mesh"):
        from_mesh(42, k=1.0, mass=1.0)


def _device_link(tmp_path):
    link = tmp_path / "zero.obj"
    link.symlink_to("/dev/zero")
    return link


def test_oversized_mesh_refused_before_meshio_reads(tmp_path, monkeypatch):
    import dampstab.particles.mesh as mesh_module

    path = write(tmp_path, structured_grid(3, 3), ".obj")
    monkeypatch.setattr(mesh_module, "SCENE_MAX_BYTES", 10)
    with pytest.raises(MeshError, match="more than the limit"):
        from_mesh(path, k=1.0, mass=1.0)


def test_edges_are_vectorized_on_a_large_grid():
    nx = ny = 120
    scene = from_mesh(structured_grid(nx, ny), k=1.0, mass=1.0, bending=True)
    assert scene.force_term("mesh").n_springs == (nx - 1) * ny + nx * (ny - 1) + (nx - 1) ** 2
