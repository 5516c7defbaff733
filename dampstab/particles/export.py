"""Trajectories out: ``.npz`` arrays, or XDMF and VTU/PVD series for ParaView (through meshio).

:func:`write_trajectory` dispatches on the suffix:

=========  ==========================================================================
suffix     what is written
=========  ==========================================================================
``.npz``   one file: arrays ``t`` (frames,), ``x``, ``v`` (frames, n, d), ``energy``
``.xdmf``  ``run.xdmf`` and its heavy data ``run.h5`` (HDF5), with
           :class:`meshio.xdmf.TimeSeriesWriter`
``.pvd``   ``run.pvd`` (a ParaView collection) and a directory ``run/`` of one
           ``run_000000.vtu`` per frame, each written with :func:`meshio.write`
=========  ==========================================================================

Every frame holds the points (padded with zeros to 3-D for 1-D and 2-D scenes)
and the point data ``velocity`` (n, 3), ``kinetic_energy`` (n,) (``½ m |v|²`` of each
particle) and ``energy`` (n,): the frame's total energy on every point (neither
meshio's XDMF time series nor its VTU writer has field data). The springs of the
scene (every :class:`~dampstab.particles.forces.Springs` term) are its line cells;
a scene without springs has one vertex cell per particle. The time of a frame is
the XDMF ``Time`` and the PVD ``timestep``.

In the XDMF file the positions are also the point data ``position``, so frames read
back with :class:`meshio.xdmf.TimeSeriesReader` give them; one HDF5 dataset is both
the frame's geometry and that attribute.

Writes are atomic: the whole set (``run.xdmf`` + ``run.h5``, or ``run.pvd`` + ``run/``)
is written in a staging directory beside the destination and moved into place with
SIGINT and SIGTERM held, so an interrupted or failed run leaves the previous set (or
nothing), never a partial one. XDMF's heavy data is HDF5 (h5py, in the ``mesh``
extra) rather than meshio's inline XML: binary float64 is exact, about a third of
the size of the text, and what ParaView reads fastest.
"""

from __future__ import annotations

import contextlib
import copy
import os
import re
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from dampstab._io import (
    OutputPathError,
    _refuse_special,
    atomic_write,
    atomic_write_text,
    check_output_file,
    deferred_interrupts,
    raise_if_interrupted,
    temp_prefix,
)
from dampstab._validation import InvalidParameterError
from dampstab.particles.forces import Springs

if TYPE_CHECKING:
    from dampstab.particles.scene import Scene
    from dampstab.particles.simulate import Trajectory

__all__ = ["TRAJECTORY_FORMATS", "check_trajectory_output", "output_files", "write_trajectory"]

#: suffix -> what :func:`write_trajectory` writes
TRAJECTORY_FORMATS: dict[str, str] = {
    ".npz": "numpy arrays t, x, v, energy",
    ".xdmf": "XDMF + HDF5 time series (ParaView)",
    ".pvd": "ParaView collection of VTU frames",
}

_XINCLUDE = "{http://www.w3.org/2003/XInclude}include"


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in TRAJECTORY_FORMATS:
        known = ", ".join(f"{s} ({w})" for s, w in TRAJECTORY_FORMATS.items())
        raise OutputPathError(
            f"{str(path)!r}: unknown trajectory format {path.suffix or '(no suffix)'!r}; "
            f"use {known}"
        )
    return suffix


def _frame_name(stem: str, i: int) -> str:
    return f"{stem}_{i:06d}.vtu"


def output_files(path: str | os.PathLike[str]) -> list[Path]:
    """The files (and, for ``.pvd``, the frame directory) that writing ``path`` creates."""
    p = Path(path)
    suffix = _suffix(p)
    if suffix == ".xdmf":
        return [p, p.with_suffix(".h5")]
    if suffix == ".pvd":
        return [p, p.with_suffix("")]
    return [p]


def check_trajectory_output(
    path: str | os.PathLike[str],
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
    what: str = "--out",
) -> Path:
    """Check before a run that ``path`` (and its companion files) can be written.

    Returns
    -------
    Path
        Where the trajectory will be written (a link to a regular file resolved).

    Raises
    ------
    OutputPathError
        For an unknown suffix, a destination :func:`dampstab._io.check_output_file`
        refuses (also the ``.h5`` of an ``.xdmf``), or, for ``.pvd``, a frame
        directory path that exists and is not a directory of earlier frames.
    """
    inputs = list(inputs)
    dest = check_output_file(path, inputs=inputs, what=what)
    suffix = _suffix(dest)
    if suffix == ".xdmf":
        check_output_file(dest.with_suffix(".h5"), inputs=inputs, what=f"{what} (its HDF5 data)")
    elif suffix == ".pvd":
        _check_frame_directory(dest.with_suffix(""), what)
    return dest


