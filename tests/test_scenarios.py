"""Scenario files, the learner, the built-in scenarios' results and the command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError
from softprio.runs.run import run_scenario
from softprio.scenarios import (
    build_problem,
    builtin_scenario,
    learn,
    load_scenario_file,
    parse_scenario,
    scenario_names,
    ttc_baseline,
)

DATA = Path(__file__).parent / "data"

MINIMAL = {
    "name": "tiny",
    "robot": "nao_two_arms",
    "n_steps": 50,
    "tasks": [
        {"name": "left", "point": "left_hand", "type": "reaching", "target": [0.2, 0.15, 0.15]},
        {"name": "right", "point": "right_hand", "type": "reaching", "target": [0.2, -0.15, 0.15]},
    ],
    "cost": {"tasks": ["left", "right"], "aggregate": "balanced"},
    "optimizer": {"max_evals": 60},
}


def with_changes(**changes: object) -> dict:
    data = json.loads(json.dumps(MINIMAL))
    data.update(changes)
    return data


def test_builtin_scenarios_have_the_fixed_names_and_validate() -> None:
    assert scenario_names() == [
        "kuka-ttc-elbow", "kuka-ttc-ee", "kuka-balanced-elbow-teach", "kuka-balanced-ee-teach",
        "kuka-constrained-elbow", "kuka-constrained-ee", "nao-ttc-left", "nao-ttc-right", "nao-balanced",
        "nao-tolerance-left", "nao-tolerance-right", "panda-balanced", "panda-constrained-ee",
    ]  # fmt: skip
    for name in scenario_names():
        sc = builtin_scenario(name)
        assert sc.name == name and (sc.thesis.errors or sc.robot == "panda")


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (with_changes(robto="kuka_lwr4"), r"scenario: unknown key 'robto'; did you mean 'robot'\?"),
        (with_changes(cost={"tasks": ["left"], "agregate": "sum"}),
         r"cost: unknown key 'agregate'; did you mean 'aggregate'"),
        ({k: v for k, v in MINIMAL.items() if k != "cost"}, r"cost: missing required field"),
        (with_changes(dt=-0.1), r"dt: Input should be greater than 0"),
        (with_changes(robot="pnada"), r"robot: unknown built-in robot 'pnada'.*did you mean 'panda'\?"),
        (with_changes(cost={"tasks": ["lefft"]}), r"cost\.tasks: unknown task 'lefft'.*did you mean 'left'\?"),
        (with_changes(tasks=[{"name": "a", "point": "ee", "type": "tracking"}]),
         r"tracking task 'a' needs one of 'reference' or 'waypoints', or teaching"),
        (with_changes(tasks=[{"name": "a", "point": "ee", "type": "reaching"}]),
         r"reaching task 'a' needs a 'target'"),
        (with_changes(constraints=[{"type": "tolerance", "task": "left"}]),
         r"give 'radius' or a tolerance on task 'left'"),
        (with_changes(constraints=[{"type": "feature_point", "task": "left"}]),
         r"a feature_point needs task 'left' to have 'teaching'"),
        (with_changes(controller={"type": "otc", "order": ["left", "right"]}), r"'order' is for a strict hierarchy"),
        (with_changes(controller={"type": "soft", "form": "thesis"}), r"the soft weighted sum has no projection"),
        (with_changes(controller={"projected_damping": -0.02}),
         r"controller\.projected_damping: Input should be greater"),
        (with_changes(constraints=[{"type": "tolerance", "task": "left", "radius": 0.1, "center": [0, 0, 0]}]),
         r"a 'tolerance' constraint does not use \['center'\]"),
        (with_changes(thesis={"errors": {"lft": 0.1}}), r"thesis\.errors: unknown task 'lft'"),
        (with_changes(priorities={"shift": float("nan")}), r"priorities\.shift: Input should be a finite number"),
        (with_changes(tasks=[{"name": "a", "point": "ee", "type": "tracking", "waypoints": [[0, 0, 0], [1, 0, 0]],
                              "arrival": 0.5}], cost={"tasks": ["a"]}), r"'arrival' is for reaching tasks"),
    ],
)
def test_invalid_scenarios_name_the_field(data: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_scenario(data)


def test_scenario_file_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_scenario_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n", encoding="utf-8")
    with pytest.raises(ConfigError, match="is not valid TOML"):
        load_scenario_file(bad)


def test_unknown_point_in_a_scenario_is_reported() -> None:
    data = with_changes(tasks=[{"name": "a", "point": "left_hnd", "type": "reaching", "target": [0, 0, 0.3]}],
                        cost={"tasks": ["a"]})
    with pytest.raises(Exception, match=r"unknown point 'left_hnd'.*did you mean 'left_hand'"):
        build_problem(parse_scenario(data))


def test_learning_is_seeded_and_improves_on_the_start() -> None:
    problem = build_problem(parse_scenario(MINIMAL))
    start = problem.evaluate(np.zeros(problem.plan.n_params)).cost
    a, b = learn(problem, seed=5), learn(problem, seed=5)
    assert np.array_equal(a.params, b.params) and a.evaluation.cost == b.evaluation.cost
    assert a.evaluation.cost <= start
    assert a.evaluations <= 60
    assert a.history == sorted(a.history, key=lambda h: h[0])


def test_tracking_tasks_from_waypoints_and_files(tmp_path: Path) -> None:
    data = {
        "name": "custom", "robot": "kuka_lwr4", "n_steps": 60,
        "tasks": [
            {"name": "ee", "point": "ee", "type": "tracking", "reference": str(DATA / "custom_tracking.csv")},
            {"name": "elbow", "point": "elbow", "type": "tracking",
             "waypoints": [[-0.257, 0.0, 0.616], [-0.25, -0.05, 0.62]]},
        ],
        "cost": {"tasks": ["ee", "elbow"]}, "optimizer": {"max_evals": 30},
    }  # fmt: skip
    problem = build_problem(parse_scenario(data))
    ref = problem.plan.references
    np.testing.assert_allclose(ref[0, 0], [-0.683, 0.0, 0.179])
    np.testing.assert_allclose(ref[0, -1], [-0.60, 0.10, 0.16])
    np.testing.assert_allclose(ref[1, -1], [-0.25, -0.05, 0.62])
    record = run_scenario(parse_scenario(data), tmp_path / "custom", figures=False, bound=False)
    assert set(record["errors"]) == {"ee", "elbow"}


def test_contradicting_constraints_end_infeasible_within_budget(tmp_path: Path) -> None:
    out = tmp_path / "contra"
    proc = subprocess.run(
        [sys.executable, "-m", "softprio.cli", "run", str(DATA / "contradicting.toml"), "--out", str(out), "--quiet",
         "--no-figures"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stderr  # an infeasible result exits 1
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "INFEASIBLE" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    assert result["feasible"] is False
    assert result["evaluations"] <= 200
    violated = {c["name"] for c in result["constraints"] if not c["satisfied"]}
    assert any(name.startswith("pass_through(left") for name in violated)
    assert all(c["value"] > 0 for c in result["constraints"] if not c["satisfied"])


def test_cli_reports_bad_input_in_one_line(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "run", "kuka-ttc-elbw", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "unknown scenario 'kuka-ttc-elbw'" in proc.stderr and "did you mean 'kuka-ttc-elbow'" in proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nrobot = "nao_two_arms"\n', encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "run", str(bad), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "tasks: missing required field" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) <= 3


def test_ttc_baseline_is_the_best_strict_order() -> None:
    problem = build_problem(parse_scenario(MINIMAL))
    base = ttc_baseline(problem)
    assert set(base.order) == {"left", "right"}
    assert base.evaluation.feasible


# -- the built-in scenarios' results, as result.json reports them --------------------------------------------


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    out = tmp_path_factory.mktemp("reproduce")
    return {name: run_scenario(builtin_scenario(name), out / name, figures=False, bound=False)
            for name in scenario_names()}


@pytest.mark.parametrize(
    ("name", "costed", "other"), [("kuka-ttc-elbow", "elbow", "ee"), ("kuka-ttc-ee", "ee", "elbow")]
)
def test_kuka_ttc_costed_error_is_at_most_5_percent_of_the_other(results, name: str, costed: str, other: str) -> None:
    errors = results[name]["errors"]
    assert errors[costed] <= 0.05 * errors[other]


@pytest.mark.parametrize(("name", "costed"), [("nao-ttc-left", "left"), ("nao-ttc-right", "right")])
def test_nao_ttc_costed_hand_within_5_mm(results, name: str, costed: str) -> None:
    assert results[name]["errors"][costed] <= 0.005


@pytest.mark.parametrize("name", ["kuka-balanced-elbow-teach", "kuka-balanced-ee-teach", "nao-balanced",
                                  "panda-balanced"])
def test_balanced_errors_are_equal_within_5_percent(results, name: str) -> None:
    a, b = results[name]["errors"].values()
    assert abs(a - b) <= 0.05 * max(a, b) or max(a, b) < 1e-3


@pytest.mark.parametrize(
    ("name", "b_task", "ttc_other"),
    [
        ("kuka-constrained-elbow", "ee", "kuka-ttc-elbow"),
        ("kuka-constrained-ee", "elbow", "kuka-ttc-ee"),
        ("nao-tolerance-left", "right", "nao-ttc-left"),
        ("nao-tolerance-right", "left", "nao-ttc-right"),
    ],
)
def test_constrained_scenarios_are_feasible_and_beat_the_other_ttc(results, name: str, b_task: str,
                                                                  ttc_other: str) -> None:
    r = results[name]
    assert r["feasible"] and r["constraints"] and all(c["satisfied"] for c in r["constraints"])
    assert r["errors"][b_task] < results[ttc_other]["errors"][b_task]


def test_result_json_schema(results) -> None:
    for r in results.values():
        assert isinstance(r["scenario"], str) and isinstance(r["cost"], float)
        assert isinstance(r["feasible"], bool) and isinstance(r["evaluations"], int) and isinstance(r["seed"], int)
        assert all(isinstance(v, float) for v in r["errors"].values())
        for c in r["constraints"]:
            assert set(c) == {"name", "value", "satisfied"}


def test_reproduce_writes_a_summary_beside_the_thesis_and_the_bounds(tmp_path: Path) -> None:
    from softprio.runs.reproduce import reproduce

    seen: list[str] = []
    summary = reproduce(tmp_path, names=["nao-ttc-left", "nao-balanced"], jobs=1, max_evals=100, figures=False,
                        on_done=lambda r: seen.append(r["scenario"]))
    assert seen == ["nao-ttc-left", "nao-balanced"]
    rows = {r["scenario"]: r for r in summary["scenarios"]}
    assert set(rows) == {"nao-ttc-left", "nao-balanced"}
    for r in rows.values():
        assert r["lower_bound"]["cost"] <= r["cost"] + 1e-9
        assert r["thesis_errors"] and r["baseline_errors"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert [r["scenario"] for r in on_disk["scenarios"]] == ["nao-ttc-left", "nao-balanced"]
    table = (tmp_path / "summary.md").read_text()
    assert "| nao-balanced | Result 9 |" in table and "left 0.1218, right 0.1218" in table
    assert (tmp_path / "nao-balanced" / "result.json").is_file()
    with np.load(tmp_path / "nao-balanced" / "trajectory.npz") as traj:
        assert traj["q"].shape == (251, 10) and traj["alpha"].shape == (250, 2)
    assert not (tmp_path / "plotly.min.js").exists()  # no figures, no reports


def test_the_reports_of_a_reproduction_share_one_plotly_js(tmp_path: Path) -> None:
    from softprio.runs.reproduce import reproduce

    reproduce(tmp_path, names=["nao-ttc-left"], jobs=1, max_evals=20)
    shared = tmp_path / "plotly.min.js"
    assert shared.stat().st_size > 1_000_000
    report = (tmp_path / "nao-ttc-left" / "report.html").read_text(encoding="utf-8")
    assert 'src="../plotly.min.js"' in report and len(report) < 1_000_000


def test_cli_lists_scenarios_and_robots() -> None:
    for args, expected in ((["list"], "kuka-constrained-elbow"), (["robots"], "LElbowRoll")):
        proc = subprocess.run([sys.executable, "-m", "softprio.cli", *args], capture_output=True, text=True,
                              timeout=120, env={**os.environ, "COLUMNS": "200"})
        assert proc.returncode == 0, proc.stderr
        assert expected in proc.stdout


def test_teaching_from_recorded_demonstration_files(tmp_path: Path) -> None:
    from softprio.demos import save, synthesize_demonstrations
    from softprio.robots import kuka_lwr4
    from softprio.scenarios.paths import builtin_path

    nominal = builtin_path("kuka-ee", kuka_lwr4(), 100)
    demos = synthesize_demonstrations(nominal, n_demos=3, seed=4, push=np.array([0.0, -0.04, 0.04]), bottleneck=0.5)
    save(demos, tmp_path / "demos.csv")
    (tmp_path / "taught.toml").write_text(
        """
