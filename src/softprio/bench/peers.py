"""The rollout controller written as a plain Python loop over a peer kinematics library (benchmark baselines).

Two peers compute the KUKA LWR IV+ kinematics, each built from *our* DH table
(:data:`softprio.robots.builtin.KUKA_LWR4_DH`, base Tz(0.11), tool Tz(0.18); the elbow is the frame after joint 3
with identity tool), never from the libraries' own LWR4 models:

- ``"pinocchio"`` (PyPI ``pin``): a :class:`pinocchio.Model` built programmatically, seven revolute-z joints whose
  placements are the DH link transforms, with operational frames ``"ee"`` and ``"elbow"``. One step calls
  ``computeJointJacobians`` and ``updateFramePlacements`` once, then reads each frame's position and
  ``LOCAL_WORLD_ALIGNED`` Jacobian.
- ``"rtb"`` (PyPI ``roboticstoolbox-python``): one ETS per point from a ``DHRobot`` of our table
  (``robot.ets()``, base and tool included); one step calls ``ETS.eval`` and ``ETS.jacob0`` per point.

Everything else is the same numpy controller for both peers, and it is the controller of
:mod:`softprio.control.solve` / :mod:`softprio.rollout.reference` / :mod:`softprio.rollout.kernel` step for step:
v_i = ẋ_d + K (x_d − x) with the tolerance activation a_i scaling each task's contribution and projector; each
task's damped inverse J_i# = J_iᵀ (J_i J_iᵀ + λ² I)⁻¹ (velocities) and truncated pseudo-inverse J_i⁺ (projectors)
once per solve; the hierarchies of the plan's controller structure in its form (``"exact"`` or ``"thesis"``),
each level's step scaled down so no joint speed exceeds ``plan.max_joint_speed``; q̇ = Σ_h w_h h; and joint
limits by clamping with re-solving (joints that would leave their limits are locked, i.e. their Jacobian columns
zeroed, and the step is re-solved, at most ``plan.max_passes`` solves; the final q is clipped).
The peer libraries are imported lazily inside functions, so this module imports without them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.control.solve import speed_scale, truncated_pinv
from softprio.errors import InputError
from softprio.robots.builtin import KUKA_LWR4_DH
from softprio.rollout.reference import rollout_reference

Array = NDArray[np.float64]

#: Peer names and the Python module each one needs.
PEER_MODULES: dict[str, str] = {"pinocchio": "pinocchio", "rtb": "roboticstoolbox"}

#: Base offset and tool length of our KUKA LWR IV+ model [m] (see :func:`softprio.robots.kuka_lwr4`).
KUKA_BASE_Z = 0.11
KUKA_TOOL_Z = 0.18
#: Number of DH rows of the elbow chain.
KUKA_ELBOW_ROWS = 3

#: Kinematics of one step: q (n,) → (positions (n_tasks, 3) [m], position Jacobians (n_tasks, 3, n) [m/rad]).
Kinematics = Callable[[Array], tuple[Array, Array]]


def peer_unavailable_reason(peer: str) -> str | None:
    """Why ``peer`` (``"pinocchio"`` or ``"rtb"``) cannot run here, or ``None`` when it can."""
    if peer not in PEER_MODULES:
        raise InputError(f"unknown peer {peer!r}; expected one of {list(PEER_MODULES)}")
    module = PEER_MODULES[peer]
    try:
        __import__(module)
    except Exception as exc:  # ImportError, or a broken binary wheel raising something else on import
        return f"{module} is not importable ({type(exc).__name__}: {exc}); install the 'bench' extra"
    return None


def _check_kuka_plan(plan: Any) -> list[str]:
    """The task point names of ``plan``, which must be a KUKA LWR IV+ plan over points "ee"/"elbow"."""
    if plan.robot.name != "kuka_lwr4" or plan.robot.n_joints != len(KUKA_LWR4_DH):
        raise InputError(f"the peer rollouts model only the KUKA LWR IV+ (kuka_lwr4), got robot {plan.robot.name!r}")
    points = [t.point for t in plan.tasks]
    bad = [p for p in points if p not in ("ee", "elbow")]
    if bad:
        raise InputError(f"the peer rollouts know the KUKA points 'ee' and 'elbow' only, got {bad}")
    return points


# -- kinematics -----------------------------------------------------------------------------------------------


def pinocchio_kuka_model() -> tuple[Any, Any, dict[str, int]]:
    """Our KUKA LWR IV+ as a Pinocchio model: ``(model, data, frame ids by point name)``.

    Joint i (revolute about its local z) is placed at the previous DH link transform Tz(d)·Tx(a)·Rx(alpha)
    (the base transform Tz(0.11) for the first joint); frame ``"ee"`` sits on joint 7 at the last link transform
    times the tool Tz(0.18), frame ``"elbow"`` on joint 3 at the third link transform.
    """
    import pinocchio as pin

    def link(d: float, a: float, alpha: float) -> Any:
        rot = pin.utils.rotate("x", alpha)
        return pin.SE3(np.eye(3), np.array([0.0, 0.0, d])) * pin.SE3(rot, np.array([a, 0.0, 0.0]))

    model = pin.Model()
    model.name = "kuka_lwr4"
    parent = 0
    placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, KUKA_BASE_Z]))
    joint_ids = []
    for i, (d, a, alpha) in enumerate(KUKA_LWR4_DH):
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"a{i + 1}")
        joint_ids.append(parent)
        placement = link(d, a, alpha)
    tool = pin.SE3(np.eye(3), np.array([0.0, 0.0, KUKA_TOOL_Z]))
    ee_placement = placement * tool
    elbow_placement = link(*KUKA_LWR4_DH[KUKA_ELBOW_ROWS - 1])
    frames = {
        "ee": model.addFrame(pin.Frame("ee", joint_ids[-1], ee_placement, pin.FrameType.OP_FRAME)),
        "elbow": model.addFrame(
            pin.Frame("elbow", joint_ids[KUKA_ELBOW_ROWS - 1], elbow_placement, pin.FrameType.OP_FRAME)
        ),
    }
    return model, model.createData(), frames


def pinocchio_kinematics(points: list[str]) -> Kinematics:
    """Per-step positions and position Jacobians of ``points`` from Pinocchio (see :func:`pinocchio_kuka_model`)."""
    import pinocchio as pin

    model, data, frames = pinocchio_kuka_model()
    fids = [frames[p] for p in points]
    n_tasks, n = len(points), model.nv
    ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    compute_jacobians, update_frames, frame_jacobian = (
        pin.computeJointJacobians, pin.updateFramePlacements, pin.getFrameJacobian,
    )  # fmt: skip
    omf = data.oMf

    def kin(q: Array) -> tuple[Array, Array]:
        compute_jacobians(model, data, q)
        update_frames(model, data)
        x = np.empty((n_tasks, 3))
        jac = np.empty((n_tasks, 3, n))
        for i, fid in enumerate(fids):
            x[i] = omf[fid].translation
            jac[i] = frame_jacobian(model, data, fid, ref)[:3]
        return x, jac

    return kin


def rtb_kuka_ets() -> dict[str, Any]:
    """Our KUKA LWR IV+ as Robotics Toolbox ETS, one per point: ``{"ee": ETS (7 joints), "elbow": ETS (3)}``.

    Each comes from ``DHRobot([RevoluteDH(d, a, alpha), …], base=SE3.Tz(0.11), tool=…).ets()`` with our table.
    """
    from roboticstoolbox import DHRobot, RevoluteDH
    from spatialmath import SE3

    base = SE3.Tz(KUKA_BASE_Z)
    ee = DHRobot([RevoluteDH(d=d, a=a, alpha=al) for d, a, al in KUKA_LWR4_DH], base=base, tool=SE3.Tz(KUKA_TOOL_Z))
    elbow = DHRobot([RevoluteDH(d=d, a=a, alpha=al) for d, a, al in KUKA_LWR4_DH[:KUKA_ELBOW_ROWS]], base=base)
    return {"ee": ee.ets(), "elbow": elbow.ets()}


def rtb_kinematics(points: list[str]) -> Kinematics:
    """Per-step positions and position Jacobians of ``points`` from Robotics Toolbox ETS ``eval`` + ``jacob0``."""
    all_ets = rtb_kuka_ets()
    chains = [(all_ets[p], all_ets[p].n) for p in points]
    n_tasks, n = len(points), len(KUKA_LWR4_DH)

    def kin(q: Array) -> tuple[Array, Array]:
        x = np.empty((n_tasks, 3))
        jac = np.zeros((n_tasks, 3, n))
        for i, (ets, k) in enumerate(chains):
            qk = q[:k]
            x[i] = ets.eval(qk)[:3, 3]
            jac[i, :, :k] = ets.jacob0(qk)[:3]
        return x, jac

    return kin


KINEMATICS: dict[str, Callable[[list[str]], Kinematics]] = {"pinocchio": pinocchio_kinematics, "rtb": rtb_kinematics}


# -- the controller loop ------------------------------------------------------------------------------------------


def _task_inverses(jacs: Array, lam2: float) -> tuple[Array, Array]:
    """Damped inverses J# = Jᵀ (J Jᵀ + λ² I)⁻¹ and truncated pseudo-inverses J⁺ of a stack (m, 3, n).

    J⁺ is :func:`softprio.control.solve.truncated_pinv`, the controller's own. Both have shape (m, n, 3).
    """
    gram = jacs @ jacs.transpose(0, 2, 1)
    # (J Jᵀ + λ²I) is symmetric, so J# = (solve(G, J))ᵀ.
    damped = cast(Array, np.linalg.solve(gram + lam2 * np.eye(3), jacs).transpose(0, 2, 1))
    truncated = np.stack([truncated_pinv(j) for j in jacs])
    return damped, truncated


def _damped_pinv(jac: Array, lam2: float) -> Array:
    """J# = Jᵀ (J Jᵀ + λ² I)⁻¹ of one (3, n) matrix, shape (n, 3) (one unbatched solve: faster for one matrix)."""
    return cast(Array, np.linalg.solve(jac @ jac.T + lam2 * np.eye(3), jac).T)


