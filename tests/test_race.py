"""The restarts method's race and the box transform its runs search in."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from softprio.errors import InputError
from softprio.optim.constraints import box_transform, box_transform_inverse
from softprio.scenarios import build_problem, learn, load_scenario
from softprio.scenarios.learn import BOX_MARGIN, RACE_RUNS, RACE_SHARE
from softprio.scenarios.member import MemberSearch, _to_box
from softprio.scenarios.overrides import apply_overrides, thesis_space
from softprio.scenarios.problem import Evaluation, Problem
from softprio.scenarios.race import PythonMember, race_search, race_seeds
from softprio.scenarios.scoring import Scorer, compiled_score
from softprio.scenarios.space import SearchSpace

LO, HI = np.array([-10.0, 0.0, -1.0]), np.array([10.0, 4.0, 5.0])


def _problem(name: str, **overrides: object) -> Problem:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = thesis_space(load_scenario(name))
        return build_problem(apply_overrides(sc, dict(overrides)) if overrides else sc)


def test_the_box_transform_is_the_identity_inside_and_bends_onto_the_faces() -> None:
    a = BOX_MARGIN * (HI - LO)
    inner = np.array([LO + a + 1e-9, 0.5 * (LO + HI), HI - a - 1e-9])
    for y in inner:
        assert np.array_equal(box_transform(y, LO, HI, BOX_MARGIN), y)
    assert np.allclose(box_transform(LO - a, LO, HI, BOX_MARGIN), LO)  # the far end of the bend is the face
    assert np.allclose(box_transform(HI + a, LO, HI, BOX_MARGIN), HI)
    # slope 1 where the bend meets the identity, 0 at the face: no kink
    h = 1e-6
    for at, slope in ((LO + a, 1.0), (HI - a, 1.0), (LO - a, 0.0), (HI + a, 0.0)):
        d = (box_transform(at + h, LO, HI, BOX_MARGIN) - box_transform(at - h, LO, HI, BOX_MARGIN)) / (2 * h)
        assert np.allclose(d, slope, atol=1e-4), (at, d)


def test_every_point_maps_into_the_box_periodically_and_the_inverse_undoes_it() -> None:
    rng = np.random.default_rng(0)
    a = BOX_MARGIN * (HI - LO)
    period = 2 * (HI - LO + 2 * a)
    for _ in range(200):
        y = rng.normal(0.0, 40.0, 3)
        x = box_transform(y, LO, HI, BOX_MARGIN)
        assert np.all((LO <= x) & (x <= HI))
        assert np.allclose(box_transform(y + 3 * period, LO, HI, BOX_MARGIN), x)
        inside = rng.uniform(LO, HI)
        back = box_transform_inverse(inside, LO, HI, BOX_MARGIN)
        assert np.all((LO - a <= back) & (back <= HI + a))
        assert np.allclose(box_transform(back, LO, HI, BOX_MARGIN), inside, rtol=0, atol=1e-12)
    # an infinite bound leaves its coordinate alone
    lo, hi = np.array([-np.inf, 0.0]), np.array([1.0, 1.0])
    assert box_transform(np.array([-50.0, 3.0]), lo, hi, 0.1)[0] == -50.0


def test_the_compiled_transform_is_the_reference() -> None:
    rng = np.random.default_rng(1)
    a = BOX_MARGIN * (HI - LO)
    out = np.empty(3)
    for _ in range(500):
        y = rng.normal(0.0, 30.0, 3)
        _to_box(y, LO, HI, a, out)
        assert np.allclose(out, box_transform(y, LO, HI, BOX_MARGIN), rtol=0, atol=1e-12)


def _start(problem: Problem) -> tuple[SearchSpace, np.ndarray, float, np.ndarray]:
    sp = SearchSpace.of(problem)
    x0 = sp.join(np.zeros(sp.n_priorities))
    ev = Scorer.of(problem, sp)(x0)
    assert ev.feasible
    return sp, x0, float(ev.cost), ev.g


@pytest.mark.parametrize("margin", [0.0, BOX_MARGIN])
def test_a_member_run_goes_on_where_it_stopped_as_one_run(margin: float) -> None:
    problem = _problem("kuka-constrained-ee")
    sp, x0, f0, g0 = _start(problem)
    score = compiled_score(problem, sp)
    assert score is not None
    sigma0 = sp.sigma0(3.0)
    whole = MemberSearch(score, x0, f0, sigma0, sp.bounds, 5, 0.0, None, g0, margin=margin)
    all_at_once = whole.advance(120)
    parts = MemberSearch(score, x0, f0, sigma0, sp.bounds, 5, 0.0, None, g0, margin=margin)
    pieces = parts.advance(40) + parts.advance(41) + parts.advance(120)
    assert len(all_at_once) == len(pieces) == 119
    for (x, ev), (y, ew) in zip(all_at_once, pieces, strict=True):
        assert np.array_equal(x, y) and ev.cost == ew.cost and np.array_equal(ev.g, ew.g)
    a, b = whole.result(), parts.result()
    assert np.array_equal(a.x, b.x) and a.f == b.f and a.history == b.history and a.stop == b.stop
    lo, hi = sp.bounds
    assert all(np.all((lo <= x) & (x <= hi)) for x, _ in pieces)
    if margin:  # nothing is told outside the box: every offspring is rolled out
        assert parts.iterations == 119


def test_the_compiled_member_with_a_margin_is_the_python_reference() -> None:
    problem = _problem("kuka-constrained-ee")
    sp, x0, f0, g0 = _start(problem)
    score = compiled_score(problem, sp)
    assert score is not None
    sigma0 = sp.sigma0(3.0)
    options = {"mirrored": True, "beta": 0.05}
    fast = MemberSearch(score, x0, f0, sigma0, sp.bounds, 3, 0.0, options, g0, margin=BOX_MARGIN, counted=False)
    slow = PythonMember(Scorer(problem, sp, None), x0, f0, sigma0, sp.bounds, 3, options, 1, BOX_MARGIN,
                        counted=False)
    got, want = fast.advance(150), slow.advance(150)
    assert len(got) == len(want) == 150
    for (x, ev), (y, ew) in zip(got, want, strict=True):
        assert np.array_equal(x, y) and ev.cost == ew.cost and np.array_equal(ev.g, ew.g)
    assert any(not ev.feasible for _, ev in got)  # the A-level constraint was met on the way
    a, b = fast.result(), slow.result()
    assert np.array_equal(a.x, b.x) and a.f == b.f and a.history == b.history and a.sigma == b.sigma
    with pytest.raises(InputError, match="margin"):
        MemberSearch(score, x0, f0, sigma0, sp.bounds, 3, 0.0, None, g0, margin=0.7)
    with pytest.raises(InputError, match="margin"):
        PythonMember(Scorer(problem, sp, None), x0, f0, sigma0, sp.bounds, 3, None, 1, 0.0)


@pytest.mark.parametrize("compiled", [True, False])
def test_the_race_gives_the_best_run_the_rest_and_counts_every_rollout_once(compiled: bool) -> None:
    problem = _problem("kuka-constrained-ee")
    sp, x0, f0, g0 = _start(problem)
    score = compiled_score(problem, sp) if compiled else None
    scorer = Scorer(problem, sp, None)
    results = []
    for threads in (1, 2):
        seen: list[Evaluation] = []
        res, stops = race_search(score, scorer, x0, f0, g0, sp.sigma0(3.0), sp.bounds, 300, 4, 3, 30, BOX_MARGIN,
                                 None, threads, seen.extend)
        results.append((res, stops, [ev.cost for ev in seen]))
        assert res.evaluations == 300 and len(seen) == 299  # x0's rollout is the caller's
        assert res.stop["max_evals"] == 300 == stops[-1]["max_evals"]
        lost = [s for s in stops if "race_lost" in s]
        assert len(lost) == 2 and all(s["race_lost"] >= res.history[-1][1] for s in lost)
        steps = [e for e, _ in res.history]
        values = [f for _, f in res.history]
        assert steps == sorted(steps) and 1 <= steps[0] and steps[-1] <= 300
        # the history's values are rollouts' costs at their place in the reported order
        for e, f in res.history[1:]:
            assert seen[e - 2].cost == f
        assert min(values) == res.f <= min(c for c, ev in zip([e.cost for e in seen], seen, strict=True)
                                           if ev.feasible)
    (a, sa, ca), (b, sb, cb) = results
    assert ca == cb and np.array_equal(a.x, b.x) and a.f == b.f and a.history == b.history and sa == sb


def test_race_seeds_keep_the_single_runs_seed_first() -> None:
    seeds = race_seeds(7, 3)
    assert seeds[0] == 7 and len(set(seeds)) == 3 and seeds == race_seeds(7, 3)


def test_the_tuned_restarts_method_races_on_every_thread_and_the_thesis_setting_does_not() -> None:
    problem = _problem("kuka-constrained-ee", **{"optimizer.max_evals": 300})
    raced = learn(problem, seed=1, threads=2)
    assert sum("race_lost" in s for s in raced.stop["runs"]) == RACE_RUNS - 1
    assert raced.evaluations == 300 and raced.feasible and raced.stop["threads"] == 2
    thesis = _problem("kuka-constrained-ee", **{"optimizer.max_evals": 300, "optimizer.constants": "paper",
                                                "optimizer.restart": "starts"})
    plain = learn(thesis, seed=1, threads=2)
    assert not any("race_lost" in s for s in plain.stop["runs"]) and plain.stop["threads"] == 1
    # a budget too small for the race's runs is one run
    small = learn(_problem("kuka-constrained-ee", **{"optimizer.max_evals": int(9 / RACE_SHARE)}), seed=1)
    assert not any("race_lost" in s for s in small.stop["runs"])


def test_a_race_that_would_overrun_its_budget_is_refused() -> None:
    problem = _problem("kuka-constrained-ee")
    sp, x0, f0, g0 = _start(problem)
    scorer = Scorer(problem, sp, None)
    for runs, evals, budget in ((3, 30, 50), (3, 1, 10), (0, 10, 50)):
        with pytest.raises(InputError, match="a race needs"):
            race_search(None, scorer, x0, f0, g0, sp.sigma0(3.0), sp.bounds, budget, 1, runs, evals, BOX_MARGIN,
                        None, 1, lambda evs: None)


def test_an_infeasible_start_has_its_run_recorded_and_no_race() -> None:
    # kuka-constrained-elbow starts infeasible: minimize's feasibility phase, then one run, as without a race
    problem = _problem("kuka-constrained-elbow", **{"optimizer.max_evals": 200})
    result = learn(problem, seed=1, threads=2)
    assert result.evaluations == 200 and result.stop["runs"]
    assert not any("race_lost" in s for s in result.stop["runs"])
    handed_over = any("generations" in s for s in result.stop["runs"])  # to the population, after an early stop
    assert result.stop["threads"] == (2 if handed_over else 1)

