"""Scenario files naming the user's own robot: URDF, xacro and DH tables, start configurations, the CLI."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, ModelError, StartConfigurationWarning
from softprio.scenarios import build_problem, build_robot, learn, load_scenario_file, parse_scenario, scenario_names
from softprio.scenarios.library import builtin_scenario_path

DATA = Path(__file__).parent / "data" / "urdf"
UR5E_DH = [[0.1625, 0.0, np.pi / 2], [0.0, -0.425, 0.0], [0.0, -0.3922, 0.0], [0.1333, 0.0, np.pi / 2],
           [0.0997, 0.0, -np.pi / 2], [0.0996, 0.0, 0.0]]
UR5E_LIMITS = [[-2 * np.pi, 2 * np.pi]] * 6


def scenario(robot: object, **extra: object) -> dict:
    return {
        "name": "mine", "robot": robot, "n_steps": 60,
        "tasks": [{"name": "tip", "point": "tip", "type": "tracking", "waypoints": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]}],
        "cost": {"tasks": ["tip"]}, "optimizer": {"max_evals": 20}, **extra,
    }


def _reach(point: str, target: list[float]) -> dict:
    return {"name": point, "point": point, "type": "reaching", "target": target}


def test_a_urdf_scenario_file_runs_with_paths_relative_to_it(tmp_path: Path) -> None:
    (tmp_path / "robots").mkdir()
    shutil.copy(DATA / "rail_arm.urdf", tmp_path / "robots" / "rail.urdf")
    (tmp_path / "mine.toml").write_text('''
name = "rail-reach"
n_steps = 80
[robot]
urdf = "robots/rail.urdf"
points = { tool = "tool", fore = { link = "fore", offset = [0.1, 0.0, 0.0] } }
[[tasks]]
name = "tool"
point = "tool"
type = "reaching"
target = [0.7, 0.1, 0.5]
[[tasks]]
name = "fore"
point = "fore"
type = "reaching"
target = [0.3, -0.2, 0.6]
[cost]
tasks = ["tool", "fore"]
aggregate = "balanced"
[optimizer]
max_evals = 40
''', encoding="utf-8")
    sc = load_scenario_file(tmp_path / "mine.toml")
    assert sc.robot_name == "rail"
    problem = build_problem(sc)
    assert problem.robot.joint_names[0] == "rail" and problem.robot.joint_types[0] == "prismatic"
    # The middle of each range; the continuous wrist roll (no limits) at 0.
    np.testing.assert_allclose(problem.q0, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(problem.plan.joint_speed_bounds, [0.5, 2.0, 2.0, 2.0, 2.0, 2.0])
    result = learn(problem, max_evals=40)
    assert result.evaluations <= 40 and np.isfinite(result.evaluation.cost)


def test_a_xacro_scenario_with_package_folders(tmp_path: Path) -> None:
    shutil.copytree(DATA / "pkg_arm", tmp_path / "pkg_arm")
    data = scenario({"urdf": "pkg_arm/urdf/arm.urdf.xacro", "points": {"tip": "tip"},
                     "packages": {"pkg_arm": "pkg_arm"}, "start": [0.1, 0.3, 0.4]})
    sc = parse_scenario(data, base_dir=tmp_path)
    robot, q0 = build_robot(sc)
    assert robot.joint_names == ["s1_joint", "s2_joint", "s3_joint"] and sc.robot_name == "arm"
    np.testing.assert_array_equal(q0, [0.1, 0.3, 0.4])


UR5E_NAMES = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
#: Limits with a bent elbow in the middle of its range.
UR5E_BENT = [[-np.pi, np.pi], [-np.pi, 0.0], [0.3, 2.8], [-np.pi, np.pi], [-np.pi, np.pi], [-np.pi, np.pi]]


def test_a_dh_table_scenario_starts_mid_range() -> None:
    spec = {"dh": UR5E_DH, "points": {"elbow": 3}, "joint_limits": UR5E_BENT, "name": "ur5e",
            "joint_names": UR5E_NAMES, "velocity_limits": [3.14] * 6}
    data = scenario(spec, tasks=[_reach("ee", [0.3, 0.3, 0.4]), _reach("elbow", [0.0, 0.3, 0.5])],
                    cost={"tasks": ["ee", "elbow"]})
    with warnings.catch_warnings():
        warnings.simplefilter("error", StartConfigurationWarning)
        problem = build_problem(parse_scenario(data))
    assert problem.robot.joint_names == UR5E_NAMES and problem.robot.name == "ur5e"
    np.testing.assert_allclose(problem.q0, [0, -np.pi / 2, 1.55, 0, 0, 0])
    np.testing.assert_array_equal(problem.robot.velocity_limits, [3.14] * 6)
    np.testing.assert_array_equal(problem.plan.joint_speed_bounds, [2.0] * 6)


def test_a_singular_start_warns_naming_the_point() -> None:
    # q = 0 is the UR arms' stretched-out pose (the middle of ±2π ranges): the wrist centre, at the end of the
    # forearm, can then move in two directions only.
    spec = {"dh": UR5E_DH, "joint_limits": [[-2 * np.pi, 2 * np.pi]] * 6, "points": {"wrist": 3}, "name": "ur5e"}
    tasks = [_reach("ee", [0.3, 0.3, 0.4]), _reach("wrist", [0.3, 0.2, 0.3])]
    sc = parse_scenario(scenario(spec, tasks=tasks, cost={"tasks": ["ee"]}))
    with pytest.warns(StartConfigurationWarning, match="point 'wrist' of robot 'ur5e' has rank 2, below its rank 3"):
        problem = build_problem(sc)
    np.testing.assert_array_equal(problem.q0, np.zeros(6))


@pytest.mark.parametrize(
    ("robot", "extra", "message"),
    [
        ({"urdf": "a.urdf", "dh": [[0, 0, 0]], "points": {"tip": "b"}}, {}, "exactly one of 'urdf'"),
        ({"points": {"tip": "b"}}, {}, "exactly one of 'urdf'"),
        ({"urdf": "a.urdf", "points": {"tip": 3}}, {}, "a URDF point names a link"),
        ({"urdf": "a.urdf", "points": {"tip": "b"}, "joint_limits": [[0, 1]]}, {}, "are for a DH table"),
        ({"dh": [[0, 0, 0]], "points": {"tip": "b"}}, {}, "a DH point is the number of leading rows"),
        ({"dh": [[0, 0, 0]], "points": {"tip": 2}}, {}, "use more rows than the table's 1"),
        ({"dh": [[0, 0, 0]], "points": {"tip": 1}, "root": "x"}, {}, "are for a URDF robot"),
        ({"dh": [[0, 0, 0]], "points": {"tip": 1}, "start": [0.0]}, {"q0": [0.0]}, "'q0' or 'robot.start'"),
        ({"dh": [[0, 0, 0]], "points": {"tip": 1}, "urfd": "x"}, {}, "unknown key 'urfd'; did you mean 'urdf'"),
    ],
)
def test_bad_robot_tables_name_the_field(robot: dict, extra: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_scenario(scenario(robot, **extra))


def test_bad_robot_files_and_starts(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"URDF file '.*nothere.urdf' does not exist"):
        build_robot(parse_scenario(scenario({"urdf": "nothere.urdf", "points": {"tip": "b"}}), base_dir=tmp_path))
    dh = {"dh": [[0, 0.3, 0], [0, 0.2, 0]], "points": {"tip": 2}, "joint_limits": [[-1, 1], [-1, 1]]}
    with pytest.raises(ConfigError, match=r"robot.start: outside the joint limits: q1 = 2 not in \[-1, 1\]"):
        build_robot(parse_scenario(scenario({**dh, "start": [0.0, 2.0]})))
    with pytest.raises(ConfigError, match=r"robot.start: q must have shape \(2,\)"):
        build_robot(parse_scenario(scenario({**dh, "start": [0.0]})))
    with pytest.raises(ConfigError, match=r"q0: outside the joint limits: q0 = -3 not in \[-1, 1\]"):
        build_robot(parse_scenario(scenario(dh, q0=[-3.0, 0.0])))
    bad_limits = {**dh, "joint_limits": [[1, -1], [-1, 1]]}
    message = r"robot \(DH table\): joint_limits need lower < upper; violated at joints \[0\]"
    with pytest.raises(ConfigError, match=message):
        build_robot(parse_scenario(scenario(bad_limits)))
    typo = scenario({**dh}, tasks=[{"name": "tip", "point": "tpi", "type": "reaching", "target": [0.1, 0.1, 0]}])
    with pytest.raises(ConfigError, match=r"tasks\[0\].point: unknown point 'tpi'.*did you mean 'tip'"):
        build_problem(parse_scenario(typo))


def _cli(*args: str, columns: int = 200) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "softprio.cli", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COLUMNS": str(columns)})


def test_cli_show_prints_the_builtin_toml() -> None:
    proc = _cli("show", "panda-balanced")
    assert proc.returncode == 0, proc.stderr
    assert tomllib.loads(proc.stdout) == tomllib.loads(builtin_scenario_path("panda-balanced").read_text())
    bad = _cli("show", "panda-balancd")
    assert bad.returncode == 2 and "did you mean 'panda-balanced'" in bad.stderr


def test_cli_list_fits_80_columns_with_whole_names() -> None:
    proc = _cli("list", columns=80)
    assert proc.returncode == 0, proc.stderr
    assert max(len(line) for line in proc.stdout.splitlines()) <= 80
    for name in scenario_names():
        assert f" {name} " in proc.stdout


def test_cli_robots_of_a_scenario_and_of_a_urdf(tmp_path: Path) -> None:
    proc = _cli("robots", str(DATA / "two_arm_torso.urdf"), columns=100)
    assert proc.returncode == 0, proc.stderr
    assert "torso_lift" in proc.stdout and "prismatic" in proc.stdout and "l_hand" in proc.stdout
    assert "leaf link 'head' left out" in proc.stdout  # floating joint
    toml = tmp_path / "s.toml"
    toml.write_text(builtin_scenario_path("panda-balanced").read_text(), encoding="utf-8")
    proc = _cli("robots", str(toml), columns=100)
    assert proc.returncode == 0, proc.stderr
    assert "panda_joint7" in proc.stdout and "ee          at q0: [+0.3069, -0.0000, +0.5903] m" in proc.stdout
    bad = _cli("robots", "README.md")
    assert bad.returncode == 2 and "expected a built-in robot" in bad.stderr and "a scenario (.toml)" in bad.stderr
    # a built-in by name; --point chooses a URDF's points; markup-like text is printed as it is
    proc = _cli("robots", "panda", columns=80)
    assert proc.returncode == 0 and "panda_joint7" in proc.stdout and "kuka" not in proc.stdout
    assert max(len(line) for line in proc.stdout.splitlines()) <= 80
    proc = _cli("robots", str(DATA / "two_arm_torso.urdf"), "--point", "chest=chest", "--point", "hand=l_hand")
    assert proc.returncode == 0 and "points chest, hand" in proc.stdout and "left out" not in proc.stdout
    nan = tmp_path / "nan.urdf"
    nan.write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous"><parent '
                   'link="a"/><child link="b"/><origin xyz="nan 0 0"/></joint></robot>', encoding="utf-8")
    bad = _cli("robots", str(nan))
    assert bad.returncode == 2 and "has non-finite numbers: [nan, 0.0, 0.0]" in bad.stdout + bad.stderr
