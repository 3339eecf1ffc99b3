"""One scenario end to end: learn it, compare it, and write its run folder: what ``softprio run`` calls (and a sweep
or a reproduction, for each of their runs).

What the folder holds is :mod:`softprio.runs.folder`'s (the format's one owner); its figures and report are
:mod:`softprio.report`'s. The folder is checked before learning and written whole, then swapped in (see
:mod:`softprio.outputs`): an interrupted run leaves the previous one in place; a rerun replaces a folder only if it
is an unchanged softprio run (its ``manifest.json`` lists every file with its hash), and refuses any other folder
before it learns.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from softprio.optim.compiled import warm_up
from softprio.outputs import prepare_output, staged
from softprio.report import write_figures, write_html_report
from softprio.rollout.plan import JUMP_FRACTION
from softprio.runs.folder import (
    REPORT_FILE,
    TRAJECTORY_FILE,
    scenario_spec,
    task_unit,
    write_controller,
    write_record,
    write_trajectory,
)
from softprio.scenarios.bounds import lower_bound
from softprio.scenarios.learn import Baseline, LearnResult, deployed_problem, learn, ttc_baseline
from softprio.scenarios.oracle import oracle_unsupported, trajectory_oracle
from softprio.scenarios.problem import Problem, Taught, build_problem, teaching_key
from softprio.scenarios.schema import Scenario, projects_jacobians

Progress = Callable[[int, int, float], None]
#: The phase that loads the compiled rollout (compiles it, on the first run after installing: see softprio compile).
COMPILE_PHASE = ("compiled code (compiling on the first run after installing: a minute or so; see "
                 "'softprio compile')")
#: Called with the name of each phase as it starts ("teaching and setup", "learning", "TTC baseline", ...).
Phase = Callable[[str], None]


def _floats(d: dict[str, float]) -> dict[str, float]:
    return {k: float(v) for k, v in d.items()}


def run_scenario(
    scenario: Scenario,
    out_dir: str | Path,
    seed: int | None = None,
    max_evals: int | None = None,
    progress: Progress | None = None,
    figures: bool = True,
    bound: bool = True,
    phase: Phase | None = None,
    plotly_js: str | None = None,
    oracle: bool = False,
    taught: Taught | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    """Learn ``scenario``, compare with the TTC baseline and the lower bound (and with ``oracle``, the trajectory
    oracle of :mod:`softprio.scenarios.oracle`), write the outputs to ``out_dir``.

    The folder is checked first (a :class:`ConfigError` before any learning); the run is written into a staging
    folder and moved into place when complete (:mod:`softprio.outputs`). ``plotly_js``: see
    :func:`softprio.report.html.write_html_report`. ``taught``: the scenario's teaching, done once for several runs
    (:func:`~softprio.scenarios.problem.teach`; a sweep's runs share it). ``threads``: the learner's threads
    (default the scenario's ``optimizer.threads``; the result does not depend on it). Returns the content of
    ``result.json``.

    ``seed`` replaces the learner's seed (the optimiser's and the lower bound's random starts; None: the scenario's
    own); the teaching (synthetic teacher, GMR, k-means) keeps its own
    (:func:`~softprio.scenarios.overrides.with_seed`).
    """
    if not isinstance(scenario, Scenario):
        from softprio.errors import ConfigError

        raise ConfigError(f"scenario must be a Scenario (softprio.scenarios.load_scenario or parse_scenario), got "
                          f"{scenario!r}")
    if seed is not None:
        from softprio.scenarios.overrides import with_seed

        scenario, seed = with_seed(scenario, seed), None
    target = prepare_output(out_dir, "run")
    t0 = time.perf_counter()
    log: list[str] = []
    say = _phase_logger(log, phase, t0)
    with staged(target) as staging, warnings.catch_warnings(record=True) as caught:
        stage = staging.path
        warnings.simplefilter("always")
        # All the linear algebra here is on tiny matrices: one BLAS thread is fastest, and leaves the other cores to
        # the other scenarios of a reproduction (multi-threaded BLAS made a bound computation 7x slower there).
        with threadpool_limits(limits=1):
            record = _run(scenario, stage, seed, max_evals, progress, figures, bound, say, plotly_js, oracle, taught,
                          threads)
        say("writing")
        record["wall_seconds"] = float(time.perf_counter() - t0)
        shown = _log_warnings(caught, log)
        write_record(stage, record, log)
        staging.commit()
    for w in shown:  # outside the recording block: re-issued inside it, they would be recorded again
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return record


def _phase_logger(log: list[str], phase: Phase | None, t0: float) -> Phase:
    current = [""]
    started = [t0]

    def say(name: str) -> None:
        now = time.perf_counter()
        if current[0]:
            log.append(f"{current[0]}: {now - started[0]:.2f} s")
        current[0], started[0] = name, now
        if phase is not None:
            phase(name)

    return say


def _log_warnings(caught: list[warnings.WarningMessage], log: list[str]) -> list[warnings.WarningMessage]:
    """Warnings into the log, one line each; returns softprio's own (documented) warnings, to be shown as well."""
    from softprio.errors import StartConfigurationWarning

    for w in caught:
        log.append(f"warning: {w.category.__name__}: {w.message}")
    return [w for w in caught if issubclass(w.category, StartConfigurationWarning)]


def _run(
    scenario: Scenario,
    out: Path,
    seed: int | None,
    max_evals: int | None,
    progress: Progress | None,
    figures: bool,
    bound: bool,
    say: Phase,
    plotly_js: str | None = None,
    oracle: bool = False,
    taught: Taught | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    say("teaching and setup" + (" (the teaching shared with the other runs that teach the same)" if taught else ""))
    problem = build_problem(scenario, taught)
    say(COMPILE_PHASE)
    problem.plan.run(None if problem.plan.n_params == 0 else np.zeros(problem.plan.n_params))
    warm_up()
    say("learning")
    result = learn(problem, seed=seed, max_evals=max_evals, progress=progress, threads=threads)
    say("TTC baseline")
    baseline = ttc_baseline(problem)
    names = problem.task_names
    record: dict[str, Any] = {
        "scenario": scenario.name,
        "description": scenario.description,
        "robot": problem.robot.name,
        "errors": result.errors(),
        "errors_per_step": result.per_step_errors(),
        "angle_errors": result.angle_errors(problem.tasks),
        "units": {t.name: task_unit(t) for t in problem.tasks},
        "metrics": {n: float(m) for n, m in zip(names, result.evaluation.metrics, strict=True)},
        "cost_tasks": list(scenario.cost.tasks),
        "aggregate": scenario.cost.aggregate,
        "cost": float(result.evaluation.cost),
        "feasible": bool(result.feasible),
        "constraints": result.constraints(),
        "evaluations": int(result.evaluations),
        "seconds": float(result.seconds),
        "seed": int(result.seed),
        "params": [float(p) for p in result.params],
        "n_rbf": int(result.n_rbf or problem.plan.profile.n_rbf),
        "gains": {n: float(g) for n, g in zip(names, result.gains, strict=True)},
        "learned_gains": bool(scenario.learning.gains),
        "controller": _controller_line(result),
        "stop": result.stop,
        "baseline": {
            "order": list(baseline.order),
            "errors": {n: float(e) for n, e in zip(names, baseline.evaluation.errors, strict=True)},
            "cost": float(baseline.evaluation.cost),
            "feasible": bool(baseline.evaluation.feasible),
        },
        "thesis": {"result": scenario.thesis.result, "errors": _floats(scenario.thesis.errors)},
        "teaching": None if teaching_key(scenario) is None else ("shared" if taught is not None else "computed"),
        "trajectory_file": TRAJECTORY_FILE,
        "spec": scenario_spec(scenario),
    }
    record["oracle"] = None
    oracle_q: list[Any] = []
    if oracle:
        record["oracle_note"] = _oracle(problem, result, baseline, record, say, oracle_q)
    if bound and problem.plan.general:
        say("lower bound: none for orientation, pose or posture tasks (the per-step bounds are for positions)")
        bound = False
    if bound:
        say("lower bound")
    # every rollout of the run caps the bound (its optimisers are local): never above what was reached
    lb = lower_bound(problem, result.rollout.q, [*baseline.all_q, *oracle_q]) if bound else None
    if lb is not None:
        record["lower_bound"] = {"cost": float(lb.cost), "kind": lb.kind, "errors": _floats(lb.errors)}
    record["velocity_jumps"] = velocity_jumps(problem, result, baseline)
    if (hint := chatter_hint(record)) is not None:
        say(f"note: {hint}")
    deployed = deployed_problem(problem, result)
    write_controller(out, deployed, result.params if deployed.plan.controller.uses_priorities else None)
    write_trajectory(out, problem, result)
    if figures:
        say("figures")
        record["figures"] = [p.name for p in write_figures(out, deployed, result, baseline)]
        say("report")
        rows = {"returned controller": record["controller"],
                "gains [1/s]": ", ".join(f"{n} {g:.4g}" for n, g in record["gains"].items())
                + (" (learned)" if record["learned_gains"] else " (the tasks' own)"), **_references(record),
                "velocity jumps": _jumps_row(record["velocity_jumps"])}
        write_html_report(out / REPORT_FILE, deployed, result, baseline, summary=rows, plotly_js=plotly_js)
        record["report"] = REPORT_FILE
    return record


def velocity_jumps(problem: Problem, result: LearnResult, baseline: Baseline) -> dict[str, Any]:
    """The ``"velocity_jumps"`` entry of ``result.json``: for the learned motion and the TTC baseline, the steps at
    which a joint velocity changes by more than ``fraction`` of its speed bound, and the largest change (as a
    fraction of the bound); see :meth:`~softprio.rollout.plan.RolloutResult.velocity_jumps`."""
    bounds = problem.plan.joint_speed_bounds
    learned, base = result.rollout.velocity_jumps(bounds), baseline.rollout.velocity_jumps(bounds)
    return {"fraction": JUMP_FRACTION, "steps": int(problem.plan.n_steps - 1),
            "learned": {"jumps": learned[0], "largest": learned[1]},
            "baseline": {"jumps": base[0], "largest": base[1]}}


#: A learned motion with jumps at more than this share of its steps gets the chatter hint.
CHATTER_SHARE = 0.05


def chatter_hint(record: dict[str, Any]) -> str | None:
    """One line for a user whose learned motion chatters (see :data:`CHATTER_SHARE`), with the remedy; else None."""
    vj = record.get("velocity_jumps")
    if not vj or vj["learned"]["jumps"] <= CHATTER_SHARE * vj["steps"]:
        return None
    spec = record.get("spec", {}).get("controller", {})
    if projects_jacobians(spec.get("type", "otc"), spec.get("form", "exact")):
        remedy = ("[controller] projected_damping = 0.02 damps the lower tasks' projected Jacobians"
                  + (" (it is set: learned gains can bring the chatter back, [learning] gains = false keeps "
                     "the tasks' own)" if "projected_damping" in spec else "") + "; see the guide")
    else:
        remedy = "a larger [controller] damping smooths it"
    return (f"the run's motion: its joint velocities jump by more than {vj['fraction']:.0%} of their speed bound "
            f"from one step to the next at {vj['learned']['jumps']} of {vj['steps']} steps (the TTC baseline's: "
            f"{vj['baseline']['jumps']}); a robot would shake: {remedy}")


def _controller_line(result: LearnResult) -> str:
    """What the run's controller is, in words: learned priorities, or the strict hierarchy that beat them."""
    if result.order is not None:
        learned = result.stop.get("learned_cost")
        was = f" (the learned priorities reached {learned:.6g})" if learned is not None else ""
        return f"strict hierarchy {' > '.join(result.order)}: it beat the learned priorities{was}"
    return "learned priorities" if result.params.size else "strict hierarchy"


def _jumps_row(vj: dict[str, Any]) -> str:
    learned, base = vj["learned"], vj["baseline"]
    return (f"learned: {learned['jumps']} of {vj['steps']} steps change a joint velocity by more than "
            f"{vj['fraction']:.0%} of its speed bound (largest {learned['largest']:.0%}); TTC baseline: "
            f"{base['jumps']} (largest {base['largest']:.0%})")


def _references(record: dict[str, Any]) -> dict[str, str]:
    """The report's rows for the lower bound and the oracle (those that were computed or asked for)."""
    rows: dict[str, str] = {}
    lb, oracle, cost = record.get("lower_bound"), record.get("oracle"), float(record["cost"])
    if lb is not None:
        rows["lower bound"] = (f"{lb['cost']:.6g} ({lb['kind']}: no controller does better, as far as a local "
                               "optimiser finds the optimum; never above this run, the strict hierarchies or the "
                               "oracle)")
    if oracle is not None:
        ratio = f"; cost/oracle {cost / oracle['cost']:.3g}" if oracle["cost"] > 0 else ""
        rows["oracle"] = (f"{oracle['cost']:.6g} (the best trajectory found by trajectory optimisation, no controller"
                          f"{ratio})")
    elif "oracle_note" in record:
        rows["oracle"] = record["oracle_note"]
    return rows


def _oracle(problem: Problem, result: LearnResult, baseline: Baseline, record: dict[str, Any], say: Phase,
            trajectory: list[Any]) -> str:
    """Fill ``record["oracle"]`` (see :mod:`softprio.scenarios.oracle`) and append its joint trajectory to
    ``trajectory``; returns a line on what was done."""
    why = oracle_unsupported(problem)
    if why is not None:
        say(f"oracle: none: {why}")
        return f"none: {why}"
    say("oracle")
    found = trajectory_oracle(problem, {"ttc": baseline.rollout.qdot, "learned": result.rollout.qdot})
    if found is None:
        note = "none: no start ended feasible"
    else:
        record["oracle"] = found.record()
        trajectory.append(found.q)
        note = f"cost {found.cost:.6g} ({found.chosen}), computed in {found.seconds:.1f} s"
    return note


