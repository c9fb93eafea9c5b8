"""Virtual ring shear test: short runs of the quick case, outputs, CLI, quick-vs-full check.

All runs share one prepared specimen (the quick case's, kept in a temporary
cache for the module) and are sheared a short distance only: the residual state
of the 4 mm quick specimen is reached after about 5 mm (docs/ring_shear.md), so
a few millimetres show the trends the checks ask for.  The shear rate is never
raised above the inertial-number limit.
"""
from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from typer.testing import CliRunner

from agridem.analysis.envelope import mohr_coulomb_fit
from agridem.cli.rst import parse_pressures, rst
from agridem.errors import ConfigError
from agridem.lab import ring_shear as R
from agridem.lab.ring_shear import (
    RingShearConfig,
    inertial_number,
    prepare_specimen,
    quick_config,
    run_ring_shear,
    shear_rate_for,
)
from agridem.lab.runner import share_cores

PRESSURES = (12.5e3, 25e3, 50e3)
#: Short runs: 8 mm of shear, residual over 4-8 mm (after the small peak).
SHORT = dict(shear_displacement=0.008, residual_window=(0.004, 0.008), threads=1)
#: Residual strengths of the paper-size ring (benchmarks/rst_full.py --reference).
REFERENCE = Path(__file__).parent / "data" / "rst_quick_vs_full.json"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("rst_cache")
    prepare_specimen(quick_config(threads=1), cache_dir=path, threads=1)
    return path


