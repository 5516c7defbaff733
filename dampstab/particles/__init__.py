"""Particle scenes: masses moved by composable forces with analytic Jacobians.

A :class:`Scene` holds particles (masses, positions, velocities, pins) and a
tuple of force terms (:mod:`~dampstab.particles.forces`). Its Jacobians give the
modes, their regimes and each integrator's largest stable step
(:mod:`~dampstab.particles.analysis`), and :func:`simulate` steps it with the
same integrator objects (:mod:`~dampstab.particles.simulate`).

>>> import dampstab.particles as particles
>>> scene = particles.chain(4, k=1.0, c=0.0, mass=1.0)
>>> scene.free_dofs.size
4
"""

from __future__ import annotations

from dampstab.particles.analysis import SceneAnalysis, analyze_scene, scene_stable_step
from dampstab.particles.forces import (
    FORCE_TYPES,
    AnchorSprings,
    Force,
    Gravity,
    LinearDrag,
    Springs,
)
from dampstab.particles.generators import chain, grid, random_block
from dampstab.particles.mesh import from_mesh
from dampstab.particles.scene import (
    IntegratorSettings,
    Scene,
    SceneProblem,
)
from dampstab.particles.scene_file import load_scene, scene_from_dict
from dampstab.particles.simulate import SimulationDiverged, Trajectory, number_of_steps, simulate

__all__ = [
    "FORCE_TYPES",
    "AnchorSprings",
    "Force",
    "Gravity",
    "IntegratorSettings",
    "LinearDrag",
    "Scene",
    "SceneAnalysis",
    "SceneProblem",
    "SimulationDiverged",
    "Springs",
    "Trajectory",
    "analyze_scene",
    "chain",
    "from_mesh",
    "grid",
    "load_scene",
    "number_of_steps",
    "random_block",
    "scene_from_dict",
    "scene_stable_step",
    "simulate",
]
