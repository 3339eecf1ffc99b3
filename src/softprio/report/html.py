"""The interactive HTML report of a learning run (plotly), one self-contained file that opens offline.

:func:`write_html_report` writes one HTML page with plotly.js embedded once (inline, no network access needed):

- a **result table**: per-task errors (learned, TTC baseline, thesis where the scenario records them), cost,
  feasibility, A-level constraints with their values, rollouts spent, wall time, and any ``summary`` extras;
- the **motion**: an animation of the robot's links over the rollout — for every point of the robot a polyline
  through the base origin, the chain's joint origins and the point, at ≤ 60 instants — over the trajectories of
  all tasks in the thesis's colours, with play/pause buttons and a time slider;
- one **3-D trajectory figure per task** (same colours as the PNGs: blue original, black demonstrations, red
  GMR or minimum-jerk reference, green final, cyan feature points and targets with translucent spheres; the TTC
  baseline, grey dotted, is hidden until clicked in the legend);
- the **priorities** α_i(t), the **per-step errors** (TTC baseline dashed) and the **learning curve**.

plotly's 3-D scatter has no star marker; feature points and targets are cyan diamonds. Arrays are stored as
float32 (sub-micrometre resolution), which keeps the data a small part of the file next to plotly.js (~4.8 MB).
"""

from __future__ import annotations

import datetime as _dt
import html
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from softprio.report.figures import metre_task_indices
from softprio.report.scene import (
    FINAL_COLOR,
    LINK_COLOR,
    TaskScene,
    frame_axes,
    frame_indices,
    frame_task_indices,
    no_curve_reason,
    point_task_indices,
    robot_skeleton,
    task_colors,
    task_scene,
)
from softprio.tasks import ReachingTask

if TYPE_CHECKING:
    from softprio.scenarios.learn import Baseline, LearnResult
    from softprio.scenarios.problem import Problem

__all__ = [
    "errors_plot",
    "learning_curve_plot",
    "motion_plot",
    "priorities_plot",
    "report_figures",
    "trajectory_plot",
    "write_html_report",
]

#: Most animation frames of the motion figure.
MAX_FRAMES = 60
_TEMPLATE = "plotly_white"
_WIDTH = {"nominal": 4, "demo": 2, "reference": 5, "final": 5, "baseline": 3}


def _f32(a: Any) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


def _scene_traces(scene: TaskScene, prefix: str = "") -> list[Any]:
    """plotly traces of one task's curves and markers (legend entries grouped per kind)."""
    import plotly.graph_objects as go

    traces: list[Any] = []
    seen: set[str] = set()
    for c in scene.curves:
        group = f"{prefix}{c.label}"
        first = group not in seen
        seen.add(group)
        traces.append(
            go.Scatter3d(
                x=_f32(c.points[:, 0]), y=_f32(c.points[:, 1]), z=_f32(c.points[:, 2]), mode="lines",
                line={"color": c.color, "width": _WIDTH[c.kind], **({"dash": "dot"} if c.kind == "baseline" else {})},
                name=group, legendgroup=group, showlegend=first, hoverinfo="name",
                visible="legendonly" if c.kind == "baseline" else True,
            )
        )  # fmt: skip
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    for m in scene.markers:
        group = f"{prefix}{m.label}"
        traces.append(
            go.Scatter3d(
                x=[float(m.center[0])], y=[float(m.center[1])], z=[float(m.center[2])], mode="markers",
                marker={"symbol": "diamond", "size": 7, "color": m.color, "line": {"color": "black", "width": 1}},
                name=group, legendgroup=group,
            )
        )  # fmt: skip
        if m.radius > 0:
            r = m.radius
            traces.append(
                go.Surface(
                    x=_f32(m.center[0] + r * np.cos(u) * np.sin(v)), y=_f32(m.center[1] + r * np.sin(u) * np.sin(v)),
                    z=_f32(m.center[2] + r * np.cos(v)), colorscale=[[0.0, m.color], [1.0, m.color]],
                    showscale=False, opacity=0.3, name=group, legendgroup=group, showlegend=False, hoverinfo="skip",
                )
            )  # fmt: skip
    return traces


