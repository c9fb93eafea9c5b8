"""Calibrated materials written out: agridem's ``materials.toml`` and input fragments for
PFC3D, YADE and LIGGGHTS.

A calibration ends with numbers (k, mu, mu_r, a density) that mean something only
with agridem's conventions attached. This module writes them in four dialects and
states the mapping in each file, so that a user who carries them to another code
gets the same contacts:

* :func:`materials_toml`: the format of ``agridem/data/materials.toml`` (every
  number an inline table with its source), readable wherever agridem reads that
  file;
* :func:`pfc3d_fragment`: PFC 5-7 commands (ball surface properties, the contact
  model assignment table);
* :func:`yade_fragment`: a Python fragment for YADE (materials and engines);
* :func:`liggghts_fragment`: LIGGGHTS commands (``hooke/stiffness`` per type pair).

The conventions mapped (docs/physics.md sections 3, 7, 11 and A-1):

* **stiffness**: agridem's (the paper's) ``k`` is the stiffness of a contact
  between two particles of that material; a mixed contact gets ``2 k1 k2 / (k1 +
  k2)``. PFC combines ball surface properties in series, so a PFC ball gets ``2 k``;
  YADE's ``FrictMat`` gives ``E R`` for two equal spheres and the same harmonic
  mean for a mixed pair, so ``young = k / R``; LIGGGHTS' ``hooke/stiffness`` takes the
  contact stiffness of each type pair directly, so the pairs are written out;
* **damping**: local (Cundall) damping 0.7, no dashpots. PFC ``damp``, YADE
  ``NewtonIntegrator(damping=...)`` are the same law; LIGGGHTS has no local damping
  (said in its fragment);
* **rolling resistance**: PFC ``rrlinear`` (``kr = ks Rbar^2``, limit ``mu_r Rbar
  Fn``); YADE's moment law with ``etaRoll = mu_r / 2`` and ``alphaKr = 1/4`` for
  equal spheres; LIGGGHTS ``epsd2`` (the same law, physics.md 11.9).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from agridem.engine.materials import Material, inherit

__all__ = ["MaterialEntry", "materials_toml", "pfc3d_fragment", "yade_fragment",
           "liggghts_fragment", "write_exports", "EXPORT_FILES"]

#: The files :func:`write_exports` writes, by dialect.
EXPORT_FILES = {"pfc3d": "pfc3d_materials.p3dat", "yade": "yade_materials.py",
                "liggghts": "liggghts_materials.in"}

#: Material fields written to materials.toml, in the data file's order.
_TOML_FIELDS = ("kn", "ks", "mu", "density", "local_damping", "normal_damping_ratio",
                "shear_damping_ratio", "rolling_friction", "pb_kn", "pb_ks", "pb_ten",
                "pb_coh", "pb_fa_deg", "pb_rmul", "pb_mcf")
_BOND_FIELDS = ("pb_kn", "pb_ks", "pb_ten", "pb_coh", "pb_fa_deg", "pb_rmul", "pb_mcf")


@dataclass(frozen=True)
class MaterialEntry:
    """One material to write: its :class:`Material`, what it is and where its numbers
    come from.

    ``kind``: ``"residue"`` or ``"soil"``; ``sources`` / ``notes``: field name -> text
    (a field without a source gets ``default_source``); ``paper``: paper data fields of
    materials.toml (``measured_internal_friction_deg``, ...) kept with the entry so that
    a lab test still compares against the measured angle; ``radius``: the particle
    radius the entry was calibrated with (m), which YADE's modulus needs.
    """

    name: str
    kind: str
    material: Material
    description: str = ""
    sources: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    paper: dict[str, float] = field(default_factory=dict)
    default_source: str = "agridem calibration"
    radius: float = 1.0e-3


def _num(x: float) -> str:
    """A TOML float that reads back to the same value (repr keeps every digit)."""
    s = repr(float(x))
    return s if ("e" in s or "." in s or "inf" in s or "nan" in s) else s + ".0"


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def materials_toml(entries: list[MaterialEntry], header: str = "") -> str:
    """The entries in the format of ``agridem/data/materials.toml`` (schema_version 1).

    Bond fields are written only for a bonding material (``pb_rmul > 0``), as in the
    data file; every number carries its source (and note, when there is one).
    """
    lines = [f"# {h}".rstrip() for h in header.splitlines()] if header else []
    lines += ["", "schema_version = 1", ""]
    for e in entries:
        m = e.material
        lines.append(f"[materials.{e.name}]")
        lines.append(f"kind = {_quote(e.kind)}")
        if e.description:
            lines.append(f"description = {_quote(e.description)}")
        for key in _TOML_FIELDS:
            if key in _BOND_FIELDS and not m.has_bonds:
                continue
            lines.append(_toml_number(key, getattr(m, key), e))
        for key, value in e.paper.items():
            lines.append(_toml_number(key, value, e))
        lines.append("")
    return "\n".join(lines)


def _toml_number(key: str, value: float, e: MaterialEntry) -> str:
    parts = [f"value = {_num(value)}", f"source = {_quote(e.sources.get(key, e.default_source))}"]
    if key in e.notes:
        parts.append(f"note = {_quote(e.notes[key])}")
    return f"{key} = {{ {', '.join(parts)} }}"


def _pairs(entries: list[MaterialEntry]):
    """Every unordered pair (including a material with itself) with its inherited contact."""
    for i, a in enumerate(entries):
        for b in entries[i:]:
            yield a, b, inherit(a.material, b.material)


def _residues_and_soils(entries):
    return [e for e in entries if e.kind == "residue"], [e for e in entries if e.kind == "soil"]


def pfc3d_fragment(entries: list[MaterialEntry]) -> str:
    """PFC 5-7 commands: one ball group per material, surface properties that inherit
    to agridem's contacts, parallel bonds for a bonding soil."""
    out = [
        "; agridem -> PFC3D (5.0-7.0 command syntax), written by agridem's report.",
        "; Stiffness: agridem's k is the contact stiffness between two particles of a",
        ";   material; PFC combines ball surface properties in series (kn1 kn2/(kn1+kn2)),",
        ";   so each ball gets 2k: two flax balls then touch with k, flax on soil with",
        ";   2 k1 k2/(k1+k2), agridem's (and the paper's Table 7) value.",
        "; Damping: local damping 'damp' as agridem's local_damping (0.7, PFC 6/7 default 0),",
        ";   no dashpots (dp_nratio = dp_sratio = 0).",
        "; Rolling: model rrlinear (kr = ks Rbar^2, limit rr_fric Rbar Fn), agridem's law;",
        ";   rr_fric is inherited as the minimum, as agridem does. With rr_fric 0 it is",
        ";   the linear model.",
        "; Walls: agridem gives platen/disk contacts friction 1 as a pair property (PFC's",
        ";   minimum rule would give the ball's fric): set it on the ball-facet contacts.",
        "; Assign groups to your balls first (ball group 'flax' range ...). The syntax is",
        ";   PFC 6's; check the keywords against your version's manual.",
        "contact cmat default type ball-ball model rrlinear property dp_nratio 0.0 "
        "dp_sratio 0.0",
        "contact cmat default type ball-facet model rrlinear property dp_nratio 0.0 "
        "dp_sratio 0.0",
    ]
    for e in entries:
        m = e.material
        g = f"range group '{e.name}'"
        out.append(f"; {e.name} ({e.kind}): k = {m.kn:.6g} / {m.ks:.6g} N/m, mu = {m.mu:.6g}, "
                   f"mu_r = {m.rolling_friction:.6g}")
        out.append(f"ball attribute density {m.density:.6g} damp {m.local_damping:.6g} {g}")
        out.append(f"ball property 'kn' {2 * m.kn:.6g} 'ks' {2 * m.ks:.6g} "
                   f"'fric' {m.mu:.6g} 'rr_fric' {m.rolling_friction:.6g} {g}")
    for e in entries:
        m = e.material
        if not m.has_bonds:
            continue
        out += [
            f"; {e.name}: parallel bonds (linearpbond; PFC's pbond has no rolling part,",
            ";   agridem keeps mu_r on the linear part only, physics.md A-24)",
            f"contact cmat add 1 model linearpbond property pb_kn {m.pb_kn:.6g} "
            f"pb_ks {m.pb_ks:.6g} pb_ten {m.pb_ten:.6g} pb_coh {m.pb_coh:.6g} "
            f"pb_fa {m.pb_fa_deg:.6g} pb_rmul {m.pb_rmul:.6g} pb_mcf {m.pb_mcf:.6g} "
            f"range group '{e.name}' matches 2",
            "contact cmat apply",
            f"contact method bond gap 0.0 range group '{e.name}' matches 2",
        ]
    out.append("; Inherited ball-ball contacts these give (agridem's values, for checking):")
    for a, b, p in _pairs(entries):
        out.append(f";   {a.name}-{b.name}: kn {p.kn:.6g} ks {p.ks:.6g} fric {p.mu:.6g}")
    return "\n".join(out) + "\n"


