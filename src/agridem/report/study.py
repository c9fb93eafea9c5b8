"""A study directory, read back: what ``agridem paper`` ran and where its results lie.

The report is built from files alone, so that it can be rebuilt (or built from a
study run elsewhere, on a cluster) without running anything. A study directory holds
``study.json``, the index :func:`write_index` writes, which names:

* ``runs``: lab-test result folders (``summary.json`` and the CSV curves a run of
  ``agridem rst`` / ``agridem dst`` writes), each with its ``test`` (``rst`` / ``dst``),
  ``material`` and ``role`` (``calibrated``: at the calibrated microparameters;
  ``paper``: at the paper's Table 6);
* ``sensitivity``: one CSV per analysis (columns ``param, value, normal_stress_pa,
  shear_stress_pa`` and, where fitted, ``phi_deg, cohesion_pa, r2``);
* ``calibrations``: one ``calibration.json`` per residue (read by
  :func:`calibration_entry`, which accepts the calibration layer's keys);
* ``provenance``, ``reductions`` (what ``--quick`` left out), ``failures``.

Paths in the index are relative to the study directory (absolute ones are kept).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agridem.errors import ConfigError

__all__ = ["FORMAT", "LabRun", "Sensitivity", "Calibration", "Study", "load_study",
           "load_run", "calibration_entry", "write_index"]

#: ``study.json``'s format name and version.
FORMAT = ("agridem-paper-study", 1)


@dataclass
class LabRun:
    """One lab test's result folder: its ``summary`` and its curves (pandas, every
    pressure's records, ``normal_stress_target_pa`` telling them apart)."""

    test: str
    material: str
    role: str
    path: Path
    summary: dict
    curves: Any

    @property
    def phi_deg(self) -> float | None:
        return _number(self.summary.get("phi_deg"))

    @property
    def stress_key(self) -> str:
        """The summary's window stress: residual (ring shear) or critical state (direct)."""
        return "residual_shear_stress_pa" if self.test == "rst" else "shear_stress_pa"


@dataclass
class Sensitivity:
    """One one-at-a-time analysis: ``param`` varied on ``test`` for ``material``."""

    test: str
    material: str
    param: str
    table: Any  # pandas.DataFrame
    path: Path
    figure: str = ""
    fixed: dict = field(default_factory=dict)


@dataclass
class Calibration:
    """What a residue's calibration found, in the report's words (see
    :func:`calibration_entry`)."""

    material: str
    params: dict  # k, mu, mu_roll (the calibrated values; absent = not calibrated)
    phi_rst_deg: float | None
    phi_dst_deg: float | None
    target_rst_deg: float | None
    target_dst_deg: float | None
    reached: dict  # test -> bool
    messages: list  # unreachable targets, ranges, notes
    intervals: dict  # param or angle -> [lo, hi] from the seed scatter
    n_runs: int | None
    wall_s: float | None
    cpu_s: float | None
    history: Any  # pandas.DataFrame or None
    path: Path
    raw: dict


@dataclass
class Study:
    """A study directory read back (see the module docstring)."""

    root: Path
    index: dict
    runs: list[LabRun]
    sensitivity: list[Sensitivity]
    calibrations: dict[str, Calibration]

    def run(self, test: str, material: str, role: str) -> LabRun | None:
        for r in self.runs:
            if (r.test, r.material, r.role) == (test, material, role):
                return r
        return None

    @property
    def residues(self) -> list[str]:
        return list(self.index.get("residues") or [])


def _number(x) -> float | None:
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _resolve(root: Path, p: str | Path) -> Path:
    p = Path(p)
    return p if p.is_absolute() else root / p


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{what}: {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{what}: {path} is not valid JSON ({exc.msg}, line {exc.lineno})"
                          ) from None


def _one_folder(path: Path, test: str | None):
    import pandas as pd

    summary = _read_json(path / "summary.json", "lab result")
    test = test or {"ring_shear": "rst", "direct_shear": "dst"}.get(summary.get("test"), "")
    frames = []
    for stress in summary.get("normal_stress_pa") or []:
        label = f"{stress / 1e3:g}".replace(".", "p")
        csv = path / f"{test}_sigma_{label}kPa.csv"
        if csv.exists():
            df = pd.read_csv(csv)
            df.insert(0, "normal_stress_target_pa", float(stress))
            frames.append(df)
    return test, summary, frames


