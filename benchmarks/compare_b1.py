#!/usr/bin/env python3
"""B1 settle: run agridem, LIGGGHTS and YADE on the same machine, one after another, and compare.

Case (benchmarks/b1/README.md): N spheres d = 2 mm, rho = 1000, cubic lattice 2.2 mm with jitter,
planar side and bottom walls, kn = ks = 1e4 N/m, mu = 0.5, dt = 1e-5, 50,000 steps.
  variant b1  : normal dashpot (critical damping ratio 0.2155 pp, e = 0.5; 0.3046 particle-wall),
                no shear dashpot, no local damping.  Engines: agridem, LIGGGHTS, YADE (`visc` script arg).
  variant b1l : no dashpot, local (PFC/Cundall non-viscous) damping 0.7.  Engines: agridem, YADE.

For each variant, thread count and engine it makes a fresh work dir with the inputs from gen_b1.py,
runs the engine, times the loop and reads the end-state summary:
  LIGGGHTS: "Loop time of X on P procs for S steps" + B1SUMMARY line   (T = MPI processes)
  YADE    : B1LOOP loop_s=... + B1SUMMARY line                          (T = OpenMP threads, -j T)
  agridem : agridem bench b1 --particles N --steps S --threads T [--local-damping] --json F
Then prints a table, throughput ratios agridem/LIGGGHTS and agridem/YADE per thread count, and
PASS/FAIL of end-state agreement (pp contacts within --tolerance, default 10 %) per engine pair.

Stdlib only.  Examples:
  python3 benchmarks/compare_b1.py                                  # N=10000, 50000 steps, all
  python3 benchmarks/compare_b1.py --particles 2500 --steps 5000 --engines liggghts,yade
  python3 benchmarks/compare_b1.py --variant b1 --threads 2 --engines agridem,liggghts --json out.json
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from b1common import (B1DIR, HERE, RAW_DIR, agridem_cmd, loadavg, machine_info, read_json,  # noqa: E402
                      run_measured, tail, terminate_on_sigterm)

ENGINES = ("agridem", "liggghts", "yade")
VARIANTS = ("b1", "b1l")
SUPPORTS = {"agridem": {"b1", "b1l"}, "liggghts": {"b1"}, "yade": {"b1", "b1l"}}
REF_ORDER = {"liggghts": 0, "yade": 1, "agridem": 2}   # the earlier one is the reference in a pair

WALL_NOTE = ("wall contacts: LIGGGHTS = sum over walls of particles whose centre is within R of the wall "
             "plane (geometric overlap, computed after the run; a corner particle counts once per wall); "
             "YADE = real sphere-wall interactions; agridem = its actual wall contact list")
KE_NOTE = ("KE = translational kinetic energy for LIGGGHTS/YADE (rotational is in the JSON as ke_rot_j); "
           "agridem: kinetic_energy_j as its bench reports it")
BED_NOTE = "bed height = max(z)+R for LIGGGHTS/YADE; agridem: bed_height_m as its bench reports it"


# ----------------------------------------------------------------------------------- parsing
_KV = re.compile(r"(\w+)=(\[[^=]*\]|\S+)")
_LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps")


def _num(s):
    try:
        return int(s)
    except ValueError:
        try:
            return float(s)
        except ValueError:
            return s


def parse_tagged(text, tag):
    """Key=value pairs of the last line starting with tag (B1SUMMARY / B1LOOP)."""
    found = None
    for line in text.splitlines():
        if line.startswith(tag + " "):
            found = line
    if found is None:
        return None
    return {k: _num(v) for k, v in _KV.findall(found[len(tag):])}


def parse_liggghts_loop(text, steps):
    for m in _LOOP.finditer(text):
        if int(m.group(3)) == steps:
            return float(m.group(1)), int(m.group(2))
    return None, None


def warnings_in(text, limit=10):
    out = []
    for line in text.splitlines():
        low = line.lower()
        if ("warn" in low or "error" in low) and line not in out:
            out.append(line.strip()[:300])
            if len(out) >= limit:
                break
    return out


# ----------------------------------------------------------------------------------- engines
def prepare_inputs(workroot, n):
    inp = os.path.join(workroot, "inputs")
    os.makedirs(inp, exist_ok=True)
    subprocess.run([sys.executable, os.path.join(B1DIR, "gen_b1.py"), str(n), "--outdir", inp],
                   check=True, capture_output=True, text=True)
    for f in ("b1_liggghts.in", "b1_yade.py"):
        shutil.copy(os.path.join(B1DIR, f), inp)
    return inp


def new_rundir(workroot, inp, name):
    d = os.path.join(workroot, name)
    os.makedirs(d)
    for f in os.listdir(inp):
        shutil.copy(os.path.join(inp, f), d)
    return d


def base_record(engine, variant, threads, n, steps):
    return {"engine": engine, "variant": variant, "threads": threads, "particles": n,
            "steps": steps, "steps_run": steps, "extrapolated": False, "status": "ok"}


def fill_state(rec, summ):
    rec["pp_contacts"] = summ.get("pp_contacts")
    rec["wall_contacts"] = summ.get("wall_contacts")
    rec["coordination_number"] = summ.get("Zpp")
    rec["bed_height_m"] = summ.get("top")
    rec["kinetic_energy_j"] = summ.get("ke_trans")
    rec["ke_rot_j"] = summ.get("ke_rot")
    rec["vmax_m_s"] = summ.get("vmax")
    rec["zmean_m"] = summ.get("zmean")
    rec["summary"] = summ


def run_liggghts(rd, rec, args, log):
    n, s, t = rec["particles"], rec["steps"], rec["threads"]
    core = ["liggghts", "-in", "b1_liggghts.in", "-var", "N", str(n), "-var", "STEPS", str(s),
            "-echo", "none", "-log", "log.liggghts"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    if t == 1 and not args.mpirun_for_1:
        cmd = core
    else:
        cmd = ["mpirun", "--allow-run-as-root", "-np", str(t)]
        if t > (os.cpu_count() or 1):
            cmd.append("--oversubscribe")
        cmd += core
    res = run_measured(cmd, rd, log, env=env, timeout=args.timeout)
    text = open(log, errors="replace").read()
    if res["rc"] != 0 and "mpirun" in cmd and "--oversubscribe" not in cmd and "slots" in text:
        cmd.insert(cmd.index("-np"), "--oversubscribe")
        res = run_measured(cmd, rd, log, env=env, timeout=args.timeout)
        text = open(log, errors="replace").read()
    rec["cmd"] = " ".join(cmd)
    rec.update(res)
    loop_s, procs = parse_liggghts_loop(text, s)
    summ = parse_tagged(text, "B1SUMMARY")
    if res["rc"] != 0 or loop_s is None or summ is None:
        rec["status"] = "failed"
        rec["reason"] = "rc=%s, loop time %s, summary %s" % (res["rc"], "found" if loop_s else "missing",
                                                              "found" if summ else "missing")
        return
    rec["loop_s"] = loop_s
    rec["procs_reported"] = procs
    fill_state(rec, summ)


def run_yade(rd, rec, args, log):
    n, s, t = rec["particles"], rec["steps"], rec["threads"]
    s_run = args.yade_steps or s
    cmd = [args.yade, "-j", str(t), "-n", "-x", "b1_yade.py", str(n), str(s_run)]
    if rec["variant"] == "b1":
        cmd.append("visc")
    env = dict(os.environ, OMP_NUM_THREADS=str(t))
    res = run_measured(cmd, rd, log, env=env, timeout=args.timeout)
    rec["cmd"] = "OMP_NUM_THREADS=%d " % t + " ".join(cmd)
    rec.update(res)
    text = open(log, errors="replace").read()
    loop = parse_tagged(text, "B1LOOP")
    summ = parse_tagged(text, "B1SUMMARY")
    if res["rc"] != 0 or loop is None or summ is None:
        rec["status"] = "failed"
        rec["reason"] = "rc=%s, B1LOOP %s, B1SUMMARY %s" % (res["rc"], "found" if loop else "missing",
                                                              "found" if summ else "missing")
        return
    rec["steps_run"] = s_run
    if s_run != s:
        rec["extrapolated"] = True
        rec["loop_s_measured"] = loop["loop_s"]
        rec["loop_s"] = loop["loop_s"] * s / s_run
    else:
        rec["loop_s"] = loop["loop_s"]
    fill_state(rec, summ)


def probe_agridem(args):
    cmd = agridem_cmd(args.agridem_cmd) + ["bench", "b1", "--help"]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as e:
        return False, "%s: %s" % (" ".join(cmd[-3:]), e)
    if p.returncode != 0:
        msg = (p.stderr or p.stdout).strip().splitlines()
        return False, "`agridem bench b1 --help` exited %d: %s" % (p.returncode, msg[-1] if msg else "")
    return True, ""


def run_agridem(rd, rec, args, log):
    n, s, t = rec["particles"], rec["steps"], rec["threads"]
    jf = os.path.join(rd, "agridem_b1.json")
    cmd = agridem_cmd(args.agridem_cmd) + ["bench", "b1", "--particles", str(n), "--steps", str(s),
                                           "--threads", str(t)]
    if rec["variant"] == "b1l":
        cmd.append("--local-damping")
    cmd += ["--json", jf]
    env = dict(os.environ, OMP_NUM_THREADS=str(t))
    res = run_measured(cmd, rd, log, env=env, timeout=args.timeout)
    rec["cmd"] = " ".join(cmd)
    rec.update(res)
    data = read_json(jf)
    if res["rc"] != 0 or data is None:
        rec["status"] = "failed"
        rec["reason"] = "rc=%s, json %s" % (res["rc"], "read" if data is not None else "missing or not an object")
        return
    rec["agridem_json"] = data
    rec["loop_s"] = data.get("wall_s")
    for k in ("pp_contacts", "wall_contacts", "coordination_number", "bed_height_m", "kinetic_energy_j"):
        rec[k] = data.get(k)
    rec["particle_steps_per_s_reported"] = data.get("particle_steps_per_s")
    if data.get("threads") is not None and data.get("threads") != t:
        rec["threads_reported"] = data.get("threads")


RUNNERS = {"liggghts": run_liggghts, "yade": run_yade, "agridem": run_agridem}


# ----------------------------------------------------------------------------------- analysis
def finish(rec):
    if rec["status"] != "ok":
        return
    ps = rec.get("particle_steps_per_s_reported")
    if ps is None and rec.get("loop_s"):
        ps = rec["particles"] * rec["steps"] / rec["loop_s"]
    rec["particle_steps_per_s"] = ps


def analyse(runs, tol):
    ok = [r for r in runs if r["status"] == "ok"]
    ratios, checks = [], []
    keyf = lambda r: (r["particles"], r["steps"], r["variant"], r["threads"])  # noqa: E731
    groups = {}
    for r in ok:
        groups.setdefault(keyf(r), []).append(r)
    for (n, s, var, t), rs in sorted(groups.items()):
        by = {}
        for r in rs:
            by[r["engine"]] = r   # last run of an engine wins
        a = by.get("agridem")
        for ref in ("liggghts", "yade"):
            if a and ref in by and a.get("particle_steps_per_s") and by[ref].get("particle_steps_per_s"):
                ratios.append({"particles": n, "steps": s, "variant": var, "threads": t,
                               "pair": "agridem/%s" % ref,
                               "throughput_ratio": a["particle_steps_per_s"] / by[ref]["particle_steps_per_s"],
                               "ref_extrapolated": by[ref]["extrapolated"]})
        engs = sorted(by, key=lambda e: REF_ORDER[e])
        for i in range(len(engs)):
            for j in range(i + 1, len(engs)):
                ref, other = by[engs[i]], by[engs[j]]
                c = {"particles": n, "steps": s, "variant": var, "threads": t,
                     "pair": "%s vs %s" % (engs[j], engs[i])}
                if ref["extrapolated"] or other["extrapolated"]:
                    c.update(result="n/a", reason="reduced step count (end states not at the same time)")
                elif ref.get("pp_contacts") in (None, 0) or other.get("pp_contacts") is None:
                    c.update(result="n/a", reason="pp contacts missing")
                else:
                    d = (other["pp_contacts"] - ref["pp_contacts"]) / ref["pp_contacts"]
                    c.update(result="PASS" if abs(d) <= tol else "FAIL", pp_rel_diff=d,
                             pp=[ref["pp_contacts"], other["pp_contacts"]])
                    for k in ("wall_contacts", "bed_height_m"):
                        if ref.get(k) and other.get(k) is not None:
                            c[k + "_rel_diff"] = (other[k] - ref[k]) / ref[k]
                checks.append(c)
    return ratios, checks


def fmt(v, spec):
    if v is None:
        return "-"
    try:
        return format(v, spec)
    except (ValueError, TypeError):
        return str(v)


def print_report(runs, ratios, checks, tol, out=sys.stdout):
    w = out.write
    hdr = ("engine", "variant", "T", "wall s", "p-steps/s", "pp cont", "wall cont*", "Z", "bed h mm", "KE J")
    w("\n%-9s %-7s %3s %10s %11s %8s %10s %6s %8s %10s\n" % hdr)
    w("-" * 91 + "\n")
    for r in runs:
        if r["status"] != "ok":
            why = r.get("reason", "")
            w("%-9s %-7s %3s   %s: %s\n" % (r["engine"], r["variant"].upper(), r["threads"], r["status"].upper(),
                                             why if len(why) <= 60 else why[:57] + "..."))
            continue
        wall = fmt(r.get("loop_s"), ".2f") + ("~" if r["extrapolated"] else "")
        bed = None if r.get("bed_height_m") is None else 1e3 * r["bed_height_m"]
        w("%-9s %-7s %3d %10s %11s %8s %10s %6s %8s %10s\n" % (
            r["engine"], r["variant"].upper(), r["threads"], wall,
            fmt(r.get("particle_steps_per_s"), ".3e"), fmt(r.get("pp_contacts"), "d"),
            fmt(r.get("wall_contacts"), "d"), fmt(r.get("coordination_number"), ".3f"),
            fmt(bed, ".3f"), fmt(r.get("kinetic_energy_j"), ".3e")))
    w("T = MPI processes (LIGGGHTS), OpenMP threads (YADE), threads (agridem). wall s = timed loop only.\n")
    if any(r["status"] == "ok" and r["extrapolated"] for r in runs):
        w("~ = extrapolated linearly from a reduced step count (YADE --yade-steps); end state is at that count.\n")
    w("* " + WALL_NOTE + ".\n")
    w("  " + KE_NOTE + ".\n")
    w("  " + BED_NOTE + ".\n")
    if ratios:
        w("\nthroughput ratios (particle-steps/s; > 1 means agridem is faster):\n")
        for q in ratios:
            w("  N=%d %-4s T=%d  %-17s %7.3f%s\n" % (q["particles"], q["variant"].upper(), q["threads"], q["pair"],
                                                   q["throughput_ratio"],
                                                   "  (ref extrapolated)" if q["ref_extrapolated"] else ""))
    if checks:
        w("\nend-state agreement (pp contacts within %.0f %% of the reference engine):\n" % (100 * tol))
        for c in checks:
            if c["result"] == "n/a":
                w("  N=%d %-4s T=%d  %-20s n/a  (%s)\n" % (c["particles"], c["variant"].upper(), c["threads"],
                                                        c["pair"], c["reason"]))
                continue
            extra = ""
            if "wall_contacts_rel_diff" in c:
                extra += "  wall %+.1f %%" % (100 * c["wall_contacts_rel_diff"])
            if "bed_height_m_rel_diff" in c:
                extra += "  bed h %+.2f %%" % (100 * c["bed_height_m_rel_diff"])
            w("  N=%d %-4s T=%d  %-20s %s  pp %d vs %d (%+.1f %%)%s\n" % (
                c["particles"], c["variant"].upper(), c["threads"], c["pair"], c["result"],
                c["pp"][1], c["pp"][0], 100 * c["pp_rel_diff"], extra))
    w("\n")


# ----------------------------------------------------------------------------------- main
def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--steps", type=int, default=50000)
    ap.add_argument("--variant", choices=("b1", "b1l", "both"), default="both")
    ap.add_argument("--threads", default="1,2", help="comma list, e.g. 1,2 (MPI procs for LIGGGHTS)")
    ap.add_argument("--engines", default="agridem,liggghts,yade")
    ap.add_argument("--json", help="write all results (machine info, runs, ratios, checks) here")
    ap.add_argument("--append", action="store_true",
                    help="with --json: keep the runs already in that file and add these")
    ap.add_argument("--skip-install", action="store_true",
                    help="do not call install_engines.sh for missing LIGGGHTS/YADE/mpirun")
    ap.add_argument("--tolerance", type=float, default=0.10, help="pp-contact agreement tolerance")
    ap.add_argument("--yade-steps", type=int, default=None,
                    help="run YADE for this many steps and extrapolate its loop time to --steps")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per engine run (default none)")
    ap.add_argument("--agridem-cmd", default=None,
                    help="agridem command line (default: `agridem` on PATH, else agridem.cli:main)")
    ap.add_argument("--yade", default="yade", help="YADE executable (default yade)")
    ap.add_argument("--mpirun-for-1", action="store_true",
                    help="run LIGGGHTS T=1 through mpirun -np 1 too (default: plain liggghts)")
    ap.add_argument("--raw-dir", default=RAW_DIR, help="where logs are copied (default benchmarks/results/raw)")
    ap.add_argument("--tag", default="", help="prefix for the raw log names")
    ap.add_argument("--note", default=None, help="free text stored in the JSON (e.g. 'machine shared')")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each engine/variant/T this many times, the engines in turn, and keep "
                         "each one's fastest (noisy machine; every loop time is in the JSON)")
    ap.add_argument("--keep-workdir", action="store_true")
    ap.add_argument("--strict", action="store_true", help="exit 1 when an agreement check FAILs")
    a = ap.parse_args(argv)
    a.thread_list = [int(x) for x in a.threads.split(",") if x.strip()]
    a.engine_list = [e.strip() for e in a.engines.split(",") if e.strip()]
    bad = [e for e in a.engine_list if e not in ENGINES]
    if bad:
        ap.error("unknown engine(s) %s; choose from %s" % (bad, ",".join(ENGINES)))
    a.variant_list = list(VARIANTS) if a.variant == "both" else [a.variant]
    return a


def ensure_engines(args):
    """Returns {engine: reason} for engines that cannot run."""
    unavailable = {}
    need = {"liggghts": ["liggghts"] + (["mpirun"] if any(t > 1 for t in args.thread_list) else []),
            "yade": [args.yade]}
    missing = [e for e in ("liggghts", "yade") if e in args.engine_list
               and any(shutil.which(c) is None for c in need[e])]
    if missing and not args.skip_install:
        print("compare_b1: missing engine(s) %s; running install_engines.sh" % ",".join(missing), flush=True)
        subprocess.run(["bash", os.path.join(HERE, "install_engines.sh")])
    for e in ("liggghts", "yade"):
        if e in args.engine_list:
            gone = [c for c in need[e] if shutil.which(c) is None]
            if gone:
                unavailable[e] = "not installed (%s missing%s)" % (
                    ",".join(gone), "; --skip-install given" if args.skip_install else "")
    if "agridem" in args.engine_list:
        ok, why = probe_agridem(args)
        if not ok:
            unavailable["agridem"] = "bench command not available: " + why
    return unavailable


def run_one(workroot, inp, args, eng, var, t, name):
    """One engine run; returns its record (raw log copied to --raw-dir)."""
    n, s = args.particles, args.steps
    rec = base_record(eng, var, t, n, s)
    rd = new_rundir(workroot, inp, name)
    log = os.path.join(rd, "stdout.log")
    print("compare_b1: %-8s %-3s T=%d N=%d steps=%d ..." % (eng, var.upper(), t, n, s), end="", flush=True)
    RUNNERS[eng](rd, rec, args, log)
    finish(rec)
    raw = os.path.join(args.raw_dir, name + ".log")
    shutil.copy(log, raw)
    rec["raw_log"] = os.path.relpath(raw, HERE)
    if eng == "agridem" and os.path.exists(os.path.join(rd, "agridem_b1.json")):
        shutil.copy(os.path.join(rd, "agridem_b1.json"), os.path.join(args.raw_dir, name + ".json"))
    rec["warnings"] = warnings_in(open(log, errors="replace").read())
    if rec["status"] == "ok":
        print(" %.2f s loop%s (%.1f s process), pp=%s, load %s -> %s" % (
            rec["loop_s"], " (extrapolated from %d steps)" % rec["steps_run"] if rec["extrapolated"] else "",
            rec["process_s"], rec.get("pp_contacts"), rec.get("load_before"), rec.get("load_after")), flush=True)
    else:
        print(" %s: %s\n%s" % (rec["status"], rec.get("reason"), tail(log, 8)), flush=True)
    return rec


def best_of(recs):
    """Of repeated runs keep the fastest successful one, with all loop times attached."""
    ok = [r for r in recs if r["status"] == "ok"]
    if not ok:
        return recs[-1]
    best = dict(min(ok, key=lambda r: r["loop_s"]))
    if len(recs) > 1:
        best["repeats"] = len(recs)
        best["loop_s_all"] = [r.get("loop_s") for r in recs]
        best["pp_contacts_all"] = [r.get("pp_contacts") for r in recs]
        best["load_all"] = [[r.get("load_before"), r.get("load_after")] for r in recs]
    return best


def write_doc(path, meta, note, runs, tol):
    ratios, checks = analyse(runs, tol)
    doc = {"case": "B1 settle", "machine": meta, "note": note,
           "notes": [WALL_NOTE, KE_NOTE, BED_NOTE,
                     "wall s (loop_s) = timed loop only; process_s = whole process incl. start-up; "
                     "maxrss_kb = peak RSS of the largest process of that run"],
           "runs": runs, "ratios": ratios, "checks": checks}
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(doc, f, indent=1)
    os.replace(tmp, path)
    return ratios, checks


def main(argv=None):
    args = parse_args(argv)
    terminate_on_sigterm()
    os.makedirs(args.raw_dir, exist_ok=True)
    meta = machine_info()
    note = args.note or ("timings from one machine, engines run one after another; "
                         "load averages before/after each run are in each record")
    old_runs = []
    if args.json and args.append and os.path.exists(args.json):
        with open(args.json) as f:
            old = json.load(f)
        old_runs = old.get("runs", [])
        meta = old.get("machine", meta)
        meta.setdefault("later_invocations", []).append(
            {"date": machine_info()["date"], "loadavg_at_start": loadavg()})
        if args.note is None and old.get("note"):
            note = old["note"]
    unavailable = ensure_engines(args)
    for e, why in unavailable.items():
        print("compare_b1: skipping %s: %s" % (e, why), flush=True)

    workroot = tempfile.mkdtemp(prefix="b1cmp_")
    inp = prepare_inputs(workroot, args.particles)
    runs = []
    n, s = args.particles, args.steps
    try:
        for var in args.variant_list:
            for t in args.thread_list:
                engines = []
                for eng in args.engine_list:
                    if var not in SUPPORTS[eng]:
                        continue
                    if eng in unavailable:
                        rec = base_record(eng, var, t, n, s)
                        rec.update(status="skipped", reason=unavailable[eng])
                        runs.append(rec)
                        continue
                    engines.append(eng)
                # Repeats take the engines in turn (a, b, a, b, ...), so that a machine whose
                # speed drifts affects them alike; each engine's fastest run is kept.
                recs = {eng: [] for eng in engines}
                for k in range(args.repeat):
                    for eng in engines:
                        name = "%sN%d_S%d_%s_%s_t%d" % (args.tag + "_" if args.tag else "", n, s,
                                                        eng, var, t)
                        recs[eng].append(run_one(workroot, inp, args, eng, var, t,
                                                 name + ("_r%d" % k if args.repeat > 1 else "")))
                        if args.json:  # after every run: an interrupted session keeps them
                            partial = [best_of(r) for r in recs.values() if r]
                            write_doc(args.json, meta, note, old_runs + runs + partial,
                                      args.tolerance)
                runs.extend(best_of(recs[eng]) for eng in engines)
    finally:
        if args.keep_workdir:
            print("compare_b1: work dir kept at %s" % workroot)
        else:
            shutil.rmtree(workroot, ignore_errors=True)

    allruns = old_runs + runs
    ratios, checks = analyse(allruns, args.tolerance)
    print_report(allruns if args.append else runs, ratios, checks, args.tolerance)
    if args.json:
        write_doc(args.json, meta, note, allruns, args.tolerance)
        print("compare_b1: wrote %s" % args.json)
    if args.strict and any(c["result"] == "FAIL" for c in checks):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
