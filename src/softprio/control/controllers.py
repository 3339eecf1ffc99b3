"""Controllers that combine several point tasks into one joint velocity.

Every controller here is a weighted sum of *hierarchies*. A hierarchy is an ordered stack of tasks
``(o_1, …, o_d)``; its joint velocity h is built level by level, each task acting in the null space of those above.
With J_k the task Jacobians (3×n), v_k their desired velocities (3,), X# the damped pseudo-inverse
Xᵀ(XXᵀ + λ²I)⁻¹, X⁺ the (rank-truncated, SVD) pseudo-inverse and N_0 = I:

- ``form="exact"`` (task-priority, Nakamura/Siciliano–Slotine):
  h ← h + (J_k N_{k−1})# (v_k − J_k h),   N_k = N_{k−1} − (J_k N_{k−1})⁺ (J_k N_{k−1})
- ``form="thesis"`` (plain projection, thesis eq. 2.11b): h ← h + N_{k−1} J_k# v_k, same N_k.
  For two tasks: h_1 = J_1# v_1 + (I − J_1⁺ J_1) J_2# v_2.

Damping keeps every velocity bounded near singularities; the projectors are built from the exact pseudo-inverse
so that they are true projectors at any rank (the KUKA elbow's Jacobian has rank 2), and a lower task never
disturbs a higher one (see :mod:`softprio.control.solve`).

The three controllers:

1. :class:`StrictHierarchy` — one stack (TTC, Saveriano et al. 2015), optionally switching to another order at
   given times (as TTC swaps when the interaction force crosses its threshold).
2. :class:`OTC` — thesis eq. 2.11 generalised to n tasks: q̇ = Σ_i α_i(t) h_i, where h_i is the hierarchy with task
   i on top and the other tasks below in their index order.
3. :class:`SoftWeighted` — q̇ = Σ_i α_i(t) J_i# v_i (Modugno et al. 2016; Dehio et al.), no projection.

The default form is ``"exact"``: the plain projection drops the lower task's compensation for the motion the upper
task already causes (the −J_k h term), so even a lower task that fits entirely in the upper task's null space is
not tracked; the exact form tracks it, and coincides with the plain one when the tasks are decoupled
(J_k J_1# = 0). Both forms keep the top task unaffected by the ones below.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from softprio.checks import as_float, as_int
from softprio.errors import InputError

Form = Literal["exact", "thesis"]
FORMS: tuple[str, ...] = ("exact", "thesis")

#: Default damping λ of the pseudo-inverses [m/rad]: small beside the KUKA's and NAO's singular values
#: (0.05–1 m/rad away from singularities), large enough to bound |J#| by 1/(2λ) = 50 rad/m at a singularity.
DEFAULT_DAMPING = 0.01

#: Default joint speed bound [rad/s], applied per hierarchy level (lower levels are slowed first). A modelling
#: choice of the order of the KUKA LWR IV+'s slowest axes (about 110°/s); without a bound, a lower task pushed
#: against an algorithmic singularity would ask for joint speeds of tens of rad/s through the damped inverse.
DEFAULT_MAX_JOINT_SPEED = 2.0


@dataclass(frozen=True)
class Structure:
    """The hierarchies of a controller as arrays for the rollout kernels.

    Attributes:
        orders: task indices of each hierarchy, top first, shape (n_h, n_tasks) (entries past ``depths`` unused).
        depths: number of levels of each hierarchy, shape (n_h,).
    """

    orders: NDArray[np.int64]
    depths: NDArray[np.int64]


def _check_form(form: str) -> None:
    if form not in FORMS:
        raise InputError(f"unknown controller form {form!r}; expected one of {list(FORMS)}")


#: A joint speed bound: one for every joint, or one per joint [rad/s, m/s for prismatic joints].
SpeedBound = float | tuple[float, ...]


def _check_damping(damping: float, max_joint_speed: SpeedBound) -> SpeedBound:
    """Check damping and the speed bound; returns the bound as a float or a tuple of floats."""
    damping = as_float(damping, "damping", finite=False)
    if not (np.isfinite(damping) and damping > 0):
        raise InputError(f"damping must be a finite number > 0 [m/rad], got {damping}")
    if isinstance(max_joint_speed, list | tuple | np.ndarray):
        values = tuple(as_float(v, f"max_joint_speed[{i}]", finite=False) for i, v in enumerate(max_joint_speed))
        if not values or not all(v > 0 for v in values):
            raise InputError(f"max_joint_speed must be > 0 for every joint [rad/s, m/s] (inf for none), got "
                             f"{list(values)}")
        return values
    bound = as_float(max_joint_speed, "max_joint_speed", finite=False)
    if not bound > 0:
        raise InputError(f"max_joint_speed must be > 0 [rad/s] (inf for none), got {bound}")
    return bound


def _check_projected_damping(value: float | None) -> float | None:
    """Check ``projected_damping``: None, or a finite number > 0 [m/rad]."""
    if value is None:
        return None
    lam = as_float(value, "projected_damping", finite=False)
    if not (np.isfinite(lam) and lam > 0):
        raise InputError(f"projected_damping must be a finite number > 0 [m/rad] (or None: the damping), got {lam}")
    return lam


def _check_order(order: Sequence[int], n_tasks: int, what: str) -> tuple[int, ...]:
    if isinstance(order, str | bytes) or not isinstance(order, Sequence | range | np.ndarray):
        raise InputError(f"{what} must be a sequence of task indices, got {order!r}")
    o = tuple(as_int(i, f"{what} entries") for i in order)
    if sorted(o) != list(range(n_tasks)):
        raise InputError(f"{what} must be a permutation of the task indices 0..{n_tasks - 1}, got {list(o)}")
    return o


def otc_orders(n_tasks: int) -> NDArray[np.int64]:
    """Row i: task i on top, the others below in index order; shape (n_tasks, n_tasks)."""
    return np.array([[i, *[j for j in range(n_tasks) if j != i]] for i in range(n_tasks)], dtype=np.int64)


@dataclass(frozen=True)
class StrictHierarchy:
    """A fixed-priority stack (the TTC baseline), with an optional switching schedule.

    Args:
        order: task indices, highest priority first (default 0, 1, …).
        switches: ``(time [s], order)`` pairs: from that time on the stack is the given order.
        form: ``"exact"`` or ``"thesis"``, see the module docstring.
        damping: λ of the damped pseudo-inverses [m/rad].
        max_joint_speed: joint speed bound [rad/s] (``inf`` for none), or one per joint (e.g. a URDF's velocity
            limits) [rad/s, m/s], see :func:`~softprio.control.solve.speed_scale`.
        projected_damping: λ_p [m/rad] of the levels below the top (exact form), whose projected Jacobians
            J_k N_{k−1} lose rank where two tasks conflict (default None: λ); a larger λ_p there stops the
            chatter a near-singular projected Jacobian gives at the speed bound, and leaves the top task's accuracy.
            The thesis form inverts no projected Jacobian (each task's own): there λ_p changes nothing.
    """

    order: tuple[int, ...] | None = None
    switches: tuple[tuple[float, tuple[int, ...]], ...] = ()
    form: Form = "exact"
    damping: float = DEFAULT_DAMPING
    max_joint_speed: SpeedBound = DEFAULT_MAX_JOINT_SPEED
    projected_damping: float | None = None
    uses_priorities: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        _check_form(self.form)
        object.__setattr__(self, "max_joint_speed", _check_damping(self.damping, self.max_joint_speed))
        object.__setattr__(self, "projected_damping", _check_projected_damping(self.projected_damping))
        if self.order is not None:
            _check_order(self.order, len(self.order), "order")
        try:
            times = [as_float(t, "switch time [s]", finite=False) for t, _ in self.switches]
        except (TypeError, ValueError):
            raise InputError(f"switches must be (time [s], order) pairs, got {self.switches!r}") from None
        if any(not np.isfinite(t) for t in times) or times != sorted(times):
            raise InputError(f"switch times must be finite and increasing [s], got {times}")

    @property
    def lower_damping(self) -> float:
        """λ_p if set, else λ [m/rad]."""
        return self.damping if self.projected_damping is None else float(self.projected_damping)

    def _schedule(self, n_tasks: int) -> list[tuple[float, tuple[int, ...]]]:
        first = _check_order(self.order if self.order is not None else range(n_tasks), n_tasks, "order")
        sched = [(-np.inf, first)]
        for i, (t, o) in enumerate(self.switches):
            sched.append((float(t), _check_order(o, n_tasks, f"switch {i} order")))
        return sched

    def structure(self, n_tasks: int) -> Structure:
        distinct = list(dict.fromkeys(o for _, o in self._schedule(n_tasks)))
        return Structure(np.array(distinct, dtype=np.int64), np.full(len(distinct), n_tasks, dtype=np.int64))

    def weights(self, n_tasks: int, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """One-hot weights selecting the active stack at each step, shape (n_steps, n_h)."""
        sched = self._schedule(n_tasks)
        distinct = list(dict.fromkeys(o for _, o in sched))
        w = np.zeros((times.shape[0], len(distinct)))
        for k, t in enumerate(times):
            active = [o for ts, o in sched if t >= ts][-1]
            w[k, distinct.index(active)] = 1.0
        return w


@dataclass(frozen=True)
class OTC:
    """Optimized Task Control (thesis eq. 2.11): q̇ = Σ_i α_i(t) h_i with h_i the hierarchy topped by task i.

    Args:
        form: ``"exact"`` (default) or ``"thesis"``.
        damping: λ of the damped pseudo-inverses [m/rad].
        max_joint_speed: joint speed bound [rad/s] (``inf`` for none), or one per joint (e.g. a URDF's velocity
            limits) [rad/s, m/s], see :func:`~softprio.control.solve.speed_scale`.
        projected_damping: λ_p [m/rad] of each hierarchy's levels below its top (exact form); default None: λ.
            See :class:`StrictHierarchy`.
    """

    form: Form = "exact"
    damping: float = DEFAULT_DAMPING
    max_joint_speed: SpeedBound = DEFAULT_MAX_JOINT_SPEED
    projected_damping: float | None = None
    uses_priorities: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        _check_form(self.form)
        object.__setattr__(self, "max_joint_speed", _check_damping(self.damping, self.max_joint_speed))
        object.__setattr__(self, "projected_damping", _check_projected_damping(self.projected_damping))

    @property
    def lower_damping(self) -> float:
        """λ_p if set, else λ [m/rad]."""
        return self.damping if self.projected_damping is None else float(self.projected_damping)

    def structure(self, n_tasks: int) -> Structure:
        return Structure(otc_orders(n_tasks), np.full(n_tasks, n_tasks, dtype=np.int64))


@dataclass(frozen=True)
class SoftWeighted:
    """Soft priorities without projection: q̇ = Σ_i α_i(t) J_i# v_i.

    Args:
        damping: λ of the damped pseudo-inverses [m/rad].
        max_joint_speed: joint speed bound [rad/s] (``inf`` for none), or one per joint (e.g. a URDF's velocity
            limits) [rad/s, m/s], see :func:`~softprio.control.solve.speed_scale`.
    """

    damping: float = DEFAULT_DAMPING
    max_joint_speed: SpeedBound = DEFAULT_MAX_JOINT_SPEED
    # One-level stacks have no projection, so both forms coincide; kept so that every controller has a form.
    form: Form = field(default="exact", init=False)
    uses_priorities: bool = field(default=True, init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_joint_speed", _check_damping(self.damping, self.max_joint_speed))

    @property
    def lower_damping(self) -> float:
        """λ [m/rad]: one-level stacks have no projected level."""
        return self.damping

    def structure(self, n_tasks: int) -> Structure:
        return Structure(otc_orders(n_tasks), np.ones(n_tasks, dtype=np.int64))


Controller = StrictHierarchy | OTC | SoftWeighted
