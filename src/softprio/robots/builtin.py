"""The built-in robots: the thesis's KUKA LWR IV+ and two-arm NAO (DH tables), and the Franka Emika Panda (URDF).

Sources: thesis tables 3.1–3.4 and the notes on how to read them; Franka's published kinematic parameters and
joint limits for the Panda (``softprio/robots/data/panda.urdf``). Lengths in metres, angles in radians.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from softprio.robots.chain import SerialChain
from softprio.robots.robot import Robot
from softprio.robots.transforms import trans

_PI2 = np.pi / 2

#: KUKA LWR IV+ standard DH rows (d, a, alpha), thesis table 3.1; base Tz(0.11), tool Tz(0.18).
KUKA_LWR4_DH: tuple[tuple[float, float, float], ...] = (
    (0.2, 0.0, _PI2),
    (0.0, 0.0, -_PI2),
    (0.4, 0.0, -_PI2),
    (0.0, 0.0, _PI2),
    (0.39, 0.0, _PI2),
    (0.0, 0.0, -_PI2),
    (0.078, 0.0, 0.0),
)

#: KUKA LWR IV+ joint limits (data sheet): ±170° on joints 1, 3, 5, 7 and ±120° on joints 2, 4, 6.
KUKA_LWR4_LIMITS = np.deg2rad(
    [[-170, 170], [-120, 120], [-170, 170], [-120, 120], [-170, 170], [-120, 120], [-170, 170]]
).astype(float)


def kuka_lwr4() -> Robot:
    """The KUKA LWR IV+ (7 joints) with points ``"ee"`` (flange + 0.18 m tool) and ``"elbow"``.

    The elbow is the frame after joint 3 (thesis table 3.2): it lies on joint 3's axis, so its position
    Jacobian has rank 2 at every configuration and its third column is zero.
    At q = 0 the end effector is at [0, 0, 1.358] and the elbow at [0, 0, 0.71].
    """
    base = trans(z=0.11)
    ee = SerialChain.from_dh(KUKA_LWR4_DH, "standard", base=base, tool=trans(z=0.18))
    elbow = SerialChain.from_dh(KUKA_LWR4_DH[:3], "standard", base=base)
    return Robot(
        "kuka_lwr4",
        {"ee": ee, "elbow": elbow},
        joint_limits=KUKA_LWR4_LIMITS,
        joint_names=[f"a{i}" for i in range(1, 8)],
    )


def _nao_arm_table(side: int) -> list[tuple[float, float, float, float]]:
    """Rows (d, a, alpha, offset) of one NAO arm chain in modified DH; ``side`` +1 left, -1 right.

    Thesis tables 3.3/3.4 with row 4's alpha read as +pi/2 (as printed it is 0, which makes two joint axes
    coincide); with that reading the zero-position hands land where the thesis says they do.
    """
    return [
        (0.0, 0.0, -_PI2, 0.0),  # torso pitch (bend over), shared
        (0.1, 0.0, _PI2, 0.0),  # torso yaw (turn), shared
        (side * 0.098, 0.0, -_PI2, 0.0),  # ShoulderPitch
        (0.0, 0.0, _PI2, _PI2),  # ShoulderRoll
        (0.105, side * 0.015, _PI2, 0.0),  # ElbowYaw
        (0.0, 0.0, -_PI2, 0.0),  # ElbowRoll
    ]


#: Hand tool transform of thesis tables 3.3/3.4 (rotation -90° about z, 0.1137 m along -y of the last frame).
NAO_HAND_TOOL = np.array([[0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, -0.1137], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])

#: Torso limits (a modelling choice, NAO has no torso joints): ±pi/4 rad (±45°) for both the bend and the turn.
NAO_TORSO_LIMIT = np.pi / 4

NAO_JOINT_NAMES = [
    "TorsoPitch",
    "TorsoYaw",
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "RShoulderPitch",
    "RShoulderRoll",
    "RElbowYaw",
    "RElbowRoll",
]


def _nao_limits(torso_limit: float) -> np.ndarray:
    """Joint limits in :data:`NAO_JOINT_NAMES` order.

    The DH joint variables of the arm joints coincide with NAO's own joint angles (same axes and signs at the
    zero pose: ShoulderPitch +y, ShoulderRoll +z, ElbowYaw +x, ElbowRoll +z), so NAO's published limits apply
    unchanged. Note that NAO's ElbowRoll range excludes 0 by 0.03491 rad (2°).
    """
    t = float(torso_limit)
    return np.array(
        [
            [-t, t],
            [-t, t],
            [-2.08567, 2.08567],
            [-0.31416, 1.32645],
            [-2.08567, 2.08567],
            [-1.54462, -0.03491],
            [-2.08567, 2.08567],
            [-1.32645, 0.31416],
            [-2.08567, 2.08567],
            [0.03491, 1.54462],
        ]
    )


def nao_two_arms(torso_limit: float = NAO_TORSO_LIMIT) -> Robot:
    """A two-arm NAO (10 joints) with points ``"left_hand"`` and ``"right_hand"``.

    Joint order: the two shared torso joints (pitch, yaw), the four left-arm joints (ShoulderPitch,
    ShoulderRoll, ElbowYaw, ElbowRoll), the four right-arm joints. Each hand is a six-joint modified-DH chain
    (thesis tables 3.3/3.4, row 4's alpha read as +pi/2) whose first two joints are the shared torso joints.
    At q = 0 the hands are at [0.2187, ±0.113, 0.1] with identity orientation.

    Args:
        torso_limit: symmetric limit of both torso joints [rad]. NAO has no torso joints: the thesis adds two
            to couple the arms. ±pi/4 (45°) is our modelling choice: a human-like bend and turn, inside what NAO's
            hip joints can produce (HipYawPitch spans about -65°..42°, HipPitch about -88°..28°). It is the
            smallest round value with which each hand can reach the thesis's target on its own (the right target
            lies 0.24 m from the right shoulder, beyond the 0.22 m arm, so it needs the torso): measured best
            single-hand errors 0.06 mm (left) and 0.95 mm (right); with ±0.5 rad the right hand gets no closer
            than 5.9 mm.
    """
    left = SerialChain.from_dh(_nao_arm_table(+1), "modified", tool=NAO_HAND_TOOL, joint_indices=[0, 1, 2, 3, 4, 5])
    right = SerialChain.from_dh(_nao_arm_table(-1), "modified", tool=NAO_HAND_TOOL, joint_indices=[0, 1, 6, 7, 8, 9])
    return Robot(
        "nao_two_arms",
        {"left_hand": left, "right_hand": right},
        joint_limits=_nao_limits(torso_limit),
        joint_names=NAO_JOINT_NAMES,
    )


def nao_start_configuration(robot: Robot) -> np.ndarray:
    """The NAO's zero pose moved into the joint limits: q = 0 except ElbowRoll at ∓0.03491 rad.

    NAO's elbow-roll range excludes 0, so the thesis's zero position is 2° outside it; we start at the nearest
    configuration inside the limits. The hands then start within 2 mm of the thesis's start points.
    """
    return start_configuration(robot)


def panda_urdf_path() -> Path:
    """Path of the Panda URDF shipped inside the package (kinematics only)."""
    return Path(str(resources.files("softprio.robots").joinpath("data", "panda.urdf")))


def panda() -> Robot:
    """The Franka Emika Panda (7 revolute joints) from its URDF, with points ``"ee"`` (the flange, link 8) and
    ``"elbow"`` (link 4's origin, on joint 4's axis: moved by joints 1–3 only).

    Joint limits, velocity limits (2.175 rad/s on joints 1–4, 2.61 rad/s on 5–7) and torque limits are Franka's.
    At the ready pose :data:`PANDA_READY` the flange is at [0.307, 0, 0.590] pointing down.
    """
    return Robot.from_urdf(panda_urdf_path(), {"ee": "panda_link8", "elbow": "panda_link4"}, name="panda")


#: KUKA start configuration of the built-in scenarios [deg]: elbow bent, end effector in front of the robot.
KUKA_START_DEG = (0.0, 40.0, 0.0, -80.0, 0.0, 40.0, 0.0)

#: The Panda's ready pose [rad] (Franka's usual home configuration), the start of the Panda scenarios.
PANDA_READY = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)


def mid_range_configuration(robot: Robot) -> np.ndarray:
    """The middle of every joint's range [rad, m]; 0 for a joint without limits, clipped to a half-open range."""
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    both = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(both, 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)), 0.0)
    return np.clip(mid, lo, hi)


def start_configuration(robot: Robot) -> np.ndarray:
    """The default start configuration of a robot [rad, m].

    KUKA: :data:`KUKA_START_DEG`; NAO: :func:`nao_start_configuration` (its zero pose moved into the limits);
    Panda: :data:`PANDA_READY` on its arm joints ``panda_joint1`` … ``panda_joint7`` (whatever other joints, such
    as the fingers, the loaded model has: those at mid-range); any other robot: the middle of its joint ranges
    (:func:`mid_range_configuration`), which keeps away from the zero pose, singular for many arms, and from the limits.
    """
    if robot.name == "kuka_lwr4":
        return np.deg2rad(KUKA_START_DEG)
    if robot.name == "nao_two_arms":
        return np.clip(np.zeros(robot.n_joints), robot.joint_limits[:, 0], robot.joint_limits[:, 1])
    q = mid_range_configuration(robot)
    if robot.name == "panda":
        for k, value in enumerate(PANDA_READY):
            name = f"panda_joint{k + 1}"
            if name in robot.joint_names:
                q[robot.joint_names.index(name)] = value
    return q


BUILTIN_ROBOTS = {"kuka_lwr4": kuka_lwr4, "nao_two_arms": nao_two_arms, "panda": panda}
