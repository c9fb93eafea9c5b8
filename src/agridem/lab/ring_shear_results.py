"""What the ring shear test measures and writes: platen loads, particle rotation,
the result, summary.json, the CSVs and the figures.

* :class:`PlatenLoads` samples the torque and the normal force on both platens
  (window means for the curve's rows, servo deviation over the stage);
* :class:`RotationTracker` follows each particle's rotation about the axis (the
  shear band's position, the slips at the platens) and writes the ParaView
  snapshots;
* :func:`assemble_result` turns the per-pressure dicts of the runner into a
  :class:`RingShearResult` (curves, envelope, observables, summary);
* :func:`write_outputs` writes the folder (file names and columns are part of the
  interface: ``summary.json``, ``rst_sigma_<p>kPa.csv``, ``rst_profile_<p>kPa.csv``,
  ``stress_displacement.png``, ``envelope.png``, ``manifest.json``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agridem.lab.shear_test import (
    ShearResult,
    envelope_fields,
    finish_outputs,
    inertial_fields,
    normal_stress_fields,
    run_fields,
    runs_and_envelope,
    write_run_csvs,
)

__all__ = ["PlatenLoads", "RotationTracker", "PressureRun", "RingShearResult",
           "assemble_result", "write_outputs", "specimen_commit", "CSV_COLUMNS"]

#: Columns of ``rst_sigma_<p>kPa.csv``, in order.
CSV_COLUMNS = ["displacement_m", "shear_stress_pa", "normal_stress_pa", "platen_height_m",
               "unbalanced_ratio", "coordination_number", "inertial_number",
               "specimen_height_m", "shear_stress_bottom_pa", "normal_stress_bottom_pa",
               "time_s", "step"]


# ============================================================================ sampling
class PlatenLoads:
    """Accumulates platen loads on every call (window means for the records)."""

    def __init__(self, cfg, walls: dict, shear_dir: np.ndarray, target: float | None = None):
        self.cfg = cfg
        self.walls = walls
        self.shear_dir = shear_dir
        self.target = target
        # Sample-level servo statistics over the whole stage (relative deviations).
        self.dev_max = 0.0
        self.dev_sq = 0.0
        self.dev_n = 0
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.tau = 0.0
        self.tau_bottom = 0.0
        self.sigma = 0.0
        self.sigma_bottom = 0.0

    def __call__(self, sim) -> None:
        cfg = self.cfg
        top, bottom = self.walls["top"], self.walls["bottom"]
        # Torque of the particles on the platens about the ring axis (walls' centres lie on it).
        t_top = float(np.dot(top.torque(), self.shear_dir))
        t_bot = -float(np.dot(bottom.torque(), self.shear_dir))
        self.tau += cfg.torque_factor * t_top
        self.tau_bottom += cfg.torque_factor * t_bot
        sig = float(top.force[2]) / cfg.area
        self.sigma += sig
        if self.target:
            dev = sig / self.target - 1.0
            self.dev_max = max(self.dev_max, abs(dev))
            self.dev_sq += dev * dev
            self.dev_n += 1
        self.sigma_bottom += -float(bottom.force[2]) / cfg.area
        self.n += 1

    def means(self) -> dict:
        n = max(self.n, 1)
        return {"shear_stress_pa": self.tau / n, "normal_stress_pa": self.sigma / n,
                "shear_stress_bottom_pa": self.tau_bottom / n,
                "normal_stress_bottom_pa": self.sigma_bottom / n}


def _ball_angles(sim) -> np.ndarray:
    p = sim.balls.pos
    return np.arctan2(p[:, 1], p[:, 0])


class RotationTracker:
    """Each particle's cumulative rotation about the axis; renumbering; snapshots.

    The rotation is accumulated between records so that no increment exceeds pi.
    Every ``renumber_interval`` of displacement the balls are renumbered in space
    (``Simulation.sort_balls``) and the tracked arrays follow the new order.
    """

    def __init__(self, sim, cfg, walls: dict, snapshot_dir: Path | None):
        self.cfg = cfg
        self.walls = walls
        self.theta_prev = _ball_angles(sim)
        self.dtheta = np.zeros(sim.n_balls)
        self.start = None
        self.next_renumber = cfg.renumber_interval
        self.writer = None
        self.snap_every = (cfg.shear_displacement / cfg.snapshots
                           if cfg.snapshots and snapshot_dir else None)
        self.next_snap = 0.0
        if self.snap_every:
            from agridem.io.vtk import VTKWriter

            self.writer = VTKWriter(snapshot_dir, prefix="rst")

    def update(self, sim, disp: float) -> None:
        cfg = self.cfg
        th = _ball_angles(sim)
        self.dtheta += np.angle(np.exp(1j * (th - self.theta_prev)))
        self.theta_prev = th
        if self.start is None and disp >= cfg.residual_window[0] - 1e-12:
            self.start = (self.dtheta.copy(), sim.time, disp)
        if cfg.renumber_interval > 0 and disp >= self.next_renumber:
            order = sim.sort_balls()
            self.dtheta = self.dtheta[order]
            self.theta_prev = self.theta_prev[order]
            if self.start is not None:
                self.start = (self.start[0][order],) + self.start[1:]
            self.next_renumber += cfg.renumber_interval

    # ------------------------------------------------------------------ snapshots
    def _write(self, sim) -> None:
        b = sim.balls
        self.writer.write_particles(sim.step, sim.time, b.pos, b.radius,
                                    {"velocity": b.vel, "angular_displacement": self.dtheta})
        self.writer.write_walls(sim.step, sim.time,
                                [w.surface_mesh() for w in self.walls.values()])

    def snapshot_if_due(self, sim, disp: float) -> None:
        if self.writer is not None and disp >= self.next_snap - 1e-12:
            self._write(sim)
            self.next_snap += self.snap_every

    def before_next_snapshot(self, target: float) -> float:
        """``target``, or the next snapshot's displacement if that comes first."""
        return min(target, self.next_snap) if self.writer is not None else target

    def final_snapshot(self, sim) -> None:
        if self.writer is not None:
            self._write(sim)

    # ------------------------------------------------------------------ profile
    def profile(self, sim, omega: float) -> tuple[dict, dict]:
        """Particle rotation about the axis over the residual window, binned by height.

        The rotation is a fraction of the bottom platen's: ``1`` = moves with the bottom
        platen, ``0`` = stays with the (non-rotating) top platen. Bins are about one
        particle diameter high, from base plane to base plane. The *jumps* are the
        differences between neighbours in the sequence (bottom platen = 1, bins, top
        platen = 0): the first and last are the slips of the particle layers next to
        the platens, the others the shear inside the specimen. The shear band lies
        inside the specimen when the largest jump is an interior one.
        """
        if self.start is None:
            return {}, {}
        d0, t_start, _ = self.start
        turn = omega * (sim.time - t_start)
        if turn <= 0:
            return {}, {}
        # dtheta is measured about +z; the platen turns about -z (clockwise).
        frac = -(self.dtheta - d0) / turn
        z = sim.balls.pos[:, 2]
        zb = float(self.walls["bottom"].center[2])
        zt = float(self.walls["top"].center[2])
        nbins = max(3, int(round((zt - zb) / self.cfg.diameter)))
        edges = np.linspace(zb, zt, nbins + 1)
        idx = np.clip(np.searchsorted(edges, z) - 1, 0, nbins - 1)
        count = np.bincount(idx, minlength=nbins)
        mean = np.bincount(idx, weights=frac, minlength=nbins) / np.maximum(count, 1)
        mean[count == 0] = np.nan
        profile = {"height_m": (0.5 * (edges[:-1] + edges[1:]) - zb).tolist(),
                   "rotation_fraction": mean.tolist(), "n_particles": count.tolist()}
        filled = mean[count > 0]
        seq = np.concatenate([[1.0], filled, [0.0]])
        jumps = seq[:-1] - seq[1:]
        interior = jumps[1:-1]
        return profile, {"bottom_layer_rotation": float(filled[0]),
                         "top_layer_rotation": float(filled[-1]),
                         "bottom_slip": float(jumps[0]), "top_slip": float(jumps[-1]),
                         "max_interior_jump": float(interior.max()) if len(interior) else 0.0,
                         "band_inside": bool(len(interior)
                                             and interior.max() >= max(jumps[0], jumps[-1]))}


