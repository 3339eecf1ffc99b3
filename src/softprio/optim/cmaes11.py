"""The constrained (1+1)-CMA-ES as an ask/tell object: the readable reference (its compiled twin,
:class:`~softprio.optim.compiled.CompiledCMAES11`, is what :func:`~softprio.optim.minimize` runs by default).

Algorithm (Igel, Suttorp & Hansen 2006; Arnold & Hansen 2010 and 2012). State: a feasible parent x ∈ ℝⁿ with
f(x), the step size σ > 0, a factor A ∈ ℝⁿˣⁿ of the covariance C = A Aᵀ (kept together with A⁻¹), the search path
s ∈ ℝⁿ (start 0), the success-rate estimate P_succ (start P_target), one constraint vector v_j ∈ ℝⁿ per
constraint (start 0) and the f-values of the last five accepted parents. One iteration:

1. z ~ N(0, I), y = x + σ A z                                                     (:meth:`CMAES11.ask`)
2. g(y) ∈ ℝᵐ is told; y is infeasible if some g_j(y) > 0 or is not finite.      (:meth:`CMAES11.tell`)
3. Infeasible: for every violated j, v_j ← (1 − c_c) v_j + c_c A z, w_j = A⁻¹ v_j, then
   A ← A − 1/k Σ_violated β_j v_j w_jᵀ / (w_jᵀ w_j)   (k = number violated; β_j = β, or ``beta_box`` for a face
   of the box). Nothing else changes; f is not needed.
4. Feasible: f(y) is told; success ⇔ f(y) ≤ f(x). P_succ ← (1 − c_p) P_succ + c_p [success],
   σ ← σ exp((P_succ − P_target) / (d (1 − P_target))).
5. Success: x ← y, s ← (1 − c) s + sqrt(c (2 − c)) A z, w = A⁻¹ s,
   A ← sqrt(1 − c⁺) A + sqrt(1 − c⁺)/‖w‖² (sqrt(1 + c⁺‖w‖²/(1 − c⁺)) − 1) s wᵀ.
6. Failure with f(y) worse than the fifth-order ancestor (the fifth most recently accepted parent, the current
   parent counting as the first; skipped until five parents have been accepted): active update with
   c⁻ ← 1/(2‖z‖² − 1) if 1 < c⁻ (2‖z‖² − 1) (keeps A positive definite, and leaves c⁻ alone for ‖z‖² < 1/2),
   A ← sqrt(1 + c⁻) A + sqrt(1 + c⁻)/‖z‖² (sqrt(1 − c⁻‖z‖²/(1 + c⁻)) − 1) A z zᵀ.
7. Mirrored sampling (option ``mirrored``, off in the papers): after a failure of an offspring that was not itself
   a mirror, the next step 1 takes z ← −z (the failed offspring's z, no new normals) with the σ and A updated by
   steps 4 and 6; an infeasible offspring or a success clears it.

The p_thresh = 0.44 rule of Suttorp et al. (2009) is NOT used by default (``p_thresh=None``): the papers whose
algorithm and defaults we follow (Arnold & Hansen 2010, 2012) do not use it, and with P_target = 2/11 the success
rate rarely exceeds 0.44 outside the first iterations; it can be switched on through
:class:`~softprio.optim.options.CMAES11Options`.

Steps 5 and 6 update A⁻¹ in closed form (:mod:`softprio.optim.linalg`); step 3 does so for one violated constraint
and recomputes the inverse for several; A⁻¹ is also recomputed every ``n_refresh`` closed-form updates against
round-off drift. Every update is homogeneous of degree one in (A, s, v), so (σ, A, s, v) and (λσ, A/λ, s/λ, v/λ)
are the same search state; over long constrained runs the constraint updates shrink A while σ grows, and the
implementation moves that scale into σ whenever ‖A‖_F drifts by a factor 10³ from its start (an exact
re-parametrisation, not a change of the algorithm). Beyond the papers, the run stops when the condition bound
‖A‖_F ‖A⁻¹‖_F exceeds ``tol_condition`` (1e14), where A⁻¹ is no longer accurate in double precision.

Non-finite values: a non-finite g_j counts as violated (so y is infeasible and v_j is updated); a non-finite f(y)
of a feasible y is a failed offspring: it is not accepted, counts as an unsuccessful offspring in P_succ (σ
shrinks) and triggers no covariance update, as it carries no ranking information. A non-finite parent value f0
is treated as +inf (any finite offspring value is then a success).

Shapes: x, y, z, s: (n,); A, A⁻¹: (n, n); v: (m, n); g: (m,). Randomness only from
``numpy.random.default_rng(seed)``: a given seed and sequence of told values repeat bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import OptimizationError
from softprio.optim.constraints import BoxBounds
from softprio.optim.linalg import constraint_update, rank_one_update
from softprio.optim.options import CMAES11Options, StrategyParameters, as_options
from softprio.seeding import make_rng

__all__ = ["CMAES11", "CMAES11State", "Outcome", "as_constraint_values", "as_sigma0", "as_vector", "check_box",
           "check_counts", "is_feasible", "stop_reasons"]

FloatArray = NDArray[np.float64]
Outcome = Literal["infeasible", "success", "failure"]


def as_vector(x: ArrayLike, name: str, n: int | None = None) -> FloatArray:
    """``x`` as a finite float vector of shape (n,) (any n ≥ 1 if ``n`` is None), else OptimizationError."""
    try:
        arr = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise OptimizationError(f"{name} must be an array of floats, got {type(x).__name__}: {exc}") from None
    expected = f"({n},)" if n is not None else "(n,) with n >= 1"
    if arr.ndim != 1 or arr.size == 0 or (n is not None and arr.shape[0] != n):
        raise OptimizationError(f"{name} must have shape {expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise OptimizationError(f"{name} must be finite, got non-finite entries at indices "
                                f"{np.flatnonzero(~np.isfinite(arr)).tolist()}")
    return arr


def as_sigma0(sigma0: ArrayLike, n: int) -> FloatArray:
    """The initial step size per coordinate, shape (n,), from a scalar or an array of shape (n,); all > 0."""
    if sigma0 is None or isinstance(sigma0, str | bytes | bool):
        raise OptimizationError(f"sigma0 must be a number or an array of shape ({n},), got {sigma0!r}")
    try:
        arr = np.array(sigma0, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise OptimizationError(f"sigma0 must be a number or an array of shape ({n},): {exc}") from None
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise OptimizationError(f"sigma0 must be a scalar or have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise OptimizationError(f"sigma0 must be finite and > 0 in every coordinate, got {arr.tolist()}")
    return arr


def as_constraint_values(g: ArrayLike | None, m: int) -> FloatArray:
    """Told constraint values as a float array of shape (m,) (None only when m = 0), else OptimizationError."""
    if g is None:
        if m:
            raise OptimizationError(f"tell() needs the {m} constraint values g(y), got None")
        return np.zeros(0)
    gy = np.asarray(g, dtype=np.float64)
    if gy.ndim == 0 and m == 1:
        gy = gy.reshape(1)
    if gy.shape != (m,):
        raise OptimizationError(f"constraint values must have shape ({m},), got shape {gy.shape}")
    return gy


def check_counts(n_constraints: Any, n_box: Any) -> None:
    """The constraint counts of a search: m ≥ 0 and 0 ≤ n_box ≤ m, integers, else OptimizationError."""
    if isinstance(n_constraints, bool) or not isinstance(n_constraints, int) or n_constraints < 0:
        raise OptimizationError(f"n_constraints must be an integer >= 0, got {n_constraints!r}")
    if isinstance(n_box, bool) or not isinstance(n_box, int) or not 0 <= n_box <= n_constraints:
        raise OptimizationError(f"n_box must be an integer in [0, n_constraints], got {n_box!r}")


def check_box(box: BoxBounds, n_box: int) -> None:
    """``ask_inside``'s box must be the one whose finite faces the search carries as its last n_box constraints."""
    if box.n_finite != n_box:
        raise OptimizationError(f"ask_inside: the box has {box.n_finite} finite bounds, the search carries "
                                f"{n_box} box constraints")


