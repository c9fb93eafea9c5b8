"""What the direct shear test measures and writes: the box loads, the shear profile,
the result, summary.json, the CSVs and the figures.

* :class:`BoxLoads` samples the walls' forces: the paper's shear force (the right
  half of the upper cylinder), two cross-checks (the net horizontal force on the
  whole upper half, and on the lower half), and the normal force on both disks;
* :func:`displacement_profile` bins the particles' horizontal displacement over the
  shearing by height (where the band is);
* :func:`assemble_result` turns the runner's per-pressure dicts into a
  :class:`DirectShearResult`; :func:`write_outputs` writes the folder
  (``summary.json``, ``dst_sigma_<p>kPa.csv``, ``dst_profile_<p>kPa.csv``,
  ``stress_strain.png``, ``envelope.png``, ``manifest.json``).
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

__all__ = ["BoxLoads", "displacement_profile", "snapshot_writer", "write_snapshot", "PressureRun", "DirectShearResult",
           "assemble_result", "write_outputs", "CSV_COLUMNS"]

#: Columns of ``dst_sigma_<p>kPa.csv``, in order.
CSV_COLUMNS = ["displacement_m", "strain", "shear_stress_pa", "normal_stress_pa",
               "shear_stress_upper_net_pa", "shear_stress_lower_pa", "normal_stress_bottom_pa",
               "top_disk_height_m", "top_disk_displacement_m", "bottom_disk_height_m",
               "coordination_number", "bonded_coordination", "bonds_broken",
               "unbalanced_ratio", "inertial_number", "time_s", "step"]

_UPPER = ("upper_right", "upper_left", "lip_upper", "top")
_LOWER = ("lower", "bottom", "lip_lower")


class BoxLoads:
    """Accumulates the box's wall forces on every call (window means for the records)."""

    def __init__(self, sim, cfg, target: float):
        self.cfg = cfg
        self.right = sim.wall("upper_right")
        self.top = sim.wall("top")
        self.bottom = sim.wall("bottom")
        self.upper = [sim.wall(n) for n in _UPPER]
        self.lower = [sim.wall(n) for n in _LOWER]
        self.target = target
        self.dev_max = 0.0
        self.last_sigma = target
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.f_right = 0.0
        self.f_upper = 0.0
        self.f_lower = 0.0
        self.f_top = 0.0
        self.f_bottom = 0.0

    def __call__(self, sim) -> None:
        # Wall forces are the forces of the balls on the walls: the residue drags the
        # upper half along +x, the lower half is pushed back along -x.
        self.f_right += float(self.right.force[0])
        self.f_upper += sum(float(w.force[0]) for w in self.upper)
        self.f_lower -= sum(float(w.force[0]) for w in self.lower)
        fz = float(self.top.force[2])
        self.f_top += fz
        self.f_bottom -= float(self.bottom.force[2])
        self.dev_max = max(self.dev_max, abs(fz / self.cfg.area / self.target - 1.0))
        self.n += 1

    def means(self, displacement: float) -> dict:
        """Stresses over the window: forces / box area (or the overlap area, optionally)."""
        cfg = self.cfg
        area = cfg.overlap_area(displacement) if cfg.area_correction else cfg.area
        n = max(self.n, 1)
        sigma = self.f_top / n / area
        self.last_sigma = self.f_top / n / cfg.area
        return {"shear_stress_pa": self.f_right / n / area, "normal_stress_pa": sigma,
                "shear_stress_upper_net_pa": self.f_upper / n / area,
                "shear_stress_lower_pa": self.f_lower / n / area,
                "normal_stress_bottom_pa": self.f_bottom / n / area}


