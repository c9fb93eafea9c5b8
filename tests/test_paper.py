"""``agridem paper``: the study as one campaign, on the smallest real case.

One tiny plan (the quick ring at two normal stresses sheared 2 mm, flax only, a
tolerance the first evaluation meets) runs real simulations through the campaign, the
calibration, the sensitivity and the validation, and writes the report; a second run
reuses every task. The CLI's option errors are one line (exit 2).
"""
from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import pytest

from agridem.report.paper import QUICK_RST, Plan, quick_plan, run_paper, with_residues

#: Two 2 mm shears of the quick ring per evaluation (tests/test_rst.py's small case).
TINY_RST = dict(pressures=(25e3, 50e3), shear_displacement=0.002,
                residual_window=(0.001, 0.002))


def _tiny_plan() -> Plan:
    # The sensitivity's one value, the calibration's starting point and the validation at
    # Table 6 are one configuration (flax: k = 1e4 N/m, mu = 0.425): one evaluation, two
    # tasks, for all three steps.
    return Plan(quick=True, residues=("flax",), rst_overrides=dict(TINY_RST),
                rst_sensitivity={"mu": (0.425,)}, rst_sensitivity_fixed={"mu": {"k": 1e4}},
                calibrate_rst=("flax",), validate_rst=("flax",), seeds=(1,),
                tolerance=0.9, quick_then_full=False, reductions=["a test's tiny plan"])


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    lines: list[str] = []
    files = run_paper(out, _tiny_plan(), workers=1, progress=False, log=lines.append)
    return out, files, lines


def test_the_study_runs_as_one_campaign(paper_run):
    out, files, lines = paper_run
    study = json.loads((out / "study.json").read_text())
    prov = study["provenance"]
    assert prov["n_simulations"] == 2 and prov["n_failed"] == 0  # one point, two pressures
    assert prov["wall_s"] > 0 and prov["cpu_s"] > 0 and prov["machine"]["cpu_count"]
    roles = {(r["test"], r["role"]) for r in study["runs"]}
    assert roles == {("rst", "calibrated"), ("rst", "paper")}
    cal = json.loads((out / "calibration" / "flax" / "calibration.json").read_text())
    assert cal["status"] == "calibrated" and cal["evaluations"]["total"] >= 1
    page = files.html.read_text()
    assert "Figure 10" in page and "Figure 11" in page and "Figure 9" in page
    toml = tomllib.loads(files.materials.read_text())
    assert toml["materials"]["flax"]["mu"]["value"] == pytest.approx(cal["parameters"]["mu"])
    assert any("calibration: flax" in line for line in lines)


def test_a_second_run_reuses_every_task(paper_run, tmp_path):
    out, files, _ = paper_run
    before = (out / "tables" / "table4_rst.csv").read_text()
    run_paper(out, _tiny_plan(), workers=1, progress=False, log=lambda s: None)
    prov = json.loads((out / "study.json").read_text())["provenance"]
    assert prov["n_run"] == 0 and prov["n_reused"] == 2
    assert (out / "tables" / "table4_rst.csv").read_text() == before


def test_report_only_rebuilds_the_page(paper_run):
    out, files, _ = paper_run
    files.html.unlink()
    r = subprocess.run([sys.executable, "-m", "agridem.cli", "paper", "--report-only",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert files.html.exists()


@pytest.mark.parametrize("args, option", [(["--residues", "barley"], "--residues"),
                                          (["--workers", "0"], "--workers")])
def test_option_errors_are_one_line(args, option, tmp_path):
    r = subprocess.run([sys.executable, "-m", "agridem.cli", "paper", *args, "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert option in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_the_quick_plan_says_what_it_reduces():
    plan = with_residues(quick_plan(), ["flax", "wheat"])
    assert plan.residues == ("flax", "wheat") and plan.calibrate_rst == ("flax",)
    assert plan.rst_overrides == QUICK_RST and not plan.quick_then_full
    assert len(plan.reductions) >= 4 and all(isinstance(r, str) for r in plan.reductions)
