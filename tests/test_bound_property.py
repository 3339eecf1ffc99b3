"""Bounds that are bounds: over randomised scenarios (robots, paths, aggregates, constraints), the lower bound is
never above the learned result, the oracle or any strict hierarchy, and the oracle never above the learned result."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from softprio.control import StrictHierarchy
from softprio.rollout import RolloutPlan
from softprio.runs.run import run_scenario
from softprio.scenarios import parse_scenario
from softprio.scenarios.problem import build_problem

KUKA_EE = np.array([-0.683, 0.0, 0.179])
KUKA_ELBOW = np.array([-0.257, 0.0, 0.616])


def _kuka_tracking(rng: np.random.Generator, aggregate: str, constrained: bool) -> dict:
    def path(start: np.ndarray) -> list[list[float]]:
        return [list(start + rng.normal(0, 0.03, 3)), list(start + rng.normal(0, 0.08, 3)),
                list(start + rng.normal(0, 0.08, 3))]

    data = {"name": "random-kuka", "robot": "kuka_lwr4", "n_steps": 40, "dt": 0.02, "seed": int(rng.integers(99)),
            "tasks": [{"name": "ee", "point": "ee", "type": "tracking", "waypoints": path(KUKA_EE)},
                      {"name": "elbow", "point": "elbow", "type": "tracking", "waypoints": path(KUKA_ELBOW)}],
            "cost": {"tasks": ["ee", "elbow"], "aggregate": aggregate,
                     "weights": [float(rng.uniform(0.5, 2)), float(rng.uniform(0.5, 2))]},
            "optimizer": {"max_evals": 40}}
    if constrained:
        data["constraints"] = [{"type": "max_error", "task": "ee", "max": 5.0}]
    return data


def _nao_reaching(rng: np.random.Generator, aggregate: str, constrained: bool) -> dict:
    left = [0.15 + rng.uniform(-0.05, 0.08), 0.15 + rng.uniform(-0.05, 0.05), 0.15 + rng.uniform(-0.05, 0.1)]
    right = [0.15 + rng.uniform(-0.05, 0.08), -0.15 + rng.uniform(-0.05, 0.05), 0.15 + rng.uniform(-0.05, 0.1)]
    data = {"name": "random-nao", "robot": "nao_two_arms", "n_steps": 40, "seed": int(rng.integers(99)),
            "tasks": [{"name": "left", "point": "left_hand", "type": "reaching", "target": left},
                      {"name": "right", "point": "right_hand", "type": "reaching", "target": right,
                       "tolerance": 0.01 if constrained else 0.0}],
            "cost": {"tasks": ["left", "right"], "aggregate": aggregate}, "optimizer": {"max_evals": 40}}
    return data


CASES = [(make, aggregate, constrained, seed)
         for (make, aggregate, constrained), seed in zip(
             itertools.product((_kuka_tracking, _nao_reaching), ("sum", "balanced"), (False, True)), range(8),
             strict=True)]


@pytest.mark.parametrize(("make", "aggregate", "constrained", "seed"), CASES,
                         ids=[f"{m.__name__}-{a}-{'c' if c else 'u'}" for m, a, c, _ in CASES])
def test_bound_below_oracle_below_learned_and_below_every_strict_hierarchy(tmp_path: Path, make, aggregate: str,
                                                                           constrained: bool, seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    scenario = parse_scenario(make(rng, aggregate, constrained))
    record = run_scenario(scenario, tmp_path / "out", figures=False, oracle=True)
    bound = record["lower_bound"]["cost"]
    tol = 1e-12 * max(1.0, abs(record["cost"]))
    assert bound <= record["cost"] + tol
    if record["oracle"] is not None:
        assert bound <= record["oracle"]["cost"] + tol
        if record["feasible"]:
            assert record["oracle"]["cost"] <= record["cost"] + tol
    problem = build_problem(scenario)
    c = scenario.controller
    for order in itertools.permutations(range(len(problem.tasks))):
        ctl = StrictHierarchy(order=order, form=c.form, damping=c.damping, max_joint_speed=c.speed_bound)
        plan = RolloutPlan(problem.robot, problem.tasks, ctl, problem.q0, scenario.dt, scenario.n_steps,
                           problem.plan.profile)
        r = plan.run()
        ev = problem.evaluate_outputs(r.q, r.points, r.errors, r.angle_errors)
        if record["lower_bound"]["kind"] == "per-step" or ev.feasible:  # the reaching bound keeps the constraints
            assert bound <= ev.cost + tol, (order, bound, ev.cost)


def test_the_run_line_compares_with_ttc_the_bound_and_the_oracle() -> None:
    from softprio.cli import comparison_line

    record = {"cost": 0.05, "baseline": {"cost": 0.04, "order": ["elbow", "ee"]},
              "lower_bound": {"cost": 0.03, "kind": "per-step"}, "oracle": {"cost": 0.025}}
    line = comparison_line(record)
    assert line == ("  compared: learned 0.05; TTC 0.04 (elbow > ee; learned/TTC 1.25); bound 0.03 (per-step); "
                    "oracle 0.025 (learned/oracle 2)")
    bare = comparison_line({"cost": 0.05, "baseline": {"cost": 0.0, "order": ["a"]}, "oracle": None})
    assert bare == "  compared: learned 0.05; TTC 0; bound not computed"


def test_a_local_optimiser_that_misses_every_optimum_cannot_lift_the_bound_above_a_rollout(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The UR5 case of the issue (a bound of 0.21 above a learned 0.12): an optimiser stuck at its start. Here one
    that never moves; the rollouts given as candidates cap the bound all the same."""
    from types import SimpleNamespace

    from softprio.scenarios import bounds, load_scenario
    from softprio.scenarios.learn import learn, ttc_baseline

    problem = build_problem(load_scenario("kuka-balanced-ee-teach"))
    learned = learn(problem, max_evals=30)
    baseline = ttc_baseline(problem)

    def stuck(fun, x0, **kw):  # type: ignore[no-untyped-def]
        return SimpleNamespace(x=np.asarray(x0, dtype=float), fun=fun(x0)[0])

    monkeypatch.setattr(bounds, "scipy_minimize", stuck)
    far = np.tile(problem.q0 + 0.8, (problem.plan.n_steps + 1, 1))  # a hint far from every reference
    uncapped = bounds.lower_bound(problem, far)
    capped = bounds.lower_bound(problem, far, [learned.rollout.q, *baseline.all_q])
    assert uncapped is not None and capped is not None
    assert uncapped.cost > learned.evaluation.cost  # what the issue saw: a "bound" above the result
    assert capped.cost <= min(learned.evaluation.cost, baseline.evaluation.cost) + 1e-12


def test_a_start_far_from_the_reference_is_one_warning_in_the_log(tmp_path: Path) -> None:
    import warnings as _w

    from softprio.errors import StartConfigurationWarning

    start = KUKA_EE + np.array([0.0, 0.02, 0.0])  # the reference begins 2 cm beside where the end effector is
    data = {"name": "far", "robot": "kuka_lwr4", "n_steps": 20,
            "tasks": [{"name": "ee", "point": "ee", "type": "tracking",
                       "waypoints": [list(start), list(start + np.array([0.0, 0.0, 0.05]))]}],
            "cost": {"tasks": ["ee"]}, "optimizer": {"max_evals": 5}}
    with _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always")
        run_scenario(parse_scenario(data), tmp_path / "out", figures=False, bound=False)
    mine = [w for w in caught if issubclass(w.category, StartConfigurationWarning)]
    assert len(mine) == 1 and "task 'ee': its point starts 20.0 mm from its reference's first sample" in str(
        mine[0].message)
    assert "its point starts 20.0 mm" in (tmp_path / "out" / "run.log").read_text()
