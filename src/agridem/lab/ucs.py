"""Virtual unconfined compression test (UCS) on a bonded soil specimen.

The first use of the parallel-bond model: a cylinder of bonded balls is compressed
between two platens until it fails::

    from agridem.lab.ucs import run_ucs
    res = run_ucs("sandy-loam", n_particles=3000, out_dir="ucs_out")
    res.summary["peak_stress_pa"], res.summary["youngs_modulus_pa"]

Procedure (the usual PFC bonded-specimen genesis, [P&C04] section 3; choices marked):

1. **Mould** (:func:`build_model`). A frictionless rigid cylinder (the mould) between a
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
5. **Results** (:func:`analyse`). Peak stress and strain, Young's modulus (least-squares
   slope of the pre-peak curve between 10 % and 50 % of the peak), bond breakages by
   mode over strain, and where the bonds broke: the post-peak crack positions are
   searched for the planar band three diameters wide that holds most of them
   (:func:`shear_band`); ``localisation_index`` compares that share with what the same
   search finds in as many randomly drawn particle centres (about 1: spread out;
   clearly above 1: a band).

Outputs in ``out_dir``: ``ucs_curve.csv`` (strain, stress, broken bonds), ``cracks.csv``
(where and when every bond broke), ``summary.json`` and ``ucs.png``.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agridem._version import __version__
from agridem.engine.bonding import CrackLog
from agridem.engine.generate import Cylinder, random_positions
from agridem.engine.materials import Material
from agridem.engine.pbond import BROKEN_SHEAR, BROKEN_TENSION
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError, SimulationError
from agridem.lab.specimen import servo_compact, temporary_material
from agridem.presets import get_paper_material

__all__ = ["UCSConfig", "UCSResult", "analyse", "bond_specimen", "build_model", "compress",
           "prepare_specimen", "run_ucs", "shear_band"]

SOIL = "soil"
PLATEN = "platen"
MOULD = "mould"

Log = Callable[[str], None]


@dataclass
class UCSConfig:
    """Parameters of a virtual UCS test (SI units; see the module docstring for the why)."""

    material: str = "sandy-loam"
    n_particles: int = 3000
    bond_strength_scale: float = 1.0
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

    def validate(self) -> None:
        def check(name: str, ok: bool, rule: str) -> None:
            if not ok:
                raise ConfigError(f"ucs: {name} = {getattr(self, name)!r} is out of range ({rule})")

        check("n_particles", isinstance(self.n_particles, int) and self.n_particles >= 50,
              "an integer >= 50")
        check("bond_strength_scale", self.bond_strength_scale > 0, "> 0")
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
        check("record_every", self.record_every >= 1, ">= 1 step")
        check("density_scale", self.density_scale >= 1, ">= 1")

    def soil_material(self) -> Material:
        """The soil with its bond strengths scaled (name ``"soil"``)."""
        pm = get_paper_material(self.material)
        m = pm.material
        if m.pb_rmul <= 0:
            raise ConfigError(f"ucs: material {self.material!r} has no bonds (pb_rmul = 0); "
                              "the UCS test needs a bonded material such as 'sandy-loam'")
        return m.replace(name=SOIL, pb_ten=m.pb_ten * self.bond_strength_scale,
                         pb_coh=m.pb_coh * self.bond_strength_scale)

    def specimen_key(self) -> dict[str, Any]:
        """Fields that define the specimen before bonding (not the bond strengths)."""
        keys = ("material", "n_particles", "radius", "aspect_ratio", "packing_guess",
                "insert_packing", "compaction_stress", "compaction_friction",
                "platen_friction", "equilibrium_ratio", "density_scale", "seed")
        return {k: getattr(self, k) for k in keys}


@dataclass
class UCSResult:
    """Curve, cracks and summary of one UCS test."""

    config: UCSConfig
    summary: dict[str, Any]
    curve: dict[str, np.ndarray]
    cracks: dict[str, np.ndarray]
    files: dict[str, str] = field(default_factory=dict)


# ------------------------------------------------------------------------- model
def mould_geometry(cfg: UCSConfig) -> tuple[float, float, float]:
    """(mould radius, expected specimen height, insertion height) in m."""
    vp = 4.0 / 3.0 * math.pi * cfg.radius ** 3
    solid = cfg.n_particles * vp
    diameter = (4.0 * solid / (math.pi * cfg.aspect_ratio * cfg.packing_guess)) ** (1.0 / 3.0)
    rm = 0.5 * diameter
    height = cfg.aspect_ratio * diameter
    # Insertion packing counted in the volume the centres can reach, so that narrow
    # specimens (few balls across) do not jam.
    h_insert = solid / (cfg.insert_packing * math.pi * (rm - cfg.radius) ** 2) + 2 * cfg.radius
    return rm, height, h_insert


def build_model(cfg: UCSConfig) -> Simulation:
    """Empty model: soil, platen and mould materials; bottom and top platens; the mould."""
    cfg.validate()
    sim = Simulation(gravity=(0.0, 0.0, 0.0), density_scale=cfg.density_scale, seed=cfg.seed)
    soil = cfg.soil_material()
    sim.add_material(soil)
    # Walls carry the soil's own stiffness, so a ball-wall contact is as stiff as a
    # ball-ball one (harmonic convention). (Stiffness 0 would make them rigid, i.e. twice
    # as stiff, but the material table also pairs the two walls, which then has no
    # stiffness at all and is refused.)
    sim.add_material(Material(PLATEN, soil.kn, soil.ks, cfg.platen_friction))
    sim.add_material(Material(MOULD, soil.kn, soil.ks, 0.0))
    rm, _, h_insert = mould_geometry(cfg)
    sim.add_plane("bottom", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), PLATEN)
    sim.add_plane("top", (0.0, 0.0, h_insert), (0.0, 0.0, -1.0), PLATEN)
    sim.add_cylinder(MOULD, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), rm, -cfg.radius,
                     h_insert + cfg.radius, MOULD, inner=True)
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
    sim.update_material(SOIL, pb_ten=soil.pb_ten, pb_coh=soil.pb_coh)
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
    handle = sim.every(cfg.record_every, cracks, name="cracks") if cracks is not None else None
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
    if cracks is not None and handle is not None:
        cracks(sim)
        sim.remove_callback(handle)
    return {k: np.asarray(v) for k, v in rows.items()}


# ------------------------------------------------------------------------- analysis
def youngs_modulus(strain: np.ndarray, stress: np.ndarray, lo: float = 0.1,
                   hi: float = 0.5) -> float:
    """Least-squares slope of the pre-peak curve between ``lo`` and ``hi`` x peak stress."""
    k = int(np.argmax(stress))
    peak = float(stress[k])
    s, e = stress[: k + 1], strain[: k + 1]
    sel = (s >= lo * peak) & (s <= hi * peak)
    if sel.sum() < 3:
        sel = s <= hi * peak
    if sel.sum() < 2:
        return math.nan
    return float(np.polyfit(e[sel], s[sel], 1)[0])


def _best_band(p: np.ndarray, width: float, span: float) -> tuple[float, np.ndarray, float, float, float]:
    """Plane (share of ``p`` inside, normal, dip, azimuth, offset) holding most of ``p``."""
    best = (-1.0, np.zeros(3), 0.0, 0.0, 0.0)
    offsets = np.arange(-span, span + 1e-12, 0.25 * width)
    for dip in np.arange(30.0, 86.0, 5.0):
        for az in np.arange(0.0, 180.0, 10.0):
            d, a = math.radians(dip), math.radians(az)
            n = np.array([math.sin(d) * math.cos(a), math.sin(d) * math.sin(a), math.cos(d)])
            inside = np.abs((p @ n)[None, :] - offsets[:, None]) <= 0.5 * width
            frac = inside.mean(axis=1)
            i = int(np.argmax(frac))
            if frac[i] > best[0]:
                best = (float(frac[i]), n, float(dip), float(az), float(offsets[i]))
    return best


def shear_band(points: np.ndarray, reference: np.ndarray, width: float, centre: np.ndarray,
               seed: int = 0) -> dict[str, float]:
    """Best planar band of ``width`` through the crack ``points``.

    Tries planes inclined 30-85 degrees to the horizontal (5-degree steps), every
    10 degrees of azimuth, at offsets across the specimen, and keeps the one holding the
    largest share of ``points``. Picking the best of many planes finds some excess even
    in a structureless cloud, so the same search is run on as many ``reference`` points
    (particle centres) drawn at random: ``localisation_index`` = best crack share / best
    share of the random draw. About 1 when the cracks are spread like the particles;
    clearly above 1 when they concentrate in a band.
    """
    nan = math.nan
    if len(points) < 10:
        return {"localisation_index": nan, "band_dip_deg": nan, "band_azimuth_deg": nan,
                "band_crack_fraction": nan, "band_particle_fraction": nan,
                "band_null_fraction": nan, "band_offset_m": nan}
    p = points - centre
    q = reference - centre
    span = float(np.abs(q).max())
    frac, n, dip, az, off = _best_band(p, width, span)
    rng = np.random.default_rng(seed)
    draw = q[rng.choice(len(q), size=min(len(p), len(q)), replace=False)]
    null = _best_band(draw, width, span)[0]
    return {"localisation_index": frac / null if null > 0 else nan, "band_dip_deg": dip,
            "band_azimuth_deg": az, "band_crack_fraction": frac,
            "band_particle_fraction": float((np.abs(q @ n - off) <= 0.5 * width).mean()),
            "band_null_fraction": null, "band_offset_m": off}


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
def _write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(columns[n] for n in names)):
            w.writerow([f"{x:.9g}" if isinstance(x, (float, np.floating)) else int(x)
                        for x in row])


def _plot(path: Path, curve: dict[str, np.ndarray], cracks: dict[str, np.ndarray],
          summary: dict[str, Any], cfg: UCSConfig) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.6),
                                  gridspec_kw={"width_ratios": [1.6, 1]})
    e = 100.0 * curve["axial_strain"]
    ax.plot(e, curve["axial_stress_pa"] / 1e3, "k-", lw=1.6, label="axial stress")
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("axial stress (kPa)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"UCS {cfg.material}, {summary['n_particles']} balls, bond strength x"
                 f"{cfg.bond_strength_scale:g}: peak {summary['peak_stress_pa'] / 1e3:.2f} kPa")
    tw = ax.twinx()
    tw.plot(e, curve["broken_tension"], "C3--", lw=1.2, label="broken in tension")
    tw.plot(e, curve["broken_shear"], "C0--", lw=1.2, label="broken in shear")
    tw.set_ylabel("broken bonds")
    tw.set_ylim(bottom=0)
    lines = ax.get_lines() + tw.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize=8)
    # Side view of the cracks, seen along the strike of the detected band.
    pts = cracks["position"]
    az = summary.get("post_peak_band_azimuth_deg", 0.0)
    az = 0.0 if not np.isfinite(az) else math.radians(az)
    horiz = pts[:, 0] * math.cos(az) + pts[:, 1] * math.sin(az)
    for mode, colour, label in ((BROKEN_TENSION, "C3", "tension"), (BROKEN_SHEAR, "C0", "shear")):
        sel = cracks["mode"] == mode
        ax2.scatter(1e3 * horiz[sel], 1e3 * pts[sel, 2], s=5, c=colour, alpha=0.6, label=label)
    ax2.set_aspect("equal")
    ax2.set_xlabel("horizontal, across the band (mm)")
    ax2.set_ylabel("height (mm)")
    li = summary.get("localisation_index", math.nan)
    ax2.set_title(f"broken bonds (localisation index {li:.2f})", fontsize=10)
    ax2.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------------- driver
def run_ucs(material: str = "sandy-loam", n_particles: int = 3000,
            bond_strength_scale: float = 1.0, out_dir: str | Path | None = None, seed: int = 1,
            *, config: UCSConfig | None = None, specimen: Simulation | str | Path | None = None,
            log: Log | None = None) -> UCSResult:
    """Run the whole test; write the outputs to ``out_dir`` when given.

    ``config`` overrides every parameter (then ``material``, ``n_particles``,
    ``bond_strength_scale`` and ``seed`` are ignored). ``specimen`` is an already compacted
    specimen from :func:`prepare_specimen` (a simulation or a checkpoint path) made with the
    same :meth:`UCSConfig.specimen_key`; it saves the preparation when several bond
    strengths are tested on one specimen. A simulation passed in is modified.
    """
    cfg = config or UCSConfig(material=material, n_particles=n_particles,
                              bond_strength_scale=bond_strength_scale, seed=seed)
    cfg.validate()
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    if specimen is None:
        sim = prepare_specimen(cfg, say)
    elif isinstance(specimen, Simulation):
        sim = specimen
    else:
        sim = Simulation.load_checkpoint(specimen)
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
    cracks = {"step": np.asarray(log_cracks.step, np.int64),
              "axial_strain": strain_of,
              "mode": log_cracks.modes(),
              "position": log_cracks.positions()}
    summary: dict[str, Any] = {
        "material": cfg.material,
        "bond_strength_scale": cfg.bond_strength_scale,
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
        "specimen_prepared_here": specimen is None,  # else wall_s excludes the preparation
        "seed": cfg.seed,
    }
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
    files: dict[str, str] = {}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        _write_csv(out / "ucs_curve.csv", curve)
        p = cracks["position"]
        _write_csv(out / "cracks.csv", {"step": cracks["step"],
                                        "axial_strain": cracks["axial_strain"],
                                        "mode": np.where(cracks["mode"] == BROKEN_TENSION, 1, 2),
                                        "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]})
        summary_path = out / "summary.json"
        summary_path.write_text(json.dumps({**summary, "config": dataclasses.asdict(cfg)},
                                           indent=2, default=float))
        _plot(out / "ucs.png", curve, cracks, summary, cfg)
        files = {"curve": str(out / "ucs_curve.csv"), "cracks": str(out / "cracks.csv"),
                 "summary": str(summary_path), "plot": str(out / "ucs.png")}
    say(f"peak {summary['peak_stress_pa'] / 1e3:.3f} kPa at {100 * summary['strain_at_peak']:.2f} "
        f"% strain, E = {summary['youngs_modulus_pa'] / 1e6:.3g} MPa, broken bonds "
        f"{summary['broken_bonds_tension']} T / {summary['broken_bonds_shear']} S "
        f"({summary['wall_s']:.0f} s)")
    return UCSResult(cfg, summary, curve, cracks, files)
