"""The learner: a :class:`~softprio.scenarios.problem.Problem` in, a :class:`LearnResult` out.

The priority parameters π (n_tasks × n_rbf, bounded to the profile's box) are searched by the constrained
(1+1)-CMA-ES of :mod:`softprio.optim`: the A-level constraints are its constraints (a feasibility phase makes
them hold first), the B-level cost its objective. Every candidate costs one compiled rollout, which yields the
cost and the constraint values together (``fg`` mode). A strict-hierarchy scenario has nothing to learn: it is
rolled out once.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from softprio.control import StrictHierarchy
from softprio.optim import OptimizeResult, default_parameters
from softprio.optim.compiled import warm_up
from softprio.rollout import RolloutPlan, RolloutResult
from softprio.scenarios.member import answered, minimize_run
from softprio.scenarios.member import warm_up as warm_up_scoring
from softprio.scenarios.problem import Evaluation, Problem
from softprio.scenarios.scoring import Scorer

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LearnResult:
    """The outcome of learning one scenario.

    Attributes:
        scenario: scenario name.
        params: learned priority parameters, shape (n_params,) (empty for a strict hierarchy).
        rollout: the rollout with the learned parameters.
        evaluation: its errors, metrics, cost and constraint values.
        constraint_names: one name per A-level constraint.
        evaluations: rollouts spent by the optimiser (0 for a strict hierarchy).
        seconds: wall time of the learning [s].
        seed: the optimiser's seed.
        history: (evaluations, best feasible cost) pairs.
        stop: the optimiser's stop reasons (``runs``: one record per run), its ``method``, the ``threads`` it used.
        gains: every task's feedback gain [1/s] as the result runs it (learned, or the tasks' own), (n_tasks,).
        order: when a strict hierarchy beat the learned priorities (``[learning] strict_fallback``), its task order,
            highest priority first, and ``params`` is empty; None when the result is the learned priorities.
        n_rbf: the basis functions per task of the profile ``params`` belong to (coarse-to-fine learning may end
            finer than ``priorities.n_rbf``; 0: the scenario's).
    """

    scenario: str
    params: Array
    rollout: RolloutResult
    evaluation: Evaluation
    constraint_names: list[str]
    task_names: list[str]
    evaluations: int
    seconds: float
    seed: int
    history: list[tuple[int, float]]
    stop: dict[str, Any]
    gains: Array = dataclasses.field(default_factory=lambda: np.zeros(0))
    order: tuple[str, ...] | None = None
    n_rbf: int = 0

    @property
    def feasible(self) -> bool:
        return self.evaluation.feasible

    def constraints(self) -> list[dict[str, Any]]:
        """``[{"name", "value", "satisfied"}]`` per A-level constraint."""
        return [
            {"name": n, "value": float(v), "satisfied": bool(v <= 0.0)}
            for n, v in zip(self.constraint_names, self.evaluation.g, strict=True)
        ]

    def errors(self) -> dict[str, float]:
        """Task errors by name: [m] for point positions, [rad] for orientation and posture tasks."""
        return {n: float(e) for n, e in zip(self.task_names, self.evaluation.errors, strict=True)}

    def per_step_errors(self) -> dict[str, dict[str, float]]:
        """Per task, the mean and the largest per-step error over steps 1…N, ``{"mean", "max"}`` [m for points; rad
        for orientations and postures]: the sums of :meth:`errors` divided out, and their worst instant."""
        e = np.asarray(self.rollout.errors)[1:]
        return {n: {"mean": float(e[:, i].mean()), "max": float(e[:, i].max())} for i, n in enumerate(self.task_names)}

    def angle_errors(self, tasks: list[Any]) -> dict[str, float]:
        """Summed angle errors Σθ [rad] of the orientation and pose ``tasks`` (the problem's), by name (empty
        without such tasks)."""
        from softprio.tasks import OrientationTask, PoseTask

        ang = self.evaluation.angles
        if ang is None:
            return {}
        return {n: float(a) for n, a, t in zip(self.task_names, ang, tasks, strict=True)
                if isinstance(t, OrientationTask | PoseTask)}


def learn(
    problem: Problem,
    seed: int | None = None,
    max_evals: int | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    threads: int | None = None,
    observe: Callable[[Evaluation], None] | None = None,
) -> LearnResult:
    """Learn the priorities of ``problem`` (and, with ``[learning] gains``, every task's feedback gain).

    Args:
        problem: from :func:`~softprio.scenarios.problem.build_problem`.
        seed: optimiser seed (default: the scenario's).
        max_evals: rollout budget (default: the scenario's ``optimizer.max_evals``).
        progress: called as ``progress(evaluations, budget, best_cost)`` during the search.
        threads: threads evaluating rollouts at once (default the scenario's ``optimizer.threads``; 0: one per
            core). A seeded result is the same for any number.
        observe: called with every search rollout's evaluation, in the search's fixed order (the same for any
            number of threads), e.g. to trace a benchmark.

    ``optimizer.method`` picks the search (:func:`search_method`): ``"portfolio"``
    (:func:`~softprio.scenarios.portfolio.portfolio_search`), ``"population"``
    (:func:`~softprio.scenarios.population.population_search`) or ``"restarts"`` (the thesis's (1+1)-CMA-ES, restarted
    when a run stops early).

    With ``[learning] strict_fallback`` the result is then compared with every strict hierarchy (each task order,
    at the learned gains and at the tasks' own): one that is better is returned instead (``order``), so the result
    is never worse than fixed priorities. ``seconds`` of the result is the learning's wall time, the one-off loading
    or compiling of the kernel excluded.
    """
    from softprio.scenarios.space import SearchSpace

    sc = problem.scenario
    seed = sc.seed if seed is None else int(seed)
    if max_evals is not None:
        from softprio.checks import as_int
        from softprio.errors import ConfigError
        from softprio.scenarios.schema import MAX_EVALS

        max_evals = as_int(max_evals, "max_evals", ConfigError, low=1, high=MAX_EVALS)
    budget = sc.optimizer.max_evals if max_evals is None else max_evals
    n_threads = resolve_threads(sc.optimizer.threads if threads is None else threads)
    method = search_method(problem, budget)
    plan = problem.plan
    space = SearchSpace.of(problem)
    prepare(problem, space)
    start = time.perf_counter()
    if space.n == 0:  # a strict hierarchy with fixed gains: nothing to learn
        rollout = plan.run()
        ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
        return LearnResult(sc.name, np.zeros(0), rollout, ev, problem.constraint_names, problem.task_names, 0,
                           time.perf_counter() - start, seed, [], {"strict_hierarchy": True},
                           gains=space.nominal_gains.copy())

    x0 = np.zeros(plan.n_params) if sc.optimizer.x0 is None else np.asarray(sc.optimizer.x0, dtype=float)
    if x0.shape != (plan.n_params,):
        from softprio.errors import ConfigError

        raise ConfigError(f"optimizer.x0 must have {plan.n_params} values (n_tasks × n_rbf), got {x0.shape[0]}")
    bound = plan.profile.bound
    outside = np.flatnonzero(np.abs(x0) > bound)
    if outside.size:
        from softprio.errors import ConfigError

        raise ConfigError(f"optimizer.x0 must lie in the parameter box [-{bound:g}, {bound:g}] "
                          f"(priorities.bound); entries {outside.tolist()} are outside")
    stages = resolution_stages(sc.priorities.n_rbf, sc.learning.refine) if plan.n_params else [sc.priorities.n_rbf]
    shares = _stage_budgets(budget, len(stages))
    stages = stages[: len(shares)]
    history: list[tuple[int, float]] = []
    stops: list[dict[str, Any]] = []
    best = [np.inf]
    used = 0
    best_res: OptimizeResult | None = None
    restart = 0
    kept: tuple[Problem, SearchSpace, OptimizeResult] | None = None  # the best over the stages
    for stage, (n_rbf, share) in enumerate(zip(stages, shares, strict=True)):
        if stage:  # re-express the best so far on the finer profile, then continue from there
            finer = problem.with_resolution(n_rbf)
            assert best_res is not None
            coarse_params, coarse_gains = space.split(best_res.x)
            assert coarse_params is not None
            fine_space = SearchSpace.of(finer)
            times = plan.times[:-1]
            start_x = fine_space.join(plan.profile.refined(coarse_params, finer.plan.profile, times, plan.horizon),
                                      np.log(coarse_gains) if fine_space.learn_gains else None)
            problem, plan, space = finer, finer.plan, fine_space
            starts: list[Array] = [start_x]
            sigma = space.sigma0(sc.optimizer.sigma0 * REFINE_SIGMA)
            best_res = None
        else:
            starts = _first_starts(space, x0, plan)
            sigma = space.sigma0(sc.optimizer.sigma0)
        stage_end = used + share
        if method in ("portfolio", "population"):
            stage_best, used, restart = _parallel_search(problem, space, starts, sigma, used, share, budget, seed,
                                                         restart, stage, stage == len(stages) - 1, n_threads,
                                                         history, stops, best, progress, observe, method)
        else:
            stage_best, used, restart = _search(problem, space, starts, sigma, used, stage_end, budget, seed,
                                                restart, stage, stage == len(stages) - 1, n_threads, history, stops,
                                                best, progress, observe)
        best_res = stage_best
        if kept is None or _better(stage_best, kept[2]):
            kept = (problem, space, stage_best)
    assert kept is not None
    problem, space, best_res = kept
    plan = problem.plan
    found, gains = space.split(best_res.x)
    params = np.zeros(0) if found is None else found
    rollout = plan.run(found, gains=gains)
    ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
    stop: dict[str, Any] = {"restarts": restart, "runs": stops}
    order: tuple[str, ...] | None = None
    if sc.learning.strict_fallback and plan.controller.uses_priorities:
        fallback = best_strict(problem, [gains, space.nominal_gains])
        stop["learned_cost"] = float(ev.cost)
        if fallback is not None and fallback.evaluation.rank() < ev.rank():
            order, gains, rollout, ev, params = fallback.order, fallback.gains, fallback.rollout, fallback.evaluation, \
                np.zeros(0)
            stop["strict_fallback"] = {"order": list(order), "gains": [float(g) for g in gains]}
    seconds = time.perf_counter() - start
    stop["resolutions"] = stages
    stop["method"] = method
    # threads the search used: the portfolio's and the population's pool, the restarts method's race or its
    # population after an early stop; else its runs one after the other on one
    parallel = method != "restarts" or any("race_lost" in s or "generations" in s for s in stops)
    stop["threads"] = n_threads if parallel else 1
    return LearnResult(sc.name, params, rollout, ev, problem.constraint_names, problem.task_names, used, seconds,
                       seed, history, stop, gains=np.asarray(gains, dtype=float), order=order,
                       n_rbf=plan.profile.n_rbf)


class _Tuned(TypedDict):
    beta_factor: float
    p_thresh: float
    mirrored: bool


#: ``optimizer.constants = "tuned"``: the constraint update's strength β for the A-level constraints as a multiple
#: of Arnold & Hansen's 0.1/(n + 2) (the box's faces keep the paper's), the p_thresh rule of Suttorp, Hansen & Igel
#: (2009) (no search-path update while the success rate is above it), and mirrored sampling after a failure
#: (Brockhoff et al. 2010: the next offspring is the failed one's mirror through the parent). Chosen on ``softprio
#: bench learn``: the paper's β shrinks the distribution along an A-level constraint too slowly for these problems,
#: while a stronger update at the box (a saturated gain) made the searches with learned gains worse; the mirrors
#: reached the targets in fewer rollouts.
TUNED_CONSTANTS: _Tuned = {"beta_factor": 3.0, "p_thresh": 0.44, "mirrored": True}


def prepare(problem: Problem, space: Any = None) -> None:
    """Load (or, on the first run after installing, compile: about 20 s) the rollout kernel, the optimiser and the
    compiled score for ``problem`` searched in ``space`` (default its :class:`~softprio.scenarios.space.SearchSpace`):
    what :func:`learn` does before its clock starts, so that ``seconds`` is the learning alone (and what a benchmark
    does before timing it)."""
    from softprio.scenarios.space import SearchSpace

    plan = problem.plan
    plan.run(None if plan.n_params == 0 else np.zeros(plan.n_params))
    warm_up()
    warm_up_scoring(problem, SearchSpace.of(problem) if space is None else space)


def paper_beta(n: int) -> float:
    """Arnold & Hansen's constraint-update strength β = 0.1/(n + 2)."""
    return default_parameters(n)["beta"]


def strategy_options(problem: Problem, n: int) -> dict[str, float | bool]:
    """The :class:`~softprio.optim.CMAES11Options` of ``problem``'s ``optimizer.constants`` for dimension n (empty:
    the papers' defaults)."""
    if problem.scenario.optimizer.constants == "paper":
        return {}
    return {"beta": TUNED_CONSTANTS["beta_factor"] * paper_beta(n), "beta_box": paper_beta(n),
            "p_thresh": TUNED_CONSTANTS["p_thresh"], "mirrored": TUNED_CONSTANTS["mirrored"]}


#: A refinement stage's initial step size, as a fraction of ``optimizer.sigma0``: it starts from a good point.
REFINE_SIGMA = 1.0 / 3.0
#: The most basis functions a refinement goes to (the schema's limit on ``priorities.n_rbf``).
MAX_RBF = 50


def resolution_stages(n_rbf: int, refine: int) -> list[int]:
    """The profiles' numbers of basis functions, coarse to fine: ``n_rbf``, then doubled ``refine`` times (at most
    :data:`MAX_RBF`; a stage that would not add any is dropped)."""
    stages = [n_rbf]
    for _ in range(refine):
        nxt = min(MAX_RBF, 2 * stages[-1])
        if nxt == stages[-1]:
            break
        stages.append(nxt)
    return stages


def _stage_budgets(budget: int, n_stages: int) -> list[int]:
    """The rollout budget split evenly over the stages (the first takes the remainder); a budget smaller than the
    number of stages gives fewer stages (each gets at least one rollout)."""
    n_stages = max(1, min(n_stages, budget))
    share = budget // n_stages
    return [budget - share * (n_stages - 1), *([share] * (n_stages - 1))]


def _first_starts(space: Any, x0: Array, plan: RolloutPlan) -> list[Array]:
    """The coarse stage's starts: x0 (default: equal priorities) at the tasks' own gains, then every
    strict-hierarchy corner of the box (one task's parameters at +bound/2, the others' at -bound/2)."""
    if not plan.n_params:
        return [space.join(np.zeros(0))]
    n_tasks, n_rbf = plan.profile.n_tasks, plan.profile.n_rbf
    half = 0.5 * plan.profile.bound
    corners = [space.join(np.repeat(np.where(np.arange(n_tasks) == i, half, -half), n_rbf)) for i in range(n_tasks)]
    return [space.join(x0), *corners]


def _search(problem: Problem, space: Any, starts: list[Array], sigma0: Array, used: int, stage_end: int, budget: int,
            seed: int, restart: int, stage: int, polish: bool, threads: int, history: list[tuple[int, float]],
            stops: list[dict[str, Any]], best: list[float], progress: Callable[[int, int, float], None] | None,
            observe: Callable[[Evaluation], None] | None) -> tuple[OptimizeResult, int, int]:
    """Runs of the constrained (1+1)-CMA-ES on ``problem`` until ``stage_end`` rollouts are used, from ``starts[0]``
    first. When a run stops early (step size or stagnation), ``optimizer.restart`` decides what follows:
    ``"population"`` — the population search from the best point so far, at ``sigma0``, for the rest of the stage
    (on ``threads`` threads; :func:`_parallel_search`); ``"starts"`` — the next run from the next of ``starts``, then
    from seeded random points of the box (so too with ``"population"`` when there is a single parameter). Returns (the
    best run, rollouts used so far, restarts so far); ``history``, ``stops`` and ``best`` (the best cost seen, for
    ``progress``) are updated in place.

    On the thesis's search space the first runs of the NAO's tolerance scenarios stop early on most seeds, after
    470–1720 of their 3000 rollouts; the population from the best point then ended lower than new runs from the
    corners and random points (median final cost over seeds 12–42 on nao-tolerance-left 0.0013909 against 0.0013938)."""

    done = [used]  # rollouts so far, for ``progress``

    evaluate = Scorer.of(problem, space)

    def report(ev: Evaluation) -> None:
        if observe is not None:
            observe(ev)
        if ev.feasible:  # a run's parent is its best feasible rollout: the best cost seen is the best parent's
            best[0] = min(best[0], float(ev.cost))
        done[0] += 1
        if progress is not None:
            progress(done[0], budget, best[0])

    def reported(evs: list[Evaluation]) -> None:
        for ev in evs:
            report(ev)

    def fg(x: Array) -> tuple[float, Array]:
        ev = evaluate(x)
        report(ev)
        return ev.cost, ev.g

    lo, hi = space.bounds
    rng = np.random.default_rng([seed, len(starts), space.n])
    options = strategy_options(problem, space.n)
    racing = stage == 0 and problem.scenario.optimizer.constants != "paper" and RACE_RUNS > 1
    best_res: OptimizeResult | None = None
    k = 0
    while used < stage_end:
        start_x = starts[k] if k < len(starts) else rng.uniform(lo, hi)
        offset = used
        raced = _raced_run(evaluate, fg, start_x, sigma0, (lo, hi), stage_end - used, seed + restart, options,
                           threads, reported) if racing and k == 0 else None
        if raced is not None:
            res, run_stops = raced
            stops.extend(run_stops)
        else:
            # the whole run compiled from a feasible start; no callback otherwise, so that the offspring outside
            # the box are told in one compiled loop (fg reports progress)
            res = minimize_run(evaluate.compiled, fg, start_x, sigma0, (lo, hi), stage_end - used, seed + restart,
                               0.0, options, reported).result
            stops.append(dict(res.stop))
        used += int(res.evaluations)
        for e, f in res.history:
            if not history or f < history[-1][1]:
                history.append((offset + int(e), float(f)))
        if best_res is None or _better(res, best_res):
            best_res = res
        restart += 1
        k += 1
        if "max_evals" in res.stop or res.evaluations == 0:
            break
        if used < stage_end and problem.scenario.optimizer.restart == "population" and space.n >= 2:
            tail, used, restart = _parallel_search(problem, space, [best_res.x], sigma0, used, stage_end - used,
                                                   budget, seed, restart, stage, polish, threads, history, stops,
                                                   best, progress, observe, "population")
            if _better(tail, best_res):
                best_res = tail
            break
    assert best_res is not None
    return best_res, used, restart


#: ``optimizer.constants = "tuned"``: the restarts method's first run from a feasible start is a race
#: (:mod:`softprio.scenarios.race`) of this many runs, each with :data:`RACE_SHARE` of the stage's budget, in the
#: coordinates of :func:`~softprio.optim.constraints.box_transform` with margin :data:`BOX_MARGIN`; the best goes on.
#: On the thesis's search space kuka-constrained-ee reached ``softprio bench learn``'s target on 10 of its 11 seeds
#: (one run with the box's offspring rejected: 5; pycma 1) in a median of 973 rollouts (816; pycma 1473), and on 19
#: of seeds 12–33 (16).
RACE_RUNS = 3
RACE_SHARE = 0.1
BOX_MARGIN = 0.1
#: The fewest rollouts per run that make a race (with fewer, a single run).
MIN_RACE_EVALS = 10


def _raced_run(evaluate: Scorer, fg: Callable[[Array], tuple[float, Array]], x0: Array, sigma0: Array,
               bounds: tuple[Array, Array], budget: int, seed: int, options: Mapping[str, Any], threads: int,
               report: Callable[[list[Evaluation]], None]) -> tuple[OptimizeResult, list[dict[str, float]]] | None:
    """The race of :func:`~softprio.scenarios.race.race_search` from ``x0`` with ``budget`` rollouts (compiled where
    ``evaluate`` is), or None where it does not run: x0 outside the box, a budget too small for the race's runs. An
    infeasible x0 gets minimize's feasibility phase and one run from there, as without a race (its rollout made
    once)."""
    from softprio.scenarios.race import race_search

    lo, hi = bounds
    share = int(RACE_SHARE * budget)
    if ((x0 < lo) | (x0 > hi)).any() or share < MIN_RACE_EVALS:
        return None
    f0, g0 = fg(x0)
    if not (g0 <= 0.0).all():
        res = minimize_run(None, answered(fg, x0, (f0, g0)), x0, sigma0, bounds, budget, seed, 0.0, options,
                           report).result
        return res, [dict(res.stop)]
    return race_search(evaluate.compiled, evaluate, x0, f0, g0, sigma0, bounds, budget, seed, RACE_RUNS, share,
                       BOX_MARGIN, options, threads, report)


def _parallel_search(problem: Problem, space: Any, starts: list[Array], sigma0: Array, used: int, share: int,
                     budget: int, seed: int, restart: int, stage: int, polish: bool, threads: int,
                     history: list[tuple[int, float]], stops: list[dict[str, Any]], best: list[float],
                     progress: Callable[[int, int, float], None] | None,
                     observe: Callable[[Evaluation], None] | None, method: str) -> tuple[OptimizeResult, int, int]:
    """One stage's :func:`~softprio.scenarios.portfolio.portfolio_search` (screening the box in the first stage
    only) or :func:`~softprio.scenarios.population.population_search` from the stage's first start, with ``share``
    rollouts; its history, stops and progress in the whole run's terms."""
    from softprio.scenarios.population import population_search
    from softprio.scenarios.portfolio import portfolio_search

    offset = used

    def shown(done: int, cost: float) -> None:
        best[0] = min(best[0], cost)
        if progress is not None:
            progress(offset + done, budget, best[0])

    observed = None if observe is None else (lambda _i, _x, ev: observe(ev))
    if method == "population":
        out = population_search(problem, space, starts[0], sigma0, share, seed, threads, stage=stage, polish=polish,
                                observe=observed, progress=shown)
    else:
        out = portfolio_search(problem, space, starts, sigma0, share, seed, problem.scenario.optimizer.runs,
                               threads, stage=stage, screen=stage == 0, polish=polish,
                               options=strategy_options(problem, space.n), observe=observed, progress=shown)
    for e, f in out.result.history:
        if not history or f < history[-1][1]:
            history.append((offset + int(e), float(f)))
    stops.extend(out.stops)
    return out.result, used + out.evaluations, restart + len(out.stops)


#: ``optimizer.method = "auto"`` picks the population search for a balanced cost only when each stage's share of
#: the budget is at least this many rollouts per parameter (of the first stage): a population needs them to learn
#: its covariance, and with fewer (learned gains, a profile refined coarse to fine) the portfolio's short runs
#: learned better.
POPULATION_EVALS_PER_PARAM = 100


def search_method(problem: Problem, budget: int | None = None) -> str:
    """The scenario's ``optimizer.method``, ``"auto"`` resolved for ``budget`` rollouts (default the scenario's
    ``optimizer.max_evals``): the restarted (1+1)-CMA-ES for a problem with A-level constraints (its one long run, which
    learns the constraints' directions, beat every portfolio tried on ``softprio bench learn``, and the population on
    three of its five constrained scenarios); for a balanced cost the population search when each stage's share of the
    budget gives at least :data:`POPULATION_EVALS_PER_PARAM` rollouts per parameter of the first stage and there are at
    least two parameters (on the thesis's search space: its ridge stalls the portfolio's (1+1) runs), else the
    portfolio."""
    from softprio.scenarios.space import SearchSpace

    sc = problem.scenario
    method = sc.optimizer.method
    if method != "auto":
        return str(method)
    if problem.n_constraints:
        return "restarts"
    if sc.cost.aggregate != "balanced":
        return "portfolio"
    n = SearchSpace.of(problem).n
    n_stages = len(resolution_stages(sc.priorities.n_rbf, sc.learning.refine)) if problem.plan.n_params else 1
    per_param = (sc.optimizer.max_evals if budget is None else budget) / max(n_stages, 1) / max(n, 1)
    return "population" if n >= 2 and per_param >= POPULATION_EVALS_PER_PARAM else "portfolio"


def resolve_threads(threads: int) -> int:
    """Threads for ``threads`` (0: one per core this process may use)."""
    import os

    from softprio.checks import as_int
    from softprio.errors import ConfigError
    from softprio.scenarios.schema import MAX_THREADS

    threads = as_int(threads, "threads", ConfigError, low=0, high=MAX_THREADS)
    if threads:
        return int(threads)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - platforms without sched_getaffinity
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class StrictCandidate:
    """A strict hierarchy tried against the learned priorities."""

    order: tuple[str, ...]
    gains: Array
    rollout: RolloutResult
    evaluation: Evaluation


def strict_plans(problem: Problem) -> list[tuple[tuple[int, ...], RolloutPlan]]:
    """One rollout plan per task order (highest priority first): the strict hierarchies the scenario allows."""
    c = problem.scenario.controller
    plans = []
    for order in itertools.permutations(range(len(problem.tasks))):
        ctl = StrictHierarchy(order=order, form=c.form, damping=c.damping, max_joint_speed=c.speed_bound,
                              projected_damping=c.projected_damping)
        plans.append((order, RolloutPlan(problem.robot, problem.tasks, ctl, problem.q0, problem.scenario.dt,
                                         problem.scenario.n_steps, problem.plan.profile)))
    return plans


def _strict_rollouts(problem: Problem, gain_sets: list[Array | None]) -> Iterator[tuple[tuple[str, ...], Array | None,
                                                                                         RolloutResult, Evaluation]]:
    """(task order by name, gains, rollout, its evaluation) of every strict hierarchy at every gain vector of
    ``gain_sets`` (None: the tasks' own)."""
    for order, plan in strict_plans(problem):
        for gains in gain_sets:
            rollout = plan.run(gains=gains)
            ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
            yield tuple(problem.task_names[i] for i in order), gains, rollout, ev


def best_strict(problem: Problem, gain_sets: list[Array]) -> StrictCandidate | None:
    """The best strict hierarchy (feasible first, then lowest cost) over every task order and every gain vector
    of ``gain_sets`` (each (n_tasks,) [1/s])."""
    best: StrictCandidate | None = None
    for order, gains, rollout, ev in _strict_rollouts(problem, list(gain_sets)):
        if best is None or ev.rank() < best.evaluation.rank():
            best = StrictCandidate(order, np.array(gains, dtype=float), rollout, ev)
    return best


def _better(a: OptimizeResult, b: OptimizeResult) -> bool:
    """Whether result ``a`` beats ``b``: feasible beats infeasible; then the lower cost (feasible) or the lower total
    violation (infeasible)."""
    if a.feasible != b.feasible:
        return a.feasible
    return a.f < b.f if a.feasible else float(np.sum(a.violations)) < float(np.sum(b.violations))


@dataclass(frozen=True)
class Baseline:
    """The fixed-priority TTC baseline: the best strict hierarchy over all task orders, no learning."""

    order: tuple[str, ...]
    rollout: RolloutResult
    evaluation: Evaluation
    #: the joint trajectories (N+1, n) of every strict hierarchy tried (every task order), best or not
    all_q: tuple[Array, ...] = ()


def deployed_problem(problem: Problem, result: LearnResult) -> Problem:
    """``problem`` as ``result`` runs it (:meth:`Problem.deployed`): the learned gains, and the strict order of a
    fallback."""
    order = None if result.order is None else tuple(problem.task_names.index(n) for n in result.order)
    if result.n_rbf and result.n_rbf != problem.plan.profile.n_rbf and result.order is None:
        problem = problem.with_resolution(result.n_rbf)
    same = result.gains.shape == problem.plan.gains.shape and np.array_equal(result.gains, problem.plan.gains)
    return problem.deployed(None if same else result.gains, order)


def ttc_baseline(problem: Problem) -> Baseline:
    """Roll out the strict hierarchy for every task order at the tasks' own gains; keep the best (feasible first,
    then lowest cost)."""
    best: Baseline | None = None
    tried: list[Array] = []
    for order, _, rollout, ev in _strict_rollouts(problem, [None]):
        tried.append(rollout.q)
        if best is None or ev.rank() < best.evaluation.rank():
            best = Baseline(order, rollout, ev)
    assert best is not None
    return dataclasses.replace(best, all_q=tuple(tried))
