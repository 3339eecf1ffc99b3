"""Output folders that always hold one consistent run, and strict JSON.

A run is written into a hidden staging folder inside its output folder (``DIR/.softprio-partial-XXXX/``). Only when
every file is complete does :func:`commit` move them into ``DIR``:

1. it marks ``DIR`` incomplete (an empty ``DIR/.softprio-incomplete``);
2. it removes the files of the previous run that the new one does not write again — only names the previous
   ``result.json`` lists in ``files``, and only regular files: a file softprio did not write is never deleted;
3. it moves the new files in (``os.replace``, atomic per file), ``result.json`` last;
4. it removes the marker and the staging folder.

An interrupted run (Ctrl-C, a crash) leaves ``DIR`` as it was, apart from the staging folder, which is removed on
the way out where Python still runs; a folder that still shows ``.softprio-incomplete`` was interrupted in the
moment of the move.

JSON is strict (:func:`json_text`): NaN and ±inf are written as ``null``, so ``jq`` and ``JSON.parse`` read it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from softprio.errors import ConfigError

#: The marker of a folder in the middle of an update.
INCOMPLETE_MARKER = ".softprio-incomplete"
_STAGING_PREFIX = ".softprio-partial-"


def to_json_value(obj: Any) -> Any:
    """``obj`` with numpy values as Python ones and every non-finite float as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_json_value(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_json_value(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json_value(obj.tolist())
    if isinstance(obj, np.generic):
        return to_json_value(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def json_text(obj: Any) -> str:
    """Strict JSON of ``obj`` (see :func:`to_json_value`), indented, with a final newline."""
    return json.dumps(to_json_value(obj), indent=2, allow_nan=False) + "\n"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    try:
        mode = path.stat().st_mode & 0o777  # keep the file's permissions (mkstemp creates 0600)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def prepare_output_dir(path: str | Path, planned: Iterable[str] = ()) -> Path:
    """Create (if needed) and check an output folder before any work: writable, and no folder where a planned
    output file goes. A :class:`ConfigError` names what is wrong."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot use {str(out)!r} as output directory: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ConfigError(f"output directory {str(out)!r} is not writable")
    blocked = sorted(name for name in planned if (out / name).is_dir())
    if blocked:
        raise ConfigError(f"output directory {str(out)!r} has folders where output files go: {blocked}")
    return out


@contextlib.contextmanager
def staging(out: Path) -> Iterator[Path]:
    """A fresh hidden staging folder inside ``out``, removed when the block ends (committed or not)."""
    stage = Path(tempfile.mkdtemp(dir=out, prefix=_STAGING_PREFIX))
    try:
        yield stage
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def previous_files(out: Path, record_name: str = "result.json") -> list[str]:
    """The files the run now in ``out`` wrote (the ``files`` of its record, ``result.json`` or another, e.g.
    ``execution.json``), or [] without a readable one written by softprio."""
    try:
        record = json.loads((out / record_name).read_text(encoding="utf-8"))
        files = record.get("files", []) if record.get("written_by") == "softprio" else []
    except (OSError, ValueError, AttributeError):
        return []
    if not isinstance(files, list):
        return []
    return [f for f in files if isinstance(f, str) and f == Path(f).name and not f.startswith(".")]


def commit(stage: Path, out: Path, files: list[str], last: str = "result.json") -> None:
    """Move the run in ``stage`` into ``out`` (see the module docstring); ``files`` are the names in ``stage``."""
    marker = out / INCOMPLETE_MARKER
    marker.touch()
    for name in previous_files(out, last):  # only what the same kind of output wrote before
        if name not in files and name != last:
            target = out / name
            if target.is_file() and not target.is_symlink():
                target.unlink()
    for name in sorted(files, key=lambda n: n == last):
        os.replace(stage / name, out / name)
    marker.unlink()
