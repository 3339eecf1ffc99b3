"""The constraints seen by the optimiser: the user's g(x) ≤ 0 followed by box bounds as extra constraints.

With m user constraints and ``bounds=(lower, upper)`` (each a scalar or shape (n,), entries may be ±inf), the
reported constraint layout, used for ``violations`` in the result, has length m + 2n::

    [g_1(x) … g_m(x),  lower_1 − x_1 … lower_n − x_n,  x_1 − upper_1 … x_n − upper_n]

Bounds that are infinite are never active; the optimiser only carries constraint vectors for the finite ones.
Without bounds the layout is just the m user constraints. A non-finite user value g_j(x) counts as violated
(its violation is +inf).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import OptimizationError

__all__ = ["BoxBounds", "as_bounds", "box_transform", "box_transform_inverse", "check_constraint_values",
           "positive_violations"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BoxBounds:
    """Box bounds lower ≤ x ≤ upper, shape (n,) each, lower ≤ upper, with the indices of the finite entries."""

    lower: FloatArray
    upper: FloatArray
    lower_active: NDArray[np.intp]
    upper_active: NDArray[np.intp]

    @property
    def all_finite(self) -> bool:
        """Whether every bound is finite."""
        return self.lower_active.size == self.upper_active.size == self.lower.shape[0]

    @property
    def n_finite(self) -> int:
        """Number of finite bounds, i.e. of constraints the optimiser carries for them."""
        return int(self.lower_active.size + self.upper_active.size)

    def values(self, x: FloatArray) -> FloatArray:
        """lower − x and x − upper at the finite bounds, concatenated, shape (n_finite,)."""
        if self.all_finite:
            return np.concatenate((self.lower - x, x - self.upper))
        return np.concatenate(
            (self.lower[self.lower_active] - x[self.lower_active], x[self.upper_active] - self.upper[self.upper_active])
        )

    def full_values(self, compact: FloatArray) -> FloatArray:
        """The (2n,) layout [lower − x, x − upper] from :meth:`values`; −inf where a bound is infinite."""
        n = self.lower.shape[0]
        full = np.full(2 * n, -np.inf)
        k = self.lower_active.size
        full[self.lower_active] = compact[:k]
        full[n + self.upper_active] = compact[k:]
        return full


def as_bounds(bounds: Any, n: int) -> BoxBounds | None:
    """Validate ``bounds=(lower, upper)`` (scalars or shape (n,), no NaN, lower ≤ upper) or None."""
    if bounds is None:
        return None
    if not isinstance(bounds, tuple | list) or len(bounds) != 2:
        raise OptimizationError(f"bounds must be None or a pair (lower, upper), got {type(bounds).__name__}")
    arrays = []
    for name, value in zip(("lower", "upper"), bounds, strict=True):
        arr = np.array(-np.inf if value is None and name == "lower" else np.inf if value is None else value,
                       dtype=np.float64)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise OptimizationError(f"bounds {name} must be a scalar or have shape ({n},), got shape {arr.shape}")
        if np.any(np.isnan(arr)):
            raise OptimizationError(f"bounds {name} must not contain NaN")
        arrays.append(arr)
    lower, upper = arrays
    if np.any(lower == np.inf) or np.any(upper == -np.inf):
        raise OptimizationError("bounds lower must not be +inf and upper must not be -inf")
    bad = np.flatnonzero(lower > upper)
    if bad.size:
        i = int(bad[0])
        raise OptimizationError(
            f"bounds must satisfy lower <= upper, got lower[{i}]={lower[i]} > upper[{i}]={upper[i]}"
        )
    return BoxBounds(lower, upper, np.flatnonzero(np.isfinite(lower)), np.flatnonzero(np.isfinite(upper)))


def box_transform(y: FloatArray, lower: FloatArray, upper: FloatArray, margin: float) -> FloatArray:
    """The point of the box [lower, upper] that search coordinates y stand for, coordinate by coordinate (the
    bound handling of pycma's ``BoundTransform``, written out): with a = margin · (u − l) (0 < margin ≤ 1/2),
    L = l − a, U = u + a and period P = 2 (U − L),

        w = L + ((y − L) mod P), then w ← 2U − w where w > U          (folded into [L, U]; w = y there)
        x = l + (w − L)² / (4a)   for w < l + a
        x = u − (U − w)² / (4a)   for w > u − a
        x = w                     otherwise.

    x is y itself deep inside the box, bends smoothly (slope 1 at l + a, 0 at L) onto the face, and every y maps
    into the box: a search in y needs no box constraints, and a point can sit on a face (or near it) without the
    step distribution being shrunk across it, which is what a box's constraint vectors do. A coordinate with an
    infinite bound is left alone. Shapes: y, lower, upper (n,); returns (n,).
    """
    x = np.array(y, dtype=np.float64)
    span = upper - lower
    ok = np.isfinite(span)
    a = margin * np.where(ok, span, 0.0)
    lo_, hi_ = np.where(ok, lower - a, 0.0), np.where(ok, upper + a, 0.0)
    period = 2.0 * (hi_ - lo_)
    xf = np.where(ok, x, 0.0)
    w = np.where((lo_ <= xf) & (xf <= hi_), xf, lo_ + np.mod(xf - lo_, np.where(ok, period, 1.0)))
    w = np.where(w > hi_, 2.0 * hi_ - w, w)
    a_safe = np.where(ok, a, 1.0)
    w = np.where(w < lower + a, lower + (w - lo_) ** 2 / (4.0 * a_safe), w)
    w = np.where(w > upper - a, upper - (hi_ - w) ** 2 / (4.0 * a_safe), w)
    return np.where(ok, w, x)


def box_transform_inverse(x: FloatArray, lower: FloatArray, upper: FloatArray, margin: float) -> FloatArray:
    """Search coordinates y in [l − a, u + a] with :func:`box_transform` (y) = x, for x in the box (n,)."""
    x = np.asarray(x, dtype=np.float64)
    span = upper - lower
    ok = np.isfinite(span)
    a = margin * np.where(ok, span, 0.0)
    y = np.where(ok & (x < lower + a), lower - a + np.sqrt(np.maximum(4.0 * a * (x - lower), 0.0)), x)
    return np.where(ok & (x > upper - a), upper + a - np.sqrt(np.maximum(4.0 * a * (upper - x), 0.0)), y)


def check_constraint_values(value: Any, m: int | None) -> FloatArray:
    """The user's g(x) as a float array of shape (m,) (``m=None``: any length, first call); else raise."""
    try:
        g = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise OptimizationError(f"constraints must return an array of floats, got {value!r}") from None
    if g.ndim == 0:
        g = g.reshape(1)
    if g.ndim != 1 or (m is not None and g.shape[0] != m):
        expected = f"({m},)" if m is not None else "(m,)"
        raise OptimizationError(
            f"constraints must return an array of shape {expected} (the shape of the first call), "
            f"got shape {g.shape}"
        )
    # a non-finite value is violated: make it +inf so that every later test (g > 0) agrees
    return np.where(np.isfinite(g), g, np.inf)


def positive_violations(g: FloatArray) -> FloatArray:
    """The violation max(g_j, 0) of each constraint (+inf for a non-finite value), same shape as g."""
    return np.where(np.isnan(g), np.inf, np.maximum(g, 0.0))


ConstraintFn = Callable[[FloatArray], ArrayLike]
