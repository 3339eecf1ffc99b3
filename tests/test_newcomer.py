"""A newcomer's first hour: seeds with clear roles, recordings whose joint names differ from the URDF's, per-step
errors beside the sums."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from softprio import ConfigError, DemonstrationError
from softprio.demos import JointNameMap, load_recordings, save_recording_csv, write_joint_state_bag
from softprio.robots import panda
from softprio.robots.builtin import PANDA_READY
from softprio.scenarios import build_problem, load_scenario, ttc_baseline
from softprio.scenarios.overrides import apply_overrides, with_seed

PANDA = panda()
NAMES = PANDA.joint_names


def _motion(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    tau = 0.01 * np.arange(n)
    q = np.asarray(PANDA_READY) + np.sin(np.pi * tau / tau[-1])[:, None] * np.linspace(-0.2, 0.2, 7)
    return 100.0 + tau, q


def test_seed_varies_the_learner_only_and_teaching_seed_the_teaching() -> None:
    base = load_scenario("kuka-constrained-elbow")
    costs, refs, centers = [], [], []
    for seed in (0, 1, 2):
        sc = with_seed(base, seed)
        assert sc.seed == seed and sc.seed_of_teaching == base.seed
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem = build_problem(sc)
        costs.append(ttc_baseline(problem).evaluation.cost)
        refs.append(problem.tasks[1].reference)
        centers.append(problem._centers[0][0])
    assert costs[0] == costs[1] == costs[2]
    assert np.array_equal(refs[0], refs[2]) and np.array_equal(centers[0], centers[1])
    other = build_problem(apply_overrides(base, {"teaching_seed": 5}))
    assert not np.array_equal(other.tasks[1].reference, refs[0])  # the teaching's own seed changes the teaching
    pinned = with_seed(apply_overrides(base, {"teaching_seed": 5}), 3)
    assert pinned.seed == 3 and pinned.seed_of_teaching == 5


def test_cli_seed_keeps_the_ttc_baseline(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softprio.cli import app

    baselines = []
    for seed in ("0", "2"):
        out = tmp_path / seed
        res = CliRunner().invoke(app, ["run", "kuka-constrained-elbow", "--out", str(out), "--seed", seed, "--quiet",
                                       "--no-figures", "--no-bound", "--max-evals", "40"])
        assert res.exit_code in (0, 1), res.output
        record = json.loads((out / "result.json").read_text())
        assert record["seed"] == int(seed)
        baselines.append(record["baseline"]["cost"])
    assert baselines[0] == baselines[1]


def test_joint_map_and_prefix_rename_recorded_joints(tmp_path: Path) -> None:
    t, q = _motion()
    prefixed = [f"left_{n}" for n in NAMES]
    csv = save_recording_csv(tmp_path / "a.csv", t, q, prefixed)
    with pytest.raises(DemonstrationError, match=r"not recorded.*map recorded names to the robot's with \[teaching\]"):
        load_recordings(csv, PANDA)
    rec = load_recordings(csv, PANDA, joint_map=JointNameMap(prefix="left_"))
    np.testing.assert_array_equal(rec.q[0], q)
    odd = [*NAMES[:6], "arm_joint_seven"]
    bag = write_joint_state_bag(tmp_path / "b", t, q, odd)
    np.savez(tmp_path / "c.npz", t=t, q=q, joint_names=np.array(odd))
    mapping = JointNameMap({"arm_joint_seven": NAMES[6]})
    for source in (bag, tmp_path / "c.npz"):
        np.testing.assert_array_equal(load_recordings(source, PANDA, joint_map=mapping).q[0], q)
    with pytest.raises(DemonstrationError, match=r"joint map: \['no_such_joint'\] are not joints of robot 'panda'"):
        load_recordings(csv, PANDA, joint_map=JointNameMap({"x": "no_such_joint"}))
    both = save_recording_csv(tmp_path / "d.csv", t, np.column_stack([q, q[:, :1]]), [*NAMES, "left_" + NAMES[0]])
    with pytest.raises(DemonstrationError, match=r"recorded twice after the joint map"):
        load_recordings(both, PANDA, joint_map=JointNameMap(prefix="left_"))


def test_scenario_teaching_joints_and_prefix(tmp_path: Path) -> None:
    from softprio.scenarios import load_scenario_file

    t, q = _motion(120)
    for i, shift in enumerate((0.0, 0.02, -0.02)):
        save_recording_csv(tmp_path / f"demo{i}.csv", t, q + shift, [f"left_{n}" for n in NAMES])
    text = """
