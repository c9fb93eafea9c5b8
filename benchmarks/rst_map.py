"""The friction angle phi(mu, mu_r) of the quick ring shear (issue 25's map): the surface
a calibration of the ring shear angle searches.

Runs the quick ring shear of flax (Table 6 stiffness; the specimen is the same for every
point: mu and mu_r are assigned after packing) for every pair of sliding friction ``mu``
and rolling friction ``mu_r`` (physics.md 11), three normal stresses each, resumably
(``benchmarks/results/rst_map.json``), then prints the table, draws the contour plot
(``rst_map.png``), and reads off, for each residue's measured angle (Table 1), the
``(mu, mu_r)`` that reach it and the smallest ``mu_r`` that does.

Usage::

    python benchmarks/rst_map.py                      # the whole map (about 35 quick runs)
    python benchmarks/rst_map.py --mu 0.425 --mu-roll 0,0.1 --out /tmp/map.json
    python benchmarks/rst_map.py --report-only         # table and plot from the JSON
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from quick_ring_grid import load_results, point_key, run_grid

HERE = Path(__file__).resolve().parent
MU = (0.025, 0.05, 0.1, 0.25, 0.425, 0.7, 1.0)
MU_ROLL = (0.0, 0.05, 0.1, 0.2, 0.4)


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def grid(results: dict, mus, mrs, seed: int) -> np.ndarray:
    """phi (deg) as an array [mu_r, mu]; NaN where a point has not run."""
    phi = np.full((len(mrs), len(mus)), np.nan)
    for a, mr in enumerate(mrs):
        for b, mu in enumerate(mus):
            r = results.get(point_key({"mu": mu, "mu_roll": mr, "seed": seed}))
            if r is not None and r["phi_deg"] is not None:
                phi[a, b] = r["phi_deg"]
    return phi


def reach(phi: np.ndarray, mus, mrs, target: float) -> list[str]:
    """For each mu_r row, the mu at which phi crosses ``target`` (linear in log mu), or
    why it does not."""
    lines = []
    for a, mr in enumerate(mrs):
        row = phi[a]
        ok = np.isfinite(row)
        if not ok.any():
            continue
        x = np.log(np.asarray(mus)[ok])
        y = row[ok]
        if target > y.max():
            lines.append(f"mu_r {mr:g}: out of reach (max {y.max():.1f} deg)")
            continue
        if target < y.min():
            lines.append(f"mu_r {mr:g}: below the smallest mu ({y.min():.1f} deg)")
            continue
        i = int(np.argmax(y >= target))
        mu = float(np.exp(np.interp(target, [y[i - 1], y[i]], [x[i - 1], x[i]]))) if i > 0 \
            else float(np.exp(x[0]))
        lines.append(f"mu_r {mr:g}: mu = {mu:.3g}")
    return lines


def report(results: dict, mus, mrs, seed: int, png: Path | None) -> str:
    from agridem.presets import load_paper_materials

    phi = grid(results, mus, mrs, seed)
    head = "| mu_r \\ mu | " + " | ".join(f"{m:g}" for m in mus) + " |"
    rows = [head, "|" + "---|" * (len(mus) + 1)]
    for a, mr in enumerate(mrs):
        rows.append(f"| {mr:g} | " + " | ".join("-" if np.isnan(v) else f"{v:.1f}"
                                                 for v in phi[a]) + " |")
    lines = ["phi (deg), quick ring shear, flax stiffness, seed %d" % seed, *rows, ""]
    for name, pm in load_paper_materials().items():
        target = pm.measured_internal_friction_deg
        if pm.kind != "residue" or target is None:
            continue
        lines.append(f"{name} (measured {target:g} deg): " + "; ".join(reach(phi, mus, mrs, target)))
    if png is not None and np.isfinite(phi).sum() >= 4:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        x, y = np.meshgrid(mus, mrs)
        cs = ax.contourf(x, y, np.ma.masked_invalid(phi), levels=12, cmap="viridis")
        cl = ax.contour(x, y, np.ma.masked_invalid(phi), levels=[19, 22, 24, 26, 28],
                        colors="w", linewidths=0.8)
        ax.clabel(cl, fmt="%g deg", fontsize=8)
        ax.plot(x.ravel(), y.ravel(), "k.", ms=3)
        ax.set_xscale("log")
        ax.set_xlabel("sliding friction mu")
        ax.set_ylabel("rolling friction mu_r")
        ax.set_title("quick ring shear: friction angle (deg)")
        fig.colorbar(cs, ax=ax, label="phi (deg)")
        fig.tight_layout()
        fig.savefig(png, dpi=120)
        plt.close(fig)
        lines.append(f"plot: {png}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mu", type=_floats, default=MU)
    ap.add_argument("--mu-roll", type=_floats, default=MU_ROLL)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "rst_map.json")
    ap.add_argument("--cache-dir", type=Path, default=Path(".agridem_cache"))
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    points = [{"mu": mu, "mu_roll": mr, "seed": args.seed}
              for mr in args.mu_roll for mu in args.mu]
    results = load_results(args.out) if args.report_only else run_grid(
        points, args.out, args.cache_dir, args.workers)
    print(report(results, args.mu, args.mu_roll, args.seed, args.out.with_suffix(".png")))


if __name__ == "__main__":
    main()
