"""The scenario file: a validated description of one learning problem.

A scenario is a TOML file (or the same structure as a Python mapping) with these tables::

    name = "kuka-ttc-elbow"           # identifier used in outputs
    robot = "kuka_lwr4"               # built-in robot: "kuka_lwr4", "nao_two_arms" or "panda"; or a table:
    q0 = [0.0, 0.698, ...]            # start configuration [rad] (default: the robot's start configuration), or
                                      # "reference": found by inverse kinematics on the tracking references' starts

    [robot]                           # your own robot, instead of a built-in name
    urdf = "robots/my_arm.urdf"       # relative to the scenario file; .urdf or .xacro
    points = { ee = "tool0", elbow = "link_4", tip = { link = "tool0", offset = [0, 0, 0.1] } }
    root = "base_link"                # optional: the link the chains start from
    packages = { my_pkg = "../my_pkg" }  # optional: folders of ROS packages, for $(find ...) in xacro
    xacro_any_file = false            # optional: let the xacro read files outside its package and `packages`
    start = [...]                     # optional start configuration (default: the middle of the joint ranges)
    # or a DH table: dh = [[d, a, alpha, offset], ...], convention = "standard" | "modified",
    # points = { elbow = 4 } (the number of leading rows; "ee" is the whole table), joint_names, joint_limits,
    # velocity_limits
    dt = 0.01                         # control period [s]
    n_steps = 200                     # control steps
    seed = 0                          # seed of the learner (optimiser, the bound's starts) and, unless
                                      # teaching_seed is given, of the teaching (teacher, GMR, k-means)
    teaching_seed = 0                 # optional: the teaching's own seed. --seed and a sweep's seeds change the
                                      # learner's seed only: the taught references stay those of the file

    [controller]  type = "otc" | "strict" | "soft", form = "exact" | "thesis", damping, projected_damping,
                  max_joint_speed, order
    [priorities]  n_rbf, width, scale, shift, bound            (see softprio.priorities)
    [teaching]    recorded joint states (CSV, NPZ, ROS bags) that teach tracking tasks: recordings = "demos/*.bag",
                  topic, tasks (default: every tracking task), align = "phase" | "dtw", split_gap, clamp
    [[tasks]]     name, point, type = "tracking" | "reaching" | "orientation" | "pose" | "posture", gain, and
                  tracking: reference = built-in path name | file (CSV t,x,y,z / NPZ) | waypoints = [[x,y,z], ...]
                            optional [tasks.teaching]: demonstrations that replace the reference by their GMR;
                            a task taught from files or recordings needs no reference
                  reaching: target = [x, y, z], tolerance [m], arrival (fraction of the horizon, then hold)
                  orientation: orientation = "start" | "taught" | [w, x, y, z] | [[3x3]], or orientation_keys =
                            [{at = 0.0, quat = [...]}, ...] (slerp); tolerance [rad]
                  pose:     target | waypoints | reference (default: hold the start), orientation as above,
                            weight [m/rad]
                  posture:  joints = [names] (default all), posture = [values] (default: the start)
    [[constraints]]  A-level, must hold: type = "feature_point" | "pass_through" | "tolerance" | "max_error" |
                     "joint_limits"
    [cost]        B-level, minimised: tasks = [...], weights = [...], aggregate = "sum" | "balanced"
    [optimizer]   max_evals, sigma0, x0
    [learning]    gains = true (learn each task's feedback gain too), gain_range = [low, high] [1/s],
                  refine = 2 (coarse to fine: n_rbf doubled this many times), strict_fallback = true (never return
                  worse than the best strict hierarchy)
    [thesis]      the thesis's reported errors, for the summary: errors = {task = value}

Unknown keys are rejected with the closest valid name; every message names the offending field.
"""

from __future__ import annotations

import difflib
import itertools
import re
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, model_validator

from softprio.errors import ConfigError
from softprio.seeding import MAX_SEED


class _Strict(BaseModel):
    """Base model: frozen, and unknown keys rejected with a suggestion."""

    # strict: no silent conversions (a string "0.01" is not a number, true is not 1); ints are accepted as floats
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    @model_validator(mode="before")
    @classmethod
    def _reject_unknown(cls, data: Any) -> Any:
        if isinstance(data, dict):
            valid = list(cls.model_fields)
            for key in data:
                if key not in valid:
                    close = difflib.get_close_matches(str(key), valid, n=1)
                    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(valid)}"
                    raise ValueError(f"unknown key {key!r}{hint}")
        return data


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
#: A coordinate [m]: a robot's world is smaller than a kilometre (larger values overflow the costs to inf).
Coordinate = Annotated[float, Field(ge=-1e3, le=1e3, allow_inf_nan=False)]
Vector3 = Annotated[list[Coordinate], Field(min_length=3, max_length=3)]
#: The most portfolio members (``optimizer.runs``) and learning threads (``optimizer.threads``).
MAX_RUNS = 256
MAX_THREADS = 256
#: The largest rollout budget a scenario or the command line may ask for (about a day of learning).
MAX_EVALS = 10_000_000
Name = Annotated[str, Field(min_length=1)]
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]


