"""Robot models: forward kinematics, Jacobians, joint maps, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from softprio import InputError, ModelError
from softprio.robots import DHLink, Robot, SerialChain, kuka_lwr4, nao_start_configuration, nao_two_arms
from softprio.robots.transforms import rot_x, rot_z, trans

ROBOTS = {"kuka": kuka_lwr4(), "nao": nao_two_arms()}
CASES = [(name, point) for name, robot in ROBOTS.items() for point in robot.point_names]


def random_configurations(robot: Robot, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    return rng.uniform(lo, hi, size=(count, robot.n_joints))


def numeric_geometric_jacobian(robot: Robot, point: str, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences: position rows directly, rotation rows from (R(q+h) − R(q−h)) Rᵀ / 2h."""
    jac = np.zeros((6, robot.n_joints))
    rot = robot.pose(point, q)[:3, :3]
    for j in range(robot.n_joints):
        dq = np.zeros(robot.n_joints)
        dq[j] = h
        tp, tm = robot.pose(point, q + dq), robot.pose(point, q - dq)
        jac[:3, j] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        omega = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ rot.T
        jac[3:, j] = [omega[2, 1], omega[0, 2], omega[1, 0]]
    return jac


@pytest.mark.parametrize(("robot_name", "point"), CASES)
def test_jacobian_matches_central_differences(robot_name: str, point: str) -> None:
    robot = ROBOTS[robot_name]
    for q in random_configurations(robot, 20, seed=1):
        numeric = numeric_geometric_jacobian(robot, point, q)
        np.testing.assert_allclose(robot.geometric_jacobian(point, q), numeric, atol=1e-8)
        np.testing.assert_array_equal(robot.jacobian(point, q), robot.geometric_jacobian(point, q)[:3])


def test_zero_configuration_positions() -> None:
    kuka, nao = ROBOTS["kuka"], ROBOTS["nao"]
    np.testing.assert_allclose(kuka.position("ee", np.zeros(7)), [0, 0, 1.358], atol=1e-12)
    np.testing.assert_allclose(kuka.position("elbow", np.zeros(7)), [0, 0, 0.71], atol=1e-12)
    np.testing.assert_allclose(kuka.pose("ee", np.zeros(7))[:3, :3], np.eye(3), atol=1e-12)
    for point, y in (("left_hand", 0.113), ("right_hand", -0.113)):
        np.testing.assert_allclose(nao.position(point, np.zeros(10)), [0.2187, y, 0.1], atol=1e-12)
        np.testing.assert_allclose(nao.pose(point, np.zeros(10))[:3, :3], np.eye(3), atol=1e-12)


def test_kuka_elbow_jacobian_has_rank_two_and_zero_columns() -> None:
    kuka = ROBOTS["kuka"]
    for q in random_configurations(kuka, 10, seed=2):
        jac = kuka.jacobian("elbow", q)
        assert np.linalg.matrix_rank(jac, tol=1e-9) == 2
        assert np.all(jac[:, 2:] == 0.0)
        assert np.linalg.matrix_rank(kuka.jacobian("ee", q), tol=1e-9) == 3


def test_nao_shared_torso_and_separate_arms() -> None:
    nao = ROBOTS["nao"]
    for q in random_configurations(nao, 10, seed=3):
        left, right = nao.geometric_jacobian("left_hand", q), nao.geometric_jacobian("right_hand", q)
        # Torso joints move both hands.
        assert np.all(np.linalg.norm(left[:, :2], axis=0) > 1e-6)
        assert np.all(np.linalg.norm(right[:, :2], axis=0) > 1e-6)
        # Each arm's joints move only its own hand: the other hand's columns are exactly zero.
        assert np.all(left[:, 6:] == 0.0) and np.all(np.linalg.norm(left[:, 2:6], axis=0) > 1e-6)
        assert np.all(right[:, 2:6] == 0.0) and np.all(np.linalg.norm(right[:, 6:], axis=0) > 1e-6)
        assert np.linalg.matrix_rank(left, tol=1e-9) == 6


def test_nao_start_configuration_inside_limits_and_near_thesis_start() -> None:
    nao = ROBOTS["nao"]
    q0 = nao_start_configuration(nao)
    assert nao.within_limits(q0)
    assert np.linalg.norm(nao.position("left_hand", q0) - [0.2187, 0.113, 0.1]) < 0.005


