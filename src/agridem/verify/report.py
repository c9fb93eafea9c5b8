"""Output of verification results: a console table and a JSON file."""
from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

from agridem.verify.results import CaseResult

__all__ = ["print_table", "write_json", "to_records"]


def _num(x: float) -> str:
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    return f"{x:.6g}"


def print_table(results: Iterable[CaseResult], console=None) -> None:
    """Rich table: name, expected, measured, tolerance, pass/FAIL (and a summary line)."""
    from rich.console import Console
    from rich.table import Table

    results = list(results)
    console = console or Console()
    table = Table(title="agridem verification", show_lines=False)
    table.add_column("case", overflow="fold")
    table.add_column("expected", justify="right")
    table.add_column("measured", justify="right")
    table.add_column("tolerance", justify="right")
    table.add_column("result", justify="center")
    for r in results:
        verdict = "[green]pass[/green]" if r.passed else "[bold red]FAIL[/bold red]"
        table.add_row(r.name, _num(r.expected), _num(r.measured), _num(r.tolerance), verdict)
    console.print(table)
    failed = [r for r in results if not r.passed]
    for r in failed:
        console.print(f"[red]FAIL[/red] {r.name}: {r.detail}")
    console.print(f"{len(results) - len(failed)} of {len(results)} checks passed")


def _plain(x: float) -> float | None:
    """JSON has no NaN/inf: write them as null."""
    x = float(x)
    return x if math.isfinite(x) else None


def to_records(results: Iterable[CaseResult]) -> list[dict]:
    """``[{"name", "expected", "measured", "tolerance", "passed"}, ...]`` (plus ``detail``)."""
    return [{"name": r.name, "expected": _plain(r.expected), "measured": _plain(r.measured),
             "tolerance": _plain(r.tolerance), "passed": bool(r.passed), "detail": r.detail}
            for r in results]


def write_json(results: Iterable[CaseResult], path) -> None:
    """Write the results as a JSON list of objects (see :func:`to_records`)."""
    path = Path(path)
    path.write_text(json.dumps(to_records(results), indent=2) + "\n")
