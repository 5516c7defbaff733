"""Scene stability analysis: modes, regimes, stable steps and the limiting force.

The linearization of ``M x'' = F(x, v)`` about a state, over the free
coordinates, is

    M q'' = F_x q + F_v q',

with the force Jacobians ``F_x``, ``F_v`` of the scene. The analysis turns it
into one pair ``(a_x, a_v)`` per mode, and the same vectorized 2×2 functions
that describe a single oscillator (:func:`dampstab.classify`,
:func:`dampstab.max_stable_step`) answer for the scene.

Modal damping
-------------
With ``K̃ = M^{-1/2} (−F_x) M^{-1/2}`` and ``C̃ = M^{-1/2} (−F_v) M^{-1/2}``, the
damping is *modal* (classical) iff both are symmetric and they commute,
``K̃ C̃ = C̃ K̃`` (Caughey and O'Kelly [1]_): then one orthonormal basis
diagonalizes both, and each mode is the oscillator
``(a_x, a_v) = (−ω_j², −c_j)`` with ``ω_j² = φ_jᵀ K̃ φ_j``, ``c_j = φ_jᵀ C̃ φ_j``
(Rayleigh damping ``C = αM + βK`` is the best-known case). The test used is

    ‖K̃ C̃ − C̃ K̃‖_F ≤ modal_rtol · ‖K̃‖_F ‖C̃‖_F,   ‖K̃ − K̃ᵀ‖_F ≤ modal_rtol · ‖K̃‖_F

(and the same for C̃), with ``modal_rtol = 1e-9`` by default: round-off in
assembling a modal scene gives ≈ 1e-16 · n, a genuinely non-modal one ≥ 1e-3
typically. Each mode then has its regime, damping ratio ζ and natural frequency.

Non-modal damping
-----------------
Otherwise the modes are the eigenvalues of the quadratic eigenvalue problem
``(λ² I + λ C̃ + K̃) ψ = 0``, computed from its companion linearization
``[[0, I], [−K̃, −C̃]]`` (:func:`scipy.linalg.eig`). Each eigenvalue gets a
regime (complex: under-damped or undamped; real negative: over-damped; zero:
free; positive real part: ill-posed). To count modes, a complex-conjugate pair
is one mode with ``(a_x, a_v) = (−|λ|², 2 Re λ)``; real eigenvalues are paired
by the similarity of their eigenvectors into ``(a_x, a_v) = (−λ₁λ₂, λ₁ + λ₂)``.
The 2×2 system of each pair has exactly that pair's eigenvalues, so the stable
step over the pairs is exact for methods whose stability depends only on the
first-order matrix's eigenvalues (Runge-Kutta type), whatever the pairing;
for the second-order methods (Newmark family) it is the decoupled estimate.

Zero eigenvalues
----------------
Rigid-body modes (a free body's translations and rotations) have ``ω² = 0`` up
to round-off, which can come out as ``±1e-13 · ω_max²`` -- and read as ill-posed
or over-damped. Values with ``|ω²| ≤ zero_rtol · max|ω²|`` (and damping with
``|c| ≤ zero_rtol · max|c|``) are therefore set to exactly zero,
``zero_rtol = 1e-10`` by default, so those modes read "free". In the quadratic
eigenproblem a rigid mode is a defective double root at zero, which LAPACK
splits by ``√eps`` (far above any fixed tolerance); those modes are deflated
before the eigen-solve (the common null space of ``K̃`` and ``C̃``, from an SVD
with the same relative tolerance). Every computation (dense and Lanczos) is done
in a unit of time ``τ = 2^e`` (exact) that makes ``‖K̃‖τ²`` or ``‖C̃‖τ`` of order
one, so the verdicts are the same for stiffnesses from 1e-300 to 1e300. Rates
``k/m`` (or ``c/m``) beyond the float range are an error, not inf or zero modes;
a mode more than ~1e300 times slower than the fastest underflows to zero in that
unit (it reads undamped, or ``a_x = 0``, over-damped).

Large scenes
------------
Above ``dense_limit`` free coordinates (1500 by default; ``qep_limit`` = 600
for non-modal damping, whose dense eigenproblem is twice the size and
non-symmetric) no dense matrix is formed. The highest natural frequency comes from Lanczos
(:func:`scipy.sparse.linalg.eigsh`) on the symmetric part of ``K̃``, the lowest
(to detect ill-posed, buckling modes) from Lanczos on ``λ_max I − K̃`` -- resolved
only to ``LANCZOS_LOW_RTOL · ω_max²`` (1e-4), so smaller negative eigenvalues
read as free; the search is skipped when every force term certifies its stiffness
positive semidefinite (``Force.stiffness_is_semidefinite``, e.g. springs none of
which is compressed) -- and the
largest damping rate from ``C̃`` (or, when ``C̃ = αK̃`` to round-off, as for
springs at rest with one ratio c/k, as ``α λ_max(K̃)``). Lanczos stops at a
residual ``‖K̃ψ − θψ‖ ≤ LANCZOS_RTOL · θ`` (1e-6, checked with an explicit
mat-vec); ``omega_max`` is the Rayleigh quotient θ of ψ (its error is of order
``‖r‖²/gap``, far smaller), and the step uses ``θ + ‖r‖``, the upper end of the
interval that holds the eigenvalue θ approximates [4]_: at most ≈ 5e-7 relative
more conservative than the exact step. (As always with Lanczos from a random
start, θ approximates the largest eigenvalue with overwhelming probability, not
certainly; use ``bound="gershgorin"`` for a guarantee.) The time unit τ makes only
the larger of ``‖K̃‖τ²`` and ``‖C̃‖τ`` of order one -- with strong damping the other
can be 1e-160, where LAPACK's tridiagonal eigen-solve returned a top Ritz value 27 %
low and squared residual norms underflow -- so each Lanczos run also scales its
operator exactly (a power of two) to a Gershgorin radius of order one, and norms are
computed from scaled vectors. Should neither the recurrence nor its fallback
(ARPACK) certify a pair to that tolerance, the result is the Gershgorin box below
(``method == "gershgorin"``, ``omega_max_bound`` set), never an uncertified value.
The Lanczos is the plain three-term recurrence without re-orthogonalization [6]_; it
keeps its basis vectors while they fit ``LANCZOS_BASIS_BYTES`` and assembles ψ from them,
replaying in a second pass the steps of a longer run beyond them. Its cost is its
mat-vecs (split over threads for large matrices, and there, with numba, formed from the
upper triangle alone: half the bytes), about ``c/√gap`` of them for the
relative gap below the top of the spectrum -- a few dozen for a random network, whose
stiffest modes are localized (40 at 10⁵ springs, 80 at 10⁶, as the top two come closer),
and growing with n for a regular cloth, whose top is clustered (gap ∝ 1/n; 632 and 1000
steps at 10⁵ and 10⁶ springs). Coordinates whose row is empty (a flat cloth's
out-of-plane motion at rest) are exact zero modes and are left out of it. Above ``RCM_MIN_SIZE``
coordinates a scattered numbering is first reordered by reverse Cuthill-McKee
[5]_ for cache-local mat-vecs. The stable step is the minimum of
:func:`max_stable_step` over the candidate modes ``(−ω_max², −ψᵀC̃ψ)`` (the
stiffest mode ψ with its Rayleigh damping) and ``(−φᵀK̃φ, −c_max)`` (the most
damped one). With ``bound="gershgorin"`` the Lanczos values are replaced by
Gershgorin upper bounds (``max_i Σ_j |K̃_ij|``), guaranteed ≥ the true
``ω_max²`` and ``c_max``, and the candidates become the corners of the box
``[−ω_G², 0] × [−c_G, 0]``: a conservative step for methods whose limit
decreases with stiffness and damping.

Limiting force
--------------
For the limiting mode ``φ`` (physical coordinates), each force term's share of
its stiffness is ``φᴴ(−F_x^term)φ / φᴴ(−F_x)φ``; ``limited_by`` is the term
with the largest share. When the damping dominates the mode
(``a_v² > 4|a_x|``, over-damped: its fast root is ≈ ``a_v``, e.g. strong drag),
the shares of its damping ``φᴴ(−F_v^term)φ / φᴴ(−F_v)φ`` are used instead.

References
----------
.. [1] T. K. Caughey and M. E. J. O'Kelly, "Classical normal modes in damped
   linear dynamic systems", J. Appl. Mech. 32(3), 583-588, 1965.
.. [2] F. Tisseur and K. Meerbergen, "The quadratic eigenvalue problem",
   SIAM Review 43(2), 235-286, 2001.
.. [3] C. Lanczos, "An iteration method for the solution of the eigenvalue
   problem of linear differential and integral operators", J. Res. Nat. Bur.
   Standards 45, 255-282, 1950.
.. [4] B. N. Parlett, "The Symmetric Eigenvalue Problem", SIAM, 1998
   (Thm 4.5.1: a symmetric matrix has an eigenvalue within ``‖Aψ − θψ‖`` of θ).
.. [5] E. Cuthill and J. McKee, "Reducing the bandwidth of sparse symmetric
   matrices", Proc. 24th ACM National Conference, 157-172, 1969.
.. [6] C. C. Paige, "Accuracy and effectiveness of the Lanczos algorithm for the
   symmetric eigenproblem", Linear Algebra Appl. 34, 235-258, 1980.
"""

from __future__ import annotations

import math
import mmap
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, check_choice
from dampstab.particles import _assembly, _symmetric, _whole_system
from dampstab.particles._symmetric import SymmetricSplit
from dampstab.particles._whole_system import StepContext

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = [
    "DENSE_LIMIT",
    "QEP_LIMIT",
    "MODAL_RTOL",
    "ZERO_RTOL",
    "SceneAnalysis",
    "analyze_scene",
    "static_equilibrium",
]

#: Free coordinates above which no dense matrix is formed (sparse Lanczos estimates instead).
#: The dense modal analysis is a symmetric eigenproblem of this size (seconds).
DENSE_LIMIT: int = 1500
#: Free coordinates above which a non-modal scene is not solved as a dense quadratic
#: eigenproblem (its companion matrix has twice the size, and a non-symmetric eigensolver
#: with eigenvectors costs ~ 20x the symmetric one) but estimated like a large scene.
QEP_LIMIT: int = 600
#: Relative tolerance of the modal-damping (commutation and symmetry) test.
MODAL_RTOL: float = 1e-9
#: Eigenvalues below this fraction of the spectrum's scale are exact zeros (rigid modes).
ZERO_RTOL: float = 1e-10
#: Lanczos (ARPACK) residual tolerance of the sparse estimate of the largest eigenvalue:
#: ``‖Aψ − θψ‖ ≤ LANCZOS_RTOL · θ``. The Ritz value θ itself is then far more accurate
#: (its error is ≈ ‖r‖²/gap), and the stable step is computed from ``θ + ‖r‖``, an upper
#: value of the eigenvalue θ approximates: a step at most ≈ LANCZOS_RTOL/2 conservative.
#: 1e-10 cost twice the iterations on a cloth (clustered top of the spectrum) for nothing.
#: (Paige's finite-precision bounds for the recurrence without re-orthogonalization are far
#: below this: ~ steps · eps · ‖A‖.)
LANCZOS_RTOL: float = 1e-6
#: Free coordinates from which the Lanczos runs on a reverse Cuthill-McKee reordering of
#: the matrix (when its numbering is scattered): the mat-vecs then gather from nearby memory.
RCM_MIN_SIZE: int = 200_000
#: Sparse path: accuracy of the lowest eigenvalue, relative to the largest; negative
#: eigenvalues smaller than twice this read as zero (free), larger ones as ill-posed.
LANCZOS_LOW_RTOL: float = 1e-4
#: Memory the Lanczos recurrence may use to store its basis vectors, from which it then
#: assembles the Ritz vector directly; the steps of a longer run beyond it are replayed
#: (a second mat-vec each). Rows never written are never faulted in (Linux, macOS), and the
#: rows written are in base pages, not transparent huge pages (:func:`_lazy_rows`).
LANCZOS_BASIS_BYTES: int = 512 * 2**20
#: The Lanczos mat-vec is split over threads in row blocks of at least this many entries:
#: handing a block to a thread costs ~0.2-0.4 ms here, and below ~2·10⁶ entries a serial
#: mat-vec, cache-resident, is as fast (measured on 2 cores: 0.8·10⁶ entries 0.83×,
#: 1.6·10⁶ 0.99×, 3.2·10⁶ 1.56×, 6.3·10⁶ 1.70×, 12.6·10⁶ 1.53× with two threads). From
#: ``2 · PARALLEL_MIN_ENTRIES`` entries on, with numba, it is the upper-triangle product
#: (:mod:`dampstab.particles._symmetric`).
PARALLEL_MIN_ENTRIES: int = 1 << 20

