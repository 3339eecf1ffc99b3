"""How a softprio command ends after SIGINT or SIGTERM: the process's signal handlers and its exit.

SIGINT (Ctrl-C) and SIGTERM are caught from the first instant of the process (:mod:`softprio.launch`, the console
script, installs these handlers before the command line's imports, numpy, typer, ..., start): an interrupt at any
time ends with one line and a documented exit status, 130 after SIGINT and 143 after SIGTERM, never a traceback.
Inside the commands SIGTERM raises :class:`~softprio.errors.Terminated`, a KeyboardInterrupt, so that every
interrupt path (stopped workers, partial summaries, removed staging folders) serves both signals.

The shutdown after an interrupt is bounded: if the libraries' clean-up (a Dask cluster closed while it was still
starting, which can wait on a worker process that nothing stops) still runs after :data:`SHUTDOWN_LIMIT` seconds,
the process kills what it started, removes its temporary files and ends with its status all the same.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType
from typing import Any

from softprio.errors import Terminated

#: Exit statuses after an interrupt (the shell's 128 + signal number).
EXIT_SIGINT = 130
EXIT_SIGTERM = 143

#: Seconds the clean-up after an interrupt may take before :func:`quiet_exit` ends the process by force (a cluster's
#: own close waits at most 10 s).
SHUTDOWN_LIMIT = 20.0


_terminal_stderr: list[int] = []  # a file descriptor of the terminal's standard error, when fd 2 went elsewhere
_received: list[int] = []  # the signals that came, first first (a library may turn Terminated into another error)


def keep_terminal_stderr(fd: int) -> None:
    """``fd`` is the terminal's standard error, while file descriptor 2 now goes to a log (a sweep's cluster,
    interrupted): the command's last line goes to ``fd``."""
    _terminal_stderr.append(fd)


def note_signal(signum: int) -> None:
    """Record that ``signum`` came (for handlers of the commands' own, e.g. a sweep's): the exit status follows it."""
    _received.append(signum)


_deferred: list[int] = []  # signals that came while :func:`_redeliver` ran, sent again when it ends


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    if _in_redeliver(frame):
        _deferred.append(signum)
        return
    raise Terminated


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    if _in_redeliver(frame):
        _deferred.append(signum)
        return
    raise KeyboardInterrupt


def _in_redeliver(frame: FrameType | None) -> bool:
    """Whether the signal came while :func:`_redeliver` (or code it called) ran: an exception raised there would be
    printed as "Exception ignored in sys.unraisablehook" and lost."""
    while frame is not None:
        if frame.f_code is _redeliver.__code__:
            return True
        frame = frame.f_back
    return False


def _send_again(signum: int) -> None:
    """Send ``signum`` to this process from another thread, so that its handler runs in the main thread's next
    code, not inside the hook that asked for it."""
    import threading

    threading.Timer(0.005, os.kill, (os.getpid(), signum)).start()


def _redeliver(unraisable: Any) -> None:
    """An interrupt raised inside a finalizer or a weakref callback cannot propagate (Python prints it as "Exception
    ignored" and drops it): send the signal again, to be raised in the code that runs next. A signal that comes while
    this hook runs is held back by the handlers (:func:`_in_redeliver`) and sent again as it ends."""
    sent = False
    try:
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and _received:
            _send_again(_received[-1])
            sent = True
        else:
            _default_unraisable(unraisable)
    finally:
        if _deferred and not sent:
            _send_again(_deferred[-1])
        _deferred.clear()


_default_unraisable = sys.unraisablehook


def install_handlers() -> None:
    """SIGTERM raises :class:`Terminated`; SIGINT raises KeyboardInterrupt, unless the process was started with
    SIGINT ignored (a background job of a shell, ``nohup``), which stays so. Main thread only."""
    sys.unraisablehook = _redeliver
    signal.signal(signal.SIGTERM, _raise_terminated)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _raise_interrupt)


def _exit_now(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    quiet_exit(Terminated() if signum == signal.SIGTERM else KeyboardInterrupt())


def work_done() -> None:
    """The command's work is over (its files are written): from now on an interrupt ends the process at once, with
    its status, instead of raising into the interpreter's shutdown (where it would be printed as ignored)."""
    signal.signal(signal.SIGTERM, _exit_now)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _exit_now)


