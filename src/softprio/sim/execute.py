"""Closed-loop execution of a learned run under physics (MuJoCo), beside the open-loop replay of its trajectory.

Three executions of a run (``softprio execute RUN_DIR --out DIR``), each from the run's start configuration at rest,
for the run's horizon, with physics at :data:`~softprio.sim.model.PHYSICS_DT` and the command held over each
control period dt of the scenario:

- **closed loop**: :class:`~softprio.deploy.LearnedController` stepped every dt on the *simulated measured* joints;
- **open loop**: the joint velocities q̇_k of ``trajectory.npz`` sent in turn, whatever the joints do;
- with a **push**, both again while a constant force acts on a point of the robot for a while.

Both send joint velocity commands to the same servos (:mod:`softprio.sim.model`): a velocity servo has no memory of
positions, so a deviation a push causes stays unless the commands correct it — the closed loop does, the replay
cannot. Each execution is scored like the kinematic rollout (:meth:`~softprio.scenarios.problem.Problem.
evaluate_outputs`) on the simulated joints at the control instants: task errors, A-level constraint values, and the
final distance of each task point to its final reference.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.errors import ConfigError
from softprio.sim.model import PHYSICS_DT, SimModel

Array = NDArray[np.float64]
Command = Callable[[Array, float, int], Array]

@dataclass(frozen=True)
class Push:
    """A constant force on a point of the robot over a time window.

    Attributes:
        point: the robot point it acts on.
        force: the force in the world frame (3,) [N].
        start: when it starts [s] (from the start of the motion).
        duration: how long it lasts [s].
    """

    point: str
    force: Array
    start: float
    duration: float

    def active(self, t: float) -> bool:
        return self.start <= t < self.start + self.duration

    def describe(self) -> dict[str, Any]:
        return {"point": self.point, "force": [float(f) for f in self.force], "start": self.start,
                "duration": self.duration}


def _number(text: str, what: str, push: str, form: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"--push {push!r}: {what} {text.strip()!r} is not a number; expected {form}") from None
    if not np.isfinite(value):
        raise ConfigError(f"--push {push!r}: {what} must be a finite number, got {text.strip()!r}")
    return value


def parse_push(text: str, points: list[str], horizon: float | None = None, physics_dt: float = PHYSICS_DT) -> Push:
    """A push from ``POINT:FORCE_N@START_S+DURATION_S``: FORCE_N is a magnitude (the force then points down, −z) or
    a world-frame vector ``FX,FY,FZ``; e.g. ``left_hand:2@0.5+0.3`` or ``ee:0,30,0@1+0.2``. Spaces around the parts
    are allowed. With ``horizon`` [s], the push must start within the motion; it must last at least one physics
    step and have a force between 1e-6 N and 1e4 N."""
    form = "POINT:FORCE_N@START_S+DURATION_S (e.g. 'ee:20@0.5+0.3', or 'ee:0,20,0@0.5+0.3' for a vector in N)"
    if not isinstance(text, str):
        raise ConfigError(f"--push {text!r}: expected {form}")
    point, sep1, rest = text.partition(":")
    force_text, sep2, when = rest.rpartition("@")
    start_text, sep3, duration_text = when.partition("+")
    if not (sep1 and sep2 and sep3) or not point.strip() or not force_text.strip():
        raise ConfigError(f"--push {text!r}: expected {form}")
    point = point.strip()
    if point not in points:
        import difflib

        close = difflib.get_close_matches(point, points, n=3)
        hint = f"; closest: {close}" if close else ""
        raise ConfigError(f"--push {text!r}: unknown point {point!r}; the robot's points are {points}{hint}")
    parts = force_text.split(",")
    if len(parts) not in (1, 3):
        raise ConfigError(f"--push {text!r}: the force is one magnitude or three components FX,FY,FZ [N], got "
                          f"{len(parts)} numbers")
    values = [_number(v, "the force", text, form) for v in parts]
    force = np.array([0.0, 0.0, -values[0]]) if len(values) == 1 else np.array(values)
    start = _number(start_text, "the start", text, form)
    duration = _number(duration_text, "the duration", text, form)
    magnitude = float(np.linalg.norm(force))
    if start < 0 or duration <= 0:
        raise ConfigError(f"--push {text!r}: need a start >= 0 s and a duration > 0 s")
    if duration < physics_dt:
        raise ConfigError(f"--push {text!r}: {duration:g} s is shorter than one physics step ({physics_dt:g} s)")
    if horizon is not None and start >= horizon:
        raise ConfigError(f"--push {text!r}: it starts at {start:g} s, after the motion ends ({horizon:g} s)")
    if not magnitude >= 1e-6:
        raise ConfigError(f"--push {text!r}: the force is zero")
    if magnitude > 1e4:
        raise ConfigError(f"--push {text!r}: a force of {magnitude:.3g} N is beyond any arm (max 1e4 N)")
    return Push(point, force, start, duration)


@dataclass(frozen=True)
class Execution:
    """One simulated execution.

    Attributes:
        q: simulated joints at the control instants t_k = k dt (N+1, n) [rad, m].
        qdot_command: the commands sent (N, n) [rad/s, m/s].
        torque: the largest |actuator torque| per joint over the motion (n,) [N m, N].
        frames: simulated joints at every physics step, for a video (M, n).
        saturated: fraction of the physics steps in which some actuator was at its torque limit.
    """

    q: Array
    qdot_command: Array
    torque: Array
    frames: Array
    saturated: float = 0.0


def simulate(sm: SimModel, q0: Array, dt: float, n_steps: int, command: Command, push: Push | None = None) -> Execution:
    """Run the physics for ``n_steps`` control periods of ``dt`` [s] from ``q0`` at rest.

    ``command(q_measured, t_k, k)`` gives the joint velocity command of step k, held until the next control instant.
    The physics timestep is the largest divisor of dt not above :data:`PHYSICS_DT`.
    """
    import mujoco

    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(messages.append)  # MuJoCo's warnings: collected (else printed and logged to a file)
    try:
        return _simulate(sm, q0, dt, n_steps, command, push, messages)
    finally:
        mujoco.set_mju_user_warning(previous)


def _simulate(sm: SimModel, q0: Array, dt: float, n_steps: int, command: Command, push: Push | None,
              messages: list[str]) -> Execution:
    import mujoco

    model = sm.model
    substeps = max(1, int(np.ceil(dt / PHYSICS_DT - 1e-9)))
    model.opt.timestep = dt / substeps
    data = mujoco.MjData(model)
    data.qpos[sm.qpos] = q0
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    n = q0.shape[0]
    q_out = np.empty((n_steps + 1, n))
    cmd = np.empty((n_steps, n))
    peak = np.zeros(n)
    frames = np.empty((n_steps * substeps + 1, n))
    frames[0] = data.qpos[sm.qpos]
    zero = np.zeros(3)
    body = sm.bodies[push.point] if push is not None else -1
    site = sm.sites[push.point] if push is not None else -1
    f = 1
    limited = np.isfinite(sm.torque_limits)
    bound = np.where(limited, sm.torque_limits, np.inf) * (1.0 - 1e-9)
    at_limit = 0
    for k in range(n_steps):
        t_k = k * dt
        q = np.array(data.qpos[sm.qpos])
        q_out[k] = q
        u = np.asarray(command(q, t_k, k), dtype=float)
        cmd[k] = u
        data.ctrl[:] = u
        for s in range(substeps):
            data.qfrc_applied[:] = 0.0
            if push is not None and push.active(t_k + s * model.opt.timestep):
                mujoco.mj_applyFT(model, data, push.force, zero, np.array(data.site_xpos[site]), body,
                                  data.qfrc_applied)
            mujoco.mj_step(model, data)
            force = np.abs(data.actuator_force)
            peak = np.maximum(peak, force)
            at_limit += bool(np.any(force >= bound))
            frames[f] = data.qpos[sm.qpos]
            f += 1
    q_out[n_steps] = data.qpos[sm.qpos]
    unstable = int(data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
    if unstable or not np.all(np.isfinite(q_out)):
        cause = f" under the push ({push.describe()})" if push is not None else ""
        said = f" ({messages[0].strip()})" if messages else ""
        raise ConfigError(f"the simulation became unstable{cause}: MuJoCo reset it {unstable} time(s) after "
                          f"non-finite accelerations{said}; its results would be meaningless (a smaller force?)")
    return Execution(q_out, cmd, peak, frames, at_limit / max(1, n_steps * substeps))


def score(problem: Any, q: Array) -> dict[str, Any]:
    """Task errors, A-level constraints and final errors of a joint trajectory (N+1, n), as in result.json:
    ``final_distance`` is the last instant's error [m; rad for an orientation, joint distance for a posture]."""
    plan = problem.plan
    names = problem.task_names
    points, errors, angles = plan.trajectory_errors(q)
    ev = problem.evaluate_outputs(q, points, errors, angles)
    final = errors[-1]
    out: dict[str, Any] = {
        "errors": {n: float(e) for n, e in zip(names, ev.errors, strict=True)},
        "constraints": [{"name": c, "value": float(v), "satisfied": bool(v <= 0.0)}
                        for c, v in zip(problem.constraint_names, ev.g, strict=True)],
        "cost": float(ev.cost),
        "final_distance": {n: float(d) for n, d in zip(names, final, strict=True)},
    }
    if ev.angles is not None:
        out["angle_errors"] = {n: float(a) for n, a, t in zip(names, ev.angles, plan.kinds, strict=True) if t in (1, 2)}
    return out


def closed_loop_command(controller: Any) -> Command:
    """The learned controller's command on the measured joints."""
    out = np.empty(controller.plan.robot.n_joints)

    def command(q: Array, t: float, k: int) -> Array:
        return np.array(controller.step(q, t, out))

    return command


def open_loop_command(qdot: Array) -> Command:
    """The stored joint velocities q̇_k, whatever the joints do."""

    def command(q: Array, t: float, k: int) -> Array:
        return qdot[k]

    return command
