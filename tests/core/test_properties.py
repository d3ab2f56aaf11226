"""Property tests on random circuits: every query against exact grid integration or another query."""

import math

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from torch_causal_pc import Event, union

from .circuits import ARM, X, Y, grid_points, random_mixture, random_tree

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
circuits = st.one_of(random_tree(), random_mixture())


def _box(draw_lo, draw_hi):
    lo, hi = sorted((draw_lo, draw_hi))
    return (lo, hi + 1e-3)


boxes = st.builds(_box, st.floats(-1.2, 1.2), st.floats(-1.2, 1.2))


@SETTINGS
@given(circuits, st.integers(0, 2**31 - 1))
def test_compiled_likelihood_equals_node_by_node(circuit, seed):
    g = torch.Generator().manual_seed(seed)
    rows = torch.rand(200, 3, generator=g, dtype=torch.float64) * 2.4 - 1.2
    rows[:, 2] = (rows[:, 2] > 0).double()
    assert torch.allclose(circuit.log_likelihood(rows), circuit(rows), atol=1e-9, equal_nan=False)


@SETTINGS
@given(circuits, boxes, boxes)
def test_probability_equals_grid_integral(circuit, bx, by):
    points, volume = grid_points(circuit, {"x": list(bx), "y": list(by)})
    density = circuit(points).exp()
    inside = (points[:, 0] >= bx[0]) & (points[:, 0] < bx[1]) & (points[:, 1] >= by[0]) & (points[:, 1] < by[1])
    left = points[:, 2] == 0
    expected = float((density * volume * (inside & left)).sum())
    got = float(circuit.probability({X: bx, Y: by, ARM: {"left"}}))
    assert math.isclose(got, expected, rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(float((density * volume).sum()), 1.0, rel_tol=1e-9)


@SETTINGS
@given(circuits, st.floats(-1.0, 1.0))
def test_universe_and_partitions(circuit, cut):
    assert math.isclose(float(circuit.probability({})), 1.0, rel_tol=1e-12)
    parts = circuit.probability([{X: (-math.inf, cut)}, {X: (cut, math.inf)}])
    assert math.isclose(float(parts.sum()), 1.0, rel_tol=1e-9)
    assert torch.all((parts >= 0) & (parts <= 1 + 1e-12))
    by_arm = circuit.probability([{ARM: {"left"}}, {ARM: {"right"}}])
    assert math.isclose(float(by_arm.sum()), 1.0, rel_tol=1e-9)


@SETTINGS
@given(circuits, boxes, boxes)
def test_conditional_times_evidence_is_joint(circuit, bx, by):
    a, b = {X: bx}, {Y: by}
    p_b = float(circuit.probability(b))
    if p_b == 0:
        return
    cond, p = circuit.conditional(b)
    assert math.isclose(float(p), p_b, rel_tol=1e-9)
    joint = float(circuit.probability({X: bx, Y: by}))
    assert math.isclose(float(cond.probability(a)) * p_b, joint, rel_tol=1e-9, abs_tol=1e-12)
    batch, probs = circuit.conditional_batch([b, a])
    assert math.isclose(float(batch[0].probability(a)), float(cond.probability(a)), rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(float(probs[0]), p_b, rel_tol=1e-9)


@SETTINGS
@given(circuits, boxes, boxes)
def test_conditional_on_a_union(circuit, b1, b2):
    lo = min(b1[1], b2[0])
    first, second = (b1[0], lo), (max(lo, b2[0]), max(lo, b2[0]) + 0.5)
    if first[0] >= first[1]:
        return
    event = union({Y: first}, {Y: second})
    p_event = float(circuit.probability(event))
    if p_event == 0:
        return
    cond, p = circuit.conditional(event)
    assert math.isclose(float(p), p_event, rel_tol=1e-9)
    joint = circuit.probability(union({X: (-0.5, 0.5), Y: first}, {X: (-0.5, 0.5), Y: second}))
    assert math.isclose(float(cond.probability({X: (-0.5, 0.5)})), float(joint) / p_event, rel_tol=1e-9, abs_tol=1e-12)


@SETTINGS
@given(circuits, boxes)
def test_marginal_consistency(circuit, bx):
    marginal = circuit.marginal([X])
    assert math.isclose(float(marginal.probability({X: bx})), float(circuit.probability({X: bx})), rel_tol=1e-9,
                        abs_tol=1e-12)
    rows = torch.linspace(-1.2, 1.2, 50, dtype=torch.float64).unsqueeze(1)
    full = torch.cat([rows, torch.zeros(50, 2, dtype=torch.float64)], 1)
    masked = circuit.log_likelihood(full, mask=torch.tensor([False, True, True]))
    assert torch.allclose(marginal.log_likelihood(rows), masked, atol=1e-9)


@SETTINGS
@given(random_tree(), st.integers(0, 2**31 - 1))
def test_mode_dominates_samples(circuit, seed):
    mode = circuit.mode()
    samples = circuit.sample(500, torch.Generator().manual_seed(seed))
    assert float(circuit.log_likelihood(samples).max()) <= mode.log_density + 1e-9
    box = mode.boxes()[0]
    center = torch.tensor([[(box["x"][0] + box["x"][1]) / 2, (box["y"][0] + box["y"][1]) / 2,
                            ARM.encode(sorted(box["arm"])[0])]], dtype=torch.float64)
    assert math.isclose(float(circuit.log_likelihood(center)), mode.log_density, rel_tol=1e-9)


@settings(max_examples=10, deadline=None)
@given(circuits, st.integers(0, 2**31 - 1))
def test_sample_frequencies_match_probabilities(circuit, seed):
    """Chi-square test of sample counts in 8 cells against probability(); fails by chance with p = 1e-4."""
    from scipy.stats import chi2

    n = 20_000
    samples = circuit.sample(n, torch.Generator().manual_seed(seed))
    cells = [(x, y, a) for x in ((-math.inf, 0.0), (0.0, math.inf)) for y in ((-math.inf, 0.0), (0.0, math.inf))
             for a in ("left", "right")]
    probs = circuit.probability([{X: x, Y: y, ARM: {a}} for x, y, a in cells])
    observed = torch.stack([((samples[:, 0] >= x[0]) & (samples[:, 0] < x[1]) & (samples[:, 1] >= y[0])
                             & (samples[:, 1] < y[1]) & (samples[:, 2] == ARM.encode(a))).sum() for x, y, a in cells])
    expected = probs * n
    assert torch.all(observed[expected == 0] == 0)
    keep = expected > 0
    stat = float((((observed[keep] - expected[keep]) ** 2) / expected[keep]).sum())
    assert stat < chi2.ppf(1 - 1e-4, int(keep.sum()) - 1 or 1)


@SETTINGS
@given(circuits, st.integers(0, 2**31 - 1))
def test_samples_are_reproducible_and_in_support(circuit, seed):
    a = circuit.sample(300, torch.Generator().manual_seed(seed))
    b = circuit.sample(300, torch.Generator().manual_seed(seed))
    assert torch.equal(a, b)
    assert torch.all(torch.isfinite(circuit.log_likelihood(a)))


@SETTINGS
@given(circuits, boxes)
def test_batched_bounds_equal_dict_events(circuit, bx):
    low = torch.tensor([[bx[0], -math.inf, 0], [-math.inf, bx[0], 1]], dtype=torch.float64)
    high = torch.tensor([[bx[1], math.inf, 2], [math.inf, bx[1], 2]], dtype=torch.float64)
    batched = circuit.probability(Event.from_bounds(circuit.variables, low, high))
    dicts = circuit.probability([{X: bx}, {Y: bx, ARM: {"right"}}])
    assert torch.allclose(batched, dicts, atol=1e-12)


@SETTINGS
@given(circuits, boxes, st.integers(0, 2**31 - 1))
def test_dense_grid_and_pairwise_paths_agree(circuit, bx, seed):
    import torch_causal_pc.compiled.cells as cells_module

    rows = circuit.sample(100, torch.Generator().manual_seed(seed))
    mask = torch.tensor([False, True, False])  # y summed out: no routing, the dense path runs
    event = [{X: bx}, {Y: bx, ARM: {"left"}}]
    with_grid = circuit.log_likelihood(rows, mask), circuit.probability(event)
    budget = cells_module.GRID_BUDGET
    try:
        cells_module.GRID_BUDGET = 0
        circuit.invalidate()
        without = circuit.log_likelihood(rows, mask), circuit.probability(event)
    finally:
        cells_module.GRID_BUDGET = budget
        circuit.invalidate()
    assert circuit.table.cells.grid(0) is not None
    for a, b in zip(with_grid, without):
        assert torch.allclose(a, b, atol=1e-12, rtol=1e-9)