# ============================================================================ result
@dataclass
class PressureRun:
    """One normal stress: its curve and diagnostics."""

    normal_stress_target_pa: float
    curve: Any  # pandas.DataFrame
    residual: dict
    info: dict

    @property
    def residual_shear_stress_pa(self) -> float:
        return self.residual["shear_stress_pa"]


@dataclass
class RingShearResult(ShearResult):
    """What :func:`~agridem.lab.ring_shear.run_ring_shear` returns.

    ``curves``: a DataFrame with every record of every pressure (column
    ``normal_stress_target_pa`` tells them apart); ``runs``: per-pressure
    details; ``envelope``: the Mohr-Coulomb fit (None with one pressure);
    ``observables``: ``phi_deg``, ``cohesion_pa``, ``r2``, ``relative_error``,
    ``normal_stress_pa``, ``residual_shear_stress_pa``; ``summary``: what
    ``summary.json`` holds.
    """

    specimen: dict = field(default_factory=dict)

    @property
    def residual_shear_stress_pa(self) -> list[float]:
        return [r.residual_shear_stress_pa for r in self.runs]


def specimen_commit(info: dict) -> str | None:
    """The git commit that prepared a cached specimen (None: not recorded or no checkout)."""
    return (info.get("git") or {}).get("commit")


