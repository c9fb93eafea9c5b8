"""Checkpoints of a shear run (agridem.lab.resume): a ring shear killed mid-shear and
started again with the same ``out`` gives bitwise the uninterrupted run's curves and
residual strength; a finished pressure is reused; another config is refused.

The case is a thin quick-ring specimen (400 spheres of 4 mm, 3 mm of shear at one
normal stress): not a physical test, only enough steps for several checkpoints.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError
from agridem.lab.resume import PressureCheckpoint, RunCheckpoints, read_lab, write_lab
from agridem.lab.ring_shear import prepare_specimen, quick_config, run_ring_shear

CASE = dict(pressures=[25e3], n_particles=400, shear_displacement=0.003,
            residual_window=[0.001, 0.003], threads=1)
EVERY = 2000  # steps between checkpoints (the compression takes ~2e4, the shear ~2e4)

SCRIPT = """
import json, sys
from agridem.lab.ring_shear import quick_config, run_ring_shear
if __name__ == "__main__":
    run_ring_shear(quick_config(**json.loads(sys.argv[1])), out=sys.argv[2], workers=1,
                   cache_dir=sys.argv[3], progress=False, checkpoint_every_steps=int(sys.argv[4]))
"""


def _config():
    return quick_config(**CASE)


def _run(out, cache, **kw):
    return run_ring_shear(_config(), out=out, workers=1, cache_dir=cache, progress=False, **kw)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    path = tmp_path_factory.mktemp("resume_cache")
    prepare_specimen(_config(), cache_dir=path, threads=1)
    return path


def _kill_mid_shear(out, cache) -> dict:
    """Start the run in a subprocess, SIGKILL it two checkpoints into the shearing."""
    script = out.parent / "resume_run.py"
    script.write_text(SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), json.dumps(CASE), str(out), str(cache),
                             str(EVERY)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    latest = out / "checkpoints" / "sigma_25kPa" / "latest.json"
    first = None
    deadline = time.monotonic() + 3600  # only against a hang: the run's end is seen
    try:
        while time.monotonic() < deadline:
            assert proc.poll() is None, f"the run ended before it was killed: {proc.stderr.read()}"
            try:
                meta = json.loads(latest.read_text())
            except (OSError, ValueError):
                meta = None
            if meta is not None and meta["stage"] == "shear":
                first = meta["seq"] if first is None else first
                if meta["seq"] >= first + 2:
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.wait()
                    # It may have written one more since: the last one is resumed.
                    return json.loads(latest.read_text())
            time.sleep(0.02)
        raise AssertionError("no shear checkpoint appeared")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def runs(cache, tmp_path_factory):
    """(uninterrupted result, killed-then-resumed result, the resumed run's out, the kill)."""
    ref = _run(tmp_path_factory.mktemp("ref"), cache, checkpoint_every_s=None)
    out = tmp_path_factory.mktemp("killed") / "out"
    killed = _kill_mid_shear(out, cache)
    lines: list[str] = []
    res = run_ring_shear(_config(), out=out, workers=1, cache_dir=cache, progress=False,
                         log=lines.append, checkpoint_every_steps=EVERY)
    return ref, res, out, killed, lines


def _same_bits(a, b) -> bool:
    return (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)) or (a != a and b != b)


def test_killed_run_resumes_bitwise(runs):
    ref, res, out, killed, lines = runs
    run = res.runs[0]
    assert run.info["resumed_at_step"] == killed["step"], lines
    assert any("resumed at step" in line for line in lines), lines
    assert float.hex(run.residual["shear_stress_pa"]) == float.hex(
        ref.runs[0].residual["shear_stress_pa"])
    assert list(res.curves.columns) == list(ref.curves.columns)
    for name in ref.curves.columns:
        a, b = ref.curves[name].to_numpy(), res.curves[name].to_numpy()
        assert a.shape == b.shape and all(_same_bits(x, y) for x, y in zip(a, b)), name
    assert run.info["profile"] == ref.runs[0].info["profile"]
    assert res.summary["residual_shear_stress_pa"] == ref.summary["residual_shear_stress_pa"]
    # The run's states are removed once its outputs are written; the result stays.
    assert not (out / "checkpoints" / "sigma_25kPa").exists()
    assert (out / "checkpoints" / "result_25kPa.npz").is_file()


def test_finished_pressure_is_reused(runs, cache):
    _, res, out, _, _ = runs
    lines: list[str] = []
    again = run_ring_shear(_config(), out=out, workers=1, cache_dir=cache, progress=False,
                           log=lines.append, checkpoint_every_steps=EVERY)
    assert any("kPa reused" in line for line in lines), lines
    assert again.summary["residual_shear_stress_pa"] == res.summary["residual_shear_stress_pa"]
    assert again.curves.equals(res.curves)
    assert json.loads((out / "summary.json").read_text())["residual_shear_stress_pa"] == (
        res.summary["residual_shear_stress_pa"])


def test_other_config_in_the_same_out_is_refused(runs, cache):
    out = runs[2]
    with pytest.raises(ConfigError) as err:
        run_ring_shear(_config().with_params(mu=0.3), out=out, workers=1, cache_dir=cache,
                       progress=False)
    msg = str(err.value)
    assert "\n" not in msg and "another rst config" in msg and str(out) in msg


def test_other_thread_count_is_the_same_config(tmp_path):
    cfg = _config()
    RunCheckpoints.open(tmp_path, cfg)
    assert RunCheckpoints.open(tmp_path, cfg.with_params(threads=2)) is not None


def test_lab_files_keep_every_bit(tmp_path):
    data = {"x": [0.1, -0.0, math.inf, -math.inf, math.nan, 1e-310], "n": 3, "t": (1.5, None),
            "a": np.arange(6.0).reshape(2, 3) / 7, "nested": {"s": "text", "b": True,
                                                           "z": (np.ones(2), 2.0)}}
    write_lab(tmp_path / "lab.npz", data)
    back = read_lab(tmp_path / "lab.npz")
    assert all(_same_bits(a, b) for a, b in zip(back["x"], data["x"]))
    assert back["t"] == (1.5, None) and back["n"] == 3 and back["nested"]["s"] == "text"
    np.testing.assert_array_equal(back["a"], data["a"])
    assert isinstance(back["nested"]["z"], tuple)
    assert not list(tmp_path.glob("*.tmp"))


def test_damaged_checkpoint_starts_the_pressure_again(tmp_path):
    sim = Simulation(gravity=(0, 0, -9.81))
    sim.add_material(Material("g", kn=1e4, ks=1e4, mu=0.5, density=1000.0))
    sim.add_balls([[0, 0, 0], [0, 0, 3e-3]], 1e-3, "g")
    ck = PressureCheckpoint(tmp_path / "p", every_s=None, every_steps=10)
    ck.save(sim, "shear", {"records": [1.0]})
    ck.save(sim, "shear", {"records": [1.0, 2.0]})
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [
        "lab_2.npz", "latest.json", "state_2.npz"]
    sim2, stage, progress = PressureCheckpoint(tmp_path / "p").load()
    assert stage == "shear" and progress["records"] == [1.0, 2.0]
    state = tmp_path / "p" / "state_2.npz"
    state.write_bytes(state.read_bytes()[: state.stat().st_size // 2])
    with pytest.warns(RuntimeWarning, match="cannot be read.*truncated") as caught:
        assert PressureCheckpoint(tmp_path / "p").load() is None
    assert len([w for w in caught if w.category is RuntimeWarning]) == 1
