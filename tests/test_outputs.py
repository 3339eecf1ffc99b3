"""Output folders softprio owns: whole under any fault, never mixed, never a user's file deleted or overwritten.

The fault-injection tests kill a writer (SIGKILL, SIGINT) at instants spread over a rerun's commit, slowed down in
the writer's process so that every step of it (manifest, lock, check, swap, removal of the old folder) is hit; after
each the folder is byte for byte the old run or the new one, and the next command leaves no staging folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from softprio import ConfigError, outputs
from softprio.errors import OutputError
from softprio.outputs import (
    MANIFEST,
    Stage,
    prepare_container,
    prepare_output,
    remove_leftovers,
    remove_live_temporaries,
    rewrite,
    staged,
    verify,
    write_atomic,
)
from test_integrity import SMALL_TOML

FILES_OLD = {"result.json": b'{"v": "old"}\n', "trajectory.npz": b"o" * 5000, "errors.png": b"old-png"}
FILES_NEW = {"result.json": b'{"v": "new"}\n', "trajectory.npz": b"n" * 7000, "priorities.png": b"new-png",
             "report.html": b"<html>new</html>"}


def write_folder(out: Path, files: dict[str, bytes], kind: str = "run") -> dict:
    target = prepare_output(out, kind)
    with staged(target) as stage:
        for name, data in files.items():
            (stage.path / name).write_bytes(data)
        return stage.commit()


def contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".softprio-" in p.name]


# -- the rule: what a new output may replace -----------------------------------------------------------------------


def test_a_whole_folder_is_replaced_and_the_old_files_go_with_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, FILES_OLD)
    assert set(verify(out)["files"]) == set(FILES_OLD)
    write_folder(out, FILES_NEW)
    assert contents(out) == {**FILES_NEW, MANIFEST: (out / MANIFEST).read_bytes()}
    assert leftovers(tmp_path) == []
    empty = tmp_path / "empty"
    empty.mkdir()
    write_folder(empty, FILES_OLD)
    assert set(verify(empty)["files"]) == set(FILES_OLD)


@pytest.mark.parametrize("case", ["user file", "copied record", "forged names", "edited file", "subfolder",
                                  "old format", "other kind"])
def test_a_folder_softprio_cannot_prove_it_wrote_is_refused_and_untouched(tmp_path: Path, case: str) -> None:
    out = tmp_path / "out"
    if case == "user file":
        write_folder(out, FILES_OLD)
        (out / "notes.txt").write_text("mine")
    elif case == "copied record":  # a run's result.json and manifest copied beside the user's own figures
        write_folder(tmp_path / "other", FILES_OLD)
        out.mkdir()
        for name in ("result.json", MANIFEST):
            (out / name).write_bytes((tmp_path / "other" / name).read_bytes())
        (out / "errors.png").write_bytes(b"my own figure")
        (out / "report.html").write_bytes(b"my own report")
    elif case == "forged names":  # a record claiming files softprio never writes
        out.mkdir()
        (out / "thesis.docx").write_bytes(b"chapter 1")
        (out / "notes.txt").write_bytes(b"todo")
        forged = {"format": "softprio-folder", "version": 1, "kind": "run",
                  "files": {"thesis.docx": {"size": 9, "sha256": "x"}, "notes.txt": {"size": 4, "sha256": "y"}}}
        (out / MANIFEST).write_text(json.dumps(forged))
    elif case == "edited file":
        write_folder(out, FILES_OLD)
        (out / "errors.png").write_bytes(b"edited by hand")
    elif case == "subfolder":
        write_folder(out, FILES_OLD)
        (out / "data").mkdir()
        (out / "data" / "x.csv").write_text("1")
    elif case == "old format":  # written before manifests: result.json with files and written_by only
        out.mkdir()
        (out / "result.json").write_text(json.dumps({"written_by": "softprio", "files": ["result.json", "a.png"]}))
        (out / "a.png").write_bytes(b"png")
    else:
        write_folder(out, FILES_OLD, kind="execution")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(OutputError) as err:
        write_folder(out, FILES_NEW)
    assert "\n" not in str(err.value)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert leftovers(tmp_path) == []


def test_symlinks_inside_an_output_folder_are_never_followed(tmp_path: Path) -> None:
    out, outside = tmp_path / "out", tmp_path / "outside"
    outside.mkdir()
    write_folder(out, FILES_OLD)
    (out / ".softprio-incomplete").symlink_to(outside / "created")
    (out / "errors.png").unlink()
    (out / "errors.png").symlink_to(outside / "victim.png")
    (outside / "victim.png").write_bytes(b"old-png")  # the same bytes: still refused, a symlink is not a file
    with pytest.raises(OutputError, match="entries softprio did not write there"):
        write_folder(out, FILES_NEW)
    with pytest.raises(OutputError, match="entries softprio did not write there"):
        verify(out)
    assert sorted(p.name for p in outside.iterdir()) == ["victim.png"]
    assert (outside / "victim.png").read_bytes() == b"old-png"
    # a symlink named like a staging folder beside the output is not followed or removed either
    link = tmp_path / ".out.softprio-stage-evil"
    link.symlink_to(outside)
    remove_leftovers(out)
    assert link.is_symlink() and (outside / "victim.png").exists()
    # write_atomic replaces a symlink at its path, never writing through it
    write_atomic(tmp_path / "link.json", "{}")
    (tmp_path / "s.json").symlink_to(outside / "victim.png")
    write_atomic(tmp_path / "s.json", "{}")
    assert (outside / "victim.png").read_bytes() == b"old-png" and not (tmp_path / "s.json").is_symlink()


def test_readers_refuse_mixed_incomplete_and_foreign_folders(tmp_path: Path) -> None:
    old, new = tmp_path / "old", tmp_path / "new"
    write_folder(old, FILES_OLD)
    write_folder(new, FILES_NEW)
    mixed = tmp_path / "mixed"  # the old record beside the new figures: what a file-by-file move could leave
    mixed.mkdir()
    for name in ("result.json", MANIFEST):
        (mixed / name).write_bytes((old / name).read_bytes())
    for name in ("priorities.png", "report.html", "trajectory.npz"):
        (mixed / name).write_bytes((new / name).read_bytes())
    with pytest.raises(OutputError, match="is not as softprio wrote it"):
        verify(mixed)
    incomplete = tmp_path / "incomplete"
    write_folder(incomplete, FILES_OLD)
    (incomplete / "errors.png").unlink()
    with pytest.raises(OutputError, match=r"missing files: 'errors\.png'"):
        verify(incomplete)
    with pytest.raises(OutputError, match="holds a softprio 'run' folder, not a execution"):
        verify(old, ("execution",))
    manifest = json.loads((old / MANIFEST).read_text())
    (old / MANIFEST).write_text(json.dumps({**manifest, "version": 0}))
    with pytest.raises(OutputError, match="format version 0; this softprio reads version 1"):
        verify(old)


def test_bad_output_paths_are_one_clear_line(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    cases = [(5, "must be a path"), (tmp_path / "file", "it is a file, not a folder"),
             (tmp_path / "file" / "sub", "is not a folder"),
             (tmp_path / ".out.softprio-stage-abc", "is a softprio staging folder")]
    for path, message in cases:
        with pytest.raises(OutputError, match=message):
            prepare_output(path)  # type: ignore[arg-type]


def test_a_write_failure_leaves_the_folder_as_it_was(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, FILES_OLD)
    before = contents(out)
    target = prepare_output(out)
    with pytest.raises(OutputError, match=r"writing '.*out' failed: No space left on device; the folder was left"):
        with staged(target) as stage:
            (stage.path / "result.json").write_bytes(b"{}")
            raise OSError(28, "No space left on device")
    assert contents(out) == before and leftovers(tmp_path) == []


def test_an_interrupt_while_a_stage_is_made_removes_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    target = prepare_output(out)

    def interrupted(*_a: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "chmod", interrupted)  # after the folder is made, before it is locked
    with pytest.raises(KeyboardInterrupt):
        Stage(target)
    assert leftovers(tmp_path) == [] and not outputs._LIVE


def test_a_stage_whose_removal_is_cut_short_is_removed_as_the_process_ends(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    target = prepare_output(out)
    real_rmtree = outputs.shutil.rmtree

    def cut_short(path: Path, **kw: object) -> None:  # one file removed, then the interrupt
        next(Path(path).iterdir()).unlink()
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with staged(target) as stage:
            for name, data in FILES_NEW.items():
                (stage.path / name).write_bytes(data)
            monkeypatch.setattr(outputs.shutil, "rmtree", cut_short)
    monkeypatch.setattr(outputs.shutil, "rmtree", real_rmtree)
    assert leftovers(tmp_path) == [stage.path.name] and outputs._LIVE == {stage.path}
    assert remove_live_temporaries() == [stage.path.name]
    assert leftovers(tmp_path) == [] and not outputs._LIVE and not out.exists()


def test_an_interrupt_as_a_temporary_file_is_made_leaves_nothing_at_the_end(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "summary.json"
    write_atomic(target, "old")
    assert not outputs._LIVE and [p.name for p in tmp_path.iterdir()] == ["summary.json"]
    real_open = os.open

    def made_then_interrupted(path, flags, mode=0o777):  # type: ignore[no-untyped-def]
        os.close(real_open(path, flags, mode))
        raise KeyboardInterrupt  # the signal lands as the file has just been made, before write_atomic holds it

    monkeypatch.setattr(outputs.os, "open", made_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, "new")
    monkeypatch.setattr(outputs.os, "open", real_open)
    (left,) = [p for p in tmp_path.iterdir() if p.name != "summary.json"]
    assert left.name.startswith(".summary.json.") and left.name.endswith(".tmp") and outputs._LIVE == {left}
    assert remove_live_temporaries() == [left.name]
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"] and target.read_text() == "old"
    assert not outputs._LIVE


HALF_STAGED_SCRIPT = """
import os, signal, sys
from softprio import interrupts
from softprio.outputs import Stage, prepare_output
interrupts.install_handlers()
stage = Stage(prepare_output(sys.argv[1]))  # not yet in the hands of staged()
(stage.path / "result.json").write_text("{}")
print(stage.path.name, flush=True)
try:
    os.kill(os.getpid(), signal.SIGINT)
    signal.pause()
