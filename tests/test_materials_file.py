"""``--materials FILE``: a user's materials file (e.g. a calibration's materials.toml) laid
over the paper's data, in every lab test."""
import pytest

from agridem.cli import main
from agridem.errors import ConfigError
from agridem.lab.direct_shear_config import DirectShearConfig
from agridem.lab.ring_shear_config import RingShearConfig
from agridem.lab.ucs import UCSConfig
from agridem.presets import get_paper_material

CALIBRATED = """
[materials.flax]
kind = "residue"
mu = { value = 0.8, source = "agridem calibrate" }
rolling_friction = 0.2

[materials.sandy-loam]
kind = "soil"
pb_ten = 2.0e5
"""


@pytest.fixture
def materials(tmp_path):
    path = tmp_path / "materials.toml"
    path.write_text(CALIBRATED)
    return str(path)


def test_the_file_replaces_the_fields_it_gives_and_keeps_the_others(materials):
    pm = get_paper_material("flax", materials)
    paper = get_paper_material("flax")
    assert (pm.material.mu, pm.material.rolling_friction) == (0.8, 0.2)
    assert pm.material.kn == paper.material.kn == 1e4
    assert pm.measured_internal_friction_deg == paper.measured_internal_friction_deg == 26.0
    assert get_paper_material("canola", materials) == get_paper_material("canola")


def test_lab_configs_take_their_materials_from_the_file(materials):
    rst = RingShearConfig(material="flax", materials_file=materials).resolved()
    assert (rst.k, rst.mu, rst.mu_roll, rst.measured_phi_deg) == (1e4, 0.8, 0.2, 26.0)
    # The config's own values win over the file's.
    assert RingShearConfig(materials_file=materials, mu=0.3).resolved().mu == 0.3
    assert RingShearConfig().resolved().mu_roll == 0.0  # the paper's linear model
    dst = DirectShearConfig(residue="flax", materials_file=materials).resolved()
    assert (dst.mu, dst.mu_roll) == (0.8, 0.2)
    assert dst.soil_material().pb_ten == 2.0e5
    assert UCSConfig(materials_file=materials).soil_material().pb_ten == 2.0e5


def test_a_bad_file_is_a_one_line_error_naming_the_option(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[materials.flax]\nmux = 0.8\n")
    with pytest.raises(ConfigError, match="materials_file.*unknown key materials.flax.mux"):
        RingShearConfig(materials_file=str(bad))
    for command in (["rst", "--quick"], ["dst", "--quick"], ["ucs"]):
        with pytest.raises(SystemExit) as stop:
            main(command + ["--materials", str(tmp_path / "none.toml"),
                            "--out", str(tmp_path / "out")])
        assert stop.value.code == 2
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert len(lines) == 1 and "--materials" in lines[0] and "cannot be read" in lines[0]
