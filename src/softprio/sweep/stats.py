"""Statistics over seeds: the median, quartiles, minimum and maximum of a set of values, and the grouping of a
sweep's rows by scenario and setting."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def describe(values: Sequence[float | None]) -> dict[str, Any]:
    """``{"n", "median", "q1", "q3", "iqr", "min", "max"}`` of the finite values (None where there are none).

    Quartiles by linear interpolation between order statistics (numpy's default); ``iqr`` = q3 − q1.
    """
    finite = np.array([float(v) for v in values if v is not None and np.isfinite(v)], dtype=float)
    if finite.size == 0:
        return {"n": 0, "median": None, "q1": None, "q3": None, "iqr": None, "min": None, "max": None}
    q1, median, q3 = (float(v) for v in np.percentile(finite, [25.0, 50.0, 75.0]))
    return {"n": int(finite.size), "median": median, "q1": q1, "q3": q3, "iqr": q3 - q1,
            "min": float(finite.min()), "max": float(finite.max())}


def group_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The statistics of one group of rows (one scenario and setting, several seeds).

    Returns ``runs`` (finished), ``failed``, ``missing``, ``feasible_rate`` (share of finished runs whose A-level
    constraints hold; None without finished runs), ``cost`` and ``errors`` {task: ...} (see :func:`describe`; a pose
    task's angle part as ``"<task>.angle"`` [rad]),
    ``evaluations`` (median) and ``seconds`` (median learning time [s]).
    """
    done = [r for r in rows if r["status"] == "done"]
    tasks: list[str] = list(dict.fromkeys(t for r in done for t in r["errors"]))
    # pose tasks: their error is the position part [m]; the angle part [rad] gets its own entry "<task>.angle"
    poses = list(dict.fromkeys(t for r in done for t in r.get("angle_errors", {})
                               if r.get("units", {}).get(t, "m") == "m"))
    evals = describe([r["evaluations"] for r in done])
    secs = describe([r["seconds"] for r in done])
    return {
        "runs": len(done),
        "failed": sum(r["status"] == "failed" for r in rows),
        "missing": sum(r["status"] == "missing" for r in rows),
        "seeds": [r["seed"] for r in rows],
        "feasible_rate": (sum(bool(r["feasible"]) for r in done) / len(done)) if done else None,
        "cost": describe([r["cost"] for r in done]),
        "errors": {**{t: describe([r["errors"].get(t) for r in done]) for t in tasks},
                   **{f"{t}.angle": describe([r.get("angle_errors", {}).get(t) for r in done]) for t in poses}},
        "lower_bound": describe([r["lower_bound"] for r in done]),
        "ttc": describe([r.get("ttc") for r in done]),
        "learned_over_ttc": describe([r.get("learned_over_ttc") for r in done]),
        "evaluations": evals["median"],
        "seconds": secs["median"],
    }


def groups(rows: list[dict[str, Any]]) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """``(scenario, setting, rows)`` in the order the rows first name them."""
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault((r["scenario"], r["setting"]), []).append(r)
    return [(sc, setting, rs) for (sc, setting), rs in out.items()]


def fmt(value: float | None, digits: int = 4) -> str:
    """A number in ``digits`` significant digits, or – for none."""
    return "–" if value is None else f"{value:.{digits}g}"
