"""Worker processes end with the run that started them (agridem.workers)."""
import os
import signal
import subprocess
import sys
import time

import pytest

PARENT = """
import multiprocessing as mp, os, sys, time
from concurrent.futures import ProcessPoolExecutor
from agridem.workers import die_with_parent
if __name__ == "__main__":
    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(1, mp_context=ctx, initializer=die_with_parent,
                               initargs=(os.getpid(),))
    print(pool.submit(os.getpid).result(), flush=True)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return not any(line.startswith("State:") and "Z" in line.split()[1] for line in f)
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_stops_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)  # no chance to shut the pool down
        parent.wait(10)
        deadline = time.time() + 20
        while _alive(worker) and time.time() < deadline:
            time.sleep(0.1)
        assert not _alive(worker)
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_worker_of_a_parent_already_gone_does_not_start():
    code = ("import os, sys; from agridem.workers import die_with_parent; "
            "die_with_parent(int(sys.argv[1])); print('started')")
    own = subprocess.run([sys.executable, "-c", code, str(os.getpid())],
                         capture_output=True, text=True, timeout=60)
    assert own.returncode == 0 and own.stdout.strip() == "started"
    other = subprocess.run([sys.executable, "-c", code, str(os.getpid() + 1)],
                           capture_output=True, text=True, timeout=60)
    assert other.returncode == 1 and other.stdout == ""