def displacement_profile(sim, cfg, x0: np.ndarray, imposed: float) -> tuple[dict, dict]:
    """Horizontal displacement over the shearing, binned by height, as a fraction of ``imposed``.

    ``1`` = moved with the lower half, ``0`` = stayed with the upper half. Bins are one
    diameter high from the bottom disk to the top disk. The jumps between neighbours in
    the sequence (bottom disk = 1, bins, top disk = 0) locate the band: ``band_height_m``
    is the height (above the shear plane) of the largest jump, ``band_at_shear_plane``
    true when it lies within two diameters of the plane and is larger than the slips at
    the disks.
    """
    b = sim.balls
    frac = (b.pos[:, 0] - x0[:, 0]) / imposed
    z = b.pos[:, 2]
    zb = float(sim.wall("bottom").center[2])
    zt = float(sim.wall("top").center[2])
    nb_low = max(1, int(round(-zb / cfg.diameter)))
    nb_up = max(1, int(round(zt / cfg.diameter)))
    edges = np.concatenate([np.linspace(zb, 0.0, nb_low + 1), np.linspace(0.0, zt, nb_up + 1)[1:]])
    nbins = len(edges) - 1
    idx = np.clip(np.searchsorted(edges, z) - 1, 0, nbins - 1)
    count = np.bincount(idx, minlength=nbins)
    mean = np.bincount(idx, weights=frac, minlength=nbins) / np.maximum(count, 1)
    soil = b.material == sim.material_index("soil")
    n_soil = np.bincount(idx[soil], minlength=nbins)
    mean[count == 0] = np.nan
    centre = 0.5 * (edges[:-1] + edges[1:])
    profile = {"height_m": centre.tolist(), "displacement_fraction": mean.tolist(),
               "n_particles": count.tolist(), "n_soil": n_soil.tolist()}
    filled = count > 0
    seq = np.concatenate([[1.0], mean[filled], [0.0]])
    at = np.concatenate([[zb], centre[filled], [zt]])
    jumps = seq[:-1] - seq[1:]
    where = 0.5 * (at[:-1] + at[1:])
    interior = jumps[1:-1]
    k = int(np.argmax(interior)) + 1 if len(interior) else 0
    band = {"bottom_slip": float(jumps[0]), "top_slip": float(jumps[-1]),
            "max_interior_jump": float(interior.max()) if len(interior) else 0.0,
            "band_height_m": float(where[k]),
            "band_at_shear_plane": bool(len(interior) and abs(where[k]) <= 2 * cfg.diameter
                                        and interior.max() >= max(jumps[0], jumps[-1]))}
    return profile, band


def snapshot_writer(cfg, snapshot_dir: Path | None):
    if not (cfg.snapshots and snapshot_dir):
        return None
    from agridem.io.vtk import VTKWriter

    return VTKWriter(snapshot_dir, prefix="dst")


def write_snapshot(writer, sim, x0: np.ndarray) -> None:
    """Particles (material, displacement), bonds and walls: Figure 12 in ParaView."""
    b = sim.balls
    writer.write_particles(sim.step, sim.time, b.pos, b.radius,
                           {"velocity": b.vel, "material": b.material.astype(float),
                            "displacement": b.pos - x0})
    writer.write_walls(sim.step, sim.time, [w.surface_mesh() for w in sim.wall_list
                                            if not w.name.startswith("separator")])
    points, segments, force = sim.bond_lines()
    if len(segments):
        writer.write_lines(sim.step, sim.time, "bonds", points, segments,
                           {"normal_force": force})


# ============================================================================ result
@dataclass
class PressureRun:
    """One normal stress: its curve and diagnostics."""

    normal_stress_target_pa: float
    curve: Any  # pandas.DataFrame
    critical: dict
    info: dict

    @property
    def shear_stress_pa(self) -> float:
        return self.critical["shear_stress_pa"]


@dataclass
class DirectShearResult(ShearResult):
    """What :func:`~agridem.lab.direct_shear.run_direct_shear` returns.

    ``curves``: every record of every pressure (column ``normal_stress_target_pa``);
    ``runs``: per-pressure details; ``envelope``: the Mohr-Coulomb fit (None with
    one pressure); ``observables``: ``phi_deg``, ``cohesion_pa``, ``r2``,
    ``relative_error``, ``normal_stress_pa``, ``shear_stress_pa``; ``summary``: what
    ``summary.json`` holds.
    """

    beds: dict = field(default_factory=dict)


def assemble_result(cfg, results: list[dict], bed_info: dict, wall_s: float, workers: int,
                    threads: int, out: Path | None) -> DirectShearResult:
    """The runs, curves, envelope, observables and summary from the runner's dicts."""
    runs, curves, envelope = runs_and_envelope(cfg, results, "critical", PressureRun)
    summary = _summary(cfg, runs, envelope, bed_info, wall_s, workers, threads)
    observables = {key: summary[key] for key in (
        "phi_deg", "cohesion_pa", "r2", "relative_error", "normal_stress_pa",
        "normal_stress_measured_pa", "shear_stress_pa", "inertial_number_max",
        "escaped_particles", "bonds_broken")}
    return DirectShearResult(cfg, curves, observables, summary, out, runs, envelope, bed_info)


def _interface(cfg) -> dict:
    """The soil-residue contact properties by the package's inheritance (Table 7)."""
    from agridem.engine.materials import Material, inherit

    soil = cfg.soil_material()
    res = Material("residue", kn=cfg.k, ks=cfg.k, mu=cfg.mu)
    p = inherit(res, soil)
    return {"interface_kn": p.kn, "interface_ks": p.ks, "interface_mu": p.mu}


def _per_run(runs, key):
    return [r.info.get(key) for r in runs]


