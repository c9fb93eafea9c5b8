"""Linear parallel-bond model: verification cases, installation, counts, output, restart."""
from __future__ import annotations

import math

import meshio
import numpy as np
import pytest

from agridem.engine.bonding import CrackLog
from agridem.engine.materials import Material
from agridem.engine.contact import BONDED, BROKEN_TENSION, UNBONDED
from agridem.engine.simulation import Simulation
from agridem.errors import ConfigError
from agridem.io.vtk import VTKWriter
from agridem.presets import get_material
from agridem.verify.bond_cases import BOND_CASES, _single_thread, bonded_pair, run_bond_cases, soil


@pytest.fixture(autouse=True)
def one_thread():
    """The models here have a handful of balls: one numba thread is much faster."""
    with _single_thread():
        yield


@pytest.mark.parametrize("case", list(BOND_CASES))
def test_verification_case(case):
    results = BOND_CASES[case]()
    assert results
    bad = [f"{r.name}: expected {r.expected:.6g}, measured {r.measured:.6g} "
           f"(tol {r.tolerance:g}) - {r.detail}" for r in results if not r.passed]
    assert not bad, "\n".join(bad)


def test_run_bond_cases_select_by_result_name():
    results = run_bond_cases("pbond_bending_failure_mcf05")
    assert [r.name for r in results] == ["pbond_bending_failure_mcf05"]
    assert results[0].as_dict()["passed"] is True


def test_sandy_loam_preset_is_table5():
    m = get_material("sandy-loam")
    assert (m.kn, m.ks, m.mu) == (5.4e3, 2.57e3, 0.7)
    assert (m.pb_kn, m.pb_ks, m.pb_ten, m.pb_coh, m.pb_rmul) == (1.25e10, 5.95e9, 2e4, 2e4, 0.5)


# ------------------------------------------------------------------------- installation
def _three_materials() -> Simulation:
    """Touching pairs A-A, A-B, B-B and A-residue along x, well apart from each other."""
    sim = Simulation(gravity=(0, 0, 0), dt=1e-6)
    sim.add_material(soil(name="a"))
    sim.add_material(soil(name="b", pb_ten=4e4))
    sim.add_material(Material("residue", 1e4, 1e4, 0.4, local_damping=0.0))
    r = 1e-3
    for y, (m1, m2) in enumerate([("a", "a"), ("a", "b"), ("b", "b"), ("a", "residue")]):
        sim.add_balls([[0, 10 * r * y, 0]], r, m1)
        sim.add_balls([[2 * r, 10 * r * y, 0]], r, m2)
    return sim


def _bonded_pairs(sim: Simulation) -> set[tuple[str, str]]:
    c, names = sim.pairs, sim.material_names
    mat = sim.balls.material
    return {(names[mat[c.pi[k]]], names[mat[c.pj[k]]]) for k in np.nonzero(c.bstate == BONDED)[0]}


def test_bond_within_material_only_by_default():
    sim = _three_materials()
    assert sim.bond() == 2
    assert _bonded_pairs(sim) == {("a", "a"), ("b", "b")}
    # Residue never bonds; a mixed soil pair only when asked for.
    assert sim.bond(within_material=False) == 1
    assert _bonded_pairs(sim) == {("a", "a"), ("a", "b"), ("b", "b")}
    assert sim.bond() == 0  # intact bonds are not re-installed
    # Mixed bond: strengths of the weaker material, stiffness of two like half-cements.
    p = sim.contact_properties("a", "b")
    assert p["bonded_model"] and not sim.contact_properties("a", "residue")["bonded_model"]


def test_bond_material_filter_and_errors():
    sim = _three_materials()
    assert sim.bond(["b"]) == 1
    assert _bonded_pairs(sim) == {("b", "b")}
    with pytest.raises(ConfigError, match="forms no bonds"):
        sim.bond(["residue"])
    with pytest.raises(ConfigError, match="not defined"):
        sim.bond(["clay"])
    with pytest.raises(ConfigError, match="finite"):
        sim.bond(gap=math.nan)


def test_bonding_gap_beyond_the_skin():
    r = 1e-3
    sim = Simulation(gravity=(0, 0, 0), dt=1e-6, skin=0.01 * r)
    sim.add_material(soil())
    sim.add_balls([[0, 0, 0], [2.1 * r, 0, 0]], r, "sandy-loam")  # gap 0.1 r, skin 0.01 r
    assert sim.bond() == 0
    assert sim.bond(gap=0.05 * r) == 0
    assert sim.bond(gap=0.2 * r) == 1
    assert sim.skin == 0.01 * r  # restored after the wider build
    # Stress-free in the configuration of installation: no force at rest.
    sim.run(10)
    assert sim.pairs.fbn[0] == 0.0 and np.all(sim.balls.force == 0.0)
    assert sim.bond_counts() == {"intact": 1, "broken_tension": 0, "broken_shear": 0}


