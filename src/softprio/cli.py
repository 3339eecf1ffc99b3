"""The ``softprio`` command line: parse, call the library, print. No logic of its own."""

from __future__ import annotations

import os
import sys
import time
import warnings
from contextlib import ExitStack
from pathlib import Path
from typing import Any

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from softprio.errors import SoftprioError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Learned time-varying task priorities for redundant robots.",
    pretty_exceptions_enable=False,
)
console = Console()


@app.callback()
def _root() -> None:
    """Learned time-varying task priorities for redundant robots."""


@app.command()
def robots(
    path: str | None = typer.Argument(
        None, help="a built-in robot's name, a scenario TOML file or a URDF/xacro file (default: every built-in)"),
    point: list[str] = typer.Option([], "--point", help="NAME=LINK: a URDF point to show (default: the leaf links)"),
    package: list[str] = typer.Option([], "--package", help="NAME=FOLDER of a ROS package, for $(find NAME) in xacro"),
    xacro_any_file: bool = typer.Option(False, "--xacro-any-file", help="let a xacro file read files outside its "
                                        "package and the --package folders (refused by default)"),
) -> None:
    """Joints, limits, the start configuration and the points there: of the built-in robots, a scenario's robot
    (at the scenario's start), or a URDF (its leaf links, or --point, as the points)."""
    from softprio.robots import BUILTIN_ROBOTS, start_configuration

    if path is None or path in BUILTIN_ROBOTS:
        for name, factory in BUILTIN_ROBOTS.items():
            if path in (None, name):
                robot = factory()
                _print_robot(robot, start_configuration(robot))
        return
    robot, q0, bound = _robot_of(path, _pairs(point, "--point", "NAME=LINK"),
                                 _pairs(package, "--package", "NAME=FOLDER"), xacro_any_file)
    _print_robot(robot, q0, bound)


def _pairs(items: list[str], option: str, form: str) -> dict[str, str]:
    from softprio.errors import ConfigError

    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise ConfigError(f"{option} {item!r}: expected {form}")
        out[name] = value
    return out


def _robot_of(path: str, points: dict[str, str], packages: dict[str, str], any_file: bool = False
              ) -> tuple[Any, Any, Any]:
    """The robot, start configuration and speed bound (the controller's ``max_joint_speed``, None for a robot
    file) of a scenario file (as ``softprio run`` starts it, warnings included), or of a URDF/xacro file with the
    given points or its leaf links."""
    from softprio.errors import ConfigError
    from softprio.robots import BUILTIN_ROBOTS, Robot, start_configuration
    from softprio.robots.urdf import leaf_links
    from softprio.scenarios import load_scenario_file
    from softprio.scenarios.problem import scenario_robot

    p = Path(path)
    if p.suffix.lower() == ".toml":
        import warnings

        from softprio.errors import PointNote

        sc = load_scenario_file(p)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PointNote)  # the table's own note says it
            if sc.q0 == "reference":  # the start softprio run finds on the references (it needs them: teaching)
                from softprio.scenarios import build_problem

                problem = build_problem(sc)
                return problem.robot, problem.q0, sc.controller.speed_bound
            robot, q0, _ = scenario_robot(sc, warn=True)
        return robot, q0, sc.controller.speed_bound
    if p.suffix.lower() in (".urdf", ".xacro"):
        if points:
            robot = Robot.from_urdf(p, points, packages=packages, xacro_any_file=any_file)
            return robot, start_configuration(robot), None
        usable = []
        for link in leaf_links(p, packages, any_file):
            try:
                Robot.from_urdf(p, {link: link}, packages=packages, xacro_any_file=any_file)
                usable.append(link)
            except SoftprioError as exc:
                console.print(Text(f"leaf link {link!r} left out: {exc}", style="dim"))
        if not usable:
            raise ConfigError(f"{path!r}: no leaf link of this URDF has a usable chain; name points with --point")
        robot = Robot.from_urdf(p, {link: link for link in usable}, packages=packages, xacro_any_file=any_file)
        return robot, start_configuration(robot), None
    raise ConfigError(f"{path!r}: expected a built-in robot {sorted(BUILTIN_ROBOTS)}, a scenario (.toml) or a URDF "
                      "(.urdf, .xacro) file")


