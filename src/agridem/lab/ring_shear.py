"""Virtual ring shear test (RST) as in the reference paper (sections 3.1 and 4.1).

One call runs the whole procedure for a list of normal stresses and returns the
stress-displacement curves, the residual strengths and the Mohr-Coulomb envelope.
The normal stresses run in worker processes, which import the calling script
again: keep the call under the ``__main__`` guard::

    from agridem.lab.ring_shear import run_ring_shear

    if __name__ == "__main__":
        res = run_ring_shear(material="flax", out="rst_flax")
        res.curves                   # pandas DataFrame, one row per record and pressure
        res.observables["phi_deg"]   # internal friction angle (also res.envelope.phi_deg)

Procedure (each step where it is implemented; parameters in
:class:`~agridem.lab.ring_shear_config.RingShearConfig`):

1. **Vessel** (paper 4.1.1, :func:`agridem.lab.vessels.build_ring_vessel`). An
   annulus between an inner and an outer cylinder (70 and 100 mm, frictionless)
   closed by two serrated triangle-mesh platens with friction 1.
2. **Specimen** (4.1.2, :func:`prepare_specimen`). ``n_particles`` spheres are
   generated at random in a loose cloud above the bottom platen and deposited
   under gravity with a low friction coefficient (the dense-packing trick of the
   paper) until the mean unbalanced-force ratio is below 1e-3. The particle
   density is then set so that the specimen has the measured bulk density (220
   kg/m^3, section 3.1; :func:`specimen_packing`), the specimen is settled again,
   the top platen placed on it, and the state cached (keyed by the specimen's
   parameters): every pressure, and every later run that changes only ``k`` or
   ``mu``, starts from it.
3. **Microparameters** (4.1.3, :func:`assign_microparameters`). The residue gets
   its ``k`` (kn = ks) and ``mu``; local damping 0.7, viscous damping 0.
4. **Compression** (4.1.4, :func:`compress`). Classic servo (physics.md 6) on the
   top platen to the target normal stress, held until the platen no longer moves.
5. **Shearing** (:func:`shear`). The bottom platen and both cylinders spin about
   the axis at a constant angular velocity (clockwise seen from above); the top
   platen stays servo-controlled vertically and does not rotate. The torque of the
   particles on the top platen gives ``tau = 3 T / (2 pi (Ro^3 - Ri^3))``
   (physics.md 8.1); the shear displacement is ``Omega t r_m``; the angular
   velocity follows from the inertial number (physics.md 4.5).
6. **Record** (:mod:`agridem.lab.ring_shear_results`). Residual strength = mean
   shear stress over 60-100 mm of displacement, then a least-squares Mohr-Coulomb
   envelope over the normal stresses; summary.json, one CSV per pressure, the
   figures and the manifest.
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
from agridem.engine.generate import Annulus, random_positions
from agridem.engine.operations import Sampler
from agridem.engine.simulation import Simulation
from agridem.errors import SimulationError
from agridem.io.manifest import git_info
from agridem.lab import runner
from agridem.lab.base import TestEntry
from agridem.lab.ring_shear_config import (
    QUICK,
    SPECIMEN_PROCEDURE,
    RingShearConfig,
    inertial_number,
    quick_config,
    shear_rate_for,
    specimen_packing,
)
from agridem.lab.ring_shear_results import (
    PlatenLoads,
    PressureRun,
    RingShearResult,
    RotationTracker,
    assemble_result,
    specimen_commit,
    write_outputs,
)
from agridem.lab.resume import (
    DEFAULT_EVERY_S,
    PressureCheckpoint,
    RunCheckpoints,
    object_state,
    recording,
    restore_object,
    save_at,
)
from agridem.lab.shear_test import (check_records, compression_inertial_number, job_timings,
                                     window_and_servo)
from agridem.lab.specimen import SpecimenCache
from agridem.lab.vessels import (
    PLATEN,
    RESIDUE,
    SIDE,
    add_ring_top_platen,
    build_ring_vessel,
    ring_materials,
    ring_specimen_height,
    ring_walls,
)

__all__ = [
    "RingShearConfig", "RingShearResult", "PressureRun", "quick_config", "QUICK",
    "SPECIMEN_PROCEDURE", "build_vessel", "prepare_specimen", "specimen_packing",
    "assign_microparameters", "compress", "shear", "run_pressure", "run_ring_shear",
    "shear_rate_for", "inertial_number", "write_outputs", "RING_SHEAR", "RESIDUE", "PLATEN",
    "SIDE",
]

Log = Callable[[str], None]

#: Old names of the vessel functions (agridem.lab.vessels).
build_vessel = build_ring_vessel
add_top_platen = add_ring_top_platen


# ============================================================================ specimen
def _solve(sim: Simulation, ratio: float, check_every: int, max_steps: int, say: Log,
           label: str, log_every: int = 20_000) -> bool:
    """``sim.solve`` (mean ratio) with a progress line every ``log_every`` steps."""
    step0 = sim.step
    t0 = time.perf_counter()
    state = {"next": log_every}

    def done(s: Simulation) -> bool:
        r = s.unbalanced_ratio("mean")
        if s.step - step0 >= state["next"]:
            state["next"] += log_every
            say(f"  {label}: step {s.step - step0}, mean unbalanced ratio {r:.3g} "
                f"({time.perf_counter() - t0:.0f} s)")
        return r < ratio

    return sim.run_until(done, check_every, max_steps)


def specimen_cache(cache_dir=None) -> SpecimenCache:
    """The ring shear specimens' cache (``rst_specimen_<hash>.npz``)."""
    return SpecimenCache(cache_dir, prefix="rst_specimen")