#: Built-in robot names a scenario's ``robot`` may give.
BUILTIN_ROBOT_NAMES: tuple[str, ...] = ("kuka_lwr4", "nao_two_arms", "panda")


class UrdfPointSpec(_Strict):
    link: Name
    offset: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])


def _point_kind(value: Any) -> str:
    if isinstance(value, dict | UrdfPointSpec):
        return "point-link"
    return "point-rows" if isinstance(value, int) and not isinstance(value, bool) else "point-name"


#: A point of a [robot] table: a link name, { link, offset } (URDF), or a number of leading rows (DH).
_PointValue = Annotated[
    Annotated[str, Tag("point-name")] | Annotated[UrdfPointSpec, Tag("point-link")]
    | Annotated[int, Field(ge=1), Tag("point-rows")],
    Discriminator(_point_kind),
]
_DHRow = Annotated[list[FiniteFloat], Field(min_length=3, max_length=4)]  # d, a, alpha[, offset]
_UNION_TAGS = {"robot-name", "robot-table", "point-name", "point-link", "point-rows"}


class RobotSpec(_Strict):
    """A user's robot: a URDF/xacro file, or a DH table (exactly one of ``urdf`` and ``dh``)."""

    name: Name | None = None
    urdf: Name | None = None
    dh: Annotated[list[_DHRow], Field(min_length=1)] | None = None
    points: Annotated[dict[str, _PointValue], Field(min_length=1)]
    root: Name | None = None
    packages: dict[str, str] = Field(default_factory=dict)
    xacro_any_file: bool = False
    convention: Literal["standard", "modified"] = "standard"
    joint_names: list[Name] | None = None
    joint_limits: list[Annotated[list[float], Field(min_length=2, max_length=2)]] | None = None  # ±inf: no limit
    velocity_limits: list[PositiveFloat] | None = None
    start: list[FiniteFloat] | None = None

    @model_validator(mode="after")
    def _check_kind(self) -> RobotSpec:
        if (self.urdf is None) == (self.dh is None):
            raise ValueError("give exactly one of 'urdf' (a URDF or xacro file) and 'dh' (a DH table)")
        if self.urdf is not None:
            wrong = sorted(self.model_fields_set & {"convention", "joint_names", "joint_limits", "velocity_limits"})
            if wrong:
                raise ValueError(f"{wrong} are for a DH table; a URDF gives its own joints and limits")
            ints = [k for k, v in self.points.items() if isinstance(v, int)]
            if ints:
                raise ValueError(f"points {ints}: a URDF point names a link (or {{ link, offset }}), not a row count")
        else:
            wrong = sorted(self.model_fields_set & {"root", "packages", "xacro_any_file"})
            if wrong:
                raise ValueError(f"{wrong} are for a URDF robot")
            bad = [k for k, v in self.points.items() if not isinstance(v, int)]
            if bad:
                raise ValueError(f"points {bad}: a DH point is the number of leading rows of the table, e.g. elbow = 4")
            assert self.dh is not None
            rows = len(self.dh)
            over = [k for k, v in self.points.items() if isinstance(v, int) and v > rows]
            if over:
                raise ValueError(f"points {over} use more rows than the table's {rows}")
            for what, values in (("joint_names", self.joint_names), ("joint_limits", self.joint_limits),
                                 ("velocity_limits", self.velocity_limits)):
                if values is not None and len(values) != rows:
                    raise ValueError(f"'{what}' has {len(values)} entries for a DH table of {rows} rows")
        return self


def projects_jacobians(controller_type: str, form: str) -> bool:
    """Whether a ``controller_type`` controller in ``form`` inverts projected Jacobians J_k N_{k−1}: the exact form
    of a hierarchy (otc, strict); the thesis form inverts each task's own, the soft sum none."""
    return controller_type != "soft" and form == "exact"


