"""The engine's verification suite (agridem.verify.cases): one test per case."""
from __future__ import annotations

import json

import pytest

from agridem.verify.cases import CASES, run_all, threads
from agridem.verify.report import print_table, write_json
from agridem.verify.results import CaseResult


def _message(results: list[CaseResult]) -> str:
    return "\n".join(f"{r.name}: expected {r.expected:.10g}, measured {r.measured:.10g}, "
                     f"tolerance {r.tolerance:.3g} ({r.detail})" for r in results if not r.passed)


@pytest.mark.parametrize("name", list(CASES))
def test_case(name):
    with threads(1):
        results = CASES[name]()
    assert results, f"case {name} returned no results"
    assert all(r.name.startswith(name) for r in results), "result names carry the case name"
    bad = [r for r in results if not r.passed]
    assert not bad, _message(bad)


def test_select_by_result_name_and_report(tmp_path):
    results = run_all("rest_plane_overlap", include_bonds=False)
    assert [r.name for r in results] == ["rest_plane_overlap"]
    path = tmp_path / "v.json"
    write_json(results, path)
    rec = json.loads(path.read_text())
    assert rec[0]["name"] == "rest_plane_overlap" and rec[0]["passed"] is True
    assert set(rec[0]) >= {"name", "expected", "measured", "tolerance", "passed"}
    assert set(results[0].as_dict()) >= {"name", "expected", "measured", "tolerance", "passed"}
    print_table(results + [CaseResult("x_fail", 1.0, float("nan"), 0.0, False, "demo")])
    assert run_all("no_such_case_name", include_bonds=False) == []
