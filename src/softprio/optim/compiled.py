"""The constrained (1+1)-CMA-ES compiled: :class:`CompiledCMAES11`, the twin of the readable :class:`CMAES11`.

The algorithm, its constants and its stopping rules are those of :mod:`softprio.optim.cmaes11` (the reference,
whose docstring has the maths); here every update of the search state is one call of a numba function over arrays,
and :meth:`CompiledCMAES11.ask_inside` samples until the offspring lies in the box, telling every offspring outside
it infeasible, in one call. Measured on a 12-dimensional search in a box with one more constraint (3000
offspring inside the box, 4589 outside; ask_inside, tell and stop called from Python): 124 µs per offspring for the
reference, 12 µs for the compiled twin, which holds no lock while it runs (``nogil``), so member runs on several
threads overlap. Both draw their normals from the same ``numpy.random.Generator`` in the same order
(:class:`NormalStream`), so for a seed they sample the same offspring; the arithmetic is the same up to the order
of a few sums (and a Gauss–Jordan inverse where the reference calls LAPACK), and the tests hold the two to agree.

State layout (one object's arrays, updated in place): x, s, z, Az, y: (n,); A, A⁻¹: (n, n); v: (m, n); the
ancestors' values in a ring of ``n_ancestors``; the scalars f, σ, P_succ in ``fs`` (slots ``_F``…), the counters
in ``counts`` (slots ``_ITER``…); the constants in ``consts`` (slots ``_D``…).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from softprio.errors import OptimizationError
from softprio.optim.cmaes11 import (
    CMAES11State,
    Outcome,
    _as_value,
    as_constraint_values,
    as_sigma0,
    as_vector,
    check_box,
    check_counts,
    stop_reasons,
)
from softprio.optim.constraints import BoxBounds
from softprio.optim.options import CMAES11Options, StrategyParameters, as_options
from softprio.seeding import make_rng

__all__ = ["CompiledCMAES11", "NormalStream"]

FloatArray = NDArray[np.float64]

jit = njit(cache=True, nogil=True, error_model="numpy")

# the scalars of the state, in ``fs``
_F, _SIGMA, _PSUCC = 0, 1, 2
# the counters, in ``counts``
(_ITER, _FEAS_TELLS, _INFEAS_TELLS, _SUCCESSES, _STREAK, _STALL, _SINCE_INVERSE, _NUMERICAL, _N_ANC, _ANC_HEAD,
 _PENDING, _MIRROR) = range(12)
# the constants, in ``consts``
(_D, _C, _C_P, _P_TARGET, _C_PLUS, _C_MINUS, _C_C, _ACTIVE, _P_THRESH, _TOL_SIGMA, _TOL_SIGMA_UP, _TOL_CONDITION,
 _STAGNATION, _MAX_STREAK, _A0_NORM_SQ, _N_REFRESH, _MIRRORED) = range(17)
# counts[_MIRROR] (option ``mirrored``): the next offspring is drawn, the mirror −z of the last failure's z (still in
# ``z``), or the pending offspring is such a mirror
_DRAW, _MIRROR_NEXT, _IS_MIRROR = 0, 1, 2

_INFEASIBLE, _SUCCESS, _FAILURE = 0, 1, 2
_INSIDE, _HALTED, _DRAINED = 0, 1, 2
_OUTCOMES: tuple[Outcome, Outcome, Outcome] = ("infeasible", "success", "failure")


def _constants(p: StrategyParameters, a0_norm_sq: float, n_refresh: int) -> FloatArray:
    c = np.zeros(17)
    c[_D], c[_C], c[_C_P], c[_P_TARGET] = p.d, p.c, p.c_p, p.p_target
    c[_C_PLUS], c[_C_MINUS], c[_C_C], c[_ACTIVE] = p.c_cov_plus, p.c_cov_minus, p.c_c, float(p.active)
    c[_P_THRESH] = math.nan if p.p_thresh is None else p.p_thresh
    c[_TOL_SIGMA], c[_TOL_SIGMA_UP], c[_TOL_CONDITION] = p.tol_sigma, p.tol_sigma_up, p.tol_condition
    c[_STAGNATION], c[_MAX_STREAK] = p.stagnation_evals, p.max_infeasible_streak
    c[_A0_NORM_SQ], c[_N_REFRESH] = a0_norm_sq, n_refresh
    c[_MIRRORED] = float(p.mirrored)
    return c


# ---------------------------------------------------------------------- the compiled core
# Small loops rather than BLAS calls and np.outer: for n ≤ 50 as fast, and far quicker to compile.
@jit
def _matvec(A: FloatArray, x: FloatArray) -> FloatArray:
    """A x, (n,)."""
    n, k = A.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(k):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


@jit
def _vecmat(x: FloatArray, A: FloatArray) -> FloatArray:
    """xᵀ A, (k,)."""
    n, k = A.shape
    out = np.zeros(k)
    for i in range(n):
        xi = x[i]
        for j in range(k):
            out[j] += xi * A[i, j]
    return out


@jit
def _dot(a: FloatArray, b: FloatArray) -> float:
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@jit
def _inverse(A: FloatArray, out: FloatArray) -> bool:
    """out ← A⁻¹ by Gauss–Jordan elimination with partial pivoting; False (out unchanged) when a pivot is exactly
    0, where numpy's inverse raises (A numerically singular)."""
    n = A.shape[0]
    M = A.copy()
    inv = np.eye(n)
    for col in range(n):
        pivot = col
        for r in range(col + 1, n):
            if abs(M[r, col]) > abs(M[pivot, col]):
                pivot = r
        if M[pivot, col] == 0.0:
            return False
        if pivot != col:
            for j in range(n):
                M[col, j], M[pivot, j] = M[pivot, j], M[col, j]
                inv[col, j], inv[pivot, j] = inv[pivot, j], inv[col, j]
        d = M[col, col]
        for j in range(n):
            M[col, j] /= d
            inv[col, j] /= d
        for r in range(n):
            if r != col:
                factor = M[r, col]
                if factor != 0.0:
                    for j in range(n):
                        M[r, j] -= factor * M[col, j]
                        inv[r, j] -= factor * inv[col, j]
    out[:] = inv
    return True


