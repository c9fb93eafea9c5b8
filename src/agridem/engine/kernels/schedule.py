"""The cycle loop and its schedule (physics.md 4.1, 9.4).

:func:`run_cycles` strings the cycles together for many steps without returning to
Python: the active filter when due (:mod:`.active`), the fused sweep over chunks
(:func:`cycle_balls`: every chunk's pair rows, then its advance), the walls'
motion (:mod:`.wall_motion`), and the Verlet checks; it stops early when the
neighbour list must be rebuilt. The sweep reproduces to the bit the two passes
(pair pass, then ball pass), whatever the thread count: each thread sweeps one run of
chunks of about equal work (:func:`balance_parts`), and the balls another thread still
reads are advanced after all the rows (:func:`mark_late`).

Rules (the measurements behind them: docs/performance.md):

- Reductions are taken per chunk of ``CHUNK`` balls, in chunk order, never per
  thread: the results do not depend on the thread count or the cut.
- Cut the chunks between threads by their work, not by their number of balls.
- Below ``SERIAL_BELOW`` balls the cycle runs on one thread: the dispatch of the
  parallel loops costs more than the work.
- No call of numba's ``get_num_threads`` inside a cached kernel (it keeps the kernel
  out of the cache): the thread count is passed in.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from agridem.engine.kernels.active import filter_active, filter_active_serial
from agridem.engine.kernels.block import pair_scratch
from agridem.engine.kernels.flat import CHUNK, flat_views
from agridem.engine.kernels.integrate import advance_chunk
from agridem.engine.kernels.pair_pass import one_ball_material, pair_rows
from agridem.engine.kernels.wall_motion import advance_walls
from agridem.engine.kernels.wall_pass import wall_sums_buffer

SERIAL_BELOW = 500  # balls; smaller models run the cycle on one thread
# The active skin adapts (:func:`run_cycles`): it grows when the active list lasted
# fewer steps than this, and shrinks when it lasted this many.
ACTIVE_GROW_BELOW = 8
ACTIVE_SHRINK_AFTER = 32


@njit(cache=True, parallel=True)
def cycle_balls(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt, chunk_max,
                parts, one_material, late, late_chunks, accel, wall_sums, rolling):
    """:func:`~agridem.engine.kernels.pair_pass.pair_forces` and
    :func:`~agridem.engine.kernels.integrate.advance_balls` in one sweep, chunk by chunk.

    Every pair ``(i, j)`` has ``i < j`` and sits in row ``i``, so once the rows of
    balls ``0..j`` are done, ball ``j``'s loads are complete and no row still to
    come reads it: the sweep advances each chunk right after its rows. Each thread
    sweeps its run of chunks, ``parts[p]:parts[p + 1]``, so it works on its own
    balls in both works; a ball with an end2 pair in another thread's rows
    (``late``, :func:`mark_late`) is advanced after all the rows are done (phase 1),
    as that thread may still read it. Every ball sees the same operations in the
    same order as in the two passes, so the results are those of the two passes to
    the bit, whatever the thread count.
    """
    nparts = parts.shape[0] - 1
    for p in prange(nparts):
        _sweep_chunks(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt,
                      chunk_max, parts[p], parts[p + 1], one_material, late, accel, wall_sums,
                      rolling)
    if nparts > 1:
        for p in prange(nparts):
            block_in, block_out, block_pair, block_slot, block_ball = pair_scratch()
            for c in range(parts[p], parts[p + 1]):
                if late_chunks[c] != 0:
                    advance_chunk(balls, pairs, active, flat, wall_contacts, walls, props, dt,
                                  chunk_max, c, late, 1, accel, wall_sums, block_in,
                                  block_out, block_slot, block_ball, rolling)


@njit(cache=True)
def cycle_balls_serial(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt,
                       chunk_max, one_material, late, accel, wall_sums, rolling):
    """:func:`cycle_balls` on the calling thread (small models, see ``SERIAL_BELOW``)."""
    _sweep_chunks(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt,
                  chunk_max, 0, chunk_max.shape[0], one_material, late, accel, wall_sums, rolling)


@njit(cache=True)
def _sweep_chunks(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt,
                  chunk_max, c0, c1, one_material, late, accel, wall_sums, rolling):
    """Chunks ``c0:c1``, each one's pair rows then its phase-0 advance (one thread)."""
    n = balls.pos.shape[0]
    block_in, block_out, block_pair, block_slot, block_ball = pair_scratch()
    for c in range(c0, c1):
        pair_rows(balls, pairs, active, flat, props, gravity, dt, min(n, c * CHUNK),
                  min(n, (c + 1) * CHUNK), one_material, block_in, block_out, block_pair,
                  block_slot, block_ball, rolling)
        advance_chunk(balls, pairs, active, flat, wall_contacts, walls, props, dt, chunk_max,
                      c, late, 0, accel, wall_sums, block_in, block_out, block_slot,
                      block_ball, rolling)


