"""The blocked, vectorized pair pass: the same law as one contact at a time, and the same
bits wherever a contact falls in a block and however the work is cut between threads."""
import numpy as np
import pytest
from numba import njit

from agridem.bench import build_b1
from agridem.engine import kernels
from agridem.engine.kernels import block as blk
from agridem.engine.kernels.schedule import _cut
from agridem.engine.contact import F_ACTIVE, F_NORMAL, F_SLIP, law_flag, linear_law, pick


@njit(fastmath=kernels.FAST, error_model="numpy")
def _one_at_a_time(block_in, geometry, nb, dt):
    """linear_law, contact by contact, on the columns of a law block (compiled with the
    same floating-point flags), with the block's geometry ``geometry``."""
    out = np.empty((10, nb))
    for s in range(nb):
        flag = np.uint8((F_ACTIVE if block_in[blk._WAS_ACTIVE + s] != 0.0 else 0)
                        | (F_NORMAL if block_in[blk._HAS_NORMAL + s] != 0.0 else 0))
        lp = (block_in[blk._KN + s], block_in[blk._KS + s], block_in[blk._MU + s],
              block_in[blk._BETA_N + s], block_in[blk._BETA_S + s], block_in[blk._DP_MODE + s],
              block_in[blk._RGAP + s], block_in[blk._LIN_MODE + s])
        flag, sx, sy, sz, fn, e_slip, e_dash, fx, fy, fz = linear_law(
            lp, flag, block_in[blk._FSX + s], block_in[blk._FSY + s], block_in[blk._FSZ + s],
            block_in[blk._FN0 + s], block_in[blk._NOX + s], block_in[blk._NOY + s],
            block_in[blk._NOZ + s], geometry[blk._OGAP + s], geometry[blk._ONX + s],
            geometry[blk._ONY + s], geometry[blk._ONZ + s], geometry[blk._ODDX + s],
            geometry[blk._ODDY + s], geometry[blk._ODDZ + s], geometry[blk._OTWIST + s],
            block_in[blk._IMS + s], dt, block_in[blk._BONDED + s] != 0.0)
        out[0, s] = 1.0 if (flag & F_SLIP) else 0.0
        out[1, s] = sx
        out[2, s] = sy
        out[3, s] = sz
        out[4, s] = fn
        out[5, s] = e_slip
        out[6, s] = e_dash
        out[7, s] = fx
        out[8, s] = fy
        out[9, s] = fz
    return out


def _geometry(block_in, nb, dt):
    """Normal, gap, arms, displacement increment and twist of a block, in numpy."""
    col = lambda q: block_in[q:q + nb]  # noqa: E731
    d = np.stack([col(blk._DX), col(blk._DY), col(blk._DZ)], axis=1)
    dist = np.linalg.norm(d, axis=1)
    n = d / dist[:, None]
    gap = dist - col(blk._R1) - col(blk._R2)
    ai = col(blk._R1) + 0.5 * gap
    aj = col(blk._R2) + 0.5 * gap
    v1 = np.stack([col(blk._V1X), col(blk._V1Y), col(blk._V1Z)], axis=1)
    w1 = np.stack([col(blk._W1X), col(blk._W1Y), col(blk._W1Z)], axis=1)
    v2 = np.stack([col(blk._V2X), col(blk._V2Y), col(blk._V2Z)], axis=1)
    w2 = np.stack([col(blk._W2X), col(blk._W2Y), col(blk._W2Z)], axis=1)
    u1 = v1 + ai[:, None] * np.cross(w1, n)
    u2 = v2 - aj[:, None] * np.cross(w2, n)
    twist = 0.5 * np.einsum("ij,ij->i", w1 + w2, n) * dt
    return n, gap, ai, aj, (u2 - u1) * dt, twist


