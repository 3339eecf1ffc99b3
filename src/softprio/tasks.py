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


Task = TrackingTask | ReachingTask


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
