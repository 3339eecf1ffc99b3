"""A rollout scored without Python: the compiled twin of :meth:`Problem.evaluate <softprio.scenarios.problem.Problem>`.

A learner spends most of its time in rollouts, and the Python around a rollout — splitting the candidate
x = (π, u) into priorities and gains, the priorities α, the checks, the metrics and the cost — added a third or
more to it (KUKA, 200 steps: 265–370 µs a rollout through ``Problem.evaluate``, 200–250 µs compiled, measured) and
held the interpreter's lock while it ran, so that threads could not overlap it. Here the
whole path from a candidate x to its score is one numba function (:func:`score_point`), which holds no lock:

    π, u = x;  K = exp(clip(u, ln K_min, ln K_max));  α = alpha(π)  (or the strict hierarchy's fixed weights);
    (q, points, e) = rollout(α, K);
    error_i = ‖p_i(T) − target_i‖ (reaching) or Σ_{k≥1} e_{k,i} (tracking);
    metric_i = max(error_i − tolerance_i, 0) (reaching) or error_i;  metric_i = +inf where error_i is not finite;
    c_j = w_j · metric_{index_j};  cost = max_j c_j (``balanced``) or Σ_j c_j;
    search value = cost · (Σ_j (c_j / cost)^p)^(1/p) for a balanced cost and a power p > 0, else the cost;
    A-level constraints g: joint limits max_{k,c} max(q_kc − q̄_c, q_c − q_kc); a feature point or pass-through
    min_k ‖p_i(t_k) − centre‖ − r; a tolerance ‖p_i(T) − target_i‖ − r; a metric bound metric_i − max
    (+inf where not finite).

It covers position tasks (reaching and tracking) on the position kernel, with any of the A-level constraints
(:func:`compiled_score` says None otherwise, and :class:`Scorer` takes the Python path). The arithmetic is the
Python path's, operation for operation (the tracking sums in numpy's pairwise order, the powers through the C
library's ``pow``), so the two give the same numbers; a test holds them equal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from softprio.errors import InputError
from softprio.rollout.kernel import alpha_kernel, rollout_kernel
from softprio.scenarios.problem import Evaluation
from softprio.tasks import ReachingTask, TrackingTask

Array = NDArray[np.float64]

jit = njit(cache=True, nogil=True, error_model="numpy")


@jit
def _block_sum(a: Array, start: int, n: int) -> float:
    """Σ a[start : start + n] for n ≤ 128 as numpy sums a block: 8 running sums (n ≥ 8), else one after another."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[start + i]
        r1 += a[start + i + 1]
        r2 += a[start + i + 2]
        r3 += a[start + i + 3]
        r4 += a[start + i + 4]
        r5 += a[start + i + 5]
        r6 += a[start + i + 6]
        r7 += a[start + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@jit
def _pairwise_sum(a: Array, start: int, n: int) -> float:
    """Σ a[start : start + n] in numpy's pairwise order: blocks of at most 128 (:func:`_block_sum`); a longer run
    is split at h = ⌊n/2⌋ rounded down to a multiple of 8 and its halves' sums added. The recursion is walked with
    a stack of its own (numba's cache does not take recursive functions)."""
    if n <= 128:
        return _block_sum(a, start, n)
    starts = np.empty(64, dtype=np.int64)
    sizes = np.empty(64, dtype=np.int64)
    left = np.empty(64)  # a split's left half's sum, once known
    has_left = np.zeros(64, dtype=np.bool_)
    top = 0
    starts[0], sizes[0] = start, n
    while True:
        s, m = starts[top], sizes[top]
        if m > 128:  # split: go down the left half first
            h = m // 2
            h -= h % 8
            has_left[top] = False
            top += 1
            starts[top], sizes[top] = s, h
            continue
        value = _block_sum(a, s, m)
        while True:  # hand the value up: a left half waits for its right one, a right half completes its split
            top -= 1
            if top < 0:
                return value
            h = sizes[top] // 2
            h -= h % 8
            if not has_left[top]:
                left[top], has_left[top] = value, True
                top += 1
                starts[top], sizes[top] = starts[top - 1] + h, sizes[top - 1] - h
                break
            value = left[top] + value


#: The A-level constraints' kinds in :func:`score_point` (from ``ConstraintSpec.type``).
JOINT_LIMITS, NEAREST, FINAL_DISTANCE, METRIC_BOUND = 0, 1, 2, 3
_KINDS = {"joint_limits": JOINT_LIMITS, "feature_point": NEAREST, "pass_through": NEAREST,
          "tolerance": FINAL_DISTANCE, "max_error": METRIC_BOUND}


@jit
def _distance(points: Array, k: int, centre: Array) -> float:
    """‖points[k] − centre‖, (3,) points, as numpy's norm sums the squares (in order)."""
    d0 = points[k, 0] - centre[0]
    d1 = points[k, 1] - centre[1]
    d2 = points[k, 2] - centre[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@jit
def _constraint_value(kind: int, task: int, point: Array, value: float, lower: Array, upper: Array, q: Array,
                      x: Array, metrics: Array) -> float:
    """One A-level constraint's g (the module docstring), NaN kept as numpy's max and min keep it."""
    if kind == JOINT_LIMITS:
        worst = -math.inf
        for k in range(q.shape[0]):
            for c in range(q.shape[1]):
                v = max(q[k, c] - upper[c], lower[c] - q[k, c])
                if math.isnan(q[k, c]):
                    return math.nan
                worst = max(worst, v)
        return worst
    if kind == NEAREST:
        nearest = math.inf
        for k in range(x.shape[1]):
            d = _distance(x[task], k, point)
            if math.isnan(d):
                return math.nan
            nearest = min(nearest, d)
        return nearest - value
    if kind == FINAL_DISTANCE:
        return _distance(x[task], x.shape[1] - 1, point) - value
    return metrics[task] - value


@jit
def score_point(x: Array, rollout: Any, setup: Any, power: float, work: Any, errors: Array, metrics: Array,
                g: Array) -> tuple[float, float]:
    """Roll out candidate ``x`` (n,) and score it (the module docstring's maths).

    ``rollout`` and ``setup`` are :class:`CompiledScore`'s packed arrays, ``work`` its scratch arrays; ``errors``
    and ``metrics`` (n_tasks,) and the constraint values ``g`` (n_constraints,) are filled. Returns (cost, search
    value); the search value is the cost when ``power`` ≤ 0 or the cost is not a finite positive number.
    """
    (basis, n_rbf, scale, shift, n_pri, fixed_weights, learn_gains, log_low, log_high, nominal, reaching,
     tolerances, targets, cost_index, cost_weights, balanced, con_kind, con_task, con_point, con_value) = setup
    weights, gains, column, terms, out_q, out_qdot, out_x, out_err = work
    (q0, dt, n_steps, lower, upper, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
     ch_len, ch_last_moves, task_chain, task_prefix, task_ref, task_vel, task_tol, task_target, orders, depths,
     exact, damping, projected_damping, max_speed, speed_scale, max_passes) = rollout
    n_tasks = errors.shape[0]
    if learn_gains:
        for i in range(n_tasks):
            u = x[n_pri + i]
            gains[i] = math.exp(min(max(u, log_low), log_high))
    else:
        gains[:] = nominal
    if n_pri > 0:
        alpha_kernel(basis, x[:n_pri], n_tasks, n_rbf, scale, shift, weights)
        w = weights
    else:
        w = fixed_weights
    rollout_kernel(q0, dt, n_steps, lower, upper, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin,
                   ch_jidx, ch_len, ch_last_moves, task_chain, task_prefix, task_ref, task_vel, gains, task_tol,
                   task_target, orders, depths, w, exact, damping, projected_damping, max_speed, speed_scale,
                   max_passes, out_q,
                   out_qdot, out_x, out_err)
    last = out_x.shape[1] - 1
    for i in range(n_tasks):
        if reaching[i]:
            d0 = out_x[i, last, 0] - targets[i, 0]
            d1 = out_x[i, last, 1] - targets[i, 1]
            d2 = out_x[i, last, 2] - targets[i, 2]
            d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            errors[i] = d
            metrics[i] = d - tolerances[i] if d > tolerances[i] else 0.0
        else:
            for k in range(last):
                column[k] = out_err[k + 1, i]
            errors[i] = _pairwise_sum(column, 0, last)
            metrics[i] = errors[i]
        if not math.isfinite(errors[i]):
            metrics[i] = math.inf
    for j in range(g.shape[0]):
        g[j] = _constraint_value(con_kind[j], con_task[j], con_point[j], con_value[j], lower, upper, out_q, out_x,
                                 metrics)
        if not math.isfinite(g[j]):
            g[j] = math.inf
    m = cost_index.shape[0]
    for j in range(m):
        terms[j] = cost_weights[j] * metrics[cost_index[j]]
    if balanced:
        cost = terms[0]
        for j in range(1, m):
            if not math.isnan(cost) and not terms[j] <= cost:  # numpy's max: the larger; a NaN wins
                cost = terms[j]
    else:
        cost = _pairwise_sum(terms, 0, m)
    if not (balanced and power > 0.0 and math.isfinite(cost) and cost > 0.0):
        return cost, cost
    for j in range(m):
        terms[j] = math.pow(terms[j] / cost, power)
    return cost, cost * math.pow(_pairwise_sum(terms, 0, m), 1.0 / power)


@dataclass(frozen=True)
class CompiledScore:
    """A problem's arrays for :func:`score_point`: ``rollout`` (the position kernel's fixed arguments), ``setup``
    (the candidate's split, the priorities and the scoring), ``n`` the length of a candidate and ``n_tasks``."""

    rollout: tuple[Any, ...]
    setup: tuple[Any, ...]
    n: int
    n_tasks: int
    n_constraints: int
    n_steps: int
    n_joints: int
    n_weights: int  # columns of the hierarchy weights: n_tasks (priorities), or the strict hierarchy's stacks
    n_terms: int  # terms of the cost

    def work(self) -> tuple[Array, ...]:
        """Fresh scratch arrays (one set per thread): weights (N, n_weights), gains (n_tasks,), a column (N,), the
        cost terms (n_terms,) and the rollout's q (N+1, n), q̇ (N, n), points (n_tasks, N+1, 3) and errors
        (N+1, n_tasks)."""
        n_steps, n, nt = self.n_steps, self.n_joints, self.n_tasks
        return (np.empty((n_steps, self.n_weights)), np.empty(nt), np.empty(n_steps), np.empty(self.n_terms),
                np.empty((n_steps + 1, n)), np.empty((n_steps, n)), np.empty((nt, n_steps + 1, 3)),
                np.empty((n_steps + 1, nt)))

    def score(self, x: ArrayLike, power: float = 0.0,
              work: tuple[Array, ...] | None = None) -> tuple[Evaluation, float]:
        """The :class:`Evaluation` of candidate ``x`` (n,) and its search value at ``power`` (:func:`score_point`;
        ``work`` from :meth:`work`, default fresh). A candidate of another length, or with a NaN or infinite entry,
        is refused (InputError), as the Python path refuses it."""
        y = np.ascontiguousarray(x, dtype=float)
        if y.shape != (self.n,) or not np.isfinite(y).all():
            raise InputError(f"a candidate must be {self.n} finite numbers (priority parameters, then log-gains), "
                             f"got {np.array2string(y, precision=4)}")
        errors, metrics, g = np.empty(self.n_tasks), np.empty(self.n_tasks), np.empty(self.n_constraints)
        cost, value = score_point(y, self.rollout, self.setup, float(power), self.work() if work is None else work,
                                  errors, metrics, g)
        return Evaluation(errors, metrics, float(cost), g), float(value)


def compiled_score(problem: Any, space: Any) -> CompiledScore | None:
    """:class:`CompiledScore` of ``problem`` searched in ``space`` (a
    :class:`~softprio.scenarios.space.SearchSpace`), or None when :func:`score_point` does not cover it: a task
    that is not a reaching or tracking task (the general kernel), or a ``tolerance`` constraint on a task that is
    not a reaching task."""
    plan = problem.plan
    if plan.general or not all(isinstance(t, ReachingTask | TrackingTask) for t in problem.tasks):
        return None
    constraints = _constraints(problem)
    if constraints is None:
        return None
    n_pri = int(space.n_priorities)
    fixed = np.zeros((1, 1)) if n_pri else np.ascontiguousarray(plan.weights(None)[0])
    profile = plan.profile
    log_low, log_high = np.log(space.gain_low), np.log(space.gain_high)  # the values SearchSpace.split clips to
    reaching = np.array([isinstance(t, ReachingTask) for t in problem.tasks], dtype=np.bool_)
    tolerances = np.array([t.tolerance if isinstance(t, ReachingTask) else 0.0 for t in problem.tasks])
    targets = np.stack([np.asarray(t.target, dtype=float) if isinstance(t, ReachingTask) else np.zeros(3)
                        for t in problem.tasks])
    setup = (np.ascontiguousarray(plan._basis), int(profile.n_rbf), float(profile.scale), float(profile.shift), n_pri,
             fixed, bool(space.learn_gains), float(log_low), float(log_high),
             np.ascontiguousarray(space.nominal_gains, dtype=float), reaching, tolerances, targets,
             np.ascontiguousarray(problem.cost_index, dtype=np.int64),
             np.ascontiguousarray(problem.cost_weights, dtype=float),
             problem.scenario.cost.aggregate == "balanced", *constraints)
    rollout = (plan.q0, float(plan.dt), int(plan.n_steps), plan._lower, plan._upper, plan._ch_fixed, plan._ch_dh,
               plan._ch_prism, plan._ch_mult, plan._ch_off, plan._ch_off_cos, plan._ch_off_sin, plan._ch_jidx,
               plan._ch_len, plan._ch_last_moves, plan._task_chain, plan._task_prefix, plan.references,
               plan.feedforward, plan.tolerances, plan.targets, plan.structure.orders, plan.structure.depths,
               plan.form == "exact", float(plan.damping), float(plan.projected_damping), float(plan._speed_ref),
               plan._speed_scale,
               int(plan.max_passes))
    n_tasks = len(problem.tasks)
    return CompiledScore(
        tuple(np.ascontiguousarray(a) if isinstance(a, np.ndarray) else a for a in rollout), setup, space.n, n_tasks,
        n_constraints=problem.n_constraints, n_steps=int(plan.n_steps), n_joints=int(plan.q0.shape[0]),
        n_weights=n_tasks if n_pri else int(plan.structure.depths.shape[0]), n_terms=len(problem.cost_index))


def _constraints(problem: Any) -> tuple[NDArray[np.int64], NDArray[np.int64], Array, Array] | None:
    """The A-level constraints packed for :func:`score_point`: kinds, task indices, centres or targets (m, 3) and
    radii or bounds (m,); None for a constraint it does not cover."""
    m = problem.n_constraints
    kinds, tasks, points, values = np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int64), np.zeros((m, 3)), \
        np.zeros(m)
    for j, spec in enumerate(problem.scenario.constraints):
        kinds[j] = _KINDS[spec.type]
        if spec.type == "joint_limits":
            continue
        i = problem.task_names.index(str(spec.task))
        tasks[j] = i
        if kinds[j] == NEAREST:
            centre, radius = problem._centers[j]
            points[j], values[j] = centre, radius
        elif kinds[j] == FINAL_DISTANCE:
            task = problem.tasks[i]
            if not isinstance(task, ReachingTask):
                return None
            points[j] = task.target
            values[j] = spec.radius if spec.radius is not None else task.tolerance
        else:
            values[j] = float(spec.max or 0.0)
    return kinds, tasks, points, values


@dataclass(frozen=True)
class Scorer:
    """The :class:`Evaluation` of a candidate x of ``space`` on ``problem`` (call it): the compiled score where it
    covers the problem (``compiled``; the same numbers, without the interpreter's lock), else ``problem.evaluate``
    of ``space.split(x)``. Safe to call from several threads at once."""

    problem: Any
    space: Any
    compiled: CompiledScore | None

    @classmethod
    def of(cls, problem: Any, space: Any) -> Scorer:
        return cls(problem, space, compiled_score(problem, space))

    def __call__(self, x: Array) -> Evaluation:
        if self.compiled is not None:
            return self.compiled.score(x)[0]
        params, gains = self.space.split(x)
        return self.problem.evaluate(params, gains)
