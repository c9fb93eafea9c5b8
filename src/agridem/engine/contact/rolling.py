"""Rolling resistance (PFC ``rrlinear``, physics.md 11) beside the linear part.

A material pair with a rolling friction coefficient ``mu_r > 0`` (column
:data:`P_MU_R`, inherited as ``min(mu_r1, mu_r2)``, A-20) gives its contacts a pure
moment ``M`` on end2 (end1 takes ``-M``) that resists the relative bend rotation
``dthb = (w2 - w1) dt - ((w2 - w1) dt . n) n`` (A-22): ``M := rotate(M) - kr dthb``
with ``kr = ks Rbar^2`` (``Rbar = R1 R2/(R1 + R2)``, ``R_ball`` against a wall, A-18),
limited to ``mu_r Rbar Fn`` with slip to the limit (A-19). The stored ``M`` is a
global 3-vector in the contact plane, turned with the plane each step by the same
rotation as the shear force (A-23). :func:`rolling_core` is the law for one contact,
without a branch, so that the kernels run it over a law block in vector
instructions (:func:`agridem.engine.kernels.block.rolling_sweep`).

``mu_r = 0`` everywhere is the linear model to the bit and at its cost: the state
arrays (``Active.mr``, ``WallContacts.mr``) then have no rows (:func:`rolling_on`,
:func:`with_rolling_state`), and the cycle's kernels get None for their ``rolling``
argument (:class:`agridem.engine.kernels.flat.Rolling`), so numba compiles them without
the rolling code; the law's vector loops are untouched.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

if TYPE_CHECKING:  # pragma: no cover
    from agridem.engine.materials import Material

from agridem.engine.contact.linear import pick, rotate_into_plane
from agridem.engine.contact.model import ContactModel, MaterialField, Property, StateField

# Column of the material-pair table: the rolling friction coefficient (declared in
# ROLLING below; the columns before it are the linear part's, the model's and the bond's).
P_MU_R = 16

#: ``model_id`` of a declaration that is an option of the linear part: it writes no
#: model id into the table (contact.table), its properties apply to every pair.
OPTION = -1


@njit(cache=True, inline="always")
def rolling_core(mu_r, ks, rbar, carry, mx, my, mz, nox, noy, noz, nx, ny, nz, twist, dthx,
                 dthy, dthz, fn):
    """One step of a contact's rolling moment (physics.md 11.10), branch-free.

    In: ``mu_r``, the contact's ``ks`` and ``Rbar``; ``carry``: the stored moment
    ``m`` belongs to the last step's plane (normal ``no``) and is turned into the
    current one (normal ``n``, mean-spin ``twist``), as the shear force is; the
    relative rotation increment ``dth = (w2 - w1) dt``; this step's linear normal
    force ``fn``. Out: ``(mx, my, mz, e_slip)``, the moment on end2 and the energy
    dissipated by rolling slip this step (A-26). ``mu_r = 0`` or ``kr = 0`` gives
    exactly zero.
    """
    rx, ry, rz = rotate_into_plane(mx, my, mz, nox, noy, noz, nx, ny, nz, twist)
    ox = pick(carry, rx, mx)
    oy = pick(carry, ry, my)
    oz = pick(carry, rz, mz)
    dtn = dthx * nx + dthy * ny + dthz * nz
    bx = dthx - dtn * nx
    by = dthy - dtn * ny
    bz = dthz - dtn * nz
    kr = ks * rbar * rbar
    tx = ox - kr * bx
    ty = oy - kr * by
    tz = oz - kr * bz
    mmax = mu_r * rbar * fn
    mag2 = tx * tx + ty * ty + tz * tz
    slip = mag2 > mmax * mmax
    f = pick(slip, mmax / math.sqrt(max(mag2, 1e-300)), 1.0)
    tx *= f
    ty *= f
    tz *= f
    # Slip energy -min(0, M_avg . (dthb + (M - M_o)/kr)) (physics.md 11.8): the part of
    # the bend increment that the spring did not take, times the mean moment.
    ikr = pick(kr > 0.0, 1.0 / max(kr, 1e-300), 0.0)
    w = 0.5 * ((tx + ox) * (bx + (tx - ox) * ikr) + (ty + oy) * (by + (ty - oy) * ikr)
               + (tz + oz) * (bz + (tz - oz) * ikr))
    on = (mu_r > 0.0) & (kr > 0.0)
    e = pick(on & slip, max(-w, 0.0), 0.0)
    return pick(on, tx, 0.0), pick(on, ty, 0.0), pick(on, tz, 0.0), e


@njit(cache=True, inline="always")
def rolling_stiffness(props, a, b, r1, r2):
    """``kr = ks Rbar^2`` of a ball-ball contact of pair type ``(a, b)`` (0 without
    rolling resistance); ``r2 = inf`` gives a wall contact's ``ks R1^2``."""
    if props[a, b, P_MU_R] <= 0.0:
        return 0.0
    rbar = r1 if math.isinf(r2) else r1 * r2 / (r1 + r2)
    return props[a, b, 1] * rbar * rbar


def rolling_on(props: np.ndarray) -> bool:
    """Whether some material pair of the table has rolling resistance."""
    return bool(props.size) and float(props[:, :, P_MU_R].max()) > 0.0


def _state_rows(arr: np.ndarray, rows: int) -> np.ndarray:
    if arr.shape[0] == rows:
        return arr
    out = np.zeros((rows, 3))
    m = min(rows, arr.shape[0])
    out[:m] = arr[:m]
    return out


def with_rolling_state(container, on: bool):
    """``container`` (an :class:`~agridem.engine.arrays.Active` or
    :class:`~agridem.engine.arrays.WallContacts`) with its rolling moments ``mr``
    sized for the model: as many rows as ``fs`` when ``on``, none otherwise (a table
    switched off drops its moments: with ``mu_r = 0`` the next step would zero them)."""
    if container is None:
        return None
    rows = container.fs.shape[0] if on else 0
    if container.mr.shape[0] == rows:
        return container
    return container._replace(mr=_state_rows(container.mr, rows))


def _inherited(a: Material, b: Material, convention: str) -> dict[str, float]:
    """``min(mu_r1, mu_r2)`` (PFC's rule, [PFC-RR] eq. 11), in both conventions."""
    return {"rolling_friction": min(max(a.rolling_friction, 0.0), max(b.rolling_friction, 0.0))}


#: PFC's rolling resistance (``rrlinear``) as an option of the linear part.
ROLLING = ContactModel(
    name="rolling",
    pfc_name="rrlinear",
    model_id=OPTION,
    properties=(
        Property("rolling_friction", P_MU_R, "-", 0.0,
                 "min(max(mu_r1, 0), max(mu_r2, 0)); 0: the linear model"),
    ),
    state=(
        StateField("mr", (3,), np.float64, "N m",
                   "rolling moment on end2 (global, in the contact plane)"),
    ),
    state_owner="active",
    material_fields=(
        MaterialField("rolling_friction", "-", 0.0,
                      "rolling friction coefficient mu_r (0: no rolling resistance)"),
    ),
    pair_values=_inherited,
    law=rolling_core,
    description="rolling moment kr = ks Rbar^2, limit mu_r Rbar Fn (physics.md 11)",
)