def test_joint_limits_shape_and_values() -> None:
    kuka, nao = ROBOTS["kuka"], ROBOTS["nao"]
    assert kuka.joint_limits.shape == (7, 2) and nao.joint_limits.shape == (10, 2)
    np.testing.assert_allclose(np.rad2deg(kuka.joint_limits[:, 1]), [170, 120, 170, 120, 170, 120, 170])
    np.testing.assert_allclose(nao.joint_limits[5], [-1.54462, -0.03491])
    np.testing.assert_allclose(nao.joint_limits[9], [0.03491, 1.54462])
    assert not nao.within_limits(np.zeros(10))


def test_standard_and_modified_conventions_match_their_definitions() -> None:
    rng = np.random.default_rng(4)
    table = rng.uniform(-1, 1, size=(4, 4))
    q = rng.uniform(-np.pi, np.pi, size=4)
    expected_std, expected_mod = np.eye(4), np.eye(4)
    for (d, a, alpha, off), qi in zip(table, q, strict=True):
        expected_std = expected_std @ rot_z(qi + off) @ trans(z=d) @ trans(x=a) @ rot_x(alpha)
        expected_mod = expected_mod @ rot_x(alpha) @ trans(x=a) @ rot_z(qi + off) @ trans(z=d)
    for convention, expected in (("standard", expected_std), ("modified", expected_mod)):
        robot = Robot.from_dh(table, convention=convention)  # type: ignore[arg-type]
        np.testing.assert_allclose(robot.pose("ee", q), expected, atol=1e-12)


def test_user_robot_from_dh_with_extra_point_matches_builtin() -> None:
    from softprio.robots.builtin import KUKA_LWR4_DH, KUKA_LWR4_LIMITS

    robot = Robot.from_dh(
        [DHLink(*row) for row in KUKA_LWR4_DH],
        base=trans(z=0.11),
        tool=trans(z=0.18),
        joint_limits=KUKA_LWR4_LIMITS,
        extra_points={"elbow": 3},
    )
    kuka = ROBOTS["kuka"]
    for q in random_configurations(kuka, 5, seed=5):
        for point in ("ee", "elbow"):
            np.testing.assert_allclose(robot.jacobian(point, q), kuka.jacobian(point, q), atol=1e-14)


@pytest.mark.parametrize(
    ("q", "message"),
    [
        (np.zeros(6), r"q must have shape \(7,\) for robot 'kuka_lwr4', got shape \(6,\)"),
        (np.zeros((7, 1)), r"q must have shape \(7,\).*got shape \(7, 1\)"),
        (np.array([0, 0, np.nan, 0, 0, 0, np.inf]), r"non-finite entries at joints \[2, 6\]"),
    ],
)
def test_bad_configuration_raises(q: np.ndarray, message: str) -> None:
    with pytest.raises(InputError, match=message):
        ROBOTS["kuka"].position("ee", q)


def test_unknown_point_names_the_valid_ones() -> None:
    with pytest.raises(InputError, match=r"unknown point 'elbw'.*\['ee', 'elbow'\]; did you mean 'elbow'\?"):
        ROBOTS["kuka"].jacobian("elbw", np.zeros(7))


@pytest.mark.parametrize(
    ("table", "kwargs", "message"),
    [
        ([], {}, "DH table is empty"),
        ([(0.1, 0.0)], {}, r"DH row 0 must have 3 values \(d, a, alpha\) or 4"),
        ([(0.1, 0.0, 0.0), (np.nan, 0.0, 0.0)], {}, "DH row 1 contains non-finite values"),
        ([(0.1, 0.0, 0.0)], {"convention": "craig"}, "unknown DH convention 'craig'"),
        ([(0.1, 0.0, 0.0)], {"base": np.eye(3)}, r"base transform must be a 4x4.*\(3, 3\)"),
        ([(0.1, 0.0, 0.0)], {"tool": 2 * np.eye(4)}, "tool transform must have last row"),
        ([(0.1, 0.0, 0.0)], {"joint_limits": [[1.0, -1.0]]}, r"lower < upper; violated at joints \[0\]"),
        ([(0.1, 0.0, 0.0)], {"joint_limits": [[1.0, -1.0], [0, 1]]}, r"joint_limits must have shape \(1, 2\)"),
    ],
)
def test_malformed_models_raise(table: list, kwargs: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        Robot.from_dh(table, **kwargs)


def test_chain_rejects_repeated_joint_indices() -> None:
    with pytest.raises(ModelError, match=r"distinct non-negative integers, got \[0, 0\]"):
        SerialChain(np.tile(np.eye(4), (3, 1, 1)), [0.0, 0.0], [0, 0])