def _print_robot(robot: Any, q0: Any, bound: Any = None) -> None:
    """The joints' table; ``bound``: a scenario's ``max_joint_speed`` (one number or one per joint), which caps the
    max-speed column as the controller caps the joints."""
    from rich import box

    speeds = np.asarray(robot.velocity_limits, dtype=float)
    caption = "units: rad, rad/s (prismatic: m, m/s); ±inf: no limit"
    if bound is not None:
        limit = np.asarray(bound, dtype=float)
        if limit.ndim and limit.shape != speeds.shape:
            from softprio.errors import ConfigError

            raise ConfigError(f"controller.max_joint_speed has {limit.shape[0]} bounds for the {robot.n_joints} "
                              f"joints of {robot.name!r}")
        speeds = np.minimum(speeds, np.broadcast_to(limit, speeds.shape))
        caption += "; max speed: the robot's limit or the scenario's max_joint_speed, the lower"
    title = Text(f"{robot.name}: {robot.n_joints} joints, points {', '.join(robot.point_names)}")
    table = Table(title=title, box=box.SIMPLE_HEAD, padding=(0, 1), caption=caption)
    table.add_column("joint", no_wrap=True)
    table.add_column("type", no_wrap=True)
    for col in ("lower", "upper", "max speed", "start q0"):
        table.add_column(col, justify="right", no_wrap=True)
    for j, jname in enumerate(robot.joint_names):
        lo, hi = robot.joint_limits[j]
        vel = speeds[j]
        speed = f"{vel:.4g}" if np.isfinite(vel) else "–"
        table.add_row(Text(jname), robot.joint_types[j], f"{lo:+.4f}", f"{hi:+.4f}", speed, f"{q0[j]:+.4f}")
    console.print(table)
    from softprio.robots.rank import point_note

    for point in robot.point_names:
        pos = robot.position(point, q0)
        console.print(f"  {point:<11} at q0: [{pos[0]:+.4f}, {pos[1]:+.4f}, {pos[2]:+.4f}] m", highlight=False,
                      markup=False)
        note = point_note(robot, point)
        if note is not None:
            console.print(Text(f"    {note}", style="dim"))


@app.command("list")
def list_scenarios() -> None:
    """List the built-in scenarios; 'softprio show NAME' prints one to copy."""
    from softprio.scenarios import builtin_scenario, scenario_names

    table = Table(title="built-in scenarios (softprio show NAME prints one)")
    table.add_column("name", no_wrap=True)
    table.add_column("robot", no_wrap=True)
    table.add_column("thesis", no_wrap=True)
    wide = console.width >= 120  # a narrow terminal gets the names whole and no descriptions
    if wide:
        table.add_column("description", ratio=1)
    for name in scenario_names():
        sc = builtin_scenario(name)
        cells = [Text(name), Text(sc.robot_name), Text(sc.thesis.result or "–")]
        table.add_row(*cells, *([Text(sc.description)] if wide else []))
    console.print(table)


@app.command()
def show(name: str = typer.Argument(..., help="a built-in scenario name (see 'softprio list')")) -> None:
    """Print a built-in scenario's TOML, to copy and edit: softprio show nao-balanced > my.toml"""
    from softprio.scenarios import builtin_scenario_text

    sys.stdout.write(builtin_scenario_text(name))


