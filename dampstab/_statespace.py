"""The bridge to python-control: :func:`to_statespace` and :func:`from_statespace`.

``control`` is imported on the first call, never with :mod:`dampstab.regimes`: it
loads matplotlib.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dampstab._validation import InvalidParameterError, as_finite_array

__all__ = ["from_statespace", "to_statespace"]


def to_statespace(a_x: float, a_v: float, *, output: str = "position") -> Any:
    """The system as a python-control ``StateSpace`` with a force input.

    Parameters
    ----------
    a_x, a_v : float
        A single system (python-control objects are not batched).
    output : {"position", "velocity", "state"}
        ``C = [1, 0]``, ``[0, 1]`` or the identity.

    Returns
    -------
    control.StateSpace
        ``A = [[0, 1], [a_x, a_v]]``, ``B = [[0], [1]]`` (force per unit mass).

    Notes
    -----
    ``control`` is imported here, not at module import (it loads matplotlib).
    ``control.damp`` reports ζ per pole; it agrees with :func:`damping_ratio`
    only for under-damped systems.

    Examples
    --------
    >>> sys = to_statespace(-4.0, -1.0)
    >>> sys.A.tolist()
    [[0.0, 1.0], [-4.0, -1.0]]
    """
    ax = as_finite_array(a_x, "a_x")
    av = as_finite_array(a_v, "a_v")
    if ax.ndim or av.ndim:
        raise InvalidParameterError("to_statespace takes scalar a_x and a_v (one system)")
    outputs = {
        "position": [[1.0, 0.0]],
        "velocity": [[0.0, 1.0]],
        "state": [[1.0, 0.0], [0.0, 1.0]],
    }
    if output not in outputs:
        raise InvalidParameterError(f"output must be one of {sorted(outputs)}, got {output!r}")
    import control

    c_mat = np.array(outputs[output])
    return control.ss(
        np.array([[0.0, 1.0], [float(ax), float(av)]]),
        np.array([[0.0], [1.0]]),
        c_mat,
        np.zeros((c_mat.shape[0], 1)),
    )


def from_statespace(sys: Any) -> tuple[float, float]:
    """The pair ``(a_x, a_v)`` of a second-order python-control system, in any realization.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        A continuous-time (``dt == 0``) system: a ``StateSpace`` with 2 states (any
        inputs and outputs, any basis), or a SISO ``TransferFunction`` whose
        denominator is of degree 2.

    Returns
    -------
    a_x, a_v : float
        The coefficients of the characteristic polynomial ``s² − a_v s − a_x``:
        ``a_v = trace A`` and ``a_x = −det A``; for a transfer function, from its
        denominator ``d2 s² + d1 s + d0`` made monic: ``a_v = −d1/d2``,
        ``a_x = −d0/d2``.

    Raises
    ------
    InvalidParameterError
        If ``sys`` is not a StateSpace or TransferFunction, is discrete-time (or of
        unspecified time base, ``dt=None``), has other than 2 states, is a MIMO
        transfer function, its denominator is not of degree 2, or a coefficient is
        complex or not finite.

    Notes
    -----
    The characteristic polynomial is invariant under a change of state basis
    ``A → T A T⁻¹``, so every realization of the same system gives the same pair
    (to rounding). The transfer function's denominator is taken as given: a factor
    it shares with the numerator is not cancelled. :func:`to_statespace` is the
    inverse: ``from_statespace(to_statespace(a_x, a_v)) == (a_x, a_v)`` exactly.

    Examples
    --------
    >>> import control
    >>> from_statespace(to_statespace(-4.0, -1.0))
    (-4.0, -1.0)
    >>> from_statespace(control.tf([1.0], [2.0, 2.0, 8.0]))
    (-4.0, -1.0)
    """
    import control

    if not isinstance(sys, (control.StateSpace, control.TransferFunction)):
        raise InvalidParameterError(
            "from_statespace takes a control.StateSpace or control.TransferFunction, "
            f"got {type(sys).__name__}"
        )
    kind = type(sys).__name__
    if sys.dt is None or sys.dt != 0:
        raise InvalidParameterError(
            f"from_statespace takes a continuous-time system (dt = 0); this {kind} has "
            f"dt = {sys.dt!r} (a discrete-time or unspecified time base)"
        )
    if isinstance(sys, control.StateSpace):
        a = as_finite_array(sys.A, "the StateSpace's A")
        if a.shape != (2, 2):
            states = a.shape[0] if a.ndim == 2 else a.size
            raise InvalidParameterError(
                f"from_statespace takes a system of 2 states (x and v); this StateSpace has "
                f"{states}"
            )
        a_v = float(a[0, 0] + a[1, 1])
        a_x = float(a[0, 1] * a[1, 0] - a[0, 0] * a[1, 1])
    else:
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise InvalidParameterError(
                f"from_statespace takes a SISO transfer function; this one has "
                f"{sys.ninputs} inputs and {sys.noutputs} outputs"
            )
        den = np.trim_zeros(np.atleast_1d(as_finite_array(sys.den[0][0], "the denominator")), "f")
        if den.size != 3:
            raise InvalidParameterError(
                "from_statespace takes a transfer function whose denominator is of degree 2, "
                f"got degree {max(den.size - 1, 0)}"
            )
        with np.errstate(over="ignore", under="ignore"):
            a_v = float(-den[1] / den[0])
            a_x = float(-den[2] / den[0])
    for name, value in (("a_x", a_x), ("a_v", a_v)):
        if not np.isfinite(value):
            raise InvalidParameterError(f"{name} of this {kind} overflows the float range")
    return a_x + 0.0, a_v + 0.0  # no -0.0 from a zero product
