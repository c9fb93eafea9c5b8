"""Virtual direct shear test (DST) of a crop residue on bonded soil (paper 3.2, 4.2).

One call runs the whole procedure for a list of normal stresses and returns the
stress-strain curves, the critical-state strengths and the Mohr-Coulomb envelope
of the soil-residue interface. The normal stresses run in worker processes, which
import the calling script again: keep the call under the ``__main__`` guard::

    from agridem.lab.direct_shear import run_direct_shear, quick_config

    if __name__ == "__main__":
        res = run_direct_shear(quick_config(residue="flax"), out="dst_quick")
        res.curves                   # pandas DataFrame, one row per record and pressure
        res.observables["phi_deg"]   # interface friction angle (also res.envelope.phi_deg)

Procedure (paper section, then where it is implemented; parameters in
:class:`~agridem.lab.direct_shear_config.DirectShearConfig`):

1. **Box** (4.2.1, :mod:`agridem.lab.shear_box`). A circular split box of 63.5 mm:
   two frictionless cylinders (the upper one as two half-cylinder walls, so that
   the right half reports its own force), two covers with friction 1, lips at the
   shear plane.
2. **Beds** (4.2.2, :func:`prepare_beds`). The soil spheres are generated in a
   loose cloud in the lower half and dropped under gravity with low friction; a
   separator wall is placed at the shear plane; the residue spheres are generated
   above it and dropped; the bottom disk lifts the soil against the separator. The
   top cover is placed on the residue and the state cached (keyed by what shapes the
   beds): every pressure, and every later run that changes only the residue's ``k``
   or ``mu`` (or the residue itself: all residues share one density), starts from it.
3. **Microparameters** (4.2.3, :func:`assign_microparameters`). Soil: Table 5
   (linear part and parallel bond); residue: Table 6 (``--k``, ``--mu``); the
   soil-residue contacts by surface property inheritance (Table 7).
4. **Consolidation** (4.2.4, :func:`consolidate`). Servo on the bottom disk moving
   up (soil against the separator) to the normal stress; the soil contacts are
   bonded, the servo is switched off and the bottom disk held; servo on the top
   disk (residue) to the same stress; the separator is removed and the box settles
   again (the disks' and the beds' vertical displacements are reported).
5. **Shearing** (4.2.4, :func:`shear`). The lower cylinder, the bottom disk and the
   lower lip move along +x at a constant speed from the inertial-number limit; the
   top disk stays servo-controlled. Shear stress = horizontal force on the right
   half of the upper cylinder / box area, to 15 % strain.
6. **Record** (:mod:`agridem.lab.direct_shear_results`). Critical-state stress =
   mean over the last third of the curve; envelope; summary.json, one CSV and one
   shear profile per pressure, the figures and the manifest.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from agridem._version import __version__
from agridem.engine.bonding import CrackLog
from agridem.engine.generate import Cylinder, random_positions
from agridem.engine.operations import Sampler
from agridem.engine.simulation import Simulation
from agridem.errors import SimulationError
from agridem.io.manifest import git_info
from agridem.lab import runner
from agridem.lab.base import TestEntry
from agridem.lab.direct_shear_config import (
    DirectShearConfig,
    ball_volume,
    box_heights,
    quick_config,
    shear_speed_for,
)
from agridem.lab.direct_shear_results import (
    BoxLoads,
    DirectShearResult,
    assemble_result,
    displacement_profile,
    snapshot_writer,
    write_outputs,
    write_snapshot,
)
from agridem.lab.shear_box import (
    COVER,
    LOWER_WALLS,
    RESIDUE,
    SIDE,
    SOIL,
    add_separator,
    add_top_disk,
    box_materials,
    build_box,
    escaped_particles,
    remove_separator,
)
from agridem.lab.resume import (
    DEFAULT_EVERY_S,
    PressureCheckpoint,
    RunCheckpoints,
    crack_log_state,
    object_state,
    recording,
    restore_object,
    restored_crack_log,
    save_at,
)
from agridem.lab.shear_test import (check_records, compression_inertial_number, job_timings,
                                     window_and_servo)
from agridem.lab.specimen import SpecimenCache

__all__ = ["DirectShearConfig", "DirectShearResult", "quick_config", "prepare_beds", "shear",
           "assign_microparameters", "consolidate", "run_pressure", "run_direct_shear",
           "DIRECT_SHEAR"]

Log = Callable[[str], None]
Progress = Callable[[str, float], None]
_PARTICLES = (SOIL, RESIDUE)
_WALLS = (COVER, SIDE)


# ============================================================================ beds
def bed_cache(cache_dir=None) -> SpecimenCache:
    """The direct shear beds' cache (``dst_beds_<hash>.npz``)."""
    return SpecimenCache(cache_dir, prefix="dst_beds")