FloatArray = NDArray[np.float64]

#: Default reference method for ``limited_by`` when the scene names none: the workhorse
#: explicit methods of particle codes, in this order, if conditionally stable.
_REFERENCE_PREFERENCE = ("symplectic_euler", "verlet", "central_difference", "rk4")


@dataclass(frozen=True, eq=False)
class SceneAnalysis:
    """The linearized modes of a scene and what they imply for time stepping.

    Attributes
    ----------
    n_free : int
        Number of free coordinates (modes, when ``complete``).
    complete : bool
        True if every mode was computed (dense analysis); False for the
        sparse estimate of large scenes, where the arrays hold only the
        candidate limiting modes.
    modal : bool or None
        Whether the damping is modal (None when not determined: sparse path).
    a_x, a_v : ndarray, shape (m,)
        The modes' 2×2 coefficients, sorted by increasing ``ω² = −a_x``.
    regimes : ndarray of int8, shape (m,)
        :class:`~dampstab.regimes.Regime` of each mode.
    natural_frequency, damping_ratio : ndarray, shape (m,)
        ``ω_n`` and ζ of each mode (NaN where undefined, e.g. ill-posed modes).
    eigenvalues : ndarray of complex, shape (2m,) or (0,)
        Quadratic eigenvalues (non-modal dense analysis), sorted by real part.
    eigenvalue_regimes : ndarray of int8, shape (2m,) or (0,)
        Regime of each quadratic eigenvalue: that of the mode it belongs to.
    omega_max : float
        Highest undamped natural frequency, ``√(λ_max(K̃))`` (0 if none is positive).
    omega_max_bound : float or None
        Gershgorin upper bound of ``omega_max`` when ``method == "gershgorin"``:
        ``bound="gershgorin"`` was asked for, or (sparse path) no Lanczos residual
        certified an estimate, and the guaranteed bounds were used instead.
    stable_step : mapping of str to float
        Largest stable step per method of the whole linearized scene: ``inf``
        when unconditionally stable (or no mode constrains the step), ``0``
        when no step is stable (e.g. forward Euler on an undamped mode).
        Ill-posed and free (rigid) modes are left out: the first grow and the
        second drift whatever the step.
    step_kind : mapping of str to str
        What each step is (:mod:`dampstab.particles._whole_system`): ``"exact"``
        (the whole system's limit, at most 0.5 % below it), ``"lower bound"`` (a proven
        lower bound of it) or ``"estimate"`` (the per-mode value, not proven: an
        ill-posed scene, or a large non-symmetric or indefinite linearization).
    limiting_mode : mapping of str to int or None
        Index into ``a_x``/``a_v`` of the mode that sets each method's step.
    reference_method : str or None
        The method whose limiting mode ``limited_by`` describes.
    limited_by : str or None
        Name of the force term dominating the reference method's limiting mode.
    force_shares : mapping of str to float
        Each force term's share of that mode's stiffness (or damping).
    limiting_shape : ndarray, shape (n_free,)
        The limiting mode's shape in the free coordinates (physical, unit norm).
    ill_posed : int
        Number of ill-posed (growing) modes; they are excluded from the stable
        step, since no step size can make a growing solution bounded.
    method : str
        "dense-modal", "dense-qep", "lanczos" or "gershgorin" (the latter also when
        the Lanczos estimates could not be certified: see ``omega_max_bound``).
    """

    n_free: int
    complete: bool
    modal: bool | None
    a_x: FloatArray
    a_v: FloatArray
    regimes: NDArray[np.int8]
    natural_frequency: FloatArray
    damping_ratio: FloatArray
    eigenvalues: NDArray[np.complex128]
    eigenvalue_regimes: NDArray[np.int8]
    omega_max: float
    omega_max_bound: float | None
    stable_step: Mapping[str, float]
    step_kind: Mapping[str, str]
    limiting_mode: Mapping[str, int | None]
    reference_method: str | None
    limited_by: str | None
    force_shares: Mapping[str, float]
    limiting_shape: FloatArray
    ill_posed: int
    method: str
    step_context: StepContext = field(repr=False)

    @property
    def regime_counts(self) -> dict[str, int]:
        """Number of modes per regime label (all six labels, zeros included)."""
        from dampstab.regimes import Regime

        counts = np.bincount(np.asarray(self.regimes, dtype=np.intp), minlength=len(Regime))
        return {regime.label: int(counts[regime]) for regime in Regime}

    def step_for(self, method: str, **params: Any) -> float:
        """Largest stable step of ``method`` with ``params`` over these modes.

        The same computation as :attr:`stable_step`, for a method or
        parameters not analyzed: no new eigen-solve, only
        :func:`~dampstab.max_stable_step` over the stored (candidate) modes.

        Examples
        --------
        >>> from dampstab.particles import chain
        >>> result = analyze_scene(chain(4, k=1.0), methods=[])
        >>> result.step_for("symplectic_euler") == 2 / result.omega_max
        True
        """
        ((name, params_checked),) = _method_parameters({method: params}).items()
        per_mode = _method_step(name, params_checked, self.a_x, self.a_v, self.regimes)[0]
        return _whole_system.scene_step(name, params_checked, per_mode, self.step_context)[0]

    def modes(self) -> list[dict[str, Any]]:
        """The modes as a list of ``{"a_x", "a_v", "regime"}`` (regime as its label)."""
        from dampstab.regimes import Regime

        return [
            {"a_x": float(ax), "a_v": float(av), "regime": Regime(int(r)).label}
            for ax, av, r in zip(self.a_x, self.a_v, self.regimes, strict=True)
        ]


# --------------------------------------------------------------------------------------------
# entry point
# --------------------------------------------------------------------------------------------


def analyze_scene(
    scene: Scene,
    x: ArrayLike | None = None,
    v: ArrayLike | None = None,
    *,
    about: str = "state",
    methods: Mapping[str, Mapping[str, Any]] | list[str] | None = None,
    reference_method: str | None = None,
    dense_limit: int = DENSE_LIMIT,
    qep_limit: int = QEP_LIMIT,
    bound: str = "lanczos",
    modal_rtol: float = MODAL_RTOL,
    zero_rtol: float = ZERO_RTOL,
) -> SceneAnalysis:
    """Linearize a scene and analyze its modes, regimes and stable steps.

    Parameters
    ----------
    scene : Scene
    x, v : array_like, shape (n, d), optional
        The state to linearize about (the scene's initial state by default).
    about : {"state", "rest"}, optional
        "state" linearizes about ``(x, v)``; "rest" about the static
        equilibrium ``F(x*, 0) = 0`` found by Newton from ``x``
        (:func:`static_equilibrium`).
    methods : list of str or mapping of str to dict, optional
        Integrators to compute stable steps for, with their parameters
        (``{"newmark": {"beta": 0.25}}``). Default: every registry method
        with its default parameters.
    reference_method : str, optional
        The method whose limiting mode ``limited_by`` describes. Default: the
        scene's ``[integrator] method`` if given, else the first of
        symplectic Euler, Verlet, central difference and RK4 that is analyzed
        and conditionally stable, else the method with the smallest positive
        finite step.
    dense_limit : int, optional
        Free coordinates up to which the full dense modal analysis is done.
    qep_limit : int, optional
        Free coordinates up to which a non-modal scene is solved as a dense
        quadratic eigenproblem; larger non-modal scenes get the sparse estimate.
    bound : {"lanczos", "gershgorin"}, optional
        "lanczos" (default): every mode up to ``dense_limit``, Lanczos estimates
        above. "gershgorin": at any size, the guaranteed Gershgorin bounds of the
        candidate modes (module docstring) instead of every mode.
    modal_rtol, zero_rtol : float, optional
        Tolerances of the modal-damping test and of zero eigenvalues (module docstring).

    Returns
    -------
    SceneAnalysis

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> result = analyze_scene(chain(3, k=2.0, mass=0.5), methods=[])
    >>> round(result.omega_max, 12) == round(2 * 2.0 * math.sin(3 * math.pi / 8), 12)
    True
    >>> result.regime_counts["undamped"]
    3
    """
    check_choice(about, "about", ("state", "rest"))
    check_choice(bound, "bound", ("lanczos", "gershgorin"))
    for limit, limit_name in ((dense_limit, "dense_limit"), (qep_limit, "qep_limit")):
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 0:
            raise InvalidParameterError(f"{limit_name} must be an integer >= 0, got {limit!r}")
    for value, name in ((modal_rtol, "modal_rtol"), (zero_rtol, "zero_rtol")):
        if not (isinstance(value, (int, float)) and 0 <= value < 1):
            raise InvalidParameterError(f"{name} must be in [0, 1), got {value!r}")
    method_params = _method_parameters(methods)
    xs, vs = scene._state(x, v)
    if about == "rest":
        xs = static_equilibrium(scene, xs)
        vs = np.zeros_like(xs)

    problem = scene.problem()
    term_jacobians = {
        name: (problem.restrict(jx), problem.restrict(jv))
        for name, (jx, jv) in scene.force_jacobians(xs, vs).items()
    }
    size = problem.size
    f_x = _sum_sparse((jx for jx, _ in term_jacobians.values()), size)
    f_v = _sum_sparse((jv for _, jv in term_jacobians.values()), size)
    inv_sqrt_mass = 1.0 / np.sqrt(problem.mass)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        stiffness = _mass_scaled(f_x, inv_sqrt_mass)
        damping = _mass_scaled(f_v, inv_sqrt_mass)
    stiffness_max = _check_representable(f_x, stiffness, "stiffness per unit mass (omega^2 = k/m)")
    damping_max = _check_representable(f_v, damping, "damping per unit mass (c/m)")

    modes: _Modes | None = None
    context: StepContext | None = None
    if size == 0:
        modes = _Modes.empty()
        context = StepContext(decoupled=True, complete=True)
    elif size <= dense_limit and bound == "lanczos":
        # measure time in units τ = 2^e (exact) so that ‖K̃‖τ² and ‖C̃‖τ are O(1): products
        # and the eigen-solvers can neither overflow nor underflow (k from 1e-300 to 1e300)
        tau = _time_unit(stiffness_max, damping_max)
        # (K̃·τ)·τ: τ² alone underflows for rates above ~1e154
        dense_k, dense_c = (stiffness.toarray() * tau) * tau, damping.toarray() * tau
        if _is_modal(dense_k, dense_c, modal_rtol):
            modes = _dense_modal_modes(dense_k, dense_c, zero_rtol).rescaled(tau)
            # one basis diagonalizes K̃ and C̃: G is block-diagonal, one 2×2 block per mode
            context = StepContext(decoupled=True, complete=True)
        elif size <= min(qep_limit, dense_limit):
            modes = _dense_quadratic_modes(dense_k, dense_c, zero_rtol).rescaled(tau)
            context = _dense_context(dense_k, dense_c, tau, modal_rtol, zero_rtol)
    if modes is None:
        certified = all(
            term.stiffness_is_semidefinite(xs, vs, scene.masses) for term in scene.force_terms
        )
        # the same exact time unit as the dense path, so that the larger of ‖K̃‖τ² and
        # ‖C̃‖τ is O(1); the other may be far from it (k = 1e-160 with c = 1: ‖K̃‖τ² ≈ 1e-160),
        # so each eigen-solve also scales its own operator to unit size (_extreme_eigenpair):
        # at 1e-160 the tridiagonal eigen-solve returned a top Ritz value 27 % low
        tau = _time_unit(stiffness_max, damping_max)
        # (stiffness and damping are this call's own copies: edited in place.) Explicit
        # zeros go (a flat cloth's out-of-plane entries: its z rows are then empty, exact
        # zero modes left out of the Lanczos, and 5/9 of its entries are not streamed)
        stiffness.eliminate_zeros()
        damping.eliminate_zeros()
        unit_k, unit_c = _times(stiffness, tau, tau), _times(damping, tau)
        unit_modes = _sparse_modes(unit_k, unit_c, bound, zero_rtol, semidefinite=certified)
        modes = unit_modes.rescaled(tau)
        # every term certifies −F_x and −F_v symmetric positive semidefinite: the step is a
        # proven lower bound over the enclosure of the virtual oscillators (_whole_system)
        passive = certified and all(
            term.damping_is_semidefinite(xs, vs, scene.masses) for term in scene.force_terms
        )
        enclosure = (
            _whole_system.enclosure_of(
                unit_k, unit_c, unit_modes.stiffness_max, unit_modes.damping_max
            ).scaled(1.0 / tau)
            if passive
            else None
        )
        context = StepContext(decoupled=False, complete=False, enclosure=enclosure)
    assert context is not None

    # physical mode shapes x = M^{-1/2} ψ
    shapes = modes.shapes * inv_sqrt_mass[:, None] if modes.shapes.size else modes.shapes
    return _finish(
        scene, modes, shapes, term_jacobians, f_x, f_v, method_params, reference_method, context
    )


