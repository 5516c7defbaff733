"""Initial conditions: particle masses (and positions) that represent a density profile.

The SPH density at sample points ``y_s`` is linear in the masses,
``ρ(y_s) = Σ_j W(y_s - x_j, h) m_j = (A m)_s``, so matching a target profile
``ρ0`` is the linear system ``A m = ρ0(y)`` with ``m >= 0``: over-determined
with more samples than particles, under-determined with fewer (or when some
particle has no sample in its support), square otherwise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, lsq_linear

from .._validation import InvalidParameterError, as_finite_array, as_finite_float
from .kernels import Kernel
from .kernels import kernel as get_kernel
from .neighbours import as_positions, neighbour_pairs

__all__ = ["MassFit", "fit_masses", "DEFAULT_REGULARIZATION"]

FloatArray = NDArray[np.float64]
Determination = Literal["over-determined", "under-determined", "square"]

#: relative Tikhonov weight used when the fit is not unique (see :func:`fit_masses`)
DEFAULT_REGULARIZATION = 1e-4

#: largest problem (samples × particles) solved with the dense BVLS method
_DENSE_LIMIT = 4_000_000
#: caps of the large bounded solve (outer trust-region and inner LSMR iterations)
_TRF_MAX_ITER = 100
_TRF_LSMR_MAX_ITER = 200


@dataclass(frozen=True)
class MassFit:
    """Result of :func:`fit_masses`.

    Attributes
    ----------
    masses : ndarray, shape (n,)
        The fitted masses, all ``>= 0``.
    positions : ndarray, shape (n, d)
        Particle positions (moved only with ``move_positions=True``).
    samples : ndarray, shape (s, d)
        Where the density was matched.
    target : ndarray, shape (s,)
        ``ρ0`` at the samples.
    fitted : ndarray, shape (s,)
        SPH density of the result at the samples.
    residual : ndarray, shape (s,)
        ``fitted - target``.
    relative_residual : float
        ``|residual| / |target|`` (2-norms).
    determination : {"over-determined", "under-determined", "square"}
        From the counts of equations (samples) and unknowns (masses, plus
        ``n·d`` coordinates when positions move).
    n_equations, n_unknowns : int
    unconstrained : int
        Particles with no sample inside their support: the data do not
        determine their mass at all.
    at_bound : int
        Masses at the bound ``m = 0``.
    regularization : float
        Relative Tikhonov weight used (0 when the fit was unique and none was asked for).
    max_displacement : float
        Largest distance a particle was moved (0 unless ``move_positions``).
    solver : str
        What solved it.
    converged : bool
        False if the large bounded solver stopped at its iteration limit (the
        masses are then the best found, not the optimum; regularization helps).
    message : str
        The determination and how it was handled, in words.
    """

    masses: FloatArray
    positions: FloatArray
    samples: FloatArray
    target: FloatArray
    fitted: FloatArray
    residual: FloatArray
    relative_residual: float
    determination: Determination
    n_equations: int
    n_unknowns: int
    unconstrained: int
    at_bound: int
    regularization: float
    max_displacement: float
    solver: str
    converged: bool
    message: str


def _design_matrix(x: FloatArray, samples: FloatArray, h: float, w: Kernel) -> sp.csr_array:
    """``A_sj = W(y_s - x_j, h)``, shape (samples, particles), from a k-d tree pair search."""
    pairs = neighbour_pairs(x, w.support_factor * h, at=samples)
    return pairs.matrix(w._evaluate(pairs.distance, h)[0])


def _evaluate_target(
    target: Callable[[FloatArray], ArrayLike], points: FloatArray, what: str
) -> FloatArray:
    if not callable(target):
        raise InvalidParameterError(
            f"target must be a callable rho0(x) taking shape (m, d), got {target!r}"
        )
    values = as_finite_array(target(points), f"target({what})")
    if values.shape == (points.shape[0], 1):
        values = values[:, 0]
    if values.shape != (points.shape[0],):
        raise InvalidParameterError(
            f"target must return shape ({points.shape[0]},) for points of shape {points.shape}, "
            f"got {values.shape}"
        )
    if np.any(values < 0):
        raise InvalidParameterError(
            f"target density must be >= 0, got {values.min():g} at some {what}"
        )
    return values


def fit_masses(
    positions: ArrayLike,
    target: Callable[[FloatArray], ArrayLike],
    h: float,
    kernel: str | Kernel = "cubic_spline",
    samples: ArrayLike | None = None,
    *,
    move_positions: bool = False,
    max_displacement: float | None = None,
    regularization: float | None = None,
) -> MassFit:
    """Non-negative masses whose SPH density matches ``target`` at sample points.

    Parameters
    ----------
    positions : array_like, shape (n, d)
        Particle positions (shape (n,) means d = 1).
    target : callable
        ``target(points)`` with ``points`` of shape (m, d) returns the density
        ``ρ0``, shape (m,), ``>= 0``.
    h : float
        Smoothing length (support ``2h``).
    kernel : str or Kernel, optional
    samples : array_like, shape (s, d), optional
        Where to match the density; default the particle positions (square).
    move_positions : bool, optional
        Afterwards refine positions and masses together with
        :func:`scipy.optimize.least_squares` (bounded, sparse Jacobian).
    max_displacement : float, optional
        Bound on each coordinate's move; default ``h/2``.
    regularization : float, optional
        Relative Tikhonov weight ``λ`` (see Notes). Default: 0 when the
        system is over-determined or square with every particle constrained,
        :data:`DEFAULT_REGULARIZATION` otherwise.

    Returns
    -------
    MassFit

    Notes
    -----
    Solves ``min |A m - ρ0(y)|² + λ²|m - m_ref|²`` subject to ``m >= 0``, in
    units scaled so that ``A``'s entries and ``ρ0`` are O(1): with
    :func:`scipy.optimize.lsq_linear` (BVLS) on a dense ``A`` for small problems;
    for large ones with a sparse ``A``, first the unconstrained optimum (sparse LU
    if square, LSMR otherwise), kept if it is non-negative (the bounds are then
    inactive and it is the answer), else ``lsq_linear``'s trust-region
    reflective method. ``A_sj = W(y_s - x_j, h)`` is built from a k-d tree pair search.

    - **Over-determined** (``s > n``): a least-squares fit; the residual says
      how well the particles can represent the profile.
    - **Square**: an exact fit when ``A`` is non-singular and the exact
      solution is non-negative; otherwise the bounded least-squares optimum.
    - **Under-determined** (``s < n``, or particles without samples in their
      support): the exact fits form a family. The Tikhonov term picks, as
      ``λ → 0``, the member closest to the volume-based guess
      ``m_ref,j = ρ0(x_j) V_j`` with ``V_j = 1/Σ_k W(x_j - x_k, h)``, the mass a
      particle would carry if the particles tiled the volume evenly — a
      minimum-norm solution for the deviation ``m - m_ref``.

    With ``move_positions`` the unknowns are ``(x, m)`` (always
    under-determined with the default samples), regularized by ``λ`` on
    ``m - m_ref`` and ``|x - x0|/h``; each coordinate is bounded by
    ``max_displacement``.

    Examples
    --------
    >>> x = np.linspace(0.0, 1.0, 21)[:, None]
    >>> fit = fit_masses(x, lambda p: 1000.0 + 100.0 * p[:, 0], h=0.06)
    >>> fit.determination, bool(fit.relative_residual < 1e-8), bool(np.all(fit.masses >= 0))
    ('square', True, True)
    """
    x0 = as_positions(positions)
    n, dim = x0.shape
    hh = as_finite_float(h, "h")
    if hh <= 0:
        raise InvalidParameterError(f"h must be > 0, got {hh:g}")
    w = get_kernel(kernel, dim)
    y = x0.copy() if samples is None else as_positions(samples, "samples", dim=dim)
    b = _evaluate_target(target, y, "samples")
    rho_at_particles = _evaluate_target(target, x0, "positions")
    if not np.any(b > 0):
        raise InvalidParameterError("target density is zero at every sample: nothing to fit")

    displacement_bound = (
        0.5 * hh
        if max_displacement is None
        else as_finite_float(max_displacement, "max_displacement")
    )
    if displacement_bound <= 0:
        raise InvalidParameterError(f"max_displacement must be > 0, got {displacement_bound:g}")

    design = _design_matrix(x0, y, hh, w)
    column_hits = np.bincount(design.indices, minlength=n) if design.nnz else np.zeros(n, int)
    unconstrained = int(np.count_nonzero(column_hits == 0))

    # the volume-based guess (Shepard volumes) and the scales that make the problem O(1)
    self_pairs = neighbour_pairs(x0, w.support_factor * hh, include_self=True)
    kernel_sum = self_pairs.sum(w._evaluate(self_pairs.distance, hh)[0])
    m_ref = rho_at_particles / kernel_sum
    rho_scale = float(np.max(b))
    m_scale = (
        float(np.mean(m_ref[m_ref > 0]))
        if np.any(m_ref > 0)
        else rho_scale / float(kernel_sum.mean())
    )

    n_unknowns = n * (1 + dim) if move_positions else n
    s = y.shape[0]
    determination: Determination
    if s > n_unknowns:
        determination = "over-determined"
    elif s < n_unknowns:
        determination = "under-determined"
    else:
        determination = "square"
    needs_regularization = determination == "under-determined" or unconstrained > 0
    if regularization is None:
        lam = DEFAULT_REGULARIZATION if needs_regularization else 0.0
    else:
        lam = as_finite_float(regularization, "regularization")
        if lam < 0:
            raise InvalidParameterError(f"regularization must be >= 0, got {lam:g}")

    scaled = (design * (m_scale / rho_scale)).tocsr()  # unknowns μ = m/m_scale, rhs b/ρ_scale
    rhs = b / rho_scale
    mu_ref = m_ref / m_scale
    if lam > 0:
        matrix = sp.vstack([scaled, lam * sp.identity(n, format="csr")], format="csr")
        rhs_full = np.concatenate([rhs, lam * mu_ref])
    else:
        matrix, rhs_full = scaled, rhs
    mu, solver, converged = _solve_nonnegative(matrix, rhs_full)
    x_final = x0
    moved = 0.0

    if move_positions:
        mu, x_final = _refine_positions(
            x0, y, rhs, mu, mu_ref, lam, hh, w, m_scale, rho_scale, displacement_bound
        )
        moved = float(np.max(np.linalg.norm(x_final - x0, axis=1)))
        solver += "; then scipy.optimize.least_squares (TRF, sparse Jacobian) on (x, m)"
        design = _design_matrix(x_final, y, hh, w)

    masses = mu * m_scale
    fitted = design @ masses
    residual = fitted - b
    relative = float(np.linalg.norm(residual) / np.linalg.norm(b))
    at_bound = int(np.count_nonzero(masses <= 0.0))

    unknowns = f"{n} masses" + (f" and {n * dim} coordinates" if move_positions else "")
    parts = [f"{determination}: {s} equations (samples) for {n_unknowns} unknowns ({unknowns})."]
    if determination == "over-determined":
        parts.append(f"Least-squares fit with m >= 0; relative residual {relative:.3g}.")
    elif determination == "square":
        parts.append(
            "Exact fit"
            if relative < 1e-8
            else f"No exact non-negative solution; bounded least squares, "
            f"relative residual {relative:.3g}"
        )
        parts[-1] += "."
    else:
        parts.append("The fit is not unique.")
    if unconstrained:
        parts.append(
            f"{unconstrained} particle(s) have no sample within their support 2h: the data do not "
            "determine their masses."
        )
    if lam > 0:
        parts.append(
            f"Chose the solution closest to the volume-based guess m_ref = rho0(x_j) V_j "
            f"(Tikhonov regularization, relative weight {lam:g})."
        )
    elif needs_regularization:
        parts.append("No regularization was asked for: the solver returned one of the solutions.")
    if at_bound:
        parts.append(f"{at_bound} mass(es) at the bound m = 0.")
    if not converged:
        parts.append(
            "The bounded solver stopped at its iteration limit: the masses are the best found, "
            "not the optimum (the system is ill-conditioned; try regularization=1e-3)."
        )
    if move_positions:
        parts.append(
            f"Positions refined; largest move {moved:.3g} "
            f"(bound {displacement_bound:.3g} per coordinate)."
        )
    return MassFit(
        masses=masses,
        positions=x_final,
        samples=y,
        target=b,
        fitted=fitted,
        residual=residual,
        relative_residual=relative,
        determination=determination,
        n_equations=s,
        n_unknowns=n_unknowns,
        unconstrained=unconstrained,
        at_bound=at_bound,
        regularization=lam,
        max_displacement=moved,
        solver=solver,
        converged=converged,
        message=" ".join(parts),
    )


def _solve_nonnegative(matrix: sp.csr_array, rhs: FloatArray) -> tuple[FloatArray, str, bool]:
    """``argmin |A x - b|`` subject to ``x >= 0``, the solver used, and whether it converged."""
    rows, cols = matrix.shape
    if rows * cols <= _DENSE_LIMIT:
        solution = lsq_linear(matrix.toarray(), rhs, bounds=(0.0, np.inf), method="bvls", tol=1e-12)
        return np.maximum(solution.x, 0.0), "scipy.optimize.lsq_linear (BVLS, dense)", True
    # Large: a positive target usually leaves the bounds inactive, so first try the
    # unconstrained optimum (sparse LU when square, LSMR otherwise) and keep it if it is >= 0.
    candidate: FloatArray | None = None
    if rows == cols:
        try:
            candidate = spla.splu(sp.csc_matrix(matrix)).solve(rhs)
            how = "sparse LU (scipy.sparse.linalg.splu), bounds inactive"
        except RuntimeError:  # exactly singular
            candidate = None
    else:
        # a well-posed fit converges in tens of iterations; an ill-posed one is not worth more
        candidate, stop = spla.lsmr(matrix, rhs, atol=1e-14, btol=1e-14, maxiter=1000)[:2]
        if stop == 7:  # iteration limit: not the optimum
            candidate = None
        how = "scipy.sparse.linalg.lsmr, bounds inactive"
    if candidate is not None and np.all(np.isfinite(candidate)) and np.all(candidate >= 0):
        return candidate, how, True
    # bounded trust-region reflective; each iteration is an inner LSMR solve, so both are capped
    solution = lsq_linear(
        matrix,
        rhs,
        bounds=(0.0, np.inf),
        method="trf",
        lsmr_tol="auto",
        tol=1e-10,
        max_iter=_TRF_MAX_ITER,
        lsmr_maxiter=_TRF_LSMR_MAX_ITER,
    )
    how = "scipy.optimize.lsq_linear (TRF, sparse LSMR)"
    if solution.status == 0:
        how += f", stopped at the iteration limit ({_TRF_MAX_ITER})"
    return np.maximum(solution.x, 0.0), how, solution.status != 0


def _refine_positions(
    x0: FloatArray,
    y: FloatArray,
    rhs: FloatArray,
    mu0: FloatArray,
    mu_ref: FloatArray,
    lam: float,
    h: float,
    w: Kernel,
    m_scale: float,
    rho_scale: float,
    bound: float,
) -> tuple[FloatArray, FloatArray]:
    """Joint bounded least squares over scaled displacements ξ = (x - x0)/h and μ = m/m_scale."""
    n, dim = x0.shape
    position_weight = max(lam, DEFAULT_REGULARIZATION)
    mass_weight = max(lam, DEFAULT_REGULARIZATION)
    support = w.support_factor * h

    def split(z: FloatArray) -> tuple[FloatArray, FloatArray]:
        return x0 + h * z[: n * dim].reshape(n, dim), z[n * dim :]

    def residuals(z: FloatArray) -> FloatArray:
        x, mu = split(z)
        pairs = neighbour_pairs(x, support, at=y)
        density = pairs.sum(mu[pairs.source] * w._evaluate(pairs.distance, h)[0])
        return np.concatenate(
            [
                density * (m_scale / rho_scale) - rhs,
                position_weight * z[: n * dim],
                mass_weight * (mu - mu_ref),
            ]
        )

    def jacobian(z: FloatArray) -> sp.csr_array:
        x, mu = split(z)
        pairs = neighbour_pairs(x, support, at=y)
        value, _, _, over_r = w._evaluate(pairs.distance, h)
        scale = m_scale / rho_scale
        s = y.shape[0]
        # ∂ρ(y_s)/∂x_j = m_j W'(r)/r (x_j - y_s) = -m_j (W'/r) (y_s - x_j); times h for ξ
        by_x = -(scale * h) * (mu[pairs.source] * over_r)[:, None] * pairs.displacement
        rows_x = np.repeat(pairs.target, dim)
        cols_x = (pairs.source[:, None] * dim + np.arange(dim)).ravel()
        top = sp.csr_array(
            (
                np.concatenate([by_x.ravel(), scale * value]),
                (
                    np.concatenate([rows_x, pairs.target]),
                    np.concatenate([cols_x, n * dim + pairs.source]),
                ),
            ),
            shape=(s, n * (dim + 1)),
        )
        reg = sp.diags_array(
            np.concatenate([np.full(n * dim, position_weight), np.full(n, mass_weight)]),
            format="csr",
        )
        return sp.vstack([top, reg], format="csr")

    limit = bound / h
    z0 = np.concatenate([np.zeros(n * dim), mu0])
    lower = np.concatenate([np.full(n * dim, -limit), np.zeros(n)])
    upper = np.concatenate([np.full(n * dim, limit), np.full(n, np.inf)])
    z0 = np.clip(z0, lower, upper)
    result = least_squares(
        residuals,
        z0,
        jac=jacobian,
        bounds=(lower, upper),
        method="trf",
        tr_solver="lsmr",
        x_scale="jac",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=200,
    )
    x, mu = split(result.x)
    return np.maximum(mu, 0.0), x
