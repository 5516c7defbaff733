"""Backward differentiation formulas (BDF2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from dampstab.integrators._base import (
    Integrator,
    _reference_system,
    register,
)
from dampstab.integrators._problem import solve_stage

# ---------------------------------------------------------------- BDF2 (k = 4)


@register
@dataclass(frozen=True)
class BDF2(Integrator):
    """The two-step backward differentiation formula.

    ``y₁ − 4/3 y₀ + 1/3 y₋₁ = 2/3 h f(y₁)`` on ``y = (x, v)``; the state is
    ``(x_n, v_n, x_{n−1}, v_{n−1})`` and G the 4×4 companion matrix.

    Notes
    -----
    With ``c = 2h/3`` and ``y = a(x₁, v₁)``:
    ``v₁ = (4v₀ − v₋₁)/3 + c y``, ``x₁ = (4x₀ − x₋₁)/3 + c(4v₀ − v₋₁)/3 + c² y``:
    the stage has ``cx = 4h²/9``, ``cv = 2h/3``.

    **Starter.** ``start`` takes one backward-Euler step ``(x₁ᴮᴱ, v₁ᴮᴱ, a₁ᴮᴱ)``
    and stores the ghost history ``x₋₁ = x₀ − h v₁ᴮᴱ``, ``v₋₁ = v₀ − h a₁ᴮᴱ``,
    for which the BDF2 formula's first step reproduces that backward-Euler step
    exactly (the equations have it as their solution). So the state returned is
    the state at ``t = 0`` and the first step is L-stable with local error
    ``O(h²)``, which keeps the global order 2.

    **A change of step** (:meth:`change_step`, as ``simulate(dt="auto")`` does) re-places the
    history at ``t_n − h'`` on the quadratic through ``y_{n−1}``, ``y_n`` and
    ``y'_n = (v_n, a(x_n, v_n))``, the interpolation approach to variable steps [2]_:
    its error ``O(h³)`` is that of one step, so the method stays second order. It is
    zero-stable while the step grows by less than √3 per step: with ``f = 0`` the step
    after a change ``h → ωh`` is ``y_{n+1} − y_n = (ω²/3)(y_n − y_{n−1})``, so
    ``max_step_growth = 1.5`` (a factor 0.75).

    References
    ----------
    .. [1] E. Hairer, G. Wanner, *Solving Ordinary Differential Equations II*,
       Springer, 1996, §V.1 (BDF2 is A-stable).
    .. [2] E. Hairer, S. P. Nørsett, G. Wanner, *Solving Ordinary Differential
       Equations I*, 2nd ed., Springer, 1993, §III.5 (variable step size multistep
       methods).
    """

    name: ClassVar[str] = "bdf2"
    description: ClassVar[str] = "two-step BDF (A-stable, order 2; backward-Euler starter)"
    order: ClassVar[int] = 2
    implicit: ClassVar[bool] = True
    state_size: ClassVar[int] = 4
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1, 0, 1)
    linear_solves: ClassVar[int] = 1
    #: A-stable (Dahlquist; Hairer & Wanner II, §V.1)
    unconditionally_stable: ClassVar[bool] = True
    #: ω²/3 = 0.75 < 1 for the re-placed history (Notes)
    max_step_growth: ClassVar[float] = 1.5

    def start(self, problem, x0, v0, h):
        y = solve_stage(problem, x0 + h * v0, v0, h * h, h, linearize_at=(x0, v0))
        v1 = v0 + h * y
        return (x0, v0, x0 - h * v1, v0 - h * y)

    def step(self, problem, state, h):
        x, v, x_old, v_old = state
        c = 2 * h / 3
        x_hist = (4 * x - x_old) / 3
        v_hist = (4 * v - v_old) / 3
        x_pred = x_hist + c * v_hist
        y = solve_stage(problem, x_pred, v_hist, c * c, c, linearize_at=(x, v))
        return (x_pred + (c * c) * y, v_hist + c * y, x, v)

    def change_step(self, problem, state, h_old, h_new):
        """The history at ``t_n − h_new``: with ``r = (h_new/h_old)²``,
        ``y₋₁ = y_n − h_new y'_n + r (y_{n−1} − y_n + h_old y'_n)`` (Notes)."""
        x, v, x_old, v_old = state
        a = problem.acceleration(x, v)
        r = (h_new / h_old) ** 2
        return (
            x,
            v,
            x - h_new * v + r * (x_old - x + h_old * v),
            v - h_new * a + r * (v_old - v + h_old * a),
        )

    def reference_amplification(self, h, a_x, a_v):
        """The companion matrix of ``y₁ = 4/3 y₀ − 1/3 y₋₁ + 2/3 hA y₁`` on
        ``(x_n, v_n, x_{n−1}, v_{n−1})`` (Hairer & Wanner II, §V.1)."""
        import sympy

        m = (sympy.eye(2) - sympy.Rational(2, 3) * h * _reference_system(a_x, a_v)).inv()
        return sympy.BlockMatrix(
            [[sympy.Rational(4, 3) * m, -sympy.Rational(1, 3) * m], [sympy.eye(2), sympy.zeros(2)]]
        ).as_explicit()

    def multistep_roots(
        self, z: NDArray[np.complex128]
    ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Principal and spurious roots of ``(3 − 2z)ζ² − 4ζ + 1 = 0`` for ``z = λh``.

        G's four eigenvalues are these two roots for each eigenvalue λ of A.
        The principal root ``(2 + √(1 + 2z))/(3 − 2z)`` (principal square root)
        continues ``e^{z}`` from ``z = 0`` along every ray except the negative
        real axis beyond ``z = −½``, where the two roots are a complex-conjugate
        pair and the one with positive imaginary part is called principal. The
        spurious root is ``1/((3 − 2z)·principal)`` (product of the roots).

        Kept as a closed form (with :meth:`multistep_increment`): from the
        eigenvalues of the derived G̃, four roots of ``I + O(z)``, the increment
        ``g − 1`` keeps only ~√eps at small steps
        (``test_bdf2_root_formulas_where_the_eigenvalues_of_g_lose_the_increment``).
        """
        z = np.asarray(z, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = np.sqrt(1 + 2 * z)
            root = np.where((root.real == 0) & (root.imag < 0), -root, root)
            principal = (2 + root) / (3 - 2 * z)
            # (3 − 2z)·principal = 2 + √(1 + 2z): no overflow of the product at huge z
            spurious = 1 / (2 + root)
        return principal, spurious

    def multistep_increment(self, z: NDArray[np.complex128]) -> NDArray[np.complex128]:
        """``principal − 1 = 2z(2 + r)/((1 + r)(3 − 2z))``, ``r = √(1 + 2z)``.

        From ``2z − 1 + r = 2z + 2z/(1 + r)``: no cancellation at small ``z``
        (``Re r ≥ 0`` on the principal branch, so ``1 + r ≠ 0``).
        """
        z = np.asarray(z, dtype=complex)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            root = np.sqrt(1 + 2 * z)
            root = np.where((root.real == 0) & (root.imag < 0), -root, root)
            near = 2 * z * (2 + root) / ((1 + root) * (3 - 2 * z))
            # away from z = 0 there is no cancellation (and the formula's products overflow)
            return np.where(np.abs(z) < 1, near, (2 + root) / (3 - 2 * z) - 1)
