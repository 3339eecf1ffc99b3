"""The records returned by and passed from :func:`softprio.optim.minimize`: the result and the progress."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["OptimizeResult", "Progress"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OptimizeResult:
    """The outcome of :func:`softprio.optim.minimize` (a named record; never read it by position).

    x: the best feasible point found, or the least-violating point if none was found, shape (n,).
    f: f(x); ``math.inf`` when ``feasible`` is False (f is not used at infeasible points).
    feasible: whether x satisfies every constraint (all g_j(x) ≤ 0 and finite, and the bounds).
    evaluations: calls of the objective f; with ``fg`` instead, calls of fg (every one yields an f value).
    constraint_evaluations: calls of the constraint function g (or of fg); 0 without user constraints.
    feasibility_evaluations: the calls made by the feasibility phase (calls of g, or of fg; with bounds as the
        only constraints, the bound checks), x0's included when x0 is infeasible.
    violations: max(g_j(x), 0) per constraint in the layout [user constraints (m), lower − x (n), x − upper (n)]
        (bounds part only when bounds were given; +inf for a non-finite g_j), shape (m,) or (m + 2n,).
    stop: the reasons the run ended, reason → value (e.g. ``{"f_target": f}``, ``{"max_evals": 1000}``).
    history: (evaluations, best feasible f) each time the best feasible f improved, in order.
    sigma: the final global step size σ.
    iterations: offspring sampled over both phases.
    """

    x: FloatArray
    f: float
    feasible: bool
    evaluations: int
    constraint_evaluations: int
    feasibility_evaluations: int
    violations: FloatArray
    stop: Mapping[str, float]
    history: tuple[tuple[int, float], ...]
    sigma: float
    iterations: int


@dataclass(frozen=True)
class Progress:
    """What a ``callback`` of :func:`softprio.optim.minimize` sees after each offspring.

    phase: ``"feasibility"`` (minimising the total violation) or ``"optimization"`` (feasible parent).
    x: the current parent, shape (n,) (a copy); value: its f in the optimisation phase, its total violation
    Σ_j max(g_j, 0) in the feasibility phase; sigma: the step size; counters as in :class:`OptimizeResult`.
    """

    phase: Literal["feasibility", "optimization"]
    x: FloatArray
    value: float
    sigma: float
    evaluations: int
    constraint_evaluations: int
    feasibility_evaluations: int
