"""Rollout speed benchmark: the compiled kernel against the numpy reference and Python loops over peer libraries.

Scenario (:func:`benchmark_plan`): the KUKA LWR IV+, OTC with two :class:`~softprio.tasks.TrackingTask` s — the
end effector ``"ee"`` and the ``"elbow"`` — over N = 200 steps of dt = 0.01 s from
q0 = deg2rad([0, 30, 0, -60, 0, 45, 0]). Both references start at the points' start positions and are smooth
(minimum-jerk displacements plus a sine); they conflict: the elbow is sent away from the end effector and off the
sphere it can reach around the shoulder, so neither task is met exactly and the priorities matter. The fixed
priority parameters blend smoothly from the elbow on top to the end effector on top, so both hierarchies are
computed at every step. The trajectory stays inside the joint limits (no clamping happens; the limit check still
runs in every implementation).

Implementations (all run the same controller — see :mod:`softprio.bench.peers`):

- ``"compiled"``: :meth:`RolloutPlan.run` with ``implementation="compiled"`` (the numba kernel);
- ``"numpy"``: :meth:`RolloutPlan.run` with ``implementation="numpy"`` (the reference);
- ``"pinocchio"``, ``"rtb"``: :func:`softprio.bench.peers.peer_rollout` (Python loop, peer kinematics, numpy
  controller), only when the peer library is importable.

Each call starts from the priority parameters, so every implementation pays the same conversion to hierarchy
weights. Timing: after one warm-up call (which triggers numba compilation or loads its on-disk cache, and builds
the peer models), each implementation is timed ``repeats`` times with :func:`time.perf_counter`; one repeat runs
the rollout ``inner`` times in a row (``inner`` chosen so a repeat lasts about :data:`MIN_REPEAT_SECONDS`) and
takes the mean; the reported time is the **best (minimum) repeat**. ``us_per_rollout`` is that time in µs for one
200-step rollout; ``us_per_step`` is it divided by the number of control steps N (the N + 1-th kinematics
evaluation for the final errors is included in the rollout time).

The ``"online"`` row times :meth:`softprio.deploy.LearnedController.step`, the online controller, called once per
control step on the compiled rollout's joint states (a Python loop, as in a user's control loop): ``us_per_step`` is
the time of one call, the figure to compare with a control period.

A ``"pose+posture"`` row (field ``stack``; the others are ``"ee+elbow"``) times the general kernel
(:mod:`softprio.rollout.general`) on the KUKA with a 6-row pose task over a 7-row posture
(:func:`pose_posture_plan`), checked against the numpy reference first.

A further robot row times the compiled kernel on the Franka Emika Panda loaded from its URDF
(:func:`panda_benchmark_plan`: the same controller, tasks ``"ee"`` and ``"elbow"``, references of the same kind
from the Panda's ready pose), so a URDF arm's speed can be read beside the DH KUKA's from the same run. Every row
carries a ``robot`` field.

Before timing, every peer's joint trajectory is checked against the compiled kernel's: the largest absolute
difference must be at most :data:`AGREEMENT_TOL` rad, otherwise :class:`BenchmarkMismatchError` is raised, so a
row in the table is always a like-for-like comparison.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.bench.peers import PEER_MODULES, peer_rollout, peer_unavailable_reason
from softprio.bench.table import aligned
from softprio.control import OTC
from softprio.control.controllers import FORMS, Form
from softprio.errors import InputError, SoftprioError
from softprio.priorities import PriorityProfile
from softprio.robots import kuka_lwr4, panda
from softprio.robots.builtin import PANDA_READY
from softprio.rollout import RolloutPlan
from softprio.tasks import TrackingTask, min_jerk

Array = NDArray[np.float64]

#: Benchmark scenario constants.
N_STEPS = 200
DT = 0.01  # [s]
Q0_DEG = (0.0, 30.0, 0.0, -60.0, 0.0, 45.0, 0.0)  # [deg]
#: Net displacement of each reference over the horizon [m], and the amplitude of its added sine [m].
EE_DISPLACEMENT = (0.15, 0.20, -0.15)
ELBOW_DISPLACEMENT = (-0.10, -0.15, 0.10)
#: The Panda rows' displacements [m] (its elbow keeps a fixed distance from the shoulder, like the KUKA's).
PANDA_EE_DISPLACEMENT = (0.10, 0.15, -0.10)
PANDA_ELBOW_DISPLACEMENT = (-0.05, -0.10, 0.05)
SINE_AMPLITUDE = 0.03

#: Implementations in table order; the first is the baseline of the ratio column.
IMPLEMENTATIONS: tuple[str, ...] = ("compiled", "numpy", "pinocchio", "rtb")

#: Largest accepted |q_peer − q_compiled| over the whole trajectory [rad].
AGREEMENT_TOL = 1e-8

#: Target duration of one timing repeat [s]; fast implementations loop the rollout to reach it.
MIN_REPEAT_SECONDS = 0.05

#: Default number of timing repeats (best of).
DEFAULT_REPEATS = 7

Progress = Callable[[str], None]


class BenchmarkMismatchError(SoftprioError):
    """A peer implementation did not reproduce the compiled kernel's trajectory within :data:`AGREEMENT_TOL`."""


