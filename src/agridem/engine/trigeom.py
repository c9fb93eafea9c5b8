"""Point-triangle closest-point query used by mesh-wall contact detection."""
from __future__ import annotations

from numba import njit

__all__ = [
    "closest_point_triangle",
    "FEATURE_FACE",
    "FEATURE_EDGE_AB",
    "FEATURE_EDGE_BC",
    "FEATURE_EDGE_CA",
    "FEATURE_VERTEX_A",
    "FEATURE_VERTEX_B",
    "FEATURE_VERTEX_C",
]

# Which part of the triangle the closest point lies on.  Contact logic uses it
# to avoid double-counting a sphere that touches two facets at a shared edge
# or vertex.
FEATURE_FACE = 0
FEATURE_EDGE_AB = 1
FEATURE_EDGE_BC = 2
FEATURE_EDGE_CA = 3
FEATURE_VERTEX_A = 4
FEATURE_VERTEX_B = 5
FEATURE_VERTEX_C = 6


@njit(cache=True, inline="always")
def closest_point_triangle(
    px: float, py: float, pz: float,
    ax: float, ay: float, az: float,
    bx: float, by: float, bz: float,
    cx: float, cy: float, cz: float,
) -> tuple[float, float, float, int]:
    """Closest point ``Q`` on triangle ABC to point P, and the feature holding it.

    Returns ``(qx, qy, qz, feature)`` with feature 0 = face interior,
    1/2/3 = edges AB/BC/CA, 4/5/6 = vertices A/B/C.

    The plane around the triangle is split into the Voronoi regions of its
    three vertices, three edges and the face; P's region is found from signs of
    dot products and of barycentric numerators, testing vertices before edges
    before the face (Ericson, *Real-Time Collision Detection*, 5.1.5).  Edge
    results divide only by squared edge lengths and the face result is an
    orthogonal projection onto the plane, so for a sliver of relative
    thickness ``delta`` the error stays of order ``eps / delta``, the
    conditioning of the problem.  Boundary cases (P exactly on a region
    border) go to the lower-dimensional feature.

    Precondition: no two corners coincide (``TriangleMesh.check`` guarantees
    this); collinear but distinct corners are handled (edge or vertex result).
    """
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az

    # Vertex A region: P lies behind A along both edges leaving A.
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az, FEATURE_VERTEX_A

    # Vertex B region.
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz, FEATURE_VERTEX_B

    # Edge AB region: P projects inside AB and lies outside the triangle on
    # AB's side (barycentric numerator for C is non-positive).
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        return ax + t * abx, ay + t * aby, az + t * abz, FEATURE_EDGE_AB

    # Vertex C region.
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz, FEATURE_VERTEX_C

    # Edge CA region.
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        return ax + t * acx, ay + t * acy, az + t * acz, FEATURE_EDGE_CA

    # Edge BC region.
    va = d3 * d6 - d5 * d4
    e_b = d4 - d3
    e_c = d5 - d6
    if va <= 0.0 and e_b >= 0.0 and e_c >= 0.0:
        t = e_b / (e_b + e_c)
        return (
            bx + t * (cx - bx),
            by + t * (cy - by),
            bz + t * (cz - bz),
            FEATURE_EDGE_BC,
        )

    # Face region.  Project P onto the plane along the normal instead of using
    # the barycentric numerators: those are differences of products of size
    # |AB|^4 whose result scales with the squared area, so their relative
    # error grows like eps / thinness^2, whereas the cross product's grows like
    # eps / thinness (the conditioning of the problem itself).
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    s = (apx * nx + apy * ny + apz * nz) / (nx * nx + ny * ny + nz * nz)
    return px - s * nx, py - s * ny, pz - s * nz, FEATURE_FACE
