"""The portfolio search: rounds of successive halving on a pool of threads, the same result whatever the number of
threads, within its budget; the method setting and its bad values."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from softprio.errors import ConfigError
from softprio.scenarios import build_problem, learn, load_scenario
from softprio.scenarios.learn import resolve_threads, search_method
from softprio.scenarios.overrides import THESIS_SETTING, apply_overrides, thesis_setting, thesis_space
from softprio.scenarios.portfolio import LAST_ROUND, SMOOTH_POWER, round_sizes, search_cost


def _problem(name: str, **overrides: object):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_problem(apply_overrides(load_scenario(name), dict(overrides)))


def test_round_sizes_halve_down_to_the_last_round() -> None:
    assert round_sizes(16) == [16, 8, 4, 2]
    assert round_sizes(5) == [5, 3, 2]
    assert round_sizes(2) == [2] and round_sizes(1) == [1]
    assert LAST_ROUND == 2


@pytest.mark.parametrize("name", ["kuka-balanced-ee-teach", "nao-balanced"])
def test_a_seeded_portfolio_is_the_same_on_one_and_two_threads(name: str) -> None:
    problem = _problem(name, **{"optimizer.method": "portfolio", "optimizer.max_evals": 240})
    seen: dict[int, list[float]] = {1: [], 2: []}
    results = {}
    for threads in (1, 2):
        results[threads] = learn(problem, seed=4, threads=threads,
                                 observe=lambda ev, t=threads: seen[t].append(float(ev.cost)))
    one, two = results[1], results[2]
    assert np.array_equal(one.params, two.params) and np.array_equal(one.gains, two.gains)
    assert one.evaluation.cost == two.evaluation.cost and one.history == two.history
    assert seen[1] == seen[2]  # every rollout, in the same order
    assert one.evaluations == len(seen[1]) <= 240
    assert one.stop["method"] == "portfolio"


def costs_of(costs: list[float]):  # type: ignore[no-untyped-def]
    return lambda ev: costs.append(float(ev.cost))


def test_the_portfolio_keeps_its_budget_and_its_best_rollout() -> None:
    problem = _problem("kuka-balanced-ee-teach", **{"optimizer.method": "portfolio"})
    for budget in (1, 2, 7, 31, 200):
        costs: list[float] = []
        result = learn(problem, max_evals=budget, threads=2, observe=costs_of(costs))
        assert result.evaluations == len(costs) <= budget, budget
        # the result is the best rollout seen (or a strict hierarchy that beat it)
        assert result.evaluation.cost <= min(costs) + 1e-12 or result.order is not None, budget


def test_the_portfolio_beats_one_run_on_a_balanced_cost_at_the_same_budget() -> None:
    """kuka-balanced-ee-teach on the thesis's search space, 1500 rollouts, seeds 1-5: the portfolio's median cost
    below the restarted (1+1)-CMA-ES's (bench learn measures this on 11 seeds)."""
    base = thesis_space(load_scenario("kuka-balanced-ee-teach"))
    costs = {}
    for method in ("restarts", "portfolio"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem = build_problem(apply_overrides(base, {"optimizer.method": method}))
        costs[method] = float(np.median([learn(problem, seed=s).evaluation.cost for s in range(1, 6)]))
    assert costs["portfolio"] < costs["restarts"], costs


def test_search_cost_is_a_smooth_upper_bound_of_a_balanced_cost() -> None:
    balanced = _problem("kuka-balanced-ee-teach")
    ev = balanced.evaluate(np.zeros(balanced.plan.n_params))
    smooth = search_cost(balanced, ev)
    assert ev.cost <= smooth <= 2 ** (1 / SMOOTH_POWER) * ev.cost
    summed = _problem("kuka-ttc-ee")
    ev2 = summed.evaluate(np.zeros(summed.plan.n_params))
    assert search_cost(summed, ev2) == ev2.cost


def test_auto_picks_restarts_with_constraints_the_population_for_a_max_and_the_portfolio_for_a_sum() -> None:
    assert search_method(_problem("kuka-constrained-ee")) == "restarts"
    # a balanced cost: the population on the thesis's search space (1500 rollouts for 10 parameters), the portfolio
    # where gains are learned and the profile refined (1500 rollouts over 3 stages, 12 parameters in the first)
    assert search_method(build_problem(thesis_space(load_scenario("kuka-balanced-ee-teach")))) == "population"
    assert search_method(build_problem(thesis_space(load_scenario("kuka-balanced-ee-teach"))), 999) == "portfolio"
    assert search_method(_problem("kuka-balanced-ee-teach")) == "portfolio"
    assert search_method(_problem("kuka-ttc-ee")) == "portfolio"
    assert search_method(_problem("kuka-balanced-ee-teach", **{"optimizer.method": "portfolio"})) == "portfolio"
    assert search_method(_problem("kuka-constrained-ee", **{"optimizer.method": "portfolio"})) == "portfolio"
    assert THESIS_SETTING["optimizer.method"] == "restarts" and THESIS_SETTING["optimizer.restart"] == "starts"
    assert thesis_setting(load_scenario("kuka-ttc-ee")).optimizer.method == "restarts"
    assert thesis_space(load_scenario("kuka-ttc-ee")).optimizer.method == "auto"
    assert resolve_threads(3) == 3 and resolve_threads(0) >= 1


def test_a_run_that_stops_early_is_followed_by_the_population_from_the_best_point(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import importlib

    learn_module = importlib.import_module("softprio.scenarios.learn")
    population_module = importlib.import_module("softprio.scenarios.population")
    started: list[np.ndarray] = []
    original = population_module.population_search

    def recording(problem, space, start, *args, **kwargs):  # type: ignore[no-untyped-def]
        started.append(np.array(start))
        return original(problem, space, start, *args, **kwargs)

    monkeypatch.setattr(population_module, "population_search", recording)
    first_runs: list[object] = []
    original_run = learn_module.minimize_run

    def first_run(*args, **kwargs):  # type: ignore[no-untyped-def]
        out = original_run(*args, **kwargs)
        first_runs.append(out.result)
        return out

    monkeypatch.setattr(learn_module, "minimize_run", first_run)
    monkeypatch.setattr(learn_module, "RACE_RUNS", 1)  # one first run, not a race (tests/test_race.py)
    # on the thesis's search space the first (1+1) run of nao-tolerance-right converges (σ below its tolerance)
    # after about 900 of its 3000 rollouts
    runs = {}
    for restart in ("population", "starts"):
        for threads in (1, 2):
            problem = build_problem(apply_overrides(thesis_space(load_scenario("nao-tolerance-right")),
                                                    {"optimizer.restart": restart}))
            costs: list[float] = []
            first_runs.clear()
            result = learn(problem, seed=1, threads=threads, observe=lambda ev, c=costs: c.append(float(ev.cost)))
            runs[restart, threads] = (result, costs, list(first_runs))
    for restart in ("population", "starts"):
        (one, costs1, _), (two, costs2, _) = runs[restart, 1], runs[restart, 2]
        assert costs1 == costs2 and np.array_equal(one.params, two.params)  # the same on 1 and 2 threads
        assert one.evaluations == 3000 == len(costs1) and one.stop["method"] == "restarts"
        assert "tol_sigma" in one.stop["runs"][0]
        assert one.evaluation.cost == min(costs1)  # every rollout here is feasible; the best is the result
    population, costs, (run,) = runs["population", 1]
    starts = runs["starts", 1][0]
    assert population.stop["runs"][0] == starts.stop["runs"][0]  # the same first run, then:
    # the thesis's rule: new (1+1) runs from the corners, each stopped by its step size or the budget;
    assert len(starts.stop["runs"]) >= 3 and all(set(r) & {"tol_sigma", "max_evals"} for r in starts.stop["runs"])
    # the default: the population search (its stops are pycma's generations), from the first run's best point,
    # on the rest of the budget, and its rollouts ended lower
    assert len(started) == 2 and all(np.array_equal(s, run.x) for s in started)  # type: ignore[attr-defined]
    assert population.stop["runs"][1]["generations"] > 0 and len(population.stop["runs"]) == 2
    assert min(costs[int(run.evaluations):]) < run.f  # type: ignore[attr-defined]


@pytest.mark.parametrize(("key", "value", "message"), [
    ("optimizer.method", "cmaes",
     r"optimizer\.method: Input should be 'auto', 'portfolio', 'population' or 'restarts'"),
    ("optimizer.runs", 1, r"optimizer\.runs: Input should be greater than or equal to 2"),
    ("optimizer.runs", 1000, r"optimizer\.runs: Input should be less than or equal to 256"),
    ("optimizer.threads", -1, r"optimizer\.threads: Input should be greater than or equal to 0"),
    ("optimizer.constants", "fast", r"optimizer\.constants: Input should be 'tuned' or 'paper'"),
    ("optimizer.restart", "random", r"optimizer\.restart: Input should be 'population' or 'starts'"),
])
def test_bad_method_settings_get_one_line(key: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        apply_overrides(load_scenario("kuka-ttc-ee"), {key: value})
    assert "\n" not in str(info.value)


def test_cli_refuses_a_method_that_does_not_exist(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from test_hostile import cli

    proc = cli("run", "kuka-ttc-ee", "--out", str(tmp_path / "r"), "--quiet", "--set", "optimizer.method=cmaes")
    assert proc.returncode == 2 and "optimizer.method" in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "r").exists()
    proc = cli("bench", "learn", "--method", "nope", "--seeds", "1", "--scenarios", "kuka-ttc-ee")
    assert proc.returncode == 2 and "optimizer.method" in proc.stderr and proc.stderr.count("\n") == 1


def test_bench_learn_help_names_every_method() -> None:
    import typing

    from softprio.scenarios.schema import OptimizerSpec
    from test_hostile import cli

    methods = typing.get_args(OptimizerSpec.model_fields["method"].annotation)
    assert set(methods) == {"auto", "portfolio", "population", "restarts"}
    proc = cli("bench", "learn", "--help")
    text = " ".join(proc.stdout.replace("│", " ").split())
    assert proc.returncode == 0 and all(m in text for m in methods), text


def test_rounds_give_first_round_members_their_minimum_and_no_point_is_rolled_out_twice() -> None:
    from softprio.scenarios.portfolio import MIN_MEMBER_EVALS, plan_rounds, portfolio_search
    from softprio.scenarios.space import SearchSpace

    for budget in (20, 100, 367, 500, 1100):
        sizes = plan_rounds(16, budget)
        assert sizes[0] == 1 or budget // len(sizes) // sizes[0] >= MIN_MEMBER_EVALS, budget
    assert plan_rounds(16, 1100) == [16, 8, 4, 2] and plan_rounds(16, 367) == [9, 5, 3, 2] and plan_rounds(16, 5) == [1]
    problem = _problem("kuka-balanced-ee-teach")
    space = SearchSpace.of(problem)
    start = space.join(np.zeros(space.n_priorities))
    seen: list[bytes] = []
    out = portfolio_search(problem, space, [start], space.sigma0(1.0), 200, 3, 8, 2, stage=1, screen=False,
                           observe=lambda _i, x, _ev: seen.append(x.tobytes()))
    assert out.evaluations == len(seen) <= 200
    assert len(set(seen)) == len(seen)  # a refinement's members share their start: rolled out once
    assert seen[0] == start.tobytes()


@pytest.mark.parametrize("polish", [True, False])
def test_the_last_round_polishes_on_the_true_cost_the_others_on_the_smooth_bound(monkeypatch, polish: bool) -> None:  # type: ignore[no-untyped-def]
    """The last round of the last stage minimises the true cost; the rounds before it, and every round of a stage
    that a finer one refines (``polish=False``), the smooth bound."""
    import softprio.scenarios.portfolio as portfolio
    from softprio.scenarios.space import SearchSpace

    problem = _problem("kuka-balanced-ee-teach")
    space = SearchSpace.of(problem)
    calls: list[tuple[float, float, float]] = []  # per member run: (its power, its start's value, the true cost)
    import softprio.scenarios.member as member

    original = member.run_member

    def recording(score, x0, f0, sigma0, bounds, max_evals, seed, power, *args, **kw):  # type: ignore[no-untyped-def]
        calls.append((power, f0, float(problem.evaluate(*space.split(x0)).cost)))
        return original(score, x0, f0, sigma0, bounds, max_evals, seed, power, *args, **kw)

    monkeypatch.setattr(member, "run_member", recording)
    start = space.join(np.zeros(space.n_priorities))
    portfolio.portfolio_search(problem, space, [start], space.sigma0(1.0), 300, 2, 16, 1, polish=polish)
    last = portfolio.plan_rounds(16, 300 - 60 - 20)[-1] if polish else 0  # 300: a leader of 60, a screen of 20
    assert len(calls) > last + 1
    for power, value, cost in calls[: len(calls) - last]:  # the smooth bound, at or above the max
        assert power == SMOOTH_POWER and value >= cost
    # above it wherever the smaller error is not negligible beside the larger (the power-8 mean rounds to the max)
    assert any(value > cost for _, value, cost in calls[: len(calls) - last])
    for power, value, cost in calls[len(calls) - last:]:  # the last round: the true cost itself
        assert power == 0.0 and value == cost


@pytest.mark.parametrize("method", ["restarts", "portfolio"])
def test_the_tuned_constants_reach_every_run_and_the_thesis_keeps_the_papers(monkeypatch, method: str) -> None:  # type: ignore[no-untyped-def]
    import sys

    from softprio.scenarios.learn import TUNED_CONSTANTS, paper_beta, strategy_options

    member_module = sys.modules["softprio.scenarios.member"]
    seen: list[tuple[int, dict[str, float]]] = []
    original = member_module.minimize

    def recording(f, x0, sigma0, **kw):  # type: ignore[no-untyped-def]
        seen.append((len(x0), dict(kw.get("options") or {})))
        return original(f, x0, sigma0, **kw)

    member_original = member_module.run_member

    def recording_member(score, x0, f0, sigma0, bounds, max_evals, seed, power, options=None, *args, **kw):  # type: ignore[no-untyped-def]
        seen.append((len(x0), dict(options or {})))
        return member_original(score, x0, f0, sigma0, bounds, max_evals, seed, power, options, *args, **kw)

    # the runs of minimize and the compiled ones (both started by member.minimize_run); not the warm-up's
    monkeypatch.setattr(sys.modules["softprio.scenarios.learn"], "warm_up_scoring", lambda problem, space: None)
    monkeypatch.setattr(member_module, "minimize", recording)
    monkeypatch.setattr(member_module, "run_member", recording_member)
    base = load_scenario("kuka-constrained-ee")
    assert base.optimizer.constants == "tuned" and thesis_setting(base).optimizer.constants == "paper"
    for constants in ("tuned", "paper"):
        seen.clear()
        problem = _problem("kuka-constrained-ee", **{"optimizer.method": method, "optimizer.max_evals": 60,
                                                     "optimizer.constants": constants})
        learn(problem, seed=1, threads=1)
        assert seen
        for n, options in seen:  # every run of every stage
            if constants == "paper":
                assert options == {} == strategy_options(problem, n)
            else:
                assert paper_beta(n) == 0.1 / (n + 2)
                assert options == {"beta": TUNED_CONSTANTS["beta_factor"] * paper_beta(n), "beta_box": paper_beta(n),
                                   "p_thresh": TUNED_CONSTANTS["p_thresh"], "mirrored": True}


@pytest.mark.parametrize("n_constraints", [0, 1, 3, 7, 8, 12])
def test_evaluation_scores_at_creation_match_their_definition(n_constraints: int) -> None:
    """feasible, violation and rank are set when an Evaluation is made (floats below eight constraints, numpy
    from eight on): the same numbers, bit for bit, as Σ max(g, 0) and all(g ≤ 0) in numpy; equality ignores them."""
    import dataclasses

    from softprio.scenarios.problem import Evaluation

    rng = np.random.default_rng(n_constraints)
    for trial in range(300):
        g = rng.standard_normal(n_constraints) * 10.0 ** rng.integers(-6, 3)
        if n_constraints and trial % 7 == 0:
            g[trial % n_constraints] = np.inf
        cost = float(rng.uniform(0, 2)) if trial % 11 else math.inf
        ev = Evaluation(np.zeros(2), np.zeros(2), cost, g)
        violation = float(np.maximum(g, 0.0).sum())
        feasible = bool((g <= 0.0).all() and math.isfinite(cost))
        assert ev.feasible is feasible
        assert ev.violation == violation and math.copysign(1.0, ev.violation) == math.copysign(1.0, violation)
        assert ev.rank() == (not feasible, cost if feasible else math.inf, violation)
    other = dataclasses.replace(ev, cost=0.0, g=np.full(n_constraints, -1.0))
    assert other.feasible and other.violation == 0.0 and other.rank() == (False, 0.0, 0.0)
    e, m = np.zeros(1), np.zeros(1)
    assert Evaluation(e, m, 1.0, g) == Evaluation(e, m, 1.0, g)  # the same fields: equal (the scores take no part)
    assert "_scores" not in repr(other)
