"""Benchmark of the constrained (1+1)-CMA-ES against pycma's augmented-Lagrangian CMA-ES (``cma.fmin_con2``).

Both optimisers run on the eight problems of :mod:`softprio.optim.problems` from the same feasible start x0 with
the same step size per coordinate sigma0 (pycma: ``sigma0=1`` and ``CMA_stds=sigma0``; box bounds through pycma's
``bounds`` option, i.e. its own bound handling), one run per seed 1, 2, …, ``seeds`` (pycma reads seed 0 as
"random", hence the offset; softprio uses the same seeds).

A run succeeds when it evaluates f at a point that is feasible exactly (every g_j(x) ≤ 0 and inside the bounds,
no tolerance) with f(x) ≤ f* + 10⁻⁶ |f*|; its cost is the number of objective evaluations up to and including that
one. softprio evaluates f only at feasible points and stops at the target (``f_target``); pycma is stopped by its
objective wrapper at the first such evaluation. Each run has a budget of ``max_evals`` objective evaluations. The
rows report the median cost over the successful runs (``None`` if there is none); constraint evaluations are not
part of the comparison (pycma evaluates g with every f; softprio evaluates g first and f only if feasible).
"""

from __future__ import annotations

import math
import statistics
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from softprio.bench.table import aligned
from softprio.optim import minimize
from softprio.optim.problems import PROBLEMS, Problem

__all__ = ["add_pycma", "format_optim_table", "pycma_available", "run_optim_benchmark"]

REL_TOL = 1e-6
PYCMA_MISSING_NOTE = "pycma is not installed (pip install 'softprio[bench]'): pycma rows skipped"


def pycma_available() -> bool:
    """Whether the optional ``cma`` package (pycma) can be imported."""
    try:
        import cma  # noqa: F401
    except ImportError:
        return False
    return True


def add_pycma(runners: list[tuple[str, Any]], pycma_runner: Any, include: bool,
              progress: Callable[[str], None] | None) -> None:
    """Append ``("pycma", pycma_runner)`` to ``runners`` when asked for and pycma is installed; say so through
    ``progress`` when it was asked for but is missing."""
    if not include:
        return
    if pycma_available():
        runners.append(("pycma", pycma_runner))
    elif progress is not None:
        progress(PYCMA_MISSING_NOTE)


def _softprio_run(problem: Problem, seed: int, max_evals: int) -> int | None:
    """Objective evaluations until the target, or None if the run ended without reaching it."""
    target = problem.f_target(REL_TOL)
    result = minimize(
        problem.f,
        problem.x0,
        problem.sigma0,
        constraints=problem.g,
        bounds=problem.bounds,
        max_evals=max_evals,
        seed=seed,
        f_target=target,
    )
    if not (result.feasible and result.f <= target and problem.is_feasible(result.x)):
        return None
    return next(evals for evals, f in result.history if f <= target)


class _TargetReached(Exception):
    """Raised by the objective wrapper to stop pycma at the first feasible evaluation within the target."""


