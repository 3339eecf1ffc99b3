"""Run scenarios end to end and write their outputs: what ``softprio run`` and ``softprio reproduce`` call.

For one scenario, ``DIR`` receives

- ``result.json``: scenario, errors per task (``units`` gives "m" or "rad" per task; ``angle_errors`` the summed
  angle errors of orientation and pose tasks [rad]; ``errors_per_step`` the mean and largest error of one step,
  for a reaching task to its minimum-jerk path), cost, feasible, constraints (name, value, satisfied), evaluations,
  seconds, seed; plus the B-level metrics, the TTC baseline, the lower bound, the thesis's numbers, the learned
  parameters, ``spec`` (the scenario itself, so that the run can be loaded again, e.g. by
  :meth:`softprio.deploy.LearnedController.load`) and ``files``, the names of every file of the run (strict JSON:
  non-finite numbers are ``null``);
- ``trajectory.npz``: times, joint trajectory q, task point trajectories, references, priorities α and the learned
  parameters, to replay on a robot;
- ``controller.npz``: the learned controller, self-contained (the robot as used, the tasks with their references,
  every learned parameter; :mod:`softprio.runfolder`), for :meth:`softprio.deploy.LearnedController.load` and
  ``softprio execute`` on a computer without the scenario's files;
- ``run.log``: the phases with their durations, and every warning raised on the way (numerical warnings from
  numpy or scikit-learn go here, not to the terminal);
- figures (PNG) and ``report.html`` (see :mod:`softprio.report`).

The folder is checked before learning and written whole, then swapped in (see :mod:`softprio.outputs`): an
interrupted run leaves the previous one in place; a rerun replaces a folder only if it is an unchanged softprio run
(its ``manifest.json`` lists every file with its hash), and refuses any other folder before it learns.
"""

from __future__ import annotations

import os
import signal
import time
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from softprio.optim.compiled import warm_up
from softprio.outputs import json_text, prepare_container, prepare_output, remove_leftovers, staged, verify
from softprio.scenarios.bounds import lower_bound
from softprio.scenarios.learn import Baseline, LearnResult, deployed_problem, learn, ttc_baseline
from softprio.scenarios.library import load_scenario, scenario_names
from softprio.scenarios.oracle import oracle_unsupported, trajectory_oracle
from softprio.scenarios.problem import Problem, Taught, build_problem, teaching_key
from softprio.scenarios.schema import Scenario

Progress = Callable[[int, int, float], None]
#: The phase that loads the compiled rollout (compiles it, on the first run after installing: see softprio compile).
COMPILE_PHASE = ("compiled code (compiling on the first run after installing: a minute or so; see "
                 "'softprio compile')")
#: Called with the name of each phase as it starts ("teaching and setup", "learning", "TTC baseline", ...).
Phase = Callable[[str], None]


def scenario_spec(scenario: Scenario) -> dict[str, Any]:
    """The validated scenario as JSON data (the keys it was given, after any overrides) and ``base_dir``, the
    absolute folder its relative paths start from: what :func:`spec_scenario` reads back."""
    import json

    return {**json.loads(scenario.model_dump_json(exclude_unset=True)),
            "base_dir": str(Path(scenario.base_dir).resolve())}


def spec_scenario(spec: Any, where: str) -> Scenario:
    """The scenario of a run's ``result.json`` ``"spec"`` (see :func:`scenario_spec`); a ConfigError naming
    ``where`` if it is not a valid scenario."""
    import json

    from pydantic import ValidationError

    from softprio.errors import ConfigError

    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: 'spec' must be the run's scenario (a table), got {type(spec).__name__}")
    try:
        return Scenario.model_validate_json(json.dumps(spec))
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(x) for x in first["loc"]) or "scenario"
        raise ConfigError(f"{where}: the stored scenario is not valid: {loc}: {first['msg']}") from None


