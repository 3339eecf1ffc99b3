"""Options of the constrained (1+1)-CMA-ES and the strategy constants they resolve to.

:class:`CMAES11Options` is what a user writes: every strategy field left at ``None`` takes the default of the
papers as a function of the dimension n when :meth:`CMAES11Options.resolve` turns it into the frozen
:class:`StrategyParameters` the algorithm reads. The defaults (Igel, Suttorp & Hansen 2006; Arnold & Hansen 2010,
2012) are

======================  ============================  =====================================================
field                   default                       role
======================  ============================  =====================================================
``d``                   1 + n/2                       damping of the step-size update
``c``                   2/(n + 2)                     learning rate of the search path s
``c_p``                 1/12                          learning rate of the success-rate estimate P_succ
``p_target``            2/11                          target success rate
``c_cov_plus``          2/(n² + 6)                    learning rate of the covariance update (success)
``c_cov_minus``         0.4/(n^1.6 + 1)               learning rate of the active update (bad offspring)
``c_c``                 1/(n + 2)                     learning rate of the constraint vectors v_j
``beta``                0.1/(n + 2)                   strength of the constraint update of A
======================  ============================  =====================================================

All arithmetic is in floats (the public implementations that wrote ``1/12`` in integer arithmetic, or floored
``n/2`` for odd n, are the pitfalls of the notes). The remaining fields are switches and stopping tolerances.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from softprio.errors import OptimizationError

__all__ = ["CMAES11Options", "StrategyParameters", "default_parameters"]


@dataclass(frozen=True)
class StrategyParameters:
    """The resolved, fixed constants of one run of the (1+1)-CMA-ES in dimension ``n`` (no mutable state here).

    The symbols are those of the papers and of the thesis (d, c, c_p, P_target, c⁺, c⁻, c_c, β); see
    :class:`CMAES11Options` for their meaning and :func:`default_parameters` for their defaults.
    """

    n: int
    d: float
    c: float
    c_p: float
    p_target: float
    c_cov_plus: float
    c_cov_minus: float
    c_c: float
    beta: float
    beta_box: float
    active: bool
    n_ancestors: int
    p_thresh: float | None
    mirrored: bool
    tol_sigma: float
    tol_sigma_up: float
    tol_condition: float
    stagnation_evals: int
    max_infeasible_streak: int


def default_parameters(n: int) -> dict[str, float]:
    """The papers' default strategy constants for dimension ``n`` (n ≥ 1), as floats.

    >>> default_parameters(2)["d"]
    2.0
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise OptimizationError(f"the dimension n must be an integer >= 1, got {n!r}")
    nf = float(n)
    return {
        "d": 1.0 + nf / 2.0,
        "c": 2.0 / (nf + 2.0),
        "c_p": 1.0 / 12.0,
        "p_target": 2.0 / 11.0,
        "c_cov_plus": 2.0 / (nf * nf + 6.0),
        "c_cov_minus": 0.4 / (nf**1.6 + 1.0),
        "c_c": 1.0 / (nf + 2.0),
        "beta": 0.1 / (nf + 2.0),
    }


_STRATEGY_FIELDS = ("d", "c", "c_p", "p_target", "c_cov_plus", "c_cov_minus", "c_c", "beta")


