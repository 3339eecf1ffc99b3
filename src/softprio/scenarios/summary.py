"""``summary.json`` and ``summary.md`` of a reproduction: one row per scenario, beside the thesis and the bounds."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from softprio.outputs import json_text, write_atomic


def _fmt_errors(errors: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" if v is not None else f"{k} –" for k, v in errors.items()) if errors else "–"


def _fmt_per_step(row: dict[str, Any]) -> str:
    """Per task, the mean and the largest per-step error: in mm for points, mrad for orientations and postures."""
    steps, units = row.get("errors_per_step") or {}, row.get("units") or {}
    cells = []
    for name, s in steps.items():
        if s.get("mean") is None or s.get("max") is None:
            cells.append(f"{name} –")
            continue
        unit = "mrad" if units.get(name) == "rad" else "mm"
        cells.append(f"{name} {1e3 * s['mean']:.3g} · {1e3 * s['max']:.3g} {unit}")
    return ", ".join(cells) or "–"


def _fmt_cost(value: float | None) -> str:
    return f"{value:.4g}" if value is not None else "–"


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


#: The oracle goal's absolute margin [m, summed over the steps]: a cost this close to the oracle's meets the goal.
ORACLE_MARGIN = 0.02


def _oracle_gap(record: dict[str, Any]) -> tuple[float | None, bool | None]:
    """(cost / oracle, within the goal of 1.25× the oracle or +:data:`ORACLE_MARGIN`), or (None, None) without an
    oracle."""
    oracle = record.get("oracle")
    if not oracle or oracle.get("cost") is None or record.get("cost") is None:
        return None, None
    cost, best = float(record["cost"]), float(oracle["cost"])
    ratio = cost / best if best > 0 else None
    return ratio, cost <= 1.25 * best or cost - best <= ORACLE_MARGIN


def summary_rows(records: list[dict[str, Any]], thesis: dict[str, dict[str, Any]] | None = None
                 ) -> list[dict[str, Any]]:
    """One row per record; ``thesis``: the same scenarios learned in the thesis's setting, by name."""
    rows = []
    for r in records:
        t = (thesis or {}).get(r["scenario"])
        ratio, ok = _gap(r)
        oracle_ratio, oracle_ok = _oracle_gap(r)
        rows.append({
            "scenario": r["scenario"],
            "thesis_result": r["thesis"]["result"],
            "errors": r["errors"],
            "errors_per_step": r.get("errors_per_step"),
            "units": r.get("units"),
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
            "oracle": r.get("oracle"),
            "cost_over_oracle": oracle_ratio,
            "within_oracle_goal": oracle_ok,
            "feasible": r["feasible"],
            "constraints": r["constraints"],
            "evaluations": r["evaluations"],
            "seconds": r["seconds"],
            "wall_seconds": r.get("wall_seconds"),
            "gains": r.get("gains"),
            "controller": r.get("controller"),
            "thesis_setting": None if t is None else {"cost": t["cost"], "errors": t["errors"],
                                                      "feasible": t["feasible"], "evaluations": t["evaluations"]},
        })
    return rows


_ZERO = 1e-6  # a bound or oracle below this [m, summed over the steps] is zero to the optimisers' accuracy


def _fmt_ratio(ratio: float) -> str:
    """A cost ratio: two decimals, or "> 1000" against a reference that is zero in effect."""
    return "> 1000" if ratio > 1000.0 else f"{ratio:.2f}"


def _oracle_cells(row: dict[str, Any]) -> tuple[str, str]:
    """The "bound ≤ oracle" and "cost/oracle" cells of a summary row."""
    oracle = row["oracle"]
    if not oracle or oracle.get("cost") is None:
        return "–", "–"
    lb = row["lower_bound"]
    cell = f"{oracle['cost']:.4g}"
    if lb and lb.get("cost") is not None:
        # Both come from local optimisers: equal to rounding where the per-step optima join into a trajectory, and
        # "≈" where both are zero in effect.
        b, o = float(lb["cost"]), float(oracle["cost"])
        if b <= o * (1.0 + 1e-6):
            cell = f"{b:.4g} ≤ {cell}"
        elif b <= o + _ZERO:
            cell = f"{b:.4g} ≈ {cell}"
        else:
            cell = f"{b:.4g} > {cell} (the bound's optimiser missed a per-step optimum)"
    ratio = row["cost_over_oracle"]
    if ratio is None:
        return cell, "–"
    return cell, f"{_fmt_ratio(ratio)} {'✓' if row['within_oracle_goal'] else '✗'}"


