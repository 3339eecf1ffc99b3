"""Recorded joint states: CSV, NPZ, ROS 1 and ROS 2 bags (written with rosbags' own writers), FK, bad input,
the simulated teaching session, and scenarios taught from recordings."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from softprio import DemonstrationError, InputError
from softprio.demos import (
    JointRecordings,
    expand_sources,
    load_recordings,
    save_recording_csv,
    simulate_teaching,
    write_joint_state_bag,
)
from softprio.robots import kuka_lwr4, nao_two_arms, panda, start_configuration
from softprio.robots.builtin import PANDA_READY
from softprio.tasks import TrackingTask

PANDA = panda()
NAMES = PANDA.joint_names


def joint_motion(n: int = 400, dt: float = 0.002, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth Panda motion from the ready pose: times (n,) [s] from 100 s (a clock's time: a zero stamp means
    "no stamp") and q (n, 7)."""
    rng = np.random.default_rng(seed)
    tau = dt * np.arange(n)
    amp = rng.uniform(-0.3, 0.3, 7)
    q = np.asarray(PANDA_READY) + np.sin(np.pi * tau / tau[-1])[:, None] * amp
    t = 100.0 + tau
    return t, q


# -- bags written with rosbags' own writers: shuffled names, extra joints, zero stamps, unsorted, duplicates ------


Message = tuple[float | None, float, list[str], list[float]]


def write_messages(path: Path, ros: int, storage: str, messages: list[Message], topic: str = "/joint_states",
                   extra_topic: bool = True) -> Path:
    """A bag with one JointState per ``(stamp [s] or None for a zero stamp, receive time [s], names, positions)``."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    js, header, stamp_t = (store.types[k] for k in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header",
                                                    "builtin_interfaces/msg/Time"))
    string = store.types["std_msgs/msg/String"]

    def encode(msg: object, msgtype: str) -> bytes:
        return store.serialize_ros1(msg, msgtype) if ros == 1 else store.serialize_cdr(msg, msgtype)

    def js_msg(i: int, stamp: float | None, names: list[str], pos: list[float]) -> object:
        sec = 0 if stamp is None else int(stamp)
        nsec = 0 if stamp is None else round((stamp - sec) * 1e9)
        head = {"stamp": stamp_t(sec=sec, nanosec=nsec), "frame_id": "base"}
        if ros == 1:
            head["seq"] = i
        return js(header=header(**head), name=names, position=np.ascontiguousarray(pos, dtype=np.float64),
                  velocity=np.zeros(0), effort=np.zeros(0))

    if ros == 1:
        from rosbags.rosbag1 import Writer as W1

        writer: object = W1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer as W2

        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[storage]
        writer = W2(path, version=8, storage_plugin=plugin)
    with writer as w:  # type: ignore[attr-defined]
        conn = w.add_connection(topic, "sensor_msgs/msg/JointState", typestore=store)
        other = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store) if extra_topic else None
        for i, (stamp, received, names, pos) in enumerate(messages):
            w.write(conn, round(received * 1e9), encode(js_msg(i, stamp, names, pos), "sensor_msgs/msg/JointState"))
            if other is not None and i == 0:
                w.write(other, round(received * 1e9), encode(string(data="hello"), "std_msgs/msg/String"))
    return path


def shuffled_messages(t: np.ndarray, q: np.ndarray, seed: int = 1, zero_stamps: bool = False):
    """Messages with a new joint order each time, two extra joints, and stamps (or zeros)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(t.shape[0]):
        names = [*NAMES, "panda_finger_joint1", "head_pan"]
        pos = [*q[k], 0.02, 0.5]
        perm = rng.permutation(len(names))
        out.append((None if zero_stamps else float(t[k]), float(t[k]) + 0.003, [names[i] for i in perm],
                    [pos[i] for i in perm]))
    return out


