"""Phase normalisation, resampling and dynamic time warping of demonstrations.

A demonstration is a sampled path p(t), shape (T, d) [m], with strictly increasing times t, shape (T,) [s]. Its
*phase* is the normalised time

    s(t) = (t - t_0) / (t_{T-1} - t_0)  in [0, 1],

so demonstrations taught at different overall speeds (durations) line up at equal phase. Local speed changes inside a
demonstration (hesitating, then hurrying) are not removed by phase normalisation; dynamic time warping (DTW) does
that, by matching each sample of a demonstration to the most similar samples of a reference demonstration under a
monotone warping path.

scipy, numpy and scikit-learn have no DTW, so :func:`dtw_path` is the classic dynamic programme, written here. Each
row of the cost table is computed with vectorised numpy (a running-minimum formulation), so a 500 x 500 problem
takes milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.errors import InputError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

__all__ = [
    "WarpingPath",
    "align_to_reference",
    "dtw_path",
    "path_at_phase",
    "phase_grid",
    "phase_of",
    "resample",
]


def phase_grid(n_steps: int) -> FloatArray:
    """Uniform phase grid: ``n_steps`` values from 0 to 1 inclusive, shape (n_steps,)."""
    n = _check_n_steps(n_steps)
    return np.linspace(0.0, 1.0, n)


def phase_of(times: ArrayLike) -> FloatArray:
    """Phase s = (t - t_0) / (t_last - t_0) of strictly increasing times ``times`` (T,) [s]; returns (T,) in [0, 1]."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"times must have shape (T,) with T >= 2, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or not np.all(np.diff(t) > 0):
        raise InputError("times must be finite and strictly increasing")
    s = (t - t[0]) / (t[-1] - t[0])
    s[-1] = 1.0  # exact end point despite round-off
    return s


def resample(positions: ArrayLike, times: ArrayLike | None, n_steps: int) -> FloatArray:
    """Resample a demonstration onto a uniform phase grid by linear interpolation.

    Args:
        positions: samples p_k, shape (T, d) [m].
        times: sample times t_k, shape (T,) [s], strictly increasing; ``None`` means equally spaced samples.
        n_steps: number of output samples (>= 2).

    Returns:
        p(s_j) at s_j = j / (n_steps - 1), shape (n_steps, d) [m]. The first and last samples are kept exactly.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[0] < 2:
        raise InputError(f"positions must have shape (T, d) with T >= 2, got shape {p.shape}")
    s = phase_of(times) if times is not None else np.linspace(0.0, 1.0, p.shape[0])
    if s.shape[0] != p.shape[0]:
        raise InputError(f"times has {s.shape[0]} entries but positions has {p.shape[0]} samples")
    grid = phase_grid(n_steps)
    return np.column_stack([np.interp(grid, s, p[:, k]) for k in range(p.shape[1])])


def path_at_phase(path: ArrayLike, phase: ArrayLike) -> FloatArray:
    """Evaluate a phase-uniform path (samples at s = 0, 1/(T-1), ..., 1), shape (T, d), at phases ``phase``.

    Linear interpolation; ``phase`` is a scalar or an array of shape (m,); returns (d,) or (m, d).
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[0] < 2:
        raise InputError(f"path must have shape (T, d) with T >= 2, got shape {p.shape}")
    s = np.asarray(phase, dtype=float)
    grid = np.linspace(0.0, 1.0, p.shape[0])
    out = np.stack([np.interp(s, grid, p[:, k]) for k in range(p.shape[1])], axis=-1)
    return np.asarray(out, dtype=float)


@dataclass(frozen=True)
class WarpingPath:
    """An optimal DTW alignment between sequences a (N, d) and b (M, d).

    Attributes:
        index_a: indices into a along the path, shape (L,), non-decreasing, from 0 to N-1.
        index_b: indices into b along the path, shape (L,), non-decreasing, from 0 to M-1.
        cost: total cost, the sum of Euclidean distances ||a[index_a[l]] - b[index_b[l]]|| along the path [m].
    """

    index_a: IntArray
    index_b: IntArray
    cost: float


def dtw_path(a: ArrayLike, b: ArrayLike) -> WarpingPath:
    """Dynamic time warping of sequence ``a`` (N, d) onto ``b`` (M, d) with Euclidean local cost.

    The accumulated cost table is
        D[i, j] = c[i, j] + min(D[i-1, j-1], D[i-1, j], D[i, j-1]),   c[i, j] = ||a_i - b_j||,
    with D[0, 0] = c[0, 0]; steps (1, 1), (1, 0) and (0, 1); both end points matched. Row i is computed at once: with
    m_j = c[i, j] + min(D[i-1, j-1], D[i-1, j]) and C_j = sum_{l <= j} c[i, l], D[i, j] = C_j + min_{k <= j}(m_k - C_k).

    Returns:
        the optimal :class:`WarpingPath`. Time O(N M), memory O(N M).
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1] or x.shape[0] < 1 or y.shape[0] < 1:
        raise InputError(f"dtw_path needs arrays (N, d) and (M, d) with the same d, got {x.shape} and {y.shape}")
    from scipy.spatial.distance import cdist  # lazy: keeps `import softprio.demos` fast

    n, m = x.shape[0], y.shape[0]
    cost = cdist(x, y)
    acc = np.empty((n, m))
    acc[0] = np.cumsum(cost[0])
    for i in range(1, n):
        prev = acc[i - 1]
        diag = np.concatenate(([np.inf], prev[:-1]))
        step = cost[i] + np.minimum(prev, diag)
        csum = np.cumsum(cost[i])
        acc[i] = csum + np.minimum.accumulate(step - csum)
    # Backtrack from (n-1, m-1) to (0, 0).
    i, j = n - 1, m - 1
    ia, ib = [i], [j]
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            candidates = (acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1])
            move = int(np.argmin(candidates))
            if move == 0:
                i, j = i - 1, j - 1
            elif move == 1:
                i -= 1
            else:
                j -= 1
        ia.append(i)
        ib.append(j)
    return WarpingPath(
        index_a=np.asarray(ia[::-1], dtype=np.intp),
        index_b=np.asarray(ib[::-1], dtype=np.intp),
        cost=float(acc[-1, -1]),
    )


def align_to_reference(sequence: ArrayLike, reference: ArrayLike) -> FloatArray:
    """Warp ``sequence`` (N, d) onto the time axis of ``reference`` (M, d) by DTW.

    Sample j of the result is the mean of the samples of ``sequence`` that the optimal warping path matches to
    sample j of ``reference``; the result has shape (M, d) [m] and follows the reference's timing.
    """
    seq = np.asarray(sequence, dtype=float)
    ref = np.asarray(reference, dtype=float)
    warp = dtw_path(seq, ref)
    m = ref.shape[0]
    sums = np.zeros((m, seq.shape[1]))
    np.add.at(sums, warp.index_b, seq[warp.index_a])
    counts = np.bincount(warp.index_b, minlength=m).astype(float)
    return np.asarray(sums / counts[:, None], dtype=float)


def _check_n_steps(n_steps: int) -> int:
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 2:
        raise InputError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    return int(n_steps)
