"""``agridem rst``: the virtual ring shear test of the paper, end to end.

:func:`rst` is a plain typer command body; the main CLI registers it
(``app.command("rst")(rst)``). Usage::

    agridem rst --material flax --out rst_flax                  # paper size, three pressures
    agridem rst --material flax --quick --out rst_quick         # reduced case (~minutes)
    agridem rst --material wheat --mu 0.05 --pressures 25e3,50e3 --workers 2

Outputs in ``--out``: summary.json, one CSV per pressure, stress_displacement.png,
envelope.png, manifest.json (and ParaView files under vtk/ with ``--vtk``).
Bad options print one line naming the option, the value and the accepted range and
exit with code 2, before any work (the ranges are the config's,
:class:`~agridem.lab.ring_shear_config.RingShearConfig`).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from agridem.cli.options import (
    build_config,
    check_range,
    check_run_folders,
    echo_envelope_and_end,
    echo_pressure_lines,
    parse_pressures,
)
from agridem.errors import ConfigError

__all__ = ["rst", "parse_pressures", "OPTIONS"]

#: The option that sets each field of RingShearConfig (for the one-line errors).
OPTIONS = {"material": "--material", "k": "--k", "mu": "--mu", "mu_roll": "--mu-roll",
           "materials_file": "--materials",
           "pressures": "--pressures",
           "n_particles": "--particles", "diameter": "--diameter", "seed": "--seed",
           "shear_displacement": "--displacement", "residual_window": "--displacement",
           "shear_speed": "--shear-speed", "inertial_number_target": "--inertial-number",
           "bulk_density": "--bulk-density", "particle_density": "--particle-density",
           "threads": "--threads"}


def rst(
    material: str = typer.Option("flax", "--material", help="Crop residue of the paper "
                                 "(flax, canola, corn, oats, wheat): Table 6 microparameters, "
                                 "Table 1 measured angle."),
    k: Optional[float] = typer.Option(None, "--k", help="Particle stiffness kn = ks (N/m); "
                                      "default Table 6."),
    mu: Optional[float] = typer.Option(None, "--mu", help="Particle friction; default Table 6."),
    mu_roll: Optional[float] = typer.Option(None, "--mu-roll", help="Particle rolling friction "
                                            "mu_r (physics.md 11); default the material's (0: "
                                            "the paper's linear model)."),
    materials: Optional[Path] = typer.Option(None, "--materials", help="A materials file (the format of agridem/data/"
                                          "materials.toml, e.g. the materials.toml of agridem "
                                          "calibrate) over the paper's: its values replace Table 6's."),
    pressures: str = typer.Option("12.5e3,25e3,50e3", "--pressures",
                                  help="Normal stresses (Pa), comma separated."),
    particles: Optional[int] = typer.Option(None, "--particles", help="Number of spheres "
                                            "(default 9680; 1210 with --quick)."),
    diameter: Optional[float] = typer.Option(None, "--diameter", help="Sphere diameter (m); "
                                             "default 2e-3 (4e-3 with --quick)."),
    seed: int = typer.Option(1, "--seed", help="Seed of the specimen generation."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Processes (one pressure "
                                          "each); default one per pressure, at most one per core."),
    out: Path = typer.Option(Path("rst_out"), "--out", help="Output directory."),
    quick: bool = typer.Option(False, "--quick", help="Reduced case: 1,210 spheres of 4 mm, "
                               "20 mm of shear, residual over 10-20 mm."),
    displacement: Optional[float] = typer.Option(None, "--displacement",
                                                 help="Shear displacement (m); default 0.1."),
    shear_speed: Optional[float] = typer.Option(None, "--shear-speed", help="Shear speed at the "
                                                "mean radius (m/s); default from the inertial "
                                                "number target (warns above 1e-3)."),
    inertial_number: Optional[float] = typer.Option(None, "--inertial-number",
                                                    help="Target inertial number (default 9.7e-4)."),
    bulk_density: Optional[float] = typer.Option(None, "--bulk-density", help="Bulk density of "
                                                 "the deposited specimen (kg/m^3), default 220."),
    particle_density: Optional[float] = typer.Option(None, "--particle-density",
                                                     help="Particle density (kg/m^3); default "
                                                     "derived from the bulk density."),
    threads: Optional[int] = typer.Option(None, "--threads", help="numba threads per worker "
                                          "(default: cores / workers; 1 below 2,000 particles)."),
    vtk: bool = typer.Option(False, "--vtk", help="Write ParaView snapshots (out/vtk/)."),
    cache_dir: Optional[Path] = typer.Option(None, "--cache-dir", help="Where prepared specimens "
                                             "are kept (default $AGRIDEM_CACHE/specimens or "
                                             "~/.cache/agridem/specimens)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Virtual ring shear test (paper 3.1, 4.1): residual strength and friction angle."""
    from agridem.lab.ring_shear import run_ring_shear

    cfg = _config(material, k, mu, pressures, particles, diameter, seed, quick, displacement,
                  shear_speed, inertial_number, bulk_density, particle_density, threads,
                  mu_roll, materials)
    check_run_folders(workers, out, cache_dir)
    typer.echo(f"ring shear test: {cfg.material}, {cfg.n_particles} spheres of "
               f"{cfg.diameter * 1e3:g} mm, normal stresses "
               f"{', '.join(f'{p / 1e3:g}' for p in cfg.pressures)} kPa"
               + (" (quick case)" if quick else ""))
    res = run_ring_shear(cfg, out=out, workers=workers, cache_dir=cache_dir, progress=progress,
                         log=typer.echo, vtk=vtk)
    s = res.summary
    typer.echo(f"k = {s['k']:g} N/m, mu = {s['mu']:g}, mu_roll = {s['mu_roll']:g}, "
               f"particle density "
               f"{s['particle_density']:.1f} kg/m^3")
    echo_pressure_lines(s, "residual_shear_stress_pa", "residual tau")
    echo_envelope_and_end(s, out)
    if not (out / "summary.json").is_file():  # pragma: no cover - write_outputs failed silently
        raise ConfigError(f"--out = {out}: summary.json was not written")
    json.loads((out / "summary.json").read_text())


def _config(material, k, mu, pressures, particles, diameter, seed, quick, displacement,
            shear_speed, inertial_number, bulk_density, particle_density, threads,
            mu_roll=None, materials=None):
    """The validated, resolved config of the options (one-line errors naming the option)."""
    import numba

    from agridem.lab.ring_shear import QUICK, RingShearConfig, quick_config

    overrides = {"material": material, "k": k, "mu": mu, "mu_roll": mu_roll,
                 "materials_file": None if materials is None else str(materials),
                 "pressures": parse_pressures(pressures), "seed": seed}
    optional = {"n_particles": particles, "diameter": diameter,
                "shear_displacement": displacement, "shear_speed": shear_speed,
                "inertial_number_target": inertial_number, "bulk_density": bulk_density,
                "particle_density": particle_density, "threads": threads}
    overrides.update({key: v for key, v in optional.items() if v is not None})
    if threads is not None:
        check_range("--threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
    if displacement is not None:
        lo, hi = QUICK["residual_window"] if quick else (0.060, 0.100)
        if displacement < hi:
            # Keep the paper's proportions: the residual window is the last 40 %.
            lo, hi = 0.6 * displacement, displacement
        overrides["residual_window"] = (lo, hi)
    make = quick_config if quick else RingShearConfig
    return build_config(lambda: make(**overrides).resolved(), OPTIONS)
