"""The pair pass: the ball-ball contacts of every row of active candidates (physics.md
1, 2, 4.1).

A row is ball ``i`` and its active candidates ``i < j``. :func:`pair_rows` lists the
row's contacts into a law block (:mod:`.block`), runs the geometry and the linear law
over the block in vector instructions, then runs the bonds and the stores: each
pair's load (force, n x force, arms) is stored once, as one record in its slot, and
end1's share is summed, after gravity, into ball ``i``. End2's share is gathered by
the ball pass (:mod:`.integrate`), which adds the bond moments (:func:`bond_moments`).

Rules (the measurements behind them: docs/performance.md):

- The laws are scalar functions (values in, values out); the loops load and store
  the arrays themselves.
- Do not branch on what the data decide case by case (whether a candidate touches,
  where a row ends): such a branch is mispredicted about every other time. Write
  every candidate to the next column and advance the column count by the outcome;
  add a finished row's sums with a 0/1 factor. Branches on settings (one material,
  dashpots, bonds) are predicted well.
- Index with unsigned integers where the index comes from an array (``np.uint32``,
  ``np.uint64``), so that no negative-index code runs on every load and store.
- Unpack the tuples' fields into locals: numba then keeps their metadata in
  registers instead of re-reading it through the tuple after every store.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from agridem.engine.contact import (
    BONDED,
    F_NORMAL,
    MODEL_PBOND,
    P_BETA_N,
    P_BETA_S,
    P_MODEL,
    P_MU_R,
    P_RGAP,
    bond_law,
    bond_props,
    law_flag,
    law_open,
)
from agridem.engine.kernels.block import (
    PAIR_BLOCK,
    _BONDED,
    _DX,
    _DY,
    _DZ,
    _EDASH,
    _EMUR,
    _ESLIP,
    _IMS,
    _MRX,
    _MRY,
    _MRZ,
    _MUR,
    _NOX,
    _NOY,
    _NOZ,
    _OAI,
    _OAJ,
    _ODDX,
    _ODDY,
    _ODDZ,
    _OFN,
    _OFSX,
    _OFSY,
    _OFSZ,
    _OGAP,
    _ONX,
    _ONY,
    _ONZ,
    _OTWIST,
    _OTX,
    _OTY,
    _OTZ,
    _R1,
    _R2,
    _RBAR,
    _RGAP,
    _SLIP,
    _V1X,
    _V1Y,
    _V1Z,
    _V2X,
    _V2Y,
    _V2Z,
    _W1X,
    _W1Y,
    _W1Z,
    _W2X,
    _W2Y,
    _W2Z,
    block_props,
    block_state,
    law_sweep,
    pair_scratch,
    rolling_sweep,
)
from agridem.engine.kernels.flat import CHUNK, FAST, load3, store3


@njit(cache=True, parallel=True)
def pair_forces(balls, pairs, active, flat, props, gravity, dt, parts, one_material, rolling):
    """Forces of the active ball-ball candidate pairs (``active``, see
    :func:`~agridem.engine.kernels.active.filter_active`), row by row (ball ``i`` and its
    pairs ``i < j``): the pair pass alone, the reference order that the fused sweep
    (:func:`~agridem.engine.kernels.schedule.cycle_balls`) reproduces to the bit.

    Each pair's load record is stored once, in its active slot ``active.load`` (for
    end2's gather and for the monitors); end1's share, with gravity, is summed on the
    way into ``balls.force[i]`` and ``balls.torque[i]``, so the per-ball pass reads only
    the slots where a ball is end2. The parallel loop hands each thread one run of
    chunks of balls, ``parts[p]:parts[p + 1]``
    (:func:`~agridem.engine.kernels.schedule.balance_parts`). Numba does not write back
    through NamedTuple fields inside a prange body, so the work lives in a plain
    function. ``one_material``: the material of every ball, or -1 when they differ
    (:func:`one_ball_material`).
    """
    n = balls.pos.shape[0]
    for p in prange(parts.shape[0] - 1):
        block_in, block_out, block_pair, block_slot, block_ball = pair_scratch()
        pair_rows(balls, pairs, active, flat, props, gravity, dt, min(n, parts[p] * CHUNK),
                  min(n, parts[p + 1] * CHUNK), one_material, block_in, block_out, block_pair,
                  block_slot, block_ball, rolling)


@njit(cache=True)
def one_ball_material(material):
    """The material index shared by every ball, or -1 when there are several.

    With one material every ball-ball pair has the same properties: the pair pass
    then writes them into its block once, not once per contact (eight loads and
    eight stores fewer per contact; most lab specimens are of one material)."""
    n = material.shape[0]
    if n == 0:
        return -1
    m0 = material[0]
    for i in range(1, n):
        if material[i] != m0:
            return -1
    return np.int64(m0)


@njit(cache=True, fastmath=FAST, error_model="numpy")
def pair_rows(balls, pairs, active, flat, props, gravity, dt, r0, r1, one_material, block_in,
              block_out, block_pair, block_slot, block_ball, rolling):
    """The pair pass over rows ``r0:r1``, in blocks of up to ``PAIR_BLOCK`` contacts:
    a scalar sweep over the active candidates that lists the contacts (their state,
    properties and the two balls' data into the block), the geometry and the law over
    the block in vector instructions (:func:`law_sweep`), and a scalar sweep that
    stores the results and sums end1's share. The blocks keep the row order, so
    every sum is taken in the order of an unblocked loop. Division by zero gives
    inf/nan here (numpy's error model); non-finite positions stop the run.
    ``block_*``: one thread's scratch (:func:`pair_scratch`).

    Fused kernel: the three sweeps share the block and the row being listed (ball
    ``i``'s data, loaded once per row, and its energy sums), which stay in registers
    across the blocks of a row, and the rows are read in one pass over memory; helpers
    that take the tables as arguments would cost reference counts.
    """
    # Local names for the arrays: numba then keeps their metadata in registers
    # instead of re-reading it through the tuple after every store; the (n, 3)
    # arrays as flat views (:mod:`.flat`).
    b_pos = flat.pos
    b_vel = flat.vel
    b_spin = flat.spin
    b_radius = balls.radius
    b_inv_mass = balls.inv_mass
    b_material = balls.material
    b_mass = balls.mass
    b_force = flat.force
    b_torque = flat.torque
    c_pj = pairs.pj
    b_e_slip = balls.e_slip
    b_e_dash = balls.e_dash
    c_bstate = pairs.bstate
    c_fbn = pairs.fbn
    c_fbs = pairs.fbs
    c_mbt = pairs.mbt
    c_mbb = pairs.mbb
    c_e_bond_break = pairs.e_bond_break
    a_ptr = active.ptr
    a_k = active.k
    a_load = flat.load
    a_fs = flat.fs
    a_fn = active.fn
    a_nold = flat.nold
    a_cflag = active.cflag
    a_bonded = active.bonded
    m = c_pj.shape[0]
    has_bonds = c_bstate.shape[0] == m and m > 0
    g0 = gravity[0]
    g1 = gravity[1]
    g2 = gravity[2]
    # Columns that are the same for every contact are written once (one material:
    # the properties; no dashpot: the masses, which the law then picks away; no
    # bonds: the bond flag).
    uniform = one_material >= 0
    rgap_one = 0.0
    masses = True
    if uniform:
        mo = np.uint32(one_material)
        rgap_one = props[mo, mo, P_RGAP]
        masses = props[mo, mo, P_BETA_N] > 0.0 or props[mo, mo, P_BETA_S] > 0.0
        for s in range(PAIR_BLOCK):
            block_props(block_in, s, props, mo, mo)
            block_in[_IMS + s] = 1.0
            if rolling is not None:
                block_in[_MUR + s] = props[mo, mo, P_MU_R]
    if not has_bonds:
        for s in range(PAIR_BLOCK):
            block_in[_BONDED + s] = 0.0
    # The slip and dashpot energies of row ``e_i``'s contacts, summed in the row's order
    # and added to the ball's when the next row's contacts start (contacts come in row
    # order): no per-ball scratch, which grows with the model.
    e_i = np.uint32(r0)
    e_slip_row = 0.0
    e_dash_row = 0.0
    e_roll_row = 0.0
    ii = r0
    q = 0
    q1 = 0
    xi = yi = zi = ri = imi = vi0 = vi1 = vi2 = wi0 = wi1 = wi2 = 0.0
    mi = np.uint32(0)
    in_row = False
    row_bonds = False
    while ii < r1:
        # Sweep 1, row after row until the block is full: every active candidate is
        # written to the next column, which is kept only for a contact (no branch on
        # whether it is one).
        nb = 0
        while ii < r1 and nb < PAIR_BLOCK:
            if not in_row:
                # Entering row ii: end1's share starts from gravity (the order of
                # additions a gather would use), and ball i's own data is loaded once.
                i = np.uint32(ii)
                mass_i = b_mass[i]
                store3(b_force, i, mass_i * g0, mass_i * g1, mass_i * g2)
                store3(b_torque, i, 0.0, 0.0, 0.0)
                q = a_ptr[i]
                q1 = a_ptr[i + 1]
                if q == q1:
                    # Most rows of a loose or falling bed: nothing to list.
                    ii += 1
                    continue
                xi, yi, zi = load3(b_pos, i)
                ri = b_radius[i]
                mi = np.uint32(b_material[i])
                imi = b_inv_mass[i]
                vi0, vi1, vi2 = load3(b_vel, i)
                wi0, wi1, wi2 = load3(b_spin, i)
                # A ball without an intact bond reads no bond state.
                row_bonds = has_bonds and a_bonded[i] != 0
                in_row = True
            if q == q1:
                ii += 1
                in_row = False
                continue
            slot = np.uint32(q)
            # A column index known to lie in 0..PAIR_BLOCK-1 and an unsigned slot: no
            # negative-index code on each of the block's stores and the slot's loads.
            c = nb & (PAIR_BLOCK - 1)
            k = np.uint64(a_k[slot])
            q += 1
            j = np.uint32(c_pj[k])
            dx = b_pos[3 * j] - xi
            dy = b_pos[3 * j + 1] - yi
            dz = b_pos[3 * j + 2] - zi
            rj = b_radius[j]
            if uniform:
                reach = ri + rj + rgap_one
            else:
                mj = np.uint32(b_material[j])
                reach = ri + rj + props[mi, mj, P_RGAP]
                block_props(block_in, c, props, mi, mj)
            d2 = dx * dx + dy * dy + dz * dz
            bonded = row_bonds and c_bstate[k] == BONDED
            flag = a_cflag[slot]
            touch = (((reach >= 0.0) & (d2 <= reach * reach)) | bonded) & (d2 != 0.0)
            block_state(block_in, c, flag, a_fs[3 * slot], a_fs[3 * slot + 1], a_fs[3 * slot + 2],
                        a_fn[slot], a_nold[3 * slot], a_nold[3 * slot + 1],
                        a_nold[3 * slot + 2])
            block_in[_DX + c] = dx
            block_in[_DY + c] = dy
            block_in[_DZ + c] = dz
            block_in[_R1 + c] = ri
            block_in[_R2 + c] = rj
            block_in[_V1X + c] = vi0
            block_in[_V1Y + c] = vi1
            block_in[_V1Z + c] = vi2
            block_in[_W1X + c] = wi0
            block_in[_W1Y + c] = wi1
            block_in[_W1Z + c] = wi2
            block_in[_V2X + c] = b_vel[3 * j]
            block_in[_V2Y + c] = b_vel[3 * j + 1]
            block_in[_V2Z + c] = b_vel[3 * j + 2]
            block_in[_W2X + c] = b_spin[3 * j]
            block_in[_W2Y + c] = b_spin[3 * j + 1]
            block_in[_W2Z + c] = b_spin[3 * j + 2]
            if masses:
                block_in[_IMS + c] = imi + b_inv_mass[j]
            if has_bonds:
                block_in[_BONDED + c] = 1.0 if bonded else 0.0
            if rolling is not None:
                if not uniform:
                    block_in[_MUR + c] = props[mi, mj, P_MU_R]
                block_in[_RBAR + c] = ri * rj / (ri + rj)
                block_in[_MRX + c] = rolling.mr[3 * slot]
                block_in[_MRY + c] = rolling.mr[3 * slot + 1]
                block_in[_MRZ + c] = rolling.mr[3 * slot + 2]
            block_pair[c] = k
            block_slot[c] = slot
            block_ball[c] = ii
            nb += 1 if touch else 0
            if not touch and flag != 0:
                # Beyond the reference gap an inactive contact carries nothing: its
                # history and load record are zeroed once, when it opens (reset on
                # opening, A-17: the next touch starts with no history, and a slot
                # with no flag holds none), so it costs no stores after.
                a_cflag[slot] = 0
                a_fn[slot] = 0.0
                for d in range(3):
                    a_fs[3 * slot + d] = 0.0
                    a_nold[3 * slot + d] = 0.0
                for d in range(8):
                    a_load[8 * slot + d] = 0.0
                if rolling is not None:
                    for d in range(3):
                        rolling.mr[3 * slot + d] = 0.0
        # Sweep 2: geometry and the law, in vector instructions.
        law_sweep(block_in, block_out, nb, dt)
        if rolling is not None:
            rolling_sweep(block_in, block_out, nb, dt)
        # Sweep 3: the stores, the bonds, end1's share.
        for s in range(nb):
            k = np.uint64(block_pair[s])
            sq = block_slot[s]
            i = np.uint32(block_ball[s])
            flag = a_cflag[sq]
            if block_out[_OGAP + s] <= block_in[_RGAP + s]:
                flag = law_flag(flag, block_out[_SLIP + s] != 0.0)
                sx = block_out[_OFSX + s]
                sy = block_out[_OFSY + s]
                sz = block_out[_OFSZ + s]
                fn = block_out[_OFN + s]
                e_slip = block_out[_ESLIP + s]
                e_dash = block_out[_EDASH + s]
                fx = block_out[_OTX + s]
                fy = block_out[_OTY + s]
                fz = block_out[_OTZ + s]
            else:
                # Within reach of the distance test, beyond the reference gap by
                # round-off (or a bond stretched beyond it).
                flag, sx, sy, sz, fn, e_slip, e_dash, fx, fy, fz = law_open(
                    flag, a_fs[3 * sq], a_fs[3 * sq + 1], a_fs[3 * sq + 2], a_fn[sq])
            nx = block_out[_ONX + s]
            ny = block_out[_ONY + s]
            nz = block_out[_ONZ + s]
            ai = block_out[_OAI + s]
            # Without a branch (rows end at no predictable contact): a new row adds
            # the finished row's sums, the same row adds exact zeros.
            row_ends = 1.0 if i != e_i else 0.0
            b_e_slip[e_i] += e_slip_row * row_ends
            b_e_dash[e_i] += e_dash_row * row_ends
            if rolling is not None:
                rolling.e_roll[e_i] += e_roll_row * row_ends
            e_i = i
            e_slip_row = e_slip_row * (1.0 - row_ends) + e_slip
            e_dash_row = e_dash_row * (1.0 - row_ends) + e_dash
            if rolling is not None:
                # The moment on end2 (+M) goes with the record's slot, end1 takes -M; a
                # contact beyond the reference gap carries none (reset, A-17).
                inside = block_out[_OGAP + s] <= block_in[_RGAP + s]
                mx = block_in[_MRX + s] if inside else 0.0
                my = block_in[_MRY + s] if inside else 0.0
                mz = block_in[_MRZ + s] if inside else 0.0
                e_roll_row = (e_roll_row * (1.0 - row_ends)
                              + (block_in[_EMUR + s] if inside else 0.0))
                store3(rolling.mr, sq, mx, my, mz)
                b_torque[3 * i] -= mx
                b_torque[3 * i + 1] -= my
                b_torque[3 * i + 2] -= mz
            if block_in[_BONDED + s] != 0.0:
                # Own names for the bond's two materials: ``mi`` is the row's, which
                # sweep 1 keeps using when the row goes on in the next block.
                m1 = np.uint32(b_material[i])
                m2 = np.uint32(b_material[np.uint32(c_pj[k])])
                if props[m1, m2, P_MODEL] == MODEL_PBOND:
                    (state, fbn, bsx, bsy, bsz, mbt, bbx, bby, bbz, released,
                     bx, by, bz) = bond_law(
                        bond_props(props, m1, m2), c_fbn[k], c_fbs[k, 0], c_fbs[k, 1],
                        c_fbs[k, 2], c_mbt[k], c_mbb[k, 0], c_mbb[k, 1], c_mbb[k, 2],
                        (flag & F_NORMAL) != 0, block_in[_NOX + s], block_in[_NOY + s],
                        block_in[_NOZ + s], block_in[_R1 + s], block_in[_R2 + s], nx, ny, nz,
                        block_out[_ODDX + s], block_out[_ODDY + s], block_out[_ODDZ + s],
                        (block_in[_W2X + s] - block_in[_W1X + s]) * dt,
                        (block_in[_W2Y + s] - block_in[_W1Y + s]) * dt,
                        (block_in[_W2Z + s] - block_in[_W1Z + s]) * dt, block_out[_OTWIST + s])
                    c_bstate[k] = state
                    c_fbn[k] = fbn
                    c_fbs[k, 0] = bsx
                    c_fbs[k, 1] = bsy
                    c_fbs[k, 2] = bsz
                    c_mbt[k] = mbt
                    c_mbb[k, 0] = bbx
                    c_mbb[k, 1] = bby
                    c_mbb[k, 2] = bbz
                    if released != 0.0:
                        c_e_bond_break[k] += released
                    fx += bx
                    fy += by
                    fz += bz
            store3(a_fs, sq, sx, sy, sz)
            a_fn[sq] = fn
            cx = ny * fz - nz * fy
            cy = nz * fx - nx * fz
            cz = nx * fy - ny * fx
            a_load[8 * sq] = fx
            a_load[8 * sq + 1] = fy
            a_load[8 * sq + 2] = fz
            a_load[8 * sq + 3] = cx
            a_load[8 * sq + 4] = cy
            a_load[8 * sq + 5] = cz
            a_load[8 * sq + 6] = ai
            a_load[8 * sq + 7] = block_out[_OAJ + s]
            b_force[3 * i] -= fx
            b_force[3 * i + 1] -= fy
            b_force[3 * i + 2] -= fz
            b_torque[3 * i] -= ai * cx
            b_torque[3 * i + 1] -= ai * cy
            b_torque[3 * i + 2] -= ai * cz
            store3(a_nold, sq, nx, ny, nz)
            a_cflag[sq] = flag | F_NORMAL
    if r1 > r0:
        b_e_slip[e_i] += e_slip_row
        b_e_dash[e_i] += e_dash_row
        if rolling is not None:
            rolling.e_roll[e_i] += e_roll_row


@njit(cache=True)
def bond_moments(active, bstate, mbt, mbb, i, tx, ty, tz):
    """Add the bond moments of ball ``i``'s intact bonds to its torque (every
    intact bond is an active candidate).

    Mb is the moment on end2: end1 receives -Mb, end2 +Mb.
    """
    nold = active.nold
    for s in range(active.ptr[i], active.ptr[i + 1]):
        k = np.uint64(active.k[s])
        if bstate[k] == BONDED:
            tx -= mbt[k] * nold[s, 0] + mbb[k, 0]
            ty -= mbt[k] * nold[s, 1] + mbb[k, 1]
            tz -= mbt[k] * nold[s, 2] + mbb[k, 2]
    for q in range(active.col_ptr[i], active.col_ptr[i + 1]):
        s = active.col_idx[q]
        k = np.uint64(active.k[s])
        if bstate[k] == BONDED:
            tx += mbt[k] * nold[s, 0] + mbb[k, 0]
            ty += mbt[k] * nold[s, 1] + mbb[k, 1]
            tz += mbt[k] * nold[s, 2] + mbb[k, 2]
    return tx, ty, tz
