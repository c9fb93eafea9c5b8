"""Calibration: from the measured angles to microparameters (paper 4.1.5, 4.2.5).

:func:`calibrate` follows the paper's method, each step a root search
(:func:`agridem.calibrate.search.find_target`) on the quick case:

1. **RST, mu.** phi(mu) rises with mu: find mu with ``|phi - phi_RST| / phi_RST <
   tolerance`` (Table 1's angle by default), from the material's Table 6 value, in
   ``bracket["mu"]`` (Table 3's range). When even the top of the range stays below the
   target, ``mu_roll`` (rolling resistance) is the second knob, searched at that mu;
   a target still out of reach (or below the bottom of the range) is reported with
   the range measured and the parameter that would reach it, not forced.
2. **DST, k.** With mu (and mu_roll) fixed, find k (log scale, ``bracket["k"]``) so
   that the interface angle matches Table 2; then the RST angle is checked again at the
   new k (the paper's argument: the RST hardly depends on k).
3. **Replicates.** The quick case at the final point with every seed of ``seeds``:
   the scatter of the angle gives the interval of each calibrated parameter (the
   angle's standard deviation over the local slope of the search).
4. **Confirmation** (``quick_then_full``): one paper-size run at the final point of
   each test in ``confirm`` (the ring shear by default).

The lab tests are seen only through ``evaluate(test, params, quick=, seed=)``
(default: :class:`~agridem.calibrate.evaluate.LabEvaluator` on ``campaign``), so the
method runs as well on a synthetic phi (tests) or another simulator.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from agridem.calibrate.evaluate import LabEvaluator, Point
from agridem.calibrate.search import SearchResult, find_target
from agridem.errors import ConfigError

__all__ = ["calibrate", "calibrate_all", "check_options", "targets_for", "CalibrationResult",
           "DEFAULT_BRACKET", "PARAMS", "RESIDUES"]

#: The calibrated microparameters, in the order they are searched.
PARAMS = ("mu", "mu_roll", "k")
#: Search ranges: Table 3's for mu and k; mu_roll up to 0.5 (rolling-resistance issue).
DEFAULT_BRACKET = {"mu": (0.025, 0.75), "mu_roll": (0.0, 0.5), "k": (7.5e2, 1.0e5)}
#: The paper's residues (``--all``).
RESIDUES = ("flax", "canola", "corn", "oats", "wheat")
_SEARCH_EVALS = 10


@dataclass
class CalibrationResult:
    """What :func:`calibrate` found (``status``: ``calibrated`` or ``out_of_reach``)."""

    material: str
    status: str
    targets: dict
    params: dict
    achieved: dict
    relative_errors: dict
    tolerance: float
    reachable: dict
    out_of_reach: list
    intervals: dict
    evaluations: dict
    wall_s: float
    cpu_s: float
    rows: list = field(default_factory=list)
    searches: dict = field(default_factory=dict)
    base_material: object = None

    @property
    def history(self):
        """Every evaluation, in order (pandas DataFrame)."""
        import pandas as pd

        return pd.DataFrame(self.rows)

    def to_dict(self) -> dict:
        """What ``calibration.json`` holds."""
        from agridem._version import __version__
        from agridem.lab.base import jsonable

        return jsonable({
            "material": self.material, "status": self.status, "parameters": self.params,
            "targets_deg": self.targets, "achieved_deg": self.achieved,
            "relative_errors": self.relative_errors, "tolerance": self.tolerance,
            "reachable_deg": self.reachable, "out_of_reach": self.out_of_reach,
            "intervals": self.intervals, "evaluations": self.evaluations,
            "wall_s": self.wall_s, "cpu_s": self.cpu_s, "version": __version__,
        })

    def materials_toml(self) -> str:
        """A ``[materials.<name>]`` entry in the format of agridem/data/materials.toml."""
        from agridem.calibrate.outputs import materials_toml

        return materials_toml(self)

    def write(self, directory) -> list[str]:
        """calibration.json, history.csv, the search plots and materials.toml into ``directory``."""
        from agridem.calibrate.outputs import write_calibration

        return write_calibration(self, Path(directory))


class _Run:
    """The state of one calibration: the callback, the history, the counters."""

    def __init__(self, evaluate, tolerance: float):
        self.evaluate = evaluate
        self.tolerance = tolerance
        self.rows: list[dict] = []
        self.t0 = time.perf_counter()

    def point(self, step: str, test: str, params: dict, quick: bool, seed: int,
              target: float | None) -> Point:
        value = self.evaluate(test, dict(params), quick=quick, seed=seed)
        pt = value if isinstance(value, Point) else Point(test, dict(params), seed, quick,
                                                          phi_deg=float(value))
        err = abs(pt.phi_deg - target) / target if target else None
        self.rows.append({"step": step, "test": test, "mu": params.get("mu"),
                          "mu_roll": params.get("mu_roll"), "k": params.get("k"),
                          "seed": seed, "quick": quick, "phi_deg": pt.phi_deg,
                          "cohesion_pa": pt.cohesion_pa, "r2": pt.r2, "target_deg": target,
                          "relative_error": err, "wall_s": pt.wall_s, "cpu_s": pt.cpu_s,
                          "tasks": pt.tasks, "reused_tasks": pt.reused})
        return pt

    def search(self, step: str, test: str, name: str, fixed: dict, target: float,
               bracket: tuple[float, float], start: float, seed: int) -> SearchResult:
        def f(x: float) -> float:
            return self.point(step, test, {**fixed, name: x}, True, seed, target).phi_deg

        return find_target(f, target, bracket[0], bracket[1], start=start,
                           tolerance=self.tolerance, log_scale=(name == "k"),
                           max_evals=_SEARCH_EVALS)


def targets_for(material: str, tests, target_rst, target_dst) -> tuple[dict, object]:
    """The target angles (Table 1 / Table 2 unless given) and the residue's paper data."""
    from agridem.presets import get_paper_material

    pm = get_paper_material(material)
    if pm.kind != "residue":
        raise ConfigError(f"material = {material!r} is a {pm.kind}; calibrate takes a crop "
                          f"residue ({', '.join(RESIDUES)})")
    targets = {}
    if "rst" in tests:
        targets["rst"] = target_rst if target_rst is not None else pm.measured_internal_friction_deg
    if "dst" in tests:
        targets["dst"] = (target_dst if target_dst is not None
                          else pm.measured_interface_friction_deg)
    for test, value in targets.items():
        if value is None or not (0 < value < 90):
            raise ConfigError(f"target-{test} = {value} is out of range (0 < angle < 90 deg)")
    return targets, pm


