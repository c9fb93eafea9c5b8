"""What the ring shear and the direct shear tests share after the pool.

Both shear a specimen at several normal stresses, take a stress from a window of
each curve (the ring shear's ``residual``, the direct shear's ``critical``) and fit
the Mohr-Coulomb envelope through them:

* :func:`paper_residue` and :func:`residue_microparameters`: the residue of the paper
  a config names and the ``k``, ``mu`` and measured angle it defaults to;
* :func:`window_and_servo` and :func:`job_timings`: what a pressure's job takes from
  its curve (the window's stresses, the servo's largest deviation) and its times;
* :func:`runs_and_envelope` turns the runner's per-pressure dicts into the runs,
  one curves DataFrame and the envelope (None with one pressure);
* :func:`envelope_fields`, :func:`normal_stress_fields`, :func:`inertial_fields` and
  :func:`run_fields` are the ``summary.json`` entries the two tests share;
* :func:`write_run_csvs` and :func:`finish_outputs` write what both folders hold:
  ``<test>_sigma_<p>kPa.csv``, ``<test>_profile_<p>kPa.csv``, ``envelope.png``,
  ``summary.json`` (with its ``files``) and ``manifest.json``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agridem._version import __version__
from agridem.errors import ConfigError
from agridem.lab.base import InvalidField, LabResult
from agridem.lab.runner import kpa_label, write_json

__all__ = ["check_records", "paper_residue", "residue_microparameters", "window_and_servo", "job_timings", "runs_and_envelope", "envelope_fields", "normal_stress_fields", "inertial_fields",
           "run_fields", "write_run_csvs", "finish_outputs"]


#: The crop residues of the paper (for the messages).
RESIDUES = "flax, canola, corn, oats, wheat"


@dataclass
class ShearResult(LabResult):
    """A shear test's result: its pressures' ``runs`` and the Mohr-Coulomb ``envelope``
    (None with one pressure), whose figures it reads through."""

    runs: list = field(default_factory=list)
    envelope: Any = None

    @property
    def phi_deg(self) -> float:
        return self.envelope.phi_deg

    @property
    def cohesion_pa(self) -> float:
        return self.envelope.cohesion_pa

    @property
    def r2(self) -> float:
        return self.envelope.r2

    @property
    def relative_error(self) -> float | None:
        return self.envelope.relative_error


def paper_residue(test: str, field_name: str, name: str, takes: str, materials_file=None):
    """The paper's material ``name``, a crop residue, or :class:`InvalidField` naming the field.

    ``takes`` says what takes the residue (``"the upper half takes"``); ``materials_file``:
    a user's materials file over the paper's (:func:`agridem.presets.load_paper_materials`).
    """
    from agridem.presets import get_paper_material

    try:
        pm = get_paper_material(name, materials_file)
    except ConfigError as exc:
        raise InvalidField(test, field_name, name, str(exc), choice=True) from None
    if pm.kind != "residue":
        raise InvalidField(test, field_name, name,
                           f"it is a {pm.kind}; {takes} a crop residue ({RESIDUES})",
                           choice=True)
    return pm


def residue_microparameters(cfg, pm, measured_phi_deg: float) -> dict:
    """``k``, ``mu``, ``mu_roll`` and ``measured_phi_deg``: the config's, else the residue's
    (Table 6, or the materials file's; the paper's rolling friction is 0)."""
    pick = lambda mine, theirs: float(theirs) if mine is None else mine  # noqa: E731
    return {"k": pick(cfg.k, pm.material.kn), "mu": pick(cfg.mu, pm.material.mu),
            "mu_roll": pick(cfg.mu_roll, pm.material.rolling_friction),
            "measured_phi_deg": pick(cfg.measured_phi_deg, measured_phi_deg)}


def compression_inertial_number(cfg) -> float:
    """The consolidation servo's inertial number: ``compression_inertial_number``, else
    the shearing's ``inertial_number_target``."""
    if cfg.compression_inertial_number is not None:
        return cfg.compression_inertial_number
    return cfg.inertial_number_target


