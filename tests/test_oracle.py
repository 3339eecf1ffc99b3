"""The trajectory-optimisation oracle: its motion model and gradients, its results against the learned rollout and
the lower bound, and its place in result.json, summary.md and the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from softprio import ConfigError
from softprio.cli import app
from softprio.runs.run import run_scenario
from softprio.scenarios import build_problem, builtin_scenario, learn
from softprio.scenarios.bounds import lower_bound
from softprio.scenarios.learn import ttc_baseline
from softprio.scenarios.oracle import (
    _anchors,
    _backward,
    _closest_approach,
    _forward,
    _Objective,
    executable,
    oracle_unsupported,
    trajectory_oracle,
)
from softprio.scenarios.overrides import apply_overrides
from softprio.scenarios.problem import Problem
from softprio.scenarios.summary import write_summary


def short(name: str, n_steps: int = 40, max_evals: int = 150) -> Problem:
    """A built-in scenario on a short horizon with a small budget (its references are resampled onto it)."""
    return build_problem(apply_overrides(builtin_scenario(name), {"n_steps": n_steps,
                                                                  "optimizer.max_evals": max_evals}))


@pytest.fixture(scope="module")
def constrained() -> tuple[Problem, object, object]:
    p = short("kuka-constrained-elbow", n_steps=100, max_evals=200)
    result = learn(p)
    assert result.feasible
    return p, result, ttc_baseline(p)


def test_motion_model_clips_at_the_limits_and_passes_no_gradient_through_a_clipped_joint() -> None:
    q0 = np.array([0.0, 0.9])
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    u = np.array([[1.0, 5.0], [1.0, 5.0], [-2.0, -5.0]])
    q = np.empty((4, 2))
    free = np.empty((3, 2))
    _forward(q0, u, 0.1, lo, hi, q, free)
    np.testing.assert_allclose(q[:, 0], [0.0, 0.1, 0.2, 0.0])
    np.testing.assert_allclose(q[:, 1], [0.9, 1.0, 1.0, 0.5])  # 0.9 + 0.5 clipped to 1.0, twice
    np.testing.assert_array_equal(free[:, 1], [0.0, 0.0, 1.0])
    # F = Σ_k c_k · q_k: ∂F/∂u_k = Δt Σ_{m>k} c_m along unclipped steps; a clipped step cuts the chain.
    c = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    gu = np.empty((3, 2))
    _backward(c, free, 0.1, gu)
    np.testing.assert_allclose(gu[:, 0], [0.6, 0.5, 0.3])
    np.testing.assert_allclose(gu[:, 1], [0.0, 0.0, 0.3])


@pytest.mark.parametrize("space", ["velocities", "positions"])
def test_objective_gradients_match_finite_differences(constrained, space: str) -> None:
    p, result, _ = constrained
    obj = _Objective(p, _anchors(_closest_approach(p, result.rollout.q), [], {}))
    obj.rho, obj.rho_speed, obj.tau = 1e4, 1e6, 0.01
    if space == "velocities":
        fun, x = obj, result.rollout.qdot.ravel().copy()
    else:
        fun = obj.in_positions
        x = result.rollout.q[1:].ravel() + 0.003 * np.random.default_rng(0).standard_normal(result.rollout.q[1:].size)
    _, g = fun(x)
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = rng.standard_normal(x.size) * 1e-7
        fd = (fun(x + d)[0] - fun(x - d)[0]) / 2.0
        assert fd == pytest.approx(g @ d, rel=1e-4, abs=1e-12)


def test_oracle_is_executable_feasible_and_beats_the_learned_rollout(constrained) -> None:
    p, result, baseline = constrained
    oracle = trajectory_oracle(p, {"ttc": baseline.rollout.qdot, "learned": result.rollout.qdot}, max_iter=200)
    assert oracle is not None
    assert executable(p, oracle.q)
    ev = p.evaluate_outputs(oracle.q, *_points_and_errors(p, oracle.q))
    assert ev.feasible and np.all(ev.g <= 0.0)
    assert ev.cost == pytest.approx(oracle.cost, rel=1e-12)
    assert oracle.cost <= result.evaluation.cost  # the learned trajectory was one of its starts
    assert [s["start"] for s in oracle.starts] == ["ttc", "learned", "still"]
    rec = oracle.record()
    assert set(rec) >= {"cost", "errors", "method", "seconds"}
    assert set(rec["errors"]) == {"ee", "elbow"} and rec["seconds"] > 0
    json.dumps(rec)  # plain JSON


def _points_and_errors(p: Problem, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos, _ = p.plan.trajectory_kinematics(q)
    points = pos.transpose(1, 0, 2)
    return points, np.linalg.norm(p.plan.references - points, axis=2).T


def test_oracle_removes_the_controllers_transient_and_stays_above_the_bound() -> None:
    # kuka-ttc-ee: the end effector starts 2 mm off its path; the oracle closes that in a step or two, the
    # controller's feedback (gain 10 1/s) over tens of steps.
    p = short("kuka-ttc-ee", n_steps=40)
    result = learn(p)
    oracle = trajectory_oracle(p, {"learned": result.rollout.qdot}, max_iter=300)
    assert oracle is not None
    bound = lower_bound(p, result.rollout.q)
    assert bound is not None
    assert bound.cost <= oracle.cost * (1 + 1e-6) + 1e-9
    assert oracle.cost < 0.2 * result.evaluation.cost


def test_balanced_oracle_lies_between_the_bound_and_the_learned_cost() -> None:
    p = short("panda-balanced", n_steps=30)
    result = learn(p)
    oracle = trajectory_oracle(p, {"learned": result.rollout.qdot}, max_iter=300)
    bound = lower_bound(p, result.rollout.q)
    assert oracle is not None and bound is not None
    assert bound.cost <= oracle.cost * (1 + 1e-6) <= result.evaluation.cost * (1 + 1e-6)


def test_no_oracle_for_reaching_costs_and_bad_starts_are_refused(constrained) -> None:
    nao = build_problem(builtin_scenario("nao-balanced"))
    assert "reaching" in (oracle_unsupported(nao) or "")
    with pytest.raises(ConfigError, match="no oracle"):
        trajectory_oracle(nao, {})
    p, _, _ = constrained
    with pytest.raises(ConfigError, match=r"oracle start 'mine' has shape \(3, 7\), expected \(100, 7\)"):
        trajectory_oracle(p, {"mine": np.zeros((3, 7))})


def test_result_json_and_summary_carry_the_oracle(tmp_path: Path) -> None:
    sc = apply_overrides(builtin_scenario("kuka-constrained-elbow"), {"n_steps": 40, "optimizer.max_evals": 100})
    rec = run_scenario(sc, tmp_path / "c", figures=False, oracle=True)
    assert rec["oracle"]["cost"] <= rec["cost"]
    assert rec["oracle_note"].startswith("cost ") and "computed in" in rec["oracle_note"]
    assert json.loads((tmp_path / "c" / "result.json").read_text())["oracle"]["method"].startswith("L-BFGS-B")
    assert "oracle: " in (tmp_path / "c" / "run.log").read_text()
    nao = apply_overrides(builtin_scenario("nao-ttc-left"), {"optimizer.max_evals": 50})
    rec_nao = run_scenario(nao, tmp_path / "n", figures=False, bound=False, oracle=True)
    assert rec_nao["oracle"] is None
    assert rec_nao["oracle_note"] == "none: the oracle takes tracking costs only, and this cost has reaching tasks"
    plain = run_scenario(sc, tmp_path / "p", figures=False, bound=False)
    assert plain["oracle"] is None and "oracle_note" not in plain
    summary = write_summary(tmp_path, [rec, rec_nao], wall_seconds=1.0, jobs=1)
    row = summary["scenarios"][0]
    assert row["cost_over_oracle"] == pytest.approx(rec["cost"] / rec["oracle"]["cost"])
    md = (tmp_path / "summary.md").read_text()
    assert "| bound ≤ oracle | cost/oracle |" in md
    line = next(x for x in md.splitlines() if x.startswith("| kuka-constrained-elbow"))
    assert f"{rec['lower_bound']['cost']:.4g} ≤ {rec['oracle']['cost']:.4g}" in line
    assert f"{row['cost_over_oracle']:.2f} ✗" in line or f"{row['cost_over_oracle']:.2f} ✓" in line
    nao_line = next(x for x in md.splitlines() if x.startswith("| nao-ttc-left"))
    assert "| – | – |" in nao_line


def test_cli_run_with_oracle_and_reproduce_refuses_it_with_seeds(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["run", "kuka-ttc-ee", "--out", str(tmp_path / "r"), "--set", "n_steps=40",
                                   "--max-evals", "100", "--no-figures", "--no-bound", "--oracle", "--quiet"])
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "r" / "result.json").read_text())
    assert rec["oracle"]["cost"] <= rec["cost"]
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "reproduce", "--out", str(tmp_path / "s"), "--seeds",
                           "2", "--oracle", "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--oracle cannot be combined with --seeds 2: drop one of them" in proc.stderr
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


@pytest.mark.parametrize(("bound", "oracle", "cell", "ratio"), [
    (0.5, 0.8, "0.5 ≤ 0.8", "1.25 ✓"),
    (1e-9, 1e-11, "1e-09 ≈ 1e-11", "> 1000 ✓"),  # within the goal's +0.02 m margin
    (0.005, 0.01, "0.005 ≤ 0.01", "100.00 ✗"),  # 100× and +0.99 m: outside
    (0.9, 0.8, "0.9 > 0.8 (the bound's optimiser missed a per-step optimum)", "1.25 ✓"),
])
def test_summary_cells_of_bound_and_oracle(bound: float, oracle: float, cell: str, ratio: str) -> None:
    from softprio.scenarios.summary import _oracle_cells, summary_rows

    cost = 1.0 if oracle in (0.8, 0.01) else 1e-3
    record = {"scenario": "s", "thesis": {"result": "", "errors": {}}, "errors": {}, "baseline": {"order": [],
              "errors": {}, "cost": 1.0}, "cost": cost, "cost_tasks": [], "aggregate": "sum",
              "lower_bound": {"cost": bound}, "oracle": {"cost": oracle}, "feasible": True, "constraints": [],
              "evaluations": 1, "seconds": 0.1}
    assert _oracle_cells(summary_rows([record])[0]) == (cell, ratio)


def test_oracle_from_standing_still_anchors_on_the_reference(constrained) -> None:
    # With no other start, the feature point's step comes from the reference (standing still never passes it).
    p, _, _ = constrained
    oracle = trajectory_oracle(p, {}, max_iter=200)
    assert oracle is not None and oracle.chosen == "still, optimised"
    assert np.all(oracle.evaluation.g <= 0.0) and executable(p, oracle.q)


@pytest.mark.parametrize(("peak", "max_evals"), [(0.3, 5), (0.8, 5), (0.5, 1)])
def test_balanced_bound_finds_the_dual_maximum_by_false_position(monkeypatch, peak: float, max_evals: int) -> None:
    # A concave dual D(a) = 1 − (a − peak)², stubbed: its slope D'(a) = w1 E1 − w2 E2 is what the search follows.
    import softprio.scenarios.bounds as bounds

    p = build_problem(builtin_scenario("panda-balanced"))
    seen: list[float] = []

    def fake(problem: Problem, lam: np.ndarray, q_seed: np.ndarray,
             candidates: object = ()) -> tuple[float, np.ndarray]:
        a = float(lam[0] / problem.cost_weights[0])
        seen.append(a)
        d, slope = 1.0 - (a - peak) ** 2, -2.0 * (a - peak)
        return d, np.array([d + (1.0 - a) * slope, d - a * slope]) / problem.cost_weights

    monkeypatch.setattr(bounds, "_per_step_sum", fake)
    lb = bounds.tracking_bound(p, np.zeros((p.scenario.n_steps + 1, p.robot.n_joints)))
    assert lb.cost == pytest.approx(1.0, abs=1e-4)
    assert len(seen) <= max_evals and len(set(seen)) == len(seen)  # no dual evaluated twice


def test_reaching_bound_without_a_feasible_configuration_is_no_bound() -> None:
    from softprio.scenarios.bounds import reaching_bound

    sc = apply_overrides(builtin_scenario("nao-tolerance-left"), {"tasks.left.target": [3.0, 3.0, 3.0]})
    lb = reaching_bound(build_problem(sc), n_starts=2)
    assert lb.cost == float("inf")


def test_the_report_shows_the_bound_and_the_oracle(tmp_path: Path) -> None:
    sc = apply_overrides(builtin_scenario("kuka-ttc-ee"), {"n_steps": 40, "optimizer.max_evals": 60})
    rec = run_scenario(sc, tmp_path / "r", oracle=True)
    page = (tmp_path / "r" / "report.html").read_text(encoding="utf-8")
    assert (f"<td>lower bound</td><td>{rec['lower_bound']['cost']:.6g} (per-step: no controller does better, as "
            "far as a local optimiser finds the optimum") in page
    assert f"<td>oracle</td><td>{rec['oracle']['cost']:.6g} (the best trajectory found by trajectory" in page
    run_scenario(sc, tmp_path / "p", bound=False)
    assert "<td>oracle</td>" not in (tmp_path / "p" / "report.html").read_text(encoding="utf-8")
