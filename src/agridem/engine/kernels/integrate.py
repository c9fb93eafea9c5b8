"""Integration: a chunk of balls' advance (physics.md 3, 4.1).

:func:`advance_chunk` completes the loads of a chunk's balls and moves them: the
gather of the pairs where a ball is end2 (gravity and the pairs where it is end1 are
summed by the pair pass), its wall contacts
(with :func:`~agridem.engine.kernels.wall_pass.resolve_facets` and the law block),
local damping, the leapfrog kick and the drift. :func:`advance_balls` runs it over
every chunk after the pair pass, the reference order that the fused sweep
(:func:`~agridem.engine.kernels.schedule.cycle_balls`) reproduces to the bit. Each wall
contact belongs to one ball, so nothing is written by two threads and the result is
independent of the thread count.

Rules (the measurements behind them: docs/performance.md):

- Within a ball's work, load everything before storing anything: numba cannot tell
  that the arrays do not overlap, so a store makes every later load wait for it.
- The sign of a velocity is unpredictable: sign arithmetic, not branches.
- Gather a chunk's end2 records in a short loop of its own, before the long per-ball
  loop: the records were written in row order and are read out of it, mostly from
  beyond the L2 cache, and in a short loop the loads of many balls are in flight at
  once.
- Write only what someone reads: the accelerations on a cycle loop's last cycle, the
  damping work only when there is some.
- Keep :func:`advance_chunk` one function: split into helpers that take the tables
  (even ``inline="always"`` ones), it made numba add reference-count calls
  (``NRT_incref`` / ``NRT_decref``, one per array of every table handed on) to every
  chunk. Count them in ``inspect_asm`` (``callq`` in the function's body) after a change.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from agridem.engine.contact import F_NORMAL, P_MU_R, P_RGAP, law_flag
from agridem.engine.geometry import TRIANGLE, piece_contact, piece_row
from agridem.engine.kernels.block import (
    PAIR_BLOCK,
    _BONDED,
    _EDASH,
    _EMUR,
    _ESLIP,
    _IMS,
    _MRX,
    _MRY,
    _MRZ,
    _MUR,
    _OAI,
    _OFN,
    _OFSX,
    _OFSY,
    _OFSZ,
    _ONX,
    _ONY,
    _ONZ,
    _OTX,
    _OTY,
    _OTZ,
    _RBAR,
    _SLIP,
    _W1X,
    _W1Y,
    _W1Z,
    _W2X,
    _W2Y,
    _W2Z,
    _WCX,
    _WCY,
    _WCZ,
    _WU2X,
    _WU2Y,
    _WU2Z,
    block_geometry,
    block_law,
    block_props,
    block_state,
    pair_scratch,
    rolling_sweep,
)
from agridem.engine.kernels.flat import CHUNK, FAST, load3, store3
from agridem.engine.kernels.pair_pass import bond_moments
from agridem.engine.kernels.wall_pass import chunk_wall_sums, resolve_facets


@njit(cache=True, inline="always")
def damped_kick(force, velocity, alpha, inv_mass, dt, fixed):
    """One degree of freedom: local damping (physics.md 3.1), then the leapfrog kick.

    The damping sign comes from the mid-step velocity estimate (A-11). Returns the
    acceleration, the new half-step velocity and the energy the damping took.
    A fixed degree of freedom keeps its velocity, and no damping acts on it.
    """
    if fixed:
        return 0.0, velocity, 0.0
    fdamp = 0.0
    if alpha > 0.0:
        # The sign of the velocity is unpredictable: sign arithmetic, not branches.
        vm = velocity + 0.5 * dt * force * inv_mass
        sign = (1.0 if vm > 0.0 else 0.0) - (1.0 if vm < 0.0 else 0.0)
        fdamp = -alpha * abs(force) * sign
    acc = (force + fdamp) * inv_mass
    vn = velocity + dt * acc
    return acc, vn, -fdamp * 0.5 * (velocity + vn) * dt


@njit(cache=True, parallel=True)
def advance_balls(balls, pairs, active, flat, wall_contacts, walls, props, dt, chunk_max, parts,
                  wall_sums, rolling):
    """Gather the end2 pair forces, compute wall contacts, damp, kick and drift every
    ball (gravity and the end1 pair forces are in ``balls.force`` from
    :func:`~agridem.engine.kernels.pair_pass.pair_forces`).

    ``chunk_max[c, 0]`` receives the largest squared displacement since the
    last build in chunk ``c``, ``chunk_max[c, 1]`` a non-finite flag,
    ``chunk_max[c, 2]`` the largest squared displacement since the last
    :func:`~agridem.engine.kernels.active.filter_active`. Each thread takes one run of
    chunks, ``parts[p]:parts[p + 1]``
    (:func:`~agridem.engine.kernels.schedule.balance_parts`). ``wall_sums[c]``: chunk
    ``c``'s wall loads (:func:`~agridem.engine.kernels.wall_pass.chunk_wall_sums`).
    """
    every = np.zeros(balls.pos.shape[0], np.uint8)
    for p in prange(parts.shape[0] - 1):
        block_in, block_out, block_pair, block_slot, block_ball = pair_scratch()
        for c in range(parts[p], parts[p + 1]):
            advance_chunk(balls, pairs, active, flat, wall_contacts, walls, props, dt,
                          chunk_max, c, every, 0, True, wall_sums, block_in, block_out,
                          block_slot, block_ball, rolling)


@njit(cache=True, fastmath=FAST, error_model="numpy")
def advance_chunk(balls, pairs, active, flat, wall_contacts, walls, props, dt, chunk_max, c,
                  late, phase, accel, wall_sums, block_in, block_out, block_slot, block_ball,
                  rolling):
    """:func:`advance_balls` for the balls ``i`` of chunk ``c`` with ``late[i] ==
    phase`` (:func:`~agridem.engine.kernels.schedule.cycle_balls`); phase 1 merges its
    maxima into ``chunk_max[c]``.

    ``accel``: store the accelerations. Nothing in the cycle reads them, only Python
    between cycle loops (the energy ledger's whole-step velocities, monitors), so
    ``run_cycles`` stores them on its last cycle only.

    The pass that completes the chunk (phase 0 when no ball of it is late, else
    phase 1) sums its wall loads into ``wall_sums[c]``
    (:func:`~agridem.engine.kernels.wall_pass.chunk_wall_sums`). ``block_*``: the
    thread's block scratch (:func:`~agridem.engine.kernels.block.pair_scratch`).

    Fused kernel: the gather of end2's records, the wall contacts in blocks and the
    kick and drift run over one chunk's balls in one function, which unpacks the tables
    once; helpers taking the tables added reference-count calls per chunk (module
    docstring).
    """
    # Local names for the arrays: numba then keeps their metadata in registers
    # instead of re-reading it through the tuple after every store; the (n, 3)
    # arrays as flat views (:mod:`.flat`).
    b_pos = flat.pos
    b_vel = flat.vel
    b_spin = flat.spin
    b_force = flat.force
    b_torque = flat.torque
    b_accel = flat.accel
    b_ang_accel = flat.ang_accel
    b_radius = balls.radius
    b_inv_mass = balls.inv_mass
    b_inv_inertia = balls.inv_inertia
    b_material = balls.material
    b_fixed = balls.fixed
    b_damping = balls.damping
    b_pos_build = flat.pos_build
    b_e_damp = balls.e_damp
    a_offset = flat.offset
    a_hot = active.hot
    a_bonded = active.bonded
    a_col_ptr = active.col_ptr
    a_col_idx = active.col_idx
    a_load = flat.load
    c_bstate = pairs.bstate
    c_mbt = pairs.mbt
    c_mbb = pairs.mbb
    w_row_ptr = wall_contacts.row_ptr
    w_piece = wall_contacts.piece
    w_fs = flat.w_fs
    w_fn = wall_contacts.fn
    w_nold = flat.w_nold
    w_cflag = wall_contacts.cflag
    w_force = flat.w_force
    w_arm = wall_contacts.arm
    w_point = flat.w_point
    w_e_slip = wall_contacts.e_slip
    w_e_dash = wall_contacts.e_dash
    w_e_work = wall_contacts.e_work
    w_q = flat.w_q
    w_gap = wall_contacts.gap
    w_nrm = flat.w_nrm
    w_feature = wall_contacts.feature
    w_keep = wall_contacts.keep
    w_ptype = walls.ptype
    w_geom = walls.geom
    w_pflags = walls.pflags
    w_pwall = walls.pwall
    w_pvid = walls.pvid
    wl_material = walls.material
    wl_center = walls.center
    wl_velocity = walls.velocity
    wl_spin = walls.spin
    n = balls.pos.shape[0]
    has_moment = c_mbb.shape[0] == pairs.pj.shape[0] and pairs.pj.shape[0] > 0
    dmax = 0.0
    bad = 0.0
    amax = 0.0
    lo = c * CHUNK
    hi = min(n, (c + 1) * CHUNK)
    # Gravity and the pairs where a ball is end1 were summed by the pair pass; add the
    # pairs where it is end2 (+F, arm aj along -n), for the whole chunk first: the
    # records were written in row order and are read here out of it, mostly from
    # beyond the L2 cache, and in a loop this short the loads of many balls are in
    # flight at once (inside the long per-ball loop below they come one ball at a
    # time). Same sums in the same order.
    if phase != 0:
        dmax = chunk_max[c, 0]
        bad = chunk_max[c, 1]
        amax = chunk_max[c, 2]
    waiting = 0  # balls of the chunk that the other phase advances
    for ball in range(lo, hi):
        i = np.uint32(ball)  # unsigned: no negative-index code on its loads and stores
        if late[i] != phase:
            waiting += 1
            continue
        fx, fy, fz = load3(b_force, i)
        tx, ty, tz = load3(b_torque, i)
        for q in range(a_col_ptr[i], a_col_ptr[i + 1]):
            slot = np.uint32(a_col_idx[q])
            a = a_load[8 * slot + 7]
            fx += a_load[8 * slot]
            fy += a_load[8 * slot + 1]
            fz += a_load[8 * slot + 2]
            tx -= a * a_load[8 * slot + 3]
            ty -= a * a_load[8 * slot + 4]
            tz -= a * a_load[8 * slot + 5]
        if has_moment and a_bonded[i]:
            tx, ty, tz = bond_moments(active, c_bstate, c_mbt, c_mbb, i, tx, ty, tz)
        if rolling is not None:
            for q in range(a_col_ptr[i], a_col_ptr[i + 1]):
                slot = np.uint32(a_col_idx[q])
                tx += rolling.mr[3 * slot]
                ty += rolling.mr[3 * slot + 1]
                tz += rolling.mr[3 * slot + 2]
        store3(b_force, i, fx, fy, fz)
        store3(b_torque, i, tx, ty, tz)
    # The wall contacts, in blocks as in the pair pass: a scalar sweep that resolves
    # each ball's contacts with its walls' shapes and lists those within the reference
    # gap, the law over the block in vector instructions (:func:`block_law`; one
    # contact at a time, it is a chain of square roots and divisions), and a scalar
    # sweep of the stores and the ball's share, in row order.
    # A chunk without wall candidates (most, inside a big bed) skips the ball loop.
    ball = lo if w_row_ptr[hi] > w_row_ptr[lo] else hi
    wk = 0
    wk1 = 0
    x = y = z = r = im = v0 = v1 = v2 = w0x = w0y = w0z = 0.0
    mi = np.uint32(0)
    i = np.uint32(0)
    while True:
        nb = 0
        while nb < PAIR_BLOCK and (wk < wk1 or ball < hi):
            if wk == wk1:
                # The next ball: all its candidates' geometry first (the facets are
                # resolved together), and its own data once.
                i = np.uint32(ball)
                ball += 1
                if late[i] != phase:
                    continue
                wk = w_row_ptr[i]
                wk1 = w_row_ptr[i + 1]
                if wk == wk1:
                    continue
                x, y, z = load3(b_pos, i)
                r = b_radius[i]
                kept_facets = 0
                mi = np.uint32(b_material[i])
                for q in range(wk, wk1):
                    k = np.uint32(q)
                    pc = np.uint32(w_piece[k])
                    qx, qy, qz, nx, ny, nz, gap, feat, ok = piece_contact(
                        w_ptype[pc], piece_row(w_geom, pc), w_pflags[pc], x, y, z, r)
                    store3(w_q, k, qx, qy, qz)
                    store3(w_nrm, k, nx, ny, nz)
                    w_gap[k] = gap
                    w_feature[k] = feat if ok else -1
                    rgap = props[mi, wl_material[w_pwall[pc]], P_RGAP]
                    w_keep[k] = 1 if (ok and gap <= rgap) else 0
                    if w_ptype[pc] == TRIANGLE and w_keep[k] == 1:
                        kept_facets += 1
                # With at most one facet in reach there is nothing to resolve: a facet
                # that would make an edge/vertex contact redundant is nearer, so it is
                # in reach too.
                if kept_facets >= 2:
                    resolve_facets(w_piece, w_feature, w_keep, w_cflag, wall_contacts.q,
                                   wall_contacts.fs, w_fn, wall_contacts.nold,
                                   wall_contacts.mr, w_ptype, w_pwall, w_pvid, wk, wk1, r)
                im = b_inv_mass[i]
                v0, v1, v2 = load3(b_vel, i)
                w0x, w0y, w0z = load3(b_spin, i)
                continue
            k = np.uint32(wk)
            wk += 1
            if w_keep[k] == 0:
                if w_cflag[k] != 0:
                    w_cflag[k] = 0
                    w_fn[k] = 0.0
                    for d in range(3):
                        w_fs[3 * k + d] = 0.0
                    if rolling is not None:
                        store3(rolling.w_mr, k, 0.0, 0.0, 0.0)
                store3(w_force, k, 0.0, 0.0, 0.0)
                w_arm[k] = 0.0
                continue
            col = nb & (PAIR_BLOCK - 1)
            pc = np.uint32(w_piece[k])
            w = np.uint32(w_pwall[pc])
            block_props(block_in, col, props, mi, np.uint32(wl_material[w]))
            nx, ny, nz = load3(w_nrm, k)
            gap = w_gap[k]
            a = r + 0.5 * gap
            cx = x + a * nx
            cy = y + a * ny
            cz = z + a * nz
            u1x = v0 + a * (w0y * nz - w0z * ny)
            u1y = v1 + a * (w0z * nx - w0x * nz)
            u1z = v2 + a * (w0x * ny - w0y * nx)
            # Velocity of the wall's material point at the contact point.
            s0 = wl_spin[w, 0]
            s1 = wl_spin[w, 1]
            s2 = wl_spin[w, 2]
            rcx = cx - wl_center[w, 0]
            rcy = cy - wl_center[w, 1]
            rcz = cz - wl_center[w, 2]
            u2x = wl_velocity[w, 0] + s1 * rcz - s2 * rcy
            u2y = wl_velocity[w, 1] + s2 * rcx - s0 * rcz
            u2z = wl_velocity[w, 2] + s0 * rcy - s1 * rcx
            flag = w_cflag[k]
            block_state(block_in, col, flag, w_fs[3 * k], w_fs[3 * k + 1], w_fs[3 * k + 2],
                        w_fn[k], w_nold[3 * k], w_nold[3 * k + 1], w_nold[3 * k + 2])
            block_in[_IMS + col] = im
            block_in[_BONDED + col] = 0.0
            block_geometry(block_out, col, gap, nx, ny, nz, a, (u2x - u1x) * dt,
                           (u2y - u1y) * dt, (u2z - u1z) * dt,
                           0.5 * ((w0x + s0) * nx + (w0y + s1) * ny + (w0z + s2) * nz) * dt)
            block_in[_WCX + col] = cx
            block_in[_WCY + col] = cy
            block_in[_WCZ + col] = cz
            block_in[_WU2X + col] = u2x
            block_in[_WU2Y + col] = u2y
            block_in[_WU2Z + col] = u2z
            if rolling is not None:
                # A wall's curvature is taken as zero: Rbar = R (A-18); end2's spin is the
                # wall's.
                block_in[_MUR + col] = props[mi, np.uint32(wl_material[w]), P_MU_R]
                block_in[_RBAR + col] = r
                block_in[_MRX + col] = rolling.w_mr[3 * k]
                block_in[_MRY + col] = rolling.w_mr[3 * k + 1]
                block_in[_MRZ + col] = rolling.w_mr[3 * k + 2]
                block_in[_W1X + col] = w0x
                block_in[_W1Y + col] = w0y
                block_in[_W1Z + col] = w0z
                block_in[_W2X + col] = s0
                block_in[_W2Y + col] = s1
                block_in[_W2Z + col] = s2
            block_slot[col] = k
            block_ball[col] = i
            nb += 1
        if nb == 0:
            break
        block_law(block_in, block_out, nb, dt)
        if rolling is not None:
            rolling_sweep(block_in, block_out, nb, dt)
        for s in range(nb):
            k = np.uint32(block_slot[s])
            j = np.uint32(block_ball[s])
            store3(w_fs, k, block_out[_OFSX + s], block_out[_OFSY + s], block_out[_OFSZ + s])
            w_fn[k] = block_out[_OFN + s]
            w_e_slip[k] += block_out[_ESLIP + s]
            e_dash = block_out[_EDASH + s]
            if e_dash != 0.0:
                w_e_dash[k] += e_dash
            nx = block_out[_ONX + s]
            ny = block_out[_ONY + s]
            nz = block_out[_ONZ + s]
            store3(w_nold, k, nx, ny, nz)
            w_cflag[k] = law_flag(w_cflag[k], block_out[_SLIP + s] != 0.0) | F_NORMAL
            gx = block_out[_OTX + s]
            gy = block_out[_OTY + s]
            gz = block_out[_OTZ + s]
            a = block_out[_OAI + s]
            store3(w_force, k, gx, gy, gz)
            w_arm[k] = a
            store3(w_point, k, block_in[_WCX + s], block_in[_WCY + s], block_in[_WCZ + s])
            w_e_work[k] -= (gx * block_in[_WU2X + s] + gy * block_in[_WU2Y + s]
                            + gz * block_in[_WU2Z + s]) * dt
            b_force[3 * j] -= gx
            b_force[3 * j + 1] -= gy
            b_force[3 * j + 2] -= gz
            b_torque[3 * j] -= a * (ny * gz - nz * gy)
            b_torque[3 * j + 1] -= a * (nz * gx - nx * gz)
            b_torque[3 * j + 2] -= a * (nx * gy - ny * gx)
            if rolling is not None:
                # The wall (end2) takes +M, the ball -M; the moving wall works on it.
                mx = block_in[_MRX + s]
                my = block_in[_MRY + s]
                mz = block_in[_MRZ + s]
                store3(rolling.w_mr, k, mx, my, mz)
                b_torque[3 * j] -= mx
                b_torque[3 * j + 1] -= my
                b_torque[3 * j + 2] -= mz
                rolling.e_roll[j] += block_in[_EMUR + s]
                w_e_work[k] -= (mx * block_in[_W2X + s] + my * block_in[_W2Y + s]
                                + mz * block_in[_W2Z + s]) * dt
        if nb < PAIR_BLOCK:
            break
    for ball in range(lo, hi):
        i = np.uint32(ball)
        if late[i] != phase:
            continue
        fx, fy, fz = load3(b_force, i)
        tx, ty, tz = load3(b_torque, i)
        # Local damping, kick, drift. Every load comes before every store: numba cannot
        # tell that the arrays do not overlap, so a store in between forces the later
        # loads to wait for it.
        alpha = b_damping[i]
        im = b_inv_mass[i]
        ii = b_inv_inertia[i]
        fixed = b_fixed[i]
        vx, vy, vz = load3(b_vel, i)
        sx, sy, sz = load3(b_spin, i)
        px, py, pz = load3(b_pos, i)
        bx, by, bz = load3(b_pos_build, i)
        ox, oy, oz = load3(a_offset, i)
        ax, vx, e0 = damped_kick(fx, vx, alpha, im, dt, (fixed & 1) != 0)
        wx, sx, e3 = damped_kick(tx, sx, alpha, ii, dt, (fixed & 8) != 0)
        ay, vy, e1 = damped_kick(fy, vy, alpha, im, dt, (fixed & 2) != 0)
        wy, sy, e4 = damped_kick(ty, sy, alpha, ii, dt, (fixed & 16) != 0)
        az, vz, e2 = damped_kick(fz, vz, alpha, im, dt, (fixed & 4) != 0)
        wz, sz, e5 = damped_kick(tz, sz, alpha, ii, dt, (fixed & 32) != 0)
        px += dt * vx
        py += dt * vy
        pz += dt * vz
        if accel:
            store3(b_accel, i, ax, ay, az)
            store3(b_ang_accel, i, wx, wy, wz)
        store3(b_vel, i, vx, vy, vz)
        store3(b_spin, i, sx, sy, sz)
        store3(b_pos, i, px, py, pz)
        e_damp = ((e0 + e3) + (e1 + e4)) + (e2 + e5)
        if e_damp != 0.0:
            # Without local damping (B1's dashpots) the sum stays as it is: fewer bytes
            # to move, which counts where the balls outgrow the caches.
            b_e_damp[i] += e_damp
        ex = px - bx
        ey = py - by
        ez = pz - bz
        d2 = ex * ex + ey * ey + ez * ez
        if d2 > dmax:
            dmax = d2
        elif not (d2 <= dmax):
            bad = 1.0
        ex -= ox
        ey -= oy
        ez -= oz
        # A hot ball's pairs are all listed: its motion does not call the next filter.
        amax = max(amax, ex * ex + ey * ey + ez * ez if a_hot[i] == 0 else 0.0)
    chunk_max[c, 0] = dmax
    chunk_max[c, 1] = bad
    chunk_max[c, 2] = amax
    if phase == 1 or waiting == 0:
        chunk_wall_sums(wall_contacts, walls, balls, props, c, wall_sums)
