"""The scene's stable step as a guarantee: where the per-mode answer is exact, and what replaces it.

The scene analysis reduces ``M q'' = F_x q + F_v q'`` to modes ``(a_x, a_v)`` and takes
each method's step as the minimum of :func:`dampstab.max_stable_step` over them. That is
the stable step of the whole system -- the largest ``h`` with spectral radius
``ρ(G(h)) ≤ 1`` for the ``k n × k n`` amplification matrix ``G`` of the method on the
linearized scene -- only where the modes decouple the method:

* **modal damping** (``K̃`` and ``C̃`` symmetric and commuting): one basis diagonalizes
  both, so ``G`` is block-diagonal in it, one 2×2 block per mode, for every method;
* **methods whose G is a function of hJ** (Runge-Kutta type, ``G = R(hJ)`` with the
  first-order matrix ``J = [[0, I], [−K̃, −C̃]]``; BDF2, whose roots decouple by
  eigenvalue of J) once every eigenvalue of J is known (the dense quadratic
  eigenproblem): each root of ``G`` is the root of one mode's 2×2.

Elsewhere -- non-modal damping (SPH viscosity, dashpots on some springs, drag on some
particles) with the Newmark family, symplectic Euler, the α methods -- the modes do not
decouple ``G``, and the per-mode minimum can lie above the whole system's limit (0.7 %
on ``examples/sph_column.toml`` for symplectic Euler). Two answers replace it:

* **the whole-system limit** (dense scenes, up to :data:`WHOLE_SYSTEM_LIMIT` free
  coordinates): ``G(h)`` is formed by the method's own ``step`` applied to the unit
  states of the linearized scene (:class:`DenseLinearization`), and ``h*`` is bracketed
  by bisection on ``ρ(G(h)) ≤ 1 + RHO_TOL`` to :data:`WHOLE_SYSTEM_RTOL`; the lower end
  of the bracket is reported (step kind ``"exact"``);
* **a proven lower bound** (any size) when ``K̃`` and ``C̃`` are symmetric positive
  semidefinite (step kind ``"lower bound"``), from the theorem below.

Theorem (the box bound). Let ``K̃``, ``C̃`` be symmetric positive semidefinite with
largest eigenvalues at most ``k̄`` and ``c̄``. Every registry method applied to
``q'' = −K̃ q − C̃ q'`` is a linear recurrence whose characteristic matrix is
``P(g) = p_M(g, h) I + p_C(g, h) C̃ + p_K(g, h) K̃`` with scalar polynomials ``p`` (those
of the method on the 2×2 oscillator); a Runge-Kutta method's roots are ``R(hλ)`` for
the roots λ of ``λ² I + λ C̃ + K̃``. If ``P(g) x = 0`` then ``xᴴ P(g) x = 0``, i.e. ``g``
is a root of the method on the *virtual oscillator* ``(a_x, a_v) = (−xᴴK̃x, −xᴴC̃x)``
(``‖x‖ = 1``), which lies in the box ``[−k̄, 0] × [−c̄, 0]``. So for ``h`` below the
smallest 2×2 limit over the box no root reaches the unit circle except those of
undamped modes (``C̃ x = 0``, which stay on it) and the static roots ``g = 1``: the
whole system is stable. The 2×2 limit scales as ``h(s² k, s c) = h(k, c)/s``, so its
minimum over the box lies on the two outer edges ``k = k̄`` and ``c = c̄``
(:func:`enclosure_lower_bound` samples a tighter region of the box: the band that
stiffness-proportional damping and drag leave, :class:`Enclosure`).

Anything else (a non-symmetric or indefinite ``K̃`` beyond the dense limit, or a
scene with ill-posed modes, whose whole system grows at every step) keeps the
per-mode value with step kind ``"estimate"``: stated, never presented as a guarantee.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from dampstab import integrators
from dampstab.accuracy import max_stable_step
from dampstab.particles import _assembly

__all__ = [
    "EXACT",
    "ESTIMATE",
    "LOWER_BOUND",
    "RHO_TOL",
    "STEP_KINDS",
    "WHOLE_SYSTEM_LIMIT",
    "WHOLE_SYSTEM_RTOL",
    "DenseLinearization",
    "Enclosure",
    "StepContext",
    "enclosure_lower_bound",
    "enclosure_of",
    "decoupled_by_modes",
    "scene_step",
    "spectral_radius",
    "whole_system_limit",
]

FloatArray = NDArray[np.float64]

#: The step is the whole system's limit, to :data:`WHOLE_SYSTEM_RTOL` below it (or the
#: per-mode value where the modes decouple the method).
EXACT = "exact"
#: The step is a proven lower bound of the whole system's limit (the box bound).
LOWER_BOUND = "lower bound"
#: The per-mode value, not proven: an ill-posed scene, or a non-symmetric or indefinite
#: linearization too large for the dense whole-system computation.
ESTIMATE = "estimate"
STEP_KINDS = (EXACT, LOWER_BOUND, ESTIMATE)

#: Free coordinates up to which the whole-system limit is computed from dense eigenvalues
#: of the ``k n × k n`` amplification matrix (a few eigenvalue calls per method: ~0.4 s
#: each at n = 600, k = 2).
WHOLE_SYSTEM_LIMIT: int = 600
#: Relative width of the bisection bracket of the whole-system limit; its lower end is
#: reported, so the step lies at most this fraction below the limit.
WHOLE_SYSTEM_RTOL: float = 5e-3
#: ``ρ(G) ≤ 1 + RHO_TOL`` counts as stable: the roots of undamped modes lie on the unit
#: circle, and the eigenvalue solver returns them within ~1e-13 of it.
RHO_TOL: float = 1e-8
#: The bisection gives up (and calls the method unconditionally stable on this scene, as an
#: estimate) when no step up to this multiple of the per-mode step is unstable.
_SEARCH_RANGE: float = 1e3
#: The smallest positive float: below the normal range an operation's error is absolute, in
#: units of it (at most half of one).
_SMALLEST: float = math.ulp(0.0)
#: Samples per outer edge of the box, and of the refinement about the smallest one.
_EDGE_SAMPLES: int = 257


class DenseLinearization:
    """``q'' = A_x q + A_v q'`` with dense matrices, as a ``SecondOrderProblem``.

    States are arrays of shape ``(n, m)``: ``m`` independent states side by side, so one
    step of the unit states (``m = k n``) is the whole amplification matrix.

    Parameters
    ----------
    a_x, a_v : ndarray, shape (n, n)
        ``M^{-1} F_x`` and ``M^{-1} F_v`` (or their mass-scaled, similar forms).
    """

    linear = True

    def __init__(self, a_x: FloatArray, a_v: FloatArray) -> None:
        self.a_x = a_x
        self.a_v = a_v
        self._eye = np.eye(a_x.shape[0])

    def acceleration(self, x: Any, v: Any) -> Any:
        return self.a_x @ x + self.a_v @ v

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any:
        return np.linalg.solve(self._eye - cx * self.a_x - cv * self.a_v, rhs)


def amplification_matrix(
    integrator: integrators.Integrator, a_x: FloatArray, a_v: FloatArray, h: float
) -> FloatArray:
    """The method's amplification matrix on ``q'' = A_x q + A_v q'``, shape ``(k n, k n)``.

    The integrator's own ``step`` applied to the ``k n`` unit states.
    """
    n, k = a_x.shape[0], integrator.state_size
    basis = np.eye(k * n)
    unit_states = tuple(basis[c * n : (c + 1) * n] for c in range(k))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return np.vstack(integrator.step(DenseLinearization(a_x, a_v), unit_states, h))


def spectral_radius(
    integrator: integrators.Integrator, a_x: FloatArray, a_v: FloatArray, h: float
) -> float:
    """``ρ(G(h))`` of the method on the dense linearization (``inf`` if G is not finite)."""
    g = amplification_matrix(integrator, a_x, a_v, h)
    if not np.isfinite(g).all():
        return math.inf
    return float(np.max(np.abs(np.linalg.eigvals(g)))) if g.size else 0.0


def decoupled_by_modes(integrator: integrators.Integrator) -> bool:
    """Whether the method's G on a linear system decouples by the eigenvalues of J.

    True for Runge-Kutta type methods (``G = R(hJ)``) and for multistep methods whose
    roots are functions of one eigenvalue (BDF2): given every eigenvalue of J, the
    per-mode stable step is the whole system's.
    """
    probe = np.array([-0.5 + 0.5j])
    return (
        integrator.stability_function(probe) is not None
        or integrator.multistep_roots(probe) is not None
    )


@dataclass(frozen=True)
class Enclosure:
    """A region of ``(c, k)`` holding every virtual oscillator ``(xᴴC̃x, xᴴK̃x)``, ``‖x‖ = 1``.

    With ``C̃ = α K̃ + D + E`` (``D`` diagonal, ``E`` the remainder, ``‖E‖₂ ≤ e``)
    every ``c = xᴴC̃x`` lies in ``α k + [d_lo − e, d_hi + e]``, and in ``[0, c_max]``; every
    ``k = xᴴK̃x`` in ``[0, k_max]`` (``K̃``, ``C̃`` positive semidefinite). Stiffness-
    proportional damping (a uniform cloth), uniform drag and their sums make the band
    nearly a line (for proportional damping, ``D = 0`` and ``e ≥ ‖C̃ − αK̃‖_F``); a box
    remains where nothing better is known (``α = 0``).

    Attributes
    ----------
    stiffness_max, damping_max : float
        Upper values of ``λ_max(K̃)`` (1/s²) and ``λ_max(C̃)`` (1/s).
    alpha : float
        The stiffness-proportional part of the damping (s), ``>= 0``.
    diagonal_low, diagonal_high : float
        The range of ``D`` (1/s).
    remainder : float
        ``e``, an upper bound of ``‖E‖₂`` (1/s).
    """

    stiffness_max: float
    damping_max: float
    alpha: float = 0.0
    diagonal_low: float = 0.0
    diagonal_high: float = math.inf
    remainder: float = 0.0

    def scaled(self, tau: float) -> Enclosure:
        """The same region with time measured in units of ``tau`` (a power of two).

        Exact in the normal range; a bound that leaves it is rounded outwards, and where
        ``α/τ`` would be rounded the region is the plain box (a rounded ``α`` moves the band
        by ``δα·k``, which nothing here bounds).
        """
        mantissa, exponent = math.frexp(tau)
        if mantissa != 0.5:
            raise ValueError(f"tau must be a power of two, got {tau!r}")
        exponent -= 1
        stiffness_max = _outward(self.stiffness_max, 2 * exponent, math.inf)
        damping_max = _outward(self.damping_max, exponent, math.inf)
        try:
            alpha = math.ldexp(self.alpha, -exponent)
        except OverflowError:
            alpha = math.inf
        if self.alpha != 0.0 and not sys.float_info.min <= alpha < math.inf:
            return Enclosure(stiffness_max, damping_max)  # α/τ rounded, or beyond the range
        return Enclosure(
            stiffness_max,
            damping_max,
            alpha,
            _outward(self.diagonal_low, exponent, -math.inf),
            _outward(self.diagonal_high, exponent, math.inf),
            _outward(self.remainder, exponent, math.inf),
        )

    def damping_range(self, stiffness: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The interval of ``c`` over the region at each ``k``."""
        low = np.maximum(self.alpha * stiffness + (self.diagonal_low - self.remainder), 0.0)
        high = np.minimum(
            self.alpha * stiffness + (self.diagonal_high + self.remainder), self.damping_max
        )
        return np.minimum(low, high), high


