"""The symbolic path (linearize + lambdify) against the numeric path.

Force law ``F = −k sin x − c v|v| − d v`` with mass ``m``, linearized about
``(x0, v0)``; ``N`` parameter sets ``(m, k, c, d, x0, v0)`` are turned into
``(a_x, a_v)`` and classified.

* symbolic path: :func:`dampstab.symbolic.linearize` once (exact derivatives),
  :func:`dampstab.symbolic.to_numeric` once (``sympy.lambdify`` with CSE), then
  one vectorized evaluation over the ``N`` sets;
* numeric path: the same coefficients written by hand in numpy
  (``a_x = −k cos x0 / m``, ``a_v = −(2c|v0| + d)/m``);
* per-system exact path: :func:`dampstab.symbolic.linearize_numeric` (sympy
  with exact rationals, what ``dampstab classify --force`` does) on a subset,
  scaled per system.

And the integrators' own derivations (:mod:`dampstab.integrators._derive`, sympy, ~1.3 s
for every method), kept on disk (:mod:`dampstab._cache`): ``dampstab compare`` of every
method in a fresh process, with a warm cache against the cache turned off
(``DAMPSTAB_CACHE_DIR=``), interleaved -- the figure "compare in a fresh process:
derivations cached on disk vs not" (target 1.5) that keeps the cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks._timing import AreaResult, Figure, Timing, compare, time_call

NAME = "symbolic"
TITLE = "symbolic path vs numeric path"
FORCE = "-k*sin(x) - c*v*abs(v) - d*v"
PARAMS = ("m", "k", "c", "d", "x0", "v0")


def _parameter_sets(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "m": rng.uniform(0.5, 2.0, n),
        "k": 10.0 ** rng.uniform(-1, 2, n),
        "c": rng.uniform(0.0, 1.0, n),
        "d": rng.uniform(0.0, 1.0, n),
        "x0": rng.uniform(-np.pi, np.pi, n),
        "v0": rng.uniform(-2.0, 2.0, n),
    }


def _by_hand(p: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    return -p["k"] * np.cos(p["x0"]) / p["m"], -(2.0 * p["c"] * np.abs(p["v0"]) + p["d"]) / p["m"]


#: ``dampstab compare`` of every method (the defaults) on one oscillator
COMPARE = ("compare", "--m", "1", "--k", "4", "--c", "0.4", "--h", "0.1")


def _compare_in_a_fresh_process(repeats: int) -> tuple[Timing, Timing, Figure]:
    """``dampstab compare`` in a fresh interpreter: a warm cache against none."""
    with tempfile.TemporaryDirectory(prefix="dampstab-bench-cache-") as directory:

        def command(cache: str) -> None:
            env = {**os.environ, "DAMPSTAB_CACHE_DIR": cache}
            subprocess.run(
                [sys.executable, "-m", "dampstab", *COMPARE],
                env=env,
                check=True,
                stdout=subprocess.DEVNULL,
            )

        return compare(
            ("dampstab compare, derivations cached on disk", lambda: command(directory), 1),
            ("dampstab compare, no cache (DAMPSTAB_CACHE_DIR=)", lambda: command(""), 1),
            repeats=repeats,
            figure="compare in a fresh process: derivations cached on disk vs not",
            target=1.5,
            note="time of a fresh `dampstab compare` of every method without the cache / with "
            "a warm one (the first, untimed run writes it)",
        )


def run(quick: bool) -> AreaResult:
    started = time.perf_counter()
    try:
        from dampstab import symbolic
    except ImportError as exc:
        return AreaResult(NAME, "skipped", (f"dampstab.symbolic not importable: {exc}",))
    from sympy.core.cache import clear_cache

    import dampstab

    n = 20_000 if quick else 1_000_000
    n_exact = 5 if quick else 100
    repeats = 2 if quick else 5
    params = _parameter_sets(n)
    notes: list[str] = []

    def setup() -> symbolic.NumericLinearization:
        # cold: sympy's cache would otherwise make every repeat after the first ~20x cheaper
        clear_cache()
        a_x, a_v = symbolic.linearize(FORCE, mass="m", at={"x": "x0", "v": "v0"})
        return symbolic.to_numeric(a_x, a_v, list(PARAMS))

    t_setup = time_call(
        "linearize + to_numeric (lambdify), sympy cache cleared",
        setup,
        items=1,
        repeats=1 if quick else 3,
        warmup=False,
    )
    function = setup()
    values = [params[name] for name in PARAMS]
    sym_ax, sym_av = function(*values)
    hand_ax, hand_av = _by_hand(params)
    agree = float(
        max(
            np.max(np.abs(sym_ax - hand_ax) / np.abs(hand_ax)),
            np.max(np.abs(sym_av - hand_av) / np.abs(hand_av)),
        )
    )
    if agree > 1e-12:
        notes.append(f"symbolic and hand-written coefficients differ by {agree:.1e} (relative)")

    t_sym, t_hand, fig_eval = compare(
        ("lambdified (a_x, a_v) + classify", lambda: dampstab.classify(*function(*values)), n),
        (
            "hand-written numpy (a_x, a_v) + classify",
            lambda: dampstab.classify(*_by_hand(params)),
            n,
        ),
        repeats=repeats,
        figure="symbolic (lambdified) vs hand-written numpy, per system",
        note="hand time / lambdified time (1 = no cost for going through sympy); includes "
        "validation of the lambdified results",
    )
    subset = {name: params[name][:n_exact] for name in PARAMS}

    def exact_loop() -> None:
        for i in range(n_exact):
            symbolic.linearize_numeric(
                FORCE,
                mass=float(subset["m"][i]),
                params={
                    "k": float(subset["k"][i]),
                    "c": float(subset["c"][i]),
                    "d": float(subset["d"][i]),
                },
                at={"x": float(subset["x0"][i]), "v": float(subset["v0"][i])},
            )

    t_exact = time_call(
        "linearize_numeric per system (exact sympy)",
        exact_loop,
        items=n_exact,
        repeats=1 if quick else 2,
        warmup=False,
        extrapolate_to=n,
    )
    whole = t_setup.median_s + t_sym.median_s
    figures = [
        fig_eval,
        Figure(
            "symbolic setup (linearize + lambdify)",
            t_setup.median_s,
            "s",
            note="once per force law; amortized over the systems evaluated",
        ),
        Figure(
            "symbolic path vs per-system linearize_numeric",
            t_exact.median_s / whole,
            note=f"N = {n}: linearize_numeric per system (on {n_exact}, scaled) / (setup + one "
            "vectorized evaluation + classify)",
        ),
        Figure(
            "symbolic path break-even (systems)",
            t_setup.median_s / max(t_exact.per_item_s - t_sym.per_item_s, 1e-300),
            "systems",
            note="above this many systems, setup + lambdify beats linearize_numeric per system",
        ),
    ]
    timings: list[Timing] = [t_setup, t_sym, t_hand, t_exact]
    t_cached, t_uncached, fig_cache = _compare_in_a_fresh_process(repeats=1 if quick else 3)
    figures.append(fig_cache)
    timings += [t_cached, t_uncached]
    return AreaResult(
        NAME,
        "ok",
        tuple(notes),
        {
            "force": FORCE,
            "params": list(PARAMS),
            "systems": n,
            "exact_subset": n_exact,
            "max_relative_difference_symbolic_vs_hand": agree,
        },
        tuple(timings),
        tuple(figures),
        time.perf_counter() - started,
    )
