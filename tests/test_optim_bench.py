"""The optimiser benchmark module (a smoke test of its plumbing; the benchmark itself is not a test)."""

from __future__ import annotations

import json

import pytest

from softprio.bench import optim as bench


def test_rows_follow_the_json_schema() -> None:
    rows = bench.run_optim_benchmark(seeds=2, include_pycma=False, problems=["TR2", "g06"])
    assert [(r["problem"], r["optimizer"]) for r in rows] == [("TR2", "softprio"), ("g06", "softprio")]
    for row in rows:
        assert set(row) == {"problem", "optimizer", "runs", "successes", "median_evals"}
        assert row["runs"] == 2 and row["successes"] == 2
        assert isinstance(row["median_evals"], float) and row["median_evals"] > 0
    json.dumps({"optim": rows})  # serialisable as is
    table = bench.format_optim_table(rows)
    assert "TR2" in table and "g06" in table and "2/2" in table
    assert "no pycma rows" in table


def test_missing_pycma_is_a_note_not_a_crash(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench, "pycma_available", lambda: False)
    notes: list[str] = []
    rows = bench.run_optim_benchmark(seeds=1, include_pycma=True, progress=notes.append, problems=["TR2"])
    assert [r["optimizer"] for r in rows] == ["softprio"]
    assert notes[0] == bench.PYCMA_MISSING_NOTE
    assert "TR2: softprio 1/1 successes" in notes[1]


def test_table_has_a_ratio_column() -> None:
    rows = [
        {"problem": "g06", "optimizer": "softprio", "runs": 11, "successes": 11, "median_evals": 200.0},
        {"problem": "g06", "optimizer": "pycma", "runs": 11, "successes": 10, "median_evals": 800.0},
        {"problem": "g10", "optimizer": "softprio", "runs": 11, "successes": 11, "median_evals": 2000.0},
        {"problem": "g10", "optimizer": "pycma", "runs": 11, "successes": 0, "median_evals": None},
    ]
    lines = bench.format_optim_table(rows).splitlines()
    assert "ratio" in lines[0]
    assert lines[2].split() == ["g06", "200", "11/11", "800", "10/11", "0.25"]
    assert lines[3].split() == ["g10", "2000", "11/11", "-", "0/11", "-"]


def test_pycma_run_when_installed() -> None:
    pytest.importorskip("cma")
    rows = bench.run_optim_benchmark(seeds=1, include_pycma=True, problems=["TR2"])
    assert [r["optimizer"] for r in rows] == ["softprio", "pycma"]
    assert rows[1]["runs"] == 1
