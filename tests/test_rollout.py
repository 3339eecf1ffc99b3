"""Controllers, priority profiles and the rollout engine (compiled kernel against the numpy reference)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softprio import InputError
from softprio.control import OTC, SoftWeighted, StrictHierarchy, damped_pinv, hierarchy_velocity
from softprio.priorities import PriorityProfile
from softprio.robots import Robot, kuka_lwr4, nao_start_configuration, nao_two_arms
from softprio.rollout import RolloutPlan, rollout
from softprio.tasks import TOLERANCE_BAND, ReachingTask, TrackingTask, min_jerk

KUKA = kuka_lwr4()
NAO = nao_two_arms()
Q0_KUKA = np.deg2rad([0, 30, 0, -60, 0, 45, 0])
# The KUKA with joints 1 and 4 limited to ±0.05 rad about Q0_KUKA, so that limits bind within a short rollout.
_TIGHT = KUKA.joint_limits.copy()
_TIGHT[[0, 3]] = np.c_[Q0_KUKA[[0, 3]] - 0.05, Q0_KUKA[[0, 3]] + 0.05]
KUKA_TIGHT = Robot("kuka_tight", KUKA.points, joint_limits=_TIGHT)
N = 120
DT = 0.01


def kuka_tasks(ee_shift=(0.1, 0.1, -0.1), elbow_shift=(-0.1, 0.05, 0.05), n_steps=N):
    tau = np.linspace(0, 1, n_steps + 1)[:, None]
    ee0, el0 = KUKA.position("ee", Q0_KUKA), KUKA.position("elbow", Q0_KUKA)
    return [
        TrackingTask("ee", ee0 + np.asarray(ee_shift) * tau),
        TrackingTask("elbow", el0 + np.asarray(elbow_shift) * tau),
    ]


def nao_tasks(tolerance=0.0):
    return [
        ReachingTask("left_hand", [-0.0293, 0.2254, 0.2783], tolerance=tolerance),
        ReachingTask("right_hand", [0.0635, -0.3107, 0.0100]),
    ]


CONTROLLERS = [
    OTC("exact"),
    OTC("thesis"),
    SoftWeighted(),
    StrictHierarchy(),
    StrictHierarchy(order=(1, 0), form="thesis"),
    StrictHierarchy(switches=((0.5, (1, 0)),)),
    OTC("exact", projected_damping=0.03),
    StrictHierarchy(order=(1, 0), projected_damping=0.05),
]


def params_for(plan: RolloutPlan, seed: int):
    if plan.n_params == 0:
        return None
    return np.random.default_rng(seed).uniform(-5, 5, plan.n_params)


@pytest.mark.parametrize("controller", CONTROLLERS, ids=lambda c: f"{type(c).__name__}-{c.form}")
@pytest.mark.parametrize("robot_name", ["kuka", "nao"])
def test_compiled_kernel_equals_numpy_reference(controller, robot_name: str) -> None:
    if robot_name == "kuka":
        plan = RolloutPlan(KUKA, kuka_tasks(), controller, Q0_KUKA, DT, N)
    else:
        plan = RolloutPlan(NAO, nao_tasks(tolerance=0.05), controller, nao_start_configuration(NAO), DT, N)
    for seed in range(2):
        p = params_for(plan, seed)
        fast, slow = plan.run(p), plan.run(p, implementation="numpy")
        for name in ("q", "qdot", "points", "errors", "alpha"):
            np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("controller", CONTROLLERS, ids=lambda c: f"{type(c).__name__}-{c.form}")
def test_compiled_kernel_equals_numpy_reference_for_three_tasks(controller) -> None:
    from softprio.robots.builtin import KUKA_LWR4_DH, KUKA_LWR4_LIMITS
    from softprio.robots.transforms import trans

    robot = Robot.from_dh(KUKA_LWR4_DH, base=trans(z=0.11), tool=trans(z=0.18), joint_limits=KUKA_LWR4_LIMITS,
                          extra_points={"elbow": 3, "wrist": 5})
    tau = np.linspace(0, 1, N + 1)[:, None]
    wrist0 = robot.position("wrist", Q0_KUKA)
    tasks = [*kuka_tasks(), TrackingTask("wrist", wrist0 + np.array([0.0, -0.05, 0.05]) * tau)]
    ctl = controller
    if isinstance(controller, StrictHierarchy) and controller.order is not None:
        ctl = StrictHierarchy(order=(1, 0, 2), form=controller.form)
    elif isinstance(controller, StrictHierarchy) and controller.switches:
        ctl = StrictHierarchy(switches=((0.5, (2, 1, 0)),))
    plan = RolloutPlan(robot, tasks, ctl, Q0_KUKA, DT, N)
    p = params_for(plan, 5)
    fast, slow = plan.run(p), plan.run(p, implementation="numpy")
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.errors, slow.errors, rtol=0, atol=1e-9)


def test_kernel_equals_reference_when_joint_limits_bind() -> None:
    # Joints 1 and 4 of KUKA_TIGHT hit their limits, exercising the re-solve passes.
    tasks = kuka_tasks()
    for controller in CONTROLLERS:
        plan = RolloutPlan(KUKA_TIGHT, tasks, controller, Q0_KUKA, DT, N)
        p = params_for(plan, 4)
        fast, slow = plan.run(p), plan.run(p, implementation="numpy")
        lo, hi = KUKA_TIGHT.joint_limits[:, 0], KUKA_TIGHT.joint_limits[:, 1]
        assert (np.minimum(fast.q - lo, hi - fast.q) < 0.01).any(), "the test should reach a joint limit"
        np.testing.assert_allclose(fast.q, slow.q, atol=1e-9)
        np.testing.assert_allclose(fast.errors, slow.errors, atol=1e-9)


def test_single_task_tracks_reachable_reference_with_shrinking_error() -> None:
    ee0 = KUKA.position("ee", Q0_KUKA)
    ref = min_jerk(ee0 + np.array([0.02, -0.02, 0.01]), ee0 + np.array([0.15, 0.1, -0.1]), N)
    res = rollout(KUKA, [TrackingTask("ee", ref)], StrictHierarchy(), Q0_KUKA, DT, N)
    err = res.errors[:, 0]
    assert err[0] > 0.02
    assert np.all(np.diff(err[:40]) < 0), "error must shrink while converging"
    assert err[-1] < 1e-4


@pytest.mark.parametrize("form", ["exact", "thesis"])
@pytest.mark.parametrize("top", [0, 1])
def test_one_hot_otc_equals_strict_hierarchy(form: str, top: int) -> None:
    tasks = kuka_tasks()
    alpha = np.zeros((N, 2))
    alpha[:, top] = 1.0
    otc = rollout(KUKA, tasks, OTC(form=form), Q0_KUKA, DT, N, alpha=alpha)
    strict = rollout(KUKA, tasks, StrictHierarchy(order=(top, 1 - top), form=form), Q0_KUKA, DT, N)
    np.testing.assert_allclose(otc.q, strict.q, atol=1e-12)
    np.testing.assert_array_equal(strict.alpha, alpha)


@pytest.mark.parametrize("form", ["exact", "thesis"])
def test_top_task_is_unaffected_by_lower_tasks(form: str) -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(KUKA.joint_limits[:, 0], KUKA.joint_limits[:, 1])
        jacs = np.stack([KUKA.jacobian("ee", q), KUKA.jacobian("elbow", q)])
        vels = rng.normal(size=(2, 3))
        # The residual coupling of a damped hierarchy is O(λ² / σ_min(J_top)²); λ = 1e-4 leaves ~1e-7.
        damping = 1e-4
        both = hierarchy_velocity(jacs, vels, np.array([0, 1]), 2, form, damping)
        alone = hierarchy_velocity(jacs, vels, np.array([0, 1]), 1, form, damping)
        sigma_min = np.linalg.svd(jacs[0], compute_uv=False)[-1]
        np.testing.assert_allclose(jacs[0] @ both, jacs[0] @ alone, atol=10 * damping**2 / sigma_min**2)
    # Along a rollout, at every visited configuration, the top task's commanded velocity is the one it would
    # get alone.
    tasks = kuka_tasks()
    res = rollout(KUKA, tasks, StrictHierarchy(form=form), Q0_KUKA, DT, N)
    for k in range(0, N, 10):
        q = res.q[k]
        jac = KUKA.jacobian("ee", q)
        v = res.references[0, k + 1] - res.references[0, k]
        v = v / DT + tasks[0].gain * (res.references[0, k] - res.points[0, k])
        np.testing.assert_allclose(jac @ res.qdot[k], jac @ damped_pinv(jac, 0.01) @ v, atol=1e-9)


def test_exact_form_tracks_a_compatible_lower_task_the_thesis_form_does_not() -> None:
    # Elbow motion along the joint-1 circle needs joint 1, which also moves the ee: compatible through the
    # null space, but only the exact form compensates the coupling.
    tasks = kuka_tasks(ee_shift=(0.05, 0.0, 0.0), elbow_shift=(0.0, 0.0, 0.0))
    exact = rollout(KUKA, tasks, StrictHierarchy(form="exact"), Q0_KUKA, DT, N)
    thesis = rollout(KUKA, tasks, StrictHierarchy(form="thesis"), Q0_KUKA, DT, N)
    assert exact.errors[:, 1].sum() < 0.5 * thesis.errors[:, 1].sum()
    assert max(exact.errors[:, 0].max(), thesis.errors[:, 0].max()) < 1e-4


def test_damped_inverse_handles_rank_deficiency() -> None:
    jac = KUKA.jacobian("elbow", Q0_KUKA)
    pinv = damped_pinv(jac, 1e-5)
    np.testing.assert_allclose(pinv, np.linalg.pinv(jac), atol=1e-6)
    assert np.all(np.isfinite(damped_pinv(np.zeros((3, 7)), 0.01)))


def test_rollout_through_singular_configuration_stays_finite() -> None:
    q0 = np.zeros(7)  # stretched arm: the ee Jacobian loses rank
    tau = np.linspace(0, 1, N + 1)[:, None]
    ref = KUKA.position("ee", q0) + np.array([0.0, 0.0, 0.3]) * tau  # pulls straight out of reach
    for ctl in CONTROLLERS[:4]:
        tasks = [TrackingTask("ee", ref), TrackingTask("elbow", np.tile(KUKA.position("elbow", q0), (N + 1, 1)))]
        plan = RolloutPlan(KUKA, tasks, ctl, q0, DT, N)
        res = plan.run(params_for(plan, 0))
        assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.errors))


@pytest.mark.parametrize("controller", CONTROLLERS, ids=lambda c: f"{type(c).__name__}-{c.form}")
def test_joint_limits_hold_along_every_rollout(controller) -> None:
    # Joints 1 and 4 of KUKA_TIGHT hit their limits; far-away references push the full KUKA into its own.
    tasks = kuka_tasks()
    plan = RolloutPlan(KUKA_TIGHT, tasks, controller, Q0_KUKA, DT, N)
    res = plan.run(params_for(plan, 1))
    lo, hi = KUKA_TIGHT.joint_limits[:, 0], KUKA_TIGHT.joint_limits[:, 1]
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    assert np.any(np.minimum(res.q - lo, hi - res.q) < 0.01), "the test should reach a limit"
    far = RolloutPlan(KUKA, kuka_tasks(ee_shift=(-1.5, 1.0, -1.0)), controller, Q0_KUKA, DT, N)
    res = far.run(params_for(far, 1))
    assert np.all(res.q >= KUKA.joint_limits[:, 0]) and np.all(res.q <= KUKA.joint_limits[:, 1])
    nao = RolloutPlan(NAO, nao_tasks(), controller, nao_start_configuration(NAO), DT, N).run(
        params_for(RolloutPlan(NAO, nao_tasks(), controller, nao_start_configuration(NAO), DT, N), 1)
    )
    assert np.all(nao.q >= NAO.joint_limits[:, 0]) and np.all(nao.q <= NAO.joint_limits[:, 1])


def test_reaching_with_tolerance_stops_inside_the_sphere() -> None:
    q0 = nao_start_configuration(NAO)
    res = rollout(NAO, nao_tasks(tolerance=0.05), StrictHierarchy(), q0, DT, 200)
    d = res.final_distances(np.array([t.target for t in nao_tasks()]))
    assert d[0] <= 0.05 + 1e-6
    assert d[0] > 0.05 * (1 - TOLERANCE_BAND) - 1e-3, "inside the band the task lets go"
    strict_no_tol = rollout(NAO, nao_tasks(), StrictHierarchy(), q0, DT, 200)
    d_no = strict_no_tol.final_distances(np.array([t.target for t in nao_tasks()]))
    assert d_no[0] < 0.005 and d[1] < d_no[1], "the tolerance frees null space for the other hand"


def test_kernel_constants_match_the_reference() -> None:
    from softprio.control.solve import RANK_ABS_TOL, RANK_TOL
    from softprio.rollout import kernel

    assert kernel._BAND == TOLERANCE_BAND
    assert kernel._RANK_TOL == RANK_TOL
    assert kernel._RANK_ABS_TOL == RANK_ABS_TOL


def test_truncated_pinv_is_exact_for_rank_deficient_jacobians() -> None:
    from softprio.control.solve import truncated_pinv

    rng = np.random.default_rng(11)
    for q in rng.uniform(KUKA.joint_limits[:, 0], KUKA.joint_limits[:, 1], size=(10, 7)):
        jac = KUKA.jacobian("elbow", q)
        np.testing.assert_allclose(truncated_pinv(jac), np.linalg.pinv(jac, rcond=1e-6), atol=1e-10)
        null = np.eye(7) - truncated_pinv(jac) @ jac
        np.testing.assert_allclose(jac @ null, 0.0, atol=1e-12)


def test_seeded_runs_repeat_bit_for_bit() -> None:
    plan = RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N)
    p = params_for(plan, 3)
    a, b = plan.run(p), plan.run(p.copy())
    for name in ("q", "points", "errors", "alpha"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    other = RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(p)
    assert np.array_equal(a.q, other.q)


def test_switching_schedule_swaps_the_stack() -> None:
    ctl = StrictHierarchy(order=(0, 1), switches=((0.6, (1, 0)),))
    res = rollout(KUKA, kuka_tasks(), ctl, Q0_KUKA, DT, N)
    switch = round(0.6 / DT)
    assert np.all(res.alpha[:switch, 0] == 1) and np.all(res.alpha[switch:, 1] == 1)
    before = rollout(KUKA, kuka_tasks(), StrictHierarchy(order=(0, 1)), Q0_KUKA, DT, N)
    np.testing.assert_array_equal(res.q[: switch + 1], before.q[: switch + 1])


@settings(max_examples=50, deadline=None)
@given(
    params=st.lists(st.floats(-10, 10), min_size=10, max_size=10),
    n_steps=st.integers(1, 300),
)
def test_priorities_lie_on_the_simplex(params: list[float], n_steps: int) -> None:
    profile = PriorityProfile(n_tasks=2, n_rbf=5)
    times = np.arange(n_steps) * 0.01
    alpha = profile.alpha(params, times, horizon=max(n_steps * 0.01, 0.01))
    assert alpha.shape == (n_steps, 2)
    assert np.all(alpha >= 0) and np.all(alpha <= 1)
    np.testing.assert_allclose(alpha.sum(axis=1), 1.0, atol=1e-12)


def test_compiled_priorities_equal_the_profile() -> None:
    plan = RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N, PriorityProfile(2, n_rbf=7, scale=1.5, shift=0.3))
    rng = np.random.default_rng(12)
    for _ in range(5):
        p = rng.uniform(-10, 10, plan.n_params)
        np.testing.assert_allclose(plan.alpha(p), plan.alpha(p, "numpy"), rtol=0, atol=1e-14)


def test_profile_bounds_give_near_strict_priorities_and_constant_weights() -> None:
    profile = PriorityProfile(n_tasks=2, n_rbf=4)
    lo, hi = profile.bounds
    alpha = profile.alpha(np.r_[hi[:4], lo[4:]], np.linspace(0, 1, 11), 1.0)
    assert np.all(alpha[:, 0] > 1 - 1e-4)
    alpha = profile.alpha(profile.constant([1.0, 1.0]), np.linspace(0, 1, 11), 1.0)
    np.testing.assert_allclose(alpha, 0.5)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, 0.0, N), r"dt must be a finite number > 0"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, 0), r"n_steps must be an integer in \[1, inf\]"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(n_steps=N - 1), OTC(), Q0_KUKA, DT, N),
         r"reference has 120 samples, the rollout needs n_steps \+ 1 = 121"),
        (lambda: TrackingTask("ee", np.zeros((10, 2))), r"reference must have shape \(n_steps \+ 1, 3\)"),
        (lambda: TrackingTask("ee", np.full((10, 3), np.nan)), r"non-finite samples at steps \[0, 1, 2, 3, 4\]"),
        (lambda: ReachingTask("ee", [0.0, 1.0]), r"target must be a 3-vector"),
        (lambda: ReachingTask("ee", [0, 0, 1], tolerance=-1), r"tolerance must be >= 0"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), np.zeros(6), DT, N), r"q must have shape \(7,\)"),
        (lambda: RolloutPlan(NAO, nao_tasks(), OTC(), np.zeros(10), DT, N),
         r"q0 is outside the joint limits at joint 5 \(LElbowRoll\)"),
        (lambda: RolloutPlan(KUKA, [TrackingTask("wrist", np.zeros((N + 1, 3)))], OTC(), Q0_KUKA, DT, N),
         r"unknown point 'wrist'"),
        (lambda: OTC(form="plain"), r"unknown controller form 'plain'"),
        (lambda: OTC(damping=0.0), r"damping must be a finite number > 0"),
        (lambda: StrictHierarchy(order=(0, 0)).structure(2), r"order must be a permutation"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(np.zeros(3)),
         r"priority parameters must have shape \(10,\)"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(alpha=np.full((N, 2), 0.6)),
         r"priorities must sum to 1 at every step \(on the simplex\); step 0 sums to 1.2"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(alpha=np.tile([1.5, -0.5], (N, 1))),
         r"priorities must be >= 0"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(alpha=np.full((N, 3), 1 / 3)),
         r"priorities must have shape \(120, 2\)"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), StrictHierarchy(), Q0_KUKA, DT, N).run(np.zeros(10)),
         r"StrictHierarchy has fixed priorities"),
        (lambda: RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).run(np.zeros(10), implementation="c"),
         r"unknown implementation 'c'"),
    ],
)
def test_bad_input_raises_package_error(make, message: str) -> None:
    with pytest.raises(InputError, match=message):
        make()


def test_compiled_kinematics_equal_the_robot_models() -> None:
    rng = np.random.default_rng(13)
    for robot, q0, tasks in ((KUKA, Q0_KUKA, kuka_tasks()), (NAO, nao_start_configuration(NAO), nao_tasks())):
        plan = RolloutPlan(robot, tasks, OTC(), q0, DT, N)
        for q in rng.uniform(robot.joint_limits[:, 0], robot.joint_limits[:, 1], size=(5, robot.n_joints)):
            pos, jac = plan.kinematics(q)
            for i, task in enumerate(tasks):
                np.testing.assert_allclose(pos[i], robot.position(task.point, q), atol=1e-14)
                np.testing.assert_allclose(jac[i], robot.jacobian(task.point, q), atol=1e-14)


@pytest.mark.parametrize("rank", [0, 1, 2, 3])
def test_compiled_truncated_inverse_equals_the_reference_at_every_rank(rank: int) -> None:
    from softprio.control.solve import truncated_pinv
    from softprio.rollout.kernel import _truncated_pinv3

    rng = np.random.default_rng(14 + rank)
    for _ in range(20):
        left, right = rng.normal(size=(3, rank)), rng.normal(size=(rank, 7))
        jac = (left @ right)[None] * rng.uniform(0.01, 2.0)
        out = np.zeros((1, 7, 3))
        _truncated_pinv3.py_func(jac, 0, 7, out, 0)  # the helper is inlined in the kernel: test its Python body
        np.testing.assert_allclose(out[0], truncated_pinv(jac[0]), atol=1e-9)
    # and compiled, through a rollout that visits rank-1 Jacobians: the stretched KUKA (elbow on joint 1's axis)
    tasks = kuka_tasks(n_steps=20)
    res = rollout(KUKA, tasks, OTC(), np.zeros(7), DT, 20, params=np.zeros(10))
    slow = rollout(KUKA, tasks, OTC(), np.zeros(7), DT, 20, params=np.zeros(10), implementation="numpy")
    np.testing.assert_allclose(res.q, slow.q, atol=1e-9)


def test_long_rollouts_do_not_drift_from_the_reference() -> None:
    # The kernel advances each joint's sine and cosine by angle addition between exact refreshes.
    n_steps = 600
    tau = np.linspace(0, 1, n_steps + 1)[:, None]
    ee0 = KUKA.position("ee", Q0_KUKA)
    circle = ee0 + 0.1 * np.c_[np.cos(6 * np.pi * tau) - 1, np.sin(6 * np.pi * tau), 0 * tau]
    plan = RolloutPlan(KUKA, [TrackingTask("ee", circle)], StrictHierarchy(), Q0_KUKA, DT, n_steps)
    fast, slow = plan.run(), plan.run(implementation="numpy")
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-9)
    assert np.abs(fast.qdot).max() * DT > 0.005, "joints should move by several mrad per step"


# -- the projected levels' damping ---------------------------------------------------------------------------------


def _speed_jumps(qdot: np.ndarray, bound: float) -> int:
    """Steps at which some joint's velocity changes by more than a quarter of the speed bound."""
    return int((np.abs(np.diff(qdot, axis=0)).max(axis=1) > 0.25 * bound).sum())


