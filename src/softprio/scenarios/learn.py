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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.control import StrictHierarchy
from softprio.optim import OptimizeResult, Progress, minimize
from softprio.rollout import RolloutPlan, RolloutResult
from softprio.scenarios.problem import Evaluation, Problem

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
        stop: the optimiser's stop reasons.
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
) -> LearnResult:
    """Learn the priorities of ``problem``.

    Args:
        problem: from :func:`~softprio.scenarios.problem.build_problem`.
        seed: optimiser seed (default: the scenario's).
        max_evals: rollout budget (default: the scenario's ``optimizer.max_evals``).
        progress: called as ``progress(evaluations, budget, best_cost)`` during the search.

    ``seconds`` of the result is the learning's wall time, the one-off loading or compiling of the kernel excluded.
    """
    sc = problem.scenario
    seed = sc.seed if seed is None else int(seed)
    if max_evals is not None:
        from softprio.checks import as_int
        from softprio.errors import ConfigError
        from softprio.scenarios.schema import MAX_EVALS

        max_evals = as_int(max_evals, "max_evals", ConfigError, low=1, high=MAX_EVALS)
    budget = sc.optimizer.max_evals if max_evals is None else max_evals
    plan = problem.plan
    # Load (or, on the first run after installing, compile) the rollout kernel before the clock starts, so that
    # ``seconds`` is the learning alone.
    plan.run(None if plan.n_params == 0 else np.zeros(plan.n_params))
    start = time.perf_counter()
    if plan.n_params == 0:
        params = np.zeros(0)
        rollout = plan.run()
        ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
        return LearnResult(sc.name, params, rollout, ev, problem.constraint_names, problem.task_names, 0,
                           time.perf_counter() - start, seed, [], {"strict_hierarchy": True})

    def fg(x: Array) -> tuple[float, Array]:
        ev = problem.evaluate(x)
        return ev.cost, ev.g

    x0 = np.zeros(plan.n_params) if sc.optimizer.x0 is None else np.asarray(sc.optimizer.x0, dtype=float)
    if x0.shape != (plan.n_params,):
        from softprio.errors import ConfigError

        raise ConfigError(f"optimizer.x0 must have {plan.n_params} values (n_tasks × n_rbf), got {x0.shape[0]}")
    lo, hi = plan.profile.bounds
    outside = np.flatnonzero((x0 < lo) | (x0 > hi))
    if outside.size:
        from softprio.errors import ConfigError

        raise ConfigError(f"optimizer.x0 must lie in the parameter box [-{plan.profile.bound:g}, "
                          f"{plan.profile.bound:g}] (priorities.bound); entries {outside.tolist()} are outside")
    best = [np.inf]
    # Restarts: the first run starts from x0 (default: equal priorities); when a run stops early (step size or
    # stagnation) with budget left, the next one starts from the next strict-hierarchy corner of the box
    # (one task's parameters at +bound/2, the others' at -bound/2), then from seeded random points.
    rng = np.random.default_rng(seed)
    n_tasks, n_rbf = plan.profile.n_tasks, plan.profile.n_rbf
    half = 0.5 * plan.profile.bound
    corners = [np.repeat(np.where(np.arange(n_tasks) == i, half, -half), n_rbf) for i in range(n_tasks)]
    used = 0
    history: list[tuple[int, float]] = []
    best_res: OptimizeResult | None = None
    stops: list[dict[str, Any]] = []
    restart = 0
    while used < budget:
        if restart == 0:
            start_x = x0
        elif restart - 1 < len(corners):
            start_x = corners[restart - 1]
        else:
            start_x = rng.uniform(lo, hi)
        offset = used

        def callback(p: Progress, offset: int = offset) -> None:
            if p.phase == "optimization":
                best[0] = min(best[0], p.value)
            if progress is not None:
                progress(offset + p.evaluations, budget, best[0])

        res: OptimizeResult = minimize(
            None, start_x, sc.optimizer.sigma0, bounds=(lo, hi), max_evals=budget - used, seed=seed + restart,
            callback=callback, fg=fg,
        )  # fmt: skip
        used += int(res.evaluations)
        stops.append(dict(res.stop))
        for e, f in res.history:
            if not history or f < history[-1][1]:
                history.append((offset + int(e), float(f)))
        if best_res is None or _better(res.feasible, res.f, float(np.sum(res.violations)), best_res.feasible,
                                       best_res.f, float(np.sum(best_res.violations))):
            best_res = res
        restart += 1
        if "max_evals" in res.stop or res.evaluations == 0:
            break
    assert best_res is not None
    params = np.asarray(best_res.x, dtype=float)
    rollout = plan.run(params)
    ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
    seconds = time.perf_counter() - start
    stop = {"restarts": restart, "runs": stops}
    return LearnResult(sc.name, params, rollout, ev, problem.constraint_names, problem.task_names, used, seconds,
                       seed, history, stop)


def _better(feasible: bool, cost: float, violation: float, other_feasible: bool, other_cost: float,
            other_violation: float) -> bool:
    """Feasible beats infeasible; then the lower cost (feasible) or the lower total violation (infeasible)."""
    if feasible != other_feasible:
        return feasible
    return cost < other_cost if feasible else violation < other_violation


def _violation(ev: Evaluation) -> float:
    return float(np.sum(np.maximum(ev.g, 0.0)))


@dataclass(frozen=True)
class Baseline:
    """The fixed-priority TTC baseline: the best strict hierarchy over all task orders, no learning."""

    order: tuple[str, ...]
    rollout: RolloutResult
    evaluation: Evaluation
    #: the joint trajectories (N+1, n) of every strict hierarchy tried (every task order), best or not
    all_q: tuple[Array, ...] = ()


def ttc_baseline(problem: Problem) -> Baseline:
    """Roll out the strict hierarchy for every task order; keep the best (feasible first, then lowest cost)."""
    sc = problem.scenario
    c = sc.controller
    best: Baseline | None = None
    tried: list[Array] = []
    for order in itertools.permutations(range(len(problem.tasks))):
        ctl = StrictHierarchy(order=order, form=c.form, damping=c.damping, max_joint_speed=c.speed_bound)
        plan = RolloutPlan(problem.robot, problem.tasks, ctl, problem.q0, sc.dt, sc.n_steps, problem.plan.profile)
        rollout = plan.run()
        ev = problem.evaluate_outputs(rollout.q, rollout.points, rollout.errors, rollout.angle_errors)
        tried.append(rollout.q)
        cand = Baseline(tuple(problem.task_names[i] for i in order), rollout, ev)
        if best is None or _better(ev.feasible, ev.cost, _violation(ev), best.evaluation.feasible,
                                   best.evaluation.cost, _violation(best.evaluation)):
            best = cand
    assert best is not None
    return dataclasses.replace(best, all_q=tuple(tried))