@pytest.mark.parametrize(("ros", "storage"), [(1, ""), (2, "sqlite3"), (2, "mcap")])
def test_bags_map_names_ignore_extra_joints_and_use_stamps(tmp_path: Path, ros: int, storage: str) -> None:
    t, q = joint_motion()
    path = tmp_path / ("demo.bag" if ros == 1 else f"demo_{storage}")
    messages = shuffled_messages(t, q)
    # out of order, and one sample twice
    messages[10], messages[11] = messages[11], messages[10]
    messages.insert(20, messages[20])
    write_messages(path, ros, storage, messages)
    rec = load_recordings(path, PANDA)
    assert len(rec) == 1 and rec.joint_names == NAMES and rec.sources == (str(path),)
    assert rec.duplicates_dropped == (1,)
    np.testing.assert_allclose(rec.q[0], q, rtol=0, atol=0)
    np.testing.assert_allclose(rec.times[0], t - t[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("ros", "storage"), [(1, ""), (2, "mcap")])
def test_zero_stamps_fall_back_to_receive_times(tmp_path: Path, ros: int, storage: str) -> None:
    t, q = joint_motion(n=50)
    path = write_messages(tmp_path / ("z.bag" if ros == 1 else "z"), ros, storage,
                          shuffled_messages(t, q, zero_stamps=True))
    rec = load_recordings(path, PANDA)
    np.testing.assert_allclose(rec.times[0], t - t[0], atol=1e-9)  # receive times, offset removed
    np.testing.assert_array_equal(rec.q[0], q)


def test_split_gap_cuts_one_bag_into_demonstrations(tmp_path: Path) -> None:
    t, q = joint_motion(n=100)
    t2 = np.concatenate([t, t + t[-1] + 2.0])  # a 2 s pause between two demonstrations
    q2 = np.concatenate([q, q[::-1]])
    path = write_joint_state_bag(tmp_path / "two", t2, q2, NAMES)
    rec = load_recordings(path, PANDA, split_gap=0.5)
    assert len(rec) == 2 and rec.sources == (f"{path}#0", f"{path}#1")
    np.testing.assert_array_equal(rec.q[1], q[::-1])
    np.testing.assert_allclose(rec.times[1], t - t[0], atol=1e-9)
    assert len(load_recordings(path, PANDA)) == 1


def test_csv_and_npz_in_any_column_order(tmp_path: Path) -> None:
    t, q = joint_motion()
    order = [3, 0, 6, 1, 5, 2, 4]
    names = [NAMES[i] for i in order] + ["gripper"]
    table = np.column_stack([q[:, order], np.zeros(t.shape[0])])
    csv = save_recording_csv(tmp_path / "a.csv", t, table, names)
    np.savez(tmp_path / "b.npz", t=t, q=table, joint_names=np.array(names))
    rec = load_recordings([csv, tmp_path / "b.npz"], PANDA)
    for qi in rec.q:
        np.testing.assert_array_equal(qi, q)
    out = rec.to_npz(tmp_path / "all" / "rec.npz")
    again = load_recordings(out, PANDA)
    assert len(again) == 2
    for a, b in zip(rec.q, again.q, strict=True):
        np.testing.assert_array_equal(a, b)


def test_sources_glob_folder_and_list(tmp_path: Path) -> None:
    t, q = joint_motion(n=30)
    for i in (10, 2, 1):
        save_recording_csv(tmp_path / f"demo{i}.csv", t, q, NAMES)
    write_joint_state_bag(tmp_path / "bag2", t, q, NAMES)
    (tmp_path / "notes.txt").write_text("not a recording", encoding="utf-8")
    assert [p.name for p in expand_sources(tmp_path)] == ["bag2", "demo1.csv", "demo2.csv", "demo10.csv"]
    assert [p.name for p in expand_sources(str(tmp_path / "demo*.csv"))] == ["demo1.csv", "demo2.csv", "demo10.csv"]
    assert len(load_recordings([tmp_path / "demo1.csv", tmp_path / "bag2"], PANDA)) == 2
    with pytest.raises(DemonstrationError, match="matches no file"):
        expand_sources(str(tmp_path / "*.bag"))
    with pytest.raises(DemonstrationError, match="does not exist"):
        expand_sources(tmp_path / "missing.csv")


def test_point_demonstrations_are_the_forward_kinematics(tmp_path: Path) -> None:
    t, q = joint_motion(n=200)
    t2, q2 = joint_motion(n=150, seed=1)
    one = load_recordings(save_recording_csv(tmp_path / "a.csv", t, q, NAMES), PANDA)
    with pytest.raises(DemonstrationError, match="need at least 2 recordings, got 1"):
        one.point_demonstrations("ee")
    rec = load_recordings([tmp_path / "a.csv", save_recording_csv(tmp_path / "b.csv", t2, q2, NAMES)], PANDA)
    for point in ("ee", "elbow"):
        demos = rec.point_demonstrations(point)
        for i, (qs, ts) in enumerate(((q, t), (q2, t2))):
            expected = np.array([PANDA.position(point, qk) for qk in qs])
            np.testing.assert_allclose(demos.positions[i], expected, rtol=0, atol=1e-14)
            np.testing.assert_allclose(demos.times[i], ts - ts[0], atol=1e-12)
    with pytest.raises(InputError, match="unknown point 'hand'"):
        rec.point_demonstrations("hand")


@pytest.mark.parametrize("robot_factory", [kuka_lwr4, nao_two_arms, panda])
def test_batched_forward_kinematics_equal_the_per_sample_model(robot_factory) -> None:
    robot = robot_factory()
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    q = np.random.default_rng(5).uniform(lo, hi, size=(300, robot.n_joints))
    for point in robot.point_names:
        per_sample = np.array([robot.position(point, qk) for qk in q])
        for impl in ("compiled", "numpy"):
            np.testing.assert_allclose(robot.positions(point, q, impl), per_sample, rtol=0, atol=1e-14)


# -- bad input ---------------------------------------------------------------------------------------------------


def test_bag_errors_name_the_file_and_message(tmp_path: Path) -> None:
    t, q = joint_motion(n=20)
    path = write_messages(tmp_path / "a", 2, "sqlite3", shuffled_messages(t, q))
    with pytest.raises(DemonstrationError, match=r"has no topic '/joint_state'; topics: /chatter \(std_msgs/msg/String"
                                                 r"\), /joint_states \(sensor_msgs/msg/JointState\)"):
        load_recordings(path, PANDA, topic="/joint_state")
    with pytest.raises(DemonstrationError, match="topic '/chatter' carries std_msgs/msg/String, not "
                                                 "sensor_msgs/msg/JointState"):
        load_recordings(path, PANDA, topic="/chatter")
    nan = shuffled_messages(t, q)
    nan[7] = (nan[7][0], nan[7][1], NAMES, [*q[7, :3], np.nan, *q[7, 4:]])
    with pytest.raises(DemonstrationError, match=r"ROS 2 bag '.*nan', message 7: non-finite joint values"):
        load_recordings(write_messages(tmp_path / "nan", 2, "mcap", nan), PANDA)
    short = write_messages(tmp_path / "short.bag", 1, "", shuffled_messages(t[:1], q[:1]))
    with pytest.raises(DemonstrationError, match="needs at least 2 samples with distinct times, has 1"):
        load_recordings(short, PANDA)
    missing = [(s, r, n[:-3], p[:-3]) for s, r, n, p in shuffled_messages(t, q)]
    with pytest.raises(DemonstrationError, match=r"message 0: robot joints \[.*\] are not recorded"):
        load_recordings(write_messages(tmp_path / "missing", 2, "sqlite3", missing), PANDA)


def test_limits_are_checked_or_clamped(tmp_path: Path) -> None:
    t, q = joint_motion(n=30)
    q = q.copy()
    q[12, 3] = PANDA.joint_limits[3, 1] + 0.2  # joint 4 well above its upper limit
    q[13, 3] = PANDA.joint_limits[3, 1] + 0.005  # within the tolerance
    path = save_recording_csv(tmp_path / "over.csv", t, q, NAMES)
    with pytest.raises(DemonstrationError, match=r"over.csv', line 14: joint 'panda_joint4' = 0.1302 rad is outside "
                                                 r"its limits \[-3.0718, -0.0698\] by more than 0.01; pass clamp=True"):
        load_recordings(path, PANDA)
    rec = load_recordings(path, PANDA, clamp=True)
    assert rec.clamped == (2,)
    assert rec.q[0][:, 3].max() == PANDA.joint_limits[3, 1]


def test_broken_files_raise_demonstration_errors(tmp_path: Path) -> None:
    t, q = joint_motion(n=200)
    bag = write_joint_state_bag(tmp_path / "full.bag", t, q, NAMES, ros=1)
    data = bag.read_bytes()
    (tmp_path / "cut.bag").write_bytes(data[: len(data) // 2])
    with pytest.raises(DemonstrationError, match=r"cut.bag'.*(cannot be read|truncated)"):
        load_recordings(tmp_path / "cut.bag", PANDA)
    (tmp_path / "text.bag").write_text("this is not a bag", encoding="utf-8")
    with pytest.raises(DemonstrationError, match=r"bag '.*text.bag' cannot be read \(not a bag, or truncated\)"):
        load_recordings(tmp_path / "text.bag", PANDA)
    csv = tmp_path / "bad.csv"
    csv.write_text("time," + ",".join(NAMES) + "\n0," + ",".join("0" * 7) + "\n", encoding="utf-8")
    with pytest.raises(DemonstrationError, match="needs a 't' column"):
        load_recordings(csv, PANDA)
    csv.write_text("t," + ",".join(NAMES[:-1]) + "\n", encoding="utf-8")
    with pytest.raises(DemonstrationError, match=r"robot joints \['panda_joint7'\] are not recorded"):
        load_recordings(csv, PANDA)
    t3, q3 = joint_motion(n=5)
    q3[3, 0] = np.inf
    with pytest.raises(DemonstrationError, match=r"line 5: non-finite joint values"):
        load_recordings(save_recording_csv(tmp_path / "inf.csv", t3, q3, NAMES), PANDA)
    np.savez(tmp_path / "bad.npz", q=q3)
    with pytest.raises(DemonstrationError, match="needs a 'joint_names' array"):
        load_recordings(tmp_path / "bad.npz", PANDA)
    (tmp_path / "notes.txt").write_text("x", encoding="utf-8")
    with pytest.raises(DemonstrationError, match="unknown format"):
        load_recordings(tmp_path / "notes.txt", PANDA)


# -- the simulated teaching session -------------------------------------------------------------------------------


def _kuka_session(seed: int = 0, pushed: str = "elbow", n_demos: int = 3) -> tuple[JointRecordings, list]:
    from softprio.scenarios.paths import builtin_path

    robot = kuka_lwr4()
    tasks = [TrackingTask("ee", builtin_path("kuka-ee", robot, 200), name="ee"),
             TrackingTask("elbow", builtin_path("kuka-elbow", robot, 200), name="elbow")]
    rec = simulate_teaching(robot, tasks, pushed, start_configuration(robot), n_demos=n_demos, seed=seed,
                            push=(0.0, 0.05, 0.05))
    return rec, tasks


def test_simulated_session_is_seeded_and_varies_per_demonstration() -> None:
    a, _ = _kuka_session(seed=3)
    b, _ = _kuka_session(seed=3)
    c, _ = _kuka_session(seed=4)
    assert len(a) == 3 and a.sources == ("simulated:0", "simulated:1", "simulated:2")
    for qa, qb in zip(a.q, b.q, strict=True):
        np.testing.assert_array_equal(qa, qb)
    assert len({q.shape[0] for q in a.q}) > 1  # different speeds
    assert any(qa.shape != qc.shape or not np.array_equal(qa, qc) for qa, qc in zip(a.q, c.q, strict=True))


def test_the_pushed_point_follows_the_person_and_the_stack_switches() -> None:
    from softprio.demos import resample

    rec, tasks = _kuka_session(seed=0, pushed="elbow", n_demos=2)
    for i in range(len(rec)):
        elbow = resample(rec.point_demonstrations("elbow").positions[i], None, 201)
        ee = resample(rec.point_demonstrations("ee").positions[i], None, 201)
        mid = slice(85, 116)  # around the push (phase 0.5 ± timing jitter)
        push_dev = np.linalg.norm(elbow[mid] - tasks[1].reference[mid], axis=1).max()
        assert 0.03 < push_dev < 0.11  # the elbow is moved by about the push (7 cm, ±20 %)
        # while the person pushes the elbow on top, the end effector leaves its path; before the push it tracks
        assert np.linalg.norm(ee[mid] - tasks[0].reference[mid], axis=1).max() > 0.02
        assert np.linalg.norm(ee[:40] - tasks[0].reference[:40], axis=1).max() < 0.01


def test_simulated_session_rejects_bad_arguments() -> None:
    robot = kuka_lwr4()
    tasks = [TrackingTask("ee", np.zeros((11, 3)), name="ee")]
    with pytest.raises(InputError, match="pushed_point 'elbow' is not one of the tasks' points"):
        simulate_teaching(robot, tasks, "elbow", start_configuration(robot))
    with pytest.raises(InputError, match="threshold < peak_force"):
        simulate_teaching(robot, tasks, "ee", start_configuration(robot), threshold=30.0)


# -- scenarios taught from recordings ---------------------------------------------------------------------------


SCENARIO = """
name = "panda-from-bags"
robot = "panda"
n_steps = 150
seed = 2

[teaching]
recordings = "demos/*"
topic = "/joint_states"

[[tasks]]
name = "ee"
point = "ee"
type = "tracking"

[[tasks]]
name = "elbow"
point = "elbow"
type = "tracking"
reference = "panda-elbow"
gain = 10.0

[[constraints]]
type = "feature_point"
task = "ee"

[cost]
tasks = ["elbow"]

[optimizer]
max_evals = 150
"""


def _taught_panda_folder(tmp_path: Path) -> Path:
    from softprio.scenarios.paths import builtin_path

    tasks = [TrackingTask("ee", builtin_path("panda-ee", PANDA, 150), name="ee"),
             TrackingTask("elbow", builtin_path("panda-elbow", PANDA, 150), name="elbow")]
    rec = simulate_teaching(PANDA, tasks, "ee", np.asarray(PANDA_READY), n_demos=3, seed=0, push=(0.0, -0.04, 0.04))
    demos = tmp_path / "demos"
    demos.mkdir()
    for i, (t, q) in enumerate(zip(rec.times, rec.q, strict=True)):
        kind = [(1, "", "demo0.bag"), (2, "sqlite3", "demo1"), (2, "mcap", "demo2")][i]
        write_joint_state_bag(demos / kind[2], t, q, NAMES, ros=kind[0], storage=kind[1] or "sqlite3")
    (tmp_path / "s.toml").write_text(SCENARIO, encoding="utf-8")
    return tmp_path


def test_a_scenario_taught_from_bags_runs_end_to_end(tmp_path: Path) -> None:
    import json

    folder = _taught_panda_folder(tmp_path)
    env = {**os.environ, "COLUMNS": "200", "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "softprio.cli", "run", str(folder / "s.toml"), "--out",
                           str(folder / "out"), "--quiet"], capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((folder / "out" / "result.json").read_text())
    assert record["robot"] == "panda" and record["feasible"]
    assert record["constraints"][0]["name"].startswith("feature_point(ee")
    assert (folder / "out" / "trajectory_ee.png").is_file() and (folder / "out" / "report.html").is_file()


def test_scenario_teaching_builds_gmr_references_from_the_points(tmp_path: Path) -> None:
    from softprio.scenarios import build_problem, load_scenario_file

    folder = _taught_panda_folder(tmp_path)
    problem = build_problem(load_scenario_file(folder / "s.toml"))
    rec = load_recordings(str(folder / "demos" / "*"), PANDA)
    assert set(problem.teaching) == {"ee", "elbow"}
    assert "ee" not in problem.nominal and "elbow" in problem.nominal  # only the elbow had a path before teaching
    for name in ("ee", "elbow"):
        taught = problem.teaching[name]
        assert len(taught.demos) == 3
        np.testing.assert_allclose(taught.demos.positions[0], rec.point_demonstrations(name).positions[0])
        np.testing.assert_array_equal(problem.tasks[[t.name for t in problem.tasks].index(name)].reference,
                                      taught.reference.mean)
    # the robot starts where the demonstrations started
    np.testing.assert_allclose(problem.q0, np.mean([q[0] for q in rec.q], axis=0))
    # aligning by DTW is a key of the teaching table
    text = (folder / "s.toml").read_text().replace('topic = "/joint_states"', 'topic = "/joint_states"\nalign = "dtw"')
    (folder / "dtw.toml").write_text(text, encoding="utf-8")
    dtw = build_problem(load_scenario_file(folder / "dtw.toml"))
    assert not np.allclose(dtw.teaching["ee"].reference.mean, problem.teaching["ee"].reference.mean)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda s: s.replace('reference = "panda-elbow"\n', ""), None),  # fine: taught without a reference
        (lambda s: s.replace("[teaching]", "[teaching]\ntasks = [\"ee\", \"elbw\"]"),
         r"teaching.tasks: unknown task 'elbw'.*did you mean 'elbow'"),
        (lambda s: s.replace("[teaching]", "[teaching]\ntasks = [\"elbow\"]"),
         "tracking task 'ee' needs one of 'reference' or 'waypoints', or teaching"),
        (lambda s: s.replace("[teaching]", "[teaching]\nalign = \"warp\""), r"teaching.align: Input should be"),
    ],
)
def test_scenario_teaching_table_validation(tmp_path: Path, change, message: str | None) -> None:
    from softprio import ConfigError
    from softprio.scenarios import load_scenario_file

    path = tmp_path / "s.toml"
    path.write_text(change(SCENARIO), encoding="utf-8")
    if message is None:
        load_scenario_file(path)
    else:
        with pytest.raises(ConfigError, match=message):
            load_scenario_file(path)


