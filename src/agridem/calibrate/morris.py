"""A global sensitivity: Morris elementary effects over (k, mu, mu_r), through SALib.

The paper varies one parameter at a time (:mod:`agridem.calibrate.sensitivity`). Morris'
method (Morris 1991, with Campolongo et al.'s mu*) moves along ``trajectories`` random
paths through the whole box of ranges, one parameter per step, and reads from the
elementary effects of each parameter on the friction angle

* ``mu_star``: the mean absolute effect (how much the parameter matters),
* ``sigma``: their spread (how much its effect depends on the others, or is non-linear);

``trajectories * (parameters + 1)`` evaluations (16 for the default 4 trajectories of
three parameters), every normal stress of each a campaign task, all at once. ``k`` is
sampled on a log scale (its range spans two decades). SALib reads an elementary effect
per unit of the normalised range, so mu* is in degrees of phi over a parameter's whole
range (log10 k's for k) and the parameters compare directly.
Ranges default to Table 3's (k, mu) and 0-0.5 for mu_r. The sampling and the analysis
are SALib's (``SALib.sample.morris``, ``SALib.analyze.morris``), seeded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from agridem.calibrate.evaluate import points
from agridem.errors import ConfigError

__all__ = ["morris", "MorrisResult", "DEFAULT_RANGES"]

DEFAULT_RANGES = {"k": (7.5e2, 1.0e5), "mu": (0.025, 0.75), "mu_roll": (0.0, 0.5)}


@dataclass
class MorrisResult:
    """Morris' indices (``table``) and every evaluation (``samples``)."""

    test: str
    material: str
    params: tuple
    ranges: dict
    trajectories: int
    levels: int
    indices: list = field(default_factory=list)
    rows: list = field(default_factory=list)

    @property
    def table(self):
        import pandas as pd

        return pd.DataFrame(self.indices, columns=["param", "mu", "mu_star", "sigma",
                                                   "mu_star_conf", "unit"])

    @property
    def samples(self):
        import pandas as pd

        return pd.DataFrame(self.rows)

    def to_dict(self) -> dict:
        from agridem.lab.base import jsonable

        return jsonable({"method": "morris", "test": self.test, "material": self.material,
                         "params": list(self.params), "ranges": self.ranges,
                         "trajectories": self.trajectories, "levels": self.levels,
                         "indices": self.indices, "samples": self.rows})

    def write(self, directory) -> list[str]:
        """``morris_<test>``: indices CSV, samples CSV, JSON and the mu*-sigma plot."""
        from agridem.lab.runner import prepare_out, write_json

        out = prepare_out(directory, "--out")
        stem = f"morris_{self.test}"
        self.table.to_csv(out / f"{stem}.csv", index=False, float_format="%.9g")
        self.samples.to_csv(out / f"{stem}_samples.csv", index=False, float_format="%.9g")
        write_json(out / f"{stem}.json", self.to_dict())
        self.plot(out / f"{stem}.png")
        return [f"{stem}.csv", f"{stem}_samples.csv", f"{stem}.json", f"{stem}.png"]

    def plot(self, path: Path) -> None:
        """sigma against mu* with each parameter named (the usual Morris chart)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        for row in self.indices:
            ax.errorbar(row["mu_star"], row["sigma"], xerr=row["mu_star_conf"], fmt="o",
                        capsize=3)
            ax.annotate(f"{row['param']} ({row['unit']})", (row["mu_star"], row["sigma"]),
                        textcoords="offset points", xytext=(6, 4))
        top = max([r["mu_star"] + r["mu_star_conf"] for r in self.indices] + [1e-9])
        ax.plot([0, top], [0, top], ":", color="0.6", lw=1, label="sigma = mu*")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.set_xlabel("mu* (mean |elementary effect| on phi, deg)")
        ax.set_ylabel("sigma (deg)")
        ax.set_title(f"Morris screening, {self.test.upper()} {self.material} "
                     f"({self.trajectories} trajectories)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def _problem(params, ranges: dict) -> dict:
    bounds = []
    for p in params:
        if p not in DEFAULT_RANGES:
            raise ConfigError(f"params = {p!r} is not one of {', '.join(DEFAULT_RANGES)}")
        lo, hi = ranges.get(p, DEFAULT_RANGES[p])
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
            raise ConfigError(f"range of {p} = ({lo}, {hi}) must satisfy 0 <= lo < hi")
        if p == "k":
            if lo <= 0:
                raise ConfigError(f"range of k = ({lo}, {hi}) must be > 0 (a log scale)")
            lo, hi = math.log10(lo), math.log10(hi)
        bounds.append([lo, hi])
    return {"num_vars": len(params), "names": list(params), "bounds": bounds}


def morris(campaign, test: str, material: str, *, params=("k", "mu", "mu_roll"), ranges=None,
           trajectories: int = 4, levels: int = 4, quick: bool = True, seed: int = 1,
           **fixed) -> MorrisResult:
    """Morris' mu* and sigma of the friction angle over ``params`` (module doc).

    ``fixed``: config fields for every run (``pressures=``, ...), as in
    :func:`~agridem.calibrate.sensitivity.sensitivity`.
    """
    import numpy as np
    from SALib.analyze import morris as analyze
    from SALib.sample import morris as sample

    params = tuple(params)
    if len(params) < 2:
        raise ConfigError("params must name at least two of k, mu, mu_roll")
    if not (isinstance(trajectories, int) and trajectories >= 2):
        raise ConfigError(f"trajectories = {trajectories} is out of range (an integer >= 2)")
    if not (isinstance(levels, int) and levels >= 2 and levels % 2 == 0):
        raise ConfigError(f"levels = {levels} is out of range (an even integer >= 2)")
    ranges = {**DEFAULT_RANGES, **(ranges or {})}
    problem = _problem(params, ranges)
    x = sample.sample(problem, trajectories, num_levels=levels, seed=seed)
    from agridem.calibrate.sensitivity import base_params

    base = base_params(test, material)
    sets = []
    for row in x:
        values = {p: (10.0 ** v if p == "k" else float(v)) for p, v in zip(params, row)}
        sets.append({**base, **values})
    pts = points(campaign, test, material, sets, quick=quick, seeds=(seed,), overrides=fixed)
    failed = [pt for pt in pts if not pt.ok]
    if failed:
        raise ConfigError(f"morris: {len(failed)} of {len(pts)} evaluations failed, the first: "
                          f"{(failed[0].errors or ['no envelope (one normal stress?)'])[0]}")
    y = np.array([pt.phi_deg for pt in pts])
    res = analyze.analyze(problem, x, y, num_levels=levels, seed=seed, print_to_console=False)
    result = MorrisResult(test, material, params, {p: list(ranges[p]) for p in params},
                          trajectories, levels)
    for i, p in enumerate(params):
        result.indices.append({"param": p, "mu": float(res["mu"][i]),
                               "mu_star": float(res["mu_star"][i]),
                               "sigma": float(res["sigma"][i]),
                               "mu_star_conf": float(res["mu_star_conf"][i]),
                               "unit": "log10 k range" if p == "k" else "range"})
    for s, pt in zip(sets, pts):
        result.rows.append({**{p: s[p] for p in params}, "phi_deg": pt.phi_deg,
                            "cohesion_pa": pt.cohesion_pa, "r2": pt.r2})
    return result
