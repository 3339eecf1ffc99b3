"""minimize: feasibility phase, contradicting constraints, non-finite values, counting, fg mode, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softprio.errors import OptimizationError, SoftprioError
from softprio.optim import OptimizeResult, Progress, minimize
from softprio.optim.problems import PROBLEMS


def sphere(x: np.ndarray) -> float:
    return float(x @ x)


class Counted:
    """Wraps a function and counts its calls."""

    def __init__(self, fn):  # type: ignore[no-untyped-def]
        self.fn, self.calls = fn, 0

    def __call__(self, x):  # type: ignore[no-untyped-def]
        self.calls += 1
        return self.fn(x)


# ---------------------------------------------------------------- feasibility phase
@pytest.mark.parametrize(("name", "x0"), [("TR2", [-5.0, -5.0]), ("g06", [50.0, 50.0]), ("HB", [100, 44, 44, 44, 44])])
def test_infeasible_start_reaches_feasibility_then_the_optimum(name: str, x0: list[float]) -> None:
    p = PROBLEMS[name]
    assert not p.is_feasible(np.array(x0, dtype=float))
    f, g = Counted(p.f), Counted(p.g)
    result = minimize(f, x0, p.sigma0, constraints=g, bounds=p.bounds, max_evals=20_000, seed=5)
    assert result.feasible and p.is_feasible(result.x)
    assert abs(result.f - p.f_opt) <= 1e-6 * abs(p.f_opt)
    assert result.feasibility_evaluations > 0
    assert result.evaluations == f.calls and result.constraint_evaluations == g.calls
    assert result.evaluations + result.feasibility_evaluations <= 20_000
    # f is never evaluated during the feasibility phase: the first history entry is the first feasible point
    assert result.history[0][0] == 1


def test_feasibility_phase_shares_the_budget() -> None:
    p = PROBLEMS["g06"]
    f = Counted(p.f)
    result = minimize(f, [50.0, 50.0], p.sigma0, constraints=p.g, bounds=p.bounds, max_evals=300, seed=5)
    assert result.stop == {"max_evals": 300.0}
    assert result.evaluations + result.feasibility_evaluations == 300
    assert f.calls == result.evaluations


def test_contradicting_constraints_end_with_the_least_violating_point() -> None:
    def g(x: np.ndarray) -> list[float]:
        return [x[0] + 1.0, 1.0 - x[0]]  # x0 <= -1 and x0 >= 1

    f = Counted(sphere)
    result = minimize(f, [3.0, 0.0], 1.0, constraints=g, max_evals=500, seed=0)
    assert not result.feasible and result.f == math.inf
    assert f.calls == 0 and result.evaluations == 0 and result.history == ()
    assert result.violations.shape == (2,)
    assert np.all(result.violations >= 0.0)
    assert result.violations.sum() == pytest.approx(2.0)  # the least total violation: any x0 in [-1, 1]
    np.testing.assert_allclose(result.violations, [result.x[0] + 1.0, 1.0 - result.x[0]])
    assert result.feasibility_evaluations == result.constraint_evaluations <= 500
    assert set(result.stop) <= {"max_evals", "feasibility_stagnation", "feasibility_tol_sigma"}


def test_contradicting_constraints_never_loop_forever() -> None:
    result = minimize(sphere, [3.0, 0.0], 1.0, constraints=lambda x: [x[0] + 1.0, 1.0 - x[0]],
                      max_evals=10**9, seed=1)
    assert not result.feasible
    assert "feasibility_stagnation" in result.stop
    assert result.constraint_evaluations < 10_000


def test_constraint_contradicting_a_bound_is_reported_in_the_bounds_layout() -> None:
    result = minimize(sphere, [0.5, 0.5], 0.3, constraints=lambda x: [x[0] + 1.0],
                      bounds=([0.0, -np.inf], [1.0, np.inf]), max_evals=400, seed=0)
    assert not result.feasible
    assert result.violations.shape == (1 + 2 + 2,)  # [g, lower - x (2), x - upper (2)]
    g_viol, lower_viol, upper_viol = result.violations[0], result.violations[1:3], result.violations[3:]
    assert g_viol + lower_viol[0] == pytest.approx(1.0)
    assert lower_viol[1] == 0.0 and np.all(upper_viol == 0.0)


def test_zero_volume_feasible_set_ends_by_the_infeasible_streak_rule() -> None:
    # x0 = 0 is the only feasible point of {x0 <= 0, x0 >= 0}: from there every offspring is infeasible
    result = minimize(sphere, [0.0, 1.0], 1.0, constraints=lambda x: [x[0], -x[0]], seed=0,
                      options={"max_infeasible_streak": 300})
    assert result.feasible and result.x[0] == 0.0
    assert "infeasible_streak" in result.stop


# ---------------------------------------------------------------- non-finite values
def test_non_finite_objective_is_a_failed_offspring() -> None:
    def f(x: np.ndarray) -> float:
        return math.nan if x[0] < 0.5 else float((x[0] - 1.0) ** 2 + x[1] ** 2)

    result = minimize(f, [2.0, 1.0], 0.5, seed=0, max_evals=3000)
    assert result.x[0] >= 0.5 and math.isfinite(result.f)
    assert result.f < 1e-12
    assert all(math.isfinite(v) for _, v in result.history)


def test_non_finite_constraints_are_violations() -> None:
    def g(x: np.ndarray) -> list[float]:
        return [math.nan if x[1] > 2.0 else 1.0 - x[0] - x[1], -math.inf if x[0] > 3.0 else 0.0 * x[0] - 1.0]

    result = minimize(sphere, [1.5, 1.5], 0.5, constraints=g, seed=0, max_evals=3000)
    assert result.feasible and result.x[1] <= 2.0 and result.x[0] <= 3.0
    assert result.f == pytest.approx(0.5, rel=1e-6)
    np.testing.assert_array_equal(result.violations, [0.0, 0.0])


def test_non_finite_constraint_violation_is_reported_as_inf() -> None:
    result = minimize(sphere, [1.0], 0.1, constraints=lambda x: [math.nan], max_evals=50, seed=0)
    assert not result.feasible
    np.testing.assert_array_equal(result.violations, [math.inf])


def test_non_finite_objective_at_the_start() -> None:
    result = minimize(lambda x: math.inf if x[0] > 2.9 else float(x @ x), [3.0], 0.5, seed=0, max_evals=2000)
    assert result.f < 1e-10


# ---------------------------------------------------------------- fg mode and counting
def test_fg_mode_simulates_once_per_offspring() -> None:
    p = PROBLEMS["TR2"]  # infinite bounds: f/g mode and fg mode sample the same offspring
    fg = Counted(lambda x: (p.f(x), p.g(x)))
    a = minimize(None, p.x0, p.sigma0, fg=fg, max_evals=400, seed=9)
    f, g = Counted(p.f), Counted(p.g)
    b = minimize(f, p.x0, p.sigma0, constraints=g, max_evals=10**6, max_constraint_evals=400, seed=9)
    assert a.evaluations == a.constraint_evaluations == fg.calls == 400
    assert b.constraint_evaluations == g.calls == 400 and b.evaluations == f.calls < 400
    assert a.x.tobytes() == b.x.tobytes() and a.f == b.f


def test_fg_mode_feasibility_phase_keeps_the_f_of_the_first_feasible_point() -> None:
    p = PROBLEMS["TR2"]
    calls: list[np.ndarray] = []

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        calls.append(x.copy())
        return p.f(x), p.g(x)

    result = minimize(None, [-5.0, -5.0], 1.0, fg=fg, max_evals=3000, seed=2)
    assert result.feasible and result.f == pytest.approx(2.0, rel=1e-6)
    assert result.evaluations == result.constraint_evaluations == len(calls)
    assert 0 < result.feasibility_evaluations < result.evaluations
    # no point was simulated twice (the first feasible point's f came from its own call)
    assert len({c.tobytes() for c in calls}) == len(calls)
    assert result.history[0][0] == result.feasibility_evaluations


def test_fg_mode_skips_the_simulation_outside_the_bounds() -> None:
    seen: list[np.ndarray] = []

    def fg(x: np.ndarray) -> tuple[float, list[float]]:
        seen.append(x.copy())
        return float((x[0] - 2.0) ** 2 + x[1] ** 2), [x[1] - 5.0]

    result = minimize(None, [0.5, 0.5], 1.0, fg=fg, bounds=(0.0, 1.0), max_evals=2000, seed=0)
    assert all(np.all(x >= 0.0) and np.all(x <= 1.0) for x in seen)
    assert result.x[0] == pytest.approx(1.0) and result.feasible
    assert result.violations.shape == (1 + 4,)


def test_budget_counts_objective_evaluations() -> None:
    f = Counted(sphere)
    result = minimize(f, [1.0, 2.0], 0.5, max_evals=37, seed=0)
    assert f.calls == result.evaluations == 37 and result.stop == {"max_evals": 37.0}
    assert result.constraint_evaluations == 0


def test_bounds_only() -> None:
    result = minimize(lambda x: float(np.sum(x)), [0.5, 0.5, 0.5], 0.2, bounds=(0.1, 1.0), seed=0, max_evals=5000)
    np.testing.assert_allclose(result.x, 0.1, rtol=1e-8)
    assert result.constraint_evaluations == 0
    assert result.violations.shape == (6,) and np.all(result.violations == 0.0)


def test_callback_sees_progress_and_can_stop() -> None:
    seen: list[Progress] = []

    def callback(progress: Progress) -> bool:
        seen.append(progress)
        return progress.evaluations >= 50

    result = minimize(sphere, [-3.0, 4.0], 1.0, constraints=lambda x: [1.0 - x[0]], callback=callback, seed=0)
    assert result.stop == {"callback": 1.0}
    assert {p.phase for p in seen} == {"feasibility", "optimization"}
    assert seen[-1].evaluations == result.evaluations == 50


def test_result_is_a_named_record() -> None:
    result = minimize(sphere, [1.0], 1.0, max_evals=10, seed=0)
    assert isinstance(result, OptimizeResult)
    with pytest.raises(TypeError):
        result[0]  # type: ignore[index]
    assert isinstance(result.stop, dict) and isinstance(result.history, tuple)


def test_scalar_and_per_coordinate_sigma0_agree() -> None:
    a = minimize(sphere, [1.0, 2.0], 0.5, max_evals=200, seed=3)
    b = minimize(sphere, [1.0, 2.0], [0.5, 0.5], max_evals=200, seed=3)
    assert a.x.tobytes() == b.x.tobytes()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sigma0": 0.0}, r"sigma0 must be finite and > 0 in every coordinate, got \[0.0, 0.0\]"),
        ({"sigma0": -1.0}, r"sigma0 must be finite and > 0"),
        ({"sigma0": [1.0, -0.5]}, r"sigma0 must be finite and > 0 in every coordinate, got \[1.0, -0.5\]"),
        ({"sigma0": math.nan}, r"sigma0 must be finite and > 0"),
        ({"sigma0": [1.0, 1.0, 1.0]}, r"sigma0 must be a scalar or have shape \(2,\), got shape \(3,\)"),
        ({"x0": [[1.0, 2.0]]}, r"x0 must have shape \(n,\) with n >= 1, got shape \(1, 2\)"),
        ({"x0": []}, r"x0 must have shape \(n,\) with n >= 1, got shape \(0,\)"),
        ({"x0": [1.0, math.inf]}, r"x0 must be finite, got non-finite entries at indices \[1\]"),
        ({"x0": "ab"}, r"x0 must be an array of floats"),
        ({"bounds": ([0.0, 0.0, 0.0], 1.0)}, r"bounds lower must be a scalar or have shape \(2,\), got shape \(3,\)"),
        ({"bounds": (0.0, [1.0, -1.0])}, r"bounds must satisfy lower <= upper, got lower\[1\]=0.0 > upper\[1\]=-1.0"),
        ({"bounds": (0.0, 1.0, 2.0)}, r"bounds must be None or a pair \(lower, upper\)"),
        ({"bounds": (math.nan, 1.0)}, r"bounds lower must not contain NaN"),
        ({"max_evals": 0}, r"max_evals must be an integer >= 1, got 0"),
        ({"max_evals": 2.5}, r"max_evals must be an integer >= 1, got 2.5"),
        ({"max_constraint_evals": 0}, r"max_constraint_evals must be None or an integer >= 1, got 0"),
        ({"f_target": "low"}, r"f_target must be None or a number, got 'low'"),
        ({"options": 3}, r"options must be a CMAES11Options, a mapping of option names or None, got int"),
    ],
)
def test_bad_input_raises_with_a_clear_message(kwargs: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"x0": [1.0, 2.0], "sigma0": 1.0}
    args.update(kwargs)
    with pytest.raises(OptimizationError, match=message):
        minimize(sphere, **args)  # type: ignore[arg-type]


def test_bad_functions() -> None:
    with pytest.raises(OptimizationError, match=r"give exactly one of f \(with optional constraints\) and fg"):
        minimize(None, [1.0], 1.0)
    with pytest.raises(OptimizationError, match="give exactly one of f"):
        minimize(sphere, [1.0], 1.0, fg=lambda x: (0.0, []))
    with pytest.raises(OptimizationError, match="f must be callable, got int"):
        minimize(3, [1.0], 1.0)  # type: ignore[arg-type]
    with pytest.raises(OptimizationError, match="the objective must return a single number, got array"):
        minimize(lambda x: x, [1.0, 2.0], 1.0)
    with pytest.raises(OptimizationError, match=r"fg must return a pair \(f, g\), got float"):
        minimize(None, [1.0], 1.0, fg=lambda x: 1.0)  # type: ignore[arg-type, return-value]


def test_constraints_of_the_wrong_shape() -> None:
    wrong = r"constraints must return an array of shape \(m,\) .*got shape \(2, 1\)"
    with pytest.raises(OptimizationError, match=wrong):
        minimize(sphere, [1.0, 2.0], 1.0, constraints=lambda x: [[x[0]], [x[1]]])
    calls = {"n": 0}

    def changing(x: np.ndarray) -> list[float]:
        calls["n"] += 1
        return [-1.0] * (2 if calls["n"] == 1 else 3)

    with pytest.raises(OptimizationError, match=r"constraints must return an array of shape \(2,\) \(the shape of "
                                                r"the first call\), got shape \(3,\)"):
        minimize(sphere, [1.0, 2.0], 1.0, constraints=changing)


def test_errors_are_softprio_errors() -> None:
    with pytest.raises(SoftprioError):
        minimize(sphere, [1.0], -1.0)
    with pytest.raises(ValueError):
        minimize(sphere, [1.0], -1.0)
