"""Orientation, pose and posture tasks: rotations, the general compiled kernel against the numpy reference, what the
tasks do on the KUKA, scenario files and outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, InputError
from softprio.control import OTC, SoftWeighted, StrictHierarchy, hierarchy_velocity
from softprio.priorities import PriorityProfile
from softprio.robots import Robot, kuka_lwr4, nao_two_arms, start_configuration
from softprio.rollout import RolloutPlan
from softprio.rotations import (
    angle_between,
    average_rotation,
    exp_map,
    log_map,
    matrix_to_quat,
    quat_to_matrix,
    slerp,
    slerp_path,
)
from softprio.runs.run import run_scenario
from softprio.scenarios import load_scenario
from softprio.scenarios.problem import build_problem
from softprio.tasks import OrientationTask, PoseTask, PostureTask, ReachingTask, TrackingTask

KUKA = kuka_lwr4()
Q0 = np.deg2rad([0, 30, 0, -60, 0, 45, 0])
N = 100
TAU = np.linspace(0, 1, N + 1)[:, None]
EE0, ELBOW0 = KUKA.position("ee", Q0), KUKA.position("elbow", Q0)
R0 = KUKA.pose("ee", Q0)[:3, :3]
LINE = EE0 + np.array([0.1, 0.15, -0.1]) * TAU
_TIGHT = KUKA.joint_limits.copy()
_TIGHT[[0, 3]] = np.c_[Q0[[0, 3]] - 0.02, Q0[[0, 3]] + 0.02]
KUKA_TIGHT = Robot("kuka_tight", KUKA.points, joint_limits=_TIGHT)


def test_rotation_maps() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(w)
        r = exp_map(w)
        np.testing.assert_allclose(log_map(r), w, atol=1e-9)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-12)
        assert angle_between(r, np.eye(3)) == pytest.approx(np.linalg.norm(w), abs=1e-9)
    np.testing.assert_allclose(np.abs(log_map(exp_map([0, 0, np.pi]))), [0, 0, np.pi], atol=1e-9)
    a, b = exp_map([0.2, 0, 0]), exp_map([0.2, 0.8, 0])
    np.testing.assert_allclose(slerp(a, b, 0.5), exp_map(0.5 * log_map(b @ a.T)) @ a, atol=1e-12)
    path = slerp_path([(0.0, a), (1.0, b)], 10)
    assert path.shape == (11, 3, 3) and np.allclose(path[0], a) and np.allclose(path[-1], b)


def test_the_quaternion_average_is_the_mean_on_so3() -> None:
    base = exp_map([0.3, -0.5, 1.0])
    spread = [exp_map(v) @ base for v in ([0.2, 0, 0], [-0.2, 0, 0], [0, 0.3, 0], [0, -0.3, 0])]
    np.testing.assert_allclose(average_rotation(spread), base, atol=1e-12)
    # blind to the sign of the quaternions; a matrix average would not even be a rotation
    quats = np.stack([matrix_to_quat(r) for r in spread])
    quats[1] *= -1
    np.testing.assert_allclose(average_rotation([quat_to_matrix(q) for q in quats]), base, atol=1e-12)
    mean_matrix = np.mean(spread, axis=0)
    assert abs(np.linalg.det(mean_matrix) - 1) > 1e-3


def test_angular_jacobian_and_orientation_error_jacobian_match_finite_differences() -> None:
    rng = np.random.default_rng(1)
    eps = 1e-6
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 7)
        r = KUKA.pose("ee", q)[:3, :3]
        jw = KUKA.geometric_jacobian("ee", q)[3:]
        fd = np.stack([log_map(KUKA.pose("ee", q + eps * e)[:3, :3] @ r.T) / eps for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(fd, jw, atol=1e-5)
        # the error e(q) = log(R_d R(q)^T) has Jacobian -J_w where the error is 0 (R_d = R(q))
        err = np.stack([(log_map(r @ KUKA.pose("ee", q + eps * e)[:3, :3].T)
                         - log_map(r @ KUKA.pose("ee", q - eps * e)[:3, :3].T)) / (2 * eps) for e in np.eye(7)],
                       axis=1)
        np.testing.assert_allclose(err, -jw, atol=1e-6)


STACKS = {
    "pose over posture": [PoseTask("ee", LINE), PostureTask(np.deg2rad([0, 40, 0, -70, 0, 40, 0]))],
    "orientation and position of two points": [
        OrientationTask("ee", exp_map([0, 0.3, 0.2]) @ R0), TrackingTask("elbow", ELBOW0 + [-0.1, 0.05, 0.05] * TAU)],
    "position over a posture subset": [TrackingTask("ee", LINE), PostureTask([0.3, -0.2], joints=("a1", "a3"))],
    "three kinds": [PoseTask("ee", LINE, slerp_path([(0, R0), (1, exp_map([0.3, 0, 0]) @ R0)], N), weight=0.2),
                    TrackingTask("elbow", ELBOW0 + [-0.05, 0.05, 0.0] * TAU), PostureTask(joints=("a5", "a7"))],
}
CONTROLLERS = [OTC("exact"), OTC("thesis"), StrictHierarchy(), StrictHierarchy(order=(1, 0)), SoftWeighted(),
               OTC(projected_damping=0.05), StrictHierarchy(order=(1, 0), projected_damping=0.03)]


@pytest.mark.parametrize("stack", list(STACKS))
@pytest.mark.parametrize("controller", CONTROLLERS, ids=lambda c: f"{type(c).__name__}-{c.form}-{c.order}"
                         if isinstance(c, StrictHierarchy) else f"{type(c).__name__}-{c.form}")
def test_general_kernel_equals_the_numpy_reference(stack: str, controller) -> None:
    tasks = STACKS[stack]
    if isinstance(controller, StrictHierarchy) and controller.order is not None:
        controller = StrictHierarchy(order=tuple(reversed(range(len(tasks)))))
    plan = RolloutPlan(KUKA, tasks, controller, Q0, 0.01, N, PriorityProfile(len(tasks), 4))
    params = np.random.default_rng(0).uniform(-3, 3, plan.n_params) if plan.n_params else None
    a, b = plan.run(params), plan.run(params, implementation="numpy")
    assert plan.general
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
    # q̇_k = (q_k+1 − q_k)/dt: a rounding-level difference of the joints, divided by dt
    np.testing.assert_allclose(a.qdot, b.qdot, rtol=0, atol=1e-9 / plan.dt)
    np.testing.assert_allclose(a.errors, b.errors, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.angle_errors, b.angle_errors, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.rotations, b.rotations, rtol=0, atol=1e-9)


def test_general_kernel_with_joint_limits_tolerances_and_on_position_stacks() -> None:
    tasks = [PoseTask("ee", LINE), PostureTask(joints=(4, 6))]
    plan = RolloutPlan(KUKA_TIGHT, tasks, OTC(), Q0, 0.01, N, PriorityProfile(2, 4))
    params = np.random.default_rng(3).uniform(-3, 3, plan.n_params)
    a, b = plan.run(params), plan.run(params, implementation="numpy")
    assert np.any(np.isclose(a.q, _TIGHT[:, 1]) | np.isclose(a.q, _TIGHT[:, 0]))
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
    tol = [OrientationTask("ee", exp_map([0, 0.5, 0]) @ R0, tolerance=0.2), TrackingTask("elbow", ELBOW0 + 0 * TAU)]
    plan = RolloutPlan(KUKA, tol, OTC(), Q0, 0.01, N, PriorityProfile(2, 4))
    a, b = plan.run(np.zeros(8)), plan.run(np.zeros(8), implementation="numpy")
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-9)
    assert 0.8 * 0.2 < a.angle_errors[-1, 0] <= 0.2 + 1e-3  # faded out inside its tolerance
    # position-only stacks: the general kernel gives the fast kernel's rollout
    plan = RolloutPlan(nao_two_arms(), [ReachingTask("left_hand", [-0.03, 0.22, 0.28], tolerance=0.05),
                                        ReachingTask("right_hand", [0.06, -0.31, 0.01])], OTC(),
                       start_configuration(nao_two_arms()), 0.01, N, PriorityProfile(2, 4))
    w, _ = plan.weights(np.linspace(-2, 2, 8))
    q_general = plan._run_general(w)[0]
    np.testing.assert_allclose(q_general, plan.run(np.linspace(-2, 2, 8)).q, rtol=0, atol=1e-12)


def _max_angle(plan: RolloutPlan, result) -> float:
    return max(angle_between(KUKA.pose("ee", q)[:3, :3], R0) for q in result.q)


def test_a_pose_task_holds_the_start_orientation_where_a_position_task_drifts() -> None:
    line = EE0 + np.array([0.1, 0.15, -0.1]) * np.linspace(0, 1, 201)[:, None]
    pose = RolloutPlan(KUKA, [PoseTask("ee", line)], StrictHierarchy(), Q0, 0.01, 200)
    pos = RolloutPlan(KUKA, [TrackingTask("ee", line)], StrictHierarchy(), Q0, 0.01, 200)
    r_pose, r_pos = pose.run(), pos.run()
    held, drift = np.degrees(_max_angle(pose, r_pose)), np.degrees(_max_angle(pos, r_pos))
    assert held <= 2.0 < drift, (held, drift)
    assert r_pose.errors[:, 0].max() < 1e-3  # the line is still tracked
    assert r_pose.angle_errors[:, 0].max() == pytest.approx(np.radians(held), abs=1e-9)


def test_a_posture_below_the_end_effector_keeps_the_elbow_and_does_not_disturb_the_top() -> None:
    # the taught posture turns the arm's elbow (joint a3, the redundancy) by 0.4 rad from the start
    taught = np.array([Q0[2] + 0.4])
    ee_only = [TrackingTask("ee", LINE)]
    with_posture = [TrackingTask("ee", LINE), PostureTask(taught, joints=("a3",), gain=5.0)]
    a = RolloutPlan(KUKA, ee_only, StrictHierarchy(), Q0, 0.01, N).run()
    b = RolloutPlan(KUKA, with_posture, StrictHierarchy(), Q0, 0.01, N).run()
    off_a, off_b = abs(a.q[-1, 2] - taught[0]), abs(b.q[-1, 2] - taught[0])
    assert off_b < 0.1 * off_a, (off_a, off_b)
    # the ee tracks as well: within 0.5 mm (a fast null-space motion bends the path over a step of dt, a second-order
    # effect of the discrete loop; the instantaneous leakage is checked below)
    np.testing.assert_allclose(b.errors[:, 0], a.errors[:, 0], atol=5e-4)
    # leakage: at each state, the posture's contribution moves the ee by nothing (rounding)
    for q in b.q[::10]:
        jac, vel = KUKA.jacobian("ee", q), np.array([0.05, -0.02, 0.03])
        jp, vp = np.eye(7)[[2]], 5.0 * (taught - q[[2]])
        alone = hierarchy_velocity([jac], [vel], np.array([0]), 1, "exact", 0.01)
        both = hierarchy_velocity([jac, jp], [vel, vp], np.array([0, 1]), 2, "exact", 0.01)
        assert np.abs(jac @ (both - alone)).max() <= 1e-9
    # and in the compiled rollout: the ee's per-step motion is the same as without the posture, to rounding
    plan = RolloutPlan(KUKA, with_posture, StrictHierarchy(), Q0, 0.01, N)
    for k in range(0, N, 10):
        jac = KUKA.jacobian("ee", b.q[k])
        alone_plan = RolloutPlan(KUKA, [TrackingTask("ee", LINE[k:k + 2])], StrictHierarchy(), b.q[k], 0.01, 1)
        moved_alone = jac @ alone_plan.run().qdot[0]
        both_plan = RolloutPlan(KUKA, [TrackingTask("ee", LINE[k:k + 2]), with_posture[1]], StrictHierarchy(),
                                b.q[k], 0.01, 1)
        assert np.abs(jac @ both_plan.run().qdot[0] - moved_alone).max() <= 1e-9
    assert plan.general


def test_per_joint_speed_bounds() -> None:
    bounds = (0.3, 0.2, 0.3, 0.2, 0.5, 0.5, 0.5)
    plan = RolloutPlan(KUKA, [PoseTask("ee", LINE)], StrictHierarchy(max_joint_speed=bounds), Q0, 0.01, N)
    np.testing.assert_allclose(plan.joint_speed_bounds, bounds)
    r = plan.run()
    assert np.all(np.abs(r.qdot) <= np.array(bounds) + 1e-12)
    with pytest.raises(InputError, match="7 joints"):
        RolloutPlan(KUKA, [PoseTask("ee", LINE)], StrictHierarchy(max_joint_speed=(1.0, 2.0)), Q0, 0.01, N)
    with pytest.raises(InputError, match="every joint"):
        StrictHierarchy(max_joint_speed=(1.0, -2.0))


def test_task_arguments_are_checked() -> None:
    with pytest.raises(InputError, match="rotation"):
        OrientationTask("ee", np.ones((3, 3)))
    with pytest.raises(InputError, match="weight"):
        PoseTask("ee", weight=0.0)
    with pytest.raises(InputError, match="unknown joint 'a9'"):
        RolloutPlan(KUKA, [PostureTask(joints=("a9",))], StrictHierarchy(), Q0, 0.01, N)
    with pytest.raises(InputError, match="repeated"):
        RolloutPlan(KUKA, [PostureTask(joints=(1, 1))], StrictHierarchy(), Q0, 0.01, N)
    with pytest.raises(InputError, match=r"shape \(2,\)"):
        RolloutPlan(KUKA, [PostureTask([0.1, 0.2, 0.3], joints=(0, 1))], StrictHierarchy(), Q0, 0.01, N)


SCENARIO = """
name = "kuka-pose-line"
robot = "kuka_lwr4"
q0 = [0.0, 0.5236, 0.0, -1.0472, 0.0, 0.7854, 0.0]
n_steps = 120
[[tasks]]
name = "tool"
type = "pose"
point = "ee"
waypoints = [[0.42, 0.0, 0.75], [0.42, 0.15, 0.70]]
orientation_keys = [{ at = 0.0, quat = [0.0, 0.0, 1.0, 0.0] }, { at = 1.0, quat = [0.0, 0.259, 0.966, 0.0] }]
[[tasks]]
name = "rest"
type = "posture"
joints = ["a1", "a3", "a5"]
gain = 5.0
[[tasks]]
name = "elbow-turn"
type = "orientation"
point = "elbow"
[cost]
tasks = ["tool", "rest", "elbow-turn"]
[optimizer]
max_evals = 40
"""


def test_a_scenario_with_pose_posture_and_orientation_tasks_runs_end_to_end(tmp_path: Path) -> None:
    path = tmp_path / "pose.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    record = run_scenario(load_scenario(path), tmp_path / "out")  # the bound asked for, and skipped
    assert record["units"] == {"tool": "m", "rest": "rad", "elbow-turn": "rad"}
    assert set(record["angle_errors"]) == {"tool", "elbow-turn"}
    assert record["angle_errors"]["elbow-turn"] == pytest.approx(record["errors"]["elbow-turn"])
    stored = json.loads((tmp_path / "out" / "result.json").read_text())
    assert "orientation_errors.png" in stored["files"] and "trajectory_rest.png" not in stored["files"]
    assert "trajectory_tool.png" in stored["files"] and "lower_bound" not in stored
    html = (tmp_path / "out" / "report.html").read_text()
    assert "frame x axis" in html and "orientation and posture errors per step" in html
    traj = np.load(tmp_path / "out" / "trajectory.npz")
    assert traj["rotations"].shape == (3, 121, 3, 3) and traj["angle_errors"].shape == (121, 3)
    assert "lower bound: none for orientation" in (tmp_path / "out" / "run.log").read_text()
    # a sweep over it carries the units
    from softprio.sweep import sweep_file

    spec = tmp_path / "sweep.toml"
    spec.write_text(f'scenarios = ["{path}"]\nseeds = [0]\n[run]\nbound = false\n', encoding="utf-8")
    sweep_file(spec, tmp_path / "sweep", workers=1)
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())["runs"]
    assert rows[0]["units"]["rest"] == "rad" and "tool" in rows[0]["angle_errors"]
    md = (tmp_path / "sweep" / "sweep.md").read_text()
    assert "rest [rad] median" in md and "tool.angle [rad] median" in md and "tool [m] median" in md
    assert "angle_error_tool" in (tmp_path / "sweep" / "sweep.csv").read_text().splitlines()[0]


@pytest.mark.parametrize("change, message", [
    ('name = "tool"\ntype = "tracking"\npoint = "ee"\nwaypoints = [[0,0,1],[0,0,1.1]]\nweight = 0.2',
     "tracking task 'tool' does not take ['weight']"),
    ('name = "tool"\ntype = "posture"\njoints = ["a1", "a2"]\nposture = [0.1]', "'posture' has 1 values for 2"),
    ('name = "tool"\ntype = "posture"\njoints = ["a1", "ax"]', "unknown joint 'ax'"),
    ('name = "tool"\ntype = "orientation"\npoint = "ee"\norientation = "taught"', "needs the scenario's [teaching]"),
    ('name = "tool"\ntype = "orientation"', "needs a 'point'"),
    ('name = "tool"\ntype = "orientation"\npoint = "ee"\norientation = [1, 0, 0, 0]\norientation_keys = '
     '[{at = 0, quat = [1, 0, 0, 0]}, {at = 1, quat = [1, 0, 0, 0]}]', "not both"),
    ('name = "tool"\ntype = "orientation"\npoint = "ee"\norientation = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]',
     "not a rotation matrix"),
])
def test_bad_task_tables_name_the_field(tmp_path: Path, change: str, message: str) -> None:
    text = f'name = "x"\nrobot = "kuka_lwr4"\n[[tasks]]\n{change}\n[cost]\ntasks = ["tool"]\n'
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=None) as info:
        build_problem(load_scenario(path))
    assert message in str(info.value), str(info.value)


def test_taught_orientations_average_the_recordings(tmp_path: Path) -> None:
    from softprio.demos.orientations import taught_orientations
    from softprio.demos.recordings import JointRecordings

    base = np.linspace(Q0, Q0 + np.deg2rad([20, 10, 0, -10, 0, 15, 30]), 50)
    spread = np.zeros(7)
    spread[6] = 0.2  # the last joint turns the flange about its own axis: +-0.2 rad around the middle
    rec = JointRecordings(KUKA, (np.linspace(0, 1, 50), np.linspace(0, 2, 50)), (base + spread, base - spread),
                          ("a", "b"))
    taught = taught_orientations(rec, "ee", 49)  # the grid falls on the samples
    middle = KUKA.chain("ee").poses(base)[:, :3, :3]
    for k in range(50):
        assert angle_between(taught[k], middle[k]) < 1e-7
    # between samples: within the interpolation of neighbouring samples
    coarse = taught_orientations(rec, "ee", 20)
    fine = KUKA.chain("ee").poses(np.linspace(Q0, Q0 + np.deg2rad([20, 10, 0, -10, 0, 15, 30]), 21))[:, :3, :3]
    assert max(angle_between(coarse[k], fine[k]) for k in range(21)) < 1e-4


def test_a_posture_outside_the_limits_and_a_tolerance_beyond_pi_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="leaves its limits"):
        RolloutPlan(KUKA, [PostureTask([5.0], joints=("a2",))], StrictHierarchy(), Q0, 0.01, N)
    text = ('name = "x"\nrobot = "kuka_lwr4"\n[[tasks]]\nname = "o"\ntype = "orientation"\npoint = "ee"\n'
            'tolerance = 10.0\n[cost]\ntasks = ["o"]\n')
    (tmp_path / "t.toml").write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match="beyond the largest angle"):
        load_scenario(tmp_path / "t.toml")
    path = slerp_path([(0.0, [1.0, 0.0, 0.0, 0.0]), (1.0, [0.0, 0.0, 0.0, 1.0])], 4)  # quaternions too
    assert angle_between(path[-1], np.eye(3)) == pytest.approx(np.pi)


def test_union_errors_name_the_field_without_pydantic_internals(tmp_path: Path) -> None:
    text = ('name = "x"\nrobot = "kuka_lwr4"\n[controller]\nmax_joint_speed = [1, 2, 3, 0, 1, 1, 1]\n[[tasks]]\n'
            'name = "p"\ntype = "posture"\nposture = "stop"\n[cost]\ntasks = ["p"]\n')
    (tmp_path / "u.toml").write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "u.toml")
    message = str(info.value)
    assert "controller.max_joint_speed.3: Input should be greater than 0" in message
    assert "constrained" not in message and "literal[" not in message and "list[" not in message
