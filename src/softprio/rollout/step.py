"""The rollout's control step at any instant, for a controller running online.

A rollout step k (see :mod:`softprio.rollout.reference`) takes the joint state q_k and the step's references,
feed-forward velocities and hierarchy weights, and returns the joint velocity applied over the next control period.
:func:`online_step` is that step at an arbitrary time t: the step's arithmetic as compiled helpers
(:func:`~softprio.rollout.kernel._task_kinematics`, :func:`~softprio.rollout.kernel._task_velocities`,
:func:`~softprio.rollout.kernel._limited_velocity`; the rollout loop has the same lines written out, which keeps it
about 30% faster; a test holds the two equal step by step), after evaluating at the motion time τ = speed · t:

- references x_d(τ): linear interpolation between the grid samples x_d,k and x_d,k+1 (k = ⌊τ/dt⌋); feed-forward
  ẋ_d(τ) = speed · (x_d,k+1 − x_d,k)/dt, the slope of that interpolation in t (the rollout's forward difference at
  speed 1); after the horizon T = N dt the final references hold and the last feed-forward decays,
  ẋ_d(τ) = speed · ẋ_d,N−1 · exp(−(τ − T)/:data:`END_RAMP`), so the commanded velocity has no jump at T (the
  rollout, and an execution, end at T: over [0, T] the three agree);
- priorities α(τ) from the RBF-sigmoid profile at τ (τ clamped to [0, T]); for a strict hierarchy, the weights row
  of step k (the stack active then; the last step's after the horizon);
- the joint limits with the control period dt as look-ahead: the returned q̇ keeps q + dt q̇ inside the limits; and
  the joint speed bound, also when measured joints are already past a limit (the way back is at most the bound).

At the grid instants t_k = k dt with speed 1 these are exactly the rollout's inputs, so fed the rollout's own joint
states, the step returns the rollout's joint velocities (to rounding).

The compiled function takes four flat buffers (:class:`PackedStep`: constants as float64 and int64 arrays, a float64
work area and a boolean one) instead of the thirty-odd arrays of the rollout kernel: the fixed cost of a call into
compiled code grows with its number of arguments (about 65 ns each here), which would triple the cost of a step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from softprio.errors import InputError
from softprio.rollout.kernel import _FASTMATH, _limited_velocity, _task_kinematics, _task_velocities

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: After the horizon T the last feed-forward velocity decays as exp(−(τ − T)/END_RAMP) [s] while the final references
#: hold: the commanded velocity carries on from the last step's instead of dropping to the feedback alone.
END_RAMP = 0.1

# Positions in the int64 buffer's header (online_step reads the whole header by position).
_I_N, _I_TASKS = 0, 1


@dataclass(frozen=True)
class PackedStep:
    """A :class:`~softprio.rollout.plan.RolloutPlan` and its priorities, flattened for :func:`online_step`.

    Attributes:
        floats: constants: dt [s], λ², the speed bound, T [s], sigmoid scale and shift, RBF width [s], speed; then
            joint limits, speed scales, chain transforms and offsets, references (n_tasks, N+1, 3) [m],
            feed-forward velocities (n_tasks, N, 3) [m/s], gains, tolerances, targets, priority parameters, RBF
            centres and the strict hierarchy's weights table (N, n_h).
        ints: sizes (n, n_tasks, chains, frames per chain, n_h, n_rbf, N, limit passes, exact form, strict) and
            the integer arrays: DH-form flags, prismatic flags, joint indices, chain lengths, last-joint flags,
            task chains, prefix sources, hierarchy orders and depths.
        work: scratch space of every intermediate quantity; after a step it holds the task points and α (see
            :func:`points_of` and :func:`alpha_of`).
        locked: scratch flags of the joints locked at their limits.
    """

    floats: Array
    ints: IntArray
    work: Array
    locked: NDArray[np.bool_]

    @property
    def n_joints(self) -> int:
        return int(self.ints[_I_N])

    @property
    def n_tasks(self) -> int:
        return int(self.ints[_I_TASKS])


def _work_size(n: int, nt: int, kf: int, n_h: int, n_rbf: int) -> int:
    # q_cos, q_sin, jacs, jacs_work, xs, vels, acts, tmp, zs, os_, h, dlt, qdot, qnext, null, jp, jpinv, pinvs,
    # tpinvs, basis, ref_now, vel_now, wrow, alpha
    return (2 * n + 2 * nt * 3 * n + 2 * nt * 3 + nt + 12 + 2 * nt * kf * 3 + 4 * n + n * n + 6 * n
            + 2 * nt * n * 3 + n_rbf + 2 * nt * 3 + n_h + nt)


def pack_plan(plan: object, params: Array | None, speed: float = 1.0) -> PackedStep:
    """Flatten ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan`) with priority ``params`` (None for a
    strict hierarchy) and a playback ``speed`` (> 0; 0.5 plays the motion at half speed) for :func:`online_step`."""
    from softprio.rollout.plan import RolloutPlan

    if not isinstance(plan, RolloutPlan):
        raise InputError(f"plan must be a RolloutPlan, got {plan!r}")
    speed = float(speed)
    if not (np.isfinite(speed) and speed > 0):
        raise InputError(f"speed must be a finite number > 0 (1 plays the motion as learned), got {speed}")
    n, nt, n_steps = plan.robot.n_joints, len(plan.tasks), plan.n_steps
    nc, kf = plan._ch_fixed.shape[0], plan._ch_fixed.shape[1]
    orders, depths = plan.structure.orders, plan.structure.depths
    n_h = int(depths.shape[0])
    profile = plan.profile
    strict = not plan.controller.uses_priorities
    if strict:
        if params is not None:
            raise InputError("a strict hierarchy has fixed priorities: give params=None")
        table, _ = plan.weights()
        p = np.zeros(profile.n_params)
    else:
        if params is None:
            raise InputError(f"{type(plan.controller).__name__} needs its learned priority parameters")
        p = profile.check_params(params)
        table = np.zeros((n_steps, n_h))
    horizon = plan.horizon
    width = profile.width if profile.width is not None else (
        horizon / (2 * (profile.n_rbf - 1)) if profile.n_rbf > 1 else horizon)
    centers = np.linspace(0.0, horizon, profile.n_rbf)
    head = [plan.dt, plan.damping**2, plan._speed_ref, horizon, profile.scale, profile.shift, width, speed]
    floats = np.concatenate([np.asarray(a, dtype=float).ravel() for a in (
        head, plan._lower, plan._upper, plan._speed_scale, plan._ch_fixed, plan._ch_mult, plan._ch_off,
        plan._ch_off_cos, plan._ch_off_sin, plan.references, plan.feedforward, plan.gains, plan.tolerances,
        plan.targets, p, centers, table)])
    ihead = [n, nt, nc, kf, n_h, profile.n_rbf, n_steps, plan.max_passes, int(plan.form == "exact"), int(strict)]
    ints = np.concatenate([np.asarray(a).astype(np.int64).ravel() for a in (
        ihead, plan._ch_dh, plan._ch_prism, plan._ch_jidx, plan._ch_len, plan._ch_last_moves, plan._task_chain,
        plan._task_prefix, orders, depths)])
    work = np.zeros(_work_size(n, nt, kf, n_h, profile.n_rbf))
    packed = PackedStep(floats, ints, work, np.zeros(n, dtype=np.bool_))
    for a in (packed.floats, packed.ints):
        a.setflags(write=False)
    return packed


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def online_step(fb: Array, ib: IntArray, wk: Array, locked: NDArray[np.bool_], q: Array, t: float,
                out: Array) -> int:
    """Joint velocity q̇ (n,) into ``out`` for the measured joints q (n,) at time t [s] (see the module docstring).

    Returns the index k of the control step containing the motion time τ (N after the horizon); -1 if q, -2 if t
    is not finite (then ``out`` is left as it was).
    """
    n = ib[0]
    nt = ib[1]
    nc = ib[2]
    kf = ib[3]
    n_h = ib[4]
    n_rbf = ib[5]
    n_steps = ib[6]
    max_passes = ib[7]
    exact = ib[8] != 0
    strict = ib[9] != 0
    dt = fb[0]
    lam2 = fb[1]
    vmax = fb[2]
    horizon = fb[3]
    scale = fb[4]
    shift = fb[5]
    width = fb[6]
    speed = fb[7]
    # -- constants, in pack_plan's order
    o = 8
    lower = fb[o : o + n]
    o += n
    upper = fb[o : o + n]
    o += n
    vscale = fb[o : o + n]
    o += n
    ch_fixed = fb[o : o + nc * kf * 16].reshape((nc, kf, 4, 4))
    o += nc * kf * 16
    nk = nc * (kf - 1)
    ch_mult = fb[o : o + nk].reshape((nc, kf - 1))
    o += nk
    ch_off = fb[o : o + nk].reshape((nc, kf - 1))
    o += nk
    ch_off_cos = fb[o : o + nk].reshape((nc, kf - 1))
    o += nk
    ch_off_sin = fb[o : o + nk].reshape((nc, kf - 1))
    o += nk
    refs = fb[o : o + nt * (n_steps + 1) * 3].reshape((nt, n_steps + 1, 3))
    o += nt * (n_steps + 1) * 3
    ffs = fb[o : o + nt * n_steps * 3].reshape((nt, n_steps, 3))
    o += nt * n_steps * 3
    gains = fb[o : o + nt]
    o += nt
    tols = fb[o : o + nt]
    o += nt
    targets = fb[o : o + nt * 3].reshape((nt, 3))
    o += nt * 3
    params = fb[o : o + nt * n_rbf]
    o += nt * n_rbf
    centers = fb[o : o + n_rbf]
    o += n_rbf
    table = fb[o : o + n_steps * n_h].reshape((n_steps, n_h))
    o = 10
    ch_dh = ib[o : o + nc * kf].reshape((nc, kf))
    o += nc * kf
    ch_prism = ib[o : o + nk].reshape((nc, kf - 1))
    o += nk
    ch_jidx = ib[o : o + nk].reshape((nc, kf - 1))
    o += nk
    ch_len = ib[o : o + nc]
    o += nc
    ch_last = ib[o : o + nc]
    o += nc
    task_chain = ib[o : o + nt]
    o += nt
    task_prefix = ib[o : o + nt]
    o += nt
    orders = ib[o : o + n_h * nt].reshape((n_h, nt))
    o += n_h * nt
    depths = ib[o : o + n_h]
    # -- work areas
    o = 0
    q_cos = wk[o : o + n]
    o += n
    q_sin = wk[o : o + n]
    o += n
    jacs = wk[o : o + nt * 3 * n].reshape((nt, 3, n))
    o += nt * 3 * n
    jacs_work = wk[o : o + nt * 3 * n].reshape((nt, 3, n))
    o += nt * 3 * n
    xs = wk[o : o + nt * 3].reshape((nt, 3))
    o += nt * 3
    vels = wk[o : o + nt * 3].reshape((nt, 3))
    o += nt * 3
    acts = wk[o : o + nt]
    o += nt
    tmp = wk[o : o + 12].reshape((3, 4))
    o += 12
    zs = wk[o : o + nt * kf * 3].reshape((nt, kf, 3))
    o += nt * kf * 3
    os_ = wk[o : o + nt * kf * 3].reshape((nt, kf, 3))
    o += nt * kf * 3
    h = wk[o : o + n]
    o += n
    dlt = wk[o : o + n]
    o += n
    qdot = wk[o : o + n]
    o += n
    qnext = wk[o : o + n]
    o += n
    null = wk[o : o + n * n].reshape((n, n))
    o += n * n
    jp = wk[o : o + 3 * n].reshape((1, 3, n))
    o += 3 * n
    jpinv = wk[o : o + 3 * n].reshape((1, n, 3))
    o += 3 * n
    pinvs = wk[o : o + nt * n * 3].reshape((nt, n, 3))
    o += nt * n * 3
    tpinvs = wk[o : o + nt * n * 3].reshape((nt, n, 3))
    o += nt * n * 3
    basis = wk[o : o + n_rbf]
    o += n_rbf
    ref_now = wk[o : o + nt * 3].reshape((nt, 1, 3))
    o += nt * 3
    vel_now = wk[o : o + nt * 3].reshape((nt, 1, 3))
    o += nt * 3
    wrow = wk[o : o + n_h].reshape((1, n_h))
    o += n_h
    alpha = wk[o : o + nt]
    for c in range(n):
        if not np.isfinite(q[c]):
            return -1
    if not np.isfinite(t):
        return -2
    # -- the instant: step k and the fraction of it, on the motion time tau
    tau = speed * t
    if tau < 0.0:
        tau = 0.0
    k = n_steps
    frac = 0.0
    if tau < horizon:
        kr = tau / dt
        k = int(np.floor(kr + 1e-9))
        if k >= n_steps:
            k = n_steps
        else:
            frac = max(kr - k, 0.0)
    for i in range(nt):
        for c in range(3):
            if k < n_steps:
                r0 = refs[i, k, c]
                ref_now[i, 0, c] = r0 + frac * (refs[i, k + 1, c] - r0)
                vel_now[i, 0, c] = speed * ffs[i, k, c] if speed != 1.0 else ffs[i, k, c]
            else:  # after the horizon: the final reference holds, the last feed-forward dies away smoothly
                ref_now[i, 0, c] = refs[i, n_steps, c]
                vel_now[i, 0, c] = speed * ffs[i, n_steps - 1, c] * np.exp(-(tau - horizon) / END_RAMP)
    # -- the hierarchy weights at tau
    if strict:
        kw = k if k < n_steps else n_steps - 1
        for hh in range(n_h):
            wrow[0, hh] = table[kw, hh]
        for i in range(nt):
            alpha[i] = 0.0
        for hh in range(n_h):
            if wrow[0, hh] > 0.0:
                alpha[orders[hh, 0]] = 1.0
    else:
        tc = tau if tau < horizon else horizon
        # the normalised basis psi_j / sum psi, as PriorityProfile.basis
        if n_rbf > 1:
            top = -np.inf
            for j in range(n_rbf):
                z = (tc - centers[j]) / width
                top = max(top, -0.5 * (z * z))
            norm = 0.0
            for j in range(n_rbf):
                z = (tc - centers[j]) / width
                psi = np.exp(-0.5 * (z * z) - top)
                basis[j] = psi
                norm += psi
            for j in range(n_rbf):
                basis[j] /= norm
        total = 0.0
        for i in range(nt):
            u = 0.0
            if n_rbf == 1:
                u = params[i]
            else:
                for j in range(n_rbf):
                    u += basis[j] * params[i * n_rbf + j]
            a = 1.0 / (1.0 + np.exp(-scale * (u - shift)))
            alpha[i] = a
            total += a
        for i in range(nt):
            alpha[i] /= total
        for hh in range(n_h):
            wrow[0, hh] = alpha[hh]
    # -- the rollout's step
    for c in range(n):
        q_cos[c] = np.cos(q[c])
        q_sin[c] = np.sin(q[c])
    _task_kinematics(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                     ch_len, ch_last, task_chain, task_prefix, n, xs, jacs, tmp, zs, os_)
    _task_velocities(xs, ref_now, vel_now, 0, gains, tols, targets, acts, vels)
    _limited_velocity(q, dt, lower, upper, jacs, jacs_work, vels, acts, pinvs, tpinvs, orders, depths, wrow, 0,
                      exact, lam2, vmax, vscale, max_passes, n, nt, n_h, h, dlt, null, jp, jpinv, locked, qdot, qnext)
    # measured joints can be past a limit (a real robot, a push): the way back inside keeps the speed bound too
    for c in range(n):
        v = qdot[c]
        if vscale[c] > 0.0 and vmax < np.inf:
            b = vmax / vscale[c]
            v = min(max(v, -b), b)
        out[c] = v
    return k


def _work_views(packed: PackedStep) -> tuple[int, int]:
    """Offsets of the task points and of α in the work area."""
    n, nt = packed.n_joints, packed.n_tasks
    xs = 2 * n + 2 * nt * 3 * n
    return xs, packed.work.shape[0] - nt


def points_of(packed: PackedStep) -> Array:
    """The task point positions (n_tasks, 3) [m] at the last :func:`online_step` (a copy)."""
    xs, _ = _work_views(packed)
    return packed.work[xs : xs + 3 * packed.n_tasks].reshape(packed.n_tasks, 3).copy()


def alpha_of(packed: PackedStep) -> Array:
    """The task priorities (n_tasks,) used at the last :func:`online_step` (a copy)."""
    _, a = _work_views(packed)
    return packed.work[a:].copy()
