"""What every lab test repeats: the process pool over normal stresses, the cores,
the progress bar, the main-module guard and the output files.

A test module prepares its specimen, then hands one job per normal stress to
:func:`run_stresses`; each job is a module-level function (picklable, so that a
spawned worker can import it) called as ``task(report, **kwargs)`` that returns a
plain dict. The runner

* runs the jobs in this process (``workers == 1``) or in a spawned process pool,
  lowest stress first (it needs the most cycles), each worker with
  ``cores // workers`` numba threads, and, as jobs finish, gives the freed cores
  to the workers still running (:func:`share_cores`);
* shows one rich progress bar per stress (:class:`Progress`);
* turns a :class:`~agridem.errors.SimulationError` of a job into one line naming
  its normal stress;
* keeps the warnings a job raised (``result["warnings"]``).

:func:`spawn_guard` is called before any work: a script that starts worker
processes without ``if __name__ == "__main__":`` would be re-imported by every
spawned worker and die there; it runs in one process instead, with a warning.
"""
from __future__ import annotations

import ast
import csv
import json
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from agridem.errors import ConfigError, SimulationError
from agridem.lab.base import jsonable

__all__ = ["Job", "Progress", "run_stresses", "share_cores", "cores_per_worker",
           "default_workers", "default_threads", "spawn_guard", "unguarded_main_call",
           "prepare_out", "write_json", "write_columns_csv", "kpa_label", "check_workers",
           "run_pressures", "finish_run", "machine_cores", "preparation_threads",
           "THREADED_FROM_PARTICLES"]

Log = Callable[[str], None]
T = TypeVar("T")

# Below about this many particles a step is too short for thread dispatch to pay
# (and on a shared machine spinning worker threads cost more than they gain).
THREADED_FROM_PARTICLES = 2000


# ============================================================================ cores
def machine_cores() -> int:
    """The cores this process may run on: its CPU affinity (a batch system's or a
    container's share), else every core of the machine."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def cores_per_worker(workers: int) -> int:
    return max(1, machine_cores() // max(workers, 1))


def preparation_threads(n_particles: int, threads: int | None = None) -> int:
    """numba threads for preparing a specimen: ``threads``, else every core this process
    has (up to the threads numba was started with), one for small specimens.

    The specimen is prepared before the pressures' workers start (or by the one
    worker that needs it), so none of the cores is taken by another job; the engine is
    bitwise thread-independent, so this changes the wall time only.
    """
    if threads is not None:
        return threads
    if n_particles < THREADED_FROM_PARTICLES:
        return 1
    import numba

    return max(1, min(machine_cores(), numba.config.NUMBA_NUM_THREADS))


def default_threads(n_particles: int, workers: int) -> int:
    """numba threads per worker: the cores shared out, one for small specimens."""
    if n_particles < THREADED_FROM_PARTICLES:
        return 1
    return cores_per_worker(workers)


def default_workers(n: int) -> int:
    """One process per job, at most one per core."""
    return max(1, min(n, machine_cores()))


def share_cores(running, workers: int) -> None:
    """Give this worker its share of the cores: ``cores // (jobs still running)``.

    The pressures finish at different times (12.5 kPa needs twice the cycles of 50 kPa);
    a worker left alone then uses the freed cores. Results do not depend on the thread
    count, so this changes the wall time only.
    """
    import numba

    want = min(cores_per_worker(min(workers, int(running.value))),
               numba.config.NUMBA_NUM_THREADS)
    if want != numba.get_num_threads():
        numba.set_num_threads(want)


def set_threads(threads: int | None) -> None:
    """numba threads of this process (clipped to what numba was started with)."""
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


# ============================================================================ main guard
def _is_main_test(test: ast.expr) -> bool:
    """``__name__ == "__main__"`` (either way round)."""
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1
            and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s for s in sides if isinstance(s, ast.Name) and s.id == "__name__"]
    consts = [s for s in sides if isinstance(s, ast.Constant) and s.value == "__main__"]
    return len(names) == 1 and len(consts) == 1


def _same_file(name: str, script: Path) -> bool:
    try:
        return Path(name).resolve() == script
    except (OSError, ValueError):
        return False


def unguarded_main_call(depth: int = 1) -> str | None:
    """The main script's path if this call comes from its top-level code, unguarded.

    Walks up the stack to the frame that runs the main script's module code; if there
    is one (the call happens while the script is being executed, not from a test
    runner, a notebook or ``python -c``), the line it is on is looked up in the
    script's syntax tree: inside an ``if __name__ == "__main__":`` block is guarded.
    Anything that cannot be read counts as guarded (no false alarm).
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or not path:
        return None
    try:
        script = Path(path).resolve()
    except OSError:
        return None
    frame = sys._getframe(depth)
    while frame is not None:
        # The script's own module code (a notebook cell or an exec'd string shares the
        # main namespace but not the file).
        if (frame.f_globals is main.__dict__ and frame.f_code.co_name == "<module>"
                and _same_file(frame.f_code.co_filename, script)):
            break
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        tree = ast.parse(script.read_text())
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and _is_main_test(node.test) and node.body:
            if node.body[0].lineno <= line <= (node.body[-1].end_lineno or line):
                return None
    return str(script)


