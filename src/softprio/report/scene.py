"""What a learning run's figures show, independent of the plotting library.

The static figures (:mod:`softprio.report.figures`, matplotlib) and the interactive report
(:mod:`softprio.report.html`, plotly) draw the same things in the same colours; this module decides what they are.

Colours follow the thesis (§3.1.2 for the KUKA tracking results, §3.2.2 for the NAO reaching results):

- **blue** — the original trajectory a tracking task should follow (:attr:`Problem.nominal`; absent for a task
  taught without a path of its own);
- **black** — the teaching demonstrations;
- **red** — the new trajectory to be tracked: the GMR reference of the demonstrations for a taught task, the
  minimum-jerk reference for a reaching task;
- **green** — the final trajectory after optimisation;
- **cyan** — feature points and reaching targets (a star) and, where there is a radius, their acceptance or
  tolerance sphere.

A tracking task that was not taught tracks its original (blue) trajectory, so it has no red curve; a reaching
task has no original trajectory besides its minimum-jerk reference, so it has no blue one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from softprio.demos.plotting import DEMO_COLOR, FEATURE_COLOR, REFERENCE_COLOR
from softprio.tasks import ReachingTask

if TYPE_CHECKING:
    from softprio.robots import Robot
    from softprio.scenarios.learn import Baseline, LearnResult
    from softprio.scenarios.problem import Problem

Array = NDArray[np.float64]

__all__ = [
    "BASELINE_COLOR",
    "DEMO_COLOR",
    "FEATURE_COLOR",
    "FINAL_COLOR",
    "LINK_COLOR",
    "NOMINAL_COLOR",
    "REFERENCE_COLOR",
    "Curve",
    "Marker",
    "TaskScene",
    "frame_indices",
    "no_curve_reason",
    "robot_skeleton",
    "task_colors",
    "task_scene",
]

NOMINAL_COLOR = "blue"
FINAL_COLOR = "green"
#: The TTC baseline's trajectory is not part of the thesis's figures; it is drawn grey and dotted where shown.
BASELINE_COLOR = "gray"
#: Robot links in the animation.
LINK_COLOR = "dimgray"

#: Per-task line colours of the time plots (priorities, errors): matplotlib's tab10 cycle.
_TAB10 = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf",
)  # fmt: skip

CurveKind = Literal["nominal", "demo", "reference", "final", "baseline"]
MarkerKind = Literal["feature", "target", "pass_through"]


@dataclass(frozen=True)
class Curve:
    """A 3-D polyline of one task: ``points`` (T, 3) [m] drawn in ``color`` with legend ``label``."""

    kind: CurveKind
    label: str
    color: str
    points: Array


@dataclass(frozen=True)
class Marker:
    """A point (feature point, target, pass-through point) drawn as a star, with a sphere if ``radius`` > 0."""

    kind: MarkerKind
    label: str
    center: Array
    radius: float
    color: str = FEATURE_COLOR


@dataclass(frozen=True)
class TaskScene:
    """Everything drawn in one task's 3-D trajectory figure.

    Attributes:
        task: task name.
        point: the robot point the task moves.
        curves: in drawing order: nominal (blue), demonstrations (black), reference (red), final (green), and the
            TTC baseline (grey) when a baseline was given.
        markers: feature points, targets and pass-through points of this task (cyan).
        taught: whether the task was taught (then ``curves`` holds demonstrations and a GMR reference).
    """

    task: str
    point: str
    curves: list[Curve]
    markers: list[Marker]
    taught: bool

    def curves_of(self, kind: CurveKind) -> list[Curve]:
        """The curves of one kind, in order."""
        return [c for c in self.curves if c.kind == kind]

    def all_points(self) -> Array:
        """Every drawn position (curves, marker centres and sphere extents), shape (M, 3) [m], for axis ranges."""
        parts = [c.points for c in self.curves]
        for m in self.markers:
            parts.append(m.center[None, :] + m.radius * np.vstack([np.eye(3), -np.eye(3)]))
        return np.vstack(parts)


def task_colors(n: int) -> list[str]:
    """``n`` distinct colours for per-task lines in time plots (tab10, cycling)."""
    return [_TAB10[i % len(_TAB10)] for i in range(n)]


def task_scene(problem: Problem, result: LearnResult, i: int, baseline: Baseline | None = None) -> TaskScene:
    """What the 3-D trajectory figure of task ``i`` shows, in the thesis's colours (see the module docstring)."""
    task = problem.tasks[i]
    name = task.name
    curves: list[Curve] = []
    markers: list[Marker] = []
    teaching = problem.teaching.get(name)
    nominal = np.asarray(problem.nominal[name], dtype=float) if name in problem.nominal else None
    if isinstance(task, ReachingTask):
        assert nominal is not None
        curves.append(Curve("reference", "minimum-jerk reference", REFERENCE_COLOR, nominal))
    else:
        if nominal is not None:  # a task taught without a path of its own has none
            curves.append(Curve("nominal", "original trajectory", NOMINAL_COLOR, nominal))
        if teaching is not None:
            for demo in teaching.demos.positions:
                curves.append(Curve("demo", "demonstrations", DEMO_COLOR, np.asarray(demo, dtype=float)))
            curves.append(Curve("reference", "GMR reference", REFERENCE_COLOR, np.asarray(teaching.reference.mean)))
    curves.append(Curve("final", "final trajectory", FINAL_COLOR, np.asarray(result.rollout.points[i], dtype=float)))
    if baseline is not None:
        order = " > ".join(baseline.order)
        curves.append(
            Curve("baseline", f"TTC baseline ({order})", BASELINE_COLOR, np.asarray(baseline.rollout.points[i]))
        )

    # Markers: feature points and pass-through points of this task's constraints, and a reaching task's target
    # with its tolerance sphere (a tolerance constraint's own radius if it sets one).
    tolerance = task.tolerance if isinstance(task, ReachingTask) else 0.0
    for j, spec in enumerate(problem.scenario.constraints):
        if spec.task != name:
            continue
        if spec.type == "feature_point" and j in problem.features:
            fp = problem.features[j]
            r = float(fp.radius)
            markers.append(Marker("feature", f"feature point (r = {r:.3g} m)", np.asarray(fp.center, float), r))
        elif spec.type == "pass_through" and spec.center is not None:
            r = float(spec.radius or 0.0)
            markers.append(Marker("pass_through", f"pass-through point (r = {r:.3g} m)", np.asarray(spec.center), r))
        elif spec.type == "tolerance" and spec.radius is not None:
            tolerance = float(spec.radius)
    if isinstance(task, ReachingTask):
        label = "target" + (f" (tolerance {tolerance:.3g} m)" if tolerance > 0 else "")
        markers.append(Marker("target", label, np.asarray(task.target, dtype=float), float(tolerance)))
    return TaskScene(name, task.point, curves, markers, teaching is not None)


