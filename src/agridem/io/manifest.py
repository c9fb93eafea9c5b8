"""Run manifest: what produced a result, so that it can be reproduced and compared.

``manifest.json`` records the command and its full configuration, the seed, the
agridem version and git commit (when the package runs from a git checkout), the
versions of the numerical dependencies, the machine (platform, CPU model and
count), the numba thread count and the wall time.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import socket
import subprocess
import sys
from pathlib import Path

from agridem._version import __version__

__all__ = ["build_manifest", "write_manifest", "git_info", "machine_info"]


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        r = subprocess.run(["git", "--no-optional-locks", *args], cwd=cwd, capture_output=True,
                           text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def git_info() -> dict:
    """Commit hash and dirty flag of the checkout agridem runs from (read-only git calls)."""
    here = Path(__file__).resolve().parent
    commit = _git(["rev-parse", "HEAD"], here)
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git(["status", "--porcelain", "--untracked-files=no"], here)
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine_info() -> dict:
    return {"hostname": socket.gethostname(), "platform": platform.platform(),
            "machine": platform.machine(), "cpu_model": _cpu_model(),
            "cpu_count": os.cpu_count(), "python": sys.version.split()[0]}


def _versions() -> dict:
    out = {"agridem": __version__}
    for name in ("numpy", "numba", "scipy", "pandas", "matplotlib"):
        try:
            mod = __import__(name)
            out[name] = getattr(mod, "__version__", "unknown")
        except ImportError:
            out[name] = None
    return out


def build_manifest(command: str, config: dict, seed: int | None = None,
                   wall_s: float | None = None, threads: int | None = None,
                   extra: dict | None = None) -> dict:
    """The manifest as a dict (see module docstring)."""
    if threads is None:
        try:
            import numba

            threads = numba.get_num_threads()
        except ImportError:
            threads = None
    return {
        "command": command,
        "argv": sys.argv,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "version": __version__,
        "git": git_info(),
        "seed": seed,
        "config": config,
        "machine": machine_info(),
        "threads": threads,
        "versions": _versions(),
        "wall_s": wall_s,
        **({"extra": extra} if extra else {}),
    }


def write_manifest(path, command: str, config: dict, seed: int | None = None,
                   wall_s: float | None = None, threads: int | None = None,
                   extra: dict | None = None) -> dict:
    """Write ``manifest.json`` (atomically) and return it."""
    m = build_manifest(command, config, seed, wall_s, threads, extra)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(m, indent=2, default=str))
    os.replace(tmp, path)
    return m
