"""Figures and the HTML report of a learning run: files written, headless, thesis colours, self-contained HTML."""

from __future__ import annotations

import dataclasses
import importlib
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.colors import same_color

from softprio.report import write_figures, write_html_report
from softprio.report.figures import errors_figure, learning_curve_figure, priorities_figure, trajectory_figure
from softprio.report.html import report_figures
from softprio.report.scene import frame_indices, robot_skeleton, task_scene
from softprio.scenarios import Baseline, LearnResult, Problem, build_problem, builtin_scenario, learn, ttc_baseline

PNG = b"\x89PNG\r\n\x1a\n"
Run = tuple[Problem, LearnResult, Baseline]


def _build(name: str) -> Problem:
    # The GMR fit of the taught KUKA scenarios solves many tiny triangular systems; with multi-threaded BLAS on a
    # small machine each call pays thread hand-off (≈ 20 s instead of ≈ 0.3 s), so the fit runs single-threaded.
    from threadpoolctl import threadpool_limits

    for module in ("scipy.linalg", "sklearn.cluster", "sklearn.mixture"):  # load the BLAS libraries to limit them
        importlib.import_module(module)

    with threadpool_limits(1):
        return build_problem(builtin_scenario(name))


@pytest.fixture(scope="module")
def kuka() -> Run:
    pr = _build("kuka-constrained-elbow")  # elbow taught, feature point constraint; ee untaught
    return pr, learn(pr, max_evals=50), ttc_baseline(pr)


@pytest.fixture(scope="module")
def nao() -> Run:
    pr = _build("nao-tolerance-left")  # two reaching tasks, tolerance on the left
    return pr, learn(pr, max_evals=50), ttc_baseline(pr)


def _colors(lines: list[Any], color: str) -> int:
    return sum(same_color(line.get_color(), color) for line in lines)


@pytest.mark.parametrize("which", ["kuka", "nao"])
def test_write_figures_writes_valid_pngs(which: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    pr, res, base = request.getfixturevalue(which)
    paths = write_figures(tmp_path / "fig", pr, res, base)
    expected = [f"trajectory_{t}.png" for t in pr.task_names] + ["priorities.png", "learning_curve.png", "errors.png"]
    assert [p.name for p in paths] == expected
    from PIL import Image

    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 5000, p
        with Image.open(p) as image:  # 256-colour palette images, 120 dpi
            assert image.mode == "P" and image.size[0] >= 600, (p, image.mode, image.size)
            assert round(image.info["dpi"][0]) == 120
            assert len(image.getcolors(256) or []) > 3  # drawn: more than a blank page


def test_kuka_trajectory_colours_follow_the_thesis(kuka: Run) -> None:
    pr, res, _ = kuka
    taught = pr.task_names.index("elbow")
    ax = trajectory_figure(pr, res, taught).axes[0]
    lines = ax.get_lines()
    n_demos = len(pr.teaching["elbow"].demos.positions)
    assert _colors(lines, "blue") == 1  # original trajectory
    assert _colors(lines, "black") == n_demos  # teaching demonstrations
    assert _colors(lines, "red") == 1  # GMR reference
    assert _colors(lines, "green") == 1  # final trajectory
    green = next(line for line in lines if same_color(line.get_color(), "green"))
    np.testing.assert_allclose(np.array(green.get_data_3d()).T, res.rollout.points[taught])
    stars = [c for c in ax.collections if getattr(c, "get_paths", None) and len(c.get_facecolor()) == 1]
    assert any(same_color(tuple(np.asarray(c.get_facecolor())[0].tolist()), "cyan") for c in stars)  # feature point
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"original trajectory", "demonstrations", "GMR reference", "final trajectory"} <= set(labels)
    assert any(lbl.startswith("feature point") for lbl in labels)

    untaught = trajectory_figure(pr, res, pr.task_names.index("ee")).axes[0].get_lines()
    assert _colors(untaught, "blue") == 1 and _colors(untaught, "green") == 1
    assert _colors(untaught, "red") == 0 and _colors(untaught, "black") == 0


def test_nao_trajectory_has_min_jerk_red_and_cyan_target(nao: Run) -> None:
    pr, res, _ = nao
    ax = trajectory_figure(pr, res, pr.task_names.index("left")).axes[0]
    lines = ax.get_lines()
    assert _colors(lines, "red") == 1 and _colors(lines, "green") == 1  # minimum-jerk reference, final
    assert _colors(lines, "blue") == 0 and _colors(lines, "black") == 0  # nothing taught
    red = next(line for line in lines if same_color(line.get_color(), "red"))
    np.testing.assert_allclose(np.array(red.get_data_3d()).T, pr.nominal["left"])
    # target star and the tolerance sphere (a cyan wireframe)
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    wire = [c for c in ax.collections if isinstance(c, Line3DCollection)]
    assert len(wire) == 1 and same_color(tuple(np.asarray(wire[0].get_edgecolor())[0, :3].tolist()), "cyan")
    scene = task_scene(pr, res, pr.task_names.index("left"))
    assert [m.kind for m in scene.markers] == ["target"] and scene.markers[0].radius == pytest.approx(0.05)
    assert task_scene(pr, res, pr.task_names.index("right")).markers[0].radius == 0.0  # no tolerance


def test_time_figures(kuka: Run) -> None:
    pr, res, base = kuka
    pri = priorities_figure(pr, res).axes[0]
    assert [line.get_label() for line in pri.get_lines()] == pr.task_names
    np.testing.assert_allclose(pri.get_lines()[0].get_ydata(), res.rollout.alpha[:, 0])
    err = errors_figure(pr, res, base).axes[0].get_lines()
    assert len(err) == 2 * len(pr.task_names)
    assert sum(line.get_linestyle() == "--" for line in err) == len(pr.task_names)  # the TTC baseline, dashed
    assert len(errors_figure(pr, res).axes[0].get_lines()) == len(pr.task_names)


