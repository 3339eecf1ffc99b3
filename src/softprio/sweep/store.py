"""The sweep's folder of runs: ``DIR/runs/<run-id>/`` holds one complete run, one failure, or nothing.

- A finished run: the files of ``softprio run`` (``trajectory.npz``, ``run.log``, figures if asked) and
  ``result.json``, written as one consistent run (a staging folder, then renames, ``result.json`` last; see
  :mod:`softprio.outputs`). Its ``result.json`` also holds ``run``: the run's id, scenario, source, overrides and
  seed.
- A failed run: ``error.txt``, its message on the first line, then the run and what else is known (a traceback),
  written atomically. A rerun tries a failed run again; when it succeeds, ``error.txt`` goes.

A run counts as finished when its ``result.json`` is complete strict JSON written by softprio for this run id, and
the folder is not marked incomplete: that is how a rerun resumes.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Literal

from softprio.outputs import INCOMPLETE_MARKER, commit, json_text, prepare_output_dir, staging, write_atomic
from softprio.sweep.spec import PlannedRun
from softprio.sweep.task import RunOutput

Status = Literal["done", "failed", "missing"]
ERROR_FILE = "error.txt"


class RunStore:
    """The run folders under ``out/runs``."""

    def __init__(self, out: Path) -> None:
        self.root = out / "runs"

    def folder(self, run_id: str) -> Path:
        return self.root / run_id

    def record(self, run_id: str) -> dict[str, Any] | None:
        """The complete record of run ``run_id``, or None."""
        folder = self.folder(run_id)
        try:
            if (folder / INCOMPLETE_MARKER).exists():
                return None
            record = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("written_by") != "softprio":
            return None
        run = record.get("run")
        return record if isinstance(run, dict) and run.get("id") == run_id else None

    def error(self, run_id: str) -> str | None:
        """The message of a failed run ``run_id``, or None."""
        try:
            text = (self.folder(run_id) / ERROR_FILE).read_text(encoding="utf-8")
        except OSError:
            return None
        return text.splitlines()[0] if text else ""

    def status(self, run_id: str) -> Status:
        if self.record(run_id) is not None:
            return "done"
        return "failed" if self.error(run_id) is not None else "missing"

    def remove_staging(self, run_ids: list[str]) -> None:
        """Staging folders left by a sweep that was killed while it wrote (SIGKILL gives no chance to clean up)."""
        for run_id in run_ids:
            for stage in self.folder(run_id).glob(".softprio-partial-*"):
                shutil.rmtree(stage, ignore_errors=True)

    def write(self, run: PlannedRun, output: RunOutput) -> None:
        """Store ``output``: the run's files then its ``result.json``, or its ``error.txt``."""
        folder = self.folder(run.run_id)
        if output.record is None:
            prepare_output_dir(folder, [ERROR_FILE])
            lines = [output.error or "failed", "", f"scenario: {run.scenario} ({run.source})",
                     f"overrides: {run.setting}", f"seed: {run.seed}", f"worker: {output.worker or 'unknown'}"]
            if output.details:
                lines += ["", output.details.rstrip()]
            write_atomic(folder / ERROR_FILE, "\n".join(lines) + "\n")
            return
        record = output.record
        files = [str(name) for name in record["files"]]
        prepare_output_dir(folder, files)
        with staging(folder) as stage:
            for name, data in output.files.items():
                (stage / name).write_bytes(data)
            (stage / "result.json").write_text(json_text(record), encoding="utf-8")
            commit(stage, folder, files)
        (folder / ERROR_FILE).unlink(missing_ok=True)
