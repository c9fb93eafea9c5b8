"""Virtual unconfined compression test (UCS) on a bonded soil specimen.

The first use of the parallel-bond model: a cylinder of bonded balls is compressed
between two platens until it fails::

    from agridem.lab.ucs import run_ucs
    res = run_ucs("sandy-loam", n_particles=3000, out="ucs_out")
    res.observables["ucs_pa"], res.observables["youngs_modulus_pa"]

Procedure (the usual PFC bonded-specimen genesis, [P&C04] section 3; choices marked):

1. **Mould** (:func:`build_model`, :func:`agridem.lab.vessels.build_mould`). A frictionless rigid cylinder (the mould) between a
   bottom platen and a top platen (rigid planes, friction ``platen_friction``). The
   mould is sized so that ``n_particles`` balls at a packing of about 0.6 make a
   specimen of height ``aspect_ratio`` x diameter.
2. **Specimen** (:func:`prepare_specimen`). Balls of the paper's 2 mm diameter
   (section 4.2.2) are placed at random, without overlaps, in the mould at a packing
   of 0.3 and compacted by the servo-controlled top platen to ``compaction_stress``
   with a low friction coefficient (``compaction_friction``: the paper's
   dense-packing trick), then cycled at the material's own friction until at rest.
   *Choice:* no gravity in the UCS. The self weight of a 5 cm specimen (about 0.7 kPa
   at its base) is comparable to the compaction stress and a few per cent of the
   strength; a laboratory UCS does not measure it either.
3. **Bonding** (:func:`bond_specimen`). Every soil-soil contact with gap
   ``<= bond_gap`` (x mean radius) is bonded stress-free (PFC ``contact method bond``,
   :meth:`~agridem.engine.simulation.Simulation.bond`), with both bond strengths
   multiplied by ``bond_strength_scale``. The mould is then removed and the top platen
   servo-unloaded to a small ``seating_stress``; the bonds take up the locked-in
   contact forces, which stay small because the compaction stress is about 2 % of the
   bond strength (*choice*, as [P&C04] install bonds at a low isotropic stress).
4. **Compression** (:func:`compress`). Both platens approach each other at a constant
   speed, ``strain_rate`` x height. *Quasi-static rate:* the strain rate is chosen so
   that the inertial number ``I = strain_rate d / sqrt(sigma / rho)`` at the bond
   strength ``sigma = pb_ten`` is ``inertial_number`` (2.5e-5; physics.md 4.5 asks for
   < 1e-3); the peak stress is lower than ``pb_ten``, so ``I`` there is about 5e-5 (it is
   reported). The inertial number alone is not enough for a specimen: the time to the
   peak must also span many elastic wave transits (here about 20; at a four times higher
   rate the rising branch shows the steps of a wave bouncing between the platens), and
   the platens start smoothly (speed ramped over ``ramp_strain``) so as not to launch
   such a wave. Axial stress = mean of the two platen forces / initial cross-section;
   strain = platen approach / initial height. The run stops once the stress has fallen
   below ``stop_fraction`` of the peak, or at ``max_strain``.
5. **Results** (:func:`analyse`, :mod:`agridem.analysis.localisation`). Peak stress and
   strain, Young's modulus (least-squares
   slope of the pre-peak curve between 10 % and 50 % of the peak), bond breakages by
   mode over strain, and where the bonds broke: the post-peak crack positions are
   searched for the planar band three diameters wide that holds most of them
   (:func:`shear_band`); ``localisation_index`` compares that share with what the same
   search finds in as many randomly drawn particle centres (about 1: spread out;
   clearly above 1: a band).

Outputs in ``out``: ``ucs_curve.csv`` (strain, stress, broken bonds), ``cracks.csv``
(where and when every bond broke), ``summary.json`` and ``ucs.png``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agridem._version import __version__
from agridem.analysis.localisation import shear_band, youngs_modulus
from agridem.engine.bonding import CrackLog
from agridem.engine.contact import BROKEN_TENSION
from agridem.engine.generate import Cylinder, random_positions
from agridem.engine.materials import Material
from agridem.engine.operations import Sampler
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError, SimulationError
from agridem.lab.base import InvalidField, LabConfig, LabResult, TestEntry, check_field, whole
from agridem.lab.runner import prepare_out, write_columns_csv
from agridem.lab.specimen import SpecimenCache, servo_compact, temporary_material
from agridem.lab.vessels import MOULD, SOIL, build_mould, mould_geometry
from agridem.presets import get_paper_material

__all__ = ["UCSConfig", "UCSResult", "UCS", "analyse", "bond_specimen", "build_model",
           "compress", "prepare_specimen", "quick_config", "run_ucs", "shear_band",
           "youngs_modulus", "mould_geometry"]

Log = Callable[[str], None]


@dataclass
class UCSConfig(LabConfig):
    """Parameters of a virtual UCS test (SI units; see the module docstring for the why)."""

    material: str = "sandy-loam"
    n_particles: int = 3000
    bond_strength_scale: float = 1.0
    # Rolling friction mu_r of the soil's contacts (physics.md 11; on the linear part of
    # bonded contacts, A-24), assigned after packing: not part of the specimen.
    mu_roll: float = 0.0
    # A user's materials file laid over the paper's (agridem.presets.load_paper_materials).
    materials_file: str | None = None
    radius: float = 1.0e-3  # paper 4.2.2: 2 mm spheres
    aspect_ratio: float = 2.0  # height / diameter
    packing_guess: float = 0.60  # sizes the mould
    insert_packing: float = 0.30  # random insertion (jams above 0.38)
    compaction_stress: float = 500.0  # Pa
    compaction_friction: float = 0.1
    seating_stress: float = 50.0  # Pa
    bond_gap: float = 0.0  # x mean radius; 0 = PFC's default (touching contacts)
    platen_friction: float = 0.5
    inertial_number: float = 2.5e-5  # at the stress pb_ten; about 5e-5 at the peak
    ramp_strain: float = 1.0e-4  # platen speed rises linearly over this strain
    max_strain: float = 0.02
    stop_fraction: float = 0.4
    record_every: int = 10  # steps between curve points
    equilibrium_ratio: float = 1e-3
    density_scale: float = 1.0
    seed: int = 1

    TEST = "ucs"

    def validate(self) -> None:
        """Every field in its accepted range (:class:`~agridem.lab.base.InvalidField`)."""
        def check(name: str, ok: bool, rule: str) -> None:
            check_field("ucs", name, getattr(self, name), ok, rule)

        check("n_particles", whole(self.n_particles) and self.n_particles >= 50,
              "an integer >= 50")
        check("seed", whole(self.seed) and 0 <= self.seed < 2 ** 32, "an integer 0..4294967295")
        check("bond_strength_scale", self.bond_strength_scale > 0, "> 0")
        check("mu_roll", math.isfinite(self.mu_roll) and self.mu_roll >= 0, ">= 0")
        self._check_materials_file()
        check("radius", self.radius > 0, "> 0 m")
        check("aspect_ratio", 0.5 <= self.aspect_ratio <= 4, "0.5..4")
        check("packing_guess", 0.4 < self.packing_guess < 0.74, "0.4..0.74")
        check("insert_packing", 0.05 < self.insert_packing < 0.38, "0.05..0.38")
        check("compaction_stress", self.compaction_stress > 0, "> 0 Pa")
        check("compaction_friction", self.compaction_friction >= 0, ">= 0")
        check("seating_stress", 0 < self.seating_stress < self.compaction_stress,
              "0 < seating_stress < compaction_stress")
        check("bond_gap", 0 <= self.bond_gap < 1, "0..1 mean radii")
        check("platen_friction", self.platen_friction >= 0, ">= 0")
        check("inertial_number", 0 < self.inertial_number <= 1e-2, "0..1e-2")
        check("max_strain", 0 < self.max_strain <= 0.5, "0..0.5")
        check("ramp_strain", 0 <= self.ramp_strain < self.max_strain, "0 <= ramp < max_strain")
        check("stop_fraction", 0 < self.stop_fraction < 1, "0..1")
        check("record_every", whole(self.record_every) and self.record_every >= 1,
              ">= 1 step")
        check("density_scale", self.density_scale >= 1, ">= 1")

    def soil_material(self) -> Material:
        """The soil with its bond strengths scaled (name ``"soil"``)."""
        try:
            pm = get_paper_material(self.material, self.materials_file)
        except ConfigError as exc:
            raise InvalidField("ucs", "material", self.material, str(exc), choice=True) from None
        m = pm.material
        if m.pb_rmul <= 0:
            raise InvalidField("ucs", "material", self.material,
                               "it has no bonds (pb_rmul = 0); the UCS test needs a bonded "
                               "material such as 'sandy-loam'", choice=True)
        return m.replace(name=SOIL, pb_ten=m.pb_ten * self.bond_strength_scale,
                         pb_coh=m.pb_coh * self.bond_strength_scale)

    def specimen_key(self) -> dict[str, Any]:
        """Fields that define the specimen before bonding (not the bond strengths)."""
        keys = ("material", "n_particles", "radius", "aspect_ratio", "packing_guess",
                "insert_packing", "compaction_stress", "compaction_friction",
                "platen_friction", "equilibrium_ratio", "density_scale", "seed")
        return {k: getattr(self, k) for k in keys}


@dataclass
class UCSResult(LabResult):
    """Curve, cracks and summary of one UCS test.

    ``curves``: the stress-strain curve as a DataFrame (``curve``: the same as numpy
    arrays); ``observables``: ``ucs_pa`` (the peak stress), ``strain_at_peak``,
    ``youngs_modulus_pa``, ``broken_bonds_tension``, ``broken_bonds_shear``;
    ``cracks``: step, strain, mode and position of every broken bond.
    """

    curve: dict[str, np.ndarray] = field(default_factory=dict)
    cracks: dict[str, np.ndarray] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)


def quick_config(**overrides) -> UCSConfig:
    """A small UCS (400 balls, about 6 across) for tests and demos."""
    return UCSConfig(**{"n_particles": 400, **overrides})


# ------------------------------------------------------------------------- model
def build_model(cfg: UCSConfig) -> Simulation:
    """Empty model: the soil material and the mould (:func:`agridem.lab.vessels.build_mould`)."""
    sim = Simulation(gravity=(0.0, 0.0, 0.0), density_scale=cfg.density_scale, seed=cfg.seed)
    soil = cfg.soil_material()
    sim.add_material(soil)
    build_mould(sim, cfg, soil)
    return sim


def _area(cfg: UCSConfig) -> float:
    return math.pi * mould_geometry(cfg)[0] ** 2


def prepare_specimen(cfg: UCSConfig, log: Log | None = None) -> Simulation:
    """Random balls in the mould, servo-compacted at low friction, then at rest at full friction.

    The returned simulation is unbonded, still in its mould, with the top platen under
    servo control at ``compaction_stress``. It does not depend on the bond strengths, so
    one specimen (e.g. saved as a checkpoint) serves every ``bond_strength_scale``.
    """
    say = log or (lambda s: None)
    sim = build_model(cfg)
    rm, _, h_insert = mould_geometry(cfg)
    pos, rad = random_positions(sim.rng, Cylinder((0.0, 0.0), rm, 0.0, h_insert), cfg.radius,
                                count=cfg.n_particles)
    sim.add_balls(pos, rad, SOIL)
    area = _area(cfg)
    soil = sim.materials[sim.material_index(SOIL)]
    say(f"compacting {cfg.n_particles} balls (d = {2e3 * cfg.radius:g} mm) to "
        f"{cfg.compaction_stress:g} Pa at mu = {cfg.compaction_friction:g}")
    with temporary_material(sim, SOIL, mu=cfg.compaction_friction):
        # Without gravity a servo would creep: the few balls ahead of the platen resist
        # only by their (damped) inertia, which it reads as stress. So both platens close
        # in at a fixed speed to a packing of 0.55 - below jamming, so nothing is
        # overloaded - and the servo takes over from there.
        _close_platens(sim, cfg, packing=0.55, speed=0.5)
        say(f"  platens closed to a packing of 0.55 ({sim.step} steps); servo")
        r = servo_compact(sim, "top", cfg.compaction_stress, area, (0.0, 0.0, -1.0),
                          tolerance=0.05, ratio=cfg.equilibrium_ratio, max_speed=0.05,
                          check_every=200, max_steps=400_000, average_over=5)
        say(f"  at {r.stress:.4g} Pa, ratio {r.ratio:.2g} ({r.steps} steps)")
    r = servo_compact(sim, "top", cfg.compaction_stress, area, (0.0, 0.0, -1.0), tolerance=0.05,
                      ratio=cfg.equilibrium_ratio, max_speed=0.05, check_every=200,
                      max_steps=400_000, average_over=5)
    say(f"settled at mu = {soil.mu:g}: {r.stress:.4g} Pa, ratio {r.ratio:.2g} ({r.steps} steps)")
    return sim


def _close_platens(sim: Simulation, cfg: UCSConfig, packing: float, speed: float) -> None:
    """Move both platens towards each other at ``speed`` until the mould holds ``packing``."""
    rm = mould_geometry(cfg)[0]
    solid = float((4.0 / 3.0 * math.pi * sim.balls.radius ** 3).sum())
    top, bottom = sim.wall("top"), sim.wall("bottom")
    gap = float(top.center[2] - bottom.center[2])
    target = solid / (packing * math.pi * rm ** 2)
    if gap <= target:
        return
    top.velocity = (0.0, 0.0, -speed)
    bottom.velocity = (0.0, 0.0, speed)
    while gap > target:
        # Chunks of at most a tenth of the remaining travel (the timestep may change).
        steps = max(int(0.1 * (gap - target) / (2.0 * speed * max(sim.dt, 1e-9))), 1)
        sim.run(min(steps, 500))
        gap = float(top.center[2] - bottom.center[2])
    top.stop()
    bottom.stop()


def specimen_state(sim: Simulation, cfg: UCSConfig) -> dict[str, float]:
    """Height, diameter, packing fraction and coordination of the specimen between the platens."""
    rm = mould_geometry(cfg)[0]
    h = float(sim.wall("top").center[2] - sim.wall("bottom").center[2])
    solid = float((4.0 / 3.0 * math.pi * sim.balls.radius ** 3).sum())
    return {"height_m": h, "diameter_m": 2.0 * rm,
            "packing_fraction": solid / (math.pi * rm ** 2 * h),
            "coordination_number": sim.coordination_number(include_walls=False)}


def bond_specimen(sim: Simulation, cfg: UCSConfig, log: Log | None = None) -> int:
    """Bond the compacted specimen, remove the mould, unload to the seating stress.

    Returns the number of bonds installed.
    """
    say = log or (lambda s: None)
    soil = cfg.soil_material()
    # The specimen may come from a checkpoint made with other bond strengths.
    sim.update_material(SOIL, pb_ten=soil.pb_ten, pb_coh=soil.pb_coh,
                        rolling_friction=cfg.mu_roll)
    gap = cfg.bond_gap * float(sim.balls.radius.mean())
    n_bonds = sim.bond([SOIL], gap=gap, within_material=True)
    if n_bonds == 0:
        raise SimulationError("ucs: no contact was bonded; is the specimen compacted?")
    say(f"{n_bonds} bonds installed (bonded coordination {2 * n_bonds / sim.n_balls:.2f})")
    # Remove the mould: slide it along its axis well clear of the specimen.
    _, _, h_insert = mould_geometry(cfg)
    sim.wall(MOULD).translate((0.0, 0.0, 4.0 * h_insert))
    servo_compact(sim, "top", cfg.seating_stress, _area(cfg), (0.0, 0.0, -1.0),
                  tolerance=0.1, ratio=cfg.equilibrium_ratio, max_speed=0.01,
                  check_every=200, max_steps=400_000, keep_servo=False, average_over=5)
    return n_bonds


def strain_rate_for(cfg: UCSConfig) -> float:
    """Strain rate (1/s) that gives ``cfg.inertial_number`` at the bond tensile strength."""
    soil = cfg.soil_material()
    rho = soil.density * cfg.density_scale
    return cfg.inertial_number * math.sqrt(soil.pb_ten / rho) / (2.0 * cfg.radius)


def compress(sim: Simulation, cfg: UCSConfig, log: Log | None = None,
             cracks: CrackLog | None = None) -> dict[str, np.ndarray]:
    """Move both platens together at the quasi-static strain rate; record the curve."""
    say = log or (lambda s: None)
    top, bottom = sim.wall("top"), sim.wall("bottom")
    area = _area(cfg)
    h0 = float(top.center[2] - bottom.center[2])
    rate = strain_rate_for(cfg)
    v = 0.5 * rate * h0

    def set_speed(strain: float) -> None:
        f = 1.0 if cfg.ramp_strain <= 0 else min(1.0, max(strain / cfg.ramp_strain, 0.05))
        top.velocity = (0.0, 0.0, -f * v)
        bottom.velocity = (0.0, 0.0, f * v)

    set_speed(0.0)
    rows: dict[str, list[float]] = {k: [] for k in (
        "step", "time_s", "axial_strain", "axial_stress_pa", "top_stress_pa",
        "bottom_stress_pa", "broken_tension", "broken_shear", "intact_bonds")}
    peak = 0.0
    say(f"compressing at strain rate {rate:.3g} 1/s (platens at {v * 1e3:.3g} mm/s each)")

    def record() -> tuple[float, float]:
        h = float(top.center[2] - bottom.center[2])
        s_top = top.normal_stress(area, (0.0, 0.0, -1.0))
        s_bot = bottom.normal_stress(area, (0.0, 0.0, 1.0))
        counts = sim.bond_counts()
        strain, stress = (h0 - h) / h0, 0.5 * (s_top + s_bot)
        for key, value in (("step", sim.step), ("time_s", sim.time), ("axial_strain", strain),
                           ("axial_stress_pa", stress), ("top_stress_pa", s_top),
                           ("bottom_stress_pa", s_bot),
                           ("broken_tension", counts["broken_tension"]),
                           ("broken_shear", counts["broken_shear"]),
                           ("intact_bonds", counts["intact"])):
            rows[key].append(value)
        return strain, stress

    record()
    next_report = 0.005
    crack_sampler = (Sampler(cracks, every=cfg.record_every, name="cracks")
                     if cracks is not None else None)
    with sim.attached(crack_sampler):
        while True:
            sim.run(cfg.record_every)
            strain, stress = record()
            set_speed(strain)
            if stress > peak:
                peak, strain_peak = stress, strain
            if strain >= next_report:
                say(f"  strain {100 * strain:5.2f} %  stress {stress / 1e3:8.3f} kPa  "
                    f"broken {rows['broken_tension'][-1]} T / {rows['broken_shear'][-1]} S")
                next_report += 0.005
            if strain >= cfg.max_strain:
                break
            if peak > 0 and strain > 1.2 * strain_peak and stress < cfg.stop_fraction * peak:
                break
        top.stop()
        bottom.stop()
        if cracks is not None:
            cracks(sim)
    return {k: np.asarray(v) for k, v in rows.items()}


def analyse(curve: dict[str, np.ndarray], cracks: dict[str, np.ndarray], sim: Simulation,
            cfg: UCSConfig) -> dict[str, Any]:
    """Peak, modulus, breakage counts and crack localisation of one test."""
    strain, stress = curve["axial_strain"], curve["axial_stress_pa"]
    k = int(np.argmax(stress))
    peak, eps_peak = float(stress[k]), float(strain[k])
    rate = strain_rate_for(cfg)
    rho = cfg.soil_material().density * cfg.density_scale
    out: dict[str, Any] = {
        "peak_stress_pa": peak,
        "strain_at_peak": eps_peak,
        "youngs_modulus_pa": youngs_modulus(strain, stress),
        "final_stress_pa": float(stress[-1]),
        "final_strain": float(strain[-1]),
        "broken_bonds_tension": int(curve["broken_tension"][-1]),
        "broken_bonds_shear": int(curve["broken_shear"][-1]),
        "broken_bonds_at_peak": int(curve["broken_tension"][k] + curve["broken_shear"][k]),
        "strain_rate_per_s": rate,
        "inertial_number_at_peak": rate * 2.0 * cfg.radius / math.sqrt(peak / rho)
        if peak > 0 else math.nan,
    }
    # Localisation of the cracks that formed after the peak (the failure process).
    pts = cracks["position"]
    post = cracks["axial_strain"] >= eps_peak
    h = float(sim.wall("top").center[2] - sim.wall("bottom").center[2])
    centre = np.array([0.0, 0.0, float(sim.wall("bottom").center[2]) + 0.5 * h])
    # A band three particle diameters wide: the usual thickness of a shear band in a
    # bonded-particle specimen is a few diameters.
    band = shear_band(pts[post], sim.balls.pos, 3.0 * 2.0 * cfg.radius, centre)
    out["localisation_index"] = band.pop("localisation_index")
    out.update({f"post_peak_{k}": v for k, v in band.items()})
    out["post_peak_cracks"] = int(post.sum())
    return out


# ------------------------------------------------------------------------- output
def write_outputs(out: Path, cfg: UCSConfig, summary: dict, curve: dict,
                  cracks: dict) -> dict[str, str]:
    """``ucs_curve.csv``, ``cracks.csv``, ``summary.json`` and ``ucs.png`` in ``out``."""
    from agridem.analysis.plots import plot_ucs

    write_columns_csv(out / "ucs_curve.csv", curve)
    p = cracks["position"]
    write_columns_csv(out / "cracks.csv", {"step": cracks["step"],
                                           "axial_strain": cracks["axial_strain"],
                                           "mode": np.where(cracks["mode"] == BROKEN_TENSION,
                                                            1, 2),
                                           "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]})
    summary_path = out / "summary.json"
    summary_path.write_text(json.dumps({**summary, "config": dataclasses.asdict(cfg)},
                                       indent=2, default=float))
    plot_ucs(out / "ucs.png", curve, cracks, summary, cfg.material, cfg.bond_strength_scale)
    return {"curve": str(out / "ucs_curve.csv"), "cracks": str(out / "cracks.csv"),
            "summary": str(summary_path), "plot": str(out / "ucs.png")}


# ------------------------------------------------------------------------- driver
def _specimen(cfg: UCSConfig, specimen, cache_dir, say: Log) -> tuple[Simulation, bool]:
    """The compacted specimen: given, cached, or prepared here (then True)."""
    if isinstance(specimen, Simulation):
        return specimen, False
    if specimen is not None:
        return Simulation.load_checkpoint(specimen), False
    if cache_dir is None:
        return prepare_specimen(cfg, say), True
    # obtain(): one process prepares a specimen that several want at once, and a
    # damaged cached file is reported and prepared again.
    path, info = SpecimenCache(cache_dir, prefix="ucs_specimen").obtain(
        cfg, lambda: (prepare_specimen(cfg, say),
                      {"specimen_key": cfg.specimen_key(), "version": __version__}), say)
    return Simulation.load_checkpoint(path), not info.get("reused")


def _test_summary(cfg: UCSConfig, sim: Simulation, n_bonds: int, state: dict,
                  state_bonded: dict, prepared_here: bool) -> dict[str, Any]:
    return {
        "material": cfg.material,
        "bond_strength_scale": cfg.bond_strength_scale,
        "mu_roll": cfg.mu_roll,
        "n_particles": sim.n_balls,
        "n_bonds": n_bonds,
        "bonded_coordination_number": 2.0 * n_bonds / sim.n_balls,
        "particle_radius_m": cfg.radius,
        "specimen_height_m": state_bonded["height_m"],
        "specimen_diameter_m": state["diameter_m"],
        "packing_fraction": state["packing_fraction"],
        "coordination_number_before_bonding": state["coordination_number"],
        "compaction_stress_pa": cfg.compaction_stress,
        "seating_stress_pa": cfg.seating_stress,
        "density_scale": cfg.density_scale,
        "gravity": False,
        "specimen_prepared_here": prepared_here,  # else wall_s excludes the preparation
        "seed": cfg.seed,
    }


def run_ucs(material: str = "sandy-loam", n_particles: int = 3000,
            bond_strength_scale: float = 1.0, out: str | Path | None = None, seed: int = 1,
            *, config: UCSConfig | None = None, specimen: Simulation | str | Path | None = None,
            cache_dir=None, log: Log | None = None, out_dir=None) -> UCSResult:
    """Run the whole test; write the outputs to ``out`` when given.

    ``config`` overrides every parameter (then ``material``, ``n_particles``,
    ``bond_strength_scale`` and ``seed`` are ignored). ``specimen`` is an already compacted
    specimen from :func:`prepare_specimen` (a simulation or a checkpoint path) made with the
    same :meth:`UCSConfig.specimen_key`; it saves the preparation when several bond
    strengths are tested on one specimen (a simulation passed in is modified). With
    ``cache_dir`` the compacted specimen is kept there and reused. ``out_dir`` is the old
    name of ``out`` (deprecated).
    """
    if out_dir is not None:
        warnings.warn("run_ucs(out_dir=...) is deprecated; use out=...", DeprecationWarning,
                      stacklevel=2)
        out = out if out is not None else out_dir
    cfg = config or UCSConfig(material=material, n_particles=n_particles,
                              bond_strength_scale=bond_strength_scale, seed=seed)
    cfg.validate()
    out_path = prepare_out(out)
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    sim, prepared_here = _specimen(cfg, specimen, cache_dir, say)
    if sim.n_balls != cfg.n_particles:
        raise ConfigError(f"ucs: the specimen has {sim.n_balls} balls, the configuration "
                          f"{cfg.n_particles}; prepare it with the same configuration")
    t_prep = time.perf_counter() - t0
    steps_prep = sim.step
    state = specimen_state(sim, cfg)
    n_bonds = bond_specimen(sim, cfg, say)
    state_bonded = specimen_state(sim, cfg)
    log_cracks = CrackLog()
    steps0 = sim.step
    t1 = time.perf_counter()
    curve = compress(sim, cfg, say, log_cracks)
    t_load = time.perf_counter() - t1
    strain_of = np.interp(np.asarray(log_cracks.step, float), curve["step"], curve["axial_strain"])
    cracks = {"step": np.asarray(log_cracks.step, np.int64), "axial_strain": strain_of,
              "mode": log_cracks.modes(), "position": log_cracks.positions()}
    summary = _test_summary(cfg, sim, n_bonds, state, state_bonded, prepared_here)
    summary.update(analyse(curve, cracks, sim, cfg))
    summary.update({
        "steps_preparation": steps_prep,
        "steps_loading": sim.step - steps0,
        "timestep_s": sim.dt,
        "wall_s": time.perf_counter() - t0,
        "wall_s_preparation": t_prep,
        "wall_s_loading": t_load,
        "version": __version__,
    })
    files = write_outputs(out_path, cfg, summary, curve, cracks) if out_path is not None else {}
    say(f"peak {summary['peak_stress_pa'] / 1e3:.3f} kPa at {100 * summary['strain_at_peak']:.2f} "
        f"% strain, E = {summary['youngs_modulus_pa'] / 1e6:.3g} MPa, broken bonds "
        f"{summary['broken_bonds_tension']} T / {summary['broken_bonds_shear']} S "
        f"({summary['wall_s']:.0f} s)")
    return _result(cfg, summary, curve, cracks, files, out_path)


def _result(cfg, summary, curve, cracks, files, out_path) -> UCSResult:
    import pandas as pd

    observables = {"ucs_pa": summary["peak_stress_pa"],
                   **{key: summary[key] for key in ("strain_at_peak", "youngs_modulus_pa",
                                                    "broken_bonds_tension",
                                                    "broken_bonds_shear")}}
    return UCSResult(cfg, pd.DataFrame(curve), observables, summary, out_path, curve, cracks,
                     files)


def _run_config(config: UCSConfig, *, out=None, **options) -> UCSResult:
    return run_ucs(config=config, out=out, **options)


#: The UCS test through the lab-test protocol (:func:`agridem.lab.lab_test`).
UCS = TestEntry("ucs", UCSConfig, quick_config, _run_config,
                "unconfined compression of a bonded soil specimen")
