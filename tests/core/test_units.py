"""Units behave as nn.Modules: state_dict, dtype moves, and a compiled form that follows the buffers."""

import json
import math

import pytest
import torch

from torch_causal_pc import LeafTable, UniformLeaf, load

from .circuits import X, two_leaf_tree

ROWS = torch.tensor([[0.25, 1.0, 0], [1.75, 0.5, 1]], dtype=torch.float64)


def test_state_dict_round_trip():
    a, b = two_leaf_tree(), two_leaf_tree()
    with torch.no_grad():
        a.weights.copy_(torch.tensor([0.9, 0.1], dtype=torch.float64))
    b.load_state_dict(a.state_dict())
    assert torch.allclose(a.log_likelihood(ROWS), b.log_likelihood(ROWS))


def test_compiled_form_follows_in_place_and_assigned_buffers():
    tree = two_leaf_tree()
    before = tree.log_likelihood(ROWS)
    with torch.no_grad():
        tree.weights.copy_(torch.tensor([0.5, 0.5], dtype=torch.float64))
    after = tree.log_likelihood(ROWS)
    assert not torch.allclose(before, after)
    assert torch.allclose(after, tree(ROWS))
    tree.weights = torch.tensor([0.4, 0.6], dtype=torch.float64)
    assert torch.allclose(tree.log_likelihood(ROWS), before)


def test_dtype_moves():
    tree = two_leaf_tree().to(torch.float32)
    assert tree.table.dtype == torch.float32
    assert torch.allclose(tree.log_likelihood(ROWS).double(), two_leaf_tree().log_likelihood(ROWS), atol=1e-5)
    conditioned, p = tree.conditional({X: (0.25, 1.25)})  # the compiled truncation keeps the table's dtype
    assert conditioned.dtype == p.dtype == torch.float32
    batch, probability = tree.conditional_batch([{X: (0.25, 1.25)}, {X: (0.0, 0.5)}])
    assert probability.dtype == batch[1].dtype == torch.float32


def test_save_load_exact_for_units_and_tables(tmp_path):
    tree = two_leaf_tree()
    tree.save(tmp_path / "tree.safetensors")
    loaded = load(tmp_path / "tree.safetensors")
    assert torch.equal(loaded.log_likelihood(ROWS), tree.log_likelihood(ROWS))
    cond, _ = tree.conditional({X: (0.25, 1.25)})
    cond.save(tmp_path / "cond.safetensors")
    table = load(tmp_path / "cond.safetensors")
    assert isinstance(table, LeafTable)
    assert torch.equal(table.log_likelihood(ROWS), cond.log_likelihood(ROWS))
    assert table.mode().boxes() == cond.mode().boxes()
    assert table.routing is not None  # the routing tree is saved too: point queries stay routed
    assert torch.equal(table.routing.lookup(ROWS), cond.routing.lookup(ROWS))


def test_corrupt_routing_arrays_are_refused(tmp_path):
    from safetensors.torch import load_file, save_file

    from torch_causal_pc import ModelFileError

    cond, _ = two_leaf_tree().conditional({X: (0.25, 1.25)})
    cond.save(tmp_path / "cond.safetensors")
    tensors = load_file(str(tmp_path / "cond.safetensors"))
    with open(tmp_path / "cond.safetensors", "rb") as handle:
        metadata = json.loads(handle.read(int.from_bytes(handle.read(8), "little")))["__metadata__"]
    tensors["routing.child"] = tensors["routing.child"] + 99  # points outside the tree
    save_file(tensors, str(tmp_path / "bad.safetensors"), metadata=metadata)
    with pytest.raises(ModelFileError, match="routing"):
        load(tmp_path / "bad.safetensors")


def test_shared_units_stay_shared(tmp_path):
    from torch_causal_pc import CategoricalLeaf, ProductUnit, SumUnit, UniformLeaf

    from .circuits import ARM

    shared = CategoricalLeaf(ARM, [0.3, 0.7])
    dag = SumUnit([ProductUnit([UniformLeaf(X, 0, 1), shared]), ProductUnit([UniformLeaf(X, 1, 2), shared])], [1, 1])
    dag.save(tmp_path / "dag.safetensors")
    loaded = load(tmp_path / "dag.safetensors")
    a, b = (p.children_units[1] for p in loaded.children_units)
    assert a is b


def test_units_start_with_nn_modules_state_in_containers_of_their_own():
    from torch import nn

    first, second = UniformLeaf(X, 0, 1), UniformLeaf(X, 0, 2)
    fresh = nn.Module().__dict__
    for name, value in fresh.items():
        assert type(getattr(first, name)) is type(value)
        if isinstance(value, (dict, set)):
            assert getattr(first, name) is not getattr(second, name)
    assert set(first._buffers) == {"edges", "probs"} and set(second._buffers) == {"edges", "probs"}
    first.register_forward_hook(lambda *args: None)
    assert not second._forward_hooks


def test_batch_built_leaves_share_version_counters_and_still_invalidate_on_edits():
    from torch_causal_pc import Continuous, IntervalLeaf, ProductUnit, SumUnit

    x = Continuous("x")
    leaves = IntervalLeaf.batch(x, torch.tensor([[0.0, 1.0, 2.0], [2.0, 3.0, 4.0]], dtype=torch.float64),
                                torch.tensor([[1.0, 1.0], [1.0, 3.0]], dtype=torch.float64))
    circuit = SumUnit([ProductUnit([leaf]) for leaf in leaves], [0.5, 0.5])
    rows = torch.tensor([[0.5], [3.5]], dtype=torch.float64)
    before = circuit.log_likelihood(rows)
    assert len(circuit.evaluator().source_buffers) < 5  # two leaves' four buffers: two shared bases
    leaves[1].probs.copy_(torch.tensor([0.5, 0.5], dtype=torch.float64))  # an in-place edit through a view
    after = circuit.log_likelihood(rows)
    assert after[0] == before[0]
    assert float(after[1]) == pytest.approx(math.log(0.5 * 0.5))  # mass 3/6 on [3, 4) now: density 0.5
    leaves[0].edges[1] = 0.25  # cells [0, 0.25) and [0.25, 2), half the mass each
    assert float(circuit.log_likelihood(rows)[0]) == pytest.approx(math.log(0.5 * 0.5 / 1.75))