# --------------------------------------------------------------------------------------------
# modes
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Modes:
    a_x: FloatArray
    a_v: FloatArray
    shapes: NDArray[Any]  # (n_free, m) mass-normalized coordinates, possibly complex
    modal: bool | None
    eigenvalues: NDArray[np.complex128]
    omega_max: float
    omega_max_bound: float | None
    complete: bool
    method: str
    #: upper values of λ_max(K̃) and λ_max(C̃) (sparse path; 0 where not computed)
    stiffness_max: float = 0.0
    damping_max: float = 0.0
    #: the mode (index into a_x) of each eigenvalue (dense quadratic path)
    eigenvalue_modes: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, np.intp))

    def rescaled(self, tau: float) -> _Modes:
        """The modes in seconds, from modes computed in time units of ``tau`` (a power of 2)."""
        return replace(
            self,
            a_x=(self.a_x / tau) / tau,  # τ² alone may underflow
            a_v=self.a_v / tau,
            eigenvalues=self.eigenvalues / tau,
            omega_max=self.omega_max / tau,
            omega_max_bound=None if self.omega_max_bound is None else self.omega_max_bound / tau,
            stiffness_max=(self.stiffness_max / tau) / tau,
            damping_max=self.damping_max / tau,
        )

    @classmethod
    def empty(cls) -> _Modes:
        return cls(
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, 0)),
            True,
            np.zeros(0, complex),
            0.0,
            None,
            True,
            "dense-modal",
        )


def _check_representable(raw: sp.csr_matrix, scaled: sp.csr_matrix, what: str) -> float:
    """Refuse mass-scaled rates beyond the float range instead of analyzing inf or 0;
    returns ``max |scaled|``.

    ``ω² = k/m`` (or ``c/m``) of 1e600 overflows and of 1e-600 underflows to 0,
    which would read as NaN modes or as "free" ones: a wrong regime. Individual
    entries negligible next to the largest may underflow harmlessly.
    """
    scaled_max = _abs_max(scaled)
    if not math.isfinite(scaled_max):
        raise InvalidParameterError(
            f"the scene's {what} overflows the float range: rescale its units "
            "(e.g. masses in other units) so that k/m stays below ~1e308"
        )
    if scaled_max < np.finfo(float).tiny and _abs_max(raw) > 0:
        raise InvalidParameterError(
            f"the scene's {what} underflows the float range (below ~2.2e-308): rescale "
            "its units so that k/m stays representable"
        )
    return scaled_max


def _abs_max(matrix: sp.csr_matrix) -> float:
    """``max |a_ij|`` over the stored entries (0 if none; inf or NaN if one is not finite)."""
    return _largest_magnitude(matrix.data)


def _largest_magnitude(values: NDArray[Any]) -> float:
    """``max |values|`` (0 if empty; inf or NaN if one is not finite). For floats from the
    largest and the smallest value, two reductions: no temporary ``|values|`` (64 MB of
    fresh memory per call at 10⁶ springs). Integers (whose −min and |min| can wrap) and
    booleans are taken as floats; complex values by their moduli."""
    if not values.size:
        return 0.0
    if values.dtype.kind == "f":
        return float(np.maximum(np.max(values), -np.min(values)))
    values = values if values.dtype.kind == "c" else values.astype(np.float64)
    return float(np.max(np.abs(values)))


def _time_unit(stiffness_max: float, damping_max: float) -> float:
    """A power of two ``τ`` with ``max|K̃|·τ² ≈ 1`` or ``max|C̃|·τ ≈ 1``, whichever rate is
    larger, from ``max|K̃|`` and ``max|C̃|``."""
    rate = max(math.sqrt(stiffness_max), damping_max)
    if rate == 0.0:
        return 1.0
    return math.ldexp(1.0, -math.frexp(rate)[1])


def _relative_norm(a: FloatArray, b: FloatArray, scale: float) -> float:
    return _norm((a - b).ravel()) / scale if scale > 0 else 0.0


def _snap(values: FloatArray, rtol: float) -> FloatArray:
    scale = float(np.max(np.abs(values))) if values.size else 0.0
    out = values.copy()
    out[np.abs(out) <= rtol * scale] = 0.0
    return out


def _is_modal(stiffness: FloatArray, damping: FloatArray, rtol: float) -> bool:
    # (norms that do not underflow: the slower of the two rates may be ~1e-150 in the unit τ)
    k_norm = _norm(stiffness.ravel())
    c_norm = _norm(damping.ravel())
    if (
        _relative_norm(stiffness, stiffness.T, k_norm) > rtol
        or _relative_norm(damping, damping.T, c_norm) > rtol
    ):
        return False
    if k_norm == 0 or c_norm == 0:
        return True
    commutator = stiffness @ damping - damping @ stiffness
    return (_norm(commutator.ravel()) / k_norm) / c_norm <= rtol


def _dense_context(
    stiffness: FloatArray, damping: FloatArray, tau: float, modal_rtol: float, zero_rtol: float
) -> StepContext:
    """The whole-system facts of a dense non-modal scene (``K̃τ²``, ``C̃τ`` given)."""
    symmetric = (
        _relative_norm(stiffness, stiffness.T, _norm(stiffness.ravel())) <= modal_rtol
        and _relative_norm(damping, damping.T, _norm(damping.ravel())) <= modal_rtol
    )
    eig_k = la.eigvalsh(0.5 * (stiffness + stiffness.T))
    eig_c = la.eigvalsh(0.5 * (damping + damping.T))
    scale_k = float(np.max(np.abs(eig_k)))
    scale_c = float(np.max(np.abs(eig_c)))
    # eigvalsh is accurate to ~n·eps·‖A‖ absolute: the upper values carry that margin, and
    # eigenvalues within zero_rtol of zero are rigid directions (round-off), not negative
    passive = bool(
        symmetric and eig_k[0] >= -zero_rtol * scale_k and eig_c[0] >= -zero_rtol * scale_c
    )
    margin = 1.0 + 1e-12 * stiffness.shape[0]
    dense = stiffness.shape[0] <= _whole_system.WHOLE_SYSTEM_LIMIT
    enclosure = (
        _whole_system.enclosure_of(
            0.5 * (stiffness + stiffness.T),
            0.5 * (damping + damping.T),
            max(float(eig_k[-1]), 0.0) * margin,
            max(float(eig_c[-1]), 0.0) * margin,
        ).scaled(1.0 / tau)
        if passive
        else None
    )
    return StepContext(
        decoupled=False,
        complete=True,
        enclosure=enclosure,
        a_x=-stiffness if dense else None,
        a_v=-damping if dense else None,
        tau=tau,
    )


def _omega_max(sym_k: FloatArray, zero_rtol: float) -> float:
    omega2_all = la.eigvalsh(sym_k)
    omega2_scale = float(np.max(np.abs(omega2_all))) if omega2_all.size else 0.0
    top = float(omega2_all[-1]) if omega2_all.size else 0.0
    return math.sqrt(top) if top > zero_rtol * omega2_scale else 0.0


def _dense_modal_modes(stiffness: FloatArray, damping: FloatArray, zero_rtol: float) -> _Modes:
    sym_k = 0.5 * (stiffness + stiffness.T)
    omega_max = _omega_max(sym_k, zero_rtol)
    shapes = _simultaneous_basis(sym_k, 0.5 * (damping + damping.T))
    omega2 = np.einsum("ij,ij->j", shapes, sym_k @ shapes)
    rates = np.einsum("ij,ij->j", shapes, damping @ shapes)
    omega2 = _snap(omega2, zero_rtol)
    rates = _snap(rates, zero_rtol)
    order = np.argsort(omega2, kind="stable")
    return _Modes(
        0.0 - omega2[order],
        0.0 - rates[order],
        shapes[:, order],
        True,
        np.zeros(0, complex),
        omega_max,
        None,
        True,
        "dense-modal",
    )


def _dense_quadratic_modes(stiffness: FloatArray, damping: FloatArray, zero_rtol: float) -> _Modes:
    """Modes of a non-modal scene from the quadratic eigenvalue problem.

    Rigid-body motions are in the null space of both ``K̃`` and ``C̃``; there the
    QEP has defective double roots at zero that LAPACK returns split by
    ``√eps·‖A‖`` -- large enough to read as ill-posed or over-damped. They are
    deflated first: the right singular vectors of ``[K̃/‖K̃‖; C̃/‖C̃‖]`` with
    singular values ``≤ zero_rtol`` span the common null space ``Z`` (free
    modes), and the QEP is solved on its orthogonal complement ``Q``. In the
    basis ``[Q, Z]`` both matrices are block lower-triangular, so the
    eigenvalues are exactly those of the ``Q`` block and the zeros of ``Z``.
    """
    omega_max = _omega_max(0.5 * (stiffness + stiffness.T), zero_rtol)
    size = stiffness.shape[0]
    k_norm = _norm(stiffness.ravel()) or 1.0
    c_norm = _norm(damping.ravel()) or 1.0
    _, sigma, vt = la.svd(np.vstack([stiffness / k_norm, damping / c_norm]))
    rank = int(np.count_nonzero(sigma > zero_rtol * sigma[0])) if sigma.size and sigma[0] > 0 else 0
    basis, null = vt[:rank].T, vt[rank:].T
    reduced_k = basis.T @ stiffness @ basis
    reduced_c = basis.T @ damping @ basis
    companion = np.block([[np.zeros((rank, rank)), np.eye(rank)], [-reduced_k, -reduced_c]])
    lam, vectors = la.eig(companion)
    lam_scale = float(np.max(np.abs(lam))) if lam.size else 0.0
    # simple zero roots (zero stiffness, non-zero damping) come back as ±eps·scale
    lam = np.where(np.abs(lam) <= zero_rtol * lam_scale, 0.0, lam)
    a_x, a_v, shapes, mode_of = _pair_eigenvalues(lam, basis @ vectors[:rank], lam_scale)
    a_x = np.where(np.abs(a_x) <= zero_rtol * lam_scale**2, 0.0, a_x)
    a_v = np.where(np.abs(a_v) <= zero_rtol * lam_scale, 0.0, a_v)
    free = size - rank
    a_x = np.concatenate([a_x, np.zeros(free)])
    a_v = np.concatenate([a_v, np.zeros(free)])
    shapes = np.concatenate([shapes, null.astype(complex)], axis=1)
    lam = np.concatenate([lam, np.zeros(2 * free, dtype=complex)])
    pairs = a_x.size - free
    mode_of = np.concatenate([mode_of, np.repeat(np.arange(pairs, pairs + free), 2)])
    order = np.argsort(-a_x, kind="stable")
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    sort_lam = np.lexsort((lam.imag, lam.real))
    return _Modes(
        a_x[order],
        a_v[order],
        shapes[:, order],
        False,
        lam[sort_lam],
        omega_max,
        None,
        True,
        "dense-qep",
        eigenvalue_modes=position[mode_of[sort_lam]],
    )


def _simultaneous_basis(stiffness: FloatArray, damping: FloatArray) -> FloatArray:
    """An orthonormal basis diagonalizing two commuting symmetric matrices.

    The eigenvectors of ``K̃`` diagonalize ``C̃`` unless ``K̃`` has repeated
    eigenvalues; then those of ``K̃ + α C̃`` for an irrational-looking ``α``
    (scaled to the norms) separate the degenerate subspaces.
    """
    _, basis = la.eigh(stiffness)
    c_norm = _norm(damping.ravel())
    if c_norm == 0:
        return basis
    projected = basis.T @ damping @ basis
    off = projected - np.diag(np.diag(projected))
    if _norm(off.ravel()) <= 1e-10 * c_norm:
        return basis
    k_norm = _norm(stiffness.ravel()) or 1.0
    alpha = 0.6180339887498949 * k_norm / c_norm
    _, basis = la.eigh(stiffness + alpha * damping)
    return basis


