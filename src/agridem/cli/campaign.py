"""``agridem campaign``: where a campaign stands (``agridem campaign status DIR``).

A campaign folder is any ``--out`` (or ``--campaign``) of ``agridem sensitivity`` and
``agridem calibrate``, or a :class:`~agridem.calibrate.campaign.Campaign`'s directory:
its ``store.sqlite`` holds every task (docs/calibration.md). ``status`` reads it
(without taking part: safe while a campaign runs) and prints the tasks done,
running, failed and pending, the time spent, the time left estimated from the mean
wall time of a task, and each failed task's one-line error.
"""
from __future__ import annotations

import json
from pathlib import Path

import typer

__all__ = ["campaign_app", "status", "common_options", "parse_floats", "parse_names"]

campaign_app = typer.Typer(no_args_is_help=True, help="Campaigns of lab-test runs "
                           "(docs/calibration.md).")


def _duration(seconds) -> str:
    if seconds is None:
        return "unknown (no task done yet)"
    seconds = float(seconds)
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


@campaign_app.command("status")
def status(directory: Path = typer.Argument(..., help="The campaign folder (holds store.sqlite)."),
           as_json: bool = typer.Option(False, "--json", help="Print the status as JSON.")
           ) -> None:
    """Tasks done / running / failed / pending, time spent and time left of a campaign."""
    from rich.console import Console
    from rich.table import Table

    from agridem.calibrate.campaign import status as campaign_status

    s = campaign_status(directory)
    if as_json:
        typer.echo(json.dumps(s, indent=1))
        return
    table = Table(title=f"campaign {directory}")
    table.add_column("")
    table.add_column("", justify="right")
    for name in ("done", "running", "failed", "pending", "total"):
        table.add_row(f"tasks {name}", str(s[name]))
    if s["interrupted"]:
        table.add_row("of the pending: left running by a stopped driver", str(s["interrupted"]))
    table.add_row("wall time of the done tasks", _duration(s["wall_s"]))
    table.add_row("CPU time of the done tasks", _duration(s["cpu_s"]))
    table.add_row("mean wall time of a task", _duration(s["mean_wall_s"]))
    table.add_row("estimated time left", _duration(s["estimated_left_s"]))
    console = Console()
    console.print(table)
    for label, error in s["failures"]:
        typer.echo(f"failed: {label}: {error}")


# ============================================================================ shared options
def parse_floats(text: str, option: str) -> list[float]:
    """``"7.5e2,2.5e3"`` -> [750.0, 2500.0], or a one-line error naming ``option``."""
    from agridem.errors import ConfigError

    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            out.append(float(part))
        except ValueError:
            raise ConfigError(f"{option}: {part!r} is not a number") from None
    if not out:
        raise ConfigError(f"{option} must list at least one value")
    return out


def parse_names(text: str, option: str, accepted) -> tuple[str, ...]:
    """``"rst,dst"`` -> ("rst", "dst"), each one of ``accepted``."""
    from agridem.errors import ConfigError

    names = tuple(p.strip().lower() for p in text.split(",") if p.strip())
    for n in names:
        if n not in accepted:
            raise ConfigError(f"{option} = {n!r} is not one of {', '.join(accepted)}")
    if not names:
        raise ConfigError(f"{option} must name at least one of {', '.join(accepted)}")
    return names


def common_options(workers, threads, scheduler, out: Path, campaign_dir) -> Path:
    """``--workers``, ``--threads``, ``--out`` and ``--campaign`` checked; the campaign folder."""
    from agridem.cli.options import check_range, writable_folder

    if workers is not None:
        check_range("--workers", workers, 1, None)
    if threads is not None:
        check_range("--threads", threads, 1, None)
    if scheduler is not None and not scheduler.strip():
        from agridem.errors import ConfigError

        raise ConfigError("--scheduler = '' is not an address (e.g. tcp://10.0.0.5:8786)")
    writable_folder(out, "--out")
    if campaign_dir is None:
        return out
    writable_folder(campaign_dir, "--campaign")
    return campaign_dir