def spawn_guard(workers: int, what: str, log: Log | None = None) -> int:
    """``workers``, or 1 when worker processes cannot be started from here.

    Spawned workers import the main script again; a script that calls a test at its
    top level, without ``if __name__ == "__main__":``, would run the test again in
    every worker, which fails there. Detected before any work: the jobs then run in
    this process, with a one-line warning saying what to add.
    """
    import multiprocessing as mp

    if mp.parent_process() is not None and getattr(sys.modules.get("__main__"), "__name__",
                                                   "") == "__mp_main__":
        raise ConfigError(f"{what}: called while a worker process re-imports the main script; "
                          'put the call under `if __name__ == "__main__":`')
    if workers <= 1:
        return workers
    script = unguarded_main_call(depth=2)
    if script is None:
        return workers
    msg = (f"{what}: {Path(script).name} calls it without `if __name__ == \"__main__\":`, so "
           f"worker processes cannot be started; running in one process instead (add the "
           "guard to use several)")
    warnings.warn(msg, RuntimeWarning, stacklevel=3)
    if log is not None:
        log(f"warning: {msg}")
    return 1


# ============================================================================ progress
class Progress:
    """A rich progress bar per job (shear progress in ``unit``); silent when disabled.

    ``update(index, stage, value)``: stage ``"shear"`` with the displacement (m),
    any other stage with a fraction (0..1) shown as ``"<stage>ing x%"``. Without a
    bar, ``log`` gets a line every tenth of ``total``.
    """

    def __init__(self, labels: list[str], total: float, enabled: bool = True,
                 log: Log | None = None, unit: str = "mm", scale: float = 1e3):
        self.labels = labels
        self.total = total
        self.scale = scale
        self.unit = unit
        self.bar = None
        self.log = log
        self.logged = [0.0] * len(labels)
        if not enabled:
            return
        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as RichProgress

        self.bar = RichProgress(TextColumn("{task.description}"), BarColumn(),
                                TextColumn("{task.fields[stage]}"),
                                TextColumn("{task.completed:.1f}/{task.total:.0f} " + unit),
                                TimeElapsedColumn())
        self.tasks = [self.bar.add_task(label, total=total * scale, stage="waiting")
                      for label in labels]
        self.bar.start()

    def update(self, index: int, stage: str, value: float) -> None:
        if self.bar is None:
            step = 0.1 * self.total
            due = value >= self.logged[index] + step - 1e-9
            if self.log is not None and stage == "shear" and due:
                self.logged[index] = value
                self.log(f"  {self.labels[index]}: {value * self.scale:.0f} / "
                         f"{self.total * self.scale:g} {self.unit}")
            return
        if stage == "shear":
            self.bar.update(self.tasks[index], completed=value * self.scale, stage="shearing")
        else:
            self.bar.update(self.tasks[index], stage=f"{stage}ing {100 * value:.0f}%")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


