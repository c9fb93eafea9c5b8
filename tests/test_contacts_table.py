"""``Simulation.contacts()``: the contacts of the last step as a table."""
import numpy as np
import pytest

from agridem.engine.contact import BONDED
from agridem.engine.generate import Box, lattice_positions
from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation

R = 1e-3


def _packing(bonds: bool = False, rolling: float = 0.0) -> Simulation:
    sim = Simulation(gravity=(0.0, 0.0, -9.81), seed=1)
    extra = dict(pb_kn=2e10, pb_ks=2e10, pb_ten=1e9, pb_coh=1e9, pb_rmul=1.0) if bonds else {}
    sim.add_material(Material("g", kn=1e4, ks=1e4, mu=0.5, density=2000.0, local_damping=0.7,
                              rolling_friction=rolling, **extra))
    sim.add_material(Material("w", kn=0.0, ks=0.0, mu=0.3, rolling_friction=rolling))
    sim.add_plane("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "w")
    sim.add_plane("left", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), "w")
    rng = np.random.default_rng(4)
    pos = lattice_positions(Box((0.0, 0.0, 0.0), (6 * R, 6 * R, 8 * R)), R)
    pos += rng.uniform(-1e-5, 1e-5, pos.shape)
    sim.add_balls(pos, R, "g")
    if bonds:
        sim.run(1)
        sim.bond(gap=0.05 * R)
    sim.run(1500)
    return sim


@pytest.mark.parametrize("bonds", [False, True])
def test_contacts_match_pair_loads_and_newtons_third_law(bonds):
    sim = _packing(bonds)
    table = sim.contacts()
    pp = table[table.kind == "ball-ball"]
    pw = table[table.kind == "ball-wall"]
    npp, npw = sim.contact_counts()
    assert len(pw) == npw and len(pp) >= npp and len(pw) > 0 and len(pp) > 0
    # The ball-ball rows are the pairs that carry a load, with pair_loads()'s force.
    loads = sim.pair_loads()
    carrying = np.nonzero(np.abs(loads[:, 0:3]).sum(axis=1) > 0)[0]
    pi = sim.pairs.pi
    got = {(int(a), int(b)) for a, b in zip(pp.end1, pp.end2)}
    assert {(int(pi[k]), int(sim.pairs.pj[k])) for k in carrying} <= got
    force = pp[["fx", "fy", "fz"]].to_numpy()
    by_pair = {(int(pi[k]), int(sim.pairs.pj[k])): loads[k, 0:3] for k in range(len(pi))}
    np.testing.assert_array_equal(force, [by_pair[key] for key in zip(pp.end1, pp.end2)])
    # Normal and shear parts add up to the force; the normal is a unit vector.
    normal = pp[["nx", "ny", "nz"]].to_numpy()
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, rtol=1e-12)
    shear = pp[["fs_x", "fs_y", "fs_z"]].to_numpy()
    np.testing.assert_allclose(pp.fn.to_numpy()[:, None] * normal + shear, force,
                               atol=1e-12 * np.abs(force).max())
    assert np.all(pp.gap.to_numpy() <= 0.05 * R + 1e-12)
    # Newton's third law: end1 gets -F, end2 +F; a ball's contact forces plus its
    # weight are its unbalanced force.
    n = sim.n_balls
    total = np.zeros((n, 3))
    np.add.at(total, pp.end1.to_numpy(int), -force)
    np.add.at(total, pp.end2.to_numpy(int), force)
    wall_force = pw[["fx", "fy", "fz"]].to_numpy()
    np.add.at(total, pw.end1.to_numpy(int), -wall_force)
    total += sim.balls.mass[:, None] * sim.gravity
    scale = np.abs(force).max()
    np.testing.assert_allclose(total, sim.balls.force, atol=1e-9 * scale)
    # The walls' forces are the sums of their contacts' forces.
    for w in sim.wall_list:
        np.testing.assert_allclose(wall_force[pw.end2.to_numpy() == w.name].sum(axis=0),
                                   w.force, atol=1e-9 * scale)
    assert set(pw.end2) <= {"floor", "left"}
    # Contact points lie between the centres (ball-ball) and on the wall (ball-wall).
    floor = pw[pw.end2 == "floor"]
    np.testing.assert_allclose(floor.z.to_numpy(), 0.0, atol=0.05 * R)
    if bonds:
        bonded = np.nonzero(sim.pairs.bstate == BONDED)[0]
        assert pp.bonded.sum() == len(bonded) > 0
        rows = pp[pp.bonded]
        fbn = {(int(pi[k]), int(sim.pairs.pj[k])): sim.pairs.fbn[k] for k in bonded}
        np.testing.assert_array_equal(rows.bond_fn.to_numpy(),
                                      [fbn[key] for key in zip(rows.end1, rows.end2)])
    else:
        assert not pp.bonded.any() and (pp.bond_fn == 0).all()


def test_contacts_of_an_empty_model():
    sim = Simulation()
    sim.add_material(Material("g", kn=1e4, ks=1e4, mu=0.5))
    table = sim.contacts()
    assert len(table) == 0 and {"kind", "end1", "end2", "fn", "bonded"} <= set(table.columns)


def test_contacts_carry_the_rolling_moments():
    """With rolling resistance the table holds each contact's moment on end2: the state's,
    in the contact plane, within the limit mu_r Rbar |Fn| (physics.md 11); without it,
    zeros."""
    assert not _packing().contacts()[["roll_mx", "roll_my", "roll_mz"]].to_numpy().any()
    mu_r = 0.2
    sim = _packing(rolling=mu_r)
    table = sim.contacts()
    moment = table[["roll_mx", "roll_my", "roll_mz"]].to_numpy()
    size = np.linalg.norm(moment, axis=1)
    pp = (table.kind == "ball-ball").to_numpy()
    assert size[pp].max() > 0 and size[~pp].max() > 0
    history = sim.pair_history()
    slots = [int(k) for k in np.flatnonzero(history["cflag"])]
    assert np.abs(history["mr"][slots]).sum() == pytest.approx(np.abs(moment[pp]).sum())
    normal = table[["nx", "ny", "nz"]].to_numpy()
    assert np.abs(np.einsum("ij,ij->i", moment, normal)).max() <= 1e-9 * size.max()
    rbar = np.where(pp, R / 2, R)  # equal balls; a wall counts as flat
    limit = mu_r * rbar * np.abs(table.fn.to_numpy())
    assert np.all(size <= limit * (1 + 1e-9) + 1e-18)
