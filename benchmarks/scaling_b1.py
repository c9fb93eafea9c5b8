#!/usr/bin/env python3
"""B1 settle: agridem cost per particle-step and memory against N.

Runs `agridem bench b1 --particles N --steps S --threads T [--local-damping] --json F` for each N
(default 2500,10000,40000,160000; the box grows as sqrt(N/10000) so the bed depth stays the same),
one after another, and records:
  cost per particle-step  = wall_s / (N * steps_run)  (from agridem's JSON: 1/particle_steps_per_s)
  peak RSS                = ru_maxrss of that run alone (os.wait4 on the child)
Prints a table, the flatness max/min of the cost per particle-step over N (1.0 = perfectly linear
scaling), and the bytes per particle at the largest N, both raw (RSS/N, interpreter + numba
included) and marginal ((RSS_max - RSS_min)/(N_max - N_min), the per-particle memory itself).

Note: with the default short runs (2000 steps = 0.02 s of the 0.5 s settle) the bed is still
falling: only the bottom layer touches the floor, so this measures the neighbour search /
integration cost, not the dense-packing contact cost.  Use --steps 50000 (or --steps-per-n) for
a settled bed.

Only calls agridem (stdlib only).  Examples:
  python3 benchmarks/scaling_b1.py
  python3 benchmarks/scaling_b1.py --sizes 2500,10000,40000 --steps 2000 --threads 2 --json s.json
  python3 benchmarks/scaling_b1.py --particle-steps 4e8    # steps = 4e8/N (>= --min-steps)
  python3 benchmarks/scaling_b1.py --steps 3000 --repeat 3  # each N's fastest of three rounds
"""
import argparse
import itertools
import json
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from b1common import B1DIR, RAW_DIR, agridem_cmd, machine_info, read_json, run_measured, tail  # noqa: E402


def _run_one(a, base, work, n, k):
    """One `agridem bench b1` run at N = n (round k): its row for the table."""
    steps = a.steps
    if a.particle_steps:
        steps = max(a.min_steps, int(round(a.particle_steps / n)))
    rd = os.path.join(work, "N%d_r%d" % (n, k))
    os.makedirs(rd)
    # same initial state as the reference engines get, in case agridem reads it from the cwd
    subprocess.run([sys.executable, os.path.join(B1DIR, "gen_b1.py"), str(n), "--outdir", rd],
                   check=True, capture_output=True)
    jf = os.path.join(rd, "agridem_b1.json")
    cmd = base + ["bench", "b1", "--particles", str(n), "--steps", str(steps), "--threads", str(a.threads)]
    if a.local_damping:
        cmd.append("--local-damping")
    cmd += ["--json", jf]
    log = os.path.join(rd, "stdout.log")
    rnd = " (round %d)" % (k + 1) if a.repeat > 1 else ""
    print("scaling_b1: N=%d steps=%d T=%d%s ..." % (n, steps, a.threads, rnd), end="", flush=True)
    res = run_measured(cmd, rd, log, env=dict(os.environ, OMP_NUM_THREADS=str(a.threads)),
                       timeout=a.timeout)
    name = "scaling_N%d_S%d_t%d%s%s" % (n, steps, a.threads, "_b1l" if a.local_damping else "",
                                        "_r%d" % k if a.repeat > 1 else "")
    shutil.copy(log, os.path.join(a.raw_dir, name + ".log"))
    row = {"particles": n, "steps": steps, "threads": a.threads, "cmd": " ".join(cmd)}
    row.update(res)
    if os.path.exists(jf):
        shutil.copy(jf, os.path.join(a.raw_dir, name + ".json"))
    data = read_json(jf)
    if res["rc"] != 0 or data is None:
        row["status"] = "failed"
        print(" FAILED (rc=%s)\n%s" % (res["rc"], tail(log, 10)), flush=True)
        return row
    row["status"] = "ok"
    row["agridem_json"] = data
    ps = data.get("particle_steps_per_s")
    wall = data.get("wall_s")
    if not ps and wall:
        ps = n * steps / wall
    row["particle_steps_per_s"] = ps
    row["cost_per_particle_step_s"] = 1.0 / ps if ps else None
    row["bytes_per_particle_raw"] = res["maxrss_kb"] * 1024.0 / n if res["maxrss_kb"] else None
    print(" %.2f s, %.3e p-steps/s, peak RSS %.1f MiB" % (wall or float("nan"), ps or float("nan"),
                                                         (res["maxrss_kb"] or 0) / 1024.0), flush=True)
    return row


