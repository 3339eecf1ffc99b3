"""Checked conversions of public arguments: numbers, integers and arrays, with package errors that name them.

Arguments arrive as Python numbers, numpy values, lists or arrays; anything else (a string, None, a bool where a
number is meant) is refused with the error class of the calling module, not with numpy's ``TypeError`` or
``ValueError``. :func:`check_allocation` refuses sizes whose arrays would not fit in memory.
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import InputError, SoftprioError

#: The largest total size of the arrays one call may allocate [bytes]; beyond it a size is refused with a message.
MAX_ARRAY_BYTES = 4 * 2**30


def as_float(value: object, what: str, error: type[SoftprioError] = InputError, *, finite: bool = True) -> float:
    """``value`` as a float: a real number (not a bool, a string or None), finite unless ``finite=False``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise error(f"{what} must be a number, got {value!r}")
    out = float(value)
    if finite and not np.isfinite(out):
        raise error(f"{what} must be finite, got {value!r}")
    return out


def as_int(value: object, what: str, error: type[SoftprioError] = InputError, *, low: int | None = None,
           high: int | None = None) -> int:
    """``value`` as an int (an integral number, not a bool), within [low, high] where given."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise error(f"{what} must be an integer, got {value!r}")
    out = int(value)
    if (low is not None and out < low) or (high is not None and out > high):
        span = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
        raise error(f"{what} must be an integer in {span}, got {out}")
    return out


def as_array(value: ArrayLike, what: str, error: type[SoftprioError] = InputError) -> NDArray[np.float64]:
    """``value`` as a float array (numbers only: no strings, None or ragged lists)."""
    if value is None or isinstance(value, str | bytes):
        raise error(f"{what} must be numbers, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(f"{what} must be numbers, got {_short(value)} ({exc})") from None
    return arr


def check_allocation(n_bytes: float, what: str, error: type[SoftprioError] = InputError) -> None:
    """Refuse a call whose arrays would take more than :data:`MAX_ARRAY_BYTES`."""
    if n_bytes > MAX_ARRAY_BYTES:
        raise error(f"{what} would need {n_bytes / 2**30:.3g} GiB of arrays; the limit is "
                    f"{MAX_ARRAY_BYTES / 2**30:.3g} GiB (softprio.checks.MAX_ARRAY_BYTES)")


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
