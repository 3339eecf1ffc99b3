"""Set-up of the embedded cluster's worker processes (a Dask preload module: ``dask_setup`` runs in each worker).

The workers share the terminal's process group with the ``softprio`` command, so Ctrl-C reaches them too; they
ignore it and leave the interrupt to the command, which cancels their runs and closes the cluster (otherwise every
worker would print its own KeyboardInterrupt traceback).
"""

from __future__ import annotations

import signal
import threading
from typing import Any


def dask_setup(worker: Any) -> None:
    """Ignore SIGINT in this worker process."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