def enclosure_of(
    stiffness: Any, damping: Any, stiffness_max: float, damping_max: float
) -> Enclosure:
    """The :class:`Enclosure` of ``K̃``, ``C̃`` (sparse or dense, symmetric).

    Fits ``α`` to the off-diagonal entries (least squares, ``α ≥ 0``); the remainder is
    bounded by its largest absolute row sum (Gershgorin: ``‖E‖₂ ≤ max_i Σ_j |E_ij|``
    for symmetric ``E``).

    Both bounds hold for the float matrices, their rounding included: each ``c − αk`` is
    formed within ``ε(|c| + 2α|k|)`` of its exact value (for the ``α`` returned), so the range
    of ``D`` is widened by that much entry by entry, and each row sum of ``|E|`` is taken with
    those slacks added and rounded up by ``(m + 2)ε`` for rows of ``m`` entries. Below the
    normal range an operation's error is absolute (half the smallest subnormal): a few of
    those are added per entry, which also covers entries that underflow when scaled to unit
    size, and a remainder that is itself subnormal is rounded up.
    """
    k_mat, c_mat = _canonical(stiffness), _canonical(damping)
    # exact power-of-two scalings keep the sums of products from underflowing (a heavily
    # damped scene has K̃τ² ≈ 1e-160 in the time unit τ)
    k_exp = _exponent(k_mat)
    c_exp = _exponent(c_mat)
    shared = _assembly.same_pattern(k_mat, c_mat)
    k_rows = _entry_rows(k_mat)
    c_rows = k_rows if shared else _entry_rows(c_mat)
    k_on = k_rows == k_mat.indices  # the diagonal entries
    c_on = k_on if shared else c_rows == c_mat.indices
    k_diag, c_diag = _diagonal(k_mat, k_rows, k_on), _diagonal(c_mat, c_rows, c_on)
    k_unit = _unit_off_diagonal(k_mat, k_on, -k_exp)
    c_unit = _unit_off_diagonal(c_mat, c_on, -c_exp)
    k_norm2 = float(k_unit @ k_unit)
    eps = np.finfo(float).eps
    if shared:
        cross = float(k_unit @ c_unit)
    else:
        k_off = sp.csr_matrix((k_unit, k_mat.indices, k_mat.indptr), shape=k_mat.shape)
        c_off = sp.csr_matrix((c_unit, c_mat.indices, c_mat.indptr), shape=c_mat.shape)
        cross = float(k_off.multiply(c_off).sum())
    try:
        # α as returned (rounded where it is subnormal), and the same number in the units
        alpha = math.ldexp(max(cross / k_norm2, 0.0) if k_norm2 > 0 else 0.0, c_exp - k_exp)
    except OverflowError:  # C̃/K̃ beyond the float range: the plain box
        return Enclosure(stiffness_max, damping_max)
    alpha_unit = math.ldexp(alpha, k_exp - c_exp)
    # (an entry scaled to the units, a product or a difference can leave the normal range,
    # where its error is absolute: up to 2^-1075 each, four of them per entry at most)
    floor = 4.0 * (1.0 + alpha_unit) * _SMALLEST
    if shared:
        # one pattern (dashpots on the springs): entry by entry, no sparse merges
        remainder_unit = np.abs(c_unit - alpha_unit * k_unit) + (
            eps * (np.abs(c_unit) + 2.0 * alpha_unit * np.abs(k_unit)) + floor
        )
        row_sums = np.bincount(k_rows, weights=remainder_unit, minlength=k_mat.shape[0])
        lengths = np.diff(k_mat.indptr)
    else:
        lengths = np.diff(k_mat.indptr) + np.diff(c_mat.indptr)
        row_sums = (
            np.asarray(
                abs(c_off - alpha_unit * k_off).sum(axis=1)
                + eps * (abs(c_off).sum(axis=1) + 2.0 * alpha_unit * abs(k_off).sum(axis=1))
            ).ravel()
            + floor * lengths
        )
    longest = int(lengths.max()) if lengths.size else 0
    largest = float(row_sums.max()) * (1.0 + (longest + 2) * eps) if row_sums.size else 0.0
    remainder = _outward(largest, c_exp, math.inf)
    with np.errstate(over="ignore", invalid="ignore"):
        diagonal = c_diag - alpha * k_diag
        slack = eps * (np.abs(c_diag) + 2.0 * alpha * np.abs(k_diag)) + 8.0 * _SMALLEST
    if diagonal.size == 0 or not (np.isfinite(diagonal).all() and np.isfinite(slack).all()):
        return Enclosure(stiffness_max, damping_max)
    return Enclosure(
        stiffness_max,
        damping_max,
        alpha,
        float((diagonal - slack).min()),
        float((diagonal + slack).max()),
        remainder,
    )


