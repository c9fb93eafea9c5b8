"""What importing agridem does to the process (agridem/__init__.py)."""
import json
import os
import subprocess
import sys

import pytest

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


def test_a_kernel_calls_its_own_copies_of_its_callees():
    """The callees linked into a caller are internal to it (agridem/__init__.py).

    numba links them in as weak copies, and a weak symbol binds to the first definition
    loaded: the callee's own code in the process that compiled it, the caller's copy in
    one that loads the caller from the cache; under contraction to FMA the two round
    differently (docs/performance.md, "Process settings").
    """
    import llvmlite.binding as ll
    import numpy as np
    from numba import njit

    import agridem  # noqa: F401 - what sets the linkage

    @njit(fastmath={"contract"})
    def callee(x, y, z):
        return x * y + z

    @njit(fastmath={"contract"})
    def caller(a):
        s = 0.0
        for v in a:
            s = callee(v, 0.5, s)
        return s

    a = np.arange(1.0, 9.0)
    assert caller(a) == 18.0
    mine = caller.overloads[caller.signatures[0]].library
    weak = [fn.name for fn in mine._final_module.functions
            if not fn.is_declaration and fn.linkage == ll.Linkage.linkonce_odr]
    assert weak == [], f"weak copies left in the caller's module: {weak[:3]}"
    # What another caller links in is numba's module: the library's own functions weak.
    theirs = callee.overloads[callee.signatures[0]].library._get_module_for_linking()
    name = callee.overloads[callee.signatures[0]].fndesc.llvm_func_name
    assert theirs.get_function(name).linkage == ll.Linkage.linkonce_odr


COMPILE_OR_LOAD = """
import hashlib, sys
from agridem.engine.simulation import Simulation
from agridem.lab.direct_shear import assign_microparameters, consolidate, prepare_beds, shear
from agridem.lab.direct_shear_config import quick_config
cfg = quick_config(residue="flax", box_diameter=0.040, n_soil=323, n_residue=389,
                   shear_strain=0.05, settle_window=500, segments_per_half=32, threads=1,
                   pressures=(12.5e3, 40e3)).resolved()
beds, _ = prepare_beds(cfg, cache_dir=sys.argv[1])
sim = Simulation.load_checkpoint(beds)
assign_microparameters(sim, cfg)
consolidate(sim, cfg, 12.5e3)
out = shear(sim, cfg, 12.5e3)
print(sim.step, hashlib.sha256(sim.balls.pos.tobytes()).hexdigest(),
      float(out["records"][-1]["shear_stress_pa"]).hex())
"""


@pytest.mark.slow
def test_a_run_that_compiles_the_kernels_gives_the_bits_of_one_that_loads_them(tmp_path):
    """The DST box in a process that compiles every kernel, then in one that loads them."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    runs = [subprocess.run([sys.executable, "-c", COMPILE_OR_LOAD, str(tmp_path / "beds")],
                           capture_output=True, text=True, env=env, timeout=1200, check=True)
            .stdout.strip().splitlines()[-1] for _ in range(2)]
    assert runs[0] == runs[1]
