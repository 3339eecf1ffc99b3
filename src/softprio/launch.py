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


def install_handlers() -> None:
    """SIGTERM raises :class:`Terminated`; SIGINT raises KeyboardInterrupt, unless the process was started with
    SIGINT ignored (a background job of a shell, ``nohup``), which stays so. Main thread only."""
    signal.signal(signal.SIGTERM, _raise_terminated)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _raise_interrupt)


def quiet_exit(exc: BaseException) -> None:
    """End the process after an interrupt: one line on stderr, exit 130 (SIGINT) or 143 (SIGTERM)."""
    for sig in (signal.SIGINT, signal.SIGTERM):  # a second signal during the shutdown: no traceback
        signal.signal(sig, signal.SIG_IGN)
    term = isinstance(exc, Terminated) or (bool(_received) and _received[0] == signal.SIGTERM)
    try:
        sys.stderr.write("terminated\n" if term else "interrupted\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    sys.exit(EXIT_SIGTERM if term else EXIT_SIGINT)


def main() -> None:
    """The console script's entry point: install the handlers, then run :func:`softprio.cli.main`."""
    install_handlers()
    try:
        os.environ.setdefault("MPLBACKEND", "Agg")
        from softprio.cli import main as cli_main

        cli_main()
    except KeyboardInterrupt as exc:  # before the command line's own handling starts, or after it ends
        quiet_exit(exc)


if __name__ == "__main__":
    main()