def test_timestep_includes_bond_stiffness():
    """Per-axis bound of physics.md 4.3 for one bond along x (linear part not yet active)."""
    m = soil()
    sim = bonded_pair(m, dt=None, fixed=False)
    r = 2e-3
    rb = 0.5 * r
    area, inertia = math.pi * rb ** 2, 0.25 * math.pi * rb ** 4
    mass = float(sim.balls.mass[0])
    moment = 0.4 * mass * r ** 2
    kt = [m.pb_kn * area, m.pb_ks * area, m.pb_ks * area]
    kr = [m.pb_ks * 2 * inertia, m.pb_ks * area * r ** 2 + m.pb_kn * inertia,
          m.pb_ks * area * r ** 2 + m.pb_kn * inertia]
    expected = min(min(math.sqrt(mass / k) for k in kt), min(math.sqrt(moment / k) for k in kr))
    assert sim.critical_timestep() == pytest.approx(expected, rel=1e-12)
    # The rotational (bending) bound governs here, below the translational one.
    assert expected < math.sqrt(mass / kt[0])


# ------------------------------------------------------------------------- state and output
def test_broken_bond_counts_survive_pair_removal():
    sim = bonded_pair(soil())
    sim.balls.vel[1] = [1.0, 0, 0]  # fast pull: breaks, then leaves the candidate list
    log = CrackLog()
    sim.every(1, log)
    sim.run(1000)  # 1 mm apart, beyond the skin (0.4 mm)
    assert sim.bond_counts() == {"intact": 0, "broken_tension": 1, "broken_shear": 0}
    assert len(sim.pairs.pi) == 0  # the pair is gone, the count is in the ledger
    assert sim.ledger.broken_tension == 1
    assert len(log) == 1 and log.modes().tolist() == [BROKEN_TENSION]
    assert log.positions()[0, 0] == pytest.approx(2e-3, abs=1e-4)  # at the bond


def test_broken_bond_never_reforms():
    sim = bonded_pair(soil())
    sim.balls.vel[1] = [1e-2, 0, 0]
    sim.run(400)
    assert sim.pairs.bstate[0] == BROKEN_TENSION
    sim.balls.vel[1] = [-1e-2, 0, 0]  # back into contact
    sim.run(800)
    assert sim.pair_history()["fn"][0] > 0.0  # a linear contact again ...
    assert sim.pairs.bstate[0] == BROKEN_TENSION and sim.bond() == 0  # ... never rebonded
    assert sim.bond_counts()["intact"] == 0
    from agridem.engine.bonding import install_bonds

    assert install_bonds(sim, rebond_broken=True) == 1  # unless asked for explicitly


def test_checkpoint_restores_bonds_bitwise(tmp_path):
    def loaded_pair():
        sim = bonded_pair(soil(), fixed=False, dt=1e-6)
        sim.balls.vel[1] = [2e-3, 1e-3, 0]
        sim.balls.spin[1] = [2.0, 0, 3.0]
        return sim

    a = loaded_pair()
    a.run(300)
    path = tmp_path / "bond.npz"
    a.save_checkpoint(path)
    b = Simulation.load_checkpoint(path)
    assert b.bond_counts() == a.bond_counts() and b.uses_bonds
    a.run(500)
    b.run(500)
    for name in ("bstate", "fbn", "fbs", "mbt", "mbb", "e_bond_break"):
        np.testing.assert_array_equal(getattr(a.pairs, name), getattr(b.pairs, name))
    np.testing.assert_array_equal(a.balls.pos, b.balls.pos)
    assert a.pairs.fbn[0] != 0.0 and a.pairs.mbt[0] != 0.0 and np.linalg.norm(a.pairs.mbb) != 0.0


def test_bond_lines_to_paraview(tmp_path):
    sim = bonded_pair(soil())
    sim.balls.vel[1] = [1e-3, 0, 0]
    sim.run(100)
    pts, seg, fbn = sim.bond_lines()
    assert pts.shape == (2, 3) and seg.tolist() == [[0, 1]] and fbn[0] > 0
    path = VTKWriter(tmp_path).write_lines(sim.step, sim.time, "bonds", pts, seg,
                                          {"bond_normal_force": fbn})
    mesh = meshio.read(path)
    assert mesh.cells_dict["line"].tolist() == [[0, 1]]
    assert mesh.cell_data["bond_normal_force"][0][0] == pytest.approx(fbn[0])
    # The simulation's ParaView writer puts the same lines in its "bonds" series.
    from agridem.io.paraview import ParaViewOutput

    ParaViewOutput(sim, tmp_path / "pv").write()
    frames = sorted((tmp_path / "pv").glob("*_bonds_*.vtu"))
    assert len(frames) == 1
    assert meshio.read(frames[0]).cells_dict["line"].tolist() == [[0, 1]]
    sim.balls.vel[1] = [0.05, 0, 0]
    sim.run(100)
    assert sim.bond_lines()[1].shape == (0, 2)


