#!/usr/bin/env python3
"""The direct shear test's cycle against B1's, per particle-step, side by side in one process.

Prepares (or reuses) the paper-size DST beds, consolidates them at one normal stress and
keeps that state (``--state``, reused when it exists); settles B1 (``agridem.bench.build_b1``,
10,000 balls, ``--settle-steps``) and keeps that too. Then every case is timed in chunks of
``--chunk`` steps taken in turn, so that a change of the machine's load touches all alike:

* ``b1``: the settled B1 bed (one material, planes, no bonds, normal dashpots);
* ``dst``: the DST at the start of the shearing (lower walls moving at 5 mm/s; two ball
  materials, the box's meshes and analytic walls, the broken bonds' arrays, local damping);
* ``dst-one-material``: the same with every ball of the soil's material (the pair pass's
  one-material path);
* ``dst-no-mesh``: the same with the upper half's two meshes moved away and an analytic
  cylinder in their place;
* ``dst-no-bonds``: the same with the bonds that are still intact deleted, so that the
  cycle runs without the bond fields (what ``Simulation`` does by itself once every bond
  has broken).

Prints ns per particle-step for each and its ratio to B1's; ``--json`` writes them.
Threads: ``--threads`` (default 1). Example::

    python3 benchmarks/dst_cycle.py --steps 4000
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from b1common import machine_info  # noqa: E402

CASES = ("b1", "dst", "dst-one-material", "dst-no-mesh", "dst-no-bonds")


def consolidated_dst(path: Path, stress: float, threads: int) -> None:
    """The paper-size flax DST consolidated at ``stress``, saved to ``path``."""
    from agridem.engine.simulation import Simulation
    from agridem.lab import runner
    from agridem.lab.direct_shear import (DirectShearConfig, assign_microparameters, consolidate,
                                          prepare_beds)

    cfg = DirectShearConfig(residue="flax").resolved()
    beds, _ = prepare_beds(cfg, log=print, threads=threads)
    runner.set_threads(threads)
    sim = Simulation.load_checkpoint(beds)
    assign_microparameters(sim, cfg)
    consolidate(sim, cfg, stress)
    sim.save_checkpoint(path)


def case(name: str, b1_state: Path, dst_state: Path):
    from agridem.engine import arrays as A
    from agridem.engine.simulation import Simulation
    from agridem.lab.direct_shear import DirectShearConfig
    from agridem.lab.shear_box import LOWER_WALLS, SIDE, SOIL

    if name == "b1":
        return Simulation.load_checkpoint(b1_state)
    sim = Simulation.load_checkpoint(dst_state)
    for wall in LOWER_WALLS:
        sim.wall(wall).velocity = (5e-3, 0.0, 0.0)
    if name == "dst-one-material":
        sim.balls.material[:] = sim.material_index(SOIL)
    elif name == "dst-no-bonds":
        sim.pairs = sim.pairs._replace(**A.bond_state(0))
        sim.uses_bonds = False
        sim.rebuild_neighbours()
    elif name == "dst-no-mesh":
        for wall in ("upper_right", "upper_left"):
            sim.wall(wall).translate((0.0, 0.0, 10.0))
        sim.add_cylinder("upper", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), DirectShearConfig().radius,
                         0.0, 0.06, SIDE, inner=True)
    return sim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=4000, help="timed steps of each case")
    ap.add_argument("--chunk", type=int, default=500, help="steps per turn")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--stress", type=float, default=40e3, help="DST normal stress (Pa)")
    ap.add_argument("--settle-steps", type=int, default=30000, help="B1 steps before timing")
    ap.add_argument("--state", default="dst_cycle_states", help="folder of the kept states")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    import numba

    from agridem.bench import build_b1

    numba.set_num_threads(a.threads)
    folder = Path(a.state)
    folder.mkdir(parents=True, exist_ok=True)
    b1_state, dst_state = folder / "b1_settled.npz", folder / f"dst_{int(a.stress)}.npz"
    if not b1_state.exists():
        sim = build_b1(10_000)
        sim.run(a.settle_steps)
        sim.save_checkpoint(b1_state)
    if not dst_state.exists():
        consolidated_dst(dst_state, a.stress, a.threads)
    names = [c for c in a.cases.split(",") if c]
    unknown = set(names) - set(CASES)
    if unknown:
        ap.error(f"--cases: unknown {sorted(unknown)}; accepted: {', '.join(CASES)}")
    sims = {n: case(n, b1_state, dst_state) for n in names}
    for sim in sims.values():  # compile and build outside the timing
        sim.set_threads(a.threads)
        sim.run(200)
    wall = dict.fromkeys(names, 0.0)
    done = 0
    while done < a.steps:
        k = min(a.chunk, a.steps - done)
        for n, sim in sims.items():
            t = time.perf_counter()
            sim.run(k)
            wall[n] += time.perf_counter() - t
        done += k
    ns = {n: wall[n] / (a.steps * sims[n].n_balls) * 1e9 for n in names}
    ref = ns.get("b1")
    print(f"cycle cost, {a.steps} steps each in turns of {a.chunk}, {a.threads} thread(s)")
    for n in names:
        ratio = f"  {ns[n] / ref:5.2f} x B1" if ref else ""
        print(f"  {n:18s} {sims[n].n_balls:6d} balls  {ns[n]:7.1f} ns per particle-step{ratio}")
    if a.json:
        Path(a.json).write_text(json.dumps({"steps": a.steps, "chunk": a.chunk,
                                            "threads": a.threads, "stress_pa": a.stress,
                                            "ns_per_particle_step": ns,
                                            "machine": machine_info()}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