@njit(cache=True)
def mark_late(pairs, active, parts, late, late_chunks):
    """``late[j] = 1`` for every ball ``j`` that is end2 of an active slot in a row of
    another run of chunks than its own (:func:`cycle_balls`), else 0; ``late_chunks[c]
    = 1`` for the chunks that hold such a ball (the others skip phase 1: even a chunk
    with nothing to do costs a call and its loop)."""
    n = late.shape[0]
    owner = np.empty(max(1, (n + CHUNK - 1) // CHUNK), np.int64)
    for p in range(parts.shape[0] - 1):
        for c in range(parts[p], parts[p + 1]):
            owner[c] = p
    late[:] = 0
    late_chunks[:] = 0
    for i in range(n):
        pi = owner[i // CHUNK]
        for s in range(active.ptr[i], active.ptr[i + 1]):
            j = pairs.pj[np.uint64(active.k[s])]
            if owner[j // CHUNK] != pi:
                late[j] = 1
                late_chunks[j // CHUNK] = 1


@njit(cache=True)
def balance_parts(balls, pairs, active, wall_contacts, nchunks, parts):
    """Cut the chunks into runs of about equal work, one per thread (:func:`cycle_balls`).

    A thread of the static schedule takes one run, so the sweep ends when the busiest
    thread does: equal numbers of balls are not equal work (the bottom of a settled
    bed has more contacts than its top, and all the floor contacts). The pair pass
    costs about one unit per active candidate; the ball pass about one per ball, a
    third per end2 record and three per wall candidate (the weights were measured on
    B1's settled bed, docs/performance.md). Results do not depend on the cut: every
    chunk does the same work whichever thread runs it.
    """
    n = balls.pos.shape[0]
    work = np.zeros(nchunks)
    for i in range(n):
        work[i // CHUNK] += ((active.ptr[i + 1] - active.ptr[i]) + 1.1
                             + (active.col_ptr[i + 1] - active.col_ptr[i]) / 3.0
                             + 3.0 * (wall_contacts.row_ptr[i + 1]
                                      - wall_contacts.row_ptr[i]))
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


@njit(cache=True, inline="always")
def _adapt_active_skin(skin2, since, stale, smallest, largest):
    """The next active skin and whether the list is stale: a list that lasted only a
    few steps grows the skin (up to ``largest``), one that outlasts many shrinks it
    (down to ``smallest``; fewer listed pairs). Results do not depend on it. Scalars
    only: an array handed to a helper costs reference counts on every step."""
    if stale and since < ACTIVE_GROW_BELOW:
        skin2 = min(skin2 * 1.25, largest)
    elif since >= ACTIVE_SHRINK_AFTER and skin2 > smallest:
        skin2 = max(skin2 * 0.8, smallest)
        stale = True
    return skin2, stale


@njit(cache=True)
def run_cycles(balls, pairs, active, wall_contacts, walls, props, gravity, dt, skin,
               active_skin, nsteps, chunk_max, wall_disp, threads, rolling):
    """Run up to ``nsteps`` cycles; stop after a step that needs a neighbour rebuild.

    The active candidates (:func:`~agridem.engine.kernels.active.filter_active`) are
    listed on entry, so nothing done between calls can leave them stale, and again
    whenever some ball has moved ``0.45 active_skin`` since: a pair left out is then
    still more than ``0.1 active_skin`` out of reach, far more than the round-off of
    the test. ``active_skin = inf`` keeps every candidate. Even a loop of one step
    lists them: every listed pair holds a load record, and keeping all of them would
    cost as much to list (their loads are zeroed) and more in the pair pass.

    Returns ``(steps_done, status)``: status 0 = done, 1 = rebuild needed,
    2 = non-finite positions. ``wall_disp[0]`` carries the wall displacement
    since the last build between calls. ``threads``: numba's thread count, one run
    of chunks each (:func:`balance_parts`; passed in, module docstring). ``rolling``:
    the :class:`~agridem.engine.kernels.flat.Rolling` views when some pair has rolling
    resistance, else None (a None argument lets numba compile the sweep without the
    rolling code).
    The balls' accelerations are those of the last cycle when the loop runs all
    ``nsteps``; after an early return they are stale (``Simulation.run`` reads them
    only at the end of a segment of cycles, where the loop ran to its end).
    """
    nchunks = chunk_max.shape[0]
    # Thread dispatch costs more than the work for small models (and far more on
    # an oversubscribed machine); results are identical either way.
    serial = balls.pos.shape[0] < SERIAL_BELOW
    skin2 = active_skin[0]
    refilter2 = (0.45 * skin2) ** 2
    since = 0
    nparts = max(1, threads)
    parts = np.empty(nparts + 1, np.int64)
    one_material = one_ball_material(balls.material)
    parts[0] = 0
    parts[nparts] = nchunks
    late = np.zeros(balls.pos.shape[0], np.uint8)
    late_chunks = np.zeros(nchunks, np.uint8)
    flat = flat_views(balls, active, wall_contacts)
    wall_sums = wall_sums_buffer(nchunks, walls.material.shape[0])
    stale = True
    for s in range(nsteps):
        if stale:
            refilter2 = (0.45 * skin2) ** 2
            since = 0
            if serial:
                filter_active_serial(balls, pairs, active, props, skin2)
            else:
                filter_active(balls, pairs, active, props, skin2)
                if nparts > 1:
                    balance_parts(balls, pairs, active, wall_contacts, nchunks, parts)
                    mark_late(pairs, active, parts, late, late_chunks)
        if serial:
            cycle_balls_serial(balls, pairs, active, flat, wall_contacts, walls, props, gravity,
                               dt, chunk_max, one_material, late, s == nsteps - 1, wall_sums,
                               rolling)
        else:
            cycle_balls(balls, pairs, active, flat, wall_contacts, walls, props, gravity, dt,
                        chunk_max, parts, one_material, late, late_chunks, s == nsteps - 1,
                        wall_sums, rolling)
        dw = advance_walls(walls, dt, wall_sums)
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
        # The active skin follows the motion; active_skin[1:3] bound it (equal: fixed).
        skin2, stale = _adapt_active_skin(skin2, since, amax2 > refilter2, active_skin[1],
                                          active_skin[2])
        active_skin[0] = skin2
    return nsteps, 0


def chunk_buffer(n: int) -> np.ndarray:
    """The per-chunk maxima that :func:`run_cycles` fills (``chunk_max``), ``(nchunks, 3)``
    for ``n`` balls."""
    return np.zeros((max(1, (n + CHUNK - 1) // CHUNK), 3))