@jit
def _scale_add_outer(A: FloatArray, scale: float, coef: float, u: FloatArray, w: FloatArray) -> None:
    """A ← scale · A + coef · u wᵀ (in place)."""
    n, k = A.shape
    for i in range(n):
        for j in range(k):
            A[i, j] = scale * A[i, j] + coef * (u[i] * w[j])


@jit
def _sample(normals: FloatArray, at: NDArray[np.int64], x: FloatArray, A: FloatArray, fs: FloatArray,
            counts: NDArray[np.int64], z: FloatArray, Az: FloatArray, y: FloatArray) -> None:
    """z = the next n normals of the stream (``at[0]`` its position), or −z when the last failure is to be mirrored
    (``counts[_MIRROR]``, no normals drawn); Az = A z, y = x + σ A z (in place)."""
    n = x.shape[0]
    if counts[_MIRROR] == _MIRROR_NEXT:
        for i in range(n):
            z[i] = -z[i]
        counts[_MIRROR] = _IS_MIRROR
    else:
        z[:] = normals[at[0] : at[0] + n]
        at[0] += n
        counts[_MIRROR] = _DRAW
    Az[:] = _matvec(A, z)
    y[:] = x + fs[_SIGMA] * Az


@jit
def _rank_one(A: FloatArray, A_inv: FloatArray, alpha: float, b: float, v: FloatArray, w: FloatArray) -> None:
    """A, A⁻¹ ← the factor and inverse factor of α C + b v vᵀ, w = A⁻¹ v (in place; linalg.rank_one_update)."""
    sqrt_alpha = math.sqrt(alpha)
    w_sq = _dot(w, w)
    if w_sq == 0.0:
        A *= sqrt_alpha
        A_inv /= sqrt_alpha
        return
    t = math.sqrt(1.0 + b * w_sq / alpha)
    wA = _vecmat(w, A_inv)
    _scale_add_outer(A, sqrt_alpha, sqrt_alpha * (t - 1.0) / w_sq, v, w)
    _scale_add_outer(A_inv, 1.0 / sqrt_alpha, -((1.0 - 1.0 / t) / (sqrt_alpha * w_sq)), w, wA)