#: Quadratic eigenvalues closer than this (relative to the largest) are one cluster: LAPACK
#: splits a defective double root (a critically damped mode) by ~√eps, and returns a
#: repeated root of identical coordinates within a few ulps.
CLUSTER_RTOL: float = 1e-7
#: Two eigenvectors of one cluster are the two roots of one defective (critically damped)
#: mode when ``|cos| ≥ 1 − PARALLEL_TOL``: a defective split leaves them ~√eps apart,
#: while the eigenvectors of a repeated semisimple root are independent.
PARALLEL_TOL: float = 1e-6


def _pair_eigenvalues(
    lam: NDArray[np.complex128], vectors: NDArray[np.complex128], scale: float
) -> tuple[FloatArray, FloatArray, NDArray[Any], NDArray[np.intp]]:
    """Group quadratic eigenvalues into modes ``(a_x, a_v) = (−λ₁λ₂, λ₁ + λ₂)``.

    Returns ``a_x``, ``a_v``, the modes' shapes and, for each eigenvalue, the index of
    its mode. A complex-conjugate pair is one mode. Real roots are grouped into clusters
    of equal value (:data:`CLUSTER_RTOL`; a near-real pair, ``|Im λ|`` below it, counts
    as two real roots); within a cluster, two nearly parallel eigenvectors
    (:data:`PARALLEL_TOL`) are a defective double root, one critically damped mode
    ``(−λ̄², 2λ̄)``; the rest are paired across clusters by their invariant subspaces:
    the two clusters whose eigenvector spans are closest (largest principal cosine) give
    as many modes as they share directions (principal cosines ≥ 1/2). So the pairing
    never depends on which basis LAPACK returned for a repeated root, and identical
    coordinates get identical modes.
    """
    tol = CLUSTER_RTOL * scale
    count = lam.size
    mode_of = np.full(count, -1, dtype=np.intp)
    modes_x: list[float] = []
    modes_v: list[float] = []
    modes_shape: list[NDArray[Any]] = []

    def add_mode(members: tuple[int, ...], a_x: float, a_v: float, shape: NDArray[Any]) -> None:
        mode_of[list(members)] = len(modes_x)
        modes_x.append(a_x)
        modes_v.append(a_v)
        modes_shape.append(shape)

    is_complex = np.abs(lam.imag) > tol
    lower = set(np.flatnonzero(is_complex & (lam.imag < 0)).tolist())
    for i in np.flatnonzero(is_complex & (lam.imag > 0)):
        # LAPACK returns a real matrix's conjugate pairs side by side; else the nearest
        j = i + 1 if i + 1 in lower and lam[i + 1] == np.conj(lam[i]) else min(
            lower, key=lambda c: abs(lam[c] - np.conj(lam[i]))
        )
        lower.discard(j)
        add_mode((int(i), int(j)), -(abs(lam[i]) ** 2), 2.0 * lam[i].real, vectors[:, i])

    real_idx = np.flatnonzero(~is_complex)
    values = lam[real_idx].real
    vec = vectors[:, real_idx]
    norms = np.linalg.norm(vec, axis=0)
    vec = vec / np.where(norms > 0, norms, 1.0)
    order = np.argsort(values, kind="stable")
    breaks = np.flatnonzero(np.diff(values[order]) > tol) + 1
    clusters = np.split(order, breaks) if order.size else []

    # defective double roots inside a cluster: nearly parallel eigenvectors
    remaining: list[NDArray[np.intp]] = []
    for members in clusters:
        left = list(members)
        if len(left) >= 2:
            cos = np.abs(vec[:, left].conj().T @ vec[:, left])
            np.fill_diagonal(cos, 0.0)
            while len(left) >= 2:
                a, b = np.unravel_index(int(np.argmax(cos)), cos.shape)
                if cos[a, b] < 1.0 - PARALLEL_TOL:
                    break
                ia, ib = left[a], left[b]
                mean = _critical_root(0.5 * (values[ia] + values[ib]))
                add_mode((int(real_idx[ia]), int(real_idx[ib])), -(mean * mean), 2.0 * mean,
                         vec[:, ia])
                keep = [t for t in range(len(left)) if t not in (a, b)]
                left = [left[t] for t in keep]
                cos = cos[np.ix_(keep, keep)]
        if left:
            remaining.append(np.asarray(left, dtype=np.intp))

    # semisimple roots: pair clusters by their invariant subspaces (principal angles)
    bases = [_orthonormal(vec[:, c]) for c in remaining]
    while sum(c.size for c in remaining) >= 2:
        alive = [t for t, c in enumerate(remaining) if c.size]
        if len(alive) == 1:  # one cluster left (never seen): its roots pair among themselves
            (t,) = alive
            c = remaining[t]
            for a, b in zip(c[0::2], c[1::2], strict=False):
                add_mode((int(real_idx[a]), int(real_idx[b])), -values[a] * values[b],
                         values[a] + values[b], vec[:, a])
            remaining[t] = c[:0]
            continue
        # cluster similarity for choosing partners: the largest |cos| between their basis
        # vectors (for single roots, the eigenvectors' |cos|); one Gram matrix per round
        columns = np.concatenate([bases[t] for t in alive], axis=1)
        starts = np.cumsum([0] + [bases[t].shape[1] for t in alive[:-1]])
        gram = np.abs(columns.conj().T @ columns)
        similarity = np.maximum.reduceat(np.maximum.reduceat(gram, starts, axis=0), starts, axis=1)
        np.fill_diagonal(similarity, -1.0)
        best = np.argmax(similarity, axis=1)
        taken: set[int] = set()
        pairs = [(p, int(best[p])) for p in range(len(alive)) if best[best[p]] == p and p < best[p]]
        if not pairs:  # ties can hide every mutual best: take the global best
            p, q = np.unravel_index(int(np.argmax(similarity)), similarity.shape)
            pairs = [(int(p), int(q))]
        for p, q in pairs:
            if p in taken or q in taken:
                continue
            taken.update((p, q))
            a, b = alive[p], alive[q]
            u, sigma, wh = np.linalg.svd(bases[a].conj().T @ bases[b])
            shared = max(1, int(np.count_nonzero(sigma >= 0.5)))
            shared = min(shared, remaining[a].size, remaining[b].size)
            value_a = float(np.mean(values[remaining[a]]))
            value_b = float(np.mean(values[remaining[b]]))
            directions = bases[a] @ u[:, :shared]
            for t in range(shared):
                add_mode(
                    (int(real_idx[remaining[a][t]]), int(real_idx[remaining[b][t]])),
                    -value_a * value_b,
                    value_a + value_b,
                    directions[:, t],
                )
            remaining[a], remaining[b] = remaining[a][shared:], remaining[b][shared:]
            bases[a] = bases[a] @ u[:, shared:]
            bases[b] = bases[b] @ wh.conj().T[:, shared:]

    shapes = (
        np.column_stack(modes_shape).astype(complex)
        if modes_shape
        else np.zeros((vectors.shape[0], 0), dtype=complex)
    )
    return np.asarray(modes_x, dtype=float), np.asarray(modes_v, dtype=float), shapes, mode_of


def _critical_root(value: float) -> float:
    """``value`` rounded to 26 significant bits, so that ``value²`` is exact: the mode
    ``(−λ̄², 2λ̄)`` of a defective double root then has a discriminant of exactly zero
    (critically damped). The root is known to ~√eps only, far coarser than 2⁻²⁶."""
    if value == 0.0 or not math.isfinite(value):
        return value
    mantissa, exponent = math.frexp(value)
    return math.ldexp(round(mantissa * 2.0**26) / 2.0**26, exponent)


def _orthonormal(columns: NDArray[Any]) -> NDArray[Any]:
    """An orthonormal basis of the span of ``columns`` (as many columns as given)."""
    q, _ = np.linalg.qr(columns)
    return q


def _gershgorin(matrix: sp.csr_matrix) -> float:
    """Gershgorin upper bound of a symmetric matrix's largest eigenvalue.

    ``max_i (a_ii + Σ_{j≠i} |a_ij|)``.
    """
    if matrix.shape[0] == 0:
        return 0.0
    diagonal = matrix.diagonal()
    row_abs = np.asarray(abs(matrix).sum(axis=1)).ravel()
    return float(np.max(diagonal + (row_abs - np.abs(diagonal))))


