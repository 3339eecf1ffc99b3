"""Output folders softprio owns: written whole and swapped in, recorded file by file, never mixed, never foreign.

**The rule.** A folder softprio writes (a run, an execution, a sweep's run) is built complete in a hidden sibling
staging folder, ``PARENT/.NAME.softprio-stage-XXXX/``, and then takes the place of ``PARENT/NAME`` by directory
renames (an atomic exchange where the system has one, ``renameat2(RENAME_EXCHANGE)`` on Linux). At every instant
``NAME`` is the old complete folder or the new complete one; nothing is moved into a live folder file by file.

Each such folder holds ``manifest.json``: the format (:data:`FORMAT`, :data:`FORMAT_VERSION`), its kind (``run``,
``execution``, ``failed-run``) and every file with its size and SHA-256. A new output may take the place of

- nothing (the folder does not exist yet), or an empty folder;
- a folder of a kind it may replace whose files are exactly those its manifest lists, unchanged, with names
  softprio writes.

Anything else (a user's file, a changed or missing file, a symlink, a subfolder, a folder written by an older
format) is refused with one line naming the entries, before any work: softprio never deletes or overwrites a file it
cannot prove it wrote, and a copied or edited record proves nothing, since its hashes must match the files.

Readers (:func:`verify`) check the same before they trust a folder: a missing, extra or changed file, a symlink, or
another format version is one clear :class:`~softprio.errors.OutputError`.

Concurrent writers of one folder: the commit holds an exclusive lock on the parent folder and checks that the
folder is still what it was when the writer started; the first commit wins, the others fail cleanly and the folder
stays whole. A staging folder is locked by its writer for its whole life, so a later command removes the ones whose
writer died (SIGKILL) and never one in use.

*Containers* (a reproduction's folder, a sweep's folder and its ``runs/``) hold named files written one at a time
(:func:`write_atomic`) beside such folders; :func:`prepare_container` refuses a container that holds anything else.

JSON is strict (:func:`json_text`): NaN and ±inf are written as ``null``, so ``jq`` and ``JSON.parse`` read it.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import stat
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from softprio.errors import OutputError

#: The record of a folder's files, written last into every folder softprio owns.
MANIFEST = "manifest.json"
#: The format's name and version in every manifest; a folder of another version is refused by readers.
FORMAT = "softprio-folder"
FORMAT_VERSION = 1
_STAGE = ".softprio-stage-"
_OLD = ".softprio-old-"
#: File names softprio writes into the folders it owns (a manifest naming anything else is not softprio's).
_OWN_NAME = re.compile(r"[a-z0-9][a-z0-9_.-]*\.(json|npz|log|html|png|gif|txt)")
#: Which kinds of folder a new one of each kind may replace.
REPLACES = {"run": ("run",), "execution": ("execution",), "failed-run": ("run", "failed-run")}
_CONTAINER = ".softprio-container.json"


# -- strict JSON -------------------------------------------------------------------------------------------------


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


# -- single files ------------------------------------------------------------------------------------------------


def write_atomic(path: Path, text: str | bytes) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename (a symlink at ``path`` is
    replaced, never followed). A full disk or another write failure is an :class:`OutputError`."""
    try:
        mode = path.lstat().st_mode & 0o777  # keep the file's permissions (the temporary file is made 0600)
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    try:  # a temporary file recorded before it exists (an interrupt at any instant leaves nothing: _claim)
        tmp, fd = _claim(lambda: path.parent / f".{path.name}.{secrets.token_hex(8)}.tmp",
                         lambda name: os.open(name, flags, 0o600))
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(text.encode("utf-8") if isinstance(text, str) else text)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}") from None
        raise
    finally:
        _forget_if_gone(tmp)


