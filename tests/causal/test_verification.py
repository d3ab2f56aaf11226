"""verify(): marginal determinism on the cause set jointly, violations naming the unit, the certificate."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch

from torch_causal_pc import Continuous, IntervalLeaf, ProductUnit, SumUnit, UniformLeaf
from torch_causal_pc.causal import CausalCircuit, MdVtree, SupportDeterminismVerificationResult
from torch_causal_pc.compiled.cells import CellTable

from .models import SUCCESS, Y, effect_leaf, grid_circuit

X, Z = Continuous("x"), Continuous("z")


def leaf(x_cell, z_cell, p=0.5):
    return ProductUnit([UniformLeaf(X, *x_cell), UniformLeaf(Z, *z_cell), effect_leaf(p)])


def jpt_like():
    """A tree splitting on x, then on z in the right branch (the shape fit_jpt(features=causes) gives)."""
    right = SumUnit([leaf((1, 2), (0, 1)), leaf((1, 2), (1, 2))], [0.5, 0.5])
    return SumUnit([leaf((0, 1), (0, 2)), right], [0.4, 0.6])


def test_a_tree_splitting_on_the_causes_passes():
    result = CausalCircuit(jpt_like(), [X, Z], Y).verify()
    assert result.passed and bool(result)
    assert result.violations == ()
    assert result.query_sets == (("x", "z"),)
    assert result.sum_units_checked == 2
    assert result.vtree is None  # every SumUnit holds all causes: the root governs, whatever the order


def test_flat_mixture_sharing_an_x_cell_but_disjoint_in_z_passes():
    """A per-variable check would flag x; jointly on (x, z) the children are disjoint."""
    circuit = SumUnit([leaf((0, 1), (0, 1)), leaf((0, 1), (1, 2)), leaf((1, 2), (0, 2))], [0.2, 0.3, 0.5])
    assert CausalCircuit(circuit, [X, Z], Y).verify().passed


def test_a_split_on_the_effect_fails_naming_the_unit():
    low_y = ProductUnit([UniformLeaf(X, 1, 2), UniformLeaf(Z, 0, 2), IntervalLeaf(Y, [0, 1], [1])])
    high_y = ProductUnit([UniformLeaf(X, 1, 2), UniformLeaf(Z, 0, 2), IntervalLeaf(Y, [1, 2], [1])])
    inner = SumUnit([low_y, high_y], [0.5, 0.5])
    circuit = SumUnit([leaf((0, 1), (0, 2)), inner], [0.5, 0.5])
    result = CausalCircuit(circuit, [X, Z], Y).verify()
    assert not result.passed
    (violation,) = result.violations
    assert violation.unit_path == "root.children[1]"
    assert violation.unit_index_path == (1,)
    assert violation.overlapping_children == ((0, 1),)
    assert violation.overlap_variables == ("x", "z")
    assert violation.separated_on == ("y",)
    assert violation.witness == {"x": (1.0, 2.0), "z": (0.0, 2.0)}
    assert "root.children[1]" in str(result)


def test_overlap_on_positive_cells_only():
    """Supports are unions of positive-mass cells: children interleaving in x without sharing mass pass."""
    a = ProductUnit([IntervalLeaf(X, [0, 1, 2, 3], [0.5, 0, 0.5]), UniformLeaf(Z, 0, 1), effect_leaf(0.1)])
    b = ProductUnit([UniformLeaf(X, 1, 2), UniformLeaf(Z, 0, 1), effect_leaf(0.9)])
    assert CausalCircuit(SumUnit([a, b], [0.5, 0.5]), [X, Z], Y).verify().passed
    c = ProductUnit([UniformLeaf(X, 1.5, 2.5), UniformLeaf(Z, 0.5, 1), effect_leaf(0.9)])
    result = CausalCircuit(SumUnit([a, c], [0.5, 0.5]), [X, Z], Y).verify()
    assert not result.passed and result.violations[0].witness == {"x": (2.0, 2.5), "z": (0.5, 1.0)}


def test_sums_over_non_causes_need_no_determinism():
    mixture_y = SumUnit([effect_leaf(0.2), effect_leaf(0.7)], [0.5, 0.5])
    circuit = SumUnit(
        [ProductUnit([UniformLeaf(X, 0, 1), UniformLeaf(Z, 0, 1), mixture_y]), leaf((1, 2), (0, 1))],
        [0.5, 0.5],
    )
    result = CausalCircuit(circuit, [X, Z], Y).verify()
    assert result.passed and result.sum_units_checked == 1


def test_query_sets_follow_the_vtree_for_sums_over_fewer_causes():
    z_mixture = SumUnit([UniformLeaf(Z, 0, 1), UniformLeaf(Z, 0.5, 2)], [0.5, 0.5])
    circuit = ProductUnit([UniformLeaf(X, 0, 1), z_mixture, effect_leaf(0.3)])
    cc = CausalCircuit(circuit, [X, Z], Y)
    cc.mdvtree = MdVtree.from_order(["x", "z"])
    result = cc.verify()
    assert not result.passed
    assert result.query_sets == (("z",),)
    assert result.violations[0].unit_path == "root.children[1]"
    assert result.vtree == str(cc.mdvtree)


def test_certificate_json_round_trip(tmp_path):
    circuit = grid_circuit(np.array([[0.5, 0.5]]), np.array([[0.2, 0.4]]))[0]
    result = CausalCircuit(circuit, ["x", "z1"], "y").verify()
    path = tmp_path / "certificate.json"
    text = result.to_json(path)
    data = json.loads(path.read_text())
    assert data == json.loads(text)
    assert data["certificate"] == "support-determinism/v1" and data["passed"] is True
    assert len(data["circuit_fingerprint"]) == 64
    again = SupportDeterminismVerificationResult.from_dict(data)
    assert again == result


def test_the_fingerprint_changes_with_the_parameters():
    joint = np.array([[0.5, 0.5]])
    a = CausalCircuit(grid_circuit(joint, np.array([[0.2, 0.4]]))[0], ["x", "z1"], "y").verify()
    b = CausalCircuit(grid_circuit(joint, np.array([[0.2, 0.5]]))[0], ["x", "z1"], "y").verify()
    assert a.circuit_fingerprint != b.circuit_fingerprint


def test_a_leaf_table_is_checked_component_by_component():
    good = CausalCircuit(jpt_like().table, [X, Z], Y).verify()
    assert good.passed
    bad_circuit = SumUnit([leaf((0, 1), (0, 2)), leaf((0.5, 1.5), (1, 2))], [0.5, 0.5])
    bad = CausalCircuit(bad_circuit.table, [X, Z], Y, effect_event=SUCCESS).verify()
    assert not bad.passed and bad.violations[0].overlapping_children == ((0, 1),)


def test_reverify_carries_the_certificate_only_where_the_causes_are_unchanged():
    joint = np.array([[0.24, 0.14], [0.06, 0.56]])
    circuit, (x, z) = grid_circuit(joint, np.array([[0.9, 0.6], [0.4, 0.1]]))
    certified = CausalCircuit(circuit, [x, z], "y", effect_event=SUCCESS)
    certificate = certified.verify()
    table = circuit.table
    effect = table.slot[2]
    cdf = table.cells.cdf.clone()
    cdf[effect, 0] = torch.tensor([0.0, 0.5, 1.0], dtype=cdf.dtype)  # a new effect distribution in one leaf
    learned = dataclasses.replace(table, cells=CellTable(table.cells.edges, cdf))
    again = CausalCircuit(learned, [x, z], "y", effect_event=SUCCESS).reverify(certified, certificate)
    assert again.passed and again.circuit_fingerprint != certificate.circuit_fingerprint
    assert again.circuit_fingerprint == CausalCircuit(learned, [x, z], "y").verify().circuit_fingerprint
    moved = table.cells.edges.clone()
    moved[table.slot[0], 0] += 0.5  # a cause factor changed: the full check runs, and finds the overlap
    shifted = dataclasses.replace(table, cells=CellTable(moved, table.cells.cdf))
    checked = CausalCircuit(shifted, [x, z], "y").reverify(certified, certificate)
    assert checked == CausalCircuit(shifted, [x, z], "y").verify()