def _reference(start: Array, displacement: tuple[float, ...], sine_axis: int, n_steps: int) -> Array:
    """Minimum-jerk displacement from ``start`` plus a full sine period on one axis, shape (n_steps + 1, 3) [m]."""
    ref = min_jerk(start, start + np.asarray(displacement), n_steps)
    tau = np.linspace(0.0, 1.0, n_steps + 1)
    ref[:, sine_axis] += SINE_AMPLITUDE * np.sin(2.0 * np.pi * tau)
    return ref


def benchmark_plan(form: Form = "exact", n_steps: int = N_STEPS) -> tuple[RolloutPlan, Array]:
    """The benchmark rollout: KUKA, OTC(form) over the tasks ``"ee"`` and ``"elbow"``; returns ``(plan, params)``.

    Args:
        form: the OTC form, ``"exact"`` or ``"thesis"``.
        n_steps: number of control steps, 1 … 200 (200 for the benchmark; fewer for quick tests). A shorter plan
            follows the first ``n_steps`` steps of the 200-step references, so its speeds are the same (compressing
            the motion instead would push joints against the controller's joint speed bound).

    Returns:
        the :class:`RolloutPlan` and its fixed priority parameters, shape (2 × 5,): task ``"ee"`` rises from
        −2 to 2 across its RBFs and ``"elbow"`` falls from 2 to −2, so the priorities blend smoothly.
    """
    if form not in FORMS:
        raise InputError(f"unknown controller form {form!r}; expected one of {list(FORMS)}")
    if int(n_steps) != n_steps or not 1 <= n_steps <= N_STEPS:
        raise InputError(f"n_steps must be an integer in [1, {N_STEPS}], got {n_steps}")
    n_steps = int(n_steps)
    robot = kuka_lwr4()
    q0 = np.deg2rad(np.asarray(Q0_DEG))
    ee0, elbow0 = robot.position("ee", q0), robot.position("elbow", q0)
    tasks = [
        TrackingTask("ee", _reference(ee0, EE_DISPLACEMENT, 2, N_STEPS)[: n_steps + 1]),
        TrackingTask("elbow", _reference(elbow0, ELBOW_DISPLACEMENT, 1, N_STEPS)[: n_steps + 1]),
    ]
    profile = PriorityProfile(len(tasks))
    plan = RolloutPlan(robot, tasks, OTC(form=form), q0, DT, n_steps, profile)
    params = np.concatenate([np.linspace(-2.0, 2.0, profile.n_rbf), np.linspace(2.0, -2.0, profile.n_rbf)])
    return plan, params


def panda_benchmark_plan(form: Form = "exact", n_steps: int = N_STEPS) -> tuple[RolloutPlan, Array]:
    """The URDF row's rollout: the Panda from its URDF, OTC(form) over ``"ee"`` and ``"elbow"`` from the ready pose,
    references and priority parameters built as in :func:`benchmark_plan`; returns ``(plan, params)``."""
    if form not in FORMS:
        raise InputError(f"unknown controller form {form!r}; expected one of {list(FORMS)}")
    if int(n_steps) != n_steps or not 1 <= n_steps <= N_STEPS:
        raise InputError(f"n_steps must be an integer in [1, {N_STEPS}], got {n_steps}")
    robot = panda()
    q0 = np.asarray(PANDA_READY)
    ee0, elbow0 = robot.position("ee", q0), robot.position("elbow", q0)
    tasks = [
        TrackingTask("ee", _reference(ee0, PANDA_EE_DISPLACEMENT, 2, N_STEPS)[: int(n_steps) + 1]),
        TrackingTask("elbow", _reference(elbow0, PANDA_ELBOW_DISPLACEMENT, 1, N_STEPS)[: int(n_steps) + 1]),
    ]
    profile = PriorityProfile(len(tasks))
    plan = RolloutPlan(robot, tasks, OTC(form=form), q0, DT, int(n_steps), profile)
    params = np.concatenate([np.linspace(-2.0, 2.0, profile.n_rbf), np.linspace(2.0, -2.0, profile.n_rbf)])
    return plan, params


