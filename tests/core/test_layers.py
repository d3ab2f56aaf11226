"""The engine's modules import downwards: no import cycle, no module-level import of a higher layer, every
function-local import says why it is lazy, and ``import torch_causal_pc`` loads no compiled kernel."""

from __future__ import annotations

import subprocess
import sys

from tests.import_graph import import_graph, layer_violations

# bottom first; see docs/architecture.md
LAYERS = [
    ["errors"],
    ["core"],
    ["compiled"],
    ["accel"],
    ["queries"],
    ["circuit"],
    ["table"],
    ["lowering"],
    ["units"],
    ["io"],
    ["learning"],
    ["causal"],
    ["", "__main__"],
]

GRAPH = import_graph("torch_causal_pc")


def test_no_import_cycle():
    assert GRAPH.cycle() is None


def test_imports_point_down_the_layers():
    assert layer_violations(GRAPH, LAYERS) == []


def test_every_lazy_import_says_why():
    unexplained = [f"{module}:{line}: {text.strip()}" for module, line, text in GRAPH.lazy if "# lazy:" not in text]
    assert unexplained == []


def test_lazy_imports_are_few_and_known():
    # the accelerators (numba, loaded at the first query or fit that needs a kernel) and Circuit.save (io sits
    # above)
    assert sorted({module for module, _, _ in GRAPH.lazy}) == [
        "torch_causal_pc.circuit", "torch_causal_pc.learning.leaf_density", "torch_causal_pc.learning.splits",
        "torch_causal_pc.table"]


def test_import_loads_no_numba():
    code = "import sys, torch_causal_pc; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_the_graph_reader_sees_edges_and_cycles():
    # the reader itself: a known edge is there, and a cycle it is given is found
    assert "torch_causal_pc.core.variables" in GRAPH.edges["torch_causal_pc.core.events"]
    GRAPH.edges["torch_causal_pc.core.variables"].add("torch_causal_pc.core.events")
    try:
        assert GRAPH.cycle() is not None
        assert layer_violations(GRAPH, LAYERS) == []  # same layer: allowed, only the cycle is wrong
    finally:
        GRAPH.edges["torch_causal_pc.core.variables"].discard("torch_causal_pc.core.events")
