"""Static figures of a learning run (PNG, matplotlib), in the thesis's colours.

:func:`write_figures` writes, into one directory:

- ``trajectory_<task>.png`` per task — the 3-D paths of the task's point: original (blue), demonstrations
  (black) and GMR reference (red) of a taught task, the minimum-jerk reference (red) of a reaching task, the final
  trajectory (green), feature points and targets (cyan star) with their acceptance or tolerance spheres (cyan
  wireframe); see :mod:`softprio.report.scene`;
- ``priorities.png`` — the priorities α_i(t) of the tasks over time (thesis figures 3.9, 3.15, 3.24, …);
- ``learning_curve.png`` — best feasible cost against rollouts spent (or a note saying why there is none);
- ``errors.png`` — the per-step task errors ‖x_d − x‖ over time, learned (solid) and TTC baseline (dashed).

Each figure also has a builder returning the :class:`matplotlib.figure.Figure` (:func:`trajectory_figure`,
:func:`priorities_figure`, :func:`learning_curve_figure`, :func:`errors_figure`). Figures are built on
``Figure`` directly, never through pyplot, so no window opens, no GUI backend is needed and no global pyplot state
is touched; matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from softprio.demos.plotting import draw_wireframe_sphere
from softprio.report.scene import (
    Marker,
    frame_task_indices,
    no_curve_reason,
    point_task_indices,
    task_colors,
    task_scene,
)
from softprio.tasks import ReachingTask

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from softprio.scenarios.learn import Baseline, LearnResult
    from softprio.scenarios.problem import Problem

__all__ = [
    "errors_figure",
    "figure_filename",
    "learning_curve_figure",
    "priorities_figure",
    "trajectory_figure",
    "write_figures",
]


def figure_filename(kind: str, task: str | None = None) -> str:
    """File name of a figure: ``<kind>.png``, or ``<kind>_<task>.png`` with unsafe characters replaced by ``_``."""
    if task is None:
        return f"{kind}.png"
    return f"{kind}_{re.sub(r'[^A-Za-z0-9_.-]+', '_', task)}.png"


def _new_figure(size: tuple[float, float] = (6.4, 4.2)) -> Figure:
    from matplotlib.figure import Figure  # lazy: keeps `import softprio` light

    return Figure(figsize=size, layout="constrained")


def save_png(fig: Figure, path: Path, dpi: int) -> None:
    """Render ``fig`` at ``dpi`` and write it as a 256-colour palette PNG.

    The figures are line drawings on white with a few dozen distinct colours: the palette keeps them as they look
    at about a fifth of the size of matplotlib's true-colour PNG (no dithering; the palest greys may merge into
    white), and encoding the palette image is faster than encoding the true-colour one.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    rgb = np.asarray(canvas.buffer_rgba())[..., :3]
    image = Image.fromarray(np.ascontiguousarray(rgb)).quantize(256, method=Image.Quantize.FASTOCTREE,
                                                                 dither=Image.Dither.NONE)
    image.save(path, format="PNG", dpi=(dpi, dpi))


def _marker(ax: Any, m: Marker) -> None:
    ax.scatter(*m.center, marker="*", s=160, color=m.color, edgecolors="k", linewidths=0.5, zorder=5, label=m.label)
    if m.radius > 0:
        draw_wireframe_sphere(ax, m.center, m.radius, m.color)


def _equal_axes(ax: Any, points: np.ndarray, floor: float = 0.4) -> None:
    """Equal-ish scaling: one metre is as long on every axis, except that an axis whose data span is below
    ``floor`` × the largest span is widened to it (so a flat path does not squash the box into a sliver)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    span = np.maximum(hi - lo, 1e-3)
    span = np.maximum(span, floor * span.max()) * 1.08
    ax.set_xlim(center[0] - span[0] / 2, center[0] + span[0] / 2)
    ax.set_ylim(center[1] - span[1] / 2, center[1] + span[1] / 2)
    ax.set_zlim(center[2] - span[2] / 2, center[2] + span[2] / 2)
    ax.set_box_aspect(tuple(float(v) for v in span / span.max()), zoom=0.92)
    from matplotlib.ticker import MaxNLocator

    for axis, rel in zip((ax.xaxis, ax.yaxis, ax.zaxis), span / span.max(), strict=True):
        axis.set_major_locator(MaxNLocator(nbins=max(2, round(6 * float(rel)))))
    ax.tick_params(labelsize="small")


def _task_error_text(problem: Problem, result: LearnResult, i: int) -> str:
    from softprio.tasks import OrientationTask, PoseTask, PostureTask

    e = float(result.evaluation.errors[i])
    task = problem.tasks[i]
    if isinstance(task, ReachingTask):
        return f"final distance {e:.4g} m"
    if isinstance(task, OrientationTask):
        return f"Σ angle {e:.4g} rad"
    if isinstance(task, PostureTask):
        return f"Σ joint distance {e:.4g} rad"
    if isinstance(task, PoseTask) and result.evaluation.angles is not None:
        return f"Σ error {e:.4g} m, Σ angle {float(result.evaluation.angles[i]):.4g} rad"
    return f"Σ error {e:.4g} m"


def _draw_frames(ax: Any, result: LearnResult, i: int) -> None:
    """The point frame's axes (x red, y green, z blue) at instants along the motion of an orientation or pose task."""
    from softprio.report.scene import frame_axes

    ro = result.rollout
    if ro.rotations is None:
        return
    for axis, (color, name) in enumerate(zip(("red", "green", "blue"), "xyz", strict=True)):
        segs = frame_axes(np.asarray(ro.points[i]), np.asarray(ro.rotations[i]))[axis]
        for k, seg in enumerate(segs):
            ax.plot(*seg.T, color=color, linewidth=1.2, alpha=0.8, label=f"frame {name} axis" if k == 0 else None)


