"""Learning that pays off: learned gains, coarse-to-fine profiles, a start on the references, never worse than a
strict hierarchy, and the thesis's setting kept beside the default."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from softprio.errors import ConfigError, InputError, StartConfigurationWarning
from softprio.priorities import PriorityProfile
from softprio.scenarios import build_problem, learn, load_scenario, scenario_names
from softprio.scenarios.learn import best_strict, deployed_problem, resolution_stages
from softprio.scenarios.overrides import apply_overrides, thesis_setting
from softprio.scenarios.space import GAIN_SIGMA0, SearchSpace, gain_box


def _quiet_problem(name: str, **overrides: object):  # type: ignore[no-untyped-def]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_problem(apply_overrides(load_scenario(name), dict(overrides)))


def test_gains_given_per_call_equal_tasks_built_with_them_in_both_kernels_and_the_reference() -> None:
    problem = _quiet_problem("kuka-ttc-ee")
    gains = np.array([37.0, 2.5])
    params = np.linspace(-3, 3, problem.plan.n_params)
    rebuilt = problem.deployed(gains)
    assert np.array_equal(rebuilt.plan.gains, gains)
    a = problem.plan.run(params, gains=gains)
    b = rebuilt.plan.run(params)
    assert np.array_equal(a.q, b.q)
    ref = problem.plan.run(params, gains=gains, implementation="numpy")
    assert np.array_equal(ref.q, rebuilt.plan.run(params, implementation="numpy").q)
    assert np.max(np.abs(ref.q - a.q)) < 1e-5  # the two implementations, 200 steps through a near-singular stretch
    assert np.max(np.abs(problem.plan.run(params).q - a.q)) > 1e-4  # the gains do change the motion
    import dataclasses

    from softprio.control import OTC
    from softprio.rollout import RolloutPlan
    from softprio.tasks import PostureTask

    def general(task_gains: list[float]) -> RolloutPlan:
        tasks = [dataclasses.replace(problem.tasks[0], gain=task_gains[0]),
                 PostureTask(name="rest", gain=task_gains[1])]
        return RolloutPlan(problem.robot, tasks, OTC(), problem.q0, 0.01, 200, problem.plan.profile)

    plan = general([10.0, 10.0])
    assert plan.general
    g = plan.run(params, gains=gains)
    assert np.array_equal(g.q, general(list(gains)).run(params).q)
    g_ref = plan.run(params, gains=gains, implementation="numpy")
    assert np.array_equal(g_ref.q, general(list(gains)).run(params, implementation="numpy").q)
    with pytest.raises(InputError, match=r"gain·dt < 2"):
        problem.plan.run(params, gains=np.array([250.0, 1.0]))
    with pytest.raises(InputError, match="gains must be 2 finite numbers"):
        problem.plan.run(params, gains=np.array([1.0]))


def test_search_space_maps_log_gains_inside_the_stable_box() -> None:
    problem = _quiet_problem("kuka-ttc-ee")
    space = SearchSpace.of(problem)
    assert (space.gain_low, space.gain_high) == gain_box(0.01, None) == (1.0, 50.0)
    assert space.n == problem.plan.n_params + 2
    lo, hi = space.bounds
    assert np.allclose(hi[-2:], np.log(50.0)) and np.allclose(lo[-2:], 0.0)
    x = space.join(np.zeros(problem.plan.n_params))
    params, gains = space.split(x)
    assert params is not None and np.allclose(gains, 10.0)
    assert np.all(space.sigma0(3.0)[-2:] == GAIN_SIGMA0)
    _, clipped = space.split(np.concatenate([params, [10.0, -10.0]]))
    assert np.allclose(clipped, [50.0, 1.0])
    fixed = SearchSpace.of(thesis_setting_problem := _quiet_problem("kuka-ttc-ee", **{"learning.gains": False}))
    assert fixed.n == thesis_setting_problem.plan.n_params
    assert np.allclose(fixed.split(np.zeros(fixed.n))[1], 10.0)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("learning.gain_range", [1.0, 250.0], r"learning\.gain_range: the top gain 250 1/s × dt 0\.01 s = 2\.5 >= 2"),
    ("learning.gain_range", [5.0, 5.0], r"low < high"),
    ("learning.gain_range", [0.0, 5.0], r"greater than 0"),
    ("learning.refine", 9, r"learning\.refine"),
    ("learning.gains", "yes", r"learning\.gains"),
])
def test_bad_learning_settings_get_one_line(key: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        apply_overrides(load_scenario("kuka-ttc-ee"), {key: value})


def test_resolution_stages_and_refined_parameters() -> None:
    assert resolution_stages(5, 2) == [5, 10, 20]
    assert resolution_stages(5, 0) == [5]
    assert resolution_stages(30, 3) == [30, 50]
    times = np.linspace(0, 2.0, 200, endpoint=False)
    coarse, fine = PriorityProfile(2, 1), PriorityProfile(2, 5)
    up = coarse.refined(np.array([2.0, -1.5]), fine, times, 2.0)  # a constant: exactly representable
    assert np.allclose(fine.alpha(up, times, 2.0), coarse.alpha(np.array([2.0, -1.5]), times, 2.0), atol=1e-9)
    five, ten = PriorityProfile(2, 5), PriorityProfile(2, 10)
    p = np.array([3.0, -2.0, 0.5, 4.0, -4.0, -1.0, 2.0, 0.0, -3.0, 1.0])
    gap = np.abs(ten.alpha(five.refined(p, ten, times, 2.0), times, 2.0) - five.alpha(p, times, 2.0)).max()
    assert gap < 0.05
    with pytest.raises(InputError, match="keeps the tasks"):
        five.refined(p, PriorityProfile(3, 10), times, 2.0)


def test_learning_ends_on_the_finest_profile_and_the_run_folder_replays_it(tmp_path: Path) -> None:
    from softprio.deploy import LearnedController
    from softprio.runs.run import run_scenario

    sc = apply_overrides(load_scenario("nao-balanced"), {"optimizer.max_evals": 120, "learning.strict_fallback": False})
    problem = build_problem(sc)
    result = learn(problem)
    assert result.stop["resolutions"] == [5, 10, 20]
    assert result.n_rbf in (5, 10, 20) and result.params.size == 2 * result.n_rbf
    assert result.evaluations == 120
    record = run_scenario(sc, tmp_path / "run", figures=False, bound=False)
    assert record["learned_gains"] and set(record["gains"]) == {"left", "right"}
    ctl = LearnedController.load(tmp_path / "run")
    data = np.load(tmp_path / "run" / "trajectory.npz")
    q = data["q"][0].copy()
    for k in range(5):
        q = q + sc.dt * ctl.step(q, k * sc.dt)
        assert np.max(np.abs(q - data["q"][k + 1])) < 1e-9


def test_every_builtin_result_is_at_least_as_good_as_every_strict_hierarchy() -> None:
    """The strict fallback: at a small budget the learned priorities often lose to a strict order, and the result
    must then be that order (exactly: its rollout, not a one-hot approximation)."""
    fell_back = 0
    for name in scenario_names():
        problem = _quiet_problem(name, **{"optimizer.max_evals": 150})
        result = learn(problem)
        space = SearchSpace.of(problem)
        best = best_strict(problem, [result.gains, space.nominal_gains])
        assert best is not None
        if best.evaluation.feasible:
            assert result.feasible, name
            assert result.evaluation.cost <= best.evaluation.cost, name
        if result.order is not None:
            fell_back += 1
            assert result.params.size == 0
            deployed = deployed_problem(problem, result)
            assert np.array_equal(deployed.plan.run().q, result.rollout.q), name
    assert fell_back >= 1


def test_the_thesis_setting_learns_the_priorities_alone(tmp_path: Path) -> None:
    problem = build_problem(thesis_setting(load_scenario("kuka-ttc-elbow")))
    result = learn(problem, max_evals=100)
    assert np.all(result.gains == 10.0) and result.order is None and result.params.size == 10
    assert result.stop["resolutions"] == [5]


def test_q0_reference_starts_every_tracking_point_on_its_reference() -> None:
    problem = _quiet_problem("kuka-ttc-ee", q0="reference")
    lo, hi = problem.robot.joint_limits.T
    assert np.all(problem.q0 >= lo) and np.all(problem.q0 <= hi)
    for task in problem.tasks:
        assert np.linalg.norm(problem.robot.position(task.point, problem.q0) - task.reference[0]) < 1e-6
    default = _quiet_problem("kuka-ttc-ee")
    assert np.max(np.abs(problem.q0 - default.q0)) < 0.1  # the nearest such start, not any one


def test_q0_reference_warns_when_the_starts_are_out_of_reach_and_needs_a_tracking_task() -> None:
    far = {"tasks.ee.waypoints": [[3.0, 0.0, 0.5], [3.0, 0.1, 0.5]], "tasks.ee.reference": None,
           "q0": "reference"}
    sc = load_scenario("kuka-ttc-ee")
    data = sc.model_dump(exclude_unset=True)
    data["q0"] = "reference"
    data["tasks"][0].pop("reference")
    data["tasks"][0]["waypoints"] = far["tasks.ee.waypoints"]
    from softprio.scenarios import parse_scenario

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_problem(parse_scenario(data))
    said = [str(w.message) for w in caught if w.category is StartConfigurationWarning]
    assert any(m.startswith('q0 = "reference": the point of task \'ee\' stays') for m in said), said
    with pytest.raises(ConfigError, match=r'q0 = "reference" needs a tracking task'):
        build_problem(apply_overrides(load_scenario("nao-tolerance-left"), {"q0": "reference"}))
    with pytest.raises(ConfigError, match="q0"):
        apply_overrides(load_scenario("kuka-ttc-ee"), {"q0": "start"})


def test_far_start_warning_offers_the_reference_start() -> None:
    with pytest.warns(StartConfigurationWarning, match=r'q0 = "reference" starts on the references'):
        build_problem(apply_overrides(load_scenario("kuka-ttc-ee"), {"q0": [0.0, 0.7, 0.0, -1.2, 0.0, 0.6, 0.0]}))


def test_cli_run_thesis_flag_and_record(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softprio.cli import app

    res = CliRunner().invoke(app, ["run", "kuka-ttc-elbow", "--out", str(tmp_path / "t"), "--thesis", "--quiet",
                                   "--no-figures", "--no-bound", "--max-evals", "60"])
    assert res.exit_code == 0, res.output
    record = json.loads((tmp_path / "t" / "result.json").read_text())
    assert record["gains"] == {"ee": 10.0, "elbow": 10.0} and not record["learned_gains"]
    assert record["controller"] == "learned priorities"
    assert record["spec"]["learning"] == {"gains": False, "refine": 0, "strict_fallback": False}


def test_a_budget_smaller_than_the_stages_learns_on_fewer_stages() -> None:
    problem = _quiet_problem("kuka-ttc-ee")
    for budget in (1, 2, 3):
        result = learn(problem, max_evals=budget)
        assert result.evaluations == budget and len(result.stop["resolutions"]) == min(budget, 3)


def test_from_result_runs_what_learn_returned() -> None:
    from softprio.deploy import LearnedController

    for name, evals in (("kuka-ttc-elbow", 1500), ("nao-balanced", 200)):
        problem = _quiet_problem(name)
        result = learn(problem, max_evals=evals)
        ctrl = LearnedController.from_result(problem, result)
        r = result.rollout
        for k in range(0, problem.plan.n_steps, 20):
            np.testing.assert_allclose(ctrl.step(r.q[k], r.times[k]), r.qdot[k], rtol=0, atol=1e-9)
    with pytest.raises(InputError, match="what learn"):
        LearnedController.from_result(problem, None)
