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
    "confounded_scm.py": "primary cause",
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