def check_options(tests, params, tolerance, seeds, bracket) -> dict:
    """The options checked (one-line errors); the search ranges over :data:`DEFAULT_BRACKET`."""
    tests = tuple(tests)
    for t in tests:
        if t not in ("rst", "dst"):
            raise ConfigError(f"tests = {t!r} is not one of rst, dst")
    if not tests:
        raise ConfigError("tests must name rst, dst or both")
    for p in params:
        if p not in PARAMS:
            raise ConfigError(f"params = {p!r} is not one of {', '.join(PARAMS)}")
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ConfigError(f"tolerance = {tolerance} is out of range (0 < tolerance < 1)")
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ConfigError(f"seeds = {seeds} must list integers >= 0")
    ranges = dict(DEFAULT_BRACKET)
    for name, rng in (bracket or {}).items():
        if name not in PARAMS or len(rng) != 2 or not rng[0] < rng[1] or rng[0] < 0:
            raise ConfigError(f"bracket[{name!r}] = {rng} must be (lo, hi) with 0 <= lo < hi "
                              f"for one of {', '.join(PARAMS)}")
        ranges[name] = (float(rng[0]), float(rng[1]))
    if ranges["k"][0] <= 0:
        raise ConfigError(f"bracket['k'] = {ranges['k']} must be > 0 (a log-scale search)")
    return ranges


def _unreachable(test: str, search: SearchResult, param: str, other: str | None) -> dict:
    lo, hi = search.reachable
    above = search.status == "above_range"
    if above:
        hint = (f"{other} (not searched: add it to --params)" if other
                else f"a {param} above {search.param_range[1]:g} (widen the bracket)")
    else:
        hint = f"a {param} below {search.param_range[0]:g}" + (
            "" if search.param_range[0] > 0 else " (none: the range starts at 0)")
    return {"test": test, "target_deg": search.target, "parameter_searched": param,
            "range_deg": [lo, hi], "param_range": list(search.param_range),
            "direction": "above" if above else "below", "would_reach": hint}


