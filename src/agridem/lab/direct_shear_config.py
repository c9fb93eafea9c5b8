"""The direct shear test's parameters: :class:`DirectShearConfig` and the quick case.

Every parameter of the virtual direct shear test (paper 3.2, 4.2) is a field of
:class:`DirectShearConfig` (SI units; the defaults are the paper's set-up),
validated once when the config is made; :func:`quick_config` gives the reduced
case of ``agridem dst --quick``; :func:`shear_speed_for`, :func:`box_heights` and
:func:`ball_volume` are the shearing speed and the preparation's geometry.
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any

from agridem.errors import ConfigError
from agridem.lab.base import InvalidField, LabConfig, finite, whole
from agridem.lab.shear_test import paper_residue, residue_microparameters

__all__ = ["DirectShearConfig", "QUICK", "quick_config", "SPECIMEN_PROCEDURE", "ball_volume",
           "box_heights", "shear_speed_for"]

#: Bumped whenever the bed preparation changes, so that cached beds are not reused.
SPECIMEN_PROCEDURE = 3

@dataclass
class DirectShearConfig(LabConfig):
    """Every parameter of a virtual direct shear test (SI units).

    Materials
        ``residue`` (upper half): a crop residue of the paper; ``k`` (kn = ks) and
        ``mu`` default to its Table 6 values, ``measured_phi_deg`` to Table 2
        (interface angle against sandy loam). ``soil`` (lower half): a bonded soil
        of the paper (``sandy-loam``: Table 5, parallel bonds). The soil-residue
        contacts follow the package's surface property inheritance (harmonic
        stiffness, minimum friction: Table 7). ``residue_density``: the paper gives
        none; 388 kg/m^3 is what the paper-size ring shear derives from the measured
        bulk density (220 kg/m^3 at a packing of 0.567, docs/ring_shear.md).
        ``soil_density``: None = the preset's (2650 kg/m^3, an assumption).
        ``mu_roll``: the residue's rolling friction (None: the material's, 0 in the paper).
        ``soil_mu_roll``: the soil's rolling friction (None: the soil material's, 0 in
        Table 5): the knob for the soil's strength once its bonds are broken
        (docs/direct_shear.md). The soil-residue contacts inherit the smaller of the two
        (``min``, as for ``mu``), so it strengthens the soil, not the interface.
        ``materials_file``: a user's materials file laid over the paper's (residue and
        soil; the format of agridem/data/materials.toml).

    Box (paper 4.2.1)
        ``box_diameter`` 63.5 mm; cylinders friction ``side_friction`` (0), covers
        ``cover_friction`` (1). The upper cylinder is two half-cylinder meshes of
        ``segments_per_half`` facets. Lips of ``lip_width`` (None: the largest
        displacement plus two diameters) keep the particles in at the shear plane.
        The separator is a plate of ``separator_thickness`` (None: 0) whose lower face
        is the shear plane; the soil-residue contacts are off while it is in.

    Beds (paper 4.2.2)
        ``n_soil`` and ``n_residue`` spheres of ``diameter``, generated at random in
        loose clouds of packing ``generation_packing`` (soil in the lower half,
        residue above the separator) and dropped under gravity with friction
        ``deposit_friction`` and normal dashpots of ratio ``deposit_damping_ratio``
        (no local damping: the fall is a dynamic stage) until the mean unbalanced
        ratio is below ``equilibrium_ratio``; then the test damping (local
        ``local_damping``) and the soil lifted against the separator (no rest: each
        pressure's consolidation settles the beds). The residue falls with the stiffness
        ``deposit_stiffness`` whatever its ``k`` (the paper assigns the
        microparameters after packing), so the beds do not depend on ``k`` or ``mu``
        nor on which residue it is: one cached pair of beds serves them all.

    Consolidation (4.2.4)
        Servo (gain ``servo_gain``) on the bottom disk (up, soil against the
        separator) to the normal stress, bonding of the soil contacts with gap
        ``bond_gap`` (times the mean radius; 0 = touching contacts, PFC's default),
        bottom disk held. ``bond_stress``: bond at that seating stress instead and
        compress the bonded soil on to the normal stress (as [P&C04] and the UCS test
        do). With Table 5's bonds neither keeps them: docs/direct_shear.md;
        servo on the top disk (down, onto the residue); separator removed and the
        system settled again. "Settled": over ``settle_window`` steps the disk moved
        less than ``settle_tolerance`` diameters, the stress is within
        ``stress_tolerance`` of the target and the mean unbalanced ratio below
        ``equilibrium_ratio``; at most ``max_compress_steps`` per stage. Both servos'
        speed caps are ``I (H/d) sqrt(p/rho)`` with ``I`` = ``compression_inertial_number``
        (None: ``inertial_number_target``; docs/direct_shear.md has the study that chose
        the default) and ``H`` the bed's height.

    Shearing (4.2.4)
        The lower cylinder, bottom disk and lower lip move along +x at a constant
        speed that gives the inertial number ``inertial_number_target`` at the target
        stress (``I = v d / (h_b sqrt(p / rho))``, ``h_b = min(shear_band_diameters d,
        specimen height)``, ``rho`` the densest material's inertial density);
        ``shear_speed`` overrides it (warning above ``inertial_number_limit``). Shear
        to ``shear_strain`` x box diameter. Shear stress = horizontal force on the
        right half of the upper cylinder / box area (``area_correction``: divided by
        the halves' overlap area instead). Critical-state stress = mean over the last
        ``critical_fraction`` of the displacement. One CSV row per
        ``record_interval`` of displacement (means of samples every
        ``sample_every`` steps).
    """

    residue: str = "flax"
    soil: str = "sandy-loam"
    k: float | None = None
    mu: float | None = None
    mu_roll: float | None = None
    soil_mu_roll: float | None = None
    measured_phi_deg: float | None = None
    materials_file: str | None = None
    pressures: tuple[float, ...] = (12.5e3, 25e3, 40e3)
    n_soil: int = 6523
    n_residue: int = 7845
    diameter: float = 2.0e-3
    residue_density: float = 388.0
    soil_density: float | None = None
    seed: int = 1
    # box
    box_diameter: float = 0.0635
    side_friction: float = 0.0
    cover_friction: float = 1.0
    segments_per_half: int = 64
    lip_width: float | None = None
    separator_thickness: float | None = None
    # beds
    deposit_friction: float = 0.05
    deposit_damping_ratio: float = 0.5
    deposit_stiffness: float = 1.0e4
    generation_packing: float = 0.30
    equilibrium_ratio: float = 1e-3
    local_damping: float = 0.7
    # consolidation
    bond_gap: float = 0.0
    bond_stress: float | None = None
    servo_gain: float = 0.5
    settle_window: int = 2000
    settle_tolerance: float = 1e-3
    stress_tolerance: float = 0.01
    max_compress_steps: int = 400_000
    compression_inertial_number: float | None = None
    # shearing
    shear_strain: float = 0.15
    critical_fraction: float = 1.0 / 3.0
    area_correction: bool = False
    inertial_number_target: float = 9.7e-4
    inertial_number_limit: float = 1e-3
    shear_band_diameters: float = 10.0
    shear_speed: float | None = None
    record_interval: float = 0.2e-3
    sample_every: int = 20
    snapshots: int = 0
    quick: bool = False
    threads: int | None = None

    TEST = "dst"
    SPECIMEN_PROCEDURE = SPECIMEN_PROCEDURE

    def normalise(self) -> None:
        self.pressures = tuple(float(p) for p in self.pressures)

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Every field in its accepted range (:class:`~agridem.lab.base.InvalidField`)."""
        self._check_loading()
        for name in ("mu_roll", "soil_mu_roll"):
            if getattr(self, name) is not None:
                self._non_negative(name)
        self._check_materials_file()
        for name in ("n_soil", "n_residue"):
            self._check(name, whole(getattr(self, name)) and getattr(self, name) >= 20,
                        "an integer >= 20")
        self._check_seed()
        for name in ("diameter", "residue_density", "box_diameter", "deposit_stiffness",
                     "equilibrium_ratio", "inertial_number_limit", "shear_band_diameters",
                     "record_interval"):
            self._positive(name)
        if self.soil_density is not None:
            self._positive("soil_density", "kg/m^3")
        self._check("diameter", self.diameter <= 0.1 * self.box_diameter,
                    f"at most a tenth of the box diameter, {0.1 * self.box_diameter:g} m")
        self._check("shear_strain", finite(self.shear_strain) and 0 < self.shear_strain <= 0.3,
                    "0 < strain <= 0.3 (a fraction of the box diameter)")
        self._check("critical_fraction", 0 < self.critical_fraction <= 1, "(0, 1]")
        self._non_negative("side_friction", "cover_friction", "deposit_friction",
                           "deposit_damping_ratio")
        self._check("segments_per_half", whole(self.segments_per_half)
                    and self.segments_per_half >= 8, "an integer >= 8")
        if self.lip_width is not None:
            self._positive("lip_width", "m")
        if self.separator_thickness is not None:
            self._positive("separator_thickness", "m")
        self._check("generation_packing", 0 < self.generation_packing < 0.38, "(0, 0.38)")
        self._check("local_damping", 0 <= self.local_damping < 1, "[0, 1)")
        self._check("bond_gap", finite(self.bond_gap) and 0 <= self.bond_gap < 1,
                    "0..1 mean radii")
        self._check("servo_gain", 0 < self.servo_gain < 1, "(0, 1)")
        if self.bond_stress is not None:
            self._positive("bond_stress", "Pa")
        if self.compression_inertial_number is not None:
            self._check("compression_inertial_number",
                        finite(self.compression_inertial_number)
                        and 0 < self.compression_inertial_number <= 0.1,
                        "0 < I <= 0.1 (None: inertial_number_target)")
        self._check("inertial_number_target",
                    finite(self.inertial_number_target)
                    and 0 < self.inertial_number_target <= self.inertial_number_limit,
                    f"0 < I <= inertial_number_limit = {self.inertial_number_limit:g}")
        if self.shear_speed is not None:
            self._positive("shear_speed", "m/s")
        self._check("sample_every", whole(self.sample_every) and self.sample_every >= 1,
                    "an integer >= 1 step")
        self._check("snapshots", whole(self.snapshots) and self.snapshots >= 0, ">= 0")
        self._check_threads()

    # ------------------------------------------------------------------ derived values
    @property
    def radius(self) -> float:
        """Inner radius of the box (m)."""
        return 0.5 * self.box_diameter

    @property
    def area(self) -> float:
        """Cross-section of the box, pi D^2 / 4 (m^2)."""
        return math.pi * self.radius ** 2

    @property
    def shear_displacement(self) -> float:
        """Displacement at the end of the test: strain x box diameter (m)."""
        return self.shear_strain * self.box_diameter

    @property
    def critical_window(self) -> tuple[float, float]:
        """Displacement window of the critical-state stress (m): the last part of the curve."""
        u = self.shear_displacement
        return (u * (1.0 - self.critical_fraction), u)

    @property
    def lip(self) -> float:
        """Width of the lips (m)."""
        if self.lip_width is not None:
            return self.lip_width
        return self.shear_displacement + 2.0 * self.diameter

    @property
    def separator(self) -> float:
        """Thickness of the separator plate (m): 0 (its two faces at the shear plane) unless given."""
        return self.separator_thickness or 0.0

    @property
    def n_particles(self) -> int:
        return self.n_soil + self.n_residue

    def overlap_area(self, displacement: float) -> float:
        """Area common to two circles of the box's radius ``displacement`` apart (m^2)."""
        r = self.radius
        u = min(abs(displacement), 2 * r)
        return 2 * r * r * math.acos(u / (2 * r)) - 0.5 * u * math.sqrt(4 * r * r - u * u)

    def resolved(self) -> "DirectShearConfig":
        """A copy with ``k``, ``mu`` and ``measured_phi_deg`` from the material data."""
        pm = paper_residue("dst", "residue", self.residue, "the upper half takes",
                           self.materials_file)
        soil = self.soil_material()
        return dataclasses.replace(self, residue=pm.name, soil=soil.name,
                                   **residue_microparameters(
                                       self, pm, pm.measured_interface_friction_deg))

    def soil_material(self):
        """The soil's :class:`~agridem.engine.materials.Material` (its paper name kept)."""
        from agridem.presets import get_paper_material

        try:
            pm = get_paper_material(self.soil, self.materials_file)
        except ConfigError as exc:
            raise InvalidField("dst", "soil", self.soil, str(exc), choice=True) from None
        if pm.kind != "soil" or pm.material.pb_rmul <= 0:
            raise InvalidField("dst", "soil", self.soil,
                               f"it is a {pm.kind} without bonds; the lower half takes a bonded "
                               "soil (sandy-loam)", choice=True)
        m = pm.material
        if self.soil_density is not None:
            m = m.replace(density=self.soil_density)
        if self.soil_mu_roll is not None:
            m = m.replace(rolling_friction=self.soil_mu_roll)
        return m

    def specimen_key(self) -> dict:
        """What shapes the deposited beds (cache key): not k, mu, the residue or the stress."""
        keys = ("soil", "n_soil", "n_residue", "diameter", "residue_density", "soil_density",
                "seed", "box_diameter", "side_friction", "cover_friction", "segments_per_half",
                "lip_width", "separator_thickness", "deposit_friction", "deposit_damping_ratio", "deposit_stiffness",
                "generation_packing", "equilibrium_ratio", "local_damping", "shear_strain")
        d = {k: getattr(self, k) for k in keys}
        d["procedure"] = SPECIMEN_PROCEDURE
        return d


def quick_config(**overrides) -> DirectShearConfig:
    """The reduced direct shear case for demos and tests (``--quick``)."""
    params = dict(QUICK)
    params.update(overrides)
    params["quick"] = True
    return DirectShearConfig(**params)


#: The quick case: 4 mm spheres, an eighth of the counts (the same solid volume, so
#: the same bed heights), 16 spheres across the box; same box, procedure and
#: inertial-number limit as the paper-size test.
QUICK: dict[str, Any] = dict(
    n_soil=815,
    n_residue=981,
    diameter=4.0e-3,
    segments_per_half=48,
    settle_window=1000,
)


# ============================================================================ helpers
def shear_speed_for(cfg: DirectShearConfig, stress: float, height: float,
                    rho: float) -> tuple[float, float, list[str]]:
    """(speed, planned inertial number, warnings) of the shearing stage."""
    hb = min(cfg.shear_band_diameters * cfg.diameter, height)
    scale = hb * math.sqrt(stress / rho) / cfg.diameter
    speed = cfg.shear_speed if cfg.shear_speed is not None else cfg.inertial_number_target * scale
    planned = speed / scale
    notes = []
    if planned > cfg.inertial_number_limit:
        msg = (f"direct shear at {stress:g} Pa: shear speed {speed:.3g} m/s gives an inertial "
               f"number {planned:.2g} > {cfg.inertial_number_limit:g}; not quasi-static")
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
        notes.append(msg)
    return speed, planned, notes


def ball_volume(cfg: DirectShearConfig) -> float:
    """One particle's volume."""
    return math.pi / 6.0 * cfg.diameter ** 3


def box_heights(cfg: DirectShearConfig) -> tuple[float, float, float]:
    """(bottom disk, soil cloud top, upper collar top) heights for the preparation."""
    solid_soil = cfg.n_soil * ball_volume(cfg) / cfg.area
    solid_res = cfg.n_residue * ball_volume(cfg) / cfg.area
    # A bed dropped at low friction packs at about 0.6; at 0.48 the soil surface stays
    # below the shear plane, so the separator can be put in after the soil's fall.
    z_bottom = -(solid_soil / 0.48 + 0.5 * cfg.diameter)
    cloud = lambda solid: solid / cfg.generation_packing + 2.0 * cfg.diameter  # noqa: E731
    z_top = max(z_bottom + cloud(solid_soil), cloud(solid_res)) + 2.0 * cfg.diameter
    return z_bottom, z_bottom + cloud(solid_soil), z_top