def pose_posture_plan(form: Form = "exact", n_steps: int = N_STEPS) -> tuple[RolloutPlan, Array]:
    """The pose + posture row's rollout: the KUKA, OTC(form) over a 6-row pose task on ``"ee"`` (the benchmark's
    end-effector reference, holding the start orientation) and a 7-row posture task holding the start posture (a
    null-space primitive), priorities blended as in :func:`benchmark_plan`; returns ``(plan, params)``."""
    from softprio.tasks import PoseTask, PostureTask, Task

    if form not in FORMS:
        raise InputError(f"unknown controller form {form!r}; expected one of {list(FORMS)}")
    if int(n_steps) != n_steps or not 1 <= n_steps <= N_STEPS:
        raise InputError(f"n_steps must be an integer in [1, {N_STEPS}], got {n_steps}")
    robot = kuka_lwr4()
    q0 = np.deg2rad(np.asarray(Q0_DEG))
    ee = _reference(robot.position("ee", q0), EE_DISPLACEMENT, 2, N_STEPS)[: int(n_steps) + 1]
    tasks: list[Task] = [PoseTask("ee", ee, name="pose"), PostureTask(name="posture")]
    profile = PriorityProfile(len(tasks))
    plan = RolloutPlan(robot, tasks, OTC(form=form), q0, DT, int(n_steps), profile)
    params = np.concatenate([np.linspace(-2.0, 2.0, profile.n_rbf), np.linspace(2.0, -2.0, profile.n_rbf)])
    return plan, params


def _runner(implementation: str, plan: RolloutPlan, params: Array) -> Callable[[], Array]:
    """A no-argument call of one rollout returning its joint trajectory q (N+1, n) [rad]."""
    if implementation in ("compiled", "numpy"):
        impl: Any = implementation
        return lambda: plan.run(params, implementation=impl).q
    return lambda: peer_rollout(plan, implementation, params)[0]


def _best_time(call: Callable[[], Any], repeats: int) -> float:
    """Best-of-``repeats`` mean duration of one ``call()`` [s], looping fast calls to ~MIN_REPEAT_SECONDS."""
    t0 = time.perf_counter()
    call()
    once = time.perf_counter() - t0
    inner = max(1, int(MIN_REPEAT_SECONDS / max(once, 1e-9))) if repeats > 1 else 1
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            call()
        best = min(best, (time.perf_counter() - t0) / inner)
    return float(best)


def peer_agreement(form: Form = "exact", n_steps: int = N_STEPS) -> dict[str, float]:
    """Largest |q_impl − q_compiled| over the benchmark trajectory [rad] for ``numpy`` and each importable peer."""
    plan, params = benchmark_plan(form, n_steps)
    q_ref = plan.run(params, implementation="compiled").q
    out: dict[str, float] = {}
    for impl in IMPLEMENTATIONS[1:]:
        if impl in PEER_MODULES and peer_unavailable_reason(impl) is not None:
            continue
        out[impl] = float(np.max(np.abs(_runner(impl, plan, params)() - q_ref)))
    return out


def missing_implementations() -> dict[str, str]:
    """Peer implementations that cannot run here, with the reason (empty when all are available)."""
    reasons = {peer: peer_unavailable_reason(peer) for peer in PEER_MODULES}
    return {peer: r for peer, r in reasons.items() if r is not None}


