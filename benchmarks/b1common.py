"""Shared helpers for the B1 benchmark scripts (stdlib only).

Used by compare_b1.py and scaling_b1.py: machine description, running one command with its own
wall time and peak RSS (os.wait4 on the child, so the figure belongs to that run alone), and
locating the agridem command line.
"""
import datetime
import json
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
B1DIR = os.path.join(HERE, "b1")
RAW_DIR = os.path.join(HERE, "results", "raw")


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def mem_total_gib():
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    return round(int(line.split()[1]) / 1024.0 ** 2, 1)
    except OSError:
        pass
    return None


def pkg_version(pkg):
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True,
                             text=True, timeout=20)
        return out.stdout.strip() if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def loadavg():
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine_info():
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "nproc": os.cpu_count(),
        "cpus_available": affinity,
        "cpu_model": cpu_model(),
        "mem_total_gib": mem_total_gib(),
        "kernel": platform.release(),
        "os": _os_release(),
        "python": platform.python_version(),
        "loadavg_at_start": loadavg(),
        "packages": {p: pkg_version(p) for p in ("liggghts", "yade", "openmpi-bin")},
    }


def _os_release():
    try:
        with open("/etc/os-release") as f:
            for line in f:
                if line.startswith("PRETTY_NAME="):
                    return line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    return platform.platform()


def run_measured(cmd, cwd, log_path, env=None, timeout=None):
    """Run cmd (list) in cwd, stdout+stderr to log_path. Returns dict with rc, process_s (wall time
    of the whole process, start-up included), maxrss_kb (peak RSS of the largest process in the
    child's tree, from wait4), timed_out, load_before/after."""
    load_before = loadavg()
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        log.write("# cmd: %s\n# cwd: %s\n" % (" ".join(shlex.quote(c) for c in cmd), cwd))
        log.flush()
        try:
            p = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as e:
            return {"rc": None, "error": str(e), "process_s": 0.0, "maxrss_kb": None,
                    "timed_out": False, "load_before": load_before, "load_after": loadavg()}
        timed_out = False
        status = ru = None
        try:
            while True:
                pid, status, ru = os.wait4(p.pid, os.WNOHANG)
                if pid == p.pid:
                    break
                if timeout is not None and time.perf_counter() - t0 > timeout:
                    timed_out = True
                    _kill_group(p.pid)
                    pid, status, ru = os.wait4(p.pid, 0)
                    break
                time.sleep(0.05)
        except BaseException:
            # Ctrl-C / SIGTERM of this script: the child runs in its own session, so end it too
            _kill_group(p.pid)
            try:
                os.wait4(p.pid, 0)
            except OSError:
                pass
            p.returncode = -9
            raise
        p.returncode = os.waitstatus_to_exitcode(status)  # keep Popen from waiting again
    dt = time.perf_counter() - t0
    return {"rc": p.returncode, "process_s": round(dt, 3), "maxrss_kb": ru.ru_maxrss if ru else None,
            "timed_out": timed_out, "load_before": load_before, "load_after": loadavg()}


def _kill_group(pid):
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        pass


def terminate_on_sigterm():
    """Turn SIGTERM into SystemExit so that run_measured ends its child before exiting."""
    def _h(signum, frame):
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, _h)


def agridem_cmd(user_cmd=None):
    """The agridem command line as a list: --agridem-cmd if given, else `agridem` on PATH, else the
    console-script entry point agridem.cli:main run by this interpreter."""
    if user_cmd:
        return shlex.split(user_cmd)
    exe = shutil.which("agridem")
    if exe:
        return [exe]
    return [sys.executable, "-c", "import sys; from agridem.cli import main; sys.exit(main())"]


def read_json(path):
    """The JSON object an agridem run wrote at ``path``, or None (missing, unreadable, not an object)."""
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def tail(path, n=15):
    try:
        with open(path, errors="replace") as f:
            lines = f.readlines()
        return "".join(lines[-n:])
    except OSError:
        return ""