def _outward(value: float, exponent: int, direction: float) -> float:
    """``value · 2^exponent``: exact in the normal range (``±inf`` beyond it); where it falls
    below, rounded to nearest there, one ulp towards ``direction``."""
    try:
        scaled = math.ldexp(value, exponent)
    except OverflowError:
        return math.copysign(math.inf, value)
    if value != 0.0 and abs(scaled) < sys.float_info.min:
        return math.nextafter(scaled, direction)
    return scaled


def _canonical(matrix: Any) -> sp.csr_matrix:
    """CSR with sorted indices and no duplicates: each stored entry is one matrix entry, so
    sums of products over ``.data`` are the matrix's."""
    csr = _assembly.as_csr(matrix)
    if not csr.has_canonical_format:
        csr = csr.copy()
        csr.sum_duplicates()
    return csr


def _entry_rows(matrix: sp.csr_matrix) -> NDArray[np.intp]:
    """The row of each stored entry."""
    return np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))


def _diagonal(
    matrix: sp.csr_matrix, rows: NDArray[np.intp], on_diagonal: NDArray[np.bool_]
) -> FloatArray:
    """The diagonal of a canonical CSR matrix, from its entries' rows and which of them are
    on it (``matrix.diagonal()`` without scipy's own pass)."""
    diagonal = np.zeros(matrix.shape[0])
    diagonal[rows[on_diagonal]] = matrix.data[on_diagonal]
    return diagonal


