"""Sweeps on Dask: overrides and sweep files checked up front, stable run ids, resuming after SIGKILL, a killed
worker's run tried again, failures recorded, interrupts, bit-identical records on 1 or 2 workers, statistics,
``softprio run --set/--seed/--no-bound`` and ``softprio reproduce --seeds``."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from softprio import ConfigError
from softprio.scenarios import build_problem, builtin_scenario
from softprio.scenarios.overrides import apply_overrides, check_key, parse_assignment, valid_keys, with_seed
from softprio.sweep import parse_sweep, plan_runs
from softprio.sweep.stats import describe

TIMINGS = ("seconds", "wall_seconds")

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
max_evals = 30
{extra}
"""


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "softprio.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def popen(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "COLUMNS": "200", "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "softprio.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def wait_for(predicate: Any, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def strict_json(path: Path) -> Any:
    def refuse(name: str) -> None:
        raise AssertionError(f"{path}: non-strict JSON constant {name}")

    return json.loads(path.read_text(encoding="utf-8"), parse_constant=refuse)


def result_files(out: Path) -> list[Path]:
    """The result.json of every stored run folder (not of a staging folder, ``runs/.<id>.softprio-stage-*``, which a
    pathlib glob's ``*`` would match too: a writer killed mid-commit leaves one)."""
    return sorted(p for p in out.glob("runs/*/result.json") if not p.parent.name.startswith("."))


def records(out: Path) -> dict[str, dict[str, Any]]:
    """Every run's result.json, timings left out, by run id."""
    found = {}
    for result in result_files(out):
        rec = strict_json(result)
        for key in TIMINGS:
            rec.pop(key)
        found[result.parent.name] = rec
    return found


def trajectories_equal(a: Path, b: Path) -> bool:
    with np.load(a) as x, np.load(b) as y:
        return sorted(x.files) == sorted(y.files) and all(np.array_equal(x[k], y[k]) for k in x.files)


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


# -- overrides ----------------------------------------------------------------------------------------------------


def test_overrides_set_dotted_keys_and_are_validated_like_the_file() -> None:
    sc = builtin_scenario("kuka-constrained-ee")
    changed = apply_overrides(sc, {"priorities.n_rbf": 8, "tasks.ee.gain": 5.0, "tasks.1.gain": 4.0,
                                   "controller.form": "thesis", "constraints.0.radius": 0.01})
    assert changed.priorities.n_rbf == 8 and changed.controller.form == "thesis"
    assert [t.gain for t in changed.tasks] == [5.0, 4.0] and changed.constraints[0].radius == 0.01
    assert sc.priorities.n_rbf == 5 and changed.tasks[0].teaching == sc.tasks[0].teaching  # the rest kept
    assert "priorities.n_rbf" in valid_keys(sc) and "tasks.ee.teaching.n_demos" in valid_keys(sc)
    with pytest.raises(ConfigError, match=r"key 'priorities.n_rb' is not a key of scenario 'kuka-constrained-ee'; "
                                          r"did you mean 'priorities.n_rbf'\?"):
        check_key(sc, "priorities.n_rb")
    with pytest.raises(ConfigError, match=r"'tasks.ee.gian' .*did you mean 'tasks.ee.gain'\?"):
        apply_overrides(sc, {"tasks.ee.gian": 1.0})
    with pytest.raises(ConfigError, match=r"'priorities.zzz' .*keys under 'priorities': n_rbf, width, scale"):
        check_key(sc, "priorities.zzz")
    with pytest.raises(ConfigError, match=r"priorities.n_rbf: Input should be greater than or equal to 1"):
        apply_overrides(sc, {"priorities.n_rbf": 0})
    with pytest.raises(ConfigError, match=r"controller.form: Input should be 'exact' or 'thesis'"):
        apply_overrides(sc, {"controller.form": "thesi"})
    with pytest.raises(ConfigError, match=r"tasks\[0\].gain: 300 1/s × dt 0.01 s = 3 >= 2"):  # a whole-scenario check
        apply_overrides(sc, {"tasks.ee.gain": 300.0})


