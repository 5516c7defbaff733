"""dampstab.sweep and ``dampstab sweep``: grids, paths, errors, local and cluster runs, files.

The cluster tests run a real ``distributed.LocalCluster`` (two worker processes, one
thread each), compare its table with the local run's (``DataFrame.equals``), and kill a
worker process while points are in flight: the sweep still completes, with the same table.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("dask")
pytest.importorskip("distributed")

from _cli import cpu_seconds, run_main  # noqa: E402
from _forked import run_forked  # noqa: E402

import dampstab  # noqa: E402
from dampstab._validation import DampstabError, InvalidParameterError  # noqa: E402
from dampstab.particles import Scene, Springs, chain, grid  # noqa: E402
from dampstab.sweep import (  # noqa: E402
    SweepInterrupted,
    read_results,
    result_columns,
    sweep,
    sweep_grid,
    write_results,
)

METHODS = ["symplectic_euler", "rk4"]


def small_chain() -> Scene:
    return chain(5, k=2.0, c=0.1, mass=0.5)


def cloth() -> Scene:
    # a dense analysis of ~0.1-0.2 s: long enough that points are in flight on the workers
    return grid(12, 12, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row", drag=0.1)


CLOTH_VARY = {"springs.k": np.geomspace(50.0, 200.0, 4), "drag.k": [0.05, 0.1, 0.2]}


# --------------------------------------------------------------------------- imports


def test_import_dampstab_loads_neither_dask_nor_pandas():
    code = (
        "import dampstab, sys; "
        "assert 'dask' not in sys.modules and 'pandas' not in sys.modules; "
        "assert callable(dampstab.sweep)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_dampstab_sweep_is_callable_also_once_the_module_is_imported():
    import dampstab.sweep as module

    scene = small_chain()
    a = dampstab.sweep(scene, {"springs.k": [1.0]}, methods=["rk4"], scheduler="synchronous")
    b = module.sweep(scene, {"springs.k": [1.0]}, methods=["rk4"], scheduler="synchronous")
    assert a.equals(b)


# --------------------------------------------------------------------------- the grid


def test_grid_order_columns_and_values_match_the_analysis():
    scene = small_chain()
    vary = {"springs.k": [1.0, 4.0, 9.0], "particles.mass": [0.5, 2.0]}
    df = sweep(scene, vary, methods=METHODS, scheduler="synchronous")
    assert list(df.columns) == list(result_columns(list(vary), METHODS))
    assert df.index.equals(pd.RangeIndex(6))
    # grid order: the first path varies slowest
    assert df["springs.k"].tolist() == [1.0, 1.0, 4.0, 4.0, 9.0, 9.0]
    assert df["particles.mass"].tolist() == [0.5, 2.0] * 3
    for _, row in df.iterrows():
        springs = dataclasses.replace(scene.force_terms[0], k=row["springs.k"])
        variant = scene.replace(force_terms=(springs,), masses=row["particles.mass"])
        analysis = variant.analyze(methods=METHODS)
        for m in METHODS:
            assert row[f"stable_step[{m}]"] == analysis.stable_step[m]
            assert row[f"step_kind[{m}]"] == analysis.step_kind[m]
        assert row["limited_by"] == analysis.limited_by
        for label, count in analysis.regime_counts.items():
            assert row[f"regime_count[{label}]"] == count
        assert pd.isna(row["error"])
    assert str(df["regime_count[undamped]"].dtype) == "Int64"
    assert str(df["step_kind[rk4]"].dtype) == "string"


def test_zip_takes_the_values_in_step():
    scene = small_chain()
    vary = {"springs.k": [1.0, 4.0, 9.0], "particles.mass": [0.5, 1.0, 2.0]}
    df = sweep(scene, vary, methods=["rk4"], zip=True, scheduler="synchronous")
    assert df[["springs.k", "particles.mass"]].values.tolist() == [
        [1.0, 0.5],
        [4.0, 1.0],
        [9.0, 2.0],
    ]
    product = sweep(scene, vary, methods=["rk4"], scheduler="synchronous")
    assert len(product) == 9
    # the zipped points are the diagonal of the grid
    diagonal = product.iloc[[0, 4, 8]].reset_index(drop=True)
    assert diagonal.equals(df)


def test_zip_refuses_unequal_lengths():
    with pytest.raises(InvalidParameterError, match="differ in length"):
        sweep_grid(small_chain(), {"springs.k": [1, 2], "particles.mass": [1]}, zip=True)


def test_paths_by_name_and_by_type_give_the_same_table():
    base = small_chain()
    springs = dataclasses.replace(base.force_terms[0], name="rope")
    scene = base.replace(force_terms=(springs,))
    by_type = sweep(scene, {"springs.k": [1.0, 3.0]}, methods=["rk4"], scheduler="synchronous")
    by_name = sweep(scene, {"rope.k": [1.0, 3.0]}, methods=["rk4"], scheduler="synchronous")
    assert by_type.drop(columns="springs.k").equals(by_name.drop(columns="rope.k"))
    assert by_type["springs.k"].tolist() == by_name["rope.k"].tolist() == [1.0, 3.0]


def test_a_name_wins_over_a_type():
    scene = cloth()
    # "drag" is both the name and the type of the drag force: the name resolves it
    paths, points = sweep_grid(scene, {"drag.k": [0.0, 1.0]})
    assert paths == ("drag.k",) and points == [(0.0,), (1.0,)]


def two_springs() -> Scene:
    x = np.array([[0.0], [1.0], [2.0]])
    return Scene(
        x,
        1.0,
        [
            Springs.at_rest(x, [[0, 1]], k=1.0, name="a"),
            Springs.at_rest(x, [[1, 2]], k=2.0, name="b"),
        ],
        fixed=[0],
    )


@pytest.mark.parametrize(
    ("scene", "vary", "needles"),
    [
        (small_chain, {"spring.k": [1.0]}, ["'spring.k'", "no force named or of type"]),
        (small_chain, {"springs.stiffness": [1.0]}, ["'springs.stiffness'", "choose one of: k"]),
        (small_chain, {"springs.pairs": [1.0]}, ["'springs.pairs'", "no numeric parameter"]),
        (small_chain, {"springs.name": [1.0]}, ["'springs.name'"]),
        (two_springs, {"springs.k": [1.0]}, ["'springs.k'", "2 forces", "'a', 'b'"]),
        (small_chain, {"particles.charge": [1.0]}, ["'particles.charge'", "mass"]),
        (small_chain, {"k": [1.0]}, ["'k'", "<force>.<key>"]),
        (small_chain, {"springs.k": [-1.0]}, ["'springs.k'", "value -1"]),
        (small_chain, {"springs.k": [1.0, float("nan")]}, ["'springs.k'", "finite"]),
        (small_chain, {"springs.k": []}, ["'springs.k'", "non-empty"]),
        (small_chain, {"springs.k": "1,2"}, ["'springs.k'", "numbers"]),
        (small_chain, {"springs.k": [True, False]}, ["'springs.k'", "real numbers"]),
        (small_chain, {"springs.k": [[1.0, 2.0]]}, ["'springs.k'", "1-D"]),
        (small_chain, {"particles.mass": [0.0]}, ["'particles.mass'", "value 0"]),
        (small_chain, {}, ["at least one"]),
        (two_springs, {"a.k": [1.0], "springs.c": [0.0]}, ["'springs.c'"]),
    ],
)
def test_bad_paths_and_values_are_refused_naming_the_path(scene, vary, needles):
    with pytest.raises(InvalidParameterError) as info:
        sweep(scene(), vary, methods=["rk4"], scheduler="synchronous")
    for needle in needles:
        assert needle in str(info.value)


def test_the_same_parameter_twice_is_refused():
    base = small_chain()
    scene = base.replace(force_terms=(dataclasses.replace(base.force_terms[0], name="rope"),))
    with pytest.raises(InvalidParameterError, match="'rope.k': the same parameter as 'springs.k'"):
        sweep_grid(scene, {"springs.k": [1.0], "rope.k": [2.0]})


def test_too_many_points_are_refused_before_any_work(monkeypatch):
    from dampstab.sweep import _grid as module  # where sweep_grid reads MAX_POINTS

    monkeypatch.setattr(module, "MAX_POINTS", 10)
    with pytest.raises(InvalidParameterError, match="more than the limit of 10"):
        sweep_grid(small_chain(), {"springs.k": np.arange(1, 5.0), "particles.mass": [1, 2, 3]})


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"methods": ["no_such_method"]}, "no_such_method"),
        ({"methods": []}, "at least one"),
        ({"tol": -1.0}, "tol"),
        ({"tol": float("inf")}, "tol"),
        ({"scheduler": "gpu"}, "scheduler"),
        ({"num_workers": 0}, "num_workers"),
        ({"client": object()}, "client"),
    ],
)
def test_bad_options_are_refused(options, match):
    with pytest.raises(DampstabError, match=match):
        sweep(small_chain(), {"springs.k": [1.0]}, **options)


def test_a_failing_point_gets_an_error_and_the_others_are_kept():
    # each value alone is valid; k = 1e300 with m = 1e-300 is not representable
    vary = {"springs.k": [1.0, 1e300], "particles.mass": [1e-300, 1.0]}
    df = sweep(small_chain(), vary, methods=METHODS, scheduler="synchronous")
    failed = df["error"].notna()
    assert failed.tolist() == [False, False, True, False]
    bad = df[failed].iloc[0]
    assert bad["error"].startswith("InvalidParameterError: ")
    assert np.isnan(bad["stable_step[rk4]"]) and pd.isna(bad["step_kind[rk4]"])
    assert pd.isna(bad["regime_count[undamped]"]) and pd.isna(bad["limited_by"])
    assert df.loc[~failed, "stable_step[rk4]"].notna().all()


def test_tol_adds_the_tradeoff_recommendation():
    from dampstab import tradeoff

    scene = small_chain()
    df = sweep(scene, {"springs.k": [1.0]}, methods=METHODS, tol=1e-2, scheduler="synchronous")
    assert list(df.columns)[-3:] == ["recommended", "dt", "error"]
    row = df.iloc[0]
    assert pd.isna(row["error"]), row["error"]
    expected = tradeoff(scene, methods=METHODS, tol=1e-2).recommended
    if expected is None:
        assert pd.isna(row["recommended"]) and np.isnan(row["dt"])
    else:
        assert row["recommended"] == expected.method and row["dt"] == expected.dt


def test_an_interrupt_keeps_the_finished_rows_in_grid_order():
    def progress(done, total):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as info:
        sweep(
            small_chain(),
            {"springs.k": [1.0, 2.0, 3.0, 4.0, 5.0]},
            methods=["rk4"],
            scheduler="synchronous",
            progress=progress,
        )
    assert isinstance(info.value, KeyboardInterrupt)
    assert info.value.total == 5
    # three rows (whichever Dask ran first), in grid order, indexed by their point numbers
    results = info.value.results
    assert len(results) == 3 and results.index.is_monotonic_increasing
    assert results["springs.k"].tolist() == [float(i + 1) for i in results.index]


# --------------------------------------------------------------------------- local and cluster


@pytest.fixture(scope="module")
def reference() -> pd.DataFrame:
    return sweep(cloth(), CLOTH_VARY, methods=METHODS, scheduler="synchronous")


def test_local_processes_and_threads_equal_the_synchronous_run(reference):
    for scheduler in ("processes", "threads"):
        df = sweep(cloth(), CLOTH_VARY, methods=METHODS, scheduler=scheduler, num_workers=2)
        assert df.equals(reference), scheduler


def test_an_interrupted_process_pool_keeps_its_rows_and_ends_its_workers():
    import multiprocessing

    def progress(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as info:
        sweep(
            cloth(),
            CLOTH_VARY,
            methods=METHODS,
            num_workers=2,
            progress=progress,
            scheduler="processes",
        )
    assert len(info.value.results) == 2 and info.value.total == 12
    deadline = time.monotonic() + 10
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = [p for p in multiprocessing.active_children() if "forkserver" not in p.name]
    assert workers == []


@pytest.fixture(scope="module")
def cluster():
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        ) as local_cluster,
        Client(local_cluster) as client,
    ):
        yield local_cluster, client


@pytest.mark.slow
def test_a_cluster_run_equals_the_local_run(cluster, reference):
    _, client = cluster
    client.wait_for_workers(2, timeout=60)
    df = sweep(cloth(), CLOTH_VARY, methods=METHODS, client=client)
    assert df.equals(reference)


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_still_completes_the_sweep(cluster, reference):
    _, client = cluster
    client.wait_for_workers(2, timeout=60)
    killed: list[tuple[str, list]] = []

    def progress(done, total):
        if killed:
            return
        busy = {addr: keys for addr, keys in client.processing().items() if keys}
        if busy:
            addr = sorted(busy)[0]
            killed.append((addr, list(busy[addr])))
            pid = client.run(os.getpid, workers=[addr])[addr]
            os.kill(pid, signal.SIGKILL)  # the worker process dies with its points in flight

    df = sweep(cloth(), CLOTH_VARY, methods=METHODS, client=client, progress=progress)
    assert killed, "no point was in flight to kill"
    assert df.equals(reference)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts the worker for the next tests


# --------------------------------------------------------------------------- files


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_outputs_round_trip(tmp_path, suffix):
    vary = {"springs.k": [1.0, 1e300, 1 / 3], "particles.mass": [1e-300, 0.7]}
    df = sweep(small_chain(), vary, methods=METHODS, scheduler="synchronous")
    assert df["error"].notna().any() and df["error"].isna().any()
    path = write_results(df, tmp_path / f"results{suffix}")
    back = read_results(path)
    pd.testing.assert_frame_equal(back, df)
    assert back.equals(df)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"results{suffix}"]


def test_a_force_named_like_a_missing_value_survives_csv(tmp_path):
    base = small_chain()
    scene = base.replace(force_terms=(dataclasses.replace(base.force_terms[0], name="NA"),))
    df = sweep(scene, {"NA.k": [1.0]}, methods=["rk4"], scheduler="synchronous")
    assert df["limited_by"].tolist() == ["NA"]
    back = read_results(write_results(df, tmp_path / "r.csv"))
    assert back["limited_by"].tolist() == ["NA"]


def test_write_results_refuses_an_unknown_suffix_and_a_directory(tmp_path):
    df = sweep(small_chain(), {"springs.k": [1.0]}, methods=["rk4"], scheduler="synchronous")
    with pytest.raises(InvalidParameterError, match="unknown file type"):
        write_results(df, tmp_path / "r.txt")
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(ValueError, match="directory"):
        write_results(df, tmp_path / "d.csv")


# --------------------------------------------------------------------------- the CLI


def scene_file(tmp_path: Path, scene: Scene | None = None) -> Path:
    path = tmp_path / "scene.toml"
    (scene or small_chain()).save(path)
    return path


def cli(*args: str, timeout: float = 120, **env: str) -> subprocess.CompletedProcess[str]:
    """As a process: forked from a started interpreter (tests/_forked.py), or a fresh one when
    ``env`` sets variables (dask reads its configuration when it is imported)."""
    if not env:
        return run_forked("sweep", *args, timeout=timeout)
    return subprocess.run(
        [sys.executable, "-m", "dampstab", "sweep", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **env},
    )


def test_cli_writes_parquet_and_csv_with_the_library_table(tmp_path):
    from dampstab.particles import load_scene

    file = scene_file(tmp_path)
    common = ["--vary", "springs.k=1:100:3:log", "--vary", "particles.mass=0.5,1", "--methods"]
    out = tmp_path / "r.parquet"
    proc = cli(str(file), *common, "rk4,verlet", "--out", str(out), "--scheduler", "synchronous")
    assert proc.returncode == 0, proc.stderr
    assert "swept 6 points" in proc.stdout and proc.stderr == ""
    expected = sweep(
        load_scene(file),
        {"springs.k": [1.0, 10.0, 100.0], "particles.mass": [0.5, 1.0]},
        methods=["rk4", "verlet"],
        scheduler="synchronous",
    )
    assert read_results(out).equals(expected)
    csv = tmp_path / "r.csv"
    proc = cli(str(file), *common, "rk4,verlet", "--out", str(csv), "--json")
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    assert record["points"] == 6 and record["errors"] == 0 and record["out"] == str(csv)
    assert read_results(csv).equals(expected)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--vary", "spring.k=1,2"], "no force named or of type 'spring'"),
        (["--vary", "springs.k=-1,2"], "value -1"),
        (["--vary", "springs.k=1:2"], "start:stop:count"),
        (["--vary", "springs.k=1:2:0"], "count must be in"),
        (["--vary", "springs.k=0:2:3:log"], "log spacing needs start and stop > 0"),
        (["--vary", "springs.k=1:2:3:cubic"], "spacing must be log or lin"),
        (["--vary", "springs.k=1,,2"], "comma list"),
        (["--vary", "springs.k=1,x"], "must be a number"),
        (["--vary", "springs.k"], "PATH=VALUES"),
        (["--vary", "springs.k=1", "--vary", "springs.k=2"], "given twice"),
        (["--vary", "springs.k=1,2", "--vary", "particles.mass=1", "--zip"], "differ in length"),
        (["--vary", "springs.k=1", "--methods", "nope"], "nope"),
        (["--vary", "springs.k=1", "--tol", "-1"], "--tol"),
        (["--vary", "springs.k=1", "--scheduler", "gpu"], "--scheduler"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    file = scene_file(tmp_path)
    proc = cli(str(file), *args, "--out", str(tmp_path / "r.csv"))
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert needle in proc.stderr
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("module", ["dask", "pandas"])
def test_cli_without_the_sweep_extra_says_what_to_install(tmp_path, monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # (as if not installed)
    proc = run_main(
        "sweep", scene_file(tmp_path), "--vary", "springs.k=1", "--out", tmp_path / "r.csv"
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "pip install 'dampstab[sweep]'" in proc.stderr and repr(module) in proc.stderr


@pytest.mark.parametrize("out", ["r.txt", "scene.toml", "missing/r.csv", "."])
def test_cli_bad_outputs_are_refused_before_any_work(tmp_path, out):
    file = scene_file(tmp_path)
    before = file.read_bytes()
    proc = cli(str(file), "--vary", "springs.k=1", "--out", str(tmp_path / out))
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert file.read_bytes() == before


@pytest.mark.slow  # (a 2-s connection timeout)
def test_cli_missing_scene_and_unreachable_cluster_are_exit_2(tmp_path):
    proc = cli(
        str(tmp_path / "none.toml"), "--vary", "springs.k=1", "--out", str(tmp_path / "r.csv")
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    file = scene_file(tmp_path)
    proc = cli(
        str(file),
        "--vary",
        "springs.k=1",
        "--scheduler",
        "tcp://127.0.0.1:9",
        "--out",
        str(tmp_path / "r.csv"),
        DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="2s",
    )
    assert proc.returncode == 2, proc.stderr
    assert "cannot connect" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_cli_interrupt_writes_the_finished_rows_and_exits_130(tmp_path, monkeypatch):
    import dampstab.sweep as module
    from dampstab import cli as dampstab_cli

    original = module._run_local

    def interrupted_after_two(scene, points, methods, tol, report, scheduler, workers):
        finished: list[int] = []

        def two(index, row):
            report(index, row)
            finished.append(index)
            if len(finished) == 2:
                raise KeyboardInterrupt

        original(scene, points, methods, tol, two, "synchronous", 1)

    monkeypatch.setattr(module, "_run_local", interrupted_after_two)
    file = scene_file(tmp_path)
    out = tmp_path / "r.csv"
    status = dampstab_cli.main(
        ["sweep", str(file), "--vary", "springs.k=1,2,3,4", "--methods", "rk4", "--out", str(out)]
    )
    assert status == 130
    done = read_results(out)["springs.k"].tolist()
    assert len(done) == 2 and done == sorted(done) and set(done) <= {1.0, 2.0, 3.0, 4.0}


@pytest.mark.slow
def test_cli_sigint_exits_130_with_one_line_and_keeps_the_finished_rows(tmp_path):
    file = scene_file(tmp_path, cloth())
    out = tmp_path / "r.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dampstab",
            "sweep",
            str(file),
            "--vary",
            "springs.k=1:100:400",
            "--methods",
            "rk4",
            "--scheduler",
            "synchronous",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # after 3 s of its CPU (the imports take about 1 s; about 100 of the 400 points are done
    # then), however loaded the machine (was: a 6-s sleep, 6 s of sweeping)
    deadline = time.monotonic() + 60
    while proc.poll() is None and time.monotonic() < deadline and cpu_seconds(proc.pid) < 3.0:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dampstab sweep: interrupted"), stderr
    if out.exists():
        done = read_results(out)["springs.k"].tolist()
        assert 0 < len(done) < 400
        assert done == sorted(done) and set(done) <= set(np.linspace(1, 100, 400).tolist())
        assert f"wrote the {len(done)} finished of 400 points" in lines[0]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# --------------------------------------------------------------------------- the figure


@pytest.fixture(scope="module")
def map_table() -> pd.DataFrame:
    vary = {"springs.k": np.geomspace(1.0, 100.0, 3), "particles.mass": [0.5, 1.0, 1.5, 2.0]}
    return sweep(small_chain(), vary, methods=METHODS, scheduler="synchronous")


@pytest.mark.parametrize(
    "value", ["stable_step[rk4]", "regime_count[under-damped]", "limited_by", "step_kind[rk4]"]
)
def test_sweep_map_draws_the_grid_with_log_axes_where_geometric(map_table, value):
    from dampstab import plots

    assert "sweep_map" in plots.__all__
    ax = plots.sweep_map(map_table, "springs.k", "particles.mass", value)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    assert ax.get_xlabel() == "springs.k" and ax.get_ylabel() == "particles.mass"
    (mesh,) = ax.collections
    assert mesh.get_array().shape == (4, 3)  # (y, x)
    assert len(ax.figure.axes) == 2  # the colorbar
    assert ax.figure.axes[1].get_ylabel() == value
    import matplotlib.pyplot as plt

    plt.close(ax.figure)


def test_sweep_map_refuses_unknown_columns_and_a_third_varying_parameter(map_table):
    from dampstab import plots

    with pytest.raises(InvalidParameterError, match="no column 'drag.k'"):
        plots.sweep_map(map_table, "springs.k", "drag.k", "limited_by")
    three = sweep(
        small_chain(),
        {"springs.k": [1.0, 2.0], "springs.c": [0.0, 0.1], "particles.mass": [1.0, 2.0]},
        methods=["rk4"],
        scheduler="synchronous",
    )
    with pytest.raises(InvalidParameterError, match="several rows"):
        plots.sweep_map(three, "springs.k", "particles.mass", "stable_step[rk4]")
    ax = plots.sweep_map(
        three[three["springs.c"] == 0.1], "springs.k", "particles.mass", "stable_step[rk4]"
    )
    assert ax.get_xscale() == "linear"
    import matplotlib.pyplot as plt

    plt.close("all")


@pytest.mark.slow
def test_report_sweep_adds_the_map(tmp_path):
    # the sweep and the report in-process (tests/_cli.py); the report of one method (rk4, the
    # sweep's): the map does not depend on the report's methods, every method's figures cost
    # 4 s more. The refused --sweep is a subprocess (the exit status of the real process).
    file = scene_file(tmp_path)
    results = tmp_path / "r.parquet"
    proc = run_main(
        "sweep", str(file), "--vary", "springs.k=1:100:3:log", "--vary", "particles.mass=0.5,1",
        "--methods", "rk4", "--scheduler", "synchronous", "--out", str(results),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "report"
    args = ["--out", str(out), "--quick", "--no-workprecision", "--no-scene", "--json"]
    proc = run_main("report", *args, "--methods", "rk4", "--sweep", str(results))
    assert proc.returncode == 0, proc.stderr
    assert (out / "sweep_map.png").is_file()
    index = (out / "index.md").read_text(encoding="utf-8")
    assert "Parameter sweep" in index and "sweep_map.png" in index
    proc = subprocess.run(
        [sys.executable, "-m", "dampstab", "report", *args, "--sweep", str(tmp_path / "no.csv")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
