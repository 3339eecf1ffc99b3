"""The restarts method's first run as a race: a few (1+1)-CMA-ES runs from the same start, the best goes on.

On problems with several basins, which basin one run of the (1+1)-CMA-ES ends in is settled by its first few
hundred rollouts, from the first large steps away from the start. The race spends a share of the budget on
:data:`~softprio.scenarios.learn.RACE_RUNS` runs from the start, each with its own seed and
:data:`~softprio.scenarios.learn.RACE_SHARE` of the budget (the start's one rollout shared), and gives the rest of
the budget to the one whose parent is best; the others end there. Every run searches the coordinates of
:func:`~softprio.optim.constraints.box_transform` (pycma's way of keeping a search in a box) instead of rejecting
offspring outside the box, so a run whose best point has coordinates on the box's faces is not slowed down by
constraint updates across them; the A-level constraints keep the constraint vectors of Arnold & Hansen.

The runs of the race are independent and evaluated on a pool of threads (the compiled run holds no lock), and
their rollouts are reported in a fixed order (the first run's, then the second's, …, then the winner's
continuation), so a seeded race gives the same result, bit for bit, whatever the number of threads.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.errors import InputError
from softprio.optim import OptimizeResult
from softprio.optim.compiled import CompiledCMAES11, NormalStream
from softprio.optim.constraints import as_bounds, box_transform, box_transform_inverse
from softprio.optim.options import CMAES11Options
from softprio.scenarios.member import MemberSearch
from softprio.scenarios.problem import Evaluation
from softprio.scenarios.scoring import CompiledScore
from softprio.seeding import make_rng

Array = NDArray[np.float64]


class PythonMember:
    """:class:`~softprio.scenarios.member.MemberSearch` with a margin, written out in Python over ``evaluate``
    (x → its :class:`Evaluation`; the search value is the cost): the readable reference of the compiled run, and the
    race's runs where the compiled score does not cover the problem. The same seed gives the same offspring and
    state (the same engine and normals, the same order of budget, stopping rule, sample, roll out, tell)."""

    def __init__(self, evaluate: Callable[[Array], Evaluation], x0: Array, f0: float, sigma0: Array,
                 bounds: tuple[Array, Array], seed: int, options: CMAES11Options | Mapping[str, Any] | None,
                 m: int, margin: float, counted: bool = True) -> None:
        box = as_bounds(bounds, x0.shape[0])
        if box is None or not box.all_finite or not 0.0 < margin <= 0.5:
            raise InputError(f"a race's run needs a finite box and a margin in (0, 1/2], got {margin!r}")
        self.evaluate, self.box, self.margin, self.m = evaluate, box, margin, m
        start = box_transform_inverse(x0, box.lower, box.upper, margin)
        self.es = CompiledCMAES11(start, sigma0, f0, n_constraints=m, options=options,
                                  seed=NormalStream(make_rng(seed)))
        self.evaluations = 1 if counted else 0
        self.iterations = 0
        self.history: list[tuple[int, float]] = [(self.evaluations, self.es.f)] if np.isfinite(self.es.f) else []
        self.stop: dict[str, float] = {}
        self.stopped = False

    @property
    def x(self) -> Array:
        """The parent, a point of the box (n,)."""
        return box_transform(self.es.x, self.box.lower, self.box.upper, self.margin)

    def advance(self, max_evals: int, on_chunk: Callable[[list[Evaluation]], None] | None = None
                ) -> list[tuple[Array, Evaluation]]:
        """As :meth:`MemberSearch.advance` (``on_chunk`` gets each rollout as it is made)."""
        rollouts: list[tuple[Array, Evaluation]] = []
        self.stop.pop("max_evals", None)
        while not self.stopped:
            if self.evaluations >= max_evals:
                self.stop["max_evals"] = float(max_evals)
                self.stop.update(self.es.stop())
                break
            if self.es.stop():
                self.stop.update(self.es.stop())
                self.stopped = True
                break
            x = box_transform(self.es.ask(), self.box.lower, self.box.upper, self.margin)
            ev = self.evaluate(x)
            self.evaluations += 1
            self.iterations += 1
            rollouts.append((x, ev))
            if on_chunk is not None:
                on_chunk([ev])
            value = float(ev.cost) if np.isfinite(ev.cost) else np.inf
            feasible = bool((ev.g <= 0.0).all())  # as the compiled run: a non-finite cost is a failed offspring
            if self.es.tell(ev.g, value if feasible else None) == "success" and \
                    (not self.history or value < self.history[-1][1]):
                self.history.append((self.evaluations, value))
        return rollouts

    def result(self) -> OptimizeResult:
        """The run so far as ``minimize``'s result (x a point of the box)."""
        n = self.es.x.shape[0]
        return OptimizeResult(x=self.x, f=self.es.f, feasible=True, evaluations=self.evaluations,
                              constraint_evaluations=self.evaluations, feasibility_evaluations=0,
                              violations=np.zeros(self.m + 2 * n), stop=dict(self.stop),
                              history=tuple(self.history), sigma=self.es.sigma, iterations=self.iterations)


