"""The numba kernels of one DEM cycle (physics.md 4.1).

A cycle is, over flat arrays:

1. the pair work (:func:`pair_forces`) - every ball's row of active candidate
   pairs (``i < j``; :func:`filter_active` leaves out those that cannot touch
   before the next filter), in blocks of ``PAIR_BLOCK`` contacts: list the
   contacts, then geometry, relative motion and the linear law for the whole block
   in vector instructions, then the bonds and the stores; the pair's load (force,
   n x force, arms) is stored once, as one record, and end1's share is summed,
   after gravity, into ball ``i``;
2. the ball work (:func:`advance_balls`) - every ball: gather the pairs where it
   is end2 in a fixed order; resolve its wall contacts with the walls' shapes and
   run their law in blocks, as the pair work does; apply local damping, kick and
   drift. Each wall contact belongs to one ball, so nothing is written by two
   threads and the result is independent of the thread count;
3. :func:`advance_walls` - serial and small: add up the chunks' wall loads (each
   chunk's ball work sums its own, :func:`_chunk_wall_sums`), run the servos, move
   the walls.

The cycle runs 1 and 2 as one sweep, chunk by chunk (:func:`cycle_balls`); the
two passes as written above are the reference order, which it reproduces to the
bit. :func:`run_cycles` strings the cycles together for many steps without
returning to Python, and stops early when the Verlet list must be rebuilt.

Writing fast numba here (measured, B1 settled bed): the laws are scalar
functions (values in, values out) and the loops load and store the arrays
themselves. A row view such as ``props[a, b]`` (and, with the numba of that
time, an array handed to an inlined function) costs atomic reference-count
updates on every call; in the contact loop those cost more than the contact law
(removing them took B1 from 172 s to 111 s on one thread). Index with unsigned
integers where the index comes from an array (no negative-index wraparound code), and unpack tuple
fields into locals (fewer spills). Within a ball's work, load everything before
storing anything: numba cannot tell that the arrays do not overlap, so a store
makes every later load wait for it (the integration became 2x cheaper). Do not
branch on what the data decide case by case - whether a contact slides, the
sign of a velocity: such a branch is mispredicted about every other time, and
a branch resolved at the end of the contact law throws away the work after it;
computing both cases and choosing costs less (B1 on one thread: 2.14 -> 1.84 ms per
step). Branches on settings (the model, the dashpot mode) are predicted well.
One contact's law is a chain of dependent square roots and divisions that the
processor cannot overlap with the next contact's inside one long loop body; run
over a block of contacts held in flat scratch columns, with every choice a select
of two computed values (:func:`agridem.engine.contact.pick`), the law compiles to 4-wide
vector instructions (settled B1 bed, pair pass on one thread: 1.44 -> 1.31 ms).
The block is small (32 contacts): 64 or 256 put the scratch columns at 512 B or
2 KiB strides, where their loads and stores collide in the L1 cache (1.39 and
3.2 ms). Python's error model puts a check before every division; numpy's, used
in the hot loops, lets a division by zero give inf/nan, which the non-finite
check at the end of the step reports. The hot loops read the ``(n, 3)`` and
``(m, 8)`` arrays through flat views (row ``i`` starts at ``3 * i``): a 2-D index
multiplies by the row stride, a run-time value that, with some forty arrays
live, sits on the stack and is reloaded for every access; and every index is
unsigned or of known range (the block column is ``nb & (PAIR_BLOCK - 1)``), since
a signed one costs a compare and a conditional move for numpy's negative-index
rule on every load and store (settled B1 bed, one thread, best of 25 x 60 steps:
pair pass 1.40 -> 1.22 ms, ball pass 0.56 -> 0.47 ms, the same results to the
bit). The views are made once per cycle loop (:func:`flat_views`) and handed down:
numba's reshape costs about 80 ns a view, and the sweep's per-chunk functions made
24 of them per chunk of 256 balls (2.2 -> 1.4 us for a chunk with nothing to do).
Software prefetch of the second ball's data or of the end2 records was measured and
gave nothing.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from agridem.engine.contact import (
    F_ACTIVE,
    F_NORMAL,
    MODEL_PBOND,
    P_BETA_N,
    P_BETA_S,
    P_KN,
    P_MODEL,
    P_RGAP,
    law_core,
    law_flag,
    law_open,
    law_props,
)
from agridem.engine.geometry import TRIANGLE, piece_contact, piece_row
from agridem.engine.pbond import BONDED, bond_law, bond_props

# Contraction to FMA and reciprocal arithmetic only: no "nnan"/"ninf", so the
# non-finite checks stay, and every pair and ball runs the same code whatever
# the thread count, so results stay bitwise reproducible.
FAST = {"contract", "arcp"}
SERIAL_BELOW = 500  # balls; smaller models run the cycle on one thread
# The active skin adapts (:func:`run_cycles`): it grows when the active list lasted
# fewer steps than this, and shrinks when it lasted this many.
ACTIVE_GROW_BELOW = 8
ACTIVE_SHRINK_AFTER = 32
CHUNK = 256  # balls per reduction chunk (fixed, so reductions do not depend on threads)
PAIR_BLOCK = 32  # contacts per block of the pair pass (module docstring)
# A ball that moved more than HOT_MOVE active skins since the last filter lists all its
# candidates until the next one, unless more than HOT_MOST of the balls did (_mark_hot).
HOT_MOVE = 0.25
HOT_MOST = 1.0 / 64.0


@njit(cache=True, inline="always")
def _get3(a, i):
    """Row ``i`` of the flat view ``a`` of an ``(n, 3)`` array.

    Handing an array to these two inlined helpers costs nothing: numba prunes the
    reference counting of an array that is only indexed (the compiled cycle holds
    two atomic instructions in all, numba 0.68), unlike a row view such as ``a[i]``.
    """
    return a[3 * i], a[3 * i + 1], a[3 * i + 2]


@njit(cache=True, inline="always")
def _set3(a, i, x, y, z):
    """Store ``(x, y, z)`` as row ``i`` of the flat view ``a`` of an ``(n, 3)`` array."""
    a[3 * i] = x
    a[3 * i + 1] = y
    a[3 * i + 2] = z


class Flat(NamedTuple):
    """Flat views (row ``i`` at ``3 * i`` or ``8 * i``) of the ``(n, 3)`` and ``(m, 8)``
    arrays that the sweep indexes (module docstring), made once per cycle loop
    (:func:`run_cycles`) by :func:`flat_views`: a view made inside the per-chunk
    functions cost about 80 ns (numba's reshape helper and the reference counts),
    1.9 us per chunk for the two functions, about 5 % of a step of B1's settled bed."""

    pos: np.ndarray
    vel: np.ndarray
    spin: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    accel: np.ndarray
    ang_accel: np.ndarray
    pos_build: np.ndarray
    offset: np.ndarray
    load: np.ndarray
    fs: np.ndarray
    nold: np.ndarray
    w_fs: np.ndarray
    w_nold: np.ndarray
    w_force: np.ndarray
    w_point: np.ndarray
    w_q: np.ndarray
    w_nrm: np.ndarray


@njit(cache=True)
def flat_views(B, A, WC):
    """The :class:`Flat` views of the balls', the slots' and the wall contacts' arrays."""
    return Flat(B.pos.reshape(-1), B.vel.reshape(-1), B.spin.reshape(-1),
                B.force.reshape(-1), B.torque.reshape(-1), B.accel.reshape(-1),
                B.ang_accel.reshape(-1), B.pos_build.reshape(-1), A.offset.reshape(-1),
                A.load.reshape(-1), A.fs.reshape(-1), A.nold.reshape(-1), WC.fs.reshape(-1),
                WC.nold.reshape(-1), WC.force.reshape(-1), WC.point.reshape(-1),
                WC.q.reshape(-1), WC.nrm.reshape(-1))


@njit(cache=True, parallel=True)
def pair_forces(B, C, A, F, props, gravity, dt, parts, one_material):
    """Forces of the active ball-ball candidate pairs (``A``, see :func:`filter_active`),
    row by row (ball ``i`` and its pairs ``i < j``).

    Each pair's load record is stored once, in its active slot ``A.load`` (for
    end2's gather and for the monitors); end1's share, with gravity, is summed on
    the way into ``B.force[i]`` and ``B.torque[i]``, so the per-ball pass reads only
    the slots where a ball is end2. The parallel loop hands each thread one run of
    chunks of balls, ``parts[p]:parts[p + 1]`` (:func:`balance_parts`). Numba does not write
    back through NamedTuple fields inside a prange body, so the work lives in a
    plain function. ``one_material``: the material of every ball, or -1 when they differ
    (:func:`one_ball_material`).
    """
    n = B.pos.shape[0]
    for p in prange(parts.shape[0] - 1):
        S, O, SK, SQ, SI = pair_scratch()
        _pair_rows(B, C, A, F, props, gravity, dt, min(n, parts[p] * CHUNK),
                   min(n, parts[p + 1] * CHUNK), one_material, S, O, SK, SQ, SI)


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


@njit(cache=True, parallel=True)
def filter_active(B, C, A, props, active_skin):
    """Second level of the Verlet list: list, in every row, the candidates that can
    touch before some ball has moved ``active_skin / 2`` from where it is now.

    A candidate is left out when it is not in contact (no slot with a nonzero
    ``cflag``), not bonded, and its gap beyond the reference gap exceeds
    ``active_skin``: until a ball has moved that far, such a pair stays out of
    reach, and the pair pass would only test its distance and store nothing, so
    leaving it out changes no bit of the results. A *hot* ball (:func:`_mark_hot`)
    keeps every candidate, so that its own motion need not call the next filter: only
    the other balls' displacements count (:func:`_advance_chunk`). The kept candidates
    become the slots of :class:`~agridem.engine.arrays.Active`, in ascending pair order; the
    contact history moves from the old slots to the new ones (:func:`move_history`,
    serial), then the index by end2 is rebuilt (serial: it is a counting sort).
    ``A.offset`` keeps every ball's displacement since the build, as of this filter
    (``p - p_build`` is small, so float32 holds it to 1e-7 of the skin).
    """
    n = B.pos.shape[0]
    nchunks = (n + CHUNK - 1) // CHUNK
    hot = np.zeros(nchunks, np.int64)
    for c in prange(nchunks):
        hot[c] = _mark_hot(B, A, active_skin, c * CHUNK, min(n, (c + 1) * CHUNK))
    _unless_crowded(A, hot.sum())
    for c in prange(nchunks):
        _filter_rows(B, C, A, props, active_skin, c * CHUNK, min(n, (c + 1) * CHUNK))
    _slot_starts(A, n)
    for c in prange(nchunks):
        _fill_slots(C, A, c * CHUNK, min(n, (c + 1) * CHUNK))
    move_history(A)
    end2_index(C.pj, A)


@njit(cache=True)
def filter_active_serial(B, C, A, props, active_skin):
    """:func:`filter_active` on the calling thread."""
    n = B.pos.shape[0]
    _unless_crowded(A, _mark_hot(B, A, active_skin, 0, n))
    for c in range((n + CHUNK - 1) // CHUNK):
        _filter_rows(B, C, A, props, active_skin, c * CHUNK, min(n, (c + 1) * CHUNK))
    _slot_starts(A, n)
    _fill_slots(C, A, 0, n)
    move_history(A)
    end2_index(C.pj, A)


@njit(cache=True)
def _unless_crowded(A, hot):
    """Drop the hot marks when ``hot`` balls are more than one plus ``HOT_MOST`` of
    them (:func:`_mark_hot`)."""
    if hot > 1 + A.hot.shape[0] * HOT_MOST:
        A.hot[:] = 0


@njit(cache=True)
def _mark_hot(B, A, active_skin, r0, r1):
    """``A.hot[i] = 1`` for the balls ``r0:r1`` that moved more than ``HOT_MOVE *
    active_skin`` since the last filter (read before :func:`_filter_rows` renews
    ``A.offset``); returns how many.

    The next filter is due when some ball has moved ``0.45 active_skin`` (so that a
    pair left out cannot close its gap of ``active_skin``). In a settled bed that
    is set by a few rattlers, tens of times faster than the median ball: B1's
    settled bed filtered every 10 steps for them. Listing every candidate of a hot
    ball takes its pairs out of that bound, and the others set the pace (every
    80-120 steps there). The filter drops the marks when more than one ball and
    ``HOT_MOST`` of the others are hot: in a falling bed all move alike, and listing
    everything would cost the pair pass more than the filters it saves.
    """
    a_hot = A.hot
    if math.isinf(active_skin):
        for i in range(r0, r1):
            a_hot[i] = 0
        return 0
    b_pos = B.pos
    b_pos_build = B.pos_build
    a_offset = A.offset
    lim2 = (HOT_MOVE * active_skin) ** 2
    count = 0
    for ii in range(r0, r1):
        i = np.uint32(ii)
        ex = b_pos[i, 0] - b_pos_build[i, 0] - a_offset[i, 0]
        ey = b_pos[i, 1] - b_pos_build[i, 1] - a_offset[i, 1]
        ez = b_pos[i, 2] - b_pos_build[i, 2] - a_offset[i, 2]
        h = ex * ex + ey * ey + ez * ez > lim2
        a_hot[i] = 1 if h else 0
        count += 1 if h else 0
    return count


@njit(cache=True)
def _filter_rows(B, C, A, props, active_skin, r0, r1):
    b_pos = B.pos
    b_pos_build = B.pos_build
    b_radius = B.radius
    b_material = B.material
    c_row_ptr = C.row_ptr
    c_pj = C.pj
    c_bstate = C.bstate
    a_count = A.count
    a_keep = A.keep
    a_offset = A.offset
    a_ptr = A.ptr
    a_k = A.k
    a_cflag = A.cflag
    a_hot = A.hot
    has_bonds = c_bstate.shape[0] == c_pj.shape[0] and c_pj.shape[0] > 0
    keep_all = math.isinf(active_skin)
    for ii in range(r0, r1):
        i = np.uint32(ii)
        hot_i = a_hot[i] != 0
        xi = b_pos[i, 0]
        yi = b_pos[i, 1]
        zi = b_pos[i, 2]
        a_offset[i, 0] = xi - b_pos_build[i, 0]
        a_offset[i, 1] = yi - b_pos_build[i, 1]
        a_offset[i, 2] = zi - b_pos_build[i, 2]
        ri = b_radius[i]
        mi = b_material[i]
        base = c_row_ptr[i]
        cnt = 0
        # The row's old slots, in pair order: a merge finds the contacts among them.
        s = a_ptr[i]
        s1 = a_ptr[i + 1]
        for kk in range(base, c_row_ptr[i + 1]):
            k = np.uint64(kk)
            while s < s1 and a_k[s] < kk:
                s += 1
            touching = s < s1 and a_k[s] == kk and a_cflag[s] != 0
            keep = keep_all or touching or (has_bonds and c_bstate[k] == BONDED)
            if not keep:
                j = np.uint32(c_pj[k])
                reach = ri + b_radius[j] + props[mi, b_material[j], P_RGAP]
                if reach >= 0.0:
                    dx = b_pos[j, 0] - xi
                    dy = b_pos[j, 1] - yi
                    dz = b_pos[j, 2] - zi
                    near = reach + active_skin
                    keep = (hot_i or a_hot[j] != 0
                            or dx * dx + dy * dy + dz * dz <= near * near)
            # 2: kept with its history (in contact), 1: kept without, 0: left out.
            a_keep[k] = 2 if touching else (1 if keep else 0)
            cnt += 1 if keep else 0
        a_count[i] = cnt


@njit(cache=True)
def _slot_starts(A, n):
    """The new slots' row starts; the old ones are kept in ``A.col_ptr`` (rebuilt
    by :func:`end2_index` at the end of the filter) for :func:`_fill_slots`."""
    a_ptr = A.ptr
    old = A.col_ptr
    for i in range(n + 1):
        old[i] = a_ptr[i]
    a_ptr[0] = 0
    for i in range(n):
        a_ptr[i + 1] = a_ptr[i] + A.count[i]


@njit(cache=True)
def _fill_slots(C, A, r0, r1):
    """Rows ``r0:r1``'s kept candidates into their new slots, and where each new
    slot's history is: ``A.col_idx[s]``, the old slot of a pair in contact, else -1
    (the slot starts without history, and its load is zeroed; a contact's load is
    written by the pair pass: the law's result, or zero as the contact opens).
    A row's contacts are its old slots with a nonzero ``cflag``, in pair order, so
    the k-th contact kept is the row's k-th such old slot (the candidate table is
    the one the old slots index)."""
    c_row_ptr = C.row_ptr
    a_keep = A.keep
    a_ptr = A.ptr
    a_old_ptr = A.col_ptr
    a_k = A.k
    a_load = A.load
    a_cflag = A.cflag
    src = A.col_idx
    for i in range(r0, r1):
        s = a_ptr[i]
        so = a_old_ptr[i]
        for kk in range(c_row_ptr[i], c_row_ptr[i + 1]):
            kept = a_keep[np.uint64(kk)]
            if kept != 0:
                a_k[s] = kk
                if kept == 2:
                    while a_cflag[so] == 0:
                        so += 1
                    src[s] = so
                    so += 1
                else:
                    src[s] = -1
                    for d in range(8):
                        a_load[s, d] = 0.0
                s += 1


@njit(cache=True)
def move_history(A):
    """Move the contact history to the new slots, in place: slot ``s`` takes old
    slot ``A.col_idx[s]``'s (none where it is -1). Valid because both lists are
    sorted by (i, j): slots that move down are copied in ascending order, then
    slots that move up in descending order, so neither pass overwrites a slot that
    the other still has to read; a new slot is cleared in the descending pass, once
    nothing left to copy can read it."""
    m = A.ptr[A.ptr.shape[0] - 1]
    src = A.col_idx
    fs, fn, nold, cflag = A.fs, A.fn, A.nold, A.cflag
    for t in range(2 * m):
        # t < m: ascending, the slots that move down; then descending, the rest.
        down = t < m
        s = t if down else 2 * m - 1 - t
        a = src[s]
        if (a > s) if down else (0 <= a < s):
            for d in range(3):
                fs[s, d] = fs[a, d]
                nold[s, d] = nold[a, d]
            fn[s] = fn[a]
            cflag[s] = cflag[a]
        elif not down and a < 0:
            for d in range(3):
                fs[s, d] = 0.0
                nold[s, d] = 0.0
            fn[s] = 0.0
            cflag[s] = 0


@njit(cache=True)
def end2_index(c_pj, A):
    """``A.col_ptr`` / ``A.col_idx``: every ball's slots as end2 (``c_pj``: the pairs'
    end2), in ascending order (a counting sort; ``A.count`` is its scratch)."""
    n = A.ptr.shape[0] - 1
    na = A.ptr[n]
    a_k = A.k
    a_col_ptr = A.col_ptr
    a_col_idx = A.col_idx
    fill = A.count
    for j in range(n + 1):
        a_col_ptr[j] = 0
    for s in range(na):
        a_col_ptr[c_pj[np.uint64(a_k[s])] + 1] += 1
    for j in range(n):
        a_col_ptr[j + 1] += a_col_ptr[j]
        fill[j] = 0
    for s in range(na):
        j = c_pj[np.uint64(a_k[s])]
        a_col_idx[a_col_ptr[j] + fill[j]] = s
        fill[j] += 1


# The pair pass's block of contacts, flat: quantity q of contact s is at q + s (the
# quantities are multiples of PAIR_BLOCK), so the law's sweep reads and writes
# contiguous values, and its loads and stores are at fixed distances apart (which
# lets LLVM prove that they do not overlap, and vectorize). Inputs: the pair's
# properties, its state, and the two balls' relative position, radii and motion ...
(_KN, _KS, _MU, _BETA_N, _BETA_S, _DP_MODE, _RGAP, _LIN_MODE, _WAS_ACTIVE, _HAS_NORMAL, _FSX,
 _FSY, _FSZ, _FN0, _NOX, _NOY, _NOZ, _DX, _DY, _DZ, _R1, _R2, _V1X, _V1Y, _V1Z, _W1X, _W1Y,
 _W1Z, _V2X, _V2Y, _V2Z, _W2X, _W2Y, _W2Z, _IMS, _BONDED) = range(0, 36 * PAIR_BLOCK, PAIR_BLOCK)
_LAW_IN = 36 * PAIR_BLOCK
# ... and the results: the law's, and the geometry the stores and the bonds need.
(_SLIP, _OFSX, _OFSY, _OFSZ, _OFN, _ESLIP, _EDASH, _OTX, _OTY, _OTZ, _ONX, _ONY, _ONZ, _OGAP,
 _OAI, _OAJ, _ODDX, _ODDY, _ODDZ, _OTWIST) = range(0, 20 * PAIR_BLOCK, PAIR_BLOCK)
_LAW_OUT = 20 * PAIR_BLOCK


@njit(cache=True, fastmath=FAST, error_model="numpy")
def _law_sweep(S, O, nb, dt):
    """Geometry, relative motion and :func:`law_core` for the ``nb`` contacts of a
    block (``S`` in, ``O`` out). Branch-free, so it compiles to vector instructions:
    four contacts' square roots and divisions at once, where a scalar loop waits for
    each in turn."""
    for s in range(nb):
        dx = S[_DX + s]
        dy = S[_DY + s]
        dz = S[_DZ + s]
        ri = S[_R1 + s]
        rj = S[_R2 + s]
        wi0 = S[_W1X + s]
        wi1 = S[_W1Y + s]
        wi2 = S[_W1Z + s]
        wj0 = S[_W2X + s]
        wj1 = S[_W2Y + s]
        wj2 = S[_W2Z + s]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        gap = dist - ri - rj
        inv = 1.0 / dist
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        ai = ri + 0.5 * gap
        aj = rj + 0.5 * gap
        # Contact-point velocities: u = v + w x r, r = +ai n (end1), -aj n (end2).
        u1x = S[_V1X + s] + ai * (wi1 * nz - wi2 * ny)
        u1y = S[_V1Y + s] + ai * (wi2 * nx - wi0 * nz)
        u1z = S[_V1Z + s] + ai * (wi0 * ny - wi1 * nx)
        u2x = S[_V2X + s] - aj * (wj1 * nz - wj2 * ny)
        u2y = S[_V2Y + s] - aj * (wj2 * nx - wj0 * nz)
        u2z = S[_V2Z + s] - aj * (wj0 * ny - wj1 * nx)
        _block_geometry(O, s, gap, nx, ny, nz, ai, (u2x - u1x) * dt, (u2y - u1y) * dt,
                        (u2z - u1z) * dt,
                        0.5 * ((wi0 + wj0) * nx + (wi1 + wj1) * ny + (wi2 + wj2) * nz) * dt)
        O[_OAJ + s] = aj
    _block_law(S, O, nb, dt)


@njit(cache=True, inline="always")
def _block_geometry(O, s, gap, nx, ny, nz, arm, ddx, ddy, ddz, twist):
    """A contact's geometry and relative motion into column ``s`` of a block's
    results, where :func:`_block_law` reads them (``arm``: end1's)."""
    O[_OGAP + s] = gap
    O[_ONX + s] = nx
    O[_ONY + s] = ny
    O[_ONZ + s] = nz
    O[_OAI + s] = arm
    O[_ODDX + s] = ddx
    O[_ODDY + s] = ddy
    O[_ODDZ + s] = ddz
    O[_OTWIST + s] = twist


@njit(cache=True, fastmath=FAST, error_model="numpy")
def _block_law(S, O, nb, dt):
    """:func:`law_core` for the ``nb`` contacts of a block: properties and stored
    state from ``S``, the geometry (gap, normal, displacement increment, twist) from
    ``O``, the results into ``O``; in vector instructions (:func:`_law_sweep`). The
    pair pass's geometry and the walls' are computed apart (:func:`_law_sweep`,
    :func:`_advance_chunk`), and both come here: one law, compiled once."""
    for s in range(nb):
        slip, fx, fy, fz, fn, e_slip, e_dash, tx, ty, tz = law_core(
            S[_KN + s], S[_KS + s], S[_MU + s], S[_BETA_N + s], S[_BETA_S + s],
            S[_DP_MODE + s], S[_RGAP + s], S[_LIN_MODE + s], S[_WAS_ACTIVE + s] != 0.0,
            S[_HAS_NORMAL + s] != 0.0, S[_FSX + s], S[_FSY + s], S[_FSZ + s], S[_FN0 + s],
            S[_NOX + s], S[_NOY + s], S[_NOZ + s], O[_OGAP + s], O[_ONX + s], O[_ONY + s],
            O[_ONZ + s], O[_ODDX + s], O[_ODDY + s], O[_ODDZ + s], O[_OTWIST + s],
            S[_IMS + s], dt, S[_BONDED + s] != 0.0)
        O[_SLIP + s] = 1.0 if slip else 0.0
        O[_OFSX + s] = fx
        O[_OFSY + s] = fy
        O[_OFSZ + s] = fz
        O[_OFN + s] = fn
        O[_ESLIP + s] = e_slip
        O[_EDASH + s] = e_dash
        O[_OTX + s] = tx
        O[_OTY + s] = ty
        O[_OTZ + s] = tz


# The wall contacts' block (:func:`_advance_chunk`) is the pair pass's, with the
# walls' geometry written straight into the law's geometry columns; the contact
# point and the wall's velocity there, which the stores need, go where the pair pass
# keeps the two balls' data.
_WCX, _WCY, _WCZ, _WU2X, _WU2Y, _WU2Z = range(_DX, _DX + 6 * PAIR_BLOCK, PAIR_BLOCK)


@njit(cache=True, inline="always")
def _block_props(S, s, props, mi, mj):
    """:func:`~agridem.engine.contact.law_props` of pair type ``(mi, mj)`` into column
    ``s`` of a block."""
    kn, ks, mu, beta_n, beta_s, mode, rgap, lin_mode = law_props(props, mi, mj)
    S[_KN + s] = kn
    S[_KS + s] = ks
    S[_MU + s] = mu
    S[_BETA_N + s] = beta_n
    S[_BETA_S + s] = beta_s
    S[_DP_MODE + s] = mode
    S[_RGAP + s] = rgap
    S[_LIN_MODE + s] = lin_mode


@njit(cache=True, inline="always")
def _block_state(S, s, flag, fsx, fsy, fsz, fn, nox, noy, noz):
    """A contact's stored state (flags, shear force, linear normal force, the last
    step's normal) into column ``s`` of a block."""
    S[_WAS_ACTIVE + s] = 1.0 if (flag & F_ACTIVE) != 0 else 0.0
    S[_HAS_NORMAL + s] = 1.0 if (flag & F_NORMAL) != 0 else 0.0
    S[_FSX + s] = fsx
    S[_FSY + s] = fsy
    S[_FSZ + s] = fsz
    S[_FN0 + s] = fn
    S[_NOX + s] = nox
    S[_NOY + s] = noy
    S[_NOZ + s] = noz


@njit(cache=True)
def pair_scratch():
    """The pair pass's block (:func:`_pair_rows`): law inputs, law outputs, and each
    column's pair index, slot and row."""
    return (np.empty(_LAW_IN), np.empty(_LAW_OUT), np.empty(PAIR_BLOCK, np.uint64),
            np.empty(PAIR_BLOCK, np.uint32), np.empty(PAIR_BLOCK, np.int64))


@njit(cache=True, fastmath=FAST, error_model="numpy")
def _pair_rows(B, C, A, F, props, gravity, dt, r0, r1, one_material, S, O, SK, SQ, SI):
    """The pair pass over rows ``r0:r1``, in blocks of up to ``PAIR_BLOCK`` contacts:
    a scalar sweep over the active candidates that lists the contacts (their state,
    properties and the two balls' data into the block), the geometry and the law over
    the block in vector instructions (:func:`_law_sweep`), and a scalar sweep that
    stores the results and sums end1's share. The blocks keep the row order, so
    every sum is taken in the order of an unblocked loop. Division by zero gives
    inf/nan here (numpy's error model): the checks of Python's model before every
    division cost more than the division, and non-finite positions stop the run.
    """
    # Local names for the arrays: numba then keeps their metadata in registers
    # instead of re-reading it through the tuple after every store; the (n, 3)
    # arrays as flat views (module docstring).
    b_pos = F.pos
    b_vel = F.vel
    b_spin = F.spin
    b_radius = B.radius
    b_inv_mass = B.inv_mass
    b_material = B.material
    b_mass = B.mass
    b_force = F.force
    b_torque = F.torque
    c_pj = C.pj
    b_e_slip = B.e_slip
    b_e_dash = B.e_dash
    c_bstate = C.bstate
    c_fbn = C.fbn
    c_fbs = C.fbs
    c_mbt = C.mbt
    c_mbb = C.mbb
    c_e_bond_break = C.e_bond_break
    a_ptr = A.ptr
    a_k = A.k
    a_load = F.load
    a_fs = F.fs
    a_fn = A.fn
    a_nold = F.nold
    a_cflag = A.cflag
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
            _block_props(S, s, props, mo, mo)
            S[_IMS + s] = 1.0
    if not has_bonds:
        for s in range(PAIR_BLOCK):
            S[_BONDED + s] = 0.0
    # The slip and dashpot energies of row ``e_i``'s contacts, summed in the row's order
    # and added to the ball's when the next row's contacts start (contacts come in row
    # order): no per-ball scratch (B1, 160,000 balls: 2.6 MB).
    e_i = np.uint32(r0)
    e_slip_row = 0.0
    e_dash_row = 0.0
    ii = r0
    q = 0
    q1 = 0
    xi = yi = zi = ri = imi = vi0 = vi1 = vi2 = wi0 = wi1 = wi2 = 0.0
    mi = np.uint32(0)
    in_row = False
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
                _set3(b_force, i, mass_i * g0, mass_i * g1, mass_i * g2)
                _set3(b_torque, i, 0.0, 0.0, 0.0)
                q = a_ptr[i]
                q1 = a_ptr[i + 1]
                if q == q1:
                    # Most rows of a loose or falling bed: nothing to list.
                    ii += 1
                    continue
                xi, yi, zi = _get3(b_pos, i)
                ri = b_radius[i]
                mi = np.uint32(b_material[i])
                imi = b_inv_mass[i]
                vi0, vi1, vi2 = _get3(b_vel, i)
                wi0, wi1, wi2 = _get3(b_spin, i)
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
                _block_props(S, c, props, mi, mj)
            d2 = dx * dx + dy * dy + dz * dz
            bonded = has_bonds and c_bstate[k] == BONDED
            flag = a_cflag[slot]
            touch = (((reach >= 0.0) & (d2 <= reach * reach)) | bonded) & (d2 != 0.0)
            _block_state(S, c, flag, a_fs[3 * slot], a_fs[3 * slot + 1], a_fs[3 * slot + 2],
                         a_fn[slot], a_nold[3 * slot], a_nold[3 * slot + 1],
                         a_nold[3 * slot + 2])
            S[_DX + c] = dx
            S[_DY + c] = dy
            S[_DZ + c] = dz
            S[_R1 + c] = ri
            S[_R2 + c] = rj
            S[_V1X + c] = vi0
            S[_V1Y + c] = vi1
            S[_V1Z + c] = vi2
            S[_W1X + c] = wi0
            S[_W1Y + c] = wi1
            S[_W1Z + c] = wi2
            S[_V2X + c] = b_vel[3 * j]
            S[_V2Y + c] = b_vel[3 * j + 1]
            S[_V2Z + c] = b_vel[3 * j + 2]
            S[_W2X + c] = b_spin[3 * j]
            S[_W2Y + c] = b_spin[3 * j + 1]
            S[_W2Z + c] = b_spin[3 * j + 2]
            if masses:
                S[_IMS + c] = imi + b_inv_mass[j]
            if has_bonds:
                S[_BONDED + c] = 1.0 if bonded else 0.0
            SK[c] = k
            SQ[c] = slot
            SI[c] = ii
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
        # Sweep 2: geometry and the law, in vector instructions.
        _law_sweep(S, O, nb, dt)
        # Sweep 3: the stores, the bonds, end1's share.
        for s in range(nb):
            k = np.uint64(SK[s])
            sq = SQ[s]
            i = np.uint32(SI[s])
            flag = a_cflag[sq]
            if O[_OGAP + s] <= S[_RGAP + s]:
                flag = law_flag(flag, O[_SLIP + s] != 0.0)
                sx = O[_OFSX + s]
                sy = O[_OFSY + s]
                sz = O[_OFSZ + s]
                fn = O[_OFN + s]
                e_slip = O[_ESLIP + s]
                e_dash = O[_EDASH + s]
                fx = O[_OTX + s]
                fy = O[_OTY + s]
                fz = O[_OTZ + s]
            else:
                # Within reach of the distance test, beyond the reference gap by
                # round-off (or a bond stretched beyond it).
                flag, sx, sy, sz, fn, e_slip, e_dash, fx, fy, fz = law_open(
                    flag, a_fs[3 * sq], a_fs[3 * sq + 1], a_fs[3 * sq + 2], a_fn[sq])
            nx = O[_ONX + s]
            ny = O[_ONY + s]
            nz = O[_ONZ + s]
            ai = O[_OAI + s]
            # Without a branch (rows end at no predictable contact): a new row adds
            # the finished row's sums, the same row adds exact zeros.
            row_ends = 1.0 if i != e_i else 0.0
            b_e_slip[e_i] += e_slip_row * row_ends
            b_e_dash[e_i] += e_dash_row * row_ends
            e_i = i
            e_slip_row = e_slip_row * (1.0 - row_ends) + e_slip
            e_dash_row = e_dash_row * (1.0 - row_ends) + e_dash
            if S[_BONDED + s] != 0.0:
                mi = np.uint32(b_material[i])
                j = np.uint32(c_pj[k])
                mj = np.uint32(b_material[j])
                if props[mi, mj, P_MODEL] == MODEL_PBOND:
                    (state, fbn, bsx, bsy, bsz, mbt, bbx, bby, bbz, released,
                     bx, by, bz) = bond_law(
                        bond_props(props, mi, mj), c_fbn[k], c_fbs[k, 0], c_fbs[k, 1],
                        c_fbs[k, 2], c_mbt[k], c_mbb[k, 0], c_mbb[k, 1], c_mbb[k, 2],
                        (flag & F_NORMAL) != 0, S[_NOX + s], S[_NOY + s], S[_NOZ + s],
                        S[_R1 + s], S[_R2 + s], nx, ny, nz, O[_ODDX + s], O[_ODDY + s],
                        O[_ODDZ + s], (S[_W2X + s] - S[_W1X + s]) * dt,
                        (S[_W2Y + s] - S[_W1Y + s]) * dt, (S[_W2Z + s] - S[_W1Z + s]) * dt,
                        O[_OTWIST + s])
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
            _set3(a_fs, sq, sx, sy, sz)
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
            a_load[8 * sq + 7] = O[_OAJ + s]
            b_force[3 * i] -= fx
            b_force[3 * i + 1] -= fy
            b_force[3 * i + 2] -= fz
            b_torque[3 * i] -= ai * cx
            b_torque[3 * i + 1] -= ai * cy
            b_torque[3 * i + 2] -= ai * cz
            _set3(a_nold, sq, nx, ny, nz)
            a_cflag[sq] = flag | F_NORMAL
    if r1 > r0:
        b_e_slip[e_i] += e_slip_row
        b_e_dash[e_i] += e_dash_row


@njit(cache=True)
def _bond_moments(A, bstate, mbt, mbb, i, tx, ty, tz):
    """Add the bond moments of ball ``i``'s intact bonds to its torque (every
    intact bond is an active candidate).

    Mb is the moment on end2: end1 receives -Mb, end2 +Mb.
    """
    nold = A.nold
    for s in range(A.ptr[i], A.ptr[i + 1]):
        k = np.uint64(A.k[s])
        if bstate[k] == BONDED:
            tx -= mbt[k] * nold[s, 0] + mbb[k, 0]
            ty -= mbt[k] * nold[s, 1] + mbb[k, 1]
            tz -= mbt[k] * nold[s, 2] + mbb[k, 2]
    for q in range(A.col_ptr[i], A.col_ptr[i + 1]):
        s = A.col_idx[q]
        k = np.uint64(A.k[s])
        if bstate[k] == BONDED:
            tx += mbt[k] * nold[s, 0] + mbb[k, 0]
            ty += mbt[k] * nold[s, 1] + mbb[k, 1]
            tz += mbt[k] * nold[s, 2] + mbb[k, 2]
    return tx, ty, tz


@njit(cache=True, inline="always")
def _shares_vertices(a0, a1, a2, b0, b1, b2, feature_a):
    """Does facet b (vertex ids ``b0..b2``) contain the edge or vertex ``feature_a`` of
    facet a (vertex ids ``a0..a2``)?"""
    if feature_a >= 4:
        v = a0 if feature_a == 4 else (a1 if feature_a == 5 else a2)
        return b0 == v or b1 == v or b2 == v
    # Edges 1, 2, 3 = AB, BC, CA.
    va = a0 if feature_a == 1 else (a1 if feature_a == 2 else a2)
    vb = a1 if feature_a == 1 else (a2 if feature_a == 2 else a0)
    hit = 0
    for v in (b0, b1, b2):
        if v == va or v == vb:
            hit += 1
    return hit == 2


@njit(cache=True, inline="always")
def _same_point(ax, ay, az, bx, by, bz, radius):
    d = abs(ax - bx) + abs(ay - by) + abs(az - bz)
    return d <= 1e-12 * radius + 1e-15 * (abs(ax) + abs(ay) + abs(az))


@njit(cache=True)
def _resolve_facets(piece, feature, keep, cflag, q, fs, fn, nold, ptype, pwall, pvid, b0, b1,
                    radius):
    """One contact per closest point of a mesh wall (physics.md 1.1, A-4).

    Within one ball's wall candidates ``b0:b1`` (arrays of the wall-contact table;
    ``feature < 0`` marks a facet the ball is behind): an edge or vertex contact
    is dropped when a facet of the same wall that contains that edge/vertex has a
    different closest point (which is then nearer, so the edge/vertex is no local
    minimum of the distance to the surface); contacts of one wall with the same
    closest point are merged into one, keeping the one with history, else the
    lowest index. The decisions use the geometry only, so they do not depend on
    the order of the candidates. When a contact with history is dropped, its
    state moves to the nearest surviving contact of that wall without history
    (the law then rotates it into the new plane).
    Arrays, not the table tuples, are passed: a tuple costs a reference-count
    update of every member per call.
    """
    # Pass 1: feature contacts that are not local minima (keep 1 -> 2).
    for a in range(b0, b1):
        pa = piece[a]
        fa = feature[a]
        if keep[a] == 0 or ptype[pa] != TRIANGLE or fa <= 0:
            continue
        wa = pwall[pa]
        for b in range(b0, b1):
            pb = piece[b]
            if b == a or feature[b] < 0 or ptype[pb] != TRIANGLE or pwall[pb] != wa:
                continue
            if (_shares_vertices(pvid[pa, 0], pvid[pa, 1], pvid[pa, 2], pvid[pb, 0],
                                 pvid[pb, 1], pvid[pb, 2], fa)
                    and not _same_point(q[a, 0], q[a, 1], q[a, 2], q[b, 0], q[b, 1], q[b, 2],
                                        radius)):
                keep[a] = 2
                break
    # Pass 2: duplicates among the survivors (keep 1 -> 3); priority: history, then index.
    for a in range(b0, b1):
        pa = piece[a]
        if keep[a] != 1 or ptype[pa] != TRIANGLE:
            continue
        wa = pwall[pa]
        a_hist = (cflag[a] & F_ACTIVE) != 0
        for b in range(b0, b1):
            pb = piece[b]
            if (b == a or (keep[b] != 1 and keep[b] != 3) or ptype[pb] != TRIANGLE
                    or pwall[pb] != wa
                    or not _same_point(q[a, 0], q[a, 1], q[a, 2], q[b, 0], q[b, 1], q[b, 2],
                                       radius)):
                continue
            b_hist = (cflag[b] & F_ACTIVE) != 0
            if (b_hist and not a_hist) or (a_hist == b_hist and b < a):
                keep[a] = 3
                break
    # Pass 3: hand the history of dropped contacts on, then drop them.
    for a in range(b0, b1):
        if keep[a] < 2:
            continue
        if cflag[a] & F_ACTIVE:
            wa = pwall[piece[a]]
            best = -1
            dbest = 0.0
            for b in range(b0, b1):
                if (keep[b] != 1 or (cflag[b] & F_ACTIVE) != 0
                        or ptype[piece[b]] != TRIANGLE or pwall[piece[b]] != wa):
                    continue
                d = ((q[a, 0] - q[b, 0]) ** 2 + (q[a, 1] - q[b, 1]) ** 2
                     + (q[a, 2] - q[b, 2]) ** 2)
                if best < 0 or d < dbest:
                    best = b
                    dbest = d
            if best >= 0:
                for d in range(3):
                    fs[best, d] = fs[a, d]
                    nold[best, d] = nold[a, d]
                fn[best] = fn[a]
                cflag[best] = cflag[a]
        keep[a] = 0


@njit(cache=True, inline="always")
def _damped_kick(f, v, alpha, inv_m, dt, fixed):
    """One degree of freedom: local damping (physics.md 3.1), then the leapfrog kick.

    The damping sign comes from the mid-step velocity estimate (A-11). Returns the
    acceleration, the new half-step velocity and the energy the damping took.
    A fixed degree of freedom keeps its velocity, and no damping acts on it.
    """
    if fixed:
        return 0.0, v, 0.0
    fdamp = 0.0
    if alpha > 0.0:
        # The sign of the velocity is unpredictable: sign arithmetic, not branches
        # (a mispredicted branch per degree of freedom costs more than the kick).
        vm = v + 0.5 * dt * f * inv_m
        sign = (1.0 if vm > 0.0 else 0.0) - (1.0 if vm < 0.0 else 0.0)
        fdamp = -alpha * abs(f) * sign
    acc = (f + fdamp) * inv_m
    vn = v + dt * acc
    return acc, vn, -fdamp * 0.5 * (v + vn) * dt


@njit(cache=True, parallel=True)
def advance_balls(B, C, A, F, WC, Wl, props, dt, chunk_max, parts, wsum):
    """Gather the end2 pair forces, compute wall contacts, damp, kick and drift every
    ball (gravity and the end1 pair forces are in ``B.force`` from :func:`pair_forces`).

    ``chunk_max[c, 0]`` receives the largest squared displacement since the
    last build in chunk ``c``, ``chunk_max[c, 1]`` a non-finite flag,
    ``chunk_max[c, 2]`` the largest squared displacement since the last
    :func:`filter_active`. Each thread takes one run of chunks, ``parts[p]:parts[p +
    1]`` (:func:`balance_parts`). ``wsum[c]``: chunk ``c``'s wall loads
    (:func:`_chunk_wall_sums`).
    """
    every = np.zeros(B.pos.shape[0], np.uint8)
    for p in prange(parts.shape[0] - 1):
        S, O, SK, SQ, SI = pair_scratch()
        for c in range(parts[p], parts[p + 1]):
            _advance_chunk(B, C, A, F, WC, Wl, props, dt, chunk_max, c, every, 0, True, wsum, S,
                           O, SQ, SI)


@njit(cache=True, parallel=True)
def cycle_balls(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, parts, one_material, late,
                late_chunks, accel, wsum):
    """:func:`pair_forces` and :func:`advance_balls` in one sweep, chunk by chunk.

    Every pair ``(i, j)`` has ``i < j`` and sits in row ``i``, so once the rows of
    balls ``0..j`` are done, ball ``j``'s loads are complete and no row still to
    come reads it: the sweep advances each chunk right after its rows. Each thread
    sweeps its run of chunks, ``parts[p]:parts[p + 1]``, so it works on its own
    balls in both works; a ball with an end2 pair in another thread's rows
    (``late``, :func:`mark_late`) is advanced after all the rows are done (phase 1),
    as that thread may still read it. Every ball sees the same operations in the
    same order as in the two passes, so the results are those of the two passes to
    the bit, whatever the thread count. Measured (physics.md 9.4): the same speed on
    one thread, 12-16 % less time per cycle on two.
    """
    nparts = parts.shape[0] - 1
    for p in prange(nparts):
        _sweep_chunks(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, parts[p],
                      parts[p + 1], one_material, late, accel, wsum)
    if nparts > 1:
        for p in prange(nparts):
            S, O, SK, SQ, SI = pair_scratch()
            for c in range(parts[p], parts[p + 1]):
                if late_chunks[c] != 0:
                    _advance_chunk(B, C, A, F, WC, Wl, props, dt, chunk_max, c, late, 1, accel,
                                   wsum, S, O, SQ, SI)


@njit(cache=True)
def cycle_balls_serial(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, one_material, late,
                       accel, wsum):
    """:func:`cycle_balls` on the calling thread (small models, see ``SERIAL_BELOW``)."""
    _sweep_chunks(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, 0, chunk_max.shape[0],
                  one_material, late, accel, wsum)


@njit(cache=True)
def _sweep_chunks(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, c0, c1, one_material,
                  late, accel, wsum):
    n = B.pos.shape[0]
    S, O, SK, SQ, SI = pair_scratch()
    for c in range(c0, c1):
        _pair_rows(B, C, A, F, props, gravity, dt, min(n, c * CHUNK), min(n, (c + 1) * CHUNK),
                   one_material, S, O, SK, SQ, SI)
        _advance_chunk(B, C, A, F, WC, Wl, props, dt, chunk_max, c, late, 0, accel, wsum, S, O,
                       SQ, SI)


@njit(cache=True)
def mark_late(C, A, parts, late, late_chunks):
    """``late[j] = 1`` for every ball ``j`` that is end2 of an active slot in a row of
    another run of chunks than its own (:func:`cycle_balls`), else 0; ``late_chunks[c]
    = 1`` for the chunks that hold such a ball (the others skip phase 1: a chunk with
    nothing to do cost it 1.4-2 us, most of a thread's phase 1 on B1's settled bed)."""
    n = late.shape[0]
    owner = np.empty(max(1, (n + CHUNK - 1) // CHUNK), np.int64)
    for p in range(parts.shape[0] - 1):
        for c in range(parts[p], parts[p + 1]):
            owner[c] = p
    late[:] = 0
    late_chunks[:] = 0
    for i in range(n):
        pi = owner[i // CHUNK]
        for s in range(A.ptr[i], A.ptr[i + 1]):
            j = C.pj[np.uint64(A.k[s])]
            if owner[j // CHUNK] != pi:
                late[j] = 1
                late_chunks[j // CHUNK] = 1


@njit(cache=True, fastmath=FAST, error_model="numpy")
def _advance_chunk(B, C, A, F, WC, Wl, props, dt, chunk_max, c, late, phase, accel, wsum, S, O,
                   SQ, SI):
    """:func:`advance_balls` for the balls ``i`` of chunk ``c`` with ``late[i] ==
    phase`` (:func:`cycle_balls`); phase 1 merges its maxima into ``chunk_max[c]``.

    ``accel``: store the accelerations. Nothing in the cycle reads them, only Python
    between cycle loops (the energy ledger's whole-step velocities, monitors), so
    :func:`run_cycles` stores them on its last cycle only: 48 bytes a ball written
    per cycle less, which counts where the balls do not fit the caches.

    The pass that completes the chunk (phase 0 when no ball of it is late, else
    phase 1) sums its wall loads into ``wsum[c]`` (:func:`_chunk_wall_sums`)."""
    # Local names for the arrays: numba then keeps their metadata in registers
    # instead of re-reading it through the tuple after every store; the (n, 3)
    # arrays as flat views (module docstring).
    b_pos = F.pos
    b_vel = F.vel
    b_spin = F.spin
    b_force = F.force
    b_torque = F.torque
    b_accel = F.accel
    b_ang_accel = F.ang_accel
    b_radius = B.radius
    b_inv_mass = B.inv_mass
    b_inv_inertia = B.inv_inertia
    b_material = B.material
    b_fixed = B.fixed
    b_damping = B.damping
    b_pos_build = F.pos_build
    b_e_damp = B.e_damp
    a_offset = F.offset
    a_hot = A.hot
    a_col_ptr = A.col_ptr
    a_col_idx = A.col_idx
    a_load = F.load
    c_bstate = C.bstate
    c_mbt = C.mbt
    c_mbb = C.mbb
    w_row_ptr = WC.row_ptr
    w_piece = WC.piece
    w_fs = F.w_fs
    w_fn = WC.fn
    w_nold = F.w_nold
    w_cflag = WC.cflag
    w_force = F.w_force
    w_arm = WC.arm
    w_point = F.w_point
    w_e_slip = WC.e_slip
    w_e_dash = WC.e_dash
    w_e_work = WC.e_work
    w_q = F.w_q
    w_gap = WC.gap
    w_nrm = F.w_nrm
    w_feature = WC.feature
    w_keep = WC.keep
    w_ptype = Wl.ptype
    w_geom = Wl.geom
    w_pflags = Wl.pflags
    w_pwall = Wl.pwall
    w_pvid = Wl.pvid
    wl_material = Wl.material
    wl_center = Wl.center
    wl_velocity = Wl.velocity
    wl_spin = Wl.spin
    n = B.pos.shape[0]
    has_moment = c_mbb.shape[0] == C.pj.shape[0] and C.pj.shape[0] > 0
    dmax = 0.0
    bad = 0.0
    amax = 0.0
    lo = c * CHUNK
    hi = min(n, (c + 1) * CHUNK)
    # Gravity and the pairs where a ball is end1 were summed by the pair pass; add the
    # pairs where it is end2 (+F, arm aj along -n), for the whole chunk first: the
    # records were written in row order and are read here out of it, mostly from
    # beyond the L2 cache, and in a loop this short the loads of many balls are in
    # flight at once (inside the long per-ball loop below they came one ball at a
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
        fx, fy, fz = _get3(b_force, i)
        tx, ty, tz = _get3(b_torque, i)
        for q in range(a_col_ptr[i], a_col_ptr[i + 1]):
            slot = np.uint32(a_col_idx[q])
            a = a_load[8 * slot + 7]
            fx += a_load[8 * slot]
            fy += a_load[8 * slot + 1]
            fz += a_load[8 * slot + 2]
            tx -= a * a_load[8 * slot + 3]
            ty -= a * a_load[8 * slot + 4]
            tz -= a * a_load[8 * slot + 5]
        if has_moment:
            tx, ty, tz = _bond_moments(A, c_bstate, c_mbt, c_mbb, i, tx, ty, tz)
        _set3(b_force, i, fx, fy, fz)
        _set3(b_torque, i, tx, ty, tz)
    # The wall contacts, in blocks as in the pair pass: a scalar sweep that resolves
    # each ball's contacts with its walls' shapes and lists those within the reference
    # gap, the law over the block in vector instructions (:func:`_block_law`; one
    # contact at a time, it was a chain of square roots and divisions), and a scalar
    # sweep of the stores and the ball's share, in row order. B1's settled bed, one
    # thread: its 1,640 wall candidates 0.11 -> 0.09 ms a step.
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
                x, y, z = _get3(b_pos, i)
                r = b_radius[i]
                kept_facets = 0
                mi = np.uint32(b_material[i])
                for q in range(wk, wk1):
                    k = np.uint32(q)
                    pc = np.uint32(w_piece[k])
                    qx, qy, qz, nx, ny, nz, gap, feat, ok = piece_contact(
                        w_ptype[pc], piece_row(w_geom, pc), w_pflags[pc], x, y, z, r)
                    _set3(w_q, k, qx, qy, qz)
                    _set3(w_nrm, k, nx, ny, nz)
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
                    _resolve_facets(w_piece, w_feature, w_keep, w_cflag, WC.q, WC.fs, w_fn,
                                    WC.nold, w_ptype, w_pwall, w_pvid, wk, wk1, r)
                im = b_inv_mass[i]
                v0, v1, v2 = _get3(b_vel, i)
                w0x, w0y, w0z = _get3(b_spin, i)
                continue
            k = np.uint32(wk)
            wk += 1
            if w_keep[k] == 0:
                if w_cflag[k] != 0:
                    w_cflag[k] = 0
                    w_fn[k] = 0.0
                    for d in range(3):
                        w_fs[3 * k + d] = 0.0
                _set3(w_force, k, 0.0, 0.0, 0.0)
                w_arm[k] = 0.0
                continue
            col = nb & (PAIR_BLOCK - 1)
            pc = np.uint32(w_piece[k])
            w = np.uint32(w_pwall[pc])
            _block_props(S, col, props, mi, np.uint32(wl_material[w]))
            nx, ny, nz = _get3(w_nrm, k)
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
            _block_state(S, col, flag, w_fs[3 * k], w_fs[3 * k + 1], w_fs[3 * k + 2], w_fn[k],
                         w_nold[3 * k], w_nold[3 * k + 1], w_nold[3 * k + 2])
            S[_IMS + col] = im
            S[_BONDED + col] = 0.0
            _block_geometry(O, col, gap, nx, ny, nz, a, (u2x - u1x) * dt, (u2y - u1y) * dt,
                            (u2z - u1z) * dt,
                            0.5 * ((w0x + s0) * nx + (w0y + s1) * ny + (w0z + s2) * nz) * dt)
            S[_WCX + col] = cx
            S[_WCY + col] = cy
            S[_WCZ + col] = cz
            S[_WU2X + col] = u2x
            S[_WU2Y + col] = u2y
            S[_WU2Z + col] = u2z
            SQ[col] = k
            SI[col] = i
            nb += 1
        if nb == 0:
            break
        _block_law(S, O, nb, dt)
        for s in range(nb):
            k = np.uint32(SQ[s])
            j = np.uint32(SI[s])
            _set3(w_fs, k, O[_OFSX + s], O[_OFSY + s], O[_OFSZ + s])
            w_fn[k] = O[_OFN + s]
            w_e_slip[k] += O[_ESLIP + s]
            e_dash = O[_EDASH + s]
            if e_dash != 0.0:
                w_e_dash[k] += e_dash
            nx = O[_ONX + s]
            ny = O[_ONY + s]
            nz = O[_ONZ + s]
            _set3(w_nold, k, nx, ny, nz)
            w_cflag[k] = law_flag(w_cflag[k], O[_SLIP + s] != 0.0) | F_NORMAL
            gx = O[_OTX + s]
            gy = O[_OTY + s]
            gz = O[_OTZ + s]
            a = O[_OAI + s]
            _set3(w_force, k, gx, gy, gz)
            w_arm[k] = a
            _set3(w_point, k, S[_WCX + s], S[_WCY + s], S[_WCZ + s])
            w_e_work[k] -= (gx * S[_WU2X + s] + gy * S[_WU2Y + s] + gz * S[_WU2Z + s]) * dt
            b_force[3 * j] -= gx
            b_force[3 * j + 1] -= gy
            b_force[3 * j + 2] -= gz
            b_torque[3 * j] -= a * (ny * gz - nz * gy)
            b_torque[3 * j + 1] -= a * (nz * gx - nx * gz)
            b_torque[3 * j + 2] -= a * (nx * gy - ny * gx)
        if nb < PAIR_BLOCK:
            break
    for ball in range(lo, hi):
        i = np.uint32(ball)
        if late[i] != phase:
            continue
        fx, fy, fz = _get3(b_force, i)
        tx, ty, tz = _get3(b_torque, i)
        # Local damping, kick, drift. Every load comes before every store: numba cannot
        # tell that the arrays do not overlap, so a store in between forces the later
        # loads to wait for it (this ordering made the pass 3x faster on B1).
        alpha = b_damping[i]
        im = b_inv_mass[i]
        ii = b_inv_inertia[i]
        fixed = b_fixed[i]
        vx, vy, vz = _get3(b_vel, i)
        sx, sy, sz = _get3(b_spin, i)
        px, py, pz = _get3(b_pos, i)
        bx, by, bz = _get3(b_pos_build, i)
        ox, oy, oz = _get3(a_offset, i)
        ax, vx, e0 = _damped_kick(fx, vx, alpha, im, dt, (fixed & 1) != 0)
        wx, sx, e3 = _damped_kick(tx, sx, alpha, ii, dt, (fixed & 8) != 0)
        ay, vy, e1 = _damped_kick(fy, vy, alpha, im, dt, (fixed & 2) != 0)
        wy, sy, e4 = _damped_kick(ty, sy, alpha, ii, dt, (fixed & 16) != 0)
        az, vz, e2 = _damped_kick(fz, vz, alpha, im, dt, (fixed & 4) != 0)
        wz, sz, e5 = _damped_kick(tz, sz, alpha, ii, dt, (fixed & 32) != 0)
        px += dt * vx
        py += dt * vy
        pz += dt * vz
        if accel:
            _set3(b_accel, i, ax, ay, az)
            _set3(b_ang_accel, i, wx, wy, wz)
        _set3(b_vel, i, vx, vy, vz)
        _set3(b_spin, i, sx, sy, sz)
        _set3(b_pos, i, px, py, pz)
        e_damp = ((e0 + e3) + (e1 + e4)) + (e2 + e5)
        if e_damp != 0.0:
            # Without local damping (B1's dashpots) the sum stays as it is: 16 bytes a
            # ball a step less to move, which counts where the balls outgrow the caches.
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
        _chunk_wall_sums(WC, Wl, B, props, c, wsum)


@njit(cache=True, inline="always")
def _rotate(qw, qx, qy, qz, vx, vy, vz):
    """Rotate a vector by the unit quaternion (qw, qx, qy, qz)."""
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (qy * vz - qz * vy)
    ty = 2.0 * (qz * vx - qx * vz)
    tz = 2.0 * (qx * vy - qy * vx)
    return (vx + qw * tx + (qy * tz - qz * ty),
            vy + qw * ty + (qz * tx - qx * tz),
            vz + qw * tz + (qx * ty - qy * tx))


@njit(cache=True, inline="always")
def quat_rotate(q, vx, vy, vz):
    """Rotate a vector by the unit quaternion ``q`` = (w, x, y, z)."""
    return _rotate(q[0], q[1], q[2], q[3], vx, vy, vz)


@njit(cache=True)
def update_wall_geometry(Wl, moving_only=False):
    """Place every piece at its wall's current pose (``moving_only``: pieces of walls
    with a velocity or spin; the others have not moved since the last call).

    Scalar indexing only: row views (``Wl.geom[p]``) cost reference counting per piece,
    and this runs every step of a test with moving walls.
    """
    geom = Wl.geom
    ref = Wl.geom_ref
    quat = Wl.quat
    center = Wl.center
    cref = Wl.center_ref
    pwall = Wl.pwall
    ptype = Wl.ptype
    vel = Wl.velocity
    spin = Wl.spin
    for p in range(ptype.shape[0]):
        w = pwall[p]
        if moving_only and (vel[w, 0] == 0.0 and vel[w, 1] == 0.0 and vel[w, 2] == 0.0
                            and spin[w, 0] == 0.0 and spin[w, 1] == 0.0 and spin[w, 2] == 0.0):
            continue
        qw = quat[w, 0]
        qx = quat[w, 1]
        qy = quat[w, 2]
        qz = quat[w, 3]
        t = ptype[p]
        npts = 3 if t == TRIANGLE else 1
        for a in range(npts):
            vx, vy, vz = _rotate(qw, qx, qy, qz, ref[p, 3 * a] - cref[w, 0],
                                 ref[p, 3 * a + 1] - cref[w, 1], ref[p, 3 * a + 2] - cref[w, 2])
            geom[p, 3 * a] = center[w, 0] + vx
            geom[p, 3 * a + 1] = center[w, 1] + vy
            geom[p, 3 * a + 2] = center[w, 2] + vz
        # Direction (plane/disk normal, cylinder axis, facet normal).
        o = 9 if t == TRIANGLE else 3
        vx, vy, vz = _rotate(qw, qx, qy, qz, ref[p, o], ref[p, o + 1], ref[p, o + 2])
        geom[p, o] = vx
        geom[p, o + 1] = vy
        geom[p, o + 2] = vz
        if t != TRIANGLE:
            for a in range(6, 12):
                geom[p, a] = ref[p, a]


@njit(cache=True, inline="always")
def _key_point(Wl, k):
    w = Wl.kp_wall[k]
    vx, vy, vz = _rotate(Wl.quat[w, 0], Wl.quat[w, 1], Wl.quat[w, 2], Wl.quat[w, 3],
                         Wl.kp_ref[k, 0] - Wl.center_ref[w, 0],
                         Wl.kp_ref[k, 1] - Wl.center_ref[w, 1],
                         Wl.kp_ref[k, 2] - Wl.center_ref[w, 2])
    return Wl.center[w, 0] + vx, Wl.center[w, 1] + vy, Wl.center[w, 2] + vz


@njit(cache=True)
def store_key_points(Wl):
    """Record every wall key point's current position (at a neighbour build)."""
    for k in range(Wl.kp_wall.shape[0]):
        x, y, z = _key_point(Wl, k)
        Wl.kp_build[k, 0] = x
        Wl.kp_build[k, 1] = y
        Wl.kp_build[k, 2] = z


@njit(cache=True)
def wall_key_displacement(Wl):
    """Largest displacement of any wall key point since the last build."""
    dmax2 = 0.0
    for k in range(Wl.kp_wall.shape[0]):
        x, y, z = _key_point(Wl, k)
        ex = x - Wl.kp_build[k, 0]
        ey = y - Wl.kp_build[k, 1]
        ez = z - Wl.kp_build[k, 2]
        d2 = ex * ex + ey * ey + ez * ez
        if d2 > dmax2:
            dmax2 = d2
    return math.sqrt(dmax2)


@njit(cache=True)
def wall_sums_buffer(nchunks, nwalls):
    """The chunks' wall loads (:func:`_chunk_wall_sums`), ``(nchunks, nwalls, 8)``."""
    return np.zeros((nchunks, max(1, nwalls), 8))


@njit(cache=True)
def _chunk_wall_sums(WC, Wl, B, props, c, wsum):
    """``wsum[c, w]``: force (0:3), torque about the wall's centre (3:6), contact count
    (6) and stiffness sum (7) of chunk ``c``'s active contacts on wall ``w``, in the
    contacts' order.

    Summed by the thread that has just written the chunk's contacts, where they are
    still in its cache, and only then added up over the chunks in their order
    (:func:`advance_walls`), so the sums do not depend on the thread count. A serial
    sum over all the contacts after the sweep read each of them from the other core's
    cache: 42 us a step on B1's settled bed (1,640 wall candidates), 4 % of a
    two-thread step."""
    n = B.pos.shape[0]
    w_row_ptr = WC.row_ptr
    w_keep = WC.keep
    w_cflag = WC.cflag
    w_piece = WC.piece
    w_ball = WC.ball
    w_force = WC.force
    w_point = WC.point
    p_wall = Wl.pwall
    wl_material = Wl.material
    wl_center = Wl.center
    b_material = B.material
    for w in range(wl_material.shape[0]):
        for d in range(8):
            wsum[c, w, d] = 0.0
    for k in range(w_row_ptr[c * CHUNK], w_row_ptr[min(n, (c + 1) * CHUNK)]):
        if w_keep[k] == 0 or (w_cflag[k] & F_ACTIVE) == 0:
            continue
        w = p_wall[w_piece[k]]
        gx = w_force[k, 0]
        gy = w_force[k, 1]
        gz = w_force[k, 2]
        rx = w_point[k, 0] - wl_center[w, 0]
        ry = w_point[k, 1] - wl_center[w, 1]
        rz = w_point[k, 2] - wl_center[w, 2]
        wsum[c, w, 0] += gx
        wsum[c, w, 1] += gy
        wsum[c, w, 2] += gz
        wsum[c, w, 3] += ry * gz - rz * gy
        wsum[c, w, 4] += rz * gx - rx * gz
        wsum[c, w, 5] += rx * gy - ry * gx
        wsum[c, w, 6] += 1.0
        wsum[c, w, 7] += props[b_material[w_ball[k]], wl_material[w], P_KN]


@njit(cache=True)
def sum_wall_loads(Wl, wsum):
    """Total force, torque about the centre, contact count and stiffness per wall: the
    chunks' sums (:func:`_chunk_wall_sums`; every cycle writes every chunk's) added in
    chunk order."""
    nw = Wl.material.shape[0]
    for w in range(nw):
        Wl.force[w, :] = 0.0
        Wl.torque[w, :] = 0.0
        Wl.n_contacts[w] = 0
        Wl.sum_kn[w] = 0.0
    for c in range(wsum.shape[0]):
        for w in range(nw):
            for d in range(3):
                Wl.force[w, d] += wsum[c, w, d]
                Wl.torque[w, d] += wsum[c, w, 3 + d]
            Wl.n_contacts[w] += np.int64(wsum[c, w, 6])
            Wl.sum_kn[w] += wsum[c, w, 7]


@njit(cache=True)
def advance_walls(Wl, dt, wsum):
    """Measure wall loads (``wsum``: the chunks' sums), update servos (physics.md 6),
    move walls."""
    sum_wall_loads(Wl, wsum)
    nw = Wl.material.shape[0]
    for w in range(nw):
        if Wl.servo_on[w]:
            nx = Wl.servo_dir[w, 0]
            ny = Wl.servo_dir[w, 1]
            nz = Wl.servo_dir[w, 2]
            area = Wl.servo_area[w]
            sigma = -(Wl.force[w, 0] * nx + Wl.force[w, 1] * ny + Wl.force[w, 2] * nz) / area
            vmax = Wl.servo_vmax[w]
            if Wl.n_contacts[w] > 0 and Wl.sum_kn[w] > 0.0:
                gain = Wl.servo_gain[w] * area / (Wl.sum_kn[w] * dt)
                u = gain * (sigma - Wl.servo_target[w])
                if u > vmax:
                    u = vmax
                elif u < -vmax:
                    u = -vmax
            else:
                u = -vmax
            # Replace the velocity component along the servo normal, keep the rest.
            vn = Wl.velocity[w, 0] * nx + Wl.velocity[w, 1] * ny + Wl.velocity[w, 2] * nz
            Wl.velocity[w, 0] += (-u - vn) * nx
            Wl.velocity[w, 1] += (-u - vn) * ny
            Wl.velocity[w, 2] += (-u - vn) * nz
    moved = False
    for w in range(nw):
        for d in range(3):
            Wl.center[w, d] += dt * Wl.velocity[w, d]
        sx = Wl.spin[w, 0] * dt
        sy = Wl.spin[w, 1] * dt
        sz = Wl.spin[w, 2] * dt
        ang = math.sqrt(sx * sx + sy * sy + sz * sz)
        if Wl.velocity[w, 0] != 0.0 or Wl.velocity[w, 1] != 0.0 or Wl.velocity[w, 2] != 0.0:
            moved = True
        if ang > 0.0:
            moved = True
            h = 0.5 * ang
            s = math.sin(h) / ang
            dw = math.cos(h)
            dx = sx * s
            dy = sy * s
            dz = sz * s
            q = Wl.quat[w]
            qw = dw * q[0] - dx * q[1] - dy * q[2] - dz * q[3]
            qx = dw * q[1] + dx * q[0] + dy * q[3] - dz * q[2]
            qy = dw * q[2] - dx * q[3] + dy * q[0] + dz * q[1]
            qz = dw * q[3] + dx * q[2] - dy * q[1] + dz * q[0]
            nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            q[0] = qw / nq
            q[1] = qx / nq
            q[2] = qy / nq
            q[3] = qz / nq
    if moved:
        update_wall_geometry(Wl, True)
        return wall_key_displacement(Wl)
    return 0.0


@njit(cache=True)
def balance_parts(B, C, A, WC, nchunks, parts):
    """Cut the chunks into runs of about equal work, one per thread (:func:`cycle_balls`).

    A thread of the static schedule takes one run, so the sweep ends when the busiest
    thread does: equal numbers of balls are not equal work (the bottom of a settled
    bed has more contacts than its top and all the floor contacts: on B1's settled
    bed the two halves of the pair pass took 1.02 and 0.79 ms). The pair pass costs
    about one unit per active candidate; the ball pass about one per ball, a third
    per end2 record and three per wall candidate (measured on that bed; a unit is
    about 20 ns in both). Results do not depend on the cut: every chunk does the
    same work whichever thread runs it.
    """
    n = B.pos.shape[0]
    work = np.zeros(nchunks)
    for i in range(n):
        work[i // CHUNK] += ((A.ptr[i + 1] - A.ptr[i]) + 1.1
                             + (A.col_ptr[i + 1] - A.col_ptr[i]) / 3.0
                             + 3.0 * (WC.row_ptr[i + 1] - WC.row_ptr[i]))
    _cut(work, parts)


@njit(cache=True)
def _cut(work, parts):
    """``parts[p]:parts[p + 1]``: contiguous runs of ``work`` with about equal sums."""
    nparts = parts.shape[0] - 1
    total = work.sum()
    parts[0] = 0
    p = 1
    acc = 0.0
    for c in range(work.shape[0]):
        # Cut after chunk c when that brings the run nearer its share than before.
        while p < nparts and acc + 0.5 * work[c] >= total * p / nparts:
            parts[p] = c
            p += 1
        acc += work[c]
    for q in range(p, nparts + 1):
        parts[q] = work.shape[0]


@njit(cache=True)
def run_cycles(B, C, A, WC, Wl, props, gravity, dt, skin, active_skin, nsteps, chunk_max,
               wall_disp, threads):
    """Run up to ``nsteps`` cycles; stop after a step that needs a neighbour rebuild.

    The active candidates (:func:`filter_active`) are listed on entry, so nothing
    done between calls can leave them stale, and again whenever some ball has
    moved ``0.45 active_skin`` since: a pair left out is then still more than
    ``0.1 active_skin`` out of reach, far more than the round-off of the test.
    ``active_skin = inf`` keeps every candidate. Even a loop of one step lists them:
    every listed pair holds a load record, and keeping all of them would cost as
    much to list (their loads are zeroed) and more in the pair pass.

    Returns ``(steps_done, status)``: status 0 = done, 1 = rebuild needed,
    2 = non-finite positions. ``wall_disp[0]`` carries the wall displacement
    since the last build between calls. ``threads``: numba's thread count, one run
    of chunks each (:func:`balance_parts`; passed in, because calling numba's
    ``get_num_threads`` here would keep this function out of the cache).
    The balls' accelerations are those of the last cycle when the loop runs all
    ``nsteps``; after an early return they are stale (``Simulation.run`` reads them
    only at the end of a segment of cycles, where the loop ran to its end).
    """
    nchunks = chunk_max.shape[0]
    # Thread dispatch costs more than the work for small models (and far more on
    # an oversubscribed machine); results are identical either way. (Running the
    # serial kernels whenever numba has one thread was measured: faster for a
    # falling 2,500-ball bed, 6 % slower on the settled 10,000-ball B1 bed.)
    serial = B.pos.shape[0] < SERIAL_BELOW
    skin2 = active_skin[0]
    refilter2 = (0.45 * skin2) ** 2
    since = 0
    nparts = max(1, threads)
    parts = np.empty(nparts + 1, np.int64)
    one_material = one_ball_material(B.material)
    parts[0] = 0
    parts[nparts] = nchunks
    late = np.zeros(B.pos.shape[0], np.uint8)
    late_chunks = np.zeros(nchunks, np.uint8)
    F = flat_views(B, A, WC)
    wsum = wall_sums_buffer(nchunks, Wl.material.shape[0])
    stale = True
    for s in range(nsteps):
        if stale:
            refilter2 = (0.45 * skin2) ** 2
            since = 0
            if serial:
                filter_active_serial(B, C, A, props, skin2)
            else:
                filter_active(B, C, A, props, skin2)
                if nparts > 1:
                    balance_parts(B, C, A, WC, nchunks, parts)
                    mark_late(C, A, parts, late, late_chunks)
        if serial:
            cycle_balls_serial(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, one_material,
                               late, s == nsteps - 1, wsum)
        else:
            cycle_balls(B, C, A, F, WC, Wl, props, gravity, dt, chunk_max, parts, one_material,
                        late, late_chunks, s == nsteps - 1, wsum)
        dw = advance_walls(Wl, dt, wsum)
        if dw > 0.0:
            wall_disp[0] = dw
        dmax2 = 0.0
        bad = 0.0
        amax2 = 0.0
        for c in range(nchunks):
            if chunk_max[c, 0] > dmax2:
                dmax2 = chunk_max[c, 0]
            if chunk_max[c, 1] > bad:
                bad = chunk_max[c, 1]
            if chunk_max[c, 2] > amax2:
                amax2 = chunk_max[c, 2]
        if bad > 0.0:
            return s + 1, 2
        dmax = math.sqrt(dmax2)
        if 2.0 * dmax > skin or dmax + wall_disp[0] > skin:
            return s + 1, 1
        since += 1
        stale = amax2 > refilter2
        # The active skin follows the motion: a list that lasts only a few steps grows
        # it, one that outlasts many shrinks it (fewer listed pairs). Results do not
        # depend on it; active_skin[1:3] bound it (equal: a fixed active skin).
        if stale and since < ACTIVE_GROW_BELOW:
            skin2 = min(skin2 * 1.25, active_skin[2])
        elif since >= ACTIVE_SHRINK_AFTER and skin2 > active_skin[1]:
            skin2 = max(skin2 * 0.8, active_skin[1])
            stale = True
        active_skin[0] = skin2
    return nsteps, 0


def chunk_buffer(n: int) -> np.ndarray:
    return np.zeros((max(1, (n + CHUNK - 1) // CHUNK), 3))
