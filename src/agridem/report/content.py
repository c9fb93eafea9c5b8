"""What the report says, independent of how it is written out (HTML or Markdown).

:func:`build_content` turns a :class:`~agridem.report.study.Study` into a
:class:`Report`: sections of paragraphs, tables, figures and preformatted blocks.
Paragraphs carry a small inline markup that both writers understand: ``**bold**``,
`` `code` `` and ``[text](href)`` links.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from agridem.report import figures as F
from agridem.report import tables as T
from agridem.report.checks import study_warnings
from agridem.report.study import Study

__all__ = ["Section", "Report", "build_content", "docs_link", "headline_table"]


@dataclass
class Section:
    """One section of the page."""

    id: str
    title: str
    paragraphs: list[str] = field(default_factory=list)
    tables: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    blocks: list[tuple[str, str]] = field(default_factory=list)  # (title, preformatted text)


@dataclass
class Report:
    title: str
    intro: list[str]
    headline: T.Table
    sections: list[Section]

    @property
    def tables(self) -> list:
        return [self.headline] + [t for s in self.sections for t in s.tables]

    @property
    def figures(self) -> list:
        return [f for s in self.sections for f in s.figures]


def docs_link(name: str) -> str:
    """``[docs/<name>](file:///.../docs/<name>)`` when agridem runs from a checkout that has
    the file, else the bare name (the page must work offline; GitHub is not assumed)."""
    here = Path(__file__).resolve().parents[3] / "docs" / name
    return f"[docs/{name}]({here.as_uri()})" if here.exists() else f"`docs/{name}`"


def headline_table(study: Study) -> T.Table:
    """Both angles per residue: measured | paper PFC3D | agridem, ring and direct shear."""
    import pandas as pd

    t4, t8 = T.table4(study).frame, T.table8(study).frame
    df = pd.DataFrame({
        "residue": t4["residue"],
        "rst_measured_deg": t4["measured_deg"], "rst_paper_pfc3d_deg": t4["paper_pfc3d_deg"],
        "rst_agridem_deg": t4["agridem_deg"],
        "rst_agridem_error_pct": t4["agridem_relative_error_pct"],
        "dst_measured_deg": t8["measured_deg"], "dst_paper_pfc3d_deg": t8["paper_pfc3d_deg"],
        "dst_agridem_deg": t8["agridem_deg"],
        "dst_agridem_error_pct": t8["agridem_relative_error_pct"],
    })
    return T.Table("headline", "Headline: friction angles, measured, the paper's PFC3D and "
                   "agridem", df, "rst: ring shear internal friction angle (Tables 1, 4); "
                   "dst: soil-residue interface angle (Tables 2, 8); agridem: calibrated. "
                   "Empty: not calibrated in this run.")


def _intro(study: Study) -> list[str]:
    idx = study.index
    prov = idx.get("provenance") or {}
    quick = bool(idx.get("quick"))
    residues = ", ".join(study.residues) or "none"
    out = [f"This page reproduces the study of crop residues sheared in the ring shear (RST) "
           f"and direct shear (DST) tests and rebuilt in PFC3D, with agridem: sensitivity, "
           f"calibration against the measured angles (Tables 1 and 2), and agridem at the "
           f"paper's own microparameters (Table 6). Residues: {residues}."]
    wall = prov.get("wall_s")
    n = prov.get("n_simulations")
    out.append(("**Quick run** (`agridem paper --quick`): the quick cases and a reduced plan; "
                "the numbers are not the paper-size ones. " if quick else
                "**Paper-size run** (`agridem paper`). ")
               + (f"Wall time {_duration(wall)}" if wall is not None else "")
               + (f", {n} simulations" if n is not None else "")
               + (f" ({prov.get('n_reused')} reused from the store)"
                  if prov.get("n_reused") else "") + ".")
    if idx.get("complete") is False:
        out.append(f"**Not complete**: this page shows what had finished by "
                   f"{prov.get('finished_utc', '?')}; the job goes on (or was stopped), and "
                   "the same command again resumes it from the campaign's store.")
    if idx.get("reductions"):
        out.append("What this run left out or reduced: " + "; ".join(idx["reductions"]) + ".")
    return out


def _duration(s: float) -> str:
    s = float(s)
    return f"{s:.0f} s" if s < 120 else f"{s:.0f} s ({s / 60:.1f} min)"


def _sensitivity_section(study: Study) -> Section:
    sec = Section("sensitivity", "1. Sensitivity (Figures 8, 9, 13, 14)")
    sec.paragraphs.append(
        "One parameter at a time, as the paper (Table 3's base values and ranges): the "
        "ring shear's residual stress and the direct shear's critical-state stress "
        "against the particle stiffness k and the friction coefficient mu. The paper found "
        "mu influential and k not above 2.5e3 N/m in the RST, and both influential in the "
        "DST.")
    if not study.sensitivity:
        sec.paragraphs.append("No sensitivity analysis in this run.")
    for s in study.sensitivity:
        sec.figures.append(F.sensitivity_figure(s))
    sec.tables += T.sensitivity_tables(study)
    return sec


def _flax_figures(study: Study, test: str, numbers: tuple[str, str]) -> list:
    run = study.run(test, "flax", "calibrated")
    note = ""
    if run is None:
        run = study.run(test, "flax", "paper")
        note = "(No calibrated run of flax in this study: agridem at the paper's Table 6.)"
    if run is None or not len(run.curves):
        return []
    paper_run = study.run(test, "flax", "paper")
    return [F.curves_figure(run, numbers[0], note),
            F.envelope_figure(run, numbers[1], paper_run, note)]


def _calibration_paragraphs(study: Study, test: str) -> list[str]:
    out = []
    for name in study.residues:
        cal = study.calibrations.get(name)
        if cal is None:
            continue
        phi = cal.phi_rst_deg if test == "rst" else cal.phi_dst_deg
        target = cal.target_rst_deg if test == "rst" else cal.target_dst_deg
        if phi is None:
            if target is not None:
                out.append(f"**{name}**: not run (the ring shear's target was out of reach).")
            continue
        params = ", ".join(f"{k} = {v:.4g}" for k, v in sorted(cal.params.items()))
        extra = f"; {cal.n_runs} evaluations in all" if cal.n_runs is not None else ""
        state = ("target reached" if cal.reached.get(test) else
                 "**target out of reach**" if cal.reached.get(test) is False else "")
        out.append(f"**{name}**: phi = {phi:.2f} deg against {target:g} deg "
                   f"({state}) with {params}{extra}.")
        out += [f"{name}: {m}" for m in cal.messages if m.startswith(test)]
    return out


def _rst_section(study: Study) -> Section:
    sec = Section("rst", "2. Ring shear calibration (Table 4, Figures 10, 11)")
    sec.paragraphs.append(
        "The friction coefficient mu (and the rolling friction mu_r where mu alone cannot "
        "reach the measured angle) searched until the ring shear angle matches Table 1; "
        f"the procedure is the paper's section 4.1.5, its implementation in "
        f"{docs_link('ring_shear.md')}.")
    sec.paragraphs += _calibration_paragraphs(study, "rst")
    sec.tables.append(T.table4(study))
    sec.figures += _flax_figures(study, "rst", ("10", "11"))
    return sec


def _dst_section(study: Study) -> Section:
    sec = Section("dst", "3. Direct shear calibration (Tables 6, 7, 8, Figures 15, 16)")
    sec.paragraphs.append(
        "With the ring shear's mu (and mu_r) fixed, the stiffness k searched until the "
        "interface angle against the sandy loam matches Table 2 (section 4.2.5); the "
        f"interface follows by inheritance (Table 7). Procedure: {docs_link('direct_shear.md')}.")
    sec.paragraphs += _calibration_paragraphs(study, "dst")
    sec.tables += [T.table8(study), T.table6(study), T.table7(study)]
    sec.figures += _flax_figures(study, "dst", ("15", "16"))
    for name in study.residues:
        cal = study.calibrations.get(name)
        fig = F.calibration_figure(cal) if cal is not None else None
        if fig is not None:
            sec.figures.append(fig)
    return sec


def _validation_section(study: Study) -> Section:
    sec = Section("validation", "4. Validation: agridem at the paper's microparameters")
    table = T.validation_table(study)
    sec.tables.append(table)
    df = table.frame
    for test, doc, why in (
        ("rst", "ring_shear.md",
         "uniform frictional spheres without rolling resistance level off near 19-23 deg "
         "at the critical state however large mu is, and the paper's own Table 4 gives "
         "19 deg to residues with mu = 0.05, so something besides particle friction (the "
         "serrations' interlock, the platen friction in the torque, the torque's sampling) "
         "carried much of the strength in its PFC3D model; the paper does not describe it "
         "well enough to rebuild it. agridem's calibration therefore needs a larger mu than "
         "Table 6 and, for flax's 26 deg, rolling resistance (physics.md 11.12)"),
        ("dst", "direct_shear.md",
         "agridem's interface angle is that of a sphere layer sliding on a sphere layer with "
         "the inherited mu plus their interlocking; Table 5's bonds all break before the "
         "shearing (the soil is a granular bed by then); the paper's Table 8 gives oats "
         "(interface mu = 0.05) 41.5 deg, which friction at the interface cannot carry "
         "(tan 41.5 deg = 0.88): the paper's right-half force must have carried the "
         "residue's lateral pressure or jammed particles. agridem's calibrated k and mu are "
         "therefore well above Table 6")):
        rows = df[df["test"] == test] if len(df) else df
        if not len(rows):
            continue
        diffs = ", ".join(f"{r.residue} {r.agridem_deg:.1f} against {r.paper_pfc3d_deg:g} deg"
                          for r in rows.itertuples() if r.agridem_deg == r.agridem_deg
                          and r.agridem_deg is not None)
        sec.paragraphs.append(
            f"**{test.upper()}**: {diffs}. Why they differ: {why}. Details: {docs_link(doc)}.")
    if not len(df):
        sec.paragraphs.append("No run at the paper's microparameters in this study.")
    return sec


def _materials_section(materials_toml: str, exports: dict[str, str]) -> Section:
    sec = Section("materials", "5. The calibrated materials")
    sec.paragraphs.append(
        "`materials.toml` beside this page holds the calibrated residues (and the soil, "
        "unchanged) in the format of agridem's own data file, for `--materials`. The same "
        "parameters for other codes, with the conventions mapped in each file's header "
        "(stiffness convention, damping, rolling resistance; docs/physics.md sections 3, 7, "
        "11): " + ", ".join(f"`exports/{n}`" for n in exports.values()) + ".")
    sec.blocks.append(("materials.toml", materials_toml))
    return sec


def _warnings_section(study: Study) -> Section:
    sec = Section("warnings", "Warnings")
    ws = study_warnings(study)
    if not ws:
        sec.paragraphs.append("None: no run reported a warning, every inertial number stayed "
                              "below its limit, no platen slipped above the limit, no "
                              "particle escaped, every calibration reached its target.")
    for w in ws:
        sec.paragraphs.append(f"**{w.kind}** ({w.where}): {w.text}")
    return sec


def _provenance_section(study: Study) -> Section:
    prov = dict(study.index.get("provenance") or {})
    sec = Section("provenance", "Provenance")
    git = prov.get("git") or {}
    machine = prov.get("machine") or {}
    lines = [
        f"agridem {prov.get('version', '?')}, commit {git.get('commit') or 'not recorded'}"
        + (" (with uncommitted changes)" if git.get("dirty") else ""),
        f"machine: {machine.get('hostname', '?')}, {machine.get('cpu_model', '?')}, "
        f"{machine.get('cpu_count', '?')} cores, {machine.get('platform', '?')}, "
        f"Python {machine.get('python', '?')}",
        f"command: {prov.get('command', '?')}",
        f"started {prov.get('started_utc', '?')}, finished {prov.get('finished_utc', '?')}",
        f"wall time {prov.get('wall_s', float('nan')):.1f} s; CPU time of the simulations "
        f"{prov.get('cpu_s', float('nan')):.1f} s (sum of every run's processes)",
        f"simulations: {prov.get('n_simulations', '?')} tasks ({prov.get('n_run', '?')} run "
        f"now, {prov.get('n_reused', '?')} reused from the store, "
        f"{prov.get('n_failed', 0)} failed)",
        f"seeds: {', '.join(str(s) for s in prov.get('seeds') or []) or '?'}",
        f"scheduler: {prov.get('scheduler') or 'local cluster'}, workers "
        f"{prov.get('workers', '?')}",
    ]
    sec.blocks.append(("run", "\n".join(lines)))
    return sec


def build_content(study: Study, materials_toml: str = "",
                  exports: dict[str, str] | None = None) -> Report:
    """The report of ``study`` (the materials TOML and export names for section 5)."""
    sections = [_sensitivity_section(study), _rst_section(study), _dst_section(study),
                _validation_section(study), _materials_section(materials_toml, exports or {}),
                _warnings_section(study), _provenance_section(study)]
    title = "agridem: the crop residue study" + (" (quick run)" if study.index.get("quick")
                                                 else "")
    return Report(title, _intro(study), headline_table(study), sections)

