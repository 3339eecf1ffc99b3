"""Scenario overrides: dotted keys (``priorities.n_rbf``, ``controller.form``, ``tasks.ee.gain``) set to new values,
validated exactly as the scenario file is.

A key names a field of the scenario: a top-level key (``seed``, ``n_steps``, ``q0``), a key of a table
(``priorities.n_rbf``, ``optimizer.max_evals``), or a key of one task or constraint (``tasks.NAME.gain`` or
``tasks.INDEX.gain``, ``constraints.INDEX.radius``). Setting a key replaces its value; a table key
(``controller``) replaces the whole table. A key that the scenario has not got is refused with the closest valid
key; the changed scenario is validated again as a whole, so a value the file would refuse is refused here too.

``softprio run --set KEY=VALUE`` and the ``[grid]`` of a sweep use these; a value on the command line is read as a
TOML value (``8``, ``0.5``, ``"exact"``, ``[0, 0.7]``, ``true``), and a bare word (``thesis``) as a string.
"""

from __future__ import annotations

import difflib
import tomllib
from collections.abc import Iterator, Mapping
from typing import Any

from pydantic import BaseModel

from softprio.errors import ConfigError
from softprio.scenarios.schema import Scenario, parse_scenario
from softprio.seeding import check_seed

#: Fields that are not scenario keys (where the file was read from).
_NOT_KEYS = frozenset({"base_dir"})


def _walk(model: BaseModel, prefix: str) -> Iterator[str]:
    for name in type(model).model_fields:
        if name in _NOT_KEYS:
            continue
        key = f"{prefix}{name}"
        yield key
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            yield from _walk(value, f"{key}.")
        elif isinstance(value, list) and value and all(isinstance(v, BaseModel) for v in value):
            for i, item in enumerate(value):
                yield f"{key}.{i}"
                yield from _walk(item, f"{key}.{i}.")
                item_name = getattr(item, "name", None)
                if name == "tasks" and isinstance(item_name, str) and not item_name.isdigit():
                    yield f"{key}.{item_name}"
                    yield from _walk(item, f"{key}.{item_name}.")


def valid_keys(scenario: Scenario) -> list[str]:
    """Every dotted key ``scenario`` has, in file order (tasks by index and by name)."""
    return list(dict.fromkeys(_walk(scenario, "")))