# ============================================================================ jobs
@dataclass
class Job:
    """One normal stress of a test: ``task(report, **kwargs)`` returns a plain dict."""

    index: int
    stress: float
    kwargs: dict


def _run_job(task, kwargs: dict, stress: float, label: str, report) -> dict:
    """Call ``task`` with its warnings kept and a physics failure named by its stress."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = task(report, **kwargs)
        except SimulationError as exc:
            raise SimulationError(f"{label} at sigma = {stress / 1e3:g} kPa: {exc}") from None
    result["warnings"] = [str(w.message) for w in caught]
    return result


def _pool_worker(task, kwargs: dict, stress: float, label: str, queue, index: int,
                 running=None, workers: int = 1) -> dict:
    def report(stage: str, value: float) -> None:
        if queue is not None:
            queue.put((index, stage, value))
        if running is not None:
            share_cores(running, workers)

    return _run_job(task, kwargs, stress, label, report)


def run_stresses(task, jobs: list[Job], *, workers: int, bar: Progress, label: str,
                 finished: Callable[[int, dict], None], share: bool) -> None:
    """Run every job; ``finished(index, result)`` as each one ends (in this process).

    ``share``: the workers take the freed cores as jobs finish.
    """
    if workers == 1:
        for job in jobs:
            def report(stage, value, i=job.index):
                bar.update(i, stage, value)
            finished(job.index, _run_job(task, job.kwargs, job.stress, label, report))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing.managers import SyncManager

    from agridem.workers import die_with_parent

    ctx = mp.get_context("spawn")  # numba's threading layers are not fork-safe
    # The manager and the workers end with this process, even when it is killed.
    tie = (os.getpid(),)
    manager = SyncManager(ctx=ctx)
    manager.start(die_with_parent, tie)
    with manager:
        queue = manager.Queue()
        running = manager.Value("i", len(jobs)) if share else None
        # Lowest stress first: it needs the most cycles (1/sqrt(sigma)).
        order = sorted(jobs, key=lambda job: job.stress)
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                 initializer=die_with_parent, initargs=tie) as pool:
            futures = {pool.submit(_pool_worker, task, job.kwargs, job.stress, label, queue,
                                   job.index, running, workers): job.index for job in order}
            pending = set(futures)
            while pending:
                while not queue.empty():
                    bar.update(*queue.get())
                done = {f for f in pending if f.done()}
                for f in done:
                    if running is not None:
                        running.value = running.value - 1
                    finished(futures[f], f.result())
                pending -= done
                time.sleep(0.2)
            while not queue.empty():
                bar.update(*queue.get())


def check_workers(workers: int | None, n: int) -> int:
    """``workers`` (default: one per job, at most one per core), or a one-line error."""
    workers = default_workers(n) if workers is None else workers
    if not (isinstance(workers, int) and workers >= 1):
        raise ConfigError(f"workers = {workers} is out of range (an integer >= 1)")
    return workers


def run_pressures(task, cfg, shared: dict, *, workers: int, threads: int, out_path: Path | None,
                  progress: bool, log: Log | None, label: str, measure: str,
                  resume=None) -> list[dict]:
    """One job per normal stress of ``cfg.pressures``; their results, in that order.

    Each job is called with ``config``, ``stress``, ``snapshot_dir`` (under
    ``out_path/vtk`` when ``cfg.snapshots``), ``threads`` and the ``shared`` keyword
    arguments (the specimen). As a job ends its line is logged (``measure`` names the
    result's stress dict: ``residual`` or ``critical``) and, with ``out_path``, its
    result is kept as ``partial_<p>kPa.json`` so that a long run that dies keeps it.
    With ``resume`` (:class:`agridem.lab.resume.RunCheckpoints`) a pressure finished by
    an earlier run is taken from it, and each job gets its ``checkpoint``.
    """
    say = log or (lambda s: None)
    results: list[dict | None] = [None] * len(cfg.pressures)

    def finished(i: int, r: dict, reused: bool = False) -> None:
        results[i] = r
        say(f"sigma = {cfg.pressures[i] / 1e3:g} kPa " + ("reused" if reused else "done")
            + f": {measure} tau = {r[measure]['shear_stress_pa'] / 1e3:.3f} kPa, I_max = "
            f"{r['inertial_number_max']:.2g}, {r['wall_s']:.0f} s"
            + (f" (resumed at step {r['resumed_at_step']})" if r.get("resumed_at_step") else ""))
        if resume is not None and not reused:
            resume.keep_result(cfg.pressures[i], r)
        if out_path is not None:
            write_json(out_path / f"partial_{kpa_label(cfg.pressures[i])}kPa.json",
                       {k: v for k, v in r.items() if k != "records"}, indent=1)

    def snap_dir(i: int) -> str | None:
        if out_path is None or not cfg.snapshots:
            return None
        return str(out_path / "vtk" / f"sigma_{kpa_label(cfg.pressures[i])}kPa")

    def extra(p: float) -> dict:
        return {} if resume is None else {"checkpoint": resume.pressure(p)}

    done = {i: resume.result(p) for i, p in enumerate(cfg.pressures)} if resume else {}
    jobs = [Job(i, p, {"config": cfg.to_dict(), "stress": p, **shared,
                       "snapshot_dir": snap_dir(i), "threads": threads, **extra(p)})
            for i, p in enumerate(cfg.pressures) if done.get(i) is None]
    bar = Progress([f"sigma = {p / 1e3:g} kPa" for p in cfg.pressures],
                   cfg.shear_displacement, enabled=progress, log=None if progress else log)
    share = cfg.threads is None and cfg.n_particles >= THREADED_FROM_PARTICLES
    for i, r in done.items():
        if r is not None:
            finished(i, r, reused=True)
            bar.update(i, "shear", cfg.shear_displacement)
    try:
        run_stresses(task, jobs, workers=workers, bar=bar, label=label, finished=finished,
                     share=share)
    finally:
        bar.close()
    return results


def finish_run(results: list[dict], assemble: Callable[[], T], write: Callable[[T, Path], None],
               out_path: Path | None) -> T:
    """What a run does after the pool: the jobs' warnings raised here, the result, the files.

    The warnings point at the caller of the test's run function (``stacklevel=3``).
    """
    for r in results:
        for w in r.get("warnings", []):
            warnings.warn(w, RuntimeWarning, stacklevel=3)
    result = assemble()
    if out_path is not None:
        write(result, out_path)
    return result


# ============================================================================ outputs
def prepare_out(out, option: str = "out") -> Path | None:
    """``out`` as a created, writable folder, or a one-line :class:`ConfigError`."""
    if out is None:
        return None
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".agridem-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(f"{option} = {str(out)!r}: cannot create or write the output folder "
                          f"({reason}); give a folder you can write to") from None
    return path


def kpa_label(stress: float) -> str:
    """``12500.0`` -> ``"12p5"`` (file names)."""
    return f"{stress / 1e3:g}".replace(".", "p")


def write_json(path: Path, data: dict, indent: int = 2) -> None:
    """Write ``data`` as JSON (numpy scalars as numbers, inf/nan as null), atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(jsonable(data), indent=indent, default=str))
    os.replace(tmp, path)


def write_columns_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """A CSV of equal-length columns: floats with 9 significant digits, the rest as int."""
    names = list(columns)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(columns[n] for n in names)):
            w.writerow([f"{x:.9g}" if isinstance(x, (float, np.floating)) else int(x)
                        for x in row])
