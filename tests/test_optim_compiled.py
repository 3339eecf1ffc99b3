"""The compiled (1+1)-CMA-ES against its reference: same offspring for a seed, same state up to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from softprio.errors import OptimizationError
from softprio.optim import CMAES11, CMAES11Options, minimize
from softprio.optim.compiled import CompiledCMAES11, NormalStream
from softprio.optim.constraints import as_bounds
from softprio.optim.problems import PROBLEMS


def _close(a: object, b: object, rtol: float = 1e-9) -> None:
    np.testing.assert_allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=rtol, atol=1e-12)


def _assert_same_state(ref: CMAES11, fast: CompiledCMAES11, rtol: float = 1e-9) -> None:
    """Equal to ``rtol`` (round-off grows with the condition of A: up to 1e12 on HB with a strong beta)."""
    a, b = ref.state, fast.state
    for name in ("x", "A", "s", "v"):
        _close(getattr(a, name), getattr(b, name), rtol)
    # an inverse is accurate to about cond(A)·eps only (the two compute it differently after several violations)
    _close(a.A_inv, b.A_inv, max(rtol, 1e3 * np.finfo(float).eps * np.linalg.cond(a.A)))
    _close([a.f, a.sigma, a.p_succ], [b.f, b.sigma, b.p_succ], rtol)
    _close(list(a.ancestors), list(b.ancestors), rtol)
    for name in ("iterations", "feasible_tells", "infeasible_tells", "successes", "infeasible_streak",
                 "tells_since_improvement", "numerical_failure", "mirrored"):
        assert getattr(a, name) == getattr(b, name), name
    assert (a.mirror is None) == (b.mirror is None)
    if a.mirror is not None:
        _close(a.mirror, b.mirror, rtol)
    assert ref.stop().keys() == fast.stop().keys()


@pytest.mark.parametrize("name", ["HB", "g09", "g10"])
@pytest.mark.parametrize("constants", [{}, {"p_thresh": 0.44, "beta": 0.3, "beta_box": 0.05},
                                       {"p_thresh": 0.44, "beta": 0.3, "beta_box": 0.05, "mirrored": True}])
def test_lockstep_same_offspring_and_state(name: str, constants: dict[str, float]) -> None:
    """Told the same values, the two engines sample the same offspring and keep the same state (every outcome:
    infeasible with one or several violated constraints, success, failure with the active update)."""
    p = PROBLEMS[name]
    box = as_bounds(p.bounds, p.n)
    assert box is not None
    m = p.m + box.n_finite
    opts = CMAES11Options(**constants)
    kw = {"n_constraints": m, "n_box": box.n_finite, "options": opts, "seed": 5}
    ref = CMAES11(p.x0, p.sigma0, p.f(p.x0), **kw)  # type: ignore[arg-type]
    fast = CompiledCMAES11(p.x0, p.sigma0, p.f(p.x0), **kw)  # type: ignore[arg-type]
    outcomes: set[str] = set()
    several = 0
    for _ in range(150):
        y = ref.ask()
        _close(fast.ask(), y, 1e-6)
        g = np.concatenate((p.g(y), box.values(y)))
        feasible = bool(np.all(g <= 0.0))
        several += int(np.count_nonzero(g > 0.0) > 1)
        f = p.f(y) if feasible else None
        out = ref.tell(g, f)
        assert fast.tell(g, f) == out
        outcomes.add(out)
        if ref.stop():
            break
    assert outcomes == {"infeasible", "success", "failure"} and several > 0
    _assert_same_state(ref, fast, 1e-6)
    _close(fast.stds, ref.stds, 1e-6)


def test_ask_inside_matches_the_reference_loop() -> None:
    """Sampling until inside the box: the same offspring, the same count told, the same state; with a limit the
    search hands back after that many."""
    n = 6
    box = as_bounds((np.zeros(n), np.full(n, 0.2)), n)
    assert box is not None
    kw = {"n_constraints": 1 + 2 * n, "n_box": 2 * n, "seed": 9}
    ref = CMAES11(np.full(n, 0.1), 1.0, 1.0, **kw)  # type: ignore[arg-type]
    fast = CompiledCMAES11(np.full(n, 0.1), 1.0, 1.0, **kw)  # type: ignore[arg-type]
    total = 0
    for k in range(40):
        y_ref, told_ref = ref.ask_inside(box, 10**6)
        y_fast, told_fast = fast.ask_inside(box, 10**6)
        assert told_fast == told_ref and (y_ref is None) == (y_fast is None)
        total += told_ref
        if y_ref is None:
            break
        _close(y_fast, y_ref)
        assert np.all(y_ref >= 0.0) and np.all(y_ref <= 0.2)
        f = float(np.sum((y_ref - 0.15) ** 2))
        g = np.concatenate(([y_ref[0] - y_ref[1] - 0.05 * (k % 3 == 0)], box.values(y_ref)))
        assert fast.tell(g, f) == ref.tell(g, f)
    assert total > 40  # many offspring outside the box were told on the way
    _assert_same_state(ref, fast)
    y_ref, told_ref = ref.ask_inside(box, 1)
    y_fast, told_fast = fast.ask_inside(box, 1)
    assert told_ref == told_fast <= 1 and (y_ref is None) == (y_fast is None) == (told_ref == 1)


def test_ask_inside_needs_the_box_the_search_carries() -> None:
    box = as_bounds((np.zeros(3), np.ones(3)), 3)
    assert box is not None
    for strategy in (CMAES11, CompiledCMAES11):
        es = strategy(np.full(3, 0.5), 0.1, 0.0, n_constraints=6, n_box=4, seed=0)
        with pytest.raises(OptimizationError, match="6 finite bounds, the search carries 4"):
            es.ask_inside(box, 5)


@pytest.mark.parametrize(("name", "start"), [("g07", "x0"), ("g09", "x0"), ("g10", "x0"), ("g07", "upper"),
                                             ("g09", "upper")])
@pytest.mark.parametrize("mirrored", [False, True])
def test_minimize_engines_agree(name: str, start: str, mirrored: bool) -> None:
    """The whole run to its budget, a feasibility phase included (from the upper corner, infeasible), to
    round-off (runs that end at a converged point may stop a few iterations apart: their last steps compare
    values equal to round-off); with and without mirrored sampling. With mirrors the budget ends before the runs
    converge: there, an outcome that round-off decides (two values equal to the last bits) also decides whether
    the next offspring draws normals, so the two runs' offspring part ways (g09 at 1500 rollouts: the same f to
    4e-15, x to 6e-7)."""
    p = PROBLEMS[name]
    x0 = p.x0 if start == "x0" else p.upper.copy()
    runs = [minimize(p.f, x0, p.sigma0, constraints=p.g, bounds=p.bounds, max_evals=600 if mirrored else 1500,
                     seed=2, engine=e, options={"mirrored": mirrored}) for e in ("reference", "compiled")]
    ref, fast = runs
    assert (fast.evaluations, fast.iterations, fast.feasible) == (ref.evaluations, ref.iterations, ref.feasible)
    assert fast.feasibility_evaluations == ref.feasibility_evaluations
    assert fast.stop.keys() == ref.stop.keys() == {"max_evals"}
    assert (fast.feasibility_evaluations > 0) == (start == "upper")
    _close(fast.x, ref.x)
    _close(fast.f, ref.f)


def test_simulation_mode_box_loop_agrees_and_callback_sees_every_offspring() -> None:
    """In fg mode the compiled engine tells offspring outside the box in one call; the result equals the
    reference's, and with a callback (one offspring at a time) every offspring is seen and the result is the same."""
    n = 8
    centre = np.linspace(-1.4, 1.4, n)

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(np.sum((x - centre) ** 2)), np.array([x[0] + x[1] - 0.3])

    kw = {"bounds": (-np.ones(n), np.ones(n)), "max_evals": 400, "seed": 4, "fg": fg}
    ref = minimize(None, np.zeros(n), 0.8, engine="reference", **kw)  # type: ignore[arg-type]
    fast = minimize(None, np.zeros(n), 0.8, **kw)  # type: ignore[arg-type]
    seen: list[int] = []
    watched = minimize(None, np.zeros(n), 0.8, callback=lambda pr: seen.append(1), **kw)  # type: ignore[arg-type]
    assert ref.iterations > 1.3 * ref.evaluations  # the box rejected many offspring
    assert ref.violations.shape == (1 + 2 * n,) and np.all(ref.violations == 0.0)  # user g, then the box's rows
    for r in (fast, watched):
        assert (r.evaluations, r.iterations) == (ref.evaluations, ref.iterations)
        _close(r.x, ref.x)
    assert watched.x.tobytes() == fast.x.tobytes()
    assert len(seen) == watched.iterations


