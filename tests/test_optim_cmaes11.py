"""The ask/tell (1+1)-CMA-ES: defaults, options, the closed-form updates, the update rules, reproducibility."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softprio.errors import OptimizationError
from softprio.optim import CMAES11, CMAES11Options, default_parameters, is_feasible, minimize
from softprio.optim.compiled import CompiledCMAES11
from softprio.optim.linalg import constraint_update, rank_one_update
from softprio.optim.problems import PROBLEMS


# ---------------------------------------------------------------- defaults and options
def test_defaults_table_n2() -> None:
    p = default_parameters(2)
    assert p["d"] == 2.0
    assert p["c"] == 0.5
    assert p["c_p"] == 1.0 / 12.0 and p["c_p"] > 0.08
    assert p["p_target"] == 2.0 / 11.0
    assert p["c_cov_plus"] == 0.2
    assert p["c_cov_minus"] == pytest.approx(0.4 / (2.0**1.6 + 1.0))
    assert p["c_c"] == 0.25
    assert p["beta"] == 0.025


def test_defaults_table_n10() -> None:
    p = default_parameters(10)
    assert p["d"] == 6.0
    assert p["c"] == pytest.approx(1.0 / 6.0)
    assert p["c_cov_plus"] == pytest.approx(2.0 / 106.0)
    assert p["c_cov_minus"] == pytest.approx(0.4 / (10.0**1.6 + 1.0))
    assert p["c_c"] == pytest.approx(1.0 / 12.0)
    assert p["beta"] == pytest.approx(0.1 / 12.0)


def test_odd_dimension_is_not_floored() -> None:
    assert default_parameters(5)["d"] == 3.5
    assert CMAES11Options().resolve(5).d == 3.5


def test_resolve_takes_defaults_and_overrides() -> None:
    params = CMAES11Options(beta=0.05).resolve(10)
    assert params.beta == 0.05
    assert params.c_c == pytest.approx(1.0 / 12.0)
    assert params.n_ancestors == 5 and params.active and params.p_thresh is None
    assert params.stagnation_evals == 100 + 30 * 10


def test_unknown_option_suggests_the_closest_name() -> None:
    with pytest.raises(OptimizationError, match="unknown option 'c_cov_pluss'; did you mean 'c_cov_plus'"):
        CMAES11Options.from_mapping({"c_cov_pluss": 0.1})
    with pytest.raises(OptimizationError, match="unknown option 'bta'; did you mean 'beta'"):
        CMAES11Options().replace(bta=0.1)
    with pytest.raises(OptimizationError, match="unknown option 'tol_sigm'; did you mean 'tol_sigma'"):
        minimize(lambda x: float(x @ x), [1.0], 1.0, options={"tol_sigm": 1e-3})


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("c_p", 0.0, r"option c_p=0.0 is invalid: expected None or a number in \(0, 1\]"),
        ("p_target", 1.5, r"option p_target=1.5 is invalid"),
        ("beta", -0.1, r"option beta=-0.1 is invalid"),
        ("d", math.nan, r"option d=nan is invalid"),
        ("n_ancestors", 0, r"option n_ancestors=0 is invalid: expected an integer >= 1"),
        ("active", 1, r"option active=1 is invalid: expected True or False"),
        ("stagnation_evals", 2.5, r"option stagnation_evals=2.5 is invalid"),
    ],
)
def test_invalid_option_values(field: str, value: object, message: str) -> None:
    with pytest.raises(OptimizationError, match=message):
        CMAES11Options.from_mapping({field: value})


def test_options_are_frozen() -> None:
    options = CMAES11Options()
    with pytest.raises(AttributeError):
        options.beta = 0.3  # type: ignore[misc]


# ---------------------------------------------------------------- closed-form linear algebra
def _random_factor(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.standard_normal((n, n)) + 3.0 * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 7])
def test_rank_one_update_is_a_factor_of_the_updated_covariance(n: int) -> None:
    rng = np.random.default_rng(n)
    A = _random_factor(rng, n)
    A_inv = np.linalg.inv(A)
    u = rng.standard_normal(n)
    v = A @ (u / np.linalg.norm(u))  # ‖A⁻¹v‖ = 1, so 1 + b‖w‖²/α > 0 for both cases
    for alpha, b in [(0.9, 0.1), (1.2, -0.2)]:
        A_new, A_inv_new = rank_one_update(A, A_inv, alpha, b, v, A_inv @ v)
        np.testing.assert_allclose(A_new @ A_new.T, alpha * A @ A.T + b * np.outer(v, v), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A_inv_new, np.linalg.inv(A_new), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("k", [1, 3])
def test_constraint_update_and_inverse(k: int) -> None:
    rng = np.random.default_rng(k)
    n, beta = 5, 0.1
    A = _random_factor(rng, n)
    A_inv = np.linalg.inv(A)
    V = rng.standard_normal((k, n))
    A_new, A_inv_new = constraint_update(A, A_inv, beta, V)
    W = V @ np.linalg.inv(A).T
    expected = A - beta / k * sum(np.outer(V[j], W[j]) / (W[j] @ W[j]) for j in range(k))
    np.testing.assert_allclose(A_new, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(A_inv_new, np.linalg.inv(A_new), rtol=1e-10, atol=1e-12)
    if k == 1:  # the variance along v shrinks by the factor (1 - beta)
        np.testing.assert_allclose(A_new @ A_inv @ V[0], (1 - beta) * V[0], rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(1, 12),
    z_scale=st.floats(0.0, 30.0),
    c_minus=st.floats(0.0, 0.99),
    seed=st.integers(0, 2**32 - 1),
)
def test_active_update_never_makes_A_singular(n: int, z_scale: float, c_minus: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    es = CMAES11(np.zeros(n), 1.0, 0.0, options={"c_cov_minus": c_minus}, seed=rng)
    A = _random_factor(rng, n)
    es.state.A, es.state.A_inv = A.copy(), np.linalg.inv(A)
    es.state.ancestors.extend([-4.0, -3.0, -2.0, -1.0])  # five accepted parents, the oldest at -4
    es.ask()
    z = rng.standard_normal(n)
    z = z / max(float(np.linalg.norm(z)), 1e-300) * z_scale if z_scale > 0 else z
    es.state.pending = {"z": z, "Az": A @ z, "y": es.state.x + A @ z}
    assert es.tell(None, 1.0) == "failure"  # worse than the parent (f=0) and the fifth ancestor (-4)
    eig = np.linalg.eigvalsh(es.state.A @ es.state.A.T)
    assert eig.min() > 0.0
    np.testing.assert_allclose(es.state.A_inv @ es.state.A, np.eye(n), atol=1e-8)
    # C' = A((1 + c⁻) I − c⁻ z zᵀ)Aᵀ: with q = A⁻ᵀ z, qᵀC'q = ‖z‖²(1 + c⁻(1 − ‖z‖²)) < qᵀCq iff ‖z‖ > 1
    if c_minus > 1e-6 and z_scale > 1.01:
        q = np.linalg.solve(A.T, z)
        assert q @ es.state.A @ es.state.A.T @ q < q @ A @ A.T @ q


# ---------------------------------------------------------------- the update rules
def _es(n: int = 3, m: int = 0, **options: object) -> CMAES11:
    return CMAES11(np.ones(n), 0.5, 10.0, n_constraints=m, options=options, seed=7)


def test_start_state() -> None:
    es = CMAES11(np.zeros(4), [1.0, 2.0, 4.0, 8.0], 3.0, n_constraints=2, seed=0)
    st_ = es.state
    assert st_.p_succ == 2.0 / 11.0 and np.all(st_.s == 0.0) and np.all(st_.v == 0.0)
    assert st_.sigma == 8.0
    np.testing.assert_allclose(es.stds, [1.0, 2.0, 4.0, 8.0])
    assert list(st_.ancestors) == [3.0]


def test_infeasible_offspring_does_not_move_the_parent_or_sigma() -> None:
    es = _es(m=2)
    x, sigma, s, p_succ = es.x, es.sigma, es.state.s.copy(), es.state.p_succ
    es.ask()
    az = es.state.pending["Az"].copy()  # type: ignore[index]
    assert es.tell([1.0, -1.0]) == "infeasible"
    assert np.array_equal(es.x, x) and es.sigma == sigma and es.state.p_succ == p_succ
    assert np.array_equal(es.state.s, s)
    c_c = default_parameters(3)["c_c"]
    np.testing.assert_allclose(es.state.v[0], c_c * az)
    assert np.all(es.state.v[1] == 0.0)


def test_non_finite_constraint_is_violated() -> None:
    es = _es(m=2)
    es.ask()
    assert es.tell([np.nan, -1.0], 1.0) == "infeasible"
    es.ask()
    assert es.tell([-np.inf, -1.0], 1.0) == "infeasible"
    assert np.all(es.state.v[0] != 0.0) and np.all(es.state.v[1] == 0.0)
    assert not is_feasible(np.array([-np.inf])) and is_feasible(np.array([0.0, -2.0])) and is_feasible(np.zeros(0))


def test_success_moves_the_parent_and_grows_sigma() -> None:
    es = _es()
    sigma = es.sigma
    y = es.ask()
    assert es.tell(None, 1.0) == "success"
    assert np.array_equal(es.x, y) and es.f == 1.0
    assert es.sigma > sigma and es.state.p_succ > 2.0 / 11.0
    assert np.any(es.state.s != 0.0)


def test_non_finite_f_is_a_failed_offspring() -> None:
    es = _es()
    x, A, sigma = es.x, es.state.A.copy(), es.sigma
    es.state.ancestors.extend([1.0, 2.0, 3.0, 4.0])
    for bad in (np.nan, np.inf, -np.inf):
        es.ask()
        assert es.tell(None, bad) == "failure"
    assert np.array_equal(es.x, x) and es.f == 10.0
    assert np.array_equal(es.state.A, A)  # no (active) covariance update from a value without ranking information
    assert es.sigma < sigma


def test_active_update_only_against_the_fifth_ancestor() -> None:
    es = _es()
    A0 = es.state.A.copy()
    es.ask()
    assert es.tell(None, 11.0) == "failure"  # worse than the parent, but no fifth ancestor yet
    assert np.array_equal(es.state.A, A0)
    es.state.ancestors.extend([9.0, 8.0, 7.0, 6.0])  # ancestors 10 (oldest), 9, 8, 7, 6 (the parent)
    es.state.f = 6.0
    es.ask()
    assert es.tell(None, 9.5) == "failure"  # worse than the parent, better than the fifth ancestor (10)
    assert np.array_equal(es.state.A, A0)
    es.ask()
    assert es.tell(None, 10.5) == "failure"  # worse than the fifth ancestor: active update
    assert not np.array_equal(es.state.A, A0)


def test_active_switch_off() -> None:
    es = _es(active=False)
    es.state.ancestors.extend([9.0, 8.0, 7.0, 6.0])
    A0 = es.state.A.copy()
    es.ask()
    es.tell(None, 100.0)
    assert np.array_equal(es.state.A, A0)


def test_p_thresh_rule_decays_the_path() -> None:
    es = _es(p_thresh=0.44)
    es.state.p_succ = 0.9
    es.state.s = np.ones(3)
    es.ask()
    assert es.tell(None, 1.0) == "success"
    c = default_parameters(3)["c"]
    np.testing.assert_allclose(es.state.s, (1 - c) * np.ones(3))


def test_tell_errors() -> None:
    es = _es(m=2)
    with pytest.raises(OptimizationError, match=r"tell\(\) called without a pending offspring: call ask\(\) first"):
        es.tell([0.0, 0.0], 1.0)
    es.ask()
    with pytest.raises(OptimizationError, match=r"constraint values must have shape \(2,\), got shape \(3,\)"):
        es.tell([0.0, 0.0, 0.0], 1.0)
    with pytest.raises(OptimizationError, match="the offspring is feasible: tell its objective value f as well"):
        es.tell([-1.0, -1.0])
    with pytest.raises(OptimizationError, match=r"tell\(\) needs the 2 constraint values g\(y\), got None"):
        es.tell(None, 1.0)
    with pytest.raises(OptimizationError, match="n_constraints must be an integer >= 0, got -1"):
        CMAES11(np.zeros(2), 1.0, 0.0, n_constraints=-1)


def test_stop_reasons() -> None:
    es = _es(tol_sigma=1e-3)
    es.state.sigma = 1e-6
    assert "tol_sigma" in es.stop()
    es = _es(stagnation_evals=3)
    for _ in range(3):
        es.ask()
        es.tell(None, 20.0)
    assert es.stop() == {"stagnation": 3.0}
    es = _es(m=1, max_infeasible_streak=4)
    for _ in range(4):
        es.ask()
        es.tell([1.0])
    assert es.stop() == {"infeasible_streak": 4.0}


# ---------------------------------------------------------------- reproducibility and equivalence
def _run(seed: int) -> object:
    p = PROBLEMS["g09"]
    return minimize(p.f, p.x0, p.sigma0, constraints=p.g, bounds=p.bounds, max_evals=1500, seed=seed)


def test_seeded_runs_repeat_bit_for_bit() -> None:
    a, b, c = _run(3), _run(3), _run(4)
    assert a.x.tobytes() == b.x.tobytes() and a.f == b.f  # type: ignore[attr-defined]
    assert a.history == b.history and a.stop == b.stop  # type: ignore[attr-defined]
    assert a.constraint_evaluations == b.constraint_evaluations  # type: ignore[attr-defined]
    assert a.x.tobytes() != c.x.tobytes()  # type: ignore[attr-defined]


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_ask_tell_equals_minimize(engine: str) -> None:
    p = PROBLEMS["HB"]
    budget = 800
    result = minimize(p.f, p.x0, p.sigma0, constraints=p.g, bounds=p.bounds, max_evals=budget, seed=11,
                      engine=engine)

    strategy = CMAES11 if engine == "reference" else CompiledCMAES11
    es = strategy(p.x0, p.sigma0, p.f(p.x0), n_constraints=p.m + 2 * p.n, seed=11)
    evaluations = 1
    while evaluations < budget and not es.stop():
        y = es.ask()
        g = np.concatenate((p.g(y), p.lower - y, y - p.upper))
        if is_feasible(g):
            evaluations += 1
            es.tell(g, p.f(y))
        else:
            es.tell(g)
    assert evaluations == result.evaluations == budget
    assert es.x.tobytes() == result.x.tobytes() and es.f == result.f
    assert es.sigma == result.sigma


def test_unconstrained_sphere_converges() -> None:
    result = minimize(lambda x: float(x @ x), np.full(10, 3.0), 1.0, seed=0, max_evals=20_000)
    assert result.f < 1e-18
    assert result.constraint_evaluations == 0 and result.violations.shape == (0,)
    assert "tol_sigma" in result.stop


def test_adapts_to_an_ill_conditioned_ellipsoid() -> None:
    n = 6
    scales = 10.0 ** np.arange(n)

    def ellipsoid(x: np.ndarray) -> float:
        return float(np.sum((scales * x) ** 2))

    result = minimize(ellipsoid, np.ones(n), 1.0, seed=0, max_evals=30_000, f_target=1e-10)
    assert result.stop == {"f_target": result.f}
    assert result.evaluations < 15_000


def test_a_constraint_update_with_one_beta_per_row() -> None:
    rng = np.random.default_rng(5)
    n = 6
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    A_inv = np.linalg.inv(A)
    v = rng.standard_normal((3, n))
    same, _ = constraint_update(A, A_inv, 0.2, v)
    rows, rows_inv = constraint_update(A, A_inv, np.array([0.2, 0.2, 0.2]), v)
    assert np.allclose(rows, same, rtol=0, atol=1e-14) and np.allclose(rows_inv @ rows, np.eye(n), atol=1e-10)
    mixed, _ = constraint_update(A, A_inv, np.array([0.3, 0.0, 0.0]), v)
    one, _ = constraint_update(A, A_inv, 0.1, v[:1])  # 0.3 / 3 on the first row alone
    assert np.allclose(mixed, one, atol=1e-14)


def test_the_box_faces_take_beta_box() -> None:
    """CMAES11 with n_box: a violated face of the box updates A with beta_box, a user constraint with beta."""
    n, m_user, n_box = 3, 1, 6
    options = {"beta": 0.3, "beta_box": 0.0}
    for violated, changes in ((0, True), (m_user + 2, False)):
        es = CMAES11(np.zeros(n), 0.5, 1.0, n_constraints=m_user + n_box, n_box=n_box, options=options, seed=1)
        A = es.state.A.copy()
        es.ask()
        g = -np.ones(m_user + n_box)
        g[violated] = 1.0
        assert es.tell(g) == "infeasible"
        assert (not np.array_equal(es.state.A, A)) is changes, violated
    assert CMAES11Options(beta=0.3).resolve(n).beta_box == 0.3  # default: the same as beta
    with pytest.raises(OptimizationError, match="beta_box"):
        CMAES11Options(beta_box=1.5)
    with pytest.raises(OptimizationError, match="n_box"):
        CMAES11(np.zeros(n), 0.5, 1.0, n_constraints=2, n_box=3)