def _summary(cfg, runs, envelope, bed_info, wall_s, workers, threads) -> dict:
    bonds = [r.info.get("bonds") or {} for r in runs]
    per_run = {key: _per_run(runs, key) for key in (
        "shear_speed_m_s", "servo_max_deviation", "servo_sample_max_deviation",
        "bonds_installed", "bottom_slip", "top_slip", "max_interior_jump", "band_height_m",
        "band_at_shear_plane", "top_disk_displacement_m", "bottom_disk_displacement_m",
        "soil_vertical_displacement_m", "residue_vertical_displacement_m", "soil_height_m",
        "residue_height_m", "soil_packing", "residue_packing", "compress_settled")}
    crack = [np.asarray(r.info.get("crack_heights_m") or [], float) for r in runs]
    return {
        "test": "direct_shear",
        "residue": cfg.residue,
        "soil": cfg.soil,
        "k": cfg.k,
        "mu": cfg.mu,
        "mu_roll": cfg.mu_roll, "soil_mu_roll": cfg.soil_material().rolling_friction,
        "materials_file": cfg.materials_file,
        **_interface(cfg),
        "quick": cfg.quick,
        **normal_stress_fields(runs, "critical"),
        "shear_stress_pa": [r.critical["shear_stress_pa"] for r in runs],
        "shear_stress_std_pa": [r.critical["std_pa"] for r in runs],
        "shear_stress_upper_net_pa": [float(r.curve["shear_stress_upper_net_pa"][
            r.curve["displacement_m"] >= cfg.critical_window[0] - 1e-12].mean()) for r in runs],
        "critical_window_m": list(cfg.critical_window),
        "area_correction": cfg.area_correction,
        **envelope_fields(cfg, envelope),
        "n_soil": cfg.n_soil,
        "n_residue": cfg.n_residue,
        "diameter_m": cfg.diameter,
        "bonds_intact": [b.get("intact") for b in bonds],
        "bonds_broken": [(b.get("broken_tension") or 0) + (b.get("broken_shear") or 0)
                         for b in bonds],
        "bonds_broken_tension": [b.get("broken_tension") for b in bonds],
        "bonds_broken_shear": [b.get("broken_shear") for b in bonds],
        "bonds_broken_within_2d_of_plane": [float(np.mean(np.abs(c) <= 2 * cfg.diameter))
                                            if len(c) else None for c in crack],
        "escaped_particles": [r.info.get("escaped_particles") for r in runs],
        **inertial_fields(cfg, runs),
        **per_run,
        "shear_displacement_m": cfg.shear_displacement,
        "shear_strain": cfg.shear_strain,
        "steps_per_run": [r.info["compress_steps"] + r.info["shear_steps"] for r in runs],
        "shear_steps_per_run": [r.info["shear_steps"] for r in runs],
        "consolidation_steps_per_run": [{k: r.info.get(k) for k in (
            "soil_compress_steps", "residue_compress_steps", "settle_steps")} for r in runs],
        "wall_s": wall_s,
        "wall_s_per_run": [r.info["wall_s"] for r in runs],
        "shear_wall_s_per_run": [r.info["shear_wall_s"] for r in runs],
        "cpu_s_per_run": [r.info["cpu_s"] for r in runs],
        "beds_wall_s": 0.0 if bed_info.get("reused") else bed_info.get("wall_s"),
        "beds_reused": bool(bed_info.get("reused")),
        **run_fields(cfg, runs, workers, threads),
    }


def write_outputs(result: DirectShearResult, out: Path) -> None:
    """summary.json, one CSV and one profile per pressure, the two figures, manifest.json."""
    from agridem.analysis.plots import plot_stress_displacement

    out = Path(out)
    cfg = result.config
    files = write_run_csvs(out, result.runs, "dst", CSV_COLUMNS)
    # The plot draws x * 1e3 (mm); strain / 10 so drawn it reads in per cent.
    curves = result.curves.copy()
    curves["strain_plot"] = curves["strain"] * 0.1
    window = tuple(0.1 * w / cfg.box_diameter for w in cfg.critical_window)
    fig = plot_stress_displacement(curves, None, title=f"Direct shear test, {cfg.residue} on "
                                   f"{cfg.soil}" + (" (quick case)" if cfg.quick else ""),
                                   x="strain_plot", window=window,
                                   window_label="critical-state window")
    fig.axes[0].set_xlabel("Shear strain (% of the box diameter)")
    fig.savefig(out / "stress_strain.png", dpi=130)
    import matplotlib.pyplot as plt

    plt.close(fig)
    files.append("stress_strain.png")
    finish_outputs(result, out, files, "dst",
                   f"Interface failure envelope, {cfg.residue} - {cfg.soil}",
                   {"beds": result.beds})
