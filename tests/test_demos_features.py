"""k-means feature points: on demonstrations with a known bottleneck the feature point lands there."""

from __future__ import annotations

import numpy as np
import pytest

from softprio import InputError
from softprio.demos import (
    DEFAULT_MIN_RADIUS,
    DemonstrationSet,
    agreement_radius,
    extract_feature_point,
    feature_constraint,
    synthesize_demonstrations,
    taught_path,
)

S = np.linspace(0.0, 1.0, 200)
ARC = np.column_stack([0.5 + 0.2 * np.cos(np.pi * S), 0.2 * np.sin(np.pi * S), 0.4 + 0.1 * S])
PUSH = np.array([0.0, 0.0, 0.08])
NOISE = 0.0005
WIDTH = 0.05


def _closest_on_path(path: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(distance [m], phase) of the point of a phase-uniform path closest to ``point`` (path densified 25x)."""
    s = np.linspace(0.0, 1.0, 25 * path.shape[0])
    dense = np.column_stack([np.interp(s, np.linspace(0, 1, path.shape[0]), path[:, k]) for k in range(3)])
    d = np.linalg.norm(dense - point, axis=1)
    return float(d.min()), float(s[np.argmin(d)])


@pytest.mark.parametrize(("bottleneck", "seed"), [(0.3, 0), (0.45, 1), (0.6, 2), (0.75, 3), (0.6, 11)])
def test_feature_point_lands_on_bottleneck(bottleneck: float, seed: int) -> None:
    """Three demonstrations (as in the thesis) pinched onto the taught path at phase s_b: the feature point lies
    on the taught path within 4 noise std and within the pinch width of s_b; all demonstrations satisfy g <= 0."""
    ds = synthesize_demonstrations(ARC, 3, seed, push=PUSH, noise=NOISE, bottleneck=bottleneck, bottleneck_width=WIDTH)
    fp = extract_feature_point(ds)
    cross, phase = _closest_on_path(taught_path(ARC, PUSH), fp.center)
    assert cross <= 4 * NOISE  # measured <= 1.5 mm over 80 runs (s_b in 0.3, 0.45, 0.6, 0.75 x seeds 0-19)
    assert abs(phase - bottleneck) <= WIDTH  # measured <= 0.046 over the same 80 runs
    assert all(feature_constraint(p, fp) <= 0.0 for p in ds)
    assert fp.radius == max(float(agreement_radius(fp.center, ds)), DEFAULT_MIN_RADIUS)
    assert fp.candidates.sum() <= 8  # the start and end clusters were excluded
    assert fp.center.shape == (3,) and fp.cluster_centers.shape == (10, 3)


def test_thesis_literal_rms_measure_misses_bottleneck() -> None:
    """The RMS size of a cluster is dominated by its extent along the path: it does not find the bottleneck
    that the agreement measure finds (documented reason for the default)."""
    ds = synthesize_demonstrations(ARC, 3, 0, push=PUSH, noise=NOISE, bottleneck=0.3, bottleneck_width=WIDTH)
    rms = extract_feature_point(ds, spread="rms")
    _, phase = _closest_on_path(taught_path(ARC, PUSH), rms.center)
    assert abs(phase - 0.3) > WIDTH
    np.testing.assert_array_equal(rms.center, rms.cluster_centers[rms.cluster_index])
    assert all(rms.constraint(p) <= 0 for p in ds)  # default radius still admits every demonstration


def test_constraint_value_and_radius_options() -> None:
    ds = synthesize_demonstrations(ARC, 3, 4, bottleneck=0.5, bottleneck_width=WIDTH)
    fp = extract_feature_point(ds, radius=0.004)
    assert fp.radius == 0.004
    c = fp.center
    traj = c + np.array([[0.01, 0, 0], [0.0, 0.003, 0], [0.02, 0.02, 0]])
    assert fp.constraint(traj) == pytest.approx(0.003 - 0.004)
    assert fp.is_satisfied(traj)
    assert feature_constraint(traj[[0, 2]], fp) == pytest.approx(0.01 - 0.004)
    a, b = extract_feature_point(ds, seed=5), extract_feature_point(list(ds), seed=5)
    np.testing.assert_array_equal(a.center, b.center)
    assert a.radius == b.radius


def test_planar_feature_point_and_errors() -> None:
    ds = synthesize_demonstrations(ARC[:, :2], 3, 0, bottleneck=0.5, bottleneck_width=WIDTH)
    fp = extract_feature_point(ds, n_clusters=6)
    assert fp.center.shape == (2,) and fp.cluster_centers.shape == (6, 2)
    with pytest.raises(InputError, match=r"trajectory must have shape \(T, 2\)"):
        fp.constraint(np.zeros((5, 3)))
    with pytest.raises(InputError, match=r"unknown spread measure 'agreemnt'.*did you mean 'agreement'"):
        extract_feature_point(ds, spread="agreemnt")  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"radius must be a finite number > 0"):
        extract_feature_point(ds, radius=-1.0)
    with pytest.raises(InputError, match=r"n_clusters must be an integer in \[1, 300\]"):
        extract_feature_point(ds, n_clusters=500)
    tiny = DemonstrationSet.from_arrays([ARC[:5, :2], ARC[:5, :2] + 0.001])
    assert extract_feature_point(tiny, n_clusters=2).radius >= DEFAULT_MIN_RADIUS
