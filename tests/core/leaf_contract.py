"""The contract every leaf kind must keep (see torch_causal_pc/units/leaf.py), as one check over an instance.

``check_leaf_contract(leaf)`` is run over every registered leaf kind (test_leaf_registry.py) and over the toy
kind of test_extension_leaf.py. What it checks:

1. ``lowered()`` is the form of its variable's type (Cells or Point for a continuous variable, Categorical for
   a symbolic one), with the documented shapes, non-negative masses summing to 1;
2. the leaf's own density (``forward()``) *is* that form: constant inside each cell with the cell's mass,
   zero outside the cells, each code's probability, the point's counting-measure density;
3. the compiled table and the layered evaluator answer likelihoods and probabilities as ``forward()`` does,
   alone and inside a sum of products (a two-leaf JPT);
4. a model file round trip keeps its kind and its answers.
"""

from __future__ import annotations

import math

import torch

from torch_causal_pc import Continuous, Leaf, ProductUnit, SumUnit, Symbolic, UniformLeaf, leaf_kinds, load
from torch_causal_pc.compiled.forms import Categorical, Cells, Point
from torch_causal_pc.core.events import as_event
from torch_causal_pc.lowering.layered import LayeredCircuit

OTHER = Continuous("other_variable")


def _probe_points(leaf: Leaf) -> torch.Tensor:
    """Values where the density must be checked: inside every cell (three points each), at the edges, and
    outside the support."""
    form = leaf.lowered()
    if isinstance(form, Categorical):
        return torch.arange(form.probs.numel(), dtype=torch.float64)
    if isinstance(form, Point):
        v = float(form.value)
        return torch.tensor([v, math.nextafter(v, math.inf), math.nextafter(v, -math.inf), v + 1.0, v - 1.0],
                            dtype=torch.float64)
    edges = form.edges.double()
    lo, width = edges[:-1], edges[1:] - edges[:-1]
    inside = torch.cat([lo + f * width for f in (0.01, 0.5, 0.99)])
    span = float(edges[-1] - edges[0])
    outside = torch.tensor([float(edges[0]) - span, float(edges[-1]) + span], dtype=torch.float64)
    return torch.cat([inside, edges, outside])


def _reference(leaf: Leaf, values: torch.Tensor) -> torch.Tensor:
    return leaf(values.unsqueeze(1))


def check_form(leaf: Leaf) -> None:
    """Items 1 and 2 of the module docstring."""
    form = leaf.lowered()
    if isinstance(leaf.variable, Symbolic):
        assert isinstance(form, Categorical), f"{type(leaf).__name__} over a symbolic variable lowered to {form!r}"
        assert form.probs.shape == (leaf.variable.size,)
        masses = form.probs
    else:
        assert isinstance(form, (Cells, Point)), f"{type(leaf).__name__} lowered to {form!r}"
        if isinstance(form, Point):
            assert form.value.dim() == 0 and math.isfinite(float(form.value))
            masses = torch.ones(1, dtype=torch.float64)
        else:
            assert form.edges.dim() == 1 and form.probs.shape == (form.edges.numel() - 1,)
            assert bool((form.edges[1:] > form.edges[:-1]).all()), "cell edges must increase strictly"
            masses = form.probs
    assert bool((masses >= 0).all()) and abs(float(masses.double().sum()) - 1.0) < 1e-12

    values = _probe_points(leaf)
    log_density = _reference(leaf, values)
    if isinstance(form, Categorical):
        expected = form.probs.double().log()
    elif isinstance(form, Point):
        expected = torch.where(values == float(form.value), 0.0, -math.inf).double()
    else:
        edges = form.edges.double()
        cell = torch.searchsorted(edges, values, right=True) - 1
        inside = (cell >= 0) & (cell < form.probs.numel())
        density = (form.probs.double() / (edges[1:] - edges[:-1]))[cell.clamp(0, form.probs.numel() - 1)]
        expected = torch.where(inside, density.log(), -math.inf)
    rtol = 64 * torch.finfo(log_density.dtype).eps  # a float32 leaf computes in float32
    assert torch.allclose(log_density.double(), expected, rtol=rtol, atol=rtol), (
        f"forward() of {leaf!r} is not its lowered form: {log_density.tolist()} vs {expected.tolist()}")


def _jpt_of(leaf: Leaf) -> tuple[SumUnit, torch.Tensor]:
    """A two-leaf JPT split on a second variable, with ``leaf`` in both products, and rows to query."""
    left = ProductUnit([leaf, UniformLeaf(OTHER, 0.0, 1.0)])
    right = ProductUnit([leaf, UniformLeaf(OTHER, 1.0, 3.0)])
    values = _probe_points(leaf)
    other = torch.linspace(-0.5, 3.5, values.numel(), dtype=torch.float64)
    return SumUnit([left, right], [0.3, 0.7]), torch.stack([values, other], 1)


def check_queries(leaf: Leaf, tmp_dir) -> None:  # noqa: ANN001 - a pytest tmp_path
    """Items 3 and 4 of the module docstring."""
    values = _probe_points(leaf).unsqueeze(1)
    compiled = leaf.log_likelihood(values)
    rtol = 64 * torch.finfo(compiled.dtype).eps  # a float32 leaf compiles to a float32 table
    assert torch.allclose(compiled.double(), _reference(leaf, values[:, 0]).double(), rtol=rtol, atol=rtol)
    circuit, rows = _jpt_of(leaf)
    reference = circuit(rows)
    assert torch.allclose(circuit.log_likelihood(rows), reference, atol=1e-12, equal_nan=True)
    layered = LayeredCircuit(circuit)
    mask = torch.zeros_like(rows, dtype=torch.bool)
    assert torch.allclose(layered.log_likelihood_checked(rows, mask), reference, atol=1e-12)

    low, high = leaf.support_hull()
    if isinstance(leaf.variable, Symbolic):
        members = {leaf.variable.values[int(low)]}
        events = [{leaf.variable: members}, {leaf.variable: members, OTHER: (0.5, 2.0)}]
    else:
        middle = (low + high) / 2 if (low + high) / 2 > low else high  # a point mass's hull is one float wide
        events = [{leaf.variable: (low, high)}, {leaf.variable: (low - 1.0, middle), OTHER: (0.5, 2.0)}]
    compiled = circuit.probability(events)
    assert abs(float(leaf.probability({leaf.variable: (low, high)} if not isinstance(leaf.variable, Symbolic)
                                      else {leaf.variable: set(leaf.variable.values)})[0]) - 1.0) < 1e-12
    assert torch.allclose(compiled, layered.log_probability_of(as_event(circuit.variables, events)).exp(),
                          atol=1e-12)

    path = tmp_dir / f"{type(leaf).__name__}.safetensors"
    circuit.save(path)
    loaded = load(path)
    loaded_leaf = loaded.children_units[0].children_units[0]
    assert type(loaded_leaf) is leaf_kinds()[leaf.kind]
    assert torch.allclose(loaded.log_likelihood(rows), reference, atol=1e-12)


def check_leaf_contract(leaf: Leaf, tmp_dir) -> None:  # noqa: ANN001 - a pytest tmp_path
    """All of the module docstring."""
    check_form(leaf)
    check_queries(leaf, tmp_dir)
