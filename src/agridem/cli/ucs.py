"""``agridem ucs``: virtual unconfined compression test on a bonded soil specimen.

:func:`ucs` is a plain typer command body; the main CLI registers it
(``app.command("ucs")(ucs)``). Usage::

    agridem ucs                                    # sandy loam, 3000 balls, out/ucs
    agridem ucs --particles 1500 --bond-strength-scale 2 --out ucs_x2

Writes ``ucs_curve.csv``, ``cracks.csv``, ``summary.json`` and ``ucs.png`` to ``--out``.
Invalid options end with one line naming the option and its range (exit code 2).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from agridem.cli.options import build_config, check_range, writable_folder

__all__ = ["ucs", "OPTIONS"]

#: The option that sets each field of UCSConfig (for the one-line errors).
OPTIONS = {"material": "--material", "n_particles": "--particles",
           "bond_strength_scale": "--bond-strength-scale", "seed": "--seed",
           "mu_roll": "--mu-roll", "materials_file": "--materials"}


def ucs(material: str = typer.Option("sandy-loam", "--material",
                                     help="Bonded material preset (agridem materials)."),
        particles: int = typer.Option(3000, "--particles", help="Number of balls (>= 50)."),
        bond_strength_scale: float = typer.Option(
            1.0, "--bond-strength-scale", help="Factor on both bond strengths (pb_ten, pb_coh)."),
        out: Path = typer.Option(Path("out/ucs"), "--out", help="Output directory."),
        seed: int = typer.Option(1, "--seed", help="Seed of the specimen generation."),
        mu_roll: float = typer.Option(0.0, "--mu-roll", help="Rolling friction mu_r of the "
                                      "soil's contacts (physics.md 11); default 0."),
        materials: Optional[Path] = typer.Option(None, "--materials", help="A materials file "
                                                 "(the format of agridem/data/materials.toml) "
                                                 "over the paper's."),
        threads: Optional[int] = typer.Option(None, "--threads", help="numba threads."),
        quiet: bool = typer.Option(False, "--quiet", help="Print only the summary.")) -> None:
    """Unconfined compression test of a bonded specimen: stress-strain curve, peak, cracks."""
    import numba

    from agridem.lab.ucs import UCSConfig, run_ucs

    check_range("--particles", particles, 50, 2_000_000)
    cfg = build_config(lambda: UCSConfig(material=material, n_particles=particles,
                                         bond_strength_scale=bond_strength_scale, seed=seed,
                                         mu_roll=mu_roll,
                                         materials_file=None if materials is None
                                         else str(materials)),
                       OPTIONS)
    build_config(cfg.soil_material, OPTIONS)
    if threads is not None:
        check_range("--threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
    writable_folder(out, "--out")
    if threads is not None:
        numba.set_num_threads(threads)
    log = None if quiet else (lambda s: typer.echo(s))
    r = run_ucs(config=cfg, out=out, log=log)
    s = r.summary
    typer.echo(f"UCS {s['material']}: {s['n_particles']} balls, {s['n_bonds']} bonds, "
               f"bond strength x{s['bond_strength_scale']:g}")
    typer.echo(f"  peak stress          {s['peak_stress_pa'] / 1e3:10.3f} kPa "
               f"at {100 * s['strain_at_peak']:.3f} % strain")
    typer.echo(f"  Young's modulus      {s['youngs_modulus_pa'] / 1e6:10.3f} MPa")
    typer.echo(f"  broken bonds         {s['broken_bonds_tension']:6d} tension, "
               f"{s['broken_bonds_shear']} shear")
    typer.echo(f"  localisation index   {s['localisation_index']:10.2f} "
               f"(post-peak cracks in the best 3 d band / particles there)")
    typer.echo(f"  inertial number      {s['inertial_number_at_peak']:10.2e} at the peak")
    typer.echo(f"  wall time            {s['wall_s']:10.1f} s")
    typer.echo(f"  outputs              {out}")