def check_key(scenario: Scenario, key: str, where: str = "key") -> None:
    """Refuse a key ``scenario`` has not got (:class:`ConfigError` with the closest valid key)."""
    keys = valid_keys(scenario)
    if key in keys:
        return
    parent = key.rpartition(".")[0]
    if parent in keys:  # a wrong last part: the closest key beside it, else all of them
        names = [k.rpartition(".")[2] for k in keys if k.rpartition(".")[0] == parent]
        close = difflib.get_close_matches(key.rpartition(".")[2], names, n=1, cutoff=0.6)
        hint = (f"; did you mean {parent + '.' + close[0]!r}?" if close
                else f"; keys under {parent!r}: {', '.join(names)}")
    else:
        close = difflib.get_close_matches(key, keys, n=1, cutoff=0.6)
        top = ", ".join(k for k in keys if "." not in k)
        hint = f"; did you mean {close[0]!r}?" if close else f"; top-level keys: {top}"
    raise ConfigError(f"{where} {key!r} is not a key of scenario {scenario.name!r}{hint}")


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` as (key, value); the value read as a TOML value, else as a string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. priorities.n_rbf=8")
    try:
        value = tomllib.loads(f"value = {raw.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key, value


def _set(data: dict[str, Any], scenario: Scenario, key: str, value: Any) -> None:
    """Set dotted ``key`` in ``data`` (the mapping of ``scenario``); list items by index or task name."""
    parts = key.split(".")
    node: Any = data
    model: Any = scenario
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            names = [getattr(m, "name", None) for m in model]
            index = names.index(part) if part in names else int(part)
            if last:
                node[index] = value
                return
            node, model = node[index], model[index]
            continue
        if last:
            node[part] = value
            return
        model = getattr(model, part)
        if part not in node:
            node[part] = {}
        node = node[part]


def apply_overrides(scenario: Scenario, overrides: Mapping[str, Any], source: str | None = None) -> Scenario:
    """``scenario`` with every ``key: value`` of ``overrides`` set, validated again as a whole.

    Keys are checked first (:func:`check_key`); an invalid value raises the scenario file's own
    :class:`ConfigError`, naming the field, with ``source`` (default: the scenario's name and the overrides) as
    where it came from.
    """
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario must be a Scenario (see softprio.scenarios.parse_scenario), got {scenario!r}")
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"overrides must map dotted keys to values, e.g. {{'priorities.n_rbf': 8}}, got "
                          f"{overrides!r}")
    if not overrides:
        return scenario
    for key in overrides:
        if not isinstance(key, str):
            raise ConfigError(f"override keys are dotted names such as 'priorities.n_rbf', got {key!r}")
        check_key(scenario, key)
    data = scenario.model_dump(exclude_unset=True)
    for key, value in overrides.items():
        _set(data, scenario, key, value)
    where = source or f"{scenario.name!r} with {describe_overrides(overrides)}"
    return parse_scenario(data, source=where, base_dir=scenario.base_dir)


def with_seed(scenario: Scenario, seed: int | None) -> Scenario:
    """``scenario`` with the learner's seed (the optimiser's and the bound's starts) replaced by ``seed``; unchanged
    for None. The teaching (teacher, GMR, k-means) keeps its seed (``teaching_seed``, else the scenario's own
    ``seed``), so the taught references, the feature points and the TTC baseline stay those of the file: what
    ``--seed`` and a sweep's seeds vary is the learning alone."""
    if seed is None:
        return scenario
    changes: dict[str, Any] = {"seed": check_seed(seed, "seed", ConfigError)}
    if scenario.teaching_seed is None:
        changes["teaching_seed"] = scenario.seed
    return apply_overrides(scenario, changes)


def describe_overrides(overrides: Mapping[str, Any]) -> str:
    """``"priorities.n_rbf=8, controller.form='thesis'"``; ``"no overrides"`` for none."""
    if not overrides:
        return "no overrides"
    return ", ".join(f"{k}={v!r}" for k, v in overrides.items())


#: The thesis's search space: the priorities alone, at one resolution, every task at its own gain, no fallback.
THESIS_SPACE: dict[str, Any] = {"learning.gains": False, "learning.refine": 0, "learning.strict_fallback": False}
#: The thesis's setting: its search space, searched by its (restarted) (1+1)-CMA-ES.
THESIS_SETTING: dict[str, Any] = {**THESIS_SPACE, "optimizer.method": "restarts", "optimizer.constants": "paper",
                                  "optimizer.restart": "starts"}


def thesis_setting(scenario: Scenario) -> Scenario:
    """``scenario`` as the thesis learns it (:data:`THESIS_SETTING`): only the priorities (the profile of the file,
    ``n_rbf = 5`` for the built-ins, no refinement), every task at its own gain, no fallback to a strict
    hierarchy, and the (1+1)-CMA-ES with the papers' constants restarted from the next start when a run stops early
    (``optimizer.method = "restarts"``, ``optimizer.constants = "paper"``, ``optimizer.restart = "starts"``); and
    the controller's levels damped as its top (``controller.projected_damping`` unset: λ_p = λ), the controller the
    thesis's results were first reproduced with."""
    out = apply_overrides(scenario, THESIS_SETTING, source=f"{scenario.name!r} in the thesis's setting")
    if out.controller.projected_damping is None:
        return out
    return out.model_copy(update={"controller": out.controller.model_copy(update={"projected_damping": None})})


def thesis_space(scenario: Scenario) -> Scenario:
    """``scenario`` on the thesis's search space (:data:`THESIS_SPACE`), searched by its own ``optimizer.method``:
    what ``softprio bench learn`` compares the optimisers on."""
    return apply_overrides(scenario, THESIS_SPACE, source=f"{scenario.name!r} on the thesis's search space")