@jit
def _after_update(A: FloatArray, A_inv: FloatArray, s: FloatArray, v: FloatArray, fs: FloatArray,
                  counts: NDArray[np.int64], consts: FloatArray, exact: bool) -> None:
    """Refresh A⁻¹ every ``n_refresh`` closed-form updates; move the scale of A into σ when ‖A‖_F drifts 10³."""
    counts[_SINCE_INVERSE] = 0 if exact else counts[_SINCE_INVERSE] + 1
    if counts[_SINCE_INVERSE] >= consts[_N_REFRESH]:
        try:
            A_inv[:] = np.linalg.inv(A)
        except Exception:
            counts[_NUMERICAL] = 1
            return
        counts[_SINCE_INVERSE] = 0
    scale = math.sqrt(np.sum(A * A) / consts[_A0_NORM_SQ])
    if not 1e-3 < scale < 1e3:
        A /= scale
        A_inv *= scale
        s /= scale
        v /= scale
        fs[_SIGMA] *= scale


@jit
def _tell_infeasible(g: FloatArray, Az: FloatArray, v: FloatArray, A: FloatArray, A_inv: FloatArray,
                     s: FloatArray, betas: FloatArray, fs: FloatArray, counts: NDArray[np.int64],
                     consts: FloatArray) -> None:
    """Step 3: every violated constraint's vector v_j ← (1 − c_c) v_j + c_c A z, then
    A ← A − 1/k Σ_violated β_j v_j w_jᵀ / (w_jᵀ w_j), w_j = A⁻¹ v_j."""
    counts[_ITER] += 1
    counts[_INFEAS_TELLS] += 1
    counts[_STREAK] += 1
    counts[_MIRROR] = _DRAW
    c_c = consts[_C_C]
    m, n = v.shape
    rows = np.empty(m, dtype=np.int64)
    k = 0
    strong = False
    for j in range(m):
        if not (g[j] <= 0.0 and math.isfinite(g[j])):  # violated, or not finite
            v[j] = (1.0 - c_c) * v[j] + c_c * Az
            rows[k] = j
            k += 1
            strong = strong or betas[j] > 0.0
    if not strong:
        return
    if k == 1:
        j = rows[0]
        b = betas[j]
        w = _matvec(A_inv, v[j])
        ws = _dot(w, w)
        wA = _vecmat(w, A_inv)
        _scale_add_outer(A, 1.0, -(b / ws), v[j], w)
        _scale_add_outer(A_inv, 1.0, b / ((1.0 - b) * ws), w, wA)
        _after_update(A, A_inv, s, v, fs, counts, consts, False)
        return
    step = np.zeros((n, n))
    for r in range(k):
        j = rows[r]
        w = _matvec(A_inv, v[j])
        _scale_add_outer(step, 1.0, betas[j] / _dot(w, w), v[j], w)
    A_new = A - step / k
    try:
        A_inv_new = np.linalg.inv(A_new)
    except Exception:
        counts[_NUMERICAL] = 1
        return
    A[:] = A_new
    A_inv[:] = A_inv_new
    _after_update(A, A_inv, s, v, fs, counts, consts, True)


