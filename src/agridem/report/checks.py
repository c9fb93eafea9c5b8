"""The warnings a reader must see, read from what the runs and calibrations reported.

Nothing is re-measured here: each warning quotes a field of a ``summary.json`` or a
``calibration.json`` (or the study's failures), so that a reader can find it there.

* the runs' own warnings (a stage that did not settle, a shear speed above the
  quasi-static limit, ...);
* an inertial number above the limit (``inertial_number_max`` > ``inertial_number_limit``);
* platen slip in the ring shear (``bottom_slip`` / ``top_slip`` above
  :data:`SLIP_LIMIT` of the imposed rotation, or a band not inside the specimen);
* particles that left the direct shear box, a band away from the shear plane;
* calibration targets out of reach, and calibrated angles outside the tolerance;
* failed tasks.
"""
from __future__ import annotations

from dataclasses import dataclass

from agridem.report.paper_data import paper_residues, relative_error
from agridem.report.study import LabRun, Study

__all__ = ["Warning_", "SLIP_LIMIT", "TOLERANCE", "study_warnings", "run_warnings"]

#: Slip at a ring shear platen, as a fraction of the imposed rotation, above which the
#: band is (partly) at the wall: docs/ring_shear.md measures 1-13 % on good specimens.
SLIP_LIMIT = 0.2
#: The paper's criterion for a calibrated angle (|relative error| < 2 %, sections 4.1.5, 4.2.5).
TOLERANCE = 0.02


@dataclass(frozen=True)
class Warning_:
    """One warning: what it is about (``where``), its ``kind`` and the sentence."""

    where: str
    kind: str
    text: str


def _per_pressure(summary: dict, key: str) -> list:
    v = summary.get(key)
    return v if isinstance(v, list) else []


def _kpa(summary: dict, i: int) -> str:
    stresses = summary.get("normal_stress_pa") or []
    return f"{stresses[i] / 1e3:g} kPa" if i < len(stresses) else f"run {i + 1}"


def run_warnings(run: LabRun) -> list[Warning_]:
    """The warnings of one lab result folder (see the module docstring)."""
    s = run.summary
    where = f"{run.test} {run.material} ({run.role or 'run'}, {run.path.name})"
    out = [Warning_(where, "run", str(w)) for w in s.get("warnings") or []]
    limit = s.get("inertial_number_limit")
    for i, inertial in enumerate(_per_pressure(s, "inertial_number_per_run")):
        if limit and inertial is not None and inertial > limit:
            out.append(Warning_(where, "inertial number",
                                f"{_kpa(s, i)}: inertial number {inertial:.3g} above the "
                                f"quasi-static limit {limit:g} (inertial_number_per_run)"))
    if run.test == "rst":
        for key in ("bottom_slip", "top_slip"):
            for i, slip in enumerate(_per_pressure(s, key)):
                if slip is not None and abs(slip) > SLIP_LIMIT:
                    out.append(Warning_(where, "platen slip",
                                        f"{_kpa(s, i)}: {key} = {slip:.0%} of the imposed "
                                        f"rotation (above {SLIP_LIMIT:.0%})"))
        for i, inside in enumerate(_per_pressure(s, "band_inside")):
            if inside is False:
                out.append(Warning_(where, "platen slip",
                                    f"{_kpa(s, i)}: the largest velocity jump is at a platen, "
                                    "not inside the specimen (band_inside false)"))
    else:
        for i, n in enumerate(_per_pressure(s, "escaped_particles")):
            if n:
                out.append(Warning_(where, "escaped", f"{_kpa(s, i)}: {n} particles left "
                                    "the box (escaped_particles)"))
        for i, at in enumerate(_per_pressure(s, "band_at_shear_plane")):
            if at is False:
                out.append(Warning_(where, "band", f"{_kpa(s, i)}: the band is not at the "
                                    "shear plane (band_at_shear_plane false)"))
        for i, ok in enumerate(_per_pressure(s, "compress_settled")):
            if ok is False:
                out.append(Warning_(where, "run", f"{_kpa(s, i)}: a consolidation stage hit "
                                    "its step limit (compress_settled false)"))
    return out


def _calibration_warnings(study: Study) -> list[Warning_]:
    out = []
    paper = paper_residues()
    for name, cal in study.calibrations.items():
        where = f"calibration {name}"
        for test, ok in cal.reached.items():
            if ok is False:
                out.append(Warning_(where, "target out of reach",
                                    f"{test}: the target was not reached (reached false)"))
        for m in cal.messages:
            out.append(Warning_(where, "calibration", m))
        if name not in paper:
            continue
        tol = cal.raw.get("tolerance") or TOLERANCE
        for test, phi, measured in (("rst", cal.phi_rst_deg, paper[name].measured_rst_deg),
                                    ("dst", cal.phi_dst_deg, paper[name].measured_dst_deg)):
            err = relative_error(phi, measured)
            if err is None or abs(err) <= TOLERANCE:
                continue
            kind = "target out of reach" if abs(err) > tol else "above the paper's 2 %"
            out.append(Warning_(where, kind,
                                f"{test}: phi = {phi:.2f} deg against {measured:g} deg "
                                f"measured, relative error {err:+.1%} (this calibration's "
                                f"tolerance {tol:.0%}, the paper's {TOLERANCE:.0%})"))
    return out


def study_warnings(study: Study) -> list[Warning_]:
    """Every warning of the study: runs, calibrations, failed tasks."""
    out = []
    seen = set()
    for run in study.runs:
        key = run.path.resolve()
        if key in seen:
            continue
        seen.add(key)
        out += run_warnings(run)
    out += _calibration_warnings(study)
    for f in study.index.get("failures") or []:
        out.append(Warning_(str(f.get("label", "task")), "failed task", str(f.get("error"))))
    return out