class _Display:
    """The progress display of a run: a bar for the learning and a line naming the current phase."""

    def __init__(self, quiet: bool, stack: ExitStack, what: str, total: int) -> None:
        self.bar: Any = None
        if quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = stack.enter_context(
            Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(),
                     TimeElapsedColumn(), TextColumn("{task.fields[phase]}", markup=False),
                     TextColumn("{task.fields[best]}", markup=False), console=console, transient=False)
        )
        self.task = self.bar.add_task(what, total=total, best="", phase="")

    def progress(self, done: int, budget: int, best: float) -> None:
        """Rollouts spent of the budget and the best feasible cost so far (inf: none feasible yet)."""
        if self.bar is not None:
            self.bar.update(self.task, completed=min(done, budget), total=budget,
                            best=f"best {best:.5g}" if np.isfinite(best) else "best: none feasible yet")

    def count(self, done: int, total: int, note: str) -> None:
        """Items done of a total (e.g. scenarios of a reproduction), with a note."""
        if self.bar is not None:
            self.bar.update(self.task, completed=min(done, total), total=total, best=note)

    def finish(self) -> None:
        """The bar full (a strict hierarchy spends one rollout, not the budget)."""
        if self.bar is not None:
            task = self.bar.tasks[0]
            self.bar.update(self.task, completed=task.total)

    def phase(self, name: str) -> None:
        if self.bar is not None:
            self.bar.update(self.task, phase=name)


@app.command()
def run(
    scenario: str = typer.Argument(..., help="a built-in scenario name (see 'softprio list') or a scenario TOML file"),
    out: Path = typer.Option(..., "--out", help="output directory"),
    seed: int | None = typer.Option(None, "--seed", min=0, max=2**32 - 1,
                                    help="the learner's seed: optimiser and the bound's starts (default: the "
                                         "scenario's seed); the teaching keeps its own (--set teaching_seed=N)"),
    max_evals: int | None = typer.Option(None, "--max-evals", min=1, max=10_000_000,
                                    help="rollout budget of the learning"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar, only the result line"),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures and report.html"),
    sets: list[str] = typer.Option([], "--set", help="KEY=VALUE: set a scenario key (dotted, e.g. "
                                   "priorities.n_rbf=8 or tasks.ee.gain=5), validated like the file; repeatable"),
    no_bound: bool = typer.Option(False, "--no-bound", help="skip the lower bound (about 1.5 s a tracking run)"),
    oracle: bool = typer.Option(False, "--oracle", help="also compute the trajectory-optimisation oracle (tracking "
                                "costs; a few seconds): the best joint trajectory found with no controller"),
    thesis: bool = typer.Option(False, "--thesis", help="learn as the thesis does: the priorities alone, at the tasks' "
                                "own gains, one resolution, no fallback to a strict hierarchy, by the restarted "
                                "(1+1)-CMA-ES with the papers' constants (learning.gains = false, learning.refine = 0, "
                                "learning.strict_fallback = false, optimizer.method = restarts, optimizer.constants = "
                                "paper)"),
) -> None:
    """Learn the priorities of one scenario; write result.json, trajectory.npz, run.log, figures and report.html.

    Exit status: 0 for a feasible result, 1 for an infeasible one, 2 for bad input, 130 after Ctrl-C.
    """
    from softprio.runs.run import run_scenario
    from softprio.scenarios import load_scenario
    from softprio.scenarios.overrides import apply_overrides, parse_assignment

    sc = load_scenario(scenario)
    overrides = dict(parse_assignment(item) for item in sets)
    if thesis:
        from softprio.scenarios.overrides import thesis_setting

        sc = thesis_setting(sc)
    sc = apply_overrides(sc, overrides, source=f"{scenario!r} with --set {' --set '.join(sets)}")
    with ExitStack() as stack:
        fixed = sc.controller.type == "strict" and not sc.learning.gains
        budget = 1 if fixed else (max_evals or sc.optimizer.max_evals)
        display = _Display(quiet, stack, sc.name, budget)
        record = run_scenario(sc, out, seed=seed, max_evals=max_evals, progress=display.progress,
                              figures=not no_figures, bound=not no_bound, phase=display.phase, oracle=oracle)
        display.finish()
    _print_record(record)
    raise typer.Exit(code=0 if record["feasible"] else 1)


