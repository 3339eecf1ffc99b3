"""Figures of demonstrations, the GMR reference and the feature point, in the thesis's colours.

Colours (thesis §3.1.2, figure 2.2): demonstrations black, GMR reference red, feature point a cyan star with its
acceptance region in cyan (a wireframe sphere in 3-D, a circle in 2-D). Figures are built on
:class:`matplotlib.figure.Figure` directly, never through pyplot, so no window opens and no GUI backend is needed;
matplotlib is imported only when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from softprio.demos.dataset import DemonstrationSet, as_demonstration_set
from softprio.demos.features import FeaturePoint
from softprio.demos.gmr import Reference
from softprio.errors import InputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["DEMO_COLOR", "FEATURE_COLOR", "REFERENCE_COLOR", "plot_demonstrations"]

DEMO_COLOR = "black"
REFERENCE_COLOR = "red"
FEATURE_COLOR = "cyan"


def plot_demonstrations(
    demos: DemonstrationSet | Sequence[ArrayLike],
    reference: Reference | None = None,
    feature: FeaturePoint | None = None,
    ax: Any = None,
    path: str | Path | None = None,
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Figure:
    """Plot demonstrations (black), optionally the GMR reference (red) and the feature point (cyan).

    Args:
        demos: a :class:`DemonstrationSet` or a list of arrays (T_i, d), d = 2 or 3 [m].
        reference: a :class:`~softprio.demos.gmr.Reference` to draw as a red line.
        feature: a :class:`~softprio.demos.features.FeaturePoint` to draw as a cyan star with its acceptance sphere.
        ax: matplotlib axes to draw into (3-D axes for 3-D data); default a new figure.
        path: if given, the figure is saved there (PNG by suffix, any format matplotlib knows).
        title: optional axes title.
        dpi: resolution of the saved file.

    Returns:
        the matplotlib Figure.
    """
    ds = as_demonstration_set(demos)
    d = ds.dim
    for name, obj_dim in (
        ("reference", reference.mean.shape[1] if reference else d),
        ("feature", feature.dim if feature else d),
    ):
        if obj_dim != d:
            raise InputError(f"{name} has dimension {obj_dim} but the demonstrations have dimension {d}")
    if ax is None:
        from matplotlib.figure import Figure  # lazy: keeps `import softprio.demos` fast

        fig = Figure(figsize=(6.0, 5.0))
        ax = fig.add_subplot(projection="3d") if d == 3 else fig.add_subplot()
    else:
        fig = ax.get_figure()
    for k, p in enumerate(ds):
        label = "demonstrations" if k == 0 else None
        ax.plot(*p.T, color=DEMO_COLOR, linewidth=0.9, label=label)
    if reference is not None:
        ax.plot(*reference.mean.T, color=REFERENCE_COLOR, linewidth=2.0, label="GMR reference")
    if feature is not None:
        c, r = feature.center, feature.radius
        ax.scatter(
            *c, marker="*", s=160, color=FEATURE_COLOR, edgecolors="k", linewidths=0.5, zorder=5, label="feature point"
        )
        if d == 3:
            draw_wireframe_sphere(ax, c, r, FEATURE_COLOR)
        else:
            from matplotlib.patches import Circle

            ax.add_patch(Circle((c[0], c[1]), r, facecolor=FEATURE_COLOR, edgecolor=FEATURE_COLOR, alpha=0.3))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if d == 3:
        ax.set_zlabel("z [m]")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    if title:
        ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    if path is not None:
        fig.savefig(Path(path), dpi=dpi)
    return fig


def draw_wireframe_sphere(ax: Any, center: np.ndarray, radius: float, color: str) -> None:
    """A wireframe sphere on a 3-D axis: the acceptance region of a feature point or a tolerance [m]."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    ax.plot_wireframe(
        center[0] + radius * np.cos(u) * np.sin(v),
        center[1] + radius * np.sin(u) * np.sin(v),
        center[2] + radius * np.cos(v),
        color=color,
        linewidth=0.5,
        alpha=0.6,
    )
