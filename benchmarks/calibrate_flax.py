"""Benchmark: the calibration of issue 26, RST then DST, for flax (or every residue).

Targets (issue 26, on a 2-core machine): the RST calibration of flax's mu (mu_r if
needed) to |RE| < 2 % in at most 8 quick-ring evaluations plus one paper-size
confirmation; RST + DST calibration of one residue in at most 45 minutes of wall time.

Runs :func:`agridem.calibrate.calibration.calibrate` on a campaign in ``--out``
(LocalCluster sized to the machine unless ``--scheduler``) and reports per residue:
the status, the parameters, the achieved angles and relative errors, the evaluations
(quick, paper size, per search), the tasks computed and reused, wall and CPU time, and
whether the issue's budget was met. The campaign's store makes a second run free: pass a
fresh ``--out`` (or ``--fresh``) to time the calibration itself.

Usage::

    python benchmarks/calibrate_flax.py --out /tmp/cal_flax \
        --json benchmarks/results/calibrate_flax.json
    python benchmarks/calibrate_flax.py --tests rst --quick-only      # the RST search alone
    python benchmarks/calibrate_flax.py --all --out /tmp/cal_all       # the five residues
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import time
from pathlib import Path

RST_QUICK_BUDGET = 8
WALL_BUDGET_S = 45 * 60


def _row(name: str, res, wall_s: float) -> dict:
    d = res.to_dict()
    # The budget counts simulations: a point the search asks for again (the memoised
    # end of mu's range, where the mu_r search starts) costs nothing.
    rst_quick = len({(r["mu"], r["mu_roll"], r["k"], r["seed"]) for r in res.rows
                     if r["step"] in ("rst-mu", "rst-mu_roll") and r["quick"]})
    return {
        "material": name, "status": d["status"], "parameters": d["parameters"],
        "achieved_deg": d["achieved_deg"], "relative_errors": d["relative_errors"],
        "evaluations": d["evaluations"], "intervals": d["intervals"],
        "out_of_reach": d["out_of_reach"], "wall_s": wall_s, "cpu_s": d["cpu_s"],
        "rst_search_quick_evaluations": rst_quick,
        "rst_budget_met": rst_quick <= RST_QUICK_BUDGET
        and d["relative_errors"].get("rst_quick", 1.0) < 0.02,
        "wall_budget_met": wall_s <= WALL_BUDGET_S,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", default="calibrate_bench", help="campaign and output folder")
    p.add_argument("--fresh", action="store_true", help="delete --out first (time it all)")
    p.add_argument("--all", action="store_true", help="the five residues of the paper")
    p.add_argument("--material", default="flax")
    p.add_argument("--tests", default="rst,dst")
    p.add_argument("--quick-only", action="store_true", help="no paper-size confirmation")
    p.add_argument("--seeds", default="1,2,3")
    p.add_argument("--scheduler", default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--json", default=None, help="write the report here")
    args = p.parse_args(argv)

    from agridem._version import __version__
    from agridem.calibrate.calibration import RESIDUES, calibrate
    from agridem.calibrate.campaign import Campaign

    out = Path(args.out)
    if args.fresh and out.exists():
        shutil.rmtree(out)
    materials = RESIDUES if args.all else (args.material,)
    tests = tuple(t.strip() for t in args.tests.split(",") if t.strip())
    seeds = tuple(int(s) for s in args.seeds.split(","))
    rows = []
    t_all = time.perf_counter()
    with Campaign(out, scheduler=args.scheduler, workers=args.workers,
                  progress=sys.stderr.isatty(), log=print) as campaign:
        for name in materials:
            t0 = time.perf_counter()
            res = calibrate(campaign, name, tests=tests, quick_then_full=not args.quick_only,
                            seeds=seeds)
            wall = time.perf_counter() - t0
            res.write(out / name)
            row = _row(name, res, wall)
            rows.append(row)
            print(json.dumps({k: row[k] for k in ("material", "status", "parameters",
                                                  "relative_errors", "wall_s")}), flush=True)
    report = {"version": __version__, "machine": platform.node(), "cores": os.cpu_count(),
              "tests": tests, "seeds": seeds, "paper_size_confirmation": not args.quick_only,
              "wall_s": time.perf_counter() - t_all, "residues": rows}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