class ControllerSpec(_Strict):
    type: Literal["otc", "strict", "soft"] = "otc"
    form: Literal["exact", "thesis"] = "exact"
    damping: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] = 0.01  # beyond 10 nothing moves
    # λ_p [m/rad] of the exact form's levels below each hierarchy's top (None: damping); a larger one (0.02)
    # stops the chatter a near-singular projected Jacobian makes at the speed bound. The thesis form and the soft
    # sum invert no projected Jacobian: there it changes nothing
    projected_damping: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)] | None = None
    # joint speed bound [rad/s, m/s]; each joint also keeps its robot's velocity limit if lower; inf for none
    max_joint_speed: Annotated[float, Field(gt=0)] | Annotated[list[Annotated[float, Field(gt=0)]],
                                                               Field(min_length=1)] = 2.0
    order: list[str] | None = None  # strict: task names, highest priority first

    @property
    def projects(self) -> bool:
        """Whether the controller inverts projected Jacobians J_k N_{k−1}, where ``projected_damping`` acts."""
        return projects_jacobians(self.type, self.form)

    @property
    def speed_bound(self) -> float | tuple[float, ...]:
        """``max_joint_speed`` as the controllers take it: one number, or a tuple of per-joint bounds."""
        return tuple(self.max_joint_speed) if isinstance(self.max_joint_speed, list) else self.max_joint_speed

    @model_validator(mode="after")
    def _check_kind(self) -> ControllerSpec:
        if self.order is not None and self.type != "strict":
            raise ValueError(f"'order' is for a strict hierarchy; a {self.type!r} controller learns its priorities")
        if self.type == "soft" and "form" in self.model_fields_set:
            raise ValueError("'form' is for the hierarchies (otc, strict); the soft weighted sum has no projection")
        return self


class PrioritySpec(_Strict):
    n_rbf: Annotated[int, Field(ge=1, le=50)] = 5
    width: Annotated[float, Field(ge=1e-6, allow_inf_nan=False)] | None = None
    scale: Annotated[float, Field(gt=0, le=1e3, allow_inf_nan=False)] = 1.0
    shift: Annotated[float, Field(ge=-1e3, le=1e3, allow_inf_nan=False)] = 0.0
    bound: Annotated[float, Field(gt=0, le=1e3, allow_inf_nan=False)] = 10.0


class TeachingSpec(_Strict):
    """Demonstrations of a tracking task's point; their GMR replaces the task's reference.

    ``source = "synthetic"`` asks the synthetic teacher for ``n_demos`` demonstrations of the task's nominal
    reference pushed aside by ``push`` [m] around phase ``push_phase`` and pinched at ``bottleneck`` (phase);
    any other source is a path (CSV file, directory of CSV files, or NPZ), relative to the scenario file.
    """

    source: Name = "synthetic"
    n_demos: Annotated[int, Field(ge=2, le=50)] = 3
    push: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    push_phase: Annotated[float, Field(gt=0, lt=1)] = 0.5
    push_width: Annotated[float, Field(gt=0, le=1)] = 0.25
    bottleneck: Annotated[float, Field(gt=0, lt=1)] | None = 0.5
    deviation: NonNegFloat = 0.01
    noise: NonNegFloat = 0.0005
    seed_offset: Seed = 0
    max_components: Annotated[int, Field(ge=1, le=50)] = 15  # GMR components, chosen by BIC up to this many
    # how demonstrations of different speeds are put on one time axis before GMR: "phase" (normalised time) or
    # "dtw" (dynamic time warping onto the medoid demonstration)
    align: Literal["phase", "dtw"] = "phase"
    sphere_center: Vector3 | None = None  # synthetic demos projected onto this sphere (a point's reachable set)
    sphere_radius: PositiveFloat | None = None

    @model_validator(mode="after")
    def _check_sphere(self) -> TeachingSpec:
        if (self.sphere_center is None) != (self.sphere_radius is None):
            raise ValueError("give both 'sphere_center' and 'sphere_radius', or neither")
        return self


class RecordingsSpec(_Strict):
    """The scenario-level ``[teaching]`` table: joint-state recordings that teach tracking tasks.

    Every taught task's reference becomes the GMR of its point's forward kinematics along the recordings (and a
    ``feature_point`` constraint on it uses them); see :func:`softprio.demos.load_recordings`.
    """

    recordings: Name | Annotated[list[Name], Field(min_length=1)]  # path, glob or folder, relative to the file
    topic: Name = "/joint_states"
    tasks: list[str] | None = None  # default: every tracking task
    align: Literal["phase", "dtw"] = "phase"
    split_gap: PositiveFloat | None = None  # [s]: one demonstration per stretch between longer pauses
    clamp: bool = False  # clamp joint values beyond the limits instead of rejecting the recording
    limit_tolerance: NonNegFloat = 0.01  # [rad, m]
    max_components: Annotated[int, Field(ge=1, le=50)] = 15
    # recorded joint name → the robot's, e.g. { left_shoulder_pan_joint = "shoulder_pan_joint" }; and a prefix that
    # recorded names lose (joint_prefix = "left_"); a name in 'joints' is mapped, the prefix applies to the others
    joints: dict[Name, Name] = Field(default_factory=dict)
    joint_prefix: str = ""


