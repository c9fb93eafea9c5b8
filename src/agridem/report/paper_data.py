"""The paper's numbers the report sets agridem's beside: Tables 1-8, from the package's
data file (``agridem/data/materials.toml``, where each number carries its table).

Nothing here is computed: these are the published values, each residue's row of
Tables 1, 2, 4, 6, 7 and 8, Table 3's sensitivity ranges and Table 5's soil.
"""
from __future__ import annotations

from dataclasses import dataclass

from agridem.presets import load_paper_materials, load_sensitivity

__all__ = ["PaperResidue", "RESIDUES", "SOIL", "paper_residues", "paper_residue",
           "table3", "relative_error"]

#: The crop residues of the paper, in its tables' order (Table 1).
RESIDUES = ("flax", "canola", "corn", "oats", "wheat")
#: The soil of the direct shear test (Table 5).
SOIL = "sandy-loam"


@dataclass(frozen=True)
class PaperResidue:
    """One residue's published row: measured angles (Tables 1, 2), the paper's PFC3D
    angles (Tables 4, 8), its microparameters (Table 6) and the interface (Table 7)."""

    name: str
    measured_rst_deg: float
    measured_dst_deg: float
    paper_rst_deg: float
    paper_dst_deg: float
    k: float
    mu: float
    table7_kn: float
    table7_ks: float
    table7_mu: float

    @property
    def paper_rst_error(self) -> float:
        """The paper's own relative error of Table 4 (fraction)."""
        return relative_error(self.paper_rst_deg, self.measured_rst_deg)

    @property
    def paper_dst_error(self) -> float:
        """The paper's own relative error of Table 8 (fraction)."""
        return relative_error(self.paper_dst_deg, self.measured_dst_deg)


def relative_error(value: float | None, reference: float | None) -> float | None:
    """``(value - reference) / reference``; None when either is missing."""
    if value is None or reference is None or reference == 0:
        return None
    return (float(value) - float(reference)) / float(reference)


def paper_residues() -> dict[str, PaperResidue]:
    """Every residue's published row, in the order of :data:`RESIDUES`."""
    materials = load_paper_materials()
    out = {}
    for name in RESIDUES:
        pm = materials[name]
        out[name] = PaperResidue(
            name=name,
            measured_rst_deg=pm.measured_internal_friction_deg,
            measured_dst_deg=pm.measured_interface_friction_deg,
            paper_rst_deg=pm.simulated_internal_friction_deg,
            paper_dst_deg=pm.simulated_interface_friction_deg,
            k=float(pm.material.kn), mu=float(pm.material.mu),
            table7_kn=pm.table7_kn, table7_ks=pm.table7_ks, table7_mu=pm.table7_mu)
    return out


def paper_residue(name: str) -> PaperResidue:
    """The published row of ``name`` (one of :data:`RESIDUES`)."""
    return paper_residues()[name]


def table3() -> dict:
    """Table 3: the sensitivity base values and ranges (k in N/m, mu), and section
    4.1.5's lower stiffness for the RST calibration."""
    s = load_sensitivity("rst")
    return {"k_base": s.k_base, "k_min": s.k_min, "k_max": s.k_max, "mu_base": s.mu_base,
            "mu_min": s.mu_min, "mu_max": s.mu_max, "calibration_k": s.calibration_k}
