"""The direct shear test's vessel: a circular split box (paper 4.2.1).

Four walls as in the paper, plus what the model needs to keep the particles in:

* **lower cylinder** (``lower``, analytic, friction 0): the lower half, from the
  bottom of the box up to the shear plane ``z = 0``; moves with the lower half;
* **upper cylinder** as two half-cylinder triangle meshes (friction 0):
  ``upper_right`` (``x > 0``, the side the lower half moves towards) and
  ``upper_left``. The paper measures "the total horizontal force applied on the
  right half of the upper cylindrical wall" (4.2.4); with the half as its own wall
  the engine reports that force directly (``sim.wall("upper_right").force``). The
  engine's analytic cylinder has no angular range, so the halves are meshes
  (``segments_per_half`` facets around, rows about two diameters high);
* **bottom disk** (``bottom``) and **top disk** (``top``): the covers, friction 1
  (the serrations and roughness of the real covers, paper 4.2.1); the bottom disk
  compresses the soil (servo, moving up) and then moves with the lower half, the
  top disk compresses the residue (servo, moving down) and stays servo-controlled;
* **separator** (``separator`` and ``separator_top``, the two faces of a thin plate
  at the shear plane): keeps soil and residue apart until both are compressed
  (paper 4.2.2), then moved away;
* **lips** (``lip_lower``, ``lip_upper``): thin annuli at the shear plane from the
  box radius outwards, ``lip_lower`` facing up and moving with the lower half,
  ``lip_upper`` facing down and fixed with the upper half. They are the walls'
  thickness of a real box: as the lower half moves by ``u`` the halves overlap
  only over a lens, and the particles above (left) or below (right) the opened
  crescent would otherwise leave the box. No particle can leave (counted:
  :func:`escaped_particles`).

Geometry: axis = z through the origin at the start, shear plane ``z = 0``, shear
direction ``+x``. Every wall's ``center`` is on the axis of its half.
"""
from __future__ import annotations

import math

import numpy as np

from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation

__all__ = ["SOIL", "RESIDUE", "COVER", "SIDE", "LOWER_WALLS", "half_cylinder_mesh",
           "box_materials", "build_box", "add_separator", "remove_separator", "add_top_disk",
           "box_walls", "escaped_particles"]

SOIL = "soil"
RESIDUE = "residue"
COVER = "cover"
SIDE = "side"

#: The walls that move with the lower half while shearing.
LOWER_WALLS = ("lower", "bottom", "lip_lower")


