"""The online step of a packed plan, whichever kernel packed it: one entry point over
:mod:`softprio.rollout.step` (point tasks) and :mod:`softprio.rollout.general_step` (orientation, pose and posture
tasks), for :class:`~softprio.deploy.LearnedController`.

:func:`typed_step` is the step compiled for exactly the argument types a control loop passes; :func:`points_of` and
:func:`alpha_of` read the task points and the priorities of the last step from the packed work area.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import NDArray

from softprio.rollout.general_step import general_online_step, task_outputs
from softprio.rollout.kernel import _FASTMATH
from softprio.rollout.step import PackedStep, online_step, work_offsets

Array = NDArray[np.float64]


@functools.cache
def typed_step(general: bool) -> Callable[..., int]:
    """:func:`~softprio.rollout.step.online_step` (or, ``general``,
    :func:`~softprio.rollout.general_step.general_online_step`) compiled for exactly the argument types
    :class:`~softprio.rollout.step.PackedStep` and a control loop pass: read-only float64 and int64
    buffers, a float64 work area, a boolean one, C-contiguous float64 q and out, a float t. A call with any other
    types raises TypeError at once, instead of compiling another version inside the caller's control loop."""
    from numba import types

    floats = types.Array(types.float64, 1, "C")
    signature = types.int64(types.Array(types.float64, 1, "C", readonly=True),
                            types.Array(types.int64, 1, "C", readonly=True), floats,
                            types.Array(types.boolean, 1, "C"), floats, types.float64, floats)
    fn = general_online_step if general else online_step
    typed: Callable[..., int] = njit(signature, cache=True, nogil=True, fastmath=_FASTMATH,
                                     error_model="numpy")(fn.py_func)
    return typed


def points_of(packed: PackedStep) -> Array:
    """The task point positions (n_tasks, 3) [m] at the last step (a copy)."""
    if packed.general:
        return np.ascontiguousarray(task_outputs(packed)[:, :3])
    xs, _ = work_offsets(packed)
    return packed.work[xs : xs + 3 * packed.n_tasks].reshape(packed.n_tasks, 3).copy()


def alpha_of(packed: PackedStep) -> Array:
    """The task priorities (n_tasks,) used at the last step (a copy)."""
    if packed.general:
        return packed.work[: packed.n_tasks].copy()
    _, a = work_offsets(packed)
    return packed.work[a:].copy()
