"""Rolling resistance (PFC rrlinear, physics.md 11): the property, its inheritance, the
law's verification cases (agridem.verify.rolling_cases), checkpoints old and new."""
from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest

from agridem.engine.contact import COLUMNS, P_MU_R, SETTABLE, pair_properties, rolling_core
from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError
from agridem.verify import rolling_cases as rc


def _failed(results):
    return [r for r in results if not r.passed]


def test_property_declared_and_inherited_as_minimum():
    assert COLUMNS["rolling_friction"] == P_MU_R
    assert "rolling_friction" in SETTABLE
    a = Material("a", 1e4, 1e4, 0.5, rolling_friction=0.3)
    b = Material("b", 1e4, 1e4, 0.5, rolling_friction=0.1)
    wall = Material("w", 0.0, 0.0, 0.5)
    for conv in ("harmonic", "pfc-series"):
        assert pair_properties(a, b, conv)["rolling_friction"] == 0.1
        assert pair_properties(a, wall, conv)["rolling_friction"] == 0.0
    assert pair_properties(a, b, "harmonic")["model"] == "linear"
    with pytest.raises(ConfigError):
        Material("bad", 1e4, 1e4, 0.5, rolling_friction=-0.1)


def test_pair_override_and_presets():
    from agridem.presets import load_paper_materials

    assert all(pm.material.rolling_friction == 0.0 for pm in load_paper_materials().values())
    sim = Simulation()
    sim.add_material(Material("a", 1e4, 1e4, 0.5))
    sim.add_material(Material("w", 0.0, 0.0, 0.5))
    sim.set_pair_properties("a", "w", rolling_friction=0.2)
    assert sim.contact_properties("a", "w")["rolling_friction"] == 0.2
    assert sim.contact_properties("a", "a")["rolling_friction"] == 0.0


def test_law_zero_without_rolling_friction_and_limit():
    # mu_r = 0: nothing, whatever the rotation.
    assert rolling_core(0.0, 1e4, 1e-3, True, 1.0, 2.0, 0.0, 0, 0, 1.0, 0, 0, 1.0, 0.0,
                        0.1, 0.2, 0.0, 5.0) == (0.0, 0.0, 0.0, 0.0)
    # A large bend rotation about x slips to the limit mu_r Rbar Fn and dissipates.
    mx, my, mz, e = rolling_core(0.1, 1e4, 1e-3, False, 0.0, 0.0, 0.0, 0, 0, 1.0, 0, 0, 1.0,
                                 0.0, 1.0, 0.0, 0.3, 5.0)
    assert mx < 0 and my == 0.0 and mz == 0.0  # the twist (about n = z) is removed
    assert math.isclose(math.hypot(mx, my, mz), 0.1 * 1e-3 * 5.0, rel_tol=1e-14)
    assert e > 0.0


def test_ball_rolling_on_a_plane_stops():
    r = rc._stop_run(0.8, 0.3, 0.1)
    s = 7 * 0.1 ** 2 / (10 * 0.3 * rc.G)
    assert abs(r["s"] / s - 1) <= 1e-3
    assert abs(r["e_roll"] / r["e_k0"] - 1) <= 1e-3
    assert r["e_slip"] <= 1e-6 * r["e_k0"]


def test_incline_and_elastic_cases():
    assert not _failed(rc.case_rolling_elastic())
    r = rc._incline_run(2.0, 0.1, duration=0.4)
    assert abs(r["a"] - rc._incline_acceleration(r["theta"], 0.1)) <= 1e-5 * rc.G


def test_rigid_rotation_case():
    assert not _failed(rc.case_rolling_rigid_rotation())


def test_threads_and_restart_bitwise():
    assert not _failed(rc.case_rolling_determinism())


def _write_as_format5(src, dst):
    """The checkpoint ``src`` (format 6) rewritten as a format-5 file: no rolling column,
    no rolling moments, no rolling slip energy."""
    with np.load(src, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    assert meta["format_version"] == 6
    meta["format_version"] = 5
    for m in meta["materials"]:
        m.pop("rolling_friction")
    for name in ("balls.e_roll", "pairs.mr", "wallc.mr"):
        del arrays[name]
    arrays["props"] = arrays["props"][:, :, :P_MU_R]
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)


def test_old_checkpoint_format_reads_and_continues_bitwise(tmp_path):
    from agridem.verify.common import R, lattice_packing

    sim = Simulation(gravity=(0.0, 0.0, -9.81), skin=0.02 * R)
    sim.add_material(Material("ball", 1e5, 1e5, 0.5, density=2500.0))
    lattice_packing(sim, (4, 4, 3), overlap=1e-3, speed=0.2, seed=4)
    sim.run(200)
    new = tmp_path / "new.npz"
    old = tmp_path / "old.npz"
    sim.save_checkpoint(new)
    _write_as_format5(new, old)
    assert zipfile.is_zipfile(old)
    a = Simulation.load_checkpoint(new)
    b = Simulation.load_checkpoint(old)
    assert b.contact_properties("ball", "ball")["rolling_friction"] == 0.0
    assert b.state.props.shape == a.state.props.shape
    a.run(200)
    b.run(200)
    for x, y in zip(a.balls, b.balls):
        assert np.array_equal(x, y)


def test_vtk_rolling_moments(tmp_path):
    import meshio

    from agridem.io.paraview import ParaViewOutput

    sim = rc._ball_on_plane(0.8, 0.1, velocity=(0.05, 0.0, 0.0), spin=(0.0, 0.05 / rc.RR, 0.0))
    sim.add_balls([[0.1, 0.0, rc.RR]], rc.RR, "ball")
    sim.run(50)
    points, segments, moment = sim.rolling_moments()
    assert segments.shape == (2, 2) and len(moment) == 2  # two wall contacts
    assert moment[0] > 0.0 and moment[1] == 0.0  # the rolling ball's; the other is at rest
    out = ParaViewOutput(sim, tmp_path, every=10, rolling_moments=True)
    out.write()
    files = sorted(tmp_path.glob("*rolling*.vtu"))
    assert files
    mesh = meshio.read(files[0])
    assert np.allclose(mesh.cell_data["rolling_moment"][0], moment)


def test_lab_configs_take_mu_roll_outside_the_specimen_key():
    from agridem.lab import lab_test
    from agridem.lab.ucs import UCSConfig

    cfg = lab_test("rst").quick_config(material="flax")
    rolled = cfg.with_params(mu_roll=0.2)
    # Unset, it is the material's (0 in the paper's data, the linear model).
    assert rolled.mu_roll == 0.2 and cfg.mu_roll is None and cfg.resolved().mu_roll == 0.0
    assert rolled.specimen_key() == cfg.specimen_key()
    assert rolled.to_dict()["mu_roll"] == 0.2
    with pytest.raises(ConfigError):
        cfg.with_params(mu_roll=-1.0)
    u = UCSConfig()
    assert u.with_params(mu_roll=0.1).specimen_key() == u.specimen_key()
    with pytest.raises(ConfigError):
        u.with_params(mu_roll=-0.1)


def test_cli_options_exist():
    import inspect

    from agridem.cli.bench import b1
    from agridem.cli.rst import rst
    from agridem.cli.ucs import ucs

    for fn in (rst, ucs, b1):
        assert "mu_roll" in inspect.signature(fn).parameters
