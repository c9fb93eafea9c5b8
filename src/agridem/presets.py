"""The reference paper's materials, loaded from ``agridem/data/materials.toml``.

The TOML file is the single place where the paper's numbers live, each with its source
(table or section).  This module turns it into :class:`~agridem.engine.materials.Material`
objects plus the measured and published values that tests and calibration compare against.

Material names are lowercase; the soil is ``"sandy-loam"`` (``"sandy_loam"`` and
``"Sandy Loam"`` are accepted as well, because underscores and spaces are what people type).
"""
from __future__ import annotations

import dataclasses
import difflib
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Literal

from agridem.engine.materials import Material
from agridem.errors import ConfigError

__all__ = [
    "PaperMaterial",
    "SensitivityStudy",
    "get_material",
    "get_paper_material",
    "load_paper_materials",
    "load_sensitivity",
    "material_names",
    "normalize_name",
]

_DATA_FILE = "materials.toml"

MaterialKind = Literal["residue", "soil"]
_KINDS: tuple[str, ...] = ("residue", "soil")

_MATERIAL_FIELDS: frozenset[str] = frozenset(
    f.name for f in dataclasses.fields(Material) if f.name != "name"
)
_PAPER_NUMBER_FIELDS: tuple[str, ...] = (
    "measured_internal_friction_deg",
    "measured_interface_friction_deg",
    "simulated_internal_friction_deg",
    "simulated_interface_friction_deg",
    "table7_kn",
    "table7_ks",
    "table7_mu",
)
_STRING_FIELDS: tuple[str, ...] = ("kind", "description", "table7_partner")


@dataclass(frozen=True)
class PaperMaterial:
    """One material of the paper: the simulation :class:`Material` plus published data.

    Attributes:
        name: canonical name (``"flax"``, ..., ``"sandy-loam"``).
        kind: ``"residue"`` (linear model) or ``"soil"`` (parallel-bond model).
        material: the micro-parameters, ready for the engine.
        measured_internal_friction_deg: ring shear test result, Table 1 (residues only).
        measured_interface_friction_deg: direct shear test against sandy loam, Table 2.
        simulated_internal_friction_deg: the paper's simulated RST angle, Table 4.
        simulated_interface_friction_deg: the paper's simulated DST angle, Table 8.
        table7_partner: the material Table 7 pairs this one with (``"sandy-loam"``).
        table7_kn, table7_ks, table7_mu: the interface values as printed in Table 7.
        description: short human-readable description.
        sources: field name -> source (e.g. ``{"kn": "Table 6", ...}``).
        notes: field name -> explanatory note, where the data file gives one.

    Fields the paper does not give for a material are ``None``.
    """

    name: str
    kind: MaterialKind
    material: Material
    measured_internal_friction_deg: float | None = None
    measured_interface_friction_deg: float | None = None
    simulated_internal_friction_deg: float | None = None
    simulated_interface_friction_deg: float | None = None
    table7_partner: str | None = None
    table7_kn: float | None = None
    table7_ks: float | None = None
    table7_mu: float | None = None
    description: str = ""
    sources: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SensitivityStudy:
    """Base values and tested ranges of one sensitivity analysis of the paper (Table 3).

    Attributes:
        name: study name (``"rst"``).
        k_base, k_min, k_max: particle stiffness k = kn = ks (N/m).
        mu_base, mu_min, mu_max: friction coefficient.
        calibration_k: stiffness used while calibrating mu (N/m), or ``None``.
        calibration_k_note: why that stiffness was used.
        source: where the numbers come from.
    """

    name: str
    k_base: float
    k_min: float
    k_max: float
    mu_base: float
    mu_min: float
    mu_max: float
    calibration_k: float | None = None
    calibration_k_note: str = ""
    source: str = ""


# --------------------------------------------------------------------------------------------
def _read_data() -> dict[str, Any]:
    """Parse the packaged TOML file.

    ``importlib.resources`` rather than a path relative to ``__file__`` so that the data is
    found in wheels, zip imports and editable installs alike.
    """
    text = resources.files("agridem").joinpath("data", _DATA_FILE).read_text(encoding="utf-8")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:  # a broken data file is a packaging bug
        raise ConfigError(f"{_DATA_FILE}: invalid TOML: {exc}") from exc


def normalize_name(name: str) -> str:
    """Canonical spelling of a material name: lowercase, words joined by ``-``."""
    return "-".join(name.strip().lower().replace("_", " ").replace("-", " ").split())


def _number(where: str, key: str, raw: Any) -> tuple[float, str, str]:
    """Unpack ``{ value = x, source = "...", note = "..." }`` (or a bare number)."""
    if isinstance(raw, dict):
        extra = set(raw) - {"value", "source", "note"}
        if "value" not in raw or extra:
            raise ConfigError(
                f"{_DATA_FILE}: {where}.{key} must be {{ value = ..., source = ..., note = ... }}"
            )
        value, source, note = raw["value"], str(raw.get("source", "")), str(raw.get("note", ""))
    else:
        value, source, note = raw, "", ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{_DATA_FILE}: {where}.{key} = {value!r} is not a number")
    return float(value), source, note