def test_assignments_read_toml_values_and_bare_words() -> None:
    assert parse_assignment("priorities.n_rbf=8") == ("priorities.n_rbf", 8)
    assert parse_assignment("controller.form=thesis") == ("controller.form", "thesis")
    assert parse_assignment('name="a b"') == ("name", "a b")
    assert parse_assignment("q0=[0, 0.5]") == ("q0", [0, 0.5])
    assert parse_assignment("clamp=true") == ("clamp", True)
    with pytest.raises(ConfigError, match=r"--set 'n_rbf': expected KEY=VALUE"):
        parse_assignment("n_rbf")


def test_the_seed_is_the_learners_and_teaching_seed_the_teachings() -> None:
    sc = builtin_scenario("kuka-constrained-ee")  # synthetic teacher, GMR reference, k-means feature point
    a, b = (build_problem(with_seed(sc, s)) for s in (2, 3))
    c = build_problem(apply_overrides(sc, {"teaching_seed": 3}))
    assert with_seed(sc, 3).seed == 3 and with_seed(sc, None) is sc
    demos = [p.teaching["ee"].demos.positions[0] for p in (a, b, c)]
    refs = [p.teaching["ee"].reference.mean for p in (a, b, c)]
    centers = [p.features[0].center for p in (a, b, c)]
    for same in (demos, refs, centers):
        assert np.array_equal(same[0], same[1]) and not np.array_equal(same[0], same[2])


# -- sweep files --------------------------------------------------------------------------------------------------


