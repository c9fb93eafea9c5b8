"""The lab-test protocol: what every virtual laboratory test is made of.

A test is three things, and a caller (the CLI, a calibration loop, a campaign
runner) needs to know only these:

* a **config** (:class:`LabConfig`, a dataclass): every parameter of one test,
  validated once when it is made; :meth:`LabConfig.with_params` gives a new,
  validated config with other microparameters; :meth:`LabConfig.to_dict` /
  :meth:`LabConfig.from_dict` serialise it; :meth:`LabConfig.specimen_key` names
  what shapes the specimen (the cache key: configs that differ only in what is
  assigned after packing share one specimen);
* a **run** (:func:`run`, or the test's own ``run_*`` function): config in,
  :class:`LabResult` out, outputs written to ``out`` when given;
* a **result** (:class:`LabResult`): ``curves`` (a pandas DataFrame),
  ``observables`` (a flat dict of the numbers a calibration compares, e.g.
  ``phi_deg``, ``residual_shear_stress_pa``, ``ucs_pa``) and ``summary`` (what
  ``summary.json`` holds).

A calibration drives any test through this alone (under the ``__main__`` guard:
the ring shear's pressures run in worker processes that import the script again)::

    from agridem.lab import lab_test, run

    if __name__ == "__main__":
        cfg = lab_test("rst").quick_config(material="flax")
        result = run(cfg.with_params(mu=0.3), out="rst_mu0.3")
        result.observables["phi_deg"]

A new test (the direct shear) adds a config subclass with ``TEST = "dst"``, a
``run_*`` function built on :mod:`agridem.lab.runner`, and one line in
:func:`agridem.lab.lab_test`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol

from agridem.errors import ConfigError

__all__ = ["InvalidField", "LabConfig", "LabResult", "LabTest", "check_field", "jsonable", "run"]


class InvalidField(ConfigError):
    """A config field out of its accepted range; the CLI renames ``field`` to its option.

    ``rule`` is the accepted range (``"> 0 m"``); with ``choice=True`` it is the
    whole reason instead (``"unknown material 'barley' (accepted: ...)"``).
    """

    def __init__(self, test: str, field_name: str, value: Any, rule: str,
                 choice: bool = False):
        self.test = test
        self.field = field_name
        self.value = value
        self.rule = rule
        self.choice = choice
        super().__init__(f"{test}: {self.describe(field_name)}")

    def describe(self, name: str) -> str:
        """The message with the field called ``name`` (e.g. the CLI option)."""
        value = self.value if isinstance(self.value, str) else repr(self.value)
        if self.choice:
            return f"{name} = {value}: {self.rule}"
        return f"{name} = {value} is out of range ({self.rule})"

    def __reduce__(self):  # picklable across the process pool
        return (type(self), (self.test, self.field, self.value, self.rule, self.choice))


def check_field(test: str, name: str, value: Any, ok: bool, rule: str) -> None:
    """Raise :class:`InvalidField` for ``name`` unless ``ok``."""
    if not ok:
        raise InvalidField(test, name, value, rule)


def finite(value: Any) -> bool:
    """A real, finite number (bools excluded)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def whole(value: Any) -> bool:
    """An integer (bools excluded)."""
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass
class LabConfig:
    """Base of every test's config: validation on creation, copies, (de)serialisation.

    Subclasses are dataclasses that set ``TEST`` (the test's short name), implement
    :meth:`validate` and :meth:`specimen_key`, and may set ``SPECIMEN_PROCEDURE``
    (bumped when the preparation changes, so that cached specimens are not reused).
    """

    TEST: ClassVar[str] = "lab"
    SPECIMEN_PROCEDURE: ClassVar[int] = 1

    def __post_init__(self) -> None:
        self.normalise()
        self.validate()

    def normalise(self) -> None:
        """Convert fields to their canonical types (lists from JSON to tuples ...)."""

    def validate(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    # ------------------------------------------------------------------ field checks
    def _check(self, name: str, ok: bool, rule: str, value: Any = None) -> None:
        """:class:`InvalidField` for field ``name`` (its value, or ``value``) unless ``ok``."""
        check_field(self.TEST, name, getattr(self, name) if value is None else value, ok, rule)

    def _positive(self, name: str, unit: str = "") -> None:
        """Field ``name`` a finite number > 0."""
        v = getattr(self, name)
        self._check(name, finite(v) and v > 0, "> 0" + (f" {unit}" if unit else ""))

    def _non_negative(self, *names: str) -> None:
        """Each field of ``names`` a finite number >= 0."""
        for name in names:
            v = getattr(self, name)
            self._check(name, finite(v) and v >= 0, ">= 0")

    def _check_loading(self) -> None:
        """The normal stresses (``pressures``, each > 0) and the optional ``k`` and ``mu``."""
        if not self.pressures:
            raise ConfigError("pressures must list at least one normal stress (Pa)")
        for p in self.pressures:
            self._check("pressures", finite(p) and p > 0, "each normal stress > 0 Pa", p)
        if self.k is not None:
            self._positive("k", "N/m")
        if self.mu is not None:
            self._non_negative("mu")

    def _check_seed(self) -> None:
        self._check("seed", whole(self.seed) and 0 <= self.seed < 2 ** 32,
                    "an integer 0..4294967295")

    def _check_materials_file(self) -> None:
        """``materials_file``, where given, a materials file that parses
        (:func:`agridem.presets.load_paper_materials`)."""
        if self.materials_file is None:
            return
        from agridem.presets import load_paper_materials

        try:
            load_paper_materials(self.materials_file)
        except ConfigError as exc:
            raise InvalidField(self.TEST, "materials_file", self.materials_file,
                               str(exc), choice=True) from None

    def _check_threads(self) -> None:
        if self.threads is not None:
            self._check("threads", whole(self.threads) and self.threads >= 1, "an integer >= 1")

    def with_params(self, **params) -> "LabConfig":
        """A new, validated config with ``params`` changed (e.g. ``k=``, ``mu=``)."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(params) - names)
        if unknown:
            raise ConfigError(f"{self.TEST}: unknown parameter(s) {unknown} (accepted: "
                              f"{', '.join(sorted(names))})")
        return dataclasses.replace(self, **params)

    def to_dict(self) -> dict:
        """Plain dict of every field, tuples as lists (JSON-able, picklable)."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "LabConfig":
        """The config from :meth:`to_dict`'s output (unknown keys refused)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{cls.TEST}: unknown option(s) {unknown}")
        return cls(**data)

    def specimen_key(self) -> dict:  # pragma: no cover - interface
        """The parameters that shape the specimen (what the cache is keyed by)."""
        raise NotImplementedError

    def specimen_hash(self) -> str:
        """16 hex digits of the SHA-256 of :meth:`specimen_key` (sorted JSON)."""
        blob = json.dumps(self.specimen_key(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class LabResult:
    """What a test's run returns.

    ``curves``: pandas DataFrame of the recorded curve(s); ``observables``: the
    numbers a calibration compares (floats, or lists with one per normal stress);
    ``summary``: what ``summary.json`` holds; ``out``: the output folder or None.
    """

    config: LabConfig
    curves: Any
    observables: dict[str, Any]
    summary: dict[str, Any]
    out: Path | None = None


class LabTest(Protocol):
    """What :func:`agridem.lab.lab_test` returns for one test."""

    name: str
    config_class: type[LabConfig]

    def quick_config(self, **overrides) -> LabConfig: ...

    def run(self, config: LabConfig, *, out=None, **options) -> LabResult: ...


@dataclass
class TestEntry:
    """A :class:`LabTest` made of a config class, a quick-config factory and a run function."""

    name: str
    config_class: type[LabConfig]
    quick: Any
    runner: Any
    description: str = ""
    options: dict = field(default_factory=dict)

    def quick_config(self, **overrides) -> LabConfig:
        return self.quick(**overrides)

    def run(self, config: LabConfig, *, out=None, **options) -> LabResult:
        return self.runner(config, out=out, **options)


def run(config: LabConfig, *, out=None, **options) -> LabResult:
    """Run the test that ``config`` belongs to (``config.TEST``)."""
    from agridem.lab import lab_test

    return lab_test(config.TEST).run(config, out=out, **options)


def jsonable(x):
    """``x`` with tuples as lists, numpy scalars as Python numbers, inf/nan as None."""
    import numpy as np

    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
