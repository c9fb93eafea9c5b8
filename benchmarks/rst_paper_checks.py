"""Paper-size ring shear checks of issue 25 (docs/ring_shear.md), resumable:

* ``I=3e-3``: flax sheared 40 mm (residual window 20-40 mm) at the quick ring's largest
  rate-independent inertial number, against the stored reference at I = 9.7e-4
  (``tests/data/rst_quick_vs_full.json``, the same shear and window);
* ``mu=..,mu_roll=..``: flax with rolling resistance at three points of the quick map
  (``rst_map.py``), sheared 20 mm (window 10-20 mm) as the quick case is.

Each case's residual strengths, angle, steps and wall time go to ``--out`` as soon as it
finishes (about 6-8 minutes each on two cores, three processes, the specimen cached).

Usage::

    python benchmarks/rst_paper_checks.py [--out benchmarks/results/rst_paper_checks.json]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHORT = dict(shear_displacement=0.020, residual_window=(0.010, 0.020))
CASES = [("I=3e-3", dict(inertial_number_target=3e-3, inertial_number_limit=3e-3,
                         compression_inertial_number=9.7e-4, shear_displacement=0.040,
                         residual_window=(0.020, 0.040))),
         ("mu=0.425,mu_roll=0.2", dict(mu=0.425, mu_roll=0.2, **SHORT)),
         ("mu=0.25,mu_roll=0.4", dict(mu=0.25, mu_roll=0.4, **SHORT)),
         ("mu=1.0,mu_roll=0.2", dict(mu=1.0, mu_roll=0.2, **SHORT))]


def main() -> None:
    from agridem.lab.ring_shear import run_ring_shear

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE / "results" / "rst_paper_checks.json")
    ap.add_argument("--cache-dir", type=Path, default=None)
    args = ap.parse_args()
    res = json.loads(args.out.read_text()) if args.out.exists() else {}
    for key, kw in CASES:
        if key in res:
            continue
        t0 = time.perf_counter()
        r = run_ring_shear(material="flax", cache_dir=args.cache_dir, progress=False,
                           workers=3, threads=1, **kw)
        o = r.observables
        res[key] = {"phi_deg": o["phi_deg"], "tau": list(o["residual_shear_stress_pa"]),
                    "tau_std": [float(x.residual["std_pa"]) for x in r.runs],
                    "steps": [int(x.info["shear_steps"]) for x in r.runs],
                    "i_max": o["inertial_number_max"], "wall_s": time.perf_counter() - t0}
        args.out.write_text(json.dumps(res, indent=1))
        print(key, res[key], flush=True)


if __name__ == "__main__":
    main()