def test_learning_curve_with_and_without_history(nao: Run) -> None:
    _, res, _ = nao
    assert res.history
    ax = learning_curve_figure(res).axes[0]
    assert ax.get_lines() and ax.get_xlabel() == "rollouts"
    strict = dataclasses.replace(res, history=[], stop={"strict_hierarchy": True})
    texts = [t.get_text() for t in learning_curve_figure(strict).axes[0].texts]
    assert any("strict hierarchy" in t for t in texts)
    infeasible = dataclasses.replace(res, history=[], evaluation=dataclasses.replace(res.evaluation, g=np.array([0.1])))
    texts = [t.get_text() for t in learning_curve_figure(infeasible).axes[0].texts]
    assert any("no feasible candidate" in t and "tolerance(left" in t for t in texts)


def test_robot_skeleton_ends_at_the_points(kuka: Run) -> None:
    pr, res, _ = kuka
    k = 37
    sk = robot_skeleton(pr.robot, res.rollout.q[k])
    assert set(sk) == set(pr.robot.point_names)
    for i, task in enumerate(pr.tasks):
        chain = pr.robot.points[task.point]
        assert sk[task.point].shape == (chain.n_chain_joints + 2, 3)
        np.testing.assert_allclose(sk[task.point][0], 0.0)
        np.testing.assert_allclose(sk[task.point][-1], res.rollout.points[i, k], atol=1e-9)
    idx = frame_indices(201)
    assert len(idx) <= 60 and idx[0] == 0 and idx[-1] == 200
    assert frame_indices(5).tolist() == [0, 1, 2, 3, 4]


def test_plotly_figures_colours_and_animation(kuka: Run) -> None:
    pr, res, base = kuka
    figs = report_figures(pr, res, base)
    tasks = {f"trajectory_{t}" for t in pr.task_names}
    assert set(figs) == {"motion", "priorities", "errors", "learning_curve"} | tasks
    motion = figs["motion"]
    line_colors = {t.line.color for t in motion.data if t.type == "scatter3d" and t.mode == "lines"}
    assert {"blue", "black", "red", "green"} <= line_colors
    assert any(t.marker.color == "cyan" for t in motion.data if t.type == "scatter3d" and t.mode == "markers")
    n_frames = len(motion.frames)
    assert 2 <= n_frames <= 60
    n_moving = len(pr.robot.points) + 1  # one polyline per robot point, then the task points
    assert all(len(f.data) == n_moving for f in motion.frames)
    assert len(motion.layout.sliders[0].steps) == n_frames
    assert [b.label for b in motion.layout.updatemenus[0].buttons] == ["▶ play", "❚❚ pause"]
    # the baseline is present but hidden until selected
    assert any(t.visible == "legendonly" for t in motion.data)
    taught = figs["trajectory_elbow"].data
    assert {t.line.color for t in taught if t.type == "scatter3d" and t.mode == "lines"} >= {"blue", "black", "red"}


@pytest.mark.parametrize("which", ["kuka", "nao"])
def test_html_report_is_self_contained(which: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    pr, res, base = request.getfixturevalue(which)
    summary = {"run": "<unit test>", "thesis_errors": {"a": 1.0}}
    path = write_html_report(tmp_path / "out" / "report.html", pr, res, base, summary=summary)
    text = path.read_text(encoding="utf-8")
    assert path.stat().st_size < 8_000_000
    assert not re.search(r"<script[^>]+src\s*=", text, flags=re.IGNORECASE)  # plotly.js is inline
    assert not re.search(r"<link[^>]+href\s*=\s*[\"']https?:", text, flags=re.IGNORECASE)
    assert text.count("Plotly.newPlot") == 3 + len(pr.task_names) + 1  # motion, tasks, priorities, errors, curve
    assert "Plotly.addFrames" in text and '"frames"' not in text.split("Plotly.addFrames")[0][-200:]
    # plotly.js once, one script per figure, and one that fits the figures to their grid cells once laid out
    assert text.count("<script") == text.count("Plotly.newPlot") + 2
    assert "Plotly.Plots.resize" in text.split("</section>")[-1]
    for color in ("green", "cyan", "red"):
        assert f'"color":"{color}"' in text
    if which == "kuka":
        assert '"color":"blue"' in text and '"color":"black"' in text
    for name in pr.task_names:
        assert f"<td>{name}</td>" in text
    for c in res.constraints():
        assert c["name"] in text
    assert "&lt;unit test&gt;" in text and "<unit test>" not in text  # summary extras, escaped
    assert f"{res.evaluation.cost:.6g}" in text
    if which == "kuka":  # the KUKA scenarios damp the levels below each hierarchy's top
        assert "<td>otc (exact), damping 0.01, below each top 0.02</td>" in text
    else:
        assert "<td>otc (exact), damping 0.01</td>" in text


def test_the_controller_line_names_the_projected_damping_only_where_it_acts() -> None:
    from softprio.report.html import _controller_text
    from softprio.scenarios.schema import ControllerSpec

    assert _controller_text(ControllerSpec(projected_damping=0.03)) == "otc (exact), damping 0.01, below each top 0.03"
    assert _controller_text(ControllerSpec(form="thesis", projected_damping=0.03)) == "otc (thesis), damping 0.01"
    assert _controller_text(ControllerSpec(type="soft", damping=0.05)) == "soft (exact), damping 0.05"


def test_importing_report_is_light() -> None:
    code = "import sys, softprio.report; print(any(m in sys.modules for m in ('matplotlib', 'plotly')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
