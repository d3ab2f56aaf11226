"""Small circuits with hand-computed answers, and a hypothesis strategy for random ones."""

from __future__ import annotations

import torch
from hypothesis import strategies as st

from torch_causal_pc import CategoricalLeaf, Continuous, IntervalLeaf, ProductUnit, SumUnit, Symbolic, UniformLeaf

X, Y = Continuous("x"), Continuous("y")
ARM = Symbolic("arm", ["left", "right"])


def two_leaf_tree() -> SumUnit:
    """0.4 * [x ~ cells (0,.5):.3 (.5,1):.7] [y ~ U(0,2)] [arm .2/.8]  +  0.6 * the same shifted by 1 in x."""
    def leaf(lo: float) -> ProductUnit:
        return ProductUnit([IntervalLeaf(X, [lo, lo + 0.5, lo + 1.0], [0.3, 0.7]), UniformLeaf(Y, 0, 2),
                            CategoricalLeaf(ARM, [0.2, 0.8])])

    return SumUnit([leaf(0.0), leaf(1.0)], [0.4, 0.6])


def _edges(draw, lo: float, hi: float) -> list[float]:
    if hi - lo < 0.05:
        return [lo, hi]
    inner = draw(st.lists(st.floats(lo + 0.01, hi - 0.01), max_size=3, unique=True))
    return sorted({lo, hi, *[round(v, 3) for v in inner]} - {round(lo, 3), round(hi, 3)} | {lo, hi})


def _probs(draw, n: int) -> list[float]:
    probs = draw(st.lists(st.one_of(st.just(0.0), st.floats(1e-3, 1.0)), min_size=n, max_size=n))
    if sum(probs) == 0:
        probs[0] = 1.0
    return probs


def _leaf_product(draw, box: dict[str, tuple[float, float]]):
    parts = []
    for var in (X, Y):
        lo, hi = box.get(var.name, (-1.0, 1.0))
        edges = _edges(draw, lo, hi)
        parts.append(IntervalLeaf(var, edges, _probs(draw, len(edges) - 1)))
    parts.append(CategoricalLeaf(ARM, _probs(draw, 2)))
    return ProductUnit(parts)


@st.composite
def random_tree(draw, depth: int = 3):
    """A random JPT-like tree: binary splits on x or y, leaves products of random interval leaves."""
    def grow(box: dict[str, tuple[float, float]], level: int):
        if level == 0 or draw(st.booleans()) or min(hi - lo for lo, hi in box.values() or [(0, 1)]) < 0.1:
            return _leaf_product(draw, box)
        var = draw(st.sampled_from(["x", "y"]))
        lo, hi = box.get(var, (-1.0, 1.0))
        cut = round(draw(st.floats(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo))), 3)
        left, right = dict(box), dict(box)
        left[var], right[var] = (lo, cut), (cut, hi)
        w = draw(st.floats(0.05, 0.95))
        return SumUnit([grow(left, level - 1), grow(right, level - 1)], [w, 1 - w])

    return grow({}, depth)


@st.composite
def random_mixture(draw):
    """A non-deterministic circuit: a mixture of products, one of which holds a sum (a small DAG)."""
    comps = [_leaf_product(draw, {}) for _ in range(draw(st.integers(1, 3)))]
    inner = SumUnit([_leaf_product(draw, {}).children_units[0], _leaf_product(draw, {}).children_units[0]],
                    _probs(draw, 2))
    rest = _leaf_product(draw, {})
    comps.append(ProductUnit([inner, rest.children_units[1], rest.children_units[2]]))
    return SumUnit(comps, _probs(draw, len(comps)))


def grid_points(circuit, extra: dict[str, list[float]] | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Midpoints ``[G, 3]`` of the product grid of every edge (plus ``extra`` lines) and their cell volumes:
    piecewise-constant densities integrate exactly on it."""
    lines = {"x": set(), "y": set()}
    for leaf in circuit.modules():
        if isinstance(leaf, IntervalLeaf):
            lines[leaf.variable.name].update(leaf.edges.tolist())
    for name, values in (extra or {}).items():
        lines[name].update(values)
    axes = []
    for name in ("x", "y"):
        edges = torch.tensor(sorted(lines[name]), dtype=torch.float64)
        axes.append(((edges[1:] + edges[:-1]) / 2, edges[1:] - edges[:-1]))
    mx, my, ma = torch.meshgrid(axes[0][0], axes[1][0], torch.tensor([0.0, 1.0], dtype=torch.float64), indexing="ij")
    wx, wy, _ = torch.meshgrid(axes[0][1], axes[1][1], torch.tensor([0.0, 1.0], dtype=torch.float64), indexing="ij")
    points = torch.stack([mx.flatten(), my.flatten(), ma.flatten()], 1)
    return points, (wx * wy).flatten().double()
