"""The study report (agridem.report): tables beside the paper's, figures, warnings,
materials.toml and the exports, the self-contained page (and a real browser's view of it).

The study directory here is a TEST FIXTURE written by the test itself: lab-result
folders in the lab's file format with synthetic numbers (labelled so in their
summaries), and a calibration.json produced by the real calibration code
(agridem.calibrate.calibration.calibrate) on the campaign layer's synthetic
response (agridem.calibrate.tasks.synthetic_phi). Nothing here is presented as a
simulation result; tests/test_paper.py runs real (tiny) simulations.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from agridem.report.build import write_report
from agridem.report.checks import study_warnings
from agridem.report.study import load_run, load_study, write_index

FIXTURE = "TEST FIXTURE: synthetic numbers written by tests/test_report.py"
CHROMIUM = Path("/usr/bin/chromium")


def _lab_folder(path: Path, test: str, material: str, stresses, phi_deg: float, *,
                k=1e4, mu=0.425, inertial=9.7e-4, slips=(0.03, 0.05), warnings=()):
    """A lab result folder in the lab's format (summary.json + one CSV per stress)."""
    path.mkdir(parents=True)
    tau = [s * math.tan(math.radians(phi_deg)) for s in stresses]
    rst = test == "rst"
    summary = {
        "test": "ring_shear" if rst else "direct_shear", ("material" if rst else "residue"):
        material, "k": k, "mu": mu, "mu_roll": 0.0, "quick": True,
        "normal_stress_pa": list(stresses), "normal_stress_measured_pa": list(stresses),
        ("residual_shear_stress_pa" if rst else "shear_stress_pa"): tau,
        "residual_window_m": [0.006, 0.012], "critical_window_m": [0.002, 0.004],
        "phi_deg": phi_deg if len(stresses) > 1 else None, "cohesion_pa": 0.0, "r2": 1.0,
        "measured_phi_deg": 26.0, "inertial_number_max": inertial,
        "inertial_number_per_run": [inertial] * len(stresses), "inertial_number_limit": 1e-3,
        "bottom_slip": [slips[0]] * len(stresses), "top_slip": [slips[1]] * len(stresses),
        "band_inside": [True] * len(stresses), "escaped_particles": [0] * len(stresses),
        "wall_s": 1.0, "warnings": list(warnings), "note": FIXTURE,
    }
    (path / "summary.json").write_text(json.dumps(summary))
    for s, t in zip(stresses, tau):
        u = np.linspace(0, 0.012 if rst else 0.004, 25)
        df = pd.DataFrame({"displacement_m": u, "strain": u / 0.04,
                           "shear_stress_pa": t * (1 - np.exp(-u / 0.001)),
                           "normal_stress_pa": s})
        label = f"{s / 1e3:g}".replace(".", "p")
        df.to_csv(path / f"{test}_sigma_{label}kPa.csv", index=False)
    return path


def _synthetic_calibration(folder: Path):
    """The real calibration method on the synthetic response: flax's RST reachable, its
    DST target (47.4 deg) beyond the synthetic phi(k), so reported out of reach."""
    from agridem.calibrate.calibration import calibrate
    from agridem.calibrate.tasks import synthetic_phi

    def evaluate(test, params, *, quick=True, seed=1):
        return synthetic_phi(params["mu"], params["mu_roll"], params["k"], seed)

    res = calibrate(None, "flax", evaluate=evaluate, seeds=(1, 2), quick_then_full=False,
                    params=("mu", "k"))
    res.write(folder)
    return res


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    cal = _synthetic_calibration(root / "calibration" / "flax")
    # The calibrated RST as a campaign leaves it: one folder per normal stress.
    cal_rst = [_lab_folder(root / "runs" / f"cal_rst_{i}", "rst", "flax", (s,), 25.9,
                           k=cal.params["k"], mu=cal.params["mu"])
               for i, s in enumerate((25e3, 50e3))]
    paper_rst = _lab_folder(root / "runs" / "paper_rst", "rst", "flax", (25e3, 50e3), 19.3,
                            slips=(0.03, 0.35), warnings=["a stage did not settle (fixture)"])
    paper_dst = _lab_folder(root / "runs" / "paper_dst", "dst", "flax", (12.5e3, 40e3), 29.0,
                            inertial=1.2e-3)
    sens = root / "sensitivity" / "sensitivity_rst_mu.csv"
    sens.parent.mkdir(parents=True)
    pd.DataFrame([{"param": "mu", "value": mu, "normal_stress_pa": s,
                   "shear_stress_pa": s * (0.2 + 0.3 * mu), "phi_deg": 15 + 10 * mu}
                  for mu in (0.025, 0.1, 0.75) for s in (25e3, 50e3)]).to_csv(sens, index=False)
    write_index(root, {
        "title": FIXTURE, "quick": True, "residues": ["flax", "wheat"],
        "reductions": ["a test fixture"],
        "provenance": {"version": "test", "wall_s": 12.0, "cpu_s": 20.0, "n_simulations": 6,
                       "seeds": [1, 2]},
        "sensitivity": [{"test": "rst", "material": "flax", "param": "mu", "figure": "9",
                         "table": sens, "fixed": {"k": 7.5e3}}],
        "calibrations": [{"material": "flax", "file": root / "calibration" / "flax" /
                          "calibration.json"}],
        "runs": [{"test": "rst", "material": "flax", "role": "calibrated", "dirs": cal_rst},
                 {"test": "rst", "material": "flax", "role": "paper", "dir": paper_rst},
                 {"test": "dst", "material": "flax", "role": "paper", "dir": paper_dst}],
        "failures": [{"label": "dst flax sigma=25kPa", "error": "fixture failure"}],
    })
    files = write_report(root)
    return root, files, cal


