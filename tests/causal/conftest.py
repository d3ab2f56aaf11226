"""Hand-built marginal-deterministic circuits with confounding and their closed-form answers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from torch_causal_pc import (
    CategoricalLeaf,
    Continuous,
    IntervalLeaf,
    ProductUnit,
    SumUnit,
    Symbolic,
    UniformLeaf,
)
from torch_causal_pc.causal import CausalCircuit

Y = Continuous("y")
SUCCESS = {Y: (1.0, math.inf)}


def effect_leaf(p: float) -> IntervalLeaf:
    """y uniform on [0, 1) with mass 1 - p and on [1, 2) with mass p, so P(y >= 1) = p."""
    return IntervalLeaf(Y, [0.0, 1.0, 2.0], [1.0 - p, p])


def grid_circuit(joint: np.ndarray, success: np.ndarray, names=("x", "z1", "z2")) -> tuple[SumUnit, list]:
    """Causes over unit cells [i, i+1): one component per cell combination, weight joint[cell], with
    P(y >= 1 | cell) = success[cell]. The first cause's cell is split in two sub-cells (mass .3 / .7),
    so atoms are finer than cells."""
    variables = [Continuous(n) for n in names[: joint.ndim]]
    children, weights = [], []
    for cell in itertools.product(*(range(n) for n in joint.shape)):
        leaves = [IntervalLeaf(variables[0], [cell[0], cell[0] + 0.5, cell[0] + 1], [0.3, 0.7])]
        leaves += [UniformLeaf(v, c, c + 1) for v, c in zip(variables[1:], cell[1:], strict=False)]
        children.append(ProductUnit([*leaves, effect_leaf(float(success[cell]))]))
        weights.append(float(joint[cell]))
    return SumUnit(children, weights), variables


def random_grid(rng: np.random.Generator, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    joint = rng.uniform(0.05, 1.0, shape)
    return joint / joint.sum(), rng.uniform(0.0, 1.0, shape)


ARM = Symbolic("arm", ["left", "right"])
W = Continuous("w")


@pytest.fixture
def arm_model():
    """Symbolic cause arm, continuous confounder w in {[0,1), [1,2)}: P(w) = (.4, .6), P(left | w) =
    (.9, .2), P(y >= 1 | arm, w) = s[arm][w]. Returns the circuit and the numbers."""
    pw, p_left = [0.4, 0.6], [0.9, 0.2]
    s = [[0.8, 0.3], [0.5, 0.6]]
    children, weights = [], []
    for wi in range(2):
        for a in range(2):
            children.append(
                ProductUnit(
                    [UniformLeaf(W, wi, wi + 1), CategoricalLeaf(ARM, [1 - a, a]), effect_leaf(s[a][wi])]
                )
            )
            weights.append(pw[wi] * (p_left[wi] if a == 0 else 1 - p_left[wi]))
    circuit = SumUnit(children, weights)
    return CausalCircuit(circuit, [ARM, W], Y, effect_event=SUCCESS), {"pw": pw, "p_left": p_left, "s": s}


@pytest.fixture
def confounded():
    """x and z1 (2 cells each), z1 a confounder of x and y; the do() and observational answers differ."""
    joint = np.array([[0.24, 0.14], [0.06, 0.56]])  # [x, z1]
    success = np.array([[0.9, 0.6], [0.4, 0.1]])
    circuit, (x, z) = grid_circuit(joint, success)
    return CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS), joint, success


def as_tensor(values) -> torch.Tensor:
    return torch.as_tensor(values, dtype=torch.float64)
