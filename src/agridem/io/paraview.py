"""A writer operation: ParaView snapshots of a simulation on a trigger.

``ParaViewOutput(sim, "out/vtk").attach(every=1000)`` writes, on every 1000th
step, the balls (radius, velocity, spin, force, material), the walls as
triangle meshes (with each wall's force), and the intact parallel bonds as
lines carrying their normal force.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from agridem.io.vtk import VTKWriter


class ParaViewOutput:
    def __init__(self, sim, directory, prefix: str = "agridem"):
        self.sim = sim
        self.writer = VTKWriter(Path(directory), prefix)

    def attach(self, every: int):
        """Register on the simulation's callbacks; returns the callback handle."""
        return self.sim.every(every, lambda s: self.write(), name="paraview")

    def write(self) -> None:
        s = self.sim
        b = s.balls
        self.writer.write_particles(
            s.step, s.time, b.pos, b.radius,
            {"velocity": b.vel, "spin": b.spin, "force": b.force,
             "material_id": b.material.astype(np.int32)})
        if s.wall_list:
            meshes = [w.surface_mesh() for w in s.wall_list]
            self.writer.write_walls(s.step, s.time, meshes,
                                    wall_data={"wall_force": s.walls.force.copy()})
        if s.uses_bonds:
            points, segments, normal_force = s.bond_lines()
            self.writer.write_lines(s.step, s.time, "bonds", points, segments,
                                    {"bond_normal_force": normal_force})
