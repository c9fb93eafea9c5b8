"""Spatial renumbering of balls: the physics must not notice it."""
import numpy as np
import pytest

from agridem.engine.generate import Box, lattice_positions
from agridem.engine.materials import Material
from agridem.engine.ordering import morton_order
from agridem.engine.simulation import Simulation
from agridem.presets import get_material


def _shuffled_bed(bonded: bool) -> Simulation:
    """Balls numbered at random, colliding in a box on a mesh floor (bonded: a lattice
    of touching balls, all bonded, shaken)."""
    sim = Simulation(gravity=(0.0, 0.0, -9.81), seed=2)
    if bonded:
        mat = get_material("sandy-loam")
        name = mat.name
    else:
        mat = Material("g", kn=1e4, ks=1e4, mu=0.5, density=1000.0, local_damping=0.3)
        name = "g"
    sim.add_material(mat)
    sim.add_material(Material("wall", kn=2e4, ks=2e4, mu=0.3))
    sim.add_plane("x0", (0, 0, 0), (1, 0, 0), "wall")
    sim.add_plane("x1", (0.008, 0, 0), (-1, 0, 0), "wall")
    sim.add_plane("y0", (0, 0, 0), (0, 1, 0), "wall")
    sim.add_plane("y1", (0, 0.008, 0), (0, -1, 0), "wall")
    # A floor of two facets that meet along a diagonal (edge contacts and facet handover).
    v = np.array([[0, 0, 0], [0.008, 0, 0.0005], [0.008, 0.008, 0], [0, 0.008, 0.0005]], float)
    sim.add_mesh("floor", v, np.array([[0, 1, 2], [0, 2, 3]]), "wall")
    r = 0.5e-3
    pos = lattice_positions(Box((0, 0, 0.0006), (0.008, 0.008, 0.008)), r)
    rng = np.random.default_rng(5)
    shuffle = rng.permutation(len(pos))
    shake = 0.05 if bonded else 0.002
    # Slightly overlapping, so that the lattice contacts hold (touching is ill-defined).
    sim.add_balls(pos[shuffle], 1.0001 * r, name,
                  velocity=shake * rng.standard_normal((len(pos), 3)))
    if bonded:
        sim.run(1)
        assert sim.bond() > 100
        sim.run(300)
    else:
        sim.run(1500)
    npp, npw = sim.contact_counts()
    assert npp > 100 and npw > 10
    return sim


@pytest.mark.parametrize("bonded", [False, True])
def test_sorting_keeps_every_contact_state(bonded, tmp_path):
    a = _shuffled_bed(bonded)
    path = tmp_path / "bed.npz"
    a.save_checkpoint(path)
    b = Simulation.load_checkpoint(path)
    order = b.sort_balls()
    assert not np.array_equal(order, np.arange(len(order)))
    assert sorted(order) == list(range(len(order)))
    # Some pairs change which ball is end1: their stored state must be mirrored.
    assert np.all(b.pairs.pi < b.pairs.pj)
    assert a.contact_counts() == b.contact_counts()
    if bonded:
        assert a.bond_counts() == b.bond_counts()
    for s in (a, b):
        s.run(60)
    # Only the summation order changed: the two runs agree to round-off (which chaos
    # amplifies over longer runs).
    # Unbalanced forces are differences of contact forces: compare at their scale.
    scale = np.abs(a.pair_loads()[:, 0:3]).max()
    np.testing.assert_allclose(b.balls.force, a.balls.force[order], rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(b.balls.pos, a.balls.pos[order], rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.balls.torque, a.balls.torque[order], rtol=0,
                               atol=1e-9 * scale * a.balls.radius.max())
    assert b.wall("floor").force == pytest.approx(a.wall("floor").force, rel=1e-8, abs=1e-12)
    ea, eb = a.energy(), b.energy()
    for key in ("slip", "local_damping", "strain"):
        assert eb[key] == pytest.approx(ea[key], rel=1e-8, abs=1e-15), key


def test_morton_order_keeps_neighbours_close():
    g = np.stack(np.meshgrid(*[np.arange(16.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
    shuffled = g[np.random.default_rng(1).permutation(len(g))]
    o = morton_order(shuffled, 1.0)
    p = shuffled[o]
    # Consecutive balls are mostly lattice neighbours, and each 8-block is one 2x2x2 cube.
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    assert np.median(step) == 1.0
    blocks = p[: 8 * (len(p) // 8)].reshape(-1, 8, 3)
    assert np.all(np.ptp(blocks, axis=1) == 1.0)
    assert np.array_equal(morton_order(np.zeros((0, 3)), 1.0), np.zeros(0))