def _check_frame_directory(directory: Path, what: str = "output") -> None:
    """A frame directory may be replaced only if it holds nothing but earlier frames."""
    if not os.path.lexists(directory):
        return
    if directory.is_symlink() or not directory.is_dir():
        raise OutputPathError(
            f"{what}: {str(directory)!r} exists and is not a directory of VTU frames"
        )
    pattern = re.compile(re.escape(directory.name) + r"_\d{6,}\.vtu")
    foreign = sorted(e.name for e in os.scandir(directory) if not pattern.fullmatch(e.name))
    if foreign:
        raise OutputPathError(
            f"{what}: the frame directory {str(directory)!r} holds other files "
            f"({foreign[0]!r}); it is not replaced"
        )


# --------------------------------------------------------------------------- frames


def _padded(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., d) → (..., 3), zeros in the missing coordinates."""
    d = a.shape[-1]
    return np.ascontiguousarray(np.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, 3 - d)]))


def _cells(scene: Scene | None, n: int) -> list[tuple[str, NDArray[Any]]]:
    pairs = []
    if scene is not None:
        pairs = [t.pairs for t in scene.force_terms if isinstance(t, Springs) and t.n_springs]
    if pairs:
        return [("line", np.ascontiguousarray(np.concatenate(pairs), dtype=np.int64))]
    return [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]


def _masses(scene: Scene | None, n: int) -> NDArray[np.float64]:
    if scene is None:
        return np.full(n, np.nan)
    if scene.n_particles != n:
        raise InvalidParameterError(
            f"the scene has {scene.n_particles} particles, the trajectory {n}"
        )
    return np.asarray(scene.masses, dtype=float)


def _import_meshio(what: str) -> Any:
    try:
        import meshio
    except ImportError:  # pragma: no cover - meshio is in the test extra
        raise InvalidParameterError(
            f"writing {what} needs meshio: pip install 'dampstab[mesh]'"
        ) from None
    return meshio


# --------------------------------------------------------------------------- writers


def write_trajectory(
    path: str | os.PathLike[str], trajectory: Trajectory, scene: Scene | None = None
) -> list[Path]:
    """Write a trajectory to ``.npz``, ``.xdmf`` (+ ``.h5``) or ``.pvd`` (+ frames).

    Parameters
    ----------
    path : path-like
        The destination; its suffix chooses the format (see the module docstring).
    trajectory : Trajectory
        From :func:`dampstab.particles.simulate`, shape (frames, n, d) arrays.
    scene : Scene, optional
        The simulated scene: its springs become line cells and its masses give the
        per-particle kinetic energy (NaN without it). Unused for ``.npz``.

    Returns
    -------
    list of Path
        The files written (for ``.pvd`` the collection, then every frame).

    Raises
    ------
    OutputPathError
        For an unknown suffix or a destination that cannot be written (see
        :func:`check_trajectory_output`); nothing is written then.
    InvalidParameterError
        If meshio (or h5py, for XDMF) is missing, or the scene does not match.
    """
    dest = Path(path)
    suffix = _suffix(dest)
    if suffix == ".npz":
        dest = _refuse_special(dest)
        with atomic_write(dest, "wb") as fh:
            np.savez(fh, t=trajectory.t, x=trajectory.x, v=trajectory.v, energy=trajectory.energy)
        return [dest]
    dest = check_trajectory_output(dest, what="output")
    if suffix == ".xdmf":
        return _write_xdmf(dest, trajectory, scene)
    return _write_pvd(dest, trajectory, scene)


@contextlib.contextmanager
def _staging(dest: Path):
    """A fresh directory beside ``dest``, removed afterwards (whatever it still holds)."""
    directory = dest.parent if str(dest.parent) else Path(".")
    with deferred_interrupts():
        stage = Path(tempfile.mkdtemp(prefix=temp_prefix(dest.name), suffix=".tmp", dir=directory))
    try:
        yield stage
    finally:
        with deferred_interrupts():
            shutil.rmtree(stage, ignore_errors=True)


def _frame_arrays(
    trajectory: Trajectory, masses: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    x = _padded(np.asarray(trajectory.x, dtype=float))
    v = _padded(np.asarray(trajectory.v, dtype=float))
    kinetic = 0.5 * masses[None, :] * np.einsum("fij,fij->fi", v, v)
    return x, v, kinetic


def _write_xdmf(dest: Path, trajectory: Trajectory, scene: Scene | None) -> list[Path]:
    meshio = _import_meshio("XDMF")
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is in the mesh extra
        raise InvalidParameterError(
            "writing XDMF needs h5py: pip install 'dampstab[mesh]'"
        ) from None
    x, v, kinetic = _frame_arrays(trajectory, _masses(scene, trajectory.x.shape[1]))
    energy = np.asarray(trajectory.energy, dtype=float)
    n = x.shape[1]
    h5_dest = dest.with_suffix(".h5")
    with _staging(dest) as stage:
        staged_xdmf, staged_h5 = stage / dest.name, stage / h5_dest.name
        writer = meshio.xdmf.TimeSeriesWriter(staged_xdmf, data_format="HDF")
        # meshio 5.3 opens the HDF5 file as `filename.stem + ".h5"` in the working directory
        # (its __enter__); open it in the staging directory instead. The XDMF refers to it by
        # its base name, which is the destination's.
        writer.h5_filename = h5_dest.name
        writer.h5_file = h5py.File(staged_h5, "w")
        try:
            writer.write_points_cells(x[0], _cells(scene, n))
            topology_only = f'xpointer(//Grid[@Name="{writer.mesh_name}"]/*[self::Topology])'
            for i in range(x.shape[0]):
                writer.write_data(
                    float(trajectory.t[i]),
                    point_data={
                        "position": x[i],
                        "velocity": v[i],
                        "kinetic_energy": kinetic[i],
                        "energy": np.full(n, energy[i]),
                    },
                )
                # the frame's own geometry: the HDF5 dataset of its "position" attribute
                grid = writer.collection[-1]
                grid.find(_XINCLUDE).set("xpointer", topology_only)
                position = next(a for a in grid.iter("Attribute") if a.get("Name") == "position")
                geometry = grid.makeelement("Geometry", {"GeometryType": "XYZ"})
                geometry.append(copy.deepcopy(position.find("DataItem")))
                grid.insert(1, geometry)
        except BaseException:
            writer.h5_file.close()
            raise
        writer.__exit__(None, None, None)  # writes the XML, closes the HDF5 file
        _commit(stage, [(staged_h5, h5_dest), (staged_xdmf, dest)])
    return [dest, h5_dest]


def _commit(stage: Path, moves: list[tuple[Path, Path]]) -> None:
    """Move staged files onto their destinations, the entry point (last) after its data."""
    for staged, _ in moves:
        with open(staged, "rb") as fh:
            os.fsync(fh.fileno())
    with deferred_interrupts():
        raise_if_interrupted()
        for _, final in moves:
            _refuse_special(final)  # it may have changed while we wrote
        for staged, final in moves:
            os.replace(staged, final)


def _write_pvd(dest: Path, trajectory: Trajectory, scene: Scene | None) -> list[Path]:
    meshio = _import_meshio("VTU frames")
    x, v, kinetic = _frame_arrays(trajectory, _masses(scene, trajectory.x.shape[1]))
    n = x.shape[1]
    cells = _cells(scene, n)
    energy = np.asarray(trajectory.energy, dtype=float)
    frames_dir = dest.with_suffix("")
    stem = frames_dir.name
    written = []
    with _staging(dest) as stage:
        staged_dir = stage / stem
        staged_dir.mkdir()
        entries = []
        for i in range(x.shape[0]):
            name = _frame_name(stem, i)
            mesh = meshio.Mesh(
                x[i],
                cells,
                point_data={
                    "velocity": v[i],
                    "kinetic_energy": kinetic[i],
                    "energy": np.full(n, energy[i]),
                },
            )
            meshio.write(staged_dir / name, mesh, file_format="vtu", binary=True)
            entries.append(
                f"    <DataSet timestep={quoteattr(repr(float(trajectory.t[i])))} "
                f'group="" part="0" file={quoteattr(f"{stem}/{name}")}/>'
            )
            written.append(frames_dir / name)
        pvd = "\n".join(
            [
                '<?xml version="1.0"?>',
                '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                "  <Collection>",
                *entries,
                "  </Collection>",
                "</VTKFile>",
                "",
            ]
        )
        staged_pvd = stage / dest.name
        atomic_write_text(staged_pvd, pvd)
        for path in staged_dir.iterdir():
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())
        _swap_directory(stage, staged_dir, frames_dir, staged_pvd, dest)
    return [dest, *written]


def _swap_directory(
    stage: Path, staged_dir: Path, frames_dir: Path, staged_pvd: Path, dest: Path
) -> None:
    """Put the new frames and collection in place of the old set, with signals held."""
    with deferred_interrupts():
        raise_if_interrupted()
        _check_frame_directory(frames_dir)
        _refuse_special(dest)
        old = stage / ".previous"
        had_old = os.path.lexists(frames_dir)
        if had_old:
            os.replace(frames_dir, old)
        try:
            os.replace(staged_dir, frames_dir)
        except BaseException:
            if had_old:
                os.replace(old, frames_dir)
            raise
        os.replace(staged_pvd, dest)
        # the old frames go with the staging directory