def test_sweep_files_are_checked_before_anything_runs(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown key 'sedes'; did you mean 'seeds'\?"):
        parse_sweep({"scenarios": ["nao-balanced"], "sedes": [0]})
    with pytest.raises(ConfigError, match=r"seeds: .*a range 'START:STOP'.*got '3:1'"):
        parse_sweep({"scenarios": ["nao-balanced"], "seeds": "3:1"})
    with pytest.raises(ConfigError, match=r"run: unknown key 'figure'; did you mean 'figures'\?"):
        parse_sweep({"scenarios": ["nao-balanced"], "run": {"figure": True}})
    assert parse_sweep({"scenarios": ["nao-balanced"], "seeds": "2:5"}).seed_list == [2, 3, 4]
    spec = write(tmp_path / "spec.toml", 'scenarios = ["nao-balanced", "nao-ttc-left"]\nseeds = "0:2"\n'
                                         '[grid]\n"priorities.n_rb" = [3, 5]\n')
    proc = cli("sweep", str(spec), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2
    assert ("grid key 'priorities.n_rb' is not a key of scenario 'nao-balanced'; did you mean 'priorities.n_rbf'?"
            in proc.stderr)
    write(spec, 'scenarios = ["nao-balanced"]\n[grid]\n"controller.form" = ["exact", "thesi"]\n')
    proc = cli("sweep", str(spec), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and "controller.form: Input should be 'exact' or 'thesis'" in proc.stderr
    assert "grid setting controller.form='thesi'" in proc.stderr
    write(spec, 'scenarios = ["nao-balancd"]\n')
    proc = cli("sweep", str(spec), "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and "did you mean 'nao-balanced'?" in proc.stderr
    assert not (tmp_path / "out" / "runs").exists()


def test_run_ids_are_stable_hashes_of_content_overrides_and_seed(tmp_path: Path) -> None:
    spec = parse_sweep({"scenarios": ["nao-balanced", "small.toml"], "seeds": [0, 1],
                        "grid": {"priorities.n_rbf": [3, 5], "controller.form": ["exact"]}})
    write(tmp_path / "small.toml", SMALL_TOML.format(name="small", extra=""))
    runs = plan_runs(spec, tmp_path)
    assert len(runs) == 2 * 2 * 2 and len({r.run_id for r in runs}) == len(runs)
    again = parse_sweep({"scenarios": ["nao-balanced", "small.toml"], "seeds": [1, 0],
                         "grid": {"controller.form": ["exact"], "priorities.n_rbf": [5, 3]}})
    assert {r.run_id for r in plan_runs(again, tmp_path)} == {r.run_id for r in runs}  # order does not matter
    write(tmp_path / "small.toml", SMALL_TOML.format(name="small", extra="").replace("n_steps = 40", "n_steps = 41"))
    changed = {r.run_id for r in plan_runs(spec, tmp_path) if r.scenario == "small"}
    assert not changed & {r.run_id for r in runs}  # new content, new ids
    seeded = runs[0]
    assert seeded.data["seed"] == seeded.seed and seeded.data["priorities"]["n_rbf"] == seeded.overrides[
        "priorities.n_rbf"]


def test_statistics_over_seeds() -> None:
    d = describe([1.0, 2.0, 3.0, 4.0, None, float("inf")])
    assert d == {"n": 4, "median": 2.5, "q1": 1.75, "q3": 3.25, "iqr": 1.5, "min": 1.0, "max": 4.0}
    assert describe([None])["median"] is None


# -- softprio run --set / --seed / --no-bound ----------------------------------------------------------------------


def test_run_takes_overrides_a_seed_of_everything_and_no_bound(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = cli("run", "nao-balanced", "--out", str(out), "--set", "priorities.n_rbf=3", "--set",
               "optimizer.max_evals=40", "--seed", "4", "--no-bound", "--no-figures", "--quiet")
    assert proc.returncode == 0, proc.stderr
    rec = strict_json(out / "result.json")
    assert rec["n_rbf"] in (3, 6, 12)  # refined coarse to fine from priorities.n_rbf
    assert len(rec["params"]) in (0, 2 * rec["n_rbf"]) and rec["evaluations"] == 40 and rec["seed"] == 4
    assert "lower_bound" not in rec
    assert "lower bound" not in (out / "run.log").read_text()
    proc = cli("run", "nao-balanced", "--out", str(out), "--set", "priorities.nrbf=3")
    assert proc.returncode == 2
    assert "key 'priorities.nrbf' is not a key of scenario 'nao-balanced'; did you mean 'priorities.n_rbf'?" in (
        proc.stderr)
    proc = cli("run", "nao-balanced", "--out", str(out), "--set", "priorities.n_rbf=0")
    assert proc.returncode == 2 and "priorities.n_rbf: Input should be greater than or equal to 1" in proc.stderr


# -- sweeps on the embedded cluster ---------------------------------------------------------------------------------


def test_a_sweep_records_failures_goes_on_and_writes_its_statistics(tmp_path: Path) -> None:
    write(tmp_path / "small.toml", SMALL_TOML.format(name="small", extra=""))
    # schema-valid, but x0 has the wrong length for n_tasks × n_rbf: the learner refuses it, on the worker
    write(tmp_path / "broken.toml", SMALL_TOML.format(name="broken", extra="x0 = [0.0]"))
    spec = write(tmp_path / "spec.toml", 'scenarios = ["small.toml", "broken.toml"]\nseeds = "0:3"\n'
                                         '[grid]\n"priorities.n_rbf" = [3, 5]\n[run]\nbound = false\n')
    out = tmp_path / "out"
    proc = cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    summary = strict_json(out / "sweep.json")
    assert summary["total"] == 12 and summary["done"] == 6 and summary["failed"] == 6 and not summary["partial"]
    failed = [r for r in summary["runs"] if r["status"] == "failed"]
    assert {r["scenario"] for r in failed} == {"broken"}
    message = "optimizer.x0 must have 6 values (n_tasks × n_rbf), got 1"
    assert any(message in r["error"] for r in failed)
    error_txt = (out / failed[0]["folder"] / "error.txt").read_text()
    assert error_txt.splitlines()[0].startswith("optimizer.x0 must have") and "seed: " in error_txt
    assert "6 failed runs" in proc.stdout and message in proc.stdout
    done = [r for r in summary["runs"] if r["status"] == "done"]
    assert all(r["cost"] is not None and r["evaluations"] == 30 for r in done)
    stats = {(s["scenario"], s["setting"]): s for s in summary["stats"]}
    st = stats[("small", "priorities.n_rbf=3")]
    costs = [r["cost"] for r in done if r["setting"] == "priorities.n_rbf=3"]
    assert st["runs"] == 3 and st["cost"]["median"] == float(np.median(costs)) and st["cost"]["min"] == min(costs)
    assert stats[("broken", "priorities.n_rbf=5")]["failed"] == 3
    md = (out / "sweep.md").read_text()
    assert "## small" in md and "## Failed runs" in md and "| priorities.n_rbf=3 | 3 | 0 |" in md
    with (out / "sweep.csv").open(newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 12 and {"error_left", "error_right", "set_priorities.n_rbf"} <= set(table[0])
    assert (out / "sweep_small.png").stat().st_size > 5000 and not (out / "sweep_broken.png").exists()
    # a rerun computes only what is missing: the failed runs, tried again
    proc = cli("sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet")
    assert proc.returncode == 1 and "6 of 12 runs were finished before; computing the other 6" in proc.stdout


def test_killed_with_sigkill_then_resumed_every_run_once_and_bit_identical(tmp_path: Path) -> None:
    spec = write(tmp_path / "spec.toml", 'scenarios = ["nao-balanced"]\nseeds = "0:8"\n'
                                         '[grid]\n"optimizer.max_evals" = [700]\n[run]\nbound = false\n')
    reference = tmp_path / "reference"
    proc = cli("sweep", str(spec), "--out", str(reference), "--workers", "1", "--quiet")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    killed = popen("sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet")
    try:
        assert wait_for(lambda: len(result_files(out)) >= 2, 120), "no run finished"
    finally:
        os.killpg(killed.pid, signal.SIGKILL)  # the command and its workers, at once
        killed.communicate(timeout=30)
    survived = records(out)
    assert 2 <= len(survived) < 8, "the kill came too late to show a resume"
    proc = cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    assert f"{len(survived)} of 8 runs were finished before; computing the other {8 - len(survived)}" in proc.stdout
    assert not list(out.glob("runs/.*.softprio-stage-*")) and not list(out.glob("runs/*/error.txt"))
    resumed, expected = records(out), records(reference)
    assert len(resumed) == 8 and resumed.keys() == expected.keys()
    for run_id, rec in expected.items():  # bit-identical: 2 workers, killed and resumed, against 1 worker
        assert resumed[run_id] == rec, run_id
        assert trajectories_equal(out / "runs" / run_id / "trajectory.npz",
                                  reference / "runs" / run_id / "trajectory.npz")
    for run_id in survived:  # the runs finished before the kill were not computed again
        assert resumed[run_id] == survived[run_id]
    proc = cli("sweep", str(spec), "--out", str(out), "--workers", "2")
    assert proc.returncode == 0 and "all 8 runs were finished before: nothing to compute" in proc.stdout


def test_a_killed_worker_has_its_run_tried_again(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    spec = write(tmp_path / "spec.toml", 'scenarios = ["nao-balanced"]\nseeds = "0:3"\n'
                                         '[grid]\n"optimizer.max_evals" = [1500]\n[run]\nbound = false\n')
    out = tmp_path / "out"
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        proc = popen("sweep", str(spec), "--out", str(out), "--scheduler", cluster.scheduler_address, "--quiet")
        try:
            def running() -> list[str]:
                return [k for keys in client.processing().values() for k in keys if str(k).startswith("softprio")]

            assert wait_for(lambda: bool(running()), 120), "no run started"
            time.sleep(0.5)  # well inside the run (over a second)
            in_flight = {str(k).removeprefix("softprio-run-") for k in running()}
            pids = client.run(os.getpid)
            for pid in pids.values():
                os.kill(pid, signal.SIGKILL)  # the worker process, mid-run; its nanny starts a new one
            _, stderr = proc.communicate(timeout=240)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
        assert set(client.run(os.getpid).values()).isdisjoint(pids.values()), "the worker was not replaced"
    assert proc.returncode == 0, stderr
    summary = strict_json(out / "sweep.json")
    assert summary["done"] == 3 and summary["failed"] == 0
    for run_id in in_flight:  # the runs in flight on the killed worker finished on its successor
        assert (out / "runs" / run_id / "result.json").is_file()


@pytest.mark.parametrize("how", ["SIGINT to the process group, twice", "SIGTERM"])
def test_interrupts_stop_the_sweep_cleanly(tmp_path: Path, how: str) -> None:
    spec = write(tmp_path / "spec.toml", 'scenarios = ["nao-balanced"]\nseeds = "0:10"\n'
                                         '[grid]\n"optimizer.max_evals" = [1500]\n[run]\nbound = false\n')
    out = tmp_path / "out"
    proc = popen("sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet")
    try:
        assert wait_for(lambda: len(result_files(out)) >= 1, 120), "no run finished"
        t0 = time.monotonic()
        if how == "SIGTERM":
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
            time.sleep(0.2)
            os.killpg(proc.pid, signal.SIGINT)  # and a second Ctrl-C during the shutdown
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert time.monotonic() - t0 < 20
    status, line = (143, "terminated") if how == "SIGTERM" else (130, "interrupted")
    assert proc.returncode == status, stderr
    assert line in stderr and "Traceback" not in stdout + stderr and "KeyboardInterrupt" not in stderr
    summary = strict_json(out / "sweep.json")
    assert summary["partial"] and summary["missing"] > 0 and summary["done"] == len(records(out)) >= 1
    assert "Partial (interrupted)" in (out / "sweep.md").read_text()
    assert not list(out.glob("runs/.*.softprio-stage-*")) and not list(out.glob("runs/*/error.txt"))
    assert wait_for(lambda: not _children_alive(proc.pid), 10), "worker processes outlived the sweep"


def _children_alive(pid: int) -> bool:
    """Whether any process of the session ``pid`` started is still alive (the cluster's workers)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == pid:  # the session id (the sweep was started in a session of its own)
            return True
    return False


# -- reproduce --seeds ------------------------------------------------------------------------------------------------


def test_reproduce_over_seeds_summarises_medians_and_its_first_seed_is_the_single_run(tmp_path: Path) -> None:
    from softprio.runs.run import run_scenario
    from softprio.sweep.reproduce import reproduce_seeds

    names = ["nao-ttc-left", "nao-balanced"]
    outcome, summary = reproduce_seeds(tmp_path / "out", 3, names=names, max_evals=30, workers=2)
    assert outcome.progress.computed == 6 and not outcome.failed and not summary["partial"]
    rows = {s["scenario"]: s for s in summary["scenarios"]}
    assert rows["nao-balanced"]["seeds"] == [1, 2, 3] and rows["nao-balanced"]["runs"] == 3
    sweep = strict_json(tmp_path / "out" / "sweep.json")
    costs = [r["cost"] for r in sweep["runs"] if r["scenario"] == "nao-balanced"]
    assert rows["nao-balanced"]["cost"]["median"] == float(np.median(costs))
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "over 3 seeds" in md and "| nao-balanced | Result 9 |" in md
    single = run_scenario(builtin_scenario("nao-balanced"), tmp_path / "single", max_evals=30, figures=False)
    first = next(r for r in sweep["runs"] if r["scenario"] == "nao-balanced" and r["seed"] == 1)
    assert first["errors"] == single["errors"] and first["cost"] == single["cost"]
    proc = cli("reproduce", "--out", str(tmp_path / "x"), "--seeds", "0")
    assert proc.returncode == 2 and "--seeds" in proc.stderr
