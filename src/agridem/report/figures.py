"""The report's figures, drawn from a study's files as PNG bytes (matplotlib, Agg).

* :func:`sensitivity_figure`: the window stress against the varied parameter, one
  line per normal stress (the paper's Figures 8, 9, 13, 14);
* :func:`curves_figure`: shear stress against displacement (ring shear, Figure 10)
  or strain (direct shear, Figure 15) of one run, with the stress the measured angle
  implies at each normal stress drawn dashed;
* :func:`envelope_figure`: the Mohr-Coulomb envelopes (Figures 11, 16): agridem's
  points and fit, the measured envelope dashed, the paper's PFC3D envelope dotted and
  agridem at the paper's microparameters where it was run;
* :func:`calibration_figure`: a calibration's search path (the angle at each
  evaluated value, the target line).

The paper gives its laboratory results as angles (Tables 1 and 2), not as curves: the
dashed lines are ``sigma tan(phi_measured)`` (no cohesion), and the captions say so.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from agridem.report.paper_data import paper_residue
from agridem.report.study import Calibration, LabRun, Sensitivity

__all__ = ["Figure", "sensitivity_figure", "curves_figure", "envelope_figure",
           "calibration_figure"]


@dataclass
class Figure:
    """One figure: ``id`` (its file is ``figures/<id>.png``), ``title``, ``caption``, the PNG."""

    id: str
    title: str
    caption: str
    png: bytes


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    plt = _pyplot()
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


_LABELS = {"k": "Particle stiffness k (N/m)", "mu": "Friction coefficient mu",
           "mu_roll": "Rolling friction mu_r"}


def sensitivity_figure(s: Sensitivity) -> Figure:
    """Figures 8, 9 (RST) and 13, 14 (DST): stress against the parameter, per stress."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    df = s.table
    for p, g in df.groupby("normal_stress_pa", sort=True):
        g = g.sort_values("value")
        ax.plot(g["value"], g["shear_stress_pa"] / 1e3, "o-", label=f"{p / 1e3:g} kPa")
    values = df["value"].to_numpy(dtype=float)
    if s.param == "k" and len(values) and values.min() > 0 and values.max() / values.min() > 20:
        ax.set_xscale("log")
    ax.set_xlabel(_LABELS.get(s.param, s.param))
    what = "Residual" if s.test == "rst" else "Critical-state"
    ax.set_ylabel(f"{what} shear stress (kPa)")
    ax.set_ylim(bottom=0)
    test = "ring shear" if s.test == "rst" else "direct shear"
    ax.set_title(f"Influence of {s.param} on the {test} model ({s.material})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="normal stress")
    number = f"Figure {s.figure}" if s.figure else "Sensitivity"
    caption = (f"{number}: agridem's {what.lower()} shear stress of the {test} test on "
               f"{s.material} against {s.param}, one line per normal stress "
               f"({len(values)} evaluations).")
    return Figure(f"sensitivity_{s.test}_{s.material}_{s.param}",
                  f"{number}: influence of {s.param} ({test})", caption, _png(fig))


def curves_figure(run: LabRun, number: str, note: str = "") -> Figure:
    """Figure 10 (ring shear) or 15 (direct shear): the run's curves, measured dashed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    rst = run.test == "rst"
    x = "displacement_m" if rst else "strain"
    scale = 1e3 if rst else 100.0
    p = paper_residue(run.material)
    measured = p.measured_rst_deg if rst else p.measured_dst_deg
    curves = run.curves
    xmax = float(curves[x].max()) * scale if len(curves) else 1.0
    for i, (sigma, g) in enumerate(curves.groupby("normal_stress_target_pa", sort=True)):
        c = colors[i % len(colors)]
        ax.plot(g[x] * scale, g["shear_stress_pa"] / 1e3, color=c, lw=1.3,
                label=f"agridem, {sigma / 1e3:g} kPa")
        implied = sigma * math.tan(math.radians(measured)) / 1e3
        ax.plot([0, xmax], [implied, implied], color=c, ls="--", lw=1.0,
                label=f"measured angle, {sigma / 1e3:g} kPa")
    window = run.summary.get("residual_window_m" if rst else "critical_window_m")
    if window and rst:
        ax.axvspan(window[0] * 1e3, window[1] * 1e3, color="0.92", zorder=0)
    ax.set_xlabel("Shear displacement (mm)" if rst else "Shear strain (%)")
    ax.set_ylabel("Shear stress (kPa)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    test = "ring shear" if rst else "direct shear"
    ax.set_title(f"Figure {number}: {test}, {run.material}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    caption = (f"Figure {number}: agridem's {test} curves for {run.material} at "
               f"k = {run.summary.get('k'):g} N/m, mu = {run.summary.get('mu'):g}"
               f"{_roll(run)}{' (quick case)' if run.summary.get('quick') else ''}. "
               f"Dashed: sigma tan({measured:g} deg), the stress the measured angle "
               f"(Table {'1' if rst else '2'}) gives without cohesion; the paper prints "
               "its laboratory curves only as figures." + (f" {note}" if note else ""))
    return Figure(f"figure{number}_{run.test}_{run.material}",
                  f"Figure {number}: {test} curves, {run.material}", caption, _png(fig))


def _roll(run: LabRun) -> str:
    r = run.summary.get("mu_roll")
    return f", mu_r = {r:g}" if r else ""


def _points(run: LabRun):
    s = np.asarray(run.summary.get("normal_stress_measured_pa")
                   or run.summary.get("normal_stress_pa") or [], dtype=float)
    t = np.asarray(run.summary.get(run.stress_key) or [], dtype=float)
    return s, t


def envelope_figure(run: LabRun, number: str, paper_run: LabRun | None = None,
                    note: str = "") -> Figure:
    """Figure 11 (ring shear) or 16 (direct shear): envelopes, measured dashed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    rst = run.test == "rst"
    p = paper_residue(run.material)
    measured = p.measured_rst_deg if rst else p.measured_dst_deg
    paper = p.paper_rst_deg if rst else p.paper_dst_deg
    s, t = _points(run)
    smax = 1.15 * float(s.max()) if len(s) else 60e3
    xs = np.linspace(0.0, smax, 50)
    ax.plot(s / 1e3, t / 1e3, "o", color="C0", label="agridem")
    phi, c = run.summary.get("phi_deg"), run.summary.get("cohesion_pa") or 0.0
    if phi is not None:
        ax.plot(xs / 1e3, (c + xs * math.tan(math.radians(phi))) / 1e3, "-", color="C0",
                label=f"agridem fit: phi = {phi:.1f} deg, c = {c / 1e3:.2f} kPa")
    ax.plot(xs / 1e3, xs * math.tan(math.radians(measured)) / 1e3, "--", color="C3",
            label=f"measured: phi = {measured:g} deg")
    ax.plot(xs / 1e3, xs * math.tan(math.radians(paper)) / 1e3, ":", color="k",
            label=f"paper's PFC3D: phi = {paper:g} deg")
    if paper_run is not None and paper_run is not run:
        s2, t2 = _points(paper_run)
        phi2 = paper_run.phi_deg
        ax.plot(s2 / 1e3, t2 / 1e3, "s", color="C2", mfc="none",
                label="agridem at Table 6" + (f": phi = {phi2:.1f} deg" if phi2 else ""))
    ax.set_xlabel("Normal stress (kPa)")
    ax.set_ylabel("Shear stress (kPa)")
    ax.set_xlim(0, smax / 1e3)
    ax.set_ylim(bottom=0)
    test = "ring shear" if rst else "direct shear"
    ax.set_title(f"Figure {number}: failure envelopes, {run.material} ({test})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    caption = (f"Figure {number}: Mohr-Coulomb envelopes of the {test} test, "
               f"{run.material}: agridem's {'residual' if rst else 'critical-state'} "
               "strengths and their least-squares line, the measured angle (dashed, "
               f"Table {'1' if rst else '2'}, no cohesion) and the paper's PFC3D angle "
               f"(dotted, Table {'4' if rst else '8'})." + (f" {note}" if note else ""))
    return Figure(f"figure{number}_{run.test}_{run.material}_envelope",
                  f"Figure {number}: failure envelopes, {run.material}", caption, _png(fig))


def calibration_figure(cal: Calibration) -> Figure | None:
    """The search path of a calibration: the angle at each evaluated value of each
    searched parameter (history steps ``rst-mu``, ``rst-mu_roll``, ``dst-k``), numbered in
    order, with the target; None when the calibration kept no such history."""
    h = cal.history
    if h is None or not len(h) or "phi_deg" not in h.columns or "step" not in h.columns:
        return None
    steps = [st for st in dict.fromkeys(h["step"]) if str(st).split("-", 1)[-1] in _LABELS
             and str(st).split("-", 1)[-1] in h.columns]
    if not steps:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(steps), figsize=(4.8 * len(steps), 3.8), squeeze=False)
    for ax, step in zip(axes[0], steps):
        test, param = str(step).split("-", 1)
        g = h[h["step"] == step]
        x = g[param].to_numpy(dtype=float)
        y = g["phi_deg"].to_numpy(dtype=float)
        ax.plot(x, y, "o--", color="C0", lw=0.8)
        for i, (xi, yi) in enumerate(zip(x, y)):
            ax.annotate(str(i + 1), (xi, yi), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
        target = cal.target_rst_deg if test == "rst" else cal.target_dst_deg
        if target is not None:
            ax.axhline(target, color="C3", ls="--", label=f"target {target:g} deg")
            ax.legend(fontsize=8)
        if param == "k" and len(x) and x.min() > 0 and x.max() / x.min() > 20:
            ax.set_xscale("log")
        ax.set_xlabel(_LABELS[param])
        ax.set_ylabel(f"{test.upper()} phi (deg)")
        ax.set_title(f"{cal.material}: {step} ({len(x)} runs)")
        ax.grid(alpha=0.3)
    caption = (f"The calibration's search for {cal.material}: each evaluation of the quick "
               "case, numbered in order, with the target angle (dashed); history.csv beside "
               f"{cal.path.name} has every evaluation (re-checks and replicates included).")
    return Figure(f"calibration_{cal.material}", f"Calibration path, {cal.material}",
                  caption, _png(fig))
