"""Robots: joints, named points and their kinematics.

A :class:`Robot` has ``n`` revolute or prismatic joints and named *points* (end effector, elbow, hands). Each point
is a :class:`~softprio.robots.chain.SerialChain` whose joints map onto robot joint indices, so two arms can share
torso joints. All quantities are in the robot's base frame, metres and radians (joint values of prismatic joints
in metres, their speeds in m/s).
"""

from __future__ import annotations

import difflib
import numbers
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_array
from softprio.errors import InputError, ModelError
from softprio.robots.chain import Convention, DHTable, SerialChain
from softprio.robots.urdf import read_urdf_robot

Array = NDArray[np.float64]
JointType = Literal["revolute", "prismatic"]


def closest_name_hint(name: str, valid: Sequence[str]) -> str:
    """A ``"; did you mean 'x'?"`` suffix for an unknown name, or an empty string."""
    match = difflib.get_close_matches(name, list(valid), n=1)
    return f"; did you mean {match[0]!r}?" if match else ""


def _per_joint_bound(values: ArrayLike | None, n: int, what: str) -> Array:
    """A per-joint positive bound, shape (n,), ``inf`` where unknown."""
    if values is None:
        return np.full(n, np.inf)
    arr = np.array(as_array(values, what, ModelError), dtype=float).ravel()
    if arr.shape != (n,):
        raise ModelError(f"{what} must have {n} entries (one per joint), got shape {arr.shape}")
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        bad = [i for i in range(n) if not arr[i] > 0]
        raise ModelError(f"{what} must be > 0 (inf for none); violated at joints {bad}")
    return arr


