"""The import graph of a package, read from its source with ``ast`` (nothing is imported), for the layering tests.

Module-level imports are edges (those under ``if TYPE_CHECKING:`` are annotations only and are not); imports
inside functions are lazy edges, which must say why on their line (``# lazy: <reason>``).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class ImportGraph:
    """``edges[module]``: the package's modules it imports at module level; ``lazy``: function-local imports as
    ``(module, line number, source text of the statement)``."""

    package: str
    edges: dict[str, set[str]] = field(default_factory=dict)
    lazy: list[tuple[str, int, str]] = field(default_factory=list)

    def cycle(self) -> list[str] | None:
        """One import cycle among the module-level edges, or None."""
        state: dict[str, int] = {}  # 1 on the stack, 2 done
        path: list[str] = []

        def visit(module: str) -> list[str] | None:
            state[module] = 1
            path.append(module)
            for target in sorted(self.edges.get(module, ())):
                if state.get(target) == 1:
                    return path[path.index(target):] + [target]
                if target not in state and (found := visit(target)):
                    return found
            path.pop()
            state[module] = 2
            return None

        for module in sorted(self.edges):
            if module not in state and (found := visit(module)):
                return found
        return None


def _module_name(path: Path, package_dir: Path, package: str) -> str:
    parts = list(path.relative_to(package_dir).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([package, *parts])


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def import_graph(package: str) -> ImportGraph:
    """The import graph of ``package`` (a folder of the repository root)."""
    package_dir = ROOT / package
    modules = {_module_name(p, package_dir, package): p for p in package_dir.rglob("*.py")}
    graph = ImportGraph(package)
    for name, path in modules.items():
        _read_module(graph, name, path, set(modules))
    return graph


def _read_module(graph: ImportGraph, name: str, path: Path, modules: set[str]) -> None:
    source = path.read_text()
    lines = source.splitlines()
    anchor = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    graph.edges[name] = set()

    def targets(node: ast.Import | ast.ImportFrom) -> set[str]:
        if isinstance(node, ast.Import):
            found = {alias.name for alias in node.names}
        else:
            base = node.module or ""
            if node.level:
                parent = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(parent + ([base] if base else []))
            found = {f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names}
        return {t for t in found if t in modules and t != name}

    def walk(body: list[ast.stmt], top: bool) -> None:
        for node in body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                if top:
                    graph.edges[name] |= targets(node)
                else:
                    graph.lazy.append((name, node.lineno, " ".join(lines[node.lineno - 1 : node.end_lineno])))
            elif isinstance(node, ast.If) and top and _is_type_checking(node):
                continue
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                walk(node.body, False)
            elif isinstance(node, ast.ClassDef):
                walk(node.body, top)
            else:
                for part in ("body", "orelse", "finalbody"):
                    walk([n for n in getattr(node, part, []) if isinstance(n, ast.stmt)], top)
                for handler in getattr(node, "handlers", []):
                    walk(handler.body, top)

    walk(ast.parse(source).body, True)


def layer_violations(graph: ImportGraph, layers: list[list[str]]) -> list[str]:
    """Module-level imports from a lower layer to a higher one. ``layers`` lists, bottom first, the module
    prefixes (relative to the package) of each layer; every module must fall in one."""
    def layer_of(module: str) -> int:
        relative = module[len(graph.package) + 1:] if module != graph.package else ""
        for index, prefixes in enumerate(layers):
            if any(relative == p or relative.startswith(p + ".") for p in prefixes):
                return index
        raise AssertionError(f"module {module} is in no layer of the test's list")

    return [f"{source} (layer {layer_of(source)}) imports {target} (layer {layer_of(target)})"
            for source, targets in sorted(graph.edges.items()) for target in sorted(targets)
            if layer_of(target) > layer_of(source)]
