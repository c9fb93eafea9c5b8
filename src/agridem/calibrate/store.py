"""The results store of a campaign: one SQLite file, ``DIR/store.sqlite``.

Every simulation of a campaign is one row of ``tasks``, keyed by the SHA-256 of
(lab test, canonical config JSON, agridem version) (:func:`agridem.calibrate.tasks.task_key`).
A row goes ``pending -> running -> done | failed``; a campaign run again reuses
every ``done`` row and re-runs the rest. The file is in WAL mode (readers never
wait for the writer) and every change is one short transaction with a busy
timeout, so two drivers (two shells, two nodes on a shared file system that
supports locks) can run campaigns on the same store at once.

A driver registers itself in ``drivers`` (host, pid, the process's start time, a
heartbeat) and marks the rows it claims with its id (``owner``). A ``running`` row
whose owner is gone (killed with ``kill -9``, its node lost) is not done: the next
driver claims it again (:meth:`ResultStore.claim`). On the owner's host, "gone" is
"no process with that pid and start time"; elsewhere it is "no heartbeat for
:data:`STALE_S` seconds".

Schema (``PRAGMA user_version`` = :data:`SCHEMA_VERSION`)::

    tasks(key TEXT PRIMARY KEY, test, label, config JSON, version,
          status pending|running|done|failed, attempts, created, started, finished,
          wall_s, cpu_s, host, worker, owner, summary JSON, observables JSON, out, error)
    drivers(id TEXT PRIMARY KEY, host, pid, proc_start, started, heartbeat)
"""
from __future__ import annotations

import json
import math
import os
import socket
import sqlite3
import time
import uuid
from collections.abc import Iterable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from agridem.errors import ConfigError

__all__ = ["ResultStore", "Row", "STATUSES", "SCHEMA_VERSION", "STALE_S", "STORE_NAME"]

STORE_NAME = "store.sqlite"
SCHEMA_VERSION = 1
STATUSES = ("pending", "running", "done", "failed")
#: A driver on another host without a heartbeat for this long is taken as gone.
STALE_S = 120.0
#: How long a statement waits for another driver's transaction before failing.
BUSY_TIMEOUT_MS = 60_000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tasks (
    key TEXT PRIMARY KEY,
    test TEXT NOT NULL,
    label TEXT NOT NULL DEFAULT '',
    config TEXT NOT NULL,
    version TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'pending'
        CHECK (status IN ('pending', 'running', 'done', 'failed')),
    attempts INTEGER NOT NULL DEFAULT 0,
    created REAL NOT NULL,
    started REAL,
    finished REAL,
    wall_s REAL,
    cpu_s REAL,
    host TEXT,
    worker TEXT,
    owner TEXT,
    summary TEXT,
    observables TEXT,
    out TEXT,
    error TEXT
);
CREATE INDEX IF NOT EXISTS tasks_status ON tasks (status);
CREATE TABLE IF NOT EXISTS drivers (
    id TEXT PRIMARY KEY,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    proc_start REAL,
    started REAL NOT NULL,
    heartbeat REAL NOT NULL
);
"""


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), None if there is none."""
    try:
        import psutil

        return float(psutil.Process(pid).create_time())
    except Exception:  # noqa: BLE001 - psutil missing, no such process, access denied
        return None


