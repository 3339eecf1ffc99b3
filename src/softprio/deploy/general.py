"""The learned controller's step for tasks of any kind (orientation, pose, posture), at any instant.

:func:`softprio.rollout.step.online_step` is the compiled one-instant step of position tasks. For plans with
orientation, pose or posture tasks, :class:`GeneralStep` runs the general rollout kernel
(:func:`softprio.rollout.general.general_kernel`) for one control step from the measured joints, on the instant's
inputs at the motion time τ = speed · t (k = ⌊τ/dt⌋, s = τ/dt − k ∈ [0, 1)):

- positions x_d(τ) = x_d,k + s (x_d,k+1 − x_d,k), feed-forward speed · (x_d,k+1 − x_d,k)/dt;
- orientations R_d(τ) = exp(s dt ω_k) R_d,k with ω_k = log(R_d,k+1 R_d,kᵀ)/dt (the rollout's angular feed-forward,
  so R_d(τ) reaches R_d,k+1 at s = 1), angular feed-forward speed · ω_k;
- postures q_d(τ) = q_d,k + s (q_d,k+1 − q_d,k), feed-forward speed · (q_d,k+1 − q_d,k)/dt;
- after the horizon T = N dt the final references hold and every feed-forward decays from its last value as
  exp(−(τ − T)/END_RAMP) (:data:`softprio.rollout.step.END_RAMP`): no jump in the commanded velocity at T;
- priorities from the profile at τ (clamped to [0, T]); a strict hierarchy's weights row k (the last after T).

At the grid instants t_k = k dt with speed 1 these are the rollout's own inputs, so fed the rollout's joint states the
step returns the rollout's joint velocities (a test holds them equal to 1e-9). The joint limits use dt as look-ahead
(q + dt q̇ stays inside them), and q̇ keeps the speed bound also when the measured joints are already past a limit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from softprio.rollout.step import END_RAMP
from softprio.rotations import exp_map

Array = NDArray[np.float64]


class GeneralStep:
    """One-instant steps of a :class:`~softprio.rollout.plan.RolloutPlan` with tasks of any kind (see the module
    docstring); ``params``: the learned priority parameters (None for a strict hierarchy); ``speed`` > 0."""

    def __init__(self, plan: object, params: Array | None, speed: float) -> None:
        from softprio.rollout.plan import RolloutPlan

        assert isinstance(plan, RolloutPlan)
        self.plan = plan
        self.params = params
        self.speed = float(speed)
        tref, tff, tconst, q_ref, q_ff = plan._general_arrays()
        self._tref, self._tff, self._tconst, self._q_ref, self._q_ff = tref, tff, tconst, q_ref, q_ff
        nt, n = len(plan.tasks), plan.robot.n_joints
        self._omega = plan.angular_feedforward  # (T, N, 3)
        self._strict_w = None if plan.controller.uses_priorities else plan.weights()[0]
        # the instant's inputs (two rows: the kernel also evaluates the tasks after its one step) and its outputs
        self._tref_now = np.zeros((nt, 2, 12))
        self._tff_now = np.zeros((nt, 2, 6))
        self._qref_now = np.zeros((nt, 2, n))
        self._qff_now = np.zeros((nt, 2, n))
        self._w_now = np.zeros((1, plan.structure.depths.shape[0]))
        self._out_q = np.empty((2, n))
        self._out_qdot = np.empty((1, n))
        self._out_x = np.empty((nt, 2, 3))
        self._out_rot = np.empty((nt, 2, 3, 3))
        self._out_err = np.empty((2, nt))
        self._out_ang = np.empty((2, nt))
        self.alpha = np.zeros(nt)

    def _inputs(self, tau: float) -> None:
        plan, speed = self.plan, self.speed
        n_steps, dt = plan.n_steps, plan.dt
        ramp = 0.0
        if tau >= plan.horizon:
            k, s, moving = n_steps, 0.0, False
            ramp = float(np.exp(-(tau - plan.horizon) / END_RAMP))
        else:
            k = min(int(np.floor(tau / dt + 1e-9)), n_steps)
            s, moving = max(tau / dt - k, 0.0), k < n_steps
        tref_now, tff_now = self._tref_now, self._tff_now
        tref_now[:, 0] = self._tref[:, k]
        tff_now[:, 0] = 0.0
        self._qref_now[:, 0] = self._q_ref[:, k]
        self._qff_now[:, 0] = 0.0
        if not moving:  # after the horizon: the last feed-forward dies away (softprio.rollout.step.END_RAMP)
            tff_now[:, 0] = speed * ramp * self._tff[:, n_steps - 1]
            self._qff_now[:, 0] = speed * ramp * self._q_ff[:, n_steps - 1]
        if moving:
            tff_now[:, 0] = speed * self._tff[:, k]
            self._qff_now[:, 0] = speed * self._q_ff[:, k]
            if s > 0.0:
                tref_now[:, 0, :3] += s * (self._tref[:, k + 1, :3] - self._tref[:, k, :3])
                self._qref_now[:, 0] += s * (self._q_ref[:, k + 1] - self._q_ref[:, k])
                for t in range(len(plan.tasks)):
                    w = self._omega[t, k]
                    if np.any(w):
                        rot = exp_map(s * dt * w) @ self._tref[t, k, 3:].reshape(3, 3)
                        tref_now[t, 0, 3:] = rot.ravel()
        tref_now[:, 1] = tref_now[:, 0]
        tff_now[:, 1] = 0.0
        self._qref_now[:, 1] = self._qref_now[:, 0]
        self._qff_now[:, 1] = 0.0
        if self._strict_w is not None:
            self._w_now[0] = self._strict_w[min(k, n_steps - 1)]
            self.alpha = np.zeros(len(plan.tasks))
            self.alpha[plan.structure.orders[int(np.argmax(self._w_now[0])), 0]] = 1.0
        else:
            basis = plan.profile.basis(np.array([min(tau, plan.horizon)]), plan.horizon)
            assert self.params is not None
            self.alpha = plan.profile.alpha_from_basis(self.params, basis)[0]
            self._w_now[0] = self.alpha

    def step(self, q: Array, tt: float, out: Array) -> Array:
        """q̇ (n,) for measured joints ``q`` (n,) at ``tt`` [s] after the start, into ``out``."""
        from softprio.rollout.general import general_kernel

        plan = self.plan
        self._inputs(max(self.speed * tt, 0.0))
        general_kernel(
            q, plan.dt, 1, plan._lower, plan._upper, plan._ch_fixed, plan._ch_dh, plan._ch_prism, plan._ch_mult,
            plan._ch_off, plan._ch_off_cos, plan._ch_off_sin, plan._ch_jidx, plan._ch_len, plan._ch_last_moves,
            plan._task_chain, plan.kinds, plan.row_offsets, plan.rows, plan.joint_selection, self._tref_now,
            self._tff_now, self._qref_now, self._qff_now, self._tconst, plan.structure.orders, plan.structure.depths,
            self._w_now, plan.form == "exact", plan.damping, plan._speed_ref, plan._speed_scale, plan.max_passes,
            self._out_q, self._out_qdot, self._out_x, self._out_rot, self._out_err, self._out_ang,
        )  # fmt: skip
        bound = plan.joint_speed_bounds
        np.clip(self._out_qdot[0], -bound, bound, out=out)
        return out

    def last_points(self) -> Array:
        """Task points (n_tasks, 3) [m] at the last step's q."""
        return self._out_x[:, 0].copy()

    def references(self, tau: float) -> Array:
        """Task reference positions (n_tasks, 3) [m] at motion time ``tau`` (the last step's priorities kept)."""
        alpha, w = self.alpha.copy(), self._w_now.copy()
        self._inputs(tau)
        refs = self._tref_now[:, 0, :3].copy()
        self.alpha, self._w_now[:] = alpha, w
        return refs
