"""Compose a circuit like nn modules and run every query on it.

Run: python examples/compose_circuit.py
"""

import tempfile
from pathlib import Path

import torch

import torch_causal_pc as tcp
from torch_causal_pc import CategoricalLeaf, Continuous, IntervalLeaf, ProductUnit, SumUnit, Symbolic, UniformLeaf

x, y = Continuous("x"), Continuous("y")
arm = Symbolic("arm", ["left", "right"])

# A small tree: split on x at 1.0; each side a product of one leaf per variable.
left = ProductUnit(
    [IntervalLeaf(x, [0.0, 0.5, 1.0], [0.3, 0.7]), UniformLeaf(y, 0.0, 2.0), CategoricalLeaf(arm, [0.2, 0.8])]
)
right = ProductUnit(
    [IntervalLeaf(x, [1.0, 1.5, 2.0], [0.6, 0.4]), UniformLeaf(y, 1.0, 3.0), CategoricalLeaf(arm, [0.9, 0.1])]
)
circuit = SumUnit([left, right], weights=[0.4, 0.6])
print(circuit)
print("variables:", [v.name for v in circuit.variables])

rows = torch.tensor([[0.25, 1.0, arm.encode("left")], [1.75, 2.5, arm.encode("right")]], dtype=torch.float64)
print("log_likelihood:", circuit.log_likelihood(rows))
print("log_likelihood, y marginalised:", circuit.log_likelihood(rows, mask=torch.tensor([False, True, False])))

print("P(x < 1):", float(circuit.probability({x: (float("-inf"), 1.0)})))
print("batch:", circuit.probability([{x: (0.0, 0.5)}, {arm: {"left"}}, tcp.union({y: (0, 1)}, {y: (2, 3)})]))

posterior, p = circuit.conditional({arm: "left", y: (1.0, 2.0)})
print(f"P(arm=left, 1<=y<2) = {float(p):.4f}; then P(x >= 1) = {float(posterior.probability({x: (1.0, 2.0)})):.4f}")
given_x, density = circuit.conditional({x: 0.3})
print(f"p(x=0.3) = {float(density):.4f}; E[y | x=0.3] = {given_x.expectation()['y']:.4f}")

mode = circuit.mode()
print("mode:", mode.boxes(), "log density", round(mode.log_density, 4))
samples = circuit.sample(5, generator=torch.Generator().manual_seed(0))
print("samples:\n", samples)
print("E:", circuit.expectation(), "Var:", circuit.variance())
print("marginal over x:", circuit.marginal([x]))

with tempfile.TemporaryDirectory() as tmp:
    path = Path(tmp) / "circuit.safetensors"
    circuit.save(path)
    again = tcp.load(path)
    print("round trip exact:", torch.equal(again.log_likelihood(rows), circuit.log_likelihood(rows)))