def _print_record(record: dict[str, Any]) -> None:
    errs = ", ".join(f"{k} {v:.5g}" for k, v in record["errors"].items())
    status = "feasible" if record["feasible"] else "INFEASIBLE"
    violated = [c["name"] for c in record["constraints"] if not c["satisfied"]]
    extra = f" (violated: {', '.join(violated)})" if violated else ""
    console.print(f"{record['scenario']}: errors {errs}; cost {record['cost']:.5g}; {status}{extra}; "
                  f"{record['evaluations']} evaluations in {record['seconds']:.2f} s (the whole run "
                  f"{record.get('wall_seconds', float('nan')):.1f} s)", highlight=False, markup=False)
    console.print(comparison_line(record), highlight=False, markup=False)
    from softprio.runs.run import chatter_hint

    if (hint := chatter_hint(record)) is not None:
        console.print(f"  note: {hint}", highlight=False, markup=False)


def comparison_line(record: dict[str, Any]) -> str:
    """The learned cost beside the TTC baseline, the lower bound and the oracle (where computed), with ratios."""
    cost = float(record["cost"])
    parts = [f"learned {cost:.5g}"]
    base = record.get("baseline") or {}
    if base.get("cost") is not None:
        ttc = float(base["cost"])
        parts.append(f"TTC {ttc:.5g} ({' > '.join(base.get('order', []))}; learned/TTC "
                     f"{cost / ttc:.3g})" if ttc > 0 else f"TTC {ttc:.5g}")
    lb = record.get("lower_bound")
    parts.append(f"bound {float(lb['cost']):.5g} ({lb['kind']})" if lb else "bound not computed")
    oracle = record.get("oracle")
    if oracle:
        o = float(oracle["cost"])
        parts.append(f"oracle {o:.5g}" + (f" (learned/oracle {cost / o:.3g})" if o > 0 else ""))
    return "  compared: " + "; ".join(parts)


