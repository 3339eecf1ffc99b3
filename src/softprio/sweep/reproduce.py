"""``softprio reproduce --seeds N``: the built-in scenarios, N seeds each, as a sweep; a summary of medians and
spreads beside the thesis and the bounds.

Scenario S runs with the seeds s, s + 1, ..., s + N − 1, s its own ``seed`` (or ``--seed``), so its first run is
the single-seed reproduction's. The runs go through the sweep machinery (:mod:`softprio.sweep.engine`: Dask,
resumable, ``DIR/runs/<run-id>/``, ``sweep.json``/``.md``/``.csv``, box plots), without per-run figures; then
``summary.json`` and ``summary.md`` give per scenario the median and spread over the seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from softprio.outputs import json_text, write_atomic
from softprio.scenarios.library import builtin_scenario, scenario_names
from softprio.scenarios.summary import summary_rows
from softprio.seeding import MAX_SEED, check_seed
from softprio.sweep.engine import OnRun, SweepProgress
from softprio.sweep.spec import PlannedRun, parse_sweep, plan_runs
from softprio.sweep.stats import describe, fmt
from softprio.sweep.store import RunStore
from softprio.sweep.sweep import SweepOutcome, execute_sweep


def seed_runs(n_seeds: int, names: Sequence[str] | None = None, seed: int | None = None,
              max_evals: int | None = None) -> tuple[Any, list[PlannedRun]]:
    """The sweep spec and runs of the built-in scenarios ``names`` (default: all), ``n_seeds`` seeds each."""
    from softprio.errors import ConfigError

    todo = list(names) if names is not None else scenario_names()
    if n_seeds < 1:
        raise ConfigError(f"--seeds must be at least 1, got {n_seeds}")
    seeds: dict[str, list[int]] = {}
    for name in todo:
        first = check_seed(seed, "--seed", ConfigError) if seed is not None else builtin_scenario(name).seed
        if first + n_seeds - 1 > MAX_SEED:
            raise ConfigError(f"--seeds {n_seeds} from seed {first} passes the largest seed {MAX_SEED}")
        seeds[name] = list(range(first, first + n_seeds))
    grid = {"optimizer.max_evals": [max_evals]} if max_evals is not None else {}
    spec = parse_sweep({"scenarios": todo, "grid": grid, "run": {"figures": False, "bound": True}},
                       source="of 'softprio reproduce --seeds'")
    return spec, plan_runs(spec, seeds=seeds)


def reproduce_seeds(
    out_dir: str | Path,
    n_seeds: int,
    names: Sequence[str] | None = None,
    seed: int | None = None,
    max_evals: int | None = None,
    workers: int | None = None,
    figures: bool = True,
    on_start: Callable[[SweepProgress], None] | None = None,
    on_run: OnRun | None = None,
) -> tuple[SweepOutcome, dict[str, Any]]:
    """Run the built-in scenarios ``n_seeds`` seeds each into ``out_dir``; write the sweep's files and
    ``summary.json`` / ``summary.md``; return the sweep's outcome and the summary.

    On an interrupt the summary of the finished runs is written, marked partial, and :class:`KeyboardInterrupt` is
    raised again.
    """
    from softprio.sweep.sweep import prepare_sweep_folder

    out = prepare_sweep_folder(out_dir)
    spec, runs = seed_runs(n_seeds, names, seed, max_evals)
    title = f"softprio reproduce --seeds {n_seeds}"
    try:
        outcome = execute_sweep(spec, runs, out, workers=workers, on_start=on_start, on_run=on_run, title=title,
                                figures=figures)
    except KeyboardInterrupt:
        write_seed_summary(out, runs, n_seeds)
        raise
    return outcome, write_seed_summary(out, runs, n_seeds)


def _scenario_row(name: str, records: list[dict[str, Any]], n_planned: int) -> dict[str, Any]:
    rows = summary_rows(records)
    tasks = list(dict.fromkeys(t for r in rows for t in r["errors"]))
    first = records[0] if records else {}
    bounds = [r["lower_bound"]["cost"] if r["lower_bound"] else None for r in rows]
    return {
        "scenario": name,
        "runs": len(rows),
        "planned": n_planned,
        "seeds": [r["seed"] for r in records],
        "thesis_result": first.get("thesis", {}).get("result", ""),
        "thesis_errors": first.get("thesis", {}).get("errors", {}),
        "errors": {t: describe([r["errors"].get(t) for r in rows]) for t in tasks},
        "cost": describe([r["cost"] for r in rows]),
        "baseline_cost": describe([r["baseline_cost"] for r in rows]),
        "lower_bound": describe(bounds),
        "cost_over_bound": describe([r["cost_over_bound"] for r in rows]),
        "within_goal": sum(bool(r["within_goal"]) for r in rows),
        "feasible": sum(bool(r["feasible"]) for r in rows),
        "evaluations": describe([r["evaluations"] for r in rows])["median"],
        "seconds": describe([r["seconds"] for r in rows])["median"],
    }


def write_seed_summary(out: Path, runs: Sequence[PlannedRun], n_seeds: int) -> dict[str, Any]:
    """``summary.json`` and ``summary.md`` over the seeds, from the run folders; returns the summary."""
    store = RunStore(out)
    by_name: dict[str, list[PlannedRun]] = {}
    for run in runs:
        by_name.setdefault(run.scenario, []).append(run)
    scenarios = []
    for name, planned in by_name.items():
        records = [rec for run in planned if (rec := store.record(run.run_id)) is not None]
        scenarios.append(_scenario_row(name, records, len(planned)))
    missing = sum(s["planned"] - s["runs"] for s in scenarios)
    summary = {"seeds_per_scenario": n_seeds, "scenarios": scenarios, "partial": missing > 0,
               "runs_missing": missing, "all_builtin": sorted(by_name) == sorted(scenario_names())}
    write_atomic(out / "summary.json", json_text(summary))
    write_atomic(out / "summary.md", _markdown(summary))
    return summary


def _spread(d: dict[str, Any]) -> str:
    if d["median"] is None:
        return "–"
    return f"{fmt(d['median'])} [{fmt(d['q1'])}, {fmt(d['q3'])}]"


def _markdown(summary: dict[str, Any]) -> str:
    n = summary["seeds_per_scenario"]
    note = ([f"**Partial (interrupted):** {summary['runs_missing']} runs not finished; rerun the same command to "
             "finish them.", ""] if summary["partial"] else [])
    which = ("the thesis's chapter 3, and the Panda" if summary["all_builtin"]
             else f"{len(summary['scenarios'])} of the built-in scenarios")
    lines = [
        f"# softprio reproduce --seeds {n}: {which}, over {n} seeds",
        "",
        *note,
        "Each scenario ran with its seed s, s + 1, ..., s + N − 1 (the learner's seed: the optimiser's and the",
        "bound's starts; the teaching keeps the scenario's own). Per scenario: the median over the seeds and",
        "[q1, q3], the quartiles; cost range: min – max. Errors [m]: tracking — sum over steps; reaching — final",
        "distance. Bound: a cost no",
        "controller can beat. Goal: within 1.5× of the bound or within 1 mm of it (runs meeting it / runs).",
        "Per-run folders, sweep.md (with the IQR), sweep.csv and the box plots sweep_<scenario>.png hold the details.",
        "",
        "| scenario | thesis | thesis: errors | ours: errors, median [q1, q3] | cost, median [q1, q3] | cost range | "
        "bound | cost/bound | goal | feasible | evals | s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in summary["scenarios"]:
        thesis_errors = ", ".join(f"{k} {v:.4g}" for k, v in s["thesis_errors"].items()) or "–"
        errors = "; ".join(f"{t} {_spread(d)}" for t, d in s["errors"].items()) or "–"
        cost = s["cost"]
        cost_range = "–" if cost["min"] is None else f"{fmt(cost['min'])} – {fmt(cost['max'])}"
        ratio = s["cost_over_bound"]["median"]
        lines.append(
            f"| {s['scenario']} | {s['thesis_result'] or '–'} | {thesis_errors} | {errors} | {_spread(cost)} | "
            f"{cost_range} | {fmt(s['lower_bound']['median'])} | {'–' if ratio is None else f'{ratio:.2f}'} | "
            f"{s['within_goal']}/{s['runs']} | {s['feasible']}/{s['runs']} | {fmt(s['evaluations'])} | "
            f"{fmt(s['seconds'], 3)} |"
        )
    return "\n".join(lines) + "\n"
