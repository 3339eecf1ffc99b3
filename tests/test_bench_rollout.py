"""The rollout speed benchmark: scenario, row schema, table, and peer agreement (correctness only, no timings)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from softprio.bench import peers
from softprio.bench.rollout import (
    AGREEMENT_TOL,
    IMPLEMENTATIONS,
    N_STEPS,
    benchmark_plan,
    format_rollout_table,
    missing_implementations,
    run_rollout_benchmark,
)
from softprio.errors import InputError
from softprio.robots import kuka_lwr4

ROW_KEYS = {"robot", "implementation", "form", "stack", "us_per_step", "us_per_rollout"}


@pytest.mark.parametrize("form", ["thesis", "exact"])
def test_benchmark_scenario(form: str) -> None:
    plan, params = benchmark_plan(form)  # type: ignore[arg-type]
    assert plan.n_steps == N_STEPS == 200 and plan.dt == 0.01 and plan.form == form
    assert [t.point for t in plan.tasks] == ["ee", "elbow"]
    res = plan.run(params)
    # References start at the points' start positions, and the trajectory stays off the joint limits.
    assert np.allclose(res.errors[0], 0.0, atol=1e-12)
    lim = plan.robot.joint_limits
    assert np.all(res.q > lim[:, 0] + 0.1) and np.all(res.q < lim[:, 1] - 0.1)
    # Both hierarchies are active at every step.
    assert np.all(res.weights > 0.05)
    # The joint speed bound never binds (where it binds, the level scale s ∈ [0, 1] can jump between 0 and 1 on
    # rounding-level differences, and no two implementations could be compared to 1e-8).
    assert np.max(np.abs(res.qdot)) < 0.8 * plan.max_joint_speed
    assert np.all(np.isfinite(res.q))


def test_benchmark_plan_rejects_unknown_form_and_length() -> None:
    with pytest.raises(InputError, match="form"):
        benchmark_plan("fast")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="n_steps"):
        benchmark_plan("exact", n_steps=201)


def test_short_benchmark_plan_is_a_prefix() -> None:
    full, params = benchmark_plan("exact")
    short, params_short = benchmark_plan("exact", n_steps=20)
    assert np.array_equal(params, params_short)
    assert np.array_equal(short.references, full.references[:, :21])


def test_run_benchmark_rows_schema() -> None:
    messages: list[str] = []
    rows = run_rollout_benchmark(repeats=1, progress=messages.append, n_steps=20)
    available = [i for i in IMPLEMENTATIONS if i not in missing_implementations()]
    expected = [row for f in ("thesis", "exact") for row in (
        *[("kuka_lwr4", i, f, "ee+elbow") for i in available], ("kuka_lwr4", "online", f, "ee+elbow"),
        ("panda", "compiled", f, "ee+elbow"), ("kuka_lwr4", "compiled", f, "pose+posture"),
        ("kuka_lwr4", "online", f, "pose+posture"))]
    assert [(r["robot"], r["implementation"], r["form"], r["stack"]) for r in rows] == expected
    for r in rows:
        assert set(r) == ROW_KEYS
        assert isinstance(r["us_per_step"], float) and isinstance(r["us_per_rollout"], float)
        assert r["us_per_step"] > 0 and r["us_per_rollout"] == pytest.approx(20 * r["us_per_step"])
    json.dumps({"rollout": rows})  # JSON-serialisable as is
    assert messages and any("online LearnedController.step" in m and "agrees with the rollout" in m for m in messages)
    table = format_rollout_table(rows)
    assert "x compiled" in table and "x its compiled" in table and "compiled" in table
    assert any("online LearnedController.step" in m and "pose+posture" in m for m in messages)
    for peer in missing_implementations():
        assert f"{peer} skipped" in table


def test_run_benchmark_rejects_bad_repeats() -> None:
    with pytest.raises(InputError, match="repeats"):
        run_rollout_benchmark(repeats=0)


def test_format_table_ratio_column() -> None:
    rows = [
        {"implementation": "compiled", "form": "exact", "us_per_step": 1.0, "us_per_rollout": 200.0},
        {"implementation": "numpy", "form": "exact", "us_per_step": 50.0, "us_per_rollout": 10000.0},
    ]
    rows.append({"robot": "panda", "implementation": "compiled", "form": "exact", "us_per_step": 1.1,
                 "us_per_rollout": 220.0})
    rows.append({"robot": "kuka_lwr4", "stack": "pose+posture", "implementation": "compiled", "form": "exact",
                 "us_per_step": 3.0, "us_per_rollout": 600.0})
    rows.append({"robot": "kuka_lwr4", "stack": "pose+posture", "implementation": "online", "form": "exact",
                 "us_per_step": 7.5, "us_per_rollout": 1500.0})
    lines = format_rollout_table(rows).splitlines()
    assert lines[2].split()[-2:] == ["1.0", "-"]
    assert lines[3].split()[-2:] == ["50.0", "-"]
    assert lines[4].split()[0] == "panda" and lines[4].split()[-2:] == ["1.10", "-"]
    assert lines[6].split()[2] == "online" and lines[6].split()[-2:] == ["7.50", "2.50"]  # over its own compiled row


def test_peer_rejects_other_robot() -> None:
    from softprio.control import OTC
    from softprio.robots import nao_two_arms
    from softprio.rollout import RolloutPlan
    from softprio.tasks import ReachingTask

    nao = nao_two_arms()
    q0 = np.clip(np.zeros(10), nao.joint_limits[:, 0], nao.joint_limits[:, 1])
    plan = RolloutPlan(nao, [ReachingTask("left_hand", [0.2, 0.1, 0.1])], OTC(), q0, 0.01, 5)
    with pytest.raises(InputError, match="KUKA"):
        peers.peer_rollout(plan, "pinocchio", alpha=np.ones((5, 1)))
    with pytest.raises(InputError, match="peer"):
        peers.peer_rollout(benchmark_plan()[0], "drake", params=benchmark_plan()[1])


def _kinematics_match(kin: peers.Kinematics) -> None:
    robot = kuka_lwr4()
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1])
        x, jac = kin(q)
        for i, point in enumerate(["ee", "elbow"]):
            assert np.allclose(x[i], robot.position(point, q), atol=1e-12)
            assert np.allclose(jac[i], robot.jacobian(point, q), atol=1e-12)


@pytest.mark.parametrize("form", ["thesis", "exact"])
def test_pinocchio_agrees_with_kernel(form: str) -> None:
    pytest.importorskip("pinocchio")
    _kinematics_match(peers.pinocchio_kinematics(["ee", "elbow"]))
    plan, params = benchmark_plan(form)  # type: ignore[arg-type]
    ours = plan.run(params)
    q, qdot, x, err = peers.peer_rollout(plan, "pinocchio", params)
    assert np.max(np.abs(q - ours.q)) <= AGREEMENT_TOL
    assert np.max(np.abs(qdot - ours.qdot)) <= 1e-6
    assert np.max(np.abs(x - ours.points)) <= AGREEMENT_TOL
    assert np.max(np.abs(err - ours.errors)) <= AGREEMENT_TOL


@pytest.mark.parametrize("form", ["thesis", "exact"])
def test_rtb_agrees_with_kernel(form: str) -> None:
    pytest.importorskip("roboticstoolbox")
    _kinematics_match(peers.rtb_kinematics(["ee", "elbow"]))
    plan, params = benchmark_plan(form)  # type: ignore[arg-type]
    ours = plan.run(params)
    q, qdot, x, err = peers.peer_rollout(plan, "rtb", params)
    assert np.max(np.abs(q - ours.q)) <= AGREEMENT_TOL
    assert np.max(np.abs(qdot - ours.qdot)) <= 1e-6
    assert np.max(np.abs(x - ours.points)) <= AGREEMENT_TOL
    assert np.max(np.abs(err - ours.errors)) <= AGREEMENT_TOL


@pytest.mark.parametrize("form", ["thesis", "exact"])
def test_peer_loop_limit_clamp_matches_kernel(form: str) -> None:
    """With tight limits on joints 4 and 6 the peer loop's clamp-and-re-solve reproduces the kernel (Pinocchio)."""
    pytest.importorskip("pinocchio")
    from softprio.control import OTC
    from softprio.robots.robot import Robot
    from softprio.rollout import RolloutPlan

    base = kuka_lwr4()
    lim = np.array(base.joint_limits)
    plan0, params = benchmark_plan(form)  # type: ignore[arg-type]
    q0 = plan0.q0
    lim[3, 0] = q0[3] - 0.2  # the benchmark references drive joint 4 down by more than this
    lim[5, 1] = q0[5] + 0.15  # and joint 6 up by more than this
    robot = Robot(base.name, base.points, joint_limits=lim, joint_names=base.joint_names)
    # No speed bound: with locked joints it binds here, and its level scale is discontinuous (see above).
    controller = OTC(form=plan0.form, max_joint_speed=np.inf)
    plan = RolloutPlan(robot, plan0.tasks, controller, q0, plan0.dt, plan0.n_steps, plan0.profile)
    ours = plan.run(params)
    assert np.sum(ours.qdot[:, 3] == 0.0) > 10 and np.sum(ours.qdot[:, 5] == 0.0) > 10  # both joints were locked
    q, qdot, _, _ = peers.peer_rollout(plan, "pinocchio", params)
    assert np.max(np.abs(q - ours.q)) <= AGREEMENT_TOL
    # q̇ = (q_k+1 − q_k)/dt: a lock decided differently at rounding level (a joint sitting at its limit with
    # q̇ ≈ 0) shows up amplified by 1/dt, so compare it at that scale.
    assert np.max(np.abs(qdot - ours.qdot)) <= 2 * AGREEMENT_TOL / plan.dt