def _unit_off_diagonal(
    matrix: sp.csr_matrix, on_diagonal: NDArray[np.bool_], exponent: int
) -> FloatArray:
    """``2^exponent`` times each stored entry, 0 on the diagonal (exact, entry by entry:
    ``2^exponent`` alone may overflow)."""
    return np.where(on_diagonal, 0.0, np.ldexp(matrix.data, exponent))


def _exponent(matrix: sp.csr_matrix) -> int:
    data = matrix.data
    largest = float(np.max(np.abs(data))) if data.size else 0.0
    return math.frexp(largest)[1] if largest > 0 and math.isfinite(largest) else 0


def enclosure_lower_bound(method: str, params: Mapping[str, Any], region: Enclosure) -> float:
    """The smallest 2×2 stable step over an :class:`Enclosure` of the virtual oscillators.

    A lower bound of the whole-system limit (module docstring), up to the sampling: the
    region is sampled at 257 stiffnesses × 9 damping rates, and the smallest sample
    refined on a 33 × 9 grid between its neighbours.

    Returns
    -------
    float
        ``inf`` when the region holds only the rigid point 0 or the method is stable on
        all of it.
    """
    if region.stiffness_max <= 0 and region.damping_max <= 0:
        return math.inf
    k_grid = np.linspace(0.0, max(region.stiffness_max, 0.0), _EDGE_SAMPLES)
    best, where = _region_min(method, params, region, k_grid)
    i = int(where)
    lo, hi = max(i - 1, 0), min(i + 1, k_grid.size - 1)
    if hi > lo:
        fine = np.linspace(k_grid[lo], k_grid[hi], 33)
        best = min(best, _region_min(method, params, region, fine)[0])
    return best


