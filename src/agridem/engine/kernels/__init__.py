"""The numba kernels of one DEM cycle (physics.md 4.1), one concept per module.

A cycle is, over flat arrays: the pair pass (every ball's row of active candidate
pairs ``i < j``, in blocks of ``PAIR_BLOCK`` contacts whose law runs in vector
instructions; end1's share summed into ball ``i``), the ball pass (every ball gathers
the pairs where it is end2, resolves its wall contacts, is damped, kicked and
drifted), and the walls' motion. :func:`run_cycles` runs the two passes as one sweep,
chunk by chunk, for many steps without returning to Python; the sweep reproduces the
two passes to the bit, whatever the thread count.

The rules for fast numba that the timings taught are stated where they apply (the
module docstrings below); the measurements are in docs/performance.md. In short:
scalar laws, no row views or tuples handed to calls (reference counts); flat views
and unsigned indices; every load of a ball before its stores; no branch on what the
data decide; the law over blocks, in njit functions of their own, checked with
``inspect_asm``; reductions per fixed chunk, in chunk order (bitwise whatever the
threads); ``fastmath`` limited to ``FAST`` and numpy's error model in the hot loops.

Package map (bottom to top; a module imports only those above it in this list):

- :mod:`.flat` - the floating-point flags of the hot loops (``FAST``), the chunk size
  of every reduction (``CHUNK``), the flat views of the ``(n, 3)`` and ``(m, 8)``
  arrays (:class:`Flat`) and their row helpers.
- :mod:`.block` - the law block: ``PAIR_BLOCK`` contacts in flat scratch columns, the
  geometry and the contact law over a block in vector instructions.
- :mod:`.active` - the second level of the Verlet list: the active-candidate filter,
  hot marks, slots, the history move and the index by end2.
- :mod:`.pair_pass` - the ball-ball work: every row of active candidates through the
  block, the load records, end1's share; the bond moments.
- :mod:`.wall_pass` - the ball-wall work: facet resolution, the per-chunk wall sums
  and their total per wall.
- :mod:`.integrate` - a chunk's advance: end2's gather, its wall contacts, local
  damping, kick and drift.
- :mod:`.wall_motion` - wall poses (quaternions), piece geometry, key points, servos.
- :mod:`.schedule` - the cycle loop (:func:`run_cycles`): the fused sweep over chunks,
  the runs of chunks per thread, the late balls.
"""
from agridem.engine.kernels.active import (
    end2_index,
    filter_active,
    filter_active_serial,
    move_history,
)
from agridem.engine.kernels.flat import CHUNK, FAST, Flat, Rolling, flat_views, rolling_views
from agridem.engine.kernels.block import PAIR_BLOCK, pair_scratch
from agridem.engine.kernels.integrate import advance_balls
from agridem.engine.kernels.pair_pass import one_ball_material, pair_forces
from agridem.engine.kernels.schedule import (
    SERIAL_BELOW,
    balance_parts,
    chunk_buffer,
    cycle_balls,
    cycle_balls_serial,
    mark_late,
    run_cycles,
)
from agridem.engine.kernels.wall_motion import (
    advance_walls,
    quat_rotate,
    store_key_points,
    update_wall_geometry,
    wall_key_displacement,
)
from agridem.engine.kernels.wall_pass import sum_wall_loads, wall_sums_buffer

__all__ = [
    "CHUNK", "FAST", "PAIR_BLOCK", "SERIAL_BELOW", "Flat", "advance_balls", "advance_walls",
    "balance_parts", "chunk_buffer", "cycle_balls", "cycle_balls_serial", "end2_index",
    "filter_active", "filter_active_serial", "flat_views", "rolling_views", "Rolling", "mark_late", "move_history",
    "one_ball_material", "pair_forces", "pair_scratch", "quat_rotate", "run_cycles",
    "store_key_points", "sum_wall_loads", "update_wall_geometry", "wall_key_displacement",
    "wall_sums_buffer",
]