except KeyboardInterrupt as exc:
    interrupts.quiet_exit(exc)
"""


def test_an_interrupted_command_leaves_no_staging_folder_it_made(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", HALF_STAGED_SCRIPT, str(tmp_path / "out")], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 130 and proc.stderr.strip() == "interrupted", proc.stderr
    assert ".out.softprio-stage-" in proc.stdout and leftovers(tmp_path) == []


SIGINT_KEPT_SCRIPT = """
import signal
from softprio import interrupts
interrupts.install_handlers()
print(signal.getsignal(signal.SIGINT) is signal.SIG_IGN,
      signal.getsignal(signal.SIGTERM) is interrupts._raise_terminated)
"""


@pytest.mark.parametrize("ignored", [True, False])
def test_a_command_started_with_sigint_ignored_keeps_it_ignored(ignored: bool) -> None:
    # a background job of a shell (``cmd &``, ``nohup``) starts with SIGINT ignored: a Ctrl-C at the terminal is not
    # for it; SIGTERM still ends it
    def start() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN if ignored else signal.SIG_DFL)

    proc = subprocess.run([sys.executable, "-c", SIGINT_KEPT_SCRIPT], capture_output=True, text=True, timeout=60,
                          preexec_fn=start)
    assert proc.stdout.split() == [str(ignored), "True"], proc.stderr


HANGING_CLEAN_UP_SCRIPT = """
import atexit, subprocess, sys, threading
from softprio import interrupts
from softprio.outputs import Stage, prepare_output
interrupts.install_handlers()
interrupts.SHUTDOWN_LIMIT = 1.0
stage = Stage(prepare_output(sys.argv[1]))
if sys.argv[2] == "child":  # a clean-up that joins a process nothing stops (it shares our standard output)
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    print(child.pid, flush=True)
    atexit.register(child.wait)