def task_unit(task: Any) -> str:
    """The unit of a task's error in result.json: "m" (positions, pose position parts) or "rad" (orientations,
    postures of revolute joints)."""
    from softprio.tasks import OrientationTask, PostureTask

    return "rad" if isinstance(task, OrientationTask | PostureTask) else "m"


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
        record["written_by"] = "softprio"
        (stage / "run.log").write_text("\n".join(log) + "\n", encoding="utf-8")
        files = sorted(p.name for p in stage.iterdir() if p.is_file())
        record["files"] = [*files, "result.json"]
        (stage / "result.json").write_text(json_text(record), encoding="utf-8")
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
    from softprio.runfolder import write_controller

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
        "trajectory_file": "trajectory.npz",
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
    r = result.rollout
    frames: dict[str, Any] = {}
    if r.rotations is not None:  # orientation, pose or posture tasks
        frames = {"rotations": r.rotations, "rotation_references": problem.plan.rotation_references,
                  "angle_errors": r.angle_errors}
    deployed = deployed_problem(problem, result)
    write_controller(out, deployed, result.params if deployed.plan.controller.uses_priorities else None)
    np.savez_compressed(
        out / "trajectory.npz", times=r.times, q=r.q, qdot=r.qdot, points=r.points, references=r.references,
        alpha=r.alpha, params=result.params, task_names=np.array(names),
        joint_names=np.array(problem.robot.joint_names), **frames,
    )  # fmt: skip
    if figures:
        from softprio.report import write_figures, write_html_report

        say("figures")
        record["figures"] = [p.name for p in write_figures(out, deployed, result, baseline)]
        say("report")
        rows = {"returned controller": record["controller"],
                "gains [1/s]": ", ".join(f"{n} {g:.4g}" for n, g in record["gains"].items())
                + (" (learned)" if record["learned_gains"] else " (the tasks' own)"), **_references(record)}
        write_html_report(out / "report.html", deployed, result, baseline, summary=rows, plotly_js=plotly_js)
        record["report"] = "report.html"
    return record


def _controller_line(result: LearnResult) -> str:
    """What the run's controller is, in words: learned priorities, or the strict hierarchy that beat them."""
    if result.order is not None:
        learned = result.stop.get("learned_cost")
        was = f" (the learned priorities reached {learned:.6g})" if learned is not None else ""
        return f"strict hierarchy {' > '.join(result.order)}: it beat the learned priorities{was}"
    return "learned priorities" if result.params.size else "strict hierarchy"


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


#: The prefix of a reproduction's folders that hold a scenario learned in the thesis's setting.
THESIS_PREFIX = "thesis-"


def folder_scenario(folder: str) -> tuple[str, bool]:
    """(scenario name, thesis setting) of a reproduction's scenario folder name."""
    if folder.startswith(THESIS_PREFIX) and folder.removeprefix(THESIS_PREFIX) in scenario_names():
        return folder.removeprefix(THESIS_PREFIX), True
    return folder, False


def _run_named(folder: str, out_dir: str, seed: int | None, max_evals: int | None, figures: bool,
               oracle: bool = False) -> dict[str, Any]:
    """One scenario of a reproduction into ``out_dir/folder``. A ``thesis-`` folder holds the scenario learned in
    the thesis's setting (:func:`~softprio.scenarios.overrides.thesis_setting`), for the summary's comparison:
    without figures, bound or oracle (those are the scenario's, shown with the default setting's row). The learning
    runs on one thread: a reproduction's scenarios are its parallel work, one per worker process."""
    from softprio.report.html import PLOTLY_JS
    from softprio.scenarios.overrides import thesis_setting

    os.environ.setdefault("MPLBACKEND", "Agg")
    name, thesis = folder_scenario(folder)
    if thesis:
        return run_scenario(thesis_setting(load_scenario(name)), Path(out_dir) / folder, seed=seed,
                            max_evals=max_evals, figures=False, bound=False, threads=1)
    return run_scenario(load_scenario(name), Path(out_dir) / folder, seed=seed, max_evals=max_evals, figures=figures,
                        plotly_js=f"../{PLOTLY_JS}", oracle=oracle, threads=1)


def _worker_init() -> None:
    """Workers leave Ctrl-C to the main process, which stops them (a terminal sends SIGINT to every process); they
    end on SIGTERM (how the main process stops them), and on Linux when the main process dies, however it dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent()


def die_with_parent() -> None:
    """Ask the kernel to send this process SIGTERM when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``; nothing
    elsewhere)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request: go now
        os._exit(143)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool at once: cancel queued scenarios and terminate the running ones."""
    processes = list(getattr(pool, "_processes", {}).values())
    for proc in processes:
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.join(timeout=5)


def _remove_staging(out: Path, names: Sequence[str]) -> None:
    """Staging folders of terminated workers (they had no chance to remove their own)."""
    for name in names:
        remove_leftovers(out / name)


def _finished_on_disk(folder: Path, since: float) -> dict[str, Any] | None:
    """The record of a whole run committed into ``folder`` after ``since`` (a wall-clock time), or None."""
    import json

    from softprio.errors import OutputError

    result = folder / "result.json"
    try:
        verify(folder)
        if result.stat().st_mtime < since:
            return None
        record = json.loads(result.read_text(encoding="utf-8"))
    except (OSError, ValueError, OutputError):
        return None
    return record if isinstance(record, dict) else None


def reproduction_entry(name: str, what: str) -> bool:
    """The entries a reproduction's folder may hold: its summary, the shared plotly.js, scenario folders."""
    from softprio.report.html import PLOTLY_JS

    if what == "file":
        return name in ("summary.json", "summary.md", PLOTLY_JS)
    return what == "folder" and folder_scenario(name)[0] in scenario_names()


