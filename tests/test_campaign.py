"""The campaign runner of issue 26: task keys, the SQLite store, Dask, kills and sharing.

Most tasks are of the cheap ``synthetic`` kind (agridem.calibrate.tasks): a smooth
phi(mu) after a short sleep, each execution logged in its folder, so that a test can
count what ran. One test runs real (tiny) ring shear tasks through a LocalCluster of
one and of two workers and compares their summaries bit for bit.
"""
from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agridem.calibrate.campaign import Campaign, Task, status
from agridem.calibrate.store import ResultStore
from agridem.calibrate.tasks import canonical_config, synthetic_phi, task_key
from agridem.errors import ConfigError

DRIVER = '''
import json, sys
from agridem.calibrate.campaign import Campaign, Task

if __name__ == "__main__":
    folder, first, last, sleep, workers = sys.argv[1:6]
    tasks = [Task("synthetic", {"mu": 0.05 * i, "sleep_s": float(sleep)}, f"t{i}")
             for i in range(int(first), int(last))]
    with Campaign(folder, workers=int(workers), progress=False) as campaign:
        out = campaign.run(tasks)
    print(json.dumps([[o.key, o.status, o.reused, o.summary.get("phi_deg")] for o in out]))
'''


def executions(folder: Path) -> dict[str, int]:
    """Times each task's synthetic run was executed, by key prefix."""
    return {p.parent.name: len(p.read_text().splitlines())
            for p in (folder / "runs").glob("*/executions.log")}


