"""The weakly compressible SPH force for particle scenes (``type = "sph"``).

Pressure from an equation of state plus a Monaghan viscosity, both written in
pair-antisymmetric form so that linear and angular momentum are conserved
exactly, with analytic sparse Jacobians (checked against central differences in
``tests/test_sph.py``).

:class:`SPHForce` (its parameters, the equation of state, the force and the internal
energy) is here; the pair search it memoizes (the Verlet list, the pairs inside the
support with their kernel values and densities) is in ``sph/_pairs.py`` and the
assembly of its Jacobians in ``sph/_jacobians.py``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .._validation import InvalidParameterError, SceneError, as_finite_array, check_choice
from ..particles.forces import ConfigTable, Force, ForceExample, SceneInfo
from ._jacobians import _PairState, assemble_jacobians
from ._pairs import _REBUILD_AT as _REBUILD_AT  # noqa: F401  (read here by the tests)
from ._pairs import _SKIN as _SKIN  # noqa: F401  (read here by the tests)
from ._pairs import _ForceFactors, _Geometry, _Memo, pair_geometry
from .kernels import KERNELS, Kernel
from .kernels import kernel as get_kernel

__all__ = [
    "SPHForce",
    "EQUATIONS_OF_STATE",
    "H_RANGE",
    "MAX_JACOBIAN_COUPLINGS",
    "VISCOSITY_MODELS",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: equation of state name -> description
EQUATIONS_OF_STATE = {
    "tait": "p = B((ρ/ρ0)^γ - 1), c² = γB/ρ0 (Monaghan 1994; Becker & Teschner 2007)",
    "linear": "p = B(ρ/ρ0 - 1) = c²(ρ - ρ0), c² = B/ρ0",
}
#: viscosity model name -> description
VISCOSITY_MODELS = {
    "laminar": "Monaghan's Π_ij on every pair: a kinematic viscosity ν = αhc/(2(d+2))",
    "artificial": "Monaghan (1992) Π_ij on approaching pairs only (v_ij·x_ij < 0), with β μ²",
}


#: ``h`` is kept where ``h^±5`` are normal floats: the kernel and its derivatives scale
#: as ``h^-d`` … ``h^-(d+2)`` (d ≤ 3), which then neither overflow nor underflow
H_RANGE = (1e-60, 1e60)
#: most ``Σ_i n_i²`` (``n_i`` the neighbours of particle ``i`` in the support) that
#: :meth:`SPHForce.jacobians` accepts: the density part of ``∂F/∂x`` couples every two
#: neighbours of a particle, so its cost is that sum (2,000 particles in one support
#: are 8·10⁹)
MAX_JACOBIAN_COUPLINGS = 1_000_000_000


def _representable(name: str, value: float, what: str) -> float:
    if not (math.isfinite(value) and value > 0 and value >= np.finfo(float).tiny):
        raise InvalidParameterError(
            f"{name} gives {what} = {value:g}, outside the float range "
            f"({np.finfo(float).tiny:.3g} .. {np.finfo(float).max:.3g})"
        )
    return value


def _stiffness_from_sound_speed(rest_density: float, sound_speed: float, gamma: float) -> float:
    """``B = ρ0 c²/γ``, or an error naming ``sound_speed`` where it is not a float."""
    with np.errstate(all="ignore"):
        value = float(np.float64(rest_density) * np.float64(sound_speed) ** 2 / gamma)
    return _representable(f"sound_speed = {sound_speed:g}", value, "the stiffness ρ0 c²/γ")


@dataclass(frozen=True, eq=False, repr=False)
class SPHForce(Force):
    r"""Weakly compressible SPH: EOS pressure and Monaghan viscosity.

    Parameters
    ----------
    h : float
        Smoothing length (support radius ``2h``, see :mod:`dampstab.sph.kernels`).
    rest_density : float
        ``ρ0``, where the pressure vanishes.
    stiffness : float
        ``B`` in the equation of state (Pa); see :meth:`with_sound_speed` to
        give the sound speed instead.
    kernel : str, optional
        Kernel name, default ``"cubic_spline"``.
    eos : {"tait", "linear"}, optional
        Equation of state, default ``"tait"``.
    exponent : float, optional
        Tait exponent ``γ`` (default 7, as for water); ignored (γ = 1) with ``"linear"``.
    viscosity : float, optional
        Monaghan's dimensionless ``α`` (default 0: no viscosity).
    viscosity_model : {"laminar", "artificial"}, optional
        ``"laminar"`` (default) applies ``Π_ij`` to every pair, which is smooth in
        ``(x, v)`` and equivalent to a kinematic viscosity ``ν = αhc/(2(d+2))``
        [3]_; ``"artificial"`` applies it to approaching pairs only [1]_, which
        has a kink at ``v_ij·x_ij = 0`` (a particle at rest sits on it; the
        Jacobians then take the inactive, undamped side).
    viscosity_beta : float, optional
        Monaghan's quadratic ``β`` (``"artificial"`` only), default 0.
    epsilon : float, optional
        The ``ε`` in ``μ_ij``'s denominator ``r² + εh²``, default 0.01.
    clamp_negative_pressure : bool, optional
        Replace ``p`` by ``max(p, 0)`` (no tension; the free-surface fix of
        several WCSPH codes). The force then has a kink at ``ρ = ρ0``.
    particles : array_like of int, shape (k,), optional
        The fluid particles (default: all). Others feel no SPH force.
    name : str, optional

    Notes
    -----
    With the summation density ``ρ_i = Σ_j m_j W_ij`` (self term included),
    ``P_i = p(ρ_i)/ρ_i²``, ``x_ij = x_i - x_j``, ``v_ij = v_i - v_j`` and
    ``∇_i W_ij = W'(r_ij) x_ij / r_ij``, the force on particle ``i`` is

    .. math::

        F_i = -\sum_j m_i m_j \left(P_i + P_j + Π_{ij}\right) ∇_i W_{ij},
        \qquad
        Π_{ij} = \frac{-α c μ_{ij} + β μ_{ij}^2}{\bar ρ_{ij}},\quad
        μ_{ij} = \frac{h\, v_{ij}·x_{ij}}{r_{ij}^2 + ε h^2},\quad
        \bar ρ_{ij} = \tfrac12(ρ_i + ρ_j),

    with ``c`` the sound speed at rest, ``c² = p'(ρ0)`` (constant, as in
    PySPH's WCSPH). Each pair contributes equal and opposite forces along
    ``x_ij``, so linear and angular momentum are conserved to round-off. The
    pressure part is ``-∂E/∂x`` with the internal energy
    ``E = Σ_i m_i u(ρ_i)``, ``u' = p/ρ²`` (:meth:`potential_energy`), so its
    position Jacobian is symmetric; the viscosity is dissipative.

    **Jacobians (analytic).** ``∂F/∂x`` has a direct pair part,
    ``-m_i m_j [S_ij Hess W_ij + ∇_i W_ij ⊗ ∂Π_ij/∂x_ij]`` with
    ``S_ij = P_i + P_j + Π_ij`` and ``Hess W = W'' e eᵀ + (W'/r)(I - e eᵀ)``,
    plus the density part ``C · ∂ρ/∂x`` through ``P'(ρ)`` and ``ρ̄``; it couples
    particles up to two supports (``4h``) apart. ``∂F/∂v`` comes from ``Π`` alone.

    **Evaluation cost.** The pairs come from a k-d tree *Verlet list*: the pairs
    closer than ``1.25 · 2h``, reused until a particle has moved ``0.11 · 2h``,
    filtered to the support at each call and kept in one canonical
    (first, second) order, so a force with a history returns, bit for bit, what a
    fresh one does. The pairs, kernel values and densities of the last state are
    memoized on its exact positions and masses, so :meth:`potential_energy` (the
    simulator's energy meter) and :meth:`evaluate` at the same state share one
    neighbour pass.

    References
    ----------
    .. [1] J. J. Monaghan, "Smoothed particle hydrodynamics", Annu. Rev. Astron.
       Astrophys. 30, 543-574 (1992) (pressure form, artificial viscosity).
    .. [2] J. J. Monaghan, "Simulating free surface flows with SPH", J. Comput.
       Phys. 110, 399-406 (1994) (Tait equation, weakly compressible SPH).
    .. [3] J. J. Monaghan, "Smoothed particle hydrodynamics", Rep. Prog. Phys. 68,
       1703-1759 (2005), §4 (viscosity ν = αhc/(2(d+2)) when applied to all pairs).
    .. [4] M. Becker and M. Teschner, "Weakly compressible SPH for free surface
       flows", Proc. ACM SIGGRAPH/Eurographics SCA, 209-217 (2007).
    """

    h: float
    rest_density: float
    stiffness: float
    kernel: str = "cubic_spline"
    eos: str = "tait"
    exponent: float = 7.0
    viscosity: float = 0.0
    viscosity_model: str = "laminar"
    viscosity_beta: float = 0.0
    epsilon: float = 0.01
    clamp_negative_pressure: bool = False
    particles: IntArray | None = None
    name: str = "sph"
    _memo: _Memo = field(default_factory=_Memo, init=False, repr=False, compare=False)

    def __copy__(self) -> SPHForce:
        # a copy gets its own (empty) cache, not a shared mutable one
        return dataclasses.replace(self)

    type_name: ClassVar[str] = "sph"

    def __post_init__(self) -> None:
        for field_name in ("h", "rest_density", "stiffness", "exponent", "epsilon"):
            object.__setattr__(self, field_name, _number(getattr(self, field_name), field_name))
        for field_name in ("viscosity", "viscosity_beta"):
            value = _number(getattr(self, field_name), field_name, allow_zero=True)
            object.__setattr__(self, field_name, value)
        low, high = H_RANGE
        if not low <= self.h <= high:
            raise InvalidParameterError(
                f"h must be in [{low:g}, {high:g}] (the kernel scales as h^-(d+2)), got {self.h:g}"
            )
        with np.errstate(all="ignore"):
            c2 = float(np.float64(self.exponent) * self.stiffness / self.rest_density)
            eps_h2 = float(np.float64(self.epsilon) * self.h * self.h)
        _representable("stiffness, rest_density and exponent", c2, "the squared sound speed γB/ρ0")
        _representable(f"epsilon = {self.epsilon:g}", eps_h2, "ε h²")
        with np.errstate(all="ignore"):
            damping = float(np.float64(self.viscosity) * math.sqrt(c2) * self.h)
        if not math.isfinite(damping):
            raise InvalidParameterError(
                f"viscosity = {self.viscosity:g} gives α c h = {damping:g}, beyond the float range"
            )
        check_choice(self.kernel, "kernel", KERNELS)
        check_choice(self.eos, "eos", EQUATIONS_OF_STATE)
        check_choice(self.viscosity_model, "viscosity_model", VISCOSITY_MODELS)
        if self.eos == "linear" and self.exponent != 1.0:
            object.__setattr__(self, "exponent", 1.0)
        if self.viscosity_model == "laminar" and self.viscosity_beta != 0.0:
            raise InvalidParameterError(
                "viscosity_beta applies only to viscosity_model='artificial'"
            )
        object.__setattr__(self, "clamp_negative_pressure", bool(self.clamp_negative_pressure))
        if self.particles is not None:
            idx = np.atleast_1d(np.asarray(self.particles))
            if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or np.any(idx < 0):
                raise InvalidParameterError("particles must be a list of particle indices >= 0")
            if np.unique(idx).size != idx.size:
                raise InvalidParameterError("particles lists a particle more than once")
            idx = np.array(idx, dtype=np.intp)
            idx.flags.writeable = False
            object.__setattr__(self, "particles", idx)

    # -- construction ------------------------------------------------------------------
    @classmethod
    def with_sound_speed(
        cls, h: float, rest_density: float, sound_speed: float, **options: Any
    ) -> SPHForce:
        """Build the force from the sound speed ``c`` instead of ``B``: ``B = ρ0 c²/γ``.

        Examples
        --------
        >>> f = SPHForce.with_sound_speed(0.1, 1000.0, 20.0, eos="linear")
        >>> f.stiffness, f.sound_speed
        (400000.0, 20.0)
        """
        eos = options.get("eos", "tait")
        gamma = 1.0 if eos == "linear" else _number(options.get("exponent", 7.0), "exponent")
        density0 = _number(rest_density, "rest_density")
        speed = _number(sound_speed, "sound_speed")
        stiffness = _stiffness_from_sound_speed(density0, speed, gamma)
        return cls(h=h, rest_density=density0, stiffness=stiffness, **options)

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """A perturbed lattice of water-like particles (h = 1.3 Δx), Tait or linear EOS with
        laminar viscosity, random velocities (for the generic tests of ``tests/test_forces.py``)."""
        spacing, count = 0.1, {1: 8, 2: 4, 3: 3}[dim]
        axes = np.meshgrid(*[np.arange(count) * spacing] * dim, indexing="ij")
        x = np.stack(axes, axis=-1).reshape(-1, dim)
        x = x + rng.normal(scale=0.02, size=x.shape)
        masses = 1000.0 * spacing**dim * rng.uniform(1.0, 1.2, x.shape[0])
        eos = "tait" if rng.random() < 0.5 else "linear"
        force = cls.with_sound_speed(
            1.3 * spacing, 1000.0, 10.0, eos=eos, viscosity=float(rng.uniform(0.1, 0.5))
        )
        return ForceExample(force, x, rng.standard_normal(x.shape), masses)

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> SPHForce:
        """Build from a ``[[forces]]`` table with ``type = "sph"``.

        Keys: ``h``, ``rest_density``, exactly one of ``stiffness`` / ``sound_speed``
        (required); ``kernel``, ``eos``, ``exponent``, ``viscosity``,
        ``viscosity_model``, ``viscosity_beta``, ``epsilon``,
        ``clamp_negative_pressure``, ``particles``, ``name`` (optional).
        """
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        h = cfg.take_float("h", positive=True)
        rest_density = cfg.take_float("rest_density", positive=True)
        kernel_name = cfg.take_str("kernel", "cubic_spline", choices=KERNELS)
        eos = cfg.take_str("eos", "tait", choices=EQUATIONS_OF_STATE)
        exponent = cfg.take_float("exponent", None, positive=True)
        if exponent is not None and eos == "linear" and exponent != 1.0:
            raise cfg.key_error(
                "exponent", f"must be 1 (or absent) with eos = 'linear', got {exponent:g}"
            )
        gamma = 1.0 if eos == "linear" else (7.0 if exponent is None else exponent)
        has_stiffness, has_sound_speed = cfg.has("stiffness"), cfg.has("sound_speed")
        stiffness = cfg.take_float("stiffness", None, positive=True)
        sound_speed = cfg.take_float("sound_speed", None, positive=True)
        if has_stiffness and has_sound_speed:
            raise cfg.key_error(
                "sound_speed", "conflicts with 'stiffness': give exactly one of them"
            )
        if stiffness is None and sound_speed is None:
            raise SceneError(f"{cfg.where}: missing required key 'stiffness' (or 'sound_speed')")
        if stiffness is None:
            try:
                stiffness = _stiffness_from_sound_speed(rest_density, sound_speed, gamma)
            except InvalidParameterError:
                raise cfg.key_error(
                    "sound_speed",
                    f"= {sound_speed:g} makes the stiffness ρ0 c²/γ overflow the float range",
                ) from None
        viscosity = cfg.take_float("viscosity", 0.0, nonnegative=True)
        model = cfg.take_str("viscosity_model", "laminar", choices=VISCOSITY_MODELS)
        beta = cfg.take_float("viscosity_beta", 0.0, nonnegative=True)
        if beta and model != "artificial":
            raise cfg.key_error(
                "viscosity_beta", "applies only with viscosity_model = 'artificial'"
            )
        epsilon = cfg.take_float("epsilon", 0.01, positive=True)
        clamp = cfg.take_bool("clamp_negative_pressure", False)
        particles = cfg.take_indices("particles", scene_info.n, (None,), None)
        if particles is not None:
            cfg.check_particle_set("particles", particles)
        cfg.finish()
        return cls(
            h=h,
            rest_density=rest_density,
            stiffness=stiffness,
            kernel=kernel_name,
            eos=eos,
            exponent=gamma,
            viscosity=viscosity,
            viscosity_model=model,
            viscosity_beta=beta,
            epsilon=epsilon,
            clamp_negative_pressure=clamp,
            particles=particles,
            name=name,
        )

    # -- derived parameters -----------------------------------------------------------
    @property
    def sound_speed(self) -> float:
        """Sound speed at rest, ``c = sqrt(p'(ρ0)) = sqrt(γB/ρ0)``."""
        return math.sqrt(self.exponent * self.stiffness / self.rest_density)

    def kinematic_viscosity(self, dim: int) -> float:
        """``ν = αhc/(2(d+2))``, the kinematic viscosity the ``"laminar"`` model represents.

        Monaghan (2005), §4; used for the viscous step limit ``dt ≲ 0.125 h²/ν``.
        """
        if dim not in (1, 2, 3):
            raise InvalidParameterError(f"dim must be 1, 2 or 3, got {dim!r}")
        return self.viscosity * self.h * self.sound_speed / (2.0 * (dim + 2))

    @property
    def conserves_momentum(self) -> bool:
        return True

    def pressure(self, density: ArrayLike) -> FloatArray:
        """Pressure from the equation of state, shape of ``density``."""
        return self._eos(np.asarray(density, dtype=float))[0]

    def densities(self, x: ArrayLike, masses: ArrayLike) -> FloatArray:
        """Summation densities of the fluid particles, shape (k,)."""
        x_arr, _, m_arr = self._check(x, np.zeros_like(np.asarray(x, dtype=float)), masses)
        xs, ms = self._fluid(x_arr), self._fluid(m_arr)
        return self._geometry(xs, ms, get_kernel(self.kernel, x_arr.shape[1])).density.copy()

    # -- the Force protocol ------------------------------------------------------------
    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        """Forces on all particles, shape (n, d) (zero on non-fluid particles)."""
        x, v, masses = self._check(x, v, masses)
        n, d = x.shape
        geo = self._geometry(self._fluid(x), self._fluid(masses), get_kernel(self.kernel, d))
        factors = self._force_factors(geo, n)
        # pair force on `first` = coefficient * x_ij (the pressure and viscosity terms share ∇W),
        # on `second` its opposite: one bincount over the (particle, component) targets of both
        coefficient = self._pair_coefficient(factors, self._fluid(v))
        weights = (factors.scatter_displacement * coefficient).ravel()
        out = np.bincount(factors.scatter_index, weights, minlength=n * d)
        # with no pairs at all bincount returns integers
        return out.astype(np.float64, copy=False).reshape(n, d)

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Analytic ``(∂F/∂x, ∂F/∂v)``, CSR of shape (n·d, n·d) (see the class Notes)."""
        x, v, masses = self._check(x, v, masses)
        st = self._pair_state(x, v, masses)
        self._check_jacobian_work(st)
        n, d = x.shape
        return assemble_jacobians(st, n, d, self.h)

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        """Internal energy ``E = Σ_i m_i u(ρ_i)`` with ``u' = p/ρ²``, ``u(ρ0) = 0``.

        Notes
        -----
        ``u(ρ) = (B/ρ0)[((ρ/ρ0)^{γ-1} - 1)/(γ-1) + ρ0/ρ - 1]`` (Tait), and
        ``(B/ρ0)[ln(ρ/ρ0) + ρ0/ρ - 1]`` for ``γ = 1``; with the clamp, ``u = 0``
        for ``ρ < ρ0``. Evaluated from ``δ = (ρ - ρ0)/ρ0`` with ``log1p``/``expm1``:
        the absolute error is ``O(ε|δ|) B/ρ0`` where ``u = O(δ²)``. The pressure
        force is ``-∂E/∂x``.
        """
        x, _, masses = self._check(x, np.zeros_like(np.asarray(x, dtype=float)), masses)
        idx = self._indices(x.shape[0])
        rho = self._geometry(
            self._fluid(x), self._fluid(masses), get_kernel(self.kernel, x.shape[1])
        ).density
        delta = (rho - self.rest_density) / self.rest_density
        gamma = self.exponent
        log_ratio = _log_density_ratio(rho, self.rest_density)
        with np.errstate(over="ignore"):
            if gamma == 1.0:
                compression = log_ratio
            else:
                compression = np.expm1((gamma - 1.0) * log_ratio) / (gamma - 1.0)
            # δ/(1 + δ) = (ρ − ρ0)/ρ, from ρ itself where 1 + δ has lost its digits
            near = delta >= -0.5
            ratio = np.where(
                near, delta / np.where(near, 1.0 + delta, 1.0), (rho - self.rest_density) / rho
            )
            u = (self.stiffness / self.rest_density) * (compression - ratio)
        self._check_finite(u, "the internal energy per mass u(ρ)", rho)
        if self.clamp_negative_pressure:
            u = np.where(rho < self.rest_density, 0.0, u)
        return float(np.sum(masses[idx] * u))

    def check_compatible(self, n: int, dim: int) -> None:
        """Raise if ``particles`` indexes beyond ``n`` (called when a scene is built)."""
        self._indices(n)

    # -- internals --------------------------------------------------------------------
    def _check(
        self, x: ArrayLike, v: ArrayLike, masses: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        x = as_finite_array(x, "x")
        v = as_finite_array(v, "v")
        masses = as_finite_array(masses, "masses")
        if x.ndim != 2 or x.shape[1] not in (1, 2, 3):
            raise InvalidParameterError(f"x must have shape (n, d) with d in 1..3, got {x.shape}")
        if v.shape != x.shape:
            raise InvalidParameterError(f"v must have the shape of x {x.shape}, got {v.shape}")
        if masses.shape != (x.shape[0],):
            raise InvalidParameterError(
                f"masses must have shape ({x.shape[0]},), got {masses.shape}"
            )
        idx = self._indices(x.shape[0])
        if np.any(masses[idx] <= 0):
            raise InvalidParameterError(
                f"SPH force {self.name!r}: fluid particle masses must be > 0"
            )
        return x, v, masses

    def _indices(self, n: int) -> IntArray:
        if self.particles is None:
            return np.arange(n, dtype=np.intp)
        if self.particles.size and int(self.particles.max()) >= n:
            raise InvalidParameterError(
                f"SPH force {self.name!r} references particle {int(self.particles.max())} "
                f"but there are {n}"
            )
        return self.particles

    def _fluid(self, array: FloatArray) -> FloatArray:
        """The rows of ``array`` that belong to the SPH particles (``array`` itself for all)."""
        return array if self.particles is None else array[self.particles]

    def _geometry(self, xs: FloatArray, ms: FloatArray, w: Kernel) -> _Geometry:
        """Pairs inside the support, ``W``, ``W'/r`` and the summation densities at ``xs``.

        Memoized on the exact positions and masses (one comparison of ``k d``
        numbers), so that the internal energy and the force at the same state
        share one neighbour pass (:func:`dampstab.sph._pairs.pair_geometry`).
        """
        return pair_geometry(self._memo, xs, ms, w, self.h, self.name)

    def _force_factors(self, geo: _Geometry, n: int) -> _ForceFactors:
        """The velocity-free factors of the pair force at ``geo`` (memoized with it)."""
        cached = self._memo.factors
        if cached is not None and cached.geometry is geo and cached.n == n:
            return cached
        rho = geo.density
        pressure_term = self._pressure_term(self._pressure(rho), rho)
        mm_over_r = -(geo.mass_product * geo.over_r)
        pressure = mm_over_r * (pressure_term.take(geo.first) + pressure_term.take(geo.second))
        h_over_denominator = self.h / (geo.distance * geo.distance + self.epsilon * self.h**2)
        inverse_mean_density = 2.0 / (rho.take(geo.first) + rho.take(geo.second))
        viscous = (mm_over_r * (-self.viscosity * self.sound_speed)) * (
            h_over_denominator * inverse_mean_density
        )
        if self.particles is None:
            gi, gj = geo.first, geo.second
        else:
            gi, gj = self.particles.take(geo.first), self.particles.take(geo.second)
        d = geo.displacement.shape[0]
        component = np.arange(d, dtype=np.intp)[:, None]
        scatter_index = np.concatenate([(gi * d + component).ravel(), (gj * d + component).ravel()])
        scatter_displacement = np.stack([geo.displacement, -geo.displacement])
        factors = _ForceFactors(
            geometry=geo,
            n=n,
            pressure=pressure,
            mm_over_r=mm_over_r,
            h_over_denominator=h_over_denominator,
            inverse_mean_density=inverse_mean_density,
            viscous=viscous,
            scatter_index=scatter_index,
            scatter_displacement=scatter_displacement,
        )
        self._memo.factors = factors
        return factors

    def _pair_coefficient(self, factors: _ForceFactors, vs: FloatArray) -> FloatArray:
        """``c_ij = -m_i m_j (P_i + P_j + Π_ij) W'/r``: the force on ``first`` is ``c_ij x_ij``."""
        if not (self.viscosity > 0 or self.viscosity_beta > 0):
            return factors.pressure
        geo = factors.geometry
        columns = np.ascontiguousarray(vs.T)
        vx = np.zeros(geo.first.size)
        for c in range(columns.shape[0]):
            relative = columns[c].take(geo.first) - columns[c].take(geo.second)
            vx += relative * geo.displacement[c]
        if self.viscosity_beta > 0:
            mu = vx * factors.h_over_denominator
            strength = (-self.viscosity * self.sound_speed + self.viscosity_beta * mu) * mu
            viscous_force = factors.mm_over_r * (strength * factors.inverse_mean_density)
        else:
            viscous_force = factors.viscous * vx
        if self.viscosity_model != "laminar":
            viscous_force = np.where(vx < 0, viscous_force, 0.0)  # approaching pairs only
        return factors.pressure + viscous_force

    def _pressure(self, rho: FloatArray) -> FloatArray:
        """``p(ρ)`` alone (the force evaluation's need), as :meth:`_eos` computes it."""
        if self.exponent != 1.0 or self.clamp_negative_pressure:
            return self._eos(rho)[0]
        return self.stiffness * ((rho - self.rest_density) / self.rest_density)

    def _eos(self, rho: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``p(ρ)`` and ``p'(ρ)``."""
        # δ = ρ/ρ0 - 1 from the exact difference ρ - ρ0: near ρ0, where p is small, (ρ/ρ0)^γ - 1
        # would lose every digit to cancellation; log1p/expm1 keep p to a few ulps
        delta = (rho - self.rest_density) / self.rest_density
        gamma = self.exponent
        if gamma == 1.0:
            p = self.stiffness * delta
            dp = np.full_like(rho, self.stiffness / self.rest_density)
        else:
            log_ratio = _log_density_ratio(rho, self.rest_density)
            with np.errstate(over="ignore"):
                p = self.stiffness * np.expm1(gamma * log_ratio)
                dp = (gamma * self.stiffness / self.rest_density) * np.exp(
                    (gamma - 1.0) * log_ratio
                )
        if self.clamp_negative_pressure:
            tension = p < 0
            p = np.where(tension, 0.0, p)
            dp = np.where(tension, 0.0, dp)
        return p, dp

    def _check_jacobian_work(self, st: _PairState) -> None:
        """Refuse a Jacobian of more than :data:`MAX_JACOBIAN_COUPLINGS` neighbour couplings."""
        k = st.density.size
        degree = np.bincount(st.first, minlength=k) + np.bincount(st.second, minlength=k)
        couplings = float(np.dot(degree.astype(float), degree))
        if couplings > MAX_JACOBIAN_COUPLINGS:
            raise InvalidParameterError(
                f"SPH force {self.name!r}: the Jacobian couples {couplings:.3g} neighbour pairs "
                f"(Σ n_i² over the {k} particles, up to {int(degree.max())} neighbours each), "
                f"more than the limit {MAX_JACOBIAN_COUPLINGS:.3g}: too many particles inside "
                "one support radius"
            )

    def _check_finite(self, values: FloatArray, what: str, rho: FloatArray) -> None:
        """Raise, naming the densities, where ``values`` (per particle) left the float range."""
        bad = ~np.isfinite(values)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise InvalidParameterError(
                f"SPH force {self.name!r}: {what} is not a finite float at the summation density "
                f"ρ = {rho[i]:.3g} (fluid particle {i}; rest_density {self.rest_density:g}): the "
                "masses, h and the stiffness give densities or pressures beyond the float range"
            )

    def _pressure_term(self, p: FloatArray, rho: FloatArray) -> FloatArray:
        """``P = p/ρ²`` as ``(p/ρ)/ρ`` (ρ² underflows before P overflows), checked finite."""
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            term = (p / rho) / rho
        self._check_finite(term, "p/ρ²", rho)
        return term

    def _pair_state(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> _PairState:
        n, d = x.shape
        w = get_kernel(self.kernel, d)
        idx = self._indices(n)
        xs, vs, ms = self._fluid(x), self._fluid(v), self._fluid(masses)
        geo = self._geometry(xs, ms, w)
        first, second = geo.first, geo.second
        displacement = geo.displacement.T  # (p, d)
        r = geo.distance
        _, _, second_derivative, over_r = w._evaluate(r, self.h)
        rho = geo.density
        p, dp = self._eos(rho)
        pressure_term = self._pressure_term(p, rho)
        with np.errstate(over="ignore", invalid="ignore"):
            pressure_term_derivative = (dp / rho) / rho - 2.0 * (pressure_term / rho)
        self._check_finite(pressure_term_derivative, "dP/dρ", rho)
        grad = over_r[:, None] * displacement
        relative_velocity = vs[first] - vs[second]
        vx = np.einsum("pk,pk->p", relative_velocity, displacement)
        denom = r**2 + self.epsilon * self.h**2
        pi = np.zeros_like(r)
        dpi_dmu = np.zeros_like(r)
        if self.viscosity > 0 or self.viscosity_beta > 0:
            mu = self.h * vx / denom
            rho_mean = 0.5 * (rho[first] + rho[second])
            active = (
                np.ones_like(r) if self.viscosity_model == "laminar" else (vx < 0).astype(float)
            )
            c = self.sound_speed
            pi = active * (-self.viscosity * c * mu + self.viscosity_beta * mu**2) / rho_mean
            dpi_dmu = active * (-self.viscosity * c + 2.0 * self.viscosity_beta * mu) / rho_mean
        return _PairState(
            index=idx,
            first=first,
            second=second,
            masses=ms,
            displacement=displacement,
            distance=r,
            w_second=second_derivative,
            w_over_r=over_r,
            grad=grad,
            density=rho,
            pressure_term=pressure_term,
            pressure_term_derivative=pressure_term_derivative,
            pi=pi,
            dpi_dmu=dpi_dmu,
            relative_velocity=relative_velocity,
            vx=vx,
            denom=denom,
        )


def _log_density_ratio(rho: FloatArray, rest_density: float) -> FloatArray:
    """``ln(ρ/ρ0)``: ``log1p(δ)`` near ``ρ0`` (no cancellation), ``log(ρ/ρ0)`` far below
    it, where ``δ = ρ/ρ0 − 1`` rounds to −1 for a tiny ρ (``log1p(−1) = −∞``)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        delta = (rho - rest_density) / rest_density
        far = np.log(rho / rest_density)
        return np.where(delta < -0.5, far, np.log1p(np.maximum(delta, -0.5)))


def _number(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """A finite real number > 0 (>= 0 with ``allow_zero``) as a float, or raise naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{name} must be a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out) or out < 0 or (out == 0 and not allow_zero):
        relation = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name} must be finite and {relation}, got {value!r}")
    return out
