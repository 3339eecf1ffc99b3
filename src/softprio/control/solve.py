"""Readable numpy versions of the controller maths (the specification the compiled kernel is tested against).

Two inverses of a task Jacobian X (m×n, here m = 3) are used, both from the Gram matrix M = X Xᵀ = U diag(μ) Uᵀ:

- the **damped** inverse X# = Xᵀ (M + λ² I)⁻¹ = Xᵀ U diag(1/(μ + λ²)) Uᵀ turns desired velocities into joint
  velocities; its norm never exceeds 1/(2λ), so a singular configuration never produces inf or NaN;
- the **truncated** (SVD) pseudo-inverse X⁺ = Xᵀ U diag(1/μ_i if μ_i > max(RANK_TOL · max μ, RANK_ABS_TOL), else 0) Uᵀ
  builds the
  null-space projectors N = I − X⁺X. These are exact projectors whatever the rank (the KUKA elbow's Jacobian has
  rank 2 everywhere), so a lower task never disturbs a higher one, damping or not.

Each task enters a hierarchy with an activation a ∈ [0, 1] (1 unless it has a tolerance, see
:mod:`softprio.tasks`): its velocity contribution and its projector are scaled by a, so a task fades out
continuously and, at a = 0, leaves its whole null space to the tasks below.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

#: Relative rank tolerance on μ = σ²: singular values below 1e-6 of the largest count as zero in projectors.
RANK_TOL = 1e-12
#: Absolute rank tolerance on μ [m²/rad²]: singular values below 1e-9 m/rad are rounding noise (a task that is
#: exactly dependent on the ones above, such as a repeated task, projects to a Jacobian of rounding errors).
RANK_ABS_TOL = 1e-18


def damped_pinv(jac: Array, damping: float) -> Array:
    """Damped pseudo-inverse J# = Jᵀ (J Jᵀ + λ² I)⁻¹ of a (m, n) matrix, shape (n, m).

    For m ≤ 3 (point tasks) it is computed as written; for more rows (poses, postures) from the SVD,
    J# = V diag(σ / (σ² + λ²)) Uᵀ, which keeps every digit whatever the rank (the written form solves for a vector
    of size ~1/λ² of which Jᵀ keeps little when J is rank deficient, e.g. a posture below a pose).
    """
    m = jac.shape[0]
    if m <= 3:
        return jac.T @ np.linalg.inv(jac @ jac.T + damping**2 * np.eye(m))
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    out: Array = (vt.T * (sv / (sv**2 + damping**2))) @ u.T
    return out


def truncated_pinv(jac: Array) -> Array:
    """Moore–Penrose pseudo-inverse with negligible singular values dropped (see the module docstring), (n, m)."""
    mu, u = np.linalg.eigh(jac @ jac.T)
    top = mu.max(initial=0.0)
    keep = mu > max(RANK_TOL * top, RANK_ABS_TOL)
    inv_mu = np.where(keep, 1.0 / np.where(keep, mu, 1.0), 0.0)
    return jac.T @ (u * inv_mu) @ u.T


def speed_weights(bounds: ArrayLike) -> tuple[float, Array]:
    """Per-joint speed bounds b (n,) as one bound on scaled speeds: (v, w) with v = min_c b_c, w_c = v / b_c.

    |q̇_c| ≤ b_c for every joint is |w_c q̇_c| ≤ v; an unbounded joint (b_c = inf) gets w_c = 0. Equal bounds give
    w = 1 exactly, so the scaled formula is then the unscaled one to the last bit. All unbounded: (inf, ones).
    """
    b = np.asarray(bounds, dtype=float)
    v = float(b.min(initial=np.inf))
    if not np.isfinite(v):
        return np.inf, np.ones(b.shape)
    return v, np.where(np.isfinite(b), v / b, 0.0)


def joint_speed_bounds(max_joint_speed: float | ArrayLike, velocity_limits: ArrayLike) -> Array:
    """The speed bound of each joint: the smaller of the controller's ``max_joint_speed`` (one number, or one per
    joint) and the robot's own velocity limit, shape (n,) [rad/s, m/s for prismatic joints]."""
    return np.minimum(np.asarray(max_joint_speed, dtype=float), np.asarray(velocity_limits, dtype=float))