class Robot:
    """A robot with revolute and prismatic joints and named points.

    Args:
        name: a short identifier, e.g. ``"kuka_lwr4"``.
        points: point name → chain. Chain joint indices refer to robot joints ``0 … n-1``.
        joint_limits: shape (n, 2), ``[lower, upper]`` per joint [rad, m for prismatic joints]; default ±inf.
        joint_names: one name per joint (default ``q0 … q{n-1}``).
        n_joints: number of joints; default one more than the largest index used by any point.
        velocity_limits: joint speed limits, shape (n,) [rad/s, m/s for prismatic joints]; default inf (none).
            The controllers bound each joint's speed by the smaller of this and their own ``max_joint_speed``.
        effort_limits: joint torque/force limits, shape (n,) [N·m, N]; default inf (unknown).
        source: where the model came from (a file path), for messages.
        inertials: per robot joint, the mass [kg], centre of mass (3,) [m] and inertia about it (3, 3) [kg m²] of
            the body it moves, in the frame of that joint in its chains (z along the joint axis, the origin on
            it) — from a URDF's ``<inertial>`` elements; None where unknown (the physics model then uses defaults).
    """

    def __init__(
        self,
        name: str,
        points: Mapping[str, SerialChain],
        joint_limits: ArrayLike | None = None,
        joint_names: Sequence[str] | None = None,
        n_joints: int | None = None,
        velocity_limits: ArrayLike | None = None,
        effort_limits: ArrayLike | None = None,
        source: str | None = None,
        inertials: Mapping[int, tuple[float, Array, Array]] | None = None,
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
            limits = np.array(as_array(joint_limits, "joint_limits", ModelError), dtype=float)
            if limits.shape != (n, 2):
                raise ModelError(f"joint_limits must have shape ({n}, 2), got {limits.shape}")
            if np.any(np.isnan(limits)) or np.any(limits[:, 0] >= limits[:, 1]):
                bad = [i for i in range(n) if not limits[i, 0] < limits[i, 1]]
                raise ModelError(f"joint_limits need lower < upper; violated at joints {bad}")
        names = [f"q{i}" for i in range(n)] if joint_names is None else [str(j) for j in joint_names]
        if len(names) != n:
            raise ModelError(f"joint_names has {len(names)} names for {n} joints")
        if len(set(names)) != n:
            dup = sorted({j for j in names if names.count(j) > 1})
            raise ModelError(f"joint_names must be distinct; repeated: {dup}")
        kinds: list[JointType | None] = [None] * n
        for pname, chain in points.items():
            for j, pri in zip(chain.joint_indices, chain.prismatic, strict=True):
                kind: JointType = "prismatic" if pri else "revolute"
                if kinds[j] is not None and kinds[j] != kind:
                    raise ModelError(f"joint {names[j]!r} is {kinds[j]} in one chain and {kind} in point {pname!r}'s")
                kinds[j] = kind
        self.name = name
        self.n_joints = n
        self.points: dict[str, SerialChain] = dict(points)
        self.joint_limits: Array = limits
        self.joint_limits.setflags(write=False)
        self.joint_names: list[str] = names
        #: "revolute" or "prismatic" per joint (joints no point uses count as revolute).
        self.joint_types: list[JointType] = [k or "revolute" for k in kinds]
        self.velocity_limits: Array = _per_joint_bound(velocity_limits, n, "velocity_limits")
        self.effort_limits: Array = _per_joint_bound(effort_limits, n, "effort_limits")
        for a in (self.velocity_limits, self.effort_limits):
            a.setflags(write=False)
        self.source = source
        self.inertials: dict[int, tuple[float, Array, Array]] = dict(inertials or {})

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
        joint_names: Sequence[str] | None = None,
        velocity_limits: ArrayLike | None = None,
    ) -> Robot:
        """A single-chain robot of revolute joints from a user's DH table.

        Args:
            table: rows ``(d, a, alpha[, offset])`` [m, rad] or :class:`DHLink` objects.
            convention: ``"standard"`` or ``"modified"`` (Craig), see :mod:`softprio.robots.chain`.
            base, tool: 4×4 transforms (default identity).
            joint_limits: shape (n, 2) [rad].
            point: name of the point at the end of the chain (after ``tool``).
            extra_points: further points on the same chain: name → number of leading rows ``k``, or
                ``(k, tool_k)`` with a tool transform of their own; e.g. ``{"elbow": 3}``.
            joint_names: one name per row (default ``q0 …``).
            velocity_limits: joint speed limits, shape (n,) [rad/s] (default none).
        """
        if table is None or isinstance(table, str | bytes) or not hasattr(table, "__iter__"):
            raise ModelError(f"a DH table must be rows (d, a, alpha[, offset]), got {table!r}")
        rows = list(table)
        points = {point: SerialChain.from_dh(rows, convention, base, tool)}
        if extra_points is not None and not isinstance(extra_points, Mapping):
            raise ModelError(f"extra_points must map point names to row counts, e.g. {{'elbow': 3}}, got "
                             f"{extra_points!r}")
        for pname, spec in (extra_points or {}).items():
            if isinstance(spec, tuple | list) and len(spec) == 2:
                k, ptool = spec[0], spec[1]
            else:
                k, ptool = spec, None
            if isinstance(k, bool) or not isinstance(k, numbers.Integral):
                raise ModelError(f"extra point {pname!r} must be a number of leading rows k (or (k, tool)), got "
                                 f"{spec!r}")
            k = int(k)
            if not 1 <= k <= len(rows):
                raise ModelError(f"extra point {pname!r} uses {k} rows; the table has {len(rows)}")
            points[pname] = SerialChain.from_dh(rows[:k], convention, base, ptool)
        return cls(name, points, joint_limits=joint_limits, n_joints=len(rows), joint_names=joint_names,
                   velocity_limits=velocity_limits)

    @classmethod
    def from_urdf(
        cls,
        source: str | Path,
        points: Mapping[str, str | tuple[str, ArrayLike]],
        *,
        root: str | None = None,
        name: str | None = None,
        packages: Mapping[str, str | Path] | None = None,
        xacro_any_file: bool = False,
    ) -> Robot:
        """A robot from a URDF file, a xacro file, or URDF text; see :func:`softprio.robots.urdf.read_urdf_robot`.

        Args:
            source: path of a ``.urdf`` or ``.xacro`` file, or the URDF XML text itself.
            points: point name → link name, or ``(link, offset)`` with an offset in that link's frame: a
                translation, shape (3,) [m], or a 4×4 transform; e.g. ``{"ee": "panda_link8", "elbow": "panda_link4"}``.
            root: the link the chains start from (default: the tree's root link).
            name: the robot's name (default: the URDF's ``name`` attribute).
            packages: package name → folder, for ``$(find pkg)`` and ``package://`` in xacro files.
            xacro_any_file: let a xacro file include or ``load_yaml`` files outside its own package and
                ``packages`` (refused by default: a downloaded robot file cannot read the rest of the disk).

        Supported joints: revolute, continuous, prismatic, fixed and mimic ones (:mod:`softprio.robots.urdf`); a bad
        file raises :class:`~softprio.errors.ModelError` naming the file and the element.
        """
        d = read_urdf_robot(source, points, root=root, name=name, packages=packages, xacro_any_file=xacro_any_file)
        return cls(d.name, d.points, joint_limits=d.joint_limits, joint_names=d.joint_names,
                   n_joints=len(d.joint_names), velocity_limits=d.velocity_limits, effort_limits=d.effort_limits,
                   source=d.source, inertials=d.inertials)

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
        arr = as_array(q, "q")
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

    def positions(self, point: str, q: ArrayLike, implementation: Literal["compiled", "numpy"] = "compiled") -> Array:
        """Positions of ``point`` along a joint trajectory ``q`` of shape (N, n): shape (N, 3) [m].

        ``"compiled"`` (default) runs :func:`softprio.robots.batch.chain_positions`; ``"numpy"`` the batched
        :meth:`SerialChain.poses`; both equal :meth:`position` per sample to rounding.
        """
        chain = self.chain(point)
        arr = as_array(q, "q")
        if arr.ndim != 2 or arr.shape[1] != self.n_joints:
            raise InputError(f"q must have shape (N, {self.n_joints}) for robot {self.name!r}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InputError("q must be finite")
        q_chain = arr[:, chain.joint_indices]
        if implementation == "numpy":
            return chain.poses(q_chain)[:, :3, 3].copy()
        if implementation != "compiled":
            raise InputError(f"unknown implementation {implementation!r}; expected 'compiled' or 'numpy'")
        from softprio.robots.batch import chain_positions

        return chain_positions(q_chain, chain.fixed, chain.offsets, chain.prismatic, chain.multipliers)

    def position(self, point: str, q: ArrayLike) -> Array:
        """Position of ``point`` in the base frame, shape (3,) [m]."""
        return self.pose(point, q)[:3, 3].copy()

    def geometric_jacobian(self, point: str, q: ArrayLike) -> Array:
        """Geometric Jacobian of ``point`` in the base frame, shape (6, n).

        Rows 0–2 map joint rates to linear velocity [m/s], rows 3–5 to angular velocity [rad/s]. For chain joint
        ``i`` with axis ``z_i`` and origin ``o_i`` the column is ``[z_i × (p − o_i); z_i]`` for a revolute joint
        and ``[z_i; 0]`` for a prismatic one; columns of robot joints that are not in the chain are exactly zero,
        and so is the linear part of a revolute last joint's column when the point lies on that joint's axis.
        """
        chain = self.chain(point)
        arr = self.check_q(q)
        axes, pose = chain.frames(arr[chain.joint_indices])
        p = pose[:3, 3]
        jac = np.zeros((6, self.n_joints))
        k = chain.n_chain_joints
        for i, j in enumerate(chain.joint_indices):
            z, o, m = axes[i, 0], axes[i, 1], chain.multipliers[i]
            if chain.prismatic[i]:
                jac[:3, j] += m * z
                continue
            if i < k - 1 or chain.last_joint_moves_point:  # exactly zero for a point on the last joint's axis
                jac[:3, j] += m * np.cross(z, p - o)
            jac[3:, j] += m * z
        return jac

    def jacobian(self, point: str, q: ArrayLike) -> Array:
        """Position Jacobian of ``point`` in the base frame, shape (3, n) [m/rad]."""
        return self.geometric_jacobian(point, q)[:3]