def test_a_task_with_its_own_teaching_is_left_to_it() -> None:
    from softprio.scenarios import parse_scenario

    data = {
        "name": "x", "robot": "panda", "teaching": {"recordings": "demos"},
        "tasks": [{"name": "ee", "point": "ee", "type": "tracking"},
                  {"name": "elbow", "point": "elbow", "type": "tracking", "teaching": {"source": "elbow.csv"}}],
        "cost": {"tasks": ["ee"]},
    }
    assert parse_scenario(data).recorded_tasks == ["ee"]
    data["teaching"] = {"recordings": "demos", "tasks": ["ee", "elbow"]}
    from softprio import ConfigError

    with pytest.raises(ConfigError, match="task 'elbow' is taught twice"):
        parse_scenario(data)


def test_recordings_benchmark_rows_and_table() -> None:
    from softprio.bench.recordings import FORMATS, format_recordings_table, run_recordings_benchmark

    messages: list[str] = []
    rows = run_recordings_benchmark(n_recordings=2, seconds=0.05, repeats=1, progress=messages.append)
    assert [r["format"] for r in rows] == list(FORMATS) and len(messages) == len(FORMATS)
    for r in rows:
        assert r["samples"] == 100 and r["load_fk_s"] > 0 and r["goal_s"] == pytest.approx(100 / 300_000)
    table = format_recordings_table(rows)
    assert "x goal" in table and "ros2-mcap" in table
    with pytest.raises(InputError, match="unknown format 'ros3'"):
        run_recordings_benchmark(formats=("ros3",))


