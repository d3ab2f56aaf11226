"""Fixtures: confounded circuits with closed-form answers (continuous and symbolic causes)."""

from __future__ import annotations

import numpy as np
import pytest

from torch_causal_pc import CategoricalLeaf, Continuous, ProductUnit, SumUnit, Symbolic, UniformLeaf
from torch_causal_pc.causal import CausalCircuit

from .models import SUCCESS, Y, effect_leaf, grid_circuit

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
