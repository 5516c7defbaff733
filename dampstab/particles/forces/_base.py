"""The :class:`Force` base class and the registry of force types (:data:`FORCE_TYPES`).

The extension contract is in the :mod:`dampstab.particles.forces` docstring.
"""

from __future__ import annotations

import abc
import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from dampstab._validation import InvalidParameterError, UnknownMethodError

from ._config import SceneInfo

__all__ = ["FORCE_TYPES", "Force", "ForceExample", "force_type", "register_force"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
SparseMatrix = sp.csr_matrix


def _zero_matrix(size: int) -> SparseMatrix:
    return sp.csr_matrix((size, size))


def _diagonal_matrix(diagonal: FloatArray) -> SparseMatrix:
    return sp.csr_matrix(sp.diags(diagonal, format="csr"))


@dataclass(frozen=True, eq=False)
class ForceExample:
    """A force and a state to check it at: what :meth:`Force.example` returns.

    Attributes
    ----------
    force : Force
        A small valid instance.
    x, v : ndarray, shape (n, d)
        Positions and velocities, away from the force's singular states.
    masses : ndarray, shape (n,)
        Particle masses (> 0).
    """

    force: Force
    x: FloatArray
    v: FloatArray
    masses: FloatArray

    def __iter__(self) -> Any:
        """``force, x, v, masses = example`` unpacks it."""
        return iter((self.force, self.x, self.v, self.masses))


def random_state(
    rng: np.random.Generator, n: int, dim: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Standard normal positions and velocities, shape (n, dim), and masses in [0.5, 2)."""
    return rng.standard_normal((n, dim)), rng.standard_normal((n, dim)), rng.uniform(0.5, 2.0, n)


class Force(abc.ABC):
    """A force on the particles of a scene: values and sparse Jacobians.

    Subclasses are frozen dataclasses holding their parameters, with a ``name``
    (the label of the entry, e.g. in "limited by"). The extension contract is in
    the :mod:`dampstab.particles.forces` docstring.

    Attributes
    ----------
    name : str
        The entry's name (unique within a scene).
    type_name : str
        The ``type`` of the entry in scene files (class-level).
    """

    name: str
    type_name: ClassVar[str] = ""

    @abc.abstractmethod
    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        """Forces on all particles.

        Parameters
        ----------
        x, v : ndarray, shape (n, d)
            Positions and velocities.
        masses : ndarray, shape (n,)
            Particle masses.

        Returns
        -------
        ndarray, shape (n, d)
        """

    @abc.abstractmethod
    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        """Exact Jacobians ``(∂F/∂x, ∂F/∂v)``, CSR matrices of shape (n·d, n·d)."""

    def solver_jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        """The Jacobians an implicit solver puts in its Newton matrix.

        The exact :meth:`jacobians` unless the force deliberately approximates
        them (e.g. clamped springs, which keep the Newton matrix definite).
        """
        return self.jacobians(x, v, masses)

    def check_compatible(self, n: int, dim: int) -> None:
        """Raise :class:`InvalidParameterError` if the force cannot act on n particles in dim-D.

        Called once when a :class:`~dampstab.particles.scene.Scene` is built, so
        an index out of range fails then, not in the middle of a run. The
        default accepts everything.
        """
        return None

    @property
    def linear(self) -> bool:
        """True if the force is affine in (x, v) everywhere (constant Jacobians)."""
        return False

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        """True only if ``−∂F/∂x`` is certainly symmetric positive semidefinite at (x, v).

        A cheap certificate that lets the sparse analysis skip its search for
        negative (ill-posed) stiffness, and -- when every term certifies it -- use
        ``−F_x`` as its own symmetric part (no transpose and sum). Its entries should
        then be symmetric bit for bit (``a_ij == a_ji``, as the built-in forces' are);
        symmetry to rounding only is a perturbation of that rounding, which the
        analysis's tolerance absorbs. ``False`` means "not certified", and is always a
        safe answer (the default).
        """
        return False

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        """True only if ``−∂F/∂v`` is certainly symmetric positive semidefinite at (x, v).

        With :meth:`stiffness_is_semidefinite` of every term, it lets the scene analysis
        prove a lower bound of the whole system's stable step at any size
        (:mod:`dampstab.particles._whole_system`). ``False`` is always safe (the default).
        """
        return False

    @property
    def conserves_momentum(self) -> bool:
        """True for internal forces: the forces on all particles sum to zero."""
        return False

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        """Potential energy ``V(x)`` of the force's position-dependent part (``F(x, 0) = −∇V``).

        Purely dissipative forces (drag) return 0.0, the default. A force whose
        position-dependent part has no potential must return ``nan``: the
        simulator then accounts its energy by the work it does.
        """
        return 0.0

    @classmethod
    @abc.abstractmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> Force:
        """Build the force from its ``[[forces]]`` table.

        Parameters
        ----------
        table : mapping
            The entry's keys without ``type``. The loader always sets ``name``
            (the given one, or a default derived from the type).
        scene_info : SceneInfo
            Particle count, dimension, positions, masses and the location
            ``where`` for error messages.

        Raises
        ------
        SceneError
            Naming the key and the file, for any wrong, missing or unknown key.
        """

    def to_config(self) -> dict[str, Any]:
        """The entry's ``[[forces]]`` table (``type``, ``name`` and its keys), for saving scenes.

        Raises
        ------
        NotImplementedError
            For force types that cannot be written back (the default).
        """
        raise NotImplementedError(f"{type(self).__name__} cannot be written to a scene file")

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """A small random valid instance of the force in ``dim``-D and a state to check it at.

        The generic tests (``tests/test_forces.py``) build it for every type in
        :data:`FORCE_TYPES`, in 1-, 2- and 3-D with several seeds, and check: the
        Jacobians against central differences; forces and Jacobian columns summing to
        zero if :attr:`conserves_momentum`; ``F(x, 0) = −∇V`` with the class's own
        :meth:`potential_energy` as the reference (unless it is ``nan``); the
        semidefiniteness certificates against eigenvalues; constant Jacobians if
        :attr:`linear`; and the round trip :meth:`to_config` → scene file → load (if the
        force can be written). Draw every random number from ``rng``, keep it small (a
        few particles: the checks are dense) and away from singular states
        (coincident particles, kinks of the force law).

        Parameters
        ----------
        rng : numpy.random.Generator
        dim : int
            1, 2 or 3.

        Raises
        ------
        NotImplementedError
            The default: :func:`register_force` refuses a class without its own.
        """
        raise NotImplementedError(f"{cls.__name__} has no example()")

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

#: ``type`` in scene files -> Force subclass, or a lazy ``"module:Class"`` reference
#: (imported only when a scene uses it, so SPH's neighbour search costs nothing otherwise).
#: Filled by :func:`register_force`; the scene loader, the docs and the generic tests
#: (``tests/test_forces.py``) all read it.
FORCE_TYPES: dict[str, type[Force] | str] = {}

_ForceClass = TypeVar("_ForceClass", bound=type[Force])


def register_force(force: _ForceClass, *, type_name: str | None = None) -> _ForceClass:
    """Register a :class:`Force` subclass as its ``type_name`` (usable as a class decorator).

    Parameters
    ----------
    force : type or str
        A Force subclass, or a lazy ``"module:Class"`` reference (then ``type_name`` is
        required), imported by :func:`force_type` on first use.
    type_name : str, optional
        The ``type`` in scene files; a class must leave it out or give its own
        ``type_name``.

    Returns
    -------
    The ``force`` given (so that ``@register_force`` leaves the class unchanged).

    Raises
    ------
    InvalidParameterError
        If ``force`` is not a Force subclass with a ``type_name``, or the name is
        already registered to another entry.
    """
    if isinstance(force, str):
        module_name, colon, class_name = force.partition(":")
        if not (module_name and colon and class_name) or not type_name:
            raise InvalidParameterError(
                f"a lazy force must be 'module:Class' with a type_name, got {force!r}"
            )
        name = type_name
    else:
        if not (isinstance(force, type) and issubclass(force, Force)):
            raise InvalidParameterError(f"force must be a Force subclass, got {force!r}")
        name = force.type_name
        if not name or not isinstance(name, str):
            raise InvalidParameterError(f"{force.__name__}.type_name must be a non-empty string")
        if getattr(force.example, "__func__", None) is Force.example.__func__:
            raise InvalidParameterError(
                f"{force.__name__} must implement the classmethod example(rng, dim): the "
                "generic tests check every registered force on it"
            )
        if type_name is not None and type_name != name:
            raise InvalidParameterError(
                f"type_name {type_name!r} differs from {force.__name__}.type_name {name!r}"
            )
    existing = FORCE_TYPES.get(name)
    if existing is not None and existing is not force:
        raise InvalidParameterError(f"force type {name!r} is already registered to {existing!r}")
    FORCE_TYPES[name] = force
    return force


def force_type(type_name: str) -> type[Force]:
    """The Force subclass registered as ``type_name`` (importing a lazy entry on first use).

    Raises
    ------
    UnknownMethodError
        If ``type_name`` is not registered.
    """
    if type_name not in FORCE_TYPES:
        raise UnknownMethodError(
            f"unknown force type {type_name!r}; choose one of: {', '.join(sorted(FORCE_TYPES))}"
        )
    entry = FORCE_TYPES[type_name]
    if isinstance(entry, str):
        module_name, _, class_name = entry.partition(":")
        entry = getattr(importlib.import_module(module_name), class_name)
        FORCE_TYPES[type_name] = entry
    return entry
