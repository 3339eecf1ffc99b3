"""The compiled score and the compiled member run: the same numbers as the Python path (Problem.evaluate, minimize
with a Python fg, the portfolio without them), what they cover, and their refusals."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from softprio.errors import InputError
from softprio.optim import minimize
from softprio.scenarios import build_problem, learn, load_scenario
from softprio.scenarios import portfolio as portfolio_module
from softprio.scenarios.member import CHUNK, run_member
from softprio.scenarios.overrides import apply_overrides, thesis_space
from softprio.scenarios.portfolio import SMOOTH_POWER, search_cost
from softprio.scenarios.problem import Evaluation, Problem
from softprio.scenarios.schema import ConstraintSpec
from softprio.scenarios.scoring import CompiledScore, Scorer, _pairwise_sum, compiled_score
from softprio.scenarios.space import SearchSpace


def _problem(name: str, space: bool = False, **overrides: object) -> Problem:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(name)
        sc = thesis_space(sc) if space else sc
        return build_problem(apply_overrides(sc, dict(overrides)) if overrides else sc)


def _same(a: Evaluation, b: Evaluation) -> bool:
    return (np.array_equal(a.errors, b.errors) and np.array_equal(a.metrics, b.metrics) and a.cost == b.cost
            and np.array_equal(a.g, b.g) and a.rank() == b.rank())


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 200, 255, 256, 257, 1000, 4099])
def test_the_pairwise_sum_is_numpys_to_the_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    a = rng.random(n + 3) * 10.0 ** rng.uniform(-3, 3, n + 3)
    column = rng.random((n, 3))[:, 1]
    assert _pairwise_sum(a, 3, n) == a[3:].sum()
    assert _pairwise_sum(np.ascontiguousarray(column), 0, n) == column.sum()


CASES = [("kuka-balanced-ee-teach", False), ("kuka-balanced-ee-teach", True), ("nao-balanced", False),
         ("kuka-constrained-ee", False), ("nao-tolerance-left", True), ("panda-constrained-ee", False),
         ("kuka-ttc-elbow", False)]


@pytest.mark.parametrize(("name", "space"), CASES)
def test_the_compiled_score_is_the_python_score_to_the_bit(name: str, space: bool) -> None:
    problem = _problem(name, space)
    sp = SearchSpace.of(problem)
    fast = compiled_score(problem, sp)
    assert fast is not None and fast.n == sp.n and fast.n_constraints == problem.n_constraints
    lo, hi = sp.bounds
    rng = np.random.default_rng(7)
    work = fast.work()
    for _ in range(12):
        x = rng.uniform(lo - 0.5, hi + 0.5)  # outside the box too: the gains are clipped as split clips them
        params, gains = sp.split(x)
        want = problem.evaluate(params, gains)
        got, value = fast.score(x, SMOOTH_POWER, work)
        assert _same(got, want)
        assert value == search_cost(problem, want, SMOOTH_POWER)
        assert fast.score(x)[1] == want.cost  # power 0: the true cost
        assert _same(Scorer.of(problem, sp)(x), want)


def test_every_constraint_kind_and_a_sum_cost_score_as_in_python() -> None:
    base = _problem("kuka-constrained-ee")
    sc = base.scenario
    constraints = [*sc.constraints, ConstraintSpec(type="joint_limits"),
                   ConstraintSpec(type="pass_through", task="elbow", center=[0.1, 0.2, 0.6], radius=0.05),
                   ConstraintSpec(type="max_error", task="ee", max=0.4)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem = build_problem(sc.model_copy(update={
            "constraints": constraints, "cost": sc.cost.model_copy(update={"tasks": ["ee", "elbow"],
                                                                          "aggregate": "sum"})}))
    sp = SearchSpace.of(problem)
    fast = compiled_score(problem, sp)
    assert fast is not None and fast.n_constraints == 4
    rng = np.random.default_rng(3)
    lo, hi = sp.bounds
    kinds_seen = set()
    for _ in range(12):
        x = rng.uniform(lo, hi)
        want = problem.evaluate(*sp.split(x))
        got, value = fast.score(x, SMOOTH_POWER)
        assert _same(got, want) and value == want.cost  # a sum: no smooth bound
        kinds_seen |= {j for j in range(4) if want.g[j] > 0}
    assert kinds_seen  # some constraint was violated somewhere (the values differ from 0 in sign)


def test_a_strict_hierarchy_with_learned_gains_scores_as_in_python() -> None:
    problem = _problem("kuka-ttc-ee", **{"controller.type": "strict"})
    sp = SearchSpace.of(problem)
    assert sp.n_priorities == 0 and sp.learn_gains
    fast = compiled_score(problem, sp)
    assert fast is not None
    for u in (sp.start_gains(), sp.bounds[0], sp.bounds[1] + 1.0):
        assert _same(fast.score(u)[0], problem.evaluate(*sp.split(u)))


def test_tasks_beyond_position_tasks_take_the_python_path(tmp_path: Path) -> None:
    path = tmp_path / "pose.toml"
    path.write_text("""
