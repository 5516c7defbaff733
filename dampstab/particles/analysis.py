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
The Lanczos is the plain three-term recurrence without re-orthogonalization [5]_; it
keeps its basis vectors while they fit ``LANCZOS_BASIS_BYTES`` and assembles ψ from them,
replaying in a second pass the steps of a longer run beyond them. Its cost is its
mat-vecs (split over threads for large matrices), about ``c/√gap`` of them for the
relative gap below the top of the spectrum -- a few dozen for a random network, whose
stiffest modes are localized (40 at 10⁵ springs, 80 at 10⁶, as the top two come closer),
and growing with n for a regular cloth, whose top is clustered (gap ∝ 1/n; 632 and 1000
steps at 10⁵ and 10⁶ springs). Coordinates whose row is empty (a flat cloth's
out-of-plane motion at rest) are exact zero modes and are left out of it. The stable
step is the minimum of :func:`max_stable_step` over the candidate modes ``(−ω_max², −ψᵀC̃ψ)`` (the
stiffest mode ψ with its Rayleigh damping) and ``(−φᵀK̃φ, −c_max)`` (the most
damped one). With ``bound="gershgorin"`` the Lanczos values are replaced by
Gershgorin upper bounds (``max_i Σ_j |K̃_ij|``), guaranteed ≥ the true
``ω_max²`` and ``c_max``, and the candidates become the corners of the box
``[−ω_G², 0] × [−c_G, 0]``: a conservative step for methods whose limit
decreases with stiffness and damping.

The stable step of a scene
--------------------------
:func:`scene_stable_step` (``Scene.stable_step``) needs no mode but the limiting one: it
takes the sparse path whatever the size when its step is proven -- exact, or a lower bound
within ``QUICK_STEP_RTOL`` of the candidate modes' own limit, as on spring networks and
cloths -- and the complete analysis otherwise.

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
.. [5] C. C. Paige, "Accuracy and effectiveness of the Lanczos algorithm for the
   symmetric eigenproblem", Linear Algebra Appl. 34, 235-258, 1980.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import InvalidParameterError, check_choice
from dampstab.accuracy import max_stable_step
from dampstab.integrators import method_parameters
from dampstab.particles import _whole_system
from dampstab.particles._candidates import _proportional_factor, _sparse_modes
from dampstab.particles._lanczos import (  # noqa: F401 - the sparse path's tolerances, documented here
    LANCZOS_BASIS_BYTES,
    LANCZOS_LOW_RTOL,
    LANCZOS_RTOL,
    PARALLEL_MIN_ENTRIES,
)
from dampstab.particles._linearization import (
    _check_representable,
    _mass_scaled,
    _sum_sparse,
    _time_unit,
    _times,
)
from dampstab.particles._modes import (
    ZERO_RTOL,
    _dense_context,
    _dense_modal_modes,
    _dense_quadratic_modes,
    _is_modal,
    _Modes,
    _unit_scale_exponent,
)
from dampstab.particles._whole_system import StepContext
from dampstab.particles.equilibrium import static_equilibrium
from dampstab.regimes import Regime, classify, damping_ratio, natural_frequency

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene

__all__ = [
    "DENSE_LIMIT",
    "QEP_LIMIT",
    "MODAL_RTOL",
    "ZERO_RTOL",
    "SceneAnalysis",
    "analyze_scene",
    "scene_stable_step",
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
#: Relative gap up to which :func:`scene_stable_step` answers with the sparse analysis's
#: proven lower bound instead of the complete analysis's exact step.
QUICK_STEP_RTOL: float = 1e-6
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

    def __repr__(self) -> str:
        """One screen: the scalars, per-method steps, and each array as shape and range."""

        def arr(a: Any) -> str:
            a = np.asarray(a)
            if a.size == 0 or not np.issubdtype(a.dtype, np.floating):
                return f"array(shape={a.shape}, dtype={a.dtype})"
            with np.errstate(invalid="ignore"):
                return f"array(shape={a.shape}, min={np.nanmin(a):.6g}, max={np.nanmax(a):.6g})"

        steps = ", ".join(
            f"{m}: {float(h):.6g} ({self.step_kind.get(m, '?')})"
            for m, h in self.stable_step.items()
        )
        counts = ", ".join(f"{label} {n}" for label, n in self.regime_counts.items() if n)
        fields = [
            f"n_free={self.n_free}",
            f"complete={self.complete}",
            f"modal={self.modal}",
            f"method={self.method!r}",
            f"modes: {counts or 'none'}",
            f"a_x={arr(self.a_x)}",
            f"a_v={arr(self.a_v)}",
            f"omega_max={self.omega_max:.6g}",
            f"stable_step={{{steps}}}",
            f"reference_method={self.reference_method!r}",
            f"limited_by={self.limited_by!r}",
            "force_shares={"
            + ", ".join(f"{k!r}: {v:.3g}" for k, v in self.force_shares.items())
            + "}",
            f"ill_posed={self.ill_posed}",
        ]
        return "SceneAnalysis(" + ",\n              ".join(fields) + ")"

    @property
    def regime_counts(self) -> dict[str, int]:
        """Number of modes per regime label (all six labels, zeros included)."""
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
        return self._step_and_kind(method, params)[0]

    def _step_and_kind(self, method: str, params: Mapping[str, Any]) -> tuple[float, str]:
        ((name, checked),) = method_parameters({method: params}).items()
        per_mode = _method_step(name, checked, self.a_x, self.a_v, self.regimes)[0]
        return _whole_system.scene_step(name, checked, per_mode, self.step_context)

    def modes(self) -> list[dict[str, Any]]:
        """The modes as a list of ``{"a_x", "a_v", "regime"}`` (regime as its label)."""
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
    method_params = method_parameters(methods)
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
        # the modal test and modes: K̃ and C̃ each scaled by its own power of two (exact)
        # to entries of order one, so neither is subnormal however far apart the rates are;
        # the products of the test and of the Rayleigh quotients use the sparse copies
        # (O(nnz·n), not O(n³): 6.8x on a 1000-coordinate cloth)
        exponents = (_unit_scale_exponent(stiffness.data), _unit_scale_exponent(damping.data))
        unit_k = _times(stiffness.copy(), math.ldexp(1.0, exponents[0]))
        unit_c = _times(damping.copy(), math.ldexp(1.0, exponents[1]))
        products = (unit_k, unit_c)
        if _is_modal(unit_k.toarray(), unit_c.toarray(), modal_rtol, products=products):
            modes = _dense_modal_modes(
                unit_k.toarray(),
                unit_c.toarray(),
                zero_rtol,
                products=products,
                exponents=exponents,
            )
            # one basis diagonalizes K̃ and C̃: G is block-diagonal, one 2×2 block per mode
            context = StepContext(decoupled=True, complete=True)
        elif size <= min(qep_limit, dense_limit):
            # (K̃·τ)·τ: τ² alone underflows for rates above ~1e154
            dense_k, dense_c = (stiffness.toarray() * tau) * tau, damping.toarray() * tau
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
        tau = _time_unit(stiffness_max, damping_max, prefer_stiffness=True)
        # (stiffness and damping are this call's own copies: edited in place.) Explicit
        # zeros go (a flat cloth's out-of-plane entries: its z rows are then empty, exact
        # zero modes left out of the Lanczos, and 5/9 of its entries are not streamed)
        stiffness.eliminate_zeros()
        damping.eliminate_zeros()
        unit_k, unit_c = _times(stiffness, tau, tau), _times(damping, tau)
        # C̃ = αK̃ + Δ with ‖Δ‖_F ≤ 1e-12 α‖K̃‖_F (stiffness-proportional damping: springs of
        # one c/k), and δ ≥ ‖Δ‖_F: the candidates' damping and the enclosure's band both come
        # from this fit
        proportional = _proportional_factor(unit_c, unit_k) if unit_c.nnz else None
        unit_modes = _sparse_modes(
            unit_k, unit_c, bound, zero_rtol, semidefinite=certified, proportional=proportional
        )
        modes = unit_modes.rescaled(tau)
        # every term certifies −F_x and −F_v symmetric positive semidefinite: the step is a
        # proven lower bound over the enclosure of the virtual oscillators (_whole_system)
        passive = certified and all(
            term.damping_is_semidefinite(xs, vs, scene.masses) for term in scene.force_terms
        )
        enclosure = None
        if passive:
            k_max, c_max = unit_modes.stiffness_max, unit_modes.damping_max
            enclosure = (
                # every xᵀC̃x is αxᵀK̃x + xᵀΔx, and |xᵀΔx| ≤ ‖Δ‖₂ ≤ ‖Δ‖_F ≤ δ: a band about αk
                _whole_system.Enclosure(k_max, c_max, proportional[0], 0.0, 0.0, proportional[1])
                if proportional is not None
                else _whole_system.enclosure_of(unit_k, unit_c, k_max, c_max)
            ).scaled(1.0 / tau)
        context = StepContext(decoupled=False, complete=False, enclosure=enclosure)
    assert context is not None

    # physical mode shapes x = M^{-1/2} ψ
    shapes = modes.shapes * inv_sqrt_mass[:, None] if modes.shapes.size else modes.shapes
    return _finish(
        scene, modes, shapes, term_jacobians, f_x, f_v, method_params, reference_method, context
    )


def scene_stable_step(
    scene: Scene,
    method: str,
    x: ArrayLike | None = None,
    v: ArrayLike | None = None,
    **params: Any,
) -> float:
    """Largest step of ``method`` proven stable on the scene linearized about ``(x, v)``.

    Parameters
    ----------
    scene : Scene
    method : str
        Registry name of the integrator.
    x, v : array_like, shape (n, d), optional
        The state (the scene's initial state by default).
    **params
        The integrator's parameters (e.g. Newmark's ``beta``).

    Returns
    -------
    float
        ``inf`` if unconditionally stable on the scene.

    Notes
    -----
    The answer comes from the cheapest analysis that proves it. First the sparse one,
    whatever the size (the candidate modes of one Lanczos run, ``dense_limit=0`` of
    :func:`analyze_scene`): its step is taken when it is exact (the enclosure theorem of
    :mod:`~dampstab.particles._whole_system` proves every step stable), or when it is a
    proven lower bound ``h_lb`` within ``QUICK_STEP_RTOL`` (1e-6) of ``h_c``, the least 2×2
    limit over the candidate modes. With modal damping a candidate is a mode of the scene, so
    ``h_lb ≤ h ≤ h_c`` brackets the exact limit ``h``: the answer is ``h`` to 1e-6, at the
    cost of an eigsh call. Otherwise -- non-passive forces (an SPH fluid, a compressed
    spring), or a loose bound -- it is the complete analysis's step (every mode; dense up to
    ``DENSE_LIMIT`` coordinates), with its :attr:`SceneAnalysis.step_kind`. Either analysis
    is cached on the scene (:meth:`Scene.analyze`).

    Examples
    --------
    >>> from dampstab.particles import chain
    >>> scene = chain(5, k=1.0)
    >>> omega_max = 2.0 * math.sin(5 * math.pi / 12)
    >>> abs(scene_stable_step(scene, "verlet") * omega_max / 2.0 - 1.0) < 1e-6
    True
    """
    ((name, checked),) = method_parameters({method: params}).items()
    return _proven_step(scene, name, checked, x, v)[0]


def _proven_step(
    scene: Scene,
    name: str,
    params: Mapping[str, Any],
    x: ArrayLike | None,
    v: ArrayLike | None,
    *,
    every_method: bool = True,
) -> tuple[float, str, SceneAnalysis]:
    """:func:`scene_stable_step`'s step, its kind and the analysis it comes from (the
    complete one analyzes every method, or with ``every_method=False`` only this one)."""
    quick = scene.analyze(x, v, methods=[], dense_limit=0)
    per_mode = _method_step(name, params, quick.a_x, quick.a_v, quick.regimes)[0]
    step, kind = _whole_system.scene_step(name, params, per_mode, quick.step_context)
    tight = kind == _whole_system.LOWER_BOUND and step >= per_mode * (1.0 - QUICK_STEP_RTOL)
    if kind == _whole_system.EXACT or tight or quick.n_free > DENSE_LIMIT:
        # (above DENSE_LIMIT the complete analysis is this same sparse one)
        return step, kind, quick
    if not every_method:
        full = scene.analyze(x, v, methods={name: dict(params)})
    else:
        full = scene.analyze(x, v)
        if params:  # every method, with its defaults: these parameters over its modes
            return (*full._step_and_kind(name, params), full)
    return full.stable_step[name], full.step_kind[name], full


# --------------------------------------------------------------------------------------------
# stable steps and the limiting force
# --------------------------------------------------------------------------------------------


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


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    out = np.array(arr, copy=True)
    out.flags.writeable = False
    return out