def yade_fragment(entries: list[MaterialEntry]) -> str:
    """A YADE Python fragment: one material per entry and the engines' damping."""
    rolling = any(e.material.rolling_friction > 0 for e in entries)
    out = [
        "# agridem -> YADE (Python), written by agridem's report.",
        "# Stiffness: Ip2_FrictMat_FrictMat_FrictPhys gives kn = 2 E1 R1 E2 R2/(E1 R1 + E2 R2),",
        "#   which is E R for two equal spheres and the harmonic mean of agridem's k for a",
        "#   mixed pair: young = k / R with the particle radius R the material was",
        "#   calibrated with; poisson is YADE's ks/kn ratio (not Poisson's ratio).",
        "# Friction: frictionAngle = atan(mu); YADE takes the minimum, as agridem.",
        "# Damping: NewtonIntegrator(damping=0.7) is the same local (Cundall) damping as",
        "#   agridem's local_damping (the sign of the mid-step velocity, physics.md 3.1).",
        "# Rolling: the moment law (Law2_ScGeom6D_CohFrictPhys_CohesionMoment) with",
        "#   etaRoll = mu_r / 2 (YADE's lever is R, PFC's and agridem's Rbar = R/2 for",
        "#   equal spheres) and alphaKr = 1/4 (kr = alphaKr ks R1 R2 = ks Rbar^2).",
        "# Parallel bonds have no YADE equivalent here: a bonding soil is written unbonded.",
        "import math",
        "from yade import O",
        "from yade.wrapper import "
        + ("CohFrictMat, " if rolling else "FrictMat, ") + "NewtonIntegrator",
        "",
        "materials = {}",
    ]
    for e in entries:
        m = e.material
        young = m.kn / e.radius
        common = (f"young={young:.6g}, poisson={m.ks / m.kn:.6g}, "
                  f"frictionAngle=math.atan({m.mu:.6g}), density={m.density:.6g}")
        out.append(f"# {e.name}: k = {m.kn:.6g} / {m.ks:.6g} N/m at R = {e.radius:.6g} m, "
                   f"mu = {m.mu:.6g}, mu_r = {m.rolling_friction:.6g}")
        if rolling:
            out.append(f"materials[{e.name!r}] = O.materials.append(CohFrictMat({common}, "
                       f"momentRotationLaw=True, etaRoll={m.rolling_friction / 2:.6g}, "
                       f"alphaKr=0.25, isCohesive=False, label={e.name!r}))")
        else:
            out.append(f"materials[{e.name!r}] = O.materials.append(FrictMat({common}, "
                       f"label={e.name!r}))")
    damping = entries[0].material.local_damping if entries else 0.7
    out += [
        "",
        "# In O.engines: InteractionLoop([...], ["
        + ("Ip2_CohFrictMat_CohFrictMat_CohFrictPhys()], "
           "[Law2_ScGeom6D_CohFrictPhys_CohesionMoment(useIncrementalForm=True, "
           "always_use_moment_law=True)])" if rolling else
           "Ip2_FrictMat_FrictMat_FrictPhys()], [Law2_ScGeom_FrictPhys_CundallStrack()])"),
        f"newton = NewtonIntegrator(damping={damping:.6g}, gravity=(0, 0, -9.81))",
    ]
    return "\n".join(out) + "\n"


