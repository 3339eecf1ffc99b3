"""One run of a sweep, as a worker computes it: validate the scenario, learn, return the record and the files.

The worker writes nothing the client keeps: it runs the scenario in a temporary folder of its own (as
``softprio run`` would, see :func:`~softprio.runs.run.run_scenario`) and returns the record and the bytes
of every file, which the client then writes into the sweep's folder. A worker on another machine needs no shared
folder for its results (only for files a scenario refers to, such as demonstrations or a URDF).
"""

from __future__ import annotations

import os
import socket
import traceback
import warnings
from dataclasses import dataclass, field
from typing import Any

from softprio.errors import SoftprioError
from softprio.sweep.spec import PlannedRun, RunOptions


@dataclass(frozen=True)
class RunOutput:
    """What a run gave.

    Attributes:
        run_id: the run's id.
        record: the content of its ``result.json`` (with ``run``: its id, scenario, overrides, seed), or None if it
            failed.
        files: the other files of the run, name → bytes (``trajectory.npz``, ``run.log``, figures).
        error: the one-line message of a failed run, else None.
        details: what else is known of a failure (a traceback), else "".
        worker: ``host:pid`` of the process that computed it.
    """

    run_id: str
    record: dict[str, Any] | None
    files: dict[str, bytes] = field(default_factory=dict)
    error: str | None = None
    details: str = ""
    worker: str = ""

    @property
    def ok(self) -> bool:
        return self.record is not None


def error_message(exc: BaseException) -> str:
    """A package error's own message; other errors prefixed with their type (they are not expected)."""
    return str(exc) if isinstance(exc, SoftprioError) else f"{type(exc).__name__}: {exc}"


@dataclass(frozen=True)
class TeachingFailed:
    """A shared teaching that failed: every run that needed it fails with this message."""

    error: str
    details: str = ""


def teach_run(run: PlannedRun) -> Any:
    """The teaching of ``run``'s scenario (:func:`softprio.scenarios.problem.teach`), computed once for every run
    with the same teaching key; a :class:`TeachingFailed` instead of an exception (the runs report it)."""
    from softprio.scenarios.problem import teach
    from softprio.scenarios.schema import parse_scenario

    os.environ.setdefault("MPLBACKEND", "Agg")
    try:  # the teaching's warnings travel with it (Taught.warnings): every run that shares it logs them
        return teach(parse_scenario(run.data, source=f"{run.scenario!r} ({run.setting})", base_dir=run.base_dir))
    except Exception as exc:
        return TeachingFailed(error_message(exc), traceback.format_exc())


def execute_run(run: PlannedRun, options: RunOptions, taught: Any = None) -> RunOutput:
    """Compute ``run`` (with ``taught``, the teaching its scenario shares with others: :func:`teach_run`'s result):
    an exception of the run becomes a failed :class:`RunOutput` (the sweep goes on)."""
    from softprio.errors import StartConfigurationWarning
    from softprio.outputs import scratch_folder
    from softprio.runs.folder import RESULT_FILE
    from softprio.runs.run import run_scenario
    from softprio.scenarios.schema import parse_scenario

    os.environ.setdefault("MPLBACKEND", "Agg")
    worker = f"{socket.gethostname()}:{os.getpid()}"
    if isinstance(taught, TeachingFailed):
        return RunOutput(run.run_id, None, error=f"teaching: {taught.error}", details=taught.details, worker=worker)
    try:
        scenario = parse_scenario(run.data, source=f"{run.scenario!r} ({run.setting}, seed {run.seed})",
                                  base_dir=run.base_dir)
        with scratch_folder() as tmp, warnings.catch_warnings():
            # A singular start is in the run's run.log; a worker's terminal is not the user's.
            warnings.simplefilter("ignore", StartConfigurationWarning)
            # one thread: a sweep's runs are its parallel work, each on a worker of its own
            record = run_scenario(scenario, tmp / "run", figures=options.figures, bound=options.bound, taught=taught,
                                  threads=1)
            files = {name: (tmp / "run" / name).read_bytes() for name in record["files"] if name != RESULT_FILE}
    except Exception as exc:
        return RunOutput(run.run_id, None, error=error_message(exc), details=traceback.format_exc(), worker=worker)
    record["run"] = run.describe()
    return RunOutput(run.run_id, record, files, worker=worker)
