"""``softprio reproduce``: every built-in scenario, once in the default setting and once in the thesis's, in worker
processes, and the summary beside the thesis's numbers and the bounds (the multi-seed form is
:mod:`softprio.sweep.reproduce`).
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from softprio.errors import OutputError
from softprio.outputs import prepare_container, prepare_output, remove_leftovers, verify
from softprio.report.html import PLOTLY_JS, write_plotly_js
from softprio.runs.folder import RESULT_FILE
from softprio.runs.run import run_scenario
from softprio.scenarios.library import load_scenario, scenario_names
from softprio.scenarios.overrides import thesis_setting
from softprio.scenarios.summary import write_summary

#: The prefix of a reproduction's folders that hold a scenario learned in the thesis's setting.
THESIS_PREFIX = "thesis-"


def folder_scenario(folder: str) -> tuple[str, bool]:
    """(scenario name, thesis setting) of a reproduction's scenario folder name."""
    if folder.startswith(THESIS_PREFIX) and folder.removeprefix(THESIS_PREFIX) in scenario_names():
        return folder.removeprefix(THESIS_PREFIX), True
    return folder, False


def _run_named(folder: str, out_dir: str, seed: int | None, max_evals: int | None, figures: bool,
               oracle: bool = False) -> dict[str, Any]:
    """One scenario of a reproduction into ``out_dir/folder``. A ``thesis-`` folder holds the scenario learned in
    the thesis's setting (:func:`~softprio.scenarios.overrides.thesis_setting`), for the summary's comparison:
    without figures, bound or oracle (those are the scenario's, shown with the default setting's row). The learning
    runs on one thread: a reproduction's scenarios are its parallel work, one per worker process."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    name, thesis = folder_scenario(folder)
    if thesis:
        return run_scenario(thesis_setting(load_scenario(name)), Path(out_dir) / folder, seed=seed,
                            max_evals=max_evals, figures=False, bound=False, threads=1)
    return run_scenario(load_scenario(name), Path(out_dir) / folder, seed=seed, max_evals=max_evals, figures=figures,
                        plotly_js=f"../{PLOTLY_JS}", oracle=oracle, threads=1)


def _worker_init() -> None:
    """Workers leave Ctrl-C to the main process, which stops them (a terminal sends SIGINT to every process); they
    end on SIGTERM (how the main process stops them), and on Linux when the main process dies, however it dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()


def die_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``; nothing
    elsewhere)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request: go now
        os._exit(143)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool at once: cancel queued scenarios and terminate the running ones."""
    processes = list(getattr(pool, "_processes", {}).values())
    for proc in processes:
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.join(timeout=5)


def _remove_staging(out: Path, names: Sequence[str]) -> None:
    """Staging folders of terminated workers (they had no chance to remove their own)."""
    for name in names:
        remove_leftovers(out / name)


def _finished_on_disk(folder: Path, since: float) -> dict[str, Any] | None:
    """The record of a whole run committed into ``folder`` after ``since`` (a wall-clock time), or None."""
    result = folder / RESULT_FILE
    try:
        verify(folder)
        if result.stat().st_mtime < since:
            return None
        record = json.loads(result.read_text(encoding="utf-8"))
    except (OSError, ValueError, OutputError):
        return None
    return record if isinstance(record, dict) else None


def reproduction_entry(name: str, what: str) -> bool:
    """The entries a reproduction's folder may hold: its summary, the shared plotly.js, scenario folders."""
    if what == "file":
        return name in ("summary.json", "summary.md", PLOTLY_JS)
    return what == "folder" and folder_scenario(name)[0] in scenario_names()


def _expected_cost(folder: str) -> int:
    """Rough relative run time, to start the slow scenarios first (balanced tracking bounds take longest; a
    thesis-setting run has no bound or figures)."""
    name, thesis = folder_scenario(folder)
    if thesis:
        return 0
    sc = load_scenario(name)
    tracking = any(t.type == "tracking" for t in sc.tasks)
    return 4 if tracking and sc.cost.aggregate == "balanced" and len(sc.cost.tasks) > 1 else 1