def driver(tmp_path: Path, folder: Path, first: int, last: int, sleep: float,
           workers: int) -> subprocess.Popen:
    script = tmp_path / "driver.py"
    script.write_text(DRIVER)
    return subprocess.Popen([sys.executable, str(script), str(folder), str(first), str(last),
                             str(sleep), str(workers)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def done_keys(folder: Path) -> set[str]:
    db = folder / "store.sqlite"
    if not db.exists():
        return set()
    try:
        with sqlite3.connect(db, timeout=5) as con:
            return {r[0] for r in con.execute("SELECT key FROM tasks WHERE status = 'done'")}
    except sqlite3.OperationalError:  # the schema is not there yet
        return set()


# ============================================================================ keys
def test_task_key_is_the_canonical_config_and_version():
    from agridem.lab import lab_test

    cfg = lab_test("rst").quick_config(material="flax")
    a = Task("rst", cfg.with_params(k=10000).to_dict())
    b = Task("rst", cfg.with_params(k=1e4, threads=2).to_dict())
    c = Task("rst", cfg.with_params(k=1e4, mu=0.3).to_dict())
    assert a.key == b.key != c.key  # 10000 == 1e4; threads do not change a result
    assert len(a.key) == 64 and a.canonical["threads"] is None
    assert task_key("rst", a.canonical, "0.0.0") != a.key
    with pytest.raises(ConfigError, match="mu"):
        Task("rst", {**cfg.to_dict(), "mu": -1.0}).key
    with pytest.raises(ConfigError, match="xst"):
        canonical_config("xst", {})


# ============================================================================ store
def test_store_statuses_claims_and_gone_owners(tmp_path):
    with ResultStore(tmp_path, driver=True) as store:
        store.add([(k, "synthetic", k, {"mu": i}, "v") for i, k in enumerate("abcd")])
        store.add([("a", "synthetic", "again", {"mu": 9}, "v")])  # kept as it was
        assert store.get("a").config == {"mu": 0} and store.get("a").status == "pending"
        claimed, elsewhere = store.claim(["a", "b", "c"])
        assert claimed == ["a", "b", "c"] and elsewhere == []
        store.finish("a", {"summary": {"x": 1}, "observables": {"phi_deg": 2.0}, "wall_s": 3.0,
                           "cpu_s": 2.5, "host": "h", "worker": "w", "out": "o"})
        store.fail("b", "line one\n  line two")
        row = store.get("a")
        assert (row.status, row.summary, row.observables, row.attempts) == \
            ("done", {"x": 1}, {"phi_deg": 2.0}, 1)
        assert store.get("b").error == "line one line two"
        assert store.claim(["a"]) == ([], [])  # done is done
        assert store.claim(["b"], retry_failed=False) == ([], [])
        counts = store.counts()
        assert (counts["done"], counts["failed"], counts["running"], counts["pending"]) == \
            (1, 1, 1, 1)
        # another driver whose process is gone: its running task counts as not done
        dead = subprocess.Popen([sys.executable, "-c", "pass"])
        dead.wait()
        with store.transaction() as db:
            db.execute("INSERT INTO drivers VALUES ('gone', ?, ?, NULL, 0, 0)",
                       (store.host, dead.pid))
            db.execute("INSERT INTO drivers VALUES ('far', 'another-host', 1, NULL, 0, ?)",
                       (time.time(),))
            db.execute("UPDATE tasks SET status = 'running', owner = 'gone' WHERE key = 'c'")
            db.execute("UPDATE tasks SET status = 'running', owner = 'far' WHERE key = 'd'")
        assert store.counts()["interrupted"] == 1
        claimed, elsewhere = store.claim(["c", "d"])
        assert claimed == ["c"] and elsewhere == ["d"]  # 'far' beats its heart
        assert store.get("c").attempts == 2
    with sqlite3.connect(tmp_path / "store.sqlite") as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert con.execute("SELECT COUNT(*) FROM drivers WHERE id LIKE ?",
                           (f"%:{os.getpid()}:%",)).fetchone()[0] == 0  # unregistered


# ============================================================================ campaigns
def test_campaign_reuses_done_tasks_and_keeps_failures(tmp_path):
    tasks = [Task("synthetic", {"mu": m, "sleep_s": 0.05}, f"mu={m}") for m in (0.1, 0.2, 0.3)]
    bad = Task("synthetic", {"mu": 1.0, "fail": True}, "bad")
    dies = Task("synthetic", {"mu": 0.4, "die_once": True}, "worker killed")
    with Campaign(tmp_path, workers=2, progress=False) as campaign:
        out = campaign.run([*tasks, bad, tasks[0], dies])
        assert [o.status for o in out] == ["done"] * 3 + ["failed", "done", "done"]
        assert out[3].error == "synthetic task failed on purpose (x = 1.0)"
        assert out[4].key == out[0].key and out[0].summary["phi_deg"] == synthetic_phi(0.1)
        # the worker that died was replaced and the task ran again
        assert executions(tmp_path)[out[5].key[:16]] == 2
        assert out[5].summary["phi_deg"] == synthetic_phi(0.4)
        assert all(o.out == tmp_path / "runs" / o.key[:16] for o in out)
        again = campaign.run(tasks)
        assert all(o.reused for o in again)
        assert [o.summary for o in again] == [o.summary for o in out[:3]]
    assert set(executions(tmp_path).values()) <= {1, 2}
    s = status(tmp_path)
    assert (s["done"], s["failed"], s["pending"], s["running"]) == (4, 1, 0, 0)
    assert s["failures"] == [("bad", "synthetic task failed on purpose (x = 1.0)")]
    assert s["estimated_left_s"] == 0.0 and s["mean_wall_s"] > 0


def test_kill_9_of_the_driver_then_the_rerun_finishes_without_repeating(tmp_path):
    folder = tmp_path / "c"
    n = 10
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    proc = driver(tmp_path, folder, 0, n, 0.4, 2)
    try:
        wait_for(lambda: len(done_keys(folder)) >= 2, 90, "two tasks done")
        time.sleep(rng.uniform(0.0, 1.0))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = done_keys(folder)
    assert len(before) < n, f"the campaign ended before the kill (seed {seed})"
    with ResultStore(folder) as store:
        pids = {r.summary["pid"] for r in store.rows() if r.status == "done"}
        assert store.counts()["running"] == 0  # the killed driver's tasks are not running
    # the workers end with their driver: none goes on computing alone
    wait_for(lambda: not any(_exists(p) for p in pids), 15, "the workers to end")
    rerun = driver(tmp_path, folder, 0, n, 0.4, 2)
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    out = json.loads(stdout.splitlines()[-1])
    assert [o[1] for o in out] == ["done"] * n
    assert [o[3] for o in out] == [synthetic_phi(0.05 * i) for i in range(n)]
    assert {o[0] for o in out if o[2]} >= before  # everything done before the kill reused
    runs = executions(folder)
    for key in before:
        assert runs[key[:16]] == 1, f"a finished task ran again (seed {seed})"
    with ResultStore(folder) as store:
        assert all(store.get(k).attempts == 1 for k in before)


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie has ended
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except OSError:
        return False


def test_two_campaigns_share_one_store(tmp_path):
    folder = tmp_path / "shared"
    a = driver(tmp_path, folder, 0, 8, 0.3, 1)
    b = driver(tmp_path, folder, 4, 12, 0.3, 1)
    outs = []
    for proc in (a, b):
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, stderr
        outs.append({o[0]: o for o in json.loads(stdout.splitlines()[-1])})
    both = set(outs[0]) & set(outs[1])
    assert len(both) == 4
    for key in both:
        assert outs[0][key][1:2] == outs[1][key][1:2] == ["done"]
        assert outs[0][key][3] == outs[1][key][3]
    runs = executions(folder)
    assert len(runs) == 12 and set(runs.values()) == {1}  # nothing computed twice
    with sqlite3.connect(folder / "store.sqlite") as con:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert con.execute("SELECT COUNT(*), SUM(attempts) FROM tasks "
                           "WHERE status = 'done'").fetchone() == (12, 12)


def _open_store_at(folder, barrier, results):
    barrier.wait()
    try:
        ResultStore(folder, driver=True).close()
        results.put("ok")
    except Exception as exc:  # reported to the test, not raised in the child
        results.put(repr(exc))


def test_drivers_opening_a_new_store_at_once_all_get_it(tmp_path):
    """The WAL switch of a fresh store is contended: every opener must wait, not fail."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    outcomes = []
    for round_ in range(12):
        barrier, results = ctx.Barrier(6), ctx.Queue()
        procs = [ctx.Process(target=_open_store_at, args=(tmp_path / str(round_), barrier, results))
                 for _ in range(6)]
        for proc in procs:
            proc.start()
        outcomes += [results.get(timeout=60) for _ in procs]
        for proc in procs:
            proc.join(timeout=60)
    assert outcomes == ["ok"] * len(outcomes)


# ============================================================================ real lab tasks
#: What a summary may differ in between two runs of the same config: times, and the
#: pool layout the run reports.
TIMING_KEYS = {"wall_s", "wall_s_per_run", "cpu_s_per_run", "specimen_wall_s",
               "specimen_reused", "threads_per_worker", "workers", "warnings"}


def tiny_rst(mu: float) -> Task:
    from agridem.lab import lab_test

    cfg = lab_test("rst").quick_config(material="flax").with_params(
        mu=mu, pressures=(50e3,), shear_displacement=2e-3, residual_window=(1e-3, 2e-3))
    return Task("rst", cfg.to_dict(), f"mu={mu}")


def test_real_ring_shear_tasks_on_one_and_two_workers_agree_bitwise(tmp_path):
    tasks = [tiny_rst(0.3), tiny_rst(0.5)]
    results = {}
    for workers in (1, 2):  # one first: a fresh kernel cache is compiled once, not twice
        with Campaign(tmp_path / f"w{workers}", workers=workers, progress=False) as campaign:
            out = campaign.run(tasks)
        assert [o.status for o in out] == ["done", "done"], [o.error for o in out]
        results[workers] = out
        for o in out:
            assert (o.out / "summary.json").is_file()
            assert o.summary["mu"] == o.task.config["mu"]
    for one, two in zip(results[1], results[2]):
        physics = set(one.summary) - TIMING_KEYS
        assert {k: one.summary[k] for k in physics} == {k: two.summary[k] for k in physics}
        assert one.observables == two.observables
    assert (results[1][0].observables["residual_shear_stress_pa"]
            != results[1][1].observables["residual_shear_stress_pa"])
    with Campaign(tmp_path / "w1", workers=1, progress=False) as campaign:
        t0 = time.perf_counter()
        again = campaign.run(tasks)
        assert time.perf_counter() - t0 < 5  # from the store: no cluster started
        assert campaign._client is None
    assert all(o.reused for o in again)
    assert [o.summary for o in again] == [o.summary for o in results[1]]


def test_campaign_on_an_existing_scheduler(tmp_path):
    """``scheduler=ADDRESS``: the tasks go to a cluster started elsewhere (here, by hand)."""
    from agridem.calibrate.cluster import connect, local_cluster

    cluster, client = local_cluster(1)
    try:
        with Campaign(tmp_path, scheduler=cluster.scheduler_address, progress=False) as campaign:
            out = campaign.run([Task("synthetic", {"mu": 0.25}, "remote")])
            assert out[0].status == "done" and out[0].summary["phi_deg"] == synthetic_phi(0.25)
        assert client.status == "running"  # the campaign's own client closed, not the cluster
    finally:
        client.close()
        cluster.close()
    with pytest.raises(ConfigError, match="cannot connect to a Dask scheduler"):
        connect("tcp://127.0.0.1:9", timeout_s=1.0)