@pytest.fixture(scope="module")
def flax_short(cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("rst_flax")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no inertial-number warning
        res = run_ring_shear(quick_config(pressures=PRESSURES, **SHORT), out=out, workers=2,
                             cache_dir=cache, progress=False)
    return res


# ----------------------------------------------------------------------------- physics checks
def test_tau_rises_with_normal_stress(flax_short):
    tau = flax_short.residual_shear_stress_pa
    assert all(b > a for a, b in zip(tau, tau[1:])), tau
    # Cohesionless spheres: the envelope passes close to the origin.
    env = flax_short.envelope
    assert env.r2 > 0.98
    assert abs(env.cohesion_pa) < 0.15 * tau[0]
    assert 5 < env.phi_deg < 35


def test_servo_holds_normal_stress_during_shearing(flax_short):
    for run in flax_short.runs:
        df = run.curve
        shearing = df[df.displacement_m >= 1e-3]
        dev = np.abs(shearing.normal_stress_pa / run.normal_stress_target_pa - 1.0)
        assert dev.max() < 0.02, (run.normal_stress_target_pa, dev.max())
        assert run.info["servo_sample_rms_deviation"] < 0.05


def test_shear_band_inside_specimen(flax_short):
    """No gross slip at the serrated platens: the particle layer next to each platen
    moves with it, and the largest velocity jump is inside the specimen."""
    for run in flax_short.runs:
        info = run.info
        assert info["bottom_slip"] < 0.3, info["bottom_slip"]
        assert info["top_slip"] < 0.3, info["top_slip"]
        assert info["band_inside"], (info["bottom_slip"], info["top_slip"],
                                     info["max_interior_jump"])
        prof = info["profile"]["rotation_fraction"]
        assert prof[0] > 0.6 and prof[-1] < 0.4


def test_inertial_number_below_limit(flax_short):
    s = flax_short.summary
    assert 0 < s["inertial_number_max"] < 1e-3
    assert len(s["inertial_number_per_run"]) == 3


def test_phi_rises_with_particle_friction(cache):
    phis = []
    for mu in (0.0, 0.1, 0.4):
        cfg = quick_config(mu=mu, pressures=(25e3, 50e3), shear_displacement=0.005,
                           residual_window=(0.0025, 0.005), threads=1)
        res = run_ring_shear(cfg, workers=2, cache_dir=cache, progress=False)
        phis.append(res.phi_deg)
    assert phis[0] < phis[1] < phis[2], phis
    assert phis[2] - phis[0] > 5.0, phis


# ----------------------------------------------------------------------------- outputs
def test_outputs_written(flax_short):
    out = flax_short.out
    s = json.loads((out / "summary.json").read_text())
    for key in ("test", "material", "k", "mu", "normal_stress_pa", "residual_shear_stress_pa",
                "phi_deg", "cohesion_pa", "r2", "measured_phi_deg", "relative_error",
                "n_particles", "inertial_number_max", "wall_s", "seed", "version"):
        assert key in s, key
    assert s["test"] == "ring_shear" and s["material"] == "flax"
    assert s["k"] == 1e4 and s["mu"] == 0.425  # Table 6
    assert s["measured_phi_deg"] == 26.0  # Table 1
    assert s["relative_error"] == pytest.approx(abs(s["phi_deg"] - 26.0) / 26.0)
    assert s["normal_stress_pa"] == list(PRESSURES)
    for p in ("12p5", "25", "50"):
        df = pd.read_csv(out / f"rst_sigma_{p}kPa.csv")
        for col in ("displacement_m", "shear_stress_pa", "normal_stress_pa", "platen_height_m",
                    "unbalanced_ratio", "coordination_number"):
            assert col in df.columns
        assert df.displacement_m.iloc[-1] == pytest.approx(SHORT["shear_displacement"], rel=1e-3)
        assert (df.coordination_number > 2).all()
    for name in ("stress_displacement.png", "envelope.png"):
        assert (out / name).stat().st_size > 10_000
    m = json.loads((out / "manifest.json").read_text())
    assert m["seed"] == 1 and m["version"] == s["version"]
    assert m["config"]["n_particles"] == 1210
    assert "machine" in m and "threads" in m and "git" in m and m["wall_s"] > 0
    # A cached specimen names the code that prepared it (the cache key does not).
    assert s["specimen_prepared_by"]["commit"] == m["git"]["commit"]
    # The curves DataFrame of the Python result holds all pressures.
    assert set(flax_short.curves.normal_stress_target_pa) == set(PRESSURES)


def test_specimen_is_reused_and_has_the_bulk_density(cache):
    path, info = prepare_specimen(quick_config(threads=1), cache_dir=cache)
    assert info["reused"] and path.is_file()
    assert info["bulk_density"] == pytest.approx(220.0, rel=1e-3)
    assert info["unbalanced_ratio"] < 1e-3
    assert 0.45 < info["packing_fraction"] < 0.65
    # mu and the pressures are not part of the specimen; the seed is.
    assert (quick_config(mu=0.1).specimen_hash() == quick_config().specimen_hash())
    assert quick_config(seed=2).specimen_hash() != quick_config().specimen_hash()


# ----------------------------------------------------------------------------- rate and config
def test_shear_rate_gives_target_inertial_number():
    cfg = RingShearConfig().resolved()
    omega = shear_rate_for(cfg, 12.5e3, 0.017, 360.0)
    target = cfg.inertial_number_target
    assert 0.9e-3 <= target < cfg.inertial_number_limit == 1e-3
    assert inertial_number(omega, cfg, 12.5e3, 0.017, 360.0) == pytest.approx(target)
    # h_b = min(10 d, H): a specimen taller than 10 d uses 10 d.
    assert shear_rate_for(cfg, 12.5e3, 0.05, 360.0) == pytest.approx(
        target * math.sqrt(12.5e3 / 360.0) * 10 / cfg.r_mean)


def test_fast_rate_warns(cache):
    cfg = quick_config(pressures=(50e3,), shear_speed=0.5, shear_displacement=0.002,
                       residual_window=(0.001, 0.002), threads=1)
    with pytest.warns(RuntimeWarning, match="inertial number"):
        res = run_ring_shear(cfg, workers=1, cache_dir=cache, progress=False)
    assert res.summary["inertial_number_max"] > 1e-3


def test_config_validation():
    with pytest.raises(ConfigError, match="mu"):
        RingShearConfig(mu=-0.1)
    with pytest.raises(ConfigError, match="residual_window"):
        RingShearConfig(shear_displacement=0.05, residual_window=(0.06, 0.1))
    with pytest.raises(ConfigError):
        RingShearConfig(pressures=())
    with pytest.raises(ConfigError, match="crop residue"):
        RingShearConfig(material="sandy-loam").resolved()
    with pytest.raises(ConfigError, match="unknown material"):
        RingShearConfig(material="barley").resolved()
    assert parse_pressures("12.5e3, 25e3,50e3") == PRESSURES
    assert parse_pressures("12.5kPa,25kPa") == (12.5e3, 25e3)
    with pytest.raises(ConfigError):
        parse_pressures("12.5e3,abc")
    cfg = RingShearConfig(material="wheat").resolved()
    assert cfg.mu == 0.025 and cfg.measured_phi_deg == 16.4


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command()(rst)
    return app


def test_cli_runs_and_reports(cache, tmp_path):
    out = tmp_path / "cli"
    r = CliRunner().invoke(_app(), [
        "--material", "flax", "--quick", "--pressures", "25e3,50e3", "--displacement", "0.002",
        "--workers", "1", "--threads", "1", "--out", str(out), "--cache-dir", str(cache),
        "--no-progress", "--mu", "0.3", "--vtk"])
    assert r.exit_code == 0, r.output
    assert "phi =" in r.output
    s = json.loads((out / "summary.json").read_text())
    assert s["mu"] == 0.3 and s["quick"]
    assert s["residual_window_m"] == pytest.approx([0.0012, 0.002])
    pvd = sorted((out / "vtk").glob("*/rst_particles.pvd"))
    assert len(pvd) == 2, list((out / "vtk").glob("*"))


def test_cli_rejects_bad_option(tmp_path):
    r = CliRunner().invoke(_app(), ["--pressures", "abc", "--out", str(tmp_path)])
    assert r.exit_code != 0
    assert isinstance(r.exception, ConfigError) and "--pressures" in str(r.exception)


# ----------------------------------------------------------------------------- quick vs full
def _full_ring_reference() -> dict[float, float]:
    ref = json.loads(REFERENCE.read_text())["full"]
    assert ref["n_particles"] == RingShearConfig().n_particles
    assert ref["diameter_m"] == RingShearConfig().diameter
    return dict(zip(ref["normal_stress_pa"], ref["residual_shear_stress_pa"]))


def _check_quick_against_full(pressures, cache) -> None:
    full = _full_ring_reference()
    res = run_ring_shear(quick_config(pressures=pressures, threads=1), workers=2,
                         cache_dir=cache, progress=False)
    for p, tau in zip(pressures, res.residual_shear_stress_pa):
        assert abs(tau / full[p] - 1.0) < 0.10, (p, tau, full[p])


def test_quick_case_matches_full_ring_at_50kpa(cache):
    """The quick case (1,210 spheres of 4 mm, its default 20 mm of shear) gives the
    paper-size ring's residual strength (9,680 spheres of 2 mm) within 10 %.

    The paper-size numbers are stored (tests/data/rst_quick_vs_full.json, from
    benchmarks/rst_full.py: tens of CPU minutes per normal stress); the quick
    side is computed here. One normal stress by default, the fastest to shear;
    AGRIDEM_SLOW=1 checks all three.
    """
    _check_quick_against_full((50e3,), cache)


@pytest.mark.slow
def test_quick_case_matches_full_ring_all_pressures(cache):
    _check_quick_against_full(tuple(sorted(_full_ring_reference())), cache)


def test_envelope_of_module_run_is_consistent(flax_short):
    env = mohr_coulomb_fit(flax_short.summary["normal_stress_measured_pa"],
                           flax_short.summary["residual_shear_stress_pa"], 26.0)
    assert env.phi_deg == pytest.approx(flax_short.phi_deg)
    assert R.RESIDUE == "residue"


def test_workers_take_the_cores_freed_by_finished_pressures():
    """With two pressures running each worker gets half the cores; left alone, all."""
    import numba

    class Running:
        value = 2

    cores = min(os.cpu_count() or 1, numba.config.NUMBA_NUM_THREADS)
    before = numba.get_num_threads()
    try:
        share_cores(Running, workers=2)
        assert numba.get_num_threads() == max(1, (os.cpu_count() or 1) // 2)
        Running.value = 1
        share_cores(Running, workers=2)
        assert numba.get_num_threads() == cores
        Running.value = 3  # more pressures than workers: still one share per worker
        share_cores(Running, workers=2)
        assert numba.get_num_threads() == max(1, (os.cpu_count() or 1) // 2)
    finally:
        numba.set_num_threads(before)


# ----------------------------------------------------------------------------- lab-test protocol
def test_protocol_config_copies_and_serialises():
    from agridem.lab import lab_test

    test = lab_test("rst")
    cfg = test.quick_config()
    assert isinstance(cfg, RingShearConfig) and cfg.quick and cfg.TEST == "rst"
    new = cfg.with_params(mu=0.2)
    assert new.mu == 0.2 and cfg.mu is None
    assert new.specimen_hash() == cfg.specimen_hash()  # mu is assigned after packing
    assert cfg.with_params(k=2e4).specimen_hash() != cfg.specimen_hash()
    with pytest.raises(ConfigError, match="mu = -1"):
        cfg.with_params(mu=-1)
    with pytest.raises(ConfigError, match="unknown parameter"):
        cfg.with_params(no_such_parameter=0.1)
    rolled = cfg.with_params(mu_roll=0.1)  # rolling friction, assigned after packing too
    assert rolled.mu_roll == 0.1 and rolled.specimen_hash() == cfg.specimen_hash()
    assert RingShearConfig.from_dict(json.loads(json.dumps(new.to_dict()))) == new
    with pytest.raises(ConfigError, match="unknown option"):
        RingShearConfig.from_dict({"no_such_field": 1})


def test_protocol_result_has_curves_observables_summary(flax_short):
    from agridem.lab.base import LabResult

    assert isinstance(flax_short, LabResult)
    assert isinstance(flax_short.curves, pd.DataFrame)
    obs = flax_short.observables
    assert obs["phi_deg"] == flax_short.phi_deg == flax_short.summary["phi_deg"]
    assert obs["cohesion_pa"] == flax_short.cohesion_pa and obs["r2"] == flax_short.r2
    assert obs["residual_shear_stress_pa"] == flax_short.residual_shear_stress_pa
    assert obs["normal_stress_pa"] == list(PRESSURES)
