"""The specimen cache (agridem.lab.specimen.SpecimenCache): a damaged cached specimen is
reported in one line and prepared again; two processes wanting the same specimen at
once prepare it once (the other waits and reads it).

The "specimens" are a few balls: the cache's behaviour does not depend on their size.
"""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from agridem.engine.materials import Material
from agridem.engine.simulation import Simulation
from agridem.lab.specimen import SpecimenCache


class Key:
    """What the cache needs of a config: the key and its hash."""

    def __init__(self, name: str):
        self.name = name

    def specimen_key(self) -> dict:
        return {"name": self.name, "sizes": (1, 2)}

    def specimen_hash(self) -> str:
        return hashlib.sha256(self.name.encode()).hexdigest()[:16]


def tiny_specimen(name: str = "a") -> tuple[Simulation, dict]:
    sim = Simulation(gravity=(0, 0, -9.81))
    sim.add_material(Material("g", kn=1e4, ks=1e4, mu=0.5, density=1000.0))
    sim.add_balls(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3e-3], [0.0, 3e-3, 0.0]]), 1e-3, "g")
    return sim, {"specimen_key": Key(name).specimen_key(), "reused": False}


class Counter:
    def __init__(self):
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return tiny_specimen()


@pytest.fixture
def cache(tmp_path):
    return SpecimenCache(tmp_path / "cache", prefix="test")


def test_cached_specimen_is_reused(cache):
    prepare = Counter()
    path, info = cache.obtain(Key("a"), prepare)
    assert prepare.calls == 1 and info["reused"] is False
    again, info = cache.obtain(Key("a"), prepare)
    assert prepare.calls == 1 and again == path and info["reused"] is True
    assert not list(cache.directory.glob("*.tmp"))


def _truncate(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip_middle(path):
    data = bytearray(path.read_bytes())
    # Inside the first member's data (well before the archive's directory at the end).
    for k in range(200, 240):
        data[k] ^= 0xFF
    path.write_bytes(bytes(data))


def _bad_info(path):
    path.with_suffix(".json").write_text('{"specimen_key": ')


@pytest.mark.parametrize("damage", [_truncate, _flip_middle, _bad_info])
def test_damaged_specimen_is_reported_and_prepared_again(cache, damage):
    prepare = Counter()
    path, _ = cache.obtain(Key("a"), prepare)
    damage(path)
    lines: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # reported through the log, not as a warning
        again, info = cache.obtain(Key("a"), prepare, log=lines.append)
    assert prepare.calls == 2 and info["reused"] is False
    assert len(lines) == 1 and "\n" not in lines[0], lines
    assert lines[0].startswith("warning: cached specimen") and "preparing it again" in lines[0]
    assert Simulation.load_checkpoint(again).n_balls == 3
    assert cache.obtain(Key("a"), prepare)[1]["reused"] is True


def test_info_of_another_specimen_is_not_used(cache):
    prepare = Counter()
    path, _ = cache.obtain(Key("a"), prepare)
    meta = path.with_suffix(".json")
    meta.write_text(json.dumps({"specimen_key": {"name": "b"}}))
    with pytest.warns(RuntimeWarning, match="describes another specimen"):
        cache.obtain(Key("a"), prepare)
    assert prepare.calls == 2


RACE = """
import json, os, sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[3])
from test_specimen_cache import Key, tiny_specimen
from agridem.lab.specimen import SpecimenCache

folder, me = Path(sys.argv[1]), sys.argv[2]
(folder / f"ready_{me}").touch()
while len(list(folder.glob("ready_*"))) < 2:  # both asking at the same moment
    time.sleep(0.01)

def prepare():
    with open(folder / "prepared.txt", "a") as fh:
        fh.write(me + "\\n")
    time.sleep(1.0)  # long enough for the other one to ask meanwhile
    return tiny_specimen("race")

path, info = SpecimenCache(folder / "cache", prefix="race").obtain(Key("race"), prepare)
print(json.dumps({"path": str(path), "reused": info["reused"]}))
"""


def test_two_processes_prepare_one_specimen_once(tmp_path):
    script = tmp_path / "race.py"
    script.write_text(RACE)
    here = str(Path(__file__).parent)
    procs = [subprocess.Popen([sys.executable, str(script), str(tmp_path), str(k), here],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for k in range(2)]
    outs = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    assert (tmp_path / "prepared.txt").read_text().split() in (["0"], ["1"])
    assert outs[0]["path"] == outs[1]["path"]
    assert sorted(o["reused"] for o in outs) == [False, True]
    assert Simulation.load_checkpoint(outs[0]["path"]).n_balls == 3
