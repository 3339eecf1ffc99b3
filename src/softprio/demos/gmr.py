"""Gaussian mixture regression (GMM/GMR) of a reference trajectory from demonstrations (thesis §2.3.3).

The demonstrations, resampled on a common phase grid s_j in [0, 1] (optionally DTW-aligned), give samples
(s, p) with p in R^d. A Gaussian mixture with K full-covariance components is fitted to the joint samples with
scikit-learn's :class:`~sklearn.mixture.GaussianMixture` (EM, k-means initialisation, seeded). Writing component k
as weight pi_k, mean (mu_s, mu_p) and covariance [[S_ss, S_sp], [S_ps, S_pp]], conditioning on the phase gives

    h_k(s)  = pi_k N(s; mu_s, S_ss) / sum_l pi_l N(s; mu_s,l, S_ss,l)            (responsibilities)
    m_k(s)  = mu_p + S_ps S_ss^{-1} (s - mu_s)                                   (conditional means)
    C_k     = S_pp - S_ps S_ss^{-1} S_sp                                         (conditional covariances)
    mean(s) = sum_k h_k m_k(s)
    cov(s)  = sum_k h_k (C_k + m_k m_k^T) - mean mean^T                          (law of total covariance)

Inputs and outputs are standardised (zero mean, unit variance per column) before the fit and mapped back after,
so ``reg_covar`` is relative to the data's scale rather than to metres.

The number of components is chosen by the Bayesian information criterion over K = 2 .. K_max with
K_max = min(max_components, n_steps // 5) (default max_components = 10, i.e. K = 2..10 for n_steps >= 50): at
least five phase steps per component, and by default no more than 10. The lowest BIC wins (ties: the smaller K).
The built-in scenarios allow up to 15: with 10, the GMR reference of a KUKA elbow demonstration set missed the
demonstrations' feature point by 2.8 mm, with 15 by 0.6 mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from softprio.checks import as_float, as_int, check_allocation
from softprio.demos.dataset import DemonstrationSet, as_demonstration_set
from softprio.demos.phase import phase_grid
from softprio.errors import InputError
from softprio.seeding import check_seed

FloatArray = NDArray[np.float64]

__all__ = [
    "DEFAULT_MAX_COMPONENTS",
    "GaussianMixtureRegression",
    "Reference",
    "fit_reference",
]

DEFAULT_MAX_COMPONENTS = 10
"""Largest number of mixture components tried by BIC (the range is 2..min(10, n_steps // 5))."""

_STEPS_PER_COMPONENT = 5


def _logsumexp(a: FloatArray, axis: int) -> FloatArray:
    top = np.max(a, axis=axis, keepdims=True)
    out = top + np.log(np.sum(np.exp(a - top), axis=axis, keepdims=True))
    return np.asarray(np.squeeze(out, axis=axis), dtype=float)


class GaussianMixtureRegression:
    """GMM/GMR regressor following scikit-learn's estimator contract.

    The constructor only stores its arguments; :meth:`fit` returns self; learned attributes end in ``_``.

    Args:
        n_components: number of mixture components K; ``None`` chooses K by BIC over
            ``2..min(max_components, n_samples_per_input // 5)`` (see module docs).
        max_components: upper end of the BIC range.
        reg_covar: added to the diagonal of each component covariance, in standardised units.
        n_init: EM restarts per K (best likelihood kept).
        max_iter: EM iterations per restart.
        seed: seed of the k-means initialisation (``random_state`` of GaussianMixture).

    Learned attributes:
        gmm_: the fitted :class:`sklearn.mixture.GaussianMixture` (on standardised data).
        n_components_: K used.
        bic_: dict K -> BIC of every K tried (only K when ``n_components`` was given).
        x_mean_, x_scale_, y_mean_, y_scale_: standardisation of inputs (n_in,) and outputs (n_out,).
    """

    def __init__(
        self,
        n_components: int | None = None,
        *,
        max_components: int = DEFAULT_MAX_COMPONENTS,
        reg_covar: float = 1e-6,
        n_init: int = 1,
        max_iter: int = 500,
        seed: int = 0,
    ) -> None:
        self.n_components = n_components
        self.max_components = max_components
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.max_iter = max_iter
        self.seed = seed

    # scikit-learn's parameter protocol (sklearn.base.clone works), without importing sklearn at import time.
    _PARAMS = ("n_components", "max_components", "reg_covar", "n_init", "max_iter", "seed")

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor arguments by name."""
        return {name: getattr(self, name) for name in self._PARAMS}

    def set_params(self, **params: Any) -> GaussianMixtureRegression:
        """Set constructor arguments by name; unknown names are an error naming the valid ones."""
        for name, value in params.items():
            if name not in self._PARAMS:
                raise InputError(f"unknown parameter {name!r}; valid: {', '.join(self._PARAMS)}")
            setattr(self, name, value)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"GaussianMixtureRegression({args})"

    def fit(self, X: ArrayLike, Y: ArrayLike, n_distinct_inputs: int | None = None) -> GaussianMixtureRegression:
        """Fit the joint mixture on inputs ``X`` (n, n_in) and outputs ``Y`` (n, n_out).

        ``n_distinct_inputs`` (e.g. the number of phase steps) sets the BIC range's upper end
        min(max_components, n_distinct_inputs // 5); default: the number of distinct rows of X.
        """
        from sklearn.mixture import GaussianMixture  # lazy: keeps `import softprio.demos` fast

        x = np.asarray(X, dtype=float)
        y = np.asarray(Y, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        if y.ndim == 1:
            y = y[:, None]
        if x.ndim != 2 or y.ndim != 2 or x.shape[0] != y.shape[0]:
            raise InputError(f"X and Y must be (n, n_in) and (n, n_out) with the same n, got {x.shape}, {y.shape}")
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise InputError("X and Y must be finite")
        self.x_mean_, self.x_scale_ = _standardisation(x)
        self.y_mean_, self.y_scale_ = _standardisation(y)
        data = np.hstack([(x - self.x_mean_) / self.x_scale_, (y - self.y_mean_) / self.y_scale_])
        if self.n_components is not None:
            if isinstance(self.n_components, bool) or int(self.n_components) != self.n_components:
                raise InputError(f"n_components must be a positive integer or None, got {self.n_components!r}")
            if not 1 <= self.n_components <= data.shape[0]:
                raise InputError(f"n_components must be in 1..{data.shape[0]}, got {self.n_components}")
            candidates = [int(self.n_components)]
        else:
            n_inputs = n_distinct_inputs if n_distinct_inputs is not None else len(np.unique(x, axis=0))
            max_components = as_int(self.max_components, "max_components", low=1)
            k_max = max(1, min(max_components, n_inputs // _STEPS_PER_COMPONENT))
            candidates = list(range(min(2, k_max), k_max + 1))
        from threadpoolctl import threadpool_limits

        best: Any = None
        self.bic_: dict[int, float] = {}
        # One BLAS thread: the EM works on tiny matrices, where a multi-threaded BLAS spends its time synchronising
        # (measured: about 19 s instead of 0.3 s for one KUKA reference on two busy cores).
        with threadpool_limits(limits=1):
            for k in candidates:
                gmm = GaussianMixture(
                    n_components=k,
                    covariance_type="full",
                    reg_covar=self.reg_covar,
                    n_init=self.n_init,
                    max_iter=self.max_iter,
                    random_state=check_seed(self.seed),
                ).fit(data)
                self.bic_[k] = float(gmm.bic(data))
                if best is None or self.bic_[k] < self.bic_[best.n_components]:
                    best = gmm
        self.gmm_ = best
        self.n_components_ = int(best.n_components)
        self.n_inputs_ = x.shape[1]
        return self

    def _condition(self, X: ArrayLike) -> tuple[FloatArray, FloatArray]:
        if not hasattr(self, "gmm_"):
            raise InputError("GaussianMixtureRegression is not fitted; call fit first")
        x = np.asarray(X, dtype=float)
        if x.ndim == 1:
            x = x[:, None]
        if x.ndim != 2 or x.shape[1] != self.n_inputs_:
            raise InputError(f"X must have shape (m, {self.n_inputs_}), got {np.shape(X)}")
        z = (x - self.x_mean_) / self.x_scale_
        n_in = self.n_inputs_
        means = self.gmm_.means_  # (K, n_in + n_out)
        covs = self.gmm_.covariances_  # (K, D, D)
        weights = self.gmm_.weights_  # (K,)
        mu_x, mu_y = means[:, :n_in], means[:, n_in:]
        s_xx, s_xy = covs[:, :n_in, :n_in], covs[:, :n_in, n_in:]
        s_yy = covs[:, n_in:, n_in:]
        s_xx_inv = np.linalg.inv(s_xx)
        # gain_k = S_yx S_xx^{-1}, shape (K, n_out, n_in)
        gain = np.einsum("kio,kij->koj", s_xy, s_xx_inv)
        diff = z[:, None, :] - mu_x[None, :, :]  # (m, K, n_in)
        maha = np.einsum("mki,kij,mkj->mk", diff, s_xx_inv, diff)
        _, logdet = np.linalg.slogdet(s_xx)
        log_resp = np.log(weights)[None, :] - 0.5 * (maha + logdet[None, :] + n_in * np.log(2 * np.pi))
        resp = np.exp(log_resp - _logsumexp(log_resp, axis=1)[:, None])  # (m, K)
        cond_mean = mu_y[None, :, :] + np.einsum("koj,mkj->mko", gain, diff)  # (m, K, n_out)
        cond_cov = s_yy - np.einsum("koj,kjp->kop", gain, s_xy)  # (K, n_out, n_out)
        mean = np.einsum("mk,mko->mo", resp, cond_mean)
        second = np.einsum("mk,kop->mop", resp, cond_cov) + np.einsum("mk,mko,mkp->mop", resp, cond_mean, cond_mean)
        cov = second - np.einsum("mo,mp->mop", mean, mean)
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        scale = self.y_scale_
        return mean * scale + self.y_mean_, cov * scale[None, :, None] * scale[None, None, :]

    def predict(self, X: ArrayLike) -> FloatArray:
        """Conditional mean E[y | x] at inputs ``X`` (m, n_in); shape (m, n_out)."""
        return self._condition(X)[0]

    def predict_cov(self, X: ArrayLike) -> FloatArray:
        """Conditional covariance Cov[y | x] at inputs ``X`` (m, n_in); shape (m, n_out, n_out)."""
        return self._condition(X)[1]


def _standardisation(a: FloatArray) -> tuple[FloatArray, FloatArray]:
    mean = a.mean(axis=0)
    scale = a.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return mean, scale


@dataclass(frozen=True, eq=False)
class Reference:
    """A GMR reference trajectory.

    Attributes:
        phase: phase grid s_j = j / (n_steps - 1), shape (n_steps,).
        mean: reference positions E[p | s_j], shape (n_steps, d) [m].
        cov: covariance Cov[p | s_j], shape (n_steps, d, d) [m^2].
        n_components: number of mixture components K.
        duration: mean duration of the demonstrations [s]; the reference's times are ``phase * duration``.
        velocity: finite-difference (numpy.gradient) velocity of ``mean`` over those times, (n_steps, d) [m/s].
        model: the fitted :class:`GaussianMixtureRegression` (input: phase; output: position).
    """

    phase: FloatArray
    mean: FloatArray
    cov: FloatArray
    n_components: int
    duration: float
    velocity: FloatArray
    model: GaussianMixtureRegression = field(repr=False)

    @property
    def times(self) -> FloatArray:
        """Times of the reference samples, ``phase * duration``, shape (n_steps,) [s]."""
        return self.phase * self.duration

    @property
    def std(self) -> FloatArray:
        """Per-coordinate standard deviation sqrt(diag cov), shape (n_steps, d) [m]."""
        return np.sqrt(np.clip(np.diagonal(self.cov, axis1=1, axis2=2), 0.0, None))


def fit_reference(
    demos: DemonstrationSet | Sequence[ArrayLike],
    n_steps: int = 100,
    n_components: int | None = None,
    seed: int = 0,
    align: bool = False,
    *,
    max_components: int = DEFAULT_MAX_COMPONENTS,
    reg_covar: float = 1e-6,
) -> Reference:
    """Learn the reference trajectory of a demonstration set by GMM/GMR on (phase, position).

    Args:
        demos: a :class:`DemonstrationSet` or a list of arrays (T_i, d) (see ``DemonstrationSet.from_arrays``).
        n_steps: number of phase steps of the resampled demonstrations and of the reference (>= 2).
        n_components: mixture components; ``None`` chooses by BIC over 2..min(max_components, n_steps // 5).
        seed: seed of the GMM initialisation; equal seeds give identical references.
        align: DTW-align the demonstrations onto their medoid before fitting (for demonstrations taught with
            different local speeds); otherwise only phase normalisation.
        max_components: upper end of the BIC range.
        reg_covar: GMM covariance regularisation in standardised units.

    Returns:
        a :class:`Reference` with ``mean`` (n_steps, d) [m] and ``cov`` (n_steps, d, d) [m^2].
    """
    ds = as_demonstration_set(demos)
    reg_covar = as_float(reg_covar, "reg_covar")
    if not reg_covar > 0:
        raise InputError(f"reg_covar must be a number > 0, got {reg_covar}")
    phase = phase_grid(n_steps)
    # the stacked samples, the EM responsibilities of up to max_components components, and DTW's cost matrix
    max_components = as_int(max_components, "max_components", low=1)
    cells = len(ds) * n_steps * (ds.dim + 2 * max_components + 4) + (n_steps**2 if align else 0)
    check_allocation(8.0 * cells, f"a reference of n_steps={n_steps} from {len(ds)} demonstrations")
    stack = ds.aligned(n_steps) if align else ds.resampled(n_steps)  # (n, n_steps, d)
    X = np.tile(phase, len(ds))[:, None]
    Y = stack.reshape(-1, ds.dim)
    model = GaussianMixtureRegression(n_components, max_components=max_components, reg_covar=reg_covar, seed=seed).fit(
        X, Y, n_distinct_inputs=n_steps
    )
    mean, cov = model._condition(phase[:, None])
    duration = float(np.mean(ds.durations))
    velocity = np.gradient(mean, phase * duration, axis=0)
    return Reference(
        phase=phase,
        mean=mean,
        cov=cov,
        n_components=model.n_components_,
        duration=duration,
        velocity=velocity,
        model=model,
    )
