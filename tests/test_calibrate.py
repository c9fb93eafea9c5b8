"""The calibration of issue 26 on synthetic responses: the root search, the steps, the outputs.

The lab tests are replaced by callbacks (the calibration sees a test only through
``evaluate(test, params, quick=, seed=)``), so these run in well under a second each;
one test drives the whole calibration through a real campaign of synthetic tasks.
"""
from __future__ import annotations

import json
import math
import tomllib

import pytest

from agridem.calibrate.calibration import DEFAULT_BRACKET, calibrate
from agridem.calibrate.evaluate import Point
from agridem.calibrate.search import find_target
from agridem.calibrate.tasks import synthetic_phi
from agridem.errors import ConfigError


def phi_of_mu(mu: float) -> float:
    """A monotone phi(mu) with a plateau, like the ring shear's (about 13 to 31 deg)."""
    return 12.0 + 20.0 * math.tanh(2.5 * mu)


class Counter:
    def __init__(self, f):
        self.f, self.calls = f, []

    def __call__(self, x):
        self.calls.append(x)
        return self.f(x)


@pytest.mark.parametrize("target", [26.0, 18.9, 16.4, 30.0])
def test_root_search_reaches_the_target_in_few_evaluations(target):
    f = Counter(phi_of_mu)
    r = find_target(f, target, 0.025, 0.75, start=0.425, tolerance=0.02)
    assert r.status == "converged"
    assert abs(phi_of_mu(r.x) - target) / target <= 0.02
    assert r.n_evaluations == len(f.calls) <= 6
    assert len(set(f.calls)) == len(f.calls)  # memoised: no point asked for twice
    # the answer is the inverse of phi, within the width in mu that the tolerance allows
    exact = math.atanh((target - 12.0) / 20.0) / 2.5
    slope = 50.0 * (1.0 - math.tanh(2.5 * exact) ** 2)
    assert abs(r.x - exact) <= 1.1 * 0.02 * target / slope


def test_tight_tolerance_and_log_scale():
    r = find_target(phi_of_mu, 26.0, 0.025, 0.75, start=0.425, tolerance=1e-4)
    assert r.converged and abs(r.f - 26.0) <= 26.0 * 1e-4
    assert r.n_evaluations <= 10
    g = Counter(lambda k: synthetic_phi(0.3, 0.0, k))
    r = find_target(g, 27.0, 7.5e2, 1e5, start=1e4, tolerance=0.005, log_scale=True)
    assert r.converged and abs(r.f - 27.0) <= 27.0 * 0.005
    assert all(7.5e2 <= k <= 1e5 for k in g.calls)


def test_unreachable_target_is_reported_with_its_range():
    r = find_target(phi_of_mu, 40.0, 0.025, 0.75, start=0.425, tolerance=0.02)
    assert r.status == "above_range"
    assert r.reachable[1] == pytest.approx(phi_of_mu(0.75))
    assert r.x == 0.75 and r.n_evaluations == 2
    r = find_target(phi_of_mu, 10.0, 0.025, 0.75, start=0.425, tolerance=0.02)
    assert r.status == "below_range" and r.reachable[0] == pytest.approx(phi_of_mu(0.025))


def test_search_options_are_checked():
    with pytest.raises(ConfigError, match="tolerance"):
        find_target(phi_of_mu, 26.0, 0.0, 0.75, tolerance=0.0)
    with pytest.raises(ConfigError, match="lo < hi"):
        find_target(phi_of_mu, 26.0, 0.75, 0.1)
    with pytest.raises(ConfigError, match="log scale"):
        find_target(phi_of_mu, 26.0, 0.0, 1.0, log_scale=True)


def synthetic_lab(offset_dst: float = 15.0, full_shift: float = 0.1):
    """A stand-in for the two lab tests: the DST angle above the RST's, sensitive to k."""
    calls = []

    def evaluate(test, params, *, quick, seed):
        calls.append((test, dict(params), quick, seed))
        phi = synthetic_phi(params["mu"], params["mu_roll"], 1e4, seed)
        if test == "dst":
            phi += offset_dst + 6.0 * math.log10(params["k"] / 1e4)
        return Point(test, dict(params), seed, quick, phi_deg=phi + (0 if quick else full_shift),
                     tasks=3, wall_s=1.0, cpu_s=2.0)

    return evaluate, calls


