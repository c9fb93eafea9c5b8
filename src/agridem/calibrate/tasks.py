"""One task of a campaign: its key, its canonical config, and what a worker runs.

A task is (lab test, full config, code version) -> result. Its key is the SHA-256 of
the canonical JSON of those three (:func:`task_key`): the config as its
:class:`~agridem.lab.base.LabConfig` normalises it (tuples as lists, every float
field a float, so ``k=10000`` and ``k=1e4`` are one task), without ``threads``
(a run's result is bitwise the same for any thread count, so the thread count is
the worker's business, not the task's).

:func:`execute` is what a Dask worker calls: the lab run in that process
(``workers=1``: Dask gives the parallelism over tasks) with the worker's numba
threads, into the task's own folder. When the run ends its result is kept in
``task.json`` in that folder, so a driver killed after the run and before it
stored the result gets it back without computing it again.

Besides the lab tests (:data:`agridem.lab.LAB_TESTS`) a task may be of a kind
registered in :data:`TASK_KINDS` (``"module:function"``, imported by the worker),
as the cheap ``"synthetic"`` kind that the tests and a first check of a cluster
set-up use.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
import signal
import socket
import sys
import time
import types
from contextlib import contextmanager
from pathlib import Path

from agridem._version import __version__
from agridem.errors import AgridemError, ConfigError

__all__ = ["TASK_KINDS", "canonical_config", "task_key", "execute", "one_line_error",
           "run_synthetic", "synthetic_phi", "RESULT_FILE"]

#: Task kinds besides the lab tests: name -> "module:function(config, out) -> (summary,
#: observables)".
TASK_KINDS: dict[str, str] = {"synthetic": "agridem.calibrate.tasks:run_synthetic"}

#: The finished task's result, in its output folder.
RESULT_FILE = "task.json"


def _lab_tests() -> tuple[str, ...]:
    from agridem.lab import LAB_TESTS

    return LAB_TESTS


def _check_test(test: str) -> None:
    if test not in _lab_tests() and test not in TASK_KINDS:
        raise ConfigError(f"test = {test!r} is not one of "
                          f"{', '.join((*_lab_tests(), *TASK_KINDS))}")


def _coerce_floats(cfg) -> dict:
    """``cfg.to_dict()`` with every whole number of a ``float`` field as a float."""
    import dataclasses

    d = cfg.to_dict()
    for f in dataclasses.fields(cfg):
        kind = str(f.type)
        v = d.get(f.name)
        if kind.startswith("float") and isinstance(v, int) and not isinstance(v, bool):
            d[f.name] = float(v)
        elif kind.startswith("tuple[float") and isinstance(v, list):
            d[f.name] = [float(x) if isinstance(x, int) and not isinstance(x, bool) else x
                         for x in v]
    return d


def canonical_config(test: str, config: dict) -> dict:
    """The config as the store keeps it (validated: a bad field is a one-line error)."""
    _check_test(test)
    if test not in _lab_tests():
        from agridem.lab.base import jsonable

        return jsonable(dict(config))
    from agridem.lab import lab_test

    cls = lab_test(test).config_class
    d = _coerce_floats(cls.from_dict(dict(config)))
    if "threads" in d:
        d["threads"] = None
    return d


def task_key(test: str, config: dict, version: str = __version__) -> str:
    """SHA-256 (hex) of the test, the canonical config (sorted JSON) and the version."""
    blob = json.dumps({"test": test, "config": config, "version": version}, sort_keys=True,
                      separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()


def one_line_error(exc: BaseException) -> str:
    """An exception as one line: agridem's own messages as they are, others with their type."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if isinstance(exc, AgridemError) else f"{type(exc).__name__}: {text}"


# ============================================================================ in the worker
def _worker_name() -> str:
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name if w.name is not None else w.address)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