def _solve(sim: Simulation, cfg: DirectShearConfig, what: str, max_steps: int) -> None:
    if not sim.solve(cfg.equilibrium_ratio, "mean", check_every=500, max_steps=max_steps):
        raise SimulationError(f"direct shear: {what} did not reach the mean unbalanced ratio "
                              f"{cfg.equilibrium_ratio:g} in {max_steps} steps")


def _set_damping(sim: Simulation, beta: float) -> None:
    """Normal dashpots of ratio ``beta`` on every particle contact (0: none)."""
    for i, a in enumerate(_PARTICLES):
        for b in _PARTICLES[i:] + _WALLS:
            sim.set_pair_properties(a, b, normal_damping_ratio=beta)


def _drop(sim: Simulation, cfg: DirectShearConfig, material: str, count: int, z0: float,
          say: Log) -> None:
    """A loose cloud of ``count`` spheres from ``z0`` up, dropped until at rest."""
    r = 0.5 * cfg.diameter
    height = count * ball_volume(cfg) / (cfg.area * cfg.generation_packing) + cfg.diameter
    region = Cylinder((0.0, 0.0), cfg.radius, z0, z0 + height)
    pos, rad = random_positions(sim.rng, region, r, count=count,
                                existing_pos=sim.balls.pos if sim.n_balls else None,
                                existing_radius=sim.balls.radius if sim.n_balls else None)
    sim.add_balls(pos, rad, material)
    say(f"dropping {count} {material} spheres (d = {cfg.diameter * 1e3:g} mm)")
    _solve(sim, cfg, f"the {material} deposition", 3_000_000)


def bed_state(sim: Simulation, cfg: DirectShearConfig) -> dict:
    """Heights and packing fractions of the two beds (between disk and shear plane)."""
    b = sim.balls
    soil = b.material == sim.material_index(SOIL)
    res = ~soil
    z_bottom = float(sim.wall("bottom").center[2])
    soil_top = float((b.pos[soil, 2] + b.radius[soil]).max())
    res_top = float((b.pos[res, 2] + b.radius[res]).max())
    vp = ball_volume(cfg)
    h_soil = -z_bottom
    out = {"soil_height_m": h_soil, "soil_surface_m": soil_top, "residue_surface_m": res_top,
           "soil_packing": cfg.n_soil * vp / (cfg.area * h_soil)}
    names = {w.name for w in sim.wall_list}
    if "top" in names:
        h_res = float(sim.wall("top").center[2])
        out["residue_height_m"] = h_res
        out["residue_packing"] = cfg.n_residue * vp / (cfg.area * h_res)
    return out


