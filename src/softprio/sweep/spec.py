"""The sweep file, and the runs it stands for.

A sweep is a TOML file::

    scenarios = ["nao-balanced", "my_scenario.toml"]   # built-in names or files (relative to this file)
    seeds = [0, 1, 2, 3]                               # or "0:20" (0 to 19)
    [grid]                                             # dotted scenario keys; their cartesian product
    "priorities.n_rbf" = [3, 5, 8]
    "controller.form" = ["exact", "thesis"]
    [run]
    figures = false                                    # per-run figures and report.html (default: off)
    bound = true                                       # the lower bound, about 1.5 s a tracking run (default: on)
    retries = 2                                        # tries again of a run whose worker died (default: 2)
    max_runs = 10000                                   # the most runs a sweep may plan (checked before any work)

Every scenario × every grid setting × every seed is one run. Its seed replaces the learner's seed (the optimiser's,
the bound's starts); the teaching (teacher, k-means, GMR) keeps the scenario's own (a grid over ``teaching_seed``
varies it). Everything is checked
before anything runs: unknown keys of this file (with the closest valid one), grid keys that a scenario has not got
(with the closest valid key), and every run's scenario, validated with its overrides as the scenario file would be.

A run's id is a stable hash of the scenario's content (every key, defaults included; not the files it refers to),
its overrides, its seed and the ``[run]`` options that change what a run writes (``figures``, ``bound``): a rerun
finds its results under the same id.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError, field_validator

from softprio.errors import ConfigError
from softprio.scenarios.library import builtin_scenario, scenario_names
from softprio.scenarios.overrides import apply_overrides, check_key, describe_overrides, valid_keys, with_seed
from softprio.scenarios.schema import Scenario, _Strict, load_scenario_file, read_toml
from softprio.seeding import MAX_SEED

Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]


class RunOptions(_Strict):
    """The ``[run]`` table: what every run of the sweep writes."""

    figures: bool = False
    bound: bool = True
    retries: Annotated[int, Field(ge=0, le=100)] = 2
    max_runs: Annotated[int, Field(ge=1, le=10**7)] = 10_000


class SweepSpec(_Strict):
    """A validated sweep file (see the module docstring)."""

    scenarios: Annotated[list[Annotated[str, Field(min_length=1)]], Field(min_length=1)]
    seeds: Annotated[list[Seed], Field(min_length=1)] | str = Field(default_factory=lambda: [0])
    grid: dict[str, Annotated[list[Any], Field(min_length=1)]] = Field(default_factory=dict)
    run: RunOptions = Field(default_factory=RunOptions)

    @field_validator("seeds")
    @classmethod
    def _seed_range(cls, value: list[int] | str) -> list[int] | str:
        if isinstance(value, str):
            _seed_bounds(value)
        elif len(set(value)) != len(value):
            raise ValueError(f"seeds must be distinct, got {value}")
        return value

    @field_validator("grid")
    @classmethod
    def _distinct_values(cls, value: dict[str, list[Any]]) -> dict[str, list[Any]]:
        for key, values in value.items():
            texts = [json.dumps(v, sort_keys=True, default=str) for v in values]
            twice = next((v for v, t in zip(values, texts, strict=True) if texts.count(t) > 1), None)
            if twice is not None:
                raise ValueError(f"grid {key!r} gives the value {twice!r} more than once; each value is one setting")
        return value

    @property
    def n_seeds(self) -> int:
        """How many seeds, without expanding a range."""
        if isinstance(self.seeds, str):
            lo, hi = _seed_bounds(self.seeds)
            return hi - lo
        return len(self.seeds)

    @property
    def n_settings(self) -> int:
        """How many grid settings (the product of the grid's lengths; 1 without a grid)."""
        return math.prod(len(v) for v in self.grid.values())

    @property
    def seed_list(self) -> list[int]:
        """The seeds, a ``"START:STOP"`` range expanded (STOP excluded)."""
        return seed_range(self.seeds) if isinstance(self.seeds, str) else list(self.seeds)


def _seed_bounds(text: str) -> tuple[int, int]:
    start, sep, stop = text.partition(":")
    try:
        lo, hi = int(start), int(stop)
    except ValueError:
        lo = hi = -1
    if not sep or not 0 <= lo < hi <= MAX_SEED + 1:
        raise ValueError(f"seeds: expected a list of integers or a range 'START:STOP' with 0 <= START < STOP <= "
                         f"{MAX_SEED + 1}, got {text!r}")
    return lo, hi


def seed_range(text: str) -> list[int]:
    """``"0:20"`` as [0, 1, ..., 19]; anything else is an error naming the expected form."""
    lo, hi = _seed_bounds(text)
    return list(range(lo, hi))


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: a scenario with its overrides and seed.

    Attributes:
        run_id: the stable hash naming the run's folder (see the module docstring).
        scenario: the scenario's name.
        source: the built-in name or the file the scenario came from.
        overrides: the grid setting, dotted key → value (empty without a grid).
        seed: the run's seed.
        data: the scenario mapping with the overrides and seed applied (what a worker validates and runs).
        base_dir: the folder its relative paths start from.
    """

    run_id: str
    scenario: str
    source: str
    overrides: dict[str, Any]
    seed: int
    data: dict[str, Any] = field(repr=False)
    base_dir: str

    @property
    def setting(self) -> str:
        """The grid setting as text, ``"priorities.n_rbf=8, controller.form='thesis'"``."""
        return describe_overrides(self.overrides)

    def describe(self) -> dict[str, Any]:
        """The run's identity, as stored with its result."""
        return {"id": self.run_id, "scenario": self.scenario, "source": self.source, "overrides": self.overrides,
                "seed": self.seed}


def run_id(scenario: Scenario, overrides: dict[str, Any], seed: int, options: RunOptions) -> str:
    """The stable hash of (scenario content, overrides, seed, the options that change what a run writes): 16 hex
    digits of SHA-256 over their canonical JSON."""
    content = {
        "scenario": scenario.model_dump(mode="json"),
        "overrides": overrides,
        "seed": seed,
        "run": {"figures": options.figures, "bound": options.bound},
    }
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def _format(exc: ValidationError, source: str) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-")) or "sweep"
        msg = "missing required field" if err["type"] == "missing" else err["msg"].removeprefix("Value error, ")
        parts.append(f"{loc}: {msg}")
    return f"invalid sweep file {source}: " + "; ".join(parts)


def parse_sweep(data: dict[str, Any], source: str = "<mapping>") -> SweepSpec:
    """Validate a sweep mapping; a :class:`ConfigError` names every wrong field."""
    try:
        return SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format(exc, source)) from None


