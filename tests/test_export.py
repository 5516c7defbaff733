"""Trajectories out: XDMF (+ HDF5) and PVD (+ VTU frames) read back with meshio equal the arrays."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")
pytest.importorskip("h5py")

from dampstab._io import OutputPathError  # noqa: E402
from dampstab.particles import Scene, chain, simulate  # noqa: E402
from dampstab.particles.export import check_trajectory_output, write_trajectory  # noqa: E402
from dampstab.particles.forces import Gravity, Springs  # noqa: E402


def _moving(scene: Scene, seed: int = 0) -> Scene:
    v = np.random.default_rng(seed).normal(size=scene.positions.shape)
    v[scene.fixed] = 0.0
    return scene.replace(velocities=v)


@pytest.fixture(params=[1, 2, 3], ids=["1-D", "2-D", "3-D"])
def run(request):
    d = request.param
    x = np.zeros((5, d))
    x[:, 0] = np.arange(5.0)
    scene = _moving(
        Scene(
            x,
            np.linspace(1.0, 2.0, 5),
            [Springs.at_rest(x, [[0, 1], [1, 2], [2, 3], [3, 4]], k=20.0, c=0.1)],
            fixed=[0],
        )
    )
    return scene, simulate(scene, "symplectic_euler", 0.01, 0.07)


def _check_frame(trajectory, scene, k, points, velocity, kinetic, energy):
    d = scene.dimension
    assert points.shape == (scene.n_particles, 3)
    np.testing.assert_array_equal(points[:, :d], trajectory.x[k])
    np.testing.assert_array_equal(points[:, d:], 0.0)
    np.testing.assert_array_equal(velocity[:, :d], trajectory.v[k])
    np.testing.assert_allclose(
        kinetic, 0.5 * scene.masses * np.sum(trajectory.v[k] ** 2, axis=1), rtol=1e-15
    )
    assert kinetic.sum() == pytest.approx(trajectory.kinetic_energy[k], rel=1e-13)
    np.testing.assert_array_equal(energy, np.full(scene.n_particles, trajectory.energy[k]))


def test_xdmf_reads_back_with_meshio(tmp_path, run, monkeypatch):
    scene, trajectory = run
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # meshio alone would put the .h5 in the working directory
    out = tmp_path / "run.xdmf"
    assert write_trajectory(out, trajectory, scene) == [out, tmp_path / "run.h5"]
    assert sorted(os.listdir(tmp_path)) == ["cwd", "run.h5", "run.xdmf"]
    assert os.listdir(elsewhere) == []
    with meshio.xdmf.TimeSeriesReader(out) as reader:
        points, cells = reader.read_points_cells()
        assert [c.type for c in cells] == ["line"]
        np.testing.assert_array_equal(cells[0].data, scene.force_terms[0].pairs)
        np.testing.assert_array_equal(points[:, : scene.dimension], trajectory.x[0])
        assert reader.num_steps == len(trajectory.t)
        for k in range(reader.num_steps):
            t, point_data, _ = reader.read_data(k)
            assert t == trajectory.t[k]
            _check_frame(
                trajectory,
                scene,
                k,
                point_data["position"],
                point_data["velocity"],
                point_data["kinetic_energy"],
                point_data["energy"],
            )
    # each frame's geometry (what ParaView draws) is the frame's position dataset
    root = ET.parse(out).getroot()
    frames = root.find("Domain").find("Grid").findall("Grid")
    for grid in frames:
        geometry = grid.find("Geometry").find("DataItem").text
        position = next(a for a in grid.iter("Attribute") if a.get("Name") == "position")
        assert geometry == position.find("DataItem").text


def test_pvd_reads_back_with_meshio(tmp_path, run):
    scene, trajectory = run
    out = tmp_path / "run.pvd"
    written = write_trajectory(out, trajectory, scene)
    assert written[0] == out and len(written) == 1 + len(trajectory.t)
    root = ET.parse(out).getroot()
    datasets = root.find("Collection").findall("DataSet")
    assert [float(d.get("timestep")) for d in datasets] == list(trajectory.t)
    for k, entry in enumerate(datasets):
        mesh = meshio.read(tmp_path / entry.get("file"))
        assert [c.type for c in mesh.cells] == ["line"]
        _check_frame(
            trajectory,
            scene,
            k,
            mesh.points,
            mesh.point_data["velocity"],
            mesh.point_data["kinetic_energy"],
            mesh.point_data["energy"],
        )
    # a shorter run replaces the whole set: no stale frame stays
    write_trajectory(out, simulate(scene, "symplectic_euler", 0.01, 0.02), scene)
    assert len(os.listdir(tmp_path / "run")) == 3


def test_scene_without_springs_has_vertex_cells(tmp_path):
    x = np.zeros((3, 2))
    x[:, 0] = [0.0, 1.0, 2.0]
    scene = _moving(Scene(x, 1.0, [Gravity([0.0, -9.81])]))
    trajectory = simulate(scene, "verlet", 0.01, 0.03)
    write_trajectory(tmp_path / "g.xdmf", trajectory, scene)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "g.xdmf") as reader:
        _, cells = reader.read_points_cells()
    assert cells[0].type == "vertex" and cells[0].data.shape == (3, 1)


def test_npz_keeps_its_arrays(tmp_path):
    scene = _moving(chain(4, k=3.0, c=0.0, mass=1.0))
    trajectory = simulate(scene, "verlet", 0.05, 0.2)
    write_trajectory(tmp_path / "r.npz", trajectory)
    with np.load(tmp_path / "r.npz") as data:
        assert sorted(data.files) == ["energy", "t", "v", "x"]
        np.testing.assert_array_equal(data["x"], trajectory.x)
        np.testing.assert_array_equal(data["energy"], trajectory.energy)


def test_refused_outputs_write_nothing(tmp_path):
    scene = _moving(chain(3, k=3.0, c=0.0, mass=1.0))
    trajectory = simulate(scene, "verlet", 0.05, 0.1)
    with pytest.raises(OutputPathError, match="unknown trajectory format '.vtk'"):
        write_trajectory(tmp_path / "r.vtk", trajectory, scene)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "notes.txt").write_text("mine")
    with pytest.raises(OutputPathError, match="holds other files"):
        write_trajectory(tmp_path / "r.pvd", trajectory, scene)
    (tmp_path / "s.h5").mkdir()
    with pytest.raises(OutputPathError, match="HDF5"):
        check_trajectory_output(tmp_path / "s.xdmf")
    assert sorted(os.listdir(tmp_path)) == ["r", "s.h5"]
    assert os.listdir(tmp_path / "r") == ["notes.txt"]


def test_a_failed_write_leaves_the_previous_set(tmp_path, monkeypatch):
    scene = _moving(chain(3, k=3.0, c=0.0, mass=1.0))
    first = simulate(scene, "verlet", 0.05, 0.1)
    out = tmp_path / "run.xdmf"
    write_trajectory(out, first, scene)
    before = {p: (tmp_path / p).read_bytes() for p in ("run.xdmf", "run.h5")}

    calls = []

    def fail_late(self, t, point_data=None, cell_data=None):
        calls.append(t)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return original(self, t, point_data, cell_data)

    original = meshio.xdmf.TimeSeriesWriter.write_data
    monkeypatch.setattr(meshio.xdmf.TimeSeriesWriter, "write_data", fail_late)
    with pytest.raises(KeyboardInterrupt):
        write_trajectory(out, simulate(scene, "verlet", 0.05, 0.3), scene)
    assert sorted(os.listdir(tmp_path)) == ["run.h5", "run.xdmf"]  # no staging left
    assert {p: (tmp_path / p).read_bytes() for p in before} == before
