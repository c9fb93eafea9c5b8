"""Structure-of-arrays containers handed to the numba kernels.

Each container is a ``NamedTuple`` of numpy arrays: numba compiles one version
of a kernel per tuple type, the Python layer swaps arrays in and out (growth,
neighbour rebuild, restart) without copying, and a checkpoint is simply every
field of every container.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from agridem.engine.contact import ACTIVE_HISTORY, PBOND


class Balls(NamedTuple):
    """Per-particle state. Velocities and spins live at half steps (leapfrog)."""

    pos: np.ndarray  # (n, 3) m
    vel: np.ndarray  # (n, 3) m/s, v^{n-1/2} before a step's force stage
    spin: np.ndarray  # (n, 3) rad/s
    force: np.ndarray  # (n, 3) N, unbalanced force of the last step (damping excluded)
    torque: np.ndarray  # (n, 3) N m
    accel: np.ndarray  # (n, 3) m/s^2 of the last step, damping included
    ang_accel: np.ndarray  # (n, 3) rad/s^2
    radius: np.ndarray  # (n,) m
    mass: np.ndarray  # (n,) kg, gravitational (real) mass
    inv_mass: np.ndarray  # (n,) 1/kg, inverse inertial mass (density scaling acts here)
    inv_inertia: np.ndarray  # (n,) inverse inertial moment of inertia
    material: np.ndarray  # (n,) int32 material index
    fixed: np.ndarray  # (n,) uint8: bits 0-2 fix vx, vy, vz; bits 3-5 fix wx, wy, wz
    damping: np.ndarray  # (n,) local damping coefficient alpha
    pos_build: np.ndarray  # (n, 3) positions at the last neighbour build
    e_damp: np.ndarray  # (n,) J, energy dissipated by local damping
    # Energy dissipated by slip and by dashpots in the ball-ball contacts of which
    # the ball is end1, summed over its row: per ball rather than per pair, so the
    # pair table is 16 bytes a pair lighter and a contact's departure loses nothing.
    e_slip: np.ndarray  # (n,) J
    e_dash: np.ndarray  # (n,) J
    # Energy dissipated by rolling slip (physics.md 11.8) in the ball's contacts as end1
    # (ball-ball) and in its wall contacts; written only with rolling resistance.
    e_roll: np.ndarray  # (n,) J


class Pairs(NamedTuple):
    """Ball-ball candidate pairs (end1 = ``i`` < end2 = ``j``), CSR by ``i``.

    The linear contacts' history and their loads of the last step are kept with
    the active candidates (:class:`Active`), the only pairs that can carry any:
    a candidate holds only its end2 (and its bond, when bonds are in use). The
    bond fields may be the leading rows of larger buffers: a neighbour build
    rewrites them in place and grows into the room
    (:func:`agridem.engine.neighbor.build_pairs`).
    """

    row_ptr: np.ndarray  # (n+1,) int64
    pj: np.ndarray  # (m,) int32
    # Parallel-bond state; length m when bonds are in use, else 0.
    bstate: np.ndarray  # (mb,) int8: 0 none, 1 broken tension, 2 broken shear, 3 bonded
    fbn: np.ndarray  # (mb,) bond normal force, tension positive
    fbs: np.ndarray  # (mb, 3) bond shear force on end2
    mbt: np.ndarray  # (mb,) bond twisting moment on end2
    mbb: np.ndarray  # (mb, 3) bond bending moment on end2
    e_bond_break: np.ndarray  # (mb,) strain energy released at breakage, J

    @property
    def pi(self) -> np.ndarray:
        """End1 of every pair, (m,) int32, from ``row_ptr`` (not stored: the kernels walk
        the rows, and B1's settled 160,000-ball bed holds 754,000 candidates)."""
        return row_owners(self.row_ptr)


def row_owners(row_ptr: np.ndarray) -> np.ndarray:
    """The row of every entry of a CSR table (``row_ptr``: n + 1 offsets), int32."""
    n = max(row_ptr.shape[0] - 1, 0)
    return np.repeat(np.arange(n, dtype=np.int32), np.diff(row_ptr))


class Active(NamedTuple):
    """The second level of the Verlet list: in every row of :class:`Pairs`, the
    candidates that can touch before some ball has moved half the active skin
    (:func:`agridem.engine.kernels.filter_active`), listed compactly as *slots*,
    with the load record of each slot and the index by end2 that the per-ball
    gather walks.

    Row ``i``'s slots are ``ptr[i]:ptr[i + 1]``, slot ``s`` is pair ``k[s]``; the
    slots of ball ``j`` as end2 are ``col_idx[col_ptr[j]:col_ptr[j + 1]]``, in
    ascending pair order, so forces are gathered in a fixed order whatever the
    thread count. Only contacts and bonds carry a load or a linear contact's
    history, and every one of them is active, so both live here rather than with
    all the candidates (B1's falling bed lists a tenth to two fifths of them, its
    settled bed 61 %: at 160,000 balls the history of the candidates that are
    not active took 17 MB). A slot whose ``cflag`` is 0 has no history (A-17: it
    is reset when the contact opens). The list is refreshed whenever the cycle
    loop starts, and the history moves with its pairs' slots
    (:func:`agridem.engine.kernels.filter_active`); a neighbour build carries it
    to the new table (:func:`agridem.engine.neighbor.carry_active`), so the
    monitors read the last step's loads between runs. The slot arrays have room
    for every candidate (``np.zeros``: pages beyond the slots in use are never
    made resident).
    """

    count: np.ndarray  # (n,) int32 scratch: the filter's count per row, then the end2 index's
    keep: np.ndarray  # (>= m,) uint8 the filter's verdict on every candidate
    ptr: np.ndarray  # (n+1,) int32 row i's slots
    k: np.ndarray  # (>= m,) int32 pair index of each slot
    # The slot's load of the last step as one record (the gather of the per-ball
    # pass then reads one cache line per slot): force on end2 F (0:3),
    # c = n x F (3:6), arms a1, a2 from the centres to the contact point (6:8).
    # End1 receives -F and torque -a1 c, end2 +F and -a2 c (plus bond moments).
    load: np.ndarray  # (>= m, 8)
    col_ptr: np.ndarray  # (n+1,) int32
    col_idx: np.ndarray  # (>= m,) int32 slots, by end2
    offset: np.ndarray  # (n, 3) float32 p - p_build at the last filter
    # 1: the ball moved fast between the last two filters, and every candidate pair of it
    # is listed, so its own motion does not call the next filter (kernels.active._mark_hot).
    hot: np.ndarray  # (n,) uint8
    # The linear contact's history, per slot.
    fs: np.ndarray  # (>= m, 3) shear force on end2
    fn: np.ndarray  # (>= m,) linear normal force, compression positive
    nold: np.ndarray  # (>= m, 3) normal of the previous step
    cflag: np.ndarray  # (>= m,) uint8 contact flags (contact.F_*)
    # Rolling moment on end2 (contact.rolling): as many rows as ``fs`` when some pair
    # has rolling resistance, none otherwise (contact.with_rolling_state).
    mr: np.ndarray  # (>= m, 3) or (0, 3)
    # 1: the ball has an intact bond (set when a cycle loop starts; bonds break inside
    # a loop but none form, so it stays a superset): the bond work skips the others.
    bonded: np.ndarray  # (n,) uint8


# The per-slot contact history of :class:`Active`, which a neighbour build, a
# filter, a renumbering and a checkpoint carry (everything else is rebuilt): the
# state fields of the models whose state lives per slot (contact.table).
HISTORY = ACTIVE_HISTORY


class WallContacts(NamedTuple):
    """Ball-wall-piece candidates, sorted by (ball, piece), CSR by ball."""

    row_ptr: np.ndarray  # (n+1,) int64
    ball: np.ndarray  # (m,) int32
    piece: np.ndarray  # (m,) int32
    fs: np.ndarray  # (m, 3)
    fn: np.ndarray  # (m,)
    nold: np.ndarray  # (m, 3)
    cflag: np.ndarray  # (m,) uint8
    force: np.ndarray  # (m, 3) force on the wall (end2)
    arm: np.ndarray  # (m,) distance from the ball centre to the contact point
    point: np.ndarray  # (m, 3) contact point of this step
    e_slip: np.ndarray  # (m,)
    e_dash: np.ndarray  # (m,)
    e_work: np.ndarray  # (m,) work done by the moving wall on the balls, J
    # Scratch of the facet-resolution pass (meshes), refreshed every step.
    q: np.ndarray  # (m, 3) closest point
    gap: np.ndarray  # (m,)
    nrm: np.ndarray  # (m, 3)
    feature: np.ndarray  # (m,) int8
    keep: np.ndarray  # (m,) uint8
    # Rolling moment on the wall (end2): m rows with rolling resistance, else none.
    mr: np.ndarray  # (m, 3) or (0, 3)


class Walls(NamedTuple):
    """Rigid walls: pose, kinematics, measured loads, servo settings, pieces."""

    material: np.ndarray  # (w,) int32
    center: np.ndarray  # (w, 3) current reference point (rotation centre)
    center_ref: np.ndarray  # (w, 3) reference point in the reference geometry
    quat: np.ndarray  # (w, 4) rotation from the reference geometry (w, x, y, z)
    velocity: np.ndarray  # (w, 3) m/s
    spin: np.ndarray  # (w, 3) rad/s about ``center``
    force: np.ndarray  # (w, 3) N, force exerted by the balls on the wall
    torque: np.ndarray  # (w, 3) N m about ``center``
    n_contacts: np.ndarray  # (w,) int64
    sum_kn: np.ndarray  # (w,) N/m, sum of normal stiffnesses of active contacts
    servo_on: np.ndarray  # (w,) uint8
    servo_target: np.ndarray  # (w,) Pa, compression positive
    servo_area: np.ndarray  # (w,) m^2
    servo_dir: np.ndarray  # (w, 3) unit normal pointing into the specimen
    servo_gain: np.ndarray  # (w,) alpha_s of the gain rule
    servo_vmax: np.ndarray  # (w,) m/s
    ptype: np.ndarray  # (p,) int8 piece type (geometry.PLANE ...)
    pwall: np.ndarray  # (p,) int32 owning wall
    pflags: np.ndarray  # (p,) int8 (geometry.TWO_SIDED)
    geom_ref: np.ndarray  # (p, 12) geometry in the reference pose
    geom: np.ndarray  # (p, 12) current geometry
    pvid: np.ndarray  # (p, 3) int64 global vertex ids of triangle pieces, else -1
    kp_wall: np.ndarray  # (k,) int32 wall of each key point
    kp_ref: np.ndarray  # (k, 3) key points (their motion bounds the wall's motion)
    kp_build: np.ndarray  # (k, 3) key point positions at the last neighbour build


def empty_balls(n: int = 0) -> Balls:
    z3 = lambda: np.zeros((n, 3))  # noqa: E731
    return Balls(z3(), z3(), z3(), z3(), z3(), z3(), z3(), np.zeros(n), np.zeros(n), np.zeros(n),
                 np.zeros(n), np.zeros(n, np.int32), np.zeros(n, np.uint8), np.zeros(n), z3(),
                 np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))


