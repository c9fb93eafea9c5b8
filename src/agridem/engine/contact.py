"""PFC linear contact model (physics.md section 1) as scalar numba kernels.

The same law serves ball-ball and ball-wall contacts; only the kinematics that
feed it differ. Contact properties come from a material-pair table
``props[mat1, mat2, :]`` whose columns are the ``P_*`` indices below, so a
contact model is a set of columns plus a law, and the parallel-bond model adds
its columns and a law that runs beside this one in the same loop.

Per-contact state (arrays of the contact table, index ``k``; the law itself
works on scalars and the loops load and store them):
``fs[k]`` shear force on end2 (global vector in the contact plane),
``fn[k]`` linear normal force (compression positive), ``nold[k]`` the normal of
the previous step, ``cflag[k]`` bit flags. The law returns each step's slip and
dashpot dissipation; the loops accumulate them (per ball for ball-ball contacts,
per contact for wall contacts).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

# Columns of the material-pair property table.
P_KN = 0
P_KS = 1
P_MU = 2
P_BETA_N = 3
P_BETA_S = 4
P_DP_MODE = 5
P_RGAP = 6
P_LIN_MODE = 7
P_MODEL = 8
P_PB_KN = 9
P_PB_KS = 10
P_PB_TEN = 11
P_PB_COH = 12
P_PB_TANFA = 13
P_PB_RMUL = 14
P_PB_MCF = 15
NPROP = 16

MODEL_LINEAR = 0
MODEL_PBOND = 1

# Bits of cflag.
F_ACTIVE = 1  # linear part was active at the previous step
F_SLIP = 2  # sliding at the previous step
F_NORMAL = 4  # nold holds the previous step's normal (contact active or bonded)


@njit(cache=True, inline="always")
def rotate_into_plane(vx, vy, vz, nox, noy, noz, nx, ny, nz, twist):
    """Carry a stored contact-plane vector from the old plane into the new one.

    Minimal rotation taking ``n_old`` to ``n``, then a rotation about ``n`` by the
    mean spin (``twist`` = 0.5 (w1 + w2) . n dt), then removal of any residual
    normal part (physics.md 1.5; the classic PFC/Cundall form, as in YADE).

    Both rotations are exactly length-preserving (A-7): the first-order forms
    ``v + (n_old x n) x v`` and ``v + twist n x v`` lengthen a vector by a factor
    ``1 + angle^2 / 2`` every step, which accumulates on long-lived contacts (a
    bond turned through 90 degrees in 2000 steps grew by 6e-4). The tilt is
    Rodrigues' formula written without trigonometry (``a = n_old x n`` has length
    sin(angle), ``c = n_old . n`` is cos(angle)); the twist is the Cayley rotation,
    angle ``2 atan(twist / 2)`` = ``twist`` to third order.
    """
    ax = noy * nz - noz * ny
    ay = noz * nx - nox * nz
    az = nox * ny - noy * nx
    c = nox * nx + noy * ny + noz * nz
    if c > -0.999999:
        # v' = c v + a x v + (a . v) a / (1 + c)
        f = (ax * vx + ay * vy + az * vz) / (1.0 + c)
        rx = c * vx + (ay * vz - az * vy) + f * ax
        ry = c * vy + (az * vx - ax * vz) + f * ay
        rz = c * vz + (ax * vy - ay * vx) + f * az
    else:
        # A normal reversed within one step has no defined minimal rotation.
        rx = vx
        ry = vy
        rz = vz
    # Cayley rotation about n: v' = v + 2/(1+h^2) (h n x v + h^2 n x (n x v)), h = twist/2.
    h = 0.5 * twist
    px = ny * rz - nz * ry
    py = nz * rx - nx * rz
    pz = nx * ry - ny * rx
    qx = ny * pz - nz * py
    qy = nz * px - nx * pz
    qz = nx * py - ny * px
    g = 2.0 / (1.0 + h * h)
    sx = rx + g * (h * px + h * h * qx)
    sy = ry + g * (h * py + h * h * qy)
    sz = rz + g * (h * pz + h * h * qz)
    d = sx * nx + sy * ny + sz * nz
    return sx - d * nx, sy - d * ny, sz - d * nz


@njit(cache=True, inline="always")
def law_props(props, a, b):
    """The linear-law columns of material pair ``(a, b)`` as a tuple of scalars.

    The hot loops pass this tuple rather than a row view of ``props``: a view
    costs a reference-count update per contact in numba.
    """
    return (props[a, b, P_KN], props[a, b, P_KS], props[a, b, P_MU], props[a, b, P_BETA_N],
            props[a, b, P_BETA_S], props[a, b, P_DP_MODE], props[a, b, P_RGAP],
            props[a, b, P_LIN_MODE])


@njit(cache=True, inline="always")
def linear_law(lp, flag, fsx, fsy, fsz, fn_old, nox, noy, noz, gap, nx, ny, nz, ddx, ddy, ddz,
               twist, inv_mass_sum, dt, bonded):
    """Linear part plus dashpots of one contact over one step.

    In: ``lp`` (:func:`law_props` of the pair), the contact's stored state
    (flags, shear force ``fs`` on end2, linear normal force ``fn_old``, previous
    normal ``no``), its geometry (``gap``, unit normal ``n`` from end1 to end2),
    the relative displacement increment ``dd`` of end2 with respect to end1 over
    this step, the mean-spin ``twist`` (physics.md 1.5), ``inv_mass_sum`` =
    1/m1 + 1/m2 (1/m for a wall; its inverse is the dashpots' contact mass).

    Out: ``(flag, fsx, fsy, fsz, fn, slip_energy, dashpot_energy, fx, fy, fz)``:
    the new state, the energy dissipated this step by slip and by the dashpots,
    and the total force on end2. Scalars in and out, no arrays: in numba an
    array handed to an inlined function costs reference-count updates per call,
    which in the contact loop cost more than the law itself. The caller stores
    the state and maintains ``F_NORMAL`` and the previous normal.
    """
    kn, ks, mu, beta_n, beta_s, mode, rgap, lin_mode = lp
    if gap > rgap:
        if flag & F_ACTIVE:
            # Reset on deactivation: the next touch starts with no shear.
            fsx = 0.0
            fsy = 0.0
            fsz = 0.0
            fn_old = 0.0
        return (flag & ~(F_ACTIVE | F_SLIP), fsx, fsy, fsz, fn_old, 0.0, 0.0, 0.0, 0.0, 0.0)
    ddn = ddx * nx + ddy * ny + ddz * nz
    dsx = ddx - ddn * nx
    dsy = ddy - ddn * ny
    dsz = ddz - ddn * nz
    delta = rgap - gap
    was_active = (flag & F_ACTIVE) != 0
    c = 1.0
    if not was_active and ddn != 0.0:
        # Activation correction: count only the part of the step after first touch.
        c = -delta / ddn
        if c < 0.0:
            c = 1.0
        if c > 1.0:
            c = 1.0
    if lin_mode == 0.0:
        fnew = kn * delta
    else:
        fnew = fn_old - kn * c * ddn
    if fnew < 0.0:
        fnew = 0.0
    fx = fsx
    fy = fsy
    fz = fsz
    if was_active and (flag & F_NORMAL):
        fx, fy, fz = rotate_into_plane(fx, fy, fz, nox, noy, noz, nx, ny, nz, twist)
    fx -= ks * c * dsx
    fy -= ks * c * dsy
    fz -= ks * c * dsz
    # Coulomb limit and slip work without branches: whether a contact slides is
    # unpredictable, and a mispredicted branch here (resolved only at the end of
    # the law) cost more than the law itself (B1: 2.14 -> 1.84 ms per step).
    fmax = mu * fnew
    mag2 = fx * fx + fy * fy + fz * fz
    slip = mag2 > fmax * fmax
    sl = 1.0 if slip else 0.0
    # Exactly fmax / |T| when sliding and exactly 1 when sticking.
    f = fmax / math.sqrt(max(mag2, 1e-300)) * sl + (1.0 - sl)
    # Friction work on the slip part of the increment (physics.md 1.9): with the
    # trial force T = F_old - ks c ds, the slip displacement is u = (f - 1) T / ks
    # and w = (F_new + F_old) . u / 2 = (f - 1) ((1 + f) |T|^2 / ks + c ds . T) / 2;
    # f = 1 (sticking) gives exactly 0.
    iks = 1.0 / ks if ks > 0.0 else 0.0
    w = 0.5 * (f - 1.0) * ((1.0 + f) * mag2 * iks + c * (dsx * fx + dsy * fy + dsz * fz))
    e_slip = max(-w, 0.0)
    fx *= f
    fy *= f
    fz *= f
    tx = fnew * nx + fx
    ty = fnew * ny + fy
    tz = fnew * nz + fz
    e_dash = 0.0
    if beta_n > 0.0 or beta_s > 0.0:
        mass_c = 1.0 / inv_mass_sum
        fdn = 0.0
        if beta_n > 0.0:
            fdn = -2.0 * beta_n * math.sqrt(mass_c * kn) * ddn / dt
            if (mode == 1.0 or mode == 3.0) and not bonded and fnew + fdn < 0.0:
                fdn = -fnew
        cs = 0.0
        if beta_s > 0.0 and not ((mode == 2.0 or mode == 3.0) and slip):
            cs = 2.0 * beta_s * math.sqrt(mass_c * ks) / dt
        fdx = -cs * dsx
        fdy = -cs * dsy
        fdz = -cs * dsz
        e_dash = -(fdn * ddn + fdx * dsx + fdy * dsy + fdz * dsz)
        tx += fdn * nx + fdx
        ty += fdn * ny + fdy
        tz += fdn * nz + fdz
    flag = (flag & ~F_SLIP) | F_ACTIVE | (F_SLIP * np.uint8(slip))
    return flag, fx, fy, fz, fnew, e_slip, e_dash, tx, ty, tz
