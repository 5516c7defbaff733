"""External forces with constant Jacobians: uniform gravity and linear drag."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from dampstab._validation import InvalidParameterError

from ._base import (
    FloatArray,
    Force,
    ForceExample,
    SparseMatrix,
    _diagonal_matrix,
    _zero_matrix,
    random_state,
    register_force,
)
from ._config import ConfigTable, SceneInfo, _float_array, _frozen, _is_number, _short_repr

__all__ = ["Gravity", "LinearDrag"]


@register_force
@dataclass(frozen=True, eq=False, repr=False)
class Gravity(Force):
    """Uniform gravity ``F_i = m_i g``; both Jacobians are zero.

    Parameters
    ----------
    g : array_like, shape (d,)
        Acceleration of gravity (a scalar is accepted in 1-D).
    name : str, optional

    Examples
    --------
    >>> import numpy as np
    >>> Gravity([0.0, -9.81]).evaluate(np.zeros((2, 2)), np.zeros((2, 2)), np.array([1.0, 2.0]))
    array([[  0.  ,  -9.81],
           [  0.  , -19.62]])
    """

    g: FloatArray
    name: str = "gravity"
    type_name: ClassVar[str] = "gravity"

    def __post_init__(self) -> None:
        g = np.atleast_1d(_float_array(self.g, "g"))
        if g.ndim != 1 or not np.all(np.isfinite(g)):
            raise InvalidParameterError(f"g must be a finite vector, got {_short_repr(self.g)}")
        object.__setattr__(self, "g", _frozen(g))

    def check_compatible(self, n: int, dim: int) -> None:
        if dim != self.g.shape[0]:
            raise InvalidParameterError(
                f"g has {self.g.shape[0]} components but the scene is {dim}-D"
            )

    def _check_dim(self, x: FloatArray) -> None:
        self.check_compatible(*x.shape)

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        self._check_dim(x)
        return masses[:, None] * self.g[None, :]

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        size = x.size
        return _zero_matrix(size), _zero_matrix(size)

    @property
    def linear(self) -> bool:
        return True

    def potential_energy(self, x: FloatArray, masses: FloatArray) -> float:
        return float(-np.sum(masses * (x @ self.g)))

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # no damping: −∂F/∂v = 0

    def to_config(self) -> dict[str, Any]:
        return {"type": self.type_name, "name": self.name, "g": self.g.tolist()}

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """Random ``g`` on 4 particles of random masses."""
        return ForceExample(cls(rng.normal(scale=5.0, size=dim)), *random_state(rng, 4, dim))

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> Gravity:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        g_raw = cfg.take_raw("g")
        if scene_info.dim == 1 and _is_number(g_raw):
            g = np.array([cfg.check_float("g", g_raw)])
        else:
            g = cfg.check_array("g", g_raw, (scene_info.dim,))
        cfg.finish()
        return cls(g=g, name=name)


@register_force
@dataclass(frozen=True, eq=False, repr=False)
class LinearDrag(Force):
    """Linear drag ``F_i = −k_i v_i``.

    Parameters
    ----------
    k : float or array_like, shape (n,)
        Drag coefficient (≥ 0), one for all particles or one per particle.
    name : str, optional

    Notes
    -----
    ``∂F/∂x = 0`` and ``∂F/∂v = −diag(k_i ⊗ 1_d)``.
    """

    k: FloatArray | float
    name: str = "drag"
    type_name: ClassVar[str] = "drag"

    def __post_init__(self) -> None:
        k = _float_array(self.k, "k")
        if k.ndim > 1 or not np.all(np.isfinite(k)) or np.any(k < 0):
            raise InvalidParameterError(
                f"k must be finite and >= 0 (scalar or per particle), got {_short_repr(self.k)}"
            )
        object.__setattr__(self, "k", _frozen(k))

    def check_compatible(self, n: int, dim: int) -> None:
        k = np.asarray(self.k)
        if k.ndim == 1 and k.shape[0] != n:
            raise InvalidParameterError(
                f"k has {k.shape[0]} entries but the scene has {n} particles"
            )

    def _coefficients(self, n: int) -> FloatArray:
        self.check_compatible(n, 0)
        return np.broadcast_to(np.asarray(self.k), (n,))

    def evaluate(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> FloatArray:
        return -self._coefficients(v.shape[0])[:, None] * v

    def jacobians(
        self, x: FloatArray, v: FloatArray, masses: FloatArray
    ) -> tuple[SparseMatrix, SparseMatrix]:
        n, d = x.shape
        diagonal = -np.repeat(self._coefficients(n), d)
        return _zero_matrix(n * d), _diagonal_matrix(diagonal)

    def stiffness_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True

    def damping_is_semidefinite(self, x: FloatArray, v: FloatArray, masses: FloatArray) -> bool:
        return True  # −∂F/∂v = diag(c ⊗ 1_d), c ≥ 0

    @property
    def linear(self) -> bool:
        return True

    def to_config(self) -> dict[str, Any]:
        k = np.asarray(self.k)
        return {
            "type": self.type_name,
            "name": self.name,
            "k": k.item() if k.ndim == 0 else k.tolist(),
        }

    @classmethod
    def example(cls, rng: np.random.Generator, dim: int) -> ForceExample:
        """One coefficient for all 4 particles or one each (some zero), at random."""
        n = 4
        k = rng.uniform(0.0, 2.0, n) * (rng.random(n) < 0.8)
        return ForceExample(
            cls(k if rng.random() < 0.5 else float(k[0])), *random_state(rng, n, dim)
        )

    @classmethod
    def from_config(cls, table: Mapping[str, Any], *, scene_info: SceneInfo) -> LinearDrag:
        cfg = ConfigTable(table, scene_info.where)
        name = cfg.take_name(cls.type_name)
        k_raw = cfg.take_raw("k")
        if isinstance(k_raw, list):
            k: Any = cfg.check_array("k", k_raw, (scene_info.n,), nonnegative=True)
        else:
            k = cfg.check_float("k", k_raw, nonnegative=True)
        cfg.finish()
        return cls(k=k, name=name)
