"""Phase normalisation, resampling and DTW."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softprio import InputError
from softprio.demos import DemonstrationSet, align_to_reference, dtw_path, phase_of, resample


def _curve(s: np.ndarray) -> np.ndarray:
    return np.column_stack([np.cos(2.0 * s), np.sin(3.0 * s), s**2])


def test_phase_and_resample_basics() -> None:
    np.testing.assert_array_equal(phase_of([2.0, 3.0, 6.0]), [0.0, 0.25, 1.0])
    p = np.column_stack([np.arange(5.0), 2 * np.arange(5.0)])
    np.testing.assert_allclose(resample(p, None, 9)[:, 0], np.linspace(0, 4, 9))
    with pytest.raises(InputError, match=r"strictly increasing"):
        phase_of([0.0, 1.0, 1.0])
    with pytest.raises(InputError, match=r"n_steps must be an integer >= 2"):
        resample(p, None, 1)


def test_dtw_identity_and_brute_force_small() -> None:
    """DTW of a sequence with itself is the diagonal; on tiny inputs the cost equals a brute-force optimum."""
    a = _curve(np.linspace(0, 1, 12))
    w = dtw_path(a, a)
    np.testing.assert_array_equal(w.index_a, np.arange(12))
    np.testing.assert_array_equal(w.index_b, np.arange(12))
    assert w.cost == 0.0

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(5, 2)), rng.normal(size=(4, 2))
    c = np.linalg.norm(x[:, None] - y[None], axis=2)

    def best(i: int, j: int) -> float:  # recursive definition of the DTW cost
        if i == 0 and j == 0:
            return float(c[0, 0])
        options = []
        if i > 0 and j > 0:
            options.append(best(i - 1, j - 1))
        if i > 0:
            options.append(best(i - 1, j))
        if j > 0:
            options.append(best(i, j - 1))
        return float(c[i, j]) + min(options)

    w = dtw_path(x, y)
    assert w.cost == pytest.approx(best(4, 3), rel=1e-12)
    assert w.cost == pytest.approx(float(c[w.index_a, w.index_b].sum()), rel=1e-12)
    steps = np.column_stack([np.diff(w.index_a), np.diff(w.index_b)])
    assert set(map(tuple, steps)) <= {(1, 1), (1, 0), (0, 1)}


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 30), m=st.integers(1, 30), seed=st.integers(0, 2**16))
def test_dtw_path_is_monotone_and_complete(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    w = dtw_path(rng.normal(size=(n, 3)), rng.normal(size=(m, 3)))
    assert (w.index_a[0], w.index_b[0], w.index_a[-1], w.index_b[-1]) == (0, 0, n - 1, m - 1)
    assert np.all(np.diff(w.index_a) >= 0) and np.all(np.diff(w.index_b) >= 0)
    assert np.all(np.diff(w.index_a) + np.diff(w.index_b) >= 1)


def test_dtw_aligns_time_warped_copy() -> None:
    """A copy of a path taught with a hesitation (strong time warp) is brought back onto the original's timing."""
    n = 200
    u = np.linspace(0.0, 1.0, n)
    warped = u + 0.35 * np.sin(2 * np.pi * u) / (2 * np.pi)  # monotone warp, s(0)=0, s(1)=1
    reference, copy = _curve(u), _curve(warped)
    spacing = float(np.max(np.linalg.norm(np.diff(reference, axis=0), axis=1)))
    before = float(np.max(np.linalg.norm(copy - reference, axis=1)))
    after = float(np.max(np.linalg.norm(align_to_reference(copy, reference) - reference, axis=1)))
    assert before > 5 * spacing
    assert after <= spacing  # aligned to within one sample spacing
    ds = DemonstrationSet.from_arrays([reference, copy])
    aligned = ds.aligned(n, reference=0)
    np.testing.assert_allclose(aligned[0], reference, atol=1e-15)  # resampling round-off only
    assert float(np.max(np.linalg.norm(aligned[1] - reference, axis=1))) <= spacing
