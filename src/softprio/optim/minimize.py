"""``minimize``: the constrained (1+1)-CMA-ES run to its end, with a feasibility phase for infeasible starts.

Phases.

1. **Feasibility phase** (only if x0 is infeasible; the thesis' A-level constraints must hold before the
   optimiser moves on): the same (1+1)-CMA-ES, unconstrained, minimises the total violation
   h(x) = Σ_j max(g_j(x), 0) (over user constraints and finite bounds; +inf if some g_j is not finite) from x0.
   It ends at the first y with h(y) = 0, or when the budget or one of the stopping rules of
   :meth:`CMAES11.stop <softprio.optim.CMAES11.stop>` ends it (reasons prefixed ``feasibility_``, e.g.
   ``feasibility_stagnation``). If no feasible point was found (e.g. contradicting constraints), the result is the
   least-violating point seen, ``feasible=False``, ``f=inf`` and each constraint's positive violation.
2. **Optimisation phase** from the feasible point: the constrained (1+1)-CMA-ES with constraint vectors. Its step
   size and factor A carry over from the feasibility phase (they are adapted to the neighbourhood of the feasible
   set); the search path and success rate restart. f is only evaluated at feasible offspring.

Counting and budget. ``evaluations`` counts calls of f; ``constraint_evaluations`` calls of g;
``feasibility_evaluations`` the calls of g made by the feasibility phase (x0's included when x0 is infeasible).
``max_evals`` bounds ``evaluations + feasibility_evaluations``: both phases share one budget. Calls of g in the
optimisation phase are not charged (they are bounded by the ``max_infeasible_streak`` rule per feasible step and
optionally by ``max_constraint_evals``). Bounds are checked without calling anything.

Simulation mode: pass ``fg(x) -> (f, g)`` instead of f and constraints when both come from one computation. Each
offspring is then simulated once: ``evaluations`` = ``constraint_evaluations`` = calls of fg, and ``max_evals``
bounds the calls of fg (infeasible offspring included: their f was computed). The f of the first feasible point of
the feasibility phase is taken from the same call, never recomputed. An offspring outside finite bounds is rejected
before calling fg (its user constraints are then unknown and count as satisfied for the constraint vectors).

Non-finite values: a non-finite g_j is violated (infeasible offspring, violation +inf); a non-finite f at a
feasible offspring is a failed offspring (not accepted, σ shrinks). Neither is propagated into the state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import OptimizationError
from softprio.optim.cmaes11 import CMAES11, _as_value, as_sigma0, as_vector
from softprio.optim.compiled import CompiledCMAES11, NormalStream
from softprio.optim.constraints import (
    BoxBounds,
    as_bounds,
    check_constraint_values,
    positive_violations,
)
from softprio.optim.options import CMAES11Options, as_options
from softprio.optim.result import OptimizeResult, Progress
from softprio.seeding import make_rng

__all__ = ["minimize"]

FloatArray = NDArray[np.float64]
Callback = Callable[[Progress], Any]

#: The implementations of the (1+1)-CMA-ES ``minimize`` runs (its ``engine``).
ENGINES = ("compiled", "reference")


def _strategy(x: FloatArray, sigma0: FloatArray, f0: float, draws: np.random.Generator | NormalStream,
              n_constraints: int, n_box: int, options: CMAES11Options) -> CMAES11 | CompiledCMAES11:
    """A (1+1)-CMA-ES: the compiled one drawing from a shared :class:`NormalStream`, else the reference."""
    if isinstance(draws, NormalStream):
        return CompiledCMAES11(x, sigma0, f0, n_constraints=n_constraints, n_box=n_box, options=options, seed=draws)
    return CMAES11(x, sigma0, f0, n_constraints=n_constraints, n_box=n_box, options=options, seed=draws)


class _Evaluator:
    """Calls the user's functions, counts the calls and assembles the compact constraint vector.

    Compact layout: [user g (m), lower − x at finite lower bounds, x − upper at finite upper bounds].
    """

    def __init__(
        self,
        f: Callable[[FloatArray], Any] | None,
        constraints: Callable[[FloatArray], ArrayLike] | None,
        fg: Callable[[FloatArray], tuple[Any, ArrayLike]] | None,
        bounds: BoxBounds | None,
    ) -> None:
        self.f, self.g, self.fg, self.bounds = f, constraints, fg, bounds
        self.m: int | None = None if (constraints is not None or fg is not None) else 0
        self.evaluations = 0
        self.constraint_evaluations = 0
        self.feasibility_evaluations = 0
        self.in_feasibility_phase = False

    @property
    def budget_used(self) -> int:
        if self.fg is not None:
            return self.evaluations
        return self.evaluations + self.feasibility_evaluations

    @property
    def m_compact(self) -> int:
        assert self.m is not None
        return self.m + (self.bounds.n_finite if self.bounds is not None else 0)

    def _call_fg(self, x: FloatArray) -> tuple[Any, Any]:
        """One call of fg, counted; its pair (f, g) unchecked otherwise."""
        assert self.fg is not None
        out = self.fg(x)
        if not isinstance(out, tuple | list) or len(out) != 2:
            raise OptimizationError(f"fg must return a pair (f, g), got {type(out).__name__}")
        self.evaluations += 1
        self.constraint_evaluations += 1
        return out[0], out[1]

    def constraints_at(self, x: FloatArray) -> tuple[FloatArray, float | None]:
        """Compact constraint values at x and, in fg mode, f(x) (None if not computed)."""
        b = self.bounds.values(x) if self.bounds is not None else np.zeros(0)
        f_value: float | None = None
        if self.fg is not None:
            if self.m is not None and (b > 0.0).any():
                return np.concatenate((np.zeros(self.m), b)), None  # rejected before simulating
            f_out, g_out = self._call_fg(x)
            self.feasibility_evaluations += self.in_feasibility_phase
            f_value = _as_value(f_out)
            user = check_constraint_values(g_out, self.m)
        elif self.g is not None:
            user = check_constraint_values(self.g(x), self.m)
            self.constraint_evaluations += 1
            self.feasibility_evaluations += self.in_feasibility_phase
        else:
            user = np.zeros(0)
            self.feasibility_evaluations += self.in_feasibility_phase and b.size > 0
        if self.m is None:
            self.m = user.shape[0]
        return np.concatenate((user, b)), f_value

    def simulate_inside(self, x: FloatArray) -> tuple[FloatArray, float]:
        """fg at an x known to lie in the box: the compact constraint values (the box's rows 0: satisfied, and
        reported as no violation as their values would be) and f(x)."""
        assert self.m is not None
        f_out, g_out = self._call_fg(x)
        user = check_constraint_values(g_out, self.m)
        n_box = self.bounds.n_finite if self.bounds is not None else 0
        return (np.concatenate((user, np.zeros(n_box))) if n_box else user), _as_value(f_out)

    def objective_at(self, x: FloatArray, f_cached: float | None) -> float:
        """f(x), from the fg call at x if there was one."""
        if self.fg is not None:
            if f_cached is not None:
                return f_cached
            # reached when no constraint is carried (fg returns an empty g and no bound is finite)
            f_out, g_out = self._call_fg(x)
            check_constraint_values(g_out, self.m)
            return _as_value(f_out)
        assert self.f is not None
        self.evaluations += 1
        return _as_value(self.f(x))

    def full_violations(self, compact: FloatArray) -> FloatArray:
        """Positive violations in the reported layout [user (m), lower − x (n), x − upper (n)]."""
        assert self.m is not None
        user = positive_violations(compact[: self.m])
        if self.bounds is None:
            return user
        box = positive_violations(self.bounds.full_values(compact[self.m :]))
        return np.concatenate((user, box))


def _total_violation(g: FloatArray) -> float:
    """h = Σ_j max(g_j, 0); +inf if some g_j is not finite."""
    return float(np.sum(positive_violations(g)))


def minimize(
    f: Callable[[FloatArray], Any] | None,
    x0: ArrayLike,
    sigma0: ArrayLike,
    constraints: Callable[[FloatArray], ArrayLike] | None = None,
    bounds: tuple[ArrayLike, ArrayLike] | None = None,
    max_evals: int | None = None,
    seed: int | None = None,
    callback: Callback | None = None,
    *,
    fg: Callable[[FloatArray], tuple[Any, ArrayLike]] | None = None,
    f_target: float | None = None,
    max_constraint_evals: int | None = None,
    options: CMAES11Options | Mapping[str, Any] | None = None,
    engine: str = "compiled",
) -> OptimizeResult:
    """Minimise f(x) subject to g(x) ≤ 0 and lower ≤ x ≤ upper with the constrained (1+1)-CMA-ES.

    Parameters
    ----------
    f: objective ℝⁿ → ℝ, called only at feasible points; None when ``fg`` is given.
    x0: start, shape (n,); need not be feasible (a feasibility phase runs first, see the module docstring).
    sigma0: initial step size, a scalar or one per coordinate (shape (n,)), all finite and > 0; about a third of
        the expected distance to the optimum per coordinate is a good choice.
    constraints: g: ℝⁿ → ℝᵐ, feasible where every g_j(x) ≤ 0; the length m is fixed by the first call.
    bounds: ``(lower, upper)``, scalars or shape (n,), ±inf allowed; they become the constraints lower − x ≤ 0 and
        x − upper ≤ 0, reported after the user's in ``violations``.
    max_evals: budget, bounds ``evaluations + feasibility_evaluations`` (fg mode: calls of fg); default 10⁴·n.
    seed: seed of ``numpy.random.default_rng``; equal seeds give bit-identical runs.
    callback: called with a :class:`Progress` after every offspring; a truthy return value stops the run
        (reason ``"callback"``).
    fg: ``fg(x) -> (f, g)``, f and g from one computation, instead of ``f`` and ``constraints``.
    f_target: stop (reason ``"f_target"``) once a feasible x with f(x) ≤ f_target is found.
    max_constraint_evals: optional cap on ``constraint_evaluations`` (reason ``"max_constraint_evals"``).
    options: :class:`CMAES11Options` or a mapping of option names (unknown names raise).
    engine: ``"compiled"`` (:class:`~softprio.optim.compiled.CompiledCMAES11`, the default) or ``"reference"``
        (:class:`CMAES11`, the readable Python); a seed samples the same offspring with either, and the results
        agree up to round-off.

    Returns
    -------
    OptimizeResult with x, f, feasible, evaluations, constraint_evaluations, feasibility_evaluations,
    violations, stop, history, sigma, iterations.
    """
    if (f is None) == (fg is None):
        raise OptimizationError("give exactly one of f (with optional constraints) and fg(x) -> (f, g)")
    if fg is not None and constraints is not None:
        raise OptimizationError("with fg, the constraints come from fg: do not pass constraints as well")
    for name, fn in (("f", f), ("constraints", constraints), ("fg", fg), ("callback", callback)):
        if fn is not None and not callable(fn):
            raise OptimizationError(f"{name} must be callable, got {type(fn).__name__}")
    x_start = as_vector(x0, "x0")
    n = x_start.shape[0]
    sigma_init = as_sigma0(sigma0, n)
    box = as_bounds(bounds, n)
    budget = 10_000 * n if max_evals is None else max_evals
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 1:
        raise OptimizationError(f"max_evals must be an integer >= 1, got {max_evals!r}")
    if max_constraint_evals is not None and (
        isinstance(max_constraint_evals, bool) or not isinstance(max_constraint_evals, int)
        or max_constraint_evals < 1
    ):
        raise OptimizationError(f"max_constraint_evals must be None or an integer >= 1, got {max_constraint_evals!r}")
    if f_target is not None and not (isinstance(f_target, int | float) and not math.isnan(f_target)):
        raise OptimizationError(f"f_target must be None or a number, got {f_target!r}")
    opts = as_options(options)
    if not isinstance(engine, str) or engine not in ENGINES:
        raise OptimizationError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    rng = make_rng(seed, error=OptimizationError) if seed is not None else np.random.default_rng()
    # the phases share the random stream (the compiled engine draws its normals ahead, in order)
    draws: np.random.Generator | NormalStream = NormalStream(rng) if engine == "compiled" else rng
    ev = _Evaluator(f, constraints, fg, box)
    constrained = constraints is not None or fg is not None or box is not None

    def out_of_constraint_budget() -> bool:
        return max_constraint_evals is not None and ev.constraint_evaluations >= max_constraint_evals

    # ---------------------------------------------------------------- the start
    f_cached: float | None = None
    if constrained:
        ev.in_feasibility_phase = True  # x0's check is charged to the feasibility phase if x0 is infeasible
        n_before = ev.feasibility_evaluations
        g_parent, f_cached = ev.constraints_at(x_start)
        h_start = _total_violation(g_parent)
        if h_start == 0.0:
            ev.feasibility_evaluations = n_before  # x0 feasible: no feasibility phase after all
        ev.in_feasibility_phase = False
    else:
        g_parent, h_start = np.zeros(0), 0.0
    stop: dict[str, float] = {}
    iterations = 0
    x_feasible = x_start
    carried: CMAES11 | CompiledCMAES11 | None = None

    # ---------------------------------------------------------------- feasibility phase
    if h_start > 0.0:
        ev.in_feasibility_phase = True
        feas = _strategy(x_start, sigma_init, h_start, draws, 0, 0, opts)
        g_best = g_parent
        found: tuple[FloatArray, FloatArray, float | None] | None = None
        # in f/g mode, keep one evaluation for f at the first feasible point
        reserve = 0 if fg is not None else 1
        while True:
            if ev.budget_used + reserve >= budget:
                stop["max_evals"] = float(budget)
            if out_of_constraint_budget():
                stop["max_constraint_evals"] = float(ev.constraint_evaluations)
            stop.update({f"feasibility_{k}": v for k, v in feas.stop().items()})
            if stop:
                break
            y = feas.ask()
            gy, fy = ev.constraints_at(y)
            iterations += 1
            hy = _total_violation(gy)
            if hy == 0.0:
                found = (y, gy, fy)
                break
            if feas.tell(None, hy) == "success":
                g_best = gy
            if callback is not None and callback(
                Progress("feasibility", feas.x, feas.f, feas.sigma, ev.evaluations,
                         ev.constraint_evaluations, ev.feasibility_evaluations)
            ):
                stop["callback"] = 1.0
                break
        ev.in_feasibility_phase = False
        if found is None:
            return OptimizeResult(
                x=feas.x, f=math.inf, feasible=False, evaluations=ev.evaluations,
                constraint_evaluations=ev.constraint_evaluations,
                feasibility_evaluations=ev.feasibility_evaluations, violations=ev.full_violations(g_best),
                stop=stop, history=(), sigma=feas.sigma, iterations=iterations,
            )
        x_feasible, g_parent, f_cached = found
        carried = feas

    # ---------------------------------------------------------------- optimisation phase
    f_parent = ev.objective_at(x_feasible, f_cached)
    m_compact = ev.m_compact if constrained else 0
    es = _strategy(x_feasible, sigma_init, f_parent, draws, m_compact,
                   box.n_finite if box is not None and m_compact else 0, opts)
    if carried is not None:
        st = carried.state
        es.adopt(st.sigma, st.A, st.A_inv)
    # offspring outside the box are told infeasible without a call (as in constraints_at) in one compiled loop,
    # unless a user g must be called there too; with a callback, one at a time (it sees every offspring)
    inside = box is not None and m_compact > 0 and (fg is not None or constraints is None)
    limit = 1 if callback is not None else budget * 10**6
    history: list[tuple[int, float]] = [(ev.evaluations, es.f)] if math.isfinite(es.f) else []
    while True:
        if f_target is not None and es.f <= f_target:
            stop["f_target"] = es.f
        if ev.budget_used >= budget:
            stop["max_evals"] = float(budget)
        if out_of_constraint_budget():
            stop["max_constraint_evals"] = float(ev.constraint_evaluations)
        stop.update(es.stop())
        if stop:
            break
        if inside:
            assert box is not None
            y_in, told = es.ask_inside(box, limit)
            iterations += told
            if y_in is None:  # told infeasible (a limit of 1 with a callback), or a stopping rule holds
                if callback is not None and callback(
                    Progress("optimization", es.x, es.f, es.sigma, ev.evaluations,
                             ev.constraint_evaluations, ev.feasibility_evaluations)
                ):
                    stop["callback"] = 1.0
                    break
                continue
            y = y_in
        else:
            y = es.ask()
        iterations += 1
        if m_compact:
            gy, fy = ev.simulate_inside(y) if inside and fg is not None else ev.constraints_at(y)
            if not (gy <= 0.0).all():
                es.tell(gy)
                fy = None
            else:
                if es.tell(gy, ev.objective_at(y, fy)) == "success":
                    g_parent = gy
                    if not history or es.f < history[-1][1]:
                        history.append((ev.evaluations, es.f))
        else:
            if es.tell(None, ev.objective_at(y, None)) == "success" and (not history or es.f < history[-1][1]):
                history.append((ev.evaluations, es.f))
        if callback is not None and callback(
            Progress("optimization", es.x, es.f, es.sigma, ev.evaluations,
                     ev.constraint_evaluations, ev.feasibility_evaluations)
        ):
            stop["callback"] = 1.0
            break
    m_report = ev.m if ev.m is not None else 0
    violations = ev.full_violations(g_parent) if constrained else np.zeros(m_report)
    return OptimizeResult(
        x=es.x, f=es.f, feasible=True, evaluations=ev.evaluations,
        constraint_evaluations=ev.constraint_evaluations, feasibility_evaluations=ev.feasibility_evaluations,
        violations=violations, stop=stop, history=tuple(history), sigma=es.sigma, iterations=iterations,
    )
