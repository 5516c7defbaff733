"""Scene analysis (the stable step) for spring networks of 10^3 to 10^6 springs.

The networks are :func:`dampstab.particles.random_block` scenes: 2-D, each
particle joined to its 6 nearest neighbours (≈ 3.6 springs per particle), damped
springs, the particles near two faces pinned. The timed call is
``scene.stable_step("symplectic_euler")``: Jacobian assembly, the modal analysis
(dense below the default ``dense_limit``, Lanczos above) and the 2×2 stable step
of the candidate modes. The growth exponent ``p`` of ``t ∝ n^p`` is fitted over
the sizes at or above 10^4 springs (below that, fixed overheads dominate), and
the local exponent of the last interval is reported too.

Sparse against dense: the same scene analyzed with ``dense_limit=0`` (Lanczos)
and with every mode (dense ``eigh``/``eig``), at the largest size where the
dense analysis fits the time budget; both answers are recorded.

Sizes whose predicted time (from the growth so far) exceeds the budget are not
run, and the note says so.
"""

from __future__ import annotations

import math
import time
from typing import Any

from benchmarks._timing import AreaResult, Figure, Timing, fit_power_law, time_call

NAME = "scene"
TITLE = "scene analysis (stable step)"
METHOD = "symplectic_euler"
SPRINGS_PER_PARTICLE = 3.56  # random_block(dimension=2, neighbours=6), measured


def _network(springs: int) -> Any:
    from dampstab.particles import random_block

    n = max(20, round(springs / SPRINGS_PER_PARTICLE))
    return random_block(n, k=100.0, c=0.05, mass=0.01, dimension=2, neighbours=6, fixed="boundary")


def _n_springs(scene: Any) -> int:
    return int(sum(getattr(term, "n_springs", 0) for term in scene.force_terms))


def run(quick: bool) -> AreaResult:
    started = time.perf_counter()
    try:
        from dampstab.particles import analyze_scene
    except ImportError as exc:
        return AreaResult(NAME, "skipped", (f"dampstab.particles not importable: {exc}",))
    sizes = (3_000, 6_000) if quick else (1_000, 10_000, 100_000, 1_000_000)
    dense_sizes = (300,) if quick else (1_000, 2_500, 5_000)
    budget_s = 10.0 if quick else 300.0
    dense_budget_s = 10.0 if quick else 120.0
    notes: list[str] = []
    timings: list[Timing] = []
    figures: list[Figure] = []
    measured: list[tuple[int, float]] = []
    results: dict[str, Any] = {}
    try:
        _network(200).stable_step(METHOD)  # imports, caches
    except Exception as exc:
        return AreaResult(
            NAME, "skipped", (f"Scene.stable_step failed: {type(exc).__name__}: {exc}",)
        )

    for target in sizes:
        if len(measured) >= 2:
            p, _ = fit_power_law([s for s, _ in measured[-2:]], [t for _, t in measured[-2:]])
            predicted = measured[-1][1] * (target / measured[-1][0]) ** max(p, 1.0)
            if predicted > budget_s:
                notes.append(
                    f"{target} springs not run: predicted {predicted:.0f} s from the growth so far "
                    f"(budget {budget_s:.0f} s)"
                )
                break
        build_start = time.perf_counter()
        scene = _network(target)
        build_s = time.perf_counter() - build_start
        springs = _n_springs(scene)
        probe_start = time.perf_counter()
        step = scene.stable_step(METHOD)
        probe_s = time.perf_counter() - probe_start
        repeats = 3 if probe_s < 2.0 else 1
        timing = time_call(
            f"stable_step, {springs} springs, {scene.free_dofs.size} dofs",
            lambda s=scene: s.stable_step(METHOD),
            items=springs,
            repeats=repeats,
            warmup=False,
        )
        timings.append(timing)
        measured.append((springs, timing.median_s))
        results[str(springs)] = {
            "particles": scene.n_particles,
            "free_dofs": int(scene.free_dofs.size),
            "stable_step": step,
            "seconds": timing.median_s,
            "build_seconds": build_s,
        }
    if len(measured) >= 2:
        fit = [(s, t) for s, t in measured if s >= 9_000] if not quick else measured
        fit = fit if len(fit) >= 2 else measured
        exponent, residual = fit_power_law([s for s, _ in fit], [t for _, t in fit])
        largest = max(s for s, _ in measured)
        figures.append(
            Figure(
                "scene analysis growth exponent",
                exponent,
                "exponent",
                target=1.2,
                higher_is_better=False,
                note=f"t ∝ n^p fitted over {[s for s, _ in fit]} springs (largest {largest}); "
                f"max log10 residual {residual:.2f}",
            )
        )
        (n_a, t_a), (n_b, t_b) = measured[-2], measured[-1]
        local = math.log(t_b / t_a) / math.log(n_b / n_a)
        figures.append(
            Figure(
                "scene analysis growth exponent, last interval",
                local,
                "exponent",
                target=1.2,
                higher_is_better=False,
                note=f"log(t2/t1)/log(n2/n1) between {n_a} and {n_b} springs: the growth where "
                "it matters (a fit over all sizes can hide a steepening tail)",
            )
        )
        if largest < 900_000:
            notes.append(f"growth measured up to {largest} springs only, not 10^6")

    # -- sparse against dense
    dense: dict[str, Any] = {}
    last_dense_s = 0.0
    for target in dense_sizes:
        if last_dense_s * 8.0 > dense_budget_s:  # dense eigensolvers are O(n^3)
            notes.append(
                f"dense analysis not run at {target} springs: predicted > {dense_budget_s:.0f} s"
            )
            break
        scene = _network(target)
        springs = _n_springs(scene)
        dofs = int(scene.free_dofs.size)
        methods = {METHOD: {}}
        sparse_t = time_call(
            f"sparse (Lanczos) analysis, {springs} springs",
            lambda s=scene, m=methods: analyze_scene(s, methods=m, dense_limit=0),
            items=springs,
            repeats=3,
        )
        dense_start = time.perf_counter()
        dense_result = analyze_scene(scene, methods=methods, dense_limit=10**9)
        dense_s = time.perf_counter() - dense_start
        sparse_result = analyze_scene(scene, methods=methods, dense_limit=0)
        last_dense_s = dense_s
        dense = {
            "springs": springs,
            "free_dofs": dofs,
            "dense_seconds": dense_s,
            "sparse_seconds": sparse_t.median_s,
            "dense_method": dense_result.method,
            "sparse_method": sparse_result.method,
            "dense_stable_step": dense_result.stable_step[METHOD],
            "sparse_stable_step": sparse_result.stable_step[METHOD],
        }
        timings += [
            sparse_t,
            Timing(f"dense analysis, {springs} springs", springs, dense_s, dense_s, dense_s, 1),
        ]
    if dense:
        d_step, s_step = dense["dense_stable_step"], dense["sparse_stable_step"]
        rel = abs(d_step - s_step) / d_step if math.isfinite(d_step) and d_step else math.nan
        figures.append(
            Figure(
                "sparse vs dense scene analysis",
                dense["dense_seconds"] / dense["sparse_seconds"],
                note=f"dense time / sparse time at {dense['springs']} springs "
                f"({dense['free_dofs']} dofs), the largest size run dense; "
                f"stable steps agree to {rel:.1e}",
            )
        )
    return AreaResult(
        NAME,
        "ok" if not notes else "partial",
        tuple(notes),
        {
            "method": METHOD,
            "generator": "random_block(dimension=2, neighbours=6, fixed='boundary')",
            "sizes": results,
            "sparse_vs_dense": dense,
        },
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