else:  # a clean-up that waits for nothing that comes
    atexit.register(threading.Event().wait)
try:
    raise KeyboardInterrupt
except KeyboardInterrupt as exc:
    interrupts.quiet_exit(exc)
"""


@pytest.mark.parametrize("hang", ["child", "event"])
def test_a_clean_up_that_hangs_after_an_interrupt_is_cut_short(tmp_path: Path, hang: str) -> None:
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", HANGING_CLEAN_UP_SCRIPT, str(tmp_path / "out"), hang],
                          capture_output=True, text=True, timeout=60)
    took = time.monotonic() - t0
    assert proc.returncode == 130 and proc.stderr.strip() == "interrupted", proc.stderr
    assert took < 30, took  # the limit (1 s here) and a second, not the hang
    assert leftovers(tmp_path) == []  # the staging folder: removed though its exit hook never ran
    if hang == "child":
        assert not psutil.pid_exists(int(proc.stdout)) or psutil.Process(int(proc.stdout)).status() == "zombie"


def test_concurrent_commits_one_wins_the_others_fail_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "out"
    write_folder(out, FILES_OLD)
    n = 24
    barrier = threading.Barrier(n)
    outcomes: list[str] = []

    def writer(k: int) -> None:
        target = prepare_output(out)
        barrier.wait()
        try:
            with staged(target) as stage:
                for name, data in FILES_NEW.items():
                    (stage.path / name).write_bytes(data + str(k).encode())
                stage.commit()
            outcomes.append(f"won {k}")
        except OutputError as exc:
            assert "was written by another softprio process" in str(exc)
            outcomes.append("refused")
        except BaseException as exc:  # recorded, then failed below
            outcomes.append(f"{type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sum(o.startswith("won") for o in outcomes) == 1 and outcomes.count("refused") == n - 1, outcomes
    winner = int(next(o for o in outcomes if o.startswith("won")).split()[1])
    verify(out)
    assert (out / "result.json").read_bytes() == FILES_NEW["result.json"] + str(winner).encode()
    assert leftovers(tmp_path) == []


def test_rewrite_replaces_files_of_a_whole_folder_only_if_unchanged(tmp_path: Path) -> None:
    from softprio.outputs import state_of

    out = tmp_path / "out"
    write_folder(out, FILES_OLD)
    seen = state_of(out)
    rewrite(out, "run", {"errors.png": b"with a section"}, expect=seen)
    assert (out / "errors.png").read_bytes() == b"with a section" and verify(out)
    with pytest.raises(OutputError, match="changed since it was read"):
        rewrite(out, "run", {"errors.png": b"again"}, expect=seen)


def test_containers_hold_only_what_softprio_writes_there(tmp_path: Path) -> None:
    def allowed(name: str, what: str) -> bool:
        return (what, name) in (("file", "summary.json"), ("folder", "a"))

    box = prepare_container(tmp_path / "box", "reproduction", allowed)
    write_atomic(box / "summary.json", "{}")
    write_folder(box / "a", FILES_OLD)
    prepare_container(box, "reproduction", allowed)  # again: fine
    with pytest.raises(OutputError, match="is not a softprio sweep folder"):
        prepare_container(box, "sweep", allowed)
    (box / "mine.txt").write_text("x")
    with pytest.raises(OutputError, match=r"does not write: 'mine\.txt'"):
        prepare_container(box, "reproduction", allowed)
    user = tmp_path / "user"
    user.mkdir()
    (user / "summary.json").write_text("my own summary")
    with pytest.raises(OutputError, match="is not empty and is not a softprio reproduction folder"):
        prepare_container(user, "reproduction", allowed)
    assert (user / "summary.json").read_text() == "my own summary"


# -- fault injection -----------------------------------------------------------------------------------------------

_DRIVER = r"""
import sys, time, json
from pathlib import Path
import softprio.outputs as o

