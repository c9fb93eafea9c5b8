"""Mohr-Coulomb least squares (physics.md 8.3) and residual strength windows."""
from __future__ import annotations

import math

import numpy as np
import pytest

from agridem.analysis.envelope import mohr_coulomb_fit, relative_error
from agridem.analysis.strength import peak_strength, residual_strength
from agridem.errors import ConfigError


def test_fit_reproduces_synthetic_line_exactly():
    phi, c = 26.0, 1.5e3
    sigma = np.array([12.5e3, 25e3, 50e3])
    tau = c + sigma * math.tan(math.radians(phi))
    e = mohr_coulomb_fit(sigma, tau, measured_phi_deg=26.0)
    assert e.phi_deg == pytest.approx(phi, abs=1e-10)
    assert e.cohesion_pa == pytest.approx(c, abs=1e-6)
    assert e.r2 == pytest.approx(1.0, abs=1e-14)
    assert e.relative_error == pytest.approx(0.0, abs=1e-12)
    assert e.n == 3
    np.testing.assert_allclose(e.shear_stress(sigma), tau, rtol=1e-12)


def test_fit_matches_numpy_polyfit_and_r2_definition():
    rng = np.random.default_rng(3)
    sigma = np.array([12.5e3, 25e3, 37.5e3, 50e3])
    tau = 800 + 0.45 * sigma + rng.normal(0, 300, 4)
    e = mohr_coulomb_fit(sigma, tau)
    b, c = np.polyfit(sigma, tau, 1)
    assert e.slope == pytest.approx(b, rel=1e-10)
    assert e.cohesion_pa == pytest.approx(c, rel=1e-9)
    pred = c + b * sigma
    r2 = 1 - ((tau - pred) ** 2).sum() / ((tau - tau.mean()) ** 2).sum()
    assert e.r2 == pytest.approx(r2, rel=1e-10)
    assert e.measured_phi_deg is None and e.relative_error is None


def test_relative_error_matches_paper_table4():
    # Flax: measured 26 deg, simulated 25.8 deg -> RE 0.77 % (Table 4).
    assert 100 * relative_error(25.8, 26.0) == pytest.approx(0.77, abs=0.005)
    e = mohr_coulomb_fit([1e4, 2e4], [1e4 * math.tan(math.radians(25.8)),
                                      2e4 * math.tan(math.radians(25.8))], 26.0)
    assert e.relative_error_pct == pytest.approx(0.769, abs=1e-3)


def test_fit_rejects_bad_input():
    with pytest.raises(ConfigError):
        mohr_coulomb_fit([1e4], [5e3])
    with pytest.raises(ConfigError):
        mohr_coulomb_fit([1e4, 1e4], [5e3, 6e3])
    with pytest.raises(ConfigError):
        mohr_coulomb_fit([1e4, 2e4], [5e3])
    with pytest.raises(ConfigError):
        mohr_coulomb_fit([1e4, float("nan")], [5e3, 6e3])


def test_residual_strength_window_mean_and_scatter():
    u = np.linspace(0, 0.1, 201)
    tau = np.where(u < 0.02, 1e4 * u / 0.02, 1e4) + 100 * np.sin(200 * u)
    r = residual_strength(u, tau, (0.06, 0.1), normal_stress=np.full_like(u, 25e3))
    sel = (u >= 0.06) & (u <= 0.1)
    assert r.shear_stress_pa == pytest.approx(tau[sel].mean())
    assert r.std_pa == pytest.approx(tau[sel].std(ddof=1))
    assert r.n == int(sel.sum())
    assert r.normal_stress_pa == pytest.approx(25e3)
    assert abs(r.slope_pa_per_m) * 0.04 < 0.05 * r.shear_stress_pa
    assert peak_strength(u, tau)[0] == pytest.approx(tau.max())
    with pytest.raises(ConfigError):
        residual_strength(u, tau, (0.2, 0.3))