def specimen_path(cfg: RingShearConfig, cache_dir=None) -> Path:
    return specimen_cache(cache_dir).path(cfg)


def _deposit(cfg: RingShearConfig, threads: int | None, say: Log) -> tuple[Simulation, float]:
    """The vessel, the loose cloud, the fall at low friction; returns (sim, density used)."""
    sim = Simulation(gravity=(0.0, 0.0, -9.81), density_scale=cfg.density_scale, seed=cfg.seed,
                     threads=threads)
    radius = 0.5 * cfg.diameter
    # Nominal density for the deposition; replaced once the packing is known. Gravity
    # deposition of spheres with linear springs hardly depends on the density (overlaps
    # m g / k are ~1e-6 d), so the packing measured with it holds for the final one.
    rho0 = cfg.particle_density or cfg.bulk_density / 0.6
    for m in ring_materials(cfg, rho0, cfg.deposit_friction):
        sim.add_material(m)
    solid = cfg.n_particles * 4.0 / 3.0 * math.pi * radius ** 3
    cloud_h = solid / (cfg.area * cfg.generation_packing)
    z0 = cfg.ridge_height + 0.25 * cfg.diameter
    z1 = z0 + cloud_h + cfg.diameter
    build_ring_vessel(sim, cfg, z1 + 2 * cfg.diameter)
    region = Annulus((0.0, 0.0), cfg.r_inner, cfg.r_outer, z0, z1)
    pos, rad = random_positions(sim.rng, region, radius, count=cfg.n_particles)
    sim.add_balls(pos, rad, RESIDUE)
    sim.domain = ((-2 * cfg.r_outer, -2 * cfg.r_outer, -0.05),
                  (2 * cfg.r_outer, 2 * cfg.r_outer, z1 + 0.05))
    say(f"depositing {cfg.n_particles} particles (d = {cfg.diameter * 1e3:g} mm, "
        f"mu = {cfg.deposit_friction})")
    # The fall is a dynamic stage: normal dashpots, no local damping (which would hold
    # every falling particle at 0.3 g and settle the loose cloud ten times slower).
    beta = cfg.deposit_damping_ratio
    if beta > 0:
        sim.update_material(RESIDUE, local_damping=0.0)
        for wall_mat in (RESIDUE, PLATEN, SIDE):
            sim.set_pair_properties(RESIDUE, wall_mat, normal_damping_ratio=beta)
    if not _solve(sim, cfg.equilibrium_ratio, 500, 3_000_000, say, "deposition"):
        raise SimulationError("specimen deposition did not reach the equilibrium ratio "
                              f"{cfg.equilibrium_ratio} in 3e6 steps")
    return sim, rho0