STEP = float(sys.argv[3])
def slow(f):
    def g(*a, **k):
        time.sleep(STEP)
        try:
            return f(*a, **k)
        finally:
            time.sleep(STEP)
    return g
for name in ("write_manifest", "_state", "_swap", "file_digest"):
    setattr(o, name, slow(getattr(o, name)))
o.shutil.rmtree = slow(o.shutil.rmtree)
o.os.rename = slow(o.os.rename)
files = json.loads(Path(sys.argv[2]).read_text())
target = o.prepare_output(sys.argv[1])
with o.staged(target) as stage:
    for name, text in files.items():
        (stage.path / name).write_text(text)
    print("commit", flush=True)
    stage.commit()
print("done", flush=True)
"""


def _commit_duration(tmp_path: Path, script: Path, files: Path, step: float) -> float:
    out = tmp_path / "probe"
    write_folder(out, FILES_OLD)
    proc = subprocess.Popen([sys.executable, str(script), str(out), str(files), str(step)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "commit"
    t0 = time.monotonic()
    assert proc.stdout.readline().strip() == "done"
    duration = time.monotonic() - t0
    proc.wait(timeout=30)
    return duration


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_a_kill_at_any_instant_of_the_commit_leaves_the_old_or_the_new_run(tmp_path: Path, sig: int) -> None:
    script = tmp_path / "driver.py"
    script.write_text(_DRIVER)
    new = {k: v.decode() for k, v in FILES_NEW.items()}
    files = tmp_path / "files.json"
    files.write_text(json.dumps(new))
    step = 0.01
    duration = _commit_duration(tmp_path, script, files, step)
    instants = [duration * k / 21 for k in range(22)]  # 22 instants from the commit's start to its end
    seen = {"old": 0, "new": 0}
    for k, delay in enumerate(instants):
        out = tmp_path / f"out{k}"
        write_folder(out, FILES_OLD)
        old = contents(out)
        proc = subprocess.Popen([sys.executable, str(script), str(out), str(files), str(step)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "commit"
        time.sleep(delay)
        proc.send_signal(sig)
        proc.communicate(timeout=30)
        now = contents(out)
        if now == old:
            seen["old"] += 1
        else:
            verify(out)  # whole, every byte as its manifest records
            assert {n: b for n, b in now.items() if n != MANIFEST} == FILES_NEW
            seen["new"] += 1
        prepare_output(out)  # the next command on the folder
        assert not [p for p in leftovers(tmp_path) if p.startswith(f".out{k}.")], leftovers(tmp_path)
    print(f"fault injection {signal.Signals(sig).name}: {seen}")
    assert seen["old"] >= 1 and seen["new"] >= 1, seen


# -- whole commands under SIGINT and SIGTERM ---------------------------------------------------------------------


def _cli_popen(args: list[str], **kw: object) -> subprocess.Popen[str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "200"}
    return subprocess.Popen([sys.executable, "-m", "softprio.launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                            **kw)  # type: ignore[call-overload]


def _group_gone(pgid: int, timeout: float = 10) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


#: Instants of the interrupt [s], counted from the moment the interpreter itself has started (a signal during
#: Python's own start-up, before any code of softprio can run, is the interpreter's: 20-40 ms on a quiet machine).
TIMINGS = (0.05, 0.15, 0.3, 0.5, 0.8, 1.2, 1.8, 2.5, 3.5, 5.0)


def _interpreter_start() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


def _interrupt_at_timings(tmp_path: Path, make_args, check=None) -> None:  # type: ignore[no-untyped-def]
    start = _interpreter_start()
    for sig, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        for k, timing in enumerate(TIMINGS):
            delay = start + timing
            where = tmp_path / f"{sig.name}-{k}"
            where.mkdir()
            proc = _cli_popen(make_args(where))
            time.sleep(delay)
            os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
            try:
                stdout, stderr = proc.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.communicate()
                raise AssertionError(f"{sig.name} at {delay:.2f} s: the command did not end within 120 s") from None
            assert proc.returncode in (status, 0, 1), (sig.name, delay, proc.returncode, stderr)
            assert "Traceback" not in stdout + stderr, (sig.name, delay, stderr)
            if proc.returncode == status:
                assert stderr.strip().splitlines()[-1] in ("interrupted", "terminated"), stderr
            assert _group_gone(proc.pid), f"processes left after {sig.name} at {delay} s"
            assert not list(where.rglob(".*.softprio-stage-*")), (sig.name, delay)
            if check is not None:
                check(where, proc.returncode == status)


REDELIVER_SCRIPT = """
import os, signal, sys, time
from softprio import interrupts
interrupts.install_handlers()
def slow_default_hook(unraisable):  # a signal comes while the hook runs
    os.kill(os.getpid(), signal.{sig})
    time.sleep(0.05)
