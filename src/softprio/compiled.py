"""The compiled code (numba) built ahead of time: what ``softprio compile`` runs.

softprio's numeric core is compiled by numba on first use and cached on disk (``__pycache__`` beside the modules,
or ``NUMBA_CACHE_DIR``). The first run after installing therefore compiles for most of a minute (position tasks:
the rollout kernel, the optimiser, the bound, the oracle and the online step, 45 s measured on a 2-core machine)
and about as long again for the first orientation, pose or posture task (the general kernel, 47 s); later runs load
the cache in well under a second.
:func:`build_cache` runs each compiled part once on a tiny problem, so that a robot PC image or a CI job pays the
compile once, at install time, and the first real run starts at once.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _position_parts(tmp: Any) -> None:
    """The rollout kernel, priorities, kinematics, the bound and the oracle (one tiny learned run), then the online
    step (loading that run)."""
    from softprio.deploy import LearnedController
    from softprio.runs.run import run_scenario
    from softprio.scenarios import parse_scenario

    sc = parse_scenario({
        "name": "compile", "robot": "kuka_lwr4", "n_steps": 10,
        "tasks": [{"name": "ee", "point": "ee", "type": "tracking", "reference": "kuka-ee"},
                  {"name": "elbow", "point": "elbow", "type": "tracking", "reference": "kuka-elbow"}],
        "cost": {"tasks": ["ee", "elbow"]}, "optimizer": {"max_evals": 3}})
    run_scenario(sc, tmp / "run", figures=False, bound=True, oracle=True)
    LearnedController.load(tmp / "run")


def _general_parts(tmp: Any) -> None:
    """The general kernel (orientation, pose and posture tasks) and its online step."""
    from softprio.control import OTC
    from softprio.deploy import LearnedController
    from softprio.priorities import PriorityProfile
    from softprio.robots import kuka_lwr4, start_configuration
    from softprio.rollout import RolloutPlan
    from softprio.tasks import PoseTask, PostureTask

    robot = kuka_lwr4()
    q0 = start_configuration(robot)
    tasks: list[Any] = [PoseTask("ee"), PostureTask(q0[:3].copy(), joints=(0, 1, 2))]
    plan = RolloutPlan(robot, tasks, OTC(), q0, 0.01, 5, PriorityProfile(2, 3))
    plan.run(np.zeros(plan.n_params))
    LearnedController(plan, np.zeros(plan.n_params))


def _recording_parts(tmp: Any) -> None:
    """Forward kinematics of recordings (the batched chains)."""
    from softprio.robots import kuka_lwr4
    from softprio.robots.batch import chain_positions

    chain = kuka_lwr4().chain("ee")
    chain_positions(np.zeros((3, chain.n_chain_joints)), chain.fixed, chain.offsets, chain.prismatic,
                    chain.multipliers)


PARTS: dict[str, Callable[[Any], None]] = {
    "rollout kernel, bound, oracle and online step": _position_parts,
    "general kernel (orientation, pose, posture)": _general_parts,
    "recordings' forward kinematics": _recording_parts,
}


def build_cache(progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Run every compiled part once (compiling it where the cache is empty); returns ``{"part", "seconds"}`` rows."""
    import warnings

    from softprio.outputs import scratch_folder

    rows = []
    with scratch_folder() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, part in PARTS.items():
            if progress is not None:
                progress(f"{name} ...")
            t0 = time.perf_counter()
            part(tmp)
            rows.append({"part": name, "seconds": time.perf_counter() - t0})
    return rows
