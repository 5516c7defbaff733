"""The benchmark runner: the quick mode runs and writes well-formed JSON (no timing assertions).

.ci/run itself runs the whole quick mode after the tests (every area, exit status 0: no
area in error). Here the quick mode runs the cheap areas -- between them statuses ok and
partial, figures with and without targets, met and not met -- for what CI's run does not
check: the table, the strict and complete JSON, no temporary file. That a run without
--only is every area, in order, is checked in-process with the areas stubbed.

Also the pieces of the runner that decide what the figures mean: the strict-JSON
conversion, the power-law fit, the target direction, the generic bisection
baseline and the pure-numpy fusion (which must return exactly dampstab.classify).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
#: the quick run's areas: about 1 s of benchmarks (the whole quick mode: about 20 s). Not
#: "symbolic": its two fresh `dampstab compare` processes take 7-8 s, and its figures (with and
#: without a target) are of kinds these areas have
CHEAP_AREAS = ("stable_step", "adaptive", "explicit", "sweep")
sys.path.insert(0, str(REPO))

from benchmarks import run as runner  # noqa: E402
from benchmarks._timing import Figure, fit_power_law  # noqa: E402


def _strict(constant: str) -> None:
    raise ValueError(f"non-standard JSON constant {constant}")


@pytest.fixture(scope="module")
def quick_run(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[subprocess.CompletedProcess[str], Path]:
    out_dir = tmp_path_factory.mktemp("bench")
    out = out_dir / "smoke.json"
    only = [arg for name in CHEAP_AREAS for arg in ("--only", name)]
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", *only, "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return proc, out


@pytest.mark.slow  # (the three tests of quick_run share its 3-s run)
def test_quick_mode_succeeds_and_prints_a_table(quick_run):
    proc, out = quick_run
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    header = proc.stdout.splitlines()[0].split()
    assert header[:3] == ["area", "figure", "value"]
    assert out.is_file()


@pytest.mark.slow
def test_quick_json_is_strict_and_complete(quick_run):
    _, out = quick_run
    report = json.loads(out.read_text(encoding="utf-8"), parse_constant=_strict)
    assert report["schema"] == runner.SCHEMA
    assert report["mode"] == "quick"
    assert report["duration_s"] > 0
    assert report["machine"]["versions"]["numpy"] == np.__version__
    assert [a["area"] for a in report["areas"]] == [a for a in runner.AREAS if a in CHEAP_AREAS]
    for area in report["areas"]:
        assert area["status"] in ("ok", "partial", "skipped"), area["notes"]
        for timing in area["timings"]:
            assert set(timing) >= {"name", "items", "median_s", "q1_s", "q3_s", "repeats"}
            assert timing["median_s"] is None or timing["median_s"] >= 0
        for figure in area["figures"]:
            assert set(figure) >= {"name", "value", "unit", "target", "met", "note"}
            assert isinstance(figure["name"], str) and figure["name"]
            if figure["target"] is None:
                assert figure["met"] is None
            elif isinstance(figure["value"], float):
                expected = (figure["value"] >= figure["target"]) == figure["higher_is_better"]
                assert figure["met"] == expected or figure["value"] == figure["target"]
    # every figure with a target is in the summary, once
    with_target = [
        (a["area"], f["name"])
        for a in report["areas"]
        for f in a["figures"]
        if f["target"] is not None
    ]
    assert sorted((t["area"], t["name"]) for t in report["targets"]) == sorted(with_target)


@pytest.mark.slow
def test_the_output_directory_holds_no_temporary_file(quick_run):
    _, out = quick_run
    assert sorted(p.name for p in out.parent.iterdir()) == [out.name]


def test_without_only_every_area_runs_in_order(tmp_path, monkeypatch, capsys):
    from benchmarks._timing import AreaResult

    ran = []

    def stub(name: str, quick: bool) -> AreaResult:
        ran.append((name, quick))
        return AreaResult(name, "ok", figures=(Figure(f"{name} figure", 1.0, target=None),))

    monkeypatch.setattr(runner, "run_area", stub)
    out = tmp_path / "all.json"
    assert runner.main(["--quick", "--out", str(out)]) == 0
    assert ran == [(name, True) for name in runner.AREAS]
    report = json.loads(out.read_text(encoding="utf-8"), parse_constant=_strict)
    assert [a["area"] for a in report["areas"]] == list(runner.AREAS)
    assert capsys.readouterr().out.splitlines()[0].split()[:3] == ["area", "figure", "value"]


def test_an_unknown_flag_is_a_usage_error():
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--bogus"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "unrecognized arguments: --bogus" in proc.stderr


def test_jsonable_writes_strict_json():
    data = runner._jsonable(
        {
            "a": math.inf,
            "b": -math.inf,
            "c": math.nan,
            "d": np.float64(2.5),
            "e": (np.int64(3), [np.bool_(True)]),
        }
    )
    assert data == {"a": "inf", "b": "-inf", "c": None, "d": 2.5, "e": [3, [True]]}
    json.dumps(data, allow_nan=False)


def test_fit_power_law_recovers_the_exponent():
    n = np.array([1e3, 1e4, 1e5, 1e6])
    exponent, residual = fit_power_law(n, 3e-6 * n**1.37)
    assert exponent == pytest.approx(1.37, abs=1e-12)
    assert residual < 1e-12
    assert math.isnan(fit_power_law([10.0], [1.0])[0])


@pytest.mark.parametrize(
    ("value", "target", "higher", "met"),
    [
        (120.0, 100.0, True, True),
        (80.0, 100.0, True, False),
        (1.1, 1.2, False, True),
        (1.5, 1.2, False, False),
        (math.nan, 1.0, True, None),
        (5.0, None, True, None),
    ],
)
def test_figure_target_direction(value, target, higher, met):
    assert Figure("f", value, target=target, higher_is_better=higher).met is met


@pytest.mark.parametrize(
    ("method", "a_x", "a_v", "expected"),
    [
        ("central_difference", -4.0, 0.0, 1.0),  # ω h < 2, ω = 2
        ("symplectic_euler", -1.0, 0.0, 2.0),
        ("forward_euler", -1.0, -1.0, 1.0),  # |1 + hλ| ≤ 1: h ≤ −2 Re λ / |λ|² = 1
        ("backward_euler", -1.0, -0.5, math.inf),
    ],
)
def test_generic_bisection_finds_known_limits(method, a_x, a_v, expected):
    from benchmarks.baselines import bisection_max_stable_step

    got = bisection_max_stable_step(method, np.array([a_x]), np.array([a_v]))[0]
    if math.isinf(expected):
        assert math.isinf(got)
    else:
        assert got == pytest.approx(expected, rel=1e-6)


def test_numpy_chunked_fusion_is_exactly_classify():
    import dampstab
    from benchmarks.numpy_fusion import chunked_classify

    rng = np.random.default_rng(3)
    n = 3000
    a_v = -np.ldexp(rng.uniform(0.5, 1, n), rng.integers(-300, 300, n))
    a_x = -0.25 * a_v * a_v * (1 + rng.integers(-3, 4, n) * 2.0**-52)  # at the critical boundary
    a_x[::7] = -rng.lognormal(0, 3, a_x[::7].size)
    a_x[::11], a_v[::13] = 0.0, 0.0
    a_x[::17] = 1.0
    for rtol in (0.0, 1e-12, 1e-3):
        np.testing.assert_array_equal(
            chunked_classify(a_x, a_v, rtol, chunk=512), dampstab.classify(a_x, a_v, rtol)
        )