Quaternion = Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]
RotationMatrix = Annotated[list[Vector3], Field(min_length=3, max_length=3)]


class OrientationKey(_Strict):
    """A key orientation of a slerp path: ``at`` a fraction of the horizon, and a quaternion or a matrix."""

    at: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
    quat: Quaternion | None = None
    matrix: RotationMatrix | None = None

    @model_validator(mode="after")
    def _check_one(self) -> OrientationKey:
        if (self.quat is None) == (self.matrix is None):
            raise ValueError("a key orientation needs one of 'quat' [w, x, y, z] or 'matrix' [[...], [...], [...]]")
        return self


#: Task types and the keys each one takes (besides name, type, gain).
TASK_KEYS: dict[str, set[str]] = {
    "tracking": {"point", "reference", "waypoints", "teaching"},
    "reaching": {"point", "target", "tolerance", "arrival"},
    "orientation": {"point", "orientation", "orientation_keys", "tolerance"},
    "pose": {"point", "target", "waypoints", "reference", "orientation", "orientation_keys", "weight"},
    "posture": {"posture", "joints"},
}


class TaskSpec(_Strict):
    """One task. Types:

    - ``tracking``: a point follows ``reference`` (a built-in path or file) or ``waypoints``, or is taught;
    - ``reaching``: a point reaches ``target`` [m] (``tolerance`` [m], ``arrival``);
    - ``orientation``: a point's frame turns to ``orientation`` — ``"start"`` (hold it, the default), ``"taught"``
      (the average orientation of the ``[teaching]`` recordings at each instant), a quaternion [w, x, y, z] or a
      rotation matrix — or along ``orientation_keys`` (slerp between key orientations); ``tolerance`` [rad];
    - ``pose``: position (``target``, ``waypoints`` or ``reference``; default: hold the start) and orientation (as
      above) together, ``weight`` [m/rad] between them;
    - ``posture``: joints (``joints``, names; default all) held at ``posture`` (values [rad, m]; default: the
      start configuration).
    """

    name: Name
    point: Name | None = None
    type: Literal["tracking", "reaching", "orientation", "pose", "posture"]
    gain: NonNegFloat = 10.0
    # orientation and pose
    orientation: Literal["start", "taught"] | Quaternion | RotationMatrix | None = None
    orientation_keys: Annotated[list[OrientationKey], Field(min_length=2)] | None = None
    weight: PositiveFloat = 0.1
    # posture
    posture: Literal["start"] | Annotated[list[FiniteFloat], Field(min_length=1)] | None = None
    joints: Annotated[list[Name], Field(min_length=1)] | None = None
    # tracking
    reference: Name | None = None
    waypoints: list[Vector3] | None = None
    teaching: TeachingSpec | None = None
    # reaching
    target: Vector3 | None = None
    tolerance: NonNegFloat = 0.0
    arrival: Annotated[float, Field(gt=0, le=1)] = 1.0

    @model_validator(mode="after")
    def _check_kind(self) -> TaskSpec:
        if self.type in ("tracking", "reaching"):
            self._check_point_task()
        self._check_keys()
        if self.type == "posture":
            if self.joints is not None and len(set(self.joints)) != len(self.joints):
                raise ValueError(f"posture task {self.name!r}: 'joints' are repeated: {self.joints}")
            if isinstance(self.posture, list) and self.joints is not None and len(self.posture) != len(self.joints):
                raise ValueError(f"posture task {self.name!r}: 'posture' has {len(self.posture)} values for "
                                 f"{len(self.joints)} joints")
            return self
        if self.point is None:
            raise ValueError(f"{self.type} task {self.name!r} needs a 'point'")
        if self.type in ("orientation", "pose"):
            if self.type == "orientation" and self.tolerance >= 3.14159:
                raise ValueError(f"orientation task {self.name!r}: a tolerance of {self.tolerance:g} rad is beyond the "
                                 "largest angle between two orientations (π); give one below π")
            if self.orientation is not None and self.orientation_keys is not None:
                raise ValueError(f"{self.type} task {self.name!r}: give 'orientation' or 'orientation_keys', not both")
            keys = self.orientation_keys or []
            if any(b.at <= a.at for a, b in itertools.pairwise(keys)):
                raise ValueError(f"{self.type} task {self.name!r}: 'orientation_keys' need increasing 'at'")
            given = [k for k in ("target", "waypoints", "reference") if k in self.model_fields_set]
            if len(given) > 1:
                raise ValueError(f"pose task {self.name!r}: give one of 'target', 'waypoints', 'reference', not "
                                 f"{given}")
            if self.waypoints is not None and len(self.waypoints) < 2:
                raise ValueError(f"pose task {self.name!r}: 'waypoints' needs at least 2 points")
            return self
        return self

    def _check_keys(self) -> None:
        allowed = TASK_KEYS[self.type] | {"name", "type", "gain"}
        extra = sorted(self.model_fields_set - allowed)
        if extra:
            raise ValueError(f"{self.type} task {self.name!r} does not take {extra}; it takes "
                             f"{sorted(allowed - {'name', 'type'})}")

    def _check_point_task(self) -> None:
        if self.point is None:
            raise ValueError(f"{self.type} task {self.name!r} needs a 'point'")
        if self.type == "tracking":
            if self.reference is not None and self.waypoints is not None:
                raise ValueError(f"tracking task {self.name!r}: give one of 'reference' or 'waypoints', not both")
            if self.teaching is not None and self.teaching.source == "synthetic" and self.nominal_missing:
                raise ValueError(f"tracking task {self.name!r}: the synthetic teacher perturbs a 'reference' or "
                                 "'waypoints' path; give one")
            if self.target is not None or self.tolerance:
                raise ValueError(f"tracking task {self.name!r}: 'target' and 'tolerance' are for reaching tasks")
            if self.waypoints is not None and len(self.waypoints) < 2:
                raise ValueError(f"tracking task {self.name!r}: 'waypoints' needs at least 2 points")
            if "arrival" in self.model_fields_set:
                raise ValueError(f"tracking task {self.name!r}: 'arrival' is for reaching tasks")
        else:
            if self.target is None:
                raise ValueError(f"reaching task {self.name!r} needs a 'target' [x, y, z]")
            if self.reference is not None or self.waypoints is not None or self.teaching is not None:
                raise ValueError(f"reaching task {self.name!r}: 'reference', 'waypoints', 'teaching' are for "
                                 "tracking tasks")

    @property
    def nominal_missing(self) -> bool:
        """A tracking task without a path of its own (it must be taught)."""
        return self.reference is None and self.waypoints is None


