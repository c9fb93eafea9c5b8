"""The command line: version, benchmark output keys, clear errors on bad input."""
import json
import subprocess
import sys

import pytest

from typer.testing import CliRunner

from agridem import __version__
from agridem.cli import app

runner = CliRunner()


def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0
    assert __version__ in r.output


def test_bench_b1_json(tmp_path):
    out = tmp_path / "b1.json"
    r = runner.invoke(app, ["bench", "b1", "--particles", "400", "--steps", "300", "--threads",
                            "1", "--json", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    for key in ("particle_steps_per_s", "pp_contacts", "wall_contacts", "coordination_number",
                "bed_height_m", "kinetic_energy_j", "wall_s", "threads"):
        assert key in data
    assert data["threads"] == 1
    assert data["particle_steps_per_s"] > 0
    # 400 balls, 4 x 4 columns, 25 layers 2.2 mm apart: in 300 steps (3 ms) of free fall
    # the top ball drops g t^2 / 2 = 44 um, and nothing has touched yet.
    top0 = 1e-3 + 0.1e-3 + 24 * 2.2e-3 + 1e-3
    # Leapfrog from rest: after n steps the drop is g dt^2 n (n + 1) / 2.
    assert data["bed_height_m"] == pytest.approx(top0 - 9.81 * 1e-10 * 300 * 301 / 2, abs=1e-9)
    assert data["pp_contacts"] == 0


def test_bad_option_names_field_value_and_range():
    # Run as a real process: the message must come without a traceback.
    p = subprocess.run([sys.executable, "-m", "agridem.cli", "bench", "b1", "--particles", "5"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "--particles = 5" in p.stderr and "100.." in p.stderr
    assert "Traceback" not in p.stderr


def test_verify_unknown_selection():
    p = subprocess.run([sys.executable, "-m", "agridem.cli", "verify", "-k", "no-such-case"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "no-such-case" in p.stderr
    assert "Traceback" not in p.stderr


def test_demo_runs_the_quick_ring_shear_test(monkeypatch, tmp_path):
    """``agridem demo`` (what ``make demo`` runs) hands the quick RST of flax at the
    paper's three stresses to run_ring_shear (stopped there: the run itself is
    covered by test_rst.py)."""
    import agridem.lab.ring_shear as ring_shear

    seen = {}

    class Stop(Exception):
        pass

    def fake_run(cfg, **kw):
        seen["cfg"], seen["kw"] = cfg, kw
        raise Stop

    monkeypatch.setattr(ring_shear, "run_ring_shear", fake_run)
    from agridem.cli_demo import demo

    with pytest.raises(Stop):
        demo(out=tmp_path / "demo", material="flax", progress=False)
    cfg = seen["cfg"]
    assert cfg.quick and cfg.material == "flax"
    assert cfg.pressures == (12.5e3, 25e3, 50e3)
    assert seen["kw"]["out"] == tmp_path / "demo"