def _close_gap(sim: Simulation, cfg: DirectShearConfig, speed: float = 0.05,
               touch_stress: float = 100.0) -> None:
    """Lift the bottom disk at ``speed`` until the soil presses on the separator.

    The dropped soil lies below the separator (its bed was given room to fall); closing
    that gap here, once for the cached beds, spares every pressure's servo the travel
    at its quasi-static speed cap. Stops at ``touch_stress`` on the separator.
    """
    bottom, sep = sim.wall("bottom"), sim.wall("separator")
    bottom.velocity = (0.0, 0.0, speed)
    start = sim.step
    while sep.force[2] / cfg.area < touch_stress:
        sim.run(100)
        if sim.step - start > 1_000_000:
            raise SimulationError("direct shear: the soil did not reach the separator")
    bottom.stop()


def prepare_beds(cfg: DirectShearConfig, cache_dir=None, log: Log | None = None,
                 threads: int | None = None) -> tuple[Path, dict]:
    """Drop the soil, put in the separator, drop the residue; or reuse the cached beds.

    Returns ``(checkpoint path, info)``. The beds fall at ``deposit_friction`` with
    normal dashpots and no local damping (a dynamic stage), each until at rest; the
    residue with ``deposit_stiffness``. Then the test damping is set, the bottom disk
    lifts the soil against the separator, and the top disk is placed just above the
    residue.
    """
    say = log or (lambda s: None)
    return bed_cache(cache_dir).obtain(cfg, lambda: _make_beds(cfg, threads, say), say)


def _make_beds(cfg: DirectShearConfig, threads: int | None, say: Log) -> tuple[Simulation, dict]:
    """The dropped and settled beds with the separator and the top disk, and their info."""
    t0 = time.perf_counter()
    sim = Simulation(gravity=(0.0, 0.0, -9.81), seed=cfg.seed, threads=threads)
    for m in box_materials(cfg, cfg.soil_material(), cfg.residue_density):
        sim.add_material(m)
    z_bottom, _, z_top = box_heights(cfg)
    build_box(sim, cfg, z_bottom, z_top)
    span = cfg.radius + cfg.lip + 4 * cfg.diameter
    sim.domain = ((-span, -span, z_bottom - 0.05), (span + cfg.shear_displacement, span,
                                                    z_top + 0.05))
    sim.update_material(SOIL, local_damping=0.0)
    sim.update_material(RESIDUE, local_damping=0.0)
    _set_damping(sim, cfg.deposit_damping_ratio)
    _drop(sim, cfg, SOIL, cfg.n_soil, z_bottom + 0.25 * cfg.diameter, say)
    soil_top = float((sim.balls.pos[:, 2] + sim.balls.radius).max())
    if soil_top > 0.0:
        raise SimulationError(f"direct shear: the dropped soil reaches {soil_top * 1e3:.2f} mm "
                              "above the shear plane; the separator cannot be placed")
    add_separator(sim, cfg)
    _drop(sim, cfg, RESIDUE, cfg.n_residue, cfg.separator + 0.25 * cfg.diameter, say)
    steps_drop = sim.step
    sim.update_material(SOIL, local_damping=cfg.local_damping)
    sim.update_material(RESIDUE, local_damping=cfg.local_damping)
    _set_damping(sim, 0.0)
    _close_gap(sim, cfg)
    # No rest here: every pressure's consolidation servos the soil from this state and
    # settles it at its own normal stress, which a rest now would only do twice.
    sim.sort_balls()
    res = sim.balls.material == sim.material_index(RESIDUE)
    top = float((sim.balls.pos[res, 2] + sim.balls.radius[res]).max())
    add_top_disk(sim, cfg, top + 0.1 * cfg.diameter)
    info = {"specimen_key": cfg.specimen_key(), "drop_steps": steps_drop, "steps": sim.step,
            **bed_state(sim, cfg), "unbalanced_ratio": sim.unbalanced_ratio("mean"),
            "wall_s": time.perf_counter() - t0, "version": __version__, "git": git_info(),
            "reused": False}
    say(f"beds ready: soil surface {info['soil_surface_m'] * 1e3:.2f} mm, residue surface "
        f"{info['residue_surface_m'] * 1e3:.2f} mm ({info['wall_s']:.0f} s)")
    return sim, info


