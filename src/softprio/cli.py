"""The ``softprio`` command line: parse, call the library, print. No logic of its own."""

from __future__ import annotations

import os
import signal
import sys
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
    robot, q0 = _robot_of(path, _pairs(point, "--point", "NAME=LINK"), _pairs(package, "--package", "NAME=FOLDER"))
    _print_robot(robot, q0)


def _pairs(items: list[str], option: str, form: str) -> dict[str, str]:
    from softprio.errors import ConfigError

    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise ConfigError(f"{option} {item!r}: expected {form}")
        out[name] = value
    return out


def _robot_of(path: str, points: dict[str, str], packages: dict[str, str]) -> tuple[Any, Any]:
    """The robot and start configuration of a scenario file (as ``softprio run`` starts it, warnings included), or
    of a URDF/xacro file with the given points or its leaf links."""
    from softprio.errors import ConfigError
    from softprio.robots import BUILTIN_ROBOTS, Robot, start_configuration
    from softprio.robots.urdf import leaf_links
    from softprio.scenarios import load_scenario_file
    from softprio.scenarios.problem import scenario_robot

    p = Path(path)
    if p.suffix.lower() == ".toml":
        sc = load_scenario_file(p)
        robot, q0, _ = scenario_robot(sc, warn=True)
        return robot, q0
    if p.suffix.lower() in (".urdf", ".xacro"):
        if points:
            robot = Robot.from_urdf(p, points, packages=packages)
            return robot, start_configuration(robot)
        usable = []
        for link in leaf_links(p, packages):
            try:
                Robot.from_urdf(p, {link: link}, packages=packages)
                usable.append(link)
            except SoftprioError as exc:
                console.print(Text(f"leaf link {link!r} left out: {exc}", style="dim"))
        if not usable:
            raise ConfigError(f"{path!r}: no leaf link of this URDF has a usable chain; name points with --point")
        robot = Robot.from_urdf(p, {link: link for link in usable}, packages=packages)
        return robot, start_configuration(robot)
    raise ConfigError(f"{path!r}: expected a built-in robot {sorted(BUILTIN_ROBOTS)}, a scenario (.toml) or a URDF "
                      "(.urdf, .xacro) file")


def _print_robot(robot: Any, q0: Any) -> None:
    from rich import box

    title = Text(f"{robot.name}: {robot.n_joints} joints, points {', '.join(robot.point_names)}")
    table = Table(title=title, box=box.SIMPLE_HEAD, padding=(0, 1),
                  caption="units: rad, rad/s (prismatic: m, m/s); ±inf: no limit")
    table.add_column("joint", no_wrap=True)
    table.add_column("type", no_wrap=True)
    for col in ("lower", "upper", "max speed", "start q0"):
        table.add_column(col, justify="right", no_wrap=True)
    for j, jname in enumerate(robot.joint_names):
        lo, hi = robot.joint_limits[j]
        vel = robot.velocity_limits[j]
        speed = f"{vel:.4g}" if np.isfinite(vel) else "–"
        table.add_row(Text(jname), robot.joint_types[j], f"{lo:+.4f}", f"{hi:+.4f}", speed, f"{q0[j]:+.4f}")
    console.print(table)
    for point in robot.point_names:
        pos = robot.position(point, q0)
        console.print(f"  {point:<11} at q0: [{pos[0]:+.4f}, {pos[1]:+.4f}, {pos[2]:+.4f}] m", highlight=False,
                      markup=False)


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
                     TextColumn("best {task.fields[best]}", markup=False), console=console, transient=False)
        )
        self.task = self.bar.add_task(what, total=total, best="–", phase="")

    def progress(self, done: int, budget: int, best: float) -> None:
        if self.bar is not None:
            self.bar.update(self.task, completed=min(done, budget), total=budget,
                            best=f"{best:.5g}" if np.isfinite(best) else "infeasible")

    def phase(self, name: str) -> None:
        if self.bar is not None:
            self.bar.update(self.task, phase=name)