def _add_scaled(h: Array, delta: Array, vmax: float) -> Array:
    """h + s·δ with the controller's joint speed scale s (:func:`softprio.control.solve.speed_scale`)."""
    return h + speed_scale(h, delta, vmax) * delta


def _hierarchy(
    jacs: Array,
    vels: Array,
    acts: Array,
    damped: Array,
    truncated: Array,
    order: NDArray[np.int64],
    depth: int,
    exact: bool,
    lam2: float,
    vmax: float,
    eye: Array,
    lam2p: float,
) -> Array:
    """Joint velocity of one stack (see :func:`softprio.control.solve.hierarchy_velocity`), shape (n,).

    With Ĵ_k = J_k N_{k−1}: exact δ_k = a_k Ĵ_k# (v_k − J_k h), thesis δ_k = a_k N_{k−1} J_k# v_k; then
    h ← h + s_k δ_k with the joint speed scale s_k ∈ [0, 1] (|h_j| ≤ ``vmax``) and N_k = N_{k−1} − a_k Ĵ_k⁺ Ĵ_k.
    ``damped`` and ``truncated`` hold each task's own J# and J⁺ (level 1 uses them); ``lam2p`` is λ_p², the
    damping of the exact form's projected levels.
    """
    top = order[0]
    a1 = acts[top]
    h = _add_scaled(np.zeros(eye.shape[0]), a1 * (damped[top] @ vels[top]), vmax)
    if depth == 1:
        return h
    null = eye - a1 * (truncated[top] @ jacs[top])
    for level in range(1, depth):
        t = order[level]
        jac, a = jacs[t], acts[t]
        jac_proj = jac @ null
        if exact:
            delta = a * (_damped_pinv(jac_proj, lam2p) @ (vels[t] - jac @ h))
        else:
            delta = a * (null @ (damped[t] @ vels[t]))
        h = _add_scaled(h, delta, vmax)
        if level < depth - 1:
            null = null - a * (truncated_pinv(jac_proj) @ jac_proj)
    return h


