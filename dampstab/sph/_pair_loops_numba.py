"""The numba side of :mod:`dampstab.sph._pair_loops` (imported on first use, never at import).

Every function here mirrors, operation for operation, the numpy path of
:class:`dampstab.sph.SPHForce`; see :mod:`dampstab.sph._pair_loops` for the
design and the guarantee, ``tests/test_sph.py`` for the checks.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import numba
except ImportError:  # importable without numba (pytest's doctest collection imports every module)
    numba = None

if numba is not None:  # pragma: no branch - everything below needs numba
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")

    @numba.njit(inline="always")
    def _shape(kernel_id: int, dim: int, s: float) -> tuple[float, float]:
        """``f`` and ``f'/s`` as the kernels' numpy shapes compute them."""
        t = 1.0 - s
        if kernel_id == 0:  # cubic spline: CubicSpline._shape_value_gradient
            s2 = s * s
            t2 = t * t
            if s < 0.5:
                return 1.0 - 6.0 * s2 + 6.0 * (s2 * s), -12.0 + 18.0 * s
            return 2.0 * (t2 * t), -6.0 * t2 / s
        if kernel_id == 1:  # Wendland C2
            if dim == 1:
                return t * t * t * (1.0 + 3.0 * s), -12.0 * (t * t)
            return t * t * t * t * (1.0 + 4.0 * s), -20.0 * (t * t * t)
        if kernel_id == 2:  # poly6
            u = 1.0 - s * s
            return u * u * u, -6.0 * (u * u)
        # spiky: the gradient at r = 0 is defined as 0 (see Spiky)
        if s > 0.0:
            return t * t * t, -3.0 * (t * t) / s
        return t * t * t, 0.0

    @_jit
    def geometry_loop(
        xs: Any,
        ms: Any,
        cand_first: Any,
        cand_second: Any,
        support: float,
        kernel_id: int,
        value_scale: float,
        gradient_scale: float,
        self_w: float,
    ) -> Any:
        k, d = xs.shape
        n_cand = cand_first.size
        support2 = support * support
        keep = np.empty(n_cand, dtype=np.intp)
        count = 0
        for c in range(n_cand):
            i = cand_first[c]
            j = cand_second[c]
            r2 = 0.0
            for a in range(d):
                dx = xs[i, a] - xs[j, a]
                r2 += dx * dx
            if r2 < support2:
                keep[count] = c
                count += 1
        first = np.empty(count, dtype=np.intp)
        second = np.empty(count, dtype=np.intp)
        displacement = np.empty((d, count))
        distance = np.empty(count)
        value = np.empty(count)
        over_r = np.empty(count)
        mass_product = np.empty(count)
        # two accumulators: bincount(first, ...) and bincount(second, ...), added last
        from_first = np.zeros(k)
        from_second = np.zeros(k)
        for q in range(count):
            c = keep[q]
            i = cand_first[c]
            j = cand_second[c]
            first[q] = i
            second[q] = j
            r2 = 0.0
            for a in range(d):
                dx = xs[i, a] - xs[j, a]
                displacement[a, q] = dx
                r2 += dx * dx
            r = np.sqrt(r2)
            f, df_over_s = _shape(kernel_id, d, r / support)
            w = value_scale * f
            distance[q] = r
            value[q] = w
            over_r[q] = gradient_scale * df_over_s
            mass_product[q] = ms[i] * ms[j]
            from_first[i] += ms[j] * w
            from_second[j] += ms[i] * w
        density = np.empty(k)
        for i in range(k):
            density[i] = ms[i] * self_w + from_first[i] + from_second[i]
        return first, second, displacement, distance, value, over_r, mass_product, density

    @_jit
    def pair_forces_loop(
        first: Any,
        second: Any,
        target_first: Any,
        target_second: Any,
        displacement: Any,
        distance: Any,
        mass_product: Any,
        over_r: Any,
        pressure_term: Any,
        density: Any,
        vs: Any,
        h: float,
        epsilon_h2: float,
        alpha_c: float,
        beta: float,
        viscous: bool,
        approaching_only: bool,
        out: Any,
    ) -> None:
        d, p = displacement.shape
        coefficient = np.empty(p)
        for q in range(p):
            i = first[q]
            j = second[q]
            mm_over_r = -(mass_product[q] * over_r[q])
            c = mm_over_r * (pressure_term[i] + pressure_term[j])
            if viscous:
                vx = 0.0
                for a in range(d):
                    vx += (vs[i, a] - vs[j, a]) * displacement[a, q]
                r = distance[q]
                h_over_denominator = h / (r * r + epsilon_h2)
                inverse_mean_density = 2.0 / (density[i] + density[j])
                if beta > 0.0:
                    mu = vx * h_over_denominator
                    strength = (-alpha_c + beta * mu) * mu
                    viscous_force = mm_over_r * (strength * inverse_mean_density)
                else:
                    factor = (mm_over_r * -alpha_c) * (h_over_denominator * inverse_mean_density)
                    viscous_force = factor * vx
                if approaching_only and not vx < 0.0:
                    viscous_force = 0.0
                c = c + viscous_force
            coefficient[q] = c
        # bincount's order for each (particle, component): the +x_ij terms in pair order,
        # then the -x_ij terms
        for a in range(d):
            for q in range(p):
                out[target_first[q] * d + a] += coefficient[q] * displacement[a, q]
        for a in range(d):
            for q in range(p):
                out[target_second[q] * d + a] += coefficient[q] * -displacement[a, q]
