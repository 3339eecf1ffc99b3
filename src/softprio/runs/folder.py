"""The run folder's format, and its one owner: what ``softprio run`` stores, and how a run is read back from it
alone (the run folder is a portable controller).

A run folder (written whole, then swapped in, and checked by :mod:`softprio.outputs`) holds:

- ``result.json`` (:data:`RESULT_FILE`): the record of the run: scenario, errors per task (``units`` gives "m" or
  "rad" per task, :func:`task_unit`; ``angle_errors`` the summed angle errors of orientation and pose tasks [rad];
  ``errors_per_step`` the mean and largest error of one step, for a reaching task to its minimum-jerk path), cost,
  feasible, constraints (name, value, satisfied), evaluations, seconds, seed; the B-level metrics, the TTC baseline,
  the lower bound, the oracle, the thesis's numbers, the learned parameters and gains; ``spec``, the scenario as given
  (:func:`scenario_spec`); ``written_by``; and ``files``, the names of every file of the run (strict JSON:
  non-finite numbers are ``null``);
- ``trajectory.npz`` (:data:`TRAJECTORY_FILE`): the rollout (times, q, q̇, points, references, priorities α, the
  learned parameters, task and joint names; rotations where a task has an orientation), to replay open loop;
- ``run.log`` (:data:`LOG_FILE`): the phases with their durations, and every warning raised on the way;
- figures (PNG) and ``report.html`` (:data:`REPORT_FILE`, :mod:`softprio.report`), unless asked not to;
- ``controller.npz``: **everything the learned controller needs**, so that the folder works on a computer that has
  none of the scenario's sources (URDF, recordings, reference files) and fits nothing again:

  - ``meta``: JSON text — the format (:data:`CONTROLLER_FORMAT`, :data:`CONTROLLER_VERSION`), the robot's name,
    joint names, points and source, each task's type and scalar settings, the scenario (for the controller's
    settings, the cost and the constraints), the constraint names;
  - the robot as used: per point its chain (fixed transforms, offsets, joint indices, prismatic flags,
    multipliers), joint limits, velocity and effort limits, and the bodies' inertials (for the physics model);
  - every task's arrays on the control grid (tracking references after teaching, targets, key orientations,
    posture references); the start configuration ``q0``; the learned parameters; the feature points' centres.

:func:`load_run` checks the folder's integrity first (:func:`softprio.outputs.verify`), then rebuilds the
:class:`~softprio.scenarios.problem.Problem` from ``controller.npz`` and checks that a rollout with the stored
parameters reproduces ``trajectory.npz``. A folder of another format version, or one whose arrays were edited, is
refused with one line.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.errors import ConfigError
from softprio.outputs import json_text
from softprio.scenarios.schema import Scenario

Array = NDArray[np.float64]

#: The record, the rollout, the log and the report of a run folder.
RESULT_FILE = "result.json"
TRAJECTORY_FILE = "trajectory.npz"
LOG_FILE = "run.log"
REPORT_FILE = "report.html"
#: The file of the controller in a run folder, and its format.
CONTROLLER_FILE = "controller.npz"
CONTROLLER_FORMAT = "softprio-controller"
CONTROLLER_VERSION = 1
#: Largest joint difference [rad, m] between a run's trajectory.npz and the stored controller rolled out again.
REPLAY_TOLERANCE = 1e-6


# -- writing -------------------------------------------------------------------------------------------------------


def scenario_spec(scenario: Scenario) -> dict[str, Any]:
    """The validated scenario as JSON data (the keys it was given, after any overrides) and ``base_dir``, the
    absolute folder its relative paths start from: what :func:`spec_scenario` reads back."""
    return {**json.loads(scenario.model_dump_json(exclude_unset=True)),
            "base_dir": str(Path(scenario.base_dir).resolve())}


def spec_scenario(spec: Any, where: str) -> Scenario:
    """The scenario of a run's ``result.json`` ``"spec"`` (see :func:`scenario_spec`); a ConfigError naming
    ``where`` if it is not a valid scenario."""
    from pydantic import ValidationError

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


def write_trajectory(folder: Path, problem: Any, result: Any) -> Path:
    """Write ``folder/trajectory.npz``: the rollout of ``result`` (a :class:`~softprio.scenarios.learn.LearnResult`
    of ``problem``); returns its path."""
    r = result.rollout
    frames: dict[str, Any] = {}
    if r.rotations is not None:  # orientation, pose or posture tasks
        frames = {"rotations": r.rotations, "rotation_references": problem.plan.rotation_references,
                  "angle_errors": r.angle_errors}
    path = folder / TRAJECTORY_FILE
    np.savez_compressed(
        path, times=r.times, q=r.q, qdot=r.qdot, points=r.points, references=r.references, alpha=r.alpha,
        params=result.params, task_names=np.array(problem.task_names), joint_names=np.array(problem.robot.joint_names),
        **frames,
    )  # fmt: skip
    return path


def write_record(folder: Path, record: dict[str, Any], log: list[str]) -> None:
    """Write ``run.log`` (one line each) and, last, ``result.json``: ``record`` with ``written_by`` and ``files``
    (every file the folder then holds, itself included) set."""
    record["written_by"] = "softprio"
    (folder / LOG_FILE).write_text("\n".join(log) + "\n", encoding="utf-8")
    files = sorted(p.name for p in folder.iterdir() if p.is_file())
    record["files"] = [*files, RESULT_FILE]
    (folder / RESULT_FILE).write_text(json_text(record), encoding="utf-8")


def controller_arrays(problem: Any, params: Array | None) -> dict[str, NDArray[Any]]:
    """The arrays of ``controller.npz`` for ``problem`` (a :class:`~softprio.scenarios.problem.Problem`) and its
    learned ``params`` (None for a strict hierarchy); see the module docstring."""
    robot = problem.robot
    arrays: dict[str, NDArray[Any]] = {
        "robot.joint_limits": np.asarray(robot.joint_limits, dtype=float),
        "robot.velocity_limits": np.asarray(robot.velocity_limits, dtype=float),
        "robot.effort_limits": np.asarray(robot.effort_limits, dtype=float),
        "q0": np.asarray(problem.q0, dtype=float),
        "params": np.zeros(0) if params is None else np.asarray(params, dtype=float),
        "cost_index": np.asarray(problem.cost_index, dtype=np.int64),
        "cost_weights": np.asarray(problem.cost_weights, dtype=float),
    }
    for p, chain in enumerate(robot.points.values()):
        for attr in ("fixed", "offsets", "joint_indices", "prismatic", "multipliers"):
            arrays[f"point{p}.{attr}"] = np.asarray(getattr(chain, attr))
    for j, (mass, com, inertia) in robot.inertials.items():
        arrays[f"inertial{j}"] = np.concatenate([[mass], np.asarray(com).ravel(), np.asarray(inertia).ravel()])
    tasks_meta = []
    for i, task in enumerate(problem.tasks):
        settings: dict[str, Any] = {}
        for f in dataclasses.fields(task):
            if not f.init:
                continue
            value = getattr(task, f.name)
            if isinstance(value, np.ndarray):
                arrays[f"task{i}.{f.name}"] = np.asarray(value, dtype=float)
                settings[f.name] = {"array": f"task{i}.{f.name}"}
            else:
                settings[f.name] = list(value) if isinstance(value, tuple) else value
        tasks_meta.append({"type": type(task).__name__, "settings": settings})
    for name, path in problem.nominal.items():
        arrays[f"nominal.{problem.task_names.index(name)}"] = np.asarray(path, dtype=float)
    for j, (center, radius) in problem._centers.items():
        arrays[f"center{j}"] = np.concatenate([np.asarray(center, dtype=float), [radius]])
    meta = {
        "format": CONTROLLER_FORMAT,
        "version": CONTROLLER_VERSION,
        "robot": {"name": robot.name, "joint_names": list(robot.joint_names), "n_joints": robot.n_joints,
                  "points": list(robot.points), "source": robot.source, "inertials": sorted(robot.inertials)},
        "tasks": tasks_meta,
        "scenario": scenario_spec(problem.scenario),
        "constraint_names": list(problem.constraint_names),
        "centers": sorted(problem._centers),
        "nominal": [problem.task_names.index(n) for n in problem.nominal],
    }
    arrays["meta"] = np.array(json_text(meta))
    return arrays


def write_controller(folder: Path, problem: Any, params: Array | None) -> Path:
    """Write ``folder/controller.npz`` (see the module docstring); returns its path."""
    path = folder / CONTROLLER_FILE
    np.savez_compressed(path, **controller_arrays(problem, params))  # type: ignore[arg-type]
    return path


# -- reading -------------------------------------------------------------------------------------------------------


def _meta(arrays: dict[str, NDArray[Any]], where: str) -> dict[str, Any]:
    raw = arrays.get("meta")
    if raw is None or raw.shape != () or raw.dtype.kind != "U":
        raise ConfigError(f"{where} has no 'meta' record: it was not written by softprio")
    try:
        meta = json.loads(str(raw))
    except ValueError:
        raise ConfigError(f"{where}: its 'meta' record is not JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != CONTROLLER_FORMAT:
        raise ConfigError(f"{where} is not a softprio controller")
    if meta.get("version") != CONTROLLER_VERSION:
        raise ConfigError(f"{where} was written in controller format {meta.get('version')!r}; this softprio reads "
                          f"version {CONTROLLER_VERSION}: run it again with this version")
    return meta


def problem_from_controller(arrays: dict[str, NDArray[Any]], where: str) -> tuple[Any, Array | None]:
    """The :class:`~softprio.scenarios.problem.Problem` and learned parameters stored in ``controller.npz``'s
    ``arrays``: nothing is read from the scenario's sources and nothing is fitted."""
    from softprio.priorities import PriorityProfile
    from softprio.robots.chain import SerialChain
    from softprio.robots.robot import Robot
    from softprio.rollout import RolloutPlan
    from softprio.scenarios.problem import Problem, _controller
    from softprio.tasks import OrientationTask, PoseTask, PostureTask, ReachingTask, TrackingTask

    meta = _meta(arrays, where)
    kinds: dict[str, Any] = {c.__name__: c for c in (TrackingTask, ReachingTask, OrientationTask, PoseTask,
                                                     PostureTask)}

    def arr(key: str) -> NDArray[Any]:
        if key not in arrays:
            raise ConfigError(f"{where} has no array {key!r}")
        return arrays[key]

    try:
        rmeta = meta["robot"]
        points = {name: SerialChain(arr(f"point{p}.fixed"), arr(f"point{p}.offsets"), arr(f"point{p}.joint_indices"),
                                    arr(f"point{p}.prismatic"), arr(f"point{p}.multipliers"))
                  for p, name in enumerate(rmeta["points"])}
        inertials = {}
        for j in rmeta["inertials"]:
            v = arr(f"inertial{j}")
            inertials[int(j)] = (float(v[0]), v[1:4].copy(), v[4:13].reshape(3, 3).copy())
        robot = Robot(rmeta["name"], points, arr("robot.joint_limits"), rmeta["joint_names"], rmeta["n_joints"],
                      arr("robot.velocity_limits"), arr("robot.effort_limits"), source=rmeta["source"],
                      inertials=inertials)
        tasks = []
        for task in meta["tasks"]:
            settings: dict[str, Any] = {k: (arr(v["array"]) if isinstance(v, dict) else v)
                                        for k, v in task["settings"].items()}
            if "joints" in settings and isinstance(settings["joints"], list):
                settings["joints"] = tuple(settings["joints"])
            tasks.append(kinds[task["type"]](**settings))
        scenario = spec_scenario(meta["scenario"], where)
        names = [t.name for t in tasks]
        q0 = arr("q0")
        pr = scenario.priorities
        profile = PriorityProfile(len(tasks), pr.n_rbf, pr.width, pr.scale, pr.shift, pr.bound)
        plan = RolloutPlan(robot, tasks, _controller(scenario, names), q0, scenario.dt, scenario.n_steps, profile)
        centers = {int(j): (arr(f"center{j}")[:3].copy(), float(arr(f"center{j}")[3])) for j in meta["centers"]}
        nominal = {names[int(i)]: arr(f"nominal.{i}") for i in meta["nominal"]}
        problem = Problem(scenario=scenario, robot=robot, q0=q0, tasks=tasks, plan=plan, nominal=nominal, teaching={},
                          features={}, constraint_names=list(meta["constraint_names"]),
                          cost_index=arr("cost_index").astype(np.int64), cost_weights=arr("cost_weights"),
                          _centers=centers)
    except ConfigError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:  # a record that is not softprio's
        raise ConfigError(f"{where} is not a whole softprio controller: {type(exc).__name__}: {exc}") from None
    params = arr("params")
    if plan.controller.uses_priorities:
        if params.shape != (plan.n_params,) or not np.all(np.isfinite(params)):
            raise ConfigError(f"{where}: the stored parameters have shape {params.shape}, but the controller needs "
                              f"({plan.n_params},) finite numbers = {len(tasks)} tasks × n_rbf {profile.n_rbf}")
        return problem, np.asarray(params, dtype=float)
    if params.size:
        raise ConfigError(f"{where}: the stored parameters have shape {params.shape}, but the controller is a "
                          "strict hierarchy (no parameters)")
    return problem, None