def _merge(summaries: list[dict], test: str) -> dict:
    """One summary of several folders that each ran some of the normal stresses (a
    campaign runs one pressure per task): per-pressure lists joined in stress order,
    the rest from the first, the envelope fitted again through all the pressures."""
    if len(summaries) == 1:
        return dict(summaries[0])
    from agridem.analysis.envelope import mohr_coulomb_fit

    n = [len(s.get("normal_stress_pa") or []) for s in summaries]
    merged = dict(summaries[0])
    for key, value in summaries[0].items():
        if isinstance(value, list) and len(value) == n[0] and key != "residual_window_m" \
                and key != "critical_window_m":
            merged[key] = [v for s, m in zip(summaries, n)
                           for v in (s.get(key) if isinstance(s.get(key), list)
                                     and len(s.get(key)) == m else [None] * m)]
    merged["warnings"] = [w for s in summaries for w in s.get("warnings") or []]
    merged["wall_s"] = sum(_number(s.get("wall_s")) or 0.0 for s in summaries)
    order = sorted(range(len(merged["normal_stress_pa"])),
                   key=lambda i: merged["normal_stress_pa"][i])
    total = len(order)
    for key, value in merged.items():
        if isinstance(value, list) and len(value) == total and key != "warnings":
            merged[key] = [value[i] for i in order]
    stress = "residual_shear_stress_pa" if test == "rst" else "shear_stress_pa"
    sig = merged.get("normal_stress_measured_pa") or merged["normal_stress_pa"]
    if total >= 2 and all(v is not None for v in merged.get(stress) or [None]):
        fit = mohr_coulomb_fit(sig, merged[stress], merged.get("measured_phi_deg"))
        merged.update(phi_deg=fit.phi_deg, cohesion_pa=fit.cohesion_pa, r2=fit.r2,
                      relative_error=fit.relative_error)
        if merged.get("inertial_number_per_run"):
            merged["inertial_number_max"] = max(x for x in merged["inertial_number_per_run"]
                                                if x is not None)
    return merged


def load_run(paths, test: str | None = None, material: str | None = None,
             role: str = "") -> LabRun:
    """A lab result: ``summary.json`` and every ``<test>_sigma_<p>kPa.csv`` of one folder,
    or of several folders that ran a test's pressures separately (merged, envelope fitted
    again)."""
    import pandas as pd

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise ConfigError("lab result: no folder given")
    summaries, frames = [], []
    for path in paths:
        test, summary, fr = _one_folder(path, test)
        summaries.append(summary)
        frames += fr
    summary = _merge(summaries, test)
    material = material or summary.get("material") or summary.get("residue") or ""
    curves = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return LabRun(test, material, role, paths[0], summary, curves)


def _pick(d: dict, *keys, default=None):
    """The first of ``keys`` present in ``d`` (dotted keys reach into sub-dicts)."""
    for key in keys:
        cur: Any = d
        for part in key.split("."):
            if isinstance(cur, dict) and part in cur:
                cur = cur[part]
            else:
                cur = None
                break
        if cur is not None:
            return cur
    return default


def _achieved(data: dict, test: str) -> float | None:
    """The calibration's angle for ``test`` at its final point: the paper-size
    confirmation, else the replicates' mean, else the quick re-check, else the search's."""
    achieved = _pick(data, "achieved_deg", "achieved", default={}) or {}
    interval = (_pick(data, "intervals", default={}) or {}).get(test) or {}
    for value in (achieved.get(f"{test}_full"), interval.get("phi_mean_deg"),
                  achieved.get(f"{test}_recheck_quick"), achieved.get(f"{test}_quick"),
                  achieved.get(f"{test}_phi_deg")):
        if _number(value) is not None:
            return _number(value)
    return None


def _out_of_reach_messages(data: dict) -> tuple[dict, list[str]]:
    reached, messages = {}, []
    for item in data.get("out_of_reach") or []:
        if not isinstance(item, dict):
            messages.append(str(item))
            continue
        test = str(item.get("test", "?"))
        reached[test] = False
        lo, hi = (list(item.get("range_deg") or []) + [None, None])[:2]
        rng = (f"{lo:.1f}-{hi:.1f} deg" if _number(lo) is not None and _number(hi) is not None
               else "not measured")
        prange = item.get("param_range") or []
        messages.append(
            f"{test}: target {item.get('target_deg')} deg is {item.get('direction', 'out of')} "
            f"the range reached by {item.get('parameter_searched')} "
            + (f"in {prange[0]:g}-{prange[1]:g} " if len(prange) == 2 else "")
            + f"({rng}); would reach it: {item.get('would_reach', '?')}")
    return reached, messages


