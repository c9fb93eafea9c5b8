"""TriangleMesh, wall mesh builders and STL I/O."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from agridem.engine.mesh import (
    TriangleMesh,
    annulus_mesh,
    cylinder_mesh,
    disk_mesh,
    serrated_annulus_mesh,
)
from agridem.io.stl import load_stl

RI, RO, Z0, H = 0.05, 0.1, 0.02, 0.004


def _unit_cube() -> TriangleMesh:
    """Closed unit cube, 12 facets, normals outward."""
    v = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=float)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return TriangleMesh(v, np.array(tris))


def _soup(mesh: TriangleMesh) -> TriangleMesh:
    """Unwelded copy: every facet gets its own three vertices, as in STL."""
    corners = mesh.corners().reshape(-1, 3)
    return TriangleMesh(corners, np.arange(len(corners)).reshape(-1, 3))


def _directed_edges(mesh: TriangleMesh) -> np.ndarray:
    t = mesh.triangles
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def _edge_use(mesh: TriangleMesh) -> Counter[tuple[int, int]]:
    return Counter(map(tuple, np.sort(_directed_edges(mesh), axis=1).tolist()))


def _facet_set(mesh: TriangleMesh) -> set[tuple[float, ...]]:
    """Facets as coordinate tuples, cyclically normalised (orientation kept)."""
    out = set()
    for tri in mesh.corners():
        k = min(range(3), key=lambda i: tuple(tri[i]))
        out.add(tuple(np.roll(tri, -k, axis=0).ravel().round(12)))
    return out


def _projected_signed_areas(mesh: TriangleMesh) -> np.ndarray:
    c = mesh.corners()
    e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _assert_closed_and_consistent(mesh: TriangleMesh) -> None:
    """Every edge used by two facets in opposite directions (closed, oriented)."""
    directed = Counter(map(tuple, _directed_edges(mesh).tolist()))
    assert all(n == 1 for n in directed.values())
    assert all((j, i) in directed for i, j in directed)


# -- TriangleMesh -----------------------------------------------------------


def test_normals_area_and_rigid_motions() -> None:
    tri = TriangleMesh(np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    np.testing.assert_allclose(tri.facet_normals(), [[0, 0, 1]])
    assert tri.area() == pytest.approx(1.0)
    moved = tri.translated([1, 2, 3])
    np.testing.assert_allclose(moved.vertices, tri.vertices + [1, 2, 3])
    rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)  # +90 deg about x
    turned = tri.rotated(rx, about=[0, 1, 0])
    np.testing.assert_allclose(turned.facet_normals(), [[0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(turned.vertices[0], [0, 1, -1], atol=1e-15)
    assert turned.area() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="proper rotation"):
        tri.rotated(np.diag([1.0, 1.0, -1.0]))


def test_check_names_degenerate_facet() -> None:
    cube = _unit_cube()
    cube.check()
    v = np.vstack([cube.vertices, [[0.5, 0.0, 0.0]]])  # midpoint of edge 0-1
    tris = np.vstack([cube.triangles, [[0, 8, 1], [3, 3, 7]]])
    with pytest.raises(ValueError, match=r"facet 12 is degenerate.*2 degenerate"):
        TriangleMesh(v, tris).check()
    with pytest.raises(ValueError, match="facet 0 references"):
        TriangleMesh(cube.vertices, [[0, 1, 8]]).check()
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        TriangleMesh(np.zeros((4, 2)), [[0, 1, 2]])


def test_merge_duplicate_vertices_welds_soup() -> None:
    cube = _unit_cube()
    soup = _soup(cube)
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-1e-7, 1e-7, soup.vertices.shape)
    jittered = TriangleMesh(soup.vertices + jitter, soup.triangles)
    welded = jittered.merge_duplicate_vertices(tol=1e-5)
    assert welded.n_vertices == 8 and welded.n_triangles == 12
    _assert_closed_and_consistent(welded)
    np.testing.assert_allclose(welded.corners(), cube.corners(), atol=1e-6)
    # Below the jitter nothing may be welded; unused vertices are dropped.
    assert jittered.merge_duplicate_vertices(tol=1e-12).n_vertices == 36
    extra = TriangleMesh(np.vstack([soup.vertices, [[9, 9, 9]]]), soup.triangles)
    assert extra.merge_duplicate_vertices().n_vertices == 8


def test_concatenate_offsets_indices() -> None:
    a, b = _unit_cube(), _unit_cube().translated([3, 0, 0])
    both = TriangleMesh.concatenate([a, b])
    assert both.n_vertices == 16 and both.n_triangles == 24
    np.testing.assert_array_equal(both.corners()[12:], b.corners())
    assert TriangleMesh.concatenate([]).n_triangles == 0


# -- STL --------------------------------------------------------------------


@pytest.mark.parametrize("binary", [True, False])
def test_stl_roundtrip(tmp_path: Path, binary: bool) -> None:
    cube = _unit_cube()
    path = tmp_path / "cube.stl"
    cube.save_stl(path, binary=binary)
    assert (path.read_bytes()[:5] == b"solid") != binary
    back = load_stl(path)
    assert back.n_vertices == 8 and back.n_triangles == 12
    assert _facet_set(back) == _facet_set(cube)  # same facets, same orientation
    scaled = load_stl(path, scale=1e-3)
    np.testing.assert_allclose(scaled.vertices, back.vertices * 1e-3)


@pytest.mark.parametrize("binary", [True, False])
def test_stl_roundtrip_keeps_platen_watertight(tmp_path: Path, binary: bool) -> None:
    mesh = serrated_annulus_mesh(RI, RO, Z0, 12, H, n_radial=2)
    path = tmp_path / "platen.stl"
    mesh.save_stl(path, binary=binary)
    back = load_stl(path)
    assert back.n_vertices == mesh.n_vertices and back.n_triangles == mesh.n_triangles
    assert sorted(Counter(_edge_use(back).values()).items()) == sorted(
        Counter(_edge_use(mesh).values()).items()
    )
    # Binary STL stores float32 coordinates.
    atol_x, atol_n = (1e-8, 1e-4) if binary else (1e-15, 1e-12)
    np.testing.assert_allclose(back.facet_normals(), mesh.facet_normals(), atol=atol_n)
    np.testing.assert_allclose(
        np.sort(back.vertices, axis=0), np.sort(mesh.vertices, axis=0), atol=atol_x
    )


ASCII_STL = """solid exported_part
  facet normal 0 0 1
    outer loop
      vertex 0 0 0
      vertex 1 0 0
      vertex 0 1 0
    endloop
  endfacet
  facet normal 0 0 0
    outer loop
      vertex 0 0 0
      vertex 1 0 0
      vertex 2 0 0
    endloop
  endfacet
