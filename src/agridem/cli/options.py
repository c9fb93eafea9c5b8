"""What every command does with its options: ranges, pressures, folders, config errors.

A command validates every option before any work and reports a mistake as one
line naming the option, the value and the accepted range (exit code 2). The
ranges of a lab test's parameters live in its config (validated once there); a
command maps the config's field names to its option names (:func:`build_config`).
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from agridem.errors import ConfigError
from agridem.lab.base import InvalidField
from agridem.lab.runner import prepare_out

__all__ = ["check_range", "parse_pressures", "build_config", "writable_folder",
           "check_run_folders", "echo_pressure_lines", "echo_envelope_and_end"]

T = TypeVar("T")


def check_range(name: str, value, lo=None, hi=None, unit: str = "") -> None:
    """One-line :class:`ConfigError` unless ``lo <= value <= hi``."""
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = f"{lo if lo is not None else '-inf'}..{hi if hi is not None else 'inf'}"
        raise ConfigError(f"{name} = {value} is out of range ({rng}{' ' + unit if unit else ''})")


def parse_pressures(text: str, option: str = "--pressures") -> tuple[float, ...]:
    """``"12.5e3,25e3,50e3"`` -> (12500.0, 25000.0, 50000.0); a ``kPa`` suffix is accepted."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        scale = 1.0
        if part.lower().endswith("kpa"):
            part, scale = part[:-3].strip(), 1e3
        elif part.lower().endswith("pa"):
            part = part[:-2].strip()
        try:
            value = float(part) * scale
        except ValueError:
            raise ConfigError(f"{option}: {part!r} is not a number (give Pa, e.g. "
                              "12.5e3,25e3,50e3)") from None
        if not value > 0 or value == float("inf"):
            raise ConfigError(f"{option} = {value} is out of range (each normal stress > 0 Pa)")
        out.append(value)
    if not out:
        raise ConfigError(f"{option} must list at least one normal stress (Pa)")
    return tuple(out)


def build_config(make: Callable[[], T], options: dict[str, str]) -> T:
    """``make()``, with a config field's error renamed to the command's option.

    ``options`` maps config field names to option names (``{"n_particles":
    "--particles"}``); a field without an option keeps its name.
    """
    try:
        return make()
    except InvalidField as exc:
        name = options.get(exc.field)
        if name is None:
            raise
        raise ConfigError(exc.describe(name)) from None


def writable_folder(path: Path | None, option: str) -> Path | None:
    """``path`` created and writable, or a one-line error naming ``option``."""
    return prepare_out(path, option)


def check_run_folders(workers: int | None, out: Path, cache_dir: Path | None) -> None:
    """``--workers`` (>= 1), ``--out`` and ``--cache-dir`` checked before any work."""
    if workers is not None:
        check_range("--workers", workers, 1, None)
    writable_folder(out, "--out")
    if cache_dir is not None:
        writable_folder(cache_dir, "--cache-dir")


def echo_pressure_lines(summary: dict, tau_key: str, tau_label: str,
                        extra: tuple[str, str] | None = None) -> None:
    """One line per normal stress: the window's shear stress +- its std, the largest I.

    ``tau_key`` is the summary's list of shear stresses (its std is ``tau_key`` with
    ``_std`` before ``_pa``); ``extra`` = (summary key, label) adds one more column.
    """
    import typer

    s = summary
    std_key = tau_key[:-len("_pa")] + "_std_pa"
    extras = s[extra[0]] if extra else [None] * len(s["normal_stress_pa"])
    for p, t, sd, i, e in zip(s["normal_stress_pa"], s[tau_key], s[std_key],
                              s["inertial_number_per_run"], extras):
        line = (f"  sigma = {p / 1e3:6.2f} kPa   {tau_label} = {t / 1e3:7.3f} "
                f"+- {sd / 1e3:.3f} kPa   I_max = {i:.2g}")
        if extra:
            line += f"   {extra[1]} {e}"
        typer.echo(line)


def echo_envelope_and_end(summary: dict, out: Path, phi_label: str = "phi") -> None:
    """The envelope line (with a fit), the wall time and the run's warnings (on stderr)."""
    import typer

    s = summary
    if s["phi_deg"] is not None:
        line = (f"{phi_label} = {s['phi_deg']:.2f} deg, c = {s['cohesion_pa'] / 1e3:.3f} kPa, "
                f"R2 = {s['r2']:.4f}")
        if s["measured_phi_deg"] is not None:
            line += (f"; measured {s['measured_phi_deg']:g} deg, relative error "
                     f"{s['relative_error_pct']:.2f} %")
        typer.echo(line)
    typer.echo(f"wall time {s['wall_s']:.0f} s; results in {out}")
    for w in s.get("warnings", []):
        typer.echo(f"warning: {w}", err=True)


# ------------------------------------------------------------------ campaign options
# The options every campaign command (sensitivity, calibrate, paper) takes, declared once.
def campaign_option():
    import typer

    return typer.Option(None, "--campaign", help="Campaign folder (store.sqlite, runs/); "
                        "default --out.")


def scheduler_option():
    import typer

    return typer.Option(None, "--scheduler", help="Address of an existing Dask scheduler "
                        "(default: a LocalCluster).")


def workers_option():
    import typer

    return typer.Option(None, "--workers", help="LocalCluster worker processes (default: one "
                        "per core).")


def threads_option():
    import typer

    return typer.Option(None, "--threads", help="numba threads per worker.")


def progress_option():
    import typer

    return typer.Option(True, "--progress/--no-progress", help="Show the progress bar.")

