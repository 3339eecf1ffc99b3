"""Kinesthetic teaching from recorded joint states: CSV, NPZ and ROS bags → every task point by forward kinematics.

In kinesthetic teaching a person moves the robot by hand while it records its joint angles (thesis §1, §2.1.1).
One recording gives every point's demonstration at once: :meth:`JointRecordings.point_demonstrations` runs the
robot's forward kinematics over it.

Formats read by :func:`load_recordings`:

- **CSV**: a header with a ``t`` column [s] and one column per robot joint, named as the robot's joints, in any
  order; other columns are ignored.
- **NPZ**: ``t`` (T,) [s], ``q`` (T, m) and ``joint_names`` (m,) — or several recordings as ``t_0, q_0, t_1, q_1, …``
  with one ``joint_names`` (what :meth:`JointRecordings.to_npz` writes).
- **ROS 1 bags** (``.bag``) and **ROS 2 bags** (a folder with ``metadata.yaml``, sqlite3 or MCAP storage), read with
  ``rosbags`` (pure Python, no ROS installation), from a topic of type ``sensor_msgs/msg/JointState``. Messages are
  matched to the robot's joints by name, in whatever order they list them; extra joints (fingers, a head) are
  ignored, and so are whole messages that carry none of the robot's joints (a gripper's own publisher on the same
  topic; counted in ``skipped``). A message with some of the robot's joints but not all is an error. Time is the
  header stamp, or the bag's receive time where the stamp is zero.

Every recording's samples are sorted by time; samples with a repeated time stamp are dropped (the first is kept)
and counted. With ``split_gap`` a recording is cut wherever it pauses longer than that, one demonstration per
stretch (one bag holding several demonstrations). Joint values beyond the robot's limits by more than
``limit_tolerance`` are an error (or, with ``clamp=True``, clamped). Bad input raises
:class:`~softprio.errors.DemonstrationError` naming the file and, where it applies, the row or message index.
"""

from __future__ import annotations

import glob
import itertools
import re
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from softprio.demos.dataset import MIN_DEMONSTRATIONS, DemonstrationSet
from softprio.errors import DemonstrationError
from softprio.npzio import read_npz
from softprio.robots.robot import Robot

FloatArray = NDArray[np.float64]

#: The message type read from bags.
JOINT_STATE = "sensor_msgs/msg/JointState"
#: Default topic.
DEFAULT_TOPIC = "/joint_states"
#: Joint values may exceed the robot's limits by this much before they are an error [rad, or m] (encoder noise at a
#: limit).
DEFAULT_LIMIT_TOLERANCE = 0.01

_SUFFIXES = (".csv", ".npz", ".bag")