name = "mapped"
robot = "panda"
n_steps = 100
[teaching]
recordings = "demo*.csv"
joint_prefix = "left_"
[[tasks]]
name = "ee"
point = "ee"
type = "tracking"
[cost]
tasks = ["ee"]
[optimizer]
max_evals = 20
"""
    (tmp_path / "s.toml").write_text(text, encoding="utf-8")
    problem = build_problem(load_scenario_file(tmp_path / "s.toml"))
    assert len(problem.teaching["ee"].demos) == 3
    bad = text.replace('joint_prefix = "left_"', 'joints = { left_panda_joint1 = "panda_joint99" }')
    (tmp_path / "bad.toml").write_text(bad, encoding="utf-8")
    with pytest.raises(ConfigError, match=r"teaching\.joints: joint map: \['panda_joint99'\] are not joints"):
        build_problem(load_scenario_file(tmp_path / "bad.toml"))


def test_per_step_mean_and_max_errors_beside_the_sums(tmp_path: Path) -> None:
    from softprio.runs.reproduce import reproduce
    from softprio.runs.run import run_scenario

    record = run_scenario(apply_overrides(load_scenario("kuka-ttc-ee"), {"optimizer.max_evals": 30}),
                          tmp_path / "run", bound=False)
    n = load_scenario("kuka-ttc-ee").n_steps  # tracking tasks: the error is the sum over the steps
    for name, total in record["errors"].items():
        step = record["errors_per_step"][name]
        assert step["mean"] == pytest.approx(total / n, rel=1e-12) and step["max"] >= step["mean"]
    html = (tmp_path / "run" / "report.html").read_text()
    assert "per step: mean · max (learned)" in html
    reproduce(tmp_path / "rep", names=["nao-ttc-left"], jobs=1, max_evals=20, figures=False)
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary["scenarios"][0]["errors_per_step"].keys() == {"left", "right"}  # reaching: to the path there
    assert "softprio per step: mean · max" in (tmp_path / "rep" / "summary.md").read_text()


def test_robots_shows_one_start_for_one_urdf_and_the_scenarios_speed_bound(tmp_path: Path) -> None:
    import re

    from typer.testing import CliRunner

    import softprio
    from softprio.cli import app

    urdf = Path(softprio.__file__).parent / "robots" / "data" / "panda.urdf"

    def starts(*args: str) -> dict[str, float]:
        res = CliRunner().invoke(app, ["robots", str(urdf), *args], env={"COLUMNS": "200"})
        assert res.exit_code == 0, res.output
        rows = re.findall(r"^\s*(panda_joint\d)\s+\S+\s+\S+\s+\S+\s+\S+\s+(\S+)\s*$", res.output, re.M)
        return {name: float(value) for name, value in rows}

    leaf, flange = starts(), starts("--point", "ee=panda_link8")
    assert len(flange) == 7 and all(leaf[k] == flange[k] for k in flange)
    assert flange["panda_joint4"] == pytest.approx(-3 * np.pi / 4, abs=1e-4)
    toml = tmp_path / "s.toml"
    toml.write_text("""
