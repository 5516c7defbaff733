"""Tests of dampstab.report and `dampstab report`: the report generates, every figure it
lists exists, and every number in its tables is recomputed here from the library."""

from __future__ import annotations

import base64
import json
import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from _cli import run_main
from _forked import run_forked
from conftest import DEFAULT_REPORT_COMMAND, SPH_REPORT_COMMAND

from dampstab import report as rep
from dampstab.regimes import classify, damping_ratio, eigenvalues, natural_frequency

REPO = Path(__file__).resolve().parents[1]
COMMITTED = REPO / "reports"
RTOL = 2e-5  # cells carry 6 significant digits


# --------------------------------------------------------------------------- parsing


def _cells(row: str) -> list[str]:
    """The cells of a Markdown table row (``\\|`` is an escaped bar inside a cell)."""
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", row.strip())[1:-1]]


def _first(value):
    return np.asarray(value).flat[0]


def parse_markdown(text: str) -> tuple[list[str], dict[str, list[dict[str, str]]]]:
    """Figure links and tables (title → list of rows as {header: cell}) of an index.md."""
    figures = re.findall(r"^!\[[^\]]*\]\(([^)]+)\)$", text, flags=re.MULTILINE)
    tables: dict[str, list[dict[str, str]]] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^\*\*Table: (.+)\*\*$", lines[i])
        if not m:
            i += 1
            continue
        i += 2
        headers = _cells(lines[i])
        i += 2
        rows = []
        while i < len(lines) and lines[i].startswith("|"):
            rows.append(dict(zip(headers, _cells(lines[i]), strict=True)))
            i += 1
        tables[m.group(1)] = rows
    return figures, tables


def close(cell: str, value: complex | float) -> bool:
    parsed = rep.parse_number(cell)
    value = complex(value) if isinstance(parsed, complex) else float(value)
    if isinstance(parsed, float) and (math.isnan(parsed) or math.isnan(value)):
        return math.isnan(parsed) and math.isnan(value)
    if isinstance(parsed, float) and math.isinf(value):
        return parsed == value
    return abs(parsed - value) <= RTOL * abs(value) + 1e-300


#: the checks of the default systems' and scene's tables already done, by their content: the
#: quick report's tables are those of the committed one (only its figures are coarser), and
#: recomputing the same cells twice checks nothing more
_CHECKED: dict[str, int] = {}


def check_tables_against_library(tables: dict[str, list[dict[str, str]]], scene=None) -> int:
    """Recompute every cell; return the number of numeric cells checked."""
    if scene is not None:
        return _check_tables_against_library(tables, scene)
    key = json.dumps(tables, sort_keys=True)
    if key not in _CHECKED:
        _CHECKED[key] = _check_tables_against_library(tables)
    return _CHECKED[key]


