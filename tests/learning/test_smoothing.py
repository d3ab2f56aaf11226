"""The tail rule on split variables, smoothing toward the parent node, and settings chosen by cross-validation."""

import math

import numpy as np
import pandas as pd
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torch_causal_pc import InvalidParameterError, ProductUnit, SumUnit
from torch_causal_pc.causal import CausalCircuit
from torch_causal_pc.learning import TooFewRowsWarning, fit_jpt, jpt_leaves, summarize
from torch_causal_pc.learning.frames import training_matrix
from torch_causal_pc.learning.leaf_density import Histograms, cdf_at, density_at, mixture
from torch_causal_pc.learning.selection import LAMBDAS, leaf_size_candidates
from torch_causal_pc.learning.splits import SplitRule, grow_tree


def _blobs(n: int, seed: int) -> pd.DataFrame:
    """Two features that decide a third column, and a noise column."""
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(0, 1, n), rng.normal(0, 1, n)
    y = np.where(a > 0.5, rng.normal(3, 0.3, n), rng.normal(0, 1, n)) + 0.5 * b
    return pd.DataFrame({"a": a, "b": b, "y": y, "arm": np.where(rng.uniform(size=n) < 0.3 + 0.4 * (a > 0.3),
                                                                  "left", "right")})


def _leaf_rows(model, frame: pd.DataFrame) -> list[tuple[ProductUnit, np.ndarray, np.ndarray]]:
    """(leaf unit, its training rows, its parent node's rows) by applying the split tags to ``frame``."""
    out = []

    def walk(unit, rows, parent_rows):
        if isinstance(unit, ProductUnit):
            out.append((unit, rows, parent_rows))
            return
        split = unit.split
        if split is None:
            walk(unit.children_units[0], rows, rows)
            return
        values = frame[split.variable.name].to_numpy()
        left = values < split.threshold if split.threshold is not None else np.isin(values, list(split.left_values))
        walk(unit.children_units[0], rows & left, rows)
        walk(unit.children_units[1], rows & ~left, rows)

    walk(model, np.ones(len(frame), dtype=bool), np.ones(len(frame), dtype=bool))
    return out


# -- the tail rule ----------------------------------------------------------------------------------------
def test_split_variables_get_the_padded_range_and_one_pseudo_row_tails():
    frame = _blobs(1500, 0)
    model = fit_jpt(frame, features=["a", "b"], min_samples_leaf=60)
    leaves, found_tail = jpt_leaves(model), False
    for (unit, rows, _), leaf in zip(_leaf_rows(model, frame), leaves, strict=True):
        for name in ("a", "b"):
            factor = next(u for u in unit.children_units if u.variable.name == name)
            cell_low, cell_high = leaf.box[name]  # the leaf covers its whole partition cell
            edges, probs = factor.edges.tolist(), factor.probs
            assert edges[0] == cell_low and edges[-1] == cell_high
            values, n = frame[name].to_numpy()[rows], int(rows.sum())
            pad = (values.max() - values.min()) / (n - 1)
            tails = [edges[0] < values.min() - pad, edges[-1] > values.max() + pad]
            if tails[0]:  # a tail holds one pseudo-row of the n + (tails) counted
                assert float(probs[0]) == pytest.approx(1 / (n + sum(tails)))
                assert edges[1] == pytest.approx(values.min() - pad)
                found_tail = True
            if tails[1]:
                assert float(probs[-1]) == pytest.approx(1 / (n + sum(tails)))
                assert edges[-2] == pytest.approx(values.max() + pad)
                found_tail = True
    assert found_tail


def test_zero_likelihood_only_outside_the_padded_training_range():
    frame = _blobs(1200, 1)
    model = fit_jpt(frame, min_samples_leaf=25)
    _, train = training_matrix(frame, model.variables)
    rng = np.random.default_rng(2)
    low, high = train[:, :3].min(0).values, train[:, :3].max(0).values
    test = torch.cat([low + (high - low) * torch.from_numpy(rng.uniform(size=(4000, 3))),
                      torch.from_numpy(rng.integers(0, 2, (4000, 1))).double()], 1)
    assert torch.isfinite(model.log_likelihood(test)).all()
    outside = test.clone()
    outside[:, 0] = high[0] + 1.0
    assert torch.isinf(model.log_likelihood(outside)).all()


# -- the mixture of two histograms ------------------------------------------------------------------------
def _random_histograms(seed: int, rows: int, cells: int, low: float, high: float) -> Histograms:
    g = torch.Generator().manual_seed(seed)
    k = torch.randint(1, cells + 1, (rows,), generator=g)
    inner = torch.rand(rows, cells - 1, generator=g, dtype=torch.float64).sort(1).values * (high - low) + low
    column = torch.arange(cells + 1).unsqueeze(0)
    edges = torch.full((rows, cells + 1), high, dtype=torch.float64)
    edges[:, 0] = low
    use = (column[:, 1:-1] < k.unsqueeze(1))
    edges[:, 1:-1] = torch.where(use, inner, high)
    counts = torch.rand(rows, cells, generator=g, dtype=torch.float64) + 0.1
    counts = torch.where(column[:, :-1] < k.unsqueeze(1), counts, 0.0)
    return Histograms(edges, counts, k)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.0, 1.0), st.floats(-3.0, -0.5), st.floats(0.5, 3.0))
