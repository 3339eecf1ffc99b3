"""The population search: a (μ/μ_w, λ)-CMA-ES on the smooth bound of a balanced cost, λ rollouts at a time.

A balanced cost max_i c_i has a ridge where the errors are equal, and a single-sample strategy's step size
collapses on it. A population strategy samples λ candidates around its mean, recombines the best μ and adapts a
full covariance from them: on the balanced scenarios it went further than the (1+1)-CMA-ES runs of the portfolio.
It minimises

- the smooth upper bound (Σ_i c_i^p)^(1/p) of the max (:func:`~softprio.scenarios.portfolio.search_cost`) with
  p = :data:`POPULATION_POWER` for the first :data:`SMOOTH_SHARE` of the budget,
- then with p growing, doubled :data:`DOUBLINGS` times over the rest of the budget (:func:`search_power`, one p
  per generation), so that the search ends on a bound close to the max (for two tasks within 2^(1/p) − 1, about
  0.3 % at the end of a budget of a thousand rollouts or more; the bound's minimum is not the max's).

Every rollout is also scored by the true cost, which alone picks the result. When the strategy stops before the
budget is spent (its step size or its progress ran out), it restarts from the best point found, at the initial
step size, with twice the population (IPOP).

The strategy is pycma's ``CMAEvolutionStrategy`` with its defaults, λ = :data:`POPSIZE_FACTOR` · (4 + ⌊3 ln n⌋):
weighted recombination, active covariance update, the box through its bound transformation. The λ candidates of a
generation need no one else: they are rolled out and scored on a pool of threads (the compiled score,
:class:`~softprio.scenarios.scoring.Scorer`, holds no lock) and reported in the order pycma asked for them, so a
seeded search returns the same result, bit for bit, whatever the number of threads. A-level constraints, when
the method is chosen for a problem with them, enter through the ranks (:func:`ranked_values`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.scenarios.portfolio import BestSeen, PortfolioResult, search_cost
from softprio.scenarios.problem import Evaluation, Problem
from softprio.scenarios.scoring import Scorer

Array = NDArray[np.float64]

#: The power p of the smooth bound over the first part of the budget: lower than the portfolio's
#: :data:`~softprio.scenarios.portfolio.SMOOTH_POWER` (a smoother bound, up to 19 % above the max for two tasks).
#: On ``softprio bench learn`` p = 4 reached the targets of the four balanced scenarios in fewer rollouts than p = 8,
#: 16 or 2 (medians over 11 seeds: 100, 554, 206 and 191 rollouts against 121, 580, 236 and 224 at p = 8).
POPULATION_POWER = 4
#: Share of the budget on the smooth bound at p = POPULATION_POWER, before p grows.
SMOOTH_SHARE = 0.5
#: The population λ as a multiple of pycma's default 4 + ⌊3 ln n⌋. Twice the default found the better basins more
#: often on the KUKA scenarios while their controller chattered (projected_damping = damping); with the damped
#: levels the default reached every balanced scenario's target sooner on ``softprio bench learn``.
POPSIZE_FACTOR = 1
#: Doublings of p over the rest of the budget.
DOUBLINGS = 6


def search_power(done: int, budget: int, polish: bool = True) -> int:
    """The power p of the smooth bound for the rollout after ``done`` of ``budget``.

    p = POPULATION_POWER for the first SMOOTH_SHARE of the budget, then
    p = POPULATION_POWER · 2^(DOUBLINGS (k − s)/(1 − s)) (k = done/budget, s = SMOOTH_SHARE, rounded down): doubled
    DOUBLINGS times by the end, where the bound is within 2^(1/p) − 1 < 0.3 % of the max for two tasks. Without
    ``polish`` p stays at POPULATION_POWER."""
    k = done / max(budget, 1)
    if k <= SMOOTH_SHARE or not polish:
        return POPULATION_POWER
    return int(POPULATION_POWER * 2.0 ** (DOUBLINGS * (k - SMOOTH_SHARE) / (1.0 - SMOOTH_SHARE)))


def ranked_values(values: list[float], evs: list[Evaluation]) -> list[float]:
    """What the strategy is told for a generation: the candidates' values when every one is feasible; else their
    ranks 0, 1, …, λ − 1 (the strategy uses ranks only): the feasible by value, then the infeasible (an A-level
    constraint violated, or a failed rollout) by total violation, as :meth:`Evaluation.rank` orders them."""
    if all(ev.feasible for ev in evs):
        return [float(v) for v in values]
    keys = [(not ev.feasible, v if ev.feasible else math.inf, ev.violation) for v, ev in zip(values, evs, strict=True)]
    order = sorted(range(len(keys)), key=lambda i: (*keys[i], i))
    ranks = [0.0] * len(keys)
    for r, i in enumerate(order):
        ranks[i] = float(r)
    return ranks


def population_search(
    problem: Problem,
    space: Any,
    start: Array,
    sigma0: Array,
    budget: int,
    seed: int,
    threads: int,
    *,
    stage: int = 0,
    polish: bool = True,
    observe: Callable[[int, Array, Evaluation], None] | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> PortfolioResult:
    """Search ``space`` (a :class:`~softprio.scenarios.space.SearchSpace` of ``problem``) from ``start`` (n,) with
    at most ``budget`` rollouts, as the module docstring describes.

    Args:
        sigma0: initial step sizes, (n,) (pycma: the largest as its σ0, the ratios as ``CMA_stds``).
        seed: the search's seed; ``stage`` (the coarse-to-fine stage) and the restart enter pycma's seed.
        threads: threads rolling out a generation at once (≥ 1); the result does not depend on it.
        polish: sharpen the bound over the second part of the budget (:func:`search_power`; a coarse stage that a
            finer one refines keeps p = POPULATION_POWER).
        observe: called as ``observe(index, x, evaluation)`` for every rollout in order, index 1-based.
        progress: called as ``progress(rollouts, best_cost)`` after every generation.
    """
    import cma

    if space.n < 2:
        from softprio.errors import ConfigError

        raise ConfigError(f"optimizer.method 'population' needs at least 2 parameters to search, this problem has "
                          f"{space.n}; use 'portfolio' or 'restarts'")
    lo, hi = space.bounds
    sigma_max = float(np.max(sigma0))
    count = 0
    seen = BestSeen()
    stops: list[dict[str, Any]] = []

    evaluate = Scorer.of(problem, space)
    x_start = np.asarray(start, dtype=np.float64).copy()
    popsize = POPSIZE_FACTOR * (4 + int(3 * math.log(space.n)))
    restart = 0
    with ThreadPoolExecutor(max_workers=max(1, int(threads)), thread_name_prefix="softprio-learn") as pool:
        while count < budget:
            run_seed = int(np.random.SeedSequence([seed, stage, 0xC3A, restart]).generate_state(1)[0]) % (2**31 - 2) + 1
            options: dict[str, Any] = {
                "seed": run_seed, "bounds": [lo.tolist(), hi.tolist()], "popsize": popsize,
                "CMA_stds": (np.asarray(sigma0) / sigma_max).tolist(), "verbose": -9, "verb_log": 0,
                "verb_disp": 0, "maxfevals": budget - count,
            }
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                es = cma.CMAEvolutionStrategy(x_start.tolist(), sigma_max, options)
            told = 0
            while count < budget:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    if es.stop():
                        break
                    asked = es.ask()
                # inside the box already (pycma's bound transformation); clipped against its round-off
                points = [np.clip(np.asarray(x, dtype=np.float64), lo, hi) for x in asked][: budget - count]
                evs = list(pool.map(evaluate, points))
                power = search_power(count, budget, polish)  # one bound for the whole generation
                values: list[float] = []
                for x, ev in zip(points, evs, strict=True):
                    count += 1
                    if observe is not None:
                        observe(count, x, ev)
                    seen.add(count, x, ev)
                    values.append(search_cost(problem, ev, power))
                if progress is not None and seen.evaluation is not None:
                    progress(count, float(seen.evaluation.cost) if seen.evaluation.feasible else math.inf)
                if len(values) < len(asked):  # the budget ended inside the generation
                    break
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    es.tell(asked, ranked_values(values, evs))
                told += 1
            stops.append({"restart": restart, "generations": told, "popsize": popsize,
                          **{str(k): float(v) if isinstance(v, int | float) else str(v)
                             for k, v in dict(es.stop()).items()}})
            if count >= budget or told == 0:
                break
            assert seen.x is not None
            x_start, popsize, restart = seen.x.copy(), 2 * popsize, restart + 1
    return PortfolioResult(seen.result(count, {"population": float(len(stops))}, sigma_max), count, stops)
