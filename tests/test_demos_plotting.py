"""Figures run headless and write PNG files, in the thesis's colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import same_color

from softprio.demos import extract_feature_point, fit_reference, plot_demonstrations, synthesize_demonstrations

S = np.linspace(0.0, 1.0, 120)
ARC = np.column_stack([0.5 + 0.2 * np.cos(np.pi * S), 0.2 * np.sin(np.pi * S), 0.4 + 0.1 * S])


def test_plot_3d_writes_png_in_thesis_colours(tmp_path: Path) -> None:
    ds = synthesize_demonstrations(ARC, 3, 0, bottleneck=0.5)
    ref = fit_reference(ds, 50, n_components=4)
    fp = extract_feature_point(ds)
    fig = plot_demonstrations(ds, ref, fp, path=tmp_path / "demos.png", title="teaching")
    assert (tmp_path / "demos.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ax = fig.axes[0]
    lines = ax.get_lines()
    assert sum(same_color(line.get_color(), "black") for line in lines) == 3  # demonstrations
    assert sum(same_color(line.get_color(), "red") for line in lines) == 1  # GMR reference
    star = [c for c in ax.collections if len(c.get_facecolor()) == 1]
    assert star and same_color(tuple(np.asarray(star[0].get_facecolor())[0].tolist()), "cyan")  # feature point
    sphere = [c for c in ax.collections if len(c.get_edgecolor()) and c not in star]
    assert sphere and same_color(
        tuple(np.asarray(sphere[0].get_edgecolor())[0, :3].tolist()), "cyan"
    )  # acceptance sphere wireframe


def test_plot_2d_into_given_axes(tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    ds = synthesize_demonstrations(ARC[:, :2], 3, 1, bottleneck=0.5)
    fig = Figure()
    ax = fig.add_subplot()
    out = plot_demonstrations(ds, fit_reference(ds, 40, n_components=3), extract_feature_point(ds), ax=ax)
    assert out is fig and len(ax.patches) == 1  # acceptance circle
    out.savefig(tmp_path / "planar.png")
    assert (tmp_path / "planar.png").stat().st_size > 1000


def test_importing_demos_is_light() -> None:
    import subprocess
    import sys

    code = "import sys, softprio.demos; print(any(m in sys.modules for m in ('sklearn', 'matplotlib')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