def test_mixture_is_the_pointwise_mixture_of_the_truncated_densities(seed, weight, low, high):
    fine = _random_histograms(seed, 7, 6, low, high)
    coarse = _random_histograms(seed + 1, 7, 9, -4.0, 4.0)
    mixed = mixture(fine, coarse, weight)
    leaf = torch.arange(7).repeat_interleave(200)
    values = torch.rand(1400, generator=torch.Generator().manual_seed(seed), dtype=torch.float64) * 10 - 5
    inside = (values >= low) & (values < high)
    ends = torch.tensor([[low, high]], dtype=torch.float64).expand(7, 2)
    norm = cdf_at(coarse, ends)
    expected = (1 - weight) * density_at(fine, leaf, values) + weight * torch.where(
        inside, density_at(coarse, leaf, values) / (norm[:, 1] - norm[:, 0])[leaf], 0.0)
    # values at an edge of either histogram are taken from the right in both; all others are interior
    assert torch.allclose(density_at(mixed, leaf, values), expected, rtol=1e-12, atol=1e-12)
    assert torch.allclose(mixed.counts.sum(1), torch.ones(7, dtype=torch.float64), rtol=0, atol=1e-14)
    assert (mixed.edges[:, 0] == low).all()
    assert (mixed.edges.gather(1, mixed.cells.unsqueeze(1)).squeeze(1) == high).all()


# -- smoothing keeps the JPT --------------------------------------------------------------------------------
def test_smoothing_zero_is_the_unsmoothed_fit_bit_for_bit():
    frame = _blobs(800, 3)
    plain, zero = fit_jpt(frame, min_samples_leaf=30), fit_jpt(frame, min_samples_leaf=30, smoothing=0.0)
    assert torch.equal(plain.table.cells.edges, zero.table.cells.edges)
    assert torch.equal(plain.table.cells.cdf, zero.table.cells.cdf)
    assert torch.equal(plain.table.probs, zero.table.probs)


@pytest.mark.parametrize("smoothing", [0.3, 1.0, "cv"])
def test_smoothing_keeps_partition_routing_supports_and_the_certificate(smoothing):
    frame = _blobs(1500, 4)
    causes = ["a", "b", "arm"]
    plain = fit_jpt(frame, features=causes, min_samples_leaf=40)
    smooth = fit_jpt(frame, features=causes, min_samples_leaf=40, smoothing=smoothing)
    assert smooth.table.routing is not None and smooth.table.partition == plain.table.partition
    assert torch.equal(smooth.table.log_weights, plain.table.log_weights)
    for before, after in zip(jpt_leaves(plain), jpt_leaves(smooth), strict=True):
        assert before.box == after.box  # the same support, leaf by leaf
    assert CausalCircuit(smooth, causes, "y").verify().passed
    _, rows = training_matrix(frame, smooth.variables)
    assert torch.equal(smooth.table.routing.lookup(rows), plain.table.routing.lookup(rows))
    assert float(smooth.probability({})) == pytest.approx(1.0, abs=1e-12)


def test_smoothing_one_gives_each_leaf_its_parents_density_on_a_non_feature():
    """With lam = 1 the two children of a split share the parent's density of a non-feature exactly."""
    frame = _blobs(1000, 5)
    model = fit_jpt(frame, features=["a"], min_samples_leaf=100, smoothing=1.0)
    siblings = [unit for unit in model.modules() if isinstance(unit, SumUnit) and unit.split is not None
                and all(isinstance(c, ProductUnit) for c in unit.children_units)]
    assert siblings
    for unit in siblings:
        left, right = ([u for u in c.children_units if u.variable.name == "y"][0] for c in unit.children_units)
        grid = torch.linspace(float(left.edges[0]) - 1, float(left.edges[-1]) + 1, 5001, dtype=torch.float64)
        assert torch.allclose(left.log_density_1d(grid).exp(), right.log_density_1d(grid).exp(), rtol=1e-12,
                              atol=0)


