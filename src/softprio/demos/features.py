"""Feature point extraction by k-means and its A-level constraint (thesis §2.3.3).

The thesis clusters the samples of the teaching demonstrations into 10 clusters by k-means and takes the centre of
the cluster "with lowest covariance" as the feature point, which the robot must then pass within an acceptance
sphere:

    g(p) = min_t ||p(t) - c|| - r <= 0          (A-level constraint; c the centre [m], r the radius [m]).

Here d_i(x) = min_t ||p_i(t) - x|| is the closest approach of demonstration i to a point x (over its recorded
samples) and R(x) = max_i d_i(x) the radius a sphere about x needs for *every* demonstration to enter it.
Choices made (all are arguments of :func:`extract_feature_point`):

* **Samples.** Each demonstration is resampled to ``samples_per_demo`` (default 100) equally spaced phases, so
  every demonstration weighs the same whatever its length or recording rate.
* **k-means.** scikit-learn's :class:`~sklearn.cluster.KMeans`, ``n_clusters`` = 10 (thesis), ``n_init`` = 10,
  ``random_state`` = seed: deterministic.
* **Spread measure** (``spread``):

  - ``"agreement"`` (default): the spread of cluster k is min over its member samples x of R(x), the radius of
    the smallest sphere centred in the cluster that every demonstration enters -- how far the demonstrations
    disagree there. The feature point is the minimising x, polished by Nelder-Mead on R while it stays in the
    cluster. The cluster's RMS size, the literal reading below, is dominated by its extent *along* the path
    (about path length / (n_clusters sqrt 12)) and barely sees whether the demonstrations agree: on synthetic
    demonstrations with a known bottleneck it picked a cluster at random, this measure picks the bottleneck.
  - ``"rms"``: the thesis read literally: RMS distance of the members to the k-means centre,
    sqrt(mean ||x - c_k||^2) = sqrt(trace Cov_k) [m]; the feature point is that centre.

* **End clusters.** With ``exclude_ends=True`` (default), clusters that contain the first or the last sample of
  any demonstration are not candidates: kinesthetic demonstrations start (and often end) where the robot is put,
  so the start cluster always looks like perfect agreement, yet "pass the start" is no constraint worth learning.
  If every cluster contains an end sample, all clusters are candidates.
* **Default radius.** r = max(R(c), ``min_radius``): the smallest sphere about c that every demonstration enters,
  so each demonstration satisfies the constraint it taught (g <= 0) and the radius grows with the demonstrations'
  disagreement at the feature point; ``min_radius`` = 0.001 m keeps the region from collapsing when the
  demonstrations pass through c itself (the thesis used 0.002 m and 0.004 m on a KUKA LWR).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_int
from softprio.demos.dataset import DemonstrationSet, as_demonstration_set
from softprio.errors import InputError
from softprio.seeding import check_seed

FloatArray = NDArray[np.float64]
SpreadMeasure = Literal["agreement", "rms"]

__all__ = [
    "DEFAULT_MIN_RADIUS",
    "DEFAULT_N_CLUSTERS",
    "DEFAULT_SAMPLES_PER_DEMO",
    "FeaturePoint",
    "agreement_radius",
    "extract_feature_point",
    "feature_constraint",
]

DEFAULT_N_CLUSTERS = 10
"""Number of k-means clusters (thesis §2.3.3)."""

DEFAULT_MIN_RADIUS = 0.001
"""Smallest default acceptance radius [m]."""

DEFAULT_SAMPLES_PER_DEMO = 100
"""Phase samples per demonstration fed to k-means."""

_SPREADS = ("agreement", "rms")


@dataclass(frozen=True, eq=False)
class FeaturePoint:
    """A feature point and its spherical acceptance region, the A-level constraint g = min_t ||p(t) - c|| - r.

    Attributes:
        center: c, shape (d,) [m].
        radius: r > 0 [m].
        spread: spread of the chosen cluster under ``spread_measure`` [m].
        spread_measure: ``"agreement"`` or ``"rms"`` (see the module docs).
        cluster_index: index of the chosen cluster among the k-means clusters.
        cluster_centers: all k-means centres, shape (n_clusters, d) [m].
        cluster_spreads: spread of every cluster under ``spread_measure``, shape (n_clusters,) [m] (inf: empty).
        candidates: which clusters could be chosen (not excluded as end clusters), shape (n_clusters,) bool.
        n_members: number of samples in the chosen cluster.
    """

    center: FloatArray
    radius: float
    spread: float
    spread_measure: str
    cluster_index: int
    cluster_centers: FloatArray
    cluster_spreads: FloatArray
    candidates: NDArray[np.bool_]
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


def agreement_radius(points: ArrayLike, demos: DemonstrationSet | Sequence[ArrayLike]) -> FloatArray:
    """R(x) = max_i min_t ||p_i(t) - x||: radius about each point x that every demonstration enters [m].

    Args:
        points: shape (m, d) or (d,) [m].
        demos: the demonstrations (their recorded samples are used).

    Returns:
        shape (m,) (or a 0-d array for a single point) [m].
    """
    from scipy.spatial.distance import cdist  # lazy: keeps `import softprio.demos` fast

    ds = as_demonstration_set(demos)
    x = np.asarray(points, dtype=float)
    single = x.ndim == 1
    x2 = np.atleast_2d(x)
    if x2.ndim != 2 or x2.shape[1] != ds.dim:
        raise InputError(f"points must have shape (m, {ds.dim}), got shape {x.shape}")
    r = np.max(np.stack([cdist(x2, p).min(axis=1) for p in ds]), axis=0)
    return np.asarray(r[0] if single else r, dtype=float)


def extract_feature_point(
    demos: DemonstrationSet | Sequence[ArrayLike],
    n_clusters: int = DEFAULT_N_CLUSTERS,
    seed: int = 0,
    radius: float | None = None,
    *,
    spread: SpreadMeasure = "agreement",
    min_radius: float = DEFAULT_MIN_RADIUS,
    samples_per_demo: int = DEFAULT_SAMPLES_PER_DEMO,
    exclude_ends: bool = True,
) -> FeaturePoint:
    """Extract the feature point of a demonstration set from the k-means cluster of lowest spread.

    Args:
        demos: a :class:`DemonstrationSet` or a list of arrays (T_i, d).
        n_clusters: number of k-means clusters (thesis: 10); at most the number of samples.
        seed: k-means seed; equal seeds give identical results.
        radius: acceptance radius [m] > 0; ``None``: max(R(c), min_radius) (see module docs).
        spread: ``"agreement"`` (default) or ``"rms"`` (thesis literal), see module docs.
        min_radius: floor of the default radius [m].
        samples_per_demo: phase samples per demonstration used for clustering (>= 2).
        exclude_ends: skip clusters holding a demonstration's first or last sample (see module docs).

    Returns:
        a :class:`FeaturePoint`.
    """
    from sklearn.cluster import KMeans  # lazy: keeps `import softprio.demos` fast

    ds = as_demonstration_set(demos)
    if spread not in _SPREADS:
        close = difflib.get_close_matches(str(spread), _SPREADS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise InputError(f"unknown spread measure {spread!r} (expected one of {', '.join(_SPREADS)}){hint}")
    if radius is not None and not (np.isfinite(radius) and radius > 0):
        raise InputError(f"radius must be a finite number > 0 [m] or None, got {radius!r}")
    if not (np.isfinite(min_radius) and min_radius > 0):
        raise InputError(f"min_radius must be a finite number > 0 [m], got {min_radius!r}")
    samples = ds.resampled(samples_per_demo).reshape(-1, ds.dim)
    k_total = as_int(n_clusters, "n_clusters", low=1, high=samples.shape[0])
    km = KMeans(n_clusters=k_total, n_init=10, random_state=check_seed(seed)).fit(samples)
    labels = np.asarray(km.labels_)
    centers = np.asarray(km.cluster_centers_, dtype=float)
    counts = np.bincount(labels, minlength=k_total)

    candidates = counts > 0
    if exclude_ends:
        interior = candidates.copy()
        interior[np.unique(labels.reshape(len(ds), -1)[:, [0, -1]])] = False
        if interior.any():
            candidates = interior

    spreads = np.full(k_total, np.inf)
    best_points = centers.copy()
    if spread == "rms":
        for k in np.flatnonzero(counts):
            members = samples[labels == k]
            spreads[k] = float(np.sqrt(np.mean(np.sum((members - centers[k]) ** 2, axis=1))))
    else:
        reach = agreement_radius(samples, ds)
        for k in np.flatnonzero(counts):
            in_k = np.flatnonzero(labels == k)
            j = in_k[int(np.argmin(reach[in_k]))]
            spreads[k], best_points[k] = float(reach[j]), samples[j]
    best = int(np.argmin(np.where(candidates, spreads, np.inf)))
    center = best_points[best].copy()
    if spread == "agreement":
        center = _polish(center, ds, km, best)
        spreads[best] = min(spreads[best], float(agreement_radius(center, ds)))
    if radius is None:
        radius = max(float(agreement_radius(center, ds)), float(min_radius))
    return FeaturePoint(
        center=center,
        radius=float(radius),
        spread=float(spreads[best]),
        spread_measure=str(spread),
        cluster_index=best,
        cluster_centers=centers,
        cluster_spreads=spreads,
        candidates=candidates,
        n_members=int(counts[best]),
    )


def _polish(start: FloatArray, ds: DemonstrationSet, km: object, cluster: int) -> FloatArray:
    """Minimise R(x) by Nelder-Mead from ``start``; keep the result only if it is better and stays in ``cluster``."""
    from scipy.optimize import minimize

    def objective(x: FloatArray) -> float:
        return float(agreement_radius(x, ds))

    f0 = objective(start)
    scale = max(f0, 1e-6)
    simplex = np.vstack([start, start + scale * np.eye(start.shape[0])])
    res = minimize(
        objective,
        start,
        method="Nelder-Mead",
        options={"initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-9, "maxiter": 400},
    )
    x = np.asarray(res.x, dtype=float)
    in_cluster = int(km.predict(x[None, :])[0]) == cluster  # type: ignore[attr-defined]
    return x if (objective(x) < f0 and in_cluster) else start
