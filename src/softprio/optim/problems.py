"""The eight constrained benchmark problems of Arnold & Hansen (2012), written from their original definitions.

g06, g07, g09, g10 and g04 (= HB, Himmelblau's problem) are those of the CEC 2006 constrained benchmark
(Liang et al. 2006, after Floudas & Pardalos and Himmelblau); 2.40 and 2.41 are problems 2.40 and 2.41 of
Schwefel's collection; TR2 is the tangent problem f = Σ x_i², Σ x_i ≥ n for n = 2. All are minimisation
problems with g(x) ≤ 0 feasible; box bounds are kept apart (they become extra constraints in the optimiser).

Each :class:`Problem` carries its known optimum f* (and x* where published), a feasible start x0 and a step size
per coordinate sigma0, the same for every optimiser that is compared on it. The tests evaluate every definition at
its published x* (published copies of these problems contain typos).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["PROBLEMS", "Problem", "get_problem"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Problem:
    """A constrained benchmark problem: minimise f(x) s.t. g(x) ≤ 0, lower ≤ x ≤ upper.

    name: as in Arnold & Hansen (2012); n: dimension; f: ℝⁿ → ℝ; g: ℝⁿ → ℝᵐ; lower, upper: shape (n,), ±inf
    allowed; f_opt: the known optimal value f*; x_opt: a published optimal point (n,) or None; x0: a feasible
    start (n,); sigma0: initial step size per coordinate (n,).
    """

    name: str
    n: int
    m: int
    f: Callable[[FloatArray], float]
    g: Callable[[FloatArray], FloatArray]
    lower: FloatArray
    upper: FloatArray
    f_opt: float
    x_opt: FloatArray | None
    x0: FloatArray
    sigma0: FloatArray

    @property
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` as accepted by :func:`softprio.optim.minimize`."""
        return self.lower, self.upper

    def f_target(self, rel_tol: float = 1e-6) -> float:
        """The value that counts as solved: f* + rel_tol·|f*|."""
        return self.f_opt + rel_tol * abs(self.f_opt)

    def is_feasible(self, x: FloatArray) -> bool:
        """g(x) ≤ 0 and lower ≤ x ≤ upper, exactly (no tolerance)."""
        x = np.asarray(x, dtype=np.float64)
        return bool(np.all(self.g(x) <= 0.0) and np.all(x >= self.lower) and np.all(x <= self.upper))


def _a(*values: float) -> FloatArray:
    return np.array(values, dtype=np.float64)


# ------------------------------------------------------------------------------------------------ g06
def _g06_f(x: FloatArray) -> float:
    return float((x[0] - 10.0) ** 3 + (x[1] - 20.0) ** 3)


def _g06_g(x: FloatArray) -> FloatArray:
    return _a(
        -((x[0] - 5.0) ** 2) - (x[1] - 5.0) ** 2 + 100.0,
        (x[0] - 6.0) ** 2 + (x[1] - 5.0) ** 2 - 82.81,
    )


# ------------------------------------------------------------------------------------------------ g07
def _g07_f(x: FloatArray) -> float:
    return float(
        x[0] ** 2 + x[1] ** 2 + x[0] * x[1] - 14.0 * x[0] - 16.0 * x[1] + (x[2] - 10.0) ** 2
        + 4.0 * (x[3] - 5.0) ** 2 + (x[4] - 3.0) ** 2 + 2.0 * (x[5] - 1.0) ** 2 + 5.0 * x[6] ** 2
        + 7.0 * (x[7] - 11.0) ** 2 + 2.0 * (x[8] - 10.0) ** 2 + (x[9] - 7.0) ** 2 + 45.0
    )


def _g07_g(x: FloatArray) -> FloatArray:
    x1, x2, x3, x4, x5, x6, x7, x8, x9, x10 = x
    return _a(
        -105.0 + 4.0 * x1 + 5.0 * x2 - 3.0 * x7 + 9.0 * x8,
        10.0 * x1 - 8.0 * x2 - 17.0 * x7 + 2.0 * x8,
        -8.0 * x1 + 2.0 * x2 + 5.0 * x9 - 2.0 * x10 - 12.0,
        3.0 * (x1 - 2.0) ** 2 + 4.0 * (x2 - 3.0) ** 2 + 2.0 * x3**2 - 7.0 * x4 - 120.0,
        5.0 * x1**2 + 8.0 * x2 + (x3 - 6.0) ** 2 - 2.0 * x4 - 40.0,
        x1**2 + 2.0 * (x2 - 2.0) ** 2 - 2.0 * x1 * x2 + 14.0 * x5 - 6.0 * x6,
        0.5 * (x1 - 8.0) ** 2 + 2.0 * (x2 - 4.0) ** 2 + 3.0 * x5**2 - x6 - 30.0,
        -3.0 * x1 + 6.0 * x2 + 12.0 * (x9 - 8.0) ** 2 - 7.0 * x10,
    )


