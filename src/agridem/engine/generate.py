"""Particle generation: seeded random non-overlapping insertion and lattices.

Regions are small dataclasses that can draw uniform points and test membership
(a ball must lie wholly inside). Random insertion is random sequential
addition: candidate centres are drawn from the region, in batches, and kept if
they overlap neither kept balls nor the balls already in the simulation (a hash
grid makes each test O(1)). The candidate stream comes from the simulation's
seeded generator, so a seed fixes the specimen.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from agridem.engine.ordering import morton_order
from agridem.errors import ConfigError


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def volume(self) -> float:
        return float(np.prod(np.subtract(self.hi, self.lo)))

    def bounds(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.lo, float) + margin, np.asarray(self.hi, float) - margin

    def sample(self, rng, n: int, margin: float) -> np.ndarray:
        lo = np.asarray(self.lo) + margin
        hi = np.asarray(self.hi) - margin
        if np.any(hi <= lo):
            raise ConfigError(f"region {self} is too small for balls of radius {margin} m")
        return lo + rng.random((n, 3)) * (hi - lo)


@dataclass(frozen=True)
class Annulus:
    """Vertical annulus (a cylinder when ``r_inner`` = 0) about (cx, cy) between z0 and z1."""

    center: tuple[float, float]
    r_inner: float
    r_outer: float
    z0: float
    z1: float

    def volume(self) -> float:
        return math.pi * (self.r_outer ** 2 - self.r_inner ** 2) * (self.z1 - self.z0)

    def bounds(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        ro = self.r_outer - margin
        return (np.array([self.center[0] - ro, self.center[1] - ro, self.z0 + margin]),
                np.array([self.center[0] + ro, self.center[1] + ro, self.z1 - margin]))

    def sample(self, rng, n: int, margin: float) -> np.ndarray:
        ri = self.r_inner + margin if self.r_inner > 0 else 0.0
        ro = self.r_outer - margin
        z0, z1 = self.z0 + margin, self.z1 - margin
        if ro <= ri or z1 <= z0:
            raise ConfigError(f"region {self} is too small for balls of radius {margin} m")
        u = rng.random((n, 3))
        r = np.sqrt(ri ** 2 + u[:, 0] * (ro ** 2 - ri ** 2))  # uniform in area
        t = 2.0 * math.pi * u[:, 1]
        return np.column_stack([self.center[0] + r * np.cos(t), self.center[1] + r * np.sin(t),
                                z0 + u[:, 2] * (z1 - z0)])


def Cylinder(center: tuple[float, float], radius: float, z0: float, z1: float) -> Annulus:
    """A vertical cylindrical region."""
    return Annulus(center, 0.0, radius, z0, z1)


@njit(cache=True)
def _accept(cand, rad_c, fixed_pos, fixed_rad, cell, lo, dims, head, nxt, out, out_r, count,
            target):
    """Sequentially accept non-overlapping candidates into ``out`` (hash grid)."""
    nfix = fixed_pos.shape[0]
    for c in range(cand.shape[0]):
        if count >= target:
            break
        x, y, z, r = cand[c, 0], cand[c, 1], cand[c, 2], rad_c[c]
        ix = min(max(int((x - lo[0]) / cell), 0), dims[0] - 1)
        iy = min(max(int((y - lo[1]) / cell), 0), dims[1] - 1)
        iz = min(max(int((z - lo[2]) / cell), 0), dims[2] - 1)
        ok = True
        for zz in range(max(iz - 1, 0), min(iz + 2, dims[2])):
            for yy in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                for xx in range(max(ix - 1, 0), min(ix + 2, dims[0])):
                    q = head[(zz * dims[1] + yy) * dims[0] + xx]
                    while q >= 0 and ok:
                        if q < nfix:
                            px, py, pz, pr = (fixed_pos[q, 0], fixed_pos[q, 1], fixed_pos[q, 2],
                                              fixed_rad[q])
                        else:
                            k = q - nfix
                            px, py, pz, pr = out[k, 0], out[k, 1], out[k, 2], out_r[k]
                        d2 = (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2
                        if d2 < (r + pr) ** 2:
                            ok = False
                        q = nxt[q]
        if ok:
            out[count, 0] = x
            out[count, 1] = y
            out[count, 2] = z
            out_r[count] = r
            slot = (iz * dims[1] + iy) * dims[0] + ix
            q = nfix + count
            nxt[q] = head[slot]
            head[slot] = q
            count += 1
    return count


def random_positions(rng, region, radius, count: int | None = None,
                     packing_fraction: float | None = None, existing_pos=None,
                     existing_radius=None, max_attempts: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Random non-overlapping balls in ``region``.

    ``radius`` is a value or a ``(r_min, r_max)`` range (uniform). Give ``count``
    or ``packing_fraction`` (solid volume / region volume). Raises ConfigError
    if the target cannot be reached within ``max_attempts`` candidates per ball
    (random sequential addition jams near a packing fraction of 0.38).
    The balls come in spatial (Morton) order, not insertion order: the engine
    runs much faster when neighbours have nearby numbers (``engine.ordering``).
    """
    rmin, rmax = (float(radius), float(radius)) if np.isscalar(radius) else map(float, radius)
    if not 0 < rmin <= rmax:
        raise ConfigError(f"radius = {radius} must be > 0 m (and r_min <= r_max)")
    if (count is None) == (packing_fraction is None):
        raise ConfigError("give exactly one of count or packing_fraction")
    if packing_fraction is not None:
        if not 0 < packing_fraction < 0.38:
            raise ConfigError(f"packing_fraction = {packing_fraction} must be in (0, 0.38) for "
                              "random insertion; deposit under gravity for denser packings")
        # E[r^3] of a uniform radius on [rmin, rmax].
        mean_r3 = rmin ** 3 if rmax == rmin else (rmax ** 4 - rmin ** 4) / (4 * (rmax - rmin))
        mean_v = 4 / 3 * math.pi * mean_r3
        count = int(round(packing_fraction * region.volume() / mean_v))
    if count < 0:
        raise ConfigError(f"count = {count} must be >= 0")
    fixed_pos = np.zeros((0, 3)) if existing_pos is None else np.asarray(existing_pos, float)
    fixed_rad = np.zeros(0) if existing_radius is None else np.asarray(existing_radius, float)
    cell = 2.0 * max(rmax, float(fixed_rad.max()) if len(fixed_rad) else rmax)
    lo, hi = region.bounds()
    if len(fixed_pos):
        lo = np.minimum(lo, fixed_pos.min(axis=0))
        hi = np.maximum(hi, fixed_pos.max(axis=0))
    lo = lo - cell
    hi = hi + cell
    dims = np.maximum(1, ((hi - lo) / cell).astype(np.int64) + 1)
    while np.prod(dims) > 50_000_000:
        cell *= 2
        dims = np.maximum(1, ((hi - lo) / cell).astype(np.int64) + 1)
    head = -np.ones(int(np.prod(dims)), np.int64)
    nxt = -np.ones(len(fixed_pos) + count, np.int64)
    for q in range(len(fixed_pos)):
        # Existing balls go in first (reverse order keeps lists deterministic).
        ix, iy, iz = np.clip(((fixed_pos[q] - lo) / cell).astype(np.int64), 0, dims - 1)
        slot = (iz * dims[1] + iy) * dims[0] + ix
        nxt[q] = head[slot]
        head[slot] = q
    out = np.zeros((count, 3))
    out_r = np.zeros(count)
    n = 0
    attempts = 0
    while n < count:
        batch = max(1024, 2 * (count - n))
        cand = region.sample(rng, batch, rmax)
        rad = rmin + (rmax - rmin) * rng.random(batch) if rmax > rmin else np.full(batch, rmin)
        n = _accept(cand, rad, fixed_pos, fixed_rad, cell, lo, dims, head, nxt, out, out_r, n,
                    count)
        attempts += batch
        if attempts > max_attempts * max(count, 1):
            raise ConfigError(f"random insertion placed {n} of {count} balls in {region}: "
                              "the region is too full; enlarge it or insert fewer balls")
    order = morton_order(out, 2.0 * rmax)
    return out[order], out_r[order]


