"""Generic specimen preparation steps shared by the virtual laboratory tests.

Each helper is one step of the usual PFC recipe and works on any
:class:`~agridem.engine.simulation.Simulation`, whatever the container:

* :func:`deposit` - random non-overlapping balls in a region, then cycled under
  the simulation's gravity until the deposit is at rest (paper 4.1.2, 4.2.2);
* :func:`temporary_material` - change a material for a stage and restore it,
  e.g. the low friction of the dense-packing trick (paper 4.1.2, "considerably
  low friction was assigned at first to ensure good packing");
* :func:`servo_compact` - drive a platen with the classic servo to a target
  stress and hold it until the stress is reached and the assembly is at rest;
* :func:`cycle_to_rest` - cycle until the unbalanced-force ratio is below a target;
* :class:`SpecimenCache` - prepared specimens (checkpoint + JSON info) kept on disk,
  keyed by what shapes them (:meth:`~agridem.lab.base.LabConfig.specimen_key`), so
  that every pressure, and every later run that changes only the properties
  assigned after packing, starts from the same specimen.

They raise :class:`~agridem.errors.SimulationError` with the reached state when a
stage does not converge within its step budget, rather than silently carrying on
with an unsettled specimen.
"""
from __future__ import annotations

import json
import os
import warnings
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agridem.engine.generate import random_positions
from agridem.engine.simulation import Servo, Simulation
from agridem.engine.walls import Wall
from agridem.errors import SimulationError

__all__ = ["ServoResult", "SpecimenCache", "cycle_to_rest", "deposit", "servo_compact",
           "temporary_material", "default_cache_dir", "archive_damage"]

Log = Callable[[str], None]


def cycle_to_rest(sim: Simulation, ratio: float = 1e-3, kind: str = "mean",
                  check_every: int = 200, max_steps: int = 500_000, what: str = "cycling",
                  min_steps: int = 0) -> int:
    """Cycle until ``sim.unbalanced_ratio(kind) < ratio``; returns the steps taken.

    ``min_steps`` are run first (a ratio can be small for a moment while things still
    move, e.g. right after a wall stops).
    """
    start = sim.step
    if min_steps > 0:
        sim.run(min_steps)
    if not sim.solve(ratio, kind, check_every=check_every, max_steps=max_steps):
        raise SimulationError(
            f"{what}: the {kind} unbalanced-force ratio is {sim.unbalanced_ratio(kind):.3g} "
            f"after {max_steps} steps, target {ratio:g}; raise the step budget or check the "
            "set-up (walls, damping, stiffness)")
    return sim.step - start


def deposit(sim: Simulation, region, radius, material: str, count: int | None = None,
            packing_fraction: float | None = None, *, ratio: float = 1e-3,
            check_every: int = 500, max_steps: int = 2_000_000) -> np.ndarray:
    """Insert random balls in ``region`` and let them settle under gravity.

    ``radius`` is a value or a ``(r_min, r_max)`` range; give ``count`` or the
    insertion ``packing_fraction`` (below 0.38: random insertion jams above). The
    balls avoid those already present. Cycles until the mean unbalanced-force ratio is
    below ``ratio`` (the paper's 1e-3). Returns the new ball ids.
    """
    if not np.any(sim.gravity):
        raise SimulationError("deposit needs gravity; set Simulation(gravity=...) or place "
                              "the balls and compact them with servo_compact")
    b = sim.balls
    pos, rad = random_positions(sim.rng, region, radius, count, packing_fraction,
                                b.pos if sim.n_balls else None,
                                b.radius if sim.n_balls else None)
    ids = sim.add_balls(pos, rad, material)
    cycle_to_rest(sim, ratio, "mean", check_every, max_steps, what="deposition")
    return ids


@contextmanager
def temporary_material(sim: Simulation, name: str, **changes) -> Iterator[None]:
    """Apply ``changes`` to material ``name`` inside the block, restore them after it."""
    m = sim.materials[sim.material_index(name)]
    old = {k: getattr(m, k) for k in changes}
    sim.update_material(name, **changes)
    try:
        yield
    finally:
        sim.update_material(name, **old)


@dataclass
class ServoResult:
    """State at the end of :func:`servo_compact`."""

    servo: Servo
    stress: float  # Pa, measured (compression positive)
    steps: int
    ratio: float


def servo_compact(sim: Simulation, wall: str | Wall, stress: float, area: float, normal, *,
                  tolerance: float = 0.02, ratio: float = 1e-3, gain: float = 0.5,
                  max_speed: float = 0.1, check_every: int = 200,
                  max_steps: int = 1_000_000, keep_servo: bool = True,
                  average_over: int = 1) -> ServoResult:
    """Servo ``wall`` to the compressive ``stress`` until stress and assembly are steady.

    Converged when the measured stress (averaged over ``average_over`` checks, which
    smooths the servo's small oscillation) is within ``tolerance`` of the target and the
    mean unbalanced-force ratio is below ``ratio``. ``normal`` points from the wall into
    the specimen. With ``keep_servo=False`` the servo is switched off (wall stopped)
    before returning.
    """
    servo = sim.servo(wall, stress, area, normal, gain=gain, max_speed=max_speed)
    start = sim.step
    recent: list[float] = []
    while sim.step - start < max_steps:
        sim.run(check_every)
        recent = (recent + [servo.stress])[-max(average_over, 1):]
        s = float(np.mean(recent))
        if abs(s - stress) <= tolerance * abs(stress) and sim.unbalanced_ratio("mean") < ratio:
            break
    else:
        raise SimulationError(
            f"servo on wall '{servo.wall.name}': stress {servo.stress:.4g} Pa (target "
            f"{stress:.4g} Pa), unbalanced ratio {sim.unbalanced_ratio('mean'):.3g} after "
            f"{max_steps} steps; raise max_speed or the step budget")
    if not keep_servo:
        servo.disable()
    return ServoResult(servo, servo.stress, sim.step - start, sim.unbalanced_ratio("mean"))


