"""The run folder is a portable controller: copied elsewhere, with the scenario, its URDF and its recordings gone,
it loads, steps as the rollout did and executes in MuJoCo; a folder of another format, or with an edited array, is
refused with one line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError
from softprio.demos import simulate_teaching, write_joint_state_bag
from softprio.deploy import LearnedController
from softprio.outputs import write_manifest
from softprio.robots import panda
from softprio.robots.builtin import PANDA_READY, panda_urdf_path
from softprio.runs.folder import CONTROLLER_FILE, load_run
from softprio.runs.run import run_scenario
from softprio.scenarios import load_scenario_file
from softprio.tasks import TrackingTask

SCENARIO = """
name = "my-arm-from-bags"
n_steps = 120
seed = 2

[robot]
urdf = "robots/my_arm.urdf"
points = { ee = "panda_link8", elbow = "panda_link4" }
start = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

[teaching]
recordings = "demos/*"
topic = "/joint_states"

[[tasks]]
name = "ee"
point = "ee"
type = "tracking"

[[tasks]]
name = "elbow"
point = "elbow"
type = "tracking"
reference = "panda-elbow"

[[constraints]]
type = "feature_point"
task = "ee"

[cost]
tasks = ["elbow"]

[optimizer]
max_evals = 60
"""


@pytest.fixture(scope="module")
def taught_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of a URDF robot taught from ROS bags (a copy of the packaged Panda URDF under another name)."""
    from softprio.scenarios.paths import builtin_path

    root = tmp_path_factory.mktemp("project")
    (root / "robots").mkdir()
    text = panda_urdf_path().read_text(encoding="utf-8")  # with the bodies' masses, for the physics model
    masses = (("panda_link1", 3.0), ("panda_link2", 3.0), ("panda_link3", 2.5), ("panda_link4", 2.4),
              ("panda_link5", 2.0), ("panda_link6", 1.5), ("panda_link7", 0.5))
    for link, mass in masses:
        inertial = (f'<inertial><origin xyz="0 0 0.05"/><mass value="{mass}"/><inertia ixx="0.01" ixy="0" '
                    'ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial>')
        text = text.replace(f'<link name="{link}"/>', f'<link name="{link}">{inertial}</link>')
    (root / "robots" / "my_arm.urdf").write_text(text, encoding="utf-8")
    robot = panda()
    tasks = [TrackingTask("ee", builtin_path("panda-ee", robot, 120), name="ee"),
             TrackingTask("elbow", builtin_path("panda-elbow", robot, 120), name="elbow")]
    rec = simulate_teaching(robot, tasks, "ee", np.asarray(PANDA_READY), n_demos=3, seed=0, push=(0.0, -0.04, 0.04))
    (root / "demos").mkdir()
    for i, (t, q) in enumerate(zip(rec.times, rec.q, strict=True)):
        write_joint_state_bag(root / "demos" / f"demo{i}", t, q, robot.joint_names, ros=2, storage="sqlite3")
    (root / "s.toml").write_text(SCENARIO, encoding="utf-8")
    run_scenario(load_scenario_file(root / "s.toml"), root / "out", figures=False, bound=False)
    return root


def test_a_copied_run_folder_works_without_its_sources(taught_run: Path, tmp_path: Path) -> None:
    original = LearnedController.load(taught_run / "out")
    copy = tmp_path / "robot-pc" / "controller"
    shutil.copytree(taught_run / "out", copy)
    shutil.rmtree(taught_run / "robots")  # the URDF, the recordings and the scenario file are gone
    shutil.rmtree(taught_run / "demos")
    (taught_run / "s.toml").unlink()
    ctrl = LearnedController.load(copy)
    traj = np.load(copy / "trajectory.npz")
    for k in range(0, ctrl.plan.n_steps, 3):
        np.testing.assert_allclose(ctrl.step(traj["q"][k], traj["times"][k]), traj["qdot"][k], atol=1e-9, rtol=0)
        np.testing.assert_array_equal(ctrl.step(traj["q"][k], traj["times"][k]),
                                      original.step(traj["q"][k], traj["times"][k]))
    assert ctrl.joint_names == list(traj["joint_names"])
    problem, params, record = load_run(copy)
    assert problem.constraint_names[0].startswith("feature_point(ee")
    ev = problem.evaluate(params)  # the scoring travels too: the cost and constraints as learned
    assert ev.cost == pytest.approx(record["cost"], rel=1e-12) and ev.feasible == record["feasible"]
    pytest.importorskip("mujoco")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "softprio.launch", "execute", str(copy), "--out",
                           str(tmp_path / "exec"), "--no-video", "--quiet"], capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "exec" / "execution.json").read_text())
    assert doc["model"]["mass_source"] == "urdf"  # the URDF's inertials travelled in the controller