def liggghts_fragment(entries: list[MaterialEntry]) -> str:
    """LIGGGHTS commands: atom type per material, the contact stiffness per type pair."""
    n = len(entries)
    out = [
        "# agridem -> LIGGGHTS 3.x, written by agridem's report.",
        "# Atom types: " + ", ".join(f"{i + 1} = {e.name}" for i, e in enumerate(entries)),
        "# Stiffness: gran model hooke/stiffness takes each type pair's contact stiffness;",
        "#   agridem's values are written out (k for a like pair, 2 k1 k2/(k1 + k2) mixed).",
        "# Damping: gamman = gammat = 0 (no dashpots, as agridem). LIGGGHTS has no local",
        "#   (Cundall) damping: agridem's quasi-static tests use 0.7; a LIGGGHTS run needs",
        "#   its own energy sink (dashpots or fix viscous), which changes the strength.",
        "# Rolling: rolling_friction epsd2 (kr = kt Reff^2, limit mu_r Reff |Fn|, no",
        "#   dashpot: agridem's and PFC's law; the stored torque is not re-oriented).",
        "# Parallel bonds: none in LIGGGHTS' public release; a bonding soil is unbonded here.",
        "pair_style gran model hooke/stiffness tangential history "
        "rolling_friction epsd2 absolute_damping on",
        "pair_coeff * *",
    ]
    table = {(i, j): None for i in range(n) for j in range(n)}
    for i, a in enumerate(entries):
        for j, b in enumerate(entries):
            table[i, j] = (inherit(a.material, b.material),
                           min(a.material.rolling_friction, b.material.rolling_friction))

    def matrix(name: str, value) -> str:
        vals = " ".join(f"{value(*table[i, j]):.6g}" for i in range(n) for j in range(n))
        return f"fix m_{name} all property/global {name} peratomtypepair {n} {vals}"

    out += [matrix("kn", lambda p, r: p.kn), matrix("kt", lambda p, r: p.ks),
            matrix("gamman", lambda p, r: 0.0), matrix("gammat", lambda p, r: 0.0),
            matrix("coefficientFriction", lambda p, r: p.mu),
            matrix("coefficientRollingFriction", lambda p, r: r)]
    for i, e in enumerate(entries):
        out.append(f"# type {i + 1} ({e.name}): density {e.material.density:.6g} kg/m^3 "
                   "(set it where the particles are inserted)")
    return "\n".join(out) + "\n"


def write_exports(entries: list[MaterialEntry], out: Path) -> dict[str, Path]:
    """The three fragments under ``out`` (:data:`EXPORT_FILES`); returns dialect -> path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    writers = {"pfc3d": pfc3d_fragment, "yade": yade_fragment, "liggghts": liggghts_fragment}
    paths = {}
    for dialect, write in writers.items():
        path = out / EXPORT_FILES[dialect]
        path.write_text(write(entries))
        paths[dialect] = path
    return paths