def _region_min(
    method: str, params: Mapping[str, Any], region: Enclosure, k_grid: FloatArray
) -> tuple[float, int]:
    low, high = region.damping_range(k_grid)
    t = np.linspace(0.0, 1.0, 9)
    stiffness = np.repeat(k_grid[:, None], t.size, axis=1)
    damping = low[:, None] + (high - low)[:, None] * t[None, :]
    steps = _steps(method, params, stiffness, damping)
    flat = int(np.argmin(steps))
    return float(steps.flat[flat]), flat // t.size


def _steps(
    method: str, params: Mapping[str, Any], stiffness: FloatArray, damping: FloatArray
) -> FloatArray:
    # the point (0, 0) is a free (rigid) oscillator: it constrains nothing
    free = (stiffness == 0) & (damping == 0)
    steps = np.asarray(
        max_stable_step(method, 0.0 - stiffness, 0.0 - damping, **params), dtype=float
    ).reshape(stiffness.shape)
    return np.where(free, math.inf, steps)


def whole_system_limit(
    integrator: integrators.Integrator,
    a_x: FloatArray,
    a_v: FloatArray,
    *,
    guess: float,
    lower: float = 0.0,
    rtol: float = WHOLE_SYSTEM_RTOL,
) -> float:
    """The largest step at which the whole linearized system is stable, from below.

    Parameters
    ----------
    integrator : Integrator
    a_x, a_v : ndarray, shape (n, n)
        The linearization ``q'' = A_x q + A_v q'`` (in any exact time unit).
    guess : float
        A step near the limit (the per-mode value), ``> 0``.
    lower : float, optional
        A step known to be stable (the box bound), or 0.
    rtol : float, optional
        Relative width of the final bracket.

    Returns
    -------
    float
        The lower end ``h`` of a bracket ``[h, h(1 + rtol)]`` with ``ρ(G(h)) ≤ 1 + RHO_TOL``
        and ``ρ(G(h(1 + rtol))) > 1 + RHO_TOL``; ``inf`` if no step up to
        ``_SEARCH_RANGE`` times the guess is unstable; ``0`` if even ``1e-6`` times the
        guess is unstable (a growing mode).

    Notes
    -----
    Assumes the stable steps form an interval ``(0, h*]``, as they do for the registry's
    methods on passive systems (below the box bound, the theorem of the module docstring
    proves it). Cost: one dense eigenvalue problem of size ``k n`` per bisection step.
    """

    def stable(step: float) -> bool:
        return spectral_radius(integrator, a_x, a_v, step) <= 1.0 + RHO_TOL

    if lower > 0 and not stable(lower * (1.0 + rtol)):
        return lower
    low = lower if lower > 0 else 0.0
    if low == 0.0:
        if stable(guess):
            low = guess
        else:
            probe = guess
            while probe > 1e-6 * guess:
                probe *= 0.5
                if stable(probe):
                    low = probe
                    break
            if low == 0.0:
                return 0.0
    high = max(low, guess) * (1.0 + 4.0 * rtol)
    while stable(high):
        low, high = high, 2.0 * high
        if high > _SEARCH_RANGE * guess:
            return math.inf
    while high - low > rtol * low:
        middle = 0.5 * (low + high)
        if stable(middle):
            low = middle
        else:
            high = middle
    return low