# ------------------------------------------------------------------------------------------------ g09
def _g09_f(x: FloatArray) -> float:
    x1, x2, x3, x4, x5, x6, x7 = x
    return float(
        (x1 - 10.0) ** 2 + 5.0 * (x2 - 12.0) ** 2 + x3**4 + 3.0 * (x4 - 11.0) ** 2 + 10.0 * x5**6
        + 7.0 * x6**2 + x7**4 - 4.0 * x6 * x7 - 10.0 * x6 - 8.0 * x7
    )


def _g09_g(x: FloatArray) -> FloatArray:
    x1, x2, x3, x4, x5, x6, x7 = x
    return _a(
        -127.0 + 2.0 * x1**2 + 3.0 * x2**4 + x3 + 4.0 * x4**2 + 5.0 * x5,
        -282.0 + 7.0 * x1 + 3.0 * x2 + 10.0 * x3**2 + x4 - x5,
        -196.0 + 23.0 * x1 + x2**2 + 6.0 * x6**2 - 8.0 * x7,
        4.0 * x1**2 + x2**2 - 3.0 * x1 * x2 + 2.0 * x3**2 + 5.0 * x6 - 11.0 * x7,
    )


# ------------------------------------------------------------------------------------------------ g10
def _g10_f(x: FloatArray) -> float:
    return float(x[0] + x[1] + x[2])


def _g10_g(x: FloatArray) -> FloatArray:
    x1, x2, x3, x4, x5, x6, x7, x8 = x
    return _a(
        -1.0 + 0.0025 * (x4 + x6),
        -1.0 + 0.0025 * (x5 + x7 - x4),
        -1.0 + 0.01 * (x8 - x5),
        -x1 * x6 + 833.33252 * x4 + 100.0 * x1 - 83333.333,
        -x2 * x7 + 1250.0 * x5 + x2 * x4 - 1250.0 * x4,
        -x3 * x8 + 1250000.0 + x3 * x5 - 2500.0 * x5,
    )


# ------------------------------------------------------------------------------------------------ g04 = HB
def _hb_f(x: FloatArray) -> float:
    return float(5.3578547 * x[2] ** 2 + 0.8356891 * x[0] * x[4] + 37.293239 * x[0] - 40792.141)


def _hb_g(x: FloatArray) -> FloatArray:
    x1, x2, x3, x4, x5 = x
    u = 85.334407 + 0.0056858 * x2 * x5 + 0.0006262 * x1 * x4 - 0.0022053 * x3 * x5
    v = 80.51249 + 0.0071317 * x2 * x5 + 0.0029955 * x1 * x2 + 0.0021813 * x3**2
    w = 9.300961 + 0.0047026 * x3 * x5 + 0.0012547 * x1 * x3 + 0.0019085 * x3 * x4
    return _a(u - 92.0, -u, v - 110.0, 90.0 - v, w - 25.0, 20.0 - w)


# ------------------------------------------------------------------------------------------------ 2.40, 2.41
_COEF_24X = np.arange(10.0, 15.0)  # 9 + i for i = 1..5
_WEIGHTS_241 = np.arange(1.0, 6.0)


def _p240_f(x: FloatArray) -> float:
    return float(-np.sum(x))


def _p241_f(x: FloatArray) -> float:
    return float(-(_WEIGHTS_241 @ x))


def _p24x_g(x: FloatArray) -> FloatArray:
    return _a(float(_COEF_24X @ x) - 50000.0)


# ------------------------------------------------------------------------------------------------ TR2
def _tr2_f(x: FloatArray) -> float:
    return float(x @ x)


def _tr2_g(x: FloatArray) -> FloatArray:
    return _a(2.0 - float(np.sum(x)))


_INF = np.inf

