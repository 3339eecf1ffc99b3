"""The portfolio search: one run first, then many short (1+1)-CMA-ES runs halved by merit, on every core.

The learning problems have several basins, and their balanced costs (the largest of the task errors) a ridge where
a single-sample strategy's step size collapses: one long run of the thesis's (1+1)-CMA-ES finds one basin and then
spends most of its budget on ever smaller improvements along the ridge. The portfolio spends the same budget as

1. a **leader**: :data:`LEADER_SHARE` of the budget on one run from the first start (equal priorities), at
   :data:`LEADER_SIGMA` times the initial step sizes, which is what an easy problem needs; beside it, on the other
   threads,
2. a **screen**: :data:`SCREEN_SHARE` of the budget on seeded uniform points of the box, ranked (feasible first,
   then cost; infeasible by total violation);
3. **rounds of successive halving**: ``runs`` members, the leader first, then the other starts (every strict
   hierarchy's corner) and the best screened points; each round splits its share of the rest of the budget evenly
   over the members, every member runs the constrained (1+1)-CMA-ES (:func:`softprio.optim.minimize`) from where
   it got to, at the step size it ended with, and the better half (by the best rollout each found) goes on to the
   next round, until :data:`LAST_ROUND` remain; the last round takes what is left of the budget. The first round's
   other members need neither the leader nor each other: they start as soon as the screen is done, beside the
   leader, and the leader's own first-round run follows its run on the same thread (the rounds are planned as if
   the leader spends its whole share; what it leaves goes to the later rounds).

Members minimise, for a ``balanced`` cost max_i c_i, the smooth upper bound (Σ_i c_i^p)^(1/p) with p =
:data:`SMOOTH_POWER` (at most 2^(1/p) max_i c_i for two tasks, 9 % above the max for p = 8, and smooth where the
max has a ridge), except in the last round of the last stage, which polishes on the true cost (the bound's minimum
is not the max's); every rollout is also scored by the true cost, which alone ranks members and picks the result.

The runs are independent, each with its own seed drawn from (seed, stage, round, member): they are evaluated on a
pool of threads — a member's whole run compiled from a feasible start where the compiled score covers the problem
(:func:`~softprio.scenarios.member.minimize_run`, which then holds no lock), else ``minimize`` — and their
rollouts are reported in a fixed order (the leader's run, the screen, the members' starts, then member by member,
round by round), so a seeded search returns the same result, bit for bit, whatever the number of threads. On the
thesis's search space this beat the restarted single run on every scenario without A-level constraints (``softprio
bench learn``); with constraints one long run, which learns the constraints' directions, did better, and
``optimizer.method = "auto"`` uses it there.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.optim import OptimizeResult
from softprio.scenarios.member import minimize_run
from softprio.scenarios.problem import Evaluation, Problem
from softprio.scenarios.scoring import Scorer

Array = NDArray[np.float64]

#: Share of a stage's budget spent on the screen of uniform points (the first stage only).
SCREEN_SHARE = 1.0 / 15.0
#: Share of a stage's budget the first start's run gets before the portfolio (the first stage only): an easy
#: problem is solved there, as by one run.
LEADER_SHARE = 0.2
#: The leader's initial step sizes as a multiple of σ0 (its first-round run goes on from the step size it ended
#: with; the other members start at σ0). On ``softprio bench learn`` twice σ0 took the portfolio to the targets of
#: kuka-ttc-elbow, kuka-ttc-ee, nao-ttc-left and nao-ttc-right in a median of 55, 135, 15 and 68 rollouts (53, 159,
#: 11 and 109 at σ0; pycma 116, 377, 24 and 94.5), and on the default search space it changed the median learned
#: costs of the eight portfolio scenarios (seeds 1–7) by −0.9 % to +0.2 %.
LEADER_SIGMA = 2.0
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
    own: dict[bytes, Evaluation] = field(default_factory=dict)  # its rollouts of earlier runs, by point

    def key(self) -> tuple[bool, float, float]:
        """The member's rank: its best rollout's (:meth:`Evaluation.rank`)."""
        return (True, math.inf, math.inf) if self.best is None else self.best.rank()


@dataclass
class BestSeen:
    """The best rollout of a search so far (feasible first, then the lower cost, :meth:`Evaluation.rank`), its
    point, and the (rollout index, cost) history of the best feasible cost."""

    x: Array | None = None
    evaluation: Evaluation | None = None
    history: list[tuple[int, float]] = field(default_factory=list)

    def add(self, index: int, x: Array, ev: Evaluation) -> None:
        """Take rollout number ``index`` (1-based) at ``x`` into account."""
        if _ranks_before(ev, self.evaluation):
            self.x, self.evaluation = x.copy(), ev
            if ev.feasible and (not self.history or ev.cost < self.history[-1][1]):
                self.history.append((index, float(ev.cost)))

    def result(self, evaluations: int, stop: dict[str, float], sigma: float) -> OptimizeResult:
        """An :class:`OptimizeResult` of the true cost at the best rollout, after ``evaluations`` rollouts."""
        best, x = self.evaluation, self.x
        assert best is not None and x is not None
        return OptimizeResult(
            x=x, f=float(best.cost) if best.feasible else math.inf, feasible=best.feasible,
            evaluations=evaluations, constraint_evaluations=evaluations, feasibility_evaluations=0,
            violations=np.maximum(best.g, 0.0), stop=stop, history=tuple(self.history), sigma=sigma,
            iterations=evaluations,
        )


@dataclass(frozen=True)
class _Run:
    """One member run's result and its rollouts, in order."""

    result: OptimizeResult
    rollouts: list[tuple[Array, Evaluation]]


