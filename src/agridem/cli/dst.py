"""``agridem dst``: the virtual direct shear test of the paper (residue on bonded soil).

:func:`dst` is a plain typer command body; the main CLI registers it. Usage::

    agridem dst --residue flax --out dst_flax                  # paper size, three pressures
    agridem dst --residue flax --quick --out dst_quick         # reduced case
    agridem dst --residue wheat --k 2e4 --mu 0.1 --pressures 25e3,40e3 --workers 2

Outputs in ``--out``: summary.json, one CSV and one shear profile per pressure,
stress_strain.png, envelope.png, manifest.json (ParaView files under vtk/ with
``--vtk``). Bad options print one line naming the option, the value and the accepted
range and exit with code 2, before any work (the ranges are the config's,
:class:`~agridem.lab.direct_shear_config.DirectShearConfig`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from agridem.cli.options import (
    build_config,
    check_run_folders,
    echo_envelope_and_end,
    echo_pressure_lines,
    parse_pressures,
)

__all__ = ["dst", "OPTIONS"]

#: The option that sets each field of DirectShearConfig (for the one-line errors).
OPTIONS = {"residue": "--residue", "soil": "--soil", "k": "--k", "mu": "--mu",
           "mu_roll": "--mu-roll", "soil_mu_roll": "--soil-mu-roll",
           "materials_file": "--materials",
           "pressures": "--pressures", "shear_strain": "--strain", "n_soil": "--particles-soil",
           "n_residue": "--particles-residue", "seed": "--seed", "threads": "--threads",
           "shear_speed": "--shear-speed"}


def dst(
    residue: str = typer.Option("flax", "--residue", help="Crop residue of the paper (flax, "
                                "canola, corn, oats, wheat): Table 6, Table 2 measured angle."),
    soil: str = typer.Option("sandy-loam", "--soil", help="Bonded soil (Table 5)."),
    k: Optional[float] = typer.Option(None, "--k", help="Residue stiffness kn = ks (N/m); "
                                      "default Table 6. The interface follows (inheritance)."),
    mu: Optional[float] = typer.Option(None, "--mu", help="Residue friction; default Table 6."),
    mu_roll: Optional[float] = typer.Option(None, "--mu-roll", help="Residue rolling friction "
                                            "mu_r (physics.md 11), >= 0; default the "
                                            "material's; the interface inherits min(mu_r) "
                                            "with the soil's (0 in materials.toml)."),
    soil_mu_roll: Optional[float] = typer.Option(None, "--soil-mu-roll", help="Soil rolling "
                                                 "friction mu_r, >= 0; default the soil's (0 in "
                                                 "Table 5): the soil's strength once its bonds "
                                                 "are broken (docs/direct_shear.md)."),
    materials: Optional[Path] = typer.Option(None, "--materials", help="A materials file (the format of agridem/data/"
                                          "materials.toml, e.g. the materials.toml of agridem "
                                          "calibrate) over the paper's: its values replace Table 6's."),
    pressures: str = typer.Option("12.5e3,25e3,40e3", "--pressures",
                                  help="Normal stresses (Pa), comma separated."),
    strain: float = typer.Option(0.15, "--strain", help="Shear strain at the end (fraction of "
                                 "the box diameter), 0 < strain <= 0.3."),
    particles_soil: Optional[int] = typer.Option(None, "--particles-soil", help="Soil spheres "
                                                 "(default 6523; 815 with --quick)."),
    particles_residue: Optional[int] = typer.Option(None, "--particles-residue",
                                                    help="Residue spheres (default 7845; 981 "
                                                    "with --quick)."),
    seed: int = typer.Option(1, "--seed", help="Seed of the bed generation."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Processes (one pressure "
                                          "each); default one per pressure, at most one per core."),
    out: Path = typer.Option(Path("dst_out"), "--out", help="Output directory."),
    quick: bool = typer.Option(False, "--quick", help="Reduced case: 4 mm spheres (815 + 981), "
                               "same box and procedure."),
    area_correction: bool = typer.Option(False, "--area-correction", help="Divide by the "
                                         "halves' overlap area instead of the box area."),
    shear_speed: Optional[float] = typer.Option(None, "--shear-speed", help="Shear speed (m/s); "
                                                "default from the inertial number (< 1e-3)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="numba threads per worker."),
    vtk: bool = typer.Option(False, "--vtk", help="Write ParaView snapshots (out/vtk/)."),
    cache_dir: Optional[Path] = typer.Option(None, "--cache-dir", help="Where prepared beds are "
                                             "kept (default $AGRIDEM_CACHE/specimens or "
                                             "~/.cache/agridem/specimens)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show progress bars."),
) -> None:
    """Virtual direct shear test (paper 3.2, 4.2): soil-residue interface friction angle."""
    from agridem.lab.direct_shear import run_direct_shear

    cfg = _config(residue, soil, k, mu, pressures, strain, particles_soil, particles_residue,
                  seed, quick, area_correction, shear_speed, threads, mu_roll, materials,
                  soil_mu_roll)
    check_run_folders(workers, out, cache_dir)
    typer.echo(f"direct shear test: {cfg.residue} on {cfg.soil}, {cfg.n_soil} + "
               f"{cfg.n_residue} spheres of {cfg.diameter * 1e3:g} mm, normal stresses "
               f"{', '.join(f'{p / 1e3:g}' for p in cfg.pressures)} kPa"
               + (" (quick case)" if quick else ""))
    res = run_direct_shear(cfg, out=out, workers=workers, cache_dir=cache_dir,
                           progress=progress, log=typer.echo, vtk=vtk)
    s = res.summary
    typer.echo(f"residue k = {s['k']:g} N/m, mu = {s['mu']:g}, mu_roll = {s['mu_roll']:g}; "
               "interface kn = "
               f"{s['interface_kn']:.3g}, ks = {s['interface_ks']:.3g} N/m, mu = "
               f"{s['interface_mu']:g}")
    if s["soil_mu_roll"]:
        typer.echo(f"soil mu_roll = {s['soil_mu_roll']:g}")
    echo_pressure_lines(s, "shear_stress_pa", "tau", extra=("escaped_particles", "escaped"))
    echo_envelope_and_end(s, out, "interface phi")


def _config(residue, soil, k, mu, pressures, strain, particles_soil, particles_residue, seed,
            quick, area_correction, shear_speed, threads, mu_roll=None, materials=None,
            soil_mu_roll=None):
    """The validated, resolved config of the options (one-line errors naming the option)."""
    from agridem.lab.direct_shear_config import DirectShearConfig, quick_config

    overrides = {"residue": residue, "soil": soil, "k": k, "mu": mu, "mu_roll": mu_roll,
                 "materials_file": None if materials is None else str(materials),
                 "pressures": parse_pressures(pressures), "shear_strain": strain, "seed": seed,
                 "area_correction": area_correction}
    optional = {"n_soil": particles_soil, "n_residue": particles_residue,
                "soil_mu_roll": soil_mu_roll,
                "shear_speed": shear_speed, "threads": threads}
    overrides.update({key: v for key, v in optional.items() if v is not None})
    make = quick_config if quick else DirectShearConfig
    return build_config(lambda: make(**overrides).resolved(), OPTIONS)
