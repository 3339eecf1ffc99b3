"""The sweep's folder of runs: ``DIR/runs/<run-id>/`` holds one complete run, one failure, or nothing.

- A finished run: the files of ``softprio run`` (``trajectory.npz``, ``run.log``, figures if asked),
  ``result.json`` and ``manifest.json``, written whole and swapped in (:mod:`softprio.outputs`). Its ``result.json``
  also holds ``run``: the run's id, scenario, source, overrides and seed.
- A failed run: ``error.txt``, its message on the first line, then the run and what else is known (a traceback),
  and ``manifest.json``, written the same way. A rerun tries a failed run again; a success replaces it.

A run counts as finished when its folder is whole (every file its manifest lists, unchanged, nothing else) and its
``result.json`` was written for this run id: that is how a rerun resumes; a folder with a deleted or changed file is
computed again.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Literal

from softprio.errors import OutputError
from softprio.outputs import json_text, prepare_container, prepare_output, remove_leftovers, staged, verify
from softprio.runs.folder import RESULT_FILE
from softprio.sweep.spec import PlannedRun
from softprio.sweep.task import RunOutput

Status = Literal["done", "failed", "missing"]
ERROR_FILE = "error.txt"
_RUN_ID = re.compile(r"[0-9a-f]{16}(\.broken-[0-9]+)?")


def run_folder_entry(name: str, what: str) -> bool:
    """The entries ``runs/`` may hold: run folders named by their run id (and ``<id>.broken-N``, see
    :func:`_quarantine`)."""
    return what == "folder" and bool(_RUN_ID.fullmatch(name))


class RunStore:
    """The run folders under ``out/runs``."""

    def __init__(self, out: Path) -> None:
        self.root = out / "runs"

    def prepare(self) -> None:
        """Create and check ``runs/`` (it holds run folders only; see :func:`softprio.outputs.prepare_container`)."""
        prepare_container(self.root, "sweep-runs", run_folder_entry)

    def folder(self, run_id: str) -> Path:
        return self.root / run_id

    def record(self, run_id: str) -> dict[str, Any] | None:
        """The complete record of run ``run_id``, or None."""
        folder = self.folder(run_id)
        try:
            verify(folder, ("run",))
            record = json.loads((folder / RESULT_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError, OutputError):
            return None
        if not isinstance(record, dict) or record.get("written_by") != "softprio":
            return None
        run = record.get("run")
        return record if isinstance(run, dict) and run.get("id") == run_id else None

    def error(self, run_id: str) -> str | None:
        """The message of a failed run ``run_id``, or None."""
        try:
            verify(self.folder(run_id), ("failed-run",))
            text = (self.folder(run_id) / ERROR_FILE).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError, OutputError):
            return None
        return text.splitlines()[0] if text else ""

    def status(self, run_id: str) -> Status:
        if self.record(run_id) is not None:
            return "done"
        return "failed" if self.error(run_id) is not None else "missing"

    def remove_staging(self, run_ids: list[str]) -> None:
        """Staging folders left by a sweep that was killed while it wrote (SIGKILL gives no chance to clean up)."""
        for run_id in run_ids:
            remove_leftovers(self.folder(run_id))

    def write(self, run: PlannedRun, output: RunOutput) -> None:
        """Store ``output``: the run's files then its ``result.json``, or its ``error.txt``."""
        folder = self.folder(run.run_id)
        try:  # a folder that is not whole (a file deleted or changed by hand) is computed again, then replaced
            verify(folder, ("run", "failed-run"))
        except OutputError:
            if folder.is_dir() and not folder.is_symlink():
                _quarantine(folder)
        if output.record is None:
            lines = [output.error or "failed", "", f"scenario: {run.scenario} ({run.source})",
                     f"overrides: {run.setting}", f"seed: {run.seed}", f"worker: {output.worker or 'unknown'}"]
            if output.details:
                lines += ["", output.details.rstrip()]
            files: dict[str, bytes] = {ERROR_FILE: ("\n".join(lines) + "\n").encode("utf-8")}
            kind = "failed-run"
        else:
            files = {**output.files, RESULT_FILE: json_text(output.record).encode("utf-8")}
            kind = "run"
        target = prepare_output(folder, kind)
        with staged(target) as stage:
            for name, data in files.items():
                (stage.path / name).write_bytes(data)
            stage.commit()


def _quarantine(folder: Path) -> None:
    """A run folder of the sweep that is no longer whole: kept, renamed ``<id>.broken-N`` beside the others (never
    deleted: it may hold a user's edits), so that the run can be stored again."""
    n = 1
    while (folder.parent / f"{folder.name}.broken-{n}").exists():
        n += 1
    folder.rename(folder.parent / f"{folder.name}.broken-{n}")
