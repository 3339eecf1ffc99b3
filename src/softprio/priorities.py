"""Time-varying task priorities from radial basis functions (thesis eq. 2.2, Modugno et al. 2016).

For task ``i`` with parameters ``π_i = (π_i1 … π_iK)``:

    α̃_i(t) = S( Σ_k π_ik ψ_k(t) / Σ_k ψ_k(t) ),   ψ_k(t) = exp(−½ ((t − μ_k) / σ_k)²)
    S(u)   = 1 / (1 + exp(−s (u − u_0)))            (logistic; scale s, shift u_0)
    α_i(t) = α̃_i(t) / Σ_j α̃_j(t)                  (on the simplex: α ≥ 0, Σ α = 1)

Defaults: ``n_rbf = 5`` centres ``μ_k`` evenly spaced over the horizon [0, T] (first at 0, last at T), a common
width ``σ = T / (2 (n_rbf − 1))``, half the spacing of the centres (neighbouring bumps cross at exp(−½) ≈ 0.61 of
their peak, so the normalised mixture is smooth), sigmoid scale ``s = 1`` and shift ``u_0 = 0``. Parameters live
in ``[−10, 10]``: at the bounds S is within 5e-5 of 0 or 1, so a corner of the box gives a priority that is one-hot
to 1e-4, i.e. a strict hierarchy, and the interior blends smoothly. The parameter vector is flat, task-major:
``params[i * n_rbf + k] = π_ik``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_float, as_int
from softprio.errors import InputError

Array = NDArray[np.float64]

PARAM_BOUND = 10.0


@dataclass(frozen=True)
class PriorityProfile:
    """The RBF-sigmoid priority model for ``n_tasks`` tasks.

    Args:
        n_tasks: number of tasks (≥ 1).
        n_rbf: basis functions per task.
        width: RBF width σ [s]; default T / (2 (n_rbf − 1)) for the horizon T (T / 2 when n_rbf = 1).
        scale: sigmoid scale s.
        shift: sigmoid shift u_0.
        bound: parameters are bounded to [−bound, bound] (the optimiser's box).
    """

    n_tasks: int
    n_rbf: int = 5
    width: float | None = None
    scale: float = 1.0
    shift: float = 0.0
    bound: float = PARAM_BOUND

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_tasks", as_int(self.n_tasks, "n_tasks", low=1))
        object.__setattr__(self, "n_rbf", as_int(self.n_rbf, "n_rbf", low=1))
        for name in ("scale", "shift", "bound"):
            object.__setattr__(self, name, as_float(getattr(self, name), name, finite=False))
        if self.width is not None:
            object.__setattr__(self, "width", as_float(self.width, "width", finite=False))
        if self.n_tasks < 1:
            raise InputError(f"a priority profile needs n_tasks >= 1, got {self.n_tasks}")
        if self.n_rbf < 1:
            raise InputError(f"a priority profile needs n_rbf >= 1, got {self.n_rbf}")
        if self.width is not None and not (np.isfinite(self.width) and self.width > 0):
            raise InputError(f"RBF width must be > 0 [s], got {self.width}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"sigmoid scale must be > 0, got {self.scale}")
        if not np.isfinite(self.shift):
            raise InputError(f"sigmoid shift must be finite, got {self.shift}")
        if not (np.isfinite(self.bound) and self.bound > 0):
            raise InputError(f"parameter bound must be > 0, got {self.bound}")

    @property
    def n_params(self) -> int:
        """Length of the flat parameter vector, n_tasks × n_rbf."""
        return self.n_tasks * self.n_rbf

    @property
    def bounds(self) -> tuple[Array, Array]:
        """Lower and upper parameter bounds, each shape (n_params,)."""
        ones = np.ones(self.n_params)
        return -self.bound * ones, self.bound * ones

    def basis(self, times: ArrayLike, horizon: float) -> Array:
        """Normalised basis ψ_k(t) / Σ_j ψ_j(t), shape (len(times), n_rbf)."""
        t = np.asarray(times, dtype=float)
        if not horizon > 0:
            raise InputError(f"horizon must be > 0 [s], got {horizon}")
        if self.n_rbf == 1:
            return np.ones((t.shape[0], 1))
        centers = np.linspace(0.0, horizon, self.n_rbf)
        width = self.width if self.width is not None else horizon / (2 * (self.n_rbf - 1))
        # Subtract the largest exponent per row before exp: the ratio is unchanged and never 0/0.
        expo = -0.5 * ((t[:, None] - centers[None, :]) / width) ** 2
        psi = np.exp(expo - expo.max(axis=1, keepdims=True))
        return psi / psi.sum(axis=1, keepdims=True)

    def check_params(self, params: ArrayLike) -> Array:
        """``params`` as a float array of shape (n_params,), or :class:`InputError`."""
        from softprio.checks import as_array

        p = as_array(params, "priority parameters")
        if p.shape != (self.n_params,):
            raise InputError(
                f"priority parameters must have shape ({self.n_params},) = n_tasks {self.n_tasks} × "
                f"n_rbf {self.n_rbf}, got {p.shape}"
            )
        if not np.isfinite(p).all():
            raise InputError("priority parameters must be finite")
        return p

    def alpha_from_basis(self, params: ArrayLike, basis: Array) -> Array:
        """Priorities α for a precomputed :meth:`basis`, shape (len(times), n_tasks), rows on the simplex."""
        pi = self.check_params(params).reshape(self.n_tasks, self.n_rbf)
        u = basis @ pi.T
        raw = 1.0 / (1.0 + np.exp(-self.scale * (u - self.shift)))
        return raw / raw.sum(axis=1, keepdims=True)

    def alpha(self, params: ArrayLike, times: ArrayLike, horizon: float) -> Array:
        """Priorities α_i(t) at ``times`` [s] over a horizon T [s], shape (len(times), n_tasks)."""
        return self.alpha_from_basis(params, self.basis(times, horizon))

    def refined(self, params: ArrayLike, finer: PriorityProfile, times: ArrayLike, horizon: float) -> Array:
        """Parameters of the profile ``finer`` (same tasks, scale and shift, more basis functions) whose activations
        u_i(t) = Σ_k π_ik ψ̃_k(t) match those of ``params`` at ``times`` in the least-squares sense, clipped to
        ``finer``'s box; shape (finer.n_params,). Where the finer basis spans the coarse one (e.g. one basis
        function: a constant) the priorities are the same to rounding."""
        if finer.n_tasks != self.n_tasks or finer.scale != self.scale or finer.shift != self.shift:
            raise InputError("a refined profile keeps the tasks, the sigmoid's scale and its shift")
        pi = self.check_params(params).reshape(self.n_tasks, self.n_rbf)
        u = self.basis(times, horizon) @ pi.T  # (N, n_tasks)
        fine, *_ = np.linalg.lstsq(finer.basis(times, horizon), u, rcond=None)
        return np.clip(fine.T.reshape(-1), -finer.bound, finer.bound)

    def constant(self, weights: ArrayLike) -> Array:
        """Parameters giving (approximately) constant priorities proportional to ``weights``.

        Uses equal π_ik over k, π_i = logit(w_i / max w) clipped to the bounds.
        """
        w = np.asarray(weights, dtype=float)
        if w.shape != (self.n_tasks,) or np.any(w < 0) or not np.any(w > 0):
            raise InputError(f"weights must be {self.n_tasks} non-negative numbers, not all 0, got {w.tolist()}")
        s = np.clip(w / w.max(), 1e-12, 1 - 1e-12)
        u = self.shift + np.log(s / (1 - s)) / self.scale
        return np.repeat(np.clip(u, -self.bound, self.bound), self.n_rbf)


def check_simplex(alpha: ArrayLike, n_steps: int, n_columns: int, tol: float = 1e-9) -> Array:
    """Validate explicit priorities: shape (n_steps, n_columns), entries ≥ 0, rows summing to 1 within ``tol``."""
    a = np.asarray(alpha, dtype=float)
    if a.shape != (n_steps, n_columns):
        raise InputError(f"priorities must have shape ({n_steps}, {n_columns}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError("priorities must be finite")
    if np.any(a < -tol):
        step = int(np.flatnonzero(np.any(a < -tol, axis=1))[0])
        raise InputError(f"priorities must be >= 0 (on the simplex); step {step} has {a[step].tolist()}")
    sums = a.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > tol)
    if bad.size:
        raise InputError(f"priorities must sum to 1 at every step (on the simplex); step {int(bad[0])} sums to "
                         f"{sums[bad[0]]:.12g}")
    return a
