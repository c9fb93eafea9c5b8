"""Figures of the virtual laboratory tests (matplotlib, no display needed).

* :func:`plot_stress_displacement`: shear stress against shear displacement, one
  curve per normal stress (the paper's Figure 10).
* :func:`plot_envelope`: residual strengths against normal stress with the fitted
  Mohr-Coulomb line and, when known, the measured envelope (Figure 11).
* :func:`plot_ucs`: the UCS stress-strain curve with the broken bonds, and a side
  view of where they broke.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["plot_stress_displacement", "plot_envelope", "plot_ucs"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def plot_stress_displacement(curves, path=None, title: str = "Ring shear test",
                             measured=None, group: str = "normal_stress_target_pa",
                             x: str = "displacement_m", y: str = "shear_stress_pa",
                             window=None, window_label: str = "residual window"):
    """Shear stress (kPa) against shear displacement (mm), one line per normal stress.

    ``curves``: a DataFrame with columns ``group``, ``x``, ``y`` (SI units).
    ``measured``: optional DataFrame of the same layout (laboratory curves, drawn
    dashed).  ``window``: optional (lo, hi) displacement window to shade, labelled
    ``window_label``.
    Returns the figure (saved to ``path`` when given).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (p, df) in enumerate(curves.groupby(group, sort=True)):
        c = colors[i % len(colors)]
        ax.plot(df[x] * 1e3, df[y] / 1e3, color=c, lw=1.4, label=f"simulated, {p / 1e3:g} kPa")
        if measured is not None:
            m = measured[measured[group] == p]
            if len(m):
                ax.plot(m[x] * 1e3, m[y] / 1e3, color=c, lw=1.2, ls="--",
                        label=f"measured, {p / 1e3:g} kPa")
    if window is not None:
        ax.axvspan(window[0] * 1e3, window[1] * 1e3, color="0.9", zorder=0,
                   label=window_label)
    ax.set_xlabel("Shear displacement (mm)")
    ax.set_ylabel("Shear stress (kPa)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=130)
        plt.close(fig)
    return fig


def plot_envelope(envelope, path=None, title: str = "Failure envelope",
                  measured_phi_deg: float | None = None, measured_cohesion_pa: float = 0.0):
    """Residual strengths and the least-squares Mohr-Coulomb line (Figure 11).

    ``envelope``: a :class:`~agridem.analysis.envelope.MohrCoulomb`.  The measured
    envelope (``measured_phi_deg``, default the envelope's own target) is drawn
    dashed through ``measured_cohesion_pa``.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    s = np.asarray(envelope.normal_stress_pa)
    t = np.asarray(envelope.shear_stress_pa)
    smax = 1.15 * float(s.max())
    xs = np.linspace(0.0, smax, 50)
    ax.plot(s / 1e3, t / 1e3, "o", color="C0", label="simulated residual strength")
    ax.plot(xs / 1e3, envelope.shear_stress(xs) / 1e3, "-", color="C0",
            label=(f"simulated: phi = {envelope.phi_deg:.1f} deg, c = "
                   f"{envelope.cohesion_pa / 1e3:.2f} kPa, R2 = {envelope.r2:.3f}"))
    phi_m = measured_phi_deg if measured_phi_deg is not None else envelope.measured_phi_deg
    if phi_m is not None:
        ax.plot(xs / 1e3, (measured_cohesion_pa + xs * math.tan(math.radians(phi_m))) / 1e3,
                "--", color="C3", label=f"measured: phi = {phi_m:g} deg")
    ax.set_xlabel("Normal stress (kPa)")
    ax.set_ylabel("Shear stress (kPa)")
    ax.set_xlim(0, smax / 1e3)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    if path is not None:
        fig.savefig(Path(path), dpi=130)
        plt.close(fig)
    return fig


def plot_ucs(path, curve: dict, cracks: dict, summary: dict, material: str,
             bond_strength_scale: float) -> None:
    """UCS figure: stress and broken bonds against strain; the cracks seen along the band.

    ``cracks["mode"]`` holds the engine's broken-bond codes (agridem.engine.contact).
    """
    from agridem.engine.contact import BROKEN_SHEAR, BROKEN_TENSION

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.6),
                                  gridspec_kw={"width_ratios": [1.6, 1]})
    e = 100.0 * curve["axial_strain"]
    ax.plot(e, curve["axial_stress_pa"] / 1e3, "k-", lw=1.6, label="axial stress")
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("axial stress (kPa)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"UCS {material}, {summary['n_particles']} balls, bond strength x"
                 f"{bond_strength_scale:g}: peak {summary['peak_stress_pa'] / 1e3:.2f} kPa")
    tw = ax.twinx()
    tw.plot(e, curve["broken_tension"], "C3--", lw=1.2, label="broken in tension")
    tw.plot(e, curve["broken_shear"], "C0--", lw=1.2, label="broken in shear")
    tw.set_ylabel("broken bonds")
    tw.set_ylim(bottom=0)
    lines = ax.get_lines() + tw.get_lines()
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize=8)
    # Side view of the cracks, seen along the strike of the detected band.
    pts = cracks["position"]
    az = summary.get("post_peak_band_azimuth_deg", 0.0)
    az = 0.0 if not np.isfinite(az) else math.radians(az)
    horiz = pts[:, 0] * math.cos(az) + pts[:, 1] * math.sin(az)
    for mode, colour, label in ((BROKEN_TENSION, "C3", "tension"), (BROKEN_SHEAR, "C0", "shear")):
        sel = cracks["mode"] == mode
        ax2.scatter(1e3 * horiz[sel], 1e3 * pts[sel, 2], s=5, c=colour, alpha=0.6, label=label)
    ax2.set_aspect("equal")
    ax2.set_xlabel("horizontal, across the band (mm)")
    ax2.set_ylabel("height (mm)")
    li = summary.get("localisation_index", math.nan)
    ax2.set_title(f"broken bonds (localisation index {li:.2f})", fontsize=10)
    ax2.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
