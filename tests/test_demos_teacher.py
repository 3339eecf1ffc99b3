"""The synthetic teacher: reproducible, different lengths and speeds, smooth deviations, bottleneck."""

from __future__ import annotations

import numpy as np
import pytest

from softprio import InputError
from softprio.demos import DEFAULT_DT, path_at_phase, push_bump, synthesize_demonstrations, taught_path

S = np.linspace(0.0, 1.0, 150)
NOMINAL = np.column_stack([0.5 + 0.2 * np.cos(np.pi * S), 0.2 * np.sin(np.pi * S), 0.4 + 0.1 * S])


def test_seeded_teacher_is_reproducible_bit_for_bit() -> None:
    a = synthesize_demonstrations(NOMINAL, 4, seed=7)
    b = synthesize_demonstrations(NOMINAL, 4, seed=7)
    c = synthesize_demonstrations(NOMINAL, 4, seed=8)
    assert a == b
    assert a != c


def test_lengths_speeds_and_start() -> None:
    ds = synthesize_demonstrations(NOMINAL, 6, seed=2, speed_range=(0.5, 2.0))
    assert len(set(ds.lengths)) == 6  # every demonstration its own length
    nominal_duration = (NOMINAL.shape[0] - 1) * DEFAULT_DT
    assert np.all(ds.durations >= nominal_duration / 2.0 - DEFAULT_DT)
    assert np.all(ds.durations <= nominal_duration / 0.5 + DEFAULT_DT)
    for p, t in zip(ds, ds.times, strict=True):
        np.testing.assert_allclose(np.diff(t), DEFAULT_DT)
        assert np.linalg.norm(p[0] - NOMINAL[0]) < 5 * 0.0005 * np.sqrt(3)  # starts where the robot stands


def test_deviation_level_and_smoothness() -> None:
    """Without noise and warp, the deviation has the documented size and is smooth (small second differences)."""
    ds = synthesize_demonstrations(NOMINAL, 40, seed=0, deviation=0.01, noise=0.0, warp=0.0, speed_range=(1, 1))
    dev = ds.resampled(150) - NOMINAL[None]
    std = dev[:, 30:].std(axis=0).mean()  # away from the start ramp
    assert 0.007 < std < 0.013
    second = np.abs(np.diff(dev, n=2, axis=1)).max()
    assert second < 0.05 * np.abs(dev).max()  # white noise of that size would give a ratio above 1


def test_push_bottleneck_and_taught_path() -> None:
    push = np.array([0.0, 0.05, 0.0])
    q = taught_path(NOMINAL, push, push_phase=0.5, push_width=0.25)
    np.testing.assert_allclose(q[75] - NOMINAL[75], push, atol=1e-4)
    np.testing.assert_array_equal(q[:20], NOMINAL[:20])  # bump is compact
    assert push_bump(np.array([0.5]))[0] == 1.0
    ds = synthesize_demonstrations(NOMINAL, 5, seed=4, push=push, bottleneck=0.4, bottleneck_width=0.03)
    point = path_at_phase(q, 0.4)
    for p in ds:
        assert np.min(np.linalg.norm(p - point, axis=1)) < 0.003  # every demonstration passes close


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_demos": 1}, r"n_demos must be an integer >= 2"),
        ({"warp": 0.6}, r"warp must be in \[0, 0\.5\)"),
        ({"speed_range": (2.0, 1.0)}, r"speed_range"),
        ({"bottleneck": 1.5}, r"bottleneck must be a phase"),
        ({"push": [1.0, 2.0]}, r"push must be a finite vector of shape \(3,\)"),
    ],
)
def test_teacher_rejects_bad_options(kwargs: dict, match: str) -> None:
    with pytest.raises(InputError, match=match):
        synthesize_demonstrations(NOMINAL, **{"n_demos": 3, **kwargs})
    with pytest.raises(InputError, match=r"nominal path must have shape"):
        synthesize_demonstrations(np.zeros((10, 4)))
