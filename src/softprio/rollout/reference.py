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
StepController = Callable[[Any, Any, Array, Array], Array]


def rollout_reference(
    plan: Any,
    weights: Array,
    kinematics: Kinematics | None = None,
    step_controller: StepController | None = None,
    frames: bool = False,
    gains: Array | None = None,
) -> Any:
    """Simulate ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan`) with hierarchy ``weights`` (N, n_h).

    Args:
        kinematics: ``q -> (positions (n_tasks, 3), Jacobians (n_tasks, 3, n))``; default the robot's own
            :meth:`Robot.position` and :meth:`Robot.jacobian` (the benchmarks pass a peer library's). Position
            tasks only.
        step_controller: ``(jacobians, velocities, activations, weights_k) -> q̇ (n,)``; default
            :func:`softprio.control.solve.controller_velocity` with the plan's structure and options.
        frames: also return the frames and angle errors (see below).
        gains: feedback gains per task [1/s], shape (n_tasks,) (default the tasks' own).

    Returns ``(q, qdot, x, err)`` with shapes (N+1, n), (N, n), (n_tasks, N+1, 3), (N+1, n_tasks); with ``frames``
    also the frames' rotations (n_tasks, N+1, 3, 3) and angle errors (N+1, n_tasks) [rad].

    Orientation, pose and posture tasks (see :mod:`softprio.rollout.general`): their rows are the angular part of the
    geometric Jacobian (times the pose weight), [J_p; w J_ω], or rows of the identity; their desired velocities
    ω_d + K log(R_d Rᵀ), [v_p; w ω], or q̇_d + K (q_d − q) on the posture's joints.
    """
    from softprio.rotations import log_map
    from softprio.tasks import KIND_ORIENTATION, KIND_POSE, KIND_POSITION, KIND_POSTURE

    robot, n_steps, dt = plan.robot, plan.n_steps, plan.dt
    task_gains = plan.gains if gains is None else np.asarray(gains, dtype=float)
    n, n_tasks = robot.n_joints, len(plan.tasks)
    lower, upper = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    general = bool(np.any(plan.kinds != KIND_POSITION))
    if general and kinematics is not None:
        raise ValueError("custom kinematics are for position tasks only")
    if kinematics is None:

        def kinematics(q: Array) -> tuple[Array, Array]:
            return (np.stack([robot.position(t.point, q) for t in plan.tasks]),
                    np.stack([robot.jacobian(t.point, q) for t in plan.tasks]))

    if step_controller is None:

        def step_controller(jacs: Any, vels: Any, acts: Array, w: Array) -> Array:
            return controller_velocity(jacs, vels, plan.structure.orders, plan.structure.depths, w, plan.form,
                                       plan.damping, acts, plan.joint_speed_bounds, plan.projected_damping)

    def general_step(q: Array, k: int) -> tuple[list[Array], list[Array], Array, Array, Array, Array, Array]:
        """Per task: Jacobian rows, desired velocity, activation, point, frame, error, angle error."""
        jacs, vels = [], []
        acts, xs, rots = np.ones(n_tasks), np.zeros((n_tasks, 3)), np.tile(np.eye(3), (n_tasks, 1, 1))
        err, ang = np.zeros(n_tasks), np.zeros(n_tasks)
        for i, t in enumerate(plan.tasks):
            kind, gain = plan.kinds[i], task_gains[i]
            if kind == KIND_POSTURE:
                sel = plan.joint_selection[i, : plan.rows[i]]
                e = plan.joint_references[i, k, : sel.shape[0]] - q[sel]
                jacs.append(np.eye(n)[sel])
                ff = plan.joint_feedforward[i, min(k, n_steps - 1), : sel.shape[0]]
                vels.append(ff + gain * e)
                err[i] = float(np.linalg.norm(e))
                continue
            pose = robot.pose(t.point, q)
            geo = robot.geometric_jacobian(t.point, q)
            xs[i], rots[i] = pose[:3, 3], pose[:3, :3]
            e_p = plan.references[i, k] - xs[i]
            err[i] = float(np.linalg.norm(e_p))
            kf = min(k, n_steps - 1)
            v_p = plan.feedforward[i, kf] + gain * e_p
            if kind == KIND_POSITION:
                jacs.append(geo[:3])
                vels.append(v_p)
                acts[i] = tolerance_activation(float(np.linalg.norm(xs[i] - plan.targets[i])), plan.tolerances[i])
                continue
            e_r = log_map(plan.rotation_references[i, k] @ rots[i].T)
            ang[i] = float(np.linalg.norm(e_r))
            v_r = plan.angular_feedforward[i, kf] + gain * e_r
            if kind == KIND_ORIENTATION:
                err[i] = ang[i]
                jacs.append(geo[3:])
                vels.append(v_r)
                target = plan.rotation_targets[i] @ rots[i].T
                angle = float(np.arccos(np.clip(0.5 * (np.trace(target) - 1.0), -1.0, 1.0)))
                acts[i] = tolerance_activation(angle, plan.tolerances[i])
            else:
                assert kind == KIND_POSE
                w = plan.angle_weights[i]
                jacs.append(np.vstack([geo[:3], w * geo[3:]]))
                vels.append(np.concatenate([v_p, w * v_r]))
        return jacs, vels, acts, xs, rots, err, ang

    q = plan.q0.copy()
    out_q = np.zeros((n_steps + 1, n))
    out_qdot = np.zeros((n_steps, n))
    out_x = np.zeros((n_tasks, n_steps + 1, 3))
    out_err = np.zeros((n_steps + 1, n_tasks))
    out_rot = np.tile(np.eye(3), (n_tasks, n_steps + 1, 1, 1))
    out_ang = np.zeros((n_steps + 1, n_tasks))
    out_q[0] = q
    for k in range(n_steps + 1):
        if general or frames:
            jac_list, vel_list, acts, x, rots, err, ang = general_step(q, k)
            out_x[:, k], out_rot[:, k], out_err[k], out_ang[k] = x, rots, err, ang
        else:
            x, jacs = kinematics(q)
            out_x[:, k] = x
            out_err[k] = np.linalg.norm(plan.references[:, k] - x, axis=1)
        if k == n_steps:
            break
        if not (general or frames):
            acts = np.array([tolerance_activation(float(np.linalg.norm(x[i] - plan.targets[i])), plan.tolerances[i])
                             for i in range(n_tasks)])
            vels = plan.feedforward[:, k] + task_gains[:, None] * (plan.references[:, k] - x)
        locked = np.zeros(n, dtype=bool)
        for _ in range(plan.max_passes):
            if general or frames:
                qdot = step_controller([np.where(locked[None, :], 0.0, j) for j in jac_list], vel_list, acts,
                                       weights[k])
            else:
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
    if frames:
        return out_q, out_qdot, out_x, out_err, out_rot, out_ang
    return out_q, out_qdot, out_x, out_err