@contextmanager
def _single_blas_thread() -> Iterator[None]:
    """Run the Lanczos with one BLAS thread (through threadpoolctl, when installed).

    Its vector work (the recurrence's BLAS-1 updates; ARPACK's skinny
    ``n × ncv`` re-orthogonalization products, in the fallback) is
    memory-bound, so extra threads gain nothing, and on a loaded machine
    OpenBLAS's spinning threads made ARPACK 4-5× slower than the sparse mat-vec
    (measured on a 150 × 150 cloth: 27 of 30 s inside ``dsaupd``).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it, BLAS keeps its default threads
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _extreme_eigenpair(
    matrix: sp.csr_matrix, *, largest: bool, top: float | None = None
) -> tuple[float, FloatArray, float, bool]:
    """Largest (or smallest) eigenvalue of a sparse symmetric matrix, its eigenvector,
    the residual norm (Lanczos) and whether that residual certifies it.

    Returns ``(θ, ψ, ‖Aψ − θψ‖, certified)`` with ``‖ψ‖ = 1`` and θ the Rayleigh
    quotient of ψ: some eigenvalue of ``A`` lies in ``[θ − ‖r‖, θ + ‖r‖]`` (for
    symmetric ``A``; Parlett [4]_, Thm 4.5.1), and θ is a lower bound of the largest.
    The largest is resolved to a residual ``‖r‖ ≤ LANCZOS_RTOL · θ``. The smallest is
    the largest of ``λ_top I − A`` (no shift-invert factorization, which would not
    scale to 10⁶ springs), resolved to ``LANCZOS_LOW_RTOL · λ_top``: the
    bottom of a large network's spectrum is a dense cluster near zero, and
    resolving it further costs minutes for no change in any verdict. ``top``
    (for the smallest) is the largest eigenvalue or an upper value of it, if
    already known; else it is computed first.

    The eigenpair comes from :func:`_lanczos_top` (the plain recurrence); should it not
    reach the tolerance (it always has on the spring networks and cloths tried), ARPACK's
    implicitly restarted Lanczos
    (:func:`scipy.sparse.linalg.eigsh`) continues from its best vector, and its
    explicit residual is held to the same tolerance. Should neither certify the pair,
    ``certified`` is False and the residual returned is ``G − θ`` for the Gershgorin
    bound ``G ≥ λ_max`` (:func:`_gershgorin`, of ``λ_top I − A`` for the smallest):
    θ is a Rayleigh quotient, so ``[θ, θ + ‖r‖]`` still holds the extreme eigenvalue,
    now guaranteed rather than certified by a residual.

    Notes
    -----
    Both solvers run on ``2^e A``, scaled exactly (a power of two) to a Gershgorin
    radius ``max_i Σ_j |a_ij|`` in ``[1/2, 1)`` (:func:`_unit_exponent`; ``A`` itself
    when that radius is within ``2^±_SAFE_EXPONENT`` of one), and θ and ``‖r‖`` are
    scaled back: in floating point the scaling commutes with every
    operation (the same digits) except where a value leaves the normal range, which
    at the scene's own scale it did -- at ``‖A‖ ≈ 1e-160`` the tridiagonal
    eigen-solve (:func:`scipy.linalg.eigh_tridiagonal`, ``select="i"``) returned a
    top Ritz value 30 % low, and squared norms underflow below ``‖r‖ ≈ 1e-154``.
    """
    size = matrix.shape[0]
    if size <= 3:
        w, vecs = la.eigh(matrix.toarray())
        i = -1 if largest else 0
        return float(w[i]), vecs[:, i], 0.0, True
    active = _coupled_coordinates(matrix)
    if active is not None:
        # coordinates with an empty row (and column) are exact zero eigenvalues, e.g. the
        # out-of-plane motion of a flat cloth at rest: a third of its coordinates
        value, sub_vector, residual, certified = _extreme_eigenpair(
            _principal_submatrix(matrix, active),
            largest=largest,
            top=top,
        )
        vector = np.zeros(size)
        if (value < 0.0) if largest else (value > 0.0):
            # the empty rows' zero is the extreme eigenvalue, exactly -- unless the block's
            # own interval [value ∓ residual] reaches past zero (uncertified): keep that reach
            reach = value + residual if largest else residual - value
            value, residual = 0.0, (0.0 if certified else max(reach, 0.0))
            vector[np.flatnonzero(np.isin(np.arange(size), active, invert=True))[0]] = 1.0
        else:
            vector[active] = sub_vector
        return value, vector, residual, certified
    exponent = _unit_exponent(matrix)
    if abs(exponent) <= _SAFE_EXPONENT:
        exponent = 0  # of unit order already: the exact scaling would change no digit
    if exponent:
        matrix = _ldexp_entries(matrix, exponent)
        if top is not None:
            top = math.ldexp(top, exponent)
    start = np.random.default_rng(12345).standard_normal(size)
    if largest:
        operator, shift, tol = matrix, 0.0, LANCZOS_RTOL
    else:
        if top is None:
            top, _, _, _ = _extreme_eigenpair(matrix, largest=True)
        # (when the top is exactly zero, a shift of the matrix's own scale: A is not
        # necessarily scaled to unit size, _SAFE_EXPONENT, and an absolute 1 would round
        # a small block's spectrum away in σI − A)
        shift = abs(top) * (1.0 + 1e-3) or _abs_row_sum_max(matrix) or 1.0
        operator = sp.csr_matrix(shift * sp.identity(size, format="csr") - matrix)
        tol = LANCZOS_LOW_RTOL
    permutation = _bandwidth_reducing_order(operator)
    if permutation is not None:
        operator = _symmetric_permutation(operator, permutation)
        start = start[permutation]
    # (callers hold _single_blas_thread)
    theta, vector, residual, certified = _lanczos_top(operator, start, tol)
    if not certified:  # not seen on any scene at a representable scale; ARPACK from the best vector
        theta, vector, residual = _arpack_top(operator, vector, tol, largest=largest)
        # the same test as _lanczos_top's, with the Gershgorin radius for ‖T‖ (≥ it)
        floor = ZERO_RTOL * _abs_row_sum_max(operator)
        certified = residual <= tol * max(abs(theta), floor)
    if not certified:
        # θ ≤ λ_max(operator) ≤ G: the interval [θ, G] holds it whatever the residual
        gershgorin = _gershgorin(operator)
        residual = math.nextafter(max(gershgorin - theta, 0.0), math.inf)
    if permutation is not None:
        unpermuted = np.empty_like(vector)
        unpermuted[permutation] = vector
        vector = unpermuted
    value = theta if largest else float(shift - theta)
    return math.ldexp(value, -exponent), vector, math.ldexp(residual, -exponent), certified


def _abs_row_sum_max(matrix: sp.csr_matrix) -> float:
    """``max_i Σ_j |a_ij|`` (≥ ‖A‖₂, and ≥ every Gershgorin disc's reach)."""
    if matrix.nnz == 0:
        return 0.0
    absolute = sp.csr_matrix((np.abs(matrix.data), matrix.indices, matrix.indptr), matrix.shape)
    return float(np.max(absolute.sum(axis=1)))


def _unit_exponent(matrix: sp.csr_matrix) -> int:
    """The ``e`` for which ``2^e A`` has ``max_i Σ_j |a_ij|`` in ``[1/2, 1)`` (0 for ``A = 0``).

    Computed without leaving the float range: the largest entry's binary exponent
    first (:func:`math.frexp`), which brings the entries to at most 1 and the row
    sums to at most the row length, then the exponent of those row sums.
    """
    exponent = _entry_exponent(matrix)
    if abs(exponent) <= _SAFE_EXPONENT:  # the row sums cannot overflow: no scaled copy
        exponent = 0
    radius = _abs_row_sum_max(_ldexp_entries(matrix, exponent))
    return exponent - math.frexp(radius)[1] if radius > 0.0 else 0


#: Entries whose largest magnitude is within ``2^±_SAFE_EXPONENT`` of one need no exact
#: rescaling before sums of squares or products: those stay far inside the float range
#: (``2^±512``, summed over fewer than ``2^31`` terms), and what underflows is negligible
#: next to the largest either way -- so the scaled copy (a pass and a matrix-sized
#: allocation) is only made for the extreme scales it exists for (``‖K̃‖τ² ≈ 1e-160``).
_SAFE_EXPONENT: int = 256


def _ldexp_entries(matrix: sp.csr_matrix, exponent: int) -> sp.csr_matrix:
    """``2^exponent · A`` (a copy, or ``A`` itself for 0), exact but for entries that
    become subnormal."""
    if exponent == 0:
        return matrix
    with np.errstate(under="ignore"):  # entries 2^-1022 below the largest: negligible
        data = np.ldexp(matrix.data, exponent)
    return sp.csr_matrix((data, matrix.indices, matrix.indptr), shape=matrix.shape)


def _norm(vector: FloatArray) -> float:
    """The 2-norm of a finite vector, without the underflow (or overflow) of its squares.

    :func:`numpy.linalg.norm` sums the squares as they are: a residual with entries
    ≈ 1e-160 reads 0. Here the vector is scaled by a power of two (exact) to a largest
    entry in ``[1/2, 1)`` first.
    """
    exponent = _unit_scale_exponent(vector)
    if exponent == 0:  # already at unit scale, or zero, empty or non-finite
        return float(np.linalg.norm(vector))
    with np.errstate(under="ignore"):  # entries 2^-1022 below the largest: negligible
        unit = np.ldexp(vector, exponent)
    try:
        return math.ldexp(float(np.linalg.norm(unit)), -exponent)
    except OverflowError:  # the norm itself is beyond the float range
        return math.inf


def _unit_scale_exponent(values: FloatArray) -> int:
    """The ``e`` for which ``2^e max|values|`` lies in ``[1/2, 1)`` (0 if none is finite > 0)."""
    largest = _largest_magnitude(values)
    if not (largest > 0.0 and math.isfinite(largest)):
        return 0
    return -math.frexp(largest)[1]


def _coupled_coordinates(matrix: sp.csr_matrix) -> NDArray[np.intp] | None:
    """The rows of a structurally symmetric matrix holding entries, if some are empty
    (and there is at least one that is not), else None."""
    counts = np.diff(matrix.indptr)
    active = np.flatnonzero(counts)
    if active.size in (0, matrix.shape[0]):
        return None
    return active


def _principal_submatrix(matrix: sp.csr_matrix, active: NDArray[np.intp]) -> sp.csr_matrix:
    """``A[active][:, active]`` when every other row and column is empty: a relabelling of
    the column indices, O(nnz), in place of two fancy-indexing passes."""
    relabel = np.full(matrix.shape[0], -1, dtype=matrix.indices.dtype)
    relabel[active] = np.arange(active.size, dtype=matrix.indices.dtype)
    indices = relabel[matrix.indices]
    if indices.size and int(indices.min()) < 0:  # an entry in an empty row's column
        return sp.csr_matrix(matrix[active][:, active])
    indptr = np.concatenate([matrix.indptr[:1], matrix.indptr[active + 1]])
    return sp.csr_matrix((matrix.data, indices, indptr), shape=(active.size, active.size))


#: Lanczos steps between two convergence tests of :func:`_lanczos_top` (each test is a
#: tridiagonal eigen-solve, O(steps)): at most this many mat-vecs beyond convergence.
_LANCZOS_TEST_EVERY = 8
#: The first pass of :func:`_lanczos_top` stops at this fraction of the tolerance, so that
#: the explicit residual of the assembled vector (a little above the recurrence's estimate:
#: rounding, truncation of the second pass) still meets it.
_LANCZOS_MARGIN = 0.7


def _lanczos_top(
    matrix: sp.csr_matrix, start: FloatArray, tol: float, *, max_restarts: int = 2
) -> tuple[float, FloatArray, float, bool]:
    """Largest eigenpair of a symmetric matrix by the plain Lanczos recurrence.

    Returns ``(θ, ψ, ‖Aψ − θψ‖, converged)``: ψ of unit norm, θ its Rayleigh
    quotient, the residual from an explicit mat-vec, and whether
    ``‖r‖ ≤ tol · max(|θ|, ZERO_RTOL · ‖T‖)`` -- relative to θ, except for a top
    eigenvalue that is zero to ``ZERO_RTOL`` of the spectrum's scale (and reads as
    exactly zero), which no relative residual could resolve.

    Notes
    -----
    The three-term recurrence ``β_{j+1} q_{j+1} = A q_j − α_j q_j − β_j q_{j−1}``
    builds the tridiagonal ``T_k``; its top eigenpair ``(θ, z)`` is the Ritz pair,
    whose residual is ``|β_{k+1} z_k|`` [3]_. No re-orthogonalization is done: in
    floating point the basis loses orthogonality only as a Ritz vector converges,
    and the Ritz value stays accurate (Paige [6]_) -- the run stops at the first
    convergence. The Ritz vector ``ψ = Σ z_j q_j`` is assembled from the basis
    vectors ``q_j``, which the recurrence stores while they fit
    ``LANCZOS_BASIS_BYTES`` (a random network's 80 steps at 10⁶ springs); for a
    longer run (a large cloth's ≈ 1000 steps) the rest of ψ comes from a second pass
    that replays the recurrence from the last two stored vectors with the stored
    ``α_j, β_j`` (the same floating-point operations, so the same ``q_j``), up to
    the last ``q_j`` whose coefficients still matter. The explicit residual of ψ
    then decides; should it miss the tolerance, the recurrence restarts from ψ.
    Each step's vector work is the operator's (``lanczos_product``,
    ``orthogonalize``, ``normalize``; ``replay_product`` in the second pass): BLAS-1
    calls around scipy's product (:class:`_RowSplit`), or, for the upper-triangle
    product (:class:`~dampstab.particles._symmetric.SymmetricSplit`), fused into its
    row loop -- 1.5× the whole run on a 10⁶-spring cloth, 1.3× on a random network.

    Why not ARPACK (:func:`scipy.sparse.linalg.eigsh`): its implicit restarts keep
    a basis of ``ncv`` vectors and re-orthogonalize against it, which on a 10⁶-spring
    cloth costs 5× the mat-vec per step (the basis is streamed from memory twice) and,
    with the small ``ncv`` that keeps that affordable, 2.5× the steps when the top of
    the spectrum is clustered: 2461 mat-vecs and 312 s inside ARPACK, against two passes
    of ≈ 1000 mat-vecs and ≈ 20 s here.
    """
    size = matrix.shape[0]
    steps_cap = max(2000, 20 * math.isqrt(size))
    vector = np.array(start, dtype=float)
    theta = residual = math.nan
    matrix = _lanczos_operator(matrix)
    for _ in range(max_restarts + 1):
        vector /= _norm(vector)
        # untouched rows are never committed: only the steps taken cost memory
        basis = _lazy_rows(min(steps_cap, LANCZOS_BASIS_BYTES // (8 * size)), size)
        alphas, betas, ritz, z, floor, stored = _lanczos_first_pass(
            matrix, vector, tol, steps_cap, basis
        )
        residual_tol = tol * max(abs(ritz), floor)
        used = _ritz_terms(alphas, betas, z, residual_tol)
        vector = _lanczos_ritz_vector(matrix, basis[:stored], vector, alphas, betas, z[:used])
        del basis
        vector /= _norm(vector)
        image = matrix @ vector
        theta = float(vector @ image)
        residual = _norm(image - theta * vector)
        if residual <= tol * max(abs(theta), floor):
            return theta, vector, residual, True
    return theta, vector, residual, False


def _lazy_rows(rows: int, size: int) -> FloatArray:
    """An uninitialized ``(rows, size)`` float64 array (zeros, in fact) whose pages are
    faulted in as it is written (Linux, macOS; Windows commits the whole buffer, as
    ``np.empty`` does), in base pages rather than transparent huge pages.

    For the Lanczos basis, written once and read once, both in order. numpy asks Linux
    for transparent huge pages on every array of 4 MiB or more (``MADV_HUGEPAGE``),
    and with the common ``defrag=madvise`` setting the first write to each 2 MiB page
    may stall on memory compaction: writing the basis of a 10⁶-spring network (80 rows
    of 4 MB) cost 10 ms a row that way here, a mat-vec and a half, against ≈ 2 ms in
    base pages, and the whole analysis 4.6 s against 3.8 s (medians of six interleaved
    pairs). A trade: when a huge page is free without compaction its first write is
    cheaper (≈ 1 ms a row here), but the stalls dominated, and a sequential stream has
    no TLB misses for huge pages to save (the mat-vec's scattered gathers do, and keep
    numpy's). The buffer is a private anonymous ``mmap`` (``MAP_PRIVATE`` where the
    platform has it; Python's default is a shared mapping), advised ``MADV_NOHUGEPAGE``
    where that exists, in case THP is ``always`` -- advice only: a kernel without THP
    refuses it (``EINVAL``), and the buffer is used as it is. It is unmapped when the
    array is freed. An allocation the system refuses raises :class:`MemoryError`, as
    ``np.empty`` would.
    """
    if rows * size == 0:
        return np.empty((rows, size))
    nbytes = rows * size * 8
    try:
        if hasattr(mmap, "MAP_PRIVATE"):  # pragma: no branch - POSIX
            buffer = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE)
        else:  # pragma: no cover - Windows: no flags argument
            buffer = mmap.mmap(-1, nbytes)
    except OSError as exc:
        raise MemoryError(f"cannot allocate {nbytes} bytes for the Lanczos basis: {exc}") from exc
    if hasattr(mmap, "MADV_NOHUGEPAGE"):  # pragma: no branch - Linux
        with suppress(OSError):
            buffer.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(buffer, dtype=np.float64).reshape(rows, size)


def _lanczos_first_pass(
    matrix: _RowSplit | SymmetricSplit,
    start: FloatArray,
    tol: float,
    steps_cap: int,
    basis: FloatArray,
) -> tuple[FloatArray, FloatArray, float, FloatArray, float, int]:
    """The recurrence from the unit vector ``start`` until the top Ritz pair's residual
    estimate ``|β_{k+1} z_k|`` is below ``_LANCZOS_MARGIN · tol · max(|θ|, floor)`` (or
    an invariant subspace is found, or ``steps_cap`` steps): ``(α, β, θ, z, floor,
    stored)``, ``β[j]`` coupling steps ``j`` and ``j + 1``, ``floor = ZERO_RTOL · ‖T‖_∞``,
    and ``q_j`` written to ``basis[j]`` for the first ``stored = min(k, len(basis))``.
    The vector work is the operator's (``lanczos_product``, ``orthogonalize``,
    ``normalize``), which its ``replay_product`` repeats bit for bit."""
    alphas = np.empty(steps_cap)
    betas = np.empty(steps_cap)
    previous = np.zeros_like(start)
    current = start.copy()
    rows = basis.shape[0]
    if rows:
        basis[0] = current
    beta = 0.0
    norm_t = 0.0  # ‖T‖_∞, the scale of an exact breakdown β ≈ 0
    theta, z = math.nan, np.ones(1)
    for step in range(steps_cap):
        work, alpha = matrix.lanczos_product(current, previous, beta)
        work, beta_next = matrix.orthogonalize(work, current, alpha)
        alphas[step], betas[step] = alpha, beta_next
        norm_t = max(norm_t, abs(alpha) + beta + beta_next)
        count = step + 1
        breakdown = beta_next <= 1e-14 * norm_t  # an invariant subspace: the Ritz values are exact
        if breakdown or count % _LANCZOS_TEST_EVERY == 0 or count == steps_cap:
            if count == 1:
                values, vectors = np.array([alpha]), np.ones((1, 1))
            else:
                values, vectors = la.eigh_tridiagonal(
                    alphas[:count], betas[: count - 1], select="i", select_range=(step, step)
                )
            theta, z = float(values[0]), vectors[:, 0]
            allowed = _LANCZOS_MARGIN * tol * max(abs(theta), ZERO_RTOL * norm_t)
            if breakdown or abs(beta_next * z[-1]) <= allowed:
                floor = ZERO_RTOL * norm_t
                return alphas[:count], betas[:count], theta, z, floor, min(count, rows)
        work = matrix.normalize(work, 1.0 / beta_next, basis[count] if count < rows else None)
        previous, current, beta = current, work, beta_next
    return alphas, betas, theta, z, ZERO_RTOL * norm_t, min(steps_cap, rows)


def _ritz_terms(alphas: FloatArray, betas: FloatArray, z: FloatArray, residual_tol: float) -> int:
    """How many leading terms of ``ψ = Σ_j z_j q_j`` matter.

    The coefficients of a converged top Ritz vector are concentrated in the first
    steps (the later ``q_j`` are nearly orthogonal to it); the sum stops once the
    remaining ones hold less than ``0.1 · residual_tol / ‖T‖`` of the norm, which moves
    the residual by at most about a tenth of the tolerance.
    """
    count = z.size
    scale = float(np.max(np.abs(alphas[:count]))) + 2.0 * float(np.max(betas[:count]))
    tail = np.sqrt(np.cumsum((z * z)[::-1])[::-1])  # tail[j] = ‖z[j:]‖
    negligible = np.flatnonzero(tail <= 0.1 * residual_tol / max(scale, 1e-300))
    return int(negligible[0]) if negligible.size else count


def _lanczos_ritz_vector(
    matrix: _RowSplit | SymmetricSplit,
    basis: FloatArray,
    start: FloatArray,
    alphas: FloatArray,
    betas: FloatArray,
    z: FloatArray,
) -> FloatArray:
    """``Σ_j z_j q_j`` over ``j < len(z)``: the stored ``q_j`` from ``basis`` (its rows are
    the first ``q_j``), the others by replaying the recurrence with the stored
    coefficients -- from the last two stored vectors, or from ``q_0 = start``."""
    count, head = z.size, min(basis.shape[0], z.size)
    vector = z[:head] @ basis[:head] if head else z[0] * start
    if head == count:
        return vector
    if head:  # resume at step head − 1: q_{head−1} and q_{head−2} are stored
        first, current = head - 1, basis[head - 1]
        previous = basis[head - 2] if head >= 2 else np.zeros_like(start)
    else:
        first, current, previous = 0, start, np.zeros_like(start)
    vector = np.ascontiguousarray(vector)
    for step in range(first, count - 1):
        beta = betas[step - 1] if step else 0.0
        work = matrix.replay_product(
            current, previous, beta, alphas[step], 1.0 / betas[step], z[step + 1], vector
        )
        previous, current = current, work
    return vector


def _split_pieces(nnz: int) -> int:
    """Row blocks for a mat-vec with ``nnz`` entries: one per thread of
    :func:`dampstab.get_num_threads`, each of at least ``PARALLEL_MIN_ENTRIES`` entries,
    and a single block below ``2 · PARALLEL_MIN_ENTRIES``."""
    from dampstab._kernels import get_num_threads

    # (the thread setting is consulted only when a split is possible, as by the kernels)
    if nnz < 2 * PARALLEL_MIN_ENTRIES:
        return 1
    return max(1, min(get_num_threads(), nnz // PARALLEL_MIN_ENTRIES))


def _lanczos_operator(matrix: sp.csr_matrix) -> _RowSplit | SymmetricSplit:
    """The mat-vec of :func:`_lanczos_top` for the symmetric ``matrix``.

    From the diagonal and upper triangle alone (:class:`SymmetricSplit`, numba) for a
    banded matrix of ``2 · PARALLEL_MIN_ENTRIES`` entries or more -- half the bytes
    streamed per mat-vec, 1.6-1.7× the split scipy product at 10⁶ springs (random network
    7.9 → 4.9 ms, cloth 4.4 → 2.6 ms) --, else scipy's CSR product split by rows
    (:class:`_RowSplit`). Both give the same bits whatever the number of threads (the two
    differ from each other by rounding), and one object serves the whole recurrence, so
    every mat-vec of a run (the first pass, the replay, the explicit residual) is the same
    sequence of operations.
    """
    if _symmetric.wanted(matrix, 2 * PARALLEL_MIN_ENTRIES):
        split = SymmetricSplit.build(matrix, _split_pieces(matrix.nnz))
        if split is not None:
            return split
    return _RowSplit(matrix)


class _RowSplit:
    """A CSR matrix whose mat-vec is split by rows over threads.

    scipy's sparse mat-vec releases the GIL, and a large one is memory-bound: on two
    cores two row blocks take 0.6× the time of one (a 10⁶-spring network's 8·10⁶
    entries: 12.6 → 7.7 ms), while a small one, cache-resident, is faster serial. The
    blocks are views of the matrix (no copy), cut at equal numbers of entries, at least
    ``PARALLEL_MIN_ENTRIES`` each, one per thread of :func:`dampstab.get_num_threads`;
    each writes its own rows of the product, so the result is the serial one, bit for bit.
    """

    def __init__(self, matrix: sp.csr_matrix) -> None:
        self.shape = matrix.shape
        self._matrix = matrix
        rows, nnz = matrix.shape[0], matrix.nnz
        pieces = _split_pieces(nnz)
        cuts = np.searchsorted(matrix.indptr, nnz * np.arange(1, pieces) // pieces)
        bounds = np.unique(np.concatenate([[0], cuts, [rows]]))
        self._blocks: list[tuple[int, int, sp.csr_matrix]] = []
        for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
            first, last = int(matrix.indptr[lo]), int(matrix.indptr[hi])
            block = sp.csr_matrix(
                (
                    matrix.data[first:last],
                    matrix.indices[first:last],
                    matrix.indptr[lo : hi + 1] - first,
                ),
                shape=(hi - lo, matrix.shape[1]),
                copy=False,
            )
            self._blocks.append((lo, hi, block))

    def __matmul__(self, vector: FloatArray) -> FloatArray:
        if len(self._blocks) <= 1:
            return self._matrix @ vector
        from dampstab._kernels import _run_pieces

        out = np.empty(self.shape[0])

        def piece(lo: int, hi: int, block: sp.csr_matrix) -> None:
            out[lo:hi] = block @ vector

        _run_pieces(piece, self._blocks)
        return out

    # the Lanczos recurrence's vector work (SymmetricSplit has the same methods, fused)
    def lanczos_product(
        self, current: FloatArray, previous: FloatArray, beta: float
    ) -> tuple[FloatArray, float]:
        """``(u, α)``: ``u = A q − β p`` and ``α = qᵀu`` (BLAS)."""
        from scipy.linalg.blas import daxpy, ddot

        work = self @ current
        if beta:  # (β = 0 only at the first step: a zero β' later ends the run as a breakdown)
            work = daxpy(previous, work, a=-beta)
        return work, float(ddot(current, work))

    @staticmethod
    def orthogonalize(u: FloatArray, current: FloatArray, alpha: float) -> tuple[FloatArray, float]:
        """``(w, ‖w‖)`` with ``w = u − α q`` (BLAS, in place)."""
        from scipy.linalg.blas import daxpy, dnrm2

        work = daxpy(current, u, a=-alpha)
        return work, float(dnrm2(work))

    @staticmethod
    def normalize(w: FloatArray, inverse_beta: float, row: FloatArray | None) -> FloatArray:
        """``w · (1/β)`` in place, and copied into ``row`` when given."""
        w *= inverse_beta
        if row is not None:
            row[:] = w
        return w

    def replay_product(
        self,
        current: FloatArray,
        previous: FloatArray,
        beta: float,
        alpha: float,
        inverse_beta: float,
        z: float,
        psi: FloatArray,
    ) -> FloatArray:
        """The next Lanczos vector from the stored ``α``, ``β`` (as the first pass forms it,
        bit for bit), and ``ψ += z w`` in place."""
        from scipy.linalg.blas import daxpy

        work = self @ current
        if beta:
            work = daxpy(previous, work, a=-beta)
        work = daxpy(current, work, a=-alpha)
        work *= inverse_beta
        accumulated = daxpy(work, psi, a=z)  # (in place for a contiguous float64 ψ)
        if accumulated is not psi:  # pragma: no cover - scipy copies only other layouts
            psi[:] = accumulated
        return work


def _arpack_top(
    matrix: sp.csr_matrix, start: FloatArray, tol: float, *, largest: bool
) -> tuple[float, FloatArray, float]:
    """ARPACK's largest eigenpair from ``start``, with the explicit residual.

    Should ARPACK return no vector at all (no convergence, or an error), the pair is
    ``start``'s Rayleigh quotient: still a lower bound of the largest eigenvalue, with
    its residual, which the caller checks against its tolerance like any other.
    """
    size = matrix.shape[0]
    vector = start
    try:
        _, vecs = spla.eigsh(
            matrix,
            k=1,
            which="LA",
            v0=start,
            tol=tol,
            ncv=min(size - 1, 20 if largest else 64),
            maxiter=max(1000, size),
        )
        vector = vecs[:, 0]
    except spla.ArpackNoConvergence as exc:
        if exc.eigenvectors.size:
            vector = exc.eigenvectors[:, 0]
    except spla.ArpackError:
        pass
    vector = np.real(vector) / _norm(np.real(vector))
    image = matrix @ vector
    theta = float(vector @ image)
    return theta, vector, _norm(image - theta * vector)


def _bandwidth_reducing_order(matrix: sp.csr_matrix) -> NDArray[np.intp] | None:
    """A reverse Cuthill-McKee order of a large, scattered matrix, else None.

    Lanczos's cost is its mat-vecs, which gather ``x[j]`` over each row's
    columns: with a random particle numbering (a k-d tree network) every
    gather misses the cache. Reordering by RCM [5]_ (O(nnz)) makes the gathers
    local: 10.2 s → 8.8 s for the whole analysis of a 10⁶-spring random network.
    Matrices that are already banded (grids, chains: a mean ``|i − j|`` below
    1 % of the size or 1024 entries, i.e. 8 KiB of ``x``) are left alone. The mean
    is taken over the entries of every ``⌈size/4096⌉``-th row (:func:`_mean_distance`):
    a pass over all the entries cost as much as the reordering itself (0.17 s at 10⁶
    springs, where RCM takes 0.14 s).
    """
    size = matrix.shape[0]
    if size < RCM_MIN_SIZE:
        return None
    distance = _mean_distance(matrix, max(1, -(-size // 4096)))
    # (NaN when the sampled rows hold no entry -- a matrix that is almost all empty rows,
    # left alone as an empty one is)
    if not distance >= max(0.01 * size, 1024.0):
        return None
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    return np.asarray(reverse_cuthill_mckee(matrix, symmetric_mode=True), dtype=np.intp)


def _mean_distance(matrix: sp.csr_matrix, stride: int) -> float:
    """The mean ``|i − j|`` over the stored entries of rows ``0, stride, 2·stride, …``
    (NaN if they hold none)."""
    rows = np.arange(0, matrix.shape[0], stride)
    starts = matrix.indptr[rows].astype(np.intp)
    lengths = matrix.indptr[rows + 1].astype(np.intp) - starts
    total = int(lengths.sum())
    if total == 0:
        return math.nan
    # the positions of the sampled rows' entries: each row's run start..start+length
    offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
    columns = matrix.indices[offsets + np.arange(total)]
    return float(np.mean(np.abs(np.repeat(rows, lengths) - columns)))


def _symmetric_permutation(matrix: sp.csr_matrix, permutation: NDArray[np.intp]) -> sp.csr_matrix:
    """``P A Pᵀ`` (``A[permutation][:, permutation]``) by one row gather and a relabelling
    of the column indices, which are then unsorted within a row: all the Lanczos needs
    (mat-vecs), at a third of the cost of the two fancy-indexing passes."""
    rows = sp.csr_matrix(matrix[permutation])
    inverse = np.empty(permutation.size, dtype=rows.indices.dtype)
    inverse[permutation] = np.arange(permutation.size, dtype=rows.indices.dtype)
    return sp.csr_matrix((rows.data, inverse[rows.indices], rows.indptr), shape=matrix.shape)


def _proportional_factor(
    damping: sp.csr_matrix, stiffness: sp.csr_matrix
) -> tuple[float, float] | None:
    """``(α, ‖C̃ − αK̃‖_F)`` when ``C̃ = αK̃``, ``α > 0``, to round-off (stiffness-
    proportional damping), else None.

    Springs at rest with one ratio ``c/k`` (a uniform cloth) have exactly this
    damping; then ``λ_max(C̃) ≤ α λ_max(K̃) + ‖C̃ − αK̃‖₂`` (Weyl), with the same
    eigenvector, and the second Lanczos run is not needed.
    """
    # α and the norms are sums of products, which underflow at the scales of a heavily
    # damped scene (the squares of K̃τ² ≈ 1e-160 are 0): a matrix whose largest entry is
    # beyond 2^±_SAFE_EXPONENT is first copied, scaled exactly to [1/2, 1), and the result
    # scaled back
    k_exponent, c_exponent = (
        exponent if abs(exponent) > _SAFE_EXPONENT else 0
        for exponent in (_entry_exponent(stiffness), _entry_exponent(damping))
    )
    stiffness = _ldexp_entries(stiffness, k_exponent)
    damping = _ldexp_entries(damping, c_exponent)
    same_pattern = (
        damping.shape == stiffness.shape
        and damping.has_canonical_format
        and stiffness.has_canonical_format
        and np.array_equal(damping.indptr, stiffness.indptr)
        and np.array_equal(damping.indices, stiffness.indices)
    )
    if same_pattern:
        # (the springs' F_x and F_v share their pattern): the same sums on the stored
        # entries, without the sparse products' pattern merges (3× faster)
        k_data, c_data = stiffness.data, damping.data
        k_norm = float(np.linalg.norm(k_data))
        if k_norm == 0:
            return None
        alpha = float(k_data @ c_data) / (k_norm * k_norm)
        if not alpha > 0:
            return None
        difference = _difference_norm(c_data, k_data, alpha)
    else:
        k_norm = float(spla.norm(stiffness))
        if k_norm == 0:
            return None
        alpha = float(stiffness.multiply(damping).sum()) / (k_norm * k_norm)
        if not alpha > 0:
            return None
        difference = float(spla.norm(damping - alpha * stiffness))
    if not difference <= 1e-12 * alpha * k_norm:
        return None
    # C̃ = 2^-c_exponent·C_unit and K̃ = 2^-k_exponent·K_unit
    try:
        alpha = math.ldexp(alpha, k_exponent - c_exponent)
        difference = math.ldexp(difference, -c_exponent)
    except OverflowError:  # C̃/K̃ beyond the float range: treat the damping on its own
        return None
    return (alpha, difference) if alpha > 0 else None


def _difference_norm(c_data: FloatArray, k_data: FloatArray, alpha: float) -> float:
    """``‖c − α k‖₂`` in blocks of ``_SCALE_BLOCK`` entries (temporaries in cache)."""
    total = 0.0
    for first in range(0, c_data.size, _SCALE_BLOCK):
        block = k_data[first : first + _SCALE_BLOCK] * -alpha
        block += c_data[first : first + _SCALE_BLOCK]
        total += float(block @ block)
    return math.sqrt(total)


def _entry_exponent(matrix: sp.csr_matrix) -> int:
    """The ``e`` for which ``2^e A`` has its largest entry in ``[1/2, 1)`` (0 for ``A = 0``)."""
    return _unit_scale_exponent(matrix.data)


def _sparse_modes(
    stiffness: sp.csr_matrix,
    damping: sp.csr_matrix,
    bound: str,
    zero_rtol: float,
    *,
    semidefinite: bool,
) -> _Modes:
    # every term certified −F_x symmetric (and PSD): K̃ is its own symmetric part, bit for
    # bit (_mass_scaled), or to a rounding (masses beyond 1e±300) that moves no eigenvalue
    # by more than ~eps·‖K̃‖; else the symmetric part, a transpose and a sum (~0.5 s at 10⁶)
    sym_k = stiffness if semidefinite else sp.csr_matrix(0.5 * (stiffness + stiffness.T))
    has_damping = _abs_max(damping) > 0
    # C̃ = αK̃ implies the same of the symmetric parts (and ‖C̃ − αK̃‖_F bounds their
    # difference): only otherwise is the symmetric part of C̃ formed, a transpose and a sum
    # (~0.5 s at 10^6 springs); quadratic forms ψᵀC̃ψ do not need it
    proportional = _proportional_factor(damping, stiffness) if has_damping else None
    sym_c = None
    if has_damping and (proportional is None or bound == "gershgorin"):
        sym_c = sp.csr_matrix(0.5 * (damping + damping.T))
        if proportional is None:
            proportional = _proportional_factor(sym_c, sym_k)
    with _single_blas_thread():
        top_k, shape_k, residual_k, certified_k = _extreme_eigenpair(sym_k, largest=True)
        certified_low = certified_c = True
        if semidefinite:  # every force term certified −F_x ⪰ 0: no ill-posed stiffness to look for
            low_k, shape_low = 0.0, np.zeros(sym_k.shape[0])
        else:
            low_k, shape_low, _, certified_low = _extreme_eigenpair(
                sym_k, largest=False, top=top_k + residual_k
            )
        if not has_damping:
            top_c, shape_c, residual_c = 0.0, shape_k, 0.0
        elif proportional is not None:
            alpha, difference = proportional
            top_c, shape_c, residual_c = alpha * top_k, shape_k, alpha * residual_k + difference
        else:
            assert sym_c is not None
            top_c, shape_c, residual_c, certified_c = _extreme_eigenpair(sym_c, largest=True)
    # a pair no residual certified (never seen at a representable scale): rather than an
    # uncertified value, the guaranteed Gershgorin box, as with bound="gershgorin"
    guaranteed = bound == "gershgorin" or not (certified_k and certified_low and certified_c)
    scale = max(abs(top_k), abs(low_k))
    # the lowest eigenvalue is only resolved to LANCZOS_LOW_RTOL (see _extreme_eigenpair)
    low_k = 0.0 if abs(low_k) <= 2.0 * LANCZOS_LOW_RTOL * scale else low_k
    top_k = 0.0 if abs(top_k) <= zero_rtol * scale else top_k
    # ω_max reports the Ritz value (error ≈ ‖r‖²/gap); the step candidates take the upper
    # end θ + ‖r‖ of the interval holding that eigenvalue, so the step errs on the safe side
    omega_max = math.sqrt(top_k) if top_k > 0 else 0.0
    top_k_upper = top_k + residual_k if top_k > 0 else top_k
    top_c_upper = top_c + residual_c if top_c > 0 else top_c
    if proportional is not None:
        # one mode is both the stiffest and the most damped: (θ_K + ‖r‖, α(θ_K + ‖r‖) + δ)
        # is the upper end of its (a_x, a_v) ray, not a mix of an upper and a Ritz value
        rate_of_k, stiffness_of_c = top_c_upper, top_k_upper
    else:
        rate_of_k = float(shape_k @ (damping @ shape_k))
        stiffness_of_c = float(shape_c @ (sym_k @ shape_c))
    rate_of_low = float(shape_low @ (damping @ shape_low))
    if guaranteed:
        if has_damping and sym_c is None:
            sym_c = sp.csr_matrix(0.5 * (damping + damping.T))
        k_bound = max(_gershgorin(sym_k), top_k_upper)
        c_bound = max(_gershgorin(sym_c), top_c_upper) if sym_c is not None else 0.0
        omega2 = np.array([k_bound, k_bound, 0.0, low_k])
        rates = np.array([0.0, c_bound, c_bound, rate_of_low])
        shapes = np.column_stack([shape_k, shape_k, shape_c, shape_low])
        omega_bound = math.sqrt(k_bound) if k_bound > 0 else 0.0
        label = "gershgorin"
    else:
        omega2 = np.array([top_k_upper, stiffness_of_c, low_k])
        rates = np.array([rate_of_k, top_c_upper, rate_of_low])
        shapes = np.column_stack([shape_k, shape_c, shape_low])
        omega_bound = None
        label = "lanczos"
    rates = np.where(np.abs(rates) <= zero_rtol * max(abs(top_c), 1e-300), 0.0, rates)
    omega2 = np.where(np.abs(omega2) <= zero_rtol * max(scale, 1e-300), 0.0, omega2)
    # the lowest mode is a candidate only to report an ill-posed (buckling) direction
    keep = np.ones(omega2.size, dtype=bool)
    keep[-1] = omega2[-1] < 0
    omega2, rates, shapes = omega2[keep], rates[keep], shapes[:, keep]
    order = np.argsort(omega2, kind="stable")
    return _Modes(
        0.0 - omega2[order],
        0.0 - rates[order],
        shapes[:, order],
        None,
        np.zeros(0, complex),
        omega_max,
        omega_bound,
        False,
        label,
        stiffness_max=max(k_bound if guaranteed else top_k_upper, 0.0),
        damping_max=max(c_bound if guaranteed else top_c_upper, 0.0),
    )


# --------------------------------------------------------------------------------------------
# stable steps and the limiting force
# --------------------------------------------------------------------------------------------


def _method_parameters(
    methods: Mapping[str, Mapping[str, Any]] | list[str] | tuple[str, ...] | None,
) -> dict[str, dict[str, Any]]:
    from dampstab.integrators import METHODS

    if methods is None:
        return {name: {} for name in METHODS}
    if isinstance(methods, Mapping):
        items = {str(k): dict(v or {}) for k, v in methods.items()}
    else:
        items = {str(k): {} for k in methods}
    for name in items:
        check_choice(name, "method", METHODS)
    return items


def _finish(
    scene: Scene,
    modes: _Modes,
    shapes: NDArray[Any],
    term_jacobians: dict[str, tuple[sp.csr_matrix, sp.csr_matrix]],
    f_x: sp.csr_matrix,
    f_v: sp.csr_matrix,
    method_params: dict[str, dict[str, Any]],
    reference_method: str | None,
    context: StepContext,
) -> SceneAnalysis:
    from dampstab.regimes import Regime, classify, damping_ratio, natural_frequency

    a_x, a_v = modes.a_x, modes.a_v
    regimes = np.asarray(classify(a_x, a_v), dtype=np.int8).reshape(a_x.shape)
    ill = regimes == Regime.ILL_POSED
    # the modes that constrain the step (as in _method_step)
    constraining = ~ill & (regimes != Regime.FREE)
    omega_n = np.where(
        ill, np.nan, np.asarray(natural_frequency(a_x), dtype=float).reshape(a_x.shape)
    )
    zeta = np.where(
        ill, np.nan, np.asarray(damping_ratio(a_x, a_v), dtype=float).reshape(a_x.shape)
    )

    context = replace(context, ill_posed=bool(ill.any()))
    stable: dict[str, float] = {}
    kinds: dict[str, str] = {}
    limiting: dict[str, int | None] = {}
    for name, params in method_params.items():
        per_mode, limiting[name] = _method_step(name, params, a_x, a_v, regimes)
        stable[name], kinds[name] = _whole_system.scene_step(name, params, per_mode, context)

    if reference_method is None:
        configured = scene.integrator.method if scene.integrator is not None else None
        preferred = [configured, *_REFERENCE_PREFERENCE]
        usable = [m for m in preferred if m in stable and 0 < stable[m] < math.inf]
        if configured in stable:
            reference_method = configured
        elif usable:
            reference_method = usable[0]
        else:
            finite = {k: s for k, s in stable.items() if 0 < s < math.inf}
            reference_method = min(finite, key=finite.__getitem__) if finite else None
    elif reference_method not in stable:
        raise InvalidParameterError(
            f"reference_method {reference_method!r} is not among the analyzed methods"
        )

    mode_index = limiting.get(reference_method) if reference_method is not None else None
    if mode_index is None and a_x.size and constraining.any():
        # unconditionally stable (or no method asked): describe the stiffest constraining mode
        candidates = np.flatnonzero(constraining)
        mode_index = int(candidates[np.argmin(a_x[candidates] + a_v[candidates])])
    shares: dict[str, float] = {}
    limited_by = None
    limiting_shape = np.zeros(shapes.shape[0])
    if mode_index is not None and shapes.size:
        phi = shapes[:, mode_index]
        norm = float(np.linalg.norm(phi))
        phi = phi / norm if norm > 0 else phi
        shares = _force_shares(
            phi, term_jacobians, f_x, f_v, float(a_x[mode_index]), float(a_v[mode_index])
        )
        if shares:
            limited_by = max(shares, key=shares.__getitem__)
        limiting_shape = np.real(phi) if np.iscomplexobj(phi) else phi

    # each eigenvalue has its mode's regime: one classifier for both
    eigen_regimes = regimes[modes.eigenvalue_modes]
    return SceneAnalysis(
        n_free=int(shapes.shape[0]) if shapes.ndim == 2 else 0,
        complete=modes.complete,
        modal=modes.modal,
        a_x=_readonly(a_x),
        a_v=_readonly(a_v),
        regimes=_readonly(regimes),
        natural_frequency=_readonly(omega_n),
        damping_ratio=_readonly(zeta),
        eigenvalues=_readonly(modes.eigenvalues),
        eigenvalue_regimes=_readonly(eigen_regimes),
        omega_max=modes.omega_max,
        omega_max_bound=modes.omega_max_bound,
        stable_step=MappingProxyType(stable),
        step_kind=MappingProxyType(kinds),
        limiting_mode=MappingProxyType(limiting),
        reference_method=reference_method,
        limited_by=limited_by,
        force_shares=MappingProxyType(shares),
        limiting_shape=_readonly(limiting_shape),
        ill_posed=int(ill.sum()),
        method=modes.method,
        step_context=context,
    )


def _method_step(
    name: str,
    params: Mapping[str, Any],
    a_x: FloatArray,
    a_v: FloatArray,
    regimes: NDArray[np.int8],
) -> tuple[float, int | None]:
    """A method's stable step over the constraining modes, and the limiting mode's index."""
    from dampstab.accuracy import max_stable_step
    from dampstab.regimes import Regime

    # Ill-posed modes grow whatever the step, and free (rigid) modes drift exactly as the
    # scene does (max_stable_step reports 0 for both): neither constrains the step.
    constraining = (regimes != Regime.ILL_POSED) & (regimes != Regime.FREE)
    if not constraining.any():
        return math.inf, None
    steps = np.asarray(
        max_stable_step(name, a_x[constraining], a_v[constraining], **params), dtype=float
    ).reshape(-1)
    best = int(np.argmin(steps))
    index = int(np.flatnonzero(constraining)[best]) if math.isfinite(steps[best]) else None
    return float(steps[best]), index


def _force_shares(
    phi: NDArray[Any],
    term_jacobians: dict[str, tuple[sp.csr_matrix, sp.csr_matrix]],
    f_x: sp.csr_matrix,
    f_v: sp.csr_matrix,
    a_x: float,
    a_v: float,
) -> dict[str, float]:
    """Each term's share of the limiting mode's stiffness -- or of its damping, when the
    damping dominates the mode (``a_v² > 4|a_x|``: over-damped, its fast root is ≈ a_v)."""

    def quadratic(matrix: sp.csr_matrix) -> float:
        return float(np.real(np.vdot(phi, -(matrix @ phi))))

    use_damping = a_v * a_v > 4.0 * abs(a_x)
    total = quadratic(f_v if use_damping else f_x)
    if total == 0:
        return {name: 0.0 for name in term_jacobians}
    return {
        name: quadratic(jv if use_damping else jx) / total
        for name, (jx, jv) in term_jacobians.items()
    }


def _sum_sparse(matrices: Any, size: int) -> sp.csr_matrix:
    terms = list(matrices)
    if not terms:
        return sp.csr_matrix((size, size))
    total = terms[0]
    for matrix in terms[1:]:
        total = total + matrix
    return _assembly.as_csr(total)


def _mass_scaled(matrix: sp.csr_matrix, inv_sqrt_mass: FloatArray) -> sp.csr_matrix:
    """``M^{-1/2} (−A) M^{-1/2}``, scaling the stored entries in place of two sparse products.

    Entry ``(i, j)`` becomes ``−a_ij · (s_i s_j)`` with ``s = 1/√m``: the same factor
    for ``(i, j)`` and ``(j, i)``, so a symmetric ``A`` stays symmetric bit for bit
    (the sparse analysis then needs no symmetric part). Should ``s_i s_j`` be able to
    leave the float range (masses beyond ~1e±300), the entry is ``−(a_ij s_i) s_j``
    instead. The entries are scaled in blocks of ``_SCALE_BLOCK`` rows' worth, so the
    temporaries stay in cache (a whole-array expression made five of the size of the
    matrix, and at 10⁶ springs paid the page faults of each); with numba, from
    ``_assembly.MIN_ENTRIES`` float64 entries, in one pass (:func:`_assembly.mass_scaled`:
    the same operations on each entry, so the same bits).
    """
    scale = np.asarray(inv_sqrt_mass, dtype=float)
    paired = bool(scale.size) and 2.0**-500 < float(scale.min()) and float(scale.max()) < 2.0**500
    if matrix.dtype == np.float64 and _assembly.wanted(matrix.nnz, _assembly.MIN_ENTRIES):
        return _assembly.mass_scaled(_assembly.as_csr(matrix), scale, paired)  # same bits
    out = sp.csr_matrix(matrix, copy=True)
    indptr, indices, data = out.indptr, out.indices, out.data
    cuts = np.searchsorted(indptr, np.arange(0, out.nnz, _SCALE_BLOCK), side="right") - 1
    bounds = np.unique(np.concatenate([cuts, [out.shape[0]]]))
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        first, last = int(indptr[lo]), int(indptr[hi])
        segment = data[first:last]
        row_scale = np.repeat(scale[lo:hi], np.diff(indptr[lo : hi + 1]))
        column_scale = scale[indices[first:last]]
        if paired:
            row_scale *= column_scale
            segment *= row_scale
        else:
            segment *= row_scale
            segment *= column_scale
        np.negative(segment, out=segment)
    return out


#: Stored entries per block of :func:`_mass_scaled`.
_SCALE_BLOCK = 1 << 16


def _times(matrix: sp.csr_matrix, *factors: float) -> sp.csr_matrix:
    """``matrix`` with its stored entries multiplied, in place, by each power-of-two factor
    in turn -- by their product in one pass when that is a normal number (then the same
    result: power-of-two products are exact)."""
    product = math.prod(factors)
    if sys.float_info.min <= product <= sys.float_info.max:
        factors = (product,)
    for factor in factors:
        matrix.data *= factor
    return matrix


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    out = np.array(arr, copy=True)
    out.flags.writeable = False
    return out


# --------------------------------------------------------------------------------------------
# static equilibrium
# --------------------------------------------------------------------------------------------


def static_equilibrium(
    scene: Scene, x: ArrayLike | None = None, *, rtol: float = 1e-10, max_iterations: int = 200
) -> FloatArray:
    """Positions where the scene is at rest: ``F(x*, 0) = 0`` on the free coordinates.

    Levenberg-Marquardt iterations ``(K + μ M) δ = F`` with the exact stiffness
    ``K = −F_x``: Newton's method as ``μ → 0``, and still defined where ``K``
    is singular or indefinite -- e.g. a straight chain under gravity, whose
    transverse stiffness is zero until it sags. ``μ`` shrinks tenfold after a
    step that reduces ``|F|`` and grows tenfold otherwise.

    Parameters
    ----------
    scene : Scene
    x : array_like, shape (n, d), optional
        Starting positions (the initial ones by default).
    rtol : float, optional
        Converged when ``|F| ≤ rtol · Σ_terms |F_term|`` (the forces balance
        to that fraction of their size), or ``|F| = 0``.
    max_iterations : int, optional

    Returns
    -------
    ndarray, shape (n, d)

    Raises
    ------
    InvalidParameterError
        If no equilibrium is found (e.g. a free body under gravity).
    """
    problem = scene.problem()
    xs, _ = scene._state(x, None)
    q = problem.to_free(xs)
    u = np.zeros(problem.size)
    if problem.size == 0:
        return xs.copy()
    mass = sp.diags(problem.mass)

    def residual(q_: FloatArray) -> tuple[FloatArray, float]:
        full = problem.positions(q_)
        zero = np.zeros_like(full)
        parts = [
            term.evaluate(full, zero, scene.masses).reshape(-1)[problem.free_dofs]
            for term in scene.force_terms
        ]
        total = np.sum(parts, axis=0) if parts else np.zeros(problem.size)
        return total, float(sum(np.linalg.norm(p) for p in parts))

    force, magnitude = residual(q)
    norm = float(np.linalg.norm(force))
    f_x, _ = problem.jacobians(q, u, exact=True)
    mu = 1e-3 * float(abs(f_x).max() / problem.mass.max()) if f_x.nnz else 1.0
    mu = mu or 1.0
    for _ in range(max_iterations):
        if norm <= rtol * magnitude or norm == 0:
            return problem.positions(q)
        try:
            step = spla.splu(sp.csc_matrix(-f_x + mu * mass)).solve(force)
        except RuntimeError:
            mu *= 10.0
            continue
        trial = q + step
        trial_force, trial_magnitude = residual(trial)
        trial_norm = float(np.linalg.norm(trial_force))
        if np.isfinite(trial_norm) and trial_norm < norm:
            q, force, magnitude, norm = trial, trial_force, trial_magnitude, trial_norm
            f_x, _ = problem.jacobians(q, u, exact=True)
            mu *= 0.1
        else:
            mu *= 10.0
    raise InvalidParameterError(
        f"no static equilibrium found in {max_iterations} iterations (|F| = {norm:.3g}): "
        "the scene may have none, e.g. a free body under gravity"
    )
