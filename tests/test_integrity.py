"""Nothing lost, nothing garbled: verbatim messages, consistent run folders, strict JSON, exit statuses,
interrupts, checked values and sizes, phases and warnings in the run's log."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, DemonstrationError, InputError, ModelError, OptimizationError, SoftprioError
from softprio.control import OTC, StrictHierarchy
from softprio.demos import DemonstrationSet, extract_feature_point, fit_reference, load, synthesize_demonstrations
from softprio.optim import minimize
from softprio.outputs import MANIFEST, json_text
from softprio.priorities import PriorityProfile
from softprio.robots import Robot, kuka_lwr4
from softprio.rollout import RolloutPlan
from softprio.runs.run import run_scenario
from softprio.scenarios import parse_scenario
from softprio.tasks import ReachingTask, TrackingTask

KUKA = kuka_lwr4()
Q0 = np.deg2rad([0, 40, 0, -80, 0, 40, 0])

SMALL = {
    "name": "small",
    "robot": "nao_two_arms",
    "n_steps": 40,
    "tasks": [
        {"name": "left", "point": "left_hand", "type": "reaching", "target": [0.2, 0.15, 0.15]},
        {"name": "right", "point": "right_hand", "type": "reaching", "target": [0.2, -0.15, 0.15]},
    ],
    "cost": {"tasks": ["left", "right"], "aggregate": "balanced"},
    "optimizer": {"max_evals": 30},
}


def cli(*args: str, timeout: float = 300, **kw: object) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "softprio.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, **kw)  # type: ignore[call-overload]


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


SMALL_TOML = """
name = "{name}"
robot = "nao_two_arms"
n_steps = 40
[[tasks]]
name = "left"
point = "left_hand"
type = "reaching"
target = [0.2, 0.15, 0.15]
[[tasks]]
name = "right"
point = "right_hand"
type = "reaching"
target = [0.2, -0.15, 0.15]
[cost]
tasks = ["left", "right"]
aggregate = "balanced"
[optimizer]
max_evals = {evals}
"""


# -- 1. user text is printed verbatim ----------------------------------------------------------------------------


def test_markup_like_user_text_is_printed_verbatim(tmp_path: Path) -> None:
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML.format(name="a[/b] [bold]x", evals=20))
    proc = cli("run", str(toml), "--out", str(tmp_path / "out"))  # with the progress display
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "a[/b] [bold]x: errors" in proc.stdout
    text = SMALL_TOML.format(name="x", evals=20).replace('robot = "nao_two_arms"\n', "", 1)
    bad = write_toml(tmp_path / "bad.toml", text + '[robot]\nurdf = "arm.urdf"\npoints = { left_hand = "[red]link" }\n')
    (tmp_path / "arm.urdf").write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="j" '
                                       'type="continuous"><parent link="a"/><child link="b"/></joint></robot>')
    proc = cli("run", str(bad), "--out", str(tmp_path / "out2"))
    assert proc.returncode == 2 and "names link '[red]link', which does not exist" in proc.stderr


# -- 2. a run's folder is one consistent run ---------------------------------------------------------------------


def test_a_rerun_replaces_a_whole_run_and_refuses_a_folder_with_a_users_file(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = run_scenario(parse_scenario(SMALL), out, figures=True, bound=False)
    assert {*first["files"], MANIFEST} == {p.name for p in out.iterdir()}
    assert "report.html" in first["files"] and first["files"][-1] == "result.json"
    second = run_scenario(parse_scenario(SMALL), out, figures=False, bound=False)
    assert {p.name for p in out.iterdir()} == {*second["files"], MANIFEST}  # old PNGs and report gone with the run
    assert json.loads((out / "result.json").read_text())["files"] == second["files"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no staging folder beside it
    (out / "my_notes.txt").write_text("mine", encoding="utf-8")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ConfigError, match=r"entries softprio did not write there: 'my_notes.txt'"):
        run_scenario(parse_scenario(SMALL), out, figures=False, bound=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_the_output_folder_is_checked_before_learning(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "result.json").mkdir(parents=True)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"has no manifest\.json.*it holds 'result\.json'"):
        run_scenario(parse_scenario({**SMALL, "optimizer": {"max_evals": 100000}}), out, figures=False)
    assert time.perf_counter() - t0 < 5  # refused at once, not after the learning
    (tmp_path / "file").write_text("x", encoding="utf-8")
    proc = cli("run", "nao-balanced", "--out", str(tmp_path / "file"), "--quiet")
    assert proc.returncode == 2 and "it is a file, not a folder" in proc.stderr


def test_json_is_strict(tmp_path: Path) -> None:
    text = json_text({"a": float("nan"), "b": [np.inf, -np.inf, np.float64(2.5)], "c": np.arange(2)})
    assert json.loads(text) == {"a": None, "b": [None, None, 2.5], "c": [0, 1]}
    record = run_scenario(parse_scenario(SMALL), tmp_path / "out", figures=False, bound=False)

    def reject(name: str) -> None:
        raise AssertionError(f"non-strict JSON constant {name}")

    json.loads((tmp_path / "out" / "result.json").read_text(), parse_constant=reject)
    assert record["files"] == ["controller.npz", "run.log", "trajectory.npz", "result.json"]


def test_exit_statuses(tmp_path: Path) -> None:
    ok = cli("run", str(write_toml(tmp_path / "ok.toml", SMALL_TOML.format(name="ok", evals=20))), "--out",
             str(tmp_path / "ok"), "--quiet")
    assert ok.returncode == 0, ok.stderr
    assert cli("run", "no-such-scenario", "--out", str(tmp_path / "x")).returncode == 2
    assert cli("run", "nao-balanced", "--out", str(tmp_path / "x"), "--seed", "-1").returncode == 2


def _communicate(proc: subprocess.Popen[str], timeout: float) -> tuple[str, str]:
    """``proc.communicate(timeout)``; a process still running then is made to print every thread's stack
    (faulthandler, on SIGABRT: the child runs with PYTHONFAULTHANDLER=1) and the test fails with it."""
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        _, stderr = proc.communicate(timeout=30)
        pytest.fail(f"still running {timeout} s after the interrupt; its threads:\n{stderr[-6000:]}")


def _wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_ctrl_c_during_a_rerun_keeps_the_previous_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML.format(name="long", evals=20))
    assert cli("run", str(toml), "--out", str(out), "--quiet", "--no-figures").returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    long = write_toml(tmp_path / "long.toml", SMALL_TOML.format(name="long", evals=10**6))
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "softprio.cli", "run", str(long), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert _wait_for(lambda: any(".softprio-stage-" in p.name for p in tmp_path.iterdir()), 60)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = _communicate(proc, 30)
    assert proc.returncode == 130
    assert "interrupted" in stderr and "Traceback" not in stdout + stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    assert not any(".softprio-stage-" in p.name for p in tmp_path.iterdir())  # no staging folder left


# -- 3. interrupts -----------------------------------------------------------------------------------------------


def test_ctrl_c_stops_reproduce_workers_and_writes_a_partial_summary(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONFAULTHANDLER": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "softprio.cli", "reproduce", "--out", str(out), "--jobs", "2", "--max-evals", "300",
         "--no-figures", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
    )  # fmt: skip
    def finished() -> set[str]:  # committed folders (pathlib's "*" also matches the hidden staging folders)
        return {p.parent.name for p in out.glob("*/result.json") if not p.parent.name.startswith(".")}

    assert _wait_for(lambda: len(finished()) >= 1, 240), "no scenario finished"
    finished_before = finished()
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C: the whole process group
    time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)  # and a second Ctrl-C during the shutdown
    stdout, stderr = _communicate(proc, 60)
    assert time.monotonic() - t0 < 10
    assert proc.returncode == 130
    assert "interrupted" in stderr and "Traceback" not in stdout + stderr and "KeyboardInterrupt" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and summary["missing"]
    summarised = {r["scenario"] for r in summary["scenarios"]}
    # a default-setting run that finished is a row; a thesis-setting one (thesis-NAME) is never named missing
    assert {n for n in finished_before if not n.startswith("thesis-")} <= summarised
    assert not finished_before & set(summary["missing"]) and not summarised & set(summary["missing"])
    # and every folder that finished is summarised: a row, the thesis setting beside its row, or named alone
    named = summarised | {f"thesis-{n}" for n in summarised} | set(summary["thesis_only"])
    assert finished() <= named, (finished(), summary)
    assert "Partial (interrupted)" in (out / "summary.md").read_text()
    assert not list(out.glob(".*.softprio-stage-*"))


# -- 4. values nothing checked -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"seed": -1}, r"seed: Input should be greater than or equal to 0"),
        ({"seed": 2**32}, r"seed: Input should be less than or equal to 4294967295"),
        ({"n_steps": True}, r"n_steps: Input should be a valid integer"),
        ({"dt": "0.01"}, r"dt: Input should be a valid number"),
        ({"name": ""}, r"name: String should have at least 1 character"),
        ({"cost": {"tasks": ["left", "right"], "weights": [0, 0]}}, r"cost.weights.0: Input should be greater than 0"),
        ({"tasks": [{"name": "left", "point": "left_hand", "type": "reaching", "target": [float("nan"), 0.2, 0.3]}]},
         r"tasks.0.target.0: Input should be a finite number"),
        ({"thesis": {"errors": {"left": float("nan")}}}, r"thesis.errors.left: Input should be a finite number"),
    ],
)
def test_scenario_values_are_checked(change: dict, message: str) -> None:
    data = {**SMALL, **change}
    if "tasks" in change:
        data["cost"] = {"tasks": ["left"]}
    with pytest.raises(ConfigError, match=message):
        parse_scenario(data)


def test_garbage_and_truncated_npz_files_raise_package_errors(tmp_path: Path) -> None:
    good = tmp_path / "good.npz"
    np.savez(good, positions=np.zeros((10, 3)), times=np.arange(10.0))
    data = good.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.npz").write_bytes(b"\x00garbage" * 10)
    for name in ("cut.npz", "junk.npz"):
        with pytest.raises(DemonstrationError, match=rf"{name} is not a readable NPZ archive"):
            load(tmp_path / name)
        spec = {**SMALL, "tasks": [{"name": "left", "point": "left_hand", "type": "tracking", "reference": name}],
                "cost": {"tasks": ["left"]}}
        from softprio.scenarios import build_problem

        with pytest.raises(ConfigError, match=rf"{name}' is not a readable NPZ archive"):
            build_problem(parse_scenario(spec, base_dir=tmp_path))
    (tmp_path / "extra.csv").write_text("t,x,y,z,w\n0,0,0,0,0\n1,1,1,1,1\n", encoding="utf-8")
    spec = {**SMALL, "tasks": [{"name": "left", "point": "left_hand", "type": "tracking", "reference": "extra.csv"}],
            "cost": {"tasks": ["left"]}}
    from softprio.scenarios import build_problem

    with pytest.raises(ConfigError, match=r"the header must name t \(optional\), x, y, z once each"):
        build_problem(parse_scenario(spec, base_dir=tmp_path))


DEMOS = DemonstrationSet.from_arrays([np.random.default_rng(i).normal(size=(50, 3)) for i in range(3)])
REF = np.tile(KUKA.position("ee", Q0), (11, 1))

API_MISUSE = {
    "from_dh(None)": lambda: Robot.from_dh(None),
    "from_dh(text row)": lambda: Robot.from_dh([[0, 0, "a"]]),
    "position(text q)": lambda: KUKA.position("ee", ["a"] * 7),
    "positions(text)": lambda: KUKA.positions("ee", "abc"),
    "plan dt text": lambda: RolloutPlan(KUKA, [TrackingTask("ee", REF)], OTC(), Q0, "0.01", 10),
    "plan n_steps text": lambda: RolloutPlan(KUKA, [TrackingTask("ee", REF)], OTC(), Q0, 0.01, "10"),
    "plan q0 text": lambda: RolloutPlan(KUKA, [TrackingTask("ee", REF)], OTC(), "abc", 0.01, 10),
    "plan tasks None": lambda: RolloutPlan(KUKA, None, OTC(), Q0, 0.01, 10),
    "plan controller None": lambda: RolloutPlan(KUKA, [TrackingTask("ee", REF)], None, Q0, 0.01, 10),
    "tracking text": lambda: TrackingTask("ee", "abc"),
    "reaching None": lambda: ReachingTask("ee", None),
    "reaching gain text": lambda: ReachingTask("ee", [0, 0, 1], gain="x"),
    "otc damping text": lambda: OTC(damping="x"),
    "otc speed None": lambda: OTC(max_joint_speed=None),
    "strict order text": lambda: StrictHierarchy(order="ab"),
    "profile text": lambda: PriorityProfile("2"),
    "fit reg_covar": lambda: fit_reference(DEMOS, reg_covar=-1),
    "fit seed -1": lambda: fit_reference(DEMOS, seed=-1),
    "fit max_components text": lambda: fit_reference(DEMOS, max_components="a"),
    "feature n_clusters text": lambda: extract_feature_point(DEMOS, n_clusters="a"),
    "feature seed -1": lambda: extract_feature_point(DEMOS, seed=-1),
    "from_arrays None": lambda: DemonstrationSet.from_arrays(None),
    "from_arrays text": lambda: DemonstrationSet.from_arrays(["abc", "def"]),
    "minimize sigma text": lambda: minimize(lambda x: 0.0, [0, 0], "1"),
    "minimize seed -1": lambda: minimize(lambda x: float(x @ x), [1.0, 1.0], 1.0, seed=-1, max_evals=10),
    "minimize seed 1.5": lambda: minimize(lambda x: float(x @ x), [1.0, 1.0], 1.0, seed=1.5, max_evals=10),
    "load None": lambda: load(None),
    "synthesize seed -1": lambda: synthesize_demonstrations(REF, seed=-1),
    "parse None": lambda: parse_scenario(None),
    "from_urdf None": lambda: Robot.from_urdf(None, {"a": "b"}),
}


@pytest.mark.parametrize("name", list(API_MISUSE))
def test_public_api_misuse_raises_package_errors(name: str) -> None:
    with pytest.raises(SoftprioError):
        API_MISUSE[name]()


def test_seeds_are_checked_everywhere() -> None:
    with pytest.raises(OptimizationError, match=r"seed must be an integer in \[0, 4294967295\], got -1"):
        minimize(lambda x: float(x @ x), [1.0], 1.0, seed=-1, max_evals=5)
    with pytest.raises(InputError, match=r"seed must be an integer in \[0, 4294967295\], got -1"):
        synthesize_demonstrations(REF, seed=-1)


def test_sizes_that_would_exhaust_memory_are_refused() -> None:
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=r"a rollout of n_steps=1000000000 would need .* GiB of arrays; the limit"):
        RolloutPlan(KUKA, [TrackingTask("ee", REF)], OTC(), Q0, 0.01, 10**9)
    with pytest.raises(InputError, match=r"a reference of n_steps=100000000 .* would need .* GiB"):
        fit_reference(DEMOS, n_steps=10**8)
    assert time.perf_counter() - t0 < 5


def test_bench_json_path_is_checked_before_the_benchmark(tmp_path: Path) -> None:
    t0 = time.perf_counter()
    proc = cli("bench", "optim", "--json", str(tmp_path / "no" / "such" / "x.json"))
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    assert time.perf_counter() - t0 < 60


# -- 5. phases and warnings --------------------------------------------------------------------------------------


def test_phases_are_reported_and_logged_and_warnings_go_to_the_log(tmp_path: Path, monkeypatch) -> None:
    import softprio.runs.run as runner

    original = runner.ttc_baseline

    def noisy(problem):  # a numerical warning in the middle of a run
        warnings.warn("overflow encountered in something", RuntimeWarning, stacklevel=1)
        return original(problem)

    monkeypatch.setattr(runner, "ttc_baseline", noisy)
    phases: list[str] = []
    with warnings.catch_warnings(record=True) as outer:
        warnings.simplefilter("always")
        run_scenario(parse_scenario(SMALL), tmp_path / "out", figures=True, bound=True, phase=phases.append)
    assert phases == ["teaching and setup", runner.COMPILE_PHASE, "learning", "TTC baseline", "lower bound", "figures",
                      "report", "writing"]
    assert not [w for w in outer if issubclass(w.category, RuntimeWarning)]  # not shown on the terminal
    log = (tmp_path / "out" / "run.log").read_text()
    assert "warning: RuntimeWarning: overflow encountered in something" in log
    for name in phases[:-1]:
        assert f"{name}: " in log


def test_model_errors_still_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        Robot.from_urdf(tmp_path / "none.urdf", {"a": "b"})


def test_nonsense_gains_and_start_parameters_are_refused() -> None:
    tasks = [{**SMALL["tasks"][0], "gain": 1e9}, SMALL["tasks"][1]]
    with pytest.raises(ConfigError, match=r"tasks\[0\].gain: 1e\+09 1/s × dt 0.01 s = 1e\+07 >= 2.*below 200 1/s"):
        parse_scenario({**SMALL, "tasks": tasks})
    from softprio.scenarios import build_problem, learn

    problem = build_problem(parse_scenario({**SMALL, "optimizer": {"max_evals": 10, "x0": [50.0] * 10}}))
    with pytest.raises(ConfigError, match=r"optimizer.x0 must lie in the parameter box \[-10, 10\]"):
        learn(problem)


def test_reproduce_checks_every_scenario_folder_first(tmp_path: Path) -> None:
    from softprio.runs.reproduce import reproduce

    (tmp_path / "nao-balanced" / "trajectory.npz").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"is not empty and is not a softprio reproduction folder"):
        reproduce(tmp_path, names=["nao-ttc-left", "nao-balanced"], jobs=1, figures=False)
    out = tmp_path / "repro"
    from softprio.outputs import prepare_container
    from softprio.runs.reproduce import reproduction_entry

    prepare_container(out, "reproduction", reproduction_entry)
    (out / "nao-balanced" / "trajectory.npz").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"nao-balanced' has no manifest\.json.*it holds 'trajectory\.npz'"):
        reproduce(out, names=["nao-ttc-left", "nao-balanced"], jobs=1, figures=False)
    assert not (out / "nao-ttc-left").exists()  # nothing ran


def test_a_summary_takes_records_read_back_from_strict_json(tmp_path: Path) -> None:
    from softprio.runs.reproduce import _finished_on_disk
    from softprio.scenarios.summary import write_summary

    record = run_scenario(parse_scenario(SMALL), tmp_path / "small", figures=False, bound=False)
    again = _finished_on_disk(tmp_path / "small", since=0.0)
    assert again is not None and again["files"] == record["files"]
    assert _finished_on_disk(tmp_path / "small", since=time.time() + 60) is None  # from an earlier reproduction
    again["cost"] = None  # what a non-finite cost reads back as
    again["lower_bound"] = {"cost": None, "kind": "x", "errors": {}}
    again["errors"] = {"left": None, "right": 0.1}
    summary = write_summary(tmp_path, [again], wall_seconds=1.0, jobs=1, missing=["other"])
    assert summary["partial"] and summary["missing"] == ["other"]
    assert "| left –, right 0.1 · – " in (tmp_path / "summary.md").read_text()
    # a thesis-setting run that finished without its default-setting partner has no row: it is named
    summary = write_summary(tmp_path, [], wall_seconds=1.0, jobs=2, missing=["small"], interrupted=True,
                            thesis={"small": again}, thesis_only=["thesis-small"])
    assert summary["partial"] and summary["scenarios"] == [] and summary["thesis_only"] == ["thesis-small"]
    assert "Finished in the thesis's setting only (whole folders, no row without the default setting's): " \
           "thesis-small." in (tmp_path / "summary.md").read_text()


def test_a_singular_start_warns_once_and_the_run_completes(tmp_path: Path) -> None:
    from softprio import StartConfigurationWarning

    data = {**SMALL, "robot": "kuka_lwr4", "q0": [0.0] * 7,
            "tasks": [{"name": "ee", "point": "ee", "type": "reaching", "target": [0.3, 0.2, 0.9]},
                      {"name": "elbow", "point": "elbow", "type": "reaching", "target": [0.1, 0.1, 0.7]}],
            "cost": {"tasks": ["ee", "elbow"]}}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        record = run_scenario(parse_scenario(data), tmp_path / "out", figures=False, bound=True)
    shown = [w for w in caught if issubclass(w.category, StartConfigurationWarning)]
    assert len(shown) == 2 and record["evaluations"] > 0  # ee and elbow, once each
    assert (tmp_path / "out" / "run.log").read_text().count("StartConfigurationWarning") == 2


def test_joints_without_limits_get_a_reaching_bound(tmp_path: Path) -> None:
    dh = {"dh": [[0.1, 0.0, 1.5708], [0.0, 0.3, 0.0], [0.0, 0.25, 0.0]], "points": {"ee": 3}, "name": "free"}
    data = {**SMALL, "robot": dh, "q0": [0.1, 0.5, 0.8],
            "tasks": [{"name": "ee", "point": "ee", "type": "reaching", "target": [0.2, 0.2, 0.3]}],
            "cost": {"tasks": ["ee"]}}
    record = run_scenario(parse_scenario(data), tmp_path / "out", figures=False, bound=True)
    assert record["lower_bound"]["cost"] <= record["cost"] + 1e-9


def test_a_result_json_softprio_did_not_write_deletes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "data.csv").write_text("mine", encoding="utf-8")
    for forged in ('{"files": ["data.csv"]}', '{"files": "data.csv", "written_by": "softprio"}'):
        (out / "result.json").write_text(forged, encoding="utf-8")
        with pytest.raises(ConfigError, match=r"has no manifest\.json"):
            run_scenario(parse_scenario(SMALL), out, figures=False, bound=False)
        assert (out / "data.csv").read_text() == "mine"
        (out / "result.json").unlink()


def test_progress_labels_say_what_they_count() -> None:
    from contextlib import ExitStack

    from softprio.cli import _Display

    with ExitStack() as stack:
        display = _Display(False, stack, "scenarios", 13)
        display.count(13, 13, "13 of 13 feasible")  # reproduce: no "best infeasible" at the end
        task = display.bar.tasks[0]
        assert task.fields["best"] == "13 of 13 feasible" and task.completed == 13
        display.progress(5, 10, float("inf"))
        assert display.bar.tasks[0].fields["best"] == "best: none feasible yet"
        display.progress(6, 10, 0.0123)
        assert display.bar.tasks[0].fields["best"] == "best 0.0123"
        display.finish()
        assert display.bar.tasks[0].completed == display.bar.tasks[0].total
