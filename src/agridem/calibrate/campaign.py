"""Campaigns: many lab-test runs scheduled on Dask, stored in SQLite, resumable.

A :class:`Task` is one simulation: a lab test's name and its full config
(``LabConfig.to_dict()``). A :class:`Campaign` on a folder runs a list of tasks::

    from agridem.calibrate.campaign import Campaign, Task
    from agridem.lab import lab_test

    if __name__ == "__main__":
        base = lab_test("rst").quick_config(material="flax")
        tasks = [Task("rst", base.with_params(mu=mu).to_dict(), f"mu={mu}")
                 for mu in (0.1, 0.2, 0.4)]
        with Campaign("campaigns/flax") as campaign:
            for outcome in campaign.run(tasks):
                print(outcome.task.label, outcome.summary["phi_deg"])

* Every task's result goes to the results store (``DIR/store.sqlite``,
  :mod:`agridem.calibrate.store`), keyed by the SHA-256 of (test, canonical config,
  agridem version); a task found ``done`` there is reused, not computed again.
* The others run on Dask: by default a ``distributed.LocalCluster`` of one process
  per core, each process one task at a time with its numba threads; with
  ``scheduler=ADDRESS`` on an existing cluster (dask-jobqueue on SLURM:
  docs/calibration.md). Each task runs its lab test with ``workers=1`` into
  ``DIR/runs/<key[:16]>/`` (a task that was killed and runs again in the same folder
  resumes from the lab run's checkpoint there).
* A failing task is stored as ``failed`` with a one-line error and the campaign goes
  on; run again, a failed task is tried again.
* Killed (``kill -9``) at any point, the campaign run again finishes what was left,
  without repeating what was done: a task left ``running`` by a driver that is gone
  is computed again; a task whose run ended but whose driver died before storing it
  is read back from its folder's ``task.json``.
* Two drivers on one store share it: a task running under the other one is awaited,
  not computed twice.

Run it under ``if __name__ == "__main__":``: the LocalCluster's workers are spawned
processes that import the calling script again.
"""
from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from agridem._version import __version__
from agridem.calibrate.store import ResultStore, Row
from agridem.calibrate.tasks import canonical_config, execute, one_line_error, task_key

__all__ = ["Task", "TaskOutcome", "Campaign", "status"]

#: Seconds between two looks at the store while another driver computes a task.
POLL_OTHERS_S = 1.0
#: Seconds between two heartbeats of a driver waiting for its tasks.
HEARTBEAT_S = 10.0


@dataclass
class Task:
    """One simulation: ``test`` (``"rst"``, ``"dst"``, ...), its full ``config`` dict."""

    test: str
    config: dict
    label: str = ""
    _canonical: dict | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def canonical(self) -> dict:
        """The validated, canonical config (what the key is made of and the store keeps)."""
        if self._canonical is None:
            self._canonical = canonical_config(self.test, self.config)
        return self._canonical

    @property
    def key(self) -> str:
        """SHA-256 (hex) of (test, canonical config JSON, agridem version)."""
        return task_key(self.test, self.canonical, __version__)


@dataclass
class TaskOutcome:
    """What a campaign returns for one task (``status``: ``done`` or ``failed``)."""

    key: str
    task: Task
    status: str
    summary: dict
    out: Path
    error: str | None
    wall_s: float
    reused: bool
    observables: dict = field(default_factory=dict)
    cpu_s: float = 0.0


