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

import numpy as np

from softprio.control.solve import controller_velocity
from softprio.tasks import tolerance_activation


def rollout_reference(plan, weights):  # type: ignore[no-untyped-def]
    """Simulate ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan`) with hierarchy ``weights`` (N, n_h).

    Returns ``(q, qdot, x, err)`` with shapes (N+1, n), (N, n), (n_tasks, N+1, 3), (N+1, n_tasks).
    """
    robot, n_steps, dt = plan.robot, plan.n_steps, plan.dt
    n, n_tasks = robot.n_joints, len(plan.tasks)
    lower, upper = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    q = plan.q0.copy()
    out_q = np.zeros((n_steps + 1, n))
    out_qdot = np.zeros((n_steps, n))
    out_x = np.zeros((n_tasks, n_steps + 1, 3))
    out_err = np.zeros((n_steps + 1, n_tasks))
    out_q[0] = q
    for k in range(n_steps + 1):
        jacs = np.zeros((n_tasks, 3, n))
        vels = np.zeros((n_tasks, 3))
        acts = np.ones(n_tasks)
        for i, task in enumerate(plan.tasks):
            x = robot.position(task.point, q)
            out_x[i, k] = x
            out_err[k, i] = np.linalg.norm(plan.references[i, k] - x)
            if k < n_steps:
                acts[i] = tolerance_activation(float(np.linalg.norm(x - plan.targets[i])), plan.tolerances[i])
                vels[i] = plan.feedforward[i, k] + plan.gains[i] * (plan.references[i, k] - x)
                jacs[i] = robot.jacobian(task.point, q)
        if k == n_steps:
            break
        locked = np.zeros(n, dtype=bool)
        for _ in range(plan.max_passes):
            solve_jacs = np.where(locked[None, None, :], 0.0, jacs)
            qdot = controller_velocity(
                solve_jacs, vels, plan.structure.orders, plan.structure.depths, weights[k], plan.form, plan.damping,
                acts, plan.max_joint_speed,
            )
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
