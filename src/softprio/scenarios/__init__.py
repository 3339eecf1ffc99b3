"""Scenarios: describe a problem (TOML or Python), learn its priorities, compare with the TTC baseline."""

from softprio.scenarios.learn import Baseline, LearnResult, learn, ttc_baseline
from softprio.scenarios.library import (
    BUILTIN_SCENARIOS,
    builtin_scenario,
    builtin_scenario_text,
    load_scenario,
    scenario_names,
)
from softprio.scenarios.problem import Evaluation, Problem, build_problem, build_robot
from softprio.scenarios.schema import Scenario, load_scenario_file, parse_scenario

__all__ = [
    "BUILTIN_SCENARIOS",
    "Baseline",
    "Evaluation",
    "LearnResult",
    "Problem",
    "Scenario",
    "build_problem",
    "build_robot",
    "builtin_scenario",
    "builtin_scenario_text",
    "learn",
    "load_scenario",
    "load_scenario_file",
    "parse_scenario",
    "scenario_names",
    "ttc_baseline",
]
