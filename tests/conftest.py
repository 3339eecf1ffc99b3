"""Set-up of the test session."""

from __future__ import annotations

import signal

# A test session started as a background job of a shell without job control (``cmd &`` in a script) inherits SIGINT
# ignored, and so would every command the tests start: softprio keeps an ignored SIGINT ignored (as a background job
# must), so the Ctrl-C tests would see commands that never get the signal. The session's own handler is reset to
# the default on exec: the commands start with SIGINT as a terminal gives it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