def check_records(records: list[dict], stress: float, lost: str) -> None:
    """A :class:`~agridem.errors.SimulationError` when a shear curve shows that the model
    broke: non-finite stresses, or a normal stress that fell below 5 % of its target in
    the second half (``lost``: what then lost the specimen, "the top platen")."""
    from agridem.errors import SimulationError

    for r in records:
        if not (math.isfinite(r["shear_stress_pa"]) and math.isfinite(r["normal_stress_pa"])):
            raise SimulationError(
                f"the stresses became non-finite at {r['displacement_m'] * 1e3:.2f} mm of shear "
                "(the model blew up: too fast a shear, too large a timestep or stiffness)")
    tail = [r["normal_stress_pa"] for r in records[len(records) // 2:]]
    if tail and max(tail) < 0.05 * stress:
        raise SimulationError(
            f"the measured normal stress fell to {max(tail):.3g} Pa (target {stress:g} Pa): "
            f"{lost} lost the specimen (too fast a shear or particles escaped)")


def window_and_servo(records: list[dict], stress: float, window: tuple[float, float],
                     servo_from: float):
    """The window's mean stresses (``residual_strength``) and the servo's largest deviation.

    The deviation is the largest ``|sigma / stress - 1|`` of the records from the
    displacement ``servo_from`` on (nan when there are none).
    """
    from agridem.analysis.strength import residual_strength

    u = np.array([r["displacement_m"] for r in records])
    tau = np.array([r["shear_stress_pa"] for r in records])
    sig = np.array([r["normal_stress_pa"] for r in records])
    strength = residual_strength(u, tau, window, sig)
    shearing = sig[u >= servo_from]
    dev = float(np.max(np.abs(shearing / stress - 1.0))) if len(shearing) else float("nan")
    return strength, dev


def job_timings(sim, t0: float, t1: float, t2: float, c0: float) -> dict:
    """A job's wall times (whole, loading, shearing), CPU time, threads and particles."""
    import numba

    return {"wall_s": t2 - t0, "compress_wall_s": t1 - t0, "shear_wall_s": t2 - t1,
            "cpu_s": time.process_time() - c0, "threads": int(numba.get_num_threads()),
            "n_particles": sim.n_balls}


def runs_and_envelope(cfg, results: list[dict], measure: str, run_class) -> tuple[list, Any, Any]:
    """``(runs, curves, envelope)`` of the runner's dicts.

    ``measure`` names each dict's window stresses (``residual`` or ``critical``);
    ``run_class(target, curve, window stresses, info)`` makes one run; ``curves``
    holds every record, column ``normal_stress_target_pa`` telling the pressures apart.
    """
    import pandas as pd

    from agridem.analysis.envelope import mohr_coulomb_fit

    runs, frames = [], []
    for r in results:
        df = pd.DataFrame(r["records"])
        df.insert(0, "normal_stress_target_pa", r["normal_stress_target_pa"])
        frames.append(df)
        info = {k: v for k, v in r.items() if k not in ("records", measure)}
        runs.append(run_class(r["normal_stress_target_pa"], df, r[measure], info))
    curves = pd.concat(frames, ignore_index=True)
    sig = [r[measure]["normal_stress_pa"] for r in results]
    tau = [r[measure]["shear_stress_pa"] for r in results]
    envelope = mohr_coulomb_fit(sig, tau, cfg.measured_phi_deg) if len(runs) >= 2 else None
    return runs, curves, envelope


def envelope_fields(cfg, envelope) -> dict:
    """The envelope's angle, cohesion, R2 and error against the measured angle (None: no fit)."""
    e = envelope
    return {
        "phi_deg": e.phi_deg if e else None,
        "cohesion_pa": e.cohesion_pa if e else None,
        "r2": e.r2 if e else None,
        "measured_phi_deg": cfg.measured_phi_deg,
        "relative_error": e.relative_error if e else None,
        "relative_error_pct": e.relative_error_pct if e else None,
    }


def normal_stress_fields(runs, measure: str) -> dict:
    """The target normal stresses and those measured over each run's window."""
    return {
        "normal_stress_pa": [r.normal_stress_target_pa for r in runs],
        "normal_stress_measured_pa": [getattr(r, measure)["normal_stress_pa"] for r in runs],
    }


def inertial_fields(cfg, runs) -> dict:
    """The largest inertial number (of all runs, of each) and the quasi-static limit."""
    return {
        "inertial_number_max": max(r.info["inertial_number_max"] for r in runs),
        "inertial_number_per_run": [r.info["inertial_number_max"] for r in runs],
        "inertial_number_limit": cfg.inertial_number_limit,
    }


def run_fields(cfg, runs, workers: int, threads: int) -> dict:
    """How the test ran: processes, threads, seed, version and every run's warnings."""
    return {
        "workers": workers,
        "threads_per_worker": threads,
        "seed": cfg.seed,
        "version": __version__,
        "warnings": [w for r in runs for w in r.info.get("warnings", [])],
    }


def write_run_csvs(out: Path, runs, test: str, columns: list[str]) -> list[str]:
    """``<test>_sigma_<p>kPa.csv`` (``columns``) and ``<test>_profile_<p>kPa.csv`` per run.

    Creates ``out``; returns the names written.
    """
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    files = []
    for r in runs:
        label = kpa_label(r.normal_stress_target_pa)
        name = f"{test}_sigma_{label}kPa.csv"
        r.curve[columns].to_csv(out / name, index=False, float_format="%.6g")
        files.append(name)
        prof = r.info.get("profile") or {}
        if prof:
            pname = f"{test}_profile_{label}kPa.csv"
            pd.DataFrame(prof).to_csv(out / pname, index=False, float_format="%.6g")
            files.append(pname)
    return files


def finish_outputs(result, out: Path, files: list[str], test: str, envelope_title: str,
                   extra: dict) -> None:
    """envelope.png (with a fit), summary.json (listing ``files``), manifest.json.

    The partial results (``partial_<p>kPa.json``) are superseded by summary.json and
    removed; ``extra`` goes into the manifest besides the workers.
    """
    from agridem.analysis.plots import plot_envelope
    from agridem.io.manifest import write_manifest

    cfg = result.config
    if result.envelope is not None:
        plot_envelope(result.envelope, out / "envelope.png", title=envelope_title)
        files.append("envelope.png")
    if cfg.snapshots and (out / "vtk").is_dir():
        files.append("vtk/")
    summary = dict(result.summary)
    summary["files"] = files + ["manifest.json"]
    write_json(out / "summary.json", summary)
    for p in out.glob("partial_*kPa.json"):
        p.unlink()
    write_manifest(out / "manifest.json", command=test, config=cfg.to_dict(), seed=cfg.seed,
                   wall_s=result.summary["wall_s"],
                   threads=result.summary["threads_per_worker"],
                   extra={"workers": result.summary["workers"], **extra})
