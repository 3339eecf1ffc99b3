"""Rank of a point's position Jacobian: at a configuration, and generically (its largest over the joint space)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from softprio.robots.robot import Robot

Array = NDArray[np.float64]

#: Singular values below this fraction of the largest count as lost (σ_min / σ_max < 1e-6).
RELATIVE_RANK_TOL = 1e-6


def jacobian_rank(robot: Robot, point: str, q: Array) -> int:
    """Numerical rank of the position Jacobian (3, n) of ``point`` at ``q``."""
    sv = np.linalg.svd(robot.jacobian(point, q), compute_uv=False)
    return int(np.sum(sv > RELATIVE_RANK_TOL * max(float(sv[0]), 1e-12)))


def _random_configurations(robot: Robot, samples: int, seed: int) -> Array:
    """``samples`` seeded random configurations inside the joint limits (±π for an unlimited joint), (samples, n)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.joint_limits[:, 0]), robot.joint_limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(robot.joint_limits[:, 1]), robot.joint_limits[:, 1], np.pi)
    return rng.uniform(lo, hi, size=(samples, robot.n_joints))


def generic_rank(robot: Robot, point: str, samples: int = 8, seed: int = 0) -> int:
    """The largest rank of ``point``'s position Jacobian over seeded random configurations inside the limits
    (its rank almost everywhere: 2 for a point that keeps a fixed distance from a joint, such as an elbow)."""
    return max(jacobian_rank(robot, point, q) for q in _random_configurations(robot, samples, seed))


def idle_joints(robot: Robot, point: str, samples: int = 8, seed: int = 0) -> list[str]:
    """The joints of ``point``'s chain that do not move it at any of ``samples`` seeded random configurations (its
    Jacobian column is zero: the point lies on the joint's axis, as a link's origin often does on its own joint)."""
    moved = np.zeros(robot.n_joints)
    for q in _random_configurations(robot, samples, seed):
        moved = np.maximum(moved, np.linalg.norm(robot.jacobian(point, q), axis=0))
    scale = max(float(moved.max()), 1e-12)
    return [robot.joint_names[j] for j in robot.chain(point).joint_indices if moved[j] <= 1e-9 * scale]


def point_note(robot: Robot, point: str) -> str | None:
    """One line on a point whose Jacobian has rank below 3 everywhere (the joints that do not move it), or None."""
    rank = generic_rank(robot, point)
    if rank >= 3:
        return None
    idle = idle_joints(robot, point)
    why = f"; joints {idle} of its chain do not move it (it lies on their axes)" if idle else ""
    return (f"point {point!r} moves in {rank} directions only (its Jacobian has rank {rank} everywhere){why}: its "
            "tasks can follow a reference only on that surface; a point further out (a child link, or an offset) "
            "moves in all three")


def rank_deficient_points(robot: Robot, q: Array, points: Sequence[str]) -> dict[str, tuple[int, int]]:
    """Points whose Jacobian rank at ``q`` is below their generic rank: point → (rank at q, generic rank)."""
    out: dict[str, tuple[int, int]] = {}
    for point in points:
        rank, generic = jacobian_rank(robot, point, q), generic_rank(robot, point)
        if rank < generic:
            out[point] = (rank, generic)
    return out
