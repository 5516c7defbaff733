"""The analytic Jacobians of the SPH force, assembled from its pair state.

:meth:`SPHForce.jacobians <dampstab.sph.force.SPHForce.jacobians>` computes the
:class:`_PairState` (the pairs, kernel derivatives, densities, pressure terms and
viscosity factors) and :func:`assemble_jacobians` turns it into the sparse
``∂F/∂x`` (the direct pair part plus the density chain) and ``∂F/∂v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..particles.forces import assemble_pair_blocks

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


@dataclass(frozen=True)
class _PairState:
    """Everything evaluate() and jacobians() share, on the SPH particles (local indices)."""

    index: IntArray  # global index of each SPH particle
    first: IntArray  # local indices of the unordered pairs, first < second
    second: IntArray
    masses: FloatArray
    displacement: FloatArray  # x_first - x_second, (p, d)
    distance: FloatArray
    w_second: FloatArray  # W''(r)
    w_over_r: FloatArray  # W'(r)/r
    grad: FloatArray  # ∇_first W(x_first - x_second), (p, d)
    density: FloatArray
    pressure_term: FloatArray  # P = p/ρ²
    pressure_term_derivative: FloatArray  # dP/dρ
    pi: FloatArray  # Π_ij
    dpi_dmu: FloatArray  # ∂Π/∂μ (0 where inactive)
    relative_velocity: FloatArray  # v_first - v_second
    vx: FloatArray  # v_ij · x_ij
    denom: FloatArray  # r² + ε h²


def assemble_jacobians(
    st: _PairState, n: int, d: int, h: float
) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Analytic ``(∂F/∂x, ∂F/∂v)`` of the pair state, CSR of shape (n·d, n·d).

    ``n`` particles in ``d`` dimensions; ``h`` the smoothing length. See the Notes of
    :class:`~dampstab.sph.force.SPHForce` for the terms.
    """
    gi, gj = st.index[st.first], st.index[st.second]
    mm = st.masses[st.first] * st.masses[st.second]
    r = st.distance
    e = np.divide(
        st.displacement, r[:, None], out=np.zeros_like(st.displacement), where=r[:, None] > 0
    )
    ee = e[:, :, None] * e[:, None, :]
    eye = np.eye(d)[None, :, :]
    hess = st.w_second[:, None, None] * ee + st.w_over_r[:, None, None] * (eye - ee)
    total = st.pressure_term[st.first] + st.pressure_term[st.second] + st.pi
    dpi_dx = (st.dpi_dmu * h)[:, None] * (
        st.relative_velocity / st.denom[:, None]
        - (2.0 * st.vx / st.denom**2)[:, None] * st.displacement
    )
    dpi_dv = (st.dpi_dmu * h / st.denom)[:, None] * st.displacement
    # ∂(force on first)/∂x_ij holding the densities fixed
    direct = -mm[:, None, None] * (
        total[:, None, None] * hess + st.grad[:, :, None] * dpi_dx[:, None, :]
    )
    # assemble_pair_blocks takes B = ∂f/∂(x_second - x_first) = -∂f/∂x_ij
    f_x = assemble_pair_blocks(gi, gj, -direct, n)
    if st.dpi_dmu.any():
        by_velocity = -mm[:, None, None] * (st.grad[:, :, None] * dpi_dv[:, None, :])
        f_v = assemble_pair_blocks(gi, gj, -by_velocity, n)
    else:
        f_v = sp.csr_matrix((n * d, n * d))
    # density chain: F depends on ρ (through P and ρ̄), ρ depends on x
    rho_mean = 0.5 * (st.density[st.first] + st.density[st.second])
    dpi_drho_half = -0.5 * st.pi / rho_mean  # ∂Π/∂ρ_i = ∂Π/∂ρ_j = -Π/(2ρ̄)
    by_rho_first = (
        -mm[:, None] * st.grad * (st.pressure_term_derivative[st.first] + dpi_drho_half)[:, None]
    )
    by_rho_second = (
        -mm[:, None] * st.grad * (st.pressure_term_derivative[st.second] + dpi_drho_half)[:, None]
    )
    n_fluid = st.index.size
    comp = np.arange(d)
    rows_i = (gi[:, None] * d + comp).ravel()
    rows_j = (gj[:, None] * d + comp).ravel()
    col_i = np.repeat(st.first, d)
    col_j = np.repeat(st.second, d)
    force_by_rho = sp.coo_matrix(
        (
            np.concatenate(
                [
                    by_rho_first.ravel(),
                    by_rho_second.ravel(),
                    -by_rho_first.ravel(),
                    -by_rho_second.ravel(),
                ]
            ),
            (
                np.concatenate([rows_i, rows_i, rows_j, rows_j]),
                np.concatenate([col_i, col_j, col_i, col_j]),
            ),
        ),
        shape=(n * d, n_fluid),
    ).tocsr()
    m_i = st.masses[st.first][:, None] * st.grad
    m_j = st.masses[st.second][:, None] * st.grad
    rho_rows_i = np.repeat(st.first, d)
    rho_rows_j = np.repeat(st.second, d)
    # ρ_i: +m_j ∇W at x_i, -m_j ∇W at x_j;  ρ_j: +m_i ∇W at x_i, -m_i ∇W at x_j
    rho_by_x = sp.coo_matrix(
        (
            np.concatenate([m_j.ravel(), -m_j.ravel(), m_i.ravel(), -m_i.ravel()]),
            (
                np.concatenate([rho_rows_i, rho_rows_i, rho_rows_j, rho_rows_j]),
                np.concatenate([rows_i, rows_j, rows_i, rows_j]),
            ),
        ),
        shape=(n_fluid, n * d),
    ).tocsr()
    f_x = (f_x + force_by_rho @ rho_by_x).tocsr()
    return sp.csr_matrix(f_x), sp.csr_matrix(f_v)