interrupts._default_unraisable = slow_default_hook
class Failing:
    def __del__(self):
        raise ValueError("from a finalizer")
Failing()
try:
    time.sleep(5)
    print("lost")
except KeyboardInterrupt as exc:
    print("raised", type(exc).__name__)
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_inside_the_unraisable_hook_is_held_back_and_raised_after_it(sig: str) -> None:
    proc = subprocess.run([sys.executable, "-c", REDELIVER_SCRIPT.format(sig=sig)], capture_output=True, text=True,
                          timeout=60)
    name = "Terminated" if sig == "SIGTERM" else "KeyboardInterrupt"
    assert proc.stdout.strip() == f"raised {name}", (proc.stdout, proc.stderr)
    assert "Exception ignored" not in proc.stderr, proc.stderr


SMALL_RUN = SMALL_TOML.format(name="small", evals=400)  # a two-task NAO reaching scenario, a few seconds


def test_run_under_sigint_and_sigterm(tmp_path: Path) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(SMALL_RUN)

    def check(where: Path, interrupted: bool) -> None:
        out = where / "out"
        if out.exists():
            verify(out)  # a run that got to its commit is whole
        else:
            assert interrupted

    _interrupt_at_timings(tmp_path, lambda w: ["run", str(toml), "--out", str(w / "out"), "--quiet"], check)