@jit
def _tell_feasible(fy: float, z: FloatArray, Az: FloatArray, y: FloatArray, x: FloatArray, s: FloatArray,
                   v: FloatArray, A: FloatArray, A_inv: FloatArray, ancestors: FloatArray, fs: FloatArray,
                   counts: NDArray[np.int64], consts: FloatArray) -> int:
    """Steps 4–7 for a feasible offspring of value ``fy`` (+inf if it failed): σ, the success or active update,
    and whether the next offspring is this one's mirror. Returns ``_SUCCESS`` or ``_FAILURE``."""
    counts[_ITER] += 1
    counts[_FEAS_TELLS] += 1
    counts[_STREAK] = 0
    success = fy <= fs[_F] and math.isfinite(fy)
    # step 7: a failure that was not a mirror is mirrored next (z keeps its z until then)
    if not success and consts[_MIRRORED] != 0.0 and counts[_MIRROR] != _IS_MIRROR:
        counts[_MIRROR] = _MIRROR_NEXT
    else:
        counts[_MIRROR] = _DRAW
    c_p, p_target = consts[_C_P], consts[_P_TARGET]
    fs[_PSUCC] = (1.0 - c_p) * fs[_PSUCC] + c_p * (1.0 if success else 0.0)
    fs[_SIGMA] *= math.exp((fs[_PSUCC] - p_target) / (consts[_D] * (1.0 - p_target)))
    n_anc = ancestors.shape[0]
    if success:
        counts[_STALL] = 0 if fy < fs[_F] else counts[_STALL] + 1
        x[:] = y
        fs[_F] = fy
        if counts[_N_ANC] < n_anc:  # the ring of the last accepted parents' values, oldest at the head
            ancestors[(counts[_ANC_HEAD] + counts[_N_ANC]) % n_anc] = fy
            counts[_N_ANC] += 1
        else:
            ancestors[counts[_ANC_HEAD]] = fy
            counts[_ANC_HEAD] = (counts[_ANC_HEAD] + 1) % n_anc
        counts[_SUCCESSES] += 1
        c, c_plus, p_thresh = consts[_C], consts[_C_PLUS], consts[_P_THRESH]
        if math.isnan(p_thresh) or fs[_PSUCC] < p_thresh:
            s[:] = (1.0 - c) * s + math.sqrt(c * (2.0 - c)) * Az
            alpha = 1.0 - c_plus
        else:
            s[:] = (1.0 - c) * s
            alpha = 1.0 - c_plus + c_plus * c * (2.0 - c)
        if c_plus > 0.0:
            _rank_one(A, A_inv, alpha, c_plus, s, _matvec(A_inv, s))
            _after_update(A, A_inv, s, v, fs, counts, consts, False)
        return _SUCCESS
    counts[_STALL] += 1
    worse = math.isfinite(fy) and counts[_N_ANC] == n_anc and fy > ancestors[counts[_ANC_HEAD]]
    c_minus = consts[_C_MINUS]
    if consts[_ACTIVE] != 0.0 and worse and c_minus > 0.0:
        z_sq = _dot(z, z)
        if 1.0 < c_minus * (2.0 * z_sq - 1.0):
            c_minus = 1.0 / (2.0 * z_sq - 1.0)
        _rank_one(A, A_inv, 1.0 + c_minus, -c_minus, Az, z)
        _after_update(A, A_inv, s, v, fs, counts, consts, False)
    return _FAILURE


@jit
def _feasible(g: FloatArray) -> bool:
    """Every g_j finite and ≤ 0."""
    for j in range(g.shape[0]):
        if not (g[j] <= 0.0 and math.isfinite(g[j])):
            return False
    return True


@jit
def _measures(A: FloatArray, A_inv: FloatArray, sigma0_sq: FloatArray) -> tuple[float, float, float]:
    """‖A‖_F², the bound ‖A‖_F ‖A⁻¹‖_F and max_i ‖A[i, :]‖ / sigma0_i."""
    n = A.shape[0]
    a_sq = 0.0
    ratio_sq = 0.0
    for i in range(n):
        row = _dot(A[i], A[i])
        a_sq += row
        ratio_sq = max(ratio_sq, row / sigma0_sq[i])
    inv_sq = 0.0
    for i in range(n):
        inv_sq += _dot(A_inv[i], A_inv[i])
    condition = math.sqrt(a_sq * inv_sq) if math.isfinite(a_sq) else math.inf
    return a_sq, condition, math.sqrt(ratio_sq)


