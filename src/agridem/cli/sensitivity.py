"""``agridem sensitivity``: one microparameter at a time (paper Figures 8, 9, 13, 14).

Usage::

    agridem sensitivity --test rst --material flax --param k --values 7.5e2,2.5e3,7.5e3
    agridem sensitivity --test dst --material flax --param mu --full --out sens_dst
    agridem sensitivity --test rst --param mu --scheduler tcp://10.0.0.5:8786

Every run is a task of the campaign in ``--campaign`` (default ``--out``), on a Dask
LocalCluster (``--workers``) or an existing cluster (``--scheduler``); a command run
again reuses what was done. Outputs in ``--out``: ``sensitivity_<test>_<param>.csv``,
``.json`` and ``.png`` (the stress against the parameter, one line per normal stress).
Without ``--values``, Table 3's range; the other parameters at their base values
(:mod:`agridem.calibrate.sensitivity`). ``--method morris`` screens ``--params`` together
instead (Morris elementary effects through SALib, :mod:`agridem.calibrate.morris`):
``morris_<test>.csv`` (mu*, sigma), ``_samples.csv``, ``.json`` and ``.png``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from agridem.cli.campaign import common_options, parse_floats
from agridem.cli.options import (campaign_option, progress_option, scheduler_option,
                                  threads_option, workers_option)

__all__ = ["sensitivity"]


def sensitivity(
    test: str = typer.Option("rst", "--test", help="Lab test: rst (ring shear) or dst "
                             "(direct shear)."),
    material: str = typer.Option("flax", "--material", help="Crop residue of the paper."),
    param: str = typer.Option("k", "--param", help="Microparameter: k, mu or mu_roll."),
    values: Optional[str] = typer.Option(None, "--values", help="Values, comma separated "
                                         "(default: Table 3's range)."),
    quick: bool = typer.Option(True, "--quick/--full", help="Quick case (default) or the "
                               "paper-size test."),
    pressures: Optional[str] = typer.Option(None, "--pressures", help="Normal stresses (Pa); "
                                            "default the test's."),
    seed: int = typer.Option(1, "--seed", help="Seed of the specimen generation."),
    out: Path = typer.Option(Path("sensitivity_out"), "--out", help="Output directory."),
    campaign_dir: Optional[Path] = campaign_option(),
    scheduler: Optional[str] = scheduler_option(),
    workers: Optional[int] = workers_option(),
    threads: Optional[int] = threads_option(),
    progress: bool = progress_option(),
    method: str = typer.Option("oat", "--method", help="oat: one parameter at a time (the "
                               "paper's); morris: Morris elementary effects over --params."),
    params: str = typer.Option("k,mu,mu_roll", "--params", help="With --method morris: the "
                               "parameters screened together."),
    trajectories: int = typer.Option(4, "--trajectories", help="With --method morris: "
                                     "trajectories (runs = trajectories x (params + 1))."),
) -> None:
    """Sensitivity of the RST / DST stress to one microparameter, one line per normal stress."""
    from agridem.calibrate.campaign import Campaign
    from agridem.calibrate.sensitivity import check_options
    from agridem.calibrate.sensitivity import sensitivity as run_sensitivity
    from agridem.cli.options import parse_pressures
    from agridem.presets import get_paper_material

    from agridem.cli.campaign import parse_names
    from agridem.cli.options import check_range
    from agridem.errors import ConfigError

    vals = parse_floats(values, "--values") if values is not None else None
    if test not in ("rst", "dst"):
        raise ConfigError(f"--test = {test!r} is not one of rst, dst")
    if method not in ("oat", "morris"):
        raise ConfigError(f"--method = {method!r} is not one of oat, morris")
    vals = check_options(test, param, vals)
    get_paper_material(material)
    fixed = {}
    if pressures is not None:
        fixed["pressures"] = parse_pressures(pressures)
    if method == "morris":
        names = parse_names(params, "--params", ("k", "mu", "mu_roll"))
        if len(names) < 2:
            raise ConfigError(f"--params = {params!r}: Morris screens at least two parameters")
        check_range("--trajectories", trajectories, 2, 1000)
    folder = common_options(workers, threads, scheduler, out, campaign_dir)
    if method == "morris":
        _morris(test, material, names, trajectories, quick, seed, fixed, out, folder,
                scheduler, workers, threads, progress)
        return
    typer.echo(f"sensitivity: {test} on {material}, {param} = "
               f"{', '.join(f'{v:g}' for v in vals)}" + (" (quick case)" if quick else ""))
    with Campaign(folder, scheduler=scheduler, workers=workers, threads_per_worker=threads,
                  progress=progress, log=typer.echo) as campaign:
        res = run_sensitivity(campaign, test, material, param, vals, quick=quick, seed=seed,
                              **fixed)
    files = res.write(out)
    table = res.table
    for value, group in table.groupby("value", sort=False):
        taus = ", ".join(f"{t / 1e3:.3f}" for t in group["shear_stress_pa"])
        phi = group["phi_deg"].iloc[0]
        err = group["error"].iloc[0]
        line = f"  {param} = {value:g}: tau = {taus} kPa"
        line += f", phi = {phi:.2f} deg" if phi == phi else ""
        typer.echo(line + (f"  (failed: {err})" if isinstance(err, str) else ""))
    typer.echo(f"results in {out}: {', '.join(files)}")


def _morris(test, material, names, trajectories, quick, seed, fixed, out, folder, scheduler,
            workers, threads, progress) -> None:
    from agridem.calibrate.campaign import Campaign
    from agridem.calibrate.morris import morris

    typer.echo(f"Morris screening: {test} on {material} over {', '.join(names)}, "
               f"{trajectories} trajectories ({trajectories * (len(names) + 1)} runs)"
               + (" (quick case)" if quick else ""))
    with Campaign(folder, scheduler=scheduler, workers=workers, threads_per_worker=threads,
                  progress=progress, log=typer.echo) as campaign:
        res = morris(campaign, test, material, params=names, trajectories=trajectories,
                     quick=quick, seed=seed, **fixed)
    files = res.write(out)
    for row in res.indices:
        typer.echo(f"  {row['param']}: mu* = {row['mu_star']:.2f} deg, sigma = "
                   f"{row['sigma']:.2f} deg (over its {row['unit']})")
    typer.echo(f"results in {out}: {', '.join(files)}")
