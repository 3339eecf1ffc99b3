"""The package's layers, read from its source: imports go down, from orchestration to the model, never back up.

Every ``import softprio...`` counts, a function's deferred import as much as a module's own: a deferred import
still ties the two modules together, it only hides the tie from a reader of the top of the file.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

#: What describes, computes and draws a problem; it knows nothing of how runs are orchestrated.
MODEL = ("softprio.robots", "softprio.control", "softprio.rollout", "softprio.optim", "softprio.demos",
         "softprio.scenarios", "softprio.report", "softprio.tasks", "softprio.priorities")
#: What runs things, writes run folders and talks to the user.
ORCHESTRATION = ("softprio.runs", "softprio.sweep", "softprio.bench", "softprio.sim", "softprio.deploy",
                 "softprio.cli", "softprio.launch", "softprio.interrupts", "softprio.compiled")


def _modules() -> dict[str, Path]:
    out = {}
    for path in (SRC / "softprio").rglob("*.py"):
        name = ".".join(path.relative_to(SRC).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def _resolve(target: str) -> str:
    """The module an imported name lives in (``softprio.a.b.name`` → ``softprio.a.b``)."""
    while target not in MODULES and "." in target:
        target = target.rsplit(".", 1)[0]
    return target


def imports(module: str) -> set[str]:
    """The softprio modules ``module`` imports, anywhere in its body."""
    found = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("softprio") and not node.level:
            found.update(_resolve(f"{node.module}.{a.name}") for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(_resolve(a.name) for a in node.names if a.name.startswith("softprio"))
    return found - {module}


def _within(module: str, packages: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def cycles() -> list[set[str]]:
    """The strongly connected components of more than one module in the import graph (Tarjan)."""
    graph = {m: imports(m) & MODULES.keys() for m in MODULES}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(comp)

    for m in sorted(graph):
        if m not in index:
            visit(m)
    return found


def test_the_graph_is_read_from_the_source() -> None:
    """The reader sees deferred imports and resolves names to modules (else every rule below passes vacuously)."""
    assert "softprio.runs.folder" in imports("softprio.runs.run")
    assert "softprio.report.html" in imports("softprio.runs.reproduce")
    assert "softprio.robots.urdf" in imports("softprio.robots.robot")
    assert "softprio.scenarios.learn" in imports("softprio.report.figures")  # a deferred one


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, MODEL)))
def test_the_model_never_imports_the_orchestration(module: str) -> None:
    up = sorted(m for m in imports(module) if _within(m, ORCHESTRATION))
    assert not up, f"{module} imports {up}"


def test_scenarios_never_call_the_report() -> None:
    """The report reads scenarios and results; a scenario module that drew one would be a run in disguise."""
    up = {m: sorted(i for i in imports(m) if _within(i, ("softprio.report",)))
          for m in MODULES if _within(m, ("softprio.scenarios",))}
    assert not {m: i for m, i in up.items() if i}


def test_the_run_folder_has_one_owner() -> None:
    """Only softprio.runs.folder spells the run folder's own file names in code; the others take its constants."""
    spelled = []
    for module, path in MODULES.items():
        if module == "softprio.runs.folder":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and node.value in ("result.json", "trajectory.npz", "controller.npz"):
                spelled.append(f"{module}:{node.lineno}")
    assert not spelled, spelled


@pytest.mark.parametrize("package", ["softprio.robots", "softprio.scenarios", "softprio.report", "softprio.runs",
                                     "softprio.sweep.plots", "softprio.sweep.results", "softprio.optim"])
def test_no_import_cycle_runs_through(package: str) -> None:
    caught = [sorted(c) for c in cycles() if any(_within(m, (package,)) for m in c)]
    assert not caught, caught


def test_the_import_graph_has_no_cycle() -> None:
    """Not even through a deferred import: the console script imports the command line, which takes its signal
    handling from softprio.interrupts, not back from the script; the online step's dispatch sits above both
    kernels."""
    assert not [sorted(c) for c in cycles()]

