"""Run the quick ring shear over a grid of parameter points, resumably (shared by
``rst_rate.py`` and ``rst_map.py``).

Each point is a dict of :class:`~agridem.lab.ring_shear_config.RingShearConfig` fields
on top of the quick case; its result (residual strength per pressure, envelope,
inertial numbers, times) is appended to a JSON file as soon as it finishes, keyed by
the point, so an interrupted study resumes where it stopped and a finished point is
never run twice.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path


def point_key(point: dict) -> str:
    """The canonical key of a grid point (sorted fields, repr of the values)."""
    return ",".join(f"{k}={point[k]!r}" for k in sorted(point))


def load_results(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def save_results(path: Path, results: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(results, indent=1))
    os.replace(tmp, path)


def run_point(point: dict, cache_dir: Path, workers: int) -> dict:
    """One quick ring shear at ``point``: what the studies tabulate."""
    from agridem.lab.ring_shear import quick_config, run_ring_shear

    t0 = time.perf_counter()
    res = run_ring_shear(quick_config(**point), cache_dir=cache_dir, progress=False,
                         workers=workers, threads=1)
    obs = res.observables
    return {"point": point,
            "normal_stress_pa": list(obs["normal_stress_pa"]),
            "residual_shear_stress_pa": list(obs["residual_shear_stress_pa"]),
            "residual_std_pa": [float(r.residual["std_pa"])
                                for r in res.runs],
            "phi_deg": obs["phi_deg"], "cohesion_pa": obs["cohesion_pa"], "r2": obs["r2"],
            "inertial_number_max": obs["inertial_number_max"],
            "shear_steps": [int(r.info["shear_steps"]) for r in res.runs],
            "wall_s": time.perf_counter() - t0}


def run_grid(points: list[dict], out_json: Path, cache_dir: Path, workers: int = 3,
             say=print) -> dict:
    """Run every point not yet in ``out_json``; return all results by key."""
    out_json.parent.mkdir(parents=True, exist_ok=True)
    results = load_results(out_json)
    for n, point in enumerate(points, 1):
        key = point_key(point)
        if key in results:
            continue
        r = run_point(point, cache_dir, workers)
        results[key] = r
        save_results(out_json, results)
        say(f"[{n}/{len(points)}] {key}: phi {r['phi_deg']:.2f} deg, tau "
            + " / ".join(f"{t / 1e3:.3f}" for t in r["residual_shear_stress_pa"])
            + f" kPa, I_max {r['inertial_number_max']:.2g}, {r['wall_s']:.0f} s")
    return results
