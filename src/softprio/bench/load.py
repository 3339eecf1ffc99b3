"""``softprio bench load``: how long :meth:`~softprio.deploy.LearnedController.load` takes on each built-in
scenario's run folder (the controller read from ``controller.npz``, nothing rebuilt from the scenario's sources).

Each scenario is learned briefly (``max_evals`` rollouts, no figures, no bound) into a temporary folder; the load is
timed ``repeats`` times after one warm-up load, and the median is kept. Rows: ``{"scenario", "load_seconds",
"learn_seconds", "repeats"}``.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from softprio.bench.table import aligned


def run_load_benchmark(names: Sequence[str] | None = None, max_evals: int = 20, repeats: int = 5,
                       progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """The rows of the benchmark (see the module docstring)."""
    from softprio.deploy import LearnedController
    from softprio.runs.run import run_scenario
    from softprio.scenarios import load_scenario, scenario_names

    rows = []
    with tempfile.TemporaryDirectory(prefix="softprio-bench-load-") as tmp:
        for name in names or scenario_names():
            if progress is not None:
                progress(f"{name}: learning ({max_evals} rollouts), then loading")
            folder = Path(tmp) / name
            t0 = time.perf_counter()
            run_scenario(load_scenario(name), folder, max_evals=max_evals, figures=False, bound=False)
            learned = time.perf_counter() - t0
            LearnedController.load(folder)  # warm: compiled code loaded once, as on a robot PC after the first load
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                LearnedController.load(folder)
                times.append(time.perf_counter() - t0)
            rows.append({"scenario": name, "load_seconds": statistics.median(times), "learn_seconds": learned,
                         "repeats": repeats})
    return rows


def format_load_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a text table."""
    lines = [["scenario", "load [ms]", "goal [ms]"]]
    lines += [[r["scenario"], f"{1000 * r['load_seconds']:.1f}", "500"] for r in rows]
    return "\n".join(aligned(lines))
