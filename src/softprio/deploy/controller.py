"""The learned controller q̇ = Σ_h w_h(t) h_h(q, t), online: what the rollout simulates, for a real control loop.

A learned run is a controller, not only the joint trajectory it produced: stepped on the *measured* joints, it
corrects tracking errors and recovers from pushes, where replaying ``trajectory.npz`` cannot. A typical loop::

    from softprio.deploy import LearnedController

    ctrl = LearnedController.load("out/nao-balanced")      # a `softprio run` output folder
    ctrl.reset(t0=clock())                                 # the motion starts now
    while not done:
        q = read_joint_positions()                         # (n,) [rad, m], in ctrl.joint_names order
        qdot = ctrl.step(q, clock())                       # (n,) [rad/s, m/s]
        send_joint_velocities(qdot)
        sleep_until_next_period()

Each step is the rollout's own control step (:mod:`softprio.rollout.step`, the same arithmetic compiled for one
instant; for orientation, pose and posture tasks the general kernel's, :mod:`softprio.rollout.general_step`; a
test holds it equal to the rollout step by step): the same controller, priorities, references, gains,
joint limits and speed bound. Between the control grid's instants the references are interpolated and the
priorities evaluated at the exact time; after the horizon the final references hold while the last feed-forward
velocity dies away (time constant :data:`softprio.rollout.step.END_RAMP`, 0.1 s), so the command does not jump
at the end; ``speed`` < 1 plays the motion
slower (the references and priorities run on τ = speed · t). The joint limits are enforced with the scenario's
control period dt as look-ahead (q + dt q̇ stays inside them), and the speed bound also when measured joints are
already past a limit.
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_float
from softprio.errors import InputError
from softprio.rollout.general_step import pack_general_plan
from softprio.rollout.online import alpha_of, points_of, typed_step
from softprio.rollout.plan import RolloutPlan
from softprio.rollout.step import pack_plan

Array = NDArray[np.float64]


class LearnedController:
    """The learned controller of a rollout plan, stepped online.

    Args:
        plan: the compiled rollout problem (robot, tasks, controller, dt, horizon, priority profile).
        params: the learned priority parameters (n_tasks × n_rbf,); None for a strict hierarchy.
        speed: playback speed (> 0): 1 plays the motion as learned, 0.5 at half speed (twice as long).
    """

    def __init__(self, plan: RolloutPlan, params: ArrayLike | None = None, speed: float = 1.0) -> None:
        if not isinstance(plan, RolloutPlan):
            raise InputError(f"plan must be a RolloutPlan (or use LearnedController.load(run_folder)), got {plan!r}")
        speed = as_float(speed, "speed")
        p = None if params is None or (not plan.controller.uses_priorities and np.size(params) == 0) else params
        self.plan = plan
        self.params: Array | None = None if p is None else plan.profile.check_params(p)
        self.speed = speed
        if self.params is not None:
            lo, hi = plan.profile.bounds
            if np.any(self.params < lo) or np.any(self.params > hi):
                raise InputError(f"priority parameters must lie in the profile's box [{lo[0]:g}, {hi[0]:g}] "
                                 "(the learner keeps them there)")
        pack = pack_general_plan if plan.general else pack_plan  # orientation, pose or posture: the general kernel
        self._packed = pack(plan, self.params, speed)
        self._fb, self._ib, self._wk, self._locked = (self._packed.floats, self._packed.ints, self._packed.work,
                                                      self._packed.locked)
        self._call = typed_step(self._packed.general)
        self._n = plan.robot.n_joints
        self._t0 = 0.0
        # one step now: the first call into the compiled code loads it (about 20 ms), not the user's first period
        self.step(plan.q0, 0.0)

    # -- construction ------------------------------------------------------------------------------------------

    @classmethod
    def from_problem(cls, problem: Any, params: ArrayLike | None, speed: float = 1.0) -> LearnedController:
        """The controller of a :class:`~softprio.scenarios.problem.Problem` with priority ``params`` for its own
        profile and gains (None or empty for a strict hierarchy). For what :func:`~softprio.scenarios.learn` returned
        (learned gains, a finer profile, or a strict hierarchy that beat the priorities) use :meth:`from_result`."""
        from softprio.scenarios.problem import Problem

        if not isinstance(problem, Problem):
            raise InputError(f"problem must be a softprio Problem (build_problem), got {problem!r}")
        return cls(problem.plan, params, speed)

    @classmethod
    def from_result(cls, problem: Any, result: Any, speed: float = 1.0) -> LearnedController:
        """The controller ``learn(problem)`` returned, as it ran: its gains, its profile's resolution, or the strict
        hierarchy that beat the learned priorities (:func:`~softprio.scenarios.learn.deployed_problem`)."""
        from softprio.scenarios.learn import LearnResult, deployed_problem

        if not isinstance(result, LearnResult):
            raise InputError(f"result must be what learn(problem) returned, got {result!r}")
        deployed = deployed_problem(problem, result)
        params = result.params if deployed.plan.controller.uses_priorities else None
        return cls.from_problem(deployed, params, speed)

    @classmethod
    def load(cls, run_dir: str | Path, speed: float = 1.0) -> LearnedController:
        """The controller stored in a ``softprio run`` output folder, from the folder alone: its ``controller.npz``
        holds the robot as used, the tasks with their references, the priorities and every learned parameter
        (:mod:`softprio.runs.folder`); the scenario's URDF, recordings and files need not exist, nothing is fitted.

        The folder must be whole (:func:`softprio.outputs.verify`), and the stored controller rolled out again must
        reproduce its ``trajectory.npz``; else a :class:`ConfigError` in one line. The constructor makes one step
        at the start, so that the first call of the user's loop does not pay for loading the compiled code.
        """
        from softprio.runs.folder import load_run

        problem, params, _ = load_run(run_dir)
        return cls.from_problem(problem, params, speed)

    # -- properties --------------------------------------------------------------------------------------------

    @property
    def joint_names(self) -> list[str]:
        """The joint order of ``q`` and ``q̇``."""
        return list(self.plan.robot.joint_names)

    @property
    def task_names(self) -> list[str]:
        return list(self.plan.task_names)

    @property
    def dt(self) -> float:
        """The scenario's control period [s] (the joint-limit look-ahead; the loop may run faster)."""
        return self.plan.dt

    @property
    def duration(self) -> float:
        """Length of the motion at this speed, T / speed [s]; the final references hold afterwards."""
        return self.plan.horizon / self.speed

    # -- the loop ----------------------------------------------------------------------------------------------

    def reset(self, t0: float = 0.0) -> None:
        """Start the motion at time ``t0`` [s] of the caller's clock: later :meth:`step` times are taken from it."""
        self._t0 = as_float(t0, "t0 [s]")

    def step(self, q: ArrayLike, t: float, out: Array | None = None) -> Array:
        """The joint velocity command q̇ (n,) [rad/s, m/s for prismatic joints] for measured joints ``q`` (n,)
        [rad, m] at time ``t`` [s] of the caller's clock (see :meth:`reset`).

        ``out`` (n,) float64, if given, receives q̇ (and is returned), so a loop allocates nothing. A C-contiguous
        float64 ``q``, a float ``t`` and such an ``out`` go straight into the compiled step, which checks sizes and
        finiteness itself; anything else is checked and converted first (a little slower), and bad input raises
        :class:`InputError` with ``out`` untouched.
        """
        if out is None:
            out = np.empty(self._n)
        if isinstance(t, float):
            try:
                k = self._call(self._fb, self._ib, self._wk, self._locked, q, t - self._t0, out)
            except TypeError:  # not the types a control loop passes: checked and converted below
                k = -4
            if k >= 0:
                return out
        return self._step_checked(q, t, out)

    def _step_checked(self, q: ArrayLike, t: float, out: Array) -> Array:
        qa = self._check_q(q)
        if (type(out) is not np.ndarray or out.dtype != np.float64 or out.shape != (self._n,)
                or not out.flags.writeable or not out.flags.c_contiguous):
            raise InputError(f"out must be a writeable float64 array of shape ({self._n},), got {out!r}")
        try:
            tt = float(t) - self._t0 if isinstance(t, numbers.Real) and not isinstance(t, bool) else float("nan")
        except (TypeError, ValueError, OverflowError):
            tt = float("nan")
        if not np.isfinite(tt):
            raise InputError(f"t must be a finite time [s] (a number), got {t!r}")
        k = self._call(self._fb, self._ib, self._wk, self._locked, qa, tt, out)
        if k < 0:
            raise InputError(f"the compiled step refused its input (code {k}): q {qa!r}, t {t!r}")
        return out

    def _check_q(self, q: ArrayLike) -> Array:
        from softprio.checks import as_array

        kind = np.asarray(q).dtype.kind if isinstance(q, np.ndarray | list | tuple) else "f"
        if kind not in "iuf":
            raise InputError(f"q must be real joint positions [rad, m], got an array of {np.asarray(q).dtype}")
        qa = np.require(as_array(q, "q"), dtype=np.float64, requirements=["C", "W"])
        if qa.shape != (self._n,):
            raise InputError(f"q must have shape ({self._n},) for joints {self.joint_names}, got {qa.shape}")
        if not np.all(np.isfinite(qa)):
            raise InputError("q must be finite")
        return qa

    def alpha(self, t: float) -> Array:
        """Task priorities α (n_tasks,) at time ``t`` [s] (one-hot for a strict hierarchy: the top task)."""
        tau, k = self._instant(t)
        plan = self.plan
        if self.params is None:
            _, a = plan.weights()
            return a[min(k, plan.n_steps - 1)].copy()
        basis = plan.profile.basis(np.array([min(tau, plan.horizon)]), plan.horizon)
        return plan.profile.alpha_from_basis(self.params, basis)[0]

    def references(self, t: float) -> Array:
        """Task reference positions (n_tasks, 3) [m] at time ``t`` [s]: interpolated on the control grid, the final
        ones after the motion."""
        tau, k = self._instant(t)
        refs = self.plan.references
        if k >= self.plan.n_steps:
            return refs[:, -1].copy()
        frac = max(tau / self.plan.dt - k, 0.0)
        return refs[:, k] + frac * (refs[:, k + 1] - refs[:, k])

    def _instant(self, t: float) -> tuple[float, int]:
        tau = max(self.speed * (as_float(t, "t [s]") - self._t0), 0.0)
        if tau >= self.plan.horizon:
            return tau, self.plan.n_steps
        return tau, min(int(np.floor(tau / self.plan.dt + 1e-9)), self.plan.n_steps)

    def last_points(self) -> Array:
        """Task point positions (n_tasks, 3) [m] at the last :meth:`step`'s q."""
        return points_of(self._packed)

    def last_alpha(self) -> Array:
        """The priorities (n_tasks,) the last :meth:`step` used."""
        return alpha_of(self._packed)
