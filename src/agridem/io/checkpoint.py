"""Checkpoint and restart of a complete simulation state.

Format (version ``FORMAT_VERSION``): one ``.npz`` archive holding every array of
the four state containers (prefixed ``balls.``, ``pairs.``, ``wallc.``,
``walls.``), the material-pair table, and a JSON document ``meta`` with the
scalars (step, time, dt, skin, ledger), the materials, pair overrides, wall
names and geometry specs, and servo settings. Because the arrays are stored as
they are, including the candidate-list order, the positions at the last build
and the contact history, a restored run continues bitwise identically.
Callbacks are code, not state: re-attach them after loading.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from agridem._version import __version__
from agridem.engine import arrays as A
from agridem.engine.materials import Material
from agridem.engine.neighbor import active_from_pairs
from agridem.engine.walls import Wall, WallSpec
from agridem.errors import ConfigError

# 2: ball-ball pairs keep one load record (force, n x force, arms)
# 3: slip and dashpot energies of ball-ball contacts are kept per ball (end1), not per pair
# 4: no end2 index (``pairs.col_ptr``, ``pairs.col_idx``): it is rebuilt with the active
#    list, which keeps the loads; ``pairs.load`` holds them one record per pair
# 5: no ``pairs.pi``: a pair's end1 is its row (``pairs.row_ptr``)
FORMAT_VERSION = 5
MAGIC = "agridem-checkpoint"

_CONTAINERS = (("balls", A.Balls), ("pairs", A.Pairs), ("wallc", A.WallContacts),
               ("walls", A.Walls))
_ATTR = {"balls": "balls", "pairs": "pairs", "wallc": "wall_contacts", "walls": "walls"}


def save_checkpoint(sim, path) -> None:
    """Write ``sim`` to ``path`` atomically (a crash never leaves half a file)."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {"props": sim.props}
    for prefix, cls in _CONTAINERS:
        obj = getattr(sim, _ATTR[prefix])
        for name in cls._fields:
            arrays[f"{prefix}.{name}"] = getattr(obj, name)
    # The loads and the contact history are kept per active slot in memory and stored
    # per pair (the file layout of format 5, whatever the slots are at the moment).
    arrays["pairs.load"] = sim.pair_loads()
    for name, values in A.pair_history(sim.pairs, sim._loads()).items():
        arrays[f"pairs.{name}"] = values
    for k, spec in enumerate(sim.wall_specs):
        for field in ("piece_types", "geometry", "vertex_ids", "key_points", "center",
                      "mesh_vertices", "mesh_triangles"):
            value = getattr(spec, field)
            if value is not None:
                arrays[f"spec{k}.{field}"] = value
    meta = {
        "magic": MAGIC, "format_version": FORMAT_VERSION, "agridem_version": __version__,
        "step": sim.step, "time": sim.time, "dt": sim.dt, "fixed_dt": sim.fixed_dt,
        "skin": sim.skin, "active_skin": sim.active_skin, "safety_factor": sim.safety_factor,
        "dt_interval": sim.dt_interval,
        "convention": sim.convention, "density_scale": sim.density_scale, "seed": sim.seed,
        "gravity": sim.gravity.tolist(), "domain": sim.domain, "uses_bonds": sim.uses_bonds,
        "needs_build": sim._needs_build, "wall_disp": float(sim._wall_disp[0]),
        "n_builds": getattr(sim, "n_builds", 0),
        "rng_state": sim.rng.bit_generator.state,
        "ledger": dataclasses.asdict(sim.ledger),
        "materials": [dataclasses.asdict(m) for m in sim.materials],
        "pair_overrides": [[list(k), v] for k, v in sim.pair_overrides.items()],
        "walls": [{"name": s.name, "two_sided": s.two_sided} for s in sim.wall_specs],
        "servos": [{"wall": name, "target_stress": s.target_stress, "area": s.area,
                    "normal": s.normal.tolist(), "gain": s.gain, "max_speed": s.max_speed}
                   for name, s in sim.servos.items()],
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, path)


