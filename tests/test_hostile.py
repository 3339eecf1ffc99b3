"""Hostile and absurd input is contained: one package error naming the value, at once, never a traceback, a hang or
a file read that the user did not allow."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, DemonstrationError, InputError, ModelError, SoftprioError
from softprio.robots import Robot, kuka_lwr4

ARM = ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="continuous"><parent link="a"/>'
       '<child link="b"/><axis xyz="0 0 1"/></joint>{extra}</robot>')


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "softprio.launch", *args], capture_output=True, text=True,
                          timeout=300, env=env, cwd=cwd)


# -- xacro: a downloaded robot file reads only its own package ---------------------------------------------------


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "my_robot"
    (pkg / "urdf").mkdir(parents=True)
    (pkg / "config").mkdir()
    (pkg / "package.xml").write_text("<package><name>my_robot</name></package>")
    (pkg / "config" / "arm.yaml").write_text("length: 0.25\n")
    return pkg


XACRO = """<?xml version="1.0"?>
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">
  <xacro:property name="cfg" value="${{xacro.load_yaml('{yaml}')}}"/>
  <link name="a"/><link name="b"/>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><origin xyz="${{cfg['length']}} 0 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
</robot>
"""


def test_xacro_reads_its_own_package_relative_to_the_file_not_the_working_folder(tmp_path: Path) -> None:
    pkg = _package(tmp_path)
    (pkg / "urdf" / "arm.xacro").write_text(XACRO.format(yaml="../config/arm.yaml"))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = os.getcwd()
    try:
        os.chdir(elsewhere)
        robot = Robot.from_urdf(pkg / "urdf" / "arm.xacro", {"ee": "b"})
    finally:
        os.chdir(cwd)
    assert np.allclose(robot.position("ee", np.zeros(1)), [0.25, 0, 0])


def test_xacro_outside_its_package_is_refused_unless_allowed(tmp_path: Path) -> None:
    pkg = _package(tmp_path)
    secret = tmp_path / "secret.yaml"
    secret.write_text("length: 0.5\n")
    (pkg / "urdf" / "evil.xacro").write_text(XACRO.format(yaml=str(secret)))
    with pytest.raises(ModelError, match=r"reads '.*secret\.yaml', outside its package") as err:
        Robot.from_urdf(pkg / "urdf" / "evil.xacro", {"ee": "b"})
    assert "0.5" not in str(err.value)
    proc = cli("robots", str(pkg / "urdf" / "evil.xacro"))
    assert proc.returncode == 2 and "outside its package" in proc.stderr and "Traceback" not in proc.stderr
    robot = Robot.from_urdf(pkg / "urdf" / "evil.xacro", {"ee": "b"}, xacro_any_file=True)
    assert np.allclose(robot.position("ee", np.zeros(1)), [0.5, 0, 0])
    assert cli("robots", str(pkg / "urdf" / "evil.xacro"), "--xacro-any-file").returncode == 0
    # an include through a symlink that leaves the package is refused too
    (pkg / "urdf" / "link.yaml").symlink_to(secret)
    (pkg / "urdf" / "sym.xacro").write_text(XACRO.format(yaml="link.yaml"))
    with pytest.raises(ModelError, match="outside its package"):
        Robot.from_urdf(pkg / "urdf" / "sym.xacro", {"ee": "b"})


# -- URDF files as users have them ---------------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", ["utf-8", "ISO-8859-1", "UTF-16"])
def test_urdfs_with_an_encoding_declaration_and_other_tools_tags_load(tmp_path: Path, encoding: str) -> None:
    extra = ('<gazebo reference="b"><material>Gazebo/Grey</material></gazebo><transmission name="t">'
             '<type>transmission_interface/SimpleTransmission</type></transmission><ros2_control name="x" '
             'type="system"><hardware><plugin>mock</plugin></hardware></ros2_control><my_tool foo="1"/>')
    body = ARM.format(extra=extra).replace('name="r"', 'name="bras-é"')
    text = f'<?xml version="1.0" encoding="{encoding}"?>\n' + body
    path = tmp_path / "arm.urdf"
    path.write_bytes(text.encode("utf-16" if encoding == "UTF-16" else encoding))
    robot = Robot.from_urdf(path, {"ee": "b"})
    assert robot.name == "bras-é" and robot.n_joints == 1
    assert Robot.from_urdf(text, {"ee": "b"}).n_joints == 1  # the same as text, declaration included


def test_absurd_urdfs_are_refused_at_once(tmp_path: Path) -> None:
    n = 10_000
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "".join(f'<joint name="j{i}" type="continuous"><parent link="l{i}"/><child link="l{i + 1}"/></joint>'
                     for i in range(n))
    t0 = time.perf_counter()
    with pytest.raises(ModelError, match="has 10001 links; softprio reads URDFs of at most"):
        Robot.from_urdf(f'<robot name="r">{links}{joints}</robot>', {"ee": f"l{n}"})
    assert time.perf_counter() - t0 < 10
    neg = ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
           '<child link="b"/><limit lower="-1" upper="1" velocity="-2" effort="5"/></joint></robot>')
    with pytest.raises(ModelError, match=r'<limit velocity="-2.0"> is negative'):
        Robot.from_urdf(neg, {"ee": "b"})
    far = ARM.format(extra="").replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/><origin xyz="1e300 0 0"/>')
    with pytest.raises(ModelError, match="more than 10000 m away"):
        Robot.from_urdf(far, {"ee": "b"})


# -- files and values that would hang, overflow or crash ----------------------------------------------------------


def test_toml_that_cannot_be_a_scenario_is_one_line(tmp_path: Path) -> None:
    from softprio.scenarios import load_scenario_file

    cases = {
        "deep.toml": "x = " + "[" * 5000 + "]" * 5000 + "\n",
        "digits.toml": "seed = " + "9" * 5000 + "\n",
        "latin.toml": "name = 'caf\xe9'\n",
    }
    for name, text in cases.items():
        path = tmp_path / name
        path.write_bytes(text.encode("latin-1"))
        with pytest.raises(ConfigError) as err:
            load_scenario_file(path)
        assert name in str(err.value) and "\n" not in str(err.value)
    huge = tmp_path / "huge.toml"
    huge.write_bytes(b"# " + b"x" * (5 * 2**20) + b"\n")
    with pytest.raises(ConfigError, match="the limit is"):
        load_scenario_file(huge)


@pytest.mark.parametrize(("change", "message"), [
    ({"controller": {"damping": 1e200}}, "controller.damping: Input should be less than or equal to 10"),
    ({"priorities": {"shift": 1e308}}, "priorities.shift: Input should be less than or equal to 1000"),
    ({"tasks": [{"name": "left", "point": "left_hand", "type": "reaching", "target": [1e300, 0, 0]}],
      "cost": {"tasks": ["left"]}}, "tasks.0.target.0: Input should be less than or equal to 1000"),
    ({"cost": {"tasks": ["left", "left"]}}, "'tasks' names ['left'] more than once"),
    ({"cost": {"tasks": ["left", "right"], "weights": [1e300, 1]}}, "cost.weights.0: Input should be less than"),
    ({"optimizer": {"max_evals": 10**15}}, "optimizer.max_evals: Input should be less than or equal to 10000000"),
])
def test_values_that_would_overflow_are_refused_naming_them(change: dict, message: str) -> None:
    from softprio.scenarios import parse_scenario

    base = {"name": "s", "robot": "nao_two_arms", "n_steps": 20,
            "tasks": [{"name": "left", "point": "left_hand", "type": "reaching", "target": [0.2, 0.15, 0.15]},
                      {"name": "right", "point": "right_hand", "type": "reaching", "target": [0.2, -0.15, 0.15]}],
            "cost": {"tasks": ["left", "right"]}}
    with pytest.raises(ConfigError) as err:
        parse_scenario({**base, **change})
    assert message in str(err.value)


def test_budgets_beyond_any_use_are_refused_on_the_command_line(tmp_path: Path) -> None:
    proc = cli("run", "nao-balanced", "--out", str(tmp_path / "o"), "--max-evals", str(10**15))
    assert proc.returncode == 2 and "--max-evals" in proc.stderr and proc.stderr.count("\n") == 1
    proc = cli("run", "nao-balanced", "--out", str(tmp_path / "o"), "--set", f"optimizer.max_evals={10**15}")
    assert proc.returncode == 2 and "optimizer.max_evals" in proc.stderr and "Traceback" not in proc.stderr
    from softprio.scenarios import load_scenario
    from softprio.scenarios.learn import learn
    from softprio.scenarios.problem import build_problem

    with pytest.raises(ConfigError, match=r"max_evals must be an integer in \[1, 10000000\]"):
        learn(build_problem(load_scenario("nao-ttc-left")), max_evals=10**15)


# -- sweeps --------------------------------------------------------------------------------------------------------


def test_sweeps_too_large_to_mean_are_refused_before_planning(tmp_path: Path) -> None:
    from softprio.sweep.spec import parse_sweep, plan_runs

    t0 = time.perf_counter()
    for seeds in ("0:100000000", "0:4294967296"):
        spec = parse_sweep({"scenarios": ["nao-balanced"], "seeds": seeds})
        with pytest.raises(ConfigError, match=r"the sweep plans .* runs .* more than run.max_runs = 10,000"):
            plan_runs(spec)
    spec = parse_sweep({"scenarios": ["nao-balanced"], "seeds": "0:4", "grid": {
        "priorities.n_rbf": list(range(1, 51)), "priorities.scale": [0.5 + k for k in range(100)]}})
    with pytest.raises(ConfigError, match="5,000 grid settings x 4 seeds"):
        plan_runs(spec)
    assert time.perf_counter() - t0 < 5
    spec = parse_sweep({"scenarios": ["nao-balanced"], "seeds": "0:3", "run": {"max_runs": 3}})
    assert len(plan_runs(spec)) == 3  # the explicit override


def test_sweep_grids_with_repeats_or_tables_are_refused() -> None:
    from softprio.sweep.spec import parse_sweep, plan_runs

    with pytest.raises(ConfigError, match=r"grid 'priorities\.n_rbf' gives the value 3 more than once"):
        parse_sweep({"scenarios": ["nao-balanced"], "grid": {"priorities.n_rbf": [3, 3]}})
    spec = parse_sweep({"scenarios": ["nao-balanced"], "grid": {"optimizer": [{"max_evals": 5}]}})
    with pytest.raises(ConfigError, match=r"grid key 'optimizer' names a table .* e\.g\. 'optimizer\.max_evals'"):
        plan_runs(spec)


@pytest.mark.parametrize("address", ["not a url", "http://localhost:8786"])
def test_a_bad_scheduler_address_is_one_line(tmp_path: Path, address: str) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text('scenarios = ["nao-ttc-left"]\nseeds = [0]\n')
    proc = cli("sweep", str(sweep), "--out", str(tmp_path / "o"), "--scheduler", address, "--quiet")
    assert proc.returncode == 2 and "expected a Dask scheduler address" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_sweep_run_whose_file_was_deleted_is_computed_again(tmp_path: Path) -> None:
    from softprio.sweep import execute_sweep
    from softprio.sweep.spec import parse_sweep, plan_runs
    from softprio.sweep.store import RunStore

    spec = parse_sweep({"scenarios": ["nao-ttc-left"], "seeds": [0], "grid": {"optimizer.max_evals": [5]}})
    runs = plan_runs(spec)
    out = tmp_path / "sw"
    execute_sweep(spec, runs, out, workers=1, figures=False)
    store = RunStore(out)
    assert store.status(runs[0].run_id) == "done"
    (store.folder(runs[0].run_id) / "trajectory.npz").unlink()
    assert store.status(runs[0].run_id) == "missing"
    outcome = execute_sweep(spec, runs, out, workers=1, figures=False)
    assert outcome.progress.computed == 1 and store.status(runs[0].run_id) == "done"
    kept = [p.name for p in (out / "runs").iterdir() if ".broken-" in p.name]
    assert kept == [f"{runs[0].run_id}.broken-1"]  # the changed folder is kept aside, not deleted


# -- the report escapes what a user names ----------------------------------------------------------------------


def test_a_task_name_cannot_inject_script_into_the_report(tmp_path: Path) -> None:
    from softprio.runs.run import run_scenario
    from softprio.scenarios import parse_scenario

    evil = 'x"><img src=x onerror=alert(1)></script><script>alert(2)</script>'
    data = {"name": "evil", "robot": "nao_two_arms", "n_steps": 20, "description": evil,
            "tasks": [{"name": evil, "point": "left_hand", "type": "reaching", "target": [0.2, 0.15, 0.15]},
                      {"name": "right", "point": "right_hand", "type": "reaching", "target": [0.2, -0.15, 0.15]}],
            "cost": {"tasks": [evil, "right"]}, "optimizer": {"max_evals": 10}}
    run_scenario(parse_scenario(data), tmp_path / "out", bound=False)
    page = (tmp_path / "out" / "report.html").read_text()
    assert "<img src=x" not in page and "<script>alert" not in page
    assert 'id="x"' not in page


# -- the API refuses what is not what it takes -----------------------------------------------------------------


def test_api_misuse_raises_package_errors(tmp_path: Path) -> None:
    from fractions import Fraction

    from softprio.demos.recordings import JointRecordings, load_recordings
    from softprio.deploy import LearnedController
    from softprio.outputs import prepare_output
    from softprio.runs.run import run_scenario
    from softprio.scenarios import load_scenario
    from softprio.scenarios.overrides import apply_overrides
    from softprio.scenarios.problem import build_problem

    kuka = kuka_lwr4()
    csv = tmp_path / "r.csv"
    csv.write_text("t," + ",".join(kuka.joint_names) + "\n0," + ",".join(["0.1"] * 7) + "\n0.1,"
                   + ",".join(["0.1"] * 7) + "\n")
    arm = ARM.format(extra="")
    problem = build_problem(load_scenario("nao-ttc-left"))
    calls = [
        (lambda: load_recordings(csv, None), DemonstrationError),  # type: ignore[arg-type]
        (lambda: load_recordings(csv, "kuka"), DemonstrationError),  # type: ignore[arg-type]
        (lambda: load_recordings(csv, kuka, split_gap="x"), DemonstrationError),  # type: ignore[arg-type]
        (lambda: load_recordings(5, kuka), DemonstrationError),  # type: ignore[arg-type]
        (lambda: LearnedController.load(5), ConfigError),  # type: ignore[arg-type]
        (lambda: LearnedController(None), InputError),  # type: ignore[arg-type]
        (lambda: Robot.from_urdf(arm, {"ee": "b"}, packages=["a"]), ModelError),  # type: ignore[arg-type]
        (lambda: Robot.from_urdf(arm, {"ee": "b"}, packages="abc"), ModelError),  # type: ignore[arg-type]
        (lambda: Robot.from_urdf(arm, {"ee": ("b", "abc")}), ModelError),  # type: ignore[dict-item]
        (lambda: Robot.from_dh([[0, 0, 1.5]] * 3, extra_points={"e": "x"}), ModelError),  # type: ignore[dict-item]
        (lambda: Robot.from_dh([[0, 0, 1.5]] * 3, joint_limits="abc"), ModelError),
        (lambda: Robot.from_dh([[0, 0, 1.5]] * 3, velocity_limits=["a"] * 3), ModelError),
        (lambda: problem.plan.run("abc"), InputError),
        (lambda: run_scenario("str", tmp_path / "x"), ConfigError),  # type: ignore[arg-type]
        (lambda: apply_overrides(load_scenario("nao-balanced"), {1: 2}), ConfigError),  # type: ignore[dict-item]
        (lambda: prepare_output(5), ConfigError),  # type: ignore[arg-type]
    ]
    for call, error in calls:
        with pytest.raises(error):
            call()
    rec = load_recordings(csv, kuka)
    assert isinstance(rec, JointRecordings)
    (tmp_path / "folder.npz").mkdir()
    for bad in ("noext", tmp_path / "folder.npz"):
        with pytest.raises(DemonstrationError, match="to_npz"):
            rec.to_npz(bad)
    ctrl = LearnedController(problem.plan, np.zeros(problem.plan.n_params) if problem.plan.n_params else None)
    n = problem.robot.n_joints
    read_only = np.zeros(n)
    read_only.setflags(write=False)
    for q in (np.zeros(n, bool), np.zeros(n, complex)):
        with pytest.raises(InputError, match="real joint positions"):
            ctrl.step(q, 0.1)
    with pytest.raises(InputError, match="writeable"):
        ctrl.step(np.zeros(n), 0.1, out=read_only)
    a = ctrl.step(problem.q0, 0.1)
    assert np.array_equal(ctrl.step(problem.q0, np.float64(0.1)), a)
    assert np.array_equal(ctrl.step(problem.q0, Fraction(1, 10)), a)
    assert all(issubclass(e, SoftprioError) for _, e in calls)
    assert json.dumps([]) == "[]"