class ConstraintSpec(_Strict):
    """An A-level constraint g ≤ 0.

    - ``feature_point``: the task's point passes within ``radius`` of the feature point of its teaching
      demonstrations (radius default: the demonstrations' own, see softprio.demos): g = min_t ‖p − c‖ − r.
    - ``pass_through``: the same with an explicit ``center`` [m] and ``radius``.
    - ``tolerance``: the task's final distance to its target is at most ``radius`` (default: the task's tolerance).
    - ``max_error``: the task's B-level metric is at most ``max``.
    - ``joint_limits``: no joint leaves its limits (max violation ≤ 0; the controller guarantees it).
    """

    type: Literal["feature_point", "pass_through", "tolerance", "max_error", "joint_limits"]
    task: Name | None = None
    radius: PositiveFloat | None = None
    center: Vector3 | None = None
    max: NonNegFloat | None = None
    n_clusters: Annotated[int, Field(ge=2, le=100)] = 10

    @model_validator(mode="after")
    def _check_kind(self) -> ConstraintSpec:
        if self.type != "joint_limits" and self.task is None:
            raise ValueError(f"a {self.type!r} constraint needs a 'task'")
        if self.type == "pass_through" and (self.center is None or self.radius is None):
            raise ValueError("a 'pass_through' constraint needs 'center' [x, y, z] and 'radius'")
        if self.type == "max_error" and self.max is None:
            raise ValueError("a 'max_error' constraint needs 'max'")
        used = {"feature_point": {"task", "radius", "n_clusters"}, "pass_through": {"task", "center", "radius"},
                "tolerance": {"task", "radius"}, "max_error": {"task", "max"}, "joint_limits": set()}[self.type]
        unused = sorted(self.model_fields_set - used - {"type"})
        if unused:
            raise ValueError(f"a {self.type!r} constraint does not use {unused}; it takes {sorted(used) or 'nothing'}")
        return self


