"""Adding a leaf kind is one class and one registration: a toy kind, defined and registered in this file only,
runs through every query, a model file, the causal certificate and the JPT reader."""

from __future__ import annotations

import math

import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    CausalCircuit,
    Continuous,
    Leaf,
    ModelFileError,
    ProductUnit,
    SumUnit,
    Symbolic,
    jpt_leaves,
    load,
)
from torch_causal_pc.compiled.forms import Cells
from torch_causal_pc.units import registered_leaf

from .leaf_contract import check_leaf_contract


class StaircaseLeaf(Leaf):
    """Density on ``[low, high)`` rising in ``steps`` equal cells: step ``k`` holds mass ``(k + 1) / S``,
    ``S = steps (steps + 1) / 2``."""

    def __init__(self, variable: Continuous, low: float, high: float, steps: int) -> None:
        super().__init__(variable)
        self.set_buffers(bounds=torch.tensor([float(low), float(high)], dtype=torch.float64),
                         steps=torch.tensor(int(steps)))

    @classmethod
    def from_state(cls, variable, tensors):
        low, high = tensors["bounds"].tolist()
        return cls(variable, low, high, int(tensors["steps"]))

    def edges(self) -> torch.Tensor:
        low, high = self.bounds.tolist()
        return torch.linspace(low, high, int(self.steps) + 1, dtype=torch.float64)

    def log_density_1d(self, values: torch.Tensor) -> torch.Tensor:
        n, edges = int(self.steps), self.edges()
        step = torch.searchsorted(edges, values.double().contiguous(), right=True) - 1  # 0 .. n-1 inside
        density = (step + 1).double() / (n * (n + 1) / 2) / (edges[1:] - edges[:-1])[step.clamp(0, n - 1)]
        inside = (step >= 0) & (step < n)
        return torch.where(inside, density.log(), -math.inf)

    def lowered(self) -> Cells:
        probs = torch.arange(1, int(self.steps) + 1, dtype=torch.float64)
        return Cells(self.edges(), probs / probs.sum())


X = Continuous("x")
OUTCOME = Symbolic("outcome", ["fail", "pass"])


@pytest.fixture
def staircase():
    with registered_leaf(StaircaseLeaf) as kind:
        yield kind


def toy_jpt() -> SumUnit:
    """0.25 [x ~ staircase(0, 1, 2 steps)] [outcome 0.9 / 0.1] + 0.75 [x ~ staircase(1, 3, 4)] [0.2 / 0.8]."""
    left = ProductUnit([StaircaseLeaf(X, 0.0, 1.0, 2), CategoricalLeaf(OUTCOME, [0.9, 0.1])])
    right = ProductUnit([StaircaseLeaf(X, 1.0, 3.0, 4), CategoricalLeaf(OUTCOME, [0.2, 0.8])])
    return SumUnit([left, right], [0.25, 0.75])


def test_contract(staircase, tmp_path):
    check_leaf_contract(StaircaseLeaf(X, -2.0, 5.0, 3), tmp_path)


def test_end_to_end(staircase, tmp_path):
    jpt = toy_jpt()
    # closed forms: P(x < 0.5) = 0.25 * 1/3; P(pass) = 0.25 * 0.1 + 0.75 * 0.8
    assert float(jpt.probability({X: (0.0, 0.5)})[0]) == pytest.approx(0.25 / 3, abs=1e-12)
    assert float(jpt.probability({OUTCOME: {"pass"}})[0]) == pytest.approx(0.625, abs=1e-12)
    rows = torch.tensor([[0.75, 1.0], [2.9, 0.0], [3.5, 1.0]], dtype=torch.float64)
    assert torch.allclose(jpt.log_likelihood(rows), jpt(rows), atol=1e-12)

    given_pass, p_pass = jpt.conditional({OUTCOME: {"pass"}})
    assert float(p_pass) == pytest.approx(0.625)
    assert float(given_pass.probability({X: (1.0, 3.0)})[0]) == pytest.approx(0.6 / 0.625, abs=1e-12)
    mode = jpt.mode()  # highest density: the top step of the right leaf, 0.75 * 0.4 / 0.5 * 0.8
    assert math.exp(float(mode.log_density)) == pytest.approx(0.75 * 0.4 / 0.5 * 0.8, rel=1e-12)
    draws = jpt.sample(20_000, torch.Generator().manual_seed(0))
    assert float((draws[:, 0] >= 2.5).double().mean()) == pytest.approx(0.75 * 0.4, abs=0.015)

    jpt.save(tmp_path / "toy.safetensors")
    again = load(tmp_path / "toy.safetensors")
    assert type(again.children_units[1].children_units[0]) is StaircaseLeaf
    assert torch.allclose(again.log_likelihood(rows), jpt.log_likelihood(rows), atol=1e-12)

    certificate = CausalCircuit(jpt, ["x"], "outcome").verify()
    assert certificate.passed
    leaves = jpt_leaves(jpt)
    assert [leaf.box["x"] for leaf in leaves] == [(0.0, 1.0), (1.0, 3.0)]
    assert leaves[1].widths["x"].tolist() == [0.5] * 4


def test_unregistered_kind_cannot_be_loaded(tmp_path):
    with registered_leaf(StaircaseLeaf):
        toy_jpt().save(tmp_path / "toy.safetensors")
    with pytest.raises(ModelFileError, match="unknown unit type 'StaircaseLeaf'"):
        load(tmp_path / "toy.safetensors")