def half_cylinder_mesh(radius: float, z0: float, z1: float, theta0: float, segments: int,
                       rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of half a cylinder (inner side active), from angle ``theta0``.

    ``segments`` facets around the half, ``rows`` facets up; facet normals point to
    the axis (the engine's rule: normals point to the ball side).
    """
    th = theta0 + np.linspace(0.0, math.pi, segments + 1)
    zs = np.linspace(z0, z1, rows + 1)
    tt, zz = np.meshgrid(th, zs, indexing="ij")
    verts = np.column_stack([radius * np.cos(tt).ravel(), radius * np.sin(tt).ravel(),
                             zz.ravel()])
    tris = []
    for i in range(segments):
        for j in range(rows):
            a = i * (rows + 1) + j
            b = (i + 1) * (rows + 1) + j
            # (a, a+1, b): counter-clockwise seen from the axis, so the normal points inwards.
            tris.append([a, a + 1, b])
            tris.append([b, a + 1, b + 1])
    return verts, np.asarray(tris, dtype=np.int64)


def box_materials(cfg, soil: Material, residue_density: float) -> list[Material]:
    """Soil (deposition friction, no rolling friction), residue (deposition stiffness) and
    the wall materials.

    The walls carry the residue's deposition stiffness; :func:`assign` in the
    procedure sets the test values. Friction 1 on the covers, 0 on the cylinders.
    """
    k = float(cfg.deposit_stiffness)
    return [
        soil.replace(name=SOIL, mu=cfg.deposit_friction, rolling_friction=0.0,
                     local_damping=cfg.local_damping),
        Material(RESIDUE, kn=k, ks=k, mu=cfg.deposit_friction, density=residue_density,
                 local_damping=cfg.local_damping),
        Material(COVER, kn=k, ks=k, mu=cfg.cover_friction),
        Material(SIDE, kn=k, ks=k, mu=cfg.side_friction),
    ]


def build_box(sim: Simulation, cfg, z_bottom: float, z_top: float) -> dict:
    """The two cylinders, the bottom disk (at ``z_bottom``) and the two lips.

    The upper half reaches to ``z_top`` (high enough for the loose residue cloud:
    above the residue the halves act as the box's collar). Returns the walls by name.
    """
    r = cfg.radius
    d = cfg.diameter
    walls = {
        "lower": sim.add_cylinder("lower", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), r, z_bottom - d,
                                  0.0, SIDE, inner=True),
        "bottom": sim.add_disk("bottom", (0.0, 0.0, z_bottom), (0.0, 0.0, 1.0), r, COVER),
    }
    rows = max(1, int(math.ceil(z_top / (2.0 * d))))
    for name, theta0 in (("upper_right", -0.5 * math.pi), ("upper_left", 0.5 * math.pi)):
        v, t = half_cylinder_mesh(r, 0.0, z_top, theta0, cfg.segments_per_half, rows)
        walls[name] = sim.add_mesh(name, v, t, SIDE, center=(0.0, 0.0, 0.0))
    outer = r + cfg.lip
    walls["lip_lower"] = sim.add_disk("lip_lower", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), outer,
                                      SIDE, inner_radius=r)
    walls["lip_upper"] = sim.add_disk("lip_upper", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), outer,
                                      SIDE, inner_radius=r)
    # Paper 4.2.1: friction 1 on the covers, applied to the particle-cover contacts
    # directly (the minimum rule of inheritance would give the particle's own mu).
    for mat in (SOIL, RESIDUE):
        sim.set_pair_properties(mat, COVER, mu=cfg.cover_friction)
    return walls


def add_separator(sim: Simulation, cfg) -> tuple:
    """The separator at the shear plane: a plate of thickness ``cfg.separator`` (default 0).

    Two one-sided disks of the box's radius: ``separator`` at ``z = 0`` facing down
    (the soil is pressed against it) and ``separator_top`` at ``z = t`` facing up (the
    residue rests on it). Particles on the two faces overlap the plate under load and
    so may touch each other through it; the procedure switches the soil-residue
    contacts off while the plate is in (``direct_shear.set_interface``). A plate of
    finite thickness avoids that but unloads the soil when it is removed (the residue
    falls by ``t``), which breaks the bonds.
    """
    t = cfg.separator
    return (sim.add_disk("separator", (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), cfg.radius, SIDE),
            sim.add_disk("separator_top", (0.0, 0.0, t), (0.0, 0.0, 1.0), cfg.radius, SIDE))


def remove_separator(sim: Simulation, cfg) -> None:
    """Take the separator out: moved far below the box, where nothing touches it."""
    for name in ("separator", "separator_top"):
        sim.wall(name).translate((0.0, 0.0, -20.0 * cfg.radius))


def add_top_disk(sim: Simulation, cfg, z: float):
    """The top cover at height ``z``, facing down."""
    return sim.add_disk("top", (0.0, 0.0, z), (0.0, 0.0, -1.0), cfg.radius, COVER)


def box_walls(sim: Simulation) -> dict:
    """The box's walls by name (the separator included while it exists)."""
    return {w.name: w for w in sim.wall_list}


def escaped_particles(sim: Simulation, cfg, tolerance: float = 0.0) -> int:
    """Particles outside the box: beyond the radius of the half they are in, or beyond a cover.

    A centre below the shear plane is measured from the lower half's axis (which has
    moved with it), above it from the upper half's axis; a centre below the bottom
    disk or above the top disk has left too.
    """
    pos = sim.balls.pos
    lower = sim.wall("lower").center
    rl = np.hypot(pos[:, 0] - lower[0], pos[:, 1] - lower[1])
    ru = np.hypot(pos[:, 0], pos[:, 1])
    below = pos[:, 2] < 0.0
    out = np.where(below, rl, ru) > cfg.radius + tolerance
    out |= pos[:, 2] < float(sim.wall("bottom").center[2])
    names = {w.name for w in sim.wall_list}
    if "top" in names:
        out |= pos[:, 2] > float(sim.wall("top").center[2])
    return int(out.sum())