def _ranks_before(a: Evaluation, b: Evaluation | None) -> bool:
    """Whether rollout ``a`` is better than ``b`` (None: nothing yet)."""
    return b is None or a.rank() < b.rank()


def search_cost(problem: Problem, ev: Evaluation, power: int = SMOOTH_POWER) -> float:
    """What a member minimises: the true cost, or for a ``balanced`` cost max_i c_i (c_i the weighted metrics) the
    smooth upper bound max_i c_i · (Σ_i (c_i / max_i c_i)^p)^(1/p)."""
    if problem.scenario.cost.aggregate != "balanced" or not math.isfinite(ev.cost) or ev.cost <= 0.0:
        return float(ev.cost)
    c = (problem.cost_weights * ev.metrics[problem.cost_index]).tolist()
    # the C library's pow and numpy's order of the sum (one after the other below eight terms, pairwise from eight),
    # as the compiled score (softprio.scenarios.scoring) computes it: not Python's sum, compensated from 3.12 on
    terms = [math.pow(ci / ev.cost, power) for ci in c]
    if len(terms) < 8:
        total = 0.0
        for t in terms:
            total += t
    else:
        total = float(np.sum(np.asarray(terms)))
    return float(ev.cost * math.pow(total, 1.0 / power))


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
    polish: bool = True,
    options: Mapping[str, Any] | None = None,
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
        options: the members' :class:`~softprio.optim.CMAES11Options` (default the papers' constants).
        polish: the last round minimises the true cost (a coarse stage that a finer one refines keeps the smooth
            bound to its end).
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

    evaluate = Scorer.of(problem, space)
    # a member's whole run compiled from a feasible start, for what the compiled score covers (else minimize)
    fast = evaluate.compiled

    seen = BestSeen()

    def consider(x: Array, ev: Evaluation) -> None:
        report(x, ev)
        seen.add(count[0], x, ev)

    lock = threading.Lock()  # the progress counter, updated from the member threads
    done: list[Any] = [0, math.inf]

    def run(member: _Member, evals: int, member_seed: int, smooth: bool = True,
            lookup: dict[bytes, Evaluation] | None = None) -> _Run:
        """One member's (1+1)-CMA-ES run of ``evals`` rollouts, on from where it got to, minimising
        :func:`search_cost` (``smooth``) or the true cost. Its rollouts are kept (in order) for the fixed-order
        report; a point rolled out before (in ``lookup``, default every reported rollout, or in the member's own
        earlier runs) is looked up instead. The member then goes on from the run's last parent (its least-violating
        point while infeasible) at the run's final step size, with a fresh (isotropic) covariance: on these
        problems that re-explored better than carrying the run's covariance over."""
        table = known if lookup is None else lookup
        earlier = member.own
        rollouts: list[tuple[Array, Evaluation]] = []

        def fg(x: Array) -> tuple[float, Array]:
            key = x.tobytes()
            seen = table.get(key) or earlier.get(key)  # a run starts by evaluating its start: rolled out already
            if seen is not None:
                if _ranks_before(seen, member.best):
                    member.best_x, member.best = x.copy(), seen
                return (search_cost(problem, seen) if smooth else float(seen.cost)), seen.g
            ev = evaluate(x)
            rollouts.append((x.copy(), ev))
            if progress is not None:
                with lock:
                    done[0] += 1
                    if ev.feasible:
                        done[1] = min(done[1], float(ev.cost))
                    progress(done[0], done[1])
            if _ranks_before(ev, member.best):
                member.best_x, member.best = x.copy(), ev
            return (search_cost(problem, ev) if smooth else float(ev.cost)), ev.g

        key0 = member.x.tobytes()
        start_known = key0 in table or key0 in earlier  # the start's look-up does not count against the rollouts
        out = minimize_run(fast, fg, member.x, member.sigma, (lo, hi), evals + start_known, member_seed,
                           SMOOTH_POWER if smooth else 0.0, options, shown)
        for x, ev in out.rollouts:  # a compiled run's (a Python one's went through fg)
            rollouts.append((x, ev))
            if _ranks_before(ev, member.best):
                member.best_x, member.best = x, ev
        res = out.result
        member.own = {**earlier, **{x.tobytes(): ev for x, ev in rollouts}}
        member.x = res.x.copy()
        member.sigma = sigma0 * max(res.sigma / float(np.max(sigma0)), MIN_SIGMA_FRACTION)
        return _Run(res, rollouts)

    stops: list[dict[str, Any]] = []
    # every reported rollout by the bytes of its point; written only while no member runs read it
    known: dict[bytes, Evaluation] = {}

    def shown(evs: list[Evaluation]) -> None:
        """Rollouts made outside a Python member run (the screen, the starts, a compiled run's chunks), for the
        progress display."""
        if progress is None:
            return
        with lock:
            for ev in evs:
                done[0] += 1
                if ev.feasible:
                    done[1] = min(done[1], float(ev.cost))
            progress(done[0], done[1])

    def reported(points: list[Array], evs: list[Evaluation]) -> None:
        for point, ev in zip(points, evs, strict=True):
            consider(point, ev)
            known[point.tobytes()] = ev

    def absorb(outcome: _Run, r: int) -> None:
        """Report a member run of round r: its rollouts in order, then its stop."""
        reported([x for x, _ in outcome.rollouts], [ev for _, ev in outcome.rollouts])
        stops.append({"round": r, **dict(outcome.result.stop)})

    def member_seed(r: int, i: int) -> int:
        return int(np.random.SeedSequence([seed, stage, r + 1, i]).generate_state(1)[0])

    pool = ThreadPoolExecutor(max_workers=max(1, int(threads)), thread_name_prefix="softprio-learn")
    try:
        points = list(starts)
        leader = _Member(points[0].copy(), LEADER_SIGMA * sigma0)
        n_lead = int(budget * LEADER_SHARE) if screen else 0
        n_screen = int(budget * SCREEN_SHARE) if screen else 0
        lead: Future[_Run] | None = None
        if n_lead >= 1:
            # the first start's run goes first; the screen and the first round's other members beside it
            lead = pool.submit(run, leader, n_lead, member_seed(-1, 0), True, {})
        candidates: list[Array] = []
        screened: list[Evaluation] = []
        if n_screen >= 1:
            rng = np.random.default_rng([seed, stage, 0x5C2EE2])
            candidates = [rng.uniform(lo, hi) for _ in range(n_screen)]
            screened = list(pool.map(evaluate, candidates))
            shown(screened)
        order = sorted(range(len(candidates)), key=lambda i: (*screened[i].rank(), i))
        points = [leader.x, *points[1:], *(candidates[i] for i in order)]
        # planned as if the leader spends its share (what it leaves goes to the rounds after the first)
        planned = (n_lead if lead is not None else 0) + len(candidates)
        sizes = plan_rounds(runs, budget - planned)
        while len(points) < sizes[0]:  # fewer points than members: the starts again (a refinement's members all
            points.append(points[len(points) % len(starts)])  # start from the coarse result, with seeds of their own)
        # the other members' starts not rolled out yet, once each (else every run of a refinement would roll out
        # the same start); the leader's start is where its run ended
        first = 1 if lead is not None else 0
        screened_keys = {c.tobytes() for c in candidates}
        fresh = {p.tobytes(): p for p in points[first : sizes[0]] if p.tobytes() not in screened_keys}
        fresh_points: list[Array] = []
        fresh_evs: list[Evaluation] = []
        if fresh and budget - planned > len(fresh):
            fresh_points = list(fresh.values())
            fresh_evs = list(pool.map(evaluate, fresh_points))
            shown(fresh_evs)
        # what the first round's members may look up (not the leader's rollouts: its run is still going)
        lookup = {p.tobytes(): ev for p, ev in zip([*candidates, *fresh_points], [*screened, *fresh_evs],
                                                   strict=True)}

        def report_start() -> None:
            """The fixed order's beginning: the leader's run, the screen, the fresh starts."""
            if lead is not None:
                absorb(lead.result(), -1)
            reported(candidates, screened)
            reported(fresh_points, fresh_evs)
        left = budget - planned - len(fresh_points)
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
            smooth = not (last and polish)
            seeds = [member_seed(r, i) for i in range(size)]
            if r == 0 and lead is not None:
                def lead_on(evals0: int = evals[0], seed0: int = seeds[0], smooth0: bool = smooth,
                            first: Future[_Run] = lead) -> _Run:
                    first.result()  # the leader's own run first (submitted before: no wait on one thread)
                    return run(leader, evals0, seed0, smooth0, lookup)

                # the other members first, so that the threads beside the leader's run take them; the leader's
                # first-round run last (a thread that reaches it before the leader's run ends waits for it)
                others = [pool.submit(run, m, e, sd, smooth, lookup)
                          for m, e, sd in zip(members[1:], evals[1:], seeds[1:], strict=True)]
                futures = [pool.submit(lead_on), *others]
                outcomes = [f.result() for f in futures]
            else:
                outcomes = list(pool.map(run, members, evals, seeds, [smooth] * size,
                                         [lookup if r == 0 else None] * size))
            if r == 0:
                report_start()
            for outcome in outcomes:  # member by member
                absorb(outcome, r)
            spent = any(outcome.rollouts for outcome in outcomes)
            left = budget - count[0]
            members.sort(key=_Member.key)  # stable: ties keep the member order
            r += 1
            if last and not spent:
                break
        if r == 0:  # no round ran: report what there is, in the same order
            report_start()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    result = seen.result(count[0], {"portfolio": float(len(stops))}, float(np.max(sigma0)))
    return PortfolioResult(result, count[0], stops)
