"""The inputs and results of a trade-off: the linear system, candidates, the result, the front."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dampstab._validation import as_finite_float

FloatArray = NDArray[np.float64]

#: ``Candidate.status`` of a candidate that ran to the end with finite positions.
OK = "ok"
#: ``Candidate.status`` of a candidate that was predicted but not run.
NOT_RUN = "not run"
#: ``Candidate.status`` of a run whose positions blew up (no exception).
UNSTABLE = "unstable"

#: The operations a step is counted in (``Candidate.counts``), in this order.
COUNT_KEYS = ("force_evaluations", "jacobian_assemblies", "factorizations", "solves")


@dataclasses.dataclass(frozen=True)
class LinearSystem:
    """The linear system ``x'' = a_x x + a_v v`` (matrix ``[[0, 1], [a_x, a_v]]``).

    Parameters
    ----------
    a_x, a_v : float
        Finite coefficients (``a_x = F_x/m``, ``a_v = F_v/m``).

    Examples
    --------
    >>> LinearSystem(-4.0, -0.4)
    LinearSystem(a_x=-4.0, a_v=-0.4)
    """

    a_x: float
    a_v: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a_x", as_finite_float(self.a_x, "a_x"))
        object.__setattr__(self, "a_v", as_finite_float(self.a_v, "a_v"))


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One (method, step) of a sweep: its predicted and measured error and its cost.

    Attributes
    ----------
    method : str
        Registry name of the integrator (:data:`dampstab.integrators.METHODS`).
    dt : float
        Time step h.
    predicted_error : float
        Error predicted from the linearization (see the package notes for the
        metric); ``inf`` if the prediction overflows, NaN if none was made.
    measured_error : float
        Error of the actual run against the reference (``inf`` if it diverged);
        NaN if the candidate was not run (``verified`` False).
    seconds_per_simulated_second : float
        Wall time of the run divided by the simulated time ``steps·dt`` (median
        of ``repeats`` runs); NaN if not run. Reported only: never used to choose.
    force_evaluations : int
        Force evaluations per step from the integrator's metadata.
    linear_solves : int
        Linear solves per step from the integrator's metadata.
    stable : bool
        True if ``dt`` is inside the method's stable range for the system (every
        mode, and below the scene's stable step, for a scene).
    steps : int
        Number of steps (the run covers ``steps·dt ≥ duration``).
    max_stable_step : float
        The method's largest stable step for this system (``inf`` if
        unconditionally stable, 0 if never stable).
    timing_spread : float
        Relative spread ``(max − min)/median`` of the timing samples (0 with one).
    params : Mapping[str, float]
        The integrator's parameters (its dataclass fields).
    verified : bool
        True if the candidate was run against the reference.
    work_per_simulated_second : float
        The model cost: ``Σ counts·weights / dt`` with the model counts per step
        and the size weights of the system (package notes); the ranking key.
    counts : Mapping[str, float]
        Operations per step (:data:`COUNT_KEYS`): measured on the run when
        ``verified``, the model's otherwise.
    status : str
        ``"ok"``, ``"unstable"`` (the run blew up), ``"failed: ... at step N"``
        (an implicit step found no acceptable root), or ``"not run"`` (with why).
    """

    method: str
    dt: float
    predicted_error: float
    measured_error: float
    seconds_per_simulated_second: float
    force_evaluations: int
    linear_solves: int
    stable: bool
    steps: int
    max_stable_step: float
    timing_spread: float = 0.0
    params: Mapping[str, float] = dataclasses.field(default_factory=dict, compare=False)
    verified: bool = True
    work_per_simulated_second: float = math.nan
    counts: Mapping[str, float] = dataclasses.field(default_factory=dict, compare=False)
    status: str = OK

    def __post_init__(self) -> None:
        if math.isnan(self.work_per_simulated_second):
            # metadata alone (unit weights): a hand-made candidate still has a cost
            object.__setattr__(
                self,
                "work_per_simulated_second",
                (self.force_evaluations + self.linear_solves) / self.dt,
            )

    @property
    def force_evaluations_per_simulated_second(self) -> float:
        """``force_evaluations / dt`` (metadata): force evaluations per simulated second."""
        return self.force_evaluations / self.dt

    @property
    def error(self) -> float:
        """The measured error if the candidate was run, else the predicted one."""
        return self.measured_error if self.verified else self.predicted_error

    def as_dict(self) -> dict[str, Any]:
        """A plain dict of the fields (``params`` and ``counts`` as dicts), e.g. for JSON."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["params"] = dict(self.params)
        out["counts"] = dict(self.counts)
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class TradeoffResult:
    """The outcome of :func:`~dampstab.workprecision.tradeoff`.

    Attributes
    ----------
    candidates : tuple of Candidate
        Every (method, step) predicted, grouped by method in the order given,
        steps decreasing; ``verified`` says which were run.
    recommended : Candidate or None
        The least model work per simulated second among the stable, verified
        candidates whose measured error is ≤ ``tol`` (without ``tol``: that ran
        without failing); None if there is none (``reason`` says why).
    reason : str
        Why ``recommended`` was chosen, or the real cause of there being none.
    margin : float or None
        ``tol / recommended.measured_error`` (≥ 1; ``inf`` for a zero error).
    pareto : tuple of Candidate
        The stable candidates not dominated in (model work, error), by work.
    tol : float or None
    duration : float
        The simulated time T.
    kind : {"linear", "scene"}
    system : LinearSystem or None
    x0, v0 : float or None
        Initial state of the linear system (None for a scene).
    reference : str
        What the measured errors are against.
    reference_error : float
        Estimated error of the reference in the error metric.
    mode_a_x, mode_a_v : ndarray, shape (modes,)
        The modal ``(a_x, a_v)`` pairs of the linearization (one pair for a linear
        system; the undamped modes' for non-modal damping).
    mode_errors : ndarray, shape (candidates, modes)
        Each mode's own predicted error (NaN where the prediction is not modal).
    notes : tuple of str
        Methods that got no candidate and why, candidates not run and why, the
        reference's warnings.
    work_model : Mapping[str, float]
        The weights of :data:`COUNT_KEYS` the work is counted in.
    prediction : str
        How the errors were predicted (``"2x2"``, ``"modal"``, ``"whole system"``, ``"none"``).
    """

    candidates: tuple[Candidate, ...]
    recommended: Candidate | None
    reason: str
    margin: float | None
    pareto: tuple[Candidate, ...]
    tol: float | None
    duration: float
    kind: str
    system: LinearSystem | None
    x0: float | None
    v0: float | None
    reference: str
    reference_error: float
    mode_a_x: FloatArray
    mode_a_v: FloatArray
    mode_errors: FloatArray
    notes: tuple[str, ...] = ()
    work_model: Mapping[str, float] = dataclasses.field(default_factory=dict)
    prediction: str = "2x2"

    def by_method(self) -> dict[str, tuple[Candidate, ...]]:
        """The candidates grouped by method (insertion order), steps decreasing."""
        out: dict[str, list[Candidate]] = {}
        for c in self.candidates:
            out.setdefault(c.method, []).append(c)
        return {k: tuple(v) for k, v in out.items()}

    @property
    def not_run(self) -> tuple[Candidate, ...]:
        """The candidates that were predicted but not run."""
        return tuple(c for c in self.candidates if not c.verified)


def step_ladder(min_steps: int, max_steps: int) -> list[int]:
    """Step counts ``N`` of the form ``2^k`` or ``3·2^k`` in ``[min_steps, max_steps]``.

    Consecutive counts differ by the factors 4/3 and 3/2 (≈ √2 on average), so
    the steps ``T/N`` form a near-geometric ladder, and the least common
    multiple of any of them is at most twice the largest -- a reference run
    with that many steps (times a power of two) visits every candidate's step
    times exactly, at little cost.

    Parameters
    ----------
    min_steps, max_steps : int
        Bounds (≥ 1).

    Returns
    -------
    list of int
        Increasing counts (empty if ``min_steps > max_steps``).

    Examples
    --------
    >>> step_ladder(5, 40)
    [6, 8, 12, 16, 24, 32]
    """
    out: list[int] = []
    power = 1
    while power <= max_steps:
        for n in (power, 3 * power // 2) if power >= 2 else (power,):
            if min_steps <= n <= max_steps:
                out.append(n)
        power *= 2
    return sorted(set(out))


def usable(c: Candidate) -> bool:
    """Stable, not failed, with a finite error (measured if run, else predicted)."""
    return c.stable and (c.status == OK or c.status.startswith(NOT_RUN)) and math.isfinite(c.error)


def pareto_front(candidates: Iterable[Candidate]) -> tuple[Candidate, ...]:
    """The usable candidates not dominated in (model work, error).

    The error is the measured one for a candidate that was run, the predicted
    one otherwise (:attr:`Candidate.error`). A candidate is on the front if no
    other is at most as costly and at most as wrong, with one strictly. Sorted
    by increasing ``work_per_simulated_second``.

    Parameters
    ----------
    candidates : iterable of Candidate

    Returns
    -------
    tuple of Candidate
    """
    pool = sorted(
        (c for c in candidates if usable(c)),
        key=lambda c: (c.work_per_simulated_second, c.error, -c.dt, c.method),
    )
    front: list[Candidate] = []
    best = math.inf
    for c in pool:
        if c.error < best:
            front.append(c)
            best = c.error
    return tuple(front)
