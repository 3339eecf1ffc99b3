"""Seeds: every random choice in softprio comes from ``numpy.random.Generator`` s made from one integer seed.

A seed is an integer in [0, 2³² − 1] — the range both numpy's generators and scikit-learn's ``random_state``
accept — so one seed can drive the teacher, k-means, the GMR fit and the optimiser alike. Anything else is refused
with a message (a negative seed is not silently mapped onto another).
"""

from __future__ import annotations

import numbers

import numpy as np

from softprio.errors import InputError, SoftprioError

#: The largest seed [inclusive].
MAX_SEED = 2**32 - 1


def check_seed(seed: object, what: str = "seed", error: type[SoftprioError] = InputError) -> int:
    """``seed`` as an int in [0, MAX_SEED], or ``error`` naming ``what``."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or not 0 <= int(seed) <= MAX_SEED:
        raise error(f"{what} must be an integer in [0, {MAX_SEED}], got {seed!r}")
    return int(seed)


def make_rng(seed: object, what: str = "seed", error: type[SoftprioError] = InputError) -> np.random.Generator:
    """``numpy.random.default_rng`` of a checked seed."""
    return np.random.default_rng(check_seed(seed, what, error))
