"""robot's import structure, read from the source with ``ast``: the layers (errors and registry < model <
geometry < worlds < tester < experiment < the command line) import downwards only, the module-level imports
form no cycle, every import inside a function says why on its line (``# lazy: <reason>``), and importing
robot compiles no kernel."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "robot"
LAYERS = {  # module name prefix -> layer; a module may import its own layer and those below
    "robot": 0,
    "robot.errors": 0,
    "robot.registry": 0,
    "robot.model": 1,
    "robot.geometry": 2,
    "robot.worlds": 3,
    "robot.tester": 4,
    "robot.experiment": 5,
    "robot.__main__": 6,
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def layer(module: str) -> int:
    prefix = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[prefix]


class Imports(ast.NodeVisitor):
    """The robot modules a module imports, each with its line and whether it sits inside a function."""

    def __init__(self, module: str):
        self.module, self.found, self.depth = module, [], 0

    def _function(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_Import(self, node):
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node):
        assert node.level == 0, f"{self.module}:{node.lineno}: relative import"
        for alias in node.names:
            self._add(f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in MODULES else node.module, node)

    def _add(self, target: str, node):
        if target == "robot" or target.startswith("robot."):
            assert target in MODULES, f"{self.module}:{node.lineno}: imports unknown module {target}"
            self.found.append((target, node.lineno, node.end_lineno, self.depth > 0))


def imports(module: str) -> list[tuple[str, int, int, bool]]:
    visitor = Imports(module)
    visitor.visit(ast.parse(MODULES[module].read_text()))
    return visitor.found


def top_level_graph() -> dict[str, set[str]]:
    return {m: {t for t, _, _, lazy in imports(m) if not lazy} for m in MODULES}


def test_the_layers_are_folders_and_every_module_has_one():
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()} == {
        "model", "geometry", "worlds", "tester", "experiment"
    }
    for module in MODULES:
        layer(module)  # every module falls under a known layer


def test_package_inits_import_nothing():
    """So importing a module runs no code of its packages but their docstrings (no hidden edges)."""
    for module, path in MODULES.items():
        if path.name == "__init__.py":
            tree = ast.parse(path.read_text())
            assert not [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))], module


def test_imports_point_down_the_layers():
    for module in MODULES:
        for target, line, _, _ in imports(module):
            assert layer(target) <= layer(module), f"{module}:{line} imports {target}, a higher layer"


def test_model_and_geometry_never_import_the_tester_or_the_experiment():
    for module in MODULES:
        if layer(module) <= LAYERS["robot.geometry"]:
            targets = {target for target, *_ in imports(module)}
            assert not {t for t in targets if t.startswith(("robot.tester", "robot.experiment"))}, module


def test_module_level_imports_form_no_cycle():
    graph, done, path = top_level_graph(), set(), []

    def visit(module):
        if module in path:
            cycle = path[path.index(module):] + [module]
            pytest.fail("import cycle: " + " -> ".join(cycle))
        if module in done:
            return
        path.append(module)
        for target in sorted(graph[module]):
            visit(target)
        path.pop()
        done.add(module)

    for module in sorted(graph):
        visit(module)


def test_every_import_inside_a_function_says_why_it_is_lazy():
    """Any import (of robot or not) inside a function carries ``# lazy: <reason>`` on its line."""
    for module, path in MODULES.items():
        lines = path.read_text().splitlines()
        tree = ast.parse(path.read_text())
        for function in [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]:
            for node in ast.walk(function):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    text = " ".join(lines[node.lineno - 1 : node.end_lineno])
                    reason = text.partition("# lazy:")[2].strip()
                    assert reason, f"{module}:{node.lineno}: function-local import without '# lazy: <reason>'"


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
