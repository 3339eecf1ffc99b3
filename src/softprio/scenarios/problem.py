"""From a validated :class:`~softprio.scenarios.schema.Scenario` to a :class:`Problem` the learner can evaluate.

Building a problem resolves every reference (built-in paths, files, waypoints, GMR of demonstrations), extracts
feature points, compiles the rollout and fixes how a rollout is scored:

- **task errors** (reported): tracking — Σ_{k=1..N} ‖x_d,k − x_k‖ [m], the thesis's "sum up error of each step";
  reaching — the final distance ‖x_N − target‖ [m];
- **B-level metrics** (costed): the task errors, except that a reaching task with a tolerance r counts only the
  distance beyond it, max(0, d − r);
- **cost**: ``sum`` — Σ_i w_i m_i; ``balanced`` — max_i w_i m_i (minimising the largest equalises the errors);
- **A-level constraint values** g ≤ 0, see :class:`~softprio.scenarios.schema.ConstraintSpec`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from softprio.control import OTC, Controller, SoftWeighted, StrictHierarchy
from softprio.demos import (
    DemonstrationSet,
    FeaturePoint,
    Reference,
    extract_feature_point,
    fit_reference,
    synthesize_demonstrations,
)
from softprio.demos import load as load_demos
from softprio.demos.recordings import JointRecordings, load_recordings
from softprio.errors import ConfigError, DemonstrationError, InputError, ModelError, StartConfigurationWarning
from softprio.npzio import read_npz
from softprio.priorities import PriorityProfile
from softprio.robots import BUILTIN_ROBOTS, Robot, start_configuration
from softprio.robots.rank import rank_deficient_points
from softprio.rollout import RolloutPlan
from softprio.scenarios.paths import builtin_path, project_to_sphere
from softprio.scenarios.schema import ConstraintSpec, RobotSpec, Scenario, TaskSpec, UrdfPointSpec
from softprio.tasks import PoseTask, ReachingTask, Task, TrackingTask, min_jerk

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Teaching:
    """What was taught for one task: demonstrations, their GMR reference, and the path before teaching (None for a
    task taught without a path of its own)."""

    nominal: Array | None
    demos: DemonstrationSet
    reference: Reference


@dataclass(frozen=True)
class Evaluation:
    """The score of one rollout.

    Attributes:
        errors: task errors, shape (n_tasks,) [m; rad for orientation and posture tasks] (see the module docstring).
        metrics: B-level metrics, shape (n_tasks,) [m, rad].
        angles: the summed angle error Σ_k θ_k [rad] of each task with an orientation (orientation and pose tasks;
            0 for the others), shape (n_tasks,), or None when every task is a position task.
        cost: the aggregated B-level cost.
        g: A-level constraint values, shape (n_constraints,); feasible where all ≤ 0.
    """

    errors: Array
    metrics: Array
    cost: float
    g: Array
    angles: Array | None = None
    # (feasible, violation, rank), set at creation
    _scores: tuple[bool, float, tuple[bool, float, float]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # feasibility, violation and rank once, at creation (a search asks for them at every rollout; computed in
        # floats for a few constraints: the same numbers as numpy's below eight terms, in a fraction of the time)
        if self.g.size < 8:
            g = self.g.tolist()
            feasible = all(v <= 0.0 for v in g) and math.isfinite(self.cost)
            violation = float(sum(max(v, 0.0) for v in g))
        else:
            feasible = bool((self.g <= 0.0).all() and math.isfinite(self.cost))
            violation = float(np.maximum(self.g, 0.0).sum())
        rank = (not feasible, self.cost if feasible else math.inf, violation)
        object.__setattr__(self, "_scores", (feasible, violation, rank))

    @property
    def feasible(self) -> bool:
        """All A-level constraints hold and the rollout was numerically sound (finite cost)."""
        return self._scores[0]

    @property
    def violation(self) -> float:
        """The total violation of the A-level constraints, Σ_j max(g_j, 0)."""
        return self._scores[1]

    def rank(self) -> tuple[bool, float, float]:
        """A sort key, smaller is better: feasible first, then the lower cost; infeasible by total violation."""
        return self._scores[2]


@dataclass
class Problem:
    """A scenario compiled for learning: robot, tasks, rollout plan and the scoring of a rollout."""

    scenario: Scenario
    robot: Robot
    q0: Array
    tasks: list[Task]
    plan: RolloutPlan
    nominal: dict[str, Array]
    teaching: dict[str, Teaching]
    features: dict[int, FeaturePoint]
    constraint_names: list[str]
    cost_index: NDArray[np.int64]
    cost_weights: Array
    _centers: dict[int, tuple[Array, float]] = field(default_factory=dict)

    @property
    def task_names(self) -> list[str]:
        return [t.name for t in self.tasks]

    @property
    def n_constraints(self) -> int:
        return len(self.constraint_names)

    def targets(self) -> Array:
        return np.stack([np.asarray(t.target, dtype=float) for t in self.tasks])

    def evaluate_outputs(self, q: Array, points: Array, errors: Array, angles: Array | None = None) -> Evaluation:
        """Score a rollout from its joint trajectory (N+1, n), points (n_tasks, N+1, 3), errors (N+1, n_tasks) and,
        for orientation and pose tasks, angle errors (N+1, n_tasks) [rad].

        Metrics: reaching — the final distance beyond the tolerance; tracking, orientation, posture — the summed
        error Σ_{k≥1} (m, rad, rad); pose — Σ‖e_p‖ + w Σθ, w its weight [m/rad].
        """
        n_tasks = len(self.tasks)
        err = np.empty(n_tasks)
        met = np.empty(n_tasks)
        ang = None if angles is None else np.asarray(angles)[1:].sum(axis=0)
        for i, task in enumerate(self.tasks):
            if isinstance(task, ReachingTask):
                d = float(np.linalg.norm(points[i, -1] - task.target))
                err[i] = d
                met[i] = d - task.tolerance if d > task.tolerance else 0.0
            else:
                err[i] = float(errors[1:, i].sum())
                met[i] = err[i]
                if isinstance(task, PoseTask) and ang is not None:
                    met[i] = err[i] + task.weight * float(ang[i])
        # A rollout that failed numerically scores as the worst possible, never as the best.
        met[~np.isfinite(err)] = np.inf
        weighted = self.cost_weights * met[self.cost_index]
        agg = self.scenario.cost.aggregate
        cost = float(weighted.max() if agg == "balanced" else weighted.sum())
        g = np.empty(self.n_constraints)
        for j, spec in enumerate(self.scenario.constraints):
            g[j] = self._constraint_value(j, spec, q, points, met)
        g[~np.isfinite(g)] = np.inf
        return Evaluation(err, met, cost, g, ang)

    def _constraint_value(self, j: int, spec: ConstraintSpec, q: Array, points: Array, met: Array) -> float:
        if spec.type == "joint_limits":
            lo, hi = self.robot.joint_limits[:, 0], self.robot.joint_limits[:, 1]
            return float(np.max(np.maximum(q - hi, lo - q)))
        i = self.task_names.index(str(spec.task))
        if spec.type in ("feature_point", "pass_through"):
            center, radius = self._centers[j]
            return float(np.min(np.linalg.norm(points[i] - center, axis=1)) - radius)
        if spec.type == "tolerance":
            task = self.tasks[i]
            radius = spec.radius if spec.radius is not None else task.tolerance
            return float(np.linalg.norm(points[i, -1] - task.target) - radius)
        # max_error on the task's B-level metric
        return float(met[i] - float(spec.max or 0.0))

    def evaluate(self, params: Array | None, gains: Array | None = None) -> Evaluation:
        """Roll out with priority parameters ``params`` (None for a strict hierarchy) and feedback ``gains``
        (n_tasks,) [1/s] (default the tasks' own), and score it."""
        w, _ = self.plan.weights(params)
        q, x, e, ang = self.plan.outputs(w, gains)
        return self.evaluate_outputs(q, x, e, ang)

    def with_resolution(self, n_rbf: int) -> Problem:
        """This problem with ``n_rbf`` basis functions per task in its priority profile (the other profile settings
        kept; an explicit RBF width is scaled with the spacing of the centres)."""
        import dataclasses

        p = self.scenario.priorities
        if n_rbf == p.n_rbf:
            return self
        width = None if p.width is None else p.width * max(1, p.n_rbf - 1) / max(1, n_rbf - 1)
        spec = p.model_copy(update={"n_rbf": int(n_rbf), "width": width})
        scenario = self.scenario.model_copy(update={"priorities": spec})
        profile = PriorityProfile(len(self.tasks), spec.n_rbf, spec.width, spec.scale, spec.shift, spec.bound)
        plan = RolloutPlan(self.robot, self.tasks, self.plan.controller, self.q0, scenario.dt, scenario.n_steps,
                           profile)
        return dataclasses.replace(self, scenario=scenario, plan=plan)

    def deployed(self, gains: Array | None = None, order: tuple[int, ...] | None = None) -> Problem:
        """This problem as the learned controller runs it: every task with its learned gain (``gains``, (n_tasks,)
        [1/s]; None keeps the tasks' own) and, with ``order`` (task indices, highest priority first), the strict
        hierarchy of that order in place of the learned priorities. The scoring is unchanged."""
        import dataclasses

        from softprio.scenarios.schema import ControllerSpec

        if gains is None and order is None:
            return self
        tasks = list(self.tasks) if gains is None else [
            dataclasses.replace(t, gain=float(g)) for t, g in zip(self.tasks, gains, strict=True)]
        scenario = self.scenario
        if order is not None:
            c = scenario.controller
            strict = ControllerSpec(type="strict", form=c.form, damping=c.damping, max_joint_speed=c.max_joint_speed,
                                    projected_damping=c.projected_damping, order=[self.task_names[i] for i in order])
            scenario = scenario.model_copy(update={"controller": strict})
        plan = RolloutPlan(self.robot, tasks, _controller(scenario, self.task_names), self.q0, scenario.dt,
                           scenario.n_steps, self.plan.profile)
        return dataclasses.replace(self, scenario=scenario, tasks=tasks, plan=plan)


def _controller(scenario: Scenario, names: list[str]) -> Controller:
    c = scenario.controller
    speed = c.speed_bound
    if c.type == "otc":
        return OTC(form=c.form, damping=c.damping, max_joint_speed=speed, projected_damping=c.projected_damping)
    if c.type == "soft":
        return SoftWeighted(damping=c.damping, max_joint_speed=speed)
    order = tuple(names.index(t) for t in c.order) if c.order is not None else None
    return StrictHierarchy(order=order, form=c.form, damping=c.damping, max_joint_speed=speed,
                           projected_damping=c.projected_damping)


def load_path_file(path: Path, n_steps: int) -> Array:
    """A sampled path from CSV (header with x, y, z and optionally t) or NPZ (``positions``, optional ``times``),
    resampled onto the n_steps + 1 grid: by time when times are given, else by sample index.
    """
    where = f"reference file {str(path)!r}"
    if not path.is_file():
        raise ConfigError(f"{where} does not exist")
    times: Array | None = None
    try:
        if path.suffix.lower() == ".npz":
            data = read_npz(path, where, ConfigError)
            if "positions" not in data:
                raise ConfigError(f"{where} has no 'positions' array (has {sorted(data)})")
            unknown = sorted(set(data) - {"positions", "times"})
            if unknown:
                raise ConfigError(f"{where}: unknown arrays {unknown}; expected 'positions' and optionally 'times'")
            pos = np.asarray(data["positions"], dtype=float)
            if "times" in data:
                times = np.asarray(data["times"], dtype=float)
        else:
            with path.open(encoding="utf-8") as fh:
                header = [h.strip().lower() for h in fh.readline().split(",")]
            missing = [c for c in ("x", "y", "z") if c not in header]
            if missing:
                raise ConfigError(f"{where}: missing columns {missing}; header is {header}")
            unknown = [c for c in header if c not in ("t", "x", "y", "z")]
            if unknown or len(set(header)) != len(header):
                raise ConfigError(f"{where}: the header must name t (optional), x, y, z once each; it has {header}")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # an empty file: reported below
                table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
            if table.shape[0] < 2:
                raise ConfigError(f"{where}: need at least 2 finite rows of x, y, z, got {table.shape[0]}")
            pos = table[:, [header.index(c) for c in ("x", "y", "z")]]
            if "t" in header:
                times = table[:, header.index("t")]
    except (ValueError, IndexError, OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where} cannot be read: {exc}") from None
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 2 or not np.all(np.isfinite(pos)):
        raise ConfigError(f"{where}: need at least 2 finite rows of x, y, z, got shape {pos.shape}")
    if times is None:
        times = np.arange(pos.shape[0], dtype=float)
    if times.shape != (pos.shape[0],) or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ConfigError(f"{where}: times must be finite and strictly increasing, one per row")
    phase = (times - times[0]) / (times[-1] - times[0])
    grid = np.linspace(0.0, 1.0, n_steps + 1)
    return np.stack([np.interp(grid, phase, pos[:, c]) for c in range(3)], axis=1)


def waypoint_path(waypoints: list[list[float]], n_steps: int) -> Array:
    """Minimum-jerk segments through the waypoints, equal time per segment, shape (n_steps + 1, 3)."""
    pts = np.asarray(waypoints, dtype=float)
    n_seg = pts.shape[0] - 1
    bounds = np.round(np.linspace(0, n_steps, n_seg + 1)).astype(int)
    out = np.empty((n_steps + 1, 3))
    for s in range(n_seg):
        k0, k1 = bounds[s], bounds[s + 1]
        if k1 > k0:
            out[k0 : k1 + 1] = min_jerk(pts[s], pts[s + 1], k1 - k0)
    return out


def _teach(spec: TaskSpec, given: Array | None, scenario: Scenario) -> Teaching:
    t = spec.teaching
    assert t is not None
    seed = scenario.seed_of_teaching + t.seed_offset
    if t.source == "synthetic":
        assert given is not None  # the schema requires a path for the synthetic teacher
        demos = synthesize_demonstrations(
            given, n_demos=t.n_demos, seed=seed, deviation=t.deviation, noise=t.noise,
            duration=scenario.n_steps * scenario.dt, dt=scenario.dt, push=np.asarray(t.push),
            push_phase=t.push_phase, push_width=t.push_width, bottleneck=t.bottleneck,
        )  # fmt: skip
        if t.sphere_center is not None and t.sphere_radius is not None:
            center = np.asarray(t.sphere_center)
            demos = DemonstrationSet.from_arrays(
                [project_to_sphere(np.asarray(p), center, t.sphere_radius) for p in demos.positions],
                times=[np.asarray(tt) for tt in demos.times],
            )
    else:
        demos = load_demos(Path(scenario.base_dir) / t.source)
    if demos.dim != 3:
        raise ConfigError(f"task {spec.name!r}: teaching demonstrations must be 3-D, got {demos.dim}-D")
    ref = fit_reference(demos, scenario.n_steps + 1, seed=seed, max_components=t.max_components,
                        align=t.align == "dtw")
    return Teaching(nominal=given, demos=demos, reference=ref)


def load_scenario_recordings(scenario: Scenario, robot: Robot) -> JointRecordings | None:
    """The scenario's ``[teaching]`` recordings (paths relative to the scenario file), or None."""
    spec = scenario.teaching
    if spec is None:
        return None
    items = [spec.recordings] if isinstance(spec.recordings, str) else list(spec.recordings)
    base = Path(scenario.base_dir)
    from softprio.demos.recordings import JointNameMap

    rename = JointNameMap(dict(spec.joints), spec.joint_prefix)
    try:
        rename.check(robot)
    except DemonstrationError as exc:
        raise ConfigError(f"teaching.joints: {exc}") from None
    return load_recordings([str(base / item) for item in items], robot, topic=spec.topic, split_gap=spec.split_gap,
                           limit_tolerance=spec.limit_tolerance, clamp=spec.clamp, joint_map=rename)


def _teach_from_recordings(spec: TaskSpec, nominal: Array | None, recordings: JointRecordings,
                           scenario: Scenario) -> Teaching:
    table = scenario.teaching
    assert table is not None
    demos = recordings.point_demonstrations(str(spec.point))
    ref = fit_reference(demos, scenario.n_steps + 1, seed=scenario.seed_of_teaching,
                        max_components=table.max_components,
                        align=table.align == "dtw")
    return Teaching(nominal=nominal, demos=demos, reference=ref)


def build_robot(scenario: Scenario) -> tuple[Robot, Array]:
    """The scenario's robot and start configuration (``q0``, ``robot.start``, else the robot's default start).

    URDF and xacro paths, and package folders, are relative to the scenario file.
    """
    spec = scenario.robot
    if isinstance(spec, str):
        robot = BUILTIN_ROBOTS[spec]()
    elif spec.urdf is not None:
        robot = _user_robot(spec, Path(scenario.base_dir))  # a ModelError names the file and the element
    else:
        try:
            robot = _user_robot(spec, Path(scenario.base_dir))
        except ModelError as exc:
            raise ConfigError(f"robot (DH table): {exc}") from None
    listed = isinstance(scenario.q0, list)  # q0 = "reference" starts from robot.start or the default, then moves
    field = "q0" if listed else "robot.start"
    given = scenario.q0 if listed else (None if isinstance(spec, str) else spec.start)
    if given is None:
        return robot, start_configuration(robot)
    try:
        q0 = robot.check_q(given)
    except ValueError as exc:
        raise ConfigError(f"{field}: {exc}") from None
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    out = [f"{robot.joint_names[j]} = {q0[j]:.6g} not in [{lo[j]:.6g}, {hi[j]:.6g}]"
           for j in range(robot.n_joints) if not lo[j] <= q0[j] <= hi[j]]
    if out:
        raise ConfigError(f"{field}: outside the joint limits: {'; '.join(out)}")
    return robot, q0


def _user_robot(spec: RobotSpec, base: Path) -> Robot:
    if spec.urdf is not None:
        points: dict[str, str | tuple[str, Array]] = {}
        for pname, p in spec.points.items():
            if isinstance(p, UrdfPointSpec):
                points[pname] = (p.link, np.asarray(p.offset, dtype=float))
            else:
                points[pname] = str(p)
        packages = {k: base / v for k, v in spec.packages.items()}
        return Robot.from_urdf(base / spec.urdf, points, root=spec.root, name=spec.name, packages=packages or None,
                               xacro_any_file=spec.xacro_any_file)
    assert spec.dh is not None
    rows = [list(r) for r in spec.dh]
    # The whole table is a point: the one the table names with all its rows, else "ee".
    full = [k for k, v in spec.points.items() if v == len(rows)]
    end = full[0] if full else "ee"
    extra = {k: int(v) for k, v in spec.points.items() if k != end and isinstance(v, int)}
    if end in extra:
        raise ConfigError(f"robot.points: 'ee' is the end of the DH table ({len(rows)} rows), not row {extra[end]}; "
                          "give the point on fewer rows another name")
    return Robot.from_dh(rows, spec.convention, joint_limits=spec.joint_limits, name=spec.name or "dh_robot",
                         point=end, extra_points=extra, joint_names=spec.joint_names,
                         velocity_limits=spec.velocity_limits)


def warn_if_rank_deficient(robot: Robot, q0: Array, points: list[str]) -> list[str]:
    """Warn (:class:`StartConfigurationWarning`) for every point whose Jacobian has lost rank at ``q0``."""
    bad = rank_deficient_points(robot, q0, points)
    for point, (rank, generic) in bad.items():
        warnings.warn(
            f"at the start configuration the position Jacobian of point {point!r} of robot {robot.name!r} has rank "
            f"{rank}, below its rank {generic} elsewhere: a singular start; give another 'q0' (or robot.start)",
            StartConfigurationWarning, stacklevel=3,
        )
    return list(bad)


def scenario_robot(scenario: Scenario, warn: bool = True, taught: Taught | None = None
                   ) -> tuple[Robot, Array, JointRecordings | None]:
    """The scenario's robot, its start configuration and its ``[teaching]`` recordings (or None; ``taught``'s
    when given, read once for every run that teaches the same: :func:`teach`).

    The start is ``q0`` or ``robot.start`` when given; else, with ``[teaching]`` recordings, the mean of the
    recordings' first samples (where the demonstrations started); else the robot's default start. With ``warn``,
    a :class:`StartConfigurationWarning` names every task point whose Jacobian has lost rank there.
    """
    robot, q0 = build_robot(scenario)
    recordings = taught.recordings if taught is not None else load_scenario_recordings(scenario, robot)
    start_given = isinstance(scenario.q0, list) or (not isinstance(scenario.robot, str)
                                                    and scenario.robot.start is not None)
    if recordings is not None and not start_given:
        first = np.mean([q[0] for q in recordings.q], axis=0)
        q0 = np.clip(first, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
    for i, t in enumerate(scenario.tasks):
        if t.point is None:
            continue
        try:
            robot.chain(t.point)
        except ValueError as exc:
            raise ConfigError(f"tasks[{i}].point: {exc}") from None
    if warn:
        points = list(dict.fromkeys(t.point for t in scenario.tasks if t.point is not None))
        warn_if_rank_deficient(robot, q0, points)
        from softprio.errors import PointNote
        from softprio.robots.rank import point_note

        for point in points:
            note = point_note(robot, point)
            if note is not None:
                warnings.warn(note, PointNote, stacklevel=2)
    return robot, q0, recordings


def _orientation_reference(spec: TaskSpec, recordings: JointRecordings | None, n_steps: int) -> Array | None:
    """An orientation or pose task's orientation reference: None (hold the start), a rotation, or a path."""
    from softprio.rotations import check_rotation, slerp_path

    where = f"task {spec.name!r}"
    if spec.orientation_keys is not None:
        keys = [(k.at, check_rotation(np.asarray(k.quat if k.quat is not None else k.matrix, dtype=float),
                                      f"{where}: orientation_keys[{i}]"))
                for i, k in enumerate(spec.orientation_keys)]
        return slerp_path(keys, n_steps)
    if spec.orientation is None or spec.orientation == "start":
        return None
    if spec.orientation == "taught":
        if recordings is None:
            raise ConfigError(f"{where}: orientation = \"taught\" needs the scenario's [teaching] recordings")
        from softprio.demos.orientations import taught_orientations

        return taught_orientations(recordings, str(spec.point), n_steps)
    return check_rotation(spec.orientation, f"{where}: orientation")


def _frame_or_posture_task(spec: TaskSpec, scenario: Scenario, robot: Robot, recordings: JointRecordings | None,
                           n_steps: int) -> Task:
    """The orientation, pose or posture task of a task table."""
    from softprio.tasks import OrientationTask, PoseTask, PostureTask

    try:
        if spec.type == "posture":
            joints = tuple(spec.joints) if spec.joints is not None else None
            values = None if spec.posture is None or spec.posture == "start" else np.asarray(spec.posture)
            posture = PostureTask(values, joints=joints, gain=spec.gain, name=spec.name)
            sel = posture.joint_indices(robot.joint_names)
            if values is not None and values.shape != (sel.shape[0],):
                raise ConfigError(f"task {spec.name!r}: 'posture' has {values.shape[0]} values for {sel.shape[0]} "
                                  f"joints {[robot.joint_names[j] for j in sel]}")
            return posture
        rot = _orientation_reference(spec, recordings, n_steps)
        if spec.type == "orientation":
            return OrientationTask(str(spec.point), rot, gain=spec.gain, name=spec.name, tolerance=spec.tolerance)
        position: Array | None = None
        if spec.target is not None:
            position = np.asarray(spec.target, dtype=float)
        elif spec.waypoints is not None:
            position = waypoint_path(spec.waypoints, n_steps)
        elif spec.reference is not None:
            path = Path(scenario.base_dir) / spec.reference
            is_file = spec.reference.lower().endswith((".csv", ".npz")) or path.is_file()
            position = load_path_file(path, n_steps) if is_file else builtin_path(spec.reference, robot, n_steps)
        return PoseTask(str(spec.point), position, rot, gain=spec.gain, name=spec.name, weight=spec.weight)
    except InputError as exc:
        raise ConfigError(str(exc)) from None


#: How far a tracking task's point may start from its reference's first sample before a warning [m].
FAR_START = 0.005


def _warn_far_start(robot: Robot, q0: Array, tasks: list[Task]) -> None:
    """Warn (:class:`StartConfigurationWarning`, one line each, in run.log too) for every tracking task whose point
    starts more than :data:`FAR_START` from its reference's first sample: the controller's feedback then spends the
    start of the motion closing the gap, which often dominates the cost."""
    for task in tasks:
        if isinstance(task, TrackingTask):
            gap = float(np.linalg.norm(robot.position(task.point, q0) - task.reference[0]))
            if gap > FAR_START:
                warnings.warn(f"task {task.name!r}: its point starts {1000 * gap:.1f} mm from its reference's first "
                              "sample; the feedback spends the start of the motion closing that gap (q0 = "
                              "\"reference\" starts on the references; or move the reference's start)",
                              StartConfigurationWarning, stacklevel=3)


def reference_start(robot: Robot, seed_q: Array, tasks: list[TrackingTask]) -> Array:
    """The start configuration of ``q0 = "reference"`` [rad, m], shape (n,): the configuration within the joint
    limits that puts every tracking task's point on its reference's first sample, by damped least squares from
    ``seed_q`` (the scenario's start otherwise), closest to ``seed_q`` where the robot is redundant:

        min_q  Σ_i ‖p_i(q) − r_i(0)‖² + λ² ‖q − q_seed‖²,   lower ≤ q ≤ upper,   λ = 1e-3.

    A :class:`StartConfigurationWarning` says when a point stays more than :data:`FAR_START` away (the starts are
    out of reach together)."""
    from scipy.optimize import least_squares

    if not tasks:
        raise ConfigError('q0 = "reference" needs a tracking task: it starts the robot on the references')
    lam = 1e-3
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    margin = 1e-6 * np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    lo_in, hi_in = lo + margin, hi - margin
    seed_q = np.clip(np.asarray(seed_q, dtype=float), lo_in, hi_in)
    targets = [t.reference[0] for t in tasks]

    def residual(q: Array) -> Array:
        parts = [robot.position(t.point, q) - r for t, r in zip(tasks, targets, strict=True)]
        return np.concatenate([*parts, lam * (q - seed_q)])

    def jacobian(q: Array) -> Array:
        return np.vstack([*(robot.jacobian(t.point, q) for t in tasks), lam * np.eye(q.shape[0])])

    fit = least_squares(residual, seed_q, jac=jacobian, bounds=(lo_in, hi_in), xtol=1e-12, ftol=1e-12, gtol=1e-12,
                        max_nfev=500)
    q = np.clip(fit.x, lo_in, hi_in)
    for t, r in zip(tasks, targets, strict=True):
        gap = float(np.linalg.norm(robot.position(t.point, q) - r))
        if gap > FAR_START:
            warnings.warn(f'q0 = "reference": the point of task {t.name!r} stays {1000 * gap:.1f} mm from its '
                          "reference's first sample within the joint limits (the references' starts are not reachable "
                          "together)", StartConfigurationWarning, stacklevel=3)
    return q


@dataclass(frozen=True)
class Taught:
    """What a scenario's teaching gives (its recordings, read, and every taught task's :class:`Teaching`), for the
    runs that teach the same (equal :func:`teaching_key`) to share: a sweep teaches once per key."""

    key: str
    recordings: JointRecordings | None
    teaching: dict[str, Teaching]
    #: the warnings the teaching raised (category, message), raised again by every run that shares it
    warnings: tuple[tuple[type[Warning], str], ...] = ()


def teaching_key(scenario: Scenario) -> str | None:
    """A content key of everything the teaching of ``scenario`` depends on (the robot, the recordings table, the
    tasks but their gains, the horizon, the teaching's seed, the folder its paths start from), 16 hex digits of
    SHA-256; None when the scenario teaches nothing."""
    import hashlib
    import json

    if scenario.teaching is None and all(t.teaching is None for t in scenario.tasks):
        return None
    data = scenario.model_dump(mode="json")
    content = {
        "robot": data["robot"], "teaching": data["teaching"], "n_steps": data["n_steps"], "dt": data["dt"],
        "tasks": [{k: v for k, v in t.items() if k != "gain"} for t in data["tasks"]],
        "seed": scenario.seed_of_teaching, "base_dir": str(Path(scenario.base_dir).resolve()),
    }
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def teach(scenario: Scenario) -> Taught:
    """Read the recordings of ``scenario`` and teach each of its taught tasks (GMR references, demonstrations), as
    :func:`build_problem` would; pass the result to :func:`build_problem` of every scenario with the same
    :func:`teaching_key`."""
    key = teaching_key(scenario)
    if key is None:
        raise ConfigError(f"scenario {scenario.name!r} teaches nothing: no [teaching] recordings, no task teaching")
    robot, _ = build_robot(scenario)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        recordings = load_scenario_recordings(scenario, robot)
        teaching: dict[str, Teaching] = {}
        for spec in scenario.tasks:
            if spec.type == "tracking":
                taught = _teach_task(spec, scenario, robot, recordings)
                if taught is not None:
                    teaching[spec.name] = taught
    return Taught(key, recordings, teaching, tuple((w.category, str(w.message)) for w in caught))


def _given_path(spec: TaskSpec, scenario: Scenario, robot: Robot) -> Array | None:
    """A tracking task's own path on the control grid (waypoints, a file or a built-in path), or None."""
    n = scenario.n_steps
    if spec.waypoints is not None:
        return waypoint_path(spec.waypoints, n)
    if spec.reference is not None:
        path = Path(scenario.base_dir) / spec.reference
        if spec.reference.lower().endswith((".csv", ".npz")) or path.is_file():
            return load_path_file(path, n)
        return builtin_path(spec.reference, robot, n)
    return None


def _teach_task(spec: TaskSpec, scenario: Scenario, robot: Robot, recordings: JointRecordings | None
                ) -> Teaching | None:
    """The teaching of one tracking task (from the scenario's recordings or its own [tasks.teaching]), or None."""
    given = _given_path(spec, scenario, robot)
    if spec.name in scenario.recorded_tasks:
        assert recordings is not None
        return _teach_from_recordings(spec, given, recordings, scenario)
    if spec.teaching is not None:
        return _teach(spec, given, scenario)
    return None


def build_problem(scenario: Scenario, taught: Taught | None = None) -> Problem:
    """Resolve references, teach, extract feature points and compile the rollout of ``scenario``.

    The robot and its start come from :func:`scenario_robot`. ``taught``: the scenario's teaching, done once for
    several runs (:func:`teach`; its key must be the scenario's :func:`teaching_key`).
    """
    if taught is not None and taught.key != teaching_key(scenario):
        raise ConfigError(f"scenario {scenario.name!r}: the teaching given was done for another teaching "
                          f"configuration (key {taught.key}, the scenario's {teaching_key(scenario)})")
    for category, message in taught.warnings if taught is not None else ():
        warnings.warn(message, category, stacklevel=2)  # the shared teaching's, in this run's log too
    robot, q0, recordings = scenario_robot(scenario, taught=taught)
    recorded = set(scenario.recorded_tasks)
    names = [t.name for t in scenario.tasks]
    nominal: dict[str, Array] = {}
    teaching: dict[str, Teaching] = {}
    n = scenario.n_steps
    deferred: list[int] = []  # frame, posture and reaching tasks: built once the start is known
    slots: list[Task | None] = []
    for spec in scenario.tasks:
        if spec.type in ("orientation", "pose", "posture", "reaching"):
            deferred.append(len(slots))
            slots.append(None)
            continue
        if spec.name in recorded or spec.teaching is not None:
            done = (taught.teaching[spec.name] if taught is not None
                    else _teach_task(spec, scenario, robot, recordings))
            assert done is not None
        else:
            given = _given_path(spec, scenario, robot)
            assert given is not None
            nominal[spec.name] = given
            slots.append(TrackingTask(str(spec.point), given, spec.gain, spec.name))
            continue
        teaching[spec.name] = done
        if done.nominal is not None:
            nominal[spec.name] = done.nominal
        ref = done.reference.mean
        slots.append(TrackingTask(str(spec.point), ref, spec.gain, spec.name))
    if scenario.q0 == "reference":
        q0 = reference_start(robot, q0, [t for t in slots if isinstance(t, TrackingTask)])
    for i in deferred:
        spec = scenario.tasks[i]
        if spec.type == "reaching":
            assert spec.target is not None
            reach = ReachingTask(str(spec.point), np.asarray(spec.target), spec.gain, spec.tolerance, spec.name,
                                 spec.arrival)
            nominal[spec.name] = reach.reference_samples(robot.position(str(spec.point), q0), n)
            slots[i] = reach
            continue
        frame_task = _frame_or_posture_task(spec, scenario, robot, recordings, n)
        if isinstance(frame_task, PoseTask):
            nominal[spec.name] = frame_task.reference_samples(robot.position(str(spec.point), q0), n)
        slots[i] = frame_task
    tasks: list[Task] = [t for t in slots if t is not None]
    _warn_far_start(robot, q0, tasks)
    p = scenario.priorities
    profile = PriorityProfile(len(tasks), p.n_rbf, p.width, p.scale, p.shift, p.bound)
    plan = RolloutPlan(robot, tasks, _controller(scenario, names), q0, scenario.dt, n, profile)

    features: dict[int, FeaturePoint] = {}
    centers: dict[int, tuple[Array, float]] = {}
    cnames: list[str] = []
    for j, c in enumerate(scenario.constraints):
        if c.type == "feature_point":
            fp = extract_feature_point(teaching[str(c.task)].demos, n_clusters=c.n_clusters,
                                       seed=scenario.seed_of_teaching,
                                       radius=c.radius)
            features[j] = fp
            centers[j] = (np.asarray(fp.center, dtype=float), float(fp.radius))
            cnames.append(f"feature_point({c.task}, r={fp.radius:.4g})")
        elif c.type == "pass_through":
            assert c.center is not None and c.radius is not None
            centers[j] = (np.asarray(c.center, dtype=float), float(c.radius))
            cnames.append(f"pass_through({c.task}, r={c.radius:.4g})")
        elif c.type == "tolerance":
            radius = c.radius if c.radius is not None else tasks[names.index(str(c.task))].tolerance
            cnames.append(f"tolerance({c.task}, r={radius:.4g})")
        elif c.type == "max_error":
            cnames.append(f"max_error({c.task} <= {c.max:.4g})")
        else:
            cnames.append("joint_limits")
    weights = np.ones(len(scenario.cost.tasks)) if scenario.cost.weights is None else np.asarray(
        scenario.cost.weights, dtype=float)
    return Problem(
        scenario=scenario, robot=robot, q0=q0, tasks=tasks, plan=plan, nominal=nominal, teaching=teaching,
        features=features, constraint_names=cnames,
        cost_index=np.array([names.index(t) for t in scenario.cost.tasks], dtype=np.int64), cost_weights=weights,
        _centers=centers,
    )  # fmt: skip
