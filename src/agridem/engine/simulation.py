"""The :class:`Simulation`: the driver of one DEM model and its operations.

A notebook user builds a model step by step::

    sim = Simulation(gravity=(0, 0, -9.81))
    sim.add_material(Material("grain", kn=1e4, ks=1e4, mu=0.5, density=1000.0))
    sim.add_plane("floor", point=(0, 0, 0), normal=(0, 0, 1), material="grain")
    sim.add_balls(positions, radius=1e-3, material="grain")
    sim.run_until(lambda s: s.mean_unbalanced_ratio() < 1e-3, check_every=200)

The model itself is ``sim.state`` (:class:`~agridem.engine.state.State`: balls,
pairs, wall contacts, walls, materials and their property table, clock, ledger,
random generator), which a checkpoint stores; ``sim.balls``, ``sim.walls``, ``sim.step``
... read and write it. Each simulation owns its state (no global state); several can
live side by side in one process. The measurements (contacts, ratios, energies) are
:class:`~agridem.engine.observables.Observables`.
"""
from __future__ import annotations

import math
import time
from typing import Callable

import numba
import numpy as np

from agridem.engine import arrays as A
from agridem.engine import rebuild as R
from agridem.engine.checkpoint import read_state, write_state
from agridem.engine.contact import BONDED, F_ACTIVE, MODEL_PBOND, P_MODEL, row_properties
from agridem.engine.contact import rolling_on, with_rolling_state
from agridem.engine.contact.table import build_table, check_ball_pairs, check_override
from agridem.engine.contact.table import lawless_pairs
from agridem.engine.health import HEALTH_INTERVAL, check_health, fail_nonfinite
from agridem.engine.kernels import chunk_buffer, rolling_views, run_cycles
from agridem.engine.materials import CONVENTIONS, Material
from agridem.engine.observables import Observables
from agridem.engine.operations import Callback, Operation, OperationHost, Periodic
from agridem.engine.servo import Servo
from agridem.engine.state import Ledger, State
from agridem.engine.walls import Wall, WallHost
from agridem.errors import ConfigError, SimulationError


def _state_field(name: str, doc: str = "") -> property:
    """A property that reads and writes ``self.state.<name>``."""
    return property(lambda self: getattr(self.state, name),
                    lambda self, value: setattr(self.state, name, value),
                    doc=doc or f"``state.{name}``")


