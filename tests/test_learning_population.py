"""The population search: pycma's CMA-ES on the smooth bound of a balanced cost, a generation's candidates on a
pool of threads; the same result whatever the number of threads, within its budget and box."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from softprio.scenarios import build_problem, learn, load_scenario
from softprio.scenarios.overrides import apply_overrides, thesis_space
from softprio.scenarios.population import DOUBLINGS, POPULATION_POWER, SMOOTH_SHARE, ranked_values, search_power
from softprio.scenarios.portfolio import search_cost
from softprio.scenarios.problem import Evaluation


def _problem(name: str, **overrides: object):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_problem(apply_overrides(thesis_space(load_scenario(name)), dict(overrides)))


def test_search_power_holds_then_doubles_to_the_end() -> None:
    budget = 1200
    half = int(SMOOTH_SHARE * budget)
    assert all(search_power(d, budget) == POPULATION_POWER for d in range(half + 1))
    powers = [search_power(d, budget) for d in range(half, budget)]  # the rollouts after 0 … budget − 1
    assert powers == sorted(powers) and powers[-1] > powers[0]  # grows, never decreases
    assert POPULATION_POWER * 2 ** (DOUBLINGS - 1) < powers[-1] <= POPULATION_POWER * 2**DOUBLINGS
    assert 2 ** (1 / powers[-1]) - 1 < 0.003  # the last bound within 0.3 % of a two-task max
    assert all(search_power(d, budget, polish=False) == POPULATION_POWER for d in range(budget + 1))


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
    assert [len(g) for g in told] == [10] * 20 and len(costs) == 200  # 20 generations of 10: every rollout told
    for g, generation in enumerate(told):  # one bound per generation, from the rollouts before it
        power = population.search_power(10 * g, 200)
        for value, ev in zip(generation, costs[10 * g : 10 * (g + 1)], strict=True):
            assert value == search_cost(problem, ev, power)  # type: ignore[arg-type]
            assert value >= ev.cost  # type: ignore[attr-defined]
    assert population.search_power(180, 200) > population.search_power(0, 200)


def test_a_sum_cost_can_use_the_population_and_a_bad_budget_fails(tmp_path) -> None:  # type: ignore[no-untyped-def]
    problem = _problem("kuka-ttc-ee", **{"optimizer.method": "population", "optimizer.max_evals": 50})
    result = learn(problem, seed=2, threads=2)
    assert result.stop["method"] == "population" and result.evaluations == 50
    assert result.stop["runs"][0]["popsize"] == 10  # pycma's default for n = 10: 4 + ⌊3 ln 10⌋
    from softprio.errors import ConfigError

    with pytest.raises(ConfigError, match="max_evals"):
        learn(problem, seed=2, max_evals=0)


def _ev(cost: float, *g: float) -> Evaluation:
    return Evaluation(np.zeros(1), np.zeros(1), cost, np.array(g, dtype=float))


def test_infeasible_candidates_rank_after_the_feasible_the_less_violating_first() -> None:
    evs = [_ev(2.0, -1.0), _ev(0.5, 0.3), _ev(3.0, -0.1), _ev(0.1, 0.1), _ev(float("inf"), -1.0)]
    # feasible by value (2 < 3), then the failed rollout (no violation), then the infeasible by violation
    assert ranked_values([ev.cost for ev in evs], evs) == [0.0, 4.0, 1.0, 3.0, 2.0]
    assert ranked_values([1.0, 1.0], [_ev(1.0, 0.2), _ev(1.0, 0.05)]) == [1.0, 0.0]  # none feasible: by violation
    feasible = [_ev(0.3, -1.0), _ev(-2.0, -1.0)]
    assert ranked_values([0.3, -2.0], feasible) == [0.3, -2.0]  # all feasible: the values themselves
    huge = [_ev(1e308, -1.0), _ev(1e17, 0.5), _ev(1e17, 0.25), _ev(-1e308, -1.0)]
    assert ranked_values([ev.cost for ev in huge], huge) == [1.0, 3.0, 2.0, 0.0]  # no overflow, no lost violation


def test_the_population_on_a_constrained_problem_ends_feasible() -> None:
    """kuka-constrained-elbow starts infeasible (its feature point missed); ranking by violation gets it there."""
    problem = _problem("kuka-constrained-elbow", **{"optimizer.method": "population", "optimizer.max_evals": 400})
    assert not problem.evaluate(np.zeros(problem.plan.n_params)).feasible
    result = learn(problem, seed=1, threads=2)
    assert result.stop["method"] == "population" and result.feasible


def test_one_parameter_is_not_for_the_population(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """A population needs two parameters: auto falls back to the portfolio, an explicit choice gets one line."""
    from types import SimpleNamespace

    from softprio.errors import ConfigError
    from softprio.scenarios.learn import search_method
    from softprio.scenarios.population import population_search
    from softprio.scenarios.space import SearchSpace

    problem = _problem("kuka-balanced-ee-teach")
    one = SimpleNamespace(n=1, bounds=(np.array([-1.0]), np.array([1.0])))
    assert search_method(problem) == "population"
    monkeypatch.setattr(SearchSpace, "of", classmethod(lambda cls, _problem: one))
    assert search_method(problem) == "portfolio"
    with pytest.raises(ConfigError, match="needs at least 2 parameters") as info:
        population_search(problem, one, np.zeros(1), np.ones(1), 100, 1, 1)
    assert "\n" not in str(info.value)