@contextmanager
def _as_task():
    """The lab run's main-script guard told that this is a task, not the script's re-import.

    A LocalCluster worker is spawned: it imported the driver's script as ``__mp_main__``
    when it started, and the lab runs' guard reads that name as "this call happens while
    the worker re-imports the script". Here the import is over; the guard sees a plain
    ``__main__`` for the length of the run (a worker runs one task at a time).
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__name__", "") != "__mp_main__":
        yield
        return
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


def _kept_result(out: Path, key: str) -> dict | None:
    try:
        data = json.loads((out / RESULT_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("key") == key else None


def _run_lab(test: str, config: dict, out: Path, threads: int | None,
             share: int | None) -> tuple[dict, dict]:
    import agridem.lab as lab
    from agridem.lab.runner import default_threads, set_threads

    cls = lab.lab_test(test).config_class
    cfg = cls.from_dict(dict(config))
    if threads is None:
        n = getattr(cfg, "n_particles", 0)
        threads = default_threads(n, 1)
        if share is not None and threads > 1:
            threads = share
    set_threads(threads)
    if "threads" in cfg.to_dict():
        cfg = cfg.with_params(threads=threads)
    with _as_task():
        result = lab.run(cfg, out=out, workers=1, progress=False)
    return dict(result.summary), dict(result.observables)


def execute(key: str, test: str, config: dict, out: str, threads: int | None = None,
            share: int | None = None) -> dict:
    """Run one task here and return its record (``status`` ``done`` or ``failed``).

    ``threads``: numba threads for the run; None: one for a small specimen, else
    ``share`` (this worker's share of its machine's cores) or all the cores.

    Never raises for a failing simulation or config: the error comes back as one line
    in the record, so that the campaign stores it and goes on.
    """
    from agridem.lab.runner import write_json

    t0, c0 = time.perf_counter(), time.process_time()
    where = {"host": socket.gethostname(), "worker": _worker_name(), "out": str(out)}
    path = Path(out)
    kept = _kept_result(path, key)
    if kept is not None:
        return {**kept, **where, "kept": True}
    try:
        path.mkdir(parents=True, exist_ok=True)
        if test in TASK_KINDS:
            module, name = TASK_KINDS[test].split(":")
            summary, observables = getattr(importlib.import_module(module), name)(config, path)
        else:
            summary, observables = _run_lab(test, config, path, threads, share)
    except Exception as exc:  # noqa: BLE001 - every failure is the task's, kept in one line
        return {"key": key, "status": "failed", "error": one_line_error(exc),
                "wall_s": time.perf_counter() - t0, **where}
    record = {"key": key, "status": "done", "summary": summary, "observables": observables,
              "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, **where}
    write_json(path / RESULT_FILE, record)
    return record


# ============================================================================ synthetic kind
def run_synthetic(config: dict, out: Path) -> tuple[dict, dict]:
    """A cheap task for tests and for checking a cluster: a smooth phi(mu, mu_roll, k).

    ``config``: ``mu``, ``mu_roll``, ``k`` (defaults 0.3, 0, 1e4), ``seed``, ``sleep_s``
    (wall time to spend), ``fail`` (raise a ConfigError), ``die_once`` (the worker
    process kills itself the first time). Every execution appends a line to
    ``out/executions.log``, so a test can count them.
    """
    log = Path(out) / "executions.log"
    first = not log.exists()
    with open(log, "a") as fh:
        fh.write(f"{os.getpid()} {time.time():.6f}\n")
    time.sleep(float(config.get("sleep_s", 0.0)))
    if config.get("die_once") and first:
        os.kill(os.getpid(), signal.SIGKILL)  # a worker killed mid-task (out of memory, ...)
    if config.get("fail"):
        raise ConfigError(f"synthetic task failed on purpose (x = {config.get('mu')})")
    mu = float(config.get("mu", 0.3))
    mu_roll = float(config.get("mu_roll", 0.0))
    k = float(config.get("k", 1e4))
    seed = int(config.get("seed", 1))
    phi = synthetic_phi(mu, mu_roll, k, seed)
    sigma = [float(s) for s in config.get("pressures", (12.5e3, 25e3, 50e3))]
    tau = [s * math.tan(math.radians(phi)) for s in sigma]
    observables = {"phi_deg": phi, "normal_stress_pa": sigma, "residual_shear_stress_pa": tau,
                   "shear_stress_pa": tau, "cohesion_pa": 0.0, "r2": 1.0}
    return {"test": "synthetic", **observables, "seed": seed, "pid": os.getpid()}, observables


def synthetic_phi(mu: float, mu_roll: float = 0.0, k: float = 1e4, seed: int = 1) -> float:
    """The synthetic kind's angle: rises with mu to a plateau, with mu_roll and log k."""
    scatter = 0.2 * math.sin(12.9898 * seed)
    return (12.0 + 20.0 * math.tanh(2.5 * mu) + 15.0 * math.tanh(4.0 * mu_roll)
            + 3.0 * math.log10(k / 1e4) + scatter)
