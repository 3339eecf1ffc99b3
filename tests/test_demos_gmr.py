"""GMM/GMR reference trajectories recover the generating path of synthetic demonstrations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from softprio import InputError
from softprio.demos import (
    DemonstrationSet,
    GaussianMixtureRegression,
    fit_reference,
    path_at_phase,
    synthesize_demonstrations,
    taught_path,
)

S = np.linspace(0.0, 1.0, 200)
LINE = np.column_stack([0.4 + 0.3 * S, -0.2 + 0.4 * S, 0.5 - 0.1 * S])
ARC = np.column_stack([0.5 + 0.2 * np.cos(np.pi * S), 0.2 * np.sin(np.pi * S), 0.4 + 0.1 * S])
PUSH = np.array([0.0, 0.0, 0.08])  # the teacher pushes the robot 8 cm up mid-way

# GMR with at most 10 components approximates the 0.7 m arc-plus-push curve by blended local linear pieces. The
# Hausdorff error of that approximation, measured on 5 demonstrations without deviation or warp (seeds 0-5), was
# 8.2 mm at zero noise and 5.7-6.5 mm at 0.5 mm noise: the allowance below is that model error, rounded up.
MODEL_ERROR_ARC = 0.009


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance between two sampled curves [m]."""
    d = cdist(a, b)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


@pytest.mark.parametrize("noise", [0.0005, 0.004])
def test_gmr_recovers_straight_path_within_noise(noise: float) -> None:
    """Demonstrations = a line + white noise: the GMR mean lies within one noise std of it, and its covariance
    reports the noise (linear resampling averages neighbouring samples: expected std ~0.82 noise)."""
    n_demos = 5
    ds = synthesize_demonstrations(LINE, n_demos, seed=1, deviation=0.0, noise=noise, warp=0.0)
    ref = fit_reference(ds, n_steps=100)
    truth = path_at_phase(LINE, ref.phase)
    err = np.linalg.norm(ref.mean - truth, axis=1)
    assert err.max() <= noise  # measured: 0.25-0.32 noise
    assert 0.6 * noise <= np.median(ref.std) <= 1.2 * noise
    shifted = truth + 2 * noise  # a wrong reference fails the same check
    assert np.linalg.norm(ref.mean - shifted, axis=1).max() > noise
    assert ref.mean.shape == (100, 3) and ref.cov.shape == (100, 3, 3) and ref.phase.shape == (100,)
    np.testing.assert_allclose(ref.cov, np.swapaxes(ref.cov, 1, 2))
    assert np.all(np.linalg.eigvalsh(ref.cov) > 0)


def test_gmr_recovers_taught_path_not_nominal() -> None:
    """Pushed, smoothly deviating, noisy demonstrations at different speeds: the GMR reference is the taught
    path to within the model error plus three standard errors of the demonstrations' mean."""
    n_demos, deviation, noise = 8, 0.005, 0.0005
    ds = synthesize_demonstrations(ARC, n_demos, seed=2, push=PUSH, deviation=deviation, noise=noise)
    assert len(set(ds.lengths)) == n_demos
    ref = fit_reference(ds, n_steps=100)
    tol = MODEL_ERROR_ARC + 3 * np.hypot(deviation, noise) / np.sqrt(n_demos)
    q = taught_path(ARC, PUSH)
    assert hausdorff(ref.mean, q) <= tol  # measured 5.6 mm (seeds 0-9: 5.2-6.4 mm) against tol 14.3 mm
    assert hausdorff(ref.mean, ARC) > 5 * tol  # 80.9 mm: the nominal path (a wrong reference) fails
    assert 2 <= ref.n_components <= 10
    assert ref.duration == pytest.approx(float(np.mean(ds.durations)))
    # velocity: finite differences of the mean over the reference's times
    np.testing.assert_allclose(ref.velocity[1:-1], (ref.mean[2:] - ref.mean[:-2]) / (2 * np.diff(ref.times)[0]))


def test_gmr_on_dtw_aligned_planar_demos() -> None:
    """align=True runs DTW first; the reference still follows the path (2-D demonstrations work too)."""
    ds = synthesize_demonstrations(ARC[:, :2], 4, seed=5, deviation=0.003, warp=0.3)
    ref = fit_reference(ds, n_steps=80, align=True)
    assert ref.mean.shape == (80, 2) and ref.cov.shape == (80, 2, 2)
    assert hausdorff(ref.mean, ARC[:, :2]) <= MODEL_ERROR_ARC + 3 * 0.003 / 2


def test_fit_reference_seeded_and_accepts_arrays() -> None:
    ds = synthesize_demonstrations(ARC, 3, seed=0)
    a = fit_reference(ds, 60, seed=4)
    b = fit_reference(list(ds), 60, seed=4, n_components=a.n_components)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.cov, b.cov)
    fixed = fit_reference(ds, 60, n_components=3)
    assert fixed.n_components == 3 and fixed.model.bic_.keys() == {3}
    bic = fit_reference(ds, 60).model.bic_
    assert sorted(bic) == list(range(2, 11))  # documented BIC range 2..min(10, n_steps // 5)
    assert sorted(fit_reference(ds, 20).model.bic_) == [2, 3, 4]


def test_estimator_contract_and_errors() -> None:
    from sklearn.base import clone

    est = GaussianMixtureRegression(n_components=2, seed=3)
    assert clone(est).get_params() == est.get_params()
    x = np.linspace(0, 1, 50)
    y = np.column_stack([np.sin(3 * x), x])
    assert est.fit(x, y) is est and est.n_components_ == 2
    assert est.predict(x[:, None]).shape == (50, 2) and est.predict_cov(x[:, None]).shape == (50, 2, 2)
    with pytest.raises(InputError, match="not fitted"):
        GaussianMixtureRegression().predict(x[:, None])
    with pytest.raises(InputError, match=r"unknown parameter 'n_component'"):
        est.set_params(n_component=3)
    with pytest.raises(InputError, match=r"n_steps must be an integer >= 2"):
        fit_reference(DemonstrationSet.from_arrays([ARC, ARC]), n_steps=1)
