"""Leaf histograms: quantile cells, masses, padding, constant columns."""

import math

import numpy as np
import pandas as pd
import pytest
import torch

from torch_causal_pc import InvalidParameterError, fit_jpt, jpt_leaves
from torch_causal_pc.learning.leaf_density import (
    leaf_extremes,
    narrow_width,
    padded_range,
    quantile_histograms,
    value_counts,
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


def _reference_choice(values: np.ndarray, precision: float, low: float, high: float):
    """The documented choice of K by leave-one-out, as a loop: ``(cuts, counts)`` of the first best K."""
    n = len(values)
    k = min(n, math.floor(1 / precision + 1e-9))
    best = None
    while True:
        cuts, counts = _reference_cells(values, k)
        widths = np.diff([low, *cuts, high])
        if n == 1:
            score = 0.0
        else:
            score = sum(c * math.log((c - 1) / ((n - 1) * w)) if c > 1 else -math.inf
                        for c, w in zip(counts, widths, strict=True))
        if best is None or score > best[0]:
            best = (score, cuts, counts)
        if k == 1:
            return best[1], best[2]
        k = max(1, k // 2)


def _groups(seed: int, n: int = 400, groups: int = 4):
    rng = np.random.default_rng(seed)
    group = torch.from_numpy(rng.integers(0, groups, n))
    values = torch.from_numpy(np.round(rng.normal(0, 1, n), 1))  # many ties
    return values, group


def _ranges(groups: int, low: float, high: float) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.full((groups,), low, dtype=torch.float64), torch.full((groups,), high, dtype=torch.float64)


@pytest.mark.parametrize("precision", [0.005, 0.02, 0.05, 0.2, 0.34, 1.0])
@pytest.mark.parametrize("seed", [3, 4])
def test_histograms_are_the_best_equal_frequency_cells(precision, seed):
    values, group = _groups(seed)
    scored, core = _ranges(4, -10.0, 10.0), _ranges(4, -5.0, 5.0)
    hist = quantile_histograms(values, group, 4, scored, core, core, precision)
    for g in range(4):
        edges, counts = hist.leaf(g)
        cuts, expected = _reference_choice(values.numpy()[group.numpy() == g], precision, -10.0, 10.0)
        assert edges.tolist() == [-5.0, *cuts, 5.0]  # chosen on the scored range, written on the core one
        assert counts.tolist() == expected
        assert (counts > 0).all()
    assert (hist.edges[:, 1:] >= hist.edges[:, :-1]).all()  # padding repeats the last edge
    assert (hist.counts.gather(1, hist.cells.unsqueeze(1) - 1) > 0).all() and \
        (hist.counts.sum(1) == torch.bincount(group, minlength=4)).all()


def test_no_cell_rests_on_one_row():
    """Leave-one-out scores a one-row cell -inf, so fine precisions never cut single rows off."""
    rng = np.random.default_rng(11)
    values = torch.from_numpy(rng.uniform(0, 1, 25))
    group = torch.zeros(25, dtype=torch.long)
    hist = quantile_histograms(values, group, 1, _ranges(1, 0.0, 1.0), _ranges(1, 0.0, 1.0),
                               _ranges(1, 0.0, 1.0), 0.01)
    assert (hist.leaf(0)[1] >= 2).all()


def test_every_training_value_has_positive_density():
    rng = np.random.default_rng(4)
    values = torch.from_numpy(rng.exponential(1.0, 200))
    leaf = torch.zeros(200, dtype=torch.long)
    lo, hi, rows = leaf_extremes(values, leaf, 1)
    low, high = padded_range(lo, hi, rows, 0.01)
    edges, counts = quantile_histograms(values, leaf, 1, (low, high), (low, high), (low, high), 0.05).leaf(0)
    cell = torch.searchsorted(edges, values, right=True) - 1
    assert ((cell >= 0) & (cell < counts.numel())).all()
    assert (counts[cell] > 0).all()
    assert float(edges[-1]) > float(values.max())


def test_tails_hold_one_pseudo_row_each_side():
    values, group = _groups(6, n=100, groups=3)
    core = _ranges(3, -10.0, 10.0)
    cell = (torch.tensor([-20.0, -10.0, -20.0], dtype=torch.float64),  # group 1 already reaches -10
            torch.tensor([30.0, 30.0, 10.0], dtype=torch.float64))  # group 2 already reaches 10
    plain = quantile_histograms(values, group, 3, core, core, core, 0.2)
    tailed = quantile_histograms(values, group, 3, core, core, cell, 0.2)
    for g, (left, right) in enumerate([(True, True), (False, True), (True, False)]):
        edges, counts = plain.leaf(g)
        t_edges, t_counts = tailed.leaf(g)
        expected_edges = ([float(cell[0][g])] if left else []) + edges.tolist() + ([float(cell[1][g])] if right else [])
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
    core = (torch.tensor([2.45], dtype=torch.float64), torch.tensor([2.55], dtype=torch.float64))
    edges, counts = quantile_histograms(values, leaf, 1, core, core, core, 0.005).leaf(0)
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
