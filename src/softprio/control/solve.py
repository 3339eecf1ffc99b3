"""Readable numpy versions of the controller maths (the specification the compiled kernel is tested against)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def damped_pinv(jac: Array, damping: float) -> Array:
    """Damped pseudo-inverse J# = Jᵀ (J Jᵀ + λ² I)⁻¹ of a (m, n) matrix, shape (n, m).

    It tends to the Moore–Penrose inverse as λ → 0 for any rank (rank-deficient J included, such as the KUKA
    elbow's), and its norm never exceeds 1/(2λ), so no singular configuration produces inf or NaN.
    """
    m = jac.shape[0]
    return jac.T @ np.linalg.inv(jac @ jac.T + damping**2 * np.eye(m))


def hierarchy_velocity(
    jacobians: Array, velocities: Array, order: NDArray[np.int64], depth: int, form: str, damping: float
) -> Array:
    """Joint velocity of one task stack, shape (n,).

    Args:
        jacobians: task Jacobians, shape (n_tasks, 3, n) [m/rad].
        velocities: desired task velocities, shape (n_tasks, 3) [m/s].
        order: task indices, top first; the first ``depth`` are used.
        form: ``"exact"`` or ``"thesis"`` (see :mod:`softprio.control.controllers`).
        damping: λ [m/rad].
    """
    n = jacobians.shape[2]
    qdot = np.zeros(n)
    null = np.eye(n)
    for level in range(depth):
        jac, v = jacobians[order[level]], velocities[order[level]]
        jac_proj = jac @ null
        jac_proj_pinv = damped_pinv(jac_proj, damping)
        if form == "exact":
            qdot = qdot + jac_proj_pinv @ (v - jac @ qdot)
        else:
            qdot = qdot + null @ damped_pinv(jac, damping) @ v
        null = null - jac_proj_pinv @ jac_proj
    return qdot


def controller_velocity(
    jacobians: Array,
    velocities: Array,
    orders: NDArray[np.int64],
    depths: NDArray[np.int64],
    weights: Array,
    form: str,
    damping: float,
) -> Array:
    """q̇ = Σ_h w_h · hierarchy_h for one control step; ``weights`` shape (n_h,)."""
    qdot = np.zeros(jacobians.shape[2])
    for h in range(depths.shape[0]):
        if weights[h] != 0.0:
            qdot += weights[h] * hierarchy_velocity(jacobians, velocities, orders[h], int(depths[h]), form, damping)
    return qdot
