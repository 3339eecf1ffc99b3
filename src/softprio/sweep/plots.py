"""Box plots of a sweep: per scenario, the cost over the seeds, one box per setting (``sweep_<scenario>.png``)."""

from __future__ import annotations

import io
import re
import textwrap
from pathlib import Path
from typing import Any

import numpy as np

from softprio.outputs import write_atomic
from softprio.sweep.stats import groups


def plot_filename(scenario: str) -> str:
    """``sweep_<scenario>.png``, the name made safe for any file system."""
    return f"sweep_{re.sub(r'[^A-Za-z0-9_.-]+', '_', scenario)}.png"


def write_box_plots(out: Path, rows: list[dict[str, Any]]) -> list[Path]:
    """One PNG per scenario with a finished run; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_scenario: dict[str, list[tuple[str, list[float]]]] = {}
    unit: dict[str, set[str]] = {}
    for r in rows:
        unit.setdefault(r["scenario"], set()).update(r.get("units", {}).values() or {"m"})
    for scenario, setting, rs in groups(rows):
        costs = [float(r["cost"]) for r in rs if r["status"] == "done" and r["cost"] is not None
                 and np.isfinite(r["cost"])]
        by_scenario.setdefault(scenario, []).append((setting, costs))
    paths = []
    for scenario, boxes in by_scenario.items():
        if not any(costs for _, costs in boxes):
            continue
        fig, ax = plt.subplots(figsize=(max(4.0, 1.3 * len(boxes) + 2.0), 4.2))
        positions = np.arange(1, len(boxes) + 1)
        kept = [(p, costs) for p, (_, costs) in zip(positions, boxes, strict=True) if costs]
        ax.boxplot([c for _, c in kept], positions=[p for p, _ in kept], widths=0.5)
        for p, costs in kept:  # the runs themselves, over the boxes
            ax.plot(np.full(len(costs), p), costs, "o", color="tab:blue", alpha=0.5, markersize=3)
        labels = ["\n".join(line for part in s.split(", ") for line in textwrap.wrap(part, 24)) for s, _ in boxes]
        ax.set_xticks(positions, labels, fontsize=7)
        ax.set_xlim(0.4, len(boxes) + 0.6)
        units = unit.get(scenario) or {"m"}
        ax.set_ylabel(f"cost (B-level) [{'m' if units == {'m'} else 'rad' if units == {'rad'} else 'm and rad'}]")
        n = max(len(c) for _, c in boxes)
        ax.set_title(f"{scenario}: cost over seeds (up to {n} per setting)", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        fig.tight_layout()
        path = out / plot_filename(scenario)
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=110)
        plt.close(fig)
        write_atomic(path, png.getvalue())  # whole or not at all, as every file softprio writes
        paths.append(path)
    return paths