def _settle_with_test_damping(sim: Simulation, cfg: RingShearConfig, density: float,
                              rho0: float, say: Log) -> None:
    """Paper 4.1.3's damping (local 0.7, viscous 0) and the final density; at rest again."""
    changes = {"local_damping": cfg.local_damping}
    if density != rho0:
        changes["density"] = density
    sim.update_material(RESIDUE, **changes)
    for wall_mat in (RESIDUE, PLATEN, SIDE):
        sim.set_pair_properties(RESIDUE, wall_mat, normal_damping_ratio=0.0)
    if not _solve(sim, cfg.equilibrium_ratio, 200, 1_000_000, say, "settling"):
        raise SimulationError("specimen settling with the test damping did not reach the "
                              f"equilibrium ratio {cfg.equilibrium_ratio} in 1e6 steps")


def prepare_specimen(cfg: RingShearConfig, cache_dir=None, log: Log | None = None,
                     threads: int | None = None) -> tuple[Path, dict]:
    """Deposit and settle the specimen, or reuse the cached one with the same parameters.

    Returns ``(checkpoint path, info)``; ``info`` (also stored next to the
    checkpoint as JSON) holds the packing, the particle density and the timing.
    Several processes asking at once: one prepares it, the others wait and read it
    (:meth:`SpecimenCache.obtain`).
    """
    cfg = cfg if cfg.k is not None else cfg.resolved()
    say = log or (lambda s: None)
    return specimen_cache(cache_dir).obtain(cfg, lambda: _make_specimen(cfg, threads, say), say)


def _make_specimen(cfg: RingShearConfig, threads: int | None, say: Log) -> tuple[Simulation, dict]:
    """The deposited, settled specimen with its top platen, and its info."""
    t0 = time.perf_counter()
    sim, rho0 = _deposit(cfg, threads, say)
    steps_deposit = sim.step
    packing = specimen_packing(sim.balls.pos, sim.balls.radius, cfg)
    density = cfg.particle_density or packing["particle_density"]
    _settle_with_test_damping(sim, cfg, density, rho0, say)
    packing = specimen_packing(sim.balls.pos, sim.balls.radius, cfg)
    # Deposition reshuffles the balls; numbering them in space again keeps the many
    # shearing cycles fast (engine.ordering).
    sim.sort_balls()
    ztop = float((sim.balls.pos[:, 2] + sim.balls.radius).max())
    add_ring_top_platen(sim, cfg, ztop + cfg.ridge_height + 0.1 * cfg.diameter)
    info = {
        "specimen_key": cfg.specimen_key(),
        "particle_density": density,
        "particle_density_derived": cfg.particle_density is None,
        "bulk_density_target": cfg.bulk_density,
        "bulk_density": float(sim.balls.mass.sum() / packing["specimen_volume_m3"]),
        **packing,
        "deposit_steps": steps_deposit,
        "steps": sim.step,
        "unbalanced_ratio": sim.unbalanced_ratio("mean"),
        "coordination_number": sim.coordination_number(),
        "wall_s": time.perf_counter() - t0,
        "version": __version__,
        # The cache key holds the parameters, not the code: a file reused from another
        # commit's cache is another specimen (equally valid, not bitwise the same).
        "git": git_info(),
        "reused": False,
    }
    say(f"specimen ready: packing {packing['packing_fraction']:.3f}, particle density "
        f"{density:.1f} kg/m^3 ({time.perf_counter() - t0:.0f} s)")
    return sim, info


# ============================================================================ one pressure
def _inertial_density(sim: Simulation) -> float:
    b = sim.balls
    m_inertial = float((1.0 / b.inv_mass).sum())
    volume = float((4.0 / 3.0 * math.pi * b.radius ** 3).sum())
    return m_inertial / volume


