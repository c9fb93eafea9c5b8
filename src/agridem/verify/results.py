"""The result of one verification case: expected vs measured, and the verdict."""
from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass
class CaseResult:
    """One check of a verification case.

    ``tolerance`` is stated in the units the case's ``detail`` names (relative unless
    said otherwise); ``passed`` is decided by the case, which knows how to compare.
    """

    name: str
    expected: float
    measured: float
    tolerance: float
    passed: bool
    detail: str = ""

    def as_dict(self) -> dict:
        return asdict(self)
