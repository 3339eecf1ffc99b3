"""Built-in reference paths of the KUKA and Panda experiments (the thesis does not give its original trajectories).

Both paths are the images of smooth joint-space motions, so each is trackable on its own by construction; they
are chosen to conflict when tracked together. From the start configuration

    KUKA_START = (0°, 40°, 0°, −80°, 0°, 40°, 0°)

- ``kuka-ee``: the end effector follows the motion q(t) = KUKA_START + s(t) · (30°, −10°, 0°, 30°, 0°, 0°, 0°),
  a sweep of about 0.45 m to the side and down;
- ``kuka-elbow``: the elbow follows q(t) = KUKA_START + s(t) · (−30°, 10°, 0°, 0°, 0°, 0°, 0°), a turn the
  other way;

with the minimum-jerk time law s(t) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t / T over the horizon T. The first motion turns the
base one way, the second the other way: tracked alone each has a summed error of 0.02 m or less over 200 steps;
as a strict hierarchy (exact form, 2 rad/s), the lower task's summed error is 3.1 m (end effector on top) or
5.7 m (elbow on top).

The Panda paths (``panda-ee``, ``panda-elbow``) are built the same way from the ready pose
:data:`~softprio.robots.builtin.PANDA_READY` with the motions :data:`PANDA_EE_MOTION_DEG` (the flange reaches
forward and to the side, 0.21 m) and :data:`PANDA_ELBOW_MOTION_DEG` (the elbow swings the other way,
0.13 m). Tracked alone each has a summed error of 0.03 m or less; as a strict hierarchy (exact form, 2 rad/s) the
lower task's summed error is 6.1 m (flange on top) or 5.8 m (elbow on top). The Panda's elbow (link 4's origin)
keeps a fixed distance from the shoulder, so like the KUKA's its position Jacobian has rank 2.

The elbow point lies on a sphere of radius 0.4 m around the shoulder (the axis crossing of joints 1 and 2, at
height 0.31 m): :data:`KUKA_ELBOW_SPHERE`. Kinesthetic demonstrations recorded at the elbow lie on it too.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from softprio.errors import ConfigError
from softprio.robots.builtin import PANDA_READY, start_configuration
from softprio.robots.robot import Robot

Array = NDArray[np.float64]

KUKA_EE_MOTION_DEG = (30.0, -10.0, 0.0, 30.0, 0.0, 0.0, 0.0)
KUKA_ELBOW_MOTION_DEG = (-30.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0)

PANDA_EE_MOTION_DEG = (30.0, 15.0, 0.0, 20.0, 0.0, 0.0, 0.0)
PANDA_ELBOW_MOTION_DEG = (-20.0, -20.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: (centre [m], radius [m]) of the sphere the KUKA elbow lives on.
KUKA_ELBOW_SPHERE = (np.array([0.0, 0.0, 0.31]), 0.4)


def _min_jerk_time_law(n_steps: int) -> Array:
    tau = np.linspace(0.0, 1.0, n_steps + 1)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def joint_motion_path(robot: Robot, point: str, start: Array, motion: Array, n_steps: int) -> Array:
    """Positions of ``point`` along q(t) = start + s(t)·motion, shape (n_steps + 1, 3) [m]."""
    s = _min_jerk_time_law(n_steps)[:, None]
    return np.array([robot.position(point, q) for q in start + s * motion])


def _kuka_ee(robot: Robot, n_steps: int) -> Array:
    return joint_motion_path(robot, "ee", start_configuration(robot), np.deg2rad(KUKA_EE_MOTION_DEG), n_steps)


def _kuka_elbow(robot: Robot, n_steps: int) -> Array:
    return joint_motion_path(robot, "elbow", start_configuration(robot), np.deg2rad(KUKA_ELBOW_MOTION_DEG), n_steps)


def _panda(point: str, motion_deg: tuple[float, ...]) -> Callable[[Robot, int], Array]:
    def path(robot: Robot, n_steps: int) -> Array:
        return joint_motion_path(robot, point, np.array(PANDA_READY), np.deg2rad(motion_deg), n_steps)

    return path


#: name -> (robot it is defined for, factory).
BUILTIN_PATHS: dict[str, tuple[str, Callable[[Robot, int], Array]]] = {
    "kuka-ee": ("kuka_lwr4", _kuka_ee),
    "kuka-elbow": ("kuka_lwr4", _kuka_elbow),
    "panda-ee": ("panda", _panda("ee", PANDA_EE_MOTION_DEG)),
    "panda-elbow": ("panda", _panda("elbow", PANDA_ELBOW_MOTION_DEG)),
}


def builtin_path(name: str, robot: Robot, n_steps: int) -> Array:
    """A built-in reference path sampled at n_steps + 1 instants, shape (n_steps + 1, 3) [m]."""
    try:
        robot_name, factory = BUILTIN_PATHS[name]
    except KeyError:
        raise ConfigError(f"unknown built-in path {name!r}; expected one of {list(BUILTIN_PATHS)} or a file") from None
    if robot.name != robot_name:
        raise ConfigError(f"built-in path {name!r} is defined for robot {robot_name!r}, not {robot.name!r}")
    return factory(robot, n_steps)


def project_to_sphere(points: Array, center: Array, radius: float) -> Array:
    """Radial projection of points (..., 3) onto the sphere of ``radius`` [m] around ``center``."""
    d = points - center
    return center + radius * d / np.linalg.norm(d, axis=-1, keepdims=True)