def file_digest(path: Path) -> tuple[int, str]:
    """(size [bytes], SHA-256 hex) of the regular file ``path``, read without following a symlink."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    with os.fdopen(fd, "rb") as fh:
        digest = hashlib.file_digest(fh, "sha256")
        size = os.fstat(fh.fileno()).st_size
    return size, digest.hexdigest()


# -- manifests and verification ----------------------------------------------------------------------------------


def _entries(folder: Path) -> dict[str, str]:
    """Every entry of ``folder`` with what it is: "file", "symlink", "folder" or "other" (nothing followed)."""
    out: dict[str, str] = {}
    with os.scandir(folder) as it:
        for entry in it:
            mode = entry.stat(follow_symlinks=False).st_mode
            out[entry.name] = ("symlink" if stat.S_ISLNK(mode) else "file" if stat.S_ISREG(mode)
                               else "folder" if stat.S_ISDIR(mode) else "other")
    return out


def write_manifest(folder: Path, kind: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Record every file of ``folder`` (sizes and hashes) in ``folder/manifest.json``; returns the manifest."""
    entries = _entries(folder)
    odd = sorted(n for n, what in entries.items() if what != "file" or not _OWN_NAME.fullmatch(n))
    if odd:
        raise OutputError(f"internal: {str(folder)!r} holds entries an output folder may not hold: {odd}")
    files = {}
    for name in sorted(entries):
        if name != MANIFEST:
            size, sha = file_digest(folder / name)
            files[name] = {"size": size, "sha256": sha}
    manifest = {"format": FORMAT, "version": FORMAT_VERSION, "kind": kind, "files": files, **(extra or {})}
    (folder / MANIFEST).write_text(json_text(manifest), encoding="utf-8")
    return manifest


