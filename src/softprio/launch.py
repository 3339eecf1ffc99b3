"""The ``softprio`` console script: the signal handlers first (:mod:`softprio.interrupts`), then the command line.

This module is what a process started for a softprio command imports first (a sweep's Dask workers too, as
``__mp_main__``); it imports nothing heavy, so that an interrupt at any time ends with one line and a documented exit
status (130 after SIGINT, 143 after SIGTERM), never a traceback.
"""

from __future__ import annotations

import os
import signal
import sys

from softprio.interrupts import install_handlers, interrupted, quiet_exit

if "__mp_main__" in sys.modules:
    # A process that multiprocessing spawned for a softprio command (a sweep's Dask nanny or worker imports the
    # command's main module first, as __mp_main__): it ignores Ctrl-C from its first line on, and leaves the
    # interrupt to the command, which stops it. Its own children inherit the ignored signal from birth. (A terminal
    # sends SIGINT to the whole process group; otherwise each would print a KeyboardInterrupt traceback.)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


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


if __name__ == "__main__":
    main()
