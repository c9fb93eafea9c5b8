"""Checkpoints of a shear test in its output folder: a killed run resumes bitwise.

A ring shear or direct shear run with ``out`` keeps, in ``out/checkpoints``:

* ``run.json``: the test, the hash of its config (every field but ``threads``, which
  does not change a bit of the results) and the agridem version. A run started again
  with the same ``out`` and another config (or version) is refused in one line;
* ``sigma_<p>kPa/``, one folder per normal stress while it runs: ``state_<n>.npz``
  (the engine's checkpoint: balls, contacts, walls, servos, random state),
  ``lab_<n>.npz`` (the procedure's own progress: stage, records so far, the samplers'
  sums, trackers, warnings) and ``latest.json`` naming the last complete pair. A
  checkpoint is written every ``every_s`` seconds of wall time (or every
  ``every_steps`` steps, for tests) at the top of a stage's loop, and when the
  loading ends. The two files first, ``latest.json`` last, each through a temporary
  file and ``os.replace``: a kill at any moment leaves the previous checkpoint or the
  new one, never half of one;
* ``result_<p>kPa.npz``: a finished pressure's whole result (the floats as they are),
  used instead of running it again.

Once the run has written its outputs the stress folders are removed; the results and
``run.json`` stay, so the same command again reuses them and rewrites the outputs.
Saving reads the state and changes nothing, and a loaded checkpoint continues
bitwise (:mod:`agridem.engine.checkpoint`), so a resumed run gives bitwise the
curves and strengths of an uninterrupted one, whatever the thread count.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
import warnings
import zipfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from agridem._version import __version__
from agridem.errors import ConfigError
from agridem.lab.specimen import archive_damage

__all__ = ["RunCheckpoints", "PressureCheckpoint", "config_hash", "read_lab", "write_lab",
           "DEFAULT_EVERY_S", "RESUME_DIR", "object_state", "restore_object", "crack_log_state",
           "restored_crack_log", "recording", "save_at"]

Log = Callable[[str], None]

#: The folder inside ``out``.
RESUME_DIR = "checkpoints"
#: Wall time between two checkpoints of a pressure, seconds.
DEFAULT_EVERY_S = 300.0
#: Config fields that change no bit of a result (left out of the hash).
VOLATILE_FIELDS = ("threads",)
_READ_ERRORS = (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile,
                ConfigError)


def config_hash(cfg) -> str:
    """16 hex digits naming what a run computes: the test and its config (no threads)."""
    fields = {k: v for k, v in cfg.to_dict().items() if k not in VOLATILE_FIELDS}
    blob = json.dumps({"test": cfg.TEST, "config": fields}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _stress_label(stress: float) -> str:
    return f"{stress / 1e3:g}".replace(".", "p")


# ============================================================================ lab files
def _encode(x, arrays: dict):
    """``x`` as JSON with its arrays moved into ``arrays`` (tuples and arrays marked)."""
    if isinstance(x, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = x
        return {"__array__": key}
    if isinstance(x, tuple):
        return {"__tuple__": [_encode(v, arrays) for v in x]}
    if isinstance(x, list):
        return [_encode(v, arrays) for v in x]
    if isinstance(x, dict):
        return {str(k): _encode(v, arrays) for k, v in x.items()}
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def _decode(x, arrays):
    if isinstance(x, list):
        return [_decode(v, arrays) for v in x]
    if isinstance(x, dict):
        if set(x) == {"__array__"}:
            return arrays[x["__array__"]].copy()
        if set(x) == {"__tuple__"}:
            return tuple(_decode(v, arrays) for v in x["__tuple__"])
        return {k: _decode(v, arrays) for k, v in x.items()}
    return x


def _replace_atomically(path: Path, write: Callable[[Any], None], binary: bool = True) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb" if binary else "w") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_lab(path, data: dict) -> None:
    """``data`` (plain values, tuples, numpy arrays) to an ``.npz``, atomically; the floats
    are written by ``repr`` and read back bitwise (NaN and inf included)."""
    arrays: dict[str, np.ndarray] = {}
    meta = json.dumps(_encode(data, arrays))
    arrays["__meta__"] = np.frombuffer(meta.encode(), dtype=np.uint8)
    _replace_atomically(Path(path), lambda fh: np.savez(fh, **arrays))


def read_lab(path) -> dict:
    """What :func:`write_lab` wrote (a damaged file raises OSError, ValueError, ...)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(bytes(arrays.pop("__meta__")).decode())
    return _decode(meta, arrays)