@dataclass(frozen=True)
class JointRecordings:
    """Joint trajectories recorded on one robot, one per demonstration.

    Attributes:
        robot: the robot they were recorded on (its joint order is the column order of ``q``).
        times: per recording, sample times (T_i,) [s], strictly increasing, starting at 0.
        q: per recording, joint values (T_i, n) [rad, m for prismatic joints], in the robot's joint order.
        sources: per recording, where it came from (the file, and the stretch when a bag was split).
        duplicates_dropped: per recording, samples dropped for a repeated time stamp.
        clamped: per recording, joint values clamped to the limits (only with ``clamp=True``).
        skipped: per recording, bag messages skipped because they carry none of the robot's joints.
    """

    robot: Robot
    times: tuple[FloatArray, ...]
    q: tuple[FloatArray, ...]
    sources: tuple[str, ...]
    duplicates_dropped: tuple[int, ...] = field(default=())
    clamped: tuple[int, ...] = field(default=())
    skipped: tuple[int, ...] = field(default=())

    def __post_init__(self) -> None:
        n = len(self.times)
        if len(self.q) != n or len(self.sources) != n:
            raise DemonstrationError("recordings: times, q and sources need one entry per recording")
        for name, default in (("duplicates_dropped", 0), ("clamped", 0), ("skipped", 0)):
            if not getattr(self, name):
                object.__setattr__(self, name, (default,) * n)

    @property
    def joint_names(self) -> list[str]:
        """The robot's joint names: the column names of every ``q``."""
        return list(self.robot.joint_names)

    def __len__(self) -> int:
        return len(self.times)

    def __repr__(self) -> str:
        return (f"JointRecordings({len(self)} recordings on {self.robot.name!r}, "
                f"{sum(t.shape[0] for t in self.times)} samples)")

    @property
    def durations(self) -> FloatArray:
        """Length of each recording [s], shape (n_recordings,)."""
        return np.array([float(t[-1] - t[0]) for t in self.times])

    def point_demonstrations(self, point: str) -> DemonstrationSet:
        """The demonstrations of ``point``: its forward kinematics along every recording (one per recording)."""
        self.robot.chain(point)  # unknown point -> InputError naming the valid ones
        if len(self) < MIN_DEMONSTRATIONS:
            raise DemonstrationError(f"demonstrations need at least {MIN_DEMONSTRATIONS} recordings, got {len(self)} "
                                     f"({', '.join(self.sources)}); with one long recording, split it (split_gap)")
        return DemonstrationSet.from_arrays(
            [self.robot.positions(point, q) for q in self.q], times=list(self.times),
            ids=[f"{i}:{Path(s).name}" for i, s in enumerate(self.sources)],  # unique even for equal names
        )  # fmt: skip

    def to_npz(self, path: str | Path) -> Path:
        """Write the recordings to one NPZ file (``t_i``, ``q_i``, ``joint_names``, ``sources``), readable by
        :func:`load_recordings`; returns the path."""
        if not isinstance(path, str | Path) or not str(path):
            raise DemonstrationError(f"to_npz needs a file path ending in .npz, got {path!r}")
        out = Path(path)
        if out.suffix.lower() != ".npz":
            raise DemonstrationError(f"to_npz writes an .npz file; give a path ending in .npz, got {str(out)!r}")
        if out.is_dir():
            raise DemonstrationError(f"to_npz: {str(out)!r} is a folder; give a file path ending in .npz")
        arrays: dict[str, Any] = {"joint_names": np.array(self.joint_names), "sources": np.array(self.sources)}
        for i, (t, q) in enumerate(zip(self.times, self.q, strict=True)):
            arrays[f"t_{i}"] = t
            arrays[f"q_{i}"] = q
        out.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out, **arrays)
        return out


# -- sources ----------------------------------------------------------------------------------------------------


def _natural_key(path: Path) -> list[object]:
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", path.name)]


