"""One-at-a-time sensitivity of a lab test to one microparameter (paper 4.1.5, 4.2.5).

:func:`sensitivity` runs the test at every value of one parameter, the others at their
base values, every normal stress a task of the campaign (all at once, so that they
spread over the workers), and tabulates the residual (RST) or critical-state (DST)
shear stress per normal stress with the envelope of each value; :meth:`write` draws it
as the paper's Figures 8 and 9 (RST) and 13 and 14 (DST): the stress against the
parameter, one line per normal stress.

Base values and ranges (:data:`DEFAULTS`): the RST's are Table 3's (k = 7.5e4 N/m,
mu = 0.1; k 7.5e2-1e5 N/m, mu 0.025-0.75, from agridem/data/materials.toml); the
DST's base is the residue's RST-calibrated set (Table 6, as the paper's 4.2.5: "flax
residue microparameters calibrated from ring shear test were set as base values")
over the same ranges. ``mu_roll`` (rolling resistance, 0 in the paper) runs 0-0.5.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from agridem.calibrate.evaluate import points
from agridem.errors import ConfigError

__all__ = ["sensitivity", "SensitivityResult", "default_values", "base_params", "check_options",
           "PARAMS"]

#: The parameters a sensitivity runs over, and the values used when none are given.
PARAMS = ("k", "mu", "mu_roll")
_K_VALUES = (7.5e2, 2.5e3, 7.5e3, 2.5e4, 7.5e4, 1.0e5)
_MU_VALUES = (0.025, 0.05, 0.1, 0.25, 0.425, 0.75)
_MU_ROLL_VALUES = (0.0, 0.05, 0.1, 0.2, 0.35, 0.5)
_COLUMNS = ("param", "value", "normal_stress_pa", "shear_stress_pa", "phi_deg", "cohesion_pa",
            "r2", "normal_stress_measured_pa", "test", "material", "seed", "quick", "wall_s",
            "reused", "error")


def default_values(param: str) -> tuple[float, ...]:
    """The values tested when none are given: Table 3's range (k, mu), 0-0.5 (mu_roll)."""
    from agridem.presets import load_sensitivity

    study = load_sensitivity("rst")
    if param == "k":
        return tuple(v for v in _K_VALUES if study.k_min <= v <= study.k_max)
    if param == "mu":
        return tuple(v for v in _MU_VALUES if study.mu_min <= v <= study.mu_max)
    if param == "mu_roll":
        return _MU_ROLL_VALUES
    raise ConfigError(f"param = {param!r} is not one of {', '.join(PARAMS)}")


def base_params(test: str, material: str) -> dict:
    """The base values of the microparameters: Table 3 (RST), the residue's Table 6 (DST)."""
    from agridem.presets import get_paper_material, load_sensitivity

    if test == "rst":
        s = load_sensitivity("rst")
        return {"k": s.k_base, "mu": s.mu_base, "mu_roll": 0.0}
    if test == "dst":
        m = get_paper_material(material).material
        return {"k": m.kn, "mu": m.mu, "mu_roll": float(m.rolling_friction or 0.0)}
    if test == "synthetic":
        return {"k": 1.0e4, "mu": 0.3, "mu_roll": 0.0}
    raise ConfigError(f"test = {test!r} is not one of rst, dst")


@dataclass
class SensitivityResult:
    """The table of a sensitivity (``table``: pandas, one row per value and normal stress)."""

    test: str
    material: str
    param: str
    values: list
    base: dict
    rows: list = field(default_factory=list)

    @property
    def table(self):
        import pandas as pd

        return pd.DataFrame(self.rows, columns=list(_COLUMNS))

    def to_dict(self) -> dict:
        from agridem.lab.base import jsonable

        return jsonable({"test": self.test, "material": self.material, "param": self.param,
                         "values": self.values, "base": self.base,
                         "stress": "residual" if self.test == "rst" else "critical-state",
                         "rows": self.rows})

    def write(self, directory) -> list[str]:
        """``sensitivity_<test>_<param>``.csv, .json and .png into ``directory``."""
        from agridem.lab.runner import prepare_out, write_json

        out = prepare_out(directory, "--out")
        stem = f"sensitivity_{self.test}_{self.param}"
        self.table.to_csv(out / f"{stem}.csv", index=False, float_format="%.9g")
        write_json(out / f"{stem}.json", self.to_dict())
        self.plot(out / f"{stem}.png")
        return [f"{stem}.csv", f"{stem}.json", f"{stem}.png"]

    def plot(self, path: Path) -> None:
        """Stress against the parameter, one line per normal stress (Figures 8/9, 13/14)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        df = self.table
        fig, ax = plt.subplots(figsize=(6, 4.2))
        for sigma, group in df.groupby("normal_stress_pa"):
            g = group.sort_values("value")
            ax.plot(g["value"], g["shear_stress_pa"] / 1e3, "o-", label=f"{sigma / 1e3:g} kPa")
        if self.param == "k":
            ax.set_xscale("log")
        names = {"k": "particle stiffness k (N/m)", "mu": "friction coefficient mu",
                 "mu_roll": "rolling friction mu_r"}
        ax.set_xlabel(names.get(self.param, self.param))
        what = "residual" if self.test == "rst" else "critical-state"
        ax.set_ylabel(f"{what} shear stress (kPa)")
        ax.set_title(f"{self.test.upper()} sensitivity to {self.param}, {self.material}")
        ax.grid(alpha=0.3)
        ax.legend(title="normal stress", fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def check_options(test: str, param: str, values) -> list[float]:
    if test not in ("rst", "dst", "synthetic"):
        raise ConfigError(f"--test = {test!r} is not one of rst, dst")
    if param not in PARAMS:
        raise ConfigError(f"--param = {param!r} is not one of {', '.join(PARAMS)}")
    values = list(default_values(param) if values is None else values)
    if not values:
        raise ConfigError("--values must list at least one value")
    for v in values:
        ok = isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if param == "k"
                                                                    else v >= 0)
        if not ok:
            raise ConfigError(f"--values: {param} = {v} is out of range "
                              f"({'> 0 N/m' if param == 'k' else '>= 0'})")
    return [float(v) for v in values]


def sensitivity(campaign, test: str, material: str, param: str, values=None, *,
                quick: bool = True, seed: int = 1, **fixed) -> SensitivityResult:
    """``test`` on ``material`` at every value of ``param``, the rest at the base values.

    ``fixed``: config fields for every run (``pressures=``, ``shear_displacement=``,
    another microparameter's value, ...). Returns the table (see the module doc).
    """
    values = check_options(test, param, values)
    base = base_params(test, material)
    micro = {k: fixed.pop(k) for k in list(fixed) if k in PARAMS}
    base.update(micro)
    base.pop(param, None)
    sets = [{**base, param: v} for v in values]
    pts = points(campaign, test, material, sets, quick=quick, seeds=(seed,), overrides=fixed)
    result = SensitivityResult(test, material, param, values, base)
    nan = math.nan
    for v, pt in zip(values, pts):
        tail = (test, material, seed, quick, pt.wall_s, pt.reused)
        if pt.errors:
            values_row = (param, v, nan, nan, nan, nan, nan, nan, *tail, pt.errors[0])
            result.rows.append(dict(zip(_COLUMNS, values_row)))
            continue
        for sig, tau, meas in zip(pt.normal_stress_pa, pt.shear_stress_pa,
                                  pt.normal_stress_measured_pa):
            values_row = (param, v, sig, tau, pt.phi_deg, pt.cohesion_pa, pt.r2, meas, *tail,
                          None)
            result.rows.append(dict(zip(_COLUMNS, values_row)))
    return result