@pytest.mark.parametrize("strategy", [CMAES11, CompiledCMAES11])
def test_mirrored_sampling_follows_a_failure_with_its_mirror(strategy: type) -> None:
    """Option ``mirrored``: after a failure the next offspring is x − σ A z with the σ and A of that moment and no
    new normals; a failed mirror, an infeasible offspring and a success are followed by a fresh draw; off by
    default (the papers), where every offspring draws."""
    n = 4
    x0 = np.zeros(n)
    es = strategy(x0, 0.5, 0.0, n_constraints=1, options={"mirrored": True}, seed=3)
    normals = np.random.default_rng(3).standard_normal(10 * n).reshape(10, n)
    fresh = iter(normals)

    def expect_fresh(y: np.ndarray) -> None:
        st = es.state
        _close(y, st.x + st.sigma * st.A @ next(fresh), 1e-12)
        assert not st.mirrored

    y1 = es.ask()
    expect_fresh(y1)
    assert es.tell([-1.0], 1.0) == "failure"  # worse than f(x0) = 0
    st = es.state
    assert st.mirror is not None
    _close(st.mirror, normals[0], 1e-12)
    y2 = es.ask()
    st = es.state
    assert st.mirrored and st.mirror is None
    _close(y2, st.x - st.sigma * (st.A @ normals[0]), 1e-12)  # σ as the failure left it
    assert es.tell([-1.0], 2.0) == "failure"  # a failed mirror is not mirrored again
    assert es.state.mirror is None
    expect_fresh(es.ask())
    assert es.tell([-1.0], 3.0) == "failure"
    es.ask()  # its mirror
    assert es.tell([1.0]) == "infeasible"
    assert es.state.mirror is None
    expect_fresh(es.ask())
    assert es.tell([1.0]) == "infeasible"  # an infeasible offspring is not mirrored
    expect_fresh(es.ask())
    assert es.tell([-1.0], -1.0) == "success"  # nor a success
    expect_fresh(es.ask())
    plain = strategy(x0, 0.5, 0.0, n_constraints=1, seed=3)
    assert not plain.params.mirrored
    plain.ask()
    plain.tell([-1.0], 1.0)
    assert plain.state.mirror is None
    _close(plain.ask(), plain.state.x + plain.state.sigma * plain.state.A @ normals[1], 1e-12)