def assign_microparameters(sim: Simulation, cfg: RingShearConfig) -> None:
    """Paper 4.1.3: kn = ks = k, mu; local damping 0.7, viscous damping 0 (after packing);
    the rolling friction ``mu_roll`` (physics.md 11) likewise."""
    sim.update_material(RESIDUE, kn=cfg.k, ks=cfg.k, mu=cfg.mu, local_damping=cfg.local_damping,
                        normal_damping_ratio=0.0, shear_damping_ratio=0.0,
                        rolling_friction=cfg.mu_roll)
    for wall_mat in (PLATEN, SIDE):
        sim.update_material(wall_mat, kn=cfg.k, ks=cfg.k)
    sim.set_pair_properties(RESIDUE, PLATEN, mu=cfg.platen_friction)


def compress(sim: Simulation, cfg: RingShearConfig, stress: float,
             progress: Callable[[str, float], None] | None = None, *,
             checkpoint: PressureCheckpoint | None = None, resume: dict | None = None) -> dict:
    """Servo the top platen to ``stress`` and hold it until the platen no longer moves.

    Criterion (checked every ``settle_window`` steps): the platen moved less than
    ``settle_tolerance`` particle diameters over the window, the window-mean
    stress is within ``stress_tolerance`` of the target and the mean
    unbalanced-force ratio is below ``equilibrium_ratio``.
    The servo's speed limit follows physics.md 6:
    ``v_max = I (H/d) sqrt(p/rho')`` (``I``: ``compression_inertial_number``, by default
    ``inertial_number_target``) so that compression, too, is quasi-static.
    With ``checkpoint`` the stage is saved at the top of its loop when due; ``resume``
    (what such a checkpoint saved, ``sim`` loaded from it) continues it.
    """
    walls = ring_walls(sim)
    if resume is None:
        rho = _inertial_density(sim)
        h = ring_specimen_height(cfg, walls)
        vmax = compression_inertial_number(cfg) * (h / cfg.diameter) * math.sqrt(stress / rho)
        servo = sim.servo(walls["top"], stress, cfg.area, (0.0, 0.0, -1.0),
                          gain=cfg.servo_gain, max_speed=vmax)
        step0, z_prev = sim.step, float(walls["top"].center[2])
    else:
        vmax, step0, z_prev = resume["vmax"], resume["step0"], resume["z_prev"]
        servo = sim.servos[walls["top"].name]
    loads = PlatenLoads(cfg, walls, np.array([0.0, 0.0, -1.0]))
    settled = False
    with sim.attached(Sampler(loads, every=cfg.sample_every, name="rst-compress")):
        while sim.step - step0 < cfg.max_compress_steps:
            save_at(checkpoint, sim, "compress",
                    lambda: {"vmax": vmax, "step0": step0, "z_prev": z_prev})
            loads.reset()
            sim.run(cfg.settle_window)
            z = float(walls["top"].center[2])
            sig = loads.means()["normal_stress_pa"]
            moved = abs(z - z_prev) / cfg.diameter
            z_prev = z
            if progress is not None:
                progress("compress", min(1.0, sig / stress))
            if (moved < cfg.settle_tolerance and abs(sig / stress - 1.0) < cfg.stress_tolerance
                    and sim.unbalanced_ratio("mean") < cfg.equilibrium_ratio):
                settled = True
                break
    if not settled:
        warnings.warn(f"ring shear: the top platen did not settle at {stress:g} Pa within "
                      f"{cfg.max_compress_steps} steps; shearing anyway", RuntimeWarning,
                      stacklevel=2)
    return {"compress_steps": sim.step - step0, "compress_settled": settled,
            "servo_max_speed": vmax, "height_after_compression_m": ring_specimen_height(cfg, walls),
            "normal_stress_after_compression_pa": servo.stress}


def _angular_velocity(cfg: RingShearConfig, stress: float, height: float,
                      density: float) -> tuple[float, float, list[str]]:
    """(Omega, planned inertial number, warnings) of the shearing stage."""
    if cfg.shear_speed is not None:
        omega = cfg.shear_speed / cfg.r_mean
    else:
        omega = shear_rate_for(cfg, stress, height, density)
    i_planned = inertial_number(omega, cfg, stress, height, density)
    notes = []
    if i_planned > cfg.inertial_number_limit:
        msg = (f"ring shear at {stress:g} Pa: shear speed {omega * cfg.r_mean:.3g} m/s gives an "
               f"inertial number {i_planned:.2g} > {cfg.inertial_number_limit:g}; the test is "
               "not quasi-static (physics.md 4.5)")
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
        notes.append(msg)
    return omega, i_planned, notes


