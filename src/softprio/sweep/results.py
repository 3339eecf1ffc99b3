"""A sweep's results, read back from its run folders: ``sweep.json``, ``sweep.md``, ``sweep.csv`` and box plots.

- ``sweep.json``: one row per run — ``run_id``, ``scenario``, ``source``, ``setting`` (the overrides as text),
  ``overrides``, ``seed``, ``status`` (``done``, ``failed`` or ``missing``), ``errors`` {task: m or rad, see
  ``units``}, ``angle_errors`` {task: rad} (orientation and pose tasks), ``units`` {task: "m" | "rad"}, ``cost``,
  ``feasible``, ``evaluations``, ``seconds`` (the learning [s]), ``wall_seconds`` (the whole run [s]),
  ``lower_bound`` (its cost, or null), ``error`` (a failed run's message) and ``folder``; and per scenario and
  setting the statistics of :func:`~softprio.sweep.stats.group_stats`. Strict JSON (non-finite numbers are null).
- ``sweep.md``: per scenario and setting, the median, interquartile range, minimum and maximum of the cost and of
  each task error over the seeds, the feasibility rate and the median evaluations; then the failed runs.
- ``sweep.csv``: the rows for pandas (``pandas.read_csv("sweep.csv")``): one column per task error
  (``error_<task>``) and per grid key (``set_<key>``, the value as JSON).
- ``sweep_<scenario>.png``: box plots of the cost over the seeds, one box per setting.

Each file is written atomically (a temporary name, then a rename).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from softprio.outputs import json_text, to_json_value, write_atomic
from softprio.sweep.spec import PlannedRun
from softprio.sweep.stats import fmt, group_stats, groups
from softprio.sweep.store import RunStore


def run_rows(runs: Sequence[PlannedRun], store: RunStore, out: Path) -> list[dict[str, Any]]:
    """One row per planned run, from what its folder holds now."""
    rows = []
    for run in runs:
        record = store.record(run.run_id)
        error = store.error(run.run_id) if record is None else None
        status = "done" if record is not None else ("failed" if error is not None else "missing")
        rec = record or {}
        bound = rec.get("lower_bound")
        ttc = (rec.get("baseline") or {}).get("cost")
        cost = rec.get("cost")
        rows.append({
            "run_id": run.run_id,
            "scenario": run.scenario,
            "source": run.source,
            "setting": run.setting,
            "overrides": to_json_value(run.overrides),
            "seed": run.seed,
            "status": status,
            "errors": rec.get("errors", {}),
            "angle_errors": rec.get("angle_errors", {}),
            "units": rec.get("units", {}),
            "cost": rec.get("cost"),
            "feasible": rec.get("feasible"),
            "evaluations": rec.get("evaluations"),
            "seconds": rec.get("seconds"),
            "wall_seconds": rec.get("wall_seconds"),
            "lower_bound": bound.get("cost") if isinstance(bound, dict) else None,
            "ttc": ttc,
            "learned_over_ttc": cost / ttc if cost is not None and ttc else None,
            "error": error,
            "folder": str(store.folder(run.run_id).relative_to(out)),
        })
    return rows


def write_results(out: Path, runs: Sequence[PlannedRun], spec: dict[str, Any], wall_seconds: float, workers: int,
                  computed: int, figures: bool = True, title: str = "softprio sweep", teachings: int = 0
                  ) -> dict[str, Any]:
    """Write ``sweep.json``, ``sweep.md``, ``sweep.csv`` and (with ``figures``) the box plots into ``out``; return
    the content of ``sweep.json``. ``wall_seconds``, ``workers``, ``computed`` and ``teachings`` (distinct
    teachings computed, each shared by its runs) describe this call. A sweep with missing runs (interrupted) is
    marked ``"partial": true``."""
    store = RunStore(out)
    rows = run_rows(runs, store, out)
    stats = [{"scenario": sc, "setting": setting, **group_stats(rs)} for sc, setting, rs in groups(rows)]
    counts = {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "missing")}
    summary = {"spec": spec, "runs": rows, "stats": stats, "total": len(rows), **counts,
               "partial": counts["missing"] > 0, "computed": computed, "teachings": teachings,
               "wall_seconds": wall_seconds, "workers": workers}
    write_atomic(out / "sweep.json", json_text(summary))
    write_atomic(out / "sweep.md", sweep_markdown(summary, title))
    write_atomic(out / "sweep.csv", sweep_csv(rows))
    if figures:
        from softprio.sweep.plots import write_box_plots

        summary["plots"] = [p.name for p in write_box_plots(out, rows)]
    return summary


def _stat_cells(d: dict[str, Any]) -> list[str]:
    return [fmt(d["median"]), fmt(d["iqr"], 2), fmt(d["min"]), fmt(d["max"])]


def sweep_markdown(summary: dict[str, Any], title: str) -> str:
    """The text of ``sweep.md``."""
    lines = [f"# {title}", ""]
    if summary["partial"]:
        lines += [f"**Partial (interrupted):** {summary['missing']} of {summary['total']} runs not run yet; rerun the "
                  "same command to finish them.", ""]
    lines += [
        f"{summary['total']} runs: {summary['done']} finished, {summary['failed']} failed, {summary['missing']} "
        f"missing; the last call computed {summary['computed']} in {summary['wall_seconds']:.1f} s on "
        f"{summary['workers']} worker processes, with {summary.get('teachings', 0)} distinct teachings (each "
        "computed once and shared by the runs that teach the same).",
        "Over the seeds of each setting: the median, the interquartile range (IQR = q3 − q1), min and max of the cost",
        "(B-level) and of each task error (its unit in brackets; a pose task's angle part as `<task>.angle`);",
        "feasible: the share of finished runs whose A-level constraints hold; evals: the median number of rollouts;",
        "TTC: the median cost of the best strict hierarchy (no learning); learned/TTC: the median of the runs' ratios.",
    ]
    units: dict[str, str] = {}
    for r in summary["runs"]:
        units.update(r.get("units", {}))
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for st in summary["stats"]:
        by_scenario.setdefault(st["scenario"], []).append(st)
    for scenario, stats in by_scenario.items():
        tasks = list(dict.fromkeys(t for st in stats for t in st["errors"]))
        head = ["setting", "runs", "failed", "feasible", "evals", "cost median", "IQR", "min", "max", "TTC",
                "learned/TTC"]
        for t in tasks:
            unit = "rad" if t.endswith(".angle") else units.get(t, "m")
            head += [f"{t} [{unit}] median", "IQR", "min", "max"]
        lines += ["", f"## {scenario}", "", "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for st in stats:
            rate = "–" if st["feasible_rate"] is None else f"{100 * st['feasible_rate']:.0f} %"
            cells = [st["setting"], str(st["runs"]), str(st["failed"]), rate, fmt(st["evaluations"]),
                     *_stat_cells(st["cost"]), fmt(st["ttc"]["median"]), fmt(st["learned_over_ttc"]["median"], 3)]
            empty = {"median": None, "iqr": None, "min": None, "max": None}
            for t in tasks:
                cells += _stat_cells(st["errors"].get(t, empty))
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    failed = [r for r in summary["runs"] if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- `{r['folder']}` {r['scenario']} ({r['setting']}), seed {r['seed']}: {r['error']}" for r in failed]
    return "\n".join(lines) + "\n"


def sweep_csv(rows: list[dict[str, Any]]) -> str:
    """The text of ``sweep.csv``."""
    tasks = list(dict.fromkeys(t for r in rows for t in r["errors"]))
    angles = list(dict.fromkeys(t for r in rows for t in r.get("angle_errors", {})))
    keys = list(dict.fromkeys(k for r in rows for k in r["overrides"]))
    head = ["run_id", "scenario", "setting", "seed", "status", "feasible", "cost", "ttc", "learned_over_ttc",
            "lower_bound", "evaluations",
            "seconds", "wall_seconds", *[f"error_{t}" for t in tasks], *[f"angle_error_{t}" for t in angles],
            *[f"set_{k}" for k in keys], "error", "folder"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(head)
    for r in rows:
        writer.writerow([
            r["run_id"], r["scenario"], r["setting"], r["seed"], r["status"], _cell(r["feasible"]), _cell(r["cost"]),
            _cell(r["ttc"]), _cell(r["learned_over_ttc"]), _cell(r["lower_bound"]), _cell(r["evaluations"]),
            _cell(r["seconds"]), _cell(r["wall_seconds"]),
            *[_cell(r["errors"].get(t)) for t in tasks],
            *[_cell(r.get("angle_errors", {}).get(t)) for t in angles],
            *[json.dumps(r["overrides"][k]) if k in r["overrides"] else "" for k in keys],
            r["error"] or "", r["folder"],
        ])  # fmt: skip
    return buf.getvalue()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)
