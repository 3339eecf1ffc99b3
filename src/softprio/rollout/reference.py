"""The numpy reference rollout: the readable specification of :func:`softprio.rollout.kernel.rollout_kernel`.

It uses the robot's own kinematics (:meth:`Robot.position`, :meth:`Robot.jacobian`) and the controller maths of
:mod:`softprio.control.solve`; tests hold the compiled kernel equal to it to 1e-9.

One control step k (t_k = k·dt), for every task i with point position x_i and Jacobian J_i at q_k:

1. v_i = ẋ_d,i,k + K_i (x_d,i,k − x_i); a_i = tolerance activation (1 without a tolerance), which scales the task's
   contribution and projector inside every hierarchy (see :mod:`softprio.control.solve`).
2. Joint limits by clamping with re-solving: q̇ = Σ_h w_k,h hierarchy_h; joints whose next value q_k + dt q̇ would
   leave [lower, upper] are locked (their Jacobian columns zeroed, so every task is re-solved without them) and
   q̇ is recomputed, at most ``max_passes`` solves per step; the final q_k+1 is clipped to the limits, and the
   reported q̇ is (q_k+1 − q_k)/dt. Joints are never outside their limits.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.control.solve import controller_velocity
from softprio.tasks import tolerance_activation

Array = NDArray[np.float64]


Kinematics = Callable[[Array], tuple[Array, Array]]
StepController = Callable[[Array, Array, Array, Array], Array]


def rollout_reference(
    plan: Any,
    weights: Array,
    kinematics: Kinematics | None = None,
    step_controller: StepController | None = None,
) -> tuple[Array, Array, Array, Array]:
    """Simulate ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan`) with hierarchy ``weights`` (N, n_h).

    Args:
        kinematics: ``q -> (positions (n_tasks, 3), Jacobians (n_tasks, 3, n))``; default the robot's own
            :meth:`Robot.position` and :meth:`Robot.jacobian` (the benchmarks pass a peer library's).
        step_controller: ``(jacobians, velocities, activations, weights_k) -> q̇ (n,)``; default
            :func:`softprio.control.solve.controller_velocity` with the plan's structure and options.

    Returns ``(q, qdot, x, err)`` with shapes (N+1, n), (N, n), (n_tasks, N+1, 3), (N+1, n_tasks).
    """
    robot, n_steps, dt = plan.robot, plan.n_steps, plan.dt
    n, n_tasks = robot.n_joints, len(plan.tasks)
    lower, upper = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    if kinematics is None:

        def kinematics(q: Array) -> tuple[Array, Array]:
            return (np.stack([robot.position(t.point, q) for t in plan.tasks]),
                    np.stack([robot.jacobian(t.point, q) for t in plan.tasks]))

    if step_controller is None:

        def step_controller(jacs: Array, vels: Array, acts: Array, w: Array) -> Array:
            return controller_velocity(jacs, vels, plan.structure.orders, plan.structure.depths, w, plan.form,
                                       plan.damping, acts, plan.joint_speed_bounds)

    q = plan.q0.copy()
    out_q = np.zeros((n_steps + 1, n))
    out_qdot = np.zeros((n_steps, n))
    out_x = np.zeros((n_tasks, n_steps + 1, 3))
    out_err = np.zeros((n_steps + 1, n_tasks))
    out_q[0] = q
    for k in range(n_steps + 1):
        x, jacs = kinematics(q)
        out_x[:, k] = x
        out_err[k] = np.linalg.norm(plan.references[:, k] - x, axis=1)
        if k == n_steps:
            break
        acts = np.array([tolerance_activation(float(np.linalg.norm(x[i] - plan.targets[i])), plan.tolerances[i])
                         for i in range(n_tasks)])
        vels = plan.feedforward[:, k] + plan.gains[:, None] * (plan.references[:, k] - x)
        locked = np.zeros(n, dtype=bool)
        for _ in range(plan.max_passes):
            qdot = step_controller(np.where(locked[None, None, :], 0.0, jacs), vels, acts, weights[k])
            q_next = q + dt * qdot
            newly = ~locked & ((q_next > upper) | (q_next < lower))
            if not newly.any():
                break
            locked |= newly
        q_next = np.clip(q + dt * qdot, lower, upper)
        out_qdot[k] = (q_next - q) / dt
        q = q_next
        out_q[k + 1] = q
    return out_q, out_qdot, out_x, out_err