# ============================================================================ one pressure
def assign_microparameters(sim: Simulation, cfg: DirectShearConfig) -> None:
    """Paper 4.2.3: soil Table 5, residue ``k``, ``mu`` (Table 6); damping local 0.7 only.

    The soil-residue contacts inherit (harmonic stiffness, minimum friction: Table 7).
    A particle-wall contact gets the particle's own stiffness (as against an identical
    particle); friction 1 on the covers, ``side_friction`` on the cylinders and lips.
    """
    soil = cfg.soil_material()
    sim.update_material(SOIL, kn=soil.kn, ks=soil.ks, mu=soil.mu,
                        rolling_friction=soil.rolling_friction, local_damping=cfg.local_damping)
    sim.update_material(RESIDUE, kn=cfg.k, ks=cfg.k, mu=cfg.mu, rolling_friction=cfg.mu_roll,
                        local_damping=cfg.local_damping)
    _set_damping(sim, 0.0)
    set_interface(sim, cfg, True)
    for mat, (kn, ks) in ((SOIL, (soil.kn, soil.ks)), (RESIDUE, (cfg.k, cfg.k))):
        sim.set_pair_properties(mat, COVER, kn=kn, ks=ks, mu=cfg.cover_friction)
        sim.set_pair_properties(mat, SIDE, kn=kn, ks=ks, mu=cfg.side_friction)


def set_interface(sim: Simulation, cfg: DirectShearConfig, on: bool) -> None:
    """Soil-residue contacts by inheritance (``on``), or without stiffness and friction.

    While the separator is in, a soil and a residue particle pressed onto its two faces
    overlap it (up to about a tenth of a diameter under load) and so each other: the
    residue's load would reach the bonded soil through the plate. The contacts are
    therefore switched off (a stiffness a billionth of the inherited one, friction 0)
    until the separator is removed; then the particles on either side take over its
    load from each other at once, without the unloading a plate of finite thickness
    causes (the bonds, installed stress-free at the normal stress, break when the soil
    is unloaded by more than a few per cent: docs/direct_shear.md).
    """
    from agridem.engine.materials import Material, inherit

    p = inherit(Material(RESIDUE, kn=cfg.k, ks=cfg.k, mu=cfg.mu), cfg.soil_material())
    scale = 1.0 if on else 1e-9
    sim.set_pair_properties(SOIL, RESIDUE, kn=p.kn * scale, ks=p.ks * scale,
                            mu=p.mu if on else 0.0)


def _inertial_density(sim: Simulation) -> float:
    """The densest material's inertial particle density (the inertial number's worst case)."""
    b = sim.balls
    volume = 4.0 / 3.0 * math.pi * b.radius ** 3
    return float(((1.0 / b.inv_mass) / volume).max())


def _hold(sim: Simulation, cfg: DirectShearConfig, servo, stress: float, stage: str,
          progress: Progress | None, min_windows: int = 1, rest: bool = True) -> dict:
    """Cycle in windows until the servo's disk no longer moves (the settle criterion).

    ``rest=False``: the stress and the disk only (no unbalanced-ratio condition).
    """
    wall = servo.wall
    z_prev = float(wall.center[2])
    start = sim.step
    sums = {"s": 0.0, "n": 0}

    def sample(s):
        sums["s"] += servo.stress
        sums["n"] += 1

    windows = 0
    with sim.attached(Sampler(sample, every=cfg.sample_every, name=f"dst-{stage}")):
        while sim.step - start < cfg.max_compress_steps:
            sums.update(s=0.0, n=0)
            sim.run(cfg.settle_window)
            windows += 1
            z = float(wall.center[2])
            moved = abs(z - z_prev) / cfg.diameter
            z_prev = z
            sig = sums["s"] / max(sums["n"], 1)
            if progress is not None:
                progress(stage, min(1.0, sig / stress))
            if (windows >= min_windows and moved < cfg.settle_tolerance
                    and abs(sig / stress - 1.0) < cfg.stress_tolerance
                    and (not rest or sim.unbalanced_ratio("mean") < cfg.equilibrium_ratio)):
                return {"steps": sim.step - start, "settled": True, "stress_pa": sig}
    warnings.warn(f"direct shear: {stage} at {stress:g} Pa did not settle within "
                  f"{cfg.max_compress_steps} steps; going on", RuntimeWarning, stacklevel=3)
    return {"steps": sim.step - start, "settled": False, "stress_pa": servo.stress}


