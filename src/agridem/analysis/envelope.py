"""Mohr-Coulomb failure envelope by ordinary least squares (physics.md 8.3).

From ``k >= 2`` pairs ``(sigma_i, tau_i)``::

    b = (k S_st - S_s S_t) / (k S_ss - S_s^2),   c = (S_t - b S_s) / k,   phi = atan(b)
    R^2 = 1 - sum (tau_i - c - b sigma_i)^2 / sum (tau_i - mean tau)^2

and, when a measured friction angle is given, the relative error
``|phi - phi_measured| / phi_measured`` (the paper's Table 4 "RE").
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from agridem.errors import ConfigError

__all__ = ["MohrCoulomb", "mohr_coulomb_fit", "relative_error"]


@dataclass(frozen=True)
class MohrCoulomb:
    """A fitted envelope ``tau = c + sigma tan(phi)``.

    Attributes:
        phi_deg: friction angle (degrees).
        cohesion_pa: intercept ``c`` (Pa).
        slope: ``tan(phi)``.
        r2: coefficient of determination (1 when the points lie on the line; defined
            as 1 for a perfect fit of constant data).
        n: number of points.
        measured_phi_deg: the target angle, or ``None``.
        relative_error: ``|phi - measured| / measured`` as a fraction, or ``None``.
        normal_stress_pa, shear_stress_pa: the fitted points.
    """

    phi_deg: float
    cohesion_pa: float
    slope: float
    r2: float
    n: int
    measured_phi_deg: float | None
    relative_error: float | None
    normal_stress_pa: tuple[float, ...]
    shear_stress_pa: tuple[float, ...]

    @property
    def relative_error_pct(self) -> float | None:
        return None if self.relative_error is None else 100.0 * self.relative_error

    def shear_stress(self, sigma) -> np.ndarray:
        """Envelope shear stress at normal stress ``sigma`` (Pa)."""
        return self.cohesion_pa + self.slope * np.asarray(sigma, float)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["normal_stress_pa"] = list(self.normal_stress_pa)
        d["shear_stress_pa"] = list(self.shear_stress_pa)
        d["relative_error_pct"] = self.relative_error_pct
        return d


def relative_error(value: float, reference: float) -> float:
    """``|value - reference| / |reference|``."""
    if reference == 0:
        raise ConfigError("relative error against a reference of 0 is undefined")
    return abs(value - reference) / abs(reference)


def mohr_coulomb_fit(normal_stress, shear_stress, measured_phi_deg: float | None = None
                     ) -> MohrCoulomb:
    """Least-squares Mohr-Coulomb envelope through ``(sigma_i, tau_i)`` (physics.md 8.3).

    Raises:
        ConfigError: for fewer than two points, unequal lengths, non-finite values
            or a single distinct normal stress (the slope is then undefined).
    """
    s = np.asarray(normal_stress, float).ravel()
    t = np.asarray(shear_stress, float).ravel()
    if s.shape != t.shape:
        raise ConfigError(f"{len(s)} normal stresses but {len(t)} shear stresses")
    k = len(s)
    if k < 2:
        raise ConfigError(f"a Mohr-Coulomb fit needs at least 2 points (got {k}); the paper "
                          "uses 3 normal stresses")
    if not (np.isfinite(s).all() and np.isfinite(t).all()):
        raise ConfigError("normal and shear stresses must be finite")
    ss, st, sss, sst = s.sum(), t.sum(), (s * s).sum(), (s * t).sum()
    den = k * sss - ss * ss
    if not den > 1e-12 * max(sss * k, 1e-300):
        raise ConfigError("all normal stresses are equal: the friction angle is undefined")
    b = (k * sst - ss * st) / den
    c = (st - b * ss) / k
    res = t - c - b * s
    ss_res = float((res * res).sum())
    ss_tot = float(((t - t.mean()) ** 2).sum())
    if ss_tot > 0:
        r2 = 1.0 - ss_res / ss_tot
    else:
        r2 = 1.0 if ss_res <= 1e-24 * max(float((t * t).sum()), 1e-300) else 0.0
    phi = math.degrees(math.atan(b))
    re = None if measured_phi_deg is None else relative_error(phi, measured_phi_deg)
    return MohrCoulomb(phi_deg=phi, cohesion_pa=float(c), slope=float(b), r2=float(r2), n=k,
                       measured_phi_deg=measured_phi_deg, relative_error=re,
                       normal_stress_pa=tuple(float(x) for x in s),
                       shear_stress_pa=tuple(float(x) for x in t))