def stop_reasons(p: StrategyParameters, sigma: float, measures: tuple[float, float, float], numerical: bool,
                 stalled: int, streak: int) -> dict[str, float]:
    """The stopping rules of :meth:`CMAES11.stop` from σ, the factor's ``measures`` (‖A‖_F², the bound
    ‖A‖_F ‖A⁻¹‖_F, max_i ‖A[i, :]‖ / sigma0_i), a numerical failure, the tells without improvement and the
    infeasible streak."""
    a_sq, condition, row_ratio = measures
    if numerical or not (math.isfinite(sigma) and math.isfinite(a_sq)):
        return {"numerical": sigma}
    reasons: dict[str, float] = {}
    if condition > p.tol_condition:
        reasons["tol_condition"] = condition
    ratio = sigma * row_ratio  # largest std / sigma0
    if ratio < p.tol_sigma:
        reasons["tol_sigma"] = ratio
    if ratio > p.tol_sigma_up:
        reasons["tol_sigma_up"] = ratio
    if stalled >= p.stagnation_evals:
        reasons["stagnation"] = float(stalled)
    if streak >= p.max_infeasible_streak:
        reasons["infeasible_streak"] = float(streak)
    return reasons


def is_feasible(g: FloatArray) -> bool:
    """True iff every constraint value is finite and ≤ 0 (an empty g is feasible)."""
    return bool((g <= 0.0).all() and np.isfinite(g).all())


