#!/usr/bin/env python3
"""Bonded B1: cost of parallel-bonded contacts against plain linear ones, per particle-step.

Builds case B1 (agridem.bench.build_b1: spheres falling onto the floor of a box, linear
contacts with normal dashpots, dt = 1e-5 s), lets the bed settle for --settle-steps, and
saves that state. Then two copies of it are timed side by side for --steps each:

* unbonded: the plain B1 continuation (no bond state at all);
* bonded:   every contact with gap <= 0 of the settled bed bonded (parallel bonds with
            pb_rmul 0.5 and strengths too high to break, so every bond stays active and
            the cost is the worst case), the bed keeps settling under gravity.

The bond stiffness (pb_kn = 2e9 Pa/m, pb_ks = 1e9 Pa/m, i.e. kbn*Ab = 0.16 kn on these
1 mm balls) keeps B1's fixed step stable; the cost of a bond does not depend on its
stiffness. The two runs alternate in chunks of --chunk steps so that a change in machine
load affects both alike. Figures: seconds per particle-step of each and their ratio
(issue target: bonded <= 2x unbonded).

  python3 benchmarks/bonded_b1.py                       # N = 10000
  python3 benchmarks/bonded_b1.py --particles 2500 --settle-steps 20000 --json b.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from b1common import machine_info  # noqa: E402

BOND = dict(pb_rmul=0.5, pb_kn=2.0e9, pb_ks=1.0e9, pb_ten=1.0e12, pb_coh=1.0e12)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--settle-steps", type=int, default=30000,
                    help="B1 steps before bonding (default 30000 = 0.3 s: the bed has landed)")
    ap.add_argument("--steps", type=int, default=5000, help="timed steps of each variant")
    ap.add_argument("--chunk", type=int, default=500, help="steps per alternation")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", default=None, help="write the figures to this file")
    a = ap.parse_args(argv)

    import numba

    from agridem.bench import build_b1
    from agridem.engine.simulation import Simulation

    if a.threads is not None:
        numba.set_num_threads(a.threads)
    n = a.particles
    t0 = time.perf_counter()
    sim = build_b1(n)
    sim.run(a.settle_steps)
    settle_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "settled.npz")
        sim.save_checkpoint(path)
        plain = Simulation.load_checkpoint(path)
        bonded = Simulation.load_checkpoint(path)
    bonded.update_material("grain", **BOND)
    n_bonds = bonded.bond(["grain"])
    for s in (plain, bonded):  # compile and build outside the timing
        s.run(10)
    times = {"unbonded": 0.0, "bonded": 0.0}
    done = 0
    while done < a.steps:
        k = min(a.chunk, a.steps - done)
        for name, s in (("unbonded", plain), ("bonded", bonded)):
            t = time.perf_counter()
            s.run(k)
            times[name] += time.perf_counter() - t
        done += k
    cost = {k: v / (n * a.steps) for k, v in times.items()}
    counts = bonded.bond_counts()
    npp, _ = plain.contact_counts()
    out = {
        "particles": n, "settle_steps": a.settle_steps, "timed_steps": a.steps,
        "threads": numba.get_num_threads(),
        "bonds_installed": n_bonds, "bonds_intact_at_end": counts["intact"],
        "bonds_per_ball": 2.0 * n_bonds / n,
        "pp_contacts_unbonded": npp,
        "candidate_pairs_per_ball": len(bonded.pairs.pi) / n,
        "s_per_particle_step_unbonded": cost["unbonded"],
        "s_per_particle_step_bonded": cost["bonded"],
        "cost_ratio_bonded_over_unbonded": cost["bonded"] / cost["unbonded"],
        "target_ratio": 2.0,
        "settle_wall_s": settle_s,
        "machine": machine_info(),
    }
    print(f"bonded B1: N = {n}, {n_bonds} bonds ({out['bonds_per_ball']:.2f} per ball, "
          f"{counts['intact']} intact at the end), {a.steps} timed steps, "
          f"{out['threads']} thread(s)")
    print(f"  unbonded  {cost['unbonded'] * 1e9:8.1f} ns per particle-step")
    print(f"  bonded    {cost['bonded'] * 1e9:8.1f} ns per particle-step")
    print(f"  ratio     {out['cost_ratio_bonded_over_unbonded']:8.2f}  (target <= 2)")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=2)
    return 0 if out["cost_ratio_bonded_over_unbonded"] <= 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