@app.command()
def run(
    scenario: str = typer.Argument(..., help="a built-in scenario name (see 'softprio list') or a scenario TOML file"),
    out: Path = typer.Option(..., "--out", help="output directory"),
    seed: int | None = typer.Option(None, "--seed", min=0, max=2**32 - 1,
                                    help="optimiser seed (default: the scenario's)"),
    max_evals: int | None = typer.Option(None, "--max-evals", min=1, help="rollout budget of the learning"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar, only the result line"),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures and report.html"),
) -> None:
    """Learn the priorities of one scenario; write result.json, trajectory.npz, run.log, figures and report.html.

    Exit status: 0 for a feasible result, 1 for an infeasible one, 2 for bad input, 130 after Ctrl-C.
    """
    from softprio.scenarios import load_scenario
    from softprio.scenarios.runner import run_scenario

    sc = load_scenario(scenario)
    with ExitStack() as stack:
        display = _Display(quiet, stack, sc.name, max_evals or sc.optimizer.max_evals)
        record = run_scenario(sc, out, seed=seed, max_evals=max_evals, progress=display.progress,
                              figures=not no_figures, phase=display.phase)
    _print_record(record)
    raise typer.Exit(code=0 if record["feasible"] else 1)


def _print_record(record: dict[str, Any]) -> None:
    errs = ", ".join(f"{k} {v:.5g}" for k, v in record["errors"].items())
    status = "feasible" if record["feasible"] else "INFEASIBLE"
    violated = [c["name"] for c in record["constraints"] if not c["satisfied"]]
    extra = f" (violated: {', '.join(violated)})" if violated else ""
    console.print(f"{record['scenario']}: errors {errs}; cost {record['cost']:.5g}; {status}{extra}; "
                  f"{record['evaluations']} evaluations in {record['seconds']:.2f} s", highlight=False, markup=False)


@app.command()
def reproduce(
    out: Path = typer.Option(..., "--out", help="output directory: one folder per scenario, summary.json/.md"),
    jobs: int | None = typer.Option(None, "--jobs", min=1, help="worker processes (default: CPUs)"),
    seed: int | None = typer.Option(None, "--seed", min=0, max=2**32 - 1,
                                    help="optimiser seed for every scenario (default: each one's)"),
    max_evals: int | None = typer.Option(None, "--max-evals", min=1, help="rollout budget per scenario"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
    no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures and report.html"),
) -> None:
    """Run every built-in scenario (the thesis's chapter 3, and the Panda's) and summarise them beside the thesis
    and the bounds.

    Exit status: 0 when every result is feasible, 1 when one is not, 2 for bad input, 130 after Ctrl-C (the
    scenarios that finished are summarised, marked partial).
    """
    from softprio.scenarios import scenario_names
    from softprio.scenarios.runner import reproduce as run_all

    names = scenario_names()
    with ExitStack() as stack:
        display = _Display(quiet, stack, "scenarios", len(names))
        done = [0]

        def on_done(record: dict[str, Any]) -> None:
            done[0] += 1
            display.progress(done[0], len(names), float("nan"))
            if not quiet:
                _print_record(record)

        summary = run_all(out, jobs=jobs, seed=seed, max_evals=max_evals, figures=not no_figures, on_done=on_done)
    console.print(f"{len(names)} scenarios in {summary['wall_seconds']:.1f} s; summary in {out / 'summary.md'}",
                  highlight=False, markup=False)
    raise typer.Exit(code=0 if all(r["feasible"] for r in summary["scenarios"]) else 1)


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


def _interrupted() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C during the shutdown: no traceback
    Console(stderr=True).print(Text("interrupted", style="yellow"), highlight=False)
    sys.exit(130)


def main() -> None:
    """Console-script entry point.

    Exit status: 0 success (``run``/``reproduce``: feasible), 1 an infeasible result, 2 bad input (a package error
    or a usage error, as a one-line message), 130 after Ctrl-C (one line, "interrupted").
    """
    warnings.showwarning = _show_warning
    try:
        code = app(standalone_mode=False)
    except KeyboardInterrupt:
        _interrupted()
    except SoftprioError as exc:
        Console(stderr=True).print(Text.assemble(("error: ", "red"), str(exc)), highlight=False, soft_wrap=True)
        sys.exit(2)
    except Exception as exc:
        if hasattr(exc, "show") and hasattr(exc, "exit_code"):  # a usage error of the command line parser
            exc.show()
            sys.exit(int(exc.exit_code))
        raise
    if code == 130:  # the parser turned a Ctrl-C into its exit status
        _interrupted()
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