def test_calibration_rst_then_dst_to_the_tolerance(tmp_path):
    evaluate, calls = synthetic_lab()
    res = calibrate(None, "flax", evaluate=evaluate, seeds=(1, 2, 3), confirm=("rst", "dst"))
    d = res.to_dict()
    assert d["status"] == "calibrated" and d["targets_deg"] == {"rst": 26.0, "dst": 47.4}
    for name in ("rst_quick", "dst_quick", "rst_full", "dst_full"):
        assert d["relative_errors"][name] < 0.02, name
    p = d["parameters"]
    assert DEFAULT_BRACKET["mu"][0] <= p["mu"] <= DEFAULT_BRACKET["mu"][1]
    assert p["mu_roll"] == 0.0  # mu alone reaches 26 deg: the second knob is not used
    assert d["evaluations"]["total"] == len(res.history) == len(calls)
    assert abs(evaluate("dst", p, quick=True, seed=1).phi_deg - 47.4) < 0.02 * 47.4
    # the DST search ran at the RST's mu; the RST angle is checked again at the new k
    steps = list(res.history["step"])
    assert steps.index("dst-k") > steps.index("rst-mu")
    assert "rst-recheck" in steps and steps[-2:] == ["rst-confirm", "dst-confirm"]
    assert all(c[1]["mu"] == p["mu"] for c in calls if c[0] == "dst")
    assert d["evaluations"]["searches"]["rst-mu"] <= 8
    assert d["evaluations"]["full"] == 2
    # replicates: an interval on mu from the seeds' scatter
    iv = d["intervals"]["rst"]
    assert iv["seeds"] == [1, 2, 3] and iv["phi_std_deg"] > 0
    lo, hi = iv["params"]["mu"]
    assert lo < p["mu"] < hi
    files = res.write(tmp_path)
    assert {"calibration.json", "history.csv", "search_rst.png", "search_dst.png",
            "materials.toml"} <= set(files)
    assert json.loads((tmp_path / "calibration.json").read_text())["status"] == "calibrated"


def test_materials_toml_entry_reads_back_as_a_material():
    from agridem.presets import _parse_material

    evaluate, _ = synthetic_lab()
    res = calibrate(None, "flax", evaluate=evaluate, seeds=(1,), quick_then_full=False)
    data = tomllib.loads(res.materials_toml())
    entry = data["materials"]["flax"]
    pm = _parse_material("flax", entry)
    assert pm.material.mu == pytest.approx(res.params["mu"])
    assert pm.material.kn == pm.material.ks == pytest.approx(res.params["k"])
    assert pm.measured_internal_friction_deg == 26.0
    assert pm.simulated_interface_friction_deg == pytest.approx(res.achieved["dst_quick"])


def test_rolling_friction_is_the_second_knob():
    evaluate, calls = synthetic_lab()
    res = calibrate(None, "flax", tests=("rst",), target_rst_deg=40.0, evaluate=evaluate,
                    seeds=(1,), quick_then_full=False)
    assert res.status == "calibrated"
    assert res.params["mu"] == DEFAULT_BRACKET["mu"][1] and res.params["mu_roll"] > 0
    assert res.relative_errors["rst_quick"] < 0.02
    assert "rst-mu_roll" in set(res.history["step"])
    # a start read off a map: the first point asked for is there
    res = calibrate(None, "flax", tests=("rst",), target_rst_deg=40.0, evaluate=evaluate,
                    seeds=(1,), quick_then_full=False, start={"mu": 0.75, "mu_roll": 0.2})
    assert res.rows[0]["mu"] == 0.75 and res.rows[0]["mu_roll"] == 0.2
    assert res.status == "calibrated"


