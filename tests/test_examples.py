"""Every script in examples/ runs to completion and prints what its docstring promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
EXPECTED = {  # a line fragment each script must print
    "compose_circuit.py": "round trip exact: True",
    "confounded_scm.py": "named among ['z']: z",
    "test_pr2_plans.py": "500 sampled plans:",
}


def test_every_example_is_checked():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_runs(name, tmp_path):
    arguments = ["--out", str(tmp_path / "plans.png")] if name == "test_pr2_plans.py" else []
    # this checkout's packages, not whichever copy the environment has installed
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(EXAMPLES / name), *arguments], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env=environment)
    assert done.returncode == 0, done.stderr
    assert EXPECTED[name] in done.stdout
    if name == "test_pr2_plans.py":
        assert (tmp_path / "plans.png").stat().st_size > 10_000


def _blocks(text: str, heading: str) -> list[tuple[str, str]]:
    """``(language, body)`` of the fenced blocks of the README section under ``heading``."""
    section = text.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    parts = section.split("```")
    return [(part.split("\n", 1)[0].strip(), part.split("\n", 1)[1]) for part in parts[1::2]]


def test_the_readme_learning_snippet_prints_what_the_readme_shows(tmp_path):
    """The README's learning snippet runs, prints the operator report shown below it, and the value its
    comment states."""
    blocks = _blocks((ROOT / "README.md").read_text(), "Learning and causal queries")
    code = next(body for language, body in blocks if language == "python")
    shown = next(body for language, body in blocks if language == "")
    (tmp_path / "snippet.py").write_text(code)
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "snippet.py"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env=environment)
    assert done.returncode == 0, done.stderr
    assert shown.strip() in done.stdout
    stated = [line.split("# ", 1)[1].split(",")[0] for line in code.splitlines() if "round(" in line]
    assert stated and all(value in done.stdout.splitlines() for value in stated)
