"""The online controller: the rollout's own step at any instant, loaded from a run folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, InputError
from softprio.control import OTC, SoftWeighted, StrictHierarchy
from softprio.deploy import LearnedController
from softprio.priorities import PriorityProfile
from softprio.robots import Robot, kuka_lwr4, nao_two_arms, start_configuration
from softprio.rollout import RolloutPlan
from softprio.rollout.general_step import last_references
from softprio.runs.run import run_scenario
from softprio.scenarios.library import load_scenario
from softprio.scenarios.problem import build_problem
from softprio.tasks import ReachingTask, TrackingTask

KUKA = kuka_lwr4()
Q0 = np.deg2rad([0, 30, 0, -60, 0, 45, 0])
_TIGHT = KUKA.joint_limits.copy()
_TIGHT[[0, 3]] = np.c_[Q0[[0, 3]] - 0.05, Q0[[0, 3]] + 0.05]
KUKA_TIGHT = Robot("kuka_tight", KUKA.points, joint_limits=_TIGHT)


def kuka_plan(controller, robot: Robot = KUKA, n_steps: int = 80, n_rbf: int = 5) -> RolloutPlan:
    tau = np.linspace(0, 1, n_steps + 1)[:, None]
    tasks = [TrackingTask("ee", robot.position("ee", Q0) + np.array([0.1, 0.1, -0.1]) * tau),
             TrackingTask("elbow", robot.position("elbow", Q0) + np.array([-0.1, 0.05, 0.05]) * tau)]
    return RolloutPlan(robot, tasks, controller, Q0, 0.01, n_steps, PriorityProfile(2, n_rbf))


def params_for(plan: RolloutPlan, seed: int = 0):
    return np.random.default_rng(seed).uniform(-5, 5, plan.n_params) if plan.n_params else None


def assert_steps_match(ctrl: LearnedController, plan: RolloutPlan, params) -> None:
    r = plan.run(params)
    for k in range(plan.n_steps):
        np.testing.assert_allclose(ctrl.step(r.q[k], r.times[k]), r.qdot[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ctrl.last_alpha(), r.alpha[k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ctrl.last_points(), r.points[:, k], rtol=0, atol=1e-12)


CONTROLLERS = [OTC("exact"), OTC("thesis"), SoftWeighted(), StrictHierarchy(), StrictHierarchy(order=(1, 0)),
               StrictHierarchy(switches=((0.4, (1, 0)),)), OTC(max_joint_speed=0.3), OTC(projected_damping=0.04)]


@pytest.mark.parametrize("controller", CONTROLLERS, ids=lambda c: f"{type(c).__name__}-{c.form}")
def test_fed_the_rollout_states_the_step_returns_the_rollout_velocities(controller) -> None:
    plan = kuka_plan(controller)
    params = params_for(plan)
    assert_steps_match(LearnedController(plan, params), plan, params)


def test_joint_limits_and_tolerances_match_the_rollout() -> None:
    plan = kuka_plan(OTC(), robot=KUKA_TIGHT)
    params = params_for(plan, 3)
    r = plan.run(params)
    assert np.any(np.isclose(r.q, KUKA_TIGHT.joint_limits[:, 1]) | np.isclose(r.q, KUKA_TIGHT.joint_limits[:, 0]))
    assert_steps_match(LearnedController(plan, params), plan, params)
    nao = nao_two_arms()
    tasks = [ReachingTask("left_hand", [-0.0293, 0.2254, 0.2783], tolerance=0.05),
             ReachingTask("right_hand", [0.0635, -0.3107, 0.0100])]
    plan = RolloutPlan(nao, tasks, OTC(), start_configuration(nao), 0.02, 100, PriorityProfile(2, 4))
    params = params_for(plan, 1)
    assert_steps_match(LearnedController(plan, params), plan, params)


@pytest.mark.parametrize("name", ["nao-balanced", "kuka-balanced-ee-teach", "panda-balanced", "kuka-ttc-elbow"])
def test_built_in_scenarios_step_as_they_roll_out(name: str) -> None:
    problem = build_problem(load_scenario(name))
    params = params_for(problem.plan, 2)
    assert_steps_match(LearnedController.from_problem(problem, params), problem.plan, params)


def test_references_and_priorities_between_and_after_the_grid() -> None:
    plan = kuka_plan(OTC(), n_steps=40)
    params = params_for(plan)
    ctrl = LearnedController(plan, params)
    refs, dt, horizon = plan.references, plan.dt, plan.horizon
    np.testing.assert_allclose(ctrl.references(0.25 * dt), refs[:, 0] + 0.25 * (refs[:, 1] - refs[:, 0]), atol=1e-15)
    np.testing.assert_allclose(ctrl.references(horizon + 3.0), refs[:, -1], atol=0)
    np.testing.assert_allclose(ctrl.alpha(horizon + 3.0), plan.profile.alpha(params, [horizon], horizon)[0],
                               atol=1e-15)
    np.testing.assert_allclose(ctrl.alpha(0.37), plan.profile.alpha(params, [0.37], horizon)[0], atol=1e-15)
    q = plan.run(params).q[7]
    ctrl.step(q, 7.5 * dt)  # the compiled step uses the same references and priorities
    np.testing.assert_allclose(ctrl.last_alpha(), ctrl.alpha(7.5 * dt), atol=1e-14)
    # after the horizon the references hold and the feed-forward has died away (END_RAMP = 0.1 s): the command
    # settles to the feedback on the final references
    final = plan.run(params).q[-1]
    late = [np.abs(ctrl.step(final, horizon + s)).max() for s in (3.0, 4.0)]
    assert late[0] == pytest.approx(late[1], abs=1e-9)


def test_a_closed_loop_at_half_speed_follows_the_same_path() -> None:
    plan = kuka_plan(OTC(), n_steps=80)
    params = params_for(plan)
    r = plan.run(params)
    slow = LearnedController(plan, params, speed=0.5)
    assert slow.duration == pytest.approx(2 * plan.horizon)
    np.testing.assert_allclose(slow.references(2 * 0.33), LearnedController(plan, params).references(0.33),
                               atol=1e-15)
    # an Euler loop at 2 ms (the controller's period is the plan's 10 ms) over the doubled duration
    q = plan.q0.copy()
    h = 0.002
    for i in range(round(slow.duration / h)):
        q = q + h * slow.step(q, i * h)
    err = np.linalg.norm(KUKA.position("ee", q) - r.points[0, -1])
    assert err < 2e-3


def test_reset_moves_the_time_origin_and_bad_input_is_refused() -> None:
    plan = kuka_plan(OTC())
    params = params_for(plan)
    ctrl = LearnedController(plan, params)
    a = ctrl.step(Q0, 0.25).copy()
    ctrl.reset(t0=100.0)
    np.testing.assert_array_equal(ctrl.step(Q0, 100.25), a)
    out = np.empty(7)
    assert ctrl.step(list(Q0), 100.2, out) is out
    with pytest.raises(InputError, match=r"shape \(7,\)"):
        ctrl.step(np.zeros(6), 0.0)
    with pytest.raises(InputError, match="finite"):
        ctrl.step(np.full(7, np.nan), 0.0)
    with pytest.raises(InputError, match="finite time"):
        ctrl.step(Q0, float("inf"))
    with pytest.raises(InputError, match="speed"):
        LearnedController(plan, params, speed=0.0)
    with pytest.raises(InputError, match="parameters"):
        LearnedController(plan, None)
    with pytest.raises(InputError, match="shape"):
        LearnedController(plan, np.zeros(3))
    with pytest.raises(InputError, match="strict"):
        LearnedController(kuka_plan(StrictHierarchy()), np.zeros(10))


@pytest.fixture(scope="module")
def nao_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "nao"
    run_scenario(load_scenario("nao-balanced"), out, max_evals=40, figures=False, bound=False)
    return out


def test_load_a_run_folder(nao_run: Path) -> None:
    ctrl = LearnedController.load(nao_run)
    traj = np.load(nao_run / "trajectory.npz")
    for k in range(0, ctrl.plan.n_steps, 7):
        np.testing.assert_allclose(ctrl.step(traj["q"][k], traj["times"][k]), traj["qdot"][k], atol=1e-9)
    assert ctrl.joint_names == list(traj["joint_names"])
    assert ctrl.task_names == list(traj["task_names"])


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def _remanifest(folder: Path) -> None:
    """Record the edited files as if softprio had written them: what reaches the checks behind the integrity one."""
    from softprio.outputs import write_manifest

    write_manifest(folder, "run")


def test_bad_run_folders_are_refused(nao_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        LearnedController.load(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match=r"has no manifest\.json"):
        LearnedController.load(tmp_path)
    bad = _copy_run(nao_run, tmp_path / "shape")
    arrays = dict(np.load(bad / "controller.npz"))
    arrays["params"] = arrays["params"][:-2]
    np.savez(bad / "controller.npz", **arrays)
    with pytest.raises(ConfigError, match=r"files changed since softprio wrote them: 'controller\.npz'"):
        LearnedController.load(bad)
    _remanifest(bad)
    n = arrays["params"].size + 2
    with pytest.raises(ConfigError, match=rf"stored parameters have shape \({n - 2},\).*needs \({n},\)"):
        LearnedController.load(bad)
    changed = _copy_run(nao_run, tmp_path / "changed")
    data = dict(np.load(changed / "trajectory.npz"))
    data["q"] = data["q"] + 1e-3
    np.savez(changed / "trajectory.npz", **data)
    _remanifest(changed)
    with pytest.raises(ConfigError, match=r"differs from trajectory\.npz by"):
        LearnedController.load(changed)
    (changed / "result.json").write_text("{not json")
    _remanifest(changed)
    with pytest.raises(ConfigError, match="not readable JSON"):
        LearnedController.load(changed)
    (changed / "result.json").write_text(json.dumps({"hello": 1}))
    _remanifest(changed)
    with pytest.raises(ConfigError, match="not written by"):
        LearnedController.load(changed)
    (changed / "trajectory.npz").unlink()
    with pytest.raises(ConfigError, match=r"missing files: 'trajectory\.npz'"):
        LearnedController.load(changed)


def test_the_way_back_from_past_a_limit_keeps_the_speed_bound() -> None:
    plan = kuka_plan(OTC(max_joint_speed=2.0))
    ctrl = LearnedController(plan, params_for(plan))
    for past in (0.01, 0.2, 1e6):
        q = Q0.copy()
        q[1] = KUKA.joint_limits[1, 1] + past
        qdot = ctrl.step(q, 0.3)
        assert np.all(np.abs(qdot) <= 2.0 + 1e-12) and qdot[1] < 0


def test_step_refuses_what_is_not_a_joint_state_or_a_time() -> None:
    plan = kuka_plan(OTC())
    ctrl = LearnedController(plan, params_for(plan))
    with pytest.raises(InputError, match="finite time"):
        ctrl.step(Q0, None)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="finite time"):
        ctrl.step(Q0, "1")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="q"):
        ctrl.step(["a"] * 7, 0.0)
    with pytest.raises(InputError, match="box"):
        LearnedController(plan, np.full(plan.n_params, 100.0))


# -- orientation, pose and posture tasks online -------------------------------------------------------------------


def _frame_plan(controller, n_steps: int = 60) -> RolloutPlan:
    from softprio.rotations import exp_map
    from softprio.tasks import OrientationTask, PoseTask, PostureTask

    tau = np.linspace(0, 1, n_steps + 1)[:, None]
    r0 = KUKA.pose("ee", Q0)[:3, :3]
    turn = np.stack([exp_map(np.array([0.0, 0.0, 0.6]) * s) @ r0 for s in tau[:, 0]])
    tasks = [PoseTask("ee", KUKA.position("ee", Q0) + np.array([0.08, 0.06, -0.05]) * tau, turn, name="tool"),
             PostureTask(np.deg2rad([10, 30, 0, -60, 0, 45, 0]), name="rest", gain=4.0)]
    if isinstance(controller, StrictHierarchy) and controller.order == (1, 0):
        tasks = [OrientationTask("ee", turn, name="tool"), tasks[1]]
    return RolloutPlan(KUKA, tasks, controller, Q0, 0.01, n_steps, PriorityProfile(2, 5))


@pytest.mark.parametrize("controller", [OTC("exact"), OTC("thesis"), StrictHierarchy(), StrictHierarchy(order=(1, 0)),
                                        OTC(max_joint_speed=0.3), OTC(projected_damping=0.04)],
                         ids=lambda c: f"{type(c).__name__}-{c.form}")
def test_pose_orientation_and_posture_tasks_step_online_as_they_roll_out(controller) -> None:
    plan = _frame_plan(controller)
    assert plan.general
    params = params_for(plan, seed=3)
    assert_steps_match(LearnedController(plan, params), plan, params)


def test_general_references_between_the_grid_and_after_the_horizon() -> None:
    from softprio.rotations import angle_between

    plan = _frame_plan(OTC())
    params = params_for(plan)
    ctrl = LearnedController(plan, params)
    refs, dt = plan.references, plan.dt
    np.testing.assert_allclose(ctrl.references(0.5 * dt), refs[:, 0] + 0.5 * (refs[:, 1] - refs[:, 0]), atol=1e-15)
    np.testing.assert_allclose(ctrl.references(plan.horizon + 1.0), refs[:, -1], atol=0)
    # the orientation between two instants lies on the rotation from one to the next
    ctrl.step(plan.q0, 0.5 * dt)
    rot = last_references(ctrl._packed)[0, 3:].reshape(3, 3)
    r_k, r_k1 = plan.rotation_references[0, 0], plan.rotation_references[0, 1]
    assert angle_between(rot, r_k) == pytest.approx(0.5 * angle_between(r_k1, r_k), rel=1e-9)
    # a closed loop at 2 ms over the motion ends where the rollout ends
    r = plan.run(params)
    q = plan.q0.copy()
    for i in range(round(plan.horizon / 0.002)):
        q = q + 0.002 * ctrl.step(q, i * 0.002)
    assert np.linalg.norm(KUKA.position("ee", q) - r.points[0, -1]) < 2e-3
    assert angle_between(KUKA.pose("ee", q)[:3, :3], r.rotations[0, -1]) < 2e-3


@pytest.mark.parametrize("name", ["kuka-ttc-elbow", "kuka-ttc-ee", "kuka-balanced-elbow-teach",
                                  "kuka-balanced-ee-teach", "kuka-constrained-elbow", "kuka-constrained-ee",
                                  "nao-ttc-left", "nao-ttc-right", "nao-balanced", "nao-tolerance-left",
                                  "nao-tolerance-right", "panda-balanced", "panda-constrained-ee"])
def test_a_smooth_end_the_command_at_the_horizon_carries_on(name: str) -> None:
    """At T the final references hold and the last feed-forward dies away: the command changes by no more than the
    motion's typical per-step change (its median, or its largest over the last ten steps; its largest of all where
    the end chatters); where the motion still moved at T, dropping the feed-forward at once (the old end) jumped by
    more."""
    import warnings

    from softprio.scenarios import learn
    from softprio.scenarios.learn import deployed_problem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem = build_problem(load_scenario(name))
    result = learn(problem, max_evals=100)
    deployed = deployed_problem(problem, result)
    params = result.params if deployed.plan.controller.uses_priorities else None
    ctrl = LearnedController.from_problem(deployed, params)
    r = deployed.plan.run(params)
    horizon = deployed.plan.horizon
    at_end = np.abs(ctrl.step(r.q[-1], horizon) - r.qdot[-1]).max()
    dropped = np.abs(ctrl.step(r.q[-1], horizon + 5.0) - r.qdot[-1]).max()  # the feed-forward gone: the old end
    steps = np.diff(r.qdot, axis=0)
    changes = np.abs(steps).max(axis=1)
    typical = max(float(np.median(changes)), float(changes[-10:].max()))  # over the motion, and near its end
    # a motion that chatters at its end (a joint's velocity change flips sign step after step, as some learned NAO
    # motions do) carries its chatter on at T, growing as it grew: there the bound is its largest change
    flips = ((steps[-10:][1:] * steps[-10:][:-1] < 0.0) & (np.abs(steps[-10:][1:]) > 10 * np.median(changes)))
    if flips.sum(axis=0).max() >= 5:
        typical = float(changes.max())
    assert at_end <= 1.1 * typical + 1e-9, (at_end, typical)
    # still moving at T, and smoothly (panda-constrained-ee's motion of 100 rollouts, learned gains and all, chatters
    # to its end: there the drop is lost in the chatter): the drop was the jump, larger than a step of the motion
    if name == "kuka-ttc-elbow":
        assert dropped > 2 * at_end and dropped > float(np.median(changes)), (dropped, at_end, np.median(changes))


def test_general_references_leave_the_last_steps_priorities() -> None:
    plan = _frame_plan(OTC())
    params = params_for(plan)
    ctrl = LearnedController(plan, params)
    ctrl.step(plan.q0, 0.0)
    before = ctrl.last_alpha()
    ctrl.references(0.9 * plan.horizon)
    np.testing.assert_array_equal(ctrl.last_alpha(), before)


# -- the fast path and its checks ---------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["position", "general"])
def test_every_accepted_form_of_q_and_t_gives_the_fast_paths_command(kind: str) -> None:
    """What a loop passes (C-contiguous float64 q, a float t) goes straight into the compiled step; every other
    accepted form (a list, float32, a read-only or strided array, an int or numpy time) is converted first and gives
    the same command."""
    plan = kuka_plan(OTC()) if kind == "position" else _frame_plan(OTC())
    ctrl = LearnedController(plan, params_for(plan))
    q = (Q0 + 0.01).astype(np.float32).astype(np.float64)  # exact in float32 too
    ref = ctrl.step(q, 1.0).copy()
    readonly = q.copy()
    readonly.setflags(write=False)
    strided = np.repeat(q, 2)[::2]
    for qq in (list(q), q.astype(np.float32), readonly, strided):
        np.testing.assert_array_equal(ctrl.step(qq, 1.0), ref)
    for tt in (1, np.float64(1.0), np.int64(1)):
        np.testing.assert_array_equal(ctrl.step(q, tt), ref)  # type: ignore[arg-type]
    out = np.full(7, 7.0)
    with pytest.raises(InputError, match="finite"):
        ctrl.step(np.full(7, np.inf), 1.0, out)
    with pytest.raises(InputError, match="shape"):
        ctrl.step(np.zeros(8), 1.0, out)
    with pytest.raises(InputError, match="out must be"):
        ctrl.step(q, 1.0, np.zeros(7, dtype=np.float32))
    with pytest.raises(InputError, match="finite time"):
        ctrl.step(q, True)
    np.testing.assert_array_equal(out, 7.0)  # nothing written on bad input


@pytest.mark.parametrize("kind", ["position", "general"])
def test_the_typed_step_refuses_other_types_and_buffers_of_the_wrong_size(kind: str) -> None:
    from softprio.rollout.general_step import pack_general_plan
    from softprio.rollout.online import typed_step
    from softprio.rollout.step import pack_plan

    plan = kuka_plan(OTC()) if kind == "position" else _frame_plan(OTC())
    packed = (pack_plan if kind == "position" else pack_general_plan)(plan, params_for(plan))
    call = typed_step(packed.general)
    out = np.zeros(7)
    assert call(packed.floats, packed.ints, packed.work, packed.locked, Q0.copy(), 0.5, out) >= 0
    with pytest.raises(TypeError):
        call(packed.floats, packed.ints, packed.work, packed.locked, Q0.astype(np.float32), 0.5, out)
    with pytest.raises(TypeError):
        call(packed.floats, packed.ints, packed.work, packed.locked, np.zeros((1, 7)), 0.5, out)
    short = packed.floats[:-1].copy()
    short.setflags(write=False)
    out[:] = 5.0
    assert call(short, packed.ints, packed.work, packed.locked, Q0.copy(), 0.5, out) == -3
    assert call(packed.floats, packed.ints, packed.work[:-1].copy(), packed.locked, Q0.copy(), 0.5, out) == -3
    assert call(packed.floats, packed.ints, packed.work, packed.locked, np.zeros(6), 0.5, out) == -3
    ints = packed.ints[:5].copy()
    ints.setflags(write=False)
    assert call(packed.floats, ints, packed.work, packed.locked, Q0.copy(), 0.5, out) == -3
    np.testing.assert_array_equal(out, 5.0)


def test_buffer_views_equal_numpys_slices_and_reshapes() -> None:
    from numba import njit

    from softprio.rollout.buffers import view

    @njit
    def cut(fb, ib, bb):  # type: ignore[no-untyped-def]
        a = view(fb, 3, (2, 3, 4))
        b = view(fb, 27, 5)
        c = view(ib, 1, (2, 2))
        d = view(bb, 2, 3)
        a[1, 2, 3] = -1.0  # a view writes through to its buffer
        return a.sum(), b.sum(), c[1, 0], c.sum(), d[0], d.shape[0], a.strides[0], a.strides[1]

    fb = np.arange(40.0)
    ib = np.arange(10, dtype=np.int64)
    bb = np.array([False, False, True, False, True])
    expect_a = fb[3:27].reshape(2, 3, 4).copy()
    expect_a[1, 2, 3] = -1.0
    got = cut(fb, ib, bb)
    assert got == (expect_a.sum(), fb[27:32].sum(), ib[1:5].reshape(2, 2)[1, 0], ib[1:5].sum(), True, 3, 96, 32)
    assert fb[26] == -1.0


@pytest.mark.parametrize("kind", ["position", "general"])
def test_a_loops_arguments_take_the_fast_path(kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A C-contiguous float64 q, a float t and an out array never reach the checked (slower) path."""
    plan = kuka_plan(OTC()) if kind == "position" else _frame_plan(OTC())
    ctrl = LearnedController(plan, params_for(plan))
    out = np.empty(7)
    expect = ctrl.step(Q0, 0.3, out).copy()

    def refuse(*_a: object) -> None:
        raise AssertionError("the checked path was taken")

    monkeypatch.setattr(ctrl, "_step_checked", refuse)
    np.testing.assert_array_equal(ctrl.step(Q0, 0.3, out), expect)
    np.testing.assert_array_equal(ctrl.step(Q0, 0.3), expect)
    with pytest.raises(AssertionError, match="checked path"):
        ctrl.step(list(Q0), 0.3)
