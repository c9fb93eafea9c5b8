"""B1 initial positions are bit-identical to the shared generator's output."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from agridem.bench import b1_layout, b1_positions

GEN = Path(__file__).resolve().parents[1] / "benchmarks" / "b1" / "gen_b1.py"


@pytest.mark.parametrize("n", [2500, 10000])
def test_positions_match_generator(n):
    spec = importlib.util.spec_from_file_location("gen_b1", GEN)
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    pts, side = gen.lattice(n)
    assert side == b1_layout(n)[1]
    assert np.array_equal(np.array(pts), b1_positions(n))