def _steps_to(sim: Simulation, cfg: RingShearConfig, omega: float, target: float,
              disp: float) -> int:
    """Steps that bring the displacement from ``disp`` to ``target`` (at most 20,000)."""
    n = int(math.ceil((target - disp) / (omega * cfg.r_mean * sim.dt))) if sim.dt > 0 else 1
    if sim.fixed_dt is None:
        # Stop where the automatic timestep is refreshed, so the step count that
        # reaches the target is computed with the dt that runs it.
        n = min(n, sim.dt_interval - sim.step % sim.dt_interval)
    return max(1, min(n, 20_000))


def _record_row(sim: Simulation, cfg: RingShearConfig, walls: dict, loads: PlatenLoads,
                omega: float, rho: float, disp: float, origin: tuple[float, float, int]) -> dict:
    """One CSV row: the window means of the platen loads and the specimen's state."""
    z_bottom, t0, step0 = origin
    row = {"displacement_m": disp, **loads.means()}
    h = ring_specimen_height(cfg, walls)
    row["platen_height_m"] = float(walls["top"].center[2]) - z_bottom
    row["specimen_height_m"] = h
    row["unbalanced_ratio"] = sim.unbalanced_ratio("mean")
    row["coordination_number"] = sim.coordination_number()
    row["inertial_number"] = inertial_number(omega, cfg, row["normal_stress_pa"], h, rho)
    row["time_s"] = sim.time - t0
    row["step"] = sim.step - step0
    return row


#: What a shear checkpoint keeps besides the running values: the stage's constants,
#: the platen loads' sums and the rotation tracker's arrays.
_SHEAR_CONSTANTS = ("rho", "omega", "i_planned", "notes", "origin")
_LOAD_SUMS = ("n", "tau", "tau_bottom", "sigma", "sigma_bottom", "dev_max", "dev_sq", "dev_n")
_TRACKED = ("theta_prev", "dtheta", "start", "next_renumber", "next_snap")


def _tracker_state(tracker: RotationTracker) -> dict:
    state = object_state(tracker, _TRACKED)
    if tracker.writer is not None:  # the snapshots' collections so far
        state["series"] = tracker.writer._series
    return state


def _restore_tracker(tracker: RotationTracker, state: dict) -> None:
    series = state.pop("series", None)
    restore_object(tracker, state)
    if tracker.writer is not None and series is not None:
        tracker.writer._series = series


