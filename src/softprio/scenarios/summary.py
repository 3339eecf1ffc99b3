"""``summary.json`` and ``summary.md`` of a reproduction: one row per scenario, beside the thesis and the bounds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def _fmt_errors(errors: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" for k, v in errors.items()) if errors else "–"


def _gap(record: dict[str, Any]) -> tuple[float | None, bool | None]:
    """(cost / bound, within goal) with the goal: within 1.5× of the bound or within 1 mm of it."""
    lb = record.get("lower_bound")
    if not lb:
        return None, None
    cost, bound = float(record["cost"]), float(lb["cost"])
    ratio = cost / bound if bound > 0 else None
    ok = cost <= 1.5 * bound or cost - bound <= 1e-3
    return ratio, ok


def summary_rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in records:
        ratio, ok = _gap(r)
        rows.append({
            "scenario": r["scenario"],
            "thesis_result": r["thesis"]["result"],
            "errors": r["errors"],
            "thesis_errors": r["thesis"]["errors"],
            "baseline_order": r["baseline"]["order"],
            "baseline_errors": r["baseline"]["errors"],
            "cost": r["cost"],
            "cost_tasks": r["cost_tasks"],
            "aggregate": r["aggregate"],
            "baseline_cost": r["baseline"]["cost"],
            "lower_bound": r.get("lower_bound"),
            "cost_over_bound": ratio,
            "within_goal": ok,
            "feasible": r["feasible"],
            "constraints": r["constraints"],
            "evaluations": r["evaluations"],
            "seconds": r["seconds"],
            "wall_seconds": r.get("wall_seconds"),
        })
    return rows


def write_summary(out_dir: Path, records: list[dict[str, Any]], wall_seconds: float, jobs: int) -> dict[str, Any]:
    """Write ``summary.json`` and ``summary.md`` into ``out_dir``; return the summary."""
    rows = summary_rows(records)
    summary = {"scenarios": rows, "wall_seconds": wall_seconds, "jobs": jobs}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    lines = [
        "# softprio reproduce: the thesis's chapter 3, and the Panda",
        "",
        f"{len(rows)} scenarios in {wall_seconds:.1f} s wall ({jobs} worker processes).",
        "Errors: tracking tasks — sum over steps of the position error [m]; reaching tasks — final distance [m].",
        "TTC: the best fixed-order strict hierarchy (no learning). Bound: a cost no controller can beat (final",
        "configuration optimum for reaching; per-step optima for tracking, a loose bound).",
        "",
        "| scenario | thesis | ours: errors | thesis: errors | TTC: errors | cost | bound | cost/bound | "
        "A-level | evals | s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lb = r["lower_bound"]
        bound = f"{lb['cost']:.4g}" if lb else "–"
        ratio = f"{r['cost_over_bound']:.2f}" if r["cost_over_bound"] is not None else "–"
        if r["within_goal"] is not None:
            ratio += " ✓" if r["within_goal"] else " ✗"
        cons = "; ".join(f"{c['name']} {'✓' if c['satisfied'] else '✗'} ({c['value']:+.2g})" for c in r["constraints"])
        lines.append(
            f"| {r['scenario']} | {r['thesis_result'] or '–'} | {_fmt_errors(r['errors'])} | "
            f"{_fmt_errors(r['thesis_errors'])} | {_fmt_errors(r['baseline_errors'])} | {r['cost']:.4g} | {bound} | "
            f"{ratio} | {cons or 'none'} | {r['evaluations']} | {r['seconds']:.1f} |"
        )
    (out_dir / "summary.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return summary
