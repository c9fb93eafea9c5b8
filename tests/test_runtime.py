"""What importing agridem does to the process (agridem/__init__.py)."""
import json
import os
import subprocess
import sys

PROBE = """
import json, sys
import numpy as np
import agridem
from numba import njit
from agridem.bench import build_b1

sim = build_b1(300)
sim.run(3)
skipped = "scipy.linalg" not in sys.modules

@njit
def dot(a, b):
    return np.dot(a, b)

a = np.arange(12.0).reshape(3, 4)
b = np.arange(8.0).reshape(4, 2)
print(json.dumps({"skipped": skipped, "dot_ok": bool(np.array_equal(dot(a, b), a @ b)),
                  "pos": sim.balls.pos.sum()}))
"""


def _probe(**env) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                         env={**os.environ, **env}, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_numba_does_not_import_scipy_linalg_and_blas_still_works():
    plain = _probe()
    assert plain["skipped"], "numba imported scipy.linalg after all (16 MiB)"
    assert plain["dot_ok"]  # np.dot in jitted code imports BLAS when it compiles
    kept = _probe(AGRIDEM_NUMBA_BLAS="1")
    assert not kept["skipped"]
    assert kept["pos"] == plain["pos"]  # the same bits either way