def read_record(folder: Path, where: str) -> dict[str, Any]:
    """The ``result.json`` record of the run folder ``folder`` (called ``where`` in messages); a ConfigError unless it
    is JSON written by ``softprio run``."""
    try:
        record = json.loads((folder / RESULT_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"{where}: {RESULT_FILE} is not readable JSON: {exc}") from None
    if not isinstance(record, dict) or record.get("written_by") != "softprio":
        raise ConfigError(f"{where}: {RESULT_FILE} was not written by 'softprio run' (no written_by)")
    return record


def stored_velocities(run: Path, problem: Any) -> Array:
    """The joint velocities q̇ (N, n) of the run folder's ``trajectory.npz`` (for an open-loop replay), checked to
    be the velocities of its q; a ConfigError naming the file otherwise."""
    from softprio.npzio import read_npz

    path = run / TRAJECTORY_FILE
    where = f"run folder {str(run)!r}: {TRAJECTORY_FILE}"
    if not path.is_file():
        raise ConfigError(f"{where} is missing: the open-loop replay sends its joint velocities")
    data = read_npz(path, where, ConfigError)
    shape = (problem.plan.n_steps, problem.robot.n_joints)
    qdot = data.get("qdot")
    if qdot is None or qdot.shape != shape or not np.issubdtype(qdot.dtype, np.floating):
        raise ConfigError(f"{where} has no joint velocities 'qdot' of shape {shape}")
    qdot_f: Array = np.asarray(qdot, dtype=float)
    if not np.all(np.isfinite(qdot_f)):
        raise ConfigError(f"{where}: 'qdot' is not all finite")
    expected = np.diff(np.asarray(data["q"], dtype=float), axis=0) / problem.plan.dt
    gap = float(np.max(np.abs(qdot_f - expected)))
    if not gap <= 1e-6:
        raise ConfigError(f"{where}: 'qdot' is not the velocity of its 'q' (q_k+1 = q_k + dt q̇_k off by {gap:.3g} "
                          "rad/s): the file was changed")
    return qdot_f


def load_run(run_dir: str | Path) -> tuple[Any, Array | None, dict[str, Any]]:
    """The :class:`~softprio.scenarios.problem.Problem`, learned parameters (None for a strict hierarchy) and
    ``result.json`` record of a ``softprio run`` output folder, from the folder alone (see the module docstring)."""
    from softprio.npzio import read_npz
    from softprio.outputs import verify

    if not isinstance(run_dir, str | Path):
        raise ConfigError(f"a run folder must be a path, got {run_dir!r}")
    folder = Path(run_dir)
    where = f"run folder {str(folder)!r}"
    manifest = verify(folder, ("run",))  # whole and unchanged: nothing missing, mixed or foreign
    if CONTROLLER_FILE not in manifest["files"]:
        raise ConfigError(f"{where} has no {CONTROLLER_FILE}: it was written by a softprio before portable run "
                          "folders; run it again with this version")
    record = read_record(folder, where)
    arrays = read_npz(folder / CONTROLLER_FILE, f"{where}: {CONTROLLER_FILE}", ConfigError)
    problem, params = problem_from_controller(arrays, f"{where}: {CONTROLLER_FILE}")
    data = read_npz(folder / TRAJECTORY_FILE, f"{where}: {TRAJECTORY_FILE}", ConfigError)
    stored = data.get("q")
    replay = problem.plan.run(params).q
    if stored is None or stored.shape != replay.shape or not np.issubdtype(stored.dtype, np.floating):
        raise ConfigError(f"{where}: trajectory.npz has no joint trajectory 'q' of shape {replay.shape}")
    gap = float(np.max(np.abs(np.asarray(stored, dtype=float) - replay)))
    if not gap <= REPLAY_TOLERANCE:
        raise ConfigError(f"{where}: the stored controller rolled out again differs from trajectory.npz by "
                          f"{gap:.3g} rad")
    return problem, params, record
