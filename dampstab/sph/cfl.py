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

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

from .._validation import InvalidParameterError
from ..particles.analysis import analyze_scene
from .force import SPHForce

if TYPE_CHECKING:
    from ..particles.analysis import SceneAnalysis
    from ..particles.scene import Scene

__all__ = [
    "CFLComparison",
    "cfl_comparison",
    "REFERENCE_COURANT_NUMBERS",
]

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
        Largest stable step of the whole linearization (``inf`` if unconditionally
        stable): the scene analysis's ``stable_step[method]``.
    step_kind : str
        What that step is: ``"exact"``, ``"lower bound"`` or ``"estimate"``
        (:attr:`~dampstab.particles.analysis.SceneAnalysis.step_kind`).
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
    step_kind: str
    cfl_unit: float
    courant_number: float
    max_frequency: float
    acoustic_courant_number: float
    limiting_a_x: float
    limiting_a_v: float
    limited_by: str | None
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
    ``F_x``): the modes then do not decouple the second-order methods (symplectic
    Euler, Newmark), and the scene analysis gives the limit of the whole linearized
    system (dense scenes) or a proven lower bound of it (``step_kind``).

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
    return CFLComparison(
        method=method,
        params=dict(params),
        sph=force.name,
        h=force.h,
        sound_speed=c,
        stable_step=stable,
        step_kind=analysis.step_kind[method],
        cfl_unit=unit,
        courant_number=stable / unit,
        max_frequency=omega_max,
        acoustic_courant_number=2.0 / (omega_max * unit) if omega_max > 0 else float("inf"),
        limiting_a_x=float("nan") if limiting is None else float(analysis.a_x[limiting]),
        limiting_a_v=float("nan") if limiting is None else float(analysis.a_v[limiting]),
        limited_by=analysis.limited_by,
        analysis=analysis,
    )
