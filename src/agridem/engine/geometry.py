"""Closest-point geometry of ball-wall contacts (physics.md section 1.1).

Every wall is a set of *pieces*. A piece is one analytic surface (plane, disk,
cylinder) or one triangle of a mesh, described by a row of ``GEOM_WIDTH`` floats
in world coordinates. :func:`piece_contact` returns, for a ball, the closest point
of the piece, the contact normal (from the ball toward the wall), the signed gap
and the feature that was hit. All functions are scalar numba kernels so they
inline into the contact loops.

Row layouts (``g`` is one row of the piece geometry array ``geom``)::

    PLANE     g[0:3] point, g[3:6] unit normal pointing into the specimen side
    DISK      g[0:3] centre, g[3:6] unit normal (specimen side), g[6] r_inner, g[7] r_outer
    CYLINDER  g[0:3] axis point, g[3:6] unit axis, g[6] radius, g[7] z0, g[8] z1
              (axial extent measured from the axis point), g[9] side (+1 inner, -1 outer)
    TRIANGLE  g[0:3] V1, g[3:6] V2, g[6:9] V3, g[9:12] unit normal (specimen side)

Container walls are one-sided (decision A-3): a ball acts only on the side the
normal points to, so a ball pushed deep into a plane is pushed back out rather
than through. Pieces flagged two-sided (``TWO_SIDED`` in ``piece_flags``) act
on both sides.
"""
from __future__ import annotations

import math

from numba import njit

from agridem.engine.trigeom import closest_point_triangle

PLANE = 0
DISK = 1
CYLINDER = 2
TRIANGLE = 3
GEOM_WIDTH = 12

TWO_SIDED = 1

FEATURE_FACE = 0


@njit(cache=True, inline="always")
def _general_rule(x, y, z, qx, qy, qz, radius):
    """Normal and gap from a closest point q (physics.md 1.1, general rule)."""
    dx = qx - x
    dy = qy - y
    dz = qz - z
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dist == 0.0:
        return 0.0, 0.0, 0.0, -radius, False
    inv = 1.0 / dist
    return dx * inv, dy * inv, dz * inv, dist - radius, True


@njit(cache=True)
def piece_contact(ptype, geom, p, flags, x, y, z, radius):
    """Closest point of piece ``p`` (row ``p`` of ``geom``) to a ball.

    Returns ``(qx, qy, qz, nx, ny, nz, gap, feature, valid)``; ``valid`` is false
    when the ball is on the inactive side or the geometry is degenerate.
    """
    two_sided = (flags & TWO_SIDED) != 0
    if ptype == PLANE:
        s = (x - geom[p, 0]) * geom[p, 3] + (y - geom[p, 1]) * geom[p, 4] + (z - geom[p, 2]) * geom[p, 5]
        sign = 1.0
        if two_sided and s < 0.0:
            sign = -1.0
        # One-sided: n = -N even when the centre has crossed the plane.
        qx = x - s * geom[p, 3]
        qy = y - s * geom[p, 4]
        qz = z - s * geom[p, 5]
        return qx, qy, qz, -sign * geom[p, 3], -sign * geom[p, 4], -sign * geom[p, 5], sign * s - radius, 0, True
    if ptype == DISK:
        s = (x - geom[p, 0]) * geom[p, 3] + (y - geom[p, 1]) * geom[p, 4] + (z - geom[p, 2]) * geom[p, 5]
        if s < 0.0 and not two_sided:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        px = x - s * geom[p, 3]
        py = y - s * geom[p, 4]
        pz = z - s * geom[p, 5]
        rx = px - geom[p, 0]
        ry = py - geom[p, 1]
        rz = pz - geom[p, 2]
        rho = math.sqrt(rx * rx + ry * ry + rz * rz)
        if geom[p, 6] <= rho <= geom[p, 7]:
            sign = 1.0 if s >= 0.0 else -1.0
            return px, py, pz, -sign * geom[p, 3], -sign * geom[p, 4], -sign * geom[p, 5], abs(s) - radius, 0, True
        if rho == 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        rim = geom[p, 7] if rho > geom[p, 7] else geom[p, 6]
        f = rim / rho
        qx = geom[p, 0] + rx * f
        qy = geom[p, 1] + ry * f
        qz = geom[p, 2] + rz * f
        nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
        return qx, qy, qz, nx, ny, nz, gap, 1, ok
    if ptype == CYLINDER:
        ax = x - geom[p, 0]
        ay = y - geom[p, 1]
        az = z - geom[p, 2]
        h = ax * geom[p, 3] + ay * geom[p, 4] + az * geom[p, 5]
        rx = ax - h * geom[p, 3]
        ry = ay - h * geom[p, 4]
        rz = az - h * geom[p, 5]
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        if r == 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        er_x = rx / r
        er_y = ry / r
        er_z = rz / r
        # An inner-surface ball whose centre has crossed the surface keeps n = +e_r,
        # so it is pushed back in.
        side = geom[p, 9]
        hc = min(max(h, geom[p, 7]), geom[p, 8])
        qx = geom[p, 0] + hc * geom[p, 3] + geom[p, 6] * er_x
        qy = geom[p, 1] + hc * geom[p, 4] + geom[p, 6] * er_y
        qz = geom[p, 2] + hc * geom[p, 5] + geom[p, 6] * er_z
        if hc == h:
            if side > 0.0:
                return qx, qy, qz, er_x, er_y, er_z, geom[p, 6] - r - radius, 0, True
            return qx, qy, qz, -er_x, -er_y, -er_z, r - geom[p, 6] - radius, 0, True
        nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
        return qx, qy, qz, nx, ny, nz, gap, 1, ok
    # TRIANGLE
    s = (x - geom[p, 0]) * geom[p, 9] + (y - geom[p, 1]) * geom[p, 10] + (z - geom[p, 2]) * geom[p, 11]
    if s < 0.0 and not two_sided:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
    qx, qy, qz, feature = closest_point_triangle(
        x, y, z, geom[p, 0], geom[p, 1], geom[p, 2], geom[p, 3], geom[p, 4], geom[p, 5], geom[p, 6], geom[p, 7], geom[p, 8]
    )
    if feature == FEATURE_FACE:
        sign = 1.0 if s >= 0.0 else -1.0
        return qx, qy, qz, -sign * geom[p, 9], -sign * geom[p, 10], -sign * geom[p, 11], abs(s) - radius, 0, True
    nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
    return qx, qy, qz, nx, ny, nz, gap, feature, ok
