"""Point tasks: what a point of the robot should do, as a reference sampled on the control grid.

A task gives, at control step ``k`` (time ``t_k = k·dt``), a desired velocity for its point,

    v_k = ẋ_d,k + K (x_d,k − x_k)                                   [m/s]

with the reference position ``x_d`` and its feed-forward velocity ``ẋ_d`` (the forward difference of the
samples, so that a point that follows ``v`` exactly stays on the samples) and the gain ``K`` [1/s].

- :class:`TrackingTask` follows a sampled reference trajectory (e.g. a GMR reference learned from
  demonstrations).
- :class:`ReachingTask` moves its point from wherever it starts to a target along a minimum-jerk reference over
  the horizon (thesis §3.2.2), or over its first fraction ``arrival`` and then holds the target (time to
  settle). With a tolerance radius ``r`` the task fades out inside the sphere of radius ``r``
  around the target: its Jacobian and desired velocity are scaled by an activation that is 1 at distances ≥ r and
  falls smoothly to 0 at distances ≤ (1 − TOLERANCE_BAND)·r, so inside the sphere the task asks for no motion and
  leaves its null space to the other tasks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_array, as_float
from softprio.errors import InputError

Array = NDArray[np.float64]

#: Relative width of the band inside the tolerance sphere over which a reaching task fades out.
TOLERANCE_BAND = 0.2

#: Default task gain K [1/s].
DEFAULT_GAIN = 10.0


def min_jerk(start: ArrayLike, target: ArrayLike, n_steps: int) -> Array:
    """Minimum-jerk path from ``start`` to ``target`` sampled at ``n_steps + 1`` instants.

    x(τ) = x_0 + (x_T − x_0)(10τ³ − 15τ⁴ + 6τ⁵), τ = k / n_steps, k = 0 … n_steps.

    Returns:
        shape (n_steps + 1, 3) [m].
    """
    x0, xt = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
    tau = np.linspace(0.0, 1.0, n_steps + 1)[:, None]
    return x0 + (xt - x0) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


def _check_point_vector(value: ArrayLike, what: str) -> Array:
    arr = as_array(value, what)
    if arr.shape != (3,):
        raise InputError(f"{what} must be a 3-vector [m], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _check_gain(gain: float, name: str) -> float:
    gain = as_float(gain, f"task {name!r}: gain", finite=False)
    if not np.isfinite(gain) or gain < 0:
        raise InputError(f"task {name!r}: gain must be a finite number >= 0 [1/s], got {gain}")
    return float(gain)


@dataclass(frozen=True)
class TrackingTask:
    """A point follows a sampled reference trajectory.

    Args:
        point: name of the robot point, e.g. ``"ee"``.
        reference: desired positions at the ``n_steps + 1`` grid instants, shape (n_steps + 1, 3) [m].
        gain: feedback gain K [1/s].
        name: task name used in results (default: the point name).
    """

    point: str
    reference: Array
    gain: float = DEFAULT_GAIN
    name: str = ""
    tolerance: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.point, str) or not self.point:
            raise InputError(f"a task's point must be a point name, got {self.point!r}")
        ref = as_array(self.reference, f"tracking task {self.point!r}: reference")
        if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < 2:
            raise InputError(
                f"tracking task {self.point!r}: reference must have shape (n_steps + 1, 3) with n_steps >= 1, "
                f"got {ref.shape}"
            )
        if not np.all(np.isfinite(ref)):
            rows = np.flatnonzero(~np.all(np.isfinite(ref), axis=1)).tolist()
            raise InputError(f"tracking task {self.point!r}: reference has non-finite samples at steps {rows[:5]}")
        object.__setattr__(self, "reference", ref)
        object.__setattr__(self, "name", self.name or self.point)
        object.__setattr__(self, "gain", _check_gain(self.gain, self.name))

    @property
    def target(self) -> Array:
        """The last reference sample [m]."""
        return self.reference[-1].copy()

    def reference_samples(self, start: Array, n_steps: int) -> Array:
        """Reference positions on the grid, shape (n_steps + 1, 3); ``start`` is unused."""
        if self.reference.shape[0] != n_steps + 1:
            raise InputError(
                f"tracking task {self.name!r}: reference has {self.reference.shape[0]} samples, "
                f"the rollout needs n_steps + 1 = {n_steps + 1}"
            )
        return self.reference


@dataclass(frozen=True)
class ReachingTask:
    """A point reaches a target along a minimum-jerk reference from its start position over the horizon.

    Args:
        point: name of the robot point, e.g. ``"left_hand"``.
        target: goal position, shape (3,) [m].
        gain: feedback gain K [1/s].
        tolerance: radius r [m] of the acceptance sphere around the target; 0 for none.
        name: task name used in results (default: the point name).
        arrival: fraction of the horizon at which the reference reaches the target, 0 < arrival ≤ 1; the
            reference then holds the target.
    """

    point: str
    target: Array
    gain: float = DEFAULT_GAIN
    tolerance: float = 0.0
    name: str = ""
    arrival: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.point, str) or not self.point:
            raise InputError(f"a task's point must be a point name, got {self.point!r}")
        object.__setattr__(self, "target", _check_point_vector(self.target, f"reaching task {self.point!r}: target"))
        object.__setattr__(self, "tolerance", as_float(self.tolerance, f"reaching task {self.point!r}: tolerance",
                                                       finite=False))
        object.__setattr__(self, "arrival", as_float(self.arrival, f"reaching task {self.point!r}: arrival"))
        object.__setattr__(self, "name", self.name or self.point)
        object.__setattr__(self, "gain", _check_gain(self.gain, self.name))
        if not np.isfinite(self.tolerance) or self.tolerance < 0:
            raise InputError(f"reaching task {self.name!r}: tolerance must be >= 0 [m], got {self.tolerance}")
        if not 0.0 < self.arrival <= 1.0:
            raise InputError(f"reaching task {self.name!r}: arrival must be in (0, 1], got {self.arrival}")

    def reference_samples(self, start: Array, n_steps: int) -> Array:
        """Minimum-jerk reference from ``start`` (the point's initial position) to the target, then holding it."""
        k_arrive = max(1, round(self.arrival * n_steps))
        ref = np.empty((n_steps + 1, 3))
        ref[: k_arrive + 1] = min_jerk(start, self.target, k_arrive)
        ref[k_arrive + 1 :] = self.target
        return ref


def _rotation_path(value: ArrayLike | None, start: Array, n_steps: int, what: str) -> Array:
    """Rotations (n_steps + 1, 3, 3) from None (hold ``start``), one rotation (3, 3) or quaternion (4,) (hold it),
    a sampled path of rotations (n_steps + 1, 3, 3) or of quaternions (n_steps + 1, 4)."""
    from softprio.rotations import check_rotation

    if value is None:
        return np.broadcast_to(start, (n_steps + 1, 3, 3)).copy()
    a = as_array(value, what)
    if a.shape in ((3, 3), (4,)):
        return np.broadcast_to(check_rotation(a, what), (n_steps + 1, 3, 3)).copy()
    if (a.ndim == 3 and a.shape[1:] == (3, 3)) or (a.ndim == 2 and a.shape[1] == 4):
        if a.shape[0] != n_steps + 1:
            raise InputError(f"{what} has {a.shape[0]} samples, the rollout needs n_steps + 1 = {n_steps + 1}")
        return np.stack([check_rotation(r, f"{what}[{k}]") for k, r in enumerate(a)])
    raise InputError(f"{what} must be a rotation (3, 3), a quaternion (w, x, y, z), or n_steps + 1 of either, got "
                     f"shape {a.shape}")


def _check_tolerance(value: float, name: str, unit: str) -> float:
    tol = as_float(value, f"task {name!r}: tolerance", finite=False)
    if not np.isfinite(tol) or tol < 0:
        raise InputError(f"task {name!r}: tolerance must be >= 0 [{unit}], got {tol}")
    return tol


@dataclass(frozen=True)
class OrientationTask:
    """A point frame's orientation follows a reference (3 rows: the angular part of the geometric Jacobian).

    The error is the rotation vector e = log(R_d Rᵀ) [rad] (see :mod:`softprio.rotations`) and the desired angular
    velocity ω = ω_d + K e, with ω_d,k = log(R_d,k+1 R_d,kᵀ)/dt.

    Args:
        point: name of the robot point whose frame turns.
        reference: None (hold the start orientation), a rotation (3, 3) or quaternion (w, x, y, z) to turn to and
            hold, or a path of n_steps + 1 rotations (n_steps + 1, 3, 3) or quaternions (n_steps + 1, 4) (e.g.
            :func:`softprio.rotations.slerp_path` between key orientations).
        gain: feedback gain K [1/s].
        name: task name (default: ``"<point>.orientation"``).
        tolerance: angle [rad] around the final reference inside which the task fades out (0: none).
    """

    point: str
    reference: Array | None = None
    gain: float = DEFAULT_GAIN
    name: str = ""
    tolerance: float = 0.0
    kind: str = field(default="orientation", init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.point, str) or not self.point:
            raise InputError(f"a task's point must be a point name, got {self.point!r}")
        object.__setattr__(self, "name", self.name or f"{self.point}.orientation")
        object.__setattr__(self, "gain", _check_gain(self.gain, self.name))
        object.__setattr__(self, "tolerance", _check_tolerance(self.tolerance, self.name, "rad"))
        if self.reference is not None:
            what = f"task {self.name!r}: reference"
            ref = as_array(self.reference, what)
            path = ref.ndim == 3 or (ref.ndim == 2 and ref.shape[-1] == 4)
            _rotation_path(ref, np.eye(3), max(1, ref.shape[0] - 1) if path else 1, what)  # checks shape, rotations
            object.__setattr__(self, "reference", ref)

    @property
    def target(self) -> Array:
        """No position target: zeros (the plan's array of position targets)."""
        return np.zeros(3)

    def rotation_samples(self, start: Array, n_steps: int) -> Array:
        """Reference rotations (n_steps + 1, 3, 3); ``start`` is the frame's start orientation."""
        return _rotation_path(self.reference, start, n_steps, f"task {self.name!r}: reference")


@dataclass(frozen=True)
class PoseTask:
    """A point frame's position and orientation together (6 rows: [J_p; w J_ω], desired [v_p; w ω]).

    Args:
        point: name of the robot point.
        position: None (hold the start position), a target (3,) [m] reached along a minimum-jerk path over the
            horizon, or a sampled path (n_steps + 1, 3) [m].
        orientation: as :class:`OrientationTask`'s reference (None holds the start orientation).
        gain: feedback gain K [1/s], on both parts.
        name: task name (default: ``"<point>.pose"``).
        weight: w [m/rad], how many metres one radian of orientation error counts for (in the solve and in the
            B-level metric Σ‖e_p‖ + w Σθ).
    """

    point: str
    position: Array | None = None
    orientation: Array | None = None
    gain: float = DEFAULT_GAIN
    name: str = ""
    weight: float = 0.1
    tolerance: float = field(default=0.0, init=False)
    kind: str = field(default="pose", init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.point, str) or not self.point:
            raise InputError(f"a task's point must be a point name, got {self.point!r}")
        object.__setattr__(self, "name", self.name or f"{self.point}.pose")
        object.__setattr__(self, "gain", _check_gain(self.gain, self.name))
        w = as_float(self.weight, f"task {self.name!r}: weight", finite=False)
        if not (np.isfinite(w) and w > 0):
            raise InputError(f"task {self.name!r}: weight must be a finite number > 0 [m/rad], got {w}")
        object.__setattr__(self, "weight", w)
        if self.position is not None:
            p = as_array(self.position, f"task {self.name!r}: position")
            if p.shape != (3,) and not (p.ndim == 2 and p.shape[1] == 3 and p.shape[0] >= 2):
                raise InputError(f"task {self.name!r}: position must be a target (3,) or a path (n_steps + 1, 3) "
                                 f"[m], got shape {p.shape}")
            if not np.all(np.isfinite(p)):
                raise InputError(f"task {self.name!r}: position must be finite")
            object.__setattr__(self, "position", p)
        if self.orientation is not None:
            object.__setattr__(self, "orientation", as_array(self.orientation, f"task {self.name!r}: orientation"))

    @property
    def target(self) -> Array:
        """The final position reference if fixed by the task, else zeros."""
        return np.zeros(3) if self.position is None else np.asarray(self.position).reshape(-1, 3)[-1].copy()

    def reference_samples(self, start: Array, n_steps: int) -> Array:
        """Reference positions (n_steps + 1, 3) [m] from the point's start position."""
        if self.position is None:
            return np.broadcast_to(start, (n_steps + 1, 3)).copy()
        if self.position.shape == (3,):
            return min_jerk(start, self.position, n_steps)
        if self.position.shape[0] != n_steps + 1:
            raise InputError(f"task {self.name!r}: position has {self.position.shape[0]} samples, the rollout needs "
                             f"n_steps + 1 = {n_steps + 1}")
        return self.position

    def rotation_samples(self, start: Array, n_steps: int) -> Array:
        """Reference rotations (n_steps + 1, 3, 3)."""
        return _rotation_path(self.orientation, start, n_steps, f"task {self.name!r}: orientation")


@dataclass(frozen=True)
class PostureTask:
    """A joint-space posture (rows of the identity for the chosen joints), a null-space motion primitive (thesis;
    Saveriano et al. 2015): desired joint velocities q̇_d + K (q_d − q) on those joints.

    Args:
        reference: joint values [rad, m] of the chosen joints: constant (k,) or a path (n_steps + 1, k); None holds
            the start configuration.
        joints: robot joint indices or names (default: all joints, in order).
        gain: feedback gain K [1/s].
        name: task name (default ``"posture"``).
    """

    reference: Array | None = None
    joints: tuple[int | str, ...] | None = None
    gain: float = DEFAULT_GAIN
    name: str = ""
    point: str = field(default="", init=False)
    tolerance: float = field(default=0.0, init=False)
    kind: str = field(default="posture", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", self.name or "posture")
        object.__setattr__(self, "gain", _check_gain(self.gain, self.name))
        if self.joints is not None:
            if isinstance(self.joints, str | bytes) or len(self.joints) == 0:
                raise InputError(f"task {self.name!r}: joints must be a non-empty list of joint indices or names")
            object.__setattr__(self, "joints", tuple(self.joints))
        if self.reference is not None:
            r = as_array(self.reference, f"task {self.name!r}: reference")
            if r.ndim not in (1, 2) or not np.all(np.isfinite(r)):
                raise InputError(f"task {self.name!r}: reference must be finite joint values (k,) or a path "
                                 f"(n_steps + 1, k), got shape {r.shape}")
            object.__setattr__(self, "reference", r)

    @property
    def target(self) -> Array:
        return np.zeros(3)

    def joint_indices(self, joint_names: list[str]) -> NDArray[np.int64]:
        """The robot joint indices of the posture's joints."""
        n = len(joint_names)
        if self.joints is None:
            return np.arange(n, dtype=np.int64)
        out = []
        for j in self.joints:
            if isinstance(j, str):
                if j not in joint_names:
                    import difflib

                    close = difflib.get_close_matches(j, joint_names, n=3)
                    raise InputError(f"task {self.name!r}: unknown joint {j!r}" + (f"; closest: {close}" if close
                                                                                     else f"; joints: {joint_names}"))
                out.append(joint_names.index(j))
            elif isinstance(j, int | np.integer) and not isinstance(j, bool) and 0 <= int(j) < n:
                out.append(int(j))
            else:
                raise InputError(f"task {self.name!r}: joint {j!r} is not a joint index in [0, {n}) nor a name")
        if len(set(out)) != len(out):
            raise InputError(f"task {self.name!r}: joints are repeated: {list(self.joints)}")
        return np.array(out, dtype=np.int64)

    def joint_samples(self, start: Array, n_steps: int, joints: NDArray[np.int64]) -> Array:
        """Reference joint values (n_steps + 1, k) of the chosen joints; ``start`` is the full start configuration."""
        k = joints.shape[0]
        if self.reference is None:
            return np.broadcast_to(start[joints], (n_steps + 1, k)).copy()
        r = self.reference
        if r.shape == (k,):
            return np.broadcast_to(r, (n_steps + 1, k)).copy()
        if r.shape == (n_steps + 1, k):
            return r
        raise InputError(f"task {self.name!r}: reference must have shape ({k},) or ({n_steps + 1}, {k}) for its {k} "
                         f"joints, got {r.shape}")


#: Tasks on a point's position (3 rows each; the compiled kernel's fast path).
PointTask = TrackingTask | ReachingTask
#: Every task kind.
Task = TrackingTask | ReachingTask | OrientationTask | PoseTask | PostureTask

#: Kind codes of the compiled kernels.
KIND_POSITION, KIND_ORIENTATION, KIND_POSE, KIND_POSTURE = 0, 1, 2, 3


def task_kind(task: Task) -> int:
    """The kernel's kind code of a task."""
    if isinstance(task, OrientationTask):
        return KIND_ORIENTATION
    if isinstance(task, PoseTask):
        return KIND_POSE
    if isinstance(task, PostureTask):
        return KIND_POSTURE
    return KIND_POSITION


def feedforward_velocity(reference: Array, dt: float) -> Array:
    """Forward differences of the reference, shape (n_steps, 3) [m/s]: ẋ_d,k = (x_d,k+1 − x_d,k) / dt."""
    return np.diff(reference, axis=0) / dt


def tolerance_activation(distance: float, radius: float) -> float:
    """Activation of a task with tolerance ``radius`` at ``distance`` from its target (1 outside, 0 deep inside).

    a = 1 for d ≥ r, 0 for d ≤ (1 − b) r, and the smoothstep 3s² − 2s³ of s = (d − (1 − b) r) / (b r) between,
    with b = :data:`TOLERANCE_BAND`. ``radius`` = 0 means no tolerance: a = 1.
    """
    if radius <= 0.0:
        return 1.0
    s = (distance - (1.0 - TOLERANCE_BAND) * radius) / (TOLERANCE_BAND * radius)
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)