def consolidate(sim: Simulation, cfg: DirectShearConfig, stress: float,
                progress: Progress | None = None) -> dict:
    """Paper 4.2.4 up to the shearing: soil servo and bonding, residue servo, separator out.

    Returns the stage diagnostics (steps, bonds, the disks' and beds' vertical
    displacements when the separator is removed). The top disk's servo stays on.
    """
    bottom, top = sim.wall("bottom"), sim.wall("top")
    set_interface(sim, cfg, False)
    rho = _inertial_density(sim)
    i_compress = compression_inertial_number(cfg)
    vmax = lambda h: i_compress * (h / cfg.diameter) * math.sqrt(stress / rho)  # noqa: E731
    h_soil = -float(bottom.center[2])
    seat = stress if cfg.bond_stress is None else min(cfg.bond_stress, stress)
    servo = sim.servo(bottom, seat, cfg.area, (0.0, 0.0, 1.0), gain=cfg.servo_gain,
                      max_speed=vmax(h_soil))
    # A seating stress is of the order of the soil's own weight, against which the
    # unbalanced ratio hardly falls below 1e-3: reached and held, not at rest.
    soil_stage = _hold(sim, cfg, servo, seat, "compress soil", progress, rest=seat == stress)
    gap = cfg.bond_gap * 0.5 * cfg.diameter
    n_bonds = sim.bond([SOIL], gap=gap, within_material=True)
    if n_bonds == 0:
        raise SimulationError("direct shear: no soil contact was bonded")
    if seat != stress:
        servo.target_stress = stress
        more = _hold(sim, cfg, servo, stress, "compress soil", progress)
        soil_stage = {**more, "steps": soil_stage["steps"] + more["steps"]}
    bonds_compressed = sim.bond_counts()
    servo.disable()
    sim.remove(servo)
    bottom.stop()
    h_res = float(top.center[2])
    servo = sim.servo(top, stress, cfg.area, (0.0, 0.0, -1.0), gain=cfg.servo_gain,
                      max_speed=vmax(h_res))
    res_stage = _hold(sim, cfg, servo, stress, "compress residue", progress)
    b = sim.balls
    soil = b.material == sim.material_index(SOIL)
    z_before = b.pos[:, 2].copy()
    disks_before = (float(bottom.center[2]), float(top.center[2]))
    remove_separator(sim, cfg)
    set_interface(sim, cfg, True)
    sep_stage = _hold(sim, cfg, servo, stress, "settle", progress, min_windows=2)
    dz = b.pos[:, 2] - z_before
    return {
        "soil_compress_steps": soil_stage["steps"], "residue_compress_steps": res_stage["steps"],
        "settle_steps": sep_stage["steps"],
        "compress_steps": soil_stage["steps"] + res_stage["steps"] + sep_stage["steps"],
        "compress_settled": bool(soil_stage["settled"] and res_stage["settled"]
                                 and sep_stage["settled"]),
        "bonds_installed": n_bonds, "bond_gap_m": gap,
        "bonded_coordination": 2.0 * n_bonds / max(int(soil.sum()), 1),
        "bottom_disk_displacement_m": float(bottom.center[2]) - disks_before[0],
        "top_disk_displacement_m": float(top.center[2]) - disks_before[1],
        "soil_vertical_displacement_m": float(dz[soil].mean()),
        "residue_vertical_displacement_m": float(dz[~soil].mean()),
        "servo_max_speed_m_s": vmax(h_res), **bed_state(sim, cfg),
        "bonds_after_soil_compression": bonds_compressed,
        "bonds_before_shear": sim.bond_counts(),
    }


