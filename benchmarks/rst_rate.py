"""The quasi-static criterion of the ring shear, measured (issue 25): residual strength
against the inertial number of the shear.

Shears the quick ring of flax (mu = 0.425) and canola (mu = 0.05) at inertial numbers
from 1e-4 to 1e-1, two seeds each, three normal stresses, from the same consolidation
(the servo's speed cap stays at the default inertial number:
``compression_inertial_number``), resumably (``benchmarks/results/rst_rate.json``), and
prints tau_res / its slow limit (the mean of the two slowest rates) per pressure, with
the seed scatter, and the friction angle against I (plot ``rst_rate.png``).

Usage::

    python benchmarks/rst_rate.py
    python benchmarks/rst_rate.py --inertial 1e-3,1e-2 --seeds 1 --materials flax:0.425
    python benchmarks/rst_rate.py --report-only
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from quick_ring_grid import load_results, point_key, run_grid

HERE = Path(__file__).resolve().parent
RATES = (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 3e-4, 1e-4)  # fast first: the slow ones cost most
COMPRESSION_I = 9.7e-4  # the default consolidation, the same for every rate


def point(material: str, mu: float, rate: float, seed: int) -> dict:
    return {"material": material, "mu": mu, "seed": seed, "inertial_number_target": rate,
            "inertial_number_limit": max(1e-3, rate),
            "compression_inertial_number": COMPRESSION_I}


def report(results: dict, materials, rates, seeds, png: Path | None) -> str:
    lines = []
    series = {}
    for material, mu in materials:
        table = {}
        for rate in rates:
            runs = [results.get(point_key(point(material, mu, rate, s))) for s in seeds]
            runs = [r for r in runs if r is not None]
            if runs:
                table[rate] = runs
        if not table:
            continue
        done = sorted(table)
        slow = done[:2] if len(done) >= 2 else done[:1]
        # The slow limit per pressure: the mean of every run at the two slowest rates.
        ref = np.mean([r["residual_shear_stress_pa"] for x in slow for r in table[x]], axis=0)
        lines.append(f"{material} (mu = {mu:g}); slow limit from I = "
                     + ", ".join(f"{x:g}" for x in slow) + ": tau_res "
                     + " / ".join(f"{t / 1e3:.3f}" for t in ref) + " kPa")
        lines.append("| I | tau_res / slow limit (per pressure, mean of seeds) | "
                     "seed scatter (SE, %) | phi (deg) | I_max | shear steps |")
        lines.append("|---|---|---|---|---|---|")
        for rate in done:
            tau = np.array([r["residual_shear_stress_pa"] for r in table[rate]])
            ratio = tau.mean(axis=0) / ref
            se = (tau.std(axis=0, ddof=1) / np.sqrt(len(tau)) / ref * 100 if len(tau) > 1
                  else np.full(tau.shape[1], np.nan))
            phis = [r["phi_deg"] for r in table[rate]]
            lines.append(f"| {rate:g} | " + " / ".join(f"{x:.3f}" for x in ratio) + " | "
                         + " / ".join("-" if np.isnan(x) else f"{x:.1f}" for x in se) + " | "
                         + " / ".join(f"{p:.2f}" for p in phis) + " | "
                         + f"{max(r['inertial_number_max'] for r in table[rate]):.2g} | "
                         + f"{int(np.mean([max(r['shear_steps']) for r in table[rate]]))} |")
            series.setdefault(material, []).append((rate, float(np.mean(phis))))
        lines.append("")
    if png is not None and series:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.0, 4.0))
        for material, pts in series.items():
            x, y = zip(*pts)
            ax.semilogx(x, y, "o-", label=material)
        ax.axvline(1e-3, color="0.6", ls="--", lw=0.8)
        ax.set_xlabel("inertial number of the shear I")
        ax.set_ylabel("friction angle (deg)")
        ax.set_title("quick ring shear: rate dependence")
        ax.legend()
        fig.tight_layout()
        fig.savefig(png, dpi=120)
        plt.close(fig)
        lines.append(f"plot: {png}")
    return "\n".join(lines)


def _materials(text: str):
    return tuple((m.split(":")[0], float(m.split(":")[1])) for m in text.split(","))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inertial", type=lambda s: tuple(float(x) for x in s.split(",")),
                    default=RATES)
    ap.add_argument("--seeds", type=lambda s: tuple(int(x) for x in s.split(",")),
                    default=(1, 2))
    ap.add_argument("--materials", type=_materials, default=(("flax", 0.425), ("canola", 0.05)))
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "rst_rate.json")
    ap.add_argument("--cache-dir", type=Path, default=Path(".agridem_cache"))
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    points = [point(m, mu, rate, s) for rate in args.inertial for m, mu in args.materials
              for s in args.seeds]
    results = load_results(args.out) if args.report_only else run_grid(
        points, args.out, args.cache_dir, args.workers)
    print(report(results, args.materials, sorted(args.inertial), args.seeds,
                 args.out.with_suffix(".png")))


if __name__ == "__main__":
    main()
