"""STL import for wall geometry (ASCII and binary, via meshio)."""
from __future__ import annotations

from os import PathLike

import meshio
import numpy as np

from agridem.engine.mesh import TriangleMesh

__all__ = ["load_stl"]


def load_stl(
    path: str | PathLike[str],
    scale: float = 1.0,
    weld_tol: float | None = None,
    check: bool = True,
) -> TriangleMesh:
    """Read an STL file (ASCII or binary) into a welded :class:`TriangleMesh`.

    Parameters
    ----------
    path:
        STL file; the format (ASCII/binary) is detected from the content.
    scale:
        Factor applied to all coordinates, e.g. ``1e-3`` for CAD files in mm.
    weld_tol:
        Distance below which vertices are merged (in scaled units), see
        :meth:`TriangleMesh.merge_duplicate_vertices`; ``None`` picks a
        tolerance relative to the mesh size.  Welding is needed because STL
        stores each facet's corners separately and binary STL rounds them to
        float32, so shared corners may not compare equal.
    check:
        Run :meth:`TriangleMesh.check` (rejects degenerate facets).

    The stored facet normals are ignored: orientation comes from the vertex
    order (right-hand rule), as in every STL writer we know of.
    """
    # meshio sniffs the format by reading an ASCII file's bytes as a binary
    # facet count, which can overflow harmlessly; keep that out of user output.
    with np.errstate(over="ignore"):
        raw = meshio.read(path, file_format="stl")
    triangles = raw.cells_dict.get("triangle", np.empty((0, 3), dtype=np.int64))
    mesh = TriangleMesh(np.asarray(raw.points, dtype=np.float64) * scale, triangles)
    mesh = mesh.merge_duplicate_vertices(weld_tol)
    if check:
        mesh.check()
    return mesh