def _alive(pid: int, proc_start: float | None) -> bool:
    """A process ``pid`` exists on this host and (when known) started at ``proc_start``."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    if proc_start is None:
        return True
    now = _process_start(pid)
    # A reused pid belongs to a process that started later.
    return now is None or abs(now - proc_start) < 1.0


def _one_line(text: str, limit: int = 500) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


def _dumps(data) -> str:
    from agridem.lab.base import jsonable

    return json.dumps(jsonable(data), sort_keys=True, allow_nan=False, default=str)


@dataclass
class Row:
    """One task of the store, its JSON columns decoded."""

    key: str
    test: str
    label: str
    config: dict
    version: str
    status: str
    attempts: int
    created: float
    started: float | None
    finished: float | None
    wall_s: float | None
    cpu_s: float | None
    host: str | None
    worker: str | None
    owner: str | None
    summary: dict | None
    observables: dict | None
    out: str | None
    error: str | None

    @classmethod
    def from_sql(cls, r: sqlite3.Row) -> "Row":
        d = dict(r)
        for name in ("config", "summary", "observables"):
            d[name] = json.loads(d[name]) if d[name] is not None else None
        return cls(**d)


def _wal_mode(db: sqlite3.Connection) -> str:
    """Switch ``db`` to WAL and return the journal mode it is in.

    The switch needs an exclusive lock, and SQLite answers a connection that holds a
    shared lock while asking for one with SQLITE_BUSY at once, without its busy
    handler (to avoid a deadlock). Drivers that open a new store together hit that, so
    the switch is retried here, up to the busy timeout.
    """
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    pause = 0.005
    while True:
        try:
            return db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                raise
            if time.monotonic() > deadline:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 0.2)


class ResultStore:
    """The SQLite store of a campaign (``path``: the file, or the campaign folder).

    Each method is one transaction; the connection is this object's and not shared
    between threads. ``driver=True`` registers this process as a driver (needed to
    claim tasks); a reader (``agridem campaign status``) leaves it False.
    """

    def __init__(self, path, *, driver: bool = False):
        path = Path(path)
        if path.is_dir() or path.suffix != ".sqlite":
            path = path / STORE_NAME
        self.path = path
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.db = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_MS / 1000,
                                      isolation_level=None, check_same_thread=False)
        except (OSError, sqlite3.Error) as exc:
            raise ConfigError(f"campaign store = {str(path)!r}: cannot open it ({exc})") from None
        self.db.row_factory = sqlite3.Row
        self.db.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        mode = _wal_mode(self.db)
        if str(mode).lower() != "wal":  # pragma: no cover - a file system without shared memory
            raise ConfigError(f"campaign store = {str(path)!r}: WAL mode refused ({mode})")
        self.db.execute("PRAGMA synchronous = NORMAL")
        with self.transaction():
            for stmt in _SCHEMA.split(";"):
                if stmt.strip():
                    self.db.execute(stmt)
            version = self.db.execute("PRAGMA user_version").fetchone()[0]
            if version == 0:
                self.db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            elif version != SCHEMA_VERSION:
                raise ConfigError(f"campaign store = {str(path)!r}: schema version {version}, "
                                  f"this agridem reads {SCHEMA_VERSION}")
        self.host = socket.gethostname()
        self.driver_id: str | None = None
        if driver:
            self._register()

    # ------------------------------------------------------------------ plumbing
    @contextmanager
    def transaction(self):
        """``BEGIN IMMEDIATE`` ... ``COMMIT`` (rolled back on error): one writer at a time."""
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield self.db
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    def close(self) -> None:
        if self.driver_id is not None:
            with self.transaction():
                self.db.execute("DELETE FROM drivers WHERE id = ?", (self.driver_id,))
            self.driver_id = None
        self.db.close()

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ drivers
    def _register(self) -> None:
        self.driver_id = f"{self.host}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        now = time.time()
        with self.transaction():
            self.db.execute("INSERT INTO drivers VALUES (?, ?, ?, ?, ?, ?)",
                            (self.driver_id, self.host, os.getpid(),
                             _process_start(os.getpid()), now, now))

    def heartbeat(self) -> None:
        """Tell other drivers this one is alive (the campaign calls it while it waits)."""
        if self.driver_id is not None:
            with self.transaction():
                self.db.execute("UPDATE drivers SET heartbeat = ? WHERE id = ?",
                                (time.time(), self.driver_id))

    def _owner_alive(self, owner: str | None) -> bool:
        if owner is None:
            return False
        if owner == self.driver_id:
            return True
        r = self.db.execute("SELECT host, pid, proc_start, heartbeat FROM drivers WHERE id = ?",
                            (owner,)).fetchone()
        if r is None:
            return False
        if r["host"] == self.host:
            return _alive(int(r["pid"]), r["proc_start"])
        return time.time() - float(r["heartbeat"]) < STALE_S

    # ------------------------------------------------------------------ tasks
    def add(self, tasks: Iterable[tuple[str, str, str, dict, str]]) -> None:
        """Insert (key, test, label, config, version) rows not yet in the store."""
        now = time.time()
        with self.transaction():
            self.db.executemany(
                "INSERT OR IGNORE INTO tasks (key, test, label, config, version, status, "
                "created) VALUES (?, ?, ?, ?, ?, 'pending', ?)",
                [(k, t, lbl, _dumps(c), v, now) for k, t, lbl, c, v in tasks])

    def get(self, key: str) -> Row | None:
        r = self.db.execute("SELECT * FROM tasks WHERE key = ?", (key,)).fetchone()
        return Row.from_sql(r) if r is not None else None

    def rows(self, keys: Iterable[str] | None = None) -> list[Row]:
        """Every row (in insertion order), or those of ``keys``."""
        if keys is None:
            return [Row.from_sql(r) for r in self.db.execute(
                "SELECT * FROM tasks ORDER BY rowid")]
        found = {}
        for key in keys:
            row = self.get(key)
            if row is not None:
                found[key] = row
        return list(found.values())

    def claim(self, keys: Iterable[str], retry_failed: bool = True) -> tuple[list[str], list[str]]:
        """Mark for this driver the tasks of ``keys`` that are to be computed.

        Returns ``(claimed, elsewhere)``: ``claimed`` are now ``running`` under this
        driver (pending, failed when ``retry_failed``, or running under a driver that
        is gone); ``elsewhere`` are running under another live driver.
        """
        if self.driver_id is None:
            raise RuntimeError("a read-only ResultStore cannot claim tasks")
        claimed, elsewhere = [], []
        now = time.time()
        with self.transaction():
            for key in dict.fromkeys(keys):
                r = self.db.execute("SELECT status, owner FROM tasks WHERE key = ?",
                                    (key,)).fetchone()
                if r is None or r["status"] == "done":
                    continue
                if r["status"] == "failed" and not retry_failed:
                    continue
                if r["status"] == "running" and self._owner_alive(r["owner"]):
                    if r["owner"] != self.driver_id:
                        elsewhere.append(key)
                    continue
                self.db.execute(
                    "UPDATE tasks SET status = 'running', owner = ?, attempts = attempts + 1, "
                    "started = ?, finished = NULL, error = NULL WHERE key = ?",
                    (self.driver_id, now, key))
                claimed.append(key)
        return claimed, elsewhere

    def finish(self, key: str, result: dict) -> None:
        """Store a finished task's result (``summary``, ``observables``, timings, where)."""
        with self.transaction():
            self.db.execute(
                "UPDATE tasks SET status = 'done', finished = ?, wall_s = ?, cpu_s = ?, host = ?, "
                "worker = ?, summary = ?, observables = ?, out = ?, error = NULL, owner = NULL "
                "WHERE key = ? AND status != 'done'",
                (time.time(), result.get("wall_s"), result.get("cpu_s"), result.get("host"),
                 result.get("worker"), _dumps(result.get("summary") or {}),
                 _dumps(result.get("observables") or {}), result.get("out"), key))

    def fail(self, key: str, error: str, result: dict | None = None) -> None:
        """Store a failed task with its one-line ``error`` (a done row is left alone)."""
        result = result or {}
        with self.transaction():
            self.db.execute(
                "UPDATE tasks SET status = 'failed', finished = ?, wall_s = ?, host = ?, "
                "worker = ?, error = ?, owner = NULL WHERE key = ? AND status != 'done'",
                (time.time(), result.get("wall_s"), result.get("host"), result.get("worker"),
                 _one_line(error), key))

    def release(self, keys: Iterable[str]) -> None:
        """Give back this driver's unfinished claims (a campaign stopped early)."""
        with self.transaction():
            self.db.executemany(
                "UPDATE tasks SET status = 'pending', owner = NULL WHERE key = ? AND owner = ? "
                "AND status = 'running'", [(k, self.driver_id) for k in keys])

    # ------------------------------------------------------------------ status
    def counts(self) -> dict:
        """Tasks per status, a running task of a gone driver counted as pending."""
        out = dict.fromkeys(STATUSES, 0)
        stale = 0
        for r in self.db.execute("SELECT status, owner FROM tasks"):
            status = r["status"]
            if status == "running" and not self._owner_alive(r["owner"]):
                status, stale = "pending", stale + 1
            out[status] += 1
        out["total"] = sum(out[s] for s in STATUSES)
        out["interrupted"] = stale
        return out

    def times(self) -> dict:
        """Wall and CPU seconds of the done tasks, their mean and the running tasks' ages."""
        r = self.db.execute("SELECT COUNT(*) AS n, SUM(wall_s) AS wall, SUM(cpu_s) AS cpu, "
                            "AVG(wall_s) AS mean FROM tasks WHERE status = 'done'").fetchone()
        now = time.time()
        ages = [now - float(x["started"]) for x in self.db.execute(
            "SELECT started, owner FROM tasks WHERE status = 'running'")
            if x["started"] is not None and self._owner_alive(x["owner"])]
        mean = r["mean"]
        return {"done": int(r["n"]), "wall_s": float(r["wall"] or 0.0),
                "cpu_s": float(r["cpu"] or 0.0),
                "mean_wall_s": float(mean) if mean is not None else math.nan,
                "running_ages_s": ages}