def _is_ros2_bag(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def expand_sources(sources: str | Path | Sequence[str | Path]) -> list[Path]:
    """The recording files of ``sources``: a path, a list of paths, a glob, or a folder.

    A folder with ``metadata.yaml`` is one ROS 2 bag; any other folder contributes its ``.csv``, ``.npz`` and
    ``.bag`` files and the ROS 2 bags directly inside it, in natural order.
    """
    if sources is None or not isinstance(sources, str | Path | Sequence):
        raise DemonstrationError(f"recordings must be a path, a glob, a folder or a list of them, got {sources!r}")
    items = [sources] if isinstance(sources, str | Path) else list(sources)
    if not items:
        raise DemonstrationError("no recordings given")
    out: list[Path] = []
    for item in items:
        text = str(item)
        if any(ch in text for ch in "*?["):
            matches = sorted((Path(m) for m in glob.glob(text)), key=_natural_key)
            if not matches:
                raise DemonstrationError(f"recordings {text!r}: the pattern matches no file")
            out.extend(_expand_one(m) for m in matches)
            continue
        path = Path(item)
        if not path.exists():
            raise DemonstrationError(f"recording {text!r} does not exist")
        if path.is_dir() and not _is_ros2_bag(path):
            found = sorted((p for p in path.iterdir() if (p.is_file() and p.suffix.lower() in _SUFFIXES)
                            or _is_ros2_bag(p)), key=_natural_key)
            if not found:
                raise DemonstrationError(f"folder {text!r} holds no recordings (.csv, .npz, .bag files or ROS 2 "
                                         "bag folders)")
            out.extend(found)
        else:
            out.append(_expand_one(path))
    return out


def _expand_one(path: Path) -> Path:
    if path.is_dir() and not _is_ros2_bag(path):
        raise DemonstrationError(f"{str(path)!r} is a folder but not a ROS 2 bag (no metadata.yaml)")
    return path


# -- readers ----------------------------------------------------------------------------------------------------


@dataclass
class _Raw:
    """One recording as read: times (T,) and q (T, n) in the robot's order, unsorted; labels for messages."""

    where: str
    source: str  # the file, for JointRecordings.sources
    t: FloatArray
    q: FloatArray
    unit: str  # "line", "row" or "message": how a sample is named in messages
    labels: NDArray[np.int64]  # per sample, its number in that unit (a CSV file line, an NPZ row, a bag message)
    skipped: int = 0


@dataclass(frozen=True)
class JointNameMap:
    """How recorded joint names become the robot's: a name listed in ``joints`` (recorded name → robot joint name)
    is replaced; otherwise a name that starts with ``prefix`` loses it (``left_shoulder_pan_joint`` →
    ``shoulder_pan_joint`` with ``prefix = "left_"``); any other name stays as it is."""

    joints: Mapping[str, str] = field(default_factory=dict)
    prefix: str = ""

    def __call__(self, name: str) -> str:
        if name in self.joints:
            return self.joints[name]
        if self.prefix and name.startswith(self.prefix):
            return name[len(self.prefix):]
        return name

    def check(self, robot: Robot) -> None:
        """Every target of ``joints`` must be a joint of ``robot``."""
        unknown = sorted(v for v in self.joints.values() if v not in robot.joint_names)
        if unknown:
            raise DemonstrationError(f"joint map: {unknown} are not joints of robot {robot.name!r}; its joints are "
                                     f"{list(robot.joint_names)}")


_SAME_NAMES = JointNameMap()


def _column_map(names: Sequence[str], robot: Robot, where: str, rename: JointNameMap = _SAME_NAMES) -> list[int]:
    renamed = [rename(n) for n in names]
    twice = sorted({n for n in renamed if renamed.count(n) > 1 and n in robot.joint_names})
    if twice:
        raise DemonstrationError(f"{where}: robot joints {twice} are recorded twice after the joint map "
                                 f"({list(names)})")
    index = {n: i for i, n in enumerate(renamed)}
    missing = [j for j in robot.joint_names if j not in index]
    if missing:
        hint = "" if rename != _SAME_NAMES else "; map recorded names to the robot's with [teaching] joints or prefix"
        raise DemonstrationError(f"{where}: robot joints {missing} are not recorded; it has {list(names)}{hint}")
    return [index[j] for j in robot.joint_names]


def _read_csv(path: Path, robot: Robot, rename: JointNameMap = _SAME_NAMES) -> list[_Raw]:
    """A CSV recording; messages name file lines (the header is line 1)."""
    where = f"recording {str(path)!r}"
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DemonstrationError(f"{where} cannot be read: {exc}") from None
    if not lines:
        raise DemonstrationError(f"{where} is empty; expected a header with 't' and the joint names")
    header = [h.strip() for h in lines[0].split(",")]
    repeated = sorted({h for h in header if header.count(h) > 1})
    if repeated:
        raise DemonstrationError(f"{where}: columns {repeated} appear more than once in the header")
    if "t" not in header:
        raise DemonstrationError(f"{where}: the header needs a 't' column (time, s); it has {header}")
    cols = [header.index("t"), *_column_map(header, robot, where, rename)]
    numbers = np.array([k + 1 for k, line in enumerate(lines) if k > 0 and line.strip()], dtype=np.int64)
    body = [lines[k - 1] for k in numbers]
    for k, line in zip(numbers, body, strict=True):
        if line.count(",") != len(header) - 1:
            raise DemonstrationError(f"{where}, line {k}: {line.count(',') + 1} cells, the header has {len(header)}")
    try:
        table = np.loadtxt(body, delimiter=",", usecols=cols, ndmin=2, dtype=float)
    except ValueError:
        names = ["t", *robot.joint_names]
        for k, line in zip(numbers, body, strict=True):
            cells = line.split(",")
            for c, name in zip(cols, names, strict=True):
                try:
                    float(cells[c])
                except ValueError:
                    raise DemonstrationError(f"{where}, line {k}, column {name!r}: cannot read {cells[c].strip()!r} "
                                             "as a number") from None
        raise  # pragma: no cover - loadtxt failed on something every cell passed
    if table.shape[0] == 0:
        table = np.zeros((0, len(cols)))
    return [_Raw(where, str(path), table[:, 0].copy(), np.ascontiguousarray(table[:, 1:]), "line", numbers)]


def _read_npz(path: Path, robot: Robot, rename: JointNameMap = _SAME_NAMES) -> list[_Raw]:
    where = f"recording {str(path)!r}"
    data = read_npz(path, where, DemonstrationError)
    if "joint_names" not in data:
        raise DemonstrationError(f"{where}: needs a 'joint_names' array; it has {sorted(data)}")
    names = [str(n) for n in np.asarray(data["joint_names"]).ravel()]
    cols = _column_map(names, robot, where, rename)
    if "t" in data:
        keys = [("t", "q")]
    else:
        count = len([k for k in data if re.fullmatch(r"t_\d+", k)])
        keys = [(f"t_{i}", f"q_{i}") for i in range(count)]
        if not keys:
            raise DemonstrationError(f"{where}: needs 't' and 'q' (or t_0, q_0, …); it has {sorted(data)}")
    out = []
    for tk, qk in keys:
        if qk not in data or tk not in data:
            raise DemonstrationError(f"{where}: {tk!r} has no matching {qk!r}")
        for key in (tk, qk):
            if data[key].dtype.kind not in "fiu":
                raise DemonstrationError(f"{where}: {key!r} must be numbers, got dtype {data[key].dtype}")
        t = np.asarray(data[tk], dtype=float).ravel()
        q = np.asarray(data[qk], dtype=float)
        if q.ndim != 2 or q.shape != (t.shape[0], len(names)):
            raise DemonstrationError(f"{where}: {qk!r} must have shape ({t.shape[0]}, {len(names)}) for "
                                     f"{t.shape[0]} times and {len(names)} joint names, got {q.shape}")
        label = where if len(keys) == 1 else f"{where} ({qk})"
        source = str(path) if len(keys) == 1 else f"{path}#{qk}"
        out.append(_Raw(label, source, t, np.ascontiguousarray(q[:, cols]), "row", np.arange(t.shape[0])))
    return out


def _read_bag(path: Path, robot: Robot, topic: str, rename: JointNameMap = _SAME_NAMES) -> list[_Raw]:
    kind = "ROS 2 bag" if path.is_dir() else "bag"
    where = f"{kind} {str(path)!r}"
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # pragma: no cover - a core dependency
        raise DemonstrationError(f"reading {where} needs the 'rosbags' package: {exc}") from None
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([path], default_typestore=typestore)
        reader.open()
    except Exception as exc:  # rosbags raises its own reader errors, and OSError/KeyError on broken files
        raise DemonstrationError(f"{where} cannot be read (not a bag, or truncated): "
                                 f"{type(exc).__name__}: {exc}") from None
    try:
        present = sorted({(c.topic, c.msgtype) for c in reader.connections})
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            listing = ", ".join(f"{t} ({m})" for t, m in present) or "none"
            raise DemonstrationError(f"{where} has no topic {topic!r}; topics: {listing}")
        wrong = sorted({c.msgtype for c in conns if c.msgtype != JOINT_STATE})
        if wrong:
            raise DemonstrationError(f"{where}: topic {topic!r} carries {wrong[0]}, not {JOINT_STATE}")
        times: list[float] = []
        rows: list[FloatArray] = []
        maps: dict[tuple[str, ...], list[int] | None] = {}
        robot_joints = set(robot.joint_names)
        seen: set[str] = set()
        indices: list[int] = []  # message index of every kept sample, for messages
        index = 0
        skipped = 0
        layouts: dict[tuple[int, int], _Layout | None] = {}
        try:
            for conn, received_ns, raw in reader.messages(connections=conns):
                key = (conn.id, len(raw))
                fast = layouts.get(key)
                if fast is not None and raw[fast.mid_start:fast.mid_end] == fast.mid:
                    # the same frame id and joint names as the message the layout was read from: positions and
                    # stamp at the same bytes
                    if fast.cols is None:
                        skipped += 1
                        index += 1
                        continue
                    sec, nanosec = struct.unpack_from(fast.stamp_format, raw, fast.stamp_offset)
                    t = sec + 1e-9 * nanosec if (sec or nanosec) else 1e-9 * received_ns
                    times.append(float(t))
                    rows.append(np.frombuffer(raw, dtype="<f8", count=fast.n, offset=fast.position_offset)[fast.cols])
                    indices.append(index)
                    index += 1
                    continue
                msg: Any = reader.deserialize(raw, conn.msgtype)
                names = tuple(msg.name)
                if names not in maps:
                    # a message with none of the robot's joints is another publisher's (a gripper's): skipped
                    maps[names] = _column_map(names, robot, f"{where}, message {index}", rename) if (
                        robot_joints & {rename(n) for n in names}) else None
                    seen.update(names)
                cols = maps[names]
                if cols is None:
                    skipped += 1
                    index += 1
                    continue
                position = np.asarray(msg.position, dtype=np.float64)
                if position.shape[0] != len(names):
                    raise DemonstrationError(f"{where}, message {index}: {len(names)} joint names but "
                                             f"{position.shape[0]} positions")
                layouts[key] = _layout(raw, msg, position, cols)  # the latest decoded message of its kind
                stamp = msg.header.stamp
                t = stamp.sec + 1e-9 * stamp.nanosec if (stamp.sec or stamp.nanosec) else 1e-9 * received_ns
                times.append(float(t))
                rows.append(position[cols])
                indices.append(index)
                index += 1
        except DemonstrationError:
            raise
        except Exception as exc:  # a message that cannot be decoded: truncated or corrupt
            raise DemonstrationError(f"{where}, message {index}: cannot be read (truncated or corrupt bag): "
                                     f"{type(exc).__name__}: {exc}") from None
    finally:
        reader.close()
    if not rows and skipped:
        raise DemonstrationError(f"{where}: no message on {topic!r} carries the robot's joints {robot.joint_names}; "
                                 f"they carry {sorted(seen)}")
    q = np.stack(rows) if rows else np.zeros((0, robot.n_joints))
    return [_Raw(where, str(path), np.asarray(times, dtype=float), q, "message", np.asarray(indices, dtype=np.int64),
                 skipped)]


@dataclass(frozen=True)
class _Layout:
    """Where a JointState message's stamp and positions lie in its serialised bytes, read from one message of a
    connection by decoding it: every later message of that connection with the same length and the same bytes
    between the stamp and the positions (frame id, joint names) has them at the same places, so it is read by
    slicing instead of decoding (rosbags' decoding is most of a bag's reading time)."""

    stamp_offset: int
    stamp_format: str
    position_offset: int
    n: int
    mid_start: int
    mid_end: int
    mid: bytes
    cols: list[int] | None


def _layout(raw: bytes, msg: Any, position: FloatArray, cols: list[int] | None) -> _Layout | None:
    """The layout of ``raw`` (the serialised ``msg``), or None when its stamp or positions are not found once
    exactly (then every message of its kind is decoded)."""
    stamp = msg.header.stamp
    if not position.size or not (stamp.sec or stamp.nanosec) or stamp.sec < 0:
        return None
    stamp_bytes = struct.pack("<iI", int(stamp.sec), int(stamp.nanosec))
    pos_bytes = position.astype("<f8").tobytes()
    s_off, p_off = raw.find(stamp_bytes), raw.find(pos_bytes)
    if s_off < 0 or p_off < 0 or raw.find(stamp_bytes, s_off + 1) >= 0 or raw.find(pos_bytes, p_off + 1) >= 0:
        return None
    if not s_off + 8 <= p_off:
        return None
    return _Layout(s_off, "<iI", p_off, int(position.size), s_off + 8, p_off, bytes(raw[s_off + 8:p_off]),
                   None if cols is None else list(cols))


def _read(path: Path, robot: Robot, topic: str, rename: JointNameMap = _SAME_NAMES) -> list[_Raw]:
    if path.is_dir() or path.suffix.lower() == ".bag":
        return _read_bag(path, robot, topic, rename)
    if path.suffix.lower() == ".csv":
        return _read_csv(path, robot, rename)
    if path.suffix.lower() == ".npz":
        return _read_npz(path, robot, rename)
    raise DemonstrationError(f"recording {str(path)!r}: unknown format; expected .csv, .npz, .bag or a ROS 2 bag "
                             "folder")


# -- checks -----------------------------------------------------------------------------------------------------


def _check_and_order(
    raw: _Raw, robot: Robot, limit_tolerance: float, clamp: bool, split_gap: float | None
) -> list[tuple[str, FloatArray, FloatArray, int, int, int]]:
    """Validate one raw recording; sort, drop repeated stamps, clamp or reject limits, split at gaps."""
    t, q = raw.t, raw.q
    bad_t = np.flatnonzero(~np.isfinite(t))
    bad_q = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if bad_t.size or bad_q.size:
        k = int(min(bad_t.min(initial=t.size), bad_q.min(initial=t.size)))
        what = "time" if k in set(bad_t.tolist()) else "joint values"
        raise DemonstrationError(f"{raw.where}, {raw.unit} {raw.labels[k]}: non-finite {what} (NaN or inf)")
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    over = (q < lo - limit_tolerance) | (q > hi + limit_tolerance)
    clamped = 0
    if np.any(over):
        if not clamp:
            k, j = (int(v[0]) for v in np.nonzero(over))
            unit = "m" if robot.joint_types[j] == "prismatic" else "rad"
            raise DemonstrationError(
                f"{raw.where}, {raw.unit} {raw.labels[k]}: joint {robot.joint_names[j]!r} = {q[k, j]:.6g} {unit} is "
                f"outside its limits [{lo[j]:.6g}, {hi[j]:.6g}] by more than {limit_tolerance:g}; "
                "pass clamp=True (teaching.clamp = true) to clamp"
            )
    if clamp:
        inside = np.clip(q, lo, hi)
        clamped = int(np.count_nonzero(inside != q))
        q = inside
    else:
        q = np.clip(q, lo, hi)  # within the tolerance: onto the limits
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    keep = np.ones(t.shape[0], dtype=bool)
    keep[1:] = np.diff(t) > 0
    dropped = int(np.count_nonzero(~keep))
    t, q = t[keep], q[keep]
    pieces = [(0, t.shape[0])]
    if split_gap is not None and t.shape[0] > 1:
        cuts = np.flatnonzero(np.diff(t) > split_gap) + 1
        bounds = [0, *cuts.tolist(), t.shape[0]]
        pieces = list(itertools.pairwise(bounds))
    out = []
    for s, (a, b) in enumerate(pieces):
        label = raw.where if len(pieces) == 1 else f"{raw.where} (stretch {s}, t = {t[a]:.3f}–{t[b - 1]:.3f} s)"
        if b - a < 2:
            raise DemonstrationError(f"{label}: needs at least 2 samples with distinct times, has {b - a}")
        ts = t[a:b] - t[a]
        source = raw.source if len(pieces) == 1 else f"{raw.source}#{s}"
        out.append((source, np.ascontiguousarray(ts), np.ascontiguousarray(q[a:b]), dropped if s == 0 else 0,
                    clamped if s == 0 else 0, raw.skipped if s == 0 else 0))
    return out


def load_recordings(
    sources: str | Path | Sequence[str | Path],
    robot: Robot,
    *,
    topic: str = DEFAULT_TOPIC,
    split_gap: float | None = None,
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE,
    clamp: bool = False,
    joint_map: JointNameMap | None = None,
) -> JointRecordings:
    """Read joint-state recordings of ``robot`` (see the module docstring for formats and checks).

    Args:
        sources: a path, a list of paths, a glob (``"demos/*.bag"``) or a folder.
        robot: the robot; its joint names select and order the recorded columns.
        topic: the bags' ``sensor_msgs/msg/JointState`` topic.
        split_gap: cut a recording where consecutive samples are more than this apart [s] (default: never).
        limit_tolerance: how far beyond the joint limits a value may be before it is an error [rad, m].
        clamp: clamp values beyond the limits instead of raising.
        joint_map: how recorded joint names become the robot's (:class:`JointNameMap`; default: the same names).

    Returns:
        :class:`JointRecordings`, one per file (or per stretch with ``split_gap``), times starting at 0.
    """
    from softprio.checks import as_float

    if not isinstance(robot, Robot):
        raise DemonstrationError(f"robot must be a softprio Robot (whose joints the recordings hold), got {robot!r}")
    if not isinstance(topic, str) or not topic:
        raise DemonstrationError(f"topic must be a ROS topic name, e.g. {DEFAULT_TOPIC!r}, got {topic!r}")
    if split_gap is not None:
        split_gap = as_float(split_gap, "split_gap [s]", DemonstrationError)
    limit_tolerance = as_float(limit_tolerance, "limit_tolerance [rad, m]", DemonstrationError)
    if split_gap is not None and not split_gap > 0:
        raise DemonstrationError(f"split_gap must be a number > 0 [s], got {split_gap}")
    if not limit_tolerance >= 0:
        raise DemonstrationError(f"limit_tolerance must be a number >= 0, got {limit_tolerance}")
    rename = _SAME_NAMES if joint_map is None else joint_map
    if not isinstance(rename, JointNameMap):
        raise DemonstrationError(f"joint_map must be a JointNameMap, got {joint_map!r}")
    rename.check(robot)
    pieces = []
    for path in expand_sources(sources):
        for raw in _read(path, robot, topic, rename):
            pieces.extend(_check_and_order(raw, robot, limit_tolerance, clamp, split_gap))
    return JointRecordings(
        robot=robot,
        times=tuple(p[1] for p in pieces),
        q=tuple(p[2] for p in pieces),
        sources=tuple(p[0] for p in pieces),
        duplicates_dropped=tuple(p[3] for p in pieces),
        clamped=tuple(p[4] for p in pieces),
        skipped=tuple(p[5] for p in pieces),
    )


def save_recording_csv(path: str | Path, times: FloatArray, q: FloatArray, joint_names: Sequence[str]) -> Path:
    """Write one recording as CSV (``t`` then one column per joint), the format :func:`load_recordings` reads."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    table = np.column_stack([np.asarray(times, dtype=float), np.asarray(q, dtype=float)])
    np.savetxt(out, table, delimiter=",", header=",".join(["t", *joint_names]), comments="", fmt="%.17g")
    return out


def write_joint_state_bag(
    path: str | Path,
    times: FloatArray,
    q: FloatArray,
    joint_names: Sequence[str],
    *,
    ros: int = 2,
    storage: str = "sqlite3",
    topic: str = DEFAULT_TOPIC,
    stamps: bool = True,
) -> Path:
    """Write one recording as a bag of ``sensor_msgs/msg/JointState`` messages with rosbags' own writers.

    Args:
        path: a ``.bag`` file (``ros=1``) or a folder to create (``ros=2``).
        times: sample times (T,) [s], ≥ 0; also the receive times.
        q: joint values (T, m), one column per name.
        ros: 1 (ROS 1 bag) or 2 (ROS 2 bag).
        storage: ROS 2 storage, ``"sqlite3"`` or ``"mcap"``.
        stamps: write header stamps (otherwise zero stamps: readers fall back to the receive times).
    """
    from rosbags.typesys import Stores, get_typestore

    out = Path(path)
    t = np.asarray(times, dtype=float)
    vals = np.asarray(q, dtype=float)
    if vals.shape != (t.shape[0], len(joint_names)):
        raise DemonstrationError(f"q must have shape ({t.shape[0]}, {len(joint_names)}), got {vals.shape}")
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    msg_type = store.types[JOINT_STATE]
    header_type = store.types["std_msgs/msg/Header"]
    time_type = store.types["builtin_interfaces/msg/Time"]
    empty = np.zeros(0)

    def message(k: int) -> Any:
        sec, nsec = (int(t[k]), round((t[k] - int(t[k])) * 1e9)) if stamps else (0, 0)
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        head: dict[str, Any] = {"stamp": time_type(sec=sec, nanosec=nsec), "frame_id": ""}
        if ros == 1:
            head["seq"] = k
        position = np.ascontiguousarray(vals[k], dtype=np.float64)  # the serialisers need contiguous float64
        return msg_type(header=header_type(**head), name=list(joint_names), position=position, velocity=empty,
                        effort=empty)

    receive = np.round(t * 1e9).astype(np.int64)
    if ros == 1:
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(out) as writer:
            conn = writer.add_connection(topic, JOINT_STATE, typestore=store)
            for k in range(t.shape[0]):
                writer.write(conn, int(receive[k]), store.serialize_ros1(message(k), JOINT_STATE))
        return out
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
    with Writer2(out, version=8, storage_plugin=plugin) as writer2:
        conn2 = writer2.add_connection(topic, JOINT_STATE, typestore=store)
        for k in range(t.shape[0]):
            writer2.write(conn2, int(receive[k]), store.serialize_cdr(message(k), JOINT_STATE))
    return out
