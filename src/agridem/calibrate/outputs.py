"""A calibration's files: calibration.json, history.csv, the search plots, materials.toml.

* ``calibration.json``: :meth:`CalibrationResult.to_dict` (parameters, achieved angles,
  relative errors, evaluations, wall and CPU time, reachable ranges, status);
* ``history.csv``: every evaluation in order (step, test, mu, mu_roll, k, seed, quick,
  phi, cohesion, R2, target, relative error, times, tasks);
* ``search_rst.png``: the RST search path on phi(mu) (and phi(mu_roll)) with the target
  line and the tolerance band; ``search_dst.png``: the DST search on phi(k), log scale;
* ``materials.toml``: the calibrated residue as a ``[materials.<name>]`` entry of
  agridem's data format (``agridem/data/materials.toml``: every number an inline table
  with its source), the measured angles as its targets and the achieved ones as its
  simulated angles.
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

__all__ = ["materials_toml", "write_calibration", "plot_search"]

#: Material fields written besides kn, ks, mu and rolling_friction (those the residues use).
_KEPT = ("density", "local_damping", "normal_damping_ratio", "shear_damping_ratio")


def _toml_number(value: float, source: str, note: str = "") -> str:
    text = f"{{ value = {float(value)!r}, source = {json.dumps(source)}"
    return text + (f", note = {json.dumps(note)} }}" if note else " }")


def materials_toml(result) -> str:
    """The ``[materials.<name>]`` entry of the calibrated residue (TOML text)."""
    from agridem._version import __version__

    m = result.base_material
    p = result.params
    when = _dt.date.today().isoformat()
    src = f"agridem {__version__} calibrate, {when}"
    status = result.status
    lines = [f"# agridem calibrate --material {result.material}: {status} (tolerance "
             f"{100 * result.tolerance:g} %)",
             f"[materials.{result.material}]",
             'kind = "residue"',
             f"description = {json.dumps(f'{result.material}, calibrated by agridem ({status})')}",
             f"kn = {_toml_number(p['k'], src, 'kn = ks = k, DST search (paper 4.2.5)')}",
             f"ks = {_toml_number(p['k'], src, 'kn = ks assumed (paper 4.1.3)')}",
             f"mu = {_toml_number(p['mu'], src, 'RST search (paper 4.1.5)')}",
             f"rolling_friction = {_toml_number(p['mu_roll'], src, 'mu_r, physics.md 11')}"]
    for name in _KEPT:
        if m is not None and hasattr(m, name):
            lines.append(f"{name} = {_toml_number(getattr(m, name), 'agridem data file')}")
    targets = result.targets
    achieved = result.achieved
    if "rst" in targets:
        lines.append("measured_internal_friction_deg = "
                     + _toml_number(targets["rst"], "calibration target (RST)"))
    if "dst" in targets:
        lines.append("measured_interface_friction_deg = "
                     + _toml_number(targets["dst"], "calibration target (DST)"))
    for key, field_name in (("rst", "simulated_internal_friction_deg"),
                            ("dst", "simulated_interface_friction_deg")):
        value = achieved.get(f"{key}_full", achieved.get(f"{key}_quick"))
        which = "paper size" if f"{key}_full" in achieved else "quick case"
        if value is not None:
            lines.append(f"{field_name} = {_toml_number(value, src, which)}")
    return "\n".join(lines) + "\n"


def plot_search(result, test: str, path: Path) -> bool:
    """The search path of ``test`` (``rst``: phi(mu) / phi(mu_roll); ``dst``: phi(k))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    searches = {k: s for k, s in result.searches.items() if k.startswith(test + "-")}
    if not searches:
        return False
    fig, axes = plt.subplots(1, len(searches), figsize=(5.5 * len(searches), 4.2),
                             squeeze=False)
    for ax, (name, s) in zip(axes[0], searches.items()):
        param = name.split("-", 1)[1]
        xs = [x for x, _ in s.evaluations]
        fs = [f for _, f in s.evaluations]
        order = sorted(range(len(xs)), key=lambda i: xs[i])
        ax.plot([xs[i] for i in order], [fs[i] for i in order], "-", color="0.7", lw=1,
                label="phi (evaluated points)")
        ax.plot(xs, fs, "o--", color="tab:blue", lw=0.8, ms=5, label="search path")
        for i, (x, f) in enumerate(s.evaluations, start=1):
            ax.annotate(str(i), (x, f), textcoords="offset points", xytext=(4, 4), fontsize=8)
        tol = s.tolerance * s.target
        ax.axhline(s.target, color="tab:red", lw=1, label=f"target {s.target:g} deg")
        ax.axhspan(s.target - tol, s.target + tol, color="tab:red", alpha=0.12,
                   label=f"+-{100 * s.tolerance:g} %")
        if param == "k":
            ax.set_xscale("log")
        ax.set_xlabel({"mu": "friction mu", "mu_roll": "rolling friction mu_r",
                       "k": "stiffness k (N/m)"}[param])
        ax.set_ylabel(f"{test.upper()} friction angle (deg)")
        ax.set_title(f"{result.material}: {name} ({s.status}, {s.n_evaluations} runs)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_calibration(result, directory: Path) -> list[str]:
    """Every file of the calibration into ``directory``; their names."""
    from agridem.lab.runner import prepare_out, write_json

    out = prepare_out(directory, "--out")
    write_json(out / "calibration.json", result.to_dict())
    result.history.to_csv(out / "history.csv", index=False, float_format="%.9g")
    files = ["calibration.json", "history.csv"]
    for test in ("rst", "dst"):
        if plot_search(result, test, out / f"search_{test}.png"):
            files.append(f"search_{test}.png")
    (out / "materials.toml").write_text(result.materials_toml())
    files.append("materials.toml")
    return files