def _check_tables_against_library(tables: dict[str, list[dict[str, str]]], scene=None) -> int:
    from dampstab.accuracy import analyze_step, max_stable_step

    checked = 0
    systems = {}
    if "Systems" not in tables:  # a scene report: no systems' tables
        checked += check_scene_tables(tables, scene)
        wp = [t for t in tables if t.startswith("Trade-off Pareto front")]
        if wp:
            checked += check_workprecision_table(wp[0], tables[wp[0]], systems, scene)
        return checked
    for row in tables.get("Systems", []):
        a_x, a_v = float(row["a_x (1/s²)"]), float(row["a_v (1/s)"])
        systems[row["system"]] = (a_x, a_v)
        assert row["regime"] == classify(a_x, a_v).label
        lam = eigenvalues(a_x, a_v)
        assert close(row["λ1 (1/s)"], lam[0]) and close(row["λ2 (1/s)"], lam[1])
        assert close(row["ζ"], damping_ratio(a_x, a_v))
        assert close(row["ω_n (rad/s)"], natural_frequency(a_x))
        checked += 4
    assert systems

    (mss_title,) = [t for t in tables if t.startswith("Largest stable step")]
    for row in tables[mss_title]:
        for name, (a_x, a_v) in systems.items():
            assert close(row[name], max_stable_step(row["method"], a_x, a_v)), (row["method"], name)
            checked += 1

    (step_title,) = [t for t in tables if t.startswith("One step h =")]
    for row in tables[step_title]:
        a_x, a_v = systems[row["system"]]
        res = analyze_step(row["method"], float(row["h (s)"]), a_x, a_v)
        assert rep.parse_number(row["stable"]) == bool(_first(res.stable))
        assert rep.parse_number(row["regime preserved"]) == bool(_first(res.regime_preserved))
        for header, field in [
            ("ρ", "spectral_radius"),
            ("amplitude error", "amplitude_error"),
            ("phase error (rad)", "phase_error"),
            ("ζ̄", "numerical_damping_ratio"),
            ("period error", "period_error"),
        ]:
            assert close(row[header], _first(getattr(res, field))), (row["method"], header)
            checked += 1
        assert row["numerical regime"] == rep._regime_label(res.numerical_regime)

    if "Scene stable step per method (s)" in tables:
        checked += check_scene_tables(tables, scene)
    wp = [t for t in tables if t.startswith("Trade-off Pareto front")]
    if wp:
        checked += check_workprecision_table(wp[0], tables[wp[0]], systems, scene)

    for row in tables["Decay of the free responses"]:
        a_x, a_v = float(row["a_x (1/s²)"]), float(row["a_v (1/s)"])
        z = float(row["ζ"])
        assert close(row["a_v (1/s)"], -2 * z * math.sqrt(-a_x))
        assert row["regime"] == classify(a_x, a_v).label
        assert close(row["σ = −max Re λ (1/s)"], -np.max(eigenvalues(a_x, a_v).real))
        checked += 2
    return checked


def check_scene_tables(tables: dict[str, list[dict[str, str]]], scene=None) -> int:
    """A report's scene tables against a fresh analysis of its scene (default: the demo cloth)."""
    from dampstab.particles import analyze_scene

    steps = tables["Scene stable step per method (s)"]
    methods = [row["method"] for row in steps]
    analysis = analyze_scene(rep.default_scene() if scene is None else scene, methods=methods)
    for row in steps:
        assert close(row["stable step (s)"], analysis.stable_step[row["method"]])
    counts = {row["regime"]: int(row["modes"]) for row in tables["Scene modes by regime"]}
    assert counts == analysis.regime_counts
    shares = {row["force"]: row["share"] for row in tables["Force shares of the limiting mode"]}
    assert shares.keys() == analysis.force_shares.keys()
    for name, cell in shares.items():
        assert close(cell, analysis.force_shares[name])
    assert max(analysis.force_shares, key=analysis.force_shares.get) == analysis.limited_by
    checked = check_cfl_tables(tables, rep.default_scene() if scene is None else scene)
    return checked + len(steps) + len(counts) + len(shares)


