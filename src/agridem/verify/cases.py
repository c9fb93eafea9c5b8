"""Verification suite of the engine: analytic cases (physics.md 10) and invariants.

Every case builds a tiny model, runs it, and compares measured figures with their
closed form or with a reference run; it returns a list of
:class:`~agridem.verify.results.CaseResult`. ``passed`` means
``|measured - expected| <= tolerance``; whether the tolerance is absolute or relative
to ``|expected|`` is said in each result's ``detail`` (``abs`` / ``rel``). The reason
for every tolerance is written next to it.

The cases are small (a handful to a few hundred balls, at most 1e5 steps of 100
balls) and run on one numba thread, where they are fastest; only the thread-identity
case uses two. :func:`run_all` runs the registry :data:`CASES` and, by default, the
parallel-bond cases of :mod:`agridem.verify.bond_cases`; ``agridem verify`` prints
its results.

Common model unless a case says otherwise: balls of radius ``R`` = 10 mm and density
2500 kg/m^3, contact stiffness ``kn`` = 1e5 N/m (a wall made of the ball's material
gives the same contact ``kn``, harmonic convention), no local damping, no gravity.
"""
from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from agridem.engine.contact import F_ACTIVE
from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation
from agridem.verify.results import CaseResult

__all__ = ["CASES", "CaseResult", "run_all"]

R = 0.01  # m, ball radius
RHO = 2500.0  # kg/m^3
KN = 1.0e5  # N/m, contact normal stiffness
G = 9.81  # m/s^2
MASS = 4.0 / 3.0 * math.pi * R ** 3 * RHO  # kg

#: name -> case function; filled by :func:`case`.
CASES: dict[str, Callable[[], list[CaseResult]]] = {}


def case(name: str):
    """Register a verification case under ``name``."""

    def deco(fn: Callable[[], list[CaseResult]]) -> Callable[[], list[CaseResult]]:
        CASES[name] = fn
        fn.case_name = name
        return fn

    return deco


