"""Virtual ring shear test (RST) as in the reference paper (sections 3.1 and 4.1).

One call runs the whole procedure for a list of normal stresses and returns the
stress-displacement curves, the residual strengths and the Mohr-Coulomb envelope::

    from agridem.lab.ring_shear import run_ring_shear
    res = run_ring_shear(material="flax", out="rst_flax")
    res.curves            # pandas DataFrame, one row per recorded displacement and pressure
    res.envelope.phi_deg  # internal friction angle

Procedure (each step documented where it is implemented):

1. **Vessel** (paper 4.1.1, :func:`build_vessel`).  An annulus between an inner
   and an outer cylinder (diameters 70 and 100 mm, analytic frictionless
   cylinders) closed by two serrated triangle-mesh platens with friction 1.
   Every wall's reference point (``center``) lies on the ring axis, so
   ``spin`` turns the wall about the axis.
2. **Specimen** (4.1.2, :func:`prepare_specimen`).  ``n_particles`` spheres are
   generated at random (no overlaps) in a loose cloud above the bottom platen
   and deposited under gravity with a low friction coefficient (the dense-packing
   trick of the paper), cycled until the mean unbalanced-force ratio is below
   1e-3.  The particle density is then set so that the deposited specimen has
   the measured bulk density (220 kg/m^3, section 3.1; see
   :func:`specimen_packing`), the specimen is re-equilibrated, the top platen is
   placed just above it and the state is saved as a checkpoint keyed by the
   specimen parameters; every pressure and every later run with the same
   parameters starts from it.
3. **Microparameters** (4.1.3).  After loading the specimen the residue gets its
   ``k`` (kn = ks) and ``mu``; local damping 0.7, viscous damping 0.
4. **Compression** (4.1.4, :func:`compress`).  Classic servo (physics.md 6) on
   the top platen to the target normal stress, held until the platen no longer
   moves (criterion in :class:`RingShearConfig`).
5. **Shearing** (:func:`shear`).  The bottom platen and both cylinders spin
   about the axis at a constant angular velocity (clockwise seen from above, as
   in the paper); the top platen stays servo-controlled vertically and does not
   rotate.  The torque of the particles on the top platen gives
   ``tau = 3 T / (2 pi (Ro^3 - Ri^3))`` (physics.md 8.1); the shear displacement
   is ``Omega t r_m`` at the mean radius.  The angular velocity is chosen from
   the inertial number (physics.md 4.5).
6. **Strength** (:mod:`agridem.analysis.strength`, :mod:`agridem.analysis.envelope`).
   Residual strength = mean shear stress over 60-100 mm of displacement, then a
   least-squares Mohr-Coulomb envelope over the normal stresses.

Pressures run concurrently in separate processes (:func:`run_ring_shear`).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from agridem._version import __version__
from agridem.engine.generate import Annulus, random_positions
from agridem.engine.materials import Material
from agridem.engine.mesh import serrated_annulus_mesh
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError, SimulationError
from agridem.io.manifest import git_info

__all__ = [
    "RingShearConfig",
    "RingShearResult",
    "PressureRun",
    "quick_config",
    "build_vessel",
    "prepare_specimen",
    "specimen_packing",
    "compress",
    "shear",
    "run_pressure",
    "run_ring_shear",
    "shear_rate_for",
    "inertial_number",
    "RESIDUE",
    "PLATEN",
    "SIDE",
]

RESIDUE = "residue"
PLATEN = "platen"
SIDE = "side"

#: Bumped whenever the specimen-preparation procedure changes, so that cached
#: specimens from an older procedure are not reused.
SPECIMEN_PROCEDURE = 2

_TRIANGULAR_FILL = {"triangular": 0.5, "rectangular": 1.0}


# ============================================================================ configuration
@dataclass
class RingShearConfig:
    """Every parameter of a virtual ring shear test (SI units).

    Material
        ``material``: a residue of the paper (``get_paper_material``); ``k`` and
        ``mu`` default to its Table 6 values, ``measured_phi_deg`` to Table 1.
        ``bulk_density`` (220 kg/m^3, section 3.1) fixes the particle density
        unless ``particle_density`` is given (see :func:`specimen_packing`).

    Vessel (paper 4.1.1)
        Diameters 70 / 100 mm.  Platen serrations: ``n_ridges`` radial ridges of
        ``ridge_height``, triangular profile, ``ridge_width_fraction`` of the
        pitch (the rest is flat).  Defaults for the 2 mm spheres: 36 ridges
        (pitch 10 degrees = 6.1 / 7.4 / 8.7 mm at the inner / mean / outer
        radius, i.e. about 3-4 particle diameters, so that one or two particles
        sit in each trough), one particle diameter high (2 mm: the particle
        layer next to a platen sits wholly below the crest line, where the
        flanks push it), width fraction 0.5 (flanks at about 47 degrees at the
        mean radius).  A ridge height of half a diameter was tried first: the
        bottom platen, whose troughs fill during deposition, held its layer,
        but the top platen, pressed onto the free surface, let about 30 % of
        the relative rotation slip between it and the top layer; with one
        diameter the slips at both platens are ~3 % and ~10 % and the shear band
        forms inside the specimen (docs/ring_shear.md).  Friction 1 on the
        platens (applied to particle-platen contacts as a pair property; PFC's
        minimum rule would lower it to the particle's mu), 0 on the cylinders.
        ``test_rst.py`` checks that the particle layers next to the
        platens follow them (no gross slip).

    Specimen (4.1.2)
        ``n_particles`` spheres of ``diameter``; generated at random in a loose
        cloud of packing fraction ``generation_packing`` and deposited under
        gravity with friction ``deposit_friction``; equilibrium when the mean
        unbalanced-force ratio (physics.md 5) is below ``equilibrium_ratio``.
        The fall is a dynamic stage: it runs with normal viscous dashpots of
        critical-damping ratio ``deposit_damping_ratio`` and no local damping
        (local damping would hold every falling particle at 0.3 g and makes the
        settling of the loose cloud about ten times slower); once at rest the
        test damping (local 0.7, viscous 0; paper 4.1.3) is assigned and the
        specimen is cycled again to the same ratio.

    Compression (4.1.4)
        Servo gain ``servo_gain`` (alpha_s of physics.md 6).  The platen "no
        longer moves" when, over the last ``settle_window`` steps, it moved less
        than ``settle_tolerance`` particle diameters, the measured stress is
        within ``stress_tolerance`` of the target and the mean unbalanced-force
        ratio is below ``equilibrium_ratio``.

    Shearing
        The angular velocity gives the inertial number ``inertial_number_target``
        (physics.md 4.5) at the target stress, with the shear-band thickness
        ``min(shear_band_diameters d, H)`` (the band cannot be thicker than the
        specimen height ``H``); ``shear_speed`` (m/s at the mean radius)
        overrides it, with a warning when the inertial number would exceed
        ``inertial_number_limit``.  Shear to ``shear_displacement``; residual
        strength = mean over ``residual_window`` (paper: 60-100 mm).  One CSV row
        per ``record_interval`` of displacement holds averages of samples taken
        every ``sample_every`` steps.  Every ``renumber_interval`` of displacement
        the balls are renumbered in spatial order (``Simulation.sort_balls``): the
        lower part of the specimen turns with the bottom platen (135 degrees
        relative to the top over 100 mm), so the numbering made at deposition
        decays and the cycles slow down; 0 switches renumbering off.
    """

    material: str = "flax"
    k: float | None = None
    mu: float | None = None
    measured_phi_deg: float | None = None
    pressures: tuple[float, ...] = (12.5e3, 25e3, 50e3)
    n_particles: int = 9680
    diameter: float = 2.0e-3
    bulk_density: float = 220.0
    particle_density: float | None = None
    seed: int = 1
    # vessel
    r_inner: float = 0.035
    r_outer: float = 0.050
    n_ridges: int = 36
    ridge_height: float = 2.0e-3
    ridge_width_fraction: float = 0.5
    ridge_profile: str = "triangular"
    ridge_radial_bands: int = 3
    platen_friction: float = 1.0
    side_friction: float = 0.0
    # specimen
    deposit_friction: float = 0.05
    deposit_damping_ratio: float = 0.5
    generation_packing: float = 0.30
    equilibrium_ratio: float = 1e-3
    local_damping: float = 0.7
    density_scale: float = 1.0
    # compression
    servo_gain: float = 0.5
    settle_window: int = 2000
    settle_tolerance: float = 1e-3
    stress_tolerance: float = 0.01
    max_compress_steps: int = 400_000
    # shearing
    shear_displacement: float = 0.100
    residual_window: tuple[float, float] = (0.060, 0.100)
    inertial_number_target: float = 9.7e-4
    inertial_number_limit: float = 1e-3
    shear_band_diameters: float = 10.0
    shear_speed: float | None = None
    record_interval: float = 0.5e-3
    sample_every: int = 20
    renumber_interval: float = 5e-3
    snapshots: int = 0
    quick: bool = False
    threads: int | None = None

    def __post_init__(self) -> None:
        self.pressures = tuple(float(p) for p in self.pressures)
        self.residual_window = (float(self.residual_window[0]), float(self.residual_window[1]))
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        def positive(name: str, value, unit: str = "") -> None:
            if value is None or not math.isfinite(value) or not value > 0:
                raise ConfigError(f"{name} = {value} must be > 0{' ' + unit if unit else ''}")

        if not self.pressures:
            raise ConfigError("pressures must list at least one normal stress (Pa)")
        for p in self.pressures:
            positive("normal stress", p, "Pa")
        if self.k is not None:
            positive("k", self.k, "N/m")
        if self.mu is not None and not (math.isfinite(self.mu) and self.mu >= 0):
            raise ConfigError(f"mu = {self.mu} must be >= 0")
        if not (isinstance(self.n_particles, int) and self.n_particles >= 10):
            raise ConfigError(f"n_particles = {self.n_particles} must be an integer >= 10")
        positive("diameter", self.diameter, "m")
        positive("bulk_density", self.bulk_density, "kg/m^3")
        if self.particle_density is not None:
            positive("particle_density", self.particle_density, "kg/m^3")
        if not 0 < self.r_inner < self.r_outer:
            raise ConfigError(f"radii r_inner = {self.r_inner}, r_outer = {self.r_outer} must "
                              "satisfy 0 < r_inner < r_outer")
        if self.r_outer - self.r_inner < 2 * self.diameter:
            raise ConfigError(f"ring width {self.r_outer - self.r_inner} m is less than two "
                              f"particle diameters ({self.diameter} m)")
        if not (isinstance(self.n_ridges, int) and self.n_ridges >= 0):
            raise ConfigError(f"n_ridges = {self.n_ridges} must be an integer >= 0 (0: flat)")
        if self.n_ridges > 0:
            positive("ridge_height", self.ridge_height, "m")
        if self.ridge_profile not in _TRIANGULAR_FILL:
            raise ConfigError(f"ridge_profile = {self.ridge_profile!r} is not one of "
                              f"{sorted(_TRIANGULAR_FILL)}")
        if not 0 < self.ridge_width_fraction <= 1:
            raise ConfigError(f"ridge_width_fraction = {self.ridge_width_fraction} must be in "
                              "(0, 1]")
        for name in ("platen_friction", "side_friction", "deposit_friction",
                     "deposit_damping_ratio"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} = {v} must be >= 0")
        if not 0 < self.generation_packing < 0.38:
            raise ConfigError(f"generation_packing = {self.generation_packing} must be in "
                              "(0, 0.38)")
        positive("equilibrium_ratio", self.equilibrium_ratio)
        if not 0 <= self.local_damping < 1:
            raise ConfigError(f"local_damping = {self.local_damping} must be in [0, 1)")
        if not self.density_scale >= 1:
            raise ConfigError(f"density_scale = {self.density_scale} must be >= 1")
        if not 0 < self.servo_gain < 1:
            raise ConfigError(f"servo_gain = {self.servo_gain} must be in (0, 1)")
        positive("shear_displacement", self.shear_displacement, "m")
        lo, hi = self.residual_window
        if not 0 <= lo < hi:
            raise ConfigError(f"residual_window = {self.residual_window} must satisfy 0 <= lo < hi")
        if lo >= self.shear_displacement:
            raise ConfigError(f"residual_window starts at {lo} m, beyond the shear displacement "
                              f"{self.shear_displacement} m")
        positive("inertial_number_target", self.inertial_number_target)
        positive("inertial_number_limit", self.inertial_number_limit)
        positive("shear_band_diameters", self.shear_band_diameters)
        if self.shear_speed is not None:
            positive("shear_speed", self.shear_speed, "m/s")
        positive("record_interval", self.record_interval, "m")
        if not self.sample_every >= 1:
            raise ConfigError(f"sample_every = {self.sample_every} must be >= 1 step")
        if not (math.isfinite(self.renumber_interval) and self.renumber_interval >= 0):
            raise ConfigError(f"renumber_interval = {self.renumber_interval} must be >= 0 m "
                              "(0: off)")
        if self.snapshots < 0:
            raise ConfigError(f"snapshots = {self.snapshots} must be >= 0")

    # ------------------------------------------------------------------ derived values
    @property
    def r_mean(self) -> float:
        return 0.5 * (self.r_inner + self.r_outer)

    @property
    def area(self) -> float:
        """Nominal annulus area pi (Ro^2 - Ri^2) (m^2)."""
        return math.pi * (self.r_outer ** 2 - self.r_inner ** 2)

    @property
    def torque_factor(self) -> float:
        """``tau = torque_factor * T``: 3 / (2 pi (Ro^3 - Ri^3)) (physics.md 8.1)."""
        return 3.0 / (2.0 * math.pi * (self.r_outer ** 3 - self.r_inner ** 3))

    @property
    def ridge_fill(self) -> float:
        """Fraction of the ridge height occupied by ridge material (volume / (A h))."""
        if self.n_ridges == 0:
            return 0.0
        return _TRIANGULAR_FILL[self.ridge_profile] * self.ridge_width_fraction

    def resolved(self) -> "RingShearConfig":
        """A copy with ``k``, ``mu`` and ``measured_phi_deg`` filled from the material data."""
        from agridem.presets import get_paper_material

        pm = get_paper_material(self.material)
        if pm.kind != "residue":
            raise ConfigError(f"material = {self.material!r} is a {pm.kind}; the ring shear test "
                              "takes a crop residue (flax, canola, corn, oats, wheat)")
        k = self.k if self.k is not None else float(pm.material.kn)
        mu = self.mu if self.mu is not None else float(pm.material.mu)
        phi = (self.measured_phi_deg if self.measured_phi_deg is not None
               else pm.measured_internal_friction_deg)
        return dataclasses.replace(self, material=pm.name, k=k, mu=mu, measured_phi_deg=phi)

    def specimen_key(self) -> dict:
        """The parameters that determine the deposited specimen (cache key)."""
        keys = ("n_particles", "diameter", "bulk_density", "particle_density", "seed", "r_inner",
                "r_outer", "n_ridges", "ridge_height", "ridge_width_fraction", "ridge_profile",
                "ridge_radial_bands", "platen_friction", "side_friction", "deposit_friction",
                "deposit_damping_ratio", "generation_packing", "equilibrium_ratio", "local_damping",
                "density_scale", "k")
        d = {k: getattr(self, k) for k in keys}
        d["procedure"] = SPECIMEN_PROCEDURE
        return d

    def specimen_hash(self) -> str:
        blob = json.dumps(self.specimen_key(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["pressures"] = list(self.pressures)
        d["residual_window"] = list(self.residual_window)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RingShearConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f"unknown ring shear option(s) {unknown}")
        return cls(**d)


def quick_config(**overrides) -> RingShearConfig:
    """The reduced ring shear case for demos and tests (``--quick``).

    Same vessel, same procedure, same inertial-number limit; fewer and larger
    particles (see ``QUICK`` below for the numbers and docs/ring_shear.md for the
    check against the full ring).
    """
    params = dict(QUICK)
    params.update(overrides)
    params["quick"] = True
    return RingShearConfig(**params)


#: The quick case: 4 mm spheres (1,210 of them fill the same specimen volume as
#: 9,680 spheres of 2 mm), serrations scaled with the particle size (18 ridges,
#: 4 mm high), sheared to 20 mm with the residual window at 10-20 mm: with
#: these particles the curve is flat after about 6 mm (windows 10-20, 12.5-25
#: and 15-30 mm agree within 1.5 %).  Same vessel, procedure and inertial-number
#: limit as the paper-size test.
QUICK: dict[str, Any] = dict(
    n_particles=1210,
    diameter=4.0e-3,
    n_ridges=18,
    ridge_height=4.0e-3,
    ridge_radial_bands=2,
    shear_displacement=0.020,
    residual_window=(0.010, 0.020),
    record_interval=0.5e-3,
    settle_window=1000,
)


# ============================================================================ physics helpers
def inertial_number(omega: float, cfg: RingShearConfig, stress: float, height: float,
                    density: float) -> float:
    """``I = gamma_dot d / sqrt(p / rho')`` with ``gamma_dot = Omega r_m / h_b`` (physics.md 4.5).

    ``h_b = min(shear_band_diameters d, height)``; ``density`` is the inertial
    (scaled) particle density.
    """
    hb = min(cfg.shear_band_diameters * cfg.diameter, height)
    if stress <= 0:
        return math.inf
    return abs(omega) * cfg.r_mean / hb * cfg.diameter / math.sqrt(stress / density)


def shear_rate_for(cfg: RingShearConfig, stress: float, height: float, density: float) -> float:
    """Angular velocity (rad/s) that gives ``inertial_number_target`` at ``stress``."""
    hb = min(cfg.shear_band_diameters * cfg.diameter, height)
    return (cfg.inertial_number_target * math.sqrt(stress / density) * hb
            / (cfg.diameter * cfg.r_mean))


# ============================================================================ vessel
def _materials(cfg: RingShearConfig, density: float, mu: float) -> list[Material]:
    k = float(cfg.k)
    return [
        Material(RESIDUE, kn=k, ks=k, mu=mu, density=density, local_damping=cfg.local_damping),
        # Wall stiffness equal to the residue's: the harmonic convention then gives the
        # contact stiffness k for particle-wall contacts too.
        Material(PLATEN, kn=k, ks=k, mu=cfg.platen_friction),
        Material(SIDE, kn=k, ks=k, mu=cfg.side_friction),
    ]


def _platen_mesh(cfg: RingShearConfig, z: float, facing: str):
    if cfg.n_ridges == 0:
        from agridem.engine.mesh import annulus_mesh

        return annulus_mesh(cfg.r_inner, cfg.r_outer, z, 144, normal_up=(facing == "up"))
    return serrated_annulus_mesh(cfg.r_inner, cfg.r_outer, z, cfg.n_ridges, cfg.ridge_height,
                                 cfg.ridge_width_fraction, cfg.ridge_profile, facing,
                                 cfg.ridge_radial_bands)


def build_vessel(sim: Simulation, cfg: RingShearConfig, height: float) -> dict:
    """Add the bottom platen and the two cylinders (axis = z through the origin).

    The bottom platen's base plane is ``z = 0``; the cylinders reach from
    ``-ridge_height`` to ``height``.  Returns the wall handles by name.
    """
    bottom = _platen_mesh(cfg, 0.0, "up")
    walls = {
        "bottom": sim.add_mesh("bottom", bottom.vertices, bottom.triangles, PLATEN,
                               center=(0.0, 0.0, 0.0)),
        "inner": sim.add_cylinder("inner", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), cfg.r_inner,
                                  -cfg.diameter, height, SIDE, inner=False),
        "outer": sim.add_cylinder("outer", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), cfg.r_outer,
                                  -cfg.diameter, height, SIDE, inner=True),
    }
    # Paper 4.1.1: friction 1 on the platens.  Applied to the particle-platen contacts
    # directly (the minimum rule of inheritance would give the particle's own mu).
    sim.set_pair_properties(RESIDUE, PLATEN, mu=cfg.platen_friction)
    return walls


def add_top_platen(sim: Simulation, cfg: RingShearConfig, z_base: float):
    top = _platen_mesh(cfg, z_base, "down")
    return sim.add_mesh("top", top.vertices, top.triangles, PLATEN, center=(0.0, 0.0, z_base))


# ============================================================================ specimen
def _surface_height(pos: np.ndarray, rad: np.ndarray, cfg: RingShearConfig) -> float:
    """Mean height of the specimen's free surface.

    The annulus is divided into cells about two diameters wide (angular x radial);
    in each cell the top of the highest particle is taken, and the surface is the
    mean over the cells.
    """
    r = np.hypot(pos[:, 0], pos[:, 1])
    th = np.arctan2(pos[:, 1], pos[:, 0])
    width = cfg.r_outer - cfg.r_inner
    nr = max(1, int(width / (2 * cfg.diameter)))
    nt = max(4, int(2 * math.pi * cfg.r_mean / (2 * cfg.diameter)))
    ir = np.clip(((r - cfg.r_inner) / width * nr).astype(int), 0, nr - 1)
    it = np.clip(((th + math.pi) / (2 * math.pi) * nt).astype(int), 0, nt - 1)
    cell = ir * nt + it
    top = np.full(nr * nt, np.nan)
    np.fmax.at(top, cell, pos[:, 2] + rad)
    return float(np.nanmean(top))


def specimen_packing(pos: np.ndarray, rad: np.ndarray, cfg: RingShearConfig,
                     z_bottom: float = 0.0) -> dict:
    """Packing of the deposited specimen and the particle density that gives the bulk density.

    ``H`` = mean free-surface height (:func:`_surface_height`) above the bottom
    platen's base plane; specimen volume ``V = A H - V_ridges`` with
    ``V_ridges = A h_ridge f`` (``f`` = ridge fill, 1/4 for the default
    triangular ridges); packing fraction ``phi_p = V_solid / V``; and the
    particle density ``rho_p = rho_bulk / phi_p``, so that the deposited specimen
    weighs ``rho_bulk V`` -- the dry bulk density measured "upon placement of the
    material on the specimen container" (paper 3.1).
    """
    h = _surface_height(pos, rad, cfg) - z_bottom
    v_ridges = cfg.area * cfg.ridge_height * cfg.ridge_fill if cfg.n_ridges else 0.0
    volume = cfg.area * h - v_ridges
    solid = float((4.0 / 3.0 * math.pi * rad ** 3).sum())
    phi = solid / volume
    return {"surface_height_m": h, "specimen_volume_m3": volume, "solid_volume_m3": solid,
            "packing_fraction": phi, "particle_density": cfg.bulk_density / phi}


def _solve(sim: Simulation, ratio: float, check_every: int, max_steps: int,
           say: Callable[[str], None], label: str, log_every: int = 20_000) -> bool:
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


def _specimen_commit(info: dict) -> str | None:
    """The git commit that prepared a cached specimen (None: not recorded or no checkout)."""
    return (info.get("git") or {}).get("commit")


def _cache_dir(cache_dir) -> Path:
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("AGRIDEM_CACHE")
    if env:
        return Path(env) / "specimens"
    return Path.home() / ".cache" / "agridem" / "specimens"


def specimen_path(cfg: RingShearConfig, cache_dir=None) -> Path:
    return _cache_dir(cache_dir) / f"rst_specimen_{cfg.specimen_hash()}.npz"


def prepare_specimen(cfg: RingShearConfig, cache_dir=None, log: Callable[[str], None] | None = None,
                     threads: int | None = None) -> tuple[Path, dict]:
    """Deposit and settle the specimen, or reuse the cached one with the same parameters.

    Returns ``(checkpoint path, info)``; ``info`` (also stored next to the
    checkpoint as JSON) holds the packing, the particle density and the timing.
    """
    cfg = cfg if cfg.k is not None else cfg.resolved()
    path = specimen_path(cfg, cache_dir)
    meta_path = path.with_suffix(".json")
    if path.is_file() and meta_path.is_file():
        info = json.loads(meta_path.read_text())
        info["reused"] = True
        return path, info
    say = log or (lambda s: None)
    t0 = time.perf_counter()
    sim = Simulation(gravity=(0.0, 0.0, -9.81), density_scale=cfg.density_scale, seed=cfg.seed,
                     threads=threads)
    radius = 0.5 * cfg.diameter
    # Nominal density for the deposition; replaced once the packing is known.  Gravity
    # deposition of spheres with linear springs hardly depends on the density (overlaps
    # m g / k are ~1e-6 d), so the packing measured with it holds for the final one.
    rho0 = cfg.particle_density or cfg.bulk_density / 0.6
    for m in _materials(cfg, rho0, cfg.deposit_friction):
        sim.add_material(m)
    solid = cfg.n_particles * 4.0 / 3.0 * math.pi * radius ** 3
    cloud_h = solid / (cfg.area * cfg.generation_packing)
    z0 = cfg.ridge_height + 0.25 * cfg.diameter
    z1 = z0 + cloud_h + cfg.diameter
    walls = build_vessel(sim, cfg, z1 + 2 * cfg.diameter)
    region = Annulus((0.0, 0.0), cfg.r_inner, cfg.r_outer, z0, z1)
    pos, rad = random_positions(sim.rng, region, radius, count=cfg.n_particles)
    sim.add_balls(pos, rad, RESIDUE)
    sim.domain = ((-2 * cfg.r_outer, -2 * cfg.r_outer, -0.05),
                  (2 * cfg.r_outer, 2 * cfg.r_outer, z1 + 0.05))
    say(f"depositing {cfg.n_particles} particles (d = {cfg.diameter * 1e3:g} mm, "
        f"mu = {cfg.deposit_friction})")
    beta = cfg.deposit_damping_ratio
    if beta > 0:
        sim.update_material(RESIDUE, local_damping=0.0)
        for wall_mat in (RESIDUE, PLATEN, SIDE):
            sim.set_pair_properties(RESIDUE, wall_mat, normal_damping_ratio=beta)
    ok = _solve(sim, cfg.equilibrium_ratio, 500, 3_000_000, say, "deposition")
    if not ok:
        raise SimulationError("specimen deposition did not reach the equilibrium ratio "
                              f"{cfg.equilibrium_ratio} in 3e6 steps")
    steps_deposit = sim.step
    packing = specimen_packing(sim.balls.pos, sim.balls.radius, cfg)
    density = cfg.particle_density or packing["particle_density"]
    # Test damping (paper 4.1.3): local 0.7, viscous 0; and the final density.
    changes = {"local_damping": cfg.local_damping}
    if density != rho0:
        changes["density"] = density
    sim.update_material(RESIDUE, **changes)
    for wall_mat in (RESIDUE, PLATEN, SIDE):
        sim.set_pair_properties(RESIDUE, wall_mat, normal_damping_ratio=0.0)
    if not _solve(sim, cfg.equilibrium_ratio, 200, 1_000_000, say, "settling"):
        raise SimulationError("specimen settling with the test damping did not reach the "
                              f"equilibrium ratio {cfg.equilibrium_ratio} in 1e6 steps")
    packing = specimen_packing(sim.balls.pos, sim.balls.radius, cfg)
    # Deposition reshuffles the balls; numbering them in space again keeps the many
    # shearing cycles fast (engine.ordering).
    sim.sort_balls()
    ztop = float((sim.balls.pos[:, 2] + sim.balls.radius).max())
    add_top_platen(sim, cfg, ztop + cfg.ridge_height + 0.1 * cfg.diameter)
    path.parent.mkdir(parents=True, exist_ok=True)
    sim.save_checkpoint(path)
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
    tmp = meta_path.with_name(meta_path.name + ".tmp")
    tmp.write_text(json.dumps(info, indent=2))
    os.replace(tmp, meta_path)
    say(f"specimen ready: packing {packing['packing_fraction']:.3f}, particle density "
        f"{density:.1f} kg/m^3 ({time.perf_counter() - t0:.0f} s)")
    del walls
    return path, info


# ============================================================================ one pressure
class _Sampler:
    """Accumulates platen loads every ``sample_every`` steps (window means for the records)."""

    def __init__(self, cfg: RingShearConfig, walls: dict, shear_dir: np.ndarray,
                 target: float | None = None):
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

    def __call__(self, sim: Simulation) -> None:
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


def _specimen_height(cfg: RingShearConfig, walls: dict) -> float:
    """Volume-equivalent specimen height between the platens (ridges subtracted)."""
    gap = float(walls["top"].center[2] - walls["bottom"].center[2])
    return gap - 2.0 * cfg.ridge_height * cfg.ridge_fill


def _inertial_density(sim: Simulation) -> float:
    b = sim.balls
    m_inertial = float((1.0 / b.inv_mass).sum())
    volume = float((4.0 / 3.0 * math.pi * b.radius ** 3).sum())
    return m_inertial / volume


def _walls(sim: Simulation) -> dict:
    return {name: sim.wall(name) for name in ("bottom", "inner", "outer", "top")}


def compress(sim: Simulation, cfg: RingShearConfig, stress: float,
             progress: Callable[[str, float], None] | None = None) -> dict:
    """Servo the top platen to ``stress`` and hold it until the platen no longer moves.

    Criterion (checked every ``settle_window`` steps): the platen moved less than
    ``settle_tolerance`` particle diameters over the window, the window-mean
    stress is within ``stress_tolerance`` of the target and the mean
    unbalanced-force ratio is below ``equilibrium_ratio``.
    The servo's speed limit follows physics.md 6:
    ``v_max = I_target (H/d) sqrt(p/rho')`` so that compression, too, is quasi-static.
    """
    walls = _walls(sim)
    rho = _inertial_density(sim)
    h = _specimen_height(cfg, walls)
    vmax = cfg.inertial_number_target * (h / cfg.diameter) * math.sqrt(stress / rho)
    servo = sim.servo(walls["top"], stress, cfg.area, (0.0, 0.0, -1.0), gain=cfg.servo_gain,
                      max_speed=vmax)
    sampler = _Sampler(cfg, walls, np.array([0.0, 0.0, -1.0]))
    cb = sim.every(cfg.sample_every, sampler, name="rst-compress")
    step0 = sim.step
    z_prev = float(walls["top"].center[2])
    settled = False
    windows = 0
    try:
        while sim.step - step0 < cfg.max_compress_steps:
            sampler.reset()
            sim.run(cfg.settle_window)
            windows += 1
            z = float(walls["top"].center[2])
            sig = sampler.means()["normal_stress_pa"]
            moved = abs(z - z_prev) / cfg.diameter
            z_prev = z
            if progress is not None:
                progress("compress", min(1.0, sig / stress))
            if (moved < cfg.settle_tolerance and abs(sig / stress - 1.0) < cfg.stress_tolerance
                    and sim.unbalanced_ratio("mean") < cfg.equilibrium_ratio):
                settled = True
                break
    finally:
        sim.remove_callback(cb)
    if not settled:
        warnings.warn(f"ring shear: the top platen did not settle at {stress:g} Pa within "
                      f"{cfg.max_compress_steps} steps; shearing anyway", RuntimeWarning,
                      stacklevel=2)
    return {"compress_steps": sim.step - step0, "compress_settled": settled,
            "servo_max_speed": vmax, "height_after_compression_m": _specimen_height(cfg, walls),
            "normal_stress_after_compression_pa": servo.stress}


def _ball_angles(sim: Simulation) -> np.ndarray:
    p = sim.balls.pos
    return np.arctan2(p[:, 1], p[:, 0])


def shear(sim: Simulation, cfg: RingShearConfig, stress: float,
          progress: Callable[[str, float], None] | None = None,
          snapshot_dir: Path | None = None) -> dict:
    """Rotate the bottom platen and cylinders; record the stress-displacement curve.

    Returns a dict with ``records`` (list of row dicts), the angular velocity,
    the maximum inertial number, and the angular-displacement profile of the
    particles over the residual window (``profile``) with the layer slips.
    """
    walls = _walls(sim)
    rho = _inertial_density(sim)
    h0 = _specimen_height(cfg, walls)
    if cfg.shear_speed is not None:
        omega = cfg.shear_speed / cfg.r_mean
    else:
        omega = shear_rate_for(cfg, stress, h0, rho)
    i_planned = inertial_number(omega, cfg, stress, h0, rho)
    notes = []
    if i_planned > cfg.inertial_number_limit:
        msg = (f"ring shear at {stress:g} Pa: shear speed {omega * cfg.r_mean:.3g} m/s gives an "
               f"inertial number {i_planned:.2g} > {cfg.inertial_number_limit:g}; the test is "
               "not quasi-static (physics.md 4.5)")
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
        notes.append(msg)
    # Clockwise seen from above (paper 4.1.4): spin along -z.
    shear_dir = np.array([0.0, 0.0, -1.0])
    for name in ("bottom", "inner", "outer"):
        walls[name].spin = omega * shear_dir
    walls["top"].spin = (0.0, 0.0, 0.0)
    sampler = _Sampler(cfg, walls, shear_dir, stress)
    cb = sim.every(cfg.sample_every, sampler, name="rst-shear")
    z_bottom = float(walls["bottom"].center[2])
    t0 = sim.time
    step0 = sim.step
    records: list[dict] = []
    next_rec = cfg.record_interval
    # Cumulative angular displacement of every particle (for the velocity profile),
    # accumulated between records so that no increment exceeds pi.
    theta_prev = _ball_angles(sim)
    dtheta = np.zeros(sim.n_balls)
    profile_start = None
    next_renumber = cfg.renumber_interval
    i_max = 0.0
    writer = None
    snap_every = cfg.shear_displacement / cfg.snapshots if cfg.snapshots and snapshot_dir else None
    next_snap = 0.0
    if snap_every:
        from agridem.io.vtk import VTKWriter

        writer = VTKWriter(snapshot_dir, prefix="rst")
    sampler.reset()

    def snapshot() -> None:
        b = sim.balls
        writer.write_particles(sim.step, sim.time, b.pos, b.radius,
                               {"velocity": b.vel, "angular_displacement": dtheta})
        writer.write_walls(sim.step, sim.time, [w.surface_mesh() for w in walls.values()])

    try:
        while True:
            disp = omega * (sim.time - t0) * cfg.r_mean
            if writer is not None and disp >= next_snap - 1e-12:
                snapshot()
                next_snap += snap_every
            if disp >= next_rec - 1e-9 * cfg.record_interval or disp >= cfg.shear_displacement:
                th = _ball_angles(sim)
                dtheta += np.angle(np.exp(1j * (th - theta_prev)))
                theta_prev = th
                if profile_start is None and disp >= cfg.residual_window[0] - 1e-12:
                    profile_start = (dtheta.copy(), sim.time, disp)
                if cfg.renumber_interval > 0 and disp >= next_renumber:
                    order = sim.sort_balls()
                    dtheta = dtheta[order]
                    theta_prev = theta_prev[order]
                    if profile_start is not None:
                        profile_start = (profile_start[0][order],) + profile_start[1:]
                    next_renumber += cfg.renumber_interval
                row = {"displacement_m": disp, **sampler.means()}
                h = _specimen_height(cfg, walls)
                row["platen_height_m"] = float(walls["top"].center[2]) - z_bottom
                row["specimen_height_m"] = h
                row["unbalanced_ratio"] = sim.unbalanced_ratio("mean")
                row["coordination_number"] = sim.coordination_number()
                row["inertial_number"] = inertial_number(omega, cfg, row["normal_stress_pa"], h,
                                                         rho)
                row["time_s"] = sim.time - t0
                row["step"] = sim.step - step0
                records.append(row)
                i_max = max(i_max, row["inertial_number"])
                sampler.reset()
                next_rec += cfg.record_interval
                if progress is not None:
                    progress("shear", disp)
            if disp >= cfg.shear_displacement * (1 - 1e-9):
                break
            target = min(next_rec, cfg.shear_displacement)
            if writer is not None:
                target = min(target, next_snap)
            n = int(math.ceil((target - disp) / (omega * cfg.r_mean * sim.dt))) if sim.dt > 0 else 1
            if sim.fixed_dt is None:
                # Stop where the automatic timestep is refreshed, so the step count that
                # reaches the target is computed with the dt that runs it.
                n = min(n, sim.dt_interval - sim.step % sim.dt_interval)
            sim.run(max(1, min(n, 20_000)))
    finally:
        sim.remove_callback(cb)
    if writer is not None:
        snapshot()
    profile, slip = _rotation_profile(sim, cfg, walls, omega, dtheta, profile_start)
    return {"records": records, "omega_rad_s": omega, "shear_speed_m_s": omega * cfg.r_mean,
            "inertial_number_planned": i_planned, "inertial_number_max": i_max,
            "shear_steps": sim.step - step0, "profile": profile, **slip, "notes": notes,
            "servo_sample_max_deviation": sampler.dev_max,
            "servo_sample_rms_deviation": math.sqrt(sampler.dev_sq / max(sampler.dev_n, 1))}


def _rotation_profile(sim, cfg, walls, omega, dtheta, start) -> tuple[dict, dict]:
    """Particle rotation about the axis over the residual window, binned by height.

    The rotation is a fraction of the bottom platen's: ``1`` = moves with the bottom
    platen, ``0`` = stays with the (non-rotating) top platen.  Bins are about one
    particle diameter high, from base plane to base plane.  The *jumps* are the
    differences between neighbours in the sequence (bottom platen = 1, bins, top
    platen = 0): the first and last are the slips of the particle layers next to
    the platens, the others the shear inside the specimen.  The shear band lies
    inside the specimen when the largest jump is an interior one.
    """
    if start is None:
        return {}, {}
    d0, t_start, _ = start
    turn = omega * (sim.time - t_start)
    if turn <= 0:
        return {}, {}
    # dtheta is measured about +z; the platen turns about -z (clockwise).
    frac = -(dtheta - d0) / turn
    z = sim.balls.pos[:, 2]
    zb = float(walls["bottom"].center[2])
    zt = float(walls["top"].center[2])
    nbins = max(3, int(round((zt - zb) / cfg.diameter)))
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
    b_rot, t_rot = float(filled[0]), float(filled[-1])
    return profile, {"bottom_layer_rotation": b_rot, "top_layer_rotation": t_rot,
                     "bottom_slip": float(jumps[0]), "top_slip": float(jumps[-1]),
                     "max_interior_jump": float(jumps[1:-1].max()) if len(jumps) > 2 else 0.0,
                     "band_inside": bool(len(jumps) > 2
                                         and jumps[1:-1].max() >= max(jumps[0], jumps[-1]))}


def run_pressure(cfg: RingShearConfig, stress: float, specimen: Path,
                 progress: Callable[[str, float], None] | None = None,
                 snapshot_dir: Path | None = None, threads: int | None = None) -> dict:
    """Load the prepared specimen, assign the microparameters, compress and shear at ``stress``.

    Returns a plain dict (picklable; the process pool sends it back) with the
    curve records, the residual strength and the run's diagnostics.
    """
    from agridem.analysis.strength import residual_strength

    cfg = cfg if cfg.k is not None else cfg.resolved()
    t0 = time.perf_counter()
    c0 = time.process_time()
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    sim = Simulation.load_checkpoint(specimen)
    # Paper 4.1.3: the residue's microparameters (kn = ks = k, mu; local damping 0.7,
    # viscous damping 0) are assigned to the settled specimen.
    sim.update_material(RESIDUE, kn=cfg.k, ks=cfg.k, mu=cfg.mu, local_damping=cfg.local_damping,
                        normal_damping_ratio=0.0, shear_damping_ratio=0.0)
    for wall_mat in (PLATEN, SIDE):
        sim.update_material(wall_mat, kn=cfg.k, ks=cfg.k)
    sim.set_pair_properties(RESIDUE, PLATEN, mu=cfg.platen_friction)
    info = compress(sim, cfg, stress, progress)
    t1 = time.perf_counter()
    out = shear(sim, cfg, stress, progress, snapshot_dir)
    t2 = time.perf_counter()
    rec = out["records"]
    u = np.array([r["displacement_m"] for r in rec])
    tau = np.array([r["shear_stress_pa"] for r in rec])
    sig = np.array([r["normal_stress_pa"] for r in rec])
    lo, hi = cfg.residual_window
    res = residual_strength(u, tau, (lo, min(hi, cfg.shear_displacement)), sig)
    shear_sig = sig[u >= min(cfg.record_interval * 2, 0.1 * cfg.shear_displacement)]
    dev = float(np.max(np.abs(shear_sig / stress - 1.0))) if len(shear_sig) else float("nan")
    return {
        "normal_stress_target_pa": stress,
        "records": rec,
        "residual": res.as_dict(),
        "servo_max_deviation": dev,
        "wall_s": t2 - t0,
        "compress_wall_s": t1 - t0,
        "shear_wall_s": t2 - t1,
        "cpu_s": time.process_time() - c0,
        "threads": _numba_threads(),
        "n_particles": sim.n_balls,
        "particle_density": float(sim.materials[sim.material_index(RESIDUE)].density),
        **info,
        **{k: v for k, v in out.items() if k != "records"},
    }


def _numba_threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _share_cores(running, workers: int) -> None:
    """Give this worker its share of the cores: ``cores // (pressures still running)``.

    The pressures finish at different times (12.5 kPa needs twice the cycles of 50 kPa);
    a worker left alone then uses the freed cores. Results do not depend on the thread
    count, so this changes the wall time only.
    """
    import numba

    want = min(_cores_per_worker(min(workers, int(running.value))),
               numba.config.NUMBA_NUM_THREADS)
    if want != numba.get_num_threads():
        numba.set_num_threads(want)


def _worker(cfg_dict: dict, stress: float, specimen: str, queue, index: int,
            snapshot_dir: str | None, threads: int | None, running=None,
            workers: int = 1) -> dict:
    cfg = RingShearConfig.from_dict(cfg_dict)

    def report(stage: str, value: float) -> None:
        if queue is not None:
            queue.put((index, stage, value))
        if running is not None:
            _share_cores(running, workers)

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = run_pressure(cfg, stress, Path(specimen), report,
                              Path(snapshot_dir) if snapshot_dir else None, threads)
    result["warnings"] = [str(w.message) for w in caught]
    return result


# ============================================================================ whole test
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
class RingShearResult:
    """What :func:`run_ring_shear` returns.

    ``curves``: a DataFrame with every record of every pressure (column
    ``normal_stress_target_pa`` tells them apart); ``runs``: per-pressure
    details; ``envelope``: the Mohr-Coulomb fit; ``summary``: what
    ``summary.json`` holds.
    """

    config: RingShearConfig
    curves: Any
    runs: list[PressureRun]
    envelope: Any
    specimen: dict
    summary: dict
    out: Path | None = None

    @property
    def phi_deg(self) -> float:
        return self.envelope.phi_deg

    @property
    def cohesion_pa(self) -> float:
        return self.envelope.cohesion_pa

    @property
    def r2(self) -> float:
        return self.envelope.r2

    @property
    def relative_error(self) -> float | None:
        return self.envelope.relative_error

    @property
    def residual_shear_stress_pa(self) -> list[float]:
        return [r.residual_shear_stress_pa for r in self.runs]


# Below about this many particles a step is too short for thread dispatch to pay
# (and on a shared machine spinning worker threads cost more than they gain).
THREADED_FROM_PARTICLES = 2000


def _cores_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def _default_threads(cfg: RingShearConfig, workers: int) -> int:
    """numba threads per worker: the cores shared out, one for small specimens."""
    if cfg.n_particles < THREADED_FROM_PARTICLES:
        return 1
    return _cores_per_worker(workers)


def _default_workers(n: int) -> int:
    return max(1, min(n, os.cpu_count() or 1))


def run_ring_shear(config: RingShearConfig | None = None, *, out=None, workers: int | None = None,
                   cache_dir=None, progress: bool = True, log: Callable[[str], None] | None = None,
                   vtk: bool = False, **overrides) -> RingShearResult:
    """Run the virtual ring shear test at every normal stress and fit the envelope.

    ``config`` (or keyword ``overrides`` of :class:`RingShearConfig`; ``quick=True``
    starts from :func:`quick_config`).  The specimen is prepared once (or reused
    from ``cache_dir``); the pressures run concurrently in ``workers`` processes
    (default: one per pressure, at most one per core), lowest stress (most cycles)
    first, each with ``cores // workers`` numba threads; as pressures finish, the
    workers still running take the freed cores (``cores // pressures left``), unless
    ``threads`` is set.  With ``out`` every output file is written there (see
    :func:`write_outputs`).
    """
    import pandas as pd

    from agridem.analysis.envelope import mohr_coulomb_fit

    t_start = time.perf_counter()
    if config is None:
        config = quick_config(**{k: v for k, v in overrides.items() if k != "quick"}) \
            if overrides.get("quick") else RingShearConfig(**overrides)
    elif overrides:
        config = dataclasses.replace(config, **overrides)
    cfg = config.resolved()
    say = log or (lambda s: None)
    n = len(cfg.pressures)
    workers = _default_workers(n) if workers is None else int(workers)
    if workers < 1:
        raise ConfigError(f"workers = {workers} must be >= 1")
    threads = cfg.threads or _default_threads(cfg, min(workers, n))
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        out_path.mkdir(parents=True, exist_ok=True)
    if vtk and out_path is not None and cfg.snapshots == 0:
        cfg = dataclasses.replace(cfg, snapshots=20)
    spec_path, spec_info = prepare_specimen(cfg, cache_dir, log=say, threads=threads)
    made_by = _specimen_commit(spec_info)
    say(("reusing" if spec_info.get("reused") else "prepared") + f" specimen {spec_path}"
        + (f" (prepared by commit {made_by[:10]})" if made_by else ""))

    def snap_dir(i: int) -> str | None:
        if out_path is None or not cfg.snapshots:
            return None
        return str(out_path / "vtk" / f"sigma_{_kpa(cfg.pressures[i])}kPa")

    results: list[dict | None] = [None] * n
    bar = _Progress(cfg, enabled=progress, log=None if progress else log)

    def finished(i: int, r: dict) -> None:
        results[i] = r
        say(f"sigma = {cfg.pressures[i] / 1e3:g} kPa done: residual tau = "
            f"{r['residual']['shear_stress_pa'] / 1e3:.3f} kPa, I_max = "
            f"{r['inertial_number_max']:.2g}, {r['wall_s']:.0f} s")
        if out_path is not None:  # partial result, so that a long run that dies keeps it
            part = {k: v for k, v in r.items() if k != "records"}
            (out_path / f"partial_{_kpa(cfg.pressures[i])}kPa.json").write_text(
                json.dumps(_jsonable(part), indent=1, default=str))
    try:
        if workers == 1:
            for i, p in enumerate(cfg.pressures):
                def report(stage, value, i=i):
                    bar.update(i, stage, value)
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    r = run_pressure(cfg, p, spec_path, report,
                                     Path(snap_dir(i)) if snap_dir(i) else None, threads)
                r["warnings"] = [str(w.message) for w in caught]
                finished(i, r)
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor
            from multiprocessing.managers import SyncManager

            from agridem.workers import die_with_parent

            ctx = mp.get_context("spawn")  # numba's threading layers are not fork-safe
            # The manager and the workers end with this process, even when it is killed.
            tie = (os.getpid(),)
            manager = SyncManager(ctx=ctx)
            manager.start(die_with_parent, tie)
            with manager:
                queue = manager.Queue()
                # Pressures not finished yet: a worker takes cores // min(workers, that)
                # threads as the others finish (unless the threads were set).
                running = manager.Value("i", n) if (
                    cfg.threads is None and cfg.n_particles >= THREADED_FROM_PARTICLES) else None
                # Lowest stress first: it needs the most cycles (1/sqrt(sigma)).
                order = sorted(range(n), key=lambda i: cfg.pressures[i])
                with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                         initializer=die_with_parent, initargs=tie) as pool:
                    futs = {pool.submit(_worker, cfg.to_dict(), cfg.pressures[i], str(spec_path),
                                        queue, i, snap_dir(i), threads, running, workers): i
                            for i in order}
                    pending = set(futs)
                    while pending:
                        while not queue.empty():
                            bar.update(*queue.get())
                        done = {f for f in pending if f.done()}
                        for f in done:
                            if running is not None:
                                running.value = running.value - 1
                            finished(futs[f], f.result())
                        pending -= done
                        time.sleep(0.2)
                    while not queue.empty():
                        bar.update(*queue.get())
    finally:
        bar.close()
    runs = []
    frames = []
    for r in results:
        df = pd.DataFrame(r["records"])
        df.insert(0, "normal_stress_target_pa", r["normal_stress_target_pa"])
        frames.append(df)
        info = {k: v for k, v in r.items() if k not in ("records", "residual")}
        runs.append(PressureRun(r["normal_stress_target_pa"], df, r["residual"], info))
        for w in r.get("warnings", []):
            warnings.warn(w, RuntimeWarning, stacklevel=2)
    curves = pd.concat(frames, ignore_index=True)
    sig = [r.residual["normal_stress_pa"] for r in runs]
    tau = [r.residual["shear_stress_pa"] for r in runs]
    envelope = (mohr_coulomb_fit(sig, tau, cfg.measured_phi_deg) if n >= 2 else None)
    wall_s = time.perf_counter() - t_start
    summary = _summary(cfg, runs, envelope, spec_info, wall_s, workers, threads)
    result = RingShearResult(cfg, curves, runs, envelope, spec_info, summary, out_path)
    if out_path is not None:
        write_outputs(result, out_path)
    return result


def _kpa(p: float) -> str:
    return f"{p / 1e3:g}".replace(".", "p")


def _summary(cfg, runs, envelope, spec_info, wall_s, workers, threads) -> dict:
    e = envelope
    return {
        "test": "ring_shear",
        "material": cfg.material,
        "k": cfg.k,
        "mu": cfg.mu,
        "quick": cfg.quick,
        "normal_stress_pa": [r.normal_stress_target_pa for r in runs],
        "normal_stress_measured_pa": [r.residual["normal_stress_pa"] for r in runs],
        "residual_shear_stress_pa": [r.residual["shear_stress_pa"] for r in runs],
        "residual_shear_stress_std_pa": [r.residual["std_pa"] for r in runs],
        "residual_window_m": list(cfg.residual_window),
        "phi_deg": e.phi_deg if e else None,
        "cohesion_pa": e.cohesion_pa if e else None,
        "r2": e.r2 if e else None,
        "measured_phi_deg": cfg.measured_phi_deg,
        "relative_error": e.relative_error if e else None,
        "relative_error_pct": e.relative_error_pct if e else None,
        "n_particles": cfg.n_particles,
        "diameter_m": cfg.diameter,
        "particle_density": spec_info.get("particle_density"),
        "bulk_density": spec_info.get("bulk_density"),
        "packing_fraction": spec_info.get("packing_fraction"),
        "inertial_number_max": max(r.info["inertial_number_max"] for r in runs),
        "inertial_number_per_run": [r.info["inertial_number_max"] for r in runs],
        "inertial_number_limit": cfg.inertial_number_limit,
        "shear_speed_m_s": [r.info["shear_speed_m_s"] for r in runs],
        "servo_max_deviation": [r.info["servo_max_deviation"] for r in runs],
        "servo_sample_rms_deviation": [r.info["servo_sample_rms_deviation"] for r in runs],
        "bottom_slip": [r.info.get("bottom_slip") for r in runs],
        "top_slip": [r.info.get("top_slip") for r in runs],
        "max_interior_jump": [r.info.get("max_interior_jump") for r in runs],
        "band_inside": [r.info.get("band_inside") for r in runs],
        "shear_displacement_m": cfg.shear_displacement,
        "steps_per_run": [r.info["compress_steps"] + r.info["shear_steps"] for r in runs],
        "wall_s": wall_s,
        "wall_s_per_run": [r.info["wall_s"] for r in runs],
        "cpu_s_per_run": [r.info["cpu_s"] for r in runs],
        "specimen_wall_s": 0.0 if spec_info.get("reused") else spec_info.get("wall_s"),
        "specimen_reused": bool(spec_info.get("reused")),
        "specimen_prepared_by": {"version": spec_info.get("version"),
                                 "commit": _specimen_commit(spec_info)},
        "workers": workers,
        "threads_per_worker": threads,
        "seed": cfg.seed,
        "version": __version__,
        "warnings": [w for r in runs for w in r.info.get("warnings", [])],
    }


def write_outputs(result: RingShearResult, out: Path) -> None:
    """summary.json, one CSV per pressure, the two figures, the profiles and manifest.json."""
    from agridem.analysis.plots import plot_envelope, plot_stress_displacement
    from agridem.io.manifest import write_manifest

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = result.config
    columns = ["displacement_m", "shear_stress_pa", "normal_stress_pa", "platen_height_m",
               "unbalanced_ratio", "coordination_number", "inertial_number", "specimen_height_m",
               "shear_stress_bottom_pa", "normal_stress_bottom_pa", "time_s", "step"]
    files = []
    for r in result.runs:
        name = f"rst_sigma_{_kpa(r.normal_stress_target_pa)}kPa.csv"
        r.curve[columns].to_csv(out / name, index=False, float_format="%.6g")
        files.append(name)
        prof = r.info.get("profile") or {}
        if prof:
            import pandas as pd

            pname = f"rst_profile_{_kpa(r.normal_stress_target_pa)}kPa.csv"
            pd.DataFrame(prof).to_csv(out / pname, index=False, float_format="%.6g")
            files.append(pname)
    plot_stress_displacement(result.curves, out / "stress_displacement.png",
                             title=f"Ring shear test, {cfg.material}"
                                   + (" (quick case)" if cfg.quick else ""),
                             window=cfg.residual_window)
    files.append("stress_displacement.png")
    if result.envelope is not None:
        plot_envelope(result.envelope, out / "envelope.png",
                      title=f"Failure envelope, {cfg.material}")
        files.append("envelope.png")
    if cfg.snapshots and (out / "vtk").is_dir():
        files.append("vtk/")
    summary = dict(result.summary)
    summary["files"] = files + ["manifest.json"]
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2))
    for p in out.glob("partial_*kPa.json"):  # superseded by summary.json
        p.unlink()
    write_manifest(out / "manifest.json", command="rst", config=cfg.to_dict(), seed=cfg.seed,
                   wall_s=result.summary["wall_s"],
                   threads=result.summary["threads_per_worker"],
                   extra={"workers": result.summary["workers"], "specimen": result.specimen})


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


class _Progress:
    """A rich progress bar per pressure (displacement in mm); silent when disabled."""

    def __init__(self, cfg: RingShearConfig, enabled: bool = True,
                 log: Callable[[str], None] | None = None):
        self.cfg = cfg
        self.bar = None
        self.log = log
        self.logged = [0.0] * len(cfg.pressures)
        if not enabled:
            return
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                            TextColumn("{task.fields[stage]}"),
                            TextColumn("{task.completed:.1f}/{task.total:.0f} mm"),
                            TimeElapsedColumn())
        self.tasks = [self.bar.add_task(f"sigma = {p / 1e3:g} kPa",
                                        total=cfg.shear_displacement * 1e3, stage="waiting")
                      for p in cfg.pressures]
        self.bar.start()

    def update(self, index: int, stage: str, value: float) -> None:
        if self.bar is None:
            # Without a bar, a log line every tenth of the shear displacement.
            step = 0.1 * self.cfg.shear_displacement
            due = value >= self.logged[index] + step - 1e-9
            if self.log is not None and stage == "shear" and due:
                self.logged[index] = value
                self.log(f"  sigma = {self.cfg.pressures[index] / 1e3:g} kPa: "
                         f"{value * 1e3:.0f} / {self.cfg.shear_displacement * 1e3:g} mm")
            return
        if stage == "shear":
            self.bar.update(self.tasks[index], completed=value * 1e3, stage="shearing")
        else:
            self.bar.update(self.tasks[index], stage=f"compressing {100 * value:.0f}%")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