def trajectory_figure(problem: Problem, result: LearnResult, i: int) -> Figure:
    """The 3-D trajectory figure of task ``i`` in the thesis's colours (see :mod:`softprio.report.scene`)."""
    from softprio.demos.plotting import plot_demonstrations

    scene = task_scene(problem, result, i)
    fig = _new_figure((6.4, 5.6))
    ax: Any = fig.add_subplot(projection="3d")
    for c in scene.curves_of("nominal"):
        ax.plot(*c.points.T, color=c.color, linewidth=1.6, label=c.label)
    markers = list(scene.markers)
    teaching = problem.teaching.get(scene.task)
    if teaching is not None:
        # Demonstrations, GMR reference and the first feature point exactly as the demos' own figure draws them.
        feature = next((m for m in markers if m.kind == "feature"), None)
        fp = None
        if feature is not None:
            markers.remove(feature)
            fp = next(f for j, f in problem.features.items() if problem.scenario.constraints[j].task == scene.task)
        plot_demonstrations(teaching.demos, teaching.reference, fp, ax=ax)
    else:
        for c in scene.curves_of("reference"):
            ax.plot(*c.points.T, color=c.color, linewidth=2.0, label=c.label)
    for c in scene.curves_of("final"):
        ax.plot(*c.points.T, color=c.color, linewidth=1.8, label=c.label)
        ax.scatter(*c.points[0], marker="o", s=18, color=c.color, edgecolors="k", linewidths=0.5, label="start")
    for m in markers:
        _marker(ax, m)
    if i in frame_task_indices(problem):
        _draw_frames(ax, result, i)
    _equal_axes(ax, scene.all_points())
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(
        f"{problem.scenario.name}: task {scene.task!r} ({scene.point})\n{_task_error_text(problem, result, i)}",
        fontsize="medium",
    )
    ax.legend(loc="upper left", fontsize="small")
    return fig


