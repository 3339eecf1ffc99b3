"""A simulated kinesthetic teaching session: the thesis's own setting (§2.1.1), recorded as joint states.

The robot runs the TTC stack with the end effector on top, tracking its nominal paths. A simulated person pushes
one point with a force profile f(t) = f_max · b(t) (b the raised-cosine bump of :func:`~softprio.demos.push_bump`);
while |f| exceeds the threshold f_s the stack switches so that the pushed point is on top (as TTC switches on the
measured interaction force), and the pushed point follows the person: its reference is the nominal path moved by
``push`` · b(t) (a compliant person: displacement proportional to force). The robot's joint states are what is
recorded, so every point's demonstration follows by forward kinematics.

Each demonstration varies as a person's would (all seeded): its speed (the whole motion time-stretched by a factor
from ``speed_range``), the timing of the push (``timing_jitter``, in phase), its size and direction
(``push_jitter``, relative), and encoder noise on the recorded joints (``noise`` [rad]).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.control import StrictHierarchy
from softprio.control.controllers import Form
from softprio.demos.recordings import JointRecordings
from softprio.demos.teacher import push_bump
from softprio.errors import InputError
from softprio.robots.robot import Robot
from softprio.rollout import RolloutPlan
from softprio.seeding import make_rng
from softprio.tasks import TrackingTask

FloatArray = NDArray[np.float64]


def _stretch(path: FloatArray, n_steps: int) -> FloatArray:
    """A path sampled on n + 1 equally spaced phases, resampled onto ``n_steps`` + 1."""
    s_old = np.linspace(0.0, 1.0, path.shape[0])
    s_new = np.linspace(0.0, 1.0, n_steps + 1)
    return np.stack([np.interp(s_new, s_old, path[:, c]) for c in range(path.shape[1])], axis=1)


def _switch_times(force: FloatArray, times: FloatArray, threshold: float) -> tuple[float, float] | None:
    """First and last instant at which |f| exceeds the threshold, or None."""
    above = np.flatnonzero(np.abs(force) > threshold)
    if above.size == 0:
        return None
    return float(times[above[0]]), float(times[above[-1]] + (times[1] - times[0]))


def simulate_teaching(
    robot: Robot,
    tasks: Sequence[TrackingTask],
    pushed_point: str,
    q0: ArrayLike,
    *,
    dt: float = 0.01,
    n_demos: int = 3,
    seed: int = 0,
    push: ArrayLike = (0.0, 0.0, 0.05),
    push_phase: float = 0.5,
    push_width: float = 0.25,
    peak_force: float = 20.0,
    threshold: float = 5.0,
    speed_range: tuple[float, float] = (0.8, 1.25),
    timing_jitter: float = 0.04,
    push_jitter: float = 0.2,
    noise: float = 1e-4,
    top_point: str = "ee",
    form: Form = "exact",
) -> JointRecordings:
    """Record ``n_demos`` simulated kinesthetic demonstrations (see the module docstring).

    Args:
        robot: the robot taught.
        tasks: the tracking tasks the robot runs, with their nominal references on N + 1 steps of ``dt``.
        pushed_point: the point the person pushes (one of the tasks' points).
        q0: start configuration (n,) [rad, m].
        dt: control and recording period [s].
        n_demos: number of demonstrations (>= 1).
        seed: seed of every random variation.
        push: displacement of the pushed point at the peak of the push [m], shape (3,).
        push_phase, push_width: centre and half-width of the push, in phase.
        peak_force: f_max [N]; threshold: f_s [N], 0 < f_s < f_max.
        speed_range: (slowest, fastest) duration factor of a demonstration.
        timing_jitter: standard deviation of the push's centre [phase].
        push_jitter: relative standard deviation of the push's size, and of its direction (per axis).
        noise: standard deviation of the encoder noise on recorded joints [rad, m].
        top_point: the point on top of the TTC stack before the push (the end effector).
        form: the hierarchy form, ``"exact"`` or ``"thesis"``.

    Returns:
        :class:`JointRecordings` with one recording per demonstration, sources ``"simulated:<i>"``.
    """
    tasks = list(tasks)
    points = [t.point for t in tasks]
    for name, what in ((pushed_point, "pushed_point"), (top_point, "top_point")):
        if name not in points:
            raise InputError(f"{what} {name!r} is not one of the tasks' points {points}")
    if int(n_demos) != n_demos or n_demos < 1:
        raise InputError(f"n_demos must be an integer >= 1, got {n_demos}")
    if not 0 < threshold < peak_force:
        raise InputError(f"need 0 < threshold < peak_force [N], got threshold={threshold}, peak_force={peak_force}")
    lo_speed, hi_speed = speed_range
    if not 0 < lo_speed <= hi_speed:
        raise InputError(f"speed_range must be (slowest, fastest) with 0 < slowest <= fastest, got {speed_range}")
    push_vec = np.asarray(push, dtype=float)
    if push_vec.shape != (3,) or not np.all(np.isfinite(push_vec)):
        raise InputError(f"push must be a finite vector of shape (3,) [m], got {push_vec.tolist()}")
    refs = [np.asarray(t.reference, dtype=float) for t in tasks]
    n_nominal = refs[0].shape[0] - 1
    if any(r.shape[0] != n_nominal + 1 for r in refs):
        raise InputError("all tasks' references need the same number of samples")
    i_pushed, i_top = points.index(pushed_point), points.index(top_point)
    base = (i_top, *[i for i in range(len(tasks)) if i != i_top])
    switched = (i_pushed, *[i for i in range(len(tasks)) if i != i_pushed])

    rng = make_rng(seed)
    times_out: list[FloatArray] = []
    q_out: list[FloatArray] = []
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    for _ in range(int(n_demos)):
        factor = float(rng.uniform(lo_speed, hi_speed))
        n_steps = max(2, round(n_nominal * factor))
        centre = float(push_phase + timing_jitter * rng.standard_normal())
        size = max(0.0, 1.0 + push_jitter * float(rng.standard_normal()))
        direction = push_vec + push_jitter * np.linalg.norm(push_vec) * rng.standard_normal(3)
        direction *= np.linalg.norm(push_vec) / max(float(np.linalg.norm(direction)), 1e-300)
        phase = np.linspace(0.0, 1.0, n_steps + 1)
        bump = push_bump(phase, centre, push_width)
        force = peak_force * size * bump
        times = dt * np.arange(n_steps + 1, dtype=float)
        demo_tasks = []
        for i, (task, ref) in enumerate(zip(tasks, refs, strict=True)):
            path = _stretch(ref, n_steps)
            if i == i_pushed:
                path = path + (size * bump)[:, None] * direction
            demo_tasks.append(TrackingTask(task.point, path, task.gain, task.name))
        window = _switch_times(force, times, threshold)
        switches = () if window is None or switched == base else ((window[0], switched), (window[1], base))
        controller = StrictHierarchy(order=base, switches=switches, form=form)
        run = RolloutPlan(robot, demo_tasks, controller, q0, dt, n_steps).run()
        q = np.clip(run.q + noise * rng.standard_normal(run.q.shape), lo, hi)
        times_out.append(times)
        q_out.append(q)
    return JointRecordings(robot=robot, times=tuple(times_out), q=tuple(q_out),
                           sources=tuple(f"simulated:{i}" for i in range(int(n_demos))))
