"""Sweeps: many runs of scenarios over seeds and settings, on Dask distributed, resumable, with statistics.

``softprio sweep SPEC.toml --out DIR`` reads a sweep file (:mod:`softprio.sweep.spec`), computes every run without
a finished folder (:mod:`softprio.sweep.engine`) and writes the statistics over seeds
(:mod:`softprio.sweep.results`). Overrides of scenario keys (``priorities.n_rbf=8``) are in
:mod:`softprio.scenarios.overrides`; ``softprio run --set`` uses them too.
"""

from softprio.scenarios.overrides import apply_overrides, check_key, parse_assignment, valid_keys, with_seed
from softprio.sweep.engine import SweepError, SweepProgress, dask_client, run_sweep
from softprio.sweep.spec import PlannedRun, RunOptions, SweepSpec, load_sweep_file, parse_sweep, plan_runs
from softprio.sweep.sweep import SweepOutcome, execute_sweep, sweep_file
from softprio.sweep.task import RunOutput, execute_run

__all__ = [
    "PlannedRun",
    "RunOptions",
    "RunOutput",
    "SweepError",
    "SweepOutcome",
    "SweepProgress",
    "SweepSpec",
    "apply_overrides",
    "check_key",
    "dask_client",
    "execute_run",
    "execute_sweep",
    "load_sweep_file",
    "parse_assignment",
    "parse_sweep",
    "plan_runs",
    "run_sweep",
    "sweep_file",
    "valid_keys",
    "with_seed",
]