def test_mirrored_must_be_a_bool() -> None:
    with pytest.raises(OptimizationError, match="option mirrored=1 is invalid: expected True or False"):
        CMAES11Options(mirrored=1)  # type: ignore[arg-type]


def test_bad_engine_is_one_clear_error() -> None:
    with pytest.raises(OptimizationError, match="engine must be one of compiled, reference, got 'fast'"):
        minimize(lambda x: float(x @ x), np.ones(2), 0.5, engine="fast")


def test_normal_stream_is_the_generators_sequence() -> None:
    stream = NormalStream(np.random.default_rng(12))
    stream.CHUNK = 7  # type: ignore[misc]  # small chunks: every draw crosses a boundary
    drawn = []
    for _ in range(20):
        stream.ensure(3)
        at = int(stream.at[0])
        drawn.append(stream.normals[at : at + 3].copy())
        stream.at[0] += 3
    assert np.array_equal(np.concatenate(drawn), np.random.default_rng(12).standard_normal(60))


def test_adopt_and_state_snapshot() -> None:
    es = CompiledCMAES11(np.zeros(3), [0.1, 0.2, 0.3], 1.0, seed=1)
    A = np.array([[2.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 3.0]])
    es.adopt(0.5, A, np.linalg.inv(A))
    snap = es.state
    assert snap.sigma == es.sigma == 0.5 and np.array_equal(snap.A, A)
    snap.A[0, 0] = 99.0  # a copy
    assert es.state.A[0, 0] == 2.0
    with pytest.raises(OptimizationError, match="without a pending offspring"):
        es.tell(None, 1.0)


def test_warm_up_loads_every_compiled_part() -> None:
    """In a fresh interpreter, warm_up leaves no part of the optimiser to compile (or load) during a timed search
    (every function called from Python has its signature; the ones they call are compiled into them)."""
    import subprocess
    import sys

    code = ("import softprio.optim.compiled as c\n"
            "c.warm_up()\n"
            "parts = [c._sample, c._feasible, c._tell_infeasible, c._tell_feasible, c._measures, c._must_stop,\n"
            "         c._ask_inside]\n"
            "print(sum(1 for p in parts if p.signatures), len(parts))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600)
    loaded, total = map(int, out.stdout.split())
    assert loaded == total