def test_messages_of_another_publisher_on_the_topic_are_skipped(tmp_path: Path) -> None:
    t, q = joint_motion(n=40)
    messages = []
    for s, r, n, p in shuffled_messages(t, q):
        messages.append((s, r, n, p))
        messages.append((s, r + 0.0001, ["finger_left", "finger_right"], [0.01, 0.01]))  # the gripper's publisher
    rec = load_recordings(write_messages(tmp_path / "mixed.bag", 1, "", messages), PANDA)
    assert rec.skipped == (40,)
    np.testing.assert_array_equal(rec.q[0], q)
    only_gripper = [m for m in messages if m[2][0] == "finger_left"]
    with pytest.raises(DemonstrationError, match=r"no message on '/joint_states' carries the robot's joints .*; they "
                                                 r"carry \['finger_left', 'finger_right'\]"):
        load_recordings(write_messages(tmp_path / "gripper.bag", 1, "", only_gripper), PANDA)


def test_csv_errors_name_the_file_line_and_column(tmp_path: Path) -> None:
    t, q = joint_motion(n=6)
    good = save_recording_csv(tmp_path / "good.csv", t, q, NAMES)
    lines = good.read_text().splitlines()

    def variant(name: str, line: int, new: str) -> Path:
        changed = list(lines)
        changed[line - 1] = new
        path = tmp_path / name
        path.write_text("\n".join(changed) + "\n", encoding="utf-8")
        return path

    cells = lines[3].split(",")
    text_cell = ",".join([*cells[:2], "abc", *cells[3:]])
    empty_cell = ",".join([*cells[:4], "", *cells[5:]])
    cases = [
        (variant("text.csv", 4, text_cell), r"text.csv', line 4, column 'panda_joint2': cannot read 'abc'"),
        (variant("empty.csv", 4, empty_cell), r"empty.csv', line 4, column 'panda_joint4': cannot read ''"),
        (variant("short.csv", 5, ",".join(cells[:-1])), r"short.csv', line 5: 7 cells, the header has 8"),
        (variant("long.csv", 6, lines[5] + ",1"), r"long.csv', line 6: 9 cells, the header has 8"),
        (variant("dup.csv", 1, lines[0].replace("panda_joint7", "panda_joint3")),
         r"columns \['panda_joint3'\] appear more than once"),
    ]
    for path, message in cases:
        with pytest.raises(DemonstrationError, match=message):
            load_recordings(path, PANDA)