def _scene_layout(points: np.ndarray, pad: float = 0.05) -> dict[str, Any]:
    """A 3-D scene with equal scaling on the axes and fixed ranges covering ``points`` (M, 3)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-3)
    lo, hi = lo - pad * span.max(), hi + pad * span.max()
    span = hi - lo
    ratio = span / span.max()
    axes = {
        f"{a}axis": {"range": [float(lo[k]), float(hi[k])], "title": {"text": f"{a} [m]"}, "autorange": False}
        for k, a in enumerate("xyz")
    }
    return {
        **axes,
        "aspectmode": "manual",
        "aspectratio": {"x": float(ratio[0]), "y": float(ratio[1]), "z": float(ratio[2])},
        "uirevision": "keep",
    }


def trajectory_plot(problem: Problem, result: LearnResult, i: int, baseline: Baseline | None = None) -> Any:
    """The interactive 3-D trajectory figure of task ``i`` (a plotly ``Figure``)."""
    import plotly.graph_objects as go

    scene = task_scene(problem, result, i, baseline)
    fig = go.Figure(_scene_traces(scene))
    ro = result.rollout
    if i in frame_task_indices(problem) and ro.rotations is not None:
        for axis, (color, name) in enumerate(zip(("red", "green", "blue"), "xyz", strict=True)):
            segs = frame_axes(np.asarray(ro.points[i]), np.asarray(ro.rotations[i]))[axis]
            xyz = np.concatenate([np.vstack([seg, np.full((1, 3), np.nan)]) for seg in segs])
            fig.add_trace(go.Scatter3d(x=_f32(xyz[:, 0]), y=_f32(xyz[:, 1]), z=_f32(xyz[:, 2]), mode="lines",
                                       name=f"frame {name} axis", line={"color": color, "width": 4}))
    fig.update_layout(
        template=_TEMPLATE, title={"text": f"task {scene.task!r} ({scene.point})"}, height=520,
        scene=_scene_layout(scene.all_points()), legend={"x": 0.0, "y": 1.0}, margin={"l": 0, "r": 0, "t": 40, "b": 0},
    )  # fmt: skip
    return fig


def motion_plot(
    problem: Problem, result: LearnResult, baseline: Baseline | None = None, max_frames: int = MAX_FRAMES
) -> Any:
    """The robot's links animated over the rollout, over the trajectories of all tasks (a plotly ``Figure``).

    Every robot point gets a polyline through the base origin, its chain's joint origins and the point
    (:func:`~softprio.report.scene.robot_skeleton`); the task points are green dots. At most ``max_frames``
    instants, evenly spread, first and last included.
    """
    import plotly.graph_objects as go

    ro = result.rollout
    multi = len(problem.tasks) > 1
    static: list[Any] = []
    extent: list[np.ndarray] = []
    points = point_task_indices(problem)
    for i in points:
        scene = task_scene(problem, result, i, baseline)
        static += _scene_traces(scene, prefix=f"{scene.task}: " if multi else "")
        extent.append(scene.all_points())
    ks = frame_indices(ro.q.shape[0], max_frames)
    skeletons = [robot_skeleton(problem.robot, ro.q[k]) for k in ks]
    for sk in skeletons:
        extent += list(sk.values())

    def animated(j: int) -> list[Any]:
        k = int(ks[j])
        out = [
            go.Scatter3d(
                x=_f32(p[:, 0]), y=_f32(p[:, 1]), z=_f32(p[:, 2]), mode="lines+markers",
                line={"color": LINK_COLOR, "width": 8}, marker={"size": 3, "color": "black"},
                name=f"links to {name}", legendgroup="robot", showlegend=True, hoverinfo="name",
            )
            for name, p in skeletons[j].items()
        ]  # fmt: skip
        pts = ro.points[points, k]
        out.append(
            go.Scatter3d(
                x=_f32(pts[:, 0]), y=_f32(pts[:, 1]), z=_f32(pts[:, 2]), mode="markers+text",
                marker={"size": 5, "color": FINAL_COLOR, "line": {"color": "black", "width": 1}},
                text=[ro.task_names[i] for i in points], textposition="top center", name="task points",
                legendgroup="robot",
            )
        )  # fmt: skip
        return out

    first = animated(0)
    moving = list(range(len(static), len(static) + len(first)))
    frames = [go.Frame(data=animated(j), traces=moving, name=f"{ro.times[k]:.2f}") for j, k in enumerate(ks.tolist())]
    fig = go.Figure(data=static + first, frames=frames)
    play = {"frame": {"duration": 80, "redraw": True}, "fromcurrent": True, "transition": {"duration": 0}}
    pause = {"frame": {"duration": 0, "redraw": False}, "mode": "immediate", "transition": {"duration": 0}}
    fig.update_layout(
        template=_TEMPLATE, height=680, margin={"l": 0, "r": 0, "t": 40, "b": 0}, uirevision="motion",
        title={"text": f"motion ({len(ks)} of {ro.q.shape[0]} instants)"},
        scene=_scene_layout(np.vstack(extent)), legend={"x": 0.0, "y": 1.0},
        updatemenus=[{
            "type": "buttons", "direction": "left", "showactive": False, "x": 0.05, "y": 0.02, "xanchor": "right",
            "yanchor": "bottom",
            "buttons": [
                {"label": "▶ play", "method": "animate", "args": [None, play]},
                {"label": "❚❚ pause", "method": "animate", "args": [[None], pause]},
            ],
        }],
        sliders=[{
            "active": 0, "x": 0.08, "len": 0.9, "y": 0.02, "yanchor": "bottom",
            "currentvalue": {"prefix": "t = ", "suffix": " s"},
            "steps": [
                {"label": f.name, "method": "animate",
                 "args": [[f.name], {"frame": {"duration": 0, "redraw": True}, "mode": "immediate",
                                     "transition": {"duration": 0}}]}
                for f in frames
            ],
        }],
    )  # fmt: skip
    return fig


def priorities_plot(problem: Problem, result: LearnResult) -> Any:
    """The priorities α_i(t), one line per task (a plotly ``Figure``)."""
    import plotly.graph_objects as go

    ro = result.rollout
    t = _f32(ro.times[: ro.alpha.shape[0]])
    colors = task_colors(len(ro.task_names))
    fig = go.Figure(
        [
            go.Scatter(x=t, y=_f32(ro.alpha[:, i]), mode="lines", name=n, line={"color": colors[i], "width": 2})
            for i, n in enumerate(ro.task_names)
        ]
    )
    fig.update_layout(
        template=_TEMPLATE, title={"text": "task priorities"}, height=360, xaxis={"title": {"text": "t [s]"}},
        yaxis={"title": {"text": "priority α"}, "range": [-0.03, 1.03]},
    )  # fmt: skip
    return fig


def errors_plot(problem: Problem, result: LearnResult, baseline: Baseline | None = None) -> Any:
    """Per-step task errors ‖x_d − x‖: learned (solid) and the TTC baseline (dashed) (a plotly ``Figure``)."""
    import plotly.graph_objects as go

    ro = result.rollout
    colors = task_colors(len(ro.task_names))
    traces: list[Any] = []
    for i in metre_task_indices(problem):
        n = ro.task_names[i]
        traces.append(go.Scatter(x=_f32(ro.times), y=_f32(ro.errors[:, i]), mode="lines", name=f"{n} learned",
                                 line={"color": colors[i], "width": 2}))  # fmt: skip
        if baseline is not None:
            traces.append(go.Scatter(x=_f32(baseline.rollout.times), y=_f32(baseline.rollout.errors[:, i]),
                                     mode="lines", name=f"{n} TTC", line={"color": colors[i], "width": 1.5,
                                                                            "dash": "dash"}))  # fmt: skip
    fig = go.Figure(traces)
    title = "task errors per step" + (f" (TTC order {' > '.join(baseline.order)})" if baseline is not None else "")
    fig.update_layout(
        template=_TEMPLATE, title={"text": title}, height=360, xaxis={"title": {"text": "t [s]"}},
        yaxis={"title": {"text": "‖x_d − x‖ [m]"}},
    )  # fmt: skip
    return fig


def orientation_errors_plot(problem: Problem, result: LearnResult, baseline: Baseline | None = None) -> Any:
    """Angle errors [deg] of the orientation and pose tasks and joint distances [rad] of the postures (a plotly
    ``Figure``; the postures on a second axis)."""
    import plotly.graph_objects as go

    from softprio.tasks import PostureTask

    ro = result.rollout
    colors = task_colors(len(ro.task_names))
    traces: list[Any] = []
    for i in frame_task_indices(problem):
        ang = ro.angle_errors[:, i] if ro.angle_errors is not None else ro.errors[:, i]
        traces.append(go.Scatter(x=_f32(ro.times), y=_f32(np.degrees(ang)), mode="lines",
                                 name=f"{ro.task_names[i]} angle [deg]", line={"color": colors[i], "width": 2}))
        if baseline is not None and baseline.rollout.angle_errors is not None:
            traces.append(go.Scatter(x=_f32(baseline.rollout.times), y=_f32(np.degrees(
                baseline.rollout.angle_errors[:, i])), mode="lines", name=f"{ro.task_names[i]} TTC",
                line={"color": colors[i], "width": 1.5, "dash": "dash"}))
    for i, t in enumerate(problem.tasks):
        if isinstance(t, PostureTask):
            traces.append(go.Scatter(x=_f32(ro.times), y=_f32(ro.errors[:, i]), mode="lines", yaxis="y2",
                                     name=f"{ro.task_names[i]} ‖q_d − q‖ [rad]",
                                     line={"color": colors[i], "width": 2, "dash": "dot"}))
    fig = go.Figure(traces)
    fig.update_layout(
        template=_TEMPLATE, title={"text": "orientation and posture errors per step"}, height=360,
        xaxis={"title": {"text": "t [s]"}}, yaxis={"title": {"text": "angle to the reference [deg]"}},
        yaxis2={"title": {"text": "‖q_d − q‖ [rad]"}, "overlaying": "y", "side": "right"},
    )  # fmt: skip
    return fig


def learning_curve_plot(result: LearnResult) -> Any:
    """Best feasible cost against rollouts (a plotly ``Figure``); a note instead when the history is empty."""
    import plotly.graph_objects as go

    fig = go.Figure()
    if result.history:
        ev = [int(h[0]) for h in result.history]
        cost = [float(h[1]) for h in result.history]
        end = max(int(result.evaluations), ev[-1])
        fig.add_trace(go.Scatter(x=[*ev, end], y=[*cost, cost[-1]], mode="lines+markers", line_shape="hv",
                                 name="best feasible cost", line={"color": "black"}))  # fmt: skip
        log = min(cost) > 0 and max(cost) / min(cost) > 20
        fig.update_layout(yaxis={"type": "log" if log else "linear", "title": {"text": "best feasible cost"}},
                          xaxis={"title": {"text": "rollouts"}})  # fmt: skip
    else:
        fig.add_annotation(text=no_curve_reason(result).replace("\n", "<br>"), x=0.5, y=0.5, xref="paper",
                           yref="paper", showarrow=False, font={"size": 16})  # fmt: skip
        fig.update_layout(xaxis={"visible": False}, yaxis={"visible": False})
    fig.update_layout(template=_TEMPLATE, title={"text": "learning curve"}, height=360)
    return fig


def report_figures(problem: Problem, result: LearnResult, baseline: Baseline | None = None) -> dict[str, Any]:
    """All plotly figures of the report by key: ``motion``, ``trajectory_<task>``, ``priorities``, ``errors``,
    ``learning_curve``."""
    figs: dict[str, Any] = {"motion": motion_plot(problem, result, baseline)}
    for i in point_task_indices(problem):
        figs[f"trajectory_{problem.task_names[i]}"] = trajectory_plot(problem, result, i, baseline)
    figs["priorities"] = priorities_plot(problem, result)
    figs["errors"] = errors_plot(problem, result, baseline)
    if problem.plan.general:
        figs["orientation"] = orientation_errors_plot(problem, result, baseline)
    figs["learning_curve"] = learning_curve_plot(result)
    return figs


# -- tables ------------------------------------------------------------------------------------------------------


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return html.escape(str(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.6g}"
    if isinstance(v, int | np.integer | str):
        return html.escape(str(v))
    return f"<code>{html.escape(json.dumps(v, default=str))}</code>"


def _table(header: list[str], rows: list[list[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _controller_text(spec: Any) -> str:
    """The controller's type, form and dampings, e.g. "otc (exact), damping 0.01, below each top 0.02" (the
    projected damping only where it acts: the exact form of a hierarchy)."""
    text = f"{spec.type} ({spec.form}), damping {spec.damping:g}"
    if spec.projected_damping is not None and spec.projects:
        text += f", below each top {spec.projected_damping:g}"
    return text


def _tables(problem: Problem, result: LearnResult, baseline: Baseline | None, summary: dict[str, Any] | None) -> str:
    sc = problem.scenario
    thesis = sc.thesis.errors
    from softprio.tasks import OrientationTask, PoseTask, PostureTask

    header = ["task", "type", "point", "error (learned)", "per step: mean · max (learned)"]
    if baseline is not None:
        header.append("error (TTC)")
    if thesis:
        header.append(f"error (thesis{', ' + sc.thesis.result if sc.thesis.result else ''})")
    rows: list[list[Any]] = []
    per_step = result.per_step_errors()
    for i, task in enumerate(problem.tasks):
        if isinstance(task, ReachingTask):
            kind = "reaching (final distance, m)"
        elif isinstance(task, OrientationTask):
            kind = "orientation (Σ angle per step, rad)"
        elif isinstance(task, PoseTask):
            ang = result.evaluation.angles
            kind = "pose (Σ position error per step, m" + (f"; Σ angle {float(ang[i]):.4g} rad)" if ang is not None
                                                          else ")")
        elif isinstance(task, PostureTask):
            kind = "posture (Σ joint distance per step, rad)"
        else:
            kind = "tracking (Σ per step, m)"
        if task.name in problem.teaching:
            kind += ", taught"
        step = per_step[task.name]
        unit = "rad" if isinstance(task, OrientationTask | PostureTask) else "m"
        row: list[Any] = [task.name, kind, task.point or "—", float(result.evaluation.errors[i]),
                          f"{step['mean']:.4g} · {step['max']:.4g} {unit}"]
        if baseline is not None:
            row.append(float(baseline.evaluation.errors[i]))
        if thesis:
            row.append(thesis.get(task.name, "—"))
        rows.append(row)
    parts = ["<h3>Tasks</h3>", _table(header, rows)]
    overview: list[list[Any]] = [
        ["cost", f"{result.evaluation.cost:.6g} ({sc.cost.aggregate} of {', '.join(sc.cost.tasks)})"],
        ["feasible", result.feasible],
        ["rollouts (evaluations)", result.evaluations],
        ["seconds", round(float(result.seconds), 3)],
        ["seed", result.seed],
        ["controller", _controller_text(sc.controller)],
        ["robot", f"{problem.robot.name} ({problem.robot.n_joints} joints)"],
        ["steps", f"{sc.n_steps} × {sc.dt:g} s"],
    ]
    if baseline is not None:
        overview.append(["TTC baseline", f"order {' > '.join(baseline.order)}, cost {baseline.evaluation.cost:.6g}, "
                                         f"feasible {baseline.evaluation.feasible}"])  # fmt: skip
    parts += ["<h3>Result</h3>", _table(["", ""], overview, "kv")]
    cons = result.constraints()
    if cons:
        crow = [[c["name"], c["value"], "yes" if c["satisfied"] else "NO"] for c in cons]
        if baseline is not None:
            header_c = ["A-level constraint", "g (learned, ≤ 0 holds)", "satisfied", "g (TTC)"]
            for r, g in zip(crow, baseline.evaluation.g, strict=True):
                r.append(float(g))
        else:
            header_c = ["A-level constraint", "g (≤ 0 holds)", "satisfied"]
        parts += ["<h3>Constraints</h3>", _table(header_c, crow)]
    if summary:
        parts += ["<h3>Summary</h3>", _table(["", ""], [[str(k), v] for k, v in summary.items()], "kv")]
    return "\n".join(parts)


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 1.5rem auto; max-width: 1300px;
       color: #222; padding: 0 1rem; }
h1 { margin-bottom: 0.2rem; } .muted { color: #666; }
table { border-collapse: collapse; margin: 0.4rem 0 1rem; font-size: 0.92rem; }
th, td { border: 1px solid #ddd; padding: 0.25rem 0.6rem; text-align: left; }
th { background: #f4f4f4; } table.kv thead { display: none; } td code { font-size: 0.85rem; }
.grid { display: grid; grid-template-columns: repeat(auto-fit, minmax(520px, 1fr)); gap: 0.8rem; }
.grid > * { min-width: 0; }
.legend-note span { display: inline-block; width: 1.6em; height: 0.35em; margin: 0 0.3em 0.15em 0.8em; }
"""