def load_sweep_file(path: str | Path) -> tuple[SweepSpec, Path]:
    """Read and validate a sweep TOML file; returns the spec and the folder its scenario paths start from."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"sweep file {str(p)!r} does not exist")
    data = read_toml(p, "sweep file")
    return parse_sweep(data, source=repr(str(p))), p.parent


def _load(entry: str, base: Path) -> tuple[Scenario, str]:
    if entry.endswith(".toml"):
        path = Path(entry) if Path(entry).is_absolute() else base / entry
        return load_scenario_file(path), str(path)
    if entry in scenario_names():
        return builtin_scenario(entry), entry
    close = difflib.get_close_matches(entry, scenario_names(), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else " (see 'softprio list')"
    raise ConfigError(f"scenarios: {entry!r} is neither a built-in scenario nor a .toml file{hint}")


def plan_runs(spec: SweepSpec, base_dir: str | Path = ".",
              seeds: dict[str, list[int]] | None = None) -> list[PlannedRun]:
    """Every run of ``spec``, scenario by scenario, setting by setting, seed by seed; all checked up front.

    ``seeds`` (scenario name → seeds) replaces the spec's seeds for the scenarios it names.
    """
    base = Path(base_dir)
    n_runs = len(spec.scenarios) * spec.n_settings * spec.n_seeds
    if seeds is None and n_runs > spec.run.max_runs:
        raise ConfigError(f"the sweep plans {n_runs:,} runs ({len(spec.scenarios)} scenarios x {spec.n_settings:,} "
                          f"grid settings x {spec.n_seeds:,} seeds), more than run.max_runs = {spec.run.max_runs:,}; "
                          "make it smaller, or raise [run] max_runs if you mean it")
    loaded = [_load(entry, base) for entry in spec.scenarios]
    names = [sc.name for sc, _ in loaded]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"scenarios: the name {twice[0]!r} is given more than once; each scenario of a sweep needs "
                          "its own name")
    keys = list(spec.grid)
    if "seed" in keys:
        raise ConfigError("grid key 'seed': give the seeds as 'seeds' (a list or 'START:STOP'), not in [grid]")
    for sc, _ in loaded:
        valid = valid_keys(sc)
        for key in keys:
            check_key(sc, key, where="grid key")
            inner = next((k for k in valid if k.startswith(key + ".")), None)
            if inner is not None:
                raise ConfigError(f"grid key {key!r} names a table of scenario {sc.name!r}; give the keys inside it, "
                                  f"e.g. {inner!r}")
    settings = [dict(zip(keys, values, strict=True)) for values in itertools.product(*spec.grid.values())]
    runs: list[PlannedRun] = []
    for sc, source in loaded:
        for setting in settings:
            where = f"{sc.name!r} with the grid setting {describe_overrides(setting)}"
            changed = apply_overrides(sc, setting, source=where)
            for seed in (seeds or {}).get(sc.name, spec.seed_list):
                seeded = with_seed(changed, seed)
                runs.append(PlannedRun(
                    run_id=run_id(sc, setting, seed, spec.run), scenario=sc.name, source=source,
                    overrides=setting, seed=seed, data=seeded.model_dump(exclude_unset=True),
                    base_dir=str(Path(sc.base_dir).resolve()),
                ))  # fmt: skip
    return runs
