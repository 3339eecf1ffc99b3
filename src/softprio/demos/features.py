"""Feature point extraction by k-means and its A-level constraint (thesis §2.3.3).

The thesis clusters the samples of the teaching demonstrations into 10 clusters by k-means and takes the centre of
the cluster "with lowest covariance" as the feature point, which the robot must pass within an acceptance sphere:

    g(p) = min_t ||p(t) - c|| - r <= 0          (A-level constraint, c the centre [m], r the radius [m]).

Choices made here (all arguments of :func:`extract_feature_point`):

* **Samples.** Each demonstration is resampled to ``samples_per_demo`` (default 100) equally spaced phases, so
  every demonstration weighs the same whatever its length or recording rate.
* **k-means.** scikit-learn's :class:`~sklearn.cluster.KMeans`, ``n_clusters`` = 10 (thesis), ``n_init`` = 10,
  ``random_state`` = seed: deterministic.
* **Spread measure.** The spread of cluster k is the RMS distance of its members to its centre,
  sqrt(mean_i ||x_i - c_k||^2) = sqrt(trace Cov_k) [m] -- the "lowest covariance" of the thesis read as the
  smallest total variance. The feature point is the centre of the cluster with the smallest spread.
* **End clusters.** With ``exclude_ends=True`` (default), clusters that contain the first or the last sample of
  any demonstration are not candidates: kinesthetic demonstrations start (and often end) where the robot is put,
  so the start cluster has almost no spread, yet "pass the start" is no constraint worth learning. If every
  cluster contains an end sample, all clusters are candidates.
* **Default radius.** r = max(max_i min_t ||p_i(t) - c||, ``min_radius``): the smallest sphere about c that every
  demonstration enters, so every demonstration satisfies its own constraint (g <= 0) and the radius grows with the
  demonstrations' disagreement at the feature point; ``min_radius`` = 0.001 m keeps the region from collapsing
  when the demonstrations pass through c itself (the thesis used 0.002 m and 0.004 m on a KUKA LWR).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.demos.dataset import DemonstrationSet, as_demonstration_set
from softprio.errors import InputError

FloatArray = NDArray[np.float64]

__all__ = [
    "DEFAULT_MIN_RADIUS",
    "DEFAULT_N_CLUSTERS",
    "FeaturePoint",
    "extract_feature_point",
    "feature_constraint",
]

DEFAULT_N_CLUSTERS = 10
"""Number of k-means clusters (thesis §2.3.3)."""

DEFAULT_MIN_RADIUS = 0.001
"""Smallest default acceptance radius [m]."""

DEFAULT_SAMPLES_PER_DEMO = 100
"""Phase samples per demonstration fed to k-means."""


@dataclass(frozen=True)
class FeaturePoint:
    """A feature point and its spherical acceptance region, the A-level constraint g = min_t ||p(t) - c|| - r.

    Attributes:
        center: c, shape (d,) [m].
        radius: r > 0 [m].
        spread: RMS distance of the chosen cluster's members to c [m].
        cluster_index: index of the chosen cluster among the k-means clusters.
        cluster_centers: all k-means centres, shape (n_clusters, d) [m].
        cluster_spreads: RMS spread of every cluster, shape (n_clusters,) [m].
        n_members: number of samples in the chosen cluster.
    """

    center: FloatArray
    radius: float
    spread: float
    cluster_index: int
    cluster_centers: FloatArray
    cluster_spreads: FloatArray
    n_members: int

    @property
    def dim(self) -> int:
        """Dimension d of the centre."""
        return int(self.center.shape[0])

    def distance(self, trajectory: ArrayLike) -> float:
        """Closest approach min_t ||p(t) - c|| of ``trajectory`` (T, d) [m] to the centre [m]."""
        p = _check_trajectory(trajectory, self.dim)
        return float(np.min(np.linalg.norm(p - self.center, axis=1)))

    def constraint(self, trajectory: ArrayLike) -> float:
        """A-level constraint value g = min_t ||p(t) - c|| - r [m]; satisfied when g <= 0."""
        return self.distance(trajectory) - self.radius

    def is_satisfied(self, trajectory: ArrayLike) -> bool:
        """Whether ``trajectory`` (T, d) enters the acceptance sphere (g <= 0)."""
        return self.constraint(trajectory) <= 0.0


def feature_constraint(trajectory: ArrayLike, feature: FeaturePoint) -> float:
    """A-level constraint g = min_t ||p(t) - c|| - r [m] of ``trajectory`` (T, d) [m]; satisfied when g <= 0."""
    return feature.constraint(trajectory)


def _check_trajectory(trajectory: ArrayLike, dim: int) -> FloatArray:
    p = np.asarray(trajectory, dtype=float)
    if p.ndim != 2 or p.shape[1] != dim or p.shape[0] < 1:
        raise InputError(f"trajectory must have shape (T, {dim}) with T >= 1, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("trajectory must be finite")
    return p


def extract_feature_point(
    demos: DemonstrationSet | Sequence[ArrayLike],
    n_clusters: int = DEFAULT_N_CLUSTERS,
    seed: int = 0,
    radius: float | None = None,
    *,
    min_radius: float = DEFAULT_MIN_RADIUS,
    samples_per_demo: int = DEFAULT_SAMPLES_PER_DEMO,
    exclude_ends: bool = True,
) -> FeaturePoint:
    """Extract the feature point of a demonstration set: the centre of the k-means cluster of lowest spread.

    Args:
        demos: a :class:`DemonstrationSet` or a list of arrays (T_i, d).
        n_clusters: number of k-means clusters (thesis: 10); at most the number of samples.
        seed: k-means seed; equal seeds give identical results.
        radius: acceptance radius [m] > 0; ``None``: max(max_i min_t ||p_i(t) - c||, min_radius).
        min_radius: floor of the default radius [m].
        samples_per_demo: phase samples per demonstration used for clustering (>= 2).
        exclude_ends: skip clusters holding a demonstration's first or last sample (see module docs).

    Returns:
        a :class:`FeaturePoint`.
    """
    from sklearn.cluster import KMeans  # lazy: keeps `import softprio.demos` fast

    ds = as_demonstration_set(demos)
    if radius is not None and not (np.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be a finite number > 0 [m] or None, got {radius!r}")
    if not (np.isfinite(min_radius) and min_radius > 0):
        raise InputError(f"min_radius must be a finite number > 0 [m], got {min_radius!r}")
    stack = ds.resampled(samples_per_demo)  # (n, S, d)
    samples = stack.reshape(-1, ds.dim)
    if isinstance(n_clusters, bool) or int(n_clusters) != n_clusters or not 1 <= n_clusters <= samples.shape[0]:
        raise InputError(f"n_clusters must be an integer in 1..{samples.shape[0]}, got {n_clusters!r}")
    km = KMeans(n_clusters=int(n_clusters), n_init=10, random_state=seed).fit(samples)
    labels = km.labels_
    centers = np.asarray(km.cluster_centers_, dtype=float)
    spreads = np.full(int(n_clusters), np.inf)
    counts = np.bincount(labels, minlength=int(n_clusters))
    for k in range(int(n_clusters)):
        if counts[k] > 0:
            members = samples[labels == k]
            spreads[k] = float(np.sqrt(np.mean(np.sum((members - centers[k]) ** 2, axis=1))))
    candidates = counts > 0
    if exclude_ends:
        end_labels = labels.reshape(len(ds), -1)[:, [0, -1]]
        interior = candidates.copy()
        interior[np.unique(end_labels)] = False
        if interior.any():
            candidates = interior
    best = int(np.argmin(np.where(candidates, spreads, np.inf)))
    center = centers[best].copy()
    if radius is None:
        reach = max(float(np.min(np.linalg.norm(p - center, axis=1))) for p in ds)
        radius = max(reach, float(min_radius))
    return FeaturePoint(
        center=center,
        radius=float(radius),
        spread=float(spreads[best]),
        cluster_index=best,
        cluster_centers=centers,
        cluster_spreads=spreads,
        n_members=int(counts[best]),
    )