def _safe_script(fragment: str) -> str:
    """A plotly fragment whose inline script cannot be closed early by text in the figure (a task named
    ``</script><script>…``): every ``</`` inside its script becomes ``<\\/``, which JavaScript reads the same."""
    start = fragment.find("<script")
    end = fragment.rfind("</script>")
    if start < 0 or end < start:
        return fragment
    body_start = fragment.index(">", start) + 1
    body = fragment[body_start:end].replace("</", "<\\/").replace("<!--", "<\\!--")
    return fragment[:body_start] + body + fragment[end:]


def write_html_report(
    path: Path,
    problem: Problem,
    result: LearnResult,
    baseline: Baseline | None = None,
    summary: dict[str, Any] | None = None,
    plotly_js: str | None = None,
) -> Path:
    """Write the interactive report of a learning run: self-contained, or loading plotly.js from ``plotly_js``.

    Args:
        path: the HTML file to write (parent directories are created).
        problem: the problem that was learned.
        result: the learning result.
        baseline: the TTC baseline, shown in the tables, the errors plot (dashed) and the 3-D figures (hidden
            until selected in the legend).
        summary: extra key → value rows for the table (values: numbers, strings, or anything JSON-serialisable).
        plotly_js: None to inline plotly.js (about 4.8 MB; the report opens offline on its own), or the relative
            path of a shared copy (:func:`write_plotly_js`), e.g. ``"../plotly.min.js"`` for the scenario folders of
            a reproduction, which then share one.

    Returns:
        ``path``.
    """
    import plotly.io as pio
    from plotly.offline import get_plotlyjs

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    figs = report_figures(problem, result, baseline)
    config = {"displaylogo": False, "responsive": True}

    ids = iter(range(len(figs)))

    def div(key: str) -> str:  # ids are generated: a task's name never reaches an attribute or a script
        return _safe_script(str(pio.to_html(figs[key], full_html=False, include_plotlyjs=False, config=config,
                                            auto_play=False, div_id=f"fig-{next(ids)}")))

    script = (f'<script type="text/javascript">{get_plotlyjs()}</script>' if plotly_js is None
              else f'<script type="text/javascript" src="{html.escape(plotly_js, quote=True)}"></script>')
    sc = problem.scenario
    legend = (
        '<p class="legend-note muted">Colours (thesis §3.1.2, §3.2.2):'
        '<span style="background:blue"></span>original trajectory'
        '<span style="background:black"></span>demonstrations'
        '<span style="background:red"></span>GMR / minimum-jerk reference'
        '<span style="background:green"></span>final trajectory'
        '<span style="background:cyan"></span>feature point / target (diamond) and sphere</p>'
    )
    traj = "".join(f"<div>{div(f'trajectory_{problem.task_names[i]}')}</div>" for i in point_task_indices(problem))
    orientation = f"<div>{div('orientation')}</div>" if "orientation" in figs else ""
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    title = f"softprio report: {sc.name}"
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{_CSS}</style>
{script}
</head>
<body>
<h1>{html.escape(title)}</h1>
<p class="muted">{html.escape(sc.description)}{" — " + html.escape(sc.thesis.result) if sc.thesis.result else ""}
{" · " if sc.description or sc.thesis.result else ""}generated {stamp}</p>
<section id="tables">{_tables(problem, result, baseline, summary)}</section>
<section id="motion"><h2>Motion</h2>{legend}{div("motion")}</section>
<section id="trajectories"><h2>Trajectories</h2><div class="grid">{traj}</div></section>
<section id="time"><h2>Priorities, errors and learning</h2>
<div class="grid"><div>{div("priorities")}</div><div>{div("errors")}</div>{orientation}</div>
{div("learning_curve")}</section>
<script type="text/javascript">
// Each figure is drawn as its div is parsed, before the grid has all its cells: a figure drawn alone in a grid
// takes the whole row. Once the page is laid out, fit every figure to its cell.
window.addEventListener("load", function () {{
  document.querySelectorAll(".js-plotly-plot").forEach(function (el) {{ Plotly.Plots.resize(el); }});
}});
</script>
</body>
</html>
"""
    out.write_text(page, encoding="utf-8")
    return out


#: The file name of a shared plotly.js (see :func:`write_html_report`'s ``plotly_js``).
PLOTLY_JS = "plotly.min.js"


def write_plotly_js(folder: Path) -> Path:
    """Write plotly.js into ``folder`` (atomically), for reports that share it; returns its path."""
    from plotly.offline import get_plotlyjs

    from softprio.outputs import write_atomic

    path = Path(folder) / PLOTLY_JS
    write_atomic(path, get_plotlyjs())
    return path

