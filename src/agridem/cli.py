"""The ``agridem`` command line: a thin layer over the Python API.

Every command validates its options and reports a mistake as one line naming
the option, the value and the accepted range (exit code 2), never a traceback.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from agridem._version import __version__
from agridem.cli_materials import materials
from agridem.errors import AgridemError, ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="agridem: a DEM virtual laboratory for agricultural granular materials.")
bench_app = typer.Typer(no_args_is_help=True, help="Performance benchmarks.")
app.add_typer(bench_app, name="bench")
app.command("materials", help="List the paper's materials, or the inherited properties "
                              "of a pair (--pair A B).")(materials)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"agridem {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """agridem command line."""


def _check_range(name: str, value, lo=None, hi=None, unit: str = "") -> None:
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = f"{lo if lo is not None else '-inf'}..{hi if hi is not None else 'inf'}"
        raise ConfigError(f"{name} = {value} is out of range ({rng}{' ' + unit if unit else ''})")


@app.command()
def verify(json_file: Optional[Path] = typer.Option(None, "--json", help="Write results as JSON."),
           select: Optional[str] = typer.Option(None, "-k", help="Run only cases whose name "
                                                "contains this text.")) -> None:
    """Run the analytic verification cases; print expected vs measured."""
    from agridem.verify.cases import run_all
    from agridem.verify.report import print_table, write_json

    results = run_all(select)
    if not results:
        raise ConfigError(f"-k = {select!r} matches no verification case")
    print_table(results)
    if json_file is not None:
        write_json(results, json_file)
    if not all(r.passed for r in results):
        raise typer.Exit(1)


@bench_app.command("b1")
def bench_b1(particles: int = typer.Option(10000, "--particles", help="Number of spheres."),
             steps: int = typer.Option(50000, "--steps", help="Cycles to run."),
             threads: Optional[int] = typer.Option(None, "--threads", help="numba threads."),
             local_damping: bool = typer.Option(False, "--local-damping",
                                                help="Variant B1L: local damping 0.7, no dashpots."),
             skin: Optional[float] = typer.Option(None, "--skin", help="Verlet skin (m)."),
             json_file: Optional[Path] = typer.Option(None, "--json", help="Write results as JSON.")
             ) -> None:
    """Case B1 'settle': throughput in particle-steps per second and the end state."""
    import numba

    from agridem.bench import run_b1

    _check_range("--particles", particles, 100, 10_000_000)
    _check_range("--steps", steps, 2, 100_000_000)
    if threads is not None:
        _check_range("--threads", threads, 1, numba.config.NUMBA_NUM_THREADS)
    if skin is not None:
        _check_range("--skin", skin, 1e-6, 2e-3, "m")
    r = run_b1(particles, steps, threads, local_damping, skin)
    typer.echo(f"{r.case}: N = {r.n_particles}, {r.steps} steps, {r.threads} thread(s)")
    typer.echo(f"  wall time            {r.wall_s:10.2f} s  (+{r.compile_s:.1f} s first step)")
    typer.echo(f"  throughput           {r.particle_steps_per_s / 1e6:10.3f} M particle-steps/s")
    typer.echo(f"  pp contacts          {r.pp_contacts:10d}")
    typer.echo(f"  wall contacts        {r.wall_contacts:10d}")
    typer.echo(f"  coordination (pp)    {r.coordination_number:10.4f}")
    typer.echo(f"  bed height           {r.bed_height_m * 1e3:10.3f} mm")
    typer.echo(f"  kinetic energy       {r.kinetic_energy_j:10.4g} J")
    typer.echo(f"  neighbour builds     {r.neighbour_builds:10d}")
    if json_file is not None:
        d = r.as_dict()
        out = {k: d[k] for k in ("particle_steps_per_s", "pp_contacts", "wall_contacts",
                                 "coordination_number", "bed_height_m", "kinetic_energy_j",
                                 "wall_s", "threads")}
        out.update({"case": r.case, "n_particles": r.n_particles, "steps": r.steps,
                    "neighbour_builds": r.neighbour_builds, "compile_s": r.compile_s,
                    "version": __version__})
        json_file.write_text(json.dumps(out, indent=2))


def _register_optional() -> None:
    """Commands of the lab tests live in their own modules."""
    for module, name in (("agridem.cli_rst", "rst"), ("agridem.cli_ucs", "ucs"),
                         ("agridem.cli_demo", "demo")):
        try:
            mod = __import__(module, fromlist=[name])
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        fn = getattr(mod, name)
        app.command(name, help=(fn.__doc__ or "").strip().split("\n")[0])(fn)


_register_optional()


def main() -> None:
    try:
        app(standalone_mode=True)
    except AgridemError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