def _parse_material(name: str, table: dict[str, Any]) -> PaperMaterial:
    where = f"materials.{name}"
    material_args: dict[str, Any] = {}
    paper: dict[str, Any] = {}
    sources: dict[str, str] = {}
    notes: dict[str, str] = {}
    for key, raw in table.items():
        if key in _STRING_FIELDS:
            paper[key] = str(raw)
            continue
        if key not in _MATERIAL_FIELDS and key not in _PAPER_NUMBER_FIELDS:
            # Reject unknown keys: a misspelt field in the data file would otherwise silently
            # fall back to a default value.
            accepted = sorted(_MATERIAL_FIELDS | set(_PAPER_NUMBER_FIELDS) | set(_STRING_FIELDS))
            raise ConfigError(
                f"{_DATA_FILE}: unknown key {where}.{key} (accepted: {', '.join(accepted)})"
            )
        value, source, note = _number(where, key, raw)
        if key == "dashpot_mode":
            material_args[key] = int(value)
        elif key in _MATERIAL_FIELDS:
            material_args[key] = value
        else:
            paper[key] = value
        if source:
            sources[key] = source
        if note:
            notes[key] = note
    kind = paper.pop("kind", None)
    if kind not in _KINDS:
        raise ConfigError(
            f"{_DATA_FILE}: {where}.kind = {kind!r} is invalid "
            f"(must be one of {', '.join(_KINDS)})"
        )
    missing = [k for k in ("kn", "ks", "mu") if k not in material_args]
    if missing:
        raise ConfigError(f"{_DATA_FILE}: {where} lacks {', '.join(missing)}")
    return PaperMaterial(
        name=name,
        kind=kind,
        material=Material(name=name, **material_args),
        sources=sources,
        notes=notes,
        **paper,
    )


def _read_user_file(path) -> dict[str, Any]:
    """The ``[materials.*]`` tables of a user's materials file (the packaged file's format,
    e.g. the ``materials.toml`` that ``agridem calibrate`` and ``agridem paper`` write)."""
    from pathlib import Path

    file = Path(path)
    try:
        data = tomllib.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"materials file {str(file)!r}: cannot be read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"materials file {str(file)!r}: invalid TOML: {exc}") from None
    tables = data.get("materials")
    if not isinstance(tables, dict) or not tables:
        raise ConfigError(f"materials file {str(file)!r}: no [materials.<name>] table")
    return {normalize_name(name): table for name, table in tables.items()}


def load_paper_materials(path=None) -> dict[str, PaperMaterial]:
    """All materials of the paper, keyed by canonical name, in the data file's order.

    ``path``: a materials file of the user's, in the same format, laid over the packaged
    data: each of its ``[materials.<name>]`` tables replaces the fields it gives (a
    calibrated ``kn``, ``mu`` or ``rolling_friction``) and keeps the paper's others (the
    measured angles), or adds a material of its own. The file is parsed on every call so
    that each caller gets its own (mutable) :class:`Material` objects; it is tiny, so this
    costs nothing measurable.
    """
    tables = {normalize_name(raw): dict(t) for raw, t in _read_data().get("materials", {}).items()}
    if path is not None:
        for name, table in _read_user_file(path).items():
            tables[name] = {**tables.get(name, {}), **table}
    result: dict[str, PaperMaterial] = {}
    for name, table in tables.items():
        try:
            result[name] = _parse_material(name, table)
        except ConfigError as exc:
            if path is None:
                raise
            raise ConfigError(f"materials file {str(path)!r}: "
                              + str(exc).removeprefix(f"{_DATA_FILE}: ")) from None
    return result


def material_names() -> tuple[str, ...]:
    """Canonical names of the paper's materials."""
    return tuple(load_paper_materials())


def get_paper_material(name: str, path=None) -> PaperMaterial:
    """The :class:`PaperMaterial` called ``name`` (case, ``_`` and spaces are forgiven);
    ``path``: a user's materials file over the packaged data (:func:`load_paper_materials`).

    Raises:
        ConfigError: for an unknown name; the message lists the accepted names and, when
            there is one, the closest match.
    """
    materials = load_paper_materials(path)
    key = normalize_name(name) if isinstance(name, str) else ""
    if key in materials:
        return materials[key]
    hint = difflib.get_close_matches(key, list(materials), n=1)
    suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
    raise ConfigError(
        f"unknown material {name!r} (accepted: {', '.join(materials)}){suggestion}"
    )


def get_material(name: str) -> Material:
    """The simulation :class:`Material` of the paper material ``name``.

    Raises:
        ConfigError: for an unknown name (see :func:`get_paper_material`).
    """
    return get_paper_material(name).material


def load_sensitivity(name: str = "rst") -> SensitivityStudy:
    """Base values and ranges of the paper's sensitivity analysis ``name`` (Table 3).

    Raises:
        ConfigError: for an unknown study name.
    """
    studies: dict[str, Any] = _read_data().get("sensitivity", {})
    if name not in studies:
        raise ConfigError(
            f"unknown sensitivity study {name!r} (accepted: {', '.join(studies)})"
        )
    table = dict(studies[name])
    try:
        return SensitivityStudy(name=name, **table)
    except TypeError as exc:  # unknown or missing key in the data file
        raise ConfigError(f"{_DATA_FILE}: sensitivity.{name}: {exc}") from exc
