"""The ``softprio`` console script: signals first, then the command line.

SIGINT (Ctrl-C) and SIGTERM are caught from the first instant of the process, before the command line's imports
(numpy, typer, ...) start: an interrupt at any time ends with one line and a documented exit status, 130 after
SIGINT and 143 after SIGTERM, never a traceback. Inside the commands SIGTERM raises
:class:`~softprio.errors.Terminated`, a KeyboardInterrupt, so that every interrupt path (stopped workers, partial
summaries, removed staging folders) serves both signals.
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


_received: list[int] = []  # the signals that came, first first (a library may turn Terminated into another error)


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    raise Terminated


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)
    raise KeyboardInterrupt


def _redeliver(unraisable: Any) -> None:
    """An interrupt raised inside a finalizer or a weakref callback cannot propagate (Python prints it as "Exception
    ignored" and drops it): send the signal again, to be raised in the code that runs next."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _received:
        import threading

        # from another thread, so that the handler runs in the main thread's next code, not inside this hook
        threading.Timer(0.005, os.kill, (os.getpid(), _received[-1])).start()
        return
    _default_unraisable(unraisable)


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


def quiet_exit(exc: BaseException) -> None:
    """End the process after an interrupt: one line on stderr, exit 130 (SIGINT) or 143 (SIGTERM)."""
    for sig in (signal.SIGINT, signal.SIGTERM):  # a second signal during the shutdown: no traceback
        signal.signal(sig, signal.SIG_IGN)
    term = isinstance(exc, Terminated) or (bool(_received) and _received[0] == signal.SIGTERM)
    try:
        sys.stderr.write("terminated\n" if term else "interrupted\n")
    except (OSError, ValueError):
        pass
    # Not sys.exit: an interrupt that landed in an extension's embedded Python code makes the interpreter kill
    # itself with SIGINT at exit whatever the status. The cleanup an exit would do, done here: atexit, then flush.
    import atexit

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(EXIT_SIGTERM if term else EXIT_SIGINT)


def main() -> None:
    """The console script's entry point: install the handlers, then run :func:`softprio.cli.main`."""
    install_handlers()
    try:
        os.environ.setdefault("MPLBACKEND", "Agg")
        from softprio.cli import main as cli_main

        cli_main()
    except SystemExit:
        raise
    except BaseException as exc:  # before the command line's own handling starts, or after it ends
        if isinstance(exc, KeyboardInterrupt) or interrupted():
            quiet_exit(exc)
        raise


def interrupted() -> bool:
    """Whether SIGINT or SIGTERM came: then any exception that follows is its consequence (a library may turn the
    KeyboardInterrupt into its own error, e.g. an ImportError from an interrupted import), ended quietly too."""
    return bool(_received)


if __name__ == "__main__":
    main()
