"""The package's error types.

Every error softprio raises on purpose derives from :class:`SoftprioError`, so a caller can catch them all with
one ``except`` clause. The subclasses also derive from :class:`ValueError` where the cause is a bad value, so code
written against plain Python conventions keeps working. Messages name what was wrong and what was expected.
"""

from __future__ import annotations


class SoftprioError(Exception):
    """Base class of all errors raised by softprio."""


class ModelError(SoftprioError, ValueError):
    """A robot model is malformed: a bad DH table, transform, joint map or joint limits."""


class InputError(SoftprioError, ValueError):
    """An argument has the wrong shape, type or value (e.g. a joint vector of the wrong length, NaN)."""


class ConfigError(SoftprioError, ValueError):
    """A scenario or options object is invalid: a missing or unknown field, a value out of range."""


class DemonstrationError(SoftprioError, ValueError):
    """Demonstration data cannot be used: a bad file, missing columns, non-finite samples, too few demos."""


class OptimizationError(SoftprioError, ValueError):
    """The optimiser was called with invalid arguments (e.g. sigma0 <= 0, shapes that do not match)."""


class StartConfigurationWarning(UserWarning):
    """A start configuration is usable but poor: a task point's Jacobian has lost rank there (a singular pose)."""


class PointNote(UserWarning):
    """A task point that moves in fewer than three directions at every configuration (its position Jacobian has rank
    below 3 everywhere): some joints of its chain never move it. Written to run.log; ``softprio robots`` shows it."""


class OutputError(ConfigError):
    """An output folder cannot be used or read: it holds files softprio did not write, it is incomplete or changed
    since softprio wrote it, it was written by another format version, or writing it failed (a full disk)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler, a container or CI stopping the process), raised like Ctrl-C's KeyboardInterrupt so that
    every interrupt path (partial summaries, stopped workers) serves both; the command line exits with 143."""