def _rst_step(run: _Run, state: dict, target: float, params, ranges, seed: int,
              out: dict) -> None:
    """mu (then mu_roll at the top of mu's range) on the quick ring shear."""
    fixed = {"k": state["k"], "mu_roll": state["mu_roll"]}
    s = None
    if "mu" in params:
        s = run.search("rst-mu", "rst", "mu", fixed, target, ranges["mu"], state["mu"], seed)
        out["searches"]["rst-mu"] = s
        out["reachable"]["rst_mu"] = list(s.reachable)
        state["mu"] = s.x
    if (s is None or s.status == "above_range") and "mu_roll" in params:
        fixed = {"k": state["k"], "mu": state["mu"]}
        s = run.search("rst-mu_roll", "rst", "mu_roll", fixed, target, ranges["mu_roll"],
                       max(state["mu_roll"], ranges["mu_roll"][0]), seed)
        out["searches"]["rst-mu_roll"] = s
        out["reachable"]["rst_mu_roll"] = list(s.reachable)
        state["mu_roll"] = s.x
        name, other = "mu_roll", None
    else:
        name = "mu"
        other = "mu_roll" if "mu_roll" not in params else None
    if s is None:
        raise ConfigError("params must name mu or mu_roll to calibrate the ring shear angle")
    out["achieved"]["rst_quick"] = s.f
    if not s.converged:
        out["out_of_reach"].append(_unreachable("rst", s, name, other))


def _dst_step(run: _Run, state: dict, targets: dict, params, ranges, seed: int,
              out: dict) -> None:
    """k on the quick direct shear at mu fixed, then the RST angle again at the new k."""
    target = targets["dst"]
    if "k" in params:
        fixed = {"mu": state["mu"], "mu_roll": state["mu_roll"]}
        s = run.search("dst-k", "dst", "k", fixed, target, ranges["k"], state["k"], seed)
        out["searches"]["dst-k"] = s
        out["reachable"]["dst_k"] = list(s.reachable)
        state["k"] = s.x
        out["achieved"]["dst_quick"] = s.f
        if not s.converged:
            out["out_of_reach"].append(_unreachable("dst", s, "k", None))
    else:
        out["achieved"]["dst_quick"] = run.point("dst", "dst", dict(state), True, seed,
                                                 target).phi_deg
    if "rst" in targets:
        out["achieved"]["rst_recheck_quick"] = run.point(
            "rst-recheck", "rst", dict(state), True, seed, targets["rst"]).phi_deg


def _replicates(run: _Run, state: dict, targets: dict, seeds, out: dict) -> None:
    """Every seed at the final point; the angle's scatter as an interval on each parameter."""
    import statistics

    for test, target in targets.items():
        phis = [run.point(f"{test}-replicate", test, dict(state), True, seed, target).phi_deg
                for seed in seeds]
        sd = statistics.stdev(phis) if len(phis) > 1 else 0.0
        out["intervals"][test] = {"seeds": list(seeds), "phi_deg": phis,
                                  "phi_mean_deg": statistics.fmean(phis), "phi_std_deg": sd,
                                  "params": {}}
        for name, s in out["searches"].items():
            if not name.startswith(test) or s.bracket is None or not s.converged:
                continue
            param = name.split("-", 1)[1]
            x0, x1 = s.bracket
            f0 = dict(s.evaluations)
            if x0 == x1 or x0 not in f0 or x1 not in f0:
                continue
            log = param == "k"
            u0, u1 = (math.log10(x0), math.log10(x1)) if log else (x0, x1)
            slope = (f0[x1] - f0[x0]) / (u1 - u0)
            if slope <= 0:
                continue
            half = sd / slope
            u = math.log10(s.x) if log else s.x
            lo, hi = ((10 ** (u - half), 10 ** (u + half)) if log else (u - half, u + half))
            out["intervals"][test]["params"][param] = [lo, hi]


def _confirm(run: _Run, state: dict, targets: dict, seed: int, out: dict, confirm) -> None:
    """One paper-size run of each test of ``confirm`` at the final point."""
    for test, target in targets.items():
        if test not in confirm:
            continue
        out["achieved"][f"{test}_full"] = run.point(f"{test}-confirm", test, dict(state), False,
                                                    seed, target).phi_deg


