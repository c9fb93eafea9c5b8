"""Closest-point geometry of ball-wall contacts (physics.md section 1.1).

Every wall is a set of *pieces*. A piece is one analytic surface (plane, disk,
cylinder) or one triangle of a mesh, described by a row of ``GEOM_WIDTH`` floats
in world coordinates. :func:`piece_contact` returns, for a ball, the closest point
of the piece, the contact normal (from the ball toward the wall), the signed gap
and the feature that was hit. All functions are scalar numba kernels so they
inline into the contact loops.

Row layouts (``g`` is one row of the piece geometry array)::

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
def piece_contact(ptype, g, flags, x, y, z, radius):
    """Closest point of one piece to a ball.

    Returns ``(qx, qy, qz, nx, ny, nz, gap, feature, valid)``; ``valid`` is false
    when the ball is on the inactive side or the geometry is degenerate.
    """
    two_sided = (flags & TWO_SIDED) != 0
    if ptype == PLANE:
        s = (x - g[0]) * g[3] + (y - g[1]) * g[4] + (z - g[2]) * g[5]
        sign = 1.0
        if two_sided and s < 0.0:
            sign = -1.0
        # One-sided: n = -N even when the centre has crossed the plane.
        qx = x - s * g[3]
        qy = y - s * g[4]
        qz = z - s * g[5]
        return qx, qy, qz, -sign * g[3], -sign * g[4], -sign * g[5], sign * s - radius, 0, True
    if ptype == DISK:
        s = (x - g[0]) * g[3] + (y - g[1]) * g[4] + (z - g[2]) * g[5]
        if s < 0.0 and not two_sided:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        px = x - s * g[3]
        py = y - s * g[4]
        pz = z - s * g[5]
        rx = px - g[0]
        ry = py - g[1]
        rz = pz - g[2]
        rho = math.sqrt(rx * rx + ry * ry + rz * rz)
        if g[6] <= rho <= g[7]:
            sign = 1.0 if s >= 0.0 else -1.0
            return px, py, pz, -sign * g[3], -sign * g[4], -sign * g[5], abs(s) - radius, 0, True
        if rho == 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        rim = g[7] if rho > g[7] else g[6]
        f = rim / rho
        qx = g[0] + rx * f
        qy = g[1] + ry * f
        qz = g[2] + rz * f
        nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
        return qx, qy, qz, nx, ny, nz, gap, 1, ok
    if ptype == CYLINDER:
        ax = x - g[0]
        ay = y - g[1]
        az = z - g[2]
        h = ax * g[3] + ay * g[4] + az * g[5]
        rx = ax - h * g[3]
        ry = ay - h * g[4]
        rz = az - h * g[5]
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        if r == 0.0:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
        er_x = rx / r
        er_y = ry / r
        er_z = rz / r
        # An inner-surface ball whose centre has crossed the surface keeps n = +e_r,
        # so it is pushed back in.
        side = g[9]
        hc = min(max(h, g[7]), g[8])
        qx = g[0] + hc * g[3] + g[6] * er_x
        qy = g[1] + hc * g[4] + g[6] * er_y
        qz = g[2] + hc * g[5] + g[6] * er_z
        if hc == h:
            if side > 0.0:
                return qx, qy, qz, er_x, er_y, er_z, g[6] - r - radius, 0, True
            return qx, qy, qz, -er_x, -er_y, -er_z, r - g[6] - radius, 0, True
        nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
        return qx, qy, qz, nx, ny, nz, gap, 1, ok
    # TRIANGLE
    s = (x - g[0]) * g[9] + (y - g[1]) * g[10] + (z - g[2]) * g[11]
    if s < 0.0 and not two_sided:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, False
    qx, qy, qz, feature = closest_point_triangle(
        x, y, z, g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7], g[8]
    )
    if feature == FEATURE_FACE:
        sign = 1.0 if s >= 0.0 else -1.0
        return qx, qy, qz, -sign * g[9], -sign * g[10], -sign * g[11], abs(s) - radius, 0, True
    nx, ny, nz, gap, ok = _general_rule(x, y, z, qx, qy, qz, radius)
    return qx, qy, qz, nx, ny, nz, gap, feature, ok