def object_state(obj, names) -> dict:
    """The attributes ``names`` of ``obj`` (a sampler's sums, a tracker's arrays)."""
    return {n: getattr(obj, n) for n in names}


def restore_object(obj, state: dict) -> None:
    for name, value in state.items():
        setattr(obj, name, value)


_CRACK_LISTS = ("step", "time", "ball1", "ball2", "mode")


def crack_log_state(cracks) -> dict:
    """A :class:`~agridem.engine.bonding.CrackLog`'s breakages and the bonds it has seen."""
    return {**object_state(cracks, _CRACK_LISTS), "position": cracks.positions(),
            "seen": cracks._seen}


def restored_crack_log(state: dict):
    from agridem.engine.bonding import CrackLog

    return CrackLog(**{k: list(state[k]) for k in _CRACK_LISTS},
                    position=list(state["position"]), _seen=state["seen"])


# ============================================================================ one pressure
class PressureCheckpoint:
    """The checkpoints of one normal stress (a folder), used inside its job.

    ``due(sim)`` says whether the trigger fired since the last save (``every_s`` of
    wall time, or ``every_steps`` steps); ``save(sim, stage, progress)`` writes one;
    ``load()`` returns the last one, or None (none, or one that cannot be read: then a
    one-line warning and the pressure starts again from the specimen).
    """

    def __init__(self, folder, every_s: float | None = DEFAULT_EVERY_S,
                 every_steps: int | None = None):
        self.folder = Path(folder)
        self.every_s = every_s
        self.every_steps = every_steps
        self.seq = 0
        self._last_step: int | None = None
        self._last_wall = time.perf_counter()
        self.warnings: list[str] = []  # raised by the run before the last restart
        self._caught: list = []

    def spec(self) -> dict:
        """What a job needs to make it again (picklable)."""
        return {"folder": str(self.folder), "every_s": self.every_s,
                "every_steps": self.every_steps}

    @classmethod
    def from_spec(cls, spec: "dict | PressureCheckpoint | None") -> "PressureCheckpoint | None":
        if spec is None or isinstance(spec, PressureCheckpoint):
            return spec
        return cls(spec["folder"], spec.get("every_s"), spec.get("every_steps"))

    def load(self):
        """``(sim, stage, progress)`` of the last checkpoint, or None."""
        from agridem.engine.simulation import Simulation

        latest = self.folder / "latest.json"
        if not latest.is_file():
            return None
        try:
            meta = json.loads(latest.read_text())
            damage = (archive_damage(self.folder / meta["state"], "meta.npy")
                      or archive_damage(self.folder / meta["lab"], "__meta__.npy"))
            if damage is not None:
                raise ValueError(damage)
            sim = Simulation.load_checkpoint(self.folder / meta["state"])
            progress = read_lab(self.folder / meta["lab"])
        except _READ_ERRORS as exc:
            warnings.warn(f"checkpoint {latest.parent} cannot be read ({exc}); running this "
                          "pressure again from the specimen", RuntimeWarning, stacklevel=2)
            return None
        self.seq = int(meta["seq"])
        self._last_step = sim.step
        self._last_wall = time.perf_counter()
        # The run's warnings before the restart: saved again, raised again at the end.
        self.warnings = list(progress.pop("warnings", []))
        return sim, meta["stage"], progress

    def due(self, sim) -> bool:
        if self._last_step is None:
            self._last_step = sim.step
        if self.every_steps and sim.step - self._last_step >= self.every_steps:
            return True
        return (self.every_s is not None
                and time.perf_counter() - self._last_wall >= self.every_s)

    def save(self, sim, stage: str, progress: dict) -> None:
        """Write the state and ``progress`` as the new last checkpoint (atomically)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        old = self.seq
        self.seq += 1
        state, lab = f"state_{self.seq}.npz", f"lab_{self.seq}.npz"
        sim.save_checkpoint(self.folder / state)
        seen = self.warnings + [str(w.message) for w in self._caught]
        write_lab(self.folder / lab, {**progress, "warnings": seen})
        meta = {"seq": self.seq, "stage": stage, "step": sim.step, "state": state, "lab": lab,
                "version": __version__}
        _replace_atomically(self.folder / "latest.json",
                            lambda fh: fh.write(json.dumps(meta)), binary=False)
        for name in (f"state_{old}.npz", f"lab_{old}.npz"):
            with contextlib.suppress(FileNotFoundError):
                (self.folder / name).unlink()
        self._last_step = sim.step
        self._last_wall = time.perf_counter()

    def maybe_save(self, sim, stage: str, progress: Callable[[], dict]) -> None:
        """:meth:`save` when :meth:`due` (``progress`` is called only then)."""
        if self.due(sim):
            self.save(sim, stage, progress())

    @contextlib.contextmanager
    def recording(self):
        """Keep the warnings raised in the block (saved with each checkpoint); raised
        again when it ends, for the job's result."""
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            self._caught = caught
            try:
                yield self
            finally:
                self._caught = []
        for msg in self.warnings:
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def recording(checkpoint: PressureCheckpoint | None):
    """``checkpoint.recording()``, or nothing without a checkpoint."""
    return checkpoint.recording() if checkpoint is not None else contextlib.nullcontext()


