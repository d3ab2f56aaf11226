"""diagnose(): pi curves, primary cause, recommended cell, rho, fallbacks, batch, reports."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from .models import as_tensor


def test_single_plan_closed_form(confounded):
    cc, joint, success = confounded
    d = cc.diagnose({"x": 0.25, "z1": 1.5}, typicality="window")
    px, pz = joint.sum(1), joint.sum(0)
    assert len(d) == 1
    assert d.plan_probability.item() == pytest.approx(success[0, 1], abs=1e-12)
    # pi_x(v) = P(y >= 1 | x = v, z1 = 1.5): a step over x's atoms [0, .5, 1, 1.5, 2]
    prof = d.profile["x"]
    assert torch.equal(prof.edges, as_tensor([0, 0.5, 1, 1.5, 2]))
    assert torch.allclose(prof.values[0], as_tensor([success[0, 1]] * 2 + [success[1, 1]] * 2), atol=1e-12)
    assert torch.allclose(d.profile["z1"].values[0], as_tensor(success[0]), atol=1e-12)
    assert torch.allclose(
        prof.at([0.1, 1.7, 3.0]),
        as_tensor([success[0, 1], success[1, 1], math.nan]),
        atol=1e-12,
        equal_nan=True,
    )
    v, pi = prof.grid()
    assert v.tolist() == [0, 0.5, 0.5, 1, 1, 1.5, 1.5, 2] and pi.numel() == 8
    # both causes have the same pi at the observed value, P(y >= 1 | plan); rho breaks the tie
    assert torch.allclose(d.probabilities[0], as_tensor([success[0, 1]] * 2), atol=1e-12)
    assert d.eps.tolist() == [0.25, 0.5]
    assert torch.allclose(d.rho[0], as_tensor([0.3 * px[0], pz[1]]), atol=1e-12)
    assert d.primary_cause.name == "x"
    assert d.observed_value == 0.25
    assert d.observed_probability == pytest.approx(success[0, 1], abs=1e-12)
    # best x cell: the x0 cells both give .6; the denser leaf cell [0.5, 1) wins
    assert d.recommended_region == {"x": (0.5, 1.0)}
    assert d.recommended_probability == pytest.approx(success[0, 1], abs=1e-12)
    assert d.best_pi_region(0) == {"x": (0.0, 1.0)}  # both x0 cells give .6; the x1 cells do not
    assert d.region(1) == {"z1": (0.0, 1.0)} == d.best_pi_region(1)
    assert d.recommended_probabilities[0, 1].item() == pytest.approx(success[0, 0], abs=1e-12)
    assert not d.out_of_support and d.rest_in_support.all()


def test_rest_out_of_support_falls_back_to_the_population_level(confounded):
    cc, joint, success = confounded
    d = cc.diagnose({"x": 5.0, "z1": 0.5})
    px = joint.sum(1)
    assert d.rest_in_support[0].tolist() == [True, False]
    assert math.isnan(d.probabilities[0, 0])  # x = 5 has no support given z1 = 0.5
    assert d.probabilities[0, 1].item() == pytest.approx((px * success[:, 0]).sum(), abs=1e-12)
    assert torch.allclose(d.profile["z1"].values[0], as_tensor((px[:, None] * success).sum(0)), atol=1e-12)
    assert d.profile["z1"].population.tolist() == [True]
    # the plan itself has density zero (x = 5 is outside every component): out of support, though z1 is not
    assert d.primary_cause.name == "x" and d.rho[0, 0] == 0 and d.out_of_support
    assert math.isnan(d.plan_probability.item())
    assert d.recommended_region == {"x": (0.5, 1.0)}  # given z1 = 0.5: defined, inside the support
    assert "population level" in str(d) and "undefined: the plan lies outside" in str(d)


def test_out_of_support_plan(confounded):
    cc, _, _ = confounded
    d = cc.diagnose({"x": 5.0, "z1": -3.0})
    assert d.out_of_support
    assert math.isnan(d.plan_probability.item())
    assert d.primary_cause.name == cc.mdvtree.order[0]
    assert "OUT OF SUPPORT" in str(d)


def test_symbolic_cause_is_diagnosable(arm_model):
    cc, m = arm_model
    d = cc.diagnose({"arm": "left", "w": 1.5}, typicality="window")
    assert d.primary_cause.name == "arm"
    assert d.observed_value == "left"
    assert d.observed_probability == pytest.approx(m["s"][0][1], abs=1e-12)
    assert d.recommended_region == {"arm": {"right"}}
    assert d.recommended_probability == pytest.approx(m["s"][1][1], abs=1e-12)
    p_left = sum(m["pw"][w] * m["p_left"][w] for w in range(2))
    assert d.rho[0, 0].item() == pytest.approx(p_left, abs=1e-12)
    assert torch.allclose(d.profile["arm"].values[0], as_tensor([m["s"][0][1], m["s"][1][1]]), atol=1e-12)
    assert d.profile["arm"].at(["right"]).item() == pytest.approx(m["s"][1][1], abs=1e-12)


def test_batch_equals_single_plans(confounded):
    cc, _, _ = confounded
    rng = np.random.default_rng(1)
    plans = torch.as_tensor(rng.uniform(-0.5, 2.5, size=(40, 2)))
    batch = cc.diagnose(plans)
    assert len(batch) == 40
    for b in range(0, 40, 7):
        single = cc.diagnose(plans[b])
        one = batch[b]
        for name in (
            "probabilities",
            "rho",
            "recommended_bounds",
            "recommended_probabilities",
            "best_pi_bounds",
            "plan_probability",
        ):
            assert torch.allclose(getattr(one, name), getattr(single, name), equal_nan=True, atol=1e-12), name
        assert one.primary_cause == single.primary_cause
        assert one.to_dict() == single.to_dict()


def test_reports(confounded):
    cc, _, _ = confounded
    d = cc.diagnose([{"x": 0.25, "z1": 1.5}, {"x": 1.2, "z1": 0.5}])
    with pytest.raises(ValueError, match="index it first"):
        _ = d.primary_cause
    data = json.loads(json.dumps(d.to_dict()))
    assert [p["primary_cause"] for p in data["plans"]] == [d[0].primary_cause.name, d[1].primary_cause.name]
    assert data["plans"][0]["causes"][0]["profile"]["edges"] == [0, 0.5, 1, 1.5, 2]
    assert data["plans"][0]["causes"][0]["best_pi_region"] == {"x": [0.0, 1.0]}
    text = str(d[0])
    assert "PRIMARY" in text and "recommended region" in text and "same P(success) on     [0, 1)" in text
    assert "2 plans" in str(d)


def test_custom_eps(confounded):
    cc, joint, _ = confounded
    d = cc.diagnose({"x": 0.25, "z1": 1.5}, eps={"x": 0.05}, typicality="window")
    assert d.rho[0, 0].item() == pytest.approx(0.1 * 0.3 / 0.5 * joint.sum(1)[0], abs=1e-12)


def test_deterministic_fast_path_equals_the_atom_by_atom_path(confounded):
    cc, _, _ = confounded
    rng = np.random.default_rng(2)
    plans = torch.as_tensor(rng.uniform(-0.2, 2.2, size=(60, 2)))
    assert cc.cause_groups is not None
    fast = cc.diagnose(plans)
    cc._cache["groups"] = None  # force the path that scores every atom
    slow = cc.diagnose(plans)
    for name in ("recommended_bounds", "recommended_probabilities", "best_pi_bounds", "probabilities",
                 "primary_index"):
        assert torch.allclose(
            getattr(fast, name).double(), getattr(slow, name).double(), equal_nan=True, atol=1e-12
        )


def test_non_deterministic_circuit_diagnosis_is_exact():
    from torch_causal_pc import Continuous, ProductUnit, SumUnit, UniformLeaf
    from torch_causal_pc.causal import CausalCircuit

    from .models import Y, effect_leaf

    x, z = Continuous("x"), Continuous("z")
    a = ProductUnit([UniformLeaf(x, 0, 1), UniformLeaf(z, 0, 2), effect_leaf(0.9)])
    b = ProductUnit([UniformLeaf(x, 0, 2), UniformLeaf(z, 1, 2), effect_leaf(0.2)])
    cc = CausalCircuit(SumUnit([a, b], [0.5, 0.5]), [x, z], Y, effect_event={Y: (1.0, math.inf)})
    assert cc.cause_groups is None
    d = cc.diagnose({"x": 0.5, "z": 1.5})
    # densities at (v, 1.5): a .5*1*.5, b .5*.5*1 for v < 1; only b for v >= 1
    assert torch.allclose(d.profile["x"].values[0], as_tensor([0.55, 0.2]), atol=1e-12)
    assert d.region(0) == {"x": (0.0, 1.0)} and d.recommended_probabilities[0, 0].item() == pytest.approx(
        0.55
    )
    assert d.best_pi_region(0) == {"x": (0.0, 1.0)}  # pi drops to .2 on [1, 2)
    assert d.plan_probability.item() == pytest.approx(0.55, abs=1e-12)


def test_plans_as_a_dataframe_with_value_names(arm_model):
    import pandas as pd

    cc, _ = arm_model
    frame = pd.DataFrame({"w": [1.5, 0.5], "arm": ["left", "right"]})
    from_frame = cc.diagnose(frame)
    from_tensor = cc.diagnose(torch.tensor([[0.0, 1.5], [1.0, 0.5]]))
    assert torch.equal(from_frame.plans, from_tensor.plans)
    assert torch.allclose(from_frame.rho, from_tensor.rho)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nx=st.integers(1, 4), nz=st.integers(1, 4))
def test_random_grids_against_brute_force(seed, nx, nz):
    from torch_causal_pc.causal import CausalCircuit

    from .models import SUCCESS, Y, grid_circuit, random_grid

    rng = np.random.default_rng(seed)
    joint, success = random_grid(rng, (nx, nz))
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS)
    ix, iz = int(rng.integers(nx)), int(rng.integers(nz))
    d = cc.diagnose({"x": ix + rng.uniform(0, 1), "z1": iz + rng.uniform(0, 1)})
    assert d.plan_probability.item() == pytest.approx(success[ix, iz], abs=1e-12)
    assert np.allclose(d.profile["x"].values[0].numpy(), np.repeat(success[:, iz], 2), atol=1e-12)
    assert np.allclose(d.profile["z1"].values[0].numpy(), success[ix], atol=1e-12)
    bx = int(np.argmax(success[:, iz]))  # all x cells distinct a.s.; the .7 sub-cell is the denser
    assert d.region(0) == {"x": (bx + 0.5, bx + 1.0)}
    assert d.region(1) == {"z1": (float(np.argmax(success[ix])), float(np.argmax(success[ix])) + 1)}
    assert d.recommended_probabilities[0].tolist() == pytest.approx(
        [success[bx, iz], success[ix].max()], abs=1e-12
    )


def _brute_force_span(edges: list[float], pi: list[float], best: float, cell: tuple[float, float]):
    """The widest run of atoms at pi == best (within 1e-12) holding the cell's first such atom (on these
    deterministic circuits every such atom of the cell is in one run)."""
    good = [not math.isnan(p) and p >= best - 1e-12 for p in pi]
    seed = next(j for j in range(len(pi)) if good[j] and cell[0] <= edges[j] and edges[j + 1] <= cell[1])
    left, right = seed, seed
    while left > 0 and good[left - 1]:
        left -= 1
    while right + 1 < len(pi) and good[right + 1]:
        right += 1
    return edges[left], edges[right + 1]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), nx=st.integers(1, 5), nz=st.integers(1, 3))
def test_best_pi_span_against_brute_force(seed, nx, nz):
    """Success shares rounded to one decimal, so that neighbouring cells often tie: the span runs across
    every neighbour at the best pi and stops at the first atom below it (or without density)."""
    from torch_causal_pc.causal import CausalCircuit

    from .models import SUCCESS, Y, grid_circuit, random_grid

    rng = np.random.default_rng(seed)
    joint, success = random_grid(rng, (nx, nz))
    success = np.round(success, 1)
    if nx > 2:  # a cell without mass: the span must not cross it
        joint[int(rng.integers(nx)), :] = 0.0
        joint = joint / joint.sum()
    circuit, (x, z) = grid_circuit(joint, success)
    cc = CausalCircuit(circuit, [x, z], Y, effect_event=SUCCESS)
    plans = torch.as_tensor(np.stack([rng.uniform(0, nx, 8), rng.uniform(0, nz, 8)], 1))
    d = cc.diagnose(plans)
    for b in range(len(plans)):
        for i, name in enumerate(("x", "z1")):
            best = float(d.recommended_probabilities[b, i])
            if math.isnan(best):
                assert torch.isnan(d.best_pi_bounds[b, i]).all()
                continue
            profile = d.profile[name]
            expected = _brute_force_span(profile.edges.tolist(), profile.values[b].tolist(), best,
                                         tuple(d.recommended_bounds[b, i].tolist()))
            assert tuple(d.best_pi_bounds[b, i].tolist()) == expected
            low, high = d.best_pi_bounds[b, i].tolist()
            cell_low, cell_high = d.recommended_bounds[b, i].tolist()
            assert low <= cell_low < cell_high <= high  # deterministic circuit: the span holds the cell


def test_best_pi_span_in_float32_holds_the_cell():
    """In float32 pi on the atoms differs from the component's effect probability by a few units of
    rounding; the span must still hold the cell (a 1e-12 tolerance had left it undefined)."""
    from torch_causal_pc import Continuous, IntervalLeaf, ProductUnit, SumUnit
    from torch_causal_pc.causal import CausalCircuit

    def f(*values):
        return torch.tensor(values, dtype=torch.float32)

    x, z, y = Continuous("x"), Continuous("z"), Continuous("y")

    def component(x_edges, x_probs, p):
        return ProductUnit([IntervalLeaf(x, f(*x_edges), f(*x_probs)), IntervalLeaf(z, f(0, 1), f(1.0)),
                            IntervalLeaf(y, f(0, 1, 2), f(1 - p, p))])

    for p in (0.7, 0.9, 0.3, 0.61, 0.86, 0.33):
        circuit = SumUnit([component((0, 0.5, 1), (0.3, 0.7), p), component((1, 2), (1.0,), 0.1)], f(0.3, 0.7))
        cc = CausalCircuit(circuit, [x, z], y, effect_event={y: (1.0, math.inf)})
        d = cc.diagnose(torch.tensor([[1.5, 0.5]], dtype=torch.float32))
        assert d.region(0) == {"x": (0.5, 1.0)} and d.best_pi_region(0) == {"x": (0.0, 1.0)}, p


def test_best_pi_span_on_a_non_deterministic_circuit_holds_the_chosen_atom():
    """Where the recommended cell holds two runs at the best pi, the span is the run of the atom the cell was
    chosen by (the densest), not the cell's first run."""
    from torch_causal_pc import Continuous, ProductUnit, SumUnit, UniformLeaf
    from torch_causal_pc.causal import CausalCircuit

    from .models import SUCCESS, Y, effect_leaf

    x, z = Continuous("x"), Continuous("z")
    wide = ProductUnit([UniformLeaf(x, 0, 3), UniformLeaf(z, 0, 1), effect_leaf(0.5)])
    middle = ProductUnit([UniformLeaf(x, 1, 2), UniformLeaf(z, 0, 1), effect_leaf(0.1)])
    right = ProductUnit([UniformLeaf(x, 2, 3), UniformLeaf(z, 0, 1), effect_leaf(0.5)])
    cc = CausalCircuit(SumUnit([wide, middle, right], [0.6, 0.3, 0.1]), [x, z], Y, effect_event=SUCCESS)
    assert cc.cause_groups is None
    d = cc.diagnose({"x": 1.5, "z": 0.5})
    assert torch.allclose(d.profile["x"].values[0], as_tensor([0.5, 0.26, 0.5]), atol=1e-12)
    # pi .5 on [0, 1) and [2, 3); the plan density is higher on [2, 3) (wide + right), where the best atom is
    assert d.region(0) == {"x": (0.0, 3.0)} and d.best_pi_region(0) == {"x": (2.0, 3.0)}