@contextmanager
def threads(n: int) -> Iterator[None]:
    """Run a block on ``n`` numba threads, restoring the previous count afterwards."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(before)


# ------------------------------------------------------------------------------ helpers
def _ok(measured: float, expected: float, tol: float, relative: bool) -> bool:
    if not (np.isfinite(measured) and np.isfinite(expected)):
        return False
    err = abs(measured - expected)
    return bool(err <= (tol * abs(expected) if relative else tol))


def _abs(name: str, expected: float, measured: float, tol: float, detail: str = "") -> CaseResult:
    """Result with an absolute tolerance."""
    d = f"abs tol; {detail}" if detail else "abs tol"
    return CaseResult(name, float(expected), float(measured), float(tol),
                      _ok(measured, expected, tol, False), d)


def _rel(name: str, expected: float, measured: float, tol: float, detail: str = "") -> CaseResult:
    """Result with a tolerance relative to ``|expected|``."""
    d = f"rel tol; {detail}" if detail else "rel tol"
    return CaseResult(name, float(expected), float(measured), float(tol),
                      _ok(measured, expected, tol, True), d)


def _material(name: str = "ball", kn: float = KN, ks: float | None = None, mu: float = 0.0,
              damping: float = 0.0, **kw) -> Material:
    return Material(name, kn, kn if ks is None else ks, mu, density=RHO, local_damping=damping,
                    **kw)


def _sim(material: Material | None = None, gravity=(0.0, 0.0, 0.0), dt: float | None = None,
         **kw) -> Simulation:
    sim = Simulation(gravity=gravity, dt=dt, **kw)
    sim.add_material(material or _material())
    return sim


def _active_wall(sim: Simulation) -> np.ndarray:
    wc = sim.wall_contacts
    return np.nonzero((wc.keep != 0) & ((wc.cflag & F_ACTIVE) != 0))[0]


def _pair_index(sim: Simulation, i: int, j: int) -> int:
    c = sim.pairs
    k = np.nonzero((c.pi == min(i, j)) & (c.pj == max(i, j)))[0]
    if len(k) != 1:
        raise RuntimeError(f"pair ({i}, {j}) is not a candidate")
    return int(k[0])


def _crossing(t: np.ndarray, g: np.ndarray, k: int) -> float:
    """Time at which ``g`` changes sign between samples ``k - 1`` and ``k`` (linear)."""
    return float(t[k - 1] + (t[k] - t[k - 1]) * g[k - 1] / (g[k - 1] - g[k]))


def _box_planes(sim: Simulation, lo, hi, material: str = "ball") -> None:
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    for d, axis in enumerate("xyz"):
        n = np.zeros(3)
        n[d] = 1.0
        sim.add_plane(f"{axis}0", lo, n, material)
        sim.add_plane(f"{axis}1", hi, -n, material)


def _lattice_packing(sim: Simulation, shape=(5, 5, 4), overlap: float = 1e-3,
                     speed: float = 0.05, seed: int = 1, material: str = "ball",
                     walls: bool = True) -> np.ndarray:
    """Simple-cubic lattice of slightly overlapping balls (radii +-0.5 %, jittered).

    Spacing ``2 R (1 - overlap)`` (ball-ball overlaps ~``2 overlap R``); the box planes
    overlap the outer balls by ``overlap R``. Random velocities of rms ``speed`` per
    component.
    """
    rng = np.random.default_rng(seed)
    s = 2.0 * R * (1.0 - overlap)
    idx = np.indices(shape).reshape(3, -1).T.astype(float)
    pos = R + idx * s + rng.uniform(-0.05, 0.05, idx.shape) * overlap * R
    rad = R * (1.0 + rng.uniform(-0.005, 0.005, len(pos)))
    ids = sim.add_balls(pos, rad, material, velocity=rng.normal(0.0, speed, pos.shape))
    if walls:
        hi = 2.0 * R + (np.asarray(shape) - 1) * s
        _box_planes(sim, np.full(3, overlap * R), hi - overlap * R, material)
    return ids


# ------------------------------------------------------------------- (a) normal impact
def _restitution_dashpot(beta: float, mode: int) -> float:
    """Normal restitution with a linear dashpot (physics.md 10(a)).

    Modes 0/2 (tension allowed, contact ends at delta = 0): exp(-pi b / sqrt(1 - b^2)).
    Modes 1/3 (no tension, contact ends when the total force vanishes) [S&P07], valid
    for b < 1/sqrt(2).
    """
    s = math.sqrt(1.0 - beta * beta)
    if mode in (0, 2):
        return math.exp(-math.pi * beta / s)
    return math.exp(-(beta / s) * (math.pi - math.atan(2.0 * beta * s / (1.0 - 2.0 * beta ** 2))))


def _impact(target: str, beta: float = 0.0, mode: int = 0, steps_per_tc: int = 100,
            v0: float = 1.0) -> dict:
    """Head-on impact of two equal balls (``target = "ball"``) or of a ball on a plane.

    Returns the contact duration (geometric: from the gap's sign changes, linearly
    interpolated between steps), the restitution and the run's ``dt``.
    """
    m_star = 0.5 * MASS if target == "ball" else MASS
    w0 = math.sqrt(KN / m_star)
    tc0 = math.pi / w0
    dt = tc0 / steps_per_tc
    mat = _material(normal_damping_ratio=beta, dashpot_mode=mode)
    sim = _sim(mat, dt=dt)
    g0 = 0.37 * v0 * dt  # first touch inside the first step, at a generic phase
    if target == "ball":
        x = R + 0.5 * g0
        sim.add_balls([[-x, 0.0, 0.0], [x, 0.0, 0.0]], R, "ball",
                      velocity=[[0.5 * v0, 0.0, 0.0], [-0.5 * v0, 0.0, 0.0]])

        def gap() -> float:
            return float(sim.balls.pos[1, 0] - sim.balls.pos[0, 0] - 2.0 * R)

        def vrel() -> float:  # normal relative velocity, separating positive
            return float(sim.balls.vel[1, 0] - sim.balls.vel[0, 0])
    else:
        sim.add_plane("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "ball")
        sim.add_balls([[0.0, 0.0, R + g0]], R, "ball", velocity=[[0.0, 0.0, -v0]])

        def gap() -> float:
            return float(sim.balls.pos[0, 2] - R)

        def vrel() -> float:
            return float(sim.balls.vel[0, 2])

    t = [0.0]
    g = [gap()]
    touched = False
    for n in range(1, 20 * steps_per_tc):
        sim.run(1)
        t.append(n * dt)
        g.append(gap())
        if g[-1] <= 0.0:
            touched = True
        elif touched:
            break
    t = np.array(t)
    g = np.array(g)
    inside = np.nonzero(g <= 0.0)[0]
    if not touched or len(inside) == 0 or g[-1] <= 0.0:
        return {"duration": math.nan, "e": math.nan, "dt": dt, "tc0": tc0, "w0": w0}
    k_in, k_out = int(inside[0]), int(inside[-1]) + 1
    duration = _crossing(t, g, k_out) - _crossing(t, g, k_in)
    sim.run(2)  # velocities are constant once the balls are apart
    return {"duration": duration, "e": vrel() / v0, "dt": dt, "tc0": tc0, "w0": w0}


@case("impact")
def case_normal_impact() -> list[CaseResult]:
    """Head-on impacts, ball-ball (m* = m/2) and ball-plane (m* = m), physics.md 10(a)."""
    out = []
    for target in ("ball", "wall"):
        r = _impact(target)
        wdt = r["w0"] * r["dt"]
        # Duration: the gap is sampled once per step and the sign changes are located by
        # linear interpolation, so the measured duration is good to well under a step;
        # physics.md asks for "a couple of dt".
        out.append(_abs(f"impact_{target}_duration", r["tc0"], r["duration"], 2.0 * r["dt"],
                        f"t_c = pi sqrt(m*/kn), dt = t_c/100, tol = 2 dt"))
        # Elastic restitution: leapfrog across the kink of the force at first touch and
        # at separation leaves an energy error second order in w dt whose coefficient
        # depends on the phase of the touch within a step; measured |e - 1| <= 0.12 (w dt)^2
        # over phases, hence 0.25 (w dt)^2 (physics.md's (dt/t_c)^3 bound is too optimistic).
        out.append(_abs(f"impact_{target}_restitution_elastic", 1.0, r["e"], 0.25 * wdt ** 2,
                        f"tol = 0.25 (w0 dt)^2, w0 dt = {wdt:.4f}"))
        for mode in (0, 1):
            for beta in (0.2, 0.5):
                if target == "wall" and beta == 0.5:
                    continue
                r = _impact(target, beta, mode)
                tc = r["tc0"] / math.sqrt(1.0 - beta * beta)
                expected = _restitution_dashpot(beta, mode)
                # The dashpot uses the half-step-lagged relative velocity: a first-order
                # error, |e - e_exact| <= 0.5 dt/t_c for dt <= t_c/50 (physics.md 10(a)).
                out.append(_abs(f"impact_{target}_restitution_dp{mode}_beta{beta:g}", expected,
                                r["e"], 0.5 * r["dt"] / tc,
                                f"dp_mode {mode}, beta_n {beta}; tol = 0.5 dt/t_c"))
                if mode == 0:
                    out.append(_abs(f"impact_{target}_duration_dp0_beta{beta:g}", tc,
                                    r["duration"], 2.0 * r["dt"],
                                    "t_c = pi / (w0 sqrt(1 - beta^2)); tol = 2 dt"))
    return out


# ----------------------------------------------------------------- (b) rest on a plane
@case("rest")
def case_static_rest() -> list[CaseResult]:
    """Balls at rest under gravity (alpha = 0.7 to settle), physics.md 10(b)."""
    out = []
    delta = MASS * G / KN
    # After settling, the residual oscillation (alpha = 0.7 removes ~80 % of the amplitude
    # per cycle) is far below 1e-9 of the static overlap; 1e-6 relative leaves room for
    # the rounding of positions near R (overlap / R ~ 1e-4).
    tol = 1e-6

    # Ball on a plane.
    sim = _sim(_material(damping=0.7), gravity=(0.0, 0.0, -G))
    sim.add_plane("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "ball")
    sim.add_balls([[0.0, 0.0, R]], R, "ball")
    sim.run(3000)
    out.append(_rel("rest_plane_overlap", delta, R - sim.balls.pos[0, 2], tol,
                    "overlap = m g / kn"))
    k = _active_wall(sim)
    out.append(_abs("rest_plane_shear_force", 0.0,
                    float(np.linalg.norm(sim.wall_contacts.fs[k[0]])) if len(k) else math.nan,
                    1e-12 * MASS * G, "|Fs| = 0; tol 1e-12 m g"))

    # Ball on a fixed ball.
    sim = _sim(_material(damping=0.7), gravity=(0.0, 0.0, -G))
    sim.add_balls([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0 * R]], R, "ball")
    sim.fix([0])
    sim.run(3000)
    d = sim.balls.pos[1, 2] - sim.balls.pos[0, 2]
    out.append(_rel("rest_ball_on_fixed_ball_overlap", delta, 2.0 * R - d, tol,
                    "overlap = m g / kn (ball-ball kn)"))

    # Stack of three balls on a plane: overlap of the j-th contact from the top = j m g/kn.
    sim = _sim(_material(damping=0.7), gravity=(0.0, 0.0, -G))
    sim.add_plane("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "ball")
    sim.add_balls([[0.0, 0.0, R], [0.0, 0.0, 3.0 * R], [0.0, 0.0, 5.0 * R]], R, "ball")
    sim.run(6000)
    z = sim.balls.pos[:, 2]
    overlaps = [2.0 * R - (z[2] - z[1]), 2.0 * R - (z[1] - z[0]), R - z[0]]
    for j, ov in enumerate(overlaps, start=1):
        out.append(_rel(f"rest_stack3_overlap_{j}", j * delta, ov, tol,
                        f"contact {j} from the top: {j} m g / kn"))
    return out


# ------------------------------------------------------------------ (c) inclined plane
def _incline_run(theta_deg: float, mu: float, locked: bool, steps: int,
                 settle: bool = False) -> dict:
    """A ball on a plane with gravity tilted by ``theta`` (slope along +x).

    The ball starts at rest at its static normal overlap. Returns the slopes of the
    linear fits of velocity (along the slope) and spin (about y) over the second half of
    the run, the mean shear force of the contact over that window and ``dt``.
    """
    th = math.radians(theta_deg)
    grav = (G * math.sin(th), 0.0, -G * math.cos(th))
    sim = _sim(_material(mu=mu, damping=0.7 if settle else 0.0), gravity=grav)
    sim.add_plane("slope", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "ball")
    sim.add_balls([[0.0, 0.0, R - MASS * G * math.cos(th) / KN]], R, "ball")
    if locked:
        sim.fix([0], translation=False, rotation=True)
    if settle:
        # Damp the start-up oscillation of the shear spring, then switch damping off.
        sim.run(4000)
        sim.update_material("ball", local_damping=0.0)
    chunk = 10
    t, v, w, fs, x = [], [], [], [], []
    for _ in range(steps // chunk):
        sim.run(chunk)
        t.append(sim.time)
        v.append(sim.balls.vel[0, 0])
        w.append(sim.balls.spin[0, 1])
        x.append(sim.balls.pos[0, 0])
        k = _active_wall(sim)
        fs.append(float(np.linalg.norm(sim.wall_contacts.fs[k[0]])) if len(k) else math.nan)
    t, v, w, x, fs = map(np.array, (t, v, w, x, fs))
    h = len(t) // 2
    return {"a": float(np.polyfit(t[h:], v[h:], 1)[0]),
            "wdot": float(np.polyfit(t[h:], w[h:], 1)[0]),
            "fs": float(fs[h:].mean()), "drift": float(np.ptp(x[h:])), "dt": sim.dt,
            "window": float(t[-1] - t[h])}


@case("incline")
def case_incline() -> list[CaseResult]:
    """Sphere on an inclined plane (gravity tilted), physics.md 10(c)."""
    out = []
    gs = lambda th: G * math.sin(math.radians(th))  # noqa: E731
    gc = lambda th: G * math.cos(math.radians(th))  # noqa: E731
    # The shear spring oscillates about the mean trend (period ~2 ms; the fit window is
    # ~150 periods), so fitted accelerations are good to a few 1e-4 of g sin(theta):
    # 1 % of the expected value (physics.md asks to compare time averages).
    tol = 0.01

    # Rotation locked, tan(theta) = 0.8 mu: sticks. Settled first with damping, then
    # undamped: acceleration 0 (tol 1 % of g sin theta), static shear force m g sin theta.
    mu = 0.5
    th = math.degrees(math.atan(0.8 * mu))
    r = _incline_run(th, mu, locked=True, steps=2000, settle=True)
    out.append(_abs("incline_locked_stick_accel", 0.0, r["a"], tol * gs(th),
                    f"theta = {th:.2f} deg, mu = {mu}: tan(theta) < mu; tol = 1 % g sin(theta)"))
    out.append(_rel("incline_locked_stick_shear", MASS * gs(th), r["fs"], 1e-6,
                    "static shear force m g sin(theta) (undamped after settling)"))
    # Rotation locked, tan(theta) > mu: slides with a = g (sin - mu cos).
    th = 35.0
    r = _incline_run(th, mu, locked=True, steps=2000)
    out.append(_rel("incline_locked_slide_accel", gs(th) - mu * gc(th), r["a"], tol,
                    f"theta = {th} deg, mu = {mu}: a = g (sin - mu cos)"))
    # Free sphere, tan(theta) < 3.5 mu (and < 1.75 mu, so that the start-up overshoot of
    # the shear spring, twice the mean friction force, does not slip): rolls, a = 5/7 g sin.
    th = 15.0
    r = _incline_run(th, mu, locked=False, steps=2000)
    out.append(_rel("incline_free_roll_accel", 5.0 / 7.0 * gs(th), r["a"], tol,
                    f"theta = {th} deg, mu = {mu}: tan(theta) < 3.5 mu, a = 5/7 g sin(theta)"))
    out.append(_rel("incline_free_roll_spin_accel", 5.0 / 7.0 * gs(th) / R, r["wdot"], tol,
                    "rolling: dw/dt = a / R"))
    # Free sphere, tan(theta) > 3.5 mu: slides and rolls.
    mu = 0.1
    th = 30.0
    r = _incline_run(th, mu, locked=False, steps=2000)
    out.append(_rel("incline_free_slide_accel", gs(th) - mu * gc(th), r["a"], tol,
                    f"theta = {th} deg, mu = {mu}: tan(theta) > 3.5 mu, a = g (sin - mu cos)"))
    out.append(_rel("incline_free_slide_spin_accel", 2.5 * mu * gc(th) / R, r["wdot"], tol,
                    "dw/dt = 5/2 mu g cos(theta) / R"))
    return out


# ------------------------------------------------------------------ (d) oblique impact
def _oblique(theta_deg: float, mu: float, steps_per_tc: int = 200, kn: float = 1.0e8) -> dict:
    """Chung & Ooi test 4 style: aluminium-oxide sphere (R = 2.5 mm) on a plane at 3.9 m/s,
    incidence ``theta`` from the normal; linear model with ks/kn = 2/7, no dashpots, no
    spin before impact."""
    r_b, rho, v = 0.0025, 4000.0, 3.9
    m = 4.0 / 3.0 * math.pi * r_b ** 3 * rho
    tc = math.pi * math.sqrt(m / kn)
    dt = tc / steps_per_tc
    mat = Material("alox", kn, 2.0 / 7.0 * kn, mu, density=rho, local_damping=0.0)
    sim = Simulation(gravity=(0.0, 0.0, 0.0), dt=dt)
    sim.add_material(mat)
    sim.add_plane("plane", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "alox")
    th = math.radians(theta_deg)
    vt, vn = v * math.sin(th), v * math.cos(th)
    sim.add_balls([[0.0, 0.0, r_b + 0.37 * vn * dt]], r_b, "alox", velocity=[[vt, 0.0, -vn]])
    touched = False
    for _ in range(20 * steps_per_tc):
        sim.run(1)
        gap = sim.balls.pos[0, 2] - r_b
        if gap <= 0.0:
            touched = True
        elif touched:
            break
    sim.run(2)
    b = sim.balls
    return {"et": float(b.vel[0, 0] / vt), "en": float(b.vel[0, 2] / vn),
            "wR": float(abs(b.spin[0, 1]) * r_b), "vt": vt, "vn": vn, "dt_tc": dt / tc,
            "wdt": math.pi / steps_per_tc, "dmax_R": vn * math.sqrt(m / kn) / r_b}


@case("oblique_impact")
def case_oblique_impact() -> list[CaseResult]:
    """Oblique impact on a plane, linear model with ks/kn = 2/7 (physics.md 10(d)).

    The closed forms of physics.md 10(d) take the lever arm of the friction force as R.
    The engine puts the contact point midway in the overlap (physics.md 1.1), at
    R - delta/2 from the centre, which lowers the torque by O(delta_max/R). Stiff
    contacts (kn = 1e8 N/m, delta_max/R = 0.25 %) keep that effect small; where it has a
    closed form (gross sliding) it is included in the expected value.
    """
    out = []
    mu = 0.092
    for th in (5.0, 12.0):  # tan(theta) <= 3.5 mu (theta < 17.9 deg): no slip at all
        r = _oblique(th, mu)
        # The shortened lever arm shifts e_t by -0.32 delta_max/R and the spin by
        # +0.17 delta_max/R (measured; independent of dt, which contributes < 1e-6):
        # tolerance 0.5 delta_max/R.
        tol = 0.5 * r["dmax_R"]
        out.append(_abs(f"oblique_impact_stick_et_{th:g}deg", 3.0 / 7.0, r["et"], tol,
                        f"mu = {mu}, tan(theta) <= 3.5 mu: e_t = 3/7; tol = 0.5 delta_max/R "
                        "(lever arm R - delta/2)"))
        out.append(_rel(f"oblique_impact_stick_spin_{th:g}deg", 10.0 / 7.0 * r["vt"], r["wR"],
                        tol, "|w'| R = 10/7 v_t; tol = 0.5 delta_max/R (relative)"))
    for th in (30.0, 60.0):  # gross sliding: e_t = 1 - 2 mu / tan(theta)
        r = _oblique(th, mu)
        # While sliding the shear force is mu Fn in every step, so the tangential impulse
        # is mu times the discrete normal impulse: e_t and the spin inherit only the
        # elastic e_n error (<= 0.25 (w dt)^2, case "impact").
        tol = 0.25 * r["wdt"] ** 2
        t = math.tan(math.radians(th))
        out.append(_abs(f"oblique_impact_slide_et_{th:g}deg", 1.0 - 2.0 * mu / t, r["et"], tol,
                        f"mu = {mu}, tan(theta) > 3.5 mu: e_t = 1 - 2 mu / tan(theta); "
                        "tol = 0.25 (w dt)^2"))
        # Spin: torque mu Fn (R - delta/2) integrated over the half sine of delta(t):
        # |w'| R = 5 mu v_n (1 - (pi/8) delta_max/R).
        out.append(_rel(f"oblique_impact_slide_spin_{th:g}deg",
                        5.0 * mu * r["vn"] * (1.0 - math.pi / 8.0 * r["dmax_R"]), r["wR"], tol,
                        "|w'| R = 5 mu v_n (1 - pi/8 delta_max/R); tol = 0.25 (w dt)^2 "
                        "(relative)"))
    return out


# ------------------------------------------------------------ Newton's third law
@case("newton_third_law")
def case_newton_third_law() -> list[CaseResult]:
    """Forces and moments of all contacts cancel: sum over balls + walls = 0."""
    sim = _sim(_material(mu=0.5))
    _lattice_packing(sim, (5, 5, 4), overlap=2e-3, speed=0.05)
    sim.run(300)
    b, w = sim.balls, sim.walls
    x_n = b.pos - sim.dt * b.vel  # positions at which the last forces were evaluated
    ftot = b.force.sum(axis=0) + w.force.sum(axis=0)
    ttot = (np.cross(x_n, b.force) + b.torque).sum(axis=0)
    ttot += (w.torque + np.cross(w.center, w.force)).sum(axis=0)
    scale_f = float(np.abs(b.force).sum() + np.abs(w.force).sum())
    # Scale of the moments: every contact force times the size of the box.
    from agridem.engine import monitors as M

    fsum, npp, npw = M.contact_force_stats(b, sim.pairs, sim._loads(), sim.wall_contacts)
    size = float(np.abs(x_n).max() + R)
    # Pair forces are added to both balls with opposite signs from one stored value, so
    # the sum cancels to rounding: 1e-12 relative to the sum of contact force magnitudes.
    return [
        _abs("newton_third_law_force", 0.0, float(np.linalg.norm(ftot)) / fsum, 1e-12,
             f"|sum F| / sum |F_c| over {npp} pair and {npw} wall contacts (mu = 0.5)"),
        _abs("newton_third_law_moment", 0.0, float(np.linalg.norm(ttot)) / (fsum * size), 1e-12,
             "|sum (x x F + T)| / (sum |F_c| L), moments about the origin"),
        _abs("newton_third_law_loaded", 0.0, float(scale_f == 0.0), 0.0,
             "the packing carries load (sum |F| > 0)"),
    ]


# ------------------------------------------------------------ (f) energy conservation
def _energy_drift(mu: float, speed: float, dt_factor: float, steps: int) -> tuple[float, dict]:
    """Max of |balance| / (initial total) over a run of a compressed, undamped packing.

    100 balls on a simple-cubic lattice pre-compressed between fixed walls (overlaps 1-2 %
    of R), random velocities of rms ``speed``: the contacts stay closed (a dense packing,
    as in physics.md 10(f)); ``dt = dt_factor sqrt(m/kn)``.
    """
    sim = _sim(_material(mu=mu), dt=dt_factor * math.sqrt(MASS / KN))
    _lattice_packing(sim, (5, 5, 4), overlap=1e-2, speed=speed, seed=2)
    sim.run(1)
    ref = sim.energy()["reference"]
    worst = 0.0
    for _ in range(steps // 1000):
        sim.run(1000)
        worst = max(worst, abs(sim.energy()["balance"]) / ref)
    return worst, sim.energy()


@case("energy_conservation")
def case_energy_conservation() -> list[CaseResult]:
    """Undamped dense packing: the energy balance does not drift (physics.md 10(f)).

    ``dt = 0.05 sqrt(m/kn)`` (the automatic step of this packing is ~0.25 sqrt(m/kn)):
    at larger steps the slip ledger's error (the friction work is booked with the mean
    force over a step, physics.md 1.9, while leapfrog does the work with the force of
    the step) grows like dt^2-dt^3 and reaches ~1e-3 of the total at 0.1 sqrt(m/kn).
    """
    out = []
    steps = 100_000
    worst0, e0 = _energy_drift(0.0, 0.02, 0.05, steps)
    # physics.md 10(f): leapfrog keeps a bounded fluctuation (no drift); required
    # relative error < 1e-3 (measured ~6e-5).
    out.append(_abs("energy_conservation_mu0", 0.0, worst0, 1e-3,
                    f"max |balance| / E0 over {steps} steps, 100 balls, no damping, mu = 0, "
                    f"dt = 0.05 sqrt(m/kn); kinetic {e0['kinetic'] / e0['reference']:.2g} E0"))
    # Same physical time at twice the step: a bounded O(dt^2) fluctuation grows ~4x
    # ("roughly 4x reduction per halving of dt"); accepted 2.5 .. 6.
    worst1, _ = _energy_drift(0.0, 0.02, 0.1, steps // 2)
    out.append(_abs("energy_conservation_mu0_order", 4.0, worst1 / worst0, 1.5,
                    "error ratio dt = 0.1 vs 0.05 sqrt(m/kn) over the same time (dt^2: 4)"))
    worst, e = _energy_drift(0.5, 0.1, 0.05, steps)
    # With friction: E + E_slip conserved to the same tolerance (measured ~2e-4).
    out.append(_abs("energy_conservation_mu0.5", 0.0, worst, 1e-3,
                    f"max |balance| / E0 with mu = 0.5 (slip energy included): slip = "
                    f"{e['slip'] / e['reference']:.2g} E0 over {steps} steps"))
    return out


# ---------------------------------------------------------------- local damping decay
def _damped_oscillator(alpha: float) -> float:
    """Ball squeezed between two planes (no gravity): a linear oscillator of stiffness
    2 kn while both contacts stay closed. Returns the mean amplitude ratio of successive
    half cycles (extrema located by parabolic interpolation)."""
    k = 2.0 * KN
    period = 2.0 * math.pi * math.sqrt(MASS / k)
    dt = period / 400.0
    d0 = 1e-4  # static overlap of each contact
    sim = _sim(_material(damping=alpha), dt=dt)
    sim.add_plane("bottom", (0.0, 0.0, -(R - d0)), (0.0, 0.0, 1.0), "ball")
    sim.add_plane("top", (0.0, 0.0, R - d0), (0.0, 0.0, -1.0), "ball")
    w = math.sqrt(k / MASS)
    sim.add_balls([[0.0, 0.0, 0.0]], R, "ball", velocity=[[0.0, 0.0, 0.5 * d0 * w]])
    z = [0.0]
    for _ in range(int(3.5 * 400)):
        sim.run(1)
        z.append(sim.balls.pos[0, 2])
    z = np.array(z)
    ext = []
    for i in range(1, len(z) - 1):
        if (z[i] - z[i - 1]) * (z[i + 1] - z[i]) < 0.0:
            a, b, c = z[i - 1], z[i], z[i + 1]
            den = a - 2.0 * b + c
            ext.append(b - 0.125 * (a - c) ** 2 / den if den != 0.0 else b)
    ext = np.abs(np.array(ext[:6]))
    return float(np.mean(ext[1:] / ext[:-1]))


@case("local_damping")
def case_local_damping() -> list[CaseResult]:
    """Amplitude ratio per half cycle sqrt((1 - a)/(1 + a)) (physics.md 3.2)."""
    out = []
    for alpha in (0.1, 0.3, 0.5, 0.7):
        # 400 steps per period: the switch of the damping sign at each extremum is
        # resolved to 1/400 period (measured errors ~1e-4); the issue asks 5 %, 1 % is
        # used.
        out.append(_rel(f"local_damping_ratio_alpha{alpha:g}",
                        math.sqrt((1.0 - alpha) / (1.0 + alpha)), _damped_oscillator(alpha),
                        0.01, "mean ratio of successive extrema over 5 half cycles"))
    return out


# --------------------------------------------------------------------------- servo
@case("servo")
def case_servo() -> list[CaseResult]:
    """A servo-controlled lid brings a box of balls to the target stress (physics.md 6)."""
    shape = (4, 4, 3)
    sim = _sim(_material(mu=0.3, damping=0.7))
    s = 2.0 * R
    lo = np.zeros(3)
    hi = np.array([shape[0] * s, shape[1] * s, shape[2] * s + 0.5 * R])
    idx = np.indices(shape).reshape(3, -1).T.astype(float)
    rng = np.random.default_rng(3)
    sim.add_balls(R + idx * s + rng.uniform(-0.02, 0.02, idx.shape) * R,
                  R * (1.0 - 0.02 * rng.random(len(idx))), "ball")
    for d, axis in enumerate("xy"):
        n = np.zeros(3)
        n[d] = 1.0
        sim.add_plane(f"{axis}0", lo, n, "ball")
        sim.add_plane(f"{axis}1", hi, -n, "ball")
    sim.add_plane("bottom", lo, (0.0, 0.0, 1.0), "ball")
    lid = sim.add_plane("lid", hi, (0.0, 0.0, -1.0), "ball")
    area = float(hi[0] * hi[1])
    target = 1.0e4  # Pa: overlaps ~ 0.5 % of R
    servo = sim.servo(lid, target, area, (0.0, 0.0, -1.0), gain=0.5, max_speed=0.05)
    sim.run(4000)
    stress = []
    for _ in range(100):
        sim.run(10)
        stress.append(servo.stress)
    # Mean over 1000 steps after convergence within 1 % (issue); local damping 0.7 and
    # the gain rule (alpha_s = 0.5) leave fluctuations well below that.
    return [_rel("servo_mean_stress", target, float(np.mean(stress)), 0.01,
                 f"mean lid stress over 1000 steps after 4000; {len(idx)} balls"),
            _abs("servo_stress_spread", 0.0, float(np.ptp(stress)) / target, 0.05,
                 "peak-to-peak lid stress over the window / target")]


# -------------------------------------------------------- history across a rebuild
def _history_model() -> Simulation:
    """Two stuck contacts with shear force, and candidates that appear in between.

    All balls are kinematic (fixed, prescribed velocities). Ball 4 is driven slowly over
    fixed ball 3 and ball 1 along the floor: two stuck contacts (ball-ball, ball-wall).
    Ball 2 approaches ball 3, and ball 0 the side wall, from just outside the Verlet
    margin, so that a rebuild inserts the new candidates (2, 3) and (0, side) in front of
    the loaded contacts and shifts their indices.
    """
    sim = _sim(_material(mu=1.0), dt=1e-5, skin=2e-3)
    sim.add_plane("side", (-R - 2.5e-3, 0.0, 0.5), (1.0, 0.0, 0.0), "ball")
    sim.add_plane("floor", (0.0, 0.0, -R + 1e-5), (0.0, 0.0, 1.0), "ball")
    d = 2.0 * R - 1e-5
    sim.add_balls([[0.0, 0.0, 0.5], [0.2, 0.0, 0.0], [0.1 - 2.0 * R - 2.5e-3, 0.0, 0.5],
                   [0.1, 0.0, 0.5], [0.1, 0.0, 0.5 + d]], R, "ball")
    sim.fix(np.arange(5))
    sim.balls.vel[0] = (-1.4, 0.0, 0.0)  # toward the side wall (0.7 mm in 50 steps)
    sim.balls.vel[1] = (1e-3, 2e-4, 0.0)  # along the floor
    sim.balls.spin[1] = (0.0, 0.0, 0.3)
    sim.balls.vel[2] = (1.4, 0.0, 0.0)  # toward ball 3
    sim.balls.vel[4] = (1e-3, 2e-4, 0.0)  # over ball 3
    return sim


@case("history_rebuild")
def case_history_rebuild() -> list[CaseResult]:
    """Contact history is unchanged by a forced neighbour rebuild (bitwise)."""
    a = _history_model()
    b = _history_model()
    a.run(50)
    b.run(50)
    k_before = _pair_index(b, 3, 4)
    w_before = int(_active_wall(b)[0])
    b.rebuild_neighbours()
    a.run(5)
    b.run(5)
    ka, kb = _pair_index(a, 3, 4), _pair_index(b, 3, 4)
    wa, wb = _active_wall(a), _active_wall(b)
    shifted = (kb != k_before) and len(wb) == 1 and (int(wb[0]) != w_before)
    ha, hb = a.pair_history(), b.pair_history()
    same_pair = bool(np.array_equal(ha["fs"][ka], hb["fs"][kb]) and ha["fn"][ka] == hb["fn"][kb])
    same_wall = bool(len(wa) == len(wb) == 1
                     and np.array_equal(a.wall_contacts.fs[wa[0]], b.wall_contacts.fs[wb[0]])
                     and a.wall_contacts.fn[wa[0]] == b.wall_contacts.fn[wb[0]])
    # pos_build (positions at the last build) differs by construction.
    diff = [f for f, x, y in zip(a.balls._fields, a.balls, b.balls)
            if f != "pos_build" and not np.array_equal(x, y)]
    fs_pair = float(np.linalg.norm(ha["fs"][ka]))
    fs_wall = float(np.linalg.norm(a.wall_contacts.fs[wa[0]])) if len(wa) else 0.0
    builds = (getattr(a, "n_builds", 0), getattr(b, "n_builds", 0))
    # Bitwise: the rebuild only copies the stored state (no arithmetic).
    return [
        _abs("history_rebuild_pair_shear", 1.0, float(same_pair), 0.0,
             f"1 = ball-ball shear and normal force bitwise equal (|Fs| = {fs_pair:.3g} N)"),
        _abs("history_rebuild_wall_shear", 1.0, float(same_wall), 0.0,
             f"1 = ball-wall shear and normal force bitwise equal (|Fs| = {fs_wall:.3g} N)"),
        _abs("history_rebuild_balls", 1.0, float(not diff), 0.0,
             "1 = all ball arrays (but pos_build) bitwise equal"
             + (f"; differ: {diff}" if diff else "")),
        _abs("history_rebuild_setup", 1.0,
             float(fs_pair > 0.0 and fs_wall > 0.0 and shifted and builds[1] == builds[0] + 1),
             0.0, f"1 = both contacts loaded, the rebuild moved them in the lists (pair "
             f"{k_before} -> {kb}, wall contact {w_before} -> {int(wb[0]) if len(wb) else -1}) "
             f"and only the forced rebuild happened (builds {builds})"),
    ]


# ------------------------------------------------------------ objectivity (rigid turn)
def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


@case("rigid_rotation")
def case_rigid_rotation() -> list[CaseResult]:
    """A stuck, pressed pair turned rigidly by 90 degrees keeps |Fs| and Fn (physics.md 1.5).

    Both balls are fixed (kinematic). The shear force is built by a tangential motion;
    then, every step, positions are set on the exact rigid rotation about the pair's
    midpoint, velocities to Omega x r and spins to Omega (axis oblique to the normal,
    so both the tilt and the twist of the stored force are exercised).
    """
    sim = _sim(_material(mu=1.0), dt=1e-5)
    sim.add_balls([[0.0, 0.0, 0.0], [2.0 * R - 2e-5, 0.0, 0.0]], R, "ball")
    sim.fix([0, 1])
    sim.balls.vel[1] = (0.0, 1e-3, 5e-4)
    sim.run(20)
    k = _pair_index(sim, 0, 1)
    h = sim.pair_history()
    fs0 = float(np.linalg.norm(h["fs"][k]))
    fn0 = float(h["fn"][k])
    x0 = sim.balls.pos.copy()
    c = x0.mean(axis=0)
    axis = np.array([0.3, 0.4, 1.0])
    axis /= np.linalg.norm(axis)
    nsteps = 2000
    omega = 0.5 * math.pi / (nsteps * sim.dt)
    W = omega * axis
    fs_mag, fn = [], []
    for n in range(nsteps):
        rot = _rotation(axis, omega * n * sim.dt)
        p = (x0 - c) @ rot.T + c
        sim.balls.pos[:] = p
        sim.balls.vel[:] = np.cross(W, p - c)
        sim.balls.spin[:] = W
        sim.run(1)
        h = sim.pair_history()
        fs_mag.append(float(np.linalg.norm(h["fs"][k])))
        fn.append(float(h["fn"][k]))
    fs_mag = np.array(fs_mag)
    fn = np.array(fn)
    # Length-preserving rotation of the stored force: only rounding remains; the
    # issue asks 1e-6 relative over a quarter turn (first-order rotations drift ~1e-3).
    return [
        _rel("rigid_rotation_shear_magnitude", fs0, fs_mag[np.argmax(np.abs(fs_mag - fs0))],
             1e-6, f"max deviation of |Fs| over a quarter turn in {nsteps} steps"),
        _rel("rigid_rotation_normal_force", fn0, fn[np.argmax(np.abs(fn - fn0))], 1e-6,
             "max deviation of Fn over the turn"),
    ]


# ---------------------------------------------------------- checkpoint / thread identity
def _restart_model(shape=(5, 5, 4)) -> Simulation:
    """Settling packing with gravity, friction, damping, a servo lid and a side wall
    pushed in at 2 cm/s; a thin Verlet skin (2 % of R) makes the lists rebuild often."""
    sim = _sim(_material(mu=0.5, damping=0.7), gravity=(0.0, 0.0, -G), skin=0.02 * R)
    _lattice_packing(sim, shape, overlap=1e-3, speed=0.2, seed=4)
    sim.wall("x1").velocity = (-0.02, 0.0, 0.0)
    lid = sim.wall("z1")
    sim.servo(lid, 2e3, float(shape[0] * shape[1]) * (2.0 * R) ** 2, (0.0, 0.0, -1.0),
              max_speed=0.05)
    return sim


def _arrays_equal(a: Simulation, b: Simulation) -> tuple[int, list[str]]:
    bad = [name for name, x, y in zip(a.balls._fields, a.balls, b.balls)
           if not np.array_equal(x, y)]
    return len(bad), bad


@case("checkpoint_restart")
def case_checkpoint_restart() -> list[CaseResult]:
    """Run 2N steps vs N steps, save, load into a fresh Simulation, N steps: bitwise."""
    n = 400
    a = _restart_model()
    a.run(2 * n)
    b = _restart_model()
    b.run(n)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "restart.npz"
        b.save_checkpoint(path)
        c = Simulation.load_checkpoint(path)
    c.run(n)
    nbad, bad = _arrays_equal(a, c)
    same_pairs = (a.pairs.pi.shape == c.pairs.pi.shape
                  and np.array_equal(a.pair_history()["fs"], c.pair_history()["fs"]))
    return [
        _abs("checkpoint_restart_ball_arrays", 0.0, nbad, 0.0,
             f"number of ball arrays that differ (bitwise); {n} + {n} steps, "
             f"{getattr(a, 'n_builds', 0)} neighbour builds in the reference run"
             + (f": {bad}" if bad else "")),
        _abs("checkpoint_restart_pair_shear", 1.0, float(same_pairs), 0.0,
             "1 = contact shear forces bitwise equal"),
        _abs("checkpoint_restart_energy", a.energy()["balance"], c.energy()["balance"], 0.0,
             "energy balance identical"),
    ]


@case("thread_identity")
def case_thread_identity() -> list[CaseResult]:
    """Same run on 1 and 2 numba threads: bitwise equal (fixed-order reductions)."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        return [CaseResult("thread_identity_positions", 0.0, 0.0, 0.0, True,
                           "skipped: numba offers a single thread here")]
    shape = (10, 10, 6)  # 600 balls: 3 ball chunks and 2+ pair chunks, so threads share work
    res = []
    for nt in (1, 2):
        with threads(nt):
            sim = _restart_model(shape)
            sim.run(200)
        res.append(sim)
    nbad, bad = _arrays_equal(res[0], res[1])
    return [_abs("thread_identity_ball_arrays", 0.0, nbad, 0.0,
                 f"number of ball arrays that differ between 1 and 2 threads, "
                 f"{res[0].n_balls} balls, 200 steps" + (f": {bad}" if bad else ""))]