# ---------------------------------------------------------------------------- cache
def default_cache_dir(cache_dir=None) -> Path:
    """``cache_dir``, else ``$AGRIDEM_CACHE/specimens``, else ``~/.cache/agridem/specimens``."""
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("AGRIDEM_CACHE")
    if env:
        return Path(env) / "specimens"
    return Path.home() / ".cache" / "agridem" / "specimens"


class SpecimenCache:
    """Prepared specimens on disk: ``<prefix>_<specimen hash>.npz`` and its ``.json`` info.

    The checkpoint is written first and the info last, both atomically (a temporary
    file, then ``os.replace``), so a specimen whose info exists is complete.
    :meth:`obtain` is what a test calls: under a lock per specimen (``fcntl.flock`` on
    ``<prefix>_<hash>.lock``, released by the system when its holder dies) it reads
    the cached specimen or prepares and stores it, so that when several processes
    want the same specimen at once one prepares it and the others wait and read it.
    A cached specimen that cannot be read (a truncated or damaged file, another
    specimen's info) is reported in one line and prepared again.
    """

    def __init__(self, directory=None, prefix: str = "specimen"):
        self.directory = default_cache_dir(directory)
        self.prefix = prefix

    def path(self, config) -> Path:
        return self.directory / f"{self.prefix}_{config.specimen_hash()}.npz"

    def check(self, config) -> str | None:
        """Why the cached specimen of ``config`` cannot be used (None: it can; a missing
        one is ``"missing"``)."""
        path = self.path(config)
        meta = path.with_suffix(".json")
        if not (path.is_file() and meta.is_file()):
            return "missing"
        try:
            info = json.loads(meta.read_text())
        except (OSError, ValueError) as exc:
            return f"its info {meta.name} cannot be read ({type(exc).__name__})"
        key = info.get("specimen_key") if isinstance(info, dict) else None
        if key is not None and _canonical(key) != _canonical(config.specimen_key()):
            return f"its info {meta.name} describes another specimen"
        return archive_damage(path, "meta.npy")

    def lookup(self, config, log: Log | None = None) -> tuple[Path, dict] | None:
        """``(checkpoint, info)`` of a complete, readable cached specimen, else None
        (an unreadable one is reported through ``log``, or as a warning)."""
        reason = self.check(config)
        if reason is not None:
            if reason != "missing":
                msg = (f"warning: cached specimen {self.path(config)} cannot be used: "
                       f"{reason}; preparing it again")
                if log is not None:
                    log(msg)
                else:
                    warnings.warn(msg, RuntimeWarning, stacklevel=2)
            return None
        info = json.loads(self.path(config).with_suffix(".json").read_text())
        info["reused"] = True
        return self.path(config), info

    def store(self, sim: Simulation, config, info: dict) -> Path:
        """Save ``sim`` and ``info`` for ``config`` (atomically); returns the checkpoint path."""
        path = self.path(config)
        path.parent.mkdir(parents=True, exist_ok=True)
        sim.save_checkpoint(path)
        meta = path.with_suffix(".json")
        tmp = meta.with_name(f"{meta.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(info, indent=2))
        os.replace(tmp, meta)
        return path

    @contextmanager
    def locked(self, config) -> Iterator[None]:
        """Hold the lock of ``config``'s specimen for the block (waits for its holder)."""
        import fcntl

        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fh = open(self.path(config).with_suffix(".lock"), "a")
        except OSError:  # a cache one may only read: nothing is written there either
            yield
            return
        with fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def obtain(self, config, prepare: Callable[[], tuple[Simulation, dict]],
               log: Log | None = None) -> tuple[Path, dict]:
        """``(checkpoint, info)``: the cached specimen, or ``prepare()``'s, stored.

        ``prepare`` returns the prepared simulation and its info; it runs in one
        process at a time per specimen, and only when no readable specimen is cached.
        """
        with self.locked(config):
            found = self.lookup(config, log)
            if found is not None:
                return found
            sim, info = prepare()
            return self.store(sim, config, info), info


def archive_damage(path, member: str = "meta.npy") -> str | None:
    """Why the ``.npz`` at ``path`` cannot be read (None: every member's CRC is right and
    ``member`` is there)."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()  # reads every member, checks its CRC
            if bad is not None:
                return f"{path.name} is damaged (member {bad})"
            if member not in z.namelist():
                return f"{path.name} has no {member}"
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        return f"{path.name} is truncated or damaged ({type(exc).__name__})"
    return None


def _canonical(value) -> str:
    """A JSON text that compares equal for the same key (tuples as lists, keys sorted)."""
    return json.dumps(value, sort_keys=True, default=str)