def finish(code: int) -> None:
    """End the process with ``code`` once the command's work is done (:func:`work_done`): atexit, flush, then
    ``os._exit``. The interpreter's own finalisation is skipped: it puts the default signal handlers back first, so a
    SIGINT or SIGTERM in that last instant would kill the process by the signal (status −2, −15) instead of ending it
    with 130 or 143."""
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(code)


def quiet_exit(exc: BaseException) -> None:
    """End the process after an interrupt: one line on stderr, exit 130 (SIGINT) or 143 (SIGTERM)."""
    for sig in (signal.SIGINT, signal.SIGTERM):  # a second signal during the shutdown: no traceback
        signal.signal(sig, signal.SIG_IGN)
    term = isinstance(exc, Terminated) or (bool(_received) and _received[0] == signal.SIGTERM)
    line = "terminated\n" if term else "interrupted\n"
    try:
        if _terminal_stderr:
            os.write(_terminal_stderr[-1], line.encode())
        else:
            sys.stderr.write(line)
    except (OSError, ValueError):
        pass
    # Not sys.exit: an interrupt that landed in an extension's embedded Python code makes the interpreter kill
    # itself with SIGINT at exit whatever the status. The cleanup an exit would do, done here: atexit, then flush.
    import atexit
    import logging

    # A library's clean-up after an interrupt (closing a cluster half started) is not the user's news: no log lines,
    # no "exception ignored".
    logging.disable(logging.CRITICAL)
    sys.unraisablehook = lambda _u: None
    status = EXIT_SIGTERM if term else EXIT_SIGINT
    _end_by_force_after(SHUTDOWN_LIMIT, status)
    atexit._run_exitfuncs()
    _stop_children()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(status)


def _end_by_force_after(limit: float, status: int) -> None:
    """Start a daemon thread that ends the process with ``status`` if it still runs ``limit`` seconds from now.

    A clean-up can hang: multiprocessing's exit hook joins every worker process it knows of, and a cluster
    interrupted while it started may add one (started by its event loop's thread) after the hook told the others
    to stop; that worker lives as long as this process does. So, at the limit: every process this one started is
    killed (which lets such a join return), the main thread gets one more second to end by itself, then the
    temporary files it made are removed and the process ends."""
    import threading
    import time

    def end() -> None:
        time.sleep(limit)
        _stop_children(grace=0.0)
        time.sleep(1.0)
        outputs = sys.modules.get("softprio.outputs")
        if outputs is not None:
            outputs.remove_live_temporaries()
        os._exit(status)

    threading.Thread(target=end, name="softprio-shutdown-limit", daemon=True).start()


def _stop_children(grace: float = 3.0, rounds: int = 5) -> None:
    """Stop every process this one started that is still alive (a cluster interrupted while it started cannot be
    closed by its library): SIGTERM, then SIGKILL after ``grace`` seconds (at once if 0). Looked for again after
    each round, up to ``rounds`` times: a thread of a library may start one more while the others stop. Nothing of
    softprio outlives the command."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - a dependency of distributed, which softprio requires
        return
    for _ in range(rounds):
        try:
            children = [c for c in psutil.Process().children(recursive=True) if _alive(c)]
        except psutil.Error:
            return
        if not children:
            return
        for child in children:
            try:
                child.kill() if grace <= 0 else child.terminate()
            except psutil.Error:
                pass
        _, alive = psutil.wait_procs(children, timeout=max(grace, 0.5))
        for child in alive:
            try:
                child.kill()
            except psutil.Error:
                pass


def _alive(process: Any) -> bool:
    """Whether the ``psutil.Process`` still runs (not ended, not a zombie waiting to be reaped)."""
    import psutil

    try:
        return bool(process.status() != psutil.STATUS_ZOMBIE)
    except psutil.Error:
        return False


def interrupted() -> bool:
    """Whether SIGINT or SIGTERM came: then any exception that follows is its consequence (a library may turn the
    KeyboardInterrupt into its own error, e.g. an ImportError from an interrupted import), ended quietly too."""
    return bool(_received)
