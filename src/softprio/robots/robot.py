"""Robots: joints, named points and their kinematics.

A :class:`Robot` has ``n`` revolute joints and named *points* (end effector, elbow, hands). Each point is a
:class:`~softprio.robots.chain.SerialChain` whose joints map onto robot joint indices, so two arms can share
torso joints. All quantities are in the robot's base frame, metres and radians.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import InputError, ModelError
from softprio.robots.chain import Convention, DHTable, SerialChain

Array = NDArray[np.float64]


def closest_name_hint(name: str, valid: Sequence[str]) -> str:
    """A ``"; did you mean 'x'?"`` suffix for an unknown name, or an empty string."""
    match = difflib.get_close_matches(name, list(valid), n=1)
    return f"; did you mean {match[0]!r}?" if match else ""


class Robot:
    """A robot with revolute joints and named points.

    Args:
        name: a short identifier, e.g. ``"kuka_lwr4"``.
        points: point name → chain. Chain joint indices refer to robot joints ``0 … n-1``.
        joint_limits: shape (n, 2), ``[lower, upper]`` per joint [rad]; default ±inf.
        joint_names: one name per joint (default ``q0 … q{n-1}``).
        n_joints: number of joints; default one more than the largest index used by any point.
    """

    def __init__(
        self,
        name: str,
        points: Mapping[str, SerialChain],
        joint_limits: ArrayLike | None = None,
        joint_names: Sequence[str] | None = None,
        n_joints: int | None = None,
    ) -> None:
        if not points:
            raise ModelError("a robot needs at least one point")
        for pname, chain in points.items():
            if not isinstance(chain, SerialChain):
                raise ModelError(f"point {pname!r} must be a SerialChain, got {type(chain).__name__}")
        used = max(int(c.joint_indices.max()) for c in points.values()) + 1
        n = used if n_joints is None else int(n_joints)
        if n < used:
            raise ModelError(f"n_joints={n} but point chains use joint index {used - 1}")
        if joint_limits is None:
            limits = np.tile([-np.inf, np.inf], (n, 1))
        else:
            limits = np.array(joint_limits, dtype=float)
            if limits.shape != (n, 2):
                raise ModelError(f"joint_limits must have shape ({n}, 2), got {limits.shape}")
            if np.any(np.isnan(limits)) or np.any(limits[:, 0] >= limits[:, 1]):
                bad = [i for i in range(n) if not limits[i, 0] < limits[i, 1]]
                raise ModelError(f"joint_limits need lower < upper; violated at joints {bad}")
        names = [f"q{i}" for i in range(n)] if joint_names is None else list(joint_names)
        if len(names) != n:
            raise ModelError(f"joint_names has {len(names)} names for {n} joints")
        self.name = name
        self.n_joints = n
        self.points: dict[str, SerialChain] = dict(points)
        self.joint_limits: Array = limits
        self.joint_limits.setflags(write=False)
        self.joint_names: list[str] = names

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, n_joints={self.n_joints}, points={self.point_names})"

    @property
    def point_names(self) -> list[str]:
        """Names of the robot's points, in definition order."""
        return list(self.points)

    @classmethod
    def from_dh(
        cls,
        table: DHTable,
        convention: Convention = "standard",
        base: ArrayLike | None = None,
        tool: ArrayLike | None = None,
        joint_limits: ArrayLike | None = None,
        name: str = "custom",
        point: str = "ee",
        extra_points: Mapping[str, int | tuple[int, ArrayLike]] | None = None,
    ) -> Robot:
        """A single-chain robot from a user's DH table.

        Args:
            table: rows ``(d, a, alpha[, offset])`` [m, rad] or :class:`DHLink` objects.
            convention: ``"standard"`` or ``"modified"`` (Craig), see :mod:`softprio.robots.chain`.
            base, tool: 4×4 transforms (default identity).
            joint_limits: shape (n, 2) [rad].
            point: name of the point at the end of the chain (after ``tool``).
            extra_points: further points on the same chain: name → number of leading rows ``k``, or
                ``(k, tool_k)`` with a tool transform of their own; e.g. ``{"elbow": 3}``.
        """
        rows = list(table)
        points = {point: SerialChain.from_dh(rows, convention, base, tool)}
        for pname, spec in (extra_points or {}).items():
            k, ptool = (spec, None) if isinstance(spec, int) else (int(spec[0]), spec[1])
            if not 1 <= k <= len(rows):
                raise ModelError(f"extra point {pname!r} uses {k} rows; the table has {len(rows)}")
            points[pname] = SerialChain.from_dh(rows[:k], convention, base, ptool)
        return cls(name, points, joint_limits=joint_limits, n_joints=len(rows))

    # -- input checks -----------------------------------------------------------------------------------------

    def chain(self, point: str) -> SerialChain:
        """The chain of ``point``; an unknown name raises :class:`InputError` naming the valid ones."""
        try:
            return self.points[point]
        except (KeyError, TypeError):
            raise InputError(
                f"unknown point {point!r} for robot {self.name!r}; expected one of {self.point_names}"
                + closest_name_hint(str(point), self.point_names)
            ) from None

    def check_q(self, q: ArrayLike) -> Array:
        """``q`` as a float array of shape (n,), or :class:`InputError` if its length or values are wrong."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (self.n_joints,):
            raise InputError(
                f"q must have shape ({self.n_joints},) for robot {self.name!r}, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            bad = np.flatnonzero(~np.isfinite(arr)).tolist()
            raise InputError(f"q must be finite; non-finite entries at joints {bad}")
        return arr

    def within_limits(self, q: ArrayLike, tol: float = 0.0) -> bool:
        """Whether ``q`` lies within the joint limits (widened by ``tol`` [rad])."""
        arr = self.check_q(q)
        return bool(np.all(arr >= self.joint_limits[:, 0] - tol) and np.all(arr <= self.joint_limits[:, 1] + tol))

    # -- kinematics -------------------------------------------------------------------------------------------

    def pose(self, point: str, q: ArrayLike) -> Array:
        """Pose of ``point`` in the base frame, shape (4, 4), translation in [m]."""
        chain = self.chain(point)
        arr = self.check_q(q)
        return chain.frames(arr[chain.joint_indices])[1]

    def position(self, point: str, q: ArrayLike) -> Array:
        """Position of ``point`` in the base frame, shape (3,) [m]."""
        return self.pose(point, q)[:3, 3].copy()

    def geometric_jacobian(self, point: str, q: ArrayLike) -> Array:
        """Geometric Jacobian of ``point`` in the base frame, shape (6, n).

        Rows 0–2 map joint rates to linear velocity [m/s], rows 3–5 to angular velocity [rad/s]. For chain joint
        ``i`` with axis ``z_i`` and origin ``o_i`` the column is ``[z_i × (p − o_i); z_i]``; columns of robot
        joints that are not in the chain are exactly zero, and so is the linear part of the last joint's column
        when the point lies on that joint's axis.
        """
        chain = self.chain(point)
        arr = self.check_q(q)
        axes, pose = chain.frames(arr[chain.joint_indices])
        p = pose[:3, 3]
        jac = np.zeros((6, self.n_joints))
        for i, j in enumerate(chain.joint_indices):
            z, o = axes[i, 0], axes[i, 1]
            jac[:3, j] = np.cross(z, p - o)
            jac[3:, j] = z
        if not chain.last_joint_moves_point:
            jac[:3, chain.joint_indices[-1]] = 0.0
        return jac

    def jacobian(self, point: str, q: ArrayLike) -> Array:
        """Position Jacobian of ``point`` in the base frame, shape (3, n) [m/rad]."""
        return self.geometric_jacobian(point, q)[:3]