def speed_scale(h: Array, delta: Array, max_speed: float | ArrayLike) -> float:
    """Speed factor of a level: s = min(1, max(0, (v_max − ‖h‖∞) / ‖δ‖∞)).

    It guarantees ‖h + s δ‖∞ ≤ v_max whenever ‖h‖∞ ≤ v_max, and it is a continuous function of h and δ (a
    per-joint exact scaling is not: it jumps when a joint sits at the bound and δ_j changes sign), so nearby
    rollouts stay nearby and the compiled kernel and this reference agree to rounding.

    ``max_speed`` is one bound for every joint, or per-joint bounds b (n,): then the norms are of the scaled
    speeds W h and W δ, W = diag(w), with (v_max, w) from :func:`speed_weights`, so that |h_c| ≤ b_c holds per
    joint (mixed units, rad/s and m/s, are fine: each joint is measured against its own bound).
    """
    if np.ndim(max_speed) == 0:
        top = float(np.max(np.abs(delta))) if delta.size else 0.0
        vmax = float(max_speed)  # type: ignore[arg-type]
        if top == 0.0 or not np.isfinite(vmax):
            return 1.0
        room = vmax - float(np.max(np.abs(h)))
        return min(1.0, max(0.0, room / top))
    vmax, w = speed_weights(max_speed)
    top = float(np.max(np.abs(delta) * w)) if delta.size else 0.0
    if top == 0.0 or not np.isfinite(vmax):
        return 1.0
    room = vmax - float(np.max(np.abs(h) * w))
    return min(1.0, max(0.0, room / top))


def hierarchy_velocity(
    jacobians: Any,
    velocities: Any,
    order: NDArray[np.int64],
    depth: int,
    form: str,
    damping: float,
    activations: Array | None = None,
    max_speed: float | Array = np.inf,
    projected_damping: float | None = None,
) -> Array:
    """Joint velocity of one task stack, shape (n,).

    With N_0 = I, for each level k (task J_k, v_k, activation a_k), Ĵ_k = J_k N_{k−1}:

    - exact form:  δ_k = a_k Ĵ_k# (v_k − J_k h), damped by λ at the top and by λ_p below it
    - thesis form: δ_k = a_k N_{k−1} J_k# v_k
    - both:        h ← h + s_k δ_k,   N_k = N_{k−1} − a_k Ĵ_k⁺ Ĵ_k

    where s_k ∈ [0, 1] is the largest factor that keeps every joint speed |h_j| ≤ ``max_speed``: a level that would
    exceed the speed bound is slowed down, never the levels above it (at the top, the task itself is slowed).

    Args:
        jacobians: task Jacobians, shape (n_tasks, 3, n) [m/rad], or a sequence of (k_i, n) arrays for tasks of
            other row counts (orientation, pose, posture).
        velocities: desired task velocities, shape (n_tasks, 3) [m/s], or a sequence of (k_i,) arrays.
        order: task indices, top first; the first ``depth`` are used.
        form: ``"exact"`` or ``"thesis"`` (see :mod:`softprio.control.controllers`).
        damping: λ [m/rad].
        activations: task activations, shape (n_tasks,) (default all 1).
        max_speed: joint speed bound [rad/s] (default none), or per-joint bounds, shape (n,), see
            :func:`speed_scale`.
        projected_damping: λ_p [m/rad] of the exact form's projected levels (k ≥ 2); default λ.
    """
    n = jacobians[0].shape[1]
    lam_p = damping if projected_damping is None else projected_damping
    act = np.ones(len(jacobians)) if activations is None else activations
    qdot = np.zeros(n)
    null = np.eye(n)
    for level in range(depth):
        t = order[level]
        jac, v, a = jacobians[t], velocities[t], act[t]
        jac_proj = jac @ null
        if form == "exact":
            delta = a * damped_pinv(jac_proj, damping if level == 0 else lam_p) @ (v - jac @ qdot)
        else:
            delta = a * null @ damped_pinv(jac, damping) @ v
        qdot = qdot + speed_scale(qdot, delta, max_speed) * delta
        null = null - a * truncated_pinv(jac_proj) @ jac_proj
    return qdot


def controller_velocity(
    jacobians: Any,
    velocities: Any,
    orders: NDArray[np.int64],
    depths: NDArray[np.int64],
    weights: Array,
    form: str,
    damping: float,
    activations: Array | None = None,
    max_speed: float | Array = np.inf,
    projected_damping: float | None = None,
) -> Array:
    """q̇ = Σ_h w_h · hierarchy_h for one control step; ``weights`` shape (n_h,) on the simplex."""
    qdot = np.zeros(jacobians[0].shape[1])
    for h in range(depths.shape[0]):
        if weights[h] != 0.0:
            qdot += weights[h] * hierarchy_velocity(
                jacobians, velocities, orders[h], int(depths[h]), form, damping, activations, max_speed,
                projected_damping,
            )
    return qdot
