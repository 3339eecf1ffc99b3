"""The eight benchmark problems: definitions checked at their published optima, and solved from feasible starts."""

from __future__ import annotations

import numpy as np
import pytest

from softprio.errors import OptimizationError
from softprio.optim import minimize
from softprio.optim.problems import PROBLEMS, get_problem

# Known optima (Arnold & Hansen 2012; CEC 2006 for the g-problems), written out here independently of problems.py
KNOWN_OPTIMA = {
    "g06": -6961.81387558015,
    "g07": 24.30620906818,
    "g09": 680.630057374402,
    "g10": 7049.24802052867,
    "HB": -30665.53867178332,
    "2.40": -5000.0,
    "2.41": -125000.0 / 7.0,
    "TR2": 2.0,
}
DIMENSIONS = {"g06": 2, "g07": 10, "g09": 7, "g10": 8, "HB": 5, "2.40": 5, "2.41": 5, "TR2": 2}
N_CONSTRAINTS = {"g06": 2, "g07": 8, "g09": 4, "g10": 6, "HB": 6, "2.40": 1, "2.41": 1, "TR2": 1}


def test_the_eight_problems_of_the_2012_paper() -> None:
    assert set(PROBLEMS) == set(KNOWN_OPTIMA)
    for name, problem in PROBLEMS.items():
        assert problem.f_opt == pytest.approx(KNOWN_OPTIMA[name], rel=1e-15)
        assert problem.n == DIMENSIONS[name]
        assert problem.m == N_CONSTRAINTS[name]
        for arr in (problem.lower, problem.upper, problem.x0, problem.sigma0):
            assert arr.shape == (problem.n,)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_definition_at_the_published_optimum(name: str) -> None:
    problem = PROBLEMS[name]
    assert problem.x_opt is not None
    x = problem.x_opt
    assert problem.f(x) == pytest.approx(problem.f_opt, rel=1e-12)
    g = problem.g(x)
    assert g.shape == (problem.m,)
    scale = 1.0 + np.abs(x).max()  # published points are rounded: allow round-off-sized violations only
    assert np.all(g <= 1e-9 * scale), g
    assert np.all(x >= problem.lower) and np.all(x <= problem.upper)
    # at least one constraint or bound is active: these optima lie on the boundary
    active = np.abs(g) <= 1e-8 * scale
    assert active.any() or np.any(x == problem.lower) or np.any(x == problem.upper)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_start_is_feasible_and_not_optimal(name: str) -> None:
    problem = PROBLEMS[name]
    assert problem.is_feasible(problem.x0)
    assert problem.f(problem.x0) > problem.f_target(1e-2)
    assert np.all(problem.sigma0 > 0)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_reaches_the_optimum_from_the_feasible_start(name: str) -> None:
    problem = PROBLEMS[name]
    result = minimize(
        problem.f, problem.x0, problem.sigma0, constraints=problem.g, bounds=problem.bounds,
        max_evals=50_000, seed=2,
    )
    assert result.feasible and problem.is_feasible(result.x)
    assert abs(result.f - problem.f_opt) <= 1e-6 * abs(problem.f_opt), (result.f, result.stop)
    assert result.f == problem.f(result.x)
    assert "max_evals" not in result.stop  # it converged, it was not cut off
    assert np.all(result.violations == 0.0)
    assert result.violations.shape == (problem.m + 2 * problem.n,)
    # history: increasing evaluation counts, decreasing best feasible f, ending at the result
    evals = [e for e, _ in result.history]
    values = [v for _, v in result.history]
    assert evals == sorted(evals) and values == sorted(values, reverse=True)
    assert values[-1] == result.f
    assert result.evaluations < result.constraint_evaluations  # f is only evaluated at feasible points


def test_f_target_stops_at_the_benchmark_accuracy() -> None:
    problem = PROBLEMS["g06"]
    target = problem.f_target(1e-6)
    result = minimize(problem.f, problem.x0, problem.sigma0, constraints=problem.g, bounds=problem.bounds,
                      seed=1, f_target=target)
    assert set(result.stop) == {"f_target"}
    assert result.f <= target
    assert result.history[-1] == (result.evaluations, result.f)


def test_unknown_problem_name() -> None:
    with pytest.raises(OptimizationError, match="unknown problem 'g99'; expected one of g06"):
        get_problem("g99")
    assert get_problem("TR2") is PROBLEMS["TR2"]