# ------------------------------------------------------------------ mesh walls
def _grid_mesh(n: int, h: float, origin=(0.0, 0.0), z: float = 0.0,
               flip_diagonals: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Flat n x n grid of squares of side h (2 triangles each), normals +z."""
    xs = origin[0] + h * np.arange(n + 1)
    ys = origin[1] + h * np.arange(n + 1)
    verts = np.array([[x, y, z] for y in ys for x in xs])
    tris = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            if flip_diagonals and (i + j) % 2:
                tris += [[a, b, d], [b, c, d]]
            else:
                tris += [[a, b, c], [a, c, d]]
    return verts, np.array(tris)


def _on_surface(surface: str, pos, vel, spin, steps: int, mu: float = 0.3,
                gravity=(0.0, 0.0, 0.0), dt: float = 2e-5, flip: bool = True,
                chunk: int = 1) -> tuple[Simulation, int]:
    """A ball on the plane z = 0 or on an 8 x 8 grid mesh of it (1 cm squares).

    Returns the model and the largest number of active wall contacts seen (sampled
    every ``chunk`` steps).
    """
    sim = _sim(_material(mu=mu), gravity=gravity, dt=dt)
    if surface == "plane":
        sim.add_plane("floor", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), "ball")
    else:
        verts, tris = _grid_mesh(8, 0.01, origin=(-0.04, -0.04), flip_diagonals=flip)
        sim.add_mesh("floor", verts, tris, "ball")
    sim.add_balls([pos], R, "ball", velocity=[vel], spin=[spin])
    most = 0
    for _ in range(steps // chunk):
        sim.run(chunk)
        most = max(most, len(_active_wall(sim)))
    return sim, most


def _rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


def _resting_on_mesh(verts, tris, pos, fix_xy=(False, False)) -> Simulation:
    sim = _sim(_material(mu=0.0, damping=0.7), gravity=(0.0, 0.0, -G))
    sim.add_mesh("mesh", verts, tris, "ball")
    sim.add_balls([pos], R, "ball")
    sim.fix([0], translation=False, rotation=True)
    sim.balls.fixed[0] |= (1 if fix_xy[0] else 0) | (2 if fix_xy[1] else 0)
    sim.run(3000)
    return sim


@case("mesh")
def case_mesh() -> list[CaseResult]:
    """A flat triangle mesh behaves exactly like the analytic plane (physics.md 1.1, A-4);
    a concave groove gives two contacts, a convex ridge one."""
    out = []
    # Oblique impacts with spin, landing within 1.5 mm of the vertex at the origin (shared
    # by 4 or 8 facets, or by 6 with uniform diagonals): the contact disc (radius up to
    # 2.5 mm) spans several facets, whose edge/vertex contacts must all be dropped, and
    # the foot point crosses facet edges during the impact.
    rng = np.random.default_rng(7)
    dv = ds = 0.0
    most = 0
    for k in range(6):
        off = rng.uniform(-1.5e-3, 1.5e-3, 2)
        pos = (off[0], off[1], R + 1e-6)
        vel = (*rng.uniform(-0.5, 0.5, 2), -1.0)
        spin = tuple(rng.uniform(-30.0, 30.0, 3))
        p, _ = _on_surface("plane", pos, vel, spin, 120, flip=k % 2 == 0)
        m, n = _on_surface("mesh", pos, vel, spin, 120, flip=k % 2 == 0)
        dv = max(dv, _rel_diff(p.balls.vel, m.balls.vel))
        ds = max(ds, _rel_diff(p.balls.spin, m.balls.spin))
        most = max(most, n)
    # The face contact does the same arithmetic as the plane (bitwise here, since the
    # mesh lies at z = 0 with normal +z); 1e-12 leaves room for rounding elsewhere.
    out.append(_abs("mesh_bounce_velocity", 0.0, dv, 1e-12,
                    "max relative difference of the rebound velocity, mesh vs plane, 6 impacts "
                    "near a shared vertex"))
    out.append(_abs("mesh_bounce_spin", 0.0, ds, 1e-12,
                    "max relative difference of the rebound spin, mesh vs plane"))
    out.append(_abs("mesh_bounce_contacts", 1.0, most, 0.0,
                    "most active contacts of the ball with the flat mesh at any step"))
    # Rolling across facet edges: sliding start under gravity, then rolling; the stored
    # shear force is carried from facet to facet.
    pos = (-0.0349, -0.0051, R - MASS * G / KN)
    vel = (0.5, 0.12, 0.0)
    kw = dict(mu=0.2, gravity=(0.0, 0.0, -G), dt=5e-5, chunk=10)
    p, _ = _on_surface("plane", pos, vel, (0.0, 0.0, 0.0), 2500, **kw)
    m, n = _on_surface("mesh", pos, vel, (0.0, 0.0, 0.0), 2500, **kw)
    kp, km = _active_wall(p), _active_wall(m)
    fs_p = p.wall_contacts.fs[kp[0]] if len(kp) == 1 else np.full(3, np.nan)
    fs_m = m.wall_contacts.fs[km[0]] if len(km) == 1 else np.full(3, np.nan)
    travelled = float(np.linalg.norm(m.balls.pos[0, :2] - pos[:2]))
    out.append(_abs("mesh_roll_position", 0.0, _rel_diff(p.balls.pos, m.balls.pos), 1e-12,
                    f"relative position difference after rolling {travelled * 1e3:.0f} mm "
                    f"over 1 cm facets (at most {n} active contact)"))
    out.append(_abs("mesh_roll_spin", 0.0, _rel_diff(p.balls.spin, m.balls.spin), 1e-12,
                    "relative spin difference (the spin integrates the shear history)"))
    out.append(_abs("mesh_roll_shear_force", 0.0, _rel_diff(fs_p, fs_m), 1e-12,
                    f"relative difference of the stored shear force (|Fs| = "
                    f"{np.linalg.norm(fs_p):.3g} N); one active contact each"))
    # Concave V-groove: two facets (two triangles each) at 30 deg meeting along x = 0; a
    # ball resting in it touches both faces: two contacts, m g / (2 cos 30) each
    # (frictionless, so that the static contact forces are unique). 1e-6: settled with
    # alpha = 0.7 for 3000 steps.
    t, c30 = math.tan(math.radians(30.0)), math.cos(math.radians(30.0))
    L = 0.05
    verts = np.array([[-L, -L, L * t], [0.0, -L, 0.0], [0.0, L, 0.0], [-L, L, L * t],
                      [L, -L, L * t], [L, L, L * t]])
    tris = np.array([[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]])
    sim = _resting_on_mesh(verts, tris, (0.0, 0.003, R / c30))
    k = _active_wall(sim)
    out.append(_abs("mesh_groove_contacts", 2.0, len(k), 0.0, "active wall contacts"))
    fn = sim.wall_contacts.fn[k] if len(k) else np.array([math.nan])
    out.append(_rel("mesh_groove_normal_force", MASS * G / (2.0 * c30), float(fn.max()), 1e-6,
                    "largest facet normal force, m g / (2 cos 30)"))
    # Convex ridge (the groove upside down) and the apex of a pyramid: one edge contact
    # and one vertex contact carrying m g (ball held on the crest: x, y fixed as needed).
    t20 = math.tan(math.radians(20.0))
    ridge = np.array([[-L, -L, -L * t20], [0.0, -L, 0.0], [0.0, L, 0.0], [-L, L, -L * t20],
                      [L, -L, -L * t20], [L, L, -L * t20]])
    sim = _resting_on_mesh(ridge, tris, (0.0, 0.003, R), (True, False))
    k = _active_wall(sim)
    out.append(_abs("mesh_ridge_contacts", 1.0, len(k), 0.0, "active contacts on a convex edge"))
    apex = np.array([[0.0, 0.0, 0.0], [L, L, -L * t20], [-L, L, -L * t20], [-L, -L, -L * t20],
                     [L, -L, -L * t20]])
    sim2 = _resting_on_mesh(apex, np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]]),
                            (0.0, 0.0, R), (True, True))
    k2 = _active_wall(sim2)
    out.append(_abs("mesh_apex_contacts", 1.0, len(k2), 0.0,
                    "active contacts on a convex vertex"))
    fn = [float(s.wall_contacts.fn[kk].sum()) if len(kk) else math.nan
          for s, kk in ((sim, k), (sim2, k2))]
    worst = max(fn, key=lambda f: abs(f - MASS * G) if np.isfinite(f) else math.inf)
    out.append(_rel("mesh_convex_normal_force", MASS * G, worst, 1e-6,
                    "normal force on the ridge / apex (the worse of the two): m g"))
    return out


# ------------------------------------------------------------------------ runner
def _guarded(name: str, fn: Callable[[], list[CaseResult]]) -> list[CaseResult]:
    """Run a case; an exception becomes one failed result instead of ending the suite."""
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - reported, not swallowed
        return [CaseResult(name, math.nan, math.nan, math.nan, False,
                           f"error: {type(exc).__name__}: {exc}")]


def run_all(select: str | None = None, include_bonds: bool = True) -> list[CaseResult]:
    """Run the cases whose name contains ``select`` (all by default).

    ``select`` may also be a result name (e.g. ``"impact_wall_duration"``): its case
    runs and only the matching results are kept. With ``include_bonds`` the
    parallel-bond cases (:mod:`agridem.verify.bond_cases`) are included.
    """
    out: list[CaseResult] = []
    with threads(1):
        for name, fn in CASES.items():
            if select is None or select in name:
                out.extend(_guarded(name, fn))
            elif name in select:
                out.extend(r for r in _guarded(name, fn) if select in r.name)
    if include_bonds:
        from agridem.verify.bond_cases import run_bond_cases

        out.extend(run_bond_cases(select))
    return out