def assemble_result(cfg, results: list[dict], spec_info: dict, wall_s: float, workers: int,
                    threads: int, out: Path | None) -> RingShearResult:
    """The runs, curves, envelope, observables and summary from the runner's dicts."""
    runs, curves, envelope = runs_and_envelope(cfg, results, "residual", PressureRun)
    summary = _summary(cfg, runs, envelope, spec_info, wall_s, workers, threads)
    observables = {key: summary[key] for key in (
        "phi_deg", "cohesion_pa", "r2", "relative_error", "normal_stress_pa",
        "normal_stress_measured_pa", "residual_shear_stress_pa", "inertial_number_max")}
    return RingShearResult(cfg, curves, observables, summary, out, runs, envelope, spec_info)


def _summary(cfg, runs, envelope, spec_info, wall_s, workers, threads) -> dict:
    per_run = {key: [r.info.get(key) for r in runs] for key in (
        "shear_speed_m_s", "servo_max_deviation", "servo_sample_rms_deviation", "bottom_slip",
        "top_slip", "max_interior_jump", "band_inside")}
    return {
        "test": "ring_shear",
        "material": cfg.material,
        "k": cfg.k,
        "mu": cfg.mu,
        "mu_roll": cfg.mu_roll, "materials_file": cfg.materials_file,
        "quick": cfg.quick,
        **normal_stress_fields(runs, "residual"),
        "residual_shear_stress_pa": [r.residual["shear_stress_pa"] for r in runs],
        "residual_shear_stress_std_pa": [r.residual["std_pa"] for r in runs],
        "residual_window_m": list(cfg.residual_window),
        **envelope_fields(cfg, envelope),
        "n_particles": cfg.n_particles,
        "diameter_m": cfg.diameter,
        "particle_density": spec_info.get("particle_density"),
        "bulk_density": spec_info.get("bulk_density"),
        "packing_fraction": spec_info.get("packing_fraction"),
        **inertial_fields(cfg, runs),
        **per_run,
        "shear_displacement_m": cfg.shear_displacement,
        "steps_per_run": [r.info["compress_steps"] + r.info["shear_steps"] for r in runs],
        "wall_s": wall_s,
        "wall_s_per_run": [r.info["wall_s"] for r in runs],
        "cpu_s_per_run": [r.info["cpu_s"] for r in runs],
        "specimen_wall_s": 0.0 if spec_info.get("reused") else spec_info.get("wall_s"),
        "specimen_reused": bool(spec_info.get("reused")),
        "specimen_prepared_by": {"version": spec_info.get("version"),
                                 "commit": specimen_commit(spec_info)},
        **run_fields(cfg, runs, workers, threads),
    }


def write_outputs(result: RingShearResult, out: Path) -> None:
    """summary.json, one CSV per pressure, the two figures, the profiles and manifest.json."""
    from agridem.analysis.plots import plot_stress_displacement

    out = Path(out)
    cfg = result.config
    files = write_run_csvs(out, result.runs, "rst", CSV_COLUMNS)
    plot_stress_displacement(result.curves, out / "stress_displacement.png",
                             title=f"Ring shear test, {cfg.material}"
                                   + (" (quick case)" if cfg.quick else ""),
                             window=cfg.residual_window)
    files.append("stress_displacement.png")
    finish_outputs(result, out, files, "rst", f"Failure envelope, {cfg.material}",
                   {"specimen": result.specimen})
