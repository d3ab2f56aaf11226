"""The point index (cell tables + bucketed search) answers exactly what the routing walk and the reference
node-by-node evaluation answer, boundaries included."""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks.models import ModelSpec, jpt_circuit
from torch_causal_pc.accel.buckets import BucketSearch

from .circuits import X, random_tree

ROWS = 400


def _boundary_rows(circuit, count: int, seed: int) -> torch.Tensor:
    """Sampled rows whose continuous entries are moved onto cut points (and just below them)."""
    table = circuit.table
    generator = torch.Generator().manual_seed(seed)
    rows = circuit.sample(count, generator)
    index = table.point_index()
    for c, d in enumerate(table.continuous_columns):
        line = index.search.columns[c]
        pick = line[torch.randint(line.numel(), (count,), generator=generator)]
        below = torch.nextafter(pick, torch.tensor(-math.inf, dtype=torch.float64))
        choice = torch.randint(3, (count,), generator=generator)
        rows[:, d] = torch.where(choice == 0, pick, torch.where(choice == 1, below, rows[:, d]))
    return rows


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=40), st.integers(0, 2**31 - 1),
       st.sampled_from([1.0, 1e-9, 1e-13]))
def test_bucket_search_equals_searchsorted(values, seed, cluster):
    base = torch.tensor(values, dtype=torch.float64)
    clustered = torch.cat([base, base[:5] + cluster, base[:3] + 2 * cluster])  # lines far closer than the span
    lines = [torch.unique(clustered), torch.unique(base * 3)]
    search = BucketSearch(lines)
    generator = torch.Generator().manual_seed(seed)
    extremes = torch.tensor([0.0, -1e300, 1e300, 5e3], dtype=torch.float64)
    noise = torch.randn(20, generator=generator, dtype=torch.float64) * 1e3
    below = torch.nextafter(lines[0], torch.tensor(-math.inf, dtype=torch.float64))
    pool = torch.cat([lines[0], below, extremes, noise])
    x = torch.stack([pool, pool.flip(0) * 3])
    expected = torch.stack([torch.searchsorted(line, row.contiguous(), right=True) for line, row in zip(lines, x)])
    assert torch.equal(search.count_le(x), expected)
    column = torch.tensor([0, 1]).repeat_interleave(x.shape[1])  # the same values, one column per entry
    assert torch.equal(search.count_le_at(column, x.reshape(-1)), expected.reshape(-1))


def test_index_routes_like_the_tree():
    for leaves in (2, 7, 80, 300):
        circuit = jpt_circuit(ModelSpec(leaves, seed=leaves))
        table = circuit.table
        index = table.point_index()
        assert index is not None and index.masks is not None
        rows = _boundary_rows(circuit, 3000, leaves)
        assert torch.equal(index.component(rows, index.cells(rows)), table.routing.lookup(rows))


def test_index_log_likelihood_equals_node_by_node():
    for leaves in (7, 80):
        circuit = jpt_circuit(ModelSpec(leaves, seed=leaves))
        rows = _boundary_rows(circuit, 2000, leaves)  # builds the index; queries use it from then on
        got, reference = circuit.log_likelihood(rows), circuit.forward(rows)
        assert torch.equal(torch.isinf(got), torch.isinf(reference))
        finite = torch.isfinite(reference)
        assert torch.allclose(got[finite], reference[finite], atol=1e-12, rtol=0)


@settings(max_examples=25, deadline=None)
@given(random_tree(), st.integers(0, 2**31 - 1))
def test_index_handles_masks_truncation_and_points(circuit, seed):
    rows = circuit.sample(ROWS, torch.Generator().manual_seed(seed))
    if circuit.table.point_index() is None:
        return
    # a masked, never-split column may hold NaN
    masked = rows.clone()
    masked[:, 2] = math.nan
    mask = torch.tensor([False, False, True])
    assert torch.allclose(circuit.log_likelihood(masked, mask), circuit.forward(masked, mask), atol=1e-12)
    # truncation: log p(x | A) = log p(x) - log P(A) inside A, -inf outside
    lo, hi = float(rows[0, 0]), float(rows[1, 0])
    lo, hi = min(lo, hi), max(lo, hi) + 1e-3
    conditioned, p_event = circuit.conditional({X: (lo, hi)})
    assert conditioned.point_index() is not None
    inside = (rows[:, 0] >= lo) & (rows[:, 0] < hi)
    expected = torch.where(inside, circuit.forward(rows) - p_event.log(), -math.inf)
    got = conditioned.log_likelihood(rows)
    assert torch.equal(torch.isinf(got), torch.isinf(expected))
    assert torch.allclose(got[inside], expected[inside], atol=1e-10)
    # point evidence: x becomes a point mass at the evidence value
    value = float(rows[2, 0])
    at_point, density = circuit.conditional({X: value})
    assert at_point.point_index() is not None
    moved = rows.clone()
    moved[: ROWS // 2, 0] = value
    expected = torch.where(moved[:, 0] == value, circuit.forward(moved) - density.log(), -math.inf)
    got = at_point.log_likelihood(moved)
    assert torch.equal(torch.isinf(got), torch.isinf(expected))
    hit = torch.isfinite(expected)
    assert torch.allclose(got[hit], expected[hit], atol=1e-10)
