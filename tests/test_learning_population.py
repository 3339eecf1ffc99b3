"""The population search: pycma's CMA-ES on the smooth bound of a balanced cost, a generation's candidates on a
pool of threads; the same result whatever the number of threads, within its budget and box."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from softprio.scenarios import build_problem, learn, load_scenario
from softprio.scenarios.overrides import apply_overrides, thesis_space
from softprio.scenarios.population import DOUBLINGS, SMOOTH_SHARE, ranked_values, search_power
from softprio.scenarios.portfolio import SMOOTH_POWER, search_cost
from softprio.scenarios.problem import Evaluation


def _problem(name: str, **overrides: object):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_problem(apply_overrides(thesis_space(load_scenario(name)), dict(overrides)))


def test_search_power_holds_then_doubles_to_the_end() -> None:
    budget = 1200
    half = int(SMOOTH_SHARE * budget)
    assert all(search_power(d, budget) == SMOOTH_POWER for d in range(half + 1))
    powers = [search_power(d, budget) for d in range(half, budget + 1)]
    assert powers == sorted(powers)  # never decreases
    assert powers[-1] == SMOOTH_POWER * 2**DOUBLINGS and 2 ** (1 / powers[-2]) - 1 < 0.003
    assert all(search_power(d, budget, polish=False) == SMOOTH_POWER for d in range(budget + 1))


def test_the_population_search_is_the_same_on_one_and_two_threads_and_keeps_its_budget_and_box() -> None:
    problem = _problem("kuka-balanced-ee-teach", **{"optimizer.method": "population", "optimizer.max_evals": 90})
    lo, hi = -problem.plan.profile.bound, problem.plan.profile.bound
    runs = {}
    for threads in (1, 2):
        seen: list[float] = []
        result = learn(problem, seed=3, threads=threads, observe=lambda ev, seen=seen: seen.append(float(ev.cost)))
        runs[threads] = (result, seen)
    (one, seen1), (two, seen2) = runs[1], runs[2]
    assert one.stop["method"] == "population" and one.evaluations == 90 == len(seen1)
    assert seen1 == seen2 and np.array_equal(one.params, two.params)
    assert one.evaluation.cost == two.evaluation.cost == min(seen1)  # the best rollout seen is the result
    assert np.all(one.params >= lo) and np.all(one.params <= hi)
    assert learn(problem, seed=4, threads=1).evaluation.cost != one.evaluation.cost  # the seed matters


def test_the_population_minimises_the_smooth_bound_then_a_sharper_one(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import sys

    population = sys.modules["softprio.scenarios.population"]
    told: list[list[float]] = []
    import cma

    original = cma.CMAEvolutionStrategy.tell

    def recording(self, solutions, values, *args, **kwargs):  # type: ignore[no-untyped-def]
        told.append(list(values))
        return original(self, solutions, values, *args, **kwargs)

    monkeypatch.setattr(cma.CMAEvolutionStrategy, "tell", recording)
    problem = _problem("kuka-balanced-ee-teach", **{"optimizer.method": "population", "optimizer.max_evals": 200})
    costs: list[object] = []
    learn(problem, seed=1, threads=1, observe=costs.append)
    flat = [v for generation in told for v in generation]
    assert len(flat) == len(costs) == 200  # 200 = 10 generations of 20: every rollout told
    for k, (value, ev) in enumerate(zip(flat, costs, strict=True)):
        assert value == search_cost(problem, ev, population.search_power(k, 200))  # type: ignore[arg-type]
        assert value >= ev.cost  # type: ignore[attr-defined]


def test_a_sum_cost_can_use_the_population_and_a_bad_budget_fails(tmp_path) -> None:  # type: ignore[no-untyped-def]
    problem = _problem("kuka-ttc-ee", **{"optimizer.method": "population", "optimizer.max_evals": 50})
    result = learn(problem, seed=2, threads=2)
    assert result.stop["method"] == "population" and result.evaluations == 50
    assert result.stop["runs"][0]["popsize"] == 20
    from softprio.errors import ConfigError

    with pytest.raises(ConfigError, match="max_evals"):
        learn(problem, seed=2, max_evals=0)


def _ev(cost: float, *g: float) -> Evaluation:
    return Evaluation(np.zeros(1), np.zeros(1), cost, np.array(g, dtype=float))


def test_infeasible_candidates_rank_after_the_feasible_the_less_violating_first() -> None:
    evs = [_ev(2.0, -1.0), _ev(0.5, 0.3), _ev(3.0, -0.1), _ev(0.1, 0.1), _ev(float("inf"), -1.0)]
    told = ranked_values([ev.cost for ev in evs], evs)
    assert told[0] == 2.0 and told[2] == 3.0  # feasible: their own values
    assert told[3] < told[1] and min(told[1], told[3], told[4]) > 3.0  # infeasible after, by violation
    assert told[4] < 1e300 and told[3] > told[4] - 1.0  # a failed rollout (no violation) ranks with them
    only_bad = [_ev(1.0, 0.2), _ev(1.0, 0.05)]
    assert ranked_values([1.0, 1.0], only_bad) == [1.2, 1.05]  # none feasible: by violation alone


def test_the_population_on_a_constrained_problem_ends_feasible() -> None:
    """kuka-constrained-elbow starts infeasible (its feature point missed); ranking by violation gets it there."""
    problem = _problem("kuka-constrained-elbow", **{"optimizer.method": "population", "optimizer.max_evals": 400})
    assert not problem.evaluate(np.zeros(problem.plan.n_params)).feasible
    result = learn(problem, seed=1, threads=2)
    assert result.stop["method"] == "population" and result.feasible
