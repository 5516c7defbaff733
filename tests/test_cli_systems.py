"""Every command takes every way of naming a system; meshes in and ParaView out from the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dampstab.accuracy import analyze_step, max_stable_step
from dampstab.cli import main
from dampstab.integrators import get
from dampstab.particles import load_scene
from dampstab.regimes import from_mkc

SCENE = """dimension = 1
[particles]
mass = 1.0
positions = [0.0, 1.0, 2.0, 3.0]
fixed = [0, 3]
[[forces]]
type = "springs"
pairs = [[0, 1], [1, 2], [2, 3]]
k = 9.0
c = 0.3
"""


def _run(capsys, *args):
    status = main(list(args))
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENE)
    return path


def test_stepsize_takes_m_k_c_and_several_methods(capsys):
    status, out, err = _run(
        capsys,
        "stepsize",
        "--m",
        "2",
        "--k",
        "8",
        "--c",
        "0.4",
        "--method",
        "symplectic_euler,rk4",
        "--methods",
        "verlet",
        "trapezoidal",
        "--json",
    )
    assert status == 0 and err == ""
    records = json.loads(out)
    assert [r["method"] for r in records] == ["symplectic_euler", "rk4", "verlet", "trapezoidal"]
    a_x, a_v = from_mkc(2.0, 8.0, 0.4)
    for r in records[:3]:
        assert r["max_stable_step"] == max_stable_step(get(r["method"]), a_x, a_v)
        assert (r["a_x"], r["a_v"]) == (a_x, a_v)
    assert records[3]["unconditionally_stable"] is True
    status, out, _ = _run(
        capsys, "stepsize", "--m", "1", "--k", "4", "--c", "0", "--method", "verlet"
    )
    assert status == 0 and out.strip() == "verlet: max stable step h = 1"


def test_stepsize_of_a_scene_is_its_analysis(capsys, scene_file):
    status, out, err = _run(
        capsys,
        "stepsize",
        "--scene",
        str(scene_file),
        "--methods",
        "symplectic_euler,rk4",
        "backward_euler",
        "--json",
    )
    assert status == 0 and err == ""
    analysis = load_scene(scene_file).analyze()
    for r in json.loads(out):
        expected = analysis.stable_step[r["method"]]
        assert r["step_kind"] == analysis.step_kind[r["method"]]
        if math.isinf(expected):
            assert r["unconditionally_stable"] is True
        else:
            assert r["max_stable_step"] == expected
    status, out, _ = _run(capsys, "stepsize", "--scene", str(scene_file), "--method", "rk4")
    assert status == 0 and out.startswith("rk4: max stable step h = ") and "(exact)" in out


def test_compare_takes_m_k_c_and_a_scene(capsys, scene_file):
    status, out, _ = _run(
        capsys,
        "compare",
        "--m",
        "2",
        "--k",
        "8",
        "--c",
        "0.4",
        "--h",
        "0.1",
        "--methods",
        "rk4",
        "verlet",
        "--json",
    )
    assert status == 0
    a_x, a_v = from_mkc(2.0, 8.0, 0.4)
    records = json.loads(out)
    assert [r["method"] for r in records] == ["rk4", "verlet"]
    assert records[0]["spectral_radius"] == pytest.approx(
        float(analyze_step(get("rk4"), 0.1, a_x, a_v).spectral_radius), rel=1e-15
    )
    status, out, err = _run(
        capsys, "compare", "--scene", str(scene_file), "--h", "0.1", "--methods", "rk4", "--json"
    )
    assert status == 0 and err == ""
    analysis = load_scene(scene_file).analyze()
    mode = analysis.limiting_mode[analysis.reference_method]
    (record,) = json.loads(out)
    assert (record["a_x"], record["a_v"]) == (analysis.a_x[mode], analysis.a_v[mode])
    expected = analyze_step(get("rk4"), 0.1, analysis.a_x[mode], analysis.a_v[mode])
    assert record["spectral_radius"] == pytest.approx(float(expected.spectral_radius), rel=1e-15)
    status, out, _ = _run(capsys, "compare", "--scene", str(scene_file), "--h", "0.1")
    assert status == 0 and "limiting mode" in out.splitlines()[0]


def test_compare_refuses_a_non_modal_scene(capsys, tmp_path):
    path = tmp_path / "nm.toml"
    path.write_text(
        SCENE.replace("c = 0.3", "c = 0.0")
        + '[[forces]]\ntype = "drag"\nk = [0.0, 5.0, 0.0, 0.0]\n'
    )
    status, out, err = _run(capsys, "compare", "--scene", str(path), "--h", "0.1")
    assert status == 2 and out == ""
    assert "not modal" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("stepsize", "--method", "rk4", "--m", "1", "--k", "1"), "missing --c"),
        (
            ("stepsize", "--method", "rk4", "--ax", "-1", "--av", "0", "--m", "1"),
            "not --ax/--av and --m/--k/--c",
        ),
        (("stepsize", "--method", "rk4"), "no system given"),
        (
            ("stepsize", "--methods", "rk4", "nope", "--ax", "-1", "--av", "0"),
            "unknown method 'nope'",
        ),
        (("stepsize", "--method", "rk4", "--scene", "missing.toml"), "missing.toml"),
        (("compare", "--h", "0.1", "--m", "0", "--k", "1", "--c", "0"), "m must be > 0"),
        (("compare", "--h", "0.1", "--ax", "-1", "--av", "0", "--methods", ","), "non-empty"),
    ],
)
def test_bad_systems_are_one_line_exit_2(capsys, args, message):
    status, out, err = _run(capsys, *args)
    assert status == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err


# ---------------------------------------------------------------- meshes in, ParaView out


@pytest.fixture
def cloth(tmp_path):
    meshio = pytest.importorskip("meshio")
    nx = ny = 4
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    points = np.column_stack([ix.ravel() * 0.1, iy.ravel() * 0.1, np.zeros(nx * ny)])
    v = (ix[:-1, :-1] * ny + iy[:-1, :-1]).ravel()
    tri = np.concatenate(
        [np.column_stack([v, v + ny, v + 1]), np.column_stack([v + ny, v + ny + 1, v + 1])]
    )
    (tmp_path / "meshes").mkdir()
    meshio.write(tmp_path / "meshes" / "cloth.obj", meshio.Mesh(points, [("triangle", tri)]))
    path = tmp_path / "cloth.toml"
    path.write_text(
        '[mesh]\nfile = "meshes/cloth.obj"\nk = 2.0\nc = 0.005\ndensity = 30.0\n'
        "thickness = 0.01\nbending = 0.2\nfixed = [0, 12]\n\n"
        '[[forces]]\ntype = "gravity"\ng = [0.0, 0.0, -9.81]\n\n'
        '[integrator]\nmethod = "symplectic_euler"\ndt = 0.002\nduration = 0.02\n'
    )
    return path


def test_scene_and_simulate_a_mesh_to_paraview(capsys, cloth, tmp_path, monkeypatch):
    meshio = pytest.importorskip("meshio")
    pytest.importorskip("h5py")
    monkeypatch.chdir(tmp_path / "meshes")  # the mesh path is relative to the TOML file
    status, out, err = _run(capsys, "scene", str(cloth), "--json")
    assert status == 0 and err == ""
    assert json.loads(out)["n_particles"] == 16
    status, out, err = _run(
        capsys, "stepsize", "--scene", str(cloth), "--method", "symplectic_euler"
    )
    assert status == 0 and "max stable step" in out
    for name in ("run.xdmf", "run.pvd"):
        target = tmp_path / name
        status, out, err = _run(capsys, "simulate", str(cloth), "--out", str(target), "--json")
        assert status == 0 and err == "", err
        assert json.loads(out)["out"] == str(target)
    scene = load_scene(cloth)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "run.xdmf") as reader:
        points, cells = reader.read_points_cells()
        np.testing.assert_array_equal(points, scene.positions)
        assert len(cells[0].data) == sum(t.n_springs for t in scene.force_terms[:2])
        _, last, _ = reader.read_data(reader.num_steps - 1)
    frames = sorted((tmp_path / "run").iterdir())
    assert len(frames) == reader.num_steps == 11
    np.testing.assert_array_equal(meshio.read(frames[-1]).points, last["position"])
    assert last["position"][5, 2] < 0  # gravity pulled the cloth down


def test_simulate_out_refuses_unknown_suffix_before_running(capsys, scene_file, tmp_path):
    status, out, err = _run(
        capsys,
        "simulate",
        str(scene_file),
        "--method",
        "verlet",
        "--dt",
        "0.01",
        "--duration",
        "0.1",
        "--out",
        str(tmp_path / "r.csv"),
    )
    assert status == 2 and out == ""
    assert "unknown trajectory format '.csv'" in err and len(err.strip().splitlines()) == 1
