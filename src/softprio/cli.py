"""The ``softprio`` command line: parse, call the library, print. No logic of its own."""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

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
def robots() -> None:
    """List the built-in robots, their joints, limits and points at the start configuration."""
    from softprio.robots import BUILTIN_ROBOTS

    for name, factory in BUILTIN_ROBOTS.items():
        robot = factory()
        table = Table(title=f"{name}: {robot.n_joints} joints, points {', '.join(robot.point_names)}")
        table.add_column("joint")
        table.add_column("lower \\[rad]", justify="right")
        table.add_column("upper \\[rad]", justify="right")
        for jname, (lo, hi) in zip(robot.joint_names, robot.joint_limits, strict=True):
            table.add_row(jname, f"{lo:+.5f}", f"{hi:+.5f}")
        console.print(table)
        q0 = np.clip(np.zeros(robot.n_joints), robot.joint_limits[:, 0], robot.joint_limits[:, 1])
        for point in robot.point_names:
            p = robot.position(point, q0)
            console.print(f"  {point:<11} at q0: [{p[0]:+.4f}, {p[1]:+.4f}, {p[2]:+.4f}] m")


def main() -> None:
    """Console-script entry point: a package error becomes a one-line message and exit status 2."""
    try:
        app()
    except SoftprioError as exc:
        Console(stderr=True).print(f"[red]error:[/red] {exc}", highlight=False, soft_wrap=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