def peer_rollout(
    plan: Any, peer: str, params: ArrayLike | None = None, alpha: ArrayLike | None = None
) -> tuple[Array, Array, Array, Array]:
    """Simulate ``plan`` (a KUKA :class:`~softprio.rollout.RolloutPlan`) with the peer's kinematics.

    Args:
        plan: the rollout plan; its robot must be :func:`softprio.robots.kuka_lwr4`.
        peer: ``"pinocchio"`` or ``"rtb"``.
        params, alpha: priorities as for :meth:`RolloutPlan.run` (converted with :meth:`RolloutPlan.weights`).

    Returns:
        ``(q, qdot, x, err)`` with shapes (N+1, n) [rad], (N, n) [rad/s], (n_tasks, N+1, 3) [m], (N+1, n_tasks)
        [m], as :func:`softprio.rollout.reference.rollout_reference`.
    """
    if peer not in KINEMATICS:
        raise InputError(f"unknown peer {peer!r}; expected one of {list(KINEMATICS)}")
    points = _check_kuka_plan(plan)
    weights, _ = plan.weights(params, alpha)
    kin = KINEMATICS[peer](points)
    return _loop(plan, np.ascontiguousarray(weights), kin)


def _loop(plan: Any, weights: Array, kin: Kinematics) -> tuple[Array, Array, Array, Array]:
    """The closed loop of :func:`peer_rollout`: the reference loop with the peer's kinematics and a batched numpy
    controller (the same maths as :mod:`softprio.control.solve`, with each task's inverses computed once)."""
    orders, depths = plan.structure.orders, plan.structure.depths
    if np.ndim(plan.max_joint_speed):
        raise InputError("the peer loops take one joint speed bound for every joint, not one per joint")
    exact, lam2, vmax = plan.form == "exact", plan.damping**2, float(plan.max_joint_speed)
    lam2p = plan.projected_damping**2
    eye = np.eye(plan.robot.n_joints)

    def step(jacs: Array, vels: Array, acts: Array, w: Array) -> Array:
        damped, truncated = _task_inverses(jacs, lam2)
        qdot = np.zeros(eye.shape[0])
        for hh in range(depths.shape[0]):
            if w[hh] != 0.0:
                qdot += w[hh] * _hierarchy(jacs, vels, acts, damped, truncated, orders[hh], int(depths[hh]), exact,
                                           lam2, vmax, eye, lam2p)
        return qdot

    return rollout_reference(plan, weights, kinematics=kin, step_controller=step)
