"""Bad input gets a typed error that names the culprit, and nothing is silently clipped."""

import math

import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    EventError,
    InvalidDataError,
    InvalidParameterError,
    ModelFileError,
    ProductUnit,
    ShapeError,
    StructureError,
    SumUnit,
    Symbolic,
    UniformLeaf,
    VariableError,
    load,
    union,
)
from torch_causal_pc.queries.conditioning import ZeroProbabilityError

from .circuits import ARM, X, Y, two_leaf_tree


def test_non_increasing_edges_named():
    from torch_causal_pc import IntervalLeaf

    with pytest.raises(InvalidParameterError, match=r"'x'.*edges\[1\]"):
        IntervalLeaf(X, [0, 1, 1], [0.5, 0.5])


@pytest.mark.parametrize(
    "probs, message",
    [
        ([-0.1, 1.1], "negative"),
        ([0, 0], "all zero"),
        ([0.5], "2 entries"),
        ([math.inf, 1.0], "finite"),
        ([math.nan, 1.0], "finite"),
        ((1e308, 1e308), "finite"),  # a sum that overflows: not normalisable
    ],
)
def test_bad_weights(probs, message):
    with pytest.raises(InvalidParameterError, match=message):
        CategoricalLeaf(ARM, probs)
    with pytest.raises(InvalidParameterError, match=message):
        CategoricalLeaf(ARM, torch.tensor(probs, dtype=torch.float64))


@pytest.mark.parametrize("weights", [[1, 3], (0.25, 0.75), [True, 3], [torch.tensor(1.0), 3.0]])
def test_weights_of_plain_numbers_and_tensors_normalise_alike(weights):
    expected = torch.tensor([0.25, 0.75], dtype=torch.float64)
    assert torch.equal(CategoricalLeaf(ARM, weights).probs, expected)


def test_nan_parameters():
    with pytest.raises(InvalidParameterError, match="finite"):
        UniformLeaf(X, 0, math.nan)


def test_smoothness_and_decomposability_name_the_child():
    with pytest.raises(StructureError, match="child 1 differs from child 0 in variables \\['x', 'y'\\]"):
        SumUnit([UniformLeaf(X, 0, 1), UniformLeaf(Y, 0, 1)], [0.5, 0.5])
    with pytest.raises(StructureError, match="children 0 and 1 share 'x'"):
        ProductUnit([UniformLeaf(X, 0, 1), UniformLeaf(X, 1, 2)])


def test_leaf_variable_kinds():
    with pytest.raises(VariableError):
        CategoricalLeaf(X, [1.0])
    with pytest.raises(VariableError):
        UniformLeaf(ARM, 0, 1)
    with pytest.raises(VariableError, match="duplicate"):
        Symbolic("s", ["a", "a"])


def test_data_errors_name_row_and_variable():
    tree = two_leaf_tree()
    with pytest.raises(ShapeError, match=r"\[B, 3\]"):
        tree.log_likelihood(torch.zeros(4, 2))
    rows = torch.zeros(4, 3, dtype=torch.float64)
    rows[2, 1] = math.nan
    with pytest.raises(InvalidDataError, match="row 2, variable 'y'"):
        tree.log_likelihood(rows)
    rows[2, 1], rows[3, 2] = 0.0, 2.0
    with pytest.raises(VariableError, match="row 3.*'arm'"):
        tree.log_likelihood(rows)
    with pytest.raises(ShapeError, match="bool"):
        tree.log_likelihood(torch.zeros(1, 3), mask=torch.zeros(3))


def test_huge_finite_values_are_valid_data():
    # their sum overflows to inf, which the quick validity test must not take for a non-finite entry
    rows = torch.tensor([[1e308, 1e308, 0.0], [0.25, -1e308, 1.0]], dtype=torch.float64)
    got = two_leaf_tree().log_likelihood(rows)
    assert torch.isinf(got[0]) and torch.isinf(got[1])  # outside the support, but no error
    with pytest.raises(VariableError, match="row 1.*'arm'"):
        two_leaf_tree().log_likelihood(torch.tensor([[1e308, 1e308, 0.0], [0.2, 0.5, 0.5]], dtype=torch.float64))


def test_nan_is_fine_where_masked():
    tree = two_leaf_tree()
    rows = torch.tensor([[0.25, math.nan, 0.0]], dtype=torch.float64)
    got = tree.log_likelihood(rows, mask=torch.tensor([False, True, False])).exp()
    assert float(got) == pytest.approx(0.4 * 0.6 * 0.2)


def test_event_errors():
    tree = two_leaf_tree()
    with pytest.raises(EventError, match="'x': empty interval"):
        tree.probability({X: (1.0, 0.5)})
    with pytest.raises(EventError, match="value set of 'arm' is empty"):
        tree.probability({ARM: set()})
    with pytest.raises(VariableError, match="'up' is not a value of 'arm'"):
        tree.probability({ARM: {"up"}})
    with pytest.raises(VariableError, match="unknown variable 'z'"):
        tree.probability({"z": (0, 1)})
    with pytest.raises(EventError, match="overlap"):
        tree.probability(union({X: (0, 1)}, {X: (0.5, 2)}))
    with pytest.raises(EventError, match="point"):
        tree.probability({X: 0.3})
    with pytest.raises(ZeroProbabilityError):
        tree.conditional({X: (5, 6)})


def test_foreign_and_corrupt_files(tmp_path):
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign))
    with pytest.raises(ModelFileError, match="not a torch-causal-pc model"):
        load(foreign)
    path = tmp_path / "model.safetensors"
    two_leaf_tree().save(path)
    data = bytearray(path.read_bytes())
    path.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(ModelFileError, match=str(path.name)):
        load(path)
    with pytest.raises(ModelFileError):
        load(tmp_path / "missing.safetensors")


def test_tampered_parameters_fail_the_constructors(tmp_path):
    from safetensors.torch import load_file, save_file

    path = tmp_path / "model.safetensors"
    two_leaf_tree().save(path)
    tensors = load_file(str(path))
    from safetensors import safe_open

    with safe_open(str(path), "pt") as handle:
        metadata = handle.metadata()
    key = next(k for k in tensors if k.endswith(".edges"))
    tensors[key] = tensors[key].flip(0)
    save_file(tensors, str(path), metadata=metadata)
    with pytest.raises(ModelFileError, match="increase strictly"):
        load(path)


def test_sample_count_must_be_an_int():
    with pytest.raises(ValueError):
        two_leaf_tree().sample(-1)
    assert Continuous("a") == Continuous("a")