def check_cfl_tables(tables: dict[str, list[dict[str, str]]], scene) -> int:
    """The CFL tables against ``cfl_comparison`` and the SPH force's own ``h`` and ``c``.

    A scene without an SPH force must have no CFL table. The stable step must also be
    the very cell of the scene's stable-step table (the scene analysis' number).
    """
    from dampstab.sph import SPHForce, cfl_comparison

    forces = {t.name: t for t in scene.force_terms if isinstance(t, SPHForce)}
    titles = [t for t in tables if t.startswith(rep.CFL_TABLE_TITLE)]
    if not forces:
        assert not titles and rep.CFL_UNIT_TABLE_TITLE not in tables
        return 0
    assert len(titles) == len(forces)
    scene_steps = {
        r["method"]: r["stable step (s)"] for r in tables["Scene stable step per method (s)"]
    }
    units = {row["SPH force"]: row for row in tables[rep.CFL_UNIT_TABLE_TITLE]}
    assert units.keys() == forces.keys()
    checked = 0
    for title in titles:
        if len(forces) == 1:
            assert title == rep.CFL_TABLE_TITLE
            (name,) = forces
        else:
            name = re.fullmatch(re.escape(rep.CFL_TABLE_TITLE) + r" \(SPH force '(.+)'\)", title)[1]
        force, unit, rows = forces[name], units[name], tables[title]
        h, c = force.h, force.sound_speed
        assert close(unit["h (m)"], h) and close(unit["c (m/s)"], c)
        assert close(unit["h/c (s)"], h / c)
        assert [row["method"] for row in rows] == list(scene_steps)
        columns = {}  # Courant number -> (CFL step header, "stable at" header)
        for header in rows[0]:
            if m := re.fullmatch(r"C·h/c at C = (\S+) \(s\)", header):
                columns[float(m[1])] = (header, f"stable at C = {m[1]}")
        for row in rows:
            comparison = cfl_comparison(scene, row["method"], sph=name)
            assert sorted(columns) == sorted(set(comparison.references.values()))
            dt = comparison.stable_step
            assert close(row["stable step dt (s)"], dt), row["method"]
            assert row["stable step dt (s)"] == scene_steps[row["method"]]
            assert close(row["effective C = dt·c/h"], dt * c / h), row["method"]
            for courant, (step_header, stable_header) in columns.items():
                assert close(row[step_header], courant * h / c)
                assert rep.parse_number(row[stable_header]) == (courant * h / c <= dt)
            checked += 2 + 2 * len(columns)
        omega_max = comparison.max_frequency
        assert close(unit["ω_max (rad/s)"], omega_max)
        assert close(unit["2c/(h·ω_max)"], 2.0 * c / (h * omega_max))
        checked += 5
    return checked


def check_workprecision_table(
    title: str, rows: list[dict[str, str]], systems: dict, scene=None
) -> int:
    """The Pareto front re-predicted and re-measured at the same (method, dt): no timings."""
    from dampstab.workprecision import default_linear_duration, tradeoff

    match = re.match(r"Trade-off Pareto front of the (.+) system \(", title)
    if match:
        a_x, a_v = systems[match.group(1)]
        subject, duration = (a_x, a_v), default_linear_duration(a_x, a_v)
    else:
        subject = rep.default_scene() if scene is None else scene
        duration = None
    for row in rows:
        dt = float(row["dt (s)"])
        assert rep.parse_number(row["dt (s)"]) <= rep.parse_number(row["stable step (s)"])
        if scene is not None:  # a user's scene: re-running its sweep is too slow for a test
            continue
        (again,) = tradeoff(
            subject, methods=[row["method"]], steps=[dt], duration=duration, repeats=1
        ).candidates
        assert rep.parse_number(row["stable"]) == again.stable
        assert abs(rep.parse_number(row["predicted error"]) - again.predicted_error) <= (
            1e-4 * again.predicted_error
        )
        if rep.parse_number(row["verified"]):
            # a scene's reference run depends on the candidates swept: 1 % (its own error)
            rtol = 1e-4 if match else 1e-2
            assert abs(rep.parse_number(row["measured error"]) - again.measured_error) <= (
                rtol * again.measured_error
            )
        assert rep.parse_number(row["dt (s)"]) <= rep.parse_number(row["stable step (s)"])
    return 2 * len(rows)


def check_report_directory(directory: Path) -> tuple[list[str], dict]:
    md = (directory / "index.md").read_text(encoding="utf-8")
    figures, tables = parse_markdown(md)
    assert figures, "the index lists figures"
    html = (directory / "index.html").read_text(encoding="utf-8")
    embedded = re.findall(r'<img src="data:image/(?:png|svg\+xml);base64,([A-Za-z0-9+/=]+)"', html)
    assert len(embedded) == len(figures), "index.html embeds every figure inline"
    for name, data in zip(figures, embedded, strict=True):
        path = directory / name
        assert path.is_file() and path.stat().st_size > 0, name
        assert base64.b64decode(data) == path.read_bytes(), (
            f"{name}: HTML copy differs from the file"
        )
        head = path.read_bytes()[:200]
        assert (
            head.startswith(b"\x89PNG")
            or b"<svg" in path.read_bytes()[:2000]
            or head.startswith(b"<?xml")
        )
    for title in tables:
        assert html.count(f"<caption>{title}</caption>") == 1, title
    return figures, tables