def _upgrade_pairs_v1(arrays: dict) -> None:
    """Format 1 stored the pair force and arms as separate arrays; build the load record."""
    force = arrays.pop("pairs.force")
    arm = arrays.pop("pairs.arm")
    load = np.zeros((force.shape[0], 8))
    load[:, 0:3] = force
    load[:, 3:6] = np.cross(arrays["pairs.nold"], force)
    load[:, 6:8] = arm
    arrays["pairs.load"] = load


def _upgrade_pairs_v2(arrays: dict) -> None:
    """Format 2 kept the ball-ball slip and dashpot energies per pair; sum them per end1."""
    n = arrays["balls.radius"].shape[0]
    pi = A.row_owners(arrays["pairs.row_ptr"])
    for name in ("e_slip", "e_dash"):
        arrays[f"balls.{name}"] = np.bincount(pi, weights=arrays.pop(f"pairs.{name}"),
                                              minlength=n)



def load_checkpoint(path):
    """Rebuild a :class:`~agridem.engine.simulation.Simulation` from a checkpoint."""
    from agridem.engine.simulation import Ledger, Servo, Simulation

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint = {str(path)!r} does not exist")
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(bytes(data["meta"]).decode())
        if meta.get("magic") != MAGIC:
            raise ConfigError(f"checkpoint = {str(path)!r} is not an agridem checkpoint")
        if meta["format_version"] > FORMAT_VERSION:
            raise ConfigError(f"checkpoint format {meta['format_version']} is newer than this "
                              f"agridem supports ({FORMAT_VERSION}); upgrade agridem")
        sim = Simulation(gravity=meta["gravity"], dt=meta["fixed_dt"], skin=meta["skin"],
                         active_skin=meta.get("active_skin"),
                         safety_factor=meta["safety_factor"], dt_interval=meta["dt_interval"],
                         convention=meta["convention"], density_scale=meta["density_scale"],
                         seed=meta["seed"], domain=meta["domain"])
        for m in meta["materials"]:
            sim.materials.append(Material(**m))
            sim.material_names.append(m["name"])
        sim.pair_overrides = {tuple(k): v for k, v in meta["pair_overrides"]}
        sim.props = data["props"].copy()
        arrays = {name: data[name] for name in data.files}
        if meta["format_version"] < 2:
            _upgrade_pairs_v1(arrays)
        if meta["format_version"] < 3:
            _upgrade_pairs_v2(arrays)
        for prefix, cls in _CONTAINERS:
            setattr(sim, _ATTR[prefix],
                    cls(*[arrays[f"{prefix}.{name}"].copy() for name in cls._fields]))
        sim._active = active_from_pairs(sim.pairs, arrays["pairs.load"],
                                        {name: arrays[f"pairs.{name}"] for name in A.HISTORY})
        for k, w in enumerate(meta["walls"]):
            get = lambda f: data[f"spec{k}.{f}"].copy() if f"spec{k}.{f}" in data else None  # noqa: E731
            spec = WallSpec(w["name"], get("piece_types"), get("geometry"), get("vertex_ids"),
                            get("key_points"), get("center"), w["two_sided"],
                            get("mesh_vertices"), get("mesh_triangles"))
            sim.wall_specs.append(spec)
            sim.wall_list.append(Wall(sim, k, w["name"]))
    sim.step = meta["step"]
    sim.time = meta["time"]
    sim.dt = meta["dt"]
    sim.uses_bonds = meta["uses_bonds"]
    sim._needs_build = meta["needs_build"]
    sim._wall_disp[0] = meta["wall_disp"]
    sim.n_builds = meta["n_builds"]
    sim.rng.bit_generator.state = meta["rng_state"]
    sim.ledger = Ledger(**meta["ledger"])
    from agridem.engine.kernels import chunk_buffer

    sim._chunk = chunk_buffer(sim.n_balls)
    for s in meta["servos"]:
        wall = sim.wall(s["wall"])
        on = bool(sim.walls.servo_on[wall.index])
        sim.servos[s["wall"]] = Servo(sim, wall, s["target_stress"], s["area"],
                                      np.array(s["normal"]), s["gain"], s["max_speed"])
        sim.walls.servo_on[wall.index] = on
    return sim