def race_seeds(seed: int, runs: int) -> list[int]:
    """The runs' seeds: ``seed`` for the first (the single run's own), then seeds drawn from (seed, run)."""
    return [seed, *(int(np.random.default_rng([seed, k]).integers(2**31)) for k in range(1, runs))]


def race_search(score: CompiledScore | None, evaluate: Callable[[Array], Evaluation], x0: Array, f0: float,
                g0: Array, sigma0: Array, bounds: tuple[Array, Array], budget: int, seed: int, runs: int,
                race_evals: int, margin: float, options: CMAES11Options | Mapping[str, Any] | None, threads: int,
                report: Callable[[list[Evaluation]], None]) -> tuple[OptimizeResult, list[dict[str, float]]]:
    """Race ``runs`` runs from the feasible ``x0`` (value ``f0``, constraint values ``g0``; its rollout counts as
    the first of ``budget``) for ``race_evals`` rollouts each, then continue the best for the rest of ``budget``.

    Args:
        score: the problem's compiled score (None: the runs are :class:`PythonMember` over ``evaluate``, one after
            the other).
        evaluate: x → its evaluation (the problem's scorer), for the Python runs.
        x0: the start, (n,), inside ``bounds``.
        f0, g0: x0's value and A-level constraint values (m,), all ≤ 0.
        sigma0: the initial step sizes (n,).
        bounds: the box (lower, upper), each (n,), finite.
        budget: rollouts in all, x0's included.
        seed: the first run's seed (:func:`race_seeds`).
        runs: runs in the race (≥ 1).
        race_evals: rollouts per run in the race (the first run's include x0's).
        margin: :func:`~softprio.optim.constraints.box_transform`'s margin.
        options: the runs' :class:`~softprio.optim.CMAES11Options`.
        threads: threads running the race.
        report: called with the rollouts' evaluations in the fixed order above (the race's once its runs end, the
            winner's continuation chunk by chunk).

    Returns:
        (the result, in the whole race's terms: ``x``, ``f``, ``stop``, ``sigma`` the winner's, ``evaluations``
        and ``history`` over every rollout of the race; one stop record per run: the others' (``race_lost``:
        their parent's value, with any stopping rule that held), then the winner's).
    """
    if runs < 1 or race_evals < 2 or runs * race_evals > budget:
        raise InputError(f"a race needs runs >= 1 and 2 <= race_evals <= budget / runs, got {runs} runs of "
                         f"{race_evals} rollouts for a budget of {budget}")
    members: list[MemberSearch | PythonMember] = [
        MemberSearch(score, x0, f0, sigma0, bounds, s, 0.0, options, g0, margin=margin, counted=k == 0)
        if score is not None else PythonMember(evaluate, x0, f0, sigma0, bounds, s, options, g0.shape[0], margin,
                                               counted=k == 0)
        for k, s in enumerate(race_seeds(seed, runs))]

    def heat(k: int) -> list[tuple[Array, Evaluation]]:
        # every run gets race_evals - 1 offspring: the first counts x0's rollout as well
        return members[k].advance(race_evals if k == 0 else race_evals - 1)

    if score is None or threads <= 1:  # in this thread: an interrupt stops the race at once
        heats = [heat(k) for k in range(runs)]
    else:
        with ThreadPoolExecutor(max_workers=min(threads, runs)) as pool:
            heats = list(pool.map(heat, range(runs)))
    counts = [m.evaluations for m in members]  # the first run's x0 included
    offsets = [sum(counts[:k]) for k in range(runs)]
    used = sum(counts)
    for rollouts in heats:
        report([ev for _, ev in rollouts])
    best = min(range(runs), key=lambda k: (members[k].es.f, k))
    winner = members[best]
    if budget > used:
        winner.advance(counts[best] + budget - used, report)
    steps = [(offsets[k] + e, f) for k, m in enumerate(members) for e, f in m.history if 0 < e <= counts[k]]
    steps += [(used + e - counts[best], f) for e, f in winner.history if e > counts[best]]
    history: list[tuple[int, float]] = []
    for e, f in steps:  # the best over the runs, as it improved in the fixed order
        if not history or f < history[-1][1]:
            history.append((e, f))
    stop = dict(winner.stop)
    if "max_evals" in stop:  # the race's budget, not the winner's own share of it
        stop["max_evals"] = float(budget)
    stops = [{**{r: v for r, v in m.stop.items() if r != "max_evals"}, "race_lost": m.es.f}
             for k, m in enumerate(members) if k != best]
    total = used + winner.evaluations - counts[best]
    return replace(winner.result(), evaluations=total, constraint_evaluations=total, stop=stop,
                   history=tuple(history), iterations=sum(m.iterations for m in members)), [*stops, dict(stop)]
