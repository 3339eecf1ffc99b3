"""The general kernel's control step at any instant: orientation, pose and posture tasks online.

:func:`softprio.rollout.step.online_step` is the one-instant step of position tasks; :func:`general_online_step` is
the same for plans with orientation, pose or posture tasks. It evaluates every task at the measured joints and
solves one step of the general rollout kernel (:func:`softprio.rollout.general._gtasks` and
:func:`~softprio.rollout.general._glimited`, the kernel's own helpers), on the instant's inputs at the motion time
τ = speed · t (k = ⌊τ/dt⌋, s = τ/dt − k ∈ [0, 1)):

- positions x_d(τ) = x_d,k + s (x_d,k+1 − x_d,k), feed-forward speed · (x_d,k+1 − x_d,k)/dt;
- orientations R_d(τ) = exp(s dt ω_k) R_d,k with ω_k = log(R_d,k+1 R_d,kᵀ)/dt (the rollout's angular feed-forward,
  so R_d(τ) reaches R_d,k+1 at s = 1), angular feed-forward speed · ω_k;
- postures q_d(τ) = q_d,k + s (q_d,k+1 − q_d,k), feed-forward speed · (q_d,k+1 − q_d,k)/dt;
- after the horizon T = N dt the final references hold and every feed-forward decays from its last value as
  exp(−(τ − T)/END_RAMP) (:data:`softprio.rollout.step.END_RAMP`): no jump in the commanded velocity at T;
- priorities and strict-hierarchy weights as :func:`~softprio.rollout.step.online_step` takes them.

At the grid instants t_k = k dt with speed 1 these are the rollout's own inputs, so fed the rollout's joint states
the step returns the rollout's joint velocities (a test holds them equal to 1e-9). The joint limits use dt as
look-ahead (q + dt q̇ stays inside them), and q̇ keeps the speed bound also when the measured joints are already past
a limit. The plan travels as flat buffers (:class:`~softprio.rollout.step.PackedStep`), cut into arrays by
:func:`~softprio.rollout.buffers.view`, for the reason given in :mod:`softprio.rollout.step`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from softprio.errors import InputError
from softprio.rollout.buffers import view
from softprio.rollout.general import _glimited, _gtasks
from softprio.rollout.kernel import _FASTMATH, jit
from softprio.rollout.step import (
    _FLOAT_HEAD,
    END_RAMP,
    PackedStep,
    _chain_floats,
    _chain_ints,
    _float_head,
    _instant,
    _int_head,
    _priorities,
    _priority_floats,
    priority_constants,
)

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

_INT_HEAD = 12  # online_step's ten sizes, then the stacked rows and the widest task's rows


def _work_layout(n: int, nt: int, kf: int, n_h: int, n_rbf: int, r_tot: int, r_max: int) -> list[int]:
    """Sizes of the work area's parts, in general_online_step's order (α and the task outputs first)."""
    m = max(r_max, n)
    return [nt, nt * 14, n_rbf, n_h, nt * 12, nt * 6, nt * n, nt * n, n, n, nt * 3 * n, 12, nt * kf * 3,
            nt * kf * 3, r_tot * n, r_tot * n, r_tot, nt, n, n, n, n, n * n, r_max * n, 6 * m * m, r_max * m,
            3 * r_max]


def pack_general_plan(plan: object, params: Array | None, speed: float = 1.0) -> PackedStep:
    """Flatten ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan` with tasks of any kind) with priority
    ``params`` (None for a strict hierarchy) and a playback ``speed`` (> 0) for :func:`general_online_step`.

    The float buffer holds the header, joint limits, speed scales, the chains, the speed bounds, the general kernel's
    task arrays (:meth:`~softprio.rollout.plan.RolloutPlan._general_arrays`), the angular feed-forward (T, N, 3), the
    priority parameters, RBF centres and the strict weights table; the int buffer the sizes and the integer arrays.
    """
    from softprio.rollout.plan import RolloutPlan

    if not isinstance(plan, RolloutPlan):
        raise InputError(f"plan must be a RolloutPlan, got {plan!r}")
    head, p, centers, table, strict = priority_constants(plan, params, speed)
    n, nt, n_steps = plan.robot.n_joints, len(plan.tasks), plan.n_steps
    nc, kf = plan._ch_fixed.shape[0], plan._ch_fixed.shape[1]
    orders, depths = plan.structure.orders, plan.structure.depths
    n_h = int(depths.shape[0])
    r_tot, r_max = int(plan.rows.sum()), max(int(plan.rows.max()), 1)
    tref, tff, tconst, q_ref, q_ff = plan._general_arrays()
    floats = np.concatenate([np.asarray(a, dtype=float).ravel() for a in (
        head, plan._lower, plan._upper, plan._speed_scale, plan._ch_fixed, plan._ch_mult, plan._ch_off,
        plan._ch_off_cos, plan._ch_off_sin, plan.joint_speed_bounds, tref, tff, tconst, q_ref, q_ff,
        plan.angular_feedforward, p, centers, table)])
    ihead = [n, nt, nc, kf, n_h, plan.profile.n_rbf, n_steps, plan.max_passes, int(plan.form == "exact"),
             int(strict), r_tot, r_max]
    ints = np.concatenate([np.asarray(a).astype(np.int64).ravel() for a in (
        ihead, plan._ch_dh, plan._ch_prism, plan._ch_jidx, plan._ch_len, plan._ch_last_moves, plan._task_chain,
        plan.kinds, plan.row_offsets, plan.rows, plan.joint_selection, orders, depths)])
    work = np.zeros(sum(_work_layout(n, nt, kf, n_h, plan.profile.n_rbf, r_tot, r_max)))
    packed = PackedStep(floats, ints, work, np.zeros(n, dtype=np.bool_), general=True)
    for a in (packed.floats, packed.ints):
        a.setflags(write=False)
    return packed


@jit
def _rotate(w0: float, w1: float, w2: float, r: Array, out: Array) -> None:
    """out (9,) = exp([w]×) R, row-major, for a rotation vector w [rad] and R (9,) row-major: Rodrigues' formula
    E = I + a [w]× + b [w]×², [w]×² = w wᵀ − θ² I, a = sin θ/θ, b = (1 − cos θ)/θ² (1 and 1/2 below θ = 1e-8,
    as :func:`softprio.rotations.exp_map`)."""
    t2 = w0 * w0 + w1 * w1 + w2 * w2
    theta = np.sqrt(t2)
    a = 1.0
    b = 0.5
    if theta >= 1e-8:
        a = np.sin(theta) / theta
        b = (1.0 - np.cos(theta)) / t2
    e00 = 1.0 + b * (w0 * w0 - t2)
    e01 = -a * w2 + b * w0 * w1
    e02 = a * w1 + b * w0 * w2
    e10 = a * w2 + b * w0 * w1
    e11 = 1.0 + b * (w1 * w1 - t2)
    e12 = -a * w0 + b * w1 * w2
    e20 = -a * w1 + b * w0 * w2
    e21 = a * w0 + b * w1 * w2
    e22 = 1.0 + b * (w2 * w2 - t2)
    for c in range(3):
        r0 = r[c]
        r1 = r[3 + c]
        r2 = r[6 + c]
        out[c] = e00 * r0 + e01 * r1 + e02 * r2
        out[3 + c] = e10 * r0 + e11 * r1 + e12 * r2
        out[6 + c] = e20 * r0 + e21 * r1 + e22 * r2


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def general_online_step(fb: Array, ib: IntArray, wk: Array, locked: NDArray[np.bool_], q: Array, t: float,
                        out: Array) -> int:
    """Joint velocity q̇ (n,) into ``out`` for the measured joints q (n,) at time t [s] (see the module docstring).

    Returns the step k containing the motion time τ (N after the horizon); -1 if q, -2 if t is not finite, -3 if
    the buffers, q or out do not have the sizes :func:`pack_general_plan` gives them (``out`` is then left as it was).
    """
    if ib.shape[0] < _INT_HEAD or fb.shape[0] < _FLOAT_HEAD:
        return -3
    n, nt, nc, kf, n_h, n_rbf, n_steps, max_passes, exact, strict = _int_head(ib)
    r_tot = ib[10]
    r_max = ib[11]
    dt, lam2, vmax, horizon, scale, shift, width, speed, lam2p = _float_head(fb)
    n1 = n_steps + 1
    # -- constants, in pack_general_plan's order
    lower, upper, vscale, ch_fixed, ch_mult, ch_off, ch_off_cos, ch_off_sin, o = _chain_floats(fb, n, nc, kf)
    bounds = view(fb, o, n)
    o += n
    tref = view(fb, o, (nt, n1, 12))
    o += nt * n1 * 12
    tff = view(fb, o, (nt, n1, 6))
    o += nt * n1 * 6
    tconst = view(fb, o, (nt, 15))
    o += nt * 15
    q_ref = view(fb, o, (nt, n1, n))
    o += nt * n1 * n
    q_ff = view(fb, o, (nt, n1, n))
    o += nt * n1 * n
    omega = view(fb, o, (nt, n_steps, 3))
    o += nt * n_steps * 3
    params, centers, table, o = _priority_floats(fb, o, nt, n_rbf, n_steps, n_h)
    if o != fb.shape[0]:
        return -3
    ch_dh, ch_prism, ch_jidx, ch_len, ch_last, o = _chain_ints(ib, _INT_HEAD, nc, kf)
    task_chain = view(ib, o, nt)
    o += nt
    kinds = view(ib, o, nt)
    o += nt
    row0 = view(ib, o, nt)
    o += nt
    rows = view(ib, o, nt)
    o += nt
    sel = view(ib, o, (nt, n))
    o += nt * n
    orders = view(ib, o, (n_h, nt))
    o += n_h * nt
    depths = view(ib, o, n_h)
    if o + n_h != ib.shape[0]:
        return -3
    # -- work areas, in _work_layout's order
    m = max(r_max, n)
    o = 0
    alpha = view(wk, o, nt)
    o += nt
    tout = view(wk, o, (nt, 14))
    o += nt * 14
    basis = view(wk, o, n_rbf)
    o += n_rbf
    wrow = view(wk, o, (1, n_h))
    o += n_h
    tref_now = view(wk, o, (nt, 1, 12))
    o += nt * 12
    tff_now = view(wk, o, (nt, 1, 6))
    o += nt * 6
    qref_now = view(wk, o, (nt, 1, n))
    o += nt * n
    qff_now = view(wk, o, (nt, 1, n))
    o += nt * n
    q_cos = view(wk, o, n)
    o += n
    q_sin = view(wk, o, n)
    o += n
    jpos = view(wk, o, (nt, 3, n))
    o += nt * 3 * n
    tmp = view(wk, o, (3, 4))
    o += 12
    zs = view(wk, o, (nt, kf, 3))
    o += nt * kf * 3
    os_ = view(wk, o, (nt, kf, 3))
    o += nt * kf * 3
    big_j = view(wk, o, (r_tot, n))
    o += r_tot * n
    work_j = view(wk, o, (r_tot, n))
    o += r_tot * n
    vel = view(wk, o, r_tot)
    o += r_tot
    acts = view(wk, o, nt)
    o += nt
    h = view(wk, o, n)
    o += n
    dlt = view(wk, o, n)
    o += n
    qdot = view(wk, o, n)
    o += n
    u = view(wk, o, n)
    o += n
    null = view(wk, o, (n, n))
    o += n * n
    jp = view(wk, o, (r_max, n))
    o += r_max * n
    mats = view(wk, o, (6, m, m))
    o += 6 * m * m
    amat = view(wk, o, (r_max, m))
    o += r_max * m
    vecs = view(wk, o, (3, r_max))
    if o + 3 * r_max != wk.shape[0] or q.shape[0] != n or out.shape[0] != n or locked.shape[0] != n:
        return -3
    for c in range(n):
        if not np.isfinite(q[c]):
            return -1
    if not np.isfinite(t):
        return -2
    # -- the instant's references and feed-forward
    tau, k, s = _instant(t, speed, dt, horizon, n_steps)
    moving = k < n_steps
    ramp = speed if moving else speed * np.exp(-(tau - horizon) / END_RAMP)
    kff = k if moving else n_steps - 1
    for i in range(nt):
        for c in range(12):
            tref_now[i, 0, c] = tref[i, k, c]
        for c in range(6):
            tff_now[i, 0, c] = ramp * tff[i, kff, c]
        for c in range(n):
            qref_now[i, 0, c] = q_ref[i, k, c]
            qff_now[i, 0, c] = ramp * q_ff[i, kff, c]
        if moving and s > 0.0:
            for c in range(3):
                tref_now[i, 0, c] += s * (tref[i, k + 1, c] - tref[i, k, c])
            for c in range(n):
                qref_now[i, 0, c] += s * (q_ref[i, k + 1, c] - q_ref[i, k, c])
            w0 = omega[i, k, 0]
            w1 = omega[i, k, 1]
            w2 = omega[i, k, 2]
            if w0 != 0.0 or w1 != 0.0 or w2 != 0.0:
                f = s * dt
                _rotate(f * w0, f * w1, f * w2, tref[i, k, 3:], tref_now[i, 0, 3:])
    _priorities(tau, k, strict, table, orders, horizon, centers, width, scale, shift, params, basis, alpha, wrow)
    # -- the general kernel's step
    for c in range(n):
        q_cos[c] = np.cos(q[c])
        q_sin[c] = np.sin(q[c])
    _gtasks(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx, ch_len,
            ch_last, task_chain, kinds, row0, rows, sel, tref_now, tff_now, qref_now, qff_now, tconst, 0, n, jpos, tmp,
            zs, os_, big_j, vel, acts, tout)
    _glimited(q, dt, lower, upper, big_j, work_j, vel, row0, rows, kinds, sel, acts, orders, depths, wrow, 0, exact,
              lam2, lam2p, vmax, vscale, max_passes, n, n_h, h, dlt, null, jp, mats, amat, vecs, u, locked, qdot)
    for c in range(n):
        qn = q[c] + dt * qdot[c]
        if qn > upper[c]:
            qn = upper[c]
        elif qn < lower[c]:
            qn = lower[c]
        # measured joints can be past a limit (a real robot, a push): the way back keeps the speed bound too
        out[c] = min(max((qn - q[c]) / dt, -bounds[c]), bounds[c])
    return k


def task_outputs(packed: PackedStep) -> Array:
    """Each task's (point (3), frame (9, row-major), error, angle error) at the last step's q, (n_tasks, 14)."""
    nt = packed.n_tasks
    return packed.work[nt : nt + 14 * nt].reshape(nt, 14).copy()


def last_references(packed: PackedStep) -> Array:
    """Each task's reference (x_d (3), R_d (9, row-major)) at the last step's instant, (n_tasks, 12)."""
    nt, n_rbf, n_h = packed.n_tasks, int(packed.ints[5]), int(packed.ints[4])
    o = nt + 14 * nt + n_rbf + n_h
    return packed.work[o : o + 12 * nt].reshape(nt, 12).copy()
