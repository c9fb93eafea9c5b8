"""Verification cases of rolling resistance (PFC ``rrlinear``, physics.md 11.11).

Set-up of section 11.11 unless a case says otherwise: one ball (``R`` = 5 mm, ``rho``
= 2500 kg/m^3) on a plane wall of the ball's own material, so that the contact has
``kn = ks = 1e4`` N/m, ``mu`` and ``mu_r``; no damping; ``dt = 0.05 sqrt(m / k)``.
Each result's name contains "rolling resistance"; expected, measured and tolerance
are section 11.11's.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation
from agridem.verify.common import G, case, check_abs, check_rel, threads
from agridem.verify.results import CaseResult

RR = 5e-3  # m, ball radius (physics.md 11.11)
RHO_R = 2500.0  # kg/m^3
K_R = 1e4  # N/m, contact kn = ks
MASS_R = 4.0 / 3.0 * math.pi * RR ** 3 * RHO_R
INERTIA_R = 0.4 * MASS_R * RR ** 2
DT_R = 0.05 * math.sqrt(MASS_R / K_R)


def _material(mu: float, mu_r: float, name: str = "ball") -> Material:
    return Material(name, K_R, K_R, mu, density=RHO_R, local_damping=0.0,
                    rolling_friction=mu_r)


def _ball_on_plane(mu: float, mu_r: float, gravity=(0.0, 0.0, -G), velocity=(0.0, 0.0, 0.0),
                   spin=(0.0, 0.0, 0.0), load: float | None = None) -> Simulation:
    """The ball resting on the plane ``z = 0`` with its static overlap (the springs start
    loaded by ``load``, default ``m |g_z|``)."""
    sim = Simulation(gravity=gravity, dt=DT_R)
    sim.add_material(_material(mu, mu_r))
    sim.add_plane("floor", [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], "ball")
    fn = MASS_R * abs(gravity[2]) if load is None else load
    sim.add_balls([[0.0, 0.0, RR - fn / K_R]], RR, "ball", velocity=[list(velocity)],
                  spin=[list(spin)])
    return sim


def _wall_moment(sim: Simulation) -> np.ndarray:
    """The rolling moment of the ball's (one) wall contact, on the wall."""
    mr = sim.wall_contacts.mr
    return mr[0].copy() if mr.shape[0] else np.zeros(3)


# ------------------------------------------------------------------ (a) a rolling ball stops
def _stop_run(mu: float, mu_r: float, v0: float) -> dict:
    """Roll without slip from ``v0``; the position at the first zero of the velocity
    (interpolated between steps), the mean deceleration (fit over 20-80 % of the
    predicted stop time) and the energies at the stop."""
    sim = _ball_on_plane(mu, mu_r, velocity=(v0, 0.0, 0.0), spin=(0.0, v0 / RR, 0.0))
    t_stop = 7.0 * v0 / (5.0 * mu_r * G)
    t, v, x = [0.0], [v0], [float(sim.balls.pos[0, 0])]
    while v[-1] > 0.0 and sim.time < 2.0 * t_stop:
        sim.run(1 if sim.time > 0.95 * t_stop else 20)
        t.append(sim.time - 0.5 * sim.dt)  # the velocity is the half-step one
        v.append(float(sim.balls.vel[0, 0]))
        x.append(float(sim.balls.pos[0, 0]))
    t, v, x = map(np.array, (t, v, x))
    f = v[-2] / (v[-2] - v[-1])  # first zero between the last two samples
    x_stop = x[-2] + f * (x[-1] - x[-2])
    sel = (t > 0.2 * t_stop) & (t < 0.8 * t_stop)
    e = sim.energy()
    return {"s": x_stop - x[0], "a": float(np.polyfit(t[sel], v[sel], 1)[0]),
            "e_roll": e["rolling_slip"], "e_slip": e["slip"], "e_k0": 0.7 * MASS_R * v0 ** 2}


@case("rolling resistance stop")
def case_rolling_stop() -> list[CaseResult]:
    """physics.md 11.11a: s = 7 v0^2 / (10 mu_r g), a = -(5/7) mu_r g, E_mur = E_k0."""
    out = []
    for mu_r, v0 in ((0.05, 0.2), (0.1, 0.1), (0.3, 0.1)):
        r = _stop_run(0.8, mu_r, v0)
        tag = f"mu = 0.8, mu_r = {mu_r}, v0 = {v0} m/s"
        out.append(check_rel(f"rolling resistance stop distance mu_r={mu_r}",
                             7.0 * v0 ** 2 / (10.0 * mu_r * G), r["s"], 1e-3,
                             f"{tag}: s = 7 v0^2/(10 mu_r g) at the first zero of v"))
        out.append(check_rel(f"rolling resistance stop deceleration mu_r={mu_r}",
                             -5.0 / 7.0 * mu_r * G, r["a"], 1e-3,
                             f"{tag}: fit over 20-80 % of t_s"))
        out.append(check_rel(f"rolling resistance stop rolling slip energy mu_r={mu_r}",
                             r["e_k0"], r["e_roll"], 1e-3, f"{tag}: E_mur = (7/10) m v0^2"))
        out.append(check_abs(f"rolling resistance stop sliding slip energy mu_r={mu_r}", 0.0,
                             r["e_slip"], 1e-6 * r["e_k0"], f"{tag}: E_slip <= 1e-6 E_k0"))
    return out


