"""Compiled forward kinematics of one chain over many configurations (recorded joint trajectories → points).

:func:`chain_positions` is the numba twin of :meth:`SerialChain.poses` (positions only), tested against it; it runs
the chain product T = F_0 · M_1 · F_1 · … · M_k · F_k per sample on a 3×4 running transform, with no temporaries.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True, nogil=True, error_model="numpy")
def _chain_positions(q, fixed, offsets, prismatic, multipliers, out):  # pragma: no cover - compiled
    n_samples = q.shape[0]
    k = offsets.shape[0]
    t = np.empty((3, 4))
    for m in range(n_samples):
        for r in range(3):
            for c in range(4):
                t[r, c] = fixed[0, r, c]
        for i in range(k):
            value = multipliers[i] * q[m, i] + offsets[i]
            if prismatic[i]:
                for r in range(3):
                    t[r, 3] += value * t[r, 2]
                cz = 1.0
                sz = 0.0
            else:
                cz = np.cos(value)
                sz = np.sin(value)
            f = fixed[i + 1]
            for r in range(3):
                a0 = t[r, 0]
                a1 = t[r, 1]
                t0 = cz * a0 + sz * a1
                t1 = cz * a1 - sz * a0
                t2 = t[r, 2]
                t3 = t[r, 3]
                t[r, 0] = t0 * f[0, 0] + t1 * f[1, 0] + t2 * f[2, 0]
                t[r, 1] = t0 * f[0, 1] + t1 * f[1, 1] + t2 * f[2, 1]
                t[r, 2] = t0 * f[0, 2] + t1 * f[1, 2] + t2 * f[2, 2]
                t[r, 3] = t0 * f[0, 3] + t1 * f[1, 3] + t2 * f[2, 3] + t3
        out[m, 0] = t[0, 3]
        out[m, 1] = t[1, 3]
        out[m, 2] = t[2, 3]


def chain_positions(q_chain: Array, fixed: Array, offsets: Array, prismatic: NDArray[np.bool_],
                    multipliers: Array) -> Array:
    """Point positions (N, 3) [m] of a chain (fixed transforms (k+1, 4, 4), offsets, prismatic flags and
    multipliers (k,)) at the chain joint values ``q_chain`` (N, k) [rad, m]."""
    q = np.ascontiguousarray(q_chain, dtype=float)
    out = np.empty((q.shape[0], 3))
    _chain_positions(q, np.ascontiguousarray(fixed), np.ascontiguousarray(offsets), np.ascontiguousarray(prismatic),
                     np.ascontiguousarray(multipliers, dtype=float), out)
    return out