def reproduce(
    out_dir: str | Path,
    names: Sequence[str] | None = None,
    jobs: int | None = None,
    seed: int | None = None,
    max_evals: int | None = None,
    figures: bool = True,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    oracle: bool = False,
    thesis: bool = True,
) -> dict[str, Any]:
    """Run the built-in scenarios into ``out_dir/<scenario>/`` (and, with ``thesis``, once more in the thesis's
    setting into ``out_dir/thesis-<scenario>/``) and write the summary. With figures, the reports share
    one plotly.js, ``out_dir/plotly.min.js`` (they open offline beside it).

    Args:
        jobs: worker processes (default: the number of CPUs, at most the number of scenarios).
        on_done: called with each scenario's record as it finishes (the default setting's runs only).
        oracle: also compute the trajectory oracle of every tracking scenario (:mod:`softprio.scenarios.oracle`).

    Returns the content of ``summary.json``. On Ctrl-C (KeyboardInterrupt) the workers are stopped at once, the
    scenarios that finished are summarised (``"partial": true``, ``"missing"`` names the others) and the
    KeyboardInterrupt is raised again.
    """
    chosen = list(names) if names is not None else scenario_names()
    for name in chosen:  # fail fast, before any work, on a bad name
        load_scenario(name)
    # every scenario twice: the default setting, and the thesis's (thesis-NAME/) for the summary's comparison
    todo = [*chosen, *(THESIS_PREFIX + name for name in chosen if thesis)]
    out = prepare_container(out_dir, "reproduction", reproduction_entry)
    for name in todo:  # and on a scenario folder a run may not replace
        prepare_output(out / name, "run")
    if figures:  # one plotly.js for every scenario's report.html (each would inline its 4.8 MB)
        write_plotly_js(out)
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    t0 = time.perf_counter()
    started = time.time()
    records: dict[str, dict[str, Any]] = {}

    def finished(name: str, rec: dict[str, Any]) -> None:
        records[name] = rec
        if on_done is not None and not folder_scenario(name)[1]:
            on_done(rec)

    try:
        if n_jobs == 1:
            for name in todo:
                finished(name, _run_named(name, str(out), seed, max_evals, figures, oracle))
        else:
            pool = ProcessPoolExecutor(max_workers=n_jobs, initializer=_worker_init)
            try:
                slow_first = sorted(todo, key=_expected_cost, reverse=True)
                futures: dict[Future[dict[str, Any]], str] = {
                    pool.submit(_run_named, name, str(out), seed, max_evals, figures, oracle): name
                    for name in slow_first
                }
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finished(futures[fut], fut.result())
            except BaseException:
                _stop_pool(pool)
                _remove_staging(out, todo)
                raise
            pool.shutdown()
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (softprio.errors.Terminated)
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the summary short
        previous_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            earlier = []
            for name in todo:  # finished in a worker, but not yet reported when Ctrl-C came
                if name not in records and (rec := _finished_on_disk(out / name, started)) is not None:
                    records[name] = rec
            for name in todo:  # whole folders of an earlier call: kept on disk, so summarised too (and named)
                if name not in records and (rec := _finished_on_disk(out / name, 0.0)) is not None:
                    records[name] = rec
                    earlier.append(name)
            ordered = [records[name] for name in chosen if name in records]
            missing = [name for name in todo if name not in records]
            thesis_runs = _thesis_records(records)
            alone = [THESIS_PREFIX + name for name in thesis_runs if name not in records]
            write_summary(out, ordered, wall_seconds=time.perf_counter() - t0, jobs=n_jobs, missing=missing,
                          earlier=earlier, interrupted=True, thesis=thesis_runs, thesis_only=alone)
        finally:
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, previous_term)
        raise
    ordered = [records[name] for name in chosen]
    return write_summary(out, ordered, wall_seconds=time.perf_counter() - t0, jobs=n_jobs,
                         thesis=_thesis_records(records))


def _thesis_records(records: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The thesis-setting runs among a reproduction's records, by scenario name."""
    return {folder_scenario(k)[0]: r for k, r in records.items() if folder_scenario(k)[1]}
