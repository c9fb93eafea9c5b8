"""Write a study's report: ``report.html``, ``report.md``, ``tables/*.csv``,
``figures/*.png``, ``materials.toml`` and ``exports/`` (PFC3D, YADE, LIGGGHTS).

:func:`write_report` needs only the study directory (``study.json`` and the files it
names, :mod:`agridem.report.study`); it runs no simulation, so a report can be rebuilt
after the fact (``agridem paper --report-only``) or from a study copied off a cluster.
"""
from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass
from pathlib import Path

from agridem.io.export import EXPORT_FILES, MaterialEntry, materials_toml, write_exports
from agridem.report.content import build_content
from agridem.report.paper_data import SOIL
from agridem.report.render import to_html, to_markdown
from agridem.report.study import Study, load_study

__all__ = ["ReportFiles", "write_report", "calibrated_entries"]


@dataclass
class ReportFiles:
    """Where the report's files are."""

    html: Path
    markdown: Path
    materials: Path
    tables: list[Path]
    figures: list[Path]
    exports: dict[str, Path]


def calibrated_entries(study: Study) -> list[MaterialEntry]:
    """The calibrated residues as materials (the paper's, with the calibrated k, mu and
    mu_r), followed by the soil as it is (Table 5), which the direct shear needs."""
    from agridem.presets import get_paper_material

    entries = []
    for name in study.residues:
        cal = study.calibrations.get(name)
        if cal is None or not cal.params:
            continue
        pm = get_paper_material(name)
        changes, sources, notes = {}, dict(pm.sources), dict(pm.notes)
        how = f"agridem paper calibration ({cal.path.parent.name})"
        if "k" in cal.params:
            changes.update(kn=cal.params["k"], ks=cal.params["k"])
        if "mu" in cal.params:
            changes["mu"] = cal.params["mu"]
        if "mu_roll" in cal.params:
            changes["rolling_friction"] = cal.params["mu_roll"]
        for key in changes:
            sources[key] = how
            notes.pop(key, None)
        angles = []
        if cal.phi_rst_deg is not None:
            angles.append(f"RST phi {cal.phi_rst_deg:.2f} deg (measured "
                          f"{pm.measured_internal_friction_deg:g})")
        if cal.phi_dst_deg is not None:
            angles.append(f"DST phi {cal.phi_dst_deg:.2f} deg (measured "
                          f"{pm.measured_interface_friction_deg:g})")
        if angles and "mu" in changes:
            notes["mu"] = "; ".join(angles)
        paper = {"measured_internal_friction_deg": pm.measured_internal_friction_deg,
                 "measured_interface_friction_deg": pm.measured_interface_friction_deg}
        entries.append(MaterialEntry(
            name, "residue", pm.material.replace(**changes),
            description=f"{pm.description}, calibrated by agridem", sources=sources,
            notes=notes, paper=paper, default_source=how))
    soil = get_paper_material(SOIL)
    entries.append(MaterialEntry(SOIL, "soil", soil.material, soil.description,
                                 dict(soil.sources), dict(soil.notes), default_source="Table 5"))
    return entries


def _header(study: Study) -> str:
    prov = study.index.get("provenance") or {}
    return ("Calibrated materials written by `agridem paper` "
            f"({_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, agridem "
            f"{prov.get('version', '?')}{' quick run' if study.index.get('quick') else ''}).\n"
            "Same format as agridem/data/materials.toml: pass this file to --materials.\n"
            "k = kn = ks is the contact stiffness between two particles of the material\n"
            "(the paper's convention, physics.md 7); the soil is Table 5's, unchanged.")


def write_report(study_dir: Path, out: Path | None = None) -> ReportFiles:
    """Build every file of the report of the study in ``study_dir`` (into ``out``, default
    the study directory itself)."""
    study = load_study(Path(study_dir))
    out = Path(out) if out is not None else Path(study_dir)
    out.mkdir(parents=True, exist_ok=True)
    entries = calibrated_entries(study)
    toml_text = materials_toml(entries, _header(study))
    materials = out / "materials.toml"
    materials.write_text(toml_text)
    exports = write_exports(entries, out / "exports")
    report = build_content(study, toml_text, EXPORT_FILES)
    tables = []
    (out / "tables").mkdir(exist_ok=True)
    for t in report.tables:
        path = out / "tables" / f"{t.id}.csv"
        t.frame.to_csv(path, index=False, float_format="%.6g")
        tables.append(path)
    figures = []
    (out / "figures").mkdir(exist_ok=True)
    for f in report.figures:
        path = out / "figures" / f"{f.id}.png"
        path.write_bytes(f.png)
        figures.append(path)
    html_path, md_path = out / "report.html", out / "report.md"
    html_path.write_text(to_html(report), encoding="utf-8")
    md_path.write_text(to_markdown(report), encoding="utf-8")
    return ReportFiles(html_path, md_path, materials, tables, figures, exports)
