"""Benchmark of the learning itself: softprio's learner against pycma's CMA-ES on the built-in scenarios.

Protocol. Each built-in scenario (or the ones named) is compiled once with
:func:`~softprio.scenarios.problem.build_problem` on the thesis's search space
(:func:`~softprio.scenarios.overrides.thesis_space`: fixed gains, one resolution, no strict fallback); both
optimisers then search the same priority parameters π (n_tasks × n_rbf) of that one
:class:`~softprio.scenarios.problem.Problem`:

- **softprio**: :func:`softprio.scenarios.learn.learn` with the scenario's search method (``optimizer.method``,
  default ``"auto"``, :func:`~softprio.scenarios.learn.search_method`: on this search space the population search
  of :mod:`softprio.scenarios.population` for a balanced cost, the portfolio of :mod:`softprio.scenarios.portfolio`
  for another cost without A-level constraints, the restarted (1+1)-CMA-ES with them; ``--method`` picks one for
  every scenario), seed s, budget ``max_evals``, on one thread per core (``--threads``); its rollouts are counted in the
  search's fixed order, the same for any number of threads;
- **pycma**: ``cma.fmin_con2`` (its default (μ/μ_w, λ)-CMA-ES with augmented-Lagrangian constraints, no restarts)
  where the scenario has A-level constraints, ``cma.fmin2`` where it has none; seed s, pycma's defaults otherwise.

Both get the same cost and constraints (``problem.evaluate(x)``: the B-level cost; feasible where every A-level
g_j ≤ 0 and the cost is finite), the same box (``priorities.bound``; pycma through its ``bounds`` option), the same
start x0 (zeros, or ``optimizer.x0``), the same step size σ0 (``optimizer.sigma0``; pycma's ``sigma0`` argument)
and the same budget: ``optimizer.max_evals`` rollouts per run, or ``max_evals`` when given.

An **evaluation** is one rollout: one call of ``problem.evaluate``. pycma's ``fmin_con2`` asks for f and g at the
same x in two calls; both are answered from one rollout (cached by the exact bytes of x), so every distinct point
costs one rollout, as in softprio's ``fg`` mode. pycma is stopped (by an exception from its objective) when it asks
for a new point after the budget is spent. The learner's own extra rollouts (its kernel warm-up and the final
rollout of the returned parameters) evaluate nothing for the search and are not counted. A row's wall time is
that of the optimiser's runs on the scenario, without the one-off loading (after installing: compiling) of the
kernel and compiled score, as ``learn``'s own ``seconds`` (:func:`~softprio.scenarios.learn.prepare` runs before
the clocks start).

Seeds 1, 2, …, ``seeds`` for both optimisers (pycma reads seed 0 as "random", hence the offset).

**Target** per scenario: the best feasible cost f_best that any run of either optimiser found, plus a tolerance —
1e-4 absolute (0.1 mm) when the cost is a reaching cost (every costed task is a
:class:`~softprio.tasks.ReachingTask`; such a cost can reach 0), else 1 % of f_best (relative). A run **succeeds**
if one of its rollouts is feasible with cost ≤ target; its evals-to-target is the rollout count up to and
including the first such rollout. Rows report the median evals-to-target over the successful runs and the median
final best feasible cost over all runs (a run without a feasible rollout counts as +inf).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.bench.optim import PYCMA_MISSING_NOTE, add_pycma
from softprio.bench.table import aligned
from softprio.errors import ConfigError
from softprio.scenarios.library import builtin_scenario, scenario_names
from softprio.scenarios.problem import Evaluation, Problem, build_problem
from softprio.scenarios.schema import Scenario
from softprio.tasks import ReachingTask

__all__ = [
    "PYCMA_MISSING_NOTE",
    "REACHING_ABS_TOL",
    "REL_TOL",
    "RunTrace",
    "format_learn_table",
    "is_reaching_cost",
    "learn_target",
    "pycma_function",
    "pycma_trace",
    "run_learn_benchmark",
    "softprio_trace",
]

Array = NDArray[np.float64]

#: Relative tolerance of the target above the best feasible cost found.
REL_TOL = 0.01
#: Absolute tolerance of the target for a reaching cost [m] (0.1 mm).
REACHING_ABS_TOL = 1e-4


@dataclass(frozen=True)
class RunTrace:
    """Every rollout of one run, in the order the optimiser asked for them.

    Attributes:
        optimizer: ``"softprio"`` or ``"pycma"``.
        seed: the run's seed.
        feasible: per rollout, whether it was feasible, shape (n_rollouts,).
        cost: per rollout, its B-level cost, shape (n_rollouts,).
        threads: threads the run used (the learner's ``stop["threads"]``; 1 for pycma).
    """

    optimizer: str
    seed: int
    feasible: NDArray[np.bool_]
    cost: Array
    threads: int = 1

    @property
    def n_rollouts(self) -> int:
        return int(self.cost.shape[0])

    def best_so_far(self) -> Array:
        """The best feasible cost after each rollout (+inf until the first feasible one), shape (n_rollouts,)."""
        return np.minimum.accumulate(np.where(self.feasible, self.cost, np.inf)) if self.n_rollouts else np.zeros(0)

    @property
    def best_cost(self) -> float:
        """The best feasible cost of the run, +inf if no rollout was feasible."""
        best = self.best_so_far()
        return float(best[-1]) if best.size else math.inf

    def evals_to(self, target: float | None) -> int | None:
        """Rollouts up to and including the first feasible one with cost ≤ ``target``; None if there is none."""
        if target is None:
            return None
        hits = np.flatnonzero(self.feasible & (self.cost <= target))
        return int(hits[0]) + 1 if hits.size else None


class _Recorder:
    """Records (feasible, cost) of every rollout."""

    def __init__(self) -> None:
        self.feasible: list[bool] = []
        self.cost: list[float] = []

    def add(self, ev: Evaluation) -> None:
        self.feasible.append(ev.feasible)
        self.cost.append(float(ev.cost))

    def __len__(self) -> int:
        return len(self.cost)

    def trace(self, optimizer: str, seed: int) -> RunTrace:
        return RunTrace(optimizer, seed, np.array(self.feasible, dtype=bool), np.array(self.cost, dtype=np.float64))


def _start(problem: Problem) -> Array:
    """The start x0 of the scenario, as the learner takes it: zeros, or ``optimizer.x0``."""
    x0 = problem.scenario.optimizer.x0
    return np.zeros(problem.plan.n_params) if x0 is None else np.asarray(x0, dtype=np.float64)


def softprio_trace(problem: Problem, seed: int, budget: int, threads: int | None = None) -> RunTrace:
    """One run of :func:`softprio.scenarios.learn.learn` (restarts included) on ``threads`` threads (default the
    scenario's), every search rollout recorded in the search's fixed order (the same for any number of threads)."""
    from softprio.scenarios.learn import learn

    recorder = _Recorder()
    result = learn(problem, seed=seed, max_evals=budget, threads=threads, observe=recorder.add)
    return dataclasses.replace(recorder.trace("softprio", seed), threads=int(result.stop.get("threads", 1)))


class _BudgetSpent(Exception):
    """Raised by the pycma wrapper when pycma asks for a new point after the budget is spent."""


def pycma_function(problem: Problem) -> str:
    """``"fmin_con2"`` for a problem with A-level constraints, ``"fmin2"`` without."""
    return "fmin_con2" if problem.n_constraints > 0 else "fmin2"


def pycma_trace(problem: Problem, seed: int, budget: int) -> RunTrace:
    """One run of ``cma.fmin_con2`` (or ``cma.fmin2``), one rollout per distinct x, stopped at ``budget`` rollouts."""
    import cma

    recorder = _Recorder()
    last: dict[bytes, Evaluation] = {}  # the last point's rollout: f and g of one x come from it

    def rollout(x: Any) -> Evaluation:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if key in last:
            return last[key]
        if len(recorder) >= budget:
            raise _BudgetSpent
        ev = problem.evaluate(x)
        recorder.add(ev)
        last.clear()
        last[key] = ev
        return ev

    def objective(x: Any) -> float:
        return float(rollout(x).cost)

    def constraints(x: Any) -> list[float]:
        return [float(v) for v in rollout(x).g]

    lo, hi = problem.plan.profile.bounds
    options: dict[str, Any] = {
        "seed": seed,
        "maxfevals": budget,
        "bounds": [[float(v) for v in lo], [float(v) for v in hi]],
        "verbose": -9,
        "verb_disp": 0,
        "verb_log": 0,
    }
    x0 = [float(v) for v in _start(problem)]
    sigma0 = float(problem.scenario.optimizer.sigma0)
    with warnings.catch_warnings(), _no_al_files():
        warnings.simplefilter("ignore")
        try:
            if problem.n_constraints > 0:
                cma.fmin_con2(objective, x0, sigma0, constraints=constraints, options=options)
            else:
                cma.fmin2(objective, x0, sigma0, options=options)
        except _BudgetSpent:
            pass
    return recorder.trace("pycma", seed)


@contextmanager
def _no_al_files() -> Iterator[None]:
    """Keep pycma's augmented Lagrangian from creating its ``outcmaes/`` log folder in the working directory: it
    builds its loggers before ``verb_log=0`` reaches it. pycma's own switch is its module's logger class."""
    import cma.constraints_handler as handler
    import cma.logger

    saved = handler._Logger
    handler._Logger = cma.logger.LoggerDummy
    try:
        yield
    finally:
        handler._Logger = saved


def is_reaching_cost(problem: Problem) -> bool:
    """Whether every costed task is a reaching task (a cost in [m] that can reach 0)."""
    return all(isinstance(problem.tasks[int(i)], ReachingTask) for i in problem.cost_index)


def learn_target(best_cost: float, reaching: bool) -> float | None:
    """The target for a scenario whose best feasible cost found is ``best_cost`` (None if nothing was feasible):
    ``best_cost + 1e-4`` for a reaching cost, else ``best_cost + 0.01 |best_cost|``."""
    if not math.isfinite(best_cost):
        return None
    return best_cost + (REACHING_ABS_TOL if reaching else REL_TOL * abs(best_cost))


def _median_or_none(values: Sequence[float]) -> float | None:
    if not values:
        return None
    m = float(statistics.median(values))
    return m if math.isfinite(m) else None


def _row(name: str, optimizer: str, function: str, traces: Sequence[RunTrace], target: float | None,
         reaching: bool, budget: int, seconds: float) -> dict[str, Any]:
    evals = [e for e in (t.evals_to(target) for t in traces) if e is not None]
    finals = [t.best_cost for t in traces]
    return {
        "scenario": name,
        "optimizer": optimizer,
        "function": function,
        "runs": len(traces),
        "successes": len(evals),
        "median_evals": float(statistics.median(evals)) if evals else None,
        "median_cost": _median_or_none(finals),
        "target": target,
        "target_rule": "absolute" if reaching else "relative",
        "feasible_runs": sum(math.isfinite(c) for c in finals),
        "budget": budget,
        "median_rollouts": float(statistics.median(t.n_rollouts for t in traces)),
        "seconds": seconds,
    }


def _scenarios(scenarios: Sequence[str | Scenario] | None) -> list[Scenario]:
    """The scenarios to run, all loaded before any runs (an unknown name fails at once)."""
    items: Sequence[str | Scenario] = scenario_names() if scenarios is None else scenarios
    if not items:
        raise ConfigError("scenarios: give at least one scenario name (or none for all)")
    return [s if isinstance(s, Scenario) else builtin_scenario(s) for s in items]


def run_learn_benchmark(
    seeds: int = 11,
    include_pycma: bool = True,
    progress: Callable[[str], None] | None = None,
    *,
    scenarios: Sequence[str | Scenario] | None = None,
    max_evals: int | None = None,
    threads: int | None = None,
    method: str | None = None,
) -> list[dict[str, Any]]:
    """Learn each scenario with softprio (and pycma); rows of the ``{"learn": [...]}`` JSON schema.

    seeds: runs per scenario and optimiser (seeds 1..seeds); include_pycma: also run pycma (skipped with a note
    through ``progress`` when it is not installed); progress: called with a line of text after each scenario and
    optimiser; scenarios: built-in names or :class:`~softprio.scenarios.schema.Scenario` s (default: all built-in);
    max_evals: rollout budget per run (default: each scenario's ``optimizer.max_evals``); threads: softprio's
    threads (default or 0: one per core); method: softprio's ``optimizer.method`` (default each scenario's).

    Each row: ``{"scenario", "optimizer": "softprio" | "pycma", "function": "learn" | "fmin_con2" | "fmin2",
    "runs", "successes", "median_evals": float | None (median rollouts to the target over the successful runs),
    "median_cost": float | None (median final best feasible cost over all runs; None when it is +inf, i.e. at
    least half the runs found no feasible point), "target": float | None (None: no run found a feasible point),
    "target_rule": "absolute" | "relative", "feasible_runs", "budget", "median_rollouts" (rollouts a run spent),
    "seconds" (wall time of the optimiser's runs on the scenario), "threads" (threads the optimiser used),
    "method" (softprio's search method; pycma's function for pycma)}``. A scenario with nothing to learn (a strict
    hierarchy) is skipped with a note.
    """
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"seeds must be an integer >= 1, got {seeds!r}")
    if max_evals is not None and (isinstance(max_evals, bool) or not isinstance(max_evals, int) or max_evals < 1):
        raise ConfigError(f"max_evals must be None or an integer >= 1, got {max_evals!r}")
    from softprio.scenarios.learn import prepare, resolve_threads, search_method

    n_threads = resolve_threads(0 if threads is None else threads)
    loaded = _scenarios(scenarios)

    def ours(problem: Problem, seed: int, budget: int) -> RunTrace:
        return softprio_trace(problem, seed, budget, n_threads)

    runners: list[tuple[str, Callable[[Problem, int, int], RunTrace]]] = [("softprio", ours)]
    add_pycma(runners, pycma_trace, include_pycma, progress)
    rows: list[dict[str, Any]] = []
    from softprio.scenarios.overrides import apply_overrides, thesis_space

    for scenario in loaded:
        # the optimisers are compared on one search space, the thesis's: the priorities alone
        spaced = thesis_space(scenario)
        if method is not None:
            spaced = apply_overrides(spaced, {"optimizer.method": method}, source="softprio bench learn --method")
        problem = build_problem(spaced)
        if problem.plan.n_params == 0:
            if progress is not None:
                progress(f"{scenario.name}: a strict hierarchy, nothing to learn: skipped")
            continue
        budget = scenario.optimizer.max_evals if max_evals is None else max_evals
        reaching = is_reaching_cost(problem)
        runs: list[tuple[str, str, list[RunTrace], float]] = []
        prepare(problem)  # the kernel and compiled score loaded (after installing: compiled) outside the clocks
        for label, runner in runners:
            start = time.perf_counter()
            traces = [runner(problem, seed, budget) for seed in range(1, seeds + 1)]
            function = "learn" if label == "softprio" else pycma_function(problem)
            runs.append((label, function, traces, time.perf_counter() - start))
        target = learn_target(min(t.best_cost for _, _, traces, _ in runs for t in traces), reaching)
        for label, function, traces, seconds in runs:
            row = _row(scenario.name, label, function, traces, target, reaching, budget, seconds)
            method_used = search_method(problem, budget) if label == "softprio" else function
            row["threads"] = max(t.threads for t in traces)
            row["method"] = method_used
            rows.append(row)
            if progress is not None:
                progress(f"{scenario.name}: {label} ({function}) {row['successes']}/{row['runs']} successes, "
                         f"median evals {_fmt_evals(row['median_evals'])}, median cost "
                         f"{_fmt_cost(row['median_cost'])}, target {_fmt_cost(target, '-')} ({seconds:.1f} s)")
    return rows


def _fmt_evals(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def _fmt_cost(value: float | None, missing: str = "inf") -> str:
    return missing if value is None else f"{value:.4g}"


def format_learn_table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table: per scenario the target and, per optimiser, successes, median evals-to-target and
    median final cost, and the ratio of median evals softprio / pycma (below 1: softprio needs fewer rollouts)."""
    by_key = {(r["scenario"], r["optimizer"]): r for r in rows}
    names = list(dict.fromkeys(r["scenario"] for r in rows))
    has_pycma = any(r["optimizer"] == "pycma" for r in rows)

    def cells(row: dict[str, Any] | None) -> list[str]:
        if row is None:
            return ["-", "-", "-", "-"]
        return [f"{row['successes']}/{row['runs']}", _fmt_evals(row["median_evals"]), _fmt_cost(row["median_cost"]),
                f"{row['seconds']:.1f}"]

    header = ["scenario", "budget", "target", "softprio succ", "evals", "cost", "s"]
    if has_pycma:
        header += ["pycma succ", "evals", "cost", "s", "ratio"]
    lines = [header]
    any_inf = False
    for name in names:
        ours, theirs = by_key.get((name, "softprio")), by_key.get((name, "pycma"))
        first = ours or theirs
        assert first is not None
        line = [name, str(first["budget"]), _fmt_cost(first["target"], "-"), *cells(ours)]
        any_inf |= ours is not None and ours["median_cost"] is None
        if has_pycma:
            line += cells(theirs)
            any_inf |= theirs is not None and theirs["median_cost"] is None
            a = ours["median_evals"] if ours else None
            b = theirs["median_evals"] if theirs else None
            line.append(f"{a / b:.2f}" if a is not None and b is not None and b > 0 else "-")
        lines.append(line)
    text = aligned(lines)
    methods = sorted({str(r.get("method", "?")) for r in rows if r["optimizer"] == "softprio"})
    threads = sorted({int(r.get("threads", 1)) for r in rows if r["optimizer"] == "softprio"})
    footer = [
        "evals: median rollouts to the first feasible cost <= target, over successful runs; cost: median final best "
        "feasible cost over all runs; s: wall time of all the optimiser's runs on the scenario",
        f"softprio: learn, method {'/'.join(methods)}, {'/'.join(map(str, threads))} thread(s); pycma: 1 thread",
        f"target: best feasible cost of any run + {REACHING_ABS_TOL:g} (reaching costs, [m]) or + "
        f"{REL_TOL:.0%} (others)",
    ]
    if any_inf:
        footer.append("inf: at least half of the runs found no feasible point (median_cost None in the JSON)")
    if has_pycma:
        constrained = [n for n in names if by_key.get((n, "pycma"), {}).get("function") == "fmin_con2"]
        footer.append("ratio = softprio evals / pycma evals; pycma: cma.fmin_con2 on the scenarios with A-level "
                      f"constraints ({', '.join(constrained) or 'none'}), cma.fmin2 on the others")
    else:
        footer.append("note: no pycma rows (not requested, or pycma not installed: pip install 'softprio[bench]')")
    return "\n".join([*text, *footer])
