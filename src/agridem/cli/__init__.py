"""The ``agridem`` command line: a thin layer over the Python API.

One module per command, registered explicitly below: ``materials``, ``verify``,
``bench`` (a group), ``demo``, ``rst``, ``ucs``, ``dst``. Every command validates its
options before any work and reports a mistake as one line naming the option, the
value and the accepted range (exit code 2), never a traceback; a run whose
physics broke (:class:`~agridem.errors.SimulationError`) ends with one line
saying where and why (exit code 1).
"""
from __future__ import annotations

import sys

import typer

from agridem._version import __version__
from agridem.cli import bench, demo, dst, materials, rst, ucs, verify
from agridem.cli import calibrate, campaign, sensitivity
from agridem.cli import paper
from agridem.errors import AgridemError, SimulationError

__all__ = ["app", "main"]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="agridem: a DEM virtual laboratory for agricultural granular materials.")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"agridem {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """agridem command line."""


def _first_line(fn) -> str:
    return (fn.__doc__ or "").strip().split("\n")[0]


app.command("materials", help="List the paper's materials, or the inherited properties "
                              "of a pair (--pair A B).")(materials.materials)
app.command("verify", help=_first_line(verify.verify))(verify.verify)
app.add_typer(bench.bench_app, name="bench")
app.command("demo", help=_first_line(demo.demo))(demo.demo)
app.command("rst", help=_first_line(rst.rst))(rst.rst)
app.command("ucs", help=_first_line(ucs.ucs))(ucs.ucs)
app.command("dst", help=_first_line(dst.dst))(dst.dst)
app.add_typer(campaign.campaign_app, name="campaign")
app.command("sensitivity", help=_first_line(sensitivity.sensitivity))(sensitivity.sensitivity)
app.command("calibrate", help=_first_line(calibrate.calibrate))(calibrate.calibrate)
app.command("paper", help=_first_line(paper.paper))(paper.paper)


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``agridem`` command (``pyproject.toml``)."""
    try:
        app(args=argv, standalone_mode=True)
    except SimulationError as exc:
        typer.echo(f"error: the simulation failed: {exc}", err=True)
        sys.exit(1)
    except AgridemError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