def test_best_pi_span_with_the_rest_out_of_support_uses_the_population_curve(confounded):
    cc, _, _ = confounded
    d = cc.diagnose({"x": 5.0, "z1": 0.5})  # x = 5 outside: z1's curve is the population level
    assert not d.rest_in_support[0, 1]
    profile = d.profile["z1"]
    expected = _brute_force_span(profile.edges.tolist(), profile.values[0].tolist(),
                                 float(d.recommended_probabilities[0, 1]), tuple(d.recommended_bounds[0, 1].tolist()))
    assert tuple(d.best_pi_bounds[0, 1].tolist()) == expected


def test_an_empty_batch_is_diagnosed(confounded):
    cc, _, _ = confounded
    for groups in (cc.cause_groups, None):  # the fast path, then the atom-by-atom one
        cc._cache["groups"] = groups
        d = cc.diagnose(torch.zeros(0, 2, dtype=torch.float64))
        assert len(d) == 0 and d.best_pi_bounds.shape == (0, 2, 2) and d.to_dict()["plans"] == []


def test_narrow_regions_print_distinct_ends():
    """Every interval of a report gets the digits that print its ends apart, the same for all of them (a
    span printed with fewer digits than the cell inside it would seem not to hold it)."""
    from torch_causal_pc.causal.diagnosis_result import _digits

    assert _digits([(0.25, 1.5), (3.379, 3.5142)]) == 4
    assert _digits([(3.5138, 3.5142), (3.379, 3.5142)]) == 5  # 4 digits print [3.514, 3.514)
    assert _digits([]) == 4
    assert _digits([(3.5138, 3.5142), (3.51376, 3.5142), (3.5138, 3.51376)]) == 6  # a span end near the cell's


