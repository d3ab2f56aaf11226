"""robot's import structure, read from the source with ``ast``: the layers (errors and registry < model <
geometry < worlds < tester < experiment < the command line) import downwards only, the module-level imports
form no cycle, every import inside a function says why on its line (``# lazy: <reason>``), and importing
robot compiles no kernel."""

from __future__ import annotations

import ast
import os
import subprocess
import sys

from tests.import_graph import ROOT, import_graph, layer_violations

PACKAGE = ROOT / "robot"
# bottom first: a module may import its own layer and those below
LAYERS = [["", "errors", "registry"], ["model"], ["geometry"], ["worlds"], ["tester"], ["experiment"], ["__main__"]]
GRAPH = import_graph("robot")


def test_the_layers_are_folders():
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()} == {
        "model", "geometry", "worlds", "tester", "experiment"
    }


def test_package_inits_import_nothing():
    """So importing a module runs no code of its packages but their docstrings (no hidden edges)."""
    for path in PACKAGE.rglob("__init__.py"):
        tree = ast.parse(path.read_text())
        assert not [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))], path


def test_imports_point_down_the_layers():
    assert layer_violations(GRAPH, LAYERS) == []


def test_module_level_imports_form_no_cycle():
    assert GRAPH.cycle() is None


def test_every_import_inside_a_function_says_why_it_is_lazy():
    """Any import (of robot or not) inside a function carries ``# lazy: <reason>`` on its line."""
    unexplained = [f"{m}:{line}" for m, line, text in GRAPH.lazy if not text.partition("# lazy:")[2].strip()]
    assert unexplained == []


def _python(code: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's robot
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=environment, capture_output=True, text=True,
                          timeout=300)


def test_import_robot_loads_no_numba():
    done = _python("import sys, robot; print(robot.__file__, 'numba' in sys.modules)")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(PACKAGE / "__init__.py"), "False"]


def test_importing_every_robot_module_compiles_no_kernel():
    """The compiled kernels (IK, serial kinematics) are compiled, or loaded from numba's cache, on their first
    call only: importing all of robot leaves every dispatcher without a signature."""
    code = """
import importlib, pkgutil, robot
from numba.core.dispatcher import Dispatcher
modules = [importlib.import_module(i.name) for i in pkgutil.walk_packages(robot.__path__, "robot.")]
kernels = {f"{m.__name__}.{n}": v for m in modules for n, v in vars(m).items() if isinstance(v, Dispatcher)}
compiled = [name for name, kernel in kernels.items() if kernel.signatures]
print(len(kernels), compiled)
"""
    done = _python(code)
    assert done.returncode == 0, done.stderr
    count, compiled = done.stdout.split(maxsplit=1)
    assert int(count) >= 5 and compiled.strip() == "[]", done.stdout


def test_the_graph_is_read():
    assert {"robot.geometry.boxes", "robot.model.kinematics"} <= GRAPH.edges["robot.geometry.collision"]