name = "slow"
robot = "panda"
[controller]
max_joint_speed = 0.5
[[tasks]]
name = "ee"
point = "ee"
type = "reaching"
target = [0.4, 0.0, 0.5]
[cost]
tasks = ["ee"]
""", encoding="utf-8")
    res = CliRunner().invoke(app, ["robots", str(toml)], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    speeds = re.findall(r"^\s*panda_joint\d\s+\S+\s+\S+\s+\S+\s+(\S+)\s+\S+\s*$", res.output, re.M)
    assert speeds == ["0.5"] * 7 and "the scenario's max_joint_speed" in res.output


def test_a_sweep_teaches_once_per_teaching_configuration(tmp_path: Path) -> None:
    import csv

    from softprio.scenarios.problem import teach, teaching_key
    from test_sweep import cli

    sc = load_scenario("kuka-constrained-ee")
    assert teaching_key(sc) == teaching_key(with_seed(sc, 7)) == teaching_key(
        apply_overrides(sc, {"priorities.n_rbf": 3, "tasks.ee.gain": 20.0}))
    assert teaching_key(sc) != teaching_key(apply_overrides(sc, {"tasks.ee.teaching.deviation": 0.01}))
    assert teaching_key(load_scenario("nao-balanced")) is None
    shared = teach(sc)
    a, b = build_problem(sc, shared), build_problem(sc)
    assert np.array_equal(a.tasks[0].reference, b.tasks[0].reference) and a._centers[0][1] == b._centers[0][1]
    with pytest.raises(ConfigError, match="done for another teaching configuration"):
        build_problem(apply_overrides(sc, {"tasks.ee.teaching.deviation": 0.01}), shared)
    spec = tmp_path / "sweep.toml"
    spec.write_text('scenarios = ["kuka-constrained-ee"]\nseeds = "0:4"\n[grid]\n'
                    '"tasks.ee.teaching.deviation" = [0.008, 0.01]\n"optimizer.max_evals" = [20]\n'
                    '[run]\nbound = false\nfigures = false\n', encoding="utf-8")
    proc = cli("sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--quiet", timeout=600)
    assert proc.returncode in (0, 1), proc.stderr
    summary = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert summary["total"] == 8 and summary["done"] == 8 and summary["teachings"] == 2
    records = [json.loads(p.read_text()) for p in (tmp_path / "out").glob("runs/*/result.json")]
    assert len(records) == 8 and all(r["teaching"] == "shared" for r in records)
    by_setting: dict[float, set[float]] = {}
    for r in records:
        by_setting.setdefault(r["spec"]["tasks"][0]["teaching"]["deviation"], set()).add(r["baseline"]["cost"])
    assert all(len(v) == 1 for v in by_setting.values())  # one teaching, one TTC baseline per setting
    md = (tmp_path / "out" / "sweep.md").read_text()
    assert "2 distinct teachings" in md and "| TTC | learned/TTC |" in md
    with (tmp_path / "out" / "sweep.csv").open(newline="") as fh:
        row = next(csv.DictReader(fh))
    assert float(row["learned_over_ttc"]) == pytest.approx(float(row["cost"]) / float(row["ttc"]))


def test_a_point_that_moves_on_a_surface_only_is_named_with_its_idle_joints(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from softprio.cli import app
    from softprio.robots import kuka_lwr4
    from softprio.robots.rank import idle_joints, point_note
    from softprio.runs.run import run_scenario

    kuka = kuka_lwr4()
    assert idle_joints(kuka, "elbow") == ["a3"] and point_note(kuka, "ee") is None
    note = point_note(kuka, "elbow")
    assert note is not None and "moves in 2 directions only" in note and "['a3']" in note
    res = CliRunner().invoke(app, ["robots", "kuka_lwr4"], env={"COLUMNS": "300"})
    assert "point 'elbow' moves in 2 directions only" in res.output
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_scenario(apply_overrides(load_scenario("kuka-ttc-ee"), {"optimizer.max_evals": 10}), tmp_path / "r",
                     figures=False, bound=False)
    log = (tmp_path / "r" / "run.log").read_text()
    assert "warning: PointNote: point 'elbow' moves in 2 directions only" in log
    assert not [w for w in caught if "moves in 2 directions" in str(w.message)]  # run.log only, not the terminal


def test_a_shared_teaching_carries_its_warnings_into_every_run() -> None:
    import dataclasses

    from softprio.scenarios.problem import teach

    sc = load_scenario("kuka-constrained-ee")
    shared = dataclasses.replace(teach(sc), warnings=((UserWarning, "the GMR fit did not converge"),))
    with pytest.warns(UserWarning, match="the GMR fit did not converge"):
        build_problem(sc, shared)


def test_robots_of_a_scenario_with_q0_reference_shows_the_start_run_uses(tmp_path: Path) -> None:
    import re

    from typer.testing import CliRunner

    from softprio.cli import app
    from softprio.scenarios import load_scenario_file

    toml = tmp_path / "s.toml"
    toml.write_text('name = "r"\nrobot = "kuka_lwr4"\nq0 = "reference"\n[[tasks]]\nname = "ee"\npoint = "ee"\n'
                    'type = "tracking"\nreference = "kuka-ee"\n[cost]\ntasks = ["ee"]\n', encoding="utf-8")
    res = CliRunner().invoke(app, ["robots", str(toml)], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    shown = [float(v) for v in re.findall(r"^\s*a\d\s+\S+\s+\S+\s+\S+\s+\S+\s+(\S+)\s*$", res.output, re.M)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        q0 = build_problem(load_scenario_file(toml)).q0
    np.testing.assert_allclose(shown, q0, atol=1e-4)
    bad = tmp_path / "bad.toml"
    bad.write_text(toml.read_text().replace('q0 = "reference"\n', "") + "[controller]\nmax_joint_speed = [1.0, 2.0]\n",
                   encoding="utf-8")
    res = CliRunner().invoke(app, ["robots", str(bad)], env={"COLUMNS": "200"})
    assert res.exit_code != 0 and "max_joint_speed has 2 bounds for the 7 joints" in (res.output + str(res.exception))