def calibrate(campaign, material: str, *, tests=("rst", "dst"), target_rst_deg=None,
              target_dst_deg=None, tolerance: float = 0.02, params=("mu", "mu_roll", "k"),
              quick_then_full: bool = True, seeds=(1, 2, 3), bracket=None, evaluate=None,
              overrides: dict | None = None, confirm=("rst",),
              start: dict | None = None) -> CalibrationResult:
    """Calibrate ``material``'s microparameters against the measured angles (module doc).

    ``evaluate``: the callback ``(test, params, quick=, seed=) -> Point or angle``
    (default: the lab tests on ``campaign``, with ``overrides`` for every config).
    ``bracket``: ``{param: (lo, hi)}`` over :data:`DEFAULT_BRACKET`. ``confirm``: the
    tests confirmed at paper size when ``quick_then_full`` (the ring shear by default: a
    paper-size direct shear of 14,368 spheres adds 15 minutes and more on two cores).
    ``start``: where the searches begin (``{"mu": .., "mu_roll": .., "k": ..}``, e.g. read
    off a phi(mu, mu_r) map; default the residue's Table 6 values and mu_r = 0).
    """
    tests = tuple(tests)
    ranges = check_options(tests, params, tolerance, seeds, bracket)
    targets, pm = targets_for(material, tests, target_rst_deg, target_dst_deg)
    run = _Run(evaluate or LabEvaluator(campaign, pm.name, overrides), tolerance)
    m = pm.material
    state = {"mu": min(max(m.mu, ranges["mu"][0]), ranges["mu"][1]),
             "mu_roll": float(m.rolling_friction or 0.0),
             "k": min(max(m.kn, ranges["k"][0]), ranges["k"][1])}
    for name, value in (start or {}).items():
        if name not in state:
            raise ConfigError(f"start = {start}: {name!r} is not one of {', '.join(PARAMS)}")
        lo, hi = ranges[name]
        state[name] = min(max(float(value), lo), hi)
    out = {"searches": {}, "reachable": {}, "achieved": {}, "out_of_reach": [],
           "intervals": {}}
    seed = seeds[0]
    if "rst" in tests:
        _rst_step(run, state, targets["rst"], params, ranges, seed, out)
    if "dst" in tests and not out["out_of_reach"]:
        _dst_step(run, state, targets, params, ranges, seed, out)
    if not out["out_of_reach"]:
        _replicates(run, state, targets, seeds, out)
        if quick_then_full:
            _confirm(run, state, targets, seed, out, confirm)
    return _result(run, pm, targets, state, out, tolerance, quick_then_full)


def _result(run: _Run, pm, targets: dict, state: dict, out: dict, tolerance: float,
            full: bool) -> CalibrationResult:
    errors = {}
    for name, value in out["achieved"].items():
        test = name.split("_", 1)[0]
        if value is not None and test in targets:
            errors[name] = abs(value - targets[test]) / targets[test]
    rows = run.rows
    n_full = sum(1 for r in rows if not r["quick"])
    evaluations = {"total": len(rows), "quick": len(rows) - n_full, "full": n_full,
                   "tasks": sum(r["tasks"] for r in rows),
                   "tasks_reused": sum(r["reused_tasks"] for r in rows),
                   "searches": {k: s.n_evaluations for k, s in out["searches"].items()},
                   "paper_size_confirmation": full}
    return CalibrationResult(
        material=pm.name, status="out_of_reach" if out["out_of_reach"] else "calibrated",
        targets=targets, params=dict(state), achieved=out["achieved"], relative_errors=errors,
        tolerance=tolerance, reachable=out["reachable"], out_of_reach=out["out_of_reach"],
        intervals=out["intervals"], evaluations=evaluations,
        wall_s=time.perf_counter() - run.t0, cpu_s=sum(r["cpu_s"] or 0.0 for r in rows),
        rows=rows, searches=out["searches"], base_material=pm.material)


def calibrate_all(campaign, materials=RESIDUES, **options) -> dict[str, CalibrationResult]:
    """:func:`calibrate` for each residue in turn, on the same campaign (and cluster)."""
    return {m: calibrate(campaign, m, **options) for m in materials}
