"""Running a sweep's runs on Dask distributed, resumably.

- **The cluster.** By default an embedded ``distributed.LocalCluster`` with N worker processes of one thread each
  (N: the number of cores), started and closed here. With ``scheduler="tcp://HOST:8786"`` the runs go to an existing
  Dask cluster instead (``dask scheduler`` and ``dask worker``, or dask-jobqueue on SLURM); its workers need
  softprio installed, in the same version.
- **One task per run** (:func:`~softprio.sweep.task.execute_run`); the client writes each run's folder as its
  result comes in (:class:`~softprio.sweep.store.RunStore`), so a sweep killed with SIGKILL loses at most the runs in
  flight, and a rerun computes only the runs without a finished folder.
- **Failures.** A run that raises is stored as failed (``error.txt``) and the sweep goes on. A run whose worker
  process dies is tried again by Dask, on the embedded cluster at most ``retries`` times (an external scheduler
  follows its own ``distributed.scheduler.allowed-failures``), then stored as failed.
- **Interrupts.** SIGINT (Ctrl-C) and SIGTERM stop the sweep: a run folder being written is finished first, the
  runs in flight are cancelled, the cluster is closed, and :class:`KeyboardInterrupt` is raised.
- Dask's own log lines go to ``DIR/sweep.log``, not to the terminal.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from softprio.errors import SoftprioError, Terminated
from softprio.outputs import remove_scratch_leftovers
from softprio.sweep.spec import PlannedRun, RunOptions
from softprio.sweep.store import RunStore
from softprio.sweep.task import RunOutput, error_message, execute_run, teach_run

#: Called with each run and its output as the client has stored it.
OnRun = Callable[[PlannedRun, RunOutput], None]


class SweepError(SoftprioError):
    """A sweep cannot start: no Dask scheduler at the address given."""


@dataclass
class SweepProgress:
    """Counts of a sweep: planned runs, finished before this call, computed now, failed now."""

    total: int
    done_before: int
    to_compute: int
    computed: int = 0
    failed: list[str] = field(default_factory=list)
    workers: int = 0
    wall_seconds: float = 0.0
    #: distinct teachings computed for the runs of this call (each once, shared by the runs that teach the same)
    teachings: int = 0


class _Interrupts:
    """SIGINT and SIGTERM raise :class:`KeyboardInterrupt` in the main thread, but wait until the end of a
    ``protected()`` block (a run folder being written)."""

    def __init__(self) -> None:
        self._depth = 0
        self._pending = 0  # the signal that came during a protected block
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        from softprio.interrupts import note_signal

        note_signal(signum)
        if self._depth:
            self._pending = signum
            return
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    @contextlib.contextmanager
    def protected(self) -> Iterator[None]:
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if self._pending and not self._depth:
            signum, self._pending = self._pending, 0
            raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    @contextlib.contextmanager
    def ignored(self) -> Iterator[None]:
        """No interrupt at all (the shutdown and the summary after an interrupt)."""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        saved = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in saved.items():
                signal.signal(sig, handler)


@contextlib.contextmanager
def _dask_log(path: Path) -> Iterator[None]:
    """Dask's log records (the scheduler's, the nannies', and those of the event loop it runs on) into ``path``
    instead of the terminal."""
    loggers = [logging.getLogger(name) for name in ("distributed", "asyncio", "tornado")]
    saved = [(list(lg.handlers), lg.propagate) for lg in loggers]
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    for lg, (handlers, _) in zip(loggers, saved, strict=True):
        for h in handlers:
            lg.removeHandler(h)
        lg.addHandler(handler)
        lg.propagate = False
    try:
        yield
    finally:
        handler.close()
        for lg, (handlers, propagate) in zip(loggers, saved, strict=True):
            lg.removeHandler(handler)
            for h in handlers:
                lg.addHandler(h)
            lg.propagate = propagate


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, retries: int = 2,
                log: Path | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: of an embedded ``LocalCluster`` (``workers`` processes, one thread each; a run
    whose worker dies is tried again at most ``retries`` times; their standard error goes to ``log`` if given), or
    of the cluster at ``scheduler``."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if not re.fullmatch(r"(tcp|tls|inproc|ucx|ws|wss)://\S+", scheduler):
            raise SweepError(f"--scheduler {scheduler!r}: expected a Dask scheduler address such as "
                             "'tcp://host:8786'")
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler!r}: no Dask scheduler answers there ({exc})") from None
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    # the cluster processes' own log lines: only their errors
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    with _stderr_into(log), contextlib.ExitStack() as stack:
        cluster = stack.enter_context(LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=logging.CRITICAL, scheduler_kwargs={"allowed_failures": retries},
            preload=["softprio.sweep.worker"]))
        client = stack.enter_context(Client(cluster))
        yield client


@contextlib.contextmanager
def _stderr_into(log: Path | None) -> Iterator[None]:
    """This process's standard error (file descriptor 2) into ``log`` while the cluster lives, so that every process
    of it writes its standard error there for its whole life.

    They share the terminal's process group with the command, so a Ctrl-C reaches them too, and one that comes
    during a worker's own start-up (the interpreter's start, before any code of ours can ignore it) ends it with a
    traceback: in the sweep's log, not on the user's terminal. After an interrupt the cluster's event loop may still
    start processes while the command ends, so standard error stays on the log; the command's last line goes to
    the terminal through :func:`softprio.interrupts.keep_terminal_stderr`.
    """
    if log is None:
        yield
        return
    from softprio.interrupts import keep_terminal_stderr

    sys.stderr.flush()
    saved = os.dup(2)
    fd = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        yield
    except KeyboardInterrupt:
        keep_terminal_stderr(saved)
        raise
    except BaseException:
        _restore_stderr(saved)
        raise
    _restore_stderr(saved)


def _restore_stderr(saved: int) -> None:
    sys.stderr.flush()
    os.dup2(saved, 2)
    os.close(saved)


def _output_of(future: Any, run: PlannedRun) -> RunOutput:
    from distributed import KilledWorker

    try:
        output = future.result()
    except KilledWorker as exc:
        return RunOutput(run.run_id, None, error=f"the worker process computing this run died, each time it was "
                         f"tried ({exc.allowed_failures + 1} times); its last worker was {exc.last_worker.address}")
    except Exception as exc:
        return RunOutput(run.run_id, None, error=f"the cluster lost this run: {error_message(exc)}")
    assert isinstance(output, RunOutput)
    return output


def run_sweep(
    runs: list[PlannedRun],
    out: Path,
    options: RunOptions,
    workers: int | None = None,
    scheduler: str | None = None,
    on_start: Callable[[SweepProgress], None] | None = None,
    on_run: OnRun | None = None,
    client: Any = None,
) -> SweepProgress:
    """Compute every run of ``runs`` without a finished folder under ``out/runs`` (see the module docstring).

    ``on_start`` is called once the cluster is up (``to_compute`` 0: at once, no cluster is started); ``on_run``
    with each run as it is stored. ``client``: a ``distributed.Client`` to use (and leave open) instead of
    ``workers`` / ``scheduler``. On an interrupt, :class:`KeyboardInterrupt` is raised once the cluster is closed.
    """
    store = RunStore(out)
    store.remove_staging([r.run_id for r in runs])
    remove_scratch_leftovers()  # the scratch folders of workers killed by an earlier interrupt
    todo = [r for r in runs if store.status(r.run_id) != "done"]
    progress = SweepProgress(total=len(runs), done_before=len(runs) - len(todo), to_compute=len(todo))
    t0 = time.perf_counter()
    if not todo:
        if on_start is not None:
            on_start(progress)
        return progress
    out.mkdir(parents=True, exist_ok=True)
    with _Interrupts() as interrupts, _dask_log(out / "sweep.log"), contextlib.ExitStack() as stack:
        try:
            if client is None:
                client = stack.enter_context(dask_client(workers, scheduler, options.retries, out / "sweep.log"))
            _compute(client, todo, store, options, progress, interrupts, on_start, on_run)
        except BaseException:
            with interrupts.ignored():  # cancel the runs in flight and close the cluster, uninterrupted
                stack.close()
                gc.collect()  # what a cluster interrupted in its start left behind reports into the log, now
            raise
        finally:
            progress.wall_seconds = time.perf_counter() - t0
    return progress


def _teaching_key(run: PlannedRun) -> str | None:
    from softprio.scenarios.problem import teaching_key
    from softprio.scenarios.schema import parse_scenario

    return teaching_key(parse_scenario(run.data, source=f"{run.scenario!r} ({run.setting})", base_dir=run.base_dir))


def _teachings(client: Any, todo: list[PlannedRun]) -> tuple[dict[str, Any], list[Any]]:
    """One teaching task per distinct teaching key among ``todo`` (:func:`~softprio.sweep.task.teach_run`), handed
    to every run with that key, so a teaching is computed once however many seeds and settings share it. Returns
    (run id → its teaching's future, or None for a run that teaches nothing; the distinct futures)."""
    by_key: dict[str, Any] = {}
    shared: dict[str, Any] = {}
    for run in todo:
        key = _teaching_key(run)
        if key is not None and key not in by_key:
            by_key[key] = client.submit(teach_run, run, key=f"softprio-teach-{key}", pure=False)
        shared[run.run_id] = by_key.get(key) if key is not None else None
    return shared, list(by_key.values())


def _compute(client: Any, todo: list[PlannedRun], store: RunStore, options: RunOptions, progress: SweepProgress,
             interrupts: _Interrupts, on_start: Callable[[SweepProgress], None] | None, on_run: OnRun | None) -> None:
    from distributed import as_completed

    progress.workers = len(client.scheduler_info().get("workers", {}))
    if on_start is not None:
        on_start(progress)
    shared, teachings = _teachings(client, todo)
    progress.teachings = len(teachings)
    futures = {client.submit(execute_run, run, options, shared[run.run_id], key=f"softprio-run-{run.run_id}",
                             pure=False): run for run in todo}
    try:
        for future in as_completed(futures):
            run = futures[future]
            output = _output_of(future, run)
            with interrupts.protected():
                store.write(run, output)
            future.release()
            progress.computed += 1
            if not output.ok:
                progress.failed.append(run.run_id)
            if on_run is not None:
                on_run(run, output)
    except BaseException:
        with interrupts.ignored():
            client.cancel([*futures, *teachings], force=True)
        raise