endsolid exported_part
"""


def test_load_stl_rejects_degenerate_facets(tmp_path: Path) -> None:
    path = tmp_path / "bad.stl"
    path.write_text(ASCII_STL)
    with pytest.raises(ValueError, match="facet 1 is degenerate"):
        load_stl(path)
    mesh = load_stl(path, check=False)
    assert mesh.n_triangles == 2 and mesh.n_vertices == 4


# -- builders ---------------------------------------------------------------


def _polygon_area(n: int, r: float) -> float:
    return 0.5 * n * np.sin(2 * np.pi / n) * r**2


@pytest.mark.parametrize("up", [True, False])
def test_annulus_and_disk(up: bool) -> None:
    ann = annulus_mesh(RI, RO, Z0, 48, normal_up=up)
    disk = disk_mesh(RO, Z0, 48, normal_up=up)
    expected_areas = (_polygon_area(48, RO) - _polygon_area(48, RI), _polygon_area(48, RO))
    for mesh, expected in zip((ann, disk), expected_areas):
        mesh.check()
        normal = [0.0, 0.0, 1.0 if up else -1.0]
        np.testing.assert_allclose(mesh.facet_normals(), np.tile(normal, (mesh.n_triangles, 1)))
        assert mesh.area() == pytest.approx(expected, rel=1e-12)
        np.testing.assert_allclose(mesh.vertices[:, 2], Z0)


@pytest.mark.parametrize("inward", [True, False])
def test_cylinder_normals(inward: bool) -> None:
    cyl = cylinder_mesh(RO, 0.0, 0.03, 36, inward=inward)
    cyl.check()
    normals = cyl.facet_normals()
    radial = cyl.corners().mean(axis=1) * [1, 1, 0]
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    np.testing.assert_allclose(normals[:, 2], 0.0, atol=1e-15)
    # Facet normals are radial at the facet's mid-angle, within pi/n of its centroid.
    dots = np.einsum("ij,ij->i", normals, radial) * (-1.0 if inward else 1.0)
    assert np.all(dots >= np.cos(np.pi / 36) - 1e-12)
    assert cyl.area() == pytest.approx(36 * 2 * RO * np.sin(np.pi / 36) * 0.03, rel=1e-12)


def test_builders_close_a_cell() -> None:
    """Disk + inward cylinder + downward disk share rim vertices: a closed can."""
    n = 40
    can = TriangleMesh.concatenate(
        [
            disk_mesh(RO, 0.0, n),
            cylinder_mesh(RO, 0.0, 0.03, n),
            disk_mesh(RO, 0.03, n, normal_up=False),
        ]
    ).merge_duplicate_vertices()
    assert can.n_vertices == 2 * n + 2
    _assert_closed_and_consistent(can)
    # Cell with an annular floor and both rings: inner ring faces outward.
    cell = TriangleMesh.concatenate(
        [
            annulus_mesh(RI, RO, 0.0, n),
            cylinder_mesh(RO, 0.0, 0.03, n, inward=True),
            cylinder_mesh(RI, 0.0, 0.03, n, inward=False),
            annulus_mesh(RI, RO, 0.03, n, normal_up=False),
        ]
    ).merge_duplicate_vertices()
    _assert_closed_and_consistent(cell)


SERRATED_CASES = [
    dict(profile="triangular", ridge_width_fraction=0.5, n_radial=1),
    dict(profile="triangular", ridge_width_fraction=1.0, n_radial=3),
    dict(profile="triangular", ridge_width_fraction=0.2, n_radial=2, max_segment_angle=0.01),
    dict(profile="rectangular", ridge_width_fraction=0.5, n_radial=1),
    dict(profile="rectangular", ridge_width_fraction=0.3, n_radial=4),
]


def _ridge_height_at(theta: np.ndarray, n_ridges: int, kw: dict) -> np.ndarray:
    """Analytic profile height above the base plane (rectangular only)."""
    pitch = 2 * np.pi / n_ridges
    local = np.mod(theta, pitch)
    return np.where(local < kw["ridge_width_fraction"] * pitch, H, 0.0)


@pytest.mark.parametrize("facing", ["up", "down"])
@pytest.mark.parametrize("kw", SERRATED_CASES)
def test_serrated_annulus(kw: dict, facing: str) -> None:
    n_ridges = 10
    mesh = serrated_annulus_mesh(RI, RO, Z0, n_ridges, H, facing=facing, **kw)
    mesh.check()
    sign = 1.0 if facing == "up" else -1.0
    r = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])
    on_inner, on_outer = np.isclose(r, RI, atol=1e-12), np.isclose(r, RO, atol=1e-12)

    # Heights: base plane at Z0, crests ridge_height towards the specimen.
    height = sign * (mesh.vertices[:, 2] - Z0)
    assert height.min() == pytest.approx(0.0, abs=1e-15)
    assert height.max() == pytest.approx(H, rel=1e-12)
    assert np.all(height >= -1e-15)

    # Welded already: no duplicate vertices to merge.
    assert mesh.merge_duplicate_vertices().n_vertices == mesh.n_vertices

    # Watertight: interior edges shared by exactly two facets; open edges only
    # along the inner and outer circles (ridge ends closed by the cylinders).
    for (i, j), uses in _edge_use(mesh).items():
        boundary = (on_inner[i] and on_inner[j]) or (on_outer[i] and on_outer[j])
        assert uses == (1 if boundary else 2), (i, j, uses)
    # Consistently oriented: each interior edge traversed once each way.
    directed = Counter(map(tuple, _directed_edges(mesh).tolist()))
    assert max(directed.values()) == 1

    # Normals towards the specimen.  The face is a height field over the
    # annulus (vertical flanks excepted), so "towards the specimen" means the
    # normal's z component has the sign of `facing`.
    normals = mesh.facet_normals()
    vertical = np.abs(normals[:, 2]) < 1e-12
    assert np.all(sign * normals[~vertical, 2] > 0.0)
    if kw["profile"] == "triangular":
        assert not vertical.any()
    else:
        # A vertical flank must face out of the ridge: stepping off it along
        # the normal lands above the base (specimen side), against the
        # normal inside the ridge.
        centre = mesh.corners()[vertical].mean(axis=1)
        eps = 1e-6
        for s_, inside_ridge in ((eps, False), (-eps, True)):
            probe = centre + s_ * normals[vertical]
            th = np.arctan2(probe[:, 1], probe[:, 0])
            top = _ridge_height_at(th, n_ridges, kw)
            assert np.all((top == H) == inside_ridge)
        assert vertical.sum() == 2 * n_ridges * kw["n_radial"] * 2  # 2 flanks x 2 triangles

    # Projected area: no folds (all projected areas have the facing's sign)
    # and it equals the inscribed polygonal annulus bounded by the open edges
    # (Green's theorem over the boundary edges).
    proj = sign * _projected_signed_areas(mesh)
    assert np.all(proj >= -1e-18)
    boundary_edges = np.array([e for e in directed if (e[1], e[0]) not in directed])
    p0, p1 = mesh.vertices[boundary_edges[:, 0]], mesh.vertices[boundary_edges[:, 1]]
    green = sign * 0.5 * np.sum(p0[:, 0] * p1[:, 1] - p1[:, 0] * p0[:, 1])
    assert proj.sum() == pytest.approx(green, rel=1e-12)
    exact = np.pi * (RO**2 - RI**2)
    dtheta = kw.get("max_segment_angle", np.radians(5.0))
    assert 0.0 < exact - proj.sum() <= exact * dtheta**2 / 6


def test_serrated_projected_area_converges_to_annulus() -> None:
    mesh = serrated_annulus_mesh(RI, RO, 0.0, 24, H, max_segment_angle=1e-4)
    exact = np.pi * (RO**2 - RI**2)
    assert _projected_signed_areas(mesh).sum() == pytest.approx(exact, rel=2e-9)


def test_serrated_triangular_flank_geometry() -> None:
    n_ridges, fraction = 6, 0.5
    mesh = serrated_annulus_mesh(RI, RO, Z0, n_ridges, H, ridge_width_fraction=fraction)
    crest = mesh.vertices[np.isclose(mesh.vertices[:, 2], Z0 + H)]
    theta = np.mod(np.arctan2(crest[:, 1], crest[:, 0]), 2 * np.pi)
    pitch = 2 * np.pi / n_ridges
    expected = (np.arange(n_ridges) + 0.5 * fraction) * pitch
    np.testing.assert_allclose(np.unique(theta.round(12)), expected, atol=1e-12)
    assert len(crest) == 2 * n_ridges  # one crest line per ridge, n_radial = 1


@pytest.mark.parametrize(
    "kw",
    [
        dict(profile="rectangular", ridge_width_fraction=1.0),
        dict(profile="sine"),
        dict(ridge_width_fraction=0.0),
        dict(facing="left"),
        dict(n_radial=0),
    ],
)
def test_serrated_rejects_bad_arguments(kw: dict) -> None:
    with pytest.raises(ValueError):
        serrated_annulus_mesh(RI, RO, Z0, 8, H, **kw)
