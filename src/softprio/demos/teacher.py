"""A synthetic teacher: demonstrations that deviate from a nominal path the way a person guiding the robot would.

The *taught path* is the nominal path, optionally pushed aside by the teacher (the same way in every
demonstration, like a person pushing the robot around an obstacle):

    q(s) = nominal(s) + push * b(s),   b(s) = (1 + cos(pi (s - s_push) / w_push)) / 2 for |s - s_push| < w_push,
                                       else 0,

with s in [0, 1] the phase along the nominal path (its T samples equally spaced in phase). Demonstration i is

    p_i(t) = q(s_i(t)) + e(s_i(t)) * delta_i(s_i(t)) + n_i(t),

* **speed**: its duration is ``duration / v_i`` with v_i log-uniform in ``speed_range``, sampled every ``dt``
  seconds, so each demonstration has its own length;
* **time warp**: s_i(t) = u + sum_{k=1,2} a_k sin(2 pi k u) / (2 pi k), u = t / duration_i, a_k uniform in
  [-warp, warp], ``warp`` < 0.5 so that s_i is strictly increasing (the person hesitates and hurries);
* **smooth deviation**: per coordinate, delta(s) = sum_{k=1..n_modes} b_k sin(k pi s + phi_k), b_k ~ N(0,
  2 deviation^2 / n_modes), phi_k ~ U(0, 2 pi): standard deviation ``deviation`` [m] per coordinate;
* **envelope** e(s): a smoothstep from 0 at s = 0 to 1 at s = ``ramp`` (every demonstration starts where the robot
  stands), times 1 - exp(-(s - s_b)^2 / (2 w_b^2)) when a ``bottleneck`` phase s_b is given (every demonstration
  passes the taught path's point q(s_b) up to the noise);
* **noise**: white Gaussian, standard deviation ``noise`` [m] per coordinate and sample.

Everything is drawn from ``numpy.random.default_rng(seed)`` in a fixed order: equal seeds give identical sets.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.demos.dataset import DEFAULT_DT, MIN_DEMONSTRATIONS, MIN_SAMPLES, DemonstrationSet
from softprio.demos.phase import path_at_phase
from softprio.errors import InputError
from softprio.seeding import make_rng

FloatArray = NDArray[np.float64]

__all__ = ["push_bump", "synthesize_demonstrations", "taught_path"]


def _check_nominal(nominal: ArrayLike) -> FloatArray:
    q = np.asarray(nominal, dtype=float)
    if q.ndim != 2 or q.shape[1] not in (2, 3) or q.shape[0] < 2:
        raise InputError(f"nominal path must have shape (T, 2) or (T, 3) with T >= 2, got shape {q.shape}")
    if not np.isfinite(q).all():
        raise InputError("nominal path must be finite")
    return q


def push_bump(phase: ArrayLike, push_phase: float = 0.5, push_width: float = 0.25) -> FloatArray:
    """Raised-cosine bump b(s) in [0, 1]: 1 at ``push_phase``, 0 beyond ``push_width`` on either side."""
    s = np.asarray(phase, dtype=float)
    if not push_width > 0:
        raise InputError(f"push_width must be > 0, got {push_width!r}")
    x = np.clip((s - push_phase) / push_width, -1.0, 1.0)
    return np.asarray(0.5 * (1.0 + np.cos(np.pi * x)), dtype=float)


def taught_path(
    nominal: ArrayLike,
    push: ArrayLike | None = None,
    push_phase: float = 0.5,
    push_width: float = 0.25,
) -> FloatArray:
    """The path the synthetic teacher means to show: ``nominal`` (T, d) [m] plus ``push`` (d,) [m] times the
    bump :func:`push_bump` over the phase; ``push=None`` returns the nominal path. Shape (T, d) [m]."""
    q = _check_nominal(nominal)
    if push is None:
        return q.copy()
    v = np.asarray(push, dtype=float)
    if v.shape != (q.shape[1],) or not np.isfinite(v).all():
        raise InputError(f"push must be a finite vector of shape ({q.shape[1]},), got shape {v.shape}")
    s = np.linspace(0.0, 1.0, q.shape[0])
    return q + push_bump(s, push_phase, push_width)[:, None] * v


def _smoothstep(x: FloatArray) -> FloatArray:
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x * x * (3.0 - 2.0 * x), dtype=float)


def synthesize_demonstrations(
    nominal: ArrayLike,
    n_demos: int = 3,
    seed: int = 0,
    *,
    deviation: float = 0.01,
    noise: float = 0.0005,
    speed_range: tuple[float, float] = (0.7, 1.4),
    warp: float = 0.2,
    n_modes: int = 3,
    duration: float | None = None,
    dt: float = DEFAULT_DT,
    ramp: float = 0.1,
    push: ArrayLike | None = None,
    push_phase: float = 0.5,
    push_width: float = 0.25,
    bottleneck: float | None = None,
    bottleneck_width: float = 0.05,
) -> DemonstrationSet:
    """Synthesise ``n_demos`` kinesthetic demonstrations of the taught path (see the module docstring).

    Args:
        nominal: nominal path, shape (T, d), d = 2 or 3 [m], samples equally spaced in phase.
        n_demos: number of demonstrations (>= 2).
        seed: seed of the random generator.
        deviation: standard deviation of each demonstration's smooth deviation per coordinate [m] (default 1 cm).
        noise: standard deviation of the white noise per coordinate and sample [m] (default 0.5 mm).
        speed_range: (slowest, fastest) speed factor relative to the nominal duration (default 0.7..1.4).
        warp: amplitude of the time warp's two harmonics, 0 <= warp < 0.5 (0: constant speed).
        n_modes: number of sinusoidal modes of the smooth deviation (>= 1).
        duration: nominal duration [s]; default (T - 1) * dt.
        dt: sample period [s].
        ramp: phase over which deviations grow from zero at the start, 0 < ramp <= 1.
        push: the teacher's push aside, shape (d,) [m], shared by all demonstrations; ``None``: no push.
        push_phase, push_width: centre and half-width of the push in phase.
        bottleneck: phase s_b in [0, 1] at which all demonstrations pinch onto the taught path; ``None``: none.
        bottleneck_width: phase width w_b of the pinch.

    Returns:
        a :class:`DemonstrationSet` with ids ``"0"``, ``"1"``, ...; times start at 0 [s].
    """
    q = taught_path(nominal, push, push_phase, push_width)
    d = q.shape[1]
    if isinstance(n_demos, bool) or int(n_demos) != n_demos or n_demos < MIN_DEMONSTRATIONS:
        raise InputError(f"n_demos must be an integer >= {MIN_DEMONSTRATIONS}, got {n_demos!r}")
    lo, hi = (float(v) for v in speed_range)
    if not 0 < lo <= hi:
        raise InputError(f"speed_range must be (slowest, fastest) with 0 < slowest <= fastest, got {speed_range}")
    if not 0 <= warp < 0.5:
        raise InputError(f"warp must be in [0, 0.5), got {warp!r}")
    if deviation < 0 or noise < 0:
        raise InputError(f"deviation and noise must be >= 0 [m], got {deviation!r}, {noise!r}")
    if isinstance(n_modes, bool) or int(n_modes) != n_modes or n_modes < 1:
        raise InputError(f"n_modes must be an integer >= 1, got {n_modes!r}")
    if not (dt > 0 and 0 < ramp <= 1 and bottleneck_width > 0):
        raise InputError("dt, ramp and bottleneck_width must be > 0 (ramp <= 1)")
    if bottleneck is not None and not 0 <= bottleneck <= 1:
        raise InputError(f"bottleneck must be a phase in [0, 1] or None, got {bottleneck!r}")
    nominal_duration = (q.shape[0] - 1) * dt if duration is None else float(duration)
    if not nominal_duration > 0:
        raise InputError(f"duration must be > 0 [s], got {duration!r}")

    rng = make_rng(seed)
    modes = np.arange(1, int(n_modes) + 1)
    arrays, times = [], []
    for _ in range(int(n_demos)):
        speed = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        warp_coef = rng.uniform(-warp, warp, size=2)
        amp = rng.normal(0.0, deviation * np.sqrt(2.0 / n_modes), size=(int(n_modes), d))
        phi = rng.uniform(0.0, 2.0 * np.pi, size=(int(n_modes), d))
        n_samples = max(MIN_SAMPLES, round(nominal_duration / speed / dt) + 1)
        t = dt * np.arange(n_samples, dtype=float)
        u = t / t[-1]
        harmonics = np.array([1.0, 2.0])
        s = u + np.sin(2.0 * np.pi * np.outer(u, harmonics)) @ (warp_coef / (2.0 * np.pi * harmonics))
        s = np.clip(s, 0.0, 1.0)
        s[0], s[-1] = 0.0, 1.0
        envelope = _smoothstep(s / ramp)
        if bottleneck is not None:
            envelope = envelope * (1.0 - np.exp(-((s - bottleneck) ** 2) / (2.0 * bottleneck_width**2)))
        waves = np.sin(np.pi * s[:, None, None] * modes[None, :, None] + phi[None])  # (T_i, n_modes, d)
        delta = (waves * amp[None]).sum(axis=1)
        p = path_at_phase(q, s) + envelope[:, None] * delta + rng.normal(0.0, noise, size=(n_samples, d))
        arrays.append(p)
        times.append(t)
    return DemonstrationSet.from_arrays(arrays, times)