class _Bar:
    """The driver's rich progress bar over tasks (or a line per tenth without one)."""

    def __init__(self, total: int, done: int, enabled: bool, log=None):
        self.total, self.done, self.failed, self.log = total, done, 0, log
        self.bar = None
        if enabled and total > 0:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
            from rich.progress import TimeElapsedColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("campaign"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("tasks, {task.fields[failed]} failed"),
                                TimeElapsedColumn(), TimeRemainingColumn())
            self.task = self.bar.add_task("tasks", total=total, completed=done, failed=0)
            self.bar.start()

    def advance(self, failed: bool) -> None:
        self.done += 1
        self.failed += int(failed)
        if self.bar is not None:
            self.bar.update(self.task, completed=self.done, failed=self.failed)
        elif self.log is not None:
            self.log(f"campaign: {self.done}/{self.total} tasks ({self.failed} failed)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


class Campaign:
    """Tasks on Dask with their results in ``directory/store.sqlite`` (see module doc).

    ``scheduler``: address of an existing Dask scheduler (default: a LocalCluster,
    started at the first task that needs computing). ``workers``: LocalCluster
    processes (default: one per core, or cores // ``threads_per_worker``);
    ``threads_per_worker``: numba threads of each task (default: one for a specimen
    below 2,000 particles, where threads do not pay, else the cores shared out; on an
    existing cluster, all the worker's cores). ``progress``:
    the rich progress bar; ``log``: a function for lines when there is none.
    ``client``: a :class:`distributed.Client` to use (shared by several campaigns;
    not closed by this one).
    """

    def __init__(self, directory, *, scheduler: str | None = None, workers: int | None = None,
                 threads_per_worker: int | None = None, progress: bool = True, log=None,
                 client=None):
        from agridem.lab.runner import prepare_out

        self.directory = prepare_out(directory, "campaign directory")
        self.scheduler = scheduler
        self.progress = progress
        self.log = log
        self.threads = threads_per_worker
        self.share = None  # a task's share of the cores when its threads are not given
        if scheduler is None and client is None:
            from agridem.calibrate.cluster import default_layout

            self.workers, self.share = default_layout(workers, threads_per_worker)
        else:
            self.workers = workers
        self.store = ResultStore(self.directory, driver=True)
        self._cluster = None
        self._client = client
        self._own_client = client is None

    # ------------------------------------------------------------------ cluster
    @property
    def client(self):
        """The Dask client (started on first use)."""
        if self._client is None:
            from agridem.calibrate import cluster

            if self.scheduler is None:
                self._cluster, self._client = cluster.local_cluster(self.workers)
            else:
                self._client = cluster.connect(self.scheduler)
        return self._client

    def close(self) -> None:
        """Stop the LocalCluster (if this campaign started one) and close the store."""
        if self._client is not None and self._own_client:
            self._client.close()
        self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        if self.store is not None:
            self.store.close()
            self.store = None

    def __enter__(self) -> "Campaign":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def out_dir(self, key: str) -> Path:
        """A task's output folder: ``DIR/runs/<key[:16]>``."""
        return self.directory / "runs" / key[:16]

    # ------------------------------------------------------------------ running
    def run(self, tasks, *, retry_failed: bool = True) -> list[TaskOutcome]:
        """Every task's outcome, in the order of ``tasks`` (done ones reused from the store)."""
        tasks = list(tasks)
        by_key = {}
        for t in tasks:
            by_key.setdefault(t.key, t)
        self.store.add([(k, t.test, t.label, t.canonical, __version__)
                        for k, t in by_key.items()])
        claimed, elsewhere = self.store.claim(by_key, retry_failed)
        computed = set(claimed)
        bar = _Bar(len(by_key), len(by_key) - len(claimed) - len(elsewhere), self.progress,
                   self.log)
        try:
            if claimed:
                self._compute(claimed, by_key, bar)
            computed |= self._await_others(elsewhere, by_key, bar)
        except BaseException:
            self.store.release(by_key)
            raise
        finally:
            bar.close()
        rows = {r.key: r for r in self.store.rows(by_key)}
        return [self._outcome(t, rows[t.key], t.key not in computed) for t in tasks]

    def _compute(self, keys: list[str], by_key: dict, bar: _Bar) -> None:
        from distributed import wait

        client = self.client
        futures = {}
        for key in keys:
            t = by_key[key]
            fut = client.submit(execute, key, t.test, t.canonical, str(self.out_dir(key)),
                                self.threads, self.share, key=f"agridem-{t.test}-{key[:12]}-"
                                f"{uuid.uuid4().hex[:6]}", pure=False)
            futures[fut] = key
        pending = set(futures)
        beat = time.monotonic()
        while pending:
            try:
                done, pending = wait(pending, timeout=HEARTBEAT_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in done:
                self._store_result(futures[fut], fut, bar)
            if time.monotonic() - beat >= HEARTBEAT_S:
                self.store.heartbeat()
                beat = time.monotonic()

    def _store_result(self, key: str, fut, bar: _Bar) -> None:
        try:
            record = fut.result()
        except Exception as exc:  # noqa: BLE001 - a killed worker, a lost scheduler task
            record = {"status": "failed", "error": one_line_error(exc)}
        if record.get("status") == "done":
            self.store.finish(key, record)
        else:
            self.store.fail(key, record.get("error") or "unknown error", record)
        bar.advance(record.get("status") != "done")

    def _await_others(self, keys: list[str], by_key: dict, bar: _Bar) -> set[str]:
        """Wait for the tasks another live driver runs; compute those it left behind."""
        waiting, computed = set(keys), set()
        beat = time.monotonic()
        while waiting:
            time.sleep(POLL_OTHERS_S)
            for row in self.store.rows(list(waiting)):
                if row.status in ("done", "failed"):
                    waiting.discard(row.key)
                    bar.advance(row.status == "failed")
            orphans, _ = self.store.claim(list(waiting))
            if orphans:
                waiting -= set(orphans)
                computed |= set(orphans)
                self._compute(orphans, by_key, bar)
            if time.monotonic() - beat >= HEARTBEAT_S:
                self.store.heartbeat()
                beat = time.monotonic()
        return computed

    def _outcome(self, task: Task, row: Row, reused: bool) -> TaskOutcome:
        return TaskOutcome(key=row.key, task=task, status=row.status, summary=row.summary or {},
                           out=Path(row.out) if row.out else self.out_dir(row.key),
                           error=row.error, wall_s=float(row.wall_s or 0.0), reused=reused,
                           observables=row.observables or {}, cpu_s=float(row.cpu_s or 0.0))


# ============================================================================ status
def status(directory) -> dict:
    """Where the campaign in ``directory`` stands (what ``agridem campaign status`` shows).

    ``done``, ``running``, ``failed``, ``pending`` counts (a task left running by a
    driver that is gone counts as pending, also in ``interrupted``), ``total``; the
    wall and CPU seconds of the done tasks, their mean; ``estimated_left_s``: the
    mean wall time times the tasks left (running ones by what their age leaves),
    over the tasks running at once (at least one); ``failures``: (label, error).
    """
    from agridem.errors import ConfigError

    path = Path(directory)
    if not (path / "store.sqlite").is_file():
        raise ConfigError(f"campaign directory = {str(directory)!r}: no store.sqlite there "
                          "(not a campaign folder)")
    with ResultStore(path) as store:
        counts = store.counts()
        times = store.times()
        failures = [(r.label or r.key[:16], r.error or "") for r in store.rows()
                    if r.status == "failed"]
    mean = times["mean_wall_s"]
    running = times["running_ages_s"]
    if mean == mean:  # some task done: a mean to go by
        work = mean * counts["pending"] + sum(max(mean - a, 0.0) for a in running)
        left = work / max(1, len(running)) if counts["pending"] + len(running) else 0.0
    else:
        left = None
    return {**{k: counts[k] for k in ("done", "running", "failed", "pending", "total",
                                      "interrupted")},
            "wall_s": times["wall_s"], "cpu_s": times["cpu_s"],
            "mean_wall_s": mean if mean == mean else None,
            "estimated_left_s": left, "failures": failures, "store": str(path / "store.sqlite")}