def test_energy_ledger_books_bond_breakage():
    sim = bonded_pair(soil(), fixed=False, dt=1e-7)
    sim.balls.vel[0] = [-0.3, 0, 0]
    sim.balls.vel[1] = [0.3, 0, 0]  # enough kinetic energy to break the bond
    sim.run(1)
    sim.run(4000)
    e = sim.energy()
    assert sim.pairs.bstate.tolist() in ([BROKEN_TENSION], [])
    assert e["bond_break"] > 0.0
    assert abs(e["balance"]) < 1e-3 * e["reference"]


def test_unbonded_material_has_no_bond_state():
    sim = Simulation(gravity=(0, 0, 0), dt=1e-6)
    sim.add_material(Material("grain", 1e4, 1e4, 0.5))
    sim.add_balls([[0, 0, 0], [2e-3, 0, 0]], 1e-3, "grain")
    sim.run(1)
    assert not sim.uses_bonds and len(sim.pairs.bstate) == 0
    assert sim.bond_counts() == {"intact": 0, "broken_tension": 0, "broken_shear": 0}
    with pytest.raises(ConfigError, match="no material forms bonds"):
        sim.bond()
    assert UNBONDED == 0


def _bonded_b1(strength: float, break_every: int):
    """B1's settled 400-ball bed, bonded; every ``break_every``-th bond then broken."""
    from agridem.bench import build_b1

    sim = build_b1(400)
    sim.run(3000)
    sim.update_material("grain", pb_rmul=0.5, pb_kn=2.0e9, pb_ks=1.0e9, pb_ten=strength,
                        pb_coh=strength)
    assert sim.bond(["grain"]) > 0
    live = np.nonzero(sim.pairs.bstate == BONDED)[0]
    sim.pairs.bstate[live[::break_every]] = BROKEN_TENSION
    return sim


def test_a_model_whose_bonds_all_broke_runs_the_same_bits_without_them(monkeypatch):
    """With no bond intact the cycle leaves the bond fields out (it is cheaper): the
    same positions, to the bit, as the cycle that carries them."""
    lean = _bonded_b1(1e6, 1)
    assert lean._cycle_pairs(lean._active).bstate.shape[0] == 0  # the bond fields left out
    lean.run(500)
    monkeypatch.setattr(Simulation, "_cycle_pairs", lambda self, active: self.pairs)
    full = _bonded_b1(1e6, 1)
    full.run(500)
    assert full.pairs.bstate.shape[0] == len(full.pairs.pj)
    assert np.array_equal(lean.balls.pos, full.balls.pos)
    assert np.array_equal(lean.balls.spin, full.balls.spin)
    assert lean.bond_counts() == full.bond_counts()


def test_the_marks_of_the_bonded_balls_change_no_bit(monkeypatch):
    """Only the balls of intact bonds do the bond work (``Active.bonded``): the same
    positions, spins and bond forces, to the bit, as when every ball is marked."""

    def half_bonded():  # marked and unmarked balls side by side
        sim = _bonded_b1(2e4, 2)
        sim.gravity = np.array([0.0, 0.0, -30.0])  # load the rest until some break
        return sim

    marked = half_bonded()
    bonded = marked._cycle_pairs(marked._active) is marked.pairs
    assert bonded and 0 < int(marked._active.bonded.sum()) < marked.n_balls
    marked.run(800)
    original = Simulation._cycle_pairs

    def mark_all(self, active):
        pairs = original(self, active)
        active.bonded[:] = 1
        return pairs

    monkeypatch.setattr(Simulation, "_cycle_pairs", mark_all)
    every = half_bonded()
    every.run(800)
    for name in ("pos", "spin"):
        assert np.array_equal(getattr(marked.balls, name), getattr(every.balls, name))
    for name in ("fbn", "fbs", "mbt", "mbb"):
        assert np.array_equal(getattr(marked.pairs, name), getattr(every.pairs, name))
    assert marked.bond_counts() == every.bond_counts()
    assert np.abs(marked.pairs.mbb).max() > 0  # the bonds carried moments
