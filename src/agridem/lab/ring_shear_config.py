"""The ring shear test's parameters: :class:`RingShearConfig`, the quick case, the rate.

Every parameter of the virtual ring shear test (paper 3.1, 4.1) is a field of
:class:`RingShearConfig` (SI units; the defaults are the paper's set-up), validated
once when the config is made; :func:`quick_config` gives the reduced case of
``agridem rst --quick``. :func:`shear_rate_for` and :func:`inertial_number` tie the
shear rate to the inertial number (physics.md 4.5); :func:`specimen_packing` gives a
deposited specimen's packing and the particle density of the bulk density.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from agridem.errors import ConfigError
from agridem.lab.base import LabConfig, finite, whole
from agridem.lab.shear_test import paper_residue, residue_microparameters

__all__ = ["RingShearConfig", "QUICK", "quick_config", "inertial_number", "shear_rate_for",
           "SPECIMEN_PROCEDURE", "specimen_packing"]

#: Bumped whenever the specimen-preparation procedure changes, so that cached
#: specimens from an older procedure are not reused.
SPECIMEN_PROCEDURE = 2

_TRIANGULAR_FILL = {"triangular": 0.5, "rectangular": 1.0}


@dataclass
class RingShearConfig(LabConfig):
    """Every parameter of a virtual ring shear test (SI units).

    Material
        ``material``: a residue of the paper (``get_paper_material``); ``k`` and
        ``mu`` default to its Table 6 values, ``measured_phi_deg`` to Table 1.
        ``mu_roll``: the particles' rolling friction ``mu_r`` (physics.md 11; default the
        material's, 0 in the paper's linear model), assigned after packing like ``mu``; the
        walls keep theirs at 0, so only particle-particle contacts resist rolling.
        ``materials_file``: a materials file of the user's (the format of
        agridem/data/materials.toml, e.g. the ``materials.toml`` of ``agridem calibrate``)
        laid over the paper's: its values replace Table 6's.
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
        ratio is below ``equilibrium_ratio``. The servo's speed cap is set by
        ``compression_inertial_number`` (None: ``inertial_number_target``), so that a
        study of the shear rate can shear faster or slower from the same consolidation.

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
    mu_roll: float | None = None
    measured_phi_deg: float | None = None
    materials_file: str | None = None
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
    compression_inertial_number: float | None = None
    shear_band_diameters: float = 10.0
    shear_speed: float | None = None
    record_interval: float = 0.5e-3
    sample_every: int = 20
    renumber_interval: float = 5e-3
    snapshots: int = 0
    quick: bool = False
    threads: int | None = None

    TEST = "rst"
    SPECIMEN_PROCEDURE = SPECIMEN_PROCEDURE

    def normalise(self) -> None:
        self.pressures = tuple(float(p) for p in self.pressures)
        self.residual_window = (float(self.residual_window[0]), float(self.residual_window[1]))

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Every field in its accepted range (:class:`~agridem.lab.base.InvalidField`)."""
        self._validate_material()
        self._validate_vessel()
        self._validate_stages()

    def _validate_material(self) -> None:
        self._check_loading()
        if self.mu_roll is not None:
            self._non_negative("mu_roll")
        self._check_materials_file()
        self._check("n_particles", whole(self.n_particles) and self.n_particles >= 10,
                    "an integer >= 10")
        self._check_seed()
        self._positive("diameter", "m")
        self._positive("bulk_density", "kg/m^3")
        if self.particle_density is not None:
            self._positive("particle_density", "kg/m^3")
        self._check_threads()

    def _validate_vessel(self) -> None:
        if not 0 < self.r_inner < self.r_outer:
            raise ConfigError(f"radii r_inner = {self.r_inner}, r_outer = {self.r_outer} must "
                              "satisfy 0 < r_inner < r_outer")
        width = self.r_outer - self.r_inner
        self._check("diameter", self.diameter <= 0.5 * width,
                    f"at most half the ring width, {0.5 * width:g} m")
        self._check("n_ridges", whole(self.n_ridges) and self.n_ridges >= 0,
                    "an integer >= 0 (0: flat)")
        if self.n_ridges > 0:
            self._positive("ridge_height", "m")
        self._check("ridge_profile", self.ridge_profile in _TRIANGULAR_FILL,
                    f"one of {sorted(_TRIANGULAR_FILL)}")
        self._check("ridge_width_fraction", 0 < self.ridge_width_fraction <= 1, "(0, 1]")
        self._non_negative("platen_friction", "side_friction", "deposit_friction",
                           "deposit_damping_ratio")

    def _validate_stages(self) -> None:
        self._check("generation_packing", 0 < self.generation_packing < 0.38, "(0, 0.38)")
        self._positive("equilibrium_ratio")
        self._check("local_damping", 0 <= self.local_damping < 1, "[0, 1)")
        self._check("density_scale", self.density_scale >= 1, ">= 1")
        self._check("servo_gain", 0 < self.servo_gain < 1, "(0, 1)")
        self._positive("shear_displacement", "m")
        lo, hi = self.residual_window
        self._check("residual_window", 0 <= lo < hi, "0 <= lo < hi (m)")
        self._check("residual_window", lo < self.shear_displacement,
                    f"starts before the shear displacement {self.shear_displacement} m")
        self._positive("inertial_number_limit")
        self._check("inertial_number_target",
                    finite(self.inertial_number_target)
                    and 0 < self.inertial_number_target <= self.inertial_number_limit,
                    f"0 < I <= inertial_number_limit = {self.inertial_number_limit:g}, "
                    "the quasi-static limit")
        if self.compression_inertial_number is not None:
            self._positive("compression_inertial_number")
        self._positive("shear_band_diameters")
        if self.shear_speed is not None:
            self._positive("shear_speed", "m/s")
        self._positive("record_interval", "m")
        self._check("sample_every", whole(self.sample_every) and self.sample_every >= 1,
                    "an integer >= 1 step")
        self._check("renumber_interval",
                    finite(self.renumber_interval) and self.renumber_interval >= 0,
                    ">= 0 m (0: off)")
        self._check("snapshots", whole(self.snapshots) and self.snapshots >= 0, ">= 0")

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
        pm = paper_residue("rst", "material", self.material, "the ring shear test takes",
                           self.materials_file)
        return dataclasses.replace(self, material=pm.name, **residue_microparameters(
            self, pm, pm.measured_internal_friction_deg))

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