# --------------------------------------------------------------------------- the default report


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    (out / "keep.txt").write_text("not the report's")
    written = rep.build_report(out, quick=True)
    return out, written


@pytest.mark.slow  # (the three tests of quick_report share its 3-s report)
def test_report_generates_and_lists_existing_figures(quick_report):
    out, written = quick_report
    figures, tables = check_report_directory(out)
    assert sorted(figures) == sorted(f.filename for f in written.figures)
    for stem in (
        "regime_map",
        "eigenvalue_loci",
        "free_responses",
        "accuracy",
        "stability_regions",
        "trajectories",
        "scene_modes",
        "scene_stable_steps",
    ):
        assert f"{stem}.png" in figures
    if rep._tradeoff_available():  # the default report's trade-off is the demo scene's
        assert "scene_tradeoff.png" in figures and "scene_run.png" in figures
        assert "work_precision.png" not in figures
    assert {p.name for p in written.files} <= {p.name for p in out.iterdir()}


@pytest.mark.slow
def test_report_tables_match_the_library(quick_report):
    out, _ = quick_report
    _, tables = parse_markdown((out / "index.md").read_text(encoding="utf-8"))
    assert check_tables_against_library(tables) > 50
    names = [row["system"] for row in tables["Systems"]]
    assert names == [s.name for s in rep.DEFAULT_SYSTEMS]
    # one default system per regime
    assert sorted(row["regime"] for row in tables["Systems"]) == sorted(r.label for r in rep.Regime)


@pytest.mark.slow
def test_report_keeps_foreign_files_and_leaves_no_temporaries(quick_report):
    out, _ = quick_report
    assert (out / "keep.txt").read_text() == "not the report's"
    # the one hidden file is the writer's manifest (the files it owns), never a temporary
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [rep.MANIFEST_NAME]


@pytest.mark.slow  # (2 s of recomputed cells, shared with the quick report's check)
@pytest.mark.skipif(not (COMMITTED / "index.md").exists(), reason="no committed report")
def test_committed_report_is_current():
    figures, tables = check_report_directory(COMMITTED)
    check_tables_against_library(tables)


# --------------------------------------------------------------------------- writing


def _tiny_report(text: str) -> rep.Report:
    figure = rep.FigureEntry("a.png", "A", "caption", b"\x89PNG fake " + text.encode())
    return rep.Report(
        "t",
        (figure, rep.FigureEntry("b.png", "B", "c", b"b" + text.encode())),
        (),
        f"# md {text}\n",
        f"<html>{text}</html>\n",
    )


