"""Sweep benchmark: the throughput of the embedded Dask cluster on 1 and N workers, and its overhead per run.

- **Throughput**: ``n_runs`` runs of ``scenario`` (seeds 0, 1, ...; the scenario's own budget; the lower bound on,
  no figures), computed by :func:`softprio.sweep.run_sweep` on an embedded ``LocalCluster`` of 1, then of
  ``workers`` processes. Timed from the first submission to the last run folder written; the cluster's start
  (with a warm-up run in every worker, which loads the compiled kernel) is timed apart. The goal on 2 cores:
  2 workers give at least 1.7× the throughput of 1.
- **Overhead**: ``n_runs`` short runs (``overhead_evals`` rollouts each), computed once in this process — the same
  task function and the same writing of the run folder, with no Dask — and once on a 1-worker cluster. The
  overhead per run is the difference of the two times over the number of runs; the goal is at most 50 ms.

Every phase writes into a fresh temporary folder. The numbers depend on what else the machine is doing: run it on a
quiet machine, and more than once; each throughput row has the median learning time of a run and the 1-minute
load average at its end, to tell.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from softprio.errors import InputError

Progress = Callable[[str], None]
#: Goals: throughput ratio of 2 workers over 1; overhead per run [s].
GOAL_RATIO = 1.7
GOAL_OVERHEAD_S = 0.050


def _warm_up() -> None:
    """One tiny run (it loads the compiled rollout kernel and every module a run needs)."""
    from softprio.runs.run import run_scenario
    from softprio.scenarios.library import builtin_scenario

    with tempfile.TemporaryDirectory() as tmp:
        run_scenario(builtin_scenario("nao-ttc-left"), tmp, max_evals=5, figures=False, bound=False)


def _plan(scenario: str, n_runs: int, max_evals: int | None, bound: bool) -> tuple[Any, list[Any]]:
    from softprio.sweep.spec import parse_sweep, plan_runs

    grid = {"optimizer.max_evals": [max_evals]} if max_evals is not None else {}
    spec = parse_sweep({"scenarios": [scenario], "seeds": f"0:{n_runs}", "grid": grid,
                        "run": {"figures": False, "bound": bound}})
    return spec, plan_runs(spec)


def _on_cluster(runs: list[Any], options: Any, workers: int) -> tuple[float, float, int, float | None]:
    """(start seconds, compute seconds, failed runs, median learning seconds of a run) of ``runs`` on an embedded
    cluster of ``workers``."""
    from softprio.sweep.engine import dask_client, run_sweep
    from softprio.sweep.stats import describe
    from softprio.sweep.store import RunStore

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, dask_client(workers=workers, retries=options.retries) as client:
        client.wait_for_workers(workers, timeout=120)
        client.run(_warm_up)
        t1 = time.perf_counter()
        progress = run_sweep(runs, Path(tmp), options, client=client)
        t2 = time.perf_counter()
        store = RunStore(Path(tmp))
        learning = describe([(store.record(r.run_id) or {}).get("seconds") for r in runs])["median"]
    return t1 - t0, t2 - t1, len(progress.failed), learning


def _in_process(runs: list[Any], options: Any) -> tuple[float, int]:
    """(seconds, failed runs) of ``runs`` computed one after the other here, written as the client writes them."""
    from softprio.sweep.store import RunStore
    from softprio.sweep.task import execute_run

    _warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(Path(tmp))
        failed = 0
        t0 = time.perf_counter()
        for run in runs:
            output = execute_run(run, options)
            store.write(run, output)
            failed += not output.ok
        return time.perf_counter() - t0, failed


def run_sweep_benchmark(
    n_runs: int = 40,
    scenario: str = "nao-balanced",
    workers: int = 2,
    overhead_evals: int = 30,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """The rows of the sweep benchmark (see the module docstring): one per measurement."""
    if n_runs < 2:
        raise InputError(f"the sweep benchmark needs at least 2 runs, got {n_runs}")
    if workers < 2:
        raise InputError(f"the sweep benchmark compares 1 worker with more; give at least 2 workers, got {workers}")
    say = progress or (lambda _msg: None)
    cores = os.cpu_count() or 1
    rows: list[dict[str, Any]] = []
    spec, runs = _plan(scenario, n_runs, None, bound=True)
    walls = {}
    for n in (1, workers):
        say(f"throughput: {n_runs} runs of {scenario} on {n} worker(s) ...")
        start, wall, failed, learning = _on_cluster(runs, spec.run, n)
        walls[n] = wall
        rows.append({"measure": "throughput", "scenario": scenario, "runs": n_runs, "workers": n, "cores": cores,
                     "start_s": start, "wall_s": wall, "runs_per_s": n_runs / wall, "failed": failed,
                     "median_learning_s": learning, "load_average": os.getloadavg()[0]})
        say(f"  {wall:.1f} s ({n_runs / wall:.3f} runs/s; cluster start and warm-up {start:.1f} s)")
    rows[-1]["ratio_to_1_worker"] = walls[1] / walls[workers]
    rows[-1]["goal_ratio"] = GOAL_RATIO if workers == 2 else None
    spec, short = _plan(scenario, n_runs, overhead_evals, bound=False)
    say(f"overhead: {n_runs} runs of {overhead_evals} rollouts in this process ...")
    inproc, failed_in = _in_process(short, spec.run)
    say("overhead: the same runs on 1 worker ...")
    start, wall, failed, _ = _on_cluster(short, spec.run, 1)
    per_run = (wall - inproc) / n_runs
    rows.append({"measure": "overhead", "scenario": scenario, "runs": n_runs, "workers": 1, "cores": cores,
                 "evals": overhead_evals, "in_process_s": inproc, "wall_s": wall, "start_s": start,
                 "overhead_per_run_s": per_run, "goal_overhead_s": GOAL_OVERHEAD_S, "failed": failed + failed_in})
    say(f"  in process {inproc:.2f} s, on the cluster {wall:.2f} s: {1000 * per_run:.1f} ms a run")
    return rows


def format_sweep_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text account of :func:`run_sweep_benchmark` rows, beside the goals."""
    out = []
    for r in rows:
        if r["measure"] == "throughput":
            line = (f"throughput  {r['runs']} runs of {r['scenario']} on {r['workers']} worker(s): "
                    f"{r['wall_s']:.1f} s, {r['runs_per_s']:.3f} runs/s (cluster start + warm-up {r['start_s']:.1f} s; "
                    f"median learning {r['median_learning_s']:.2f} s a run; load average {r['load_average']:.1f})")
            if "ratio_to_1_worker" in r:
                goal = f"; goal >= {r['goal_ratio']:g}" if r.get("goal_ratio") else ""
                line += f"; {r['ratio_to_1_worker']:.2f}x the throughput of 1 worker{goal}"
        else:
            line = (f"overhead    {r['runs']} runs of {r['evals']} rollouts: in process {r['in_process_s']:.2f} s, on "
                    f"1 worker {r['wall_s']:.2f} s: {1000 * r['overhead_per_run_s']:.1f} ms a run (goal <= "
                    f"{1000 * r['goal_overhead_s']:.0f} ms)")
        if r["failed"]:
            line += f"; {r['failed']} runs FAILED"
        out.append(line)
    cores = rows[0]["cores"] if rows else 0
    out.append(f"on {cores} cores; times from the first submission to the last run folder written. A median learning "
               "time that grows with the workers, or a load average above the workers, means other work shared the "
               "cores")
    return "\n".join(out)
