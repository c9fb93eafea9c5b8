"""``agridem paper``: the paper's whole study in one command, and its report.

Usage::

    agridem paper --quick --out paper_quick          # about 10 minutes on two cores
    agridem paper --out paper                         # the paper-size study (hours)
    agridem paper --residues flax,wheat --scheduler tcp://10.0.0.5:8786
    agridem paper --report-only --out paper_quick     # rebuild the page, run nothing

Sensitivity (Figures 8, 9, 13, 14), the RST and DST calibrations (Tables 4, 6, 7, 8;
Figures 10, 11, 15, 16) and agridem at the paper's Table 6 microparameters, as one
campaign in ``--out/campaign`` (run again, it reuses every finished simulation).
Outputs in ``--out``: report.html (one self-contained page), report.md, tables/*.csv,
figures/*.png, materials.toml (for ``--materials``), exports/ (PFC3D, YADE, LIGGGHTS),
study.json, sensitivity/, calibration/<residue>/. docs/report.md says what each holds.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from agridem.cli.options import progress_option, scheduler_option, workers_option

__all__ = ["paper"]


def _residues(text: str) -> tuple[str, ...]:
    from agridem.errors import ConfigError
    from agridem.report.paper_data import RESIDUES

    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    for n in names:
        if n not in RESIDUES:
            raise ConfigError(f"--residues: {n!r} is not a residue of the paper "
                              f"(accepted: {', '.join(RESIDUES)})")
    if not names:
        raise ConfigError(f"--residues must name at least one of {', '.join(RESIDUES)}")
    return tuple(n for n in RESIDUES if n in names)


def paper(
    quick: bool = typer.Option(False, "--quick", help="The quick cases and a reduced plan "
                               "(about 10 minutes on two cores; the report lists what it "
                               "leaves out)."),
    residues: str = typer.Option("flax,canola,corn,oats,wheat", "--residues",
                                 help="Residues of the paper (comma separated)."),
    out: Path = typer.Option(Path("paper_out"), "--out", help="Output directory (the report, "
                             "the campaign, the study's files)."),
    scheduler: Optional[str] = scheduler_option(),
    workers: Optional[int] = workers_option(),
    report_only: bool = typer.Option(False, "--report-only", help="Rebuild the report from "
                                     "--out/study.json without running anything."),
    progress: bool = progress_option(),
) -> None:
    """Run the paper's study (sensitivity, calibration, validation) and write its report."""
    from agridem.cli.options import check_range, writable_folder

    names = _residues(residues)
    if workers is not None:
        check_range("--workers", workers, 1, None)
    writable_folder(out, "--out")
    if report_only:
        from agridem.report.build import write_report

        files = write_report(out)
        typer.echo(f"report: {files.html}")
        return
    from agridem.report.paper import paper_plan, quick_plan, run_paper, with_residues

    plan = with_residues(quick_plan(names) if quick else paper_plan(names), names)
    typer.echo(f"agridem paper{' --quick' if quick else ''}: residues {', '.join(names)}; "
               f"campaign in {out / 'campaign'}")
    t0 = time.perf_counter()
    command = "agridem paper" + (" --quick" if quick else "") + f" --residues {','.join(names)}"
    files = run_paper(out, plan, scheduler=scheduler, workers=workers, progress=progress,
                      log=typer.echo, command=command)
    typer.echo(f"wall time {time.perf_counter() - t0:.0f} s")
    typer.echo(f"report: {files.html}")
    typer.echo(f"materials: {files.materials} (exports in {files.html.parent / 'exports'})")
