"""Reading a scene file (TOML): :func:`load_scene` and :func:`scene_from_dict`.

The keys are described in :mod:`dampstab.particles.scene`, which writes the same files
(:meth:`~dampstab.particles.scene.Scene.to_toml`); a ``[mesh]`` table is read by
:mod:`dampstab.particles.mesh`.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dampstab._io import (
    SCENE_MAX_BYTES,
    TOML_MAX_DEPTH,
    InputFileError,
    check_toml_depth,
    read_limited,
)
from dampstab._validation import DampstabError, SceneError
from dampstab.integrators import METHODS
from dampstab.particles._scene_file import _read_particles
from dampstab.particles.forces import ConfigTable, Force, SceneInfo, _short_repr, force_type
from dampstab.particles.mesh import mesh_parts_from_table
from dampstab.particles.scene import IntegratorSettings, Scene, _readonly

__all__ = ["load_scene", "scene_from_dict"]

_TOP_LEVEL_KEYS = ("dimension", "particles", "forces", "integrator")


def load_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene file (TOML).

    The file must be a regular file of at most :data:`dampstab._io.SCENE_MAX_BYTES`
    (64 MiB) of UTF-8 text (a leading byte order mark is accepted), with arrays
    and inline tables nested at most :data:`dampstab._io.TOML_MAX_DEPTH` (64) deep.

    Parameters
    ----------
    path : path-like
        The scene file; :mod:`dampstab.particles.scene` describes its keys.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        For invalid TOML or any bad key; the message names the file and the key. Also
        for a file that is not a regular file (``/dev/zero``, a FIFO), too large, or
        nested too deeply (the message states the limit).
    OSError
        If the file cannot be opened.
    """
    path = Path(path)
    label = str(path)
    try:
        raw = read_limited(path, SCENE_MAX_BYTES, "scene file")
    except InputFileError as exc:
        raise SceneError(str(exc)) from None
    try:
        # utf-8-sig: a byte order mark (as some editors write) is not part of the TOML
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{label}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        check_toml_depth(text, TOML_MAX_DEPTH, label)
        data = tomllib.loads(text)
    except InputFileError as exc:
        raise SceneError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{label}: invalid TOML: {exc}") from None
    except (ValueError, RecursionError) as exc:
        # e.g. an integer of more than sys.get_int_max_str_digits() digits
        raise SceneError(f"{label}: invalid TOML: {exc}") from None
    return scene_from_dict(data, source=label, path=path)