def _pycma_run(problem: Problem, seed: int, max_evals: int) -> int | None:
    """Objective evaluations of ``cma.fmin_con2`` until the target, or None."""
    import cma

    target = problem.f_target(REL_TOL)
    count = 0

    def objective(x: Any) -> float:
        nonlocal count
        x = np.asarray(x, dtype=np.float64)
        count += 1
        value = problem.f(x)
        if value <= target and problem.is_feasible(x):
            raise _TargetReached
        return value

    def constraints(x: Any) -> list[float]:
        return [float(v) for v in problem.g(np.asarray(x, dtype=np.float64))]

    options: dict[str, Any] = {
        "seed": seed,
        "maxfevals": max_evals,
        "verbose": -9,
        "CMA_stds": [float(s) for s in problem.sigma0],
    }
    if np.any(np.isfinite(problem.lower)) or np.any(np.isfinite(problem.upper)):
        options["bounds"] = [[float(v) for v in problem.lower], [float(v) for v in problem.upper]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            cma.fmin_con2(objective, [float(v) for v in problem.x0], 1.0, constraints=constraints, options=options)
        except _TargetReached:
            return count
    return None


def _row(problem: str, optimizer: str, costs: Sequence[int | None]) -> dict[str, Any]:
    successes = [c for c in costs if c is not None]
    return {
        "problem": problem,
        "optimizer": optimizer,
        "runs": len(costs),
        "successes": len(successes),
        "median_evals": float(statistics.median(successes)) if successes else None,
    }


def run_optim_benchmark(
    seeds: int = 11,
    include_pycma: bool = True,
    progress: Callable[[str], None] | None = None,
    *,
    problems: Sequence[str] | None = None,
    max_evals: int = 50_000,
) -> list[dict[str, Any]]:
    """Run softprio (and pycma) on the benchmark problems; rows of the ``{"optim": [...]}`` JSON schema.

    seeds: runs per problem and optimiser (seeds 1..seeds); include_pycma: also run ``cma.fmin_con2`` (skipped
    with a note through ``progress`` when pycma is not installed); progress: called with a line of text after
    each problem and optimiser; problems: names (default all eight); max_evals: objective budget per run.

    Each row: ``{"problem": str, "optimizer": "softprio" | "pycma", "runs": int, "successes": int,
    "median_evals": float | None}`` (median objective evaluations to 1e-6 relative accuracy over the successful
    runs).
    """
    names = list(PROBLEMS) if problems is None else list(problems)
    optimizers: list[tuple[str, Callable[[Problem, int, int], int | None]]] = [("softprio", _softprio_run)]
    add_pycma(optimizers, _pycma_run, include_pycma, progress)
    rows: list[dict[str, Any]] = []
    for name in names:
        problem = PROBLEMS[name]
        for label, run in optimizers:
            costs = [run(problem, seed, max_evals) for seed in range(1, seeds + 1)]
            row = _row(name, label, costs)
            rows.append(row)
            if progress is not None:
                median = "-" if row["median_evals"] is None else f"{row['median_evals']:.0f}"
                progress(f"{name}: {label} {row['successes']}/{row['runs']} successes, median evals {median}")
    return rows


def format_optim_table(rows: Sequence[dict[str, Any]]) -> str:
    """A plain-text table: per problem softprio's and pycma's median evaluations and successes, and their ratio.

    ratio = softprio median / pycma median (below 1: softprio needs fewer objective evaluations).
    """
    by_key = {(r["problem"], r["optimizer"]): r for r in rows}
    problems = list(dict.fromkeys(r["problem"] for r in rows))
    has_pycma = any(r["optimizer"] == "pycma" for r in rows)

    def cell(row: dict[str, Any] | None) -> tuple[str, str]:
        if row is None:
            return "-", "-"
        median = "-" if row["median_evals"] is None else f"{row['median_evals']:.0f}"
        return median, f"{row['successes']}/{row['runs']}"

    header = ["problem", "softprio evals", "succ"]
    if has_pycma:
        header += ["pycma evals", "succ", "ratio"]
    lines = [header]
    for name in problems:
        ours, theirs = by_key.get((name, "softprio")), by_key.get((name, "pycma"))
        line = [name, *cell(ours)]
        if has_pycma:
            line += [*cell(theirs)]
            a = ours["median_evals"] if ours else None
            b = theirs["median_evals"] if theirs else None
            line.append(f"{a / b:.2f}" if a is not None and b is not None and b > 0 and math.isfinite(a) else "-")
        lines.append(line)
    text = aligned(lines)
    footer = "median objective evaluations to reach f* + 1e-6 |f*| at a feasible point, over successful runs"
    if has_pycma:
        footer += "; ratio = softprio / pycma"
    else:
        footer += "\nnote: no pycma rows (not requested, or pycma not installed: pip install 'softprio[bench]')"
    return "\n".join([*text, footer])