def test_edited_foreign_and_older_controllers_are_refused(taught_run: Path, tmp_path: Path) -> None:
    folder = tmp_path / "edited"
    shutil.copytree(taught_run / "out", folder)
    data = dict(np.load(folder / CONTROLLER_FILE))
    data["task0.reference"] = data["task0.reference"] + 1e-3
    np.savez(folder / CONTROLLER_FILE, **data)
    with pytest.raises(ConfigError, match=r"files changed since softprio wrote them: 'controller\.npz'"):
        LearnedController.load(folder)
    write_manifest(folder, "run")  # recorded again: the rollout no longer matches the stored trajectory
    with pytest.raises(ConfigError, match=r"differs from trajectory\.npz"):
        LearnedController.load(folder)
    meta = json.loads(str(data["meta"]))
    data["meta"] = np.array(json.dumps({**meta, "version": 0}))
    np.savez(folder / CONTROLLER_FILE, **data)
    write_manifest(folder, "run")
    with pytest.raises(ConfigError, match="controller format 0; this softprio reads version 1"):
        LearnedController.load(folder)
    (folder / CONTROLLER_FILE).unlink()
    write_manifest(folder, "run")
    with pytest.raises(ConfigError, match=r"has no controller\.npz: it was written by a softprio before portable"):
        LearnedController.load(folder)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "softprio.launch", "execute", str(folder), "--out",
                           str(tmp_path / "x")], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and not (tmp_path / "x").exists()


def test_the_load_benchmark_rows() -> None:
    from softprio.bench.load import format_load_table, run_load_benchmark

    rows = run_load_benchmark(["nao-ttc-left"], max_evals=5, repeats=2)
    assert [r["scenario"] for r in rows] == ["nao-ttc-left"] and rows[0]["repeats"] == 2
    assert 0 < rows[0]["load_seconds"] and 0 < rows[0]["learn_seconds"]
    assert "nao-ttc-left" in format_load_table(rows)


def test_softprio_compile_builds_the_cache_and_a_run_shows_the_compile_phase(tmp_path: Path) -> None:
    from softprio.compiled import PARTS, build_cache
    from softprio.runs.run import COMPILE_PHASE
    from softprio.scenarios import load_scenario

    seen: list[str] = []
    rows = build_cache(progress=seen.append)
    assert [r["part"] for r in rows] == list(PARTS) and all(r["seconds"] >= 0 for r in rows)
    assert len(seen) == len(PARTS)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "softprio.launch", "compile"], capture_output=True, text=True,
                          timeout=900, env=env)
    assert proc.returncode == 0 and "compiled code ready in" in proc.stdout, proc.stderr
    phases: list[str] = []
    run_scenario(load_scenario("nao-ttc-left"), tmp_path / "out", max_evals=5, figures=False, bound=False,
                 phase=phases.append)
    assert phases[:3] == ["teaching and setup", COMPILE_PHASE, "learning"]
    log = (tmp_path / "out" / "run.log").read_text()
    assert log.startswith("teaching and setup: ") and "compiled code (compiling on the first run" in log
    record = json.loads((tmp_path / "out" / "result.json").read_text())
    assert record["wall_seconds"] >= record["seconds"]


def test_a_controller_with_projected_damping_comes_back_with_it(tmp_path: Path) -> None:
    """The stored scenario carries ``projected_damping``; a folder read back rolls out as learned (load_run's replay
    check) and a copied folder steps with it."""
    from softprio.scenarios import parse_scenario

    data = {"name": "damped", "robot": "kuka_lwr4", "n_steps": 60, "q0": [0.0, 0.5, 0.0, -1.0, 0.0, 0.8, 0.0],
            "controller": {"projected_damping": 0.05},
            "tasks": [{"name": "ee", "point": "ee", "type": "reaching", "target": [0.45, 0.2, 0.55]},
                      {"name": "elbow", "point": "elbow", "type": "reaching", "target": [0.0, 0.3, 0.45]}],
            "cost": {"tasks": ["ee", "elbow"]}, "optimizer": {"max_evals": 20}}
    run_scenario(parse_scenario(data), tmp_path / "run", figures=False, bound=False)
    copy = tmp_path / "elsewhere"
    shutil.copytree(tmp_path / "run", copy)
    problem, params, record = load_run(copy)
    assert problem.plan.projected_damping == 0.05 and problem.plan.damping == 0.01
    assert record["spec"]["controller"] == {"projected_damping": 0.05}
    import dataclasses

    from softprio.rollout import RolloutPlan

    plan = problem.plan
    undamped = RolloutPlan(problem.robot, problem.tasks, dataclasses.replace(plan.controller, projected_damping=None),
                           problem.q0, plan.dt, plan.n_steps, plan.profile)
    assert not np.allclose(undamped.run(params).q, plan.run(params).q)  # the setting matters here, and it was kept
    ctrl = LearnedController.load(copy)
    traj = np.load(copy / "trajectory.npz")
    np.testing.assert_allclose(ctrl.step(traj["q"][5], 5 * problem.plan.dt), traj["qdot"][5], rtol=0, atol=1e-9)