def scene_from_dict(
    data: Mapping[str, Any], *, source: str = "<scene>", path: Path | None = None
) -> Scene:
    """Build a scene from the parsed contents of a scene file (same schema and errors).

    Examples
    --------
    >>> scene = scene_from_dict({
    ...     "dimension": 1,
    ...     "particles": {"mass": 1.0, "positions": [0.0, 1.0], "fixed": [0]},
    ...     "forces": [{"type": "springs", "pairs": [[0, 1]], "k": 9.0}],
    ... })
    >>> scene.stable_step("symplectic_euler")  # doctest: +SKIP
    0.666...
    >>> scene_from_dict({"dimension": 4})
    Traceback (most recent call last):
    ...
    dampstab._validation.SceneError: <scene>: dimension must be 1, 2 or 3, got 4
    """
    top = ConfigTable(data, source)
    # a [mesh] table (dampstab.particles.mesh) stands for [particles] and the mesh's springs;
    # the scene's dimension is then the mesh's unless given
    has_mesh = top.has("mesh")
    dim = top.take_raw("dimension", None) if has_mesh else top.take_raw("dimension")
    if dim is not None and (isinstance(dim, bool) or not isinstance(dim, int)):
        raise SceneError(
            f"{source}: dimension must be an integer 1, 2 or 3, got {_short_repr(dim)}"
        )
    if dim is not None and dim not in (1, 2, 3):
        raise SceneError(f"{source}: dimension must be 1, 2 or 3, got {_short_repr(dim)}")
    particles_table = top.take_raw("particles", None) if has_mesh else top.take_raw("particles")
    forces_list = top.take_raw("forces", [])
    integrator_table = top.take_raw("integrator", None)
    mesh_table = top.take_raw("mesh", None)
    top.finish()

    mesh_terms: tuple[Force, ...] = ()
    if has_mesh:
        if particles_table is not None:
            raise SceneError(f"{source}: give [mesh] or [particles], not both")
        parts = mesh_parts_from_table(mesh_table, dim, where=f"{source}: mesh", path=path)
        positions, masses, velocities, fixed = parts.positions, parts.masses, None, parts.fixed
        mesh_terms = parts.force_terms
        dim = positions.shape[1]
    else:
        positions, masses, velocities, fixed = _read_particles(
            particles_table, dim, f"{source}: particles"
        )
    n = positions.shape[0]
    ro_positions, ro_masses = _readonly(positions), _readonly(masses)

    if not isinstance(forces_list, list) or not all(isinstance(t, Mapping) for t in forces_list):
        raise SceneError(f"{source}: forces must be an array of tables ([[forces]] entries)")
    types: list[str] = []
    for i, table in enumerate(forces_list):
        entry = table.get("type")
        if "type" not in table:
            raise SceneError(f"{source}: forces[{i}]: missing required key 'type'")
        if not isinstance(entry, str):
            raise SceneError(
                f"{source}: forces[{i}].type must be a string, got {_short_repr(entry)}"
            )
        types.append(entry)
    terms: list[Force] = list(mesh_terms)
    names: dict[str, int] = {}
    for i, (table, type_name) in enumerate(zip(forces_list, types, strict=True)):
        where = f"{source}: forces[{i}]"
        try:
            cls = force_type(type_name)
        except DampstabError as exc:
            raise SceneError(f"{where}.type: {exc}") from None
        body = {k: v for k, v in table.items() if k != "type"}
        if "name" in body:
            name = body["name"]
            if not isinstance(name, str) or not name.strip():
                raise SceneError(
                    f"{where}.name must be a non-empty string, got {_short_repr(name)}"
                )
        else:
            name = type_name if types.count(type_name) == 1 else f"{type_name}[{i}]"
            body["name"] = name
        if name in names:
            raise SceneError(f"{where}.name {name!r} is already used by forces[{names[name]}]")
        if any(term.name == name for term in mesh_terms):
            raise SceneError(f"{where}.name {name!r} is already used by the [mesh] springs")
        names[name] = i
        info = SceneInfo(
            n=n, dim=dim, positions=ro_positions, masses=ro_masses, where=where, path=path
        )
        try:
            term = cls.from_config(body, scene_info=info)
        except SceneError:
            raise
        except DampstabError as exc:
            raise SceneError(f"{where}: {exc}") from None
        terms.append(term)

    integrator = _read_integrator(integrator_table, f"{source}: integrator")
    try:
        return Scene(
            positions,
            masses,
            tuple(terms),
            velocities=velocities,
            fixed=fixed,
            integrator=integrator,
            source=source,
        )
    except SceneError:
        raise
    except DampstabError as exc:
        raise SceneError(f"{source}: {exc}") from None


def _read_integrator(table: Any, where: str) -> IntegratorSettings | None:
    if table is None:
        return None
    if not isinstance(table, Mapping):
        raise SceneError(f"{where} must be a table ([integrator]), got {type(table).__name__}")
    cfg = ConfigTable(table, where)
    method = cfg.take_str("method", None)
    if method is not None:
        if method not in METHODS:
            raise cfg.key_error(
                "method", f"must be one of {', '.join(sorted(METHODS))}; got {_short_repr(method)}"
            )
    dt = cfg.take_float("dt", None, positive=True)
    duration = cfg.take_float("duration", None, positive=True)
    cfg.finish()
    return IntegratorSettings(method=method, dt=dt, duration=duration)