# ------------------------------------------------------------------ (b) a ball on an incline
def _incline_run(ratio: float, mu_r: float = 0.1, mu: float = 0.8, duration: float = 0.6
                 ) -> dict:
    """Ball at rest on a plane tilted by ``tan(theta) = ratio mu_r`` (gravity tilted),
    sampled every step: window means of the down-slope position and the acceleration
    fitted over t > 0.3 s."""
    th = math.atan(ratio * mu_r)
    gravity = (G * math.sin(th), 0.0, -G * math.cos(th))
    sim = _ball_on_plane(mu, mu_r, gravity=gravity)
    steps = int(duration / sim.dt)
    x = np.empty(steps)
    v = np.empty(steps)
    t = np.empty(steps)
    for n in range(steps):
        sim.run(1)
        x[n] = sim.balls.pos[0, 0]
        v[n] = sim.balls.vel[0, 0]
        t[n] = sim.time - 0.5 * sim.dt
    third = steps // 3
    late = t > 0.3
    return {"theta": th, "drift": float(x[2 * third:].mean() - x[third:2 * third].mean()),
            "a": float(np.polyfit(t[late], v[late], 1)[0])}


def _incline_acceleration(th: float, mu_r: float) -> float:
    """The exact acceleration with the lever r_c = R - delta/2 (physics.md 11.11b)."""
    delta = MASS_R * G * math.cos(th) / K_R
    rc = RR - 0.5 * delta
    return (G * (math.sin(th) - mu_r * math.cos(th) * RR / rc)
            / (1.0 + INERTIA_R / (MASS_R * rc * rc)))


@case("rolling resistance incline")
def case_rolling_incline() -> list[CaseResult]:
    """physics.md 11.11b: at rest below tan(theta) = mu_r, rolling above it with the
    predicted acceleration."""
    out = []
    mu_r = 0.1
    for ratio in (0.5, 0.9):
        r = _incline_run(ratio, mu_r)
        scale = 2.0 * MASS_R * G * math.sin(r["theta"]) / K_R
        out.append(check_abs(f"rolling resistance incline at rest tan/mu_r={ratio}", 0.0,
                             r["drift"], 1e-2 * scale,
                             f"mu_r = {mu_r}, mu = 0.8: drift of the mean position between "
                             "the second and the last third of 0.6 s; tol 1e-2 x 2 m g "
                             "sin(theta)/ks"))
    for ratio in (1.1, 2.0):
        r = _incline_run(ratio, mu_r)
        out.append(check_abs(f"rolling resistance incline rolling tan/mu_r={ratio}",
                             _incline_acceleration(r["theta"], mu_r), r["a"], 1e-5 * G,
                             f"mu_r = {mu_r}, mu = 0.8: a = g (sin - mu_r cos R/r_c)/"
                             "(1 + I/(m r_c^2)), fit over t > 0.3 s; tol 1e-5 g"))
    return out


