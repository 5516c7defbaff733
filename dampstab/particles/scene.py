"""Scenes: particles (masses, positions, velocities, pins), their forces, and the TOML loader.

A :class:`Scene` is immutable. Its force and Jacobians are the sums of its
force terms' (:mod:`dampstab.particles.forces`), evaluated at the initial state
unless a state is given. Pinned particles are excluded from the dynamics: the
free degrees of freedom are :attr:`Scene.free_dofs`, and :meth:`Scene.problem`
returns the :class:`~dampstab.particles.problem.SceneProblem` adapter that the
integrators step (acceleration and the implicit solve over the free dofs, as flat
vectors; in :mod:`dampstab.particles.problem`).

Scene file schema (TOML, read with :mod:`tomllib`)::

    dimension = 2                      # 1, 2 or 3

    [particles]
    mass = 1.0                         # a scalar, or a list of n masses (> 0)
    positions = [[0, 0], [1, 0]]       # n × dimension (in 1-D also a flat list)
    velocities = [[0, 0], [0, 1]]      # optional, n × dimension (zero by default)
    fixed = [0]                        # optional: indices of pinned particles

    [[forces]]                         # one table per force term
    type = "springs"                   # gravity | drag | springs | anchor | sph
    name = "chain"                     # optional, unique; default: the type
    pairs = [[0, 1]]
    k = 100.0
    c = 0.5                            # optional (0)
    rest_length = 1.0                  # optional: scalar or per spring (initial distance)
    clamp_compression = false          # optional

    [integrator]                       # optional
    method = "symplectic_euler"
    dt = 1e-3
    duration = 1.0

    [mesh]                             # instead of [particles]: a mesh's vertices and edges
    file = "cloth.obj"                 # relative to this file; see dampstab.particles.mesh
    k = 100.0                          # and c, density or mass, thickness, bending, fixed
    density = 0.2                      # (the keys of from_mesh); dimension: the mesh's

Force keys: ``gravity``: ``g``; ``drag``: ``k``; ``springs``: ``pairs``, ``k``,
``c``, ``rest_length``, ``clamp_compression``; ``anchor``: ``particles``,
``point``, ``k``, ``c``. Every error (unknown or missing key, wrong type or
shape, index out of range, non-positive mass, NaN/inf, duplicate spring, zero
length spring, moving pinned particle, duplicate names) is a
:class:`~dampstab._validation.SceneError` naming the file and the key.
"""

from __future__ import annotations

import hashlib
import os
import weakref
from collections import OrderedDict
from collections.abc import Hashable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from dampstab._io import (
    atomic_write_text,
)
from dampstab._validation import InvalidParameterError
from dampstab.particles import _assembly
from dampstab.particles._scene_file import _compact_masses, _toml_value
from dampstab.particles.analysis import SceneAnalysis, analyze_scene, scene_stable_step
from dampstab.particles.forces import (
    Force,
    _float_array,
    _short_repr,
)
from dampstab.particles.problem import SceneProblem

__all__ = ["IntegratorSettings", "Scene", "SceneProblem"]

