"""``agridem calibrate``: from the measured angles to microparameters (paper 4.1.5, 4.2.5).

Usage::

    agridem calibrate --material flax                         # RST mu, then DST k, Table 1/2
    agridem calibrate --material wheat --tests rst --target-rst 16.4 --quick-only
    agridem calibrate --all --scheduler tcp://10.0.0.5:8786   # the five residues

Every run is a task of the campaign in ``--campaign`` (default ``--out``): run again,
the command reuses what was done. Outputs in ``--out`` (``--out/<residue>`` with
``--all``): calibration.json, history.csv, search_rst.png, search_dst.png and
materials.toml (the calibrated residue in agridem's data format). The method:
:mod:`agridem.calibrate.calibration`; docs/calibration.md.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from agridem.cli.campaign import common_options, parse_floats, parse_names
from agridem.cli.options import (campaign_option, progress_option, scheduler_option,
                                  threads_option, workers_option)

__all__ = ["calibrate", "echo_result"]


def calibrate(
    material: str = typer.Option("flax", "--material", help="Crop residue of the paper."),
    tests: str = typer.Option("rst,dst", "--tests", help="Tests to calibrate against: rst, "
                              "dst or both (comma separated)."),
    target_rst: Optional[float] = typer.Option(None, "--target-rst", help="Target RST angle "
                                               "(deg); default Table 1."),
    target_dst: Optional[float] = typer.Option(None, "--target-dst", help="Target DST "
                                               "interface angle (deg); default Table 2."),
    tolerance: float = typer.Option(0.02, "--tolerance", help="Relative error to reach "
                                    "(0.02: 2 %, the paper's)."),
    params: str = typer.Option("mu,mu_roll,k", "--params", help="Parameters the search may "
                               "change: mu, mu_roll, k."),
    quick_then_full: bool = typer.Option(True, "--quick-then-full/--quick-only",
                                         help="Confirm on the paper-size ring shear at the end."),
    seeds: str = typer.Option("1,2,3", "--seeds", help="Seeds of the replicates at the final "
                              "point (the first one runs the search)."),
    out: Path = typer.Option(Path("calibration_out"), "--out", help="Output directory."),
    campaign_dir: Optional[Path] = campaign_option(),
    scheduler: Optional[str] = scheduler_option(),
    workers: Optional[int] = workers_option(),
    threads: Optional[int] = threads_option(),
    all_residues: bool = typer.Option(False, "--all", help="Calibrate the five residues of the "
                                      "paper (out/<residue>/), sharing the campaign."),
    progress: bool = progress_option(),
) -> None:
    """Calibrate mu (mu_roll) on the RST angle and k on the DST angle, to a tolerance."""
    from agridem.calibrate.calibration import RESIDUES, calibrate as run_calibration
    from agridem.calibrate.calibration import check_options, targets_for
    from agridem.calibrate.campaign import Campaign
    from agridem.cli.options import check_range
    from agridem.presets import get_paper_material

    test_names = parse_names(tests, "--tests", ("rst", "dst"))
    names = parse_names(params, "--params", ("mu", "mu_roll", "k"))
    seed_list = [int(s) for s in parse_floats(seeds, "--seeds")]
    check_range("--tolerance", tolerance, 1e-4, 0.5)
    for option, value in (("--target-rst", target_rst), ("--target-dst", target_dst)):
        if value is not None:
            check_range(option, value, 0.1, 89.9, "deg")
    check_options(test_names, names, tolerance, seed_list, None)
    materials = RESIDUES if all_residues else (get_paper_material(material).name,)
    for name in materials:
        targets_for(name, test_names, target_rst, target_dst)
    folder = common_options(workers, threads, scheduler, out, campaign_dir)
    with Campaign(folder, scheduler=scheduler, workers=workers, threads_per_worker=threads,
                  progress=progress, log=typer.echo) as campaign:
        for name in materials:
            typer.echo(f"calibrating {name}: {', '.join(test_names)}, parameters "
                       f"{', '.join(names)}, tolerance {100 * tolerance:g} %")
            res = run_calibration(campaign, name, tests=test_names, target_rst_deg=target_rst,
                                  target_dst_deg=target_dst, tolerance=tolerance, params=names,
                                  quick_then_full=quick_then_full, seeds=tuple(seed_list))
            where = out / name if all_residues else out
            files = res.write(where)
            echo_result(res)
            typer.echo(f"results in {where}: {', '.join(files)}")


def echo_result(res) -> None:
    """The calibrated parameters, the angles and their errors, the runs and times."""
    p = res.params
    typer.echo(f"  {res.material}: {res.status}: mu = {p['mu']:.4g}, mu_roll = "
               f"{p['mu_roll']:.4g}, k = {p['k']:.4g} N/m")
    for name, value in res.achieved.items():
        if value is None:
            continue
        err = res.relative_errors.get(name)
        test = name.split("_", 1)[0]
        typer.echo(f"    {name}: phi = {value:.2f} deg (target {res.targets[test]:g}, "
                   f"relative error {100 * err:.2f} %)")
    for item in res.out_of_reach:
        lo, hi = item["range_deg"]
        rng = f"{'?' if lo is None else f'{lo:.2f}'}..{'?' if hi is None else f'{hi:.2f}'}"
        typer.echo(f"    out of reach: {item['test']} target {item['target_deg']:g} deg is "
                   f"{item['direction']} the range {rng} deg of {item['parameter_searched']} "
                   f"in {item['param_range']}; would reach it: {item['would_reach']}")
    e = res.evaluations
    typer.echo(f"    {e['total']} evaluations ({e['quick']} quick, {e['full']} paper size), "
               f"{e['tasks']} tasks ({e['tasks_reused']} reused), wall {res.wall_s:.0f} s, "
               f"CPU {res.cpu_s:.0f} s")