def empty_pairs(n: int, m: int = 0, bonds: bool = False) -> Pairs:
    return Pairs(np.zeros(n + 1, np.int64), np.zeros(m, np.int32),
                 **bond_state(m if bonds else 0))


def bond_state(m: int) -> dict[str, np.ndarray]:
    """The bond state fields of :class:`Pairs` for ``m`` pairs, zero (from the
    model's declaration, :data:`agridem.engine.contact.PBOND`)."""
    return {f.name: f.empty(m) for f in PBOND.state}


def empty_active(n: int, m: int, rolling: bool = False) -> Active:
    """An active list of ``n`` rows with room for ``m`` candidates and no slot in use
    (with rolling moments when ``rolling``)."""
    return Active(np.zeros(n, np.int32), np.zeros(m, np.uint8), np.zeros(n + 1, np.int32),
                  np.zeros(m, np.int32), np.zeros((m, 8)), np.zeros(n + 1, np.int32),
                  np.zeros(m, np.int32), np.zeros((n, 3), np.float32), np.zeros(n, np.uint8),
                  np.zeros((m, 3)), np.zeros(m), np.zeros((m, 3)), np.zeros(m, np.uint8),
                  np.zeros((m if rolling else 0, 3)), np.zeros(n, np.uint8))


def active_for(active: Active | dict | None, n: int, m: int,
               keep_loads: bool = True) -> Active:
    """``active`` if it fits ``n`` balls and ``m`` pairs, else one with room for 25 %
    more pairs (growth between builds then reuses it), with the same slots and their
    contact history; balls added since have no slot yet.

    With ``keep_loads`` the loads of the last step and the end2 index move too (the
    monitors read them between runs). Without them the new list holds what the
    next filter reads (the slots and their history), for a caller that lists the
    slots afresh before anything reads a load (a cycle loop,
    :func:`agridem.engine.kernels.run_cycles`). ``active`` may be the list's fields
    as a dict that nothing else holds: each old field is then released as soon as
    it is copied, so the two lists are never resident together (B1, 160,000 balls:
    holding both raised the run's peak by 34 MB, 210 B per ball).
    """
    owned = isinstance(active, dict)
    fields = active if owned else (None if active is None else active._asdict())
    if fields is not None and fields["count"].shape[0] == n and fields["k"].shape[0] >= m:
        return Active(**fields) if owned else active
    new = empty_active(n, m + m // 4, fields is not None and fields["mr"].shape[0] > 0)
    if fields is None:
        return new
    n0 = fields["count"].shape[0]
    na = int(fields["ptr"][n0])
    carried = ("ptr", "k") + HISTORY + (("load", "col_ptr", "col_idx") if keep_loads else ())
    if n0 > n or na > new.k.shape[0]:
        carried = ()  # fewer balls: their numbers changed, and so did every pair's
    for name in list(fields):
        old = fields.pop(name) if owned else fields[name]
        if name in carried:
            dst = getattr(new, name)
            if dst.shape[0] == 0 or old.shape[0] == 0:
                pass  # rolling moments of a model without rolling resistance
            elif name in ("ptr", "col_ptr"):
                dst[:n0 + 1] = old
                dst[n0 + 1:] = old[n0]
            else:
                dst[:na] = old[:na]
        del old
    return new


def pair_history(pairs: Pairs, active: Active | None) -> dict[str, np.ndarray]:
    """The contact history of every candidate pair (``pairs``'s order; zero for a
    pair without a slot): ``fs`` (m, 3), ``fn`` (m,), ``nold`` (m, 3), ``cflag`` (m,)."""
    m = pairs.pj.shape[0]
    na = active_slots(active)
    like = empty_active(0, 0)
    out = {}
    for name in HISTORY:
        a = np.zeros((m,) + getattr(like, name).shape[1:], getattr(like, name).dtype)
        if na and getattr(active, name).shape[0]:
            a[active.k[:na]] = getattr(active, name)[:na]
        out[name] = a
    return out


def active_slots(active: Active | None) -> int:
    """Number of slots in use."""
    return 0 if active is None or active.ptr.shape[0] == 0 else int(active.ptr[-1])


def pair_loads(pairs: Pairs, active: Active | None) -> np.ndarray:
    """The (m, 8) load records of every candidate pair (zero where it carries none)."""
    load = np.zeros((pairs.pj.shape[0], 8))
    na = active_slots(active)
    if na:
        load[active.k[:na]] = active.load[:na]
    return load


def empty_wall_contacts(n: int, m: int = 0, rolling: bool = False) -> WallContacts:
    return WallContacts(np.zeros(n + 1, np.int64), np.zeros(m, np.int32), np.zeros(m, np.int32),
                        np.zeros((m, 3)), np.zeros(m), np.zeros((m, 3)), np.zeros(m, np.uint8),
                        np.zeros((m, 3)), np.zeros(m), np.zeros((m, 3)), np.zeros(m), np.zeros(m),
                        np.zeros(m), np.zeros((m, 3)), np.zeros(m), np.zeros((m, 3)),
                        np.zeros(m, np.int8), np.zeros(m, np.uint8),
                        np.zeros((m if rolling else 0, 3)))


def empty_walls() -> Walls:
    return Walls(np.zeros(0, np.int32), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)),
                 np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                 np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.uint8), np.zeros(0),
                 np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, np.int8),
                 np.zeros(0, np.int32), np.zeros(0, np.int8), np.zeros((0, 12)), np.zeros((0, 12)),
                 np.zeros((0, 3), np.int64), np.zeros(0, np.int32), np.zeros((0, 3)),
                 np.zeros((0, 3)))


def resized(arr: np.ndarray, n: int) -> np.ndarray:
    """Copy of ``arr`` with its first axis resized to ``n`` (new rows zero)."""
    out = np.zeros((n,) + arr.shape[1:], dtype=arr.dtype)
    m = min(n, arr.shape[0])
    out[:m] = arr[:m]
    return out
