"""Rotations: the log and exp maps of SO(3), quaternions, slerp and quaternion averaging.

Conventions: rotation matrices R (3, 3) act on column vectors; quaternions are (w, x, y, z), unit norm; a rotation
vector ω θ (3,) [rad] is the axis ω times the angle θ ∈ [0, π]. The orientation error of a frame R against a desired
R_d is the rotation vector of R_d Rᵀ, e = log(R_d Rᵀ), in the world frame: turning the frame by e (about the world
axes) brings it onto R_d, and its norm is the angle between the two orientations. A frame turning at angular velocity
ω (world frame) for dt goes from R to exp(ω dt) R.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_array
from softprio.errors import InputError

Array = NDArray[np.float64]

#: Tolerance on RᵀR − I and on det R − 1 for a matrix to count as a rotation.
ROTATION_TOL = 1e-6


def skew(v: ArrayLike) -> Array:
    """The cross-product matrix [v]× (3, 3) of a 3-vector: [v]× u = v × u."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp_map(w: ArrayLike) -> Array:
    """Rotation matrix (3, 3) of a rotation vector w (3,) [rad] (Rodrigues' formula)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    k = skew(w)
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + (np.sin(theta) / theta) * k + ((1.0 - np.cos(theta)) / theta**2) * (k @ k)


def log_map(r: ArrayLike) -> Array:
    """Rotation vector (3,) [rad] of a rotation matrix, angle in [0, π].

    θ = acos((tr R − 1)/2); away from θ = π, log R = θ / (2 sin θ) · vee(R − Rᵀ) (the factor tends to 1/2 as θ → 0);
    near π the axis is read from the diagonal of (R + I)/2 = u uᵀ, its sign from the skew part.
    """
    r = np.asarray(r, dtype=float)
    c = min(1.0, max(-1.0, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)))
    theta = float(np.arccos(c))
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-6:
        return (0.5 + theta * theta / 12.0) * vee
    if theta < np.pi - 1e-4:
        return theta / (2.0 * np.sin(theta)) * vee
    b = 0.25 * (r + r.T) + 0.5 * np.eye(3)
    i = int(np.argmax(np.diag(b)))
    u = b[:, i] / np.sqrt(max(b[i, i], 1e-300))
    if float(u @ vee) < 0.0:
        u = -u
    return theta * u / np.linalg.norm(u)


def angle_between(r_a: ArrayLike, r_b: ArrayLike) -> float:
    """The angle [rad] of the rotation taking orientation r_b onto r_a, ‖log(r_a r_bᵀ)‖, in [0, π]."""
    m = np.asarray(r_a, dtype=float) @ np.asarray(r_b, dtype=float).T
    return float(np.arccos(min(1.0, max(-1.0, 0.5 * (np.trace(m) - 1.0)))))


def quat_to_matrix(q: ArrayLike) -> Array:
    """Rotation matrix (3, 3) of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: ArrayLike) -> Array:
    """Quaternion (w, x, y, z) with w ≥ 0 of a rotation matrix (Shepperd's method: the largest pivot)."""
    m = np.asarray(r, dtype=float)
    tr = float(np.trace(m))
    d = [tr, m[0, 0], m[1, 1], m[2, 2]]
    i = int(np.argmax(d))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def check_rotation(value: ArrayLike, what: str) -> Array:
    """A rotation from a matrix (3, 3) or a quaternion (w, x, y, z), checked; an :class:`InputError` naming
    ``what`` otherwise."""
    a = as_array(value, what)
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be finite")
    if a.shape == (4,):
        norm = float(np.linalg.norm(a))
        if not norm > 1e-9:
            raise InputError(f"{what}: a quaternion (w, x, y, z) must not be zero")
        return quat_to_matrix(a)
    if a.shape != (3, 3):
        raise InputError(f"{what} must be a rotation matrix (3, 3) or a quaternion (w, x, y, z), got shape {a.shape}")
    if np.abs(a.T @ a - np.eye(3)).max() > ROTATION_TOL or abs(np.linalg.det(a) - 1.0) > ROTATION_TOL:
        raise InputError(f"{what} is not a rotation matrix (RᵀR = I, det R = 1 within {ROTATION_TOL:g})")
    return a.copy()


def slerp(r_a: ArrayLike, r_b: ArrayLike, s: float) -> Array:
    """The rotation a fraction s ∈ [0, 1] of the way from r_a to r_b on the shortest arc: exp(s log(r_b r_aᵀ)) r_a."""
    ra = np.asarray(r_a, dtype=float)
    return exp_map(s * log_map(np.asarray(r_b, dtype=float) @ ra.T)) @ ra


def slerp_path(keys: Sequence[tuple[float, ArrayLike]], n_steps: int) -> Array:
    """Rotations (n_steps + 1, 3, 3) on the grid through key orientations (rotation matrices or quaternions
    (w, x, y, z)) at fractions of the horizon (0 … 1, increasing), by slerp between neighbouring keys; held before
    the first key and after the last."""
    fractions = np.array([f for f, _ in keys], dtype=float)
    if len(keys) == 0 or np.any(np.diff(fractions) <= 0) or fractions[0] < 0 or fractions[-1] > 1:
        raise InputError(f"key orientations need increasing fractions of the horizon in [0, 1], got {fractions}")
    rots = [(f, check_rotation(r, f"key orientation {i}")) for i, (f, r) in enumerate(keys)]
    out = np.empty((n_steps + 1, 3, 3))
    for k, tau in enumerate(np.linspace(0.0, 1.0, n_steps + 1)):
        if tau <= fractions[0]:
            out[k] = rots[0][1]
        elif tau >= fractions[-1]:
            out[k] = rots[-1][1]
        else:
            i = int(np.searchsorted(fractions, tau, side="right")) - 1
            s = (tau - fractions[i]) / (fractions[i + 1] - fractions[i])
            out[k] = slerp(rots[i][1], rots[i + 1][1], s)
    return out


def average_rotation(rotations: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """The mean orientation of rotations (m, 3, 3): Markley's quaternion average, the unit quaternion maximising
    Σ w_i (q_i · q)², i.e. the leading eigenvector of Σ w_i q_i q_iᵀ (blind to the sign of each q_i, unlike an
    average of matrices or of quaternions)."""
    rs = np.asarray(rotations, dtype=float)
    w = np.ones(rs.shape[0]) if weights is None else np.asarray(weights, dtype=float)
    quats = np.stack([matrix_to_quat(r) for r in rs])
    m = (quats * w[:, None]).T @ quats
    _, vecs = np.linalg.eigh(m)
    return quat_to_matrix(vecs[:, -1])


def angular_velocities(rotations: Array, dt: float) -> Array:
    """Feed-forward angular velocities (N, 3) [rad/s] of rotations (N+1, 3, 3) on the grid: ω_k = log(R_k+1 R_kᵀ)/dt,
    so that a frame turning at ω_k for dt goes from R_k to R_k+1 exactly."""
    return np.stack([log_map(rotations[k + 1] @ rotations[k].T) / dt for k in range(rotations.shape[0] - 1)])