@dataclass(frozen=True, eq=False)
class StepContext:
    """What the analysis knows of the whole linearization beyond its modes.

    Attributes
    ----------
    decoupled : bool
        The modes decouple every method (modal damping, every mode computed).
    complete : bool
        Every eigenvalue of J is known (dense analysis).
    enclosure : Enclosure or None
        Where the virtual oscillators lie, when ``K̃`` and ``C̃`` are symmetric positive
        semidefinite (certified or checked); None otherwise.
    a_x, a_v : ndarray, shape (n, n), or None
        The dense linearization ``−K̃ τ²``, ``−C̃ τ`` in the time unit ``tau`` (dense
        scenes up to :data:`WHOLE_SYSTEM_LIMIT` free coordinates), else None.
    tau : float
        The exact (power of two) time unit of ``a_x``, ``a_v``.
    ill_posed : bool
        The scene has growing modes: its whole system is unstable at every step.
    """

    decoupled: bool
    complete: bool
    enclosure: Enclosure | None = None
    a_x: FloatArray | None = None
    a_v: FloatArray | None = None
    tau: float = 1.0
    ill_posed: bool = False


def scene_step(
    method: str, params: Mapping[str, Any], per_mode: float, context: StepContext
) -> tuple[float, str]:
    """A method's stable step on the scene and its kind, from the per-mode value.

    Parameters
    ----------
    method : str
        Registry name.
    params : mapping
        Its parameters.
    per_mode : float
        The minimum of the 2×2 stable steps over the analysis's constraining modes.
    context : StepContext

    Returns
    -------
    step : float
    kind : {"exact", "lower bound", "estimate"}
    """
    integrator = integrators.get(method, **params)
    if context.decoupled or (context.complete and decoupled_by_modes(integrator)):
        return per_mode, EXACT  # (with ill-posed modes: exact for the modes that can be stable)
    if context.ill_posed:
        return per_mode, ESTIMATE
    bound = (
        enclosure_lower_bound(method, params, context.enclosure)
        if context.enclosure is not None
        else None
    )
    if bound is not None and math.isinf(bound):
        return bound, EXACT  # the theorem: stable at every step
    if context.a_x is not None and context.a_v is not None:
        if per_mode == 0.0 and bound is None:
            return 0.0, EXACT
        tau = context.tau
        lower = bound / tau if bound is not None else 0.0
        guess = per_mode / tau if 0 < per_mode < math.inf else max(lower, 1.0)
        step = whole_system_limit(
            integrators.numeric(integrator), context.a_x, context.a_v, guess=guess, lower=lower
        )
        if math.isinf(step) and bound is None:
            return step, ESTIMATE  # stable as far as the search went, not proven beyond
        return step * tau, EXACT
    if bound is not None:
        return bound, LOWER_BOUND
    return per_mode, ESTIMATE
