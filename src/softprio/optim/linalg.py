"""Closed-form updates of a Cholesky-type factor A (C = A Aᵀ) and of its inverse A⁻¹.

A is any square factor of the covariance matrix C (not necessarily triangular). All functions are pure: they
return new arrays of shape (n, n) and never modify their arguments.

Rank-one covariance update (Igel, Suttorp & Hansen 2006). For C' = α C + b v vᵀ with α > 0 and w = A⁻¹ v,

    t   = sqrt(1 + b ‖w‖² / α)
    A'  = sqrt(α) A + sqrt(α) (t − 1) / ‖w‖² · v wᵀ
    A'⁻¹ = A⁻¹ / sqrt(α) − (1 − 1/t) / (sqrt(α) ‖w‖²) · w (wᵀ A⁻¹)

(Sherman–Morrison, using wᵀ A⁻¹ v = ‖w‖²; note the factor w (wᵀ A⁻¹), not A⁻¹ w wᵀ). A' is a factor of C'
and is non-singular iff 1 + b ‖w‖² / α > 0. The success update is α = 1 − c⁺, b = c⁺, v = s; the active update
is α = 1 + c⁻, b = −c⁻, v = A z (so w = z).

Constraint update (Arnold & Hansen 2012). A' = A − (β/k) Σ_j v_j w_jᵀ / (w_jᵀ w_j) over the k violated
constraints, w_j = A⁻¹ v_j. For k = 1 it is again rank one and

    A'⁻¹ = A⁻¹ + β / ((1 − β) ‖w‖²) · w (wᵀ A⁻¹),

for k > 1 the inverse is recomputed (O(n³), a few microseconds for n ≤ 50).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["constraint_update", "rank_one_update"]

FloatArray = NDArray[np.float64]


def rank_one_update(
    A: FloatArray, A_inv: FloatArray, alpha: float, b: float, v: FloatArray, w: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Factor and inverse factor of C' = α C + b v vᵀ given A, A⁻¹ (n, n), v (n,) and w = A⁻¹ v (n,).

    Requires α > 0 and 1 + b ‖w‖²/α > 0 (the caller caps b for the active update); ‖w‖ = 0 leaves C scaled.
    """
    sqrt_alpha = float(np.sqrt(alpha))
    w_sq = float(w @ w)
    if w_sq == 0.0:
        return sqrt_alpha * A, A_inv / sqrt_alpha
    t = float(np.sqrt(1.0 + b * w_sq / alpha))
    A_new = sqrt_alpha * A + (sqrt_alpha * (t - 1.0) / w_sq) * np.outer(v, w)
    A_inv_new = A_inv / sqrt_alpha - ((1.0 - 1.0 / t) / (sqrt_alpha * w_sq)) * np.outer(w, w @ A_inv)
    return A_new, A_inv_new


def constraint_update(
    A: FloatArray, A_inv: FloatArray, beta: float | FloatArray, v_violated: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """A' = A − (1/k) Σ_j β_j v_j w_jᵀ/(w_jᵀ w_j) and its inverse, for the k rows v_j of ``v_violated`` (k, n);
    ``beta`` is one β for every row or one per row, shape (k,).

    Each term shrinks the distribution along the constraint vector v_j: A' A⁻¹ v_j = (1 − β) v_j for k = 1.
    """
    k = v_violated.shape[0]
    W = v_violated @ A_inv.T  # rows w_j = A⁻¹ v_j, shape (k, n)
    w_sq = np.einsum("ij,ij->i", W, W)
    if k == 1:
        b = float(np.asarray(beta).reshape(-1)[0])
        v, w, ws = v_violated[0], W[0], float(w_sq[0])
        A_new = A - (b / ws) * np.outer(v, w)
        A_inv_new = A_inv + (b / ((1.0 - b) * ws)) * np.outer(w, w @ A_inv)
        return A_new, A_inv_new
    if np.ndim(beta) == 0:
        A_new = A - (float(beta) / k) * (v_violated.T @ (W / w_sq[:, None]))
    else:
        A_new = A - (1.0 / k) * (v_violated.T @ (W * (np.asarray(beta) / w_sq)[:, None]))
    return A_new, np.asarray(np.linalg.inv(A_new), dtype=np.float64)
