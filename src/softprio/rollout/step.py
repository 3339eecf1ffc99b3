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
work area and a boolean one) instead of the thirty-odd arrays of the rollout kernel, and cuts them into arrays with
:func:`softprio.rollout.buffers.view`: the fixed cost of a call into compiled code grows with its number of arguments
(about 65 ns each here), and numba's own slicing and reshaping of a buffer costs about 70 ns a view; views built from
the buffer's pointer cost next to nothing. :class:`~softprio.deploy.LearnedController` calls it through
:func:`softprio.rollout.online.typed_step`, compiled for exactly the argument types it passes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from softprio.errors import InputError
from softprio.rollout.buffers import view
from softprio.rollout.kernel import _FASTMATH, _limited_velocity, _task_kinematics, _task_velocities, jit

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
            :func:`~softprio.rollout.online.points_of` and :func:`~softprio.rollout.online.alpha_of`).
        locked: scratch flags of the joints locked at their limits.
        general: packed by :func:`softprio.rollout.general_step.pack_general_plan` (orientation, pose or posture
            tasks: stepped by :func:`~softprio.rollout.general_step.general_online_step`), not by :func:`pack_plan`.
    """

    floats: Array
    ints: IntArray
    work: Array
    locked: NDArray[np.bool_]
    general: bool = False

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


def priority_constants(plan: Any, params: Array | None, speed: float) -> tuple[Array, Array, Array, Array, bool]:
    """What both online steps take of a plan's timing and priorities: the float header (dt [s], λ², the speed
    bound, T [s], sigmoid scale and shift, RBF width [s], speed, λ_p²), the priority parameters (zeros for a strict
    hierarchy), the RBF centres [s], the strict weights table (N, n_h) (zeros with priorities) and whether the
    hierarchy is strict; ``params`` and ``speed`` checked."""
    speed = float(speed)
    if not (np.isfinite(speed) and speed > 0):
        raise InputError(f"speed must be a finite number > 0 (1 plays the motion as learned), got {speed}")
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
        table = np.zeros((plan.n_steps, int(plan.structure.depths.shape[0])))
    horizon = plan.horizon
    width = profile.width if profile.width is not None else (
        horizon / (2 * (profile.n_rbf - 1)) if profile.n_rbf > 1 else horizon)
    centers = np.linspace(0.0, horizon, profile.n_rbf)
    head = np.array([plan.dt, plan.damping**2, plan._speed_ref, horizon, profile.scale, profile.shift, width, speed,
                     plan.projected_damping**2])
    return head, p, centers, np.asarray(table, dtype=float), strict


def pack_plan(plan: object, params: Array | None, speed: float = 1.0) -> PackedStep:
    """Flatten ``plan`` (a :class:`~softprio.rollout.plan.RolloutPlan`) with priority ``params`` (None for a
    strict hierarchy) and a playback ``speed`` (> 0; 0.5 plays the motion at half speed) for :func:`online_step`."""
    from softprio.rollout.plan import RolloutPlan

    if not isinstance(plan, RolloutPlan):
        raise InputError(f"plan must be a RolloutPlan, got {plan!r}")
    head, p, centers, table, strict = priority_constants(plan, params, speed)
    n, nt, n_steps = plan.robot.n_joints, len(plan.tasks), plan.n_steps
    nc, kf = plan._ch_fixed.shape[0], plan._ch_fixed.shape[1]
    orders, depths = plan.structure.orders, plan.structure.depths
    n_h = int(depths.shape[0])
    profile = plan.profile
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


# Sizes of the buffers' headers; the int header's first ten entries and the float header are the same in both online
# steps (softprio.rollout.general_step appends two sizes to the int header).
_INT_HEAD, _FLOAT_HEAD = 10, 9


@jit
def _int_head(ib: IntArray) -> tuple[int, int, int, int, int, int, int, int, bool, bool]:
    """n, tasks, chains, frames per chain, n_h, n_rbf, N, limit passes, exact form, strict."""
    return ib[0], ib[1], ib[2], ib[3], ib[4], ib[5], ib[6], ib[7], ib[8] != 0, ib[9] != 0


@jit
def _float_head(fb: Array) -> tuple[float, float, float, float, float, float, float, float, float]:
    """dt [s], λ², the speed bound, T [s], sigmoid scale and shift, RBF width [s], speed, λ_p² (the projected
    levels' damping, squared)."""
    return fb[0], fb[1], fb[2], fb[3], fb[4], fb[5], fb[6], fb[7], fb[8]


@jit
def _chain_floats(fb: Array, n: int, nc: int, kf: int) -> tuple[Array, Array, Array, Array, Array, Array, Array,
                                                                  Array, int]:
    """Joint limits, speed scales and the chains' transforms and offsets after the float header, and the offset
    after them."""
    nk = nc * (kf - 1)
    o = _FLOAT_HEAD
    lower = view(fb, o, n)
    upper = view(fb, o + n, n)
    vscale = view(fb, o + 2 * n, n)
    o += 3 * n
    ch_fixed = view(fb, o, (nc, kf, 4, 4))
    o += nc * kf * 16
    ch_mult = view(fb, o, (nc, kf - 1))
    ch_off = view(fb, o + nk, (nc, kf - 1))
    ch_off_cos = view(fb, o + 2 * nk, (nc, kf - 1))
    ch_off_sin = view(fb, o + 3 * nk, (nc, kf - 1))
    return lower, upper, vscale, ch_fixed, ch_mult, ch_off, ch_off_cos, ch_off_sin, o + 4 * nk


@jit
def _chain_ints(ib: IntArray, o: int, nc: int, kf: int) -> tuple[IntArray, IntArray, IntArray, IntArray, IntArray,
                                                                 int]:
    """The chains' DH-form flags, prismatic flags, joint indices, lengths and last-joint flags from offset o, and
    the offset after them."""
    nk = nc * (kf - 1)
    ch_dh = view(ib, o, (nc, kf))
    o += nc * kf
    ch_prism = view(ib, o, (nc, kf - 1))
    ch_jidx = view(ib, o + nk, (nc, kf - 1))
    o += 2 * nk
    ch_len = view(ib, o, nc)
    ch_last = view(ib, o + nc, nc)
    return ch_dh, ch_prism, ch_jidx, ch_len, ch_last, o + 2 * nc


@jit
def _priority_floats(fb: Array, o: int, nt: int, n_rbf: int, n_steps: int, n_h: int) -> tuple[Array, Array, Array,
                                                                                               int]:
    """The priority parameters, RBF centres and strict weights table (N, n_h) from offset o, and the offset after."""
    params = view(fb, o, nt * n_rbf)
    o += nt * n_rbf
    centers = view(fb, o, n_rbf)
    o += n_rbf
    return params, centers, view(fb, o, (n_steps, n_h)), o + n_steps * n_h


@jit
def _instant(t: float, speed: float, dt: float, horizon: float, n_steps: int) -> tuple[float, int, float]:
    """The motion time τ = max(speed · t, 0) [s], the control step k = ⌊τ/dt⌋ containing it (N from the horizon on)
    and the fraction τ/dt − k ∈ [0, 1) of that step (0 from the horizon on)."""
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
    return tau, k, frac


@jit
def _priorities(tau: float, k: int, strict: bool, table: Array, orders: IntArray, horizon: float, centers: Array,
                width: float, scale: float, shift: float, params: Array, basis: Array, alpha: Array,
                wrow: Array) -> None:
    """The hierarchy weights wrow (1, n_h) and task priorities α (n_tasks,) at motion time τ in step k: a strict
    hierarchy's table row k (the last after the horizon; α one-hot on the active stack's top task), else the
    profile's α(τ) with τ clamped to [0, T] (as :meth:`~softprio.priorities.PriorityProfile.alpha_from_basis`)."""
    n_steps, n_h = table.shape
    nt = alpha.shape[0]
    n_rbf = centers.shape[0]
    if strict:
        kw = k if k < n_steps else n_steps - 1
        for hh in range(n_h):
            wrow[0, hh] = table[kw, hh]
        for i in range(nt):
            alpha[i] = 0.0
        for hh in range(n_h):
            if wrow[0, hh] > 0.0:
                alpha[orders[hh, 0]] = 1.0
        return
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


@njit(cache=True, nogil=True, fastmath=_FASTMATH, error_model="numpy")
def online_step(fb: Array, ib: IntArray, wk: Array, locked: NDArray[np.bool_], q: Array, t: float,
                out: Array) -> int:
    """Joint velocity q̇ (n,) into ``out`` for the measured joints q (n,) at time t [s] (see the module docstring).

    Returns the index k of the control step containing the motion time τ (N after the horizon); -1 if q, -2 if t
    is not finite, -3 if the buffers, q or out do not have the sizes :func:`pack_plan` gives them (then ``out`` is
    left as it was).
    """
    if ib.shape[0] < _INT_HEAD or fb.shape[0] < _FLOAT_HEAD:
        return -3
    n, nt, nc, kf, n_h, n_rbf, n_steps, max_passes, exact, strict = _int_head(ib)
    dt, lam2, vmax, horizon, scale, shift, width, speed, lam2p = _float_head(fb)
    # -- constants, in pack_plan's order
    lower, upper, vscale, ch_fixed, ch_mult, ch_off, ch_off_cos, ch_off_sin, o = _chain_floats(fb, n, nc, kf)
    refs = view(fb, o, (nt, n_steps + 1, 3))
    o += nt * (n_steps + 1) * 3
    ffs = view(fb, o, (nt, n_steps, 3))
    o += nt * n_steps * 3
    gains = view(fb, o, nt)
    o += nt
    tols = view(fb, o, nt)
    o += nt
    targets = view(fb, o, (nt, 3))
    o += nt * 3
    params, centers, table, o = _priority_floats(fb, o, nt, n_rbf, n_steps, n_h)
    if o != fb.shape[0]:
        return -3
    ch_dh, ch_prism, ch_jidx, ch_len, ch_last, o = _chain_ints(ib, _INT_HEAD, nc, kf)
    task_chain = view(ib, o, nt)
    o += nt
    task_prefix = view(ib, o, nt)
    o += nt
    orders = view(ib, o, (n_h, nt))
    o += n_h * nt
    depths = view(ib, o, n_h)
    if o + n_h != ib.shape[0]:
        return -3
    # -- work areas
    o = 0
    q_cos = view(wk, o, n)
    o += n
    q_sin = view(wk, o, n)
    o += n
    jacs = view(wk, o, (nt, 3, n))
    o += nt * 3 * n
    jacs_work = view(wk, o, (nt, 3, n))
    o += nt * 3 * n
    xs = view(wk, o, (nt, 3))
    o += nt * 3
    vels = view(wk, o, (nt, 3))
    o += nt * 3
    acts = view(wk, o, nt)
    o += nt
    tmp = view(wk, o, (3, 4))
    o += 12
    zs = view(wk, o, (nt, kf, 3))
    o += nt * kf * 3
    os_ = view(wk, o, (nt, kf, 3))
    o += nt * kf * 3
    h = view(wk, o, n)
    o += n
    dlt = view(wk, o, n)
    o += n
    qdot = view(wk, o, n)
    o += n
    qnext = view(wk, o, n)
    o += n
    null = view(wk, o, (n, n))
    o += n * n
    jp = view(wk, o, (1, 3, n))
    o += 3 * n
    jpinv = view(wk, o, (1, n, 3))
    o += 3 * n
    pinvs = view(wk, o, (nt, n, 3))
    o += nt * n * 3
    tpinvs = view(wk, o, (nt, n, 3))
    o += nt * n * 3
    basis = view(wk, o, n_rbf)
    o += n_rbf
    ref_now = view(wk, o, (nt, 1, 3))
    o += nt * 3
    vel_now = view(wk, o, (nt, 1, 3))
    o += nt * 3
    wrow = view(wk, o, (1, n_h))
    o += n_h
    alpha = view(wk, o, nt)
    if o + nt != wk.shape[0] or q.shape[0] != n or out.shape[0] != n or locked.shape[0] != n:
        return -3
    for c in range(n):
        if not np.isfinite(q[c]):
            return -1
    if not np.isfinite(t):
        return -2
    # -- the instant: step k and the fraction of it, on the motion time tau
    tau, k, frac = _instant(t, speed, dt, horizon, n_steps)
    for i in range(nt):
        for c in range(3):
            if k < n_steps:
                r0 = refs[i, k, c]
                ref_now[i, 0, c] = r0 + frac * (refs[i, k + 1, c] - r0)
                vel_now[i, 0, c] = speed * ffs[i, k, c] if speed != 1.0 else ffs[i, k, c]
            else:  # after the horizon: the final reference holds, the last feed-forward dies away smoothly
                ref_now[i, 0, c] = refs[i, n_steps, c]
                vel_now[i, 0, c] = speed * ffs[i, n_steps - 1, c] * np.exp(-(tau - horizon) / END_RAMP)
    _priorities(tau, k, strict, table, orders, horizon, centers, width, scale, shift, params, basis, alpha, wrow)
    # -- the rollout's step
    for c in range(n):
        q_cos[c] = np.cos(q[c])
        q_sin[c] = np.sin(q[c])
    _task_kinematics(q, q_cos, q_sin, ch_fixed, ch_dh, ch_prism, ch_mult, ch_off, ch_off_cos, ch_off_sin, ch_jidx,
                     ch_len, ch_last, task_chain, task_prefix, n, xs, jacs, tmp, zs, os_)
    _task_velocities(xs, ref_now, vel_now, 0, gains, tols, targets, acts, vels)
    _limited_velocity(q, dt, lower, upper, jacs, jacs_work, vels, acts, pinvs, tpinvs, orders, depths, wrow, 0,
                      exact, lam2, lam2p, vmax, vscale, max_passes, n, n_h, h, dlt, null, jp, jpinv, locked,
                      qdot, qnext)
    # measured joints can be past a limit (a real robot, a push): the way back inside keeps the speed bound too
    for c in range(n):
        v = qdot[c]
        if vscale[c] > 0.0 and vmax < np.inf:
            b = vmax / vscale[c]
            v = min(max(v, -b), b)
        out[c] = v
    return k


def work_offsets(packed: PackedStep) -> tuple[int, int]:
    """Offsets of the task points (3 n_tasks floats) and of α (the last n_tasks) in the work area of
    :func:`pack_plan`."""
    n, nt = packed.n_joints, packed.n_tasks
    xs = 2 * n + 2 * nt * 3 * n
    return xs, packed.work.shape[0] - nt