def test_runs_of_one_pressure_each_are_merged_with_their_envelope(study):
    root, _, _ = study
    s = load_study(root)
    run = s.run("rst", "flax", "calibrated")
    assert run.summary["normal_stress_pa"] == [25e3, 50e3]
    assert run.phi_deg == pytest.approx(25.9, abs=1e-9)
    assert sorted(run.curves["normal_stress_target_pa"].unique()) == [25e3, 50e3]
    single = load_run(root / "runs" / "cal_rst_0", "rst", "flax")
    assert single.phi_deg is None  # one pressure: no envelope


def test_tables_set_agridem_beside_the_paper(study):
    root, files, cal = study
    t4 = pd.read_csv(root / "tables" / "table4_rst.csv").set_index("residue")
    assert t4.loc["flax", "measured_deg"] == 26.0 and t4.loc["flax", "paper_pfc3d_deg"] == 25.8
    assert t4.loc["wheat", "measured_deg"] == 16.4
    # agridem's angle is the calibration's at its final point (the replicates' mean, else
    # the ring shear re-checked at the final k).
    mean = (cal.intervals.get("rst") or {}).get("phi_mean_deg") or \
        cal.achieved["rst_recheck_quick"]
    assert t4.loc["flax", "agridem_deg"] == pytest.approx(mean, rel=1e-5)
    assert t4.loc["flax", "agridem_relative_error_pct"] == pytest.approx(
        100 * (mean - 26.0) / 26.0, rel=1e-5)
    assert t4.loc["flax", "agridem_at_table6_deg"] == pytest.approx(19.3)
    assert math.isnan(t4.loc["wheat", "agridem_deg"])  # not calibrated: empty, not made up
    t6 = pd.read_csv(root / "tables" / "table6_microparameters.csv").set_index("residue")
    assert t6.loc["flax", "agridem_mu"] == pytest.approx(cal.params["mu"], rel=1e-5)
    t7 = pd.read_csv(root / "tables" / "table7_interface.csv").set_index("residue")
    k = cal.params["k"]
    assert t7.loc["flax", "agridem_kn_n_per_m"] == pytest.approx(2 * k * 5.4e3 / (k + 5.4e3),
                                                                 rel=1e-5)
    v = pd.read_csv(root / "tables" / "validation_table6.csv")
    dst = v[v["test"] == "dst"].iloc[0]
    assert dst["difference_deg"] == pytest.approx(29.0 - 47.7)
    assert {"headline.csv", "table8_dst.csv", "sensitivity_rst_flax_mu.csv"} <= {
        p.name for p in files.tables}


def test_warnings_quote_what_the_runs_reported(study):
    root, _, _ = study
    kinds = {(w.kind, w.where.split(" (")[0]) for w in study_warnings(load_study(root))}
    assert ("platen slip", "rst flax") in kinds  # top_slip 35 %
    assert ("inertial number", "dst flax") in kinds  # 1.2e-3 > 1e-3
    assert ("run", "rst flax") in kinds  # the run's own warning
    assert ("failed task", "dst flax sigma=25kPa") in kinds
    assert any(k == "target out of reach" for k, _ in kinds)  # flax's DST (synthetic phi)
    text = (root / "report.md").read_text()
    assert "out of reach" in text or "beyond" in text or "above" in text