def test_peer_loop_tolerance_activation_matches_kernel() -> None:
    """A reaching task with a tolerance sphere fades out identically in the peer loop and in the kernel."""
    pytest.importorskip("pinocchio")
    from softprio.control import OTC
    from softprio.rollout import RolloutPlan
    from softprio.tasks import ReachingTask

    plan0, _ = benchmark_plan("exact", n_steps=150)
    robot = plan0.robot
    ee0 = robot.position("ee", plan0.q0)
    tasks = [ReachingTask("ee", ee0 + np.array([0.1, 0.1, -0.1]), tolerance=0.08), plan0.tasks[1]]
    for form in ("exact", "thesis"):
        controller = OTC(form=form, max_joint_speed=np.inf)  # type: ignore[arg-type]
        plan = RolloutPlan(robot, tasks, controller, plan0.q0, plan0.dt, plan0.n_steps)
        alpha = np.tile([0.7, 0.3], (plan.n_steps, 1))
        ours = plan.run(alpha=alpha)
        assert ours.final_distances(plan.targets)[0] < 0.08  # the task did enter its sphere and fade
        q, _, _, _ = peers.peer_rollout(plan, "pinocchio", alpha=alpha)
        assert np.max(np.abs(q - ours.q)) <= AGREEMENT_TOL