@pytest.mark.parametrize("fail_at", [1, 2, 4])
def test_interrupted_write_leaves_previous_report_and_no_temporaries(
    tmp_path, monkeypatch, fail_at
):
    (tmp_path / "keep.txt").write_text("foreign")
    rep.write_report(_tiny_report("old"), tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(before) == {
        "a.png",
        "b.png",
        "index.md",
        "index.html",
        "keep.txt",
        rep.MANIFEST_NAME,
    }

    import dampstab._io as io_mod

    calls = {"n": 0}
    real_replace = io_mod.os.replace

    def flaky_replace(src, dst):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise KeyboardInterrupt
        return real_replace(src, dst)

    monkeypatch.setattr(io_mod.os, "replace", flaky_replace)
    with pytest.raises(KeyboardInterrupt):
        rep.write_report(_tiny_report("new"), tmp_path)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(after) == set(before), "no temporary file is left behind"
    assert after["keep.txt"] == b"foreign"
    # the indexes are renamed last: interrupted while figures move, no new index exists yet
    if fail_at <= 2:
        assert (
            after["index.md"] == before["index.md"] and after["index.html"] == before["index.html"]
        )
    if fail_at == 1:
        assert after == before
    for name, data in after.items():  # every file is either the old or the new one, whole
        assert data in (
            before[name],
            {p.filename: p.data for p in _tiny_report("new").figures}.get(name),
            b"# md new\n",
            b"<html>new</html>\n",
        )


def test_write_order_is_figures_then_indexes(tmp_path, monkeypatch):
    import dampstab._io as io_mod

    order = []
    real_replace = io_mod.os.replace
    monkeypatch.setattr(
        io_mod.os, "replace", lambda s, d: (order.append(Path(d).name), real_replace(s, d))
    )
    rep.write_report(_tiny_report("x"), tmp_path)
    assert order[-2:] == ["index.md", "index.html"] or order[-2:] == ["index.html", "index.md"]
    assert set(order[:-2]) - {rep.MANIFEST_NAME} == {"a.png", "b.png"}


def test_build_report_rejects_bad_input(tmp_path):
    from dampstab._validation import InvalidParameterError, UnknownMethodError

    with pytest.raises(UnknownMethodError, match="no_such_method"):
        rep.compose_report(methods=["no_such_method"])
    with pytest.raises(InvalidParameterError, match="h"):
        rep.compose_report(h=-1.0)
    with pytest.raises(InvalidParameterError, match="a_x"):
        rep.System("bad", math.nan, 0.0)
    with pytest.raises(UnknownMethodError, match="format"):
        rep.compose_report(fmt="jpg")
    (tmp_path / "file").write_text("x")
    with pytest.raises(NotADirectoryError):
        rep.build_report(tmp_path / "file", quick=True)


@pytest.mark.parametrize(
    "value",
    [0.0, 1.5, -2.25e-7, math.inf, -math.inf, math.nan, complex(-0.4, 1.959591794), True, False]
    + [None, -1.0],
)
def test_format_number_round_trip(value):
    text = rep.format_number(value)
    back = rep.parse_number(text)
    if isinstance(value, float) and math.isnan(value):
        assert math.isnan(back)
    elif isinstance(value, bool) or value is None:
        assert back is value
    else:
        assert back == pytest.approx(value, rel=1e-5)


# --------------------------------------------------------------------------- CLI


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """As a process (forked from a started interpreter: tests/_forked.py)."""
    return run_forked("report", *args, cwd=cwd, timeout=300)


SCENE_TOML = """
dimension = 1
[particles]
mass = 0.5
positions = [[0.0], [1.0], [2.0], [3.0], [4.0]]
fixed = [0, 4]
[[forces]]
type = "springs"
name = "chain springs"
pairs = [[0, 1], [1, 2], [2, 3], [3, 4]]
k = 20.0
c = 0.3
[integrator]
dt = 0.05
"""


@pytest.mark.slow
def test_cli_report_for_one_system_and_a_scene_file(tmp_path):
    from dampstab.particles import load_scene

    out = tmp_path / "r"
    scene = tmp_path / "chain.toml"
    scene.write_text(SCENE_TOML)
    proc = run_main(  # in-process (tests/_cli.py): what it writes, not how the process exits
        "report",
        "--out",
        str(out),
        "--m",
        "2",
        "--k",
        "8",
        "--c",
        "1",
        "--scene",
        str(scene),
        "--methods",
        "symplectic_euler,trapezoidal",
        "--quick",
        "--no-workprecision",
        "--format",
        "svg",
        "--json",
    )
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert all(Path(p).is_file() for p in info["figures"])
    assert all(p.endswith(".svg") for p in info["figures"])
    figures, tables = check_report_directory(out)
    assert "scene_modes.svg" in figures and "scene_stable_steps.svg" in figures
    (row,) = tables["Systems"]
    assert float(row["a_x (1/s²)"]) == -4.0 and float(row["a_v (1/s)"]) == -0.5
    check_tables_against_library(tables, load_scene(scene))
    assert "chain springs" in (out / "index.md").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    "args",
    [
        ("--ax", "1"),
        ("--ax", "nan", "--av", "1"),
        ("--ax", "-1", "--av", "-1", "--m", "1", "--k", "1", "--c", "1"),
        ("--m", "-1", "--k", "1", "--c", "1"),
        ("--methods", "rk4,nope"),
        ("--format", "jpg"),
        ("--h", "0"),
        ("--scene", "/nonexistent/scene.toml"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2(tmp_path, args):
    proc = _cli("--out", str(tmp_path / "r"), *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dampstab report: error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "r").exists()


def test_cli_report_on_an_sph_scene_compares_with_the_cfl_rule(shared_report):
    """examples/sph_column.toml: the CFL table in both indexes, every cell recomputed, and
    the effective Courant number of the scene's own method among the key numbers.

    The report is the user guide's (conftest.SPH_REPORT_COMMAND, run once for this and
    test_readme.py), with -W error: any warning (RuntimeWarning or other) would fail the
    run, not just print."""
    from dampstab.particles import load_scene
    from dampstab.sph import cfl_comparison

    scene_file = REPO / "examples" / "sph_column.toml"
    proc, out = shared_report(SPH_REPORT_COMMAND)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    _, tables = check_report_directory(out)
    scene = load_scene(scene_file)
    assert rep.CFL_TABLE_TITLE in tables
    methods = [row["method"] for row in tables[rep.CFL_TABLE_TITLE]]
    assert methods == list(rep.DEFAULT_METHODS)
    assert check_tables_against_library(tables, scene) > 50

    md = (out / "index.md").read_text(encoding="utf-8")
    html = (out / "index.html").read_text(encoding="utf-8")
    key = re.search(r"^- .*effective Courant number C = (\S+) for (\w+) ", md, flags=re.MULTILINE)
    assert key is not None, "the key numbers give the effective Courant number"
    assert key[2] == scene.integrator.method == "symplectic_euler"
    assert close(key[1], cfl_comparison(scene, "symplectic_euler").courant_number)
    assert f"effective Courant number C = {key[1]} for symplectic_euler" in html


def test_cfl_tables_only_for_sph_scenes():
    from dampstab.particles import load_scene

    assert rep.cfl_tables(rep.default_scene(), ["rk4"]) == ((), ())
    tables, summary = rep.cfl_tables(load_scene(REPO / "examples" / "sph_column.toml"), ["rk4"])
    assert [t.title for t in tables] == [rep.CFL_UNIT_TABLE_TITLE, rep.CFL_TABLE_TITLE]
    # rk4 is the only method given, so it is the headline
    assert len(summary) == 1 and "for rk4 " in summary[0]


def _as_parsed(table: rep.Table) -> list[dict[str, str]]:
    return [dict(zip(table.headers, row, strict=True)) for row in table.rows]


def test_cfl_tables_name_each_of_several_sph_forces():
    """Two SPH terms with different h and c: one table each, checked with cfl_comparison(sph=)."""
    from dampstab.particles import Scene, analyze_scene
    from dampstab.sph import SPHForce

    x = np.arange(12.0)[:, None] * 0.1
    water = SPHForce.with_sound_speed(0.13, 1000.0, 10.0, eos="linear", name="water")
    oil = SPHForce.with_sound_speed(0.11, 900.0, 4.0, eos="linear", viscosity=0.2, name="oil")
    scene = Scene(x, 100.0, [water, oil], fixed=[0, 11])
    methods = ["symplectic_euler", "rk4", "backward_euler"]
    analysis = analyze_scene(scene, methods=methods)
    tables, summary = rep.cfl_tables(scene, methods, analysis=analysis)
    parsed = {t.title: _as_parsed(t) for t in (*tables, *rep.scene_tables(analysis, methods))}
    assert f"{rep.CFL_TABLE_TITLE} (SPH force 'oil')" in parsed
    assert check_cfl_tables(parsed, scene) > 20
    assert [line.split("'")[1] for line in summary] == ["water", "oil"]
    assert all("for symplectic_euler " in line for line in summary)


def test_cli_out_is_a_file(tmp_path):
    target = tmp_path / "afile"
    target.write_text("x")
    proc = _cli("--out", str(target), "--quick")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert target.read_text() == "x"


# --------------------------------------------------------------------------- issue 20


def _run_cli(args, cwd, timeout=600):
    """``python -W error -m dampstab report *args``: a process forked from a started
    interpreter (tests/_forked.py), another interpreter than the session's shared runs."""
    proc = run_forked("report", *args, cwd=cwd, warnings_as_errors=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr
    return proc


@pytest.mark.slow
def test_scene_report_is_about_the_scene(tmp_path):
    """--scene: the header names the command as run and the file's SHA-256; no demo
    systems; the recommendation is for the scene and within its stable step."""
    import hashlib
    import shlex

    scene_file = tmp_path / "my cloth.toml"
    scene_file.write_bytes((REPO / "examples" / "cloth.toml").read_bytes())
    args = ["--scene", scene_file.name, "--out", "r", "--quick"]
    _run_cli(args, tmp_path)
    out = tmp_path / "r"
    md = (out / "index.md").read_text(encoding="utf-8")
    assert f"Command: `{shlex.join(['dampstab', 'report', *args])}`" in md
    assert hashlib.sha256(scene_file.read_bytes()).hexdigest() in md
    assert "my cloth.toml" in md
    figures, tables = check_report_directory(out)
    assert "Systems" not in tables and "regime_map.png" not in figures
    assert {"scene_modes.png", "scene_stable_steps.png"} <= set(figures)
    from dampstab.particles import load_scene

    scene = load_scene(scene_file)
    check_tables_against_library(tables, scene)
    steps = {
        r["method"]: float(r["stable step (s)"]) for r in tables["Scene stable step per method (s)"]
    }
    if rep._tradeoff_available():
        assert {"scene_tradeoff.png", "scene_run.png"} <= set(figures)
        (line,) = [ln for ln in md.splitlines() if ln.startswith("- Recommended for")]
        assert "the scene my cloth.toml" in line
        m = re.search(r": (\w+) at dt = (\S+) s", line)
        assert float(m.group(2)) <= steps[m.group(1)]
    # the run at the recommended step, every cell from simulate
    if "Run at the recommended step" in tables:
        from dampstab.particles import simulate

        (row,) = tables["Run at the recommended step"]
        traj = simulate(
            scene,
            row["method"],
            float(row["dt (s)"]),
            raise_on_divergence=False,
            duration=float(row["t_end (s)"]),
        )
        assert int(row["steps"]) == traj.steps
        assert close(row["E(t_end) (J)"], traj.final_energy)


def test_library_call_is_named_in_the_header(tmp_path):
    written = rep.build_report(
        tmp_path / "r",
        systems=[rep.System("s", -4.0, -0.4)],
        methods=["rk4"],
        quick=True,
        workprecision=False,
    )
    assert written.command.startswith("dampstab.report.build_report(")
    assert "System('s', -4.0, -0.4)" in written.command
    assert f"`{written.command}`" in written.markdown


def _files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir()) if p.is_file()}


@pytest.mark.slow
def test_default_report_is_byte_reproducible_and_committed(tmp_path, shared_report):
    """The quick start twice, in two directories: the same bytes, equal to reports/.

    The first run is the session's (conftest.py; test_readme.py runs the same command).
    """
    first, first_out = shared_report(DEFAULT_REPORT_COMMAND)
    assert first.returncode == 0, first.stderr
    _run_cli(["--out", "reports"], tmp_path, timeout=1200)
    runs = [_files(first_out), _files(tmp_path / "reports")]
    assert runs[0].keys() == runs[1].keys()
    differ = [n for n in runs[0] if runs[0][n] != runs[1][n]]
    assert differ == [], f"not reproducible: {differ}"
    committed = {n: b for n, b in _files(COMMITTED).items() if n != ".gitignore"}
    stale = sorted(
        n for n in runs[0].keys() | committed.keys() if runs[0].get(n) != committed.get(n)
    )
    assert stale == [], f"reports/ is not what `dampstab report --out reports` writes: {stale}"