def _fastest_per_n(rows):
    """Keep each N's fastest successful run (all its rounds' loop times attached), in order of N."""
    out = []
    for n in sorted({r["particles"] for r in rows}):
        runs = [r for r in rows if r["particles"] == n]
        ok = [r for r in runs if r["status"] == "ok" and r.get("cost_per_particle_step_s")]
        best = dict(min(ok, key=lambda r: r["cost_per_particle_step_s"]) if ok else runs[-1])
        if len(runs) > 1:
            best["repeats"] = len(runs)
            best["wall_s_all"] = [(r.get("agridem_json") or {}).get("wall_s") for r in runs]
        out.append(best)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="2500,10000,40000,160000", help="comma list of N")
    ap.add_argument("--steps", type=int, default=2000, help="steps per run (default 2000)")
    ap.add_argument("--particle-steps", type=float, default=None,
                    help="instead of --steps: steps = this / N, at least --min-steps")
    ap.add_argument("--min-steps", type=int, default=500)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--local-damping", action="store_true", help="variant B1L")
    ap.add_argument("--agridem-cmd", default=None,
                    help="agridem command line (default: `agridem` on PATH, else agridem.cli:main)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per run")
    ap.add_argument("--json", help="write machine info and per-N results here")
    ap.add_argument("--raw-dir", default=RAW_DIR)
    ap.add_argument("--note", default=None)
    ap.add_argument("--repeat", type=int, default=1,
                    help="run every N this many times, in rounds over the sizes, and keep each N's "
                         "fastest run (short runs on a shared machine are noisy)")
    a = ap.parse_args(argv)
    sizes = [int(x) for x in a.sizes.split(",") if x.strip()]
    os.makedirs(a.raw_dir, exist_ok=True)
    meta = machine_info()
    base = agridem_cmd(a.agridem_cmd)
    work = tempfile.mkdtemp(prefix="b1scal_")
    rows = []
    failed = False
    for k, n in itertools.product(range(max(1, a.repeat)), sizes):
        row = _run_one(a, base, work, n, k)
        rows.append(row)
        if row["status"] != "ok":
            failed = True
            if len(rows) == 1:
                print("scaling_b1: first size failed; not trying larger N", flush=True)
                break
    rows = _fastest_per_n(rows)

    ok = [r for r in rows if r["status"] == "ok" and r.get("cost_per_particle_step_s")]
    print("\n%8s %7s %3s %10s %12s %14s %11s %10s" % ("N", "steps", "T", "wall s", "p-steps/s",
                                                    "ns/p-step", "peak RSS MiB", "B/particle"))
    print("-" * 82)
    for r in rows:
        if r["status"] != "ok":
            print("%8d %7d %3d   FAILED rc=%s" % (r["particles"], r["steps"], r["threads"], r["rc"]))
            continue
        print("%8d %7d %3d %10.2f %12.3e %14.2f %11.1f %10.0f" % (
            r["particles"], r["steps"], r["threads"], r["agridem_json"].get("wall_s") or float("nan"),
            r["particle_steps_per_s"], 1e9 * r["cost_per_particle_step_s"],
            (r["maxrss_kb"] or 0) / 1024.0, r["bytes_per_particle_raw"] or float("nan")))
    summary = {}
    if ok:
        costs = [r["cost_per_particle_step_s"] for r in ok]
        summary["flatness_max_over_min_cost"] = max(costs) / min(costs)
        big = max(ok, key=lambda r: r["particles"])
        small = min(ok, key=lambda r: r["particles"])
        summary["largest_n"] = big["particles"]
        summary["bytes_per_particle_raw_at_largest_n"] = big["bytes_per_particle_raw"]
        if big["particles"] > small["particles"] and big["maxrss_kb"] and small["maxrss_kb"]:
            summary["bytes_per_particle_marginal"] = ((big["maxrss_kb"] - small["maxrss_kb"]) * 1024.0
                                                      / (big["particles"] - small["particles"]))
        print("\nflatness (max/min cost per particle-step over N=%s): %.3f" % (
            ",".join(str(r["particles"]) for r in ok), summary["flatness_max_over_min_cost"]))
        print("bytes per particle at N=%d: %.0f raw (peak RSS/N)%s" % (
            big["particles"], big["bytes_per_particle_raw"] or float("nan"),
            ("; %.0f marginal ((RSS(N=%d)-RSS(N=%d))/dN)" % (summary["bytes_per_particle_marginal"],
                                                            big["particles"], small["particles"]))
            if "bytes_per_particle_marginal" in summary else ""))
    else:
        print("\nscaling_b1: no successful run (is `agridem bench b1` available?)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"case": "B1 settle scaling (agridem)", "machine": meta,
                       "note": a.note or "timings from one machine; load averages per run in each row",
                       "rows": rows, "summary": summary}, f, indent=1)
        print("scaling_b1: wrote %s" % a.json)
    shutil.rmtree(work, ignore_errors=True)
    return 1 if failed or not ok else 0


if __name__ == "__main__":
    sys.exit(main())
