"""Recording benchmark: load plus forward kinematics of joint-state recordings, per file format.

The workload of the goal: ``n_recordings`` recordings of ``seconds`` s at ``rate`` Hz of the 7-joint Panda (a smooth
motion from its ready pose), written once per format into a temporary folder — NPZ, CSV, a ROS 1 bag, ROS 2 bags
with sqlite3 and with MCAP storage (rosbags' own writers) — then read with :func:`softprio.demos.load_recordings`
and turned into the demonstrations of both points (``ee`` and ``elbow``) with
:meth:`~softprio.demos.JointRecordings.point_demonstrations`. One timed repeat is load + FK of all recordings; the
best of ``repeats`` is reported, after a warm-up that compiles the batched forward kinematics. The goal is 1 s for
10 recordings of 30 s at 1 kHz.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from softprio.bench.table import aligned
from softprio.demos.recordings import load_recordings, save_recording_csv, write_joint_state_bag
from softprio.errors import InputError
from softprio.robots import panda
from softprio.robots.builtin import PANDA_READY

FORMATS: tuple[str, ...] = ("npz", "csv", "ros1", "ros2-sqlite3", "ros2-mcap")
#: Goal for the default workload [s].
GOAL_SECONDS = 1.0

Progress = Callable[[str], None]


def _motion(n: int, rate: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 1000.0 + np.arange(n) / rate
    amp = rng.uniform(-0.3, 0.3, 7)
    q = np.asarray(PANDA_READY) + np.sin(2 * np.pi * (t - t[0]) / max(t[-1] - t[0], 1e-9))[:, None] * amp
    return t, q


def _write(fmt: str, folder: Path, i: int, t: np.ndarray, q: np.ndarray, names: list[str]) -> None:
    if fmt == "npz":
        np.savez(folder / f"rec{i}.npz", t=t, q=q, joint_names=np.array(names))
    elif fmt == "csv":
        save_recording_csv(folder / f"rec{i}.csv", t, q, names)
    elif fmt == "ros1":
        write_joint_state_bag(folder / f"rec{i}.bag", t, q, names, ros=1)
    else:
        write_joint_state_bag(folder / f"rec{i}", t, q, names, ros=2, storage=fmt.split("-")[1])


def run_recordings_benchmark(
    n_recordings: int = 10,
    seconds: float = 30.0,
    rate: float = 1000.0,
    formats: tuple[str, ...] = FORMATS,
    repeats: int = 3,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Time load + FK per format; rows ``{format, recordings, samples, write_s, load_fk_s, goal_s}``.

    ``goal_s`` is the goal scaled to the workload (1 s per 10 × 30 s × 1 kHz samples).
    """
    for name in formats:
        if name not in FORMATS:
            raise InputError(f"unknown format {name!r}; expected some of {list(FORMATS)}")
    if n_recordings < 2 or seconds <= 0 or rate <= 0 or repeats < 1:
        raise InputError("need n_recordings >= 2, seconds > 0, rate > 0, repeats >= 1")
    say: Progress = progress if progress is not None else (lambda _m: None)
    robot = panda()
    names = robot.joint_names
    n = round(seconds * rate)
    motions = [_motion(n, rate, i) for i in range(n_recordings)]
    samples = n * n_recordings
    goal = GOAL_SECONDS * samples / (10 * 30_000)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="softprio-bench-") as tmp:
        for fmt in formats:
            folder = Path(tmp) / fmt
            folder.mkdir()
            t0 = time.perf_counter()
            for i, (t, q) in enumerate(motions):
                _write(fmt, folder, i, t, q, names)
            write_s = time.perf_counter() - t0

            def work(source: Path = folder) -> None:
                rec = load_recordings(source, robot)
                for point in ("ee", "elbow"):
                    rec.point_demonstrations(point)

            work()  # warm-up: compiled FK, imports
            best = np.inf
            for _ in range(repeats):
                t0 = time.perf_counter()
                work()
                best = min(best, time.perf_counter() - t0)
            row = {"format": fmt, "recordings": n_recordings, "samples": samples, "write_s": write_s,
                   "load_fk_s": float(best), "goal_s": goal}
            rows.append(row)
            say(f"{fmt}: load + FK of {samples} samples in {best:.3f} s (goal {goal:.3f} s)")
    return rows


def format_recordings_table(rows: list[dict[str, Any]]) -> str:
    """A plain-text table of :func:`run_recordings_benchmark` rows with the ratio to the goal."""
    lines = [("format", "recordings", "samples", "load+FK [s]", "x goal")]
    for r in rows:
        lines.append((r["format"], str(r["recordings"]), str(r["samples"]), f"{r['load_fk_s']:.3f}",
                      f"{r['load_fk_s'] / r['goal_s']:.2f}"))
    out = aligned(lines)
    out.append("load+FK: best of the repeats, both points (ee, elbow) of the Panda; x goal: that time over the goal "
               f"of {GOAL_SECONDS:g} s per 10 recordings of 30 s at 1 kHz (below 1 meets it)")
    return "\n".join(out)
