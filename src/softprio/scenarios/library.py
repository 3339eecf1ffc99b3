"""The built-in scenarios, shipped as TOML files in ``softprio/scenarios/builtin``: the thesis's chapter 3 on the
KUKA and the NAO, and two on the Panda (loaded from its URDF). They are the templates to copy: ``softprio show NAME``
prints one."""

from __future__ import annotations

import difflib
from importlib import resources
from pathlib import Path

from softprio.errors import ConfigError
from softprio.scenarios.schema import Scenario, load_scenario_file

#: Built-in scenario names in the thesis's order of results.
BUILTIN_SCENARIOS: tuple[str, ...] = (
    "kuka-ttc-elbow",
    "kuka-ttc-ee",
    "kuka-balanced-elbow-teach",
    "kuka-balanced-ee-teach",
    "kuka-constrained-elbow",
    "kuka-constrained-ee",
    "nao-ttc-left",
    "nao-ttc-right",
    "nao-balanced",
    "nao-tolerance-left",
    "nao-tolerance-right",
    "panda-balanced",
    "panda-constrained-ee",
)


def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    return list(BUILTIN_SCENARIOS)


def builtin_scenario_path(name: str) -> Path:
    if name not in BUILTIN_SCENARIOS:
        close = difflib.get_close_matches(name, BUILTIN_SCENARIOS, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown scenario {name!r}: not a built-in name nor a .toml file{hint} "
                          f"(see 'softprio list')")
    return Path(str(resources.files("softprio.scenarios").joinpath("builtin", f"{name}.toml")))


def builtin_scenario_text(name: str) -> str:
    """The TOML text of a built-in scenario (to copy and edit)."""
    return builtin_scenario_path(name).read_text(encoding="utf-8")


def builtin_scenario(name: str) -> Scenario:
    """A built-in scenario by name."""
    return load_scenario_file(builtin_scenario_path(name))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario name, or the path of a scenario TOML file."""
    s = str(name_or_path)
    if s.endswith(".toml") or Path(s).is_file():
        return load_scenario_file(s)
    return builtin_scenario(s)