def calibration_entry(data: dict, path: Path, material: str = "") -> Calibration:
    """A ``calibration.json`` (:meth:`agridem.calibrate.calibration.CalibrationResult.to_dict`)
    in the report's words.

    ``parameters`` (mu, mu_roll, k); the angle of each test at the final point
    (:func:`_achieved`); ``targets_deg``; ``out_of_reach`` (the targets not reached,
    with the range measured and what would reach them); ``intervals`` (seed scatter);
    ``evaluations.total``; ``wall_s``, ``cpu_s``. ``history.csv`` beside it, when
    present, is the search's history.
    """
    import pandas as pd

    params = dict(_pick(data, "parameters", "params", default={}) or {})
    params = {k: _number(v) for k, v in params.items() if _number(v) is not None}
    targets = _pick(data, "targets_deg", "targets", default={}) or {}
    reached, messages = _out_of_reach_messages(data)
    for test in targets:
        # A test with no angle was not run (the ring shear's target was out of reach).
        if test not in reached and _achieved(data, test) is not None:
            reached[test] = True
    evaluations = data.get("evaluations") or {}
    history = None
    hist_path = path.parent / "history.csv"
    if hist_path.exists():
        history = pd.read_csv(hist_path)
    return Calibration(
        material=material or str(data.get("material", "")), params=params,
        phi_rst_deg=_achieved(data, "rst") if "rst" in targets else None,
        phi_dst_deg=_achieved(data, "dst") if "dst" in targets else None,
        target_rst_deg=_number(targets.get("rst")), target_dst_deg=_number(targets.get("dst")),
        reached=reached, messages=messages,
        intervals=dict(data.get("intervals") or {}),
        n_runs=evaluations.get("total") if isinstance(evaluations, dict) else None,
        wall_s=_number(data.get("wall_s")), cpu_s=_number(data.get("cpu_s")),
        history=history, path=path, raw=data)


def load_study(root: Path) -> Study:
    """Read ``root/study.json`` and everything it names.

    Raises:
        ConfigError: when the index is missing, of another format, or names a file
            that is not there (one line naming it).
    """
    import pandas as pd

    root = Path(root)
    index = _read_json(root / "study.json", "study")
    if (index.get("format"), index.get("format_version")) != FORMAT:
        raise ConfigError(f"study: {root / 'study.json'} is not a {FORMAT[0]} v{FORMAT[1]} "
                          f"index (format {index.get('format')!r} v{index.get('format_version')})")
    runs = [load_run([_resolve(root, d) for d in (r.get("dirs") or [r["dir"]])], r["test"],
                     r["material"], r.get("role", "")) for r in index.get("runs", [])]
    sens = []
    for s in index.get("sensitivity", []):
        p = _resolve(root, s["table"])
        if not p.exists():
            raise ConfigError(f"study: sensitivity table {p} does not exist")
        sens.append(Sensitivity(s["test"], s["material"], s["param"], pd.read_csv(p), p,
                                str(s.get("figure", "")), dict(s.get("fixed") or {})))
    cals = {}
    for c in index.get("calibrations", []):
        p = _resolve(root, c["file"])
        cals[c["material"]] = calibration_entry(_read_json(p, "calibration"), p,
                                                c["material"])
    return Study(root, index, runs, sens, cals)


def write_index(root: Path, index: dict) -> Path:
    """Write ``root/study.json`` (adds the format; paths under ``root`` made relative)."""
    root = Path(root)
    data = {"format": FORMAT[0], "format_version": FORMAT[1], **index}

    def rel(p):
        p = Path(p)
        try:
            return str(p.resolve().relative_to(root.resolve()))
        except ValueError:
            return str(p)

    for r in data.get("runs", []):
        if "dir" in r:
            r["dir"] = rel(r["dir"])
        if "dirs" in r:
            r["dirs"] = [rel(d) for d in r["dirs"]]
    for s in data.get("sensitivity", []):
        s["table"] = rel(s["table"])
    for c in data.get("calibrations", []):
        c["file"] = rel(c["file"])
    root.mkdir(parents=True, exist_ok=True)
    path = root / "study.json"
    tmp = path.with_name("study.json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str))
    tmp.replace(path)
    return path
