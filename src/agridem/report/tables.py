"""The report's tables: the paper's beside agridem's, as pandas DataFrames.

Each builder takes a :class:`~agridem.report.study.Study` and returns a
:class:`Table` (an id for the CSV name, a title, the frame, a caption). Angles in
degrees (``_deg``), errors in per cent (``_pct``), stiffnesses in N/m. A cell agridem
did not compute is empty (NaN), and the caption says why.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from agridem.report.paper_data import SOIL, paper_residues, relative_error
from agridem.report.study import Study

__all__ = ["Table", "table4", "table6", "table7", "table8", "validation_table",
           "sensitivity_tables", "all_tables", "agridem_angle"]


@dataclass
class Table:
    """One table of the report: ``id`` (its CSV is ``tables/<id>.csv``), ``title``,
    the ``frame`` and a ``caption`` (plain text; the page shows it under the table)."""

    id: str
    title: str
    frame: Any  # pandas.DataFrame
    caption: str = ""


def _pct(x):
    return None if x is None else 100.0 * x


def agridem_angle(study: Study, test: str, residue: str) -> tuple[float | None, str]:
    """agridem's calibrated angle for ``residue`` and where it comes from.

    The calibration's own figure first (what it accepted, possibly a seed mean), else
    the run at the calibrated microparameters.
    """
    cal = study.calibrations.get(residue)
    value = None
    if cal is not None:
        value = cal.phi_rst_deg if test == "rst" else cal.phi_dst_deg
        if value is not None:
            return value, "calibration"
    run = study.run(test, residue, "calibrated")
    if run is not None and run.phi_deg is not None:
        return run.phi_deg, "run at the calibrated microparameters"
    return None, ""


def _paper_params_angle(study: Study, test: str, residue: str) -> float | None:
    run = study.run(test, residue, "paper")
    return run.phi_deg if run is not None else None


def _angle_table(study: Study, test: str) -> Any:
    import pandas as pd

    rows = []
    for name, p in paper_residues().items():
        measured = p.measured_rst_deg if test == "rst" else p.measured_dst_deg
        paper = p.paper_rst_deg if test == "rst" else p.paper_dst_deg
        ours, _ = agridem_angle(study, test, name)
        rows.append({
            "residue": name,
            "measured_deg": measured,
            "paper_pfc3d_deg": paper,
            "paper_relative_error_pct": _pct(relative_error(paper, measured)),
            "agridem_deg": ours,
            "agridem_relative_error_pct": _pct(relative_error(ours, measured)),
            "agridem_at_table6_deg": _paper_params_angle(study, test, name),
        })
    return pd.DataFrame(rows)


def _not_run(frame, column: str) -> list[str]:
    return [r for r, v in zip(frame["residue"], frame[column]) if v != v or v is None]


def table4(study: Study) -> Table:
    """Table 4: measured (Table 1) | paper PFC3D (Table 4) | agridem | relative error."""
    df = _angle_table(study, "rst")
    missing = _not_run(df, "agridem_deg")
    caption = ("Internal friction angle from the ring shear test. measured: Table 1; "
               "paper_pfc3d: Table 4 (relative errors are signed, (value - measured) / "
               "measured, recomputed from the printed angles); agridem: the calibrated microparameters (Table 6 below); "
               "agridem_at_table6: agridem with the paper's own Table 6 microparameters "
               "(the validation section).")
    if missing:
        caption += f" Not calibrated in this run: {', '.join(missing)}."
    return Table("table4_rst", "Table 4: ring shear internal friction angle", df, caption)


def table8(study: Study) -> Table:
    """Table 8: measured (Table 2) | paper PFC3D (Table 8) | agridem | relative error."""
    df = _angle_table(study, "dst")
    missing = _not_run(df, "agridem_deg")
    caption = ("Soil-residue interface friction angle from the direct shear test against "
               "sandy loam. measured: Table 2; paper_pfc3d: Table 8; agridem: the "
               "calibrated microparameters; agridem_at_table6: the paper's Table 6 "
               "microparameters.")
    if missing:
        caption += f" Not calibrated in this run: {', '.join(missing)}."
    return Table("table8_dst", "Table 8: direct shear interface friction angle", df, caption)


def _calibrated(study: Study, name: str) -> dict:
    cal = study.calibrations.get(name)
    return dict(cal.params) if cal is not None else {}


def table6(study: Study) -> Table:
    """Table 6: the paper's microparameters beside agridem's calibrated ones."""
    import pandas as pd

    rows = []
    for name, p in paper_residues().items():
        ours = _calibrated(study, name)
        cal = study.calibrations.get(name)
        rows.append({
            "residue": name, "paper_k_n_per_m": p.k, "paper_mu": p.mu,
            "agridem_k_n_per_m": ours.get("k"), "agridem_mu": ours.get("mu"),
            "agridem_mu_roll": ours.get("mu_roll"),
            "agridem_runs": cal.n_runs if cal is not None else None,
        })
    caption = ("Crop residue microparameters: k = kn = ks (agridem's convention, the "
               "paper's: the stiffness of a contact between two particles of the residue), "
               "mu the friction coefficient, mu_roll the rolling friction (physics.md 11; "
               "the paper's model had none). agridem: the calibration's values; empty where "
               "the residue was not calibrated or a parameter was held at its default.")
    return Table("table6_microparameters", "Table 6: crop residue microparameters",
                 pd.DataFrame(rows), caption)


def table7(study: Study) -> Table:
    """Table 7: the soil-residue interface (inheritance) from the paper's and agridem's
    residue microparameters."""
    import pandas as pd

    from agridem.engine.materials import inherit
    from agridem.presets import get_material

    soil = get_material(SOIL)
    rows = []
    for name, p in paper_residues().items():
        base = get_material(name)
        ours = _calibrated(study, name)
        row = {"residue": name, "paper_kn_n_per_m": p.table7_kn,
               "paper_ks_n_per_m": p.table7_ks, "paper_mu": p.table7_mu,
               "agridem_kn_n_per_m": None, "agridem_ks_n_per_m": None, "agridem_mu": None}
        if ours:
            k = ours.get("k", base.kn)
            mat = base.replace(kn=k, ks=k, mu=ours.get("mu", base.mu))
            c = inherit(mat, soil)
            row.update(agridem_kn_n_per_m=c.kn, agridem_ks_n_per_m=c.ks, agridem_mu=c.mu)
        rows.append(row)
    caption = ("Soil-residue interface microparameters by surface property inheritance "
               "(kn = 2 k1 k2 / (k1 + k2), mu = min; physics.md 7) with the sandy loam of "
               "Table 5. paper: as printed in Table 7; agridem: inherited from the "
               "calibrated residue.")
    return Table("table7_interface", "Table 7: soil-residue interface microparameters",
                 pd.DataFrame(rows), caption)


def validation_table(study: Study) -> Table:
    """agridem at the paper's Table 6 microparameters against the paper's PFC3D angles."""
    import pandas as pd

    paper = paper_residues()
    rows = []
    for run in study.runs:
        if run.role != "paper" or run.material not in paper:
            continue
        p = paper[run.material]
        theirs = p.paper_rst_deg if run.test == "rst" else p.paper_dst_deg
        measured = p.measured_rst_deg if run.test == "rst" else p.measured_dst_deg
        ours = run.phi_deg
        rows.append({
            "test": run.test, "residue": run.material,
            "k_n_per_m": run.summary.get("k"), "mu": run.summary.get("mu"),
            "quick_case": bool(run.summary.get("quick")),
            "measured_deg": measured, "paper_pfc3d_deg": theirs, "agridem_deg": ours,
            "difference_deg": None if ours is None else ours - theirs,
            "cohesion_pa": run.summary.get("cohesion_pa"), "r2": run.summary.get("r2"),
        })
    caption = ("The same microparameters in both codes (Table 6): the paper's PFC3D angle "
               "(Tables 4 and 8) and agridem's; the text beside the table says why they "
               "differ.")
    return Table("validation_table6", "Validation: agridem at the paper's microparameters",
                 pd.DataFrame(rows, columns=["test", "residue", "k_n_per_m", "mu",
                                             "quick_case", "measured_deg", "paper_pfc3d_deg",
                                             "agridem_deg", "difference_deg", "cohesion_pa",
                                             "r2"]),
                 caption)


def sensitivity_tables(study: Study) -> list[Table]:
    """One table per sensitivity analysis: the window stress per value and normal stress,
    and the envelope's angle where there were two stresses or more."""
    out = []
    for s in study.sensitivity:
        df = s.table.copy()
        keep = [c for c in ("param", "value", "normal_stress_pa", "shear_stress_pa",
                            "phi_deg", "cohesion_pa", "r2") if c in df.columns]
        df = df[keep].sort_values(["value", "normal_stress_pa"]).reset_index(drop=True)
        what = "residual" if s.test == "rst" else "critical-state"
        fixed = ", ".join(f"{k} = {v:g}" for k, v in s.fixed.items()
                          if isinstance(v, (int, float)))
        caption = (f"{'Ring' if s.test == 'rst' else 'Direct'} shear, {s.material}: the "
                   f"{what} shear stress as {s.param} varies"
                   + (f" ({fixed} held)" if fixed else "") + ".")
        title = f"Sensitivity ({'Figure ' + s.figure if s.figure else s.test}): {s.param}"
        out.append(Table(f"sensitivity_{s.test}_{s.material}_{s.param}", title, df, caption))
    return out


def all_tables(study: Study) -> list[Table]:
    """Every table of the report, in the page's order."""
    return [table4(study), table8(study), table6(study), table7(study),
            validation_table(study), *sensitivity_tables(study)]
