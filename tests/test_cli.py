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
    """``agridem demo`` (one quick ring shear; ``make demo`` runs ``agridem paper --quick``)
    hands the quick RST of flax at the paper's three stresses to run_ring_shear (stopped
    there: the run itself is covered by test_rst.py)."""
    import agridem.lab.ring_shear as ring_shear

    seen = {}

    class Stop(Exception):
        pass

    def fake_run(cfg, **kw):
        seen["cfg"], seen["kw"] = cfg, kw
        raise Stop

    monkeypatch.setattr(ring_shear, "run_ring_shear", fake_run)
    from agridem.cli.demo import demo

    with pytest.raises(Stop):
        demo(out=tmp_path / "demo", material="flax", progress=False)
    cfg = seen["cfg"]
    assert cfg.quick and cfg.material == "flax"
    assert cfg.pressures == (12.5e3, 25e3, 50e3)
    assert seen["kw"]["out"] == tmp_path / "demo"


# ----------------------------------------------------------------------------- one-line errors
def _main(argv, capsys) -> tuple[int, str]:
    """Run ``agridem ARGV`` in this process: (exit code, stderr)."""
    from agridem.cli import main

    with pytest.raises(SystemExit) as stop:
        main(argv)
    return stop.value.code, capsys.readouterr().err


def test_rst_negative_seed_is_one_line_without_traceback():
    p = subprocess.run([sys.executable, "-m", "agridem.cli", "rst", "--quick", "--seed", "-1"],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "--seed = -1 is out of range (an integer 0..4294967295)" in p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["--inertial-number", "5"], "--inertial-number = 5.0 is out of range (0 < I <= "),
    (["--inertial-number", "0"], "--inertial-number = 0.0 is out of range"),
    (["--particles", "3"], "--particles = 3 is out of range (an integer >= 10)"),
    (["--diameter", "-1e-3"], "--diameter = -0.001 is out of range (> 0 m)"),
    (["--diameter", "0.02"], "--diameter = 0.02 is out of range (at most half the ring width"),
    (["--k", "-5"], "--k = -5.0 is out of range (> 0 N/m)"),
    (["--mu", "-0.1"], "--mu = -0.1 is out of range (>= 0)"),
    (["--displacement", "-0.01"], "--displacement = -0.01 is out of range (> 0 m)"),
    (["--shear-speed", "0"], "--shear-speed = 0.0 is out of range (> 0 m/s)"),
    (["--bulk-density", "0"], "--bulk-density = 0.0 is out of range (> 0 kg/m^3)"),
    (["--workers", "0"], "--workers = 0 is out of range (1..inf)"),
    (["--threads", "0"], "--threads = 0 is out of range (1.."),
    (["--pressures", "25e3,-1"], "--pressures = -1.0 is out of range (each normal stress > 0"),
    (["--material", "barley"], "--material = barley: unknown material 'barley'"),
    (["--material", "sandy-loam"], "--material = sandy-loam: it is a soil"),
])
def test_rst_bad_options_are_one_line_naming_option_value_and_range(args, message, capsys,
                                                                     tmp_path):
    code, err = _main(["rst", "--quick", "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2
    assert message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "summary.json").exists()


def test_rst_out_that_cannot_be_created_is_one_line(capsys, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, err = _main(["rst", "--quick", "--out", str(blocker / "sub")], capsys)
    assert code == 2
    assert f"--out = '{blocker / 'sub'}': cannot create or write the output folder" in err
    assert len(err.strip().splitlines()) == 1


def test_ucs_bad_options_are_one_line(capsys, tmp_path):
    code, err = _main(["ucs", "--seed", "-3", "--out", str(tmp_path)], capsys)
    assert code == 2 and "--seed = -3 is out of range" in err
    code, err = _main(["ucs", "--material", "flax", "--out", str(tmp_path)], capsys)
    assert code == 2 and "--material = flax: it has no bonds" in err
    blocker = tmp_path / "f"
    blocker.write_text("")
    code, err = _main(["ucs", "--out", str(blocker / "x")], capsys)
    assert code == 2 and "--out = " in err and "cannot create" in err


def test_a_run_whose_physics_broke_says_so_in_one_line(monkeypatch, capsys, tmp_path):
    """A SimulationError in a pressure's run: one line naming the pressure and the cause."""
    import agridem.lab.ring_shear as ring_shear
    from agridem.errors import SimulationError

    monkeypatch.setattr(ring_shear, "prepare_specimen",
                        lambda cfg, cache_dir=None, log=None, threads=None: (tmp_path / "s.npz",
                                                                              {"reused": True}))

    def broken(cfg, stress, specimen, progress=None, snapshot_dir=None, threads=None,
               checkpoint=None):
        raise SimulationError("the stresses became non-finite at 3.00 mm of shear")

    monkeypatch.setattr(ring_shear, "run_pressure", broken)
    code, err = _main(["rst", "--quick", "--pressures", "25e3,50e3", "--workers", "1",
                       "--no-progress", "--out", str(tmp_path / "o")], capsys)
    assert code == 1
    assert ("error: the simulation failed: ring shear at sigma = 25 kPa: the stresses became "
            "non-finite at 3.00 mm of shear") in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_the_physics_check_names_the_cause():
    from agridem.errors import SimulationError
    from agridem.lab.shear_test import check_records

    row = {"displacement_m": 0.002, "shear_stress_pa": float("nan"), "normal_stress_pa": 1.0}
    with pytest.raises(SimulationError, match="non-finite at 2.00 mm"):
        check_records([row], 25e3, "the top platen")
    lost = [{"displacement_m": 0.001 * i, "shear_stress_pa": 1.0, "normal_stress_pa": 10.0}
            for i in range(4)]
    with pytest.raises(SimulationError, match="the top disk lost the specimen"):
        check_records(lost, 25e3, "the top disk")
    check_records([{**lost[0], "normal_stress_pa": 25e3}], 25e3, "the top platen")


def test_commands_are_registered_one_module_each():
    names = {c.name for c in app.registered_commands}
    assert {"materials", "verify", "demo", "rst", "ucs"} <= names
    assert "bench" in {g.name for g in app.registered_groups}