def test_a_report_tells_a_narrow_cell_from_its_span():
    import dataclasses

    from torch_causal_pc import Continuous, ProductUnit, SumUnit, UniformLeaf
    from torch_causal_pc.causal import CausalCircuit

    from .models import SUCCESS, Y, effect_leaf

    x, z = Continuous("x"), Continuous("z")
    parts = [ProductUnit([UniformLeaf(x, low, high), UniformLeaf(z, 0, 1), effect_leaf(p)])
             for low, high, p in ((3.51376, 3.5138, 0.9), (3.5138, 3.5142, 0.9), (3.5142, 5.0, 0.1))]
    cc = CausalCircuit(SumUnit(parts, [0.01, 0.5, 0.49]), [x, z], Y, effect_event=SUCCESS)
    d = cc.diagnose({"x": 4.0, "z": 0.5})
    assert d.region(0) == {"x": (3.5138, 3.5142)} and d.best_pi_region(0) == {"x": (3.51376, 3.5142)}
    text = str(d)  # 5 digits would print both as [3.5138, 3.5142)
    assert "recommended region     [3.5138, 3.5142)" in text and "same P(success) on     [3.51376, 3.5142)" in text
    wide = dataclasses.replace(d, recommended_bounds=torch.tensor([[[1.23456789012, 1.23456789013], [0, 1]]],
                                                                  dtype=torch.float64))
    header, row = [line for line in str(wide).splitlines() if "best cell" in line or line.startswith("  z ")]
    assert header.index("pi(best)") < len(row) and row[header.index("pi(best)") - 1] == " "  # columns aligned
