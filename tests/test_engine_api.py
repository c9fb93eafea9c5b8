"""Engine API behaviour: generation, walls, triggers, failure diagnosis, checkpoints."""
import math

import numpy as np
import pytest

from agridem.engine.generate import Annulus, Box, add_random_balls, lattice_positions, random_positions
from agridem.engine.materials import Material
from agridem.engine.simulation import Periodic, Simulation
from agridem.errors import ConfigError, SimulationError


def _sim(**kw):
    sim = Simulation(**kw)
    sim.add_material(Material("g", kn=1e4, ks=1e4, mu=0.5, density=1000.0, local_damping=0.0))
    return sim


def test_random_insertion_is_seeded_and_non_overlapping():
    region = Annulus((0.0, 0.0), 0.035, 0.05, 0.0, 0.02)
    a, ra = random_positions(np.random.default_rng(3), region, 1e-3, count=500)
    b, _ = random_positions(np.random.default_rng(3), region, 1e-3, count=500)
    assert np.array_equal(a, b)
    d = np.linalg.norm(a[:, None] - a[None], axis=2) + np.eye(len(a))
    assert d.min() >= 2e-3
    rho = np.hypot(a[:, 0], a[:, 1])
    assert rho.min() >= 0.036 - 1e-12 and rho.max() <= 0.049 + 1e-12
    assert a[:, 2].min() >= 1e-3 and a[:, 2].max() <= 0.019


def test_packing_fraction_target_and_avoiding_existing_balls():
    sim = _sim()
    sim.add_balls([[0.005, 0.005, 0.005]], 2e-3, "g")
    box = Box((0, 0, 0), (0.01, 0.01, 0.01))
    ids = add_random_balls(sim, box, (0.4e-3, 0.6e-3), "g", packing_fraction=0.2)
    solid = (4 / 3 * math.pi * sim.balls.radius[ids] ** 3).sum() / box.volume()
    assert abs(solid - 0.2) < 0.03
    d = np.linalg.norm(sim.balls.pos[ids] - sim.balls.pos[0], axis=1)
    assert (d >= sim.balls.radius[ids] + 2e-3).all()


def test_overfull_region_is_a_clear_error():
    with pytest.raises(ConfigError, match="too full"):
        random_positions(np.random.default_rng(0), Box((0, 0, 0), (0.004, 0.004, 0.004)), 1e-3,
                         count=40, max_attempts=50)


def test_lattice_fits_region():
    p = lattice_positions(Box((0, 0, 0), (0.01, 0.01, 0.01)), 1e-3)
    assert len(p) == 5 ** 3


def test_periodic_trigger_and_callbacks():
    assert Periodic(10).next_after(0) == 10 and Periodic(10, 3).next_after(3) == 13
    sim = _sim(gravity=(0, 0, 0), dt=1e-6)
    sim.add_balls([[0, 0, 0]], 1e-3, "g")
    seen = []
    sim.every(7, lambda s: seen.append(s.step))
    sim.run(30)
    assert seen == [7, 14, 21, 28]


def test_cylinder_inner_and_outer_contacts_push_the_right_way():
    sim = _sim(gravity=(0, 0, 0), dt=1e-6)
    sim.add_material(Material("w", kn=1e4, ks=1e4, mu=0.0))
    sim.add_cylinder("outer", (0, 0, 0), (0, 0, 1), 0.05, -0.01, 0.01, "w", inner=True)
    sim.add_cylinder("core", (0, 0, 0), (0, 0, 1), 0.035, -0.01, 0.01, "w", inner=False)
    # One ball overlapping each surface by 0.1 mm.
    sim.add_balls([[0.0491, 0, 0], [0.0359, 0, 0]], 1e-3, "g")
    sim.run(1)
    f = sim.balls.force
    assert f[0, 0] < 0 and f[1, 0] > 0
    assert math.isclose(-f[0, 0], 1e4 * 1e-4, rel_tol=1e-9)
    assert math.isclose(sim.wall("outer").force[0], 1.0, rel_tol=1e-9)


def test_disk_rim_contact_is_an_edge_contact():
    sim = _sim(gravity=(0, 0, 0), dt=1e-6)
    sim.add_disk("d", (0, 0, 0), (0, 0, 1), 0.01, "g")
    # Ball beside the rim, centre in the disk's plane, 0.9 mm from the rim edge.
    sim.add_balls([[0.0109 * math.cos(0.3), 0.0109 * math.sin(0.3), 0.0]], 1e-3, "g")
    sim.run(1)
    f = sim.balls.force[0]
    assert f[2] == pytest.approx(0.0, abs=1e-12 * np.linalg.norm(f))
    assert np.linalg.norm(f) == pytest.approx(1e4 * 1e-4, rel=1e-6)
    assert f[0] * math.cos(0.3) + f[1] * math.sin(0.3) > 0  # pushed radially outward


