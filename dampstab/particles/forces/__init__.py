"""Particle forces: small objects that return forces and their sparse Jacobians.

A scene's force is the sum of its force terms (PySPH-style accumulation, but
with explicit signatures). Every term is a :class:`Force`:

* ``evaluate(x, v, masses)`` returns the force on every particle, shape (n, d);
* ``jacobians(x, v, masses)`` returns the exact ``(∂F/∂x, ∂F/∂v)`` as
  ``scipy.sparse`` CSR matrices of shape (n·d, n·d), where row and column
  ``i·d + k`` is particle ``i``'s ``k``-th component;
* ``solver_jacobians(x, v, masses)`` returns the matrices an implicit solver
  should use in its Newton matrix -- the exact Jacobians unless the force
  deliberately approximates them (``Springs(clamp_compression=True)``).

Nothing is assembled until asked: evaluating forces never builds a Jacobian, and
the neighbour search of SPH is imported only when a scene uses ``type = "sph"``
(see :data:`FORCE_TYPES`).

To add a force type:

1. subclass :class:`Force` (a frozen dataclass with a ``name`` field is the
   house style) and set ``type_name``; implement :meth:`Force.evaluate` and
   :meth:`Force.jacobians`, vectorized (no Python loop per particle or pair);
   override :attr:`Force.linear`, :attr:`Force.conserves_momentum`,
   :meth:`Force.potential_energy` and the certificates
   :meth:`Force.stiffness_is_semidefinite` / :meth:`Force.damping_is_semidefinite`
   where they apply;
2. implement :meth:`Force.from_config`, reading the TOML table through a
   :class:`ConfigTable` so that wrong types, shapes and unknown keys give a
   :class:`~dampstab._validation.SceneError` naming the key and the file, and
   :meth:`Force.to_config`, its inverse;
3. implement the classmethod :meth:`Force.example` -- a small random valid
   instance and a state to check it at;
4. register it: decorate the class with :func:`register_force` (or register a
   lazy ``"module:Class"`` string for forces with heavy imports), which adds it to
   :data:`FORCE_TYPES`.

Nothing else: the generic tests in ``tests/test_forces.py`` iterate
:data:`FORCE_TYPES` and check every registered force on its own example
(Jacobians against central differences, momentum, ``F = −∇V`` with its own
:meth:`Force.potential_energy` as the reference, the certificates against
eigenvalues, constant Jacobians of ``linear`` forces, the scene-file round trip).

Modules: ``_base`` (the base class and the registry), ``_config`` (reading TOML
tables), ``_pairs`` (assembly of pair Jacobians),
:mod:`~dampstab.particles.forces.simple` (gravity, drag) and
:mod:`~dampstab.particles.forces.springs` (springs, anchors).

References
----------
.. [1] D. Baraff and A. Witkin, "Large steps in cloth simulation", Proc.
   SIGGRAPH 98, pp. 43-54, 1998. doi:10.1145/280814.280821
.. [2] K.-J. Choi and H.-S. Ko, "Stable but responsive cloth", ACM Trans. Graph.
   21(3) (Proc. SIGGRAPH 2002), pp. 604-611, 2002. doi:10.1145/566654.566624
"""

from __future__ import annotations

# (the private names are used by the scene loader and tests/test_assembly.py)
from ._base import FORCE_TYPES, Force, ForceExample, force_type, register_force
from ._config import ConfigTable, SceneInfo, _float_array, _short_repr  # noqa: F401
from ._pairs import (  # noqa: F401
    _assemble_on_pattern,
    _pair_pattern,
    _PairPattern,
    assemble_pair_blocks,
)
from .simple import Gravity, LinearDrag
from .springs import AnchorSprings, Springs

__all__ = [
    "FORCE_TYPES",
    "AnchorSprings",
    "ConfigTable",
    "Force",
    "ForceExample",
    "Gravity",
    "LinearDrag",
    "SceneInfo",
    "Springs",
    "assemble_pair_blocks",
    "force_type",
    "register_force",
]

register_force("dampstab.sph:SPHForce", type_name="sph")