@dataclass(frozen=True)
class CMAES11Options:
    """User options of the constrained (1+1)-CMA-ES; ``None`` means "the default for this dimension".

    Strategy constants (defaults in the module docstring, all functions of the dimension n):

    d, c, c_p, p_target, c_cov_plus, c_cov_minus, c_c, beta
        As in Arnold & Hansen (2012). Ranges: d > 0; c, c_p, c_c in (0, 1]; p_target in (0, 1);
        c_cov_plus in [0, 1); c_cov_minus >= 0; beta in [0, 1).

    beta_box
        The strength of the constraint update for the box's faces (``minimize``'s ``bounds``); None (default): the
        same as ``beta``. A problem whose A-level constraints want a fast update while its box is often touched
        (e.g. at a saturated gain) can keep the box's at the paper's value.

    Switches:

    active
        Apply the active covariance update of Arnold & Hansen (2010) to offspring worse than the
        ``n_ancestors``-th most recently accepted parent (default True, 5 ancestors as in the paper).
    p_thresh
        ``None`` (default): no p_thresh rule, as in the Cholesky algorithm of Arnold & Hansen 2010/2012 whose
        defaults are used here. A number (Suttorp, Hansen & Igel 2009 use 0.44): while P_succ > p_thresh a success
        only decays the search path, s ← (1 − c) s, and the covariance update adds c⁺ c (2 − c) C to compensate.
        The rule stalls the path while the step size grows fast (long straight runs, plateaus); with
        P_target = 2/11 and c_p = 1/12, P_succ rarely exceeds 0.44 on the benchmark problems, so the papers'
        algorithm omits it and so do we by default.
    mirrored
        Mirrored sampling after a failure (Brockhoff, Auger, Hansen, Arnold & Hohm 2010): when a feasible offspring
        y = x + σ A z is not accepted, the next offspring is x − σ A z, with the σ and A of that moment (after the
        failure's updates) and no new normals; a mirrored offspring that fails is not mirrored again, and an
        infeasible offspring (one outside the box included) is not mirrored. Where y was worse than x, its mirror
        is likelier better (on a linear slope it always is), so fewer rollouts are spent. Default False, as in the
        papers.

    Stopping (each is a reason in :meth:`softprio.optim.CMAES11.stop`):

    tol_sigma
        Stop ("tol_sigma") when every coordinate's standard deviation sigma·‖A[i, :]‖ is below
        ``tol_sigma · sigma0[i]`` (relative to the initial step size of that coordinate). Default 1e-12.
    tol_sigma_up
        Stop ("tol_sigma_up") when some coordinate's standard deviation exceeds ``tol_sigma_up · sigma0[i]``
        (a diverging step size, e.g. on an unbounded plateau). Default 1e12.
    tol_condition
        Stop ("tol_condition") when ‖A‖_F ‖A⁻¹‖_F, an upper bound of the condition number of A (and at least
        cond(A)), exceeds this. Default 1e14: beyond it A⁻¹ loses all accuracy in double precision.
    stagnation_evals
        Stop ("stagnation") after this many consecutive told objective values without a strict improvement of
        the parent. Default ``100 + 30 n``.
    max_infeasible_streak
        Stop ("infeasible_streak") after this many consecutive infeasible offspring (e.g. a feasible set of
        zero volume around the parent). Default ``1000 + 200 n``.

    Build from a mapping with :meth:`from_mapping` (unknown names raise :class:`OptimizationError` with the
    closest valid name) and change fields with :meth:`replace`.
    """

    d: float | None = None
    c: float | None = None
    c_p: float | None = None
    p_target: float | None = None
    c_cov_plus: float | None = None
    c_cov_minus: float | None = None
    c_c: float | None = None
    beta: float | None = None
    beta_box: float | None = None
    active: bool = True
    n_ancestors: int = 5
    p_thresh: float | None = None
    mirrored: bool = False
    tol_sigma: float = 1e-12
    tol_sigma_up: float = 1e12
    tol_condition: float = 1e14
    stagnation_evals: int | None = None
    max_infeasible_streak: int | None = None

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, expected: str) -> None:
            if not ok:
                raise OptimizationError(f"option {name}={getattr(self, name)!r} is invalid: expected {expected}")

        def real(value: Any) -> bool:
            return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)

        def integer(value: Any) -> bool:
            return isinstance(value, numbers.Integral) and not isinstance(value, bool)

        opt = self
        ranges = {
            "d": (lambda v: v > 0, "a finite number > 0"),
            "c": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
            "c_p": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
            "p_target": (lambda v: 0 < v < 1, "a number in (0, 1)"),
            "c_cov_plus": (lambda v: 0 <= v < 1, "a number in [0, 1)"),
            "c_cov_minus": (lambda v: v >= 0, "a finite number >= 0"),
            "c_c": (lambda v: 0 < v <= 1, "a number in (0, 1]"),
            "beta": (lambda v: 0 <= v < 1, "a number in [0, 1)"),
        }
        for name, (rule, expected) in ranges.items():
            value = getattr(opt, name)
            if value is not None:
                check(name, real(value) and rule(value), f"None or {expected}")
        if opt.beta_box is not None:
            check("beta_box", real(opt.beta_box) and 0 <= opt.beta_box < 1, "None or a number in [0, 1)")
        check("active", isinstance(opt.active, bool), "True or False")
        check("mirrored", isinstance(opt.mirrored, bool), "True or False")
        check("n_ancestors", integer(opt.n_ancestors) and opt.n_ancestors >= 1, "an integer >= 1")
        if opt.p_thresh is not None:
            check("p_thresh", real(opt.p_thresh) and 0 < opt.p_thresh < 1, "None or a number in (0, 1)")
        check("tol_sigma", real(opt.tol_sigma) and opt.tol_sigma >= 0, "a finite number >= 0")
        check("tol_sigma_up", real(opt.tol_sigma_up) and opt.tol_sigma_up > 1, "a finite number > 1")
        check("tol_condition", real(opt.tol_condition) and opt.tol_condition > 1, "a finite number > 1")
        for name in ("stagnation_evals", "max_infeasible_streak"):
            value = getattr(opt, name)
            if value is not None:
                check(name, integer(value) and value >= 1, "None or an integer >= 1")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The valid option names."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> CMAES11Options:
        """Options from a mapping of names to values; an unknown name raises with the closest valid name."""
        _check_names(mapping.keys())
        return cls(**dict(mapping))

    def replace(self, **changes: Any) -> CMAES11Options:
        """A copy with some fields changed; an unknown name raises with the closest valid name."""
        _check_names(changes.keys())
        return dataclasses.replace(self, **changes)

    def resolve(self, n: int) -> StrategyParameters:
        """The fixed constants for dimension ``n``: unset strategy fields take :func:`default_parameters`."""
        defaults = default_parameters(n)
        strategy = {
            name: float(getattr(self, name)) if getattr(self, name) is not None else defaults[name]
            for name in _STRATEGY_FIELDS
        }
        return StrategyParameters(
            n=n,
            **strategy,
            beta_box=strategy["beta"] if self.beta_box is None else float(self.beta_box),
            active=self.active,
            n_ancestors=self.n_ancestors,
            p_thresh=None if self.p_thresh is None else float(self.p_thresh),
            mirrored=self.mirrored,
            tol_sigma=float(self.tol_sigma),
            tol_sigma_up=float(self.tol_sigma_up),
            tol_condition=float(self.tol_condition),
            stagnation_evals=self.stagnation_evals if self.stagnation_evals is not None else 100 + 30 * n,
            max_infeasible_streak=(
                self.max_infeasible_streak if self.max_infeasible_streak is not None else 1000 + 200 * n
            ),
        )


def _check_names(names: Any) -> None:
    valid = CMAES11Options.field_names()
    for name in names:
        if name not in valid:
            close = difflib.get_close_matches(str(name), valid, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid options: {', '.join(valid)}"
            raise OptimizationError(f"unknown option {name!r}{hint}")


def as_options(options: CMAES11Options | Mapping[str, Any] | None) -> CMAES11Options:
    """Accept an options object, a mapping of option names, or None (all defaults)."""
    if options is None:
        return CMAES11Options()
    if isinstance(options, CMAES11Options):
        return options
    if isinstance(options, Mapping):
        return CMAES11Options.from_mapping(options)
    raise OptimizationError(
        f"options must be a CMAES11Options, a mapping of option names or None, got {type(options).__name__}"
    )