# ------------------------------------------------------------------ (c) elastic below the limit
@case("rolling resistance elastic")
def case_rolling_elastic() -> list[CaseResult]:
    """physics.md 11.11c1/c2: the moment follows -kr Theta_rel and returns to zero
    without loss; rocking on the rolling spring alone has the period
    2 pi sqrt(2 m / (5 ks)) and the amplitude w0 sqrt(kr I)."""
    out = []
    mu_r = 0.1
    kr = K_R * RR * RR
    # (c1) Translation fixed, mu = 0, no gravity, the spring loaded by m g: turn the ball
    # by Theta about y and back, at constant spin.
    sim = _ball_on_plane(0.0, mu_r, gravity=(0.0, 0.0, 0.0), load=MASS_R * G)
    sim.fix([0], translation=True, rotation=True)
    steps = 400
    m_star = mu_r * RR * MASS_R * G
    omega = 0.5 * m_star / kr / (steps * DT_R)  # peak moment half the limit
    worst = 0.0
    theta = 0.0
    for sign in (1.0, -1.0):
        sim.balls.spin[0] = (0.0, sign * omega, 0.0)
        for _ in range(steps):
            sim.run(1)
            theta += sign * omega * DT_R
            # Theta_rel of end2 (the wall) relative to end1 (the ball) is -theta.
            expected = np.array([0.0, kr * theta, 0.0])
            worst = max(worst, float(np.abs(_wall_moment(sim) - expected).max()))
        if sign > 0:
            e_turn = float(0.5 * np.sum(_wall_moment(sim) ** 2) / kr)
            theta_max = theta
    out.append(check_abs("rolling resistance elastic moment follows -kr Theta_rel", 0.0,
                         worst / (kr * theta_max), 1e-9,
                         f"max |M + kr Theta_rel| / (kr Theta) over {2 * steps} steps"))
    out.append(check_rel("rolling resistance elastic strain energy at the turn",
                         0.5 * kr * theta_max ** 2, e_turn, 1e-9, "E_kr = kr Theta^2 / 2"))
    out.append(check_abs("rolling resistance elastic moment after the return", 0.0,
                         float(np.abs(_wall_moment(sim)).max()), 1e-12 * kr * theta_max,
                         "|M| <= 1e-12 kr Theta"))
    out.append(check_abs("rolling resistance elastic no slip energy", 0.0,
                         sim.energy()["rolling_slip"], 0.0, "E_mur = 0 exactly"))
    # (c2) Rocking on the rolling spring alone (mu = 0, translation fixed).
    sim = _ball_on_plane(0.0, mu_r, gravity=(0.0, 0.0, 0.0), load=MASS_R * G)
    sim.fix([0], translation=True, rotation=False)
    w0 = 0.2 * m_star / math.sqrt(kr * INERTIA_R)
    sim.balls.spin[0] = (0.0, w0, 0.0)
    period = 2.0 * math.pi * math.sqrt(2.0 * MASS_R / (5.0 * K_R))
    n = int(3.0 * period / DT_R)
    spin = np.empty(n)
    mom = np.empty(n)
    for k in range(n):
        sim.run(1)
        spin[k] = sim.balls.spin[0, 1]
        mom[k] = np.linalg.norm(_wall_moment(sim))
    down = np.flatnonzero((spin[:-1] > 0.0) & (spin[1:] <= 0.0))
    cross = [(i + spin[i] / (spin[i] - spin[i + 1])) * DT_R for i in down]
    measured = float(np.diff(cross).mean()) if len(cross) > 1 else math.nan
    out.append(check_rel("rolling resistance elastic rocking period", period, measured, 1e-3,
                         "ball on a wall: T = 2 pi sqrt(2 m / (5 ks)), from the spin's zeros"))
    out.append(check_rel("rolling resistance elastic rocking peak moment", w0 * math.sqrt(kr * INERTIA_R),
                         float(mom.max()), 1e-3, "M_max = w0 sqrt(kr I)"))
    out.append(check_abs("rolling resistance elastic rocking no slip energy", 0.0,
                         sim.energy()["rolling_slip"], 0.0, "E_mur = 0 while elastic"))
    return out


