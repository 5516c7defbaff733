"""The stable step of an SPH scene from its Jacobians, against the CFL rule ``dt ≤ C h/c``.

WCSPH codes choose the step from the acoustic CFL condition ``dt = C h / c``
with an empirical Courant number (``C = 0.25`` in Monaghan 1992 and PySPH's
WCSPH examples, 0.3 in Monaghan 1994). dampstab derives the step from the
linearization instead: the scene analysis
(:func:`dampstab.particles.analysis.analyze_scene`) turns the Jacobians of all
force terms into modal pairs ``(a_x, a_v)`` and
:func:`dampstab.accuracy.max_stable_step` answers for each. The ratio is the
*effective* Courant number of the method on this particle configuration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .._validation import InvalidParameterError
from .force import SPHForce

if TYPE_CHECKING:
    from ..particles.analysis import SceneAnalysis
    from ..particles.scene import Scene

__all__ = [
    "CFLComparison",
    "cfl_comparison",
    "whole_system_stable_step",
    "REFERENCE_COURANT_NUMBERS",
    "WHOLE_SYSTEM_LIMIT",
]

#: largest number of free coordinates for :func:`whole_system_stable_step` (dense eigenvalues
#: of a (k·N)² amplification matrix at every bisection step)
WHOLE_SYSTEM_LIMIT = 400

#: Courant numbers C in dt = C h / c of common WCSPH practice
REFERENCE_COURANT_NUMBERS: Mapping[str, float] = {
    "Monaghan (1992), PySPH WCSPH examples": 0.25,
    "Monaghan (1994) free-surface flows": 0.3,
}


@dataclass(frozen=True, eq=False)
class CFLComparison:
    """Jacobian-derived stable step of an SPH scene against ``dt ≤ C h/c``.

    Attributes
    ----------
    method : str
        Integrator registry name.
    params : Mapping[str, Any]
        Its parameters.
    sph : str
        Name of the SPH force term that defines ``h`` and ``c``.
    h : float
        Its smoothing length.
    sound_speed : float
        Its sound speed ``c`` (at rest).
    stable_step : float
        Largest stable step of the linearization (``inf`` if unconditionally stable).
    cfl_unit : float
        ``h / c``.
    courant_number : float
        Effective ``C = stable_step · c / h``: the CFL constant this method and
        configuration actually allow.
    max_frequency : float
        ``ω_max``, the highest undamped natural frequency.
    acoustic_courant_number : float
        ``2c/(h ω_max)``: the Courant number of the undamped central-difference
        limit ``dt = 2/ω_max``, a method-independent measure of the stiffness.
    limiting_a_x, limiting_a_v : float
        The mode that sets the step (NaN if none does).
    limited_by : str or None
        The force term that dominates that mode.
    exact_stable_step : float or None
        With ``exact=True``: :func:`whole_system_stable_step`, the limit of the
        whole linearized system (None otherwise).
    analysis : SceneAnalysis
        The full scene analysis behind these numbers.
    references : Mapping[str, float]
        Literature Courant numbers to compare with (:data:`REFERENCE_COURANT_NUMBERS`).
    """

    method: str
    params: Mapping[str, Any]
    sph: str
    h: float
    sound_speed: float
    stable_step: float
    cfl_unit: float
    courant_number: float
    max_frequency: float
    acoustic_courant_number: float
    limiting_a_x: float
    limiting_a_v: float
    limited_by: str | None
    exact_stable_step: float | None
    analysis: SceneAnalysis
    references: Mapping[str, float] = field(default_factory=lambda: dict(REFERENCE_COURANT_NUMBERS))

    def cfl_step(self, courant_number: float) -> float:
        """The step ``C h / c`` of the CFL rule with Courant number ``C``."""
        return float(courant_number) * self.cfl_unit


def cfl_comparison(
    scene: Scene,
    method: str,
    *,
    sph: str | None = None,
    x: ArrayLike | None = None,
    v: ArrayLike | None = None,
    about: str = "state",
    exact: bool = False,
    **params: Any,
) -> CFLComparison:
    """Compare a scene's Jacobian-derived stable step with the CFL rule ``dt ≤ C h/c``.

    Parameters
    ----------
    scene : Scene
        A particle scene with (at least) one :class:`SPHForce` term.
    method : str
        Integrator registry name (see :data:`dampstab.integrators.METHODS`).
    sph : str, optional
        Name of the SPH force term whose ``h`` and ``c`` define the CFL unit;
        needed only if the scene has several.
    x, v : array_like, shape (n, d), optional
        State to linearize about (the scene's initial state by default).
    about : {"state", "rest"}, optional
        Linearize about the state, or about the static equilibrium found from it
        (see :func:`~dampstab.particles.analysis.analyze_scene`).
    exact : bool, optional
        Also compute :func:`whole_system_stable_step` (small scenes only).
    **params
        Integrator parameters (e.g. Newmark's ``beta``).

    Returns
    -------
    CFLComparison

    Notes
    -----
    All force terms enter the Jacobians (over the free dofs); the stable step is
    the scene analysis' ``stable_step[method]`` and the effective Courant number
    ``C = dt_stable c / h``. For the undamped central-difference family
    ``dt_stable = 2/ω_max``, i.e. ``C = acoustic_courant_number``; viscosity
    lowers it for explicit methods.

    SPH viscosity makes the damping non-modal (``F_v`` does not commute with
    ``F_x``); the scene analysis then pairs the quadratic eigenvalues into
    decoupled 2×2 systems, which is exact for Runge-Kutta-type methods but an
    estimate for the second-order ones (symplectic Euler, Newmark): on the 1-D
    column of the tests it is 5 % optimistic at ``α = 0.5``. ``exact=True``
    checks it against the whole system.

    Examples
    --------
    >>> import numpy as np
    >>> from dampstab.particles import Scene
    >>> x = np.arange(12.0)[:, None] * 0.1
    >>> water = SPHForce.with_sound_speed(0.13, 1000.0, 10.0, eos="linear")
    >>> result = cfl_comparison(Scene(x, 100.0, [water], fixed=[0, 11]), "central_difference")
    >>> bool(result.courant_number > 1.0), result.limited_by
    (True, 'sph')
    """
    from ..particles.analysis import analyze_scene

    terms = [t for t in scene.force_terms if isinstance(t, SPHForce)]
    if sph is not None:
        terms = [t for t in terms if t.name == sph]
        if not terms:
            raise InvalidParameterError(f"the scene has no SPH force term named {sph!r}")
    if not terms:
        raise InvalidParameterError("the scene has no SPH force term (type = 'sph')")
    if len(terms) > 1:
        names = ", ".join(t.name for t in terms)
        raise InvalidParameterError(
            f"the scene has several SPH force terms ({names}): choose one with sph="
        )
    force = terms[0]
    analysis = analyze_scene(
        scene, x, v, about=about, methods={method: dict(params)}, reference_method=method
    )
    stable = float(analysis.stable_step[method])
    limiting = analysis.limiting_mode[method]
    c = force.sound_speed
    unit = force.h / c
    omega_max = float(analysis.omega_max)
    exact_step = (
        whole_system_stable_step(scene, method, x=x, v=v, guess=stable, **params) if exact else None
    )
    return CFLComparison(
        method=method,
        params=dict(params),
        sph=force.name,
        h=force.h,
        sound_speed=c,
        stable_step=stable,
        cfl_unit=unit,
        courant_number=stable / unit,
        max_frequency=omega_max,
        acoustic_courant_number=2.0 / (omega_max * unit) if omega_max > 0 else float("inf"),
        limiting_a_x=float("nan") if limiting is None else float(analysis.a_x[limiting]),
        limiting_a_v=float("nan") if limiting is None else float(analysis.a_v[limiting]),
        limited_by=analysis.limited_by,
        exact_stable_step=exact_step,
        analysis=analysis,
    )


class _LinearizedScene:
    """``x'' = A_x x + A_v v`` over the free coordinates, on batches of states (N, B).

    The :class:`~dampstab.integrators.SecondOrderProblem` of the linearization, so the
    integrators' own ``step`` gives the whole system's amplification matrix.
    """

    linear = True

    def __init__(self, a_x: NDArray[np.float64], a_v: NDArray[np.float64]) -> None:
        self.a_x, self.a_v = a_x, a_v
        self._eye = np.eye(a_x.shape[0])

    def acceleration(self, x: Any, v: Any) -> Any:
        return self.a_x @ x + self.a_v @ v

    def solve(self, x: Any, v: Any, cx: Any, cv: Any, rhs: Any) -> Any:
        return np.linalg.solve(self._eye - cx * self.a_x - cv * self.a_v, rhs)


def whole_system_stable_step(
    scene: Scene,
    method: str,
    *,
    x: ArrayLike | None = None,
    v: ArrayLike | None = None,
    guess: float | None = None,
    rtol: float = 1e-4,
    **params: Any,
) -> float:
    """Largest stable step of ``method`` on the whole linearized scene (no modal decoupling).

    Parameters
    ----------
    scene : Scene
        At most :data:`WHOLE_SYSTEM_LIMIT` free coordinates.
    method : str
        Integrator registry name.
    x, v : array_like, shape (n, d), optional
        State to linearize about (default: the scene's initial state).
    guess : float, optional
        Starting step for the bracket (e.g. the scene analysis' estimate).
    rtol : float, optional
        Relative accuracy of the bisection.
    **params
        Integrator parameters.

    Returns
    -------
    float
        ``sup h`` with spectral radius ``ρ(G(h)) <= 1`` (to 1e-8), where ``G`` is the
        integrator's own step applied to the unit states of ``M q'' = F_x q + F_v q'``
        over the free coordinates; ``inf`` if no step up to 1000 × the guess is
        unstable (beyond that the round-off of huge steps blurs ``ρ = 1``); ``nan``
        if even tiny steps grow (a growing, ill-posed mode).

    Notes
    -----
    Assumes the stable steps form an interval ``(0, h*]``, as they do for the
    registry's methods on passive systems. Cost: dense eigenvalues of a
    ``(k N)²`` matrix per bisection step.
    """
    from .. import integrators

    free = scene.free_dofs
    if free.size > WHOLE_SYSTEM_LIMIT:
        raise InvalidParameterError(
            f"whole_system_stable_step handles at most {WHOLE_SYSTEM_LIMIT} free coordinates, "
            f"the scene has {free.size}"
        )
    integrator = integrators.get(method, **params)
    f_x, f_v = (sp.csr_matrix(j)[free][:, free].toarray() for j in scene.jacobians(x, v))
    inverse_mass = 1.0 / scene.mass_vector[free][:, None]
    problem = _LinearizedScene(inverse_mass * f_x, inverse_mass * f_v)
    n, k = free.size, integrator.state_size
    basis = np.eye(k * n)
    unit_states = tuple(basis[c * n : (c + 1) * n] for c in range(k))

    def unstable(step: float) -> bool:
        g = np.vstack(integrator.step(problem, unit_states, step))
        return bool(np.abs(np.linalg.eigvals(g)).max() > 1.0 + 1e-8)

    if guess is None or not math.isfinite(guess) or guess <= 0:
        omega2 = max(float(np.abs(np.linalg.eigvals(problem.a_x)).max()), 1e-300)
        guess = 2.0 / math.sqrt(omega2)
    if unstable(1e-6 * guess):
        return float("nan")
    low, high = 1e-6 * guess, guess
    while not unstable(high):
        low, high = high, 2.0 * high
        if high > 1e3 * guess:
            return float("inf")
    while high - low > rtol * low:
        middle = 0.5 * (low + high)
        if unstable(middle):
            high = middle
        else:
            low = middle
    return low