def _expected_cost(folder: str) -> int:
    """Rough relative run time, to start the slow scenarios first (balanced tracking bounds take longest; a
    thesis-setting run has no bound or figures)."""
    name, thesis = folder_scenario(folder)
    if thesis:
        return 0
    sc = load_scenario(name)
    tracking = any(t.type == "tracking" for t in sc.tasks)
    return 4 if tracking and sc.cost.aggregate == "balanced" and len(sc.cost.tasks) > 1 else 1


def reproduce(
    out_dir: str | Path,
    names: Sequence[str] | None = None,
    jobs: int | None = None,
    seed: int | None = None,
    max_evals: int | None = None,
    figures: bool = True,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    oracle: bool = False,
    thesis: bool = True,
) -> dict[str, Any]:
    """Run the built-in scenarios into ``out_dir/<scenario>/`` (and, with ``thesis``, once more in the thesis's
    setting into ``out_dir/thesis-<scenario>/``) and write the summary. With figures, the reports share
    one plotly.js, ``out_dir/plotly.min.js`` (they open offline beside it).

    Args:
        jobs: worker processes (default: the number of CPUs, at most the number of scenarios).
        on_done: called with each scenario's record as it finishes (the default setting's runs only).
        oracle: also compute the trajectory oracle of every tracking scenario (:mod:`softprio.scenarios.oracle`).

    Returns the content of ``summary.json``. On Ctrl-C (KeyboardInterrupt) the workers are stopped at once, the
    scenarios that finished are summarised (``"partial": true``, ``"missing"`` names the others) and the
    KeyboardInterrupt is raised again.
    """
    from softprio.report.html import write_plotly_js
    from softprio.scenarios.summary import write_summary

    chosen = list(names) if names is not None else scenario_names()
    for name in chosen:  # fail fast, before any work, on a bad name
        load_scenario(name)
    # every scenario twice: the default setting, and the thesis's (thesis-NAME/) for the summary's comparison
    todo = [*chosen, *(THESIS_PREFIX + name for name in chosen if thesis)]
    out = prepare_container(out_dir, "reproduction", reproduction_entry)
    for name in todo:  # and on a scenario folder a run may not replace
        prepare_output(out / name, "run")
    if figures:  # one plotly.js for every scenario's report.html (each would inline its 4.8 MB)
        write_plotly_js(out)
    n_jobs = max(1, min(jobs or os.cpu_count() or 1, len(todo)))
    t0 = time.perf_counter()
    started = time.time()
    records: dict[str, dict[str, Any]] = {}

    def finished(name: str, rec: dict[str, Any]) -> None:
        records[name] = rec
        if on_done is not None and not folder_scenario(name)[1]:
            on_done(rec)

    try:
        if n_jobs == 1:
            for name in todo:
                finished(name, _run_named(name, str(out), seed, max_evals, figures, oracle))
        else:
            pool = ProcessPoolExecutor(max_workers=n_jobs, initializer=_worker_init)
            try:
                slow_first = sorted(todo, key=_expected_cost, reverse=True)
                futures: dict[Future[dict[str, Any]], str] = {
                    pool.submit(_run_named, name, str(out), seed, max_evals, figures, oracle): name
                    for name in slow_first
                }
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finished(futures[fut], fut.result())
            except BaseException:
                _stop_pool(pool)
                _remove_staging(out, todo)
                raise
            pool.shutdown()
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (softprio.errors.Terminated)
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the summary short
        previous_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            earlier = []
            for name in todo:  # finished in a worker, but not yet reported when Ctrl-C came
                if name not in records and (rec := _finished_on_disk(out / name, started)) is not None:
                    records[name] = rec
            for name in todo:  # whole folders of an earlier call: kept on disk, so summarised too (and named)
                if name not in records and (rec := _finished_on_disk(out / name, 0.0)) is not None:
                    records[name] = rec
                    earlier.append(name)
            ordered = [records[name] for name in chosen if name in records]
            missing = [name for name in todo if name not in records]
            thesis_runs = _thesis_records(records)
            alone = [THESIS_PREFIX + name for name in thesis_runs if name not in records]
            write_summary(out, ordered, wall_seconds=time.perf_counter() - t0, jobs=n_jobs, missing=missing,
                          earlier=earlier, interrupted=True, thesis=thesis_runs, thesis_only=alone)
        finally:
            signal.signal(signal.SIGINT, previous)
            signal.signal(signal.SIGTERM, previous_term)
        raise
    ordered = [records[name] for name in chosen]
    return write_summary(out, ordered, wall_seconds=time.perf_counter() - t0, jobs=n_jobs,
                         thesis=_thesis_records(records))


def _thesis_records(records: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The thesis-setting runs among a reproduction's records, by scenario name."""
    return {folder_scenario(k)[0]: r for k, r in records.items() if folder_scenario(k)[1]}