@pytest.mark.parametrize(("ros", "storage"), [(1, ""), (2, "sqlite3"), (2, "mcap")])
def test_sliced_messages_equal_decoded_ones(tmp_path: Path, ros: int, storage: str,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Messages read by slicing their bytes (the layout of the first message of their kind) equal the ones rosbags
    decodes, with shuffled and changing joint orders, another publisher's messages and zero stamps among them."""
    from rosbags.highlevel import AnyReader

    import softprio.demos.recordings as recordings

    t, q = joint_motion(n=300)
    messages = shuffled_messages(t[:100], q[:100])  # a new joint order each time: decoded
    names = [*NAMES, "panda_finger_joint1", "head_pan"]
    messages += [(None if 150 <= k < 160 else float(t[k]), float(t[k]) + 0.003, names, [*q[k], 0.02, 0.5])
                 for k in range(100, 300)]  # one order: sliced, zero stamps among them
    path = write_messages(tmp_path / ("m.bag" if ros == 1 else "m"), ros, storage, messages)
    decoded = [0]
    real = AnyReader.deserialize

    def counting(self: AnyReader, raw: bytes, msgtype: str) -> object:
        decoded[0] += 1
        return real(self, raw, msgtype)

    monkeypatch.setattr(AnyReader, "deserialize", counting)
    fast = load_recordings(path, PANDA)
    assert decoded[0] < 150  # the messages of one joint order were sliced, not decoded
    monkeypatch.setattr(recordings, "_layout", lambda *args: None)  # decode every message
    slow = load_recordings(path, PANDA)
    np.testing.assert_array_equal(fast.q[0], slow.q[0])
    np.testing.assert_array_equal(fast.times[0], slow.times[0])
    np.testing.assert_array_equal(fast.q[0][:140], q[:140])  # (the zero stamps' receive times reorder a few later)