@pytest.mark.parametrize("lam", [0.25, 0.6])
@pytest.mark.parametrize("taus", [[0.7], [0.3, 0.85]])
def test_effect_thresholds_stay_exact_under_smoothing(lam, taus):
    """P(z >= tau | leaf) = (1 - lam) share(leaf rows) + lam share(parent rows), each share by the side /
    pseudo-row rule; with one threshold it agrees with a symbolic success column smoothed alike."""
    rng = np.random.default_rng(9)
    n = 3000
    a, b = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    ok = rng.uniform(size=n) < 0.1 + 0.7 * (a > 0.6) + 0.1 * (b > 0.5)
    frame = pd.DataFrame({"a": a, "b": b, "z": np.where(ok, rng.uniform(0.8, 0.9, n), 0.0),
                          "success": np.where(ok, "yes", "no")})
    model = fit_jpt(frame, features=["a", "b"], min_samples_leaf=100, smoothing=lam, effect_events={"z": taus})
    z_values = frame["z"].to_numpy()

    def shares(rows):  # P(z >= tau) per tau by the side rule on the root range (z is not a feature)
        bounds = [-math.inf, *taus, math.inf]
        counts = [((z_values[rows] >= lo) & (z_values[rows] < hi)).sum() for lo, hi in zip(bounds[:-1], bounds[1:])]
        unseen = sum(c == 0 for c in counts)
        mass = [(c + (1 / unseen if c == 0 else 0)) / (rows.sum() + (unseen > 0)) for c in counts]
        return [sum(mass[k + 1:]) for k in range(len(taus))]

    checked = 0
    for unit, rows, parent_rows in _leaf_rows(model, frame):
        factors = {u.variable.name: u for u in unit.children_units}
        z, success = factors["z"], factors["success"]
        for tau, own, parent in zip(taus, shares(rows), shares(parent_rows), strict=True):
            p = float(z.probability({z.variable: (tau, math.inf)})[0])
            assert p == pytest.approx((1 - lam) * own + lam * parent, abs=1e-12)
        if len(taus) == 1:  # the two sides of z are the two values of success
            p_yes = float(success.probability({success.variable: {"yes"}})[0])
            assert float(z.probability({z.variable: (taus[0], math.inf)})[0]) == pytest.approx(p_yes, abs=1e-12)
        checked += 1
    assert checked > 4


# -- settings chosen by cross-validation -----------------------------------------------------------------------
def test_cv_helps_on_held_out_data_and_is_deterministic():
    train, test = _blobs(1500, 6), _blobs(4000, 7)
    plain = fit_jpt(train, min_samples_leaf=25)
    chosen = fit_jpt(train, min_samples_leaf="cv", smoothing="cv")
    again = fit_jpt(train, min_samples_leaf="cv", smoothing="cv")
    assert torch.equal(chosen.table.cells.edges, again.table.cells.edges)
    _, rows = training_matrix(test, plain.variables)
    floor = math.log(1e-6)
    assert float(chosen.log_likelihood(rows).clamp_min(floor).mean()) > \
        float(plain.log_likelihood(rows).clamp_min(floor).mean()) + 0.05


def test_cv_picks_few_leaves_for_independent_columns():
    rng = np.random.default_rng(8)
    frame = pd.DataFrame({"u": rng.uniform(0, 1, 1200), "v": rng.normal(0, 1, 1200)})
    assert summarize(fit_jpt(frame, min_samples_leaf="cv")).leaves <= 4
    assert leaf_size_candidates(1200) == [10, 25, 50, 100, 250, 500, 1200]
    assert LAMBDAS[0] == 0 and LAMBDAS[-1] == 1


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"smoothing": -0.1}, "smoothing"),
        ({"smoothing": 1.5}, "smoothing"),
        ({"smoothing": "auto"}, "smoothing"),
        ({"smoothing": True}, "smoothing"),
        ({"min_samples_leaf": "auto"}, "min_samples_leaf"),
    ],
)
def test_bad_smoothing_arguments(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        fit_jpt(_blobs(100, 0), **kwargs)


def test_cv_needs_rows_and_a_too_large_leaf_size_still_warns():
    with pytest.raises(InvalidParameterError, match="at least 10 rows"):
        fit_jpt(_blobs(8, 0), smoothing="cv")
    with pytest.warns(TooFewRowsWarning):
        assert summarize(fit_jpt(_blobs(30, 0), min_samples_leaf=20, smoothing="cv")).leaves == 1


def test_tree_route_is_the_compiled_routing():
    frame = _blobs(900, 10)
    model = fit_jpt(frame, features=["a", "b", "arm"], min_samples_leaf=20)
    _, x = training_matrix(frame, model.variables)
    low = torch.tensor([-10.0, -10.0, -10.0, -math.inf], dtype=torch.float64)
    tree = grow_tree(x, [0, 0, 0, 2], [0, 1, 3], [0, 1, 2, 3], SplitRule(20, 0.0, None), low, -low)
    assert torch.equal(tree.route(x), tree.leaf_of_row)
    component = torch.full((len(tree.leaf_node),), -1)  # tree leaves are numbered breadth first, components not
    component[tree.leaf_of_row] = model.table.routing.lookup(x)
    g = torch.Generator().manual_seed(0)
    probe = torch.cat([torch.rand(500, 1, generator=g, dtype=torch.float64),
                       torch.randn(500, 2, generator=g, dtype=torch.float64),
                       torch.randint(0, 2, (500, 1), generator=g).double()], 1)
    assert torch.equal(component[tree.route(probe)], model.table.routing.lookup(probe))