#: What a shear checkpoint keeps: the stage's constants, then the box loads' sums.
_SHEAR_CONSTANTS = ("speed", "planned", "notes", "hb", "rho", "t0", "step0", "z_top0",
                    "z_bottom0", "x0", "n_before")
_LOAD_SUMS = ("n", "f_right", "f_upper", "f_lower", "f_top", "f_bottom", "dev_max",
              "last_sigma")
def shear(sim: Simulation, cfg: DirectShearConfig, stress: float,
          progress: Progress | None = None, snapshot_dir: Path | None = None, *,
          checkpoint: PressureCheckpoint | None = None, resume: dict | None = None,
          loading: dict | None = None) -> dict:
    """Move the lower half along +x to ``shear_strain``; record the curve and the profile.

    With ``checkpoint`` the stage is saved as it starts (with ``loading``, the
    consolidation's diagnostics) and at the top of its loop when due; ``resume``
    (what such a checkpoint saved, ``sim`` loaded from it) continues it.
    """
    top, bottom = sim.wall("top"), sim.wall("bottom")
    loads = BoxLoads(sim, cfg, stress)
    if resume is None:
        rho = _inertial_density(sim)
        height = float(top.center[2] - bottom.center[2])
        speed, planned, notes = shear_speed_for(cfg, stress, height, rho)
        hb = min(cfg.shear_band_diameters * cfg.diameter, height)
        for name in LOWER_WALLS:
            sim.wall(name).velocity = (speed, 0.0, 0.0)
        cracks = CrackLog()
        cracks(sim)  # bonds broken before the shearing: seen, not counted below
        n_before = len(cracks)
        x0 = sim.balls.pos.copy()
        t0, step0 = sim.time, sim.step
        z_top0, z_bottom0 = float(top.center[2]), float(bottom.center[2])
    else:
        (speed, planned, notes, hb, rho, t0, step0, z_top0, z_bottom0, x0,
         n_before) = (resume[k] for k in _SHEAR_CONSTANTS)
        cracks = restored_crack_log(resume["cracks"])
        restore_object(loads, resume["loads"])
    writer = snapshot_writer(cfg, snapshot_dir)
    records: list[dict] = []
    u_end = cfg.shear_displacement
    next_rec, next_snap = cfg.record_interval, 0.0
    i_max = 0.0
    if resume is not None:
        records, next_rec, next_snap, i_max = (resume[k] for k in ("records", "next_rec",
                                                                   "next_snap", "i_max"))
        if writer is not None:
            writer._series = resume["series"]

    def progress_now() -> dict:
        return {"loading": loading, **{k: values[k] for k in _SHEAR_CONSTANTS},
                "records": records, "next_rec": next_rec, "next_snap": next_snap,
                "i_max": i_max, "loads": object_state(loads, _LOAD_SUMS),
                "cracks": crack_log_state(cracks),
                "series": writer._series if writer is not None else None}

    values = dict(speed=speed, planned=planned, notes=notes, hb=hb, rho=rho, t0=t0, step0=step0,
                  z_top0=z_top0, z_bottom0=z_bottom0, x0=x0, n_before=n_before)
    start = resume is None
    with sim.attached(Sampler(loads, every=cfg.sample_every, name="dst-shear"),
                      Sampler(cracks, every=10 * cfg.sample_every, name="dst-cracks")):
        while True:
            save_at(checkpoint, sim, "shear", progress_now, force=start)
            start = False
            u = speed * (sim.time - t0)
            if writer is not None and u >= next_snap - 1e-12:
                write_snapshot(writer, sim, x0)
                next_snap += u_end / cfg.snapshots
            if u >= next_rec - 1e-9 * cfg.record_interval or u >= u_end * (1 - 1e-9):
                row = {"displacement_m": u, "strain": u / cfg.box_diameter,
                       **loads.means(u), "top_disk_height_m": float(top.center[2]) - z_bottom0,
                       "top_disk_displacement_m": float(top.center[2]) - z_top0,
                       "bottom_disk_height_m": float(bottom.center[2]) - z_bottom0,
                       **_state_row(sim, cfg, speed, hb, rho, loads), "time_s": sim.time - t0,
                       "step": sim.step - step0}
                records.append(row)
                i_max = max(i_max, row["inertial_number"])
                loads.reset()
                next_rec += cfg.record_interval
                if progress is not None:
                    progress("shear", u)
            if u >= u_end * (1 - 1e-9):
                break
            target = min(next_rec, u_end, next_snap if writer is not None else u_end)
            n = int(math.ceil((target - u) / (speed * sim.dt))) if sim.dt > 0 else 1
            if sim.fixed_dt is None:
                n = min(n, sim.dt_interval - sim.step % sim.dt_interval)
            sim.run(max(1, min(n, 20_000)))
    cracks(sim)
    if writer is not None:
        write_snapshot(writer, sim, x0)
    profile, band = displacement_profile(sim, cfg, x0, u_end)
    crack_z = cracks.positions()[n_before:, 2] if len(cracks) > n_before else np.zeros(0)
    return {"records": records, "shear_speed_m_s": speed, "inertial_number_planned": planned,
            "inertial_number_max": i_max, "shear_steps": sim.step - step0, "profile": profile,
            **band, "notes": notes, "escaped_particles": escaped_particles(sim, cfg),
            "servo_sample_max_deviation": loads.dev_max, "crack_heights_m": crack_z.tolist(),
            "bonds": sim.bond_counts()}