def _random_block(rng, nb):
    """Contacts of every kind: new and old, sticking and sliding, every dashpot mode,
    with and without dashpots, both normal-force modes, bonded or not."""
    block_in = np.zeros(blk._LAW_IN)
    col = lambda q: slice(q, q + nb)  # noqa: E731
    block_in[col(blk._KN)] = rng.uniform(1e3, 1e5, nb)
    block_in[col(blk._KS)] = rng.choice([0.0, 5e3, 2e4], nb)
    block_in[col(blk._MU)] = rng.choice([0.0, 0.3, 1.0], nb)
    block_in[col(blk._BETA_N)] = rng.choice([0.0, 0.2], nb)
    block_in[col(blk._BETA_S)] = rng.choice([0.0, 0.1], nb)
    block_in[col(blk._DP_MODE)] = rng.integers(0, 4, nb)
    block_in[col(blk._RGAP)] = rng.choice([0.0, 1e-5], nb)
    block_in[col(blk._LIN_MODE)] = rng.integers(0, 2, nb)
    block_in[col(blk._WAS_ACTIVE)] = rng.integers(0, 2, nb)
    block_in[col(blk._HAS_NORMAL)] = rng.integers(0, 2, nb)
    block_in[col(blk._BONDED)] = rng.integers(0, 2, nb)
    for q in (blk._FSX, blk._FSY, blk._FSZ):
        block_in[col(q)] = rng.normal(0.0, 0.02, nb)
    block_in[col(blk._FN0)] = rng.uniform(0.0, 5.0, nb)
    no = rng.normal(size=(nb, 3))
    no /= np.linalg.norm(no, axis=1)[:, None]
    block_in[col(blk._NOX)], block_in[col(blk._NOY)], block_in[col(blk._NOZ)] = no.T
    d = rng.normal(size=(nb, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    # Centre distances from 1.5 um overlap to 1 um gap (some beyond the reference gap).
    d *= (2e-3 + rng.uniform(-1.5e-6, 1e-6, nb))[:, None]
    block_in[col(blk._DX)], block_in[col(blk._DY)], block_in[col(blk._DZ)] = d.T
    block_in[col(blk._R1)] = 1e-3
    block_in[col(blk._R2)] = 1e-3
    for q in (blk._V1X, blk._V1Y, blk._V1Z, blk._V2X, blk._V2Y, blk._V2Z):
        block_in[col(q)] = rng.normal(0.0, 0.05, nb)
    for q in (blk._W1X, blk._W1Y, blk._W1Z, blk._W2X, blk._W2Y, blk._W2Z):
        block_in[col(q)] = rng.normal(0.0, 20.0, nb)
    block_in[col(blk._IMS)] = rng.uniform(100.0, 1e4, nb)
    return block_in


@pytest.mark.parametrize("nb", [kernels.PAIR_BLOCK, 7])
def test_the_law_on_the_walls_geometry_is_the_law_contact_by_contact(nb):
    # The walls fill the law's geometry columns themselves (any normal, any gap); the
    # pair pass computes them from the two balls.
    rng = np.random.default_rng(13)
    slides = []
    for _ in range(20):
        block_in = _random_block(rng, nb)
        block_in[blk._BONDED:blk._BONDED + nb] = 0.0  # a wall contact is never bonded
        block_out = np.full(blk._LAW_OUT, np.nan)
        n = rng.normal(size=(nb, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        for q, v in zip((blk._ONX, blk._ONY, blk._ONZ), n.T):
            block_out[q:q + nb] = v
        block_out[blk._OGAP:blk._OGAP + nb] = rng.uniform(-1.5e-6, 1e-6, nb)
        for q in (blk._ODDX, blk._ODDY, blk._ODDZ):
            block_out[q:q + nb] = rng.normal(0.0, 1e-7, nb)
        block_out[blk._OTWIST:blk._OTWIST + nb] = rng.normal(0.0, 4e-5, nb)
        geometry = block_out.copy()
        blk.block_law(block_in, block_out, nb, 2e-6)
        ref = _one_at_a_time(block_in, geometry, nb, 2e-6)
        touching = geometry[blk._OGAP:blk._OGAP + nb] <= block_in[blk._RGAP:blk._RGAP + nb]
        for q, row in enumerate((blk._SLIP, blk._OFSX, blk._OFSY, blk._OFSZ, blk._OFN,
                                 blk._ESLIP, blk._EDASH, blk._OTX, blk._OTY, blk._OTZ)):
            np.testing.assert_allclose(block_out[row:row + nb][touching], ref[q][touching],
                                       rtol=1e-12, atol=1e-18)
        slides.extend(ref[0][touching])
    assert 0.1 < np.mean(slides) < 0.9


@pytest.mark.parametrize("nb", [kernels.PAIR_BLOCK, 7])  # a full block and a vector remainder
def test_the_vectorized_law_is_the_law_contact_by_contact(nb):
    rng = np.random.default_rng(11)
    slides = []
    touch_all = []
    for _ in range(20):
        block_in = _random_block(rng, nb)
        block_out = np.empty(blk._LAW_OUT)
        blk.law_sweep(block_in, block_out, nb, 2e-6)
        ref = _one_at_a_time(block_in, block_out, nb, 2e-6)
        n, gap, ai, aj, dd, twist = _geometry(block_in, nb, 2e-6)
        got = lambda q: block_out[q:q + nb]  # noqa: E731
        close = dict(rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(np.stack([got(blk._ONX), got(blk._ONY), got(blk._ONZ)], 1), n,
                                   **close)
        np.testing.assert_allclose(got(blk._OGAP), gap, rtol=1e-9, atol=1e-18)  # a difference
        np.testing.assert_allclose(got(blk._OAI), ai, **close)
        np.testing.assert_allclose(got(blk._OAJ), aj, **close)
        np.testing.assert_allclose(np.stack([got(blk._ODDX), got(blk._ODDY), got(blk._ODDZ)], 1),
                                   dd, rtol=1e-9, atol=1e-20)
        np.testing.assert_allclose(got(blk._OTWIST), twist, rtol=1e-9, atol=1e-20)
        touching = block_out[blk._OGAP:blk._OGAP + nb] <= block_in[blk._RGAP:blk._RGAP + nb]
        touch_all.extend(touching)
        names = (blk._SLIP, blk._OFSX, blk._OFSY, blk._OFSZ, blk._OFN, blk._ESLIP, blk._EDASH,
                 blk._OTX, blk._OTY, blk._OTZ)
        for q, row in enumerate(names):
            # One contact at a time may contract a multiply-add differently: last bits.
            np.testing.assert_allclose(block_out[row:row + nb][touching], ref[q][touching],
                                       rtol=1e-12, atol=1e-18)
        slides.extend(ref[0][touching])
    assert 0.1 < np.mean(slides) < 0.9  # contacts that slide and contacts that stick
    assert 0.1 < np.mean(touch_all) < 0.95  # and candidates beyond the reference gap


def test_a_contact_gets_the_same_bits_anywhere_in_a_block():
    """Vector lanes and the scalar remainder agree, so the bits cannot depend on where a
    block starts (which depends on how the rows are cut between threads)."""
    rng = np.random.default_rng(12)
    nb = kernels.PAIR_BLOCK
    block_in = _random_block(rng, nb)
    full = np.empty(blk._LAW_OUT)
    blk.law_sweep(block_in, full, nb, 2e-6)
    for shift in (1, 2, 3, 5):
        rolled = np.concatenate([np.roll(block_in[q:q + nb], shift)
                                 for q in range(0, blk._LAW_IN, nb)])
        out = np.empty(blk._LAW_OUT)
        blk.law_sweep(rolled, out, nb, 2e-6)
        for row in range(0, blk._LAW_OUT, nb):
            np.testing.assert_array_equal(np.roll(full[row:row + nb], shift), out[row:row + nb])
    short = np.empty(blk._LAW_OUT)
    blk.law_sweep(block_in, short, 3, 2e-6)  # remainder only
    for row in range(0, blk._LAW_OUT, nb):
        np.testing.assert_array_equal(full[row:row + 3], short[row:row + 3])


def test_pick_is_exact():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=100) * 10.0 ** rng.integers(-300, 300, 100), rng.normal(size=100)
    for x, y in zip(a, b):
        assert pick(True, x, y) == x and pick(False, x, y) == y


def test_law_flag_sets_active_and_slip():
    assert law_flag(np.uint8(F_NORMAL | F_SLIP), False) == F_NORMAL | F_ACTIVE
    assert law_flag(np.uint8(0), True) == F_ACTIVE | F_SLIP


@pytest.mark.parametrize("work", [[1.0] * 40, [3.0] * 20 + [2.0] * 20, [5.0, 0, 0, 1.0],
                                  [0.0, 0.0], [1.0]])
@pytest.mark.parametrize("nparts", [1, 2, 3])
def test_runs_of_chunks_cover_everything_once_and_share_the_work(work, nparts):
    work = np.array(work)
    parts = np.empty(nparts + 1, np.int64)
    _cut(work, parts)
    assert parts[0] == 0 and parts[-1] == len(work) and (np.diff(parts) >= 0).all()
    share = work.sum() / nparts
    for p in range(nparts):
        assert abs(work[parts[p]:parts[p + 1]].sum() - share) <= work.max() + 1e-12


def test_the_cut_between_threads_and_the_fused_sweep_change_no_bit():
    # The two passes (pair_forces, then advance_balls) are the reference order; the
    # cycle's sweep (cycle_balls) advances each chunk right after its rows, and the
    # balls that another run of chunks still reads (mark_late) after all of them.
    sim = build_b1(2500)
    sim.run(3000)  # the bed has landed: contacts of every kind
    balls, pairs, wall_contacts, walls = sim.balls, sim.pairs, sim.wall_contacts, sim.walls
    act = sim._active  # the slots hold the contact history
    kernels.filter_active(balls, pairs, act, sim.props, float(sim._active_skin_range()[0]))
    nchunks = (sim.n_balls + kernels.CHUNK - 1) // kernels.CHUNK
    saved = ([a.copy() for a in balls], [a.copy() for a in pairs],
             [a.copy() for a in wall_contacts], [a.copy() for a in act])
    one = kernels.one_ball_material(balls.material)
    results = []
    late_counts = []
    for parts in ([0, nchunks], [0, 1, nchunks], [0, nchunks - 1, nchunks], [0, 3, 5, nchunks]):
        for fused in (False, True):
            for tup, keep in zip((balls, pairs, wall_contacts, act), saved):
                for a, s in zip(tup, keep):
                    a[...] = s
            parts = np.array(parts, np.int64)
            chunk_max = kernels.chunk_buffer(sim.n_balls)
            wall_sums = kernels.wall_sums_buffer(nchunks, len(walls.material))
            if fused:
                late = np.empty(sim.n_balls, np.uint8)
                late_chunks = np.empty(nchunks, np.uint8)
                kernels.mark_late(pairs, act, parts, late, late_chunks)
                late_counts.append(int(late.sum()))
                flat = kernels.flat_views(balls, act, wall_contacts)
                kernels.cycle_balls(balls, pairs, act, flat, wall_contacts, walls, sim.props,
                                    sim.gravity, sim.dt, chunk_max, parts, one, late, late_chunks,
                                    True, wall_sums, None)
            else:
                flat = kernels.flat_views(balls, act, wall_contacts)
                kernels.pair_forces(balls, pairs, act, flat, sim.props, sim.gravity, sim.dt, parts,
                                    one, None)
                kernels.advance_balls(balls, pairs, act, flat, wall_contacts, walls, sim.props,
                                      sim.dt, chunk_max, parts, wall_sums, None)
            results.append([a.copy() for a in (balls.pos, balls.vel, balls.spin, balls.accel,
                                               balls.e_slip, balls.e_damp, act.fs, act.load,
                                               wall_contacts.force, chunk_max, wall_sums)])
    # One run of chunks has no late ball; the cuts through the landed bed have some.
    assert late_counts[0] == 0 and late_counts[1] > 0 and late_counts[3] > 0
    assert np.abs(results[0][1]).max() > 0
    for other in results[1:]:
        for x, y in zip(results[0], other):
            np.testing.assert_array_equal(x, y)
    # The walls' loads from the chunks' sums are those of all their active contacts.
    kernels.sum_wall_loads(walls, wall_sums)
    on = (wall_contacts.keep != 0) & ((wall_contacts.cflag & F_ACTIVE) != 0)
    wall_of = walls.pwall[wall_contacts.piece]
    for w in range(len(walls.material)):
        mine = on & (wall_of == w)
        assert walls.n_contacts[w] == mine.sum() > 0
        np.testing.assert_allclose(walls.force[w], wall_contacts.force[mine].sum(axis=0), rtol=0,
                                   atol=1e-12 * np.abs(wall_contacts.force[mine]).sum())
        moments = np.cross(wall_contacts.point[mine] - walls.center[w], wall_contacts.force[mine])
        np.testing.assert_allclose(walls.torque[w], moments.sum(axis=0), rtol=0,
                                   atol=1e-12 * np.abs(moments).sum())


def test_a_late_ball_is_end2_of_a_row_in_another_run_of_chunks():
    sim = build_b1(2500)
    sim.run(3000)
    pairs, act = sim.pairs, sim._active
    kernels.filter_active(sim.balls, pairs, act, sim.props, float(sim._active_skin_range()[0]))
    n = sim.n_balls
    parts = np.array([0, 4, (n + kernels.CHUNK - 1) // kernels.CHUNK], np.int64)
    late = np.empty(n, np.uint8)
    late_chunks = np.empty(parts[-1], np.uint8)
    kernels.mark_late(pairs, act, parts, late, late_chunks)
    owner = np.where(np.arange(n) // kernels.CHUNK < 4, 0, 1)
    rows = np.repeat(np.arange(n), np.diff(act.ptr[:n + 1]))
    ends = pairs.pj[act.k[:act.ptr[n]]]
    expected = np.zeros(n, np.uint8)
    expected[ends[owner[rows] != owner[ends]]] = 1
    np.testing.assert_array_equal(late, expected)
    per_chunk = np.add.reduceat(expected, np.arange(0, n, kernels.CHUNK))
    np.testing.assert_array_equal(late_chunks, per_chunk > 0)


@pytest.mark.parametrize("local_damping", [False, True])  # with dashpots (B1), without (B1L)
def test_the_one_material_shortcut_changes_no_bit(local_damping):
    # One ball material: the pair pass writes the properties (and, without dashpots,
    # the masses) into its blocks once; the general path reads them per contact.
    sim = build_b1(2500, local_damping=local_damping)
    sim.run(2000)
    balls, pairs = sim.balls, sim.pairs
    one = kernels.one_ball_material(balls.material)
    assert one == balls.material[0]
    act = sim._active  # the slots hold the contact history
    kernels.filter_active(balls, pairs, act, sim.props, float(sim._active_skin_range()[0]))
    nchunks = (sim.n_balls + kernels.CHUNK - 1) // kernels.CHUNK
    parts = np.array([0, nchunks], np.int64)
    saved = [a.copy() for a in balls], [a.copy() for a in pairs], [a.copy() for a in act]
    results = []
    for material in (one, -1):
        for tup, keep in zip((balls, pairs, act), saved):
            for a, s in zip(tup, keep):
                a[...] = s
        kernels.pair_forces(balls, pairs, act, kernels.flat_views(balls, act, sim.wall_contacts),
                            sim.props, sim.gravity, sim.dt, parts, material, None)
        results.append([a.copy() for a in (balls.force, balls.torque, balls.e_slip, balls.e_dash,
                                           act.fs, act.fn, act.cflag, act.load)])
    assert np.abs(results[0][0]).max() > 0
    for x, y in zip(*results):
        np.testing.assert_array_equal(x, y)
    material = balls.material.copy()
    material[-1] += 1
    assert kernels.one_ball_material(material) == -1
    assert kernels.one_ball_material(material[:0]) == -1


def test_every_contact_of_a_mixed_bonded_specimen_gets_its_own_pairs_properties():
    # A bonded material and a linear one, mixed at random in an overlapping lattice:
    # rows of both kinds run on across the blocks' ends, behind bonded contacts. Every
    # unbonded contact's normal force must be its own pair's kn x overlap (a row that
    # went on in the next block once took the materials of the block's last bond).
    from agridem.engine.materials import Material
    from agridem.engine.simulation import Simulation

    r, n = 1e-3, 9
    sim = Simulation(gravity=(0, 0, 0), dt=1e-7, threads=1)
    sim.add_material(Material("bonded", 5e3, 2e3, 0.5, pb_kn=1e10, pb_ks=5e9, pb_ten=1e9,
                              pb_coh=1e9, pb_rmul=0.5))
    sim.add_material(Material("loose", 3e4, 3e4, 0.5))
    sim.set_pair_properties("bonded", "loose", kn=70.0, ks=40.0)
    g = np.arange(n) * 1.96 * r
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    kind = np.random.default_rng(3).random(len(pos)) < 0.5
    sim.add_balls(pos[kind], r, "bonded")
    sim.add_balls(pos[~kind], r, "loose")
    sim.sort_balls()  # the two materials interleaved along the rows
    assert sim.bond(["bonded"], within_material=True) > 0
    sim.run(1)
    c = sim.contacts()
    c = c[(c.kind == "ball-ball") & ~c.bonded.astype(bool)]
    mat = sim.balls.material
    m1, m2 = mat[c.end1.astype(int).to_numpy()], mat[c.end2.astype(int).to_numpy()]
    kn = {(0, 0): 5e3, (1, 1): 3e4, (0, 1): 70.0, (1, 0): 70.0}
    expected = np.array([kn[a, b] for a, b in zip(m1, m2)]) * -c.gap.to_numpy()
    assert (m1 == m2).sum() > 100 and (m1 != m2).sum() > 100
    np.testing.assert_allclose(c.fn.to_numpy(), expected, rtol=1e-6)