def _names(items: Iterable[str], limit: int = 6) -> str:
    items = sorted(items)
    shown = ", ".join(repr(n) for n in items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def _problems(folder: Path) -> tuple[dict[str, Any] | None, str | None]:
    """The manifest of ``folder`` and None, or None and one line on why the folder is not a whole softprio folder."""
    entries = _entries(folder)
    if entries.get(MANIFEST) != "file":
        return None, (f"has no manifest.json, so softprio did not write it (or wrote it before manifests): it holds "
                      f"{_names(entries)}")
    try:
        manifest = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except OSError as exc:
        return None, f"has a manifest.json that cannot be read ({exc.strerror or exc})"
    except (UnicodeDecodeError, ValueError):
        return None, "has a manifest.json that is not readable JSON"
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None, "has a manifest.json that is not softprio's"
    if manifest.get("version") != FORMAT_VERSION:
        return None, (f"was written in format version {manifest.get('version')!r}; this softprio reads version "
                      f"{FORMAT_VERSION}: run it again with this version")
    files = manifest.get("files")
    if (not isinstance(files, dict) or not all(isinstance(v, dict) for v in files.values())
            or not all(isinstance(n, str) and _OWN_NAME.fullmatch(n) for n in files)):
        return None, "has a manifest.json whose file list is not softprio's"
    foreign = [n for n, what in entries.items() if n != MANIFEST and (n not in files or what != "file")]
    missing = [n for n in files if n not in entries]
    changed, unreadable = [], []
    for name, want in files.items():
        if entries.get(name) == "file":
            try:
                size, sha = file_digest(folder / name)
            except OSError:
                unreadable.append(name)
                continue
            if size != want.get("size") or sha != want.get("sha256"):
                changed.append(name)
    parts = []
    if foreign:
        parts.append(f"entries softprio did not write there: {_names(foreign)}")
    if missing:
        parts.append(f"missing files: {_names(missing)}")
    if changed:
        parts.append(f"files changed since softprio wrote them: {_names(changed)}")
    if unreadable:
        parts.append(f"files that cannot be read: {_names(unreadable)}")
    if parts:
        return None, "is not as softprio wrote it: " + "; ".join(parts)
    return manifest, None


def verify(folder: str | Path, kinds: tuple[str, ...] = ("run",), what: str = "run folder") -> dict[str, Any]:
    """The manifest of the whole, unchanged softprio folder ``folder`` of one of ``kinds``; an
    :class:`OutputError` (one line) if it is missing, incomplete, mixed, changed, foreign or of another version."""
    path = Path(folder)
    where = f"{what} {str(path)!r}"
    try:
        if not path.is_dir():
            raise OutputError(f"{where} does not exist or is not a folder")
        manifest, why = _problems(path)
    except OSError as exc:
        raise OutputError(f"{where} cannot be read: {exc.strerror or exc}") from None
    if manifest is None:
        raise OutputError(f"{where} {why}")
    if manifest.get("kind") not in kinds:
        raise OutputError(f"{where} holds a softprio {manifest.get('kind')!r} folder, not a {' or '.join(kinds)}")
    return manifest


# -- writing a folder --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Target:
    """An output folder checked for a new output of ``kind``; ``state`` is what it held then (None: nothing)."""

    path: Path
    kind: str
    state: str | None


def _state(path: Path, kind: str) -> str | None:
    """What ``path`` holds, as a token (None: nothing; "": an empty folder; else the manifest's hash), or an
    :class:`OutputError` if a new ``kind`` output may not take its place."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(f"cannot use {str(path)!r} as output folder: {exc.strerror or exc}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise OutputError(f"cannot use {str(path)!r} as output folder: it is a file, not a folder")
    try:
        if not _entries(path):
            return ""
        manifest, why = _problems(path)
    except OSError as exc:
        raise OutputError(f"cannot use {str(path)!r} as output folder: {exc.strerror or exc}") from None
    if manifest is None:
        raise OutputError(f"output folder {str(path)!r} {why}; softprio only replaces a folder it wrote, unchanged: "
                          "choose a new or empty folder, or remove those entries")
    if manifest.get("kind") not in REPLACES.get(kind, (kind,)):
        article = "an" if kind[0] in "aeiou" else "a"
        raise OutputError(f"output folder {str(path)!r} holds a softprio {manifest.get('kind')!r} folder; {article} "
                          f"{kind} goes in a folder of its own")
    return state_of(path)


def prepare_output(path: str | Path, kind: str = "run") -> Target:
    """Check an output folder before any work (see the module docstring) and clean the staging folders that dead
    writers left beside it. The folder itself is created only by the commit; its parent is created now."""
    if not isinstance(path, str | os.PathLike):
        raise OutputError(f"an output folder must be a path, got {path!r}")
    out = Path(path)
    try:
        if out.is_symlink() and out.resolve().is_dir():  # the user's own link to a folder: the folder is the target
            out = out.resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise OutputError(f"cannot use {str(path)!r} as output folder: {exc}") from None
    out = Path(os.path.abspath(out))
    if out.name in ("", ".", "..") or out == out.parent:
        raise OutputError(f"cannot use {str(path)!r} as output folder: give a folder that softprio can write whole")
    if out.name.startswith(".") and (_STAGE in out.name or _OLD in out.name):
        raise OutputError(f"{str(path)!r} is a softprio staging folder, not an output folder")
    _check_not_inside_owned(out, path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"cannot use {str(path)!r} as output folder: {str(out.parent)!r} is not a folder") from None
    except OSError as exc:
        raise OutputError(f"cannot use {str(path)!r} as output folder: {exc.strerror or exc}") from None
    if not out.parent.is_dir():
        raise OutputError(f"cannot use {str(path)!r} as output folder: {str(out.parent)!r} is not a folder")
    if not os.access(out.parent, os.W_OK | os.X_OK):
        raise OutputError(f"cannot use {str(path)!r} as output folder: its parent {str(out.parent)!r} is not "
                          "writable (softprio writes a new folder beside it and swaps it in)")
    cwd = Path(os.path.abspath(os.getcwd()))
    if out == cwd or out in cwd.parents:
        raise OutputError(f"cannot use {str(path)!r} as output folder: it is (or holds) the current folder, which the "
                          "new folder replaces whole; give a folder outside it")
    state = _state(out, kind)
    if state is not None and not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(path)!r} is not writable")
    remove_leftovers(out)
    return Target(out, kind, state)


def _check_not_inside_owned(out: Path, given: str | os.PathLike[str]) -> None:
    """Refuse an output inside a folder softprio owns as a whole (it would no longer be as softprio wrote it)."""
    for parent in out.parents:
        try:
            if not (parent / MANIFEST).is_file():
                continue
            data = json.loads((parent / MANIFEST).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError):
            continue
        if isinstance(data, dict) and data.get("format") == FORMAT:
            raise OutputError(f"cannot use {str(given)!r} as output folder: it is inside the softprio "
                              f"{data.get('kind')!r} folder {str(parent)!r}, which would then no longer be as "
                              "softprio wrote it; give a folder outside it")


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def remove_leftovers(out: Path) -> list[str]:
    """Remove the staging folders of ``out`` whose writers are gone (their lock is free); returns their names."""
    removed: list[str] = []
    try:
        candidates = list(out.parent.glob(f".{glob_escape(out.name)}{_STAGE}*"))
        candidates += list(out.parent.glob(f".{glob_escape(out.name)}{_OLD}*"))
    except OSError:
        return removed
    for cand in candidates:
        if not cand.is_symlink() and cand.is_dir() and _remove_if_unlocked(cand, cand, os.O_RDONLY | os.O_DIRECTORY):
            removed.append(cand.name)
    return removed


def _remove_if_unlocked(folder: Path, lock: Path, flags: int) -> bool:
    """Remove ``folder`` if its writer's lock on ``lock`` is free (the writer is gone); whether it was removed.
    ``lock`` is opened with ``flags`` and never followed through a symlink; a missing one raises FileNotFoundError."""
    try:
        fd = os.open(lock, flags | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        if lock != folder:
            raise
        return False
    except OSError:
        return False
    try:
        if not _try_lock(fd):
            return False
        shutil.rmtree(folder, ignore_errors=True)
        return True
    finally:
        os.close(fd)


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters quoted."""
    return re.sub(r"([*?\[])", r"[\1]", name)


class Stage:
    """A staging folder beside a target, locked for its writer's life (see :func:`staged`).

    Its path is recorded in this process's list of live staging folders *before* the folder is made, and taken off
    only once it is removed, so an interrupt at any instant (before :func:`staged` takes charge of it, or halfway
    through its removal) leaves a path that :func:`remove_live_temporaries` removes as the process ends."""

    def __init__(self, target: Target) -> None:
        self.target = target
        self._fd = -1
        out = target.path
        self.path, _ = _claim(lambda: out.parent / f".{out.name}{_STAGE}{secrets.token_hex(8)}",
                              lambda path: os.mkdir(path, 0o700))
        try:
            try:  # the new folder keeps the old one's mode (0700 while it is written), or gets the umask's default
                mode = stat.S_IMODE(target.path.stat().st_mode)
            except OSError:
                umask = os.umask(0)
                os.umask(umask)
                mode = 0o777 & ~umask
            os.chmod(self.path, mode)
            self._fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
            fcntl.flock(self._fd, fcntl.LOCK_EX)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Remove the staging folder: the new files (not committed), the old folder (committed by an exchange) or
        nothing (committed into a place that was empty)."""
        shutil.rmtree(self.path, ignore_errors=True)
        _forget_if_gone(self.path)
        if self._fd >= 0:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = -1

    def commit(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Record the staged files in the manifest and swap the folder in; returns the manifest."""
        manifest = write_manifest(self.path, self.target.kind, extra)
        out = self.target.path
        parent_fd = os.open(out.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(parent_fd, fcntl.LOCK_EX)
            try:
                now = _state(out, self.target.kind)
            except OutputError as exc:
                raise OutputError(f"{exc} (it changed while this {self.target.kind} was computing; nothing was "
                                  "written)") from None
            if now != self.target.state:
                raise OutputError(f"output folder {str(out)!r} was written by another softprio process while this "
                                  f"{self.target.kind} was computing; this one was not written")
            if now is None:
                os.rename(self.path, out)
            else:
                _swap(self.path, out)  # the old folder is now at self.path; close() removes it
        finally:
            os.close(parent_fd)
        return manifest


#: The staging folders and temporary files this process made and has not yet removed (see :func:`_claim`).
_LIVE: set[Path] = set()
_T = TypeVar("_T")


def _claim(name: Callable[[], Path], make: Callable[[Path], _T]) -> tuple[Path, _T]:
    """Make a new folder or file with ``make(path)`` at a fresh ``path = name()`` (``make`` raises FileExistsError
    where the name is taken: another is tried); returns (path, what ``make`` returned).

    The path is recorded in :data:`_LIVE` before it exists, and stays there while it exists: the caller takes it off
    once the path is gone. So an interrupt at any instant — inside ``make`` after the folder or file was made,
    before the caller's own ``try``, halfway through its removal — leaves a recorded path, which
    :func:`remove_live_temporaries` removes as the process ends."""
    for _ in range(100):
        path = name()
        _LIVE.add(path)
        try:
            made = make(path)
        except FileExistsError:
            _LIVE.discard(path)
            continue
        except BaseException:
            if not os.path.lexists(path):  # else made before the interrupt: ours, removed as the process ends
                _LIVE.discard(path)
            raise
        return path, made
    raise FileExistsError(errno.EEXIST, "no free name for a temporary folder or file", str(name().parent))


def _forget_if_gone(path: Path) -> None:
    if not os.path.lexists(path):
        _LIVE.discard(path)


def remove_live_temporaries() -> list[str]:
    """Remove the staging folders and temporary files this process made and has not removed (an interrupt came
    before their writer took charge of them, or cut their removal short); returns their names. Run as the process
    ends (``atexit``; :func:`softprio.interrupts.quiet_exit` runs it with the signals ignored, so a second interrupt
    cannot cut it)."""
    removed = []
    for path in sorted(_LIVE.copy()):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                path.unlink()
        if not os.path.lexists(path):
            _LIVE.discard(path)
            removed.append(path.name)
    return removed


atexit.register(remove_live_temporaries)


def _exchange(a: Path, b: Path) -> bool:
    """Swap the names ``a`` and ``b`` atomically (Linux ``renameat2``); False where the system cannot."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _swap(stage: Path, out: Path) -> None:
    """Put the folder at ``stage`` in the place of ``out``, leaving the old one at ``stage``."""
    if _exchange(stage, out):
        return
    # No atomic exchange: two renames. Between them ``out`` is absent; the old folder waits under a staging name.
    old = out.parent / f".{out.name}{_OLD}{secrets.token_hex(4)}"
    os.rename(out, old)
    try:
        os.rename(stage, out)
    except BaseException:
        os.rename(old, out)
        raise
    os.rename(old, stage)


@contextlib.contextmanager
def staged(target: Target) -> Iterator[Stage]:
    """A fresh staging folder for ``target``; call ``stage.commit()`` when every file is in it. Whatever happens,
    the staging folder is gone when the block ends. A write failure (a full disk) is an :class:`OutputError` and
    leaves the target as it was."""
    try:
        stage = Stage(target)
    except OSError as exc:
        raise OutputError(f"cannot write into {str(target.path.parent)!r}: {exc.strerror or exc}") from None
    try:
        yield stage
    except OSError as exc:
        raise OutputError(f"writing {str(target.path)!r} failed: {exc.strerror or exc}; the folder was left as it "
                          "was") from None
    finally:
        stage.close()


def state_of(folder: str | Path) -> str:
    """A token of what the softprio folder ``folder`` holds now (the hash of its manifest, which holds the hashes of
    its files): equal tokens, equal folders."""
    return hashlib.sha256((Path(folder) / MANIFEST).read_bytes()).hexdigest()


def rewrite(folder: str | Path, kind: str, replace: dict[str, str | bytes], expect: str | None = None
            ) -> dict[str, Any]:
    """Replace some files of the whole softprio folder ``folder`` (e.g. a section added to a run's report.html) by
    writing the updated folder beside it and swapping it in; returns the new manifest. ``expect``: the folder's
    :func:`state_of` when the caller read it; an :class:`OutputError` if it has changed since."""
    manifest = verify(folder, (kind,))
    target = prepare_output(folder, kind)
    if expect is not None and target.state != expect:
        raise OutputError(f"{str(folder)!r} changed since it was read (another run was written there)")
    with staged(target) as stage:
        for name in manifest["files"]:
            if name not in replace:
                shutil.copy2(target.path / name, stage.path / name, follow_symlinks=False)
        for name, data in replace.items():
            (stage.path / name).write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        extra = {k: v for k, v in manifest.items() if k not in ("format", "version", "kind", "files")}
        return stage.commit(extra)


# -- scratch folders ---------------------------------------------------------------------------------------------

SCRATCH_PREFIX = "softprio-scratch-"
_SCRATCH_LOCK = ".softprio-scratch.lock"


@contextlib.contextmanager
def scratch_folder() -> Iterator[Path]:
    """A temporary folder (in the system's temporary folder), locked while in use and removed at the end; one that
    a killed process left is removed by :func:`remove_scratch_leftovers`."""
    path = Path(tempfile.mkdtemp(prefix=SCRATCH_PREFIX))
    # the lock is a file inside, not the folder itself: a commit into the folder locks the folder (its parent)
    fd = os.open(path / _SCRATCH_LOCK, os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)
        os.close(fd)


def remove_scratch_leftovers() -> int:
    """Remove the scratch folders whose process is gone (their lock is free); returns how many."""
    removed = 0
    for cand in Path(tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}*"):
        if cand.is_symlink() or not cand.is_dir():
            continue
        try:
            removed += _remove_if_unlocked(cand, cand / _SCRATCH_LOCK, os.O_RDWR)
        except FileNotFoundError:  # no lock: killed before it made one, unless it is being made right now
            try:
                young = time.time() - cand.stat().st_mtime < 60
            except OSError:
                continue
            if not young:
                shutil.rmtree(cand, ignore_errors=True)
                removed += 1
    return removed


# -- containers --------------------------------------------------------------------------------------------------


def prepare_container(path: str | Path, kind: str, allowed: Callable[[str, str], bool]) -> Path:
    """Create (if needed) and check a folder that holds softprio's files and folders one by one (a reproduction, a
    sweep). ``allowed(name, what)`` says which entries it may hold ("file" or "folder"). A folder that holds
    anything else, or that is not empty and was not made by softprio as a ``kind`` container, is refused."""
    if not isinstance(path, str | os.PathLike):
        raise OutputError(f"an output folder must be a path, got {path!r}")
    out = Path(path)
    _check_not_inside_owned(Path(os.path.abspath(out)), path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        what = "a symlink that leads to no folder" if out.is_symlink() else "a file, not a folder"
        raise OutputError(f"cannot use {str(path)!r} as output folder: it is {what}") from None
    except OSError as exc:
        raise OutputError(f"cannot use {str(path)!r} as output folder: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(path)!r} is not writable")
    entries = {n: what for n, what in _entries(out).items() if not _is_leftover(n)}
    marker = entries.pop(_CONTAINER, None)
    mine = marker == "file" and _container_kind(out) == kind
    if entries and not mine:
        raise OutputError(f"output folder {str(path)!r} is not empty and is not a softprio {kind} folder (it holds "
                          f"{_names(entries)}): choose a new or empty folder")
    foreign = [n for n, what in entries.items() if not (allowed(n, what) or _is_leftover(n))]
    if foreign:
        raise OutputError(f"output folder {str(path)!r} holds entries a softprio {kind} does not write: "
                          f"{_names(foreign)}; choose a new or empty folder, or remove them")
    if marker is None:
        write_atomic(out / _CONTAINER, json_text({"format": FORMAT, "version": FORMAT_VERSION, "kind": kind}))
    return out


def _container_kind(out: Path) -> str | None:
    try:
        data = json.loads((out / _CONTAINER).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data.get("kind") if isinstance(data, dict) and data.get("format") == FORMAT else None


def _is_leftover(name: str) -> bool:
    return name.startswith(".") and (_STAGE in name or _OLD in name or name.endswith(".tmp"))

