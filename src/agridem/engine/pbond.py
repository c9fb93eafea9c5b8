"""PFC linear parallel-bond model, bond part (physics.md section 2).

The bond acts in parallel with the linear part of :mod:`agridem.engine.contact`
on the same contact; :func:`bond_law` is called by the pair loop right after
the linear law whenever the contact carries an intact bond. Bond state lives in
the ``Pairs`` arrays ``bstate, fbn, fbs, mbt, mbb`` (allocated only when the
simulation uses bonds).
"""
from __future__ import annotations

import math

from numba import njit

from agridem.engine.contact import (
    F_NORMAL,
    P_PB_COH,
    P_PB_KN,
    P_PB_KS,
    P_PB_MCF,
    P_PB_RMUL,
    P_PB_TANFA,
    P_PB_TEN,
    rotate_into_plane,
)

UNBONDED = 0
BROKEN_TENSION = 1
BROKEN_SHEAR = 2
BONDED = 3


@njit(cache=True, inline="always")
def bond_section(p, r1, r2):
    """Bond radius, area, second moment and polar moment (physics.md 2.2)."""
    rb = p[P_PB_RMUL] * min(r1, r2)
    area = math.pi * rb * rb
    inertia = 0.25 * math.pi * rb ** 4
    return rb, area, inertia, 2.0 * inertia


@njit(cache=True, inline="always")
def bond_energy(p, r1, r2, fbn, fbsx, fbsy, fbsz, mbt, mbbx, mbby, mbbz):
    """Elastic energy stored in one bond."""
    rb, area, inertia, polar = bond_section(p, r1, r2)
    kbn = p[P_PB_KN]
    kbs = p[P_PB_KS]
    e = 0.0
    if kbn > 0.0:
        e += 0.5 * fbn * fbn / (kbn * area)
        e += 0.5 * (mbbx * mbbx + mbby * mbby + mbbz * mbbz) / (kbn * inertia)
    if kbs > 0.0:
        e += 0.5 * (fbsx * fbsx + fbsy * fbsy + fbsz * fbsz) / (kbs * area)
        e += 0.5 * mbt * mbt / (kbs * polar)
    return e


@njit(cache=True, inline="always")
def bond_law(k, C, p, r1, r2, nx, ny, nz, ddx, ddy, ddz, dthx, dthy, dthz, twist):
    """Update bond ``k`` by one step; return its force on end2 (zero once broken).

    ``dd`` is the relative translation increment, ``dth`` the relative rotation
    increment (w2 - w1) dt, ``twist`` the mean-spin rotation used to carry the
    stored vectors into the new contact plane (same as the linear shear force).
    """
    rb, area, inertia, polar = bond_section(p, r1, r2)
    kbn = p[P_PB_KN]
    kbs = p[P_PB_KS]
    sx = C.fbs[k, 0]
    sy = C.fbs[k, 1]
    sz = C.fbs[k, 2]
    bx = C.mbb[k, 0]
    by = C.mbb[k, 1]
    bz = C.mbb[k, 2]
    if C.cflag[k] & F_NORMAL:
        ox = C.nold[k, 0]
        oy = C.nold[k, 1]
        oz = C.nold[k, 2]
        sx, sy, sz = rotate_into_plane(sx, sy, sz, ox, oy, oz, nx, ny, nz, twist)
        bx, by, bz = rotate_into_plane(bx, by, bz, ox, oy, oz, nx, ny, nz, twist)
    ddn = ddx * nx + ddy * ny + ddz * nz
    dtn = dthx * nx + dthy * ny + dthz * nz
    fbn = C.fbn[k] + kbn * area * ddn
    sx -= kbs * area * (ddx - ddn * nx)
    sy -= kbs * area * (ddy - ddn * ny)
    sz -= kbs * area * (ddz - ddn * nz)
    mbt = C.mbt[k] - kbs * polar * dtn
    bx -= kbn * inertia * (dthx - dtn * nx)
    by -= kbn * inertia * (dthy - dtn * ny)
    bz -= kbn * inertia * (dthz - dtn * nz)
    beta = p[P_PB_MCF]
    sigma = fbn / area + beta * math.sqrt(bx * bx + by * by + bz * bz) * rb / inertia
    tau = math.sqrt(sx * sx + sy * sy + sz * sz) / area + beta * abs(mbt) * rb / polar
    ten = p[P_PB_TEN]
    state = BONDED
    if sigma >= ten:
        state = BROKEN_TENSION
    else:
        s = fbn / area
        tau_c = p[P_PB_COH] - min(s, ten) * p[P_PB_TANFA]
        if tau >= tau_c:
            state = BROKEN_SHEAR
    if state != BONDED:
        C.e_bond_break[k] += bond_energy(p, r1, r2, fbn, sx, sy, sz, mbt, bx, by, bz)
        C.bstate[k] = state
        fbn = 0.0
        sx = 0.0
        sy = 0.0
        sz = 0.0
        mbt = 0.0
        bx = 0.0
        by = 0.0
        bz = 0.0
    C.fbn[k] = fbn
    C.fbs[k, 0] = sx
    C.fbs[k, 1] = sy
    C.fbs[k, 2] = sz
    C.mbt[k] = mbt
    C.mbb[k, 0] = bx
    C.mbb[k, 1] = by
    C.mbb[k, 2] = bz
    return -fbn * nx + sx, -fbn * ny + sy, -fbn * nz + sz