PROBLEMS: dict[str, Problem] = {
    p.name: p
    for p in (
        Problem(
            name="g06", n=2, m=2, f=_g06_f, g=_g06_g,
            lower=_a(13.0, 0.0), upper=_a(100.0, 100.0),
            f_opt=-6961.81387558015,
            x_opt=_a(14.09500000000000064, 0.8429607892154795668),
            x0=_a(15.05, 5.0), sigma0=_a(1.0, 1.0),
        ),
        Problem(
            name="g07", n=10, m=8, f=_g07_f, g=_g07_g,
            lower=np.full(10, -10.0), upper=np.full(10, 10.0),
            f_opt=24.30620906818,
            x_opt=_a(2.17199634142692, 2.3636830416034, 8.77392573913157, 5.09598443745173,
                     0.990654756560493, 1.43057392853463, 1.32164415364306, 9.82872576524495,
                     8.2800915887356, 8.3759266477347),
            x0=_a(2.0, 2.0, 8.0, 5.0, 1.0, 2.0, 1.5, 9.0, 8.0, 8.5), sigma0=np.full(10, 1.0),
        ),
        Problem(
            name="g09", n=7, m=4, f=_g09_f, g=_g09_g,
            lower=np.full(7, -10.0), upper=np.full(7, 10.0),
            f_opt=680.630057374402,
            x_opt=_a(2.33049935147405174, 1.95137236847114592, -0.477541399510615805, 4.36572624923625874,
                     -0.624486959100388983, 1.03813099410962173, 1.5942266780671519),
            x0=_a(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), sigma0=np.full(7, 1.0),
        ),
        Problem(
            name="g10", n=8, m=6, f=_g10_f, g=_g10_g,
            lower=_a(100.0, 1000.0, 1000.0, 10.0, 10.0, 10.0, 10.0, 10.0),
            upper=_a(10000.0, 10000.0, 10000.0, 1000.0, 1000.0, 1000.0, 1000.0, 1000.0),
            f_opt=7049.24802052867,
            x_opt=_a(579.306685017979589, 1359.97067807935605, 5109.97065743133317, 182.01769963061534,
                     295.601173702746792, 217.982300369384632, 286.41652592786852, 395.601173702746735),
            x0=_a(1000.0, 2000.0, 9000.0, 100.0, 200.0, 200.0, 200.0, 290.0),
            sigma0=_a(300.0, 300.0, 300.0, 30.0, 30.0, 30.0, 30.0, 30.0),
        ),
        Problem(
            name="HB", n=5, m=6, f=_hb_f, g=_hb_g,
            lower=_a(78.0, 33.0, 27.0, 27.0, 27.0), upper=_a(102.0, 45.0, 45.0, 45.0, 45.0),
            f_opt=-30665.53867178332,
            x_opt=_a(78.0, 33.0, 29.9952560256815985, 45.0, 36.7758129057882073),
            x0=_a(80.0, 35.0, 32.0, 40.0, 35.0), sigma0=_a(3.0, 1.5, 2.0, 2.0, 2.0),
        ),
        Problem(
            name="2.40", n=5, m=1, f=_p240_f, g=_p24x_g,
            lower=np.zeros(5), upper=np.full(5, _INF),
            f_opt=-5000.0, x_opt=_a(5000.0, 0.0, 0.0, 0.0, 0.0),
            x0=np.full(5, 500.0), sigma0=np.full(5, 300.0),
        ),
        Problem(
            name="2.41", n=5, m=1, f=_p241_f, g=_p24x_g,
            lower=np.zeros(5), upper=np.full(5, _INF),
            f_opt=-125000.0 / 7.0, x_opt=_a(0.0, 0.0, 0.0, 0.0, 25000.0 / 7.0),
            x0=np.full(5, 500.0), sigma0=np.full(5, 300.0),
        ),
        Problem(
            name="TR2", n=2, m=1, f=_tr2_f, g=_tr2_g,
            lower=np.full(2, -_INF), upper=np.full(2, _INF),
            f_opt=2.0, x_opt=_a(1.0, 1.0),
            x0=_a(3.0, 3.0), sigma0=_a(1.0, 1.0),
        ),
    )
}


def get_problem(name: str) -> Problem:
    """The benchmark problem called ``name`` (one of ``PROBLEMS``)."""
    try:
        return PROBLEMS[name]
    except KeyError:
        from softprio.errors import OptimizationError

        raise OptimizationError(f"unknown problem {name!r}; expected one of {', '.join(PROBLEMS)}") from None
