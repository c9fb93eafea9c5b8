"""What a simulation measures: contact tables, equilibrium ratios, energies.

:class:`Observables` is the part of :class:`~agridem.engine.simulation.Simulation`
that reads the model without changing it (the numba sums are in
:mod:`agridem.engine.monitors`).
"""
from __future__ import annotations

import math

import numpy as np

from agridem.engine import arrays as A
from agridem.engine import monitors as M
from agridem.engine.contact import BONDED, F_ACTIVE
from agridem.errors import ConfigError


class Observables:
    """Read-only measurements of a simulation (mixed into ``Simulation``)."""

    # ------------------------------------------------------------------ contacts
    def pair_loads(self) -> np.ndarray:
        """(m, 8) load record of every candidate pair at the last step (``pairs``'s
        order): force on end2 (0:3), n x force (3:6), arms from the centres of end1
        and end2 to the contact point (6:8); zero for a pair not in contact."""
        return self.state.pair_loads()

    def pair_history(self) -> dict[str, np.ndarray]:
        """The contact history of every candidate pair (``pairs``'s order; zero for a
        pair that is not in contact): shear force on end2 ``fs`` (m, 3), linear normal
        force ``fn`` (m,), last step's normal ``nold`` (m, 3), flags ``cflag`` (m,)."""
        return self.state.pair_history()

    def contacts(self):
        """Every contact of the last step as a :class:`pandas.DataFrame`, one row each.

        Ball-ball contacts (touching, or bonded) first, in ``pairs``'s order, then
        ball-wall contacts. Columns: ``kind`` (``"ball-ball"`` or ``"ball-wall"``),
        ``end1`` (ball index), ``end2`` (ball index, or the wall's name), the contact
        point ``x, y, z`` and the unit normal ``nx, ny, nz`` (from end1 to end2) of the
        last step's geometry, ``gap`` (surface gap, m; negative = overlap), the force
        on end2 ``fx, fy, fz`` (end1 receives its opposite; linear part, dashpots and
        bond together), its normal part ``fn`` (compression positive) and shear part
        ``fs_x, fs_y, fs_z``, ``bonded`` and, where bonded, the bond's normal force
        ``bond_fn`` (tension positive), shear force ``bond_fs_*``, twisting moment
        ``bond_mt`` and bending moment ``bond_mb_*`` on end2 (0 elsewhere), and the
        rolling-resistance moment on end2 ``roll_mx, roll_my, roll_mz`` (N m, physics.md
        11; end1 receives its opposite; 0 without rolling resistance).
        """
        import pandas as pd

        parts = [_pair_rows(self), _wall_rows(self)]
        frame = pd.DataFrame({key: np.concatenate([p[key] for p in parts]) for key in parts[0]})
        return frame

    def rolling_moments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The contacts' rolling moments (physics.md 11) for output: points (ball
        centres, then the wall contact points), segments (k, 2) (ball-ball: centre to
        centre; ball-wall: centre to contact point) and ``|M|`` (k,) of every active
        contact; none without rolling resistance."""
        b = self.balls
        active = self._loads()
        na = A.active_slots(active)
        seg = [np.zeros((0, 2), np.int64)]
        mag = [np.zeros(0)]
        if active.mr.shape[0] and na:
            slots = np.flatnonzero(active.cflag[:na] & F_ACTIVE)
            end1 = A.row_owners(active.ptr)[slots]
            seg.append(np.column_stack([end1, self.pairs.pj[active.k[slots]]]))
            mag.append(np.linalg.norm(active.mr[slots], axis=1))
        wc = self.wall_contacts
        points = [b.pos]
        if wc.mr.shape[0]:
            k = np.flatnonzero((wc.keep != 0) & ((wc.cflag & F_ACTIVE) != 0))
            seg.append(np.column_stack([wc.ball[k], self.n_balls + np.arange(len(k))]))
            mag.append(np.linalg.norm(wc.mr[k], axis=1))
            points.append(wc.point[k])
        return np.concatenate(points), np.concatenate(seg).astype(np.int64), np.concatenate(mag)

    def _contact_force_mean(self) -> tuple[float, int, int]:
        total, npp, npw = M.contact_force_stats(self.balls, self.pairs, self._loads(),
                                                self.wall_contacts)
        return total / max(npp + npw, 1), npp, npw

    def contact_counts(self) -> tuple[int, int]:
        """(active ball-ball contacts, active ball-wall contacts)."""
        _, npp, npw = M.contact_force_stats(self.balls, self.pairs, self._loads(),
                                            self.wall_contacts)
        return int(npp), int(npw)

    def coordination_number(self, include_walls: bool = True) -> float:
        """Mean number of active contacts per ball."""
        npp, npw = self.contact_counts()
        return (2 * npp + (npw if include_walls else 0)) / max(self.n_balls, 1)

    # ------------------------------------------------------------------ equilibrium
    def unbalanced_ratio(self, kind: str = "mean") -> float:
        """Equilibrium ratio (physics.md 5).

        ``mean`` (PFC 4, default): mean unbalanced force / mean contact force;
        ``max``: max unbalanced / mean contact force; PFC 5+ ``average``,
        ``maximum``, ``local`` with the applied-force denominators.
        """
        if kind in ("mean", "max"):
            fmean, npp, npw = self._contact_force_mean()
            if npp + npw == 0:
                return math.inf
            s, mx, nfree = M.unbalanced_stats(self.balls, self.gravity)
            num = s / max(nfree, 1) if kind == "mean" else mx
            return num / fmean
        if kind in ("average", "maximum", "local"):
            applied = M.applied_force_stats(self.balls, self.pairs, self._loads(),
                                            self.wall_contacts, self.gravity)
            free = (self.balls.fixed & 7) != 7
            u = np.linalg.norm(self.balls.force, axis=1)[free]
            a = applied[free]
            if kind == "average":
                return float(u.sum() / a.sum())
            if kind == "maximum":
                return float(u.max() / a.mean())
            return float((u / np.maximum(a, 1e-300)).max())
        raise ConfigError(f"ratio kind = {kind!r} is not one of mean, max, average, maximum, local")

    def mean_unbalanced_ratio(self) -> float:
        return self.unbalanced_ratio("mean")

    def max_unbalanced_ratio(self) -> float:
        return self.unbalanced_ratio("max")

    # ------------------------------------------------------------------ energies
    def kinetic_energy(self) -> float:
        return M.full_step_energies(self.balls, self.gravity, self.dt)[0]

    def energy(self) -> dict:
        """Energy ledger (J). ``balance`` = (current total) - (total at the first run).

        Stored: kinetic + strain (contacts and bonds) + gravity potential.
        Dissipated (cumulative): slip, dashpot, local damping, bond breakage, rolling slip
        (``rolling_slip``, physics.md 11.8; the rolling springs' energy is in ``strain``).
        Supplied: work of moving walls on the balls.
        """
        b, c, wc = self.balls, self.pairs, self.wall_contacts
        ledger = self.ledger
        ke, pot = M.full_step_energies(b, self.gravity, self.dt)
        strain = M.strain_energy(b, c, self._loads(), wc, self.walls, self.props)
        slip = ledger.slip + float(b.e_slip.sum()) + float(wc.e_slip.sum())
        dash = ledger.dashpot + float(b.e_dash.sum()) + float(wc.e_dash.sum())
        bond = ledger.bond_break + float(c.e_bond_break.sum())
        damp = float(b.e_damp.sum())
        roll = float(b.e_roll.sum())
        work = ledger.wall_work + float(wc.e_work.sum())
        total = ke + strain + pot + slip + dash + bond + damp + roll - work
        ref = ledger.reference if ledger.reference is not None else total
        return {"kinetic": ke, "strain": strain, "gravity": pot, "slip": slip, "dashpot": dash,
                "local_damping": damp, "bond_break": bond, "rolling_slip": roll,
                "wall_work": work, "total": total,
                "reference": ref, "balance": total - ref}

    def _leapfrog_offset(self) -> float:
        """Half-step terms of the leapfrog energy identity at the last step (J).

        Between steps, total energy plus local-damping ledger changes by exactly
        telescoping terms, per degree of freedom ``m' (dt/2)^2 a^2 / 2 - (dt/2) F_d v``
        (``a`` the last acceleration, ``F_d`` the damping force, ``v`` the half-step
        velocity; rotations alike), which vanish at rest. Taken out of the reference,
        the start-up step's unbalanced forces leave no O(dt) offset in ``balance``.
        """
        b = self.balls
        h = 0.5 * self.dt
        bits = np.arange(3)
        free_t = ((b.fixed[:, None] >> bits) & 1) == 0
        free_r = ((b.fixed[:, None] >> (bits + 3)) & 1) == 0
        m = (1.0 / b.inv_mass)[:, None]
        inertia = (1.0 / b.inv_inertia)[:, None]
        fd = np.where(free_t, m * b.accel - b.force, 0.0)
        td = np.where(free_r, inertia * b.ang_accel - b.torque, 0.0)
        return float((0.5 * m * h * h * b.accel ** 2 - h * fd * b.vel).sum()
                     + (0.5 * inertia * h * h * b.ang_accel ** 2 - h * td * b.spin).sum())

    def _energy_total(self) -> float:
        return self.energy()["total"]

    def _free_kinetic_energy(self) -> float:
        """Kinetic energy (full-step velocities) of the degrees of freedom that are not fixed."""
        return float(M.free_kinetic_energy(self.balls, self.dt))


def _columns(n: int) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {"kind": np.empty(n, object), "end1": np.zeros(n, np.int64),
                                  "end2": np.empty(n, object)}
    for name in ("x", "y", "z", "nx", "ny", "nz", "gap", "fx", "fy", "fz", "fn",
                 "fs_x", "fs_y", "fs_z"):
        out[name] = np.zeros(n)
    out["bonded"] = np.zeros(n, bool)
    for name in ("bond_fn", "bond_fs_x", "bond_fs_y", "bond_fs_z", "bond_mt",
                 "bond_mb_x", "bond_mb_y", "bond_mb_z", "roll_mx", "roll_my", "roll_mz"):
        out[name] = np.zeros(n)
    return out


def _split_force(out: dict, force: np.ndarray, normal: np.ndarray) -> None:
    out["fx"], out["fy"], out["fz"] = force.T
    out["nx"], out["ny"], out["nz"] = normal.T
    fn = np.einsum("ij,ij->i", force, normal)
    out["fn"] = fn
    out["fs_x"], out["fs_y"], out["fs_z"] = (force - fn[:, None] * normal).T


def _pair_rows(sim) -> dict[str, np.ndarray]:
    pairs, balls = sim.pairs, sim.balls
    loads = sim.pair_loads()
    history = sim.pair_history()
    bonds = pairs.bstate.shape[0] == pairs.pj.shape[0] and pairs.pj.shape[0] > 0
    bonded = (pairs.bstate == BONDED) if bonds else np.zeros(pairs.pj.shape[0], bool)
    sel = np.nonzero(((history["cflag"] & F_ACTIVE) != 0) | bonded)[0]
    out = _columns(len(sel))
    out["kind"][:] = "ball-ball"
    end1 = A.row_owners(pairs.row_ptr)[sel]
    out["end1"] = end1.astype(np.int64)
    out["end2"][:] = pairs.pj[sel].astype(np.int64)
    normal = history["nold"][sel]
    _split_force(out, loads[sel, 0:3], normal)
    arm1 = loads[sel, 6]
    out["gap"] = 2.0 * (arm1 - balls.radius[end1])
    # The last step's geometry: its positions are x^n = x^{n+1} - dt v^{n+1/2}.
    start = balls.pos[end1] - sim.dt * balls.vel[end1]
    out["x"], out["y"], out["z"] = (start + arm1[:, None] * normal).T
    out["roll_mx"], out["roll_my"], out["roll_mz"] = history["mr"][sel].T
    if bonds:
        out["bonded"] = bonded[sel]
        out["bond_fn"] = pairs.fbn[sel]
        out["bond_fs_x"], out["bond_fs_y"], out["bond_fs_z"] = pairs.fbs[sel].T
        out["bond_mt"] = pairs.mbt[sel]
        out["bond_mb_x"], out["bond_mb_y"], out["bond_mb_z"] = pairs.mbb[sel].T
    return out


def _wall_rows(sim) -> dict[str, np.ndarray]:
    wc, walls = sim.wall_contacts, sim.walls
    sel = np.nonzero((wc.keep != 0) & ((wc.cflag & F_ACTIVE) != 0))[0]
    out = _columns(len(sel))
    out["kind"][:] = "ball-wall"
    out["end1"] = wc.ball[sel].astype(np.int64)
    names = np.array([w.name for w in sim.wall_list] or [""], object)
    out["end2"][:] = names[walls.pwall[wc.piece[sel]]] if len(sel) else []
    _split_force(out, wc.force[sel], wc.nold[sel])
    out["gap"] = wc.gap[sel]
    out["x"], out["y"], out["z"] = wc.point[sel].T
    if wc.mr.shape[0]:
        out["roll_mx"], out["roll_my"], out["roll_mz"] = wc.mr[sel].T
    return out