@app.command()
def reproduce(
    out: Path = typer.Option(..., "--out", help="output directory: one folder per scenario, summary.json/.md"),
    jobs: int | None = typer.Option(None, "--jobs", min=1, help="worker processes (default: CPUs)"),
    seed: int | None = typer.Option(None, "--seed", min=0, max=2**32 - 1,
                                    help="the learner's seed, for every scenario (default: each one's); the "
                                         "teaching keeps each scenario's own"),
    max_evals: int | None = typer.Option(None, "--max-evals", min=1, max=10_000_000,
                                    help="rollout budget per scenario"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures and report.html"),
    seeds: int = typer.Option(1, "--seeds", min=1, help="seeds per scenario: with N > 1, a sweep of N seeds each "
                              "(the scenario's seed and the next N - 1) and a summary of medians and spreads"),
    oracle: bool = typer.Option(False, "--oracle", help="also compute the trajectory-optimisation oracle of every "
                                "tracking scenario (the summary then shows cost/oracle)"),
) -> None:
    """Run every built-in scenario (the thesis's chapter 3, and the Panda's) and summarise them beside the thesis
    and the bounds.

    Exit status: 0 when every result is feasible, 1 when one is not (or a run failed), 2 for bad input, 130 after
    Ctrl-C (the scenarios that finished are summarised, marked partial).
    """
    from softprio.runs.reproduce import reproduce as run_all
    from softprio.scenarios import scenario_names

    if seeds > 1:
        if oracle:
            from softprio.errors import ConfigError

            raise ConfigError(f"--oracle cannot be combined with --seeds {seeds}: drop one of them")
        _reproduce_seeds(out, seeds, jobs, seed, max_evals, quiet, not no_figures)
    names = scenario_names()
    with ExitStack() as stack:
        display = _Display(quiet, stack, "scenarios", len(names))
        done = [0]

        feasible = [0]

        def on_done(record: dict[str, Any]) -> None:
            done[0] += 1
            feasible[0] += bool(record.get("feasible"))
            display.count(done[0], len(names), f"{feasible[0]} of {done[0]} feasible")
            if not quiet:
                _print_record(record)

        summary = run_all(out, jobs=jobs, seed=seed, max_evals=max_evals, figures=not no_figures, on_done=on_done,
                          oracle=oracle)
    console.print(f"{len(names)} scenarios in {summary['wall_seconds']:.1f} s; summary in {out / 'summary.md'}",
                  highlight=False, markup=False)
    raise typer.Exit(code=0 if all(r["feasible"] for r in summary["scenarios"]) else 1)


def _reproduce_seeds(out: Path, seeds: int, jobs: int | None, seed: int | None, max_evals: int | None, quiet: bool,
                     figures: bool) -> None:
    """``reproduce --seeds N``: the built-in scenarios as a sweep of N seeds each (see softprio.sweep.reproduce)."""
    from softprio.sweep.reproduce import reproduce_seeds

    with ExitStack() as stack:
        display = _SweepDisplay(quiet, stack)
        outcome, summary = reproduce_seeds(out, seeds, seed=seed, max_evals=max_evals, workers=jobs, figures=figures,
                                           on_start=display.start, on_run=display.run)
    _print_sweep_end(outcome, out, "summary.md")
    infeasible = sum(s["runs"] - s["feasible"] for s in summary["scenarios"])
    raise typer.Exit(code=0 if not outcome.failed and not infeasible else 1)


class _SweepDisplay:
    """The progress of a sweep: a bar over the runs to compute, with the number of failures."""

    def __init__(self, quiet: bool, stack: ExitStack) -> None:
        self.quiet, self.stack, self.done, self.failed = quiet, stack, 0, 0
        self.bar: Any = None

    def start(self, progress: Any) -> None:
        if progress.done_before:
            _say(f"{progress.done_before} of {progress.total} runs were finished before; computing the other "
                 f"{progress.to_compute}" if progress.to_compute else
                 f"all {progress.total} runs were finished before: nothing to compute")
        if self.quiet or not progress.to_compute:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        self.bar = self.stack.enter_context(
            Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(),
                     TimeElapsedColumn(), TextColumn("{task.fields[failed]}", markup=False), console=console,
                     transient=False)
        )
        self.task = self.bar.add_task(f"runs on {progress.workers} workers", total=progress.to_compute, failed="")

    def run(self, run: Any, output: Any) -> None:
        self.done += 1
        if not output.ok:
            self.failed += 1
            if not self.quiet:
                console.print(Text(f"failed: {run.scenario} ({run.setting}), seed {run.seed}: {output.error}"),
                              highlight=False)
        if self.bar is not None:
            self.bar.update(self.task, completed=self.done, failed=f"{self.failed} failed" if self.failed else "")


def _print_sweep_end(outcome: Any, out: Path, results: str) -> None:
    p = outcome.progress
    if p.to_compute:
        _say(f"{p.total} runs: {p.done_before} finished before, {p.computed} computed in {p.wall_seconds:.1f} s on "
             f"{p.workers} workers; results in {out / results}")
    failed = outcome.failed
    if failed:
        _say(f"{len(failed)} failed runs (their messages are in RUN_FOLDER/error.txt; a rerun tries them again):")
        for r in failed:
            _say(f"  {out / r['folder']}: {r['scenario']} ({r['setting']}), seed {r['seed']}: {r['error']}")