def shear(sim: Simulation, cfg: RingShearConfig, stress: float,
          progress: Callable[[str, float], None] | None = None,
          snapshot_dir: Path | None = None, *, checkpoint: PressureCheckpoint | None = None,
          resume: dict | None = None, loading: dict | None = None) -> dict:
    """Rotate the bottom platen and cylinders; record the stress-displacement curve.

    Returns a dict with ``records`` (list of row dicts), the angular velocity,
    the maximum inertial number, and the angular-displacement profile of the
    particles over the residual window (``profile``) with the layer slips.
    With ``checkpoint`` the stage is saved as it starts (with ``loading``, the
    compression's diagnostics) and then at the top of its loop when due; ``resume``
    (what such a checkpoint saved, ``sim`` loaded from it) continues it.
    """
    walls = ring_walls(sim)
    # Clockwise seen from above (paper 4.1.4): spin along -z.
    shear_dir = np.array([0.0, 0.0, -1.0])
    if resume is None:
        rho = _inertial_density(sim)
        omega, i_planned, notes = _angular_velocity(cfg, stress,
                                                    ring_specimen_height(cfg, walls), rho)
        for name in ("bottom", "inner", "outer"):
            walls[name].spin = omega * shear_dir
        walls["top"].spin = (0.0, 0.0, 0.0)
        origin = (float(walls["bottom"].center[2]), sim.time, sim.step)
    else:
        rho, omega, i_planned, notes, origin = (resume[k] for k in _SHEAR_CONSTANTS)
    loads = PlatenLoads(cfg, walls, shear_dir, stress)
    tracker = RotationTracker(sim, cfg, walls, snapshot_dir)
    records: list[dict] = []
    next_rec = cfg.record_interval
    i_max = 0.0
    loads.reset()
    if resume is not None:
        records, next_rec, i_max = resume["records"], resume["next_rec"], resume["i_max"]
        restore_object(loads, resume["loads"])
        _restore_tracker(tracker, resume["tracker"])

    def progress_now() -> dict:
        return {"loading": loading, "rho": rho, "omega": omega, "i_planned": i_planned,
                "notes": notes, "origin": origin, "records": records, "next_rec": next_rec,
                "i_max": i_max, "loads": object_state(loads, _LOAD_SUMS),
                "tracker": _tracker_state(tracker)}

    start = resume is None
    with sim.attached(Sampler(loads, every=cfg.sample_every, name="rst-shear")):
        while True:
            save_at(checkpoint, sim, "shear", progress_now, force=start)
            start = False
            disp = omega * (sim.time - origin[1]) * cfg.r_mean
            tracker.snapshot_if_due(sim, disp)
            if disp >= next_rec - 1e-9 * cfg.record_interval or disp >= cfg.shear_displacement:
                tracker.update(sim, disp)
                row = _record_row(sim, cfg, walls, loads, omega, rho, disp, origin)
                records.append(row)
                i_max = max(i_max, row["inertial_number"])
                loads.reset()
                next_rec += cfg.record_interval
                if progress is not None:
                    progress("shear", disp)
            if disp >= cfg.shear_displacement * (1 - 1e-9):
                break
            target = tracker.before_next_snapshot(min(next_rec, cfg.shear_displacement))
            sim.run(_steps_to(sim, cfg, omega, target, disp))
    tracker.final_snapshot(sim)
    profile, slip = tracker.profile(sim, omega)
    return {"records": records, "omega_rad_s": omega, "shear_speed_m_s": omega * cfg.r_mean,
            "inertial_number_planned": i_planned, "inertial_number_max": i_max,
            "shear_steps": sim.step - origin[2], "profile": profile, **slip, "notes": notes,
            "servo_sample_max_deviation": loads.dev_max,
            "servo_sample_rms_deviation": math.sqrt(loads.dev_sq / max(loads.dev_n, 1))}


def run_pressure(cfg: RingShearConfig, stress: float, specimen: Path,
                 progress: Callable[[str, float], None] | None = None,
                 snapshot_dir: Path | None = None, threads: int | None = None,
                 checkpoint: dict | PressureCheckpoint | None = None) -> dict:
    """Load the prepared specimen, assign the microparameters, compress and shear at ``stress``.

    Returns a plain dict (picklable; the process pool sends it back) with the
    curve records, the residual strength and the run's diagnostics. With
    ``checkpoint`` (:class:`agridem.lab.resume.PressureCheckpoint` or its spec) the
    stages are saved as they go and a saved one is continued, bitwise.
    """
    cfg = cfg if cfg.k is not None else cfg.resolved()
    t0 = time.perf_counter()
    c0 = time.process_time()
    runner.set_threads(threads)
    ck = PressureCheckpoint.from_spec(checkpoint)
    with recording(ck):
        found = ck.load() if ck is not None else None
        resumed_at = None if found is None else found[0].step
        if found is None:
            sim = Simulation.load_checkpoint(specimen)
            assign_microparameters(sim, cfg)
            stage, saved = "compress", None
        else:
            sim, stage, saved = found
        if stage == "compress":
            info, saved = compress(sim, cfg, stress, progress, checkpoint=ck, resume=saved), None
        else:
            info = saved["loading"]
        t1 = time.perf_counter()
        out = shear(sim, cfg, stress, progress, snapshot_dir, checkpoint=ck, resume=saved,
                    loading=info)
        t2 = time.perf_counter()
    rec = out["records"]
    check_records(rec, stress, "the top platen")
    lo, hi = cfg.residual_window
    res, dev = window_and_servo(rec, stress, (lo, min(hi, cfg.shear_displacement)),
                                min(cfg.record_interval * 2, 0.1 * cfg.shear_displacement))
    return {
        "normal_stress_target_pa": stress,
        "records": rec,
        "residual": res.as_dict(),
        "servo_max_deviation": dev,
        "resumed_at_step": resumed_at,
        **job_timings(sim, t0, t1, t2, c0),
        "particle_density": float(sim.materials[sim.material_index(RESIDUE)].density),
        **info,
        **{k: v for k, v in out.items() if k != "records"},
    }