def test_reproduce_under_sigint_and_sigterm(tmp_path: Path) -> None:
    def check(where: Path, interrupted: bool) -> None:
        summary = where / "out" / "summary.json"
        if summary.exists():
            data = json.loads(summary.read_text())
            assert data["partial"] is interrupted
        for folder in (where / "out").glob("*"):
            if folder.is_dir():
                verify(folder)

    _interrupt_at_timings(tmp_path, lambda w: ["reproduce", "--out", str(w / "out"), "--jobs", "2", "--max-evals",
                                               "100", "--no-figures", "--quiet"], check)


def test_a_usage_error_is_one_line(tmp_path: Path) -> None:
    proc = _cli_popen(["run", "--bogus"])
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2 and stderr.count("\n") == 1 and stderr.startswith("error: No such option: --bogus")


def test_a_config_error_from_a_rerun_is_one_line_and_exit_2(tmp_path: Path) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(SMALL_RUN.replace("max_evals = 400", "max_evals = 20"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.html").write_text("my own report")
    proc = _cli_popen(["run", str(toml), "--out", str(out), "--quiet"])
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "has no manifest.json" in stderr and "it holds 'report.html'" in stderr
    assert (out / "report.html").read_text() == "my own report"
    assert isinstance(OutputError("x"), ConfigError)


def test_execute_under_sigint_and_sigterm(tmp_path: Path) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(SMALL_RUN.replace("max_evals = 400", "max_evals = 30"))
    run = tmp_path / "run"
    proc = _cli_popen(["run", str(toml), "--out", str(run), "--quiet", "--no-figures"])
    proc.communicate(timeout=300)
    assert proc.returncode == 0
    before = contents(run)

    def check(where: Path, interrupted: bool) -> None:
        if (where / "out").exists():
            verify(where / "out", ("execution",))
        verify(run)  # the run folder is never left broken, whatever the instant
        assert contents(run) == before  # (no report.html in it to gain a section)

    _interrupt_at_timings(tmp_path, lambda w: ["execute", str(run), "--out", str(w / "out"), "--quiet",
                                               "--push", "left_hand:2@0.1+0.1"], check)


def test_sweep_under_sigint_and_sigterm(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scenarios = ["nao-ttc-left"]\nseeds = "0:6"\n[grid]\n"optimizer.max_evals" = [40]\n')

    def check(where: Path, interrupted: bool) -> None:
        out = where / "out"
        summary = out / "sweep.json"
        if summary.exists():  # partial exactly when runs are missing (an interrupt may come after the last one)
            data = json.loads(summary.read_text())
            assert data["partial"] is (data["missing"] > 0) and (interrupted or not data["partial"])
        for folder in (out / "runs").glob("*") if (out / "runs").is_dir() else []:
            if folder.is_dir() and not folder.name.startswith("."):
                verify(folder, ("run", "failed-run"))

    _interrupt_at_timings(tmp_path, lambda w: ["sweep", str(sweep), "--out", str(w / "out"), "--workers", "2",
                                               "--quiet"], check)


# -- found by a hostile trial ------------------------------------------------------------------------------------


def test_an_output_inside_a_folder_softprio_owns_is_refused(tmp_path: Path) -> None:
    run = tmp_path / "run"
    write_folder(run, FILES_OLD)
    for inner in (run / "sub", run / "a" / "b"):
        with pytest.raises(OutputError, match=r"is inside the softprio 'run' folder"):
            prepare_output(inner)
        with pytest.raises(OutputError, match=r"is inside the softprio 'run' folder"):
            prepare_container(inner, "sweep", lambda n, w: True)
    verify(run)  # nothing was created in it


def test_the_new_folder_keeps_the_old_ones_mode_and_never_replaces_the_working_folder(tmp_path: Path) -> None:
    out = tmp_path / "shared"
    out.mkdir()
    os.chmod(out, 0o2775)
    write_folder(out, FILES_OLD)
    assert stat_mode(out) == 0o2775
    fresh = tmp_path / "fresh"
    write_folder(fresh, FILES_OLD)
    umask = os.umask(0)
    os.umask(umask)
    assert stat_mode(fresh) == 0o777 & ~umask
    cwd = os.getcwd()
    try:
        os.chdir(out)
        with pytest.raises(OutputError, match="it is \\(or holds\\) the current folder"):
            prepare_output(".")
        with pytest.raises(OutputError, match="it is \\(or holds\\) the current folder"):
            prepare_output(tmp_path)
    finally:
        os.chdir(cwd)


def stat_mode(path: Path) -> int:
    return path.stat().st_mode & 0o7777


def test_symlink_loops_and_unreadable_files_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import softprio.outputs as outputs

    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    with pytest.raises(OutputError, match="cannot use"):
        prepare_output(loop)
    with pytest.raises(OutputError, match="a symlink that leads to no folder"):
        prepare_container(loop, "sweep", lambda n, w: True)
    run = tmp_path / "run"
    write_folder(run, FILES_OLD)

    def denied(path: Path) -> tuple[int, str]:
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(outputs, "file_digest", denied)
    with pytest.raises(OutputError, match="files that cannot be read"):
        verify(run)


def test_a_container_ignores_a_half_written_marker_of_another_command(tmp_path: Path) -> None:
    box = tmp_path / "box"
    box.mkdir()
    (box / ".softprio-container.json.x1y2.tmp").write_text("{")  # another command writing its marker right now
    prepare_container(box, "sweep", lambda n, w: False)


def test_an_interrupted_reproduction_keeps_summarising_the_folders_it_did_not_redo(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from softprio.runs import reproduce as runner

    names = ["nao-ttc-left", "nao-ttc-right"]
    runner.reproduce(tmp_path, names=names, jobs=1, max_evals=10, figures=False)
    real = runner._run_named

    def interrupted_second(name: str, *args: object, **kw: object) -> dict:
        if name == names[1]:
            raise KeyboardInterrupt
        return real(name, *args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "_run_named", interrupted_second)
    with pytest.raises(KeyboardInterrupt):
        runner.reproduce(tmp_path, names=names, jobs=1, max_evals=10, figures=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    # the second scenario and both thesis-setting runs (they come after it) are the earlier call's
    assert summary["partial"] is True and summary["missing"] == []
    assert summary["earlier"] == [names[1], *(f"thesis-{n}" for n in names)]
    assert [r["scenario"] for r in summary["scenarios"]] == names
    assert "from an earlier call: nao-ttc-right" in (tmp_path / "summary.md").read_text()
