"""Robots from URDF and xacro: the joint mapping, trees, prismatic joints, the kernel, bad files, Pinocchio."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from softprio import ModelError
from softprio.control import OTC, StrictHierarchy
from softprio.robots import Robot, kuka_lwr4, nao_two_arms, panda, start_configuration
from softprio.robots.builtin import PANDA_READY, panda_urdf_path
from softprio.robots.urdf import axis_frame, origin_transform, rpy_matrix
from softprio.rollout import RolloutPlan
from softprio.tasks import TrackingTask
from test_robots import numeric_geometric_jacobian

DATA = Path(__file__).parent / "data" / "urdf"
KUKA_URDF = DATA / "kuka_lwr4.urdf"
RAIL = DATA / "rail_arm.urdf"
TORSO = DATA / "two_arm_torso.urdf"
XACRO = DATA / "pkg_arm" / "urdf" / "arm.urdf.xacro"
MIMIC = DATA / "mimic_arm.urdf"
MIMIC_POINTS = {"tip": "tip", "finger": "finger_r", "mid": ("l3", [0.1, 0.0, 0.0])}

RAIL_POINTS = {"tool": "tool", "fore": ("fore", [0.1, 0.02, 0.0])}
TORSO_POINTS = {"left": "l_hand", "right": "r_hand"}


def rail_arm() -> Robot:
    return Robot.from_urdf(RAIL, RAIL_POINTS)


def torso() -> Robot:
    return Robot.from_urdf(TORSO, TORSO_POINTS)


def random_q(robot: Robot, count: int, seed: int) -> np.ndarray:
    lo = np.where(np.isfinite(robot.joint_limits[:, 0]), robot.joint_limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(robot.joint_limits[:, 1]), robot.joint_limits[:, 1], np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(count, robot.n_joints))


ALL_ROBOTS = {
    "kuka": kuka_lwr4,
    "nao": nao_two_arms,
    "panda": panda,
    "kuka_urdf": lambda: Robot.from_urdf(KUKA_URDF, {"ee": "tool", "elbow": "l4"}),
    "rail_arm": rail_arm,
    "two_arm_torso": torso,
    "xacro_arm": lambda: Robot.from_urdf(XACRO, {"tip": "tip"}, packages={"pkg_arm": DATA / "pkg_arm"}),
    "mimic_arm": lambda: Robot.from_urdf(MIMIC, MIMIC_POINTS),
}


@pytest.mark.parametrize("name", list(ALL_ROBOTS))
def test_jacobians_match_central_differences_on_every_robot(name: str) -> None:
    robot = ALL_ROBOTS[name]()
    for point in robot.point_names:
        for q in random_q(robot, 10, seed=3):
            np.testing.assert_allclose(robot.geometric_jacobian(point, q), numeric_geometric_jacobian(robot, point, q),
                                       atol=1e-8, err_msg=f"{name}.{point}")


def test_kuka_written_as_urdf_gives_the_dh_kinematics() -> None:
    dh, urdf = kuka_lwr4(), Robot.from_urdf(KUKA_URDF, {"ee": "tool", "elbow": "l4"})
    assert urdf.joint_names == [f"a{i}" for i in range(1, 8)]
    for q in random_q(dh, 30, seed=4):
        np.testing.assert_allclose(urdf.pose("ee", q), dh.pose("ee", q), rtol=0, atol=1e-12)
        for point in ("ee", "elbow"):
            np.testing.assert_allclose(urdf.position(point, q), dh.position(point, q), rtol=0, atol=1e-12)
            np.testing.assert_allclose(urdf.jacobian(point, q), dh.jacobian(point, q), rtol=0, atol=1e-12)


def test_joints_limits_and_types_come_from_the_file() -> None:
    robot = rail_arm()
    # The mimic finger joints are on no point's chain: ignored.
    assert robot.joint_names == ["rail", "shoulder_yaw", "shoulder_pitch", "elbow", "wrist_pitch", "wrist_roll"]
    assert robot.joint_types == ["prismatic"] + ["revolute"] * 5
    np.testing.assert_array_equal(robot.joint_limits[0], [-0.4, 0.6])
    np.testing.assert_array_equal(robot.joint_limits[5], [-np.inf, np.inf])  # continuous
    np.testing.assert_array_equal(robot.velocity_limits, [0.5, 2.0, 2.0, 2.5, 3.0, 4.0])
    np.testing.assert_array_equal(robot.effort_limits, [200, 80, 80, 40, 10, 5])
    assert robot.name == "rail_arm" and "rail_arm.urdf" in str(robot.source)


def test_prismatic_joint_moves_the_point_along_its_axis() -> None:
    robot = rail_arm()
    q = random_q(robot, 1, seed=5)[0]
    dq = np.zeros(robot.n_joints)
    dq[0] = 0.1
    axis = rpy_matrix(0, 0, 0.3) @ (np.array([1.0, 0.2, 0.0]) / np.hypot(1.0, 0.2))
    for point in robot.point_names:
        np.testing.assert_allclose(robot.position(point, q + dq) - robot.position(point, q), 0.1 * axis, atol=1e-14)
        np.testing.assert_allclose(robot.geometric_jacobian(point, q)[:, 0], [*axis, 0, 0, 0], atol=1e-14)


def test_a_tree_shares_its_torso_joints_in_file_order() -> None:
    robot = torso()
    assert robot.joint_names == ["torso_lift", "torso_yaw", "l_shoulder_pitch", "r_shoulder_pitch",
                                 "l_shoulder_roll", "r_shoulder_roll", "l_elbow", "r_elbow"]
    left, right = robot.chain("left"), robot.chain("right")
    assert left.joint_indices.tolist() == [0, 1, 2, 4, 6]
    assert right.joint_indices.tolist() == [0, 1, 3, 5, 7]
    q = random_q(robot, 1, seed=6)[0]
    jl, jr = robot.jacobian("left", q), robot.jacobian("right", q)
    assert np.all(jl[:, [3, 5, 7]] == 0) and np.all(jr[:, [2, 4, 6]] == 0)
    assert np.abs(jl[:, :2]).min() >= 0 and np.linalg.norm(jr[:, 0]) == pytest.approx(1.0)


def test_xacro_with_find_and_missing_meshes_loads() -> None:
    robot = Robot.from_urdf(XACRO, {"tip": "tip"}, packages={"pkg_arm": DATA / "pkg_arm"})
    assert robot.joint_names == ["s1_joint", "s2_joint", "s3_joint"]
    np.testing.assert_allclose(robot.position("tip", np.zeros(3)), [0, 0, 0.9], atol=1e-15)


def test_urdf_text_and_root_and_point_offsets() -> None:
    text = TORSO.read_text()
    full = Robot.from_urdf(text, {"hand": ("l_hand", [0.0, 0.0, 0.05])}, name="from_text")
    assert full.name == "from_text" and full.source == "URDF text"
    arm = Robot.from_urdf(TORSO, {"hand": ("l_hand", [0.0, 0.0, 0.05])}, root="chest")
    assert arm.joint_names == ["l_shoulder_pitch", "l_shoulder_roll", "l_elbow"]
    q = random_q(full, 1, seed=7)[0]
    chest = origin_transform([0, 0, 0.4], [0, 0, 0]) @ origin_transform([0, 0, q[0]], [0, 0, 0])
    chest = chest @ origin_transform([0, 0, 0.1], [0, 0, q[1]]) @ origin_transform([0, 0, 0.3], [0, 0, 0])
    p_arm = arm.pose("hand", q[2:])
    np.testing.assert_allclose(full.pose("hand", q), chest @ p_arm, atol=1e-14)
    tip = Robot.from_urdf(TORSO, {"a": "l_hand", "b": ("l_hand", np.eye(4))})
    np.testing.assert_array_equal(tip.position("a", q), tip.position("b", q))


def test_axis_frames_take_z_onto_the_axis() -> None:
    rng = np.random.default_rng(8)
    axes = [*np.eye(3), *(-np.eye(3)), *rng.normal(size=(20, 3))]
    for axis in axes:
        u = axis / np.linalg.norm(axis)
        a = axis_frame(u)[:3, :3]
        np.testing.assert_allclose(a @ [0, 0, 1], u, atol=1e-15)
        np.testing.assert_allclose(a @ a.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(a) == pytest.approx(1.0)
    for axis in [*np.eye(3), *(-np.eye(3))]:
        assert set(np.unique(axis_frame(axis))) <= {-1.0, 0.0, 1.0}  # exact entries for the coordinate axes


def test_panda_is_franka_kinematics() -> None:
    robot = panda()
    assert robot.n_joints == 7 and robot.point_names == ["ee", "elbow"]
    assert robot.joint_names == [f"panda_joint{i}" for i in range(1, 8)]
    np.testing.assert_allclose(robot.velocity_limits, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_allclose(start_configuration(robot), PANDA_READY)
    # At q = 0 the arm stands upright: flange at the summed heights, x offset 0.088 of the last link.
    np.testing.assert_allclose(robot.position("ee", np.zeros(7)), [0.088, 0, 0.333 + 0.316 + 0.384 - 0.107],
                               atol=1e-12)
    np.testing.assert_allclose(robot.position("elbow", np.zeros(7)), [0.0825, 0, 0.649], atol=1e-12)
    assert panda_urdf_path().is_file()


def _bad(xml_body: str) -> str:
    return f'<robot name="bad"><link name="a"/><link name="b"/>{xml_body}</robot>'


def _joint(kind: str = "revolute", axis: str = "0 0 1", limit: str = 'lower="-1" upper="1"', extra: str = "") -> str:
    return (f'<joint name="j" type="{kind}"><parent link="a"/><child link="b"/><axis xyz="{axis}"/>'
            f'<limit {limit} velocity="1" effort="1"/>{extra}</joint>')


@pytest.mark.parametrize(
    ("source", "points", "message"),
    [
        ("<robot", {"p": "b"}, "URDF text is not XML"),
        ("<notarobot/>", {"p": "b"}, "is not a URDF: its root element is <notarobot>"),
        (_bad(_joint()), {"p": "bb"}, r"point 'p' names link 'bb', which does not exist; closest links: \['b'"),
        (_bad(""), {"p": "b"}, r"2 root links \['a', 'b'\]"),
        (_bad(_joint(axis="0 0 0")), {"p": "b"}, "joint 'j' has a zero-length <axis"),
        (_bad(_joint(axis="0 nan 1")), {"p": "b"}, r"joint 'j' <axis xyz> has non-finite numbers"),
        (_bad(_joint(limit='lower="1" upper="-1"')), {"p": "b"}, "joint 'j' has <limit lower=\"1\"> above upper"),
        (_bad(_joint(limit="")), {"p": "b"}, "lower = upper = 0 rad, so it cannot move"),
        (_bad(_joint(kind="planar")), {"p": "b"}, "the chain of point 'p' uses joint 'j' of type 'planar'"),
        (_bad('<joint name="j" type="revolute"><parent link="a"/><child link="b"/></joint>'), {"p": "b"},
         "joint 'j' .revolute. has no <limit>; URDF requires one"),
        (_bad(_joint()), ["b"], "points must map point names to links"),
        (_bad(_joint()), {"p": ("b", np.diag([1.0, 1.0, 2.0, 1.0]))}, "point 'p': offset rotation block is not"),
        (_bad(_joint(kind="fixed")), {"p": "b"}, "has no movable joint between it and the root"),
        (_bad(_joint(extra='<mimic joint="k"/>')), {"p": "b"}, "uses mimic joint 'j', which mimics 'k': no such joint"),
        (_bad(_joint()), {}, "give at least one point"),
        (_bad(_joint()), {"p": ("b", [1, 2])}, "offset must be"),
    ],
)
def test_bad_urdfs_raise_model_errors_naming_the_element(source: str, points: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        Robot.from_urdf(source, points)


def test_bad_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match=r"URDF file '.*missing.urdf' does not exist"):
        Robot.from_urdf(tmp_path / "missing.urdf", {"p": "b"})
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'/>", encoding="utf-8")
    with pytest.raises(ModelError, match=r"URDF file '.*broken.urdf' is not XML"):
        Robot.from_urdf(bad, {"p": "a"})
    with pytest.raises(ModelError, match=r"floating"):
        Robot.from_urdf(TORSO, {"head": "head"})
    with pytest.raises(ModelError, match="not below the root link 'chest'"):
        Robot.from_urdf(TORSO, {"p": "lift"}, root="chest")
    with pytest.raises(ModelError, match="root link 'chset' does not exist; closest links: \\['chest'"):
        Robot.from_urdf(TORSO, TORSO_POINTS, root="chset")
    chained = MIMIC.read_text().replace('<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0.6 0.8"/><mimic joint="coupled"/>')
    with pytest.raises(ModelError, match="mimic joint 'elbow', which mimics 'coupled', itself a mimic joint"):
        Robot.from_urdf(chained, {"tip": "tip"})
    crossed = MIMIC.read_text().replace('<mimic joint="finger_l_joint" multiplier="1.0"/>', '<mimic joint="yaw"/>')
    message = r"mimic joint 'finger_r_joint' \(prismatic\), which mimics 'yaw' \(revolute\)"
    with pytest.raises(ModelError, match=message):
        Robot.from_urdf(crossed, {"finger": "finger_r"})
    broken_xacro = tmp_path / "arm.xacro"
    xacro_ns = "http://www.ros.org/wiki/xacro"
    text = f'<robot name="x" xmlns:xacro="{xacro_ns}"><link name="${{nope}}"/></robot>'
    broken_xacro.write_text(text, encoding="utf-8")
    with pytest.raises(ModelError, match=r"xacro file '.*arm.xacro' cannot be expanded"):
        Robot.from_urdf(broken_xacro, {"p": "a"})


# -- the compiled kernel on URDF robots -----------------------------------------------------------------------


def _shifted_tasks(robot: Robot, q0: np.ndarray, shifts: dict[str, tuple[float, float, float]], n: int):
    tau = np.linspace(0, 1, n + 1)[:, None]
    return [TrackingTask(p, robot.position(p, q0) + np.asarray(s) * tau) for p, s in shifts.items()]


@pytest.mark.parametrize("controller", [OTC("exact"), OTC("thesis"), StrictHierarchy(order=(1, 0))],
                         ids=["otc-exact", "otc-thesis", "strict"])
@pytest.mark.parametrize("name", ["rail_arm", "two_arm_torso"])
def test_kernel_equals_reference_on_urdf_robots_with_prismatic_joints(controller, name: str) -> None:
    if name == "rail_arm":
        robot = rail_arm()
        shifts = {"tool": (0.15, -0.1, 0.1), "fore": (-0.1, 0.1, -0.05)}
    else:
        # A motion that stays well conditioned: where the stacks chatter against a joint limit or pass close to a
        # singularity, rounding differences between any two implementations grow, and the comparison says nothing.
        robot = torso()
        shifts = {"left": (0.02, -0.02, 0.13), "right": (0.1, 0.04, 0.06)}
    q0 = start_configuration(robot)
    n = 150
    plan = RolloutPlan(robot, _shifted_tasks(robot, q0, shifts, n), controller, q0, 0.01, n)
    params = np.random.default_rng(9).uniform(-5, 5, plan.n_params) if plan.n_params else None
    fast, slow = plan.run(params), plan.run(params, implementation="numpy")
    for field in ("q", "qdot", "points", "errors"):
        np.testing.assert_allclose(getattr(fast, field), getattr(slow, field), rtol=0, atol=1e-9, err_msg=field)
    assert np.ptp(fast.q[:, 0]) > 1e-3, "the prismatic joint should move"
    pos, jac = plan.kinematics(fast.q[-1])
    for i, task in enumerate(plan.tasks):
        np.testing.assert_allclose(pos[i], robot.position(task.point, fast.q[-1]), atol=1e-14)
        np.testing.assert_allclose(jac[i], robot.jacobian(task.point, fast.q[-1]), atol=1e-14)


def test_velocity_limits_bound_each_joint_in_its_own_units() -> None:
    robot = rail_arm()
    q0 = start_configuration(robot)
    n = 100
    # Fast references: the unbounded controller would need well over every joint's limit.
    tasks = _shifted_tasks(robot, q0, {"tool": (0.6, -0.4, 0.3), "fore": (-0.3, 0.3, -0.2)}, n)
    plan = RolloutPlan(robot, tasks, StrictHierarchy(max_joint_speed=3.0), q0, 0.01, n)
    np.testing.assert_array_equal(plan.joint_speed_bounds, [0.5, 2.0, 2.0, 2.5, 3.0, 3.0])
    for impl in ("compiled", "numpy"):
        run = plan.run(implementation=impl)
        ratio = np.abs(run.qdot) / plan.joint_speed_bounds
        assert ratio.max() <= 1.0 + 1e-9
        assert ratio.max() > 0.99, "the bound should be reached"
    # Without a controller bound the file's limits still hold; without either, the same motion exceeds them.
    files_only = RolloutPlan(robot, tasks, StrictHierarchy(max_joint_speed=np.inf), q0, 0.01, n)
    np.testing.assert_array_equal(files_only.joint_speed_bounds, robot.velocity_limits)
    assert (np.abs(files_only.run().qdot) / robot.velocity_limits).max() <= 1.0 + 1e-9
    bare = Robot("bare", robot.points, robot.joint_limits, robot.joint_names)
    free = RolloutPlan(bare, tasks, StrictHierarchy(max_joint_speed=np.inf), q0, 0.01, n)
    assert (np.abs(free.run().qdot) / robot.velocity_limits).max() > 1.0


def test_equal_bounds_keep_the_scalar_speed_scale_bit_for_bit() -> None:
    from softprio.control.solve import speed_scale

    rng = np.random.default_rng(10)
    for _ in range(200):
        h, d = rng.normal(size=7), rng.normal(size=7) * 3
        assert speed_scale(h, d, 2.0) == speed_scale(h, d, np.full(7, 2.0))


# -- cross-check with Pinocchio's own URDF loader ---------------------------------------------------------------


def _pinocchio_kinematics(urdf: Path, robot: Robot, points: dict[str, str]):
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(urdf.read_text())
    data = model.createData()
    frames = {p: model.getFrameId(link, pin.BODY) for p, link in points.items()}
    joints = [model.joints[model.getJointId(n)] for n in robot.joint_names]

    def at(q: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        qp = pin.neutral(model)
        for joint, value in zip(joints, q, strict=True):
            if joint.nq == 2:  # continuous joint: (cos, sin)
                qp[joint.idx_q : joint.idx_q + 2] = (np.cos(value), np.sin(value))
            else:
                qp[joint.idx_q] = value
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        out = {}
        for p, fid in frames.items():
            jac = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            out[p] = (data.oMf[fid].translation.copy(), jac[:, [j.idx_v for j in joints]])
        return out

    return at


@pytest.mark.parametrize(
    ("urdf", "points"),
    [
        (panda_urdf_path(), {"ee": "panda_link8", "elbow": "panda_link4"}),
        (RAIL, {"tool": "tool", "fore": "fore"}),
        (TORSO, TORSO_POINTS),
        (KUKA_URDF, {"ee": "tool", "elbow": "l4"}),
    ],
    ids=["panda", "rail_arm", "two_arm_torso", "kuka_urdf"],
)
def test_positions_and_jacobians_match_pinocchio(urdf: Path, points: dict[str, str]) -> None:
    robot = Robot.from_urdf(urdf, points)
    peer = _pinocchio_kinematics(urdf, robot, points)
    worst = 0.0
    for q in random_q(robot, 25, seed=11):
        theirs = peer(q)
        for p in points:
            pos, jac = theirs[p]
            worst = max(worst, np.abs(robot.position(p, q) - pos).max(),
                        np.abs(robot.geometric_jacobian(p, q) - jac).max())
    assert worst <= 1e-9


# -- mimic joints ---------------------------------------------------------------------------------------------


def test_mimic_joints_move_with_the_joint_they_mimic() -> None:
    robot = Robot.from_urdf(MIMIC, MIMIC_POINTS)
    # "coupled" and "finger_r_joint" are no robot joints of their own; "finger_l_joint" drives the right finger
    assert robot.joint_names == ["yaw", "lift", "elbow", "wrist", "finger_l_joint"]
    tip = robot.chain("tip")
    assert tip.joint_indices.tolist() == [0, 1, 1, 2, 3]
    np.testing.assert_array_equal(tip.multipliers, [1.0, 1.0, -0.5, 1.0, 1.0])
    np.testing.assert_array_equal(tip.offsets, [0.0, 0.0, 0.1, 0.0, 0.0])
    # the same motion written out: "coupled" at -0.5 q_lift + 0.1
    explicit = MIMIC.read_text().replace('<mimic joint="lift" multiplier="-0.5" offset="0.1"/>', "")
    free = Robot.from_urdf(explicit, {"tip": "tip"})
    assert free.joint_names == ["yaw", "lift", "coupled", "elbow", "wrist"]
    for q in random_q(robot, 10, seed=12):
        q_free = np.array([q[0], q[1], -0.5 * q[1] + 0.1, q[2], q[3]])
        np.testing.assert_allclose(robot.pose("tip", q), free.pose("tip", q_free), atol=1e-15)
        jac_free = free.geometric_jacobian("tip", q_free)
        expected = np.column_stack([jac_free[:, 0], jac_free[:, 1] - 0.5 * jac_free[:, 2], jac_free[:, 3:]])
        np.testing.assert_allclose(robot.geometric_jacobian("tip", q)[:, :4], expected, atol=1e-15)
        # the right finger slides with the left one's joint value
        d = np.zeros(5)
        d[4] = 0.01
        moved = robot.position("finger", q + d) - robot.position("finger", q)
        np.testing.assert_allclose(np.linalg.norm(moved), 0.01, atol=1e-15)


def test_kernel_equals_reference_with_mimic_joints() -> None:
    robot = Robot.from_urdf(MIMIC, MIMIC_POINTS)
    q0 = np.array([0.3, 0.5, 0.8, 0.4, 0.02])  # bent, away from the singular stretched pose
    n = 120
    for controller, shifts in itertools.product(
        (OTC("exact"), OTC("thesis"), StrictHierarchy()),
        ({"tip": (0.03, 0.04, -0.03), "finger": (0.02, 0.03, -0.02)},
         {"tip": (0.03, 0.04, -0.03), "mid": (-0.02, 0.02, 0.02)}),
    ):
        tasks = _shifted_tasks(robot, q0, shifts, n)
        plan = RolloutPlan(robot, tasks, controller, q0, 0.01, n)
        params = np.random.default_rng(13).uniform(-5, 5, plan.n_params) if plan.n_params else None
        fast, slow = plan.run(params), plan.run(params, implementation="numpy")
        np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.errors, slow.errors, rtol=0, atol=1e-9)
        for q in fast.q[::30]:
            pos, jac = plan.kinematics(q)
            for i, task in enumerate(plan.tasks):
                np.testing.assert_allclose(jac[i], robot.jacobian(task.point, q), atol=1e-14)
                np.testing.assert_allclose(robot.positions(task.point, q[None])[0], pos[i], atol=1e-14)