@dataclass
class CMAES11State:
    """The mutable search state (the constants are in :class:`StrategyParameters`).

    x: parent, (n,); f: its objective value; sigma: global step size; A, A_inv: factor of C and its inverse,
    (n, n); s: search path, (n,); p_succ: success-rate estimate; v: constraint vectors, (m, n);
    ancestors: f of the last ``n_ancestors`` accepted parents, oldest first (the current parent last); mirror:
    the z whose mirror −z the next ask samples (option ``mirrored``: the last failed offspring's), (n,), or None;
    mirrored: whether the pending offspring is such a mirror.
    """

    x: FloatArray
    f: float
    sigma: float
    A: FloatArray
    A_inv: FloatArray
    s: FloatArray
    p_succ: float
    v: FloatArray
    ancestors: deque[float]
    iterations: int = 0
    feasible_tells: int = 0
    infeasible_tells: int = 0
    successes: int = 0
    infeasible_streak: int = 0
    tells_since_improvement: int = 0
    updates_since_inverse: int = 0
    numerical_failure: bool = False
    pending: dict[str, FloatArray] | None = field(default=None, repr=False)
    mirror: FloatArray | None = field(default=None, repr=False)
    mirrored: bool = False


class CMAES11:
    """Ask/tell (1+1)-CMA-ES with active covariance update and constraint vectors (maths in the module docstring).

    Parameters
    ----------
    x0: the initial parent, shape (n,); it must be feasible (:func:`softprio.optim.minimize` runs a
        feasibility phase first when it is not).
    sigma0: initial step size, a scalar or one per coordinate, shape (n,), all > 0. Internally σ = max(sigma0)
        and A = diag(sigma0)/σ, which is the algorithm with A = I in the coordinates scaled by sigma0 (the
        algorithm is invariant under that linear change of coordinates).
    f0: the objective value at x0 (non-finite → +inf).
    n_constraints: m, the length of the constraint vectors told (0 for an unconstrained problem).
    options: :class:`CMAES11Options`, a mapping of option names, or None.
    seed: an int, None, or a ``numpy.random.Generator`` (used as is, e.g. shared between phases).

    Use::

        es = CMAES11(x0, sigma0, f(x0), n_constraints=m, seed=1)
        while not es.stop():
            y = es.ask()
            gy = g(y)
            es.tell(gy, f(y) if is_feasible(gy) else None)

    When f and g come from one computation (a simulation), tell both: ``es.tell(gy, fy)``; f is ignored for an
    infeasible y.
    """

    n_refresh = 200  # closed-form inverse updates between two recomputations of A⁻¹

    def __init__(
        self,
        x0: ArrayLike,
        sigma0: ArrayLike,
        f0: float,
        *,
        n_constraints: int = 0,
        n_box: int = 0,
        options: CMAES11Options | Mapping[str, Any] | None = None,
        seed: int | np.random.Generator | None = None,
    ) -> None:
        x = as_vector(x0, "x0")
        n = x.shape[0]
        self.sigma0: FloatArray = as_sigma0(sigma0, n)
        check_counts(n_constraints, n_box)
        self.options: CMAES11Options = as_options(options)
        self.params: StrategyParameters = self.options.resolve(n)
        self.n = n
        self.m = n_constraints
        self.n_box = n_box  # the last n_box constraints are the box's faces (their update strength: beta_box)
        p = self.params
        # each constraint's update strength, when the box's differs from beta
        self._betas: FloatArray | None = None
        if n_box and p.beta_box != p.beta:
            self._betas = np.where(np.arange(n_constraints) >= n_constraints - n_box, p.beta_box, p.beta)
        self.rng = seed if isinstance(seed, np.random.Generator) else make_rng(seed, error=OptimizationError)
        sigma = float(np.max(self.sigma0))
        f_parent = _as_value(f0)
        self._a0_norm_sq = float(np.sum((self.sigma0 / sigma) ** 2))
        self._sigma0_sq = self.sigma0**2
        self.state = CMAES11State(
            x=x.copy(),
            f=f_parent,
            sigma=sigma,
            A=np.diag(self.sigma0 / sigma),
            A_inv=np.diag(sigma / self.sigma0),
            s=np.zeros(n),
            p_succ=self.params.p_target,
            v=np.zeros((n_constraints, n)),
            ancestors=deque([f_parent], maxlen=self.params.n_ancestors),
        )
        self._measures: tuple[FloatArray, FloatArray, tuple[float, float, float]] | None = None

    # ------------------------------------------------------------------ properties
    @property
    def x(self) -> FloatArray:
        """The current parent (best feasible point so far), a copy, shape (n,)."""
        return self.state.x.copy()

    @property
    def f(self) -> float:
        """The objective value of the parent."""
        return self.state.f

    @property
    def sigma(self) -> float:
        """The global step size σ."""
        return self.state.sigma

    @property
    def stds(self) -> FloatArray:
        """Standard deviation of the offspring distribution per coordinate, σ‖A[i, :]‖, shape (n,)."""
        return self.state.sigma * np.sqrt(np.einsum("ij,ij->i", self.state.A, self.state.A))

    def adopt(self, sigma: float, A: FloatArray, A_inv: FloatArray) -> None:
        """Take over a step size and a factor of the covariance with its inverse (e.g. a feasibility phase's)."""
        self.state.sigma = float(sigma)
        self.state.A = np.array(A, dtype=np.float64)
        self.state.A_inv = np.array(A_inv, dtype=np.float64)

    # ------------------------------------------------------------------ ask / tell
    def ask(self) -> FloatArray:
        """Sample the offspring y = x + σ A z, shape (n,) (z = −z of the last failure under option ``mirrored``). A
        second ``ask`` before ``tell`` replaces the first."""
        st = self.state
        z: FloatArray
        if st.mirror is not None:
            z, st.mirror, st.mirrored = -st.mirror, None, True
        else:
            z, st.mirrored = self.rng.standard_normal(size=(self.n,)), False
        Az: FloatArray = st.A @ z
        y: FloatArray = st.x + st.sigma * Az
        st.pending = {"z": z, "Az": Az, "y": y}
        return y.copy()

    def ask_inside(self, box: BoxBounds, limit: int) -> tuple[FloatArray | None, int]:
        """Sample until the offspring lies in ``box``, telling each one outside it infeasible with the constraint
        values [0 (the m − n_box user constraints), box.values(y)] (``n_box`` must be ``box.n_finite``).

        Returns (y, told): y the pending offspring inside the box, or None when ``limit`` offspring were told or
        :meth:`stop` has a reason; told the offspring told infeasible on the way.
        """
        check_box(box, self.n_box)
        user = np.zeros(self.m - self.n_box)
        told = 0
        while True:
            y = self.ask()
            b = box.values(y)
            if not (b > 0.0).any():
                return y, told
            self.tell(np.concatenate((user, b)))
            told += 1
            if told >= limit or self.stop():
                return None, told

    def tell(self, g: ArrayLike | None = None, f: float | None = None) -> Outcome:
        """Tell the constraint values g(y), shape (m,), and, if y is feasible, the objective value f(y).

        Returns ``"infeasible"`` (constraint update, f ignored), ``"success"`` (y became the parent) or
        ``"failure"``. ``g`` may be None only when m = 0; ``f`` may be None only when y is infeasible.
        """
        st = self.state
        if st.pending is None:
            raise OptimizationError("tell() called without a pending offspring: call ask() first")
        gy = as_constraint_values(g, self.m)
        feasible = is_feasible(gy)
        if feasible and f is None:
            raise OptimizationError("the offspring is feasible: tell its objective value f as well")
        pending, st.pending = st.pending, None
        st.iterations += 1
        was_mirror, st.mirror, st.mirrored = st.mirrored, None, False
        if not feasible:
            self._tell_infeasible(gy, pending)
            return "infeasible"
        assert f is not None
        return self._tell_feasible(_as_value(f), pending, was_mirror)

    def _tell_infeasible(self, gy: FloatArray, pending: dict[str, FloatArray]) -> None:
        st, p = self.state, self.params
        st.infeasible_tells += 1
        st.infeasible_streak += 1
        violated = ~((gy <= 0.0) & np.isfinite(gy))
        st.v[violated] = (1.0 - p.c_c) * st.v[violated] + p.c_c * pending["Az"]
        beta: float | FloatArray = p.beta
        if self._betas is not None and violated[self.m - self.n_box:].any():
            beta = self._betas[violated]
        if np.any(np.asarray(beta) > 0.0):
            try:
                A_new, A_inv_new = constraint_update(st.A, st.A_inv, beta, st.v[violated])
            except np.linalg.LinAlgError:
                st.numerical_failure = True  # A numerically singular: keep A, stop() reports "numerical"
                return
            st.A, st.A_inv = A_new, A_inv_new
            self._count_inverse_update(exact=int(np.count_nonzero(violated)) > 1)

    def _tell_feasible(self, fy: float, pending: dict[str, FloatArray], was_mirror: bool) -> Outcome:
        st, p = self.state, self.params
        st.feasible_tells += 1
        st.infeasible_streak = 0
        success = fy <= st.f and math.isfinite(fy)
        st.p_succ = (1.0 - p.c_p) * st.p_succ + p.c_p * float(success)
        st.sigma *= math.exp((st.p_succ - p.p_target) / (p.d * (1.0 - p.p_target)))
        if success:
            if fy < st.f:
                st.tells_since_improvement = 0
            else:
                st.tells_since_improvement += 1
            st.x = pending["y"]
            st.f = fy
            st.ancestors.append(fy)
            st.successes += 1
            if p.p_thresh is None or st.p_succ < p.p_thresh:
                st.s = (1.0 - p.c) * st.s + math.sqrt(p.c * (2.0 - p.c)) * pending["Az"]
                alpha = 1.0 - p.c_cov_plus
            else:
                st.s = (1.0 - p.c) * st.s
                alpha = 1.0 - p.c_cov_plus + p.c_cov_plus * p.c * (2.0 - p.c)
            if p.c_cov_plus > 0.0:
                w = st.A_inv @ st.s
                st.A, st.A_inv = rank_one_update(st.A, st.A_inv, alpha, p.c_cov_plus, st.s, w)
                self._count_inverse_update()
            return "success"
        st.tells_since_improvement += 1
        if p.mirrored and not was_mirror:  # step 7: the next offspring is this one's mirror
            st.mirror = pending["z"]
        worse_than_ancestor = (
            math.isfinite(fy) and len(st.ancestors) == p.n_ancestors and fy > st.ancestors[0]
        )
        if p.active and worse_than_ancestor and p.c_cov_minus > 0.0:
            z = pending["z"]
            z_sq = float(z @ z)
            c_minus = p.c_cov_minus
            if 1.0 < c_minus * (2.0 * z_sq - 1.0):
                c_minus = 1.0 / (2.0 * z_sq - 1.0)
            st.A, st.A_inv = rank_one_update(st.A, st.A_inv, 1.0 + c_minus, -c_minus, pending["Az"], z)
            self._count_inverse_update()
        return "failure"

    def _count_inverse_update(self, exact: bool = False) -> None:
        """Book-keeping after an update of A: refresh A⁻¹ now and then, keep the scale of A near its start."""
        st = self.state
        st.updates_since_inverse = 0 if exact else st.updates_since_inverse + 1
        if st.updates_since_inverse >= self.n_refresh:
            st.A_inv = np.asarray(np.linalg.inv(st.A), dtype=np.float64)
            st.updates_since_inverse = 0
        # Exact invariance: (σ, A, s, v) and (λσ, A/λ, s/λ, v/λ) sample the same offspring and evolve alike
        # (every update is homogeneous of degree one in A, s and v). The constraint and success updates shrink
        # A over a long run while σ grows; moving the scale into σ keeps A far from under- and overflow.
        scale = math.sqrt(float(np.einsum("ij,ij->", st.A, st.A)) / self._a0_norm_sq)
        if not 1e-3 < scale < 1e3:
            st.A = st.A / scale
            st.A_inv = st.A_inv * scale
            st.s = st.s / scale
            st.v = st.v / scale
            st.sigma *= scale

    # ------------------------------------------------------------------ stopping
    def stop(self) -> dict[str, float]:
        """The reasons to stop now, as a mapping reason → value (empty: go on).

        ``tol_sigma`` (largest std / sigma0 ratio), ``tol_sigma_up`` (largest ratio), ``stagnation`` (told
        objective values without strict improvement), ``infeasible_streak`` (consecutive infeasible offspring),
        ``tol_condition`` (the bound ‖A‖_F ‖A⁻¹‖_F ≥ cond(A) exceeds the option), ``numerical`` (A or σ not
        finite, or A numerically singular).
        """
        st = self.state
        return stop_reasons(self.params, st.sigma, self._factor_measures(), st.numerical_failure,
                            st.tells_since_improvement, st.infeasible_streak)

    def _factor_measures(self) -> tuple[float, float, float]:
        """‖A‖_F², the bound ‖A‖_F ‖A⁻¹‖_F and max_i ‖A[i, :]‖ / sigma0_i, recomputed only when A or A⁻¹ changed
        (the updates replace the arrays, never write into them; most failures leave both alone)."""
        st = self.state
        cached = self._measures
        if cached is not None and cached[0] is st.A and cached[1] is st.A_inv:
            return cached[2]
        row_sq = np.einsum("ij,ij->i", st.A, st.A)  # ‖A[i, :]‖², shape (n,)
        a_sq = float(row_sq.sum())
        condition = math.sqrt(a_sq * float(np.einsum("ij,ij->", st.A_inv, st.A_inv))) if math.isfinite(a_sq) \
            else math.inf
        measures = (a_sq, condition, math.sqrt(float(np.max(row_sq / self._sigma0_sq))))
        self._measures = (st.A, st.A_inv, measures)
        return measures


def _as_value(f: Any) -> float:
    """A told objective value as a float; non-finite values become +inf (a failed offspring)."""
    try:
        value = f if type(f) is float else float(np.asarray(f, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        raise OptimizationError(f"the objective must return a single number, got {f!r}") from None
    return value if math.isfinite(value) else math.inf