def test_materials_toml_reads_back_as_agridem_materials(study):
    from agridem.presets import _parse_material

    root, files, cal = study
    data = tomllib.loads(files.materials.read_text())
    assert data["schema_version"] == 1
    flax = _parse_material("flax", data["materials"]["flax"])
    assert flax.material.kn == cal.params["k"] and flax.material.ks == cal.params["k"]
    assert flax.material.mu == cal.params["mu"]
    assert flax.measured_internal_friction_deg == 26.0
    soil = _parse_material("sandy-loam", data["materials"]["sandy-loam"])
    assert soil.material.pb_kn == 1.25e10 and soil.kind == "soil"
    assert "wheat" not in data["materials"]  # not calibrated: not written


def test_exports_map_the_conventions(study):
    root, files, cal = study
    k, mu = cal.params["k"], cal.params["mu"]
    pfc = files.exports["pfc3d"].read_text()
    assert f"'kn' {2 * k:.6g}" in pfc and "rrlinear" in pfc and "damp 0.7" in pfc
    yade = files.exports["yade"].read_text()
    assert f"young={k / 1e-3:.6g}" in yade and "damping=0.7" in yade
    compile(yade, "yade_materials.py", "exec")  # valid Python
    lig = files.exports["liggghts"].read_text()
    kn = re.search(r"property/global kn peratomtypepair 2 (\S+) (\S+) (\S+) (\S+)", lig)
    assert float(kn.group(1)) == pytest.approx(k, rel=1e-5)
    assert float(kn.group(2)) == pytest.approx(2 * k * 5.4e3 / (k + 5.4e3), rel=1e-5)
    assert f"{mu:.6g}" in lig


def test_the_page_is_self_contained(study):
    root, files, _ = study
    page = files.html.read_text()
    assert "<script" not in page and "http://" not in page and "https://" not in page
    imgs = re.findall(r'<img[^>]*src="([^"]*)"', page)
    assert len(imgs) == len(files.figures) >= 4  # Figure 9, 10, 11, the calibration path
    assert all(src.startswith("data:image/png;base64,") and len(src) > 1000 for src in imgs)
    assert page.count("<table") == len(files.tables)
    for needle in ("Table 4", "Table 6", "Table 7", "Table 8", "Validation", "Provenance",
                   "Warnings", "materials.toml", "a test fixture"):
        assert needle in page
    md = files.markdown.read_text()
    assert md.count("![") == len(files.figures)


def test_an_unfinished_study_says_so(study, tmp_path):
    root, _, _ = study
    index = json.loads((root / "study.json").read_text())
    index["complete"] = False
    (root / "study.json").write_text(json.dumps(index))
    try:
        files = write_report(root, tmp_path / "partial")
        assert "Not complete" in files.html.read_text()
    finally:
        index.pop("complete")
        (root / "study.json").write_text(json.dumps(index))


def test_report_needs_a_study_index(tmp_path):
    from agridem.errors import ConfigError

    with pytest.raises(ConfigError, match="study.json"):
        write_report(tmp_path)
    (tmp_path / "study.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ConfigError, match="not a agridem-paper-study"):
        write_report(tmp_path)


@pytest.mark.skipif(not CHROMIUM.exists(), reason="Chromium is not installed "
                    "(/usr/bin/chromium; Debian package chromium): no browser check")
def test_the_page_in_a_real_browser(study, tmp_path):
    root, files, _ = study
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}"]
    url = files.html.resolve().as_uri()
    dom = subprocess.run([str(CHROMIUM), *flags, "--dump-dom", url], capture_output=True,
                         text=True, timeout=120).stdout
    tables = re.findall(r"<table.*?</table>", dom, flags=re.S)
    assert len(tables) == len(files.tables)
    assert all(t.count("<tr>") >= 2 for t in tables)  # a header and rows
    imgs = re.findall(r'<img[^>]*src="(data:image/png;base64,[^"]+)"', dom)
    assert len(imgs) == len(files.figures)
    shot = tmp_path / "page.png"
    subprocess.run([str(CHROMIUM), *flags, f"--screenshot={shot}", "--window-size=1280,4000",
                    url], capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 20_000
    import matplotlib.image as mpimg

    pixels = mpimg.imread(shot)
    assert pixels.std() > 0.05  # not a blank page