# ------------------------------------------------------------------ (d) rigid rotation
def _stuck_pair(mu_r: float) -> Simulation:
    """Two balls pressed together along x (no gravity), every degree of freedom fixed."""
    sim = Simulation(gravity=(0.0, 0.0, 0.0), dt=DT_R)
    sim.add_material(_material(0.8, mu_r))
    overlap = 1e-2 * RR
    sim.add_balls([[-(RR - 0.5 * overlap), 0.0, 0.0], [RR - 0.5 * overlap, 0.0, 0.0]], RR, "ball")
    sim.fix([0, 1], translation=True, rotation=True)
    return sim


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _rigid_turn(sim: Simulation, axis, omega_dt: float) -> list[np.ndarray]:
    """Turn the pair as one rigid body about ``axis`` through the origin by a quarter
    turn (positions on the exact circle, both spins ``Omega axis``); the pair's rolling
    moment after every step. The law at step n sees the spins that moved the pair from
    step n - 1 to n (leapfrog): the first step moves it without spin, so that after the
    last of ``N`` steps the contact has turned by ``(N - 1) Omega dt``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    omega = omega_dt / sim.dt
    p0 = sim.balls.pos.copy()
    nsteps = int(round(0.5 * math.pi / omega_dt))
    moments = []
    for n in range(nsteps):
        nxt = p0 @ _rotation(axis, (n + 1) * omega_dt).T
        sim.balls.vel[:] = (nxt - sim.balls.pos) / sim.dt
        sim.balls.spin[:] = omega * axis if n > 0 else 0.0
        sim.run(1)
        sim.balls.pos[:] = nxt
        moments.append(sim.state.active.mr[0].copy())
    return moments


@case("rolling resistance rigid rotation")
def case_rolling_rigid_rotation() -> list[CaseResult]:
    """physics.md 11.11d: no moment from a rigid rotation; a stored moment turns with it."""
    out = []
    sim = _stuck_pair(0.1)
    sim.run(1)
    moments = _rigid_turn(sim, (0.3, 0.5, 0.8), 1e-3)
    out.append(check_abs("rolling resistance rigid rotation from rest", 0.0,
                         float(np.abs(np.array(moments)).max()), 0.0,
                         "|M| over a quarter turn about a general axis, from M = 0: bitwise 0"))
    for axis, label in (((0.0, 0.0, 1.0), "normal to n"), ((1.0, 0.0, 0.0), "along n"),
                        ((0.3, 0.5, 0.8), "general")):
        sim = _stuck_pair(0.1)
        sim.balls.spin[1] = (0.0, 2e-4 / DT_R / 200, 0.0)  # relative bend about y
        sim.run(200)
        sim.balls.spin[:] = 0.0
        sim.run(1)
        m0 = sim.state.active.mr[0].copy()
        omega_dt = 1e-3
        moments = _rigid_turn(sim, axis, omega_dt)
        nsteps = len(moments)
        expected = _rotation(np.asarray(axis, float), (nsteps - 1) * omega_dt) @ m0
        mag = max(abs(float(np.linalg.norm(mm)) / float(np.linalg.norm(m0)) - 1.0)
                  for mm in moments)
        err = float(np.linalg.norm(moments[-1] - expected) / np.linalg.norm(m0))
        out.append(check_abs(f"rolling resistance rigid rotation magnitude ({label})", 0.0, mag,
                             1e-10, "max | |M|/|M0| - 1 | over a quarter turn"))
        out.append(check_abs(f"rolling resistance rigid rotation direction ({label})", 0.0, err,
                             omega_dt ** 2, "|M - Rot M0| / |M0| after a quarter turn, "
                             "tol (Omega dt)^2"))
    return out


# ------------------------------------------------------------------ (e) determinism
def _bed(mu_r: float = 0.1) -> Simulation:
    """A small settling bed with rolling resistance ball-ball and ball-wall, damped,
    a side wall pushed in (shear), a thin skin (rebuilds)."""
    from agridem.verify.common import R, lattice_packing

    sim = Simulation(gravity=(0.0, 0.0, -G), skin=0.02 * R)
    sim.add_material(Material("ball", 1e5, 1e5, 0.5, density=2500.0, local_damping=0.7,
                              rolling_friction=mu_r))
    lattice_packing(sim, (10, 10, 6), overlap=1e-3, speed=0.2, seed=4)
    sim.wall("x1").velocity = (-0.02, 0.0, 0.0)
    return sim


def _state_equal(a: Simulation, b: Simulation) -> int:
    """Number of differing arrays among the balls', the pairs' history (with the
    rolling moments) and the wall contacts' moments."""
    bad = sum(not np.array_equal(x, y) for x, y in zip(a.balls, b.balls))
    ha, hb = a.pair_history(), b.pair_history()
    bad += sum(not np.array_equal(ha[k], hb[k]) for k in ha)
    bad += int(not np.array_equal(a.wall_contacts.mr, b.wall_contacts.mr))
    return bad


@case("rolling resistance determinism")
def case_rolling_determinism() -> list[CaseResult]:
    """physics.md 11.11e: 1 vs 2 threads and a restart, bitwise, with mu_r = 0.1."""
    import numba

    out = []
    if numba.config.NUMBA_NUM_THREADS >= 2:
        runs = []
        for nt in (1, 2):
            with threads(nt):
                sim = _bed()
                sim.run(1000)
            runs.append(sim)
        moved = float(np.abs(runs[0].state.active.mr).max())
        out.append(check_abs("rolling resistance determinism 1 vs 2 threads", 0.0,
                             _state_equal(runs[0], runs[1]), 0.0,
                             f"differing arrays (balls, pair history, wall moments) after 1000 "
                             f"steps of 600 balls; largest |M| {moved:.3g} N m"))
        # Equal runs prove nothing if neither carried a moment (a rolling path compiled out).
        out.append(check_abs("rolling resistance determinism moments carried", 1.0,
                             float(moved > 0.0 and float(runs[1].balls.e_roll.sum()) > 0.0),
                             0.0, "1 = both the moments and the rolling slip energy non-zero"))
    a = _bed()
    a.run(800)
    b = _bed()
    b.run(400)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "restart.npz"
        b.save_checkpoint(path)
        c = Simulation.load_checkpoint(path)
    c.run(400)
    out.append(check_abs("rolling resistance determinism restart", 0.0, _state_equal(a, c), 0.0,
                         "differing arrays after 400 + 400 steps vs 800 (bitwise)"))
    out.append(check_abs("rolling resistance determinism restart energy", a.energy()["balance"],
                         c.energy()["balance"], 0.0, "energy balance identical"))
    return out
