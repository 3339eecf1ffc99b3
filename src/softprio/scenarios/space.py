"""What the learner searches: the priority parameters and, optionally, every task's feedback gain.

A candidate is one flat vector ``x = (π, u)``:

- ``π``: the priority parameters of the profile, shape (n_tasks × n_rbf,), in the box [−bound, bound]
  (:mod:`softprio.priorities`); absent for a strict hierarchy;
- ``u``: the natural logarithms of the tasks' feedback gains K_i [1/s], shape (n_tasks,), in
  [ln K_min, ln K_max]; absent when the scenario fixes its gains (``[learning] gains = false``).

The gains are searched on a log scale because their effect is multiplicative: the tracking error of a task that
wins decays as e_k = e_0 (1 − K dt)^k, so doubling K halves the time constant wherever K starts. The box keeps the
discrete loop well inside its stability limit K dt < 2: its default top is K_max = 0.5 / dt (a quarter of the
limit, half of the one-step "deadbeat" gain 1 / dt), its bottom K_min = 1 1/s (a time constant of a second). A
nominal gain outside the box starts the search at the nearest edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import ConfigError

Array = NDArray[np.float64]

#: The default gain box: K_min [1/s], and K_max as a fraction of 1 / dt.
MIN_GAIN = 1.0
MAX_GAIN_DT = 0.5
#: Initial step size of the log-gain coordinates (a factor e^0.5 ≈ 1.65).
GAIN_SIGMA0 = 0.5


def gain_box(dt: float, gain_range: tuple[float, float] | None) -> tuple[float, float]:
    """The gain box [K_min, K_max] [1/s] of a scenario with period ``dt`` [s] and optional ``[learning]
    gain_range``."""
    if gain_range is not None:
        return float(gain_range[0]), float(gain_range[1])
    return MIN_GAIN, MAX_GAIN_DT / dt


@dataclass(frozen=True)
class SearchSpace:
    """The learner's coordinates for one problem (see the module docstring).

    Attributes:
        n_priorities: length of π (0 for a strict hierarchy).
        n_tasks: number of tasks.
        learn_gains: whether u is part of x.
        nominal_gains: the tasks' own gains [1/s], shape (n_tasks,): used when gains are not learned.
        gain_low, gain_high: the gain box [1/s].
        priority_bound: the priorities' box half-width.
    """

    n_priorities: int
    n_tasks: int
    learn_gains: bool
    nominal_gains: Array
    gain_low: float
    gain_high: float
    priority_bound: float

    @classmethod
    def of(cls, problem: object) -> SearchSpace:
        """The space of a :class:`~softprio.scenarios.problem.Problem`."""
        plan = problem.plan  # type: ignore[attr-defined]
        sc = problem.scenario  # type: ignore[attr-defined]
        low, high = gain_box(sc.dt, sc.learning.gain_range)
        return cls(plan.n_params, len(plan.tasks), bool(sc.learning.gains), np.array(plan.gains, dtype=float),
                   low, high, float(plan.profile.bound))

    @property
    def n_gains(self) -> int:
        return self.n_tasks if self.learn_gains else 0

    @property
    def n(self) -> int:
        """Length of x."""
        return self.n_priorities + self.n_gains

    @property
    def bounds(self) -> tuple[Array, Array]:
        """The box of x: (lower, upper), each shape (n,)."""
        b = self.priority_bound
        lo = np.concatenate([np.full(self.n_priorities, -b), np.full(self.n_gains, np.log(self.gain_low))])
        hi = np.concatenate([np.full(self.n_priorities, b), np.full(self.n_gains, np.log(self.gain_high))])
        return lo, hi

    def sigma0(self, priority_sigma0: float) -> Array:
        """Initial step sizes, shape (n,): ``priority_sigma0`` for π, :data:`GAIN_SIGMA0` for u."""
        return np.concatenate([np.full(self.n_priorities, float(priority_sigma0)), np.full(self.n_gains, GAIN_SIGMA0)])

    def start_gains(self) -> Array:
        """The u of the nominal gains, clipped to the box, shape (n_gains,)."""
        if not self.learn_gains:
            return np.zeros(0)
        g = np.clip(self.nominal_gains, self.gain_low, self.gain_high)
        return np.log(g)

    def join(self, priorities: ArrayLike, log_gains: ArrayLike | None = None) -> Array:
        """x from π (n_priorities,) and u (n_gains,) (default: the nominal gains')."""
        p = np.asarray(priorities, dtype=float).reshape(-1)
        if p.shape != (self.n_priorities,):
            raise ConfigError(f"expected {self.n_priorities} priority parameters, got {p.shape[0]}")
        u = self.start_gains() if log_gains is None else np.asarray(log_gains, dtype=float).reshape(-1)
        return np.concatenate([p, u])

    def split(self, x: ArrayLike) -> tuple[Array | None, Array]:
        """(π or None for a strict hierarchy, gains K (n_tasks,) [1/s]) of a candidate x."""
        x = np.asarray(x, dtype=float)
        params = x[: self.n_priorities].copy() if self.n_priorities else None
        if not self.learn_gains:
            return params, self.nominal_gains.copy()
        lo, hi = np.log(self.gain_low), np.log(self.gain_high)
        return params, np.exp(np.clip(x[self.n_priorities:], lo, hi))