def test_blow_up_is_diagnosed():
    sim = _sim(gravity=(0, 0, 0), dt=2e-4)  # far above the stable step for these balls
    sim.add_balls([[0, 0, 0], [1.9e-3, 0, 0]], 1e-3, "g")
    with pytest.raises(SimulationError, match="timestep"):
        sim.run(20000)


def test_escape_from_domain_is_diagnosed():
    sim = _sim(gravity=(0, 0, -9.81), dt=1e-5, domain=((-1, -1, -0.01), (1, 1, 1)))
    sim.add_balls([[0, 0, 0]], 1e-3, "g")
    with pytest.raises(SimulationError, match="left the domain"):
        sim.run(10000)


def test_update_material_between_stages():
    sim = _sim(gravity=(0, 0, 0), dt=1e-6)
    sim.add_balls([[0, 0, 0]], 1e-3, "g")
    sim.update_material("g", mu=0.1, local_damping=0.7)
    assert sim.contact_properties("g", "g")["mu"] == 0.1
    assert sim.balls.damping[0] == 0.7
    with pytest.raises(ConfigError, match="kn"):
        sim.update_material("g", kn=-1.0)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        Simulation.load_checkpoint(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.frombuffer(b'{"magic": "x"}', np.uint8))
    with pytest.raises(ConfigError, match="not an agridem checkpoint"):
        Simulation.load_checkpoint(bad)


def test_balls_added_between_runs_keep_the_contacts_history(tmp_path):
    """The contacts' history lives with the active list (arrays.Active): balls added
    between runs have no row in it yet, and the history must stay readable (monitors)
    and be saved (a restart then continues bitwise)."""
    from agridem.bench import build_b1

    sim = build_b1(500)
    sim.run(3000)  # a landed bed: contacts holding shear forces
    before = sim.pair_history()
    strain = sim.energy()["strain"]
    assert np.abs(before["fs"]).max() > 0 and strain > 0
    top = sim.balls.pos[:, 2].max() + 4 * sim.balls.radius.max()
    sim.add_balls([[*sim.balls.pos[:, :2].mean(axis=0), top]], float(sim.balls.radius[0]), "grain")
    after = sim.pair_history()
    for name, values in before.items():
        np.testing.assert_array_equal(after[name], values)
    assert sim.energy()["strain"] == strain
    sim.save_checkpoint(tmp_path / "added.npz")
    restored = Simulation.load_checkpoint(tmp_path / "added.npz")
    sim.run(300)
    restored.run(300)
    np.testing.assert_array_equal(restored.balls.pos, sim.balls.pos)
    np.testing.assert_array_equal(restored.pair_history()["fs"], sim.pair_history()["fs"])


def test_bad_configuration_names_the_field():
    with pytest.raises(ConfigError, match="dt = -1"):
        Simulation(dt=-1)
    with pytest.raises(ConfigError, match="convention"):
        Simulation(convention="series")
    sim = _sim()
    with pytest.raises(ConfigError, match="material = 'x'"):
        sim.add_balls([[0, 0, 0]], 1e-3, "x")


def test_two_rigid_wall_materials_are_allowed_but_not_for_balls():
    """Walls of two rigid materials (stiffness 0, e.g. frictionless sides and rough
    platens) need no law between them; balls of a rigid material are an error."""
    sim = Simulation()
    sim.add_material(Material(name="side", kn=0.0, ks=0.0, mu=0.0))
    sim.add_material(Material(name="platen", kn=0.0, ks=0.0, mu=1.0))
    sim.add_material(Material(name="grain", kn=1e4, ks=1e4, mu=0.5, density=1000.0))
    sim.add_balls([[0.0, 0.0, 0.0]], 1e-3, "grain")
    assert sim.contact_properties("grain", "platen")["mu"] == 0.5
    assert sim.contact_properties("grain", "side")["kn"] == 2e4
    with pytest.raises(ConfigError, match="rigid"):
        sim.add_balls([[0.0, 0.0, 0.01]], 1e-3, "side")


def test_rigid_material_check_survives_a_restart(tmp_path):
    sim = Simulation()
    sim.add_material(Material(name="side", kn=0.0, ks=0.0, mu=0.0))
    sim.add_material(Material(name="grain", kn=1e4, ks=1e4, mu=0.5, density=1000.0))
    sim.add_balls([[0.0, 0.0, 0.0]], 1e-3, "grain")
    sim.save_checkpoint(tmp_path / "c.npz")
    restored = Simulation.load_checkpoint(tmp_path / "c.npz")
    with pytest.raises(ConfigError, match="rigid"):
        restored.add_balls([[0.0, 0.0, 0.01]], 1e-3, "side")