@jit
def _must_stop(A: FloatArray, A_inv: FloatArray, sigma0_sq: FloatArray, fs: FloatArray, counts: NDArray[np.int64],
               consts: FloatArray) -> bool:
    """Whether :meth:`CompiledCMAES11.stop` has a reason."""
    a_sq, condition, row_ratio = _measures(A, A_inv, sigma0_sq)
    sigma = fs[_SIGMA]
    if counts[_NUMERICAL] or not (math.isfinite(sigma) and math.isfinite(a_sq)):
        return True
    ratio = sigma * row_ratio
    return bool(condition > consts[_TOL_CONDITION] or ratio < consts[_TOL_SIGMA] or ratio > consts[_TOL_SIGMA_UP]
                or counts[_STALL] >= consts[_STAGNATION] or counts[_STREAK] >= consts[_MAX_STREAK])


@jit
def _ask_inside(normals: FloatArray, at: NDArray[np.int64], lower: FloatArray, upper: FloatArray,
                lower_active: NDArray[np.intp], upper_active: NDArray[np.intp], m_user: int, limit: int,
                x: FloatArray, s: FloatArray, v: FloatArray, A: FloatArray, A_inv: FloatArray, betas: FloatArray,
                sigma0_sq: FloatArray,
                fs: FloatArray, counts: NDArray[np.int64], consts: FloatArray, z: FloatArray, Az: FloatArray,
                y: FloatArray) -> tuple[int, int]:
    """Sample until y lies in the box: each y outside is told infeasible with the constraint values
    [0 (m_user), lower − y, y − upper (finite bounds)]. Returns (offspring told, status): ``_INSIDE`` (y is the
    pending offspring), ``_HALTED`` (``limit`` offspring told, or a stopping rule holds) or ``_DRAINED`` (the
    stream has fewer than n normals left: draw more and call again)."""
    g = np.zeros(v.shape[0])
    n_low = lower_active.shape[0]
    n = x.shape[0]
    told = 0
    while True:
        if at[0] + n > normals.shape[0]:
            return told, _DRAINED
        _sample(normals, at, x, A, fs, counts, z, Az, y)
        outside = False
        for r in range(n_low):
            i = lower_active[r]
            g[m_user + r] = lower[i] - y[i]
            outside = outside or g[m_user + r] > 0.0
        for r in range(upper_active.shape[0]):
            i = upper_active[r]
            g[m_user + n_low + r] = y[i] - upper[i]
            outside = outside or g[m_user + n_low + r] > 0.0
        if not outside:
            return told, _INSIDE
        _tell_infeasible(g, Az, v, A, A_inv, s, betas, fs, counts, consts)
        told += 1
        if told >= limit or _must_stop(A, A_inv, sigma0_sq, fs, counts, consts):
            return told, _HALTED


# ---------------------------------------------------------------------- the ask/tell object
class NormalStream:
    """Standard normals drawn ahead from a ``numpy.random.Generator`` in chunks and handed out in order: the same
    values as drawing them n at a time (a Generator's normals are one sequence however they are drawn), so a
    search sampling from it sees the reference's offspring. Phases of one run share a stream as they would share
    the Generator.

    Attributes: ``rng``; ``normals``, the drawn values; ``at``, (1,) int64, the position of the next one.
    """

    CHUNK = 4096

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.normals: FloatArray = np.zeros(0)
        self.at = np.zeros(1, dtype=np.int64)

    def ensure(self, k: int) -> None:
        """Make at least ``k`` normals available from ``at`` on."""
        at = int(self.at[0])
        if self.normals.shape[0] - at < k:
            self.normals = np.concatenate((self.normals[at:], self.rng.standard_normal(max(self.CHUNK, k))))
            self.at[0] = 0


