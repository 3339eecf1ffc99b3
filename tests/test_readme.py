"""The README's Python example runs as printed."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs(tmp_path: Path) -> None:
    example = README.read_text(encoding="utf-8").split("## A short example", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", example, re.S)
    assert blocks, "the README shows a Python example"
    script = tmp_path / "example.py"
    script.write_text(blocks[0], encoding="utf-8")
    runpy.run_path(str(script))


def test_readme_opens_with_the_two_commands() -> None:
    text = README.read_text(encoding="utf-8")
    first_block = re.findall(r"```bash\n(.*?)```", text, re.S)[0]
    commands = [line for line in first_block.splitlines() if line and not line.startswith("#")]
    assert len(commands) == 2
    assert "softprio reproduce" in commands[0] and "pip install ." in commands[0]
    assert "'.[test,bench,sim]'" in commands[1] and "pytest" in commands[1]


def test_ci_installs_what_the_readme_says() -> None:
    ci = (README.parent / ".ci" / "run").read_text(encoding="utf-8")
    assert "pip\" install -q '.[test,bench,sim]'" in ci
    assert "-m pytest" in ci and "softprio\" reproduce" in ci