name = "taught-from-file"
robot = "kuka_lwr4"
n_steps = 100
[optimizer]
max_evals = 150
[[tasks]]
name = "ee"
point = "ee"
type = "tracking"
reference = "kuka-ee"
[tasks.teaching]
source = "demos.csv"
[[tasks]]
name = "elbow"
point = "elbow"
type = "tracking"
reference = "kuka-elbow"
[[constraints]]
type = "feature_point"
task = "ee"
radius = 0.01
[cost]
tasks = ["elbow"]
""",
        encoding="utf-8",
    )
    scenario = load_scenario_file(tmp_path / "taught.toml")
    problem = build_problem(scenario)
    assert len(problem.teaching["ee"].demos) == 3
    np.testing.assert_allclose(problem.plan.references[0], problem.teaching["ee"].reference.mean)
    record = run_scenario(scenario, tmp_path / "out", figures=False, bound=False)
    assert record["constraints"][0]["name"].startswith("feature_point(ee")
    assert record["feasible"]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("t,x,y,z\n", r"need at least 2 finite rows"),
        ("t,x,y,z\n0,1,2,abc\n1,1,2,3\n", r"cannot be read"),
        ("t,x,y\n0,1,2\n1,1,2\n", r"missing columns \['z'\]"),
        ("t,x,y,z\n0,1,2,3\n0,1,2,3\n", r"times must be finite and strictly increasing"),
    ],
)
def test_bad_reference_files_raise_config_errors(tmp_path: Path, content: str, message: str) -> None:
    from softprio.scenarios.problem import load_path_file

    path = tmp_path / "ref.csv"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_path_file(path, 10)


def test_reference_files_are_resampled_by_time(tmp_path: Path) -> None:
    from softprio.scenarios.problem import load_path_file

    path = tmp_path / "ref.csv"
    path.write_text("t,x,y,z\n0,0,0,0\n3,3,0,0\n4,4,0,0\n", encoding="utf-8")
    np.testing.assert_allclose(load_path_file(path, 4)[:, 0], [0, 1, 2, 3, 4])


def test_a_numerically_failed_rollout_scores_as_the_worst(tmp_path: Path) -> None:
    problem = build_problem(parse_scenario(MINIMAL))
    run = problem.plan.run(np.zeros(problem.plan.n_params))
    points = run.points.copy()
    points[0, -1] = np.nan
    ev = problem.evaluate_outputs(run.q, points, run.errors)
    assert ev.cost == np.inf and not ev.feasible


def test_cli_refuses_an_output_path_that_is_a_file(tmp_path: Path) -> None:
    target = tmp_path / "afile"
    target.write_text("x", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "run", "nao-ttc-left", "--out", str(target),
                           "--max-evals", "5", "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "cannot use" in proc.stderr and "it is a file, not a folder" in proc.stderr


def test_panda_constrained_scenario_is_feasible_and_beats_its_ttc(results) -> None:
    r = results["panda-constrained-ee"]
    assert r["feasible"] and r["robot"] == "panda"
    # The elbow does better than under the fixed order that keeps the flange on top (its error there is ~6 m).
    assert r["errors"]["elbow"] < 0.5 * 6.0


# -- velocity jumps: what a robot would feel --------------------------------------------------------------------


def test_velocity_jumps_count_steps_against_each_joints_bound() -> None:
    from softprio.rollout.plan import RolloutResult

    qdot = np.zeros((6, 3))
    qdot[2:, 0] = [1.0, -1.0, 1.0, -1.0]  # joint 0 flips by 2 of its bound 2 (100 %), from step 1 on
    qdot[:, 2] = np.arange(6) * 100.0  # an unbounded joint: never counts
    r = RolloutResult(np.arange(7.0), np.zeros((7, 3)), qdot, np.zeros((1, 7, 3)), np.zeros((1, 7, 3)),
                      np.zeros((7, 1)), np.zeros((6, 1)), np.zeros((6, 1)), ("a",))
    assert r.velocity_jumps([2.0, 2.0, np.inf]) == (4, 1.0)
    assert r.velocity_jumps([20.0, 2.0, np.inf]) == (0, 0.1)  # 2 rad/s of 20 is below a quarter
    assert r.velocity_jumps([np.inf] * 3) == (0, 0.0)


def test_a_chattering_motion_is_measured_and_named_with_its_remedy(tmp_path: Path) -> None:
    """kuka-ttc-elbow under the strict hierarchy ee > elbow chatters at λ_p = λ = 0.01 (see test_rollout): result.json
    counts the jumps, run.log and the report name them and the remedy; with projected_damping = 0.02 (and the
    tasks' own gains) they are gone and so is the note."""
    from softprio.runs.run import chatter_hint
    from softprio.scenarios.overrides import apply_overrides

    strict = {"controller.type": "strict", "controller.order": ["ee", "elbow"], "controller.projected_damping": 0.01}
    sc = apply_overrides(builtin_scenario("kuka-ttc-elbow"), strict)
    record = run_scenario(sc, tmp_path / "shakes", bound=False)
    vj = record["velocity_jumps"]
    assert vj["steps"] == 199 and vj["fraction"] == 0.25
    assert vj["learned"]["jumps"] >= 40 and vj["baseline"]["jumps"] >= 40
    with np.load(tmp_path / "shakes" / "trajectory.npz") as traj:
        change = np.abs(np.diff(traj["qdot"], axis=0)).max(axis=1) / 2.0
    assert vj["learned"]["jumps"] == int((change > 0.25).sum())
    hint = chatter_hint(record)
    assert hint is not None and "projected_damping" in hint and f"at {vj['learned']['jumps']} of 199 steps" in hint
    assert f"note: {hint}" in (tmp_path / "shakes" / "run.log").read_text()
    assert "velocity jumps" in (tmp_path / "shakes" / "report.html").read_text()
    # learned gains can bring some chatter back (here 83 jumps with the gains learned, measured): fixed here
    calm = run_scenario(apply_overrides(sc, {"controller.projected_damping": 0.02, "learning.gains": False}),
                        tmp_path / "calm", figures=False, bound=False)
    assert calm["velocity_jumps"]["learned"]["jumps"] <= 3 and chatter_hint(calm) is None
    assert "note:" not in (tmp_path / "calm" / "run.log").read_text()
