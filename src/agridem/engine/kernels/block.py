"""The law block: ``PAIR_BLOCK`` contacts in flat scratch columns, and the geometry and
the contact law over them in vector instructions (physics.md 1, 4.1).

The pair pass (:mod:`.pair_pass`) and the wall pass (:mod:`.wall_pass`) list their
contacts into a block (properties, stored state, the two ends' data), run the law over
the whole block here, and store the results in a scalar sweep after. Column ``q`` of
contact ``s`` is at ``q + s`` in ``block_in`` (the law's inputs) or ``block_out`` (its
results and the geometry the stores need).

Rules (the measurements behind them: docs/performance.md):

- One contact's law is a chain of dependent square roots and divisions that the
  processor cannot overlap with the next contact's inside one long loop body; over a
  block held in flat columns, with every choice a select of two computed values
  (:func:`agridem.engine.contact.pick`), the law compiles to 4-wide vector
  instructions.
- Keep the block's loop in an njit function of its own (:func:`law_sweep`,
  :func:`block_law`, called, not inlined, by the sweeps): held in an inlined helper
  the loop stayed scalar. Check with ``inspect_asm`` on these two functions and count
  ``vsqrtpd`` / ``vdivpd`` (law_sweep 4 / 7, block_law 3 / 6; rolling_sweep 1 / 4); a
  change that drops them has made the law scalar again.
- Rolling resistance (physics.md 11) is a sweep of its own (:func:`rolling_sweep`) over
  columns of its own, run only when some pair has it: without it the two law loops are
  the same instructions as before (the counts above), and the passes' ``rolling``
  argument is None, which drops their rolling branches at compile time
  (:class:`~agridem.engine.kernels.flat.Rolling`): a branch on an array's length, even
  one always predicted, cost the model without rolling resistance 10-15 %.
- The block is small (32 contacts): 64 or 256 put the columns at 512 B or 2 KiB
  strides, where their loads and stores collide in the L1 cache.
- Columns at fixed distances apart let LLVM prove that the loads and stores do not
  overlap; a column index is ``nb & (PAIR_BLOCK - 1)`` (known range, no
  negative-index code).
- ``error_model="numpy"``: Python's model puts a check before every division, dearer
  than the division; a division by zero gives inf/nan, which the non-finite check at
  the end of the step reports.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from agridem.engine.contact import F_ACTIVE, F_NORMAL, law_core, law_props, rolling_core
from agridem.engine.kernels.flat import FAST

PAIR_BLOCK = 32  # contacts per block (module docstring)


# The block's columns, flat: quantity q of contact s is at q + s (the
# quantities are multiples of PAIR_BLOCK), so the law's sweep reads and writes
# contiguous values, and its loads and stores are at fixed distances apart (which
# lets LLVM prove that they do not overlap, and vectorize). Inputs: the pair's
# properties, its state, and the two balls' relative position, radii and motion ...
(_KN, _KS, _MU, _BETA_N, _BETA_S, _DP_MODE, _RGAP, _LIN_MODE, _WAS_ACTIVE, _HAS_NORMAL, _FSX,
 _FSY, _FSZ, _FN0, _NOX, _NOY, _NOZ, _DX, _DY, _DZ, _R1, _R2, _V1X, _V1Y, _V1Z, _W1X, _W1Y,
 _W1Z, _V2X, _V2Y, _V2Z, _W2X, _W2Y, _W2Z, _IMS, _BONDED) = range(0, 36 * PAIR_BLOCK, PAIR_BLOCK)
# Rolling resistance (written only when some pair has it, physics.md 11): mu_r, Rbar and
# the stored moment, which :func:`rolling_sweep` replaces by the new one, and its slip
# energy (kept here, so that the law's results are what they were); the spins are the
# _W1*/_W2* columns (a wall's: its spin).
_MUR, _RBAR, _MRX, _MRY, _MRZ, _EMUR = range(36 * PAIR_BLOCK, 42 * PAIR_BLOCK, PAIR_BLOCK)
_LAW_IN = 42 * PAIR_BLOCK
# ... and the results: the law's, and the geometry the stores and the bonds need.
(_SLIP, _OFSX, _OFSY, _OFSZ, _OFN, _ESLIP, _EDASH, _OTX, _OTY, _OTZ, _ONX, _ONY, _ONZ, _OGAP,
 _OAI, _OAJ, _ODDX, _ODDY, _ODDZ, _OTWIST) = range(0, 20 * PAIR_BLOCK, PAIR_BLOCK)
_LAW_OUT = 20 * PAIR_BLOCK


@njit(cache=True, fastmath=FAST, error_model="numpy")
def law_sweep(block_in, block_out, nb, dt):
    """Geometry, relative motion and :func:`law_core` for the ``nb`` contacts of a
    ball-ball block (``block_in`` in, ``block_out`` out). Branch-free, so it compiles to
    vector instructions: four contacts' square roots and divisions at once, where a
    scalar loop waits for each in turn."""
    for s in range(nb):
        dx = block_in[_DX + s]
        dy = block_in[_DY + s]
        dz = block_in[_DZ + s]
        ri = block_in[_R1 + s]
        rj = block_in[_R2 + s]
        wi0 = block_in[_W1X + s]
        wi1 = block_in[_W1Y + s]
        wi2 = block_in[_W1Z + s]
        wj0 = block_in[_W2X + s]
        wj1 = block_in[_W2Y + s]
        wj2 = block_in[_W2Z + s]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        gap = dist - ri - rj
        inv = 1.0 / dist
        nx = dx * inv
        ny = dy * inv
        nz = dz * inv
        ai = ri + 0.5 * gap
        aj = rj + 0.5 * gap
        # Contact-point velocities: u = v + w x r, r = +ai n (end1), -aj n (end2).
        u1x = block_in[_V1X + s] + ai * (wi1 * nz - wi2 * ny)
        u1y = block_in[_V1Y + s] + ai * (wi2 * nx - wi0 * nz)
        u1z = block_in[_V1Z + s] + ai * (wi0 * ny - wi1 * nx)
        u2x = block_in[_V2X + s] - aj * (wj1 * nz - wj2 * ny)
        u2y = block_in[_V2Y + s] - aj * (wj2 * nx - wj0 * nz)
        u2z = block_in[_V2Z + s] - aj * (wj0 * ny - wj1 * nx)
        block_geometry(block_out, s, gap, nx, ny, nz, ai, (u2x - u1x) * dt,
                       (u2y - u1y) * dt, (u2z - u1z) * dt,
                       0.5 * ((wi0 + wj0) * nx + (wi1 + wj1) * ny + (wi2 + wj2) * nz) * dt)
        block_out[_OAJ + s] = aj
    block_law(block_in, block_out, nb, dt)


@njit(cache=True, inline="always")
def block_geometry(block_out, s, gap, nx, ny, nz, arm, ddx, ddy, ddz, twist):
    """A contact's geometry and relative motion into column ``s`` of a block's
    results, where :func:`block_law` reads them (``arm``: end1's)."""
    block_out[_OGAP + s] = gap
    block_out[_ONX + s] = nx
    block_out[_ONY + s] = ny
    block_out[_ONZ + s] = nz
    block_out[_OAI + s] = arm
    block_out[_ODDX + s] = ddx
    block_out[_ODDY + s] = ddy
    block_out[_ODDZ + s] = ddz
    block_out[_OTWIST + s] = twist


@njit(cache=True, fastmath=FAST, error_model="numpy")
def block_law(block_in, block_out, nb, dt):
    """:func:`law_core` for the ``nb`` contacts of a block: properties and stored
    state from ``block_in``, the geometry (gap, normal, displacement increment, twist)
    from ``block_out``, the results into ``block_out``; in vector instructions (module
    docstring). The pair pass's geometry and the walls' are computed apart
    (:func:`law_sweep`, :func:`agridem.engine.kernels.integrate.advance_chunk`),
    and both come here: one law, compiled once."""
    for s in range(nb):
        slip, fx, fy, fz, fn, e_slip, e_dash, tx, ty, tz = law_core(
            block_in[_KN + s], block_in[_KS + s], block_in[_MU + s], block_in[_BETA_N + s],
            block_in[_BETA_S + s], block_in[_DP_MODE + s], block_in[_RGAP + s],
            block_in[_LIN_MODE + s], block_in[_WAS_ACTIVE + s] != 0.0,
            block_in[_HAS_NORMAL + s] != 0.0, block_in[_FSX + s], block_in[_FSY + s],
            block_in[_FSZ + s], block_in[_FN0 + s], block_in[_NOX + s], block_in[_NOY + s],
            block_in[_NOZ + s], block_out[_OGAP + s], block_out[_ONX + s],
            block_out[_ONY + s], block_out[_ONZ + s], block_out[_ODDX + s],
            block_out[_ODDY + s], block_out[_ODDZ + s], block_out[_OTWIST + s],
            block_in[_IMS + s], dt, block_in[_BONDED + s] != 0.0)
        block_out[_SLIP + s] = 1.0 if slip else 0.0
        block_out[_OFSX + s] = fx
        block_out[_OFSY + s] = fy
        block_out[_OFSZ + s] = fz
        block_out[_OFN + s] = fn
        block_out[_ESLIP + s] = e_slip
        block_out[_EDASH + s] = e_dash
        block_out[_OTX + s] = tx
        block_out[_OTY + s] = ty
        block_out[_OTZ + s] = tz


@njit(cache=True, fastmath=FAST, error_model="numpy")
def rolling_sweep(block_in, block_out, nb, dt):
    """The rolling moment (:func:`~agridem.engine.contact.rolling_core`) of the ``nb``
    contacts of a block, after :func:`block_law` (it reads this step's normal force
    and geometry from ``block_out``): the new moment replaces the stored one in
    ``block_in``, beside its slip energy; pairs and walls alike, in vector instructions.
    Called only when some pair has rolling resistance: without it the block never
    reaches here, and :func:`law_sweep` and :func:`block_law` are what they were."""
    for s in range(nb):
        mx, my, mz, e = rolling_core(
            block_in[_MUR + s], block_in[_KS + s], block_in[_RBAR + s],
            (block_in[_WAS_ACTIVE + s] != 0.0) & (block_in[_HAS_NORMAL + s] != 0.0),
            block_in[_MRX + s], block_in[_MRY + s], block_in[_MRZ + s], block_in[_NOX + s],
            block_in[_NOY + s], block_in[_NOZ + s], block_out[_ONX + s], block_out[_ONY + s],
            block_out[_ONZ + s], block_out[_OTWIST + s],
            (block_in[_W2X + s] - block_in[_W1X + s]) * dt,
            (block_in[_W2Y + s] - block_in[_W1Y + s]) * dt,
            (block_in[_W2Z + s] - block_in[_W1Z + s]) * dt, block_out[_OFN + s])
        block_in[_MRX + s] = mx
        block_in[_MRY + s] = my
        block_in[_MRZ + s] = mz
        block_in[_EMUR + s] = e


# The wall contacts' block (:mod:`.wall_pass`) is the pair pass's, with the
# walls' geometry written straight into the law's geometry columns; the contact
# point and the wall's velocity there, which the stores need, go where the pair pass
# keeps the two balls' data.
_WCX, _WCY, _WCZ, _WU2X, _WU2Y, _WU2Z = range(_DX, _DX + 6 * PAIR_BLOCK, PAIR_BLOCK)


@njit(cache=True, inline="always")
def block_props(block_in, s, props, mi, mj):
    """:func:`~agridem.engine.contact.law_props` of pair type ``(mi, mj)`` into column
    ``s`` of a block."""
    kn, ks, mu, beta_n, beta_s, mode, rgap, lin_mode = law_props(props, mi, mj)
    block_in[_KN + s] = kn
    block_in[_KS + s] = ks
    block_in[_MU + s] = mu
    block_in[_BETA_N + s] = beta_n
    block_in[_BETA_S + s] = beta_s
    block_in[_DP_MODE + s] = mode
    block_in[_RGAP + s] = rgap
    block_in[_LIN_MODE + s] = lin_mode


@njit(cache=True, inline="always")
def block_state(block_in, s, flag, fsx, fsy, fsz, fn, nox, noy, noz):
    """A contact's stored state (flags, shear force, linear normal force, the last
    step's normal) into column ``s`` of a block."""
    block_in[_WAS_ACTIVE + s] = 1.0 if (flag & F_ACTIVE) != 0 else 0.0
    block_in[_HAS_NORMAL + s] = 1.0 if (flag & F_NORMAL) != 0 else 0.0
    block_in[_FSX + s] = fsx
    block_in[_FSY + s] = fsy
    block_in[_FSZ + s] = fsz
    block_in[_FN0 + s] = fn
    block_in[_NOX + s] = nox
    block_in[_NOY + s] = noy
    block_in[_NOZ + s] = noz


@njit(cache=True)
def pair_scratch():
    """A block's scratch, one per thread: ``(block_in, block_out, block_pair, block_slot,
    block_ball)``, the law's inputs and results, and each column's pair index, slot (or
    wall contact) and ball (end1, or the wall contact's ball)."""
    return (np.empty(_LAW_IN), np.empty(_LAW_OUT), np.empty(PAIR_BLOCK, np.uint64),
            np.empty(PAIR_BLOCK, np.uint32), np.empty(PAIR_BLOCK, np.int64))