class CostSpec(_Strict):
    tasks: Annotated[list[Name], Field(min_length=1)]
    # a task not to cost is left out of 'tasks'; 0 is refused
    weights: list[Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]] | None = None
    aggregate: Literal["sum", "balanced"] = "sum"

    @model_validator(mode="after")
    def _check_weights(self) -> CostSpec:
        twice = sorted({t for t in self.tasks if self.tasks.count(t) > 1})
        if twice:
            raise ValueError(f"'tasks' names {twice} more than once")
        if self.weights is not None and len(self.weights) != len(self.tasks):
            raise ValueError(f"'weights' has {len(self.weights)} entries for {len(self.tasks)} tasks")
        return self


class OptimizerSpec(_Strict):
    """The learner (:mod:`softprio.scenarios.learn`). ``method``: ``"portfolio"`` — many short (1+1)-CMA-ES runs,
    halved by merit, on every core (:mod:`softprio.scenarios.portfolio`); ``"population"`` — a (μ/μ_w, λ)-CMA-ES
    (pycma's) on the smooth bound of a balanced cost, its candidates on every core
    (:mod:`softprio.scenarios.population`); ``"restarts"`` — the thesis's one (1+1)-CMA-ES run, followed by what
    ``restart`` says when it stops early; ``"auto"`` — restarts with A-level
    constraints, else the population for a balanced cost given enough rollouts per parameter and the portfolio
    otherwise (:func:`softprio.scenarios.learn.search_method`; chosen on ``softprio bench learn``). ``runs``: the
    portfolio's members in its first round. ``threads``: threads evaluating rollouts at once, 0 for one per core; a
    seeded result does not depend on it. ``constants``: the (1+1)-CMA-ES's strategy constants, ``"paper"`` — Arnold &
    Hansen's (2010, 2012) as the thesis used them — or ``"tuned"`` (:data:`softprio.scenarios.learn.TUNED_CONSTANTS`: a
    stronger constraint update, the p_thresh rule and mirrored sampling; and the restarts method's first run a race of
    :data:`~softprio.scenarios.learn.RACE_RUNS` runs in a box transform, :mod:`softprio.scenarios.race`; better on
    ``softprio bench learn``).
    ``restart``: what the ``"restarts"`` method does when a run stops early (its step size or progress ran out) with
    rollouts left: ``"population"`` — the population search (:mod:`softprio.scenarios.population`) from the best point
    found, at σ0, for the rest of the stage; ``"starts"`` — the next (1+1) run from the next start (each strict
    hierarchy's corner of the box, then seeded random points), as in the thesis's setting."""

    max_evals: Annotated[int, Field(ge=1, le=MAX_EVALS)] = 1500
    sigma0: PositiveFloat = 3.0
    x0: list[FiniteFloat] | None = None
    method: Literal["auto", "portfolio", "population", "restarts"] = "auto"
    runs: Annotated[int, Field(ge=2, le=MAX_RUNS)] = 16
    threads: Annotated[int, Field(ge=0, le=MAX_THREADS)] = 0
    constants: Literal["tuned", "paper"] = "tuned"
    restart: Literal["population", "starts"] = "population"


class LearningSpec(_Strict):
    """What the learner searches besides the priorities, and what it may return (:mod:`softprio.scenarios.space`).

    ``gains``: learn every task's feedback gain [1/s] with the priorities, on a log scale inside ``gain_range``
    (default [1, 0.5 / dt]). ``strict_fallback``: return the best strict hierarchy (every task order, at the learned
    and at the tasks' own gains) when it beats the learned priorities, so a result is never worse than fixed
    priorities. ``refine``: coarse to fine, learn with ``priorities.n_rbf`` basis functions per task, then re-express
    the result on twice as many and continue, ``refine`` times (the budget split evenly over the stages). The thesis's
    setting is all three off (``softprio run --thesis``).
    """

    gains: bool = True
    refine: Annotated[int, Field(ge=0, le=4)] = 2
    gain_range: Annotated[list[PositiveFloat], Field(min_length=2, max_length=2)] | None = None
    strict_fallback: bool = True

    @model_validator(mode="after")
    def _check_range(self) -> LearningSpec:
        if self.gain_range is not None and not self.gain_range[0] < self.gain_range[1]:
            raise ValueError(f"gain_range must be [low, high] with low < high [1/s], got {self.gain_range}")
        return self


class ThesisSpec(_Strict):
    result: str = ""
    errors: dict[str, FiniteFloat] = Field(default_factory=dict)


