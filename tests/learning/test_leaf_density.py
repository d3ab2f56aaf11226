"""Leaf histograms: quantile cells, masses, padding, constant columns."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from torch_causal_pc import InvalidParameterError, fit_jpt, jpt_leaves
from torch_causal_pc.learning.leaf_density import (
    SortedLeaves,
    leaf_extremes,
    loo_log_likelihood,
    narrow_width,
    padded_range,
    value_counts,
    with_tails,
    with_unseen_values,
)


def _reference_cells(values: np.ndarray, k: int) -> tuple[list[float], list[int]]:
    """Interior boundaries and cell counts of k equal-frequency cells by the documented rule, as a loop."""
    v = np.sort(values)
    n = len(v)
    cuts, counts, last = [], [], 0
    for j in range(1, k):
        rank = math.floor(j * n / k + 0.5)
        if v[rank - 1] < v[rank]:
            mid = (v[rank - 1] + v[rank]) / 2
            cuts.append(mid if mid > v[rank - 1] else v[rank])
            counts.append(rank - last)
            last = rank
    counts.append(n - last)
    return cuts, counts


def _leaves(seed: int, n: int = 400, num_leaves: int = 4):
    rng = np.random.default_rng(seed)
    leaf = torch.from_numpy(rng.integers(0, num_leaves, n))
    values = torch.from_numpy(np.round(rng.normal(0, 1, n), 1))  # many ties
    low = torch.full((num_leaves,), -10.0, dtype=torch.float64)
    high = torch.full((num_leaves,), 10.0, dtype=torch.float64)
    return SortedLeaves(values, leaf, num_leaves, low, high), values.numpy(), leaf.numpy()


@pytest.mark.parametrize("k", [1, 2, 3, 7, 40, 1000])
def test_histograms_follow_the_equal_frequency_rule(k):
    sorted_leaves, values, leaf = _leaves(3)
    hist = sorted_leaves.histograms(sorted_leaves.rows.clamp(max=k))
    for l in range(4):
        edges, counts = hist.leaf(l)
        cuts, expected = _reference_cells(values[leaf == l], min(k, int((leaf == l).sum())))
        assert edges.tolist() == [-10.0, *cuts, 10.0]
        assert counts.tolist() == expected
        assert (counts > 0).all()
    assert (hist.edges[:, 1:] >= hist.edges[:, :-1]).all()  # padding repeats the last edge


@pytest.mark.parametrize("precision", [0.005, 0.05, 0.2, 1.0])
def test_selection_takes_the_best_leave_one_out_cell_count(precision):
    sorted_leaves, values, leaf = _leaves(4, n=300)
    chosen = sorted_leaves.select(precision)
    rows = sorted_leaves.rows
    k = rows.clamp(max=math.floor(1 / precision + 1e-9))
    scores, candidates = [], []
    while True:
        candidates.append(k)
        scores.append(loo_log_likelihood(sorted_leaves.histograms(k), rows))
        if int(k.max()) == 1:
            break
        k = (k // 2).clamp_min(1)
    best = torch.stack(scores).max(0).values
    assert torch.allclose(loo_log_likelihood(chosen, rows), best)
    assert torch.isfinite(best).all()


def test_leave_one_out_score_by_hand():
    sorted_leaves, values, leaf = _leaves(5, n=60, num_leaves=1)
    hist = sorted_leaves.histograms(torch.tensor([3]))
    edges, counts = hist.leaf(0)
    widths = (edges[1:] - edges[:-1]).numpy()
    expected = sum(c * math.log((c - 1) / (59 * w)) for c, w in zip(counts.tolist(), widths, strict=True))
    assert float(loo_log_likelihood(hist, sorted_leaves.rows)) == pytest.approx(expected)
    single = sorted_leaves.histograms(torch.tensor([60]))
    assert float(loo_log_likelihood(single, sorted_leaves.rows)) == -math.inf


def test_every_training_value_has_positive_density():
    rng = np.random.default_rng(4)
    values = torch.from_numpy(rng.exponential(1.0, 200))
    leaf = torch.zeros(200, dtype=torch.long)
    lo, hi, rows = leaf_extremes(values, leaf, 1)
    low, high = padded_range(lo, hi, rows, 0.01)
    edges, counts = SortedLeaves(values, leaf, 1, low, high).select(0.05).leaf(0)
    cell = torch.searchsorted(edges, values, right=True) - 1
    assert ((cell >= 0) & (cell < counts.numel())).all()
    assert (counts[cell] > 0).all()
    assert float(edges[-1]) > float(values.max())


def test_tails_hold_one_pseudo_row_each_side():
    sorted_leaves, values, leaf = _leaves(6, n=100, num_leaves=3)
    core = sorted_leaves.histograms(torch.tensor([2, 3, 1]))
    low = torch.tensor([-20.0, -10.0, -20.0], dtype=torch.float64)  # leaf 1 already reaches -10
    high = torch.tensor([30.0, 30.0, 10.0], dtype=torch.float64)  # leaf 2 already reaches 10
    tailed = with_tails(core, low, high)
    for l, (left, right) in enumerate([(True, True), (False, True), (True, False)]):
        edges, counts = core.leaf(l)
        t_edges, t_counts = tailed.leaf(l)
        expected_edges = (
            ([float(low[l])] if left else []) + edges.tolist() + ([float(high[l])] if right else [])
        )
        expected_counts = ([1.0] if left else []) + counts.tolist() + ([1.0] if right else [])
        assert t_edges.tolist() == expected_edges and t_counts.tolist() == expected_counts
    assert (tailed.edges[:, 1:] >= tailed.edges[:, :-1]).all()


def test_padded_range_is_one_mean_gap_and_narrow_for_constants():
    lo = torch.tensor([0.0, 5.0], dtype=torch.float64)
    hi = torch.tensor([9.0, 5.0], dtype=torch.float64)
    low, high = padded_range(lo, hi, torch.tensor([10, 7]), narrow=0.2)
    assert low.tolist() == [-1.0, pytest.approx(4.9)]
    assert high.tolist() == [10.0, pytest.approx(5.1)]


def test_padded_range_moves_at_least_one_float_step():
    big = torch.tensor([1e17], dtype=torch.float64)
    low, high = padded_range(big, big, torch.tensor([3]), narrow=1e-30)
    assert float(low) < 1e17 < float(high)


def test_padding_is_unbiased_for_uniform_samples():
    """For uniform data the padded range's expected ends are the support's ends."""
    rng = np.random.default_rng(5)
    samples = torch.from_numpy(rng.uniform(2.0, 3.0, (20000, 12)))
    lo, hi = samples.min(1).values, samples.max(1).values
    low, high = padded_range(lo, hi, torch.full((20000,), 12), narrow=0.0)
    assert float(low.mean()) == pytest.approx(2.0, abs=2e-3)
    assert float(high.mean()) == pytest.approx(3.0, abs=2e-3)


def test_narrow_width_is_positive():
    assert narrow_width(torch.tensor([3.0, 3.0]), 0.01) == pytest.approx(0.03)
    assert narrow_width(torch.tensor([0.0, 0.0]), 0.01) == pytest.approx(0.01)
    assert narrow_width(torch.tensor([0.0, 4.0]), 0.25) == pytest.approx(1.0)


def test_constant_leaf_gets_one_cell():
    values = torch.full((30,), 2.5, dtype=torch.float64)
    leaf = torch.zeros(30, dtype=torch.long)
    low, high = torch.tensor([2.45], dtype=torch.float64), torch.tensor([2.55], dtype=torch.float64)
    edges, counts = SortedLeaves(values, leaf, 1, low, high).select(0.005).leaf(0)
    assert edges.tolist() == [2.45, 2.55] and counts.tolist() == [30.0]


def test_value_counts():
    codes = torch.tensor([0.0, 2.0, 2.0, 1.0])
    leaf = torch.tensor([0, 0, 1, 1])
    assert value_counts(codes, leaf, 2, 3).tolist() == [[1, 0, 1], [0, 1, 1]]


def test_unseen_values_of_the_cell_share_one_pseudo_row():
    counts = torch.tensor([[3.0, 0.0, 0.0, 1.0], [0.0, 2.0, 2.0, 0.0], [1.0, 1.0, 0.0, 0.0]])
    cell = torch.tensor([[True, True, True, True], [False, True, True, False], [True, True, False, True]])
    out = with_unseen_values(counts, cell)
    assert out.tolist() == [[3.0, 0.5, 0.5, 1.0], [0.0, 2.0, 2.0, 0.0], [1.0, 1.0, 0.0, 1.0]]


# -- effect thresholds: events z >= tau stay exact ------------------------------------------------------
def _point_mass_and_cluster(seed: int, n: int = 3000):
    """a, b uniform; success with probability depending on a; z = 0 on failure (many tied values), a
    cluster in [0.8, 0.9] on success; ``success`` the same outcome as a symbolic column."""
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    ok = rng.uniform(size=n) < 0.1 + 0.7 * (a > 0.6) + 0.1 * (b > 0.5)
    z = np.where(ok, rng.uniform(0.8, 0.9, n), 0.0)
    return pd.DataFrame({"a": a, "b": b, "z": z, "success": np.where(ok, "yes", "no")})


def _rows_in(frame, leaf):
    inside = True
    for name in ("a", "b"):
        low, high = leaf.box[name]
        inside = inside & (frame[name] >= low) & (frame[name] < high)
    return frame[inside]


@pytest.mark.parametrize("precision", [0.01, 0.1, 0.5, 1.0])
@pytest.mark.parametrize("taus", [[0.7], [0.5], [0.3, 0.7, 0.85], [0.0, 0.85]])
def test_effect_events_are_exact_per_leaf(precision, taus):
    frame = _point_mass_and_cluster(7)
    model = fit_jpt(frame, features=["a", "b"], min_samples_leaf=100, precision=precision,
                    effect_events={"z": taus})
    leaves = jpt_leaves(model)
    assert len(leaves) > 4
    for leaf in leaves:
        z = next(u for u in leaf.unit.children_units if u.variable.name == "z")
        rows = _rows_in(frame, leaf)["z"].to_numpy()
        # the sides cut by the thresholds inside the leaf's range, their rows, and the pseudo-row rule
        low, high = leaf.box["z"]
        cuts = [t for t in taus if low < t < high]
        bounds = [low, *cuts, high]
        counts = [((rows >= lo) & (rows < hi)).sum() for lo, hi in zip(bounds[:-1], bounds[1:])]
        unseen = sum(c == 0 for c in counts)
        mass = [(c + (1 / unseen if c == 0 else 0)) / (len(rows) + (unseen > 0)) for c in counts]
        for k, tau in enumerate(cuts):
            p = float(z.probability({z.variable: (tau, math.inf)})[0])
            assert p == pytest.approx(sum(mass[k + 1:]), abs=1e-12), (leaf.box, tau)


def test_effect_event_agrees_with_a_symbolic_success_column():
    """On one tree (same leaves), P(z >= tau | leaf) and P(success | leaf) agree to 1e-9 in every leaf."""
    frame = _point_mass_and_cluster(8)
    model = fit_jpt(frame, features=["a", "b"], min_samples_leaf=50, effect_events={"z": 0.7})
    shares = []
    for leaf in jpt_leaves(model):
        units = {u.variable.name: u for u in leaf.unit.children_units}
        p_z = float(units["z"].probability({units["z"].variable: (0.7, math.inf)})[0])
        p_success = float(units["success"].probability({units["success"].variable: {"yes"}})[0])
        assert p_z == pytest.approx(p_success, abs=1e-9)
        shares.append(p_z)
    assert len(set(round(s, 6) for s in shares)) > 3  # the leaves see distinct success rates


def test_without_effect_events_a_wide_cell_hides_success():
    """What the thresholds fix: with coarse cells, P(z >= tau | leaf) is the same in leaves of different
    success shares."""
    frame = _point_mass_and_cluster(8)
    model = fit_jpt(frame, features=["a", "b"], min_samples_leaf=50, precision=1.0)
    gaps = []
    for leaf in jpt_leaves(model):
        units = {u.variable.name: u for u in leaf.unit.children_units}
        p_z = float(units["z"].probability({units["z"].variable: (0.7, math.inf)})[0])
        p_success = float(units["success"].probability({units["success"].variable: {"yes"}})[0])
        gaps.append(abs(p_z - p_success))
    assert max(gaps) > 0.1


def test_effect_events_are_checked():
    frame = _point_mass_and_cluster(9, n=200)
    for bad in ({"success": 0.5}, {"z": float("nan")}, {"z": []}, {"z": "high"}, [0.7]):
        with pytest.raises(InvalidParameterError):
            fit_jpt(frame, effect_events=bad)
