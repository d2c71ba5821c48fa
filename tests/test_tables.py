"""Paper-shaped tables: mean +- std per row over its runs, best value per column in bold."""

from __future__ import annotations

import pytest

from contrack.evaluation.tables import aggregate, markdown_table


def _run(method, progress, f1):
    return {"method": method, "metrics": {"progress": progress, "contact_f1": f1, "obj_pos_err_m": 0.02}}


def test_aggregate_and_markdown():
    results = [_run("a", 0.2, 0.5), _run("a", 0.4, 0.7), _run("b", 0.9, None), _run("b", 0.7, 0.1)]
    table = aggregate(results, key="method")
    assert table["a"]["runs"] == 2 and table["b"]["runs"] == 2
    assert table["a"]["progress"] == pytest.approx(0.3) and table["a"]["progress_std"] == pytest.approx(0.1)
    assert table["b"]["progress"] == pytest.approx(0.8)
    assert table["b"]["contact_f1"] == pytest.approx(0.1)  # missing values are skipped, not zeros
    lines = markdown_table("Main", ["a", "b"], table, {"a": "Ours"}, what="clips")
    row_a = next(line for line in lines if line.startswith("| Ours"))
    row_b = next(line for line in lines if line.startswith("| b"))
    assert "**0.800** ± 0.100" in row_b and "0.300 ± 0.100" in row_a  # higher progress is bold
    assert "**0.600** ± 0.100" in row_a  # higher contact F1 is bold
    assert lines[2].startswith("| Method | Progress ↑")


def test_undefined_values_are_counted_and_shown():
    results = [_run("a", 0.2, None), _run("a", 0.4, 0.7), _run("a", 0.6, 0.5), _run("b", 0.9, None)]
    table = aggregate(results, key="method")
    assert table["a"]["contact_f1"] == pytest.approx(0.6) and table["a"]["contact_f1_n"] == 2
    assert table["a"]["progress_n"] == 3 and table["b"]["contact_f1_n"] == 0
    lines = markdown_table("Main", ["a", "b"], table, what="clips")
    row_a = next(line for line in lines if line.startswith("| a"))
    row_b = next(line for line in lines if line.startswith("| b"))
    assert "0.600 ± 0.100 (2 of 3)" in row_a and "0.400 ± 0.163 |" in row_a  # progress: defined everywhere
    assert row_b.split(" | ")[5] == "n/a"  # contact F1 defined on no run