name = "kuka-line-and-tool-frame"
robot = "kuka_lwr4"
n_steps = 40
[[tasks]]
name = "line"
type = "tracking"
point = "ee"
reference = "kuka-ee"
[[tasks]]
name = "frame"
type = "orientation"
point = "ee"
[cost]
tasks = ["line", "frame"]
""", encoding="utf-8")
    problem = build_problem(load_scenario(path))
    sp = SearchSpace.of(problem)
    assert compiled_score(problem, sp) is None
    scorer = Scorer.of(problem, sp)
    x = np.zeros(sp.n)
    x[sp.n_priorities:] = sp.start_gains()
    assert scorer.compiled is None and _same(scorer(x), problem.evaluate(*sp.split(x)))


@pytest.mark.parametrize(("name", "budget", "smooth"), [
    ("kuka-balanced-ee-teach", 5, True), ("kuka-balanced-ee-teach", CHUNK + 7, False),
    ("kuka-balanced-ee-teach", 400, True), ("kuka-constrained-ee", 400, False), ("nao-tolerance-left", 300, False)])
@pytest.mark.parametrize("mirrored", [False, True])
def test_a_compiled_run_is_minimize_with_a_python_fg(name: str, budget: int, smooth: bool, mirrored: bool) -> None:
    problem = _problem(name, True)
    sp = SearchSpace.of(problem)
    fast = compiled_score(problem, sp)
    assert fast is not None
    lo, hi = sp.bounds
    # a random start for the unconstrained problem; equal priorities (feasible) for the constrained ones
    x0 = sp.join(np.zeros(sp.n_priorities)) if problem.n_constraints else np.random.default_rng(1).uniform(lo, hi)
    sigma0 = sp.sigma0(1.5)
    power = SMOOTH_POWER if smooth else 0.0
    seen: list[tuple[np.ndarray, Evaluation]] = []

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        ev = problem.evaluate(*sp.split(x))
        seen.append((x.copy(), ev))
        return (search_cost(problem, ev, SMOOTH_POWER) if smooth else ev.cost), ev.g

    options = {"mirrored": mirrored}
    want = minimize(None, x0, sigma0, bounds=(lo, hi), max_evals=budget, seed=11, fg=fg, options=options)
    start, f0 = fast.score(x0, power)
    assert start.feasible
    chunks: list[int] = []
    got = run_member(fast, x0, f0, sigma0, (lo, hi), budget, 11, power, options,
                     on_chunk=lambda evs: chunks.append(len(evs)), g0=start.g)
    assert _same(start, seen[0][1])
    assert np.array_equal(got.result.x, want.x) and got.result.f == want.f and got.result.sigma == want.sigma
    assert got.result.stop == want.stop and got.result.history == want.history
    assert (got.result.evaluations, got.result.iterations) == (want.evaluations, want.iterations)
    assert np.array_equal(got.result.violations, want.violations)
    assert len(got.rollouts) == len(seen) - 1 == sum(chunks) and max(chunks) <= CHUNK
    for (x, ev), (y, py) in zip(got.rollouts, seen[1:], strict=True):
        assert np.array_equal(x, y) and _same(ev, py)
    if problem.n_constraints and budget > 100:  # infeasible offspring were told as such on the way
        assert any(not ev.feasible for _, ev in got.rollouts)


def _compiled(name: str) -> tuple[SearchSpace, CompiledScore, np.ndarray, np.ndarray]:
    problem = _problem(name)
    sp = SearchSpace.of(problem)
    fast = compiled_score(problem, sp)
    assert fast is not None
    return sp, fast, *sp.bounds


def test_a_compiled_run_refuses_an_infeasible_start_and_a_start_outside_the_box() -> None:
    sp, fast, lo, hi = _compiled("kuka-constrained-ee")
    for g0 in (None, np.array([0.01]), np.array([-0.01, -0.01])):
        with pytest.raises(InputError, match="must satisfy the 1 A-level constraints"):
            run_member(fast, lo.copy(), 1.0, sp.sigma0(1.0), (lo, hi), 3, 0, 0.0, g0=g0)
    sp, fast, lo, hi = _compiled("kuka-balanced-ee-teach")
    with pytest.raises(InputError, match="inside the box"):
        run_member(fast, hi + 1.0, 1.0, sp.sigma0(1.0), (lo, hi), 3, 0, 0.0)
    for budget in (0, -1, 2.5, True):
        with pytest.raises(InputError, match="max_evals must be an integer >= 1"):
            run_member(fast, lo.copy(), 1.0, sp.sigma0(1.0), (lo, hi), budget, 0, 0.0)  # type: ignore[arg-type]


def test_a_bad_candidate_is_refused_on_both_paths() -> None:
    problem = _problem("kuka-balanced-ee-teach")
    sp = SearchSpace.of(problem)
    compiled = Scorer.of(problem, sp)
    python = Scorer(problem, sp, None)
    assert compiled.compiled is not None
    good = np.zeros(sp.n)
    nan = good.copy()
    nan[0] = np.nan
    for bad in (good[:-1], np.zeros(0), nan):
        for scorer in (compiled, python):
            with pytest.raises(InputError):
                scorer(bad)
    with pytest.raises(InputError, match=f"must be {sp.n} finite numbers"):
        compiled(good[:-1])


@pytest.mark.parametrize(("name", "method"), [("kuka-constrained-ee", "restarts"), ("kuka-constrained-elbow",
                                                                                     "restarts"),
                                              ("panda-constrained-ee", "portfolio")])
def test_constrained_searches_learn_the_same_with_and_without_the_compiled_path(
        name: str, method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # kuka-constrained-elbow and panda-constrained-ee start infeasible (minimize's feasibility phase first)
    problem = _problem(name, True, **{"optimizer.method": method, "optimizer.max_evals": 400})
    results, costs = [], []
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setattr(Scorer, "of", staticmethod(lambda p, s: Scorer(p, s, None)))
        seen: list[float] = []
        results.append(learn(problem, seed=2, threads=2, observe=lambda ev, seen=seen: seen.append(ev.cost)))
        costs.append(seen)
    fast, slow = results
    assert costs[0] == costs[1] and len(costs[0]) == 400
    assert np.array_equal(fast.params, slow.params) and fast.evaluation.cost == slow.evaluation.cost
    assert fast.history == slow.history and fast.stop["runs"] == slow.stop["runs"]


@pytest.mark.parametrize(("name", "space"), [("kuka-balanced-ee-teach", False), ("nao-balanced", True)])
def test_the_portfolio_learns_the_same_with_and_without_the_compiled_path(name: str, space: bool,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    problem = _problem(name, space, **{"optimizer.method": "portfolio", "optimizer.max_evals": 300})
    costs: dict[str, list[float]] = {"compiled": [], "python": []}
    fast = learn(problem, seed=3, threads=2, observe=lambda ev: costs["compiled"].append(ev.cost))

    def python_only(problem: Problem, space: SearchSpace) -> Scorer:
        return Scorer(problem, space, None)

    monkeypatch.setattr(portfolio_module.Scorer, "of", staticmethod(python_only))
    slow = learn(problem, seed=3, threads=2, observe=lambda ev: costs["python"].append(ev.cost))
    assert costs["compiled"] == costs["python"] and len(costs["python"]) == 300
    assert np.array_equal(fast.params, slow.params) and np.array_equal(fast.gains, slow.gains)
    assert fast.evaluation.cost == slow.evaluation.cost and fast.history == slow.history
    assert fast.stop["runs"] == slow.stop["runs"]


def test_a_projected_damping_scores_as_in_python_and_changes_the_score() -> None:
    problem = _problem("kuka-balanced-ee-teach", **{"controller.projected_damping": 0.02})
    plain = _problem("kuka-balanced-ee-teach", **{"controller.projected_damping": 0.01})  # λ_p = λ
    assert problem.plan.projected_damping == 0.02
    sp = SearchSpace.of(problem)
    fast = compiled_score(problem, sp)
    assert fast is not None
    work = fast.work()
    lo, hi = sp.bounds
    rng = np.random.default_rng(3)
    moved = 0
    for _ in range(6):
        x = rng.uniform(lo, hi)
        want = problem.evaluate(*sp.split(x))
        assert _same(fast.score(x, 0.0, work)[0], want)
        moved += want.cost != plain.evaluate(*sp.split(x)).cost
    assert moved == 6
