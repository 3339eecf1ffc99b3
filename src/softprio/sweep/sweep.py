"""``softprio sweep``: plan a sweep file's runs, compute the missing ones on Dask, write the results.

See :mod:`softprio.sweep.spec` for the file, :mod:`softprio.sweep.engine` for the cluster, resuming, failures and
interrupts, and :mod:`softprio.sweep.results` for what ``DIR`` receives.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from softprio.outputs import prepare_container
from softprio.sweep.engine import OnRun, SweepProgress, _Interrupts, run_sweep
from softprio.sweep.results import write_results
from softprio.sweep.spec import PlannedRun, SweepSpec, load_sweep_file, plan_runs

#: The files a sweep writes into its folder (besides ``runs/``, ``sweep.log`` and the box plots).
SWEEP_FILES = ("sweep.json", "sweep.md", "sweep.csv")
_PLOT = re.compile(r"sweep_[A-Za-z0-9_.-]+\.png")


def sweep_entry(name: str, what: str) -> bool:
    """The entries a sweep's folder may hold: its files, ``sweep.log``, box plots, ``runs/``, and the summary of
    ``softprio reproduce --seeds``."""
    if what == "file":
        return name in (*SWEEP_FILES, "sweep.log", "summary.json", "summary.md") or bool(_PLOT.fullmatch(name))
    return what == "folder" and name == "runs"


def prepare_sweep_folder(out: str | Path) -> Path:
    """Create and check a sweep's folder and its ``runs/`` before any work
    (:func:`softprio.outputs.prepare_container`)."""
    from softprio.sweep.store import RunStore

    folder = prepare_container(out, "sweep", sweep_entry)
    RunStore(folder).prepare()
    return folder


@dataclass(frozen=True)
class SweepOutcome:
    """A finished (or interrupted) call: its counts and the content of ``sweep.json``."""

    progress: SweepProgress
    summary: dict[str, Any]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of the runs that failed (now or in an earlier call not tried again since)."""
        return [r for r in self.summary["runs"] if r["status"] == "failed"]


def execute_sweep(
    spec: SweepSpec,
    runs: list[PlannedRun],
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    on_start: Callable[[SweepProgress], None] | None = None,
    on_run: OnRun | None = None,
    title: str = "softprio sweep",
    figures: bool = True,
) -> SweepOutcome:
    """Compute the missing ``runs`` into ``out/runs`` and write the results (box plots with ``figures``).

    On an interrupt (Ctrl-C, SIGTERM) the results of the finished runs are written, marked partial, and the
    :class:`KeyboardInterrupt` is raised again.
    """
    folder = prepare_sweep_folder(out)
    t0 = time.perf_counter()
    state: dict[str, SweepProgress] = {}

    def started(progress: SweepProgress) -> None:
        state["progress"] = progress
        if on_start is not None:
            on_start(progress)

    spec_json = spec.model_dump(mode="json")
    try:
        progress = run_sweep(runs, folder, spec.run, workers=workers, scheduler=scheduler, on_start=started,
                             on_run=on_run)
    except KeyboardInterrupt:
        seen = state.get("progress")
        with _Interrupts().ignored():
            write_results(folder, runs, spec_json, time.perf_counter() - t0, seen.workers if seen else 0,
                          seen.computed if seen else 0, figures=figures, title=title)
        raise
    summary = write_results(folder, runs, spec_json, time.perf_counter() - t0, progress.workers, progress.computed,
                            figures=figures, title=title, teachings=progress.teachings)
    return SweepOutcome(progress, summary)


def sweep_file(path: str | Path, out: str | Path, workers: int | None = None, scheduler: str | None = None,
               on_start: Callable[[SweepProgress], None] | None = None, on_run: OnRun | None = None) -> SweepOutcome:
    """Read the sweep file at ``path``, check every run, and run :func:`execute_sweep` into ``out``."""
    spec, base = load_sweep_file(path)
    runs = plan_runs(spec, base)
    return execute_sweep(spec, runs, out, workers=workers, scheduler=scheduler, on_start=on_start, on_run=on_run)