def save_at(checkpoint: PressureCheckpoint | None, sim, stage: str,
            progress: Callable[[], dict], force: bool = False) -> None:
    """A checkpoint now (``force``) or when due; nothing without a checkpoint."""
    if checkpoint is None:
        return
    if force:
        checkpoint.save(sim, stage, progress())
    else:
        checkpoint.maybe_save(sim, stage, progress)


# ============================================================================ whole run
class RunCheckpoints:
    """The checkpoints and finished results of a run in ``out/checkpoints``."""

    def __init__(self, folder: Path, every_s: float | None, every_steps: int | None):
        self.folder = folder
        self.every_s = every_s
        self.every_steps = every_steps

    @classmethod
    def open(cls, out_path: Path | None, cfg, every_s: float | None = DEFAULT_EVERY_S,
             every_steps: int | None = None, option: str = "out") -> "RunCheckpoints | None":
        """The run's checkpoints (None without ``out_path`` or with both triggers off).

        A one-line :class:`ConfigError` when the folder holds a run of another config.
        """
        if every_s is not None and not (isinstance(every_s, (int, float)) and every_s >= 0):
            raise ConfigError(f"checkpoint_every_s = {every_s} is out of range (>= 0 s, or "
                              "None for no wall-time trigger)")
        if every_steps is not None and not (isinstance(every_steps, int) and every_steps >= 1):
            raise ConfigError(f"checkpoint_every_steps = {every_steps} is out of range (an "
                              "integer >= 1, or None)")
        if out_path is None or (every_s is None and every_steps is None):
            return None
        folder = Path(out_path) / RESUME_DIR
        run = {"test": cfg.TEST, "config_hash": config_hash(cfg), "version": __version__}
        marker = folder / "run.json"
        if marker.is_file():
            try:
                old = json.loads(marker.read_text())
            except (OSError, ValueError):
                old = None
            if old is not None and {k: old.get(k) for k in run} != run:
                what = ("agridem " + str(old.get("version"))
                        if old.get("config_hash") == run["config_hash"] else
                        f"another {old.get('test')} config (hash {old.get('config_hash')}, "
                        f"this one {run['config_hash']})")
                raise ConfigError(f"{option} = {str(out_path)!r} holds a run of {what}; give "
                                  f"another folder or remove {folder} to start again")
        folder.mkdir(parents=True, exist_ok=True)
        _replace_atomically(marker, lambda fh: fh.write(json.dumps({**run, "config":
                                                                    cfg.to_dict()}, indent=1)),
                            binary=False)
        return cls(folder, every_s, every_steps)

    def _result_path(self, stress: float) -> Path:
        return self.folder / f"result_{_stress_label(stress)}kPa.npz"

    def result(self, stress: float) -> dict | None:
        """The finished result at ``stress``, or None (not finished, or unreadable)."""
        path = self._result_path(stress)
        if not path.is_file():
            return None
        if archive_damage(path, "__meta__.npy") is not None:
            return None
        try:
            return read_lab(path)
        except _READ_ERRORS:
            return None

    def keep_result(self, stress: float, result: dict) -> None:
        write_lab(self._result_path(stress), result)

    def pressure(self, stress: float) -> dict:
        """The spec of the pressure's :class:`PressureCheckpoint` (for its job)."""
        return PressureCheckpoint(self.folder / f"sigma_{_stress_label(stress)}kPa",
                                  self.every_s, self.every_steps).spec()

    def finish(self) -> None:
        """The run's outputs are written: its states are no longer needed."""
        for path in self.folder.glob("sigma_*kPa"):
            shutil.rmtree(path, ignore_errors=True)
