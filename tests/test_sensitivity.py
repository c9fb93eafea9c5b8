"""One-at-a-time sensitivity (issue 26) and the commands' one-line errors.

The table and the figure are checked on the cheap ``synthetic`` task kind, through a
real campaign (one task per value and normal stress); the paper's defaults come from
Table 3 (agridem/data/materials.toml).
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from agridem.calibrate.campaign import Campaign
from agridem.calibrate.sensitivity import base_params, default_values, sensitivity
from agridem.calibrate.tasks import synthetic_phi
from agridem.errors import ConfigError


@pytest.fixture(scope="module")
def client():
    """One LocalCluster of two workers for the module (its start and imports paid once)."""
    from agridem.calibrate.cluster import local_cluster

    cluster, client = local_cluster(2)
    yield client
    client.close()
    cluster.close()


def test_defaults_are_table_3():
    assert base_params("rst", "flax") == {"k": 7.5e4, "mu": 0.1, "mu_roll": 0.0}
    # the DST's base is the residue's RST-calibrated set (Table 6)
    assert base_params("dst", "flax") == {"k": 1.0e4, "mu": 0.425, "mu_roll": 0.0}
    ks = default_values("k")
    assert ks[0] == 7.5e2 and ks[-1] == 1.0e5 and 2.5e3 in ks  # Figure 8's jump
    mus = default_values("mu")
    assert mus[0] == 0.025 and mus[-1] == 0.75
    with pytest.raises(ConfigError, match="param"):
        default_values("damping")


def test_sensitivity_table_and_figure(tmp_path, client):
    values = [0.1, 0.3, 0.6]
    pressures = (12.5e3, 25e3, 50e3)
    with Campaign(tmp_path / "c", progress=False, client=client) as campaign:
        res = sensitivity(campaign, "synthetic", "flax", "mu", values, pressures=pressures,
                          k=2e4)
        with pytest.raises(ConfigError, match="out of range"):
            sensitivity(campaign, "synthetic", "flax", "k", [1e4, -1.0])
    table = res.table
    assert list(table.columns[:7]) == ["param", "value", "normal_stress_pa", "shear_stress_pa",
                                       "phi_deg", "cohesion_pa", "r2"]
    assert len(table) == len(values) * len(pressures)
    assert res.base == {"k": 2e4, "mu_roll": 0.0}
    for v, group in table.groupby("value"):
        phi = synthetic_phi(v, 0.0, 2e4)
        assert list(group["normal_stress_pa"]) == list(pressures)
        assert group["phi_deg"].iloc[0] == pytest.approx(phi, abs=1e-9)
        assert group["shear_stress_pa"].iloc[2] == pytest.approx(
            50e3 * math.tan(math.radians(phi)))
        assert group["r2"].iloc[0] == pytest.approx(1.0)
    # the stress rises with mu at every normal stress
    for _, group in table.groupby("normal_stress_pa"):
        assert group.sort_values("value")["shear_stress_pa"].is_monotonic_increasing
    files = res.write(tmp_path / "out")
    assert files == ["sensitivity_synthetic_mu.csv", "sensitivity_synthetic_mu.json",
                     "sensitivity_synthetic_mu.png"]
    data = json.loads((tmp_path / "out" / files[1]).read_text())
    assert data["param"] == "mu" and len(data["rows"]) == 9
    assert (tmp_path / "out" / files[2]).stat().st_size > 10_000


def cli(capsys, *args) -> tuple[int, str, str]:
    """``agridem ARGS`` in this process (as the entry point: errors as one line, exit 2)."""
    from agridem.cli import main

    with pytest.raises(SystemExit) as stop:
        main(list(args))
    out = capsys.readouterr()
    return stop.value.code or 0, out.out, out.err


def test_commands_report_bad_options_in_one_line(tmp_path, capsys):
    cases = [
        (("sensitivity", "--test", "ucs"), "--test = 'ucs'"),
        (("sensitivity", "--param", "mu", "--values", "0.1,x"), "--values: 'x'"),
        (("sensitivity", "--param", "k", "--values", "0"), "--values: k = 0.0 is out of range"),
        (("sensitivity", "--material", "barley"), "unknown material 'barley'"),
        (("calibrate", "--params", "mu,damping"), "--params = 'damping'"),
        (("calibrate", "--tolerance", "0"), "--tolerance = 0.0 is out of range"),
        (("calibrate", "--target-rst", "95"), "--target-rst = 95.0 is out of range"),
        (("calibrate", "--material", "sandy-loam"), "calibrate takes a crop residue"),
        (("campaign", "status", str(tmp_path / "none")), "no store.sqlite there"),
    ]
    for args, message in cases:
        extra = ("--out", str(tmp_path / "o")) if args[0] != "campaign" else ()
        code, _, err = cli(capsys, *args, *extra)
        lines = err.strip().splitlines()
        assert code == 2, (args, err)
        assert len(lines) == 1 and message in lines[0], (args, err)
    assert not (tmp_path / "o" / "store.sqlite").exists()  # refused before any work


def test_campaign_status_command(tmp_path, capsys, client):
    from agridem.calibrate.campaign import Task

    with Campaign(tmp_path, progress=False, client=client) as campaign:
        campaign.run([Task("synthetic", {"mu": 0.2}, "ok"),
                      Task("synthetic", {"mu": 0.1, "fail": True}, "broken")])
    code, out, _ = cli(capsys, "campaign", "status", str(tmp_path))
    assert code == 0
    assert "tasks done" in out and "estimated time left" in out
    assert "failed: broken: synthetic task failed on purpose (x = 0.1)" in out
    p = subprocess.run([sys.executable, "-m", "agridem.cli", "campaign", "status",
                        str(tmp_path), "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert (s["done"], s["failed"], s["total"]) == (1, 1, 2)


def test_morris_screening_ranks_the_parameters(tmp_path, client):
    """On the synthetic phi, k's effect is exactly 3 deg per decade (no interaction), so
    mu* = 3 log10(range) and sigma = 0; mu and mu_r are non-linear (sigma > 0)."""
    from agridem.calibrate.morris import morris

    with Campaign(tmp_path / "c", progress=False, client=client) as campaign:
        res = morris(campaign, "synthetic", "flax", trajectories=3, pressures=(25e3, 50e3))
        with pytest.raises(ConfigError, match="trajectories"):
            morris(campaign, "synthetic", "flax", trajectories=1)
    table = res.table.set_index("param")
    assert len(res.samples) == 3 * (3 + 1)
    assert table.loc["k", "mu_star"] == pytest.approx(3.0 * math.log10(1e5 / 7.5e2))
    assert table.loc["k", "sigma"] == pytest.approx(0.0, abs=1e-9)
    assert table.loc["mu", "mu_star"] > 0 and table.loc["mu_roll", "mu_star"] > 0
    assert list(res.samples["phi_deg"]) == pytest.approx(
        [synthetic_phi(m, r, k) for k, m, r in res.samples[["k", "mu", "mu_roll"]].values])
    files = res.write(tmp_path / "out")
    assert all((tmp_path / "out" / f).is_file() for f in files)
