"""Cross-check of P(y | do(x)) with pgmpy's CausalInference on a discrete model (test extra: pgmpy)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from torch_causal_pc import CategoricalLeaf, ProductUnit, SumUnit, Symbolic
from torch_causal_pc.causal import CausalCircuit

pgmpy_models = pytest.importorskip("pgmpy.models")
from pgmpy.factors.discrete import TabularCPD  # noqa: E402
from pgmpy.inference import CausalInference  # noqa: E402


def one_hot(variable: Symbolic, code: int) -> CategoricalLeaf:
    probs = np.zeros(variable.size)
    probs[code] = 1.0
    return CategoricalLeaf(variable, probs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_do_queries_agree_with_pgmpy(seed):
    rng = np.random.default_rng(seed)
    nz, nx, ny = 3, 2, 2
    pz = rng.dirichlet(np.ones(nz))
    px_z = rng.dirichlet(np.ones(nx), size=nz)  # [z, x]
    py_xz = rng.dirichlet(np.ones(ny), size=(nx, nz))  # [x, z, y]

    network = pgmpy_models.DiscreteBayesianNetwork([("Z", "X"), ("Z", "Y"), ("X", "Y")])
    network.add_cpds(
        TabularCPD("Z", nz, pz.reshape(nz, 1)),
        TabularCPD("X", nx, px_z.T, evidence=["Z"], evidence_card=[nz]),
        TabularCPD(
            "Y",
            ny,
            py_xz.transpose(2, 0, 1).reshape(ny, nx * nz),
            evidence=["X", "Z"],
            evidence_card=[nx, nz],
        ),
    )
    assert network.check_model()

    z, x, y = (Symbolic(n, [str(i) for i in range(k)]) for n, k in (("Z", nz), ("X", nx), ("Y", ny)))
    children, weights = [], []
    for zi, xi in itertools.product(range(nz), range(nx)):
        children.append(ProductUnit([one_hot(z, zi), one_hot(x, xi), CategoricalLeaf(y, py_xz[xi, zi])]))
        weights.append(pz[zi] * px_z[zi, xi])
    cc = CausalCircuit(SumUnit(children, weights), [x, z], y)

    inference = CausalInference(network)
    for xi in range(nx):
        reference = inference.query(["Y"], do={"X": xi}, show_progress=False).values
        ours = [float(cc.interventional_probability({y: {str(yi)}}, do={x: str(xi)})) for yi in range(ny)]
        assert np.allclose(ours, reference, atol=1e-9, rtol=0)
    # X is a descendant of Z, so Z's adjustment set must not contain X: here it is empty (Z has no parents)
    reference_z = inference.query(["Y"], do={"Z": 1}, show_progress=False).values[1]
    ours_z = float(cc.interventional_probability({y: {"1"}}, do={z: "1"}, adjustment=[]))
    assert ours_z == pytest.approx(reference_z, abs=1e-9)
