"""SPH smoothing kernels and their registry.

Every kernel here is written as ``W(r, h) = σ_d / H^d · f(r / H)`` with a
dimensionless shape ``f`` on ``[0, 1]`` and a **support radius** ``H``.

Convention for ``h``
--------------------
Everywhere in :mod:`dampstab.sph`, ``h`` is the *smoothing length* and every
registered kernel has support radius ``H = 2 h`` (``support_factor = 2``), the
convention of PySPH's ``CubicSpline`` and ``WendlandQuintic`` (Monaghan 1992).
Switching kernel at fixed ``h`` therefore keeps the neighbour count. Papers
that write ``h`` for the support radius (Müller et al. 2003 for poly6 and
spiky; Dehnen & Aly 2012 use ``H``) mean our ``2 h``.

To add a kernel: 1. subclass :class:`Kernel`, set ``name`` and
``normalizations`` (σ_d for d = 1, 2, 3, relative to ``H``), implement
``_shape(s)``; 2. add the class to :data:`KERNELS`. The generic tests in
``tests/test_sph.py`` then check normalization, support and derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import InvalidParameterError, as_finite_array, check_choice, check_positive

__all__ = [
    "Kernel",
    "CubicSpline",
    "WendlandC2",
    "Poly6",
    "Spiky",
    "KERNELS",
    "kernel",
    "SUPPORT_FACTOR",
]

#: support radius / smoothing length, shared by every registered kernel
SUPPORT_FACTOR = 2.0

#: smallest positive normal float: scale factors below it would have lost digits
_NORMAL_MIN = float(np.finfo(np.float64).tiny)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Kernel:
    """Base class of the radially symmetric, compactly supported SPH kernels.

    Parameters
    ----------
    dim : {1, 2, 3}
        Spatial dimension; it selects the normalization σ_d.

    Notes
    -----
    With ``H = support_factor · h`` and ``s = r / H``,

    .. math::

        W(r, h) = \\frac{σ_d}{H^d} f(s), \\qquad
        \\frac{dW}{dr} = \\frac{σ_d}{H^{d+1}} f'(s), \\qquad
        \\frac{d^2W}{dr^2} = \\frac{σ_d}{H^{d+2}} f''(s),

    normalized so that :math:`\\int_{\\mathbb{R}^d} W\\,dV = 1`, and zero for
    ``s >= 1``. The gradient with respect to the first point is
    ``∇W(x) = (W'(r)/r) x``; :meth:`derivative_over_r` evaluates ``W'(r)/r``
    with its finite limit at ``r = 0`` (kernels whose ``W'(0) != 0``, such as
    spiky, define it as 0 there: see :class:`Spiky`).
    """

    dim: int

    name: ClassVar[str] = ""
    #: σ_d for d = 1, 2, 3, relative to the support radius H
    normalizations: ClassVar[tuple[float, float, float]] = (math.nan, math.nan, math.nan)
    support_factor: ClassVar[float] = SUPPORT_FACTOR

    def __post_init__(self) -> None:
        if isinstance(self.dim, bool) or self.dim not in (1, 2, 3):
            raise InvalidParameterError(f"dim must be 1, 2 or 3, got {self.dim!r}")

    # -- the one method a kernel implements -----------------------------------
    def _shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return ``f, f', f'', f'/s`` at ``0 <= s < 1`` (``f'/s`` with its limit at 0)."""
        raise NotImplementedError

    # -- public evaluation ---------------------------------------------------------
    @property
    def sigma(self) -> float:
        """Normalization σ_d relative to the support radius ``H``."""
        return self.normalizations[self.dim - 1]

    def support(self, h: ArrayLike) -> FloatArray | float:
        """Support radius ``H = 2 h`` for smoothing length ``h`` (W = 0 for r >= H)."""
        h_arr = check_positive(h, "h")
        out = self.support_factor * h_arr
        return float(out) if out.ndim == 0 else out

    def value(self, r: ArrayLike, h: ArrayLike) -> FloatArray:
        """Kernel value ``W(r, h)``.

        Parameters
        ----------
        r : array_like, shape (...)
            Distances, ``r >= 0``.
        h : array_like, shape (...)
            Smoothing length(s), ``h > 0``; broadcast against ``r``.

        Returns
        -------
        ndarray, shape (...)
        """
        return self._evaluate(*self._checked(r, h))[0]

    def derivative(self, r: ArrayLike, h: ArrayLike) -> FloatArray:
        """Radial derivative ``dW/dr`` (shape as :meth:`value`)."""
        return self._evaluate(*self._checked(r, h))[1]

    def second_derivative(self, r: ArrayLike, h: ArrayLike) -> FloatArray:
        """Second radial derivative ``d²W/dr²`` (shape as :meth:`value`)."""
        return self._evaluate(*self._checked(r, h))[2]

    def derivative_over_r(self, r: ArrayLike, h: ArrayLike) -> FloatArray:
        """``(dW/dr) / r``, the factor in ``∇W(x) = (W'(r)/r) x``, finite at ``r = 0``."""
        return self._evaluate(*self._checked(r, h))[3]

    def gradient(self, displacement: ArrayLike, h: ArrayLike) -> FloatArray:
        """Gradient ``∇W(x)`` with respect to ``x = x_a - x_b``.

        Parameters
        ----------
        displacement : array_like, shape (..., dim)
            Separation vectors ``x_a - x_b``.
        h : float
            Smoothing length.

        Returns
        -------
        ndarray, shape (..., dim)
        """
        x = as_finite_array(displacement, "displacement")
        if x.ndim == 0 or x.shape[-1] != self.dim:
            raise InvalidParameterError(
                f"displacement must have shape (..., {self.dim}), got {x.shape}"
            )
        h_arr = check_positive(h, "h")
        r = np.sqrt(np.einsum("...k,...k->...", x, x))
        return self._evaluate(r, h_arr)[3][..., None] * x

    # -- internals used by the vectorized pair code (no validation) ----------------
    def _checked(self, r: ArrayLike, h: ArrayLike) -> tuple[FloatArray, FloatArray]:
        r_arr = check_positive(r, "r", allow_zero=True)
        h_arr = check_positive(h, "h")
        return r_arr, h_arr

    def _shape_value_gradient(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return ``f`` and ``f'/s`` at ``0 <= s < 1``: what a force evaluation needs.

        Defaults to :meth:`_shape`; a kernel overrides it when the two are much
        cheaper than all four.
        """
        f, _, _, df_over_s = self._shape(s)
        return f, df_over_s

    def _scale_factors(self, support: float) -> tuple[float, float] | None:
        """``(σ/H^d, σ/H^{d+2})``, or None where either is not a normal float."""
        value_scale = self.sigma
        for _ in range(self.dim):
            value_scale /= support
        gradient_scale = value_scale / support / support
        smallest, largest = min(value_scale, gradient_scale), max(value_scale, gradient_scale)
        if _NORMAL_MIN <= smallest and largest < math.inf:
            return value_scale, gradient_scale
        return None

    def _value_and_gradient_factor(
        self, s: FloatArray, support: float
    ) -> tuple[FloatArray, FloatArray]:
        """``W`` and ``W'/r`` at ``s = r / H`` for one scalar support radius ``H``.

        The hot path of :class:`dampstab.sph.SPHForce`: the caller passes only
        pairs inside the support (``0 <= s < 1``), so no masking is needed, and the
        powers of ``H`` fold into two scalar factors ``σ/H^d`` and ``σ/H^{d+2}``
        (one rounding each instead of one per power). Where a factor overflows or
        underflows (``H`` near the ends of the float range) it divides one power
        at a time instead, as :meth:`_evaluate` does.
        """
        f, df_over_s = self._shape_value_gradient(s)
        scales = self._scale_factors(support)
        if scales is not None:
            return scales[0] * f, scales[1] * df_over_s
        with np.errstate(over="ignore"):
            value = self.sigma * f
            gradient = self.sigma * df_over_s
            for _ in range(self.dim):
                value = value / support
            for _ in range(self.dim + 2):
                gradient = gradient / support
        return value, gradient

    def _evaluate(
        self, r: FloatArray, h: FloatArray | float
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``W, W', W'', W'/r`` at distances ``r`` for smoothing length ``h``."""
        support = self.support_factor * np.asarray(h, dtype=float)
        r, support = np.broadcast_arrays(np.asarray(r, dtype=float), support)
        s = r / support
        inside = s < 1.0
        out = tuple(np.zeros(s.shape) for _ in range(4))
        if inside.any():
            big = support[inside]
            parts = self._shape(s[inside])
            # divide by H one power at a time: no intermediate H^d can over- or underflow,
            # so a result is inf only where the true value overflows (e.g. W'' at h = 1e-150)
            with np.errstate(over="ignore"):
                for k, (target, part) in enumerate(zip(out, parts, strict=True)):
                    powers = self.dim + (0, 1, 2, 2)[k]
                    value = self.sigma * part
                    for _ in range(powers):
                        value = value / big
                    target[inside] = value
        return out


@dataclass(frozen=True)
class CubicSpline(Kernel):
    """The M4 cubic B-spline kernel (Monaghan & Lattanzio 1985; Monaghan 1992).

    Notes
    -----
    With ``q = r / h`` (support ``2 h``), the familiar form

    .. math::

        W = \\frac{σ'_d}{h^d}\\begin{cases}
        1 - \\tfrac32 q^2 + \\tfrac34 q^3, & 0 \\le q < 1\\\\
        \\tfrac14 (2 - q)^3, & 1 \\le q < 2\\end{cases},\\qquad
        σ'_d = \\tfrac23,\\ \\tfrac{10}{7π},\\ \\tfrac1π,

    i.e. ``σ_d = 2^d σ'_d = 4/3, 40/(7π), 8/π`` relative to ``H = 2h`` with
    ``f(s) = 1 - 6s² + 6s³`` (s < 1/2), ``2(1 - s)³`` (1/2 ≤ s < 1). It is C²
    everywhere; only its third derivative jumps (at s = 1/2 and s = 1).

    References
    ----------
    .. [1] J. J. Monaghan, "Smoothed particle hydrodynamics", Annu. Rev. Astron.
       Astrophys. 30, 543-574 (1992).
    .. [2] J. J. Monaghan, "Smoothed particle hydrodynamics", Rep. Prog. Phys. 68,
       1703-1759 (2005), Eq. (2.8)-(2.9).
    """

    name: ClassVar[str] = "cubic_spline"
    normalizations: ClassVar[tuple[float, float, float]] = (
        4.0 / 3.0,
        40.0 / (7.0 * math.pi),
        8.0 / math.pi,
    )

    def _shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        inner = s < 0.5
        t = 1.0 - s
        f = np.where(inner, 1.0 - 6.0 * s**2 + 6.0 * s**3, 2.0 * t**3)
        df = np.where(inner, -12.0 * s + 18.0 * s**2, -6.0 * t**2)
        d2f = np.where(inner, -12.0 + 36.0 * s, 12.0 * t)
        # s >= 1/2 on the outer branch, so the division is safe there
        with np.errstate(divide="ignore", invalid="ignore"):
            df_over_s = np.where(inner, -12.0 + 18.0 * s, -6.0 * t**2 / s)
        return f, df, d2f, df_over_s

    def _shape_value_gradient(self, s: FloatArray) -> tuple[FloatArray, FloatArray]:
        # the f and f'/s branches of _shape, with products instead of powers (cheaper)
        inner = s < 0.5
        t = 1.0 - s
        s2 = s * s
        t2 = t * t
        f = np.where(inner, 1.0 - 6.0 * s2 + 6.0 * (s2 * s), 2.0 * (t2 * t))
        with np.errstate(divide="ignore", invalid="ignore"):
            df_over_s = np.where(inner, -12.0 + 18.0 * s, -6.0 * t2 / s)
        return f, df_over_s


@dataclass(frozen=True)
class WendlandC2(Kernel):
    """The Wendland C² kernel (Wendland 1995), normalized as in Dehnen & Aly (2012).

    Notes
    -----
    With ``s = r / H`` and ``H = 2 h``:

    - d = 1: ``f = (1 - s)³ (1 + 3s)``, σ₁ = 5/4;
    - d = 2, 3: ``f = (1 - s)⁴ (1 + 4s)``, σ₂ = 7/π, σ₃ = 21/(2π).

    In ``q = r/h`` this is PySPH's ``WendlandQuintic`` (2D, 3D) and
    ``WendlandQuinticC2_1D``. Its Fourier transform is non-negative, so it does
    not suffer the pairing instability at large neighbour numbers [2]_.

    References
    ----------
    .. [1] H. Wendland, "Piecewise polynomial, positive definite and compactly
       supported radial functions of minimal degree", Adv. Comput. Math. 4,
       389-396 (1995).
    .. [2] W. Dehnen and H. Aly, "Improving convergence in smoothed particle
       hydrodynamics simulations without pairing instability", MNRAS 425,
       1068-1082 (2012), Table 1.
    """

    name: ClassVar[str] = "wendland_c2"
    normalizations: ClassVar[tuple[float, float, float]] = (
        1.25,
        7.0 / math.pi,
        21.0 / (2.0 * math.pi),
    )

    def _shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        t = 1.0 - s
        if self.dim == 1:
            return (
                t**3 * (1.0 + 3.0 * s),
                -12.0 * s * t**2,
                -12.0 * t * (1.0 - 3.0 * s),
                -12.0 * t**2,
            )
        return (
            t**4 * (1.0 + 4.0 * s),
            -20.0 * s * t**3,
            -20.0 * t**2 * (1.0 - 4.0 * s),
            -20.0 * t**3,
        )


@dataclass(frozen=True)
class Poly6(Kernel):
    """The poly6 kernel of Müller, Charypar & Gross (2003).

    Notes
    -----
    ``f(s) = (1 - s²)³`` with ``s = r / H``; Müller et al. write ``h`` for our
    support radius ``H = 2 h``. σ₁ = 35/32, σ₂ = 4/π, σ₃ = 315/(64π) (the paper's
    3D constant; 1D and 2D from the same integral). Its gradient vanishes at
    ``r = 0``, which is why Müller et al. use :class:`Spiky` for pressure.

    References
    ----------
    .. [1] M. Müller, D. Charypar and M. Gross, "Particle-based fluid simulation
       for interactive applications", Proc. ACM SIGGRAPH/Eurographics SCA,
       154-159 (2003), Eq. (20).
    """

    name: ClassVar[str] = "poly6"
    normalizations: ClassVar[tuple[float, float, float]] = (
        35.0 / 32.0,
        4.0 / math.pi,
        315.0 / (64.0 * math.pi),
    )

    def _shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        u = 1.0 - s**2
        return u**3, -6.0 * s * u**2, -6.0 * u * (1.0 - 5.0 * s**2), -6.0 * u**2


@dataclass(frozen=True)
class Spiky(Kernel):
    """The spiky kernel of Müller, Charypar & Gross (2003).

    Notes
    -----
    ``f(s) = (1 - s)³`` with ``s = r / H`` (``H = 2 h`` is Müller's ``h``);
    σ₁ = 2, σ₂ = 10/π, σ₃ = 15/π (the paper's 3D constant).

    **The gradient at r = 0.** ``W'(0) = -3σ_d/H^{d+1} ≠ 0`` — that is the point
    of the kernel: the repulsion does not fade as particles approach, so they do
    not cluster. The gradient ``W'(r) x / r`` therefore has magnitude ``|W'(0)|``
    but no direction as ``r → 0``: ``W'(r)/r`` is singular. For exactly
    coincident points, :meth:`derivative_over_r` returns 0 (a zero gradient, as
    the symmetric limit demands), so forces stay finite and antisymmetric. At
    any ``r > 0`` it is exact. The kernel is not differentiable at ``r = 0`` as a
    function of ``x``, so Jacobians of forces built on it are not defined for
    coincident particles either.

    References
    ----------
    .. [1] M. Müller, D. Charypar and M. Gross, "Particle-based fluid simulation
       for interactive applications", Proc. ACM SIGGRAPH/Eurographics SCA,
       154-159 (2003), Eq. (21).
    .. [2] M. Desbrun and M.-P. Gascuel, "Smoothed particles: a new paradigm for
       animating highly deformable bodies", Proc. EG Workshop on Computer
       Animation and Simulation, 61-76 (1996).
    """

    name: ClassVar[str] = "spiky"
    normalizations: ClassVar[tuple[float, float, float]] = (2.0, 10.0 / math.pi, 15.0 / math.pi)

    def _shape(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        t = 1.0 - s
        positive = s > 0.0
        # r = 0: no direction, gradient defined as zero (see the class docstring)
        df_over_s = np.divide(-3.0 * t**2, s, out=np.zeros_like(s), where=positive)
        return t**3, -3.0 * t**2, 6.0 * t, df_over_s


#: registry: kernel name -> class
KERNELS: dict[str, type[Kernel]] = {
    cls.name: cls for cls in (CubicSpline, WendlandC2, Poly6, Spiky)
}


def kernel(name: str | Kernel, dim: int) -> Kernel:
    """Return the kernel ``name`` in ``dim`` dimensions.

    Parameters
    ----------
    name : str or Kernel
        A key of :data:`KERNELS` (``"cubic_spline"``, ``"wendland_c2"``,
        ``"poly6"``, ``"spiky"``), or a kernel object (returned unchanged if its
        dimension matches).
    dim : {1, 2, 3}
        Spatial dimension.

    Returns
    -------
    Kernel

    Raises
    ------
    UnknownMethodError
        If ``name`` is not registered.
    InvalidParameterError
        If ``dim`` is not 1, 2 or 3.

    Examples
    --------
    >>> w = kernel("cubic_spline", 1)
    >>> w.support(0.5)
    1.0
    >>> float(w.value(0.0, 1.0))  # 2/3 / h in 1D
    0.6666666666666666
    """
    if isinstance(name, Kernel):
        if name.dim != dim:
            raise InvalidParameterError(
                f"kernel {name.name!r} is {name.dim}-dimensional, positions are {dim}-dimensional"
            )
        return name
    if not isinstance(name, str):
        raise InvalidParameterError(f"kernel must be a name, got {name!r}")
    check_choice(name, "kernel", KERNELS)
    return KERNELS[name](dim)