def run_rollout_benchmark(
    repeats: int = DEFAULT_REPEATS,
    progress: Progress | None = None,
    forms: tuple[str, ...] = ("thesis", "exact"),
    n_steps: int = N_STEPS,
) -> list[dict[str, Any]]:
    """Time the benchmark rollout for every available implementation and OTC form, all in this one call.

    Args:
        repeats: timing repeats per implementation and form; the best (minimum) is reported. ``repeats=1`` runs a
            single timed rollout after the warm-up (a quick smoke run; its timings are not meaningful).
        progress: called with one human-readable line per finished measurement, agreement check or skipped peer.
        forms: the OTC forms to benchmark.
        n_steps: control steps per rollout (default the benchmark's 200).

    Returns:
        rows ``{"robot": "kuka_lwr4" | "panda", "implementation": "compiled" | "numpy" | "pinocchio" | "rtb" |
        "online", "form": "thesis" | "exact", "stack": "ee+elbow" | "pose+posture", "us_per_step": float [µs],
        "us_per_rollout": float [µs]}``, grouped by form: the KUKA in :data:`IMPLEMENTATIONS` order, the KUKA's
        online controller, the Panda's compiled row, then the KUKA's pose + posture row; peers that are not
        importable have no rows (``progress`` is told why).

    Raises:
        BenchmarkMismatchError: a peer's joint trajectory differs from the compiled kernel's by more than
            :data:`AGREEMENT_TOL` rad.
    """
    if int(repeats) != repeats or repeats < 1:
        raise InputError(f"repeats must be an integer >= 1, got {repeats}")
    say: Progress = progress if progress is not None else (lambda _msg: None)
    missing = missing_implementations()
    for peer, reason in missing.items():
        say(f"skipping {peer}: {reason}")
    rows: list[dict[str, Any]] = []
    for form in forms:
        plan, params = benchmark_plan(form, n_steps)  # type: ignore[arg-type]
        q_compiled = _runner("compiled", plan, params)()  # warm-up: compiles the kernel or loads its cache
        for impl in IMPLEMENTATIONS:
            if impl in missing:
                continue
            call = _runner(impl, plan, params)
            if impl != "compiled":
                dq = float(np.max(np.abs(call() - q_compiled)))  # doubles as this implementation's warm-up
                if dq > AGREEMENT_TOL:
                    raise BenchmarkMismatchError(
                        f"{impl} ({form}) disagrees with the compiled kernel: max |dq| = {dq:.3e} rad > "
                        f"{AGREEMENT_TOL:.0e} rad"
                    )
                say(f"{impl} ({form}): trajectory agrees with compiled, max |dq| = {dq:.2e} rad")
            seconds = _best_time(call, int(repeats))
            row = {
                "robot": "kuka_lwr4",
                "implementation": impl,
                "form": form,
                "stack": "ee+elbow",
                "us_per_step": seconds * 1e6 / plan.n_steps,
                "us_per_rollout": seconds * 1e6,
            }
            rows.append(row)
            say(f"{impl} ({form}): {row['us_per_step']:.3f} us/step, {row['us_per_rollout']:.1f} us/rollout")
        rows.append(_online_row(form, plan, params, int(repeats), say))
        rows.append(_panda_row(form, n_steps, int(repeats), say))
        rows.append(_pose_posture_row(form, n_steps, int(repeats), say))
        pose_plan, pose_params = pose_posture_plan(form, n_steps)  # type: ignore[arg-type]
        rows.append(_online_row(form, pose_plan, pose_params, int(repeats), say, "pose+posture"))
    return rows


def _online_row(form: str, plan: RolloutPlan, params: Array, repeats: int, say: Progress,
                stack: str = "ee+elbow") -> dict[str, Any]:
    """The online controller (:class:`~softprio.deploy.LearnedController`) stepped on the compiled rollout's own
    joint states, one call per control step; checked against the rollout's joint velocities before timing."""
    from softprio.deploy import LearnedController

    result = plan.run(params)
    ctrl = LearnedController(plan, params)
    out = np.empty(plan.robot.n_joints)
    states = [np.ascontiguousarray(q) for q in result.q[:-1]]
    times = [float(t) for t in result.times[:-1]]
    dq = max(float(np.max(np.abs(ctrl.step(q, t) - result.qdot[k])))
             for k, (q, t) in enumerate(zip(states, times, strict=True)))
    if dq > AGREEMENT_TOL:
        raise BenchmarkMismatchError(f"online step ({form}) disagrees with the rollout: max |dqdot| = {dq:.3e} rad/s")
    step = ctrl.step

    def call() -> None:
        for q, t in zip(states, times, strict=True):
            step(q, t, out)

    seconds = _best_time(call, repeats)
    row = {"robot": "kuka_lwr4", "implementation": "online", "form": form, "stack": stack,
           "us_per_step": seconds * 1e6 / plan.n_steps, "us_per_rollout": seconds * 1e6}
    say(f"online LearnedController.step ({form}, {stack}): {row['us_per_step']:.3f} us/call, "
        f"q̇ agrees with the rollout to {dq:.1e} rad/s")
    return row


