"""Orientations taught by recorded joint states: each demonstration's point frames, on one time axis, averaged on
SO(3).

A recording's joint samples give the point's orientation R_i(t) by forward kinematics. Each demonstration is put on
the control grid by normalised time (phase s = t / T_i, slerp between the neighbouring samples), and at each grid
instant the demonstrations' orientations are averaged with Markley's quaternion average
(:func:`softprio.rotations.average_rotation`): the rotation closest to all of them in the chordal sense, which,
unlike an average of rotation matrices, is itself a rotation and, unlike an average of quaternions, does not depend
on the sign each quaternion happens to have.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from softprio.demos.recordings import JointRecordings
from softprio.rotations import average_rotation, slerp

Array = NDArray[np.float64]


def demonstration_orientations(recordings: JointRecordings, point: str, n_steps: int) -> Array:
    """Every recording's orientations of ``point`` resampled onto n_steps + 1 phase instants, (m, n_steps + 1, 3, 3)."""
    robot = recordings.robot
    chain = robot.chain(point)
    grid = np.linspace(0.0, 1.0, n_steps + 1)
    out = np.empty((len(recordings.q), n_steps + 1, 3, 3))
    for d, (times, q) in enumerate(zip(recordings.times, recordings.q, strict=True)):
        rots = chain.poses(q[:, chain.joint_indices])[:, :3, :3]
        phase = (times - times[0]) / (times[-1] - times[0])
        for k, s in enumerate(grid):
            i = min(int(np.searchsorted(phase, s, side="right")) - 1, phase.shape[0] - 2)
            i = max(i, 0)
            f = (s - phase[i]) / (phase[i + 1] - phase[i])
            out[d, k] = slerp(rots[i], rots[i + 1], min(max(f, 0.0), 1.0))
    return out


def taught_orientations(recordings: JointRecordings, point: str, n_steps: int) -> Array:
    """The mean orientation of ``point`` over the recordings at each of n_steps + 1 phase instants,
    (n_steps + 1, 3, 3)."""
    demos = demonstration_orientations(recordings, point, n_steps)
    return np.stack([average_rotation(demos[:, k]) for k in range(n_steps + 1)])
