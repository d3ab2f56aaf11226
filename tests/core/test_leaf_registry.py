"""The leaf contract (leaf_contract.py) over every registered leaf kind, and the registry's own rules."""

from __future__ import annotations

import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    DiracLeaf,
    IntervalLeaf,
    Leaf,
    StructureError,
    Symbolic,
    UniformLeaf,
    leaf_kinds,
    register_leaf,
)
from torch_causal_pc.compiled.forms import Cells
from torch_causal_pc.units import registered_leaf

from .leaf_contract import check_leaf_contract

X = Continuous("x")
COLOUR = Symbolic("colour", ["red", "green", "blue"])

# examples of every registered kind (a new kind must add its own here: test_every_kind_has_examples)
EXAMPLES = {
    "IntervalLeaf": [
        lambda: IntervalLeaf(X, [-1.0, -0.25, 0.0, 2.0], [0.2, 0.0, 0.8]),  # a cell of zero mass inside
        lambda: IntervalLeaf(X, torch.tensor([0.0, 1e-3, 1.0], dtype=torch.float32), [1.0, 3.0]),
        lambda: IntervalLeaf.batch(X, torch.tensor([[0.0, 1.0, 2.0], [5.0, 6.0, 8.0]]),
                                   torch.tensor([[1.0, 1.0], [2.0, 0.0]]))[1],
    ],
    "UniformLeaf": [lambda: UniformLeaf(X, 3.0, 4.5), lambda: UniformLeaf(X, -1e-3, 0.0)],
    "CategoricalLeaf": [
        lambda: CategoricalLeaf(COLOUR, [0.5, 0.0, 0.5]),
        lambda: CategoricalLeaf.batch(COLOUR, torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 1.0]]))[1],
    ],
    "DiracLeaf": [lambda: DiracLeaf(X, 0.3), lambda: DiracLeaf(X, -1e6)],
}


def test_every_kind_has_examples():
    assert set(leaf_kinds()) == set(EXAMPLES)


@pytest.mark.parametrize("kind, example", [(k, e) for k, examples in EXAMPLES.items() for e in examples])
def test_leaf_contract(kind, example, tmp_path):
    leaf = example()
    assert leaf.kind == kind
    check_leaf_contract(leaf, tmp_path)


def test_registration_needs_the_contract():
    class NoForm(Leaf):
        def log_density_1d(self, values):
            return torch.zeros_like(values)

    with pytest.raises(StructureError, match="lowered"):
        register_leaf(NoForm)
    with pytest.raises(StructureError, match="not a Leaf"):
        register_leaf(int)
    assert "NoForm" not in leaf_kinds()


def test_a_name_is_registered_once():
    class Impostor(IntervalLeaf):
        pass

    with pytest.raises(StructureError, match="taken by IntervalLeaf"):
        register_leaf(Impostor, name="IntervalLeaf")
    assert leaf_kinds()["IntervalLeaf"] is IntervalLeaf


def test_an_unregistered_subclass_is_saved_as_its_ancestor(tmp_path):
    from torch_causal_pc import ProductUnit, SumUnit, load

    class Narrow(IntervalLeaf):  # adds a method only
        def width(self) -> float:
            return float(self.edges[-1] - self.edges[0])

    leaf = Narrow(X, [0.0, 0.5, 2.0], [0.5, 0.5])
    assert leaf.kind == "IntervalLeaf"
    SumUnit([ProductUnit([leaf])], [1.0]).save(tmp_path / "narrow.safetensors")
    loaded = load(tmp_path / "narrow.safetensors").children_units[0].children_units[0]
    assert type(loaded) is IntervalLeaf and torch.equal(loaded.edges, leaf.edges)


def test_a_uniform_leaf_file_with_more_cells_is_refused(tmp_path):
    from torch_causal_pc import ModelFileError, ProductUnit, SumUnit, load

    from .test_bad_input import _tamper

    path = tmp_path / "uniform.safetensors"
    SumUnit([ProductUnit([UniformLeaf(X, 0.0, 1.0)])], [1.0]).save(path)

    def three_edges(tensors):  # node 0 is the leaf
        tensors["n0.edges"], tensors["n0.probs"] = torch.tensor([0.0, 0.5, 1.0]), torch.tensor([0.5, 0.5])

    _tamper(path, edit_tensors=three_edges)
    with pytest.raises(ModelFileError, match=r"UniformLeaf.*'x' stores edges \[2\] and probs \[1\]"):
        load(path)


def test_registered_leaf_is_undone():
    class Shifted(IntervalLeaf):
        def lowered(self) -> Cells:
            return Cells(self.edges, self.probs)

    with registered_leaf(Shifted):
        assert leaf_kinds()["Shifted"] is Shifted and Shifted.kind == "Shifted"
    assert "Shifted" not in leaf_kinds() and Shifted.kind == "IntervalLeaf"
