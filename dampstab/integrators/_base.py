"""The base class of the integrators, the registry and the amplification matrix.

See :mod:`dampstab.integrators` for the overview and :class:`Integrator` for
the extension contract.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dampstab._validation import (
    InvalidParameterError,
    UnknownMethodError,
    as_finite_array,
    broadcast_named,
    check_choice,
    check_in_range,
    check_positive,
)
from dampstab.integrators._problem import LinearOscillator, SecondOrderProblem, State


def _keep_number(value: Any, name: str, low: float, high: float) -> Any:
    """Validate a scalar parameter in [low, high]; keep sympy numbers exact, else float."""
    x = check_in_range(value, name, low, high)
    return value if type(value).__module__.startswith("sympy") else x


@dataclass(frozen=True)
class Integrator:
    """Base class of the integrators of ``x'' = a(x, v)``.

    An integrator is an immutable object whose dataclass fields are its
    (validated) parameters and whose class variables are its metadata.

    To add an integrator:

    1. Subclass :class:`Integrator` as a ``@dataclass(frozen=True)``; declare the
       parameters as fields and validate them in ``__post_init__`` (raise
       :class:`~dampstab._validation.InvalidParameterError` naming the parameter
       and its range).
    2. Set the class variables ``name`` (the registry key), ``description``,
       ``order``, ``implicit``, ``symplectic``, ``state_size`` (``k``),
       ``state_time_powers``, ``force_evaluations`` and ``linear_solves``.
    3. Implement ``step(problem, state, h)`` with arithmetic on
       ``problem.acceleration`` and, for implicit stages, :func:`solve_stage`
       (never ``np.asarray`` on the state: symbolic problems are stepped too).
       Override ``start`` and ``unpack`` if the state is not ``(x, v)``, and
       ``change_step`` (with ``max_step_growth``) if a multistep history can be
       re-placed at a new step instead of restarting.
    4. Set ``unconditionally_stable = True`` if every step is stable on every
       well-posed system (A-stable and the like; cite the proof). Otherwise, if a
       closed-form stability limit is known, override
       :meth:`closed_form_max_stable_step` (with its reference); else
       :func:`dampstab.max_stable_step` searches numerically.
    5. Give an independent reference: :meth:`reference_amplification` (the
       amplification matrix from the literature, in sympy, not from ``step``)
       and ``examples`` (parameter sets the generic tests check).
    6. Decorate the class with ``@register``. It then appears in :data:`METHODS`,
       the CLI and the generic tests (parametrized over the registry).

    Everything else the analysis needs is derived from ``step`` once per class
    (:mod:`dampstab.integrators._derive`, sympy, on first use): the
    characteristic polynomial of ``G̃ − I`` (:meth:`increment_polynomial`),
    ``det G̃`` (:meth:`unit_step_determinant`), ``R(z)`` where ``G = R(hA)``
    (:meth:`stability_function` and its increment and modulus excess) and, with
    ``collected_unit_step = True``, ``G̃`` in collected form
    (:meth:`unit_step_matrix`) where stepping the unit states in floating point
    cancels. A hand-written closed form overrides a derived hook only where the
    derived path cannot reach the accuracy needed at the extremes; it cites its
    reference and a test holds it against the derived path.

    Attributes
    ----------
    name : str
        Registry key.
    description : str
        One line for tables and ``--help``.
    order : int
        Order of accuracy (global error ``O(h^order)``).
    implicit : bool
        Whether the new position depends implicitly on itself, so the step needs
        the stiffness Jacobian ``∂a/∂x``. (Central difference solves with
        ``I − h/2 ∂a/∂v`` only when the force depends on velocity; it counts as
        explicit, with ``linear_solves = 1``.)
    symplectic : bool
        Whether the map is symplectic for ``a = a(x)`` (canonical form).
    state_size : int
        ``k``: the number of arrays in a state, and the size of the amplification
        matrix.
    state_time_powers : tuple of int
        The power of time in each state component's units relative to position
        (``x``: 0, ``v``: 1, ``a``: 2); used to scale the amplification matrix to
        the dimensionless form that depends on ``(h² a_x, h a_v)`` only.
    force_evaluations : int
        Calls of ``a(x, v)`` per step on a linear problem.
    linear_solves : int
        Calls of ``solve`` per step on a linear problem (Newton: one per
        iteration on a non-linear one).
    unconditionally_stable : bool
        Stable at every step on every well-posed system (``a_x ≤ 0``,
        ``a_v ≤ 0``, not both 0): :meth:`closed_form_max_stable_step` is inf.
    max_step_growth : float
        The largest ratio ``h_new/h_old`` of one step to the one before that keeps
        :meth:`change_step`'s re-placed history zero-stable (inf: no limit).
    collected_unit_step : bool
        :meth:`unit_step_matrix` from the derived, collected ``G̃`` instead of
        stepping the unit states in floating point (which cancels at stiff
        steps for predictor–corrector forms).
    examples : tuple of dict
        Parameter sets for the generic tests (``({},)``: the defaults).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    order: ClassVar[int] = 0
    implicit: ClassVar[bool] = False
    symplectic: ClassVar[bool] = False
    state_size: ClassVar[int] = 2
    state_time_powers: ClassVar[tuple[int, ...]] = (0, 1)
    force_evaluations: ClassVar[int] = 1
    linear_solves: ClassVar[int] = 0
    unconditionally_stable: ClassVar[bool] = False
    collected_unit_step: ClassVar[bool] = False
    max_step_growth: ClassVar[float] = math.inf
    examples: ClassVar[tuple[dict[str, Any], ...]] = ({},)

    # ---- the time-stepping face
    def start(self, problem: SecondOrderProblem, x0: Any, v0: Any, h: Any) -> State:
        """The state at ``t = 0`` from the initial position and velocity."""
        return (x0, v0)

    def step(self, problem: SecondOrderProblem, state: State, h: Any) -> State:
        """One step of size ``h``; returns the new state."""
        raise NotImplementedError

    def unpack(self, state: State) -> tuple[Any, Any]:
        """The current ``(x, v)`` of a state."""
        return state[0], state[1]

    def change_step(
        self, problem: SecondOrderProblem, state: State, h_old: Any, h_new: Any
    ) -> State | None:
        """A state whose history is for steps of ``h_new``, from one whose history is for
        ``h_old`` -- or None (the default): a change of step then restarts the method from
        the state's ``(x, v)`` (:meth:`start`), which one-step methods do exactly."""
        return None

    # ---- the analysis face
    def closed_form_max_stable_step(
        self, a_x: NDArray[np.float64], a_v: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """Closed-form largest stable step for well-posed systems, or None.

        Called by :func:`dampstab.max_stable_step` with broadcast arrays of
        systems that are neither ill-posed nor free. Entries that are NaN (or a
        None result) are found by the numeric boundary search instead. The
        default: inf if :attr:`unconditionally_stable`, else None.
        """
        if self.unconditionally_stable:
            return np.full(np.broadcast_shapes(np.shape(a_x), np.shape(a_v)), np.inf)
        return None

    def reference_amplification(self, h: Any, a_x: Any, a_v: Any) -> Any:
        """The amplification matrix from the literature, independent of :meth:`step`.

        A ``sympy.Matrix`` for sympy ``h``, ``a_x``, ``a_v`` (exact parameters:
        the generic tests call it on an integrator whose floats are made exact);
        the tests hold the stepped G against it. None if the method has none.
        """
        return None

    def _derived(self) -> Any:
        # sympy is imported here, on the first analysis of a method (and _derive imports this
        # module: an import cycle)
        from dampstab.integrators import _derive

        return _derive.analysis(numeric(self))

    def rational_stability_function(self) -> Any:
        """``R(z)`` as a :class:`~dampstab.integrators.rk.StabilityFunction` if
        ``G = R(hA)`` on linear problems (derived from the step), else None."""
        return self._derived().stability

    def stability_function(self, z: NDArray[np.complex128]) -> NDArray[np.complex128] | None:
        """``R(z)`` if ``G = R(hA)`` on linear problems (Runge–Kutta type), else None.

        Then the roots of G are exactly ``R(λ h)`` and :mod:`dampstab.accuracy`
        evaluates them at the accurately known eigenvalues instead of
        diagonalizing G (robust at stiff steps). A test checks ``eig G = R(λh)``.
        """
        r = self.rational_stability_function()
        return None if r is None else r(z)

    def stability_function_increment(
        self, z: NDArray[np.complex128]
    ) -> NDArray[np.complex128] | None:
        """``R(z) − 1`` without cancellation (with :meth:`stability_function`), or None.

        At small steps ``R(λh) = 1 + O(h)`` rounds to 1 and the roots' logarithm
        ``ln g = λh + …`` is lost; from ``R − 1`` it is ``log1p``-accurate.
        """
        r = self.rational_stability_function()
        return None if r is None else r.increment(z)

    def stability_modulus_excess(self, z: NDArray[np.float64 | np.complex128]) -> Any:
        """``|R(z)|² − 1`` without cancellation (with :meth:`stability_function`), or None."""
        r = self.rational_stability_function()
        return None if r is None else r.modulus_excess(z)

    def increment_polynomial(self) -> NDArray[np.float64] | None:
        """Characteristic polynomial of ``G̃(p, q) − I`` as linear forms in ``(1, p, q)``, or None.

        An array ``c`` of shape ``(k + 1, 3)``: the polynomial in ``w = g − 1``
        is ``Σ_i (c[i, 0] + c[i, 1] p + c[i, 2] q) w^i`` (times the denominator
        of ``G̃``). Derived with sympy from :meth:`step`; None where the
        coefficients are not linear in ``(p, q)`` (multi-stage methods). So the
        roots near ``g = 1`` are accurate relative to ``g − 1`` at any step and
        the discriminant that decides the numerical regime carries no
        cancellation from the leading 1s of ``G = I + O(h)``.
        """
        return self._derived().increment_polynomial

    def unit_step_determinant(
        self, p: NDArray[np.float64], q: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """``det G̃(p, q)`` (k = 2, derived from :meth:`step`), or None.

        The product of the roots; from the entries it cancels to nothing when
        one root is tiny (stiff over-damped systems), so :mod:`dampstab.accuracy`
        takes the small root from it.
        """
        det = self._derived().determinant
        if det is None:
            return None
        shape = np.broadcast_shapes(np.shape(p), np.shape(q))
        return np.asarray(det(p, q), dtype=float) * np.ones(shape)

    def multistep_roots(self, z: NDArray[np.complex128]) -> Any:
        """``(principal, spurious)`` roots per eigenvalue ``z = λh`` for linear
        multistep methods whose G decouples by eigenvalue (BDF2), else None."""
        return None

    def unit_step_matrix(
        self, p: NDArray[np.float64], q: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The dimensionless amplification matrix for ``p = h² a_x``, ``q = h a_v``.

        The step with ``h = 1`` of :class:`LinearOscillator` ``(p, q)`` applied to
        the unit states, vectorized: shape ``(..., k, k)``. The state is scaled
        by ``h^state_time_powers`` so the result depends on ``(p, q)`` only. With
        :attr:`collected_unit_step` the same map from its derived, collected form.
        """
        if self.collected_unit_step:
            return self._derived().matrix(p, q)
        k = self.state_size
        problem = LinearOscillator(p[..., None], q[..., None])
        eye = np.eye(k)
        columns = self.step(problem, tuple(eye[i] for i in range(k)), 1.0)
        shape = np.broadcast_shapes(p.shape, q.shape) + (k,)
        return np.stack([np.broadcast_to(c, shape) for c in columns], axis=-2)

    # ---- conveniences
    @property
    def params(self) -> dict[str, Any]:
        """The parameters (the ``init`` dataclass fields) as a dict."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.init}

    @property
    def cost(self) -> str:
        """``"<force evaluations> f + <solves> solve"`` per step, for tables."""
        return f"{self.force_evaluations} f + {self.linear_solves} solve"


#: name -> integrator class: the single registry (dispatcher, CLI choices, docs, tests).
METHODS: dict[str, type[Integrator]] = {}


def register(cls: type[Integrator]) -> type[Integrator]:
    """Class decorator: add an integrator class to :data:`METHODS` under ``cls.name``."""
    if not cls.name or cls.name in METHODS:
        raise ValueError(f"integrator name {cls.name!r} is empty or already registered")
    METHODS[cls.name] = cls
    return cls


def get(name: str | Integrator, **params: Any) -> Integrator:
    """The integrator registered as ``name``, with parameters ``params``.

    Parameters
    ----------
    name : str or Integrator
        A key of :data:`METHODS` (an :class:`Integrator` instance is returned
        as is, and then ``params`` must be empty).
    **params
        The integrator's parameters (e.g. ``beta``, ``gamma`` for ``newmark``).

    Raises
    ------
    UnknownMethodError
        If ``name`` is not registered (the message lists the choices).
    InvalidParameterError
        If a parameter is unknown or out of range.

    Examples
    --------
    >>> get("hht", alpha=-0.1).gamma
    0.6
    >>> get("rk5")
    Traceback (most recent call last):
    ...
    dampstab._validation.UnknownMethodError: unknown method 'rk5'; choose one of: ...
    """
    if isinstance(name, Integrator):
        if params:
            raise InvalidParameterError(
                f"parameters {sorted(params)} given with an integrator instance {name!r}"
            )
        return name
    if not isinstance(name, str) or name not in METHODS:
        raise UnknownMethodError(
            f"unknown method {name!r}; choose one of: {', '.join(sorted(METHODS))}"
        )
    cls = METHODS[name]
    allowed = [f.name for f in fields(cls) if f.init]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        accepted = ", ".join(allowed) if allowed else "none"
        raise InvalidParameterError(
            f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for "
            f"method {name!r}; accepted: {accepted}"
        )
    return cls(**params)


def method_parameters(
    methods: str | Sequence[str] | Mapping[str, Mapping[str, Any] | None] | None,
    *,
    at_least_one: bool = False,
) -> dict[str, dict[str, Any]]:
    """A selection of registry methods as ``{name: parameters}``, validated.

    Parameters
    ----------
    methods : None, str, sequence of str or mapping of str to mapping
        None: every method of :data:`METHODS`, with its default parameters; a
        name: that method; a sequence of names: those, with default parameters; a
        mapping: name -> the method's parameters (None or ``{}`` for the defaults).
    at_least_one : bool, optional
        Refuse an empty selection (default: an empty one gives ``{}``).

    Returns
    -------
    dict of str to dict
        The names in the order given (registry order for None), each with a new
        dict of its parameters. The parameters themselves are checked by :func:`get`.

    Raises
    ------
    UnknownMethodError
        For a name that is not in :data:`METHODS` (the message lists the choices).
    InvalidParameterError
        For a name that is not a string, a name given twice, parameters that are not
        a mapping, or (``at_least_one``) an empty selection.

    Examples
    --------
    >>> method_parameters(["verlet", "rk4"])
    {'verlet': {}, 'rk4': {}}
    >>> method_parameters({"newmark": {"beta": 0.3}, "rk4": None})
    {'newmark': {'beta': 0.3}, 'rk4': {}}
    >>> method_parameters(["rk4", "rk4"])
    Traceback (most recent call last):
    ...
    dampstab._validation.InvalidParameterError: method 'rk4' is given twice
    """
    if methods is None:
        return {name: {} for name in METHODS}
    if isinstance(methods, str):
        methods = [methods]
    if isinstance(methods, Mapping):
        items = list(methods.items())
    elif isinstance(methods, Iterable) and not isinstance(methods, (bytes, bytearray)):
        items = [(name, None) for name in methods]
    else:
        raise InvalidParameterError(
            f"methods must be a method name, a sequence of names or a mapping of names to "
            f"parameters, got {type(methods).__name__}"
        )
    out: dict[str, dict[str, Any]] = {}
    for name, params in items:
        if not isinstance(name, str):
            raise InvalidParameterError(f"methods must be names, got {name!r}")
        check_choice(name, "method", METHODS)
        if name in out:
            raise InvalidParameterError(f"method {name!r} is given twice")
        if params is not None and not isinstance(params, Mapping):
            raise InvalidParameterError(
                f"the parameters of method {name!r} must be a mapping, got {params!r}"
            )
        out[name] = dict(params or {})
    if at_least_one and not out:
        raise InvalidParameterError("methods must name at least one integrator")
    return out


# ---------------------------------------------------------------- helpers for references


def _reference_system(a_x: Any, a_v: Any) -> Any:
    """``A = [[0, 1], [a_x, a_v]]`` as a ``sympy.Matrix`` (for :meth:`reference_amplification`)."""
    import sympy

    return sympy.Matrix([[0, 1], [a_x, a_v]])


def _reference_solution(unknowns: list[Any], equations: list[Any], state: list[Any]) -> Any:
    """``G = ∂(unknowns)/∂(state)`` of linear step equations, solved with sympy."""
    import sympy

    solution = sympy.solve(equations, unknowns, dict=True)[0]
    return sympy.Matrix([[sympy.diff(solution[u], s) for s in state] for u in unknowns])


# ---------------------------------------------------------------- helpers for closed forms


def _magnitudes(a_x: NDArray[np.float64], a_v: NDArray[np.float64]):
    """|a_x| and |a_v| for the closed forms below (which assume a_x ≤ 0, a_v ≤ 0)."""
    return -a_x, -a_v


def _first_root_of_quadratic(b: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest h > 0 with ``2 + b h + c h² = 0``; inf if the quadratic stays positive.

    With ``u = 1/h`` the first zero in h is at the largest root of
    ``2u² + b u + c``, ``u = (−b + s)/4``, ``s = √(b² − 8c)``; written without
    cancellation, and with every intermediate halved (``s/2 = √((b/2)² − 2c)``
    via ``hypot``, ``√(2|c|) = √2·√|c|``) so that nothing overflows unless the
    result itself is out of range, for ``|b|``, ``|c|`` up to the largest float.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        bb, cc = np.broadcast_arrays(np.asarray(b, float), np.asarray(c, float))
        half_b = 0.5 * bb
        # √(2|c|), correctly rounded unless 2|c| would overflow
        r = np.where(
            np.abs(cc) < 1e300, np.sqrt(2.0 * np.abs(cc)), math.sqrt(2.0) * np.sqrt(np.abs(cc))
        )
        s_neg_c = np.hypot(half_b, r)  # c ≤ 0: s/2 = √((b/2)² + 2|c|)
        s_pos_c = np.sqrt(np.clip(np.abs(half_b) - r, 0.0, None)) * np.sqrt(np.abs(half_b) + r)
        real = (cc <= 0) | (np.abs(half_b) >= r)
        half_s = np.where(cc <= 0, s_neg_c, s_pos_c)
        out = np.full(bb.shape, np.inf)
        # b ≤ 0: h = 4/(s − b) = 2/(s/2 − b/2), no cancellation.
        neg = real & (bb <= 0) & ((half_s - half_b) > 0)
        out = np.where(neg, 2.0 / np.where(neg, half_s - half_b, 1.0), out)
        # b > 0: a positive root needs c < 0; h = (s + b)/(−2c) = (s/2 + b/2)/(−c).
        pos = real & (bb > 0) & (cc < 0)
        out = np.where(pos, (half_s + half_b) / np.where(pos, -cc, 1.0), out)
    return out


# ---------------------------------------------------------------- the amplification matrix


def numeric(integrator: Integrator) -> Integrator:
    """The integrator with float parameters (sympy-valued parameters are converted).

    The numeric analysis always runs in float64; symbolic parameters are for
    stepping symbolic problems only.
    """
    exact = {k: v for k, v in integrator.params.items() if not isinstance(v, float)}
    return (
        dataclasses.replace(integrator, **{k: float(v) for k, v in exact.items()})
        if exact
        else integrator
    )


def dimensionless_step(
    h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Validate and broadcast ``h, a_x, a_v``; return ``(h, p, q)``, ``p = h²a_x``, ``q = h a_v``.

    ``p`` is formed as ``(h a_x) h``, which over/underflows only if ``h² a_x``
    does (``|a_x|`` is finite).
    """
    h_arr = check_positive(h, "h")
    ax, av = as_finite_array(a_x, "a_x"), as_finite_array(a_v, "a_v")
    h_arr, ax, av = broadcast_named(h=h_arr, a_x=ax, a_v=av)
    with np.errstate(over="ignore", under="ignore"):
        p = (h_arr * ax) * h_arr
        q = h_arr * av
    return h_arr, p, q


def _scale_matrix(
    g: NDArray[np.float64], h: NDArray[np.float64], powers: tuple[int, ...]
) -> NDArray[np.float64]:
    """``G_ij = G̃_ij h^(powers_j − powers_i)`` (undo the dimensionless state scaling)."""
    pw = np.asarray(powers)
    exponent = pw[None, :] - pw[:, None]
    if not np.any(exponent):
        return g
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        return g * np.power(h[..., None, None], exponent)


def amplification_matrix(
    method: str | Integrator, h: ArrayLike, a_x: ArrayLike, a_v: ArrayLike, **params: Any
) -> NDArray[np.float64]:
    """The amplification matrix of an integrator on ``x'' = a_x x + a_v v``.

    Parameters
    ----------
    method : str or Integrator
        A key of :data:`METHODS` or an integrator object.
    h : array_like, shape (...)
        Step sizes, > 0.
    a_x, a_v : array_like, shape (...)
        The systems; ``h``, ``a_x`` and ``a_v`` broadcast.
    **params
        The integrator's parameters.

    Returns
    -------
    G : ndarray, shape (..., k, k)
        ``state_{n+1} = G state_n`` on the method's state: ``(x, v)`` (k = 2),
        ``(x, v, a)`` for HHT and generalized-α (k = 3), ``(x_n, v_n, x_{n−1},
        v_{n−1})`` for BDF2 (k = 4).

    Notes
    -----
    G is the integrator's own ``step`` applied to the unit states of
    :class:`LinearOscillator`, vectorized. It is computed in the dimensionless
    form ``G̃(p, q)``, ``p = h²a_x``, ``q = h a_v`` (step ``h = 1`` on the state
    scaled by ``h^state_time_powers``) and scaled back, so extreme ``h`` and
    coefficients (1e-300 … 1e300) do not over/underflow in intermediate steps.
    Where an implicit step is singular (``1 − c_x a_x − c_v a_v = 0``, only for
    ill-posed systems) the entries are ±inf or nan, without warnings.

    Examples
    --------
    >>> G = amplification_matrix("backward_euler", [0.1, 1.0], -1.0, -0.2)
    >>> G.shape
    (2, 2, 2)
    >>> import numpy as np
    >>> bool(np.allclose(G[1], np.linalg.inv(np.eye(2) - np.array([[0, 1], [-1, -0.2]]))))
    True
    """
    integrator = numeric(get(method, **params))
    h_arr, p, q = dimensionless_step(h, a_x, a_v)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        g = integrator.unit_step_matrix(p, q)
    return _scale_matrix(g, h_arr, integrator.state_time_powers)
