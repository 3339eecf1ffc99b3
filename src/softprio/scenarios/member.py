"""A portfolio member's (1+1)-CMA-ES run, compiled end to end: sampling, rollout, score and update in one loop.

:func:`run_member` is what :func:`softprio.optim.minimize` does for a member of the portfolio search — a start
inside the box, no constraint but the box, the objective from a rollout (``fg``) — with the loop itself in numba
(:func:`_member_rollouts`): sample until the offspring lies in the box (the compiled engine's ``_ask_inside``),
roll it out and score it (:func:`softprio.scenarios.scoring.score_point`), tell the value, check the stopping
rules. Python sees the run only between chunks of :data:`CHUNK` rollouts (to hand out progress and draw more
normals), and holds no lock while a chunk runs, so the members on a pool of threads overlap whole.

The same seed gives the same offspring, values and state as ``minimize`` with the Python ``fg`` (the same engine,
the same normals, the same order of stopping checks, and a score equal to the Python path's): a test holds the
two equal, and the portfolio's results were bit for bit the same before and after the loop was compiled.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from softprio.errors import InputError
from softprio.optim import OptimizeResult
from softprio.optim.compiled import (
    _DRAINED,
    _HALTED,
    _SUCCESS,
    CompiledCMAES11,
    NormalStream,
    _ask_inside,
    _must_stop,
    _tell_feasible,
)
from softprio.optim.constraints import as_bounds
from softprio.optim.options import CMAES11Options
from softprio.scenarios.problem import Evaluation
from softprio.scenarios.scoring import CompiledScore, score_point
from softprio.seeding import make_rng

Array = NDArray[np.float64]

#: Rollouts per call of the compiled loop (between calls: progress, and more normals when they run out).
CHUNK = 32
#: Why a chunk returned.
_BUDGET, _STOPPED, _FULL, _NEED_NORMALS = 0, 1, 2, 3
_NO_LIMIT = 2**62


@njit(cache=True, nogil=True, error_model="numpy")
def _member_rollouts(normals: Array, at: NDArray[np.int64], lower: Array, upper: Array,
                     lower_active: NDArray[np.intp], upper_active: NDArray[np.intp], x: Array, s: Array, v: Array,
                     A: Array, A_inv: Array, betas: Array, sigma0_sq: Array, fs: Array, counts: NDArray[np.int64],
                     consts: Array, ancestors: Array, z: Array, Az: Array, y: Array, budget: int, power: float,
                     rollout: Any, setup: Any, work: Any, out_x: Array, out_errors: Array, out_metrics: Array,
                     out_cost: Array, out_value: Array, out_success: NDArray[np.bool_], no_g: Array) -> tuple[int, int,
                                                                                                        int]:
    """At most ``budget`` rollouts (and at most one chunk, ``out_x``'s rows) of the (1+1)-CMA-ES whose state the
    arrays are (see :mod:`softprio.optim.compiled`), in ``minimize``'s order: budget, stopping rules, sample
    inside the box, roll out, tell. Fills the chunk's rows (offspring, errors, metrics, cost, the told value,
    whether it was a success) and returns (rollouts, offspring told outside the box, why it returned)."""
    done = 0
    told = 0
    while True:
        if done >= budget:
            return done, told, _BUDGET
        if done >= out_x.shape[0]:
            return done, told, _FULL
        if _must_stop(A, A_inv, sigma0_sq, fs, counts, consts):
            return done, told, _STOPPED
        k, status = _ask_inside(normals, at, lower, upper, lower_active, upper_active, 0, _NO_LIMIT, x, s, v, A,
                                A_inv, betas, sigma0_sq, fs, counts, consts, z, Az, y)
        told += k
        if status == _DRAINED:
            return done, told, _NEED_NORMALS
        if status == _HALTED:
            continue  # a stopping rule holds: the check above says so
        cost, value = score_point(y, rollout, setup, power, work, out_errors[done], out_metrics[done], no_g)
        fy = value if math.isfinite(value) else math.inf
        out_x[done] = y
        out_cost[done] = cost
        out_value[done] = fy
        out_success[done] = _tell_feasible(fy, z, Az, y, x, s, v, A, A_inv, ancestors, fs, counts,
                                           consts) == _SUCCESS
        done += 1


@dataclass(frozen=True)
class MemberRun:
    """A member run's result (as ``minimize``'s) and its rollouts after the start, in order."""

    result: OptimizeResult
    rollouts: list[tuple[Array, Evaluation]]


def run_member(
    score: CompiledScore,
    x0: Array,
    f0: float,
    sigma0: Array,
    bounds: tuple[Array, Array],
    max_evals: int,
    seed: int,
    power: float,
    options: CMAES11Options | Mapping[str, Any] | None = None,
    on_chunk: Callable[[list[Evaluation]], None] | None = None,
) -> MemberRun:
    """``minimize(None, x0, sigma0, bounds=bounds, max_evals=max_evals, seed=seed, fg=..., options=options)`` for
    an ``x0`` inside the box whose value ``f0`` is known (its rollout counts as the first of ``max_evals``), with
    fg the compiled score (:meth:`CompiledScore.score` at ``power``) of a problem without A-level constraints.

    Args:
        on_chunk: called with each chunk's evaluations as they are made (from the calling thread).
    """
    if score.n_constraints:
        raise InputError("run_member covers problems without A-level constraints (minimize has them)")
    box = as_bounds(bounds, x0.shape[0])
    if box is None or (box.values(x0) > 0.0).any():
        raise InputError("run_member's start must lie inside the box")
    stream = NormalStream(make_rng(seed))
    es = CompiledCMAES11(x0, sigma0, f0, n_constraints=box.n_finite, n_box=box.n_finite, options=options,
                         seed=stream)
    work = score.work()
    n, nt = x0.shape[0], score.n_tasks
    out_x, out_e, out_m = np.empty((CHUNK, n)), np.empty((CHUNK, nt)), np.empty((CHUNK, nt))
    out_c, out_v, out_s = np.empty(CHUNK), np.empty(CHUNK), np.zeros(CHUNK, dtype=np.bool_)
    no_constraints = np.zeros(0)
    evaluations, iterations = 1, 0
    history: list[tuple[int, float]] = [(1, es.f)] if math.isfinite(es.f) else []
    rollouts: list[tuple[Array, Evaluation]] = []
    stop: dict[str, float] = {}
    while True:
        stream.ensure(n)
        done, told, why = _member_rollouts(
            stream.normals, stream.at, box.lower, box.upper, box.lower_active, box.upper_active, es._x, es._s,
            es._v, es._A, es._A_inv, es._betas, es._sigma0_sq, es._fs, es._counts, es._consts, es._ancestors, es._z,
            es._Az, es._y, max_evals - evaluations, float(power), score.rollout, score.setup, work, out_x, out_e,
            out_m, out_c, out_v, out_s, no_constraints)  # fmt: skip
        iterations += told + done
        chunk = []
        for i in range(done):
            evaluations += 1
            ev = Evaluation(out_e[i].copy(), out_m[i].copy(), float(out_c[i]), no_constraints)
            rollouts.append((out_x[i].copy(), ev))
            chunk.append(ev)
            if out_s[i] and (not history or out_v[i] < history[-1][1]):
                history.append((evaluations, float(out_v[i])))
        if chunk and on_chunk is not None:
            on_chunk(chunk)
        if why == _BUDGET:
            stop["max_evals"] = float(max_evals)
        if why in (_BUDGET, _STOPPED):
            stop.update(es.stop())
            break
    result = OptimizeResult(
        x=es.x, f=es.f, feasible=True, evaluations=evaluations, constraint_evaluations=evaluations,
        feasibility_evaluations=0, violations=np.zeros(2 * n), stop=stop, history=tuple(history), sigma=es.sigma,
        iterations=iterations,
    )
    return MemberRun(result, rollouts)


def warm_up(problem: Any, space: Any) -> None:
    """Load (the first time after installing: compile, about 20 s) the compiled score and member run for
    ``problem`` searched in ``space``, so that a timed search does not pay for it: one score and a member run of
    two rollouts from the middle of the box (nothing when the compiled score does not cover the problem)."""
    from softprio.scenarios.scoring import compiled_score

    score = compiled_score(problem, space)
    if score is None or space.n == 0:
        return
    lo, hi = space.bounds
    x = 0.5 * (lo + hi)
    _, f0 = score.score(x)
    if not score.n_constraints:
        run_member(score, x, f0, np.full(space.n, 0.1), (lo, hi), 3, 0, 8.0)
