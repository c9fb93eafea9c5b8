"""A lab test evaluated at a set of microparameters, through a campaign.

One evaluation is one lab test (``rst`` or ``dst``) of one material at one set of
microparameters (``mu``, ``mu_roll``, ``k``) and one seed, at every normal stress of
its config. Each normal stress is its own campaign task (the config with that one
pressure), so that the pressures of every evaluation asked for at once spread over
the cluster's workers; the Mohr-Coulomb envelope is then fitted here to the
per-pressure results exactly as the lab run fits it (the measured normal stresses
and the residual / critical-state shear stresses).

:class:`LabEvaluator` is the callback the calibration and the sensitivity drive
(``evaluator(test, params, quick=..., seed=...) -> Point``); a test or a user may
pass any other callable that returns a :class:`Point` (or a plain angle).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from agridem.errors import ConfigError, SimulationError

__all__ = ["Point", "LabEvaluator", "lab_config", "material_field", "SHEAR_KEY", "points"]

#: The observable holding each test's shear stresses, per normal stress.
SHEAR_KEY = {"rst": "residual_shear_stress_pa", "dst": "shear_stress_pa",
             "synthetic": "residual_shear_stress_pa"}


@dataclass
class Point:
    """One evaluation: the envelope and the per-pressure stresses at ``params``."""

    test: str
    params: dict
    seed: int = 1
    quick: bool = True
    phi_deg: float = math.nan
    cohesion_pa: float = math.nan
    r2: float = math.nan
    normal_stress_pa: list = field(default_factory=list)
    normal_stress_measured_pa: list = field(default_factory=list)
    shear_stress_pa: list = field(default_factory=list)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    tasks: int = 0
    reused: int = 0
    errors: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors and math.isfinite(self.phi_deg)


def material_field(test: str) -> str:
    """The config field that names the residue (``material`` in the RST, ``residue`` in the DST)."""
    return "residue" if test == "dst" else "material"


def lab_config(test: str, material: str, params: dict, *, quick: bool, seed: int,
               overrides: dict | None = None):
    """The validated config of ``test`` for ``material`` at ``params`` (quick or paper size)."""
    from agridem.lab import lab_test

    entry = lab_test(test)
    kwargs = {material_field(test): material, "seed": seed, **(overrides or {}), **params}
    if quick:
        return entry.quick_config(**kwargs)
    return entry.config_class(**kwargs)


def _tasks_for(test: str, material: str, params: dict, quick: bool, seed: int,
               overrides: dict | None):
    from agridem.calibrate.campaign import Task

    if test == "synthetic":
        cfg = {**(overrides or {}), **params, "seed": seed, "quick": quick}
        pressures = cfg.pop("pressures", (12.5e3, 25e3, 50e3))
        return [Task("synthetic", {**cfg, "pressures": [p]}, _label(test, material, params, p,
                                                                     seed, quick))
                for p in pressures]
    base = lab_config(test, material, params, quick=quick, seed=seed, overrides=overrides)
    return [Task(test, base.with_params(pressures=(p,)).to_dict(),
                 _label(test, material, params, p, seed, quick)) for p in base.pressures]


def _label(test, material, params, p, seed, quick) -> str:
    values = " ".join(f"{k}={v:g}" for k, v in sorted(params.items()))
    return (f"{test} {material} {values} sigma={p / 1e3:g}kPa seed={seed}"
            + (" quick" if quick else ""))


def _fit(point: Point, measured_phi: float | None = None) -> None:
    from agridem.analysis.envelope import mohr_coulomb_fit

    if len(point.shear_stress_pa) >= 2:
        fit = mohr_coulomb_fit(point.normal_stress_measured_pa, point.shear_stress_pa,
                               measured_phi)
        point.phi_deg, point.cohesion_pa, point.r2 = fit.phi_deg, fit.cohesion_pa, fit.r2


def points(campaign, test: str, material: str, param_sets: list[dict], *, quick: bool = True,
           seeds=(1,), overrides: dict | None = None) -> list[Point]:
    """One :class:`Point` per (params, seed), all their tasks in one campaign run."""
    plan, tasks = [], []
    for params in param_sets:
        for seed in seeds:
            ts = _tasks_for(test, material, params, quick, seed, overrides)
            plan.append((params, seed, len(tasks), len(ts)))
            tasks.extend(ts)
    outcomes = campaign.run(tasks)
    key = SHEAR_KEY[test]
    result = []
    for params, seed, start, n in plan:
        pt = Point(test, dict(params), seed, quick, tasks=n)
        for o in outcomes[start:start + n]:
            pt.wall_s += o.wall_s
            pt.cpu_s += o.cpu_s
            pt.reused += int(o.reused)
            if o.status != "done":
                pt.errors.append(o.error or "failed")
                continue
            obs = o.observables
            pt.normal_stress_pa.extend(obs["normal_stress_pa"])
            pt.normal_stress_measured_pa.extend(obs.get("normal_stress_measured_pa")
                                                or obs["normal_stress_pa"])
            pt.shear_stress_pa.extend(obs[key])
        if not pt.errors:
            _fit(pt)
        result.append(pt)
    return result


class LabEvaluator:
    """The calibration's callback on real lab tests: ``(test, params, quick, seed) -> Point``.

    ``campaign``: where the tasks run and are stored; ``material``: the residue;
    ``overrides``: config fields for every evaluation (smaller cases in tests).
    A failed task is a :class:`SimulationError` naming it (the search cannot go on
    without that point).
    """

    def __init__(self, campaign, material: str, overrides: dict | None = None):
        if campaign is None:
            raise ConfigError("a LabEvaluator needs a campaign to run its tasks on")
        self.campaign = campaign
        self.material = material
        self.overrides = dict(overrides or {})

    def __call__(self, test: str, params: dict, *, quick: bool = True, seed: int = 1) -> Point:
        pt = points(self.campaign, test, self.material, [params], quick=quick, seeds=(seed,),
                    overrides=self.overrides)[0]
        if pt.errors:
            raise SimulationError(f"{test} at {params} (seed {seed}): {pt.errors[0]}")
        return pt