def lattice_positions(region, radius: float, spacing: float | None = None) -> np.ndarray:
    """Cubic lattice of ball centres (spacing default 2 x radius) that fit in ``region``."""
    a = 2.0 * radius if spacing is None else float(spacing)
    if not a >= 2 * radius:
        raise ConfigError(f"spacing = {spacing} must be >= 2 x radius = {2 * radius} m")
    lo, hi = region.bounds(radius)
    axes = [np.arange(lo[d], hi[d] + 1e-12, a) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return grid[_inside(region, grid, radius)]


def _inside(region, p: np.ndarray, r: float) -> np.ndarray:
    if isinstance(region, Box):
        return np.all((p >= np.asarray(region.lo) + r) & (p <= np.asarray(region.hi) - r), axis=1)
    rho = np.hypot(p[:, 0] - region.center[0], p[:, 1] - region.center[1])
    ok = (rho <= region.r_outer - r) & (p[:, 2] >= region.z0 + r) & (p[:, 2] <= region.z1 - r)
    if region.r_inner > 0:
        ok &= rho >= region.r_inner + r
    return ok


def add_random_balls(sim, region, radius, material: str, count: int | None = None,
                     packing_fraction: float | None = None) -> np.ndarray:
    """Insert random non-overlapping balls into ``sim`` (avoiding its existing balls)."""
    b = sim.balls
    pos, rad = random_positions(sim.rng, region, radius, count, packing_fraction,
                                b.pos if sim.n_balls else None,
                                b.radius if sim.n_balls else None)
    return sim.add_balls(pos, rad, material)