def no_curve_reason(result: LearnResult) -> str:
    """Why a run has no learning curve (empty history): strict hierarchy, infeasible, or nothing recorded."""
    if result.stop.get("strict_hierarchy"):
        return "strict hierarchy: nothing to learn\n(rolled out once)"
    if not result.feasible:
        bad = [c["name"] for c in result.constraints() if not c["satisfied"]]
        return f"no feasible candidate in {result.evaluations} rollouts\nviolated: {', '.join(bad) if bad else 'none'}"
    return f"no feasible cost recorded in {result.evaluations} rollouts"


def frame_indices(n_samples: int, max_frames: int = 60) -> NDArray[np.int64]:
    """At most ``max_frames`` sample indices spread evenly over ``0 … n_samples − 1``, first and last included."""
    if n_samples <= 0:
        return np.zeros(0, dtype=np.int64)
    count = max(1, min(int(max_frames), n_samples))
    return np.unique(np.round(np.linspace(0, n_samples - 1, count)).astype(np.int64))


def robot_skeleton(robot: Robot, q: Array) -> dict[str, Array]:
    """Polyline of every point's chain at configuration ``q``: base origin, joint origins, the point.

    Args:
        robot: the robot.
        q: joint angles, shape (n,) [rad].

    Returns:
        point name → positions, shape (k + 2, 3) [m] for a chain of k joints, in the robot's base frame.
    """
    q = np.asarray(q, dtype=float)
    out: dict[str, Array] = {}
    for name, chain in robot.points.items():
        axes, pose = chain.frames(q[chain.joint_indices])
        out[name] = np.vstack([np.zeros((1, 3)), axes[:, 1, :], pose[None, :3, 3]])
    return out


def point_task_indices(problem: Problem) -> list[int]:
    """Indices of the tasks that move a point (every kind but a posture), the ones with a 3-D trajectory."""
    from softprio.tasks import PostureTask

    return [i for i, t in enumerate(problem.tasks) if not isinstance(t, PostureTask)]


def frame_task_indices(problem: Problem) -> list[int]:
    """Indices of the orientation and pose tasks (a frame whose orientation is a task)."""
    from softprio.tasks import OrientationTask, PoseTask

    return [i for i, t in enumerate(problem.tasks) if isinstance(t, OrientationTask | PoseTask)]


def frame_axes(points: Array, rotations: Array, count: int = 10, length: float | None = None) -> list[Array]:
    """Segments of a point frame's x, y and z axes at ``count`` instants along a motion: three arrays (one per
    axis) of shape (count, 2, 3) [m]. ``length`` defaults to a tenth of the path's extent (at least 2 cm)."""
    idx = frame_indices(points.shape[0], count)
    if length is None:
        extent = float(np.ptp(points, axis=0).max()) if points.shape[0] > 1 else 0.0
        length = max(0.02, 0.1 * extent)
    out = []
    for axis in range(3):
        start = points[idx]
        out.append(np.stack([start, start + length * rotations[idx, :, axis]], axis=1))
    return out

