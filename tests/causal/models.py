"""Hand-built marginal-deterministic circuits with confounding, for closed-form checks."""

from __future__ import annotations

import itertools
import math

import numpy as np
import torch

from torch_causal_pc import (
    Continuous,
    IntervalLeaf,
    ProductUnit,
    SumUnit,
    UniformLeaf,
)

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


def as_tensor(values) -> torch.Tensor:
    return torch.as_tensor(values, dtype=torch.float64)