def priorities_figure(problem: Problem, result: LearnResult) -> Figure:
    """The priorities α_i(t) over time, one line per task."""
    ro = result.rollout
    fig = _new_figure()
    ax = fig.add_subplot()
    t = ro.times[: ro.alpha.shape[0]]
    for i, (name, color) in enumerate(zip(ro.task_names, task_colors(len(ro.task_names)), strict=True)):
        ax.plot(t, ro.alpha[:, i], color=color, linewidth=1.8, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("priority α")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlim(float(ro.times[0]), float(ro.times[-1]))
    ax.grid(alpha=0.3)
    ax.set_title(f"{problem.scenario.name}: task priorities", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return fig


def learning_curve_figure(result: LearnResult) -> Figure:
    """Best feasible cost against rollouts spent; a figure saying why, when the history is empty."""
    fig = _new_figure()
    ax = fig.add_subplot()
    ax.set_title(f"{result.scenario}: learning curve", fontsize="medium")
    if not result.history:
        ax.text(0.5, 0.5, no_curve_reason(result), ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    ev = np.array([h[0] for h in result.history], dtype=float)
    cost = np.array([h[1] for h in result.history], dtype=float)
    end = max(float(result.evaluations), float(ev[-1]))
    ax.step(np.append(ev, end), np.append(cost, cost[-1]), where="post", color="black", linewidth=1.5)
    ax.scatter(ev, cost, s=12, color="black", zorder=3, label="improvement")
    if cost.min() > 0 and cost.max() / cost.min() > 20:
        ax.set_yscale("log")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("best feasible cost")
    ax.grid(alpha=0.3)
    state = "feasible" if result.feasible else "infeasible"
    ax.text(
        0.98, 0.95, f"final cost {result.evaluation.cost:.4g} ({state})", ha="right", va="top",
        transform=ax.transAxes, fontsize="small",
    )  # fmt: skip
    return fig


def metre_task_indices(problem: Problem) -> list[int]:
    """Tasks whose per-step error is a distance [m]: tracking, reaching and pose (its position part)."""
    from softprio.tasks import OrientationTask, PostureTask

    return [i for i, t in enumerate(problem.tasks) if not isinstance(t, OrientationTask | PostureTask)]


def orientation_errors_figure(problem: Problem, result: LearnResult, baseline: Baseline | None = None) -> Figure:
    """Angle errors [deg] of the orientation and pose tasks over time (top) and joint distances [rad] of the posture
    tasks (bottom, when there are any): learned (solid) and, if given, the TTC baseline (dashed)."""
    from softprio.tasks import PostureTask

    ro = result.rollout
    frames = frame_task_indices(problem)
    postures = [i for i, t in enumerate(problem.tasks) if isinstance(t, PostureTask)]
    rows = [r for r in (frames, postures) if r]
    fig = _new_figure((6.4, 3.2 * len(rows) + 0.6))
    colors = task_colors(len(ro.task_names))
    for row, idx in enumerate(rows):
        ax = fig.add_subplot(len(rows), 1, row + 1)
        angles = idx is frames
        for i in idx:
            name = ro.task_names[i]
            mine = ro.angle_errors[:, i] if angles and ro.angle_errors is not None else ro.errors[:, i]
            ax.plot(ro.times, np.degrees(mine) if angles else mine, color=colors[i], linewidth=1.8,
                    label=f"{name} learned ({_task_error_text(problem, result, i)})")
            if baseline is not None:
                br = baseline.rollout
                theirs = br.angle_errors[:, i] if angles and br.angle_errors is not None else br.errors[:, i]
                ax.plot(br.times, np.degrees(theirs) if angles else theirs, color=colors[i], linewidth=1.2,
                        linestyle="--", label=f"{name} TTC")
        ax.set_ylabel("angle to the reference [deg]" if angles else "‖q_d − q‖ [rad]")
        ax.set_xlim(float(ro.times[0]), float(ro.times[-1]))
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize="small")
        if row == 0:
            ax.set_title(f"{problem.scenario.name}: orientation and posture errors per step", fontsize="medium")
    fig.axes[-1].set_xlabel("t [s]")
    return fig


def errors_figure(problem: Problem, result: LearnResult, baseline: Baseline | None = None) -> Figure:
    """Per-step position errors ‖x_d − x‖ over time: learned (solid) and, if given, the TTC baseline (dashed).
    Orientation and posture errors are in :func:`orientation_errors_figure`."""
    ro = result.rollout
    fig = _new_figure()
    ax = fig.add_subplot()
    colors = task_colors(len(ro.task_names))
    for i in metre_task_indices(problem):
        name = ro.task_names[i]
        ax.plot(ro.times, ro.errors[:, i], color=colors[i], linewidth=1.8,
                label=f"{name} learned ({_task_error_text(problem, result, i)})")  # fmt: skip
        if baseline is not None:
            e = float(baseline.evaluation.errors[i])
            what = "final" if isinstance(problem.tasks[i], ReachingTask) else "Σ"
            ax.plot(baseline.rollout.times, baseline.rollout.errors[:, i], color=colors[i], linewidth=1.2,
                    linestyle="--", label=f"{name} TTC ({what} {e:.4g} m)")  # fmt: skip
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖x_d − x‖ [m]")
    ax.set_xlim(float(ro.times[0]), float(ro.times[-1]))
    ax.grid(alpha=0.3)
    title = f"{problem.scenario.name}: task errors per step"
    if baseline is not None:
        title += f" (TTC order {' > '.join(baseline.order)})"
    ax.set_title(title, fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return fig


def write_figures(
    out_dir: Path, problem: Problem, result: LearnResult, baseline: Baseline | None = None, *, dpi: int = 120
) -> list[Path]:
    """Write the PNG figures of a learning run into ``out_dir`` (created if missing).

    Args:
        out_dir: output directory.
        problem: the problem that was learned (:func:`~softprio.scenarios.build_problem`).
        result: the learning result (:func:`~softprio.scenarios.learn`).
        baseline: the TTC baseline (:func:`~softprio.scenarios.ttc_baseline`), drawn dashed in ``errors.png``.
        dpi: resolution of the PNGs (written as 256-colour palette images, see :func:`save_png`).

    Returns:
        the written paths: ``trajectory_<task>.png`` per task with a point (orientation and pose tasks draw their
        frame's axes along the motion), then ``priorities.png``, ``learning_curve.png``, ``errors.png`` (position
        errors) and, with orientation, pose or posture tasks, ``orientation_errors.png``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures: list[tuple[str, Figure]] = [
        (figure_filename("trajectory", problem.task_names[i]), trajectory_figure(problem, result, i))
        for i in point_task_indices(problem)
    ]
    figures += [
        (figure_filename("priorities"), priorities_figure(problem, result)),
        (figure_filename("learning_curve"), learning_curve_figure(result)),
        (figure_filename("errors"), errors_figure(problem, result, baseline)),
    ]
    if problem.plan.general:
        figures.append((figure_filename("orientation_errors"), orientation_errors_figure(problem, result, baseline)))
    paths: list[Path] = []
    for fname, fig in figures:
        path = out / fname
        save_png(fig, path, dpi)
        paths.append(path)
    return paths