def test_out_of_reach_names_the_range_and_the_parameter():
    evaluate, _ = synthetic_lab()
    res = calibrate(None, "flax", tests=("rst",), target_rst_deg=40.0, params=("mu", "k"),
                    evaluate=evaluate, seeds=(1,))
    assert res.status == "out_of_reach"
    (item,) = res.out_of_reach
    assert item["direction"] == "above" and item["parameter_searched"] == "mu"
    assert item["range_deg"][1] == pytest.approx(synthetic_phi(0.75))
    assert "mu_roll" in item["would_reach"]
    # not forced: no confirmation and no replicates of a point that misses the target
    assert set(res.history["step"]) == {"rst-mu"}
    res = calibrate(None, "flax", tests=("rst",), target_rst_deg=60.0, evaluate=evaluate,
                    seeds=(1,))
    assert res.status == "out_of_reach"
    assert res.out_of_reach[0]["parameter_searched"] == "mu_roll"
    assert "widen" in res.out_of_reach[0]["would_reach"]


def test_calibration_options_are_checked():
    evaluate, _ = synthetic_lab()
    with pytest.raises(ConfigError, match="tests"):
        calibrate(None, "flax", tests=("xst",), evaluate=evaluate)
    with pytest.raises(ConfigError, match="params"):
        calibrate(None, "flax", params=("mu", "damping"), evaluate=evaluate)
    with pytest.raises(ConfigError, match="sandy-loam|residue"):
        calibrate(None, "sandy-loam", evaluate=evaluate)
    with pytest.raises(ConfigError, match="bracket"):
        calibrate(None, "flax", bracket={"mu": (0.5, 0.1)}, evaluate=evaluate)
    with pytest.raises(ConfigError, match="campaign"):
        calibrate(None, "flax")


def test_calibration_through_a_campaign_of_synthetic_tasks(tmp_path):
    """The real evaluator: one task per normal stress, envelopes fitted, all stored."""
    from agridem.calibrate.campaign import Campaign
    from agridem.calibrate.evaluate import LabEvaluator, points

    with Campaign(tmp_path / "c", workers=2, progress=False) as campaign:
        ev = LabEvaluator(campaign, "flax")
        pt = points(campaign, "synthetic", "flax", [{"mu": 0.3, "mu_roll": 0.0, "k": 1e4}])[0]
        assert pt.tasks == 3 and pt.ok
        assert pt.phi_deg == pytest.approx(synthetic_phi(0.3), abs=1e-9)
        res = calibrate(campaign, "flax", tests=("rst",), evaluate=lambda test, params, **kw:
                        ev("synthetic", params, **kw), seeds=(1, 2), quick_then_full=False)
        assert res.status == "calibrated" and res.relative_errors["rst_quick"] < 0.02
        assert res.evaluations["tasks"] == 3 * len(res.history)
        again = calibrate(campaign, "flax", tests=("rst",), evaluate=lambda test, params, **kw:
                          ev("synthetic", params, **kw), seeds=(1, 2), quick_then_full=False)
    assert again.params == res.params
    assert again.evaluations["tasks_reused"] == again.evaluations["tasks"]


@pytest.mark.slow
def test_calibration_of_a_tiny_ring_shear_on_dask(tmp_path):
    """The whole RST step on real (tiny) ring shear tasks: the angle measured at mu = 0.3
    is found again from Table 6's 0.425, within the tolerance."""
    from agridem.calibrate.campaign import Campaign
    from agridem.calibrate.evaluate import LabEvaluator

    tiny = dict(pressures=(25e3, 50e3), shear_displacement=2e-3, residual_window=(1e-3, 2e-3))
    with Campaign(tmp_path, workers=2, progress=False) as campaign:
        target = LabEvaluator(campaign, "flax", tiny)("rst", {"mu": 0.3, "k": 1e4,
                                                             "mu_roll": 0.0}).phi_deg
        res = calibrate(campaign, "flax", tests=("rst",), target_rst_deg=target, seeds=(1,),
                        quick_then_full=False, overrides=tiny)
    assert res.status == "calibrated", res.to_dict()
    assert res.relative_errors["rst_quick"] < 0.02
    assert res.evaluations["searches"]["rst-mu"] <= 8
    assert res.history["tasks"].sum() == 2 * len(res.history)
