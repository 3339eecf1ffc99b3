"""``summary.json`` and ``summary.md`` of a reproduction: one row per scenario, beside the thesis and the bounds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from softprio.outputs import json_text, write_atomic


def _fmt_errors(errors: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" if v is not None else f"{k} –" for k, v in errors.items()) if errors else "–"


def _fmt_value(value: float | None) -> str:
    return f"{value:+.2g}" if value is not None else "–"


def _gap(record: dict[str, Any]) -> tuple[float | None, bool | None]:
    """(cost / bound, within goal) with the goal: within 1.5× of the bound or within 1 mm of it."""
    lb = record.get("lower_bound")
    if not lb or lb.get("cost") is None or record.get("cost") is None:  # null: not finite (strict JSON)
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


def write_summary(out_dir: Path, records: list[dict[str, Any]], wall_seconds: float, jobs: int,
                  missing: Sequence[str] = ()) -> dict[str, Any]:
    """Write ``summary.json`` and ``summary.md`` into ``out_dir`` (each atomically; strict JSON); return the summary.

    ``missing``: scenarios that did not finish (an interrupted reproduction); the summary is then marked
    ``"partial": true``.
    """
    rows = summary_rows(records)
    summary = {"scenarios": rows, "wall_seconds": wall_seconds, "jobs": jobs, "partial": bool(missing),
               "missing": list(missing)}
    write_atomic(out_dir / "summary.json", json_text(summary))
    note = [f"**Partial (interrupted):** not run to the end: {', '.join(missing)}.", ""] if missing else []
    lines = [
        "# softprio reproduce: the thesis's chapter 3, and the Panda",
        "",
        *note,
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
        bound = f"{lb['cost']:.4g}" if lb and lb.get("cost") is not None else "–"
        cost = f"{r['cost']:.4g}" if r["cost"] is not None else "–"
        ratio = f"{r['cost_over_bound']:.2f}" if r["cost_over_bound"] is not None else "–"
        if r["within_goal"] is not None:
            ratio += " ✓" if r["within_goal"] else " ✗"
        cons = "; ".join(f"{c['name']} {'✓' if c['satisfied'] else '✗'} ({_fmt_value(c['value'])})"
                         for c in r["constraints"])
        lines.append(
            f"| {r['scenario']} | {r['thesis_result'] or '–'} | {_fmt_errors(r['errors'])} | "
            f"{_fmt_errors(r['thesis_errors'])} | {_fmt_errors(r['baseline_errors'])} | {cost} | {bound} | "
            f"{ratio} | {cons or 'none'} | {r['evaluations']} | {r['seconds']:.1f} |"
        )
    write_atomic(out_dir / "summary.md", "\n".join(lines) + "\n")
    return summary