class Scenario(_Strict):
    name: Name
    description: str = ""
    robot: Annotated[
        Annotated[str, Tag("robot-name")] | Annotated[RobotSpec, Tag("robot-table")],
        Discriminator(lambda v: "robot-table" if isinstance(v, dict | RobotSpec) else "robot-name"),
    ]
    q0: list[FiniteFloat] | Literal["reference"] | None = None
    dt: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.01
    n_steps: Annotated[int, Field(ge=1, le=100_000)] = 200
    seed: Seed = 0
    teaching_seed: Seed | None = None
    controller: ControllerSpec = Field(default_factory=ControllerSpec)
    priorities: PrioritySpec = Field(default_factory=PrioritySpec)
    tasks: Annotated[list[TaskSpec], Field(min_length=1)]
    constraints: list[ConstraintSpec] = Field(default_factory=list)
    teaching: RecordingsSpec | None = None
    cost: CostSpec
    optimizer: OptimizerSpec = Field(default_factory=OptimizerSpec)
    learning: LearningSpec = Field(default_factory=LearningSpec)
    thesis: ThesisSpec = Field(default_factory=ThesisSpec)
    base_dir: str = Field(default=".", exclude=True)

    @model_validator(mode="after")
    def _check_gains(self) -> Scenario:
        for i, task in enumerate(self.tasks):
            if task.gain * self.dt >= 2.0:
                raise ValueError(
                    f"tasks[{i}].gain: {task.gain:g} 1/s × dt {self.dt:g} s = {task.gain * self.dt:g} >= 2, where the "
                    f"discrete tracking loop (error × (1 − gain·dt) per step) diverges; use a gain below "
                    f"{2.0 / self.dt:g} 1/s"
                )
        gr = self.learning.gain_range
        if gr is not None and gr[1] * self.dt >= 2.0:
            raise ValueError(f"learning.gain_range: the top gain {gr[1]:g} 1/s × dt {self.dt:g} s = "
                             f"{gr[1] * self.dt:g} "
                             f">= 2, where the discrete tracking loop diverges; keep it below {2.0 / self.dt:g} 1/s")
        return self

    @model_validator(mode="after")
    def _check_robot(self) -> Scenario:
        if isinstance(self.robot, str) and self.robot not in BUILTIN_ROBOT_NAMES:
            close = difflib.get_close_matches(self.robot, BUILTIN_ROBOT_NAMES, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"robot: unknown built-in robot {self.robot!r}; expected one of "
                             f"{list(BUILTIN_ROBOT_NAMES)}, or a table with 'urdf' or 'dh'{hint}")
        if isinstance(self.robot, RobotSpec) and self.robot.start is not None and isinstance(self.q0, list):
            raise ValueError("give the start configuration once: 'q0' or 'robot.start', not both")
        return self

    @property
    def seed_of_teaching(self) -> int:
        """The seed of the teaching (synthetic teacher, GMR, k-means): ``teaching_seed``, else ``seed``."""
        return self.seed if self.teaching_seed is None else self.teaching_seed

    @property
    def recorded_tasks(self) -> list[str]:
        """Names of the tracking tasks the scenario-level ``[teaching]`` recordings teach."""
        if self.teaching is None:
            return []
        if self.teaching.tasks is not None:
            return list(self.teaching.tasks)
        return [t.name for t in self.tasks if t.type == "tracking" and t.teaching is None]

    @property
    def robot_name(self) -> str:
        """The robot's name as the file gives it: the built-in name, the table's ``name``, else the URDF file's stem
        (the loaded robot takes the URDF's own ``<robot name>`` then)."""
        if isinstance(self.robot, str):
            return self.robot
        if self.robot.name:
            return self.robot.name
        if self.robot.urdf is not None:
            return Path(self.robot.urdf).name.split(".")[0]
        return "dh_robot"

    @model_validator(mode="after")
    def _check_names(self) -> Scenario:
        names = [t.name for t in self.tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"task names must be distinct, got {names}")

        def known(name: str, where: str) -> None:
            if name not in names:
                close = difflib.get_close_matches(name, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ValueError(f"{where}: unknown task {name!r}; tasks are {names}{hint}")

        taught = set(self.recorded_tasks)
        if self.teaching is not None and self.teaching.tasks is not None:
            for t in self.teaching.tasks:
                known(t, "teaching.tasks")
                if next(s for s in self.tasks if s.name == t).type != "tracking":
                    kind = next(s for s in self.tasks if s.name == t).type
                    raise ValueError(f"teaching.tasks: task {t!r} is a {kind} task; recordings teach tracking tasks "
                                     "(and orientations: orientation = \"taught\" on an orientation or pose task)")
        for task in self.tasks:
            if task.name in taught and task.teaching is not None:
                raise ValueError(f"task {task.name!r} is taught twice: by [teaching] and by its own [tasks.teaching]")
            if task.type == "tracking" and task.nominal_missing and task.name not in taught and task.teaching is None:
                raise ValueError(f"tracking task {task.name!r} needs one of 'reference' or 'waypoints', or teaching "
                                 "(its own [tasks.teaching] or the scenario's [teaching] recordings)")
        for t in self.cost.tasks:
            known(t, "cost.tasks")
        for t in self.thesis.errors:
            known(t, "thesis.errors")
        for task in self.tasks:
            if task.orientation == "taught" and self.teaching is None:
                raise ValueError(f"task {task.name!r}: orientation = \"taught\" needs the scenario's [teaching] "
                                 "recordings")
        for i, c in enumerate(self.constraints):
            if c.task is not None:
                known(c.task, f"constraints[{i}].task")
                task = next(t for t in self.tasks if t.name == c.task)
                if task.type == "posture" and c.type != "max_error":
                    raise ValueError(f"constraints[{i}]: posture task {c.task!r} has no point; it takes only a "
                                     "'max_error' constraint")
                if c.type == "feature_point" and task.teaching is None and task.name not in taught:
                    raise ValueError(f"constraints[{i}]: a feature_point needs task {c.task!r} to have 'teaching'")
                if c.type == "tolerance" and task.type != "reaching":
                    raise ValueError(f"constraints[{i}]: a tolerance constraint needs a reaching task")
                if c.type == "tolerance" and c.radius is None and task.tolerance == 0:
                    raise ValueError(f"constraints[{i}]: give 'radius' or a tolerance on task {c.task!r}")
        if self.controller.order is not None:
            for t in self.controller.order:
                known(t, "controller.order")
            if sorted(self.controller.order) != sorted(names):
                raise ValueError(f"controller.order must list every task once, got {self.controller.order}")
        return self


#: Steps pydantic adds to a field path for the members of a union ("constrained-float", "list[...]", "literal[...]").
_UNION_MEMBER = re.compile(r"^(constrained-\w+|\w+\[.*\]|function-.*)$")


def _format_validation_error(exc: ValidationError, source: str) -> str:
    lines: list[str] = []
    for err in exc.errors():
        # drop pydantic's own steps (union tags and members, validator names) from the field path
        parts = [str(p) for p in err["loc"] if str(p) not in _UNION_TAGS and not _UNION_MEMBER.match(str(p))]
        loc = ".".join(parts) or "scenario"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "missing":
            msg = "missing required field"
        line = f"{loc}: {msg}"
        if line not in lines:
            lines.append(line)
    return f"invalid scenario {source}: " + "; ".join(lines)


def parse_scenario(data: dict[str, Any], source: str = "<mapping>", base_dir: str | Path = ".") -> Scenario:
    """Validate a scenario mapping; :class:`ConfigError` names every wrong field."""
    if not isinstance(data, dict):
        raise ConfigError(f"invalid scenario {source}: expected a mapping of scenario keys, got {type(data).__name__}")
    try:
        return Scenario.model_validate({**data, "base_dir": str(base_dir)})
    except ValidationError as exc:
        raise ConfigError(_format_validation_error(exc, source)) from None


#: The largest TOML file softprio reads [bytes] (a scenario or sweep is a few kB).
MAX_TOML_BYTES = 4 * 2**20


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The TOML file ``path`` as a mapping; one :class:`ConfigError` line for a file that is not valid TOML, not
    UTF-8, too large, nested too deep or holding an integer too long to convert."""
    where = f"{what} {str(path)!r}"
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise ConfigError(f"{where} cannot be read: {exc.strerror or exc}") from None
    if size > MAX_TOML_BYTES:
        raise ConfigError(f"{where} has {size:,} bytes; the limit is {MAX_TOML_BYTES:,}")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where} is not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where} is nested too deeply to be a scenario or sweep") from None
    except ValueError as exc:  # e.g. an integer of thousands of digits (Python's int conversion limit)
        raise ConfigError(f"{where} holds a value that cannot be read: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{where} cannot be read: {exc.strerror or exc}") from None


def load_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scenario file {str(p)!r} does not exist")
    data = read_toml(p, "scenario file")
    return parse_scenario(data, source=repr(str(p)), base_dir=p.parent)
