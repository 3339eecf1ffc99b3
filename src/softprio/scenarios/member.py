"""A (1+1)-CMA-ES run from a feasible start, compiled end to end: sampling, rollout, score and update in one loop.

:func:`run_member` is what :func:`softprio.optim.minimize` does from a feasible start inside the box (its
optimisation phase), the objective and A-level constraints from a rollout (``fg``) — with the loop itself in numba
(:func:`_member_rollouts`): sample until the offspring lies in the box (the compiled engine's ``_ask_inside``),
roll it out and score it (:func:`softprio.scenarios.scoring.score_point`), tell it (infeasible with its
constraint values, else its value), check the stopping rules. The portfolio's members and the restarted runs use
it. Python sees the run only between chunks of :data:`CHUNK` rollouts (to hand out progress and draw more normals),
and holds no lock while a chunk runs, so the members on a pool of threads overlap whole.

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
from softprio.optim import OptimizeResult, minimize
from softprio.optim.compiled import (
    _DRAINED,
    _HALTED,
    _SUCCESS,
    CompiledCMAES11,
    NormalStream,
    _ask_inside,
    _must_stop,
    _tell_feasible,
    _tell_infeasible,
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
def _to_box(y: Array, lower: Array, upper: Array, a: Array, out: Array) -> None:
    """:func:`~softprio.optim.constraints.box_transform` of y into ``out`` (a: the margin per coordinate, > 0),
    compiled (a test holds the two equal)."""
    for i in range(y.shape[0]):
        lo_, hi_ = lower[i] - a[i], upper[i] + a[i]
        period = 2.0 * (hi_ - lo_)
        w = y[i] if lo_ <= y[i] <= hi_ else lo_ + ((y[i] - lo_) % period)
        if w > hi_:
            w = 2.0 * hi_ - w
        if w < lower[i] + a[i]:
            w = lower[i] + (w - lo_) ** 2 / (4.0 * a[i])
        elif w > upper[i] - a[i]:
            w = upper[i] - (hi_ - w) ** 2 / (4.0 * a[i])
        out[i] = w


@njit(cache=True, nogil=True, error_model="numpy")
def _member_rollouts(normals: Array, at: NDArray[np.int64], lower: Array, upper: Array,
                     lower_active: NDArray[np.intp], upper_active: NDArray[np.intp], x: Array, s: Array, v: Array,
                     A: Array, A_inv: Array, betas: Array, sigma0_sq: Array, fs: Array, counts: NDArray[np.int64],
                     consts: Array, ancestors: Array, z: Array, Az: Array, y: Array, budget: int, power: float,
                     rollout: Any, setup: Any, work: Any, out_x: Array, out_errors: Array, out_metrics: Array,
                     out_cost: Array, out_value: Array, out_success: NDArray[np.bool_], out_g: Array,
                     compact: Array, margin: Array, xt: Array) -> tuple[int, int, int]:
    """At most ``budget`` rollouts (and at most one chunk, ``out_x``'s rows) of the (1+1)-CMA-ES whose state the
    arrays are (see :mod:`softprio.optim.compiled`), in ``minimize``'s order: budget, stopping rules, sample
    inside the box, roll out, tell (infeasible, with the constraint values [g (m), 0 for the box (n_box)] in
    ``compact``, when a g_j > 0; else its value). Fills the chunk's rows (offspring, errors, metrics, cost, the
    told value, whether it was a success, g (chunk, m)) and returns (rollouts, offspring told outside the box, why
    it returned). With a ``margin`` (n,) (else empty), the search's points are coordinates of
    :func:`~softprio.optim.constraints.box_transform` (margin: its a = margin · (u − l) per coordinate; the box is
    then not carried as constraints, ``lower_active`` and ``upper_active`` are empty): each is rolled out at its
    point of the box (``xt``, which ``out_x`` records)."""
    m_user = out_g.shape[1]
    done = 0
    told = 0
    while True:
        if done >= budget:
            return done, told, _BUDGET
        if done >= out_x.shape[0]:
            return done, told, _FULL
        if _must_stop(A, A_inv, sigma0_sq, fs, counts, consts):
            return done, told, _STOPPED
        k, status = _ask_inside(normals, at, lower, upper, lower_active, upper_active, m_user, _NO_LIMIT, x, s, v, A,
                                A_inv, betas, sigma0_sq, fs, counts, consts, z, Az, y)
        told += k
        if status == _DRAINED:
            return done, told, _NEED_NORMALS
        if status == _HALTED:
            continue  # a stopping rule holds: the check above says so
        g = out_g[done]
        point = y
        if margin.shape[0]:
            _to_box(y, lower, upper, margin, xt)
            point = xt
        cost, value = score_point(point, rollout, setup, power, work, out_errors[done], out_metrics[done], g)
        fy = value if math.isfinite(value) else math.inf
        out_x[done] = point
        out_cost[done] = cost
        out_value[done] = fy
        feasible = True
        for j in range(m_user):
            compact[j] = g[j]
            feasible = feasible and g[j] <= 0.0
        if feasible:
            out_success[done] = _tell_feasible(fy, z, Az, y, x, s, v, A, A_inv, ancestors, fs, counts,
                                               consts) == _SUCCESS
        else:
            _tell_infeasible(compact, Az, v, A, A_inv, s, betas, fs, counts, consts)
            out_success[done] = False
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
    g0: Array | None = None,
) -> MemberRun:
    """``minimize(None, x0, sigma0, bounds=bounds, max_evals=max_evals, seed=seed, fg=..., options=options)`` for
    a feasible ``x0`` inside the box whose value ``f0`` (and, with A-level constraints, constraint values ``g0``,
    (m,)) is known (its rollout counts as the first of ``max_evals``), with fg the compiled score
    (:meth:`CompiledScore.score` at ``power``): minimize's optimisation phase (an infeasible start needs its
    feasibility phase first: call minimize). :class:`MemberSearch` is the same run, resumable.

    Args:
        score: the problem's compiled score (:func:`~softprio.scenarios.scoring.compiled_score`).
        x0: the start, (n,), inside ``bounds`` and feasible.
        f0: the value told for x0 (its cost, or its smooth bound at ``power``).
        sigma0: initial step sizes, (n,) (or a scalar).
        bounds: (lower, upper), each (n,).
        max_evals: rollouts, x0's included (≥ 1).
        seed: the seed of the run's normals (as ``minimize``'s).
        power: the smooth bound's power p for a balanced cost (0: the true cost).
        options: the :class:`~softprio.optim.CMAES11Options` (default the papers' constants).
        on_chunk: called with each chunk's evaluations as they are made (from the calling thread).
        g0: x0's A-level constraint values, (m,), all ≤ 0 (needed when the problem has constraints).

    Returns:
        The run's result and its rollouts after x0, in order.
    """
    run = MemberSearch(score, x0, f0, sigma0, bounds, seed, power, options, g0)
    rollouts = run.advance(max_evals, on_chunk)
    return MemberRun(run.result(), rollouts)


class MemberSearch:
    """The compiled run of :func:`run_member`, resumable: :meth:`advance` goes on until a total number of
    rollouts (or a stopping rule), :meth:`result` is the run so far.

    ``margin`` > 0 (at most 1/2) searches coordinates of :func:`~softprio.optim.constraints.box_transform` with
    that margin instead of rejecting the offspring outside the box: the box is then not carried as constraints, x0
    is taken to its search coordinates by the inverse, and every point rolled out, recorded and returned is the
    box's. ``counted=False``: x0's rollout was already counted elsewhere (another run from the same start), so
    this run's rollouts are its offspring only.
    """

    def __init__(self, score: CompiledScore, x0: Array, f0: float, sigma0: Array, bounds: tuple[Array, Array],
                 seed: int, power: float, options: CMAES11Options | Mapping[str, Any] | None = None,
                 g0: Array | None = None, margin: float = 0.0, counted: bool = True) -> None:
        from softprio.optim.constraints import box_transform_inverse

        m = score.n_constraints
        if m and (g0 is None or np.shape(g0) != (m,) or not (np.asarray(g0) <= 0.0).all()):
            raise InputError(f"a member run's start must satisfy the {m} A-level constraints (give their values g0); "
                             "an infeasible start needs minimize's feasibility phase")
        box = as_bounds(bounds, x0.shape[0])
        if box is None or (box.values(x0) > 0.0).any():
            raise InputError("a member run's start must lie inside the box")
        if not 0.0 <= margin <= 0.5 or (margin and not box.all_finite):
            raise InputError(f"a member run's box margin must be in [0, 1/2] with a finite box, got {margin!r}")
        n = x0.shape[0]
        self.box, self.power, self.score, self.m, self._fraction = box, float(power), score, m, float(margin)
        self.margin = margin * (box.upper - box.lower) if margin else np.zeros(0)
        start = box_transform_inverse(x0, box.lower, box.upper, margin) if margin else x0
        n_box = 0 if margin else box.n_finite
        self._active = (np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)) if margin else \
            (box.lower_active, box.upper_active)
        self.stream = NormalStream(make_rng(seed))
        self.es = CompiledCMAES11(start, sigma0, f0, n_constraints=m + n_box, n_box=n_box, options=options,
                                  seed=self.stream)
        self.work = score.work()
        nt = score.n_tasks
        self._out = (np.empty((CHUNK, n)), np.empty((CHUNK, nt)), np.empty((CHUNK, nt)), np.empty(CHUNK),
                     np.empty(CHUNK), np.zeros(CHUNK, dtype=np.bool_), np.empty((CHUNK, m)), np.zeros(m + n_box))
        self._xt = np.empty(n)
        self.evaluations = 1 if counted else 0
        self.iterations = 0
        self.history: list[tuple[int, float]] = [(self.evaluations, self.es.f)] if math.isfinite(self.es.f) else []
        self.stop: dict[str, float] = {}
        self.stopped = False

    @property
    def x(self) -> Array:
        """The parent, a point of the box (n,)."""
        from softprio.optim.constraints import box_transform

        x = self.es.x
        return box_transform(x, self.box.lower, self.box.upper, self._fraction) if self._fraction else x

    def advance(self, max_evals: int, on_chunk: Callable[[list[Evaluation]], None] | None = None
                ) -> list[tuple[Array, Evaluation]]:
        """Go on until ``max_evals`` rollouts in all (this run's, x0's included when counted) or a stopping rule;
        returns the new rollouts, in order (each chunk's evaluations also go to ``on_chunk``)."""
        if isinstance(max_evals, bool) or not isinstance(max_evals, int | np.integer) or max_evals < 1:
            raise InputError(f"a member run's max_evals must be an integer >= 1, got {max_evals!r}")
        es, stream, box = self.es, self.stream, self.box
        out_x, out_e, out_m, out_c, out_v, out_s, out_g, compact = self._out
        n = es._x.shape[0]
        rollouts: list[tuple[Array, Evaluation]] = []
        self.stop.pop("max_evals", None)
        while not self.stopped:
            stream.ensure(n)
            done, told, why = _member_rollouts(
                stream.normals, stream.at, box.lower, box.upper, self._active[0], self._active[1], es._x, es._s,
                es._v, es._A, es._A_inv, es._betas, es._sigma0_sq, es._fs, es._counts, es._consts, es._ancestors,
                es._z, es._Az, es._y, max_evals - self.evaluations, self.power, self.score.rollout,
                self.score.setup, self.work, out_x, out_e, out_m, out_c, out_v, out_s, out_g, compact, self.margin,
                self._xt)  # fmt: skip
            self.iterations += told + done
            chunk = []
            for i in range(done):
                self.evaluations += 1
                ev = Evaluation(out_e[i].copy(), out_m[i].copy(), float(out_c[i]), out_g[i].copy())
                rollouts.append((out_x[i].copy(), ev))
                chunk.append(ev)
                if out_s[i] and (not self.history or out_v[i] < self.history[-1][1]):
                    self.history.append((self.evaluations, float(out_v[i])))
            if chunk and on_chunk is not None:
                on_chunk(chunk)
            if why == _BUDGET:
                self.stop["max_evals"] = float(max_evals)
            if why in (_BUDGET, _STOPPED):
                self.stop.update(es.stop())
                self.stopped = why == _STOPPED
                break
        return rollouts

    def result(self) -> OptimizeResult:
        """The run so far as ``minimize``'s result (x a point of the box)."""
        n = self.es._x.shape[0]
        return OptimizeResult(
            x=self.x, f=self.es.f, feasible=True, evaluations=self.evaluations, constraint_evaluations=self.evaluations,
            feasibility_evaluations=0, violations=np.zeros(self.m + 2 * n), stop=dict(self.stop),
            history=tuple(self.history), sigma=self.es.sigma, iterations=self.iterations,
        )


def minimize_run(score: CompiledScore | None, fg: Callable[[Array], tuple[float, Array]], x0: Array,
                 sigma0: Array, bounds: tuple[Array, Array], max_evals: int, seed: int, power: float,
                 options: CMAES11Options | Mapping[str, Any] | None = None,
                 on_chunk: Callable[[list[Evaluation]], None] | None = None) -> MemberRun:
    """``minimize(None, x0, sigma0, bounds=bounds, max_evals=max_evals, seed=seed, fg=fg, options=options)``, the
    same result, compiled where it can be: with a ``score`` of the problem and x0 inside the box, fg is called at x0
    (minimize's first call either way) and, x0 feasible, the rest is :func:`run_member`'s (fg's value at x0 must be
    what ``score`` tells at ``power``; its rollouts are returned, reported through ``on_chunk``); else minimize
    runs (an infeasible x0's feasibility phase first, its first call answered by that rollout), every rollout
    through fg, and the rollouts returned are none."""
    lo, hi = bounds
    call = fg
    if score is not None and not ((x0 < lo) | (x0 > hi)).any():
        f0, g0 = fg(x0)
        if (g0 <= 0.0).all():
            return run_member(score, x0, f0, sigma0, bounds, max_evals, seed, power, options, on_chunk, g0=g0)
        call = answered(fg, x0, (f0, g0))
    return MemberRun(minimize(None, x0, sigma0, bounds=bounds, max_evals=max_evals, seed=seed, fg=call,
                              options=options), [])


def warm_up(problem: Any, space: Any) -> None:
    """Load (the first time after installing: compile, about 20 s) the compiled score and member run for
    ``problem`` searched in ``space``, so that a timed search does not pay for it: one score and a member run of
    two rollouts from the middle of the box, taken as feasible (nothing when the compiled score does not cover the
    problem)."""
    from softprio.scenarios.scoring import compiled_score

    score = compiled_score(problem, space)
    if score is None or space.n == 0:
        return
    lo, hi = space.bounds
    x = 0.5 * (lo + hi)
    start, f0 = score.score(x)
    run_member(score, x, f0, np.full(space.n, 0.1), (lo, hi), 3, 0, 8.0, g0=np.minimum(start.g, 0.0))


def answered(fg: Callable[[Array], tuple[float, Array]], x: Array, value: tuple[float, Array]
             ) -> Callable[[Array], tuple[float, Array]]:
    """``fg``, answering its first call at ``x`` with ``value`` (a rollout already made) instead of rolling out."""
    pending = {x.tobytes(): value}

    def call(y: Array) -> tuple[float, Array]:
        hit = pending.pop(y.tobytes(), None)
        return hit if hit is not None else fg(y)

    return call
