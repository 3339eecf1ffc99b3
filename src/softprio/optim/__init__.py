"""Constrained black-box optimisation: the (1+1)-CMA-ES with active covariance update and constraint vectors.

Public API:

- :func:`minimize` — run the optimiser (feasibility phase, then constrained optimisation) → :class:`OptimizeResult`.
- :class:`CMAES11` — the ask/tell object, readable Python (the reference); :func:`is_feasible` tells whether
  constraint values are feasible.
- :class:`CompiledCMAES11` — its compiled twin (numba, no GIL held), what ``minimize`` runs by default
  (``engine="reference"`` runs :class:`CMAES11`); same offspring for a seed, state equal to round-off.
- :class:`CMAES11Options` — typed options, defaults as functions of the dimension; :func:`default_parameters`.
- :mod:`softprio.optim.problems` — the eight benchmark problems of Arnold & Hansen (2012).
"""

from softprio.optim.cmaes11 import CMAES11, CMAES11State, is_feasible
from softprio.optim.compiled import CompiledCMAES11
from softprio.optim.minimize import minimize
from softprio.optim.options import CMAES11Options, StrategyParameters, default_parameters
from softprio.optim.result import OptimizeResult, Progress

__all__ = [
    "CMAES11",
    "CMAES11Options",
    "CMAES11State",
    "CompiledCMAES11",
    "OptimizeResult",
    "Progress",
    "StrategyParameters",
    "default_parameters",
    "is_feasible",
    "minimize",
]