class Simulation(WallHost, OperationHost, Observables):
    """A DEM model: balls, walls, materials, and the cycle that advances them.

    Parameters
    ----------
    gravity : acceleration vector, m/s^2.
    dt : fixed timestep (s); ``None`` for the automatic critical timestep
        (physics.md 4.3) times ``safety_factor``, refreshed every ``dt_interval`` steps.
    safety_factor : fraction of the critical timestep used by the automatic rule
        (default 0.8, PFC's). The automatic step is about t_c/4 to t_c/6 of one
        contact's duration t_c = pi sqrt(m / k): right for packings and quasi-static
        tests, where many contacts share the error, but a single impact's rebound
        velocity or contact time is then 1-4 % off. For impacts, collisions and wave
        tests pass ``dt`` (e.g. t_c / 50) or a smaller ``safety_factor`` (0.1-0.2).
    skin : Verlet skin (m); default 0.2 x the mean ball radius at the first build.
    active_skin : skin of the second, per-step level of the Verlet list (m).
        Each cycle loop, and again whenever some ball has moved ``0.45 active_skin``,
        the candidates more than ``active_skin`` out of reach (and not in contact,
        not bonded) are left out of the pair pass; it would only have tested their
        distance. Results do not depend on it (bitwise); the speed does, and the
        memory: only listed pairs hold a load record. Default ``None``: it starts at
        ``0.1 skin`` and follows the motion within ``0.02-0.1 skin``, smaller when
        the list lasts 32 steps, larger again when it lasts fewer than 8 (a settled
        bed then lists fewer pairs). A value fixes it; ``inf`` (or anything
        >= ``skin``) keeps every candidate.
    convention : stiffness inheritance, ``"harmonic"`` (the paper's Table 7) or
        ``"pfc-series"`` (PFC per-ball surface properties). A wall material with
        ``kn = ks = 0`` is rigid (PFC's rule): a contact with it is the ball's spring
        alone, ``2 k`` under ``"harmonic"`` and ``k`` under ``"pfc-series"`` for a
        ball of stiffness ``k`` (twice the ball-ball contact of like balls either
        way). Two rigid materials have no contact law (an error if balls carry both).
    density_scale : global inertial mass factor (quasi-static work only, 4.4).
    threads : numba threads (``None`` keeps numba's default).
    seed : seed of the simulation's random generator (particle generation).
    domain : ``(lower corner, upper corner)``: a ball outside stops the run.

    Local damping is a material property (``Material.local_damping``, default 0.7
    for quasi-static work; pass 0 for impacts and dynamics).
    """

    gravity = _state_field("gravity")
    fixed_dt = _state_field("fixed_dt")
    safety_factor = _state_field("safety_factor")
    dt_interval = _state_field("dt_interval")
    convention = _state_field("convention")
    density_scale = _state_field("density_scale")
    seed = _state_field("seed")
    domain = _state_field("domain")
    skin = _state_field("skin")
    active_skin = _state_field("active_skin")
    materials = _state_field("materials")
    material_names = _state_field("material_names")
    pair_overrides = _state_field("pair_overrides")
    props = _state_field("props", "The (n, n, NPROP) material-pair property table.")
    balls = _state_field("balls")
    pairs = _state_field("pairs")
    wall_contacts = _state_field("wall_contacts")
    walls = _state_field("walls")
    wall_specs = _state_field("wall_specs")
    step = _state_field("step")
    time = _state_field("time")
    dt = _state_field("dt")
    ledger = _state_field("ledger")
    rng = _state_field("rng")
    uses_bonds = _state_field("uses_bonds")
    n_builds = _state_field("n_builds")
    _active = _state_field("active")
    _needs_build = _state_field("needs_build")
    _wall_disp = _state_field("wall_disp")
    _askin = _state_field("active_skin_now")

    def __init__(self, gravity=(0.0, 0.0, -9.81), dt: float | None = None, *,
                 skin: float | None = None, active_skin: float | None = None,
                 safety_factor: float = 0.8,
                 dt_interval: int = 100, convention: str = "harmonic",
                 density_scale: float = 1.0, threads: int | None = None, seed: int = 0,
                 domain: tuple | None = None):
        if convention not in CONVENTIONS:
            raise ConfigError(f"convention = {convention!r} is not one of {CONVENTIONS}")
        if dt is not None and not dt > 0:
            raise ConfigError(f"dt = {dt} must be > 0 s (or None for automatic)")
        if not 0 < safety_factor <= 1:
            raise ConfigError(f"safety_factor = {safety_factor} must be in (0, 1]")
        if skin is not None and not skin > 0:
            raise ConfigError(f"skin = {skin} must be > 0 m")
        if active_skin is not None and not active_skin > 0:
            raise ConfigError(f"active_skin = {active_skin} must be > 0 m (inf keeps every "
                              "candidate)")
        if not density_scale >= 1:
            raise ConfigError(f"density_scale = {density_scale} must be >= 1")
        state = State(gravity=np.asarray(gravity, float).reshape(3), fixed_dt=dt,
                      dt=dt if dt is not None else 0.0, safety_factor=safety_factor,
                      dt_interval=int(dt_interval), convention=convention,
                      density_scale=float(density_scale), skin=skin, active_skin=active_skin,
                      seed=int(seed), rng=np.random.default_rng(seed), domain=domain)
        if threads is not None:
            self.set_threads(threads)
        self._drive(state)

    def _drive(self, state: State) -> None:
        """Take ``state`` as this simulation's model (no operations attached)."""
        self.state = state
        self.wall_list: list[Wall] = [Wall(self, k, s.name) for k, s in enumerate(state.wall_specs)]
        self.servos: dict[str, Servo] = {}
        self.operations: list[Operation] = []
        self._chunk = chunk_buffer(state.n_balls)
        self.wall_time = 0.0

    @classmethod
    def from_state(cls, state: State) -> "Simulation":
        """A simulation that drives ``state`` (e.g. one read from a checkpoint)."""
        sim = cls.__new__(cls)
        sim._drive(state)
        return sim

    # ------------------------------------------------------------------ materials
    def add_material(self, material: Material) -> int:
        """Register a material (balls and walls both take one); returns its index."""
        if material.name in self.material_names:
            raise ConfigError(f"material {material.name!r} is already defined")
        self.materials.append(material)
        self.material_names.append(material.name)
        if material.pb_rmul > 0:
            self._enable_bonds()
        self._rebuild_props()
        return len(self.materials) - 1

    def material_index(self, name: str) -> int:
        try:
            return self.material_names.index(name)
        except ValueError:
            raise ConfigError(f"material = {name!r} is not defined; defined: "
                              f"{self.material_names}") from None

    def update_material(self, name: str, **changes) -> None:
        """Change a material's microparameters between stages (e.g. after packing).

        Contact properties are re-inherited at once and ball damping refreshed;
        stored contact forces are kept.
        """
        i = self.material_index(name)
        self.materials[i] = self.materials[i].replace(**changes)
        if self.materials[i].pb_rmul > 0:
            self._enable_bonds()
        self._rebuild_props()
        sel = self.balls.material == i
        self.balls.damping[sel] = self.materials[i].local_damping
        if "density" in changes:
            self._set_masses(np.nonzero(sel)[0])

    def set_pair_properties(self, a: str, b: str, **props) -> None:
        """Override inherited contact properties of one material pair.

        Keys: the settable properties of the contact models
        (:data:`agridem.engine.contact.SETTABLE`: ``kn, ks, mu, normal_damping_ratio,
        shear_damping_ratio, dashpot_mode, reference_gap, lin_mode``).
        """
        check_override(a, b, props)
        ia, ib = self.material_index(a), self.material_index(b)
        key = (min(ia, ib), max(ia, ib))
        self.pair_overrides.setdefault(key, {}).update(props)
        self._rebuild_props()

    def contact_properties(self, a: str, b: str) -> dict:
        """Effective properties of contacts between materials ``a`` and ``b``, by name
        (:func:`agridem.engine.contact.row_properties`), and ``bonded_model``."""
        row = self.props[self.material_index(a), self.material_index(b)]
        out = row_properties(row)
        out["bonded_model"] = bool(row[P_MODEL] == MODEL_PBOND)
        return out

    def _rebuild_props(self) -> None:
        self.props = build_table(self.materials, self.convention, self.pair_overrides)
        self._check_ball_pairs(np.unique(self.balls.material))

    def _find_lawless_pairs(self) -> dict[tuple[int, int], str]:
        """Material pairs without a contact law (:func:`.contact.table.lawless_pairs`)."""
        return lawless_pairs(self.materials, self.convention)

    def _check_ball_pairs(self, ball_materials) -> None:
        """Every pair of materials that balls carry must have a contact law."""
        check_ball_pairs(self.materials, self.convention, ball_materials)

    def _enable_bonds(self) -> None:
        if not self.uses_bonds:
            self.uses_bonds = True
            self._needs_build = True

    # ------------------------------------------------------------------ balls
    @property
    def n_balls(self) -> int:
        return self.state.n_balls

    def add_balls(self, positions, radius, material: str, velocity=None, spin=None) -> np.ndarray:
        """Add spheres; ``radius`` is a scalar or one value per ball. Returns their ids."""
        pos = np.atleast_2d(np.asarray(positions, float))
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ConfigError(f"positions must have shape (n, 3), got {pos.shape}")
        n_new = len(pos)
        rad = np.broadcast_to(np.asarray(radius, float), (n_new,)).copy()
        if not np.all(rad > 0) or not np.all(np.isfinite(pos)):
            raise ConfigError("ball radius must be > 0 m and positions finite")
        mi = self.material_index(material)
        self._check_ball_pairs(np.union1d(np.unique(self.balls.material), [mi]))
        n0 = self.n_balls
        n = n0 + n_new
        b = A.Balls(*[A.resized(a, n) for a in self.balls])
        b.pos[n0:] = pos
        b.pos_build[n0:] = pos
        b.radius[n0:] = rad
        b.material[n0:] = mi
        b.damping[n0:] = self.materials[mi].local_damping
        if velocity is not None:
            b.vel[n0:] = velocity
        if spin is not None:
            b.spin[n0:] = spin
        self.balls = b
        self._set_masses(np.arange(n0, n))
        self._chunk = chunk_buffer(n)
        self._needs_build = True
        return np.arange(n0, n)

    def _set_masses(self, idx: np.ndarray) -> None:
        b = self.balls
        rho = np.array([self.materials[m].density for m in b.material[idx]])
        r = b.radius[idx]
        mass = 4.0 / 3.0 * math.pi * r ** 3 * rho
        b.mass[idx] = mass
        b.inv_mass[idx] = 1.0 / (mass * self.density_scale)
        b.inv_inertia[idx] = 1.0 / (0.4 * mass * self.density_scale * r ** 2)

    def remove_balls(self, ids) -> None:
        """Delete balls (e.g. those above a trimming height); their energies stay in the ledger."""
        ids = np.asarray(ids, np.int64)
        keep = np.ones(self.n_balls, bool)
        keep[ids] = False
        self.ledger.reference = None
        self.balls = A.Balls(*[a[keep] for a in self.balls])
        self._chunk = chunk_buffer(self.n_balls)
        # History of contacts that touch removed balls is dropped; renumbering
        # invalidates all pair keys, so contacts restart from the current overlaps.
        self.pairs = A.empty_pairs(self.n_balls, 0, self.uses_bonds)
        self._active = None
        self.wall_contacts = A.empty_wall_contacts(self.n_balls, 0)
        self._needs_build = True

    def sort_balls(self, cell: float | None = None) -> np.ndarray:
        """Renumber the balls in spatial order (Morton curve); all contact history is kept.

        Neighbouring balls then sit together in memory, which makes every cycle
        faster (much faster with several threads) when the balls were numbered
        randomly, e.g. by random insertion. Ball ids change: new ball ``k`` is old
        ball ``order[k]`` of the returned ``order``; anything that keeps ball ids
        (monitors, selections) must map them. ``cell`` defaults to the largest
        diameter.
        """
        from agridem.engine.ordering import morton_order, permute_state

        if self.n_balls == 0:
            return np.zeros(0, np.int64)
        size = float(cell) if cell is not None else 2.0 * float(self.balls.radius.max())
        if not size > 0:
            raise ConfigError(f"cell = {cell} must be > 0 m")
        order = morton_order(self.balls.pos, size)
        self.balls, self.pairs, self.wall_contacts, self._active = permute_state(
            self.balls, self.pairs, self.wall_contacts, order, self._active)
        return order

    def fix(self, ids, translation=True, rotation=True) -> None:
        """Freeze velocity components (PFC ``ball fix``): forces no longer change them."""
        bits = (7 if translation else 0) | (56 if rotation else 0)
        self.balls.fixed[np.asarray(ids)] |= bits

    def free(self, ids) -> None:
        self.balls.fixed[np.asarray(ids)] = 0

    # ------------------------------------------------------------------ walls
    def servo(self, wall: str | Wall, target_stress: float, area: float, normal,
              gain: float = 0.5, max_speed: float | None = None, enable: bool = True) -> Servo:
        """A stress servo on a wall (:class:`~agridem.engine.servo.Servo`; replaces an
        earlier one on that wall), attached when ``enable``. ``max_speed=None`` derives
        the speed cap from the specimen (``I (H/d) sqrt(p/rho')``, I = 1e-3)."""
        w = wall if isinstance(wall, Wall) else self.wall(wall)
        s = Servo(w, target_stress, area, normal, gain, max_speed)
        if enable:
            self.add(s)
        else:
            self._register_servo(s)
            s.bind(self)
        return s

    def _register_servo(self, servo: Servo) -> None:
        old = self.servos.get(servo.wall.name)
        if old is not None and old is not servo and old in self.operations:
            self.operations.remove(old)  # replaced: the new one writes the wall's settings
        self.servos[servo.wall.name] = servo

    def _unregister_servo(self, servo: Servo) -> None:
        if self.servos.get(servo.wall.name) is servo:
            del self.servos[servo.wall.name]

    # ------------------------------------------------------------------ run
    def set_threads(self, threads: int) -> None:
        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            raise ConfigError(f"threads = {threads} is out of range "
                              f"(1..{numba.config.NUMBA_NUM_THREADS})")
        numba.set_num_threads(int(threads))

    def _margin(self) -> float:
        return R.margin(self.state)

    def _active_skin_range(self) -> np.ndarray:
        """[current, least, most] active skin: a fixed ``active_skin`` pins all three;
        by default it starts at 0.1 skin and adapts within 0.02-0.1 skin
        (:func:`~agridem.engine.kernels.run_cycles`; the ceiling's choice is in
        docs/performance.md)."""
        def clamp(s2: float) -> float:
            # Below 1e-4 of the skin the float32 offsets (1e-7 of it) would eat the margin.
            return math.inf if s2 >= self.skin else max(s2, 1e-4 * self.skin)

        if self.active_skin is not None:
            a = clamp(float(self.active_skin))
            self._askin = np.array([a, a, a])
            return self._askin
        lo, hi = clamp(0.02 * self.skin), clamp(0.1 * self.skin)
        now = self._askin
        start = 0.1 * self.skin if now is None or now[1] != lo or now[2] != hi else now[0]
        self._askin = np.array([min(max(start, lo), hi), lo, hi])
        return self._askin

    def _build(self) -> None:
        R.rebuild(self.state)

    def rebuild_neighbours(self) -> None:
        """Rebuild the candidate lists now, carrying all contact history over.

        The engine rebuilds by itself when the Verlet criterion fires; a forced rebuild
        changes no contact state (verification case ``history_rebuild``).
        """
        if self.n_balls:
            self._build()
        else:
            self._needs_build = True

    def critical_timestep(self) -> float:
        """Stiffness-based stable timestep (without the safety factor)."""
        return R.critical_timestep(self.state)

    def _refresh_dt(self) -> None:
        R.refresh_dt(self.state)

    def run(self, steps: int, progress: Callable[[int], None] | None = None) -> None:
        """Advance ``steps`` cycles.

        The cycle, for each step n (physics.md 4.1)::

            if the Verlet criterion fired: rebuild candidate lists, merge contact history
            if a cycle loop starts or a ball moved 0.45 active_skin since: list the active
                candidates (in contact, bonded, or within active_skin of reach)
            for every chunk of 256 balls (parallel: each thread a run of chunks):
                for every active candidate pair (i, j) of the chunk's rows (i < j): geometry
                    at x^n, increments from v^{n-1/2}, linear law (+ parallel bond) -> pair force
                for every ball of the chunk (all its pairs are in rows <= its own, done):
                    gather pair forces in fixed order, wall contacts, gravity, local damping,
                    v^{n+1/2} = v^{n-1/2} + dt a, x^{n+1} = x^n + dt v^{n+1/2}
                    (a ball that an earlier thread's rows still read: after all rows are done)
            for every wall: sum loads, servo updaters set the controlled velocity,
                move the wall
            t += dt
            every dt_interval steps (automatic dt): recompute the critical timestep
            operations (writers, samplers, updaters) whose trigger selects step n+1 run here
            every HEALTH_INTERVAL steps: NaN, escape and energy checks

        ``progress(steps_done)`` is called whenever control returns to Python.
        """
        if steps < 0:
            raise ConfigError(f"steps = {steps} must be >= 0")
        if self.n_balls == 0:
            raise SimulationError("the simulation has no balls")
        t0 = time.perf_counter()
        target = self.step + int(steps)
        if self._needs_build:
            self._build()
        if self.dt == 0.0 or self.fixed_dt is not None:
            self._refresh_dt()
        # The energy reference is taken after the first cycle: before it, the contact
        # forces of initial overlaps are not evaluated yet and their strain energy
        # would be missing from the reference (a spurious gain in ``balance``).
        first = self.ledger.reference is None and steps > 0
        while self.step < target:
            stop = self._next_stop(target)
            while self.step < stop:
                self._cycle_loop(1 if first else stop - self.step)
                if first:
                    self.ledger.reference = self._energy_total() - self._leapfrog_offset()
                    first = False
            if self.fixed_dt is None and self.step % self.dt_interval == 0:
                self._refresh_dt()
            if self.step % HEALTH_INTERVAL == 0:
                check_health(self)
            for op in list(self.operations):
                if op.trigger.fires(self.step):
                    op.act(self)
            if progress is not None:
                progress(self.step)
        self.wall_time += time.perf_counter() - t0

    def _next_stop(self, target: int) -> int:
        """The first step at which control must return to Python: an operation's
        trigger, a timestep refresh, a health check, or ``target``."""
        stop = target
        for op in self.operations:
            stop = min(stop, op.trigger.next_after(self.step))
        if self.fixed_dt is None:
            stop = min(stop, (self.step // self.dt_interval + 1) * self.dt_interval)
        return min(stop, (self.step // HEALTH_INTERVAL + 1) * HEALTH_INTERVAL)

    def _cycle_loop(self, steps: int) -> None:
        """Up to ``steps`` cycles in one numba loop (it returns early when the Verlet
        criterion fires or a position is no longer finite)."""
        if self._needs_build:
            self._build()
        # The cycle loop lists the slots afresh (run_cycles): a list that must grow
        # takes only the slots and their history, not the loads.
        state = self.state
        state.active = A.active_for(state.release_active(), self.n_balls, len(self.pairs.pj),
                                    keep_loads=False)
        rolling = rolling_on(self.props)  # rolling moments only with rolling resistance
        state.active = with_rolling_state(state.active, rolling)
        state.wall_contacts = with_rolling_state(state.wall_contacts, rolling)
        done, status = run_cycles(self.balls, self._cycle_pairs(state.active), state.active,
                                  self.wall_contacts,
                                  self.walls, self.props, self.gravity, self.dt, self.skin,
                                  self._active_skin_range(), steps, self._chunk,
                                  self._wall_disp, numba.get_num_threads(),
                                  rolling_views(self.balls, state.active, state.wall_contacts)
                                  if rolling else None)
        self.step += done
        self.time += done * self.dt
        if status == 1:
            self._needs_build = True
        elif status == 2:
            fail_nonfinite(self)

    def _cycle_pairs(self, active: A.Active) -> A.Pairs:
        """The pair table the cycle loop takes, and ``active.bonded`` marked.

        With the bond fields every candidate's bond state is read and every ball's
        slots are searched for bond moments: only the rows and balls of intact bonds
        (the marks) do it, and a table with no intact bond leaves the fields out (a
        soil sheared past its peak). Both give the same bits: a broken bond carries no
        load, and bonds break inside a cycle loop but none form (:meth:`bond` makes
        them), so the marks stay a superset. The broken bonds' records stay in
        ``self.pairs``.
        """
        pairs = self.pairs
        if pairs.bstate.shape[0] == 0:
            return pairs
        intact = pairs.bstate == BONDED
        if not bool(intact.any()):
            return pairs._replace(**A.bond_state(0))
        active.bonded[:] = 0
        active.bonded[pairs.pi[intact]] = 1
        active.bonded[pairs.pj[intact]] = 1
        return pairs

    def run_until(self, condition: Callable[["Simulation"], bool], check_every: int = 100,
                  max_steps: int = 10_000_000) -> bool:
        """Run until ``condition(sim)`` holds (checked every ``check_every`` steps).

        Returns True when the condition was met, False when ``max_steps`` ran out.
        """
        if check_every < 1:
            raise ConfigError(f"check_every = {check_every} must be >= 1")
        done = 0
        while done < max_steps:
            n = min(check_every, max_steps - done)
            self.run(n)
            done += n
            if condition(self):
                return True
        return False

    def solve(self, ratio: float = 1e-3, kind: str = "mean", check_every: int = 100,
              max_steps: int = 10_000_000) -> bool:
        """Cycle to equilibrium: the chosen unbalanced-force ratio below ``ratio``."""
        return self.run_until(lambda s: s.unbalanced_ratio(kind) < ratio, check_every, max_steps)

    def _health_check(self) -> None:
        check_health(self)

    def _fail_nonfinite(self) -> None:
        fail_nonfinite(self)

    def _loads(self) -> A.Active:
        """The active list that holds the last step's loads (:meth:`State.loads`)."""
        return self.state.loads()

    def _release_active(self) -> dict | None:
        return self.state.release_active()

    # ------------------------------------------------------------------ bonds
    def bond(self, materials: list[str] | None = None, gap: float = 0.0,
             within_material: bool = True) -> int:
        """Install parallel bonds now (PFC ``contact method bond``, physics.md 2.4).

        Every ball-ball contact of ``materials`` (default: every material that forms
        bonds) whose surface gap is ``<= gap`` gets a stress-free bond; with
        ``within_material`` only like materials are joined. Returns the number of new
        bonds. See :func:`agridem.engine.bonding.install_bonds`.
        """
        from agridem.engine.bonding import install_bonds

        return install_bonds(self, materials, gap, within_material)

    def bond_counts(self) -> dict[str, int]:
        """``{"intact", "broken_tension", "broken_shear"}`` bond counts."""
        from agridem.engine.bonding import bond_counts

        return bond_counts(self)

    def bond_lines(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Intact bonds for output: (points, segments (m, 2), bond normal force (m,))."""
        from agridem.engine.bonding import bond_lines

        return bond_lines(self)

    # ------------------------------------------------------------------ checkpoint
    def save_checkpoint(self, path) -> None:
        """Write the state (and the servos' settings) to ``path``
        (:func:`agridem.engine.checkpoint.write_state`)."""
        write_state(self.state, path, [s.settings() for s in self.servos.values()])

    @classmethod
    def load_checkpoint(cls, path) -> "Simulation":
        """A simulation that continues the checkpoint at ``path`` bitwise; its servos
        are restored (attached where they were on), other operations must be re-added."""
        state, servos = read_state(path)
        sim = cls.from_state(state)
        for settings in servos:
            s = Servo.restored(sim, settings)
            sim.servos[s.wall.name] = s
            if sim.walls.servo_on[s.wall.index]:
                sim.operations.append(s)
        return sim


__all__ = ["Simulation", "Servo", "Ledger", "State", "Periodic", "Callback", "F_ACTIVE"]