def _checked_compiled_row(plan: RolloutPlan, params: Array, robot: str, form: str, stack: str, label: str,
                          repeats: int, say: Progress) -> dict[str, Any]:
    """A compiled row (the Panda URDF, the pose + posture stack), checked against the numpy reference first."""
    call = _runner("compiled", plan, params)
    dq = float(np.max(np.abs(call() - _runner("numpy", plan, params)())))
    if dq > AGREEMENT_TOL:
        raise BenchmarkMismatchError(f"{label} ({form}): compiled and numpy disagree, max |dq| = {dq:.3e} rad")
    seconds = _best_time(call, repeats)
    row = {"robot": robot, "implementation": "compiled", "form": form, "stack": stack,
           "us_per_step": seconds * 1e6 / plan.n_steps, "us_per_rollout": seconds * 1e6}
    say(f"compiled ({form}, {label}): {row['us_per_step']:.3f} us/step, {row['us_per_rollout']:.1f} us/rollout")
    return row


def _panda_row(form: str, n_steps: int, repeats: int, say: Progress) -> dict[str, Any]:
    """The compiled kernel on the Panda URDF."""
    plan, params = panda_benchmark_plan(form, n_steps)  # type: ignore[arg-type]
    return _checked_compiled_row(plan, params, "panda", form, "ee+elbow", "panda URDF", repeats, say)


def _pose_posture_row(form: str, n_steps: int, repeats: int, say: Progress) -> dict[str, Any]:
    """The general kernel on the KUKA's pose + posture stack."""
    plan, params = pose_posture_plan(form, n_steps)  # type: ignore[arg-type]
    return _checked_compiled_row(plan, params, "kuka_lwr4", form, "pose+posture", "pose + posture", repeats, say)


def format_rollout_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of :func:`run_rollout_benchmark` rows with the ratio to the compiled kernel.

    ``x compiled`` is the row's time per step divided by the compiled kernel's on the KUKA for the same form (so
    the KUKA's compiled row reads 1.0, larger is slower, and the Panda URDF row reads its ratio to the DH KUKA);
    ``x its compiled``, for the online rows, the online step's time over the compiled rollout's per-step time of
    the same robot, tasks and form (the online call's overhead).
    Peers missing from ``rows`` because their library is not importable are listed below the table with the reason.
    """
    base = {r["form"]: r["us_per_step"] for r in rows
            if r["implementation"] == "compiled" and r.get("robot", "kuka_lwr4") == "kuka_lwr4"
            and r.get("stack", "ee+elbow") == "ee+elbow"}
    same = {(r.get("robot", "kuka_lwr4"), r.get("stack", "ee+elbow"), r["form"]): r["us_per_step"] for r in rows
            if r["implementation"] == "compiled"}
    header = ("robot", "tasks", "implementation", "form", "us/step", "us/rollout", "x compiled", "x its compiled")
    lines = [header]
    for r in rows:
        ref = base.get(r["form"])
        digits = 2 if r.get("robot") == "panda" or r.get("stack", "ee+elbow") != "ee+elbow" else 1
        ratio = f"{r['us_per_step'] / ref:.{digits}f}" if ref else "-"
        own = same.get((r.get("robot", "kuka_lwr4"), r.get("stack", "ee+elbow"), r["form"]))
        own_ratio = f"{r['us_per_step'] / own:.2f}" if own and r["implementation"] == "online" else "-"
        lines.append((r.get("robot", "kuka_lwr4"), r.get("stack", "ee+elbow"), r["implementation"], r["form"],
                      f"{r['us_per_step']:.3f}", f"{r['us_per_rollout']:.1f}", ratio, own_ratio))
    out = aligned(lines, left=4)
    present = {r["implementation"] for r in rows}
    for peer, reason in missing_implementations().items():
        if peer not in present:
            out.append(f"note: {peer} skipped: {reason}")
    if present & set(PEER_MODULES):
        out.append(f"peer trajectories checked against the compiled kernel: max |dq| <= {AGREEMENT_TOL:.0e} rad")
    out.append("times: best of the timing repeats (mean over an inner loop), after a warm-up; 1 us = 1e-6 s")
    return "\n".join(out)
