"""The learning benchmark module: its rows, target rule and rollout counting (correctness only, never timing)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from softprio import ConfigError
from softprio.bench import learn as bench
from softprio.scenarios.learn import learn
from softprio.scenarios.library import builtin_scenario
from softprio.scenarios.overrides import apply_overrides
from softprio.scenarios.problem import Evaluation, Problem, build_problem

SMALL = "nao-tolerance-left"  # a reaching cost with one A-level constraint: pycma runs fmin_con2
ROW_KEYS = {"scenario", "optimizer", "function", "runs", "successes", "median_evals", "median_cost", "target",
            "target_rule", "feasible_runs", "budget", "median_rollouts", "seconds", "threads", "method"}


def _problem(name: str = SMALL) -> Problem:
    return build_problem(builtin_scenario(name))


def _counting(problem: Problem, monkeypatch: pytest.MonkeyPatch) -> list[bytes]:
    """Make ``problem.evaluate`` note the bytes of every x it rolls out."""
    seen: list[bytes] = []
    evaluate = problem.evaluate

    def counted(params: Any) -> Evaluation:
        seen.append(np.asarray(params, dtype=np.float64).tobytes())
        return evaluate(params)

    monkeypatch.setattr(problem, "evaluate", counted)
    return seen


def test_rows_follow_the_json_schema() -> None:
    rows = bench.run_learn_benchmark(seeds=2, scenarios=[SMALL], max_evals=60, threads=2)
    assert (rows[0]["scenario"], rows[0]["optimizer"]) == (SMALL, "softprio")
    # the restarts method: at 60 rollouts too few for a race (its runs take a tenth each, at least 10), so one run
    # on one thread, as the learner says it used; pycma on one
    assert (rows[0]["method"], rows[0]["threads"]) == ("restarts", 1) and rows[1]["threads"] == 1
    raced = bench.run_learn_benchmark(seeds=1, scenarios=[SMALL], max_evals=100, threads=2)
    assert raced[0]["threads"] == 2  # the race's runs on both threads
    for row in rows:
        assert set(row) == ROW_KEYS
        assert row["runs"] == 2 and row["budget"] == 60 and row["target_rule"] == "absolute"
        assert 0 <= row["successes"] <= row["feasible_runs"] <= 2
        assert row["median_rollouts"] <= 60
    assert rows[0]["function"] == "learn"
    # the target comes from the best run of either optimiser: at least one run reaches it
    assert sum(r["successes"] for r in rows) >= 1
    assert len({r["target"] for r in rows}) == 1
    json.dumps({"learn": rows}, allow_nan=False)  # strict JSON as is
    table = bench.format_learn_table(rows)
    assert SMALL in table and "target" in table


def test_pycma_rows_when_installed() -> None:
    pytest.importorskip("cma")
    rows = bench.run_learn_benchmark(seeds=1, scenarios=[SMALL, "panda-balanced"], max_evals=30)
    assert [(r["scenario"], r["optimizer"], r["function"]) for r in rows] == [
        (SMALL, "softprio", "learn"), (SMALL, "pycma", "fmin_con2"),
        ("panda-balanced", "softprio", "learn"), ("panda-balanced", "pycma", "fmin2"),
    ]
    assert rows[2]["target_rule"] == "relative"
    assert "ratio" in bench.format_learn_table(rows).splitlines()[0]


def test_target_rule_relative_or_reaching_absolute() -> None:
    assert bench.learn_target(0.0, reaching=True) == pytest.approx(1e-4)
    assert bench.learn_target(0.002, reaching=True) == pytest.approx(0.0021)
    assert bench.learn_target(2.0, reaching=False) == pytest.approx(2.02)
    assert bench.learn_target(math.inf, reaching=False) is None
    assert bench.is_reaching_cost(_problem(SMALL))
    assert not bench.is_reaching_cost(_problem("kuka-constrained-ee"))


def test_evals_to_target_counts_rollouts_to_the_first_feasible_hit() -> None:
    trace = bench.RunTrace("pycma", 1, np.array([True, False, True, True]), np.array([5.0, 0.5, 3.0, 1.0]))
    assert trace.best_cost == 1.0
    np.testing.assert_array_equal(trace.best_so_far(), [5.0, 5.0, 3.0, 1.0])
    assert trace.evals_to(3.5) == 3  # the infeasible 0.5 at rollout 2 does not count
    assert trace.evals_to(1.0) == 4
    assert trace.evals_to(0.9) is None and trace.evals_to(None) is None
    empty = bench.RunTrace("pycma", 1, np.zeros(0, dtype=bool), np.zeros(0))
    assert empty.best_cost == math.inf and empty.evals_to(1.0) is None


def test_softprio_trace_is_every_rollout_of_the_learner() -> None:
    problem = _problem()
    trace = bench.softprio_trace(problem, seed=1, budget=60)
    result = learn(problem, seed=1, max_evals=60)
    assert trace.n_rollouts == result.evaluations <= 60
    best = trace.best_so_far()
    assert [best[e - 1] for e, _ in result.history] == [f for _, f in result.history]
    # the best search rollout is the learned result (before a strict hierarchy may replace it: not a search rollout)
    assert trace.best_cost == pytest.approx(result.stop.get("learned_cost", result.evaluation.cost))


def test_pycma_one_rollout_per_distinct_point_within_budget(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("cma")
    problem = _problem()
    assert problem.n_constraints > 0  # fmin_con2: f and g asked for separately at every x
    seen = _counting(problem, monkeypatch)
    trace = bench.pycma_trace(problem, seed=1, budget=55)  # the budget ends inside a generation of 10
    assert trace.n_rollouts == len(seen) == len(set(seen)) == 55


def test_pycma_is_seeded_and_leaves_no_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("cma")
    monkeypatch.chdir(tmp_path)
    problem = _problem()
    a, b = (bench.pycma_trace(problem, seed=3, budget=40) for _ in range(2))
    np.testing.assert_array_equal(a.cost, b.cost)
    assert list(tmp_path.iterdir()) == []


def test_missing_pycma_is_a_note(monkeypatch: pytest.MonkeyPatch) -> None:
    import softprio.bench.optim as optim_bench

    monkeypatch.setattr(optim_bench, "pycma_available", lambda: False)
    notes: list[str] = []
    rows = bench.run_learn_benchmark(seeds=1, scenarios=[SMALL], max_evals=20, progress=notes.append)
    assert [r["optimizer"] for r in rows] == ["softprio"]
    assert notes[0] == bench.PYCMA_MISSING_NOTE
    assert notes[1].startswith(f"{SMALL}: softprio (learn) 1/1 successes")
    assert "no pycma rows" in bench.format_learn_table(rows)


def test_strict_hierarchy_is_skipped_with_a_note() -> None:
    strict = apply_overrides(builtin_scenario("nao-balanced"), {"controller.type": "strict"})
    notes: list[str] = []
    rows = bench.run_learn_benchmark(seeds=1, include_pycma=False, scenarios=[strict], progress=notes.append)
    assert rows == [] and notes == ["nao-balanced: a strict hierarchy, nothing to learn: skipped"]


def test_unknown_scenario_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"unknown scenario 'nao-balancd'.*did you mean 'nao-balanced'"):
        bench.run_learn_benchmark(seeds=1, scenarios=["nao-balanced", "nao-balancd"])
    with pytest.raises(ConfigError, match=r"seeds must be an integer >= 1, got 0"):
        bench.run_learn_benchmark(seeds=0, scenarios=[SMALL])


def test_table_reports_medians_ratio_and_inf() -> None:
    base = {"function": "learn", "target_rule": "relative", "budget": 1500, "target": 2.02}
    rows = [
        {**base, "scenario": "a", "optimizer": "softprio", "runs": 11, "successes": 11, "median_evals": 200.0,
         "median_cost": 2.0, "seconds": 3.25, "threads": 2, "method": "portfolio"},
        {**base, "scenario": "a", "optimizer": "pycma", "function": "fmin_con2", "runs": 11, "successes": 4,
         "median_evals": 800.0, "median_cost": None, "seconds": 7.0, "threads": 1, "method": "fmin_con2"},
    ]
    lines = bench.format_learn_table(rows).splitlines()
    assert lines[0].split() == ["scenario", "budget", "target", "softprio", "succ", "evals", "cost", "s", "pycma",
                                "succ", "evals", "cost", "s", "ratio"]
    assert lines[2].split() == ["a", "1500", "2.02", "11/11", "200", "2", "3.2", "4/11", "800", "inf", "7.0",
                                "0.25"]
    assert any("softprio: learn, method portfolio, 2 thread(s); pycma: 1 thread" in line for line in lines)
    assert any(line.startswith("inf: at least half of the runs found no feasible point") for line in lines)
    assert any("cma.fmin_con2 on the scenarios with A-level constraints (a)" in line for line in lines)


def test_cli_writes_the_rows(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softprio.cli import app

    out = tmp_path / "learn.json"
    result = CliRunner().invoke(app, ["bench", "learn", "--scenarios", SMALL, "--seeds", "2", "--max-evals", "60",
                                      "--json", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads(out.read_text(encoding="utf-8"))["learn"]
    assert {r["scenario"] for r in rows} == {SMALL} and all(r["runs"] == 2 and r["budget"] == 60 for r in rows)
    assert "softprio succ" in result.output


def test_cli_unknown_scenario_is_a_clean_error() -> None:
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "bench", "learn", "--scenarios", "nao-balancd"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "error: unknown scenario 'nao-balancd'" in proc.stderr and "did you mean 'nao-balanced'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_the_learner_is_loaded_before_its_clock_starts(monkeypatch: pytest.MonkeyPatch) -> None:
    """The one-off loading (or compiling, after installing) of the kernel and the compiled score is not timed as
    the learner's: ``prepare`` runs for the scenario's problem before the first timed run."""
    import sys

    learn_module = sys.modules["softprio.scenarios.learn"]
    events: list[str] = []
    prepare, trace = learn_module.prepare, bench.softprio_trace

    def preparing(problem: Problem, space: Any = None) -> None:
        events.append(f"prepare {problem.scenario.name}")
        prepare(problem, space)

    monkeypatch.setattr(learn_module, "prepare", preparing)
    monkeypatch.setattr(bench, "softprio_trace",
                        lambda problem, seed, budget, threads=None: events.append("run") or trace(problem, seed, budget,
                                                                                                   threads))
    bench.run_learn_benchmark(seeds=2, include_pycma=False, scenarios=[SMALL], max_evals=10)
    # once before the timed runs, then once inside each learn (loaded by then: nothing to compile)
    assert events == [f"prepare {SMALL}", "run", f"prepare {SMALL}", "run", f"prepare {SMALL}"]
