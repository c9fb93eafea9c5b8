"""``agridem paper``: the paper's whole study as one campaign, and its report.

:func:`run_paper` runs, on one :class:`~agridem.calibrate.campaign.Campaign` (so a
second run reuses every finished simulation, and a killed one resumes):

1. the sensitivity analyses (Figures 8, 9: RST over k and mu; Figures 13, 14: DST
   over k and mu for flax);
2. the RST calibration of each residue against Table 1 (mu, then mu_r where mu alone
   falls short), and the DST calibration against Table 2 (k with mu fixed):
   Tables 4, 6, 7, 8 and Figures 10, 11, 15, 16;
3. the validation: agridem at the paper's Table 6 microparameters;

then writes ``study.json`` (:mod:`agridem.report.study`) and the report
(:func:`agridem.report.build.write_report`).

What each run size does is a :class:`Plan`: :func:`paper_plan` (the paper-size tests,
Table 3's values, three seeds, a paper-size confirmation) and :func:`quick_plan` (about
ten minutes on two cores: :data:`QUICK_REDUCTIONS` says what it leaves out, and the
report repeats it). Every lab test of a plan is built with the same config fields, so
a point that two steps share (the calibration's starting point and the validation at
Table 6, the DST sensitivity's base and the DST validation) is one task, run once.

Run under ``if __name__ == "__main__":`` (the LocalCluster's workers import the calling
script again), as ``agridem paper`` does.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from agridem.report.paper_data import RESIDUES

__all__ = ["Plan", "paper_plan", "quick_plan", "with_residues", "run_paper", "QUICK_REDUCTIONS"]

#: Config fields of every quick ring shear: the quick ring at two normal stresses, sheared
#: 12 mm with the residual window at 6-12 mm (its curves are flat after about 6 mm,
#: docs/ring_shear.md).
QUICK_RST = dict(pressures=(25e3, 50e3), shear_displacement=0.012,
                 residual_window=(0.006, 0.012))
#: Config fields of every quick direct shear: the reduced box of tests/test_dst.py (40 mm,
#: 323 + 389 spheres of 4 mm) to 10 % strain at two normal stresses.
QUICK_DST = dict(box_diameter=0.040, n_soil=323, n_residue=389, shear_strain=0.10,
                 settle_window=500, segments_per_half=32, pressures=(12.5e3, 40e3))

#: What --quick leaves out or reduces (the report lists these).
QUICK_REDUCTIONS = [
    "ring shear: the quick ring (1,210 spheres of 4 mm) at 25 and 50 kPa (not 12.5 kPa), "
    "sheared 12 mm with the residual window at 6-12 mm (the paper: 9,680 spheres of 2 mm, "
    "100 mm, window from 60 mm)",
    "direct shear: the reduced box of the tests (40 mm, 323 + 389 spheres of 4 mm) to 10 % "
    "strain at 12.5 and 40 kPa (the paper: 63.5 mm, 6,523 + 7,845 spheres of 2 mm, 15 %, "
    "three stresses)",
    "sensitivity: 3 values per parameter at the two normal stresses (k 7.5e2, 7.5e3, 2.5e4 "
    "N/m: Table 3 goes to 1e5, whose runs take 3 times the steps of 1e4; mu 0.025, 0.1, "
    "0.75 in the RST, 0.1, 0.425, 0.75 in the DST); the RST's mu analysis at k = 7.5e3 N/m "
    "(the paper's own calibration stiffness, section 4.1.5) instead of Table 3's 7.5e4",
    "calibration: flax only (RST and DST), to 10 % instead of the paper's 2 % (the "
    "angle of the quick cases' two stresses scatters by a few degrees from run to run, "
    "docs/report.md), one seed (no replicate interval), no paper-size confirmation, k "
    "searched in 7.5e2-2.5e4 N/m",
    "validation at Table 6: flax only",
]


@dataclass
class Plan:
    """What a study runs: the residues, each test's config fields, the sensitivity
    values, which residues are calibrated and validated, seeds and search options."""

    quick: bool
    residues: tuple[str, ...]
    rst_overrides: dict = field(default_factory=dict)
    dst_overrides: dict = field(default_factory=dict)
    rst_sensitivity: dict = field(default_factory=dict)  # param -> values
    dst_sensitivity: dict = field(default_factory=dict)
    rst_sensitivity_fixed: dict = field(default_factory=dict)  # param varied -> held values
    sensitivity_material: str = "flax"
    calibrate_rst: tuple[str, ...] = ()
    calibrate_dst: tuple[str, ...] = ()
    validate_rst: tuple[str, ...] = ()
    validate_dst: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (1, 2, 3)
    tolerance: float = 0.02
    quick_then_full: bool = True
    bracket: dict | None = None
    reductions: list = field(default_factory=list)


def paper_plan(residues=RESIDUES) -> Plan:
    """The paper-size study: Table 3's values, every residue calibrated and validated,
    three seeds, the calibration confirmed at paper size."""
    from agridem.calibrate.sensitivity import default_values

    residues = tuple(residues)
    flax = ("flax",) if "flax" in residues else ()
    return Plan(quick=False, residues=residues,
                rst_sensitivity={"k": default_values("k"), "mu": default_values("mu")},
                dst_sensitivity={"k": default_values("k"), "mu": default_values("mu")}
                if flax else {},
                calibrate_rst=residues, calibrate_dst=residues, validate_rst=residues,
                validate_dst=residues, seeds=(1, 2, 3), quick_then_full=True)


def quick_plan(residues=RESIDUES) -> Plan:
    """About ten minutes on two cores (see :data:`QUICK_REDUCTIONS`)."""
    residues = tuple(residues)
    flax = ("flax",) if "flax" in residues else residues[:1]
    return Plan(quick=True, residues=residues, rst_overrides=dict(QUICK_RST),
                dst_overrides=dict(QUICK_DST),
                rst_sensitivity={"k": (7.5e2, 7.5e3, 2.5e4),
                                 "mu": (0.025, 0.1, 0.75)},
                dst_sensitivity={"k": (2.5e3, 1.0e4, 2.5e4), "mu": (0.1, 0.425, 0.75)}
                if "flax" in residues else {},
                rst_sensitivity_fixed={"mu": {"k": 7.5e3}},
                sensitivity_material=flax[0] if flax else "flax",
                calibrate_rst=flax, calibrate_dst=flax, validate_rst=flax, validate_dst=flax,
                seeds=(1,), tolerance=0.10, quick_then_full=False,
                bracket={"k": (7.5e2, 2.5e4)}, reductions=list(QUICK_REDUCTIONS))


class _Recorder:
    """A campaign that remembers every outcome it returned (the study's bookkeeping)."""

    def __init__(self, campaign):
        self.campaign = campaign
        self.outcomes: dict[str, object] = {}

    def run(self, tasks, **kw):
        out = self.campaign.run(tasks, **kw)
        for o in out:
            prev = self.outcomes.get(o.key)
            # A task computed in this study counts as run even if a later step reuses it.
            if prev is None or (prev.reused and not o.reused):
                self.outcomes[o.key] = o
        return out


def _overrides(plan: Plan, test: str) -> dict:
    return plan.rst_overrides if test == "rst" else plan.dst_overrides


def _run_dirs(rec: _Recorder, plan: Plan, test: str, material: str, params: dict,
              seed: int) -> list[Path]:
    """The task folders of ``test`` at ``params`` (one per normal stress; run if missing)."""
    from agridem.calibrate.campaign import Task
    from agridem.calibrate.evaluate import lab_config

    base = lab_config(test, material, params, quick=plan.quick, seed=seed,
                      overrides=_overrides(plan, test))
    tasks = [Task(test, base.with_params(pressures=(p,)).to_dict(),
                  f"{test} {material} sigma={p / 1e3:g}kPa") for p in base.pressures]
    outcomes = rec.run(tasks)
    return [o.out for o in outcomes if o.status == "done"]


def _sensitivities(rec: _Recorder, plan: Plan, out: Path, log) -> list[dict]:
    from agridem.calibrate.sensitivity import sensitivity

    entries = []
    figures = {("rst", "k"): "8", ("rst", "mu"): "9", ("dst", "k"): "13", ("dst", "mu"): "14"}
    for test, values in (("rst", plan.rst_sensitivity), ("dst", plan.dst_sensitivity)):
        for param, vals in values.items():
            held = dict(plan.rst_sensitivity_fixed.get(param, {})) if test == "rst" else {}
            log(f"sensitivity: {test} {plan.sensitivity_material} over {param} "
                f"({len(vals)} values)")
            res = sensitivity(rec, test, plan.sensitivity_material, param, list(vals),
                              quick=plan.quick, seed=plan.seeds[0],
                              **{**_overrides(plan, test), **held})
            res.write(out / "sensitivity")
            entries.append({"test": test, "material": plan.sensitivity_material,
                            "param": param, "figure": figures[test, param],
                            "table": out / "sensitivity" / f"sensitivity_{test}_{param}.csv",
                            "fixed": {k: v for k, v in res.base.items()
                                      if isinstance(v, (int, float))}})
    return entries


def _evaluator(rec: _Recorder, plan: Plan, material: str):
    """One callback for both tests, each with its own config fields."""
    from agridem.calibrate.evaluate import LabEvaluator

    by_test = {t: LabEvaluator(rec, material, _overrides(plan, t)) for t in ("rst", "dst")}

    def evaluate(test, params, *, quick=True, seed=1):
        return by_test[test](test, params, quick=quick, seed=seed)

    return evaluate


def _calibrations(rec: _Recorder, plan: Plan, out: Path, log, step_done, state: dict):
    """Each residue's calibration (its files, its runs at the calibrated point) into
    ``state``; the report is rewritten after each residue."""
    from agridem.calibrate.calibration import calibrate

    for name in plan.calibrate_rst:
        tests = ("rst", "dst") if name in plan.calibrate_dst else ("rst",)
        log(f"calibration: {name} ({', '.join(tests)})")
        try:
            res = calibrate(rec, name, tests=tests, tolerance=plan.tolerance,
                            quick_then_full=plan.quick_then_full, seeds=plan.seeds,
                            bracket=plan.bracket, evaluate=_evaluator(rec, plan, name))
        except Exception as exc:  # noqa: BLE001 - one residue's failure ends only its part
            from agridem.calibrate.tasks import one_line_error

            state["failures"].append({"label": f"calibration {name}",
                                      "error": one_line_error(exc)})
            continue
        folder = out / "calibration" / name
        res.write(folder)
        state["calibrations"].append({"material": name, "file": folder / "calibration.json"})
        achieved = res.achieved
        for test in tests:
            if f"{test}_quick" not in achieved and f"{test}_recheck_quick" not in achieved:
                continue  # not run (the ring shear's target was out of reach)
            dirs = _run_dirs(rec, plan, test, name, dict(res.params), plan.seeds[0])
            if dirs:
                state["runs"].append({"test": test, "material": name, "role": "calibrated",
                                      "dirs": dirs})
        step_done()
    return state["calibrations"], state["runs"], state["failures"]


def _validation(rec: _Recorder, plan: Plan, log) -> list[dict]:
    from agridem.presets import get_paper_material

    runs = []
    for test, names in (("rst", plan.validate_rst), ("dst", plan.validate_dst)):
        for name in names:
            m = get_paper_material(name).material
            params = {"k": float(m.kn), "mu": float(m.mu), "mu_roll": 0.0}
            log(f"validation: {test} {name} at Table 6 (k = {m.kn:g} N/m, mu = {m.mu:g})")
            dirs = _run_dirs(rec, plan, test, name, params, plan.seeds[0])
            if dirs:
                runs.append({"test": test, "material": name, "role": "paper", "dirs": dirs})
    return runs


def _provenance(rec: _Recorder, plan: Plan, command: str, started: str, wall: float,
                scheduler, workers) -> dict:
    import datetime as _dt

    from agridem._version import __version__
    from agridem.io.manifest import git_info, machine_info

    outs = list(rec.outcomes.values())
    return {"version": __version__, "git": git_info(), "machine": machine_info(),
            "command": command, "seeds": list(plan.seeds), "started_utc": started,
            "finished_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "wall_s": wall, "cpu_s": sum(o.cpu_s for o in outs),
            "task_wall_s": sum(o.wall_s for o in outs),
            "n_simulations": len(outs), "n_run": sum(not o.reused for o in outs),
            "n_reused": sum(o.reused for o in outs),
            "n_failed": sum(o.status != "done" for o in outs),
            "scheduler": scheduler, "workers": workers}


def run_paper(out, plan: Plan, *, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, log=print, command: str = "agridem paper"):
    """Run ``plan`` as one campaign in ``out/campaign``, write ``out/study.json`` and the
    report; returns the :class:`~agridem.report.build.ReportFiles`.

    The index and the report are written after each step as well (``complete`` false
    until the last), so a long study's page shows what has finished so far.
    """
    import datetime as _dt

    from agridem.calibrate.campaign import Campaign

    out = Path(out)
    t0 = time.perf_counter()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    state = {"sensitivity": [], "calibrations": [], "runs": [], "failures": []}
    with Campaign(out / "campaign", scheduler=scheduler, workers=workers,
                  progress=progress, log=log) as campaign:
        rec = _Recorder(campaign)

        def step_done(complete: bool = False):
            return _write(out, plan, rec, state, command, started, time.perf_counter() - t0,
                          scheduler, campaign.workers, complete)

        state["sensitivity"] = _sensitivities(rec, plan, out, log)
        step_done()
        _calibrations(rec, plan, out, log, step_done, state)
        state["runs"] += _validation(rec, plan, log)
        return step_done(complete=True)


def _write(out: Path, plan: Plan, rec: _Recorder, state: dict, command: str, started: str,
           wall: float, scheduler, workers, complete: bool):
    """``study.json`` and the report of what has finished."""
    from agridem.report.build import write_report
    from agridem.report.study import write_index

    failures = state["failures"] + [{"label": o.task.label or o.key[:16], "error": o.error}
                                    for o in rec.outcomes.values() if o.status != "done"]
    index = {"title": "agridem paper", "quick": plan.quick, "complete": complete,
             "residues": list(plan.residues), "reductions": list(plan.reductions),
             "plan": _plan_dict(plan), "sensitivity": [dict(e) for e in state["sensitivity"]],
             "calibrations": [dict(c) for c in state["calibrations"]],
             "runs": [dict(r) for r in state["runs"]], "failures": failures,
             "provenance": _provenance(rec, plan, command, started, wall, scheduler, workers)}
    write_index(out, index)
    return write_report(out)


def _plan_dict(plan: Plan) -> dict:
    from agridem.lab.base import jsonable

    d = {k: getattr(plan, k) for k in plan.__dataclass_fields__ if k != "reductions"}
    return jsonable(d)


def with_residues(plan: Plan, residues) -> Plan:
    """``plan`` restricted to ``residues`` (the order of the paper's tables)."""
    keep = [r for r in RESIDUES if r in set(residues)]

    def only(names):
        return tuple(n for n in names if n in keep)

    return replace(plan, residues=tuple(keep), calibrate_rst=only(plan.calibrate_rst),
                   calibrate_dst=only(plan.calibrate_dst), validate_rst=only(plan.validate_rst),
                   validate_dst=only(plan.validate_dst))

