"""Scene analysis (the stable step) for spring networks of 10^3 to 10^6 springs.

Two families of scenes, each timed from 10^3 to 10^6 springs:

- *random networks*: :func:`dampstab.particles.random_block` scenes, 2-D, each
  particle joined to its 6 nearest neighbours (≈ 3.6 springs per particle),
  damped springs, the particles near two faces pinned. Their stiffest modes are
  localized, and Lanczos converges in a few dozen steps.
- *cloths*: :func:`dampstab.particles.grid` scenes, square 3-D mass-spring cloths
  with structural and shear springs (≈ 4 springs per particle), the top row
  pinned. The top of a regular grid's spectrum is clustered (the gap below the
  largest eigenvalue shrinks like 1/n), the hard case for Lanczos.

The timed call is ``scene.stable_step("symplectic_euler")``: Jacobian assembly,
the modal analysis (dense below the default ``dense_limit``, Lanczos above) and
the 2×2 stable step of the candidate modes. The growth exponent ``p`` of
``t ∝ n^p`` is fitted per family over the sizes at or above 10^4 springs (below
that, fixed overheads dominate), and the local exponent of the last interval is
reported too.

Every timing is of a fresh analysis (:func:`~dampstab.particles.analyze_scene`
with the options ``Scene.stable_step`` uses): ``Scene.analyze`` caches its
result per scene and state, and a repeated ``stable_step`` is a lookup whose
cost is hashing the state -- earlier versions of this benchmark timed that
lookup after one untimed analysis, and reported its O(n) growth. At every size the
first analysis is an untimed warm-up (it also decides the repeats: the median of
three, or one run above 20 s): a process's first analysis at 10^6 springs pays the
first touch of ~1 GB of memory, 30-50 % of its time, and timing that at the largest
size only would steepen the growth by a process start-up cost.

Against eigsh, what a user would call instead: ``scipy.sparse.linalg.eigsh`` for the
largest eigenvalue of the same mass-scaled stiffness ``K̃``, and the step ``2/ω_max``.
Two clocks, up to 2·10⁵ springs:

- *on the same matrices* ("vs eigsh (defaults)", target ≥ 1 at 10³ springs: a small
  scene's stable step costs no more than eigsh's; and at ``tol=1e-6``, the Lanczos path's
  certified tolerance): eigsh on ``K̃`` assembled beforehand, not timed, while
  ``stable_step``'s clock also covers the assembly;
- *the same work* ("vs eigsh, same work", no target): from the scene, as ``stable_step``
  starts -- its Jacobians over the free coordinates (the public
  ``SceneProblem.jacobians``), ``K̃ = S(−F_x)S`` with ``S = diag(1/√m)``, eigsh with its
  defaults, ``2/√λ``.

From 10⁴ springs these are also where the plain Lanczos of
:mod:`dampstab.particles._lanczos` shows what it pays.

eigsh's 2/ω_max ignores the damping, and is above the damped limit.

Sparse against dense: the same scene analyzed with ``dense_limit=0`` (Lanczos)
and with every mode (dense ``eigh``/``eig``), at the largest size where the
dense analysis fits the time budget; both answers are recorded, per family.

Sizes whose predicted time (from the growth so far) exceeds the budget are not
run, and the note says so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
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


def _cloth(springs: int) -> Any:
    from dampstab.particles import grid

    # an N × N grid with shear springs has 2N(N − 1) + 2(N − 1)² = 4N² − 6N + 2 springs
    side = max(3, round((6.0 + math.sqrt(36.0 + 16.0 * (springs - 2))) / 8.0))
    return grid(side, side, k=100.0, c=0.05, mass=0.01, spacing=0.1, pinned="top-row")


@dataclass(frozen=True)
class _Family:
    key: str  # prefix of the figure names
    label: str  # in the timing names
    generator: str  # recorded in the parameters
    build: Callable[[int], Any]


FAMILIES = (
    _Family(
        "scene analysis",
        "random network",
        "random_block(dimension=2, neighbours=6, fixed='boundary')",
        _network,
    ),
    _Family(
        "cloth analysis",
        "cloth",
        "grid(side, side, dimension=3, shear=True, pinned='top-row')",
        _cloth,
    ),
)


def _n_springs(scene: Any) -> int:
    return int(sum(getattr(term, "n_springs", 0) for term in scene.force_terms))


def _fresh_stable_step(scene: Any) -> float:
    """``scene.stable_step(METHOD)`` without the scene's analysis cache: what it computes
    the first time (:func:`dampstab.particles.analysis.scene_stable_step`)."""
    from dampstab.particles.scene import _ANALYSIS_CACHE

    _ANALYSIS_CACHE.pop(scene, None)
    return float(scene.stable_step(METHOD))


def _with_arpack(call: Callable[[], Any]) -> Callable[[], Any]:
    """``call`` with ARPACK (:func:`scipy.sparse.linalg.eigsh`, from the same start vector
    and to the same certified tolerance) in place of the plain Lanczos recurrence: the
    library path the recurrence of :func:`dampstab.particles._lanczos._lanczos_top` has to
    beat by 1.5x to stay."""
    from dampstab.particles import _lanczos

    def uncertified(matrix: Any, start: Any, tol: float, **_: Any) -> tuple[Any, ...]:
        return math.nan, start, math.nan, False  # _extreme_eigenpair then runs ARPACK

    def run() -> Any:
        original = _lanczos._lanczos_top
        _lanczos._lanczos_top = uncertified
        try:
            return call()
        finally:
            _lanczos._lanczos_top = original

    return run


def _mass_scaled_stiffness(scene: Any) -> Any:
    """``K̃ = S(−F_x)S`` with ``S = diag(1/√m)`` over the free coordinates, at the scene's
    initial state, from the public ``SceneProblem.jacobians``: what a user assembles for
    eigsh."""
    import numpy as np
    import scipy.sparse as sp

    problem = scene.problem()
    q, u = problem.initial_state()
    f_x, _ = problem.jacobians(q, u, exact=True)
    scale = sp.diags(1.0 / np.sqrt(problem.mass))
    return sp.csr_matrix(scale @ (-f_x) @ scale)


def _eigsh_from_the_scene(scene: Any) -> Callable[[], float]:
    """What a user would write instead of ``stable_step``, from the same scene: ``K̃``
    (:func:`_mass_scaled_stiffness`), eigsh (defaults) for its largest eigenvalue, and the
    undamped limit ``2/ω_max`` -- all timed."""
    import scipy.sparse.linalg as spla

    def run() -> float:
        (largest,), _ = spla.eigsh(_mass_scaled_stiffness(scene), k=1, which="LA")
        return 2.0 / math.sqrt(largest)

    return run


def _eigsh_on_the_same_matrix(scene: Any, tol: float = 0.0) -> Callable[[], Any]:
    """What a user would call instead: ``eigsh`` for the largest eigenvalue of ``K̃``
    (:func:`_mass_scaled_stiffness`), assembled beforehand (not timed), to eigsh's default
    tolerance (machine precision) or to ``tol``."""
    import scipy.sparse.linalg as spla

    stiffness = _mass_scaled_stiffness(scene)
    return lambda: spla.eigsh(stiffness, k=1, which="LA", tol=tol)


def _growth(
    family: _Family, sizes: tuple[int, ...], budget_s: float, quick: bool
) -> tuple[list[Timing], list[Figure], list[str], dict[str, Any]]:
    """Time the stable step over ``sizes`` and fit the growth exponents."""
    notes: list[str] = []
    timings: list[Timing] = []
    figures: list[Figure] = []
    measured: list[tuple[int, float]] = []
    results: dict[str, Any] = {}
    for target in sizes:
        if len(measured) >= 2:
            p, _ = fit_power_law([s for s, _ in measured[-2:]], [t for _, t in measured[-2:]])
            predicted = measured[-1][1] * (target / measured[-1][0]) ** max(p, 1.0)
            if predicted > budget_s:
                notes.append(
                    f"{family.label}: {target} springs not run: predicted {predicted:.0f} s "
                    f"from the growth so far (budget {budget_s:.0f} s)"
                )
                break
        build_start = time.perf_counter()
        scene = family.build(target)
        build_s = time.perf_counter() - build_start
        springs = _n_springs(scene)
        name = f"stable_step, {family.label}, {springs} springs, {scene.free_dofs.size} dofs"
        probe_start = time.perf_counter()
        step = _fresh_stable_step(scene)
        probe_s = time.perf_counter() - probe_start
        # the probe is the warm-up of every size alike: a process's first analysis at 10⁶
        # springs also pays the first touch of ~1 GB of memory (30-50 % more at 10⁶, little
        # at 10⁵), which timed at the largest size only would steepen the growth
        timing = time_call(
            name,
            lambda s=scene: _fresh_stable_step(s),
            items=springs,
            # the median of three at every size up to 10⁶ springs (≈ 10 s each at most): a
            # single run there moved the last-decade exponent by ±0.1 between full runs
            repeats=3 if probe_s < 20.0 else 1,
            warmup=False,
        )
        # eigsh on K̃ assembled beforehand (with its defaults: a small scene's target; and at
        # tol=1e-6), and from the scene (ARPACK on a 10⁶-spring cloth takes minutes)
        from_scene = "from the scene: Jacobians, K̃ = S(-F_x)S, eigsh, 2/sqrt(λ)"
        assembled = "on K̃ assembled beforehand"
        eigsh_calls = (
            [
                (", same work", _eigsh_from_the_scene(scene), from_scene, False),
                (" (defaults)", _eigsh_on_the_same_matrix(scene), assembled, springs < 9_000),
                (" tol=1e-6", _eigsh_on_the_same_matrix(scene, 1e-6), assembled, False),
            ]
            if springs <= 200_000
            else []
        )
        timings.append(timing)
        for label, call, clock, targeted in eigsh_calls:
            eigsh_timing = time_call(
                f"eigsh{label}, {family.label}, {springs} springs",
                call,
                items=springs,
                repeats=3 if probe_s < 20.0 else 1,
            )
            timings.append(eigsh_timing)
            figures.append(
                Figure(
                    f"{family.key} vs eigsh{label}, {springs} springs",
                    eigsh_timing.median_s / timing.median_s,
                    target=1.0 if targeted else None,
                    note=f"{family.label}s: eigsh time (k=1, which='LA', {clock}) / a fresh "
                    "Scene.stable_step (assembly, analysis, damped step certified to 1e-6)"
                    + ("; a small scene must cost no more than eigsh" if targeted else ""),
                )
            )
        if (quick or springs >= 9_000) and springs <= 200_000:
            arpack_timing = time_call(
                f"stable_step with ARPACK for the plain Lanczos, {family.label}, {springs} springs",
                _with_arpack(lambda s=scene: _fresh_stable_step(s)),
                items=springs,
                repeats=3,
            )
            timings.append(arpack_timing)
            figures.append(
                Figure(
                    f"{family.key}: plain Lanczos vs ARPACK, {springs} springs",
                    arpack_timing.median_s / timing.median_s,
                    target=1.5 if springs >= 9_000 else None,
                    note=f"{family.label}s: a fresh Scene.stable_step with ARPACK (eigsh from the "
                    "same start, same certified tolerance) in place of the plain recurrence "
                    "of dampstab.particles._lanczos, over the same call with it",
                )
            )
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
                f"{family.key} growth exponent",
                exponent,
                "exponent",
                target=1.2,
                higher_is_better=False,
                note=f"{family.label}s: t ∝ n^p fitted over {[s for s, _ in fit]} springs "
                f"(largest {largest}); max log10 residual {residual:.2f}",
            )
        )
        (n_a, t_a), (n_b, t_b) = measured[-2], measured[-1]
        local = math.log(t_b / t_a) / math.log(n_b / n_a)
        figures.append(
            Figure(
                f"{family.key} growth exponent, last interval",
                local,
                "exponent",
                target=1.2,
                higher_is_better=False,
                note=f"{family.label}s: log(t2/t1)/log(n2/n1) between {n_a} and {n_b} springs: "
                "the growth where it matters (a fit over all sizes can hide a steepening tail)",
            )
        )
        if largest < 900_000:
            notes.append(f"{family.label}: growth measured up to {largest} springs only, not 10^6")
    return timings, figures, notes, results


def _sparse_against_dense(
    family: _Family, sizes: tuple[int, ...], budget_s: float
) -> tuple[list[Timing], list[Figure], list[str], dict[str, Any]]:
    """Lanczos against every mode, at the largest size the dense analysis fits the budget."""
    from dampstab.particles import analyze_scene

    notes: list[str] = []
    timings: list[Timing] = []
    dense: dict[str, Any] = {}
    last_dense_s = 0.0
    for target in sizes:
        if last_dense_s * 8.0 > budget_s:  # dense eigensolvers are O(n^3)
            notes.append(
                f"{family.label}: dense analysis not run at {target} springs: "
                f"predicted > {budget_s:.0f} s"
            )
            break
        scene = family.build(target)
        springs = _n_springs(scene)
        methods = {METHOD: {}}
        sparse_t = time_call(
            f"sparse (Lanczos) analysis, {family.label}, {springs} springs",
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
            "free_dofs": int(scene.free_dofs.size),
            "dense_seconds": dense_s,
            "sparse_seconds": sparse_t.median_s,
            "dense_method": dense_result.method,
            "sparse_method": sparse_result.method,
            "dense_stable_step": dense_result.stable_step[METHOD],
            "sparse_stable_step": sparse_result.stable_step[METHOD],
        }
        timings += [
            sparse_t,
            Timing(
                f"dense analysis, {family.label}, {springs} springs",
                springs,
                dense_s,
                dense_s,
                dense_s,
                1,
            ),
        ]
    figures: list[Figure] = []
    if dense:
        d_step, s_step = dense["dense_stable_step"], dense["sparse_stable_step"]
        # signed: the sparse step must not exceed the dense one (it uses an upper value of ω²)
        rel = (s_step - d_step) / d_step if math.isfinite(d_step) and d_step else math.nan
        name = "sparse vs dense scene analysis"
        figures.append(
            Figure(
                name if family is FAMILIES[0] else f"{name}, {family.label}",
                dense["dense_seconds"] / dense["sparse_seconds"],
                note=f"{family.label}s: dense time / sparse time at {dense['springs']} springs "
                f"({dense['free_dofs']} dofs), the largest size run dense; sparse step "
                f"= dense step × (1 {'+' if rel >= 0 else '−'} {abs(rel):.1e})",
            )
        )
    return timings, figures, notes, dense


def run(quick: bool) -> AreaResult:
    started = time.perf_counter()
    try:
        import dampstab.particles  # noqa: F401
    except ImportError as exc:
        return AreaResult(NAME, "skipped", (f"dampstab.particles not importable: {exc}",))
    sizes = (3_000, 6_000) if quick else (1_000, 10_000, 100_000, 1_000_000)
    dense_sizes = (300,) if quick else (1_000, 2_500, 5_000)
    budget_s = 10.0 if quick else 300.0
    dense_budget_s = 10.0 if quick else 120.0
    try:
        for family in FAMILIES:
            _fresh_stable_step(family.build(200))  # imports
    except Exception as exc:
        return AreaResult(
            NAME, "skipped", (f"Scene.stable_step failed: {type(exc).__name__}: {exc}",)
        )
    notes: list[str] = []
    timings: list[Timing] = []
    figures: list[Figure] = []
    parameters: dict[str, Any] = {"method": METHOD, "families": {}}
    for family in FAMILIES:
        growth = _growth(family, sizes, budget_s, quick)
        versus = _sparse_against_dense(family, dense_sizes, dense_budget_s)
        for part_timings, part_figures, part_notes, _ in (growth, versus):
            timings += part_timings
            figures += part_figures
            notes += part_notes
        parameters["families"][family.label] = {
            "generator": family.generator,
            "sizes": growth[3],
            "sparse_vs_dense": versus[3],
        }
    return AreaResult(
        NAME,
        "ok" if not notes else "partial",
        tuple(notes),
        parameters,
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