def _pressure_task(report, config: dict, stress: float, specimen: str,
                   snapshot_dir: str | None, threads: int | None,
                   checkpoint: dict | None = None) -> dict:
    """One pressure as a runner job (module level: the spawned workers import it)."""
    return run_pressure(RingShearConfig.from_dict(config), stress, Path(specimen), report,
                        Path(snapshot_dir) if snapshot_dir else None, threads, checkpoint)


# ============================================================================ whole test
def _make_config(config: RingShearConfig | None, overrides: dict) -> RingShearConfig:
    if config is None:
        if overrides.get("quick"):
            return quick_config(**{k: v for k, v in overrides.items() if k != "quick"})
        return RingShearConfig(**overrides)
    return dataclasses.replace(config, **overrides) if overrides else config


def run_ring_shear(config: RingShearConfig | None = None, *, out=None, workers: int | None = None,
                   cache_dir=None, progress: bool = True, log: Log | None = None,
                   vtk: bool = False, checkpoint_every_s: float | None = DEFAULT_EVERY_S,
                   checkpoint_every_steps: int | None = None, **overrides) -> RingShearResult:
    """Run the virtual ring shear test at every normal stress and fit the envelope.

    ``config`` (or keyword ``overrides`` of :class:`RingShearConfig`; ``quick=True``
    starts from :func:`quick_config`). The specimen is prepared once (or reused
    from ``cache_dir``); the pressures run concurrently in ``workers`` processes
    (default: one per pressure, at most one per core; see :mod:`agridem.lab.runner`
    for the cores and for a script without the ``__main__`` guard). With ``out``
    every output file is written there (see :func:`write_outputs`), and each pressure
    is checkpointed every ``checkpoint_every_s`` seconds of wall time (or
    ``checkpoint_every_steps`` steps; both None: never): the same call again continues
    a killed run bitwise and reuses the pressures it finished (:mod:`agridem.lab.resume`).
    """
    t_start = time.perf_counter()
    cfg = _make_config(config, overrides).resolved()
    say = log or (lambda s: None)
    n = len(cfg.pressures)
    workers = runner.check_workers(workers, n)
    workers = runner.spawn_guard(workers, "run_ring_shear", say)
    threads = cfg.threads or runner.default_threads(cfg.n_particles, min(workers, n))
    out_path = runner.prepare_out(out)
    if vtk and out_path is not None and cfg.snapshots == 0:
        cfg = dataclasses.replace(cfg, snapshots=20)
    resume = RunCheckpoints.open(out_path, cfg, checkpoint_every_s, checkpoint_every_steps)
    spec_path, spec_info = prepare_specimen(
        cfg, cache_dir, log=say, threads=runner.preparation_threads(cfg.n_particles, cfg.threads))
    made_by = specimen_commit(spec_info)
    say(("reusing" if spec_info.get("reused") else "prepared") + f" specimen {spec_path}"
        + (f" (prepared by commit {made_by[:10]})" if made_by else ""))
    results = runner.run_pressures(_pressure_task, cfg, {"specimen": str(spec_path)},
                                   workers=workers, threads=threads, out_path=out_path,
                                   progress=progress, log=log, label="ring shear", measure="residual",
                                   resume=resume)
    result = runner.finish_run(results, lambda: assemble_result(
        cfg, results, spec_info, time.perf_counter() - t_start, workers, threads, out_path),
        write_outputs, out_path)
    if resume is not None:
        resume.finish()
    return result


#: The ring shear test through the lab-test protocol (:func:`agridem.lab.lab_test`).
RING_SHEAR = TestEntry("rst", RingShearConfig, quick_config, run_ring_shear,
                       "virtual ring shear test (paper 3.1, 4.1)")
