"""A trajectory-optimisation oracle: the best joint trajectory found with no controller structure at all.

The rollout's motion model is kept exactly: from q_0 (the scenario's start),

    q_{k+1} = clip(q_k + Δt u_k, q_lo, q_hi),    |u_k,j| ≤ b_j,    k = 0 … N − 1,

with u_k the commanded joint velocities [rad/s, m/s] and b the per-joint speed bounds of the controller (its
``max_joint_speed``, or the robot's velocity limit where lower). The decision variables are all of u, shape
(N, n). Every u inside its box gives a trajectory that keeps the joint limits and the speed bound, so whatever
the optimiser returns is a trajectory the robot could execute; it is scored by the problem's own
:meth:`~softprio.scenarios.problem.Problem.evaluate_outputs`, exactly as a learned rollout is. A feasible
oracle therefore bounds the best achievable cost **from above**, while the per-step bound of
:mod:`softprio.scenarios.bounds` bounds it from below.

The objective minimised (by scipy's L-BFGS-B, whose box is the speed bound) is the B-level cost made smooth,
plus quadratic penalties for the A-level constraints:

- tracking metrics Σ_{k=1..N} √(‖x_d,k − x_k‖² + ε²), ε = 1 µm (so the gradient exists at zero error);
- ``balanced`` (max_i w_i m_i) by the log-sum-exp τ log Σ_i exp(w_i m_i / τ), which exceeds the max by at most
  τ log n; τ shrinks over the stages;
- ``feature_point`` / ``pass_through`` (min_k ‖p_k − c‖ ≤ r): the step k* at which the start trajectory comes
  closest is fixed, and ρ max(0, ‖p_k* − c‖ − r/2)² penalises it (a margin of half the radius);
- ``tolerance`` (final distance ≤ r): ρ max(0, ‖p_N − x_goal‖ − r/2)²;
- ``max_error`` (metric ≤ m): ρ max(0, metric − 0.9 m)²;
- ``joint_limits``: held by the motion model.

The penalty weight ρ grows over three stages, each a warm-started L-BFGS-B run. The stages work on the
configurations q_1 … q_N themselves (box: the joint limits), with the speed bound as one more penalty,
ρ_v Σ max(0, |q_{k+1} − q_k| − Δt b)²: there each configuration enters only its own step's error, a far better
conditioned problem than the velocities, whose every entry moves all later steps. The velocities joining the
result, clipped to the bound, then start a last run in the velocities through the exact motion model, whose
gradient comes from a backward pass (a clipped joint passes none). All gradients are analytic, from the position
Jacobians. Several starts are run: the TTC and learned trajectories (their recorded joint velocities) and
standing still. The best feasible result is the oracle; if no start ends feasible there is none. Being found
by a local optimiser with an iteration budget, the oracle is an upper bound: a longer search may lower it.

Only scenarios whose costed tasks are all tracking tasks get an oracle (reaching costs are bounded by their
final-configuration optimum already); orientation, pose and posture tasks are not handled.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.optimize import minimize as scipy_minimize

from softprio.scenarios.problem import Evaluation, Problem
from softprio.tasks import ReachingTask, TrackingTask

Array = NDArray[np.float64]

__all__ = ["Oracle", "oracle_unsupported", "trajectory_oracle"]

_EPS = 1e-6  # smoothing of the tracking norm [m]
_STAGES = ((1e2, 0.05), (1e4, 0.01), (1e6, 0.002))  # (penalty weight ρ [1/m], τ as a fraction of the cost)
_SPEED_PENALTY = 1e2  # weight of the speed penalty (configuration stages) relative to ρ [m⁻² → rad⁻²]
_SPEED_TOL = 1e-9  # relative slack of the speed check on the result (rounding of (q_{k+1} − q_k)/Δt)


@dataclass(frozen=True)
class Oracle:
    """The oracle of one scenario.

    Attributes:
        cost: the B-level cost of the best feasible trajectory found (the scenario's units).
        errors: its task errors by name [m].
        method: how it was found (solver, variables, starts).
        seconds: wall time [s].
        q: its joint trajectory, shape (N + 1, n) [rad, m].
        evaluation: its full score.
        starts: per start, ``{"start", "start_cost", "cost", "feasible", "iterations"}`` (the start trajectory's
            cost, and the optimised one's).
        chosen: which trajectory is the oracle: ``"<start>, optimised"``, or ``"<start>, as given"`` when no
            optimised one beat a feasible start.
    """

    cost: float
    errors: dict[str, float]
    method: str
    seconds: float
    q: Array
    evaluation: Evaluation
    starts: list[dict[str, object]] = field(default_factory=list)
    chosen: str = ""

    def record(self) -> dict[str, object]:
        """The ``"oracle"`` entry of ``result.json``."""
        return {"cost": float(self.cost), "errors": dict(self.errors), "method": self.method,
                "seconds": float(self.seconds), "chosen": self.chosen, "starts": list(self.starts)}


def oracle_unsupported(problem: Problem) -> str | None:
    """Why ``problem`` gets no oracle (a sentence), or None when it gets one."""
    if problem.plan.general:
        return "the oracle handles position tasks only (this scenario has orientation, pose or posture tasks)"
    costed = [problem.tasks[i] for i in problem.cost_index]
    if not all(isinstance(t, TrackingTask) for t in costed):
        return "the oracle takes tracking costs only, and this cost has reaching tasks"
    return None


@njit(cache=True, nogil=True)
def _forward(q0: Array, u: Array, dt: float, lo: Array, hi: Array, q: Array,
             free: Array) -> None:  # pragma: no cover - compiled
    """q (N+1, n) from q0 and u (N, n) through the clipped motion model; free[k, j] = 1.0 where step k of joint j
    was not clipped (0.0 where it was)."""
    n_steps, n = u.shape
    for j in range(n):
        q[0, j] = q0[j]
    for k in range(n_steps):
        for j in range(n):
            v = q[k, j] + dt * u[k, j]
            if v > hi[j]:
                q[k + 1, j] = hi[j]
                free[k, j] = 0.0
            elif v < lo[j]:
                q[k + 1, j] = lo[j]
                free[k, j] = 0.0
            else:
                q[k + 1, j] = v
                free[k, j] = 1.0


@njit(cache=True, nogil=True)
def _backward(gq: Array, free: Array, dt: float, gu: Array) -> None:  # pragma: no cover - compiled
    """∂F/∂u (N, n) from ∂F/∂q (N+1, n) (explicit dependence) through the motion model."""
    n_steps, n = gu.shape
    for j in range(n):
        lam = gq[n_steps, j]
        for k in range(n_steps - 1, -1, -1):
            lam *= free[k, j]
            gu[k, j] = dt * lam
            lam += gq[k, j]


class _Objective:
    """The smoothed, penalised objective F(u) and its gradient (see the module docstring)."""

    def __init__(self, problem: Problem, anchors: dict[int, int]) -> None:
        plan = problem.plan
        self.problem = problem
        self.plan = plan
        self.n_steps, self.n = plan.n_steps, plan.robot.n_joints
        self.lo, self.hi = plan._lower, plan._upper
        self.q0 = plan.q0
        self.dt = plan.dt
        self.refs = plan.references  # (T, N+1, 3)
        self.cost_index = problem.cost_index
        self.w = problem.cost_weights
        self.balanced = problem.scenario.cost.aggregate == "balanced"
        self.anchors = anchors  # constraint index -> step k* (feature_point, pass_through)
        self.rho = 1.0
        self.rho_speed = 1.0
        self.tau = 1.0
        self.top = 0.0
        self.speed = plan.joint_speed_bounds
        n1 = self.n_steps + 1
        self.q = np.empty((n1, self.n))
        self.free = np.empty((self.n_steps, self.n))
        self.gu = np.empty((self.n_steps, self.n))

    def trajectory(self, u: Array) -> Array:
        _forward(self.q0, u.reshape(self.n_steps, self.n), self.dt, self.lo, self.hi, self.q, self.free)
        return self.q.copy()

    def _kinematics(self) -> None:
        self.pos, self.jac = self.plan.trajectory_kinematics(self.q)

    def metric_terms(self, i: int) -> tuple[float, Array]:
        """Task i's metric (smoothed) and its gradient with respect to q (N+1, n)."""
        task = self.plan.tasks[i]
        g = np.zeros((self.n_steps + 1, self.n))
        if isinstance(task, ReachingTask):
            diff = self.pos[-1, i] - task.target
            d = float(np.sqrt(diff @ diff + _EPS**2))
            if d <= task.tolerance:
                return 0.0, g
            g[-1] = self.jac[-1, i].T @ (diff / d)
            return d - task.tolerance, g
        diff = self.pos[1:, i] - self.refs[i, 1:]  # (N, 3)
        d = np.sqrt(np.einsum("kc,kc->k", diff, diff) + _EPS**2)
        g[1:] = np.einsum("kcj,kc->kj", self.jac[1:, i], diff / d[:, None])
        return float(d.sum()), g

    def __call__(self, u: Array) -> tuple[float, Array]:
        """F and ∂F/∂u at joint velocities u (N·n,) through the motion model."""
        _forward(self.q0, u.reshape(self.n_steps, self.n), self.dt, self.lo, self.hi, self.q, self.free)
        value, gq = self.terms()
        _backward(gq, self.free, self.dt, self.gu)
        return value, self.gu.ravel().copy()

    def in_positions(self, x: Array) -> tuple[float, Array]:
        """F plus the speed penalty ρ_v Σ max(0, |q_{k+1} − q_k| − Δt b)², and the gradient, at the configurations
        q_1 … q_N (N·n,) themselves (q_0 fixed)."""
        self.q[0] = self.q0
        self.q[1:] = x.reshape(self.n_steps, self.n)
        value, gq = self.terms()
        step = np.diff(self.q, axis=0)
        excess = np.abs(step) - self.dt * self.speed
        over = np.maximum(excess, 0.0)
        value += self.rho_speed * float(np.sum(over**2))
        push = 2.0 * self.rho_speed * over * np.sign(step)
        gq[1:] += push
        gq[:-1] -= push
        return value, gq[1:].ravel().copy()

    def terms(self) -> tuple[float, Array]:
        """F and ∂F/∂q (N+1, n) at the configurations ``self.q``."""
        self._kinematics()
        gq = np.zeros((self.n_steps + 1, self.n))
        metrics: dict[int, tuple[float, Array]] = {}

        def metric(i: int) -> tuple[float, Array]:
            if i not in metrics:
                metrics[i] = self.metric_terms(i)
            return metrics[i]

        terms = [metric(int(i)) for i in self.cost_index]
        vals = np.array([self.w[j] * m for j, (m, _) in enumerate(terms)])
        self.top = float(vals.max())  # the largest weighted metric: the scale of the log-sum-exp's temperature
        if self.balanced and len(vals) > 1:
            top = float(vals.max())
            ex = np.exp((vals - top) / self.tau)
            value = top + self.tau * float(np.log(ex.sum()))
            coef = self.w * ex / ex.sum()
        else:
            value = float(vals.sum())
            coef = self.w
        for c, (_, g) in zip(coef, terms, strict=True):
            gq += c * g
        names = self.problem.task_names
        for j, spec in enumerate(self.problem.scenario.constraints):
            if spec.type == "joint_limits":
                continue
            i = names.index(str(spec.task))
            if spec.type in ("feature_point", "pass_through", "tolerance"):
                if spec.type == "tolerance":
                    k, center = self.n_steps, np.asarray(self.plan.tasks[i].target, dtype=float)
                    radius = spec.radius if spec.radius is not None else self.plan.tasks[i].tolerance
                else:
                    k = self.anchors[j]
                    center, radius = self.problem._centers[j]
                diff = self.pos[k, i] - center
                d = float(np.sqrt(diff @ diff + _EPS**2))
                excess = d - 0.5 * radius
                if excess > 0.0:
                    value += self.rho * excess**2
                    gq[k] += 2.0 * self.rho * excess * (self.jac[k, i].T @ (diff / d))
            else:  # max_error on the task's metric
                m, g = metric(i)
                excess = m - 0.9 * float(spec.max or 0.0)
                if excess > 0.0:
                    value += self.rho * excess**2
                    gq += 2.0 * self.rho * excess * g
        return value, gq


def _score(problem: Problem, q: Array) -> Evaluation:
    """The problem's own score of a joint trajectory q (N+1, n)."""
    plan = problem.plan
    pos, _ = plan.trajectory_kinematics(q)
    points = np.ascontiguousarray(pos.transpose(1, 0, 2))  # (T, N+1, 3)
    errors = np.linalg.norm(plan.references - points, axis=2).T  # (N+1, T)
    return problem.evaluate_outputs(q, points, errors)


def executable(problem: Problem, q: Array) -> bool:
    """Whether the joint trajectory q (N+1, n) starts at q0, keeps the joint limits and the speed bound."""
    plan = problem.plan
    if q.shape != (plan.n_steps + 1, plan.robot.n_joints) or not np.all(np.isfinite(q)):
        return False
    speed = np.abs(np.diff(q, axis=0)) / plan.dt
    return bool(np.array_equal(q[0], plan.q0) and np.all(q >= plan._lower) and np.all(q <= plan._upper)
                and np.all(speed <= plan.joint_speed_bounds * (1.0 + _SPEED_TOL)))


def _closest_approach(problem: Problem, q: Array) -> dict[int, tuple[int, float]]:
    """Per pass-through constraint (feature_point, pass_through): the step k ≥ 1 at which trajectory q (N+1, n)
    comes closest to its centre, and that distance minus the radius (≤ 0: the constraint holds)."""
    points, _ = problem.plan.trajectory_kinematics(q)
    out: dict[int, tuple[int, float]] = {}
    for j, spec in enumerate(problem.scenario.constraints):
        if spec.type in ("feature_point", "pass_through"):
            i = problem.task_names.index(str(spec.task))
            center, radius = problem._centers[j]
            d = np.linalg.norm(points[1:, i] - center, axis=1)  # q_0 is fixed: steps 1 … N only
            k = int(np.argmin(d))
            out[j] = (k + 1, float(d[k] - radius))
    return out


def _reference_approach(problem: Problem) -> dict[int, int]:
    """Per pass-through constraint, the step k ≥ 1 at which the task's reference comes closest to the centre."""
    out: dict[int, int] = {}
    for j, spec in enumerate(problem.scenario.constraints):
        if spec.type in ("feature_point", "pass_through"):
            i = problem.task_names.index(str(spec.task))
            center, _ = problem._centers[j]
            out[j] = 1 + int(np.argmin(np.linalg.norm(problem.plan.references[i, 1:] - center, axis=1)))
    return out


def _anchors(own: dict[int, tuple[int, float]], others: list[dict[int, tuple[int, float]]],
             reference: dict[int, int]) -> dict[int, int]:
    """The step k* of each pass-through constraint for one start: where the start itself meets the constraint,
    else where the given start that comes closest comes closest (``others``), else, with no given start, where
    the task's reference comes closest."""
    out: dict[int, int] = {}
    for j, (k, gap) in own.items():
        if gap > 0.0:
            k = min((o[j] for o in others), key=lambda kg: kg[1])[0] if others else reference[j]
        out[j] = k
    return out


def _stage(obj: _Objective, fun: Callable[[Array], tuple[float, Array]], x: Array, rho: float, tau_frac: float,
           bounds: list[tuple[float, float]], max_iter: int) -> tuple[Array, int]:
    """One warm-started L-BFGS-B run of ``fun`` with penalty weight ρ and temperature τ = tau_frac × the largest
    weighted metric at the start."""
    obj.rho, obj.rho_speed = rho, rho * _SPEED_PENALTY
    fun(x)
    obj.tau = max(tau_frac * obj.top, 1e-12)
    res = scipy_minimize(fun, x, jac=True, method="L-BFGS-B", bounds=bounds,
                         options={"maxiter": max_iter, "maxcor": 20, "ftol": 1e-13, "gtol": 1e-11})
    lo, hi = np.array([a for a, _ in bounds]), np.array([c for _, c in bounds])
    return np.clip(res.x, lo, hi), int(res.nit)


def _solve(obj: _Objective, u: Array, box: list[tuple[float, float]], max_iter: int) -> tuple[Array, int]:
    """From joint velocities u (N·n,): the penalty stages over the configurations (speed bound as a penalty; well
    conditioned, each configuration enters its own step's error), then the velocities that join them (clipped
    to the bound) polished in the exact motion model. Returns the velocities and the iterations spent."""
    n_steps, n = obj.n_steps, obj.n
    x = obj.trajectory(u)[1:].ravel()
    limits = [(float(a), float(c)) for _ in range(n_steps) for a, c in zip(obj.lo, obj.hi, strict=True)]
    iterations = 0
    for rho, tau_frac in _STAGES:
        x, nit = _stage(obj, obj.in_positions, x, rho, tau_frac, limits, max_iter)
        iterations += nit
    q = np.vstack([obj.q0, x.reshape(n_steps, n)])
    u = np.clip(np.diff(q, axis=0) / obj.dt, -obj.speed, obj.speed).ravel()
    rho, tau_frac = _STAGES[-1]
    u, nit = _stage(obj, obj, u, rho, tau_frac, box, max_iter)
    return u, iterations + nit


def trajectory_oracle(problem: Problem, starts: dict[str, Array], max_iter: int = 1000) -> Oracle | None:
    """The oracle of ``problem`` (see the module docstring), or None when no start ends feasible.

    Args:
        problem: a scenario's problem (position tasks, tracking cost: :func:`oracle_unsupported` is None).
        starts: named joint-velocity trajectories (N, n) to start from, e.g. the TTC and learned rollouts'
            ``qdot``; standing still (zeros) is always added.
        max_iter: L-BFGS-B iterations per stage (four stages per start).
    """
    from softprio.errors import ConfigError

    why = oracle_unsupported(problem)
    if why is not None:
        raise ConfigError(f"scenario {problem.scenario.name!r}: no oracle: {why}")
    t0 = time.perf_counter()
    plan = problem.plan
    n_steps, n = plan.n_steps, plan.robot.n_joints
    b = plan.joint_speed_bounds
    box = [(-float(b[j]), float(b[j])) for _ in range(n_steps) for j in range(n)]
    all_starts = {**starts, "still": np.zeros((n_steps, n))}
    best: tuple[float, Array, Evaluation] | None = None
    chosen = ""
    report: list[dict[str, object]] = []
    for name, u0 in all_starts.items():
        if np.shape(u0) != (n_steps, n):
            raise ConfigError(f"oracle start {name!r} has shape {np.shape(u0)}, expected ({n_steps}, {n})")
    probe = _Objective(problem, {})
    approach = {name: _closest_approach(problem, probe.trajectory(np.clip(u0, -b, b).ravel()))
                for name, u0 in all_starts.items()}
    reference = _reference_approach(problem)
    for name, u0 in all_starts.items():
        u = np.clip(np.asarray(u0, dtype=float), -b, b).ravel()
        given = [v for key, v in approach.items() if key != "still"]
        obj = _Objective(problem, _anchors(approach[name], given, reference))
        q_start = obj.trajectory(u)
        ev_start = _score(problem, q_start)
        u, iterations = _solve(obj, u, box, max_iter)
        q = obj.trajectory(u)
        ev = _score(problem, q)
        ok = ev.feasible and executable(problem, q)
        report.append({"start": name, "start_cost": float(ev_start.cost), "cost": float(ev.cost), "feasible": bool(ok),
                       "iterations": iterations})
        # The start's own trajectory is a candidate too: the oracle is never worse than a trajectory it was given.
        start_ok = ev_start.feasible and executable(problem, q_start)
        for label, cand_q, cand in ((f"{name}, optimised", q, ev if ok else None),
                                    (f"{name}, as given", q_start, ev_start if start_ok else None)):
            if cand is not None and (best is None or cand.cost < best[0]):
                best = (float(cand.cost), cand_q, cand)
                chosen = label
    if best is None:
        return None
    cost, q, ev = best
    names = problem.task_names
    method = (f"L-BFGS-B (scipy), analytic gradients: {len(_STAGES)} penalty stages on the configurations "
              f"({n_steps}×{n}), then the joint velocities in the exact motion model; starts: {', '.join(all_starts)}")
    return Oracle(cost, {nm: float(e) for nm, e in zip(names, ev.errors, strict=True)}, method,
                  time.perf_counter() - t0, q, ev, report, chosen)
