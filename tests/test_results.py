"""docs/results.md: each command rewrites its own section from its own
output and keeps the other; a folder that did not finish is refused."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from comparisons.results import PROVENANCE, markdown_table, update_page, write_provenance


def _stress_folder(path, numbers):
    path.mkdir()
    pd.DataFrame([{"test": "stability: two discs", "method": "verlet", "numbers": numbers, "pass": True},
                  {"test": "grazing 5 deg", "method": "dgem", "numbers": "max KE rise 1e-13", "pass": False}]
                 ).to_csv(path / "table.csv", index=False)
    write_provenance(path, "stress", "quick", 12.3)
    return path


def _bench_folder(path):
    path.mkdir()
    pd.DataFrame([{"problem": "two_disc", "target": 0.01, "method": "verlet", "dt": 1e-6, "error": float("nan"),
                   "note": "a | b"}]).to_csv(path / "summary.csv", index=False)
    write_provenance(path, "bench", "full", 3600.0)
    return path


def test_markdown_table():
    rows = markdown_table(pd.DataFrame({"a": [1.234567, float("nan")], "b": ["x|y", "z"]}))
    assert rows == ["| a | b |", "| --- | --- |", "| 1.235 | x/y |", "|  | z |"]


def test_sections_are_rewritten_and_kept(tmp_path):
    page = tmp_path / "docs" / "results.md"
    update_page(page, "stress", _stress_folder(tmp_path / "s1", "w dt crit 2.09"))
    text = page.read_text()
    assert "| stability: two discs | verlet | pass | w dt crit 2.09 |" in text
    assert "| grazing 5 deg | dgem | FAIL |" in text and "## make bench\n\nNot run yet." in text
    update_page(page, "bench", _bench_folder(tmp_path / "b"))
    text = page.read_text()
    assert "Profile `full`" in text and "| two_disc | 0.01 | verlet | 1e-06 |  | a / b |" in text
    assert "w dt crit 2.09" in text  # the stress section is kept
    update_page(page, "stress", _stress_folder(tmp_path / "s2", "w dt crit 2.11"))
    text = page.read_text()
    assert "w dt crit 2.11" in text and "w dt crit 2.09" not in text and "| two_disc |" in text
    assert text.count("## make stress") == 1 and text.count("## make bench") == 1


def test_unfinished_folder_is_refused(tmp_path):
    folder = _stress_folder(tmp_path / "s", "x")
    (folder / PROVENANCE).unlink()
    with pytest.raises(ValueError, match="did not finish"):
        update_page(tmp_path / "results.md", "stress", folder)
    assert not (tmp_path / "results.md").exists()
    with pytest.raises(ValueError, match="section"):
        update_page(tmp_path / "results.md", "fuzz", folder)


def test_provenance_names_the_machine(tmp_path):
    prov = json.loads(write_provenance(tmp_path, "bench", "quick", 1.0).read_text())
    assert prov["machine"]["cores"] >= 1 and prov["machine"]["cpu"] and prov["machine"]["numba"]
    assert prov["date"].endswith("UTC")