@app.command()
def sweep(
    spec: Path = typer.Argument(..., help="the sweep file (TOML): scenarios, seeds, the grid of settings, run options"),
    out: Path = typer.Option(..., "--out", help="output directory: runs/<run-id>/, sweep.json/.md/.csv, box plots"),
    workers: int | None = typer.Option(None, "--workers", min=1,
                                       help="worker processes of the embedded Dask cluster (default: CPUs)"),
    scheduler: str | None = typer.Option(None, "--scheduler",
                                         help="the address of a running Dask scheduler, e.g. tcp://HOST:8786, "
                                              "instead of an embedded cluster"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
) -> None:
    """Run every scenario x grid setting x seed of a sweep file on Dask; resume where a previous call stopped.

    Exit status: 0 when every run finished (feasible or not), 1 when a run failed, 2 for bad input, 130 after
    Ctrl-C or SIGTERM (the finished runs stay and are summarised, marked partial).
    """
    from softprio.errors import ConfigError
    from softprio.sweep import sweep_file

    if workers is not None and scheduler is not None:
        raise ConfigError("give --workers (an embedded cluster) or --scheduler (an existing one), not both")
    with ExitStack() as stack:
        display = _SweepDisplay(quiet, stack)
        outcome = sweep_file(spec, out, workers=workers, scheduler=scheduler, on_start=display.start,
                             on_run=display.run)
    _print_sweep_end(outcome, out, "sweep.md")
    raise typer.Exit(code=1 if outcome.failed else 0)


@app.command("compile")
def compile_cache() -> None:
    """Build softprio's compiled code ahead of time (numba's on-disk cache): the first run after installing then
    starts at once. For a robot PC image or a CI job."""
    from softprio.compiled import build_cache

    t0 = time.perf_counter()
    rows = build_cache(progress=_say)
    for r in rows:
        console.print(f"{r['part']}: {r['seconds']:.1f} s", highlight=False, markup=False)
    console.print(f"compiled code ready in {time.perf_counter() - t0:.1f} s", highlight=False, markup=False)


@app.command()
def execute(
    run_dir: Path = typer.Argument(..., help="a 'softprio run' output folder (result.json, trajectory.npz)"),
    out: Path = typer.Option(..., "--out", help="output directory: execution.json, figures, report.html, motion.gif"),
    push: list[str] = typer.Option([], "--push", help="POINT:FORCE_N@START_S+DURATION_S, e.g. ee:20@0.5+0.3 "
                                   "(a force pointing down) or ee:0,20,0@0.5+0.3 (a vector in N); once"),
    no_video: bool = typer.Option(False, "--no-video", help="skip motion.gif"),
    quiet: bool = typer.Option(False, "--quiet", help="only the result lines"),
) -> None:
    """Execute a learned run in MuJoCo: its controller in closed loop on the simulated joints, and the open-loop
    replay of its trajectory; with --push, both again under a push. Needs MuJoCo: the sim extra of the package.

    Exit status: 0 when done, 2 for bad input (or without MuJoCo, or an unstable simulation), 130 after Ctrl-C.
    """
    from softprio.errors import ConfigError
    from softprio.sim import execute_run, mujoco_version

    mujoco_version()  # says how to install MuJoCo, before any work
    if len(push) > 1:
        raise ConfigError(f"give --push once (one push per execution), got {len(push)}: {push}")
    doc = execute_run(run_dir, out, push=push[0] if push else None, video=not no_video,
                      say=None if quiet else _say)
    rows = [("kinematic", doc["kinematic"]), ("closed loop", doc["closed_loop"]), ("open loop", doc["open_loop"])]
    if doc["push"] is not None:
        rows += [("pushed, closed loop", doc["push"]["closed_loop"]),
                 ("pushed, open loop", doc["push"]["open_loop"])]
    if doc["model"]["mass_source"] == "density":
        _say("note: no link masses known for this robot: capsules of density 1000 kg/m³ stand in (give the URDF "
             "<inertial> elements for real ones)")
    for label, e in rows:
        if e.get("torque_saturated", 0.0) > 0:
            _say(f"note: {label}: an actuator was at its torque limit in {100 * e['torque_saturated']:.1f}% of the "
                 "physics steps")
    for label, e in rows:
        errs = ", ".join(f"{k} {v:.5g}" for k, v in e["errors"].items())
        final = ", ".join(f"{k} {1000 * v:.3g} mm" for k, v in e["final_distance"].items())
        held = all(c["satisfied"] for c in e["constraints"])
        cons = "" if not e["constraints"] else ("; constraints hold" if held else "; a constraint is violated")
        _say(f"{label}: errors {errs}; final distance {final}{cons}")
    if doc["video_note"]:
        _say(doc["video_note"])
    _say(f"MuJoCo {doc['mujoco_version']}; written to {out / 'execution.json'} in {doc['seconds']:.1f} s")


bench_app = typer.Typer(help="Speed benchmarks (ratios against peer libraries measured in the same run).",
                        invoke_without_command=True, no_args_is_help=False)
app.add_typer(bench_app, name="bench")


@bench_app.callback()
def _bench_default(ctx: typer.Context) -> None:
    """With no subcommand: the rollout benchmark."""
    if ctx.invoked_subcommand is None:
        bench_rollout(json_path=None, repeats=7)


def _say(message: str) -> None:
    console.print(message, highlight=False, markup=False)


def _check_json_path(json_path: Path | None) -> None:
    """Refuse a --json path that cannot be written, before a benchmark runs."""
    from softprio.errors import ConfigError

    if json_path is None:
        return
    if json_path.is_dir():
        raise ConfigError(f"--json {str(json_path)!r} is a folder; give a file name")
    parent = json_path.parent
    if not parent.is_dir():
        raise ConfigError(f"--json {str(json_path)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"--json {str(json_path)!r}: the folder {str(parent)!r} is not writable")


def _report_rows(key: str, rows: list[dict[str, Any]], table: str, json_path: Path | None) -> None:
    """Print a benchmark's table; with ``--json``, also write ``{key: rows}``."""
    console.print(table, highlight=False, soft_wrap=True, markup=False)
    if json_path is not None:
        from softprio.outputs import json_text

        json_path.write_text(json_text({key: rows}), encoding="utf-8")


@bench_app.command("rollout")
def bench_rollout(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    repeats: int = typer.Option(7, "--repeats", min=1, help="timing repeats (best is kept)"),
) -> None:
    """KUKA two-task OTC rollout, 200 steps: compiled kernel, numpy reference, Pinocchio and RTB loops."""
    from softprio.bench.rollout import format_rollout_table, run_rollout_benchmark

    _check_json_path(json_path)
    rows = run_rollout_benchmark(repeats=repeats, progress=_say)
    _report_rows("rollout", rows, format_rollout_table(rows), json_path)


@bench_app.command("load")
def bench_load(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    repeats: int = typer.Option(5, "--repeats", min=1, help="timed loads per scenario (the median is kept)"),
) -> None:
    """LearnedController.load on each built-in scenario's run folder (read from the folder alone)."""
    from softprio.bench.load import format_load_table, run_load_benchmark

    _check_json_path(json_path)
    rows = run_load_benchmark(repeats=repeats, progress=_say)
    _report_rows("load", rows, format_load_table(rows), json_path)


@bench_app.command("optim")
def bench_optim(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    seeds: int = typer.Option(11, "--seeds", min=1, help="runs per problem and optimiser"),
) -> None:
    """The eight constrained problems: our (1+1)-CMA-ES against pycma's fmin_con2, same starts."""
    from softprio.bench.optim import format_optim_table, run_optim_benchmark

    _check_json_path(json_path)
    rows = run_optim_benchmark(seeds=seeds, progress=_say)
    _report_rows("optim", rows, format_optim_table(rows), json_path)


@bench_app.command("learn")
def bench_learn(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    seeds: int = typer.Option(11, "--seeds", min=1, help="runs per scenario and optimiser (seeds 1..N)"),
    scenarios: list[str] = typer.Option([], "--scenarios", help="a built-in scenario (repeat for several; "
                                        "default: all)"),
    max_evals: int | None = typer.Option(None, "--max-evals", min=1, help="rollout budget per run (default: each "
                                         "scenario's optimizer.max_evals)"),
    threads: int | None = typer.Option(None, "--threads", min=1, max=256, help="softprio's threads (default: one "
                                       "per core; the results do not depend on it)"),
    method: str | None = typer.Option(None, "--method", help="softprio's search method for every scenario: auto, "
                                      "portfolio, population or restarts (default: each scenario's "
                                      "optimizer.method)"),
) -> None:
    """The built-in scenarios' learning: our learner against pycma's CMA-ES, same start, step size and rollouts."""
    from softprio.bench.learn import format_learn_table, run_learn_benchmark

    _check_json_path(json_path)
    rows = run_learn_benchmark(seeds=seeds, progress=_say, scenarios=scenarios or None, max_evals=max_evals,
                               threads=threads, method=method)
    _report_rows("learn", rows, format_learn_table(rows), json_path)


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int, file: Any = None,
                  line: str | None = None) -> None:
    Console(stderr=True).print(Text.assemble(("warning: ", "yellow"), str(message)), highlight=False, soft_wrap=True)


@bench_app.command("recordings")
def bench_recordings(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    n_recordings: int = typer.Option(10, "--recordings", min=2, help="recordings per format"),
    seconds: float = typer.Option(30.0, "--seconds", min=0.01, help="length of each recording [s]"),
    repeats: int = typer.Option(3, "--repeats", min=1, help="timing repeats (best is kept)"),
) -> None:
    """Load + forward kinematics of Panda joint-state recordings at 1 kHz, per format (NPZ, CSV, ROS 1/2 bags)."""
    from softprio.bench.recordings import format_recordings_table, run_recordings_benchmark

    _check_json_path(json_path)
    rows = run_recordings_benchmark(n_recordings=n_recordings, seconds=seconds, repeats=repeats, progress=_say)
    _report_rows("recordings", rows, format_recordings_table(rows), json_path)


@bench_app.command("sweep")
def bench_sweep(
    json_path: Path | None = typer.Option(None, "--json", help="also write the rows as JSON"),
    n_runs: int = typer.Option(40, "--runs", min=2, help="runs per measurement"),
    scenario: str = typer.Option("nao-balanced", "--scenario", help="the built-in scenario to run"),
    workers: int = typer.Option(2, "--workers", min=2, help="workers to compare with 1"),
) -> None:
    """Sweeps on the embedded Dask cluster: throughput on 1 and N workers, and the overhead per run against the
    same runs in this process."""
    from softprio.bench.sweep import format_sweep_table, run_sweep_benchmark

    _check_json_path(json_path)
    rows = run_sweep_benchmark(n_runs=n_runs, scenario=scenario, workers=workers, progress=_say)
    _report_rows("sweep", rows, format_sweep_table(rows), json_path)


def _interrupted(exc: BaseException | None = None) -> None:
    from softprio.interrupts import quiet_exit

    quiet_exit(exc if exc is not None else KeyboardInterrupt())


def _error_line(message: str) -> None:
    Console(stderr=True).print(Text.assemble(("error: ", "red"), message), highlight=False, soft_wrap=True)


def main() -> None:
    """Console-script entry point.

    Exit status: 0 success (``run``/``reproduce``: feasible), 1 an infeasible result, 2 bad input (a package error
    or a usage error, as a one-line message), 130 after Ctrl-C and 143 after SIGTERM (one line, "interrupted" or
    "terminated").
    """
    from softprio.interrupts import install_handlers

    install_handlers()
    warnings.showwarning = _show_warning
    try:
        code = app(standalone_mode=False)
    except KeyboardInterrupt as exc:
        _interrupted(exc)
    except SoftprioError as exc:
        from softprio.interrupts import interrupted

        if interrupted():
            _interrupted(exc)
        _error_line(str(exc))
        sys.exit(2)
    except Exception as exc:
        from softprio.interrupts import interrupted

        if interrupted():  # a library turned the interrupt into an error of its own
            _interrupted(exc)
        if hasattr(exc, "format_message") and hasattr(exc, "exit_code"):  # a usage error of the parser
            ctx = getattr(exc, "ctx", None)
            command = ctx.command_path if ctx is not None else "softprio"
            _error_line(f"{exc.format_message()} (see '{command} --help')")
            sys.exit(int(exc.exit_code))
        raise
    from softprio.interrupts import finish, work_done

    work_done()
    if code == 130:  # the parser turned a Ctrl-C into its exit status
        _interrupted()
    finish(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