FloatArray = NDArray[np.float64]


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    out = np.array(arr, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class IntegratorSettings:
    """A scene's suggested time stepping (the ``[integrator]`` table); any field may be None.

    Attributes
    ----------
    method : str or None
        An integrator registry name.
    dt : float or None
        Time step (> 0).
    duration : float or None
        Simulated time (> 0).
    """

    method: str | None = None
    dt: float | None = None
    duration: float | None = None

    def __post_init__(self) -> None:
        for key in ("dt", "duration"):
            value = getattr(self, key)
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise InvalidParameterError(
                    f"integrator {key} must be finite and > 0, got {_short_repr(value)}"
                )


@dataclass(frozen=True, eq=False)
class Scene:
    """Particles and the forces acting on them.

    Parameters
    ----------
    positions : array_like, shape (n, d)
        Initial positions, d = 1, 2 or 3.
    masses : float or array_like, shape (n,)
        Masses (> 0).
    force_terms : sequence of Force
        The force entries (names must be unique).
    velocities : array_like, shape (n, d), optional
        Initial velocities (zero by default; zero on pinned particles).
    fixed : array_like, optional
        Pinned particles: a boolean mask of shape (n,) or a list of indices.
    integrator : IntegratorSettings, optional
    source : str or Path, optional
        Where the scene came from (a file), for messages.

    Attributes
    ----------
    positions, velocities : ndarray, shape (n, d)
    masses : ndarray, shape (n,)
    fixed : ndarray of bool, shape (n,)
    force_terms : tuple of Force

    Notes
    -----
    The equations of motion over the free degrees of freedom are
    ``M x'' = F(x, v)``, with ``M = diag(m ⊗ 1_d)``; the pinned coordinates keep
    their initial positions and zero velocity.

    Examples
    --------
    >>> import numpy as np
    >>> from dampstab.particles.forces import Springs
    >>> x = np.array([[0.0], [1.0], [2.0]])
    >>> scene = Scene(x, 1.0, [Springs.at_rest(x, [[0, 1], [1, 2]], k=4.0)], fixed=[0, 2])
    >>> scene.free_dofs
    array([1])
    >>> scene.jacobians()[0].toarray()[1]
    array([ 4., -8.,  4.])
    """

    positions: FloatArray
    masses: FloatArray
    force_terms: tuple[Force, ...] = ()
    velocities: FloatArray | None = None
    fixed: NDArray[np.bool_] | None = None
    integrator: IntegratorSettings | None = None
    source: str | None = None
    _free_dofs: NDArray[np.intp] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        x = _float_array(self.positions, "positions")
        if x.ndim != 2 or x.shape[1] not in (1, 2, 3) or x.shape[0] == 0:
            raise InvalidParameterError(
                f"positions must have shape (n, d) with n >= 1 and d in 1..3, got {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise InvalidParameterError("positions must be finite")
        n, d = x.shape
        m = _float_array(self.masses, "masses")
        if m.ndim == 0:
            m = np.full(n, float(m))
        if m.shape != (n,):
            raise InvalidParameterError(
                f"masses must be a scalar or have shape ({n},), got {m.shape}"
            )
        if not np.all(np.isfinite(m)) or np.any(m <= 0):
            bad = int(np.flatnonzero(~(np.isfinite(m) & (m > 0)))[0])
            raise InvalidParameterError(
                f"masses must be finite and > 0, got {m[bad]} at index {bad}"
            )
        if self.velocities is None:
            v = np.zeros_like(x)
        else:
            v = _float_array(self.velocities, "velocities")
            if v.shape != x.shape or not np.all(np.isfinite(v)):
                raise InvalidParameterError(
                    f"velocities must be finite with shape {x.shape}, got {v.shape}"
                )
        fixed = _fixed_mask(self.fixed, n)
        if np.any(v[fixed] != 0):
            i = int(np.flatnonzero(np.any(v != 0, axis=1) & fixed)[0])
            raise InvalidParameterError(f"pinned particle {i} has a non-zero velocity")
        terms = tuple(self.force_terms)
        names: set[str] = set()
        for term in terms:
            if not isinstance(term, Force):
                raise InvalidParameterError(
                    f"force_terms must be Force objects, got {type(term).__name__}"
                )
            if term.name in names:
                raise InvalidParameterError(f"two force terms are named {term.name!r}")
            names.add(term.name)
        object.__setattr__(self, "positions", _readonly(x))
        object.__setattr__(self, "masses", _readonly(m))
        object.__setattr__(self, "velocities", _readonly(v))
        object.__setattr__(self, "fixed", _readonly(fixed))
        object.__setattr__(self, "force_terms", terms)
        if self.source is not None:
            object.__setattr__(self, "source", str(self.source))
        free_particles = ~fixed
        dofs = (np.flatnonzero(free_particles)[:, None] * d + np.arange(d)[None, :]).ravel()
        object.__setattr__(self, "_free_dofs", _readonly(dofs.astype(np.intp)))
        # catch indices out of range and dimension mismatches now, not mid-run
        for term in terms:
            term.check_compatible(n, d)

    # -- sizes and bookkeeping -------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        return int(self.positions.shape[0])

    @property
    def dimension(self) -> int:
        return int(self.positions.shape[1])

    @property
    def free_dofs(self) -> NDArray[np.intp]:
        """Indices of the free (unpinned) coordinates in the flat (n·d,) vector, ascending."""
        return self._free_dofs

    @property
    def mass_vector(self) -> FloatArray:
        """Masses per coordinate, shape (n·d,): ``m_i`` repeated ``d`` times."""
        return np.repeat(self.masses, self.dimension)

    @property
    def linear(self) -> bool:
        """True if every force term is affine in (x, v): one Newton iteration is exact."""
        return all(term.linear for term in self.force_terms)

    def force_term(self, name: str) -> Force:
        """The force entry called ``name``."""
        for term in self.force_terms:
            if term.name == name:
                return term
        raise KeyError(
            f"no force term named {name!r}; terms: {', '.join(t.name for t in self.force_terms)}"
        )

    def replace(self, **changes: Any) -> Scene:
        """A copy with some fields replaced (e.g. ``positions=``, ``force_terms=``)."""
        return replace(self, **changes)

    def _state(self, x: ArrayLike | None, v: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
        shape = self.positions.shape
        xs = self.positions if x is None else _float_array(x, "x")
        vs = self.velocities if v is None else _float_array(v, "v")
        for name, value in (("x", xs), ("v", vs)):
            if value.shape != shape:
                raise InvalidParameterError(f"{name} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise InvalidParameterError(f"{name} must be finite")
        return xs, vs

    # -- forces and Jacobians ---------------------------------------------------------------

    def forces(self, x: ArrayLike | None = None, v: ArrayLike | None = None) -> FloatArray:
        """Total force on every particle (pinned ones included), shape (n, d).

        Parameters
        ----------
        x, v : array_like, shape (n, d), optional
            State; the scene's initial state by default.

        Raises
        ------
        InvalidParameterError
            If ``x`` or ``v`` is not finite or has the wrong shape, or a force
            overflows the float range at this (finite) state, naming the term.
        """
        xs, vs = self._state(x, v)
        return self._forces_at(xs, vs)

    def _forces_at(self, xs: FloatArray, vs: FloatArray) -> FloatArray:
        # Unvalidated state (the integrators' stage states, which may have overflowed: the
        # caller detects that). From a finite state, an overflow is reported as the error
        # it is, naming the term -- never as a warning or a silent inf.
        check = bool(np.all(np.isfinite(xs)) and np.all(np.isfinite(vs)))
        total = np.zeros(self.positions.shape)
        with np.errstate(over="ignore", invalid="ignore"):
            for term in self.force_terms:
                contribution = term.evaluate(xs, vs, self.masses)
                if check:
                    _require_finite(contribution, f"force {term.name!r}")
                total += contribution
        return _require_finite(total, "the total force") if check else total

    def jacobians(
        self, x: ArrayLike | None = None, v: ArrayLike | None = None
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Exact ``(F_x, F_v) = (∂F/∂x, ∂F/∂v)``, CSR of shape (n·d, n·d), summed over terms.

        Raises :class:`InvalidParameterError` for a non-finite state, or where an
        entry overflows the float range (naming the term), as :meth:`forces` does.
        """
        xs, vs = self._state(x, v)
        return self._jacobians_at(xs, vs)

    def _jacobians_at(
        self, xs: FloatArray, vs: FloatArray, *, solver: bool = False
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        # unvalidated state, as in _forces_at
        check = bool(np.all(np.isfinite(xs)) and np.all(np.isfinite(vs)))
        return _sum_jacobians(
            (
                _term_jacobians(term, xs, vs, self.masses, solver=solver, check=check)
                for term in self.force_terms
            ),
            self.positions.size,
            check=check,
        )

    def solver_jacobians(
        self, x: ArrayLike | None = None, v: ArrayLike | None = None
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """The Jacobians implicit solvers use (clamped springs' approximation included)."""
        xs, vs = self._state(x, v)
        return self._jacobians_at(xs, vs, solver=True)

    def force_jacobians(
        self, x: ArrayLike | None = None, v: ArrayLike | None = None
    ) -> dict[str, tuple[sp.csr_matrix, sp.csr_matrix]]:
        """Exact ``(F_x, F_v)`` of each force term, keyed by the term's name (in scene order)."""
        xs, vs = self._state(x, v)
        result = {}
        for term in self.force_terms:
            f_x, f_v = _term_jacobians(term, xs, vs, self.masses)
            result[term.name] = (_assembly.as_csr(f_x), _assembly.as_csr(f_v))
        return result

    # -- energy and momentum ----------------------------------------------------------------

    def kinetic_energy(self, v: ArrayLike | None = None) -> float:
        _, vs = self._state(None, v)
        with np.errstate(over="ignore"):  # beyond the float range: inf
            return float(0.5 * np.sum(self.masses[:, None] * vs * vs))

    def potential_energy(self, x: ArrayLike | None = None) -> float:
        """Sum of the force terms' potential energies (NaN if a term has none)."""
        xs, _ = self._state(x, None)
        with np.errstate(over="ignore", invalid="ignore"):  # beyond the float range: inf
            return float(sum(term.potential_energy(xs, self.masses) for term in self.force_terms))

    def energy(self, x: ArrayLike | None = None, v: ArrayLike | None = None) -> float:
        """Kinetic plus potential energy."""
        return self.kinetic_energy(v) + self.potential_energy(x)

    def momentum(self, v: ArrayLike | None = None) -> FloatArray:
        """Total linear momentum ``Σ m_i v_i``, shape (d,)."""
        _, vs = self._state(None, v)
        return self.masses @ vs

    # -- saving -----------------------------------------------------------------------------

    def to_toml(self) -> str:
        """The scene as a scene file (TOML text) that :func:`load_scene` reads back exactly.

        Raises
        ------
        NotImplementedError
            If a force term cannot be written (:meth:`Force.to_config`).
        """
        lines = [f"dimension = {self.dimension}", "", "[particles]"]
        lines.append(f"mass = {_toml_value(_compact_masses(self.masses))}")
        lines.append(f"positions = {_toml_value(self.positions.tolist())}")
        if np.any(self.velocities != 0):
            lines.append(f"velocities = {_toml_value(self.velocities.tolist())}")
        if self.fixed.any():
            lines.append(f"fixed = {_toml_value(np.flatnonzero(self.fixed).tolist())}")
        for term in self.force_terms:
            lines += ["", "[[forces]]"]
            lines += [f"{key} = {_toml_value(value)}" for key, value in term.to_config().items()]
        if self.integrator is not None:
            settings = {k: getattr(self.integrator, k) for k in ("method", "dt", "duration")}
            if any(value is not None for value in settings.values()):
                lines += ["", "[integrator]"]
                lines += [f"{k} = {_toml_value(v)}" for k, v in settings.items() if v is not None]
        return "\n".join(lines) + "\n"

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`to_toml` to ``path`` (atomically; only as a regular file).

        Raises
        ------
        dampstab._io.OutputPathError
            If ``path`` is a device, FIFO, socket or directory (or a link to one).
        """
        atomic_write_text(path, self.to_toml())

    # -- analysis and simulation ------------------------------------------------------------

    def problem(self) -> SceneProblem:
        """The integrator problem over the free dofs (see :class:`SceneProblem`)."""
        return SceneProblem(self)

    def analyze(
        self, x: ArrayLike | None = None, v: ArrayLike | None = None, **options: Any
    ) -> SceneAnalysis:
        """Modes, regimes, stable steps and the limiting force; see
        :func:`dampstab.particles.analysis.analyze_scene` for the options.

        The result is cached per scene (the scene is immutable, and so is the
        result): asking again for the same state and options returns the same
        :class:`SceneAnalysis` without a new eigen-solve. The cache keeps the
        last ``ANALYSIS_CACHE_SIZE`` results of each scene and goes with the
        scene.
        """
        xs, vs = self._state(x, v)
        key = _analysis_key(xs, vs, options)
        cached = _ANALYSIS_CACHE.setdefault(self, OrderedDict()) if key is not None else None
        if cached is not None and key in cached:
            cached.move_to_end(key)
            return cached[key]
        result = analyze_scene(self, xs, vs, **options)
        if cached is not None:
            cached[key] = result
            while len(cached) > ANALYSIS_CACHE_SIZE:
                cached.popitem(last=False)
        return result

    def stable_step(
        self, method: str, x: ArrayLike | None = None, v: ArrayLike | None = None, **params: Any
    ) -> float:
        """Largest step of ``method`` proven stable (``inf`` if unconditionally stable).

        ``params`` are the integrator's parameters (e.g. Newmark's ``beta``). The
        step is that of :func:`dampstab.particles.analysis.scene_stable_step`: from
        one Lanczos run when it proves the step to 1e-6 (spring networks, cloths:
        the cost of an eigsh call), else from the complete :meth:`analyze`. Both
        analyses are cached, so asking for several methods, or parameters, costs
        no new eigen-solve; :meth:`analyze` has every mode and each step's kind.

        Examples
        --------
        >>> from dampstab.particles import chain
        >>> scene = chain(5, k=1.0)
        >>> scene.stable_step("verlet") == scene.stable_step("symplectic_euler")
        True
        """
        return scene_stable_step(self, method, x, v, **params)


#: Analyses kept per scene by :meth:`Scene.analyze` (least recently used dropped first).
ANALYSIS_CACHE_SIZE: int = 4
# scene -> {(state, options) key: SceneAnalysis}; weak, so a scene's analyses go with it
_ANALYSIS_CACHE: weakref.WeakKeyDictionary[Scene, OrderedDict[Hashable, SceneAnalysis]] = (
    weakref.WeakKeyDictionary()
)


def _analysis_key(x: FloatArray, v: FloatArray, options: Mapping[str, Any]) -> Hashable | None:
    """A hashable key of a state and analysis options, or None if an option is unhashable.

    The state enters by a digest of its bytes (``x`` and ``v`` of 10⁶ particles
    hash in milliseconds; the analysis takes seconds).
    """

    def digest(array: FloatArray) -> tuple[tuple[int, ...], bytes]:
        data = np.ascontiguousarray(array, dtype=float)
        return data.shape, hashlib.blake2b(data.tobytes(), digest_size=16).digest()

    def frozen(value: Any) -> Hashable:
        if isinstance(value, Mapping):
            return ("mapping", tuple(sorted((str(k), frozen(v)) for k, v in value.items())))
        if isinstance(value, (list, tuple)):
            return ("sequence", tuple(frozen(item) for item in value))
        if isinstance(value, np.ndarray):
            return ("array", *digest(value))
        hash(value)  # TypeError for anything else unhashable
        return (type(value).__name__, value)

    try:
        return digest(x), digest(v), frozen(dict(options))
    except TypeError:
        return None


def _require_finite(values: NDArray[Any], subject: str) -> NDArray[Any]:
    """``values`` if all finite (from a finite state): else the magnitudes overflowed."""
    if not np.all(np.isfinite(values)):
        raise InvalidParameterError(
            f"{subject} overflows the float range at this state: the scene's magnitudes "
            "(masses, stiffnesses, lengths, velocities) are too large"
        )
    return values


def _term_jacobians(
    term: Force,
    x: FloatArray,
    v: FloatArray,
    masses: FloatArray,
    *,
    solver: bool = False,
    check: bool = True,
) -> tuple[Any, Any]:
    """A term's (exact or solver) Jacobians; from a finite state an overflow is an error."""
    with np.errstate(over="ignore", invalid="ignore"):
        pair = (term.solver_jacobians if solver else term.jacobians)(x, v, masses)
    if check:
        for matrix, which in zip(pair, ("F_x", "F_v"), strict=True):
            data = matrix.data if sp.issparse(matrix) else np.asarray(matrix)
            _require_finite(data, f"{which} of force {term.name!r}")
    return pair


def _sum_jacobians(
    pairs: Iterable[tuple[Any, Any]], size: int, *, check: bool = True
) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    f_x = sp.csr_matrix((size, size))
    f_v = sp.csr_matrix((size, size))
    with np.errstate(over="ignore", invalid="ignore"):
        for jx, jv in pairs:
            f_x = f_x + jx
            f_v = f_v + jv
    if check:
        _require_finite(f_x.data, "the total F_x")
        _require_finite(f_v.data, "the total F_v")
    return sp.csr_matrix(f_x), sp.csr_matrix(f_v)


def _fixed_mask(fixed: ArrayLike | None, n: int) -> NDArray[np.bool_]:
    if fixed is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(fixed)
    if arr.dtype == bool:
        if arr.shape != (n,):
            raise InvalidParameterError(f"fixed as a mask must have shape ({n},), got {arr.shape}")
        return arr.copy()
    arr = arr.reshape(-1)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise InvalidParameterError("fixed must be a boolean mask or a list of particle indices")
    if arr.size and (arr.min() < 0 or arr.max() >= n):
        raise InvalidParameterError(f"fixed indices must be in 0..{n - 1}")
    if np.unique(arr).size != arr.size:
        raise InvalidParameterError("fixed lists a particle more than once")
    mask = np.zeros(n, dtype=bool)
    mask[arr.astype(np.intp)] = True
    return mask