def write_summary(out_dir: Path, records: list[dict[str, Any]], wall_seconds: float, jobs: int,
                  missing: Sequence[str] = (), earlier: Sequence[str] = (), interrupted: bool = False,
                  thesis: dict[str, dict[str, Any]] | None = None, thesis_only: Sequence[str] = ()) -> dict[str, Any]:
    """Write ``summary.json`` and ``summary.md`` into ``out_dir`` (each atomically; strict JSON); return the summary.

    After an interrupt (``interrupted``): ``missing`` are scenarios with no whole folder, ``earlier`` those whose
    folder is an earlier call's (this one did not finish them; their folders are kept, and summarised); the summary
    is then marked ``"partial": true``. ``thesis``: the records of the same scenarios learned in the thesis's setting
    (by name), shown beside the default setting's; ``thesis_only``: the folders of thesis-setting runs that finished
    while their default-setting partner did not (an interrupt), which have no row and are named instead.
    """
    rows = summary_rows(records, thesis)
    partial = bool(missing) or interrupted
    summary = {"scenarios": rows, "wall_seconds": wall_seconds, "jobs": jobs, "partial": partial,
               "missing": list(missing), "earlier": list(earlier), "thesis_only": list(thesis_only)}
    write_atomic(out_dir / "summary.json", json_text(summary))
    note = []
    if partial:
        note = [f"**Partial (interrupted):** not run to the end: {', '.join(missing) or 'none'}"
                + (f"; from an earlier call: {', '.join(earlier)}" if earlier else "") + "."
                + (f" Finished in the thesis's setting only (whole folders, no row without the default setting's): "
                   f"{', '.join(thesis_only)}." if thesis_only else ""), ""]
    lines = [
        "# softprio reproduce: the thesis's chapter 3, and the Panda",
        "",
        *note,
        f"{len(rows)} scenarios in {wall_seconds:.1f} s wall ({jobs} worker processes).",
        "Errors: tracking tasks — sum over steps of the position error [m]; reaching tasks — final distance [m];",
        "per step: the mean and the largest error of one step (mm; mrad for orientations and postures).",
        "TTC: the best fixed-order strict hierarchy at the tasks' own gains (no learning). Thesis setting: the",
        "thesis's learner (the priorities alone, fixed gains, `n_rbf` of the file). softprio: the default setting",
        "(priorities and every task's gain learned; never worse than the best strict hierarchy). Bound: a cost no",
        "controller can beat (final configuration optimum for reaching; per-step optima for tracking, a loose",
        "bound). Oracle: the best joint trajectory found by trajectory optimisation with no controller (tracking",
        "costs, `--oracle`); it is feasible, so the best achievable cost lies in [bound, oracle]. Goals:",
        "cost/bound ≤ 1.5 (or within 1 mm), cost/oracle ≤ 1.25 (or within +0.02 m summed error).",
        "",
        "| scenario | thesis | thesis: errors | TTC: errors · cost | thesis setting: errors · cost | "
        "softprio: errors · cost | softprio per step: mean · max | learned gains [1/s] | bound | cost/bound | "
        "bound ≤ oracle | cost/oracle | "
        "A-level | evals | s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lb = r["lower_bound"]
        bound = f"{lb['cost']:.4g}" if lb and lb.get("cost") is not None else "–"
        cost = f"{r['cost']:.4g}" if r["cost"] is not None else "–"
        ratio = _fmt_ratio(r["cost_over_bound"]) if r["cost_over_bound"] is not None else "–"
        if r["within_goal"] is not None:
            ratio += " ✓" if r["within_goal"] else " ✗"
        oracle, o_ratio = _oracle_cells(r)
        cons = "; ".join(f"{c['name']} {'✓' if c['satisfied'] else '✗'} ({_fmt_value(c['value'])})"
                         for c in r["constraints"])
        ts = r["thesis_setting"]
        thesis_cell = "–" if ts is None else (f"{_fmt_errors(ts['errors'])} · {_fmt_cost(ts['cost'])}"
                                              + ("" if ts["feasible"] else " (infeasible)"))
        gains = ", ".join(f"{k} {v:.3g}" for k, v in (r["gains"] or {}).items()) or "–"
        strict = " (strict)" if str(r.get("controller") or "").startswith("strict hierarchy ") else ""
        lines.append(
            f"| {r['scenario']} | {r['thesis_result'] or '–'} | {_fmt_errors(r['thesis_errors'])} | "
            f"{_fmt_errors(r['baseline_errors'])} · {_fmt_cost(r['baseline_cost'])} | {thesis_cell} | "
            f"{_fmt_errors(r['errors'])} · {cost}{strict} | {_fmt_per_step(r)} | {gains} | {bound} | {ratio} | "
            f"{oracle} | {o_ratio} | "
            f"{cons or 'none'} | {r['evaluations']} | {r['seconds']:.1f} |"
        )
    write_atomic(out_dir / "summary.md", "\n".join(lines) + "\n")
    return summary