def test_projected_damping_leaves_a_one_task_stack_and_the_default_alone() -> None:
    tasks = kuka_tasks()[:1]
    plain = RolloutPlan(KUKA, tasks, StrictHierarchy(), Q0_KUKA, DT, N).run(None)
    damped = RolloutPlan(KUKA, tasks, StrictHierarchy(projected_damping=0.5), Q0_KUKA, DT, N).run(None)
    np.testing.assert_array_equal(plain.q, damped.q)  # no level below the top: nothing to damp
    same = RolloutPlan(KUKA, kuka_tasks(), OTC(projected_damping=0.01), Q0_KUKA, DT, N)  # = the damping
    base = RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N)
    p = params_for(base, 0)
    np.testing.assert_array_equal(same.run(p).q, base.run(p).q)
    assert RolloutPlan(KUKA, kuka_tasks(), OTC(), Q0_KUKA, DT, N).projected_damping == OTC().damping
    lower = RolloutPlan(KUKA, kuka_tasks(), OTC(projected_damping=0.05), Q0_KUKA, DT, N)
    assert not np.array_equal(lower.run(p).q, base.run(p).q)


def test_projected_damping_quiets_a_conflicting_lower_task_and_keeps_the_top_one() -> None:
    """kuka-ttc-elbow's strict hierarchy ee > elbow: the elbow's projected Jacobian nears a singularity late in the
    motion, and at λ = 0.01 the commanded velocities jump by more than a quarter of the 2 rad/s bound from step to
    step (at 70 of 199 steps, measured); with the projected level damped at 0.02, at 1 step, and the end effector,
    on top, tracks no worse (its error sum 0.0666 → 0.0529 m; the elbow's 3.52 → 3.43 m, measured)."""
    import warnings

    from softprio.scenarios import build_problem, load_scenario
    from softprio.scenarios.overrides import apply_overrides

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario("kuka-ttc-elbow")
        runs = {}
        for lam in (0.01, 0.02):  # 0.01: λ_p = λ, as without the setting
            over = {"controller.type": "strict", "controller.order": ["ee", "elbow"],
                    "controller.projected_damping": lam}
            problem = build_problem(apply_overrides(sc, over))
            runs[lam] = (problem.plan.run(None), problem.evaluate(None))
    bound = float(sc.controller.speed_bound)  # type: ignore[arg-type]
    assert _speed_jumps(runs[0.01][0].qdot, bound) >= 40
    assert _speed_jumps(runs[0.02][0].qdot, bound) <= 3
    ee = 0  # the top task
    assert runs[0.02][1].errors[ee] <= 1.01 * runs[0.01][1].errors[ee]


@pytest.mark.parametrize(("make", "message"), [
    (lambda: OTC(projected_damping=0.0), "projected_damping must be a finite number > 0"),
    (lambda: StrictHierarchy(projected_damping=float("nan")), "projected_damping must be a finite number > 0"),
])
def test_a_bad_projected_damping_is_refused(make, message: str) -> None:
    with pytest.raises(InputError, match=message):
        make()


def test_projected_damping_changes_nothing_where_no_jacobian_is_projected() -> None:
    """The thesis form inverts each task's own Jacobian: λ_p has nothing to damp there."""
    a = RolloutPlan(KUKA, kuka_tasks(), OTC("thesis"), Q0_KUKA, DT, N)
    b = RolloutPlan(KUKA, kuka_tasks(), OTC("thesis", projected_damping=0.5), Q0_KUKA, DT, N)
    p = params_for(a, 1)
    np.testing.assert_array_equal(a.run(p).q, b.run(p).q)
    np.testing.assert_array_equal(a.run(p, implementation="numpy").q, b.run(p, implementation="numpy").q)
