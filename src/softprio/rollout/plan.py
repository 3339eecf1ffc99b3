"""Turn robot, tasks and controller into flat arrays once; run rollouts from priority parameters many times."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_float, as_int, check_allocation
from softprio.control.controllers import OTC, Controller, SoftWeighted, StrictHierarchy, Structure
from softprio.control.solve import joint_speed_bounds, speed_weights
from softprio.errors import InputError
from softprio.priorities import PriorityProfile, check_simplex
from softprio.robots.chain import SerialChain
from softprio.robots.robot import Robot
from softprio.tasks import (
    KIND_POSITION,
    OrientationTask,
    PoseTask,
    PostureTask,
    ReachingTask,
    Task,
    TrackingTask,
    feedforward_velocity,
    task_kind,
)

Array = NDArray[np.float64]
Implementation = Literal["compiled", "numpy"]

#: Solves per control step at most when joints hit their limits (one plain solve and two re-solves).
MAX_LIMIT_PASSES = 3


#: A step-to-step change of a joint velocity above this fraction of its speed bound counts as a jump
#: (:meth:`RolloutResult.velocity_jumps`): 0.5 rad/s in one 10 ms step for the KUKA's 2 rad/s, 50 rad/s².
JUMP_FRACTION = 0.25


@dataclass(frozen=True)
class RolloutResult:
    """What a rollout produced.

    Attributes:
        times: step instants t_k = k·dt, shape (N+1,) [s].
        q: joint trajectory, shape (N+1, n) [rad].
        qdot: joint velocities applied at each step, shape (N, n) [rad/s].
        points: task point positions, shape (n_tasks, N+1, 3) [m].
        references: task reference positions, shape (n_tasks, N+1, 3) [m].
        errors: ‖x_d − x‖ per step and task, shape (N+1, n_tasks) [m].
        alpha: task priorities used at each step, shape (N, n_tasks) (one-hot rows for a strict hierarchy).
        weights: hierarchy weights used at each step, shape (N, n_h).
        task_names: one name per task.
        rotations: task point frames' orientations, shape (n_tasks, N+1, 3, 3) (identity for a posture task), or
            None when every task is a position task.
        angle_errors: angle between each frame and its reference [rad], shape (N+1, n_tasks) (0 for tasks without
            an orientation), or None when every task is a position task.

    For an orientation task ``errors`` holds its angle error [rad]; for a posture task its joint-space distance
    ‖q_d − q‖ over its joints [rad, m]; for a pose task its position error [m] (the angle part is in
    ``angle_errors``).
    """

    times: Array
    q: Array
    qdot: Array
    points: Array
    references: Array
    errors: Array
    alpha: Array
    weights: Array
    task_names: tuple[str, ...]
    rotations: Array | None = None
    angle_errors: Array | None = None

    def final_distances(self, targets: Array) -> Array:
        """Distance of each task point to ``targets`` (n_tasks, 3) at the last step [m]."""
        return np.linalg.norm(self.points[:, -1] - targets, axis=1)

    def velocity_jumps(self, bounds: ArrayLike, fraction: float = JUMP_FRACTION) -> tuple[int, float]:
        """How much the commanded joint velocities jump from one step to the next, against the speed bounds b
        (n,) [rad/s, m/s]: (the number of steps k with max_c |q̇_k+1,c − q̇_k,c| / b_c > ``fraction``, the largest
        such ratio). Joints without a bound (b_c = inf) do not count. A smooth motion changes by a few percent of
        the bound per step; a controller that chatters (a lower task's projected Jacobian near a singularity, at
        the speed bound) flips by most of it, step after step."""
        b = np.asarray(bounds, dtype=float)
        if self.qdot.shape[0] < 2 or not np.any(np.isfinite(b)):
            return 0, 0.0
        ratio = np.abs(np.diff(self.qdot, axis=0))[:, np.isfinite(b)] / b[np.isfinite(b)]
        worst = ratio.max(axis=1)
        return int((worst > fraction).sum()), float(worst.max())


def _check_q0(robot: Robot, q0: ArrayLike) -> Array:
    q = robot.check_q(q0)
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    bad = np.flatnonzero((q < lo) | (q > hi))
    if bad.size:
        j = int(bad[0])
        raise InputError(
            f"q0 is outside the joint limits at joint {j} ({robot.joint_names[j]}): {q[j]:.6g} not in "
            f"[{lo[j]:.6g}, {hi[j]:.6g}] rad"
        )
    return q


def _is_dh_form(f: Array) -> bool:
    """Whether a fixed transform is [[1, 0, 0, a], [0, cα, −sα, 0], [0, sα, cα, d]] (inner DH links, both kinds)."""
    return bool(
        f[0, 0] == 1.0 and f[0, 1] == 0.0 and f[0, 2] == 0.0 and f[1, 0] == 0.0 and f[2, 0] == 0.0
        and f[1, 3] == 0.0 and f[1, 1] == f[2, 2] and f[2, 1] == -f[1, 2]
    )


def _is_prefix(short: SerialChain, long: SerialChain) -> bool:
    """Whether the point of ``short`` is frame k of ``long`` (k = short's joints) for every configuration."""
    k = short.n_chain_joints
    return (
        k < long.n_chain_joints
        and np.array_equal(short.joint_indices, long.joint_indices[:k])
        and np.array_equal(short.offsets, long.offsets[:k])
        and np.array_equal(short.prismatic, long.prismatic[:k])
        and np.array_equal(short.multipliers, long.multipliers[:k])
        and np.allclose(short.fixed, long.fixed[: k + 1], rtol=0.0, atol=1e-15)
    )


def _prefix_sources(task_chains: list[SerialChain]) -> NDArray[np.int64]:
    """Per task, another task whose chain contains this task's chain as a prefix (computed first), else -1."""
    out = np.full(len(task_chains), -1, dtype=np.int64)
    for t, chain in enumerate(task_chains):
        for u, other in enumerate(task_chains):
            if u != t and _is_prefix(chain, other) and not any(
                _is_prefix(other, third) for third in task_chains if third is not other
            ):
                out[t] = u
                break
    return out


class RolloutPlan:
    """A rollout problem compiled to arrays: robot chains, task references, controller structure.

    Args:
        robot: the robot.
        tasks: the tasks, in priority-parameter order.
        controller: :class:`~softprio.control.StrictHierarchy`, :class:`~softprio.control.OTC` or
            :class:`~softprio.control.SoftWeighted`.
        q0: start configuration, shape (n,) [rad], inside the joint limits.
        dt: control period [s], > 0.
        n_steps: number of control steps N ≥ 1.
        profile: the priority model (default :class:`PriorityProfile` with ``n_tasks`` tasks and its defaults).
    """

    def __init__(
        self,
        robot: Robot,
        tasks: Sequence[Task],
        controller: Controller,
        q0: ArrayLike,
        dt: float,
        n_steps: int,
        profile: PriorityProfile | None = None,
    ) -> None:
        dt = as_float(dt, "dt [s]")
        if not dt > 0:
            raise InputError(f"dt must be a finite number > 0 [s], got {dt}")
        n_steps = as_int(n_steps, "n_steps", low=1)
        if isinstance(tasks, str | bytes) or not isinstance(tasks, Sequence):
            raise InputError(f"tasks must be a list of tasks, got {tasks!r}")
        bad = [t for t in tasks if not isinstance(t, TrackingTask | ReachingTask | OrientationTask | PoseTask
                                                   | PostureTask)]
        if bad:
            raise InputError(f"tasks must be TrackingTask, ReachingTask, OrientationTask, PoseTask or PostureTask "
                             f"objects, got {bad[0]!r}")
        if not isinstance(controller, StrictHierarchy | OTC | SoftWeighted):
            raise InputError(f"controller must be a StrictHierarchy, OTC or SoftWeighted, got {controller!r}")
        if not isinstance(robot, Robot):
            raise InputError(f"robot must be a Robot, got {robot!r}")
        n_tasks_given = len(tasks)
        # outputs, references, feed-forward, basis, priorities and weights: about this many floats
        check_allocation(8.0 * (n_steps + 1) * (2 * robot.n_joints + 12 * max(n_tasks_given, 1) + 60),
                         f"a rollout of n_steps={n_steps}")
        if len(tasks) == 0:
            raise InputError("a rollout needs at least one task")
        self.robot = robot
        self.tasks = tuple(tasks)
        self.controller = controller
        self.q0 = _check_q0(robot, q0)
        self.dt = float(dt)
        self.n_steps = int(n_steps)
        n_tasks = len(self.tasks)
        self.profile = profile if profile is not None else PriorityProfile(n_tasks)
        if self.profile.n_tasks != n_tasks:
            raise InputError(f"priority profile is for {self.profile.n_tasks} tasks, the rollout has {n_tasks}")
        self.times: Array = np.arange(self.n_steps + 1, dtype=float) * self.dt
        self.horizon = self.n_steps * self.dt
        self.form = controller.form
        self.damping = float(controller.damping)
        #: λ_p [m/rad] of the projected levels' damped inverses (the exact form's levels below the top).
        self.projected_damping = float(controller.lower_damping)
        mjs = controller.max_joint_speed
        if isinstance(mjs, tuple) and len(mjs) != robot.n_joints:
            raise InputError(f"max_joint_speed has {len(mjs)} bounds for the {robot.n_joints} joints of "
                             f"{robot.name!r}")
        #: The controller's speed bound: one number, or one per joint [rad/s, m/s].
        self.max_joint_speed: float | Array = np.asarray(mjs, dtype=float) if isinstance(mjs, tuple) else float(mjs)
        #: Per-joint speed bounds [rad/s, m/s]: the controller's bound, or the robot's velocity limit if lower.
        self.joint_speed_bounds: Array = joint_speed_bounds(self.max_joint_speed, robot.velocity_limits)
        self._speed_ref, self._speed_scale = speed_weights(self.joint_speed_bounds)
        self.max_passes = MAX_LIMIT_PASSES
        self._lower = np.ascontiguousarray(robot.joint_limits[:, 0])
        self._upper = np.ascontiguousarray(robot.joint_limits[:, 1])
        self.structure: Structure = controller.structure(n_tasks)
        self._basis = self.profile.basis(self.times[:-1], self.horizon)

        # Chains: one per distinct point, padded to the longest.
        points = list(dict.fromkeys(t.point for t in self.tasks if not isinstance(t, PostureTask)))
        if not points:  # postures only: the kernels still want one chain
            points = [robot.point_names[0]]
        chains = [robot.chain(p) for p in points]
        max_k = max(c.n_chain_joints for c in chains)
        self._ch_fixed = np.tile(np.eye(4), (len(chains), max_k + 1, 1, 1))
        self._ch_prism = np.zeros((len(chains), max_k), dtype=np.bool_)
        self._ch_mult = np.ones((len(chains), max_k))
        self._ch_off = np.zeros((len(chains), max_k))
        self._ch_off_cos = np.ones((len(chains), max_k))
        self._ch_off_sin = np.zeros((len(chains), max_k))
        self._ch_jidx = np.zeros((len(chains), max_k), dtype=np.int64)
        self._ch_len = np.array([c.n_chain_joints for c in chains], dtype=np.int64)
        self._ch_last_moves = np.array([c.last_joint_moves_point for c in chains], dtype=np.bool_)
        self._ch_dh = np.zeros((len(chains), max_k + 1), dtype=np.bool_)
        for i, c in enumerate(chains):
            k = c.n_chain_joints
            self._ch_fixed[i, : k + 1] = c.fixed
            self._ch_prism[i, :k] = c.prismatic
            self._ch_mult[i, :k] = c.multipliers
            self._ch_off[i, :k] = c.offsets
            self._ch_off_cos[i, :k] = np.cos(c.offsets)
            self._ch_off_sin[i, :k] = np.sin(c.offsets)
            self._ch_jidx[i, :k] = c.joint_indices
            self._ch_dh[i, : k + 1] = [_is_dh_form(f) for f in c.fixed]

        # Tasks.
        self.task_names = tuple(t.name for t in self.tasks)
        if len(set(self.task_names)) != n_tasks:
            raise InputError(f"task names must be distinct, got {list(self.task_names)}")
        self._task_chain = np.array([points.index(t.point) if t.point in points else 0 for t in self.tasks],
                                    dtype=np.int64)
        self._task_prefix = _prefix_sources([chains[c] for c in self._task_chain])
        self.kinds = np.array([task_kind(t) for t in self.tasks], dtype=np.int64)
        #: Whether a task is not a position task: rollouts then run on the general kernel.
        self.general = bool(np.any(self.kinds != KIND_POSITION))
        self._build_task_arrays(robot)
        self.gains = np.array([t.gain for t in self.tasks], dtype=float)
        self.tolerances = np.array([t.tolerance for t in self.tasks], dtype=float)
        self.targets = np.stack([np.asarray(t.target, dtype=float) for t in self.tasks])

    def _build_task_arrays(self, robot: Robot) -> None:
        """References and feed-forward velocities of every task, and the general kernel's row layout."""
        from softprio.rotations import angular_velocities

        n, n_steps, nt = robot.n_joints, self.n_steps, len(self.tasks)
        self.references = np.zeros((nt, n_steps + 1, 3))
        self.rotation_references = np.tile(np.eye(3), (nt, n_steps + 1, 1, 1))
        self.angular_feedforward = np.zeros((nt, n_steps, 3))
        self.joint_references = np.zeros((nt, n_steps + 1, n))
        self.joint_feedforward = np.zeros((nt, n_steps, n))
        self.joint_selection = np.zeros((nt, n), dtype=np.int64)
        self.rows = np.zeros(nt, dtype=np.int64)
        self.angle_weights = np.ones(nt)
        for i, t in enumerate(self.tasks):
            if isinstance(t, PostureTask):
                sel = t.joint_indices(robot.joint_names)
                k = sel.shape[0]
                ref = t.joint_samples(self.q0, n_steps, sel)
                lo, hi = robot.joint_limits[sel, 0], robot.joint_limits[sel, 1]
                bad = [(robot.joint_names[j], float(ref[:, c].min()), float(ref[:, c].max())) for c, j in enumerate(sel)
                       if ref[:, c].min() < lo[c] - 1e-12 or ref[:, c].max() > hi[c] + 1e-12]
                if bad:
                    name, low, high = bad[0]
                    j = robot.joint_names.index(name)
                    raise InputError(f"task {t.name!r}: the posture of joint {name!r} ({low:.6g} … {high:.6g}) leaves "
                                     f"its limits [{robot.joint_limits[j, 0]:.6g}, {robot.joint_limits[j, 1]:.6g}]")
                self.joint_selection[i, :k] = sel
                self.joint_references[i, :, :k] = ref
                self.joint_feedforward[i, :, :k] = np.diff(ref, axis=0) / self.dt
                self.rows[i] = k
                continue
            pose = robot.pose(t.point, self.q0)
            if isinstance(t, OrientationTask):
                self.references[i] = pose[:3, 3]
                self.rows[i] = 3
            else:
                self.references[i] = t.reference_samples(pose[:3, 3].copy(), n_steps)
                self.rows[i] = 6 if isinstance(t, PoseTask) else 3
            if isinstance(t, OrientationTask | PoseTask):
                rots = t.rotation_samples(pose[:3, :3].copy(), n_steps)
                self.rotation_references[i] = rots
                self.angular_feedforward[i] = angular_velocities(rots, self.dt)
            if isinstance(t, PoseTask):
                self.angle_weights[i] = t.weight
        self.row_offsets = np.concatenate([[0], np.cumsum(self.rows)[:-1]]).astype(np.int64)
        self.feedforward = np.stack([feedforward_velocity(r, self.dt) for r in self.references])
        self.rotation_targets = np.ascontiguousarray(self.rotation_references[:, -1])

    def check_gains(self, gains: ArrayLike | None) -> Array:
        """Feedback gains per task [1/s], shape (n_tasks,): the tasks' own for None, else ``gains`` checked
        (finite, ≥ 0, gain·dt < 2 so that the discrete loop e ← e·(1 − gain·dt) converges)."""
        if gains is None:
            return self.gains
        g = np.asarray(gains, dtype=float)
        # one test: NaN fails g >= 0, ±inf fails one of the two
        if g.shape != self.gains.shape or not ((g >= 0.0) & (g * self.dt < 2.0)).all():
            raise InputError(f"gains must be {len(self.tasks)} finite numbers in [0, {2.0 / self.dt:g}) 1/s (gain·dt "
                             f"< 2), got {np.array2string(g, precision=4)}")
        return np.ascontiguousarray(g)

    def _general_arrays(self, gains: Array | None = None) -> tuple[Array, Array, Array, Array, Array]:
        """The general kernel's packed task arrays: tref (T, N+1, 12), tff (T, N+1, 6), tconst (T, 15), q_ref and
        q_ff (T, N+1, n) (see :func:`softprio.rollout.general._frame_task`); built once (``gains`` other than the
        tasks' own replace tconst's first column in a copy)."""
        cached = getattr(self, "_packed_general", None)
        if cached is not None and gains is not None and gains is not self.gains:
            tconst = cached[2].copy()
            tconst[:, 0] = gains
            return cached[0], cached[1], tconst, cached[3], cached[4]
        if cached is not None:
            return cached
        nt, n1 = len(self.tasks), self.n_steps + 1
        tref = np.concatenate([self.references, self.rotation_references.reshape(nt, n1, 9)], axis=2)
        tff = np.zeros((nt, n1, 6))
        tff[:, :-1, :3] = self.feedforward
        tff[:, :-1, 3:] = self.angular_feedforward
        tconst = np.concatenate([self.gains[:, None], self.tolerances[:, None], self.angle_weights[:, None],
                                 self.targets, self.rotation_targets.reshape(nt, 9)], axis=1)
        q_ff = np.zeros((nt, n1, self.robot.n_joints))
        q_ff[:, :-1] = self.joint_feedforward
        packed = tuple(np.ascontiguousarray(a) for a in (tref, tff, tconst, self.joint_references, q_ff))
        self._packed_general = packed
        return self._general_arrays(gains) if gains is not None else packed  # type: ignore[return-value]

    @property
    def n_params(self) -> int:
        """Number of priority parameters (0 for a strict hierarchy)."""
        return self.profile.n_params if self.controller.uses_priorities else 0

    def alpha(self, params: ArrayLike, implementation: Implementation = "compiled") -> Array:
        """Task priorities α at the N control steps, shape (N, n_tasks).

        The compiled version (:func:`~softprio.rollout.kernel.alpha_kernel`) equals
        :meth:`PriorityProfile.alpha_from_basis` (the ``"numpy"`` one) to rounding.
        """
        if implementation == "numpy":
            return self.profile.alpha_from_basis(params, self._basis)
        from softprio.rollout.kernel import alpha_kernel

        p = self.profile.check_params(params)
        out = np.empty((self.n_steps, self.profile.n_tasks))
        alpha_kernel(self._basis, p, self.profile.n_tasks, self.profile.n_rbf, float(self.profile.scale),
                     float(self.profile.shift), out)
        return out

    def weights(
        self,
        params: ArrayLike | None = None,
        alpha: ArrayLike | None = None,
        implementation: Implementation = "compiled",
    ) -> tuple[Array, Array]:
        """Hierarchy weights (N, n_h) and task priorities (N, n_tasks) from parameters or explicit priorities."""
        n_tasks = len(self.tasks)
        if not self.controller.uses_priorities:
            if params is not None or alpha is not None:
                raise InputError("a StrictHierarchy has fixed priorities; do not pass params or alpha")
            assert isinstance(self.controller, StrictHierarchy)
            w = self.controller.weights(n_tasks, self.times[:-1])
            a = np.zeros((self.n_steps, n_tasks))
            top = self.structure.orders[np.argmax(w, axis=1), 0]
            a[np.arange(self.n_steps), top] = 1.0
            return w, a
        if (params is None) == (alpha is None):
            raise InputError(f"{type(self.controller).__name__} needs exactly one of params or alpha")
        if params is not None:
            a = self.alpha(params, implementation)
        else:
            assert alpha is not None
            a = check_simplex(alpha, self.n_steps, n_tasks)
        return a, a

    def run(
        self,
        params: ArrayLike | None = None,
        alpha: ArrayLike | None = None,
        implementation: Implementation = "compiled",
        gains: ArrayLike | None = None,
    ) -> RolloutResult:
        """Simulate the closed loop for N steps.

        Args:
            params: flat priority parameters, shape (n_tasks × n_rbf,) (OTC and SoftWeighted).
            alpha: explicit priorities instead, shape (N, n_tasks), rows on the simplex.
            implementation: ``"compiled"`` (numba kernel) or ``"numpy"`` (the reference).
            gains: feedback gains per task [1/s], shape (n_tasks,), instead of the tasks' own (learned gains).
        """
        if implementation not in ("compiled", "numpy"):
            raise InputError(f"unknown implementation {implementation!r}; expected 'compiled' or 'numpy'")
        w, a = self.weights(params, alpha, implementation)
        g = self.check_gains(gains)
        rot: Array | None = None
        ang: Array | None = None
        if implementation == "compiled" and self.general:
            q, qdot, x, rot, err, ang = self._run_general(w, g)
        elif implementation == "compiled":
            q, qdot, x, err = self._run_compiled(w, g)
        else:
            from softprio.rollout.reference import rollout_reference

            if self.general:
                q, qdot, x, err, rot, ang = rollout_reference(self, w, frames=True, gains=g)
            else:
                q, qdot, x, err = rollout_reference(self, w, gains=g)
        return RolloutResult(self.times, q, qdot, x, self.references, err, a, w, self.task_names, rot, ang)

    def outputs(self, weights: Array, gains: ArrayLike | None = None) -> tuple[Array, Array, Array, Array | None]:
        """The compiled rollout's joint trajectory (N+1, n), task points (n_tasks, N+1, 3), errors (N+1, n_tasks) and
        angle errors (N+1, n_tasks) (None when every task is a position task), from hierarchy weights (N, n_h) and
        feedback ``gains`` (n_tasks,) [1/s] (default the tasks' own)."""
        g = self.check_gains(gains)
        if self.general:
            q, _, x, _, err, ang = self._run_general(weights, g)
            return q, x, err, ang
        q, _, x, err = self._run_compiled(weights, g)
        return q, x, err, None

    def _run_general(self, weights: Array, gains: Array | None = None) -> tuple[Array, Array, Array, Array, Array,
                                                                                Array]:
        """The general kernel (:mod:`softprio.rollout.general`): q, q̇, points, frames, errors, angle errors."""
        from softprio.rollout.general import general_kernel

        n, nt, n_steps = self.robot.n_joints, len(self.tasks), self.n_steps
        out_q = np.empty((n_steps + 1, n))
        out_qdot = np.empty((n_steps, n))
        out_x = np.empty((nt, n_steps + 1, 3))
        out_rot = np.empty((nt, n_steps + 1, 3, 3))
        out_err = np.empty((n_steps + 1, nt))
        out_ang = np.empty((n_steps + 1, nt))
        tref, tff, tconst, q_ref, q_ff = self._general_arrays(gains)
        general_kernel(
            self.q0, self.dt, n_steps, self._lower, self._upper,
            self._ch_fixed, self._ch_dh, self._ch_prism, self._ch_mult, self._ch_off, self._ch_off_cos,
            self._ch_off_sin, self._ch_jidx, self._ch_len, self._ch_last_moves, self._task_chain, self.kinds,
            self.row_offsets, self.rows, self.joint_selection, tref, tff, q_ref, q_ff, tconst, self.structure.orders,
            self.structure.depths, np.ascontiguousarray(weights), self.form == "exact",
            self.damping, self.projected_damping, self._speed_ref, self._speed_scale, self.max_passes, out_q,
            out_qdot, out_x, out_rot, out_err, out_ang,
        )  # fmt: skip
        return out_q, out_qdot, out_x, out_rot, out_err, out_ang

    def _run_compiled(self, weights: Array, gains: Array | None = None) -> tuple[Array, Array, Array, Array]:
        from softprio.rollout.kernel import rollout_kernel

        if self.general:
            raise InputError("this plan has orientation, pose or posture tasks: use the general kernel (run)")

        n, n_tasks, n_steps = self.robot.n_joints, len(self.tasks), self.n_steps
        out_q = np.empty((n_steps + 1, n))
        out_qdot = np.empty((n_steps, n))
        out_x = np.empty((n_tasks, n_steps + 1, 3))
        out_err = np.empty((n_steps + 1, n_tasks))
        rollout_kernel(
            self.q0, self.dt, n_steps, self._lower, self._upper,
            self._ch_fixed, self._ch_dh, self._ch_prism, self._ch_mult, self._ch_off, self._ch_off_cos,
            self._ch_off_sin, self._ch_jidx, self._ch_len, self._ch_last_moves, self._task_chain, self._task_prefix,
            self.references, self.feedforward, self.gains if gains is None else gains, self.tolerances, self.targets,
            self.structure.orders, self.structure.depths, np.ascontiguousarray(weights), self.form == "exact",
            self.damping, self.projected_damping, self._speed_ref, self._speed_scale, self.max_passes, out_q,
            out_qdot, out_x, out_err,
        )  # fmt: skip
        return out_q, out_qdot, out_x, out_err

    def kinematics(self, q: ArrayLike) -> tuple[Array, Array]:
        """Task point positions (n_tasks, 3) [m] and position Jacobians (n_tasks, 3, n) at ``q`` (compiled)."""
        from softprio.rollout.kernel import points_and_jacobians

        return points_and_jacobians(
            np.asarray(q, dtype=float), self._ch_fixed, self._ch_dh, self._ch_prism, self._ch_mult, self._ch_off,
            self._ch_off_cos, self._ch_off_sin, self._ch_jidx, self._ch_len, self._ch_last_moves, self._task_chain,
        )  # fmt: skip

    def trajectory_errors(self, qs: ArrayLike) -> tuple[Array, Array, Array | None]:
        """What a rollout reports, for any joint trajectory ``qs`` (N+1, n) (e.g. an executed one): task points
        (n_tasks, N+1, 3) [m] (0 for a posture), per-step errors (N+1, n_tasks) — ‖x_d − x‖ [m] for positions and
        poses, the angle of R_d Rᵀ [rad] for orientations, ‖q_d − q‖ over the posture's joints [rad, m] — and the
        angle errors (N+1, n_tasks) [rad] of orientation and pose tasks (None when every task is a position task)."""
        from softprio.rotations import angle_between
        from softprio.tasks import KIND_ORIENTATION, KIND_POSE, KIND_POSTURE

        q = np.asarray(qs, dtype=float)
        if q.ndim != 2 or q.shape != (self.n_steps + 1, self.robot.n_joints):
            raise InputError(f"qs must have shape ({self.n_steps + 1}, {self.robot.n_joints}), got {q.shape}")
        nt, n1 = len(self.tasks), self.n_steps + 1
        points = np.zeros((nt, n1, 3))
        errors = np.zeros((n1, nt))
        angles = np.zeros((n1, nt)) if self.general else None
        for i, task in enumerate(self.tasks):
            kind = self.kinds[i]
            if kind == KIND_POSTURE:
                sel = self.joint_selection[i, : self.rows[i]]
                errors[:, i] = np.linalg.norm(self.joint_references[i, :, : sel.shape[0]] - q[:, sel], axis=1)
                continue
            points[i] = self.robot.positions(task.point, q)
            errors[:, i] = np.linalg.norm(self.references[i] - points[i], axis=1)
            if kind in (KIND_ORIENTATION, KIND_POSE):
                assert angles is not None
                for k in range(n1):
                    rot = self.robot.pose(task.point, q[k])[:3, :3]
                    angles[k, i] = angle_between(self.rotation_references[i, k], rot)
                if kind == KIND_ORIENTATION:
                    errors[:, i] = angles[:, i]
        return points, errors, angles

    def trajectory_kinematics(self, qs: ArrayLike) -> tuple[Array, Array]:
        """Task point positions (K, n_tasks, 3) [m] and position Jacobians (K, n_tasks, 3, n) at K configurations
        ``qs`` (K, n) (compiled, one call)."""
        from softprio.rollout.kernel import trajectory_points_and_jacobians

        qs = np.ascontiguousarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.robot.n_joints:
            raise InputError(f"qs must have shape (K, {self.robot.n_joints}), got {qs.shape}")
        nt = len(self.tasks)
        pos = np.empty((qs.shape[0], nt, 3))
        jac = np.empty((qs.shape[0], nt, 3, qs.shape[1]))
        trajectory_points_and_jacobians(
            qs, self._ch_fixed, self._ch_dh, self._ch_prism, self._ch_mult, self._ch_off, self._ch_off_cos,
            self._ch_off_sin, self._ch_jidx, self._ch_len, self._ch_last_moves, self._task_chain, pos, jac,
        )  # fmt: skip
        return pos, jac


def rollout(
    robot: Robot,
    tasks: Sequence[Task],
    controller: Controller,
    q0: ArrayLike,
    dt: float,
    n_steps: int,
    params: ArrayLike | None = None,
    alpha: ArrayLike | None = None,
    profile: PriorityProfile | None = None,
    implementation: Implementation = "compiled",
) -> RolloutResult:
    """One rollout: :class:`RolloutPlan` then :meth:`RolloutPlan.run`. For many rollouts keep the plan."""
    plan = RolloutPlan(robot, tasks, controller, q0, dt, n_steps, profile)
    return plan.run(params=params, alpha=alpha, implementation=implementation)
