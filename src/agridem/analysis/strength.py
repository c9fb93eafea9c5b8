"""Residual (and peak) shear strength from a stress-displacement curve.

The paper (section 3.1) observed that the shear stress of the residues becomes
constant after about 60 mm of shear displacement and took the residual shear
strength there; the virtual test reproduces this as the mean shear stress over
a displacement window (default 60-100 mm), reported with its scatter.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from agridem.errors import ConfigError

__all__ = ["ResidualStrength", "residual_strength", "peak_strength"]


@dataclass(frozen=True)
class ResidualStrength:
    """Mean shear stress over a displacement window.

    Attributes:
        shear_stress_pa: mean shear stress in the window (the residual strength).
        std_pa: standard deviation of the shear stress samples in the window (scatter).
        sem_pa: standard error of the mean (std / sqrt(n); the samples are correlated,
            so this is a lower bound of the uncertainty).
        relative_scatter: std / mean.
        slope_pa_per_m: least-squares slope of tau over the window (0 for a truly
            residual state; its magnitude times the window length, compared with
            the mean, says how flat the curve is).
        min_pa, max_pa: range of the samples.
        normal_stress_pa: mean normal stress in the window (``nan`` when not given).
        n: number of samples in the window.
        window_m: the window (m of displacement).
    """

    shear_stress_pa: float
    std_pa: float
    sem_pa: float
    relative_scatter: float
    slope_pa_per_m: float
    min_pa: float
    max_pa: float
    normal_stress_pa: float
    n: int
    window_m: tuple[float, float]

    def as_dict(self) -> dict:
        d = asdict(self)
        d["window_m"] = list(self.window_m)
        return d


def residual_strength(displacement, shear_stress, window=(0.060, 0.100),
                      normal_stress=None) -> ResidualStrength:
    """Residual strength: the mean of ``shear_stress`` where ``window[0] <= u <= window[1]``.

    Raises:
        ConfigError: when the arrays differ in length, the window is empty or
            holds no sample.
    """
    u = np.asarray(displacement, float)
    t = np.asarray(shear_stress, float)
    if u.shape != t.shape or u.ndim != 1:
        raise ConfigError(f"displacement {u.shape} and shear stress {t.shape} must be 1-D "
                          "arrays of the same length")
    lo, hi = float(window[0]), float(window[1])
    if not lo < hi:
        raise ConfigError(f"window = {window} must satisfy lo < hi (m)")
    sel = (u >= lo - 1e-12) & (u <= hi + 1e-12) & np.isfinite(t)
    n = int(sel.sum())
    if n == 0:
        raise ConfigError(f"no shear-stress sample in the window {lo}-{hi} m (data reach "
                          f"{u.max() if len(u) else float('nan')} m)")
    ts = t[sel]
    mean = float(ts.mean())
    std = float(ts.std(ddof=1)) if n > 1 else 0.0
    slope = float(np.polyfit(u[sel], ts, 1)[0]) if n > 2 else 0.0
    sig = float("nan")
    if normal_stress is not None:
        s = np.asarray(normal_stress, float)
        if s.shape != u.shape:
            raise ConfigError("normal stress must have the same length as displacement")
        sig = float(s[sel].mean())
    return ResidualStrength(
        shear_stress_pa=mean, std_pa=std, sem_pa=std / math.sqrt(n),
        relative_scatter=std / abs(mean) if mean != 0 else float("inf"),
        slope_pa_per_m=slope, min_pa=float(ts.min()), max_pa=float(ts.max()),
        normal_stress_pa=sig, n=n, window_m=(lo, hi))


def peak_strength(displacement, shear_stress) -> tuple[float, float]:
    """(peak shear stress, displacement at the peak)."""
    u = np.asarray(displacement, float)
    t = np.asarray(shear_stress, float)
    if len(t) == 0:
        raise ConfigError("empty shear-stress curve")
    k = int(np.nanargmax(t))
    return float(t[k]), float(u[k])
