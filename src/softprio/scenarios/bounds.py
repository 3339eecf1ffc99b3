"""Lower bounds that no controller can beat, to judge learned results against.

- **Reaching** (every costed and constrained task is a reaching task): the best *final configuration* within the
  joint limits, found by direct constrained optimisation (SLSQP from many seeded starts and from the learned
  final configuration). A controller ends in some configuration within the limits, so its cost is at least this.
  ``sum``: min Σ w_i m_i(q); ``balanced``: min t s.t. w_i m_i(q) ≤ t; A-level tolerance and max-error constraints
  are kept, pass-through constraints (which may hold at any earlier time) are dropped.
- **Tracking**: per-step optima of the same cost. For ``sum``: Σ_k min_q Σ_i w_i e_i,k(q); for ``balanced``,
  the Lagrangian dual bound max_λ Σ_k min_q Σ_i λ_i w_i e_i,k(q) over λ on the simplex (max_i E_i ≥ Σ λ_i E_i
  for every λ; the dual is concave in λ, and for two tasks its maximum is sought by false position on its slope).
  A-level constraints are dropped.
  Each step is optimised on its own (L-BFGS-B warm-started from the previous step's optimum), ignoring that
  consecutive configurations must be joined by a motion: a loose bound for conflicting tasks, and a bound only as
  far as the local optimiser finds each step's optimum.

Only the costed tasks enter a bound; the others are free. A cost mixing reaching and tracking tasks gets no bound.
Both bounds come from local optimisers started from many points: they bound what a controller can reach as far as
those optimisers find the optimum. A local optimiser can miss it, so every rollout given as a candidate (the learned
one, every strict hierarchy, the oracle) caps the bound by construction: a step's (or the final configuration's)
value is never above the candidates' there, and the bound is never above any candidate's cost.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize as scipy_minimize

from softprio.scenarios.problem import Problem
from softprio.tasks import ReachingTask

Array = NDArray[np.float64]

_EPS = 1e-7  # smoothing of the norm at zero [m]: |d| <= sqrt(d² + ε²) <= |d| + ε


@dataclass(frozen=True)
class LowerBound:
    """A lower bound on the scenario's B-level cost.

    Attributes:
        cost: the bound (same units as the cost).
        kind: ``"final-configuration"`` or ``"per-step"``.
        errors: per costed task, the task's metric at the bounding solution (for reaching; per-step sums for
            tracking at the best λ).
    """

    cost: float
    kind: str
    errors: dict[str, float]


def _exact_distances(problem: Problem, q: Array, idx: list[int], targets: Array) -> Array:
    """True (unsmoothed) distances of the points ``idx`` at q to their targets [m]: what a bound reports."""
    pos, _ = problem.plan.kinematics(q)
    return np.asarray(np.linalg.norm(pos[idx] - targets, axis=1))


def _distances(problem: Problem, q: Array, idx: list[int], targets: Array) -> tuple[Array, Array]:
    """Distances of the points ``idx`` at q to their targets, smoothed by ε (see ``_EPS``) [m], and their
    gradients (what the optimisers see)."""
    pos, jac = problem.plan.kinematics(q)
    diff = pos[idx] - targets
    d = np.sqrt(np.sum(diff**2, axis=1) + _EPS**2)
    grad = np.einsum("ti,tij->tj", diff / d[:, None], jac[idx])
    return d, grad


def reaching_bound(problem: Problem, n_starts: int = 12, q_hint: Array | None = None,
                   candidates: Sequence[Array] = ()) -> LowerBound:
    """Best final configuration within the joint limits (see the module docstring). ``candidates``: final
    configurations of rollouts (n,); each one that keeps the constraints caps the bound at its own cost."""
    sc = problem.scenario
    names = problem.task_names
    constrained = [c for c in sc.constraints if c.type in ("tolerance", "max_error")]
    idx = sorted({*problem.cost_index.tolist(), *[names.index(str(c.task)) for c in constrained]})
    tasks = [problem.tasks[i] for i in idx]
    targets = np.stack([np.asarray(t.target) for t in tasks])
    tol = np.array([t.tolerance for t in tasks])
    slot = {i: k for k, i in enumerate(idx)}
    cost_slots = [slot[i] for i in problem.cost_index]
    w = problem.cost_weights
    balanced = sc.cost.aggregate == "balanced"
    lo, hi = problem.robot.joint_limits[:, 0], problem.robot.joint_limits[:, 1]
    n = problem.robot.n_joints

    def dist(q: Array) -> tuple[Array, Array]:
        return _distances(problem, q, idx, targets)

    def metric(q: Array) -> tuple[Array, Array]:
        """B-level metrics max(0, d − tolerance) and their gradients."""
        d, g = dist(q)
        over = d - tol
        return np.maximum(over, 0.0), np.where((over > 0)[:, None], g, 0.0)

    # Inequalities c(x) >= 0 as (value, gradient) functions of x.
    ineqs: list[Callable[..., tuple[float, Array]]] = []
    for c in constrained:
        k = slot[names.index(str(c.task))]
        if c.type == "tolerance":
            r = c.radius if c.radius is not None else float(tol[k])
            ineqs.append(lambda x, k=k, r=r: (r - dist(x[:n])[0][k], -dist(x[:n])[1][k]))
        else:
            m_max = float(c.max or 0.0)
            ineqs.append(lambda x, k=k, m_max=m_max: (m_max - metric(x[:n])[0][k], -metric(x[:n])[1][k]))
    if balanced:
        for j, k in enumerate(cost_slots):
            ineqs.append(lambda x, j=j, k=k: (x[n] - w[j] * metric(x[:n])[0][k], -w[j] * metric(x[:n])[1][k]))

    def pad(grad_q: Array, dt: float = 0.0) -> Array:
        return np.r_[grad_q, dt] if balanced else grad_q

    cons = []
    for j, fn in enumerate(ineqs):
        is_cost = balanced and j >= len(constrained)
        cons.append({"type": "ineq", "fun": lambda x, fn=fn: float(fn(x)[0]),
                     "jac": lambda x, fn=fn, is_cost=is_cost: pad(fn(x)[1], 1.0 if is_cost else 0.0)})

    def objective(x: Array) -> tuple[float, Array]:
        if balanced:
            return float(x[n]), pad(np.zeros(n), 1.0)
        m, g = metric(x[:n])
        return float(sum(w[j] * m[k] for j, k in enumerate(cost_slots))), sum(
            (w[j] * g[k] for j, k in enumerate(cost_slots)), np.zeros(n))

    def cost_of(q: Array) -> float:
        m, _ = metric(q)
        vals = [w[j] * m[k] for j, k in enumerate(cost_slots)]
        return float(max(vals) if balanced else sum(vals))

    def feasible(q: Array) -> bool:
        x = np.r_[q, cost_of(q)] if balanced else q
        return all(fn(x)[0] >= -1e-9 for fn in ineqs)

    rng = np.random.default_rng(sc.seed)
    # random starts inside the limits; a joint without limits (continuous) is sampled over one turn
    lo_s = np.where(np.isfinite(lo), lo, np.maximum(-np.pi, np.minimum(hi, np.pi) - 2 * np.pi))
    hi_s = np.where(np.isfinite(hi), hi, lo_s + 2 * np.pi)
    starts = [problem.q0, *([q_hint] if q_hint is not None else []), *rng.uniform(lo_s, hi_s, size=(n_starts, n))]
    bnds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(lo, hi, strict=True)]
    bnds += [(0.0, None)] if balanced else []
    best_val, best_q = np.inf, problem.q0
    for q_start in starts:
        x0 = np.r_[q_start, cost_of(q_start)] if balanced else np.asarray(q_start, dtype=float)
        res = scipy_minimize(objective, x0, jac=True, bounds=bnds, constraints=cons, method="SLSQP",
                             options={"maxiter": 300, "ftol": 1e-14})
        q = np.clip(res.x[:n], lo, hi)
        val = cost_of(q)
        if feasible(q) and val < best_val:
            best_val, best_q = val, q
    def exact_cost(q: Array) -> tuple[float, Array]:
        over = np.maximum(_exact_distances(problem, q, idx, targets) - tol, 0.0)
        vals = [w[j] * over[k] for j, k in enumerate(cost_slots)]
        return float(max(vals) if balanced else sum(vals)), over

    # The bound counts the true (unsmoothed) distances; a rollout's own final configuration caps it (the optimiser
    # is local: what a controller reached is reachable).
    found = [(*exact_cost(best_q), best_q)] if np.isfinite(best_val) else []
    found += [(*exact_cost(np.asarray(q)), np.asarray(q)) for q in candidates if feasible(np.asarray(q))]
    if not found:  # no start ended feasible: no bound
        return LowerBound(float("inf"), "final-configuration", {names[i]: float("nan") for i in problem.cost_index})
    best_val, over, _ = min(found, key=lambda f: f[0])
    return LowerBound(best_val, "final-configuration", {names[i]: float(over[slot[i]]) for i in problem.cost_index})


def _per_step_sum(problem: Problem, lam: Array, q_seed: Array, candidates: Sequence[Array] = ()
                  ) -> tuple[float, Array]:
    """Σ_k min_q Σ_i lam_i e_i,k(q) over the costed tasks.

    Step k starts from the previous step's minimiser (and k = 1 also from ``q_seed[1]``). The configurations of
    ``candidates`` (joint trajectories (N+1, n) of rollouts) at step k compete with the optimiser's: the local
    optimiser may miss a step's optimum, but never reports more than a rollout reached, so the sum is at most
    Σ_i lam_i E_i of every candidate. Returns the sum and the per-task sums, both of the true (unsmoothed) errors.
    """
    idx = problem.cost_index.tolist()
    refs = problem.plan.references[idx]  # (c, N+1, 3)
    lo, hi = problem.robot.joint_limits[:, 0], problem.robot.joint_limits[:, 1]
    bnds = list(zip(lo, hi, strict=True))
    total = 0.0
    per_task = np.zeros(len(idx))
    q_prev = problem.q0.copy()
    for k in range(1, refs.shape[1]):

        def fun(q: Array, k: int = k) -> tuple[float, Array]:
            d, g = _distances(problem, q, idx, refs[:, k])
            return float(lam @ d), lam @ g

        starts = (q_prev, q_seed[k]) if k == 1 else (q_prev,)
        best = None
        for start in starts:
            res = scipy_minimize(fun, start, jac=True, bounds=bnds, method="L-BFGS-B",
                                 options={"maxiter": 100, "ftol": 1e-13, "gtol": 1e-10})
            if best is None or res.fun < best.fun:
                best = res
        assert best is not None
        q_prev = best.x
        exact = _exact_distances(problem, best.x, idx, refs[:, k])  # the bound counts the true errors
        for cand in candidates:
            other = _exact_distances(problem, cand[k], idx, refs[:, k])
            if float(lam @ other) < float(lam @ exact):
                exact, q_prev = other, np.asarray(cand[k], dtype=float)
        total += float(lam @ exact)
        per_task += exact
    return total, per_task


def tracking_bound(problem: Problem, q_hint: Array, max_duals: int = 5, candidates: Sequence[Array] = ()
                   ) -> LowerBound:
    """Per-step optima of the tracking cost (see the module docstring); ``q_hint`` (N+1, n) seeds the first step.

    For a balanced cost of two tasks the weighting λ = (a, 1 − a) is searched: every a gives a valid bound D(a),
    D is concave, and its slope at a is w_1 E_1(a) − w_2 E_2(a) (the per-task sums at the minimisers). The slope's
    root is bracketed in [0, 1] and found by the Illinois variant of false position, at most ``max_duals``
    evaluations of D; the bound is the best D found. ``candidates``: rollouts' joint trajectories (N+1, n), which
    cap every D, so that the bound never exceeds what one of them reached (see :func:`_per_step_sum`).
    """
    names = problem.task_names
    w = problem.cost_weights
    c = len(w)
    if problem.scenario.cost.aggregate != "balanced" or c == 1:
        val, per = _per_step_sum(problem, w, q_hint, candidates)
        errors = {names[i]: float(p) for i, p in zip(problem.cost_index, per, strict=True)}
        return LowerBound(val, "per-step", errors)
    if c != 2:
        lam = np.full(c, 1.0 / c)
        best_val, best_per = _per_step_sum(problem, lam * w, q_hint, candidates)
    else:
        cache: dict[float, tuple[float, Array]] = {}

        def slope(a: float) -> float:
            cache[a] = _per_step_sum(problem, np.array([a, 1.0 - a]) * w, q_hint, candidates)
            per = cache[a][1]
            return float(w[0] * per[0] - w[1] * per[1])

        # D'(0) ≥ 0 and D'(1) ≤ 0 without evaluating them (at a = 0 only task 2 counts, so task 1's error is
        # at its largest); start at the middle.
        lo_a, hi_a, s_lo, s_hi = 0.0, 1.0, None, None
        a = 0.5
        side = 0
        for _ in range(max_duals):
            if a in cache:  # false position came back to a point it has (a slope of exactly 0 there)
                break
            s = slope(a)
            if s > 0.0:
                lo_a, s_lo = a, s
                if side == 1 and s_hi is not None:
                    s_hi *= 0.5  # Illinois: halve the stale end's slope
                side = 1
            else:
                hi_a, s_hi = a, s
                if side == -1 and s_lo is not None:
                    s_lo *= 0.5
                side = -1
            if s_lo is not None and s_hi is not None and s_lo != s_hi:
                a = lo_a + (hi_a - lo_a) * s_lo / (s_lo - s_hi)
            else:
                a = 0.5 * (lo_a + hi_a)
            if hi_a - lo_a < 1e-3 or s == 0.0:
                break
        best_a = max(cache, key=lambda b: cache[b][0])
        best_val, best_per = cache[best_a]
    errors = {names[i]: float(p) for i, p in zip(problem.cost_index, best_per, strict=True)}
    return LowerBound(best_val, "per-step", errors)


def lower_bound(problem: Problem, q_hint: Array, candidates: Sequence[Array] = ()) -> LowerBound | None:
    """The scenario's lower bound, or None when the costed tasks mix reaching and tracking, or a task is an
    orientation, pose or posture task (no bound computed).

    ``q_hint`` is a joint trajectory (N+1, n) of a rollout, used as extra starts; it and ``candidates`` (more
    rollouts' joint trajectories: the strict hierarchies, the oracle) cap the bound, which is thus never above what
    one of them reached (the optimisers are local; see the module docstring).
    """
    trajectories = [np.asarray(q_hint), *[np.asarray(c) for c in candidates]]
    if problem.plan.general:
        return None  # the per-step bounds are for position tasks
    sc = problem.scenario
    names = problem.task_names
    involved = set(problem.cost_index.tolist()) | {names.index(str(c.task)) for c in sc.constraints
                                                   if c.type in ("tolerance", "max_error")}
    reaching = [isinstance(problem.tasks[i], ReachingTask) for i in involved]
    if all(reaching):
        return reaching_bound(problem, q_hint=q_hint[-1], candidates=[q[-1] for q in trajectories])
    if any(isinstance(problem.tasks[i], ReachingTask) for i in problem.cost_index):
        return None
    return tracking_bound(problem, q_hint, candidates=trajectories)
