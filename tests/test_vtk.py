"""VTKWriter: VTU frames read back with meshio, PVD collections parsed."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest

from agridem.engine.mesh import annulus_mesh, cylinder_mesh
from agridem.io.vtk import VTKWriter, read_pvd


def _pvd_frames(path: Path) -> list[tuple[float, str]]:
    root = ET.parse(path).getroot()
    assert root.tag == "VTKFile" and root.attrib["type"] == "Collection"
    return [(float(d.attrib["timestep"]), d.attrib["file"]) for d in root.iter("DataSet")]


def test_particles_frames_and_collection(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    writer = VTKWriter(tmp_path / "out", prefix="run")
    frames = []
    for step, time in ((0, 0.0), (2500, 1.25e-3), (5000, 2.5e-3)):
        n = 7 + step // 2500  # particle count may change between frames
        pos, rad = rng.normal(size=(n, 3)), rng.uniform(1e-3, 2e-3, n)
        vel = rng.normal(size=(n, 3))
        mat = rng.integers(0, 3, n)
        bonded = rng.random(n) < 0.5
        path = writer.write_particles(
            step, time, pos, rad, {"velocity": vel, "material_id": mat, "bonded": bonded}
        )
        assert path.name == f"run_particles_{step:08d}.vtu"
        frames.append((time, path.name))

        back = meshio.read(path)
        np.testing.assert_array_equal(back.points, pos)
        assert back.cells[0].type == "vertex"
        np.testing.assert_array_equal(back.cells[0].data.ravel(), np.arange(n))
        np.testing.assert_array_equal(back.point_data["radius"], rad)
        np.testing.assert_array_equal(back.point_data["velocity"], vel)
        assert back.point_data["velocity"].shape == (n, 3)
        np.testing.assert_array_equal(back.point_data["material_id"], mat)
        np.testing.assert_array_equal(back.point_data["bonded"], bonded.astype(np.uint8))
        # The collection is valid after every frame, not only at the end.
        assert _pvd_frames(writer.pvd_path("particles")) == frames

    assert writer.pvd_path("particles") == tmp_path / "out" / "run_particles.pvd"
    assert read_pvd(writer.pvd_path("particles")) == [(t, tmp_path / "out" / f) for t, f in frames]
    assert not list((tmp_path / "out").glob("*.tmp"))


def test_rewriting_a_step_replaces_its_entry(tmp_path: Path) -> None:
    writer = VTKWriter(tmp_path)
    pos, rad = np.zeros((1, 3)), np.ones(1)
    writer.write_particles(0, 0.0, pos, rad)
    writer.write_particles(10, 0.1, pos, rad)
    writer.write_particles(10, 0.2, pos, rad)
    assert [t for t, _ in _pvd_frames(writer.pvd_path("particles"))] == [0.0, 0.2]


def test_walls_one_file_with_wall_id(tmp_path: Path) -> None:
    floor = annulus_mesh(0.05, 0.1, 0.0, 16)
    ring = cylinder_mesh(0.1, 0.0, 0.02, 16)
    plain = (floor.vertices + [0, 0, 0.02], floor.triangles)  # a bare (vertices, triangles) wall
    n_cells = floor.n_triangles + ring.n_triangles + floor.n_triangles
    pressure = np.linspace(0.0, 1.0, n_cells)
    writer = VTKWriter(tmp_path)
    for step, time in ((0, 0.0), (1, 0.5)):
        path = writer.write_walls(
            step,
            time,
            [floor, ring, plain],
            cell_data={"pressure": pressure},
            wall_data={"force": np.array([[0, 0, 1.0], [0, 0, 0], [0, 0, -1.0]]) * (1 + step)},
        )
    back = meshio.read(path)
    assert back.cells[0].type == "triangle" and len(back.cells[0]) == n_cells
    np.testing.assert_array_equal(back.points[: floor.n_vertices], floor.vertices)
    np.testing.assert_array_equal(
        back.cells[0].data[floor.n_triangles : floor.n_triangles + ring.n_triangles],
        ring.triangles + floor.n_vertices,
    )
    wall_id = back.cell_data["wall_id"][0]
    np.testing.assert_array_equal(
        wall_id, np.repeat([0, 1, 2], [floor.n_triangles, ring.n_triangles, floor.n_triangles])
    )
    np.testing.assert_array_equal(back.cell_data["pressure"][0], pressure)
    force = back.cell_data["force"][0]
    assert force.shape == (n_cells, 3)
    np.testing.assert_array_equal(force[wall_id == 2], [[0, 0, -2.0]] * int((wall_id == 2).sum()))
    assert _pvd_frames(writer.pvd_path("walls")) == [
        (0.0, "agridem_walls_00000000.vtu"),
        (0.5, "agridem_walls_00000001.vtu"),
    ]
    with pytest.raises(ValueError, match="distinct"):
        writer.write_walls(2, 1.0, [floor], cell_data={"wall_id": np.zeros(floor.n_triangles)})
    with pytest.raises(ValueError, match="first axis"):
        writer.write_walls(2, 1.0, [floor], wall_data={"force": np.zeros((2, 3))})


def test_lines_for_bonds(tmp_path: Path) -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1.0]])
    segments = np.array([[0, 1], [1, 2], [2, 3]])
    fn = np.array([1.5, -2.0, 0.25])
    writer = VTKWriter(tmp_path)
    writer.write_particles(3, 0.03, points, np.full(4, 0.1))
    path = writer.write_lines(3, 0.03, "bonds", points, segments, {"normal_force": fn})
    assert path.name == "agridem_bonds_00000003.vtu"
    back = meshio.read(path)
    assert back.cells[0].type == "line"
    np.testing.assert_array_equal(back.cells[0].data, segments)
    np.testing.assert_array_equal(back.cell_data["normal_force"][0], fn)
    # Each series keeps its own collection.
    assert _pvd_frames(tmp_path / "agridem_bonds.pvd") == [(0.03, path.name)]
    particles = _pvd_frames(tmp_path / "agridem_particles.pvd")
    assert particles == [(0.03, "agridem_particles_00000003.vtu")]
    with pytest.raises(ValueError, match="invalid line-set name"):
        writer.write_lines(3, 0.03, "walls", points, segments)
    with pytest.raises(ValueError, match="out of range"):
        writer.write_lines(3, 0.03, "bonds", points, [[0, 4]])


def _piece_sizes(path: Path) -> tuple[int, int]:
    piece = next(ET.parse(path).getroot().iter("Piece"))
    return int(piece.attrib["NumberOfPoints"]), int(piece.attrib["NumberOfCells"])


def test_empty_frames_are_written(tmp_path: Path) -> None:
    # All bonds broken, or no particles generated yet: the frame must still be
    # a well-formed file listed in the collection.  (meshio cannot read back
    # zero-cell files, so inspect the XML.)
    writer = VTKWriter(tmp_path)
    none = np.zeros((0, 3))
    p = writer.write_particles(0, 0.0, none, np.zeros(0), {"velocity": none})
    assert _piece_sizes(p) == (0, 0)
    b = writer.write_lines(
        0, 0.0, "bonds", np.zeros((2, 3)), np.zeros((0, 2), dtype=int), {"fn": np.zeros(0)}
    )
    assert _piece_sizes(b) == (2, 0)
    assert _pvd_frames(writer.pvd_path("bonds")) == [(0.0, b.name)]


def test_bad_point_data_shape(tmp_path: Path) -> None:
    writer = VTKWriter(tmp_path)
    with pytest.raises(ValueError, match="velocity"):
        writer.write_particles(0, 0.0, np.zeros((3, 3)), np.ones(3), {"velocity": np.ones((2, 3))})
