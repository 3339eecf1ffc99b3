"""The portfolio search: one run first, then many short (1+1)-CMA-ES runs halved by merit, on every core.

The learning problems have several basins, and their balanced costs (the largest of the task errors) a ridge where
a single-sample strategy's step size collapses: one long run of the thesis's (1+1)-CMA-ES finds one basin and then
spends most of its budget on ever smaller improvements along the ridge. The portfolio spends the same budget as

1. a **leader**: :data:`LEADER_SHARE` of the budget on one run from the first start (equal priorities), which is
   what an easy problem needs; beside it, on the other threads,
2. a **screen**: :data:`SCREEN_SHARE` of the budget on seeded uniform points of the box, ranked (feasible first,
   then cost; infeasible by total violation);
3. **rounds of successive halving**: ``runs`` members, the leader first, then the other starts (every strict
   hierarchy's corner) and the best screened points; each round splits its share of the rest of the budget evenly
   over the members, every member runs the constrained (1+1)-CMA-ES (:func:`softprio.optim.minimize`) from where
   it got to, at the step size it ended with, and the better half (by the best rollout each found) goes on to the
   next round, until :data:`LAST_ROUND` remain; the last round takes what is left of the budget.

Members minimise, for a ``balanced`` cost max_i c_i, the smooth upper bound (Σ_i c_i^p)^(1/p) with p =
:data:`SMOOTH_POWER` (at most 2^(1/p) max_i c_i for two tasks, 9 % above the max for p = 8, and smooth where the
max has a ridge), except in the last round, which polishes on the true cost (the bound's minimum is not the max's);
every rollout is also scored by the true cost, which alone ranks members and picks the result.

The runs are independent, each with its own seed drawn from (seed, stage, round, member): they are evaluated on a
pool of threads (the compiled rollout releases the GIL), and their rollouts are reported in a fixed order (the
leader's, the screen's, then member by member, round by round), so a seeded search returns the same result, bit
for bit, whatever the number of threads. On the thesis's search space this beat the restarted single run on every
scenario without A-level constraints (``softprio bench learn``); with constraints one long run, which learns the
constraints' directions, did better, and ``optimizer.method = "auto"`` uses it there.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.optim import OptimizeResult, minimize
from softprio.scenarios.problem import Evaluation, Problem

Array = NDArray[np.float64]

#: Share of a stage's budget spent on the screen of uniform points (the first stage only).
SCREEN_SHARE = 1.0 / 15.0
#: Share of a stage's budget the first start's run gets before the portfolio (the first stage only): an easy
#: problem is solved there, as by one run.
LEADER_SHARE = 0.2
#: The power p of the smooth upper bound a member minimises in place of a balanced cost.
SMOOTH_POWER = 8
#: Members left after the last halving.
LAST_ROUND = 2
#: Rollouts a first-round member gets at least (a small budget has fewer members, :func:`plan_rounds`).
MIN_MEMBER_EVALS = 10
#: A continuing member's step size is kept at least this fraction of the initial one (a run that converged to a
#: point still searches around it).
MIN_SIGMA_FRACTION = 1e-3


@dataclass
class _Member:
    """One run of the portfolio: where it goes on from and the best rollout it has seen."""

    x: Array
    sigma: Array
    best_x: Array | None = None
    best: Evaluation | None = None
    evaluations: list[tuple[Array, Evaluation]] = field(default_factory=list)

    def key(self) -> tuple[bool, float, float]:
        """The member's rank: its best rollout's (:meth:`Evaluation.rank`)."""
        return (True, math.inf, math.inf) if self.best is None else self.best.rank()


def _ranks_before(a: Evaluation, b: Evaluation | None) -> bool:
    """Whether rollout ``a`` is better than ``b`` (None: nothing yet)."""
    return b is None or a.rank() < b.rank()


def search_cost(problem: Problem, ev: Evaluation, power: int = SMOOTH_POWER) -> float:
    """What a member minimises: the true cost, or for a ``balanced`` cost max_i c_i (c_i the weighted metrics) the
    smooth upper bound max_i c_i · (Σ_i (c_i / max_i c_i)^p)^(1/p)."""
    if problem.scenario.cost.aggregate != "balanced" or not math.isfinite(ev.cost) or ev.cost <= 0.0:
        return float(ev.cost)
    c = problem.cost_weights * ev.metrics[problem.cost_index]
    return float(ev.cost * np.sum((c / ev.cost) ** power) ** (1.0 / power))


def plan_rounds(runs: int, budget: int) -> list[int]:
    """Members per round for ``budget`` rollouts: :func:`round_sizes` of the most members (at most ``runs``) whose
    first round gives each at least :data:`MIN_MEMBER_EVALS` rollouts (each round takes an equal share); one member
    when even two would get fewer."""
    for r in range(max(1, int(runs)), 1, -1):
        sizes = round_sizes(r)
        if budget // len(sizes) // sizes[0] >= MIN_MEMBER_EVALS:
            return sizes
    return [1]


def round_sizes(runs: int) -> list[int]:
    """Members per round: ``runs``, then halved (rounded up) down to :data:`LAST_ROUND` (one round of ``runs``
    when that is fewer)."""
    sizes = [max(int(runs), 1)]
    while sizes[-1] > LAST_ROUND:
        sizes.append(max(LAST_ROUND, (sizes[-1] + 1) // 2))
    return sizes


@dataclass(frozen=True)
class PortfolioResult:
    """The best rollout the portfolio saw (``result``, an :class:`OptimizeResult` of the true cost), the rollouts
    it spent and one stop record per member run."""

    result: OptimizeResult
    evaluations: int
    stops: list[dict[str, Any]]


def portfolio_search(
    problem: Problem,
    space: Any,
    starts: list[Array],
    sigma0: Array,
    budget: int,
    seed: int,
    runs: int,
    threads: int,
    *,
    stage: int = 0,
    screen: bool = True,
    observe: Callable[[int, Array, Evaluation], None] | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> PortfolioResult:
    """Search ``space`` (a :class:`~softprio.scenarios.space.SearchSpace` of ``problem``) with at most ``budget``
    rollouts, as the module docstring describes.

    Args:
        starts: the first members' starting points, (n,) each, in order of preference.
        sigma0: initial step sizes, (n,).
        seed: the search's seed; ``stage`` (the coarse-to-fine stage) enters every member's seed.
        runs: members in the first round (≥ 2).
        threads: threads evaluating members at once (≥ 1); the result does not depend on it.
        screen: spend :data:`SCREEN_SHARE` of the budget on uniform points first (off when refining a result:
            then the members beyond the starts start from the starts again, with seeds of their own).
        observe: called as ``observe(index, x, evaluation)`` for every rollout, in the fixed order, with index the
            rollout's 1-based position in that order.
        progress: called as ``progress(rollouts, best_cost)`` as the rollouts happen (from the member threads, in
            no fixed order; for display).
    """
    lo, hi = space.bounds
    count = [0]

    def report(x: Array, ev: Evaluation) -> None:
        count[0] += 1
        if observe is not None:
            observe(count[0], x, ev)

    def evaluate(x: Array) -> Evaluation:
        params, gains = space.split(x)
        return problem.evaluate(params, gains)

    best_x: Array | None = None
    best: Evaluation | None = None
    history: list[tuple[int, float]] = []

    def consider(x: Array, ev: Evaluation) -> None:
        nonlocal best_x, best
        report(x, ev)
        if _ranks_before(ev, best):
            best_x, best = x.copy(), ev
            if ev.feasible and (not history or ev.cost < history[-1][1]):
                history.append((count[0], float(ev.cost)))

    lock = threading.Lock()  # the progress counter, updated from the member threads
    done: list[Any] = [0, math.inf]

    def run(member: _Member, evals: int, member_seed: int, smooth: bool = True) -> OptimizeResult:
        """One member's (1+1)-CMA-ES run of ``evals`` rollouts, on from where it got to, minimising
        :func:`search_cost` (``smooth``) or the true cost; its rollouts are kept (in order) for the fixed-order
        report."""
        def fg(x: Array) -> tuple[float, Array]:
            seen = known.get(x.tobytes())  # a run starts by evaluating its start: rolled out already
            if seen is not None:
                if _ranks_before(seen, member.best):
                    member.best_x, member.best = x.copy(), seen
                return (search_cost(problem, seen) if smooth else float(seen.cost)), seen.g
            ev = evaluate(x)
            member.evaluations.append((x.copy(), ev))
            if progress is not None:
                with lock:
                    done[0] += 1
                    if ev.feasible:
                        done[1] = min(done[1], float(ev.cost))
                    progress(done[0], done[1])
            if _ranks_before(ev, member.best):
                member.best_x, member.best = x.copy(), ev
            return (search_cost(problem, ev) if smooth else float(ev.cost)), ev.g

        start_known = member.x.tobytes() in known  # the start's look-up does not count against the run's rollouts
        return minimize(None, member.x, member.sigma, bounds=(lo, hi), max_evals=evals + start_known,
                        seed=member_seed, fg=fg)

    stops: list[dict[str, Any]] = []
    # every rollout so far by the bytes of its point; written between rounds only (the member threads read it)
    known: dict[bytes, Evaluation] = {}

    def shown(evs: list[Evaluation]) -> None:
        """Rollouts made in the main thread, for the progress display."""
        if progress is None:
            return
        with lock:
            for ev in evs:
                done[0] += 1
                if ev.feasible:
                    done[1] = min(done[1], float(ev.cost))
            progress(done[0], done[1])

    def evaluated(points: list[Array]) -> None:
        """Roll out ``points`` on the pool and report them, in order."""
        evs = list(pool.map(evaluate, points))
        shown(evs)
        for point, ev in zip(points, evs, strict=True):
            consider(point, ev)
            known[point.tobytes()] = ev

    def absorb(member: _Member, res: OptimizeResult, r: int) -> None:
        """Report a member's rollouts of round r in order; the member goes on from the run's last parent (its
        least-violating point while infeasible) at the run's final step size, with a fresh (isotropic) covariance:
        on these problems that re-explored better than carrying the run's covariance over."""
        for point, ev in member.evaluations:
            consider(point, ev)
            known[point.tobytes()] = ev
        member.evaluations.clear()
        stops.append({"round": r, **dict(res.stop)})
        member.x = res.x.copy()
        member.sigma = sigma0 * max(res.sigma / float(np.max(sigma0)), MIN_SIGMA_FRACTION)

    def member_seed(r: int, i: int) -> int:
        return int(np.random.SeedSequence([seed, stage, r + 1, i]).generate_state(1)[0])

    pool = ThreadPoolExecutor(max_workers=max(1, int(threads)), thread_name_prefix="softprio-learn")
    try:
        points = list(starts)
        leader = _Member(points[0].copy(), sigma0.copy())
        n_lead = int(budget * LEADER_SHARE) if screen else 0
        n_screen = int(budget * SCREEN_SHARE) if screen else 0
        if n_lead >= 1:  # the first start's run goes first, the screen beside it on the other threads
            lead = pool.submit(run, leader, n_lead, member_seed(-1, 0))
        candidates: list[Array] = []
        screened: list[Evaluation] = []
        if n_screen >= 1:
            rng = np.random.default_rng([seed, stage, 0x5C2EE2])
            candidates = [rng.uniform(lo, hi) for _ in range(n_screen)]
            screened = list(pool.map(evaluate, candidates))
            shown(screened)
        if n_lead >= 1:
            absorb(leader, lead.result(), -1)
        for point, ev in zip(candidates, screened, strict=True):
            consider(point, ev)
            known[point.tobytes()] = ev
        order = sorted(range(len(candidates)), key=lambda i: (*screened[i].rank(), i))
        points = [leader.x, *points[1:], *(candidates[i] for i in order)]
        sizes = plan_rounds(runs, budget - count[0])
        while len(points) < sizes[0]:  # fewer points than members: the starts again (a refinement's members all
            points.append(points[len(points) % len(starts)])  # start from the coarse result, with seeds of their own)
        # the members' starts not rolled out yet, once each (else every run of a refinement would roll out the
        # same start)
        fresh = {p.tobytes(): p for p in points[: sizes[0]] if p.tobytes() not in known}
        if fresh and budget - count[0] > len(fresh):
            evaluated(list(fresh.values()))
        left = budget - count[0]
        members = [leader, *(_Member(p.copy(), sigma0.copy()) for p in points[1 : sizes[0]])]
        r = 0
        while left > 0:
            # the planned rounds, then (when runs stopped early and left rollouts over) the best member goes on
            size = sizes[r] if r < len(sizes) else 1
            members = members[:size]
            last = r >= len(sizes) - 1
            share = left if last else left // (len(sizes) - r)
            evals = [share // size + (i < share % size if last else 0) for i in range(size)]
            if evals[0] < 1:
                break
            # the last round polishes on the true cost (a balanced cost's smooth bound has its minimum elsewhere)
            results = list(pool.map(run, members, evals, [member_seed(r, i) for i in range(size)],
                                    [not last] * size))
            for member, res in zip(members, results, strict=True):  # the fixed order: member by member
                absorb(member, res, r)
            spent = budget - count[0] < left
            left = budget - count[0]
            members.sort(key=_Member.key)  # stable: ties keep the member order
            r += 1
            if last and not spent:
                break
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    assert best is not None and best_x is not None
    result = OptimizeResult(
        x=best_x, f=float(best.cost) if best.feasible else math.inf, feasible=best.feasible,
        evaluations=count[0], constraint_evaluations=count[0], feasibility_evaluations=0,
        violations=np.maximum(best.g, 0.0), stop={"portfolio": float(len(stops))}, history=tuple(history),
        sigma=float(np.max(sigma0)), iterations=count[0],
    )
    return PortfolioResult(result, count[0], stops)