def _state_row(sim: Simulation, cfg: DirectShearConfig, speed: float, hb: float, rho: float,
               loads: BoxLoads) -> dict:
    counts = sim.bond_counts()
    sigma = max(loads.last_sigma, 1e-12)
    return {"coordination_number": sim.coordination_number(),
            "bonded_coordination": 2.0 * counts["intact"] / max(cfg.n_soil, 1),
            "bonds_broken": counts["broken_tension"] + counts["broken_shear"],
            "unbalanced_ratio": sim.unbalanced_ratio("mean"),
            "inertial_number": speed / hb * cfg.diameter / math.sqrt(sigma / rho)}


def run_pressure(cfg: DirectShearConfig, stress: float, beds: Path,
                 progress: Progress | None = None, snapshot_dir: Path | None = None,
                 threads: int | None = None,
                 checkpoint: dict | PressureCheckpoint | None = None) -> dict:
    """Load the beds, assign the microparameters, consolidate and shear at ``stress``.

    With ``checkpoint`` (:class:`agridem.lab.resume.PressureCheckpoint` or its spec)
    the shearing is saved as it goes and a saved one is continued, bitwise (a run
    killed during the consolidation starts it again).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    runner.set_threads(threads)
    ck = PressureCheckpoint.from_spec(checkpoint)
    with recording(ck):
        found = ck.load() if ck is not None else None
        resumed_at = None if found is None else found[0].step
        if found is None:
            sim = Simulation.load_checkpoint(beds)
            assign_microparameters(sim, cfg)
            info, saved = consolidate(sim, cfg, stress, progress), None
        else:
            sim, _, saved = found
            info = saved["loading"]
        t1 = time.perf_counter()
        out = shear(sim, cfg, stress, progress, snapshot_dir, checkpoint=ck, resume=saved,
                    loading=info)
        t2 = time.perf_counter()
    rec = out["records"]
    check_records(rec, stress, "the top disk")
    crit, dev = window_and_servo(rec, stress, cfg.critical_window,
                                 0.1 * cfg.shear_displacement)
    return {"normal_stress_target_pa": stress, "records": rec, "critical": crit.as_dict(),
            "servo_max_deviation": dev, "resumed_at_step": resumed_at,
            **job_timings(sim, t0, t1, t2, c0), **info,
            **{k: v for k, v in out.items() if k != "records"}}


def _pressure_task(report, config: dict, stress: float, beds: str, snapshot_dir: str | None,
                   threads: int | None, checkpoint: dict | None = None) -> dict:
    """One pressure as a runner job (module level: the spawned workers import it)."""
    return run_pressure(DirectShearConfig.from_dict(config), stress, Path(beds), report,
                        Path(snapshot_dir) if snapshot_dir else None, threads, checkpoint)


# ============================================================================ whole test
def _make_config(config: DirectShearConfig | None, overrides: dict) -> DirectShearConfig:
    if config is None:
        if overrides.pop("quick", False):
            return quick_config(**overrides)
        return DirectShearConfig(**overrides)
    return dataclasses.replace(config, **overrides) if overrides else config


def run_direct_shear(config: DirectShearConfig | None = None, *, out=None,
                     workers: int | None = None, cache_dir=None, progress: bool = True,
                     log: Log | None = None, vtk: bool = False,
                     checkpoint_every_s: float | None = DEFAULT_EVERY_S,
                     checkpoint_every_steps: int | None = None,
                     **overrides) -> DirectShearResult:
    """Run the virtual direct shear test at every normal stress and fit the envelope.

    ``config`` (or keyword ``overrides`` of :class:`DirectShearConfig`; ``quick=True``
    starts from :func:`quick_config`). The beds are prepared once (or reused from
    ``cache_dir``); the pressures run in ``workers`` processes (default one per
    pressure, at most one per core). With ``out`` every output file is written there,
    and each pressure's shearing is checkpointed every ``checkpoint_every_s`` seconds of
    wall time (or ``checkpoint_every_steps`` steps; both None: never): the same call
    again continues a killed run bitwise and reuses the pressures it finished
    (:mod:`agridem.lab.resume`).
    """
    t_start = time.perf_counter()
    cfg = _make_config(config, dict(overrides)).resolved()
    say = log or (lambda s: None)
    n = len(cfg.pressures)
    workers = runner.check_workers(workers, n)
    workers = runner.spawn_guard(workers, "run_direct_shear", say)
    threads = cfg.threads or runner.default_threads(cfg.n_particles, min(workers, n))
    out_path = runner.prepare_out(out)
    if vtk and out_path is not None and cfg.snapshots == 0:
        cfg = dataclasses.replace(cfg, snapshots=10)
    resume = RunCheckpoints.open(out_path, cfg, checkpoint_every_s, checkpoint_every_steps)
    beds, bed_info = prepare_beds(cfg, cache_dir, log=say,
                                  threads=runner.preparation_threads(cfg.n_particles, cfg.threads))
    say(("reusing" if bed_info.get("reused") else "prepared") + f" beds {beds}")
    results = runner.run_pressures(_pressure_task, cfg, {"beds": str(beds)}, workers=workers,
                                   threads=threads, out_path=out_path, progress=progress,
                                   log=log, label="direct shear", measure="critical",
                                   resume=resume)
    result = runner.finish_run(results, lambda: assemble_result(
        cfg, results, bed_info, time.perf_counter() - t_start, workers, threads, out_path),
        write_outputs, out_path)
    if resume is not None:
        resume.finish()
    return result


#: The direct shear test through the lab-test protocol (:func:`agridem.lab.lab_test`).
DIRECT_SHEAR = TestEntry("dst", DirectShearConfig, quick_config, run_direct_shear,
                         "virtual direct shear test (paper 3.2, 4.2)")
