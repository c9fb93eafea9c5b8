"""What every pass of the cycle shares: the floating-point flags of the hot loops
(``FAST``), the chunk size of every reduction (``CHUNK``), and the flat views of the
``(n, 3)`` and ``(m, 8)`` arrays that the sweep indexes (:class:`Flat`, :func:`load3`,
:func:`store3`).

Rules (the measurements behind them: docs/performance.md):

- The hot loops index the ``(n, 3)`` and ``(m, 8)`` arrays through flat views (row
  ``i`` starts at ``3 * i``): a 2-D index multiplies by the row stride, a run-time
  value that, with some forty arrays live, sits on the stack and is reloaded for
  every access.
- Make the views once per cycle loop (:func:`flat_views`, called by ``run_cycles``)
  and hand them down: numba's reshape is a call and reference counts, too dear to
  repeat per chunk.
- Hand single arrays to small inlined helpers (:func:`load3`, :func:`store3`: numba
  prunes the reference counting of an array that is only indexed), never a row view
  such as ``a[i]`` or ``props[a, b]`` (atomic reference-count updates on every call),
  and never the tables to a helper of a hot kernel (see :mod:`.integrate`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

# Contraction to FMA and reciprocal arithmetic only: no "nnan"/"ninf", so the
# non-finite checks stay, and every pair and ball runs the same code whatever
# the thread count, so results stay bitwise reproducible.
FAST = {"contract", "arcp"}
CHUNK = 256  # balls per reduction chunk (fixed, so reductions do not depend on threads)


@njit(cache=True, inline="always")
def load3(a, i):
    """Row ``i`` of the flat view ``a`` of an ``(n, 3)`` array, as three scalars."""
    return a[3 * i], a[3 * i + 1], a[3 * i + 2]


@njit(cache=True, inline="always")
def store3(a, i, x, y, z):
    """Store ``(x, y, z)`` as row ``i`` of the flat view ``a`` of an ``(n, 3)`` array."""
    a[3 * i] = x
    a[3 * i + 1] = y
    a[3 * i + 2] = z


class Flat(NamedTuple):
    """Flat views (row ``i`` at ``3 * i`` or ``8 * i``) of the ``(n, 3)`` and ``(m, 8)``
    arrays that the sweep indexes: the balls', the active slots' and (``w_*``) the wall
    contacts'. Made once per cycle loop by :func:`flat_views` (module docstring)."""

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
def flat_views(balls, active, wall_contacts):
    """The :class:`Flat` views of the balls', the slots' and the wall contacts' arrays."""
    return Flat(balls.pos.reshape(-1), balls.vel.reshape(-1), balls.spin.reshape(-1),
                balls.force.reshape(-1), balls.torque.reshape(-1), balls.accel.reshape(-1),
                balls.ang_accel.reshape(-1), balls.pos_build.reshape(-1),
                active.offset.reshape(-1), active.load.reshape(-1), active.fs.reshape(-1),
                active.nold.reshape(-1), wall_contacts.fs.reshape(-1),
                wall_contacts.nold.reshape(-1), wall_contacts.force.reshape(-1),
                wall_contacts.point.reshape(-1), wall_contacts.q.reshape(-1),
                wall_contacts.nrm.reshape(-1))


class Rolling(NamedTuple):
    """What the sweep of a model with rolling resistance (physics.md 11) adds: the flat
    views of the rolling moments of the active slots (``mr``) and of the wall contacts
    (``w_mr``), and the balls' rolling slip energies. The kernels take it as an argument
    that is None in a model without rolling resistance: numba then drops every
    ``rolling is not None`` branch before compiling, so such a model runs the code it
    ran before rolling resistance existed, with no argument or field more to unpack."""

    mr: np.ndarray
    w_mr: np.ndarray
    e_roll: np.ndarray


def rolling_views(balls, active, wall_contacts) -> Rolling:
    """The :class:`Rolling` views of a model with rolling resistance (views: the sweep's
    stores land in ``active.mr``, ``wall_contacts.mr`` and ``balls.e_roll``)."""
    return Rolling(active.mr.reshape(-1), wall_contacts.mr.reshape(-1), balls.e_roll)
