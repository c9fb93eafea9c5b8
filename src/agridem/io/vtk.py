"""ParaView output: VTU frames (via meshio) grouped into PVD time collections.

Each kind of series (particles, walls, named line sets such as bonds) is a
sequence of ``.vtu`` files plus one ``.pvd`` collection that maps every frame
to its simulation time, so ParaView's time axis shows physical time rather
than frame numbers.
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import meshio
import numpy as np
from numpy.typing import ArrayLike

from agridem.engine.mesh import TriangleMesh

__all__ = ["VTKWriter", "read_pvd"]

_PARTICLES = "particles"
_WALLS = "walls"
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


class _MeshLike(Protocol):
    vertices: np.ndarray
    triangles: np.ndarray


def _vtu_array(name: str, values: ArrayLike, n: int, what: str) -> np.ndarray:
    """Validate one data array and convert it to a dtype the VTU writer accepts.

    Arrays are ``(n,)`` scalars or ``(n, k)`` k-component vectors; higher-rank
    per-item data (e.g. ``(n, 3, 3)`` tensors) is flattened to ``(n, 9)``,
    which ParaView shows as a tensor.
    """
    a = np.asarray(values)
    if a.ndim == 0 or a.shape[0] != n:
        raise ValueError(f"{what} array {name!r} has shape {a.shape}, expected first axis {n}")
    if a.ndim > 2:
        a = a.reshape(n, -1)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)  # VTU has no boolean type
    elif not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise TypeError(f"{what} array {name!r} has unsupported dtype {a.dtype}")
    return np.ascontiguousarray(a)


def _points(values: ArrayLike) -> np.ndarray:
    p = np.asarray(values, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {p.shape}")
    return np.ascontiguousarray(p)


def _as_mesh(mesh: _MeshLike | tuple[ArrayLike, ArrayLike]) -> TriangleMesh:
    if isinstance(mesh, tuple):
        vertices, triangles = mesh
    else:
        vertices, triangles = mesh.vertices, mesh.triangles
    return TriangleMesh(vertices, triangles)


class VTKWriter:
    """Write simulation frames for ParaView.

    Files, all in ``directory``:

    * ``<prefix>_particles_<step:08d>.vtu`` + ``<prefix>_particles.pvd``
    * ``<prefix>_walls_<step:08d>.vtu`` + ``<prefix>_walls.pvd``
    * ``<prefix>_<name>_<step:08d>.vtu`` + ``<prefix>_<name>.pvd`` for each
      line set passed to :meth:`write_lines`.

    Each ``.pvd`` is rewritten (atomically) after every frame, so an
    interrupted run still leaves valid collections.  A new writer starts new
    collections; writing the same step of a series twice replaces the entry.
    """

    def __init__(self, directory: str | os.PathLike[str], prefix: str = "agridem") -> None:
        if not _NAME_RE.match(prefix):
            raise ValueError(f"invalid prefix {prefix!r}: use letters, digits, '_' and '-'")
        self.directory = Path(directory)
        self.prefix = prefix
        self.directory.mkdir(parents=True, exist_ok=True)
        # series name -> {vtu file name: simulation time}, in write order
        self._series: dict[str, dict[str, float]] = {}

    def pvd_path(self, series: str) -> Path:
        """Path of the ``.pvd`` collection of ``series``.

        ``series`` is ``"particles"``, ``"walls"`` or a line-set name.
        """
        return self.directory / f"{self.prefix}_{series}.pvd"

    def write_particles(
        self,
        step: int,
        time: float,
        positions: ArrayLike,
        radius: ArrayLike,
        point_data: Mapping[str, ArrayLike] | None = None,
    ) -> Path:
        """Write the particles as VTK_VERTEX cells with ``radius`` and ``point_data``.

        ``point_data`` holds per-particle arrays, ``(N,)`` or ``(N, 3)`` (e.g.
        ``velocity``, ``material_id``).  Returns the written file's path.
        """
        pts = _points(positions)
        n = len(pts)
        data = {"radius": _vtu_array("radius", np.asarray(radius, dtype=np.float64), n, "point")}
        for name, values in (point_data or {}).items():
            if name == "radius":
                raise ValueError("'radius' is written from the radius argument")
            data[name] = _vtu_array(name, values, n, "point")
        cells = [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
        return self._write_frame(_PARTICLES, step, time, meshio.Mesh(pts, cells, point_data=data))

    def write_walls(
        self,
        step: int,
        time: float,
        meshes: Sequence[_MeshLike | tuple[ArrayLike, ArrayLike]],
        cell_data: Mapping[str, ArrayLike] | None = None,
        wall_data: Mapping[str, ArrayLike] | None = None,
    ) -> Path:
        """Write all walls' triangles into one file, with a ``wall_id`` cell array.

        ``meshes`` are :class:`~agridem.engine.mesh.TriangleMesh` objects (or
        anything with ``vertices`` and ``triangles``) or ``(vertices,
        triangles)`` tuples; ``wall_id`` is the index in this list.
        ``cell_data`` arrays have one entry per facet over all walls, in order;
        ``wall_data`` arrays have one entry per wall (e.g. wall force) and are
        repeated over that wall's facets.
        """
        parts = [_as_mesh(m) for m in meshes]
        merged = TriangleMesh.concatenate(parts)
        counts = np.array([m.n_triangles for m in parts], dtype=np.int64)
        wall_data, cell_data = wall_data or {}, cell_data or {}
        names = ["wall_id", *wall_data, *cell_data]
        if len(set(names)) != len(names):
            raise ValueError(f"cell array names must be distinct (wall_id is reserved): {names}")
        data: dict[str, np.ndarray] = {"wall_id": np.repeat(np.arange(len(parts)), counts)}
        for name, values in wall_data.items():
            data[name] = np.repeat(_vtu_array(name, values, len(parts), "wall"), counts, axis=0)
        for name, values in cell_data.items():
            data[name] = _vtu_array(name, values, merged.n_triangles, "cell")
        mesh = meshio.Mesh(
            merged.vertices,
            [("triangle", merged.triangles)],
            cell_data={k: [v] for k, v in data.items()},
        )
        return self._write_frame(_WALLS, step, time, mesh)

    def write_lines(
        self,
        step: int,
        time: float,
        name: str,
        points: ArrayLike,
        segments: ArrayLike,
        cell_data: Mapping[str, ArrayLike] | None = None,
    ) -> Path:
        """Write line segments (VTK_LINE cells), e.g. bonds between particle centres.

        ``segments`` is ``(M, 2)`` indices into ``points``; ``cell_data`` has
        one entry per segment (e.g. bond normal force).  ``name`` labels the
        series and its files.
        """
        if not _NAME_RE.match(name) or name in (_PARTICLES, _WALLS):
            raise ValueError(
                f"invalid line-set name {name!r}: use letters, digits, '_' and '-', "
                f"not {_PARTICLES!r} or {_WALLS!r}"
            )
        pts = _points(points)
        seg = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
        if seg.size and (seg.min() < 0 or seg.max() >= len(pts)):
            raise ValueError("segment index out of range")
        data = {k: [_vtu_array(k, v, len(seg), "cell")] for k, v in (cell_data or {}).items()}
        mesh = meshio.Mesh(pts, [("line", seg)], cell_data=data)
        return self._write_frame(name, step, time, mesh)

    def _write_frame(self, series: str, step: int, time: float, mesh: meshio.Mesh) -> Path:
        if step < 0:
            raise ValueError("step must be non-negative")
        file_name = f"{self.prefix}_{series}_{step:08d}.vtu"
        path = self.directory / file_name
        # An empty array compresses to zero blocks, which meshio's own reader
        # (and possibly others) cannot parse; empty frames are tiny anyway.
        empty = len(mesh.points) == 0 or any(len(block) == 0 for block in mesh.cells)
        meshio.write(path, mesh, file_format="vtu", compression=None if empty else "zlib")
        frames = self._series.setdefault(series, {})
        frames[file_name] = float(time)
        self._write_pvd(series, frames)
        return path

    def _write_pvd(self, series: str, frames: Mapping[str, float]) -> None:
        root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
        collection = ET.SubElement(root, "Collection")
        for file_name, t in frames.items():
            # repr() round-trips the float exactly; paths are relative to the
            # .pvd so the output directory can be moved.
            ET.SubElement(
                collection, "DataSet", timestep=repr(t), group="", part="0", file=file_name
            )
        ET.indent(root)
        target = self.pvd_path(series)
        tmp = target.with_name(target.name + ".tmp")
        # Write-then-rename: a crash mid-write must not leave a truncated
        # collection behind in place of the previous valid one.
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, target)


def read_pvd(path: str | os.PathLike[str]) -> list[tuple[float, Path]]:
    """``(time, vtu path)`` of every frame listed in a ``.pvd`` collection."""
    base = Path(path).parent
    root = ET.parse(path).getroot()
    return [
        (float(ds.attrib["timestep"]), base / ds.attrib["file"])
        for ds in root.iter("DataSet")
    ]

