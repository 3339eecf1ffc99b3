"""Run scenarios end to end and write their outputs: what ``softprio run`` and ``softprio reproduce`` call.

For one scenario, ``DIR`` receives

- ``result.json``: scenario, errors per task, cost, feasible, constraints (name, value, satisfied), evaluations,
  seconds, seed; plus the B-level metrics, the TTC baseline, the lower bound, the thesis's numbers and the learned
  parameters;
- ``trajectory.npz``: times, joint trajectory q, task point trajectories, references, priorities α and the learned
  parameters, to replay on a robot;
- figures (PNG) and ``report.html`` (see :mod:`softprio.report`).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from softprio.errors import ConfigError
from softprio.scenarios.bounds import lower_bound
from softprio.scenarios.learn import learn, ttc_baseline
from softprio.scenarios.library import load_scenario, scenario_names
from softprio.scenarios.problem import build_problem
from softprio.scenarios.schema import Scenario

Progress = Callable[[int, int, float], None]


def _floats(d: dict[str, float]) -> dict[str, float]:
    return {k: float(v) for k, v in d.items()}


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    seed: int | None = None,
    max_evals: int | None = None,
    progress: Progress | None = None,
    figures: bool = True,
    bound: bool = True,
) -> dict[str, Any]:
    """Learn ``scenario``, compare with the TTC baseline and the lower bound, write the outputs to ``out_dir``.

    Returns the content of ``result.json``.
    """
    out = _output_dir(out_dir)
    t0 = time.perf_counter()
    # All the linear algebra here is on tiny matrices: one BLAS thread is fastest, and leaves the other cores to
    # the other scenarios of a reproduction (multi-threaded BLAS made a bound computation 7x slower there).
    with threadpool_limits(limits=1):
        record = _run(scenario, out, seed, max_evals, progress, figures, bound)
    record["wall_seconds"] = float(time.perf_counter() - t0)
    (out / "result.json").write_text(json.dumps(record, indent=2, default=_json_default) + "\n", encoding="utf-8")
    return record


def _run(
    scenario: Scenario,
    out: Path,
    seed: int | None,
    max_evals: int | None,
    progress: Progress | None,
    figures: bool,
    bound: bool,
) -> dict[str, Any]:
    problem = build_problem(scenario)
    result = learn(problem, seed=seed, max_evals=max_evals, progress=progress)
    baseline = ttc_baseline(problem)
    names = problem.task_names
    record: dict[str, Any] = {
        "scenario": scenario.name,
        "description": scenario.description,
        "robot": problem.robot.name,
        "errors": result.errors(),
        "metrics": {n: float(m) for n, m in zip(names, result.evaluation.metrics, strict=True)},
        "cost_tasks": list(scenario.cost.tasks),
        "aggregate": scenario.cost.aggregate,
        "cost": float(result.evaluation.cost),
        "feasible": bool(result.feasible),
        "constraints": result.constraints(),
        "evaluations": int(result.evaluations),
        "seconds": float(result.seconds),
        "seed": int(result.seed),
        "params": [float(p) for p in result.params],
        "stop": result.stop,
        "baseline": {
            "order": list(baseline.order),
            "errors": {n: float(e) for n, e in zip(names, baseline.evaluation.errors, strict=True)},
            "cost": float(baseline.evaluation.cost),
            "feasible": bool(baseline.evaluation.feasible),
        },
        "thesis": {"result": scenario.thesis.result, "errors": _floats(scenario.thesis.errors)},
        "trajectory_file": "trajectory.npz",
    }
    lb = lower_bound(problem, result.rollout.q) if bound else None
    if lb is not None:
        record["lower_bound"] = {"cost": float(lb.cost), "kind": lb.kind, "errors": _floats(lb.errors)}
    r = result.rollout
    np.savez_compressed(
        out / "trajectory.npz", times=r.times, q=r.q, qdot=r.qdot, points=r.points, references=r.references,
        alpha=r.alpha, params=result.params, task_names=np.array(names),
        joint_names=np.array(problem.robot.joint_names),
    )  # fmt: skip
    if figures:
        from softprio.report import write_figures, write_html_report

        record["figures"] = [p.name for p in write_figures(out, problem, result, baseline)]
        write_html_report(out / "report.html", problem, result, baseline, summary=None)
        record["report"] = "report.html"
    return record


def _output_dir(path: str | Path) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot use {str(out)!r} as output directory: {exc.strerror or exc}") from None
    return out


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _run_named(name: str, out_dir: str, seed: int | None, max_evals: int | None, figures: bool) -> dict[str, Any]:
    os.environ.setdefault("MPLBACKEND", "Agg")
    return run_scenario(load_scenario(name), Path(out_dir) / name, seed=seed, max_evals=max_evals, figures=figures)


def _expected_cost(name: str) -> int:
    """Rough relative run time, to start the slow scenarios first (balanced tracking bounds take longest)."""
    sc = load_scenario(name)
    tracking = any(t.type == "tracking" for t in sc.tasks)
    return 4 if tracking and sc.cost.aggregate == "balanced" and len(sc.cost.tasks) > 1 else 1


def reproduce(
    out_dir: str | Path,
    names: Sequence[str] | None = None,
    jobs: int | None = None,
    seed: int | None = None,
    max_evals: int | None = None,
    figures: bool = True,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Run the built-in scenarios (thesis chapter 3) into ``out_dir/<scenario>/`` and write the summary.

    Args:
        jobs: worker processes (default: the number of CPUs, at most the number of scenarios).
        on_done: called with each scenario's record as it finishes.
    Returns the content of ``summary.json``.
    """
    from softprio.scenarios.summary import write_summary

    out = _output_dir(out_dir)
    todo = list(names) if names is not None else scenario_names()
    for name in todo:
        load_scenario(name)  # fail fast, before any work, on a bad name
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    t0 = time.perf_counter()
    records: dict[str, dict[str, Any]] = {}
    if n_jobs == 1:
        for name in todo:
            records[name] = _run_named(name, str(out), seed, max_evals, figures)
            if on_done is not None:
                on_done(records[name])
    else:
        with ProcessPoolExecutor(max_workers=n_jobs) as pool:
            slow_first = sorted(todo, key=_expected_cost, reverse=True)
            futures = {pool.submit(_run_named, name, str(out), seed, max_evals, figures): name for name in slow_first}
            for fut in as_completed(futures):
                rec = fut.result()
                records[futures[fut]] = rec
                if on_done is not None:
                    on_done(rec)
    ordered = [records[name] for name in todo]
    return write_summary(out, ordered, wall_seconds=time.perf_counter() - t0, jobs=n_jobs)