class CompiledCMAES11:
    """The compiled twin of :class:`~softprio.optim.CMAES11`: the same constructor, ``ask``, ``tell``, ``stop``,
    ``x``, ``f``, ``sigma`` and ``stds``, plus :meth:`ask_inside`; ``state`` is a snapshot (a copy) of the search
    state in the reference's :class:`CMAES11State`."""

    n_refresh = 200

    def __init__(
        self,
        x0: ArrayLike,
        sigma0: ArrayLike,
        f0: float,
        *,
        n_constraints: int = 0,
        n_box: int = 0,
        options: CMAES11Options | Mapping[str, Any] | None = None,
        seed: int | np.random.Generator | NormalStream | None = None,
    ) -> None:
        x = as_vector(x0, "x0")
        n = x.shape[0]
        self.sigma0: FloatArray = as_sigma0(sigma0, n)
        check_counts(n_constraints, n_box)
        self.options: CMAES11Options = as_options(options)
        self.params: StrategyParameters = self.options.resolve(n)
        self.n, self.m, self.n_box = n, n_constraints, n_box
        p = self.params
        if isinstance(seed, NormalStream):
            self.stream = seed
        else:
            self.stream = NormalStream(seed if isinstance(seed, np.random.Generator)
                                       else make_rng(seed, error=OptimizationError))
        self.rng = self.stream.rng
        sigma = float(np.max(self.sigma0))
        f_parent = _as_value(f0)
        self._sigma0_sq = self.sigma0**2
        self._consts = _constants(p, float(np.sum((self.sigma0 / sigma) ** 2)), self.n_refresh)
        self._betas = np.where(np.arange(n_constraints) >= n_constraints - n_box, p.beta_box, p.beta)
        self._x = x.copy()
        self._A = np.diag(self.sigma0 / sigma)
        self._A_inv = np.diag(sigma / self.sigma0)
        self._s = np.zeros(n)
        self._v = np.zeros((n_constraints, n))
        self._z, self._Az, self._y = np.zeros(n), np.zeros(n), np.zeros(n)
        self._ancestors = np.zeros(p.n_ancestors)
        self._ancestors[0] = f_parent
        self._fs = np.array([f_parent, sigma, p.p_target])
        self._counts = np.zeros(12, dtype=np.int64)
        self._counts[_N_ANC] = 1

    # ------------------------------------------------------------------ properties
    @property
    def x(self) -> FloatArray:
        """The current parent, a copy, shape (n,)."""
        return self._x.copy()

    @property
    def f(self) -> float:
        """The objective value of the parent."""
        return float(self._fs[_F])

    @property
    def sigma(self) -> float:
        """The global step size σ."""
        return float(self._fs[_SIGMA])

    @property
    def stds(self) -> FloatArray:
        """Standard deviation of the offspring distribution per coordinate, σ‖A[i, :]‖, shape (n,)."""
        return self.sigma * np.sqrt(np.einsum("ij,ij->i", self._A, self._A))

    @property
    def state(self) -> CMAES11State:
        """A copy of the search state, in the reference's layout."""
        c, k = self._counts, int(self._counts[_N_ANC])
        ring = [float(self._ancestors[(int(c[_ANC_HEAD]) + i) % self._ancestors.shape[0]]) for i in range(k)]
        pending = ({"z": self._z.copy(), "Az": self._Az.copy(), "y": self._y.copy()} if c[_PENDING] else None)
        mirror = self._z.copy() if c[_MIRROR] == _MIRROR_NEXT else None
        return CMAES11State(
            x=self._x.copy(), f=self.f, sigma=self.sigma, A=self._A.copy(), A_inv=self._A_inv.copy(),
            s=self._s.copy(), p_succ=float(self._fs[_PSUCC]), v=self._v.copy(),
            ancestors=deque(ring, maxlen=self.params.n_ancestors), iterations=int(c[_ITER]),
            feasible_tells=int(c[_FEAS_TELLS]), infeasible_tells=int(c[_INFEAS_TELLS]),
            successes=int(c[_SUCCESSES]), infeasible_streak=int(c[_STREAK]),
            tells_since_improvement=int(c[_STALL]), updates_since_inverse=int(c[_SINCE_INVERSE]),
            numerical_failure=bool(c[_NUMERICAL]), pending=pending, mirror=mirror,
            mirrored=bool(c[_PENDING]) and bool(c[_MIRROR] == _IS_MIRROR))

    def adopt(self, sigma: float, A: FloatArray, A_inv: FloatArray) -> None:
        """Take over a step size and a factor of the covariance with its inverse (e.g. a feasibility phase's)."""
        self._fs[_SIGMA] = float(sigma)
        self._A[:] = A
        self._A_inv[:] = A_inv

    # ------------------------------------------------------------------ ask / tell
    def ask(self) -> FloatArray:
        """Sample the offspring y = x + σ A z, shape (n,) (z = −z of the last failure under option ``mirrored``). A
        second ``ask`` before ``tell`` replaces the first."""
        self.stream.ensure(self.n)
        _sample(self.stream.normals, self.stream.at, self._x, self._A, self._fs, self._counts, self._z, self._Az,
                self._y)
        self._counts[_PENDING] = 1
        return self._y.copy()

    def ask_inside(self, box: BoxBounds, limit: int) -> tuple[FloatArray | None, int]:
        """Sample until the offspring lies in ``box``, telling each one outside it infeasible with the constraint
        values [0 (the m − n_box user constraints), box.values(y)] (``n_box`` must be ``box.n_finite``).

        Returns (y, told): y the pending offspring inside the box, or None when ``limit`` offspring were told or
        :meth:`stop` has a reason; told the offspring told infeasible on the way.
        """
        check_box(box, self.n_box)
        stream, m_user, told = self.stream, self.m - self.n_box, 0
        while True:
            stream.ensure(self.n)
            k, status = _ask_inside(stream.normals, stream.at, box.lower, box.upper, box.lower_active,
                                    box.upper_active, m_user, int(limit) - told, self._x, self._s, self._v, self._A,
                                    self._A_inv, self._betas, self._sigma0_sq, self._fs, self._counts, self._consts,
                                    self._z, self._Az, self._y)
            told += int(k)
            if status != _DRAINED:
                break
        self._counts[_PENDING] = int(status == _INSIDE)
        return (self._y.copy() if status == _INSIDE else None), told

    def tell(self, g: ArrayLike | None = None, f: float | None = None) -> Outcome:
        """Tell the constraint values g(y), shape (m,), and, if y is feasible, f(y) (as :meth:`CMAES11.tell`)."""
        if not self._counts[_PENDING]:
            raise OptimizationError("tell() called without a pending offspring: call ask() first")
        gy = as_constraint_values(g, self.m)
        feasible = _feasible(gy)
        if feasible and f is None:
            raise OptimizationError("the offspring is feasible: tell its objective value f as well")
        self._counts[_PENDING] = 0
        if not feasible:
            _tell_infeasible(gy, self._Az, self._v, self._A, self._A_inv, self._s, self._betas, self._fs,
                             self._counts, self._consts)
            return "infeasible"
        return _OUTCOMES[_tell_feasible(_as_value(f), self._z, self._Az, self._y, self._x, self._s, self._v,
                                        self._A, self._A_inv, self._ancestors, self._fs, self._counts,
                                        self._consts)]

    # ------------------------------------------------------------------ stopping
    def stop(self) -> dict[str, float]:
        """The reasons to stop now (as :meth:`CMAES11.stop`; empty: go on)."""
        c = self._counts
        if not _must_stop(self._A, self._A_inv, self._sigma0_sq, self._fs, c, self._consts):
            return {}
        a_sq, condition, row_ratio = _measures(self._A, self._A_inv, self._sigma0_sq)
        return stop_reasons(self.params, self.sigma, (float(a_sq), float(condition), float(row_ratio)),
                            bool(c[_NUMERICAL]), int(c[_STALL]), int(c[_STREAK]))


def warm_up() -> None:
    """Load (on the first call after installing: compile, about 15 s) every compiled part of the optimiser: a few
    iterations of a 2-dimensional search in a box, with offspring outside it, feasible and infeasible ones (one
    and two violated constraints), so that a caller can keep the one-off cost out of a timed search."""
    box = BoxBounds(np.zeros(2), np.ones(2), np.arange(2), np.arange(2))
    es = CompiledCMAES11(np.full(2, 0.5), 2.0, 1.0, n_constraints=6, n_box=4, seed=0)
    for k in range(12):
        y, _ = es.ask_inside(box, 3)
        if y is None:
            es.ask()
        g = np.concatenate((np.full(2, 1.0 if k % 3 == 0 else -1.0) * (1 + (k % 2)), box.values(es.state.x)))
        es.tell(g, float(k % 4))
        es.stop()
    _measures(es._A, es._A_inv, es._sigma0_sq)  # what stop() calls once a stopping rule holds
